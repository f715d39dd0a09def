"""SYNC integrity: a hostile cycle number allocates nothing, SYNC order holds in every mode, and one lost
SYNC (or a lost answer) no longer stalls lockstep for good.

Issue 15, item 2 (SYNC 0xFFFFFFFF made the realtime drive's trace allocate ~480 GiB; 3,000,000 grew RSS
by 350 MB; SYNC order was not checked in realtime) and item 11 (after one lost SYNC the drive rejected
every later SYNC as out of sequence).
"""

from __future__ import annotations

import tracemalloc
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pytest

from controller.node import ControllerNode
from hil.process.loop import MasterLoop, MemoryLink, VirtualClock, attach
from hil.run.offline import run_offline
from hil.scenario import load_scenarios
from hil.wire.profile import Frame, ProfileSettings
from hil.wire.profiles.canhil import CanhilDrive, CanhilMaster
from plant_emulator.node import LockstepPlant, PlantNode, RealtimePlant

WINDUP = Path(__file__).resolve().parents[2] / "scenarios" / "windup.toml"


def started_drive(mode: str):
    scn = load_scenarios(WINDUP, ["Tt=1"])[0]
    node = PlantNode(scn)
    plant = RealtimePlant(node) if mode == "realtime" else LockstepPlant(node)
    side = CanhilDrive(ProfileSettings(mode=mode, period=scn.dt, counts_per_unit=scn.drive.encoder_counts_per_unit))
    sync = side.codec.sync.frame_id
    assert side.on_frame(Frame(sync, side.codec.encode_sync(0)), plant, 0.0)  # answered: the run started
    return scn, node, plant, side, sync


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
@pytest.mark.parametrize("cycle", [0xFFFFFFFF, 3_000_000, 9_000])
def test_a_sync_far_ahead_allocates_nothing_and_is_rejected(mode: str, cycle: int) -> None:
    scn, node, plant, side, sync = started_drive(mode)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    answer = side.on_frame(Frame(sync, side.codec.encode_sync(cycle)), plant, 0.0)
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    assert answer == ()  # not a period of this run: not answered
    assert grown < 100_000, f"SYNC {cycle} allocated {grown} B"
    assert node.drive.rejected_frames == 1 and "out of sequence" in node.errors[-1]
    assert node.trace.length <= scn.cycles + 2


def test_realtime_syncs_only_move_forward() -> None:
    _, node, plant, side, sync = started_drive("realtime")
    c = side.codec
    plant.catch_up(0.2)  # 20 periods of wall time
    assert side.on_frame(Frame(sync, c.encode_sync(5)), plant, 0.2)  # overruns skip SYNCs: fine
    assert side.on_frame(Frame(sync, c.encode_sync(5)), plant, 0.2) == ()  # again: not a new period
    assert side.on_frame(Frame(sync, c.encode_sync(3)), plant, 0.2) == ()  # backwards
    assert node.drive.rejected_frames == 2
    assert side.on_frame(Frame(sync, c.encode_sync(6)), plant, 0.2)


def test_trace_rows_beyond_the_limit_are_counted_not_kept() -> None:
    from hil.log.trace import Trace

    tr = Trace(("a",), capacity=4, limit=10)
    tr.put(9, {"a": 1.0})
    tr.put(2**32 - 1, {"a": 2.0})
    tr.set(10, "a", 3.0)
    tr.put(-1, {"a": 4.0})
    assert tr.length == 10 and tr.beyond == 3 and tr.get(9, "a") == 1.0


class LossyLink(MemoryLink):
    """The memory link with chosen frames lost on the way: (frame id, first data byte) pairs, once each."""

    def __init__(self, *args, lose: Sequence[tuple[int, int]], answers: bool = False) -> None:
        super().__init__(*args)
        self.lose = list(lose)
        self.answers = answers

    def send(self, frames: Sequence[Frame]) -> None:
        for f in frames:
            key = (f.arbitration_id, f.data[0] if f.data else -1)
            if not self.answers and key in self.lose:
                self.lose.remove(key)
                continue
            if self.drive.accepts(f):
                out = self.drive.on_frame(f, self.plant, self.clock.now())
                if self.answers and key in self.lose:  # the drive got it, its answer is lost
                    self.lose.remove(key)
                    continue
                self.inbox.extend(out)


def run_lossy(scn, lose, answers: bool):
    settings = ProfileSettings(mode="offline", period=scn.dt, counts_per_unit=scn.drive.encoder_counts_per_unit)
    master, drive = CanhilMaster(settings), CanhilDrive(settings)
    plant = PlantNode(scn)
    ctrl = ControllerNode(scn, master.torque_range)
    clock = VirtualClock()
    link = LossyLink(drive, LockstepPlant(plant), clock, lose=lose, answers=answers)
    loop = MasterLoop(master, ctrl.compute, link, clock, cycles=scn.cycles)
    attach(master, None)
    attach(drive, None)
    loop.run()
    loop.stop()
    plant.trace.trim("t")
    return loop, plant, ctrl, drive


@pytest.mark.parametrize("answers", [False, True], ids=["SYNC lost", "answer lost"])
def test_one_lost_sync_is_recovered_and_the_run_equals_the_clean_one(answers: bool) -> None:
    scn = load_scenarios(
        WINDUP,
        ["Tt=1"],
    )[0]
    from dataclasses import replace

    scn = replace(scn, duration=0.5)
    sync = CanhilDrive(ProfileSettings(period=scn.dt, counts_per_unit=1.0)).codec.sync.frame_id
    loop, plant, _ctrl, drive = run_lossy(scn, [(sync, 7), (sync, 20)], answers)
    assert loop.cycles_done == scn.cycles and plant.period == scn.cycles  # no stall, every period
    assert loop.retries == 2  # detected and counted
    assert drive.repeated_syncs == (2 if answers else 0)
    assert plant.drive.rejected_frames == 0  # a repeated SYNC is not a bad frame
    clean = run_offline(scn)
    for col in ("x", "applied"):
        a, b = plant.trace.column(col), clean.plant.trace.column(col)
        assert np.array_equal(a, b, equal_nan=True), col  # lockstep: time is the SYNC count, losses or not
