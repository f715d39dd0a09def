"""MIT mode in realtime: a reply that comes after its period's deadline is that period's, never the next's.

MIT replies carry no period number: the master matches them to its requests by order. The rig's loop
runs here in its realtime path (``MasterLoop`` with a realtime clock) against the emulated motor
(``MitDrive``), on a virtual clock so that lateness is exact and no test waits on a stopwatch: the link
hands each request to the motor at its send time plus a latency the test chooses (in order, as a CAN
controller transmits), and its reply to the master then. The plant moves at a constant speed, so every
sample is a different position, and the test knows which request each reply answered.

The law of period k must see the reply to period k's poll, or nothing (an overrun). A late reply is
dropped and counted stale; a lost one is given up within ``resync_periods`` (counted); a duplicate is
stale too. A round trip longer than a period cannot be told from a lost reply: it is counted as one,
and the law is then given samples less than a period old.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import pytest

from hil.process.loop import MasterLoop
from hil.wire.frames import DriveState
from hil.wire.profile import DriveSample, Feedback, Frame, ProfileSettings
from hil.wire.profiles.mit_drive import MitDrive
from hil.wire.profiles.mit_master import MitMaster
from hil.wire.profiles.mit_wire import ENTER_MOTOR_MODE, unpack_reply
from tests.profile_harness import StubStage

DT = 0.01  # s: the control period
SPEED = 1.0  # rad/s: 10 mrad a period, 26 position quanta of the AK80-9's 16 bits over ±12.5 rad
CPU = 1e6  # encoder counts per rad: finer than the wire


class SimClock:
    """The realtime clock on virtual time: period k opens at t0 + k dt, its answer may take until k + 1."""

    realtime = True

    def __init__(self, dt: float) -> None:
        self.dt, self.t, self.t0 = dt, 0.0, None
        self.period_ns = round(dt * 1e9)

    def now(self) -> float:
        return self.t

    def begin(self) -> None:
        self.t0 = self.t

    def opens(self, k: int) -> float:
        assert self.t0 is not None
        return self.t0 + k * self.dt

    def period_of(self, t: float) -> int | None:
        """The period open at t (None during start-up)."""
        return None if self.t0 is None else math.floor((t - self.t0) / self.dt + 1e-9)

    def wait(self, k: int) -> int:
        self.t = max(self.t, self.opens(k))
        return round((self.t - self.opens(k)) * 1e9)

    def budget(self, k: int) -> float | None:
        return max(0.0, self.opens(k + 1) - self.t)


class MovingPlant:
    """The plant port of a realtime run: the axis moves at SPEED whatever the torque; time is the clock's."""

    def __init__(self, clock: SimClock) -> None:
        self.clock = clock
        self.stage = StubStage(torque_limit=10.0, watchdog_timeout=1.0)
        self.started = False
        self.period = 0

    @property
    def time(self) -> float:
        return self.clock.t

    def expected_period(self) -> int | None:
        return None

    def open_period(self, cycle: int) -> None:
        self.started = True

    def sample(self, cycle: int) -> DriveSample:
        x = SPEED * self.clock.t
        return DriveSample(cycle, self.clock.t, math.floor(x * CPU + 0.5), round(SPEED * CPU), CPU, 0.0, False,
                           DriveState.ENABLED, None, False, 0)  # fmt: skip

    def reject(self, reason: str) -> None:
        raise AssertionError(f"the motor refused a frame: {reason}")

    def event(self, text: str, level: str = "INFO") -> None:
        return None


@dataclass
class Request:
    frame: Frame
    sent: float  # when the master sent it
    period: int | None  # the period open when it was sent (None: start-up)
    due: float = 0.0  # when the motor handles it (and its reply reaches the master)
    reply_position: float | None = None

    @property
    def is_poll(self) -> bool:
        return self.frame.data == ENTER_MOTOR_MODE and self.period is not None


Latency = Callable[[Request], float]  # in periods
Fate = Callable[[Request], int]  # how many times its reply arrives: 1, 0 (lost) or 2 (duplicated)


