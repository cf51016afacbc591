"""mission.mavwire decodes a datagram as pymavlink's parser does: the same messages, fields,
buffers, headers and signing state, and the same BAD_DATA for what is not well formed."""

from __future__ import annotations

import os

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import ardupilotmega as mav

from mission import mavwire
from mission.mavwire import DatagramDecoder, reset

KEY = bytes(range(32))


def _sender(key: bytes | None = None, sysid: int = 3) -> mav.MAVLink:
    tx = mav.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if key is not None:
        tx.signing.secret_key = key
        tx.signing.sign_outgoing = True
        tx.signing.link_id = 1
        tx.signing.timestamp = 10**12
    return tx


def _receiver(key: bytes | None = None) -> mav.MAVLink:
    rx = mav.MAVLink(None)
    rx.robust_parsing = True
    if key is not None:
        rx.signing.secret_key = key
    return rx


def _frames(tx: mav.MAVLink) -> list[bytes]:
    msgs = [
        tx.global_position_int_encode(1234, -353632610, 1491652300, 684000, 100000, 120, -30,
                                      5, 9000),
        tx.attitude_encode(1234, 0.1, -0.05, 1.2, 0.01, 0.02, 0.03),
        tx.vfr_hud_encode(12.5, 12.1, 69, 48, 684.0, 0.3),
        tx.heartbeat_encode(1, 3, 217, 15, 4),
        tx.statustext_encode(4, b"Mode GUIDED"),
        tx.command_ack_encode(176, 0),
        mav.MAVLink_set_attitude_target_message(5, 3, 1, 198, [0.98, 0.17, 0.0, 0.05],
                                                0, 0, 0, 0.0),
        tx.gps_raw_int_encode(10, 3, 1, 2, 3, 80, 120, 5, 6, 14),
        tx.param_value_encode(b"ROLL_LIMIT_DEG", 45.0, 9, 120, 7),
        tx.mission_current_encode(2),
    ]
    out = []
    for m in msgs:
        out.append(m.pack(tx))
        tx.seq = (tx.seq + 1) % 256
    return out


def _same(a: list, b: list) -> None:
    assert [m.get_type() for m in a] == [m.get_type() for m in b]
    for x, y in zip(a, b, strict=True):
        if x.get_type() == "BAD_DATA":
            assert x.reason == y.reason
            assert bytes(x.get_msgbuf()) == bytes(y.get_msgbuf())
            continue
        assert x.to_dict() == y.to_dict()
        assert bytes(x.get_msgbuf()) == bytes(y.get_msgbuf())
        assert x.get_payload() == y.get_payload()
        assert x.get_crc() == y.get_crc()
        assert vars(x.get_header()) == vars(y.get_header())
        assert (x.get_signed(), x.get_link_id()) == (y.get_signed(), y.get_link_id())


def _both(data: bytes, key: bytes | None = None) -> tuple[list, list, DatagramDecoder, mav.MAVLink]:
    ours, theirs = _receiver(key), _receiver(key)
    dec = DatagramDecoder(ours)
    a = dec.decode(data)
    b = list(theirs.parse_buffer(data) or [])
    reset(theirs)
    return a, b, dec, theirs


@pytest.mark.parametrize("key", [None, KEY])
def test_a_datagram_of_frames_decodes_as_pymavlink(key: bytes | None) -> None:
    data = b"".join(_frames(_sender(key)))
    a, b, dec, theirs = _both(data, key)
    _same(a, b)
    assert len(a) == 10
    assert not dec.leftover
    sig = dec.mav.signing
    assert (sig.sig_count, sig.goodsig_count) == (theirs.signing.sig_count,
                                                  theirs.signing.goodsig_count)  # fmt: skip
    assert sig.stream_timestamps == theirs.signing.stream_timestamps


def test_unsigned_and_wrongly_signed_frames_are_bad_data_when_signing() -> None:
    data = b"".join(_frames(_sender(None))[:3] + _frames(_sender(bytes(32)))[:2])
    a, b, _, _ = _both(data, KEY)
    _same(a, b)
    assert [m.reason for m in a] == ["Invalid signature"] * 5


def test_a_replayed_frame_is_refused_the_second_time() -> None:
    frame = _frames(_sender(KEY))[0]
    rx = _receiver(KEY)
    dec = DatagramDecoder(rx)
    assert dec.decode(frame)[0].get_type() == "GLOBAL_POSITION_INT"
    assert dec.decode(frame)[0].get_type() == "BAD_DATA"


