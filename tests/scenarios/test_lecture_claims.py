"""Every claim of the lecture holds on its scenario's traces, and docs/lecture-claims.md says what
the runs show (regenerate it with ``python -m hil.run.claims --write docs/lecture-claims.md``).

The checks themselves live in hil.run.claims (the document and the tests must use the same ones);
each is physics on the traces: a steady state against its formula, or the ordering the lecture's
argument predicts. Scenarios whose runs take long (the 300 s hunting file, the 13-run dither map)
are marked slow.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from hil.run.claims import CLAIMS, Finding, render, run_scenario

ROOT = Path(__file__).resolve().parents[2]
SLOW = {"control_hunting", "hunting_dither", "hunting_models"}


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory):
    cache: dict[str, dict] = {}
    out = tmp_path_factory.mktemp("claims")

    def get(stem: str):
        if stem not in cache:
            cache[stem] = run_scenario(stem, out)
        return cache[stem]

    return get


def _finding(runs, key: str) -> Finding:
    claim = next(c for c in CLAIMS if c.key == key)
    return claim.check(runs(claim.scenario))


@pytest.mark.parametrize(
    "key",
    [pytest.param(c.key, marks=[pytest.mark.slow] if c.scenario in SLOW else []) for c in CLAIMS],
)
def test_claim_holds(runs, key: str) -> None:
    f = _finding(runs, key)
    failed = [name for name, ok in f.checks.items() if not ok]
    assert f.checks and not failed, f"{key}: {failed} ({f.figure})"


@pytest.mark.slow
def test_the_document_matches_the_runs(runs) -> None:
    findings = {c.key: c.check(runs(c.scenario)) for c in CLAIMS}
    committed = (ROOT / "docs" / "lecture-claims.md").read_text()
    assert render(findings) == committed, "run: python -m hil.run.claims --write docs/lecture-claims.md"


_ALL_INPUTS = """
[scenario]
name = "inputs_lockstep"
duration = 1.0
rate_hz = 100
substeps = 10

[plant]
inertia = 1.0
friction = { model = "lugre" }

[plant.noise]
position_sigma = 2e-5
velocity_sigma = 1e-4
seed = 3

[[plant.disturbance.load]]
kind = "step"
amplitude = 0.4
t0 = 0.3

[[plant.disturbance.load]]
kind = "sine"
amplitude = 0.2
frequency = 3.0

[plant.disturbance.friction_level]
kind = "temperature"
heat_capacity = 0.01
thermal_resistance = 10.0
coefficient = -0.05

[drive]
torque_limit = 10.0
encoder_counts_per_unit = 1000000
watchdog_timeout = 0.1

[controller]
law = "pid"
K = 3.0
Ti = 0.75
Td = 2.0
derivative = "velocity"

[reference]
kind = "ramp"
slope = 0.2

[[variant]]
name = "all inputs"
"""


@pytest.mark.bus
def test_lockstep_equals_offline_with_noise_load_and_friction_drift(tmp_path: Path, private_bus: str) -> None:
    import numpy as np

    from hil.log.trace import load_trace
    from tests.rigutil import assert_same_traces, hil

    path = tmp_path / "inputs.toml"
    path.write_text(_ALL_INPUTS)
    common = ["run", str(path), "--rerun", "off"]
    hil(*common, "--mode", "offline", "--out", str(tmp_path / "off"))
    hil(*common, "--mode", "lockstep", "--bus", private_bus, "--out", str(tmp_path / "bus"), "--no-bus-log")
    assert_same_traces(tmp_path / "off", tmp_path / "bus", "all inputs")
    plant = load_trace(tmp_path / "bus" / "all_inputs" / "plant.npz")
    # every input really acted
    assert np.nanstd(plant["noise"]) > 5e-6
    assert plant["disturbance"][-1] != 0.0 and np.nanmax(plant["disturbance"]) > 0.4
    assert np.nanmax(plant["temperature"]) > 0.0 and np.nanmin(plant["friction_level"]) < 1.0
