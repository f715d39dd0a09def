"""MIT and ODrive in lockstep: a lost frame costs one retry, and the plant still advances once per period.

In lockstep the loop waits for each period's reply and, none within ``RETRY_S``, sends the period's
poll again (``MasterLoop._collect_retrying``). MIT and CAN Simple frames carry no period number, so the
emulated drive tells a repeated poll from the next period's by what came between: in lockstep the
master sends each period's command with the next period's poll, so a poll with no command since the
last one repeats that period's (answered with the same sample, the plant not moved). The MIT master,
on opening a period again, knows that nothing it sent before is still to be answered (``RETRY_S`` of
silence), and counts afresh. The run here is the offline run (the same loop, profile and plant), with one reply lost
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
from hil.wire.profiles.odrive_wire import Cmd, split_id
from plant_emulator.node import LockstepPlant, PlantNode
from tests.rigutil import SCENARIOS

CYCLES = 300
MIT = {"p_max": 4.0, "v_max": 2.0, "t_max": 1.0}  # the rig tests' ranges for the windup scenario


def is_poll(frame: Frame) -> bool:
    """The frame that opens a period: MIT's enter-motor-mode, ODrive's Get_Encoder_Estimates RTR."""
    if frame.is_remote_frame:
        return split_id(frame.arbitration_id)[1] == Cmd.GET_ENCODER_ESTIMATES
    return bytes(frame.data) == ENTER_MOTOR_MODE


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
            self.polls += is_poll(f)
            if self.lose(self.polls, f, None):
                continue
            for reply in self.drive.on_frame(f, self.plant, self.clock.t):
                self.replies += 1
                if not self.lose(self.polls, f, reply):
                    self.inbox.append(reply)

    def recv(self, timeout: float) -> Frame | None:
        return super().recv(timeout)


def run(lose: Callable[[int, Frame, Frame | None], bool] | None, profile: str = "mit") -> tuple[PlantNode, MasterLoop]:
    raw = tomllib.loads((SCENARIOS / "windup.toml").read_text())
    raw["scenario"]["duration"] = CYCLES / raw["scenario"]["rate_hz"]
    if profile == "mit":
        raw.setdefault("profile", {})["mit"] = MIT
    (scn,) = scenarios_from_dict(raw, ["Tt=1"])
    prof = get_profile(profile)
    settings = ProfileSettings(
        mode="offline", period=scn.dt, counts_per_unit=scn.drive.encoder_counts_per_unit,
        options=profile_options(scn, profile),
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


PROFILES = ("mit", "odrive-0.5", "odrive-0.6")


@pytest.mark.parametrize("profile", PROFILES)
@pytest.mark.parametrize("what", ["poll's reply", "other reply", "poll"])
def test_a_lost_frame_costs_one_retry_and_the_run_equals_offline(profile: str, what: str) -> None:
    """Once: the reply to period 100's poll, or the other reply of that hand-over (MIT: to period 99's
    command, sent with the poll; ODrive: to the torque RTR sent after it), or period 100's poll itself is
    lost. Period 100 is opened again once; every later period is answered at the first try, and the
    plant's trajectory is the offline run's bit for bit."""
    # polls counts MIT's motor-mode entry of start-up as well
    poll_100 = 102 if profile == "mit" else 101
    want_poll, want_request = what != "other reply", what == "poll"
    other_at = poll_100 - 1 if profile == "mit" else poll_100  # MIT's command goes before the poll
    lost: list[Frame] = []

    def lose(polls: int, sent: Frame, reply: Frame | None) -> bool:
        at = polls == (poll_100 if want_poll else other_at)
        if lost or not at or (reply is None) != want_request or is_poll(sent) != want_poll:
            return False
        lost.append(sent)
        return True

    ref, ref_loop = run(None, profile)
    got, loop = run(lose, profile)
    assert lost
    assert loop.cycles_done == ref_loop.cycles_done == CYCLES
    assert loop.retries == 1 and ref_loop.retries == 0
    assert got.period == ref.period  # the plant advanced exactly once per period
    a, b = columns(ref), columns(got)
    for name in a:
        assert np.array_equal(a[name], b[name]), name
    if profile == "mit":
        assert loop.master.lost_answers == 1  # type: ignore[attr-defined]  # the request never answered
