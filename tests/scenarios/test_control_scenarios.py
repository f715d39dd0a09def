"""The lecture's controller experiments as scenarios: each runs offline and shows its effect.

Offline runs go through ``hil.run.runner.run`` in-process (traces, summary and the metrics the table
prints); one short scenario also runs in lockstep over a private bus and must equal offline bit for
bit. Thresholds are loose against the figures the scenarios give today (see each test) but tight
enough that the effect the lecture describes has to be there.
"""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hil.log.rerun_log import LiveSpec
from hil.log.trace import load_trace
from hil.metrics import limit_cycle
from hil.process.runtime import read_json, slug
from hil.run.offline import run_offline
from hil.run.runner import RunOutcome, RunRequest, VariantOutcome, run
from hil.scenario import load_scenarios, scenarios_from_dict
from tests.rigutil import SCENARIOS, assert_same_traces, hil

FILES = ("control_hunting", "control_velocity", "control_statespace", "control_cascade")


def _run(name: str, out: Path, variants: list[str] | None = None) -> dict[str, VariantOutcome]:
    res: RunOutcome = run(
        RunRequest(SCENARIOS / f"{name}.toml", mode="offline", variants=variants, out_dir=out, rerun=LiveSpec("off")),
        echo=lambda *_: None,
    )
    assert res.ok, [v.problems for v in res.variants]
    return {v.name: v for v in res.variants}


def _traces(v: VariantOutcome) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    return load_trace(v.folder / "controller.npz"), load_trace(v.folder / "plant.npz")


@pytest.mark.parametrize("name", FILES)
def test_every_variant_validates(name: str) -> None:
    scenarios = load_scenarios(SCENARIOS / f"{name}.toml")
    assert len(scenarios) >= 3 and all(s.name == name for s in scenarios)


# -- hunting (docs/theory.md §exp-hunting, §comp-deadzone, §comp-knocker, §comp-lugre-observer) -----
@pytest.fixture(scope="module")
def hunting(tmp_path_factory: pytest.TempPathFactory) -> dict[str, VariantOutcome]:
    return _run(
        "control_hunting", tmp_path_factory.mktemp("hunting"), ["PID", "deadzone eta=0.08", "knocker", "lugre observer"]
    )


def test_plain_pid_hunts(hunting: dict[str, VariantOutcome]) -> None:
    m = hunting["PID"].metrics
    # today: half-amplitude 0.065, period 24 s
    assert m["limit_cycle_amp"] > 0.03
    _, plant = _traces(hunting["PID"])
    # the period from most of the run (many cycles, whatever the table's window holds)
    ok = np.isfinite(plant["x"])
    _, period = limit_cycle(plant["t"][ok], plant["x"][ok], window=0.8)
    assert 5.0 < period < 50.0
    late = plant["t"] > 40.0
    x, v = plant["x"][late], plant["v"][late]
    # stick-slip, not a smooth oscillation: long rests on both sides of the reference
    assert np.mean(np.abs(v) < 1e-4) > 0.5
    assert np.any(x[np.abs(v) < 1e-4] > 1.03) and np.any(x[np.abs(v) < 1e-4] < 0.97)


def test_deadzone_above_the_half_amplitude_stops_hunting(hunting: dict[str, VariantOutcome]) -> None:
    eta = 0.08
    assert eta > hunting["PID"].metrics["limit_cycle_amp"]
    m = hunting["deadzone eta=0.08"].metrics
    assert m["limit_cycle_amp"] < 0.01 * hunting["PID"].metrics["limit_cycle_amp"]
    _, plant = _traces(hunting["deadzone eta=0.08"])
    # it slips once more near 193 s (still |e| > eta before), then rests for good
    assert np.max(np.abs(plant["v"][plant["t"] > 210.0])) < 1e-4  # at rest
    assert abs(m["final_error"]) < eta  # the price: a steady error below eta


def test_knocker_and_friction_observer_shrink_hunting(hunting: dict[str, VariantOutcome]) -> None:
    pid = hunting["PID"].metrics
    # today: knocker 0.012, observer 0 (settled with zero error)
    assert hunting["knocker"].metrics["limit_cycle_amp"] < 0.3 * pid["limit_cycle_amp"]
    obs = hunting["lugre observer"].metrics
    assert obs["limit_cycle_amp"] < 0.05 * pid["limit_cycle_amp"]
    assert abs(obs["final_error"]) < 0.01
    assert obs["overshoot_pct"] < pid["overshoot_pct"]


# -- velocity control with P, PI, P + Coulomb estimation (§exp-velocity, §comp-adaptive) ----------------------------
@pytest.fixture(scope="module")
def velocity(tmp_path_factory: pytest.TempPathFactory) -> dict[str, VariantOutcome]:
    return _run("control_velocity", tmp_path_factory.mktemp("velocity"))


def test_p_controller_sticks_at_reversals(velocity: dict[str, VariantOutcome]) -> None:
    _, plant = _traces(velocity["P"])
    t, v = plant["t"], plant["v"]
    for k in (1, 2, 3):  # v_ref = sin t reverses at k pi; Coulomb friction holds v at exactly 0
        near = (t > k * math.pi - 0.5) & (t < k * math.pi + 0.5)
        assert np.sum(v[near] == 0.0) * (t[1] - t[0]) > 0.15, f"no sticking at t = {k} pi"
    assert velocity["P"].metrics["stuck_frac"] > 0.05


