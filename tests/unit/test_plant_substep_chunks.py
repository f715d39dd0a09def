"""Physics in uneven runs of substeps (a realtime drive catching up with the wall clock) records the same
trace, bit for bit, as whole periods (lockstep and offline): the plant's per-period path must not depend
on how the substeps are grouped."""

from __future__ import annotations

import dataclasses
import itertools
from pathlib import Path

import numpy as np
import pytest

from hil.scenario import load_scenarios
from plant_emulator.node import PlantNode

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
CHUNKS = (1, 3, 7, 12, 10, 25, 2, 9)  # substeps per call: within, across and over period boundaries


def _run(scn, chunked: bool) -> dict[str, np.ndarray]:
    node = PlantNode(scn)
    node.drive.enable()
    node.drive.set_torque(1.6, 0.0)  # past LuGre's break-away: stick, then slip
    total = 60 * scn.substeps
    sizes = itertools.cycle(CHUNKS) if chunked else itertools.repeat(scn.substeps)
    done = 0
    while done < total:
        n = min(next(sizes), total - done)
        node.advance_substeps(n)
        done += n
    return node.trace.as_dict()


@pytest.mark.parametrize(
    ("file", "variant"),
    [
        ("control_hunting.toml", "PID"),  # LuGre: the friction model's one-call substeps
        ("friction_stickslip.toml", None),  # a spring to a moving anchor: one substep at a time
        ("friction_drift_ti.toml", "PD"),  # a drifting friction level
    ],
)
def test_uneven_substep_runs_record_what_whole_periods_record(file: str, variant: str | None) -> None:
    scns = load_scenarios(SCENARIOS / file, [variant] if variant else None)
    scn = dataclasses.replace(scns[0], duration=1.0)
    whole, chunked = _run(scn, False), _run(scn, True)
    assert whole.keys() == chunked.keys()
    for name in whole:
        np.testing.assert_array_equal(chunked[name], whole[name], err_msg=name)
    assert np.nanmax(np.abs(whole["x"])) > 0  # it moved
