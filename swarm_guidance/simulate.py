"""The kinematic swarm simulator: fixed-step classical RK4 over the control law
(docs/design/law.md §1).

The sensing graph and the controls (with saturation) are re-evaluated at every RK4 stage, the
frames are re-orthonormalised after every step, and the waypoint-switching rule (law.md §8,
:func:`mission.advance_waypoint`) is applied after every step.

The options of law.md §10 that live in the simulation rather than in the law (docs/future-work.md),
each off unless the problem asks for it:

* obstacles (:class:`Obstacles`), static or moving at constant velocity, at their position of
  the stage time at every RK4 stage;
* agents joining and leaving (:class:`Event`), at the start of the step at or after the
  event's time: an absent agent is out of the graph, the law, the criteria and the counts N of
  the gain function, and stands still;
* sensing (:class:`Sensing`): what an agent knows of its neighbours is their state ``delay``
  steps ago (held over the step's stages) plus seeded Gaussian noise on position and velocity
  (drawn once per step and sender); its own state it knows exactly;
* the shrinking software radius (``extensions.shrink_to_m``) at the stage time;
* the blend after a change of neighbourhood (``extensions.blend_*``, :func:`blend`), stateful:
  it needs the controls applied at the last steps.

Every run also measures the jumps of the applied controls at neighbourhood changes
(``Trajectory.extra``: jump_a, jump_r, jump_q, the largest |Δa|, |Δr|, |Δq| from one step to
the next of an agent whose neighbour set changed at that step; jump_*_any the same over all
steps; neighbourhood_changes, how many agent-steps saw one).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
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
class Obstacles:
    """Obstacles of a run (law.md §10.5): m bodies moving at constant velocity, repelling.

    position_m: (m, 3) at t = 0, ENU m; velocity_mps: (m, 3), m/s; radius_m: (m,) m; gain:
    (m,) (see :mod:`swarm_guidance.control`).
    """

    position_m: Array
    velocity_mps: Array
    radius_m: Array
    gain: Array

    def at(self, t: float) -> Array:
        """Positions at time t, (m, 3) ENU m."""
        return self.position_m + t * self.velocity_mps

    @property
    def count(self) -> int:
        return int(self.position_m.shape[0])


@dataclass(frozen=True)
class Sensing:
    """What agents know of their neighbours (law.md §10.5): the state ``delay_s`` ago (a
    multiple of the step) plus Gaussian noise of standard deviation ``position_noise_m`` on
    each coordinate of the position and ``velocity_noise_mps`` on each component of the
    velocity u T, drawn from ``numpy.random.default_rng(seed)`` (in the plane in 2D)."""

    position_noise_m: float = 0.0
    velocity_noise_mps: float = 0.0
    delay_s: float = 0.0
    seed: int = 0

    @property
    def active(self) -> bool:
        return self.position_noise_m > 0 or self.velocity_noise_mps > 0 or self.delay_s > 0

    def draw(self, rng: np.random.Generator, n_agents: int, model: str) -> tuple[Array, Array]:
        """One step's noise: position (n, 3) m and velocity (n, 3) m/s, zero in z in 2D."""
        dim = 2 if model == "2d" else 3
        e_p = np.zeros((n_agents, 3))
        e_v = np.zeros((n_agents, 3))
        e_p[:, :dim] = rng.standard_normal((n_agents, dim)) * self.position_noise_m
        e_v[:, :dim] = rng.standard_normal((n_agents, dim)) * self.velocity_noise_mps
        return e_p, e_v

    def delay_steps(self, dt: float) -> int:
        """The delay in steps; ValueError unless it is a whole number of steps dt."""
        d = self.delay_s / dt
        if abs(d - round(d)) > 1e-9 * max(1.0, d):
            raise ValueError(f"sensing delay {self.delay_s} s is not a multiple of dt = {dt} s")
        return round(d)


