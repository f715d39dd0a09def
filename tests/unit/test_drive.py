"""The emulated drive: state machine, torque limit, watchdog, bad frames, encoder, parameter checks."""

from __future__ import annotations

import math
import re
from typing import Any

import pytest

from hil.scenario import scenarios_from_dict
from hil.wire.frames import DriveState
from hil.wire.profile import Frame, ProfileSettings
from hil.wire.profiles.canhil import CanhilCodec, CanhilDrive, TorqueCmd, apply_command
from plant_emulator.drive import DriveParams, EmulatedDrive
from plant_emulator.node import LockstepPlant, PlantNode


def drive(**params: Any) -> EmulatedDrive:
    return EmulatedDrive(DriveParams(**params))


def cmd(torque: float = 0.0, enable: bool = True, fault_reset: bool = False, counter: int = 0) -> TorqueCmd:
    return TorqueCmd(torque=torque, counter=counter, enable=enable, fault_reset=fault_reset)


def tripped(timeout: float = 0.25) -> EmulatedDrive:
    """A drive whose watchdog has just tripped (last command at t = 1, timeout 0.25: both exact)."""
    d = drive(torque_limit=1.0, watchdog_timeout=timeout)
    apply_command(d, cmd(0.5), now=1.0)
    assert d.check_watchdog(1.0 + 2 * timeout)
    return d


# -- state machine and torque limit -------------------------------------------------------------------
def test_disabled_until_an_enabled_command() -> None:
    d = drive()
    assert d.state == DriveState.DISABLED and d.applied() == (0.0, False)
    assert not d.check_watchdog(1e6)  # no command yet: nothing to time out
    apply_command(d, cmd(0.3, enable=False), now=0.0)
    assert d.state == DriveState.DISABLED and d.applied() == (0.0, False)
    apply_command(d, cmd(0.3, counter=7), now=0.01)
    assert d.state == DriveState.ENABLED and d.applied() == (0.3, False)
    assert d.last_command_time == 0.01


@pytest.mark.parametrize(
    ("command", "expected"),
    [
        (0.4, (0.4, False)),
        (-0.4, (-0.4, False)),
        (0.5, (0.5, False)),
        (-0.5, (-0.5, False)),  # exactly at the limit: not saturated
        (0.7, (0.5, True)),
        (-0.7, (-0.5, True)),
        (1e9, (0.5, True)),
        (-1e9, (-0.5, True)),
    ],
)
def test_command_applied_within_the_limit_and_clipped_beyond(command: float, expected: tuple[float, bool]) -> None:
    d = drive(torque_limit=0.5)
    apply_command(d, cmd(command), now=0.0)
    assert d.applied() == expected
    assert d.command == command  # the drive remembers what was asked, reports what it applied


def test_enable_zero_gives_zero_torque_and_disabled() -> None:
    d = drive()
    apply_command(d, cmd(0.8), now=0.0)
    apply_command(d, cmd(0.8, enable=False), now=0.01)
    assert d.state == DriveState.DISABLED and d.applied() == (0.0, False) and d.command == 0.0
    assert not d.check_watchdog(100.0)  # a disabled drive has no watchdog to trip


# -- watchdog ---------------------------------------------------------------------------------------------
def test_watchdog_no_trip_at_exactly_the_timeout_trip_just_beyond() -> None:
    d = drive(torque_limit=1.0, watchdog_timeout=0.25)
    apply_command(d, cmd(0.5), now=1.0)
    assert not d.check_watchdog(1.0)
    assert not d.check_watchdog(1.25)  # exactly the timeout (exact in binary)
    assert d.state == DriveState.ENABLED and d.applied() == (0.5, False) and d.watchdog_trips == 0
    assert d.check_watchdog(1.25 + 1e-6)
    assert d.state == DriveState.FAULT and d.applied() == (0.0, False)
    assert d.fault_watchdog and d.watchdog_trips == 1 and d.command == 0.0
    # only the trip itself returns True; later checks neither return True nor count again
    assert not d.check_watchdog(1.5) and not d.check_watchdog(10.0)
    assert d.watchdog_trips == 1 and d.fault_watchdog


