"""MAVLink 2 datagrams decoded in one pass, with pymavlink's own message classes, and frames
packed without message objects.

pymavlink's parser takes a stream byte run by byte run (``parse_char``) and decodes each frame
with generic code that looks everything up again per frame. A UDP datagram holds whole
frames, so :class:`DatagramDecoder` splits it by the length bytes, checks every frame's CRC
(CRC-16/MCRF4XX with the message's CRC extra) and signature, and unpacks the payload with a
plan made once per message type. The messages are pymavlink's classes with the fields,
header, buffer, CRC and signing state pymavlink's ``decode`` gives them, so nothing
downstream can tell them apart.

Only datagrams of well-formed MAVLink 2 frames of known types take this path. Anything else
(MAVLink 1, a bad prefix, a bad length or CRC, an unknown message, a partial frame) goes,
whole and untouched, to pymavlink's parser with robust parsing, which reports it as it always
has. Signatures are checked by the connection's own ``check_signature`` (which may be
replaced, as the guidance service replaces it), with pymavlink's counters and rules for
unsigned input.

:func:`frame` packs the frame ``msg.pack(mav)`` would, byte for byte (signature included),
straight from the field values in wire order, for a sender that streams the same few
messages many times a second and needs only the bytes.
"""

from __future__ import annotations

import hashlib
import operator
import struct
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

try:  # pymavlink uses fastcrc itself when it is installed
    from fastcrc import crc16 as _crc16

    _mcrf4xx: Callable[[bytes, int], int] | None = _crc16.mcrf4xx
except ImportError:  # pragma: no cover - fastcrc is a dependency
    _mcrf4xx = None

_CRC = struct.Struct("<H")
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIG_LEN = mavlink.MAVLINK_SIGNATURE_BLOCK_LEN
_V2 = mavlink.PROTOCOL_MARKER_V2


def _crc(data: bytes | bytearray) -> int:
    if _mcrf4xx is not None:
        return _mcrf4xx(bytes(data), 0xFFFF)
    return int(mavlink.x25crc(data).crc)


class _Plan:
    """How to turn one message type's unpacked payload into its constructor's arguments."""

    __slots__ = ("arrays", "cls", "crc_extra", "direct", "order", "pick", "size", "strings",
                 "unpack")  # fmt: skip

    def __init__(self, cls: Any) -> None:
        self.cls = cls
        self.crc_extra = int(cls.crc_extra)
        self.size = int(cls.unpacker.size)
        self.unpack = cls.unpacker.unpack
        lengths, orders = list(cls.lengths), list(cls.orders)
        # as MAVLink.decode: without arrays the wire fields in the constructor's order;
        # with arrays, slices of them (char arrays unpack as one bytes field)
        self.arrays = sum(lengths) != len(lengths)
        if not self.arrays:
            self.order: list[tuple[int, int]] = [(orders[i], 1) for i in range(len(orders))]
        else:
            self.order = [(sum(lengths[:o]), lengths[o]) for o in orders]
        fmt = cls.unpacker.format
        self.strings = "s" in (fmt if isinstance(fmt, str) else fmt.decode())
        # without arrays or strings, the fields are the unpacked tuple in the constructor's
        # order: the tuple itself where the orders agree (GLOBAL_POSITION_INT, ATTITUDE, ...),
        # else picked in C
        idx = [i for i, _ in self.order]
        self.direct = not self.arrays and not self.strings and len(idx) > 1
        self.pick: Any = None  # None: the tuple as it is
        if self.direct and idx != list(range(len(idx))):
            self.pick = operator.itemgetter(*idx)

    def fields(self, t: tuple[Any, ...]) -> Sequence[Any]:
        if self.direct:
            return t if self.pick is None else self.pick(t)
        out: list[Any]
        if not self.arrays:
            out = [t[i] for i, _ in self.order]
        else:
            out = []
            for tip, n in self.order:
                f = t[tip]
                out.append(f if n == 1 or isinstance(f, bytes) else list(t[tip : tip + n]))
        if self.strings:
            out = [f.rstrip(b"\x00") if isinstance(f, bytes) else f for f in out]
        return out


_PLANS: dict[int, _Plan] = {}


def _plan(msg_id: int) -> _Plan | None:
    p = _PLANS.get(msg_id)
    if p is None:
        cls = mavlink.mavlink_map.get(msg_id)
        if cls is None:
            return None
        p = _PLANS[msg_id] = _Plan(cls)
    return p