@dataclass(frozen=True)
class Event:
    """An agent joining or leaving in flight (law.md §10.5), at the start of the first step at
    or after ``time_s``. agent: 0-based slot. A join brings the slot's agent in with
    ``state`` (one agent: R, T, N, B (1, 3), u (1,))."""

    time_s: float
    kind: str  # "join" | "leave"
    agent: int
    state: SwarmState | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("join", "leave"):
            raise ValueError(f"event kind must be 'join' or 'leave', got {self.kind!r}")
        if self.kind == "join" and (self.state is None or self.state.n_agents != 1):
            raise ValueError("a join event needs the joining agent's state (one agent)")


@dataclass(frozen=True)
class Problem:
    """The static part of a run: parameters, informed set and mission.

    informed: (n_agents,) bool.  waypoints_m: (n_waypoints, 3) ENU m.
    obstacles, sensing, events: the options of law.md §10.5 (module docstring; none by default).
    present: (n_agents,) bool, the agents in the air at t = 0 (default all; the others join
    by an event).
    """

    params: ControllerParams
    informed: NDArray[np.bool_]
    waypoints_m: Array
    switch_radius_m: float = 20.0
    neighbour_method: str = "auto"
    obstacles: Obstacles | None = None
    sensing: Sensing = field(default_factory=Sensing)
    events: tuple[Event, ...] = ()
    present: NDArray[np.bool_] | None = None

    @property
    def dynamic(self) -> bool:
        """Whether the run needs more than the thesis's fixed swarm: obstacles, sensing,
        events or agents absent at the start."""
        return (
            (self.obstacles is not None and self.obstacles.count > 0)
            or self.sensing.active
            or bool(self.events)
            or (self.present is not None and not bool(np.all(self.present)))
        )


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
    present: NDArray[np.bool_] | None = None  # (K, n) agents in the air, with events
    obstacles_R: Array | None = None  # (K, m, 3) obstacle positions, with obstacles
    obstacle_radius_m: Array | None = None  # (m,)

    OPTIONAL = ("present", "obstacles_R", "obstacle_radius_m")
    ARRAYS = (
        "t", "R", "T", "N", "B", "u", "a", "r", "q", "terms_a", "terms_r", "terms_q",
        "waypoint_index", "lambda2", "V", "K_", "J_H", "J_F", "J_T", "informed",
        "waypoints_m", "waypoint_times",
    )  # fmt: skip
    SCALARS = ("dt", "min_distance_step", "max_abs_a_step", "max_abs_r_step", "max_abs_q_step")

    def save(self, path: str) -> None:
        data = {k: getattr(self, k) for k in self.ARRAYS}
        data.update({k: np.float64(getattr(self, k)) for k in self.SCALARS})
        data.update({k: getattr(self, k) for k in self.OPTIONAL if getattr(self, k) is not None})
        np.savez_compressed(path, **data)

    @classmethod
    def load(cls, path: str) -> Trajectory:
        with np.load(path) as z:
            kw = {k: z[k] for k in cls.ARRAYS}
            kw.update({k: float(z[k]) for k in cls.SCALARS})
            kw.update({k: z[k] for k in cls.OPTIONAL if k in z.files})
        return cls(**kw)

    def present_at(self, k: int) -> NDArray[np.intp]:
        """Indices of the agents in the air at logged sample k."""
        if self.present is None:
            return np.arange(self.R.shape[1])
        return np.flatnonzero(self.present[k])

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

    The frames are re-orthonormalised after the step (law.md §1). ``first`` may carry the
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


def blend(
    new: Array, previous: Array, slope: Array, tau: Array, dt: float, rate: float,
    duration: float,
) -> Array:  # fmt: skip
    """The blend of law.md §10.1 after a change of neighbourhood at tau = 0.

    new: (n, 3) the law's controls now; previous: (n, 3) the controls applied at the step
    before the change; slope: (n, 3) their rate then (per second); tau: (n,) time since the
    change, s. The extrapolation of the previous control is e = previous + (tau + dt) slope
    (the previous trend carried one step on at tau = 0); the control applied is
    w e + (1 - w) new with w = exp(-rate tau) while tau < duration, else new: at tau = 0 the
    extrapolation itself, tending to the law's value.
    """
    w = np.where(tau < duration, np.exp(-rate * np.maximum(tau, 0.0)), 0.0)[:, None]
    e = previous + (tau + dt)[:, None] * slope
    return w * e + (1.0 - w) * new


