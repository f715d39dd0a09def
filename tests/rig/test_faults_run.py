"""What injected faults do to a run (hil run --faults): the drive stays safe and the run says so."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.bus.faults import FAULT_KINDS
from hil.log.recording import read_scalars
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


def test_fault_counts_are_on_the_recordings_cycle_timeline(tmp_path: Path, private_bus: str) -> None:
    """Every frame delayed by 1 ms, 1 in 20 duplicated: the recording holds, per node and cycle, how
    many of each were injected so far, the last row agrees with summary.json, and every cycle
    delays at least the frame that opens or answers it."""
    spec = "delay=1ms,duplicate=0.05,seed=7"
    res = hil(
        "run",
        WINDUP,
        "--variant",
        "Tt=1",
        "--duration",
        "1",
        "--bus",
        private_bus,
        "--out",
        str(tmp_path),
        "--no-bus-log",
        "--faults",
        spec,
        check=False,
        timeout=120,
    )
    assert res.returncode == 0, res.stdout + res.stderr
    summary = read_json(tmp_path / "summary.json")
    (variant,) = summary["variants"]
    recording = tmp_path / "recording.rrd"
    for role in ("controller", "plant"):
        t, counts = read_scalars(recording, f"Tt=1/faults/{role}")
        np.testing.assert_array_equal(t, np.arange(len(t)))
        assert len(t) >= 100  # 1 s at 100 Hz
        kinds = dict(zip(FAULT_KINDS, counts.T, strict=True))
        assert np.all(np.diff(counts, axis=0) >= 0)  # counts so far never go down
        assert np.all(np.diff(kinds["delayed"]) >= 1)  # each period sends at least one frame
        assert kinds["dropped"].max() == 0 and kinds["corrupted"].max() == 0  # not asked for
        assert kinds["duplicated"][-1] > 0
        injected = variant[role]["bus_counters"]["faults"]
        assert injected["spec"] == spec
        for kind in ("delayed", "duplicated"):
            total = injected["tx"].get(kind, 0) + injected["rx"].get(kind, 0)
            # the last recorded cycle comes before the stop frames of the end of run
            assert kinds[kind][-1] <= total <= kinds[kind][-1] + 10, (role, kind)