class DatagramDecoder:
    """Decodes datagrams for one pymavlink ``MAVLink`` instance (its signing state, its
    ``check_signature`` and its parser, which takes what this path does not).

    ``one_pass=False`` gives every datagram to pymavlink's parser (the benchmark's baseline).
    """

    #: The default of ``one_pass`` for new decoders.
    one_pass_default = True

    def __init__(self, mav: Any, one_pass: bool | None = None) -> None:
        self.mav = mav
        self.one_pass = DatagramDecoder.one_pass_default if one_pass is None else one_pass

    def _frames(self, data: bytes) -> list[tuple[int, int, int, int, _Plan]] | None:
        """(start, end, header fields...) of each frame, or None if the datagram is not made
        of well-formed MAVLink 2 frames of known types only. No side effects."""
        out = []
        k, n = 0, len(data)
        while k < n:
            if data[k] != _V2 or k + 12 > n:
                return None
            mlen, iflags = data[k + 1], data[k + 2]
            if iflags & ~_SIGNED:
                return None
            end = k + 12 + mlen + (_SIG_LEN if iflags & _SIGNED else 0)
            if end > n:
                return None
            msg_id = data[k + 7] | (data[k + 8] << 8) | (data[k + 9] << 16)
            plan = _plan(msg_id)
            if plan is None:
                return None
            body = k + 10 + mlen
            crc = data[body] | (data[body + 1] << 8)
            if _crc(data[k + 1 : body] + bytes((plan.crc_extra,))) != crc:
                return None
            out.append((k, end, msg_id, crc, plan))
            k = end
        return out

    def decode(self, data: bytes | bytearray) -> list[Any]:
        """Every message of one datagram, BAD_DATA ones included, as pymavlink's
        ``parse_buffer`` on a fresh parser returns them."""
        data = bytes(data)
        self.leftover = False
        frames = self._frames(data) if self.one_pass else None
        mav = self.mav
        if frames is None:
            return self._fallback(data)
        mav.total_bytes_received += len(data)
        sig = mav.signing
        out = []
        keyed = sig.secret_key is not None
        for start, end, msg_id, crc, plan in frames:
            msgbuf = bytearray(data[start:end])
            mlen, iflags, cflags, seq, src_sys, src_comp = data[start + 1 : start + 7]
            signed = bool(iflags & _SIGNED)
            sig_ok = False
            if keyed:
                accept, sig_ok = signature_verdict(mav, msgbuf, msg_id, src_sys, src_comp)
                if not accept:
                    mav.total_packets_received += 1
                    out.append(mavlink.MAVLink_bad_data(msgbuf, "Invalid signature"))
                    continue
            elif signed:
                sig.sig_count += 1
            tail = 2 + (_SIG_LEN if signed else 0)
            payload = data[start + 10 : start + 10 + mlen]
            if mlen < plan.size:
                payload += bytes(plan.size - mlen)  # MAVLink 2 drops trailing zeros
            try:
                m = plan.cls(*plan.fields(plan.unpack(payload[: plan.size])))
            except Exception as e:  # as MAVLink.decode, which reports it as bad data
                mav.total_receive_errors += 1
                mav.total_packets_received += 1
                out.append(mavlink.MAVLink_bad_data(
                    msgbuf, f"Unable to instantiate MAVLink message of type {plan.cls} : {e}"))
                continue  # fmt: skip
            m._signed = sig_ok
            if sig_ok:
                m._link_id = msgbuf[-13]
            m._msgbuf = msgbuf
            m._payload = msgbuf[6:-tail]
            m._crc = crc
            m._header = mavlink.MAVLink_header(msg_id, iflags, cflags, mlen, seq, src_sys,
                                               src_comp)  # fmt: skip
            mav.total_packets_received += 1
            out.append(m)
        return out

    def _fallback(self, data: bytes) -> list[Any]:
        """pymavlink's own parser from a clean state, left clean (a datagram holds whole
        frames: the rest of one cut short is dropped with it)."""
        mav = self.mav
        reset(mav)
        try:
            msgs = list(mav.parse_buffer(data) or [])
            if mav.signing.secret_key is not None:  # unknown ids skip pymavlink's check
                msgs = [mavlink.MAVLink_bad_data(m.get_msgbuf(), "Invalid signature")
                        if isinstance(m, mavlink.MAVLink_unknown) and not accepts(mav, m)
                        else m for m in msgs]  # fmt: skip
            return msgs
        finally:
            self.leftover = len(mav.buf) > mav.buf_index
            reset(mav)

    leftover = False
    """Whether the last datagram that took pymavlink's parser ended in a partial frame."""


