"""Agents joining and leaving in flight (docs/design/law.md §10.5): [[events]] in scenarios; an
absent agent is out of the graph, the law, the gain function's counts and the criteria."""

import tomllib

import numpy as np
import pytest

from swarm_guidance.control import compute_controls
from swarm_guidance.errors import ScenarioError
from swarm_guidance.evaluation import evaluate, summary
from swarm_guidance.kernel import simulate_fast
from swarm_guidance.runner import choose_engine, run, write
from swarm_guidance.scenario import load_scenario, scenario_from_dict
from swarm_guidance.simulate import Trajectory, simulate
from tests.unit.swarm_guidance.helpers import six_agent_toml

BASE = six_agent_toml("events", 2.0, "[400.0, 400.0]")

EVENTS = """
[[events]]
time = 0.5
kind = "leave"
agent = 2
[[events]]
time = 1.0
kind = "join"
agent = 7
position = [0.0, -100.0]
heading_deg = 90.0
speed = 11.0
informed = true
[[events]]
time = 1.5
kind = "join"
agent = 2
position = [100.0, 0.0]
"""


def _sc(extra: str = EVENTS):
    return scenario_from_dict(tomllib.loads(BASE + extra))


def test_events_are_read_and_new_agents_take_the_next_numbers():
    sc = _sc()
    assert sc.n_agents == 7
    assert sc.present is not None
    assert sc.present.tolist() == [True] * 6 + [False]
    assert sc.informed.tolist() == [True, False, False, False, True, False, True]
    kinds = [(e.time_s, e.kind, e.agent) for e in sc.events]
    assert kinds == [(0.5, "leave", 1), (1.0, "join", 6), (1.5, "join", 1)]
    join = sc.events[1].state
    assert join is not None
    np.testing.assert_array_equal(join.R, [[0.0, -100.0, 0.0]])
    np.testing.assert_allclose(join.T, [[0.0, 1.0, 0.0]], atol=1e-15)
    assert join.u.tolist() == [11.0]
    np.testing.assert_array_equal(sc.initial.R[6], [0.0, -100.0, 0.0])  # its slot, waiting


def test_a_leaving_agent_is_out_of_the_graph_and_the_law():
    sc = _sc()
    tr = simulate(sc.problem(), sc.initial, sc.dt, sc.duration, sc.log_every)
    assert tr.present is not None
    k_leave, k_join7, k_join2 = 50, 100, 150
    assert tr.present[k_leave - 1, 1]
    assert not tr.present[k_leave, 1]
    assert not tr.present[k_join7 - 1, 6]
    assert tr.present[k_join7, 6]
    assert tr.present[k_join2, 1]
    # While away, agent 2 stands still with zero controls ...
    np.testing.assert_array_equal(tr.R[k_leave, 1], tr.R[k_join2 - 1, 1])
    assert np.all(tr.a[k_leave:k_join2, 1] == 0.0)
    # ... and the others' controls are the law on the five in the air (N = 5).
    k = 80
    here = np.flatnonzero(tr.present[k])
    assert here.tolist() == [0, 2, 3, 4, 5]
    st = tr.state_at(k)
    from swarm_guidance.simulate import _subset

    c = compute_controls(_subset(st, here), sc.waypoints_m[0], sc.informed[here], sc.params)
    np.testing.assert_allclose(tr.a[k, here], c.a, rtol=0, atol=1e-12)
    np.testing.assert_allclose(tr.r[k, here], c.r, rtol=0, atol=1e-12)
    # The joining agents start from the state the events give.
    np.testing.assert_array_equal(tr.R[k_join7, 6], [0.0, -100.0, 0.0])
    np.testing.assert_array_equal(tr.R[k_join2, 1], [100.0, 0.0, 0.0])
    assert tr.u[k_join7, 6] == 11.0


def test_the_criteria_count_only_the_agents_in_the_air():
    # Agent 7 waits, before it joins, exactly where agent 1 starts: were it counted, pair
    # (1, 7) would be a collision at t = 0.
    sc = _sc(EVENTS.replace("position = [0.0, -100.0]", "position = [40.0, 0.0]"))
    np.testing.assert_array_equal(sc.initial.R[6], sc.initial.R[0])
    tr = simulate(sc.problem(), sc.initial, sc.dt, 0.8, 1)
    crit = evaluate(tr, sc.params)
    assert crit[0].passed
    summ = summary(tr, sc.params, crit)
    assert len(summ["nearest_neighbour_end"]) == 5  # agent 2 has left, 7 not yet come


def test_a_run_with_events_writes_its_records_and_figures(tmp_path):
    sc = _sc()
    res = run(sc)
    assert res.summary["engine"] == "reference"
    write(res, tmp_path)
    back = Trajectory.load(str(tmp_path / "trajectory.npz"))
    assert back.present is not None
    np.testing.assert_array_equal(back.present, res.trajectory.present)
    assert (tmp_path / "figures" / "trajectories.png").exists()


def test_the_kernel_refuses_events():
    sc = _sc()
    with pytest.raises(ValueError, match="joining or leaving"):
        simulate_fast(sc.problem(), sc.initial, sc.dt, 0.1, 1)
    with pytest.raises(ValueError, match="events"):
        choose_engine(sc, "kernel")


@pytest.mark.parametrize(
    ("extra", "field", "what"),
    [
        ('[[events]]\ntime = 0.5\nkind = "leave"\nagent = 7\n', "events[0].agent",
         "not in the air"),
        ('[[events]]\ntime = 0.5\nkind = "join"\nagent = 3\nposition = [0.0, 0.0]\n',
         "events[0].agent", "already in the air"),
        ('[[events]]\ntime = 0.5\nkind = "join"\nagent = 8\nposition = [0.0, 0.0]\n',
         "events[0].agent", "numbers after 6"),
        ('[[events]]\ntime = 0.5\nkind = "join"\nagent = 7\n', "events[0].position",
         "required"),
        ('[[events]]\ntime = 0.5\nkind = "land"\nagent = 2\n', "events[0].kind", "'join'"),
        ('[[events]]\ntime = 9.0\nkind = "leave"\nagent = 2\n', "events[0].time", "[0, 2.0]"),
        ('[[events]]\nkind = "leave"\nagent = 2\n', "events[0].time", "required"),
        ('[[events]]\ntime = 0.5\nkind = "leave"\nagent = 2\nspeed = 3.0\n',
         "events[0].speed", "only time, kind, agent"),
        ('[[events]]\ntime = 0.5\nkind = "leave"\nagent = 2\n[[events]]\ntime = 0.7\n'
         'kind = "join"\nagent = 2\nposition = [0.0, 0.0]\ninformed = true\n',
         "events[1].informed", "new to the run"),
        ('[[events]]\ntime = 0.5\nkind = "leave"\nagent = 2\nwhen = 3\n', "events[0].when",
         "unknown key"),
    ],
    ids=["leave-absent", "join-present", "skips-a-number", "no-position", "kind", "late",
         "no-time", "leave-extra", "rejoin-informed", "unknown"],
)  # fmt: skip
def test_event_errors_name_file_and_field(tmp_path, extra, field, what):
    path = tmp_path / "bad.toml"
    path.write_text(BASE + extra)
    with pytest.raises(ScenarioError) as e:
        load_scenario(path)
    assert e.value.field == field
    assert str(path) in str(e.value)
    assert what in str(e.value)
