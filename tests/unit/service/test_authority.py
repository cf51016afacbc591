"""The pilot's authority over the service (authority.ControlLedger), as plain logic."""

from __future__ import annotations

import math

import hypothesis.strategies as st
from hypothesis import settings
from hypothesis.stateful import RuleBasedStateMachine, invariant, precondition, rule

from swarm_guidance.service.authority import (
    ACCEPTED,
    CMD_DO_SET_MODE,
    DENIED,
    TEMPORARILY_REJECTED,
    Control,
    ControlLedger,
    ControlPolicy,
    Fitness,
    is_failsafe_text,
)

MANUAL, CIRCLE, AUTO, RTL, LOITER, GUIDED = 0, 1, 10, 11, 12, 15
TAKEABLE = {LOITER, CIRCLE, AUTO}
NAMES = {MANUAL: "MANUAL", CIRCLE: "CIRCLE", AUTO: "AUTO", RTL: "RTL", LOITER: "LOITER",
         GUIDED: "GUIDED"}  # fmt: skip


def name(mode: int) -> str:
    return NAMES.get(mode, f"mode {mode}")


def ledger(take: bool = True, **kw: float) -> ControlLedger:
    return ControlLedger(
        ControlPolicy(take_control=take, min_altitude_m=60.0, **kw),  # type: ignore[arg-type]
        GUIDED, LOITER, lambda m: m == GUIDED, lambda m: m in TAKEABLE, name,
    )  # fmt: skip


def fit(mode: int = LOITER, alt: float = 100.0, armed: bool = True, fresh: bool = True) -> Fitness:
    return Fitness(heard=True, fresh=fresh, armed=armed, altitude_m=alt, custom_mode=mode)


def take(led: ControlLedger, sid: int = 1, t: float = 0.0) -> None:
    assert led.step(t, {sid: fit()}) == [(sid, GUIDED)]
    led.ack(sid, CMD_DO_SET_MODE, ACCEPTED, t + 0.02)
    led.heartbeat(sid, GUIDED, t + 0.5)
    assert led.commanded(sid)


def test_a_fit_vehicle_is_taken_once_and_a_pilot_mode_change_ends_it_for_good():
    led = ledger()
    take(led)
    assert led.vehicles[1].taken_by_us
    led.heartbeat(1, RTL, 2.0)  # the ground station switched it to RTL
    vc = led.vehicles[1]
    assert vc.state is Control.LOST
    assert "RTL" in vc.reason
    assert not led.commanded(1)
    assert not led.streams_setpoints(1)
    led.heartbeat(1, GUIDED, 3.0)  # even back in GUIDED (by the pilot) it stays lost
    for k in range(100):
        assert led.step(4.0 + k, {1: fit(GUIDED)}) == []
    assert not led.commanded(1)
    assert [e.kind for e in led.events] == ["taken", "lost"]
    # at the end it is left in the pilot's mode
    assert led.begin_release(200.0, {1: RTL}) == []


def test_a_heartbeat_sent_before_the_switch_does_not_count_as_a_mode_change():
    led = ledger()
    assert led.step(0.0, {1: fit()}) == [(1, GUIDED)]
    led.ack(1, CMD_DO_SET_MODE, ACCEPTED, 0.05)
    led.heartbeat(1, LOITER, 0.3)  # sent by the vehicle just before the ACK
    assert led.commanded(1)
    led.heartbeat(1, GUIDED, 1.0)
    led.heartbeat(1, LOITER, 2.0)  # now it is a real change
    assert led.vehicles[1].state is Control.LOST


def test_a_vehicle_that_accepts_but_never_switches_is_not_commanded():
    led = ledger(grace_s=1.5)
    led.step(0.0, {1: fit()})
    led.ack(1, CMD_DO_SET_MODE, ACCEPTED, 0.05)
    led.heartbeat(1, LOITER, 2.0)
    assert led.vehicles[1].state is Control.LOST
    assert "stayed in" in led.vehicles[1].reason


def test_a_refusal_is_reported_and_not_retried():
    led = ledger()
    led.step(0.0, {1: fit()})
    led.ack(1, CMD_DO_SET_MODE, DENIED, 0.05)
    led.ack(1, CMD_DO_SET_MODE, DENIED, 0.06)  # PX4 answers twice
    assert led.vehicles[1].state is Control.REFUSED
    assert "DENIED" in led.vehicles[1].reason
    assert [e.kind for e in led.events] == ["refused"]
    assert all(led.step(t, {1: fit()}) == [] for t in range(1, 60))