@dataclass
class DelayLink:
    """Master <-> emulated MIT motor in order: each request is handled ``latency(request)`` periods after
    it was sent (never before the one ahead of it) and its reply arrives ``transit(request)`` periods
    later, ``fate(request)`` times."""

    drive: MitDrive
    plant: MovingPlant
    clock: SimClock
    latency: Latency
    fate: Fate
    transit: Latency = lambda req: 0.0
    stop_spacing: float = 0.0
    requests: list[Request] = field(default_factory=list)
    queue: deque[Request] = field(default_factory=deque)  # sent, not yet handled by the motor
    inbox: deque[tuple[float, Frame]] = field(default_factory=deque)  # replies on their way to the master

    def send(self, frames: Sequence[Frame]) -> None:
        for f in frames:
            req = Request(f, self.clock.t, self.clock.period_of(self.clock.t))
            ahead = self.requests[-1].due if self.requests else 0.0
            req.due = max(ahead, req.sent + self.latency(req) * DT)
            self.requests.append(req)
            self.queue.append(req)

    def _handle_until(self, t: float) -> None:  # (a reply in transit never holds up the motor)
        while self.queue and self.queue[0].due <= t:
            req = self.queue.popleft()
            now, self.clock.t = self.clock.t, req.due  # the motor samples when it handles the frame
            (reply,) = self.drive.on_frame(req.frame, self.plant, req.due)
            self.clock.t = now
            req.reply_position = unpack_reply(reply.data, self.drive.r).position
            arrives = max(req.due + self.transit(req) * DT, self.inbox[-1][0] if self.inbox else 0.0)
            self.inbox.extend([(arrives, reply)] * self.fate(req))

    def recv(self, timeout: float) -> Frame | None:
        end = self.clock.t + timeout
        self._handle_until(end)
        if self.inbox and self.inbox[0][0] <= end:
            at, frame = self.inbox.popleft()
            self.clock.t = max(self.clock.t, at)
            return frame
        self.clock.t = end
        return None


@dataclass
class Run:
    loop: MasterLoop
    master: MitMaster
    link: DelayLink
    clock: SimClock
    used: dict[int, float]  # period -> the position its law was given

    def polls(self) -> dict[int, Request]:
        return {req.period: req for req in self.link.requests if req.is_poll and req.period is not None}

    def assert_every_law_saw_its_own_poll(self) -> None:
        polls = self.polls()
        for k, position in self.used.items():
            assert position == polls[k].reply_position, f"period {k} was given the reply to another request"
            # physically: a sample taken while period k was open (less one position quantum: truncated)
            opened = self.clock.opens(k)
            assert SPEED * opened - 25 / 65535 <= position <= SPEED * (opened + DT), k


def run(
    cycles: int, latency: Latency = lambda req: 0.1, fate: Fate = lambda req: 1, transit: Latency = lambda req: 0.0
) -> Run:
    settings = ProfileSettings(mode="realtime", period=DT, counts_per_unit=CPU)
    clock = SimClock(DT)
    drive, master = MitDrive(settings), MitMaster(settings)
    link = DelayLink(drive, MovingPlant(clock), clock, latency, fate, transit)
    used: dict[int, float] = {}

    def law(k: int, fb: Feedback) -> float:
        assert fb.cycle == k
        used[k] = fb.position
        return 0.1

    loop = MasterLoop(master, law, link, clock, cycles=cycles, startup_timeout=5.0, liveness_timeout=1.0)
    loop.run()
    return Run(loop, master, link, clock, used)


def poll_of(period: int, req: Request) -> bool:
    return req.is_poll and req.period == period


# -- tests -------------------------------------------------------------------------------------------
def test_on_time_every_period_is_answered_by_its_own_poll() -> None:
    r = run(40)
    assert sorted(r.used) == list(range(40)) and r.loop.overruns == 0
    r.assert_every_law_saw_its_own_poll()
    assert r.master.stale_frames == 0 and r.master.lost_answers == 0


@pytest.mark.parametrize("late", [1.5, 2.5])
def test_a_late_reply_is_stale_and_the_next_periods_get_their_own(late: float) -> None:
    """The motor handles period 10's poll 1.5 (2.5) periods late: period 10 (and 11, whose poll queues
    behind it) go without feedback and count as overruns; the late replies are counted stale, not taken
    for a later period's."""
    r = run(40, latency=lambda req: late if poll_of(10, req) else 0.1)
    missed = set(range(40)) - set(r.used)
    assert missed == set(range(10, 10 + math.floor(late)))
    assert r.loop.overruns == len(missed)
    r.assert_every_law_saw_its_own_poll()
    assert r.master.stale_frames == len(missed) and r.master.lost_answers == 0