MAX_DATAGRAM = 1200
"""Bytes of MAVLink packets gathered into one UDP datagram at most (below common MTUs, as
ArduPilot's own datagrams): flight-sim's endpoints and the service's batches alike."""


class Datagrams:
    """Packets for one destination gathered into datagrams of at most :data:`MAX_DATAGRAM`
    bytes: ``send(datagram)`` takes each one that is full, and the last at :meth:`flush`."""

    __slots__ = ("_buf", "_send")

    def __init__(self, send: Callable[[bytes], object]) -> None:
        self._buf = bytearray()
        self._send = send

    def add(self, packet: bytes) -> None:
        if self._buf and len(self._buf) + len(packet) > MAX_DATAGRAM:
            self.flush()
        self._buf += packet

    def flush(self) -> None:
        if self._buf:
            self._send(bytes(self._buf))
            self._buf.clear()


def signature_verdict(mav: Any, msgbuf: bytes | bytearray, msg_id: int, src_sys: int,
                      src_comp: int) -> tuple[bool, bool]:  # fmt: skip
    """Whether ``mav`` (which holds a signing key) accepts the frame ``msgbuf``, and whether
    its signature is good, by pymavlink's rules: a signed frame by ``mav.check_signature``
    (its stream timestamps and clock move on), an unsigned one, or one badly signed, only if
    ``allow_unsigned_callback`` lets it in; pymavlink's signing counters as its parser keeps
    them. A frame decoded without the key (a port several receivers share) is judged so for
    each of them."""
    sig = mav.signing
    signed = len(msgbuf) > 2 and msgbuf[0] == _V2 and bool(msgbuf[2] & _SIGNED)
    sig_ok = accept = False
    if signed:
        sig.sig_count += 1
        sig_ok = accept = bool(mav.check_signature(msgbuf, src_sys, src_comp))
        if sig_ok:
            sig.goodsig_count += 1
        else:
            sig.badsig_count += 1
    if not accept and sig.allow_unsigned_callback is not None:
        accept = bool(sig.allow_unsigned_callback(mav, msg_id))
        if accept:
            sig.unsigned_count += 1
        else:
            sig.reject_count += 1
    if not accept:
        mav.total_receive_errors += 1
    return accept, sig_ok


def accepts(mav: Any, msg: Any) -> bool:
    """:func:`signature_verdict` of a decoded message, its id and source read from its frame
    (``msg.get_msgbuf()``): for a message pymavlink's parser returned without judging its
    signature (an id the dialect does not know comes back before the check), or one decoded
    without the key."""
    buf = msg.get_msgbuf()
    if len(buf) >= 10 and buf[0] == _V2:
        src, comp, msg_id = buf[5], buf[6], buf[7] | (buf[8] << 8) | (buf[9] << 16)
    elif len(buf) >= 6:
        src, comp, msg_id = buf[3], buf[4], buf[5]
    else:
        return False
    return signature_verdict(mav, buf, msg_id, src, comp)[0]


def reset(mav: Any) -> None:
    """Drop whatever partial frame a pymavlink parser holds."""
    mav.buf = bytearray()
    mav.buf_index = 0
    mav.expected_length = mavlink.HEADER_LEN_V1 + 2



_SIGN_HEAD = struct.Struct("<BQ")


