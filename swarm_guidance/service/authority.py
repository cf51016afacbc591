"""Who commands each vehicle: the pilot's authority over the guidance service.

The rule (docs/design/flight.md §5; §10 for what ArduPlane did under the service): the pilot
has the last word. The service takes a vehicle once, when it is fit to be taken, and says why
it does not take one. After that, any mode change it did not ask for (a ground station, a
failsafe, a reboot) ends its control of that vehicle for the rest of the run; only the user can
ask for it back. At the end it releases only the vehicles still in the mode it set, confirms
each release by COMMAND_ACK and HEARTBEAT with bounded retries, and reports what it could not
confirm. A service that never took a vehicle never changes its mode.

:class:`ControlLedger` is that rule as plain logic: no MAVLink types, no clock of its own (every
call takes ``now``). The service feeds it heartbeats, command ACKs and status texts and asks it,
each tick, which vehicles to command and which mode requests to send; the adapter says which
custom modes are the service's own (``controllable``) and which may be taken from
(``takeable``).
"""

from __future__ import annotations

import enum
import math
import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

# MAV_RESULT values.
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED, IN_PROGRESS = 0, 1, 2, 3, 4, 5
RESULT_NAMES = {ACCEPTED: "ACCEPTED", TEMPORARILY_REJECTED: "TEMPORARILY_REJECTED",
                DENIED: "DENIED", UNSUPPORTED: "UNSUPPORTED", FAILED: "FAILED",
                IN_PROGRESS: "IN_PROGRESS", 6: "CANCELLED"}  # fmt: skip
#: MAV_CMD_DO_SET_MODE: the only command that changes who flies the vehicle.
CMD_DO_SET_MODE = 176

_FAILSAFE = re.compile(r"fail\s*-?safe", re.IGNORECASE)
_FAILSAFE_OVER = re.compile(r"\b(off|clear(ed)?|ended|resolved|recovered)\b", re.IGNORECASE)


def is_failsafe_text(text: str) -> bool:
    """Whether a STATUSTEXT announces a failsafe taking effect (not one ending).

    ArduPlane: "Failsafe. Short event on: type=1/reason=3"; PX4: "Failsafe activated: ...".
    """
    return bool(_FAILSAFE.search(text)) and not _FAILSAFE_OVER.search(text)


class Control(enum.Enum):
    """Where one vehicle stands with the service."""

    CANDIDATE = "candidate"  # not (yet) taken; see the reason
    TAKING = "taking"  # a mode request is out, awaiting ACK and HEARTBEAT
    COMMANDED = "commanded"  # in the service's mode: setpoints go to it
    LOST = "lost"  # left the service's mode without being asked: not commanded again
    REFUSED = "refused"  # the autopilot refused the service's mode request
    RELEASING = "releasing"
    RELEASED = "released"
    UNCONFIRMED = "unconfirmed"  # a release the vehicle never confirmed


@dataclass(frozen=True)
class Event:
    """Something the operator must be told: printed, logged and counted."""

    t: float
    system_id: int
    kind: str  # taken, adopted, lost, refused, failsafe, released, unconfirmed, ack, ...
    text: str


@dataclass(frozen=True)
class Fitness:
    """What the service knows about a vehicle when deciding whether it may take it."""

    heard: bool  # a HEARTBEAT has arrived
    fresh: bool  # position telemetry within the link timeout
    armed: bool
    altitude_m: float  # above the origin; NaN without a fix
    custom_mode: int


@dataclass
class Request:
    """A mode request in flight."""

    mode: int
    mode_before: int
    sent_s: float
    tries: int = 1
    acked: int | None = None  # MAV_RESULT once answered
    acked_s: float = math.nan


@dataclass
class VehicleControl:
    system_id: int
    state: Control = Control.CANDIDATE
    reason: str = "never heard"
    taken_by_us: bool = False  # the service set its mode (only then is it released)
    request: Request | None = None
    fit_since_s: float = math.nan  # when it first became fit to take (PX4 pre-stream)
    resync_after_s: float = -math.inf  # after a stall: wait for a HEARTBEAT newer than this
    last_mode: int = -1