def test_a_motor_stalled_for_several_periods_answers_each_period_with_its_own_reply() -> None:
    """The motor handles nothing for 4.5 periods (from period 10's poll on), then everything at once: in
    period 14, whose own poll is then answered in time."""
    stall_end = [0.0]

    def latency(req: Request) -> float:
        if req.period == 10 and req.is_poll:
            stall_end[0] = req.sent + 4.5 * DT
        return max(0.1, (stall_end[0] - req.sent) / DT)

    r = run(40, latency=latency)
    assert set(range(40)) - set(r.used) == {10, 11, 12, 13}
    r.assert_every_law_saw_its_own_poll()
    assert r.master.stale_frames == 4 and r.master.lost_answers == 0


def test_a_slow_motor_never_gives_a_law_a_sample_from_before_its_period() -> None:
    """Every reply 1.3 periods late for 20 periods: nothing to tell it from a lost reply for as long
    (the count of unanswered requests stays up), so the master may give one up; even then no law is
    given a sample taken before its period opened, and once the motor is fast again each period has
    its own reply."""
    r = run(60, latency=lambda req: 1.3 if req.period is not None and 10 <= req.period < 30 else 0.1)
    polls = r.polls()
    for k, position in r.used.items():
        assert SPEED * r.clock.opens(k) - 25 / 65535 <= position, f"period {k}: a sample from before it opened"
    assert set(range(32, 60)) <= set(r.used)
    for k in range(32, 60):
        assert r.used[k] == polls[k].reply_position


@pytest.mark.parametrize("from_period", [None, 10])
def test_a_round_trip_longer_than_a_period_looks_like_a_lost_reply_and_is_counted(from_period: int | None) -> None:
    """0.65 periods each way (from the start, or from period 10 on, after 0.05): each reply comes 0.3
    periods into the next period. What timing cannot tell from a lost reply: the count stays up while
    the motor answers, so it is given up (counted: on a bus that loses nothing, lost_answers says the
    round trip outgrew the period), and from then on each period takes the reply that comes during it:
    the previous period's poll, sampled 0.65 periods after it was sent, 0.35 before this one opened."""

    def slow(req: Request) -> float:
        return 0.65 if from_period is None or (req.period is not None and req.period >= from_period) else 0.05

    r = run(40, latency=slow, transit=slow)
    assert r.master.lost_answers > 0
    polls = r.polls()
    for k, position in r.used.items():
        assert SPEED * r.clock.opens(k) - position < SPEED * DT, f"period {k}: a sample older than a period"
    assert all(r.used[k] == polls[k - 1].reply_position for k in range(20, 40))


def test_a_lost_reply_is_given_up_and_counted_and_no_period_takes_another_s_reply() -> None:
    """The reply to period 10's poll never comes. Period 10 hears nothing; from 11 on each poll's reply
    is counted against the request before it (stale), until ``resync_periods`` period starts in a row
    with the count held up while the motor answers: then the oldest request is given up."""
    r = run(60, fate=lambda req: 0 if poll_of(10, req) else 1)
    n = r.master.resync_periods
    assert n == 3  # 5 ms, at least 3 periods
    assert set(range(60)) - set(r.used) == set(range(10, 11 + n))
    r.assert_every_law_saw_its_own_poll()
    assert r.master.lost_answers == 1 and r.loop.overruns == n + 1


def test_a_lost_command_reply_is_given_up_as_well() -> None:
    """Period 10 has its feedback; its command's reply is lost: periods 11 .. 10 + n - 1 go without."""
    r = run(60, fate=lambda req: 0 if req.period == 10 and not req.is_poll else 1)
    assert r.master.lost_answers == 1
    r.assert_every_law_saw_its_own_poll()
    assert set(range(60)) - set(r.used) == set(range(11, 10 + r.master.resync_periods))


def test_a_duplicated_reply_is_stale_and_does_not_shift_the_count() -> None:
    r = run(40, fate=lambda req: 2 if req.period == 10 and not req.is_poll else 1)
    assert sorted(r.used) == list(range(40))
    r.assert_every_law_saw_its_own_poll()
    assert r.master.stale_frames == 1 and r.master.lost_answers == 0


def test_resync_spans_5_ms_or_three_periods() -> None:
    periods = {
        hz: MitMaster(ProfileSettings(mode="realtime", period=1 / hz)).resync_periods for hz in (100, 1000, 2000)
    }
    assert periods == {100: 3, 1000: 5, 2000: 10}