@pytest.mark.parametrize("k", [18, 24, 25, 29, 37, 20, 100])
def test_watchdog_at_the_timeout_in_period_times_does_not_trip(k: int) -> None:
    # lockstep times are period * dt: (k + 10) * 0.01 - k * 0.01 exceeds 0.1 by an ulp for many k,
    # which must not trip a watchdog that is exactly ten periods long
    dt = 0.01
    d = drive(watchdog_timeout=0.1)
    apply_command(d, cmd(0.5), now=k * dt)
    assert not d.check_watchdog((k + 10) * dt)
    assert d.check_watchdog((k + 11) * dt)


def test_enabled_command_while_fault_does_not_re_enable() -> None:
    d = tripped()
    for i in range(3):
        apply_command(d, cmd(0.9, counter=i), now=2.0 + i)
        assert d.state == DriveState.FAULT and d.applied() == (0.0, False) and d.fault_watchdog
    assert d.last_command_time == 4.0  # still accepted (it feeds the watchdog), just not applied
    assert not d.check_watchdog(100.0) and d.watchdog_trips == 1


@pytest.mark.parametrize(("enable", "fault_reset"), [(True, True), (False, True), (False, False)])
def test_fault_cleared_to_disabled_then_an_enabled_command_works(enable: bool, fault_reset: bool) -> None:
    d = tripped()
    apply_command(d, cmd(0.9, enable=enable, fault_reset=fault_reset), now=2.0)
    # the clearing frame itself never applies torque, even with Enable=1
    assert d.state == DriveState.DISABLED and not d.fault_watchdog
    assert d.applied() == (0.0, False) and d.command == 0.0
    apply_command(d, cmd(-0.3), now=2.01)
    assert d.state == DriveState.ENABLED and d.applied() == (-0.3, False)
    assert d.watchdog_trips == 1  # the count of trips survives the reset
    assert not d.check_watchdog(2.01 + 0.25)
    assert d.check_watchdog(2.01 + 0.5) and d.watchdog_trips == 2  # and the watchdog is armed again


# -- bad frames ----------------------------------------------------------------------------------------
def test_bad_frames_counted_flag_clears_after_end_period() -> None:
    d = drive()
    apply_command(d, cmd(0.2), now=0.0)
    d.on_bad_frame()
    d.on_bad_frame()
    assert d.rejected_frames == 2 and d.fault_bad_frame
    assert d.state == DriveState.ENABLED and d.applied() == (0.2, False)  # the good command stands
    assert d.last_command_time == 0.0  # a bad frame does not feed the watchdog
    d.end_period()
    assert not d.fault_bad_frame and d.rejected_frames == 2
    d.on_bad_frame()
    assert d.fault_bad_frame and d.rejected_frames == 3


# -- encoder -------------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("x", "counts"),
    [
        # cpu = 4 and binary-exact x: x * cpu lands exactly on the half counts
        (0.0, 0),
        (0.1, 0),
        (0.125, 1),
        (0.37, 1),
        (0.375, 2),
        (-0.1, 0),
        (-0.125, 0),
        (-0.126, -1),
        (-0.375, -1),
        (-0.376, -2),  # half rounds up, not away from 0
    ],
)
def test_encoder_rounds_to_nearest_count_half_up(x: float, counts: int) -> None:
    d = drive(encoder_counts_per_unit=4.0)
    assert d.encoder(x, 0.0, 0.0)[0] == counts


def test_encoder_negative_positions_and_true_velocity() -> None:
    d = drive(encoder_counts_per_unit=1e5)
    assert d.encoder(-2.3, -0.3, 0.0) == (-230000, -30000)
    assert d.encoder(-1e-6, 1e-6, 0.01) == (0, 0)  # below half a count: 0, both signs
    assert d.encoder(-0.0123456, 0.0, 0.02) == (-1235, 0)


def test_difference_velocity_divides_by_the_elapsed_time() -> None:
    d = drive(encoder_counts_per_unit=1000.0, velocity_estimate="difference")
    assert d.encoder(0.5, 9.9, 0.0) == (500, 0)  # first sample: no previous one, 0
    assert d.encoder(0.51, 9.9, 0.01) == (510, 1000)  # 10 counts in 0.01 s
    assert d.encoder(0.54, 9.9, 0.04) == (540, 1000)  # 30 counts in 0.03 s (not "in one period")
    assert d.encoder(0.54, 9.9, 0.04) == (540, 1000)  # same instant again: keeps the estimate
    assert d.encoder(0.535, 9.9, 0.045) == (535, -1000)  # moving back, half a period later
    assert d.encoder(0.435, 9.9, 0.095) == (435, -2000)