def test_no_answer_is_asked_again_a_bounded_number_of_times():
    led = ledger(reply_timeout_s=1.5, max_tries=3)
    sent = [(t, r) for t in (0.1 * k for k in range(200)) for r in led.step(t, {1: fit()})]
    assert [round(t, 1) for t, _ in sent] == [0.0, 1.5, 3.0]
    assert led.vehicles[1].state is Control.REFUSED
    assert "no answer" in led.vehicles[1].reason


def test_temporarily_rejected_is_retried_after_the_backoff():
    led = ledger(retry_backoff_s=1.0)
    led.step(0.0, {1: fit()})
    led.ack(1, CMD_DO_SET_MODE, TEMPORARILY_REJECTED, 0.1)
    assert led.step(0.5, {1: fit()}) == []
    assert led.step(1.0, {1: fit()}) == [(1, GUIDED)]
    led.ack(1, CMD_DO_SET_MODE, ACCEPTED, 1.1)
    assert led.commanded(1)


def test_why_a_vehicle_is_not_taken():
    led = ledger()
    cases = {
        1: (fit(armed=False), "disarmed"),
        2: (fit(alt=58.3), "below the floor (58 m < 60 m)"),
        3: (fit(mode=MANUAL), "in MANUAL: not a mode to take from"),
        4: (fit(fresh=False), "stale link"),
        5: (Fitness(False, False, False, math.nan, -1), "never heard"),
        6: (fit(mode=RTL), "in RTL: not a mode to take from"),
    }
    assert led.step(0.0, {s: f for s, (f, _) in cases.items()}) == []
    for sid, (_, why) in cases.items():
        assert led.vehicles[sid].state is Control.CANDIDATE
        assert led.vehicles[sid].reason == why


def test_a_vehicle_below_the_floor_is_taken_once_it_climbs_above():
    led = ledger()
    assert led.step(0.0, {1: fit(alt=50.0)}) == []
    assert led.step(1.0, {1: fit(alt=61.0)}) == [(1, GUIDED)]


def test_a_passive_service_never_changes_a_mode_and_releases_nothing():
    led = ledger(take=False)
    assert led.step(0.0, {1: fit(), 2: fit(GUIDED)}) == []
    assert not led.commanded(1)
    assert led.commanded(2)  # the pilot put it in GUIDED: handed over
    assert not led.vehicles[2].taken_by_us
    assert led.begin_release(10.0, {1: LOITER, 2: GUIDED}) == []


def test_release_only_what_was_taken_and_is_still_guided_confirmed_by_ack_and_heartbeat():
    led = ledger()
    take(led, 1)
    take(led, 2)
    take(led, 3)
    led.heartbeat(3, RTL, 5.0)  # lost to the pilot
    todo = led.begin_release(10.0, {1: GUIDED, 2: GUIDED, 3: RTL})
    assert sorted(todo) == [1, 2]
    led.ack(1, CMD_DO_SET_MODE, ACCEPTED, 10.05)
    assert led.vehicles[1].state is Control.RELEASING  # the ACK alone does not confirm
    led.heartbeat(1, LOITER, 10.5)
    assert led.vehicles[1].state is Control.RELEASED
    # vehicle 2 never answers: asked again, then reported unconfirmed
    sent = [r for t in (10.0 + 0.1 * k for k in range(100))
            for r in led.step(t, {2: fit(GUIDED)})]  # fmt: skip
    assert sent == [(2, LOITER), (2, LOITER)]
    assert led.vehicles[2].state is Control.UNCONFIRMED
    assert led.vehicles[3].state is Control.LOST
    s = led.summary([1, 2, 3])
    assert s == {"released": [1], "unconfirmed": [2], "lost": [3]}


def test_a_failsafe_text_ends_control_and_its_end_does_not():
    assert is_failsafe_text("Failsafe. Short event on: type=1/reason=3")
    assert is_failsafe_text("Failsafe activated: Offboard control lost")
    assert not is_failsafe_text("Failsafe. Short event off: reason=3")
    assert not is_failsafe_text("Mission: 1 WP")
    led = ledger()
    take(led)
    led.status_text(1, 4, "Failsafe. Short event off: reason=3", 3.0)
    assert led.commanded(1)
    led.status_text(1, 2, "Failsafe. Long event on: type=2/reason=3", 4.0)
    assert led.vehicles[1].state is Control.LOST
    assert "failsafe" in led.vehicles[1].reason


def test_after_a_stall_nothing_is_commanded_until_a_newer_heartbeat():
    led = ledger()
    take(led)
    led.stalled(10.0)
    assert not led.commanded(1)
    led.heartbeat(1, GUIDED, 10.0)  # from the backlog read at the same instant
    assert not led.commanded(1)
    led.heartbeat(1, GUIDED, 10.4)
    assert led.commanded(1)