def test_coulomb_estimate_converges_and_reduces_the_reversal_error(velocity: dict[str, VariantOutcome]) -> None:
    p, est = velocity["P"].metrics, velocity["P + estimation"].metrics
    assert est["a_hat_final"] == pytest.approx(1.0, rel=0.01)  # the true a = Fc = 1
    ctrl, _ = _traces(velocity["P + estimation"])
    a_hat = ctrl["law_adaptive_coulomb.a_hat"]
    assert abs(a_hat[0]) < 1e-12 and np.all(np.abs(a_hat[ctrl["t"] > 3.0] - 1.0) < 0.02)
    # today: worst error after a reversal 0.22 vs 0.36, stuck 1.9 % vs 7 %
    assert est["reversal_error"] < 0.75 * p["reversal_error"]
    assert est["stuck_frac"] < 0.5 * p["stuck_frac"]
    assert est["rms_error"] < p["rms_error"]
    # the estimate removes the friction error, not the P lag of 1/sqrt(1 + K^2) = 0.196 at 1 rad/s
    assert est["reversal_error"] > 0.15
    assert velocity["PI"].metrics["stuck_frac"] > est["stuck_frac"]


# -- state-space, observer and RST anti-windup (§aw-observer, §aw-state-feedback, §aw-rst) ----------
PAIRS = (
    ("statespace no AW", "statespace AW"),
    ("observer+I no AW", "observer+I tracking"),
    ("observer+I no AW", "observer+I hold"),
    ("RST Aaw=R", "RST Aaw=Ao"),
)


@pytest.fixture(scope="module")
def statespace(tmp_path_factory: pytest.TempPathFactory) -> dict[str, VariantOutcome]:
    return _run("control_statespace", tmp_path_factory.mktemp("statespace"))


@pytest.mark.parametrize(("none", "aw"), PAIRS)
def test_antiwindup_reduces_overshoot(statespace: dict[str, VariantOutcome], none: str, aw: str) -> None:
    m0, m1 = statespace[none].metrics, statespace[aw].metrics
    assert m0["saturated_frac"] > 0.02  # the comparison is made while the limit is active
    # today: 38 -> 6, 39 -> 9, 39 -> 14, 23 -> 0 %
    assert m0["overshoot_pct"] > 15.0
    assert m1["overshoot_pct"] < 0.6 * m0["overshoot_pct"]
    assert m1["iae"] < m0["iae"]
    assert m1["final_error"] == pytest.approx(0.0, abs=1e-3)


def test_every_antiwindup_equals_none_while_unsaturated() -> None:
    path = SCENARIOS / "control_statespace.toml"
    raw = tomllib.loads(path.read_text())
    small = copy.deepcopy(raw)
    small["reference"]["amplitude"] = 0.05  # |u| stays well below the 0.5 limit
    small["scenario"]["duration"] = 10.0
    commands = {}
    for scn in scenarios_from_dict(small, source=path):
        res = run_offline(scn)
        u = res.controller.trace.column("command")
        assert np.max(np.abs(u)) < 0.9 * scn.drive.torque_limit
        assert np.max(np.abs(u)) > 0.01  # it did move
        commands[scn.variant] = u
    for none, aw in PAIRS:
        if none.startswith("RST"):  # (Aaw - R) u - Aaw v is not R v bit for bit in floating point
            np.testing.assert_allclose(commands[aw], commands[none], rtol=0, atol=1e-9)
        else:
            np.testing.assert_array_equal(commands[aw], commands[none])


# -- cascade (§aw-cascade) ---------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cascade(tmp_path_factory: pytest.TempPathFactory) -> dict[str, VariantOutcome]:
    return _run("control_cascade", tmp_path_factory.mktemp("cascade"), ["no AW", "conditional", "tracking"])


def test_cascade_outer_integrator_stays_bounded(cascade: dict[str, VariantOutcome]) -> None:
    none = cascade["no AW"].metrics
    assert none["saturated_frac"] > 0.5 and none["integrator_peak"] > 1.0  # today: 2.5, 81 % saturated
    for name in ("conditional", "tracking"):
        m = cascade[name].metrics
        assert m["integrator_peak"] < 0.3 * none["integrator_peak"], name
        assert m["overshoot_pct"] <= none["overshoot_pct"], name
        assert m["overshoot_pct"] < 25.0 and m["final_error"] == pytest.approx(0.0, abs=1e-3), name
    ctrl, _ = _traces(cascade["conditional"])
    held = ctrl["law_outer.I"][ctrl["t"] < 2.0]  # saturated from the step on: nothing integrated
    assert np.all(held == 0.0)


# -- lockstep over a real bus equals offline --------------------------------------------------------
@pytest.mark.bus
def test_lockstep_equals_offline_with_a_compensator(tmp_path: Path, private_bus: str) -> None:
    variant = "P + estimation"
    common = [
        "run",
        str(SCENARIOS / "control_velocity.toml"),
        "--variant",
        variant,
        "--duration",
        "4",
        "--rerun",
        "off",
    ]
    hil(*common, "--mode", "offline", "--out", str(tmp_path / "off"))
    hil(*common, "--mode", "lockstep", "--bus", private_bus, "--out", str(tmp_path / "bus"))
    folder = slug(variant)
    assert_same_traces(tmp_path / "off", tmp_path / "bus", variant)
    ctrl = load_trace(tmp_path / "bus" / folder / "controller.npz")
    assert len(ctrl["t"]) == 800  # 4 s at 200 Hz
    assert abs(ctrl["law_adaptive_coulomb.a_hat"][-1] - 1.0) < 0.05  # the estimator really ran
    summary = read_json(tmp_path / "bus" / "summary.json")
    assert summary["ok"] and summary["mode"] == "lockstep" and summary["bus"] == private_bus
