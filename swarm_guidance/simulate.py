"""The kinematic swarm simulator: fixed-step classical RK4 over the control law.

The sensing graph and the controls (with saturation) are re-evaluated at every RK4 stage, the
frames are re-orthonormalised after every step, and the waypoint-switching rule (spec §8,
:func:`mission.advance_waypoint`) is applied after every step.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from mission.sequencing import advance_waypoint
from swarm_guidance import graph
from swarm_guidance.control import Controls, compute_controls
from swarm_guidance.energy import energy
from swarm_guidance.models import derivative
from swarm_guidance.params import ControllerParams
from swarm_guidance.state import SwarmState, orthonormalise

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Problem:
    """The static part of a run: parameters, informed set and mission.

    informed: (n_agents,) bool.  waypoints_m: (n_waypoints, 3) ENU m.
    """

    params: ControllerParams
    informed: NDArray[np.bool_]
    waypoints_m: Array
    switch_radius_m: float = 20.0
    neighbour_method: str = "auto"


@dataclass
class Trajectory:
    """Logged samples of a run (K samples, n agents) and per-step extremes.

    t (K,); R, T, N, B (K, n, 3); u, a, r, q (K, n); terms_a/r/q (K, n, 4) before saturation;
    waypoint_index (K,); lambda2 (K,); V and its parts K_, J_H, J_F, J_T (K,).
    waypoint_times: time each waypoint was reached (NaN if never), (n_waypoints,).
    min_distance_step: smallest pair distance seen at any step start, m;
    max_abs_a/r/q_step: largest |control| seen at any step start.
    """

    t: Array
    R: Array
    T: Array
    N: Array
    B: Array
    u: Array
    a: Array
    r: Array
    q: Array
    terms_a: Array
    terms_r: Array
    terms_q: Array
    waypoint_index: NDArray[np.int64]
    lambda2: Array
    V: Array
    K_: Array
    J_H: Array
    J_F: Array
    J_T: Array
    informed: NDArray[np.bool_]
    waypoints_m: Array
    waypoint_times: Array
    dt: float
    min_distance_step: float = np.inf
    max_abs_a_step: float = 0.0
    max_abs_r_step: float = 0.0
    max_abs_q_step: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)

    ARRAYS = (
        "t", "R", "T", "N", "B", "u", "a", "r", "q", "terms_a", "terms_r", "terms_q",
        "waypoint_index", "lambda2", "V", "K_", "J_H", "J_F", "J_T", "informed",
        "waypoints_m", "waypoint_times",
    )  # fmt: skip
    SCALARS = ("dt", "min_distance_step", "max_abs_a_step", "max_abs_r_step", "max_abs_q_step")

    def save(self, path: str) -> None:
        data = {k: getattr(self, k) for k in self.ARRAYS}
        data.update({k: np.float64(getattr(self, k)) for k in self.SCALARS})
        np.savez_compressed(path, **data)

    @classmethod
    def load(cls, path: str) -> Trajectory:
        with np.load(path) as z:
            kw = {k: z[k] for k in cls.ARRAYS}
            kw.update({k: float(z[k]) for k in cls.SCALARS})
        return cls(**kw)

    def state_at(self, k: int) -> SwarmState:
        return SwarmState(self.R[k], self.T[k], self.N[k], self.B[k], self.u[k])


def _controls(state: SwarmState, target: Array, problem: Problem) -> Controls:
    return compute_controls(
        state, target, problem.informed, problem.params, neighbour_method=problem.neighbour_method
    )


class _HasControls(Protocol):
    @property
    def a(self) -> Array: ...
    @property
    def r(self) -> Array: ...
    @property
    def q(self) -> Array: ...


def rk4(
    state: SwarmState,
    controls_fn: Callable[[SwarmState], _HasControls],
    dt: float,
    first: _HasControls | None = None,
) -> SwarmState:
    """One classical RK4 step of the agent model, calling ``controls_fn`` at each stage.

    The frames are re-orthonormalised after the step (spec §1). ``first`` may carry the
    controls already evaluated at ``state``.
    """
    x0 = state.stacked()
    c = first if first is not None else controls_fn(state)
    k1 = derivative(state, c.a, c.r, c.q)
    s = SwarmState.from_stacked(x0 + 0.5 * dt * k1)
    c = controls_fn(s)
    k2 = derivative(s, c.a, c.r, c.q)
    s = SwarmState.from_stacked(x0 + 0.5 * dt * k2)
    c = controls_fn(s)
    k3 = derivative(s, c.a, c.r, c.q)
    s = SwarmState.from_stacked(x0 + dt * k3)
    c = controls_fn(s)
    k4 = derivative(s, c.a, c.r, c.q)
    x1 = x0 + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    T, N, B = orthonormalise(x1[:, 3:6], x1[:, 6:9])
    return SwarmState(x1[:, 0:3].copy(), T, N, B, x1[:, 12].copy())


def rk4_step(
    state: SwarmState, target: Array, problem: Problem, dt: float, first: Controls | None = None
) -> SwarmState:
    """One RK4 step of the swarm: graph and controls re-evaluated at every stage."""
    return rk4(state, lambda s: _controls(s, target, problem), dt, first)


def _min_pair_distance(state: SwarmState, pairs: graph.Pairs) -> float:
    if pairs.shape[0] == 0:
        return np.inf
    d = state.R[pairs[:, 0]] - state.R[pairs[:, 1]]
    return float(np.sqrt(np.min(np.einsum("ij,ij->i", d, d))))


def log_schedule(duration: float, dt: float, log_every: int) -> tuple[int, list[int]]:
    """The number of steps and the steps logged: every ``log_every``, t = 0 and the last."""
    n_steps = round(duration / dt)
    if n_steps < 1 or log_every < 1:
        raise ValueError("duration must be at least one step and log_every >= 1")
    log_steps = list(range(0, n_steps + 1, log_every))
    if log_steps[-1] != n_steps:
        log_steps.append(n_steps)
    return n_steps, log_steps


def simulate(
    problem: Problem,
    initial: SwarmState,
    dt: float,
    duration: float,
    log_every: int = 10,
    progress: Callable[[int, int], None] | None = None,
) -> Trajectory:
    """Integrate the swarm for ``duration`` seconds at fixed step ``dt``.

    Samples are logged every ``log_every`` steps, including t = 0 and the final step.
    ``progress(step, n_steps)`` is called now and then if given.
    """
    n_steps, log_steps = log_schedule(duration, dt, log_every)
    n_log = len(log_steps)
    n = initial.n_agents
    wps = problem.waypoints_m
    log: dict[str, Any] = {
        "t": np.zeros(n_log),
        **{k: np.zeros((n_log, n, 3)) for k in ("R", "T", "N", "B")},
        **{k: np.zeros((n_log, n)) for k in ("u", "a", "r", "q")},
        **{k: np.zeros((n_log, n, 4)) for k in ("terms_a", "terms_r", "terms_q")},
        **{k: np.zeros(n_log) for k in ("lambda2", "V", "K_", "J_H", "J_F", "J_T")},
    }
    wp_log = np.zeros(n_log, dtype=np.int64)
    waypoint_times = np.full(wps.shape[0], np.nan)

    state = initial
    wp = 0
    min_d, max_a, max_r, max_q = np.inf, 0.0, 0.0, 0.0
    li = 0
    report_every = max(1, n_steps // 200)
    warm = graph.Lambda2Warm()
    for step in range(n_steps + 1):
        target = wps[wp]
        c1 = _controls(state, target, problem)
        min_d = min(min_d, _min_pair_distance(state, c1.pairs))
        max_a = max(max_a, float(np.max(np.abs(c1.a))))
        max_r = max(max_r, float(np.max(np.abs(c1.r))))
        max_q = max(max_q, float(np.max(np.abs(c1.q))))
        if step == log_steps[li]:
            e = energy(state, target, problem.informed, problem.params, c1.pairs)
            log["t"][li] = step * dt
            for k in ("R", "T", "N", "B", "u"):
                log[k][li] = getattr(state, k)
            for k in ("a", "r", "q", "terms_a", "terms_r", "terms_q"):
                log[k][li] = getattr(c1, k)
            log["lambda2"][li] = graph.lambda2(n, c1.pairs, warm)
            log["V"][li], log["K_"][li], log["J_H"][li] = e.V, e.K, e.J_H
            log["J_F"][li], log["J_T"][li] = e.J_F, e.J_T
            wp_log[li] = wp
            li += 1
        if step == n_steps:
            break
        state = rk4_step(state, target, problem, dt, first=c1)
        new_wp = advance_waypoint(wp, state.R, problem.informed, wps, problem.switch_radius_m)
        if new_wp != wp:
            waypoint_times[wp] = (step + 1) * dt
            wp = new_wp
        elif wp == wps.shape[0] - 1 and np.isnan(waypoint_times[wp]):
            d = state.R[problem.informed] - wps[wp]
            if d.size and np.min(np.einsum("ij,ij->i", d, d)) <= problem.switch_radius_m**2:
                waypoint_times[wp] = (step + 1) * dt
        if progress is not None and step % report_every == 0:
            progress(step, n_steps)
    if progress is not None:
        progress(n_steps, n_steps)
    return Trajectory(
        **log,
        waypoint_index=wp_log,
        informed=problem.informed.copy(),
        waypoints_m=wps.copy(),
        waypoint_times=waypoint_times,
        dt=dt,
        min_distance_step=min_d,
        max_abs_a_step=max_a,
        max_abs_r_step=max_r,
        max_abs_q_step=max_q,
    )
