"""MAVLink 2 frames of the streamed messages, packed from a plan made once per message type.

``FramePlan(cls).frame(mav, values)`` is the frame ``cls(*fields).pack(mav)`` gives, byte for
byte: the payload packed with the class's own struct from ``values`` in wire order (an array
field's elements in line), trailing zero bytes dropped (at least one kept), the header with
``mav``'s sequence number, source and signing flag, CRC-16/MCRF4XX with the CRC extra, and
with signing on the signature, the signing timestamp moving on by one as pymavlink's does.
It differs from :func:`mission.mavwire.frame` only in what is looked up per call: the struct,
the id bytes and the CRC extra are the plan's, so a link that streams the same few messages
many times a second packs each with a few C calls.
"""

from __future__ import annotations

import hashlib
import struct
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink

try:  # pymavlink uses fastcrc itself when it is installed
    from fastcrc import crc16 as _crc16

    _mcrf4xx: Callable[[bytes, int], int] | None = _crc16.mcrf4xx
except ImportError:  # pragma: no cover - fastcrc is a dependency
    _mcrf4xx = None

_V2 = mavlink.PROTOCOL_MARKER_V2
_SIGNED = mavlink.MAVLINK_IFLAG_SIGNED
_SIGN_HEAD = struct.Struct("<BQ")


def crc16(data: bytes) -> int:
    """CRC-16/MCRF4XX of ``data`` (the MAVLink checksum, CRC extra included in ``data``)."""
    if _mcrf4xx is not None:
        return _mcrf4xx(data, 0xFFFF)
    return int(mavlink.x25crc(data).crc)


class FramePlan:
    """How to frame one message type (a pymavlink message class)."""

    __slots__ = ("_extra", "_id", "_pack")

    def __init__(self, cls: Any) -> None:
        self._pack: Callable[..., bytes] = cls.unpacker.pack
        mid = int(cls.id)
        self._id = bytes((mid & 0xFF, (mid >> 8) & 0xFF, mid >> 16))
        self._extra = bytes((int(cls.crc_extra),))

    def frame(self, mav: Any, values: tuple[Any, ...]) -> bytes:
        """The frame of the message whose wire fields are ``values`` (wire order, arrays
        flattened), from ``mav`` (sequence, source, signing)."""
        payload = self._pack(*values)
        plen = len(payload)
        while plen > 1 and payload[plen - 1] == 0:  # MAVLink 2 drops trailing zeros
            plen -= 1
        sig = mav.signing
        signed = bool(sig.sign_outgoing)
        body = (
            bytes((_V2, plen, _SIGNED if signed else 0, 0, mav.seq, mav.srcSystem,
                   mav.srcComponent))
            + self._id
            + payload[:plen]
        )  # fmt: skip
        out = body + crc16(body[1:] + self._extra).to_bytes(2, "little")
        if signed:
            out += _SIGN_HEAD.pack(sig.link_id, sig.timestamp)[:7]
            out += hashlib.sha256(sig.secret_key + out).digest()[:6]
            sig.timestamp += 1
        return out


GLOBAL_POSITION_INT = FramePlan(mavlink.MAVLink_global_position_int_message)
ATTITUDE = FramePlan(mavlink.MAVLink_attitude_message)
VFR_HUD = FramePlan(mavlink.MAVLink_vfr_hud_message)
ATTITUDE_TARGET = FramePlan(mavlink.MAVLink_attitude_target_message)