def test_a_reboot_ends_control():
    led = ledger()
    take(led)
    led.reboot(1, 5.0)
    assert led.vehicles[1].state is Control.LOST


def test_the_user_can_ask_for_a_lost_vehicle_again():
    led = ledger()
    take(led)
    led.heartbeat(1, LOITER, 3.0)
    assert led.vehicles[1].state is Control.LOST
    led.ask(1, 4.0)
    take(led, 1, 5.0)


def test_px4_setpoints_stream_before_the_mode_request():
    led = ledger(prestream_s=1.0)
    assert led.step(0.0, {1: fit()}) == []
    assert led.streams_setpoints(1)
    assert not led.commanded(1)
    assert led.step(0.5, {1: fit()}) == []
    assert led.step(1.0, {1: fit()}) == [(1, GUIDED)]


def test_companion_mode_neither_takes_nor_releases_other_vehicles():
    led = ControlLedger(ControlPolicy(take_control=True), GUIDED, LOITER,
                        lambda m: m == GUIDED, lambda m: m in TAKEABLE, name,
                        commandable=lambda s: s == 3)  # fmt: skip
    assert led.step(0.0, {1: fit(), 3: fit()}) == [(3, GUIDED)]
    assert led.follows_law(1, GUIDED)  # another companion's vehicle in GUIDED: a neighbour
    assert not led.follows_law(1, LOITER)  # loitering: an obstacle
    led.ack(3, CMD_DO_SET_MODE, ACCEPTED, 0.1)
    assert led.begin_release(1.0, {1: GUIDED, 3: GUIDED}) == [3]


class LedgerMachine(RuleBasedStateMachine):
    """Any sequence of heartbeats, ACKs, texts, stalls and ticks keeps the pilot's authority."""

    def __init__(self) -> None:
        super().__init__()
        self.take_control = True
        self.led = ledger()
        self.t = 0.0
        self.modes = {1: LOITER, 2: LOITER}
        self.lost_since: dict[int, float] = {}
        self.requests: list[tuple[float, int, int]] = []

    @rule(passive=st.booleans())
    @precondition(lambda self: self.t == 0.0)
    def choose(self, passive: bool) -> None:
        self.take_control = not passive
        self.led = ledger(take=not passive)

    @rule(dt=st.floats(0.01, 2.0), alt=st.floats(0.0, 200.0), armed=st.booleans())
    def tick(self, dt: float, alt: float, armed: bool) -> None:
        self.t += dt
        f = {s: fit(m, alt, armed) for s, m in self.modes.items()}
        for sid, mode in self.led.step(self.t, f):
            self.requests.append((self.t, sid, mode))
            assert mode == GUIDED
            assert sid not in self.lost_since, "a lost vehicle was taken back"
            assert self.take_control, "a passive service asked for a mode"

    @rule(sid=st.sampled_from([1, 2]), mode=st.sampled_from([MANUAL, RTL, LOITER, GUIDED]))
    def heartbeat(self, sid: int, mode: int) -> None:
        self.t += 0.01
        was = self.led.vehicles.get(sid)
        before = was.state if was is not None else None
        self.modes[sid] = mode
        self.led.heartbeat(sid, mode, self.t)
        now = self.led.vehicles[sid].state
        if now is Control.LOST and before is not Control.LOST:
            self.lost_since[sid] = self.t

    @rule(sid=st.sampled_from([1, 2]), result=st.sampled_from([0, 1, 2, 3, 4, 5]))
    def ack(self, sid: int, result: int) -> None:
        self.led.ack(sid, CMD_DO_SET_MODE, result, self.t)

    @rule(sid=st.sampled_from([1, 2]))
    def failsafe(self, sid: int) -> None:
        self.led.status_text(sid, 2, "Failsafe. Long event on: type=2/reason=3", self.t)
        vc = self.led.vehicles.get(sid)
        if vc is not None and vc.state is Control.LOST:
            self.lost_since.setdefault(sid, self.t)

    @rule()
    def stall(self) -> None:
        self.led.stalled(self.t)

    @invariant()
    def lost_stays_lost(self) -> None:
        for sid in self.lost_since:
            assert self.led.vehicles[sid].state is Control.LOST
            assert not self.led.commanded(sid)

    @invariant()
    def commanded_only_in_guided(self) -> None:
        for sid, vc in self.led.vehicles.items():
            if self.led.commanded(sid) and vc.request is None:
                assert self.modes[sid] == GUIDED

    @invariant()
    def passive_never_releases(self) -> None:
        if not self.take_control:
            assert self.led.begin_release(self.t, dict(self.modes)) == []


TestLedgerMachine = LedgerMachine.TestCase
TestLedgerMachine.settings = settings(max_examples=150, stateful_step_count=40, deadline=None)
