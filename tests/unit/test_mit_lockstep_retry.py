"""MIT mode in lockstep: a lost reply costs one retry, and the plant still advances once per period.

In lockstep the loop waits for each period's reply and, none within ``RETRY_S``, sends the period's
poll again (``MasterLoop._collect_retrying``). MIT frames carry no period number, so the emulated motor
tells a repeated poll from the next period's by what came between: in lockstep the master sends each
period's command with the next period's poll, so a poll with no command since the last one repeats
that period's (answered with the same sample, the plant not moved). The master, on opening a period
again, knows that nothing it sent before is still to be answered (``RETRY_S`` of silence), and
counts afresh. The run here is the offline run (the same loop, profile and plant), with one reply lost
on the way to the master: it is the offline run bit for bit, with one retry.
"""

from __future__ import annotations

import tomllib
from collections.abc import Callable, Sequence

import numpy as np
import pytest

from controller.node import ControllerNode
from hil.process.loop import MasterLoop, MemoryLink, VirtualClock, attach
from hil.scenario import profile_options, scenarios_from_dict
from hil.wire.profile import Frame, ProfileSettings, get_profile
from hil.wire.profiles.mit_wire import ENTER_MOTOR_MODE
from plant_emulator.node import LockstepPlant, PlantNode
from tests.rigutil import SCENARIOS

CYCLES = 300
MIT = {"p_max": 4.0, "v_max": 2.0, "t_max": 1.0}  # the rig tests' ranges for the windup scenario


class LossyLink(MemoryLink):
    """The memory link, losing the frames ``lose`` picks: a request to the motor (``reply`` None) or a
    reply, by the number of polls sent so far."""

    def __init__(self, *args: object, lose: Callable[[int, Frame, Frame | None], bool]) -> None:
        super().__init__(*args)  # type: ignore[arg-type]
        self.lose, self.replies, self.polls = lose, 0, 0

    def send(self, frames: Sequence[Frame]) -> None:
        for f in frames:
            if not self.drive.accepts(f):
                continue
            is_poll = bytes(f.data) == ENTER_MOTOR_MODE
            self.polls += is_poll
            if self.lose(self.polls, f, None):
                continue
            for reply in self.drive.on_frame(f, self.plant, self.clock.t):
                self.replies += 1
                if not self.lose(self.polls, f, reply):
                    self.inbox.append(reply)

    def recv(self, timeout: float) -> Frame | None:
        return super().recv(timeout)


def run(lose: Callable[[int, Frame, Frame | None], bool] | None) -> tuple[PlantNode, MasterLoop]:
    raw = tomllib.loads((SCENARIOS / "windup.toml").read_text())
    raw["scenario"]["duration"] = CYCLES / raw["scenario"]["rate_hz"]
    raw.setdefault("profile", {})["mit"] = MIT
    (scn,) = scenarios_from_dict(raw, ["Tt=1"])
    prof = get_profile("mit")
    settings = ProfileSettings(
        mode="offline", period=scn.dt, counts_per_unit=scn.drive.encoder_counts_per_unit,
        options=profile_options(scn, "mit"),
    )  # fmt: skip
    master, drive = prof.make_master(settings), prof.make_drive(settings)
    plant = PlantNode(scn)
    ctrl = ControllerNode(scn, master.torque_range)
    clock = VirtualClock()
    link = MemoryLink(drive, LockstepPlant(plant), clock) if lose is None else LossyLink(
        drive, LockstepPlant(plant), clock, lose=lose
    )  # fmt: skip
    loop = MasterLoop(master, ctrl.compute, link, clock, cycles=scn.cycles, liveness_timeout=2.0)
    attach(master, None)
    attach(drive, None)
    try:
        loop.run()
    finally:
        loop.stop()
    plant.trace.trim("t")
    return plant, loop


def columns(plant: PlantNode) -> dict[str, np.ndarray]:
    return {name: np.asarray(plant.trace.column(name)) for name in ("t", "x", "v", "applied")}


@pytest.mark.parametrize("what", ["poll's reply", "command's reply", "poll"])
def test_a_lost_frame_costs_one_retry_and_the_run_equals_offline(what: str) -> None:
    """Once: the reply to period 100's poll, or to period 99's command (sent with period 100's poll), or
    period 100's poll itself is lost. Period 100 is opened again once; every later period is answered
    at the first try, and the plant's trajectory is the offline run's bit for bit."""
    want_poll = what != "command's reply"
    want_request = what == "poll"

    def lose(polls: int, sent: Frame, reply: Frame | None) -> bool:
        is_poll = bytes(sent.data) == ENTER_MOTOR_MODE
        # polls counts the motor-mode entry of start-up as well: poll k is the (k + 2)nd
        at = polls == (102 if want_poll else 101)
        return (reply is None) == want_request and is_poll == want_poll and at and not lose.done  # type: ignore[attr-defined]

    lose.done = False  # type: ignore[attr-defined]

    def once(polls: int, sent: Frame, reply: Frame | None) -> bool:
        if lose(polls, sent, reply):
            lose.done = True  # type: ignore[attr-defined]
            return True
        return False

    ref, ref_loop = run(None)
    got, loop = run(once)
    assert lose.done  # type: ignore[attr-defined]
    assert loop.cycles_done == ref_loop.cycles_done == CYCLES
    assert loop.retries == 1 and ref_loop.retries == 0
    assert loop.master.lost_answers == 1  # type: ignore[attr-defined]  # the request whose reply never came
    assert got.period == ref.period  # the plant advanced exactly once per period
    a, b = columns(ref), columns(got)
    for name in a:
        assert np.array_equal(a[name], b[name]), name
