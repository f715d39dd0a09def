"""ODrive CAN Simple in realtime: an answer that comes after its period's deadline is that period's, never
the next's.

CAN Simple answers carry no period number: the master matches them to its RTR polls by order (the axis
answers every RTR, in order). As in ``test_mit_late_replies``, the loop runs its realtime path
(``MasterLoop`` on a virtual realtime clock) against the emulated axis (``OdriveDrive``); the link hands
each frame to the axis at its send time plus a latency the test chooses (in order), and the answers to
the master then. The axis is set up for polling (``encoder_rate_ms = 0``) so that every estimate answers
a poll, and the plant moves at a constant speed, so every sample is a different position.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import pytest

from hil.process.loop import MasterLoop
from hil.wire.profile import Feedback, Frame, ProfileSettings
from hil.wire.profiles.odrive_drive import OdriveDrive
from hil.wire.profiles.odrive_master import OdriveMaster
from hil.wire.profiles.odrive_wire import Cmd, split_id
from tests.unit.test_mit_late_replies import DT, SPEED, MovingPlant, SimClock


@dataclass
class Request:
    frame: Frame
    sent: float
    period: int | None
    due: float = 0.0
    answer_position: float | None = None  # rad: the estimate it was answered with (polls)

    @property
    def is_poll(self) -> bool:
        return self.frame.is_remote_frame and split_id(self.frame.arbitration_id)[1] == Cmd.GET_ENCODER_ESTIMATES


Latency = Callable[[Request], float]  # in periods
Fate = Callable[[Request], int]  # how many times its answers arrive


@dataclass
class DelayLink:
    drive: OdriveDrive
    plant: MovingPlant
    clock: SimClock
    latency: Latency
    fate: Fate
    requests: list[Request] = field(default_factory=list)
    queue: deque[Request] = field(default_factory=deque)
    inbox: deque[tuple[float, Frame]] = field(default_factory=deque)

    def send(self, frames: Sequence[Frame]) -> None:
        for f in frames:
            req = Request(f, self.clock.t, self.clock.period_of(self.clock.t))
            ahead = self.requests[-1].due if self.requests else 0.0
            req.due = max(ahead, req.sent + self.latency(req) * DT)
            self.requests.append(req)
            self.queue.append(req)

    def _arrive(self, at: float, frames: Sequence[Frame], times: int = 1) -> None:
        at = max(at, self.inbox[-1][0] if self.inbox else 0.0)
        for f in frames:
            self.inbox.extend([(at, f)] * times)

    def _handle_until(self, t: float) -> None:
        while self.queue and self.queue[0].due <= t:
            req = self.queue.popleft()
            now, self.clock.t = self.clock.t, req.due
            answers = self.drive.on_frame(req.frame, self.plant, req.due)
            self.clock.t = now
            if req.is_poll:
                turns = self.drive.codec.decode(Cmd.GET_ENCODER_ESTIMATES, answers[0].data)[0]
                req.answer_position = turns * self.drive.s.units_per_turn
            self._arrive(req.due, answers, self.fate(req))
        self._arrive(t, self.drive.cyclic(self.plant, t))  # heartbeats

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
    master: OdriveMaster
    link: DelayLink
    used: dict[int, float]

    def polls(self) -> dict[int, Request]:
        return {r.period: r for r in self.link.requests if r.is_poll and r.period is not None}

    def assert_every_law_saw_its_own_poll(self) -> None:
        polls = self.polls()
        for k, position in self.used.items():
            assert position == polls[k].answer_position, f"period {k} was given the answer to another poll"


POLLED = {"encoder_rate_ms": 0, "units_per_turn": 1.0}  # every estimate answers a poll; positions in turns


def run(generation: str, cycles: int, latency: Latency, fate: Fate = lambda req: 1, options: dict = POLLED) -> Run:
    settings = ProfileSettings(mode="realtime", period=DT, counts_per_unit=1e6, options=options)
    clock = SimClock(DT)
    drive, master = OdriveDrive(generation, settings), OdriveMaster(generation, settings)
    link = DelayLink(drive, MovingPlant(clock), clock, latency, fate)
    used: dict[int, float] = {}

    def law(k: int, fb: Feedback) -> float:
        assert fb.cycle == k
        used[k] = fb.position
        return 0.0

    loop = MasterLoop(master, law, link, clock, cycles=cycles, startup_timeout=5.0, liveness_timeout=1.0)
    loop.run()
    return Run(loop, master, link, used)


def poll_of(period: int, req: Request) -> bool:
    return req.period == period and req.frame.is_remote_frame


@pytest.mark.parametrize("generation", ["0.5", "0.6"])
def test_on_time_every_period_is_answered_by_its_own_poll(generation: str) -> None:
    r = run(generation, 40, latency=lambda req: 0.1)
    assert sorted(r.used) == list(range(40)) and r.loop.overruns == 0
    r.assert_every_law_saw_its_own_poll()
    assert r.master.stale_frames == 0


@pytest.mark.parametrize("generation", ["0.5", "0.6"])
@pytest.mark.parametrize("late", [1.5, 2.5])
def test_a_late_answer_is_stale_and_the_next_periods_get_their_own(generation: str, late: float) -> None:
    """The axis answers period 10's polls 1.5 (2.5) periods late: period 10 (and 11, whose polls queue
    behind them) go without feedback; the late answers (estimate and torque) are stale, not taken for a
    later period's."""
    r = run(generation, 40, latency=lambda req: late if poll_of(10, req) else 0.1)
    missed = set(range(40)) - set(r.used)
    assert missed == set(range(10, 10 + int(late)))
    assert r.loop.overruns == len(missed)
    r.assert_every_law_saw_its_own_poll()
    assert r.master.stale_frames == 2 * len(missed)


