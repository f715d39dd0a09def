"""What injected faults do to a run (hil run --faults): the drive stays safe and the run says so."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.log.trace import load_trace
from hil.process.runtime import read_json
from tests.rigutil import SCENARIOS, hil

pytestmark = pytest.mark.bus
WINDUP = str(SCENARIOS / "windup.toml")


def test_a_bus_off_longer_than_the_watchdog_stops_the_drive_at_zero_torque(tmp_path: Path, private_bus: str) -> None:
    # windup.toml: watchdog_timeout = 0.1 s; the bus is off for 0.5 s from 1.5 s after each node opened it
    res = hil(
        "run",
        WINDUP,
        "--variant",
        "Tt=1",
        "--mode",
        "realtime",
        "--duration",
        "3",
        "--bus",
        private_bus,
        "--out",
        str(tmp_path),
        "--rerun",
        "off",
        "--faults",
        "busoff=0.5s@1.5s,seed=3",
        check=False,
        timeout=120,
    )
    assert res.returncode == 1, res.stdout + res.stderr  # a run with a tripped drive is not a success
    summary = read_json(tmp_path / "summary.json")
    assert summary["ok"] is False and "watchdog" in summary["reason"]
    (variant,) = summary["variants"]
    plant, ctrl = variant["plant"], variant["controller"]
    for node in (plant, ctrl):
        faults = node["bus_counters"]["faults"]
        assert faults["spec"] == "busoff=0.5s@1.5s,seed=3" and faults["tx"]["busoff"] == 1
        assert faults["tx"].get("busoff_dropped", 0) + faults["rx"].get("busoff_dropped", 0) > 0
    assert plant["watchdog_trips"] == 1
    assert any("watchdog" in f for f in ctrl["drive_faults"])  # the controller reports it
    trace = load_trace(tmp_path / "Tt=1" / "plant.npz")
    t, applied, last = trace["t"], trace["applied"], trace["last_cmd_t"]
    trip = np.flatnonzero(trace["fault_watchdog"] == 1.0)
    assert trip.size
    first = trip[0]
    # the trip comes no later than one period after the timeout ran out, and from then on: zero torque
    assert t[first] <= last[first] + 0.1 + 0.01 + 1e-9
    assert np.all(applied[first:][np.isfinite(applied[first:])] == 0.0)
    assert np.any(applied[:first] != 0.0)  # it was driving before


def test_a_bad_faults_spec_is_one_line_before_anything_starts(tmp_path: Path) -> None:
    for command in ("run", "plant", "controller"):
        res = hil(
            command,
            WINDUP,
            "--faults",
            "drop=1.5",
            "--bus",
            "virtual:x",
            "--out",
            str(tmp_path / command),
            check=False,
            timeout=60,
        )
        assert res.returncode == 2 and "Traceback" not in res.stderr, res.stderr
        assert res.stderr.strip() == "hil: error: --faults: drop=1.5: expected a probability between 0 and 1"
        assert not (tmp_path / command).exists()