class FramePlan:
    """How to frame one message type (a pymavlink class without char fields): its struct,
    id bytes and CRC extra, looked up once, so a sender that streams the same few messages
    many times a second frames each with a few C calls."""

    __slots__ = ("_extra", "_id", "_pack")

    def __init__(self, cls: Any) -> None:
        self._pack: Callable[..., bytes] = cls.unpacker.pack
        mid = int(cls.id)
        self._id = bytes((mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16))
        self._extra = bytes((int(cls.crc_extra),))

    def frame(self, mav: Any, wire_values: Sequence[Any]) -> bytes:
        """The frame of the message whose fields are ``wire_values`` in wire order (arrays
        in line), as ``cls(...).pack(mav)`` makes it: MAVLink 2, ``mav``'s sequence number
        and source, signed if ``mav`` signs (its signing timestamp moves on by one, as
        pymavlink's does)."""
        payload = self._pack(*wire_values)
        plen = max(1, len(payload.rstrip(b"\x00")))  # MAVLink 2 drops trailing zeros (not the 1st)
        sig = mav.signing
        signed = bool(sig.sign_outgoing)
        body = (
            bytes((_V2, plen, _SIGNED if signed else 0, 0, mav.seq, mav.srcSystem,
                   mav.srcComponent))
            + self._id
            + payload[:plen]
        )  # fmt: skip
        out = body + _CRC.pack(_crc(body[1:] + self._extra))
        if signed:
            out += _SIGN_HEAD.pack(sig.link_id, sig.timestamp)[:7]
            out += hashlib.sha256(sig.secret_key + out).digest()[:6]
            sig.timestamp += 1
        return out


_FRAME_PLANS: dict[type, FramePlan] = {}


def frame_plan(cls: Any) -> FramePlan:
    """The :class:`FramePlan` of message class ``cls`` (made once)."""
    plan = _FRAME_PLANS.get(cls)
    if plan is None:
        plan = _FRAME_PLANS[cls] = FramePlan(cls)
    return plan


def frame(mav: Any, cls: Any, wire_values: Sequence[Any]) -> bytes:
    """The frame of a ``cls`` message whose fields are ``wire_values`` in wire order
    (``cls.ordered_fieldnames``, arrays in line), as ``cls(...).pack(mav)`` makes it
    (:meth:`FramePlan.frame`)."""
    return frame_plan(cls).frame(mav, wire_values)


#: Per message class: a getter of its wire fields in order and where its arrays are, with
#: their lengths (None: a class with char fields, which pymavlink packs itself).
_PACK_PLANS: dict[type, tuple[Callable[[Any], Any], list[tuple[int, int]]] | None] = {}


def _pack_plan(cls: Any) -> tuple[Callable[[Any], Any], list[tuple[int, int]]] | None:
    fmt = cls.unpacker.format
    if "s" in (fmt if isinstance(fmt, str) else fmt.decode()):
        return None
    names = list(cls.ordered_fieldnames)
    get = operator.attrgetter(*names)
    one = len(names) == 1
    arrays = [(k, n) for k, n in enumerate(cls.lengths) if n > 1]
    return (lambda m: (get(m),)) if one else get, arrays[::-1]  # arrays spliced from the end


def pack(mav: Any, msg: Any) -> bytes:
    """``msg.pack(mav)`` for MAVLink 2, byte for byte, by :func:`frame` (arrays included; a
    message with char fields is packed by pymavlink). Like pymavlink it leaves the frame in
    ``msg``'s buffer (``get_msgbuf``); it does not rebuild the message's header object."""
    cls = type(msg)
    try:
        plan = _PACK_PLANS[cls]
    except KeyError:
        plan = _PACK_PLANS[cls] = _pack_plan(cls)
    if plan is None:
        return bytes(msg.pack(mav))
    get, arrays = plan
    values = get(msg)
    if arrays:
        values = list(values)
        for k, n in arrays:  # as pymavlink: items 0..n-1 of the array
            v = values[k]
            values[k : k + 1] = [v[i] for i in range(n)]
    buf = frame(mav, cls, values)
    msg._msgbuf = bytearray(buf)
    return buf


def send(mav: Any, msg: Any, write: Callable[[bytes], object] | None = None) -> bytes:
    """What pymavlink's ``MAVLink.send(msg)`` does, with the frame made by :func:`pack`:
    written to ``mav.file`` (or given to ``write``), the sequence number and counters moved
    on, the send callback called. Returns the frame."""
    buf = pack(mav, msg)
    (mav.file.write if write is None else write)(buf)
    mav.seq = (mav.seq + 1) % 256
    mav.total_packets_sent += 1
    mav.total_bytes_sent += len(buf)
    if (mav.send_callback is not None and mav.send_callback_args is not None
            and mav.send_callback_kwargs is not None):  # fmt: skip
        mav.send_callback(msg, *mav.send_callback_args, **mav.send_callback_kwargs)
    return buf
