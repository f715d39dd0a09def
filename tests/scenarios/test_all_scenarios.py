"""Every scenario file of the repository is valid, and every variant runs offline without NaN."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from hil.offline import run_offline
from hil.scenario import load_scenarios
from tests.rigutil import SCENARIOS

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
