"""The conformance figures on hand-made series and messages, whose answers are known."""

from __future__ import annotations

import math
import os
import struct
from pathlib import Path

import numpy as np
import pytest

from tests.conformance.analysis import Recording, read_tlog, step_response, stream_rates
from tests.conformance.script import COMPANION

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import ardupilotmega as mav


def packed(msg: object, sysid: int = 1, compid: int = 1) -> bytes:
    return bytes(msg.pack(mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)))  # type: ignore[attr-defined]


def test_a_first_order_step_has_its_time_constant_and_no_overshoot() -> None:
    t = np.arange(-1.0, 5.0, 0.02)
    y = np.where(t < 0.0, 0.0, 30.0 * (1.0 - np.exp(-np.maximum(t, 0.0) / 0.5)))
    r = step_response(t, y, 0.0, 5.0, 30.0, 0.63, 0.5)
    assert r.start == 0.0
    assert r.t_s == pytest.approx(0.5 * -math.log(0.37), abs=0.01)
    assert r.t_stay_s == r.t_s
    assert r.overshoot == 0.0
    assert r.error == pytest.approx(0.0, abs=0.05)  # e^-6 of the step is left at 3 s
    # 10 % and 90 % of a first-order step are ln(9) time constants apart.
    assert r.climb_mps == pytest.approx(0.8 * 30.0 / (0.5 * math.log(9.0)), rel=0.02)


def test_a_response_that_falls_back_counts_when_it_is_there_for_good() -> None:
    t = np.arange(0.0, 10.0, 0.5)
    y = np.interp(t, [0.0, 1.0, 2.0, 4.0, 6.0, 10.0], [20.0, 22.2, 20.5, 20.5, 22.0, 22.0])
    r = step_response(t, y, 0.0, 10.0, 22.0, 0.9, 0.5)
    assert r.t_s == pytest.approx(0.818, abs=0.01)  # 21.8 on the way up to 22.2
    assert r.t_stay_s == pytest.approx(5.73, abs=0.01)  # 21.8 again on the second rise
    assert r.overshoot == pytest.approx(0.2 / 2.0, abs=1e-9)


def test_a_tlog_reads_back_with_its_times(tmp_path: Path) -> None:
    path = tmp_path / "x.tlog"
    msgs = [mav.MAVLink_heartbeat_message(1, 3, 0, 12, 4, 3),
            mav.MAVLink_attitude_message(100, 0.5, 0.0, 0.0, 0.0, 0.0, 0.0)]  # fmt: skip
    path.write_bytes(b"".join(struct.pack(">Q", 1_000_000 * (k + 1)) + packed(m)
                              for k, m in enumerate(msgs)))  # fmt: skip
    got = read_tlog(path)
    assert [t for t, _ in got] == [1.0, 2.0]
    assert [m.get_type() for _, m in got] == ["HEARTBEAT", "ATTITUDE"]
    assert got[0][1].custom_mode == 12
    assert got[1][1].roll == pytest.approx(0.5)


def test_stream_rates_count_the_autopilots_messages_only() -> None:
    parser = mav.MAVLink(None)
    beat = parser.decode(bytearray(packed(mav.MAVLink_heartbeat_message(1, 3, 0, 12, 4, 3))))
    gcs = parser.decode(bytearray(packed(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3),
                                         255, 190)))  # fmt: skip
    rec = Recording({COMPANION: [(0.5 + k, beat) for k in range(10)]
                     + [(0.25 * k, gcs) for k in range(40)]}, [])  # fmt: skip
    assert stream_rates(rec, 0.0, 10.0) == {"HEARTBEAT": pytest.approx(1.0)}
