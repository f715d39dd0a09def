"""Two real processes over a real python-can bus, in lockstep, reproduce the offline run exactly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from hil.log.trace import load_trace
from hil.process.runtime import read_json
from tests.rigutil import SCENARIOS, assert_same_traces, hil

pytestmark = pytest.mark.bus


@pytest.mark.parametrize("variant", ["no anti-windup", "Tt=1"])
def test_lockstep_over_bus_equals_offline_sample_for_sample(tmp_path: Path, private_bus: str, variant: str) -> None:
    common = ["run", str(SCENARIOS / "windup.toml"), "--variant", variant, "--duration", "12"]
    hil(*common, "--mode", "offline", "--out", str(tmp_path / "off"))
    hil(*common, "--mode", "lockstep", "--bus", private_bus, "--out", str(tmp_path / "bus"))
    folder = variant.replace(" ", "_")
    assert_same_traces(tmp_path / "off", tmp_path / "bus", variant)
    ctrl = load_trace(tmp_path / "bus" / folder / "controller.npz")
    assert len(ctrl["t"]) == 1200 and np.all(np.isfinite(ctrl["position"]))
    # the run really moved and really saturated: the comparison is not between two flat lines
    assert np.max(ctrl["position"]) > 0.5
    assert np.max(np.abs(ctrl["command"])) > 0.1
    summary = read_json(tmp_path / "bus" / "summary.json")
    assert summary["ok"] and summary["mode"] == "lockstep" and summary["bus"] == private_bus


def test_encoder_and_torque_quantisation_come_from_the_dbc(tmp_path: Path) -> None:
    """What the controller saw is the truth rounded to encoder counts; the drive applied the
    command rounded to the DBC's torque resolution and clipped to its limit."""
    hil(
        "run",
        str(SCENARIOS / "windup.toml"),
        "--variant",
        "Tt=1",
        "--duration",
        "10",
        "--mode",
        "offline",
        "--out",
        str(tmp_path),
    )
    ctrl = load_trace(tmp_path / "Tt=1" / "controller.npz")
    plant = load_trace(tmp_path / "Tt=1" / "plant.npz")
    n = len(ctrl["t"])
    counts = 100000  # scenarios/windup.toml drive.encoder_counts_per_unit
    np.testing.assert_array_equal(ctrl["position"], np.floor(plant["x"][:n] * counts + 0.5) / counts)
    applied = plant["applied"][:n]
    expected = np.clip(np.round(ctrl["command"] / 1e-6) * 1e-6, -0.1, 0.1)
    np.testing.assert_allclose(applied, expected, rtol=0, atol=1e-12)