@pytest.mark.parametrize(
    "mangle",
    [
        lambda d: d[:-3],  # cut short: pymavlink keeps the partial frame, which is dropped
        lambda d: b"\x00\x01garbage" + d,  # bad prefix
        lambda d: d[:20] + bytes([d[20] ^ 0xFF]) + d[21:],  # bad CRC in the first frame
        lambda d: d + bytes([0xFE, 9, 0, 0, 0, 1, 1, 0]) + bytes(11),  # a MAVLink 1 frame
    ],
)
def test_anything_unusual_goes_to_pymavlink_whole(mangle) -> None:
    data = mangle(b"".join(_frames(_sender(None))))
    a, b, dec, _theirs = _both(data)
    _same(a, b)
    assert dec.mav.buf_index == 0
    assert len(dec.mav.buf) == 0


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=300), st.integers(0, 9), st.integers(0, 300))
def test_random_damage_decodes_as_pymavlink(junk: bytes, k: int, at: int) -> None:
    frames = _frames(_sender(None))
    data = b"".join(frames[:k]) + junk + b"".join(frames[k:])
    data = data[:at] + data[at + 1 :] if at < len(data) and junk else data
    _same(*_both(data)[:2])


class _File:
    """What a pymavlink MAVLink instance writes to: the frames, kept."""

    def __init__(self) -> None:
        self.out: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.out.append(bytes(buf))


def _service_messages(draw: st.DrawFn) -> list:
    """The messages the guidance service sends, with drawn field values (floats of any
    size, NaN and infinities, as a frame may carry them; integers over their ranges)."""
    f = st.floats(width=32, allow_nan=True, allow_infinity=True)
    u8, u16, u32 = st.integers(0, 255), st.integers(0, 65535), st.integers(0, 2**32 - 1)
    i32 = st.integers(-(2**31), 2**31 - 1)
    return [
        mav.MAVLink_set_attitude_target_message(draw(u32), draw(u8), draw(u8), draw(u8),
                                                [draw(f) for _ in range(4)], draw(f), draw(f),
                                                draw(f), draw(f)),
        mav.MAVLink_command_int_message(draw(u8), draw(u8), draw(u8), draw(u16), draw(u8),
                                        draw(u8), draw(f), draw(f), draw(f), draw(f), draw(i32),
                                        draw(i32), draw(f)),
        mav.MAVLink_set_position_target_global_int_message(
            draw(u32), draw(u8), draw(u8), draw(u8), draw(u16), draw(i32), draw(i32), draw(f),
            *(draw(f) for _ in range(8))),
        mav.MAVLink_command_long_message(draw(u8), draw(u8), draw(u16), draw(u8),
                                         *(draw(f) for _ in range(7))),
        mav.MAVLink_heartbeat_message(draw(u8), draw(u8), draw(u8), draw(u32), draw(u8), 3),
        mav.MAVLink_request_data_stream_message(draw(u8), draw(u8), draw(u8), draw(u16),
                                                draw(u8)),
        mav.MAVLink_statustext_message(draw(u8), b"packed by pymavlink itself"),
    ]  # fmt: skip


@settings(max_examples=80, deadline=None)
@given(st.data(), st.booleans(), st.integers(0, 255))
def test_send_writes_what_pymavlink_sends(data: st.DataObject, signed: bool, seq: int) -> None:
    """mavwire.send leaves the same bytes on the wire and the same sender state (sequence,
    counters, signing timestamp) as pymavlink's MAVLink.send, signed or not, zero payloads and
    trailing zeros included."""
    msgs = data.draw(st.composite(_service_messages)())
    ours, theirs = _File(), _File()
    a, b = (_sender(KEY if signed else None) for _ in range(2))
    a.file, b.file = ours, theirs
    a.seq = b.seq = seq
    for m in msgs:
        mavwire.send(a, m)
        b.send(m)
    assert ours.out == theirs.out
    assert (a.seq, a.total_packets_sent, a.total_bytes_sent, a.signing.timestamp) == (
        b.seq, b.total_packets_sent, b.total_bytes_sent, b.signing.timestamp)
    assert len(ours.out) == len(msgs)


def test_a_zero_payload_keeps_one_byte() -> None:
    """MAVLink 2 strips trailing zero bytes but keeps the first: an all-zero
    REQUEST_DATA_STREAM is one byte of payload, as pymavlink packs it."""
    m = mav.MAVLink_request_data_stream_message(0, 0, 0, 0, 0)
    tx = _sender()
    buf = mavwire.pack(tx, m)
    assert buf[1] == 1
    assert buf == bytes(m.pack(_sender()))
