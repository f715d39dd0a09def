"""A second source of the drive's frames is detected at any time and is a fault on both sides.

Issue 15, item 3: the drive-heartbeat check only ran before the first SYNC; a second drive that joined
a running realtime run had the controller use its positions in 228 of 800 cycles, and both exited 0.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.scenario import load_scenarios
from hil.wire.frames import DriveState
from hil.wire.profile import DriveFault, Frame, ProfileSettings
from hil.wire.profiles.canhil import CanhilDrive, CanhilMaster, DriveStatus, NodeState
from plant_emulator.node import LockstepPlant, PlantNode

WINDUP = Path(__file__).resolve().parents[2] / "scenarios" / "windup.toml"


def running_drive():
    scn = load_scenarios(WINDUP, ["Tt=1"])[0]
    node = PlantNode(scn)
    plant = LockstepPlant(node)
    side = CanhilDrive(ProfileSettings(period=scn.dt, counts_per_unit=scn.drive.encoder_counts_per_unit))
    c = side.codec
    side.on_frame(Frame(c.sync.frame_id, c.encode_sync(0)), plant, 0.0)
    side.on_frame(Frame(c.cmd.frame_id, c.encode_cmd(0.05, 0, True)), plant, 0.0)
    assert node.drive.state == DriveState.ENABLED
    return node, plant, side, c


@pytest.mark.parametrize("what", ["fb", "status", "heartbeat"])
def test_the_drive_faults_when_another_drive_answers_during_the_run(what: str) -> None:
    node, plant, side, c = running_drive()
    rogue = {
        "fb": Frame(c.fb.frame_id, c.encode_fb(123, 0, 0)),
        "status": Frame(c.status.frame_id, c.encode_status(DriveStatus(0.0, 0, 2, False, False, False, 0, 0))),
        "heartbeat": Frame(c.drive_hb.frame_id, c.encode_heartbeat("drive", NodeState.RUNNING, 9, 0)),
    }[what]
    assert side.accepts(rogue)
    side.on_frame(rogue, plant, 0.0)
    assert node.drive.state == DriveState.FAULT and node.drive.fault == "second drive"
    assert node.drive.applied() == (0.0, False)
    assert side.second_drive is not None


def master_in_period():
    m = CanhilMaster(ProfileSettings(mode="lockstep", period=0.01, counts_per_unit=1e5))
    c = m.codec
    m.open_period(0)
    return m, c


def test_the_master_faults_on_two_different_answers_for_one_period() -> None:
    m, c = master_in_period()
    m.on_frame(Frame(c.fb.frame_id, c.encode_fb(100, 0, 0)), 0.0)
    with pytest.raises(DriveFault, match="two drives answer"):
        m.on_frame(Frame(c.fb.frame_id, c.encode_fb(555, 0, 0)), 0.0)


def test_a_duplicated_answer_is_not_a_second_drive() -> None:
    m, c = master_in_period()
    fb = Frame(c.fb.frame_id, c.encode_fb(100, 0, 0))
    st = Frame(c.status.frame_id, c.encode_status(DriveStatus(0.0, 0, 2, False, False, False, 0, 0)))
    m.on_frame(fb, 0.0)
    m.on_frame(fb, 0.0)  # the bus (or --faults duplicate) delivered it twice: same bytes
    assert m.on_frame(st, 0.0) is not None


def test_the_master_faults_on_interleaved_drive_heartbeats() -> None:
    m, c = master_in_period()

    def hb(counter: int) -> Frame:
        return Frame(c.drive_hb.frame_id, c.encode_heartbeat("drive", NodeState.RUNNING, counter, 0))

    for n in (1, 2, 4, 5):  # in order, one lost: fine
        m.on_frame(hb(n), 0.0)
    with pytest.raises(DriveFault, match="two drives"):
        for a, b in zip(range(6, 20), range(100, 120), strict=False):  # ours and a rogue's, interleaved
            m.on_frame(hb(a), 0.0)
            m.on_frame(hb(b), 0.0)


# -- issue 15, item 10: who may end the drive's run, and the drive's last word ----------------------------


def ctrl_hb(c, state: int, counter: int) -> Frame:
    return Frame(c.ctrl_hb.frame_id, c.encode_heartbeat("controller", state, counter, 0))


def test_only_the_running_controllers_done_ends_the_drive() -> None:
    _node, plant, side, c = running_drive()
    side.on_frame(ctrl_hb(c, NodeState.RUNNING, 10), plant, 0.0)
    side.on_frame(ctrl_hb(c, NodeState.DONE, 100), plant, 0.0)  # someone else's Done
    assert not side.done and side.foreign_done == 1
    side.on_frame(ctrl_hb(c, NodeState.DONE, 10), plant, 0.0)  # ours repeats its last counter
    assert side.done


def test_a_done_before_the_run_started_does_not_end_the_drive() -> None:
    scn = load_scenarios(WINDUP, ["Tt=1"])[0]
    plant = LockstepPlant(PlantNode(scn))
    side = CanhilDrive(ProfileSettings(period=scn.dt, counts_per_unit=scn.drive.encoder_counts_per_unit))
    side.on_frame(ctrl_hb(side.codec, NodeState.DONE, 0), plant, 0.0)  # a controller that gave up its handshake
    assert not side.done


def test_the_drive_says_it_leaves_and_a_running_master_stops_at_once() -> None:
    from hil.wire.profile import DriveSilent

    _node, plant, side, _c = running_drive()
    (last,) = side.shutdown(plant, 0.0)
    m, _ = master_in_period()
    with pytest.raises(DriveSilent, match="left the run"):
        m.on_frame(last, 0.0)