@pytest.mark.parametrize("generation", ["0.5", "0.6"])
def test_a_duplicated_answer_is_stale(generation: str) -> None:
    r = run(generation, 40, latency=lambda req: 0.1, fate=lambda req: 2 if poll_of(10, req) else 1)
    assert sorted(r.used) == list(range(40))
    r.assert_every_law_saw_its_own_poll()
    assert r.master.stale_frames == 2


@pytest.mark.parametrize("generation", ["0.5", "0.6"])
def test_a_lost_answer_is_given_up_and_no_period_takes_another_s(generation: str) -> None:
    """The answers to period 10's polls never come. Period 10 hears nothing; from 11 on each period's
    answers are counted against the poll before (stale, estimate and torque) until ``resync_periods``
    period starts in a row with the count held up while the axis answers: then the oldest is given up."""
    r = run(generation, 60, latency=lambda req: 0.1, fate=lambda req: 0 if poll_of(10, req) else 1)
    n = r.master.resync_periods
    assert n == 3  # 5 ms, at least 3 periods
    assert set(range(60)) - set(r.used) == set(range(10, 11 + n))
    r.assert_every_law_saw_its_own_poll()
    assert r.master.lost_answers == 1 and r.master.stale_frames == 2 * n and r.loop.overruns == n + 1


def test_cyclic_estimates_never_give_a_period_a_sample_from_before_it() -> None:
    """The axis also sends its estimate every 10 ms on its own clock (the default): a period is complete
    on its own torque answer, with the latest estimate before it, never one sampled before it opened,
    also when period 10's polls are answered 1.5 periods late."""
    settings = {"units_per_turn": 1.0}  # encoder_rate_ms: the default
    r = run("0.6", 40, latency=lambda req: 1.5 if poll_of(10, req) else 0.1, options=settings)
    assert set(range(40)) - set(r.used) == {10}
    for k, position in r.used.items():
        assert SPEED * r.link.clock.opens(k) - 1e-6 <= position <= SPEED * r.link.clock.opens(k + 1), k
