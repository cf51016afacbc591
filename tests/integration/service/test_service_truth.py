"""The guidance service against the kinematic simulator's own truth.

The simulator flies a 3D thesis run; every aircraft's telemetry is packed and parsed by
pymavlink (TelemetryReplay) and handed to a GuidanceService at 25 Hz. Before each check
instant some fixes of every aircraft are lost, so the service ticks on telemetry 50-200 ms old:
it must dead-reckon the positions, and its frames and speeds are those of the last fix. Its
estimate, its frames and its (a, r, q) are compared with the simulator's own state and controls
at that instant, within bounds derived below from how far a turning aircraft gets from a
straight-line extrapolation over the link's age.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from swarm_guidance.control import compute_controls, gain_scale
from swarm_guidance.potentials import g_over_r
from swarm_guidance.scenario import Scenario, load_scenario
from swarm_guidance.service.adapters import make_adapter
from swarm_guidance.service.frames import initial_frame
from swarm_guidance.service.link import MavLinks
from swarm_guidance.service.replay import TelemetryReplay
from swarm_guidance.service.service import GuidanceService, ServiceConfig, TickRecord
from swarm_guidance.simulate import Trajectory, simulate
from swarm_guidance.state import SwarmState

pytestmark = pytest.mark.timeout(120)

SCENARIO = Path(__file__).resolve().parents[3] / "scenarios" / "thesis" / "3d-run1.toml"
ORIGIN = (-35.363261, 149.165230, 584.0)
DT = 0.005  # simulator step, s (RK4); every step is logged
END_S = 4.0
FIX_EVERY = 8  # steps: telemetry at 25 Hz, the service's default stream rate
PHASE = (6, 1, 2, 3, 0)  # steps: the aircraft do not report in step with one another
# Before each check every aircraft's telemetry is lost for a while: its last fix is then
# 50, 75, 110, 145 and 200 ms old (AGE steps; a check falls on a multiple of FIX_EVERY)
AGE = (10, 15, 22, 29, 40)
CHECK_S = (0.52, 1.0, 2.0, 2.52, 3.0, 3.52, 4.0)  # turning and climbing hard, then easing

# Telemetry quantisation (GLOBAL_POSITION_INT): lat / lon in 1e-7 deg, altitude in mm, so at
# most half a unit each: 5.55 mm north, 4.54 mm east (at -35.4 deg), 0.5 mm up.
POS_QUANT_M = math.sqrt(5.55e-3**2 + 4.54e-3**2 + 0.5e-3**2)
# velocity in cm/s on each axis: at most 0.5 cm/s each
VEL_QUANT_MPS = 0.5e-2 * math.sqrt(3.0)


@dataclass
class Check:
    step: int  # the control instant, as a simulator step
    last: NDArray[np.int64]  # (n,) step of each aircraft's last fix
    rec: TickRecord


def _dot_error(X: NDArray[np.float64], eX: float, Y: NDArray[np.float64], eY: float) -> float:
    """A bound of |X'.Y' - X.Y| for |X' - X| <= eX and unit Y, Y' with |Y' - Y| <= eY.

    X'.Y' - X.Y = (X' - X).Y' + X.(Y' - Y); the second splits into the part of X across Y,
    at most |X_perp| eY, and (X.Y)(Y.Y' - 1), where 0 <= 1 - Y.Y' = |Y' - Y|^2 / 2.
    """
    along = float(X @ Y)
    across = float(np.linalg.norm(X - along * Y))
    return eX + across * eY + abs(along) * eY * eY / 2.0


def last_fixes(step: int) -> NDArray[np.int64]:
    """(n,) the step of each aircraft's last fix at a check ``step``."""
    assert step % FIX_EVERY == 0
    out = step - np.array(AGE)
    assert np.all((out - np.array(PHASE)) % FIX_EVERY == 0)  # a step it reports at
    return out


def _upper_integral(x: NDArray[np.float64], s0: int, s1: int) -> float:
    """An upper bound of the integral of a smooth |x| >= 0 sampled every DT over steps s0..s1."""
    return float(np.sum(np.maximum(x[s0:s1], x[s0 + 1 : s1 + 1])) * DT)


def fly_late_telemetry(sc: Scenario, tr: Trajectory, engine: str) -> list[Check]:
    """Feed the service the run's telemetry and tick it at 25 Hz and at each check instant."""
    n = sc.n_agents
    ids = tuple(range(1, n + 1))
    replays = [TelemetryReplay([s], ORIGIN) for s in ids]  # each aircraft its own sender
    cfg = ServiceConfig(
        params=sc.params, waypoints_m=sc.waypoints_m, origin=ORIGIN, vehicles=ids,
        informed=frozenset(int(k) + 1 for k in np.flatnonzero(sc.informed)), engine=engine,
    )  # fmt: skip
    checks = [round(t / DT) for t in CHECK_S]
    links = MavLinks(["udpin:127.0.0.1:0"])  # no peer: the telemetry is handed over directly
    clock = [0.0]
    service = GuidanceService(cfg, links, make_adapter("ardupilot", "tecs"), lambda: clock[0])
    last = np.full(n, -1)
    out = []
    try:
        for step in range(tr.t.shape[0]):
            clock[0] = step * DT
            for k in range(n):
                if (step - PHASE[k]) % FIX_EVERY or any(0 <= c - step < AGE[k] for c in checks):
                    continue
                one = SwarmState(*(x[step, k : k + 1] for x in (tr.R, tr.T, tr.N, tr.B)),
                                 tr.u[step, k : k + 1])  # fmt: skip
                for m in replays[k].messages(one, clock[0]):
                    service.handle(m, clock[0])  # received at once: age 0 when sent
                last[k] = step
            if step in checks or step % FIX_EVERY == 0:
                rec = service.tick()
                if step in checks:
                    assert rec is not None
                    np.testing.assert_array_equal(last, last_fixes(step))
                    out.append(Check(step, last.copy(), rec))
    finally:
        links.close()
    return out


@dataclass
class Bounds:
    """Per-aircraft bounds (n,) of |estimate - truth| at a check instant."""

    R: NDArray[np.float64]
    u: NDArray[np.float64]
    T: NDArray[np.float64]
    N: NDArray[np.float64]
    B: NDArray[np.float64]
    a: NDArray[np.float64]
    r: NDArray[np.float64]
    q: NDArray[np.float64]


def bounds(sc: Scenario, tr: Trajectory, step: int, last: NDArray[np.int64]) -> Bounds:
    """How far the service's estimate may be from the truth at ``step``, given each aircraft's
    last fix at ``last``; h = age of that fix.

    The service holds R_fix + v_fix h (dead reckoning), and T, N, B, u of the last fix. With
    R' = uT, T' = rN + qB, N' = -rT, B' = -qT, u' = a (the simulator's model):

    * position: |R(t) - R_fix - v_fix h| <= 1/2 max|R''| h^2 with |R''| = sqrt(a^2 + u^2 w^2),
      w = sqrt(r^2 + q^2) (the ½ u r h² of a turning aircraft, with the climb and speed-up),
      plus the quantisation of the fix (POS_QUANT_M) and of the velocity times h;
    * speed: integral of |a| over the age, plus the velocity quantisation;
    * T: integral of w (first order in h: the service does not extrapolate the direction),
      plus e_q = 2 |dv| / u, the most a velocity quantised by |dv| turns its direction;
    * N, B: integral of |r|, |q|, plus the error of the service's own transport up to the fix:
      e_q for each of its first fix (the frame starts there) and its last (N is made normal
      to that T), e_q times the angle turned for the strip between the polygons of quantised
      and exact T samples on the unit sphere (transport round a loop turns by its area), and
      the holonomy of transporting along the chords between 25 Hz samples instead of along
      the curve: the area between each arc and its chord, |r q' - q r'| d^3 / 12 for fixes d
      apart (geodesic curvature (r q' - q r') / w^3 over an arc of w d).

    The controls (scheme none: sums of terms) are linear in speeds and in dot products X.Y of
    sums X (F, S, R_iT) with unit vectors Y of the frame: see :func:`_dot_error`, with X taken
    from the truth. |F' - F| <= sum_j L_ij (e_Ri + e_Rj), L the Lipschitz constant of
    g(r) R/r, max(|g/r|, |g'|) near r_ij; |S' - S| <= sum_j e_Tj.
    """
    n = sc.n_agents
    om = np.hypot(tr.r, tr.q)
    acc = np.hypot(tr.a, tr.u * om)
    r_dot = np.gradient(tr.r, DT, axis=0)
    q_dot = np.gradient(tr.q, DT, axis=0)
    kappa = np.abs(tr.r * q_dot - tr.q * r_dot)
    d = FIX_EVERY * DT
    e = {key: np.zeros(n) for key in ("R", "u", "T", "N", "B")}
    for j in range(n):
        s0 = int(last[j])
        h = (step - s0) * DT
        e_q = 2.0 * VEL_QUANT_MPS / float(np.min(tr.u[: step + 1, j]))
        turned = _upper_integral(om[:, j], 0, s0)
        holonomy = _upper_integral(kappa[:, j], 0, s0) * d**2 / 12.0
        transport = e_q * (2.0 + turned) + holonomy
        R_dd = float(np.max(acc[s0 : step + 1, j]))  # |R''| over the age
        e["R"][j] = 0.5 * R_dd * h * h + POS_QUANT_M + VEL_QUANT_MPS * h
        e["u"][j] = _upper_integral(np.abs(tr.a[:, j]), s0, step) + VEL_QUANT_MPS
        e["T"][j] = _upper_integral(om[:, j], s0, step) + e_q
        e["N"][j] = _upper_integral(np.abs(tr.r[:, j]), s0, step) + transport
        e["B"][j] = _upper_integral(np.abs(tr.q[:, j]), s0, step) + transport

    p, k, ag = sc.params, sc.params.gains, sc.params.agent
    R, T, N, B = tr.R[step], tr.T[step], tr.N[step], tr.B[step]
    D = R[:, None, :] - R[None, :, :]
    dist = np.linalg.norm(D, axis=2)
    adj = (dist <= ag.sensing_range) & ~np.eye(n, dtype=bool)
    # the estimate sees the same graph: no pair near the sensing range
    off = np.abs(dist - ag.sensing_range)[~np.eye(n, dtype=bool)]
    assert np.all(off > 2 * e["R"].max())
    scale = gain_scale(adj.sum(axis=1).astype(float), n)
    target = sc.waypoints_m[0]
    bound = {key: np.zeros(n) for key in ("a", "r", "q")}
    for i in range(n):
        js = np.flatnonzero(adj[i])
        eRij = e["R"][i] + e["R"][js]
        lip = []
        for jj, eij in zip(js, eRij, strict=True):
            rho = np.linspace(dist[i, jj] - eij, dist[i, jj] + eij, 41)
            G = g_over_r(rho, k.apf_a, p.apf_b, k.apf_c, ag.wingspan)
            dG = (p.apf_b * 2.0 * (rho - ag.wingspan) / k.apf_c
                  * np.exp(-((rho - ag.wingspan) ** 2) / k.apf_c))  # fmt: skip
            lip.append(float(np.max(np.maximum(np.abs(G), np.abs(G + rho * dG)))))
        F = np.sum(g_over_r(dist[i, js], k.apf_a, p.apf_b, k.apf_c, ag.wingspan)[:, None]
                   * D[i, js], axis=0)  # fmt: skip
        eF = float(np.sum(np.array(lip) * eRij))
        S = np.sum(T[js], axis=0)
        eS = float(np.sum(e["T"][js]))
        inf = bool(sc.informed[i])
        RT = R[i] - target if inf else np.zeros(3)
        eRT = float(e["R"][i]) if inf else 0.0
        s = float(scale[i])
        eT, eN, eB = e["T"][i], e["N"][i], e["B"][i]
        bound["a"][i] = (
            k.kc1 * s * float(np.sum(e["u"][i] + e["u"][js]))
            + k.kp1 * s * _dot_error(F, eF, T[i], eT)
            + k.ko1 * _dot_error(RT, eRT, T[i], eT)
            + k.kd * e["u"][i]
        )
        for key, kc, kp, ko, Y, eY in (("r", k.kc2, k.kp2, k.ko2, N[i], eN),
                                       ("q", k.kc3, k.kp3, k.ko3, B[i], eB)):  # fmt: skip
            bound[key][i] = (kc * s * _dot_error(S, eS, Y, eY)
                             + kp * s * _dot_error(F, eF, Y, eY)
                             + ko * _dot_error(RT, eRT, Y, eY))  # fmt: skip
    return Bounds(**e, **bound)


@pytest.fixture(scope="module")
def truth() -> tuple[Scenario, Trajectory]:
    sc = load_scenario(SCENARIO)
    # the bounds take the controls as plain sums of their terms, and the first waypoint
    assert sc.model == "3d"
    assert sc.params.saturation.scheme == "none"
    assert not sc.params.extensions.active
    tr = simulate(sc.problem(), sc.initial, DT, END_S, log_every=1)
    assert np.all(tr.waypoint_index == 0)
    return sc, tr


def _norms(x: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.linalg.norm(x, axis=-1)


@pytest.mark.parametrize("engine", ["reference", "kernel"])
def test_the_service_on_late_telemetry_matches_the_simulators_truth(truth, engine):
    sc, tr = truth
    checks = fly_late_telemetry(sc, tr, engine)
    assert len(checks) == len(CHECK_S)
    for c in checks:
        rec, st, k = c.rec, c.rec.state, c.step
        np.testing.assert_allclose(rec.link_age_s, np.array(AGE) * DT, rtol=0, atol=1e-9)
        assert rec.active.all()
        b = bounds(sc, tr, k, c.last)
        where = f"{engine} t={k * DT:.3f}s"
        assert np.all(_norms(st.R - tr.R[k]) <= b.R), (where, _norms(st.R - tr.R[k]), b.R)
        assert np.all(np.abs(st.u - tr.u[k]) <= b.u), (where, st.u - tr.u[k], b.u)
        for key in ("T", "N", "B"):
            err = _norms(getattr(st, key) - getattr(tr, key)[k])
            assert np.all(err <= getattr(b, key)), (where, key, err, getattr(b, key))
        # the frames are orthonormal and right-handed
        for x, y in ((st.T, st.T), (st.N, st.N), (st.B, st.B)):
            np.testing.assert_allclose(np.einsum("ij,ij->i", x, y), 1.0, rtol=0, atol=1e-12)
        for x, y in ((st.T, st.N), (st.T, st.B), (st.N, st.B)):
            np.testing.assert_allclose(np.einsum("ij,ij->i", x, y), 0.0, rtol=0, atol=1e-12)
        np.testing.assert_allclose(np.cross(st.T, st.N), st.B, rtol=0, atol=1e-12)
        # the same graph, and the simulator's own controls within the bounds
        np.testing.assert_array_equal(rec.degree, np.full(sc.n_agents, sc.n_agents - 1.0))
        for key in ("a", "r", "q"):
            err = np.abs(getattr(rec, key) - getattr(tr, key)[k])
            assert np.all(err <= getattr(b, key)), (where, key, err, getattr(b, key))


def wrong_estimates(sc: Scenario, tr: Trajectory, step: int) -> dict[str, bool]:
    """For each way of getting the estimate wrong: would it put some aircraft outside the
    bounds at ``step``?"""
    n = sc.n_agents
    last = last_fixes(step)
    b = bounds(sc, tr, step, last)
    rows = np.arange(n)
    R0, T0, u0 = tr.R[last, rows], tr.T[last, rows], tr.u[last, rows]
    h = ((step - last) * DT)[:, None]
    st = tr.state_at(step)
    target, inf, p = sc.waypoints_m[0], sc.informed, sc.params
    swapped = compute_controls(SwarmState(st.R, st.T, st.B, st.N, st.u), target, inf, p)
    flipped = compute_controls(SwarmState(st.R, st.T, -st.N, -st.B, st.u), target, inf, p)
    _, N_up, _ = initial_frame(T0)

    def out(err: NDArray[np.float64], bound: NDArray[np.float64]) -> bool:
        return bool(np.any(err > bound))

    return {
        "no dead reckoning": out(_norms(R0 - st.R), b.R),
        "dead reckoning backwards": out(_norms(R0 - u0[:, None] * T0 * h - st.R), b.R),
        # frames started afresh (B = up) at every fix instead of carried by transport
        "frames not transported": out(_norms(N_up - st.N), b.N),
        "vertical speed sign (NED as ENU)": out(_norms(T0 * [1.0, 1.0, -1.0] - st.T), b.T),
        "N and B swapped (frame)": out(_norms(st.B - st.N), b.N),
        "N and B swapped (r)": out(np.abs(swapped.r - tr.r[step]), b.r),
        "N and B swapped (q)": out(np.abs(swapped.q - tr.q[step]), b.q),
        "N, B half a turn about T (r)": out(np.abs(flipped.r - tr.r[step]), b.r),
        "N, B half a turn about T (q)": out(np.abs(flipped.q - tr.q[step]), b.q),
        "sign of a": out(2.0 * np.abs(tr.a[step]), b.a),
        "sign of r": out(2.0 * np.abs(tr.r[step]), b.r),
        "sign of q": out(2.0 * np.abs(tr.q[step]), b.q),
    }


def test_those_bounds_are_tight_enough_to_see_a_wrong_estimate(truth):
    """Each mistake would put some aircraft outside the bounds the test above holds the service
    to: at every check, or (marked) at one check at least."""
    sc, tr = truth
    seen = [wrong_estimates(sc, tr, round(t / DT)) for t in CHECK_S]
    # frames started afresh differ from transported ones once the swarm has turned and
    # climbed (after 0.5 s); |a| exceeds the bound only in the first second, while the
    # aircraft still change speed hard
    some = {"frames not transported", "sign of a"}
    for key in seen[0]:
        hits = [x[key] for x in seen]
        assert any(hits) if key in some else all(hits), (key, hits)