def _edge_keys(c: Controls, idx: NDArray[np.intp], n: int) -> NDArray[np.int64]:
    """The neighbour relation as sorted keys i n + j (full indices), both ways for pairs."""
    e = c.edges if c.edges is not None else np.concatenate([c.pairs, c.pairs[:, ::-1]])
    full = idx[e]
    return np.sort(full[:, 0].astype(np.int64) * n + full[:, 1])


class _Law:
    """The control law as the simulator applies it: on the agents in the air, with the
    sensing model, obstacles, software radius and blend of the problem (module docstring).
    With none of them it is exactly ``compute_controls`` on the whole swarm."""

    def __init__(self, problem: Problem, initial: SwarmState, dt: float):
        self.problem = problem
        self.params = problem.params
        self.ext = problem.params.extensions
        self.dt = dt
        n = initial.n_agents
        self.n = n
        pres = problem.present
        self.present = np.ones(n, dtype=bool) if pres is None else np.asarray(pres, bool).copy()
        self.sensing = problem.sensing
        self.delay = self.sensing.delay_steps(dt) if self.sensing.active else 0
        self.rng = np.random.default_rng(self.sensing.seed)
        self.noise_p = np.zeros((n, 3))
        self.noise_v = np.zeros((n, 3))
        self.buffer: list[Array] = []  # stacked states of the last delay + 1 step starts
        self.t = 0.0
        self.step = 0
        # Blend state (§10.1) and the history of applied controls at step starts.
        self.blending = self.ext.blending
        self.k = int(self.ext.blend_steps)
        self.history: list[Array] = []
        self.since = np.zeros(n, dtype=np.int64)  # first step of each agent's history
        self.t_change = np.full(n, -np.inf)
        self.c_prev = np.zeros((n, 3))
        self.slope = np.zeros((n, 3))
        self.prev_keys: NDArray[np.int64] | None = None
        self.prev_present = self.present.copy()
        self.joined = np.zeros(n, dtype=bool)
        self.special = (
            problem.dynamic or self.ext.knn > 0 or self.ext.shrink_to_m > 0 or self.blending
        )

    # -- events and steps

    def apply_events(self, state: SwarmState, events: list[Event]) -> SwarmState:
        self.joined[:] = False
        if not events:
            return state
        x = state.stacked().copy()
        for ev in events:
            if ev.kind == "join":
                assert ev.state is not None
                row = ev.state.stacked()[0]
                x[ev.agent] = row
                self.present[ev.agent] = True
                self.joined[ev.agent] = True
                self.since[ev.agent] = self.step
                for b in self.buffer:  # heard at once as it is: its past is unknown
                    b[ev.agent] = row
            else:
                self.present[ev.agent] = False
        return SwarmState.from_stacked(x)

    def begin_step(self, step: int, state: SwarmState) -> None:
        self.step, self.t = step, step * self.dt
        if self.sensing.active:
            self.buffer.append(state.stacked().copy())
            if len(self.buffer) > self.delay + 1:
                self.buffer.pop(0)
            self.noise_p, self.noise_v = self.sensing.draw(self.rng, self.n, self.params.model)

    def end_step(self, applied: Controls) -> None:
        if self.blending:
            self.history.append(np.stack([applied.a, applied.r, applied.q], axis=1))
            if len(self.history) > self.k + 1:
                self.history.pop(0)
        self.prev_present = self.present.copy()

    # -- evaluation

    def _sensed(self, state: SwarmState) -> SwarmState:
        # Delayed: the oldest of the last delay + 1 step starts, which is the state delay
        # steps ago once there are that many, and the earliest known before.
        base = state if self.delay == 0 else SwarmState.from_stacked(self.buffer[0])
        return sensed_state(base, self.noise_p, self.noise_v)

    def controls(self, state: SwarmState, h: float, target: Array) -> tuple[Controls, Any]:
        """Applied controls of every agent (zero for absent ones) at the stage time t + h,
        full size, with pairs in full indices; and (sub-state, informed, params, sub-pairs)
        of the agents in the air, for λ2 and V."""
        pr = self.problem
        if not self.special:
            c = compute_controls(state, target, pr.informed, self.params,
                                 neighbour_method=pr.neighbour_method)  # fmt: skip
            return c, (state, pr.informed, self.params, c.pairs)
        t = self.t + h
        params = self.params
        if self.ext.shrink_to_m > 0:
            r_soft = self.ext.software_radius(params.agent.sensing_range, t)
            params = replace(params, agent=replace(params.agent, sensing_range=r_soft))
        idx = np.flatnonzero(self.present)
        everyone = idx.size == self.n
        sub = state if everyone else _subset(state, idx)
        informed = pr.informed if everyone else pr.informed[idx]
        sensed = None
        if self.sensing.active:
            full = self._sensed(state)
            sensed = full if everyone else _subset(full, idx)
        kw: dict[str, Any] = {}
        if pr.obstacles is not None and pr.obstacles.count > 0:
            kw = {"obstacles_m": pr.obstacles.at(t), "obstacle_radius_m": pr.obstacles.radius_m,
                  "obstacle_gain": pr.obstacles.gain}  # fmt: skip
        method = pr.neighbour_method
        if sensed is not None or self.ext.knn > 0:
            method = "auto"
        c = compute_controls(sub, target, informed, params, neighbour_method=method,
                             sensed=sensed, **kw)  # fmt: skip
        full_c = _expand(c, idx, self.n)
        if self.blending:
            full_c = self._blend(full_c, state, h, c, idx)
        return full_c, (sub, informed, params, c.pairs)

    def _blend(
        self, c: Controls, state: SwarmState, h: float, sub_c: Controls, idx: NDArray[np.intp]
    ) -> Controls:
        if h == 0.0:  # the step start: look for changes of neighbourhood
            changed = self.detect(sub_c, idx)
            changed &= ~self.joined & (self.step > self.since)
            if self.history and np.any(changed):
                last = self.history[-1]
                kk = np.minimum(self.k, self.step - 1 - self.since)
                kk = np.minimum(kk, len(self.history) - 1)
                old = np.stack([self.history[-1 - int(m)][a] for a, m in enumerate(kk)])
                slope = (last - old) / (np.maximum(kk, 1) * self.dt)[:, None]
                slope[kk < 1] = 0.0
                self.t_change[changed] = self.t
                self.c_prev[changed] = last[changed]
                self.slope[changed] = slope[changed]
        tau = self.t + h - self.t_change
        on = self.present & (tau < self.ext.blend_time_s)
        if not np.any(on):
            return c
        new = np.stack([c.a, c.r, c.q], axis=1)
        out = new.copy()
        out[on] = blend(new[on], self.c_prev[on], self.slope[on], tau[on], self.dt,
                        self.ext.blend_rate, self.ext.blend_time_s)  # fmt: skip
        if self.params.saturation.scheme != "none":
            out = np.clip(out, -np.asarray(self.params.limits), np.asarray(self.params.limits))
        if self.params.model != "3d":
            out[:, 2] = 0.0
        vmin = self.ext.min_speed
        if vmin > 0:
            out[:, 0] = np.where((state.u <= vmin) & (out[:, 0] < 0), 0.0, out[:, 0])
        return replace(c, a=out[:, 0], r=out[:, 1], q=out[:, 2])

    def detect(self, c: Controls, idx: NDArray[np.intp]) -> NDArray[np.bool_]:
        """Agents whose neighbour set differs from the last step's (call once per step)."""
        keys = _edge_keys(c, idx, self.n)
        changed = np.zeros(self.n, dtype=bool)
        if self.prev_keys is not None:
            diff = np.setxor1d(keys, self.prev_keys, assume_unique=True)
            changed[(diff // self.n).astype(np.intp)] = True
        self.prev_keys = keys
        return changed & self.present & self.prev_present


def sensed_state(state: SwarmState, noise_p: Array, noise_v: Array) -> SwarmState:
    """Neighbours as sensed (law.md §10.5): positions R + noise_p; velocities u T + noise_v,
    whence the sensed speed |u T + noise_v| and direction. Shapes (n, 3); N and B are kept
    (the law does not use a neighbour's)."""
    R = state.R + noise_p
    v = state.u[:, None] * state.T + noise_v
    u = np.sqrt(np.einsum("ij,ij->i", v, v))
    T = v / np.where(u > 0, u, 1.0)[:, None]
    return SwarmState(R, T, state.N, state.B, u)


def _subset(state: SwarmState, idx: NDArray[np.intp]) -> SwarmState:
    return SwarmState(state.R[idx], state.T[idx], state.N[idx], state.B[idx], state.u[idx])


def _expand(c: Controls, idx: NDArray[np.intp], n: int) -> Controls:
    """Controls of the agents ``idx`` as controls of all n (zero elsewhere), full indices."""
    if idx.size == n:
        return c

    def put(x: Array) -> Array:
        out = np.zeros((n, *x.shape[1:]))
        out[idx] = x
        return out

    edges = None if c.edges is None else idx[c.edges]
    return Controls(put(c.a), put(c.r), put(c.q), put(c.terms_a), put(c.terms_r),
                    put(c.terms_q), idx[c.pairs], put(c.degree), edges)  # fmt: skip


def _min_distance_present(state: SwarmState, present: NDArray[np.bool_]) -> float:
    from scipy.spatial import cKDTree

    R = state.R[present]
    if R.shape[0] < 2:
        return np.inf
    d, _ = cKDTree(R).query(R, k=2)
    return float(np.min(d[:, 1]))


def _rk4_law(
    state: SwarmState, law: _Law, target: Array, dt: float, first: Controls
) -> SwarmState:
    """One RK4 step with the stage times known to the law; absent agents stand still."""
    still = ~law.present

    def fn(h: float) -> Callable[[SwarmState], _HasControls]:
        return lambda s: law.controls(s, h, target)[0]

    x0 = state.stacked()

    def deriv(s: SwarmState, c: _HasControls) -> Array:
        k = derivative(s, c.a, c.r, c.q)
        if np.any(still):
            k[still] = 0.0
        return k

    k1 = deriv(state, first)
    s = SwarmState.from_stacked(x0 + 0.5 * dt * k1)
    k2 = deriv(s, fn(0.5 * dt)(s))
    s = SwarmState.from_stacked(x0 + 0.5 * dt * k2)
    k3 = deriv(s, fn(0.5 * dt)(s))
    s = SwarmState.from_stacked(x0 + dt * k3)
    k4 = deriv(s, fn(dt)(s))
    x1 = x0 + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    T, N, B = orthonormalise(x1[:, 3:6], x1[:, 6:9])
    return SwarmState(x1[:, 0:3].copy(), T, N, B, x1[:, 12].copy())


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
    ``progress(step, n_steps)`` is called now and then if given. The problem's options of
    law.md §10 (module docstring) are applied where given.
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
    law = _Law(problem, initial, dt)
    events: dict[int, list[Event]] = {}
    for ev in sorted(problem.events, key=lambda e: e.time_s):
        at = math.ceil(ev.time_s / dt - 1e-9)
        if at <= n_steps:  # events after the end (a shortened run) do not happen
            events.setdefault(at, []).append(ev)
    obstacles = problem.obstacles if problem.obstacles is not None else None
    if obstacles is not None and obstacles.count == 0:
        obstacles = None
    present_log = np.zeros((n_log, n), dtype=bool) if law.special else None
    obs_log = np.zeros((n_log, obstacles.count, 3)) if obstacles is not None else None

    state = initial
    wp = 0
    min_d, max_a, max_r, max_q = np.inf, 0.0, 0.0, 0.0
    jump = np.zeros(3)  # at neighbourhood changes
    jump_any = np.zeros(3)
    n_changes = 0
    prev_applied: Array | None = None
    prev_keys: NDArray[np.int64] | None = None
    prev_present = law.present.copy()
    li = 0
    report_every = max(1, n_steps // 200)
    warm = graph.Lambda2Warm()
    for step in range(n_steps + 1):
        state = law.apply_events(state, events.get(step, []))
        law.begin_step(step, state)
        target = wps[wp]
        c1, (sub, sub_inf, sub_params, sub_pairs) = law.controls(state, 0.0, target)
        if law.special:
            min_d = min(min_d, _min_distance_present(state, law.present))
        else:
            min_d = min(min_d, _min_pair_distance(state, c1.pairs))
        max_a = max(max_a, float(np.max(np.abs(c1.a))))
        max_r = max(max_r, float(np.max(np.abs(c1.r))))
        max_q = max(max_q, float(np.max(np.abs(c1.q))))
        # Jumps of the applied controls from the last step, at changes of neighbourhood.
        applied = np.stack([c1.a, c1.r, c1.q], axis=1)
        keys = _edge_keys(c1, np.arange(n), n)
        if prev_applied is not None and prev_keys is not None:
            both = law.present & prev_present & ~law.joined
            d = np.abs(applied - prev_applied)[both]
            if d.size:
                jump_any = np.maximum(jump_any, d.max(axis=0))
            diff = np.setxor1d(keys, prev_keys, assume_unique=True)
            changed = np.zeros(n, dtype=bool)
            changed[(diff // n).astype(np.intp)] = True
            changed &= both
            if np.any(changed):
                n_changes += int(changed.sum())
                jump = np.maximum(jump, np.abs(applied - prev_applied)[changed].max(axis=0))
        prev_applied, prev_keys, prev_present = applied, keys, law.present.copy()
        if step == log_steps[li]:
            e = energy(sub, target, sub_inf, sub_params, sub_pairs)
            log["t"][li] = step * dt
            for k in ("R", "T", "N", "B", "u"):
                log[k][li] = getattr(state, k)
            for k in ("a", "r", "q", "terms_a", "terms_r", "terms_q"):
                log[k][li] = getattr(c1, k)
            log["lambda2"][li] = graph.lambda2(sub.n_agents, sub_pairs, warm)
            log["V"][li], log["K_"][li], log["J_H"][li] = e.V, e.K, e.J_H
            log["J_F"][li], log["J_T"][li] = e.J_F, e.J_T
            wp_log[li] = wp
            if present_log is not None:
                present_log[li] = law.present
            if obs_log is not None and obstacles is not None:
                obs_log[li] = obstacles.at(step * dt)
            li += 1
        if step == n_steps:
            break
        if law.special:
            state = _rk4_law(state, law, target, dt, c1)
        else:
            state = rk4_step(state, target, problem, dt, first=c1)
        law.end_step(c1)
        here = law.present if law.special else np.ones(n, dtype=bool)
        new_wp = advance_waypoint(wp, state.R, problem.informed & here, wps,
                                  problem.switch_radius_m)  # fmt: skip
        if new_wp != wp:
            waypoint_times[wp] = (step + 1) * dt
            wp = new_wp
        elif wp == wps.shape[0] - 1 and np.isnan(waypoint_times[wp]):
            d = state.R[problem.informed & here] - wps[wp]
            if d.size and np.min(np.einsum("ij,ij->i", d, d)) <= problem.switch_radius_m**2:
                waypoint_times[wp] = (step + 1) * dt
        if progress is not None and step % report_every == 0:
            progress(step, n_steps)
    if progress is not None:
        progress(n_steps, n_steps)
    traj = Trajectory(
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
        present=present_log if problem.dynamic else None,
        obstacles_R=obs_log,
        obstacle_radius_m=None if obstacles is None else obstacles.radius_m.copy(),
    )
    traj.extra.update({
        "jump_a": float(jump[0]), "jump_r": float(jump[1]), "jump_q": float(jump[2]),
        "jump_a_any": float(jump_any[0]), "jump_r_any": float(jump_any[1]),
        "jump_q_any": float(jump_any[2]), "neighbourhood_changes": float(n_changes),
    })  # fmt: skip
    return traj
