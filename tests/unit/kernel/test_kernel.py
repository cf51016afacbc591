"""The compiled kernel against the reference simulator and control law."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_guidance import graph, kernel, kernel_cells
from swarm_guidance.control import compute_controls
from swarm_guidance.energy import energy
from swarm_guidance.graph import pairs_direct
from swarm_guidance.kernel import kernel_controls, simulate_fast
from swarm_guidance.params import TERMS, AgentParams, ControllerParams, Gains, Saturation
from swarm_guidance.scenario import Scenario, load_scenario, scenario_from_dict
from swarm_guidance.service.setpoints import VehicleLimits
from swarm_guidance.simulate import Trajectory, simulate
from swarm_guidance.state import SwarmState, frame_from_heading

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"
SCENARIOS = sorted(p.stem for p in THESIS.glob("*.toml"))
POS_TOL_M = 1e-9  # issue 6: max position difference after 1 s of simulated time


def _compare(ref: Trajectory, got: Trajectory) -> None:
    assert got.t.shape == ref.t.shape
    np.testing.assert_array_equal(got.t, ref.t)
    assert float(np.max(np.abs(got.R - ref.R))) <= POS_TOL_M
    for k in ("T", "N", "B"):
        np.testing.assert_allclose(getattr(got, k), getattr(ref, k), rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.u, ref.u, rtol=0, atol=1e-10)
    for k in ("a", "r", "q", "terms_a", "terms_r", "terms_q"):
        np.testing.assert_allclose(getattr(got, k), getattr(ref, k), rtol=1e-9, atol=1e-10)
    np.testing.assert_array_equal(got.waypoint_index, ref.waypoint_index)
    np.testing.assert_array_equal(got.waypoint_times, ref.waypoint_times)
    for k in ("V", "K_", "J_H", "J_F", "J_T", "lambda2"):
        np.testing.assert_allclose(getattr(got, k), getattr(ref, k), rtol=1e-9, atol=1e-9)
    assert got.min_distance_step == pytest.approx(ref.min_distance_step, rel=1e-12)
    for k in ("max_abs_a_step", "max_abs_r_step", "max_abs_q_step"):
        assert getattr(got, k) == pytest.approx(getattr(ref, k), rel=1e-9, abs=1e-12)


@pytest.mark.parametrize("name", SCENARIOS)
def test_kernel_equals_reference_after_one_second(name):
    sc = load_scenario(THESIS / f"{name}.toml")
    ref = simulate(sc.problem(), sc.initial, sc.dt, 1.0, sc.log_every)
    got = simulate_fast(sc.problem(), sc.initial, sc.dt, 1.0, sc.log_every)
    _compare(ref, got)


def test_every_thesis_scenario_is_covered():
    from swarm_guidance.report import THESIS_RUNS

    assert sorted(SCENARIOS) == sorted(THESIS_RUNS)


def _compact_3d(n_agents: int, r_sen: float, scheme: str = "none", **sat) -> Scenario:
    """n agents on rings about 20 m apart in three layers: a dense graph of a large swarm."""
    per = n_agents // 3
    counts, radii, alts, phases = [], [], [], []
    for layer in range(3):
        left = per if layer < 2 else n_agents - 2 * per
        ring, k = 0, 0
        while left > 0:
            c = min(left, max(1, int(2 * math.pi * (15.0 + 20.0 * ring) / 20.0)))
            counts.append(c)
            radii.append(15.0 + 20.0 * ring)
            alts.append(1000.0 + 20.0 * layer)
            phases.append(7.0 * k + 11.0 * layer)
            left -= c
            ring += 1
            k += 1
    data = {
        "model": "3d", "dt": 0.002, "duration": 1.0, "log_every": 25,
        "agent": {"sensing_range": r_sen},
        "gains": {"kc1": 6.0, "kp1": 0.08, "ko1": 0.006, "kd": 12.0, "kc2": 6.0, "kp2": 0.01,
                  "ko2": 0.001, "kc3": 6.0, "kp3": 0.01, "ko3": 0.001, "apf_a": 2.0,
                  "apf_c": 40.0},
        "saturation": {"scheme": scheme, **sat},
        "mission": {"waypoints": [[500.0, 500.0, 1400.0], [900.0, 700.0, 1200.0]]},
        "initial": {"kind": "rings", "counts": counts, "radii": radii, "altitudes": alts,
                    "phases_deg": phases, "radius_jitter": 2.0, "altitude_jitter": 3.0,
                    "informed": list(range(1, n_agents + 1, 4))},
    }  # fmt: skip
    return scenario_from_dict(data)


@pytest.mark.parametrize(
    ("threads", "skin_m", "scheme"),
    [(1, None, "none"), (2, None, "pre"), (2, 0.3, "progressive"), (1, 0.3, "post")],
)
def test_large_swarm_verlet_list_and_cores_equal_reference(threads, skin_m, scheme):
    """250 agents: the half Verlet list (rebuilt every few steps with a 0.3 m skin), one or
    two cores, 3D saturation schemes; positions within 1e-9 m of the reference."""
    sc = _compact_3d(250, 60.0, scheme)
    dur = 0.4
    ref = simulate(sc.problem(), sc.initial, sc.dt, dur, sc.log_every)
    got = simulate_fast(sc.problem(), sc.initial, sc.dt, dur, sc.log_every, threads=threads,
                        skin_m=skin_m)  # fmt: skip
    _compare(ref, got)
    assert ref.min_distance_step < 25.0  # a dense swarm: the repulsive APF is active
    if skin_m is not None:
        assert got.extra["verlet_builds"] >= 3  # the list was rebuilt during the run


def _small(n_agents: int, model: str, scheme: str) -> Scenario:
    """A small swarm on two rings (one plane in 2D, two layers in 3D) with sensing range 60 m,
    so that part of the pairs is out of range, and limits low enough for the saturation
    scheme to clip."""
    inner = n_agents // 3
    counts = [inner, n_agents - inner]
    alts = [0.0, 0.0] if model == "2d" else [1000.0, 1030.0]
    wps = [[300.0, 200.0], [500.0, 400.0]] if model == "2d" else [[300.0, 200.0, 1100.0],
                                                                   [500.0, 400.0, 1000.0]]
    gains = {"kc1": 6.0, "kp1": 0.08, "ko1": 0.006, "kd": 12.0, "kc2": 6.0, "kp2": 0.01,
             "ko2": 0.001, "apf_a": 2.0, "apf_c": 40.0}
    if model == "3d":
        gains |= {"kc3": 6.0, "kp3": 0.01, "ko3": 0.001}
    data = {
        "model": model, "dt": 0.002, "duration": 1.0, "log_every": 25,
        "agent": {"sensing_range": 60.0, "max_accel": 1.0, "max_yaw_rate": 0.3,
                  "max_pitch_rate": 0.3},
        "gains": gains,
        "saturation": {"scheme": scheme},
        "mission": {"waypoints": wps},
        "initial": {"kind": "rings", "counts": counts, "radii": [25.0, 55.0], "altitudes": alts,
                    "phases_deg": [0.0, 13.0], "radius_jitter": 2.0,
                    "informed": list(range(1, n_agents + 1, 3))},
    }  # fmt: skip
    if model == "3d":
        data["initial"]["altitude_jitter"] = 3.0
    return scenario_from_dict(data)


@pytest.mark.parametrize("scheme", ["none", "post", "pre", "progressive"])
@pytest.mark.parametrize(("n_agents", "model"), [(17, "2d"), (kernel.DIRECT_MAX_AGENTS, "3d")])
def test_small_swarm_direct_pass_equals_reference(n_agents, model, scheme):
    """Up to DIRECT_MAX_AGENTS agents the pair sums run on all pairs without a scatter
    (kernel._direct): positions within 1e-9 m of the reference after 1 s, 2D and 3D, every
    saturation scheme, with pairs both in and out of range and the limits reached."""
    sc = _small(n_agents, model, scheme)
    ref = simulate(sc.problem(), sc.initial, sc.dt, 1.0, sc.log_every)
    got = simulate_fast(sc.problem(), sc.initial, sc.dt, 1.0, sc.log_every)
    _compare(ref, got)
    assert got.extra["verlet_builds"] == 0  # the direct path
    pairs = n_agents * (n_agents - 1) // 2
    assert 0 < graph.pairs_direct(sc.initial.R, 60.0).shape[0] < pairs
    ua = sc.params.limits[0]
    if scheme == "none":
        assert ref.max_abs_a_step > ua  # unsaturated, the law exceeds the limit
    else:
        assert ref.max_abs_a_step <= ua * (1.0 + 1e-12)


def test_large_swarm_diagnostics_equal_the_reference_functions():
    """Above graph.DENSE_LAMBDA2_MAX agents V and its parts are compiled over cell-list
    pairs and λ2 is the sparse solve, warm-started: each sample as energy() and lambda2()
    alone give it."""
    n = graph.DENSE_LAMBDA2_MAX + 50
    sc = _compact_3d(n, 60.0)
    tr = simulate_fast(sc.problem(), sc.initial, sc.dt, 0.3, 25)
    assert tr.t.shape[0] == 7
    for k in range(tr.t.shape[0]):
        st = tr.state_at(k)
        pairs = pairs_direct(st.R, 60.0)
        e = energy(st, sc.waypoints_m[tr.waypoint_index[k]], sc.informed, sc.params, pairs)
        for key, want in (("V", e.V), ("K_", e.K), ("J_H", e.J_H), ("J_F", e.J_F),
                          ("J_T", e.J_T)):  # fmt: skip
            assert getattr(tr, key)[k] == pytest.approx(want, rel=1e-9, abs=1e-9)  # as _compare
        assert tr.lambda2[k] == pytest.approx(graph.lambda2(n, pairs), rel=1e-10)
    assert tr.lambda2[0] > 0.5  # connected


def test_waypoint_switching_and_last_waypoint_time_equal_reference():
    """A mission whose waypoints lie just ahead of an informed agent: both switch the same step."""
    sc = load_scenario(THESIS / "3d-run1.toml")
    i = int(np.flatnonzero(sc.informed)[0])
    ahead = sc.initial.R[i] + 10.0 * sc.initial.T[i]
    wps = np.stack([sc.initial.R[i] + 25.0 * sc.initial.T[i], ahead + 20.0 * sc.initial.T[i]])
    sc = replace(sc, waypoints_m=wps)
    ref = simulate(sc.problem(), sc.initial, sc.dt, 1.5, 10)
    got = simulate_fast(sc.problem(), sc.initial, sc.dt, 1.5, 10)
    assert not np.isnan(ref.waypoint_times).any()  # both waypoints reached within the run
    _compare(ref, got)


def test_progress_is_reported_and_does_not_change_the_result():
    sc = load_scenario(THESIS / "2d-run1.toml")
    calls: list[tuple[int, int]] = []
    a = simulate_fast(sc.problem(), sc.initial, sc.dt, 0.5, 7, lambda s, n: calls.append((s, n)))
    b = simulate_fast(sc.problem(), sc.initial, sc.dt, 0.5, 7)
    assert calls[-1] == (500, 500)
    assert len(calls) > 10
    np.testing.assert_array_equal(a.R, b.R)
    np.testing.assert_array_equal(a.t, b.t)


def test_bad_arguments_are_rejected():
    sc = load_scenario(THESIS / "2d-run1.toml")
    with pytest.raises(ValueError, match="at least one step"):
        simulate_fast(sc.problem(), sc.initial, sc.dt, 0.0, 10)
    with pytest.raises(ValueError, match="skin"):
        simulate_fast(sc.problem(), sc.initial, sc.dt, 0.1, 10, skin_m=0.0)
    with pytest.raises(ValueError, match="neighbour method"):
        kernel_controls(sc.initial, sc.waypoints_m[0], sc.informed, sc.params,
                        neighbour_method="nope")  # fmt: skip


# ------------------------------------------------------------------ per-tick controls


@st.composite
def controller_cases(draw: st.DrawFn):
    n = draw(st.integers(1, 90))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    spread = draw(st.sampled_from([10.0, 60.0, 300.0]))
    model = draw(st.sampled_from(["2d", "3d"]))
    R = rng.uniform(-spread, spread, (n, 3))
    pitch = rng.uniform(-0.5, 0.5, n) if model == "3d" else np.zeros(n)
    if model == "2d":
        R[:, 2] = 0.0
    T, N, B = frame_from_heading(rng.uniform(-np.pi, np.pi, n), pitch)
    state = SwarmState(R, T, N, B, rng.uniform(5.0, 20.0, n))
    scheme = draw(st.sampled_from(["none", "post", "pre", "progressive"]))
    w = rng.uniform(0.0, 1.0, 4)
    sat = Saturation(
        scheme=scheme,
        shares=tuple(float(v) for v in w / w.sum()),  # type: ignore[arg-type]
        priority=tuple(draw(st.permutations(TERMS))),
        order=tuple(draw(st.permutations(TERMS))),
    )
    g = {k: float(rng.uniform(0.0, 8.0)) for k in ("kc1", "kd", "kc2", "kc3")}
    g |= {k: float(rng.uniform(0.0, 0.2)) for k in ("kp1", "ko1", "kp2", "ko2", "kp3", "ko3")}
    agent = AgentParams(sensing_range=draw(st.sampled_from([30.0, 80.0, 150.0])),
                        max_accel=float(rng.uniform(0.5, 5.0)))  # fmt: skip
    params = ControllerParams(agent=agent, gains=Gains(**g, apf_c=40.0), saturation=sat,
                              model=model)  # fmt: skip
    informed = rng.uniform(size=n) < 0.4
    target = rng.uniform(-400, 400, 3)
    return state, target, informed, params


@settings(max_examples=150, deadline=None)
@given(controller_cases())
def test_kernel_controls_equal_compute_controls(case):
    state, target, informed, params = case
    ref = compute_controls(state, target, informed, params)
    got = kernel_controls(state, target, informed, params)
    np.testing.assert_array_equal(got.pairs, ref.pairs)
    np.testing.assert_array_equal(got.degree, ref.degree)
    for k in ("a", "r", "q", "terms_a", "terms_r", "terms_q"):
        np.testing.assert_allclose(getattr(got, k), getattr(ref, k), rtol=1e-10, atol=1e-12)


def test_kernel_controls_use_given_pairs_as_given():
    """Given pairs are used as they are (no distance test), as compute_controls does."""
    rng = np.random.default_rng(5)
    n = 12
    T, N, B = frame_from_heading(rng.uniform(-3, 3, n), np.zeros(n))
    state = SwarmState(rng.uniform(-300, 300, (n, 3)), T, N, B, np.full(n, 10.0))
    params = ControllerParams(agent=AgentParams(sensing_range=30.0), model="2d")
    pairs = pairs_direct(state.R, 1000.0)
    informed = np.zeros(n, dtype=bool)
    informed[0] = True
    ref = compute_controls(state, np.zeros(3), informed, params, pairs=pairs)
    got = kernel_controls(state, np.zeros(3), informed, params, pairs=pairs)
    assert ref.pairs.shape[0] == n * (n - 1) // 2
    for k in ("a", "r", "q", "terms_a", "terms_r", "terms_q", "degree"):
        np.testing.assert_allclose(getattr(got, k), getattr(ref, k), rtol=1e-10, atol=1e-12)


def test_result_does_not_depend_on_the_number_of_cores_or_progress_pieces():
    """The pair sums are grouped the same way on one core or two, in one call or many."""
    sc = _compact_3d(250, 60.0, "post")
    one = simulate_fast(sc.problem(), sc.initial, sc.dt, 0.2, 5, threads=1)
    two = simulate_fast(sc.problem(), sc.initial, sc.dt, 0.2, 5, threads=2,
                        progress=lambda s, n: None)  # fmt: skip
    for k in ("R", "T", "u", "a", "r", "q", "terms_a", "terms_r", "terms_q"):
        np.testing.assert_array_equal(getattr(one, k), getattr(two, k))
    assert one.min_distance_step == two.min_distance_step


def test_spec_10_extensions_are_refused_not_ignored():
    """The kernel computes the thesis law: parameters with an extension on are an error."""
    from swarm_guidance.params import Extensions

    sc = load_scenario(THESIS / "2d-run1.toml")
    params = replace(sc.params, extensions=Extensions(apf_deadband_m=1.0))
    problem = replace(sc.problem(), params=params)
    with pytest.raises(ValueError, match="thesis law only"):
        simulate_fast(problem, sc.initial, sc.dt, 0.1, 10)
    with pytest.raises(ValueError, match="thesis law only"):
        kernel_controls(sc.initial, sc.waypoints_m[0], sc.informed, params)


@pytest.mark.parametrize("log_every", [10, 400])
def test_dense_lambda2_reused_only_for_the_same_graph(log_every):
    """Dense diagnostics solve λ2 again only where the graph changed from the previous
    logged sample: every sample's λ2 is still graph.lambda2 of its own graph, on a run whose
    graph both changes and stays the same between samples (and one with fewer samples than
    kernel.DIAG_BLOCKS)."""
    sc = load_scenario(THESIS / "3d-run2.toml")
    tr = simulate_fast(sc.problem(), sc.initial, sc.dt, 4.0, log_every)
    graphs = [pairs_direct(tr.R[k], sc.params.agent.sensing_range) for k in range(tr.t.shape[0])]
    same = [np.array_equal(a, b) for a, b in itertools.pairwise(graphs)]
    if log_every == 10:
        assert any(same)
        assert not all(same)
    else:
        assert tr.t.shape[0] < kernel.DIAG_BLOCKS
    for k, pairs in enumerate(graphs):
        assert tr.lambda2[k] == pytest.approx(graph.lambda2(sc.n_agents, pairs), rel=1e-10)


def test_small_swarm_diagnostics_beside_the_loop_equal_those_after_it():
    """With a second core a small swarm's λ2 and V are computed beside the loop, piece by
    piece (kernel.DIAG_PIECES); on one core after it. The same values, bit for bit."""
    sc = load_scenario(THESIS / "3d-run2.toml")
    one = simulate_fast(sc.problem(), sc.initial, sc.dt, 0.6, 5, threads=1)
    two = simulate_fast(sc.problem(), sc.initial, sc.dt, 0.6, 5, threads=2)
    assert one.t.shape[0] > 2 * kernel.DIAG_PIECES
    for k in ("R", "u", "lambda2", "V", "K_", "J_H", "J_F", "J_T"):
        np.testing.assert_array_equal(getattr(one, k), getattr(two, k))


def test_smallest_neighbour_distance_by_integer_minimum():
    """kernel._min_neighbour_d2 (the pair passes' smallest neighbour d2) compares bit
    patterns as integers: the float minimum of the squared distances within the radius (zero
    and the smallest subnormal included), inf for an empty buffer or none within."""
    rng = np.random.default_rng(8)
    v = rng.uniform(0.0, 3600.0, 1000)
    v[[17, 400]] = [0.0, 5e-324]
    assert kernel._min_neighbour_d2(v[:0], 1e9) == np.inf
    for w in (1, 3, 17, 18, 401, 1000):
        assert kernel._min_neighbour_d2(v[:w], 1e9) == float(v[:w].min())
    d2 = rng.uniform(0.0, 5000.0, 990)
    d2[::9] = np.nan
    for rs2 in (0.0, 100.0, 3600.0, 1e9):
        inside = d2[d2 <= rs2]
        want = float(inside.min()) if inside.size else np.inf
        assert kernel._min_neighbour_d2(d2, rs2) == want


def _read_only(a):
    out = np.array(a)
    out.flags.writeable = False
    return out


def test_read_only_inputs_reach_the_code_compiled_for_writable_ones():
    """numba types a read-only array apart from a writable one, so a read-only input would
    compile every function it reaches once more. A mission's waypoints are read-only: the
    service's warm-up (given them) and its ticks (given a copy) compiled the law twice, the
    second time in the first tick that commanded a vehicle (a stall of 1.7-3.3 s with a cold
    cache, against ArduPlane SITL). The kernel's entry points hand the compiled code writable
    arrays, so the same inputs read-only add no compiled version, and give the same result."""
    sc = load_scenario(THESIS / "3d-run2.toml")
    prob = sc.problem()
    st = sc.initial
    target = np.array(prob.waypoints_m[0], dtype=np.float64)
    inf = np.array(prob.informed)
    wrapped = (kernel._agents, kernel._node_parts, kernel._energy_pairs, kernel._setpoints,
               kernel._run, kernel._given_pairs, kernel._diagnostics_dense,
               kernel_cells.half_list)
    c = kernel_controls(st, target, inf, sc.params)
    cp = kernel_controls(st, target, inf, sc.params, pairs=c.pairs)
    e = kernel.kernel_energy(st, target, inf, sc.params, c.pairs)
    lim = VehicleLimits()
    sp = kernel.kernel_setpoints(c.a, c.r, c.q, st.T, st.N, st.B, st.u, st.R, st.u, lim)
    t1 = simulate_fast(prob, st, sc.dt, 0.02, 5)
    kernel.diagnostics(t1, prob)
    before = {f: len(f.signatures) for f in wrapped}
    ro_state = SwarmState(*(_read_only(getattr(st, k)) for k in ("R", "T", "N", "B", "u")))
    c2 = kernel_controls(ro_state, _read_only(target), _read_only(inf), sc.params)
    cp2 = kernel_controls(ro_state, _read_only(target), _read_only(inf), sc.params,
                          pairs=_read_only(c.pairs))
    e2 = kernel.kernel_energy(ro_state, _read_only(target), _read_only(inf), sc.params,
                              _read_only(c.pairs))
    sp2 = kernel.kernel_setpoints(*(_read_only(v) for v in (c.a, c.r, c.q, st.T, st.N, st.B,
                                                             st.u, st.R, st.u)), lim)
    ro_prob = replace(prob, waypoints_m=_read_only(prob.waypoints_m),
                      informed=_read_only(prob.informed))
    t2 = simulate_fast(ro_prob, st, sc.dt, 0.02, 5)
    t3 = replace(t1, R=_read_only(t1.R), T=_read_only(t1.T), u=_read_only(t1.u))
    kernel.diagnostics(t3, ro_prob)
    assert {f: len(f.signatures) for f in wrapped} == before
    for k in ("a", "r", "q"):
        assert np.array_equal(getattr(c, k), getattr(c2, k))
        assert np.array_equal(getattr(cp, k), getattr(cp2, k))
    assert e == e2
    assert np.array_equal(sp.bank_rad, sp2.bank_rad)
    assert np.array_equal(t1.R, t2.R)
    assert np.array_equal(t1.V, t3.V)
    assert np.array_equal(t1.lambda2, t3.lambda2)
