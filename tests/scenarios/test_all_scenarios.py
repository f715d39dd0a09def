"""Every scenario file of the repository is valid, and every variant runs offline without NaN."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hil.process.runtime import read_json
from hil.run.offline import run_offline
from hil.scenario import load_scenarios
from tests.rigutil import SCENARIOS, assert_same_traces, hil

FILES = sorted(SCENARIOS.glob("*.toml"))


def test_there_are_scenarios() -> None:
    assert len(FILES) >= 1


@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_scenario_variants_run_offline(path: Path) -> None:
    for scn in load_scenarios(path):
        short = replace(scn, duration=min(scn.duration, 200 / scn.rate_hz))
        res = run_offline(short)
        ctrl = res.controller.trace.as_dict()
        assert len(ctrl["t"]) == short.cycles
        for column in ("position", "velocity", "command", "applied"):
            assert np.all(np.isfinite(ctrl[column])), f"{scn.label}: {column} has NaN"
        plant = res.plant.trace.as_dict()
        assert np.all(np.isfinite(plant["x"][: short.cycles])), f"{scn.label}: plant x has NaN"


@pytest.mark.bus
@pytest.mark.parametrize("path", FILES, ids=[p.stem for p in FILES])
def test_every_scenario_runs_in_lockstep_and_realtime_over_the_bus(
    path: Path, tmp_path: Path, private_bus: str
) -> None:
    """The first variant of each experiment, briefly: lockstep over the bus equals offline exactly,
    and a realtime run completes with the drive ending safe."""
    scn = load_scenarios(path)[0]
    seconds = f"{max(0.3, 50 / scn.rate_hz):g}"
    common = ["run", str(path), "--variant", scn.variant, "--duration", seconds, "--rerun", "off"]
    hil(*common, "--mode", "offline", "--out", str(tmp_path / "off"))
    hil(*common, "--mode", "lockstep", "--bus", private_bus, "--out", str(tmp_path / "bus"), "--no-bus-log")
    assert_same_traces(tmp_path / "off", tmp_path / "bus", scn.variant)
    hil(*common, "--mode", "realtime", "--bus", private_bus, "--out", str(tmp_path / "rt"))
    (v,) = read_json(tmp_path / "rt" / "summary.json")["variants"]
    assert v["ok"], v["problems"]
    assert v["controller"]["cycles_done"] == v["controller"]["cycles_planned"]
    assert v["plant"]["final_state"] != "ENABLED"
