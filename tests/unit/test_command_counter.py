"""TorqueCmd's rolling counter, checked on the drive side the way AUTOSAR E2E profiles check theirs.

Issue 15, item 4 ("the rolling counter of TorqueCmd is never checked: a replayed or duplicated command
is applied") and "frame integrity": stale, duplicate or jumped -> rejected and counted; N in a row ->
fault (N configurable).
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.scenario import load_scenarios
from hil.wire.frames import DriveState
from hil.wire.profile import Frame, ProfileSettings
from hil.wire.profiles.canhil import CanhilDrive
from plant_emulator.node import LockstepPlant, PlantNode

WINDUP = Path(__file__).resolve().parents[2] / "scenarios" / "windup.toml"


def drive(**options):
    scn = load_scenarios(WINDUP, ["Tt=1"])[0]
    node = PlantNode(scn)
    plant = LockstepPlant(node)
    side = CanhilDrive(
        ProfileSettings(period=scn.dt, counts_per_unit=scn.drive.encoder_counts_per_unit, options=options)
    )
    c = side.codec
    side.on_frame(Frame(c.sync.frame_id, c.encode_sync(0)), plant, 0.0)

    def cmd(torque: float, counter: int) -> None:
        side.on_frame(Frame(c.cmd.frame_id, c.encode_cmd(torque, counter, True)), plant, 0.0)

    return node, side, cmd


def applied_command(node: PlantNode, torque: float) -> bool:
    """The drive holds this command (up to the wire's 1e-6 quantisation)."""
    return abs(node.drive.command - torque) < 1e-9


def test_in_order_commands_are_applied() -> None:
    node, side, cmd = drive()
    for k, torque in enumerate((0.01, 0.02, 0.03)):
        cmd(torque, k)
        assert applied_command(node, torque)
    assert side.counter_errors == 0 and node.drive.rejected_frames == 0


def test_a_duplicated_or_replayed_command_is_rejected_and_counted() -> None:
    node, side, cmd = drive()
    cmd(0.01, 7)
    cmd(0.02, 8)
    cmd(0.09, 8)  # duplicate: same counter, whatever it says
    assert applied_command(node, 0.02)
    cmd(0.05, 5)  # replayed: older than the last accepted
    assert applied_command(node, 0.02)
    assert side.counter_errors == 2 and node.drive.rejected_frames == 2
    assert "duplicate" in node.errors[-2] and "stale" in node.errors[-1]
    cmd(0.03, 9)  # the next one in order is applied
    assert applied_command(node, 0.03)


def test_a_jump_is_rejected_then_the_counter_resynchronises() -> None:
    node, _side, cmd = drive()
    cmd(0.01, 0)
    cmd(0.04, 10)  # 9 commands missing: more than the 2 a delta of 3 allows
    assert applied_command(node, 0.01) and "jumped by 10" in node.errors[-1]
    cmd(0.05, 11)
    assert applied_command(node, 0.05)


def test_lost_commands_within_the_allowed_delta_are_applied_and_counted_as_lost() -> None:
    node, side, cmd = drive()
    cmd(0.01, 254)
    cmd(0.02, 1)  # wraps: 254 -> 1 is a delta of 3: two lost, this one is fresh
    assert applied_command(node, 0.02) and side.commands_lost == 2 and side.counter_errors == 0


@pytest.mark.parametrize("n", [1, 3, 5])
def test_n_counter_errors_in_a_row_latch_a_fault_at_zero_torque(n: int) -> None:
    node, _side, cmd = drive(counter_errors_to_fault=n)
    cmd(0.05, 1)
    for i in range(n - 1):
        cmd(0.05, 1)  # duplicates
        assert node.drive.state == DriveState.ENABLED, i
    cmd(0.05, 1)
    assert node.drive.state == DriveState.FAULT and node.drive.fault == "counter"
    assert node.drive.applied() == (0.0, False)


def test_a_good_command_between_errors_resets_the_run_of_errors() -> None:
    node, _side, cmd = drive(counter_errors_to_fault=2)
    cmd(0.05, 1)
    cmd(0.05, 1)  # error 1
    cmd(0.05, 2)  # good
    cmd(0.05, 2)  # error 1 again, not 2
    assert node.drive.state == DriveState.ENABLED


def test_bad_counter_settings_name_themselves() -> None:
    with pytest.raises(ValueError, match=r"counter_max_delta must be 1\.\.127"):
        drive(counter_max_delta=0)