# -- parameters -----------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("key", "value"),
    [
        ("torque_limit", 0.0),
        ("torque_limit", -1.0),
        ("torque_limit", math.inf),
        ("torque_limit", math.nan),
        ("encoder_counts_per_unit", 0.0),
        ("encoder_counts_per_unit", -5.0),
        ("encoder_counts_per_unit", math.nan),
        ("watchdog_timeout", 0.0),
        ("watchdog_timeout", -0.1),
        ("velocity_estimate", "average"),
        ("velocity_estimate", "True"),
    ],
)
def test_drive_params_errors_name_key_and_value(key: str, value: Any) -> None:
    with pytest.raises(ValueError, match=re.escape(f"drive.{key}")) as info:
        DriveParams(**{key: value})
    assert repr(value) in str(info.value)


# -- lockstep through the plant node --------------------------------------------------------------------
# modelled on scenarios/windup.toml: 100 Hz, 10 substeps, |u| <= 0.1, watchdog 0.1 s = 10 periods
_SCENARIO: dict[str, Any] = {
    "scenario": {"name": "watchdog", "duration": 1.0, "rate_hz": 100, "substeps": 10},
    "plant": {"inertia": 1.0, "friction": {"model": "none"}},
    "drive": {"torque_limit": 0.1, "encoder_counts_per_unit": 100000, "watchdog_timeout": 0.1},
}


@pytest.mark.parametrize("last", [18, 20, 24, 37])
def test_lockstep_watchdog_zeroes_torque_after_the_timeout(last: int) -> None:
    (scn,) = scenarios_from_dict(_SCENARIO)
    codec = CanhilCodec()
    node = PlantNode(scn)
    plant = LockstepPlant(node)
    side = CanhilDrive(ProfileSettings(period=scn.dt, counts_per_unit=scn.drive.encoder_counts_per_unit))
    dt = scn.dt
    timeout_periods = round(scn.drive.watchdog_timeout * scn.rate_hz)
    assert timeout_periods * dt == pytest.approx(scn.drive.watchdog_timeout)  # a whole number of periods
    periods = last + timeout_periods + 20
    events: list[tuple[str, str, int]] = []
    node.on_event = lambda text, level, period: events.append((text, level, period))
    statuses = []
    # as the plant process does per period: SYNC k opens the period (watchdog, physics) and is
    # answered; the period's command arrives (until the controller stops after `last`)
    for k in range(periods):
        answer = side.on_frame(Frame(codec.sync.frame_id, codec.encode_sync(k)), plant, 0.0)
        statuses.append(codec.decode(answer[1].arbitration_id, answer[1].data))
        if k <= last:
            side.on_frame(Frame(codec.cmd.frame_id, codec.encode_cmd(0.05, k, True)), plant, 0.0)
    side.on_frame(Frame(codec.sync.frame_id, codec.encode_sync(periods)), plant, 0.0)
    applied = node.trace.column("applied")[:periods]
    sent = codec.decode(codec.cmd.frame_id, codec.encode_cmd(0.05, 0, True))
    assert isinstance(sent, TorqueCmd) and sent.torque == pytest.approx(0.05, abs=1e-3)  # DBC-scaled
    # period p starts at p * dt; the first one after last * dt + timeout is last + timeout_periods + 1
    first_zero = last + timeout_periods + 1
    trips = [p for text, _, p in events if text.startswith("watchdog")]
    assert trips == [first_zero]
    assert all(applied[:first_zero] == sent.torque), applied[:first_zero]
    assert all(applied[first_zero:] == 0.0), applied[first_zero:]
    assert node.drive.state == DriveState.FAULT and node.drive.watchdog_trips == 1
    fault = node.trace.column("fault_watchdog")[:periods]
    assert all(fault[:first_zero] == 0.0) and all(fault[first_zero:] == 1.0)
    # the status echoes the counter of the command applied over the last period, and says so
    assert [s.cmd_counter for s in statuses[1 : last + 2]] == list(range(last + 1))
    assert not any(s.fault_watchdog for s in statuses[: first_zero + 1])
    assert all(s.fault_watchdog for s in statuses[first_zero + 1 :])
