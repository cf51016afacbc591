"""The pilot has the last word: the service against flight_sim aircraft, with a ground station
on each aircraft's own ground-station link (real UDP sockets, real pymavlink), in lock-step.

A mode change by the ground station ends the service's control of that vehicle for the rest of
the run and is never undone; at the end that vehicle stays in the pilot's mode, and the others
are released and the releases confirmed.
"""

from __future__ import annotations

import os
import socket
from pathlib import Path

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav

from swarm_guidance.scenario import load_scenario
from swarm_guidance.service.authority import Control
from swarm_guidance.service.fly import ClosedLoop, FlyOptions

THESIS = Path(__file__).resolve().parents[3] / "scenarios" / "thesis"
MANUAL, RTL, LOITER, GUIDED = 0, 11, 12, 15


class GroundStation:
    """A ground station on the ground-station links: real socket, real pymavlink."""

    def __init__(self, loop: ClosedLoop):
        self.loop = loop
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.setblocking(False)
        self.mav = mav.MAVLink(None, srcSystem=254, srcComponent=190)
        self.mav.robust_parsing = True
        self.heard: list = []

    def set_mode(self, sysid: int, mode: int) -> None:
        ep = self.loop.runner.gcs_endpoints[sysid - 1]
        msg = self.mav.command_long_encode(sysid, 1, mav.MAV_CMD_DO_SET_MODE, 0,
                                           1.0, float(mode), 0, 0, 0, 0, 0)  # fmt: skip
        self.sock.sendto(msg.pack(self.mav), ep.address)

    def read(self) -> None:
        while True:
            try:
                data, _ = self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            self.heard += self.mav.parse_buffer(data) or []

    def acks(self, sysid: int) -> list:
        return [m for m in self.heard
                if m.get_type() == "COMMAND_ACK" and m.get_srcSystem() == sysid]  # fmt: skip


def _loop(port: int, **kw) -> ClosedLoop:
    sc = load_scenario(THESIS / "2d-run1.toml")
    return ClosedLoop(sc, FlyOptions(base_port=port, gcs_base_port=port + 1, tlog=False, **kw))


def _fly(loop: ClosedLoop, seconds: float, each=None) -> None:
    loop.run(seconds, None if each is None else (lambda lp, rec: each(rec)))


def test_a_ground_station_mode_change_ends_control_for_good_and_the_rest_are_released():
    loop = _loop(31760)
    gcs = GroundStation(loop)
    modes: list[list[int]] = []
    records = []

    def each(rec):
        modes.append([ap.mode for ap in loop.runner.autopilots])
        if rec is not None:
            records.append(rec)

    try:
        _fly(loop, 6.0, each)
        assert all(m == GUIDED for m in modes[-1]), modes[-1]  # all six taken
        assert loop.service.control.vehicles[3].state is Control.COMMANDED
        gcs.set_mode(3, RTL)  # the pilot takes vehicle 3 back, mid-flight
        n_before = len(modes)
        _fly(loop, 14.0, each)
        gcs.read()
        assert [m.result for m in gcs.acks(3)][:1] == [mav.MAV_RESULT_ACCEPTED]
        after = np.array(modes[n_before:])
        assert (after[:, 2] == RTL).all()  # never put back into GUIDED, not even once
        assert (after[:, [0, 1, 3, 4, 5]] == GUIDED).all()  # the others fly on
        vc = loop.service.control.vehicles[3]
        assert vc.state is Control.LOST
        assert "RTL" in vc.reason
        assert any(e.kind == "lost" and e.system_id == 3 for e in loop.service.control.events)
        assert loop.service.counters.lost_to_pilot == 1
        # from the first HEARTBEAT showing RTL, vehicle 3 is neither commanded nor a neighbour
        late = [r for r in records if r.t > loop.sim.time_s - 12.0]
        assert not any(r.commanded[2] for r in late)
        assert all(r.obstacle[2] and not r.member[2] for r in late)
        assert all((r.degree[[0, 1, 3, 4, 5]] == 4).all() for r in late)
        assert all(r.control[2] == "lost" for r in late)
        # the service sent it no mode request after the pilot's
        requests = loop.runner.autopilots[2].counters.commands.get(mav.MAV_CMD_DO_SET_MODE, 0)
        assert requests == 2  # the service's GUIDED at the start and the pilot's RTL
        loop.close()
        rep = loop.release
        assert rep is not None
        assert rep.released == [1, 2, 4, 5, 6]  # confirmed by ACK and HEARTBEAT
        assert rep.unconfirmed == []
        assert 3 in rep.left
        assert "lost" in rep.left[3]
        final = [ap.mode for ap in loop.runner.autopilots]
        assert final == [LOITER, LOITER, RTL, LOITER, LOITER, LOITER]
    finally:
        gcs.sock.close()
        loop.links.close()
        loop.runner.close()


def test_a_failsafe_is_reported_and_respected():
    loop = _loop(32760)
    try:
        _fly(loop, 5.0)
        loop.runner.autopilots[1].failsafe(RTL, "battery")  # vehicle 2
        _fly(loop, 3.0)
        vc = loop.service.control.vehicles[2]
        assert vc.state is Control.LOST
        assert loop.service.counters.failsafes == 1
        assert loop.service.counters.lost_to_pilot == 0  # the autopilot's own, announced
        assert any(e.kind == "failsafe" and e.system_id == 2 for e in loop.service.control.events)
        assert loop.runner.autopilots[1].mode == RTL
        assert not loop.service.last_record.commanded[1]
    finally:
        loop.links.close()
        loop.runner.close()


