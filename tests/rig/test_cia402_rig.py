"""The cia402 profile end to end with the real processes: windup and hunting offline, in lockstep over a
bus (equal to offline bit for bit) and in realtime over a bus."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.log.trace import load_trace
from hil.process.runtime import read_json, slug
from tests.rigutil import SCENARIOS, assert_same_traces, hil

PROFILE = ("--profile", "cia402", "--rerun", "off")


@pytest.mark.bus
@pytest.mark.parametrize(
    ("scenario", "variant", "duration"),
    [
        ("windup", "no anti-windup", "12"),
        ("windup", "Tt=1", "12"),
        ("control_hunting", "PID", "10"),
    ],
)
def test_lockstep_over_bus_equals_offline(
    tmp_path: Path, private_bus: str, scenario: str, variant: str, duration: str
) -> None:
    common = ["run", str(SCENARIOS / f"{scenario}.toml"), "--variant", variant, "--duration", duration, *PROFILE]
    hil(*common, "--mode", "offline", "--out", str(tmp_path / "off"))
    hil(*common, "--mode", "lockstep", "--bus", private_bus, "--out", str(tmp_path / "bus"))
    assert_same_traces(tmp_path / "off", tmp_path / "bus", variant, "offline and lockstep through cia402")
    ctrl = load_trace(tmp_path / "bus" / slug(variant) / "controller.npz")
    assert len(ctrl["t"]) == round(float(duration) * 100) and np.all(np.isfinite(ctrl["position"]))
    assert np.max(ctrl["position"]) > 0.3  # the axis really moved
    plant = read_json(tmp_path / "bus" / slug(variant) / "plant.json")
    assert plant["profile"] == "cia402" and plant["final_state"] == "DISABLED"
    assert plant["exit"] == "the master put the drive into NMT STOPPED" and plant["watchdog_trips"] == 0


@pytest.mark.slow
def test_hunting_through_cia402_is_the_rigs_hunting(tmp_path: Path) -> None:
    """Same plant, another wire (1 mNm torque steps, one period more delay): the PID still hunts with
    the limit cycle of the rig's own protocol."""
    common = ["run", str(SCENARIOS / "control_hunting.toml"), "--variant", "PID", "--mode", "offline", "--rerun", "off"]
    hil(*common, "--profile", "cia402", "--out", str(tmp_path / "cia402"))
    hil(*common, "--out", str(tmp_path / "canhil"))
    got = read_json(tmp_path / "cia402" / "summary.json")["variants"][0]["metrics"]
    ref = read_json(tmp_path / "canhil" / "summary.json")["variants"][0]["metrics"]
    assert got["limit_cycle_amp"] > 0.02  # it hunts
    assert got["limit_cycle_amp"] == pytest.approx(ref["limit_cycle_amp"], rel=0.05)
    assert got["limit_cycle_period_s"] == pytest.approx(ref["limit_cycle_period_s"], rel=0.05)


@pytest.mark.bus
@pytest.mark.parametrize(("scenario", "variant"), [("windup", "Tt=1"), ("control_hunting", "PID")])
def test_realtime_over_bus(tmp_path: Path, private_bus: str, scenario: str, variant: str) -> None:
    hil(
        "run",
        str(SCENARIOS / f"{scenario}.toml"),
        "--variant",
        variant,
        "--duration",
        "3",
        *PROFILE,
        "--mode",
        "realtime",
        "--bus",
        private_bus,
        "--out",
        str(tmp_path),
    )
    summary = read_json(tmp_path / "summary.json")
    assert summary["ok"] and summary["mode"] == "realtime"
    ctrl = read_json(tmp_path / slug(variant) / "controller.json")
    assert ctrl["exit"] == "completed" and ctrl["drive_faults"] == []
    plant = read_json(tmp_path / slug(variant) / "plant.json")
    assert plant["final_state"] == "DISABLED" and plant["exit"] == "the master put the drive into NMT STOPPED"
    trace = load_trace(tmp_path / slug(variant) / "controller.npz")
    assert np.nanmax(trace["position"]) > 0.005  # torque reached the axis