@dataclass(frozen=True)
class ControlPolicy:
    """Timing and retry bounds of mode requests.

    ``prestream_s``: how long setpoints must already stream before a mode request (PX4 wants
    at least 2 Hz of setpoints before it accepts OFFBOARD). ``grace_s``: after an accepted
    request, a HEARTBEAT still showing the old mode is taken as sent before the change.
    """

    take_control: bool = False
    reply_timeout_s: float = 1.5
    max_tries: int = 3
    retry_backoff_s: float = 1.0
    prestream_s: float = 0.0
    grace_s: float = 1.5
    min_altitude_m: float = 30.0


class ControlLedger:
    """The pilot-authority state of every vehicle of the swarm.

    ``control_mode`` / ``release_mode``: the custom modes the service asks for when it takes
    and releases a vehicle. ``controllable(mode)``: the mode is the service's own (GUIDED,
    OFFBOARD).
    ``takeable(mode)``: the service may take a vehicle flying in this mode.
    ``mode_name(mode)``: for messages.
    """

    def __init__(
        self,
        policy: ControlPolicy,
        control_mode: int,
        release_mode: int,
        controllable: Callable[[int], bool],
        takeable: Callable[[int], bool],
        mode_name: Callable[[int], str],
        commandable: Callable[[int], bool] = lambda sid: True,
    ):
        self.policy = policy
        self.control_mode = control_mode
        self.release_mode = release_mode
        self.controllable = controllable
        self.takeable = takeable
        self.mode_name = mode_name
        self.commandable = commandable
        self.vehicles: dict[int, VehicleControl] = {}
        self.events: list[Event] = []
        self._unread = 0
        #: Vehicles lost because their HEARTBEAT showed a mode the service did not ask for.
        self.lost_to_mode_change = 0

    # ------------------------------------------------------------------ bookkeeping
    def of(self, sid: int) -> VehicleControl:
        vc = self.vehicles.get(sid)
        if vc is None:
            vc = self.vehicles[sid] = VehicleControl(sid)
            if not self.commandable(sid):
                vc.reason = "not ours (companion of another vehicle)"
        return vc

    def _event(self, now: float, sid: int, kind: str, text: str) -> None:
        self.events.append(Event(now, sid, kind, text))

    def note(self, now: float, sid: int, kind: str, text: str) -> None:
        """An event of the service's own (streams, refused commands) for the same log."""
        self._event(now, sid, kind, text)

    def new_events(self) -> list[Event]:
        """Events since the last call."""
        out = self.events[self._unread :]
        self._unread = len(self.events)
        return out

    def commanded(self, sid: int) -> bool:
        vc = self.vehicles.get(sid)
        return vc is not None and vc.state is Control.COMMANDED and (
            vc.resync_after_s == -math.inf
        )  # fmt: skip

    def streams_setpoints(self, sid: int) -> bool:
        """Setpoints go to a commanded vehicle and, where the autopilot needs a running stream
        before the switch, to one being taken."""
        vc = self.vehicles.get(sid)
        if vc is None:
            return False
        if self.commanded(sid):
            return True
        return self.policy.prestream_s > 0 and vc.state is Control.TAKING

    def follows_law(self, sid: int, custom_mode: int) -> bool:
        """Whether a vehicle flies the swarm law (a neighbour) rather than being an obstacle:
        commanded by us (or streamed to before the switch), or not ours to command and in a
        guided mode (another companion's)."""
        if self.commandable(sid):
            return self.streams_setpoints(sid)
        return self.controllable(custom_mode)

    # ------------------------------------------------------------------ inputs
    def heartbeat(self, sid: int, custom_mode: int, now: float) -> None:
        """A HEARTBEAT from vehicle ``sid`` showing ``custom_mode``."""
        vc = self.of(sid)
        before = vc.state
        self._heartbeat(vc, sid, custom_mode, now)
        if vc.state is Control.LOST and before is not Control.LOST:
            self.lost_to_mode_change += 1

    def _heartbeat(self, vc: VehicleControl, sid: int, custom_mode: int, now: float) -> None:
        vc.last_mode = custom_mode
        if not self.commandable(sid):
            return
        if vc.resync_after_s > -math.inf and now > vc.resync_after_s:
            vc.resync_after_s = -math.inf  # the mode is known again after a stall
        ours = self.controllable(custom_mode)
        name = self.mode_name(custom_mode)
        if vc.state is Control.COMMANDED:
            if ours:
                if vc.request is not None and vc.request.mode == custom_mode:
                    vc.request = None  # the switch is confirmed
                return
            rq = vc.request
            if rq is not None and custom_mode == rq.mode_before:
                if now - rq.acked_s <= self.policy.grace_s:
                    return  # a heartbeat sent before the switch took effect
                self._lose(vc, now, f"accepted {self.mode_name(rq.mode)} but stayed in {name}")
                return
            self._lose(vc, now, f"mode changed to {name} by someone else")
        elif vc.state is Control.TAKING:
            rq = vc.request
            if ours:
                self._commanded(vc, now, taken=True)
            elif rq is not None and custom_mode != rq.mode_before:
                self._lose(vc, now, f"mode changed to {name} while being taken")
        elif vc.state is Control.RELEASING:
            rq = vc.request
            if rq is not None and custom_mode == rq.mode and rq.acked == ACCEPTED:
                vc.state, vc.reason, vc.request = Control.RELEASED, f"released to {name}", None
                self._event(now, sid, "released", f"released to {name} (confirmed)")
            elif rq is not None and not ours and custom_mode != rq.mode:
                vc.state, vc.request = Control.LOST, None
                vc.reason = f"mode changed to {name} by someone else during release"
                self._event(now, sid, "lost", vc.reason)

    def ack(self, sid: int, command: int, result: int, now: float) -> None:
        """A COMMAND_ACK for our DO_SET_MODE (other commands are the service's to log)."""
        vc = self.vehicles.get(sid)
        if vc is None or command != CMD_DO_SET_MODE or vc.request is None:
            return
        rq = vc.request
        if rq.acked is not None and rq.acked != IN_PROGRESS:
            return  # a repeated ACK (PX4 answers a mode request twice)
        rq.acked, rq.acked_s = result, now
        name = self.mode_name(rq.mode)
        res = RESULT_NAMES.get(result, str(result))
        if result in (ACCEPTED, IN_PROGRESS):
            if vc.state is Control.TAKING and result == ACCEPTED:
                self._commanded(vc, now, taken=True)  # confirmed by the next HEARTBEAT
            elif vc.state is Control.RELEASING and result == ACCEPTED and vc.last_mode == rq.mode:
                vc.state, vc.request = Control.RELEASED, None
                vc.reason = f"released to {name}"
                self._event(now, sid, "released", f"released to {name} (confirmed)")
            return
        if result == TEMPORARILY_REJECTED and rq.tries < self.policy.max_tries:
            self._event(now, sid, "ack", f"{name} temporarily rejected; will ask again")
            return  # the retry timer asks again
        if vc.state is Control.TAKING:
            vc.state, vc.request = Control.REFUSED, None
            vc.reason = f"refused {name}: {res}"
            self._event(now, sid, "refused", vc.reason)
        elif vc.state is Control.RELEASING:
            vc.state, vc.request = Control.UNCONFIRMED, None
            vc.reason = f"release to {name} refused: {res}"
            self._event(now, sid, "unconfirmed", vc.reason)

    def status_text(self, sid: int, severity: int, text: str, now: float) -> None:
        """A STATUSTEXT: a failsafe is reported and respected (the vehicle is let go)."""
        if not is_failsafe_text(text):
            return
        vc = self.of(sid)
        self._event(now, sid, "failsafe", text)
        if self.commandable(sid) and vc.state in (Control.COMMANDED, Control.TAKING):
            self._lose(vc, now, f"failsafe: {text}")

    def reboot(self, sid: int, now: float) -> None:
        """The vehicle's clock restarted: whatever it does now, the service did not ask."""
        vc = self.of(sid)
        self._event(now, sid, "reboot", "autopilot rebooted (time_boot restarted)")
        if self.commandable(sid) and vc.state in (Control.COMMANDED, Control.TAKING):
            self._lose(vc, now, "autopilot rebooted")

    def stalled(self, now: float) -> None:
        """The service itself was stalled: re-read every vehicle's mode before commanding."""
        for vc in self.vehicles.values():
            if vc.state in (Control.COMMANDED, Control.TAKING):
                vc.resync_after_s = now

    def ask(self, sid: int, now: float) -> str:
        """The user asks for a vehicle (again): a lost, refused or released vehicle becomes a
        candidate to be taken once more. Returns what was done."""
        vc = self.of(sid)
        if not self.commandable(sid):
            return f"{sid}: not ours to command"
        if vc.state in (Control.COMMANDED, Control.TAKING):
            return f"{sid}: already {vc.state.value}"
        vc.state, vc.request, vc.fit_since_s = Control.CANDIDATE, None, math.nan
        vc.reason = "asked for by the user"
        self._event(now, sid, "asked", "the user asked to take it")
        return f"{sid}: will be taken when fit"

    # ------------------------------------------------------------------ per tick
    def step(self, now: float, fitness: dict[int, Fitness]) -> list[tuple[int, int]]:
        """Advance every vehicle; returns the mode requests to send now as (sid, mode)."""
        out: list[tuple[int, int]] = []
        for sid, fit in fitness.items():
            vc = self.of(sid)
            if not self.commandable(sid):
                continue
            if vc.state is Control.CANDIDATE:
                # a vehicle someone already put in the service's mode is handed over as it is
                # (its setpoints climb it back above the floor); one to take must be up there
                why = self._unfit(fit, adopt=self.controllable(fit.custom_mode))
                if why:
                    vc.reason, vc.fit_since_s = why, math.nan
                    continue
                if self.controllable(fit.custom_mode):
                    self._commanded(vc, now, taken=False)  # already guided: handed over
                    continue
                if not self.policy.take_control:
                    vc.reason = f"in {self.mode_name(fit.custom_mode)}; not taking control"
                    continue
                if math.isnan(vc.fit_since_s):
                    vc.fit_since_s = now
                vc.state, vc.reason = Control.TAKING, "pre-stream before the mode request"
                vc.request = Request(self.control_mode, fit.custom_mode, now, tries=0)
            if vc.state is Control.TAKING:
                self._retry(vc, now, fit, out, take=True)
            elif vc.state is Control.RELEASING:
                self._retry(vc, now, fit, out, take=False)
        return out

    def _retry(
        self, vc: VehicleControl, now: float, fit: Fitness, out: list[tuple[int, int]], take: bool
    ) -> None:
        rq = vc.request
        assert rq is not None
        pol = self.policy
        if rq.tries == 0:  # waiting out the pre-stream
            if now - vc.fit_since_s >= pol.prestream_s:
                rq.sent_s, rq.tries = now, 1
                out.append((vc.system_id, rq.mode))
                vc.reason = "mode request sent"
            return
        waited = now - rq.sent_s
        unanswered = rq.acked is None and waited >= pol.reply_timeout_s
        temp = rq.acked == TEMPORARILY_REJECTED and waited >= pol.retry_backoff_s
        unconfirmed = rq.acked == ACCEPTED and waited >= pol.reply_timeout_s + pol.grace_s
        if not (unanswered or temp or unconfirmed):
            return
        if rq.tries >= pol.max_tries:
            what = "no answer" if rq.acked is None else "never confirmed by HEARTBEAT"
            if take:
                vc.state, vc.request = Control.REFUSED, None
                vc.reason = f"take-control {what} after {rq.tries} requests"
                self._event(now, vc.system_id, "refused", vc.reason)
            else:
                vc.state, vc.request = Control.UNCONFIRMED, None
                vc.reason = f"release {what} after {rq.tries} requests"
                self._event(now, vc.system_id, "unconfirmed", vc.reason)
            return
        rq.tries += 1
        rq.sent_s, rq.acked, rq.acked_s = now, None, math.nan
        out.append((vc.system_id, rq.mode))

    def _unfit(self, fit: Fitness, adopt: bool = False) -> str:
        """Why a vehicle may not be taken (or, ``adopt``, handed over) now; '' if it may."""
        if not fit.heard:
            return "never heard"
        if not fit.fresh:
            return "stale link"
        if not fit.armed:
            return "disarmed"
        if adopt:
            return ""
        if not math.isfinite(fit.altitude_m):
            return "no position yet"
        floor = self.policy.min_altitude_m
        if fit.altitude_m < floor:
            return f"below the floor ({fit.altitude_m:.0f} m < {floor:.0f} m)"
        if not (self.controllable(fit.custom_mode) or self.takeable(fit.custom_mode)):
            return f"in {self.mode_name(fit.custom_mode)}: not a mode to take from"
        return ""

    def _commanded(self, vc: VehicleControl, now: float, taken: bool) -> None:
        was_taking = vc.state is Control.TAKING
        vc.state = Control.COMMANDED
        vc.taken_by_us = vc.taken_by_us or taken or was_taking
        vc.reason = "commanded"
        if was_taking:
            self._event(now, vc.system_id, "taken", "taken: in the service's mode")
        elif not vc.taken_by_us:
            self._event(now, vc.system_id, "adopted", "handed over by the pilot (already guided)")
        else:
            self._event(now, vc.system_id, "taken", "taken")
        if vc.request is not None and vc.request.acked is None:
            vc.request = None  # confirmed by HEARTBEAT before any ACK

    def _lose(self, vc: VehicleControl, now: float, why: str) -> None:
        vc.state, vc.request, vc.reason = Control.LOST, None, why
        self._event(now, vc.system_id, "lost", f"{why}: no longer commanded (never retaken)")

    # ------------------------------------------------------------------ release
    def begin_release(self, now: float, modes: dict[int, int]) -> list[int]:
        """Start releasing every vehicle the service took and that is still in its mode.

        ``modes``: each vehicle's last known custom mode. Returns the ids to release.
        """
        out = []
        for sid, vc in self.vehicles.items():
            asked = vc.state is Control.TAKING and vc.request is not None and vc.request.tries > 0
            if not (self.commandable(sid) and (vc.taken_by_us or asked)):
                continue
            if vc.state not in (Control.COMMANDED, Control.TAKING):
                continue
            if not self.controllable(modes.get(sid, -1)):
                continue
            vc.state = Control.RELEASING
            vc.request = Request(self.release_mode, modes.get(sid, -1), now)
            vc.reason = "releasing"
            out.append(sid)
        return out

    def releasing(self) -> list[int]:
        return [s for s, vc in self.vehicles.items() if vc.state is Control.RELEASING]

    def finish_release(self, now: float) -> None:
        """The release time is up: whatever is still releasing stays unconfirmed."""
        for vc in self.vehicles.values():
            if vc.state is Control.RELEASING:
                vc.state, vc.request = Control.UNCONFIRMED, None
                vc.reason = "release not confirmed in time"
                self._event(now, vc.system_id, "unconfirmed", vc.reason)

    def summary(self, ids: Iterable[int]) -> dict[str, list[int]]:
        """Ids by final state."""
        out: dict[str, list[int]] = {}
        for sid in ids:
            st = self.vehicles[sid].state.value if sid in self.vehicles else "never heard"
            out.setdefault(st, []).append(sid)
        return out


@dataclass
class AckLog:
    """Every COMMAND_ACK the service read, by command and result; refusals kept for reports."""

    counts: dict[tuple[int, int], int] = field(default_factory=dict)
    refusals: list[tuple[float, int, int, int]] = field(default_factory=list)

    def add(self, now: float, sid: int, command: int, result: int) -> None:
        key = (command, result)
        self.counts[key] = self.counts.get(key, 0) + 1
        if result not in (ACCEPTED, IN_PROGRESS):
            self.refusals.append((now, sid, command, result))
