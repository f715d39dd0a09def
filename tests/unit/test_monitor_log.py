"""``hil monitor --log``: a candump -l file decoded against a profile, as the controller side decodes it."""

from __future__ import annotations

import io
import math
from pathlib import Path

import can
import numpy as np
import pytest

from hil.run.monitor import parse_options, run_monitor
from hil.wire.profile import Frame, ProfileSettings, get_profile
from hil.wire.profiles.odrive_wire import Cmd, frame_id
from tests.profile_harness import Exchange, StubPlant, StubStage


def write_candump(path: Path, frames: list[Frame], dt: float = 0.001) -> None:
    writer = can.CanutilsLogWriter(str(path), channel="can0")
    for i, f in enumerate(frames):
        writer.on_message_received(
            can.Message(
                timestamp=1000.0 + i * dt,
                arbitration_id=f.arbitration_id,
                data=f.data,
                is_extended_id=False,
                is_remote_frame=f.is_remote_frame,
                dlc=f.dlc if f.is_remote_frame else len(f.data),
            )
        )
    writer.stop()


def test_log_of_an_estop_shows_the_state_and_error_transitions(tmp_path: Path) -> None:
    prof = get_profile("odrive-0.5")
    s = ProfileSettings(mode="offline", node=2)
    ex = Exchange(prof.make_drive(s), prof.make_master(s), StubPlant(StubStage(1.0, 0.05)))
    ex.run(30, lambda fb: 0.25)
    ex.to_drive([Frame(frame_id(2, Cmd.ESTOP))])
    ex.tick(0.2)
    log = tmp_path / "bus.log"
    write_candump(log, [f for _, f in ex.wire])
    out = io.StringIO()
    assert run_monitor("odrive-0.5", node=2, log=log, out=out, interval=0.01) == 0
    text = out.getvalue()
    assert "state IDLE -> CLOSED_LOOP_CONTROL" in text
    assert "errors none -> ESTOP_REQUESTED" in text and "state CLOSED_LOOP_CONTROL -> IDLE" in text
    # the last estimate: the mass after 30 periods of 0.25 Nm (explicit Euler), in rad
    dt = ex.plant.dt
    x = 0.25 * dt * dt * 30 * 31 / 2
    last = [line for line in text.splitlines() if "position" in line][-1]
    assert float(last.split("position ")[1].split()[0]) == pytest.approx(x, abs=2e-5)
    assert "sent: 0" in text


def test_a_profile_without_describe_is_decoded_with_its_dbc(tmp_path: Path) -> None:
    """canhil's master has no describe(): the monitor falls back to the profile's DBC by frame id."""
    prof = get_profile("canhil")
    s = ProfileSettings(mode="offline")
    ex = Exchange(prof.make_drive(s), prof.make_master(s), StubPlant(StubStage(1.0, 0.05)))
    ex.run(20, lambda fb: 0.2)
    log = tmp_path / "bus.log"
    write_candump(log, [f for _, f in ex.wire])
    out = io.StringIO()
    assert run_monitor("canhil", log=log, out=out, interval=0.005) == 0
    text = out.getvalue()
    last = [line for line in text.splitlines() if "Position_Cnt" in line][-1]
    counts = int(float(last.split("Position_Cnt ")[1].split()[0]))
    assert counts == math.floor(ex.plant.x * ex.plant.cpu + 0.5)  # the final period's encoder reading
    assert "Applied_Torque 0.2" in last and "sent: 0" in text


def test_options_parse_as_toml_values_and_bad_ones_are_named() -> None:
    assert parse_options(["units_per_turn=1", "t_max=12.5", "clear_errors=true", "name=x"]) == {
        "units_per_turn": 1,
        "t_max": 12.5,
        "clear_errors": True,
        "name": "x",
    }
    with pytest.raises(ValueError, match="--option 'oops': expected KEY=VALUE"):
        parse_options(["oops"])


def test_rrd_holds_the_decoded_values(tmp_path: Path) -> None:
    from hil.log.recording import read_scalars

    prof = get_profile("odrive-0.6")
    s = ProfileSettings(mode="offline")
    ex = Exchange(prof.make_drive(s), prof.make_master(s), StubPlant(StubStage(1.0, 0.05)))
    fbs = ex.run(10, lambda fb: 0.3)
    log, rrd = tmp_path / "bus.log", tmp_path / "monitor.rrd"
    write_candump(log, [f for _, f in ex.wire])
    assert run_monitor("odrive-0.6", log=log, rrd=rrd, out=io.StringIO()) == 0
    _, position = read_scalars(rrd, "monitor/Get_Encoder_Estimates/position", timeline="bus_time")
    np.testing.assert_allclose(position.ravel(), [fb.position for fb in fbs], rtol=0, atol=1e-12)
