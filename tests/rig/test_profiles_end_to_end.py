"""odrive-0.5, odrive-0.6 and mit end to end: the windup and hunting scenarios, emulated drive against
the controller, offline, lockstep and realtime over a bus; lockstep equals offline bit for bit.

Offline goes through the same profile encoding as the bus (MIT's 12-bit torque is in both). The default
AK80-9 ranges (±18 Nm in 12 bits: 8.8 mNm steps) are coarse for the windup scenario's 0.1 N limit, so
the MIT runs use a motor with ranges that suit the scenarios, given in a [profile.mit] table.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.log.trace import load_trace
from hil.process.runtime import read_json
from tests.rigutil import SCENARIOS, assert_same_traces, hil

pytestmark = pytest.mark.bus

PROFILES = ("odrive-0.5", "odrive-0.6", "mit")
CASES = {"windup": ("windup.toml", "Tt=1"), "hunting": ("control_hunting.toml", "PID")}
# MIT ranges suiting each scenario: torque steps of 0.5 mNm (windup), 2.4 mNm (hunting)
MIT_RANGES = {"windup": "p_max = 4.0\nv_max = 2.0\nt_max = 1.0\n", "hunting": "p_max = 4.0\nv_max = 2.0\nt_max = 5.0\n"}


def scenario_file(tmp_path: Path, case: str, profile: str) -> Path:
    src = SCENARIOS / CASES[case][0]
    if profile != "mit":
        return src
    path = tmp_path / src.name
    path.write_text(src.read_text() + "\n[profile.mit]\n" + MIT_RANGES[case])
    return path


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("profile", PROFILES)
def test_lockstep_over_the_bus_equals_offline_bit_for_bit(
    tmp_path: Path, private_bus: str, profile: str, case: str
) -> None:
    scn = scenario_file(tmp_path, case, profile)
    variant = CASES[case][1]
    common = ["run", str(scn), "--profile", profile, "--variant", variant, "--duration", "4", "--rerun", "off"]
    hil(*common, "--mode", "offline", "--out", str(tmp_path / "off"))
    hil(*common, "--mode", "lockstep", "--bus", private_bus, "--out", str(tmp_path / "bus"))
    assert_same_traces(tmp_path / "off", tmp_path / "bus", variant)
    ctrl = load_trace(tmp_path / "bus" / variant / "controller.npz")
    assert len(ctrl["t"]) == 400 and np.all(np.isfinite(ctrl["position"]))
    assert np.max(ctrl["position"]) > 0.05 and np.max(np.abs(ctrl["command"])) > 0.05  # it really moved
    summary = read_json(tmp_path / "bus" / "summary.json")
    assert summary["ok"] and summary["variants"][0]["controller"]["profile"] == profile


@pytest.mark.parametrize("case", list(CASES))
@pytest.mark.parametrize("profile", PROFILES)
def test_realtime_over_the_bus_runs_the_scenario(tmp_path: Path, private_bus: str, profile: str, case: str) -> None:
    """Function only (the host is shared): the run completes, the drive never faults, the mass moves."""
    scn = scenario_file(tmp_path, case, profile)
    variant = CASES[case][1]
    hil(
        "run",
        str(scn),
        "--profile",
        profile,
        "--variant",
        variant,
        "--duration",
        "2",
        "--rerun",
        "off",
        "--mode",
        "realtime",
        "--bus",
        private_bus,
        "--out",
        str(tmp_path),
    )
    summary = read_json(tmp_path / "summary.json")
    assert summary["ok"], summary
    ctrl_result = summary["variants"][0]["controller"]
    assert ctrl_result["cycles_done"] == 200 and ctrl_result["drive_faults"] == []
    ctrl = load_trace(tmp_path / variant / "controller.npz")
    moved = ctrl["position"][np.isfinite(ctrl["position"])]
    assert moved.size > 100 and np.max(moved) > 0.01


def test_odrive_units_round_trip_gives_canhil_s_windup_to_single_precision(tmp_path: Path) -> None:
    """The same windup through canhil (encoder counts) and ODrive 0.6 (f32 turns, Nm): the turns/rad
    conversion is right when the controller sees the same positions. f32 rounding of turns nudges the
    law's output by ~1e-8, which may move a sample across an encoder count: at most a count apart."""
    common = [
        "run",
        str(SCENARIOS / "windup.toml"),
        "--variant",
        "Tt=1",
        "--duration",
        "20",
        "--rerun",
        "off",
        "--mode",
        "offline",
    ]
    hil(*common, "--out", str(tmp_path / "canhil"))
    hil(*common, "--profile", "odrive-0.6", "--out", str(tmp_path / "odrive"))
    a = load_trace(tmp_path / "canhil" / "Tt=1" / "controller.npz")
    b = load_trace(tmp_path / "odrive" / "Tt=1" / "controller.npz")
    count = 1e-5  # scenarios/windup.toml: 100000 counts per m
    assert np.max(np.abs(a["position"] - b["position"])) <= count + 1e-7  # a count plus f32 of ~1 turn
    assert np.mean(np.abs(a["position"] - b["position"])) < 0.01 * count
    assert np.max(np.abs(a["applied"] - b["applied"])) < 1e-4
    assert np.max(np.abs(a["position"])) > 0.9  # it went to the set-point