def test_a_vehicle_not_fit_to_take_is_left_alone_said_why_and_kept_clear_of():
    loop = _loop(33760)
    loop.runner.autopilots[1].set_mode(MANUAL)  # vehicle 2: a pilot flying by hand
    try:
        recs = []
        _fly(loop, 6.0, lambda r: recs.append(r))
        rec = loop.service.last_record
        assert loop.runner.autopilots[1].mode == MANUAL  # never taken
        assert rec.control[1] == "candidate"
        assert rec.why[1] == "in MANUAL: not a mode to take from"
        assert rec.obstacle[1]
        assert not rec.member[1]
        assert not rec.commanded[1]
        others = [0, 2, 3, 4, 5]
        assert (rec.degree[others] == 4).all()  # vehicle 2 is nobody's neighbour
        assert rec.commanded[others].all()
        loop.close()
        assert loop.runner.autopilots[1].mode == MANUAL  # nor released
        assert 2 not in loop.release.released
    finally:
        loop.links.close()
        loop.runner.close()


def test_a_passive_service_never_changes_a_mode():
    sc = load_scenario(THESIS / "2d-run1.toml")
    loop = ClosedLoop(sc, FlyOptions(base_port=34760, tlog=False))
    loop.service.control.policy = type(loop.service.control.policy)(take_control=False)
    loop.runner.autopilots[0].set_mode(GUIDED)  # the pilot hands vehicle 1 over
    try:
        _fly(loop, 5.0)
        assert [ap.mode for ap in loop.runner.autopilots] == [GUIDED] + [LOITER] * 5
        rec = loop.service.last_record
        assert rec.commanded.tolist() == [True] + [False] * 5
        loop.close()
        # it set no mode, so it releases none: vehicle 1 stays in GUIDED
        assert [ap.mode for ap in loop.runner.autopilots] == [GUIDED] + [LOITER] * 5
        assert loop.release.released == []
        counts = [ap.counters.commands.get(mav.MAV_CMD_DO_SET_MODE, 0)
                  for ap in loop.runner.autopilots]  # fmt: skip
        assert counts == [0] * 6
    finally:
        loop.links.close()
        loop.runner.close()


def test_after_a_stall_no_stale_setpoint_goes_out_and_a_mode_changed_meanwhile_is_respected():
    loop = _loop(35760)
    gcs = GroundStation(loop)
    try:
        _fly(loop, 5.0)
        sent0 = loop.links.counters.sent["SET_ATTITUDE_TARGET"]
        gcs.set_mode(4, RTL)  # while the service is stalled, the pilot takes vehicle 4
        loop.advance(3.0)  # the service is stopped for 3 s: no tick
        rec = loop.tick()
        assert loop.service.counters.stalls == 1
        assert loop.links.counters.sent["SET_ATTITUDE_TARGET"] == sent0  # nothing replayed
        assert not rec.commanded.any()  # modes are re-read first
        _fly(loop, 3.0)
        rec = loop.service.last_record
        assert rec.commanded.tolist() == [True, True, True, False, True, True]
        assert loop.service.control.vehicles[4].state is Control.LOST
        assert loop.runner.autopilots[3].mode == RTL
    finally:
        gcs.sock.close()
        loop.links.close()
        loop.runner.close()


def test_a_refused_command_is_reported_and_not_repeated_blindly(tmp_path):
    sc = load_scenario(THESIS / "2d-run1.toml")
    loop = ClosedLoop(sc, FlyOptions(base_port=41760, gcs_base_port=41761), out=tmp_path)
    try:
        _fly(loop, 4.0)
        loop.runner.autopilots[1].params["AIRSPEED_MIN"] = 30.0  # vehicle 2 refuses them all
        _fly(loop, 20.0)
        svc = loop.service
        refused = [(now, sid) for now, sid, cmd, res in svc.acks.refusals if cmd == 43000]
        assert refused
        assert {sid for _, sid in refused} == {2}
        notes = [e for e in svc.control.events if e.kind == "ack" and e.system_id == 2]
        assert len(notes) == len(refused)
        assert all("GUIDED_CHANGE_SPEED refused: DENIED" in e.text for e in notes)
        assert svc.control.commanded(2)  # a refused speed does not end control
    finally:
        loop.links.close()
        loop.runner.close()
        if loop.tlog is not None:
            loop.tlog.close()
    # what went out: once refused, a speed is not asked again of vehicle 2 unless it changed by
    # the adapter's step (no 2 s refresh of a refused value); the log's clock is sim time
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tmp_path / "flight.tlog"), dialect="ardupilotmega")
    t0, speeds = None, []
    while (m := log.recv_match()) is not None:
        t0 = m._timestamp if t0 is None else t0
        if (m.get_type() == "COMMAND_INT" and m.get_srcSystem() == 255 and m.target_system == 2
                and m.command == 43000 and m._timestamp - t0 > 4.05):  # fmt: skip
            speeds.append(m.param2)
    assert len(speeds) >= 2
    assert (np.abs(np.diff(speeds)) >= 0.2 - 1e-4).all(), speeds
