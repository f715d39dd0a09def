"""Every point of a batched run equals the scalar offline run of the same parameters.

Random points of the windup, hunting and velocity-control experiments, stepped together by
hil/run/batch.py, against hil/run/offline.py one point at a time: traces column by column and the
figures of hil.metrics.summarize. Windup and velocity control are frictionless or Coulomb-only, so
equality is exact; LuGre's exponentials come from numpy's SIMD library in the batch and from libm
in the scalar run, which differ in the last bit for some arguments, so there the runs agree to
round-off.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from hil.metrics import summarize
from hil.run.batch import Unbatchable, run_batch
from hil.run.offline import run_offline
from hil.run.sweep.task import point_scenario
from hil.scenario import Scenario

ROOT = Path(__file__).resolve().parents[2]
RNG = np.random.default_rng(20261215)


def _points(
    path: str, variant: str, draws: dict[str, tuple[float, float]], n: int, fixed: dict[str, object] | None = None
) -> list[Scenario]:
    raw = tomllib.loads((ROOT / path).read_text())
    out = []
    for _ in range(n):
        point = {k: float(RNG.uniform(a, b)) for k, (a, b) in draws.items()}
        point.update(fixed or {})
        out.append(point_scenario(raw, variant, point, str(ROOT / path)))  # type: ignore[arg-type]
    return out


def _scalar(scn: Scenario) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray], dict[str, float]]:
    res = run_offline(scn)
    ctrl, plant = res.controller.trace.as_dict(), res.plant.trace.as_dict()
    m = scn.metrics
    figs = summarize(
        ctrl,
        plant,
        signal=m.signal,
        settle_band=m.settle_band,
        steady_window=m.steady_window,
        stuck_velocity=m.rest_velocity,
        torque_limit=scn.drive.torque_limit,
        resolution=1.0 / scn.drive.encoder_counts_per_unit,
    )
    return ctrl, plant, figs


def _compare(scenarios: list[Scenario], exact: bool) -> None:
    batch = run_batch(scenarios, full_traces=True)
    figures = batch.metrics()
    assert not batch.failures
    for i, scn in enumerate(scenarios):
        ctrl, plant, figs = _scalar(scn)
        b_ctrl, b_plant = batch.traces(i)
        for name, (want, got) in {
            **{f"ctrl.{k}": (ctrl[k], b_ctrl[k]) for k in b_ctrl},
            **{f"plant.{k}": (plant[k], b_plant[k]) for k in b_plant},
        }.items():
            if exact:
                np.testing.assert_array_equal(got, want, err_msg=f"point {i} {name}")
            else:
                np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12, err_msg=f"point {i} {name}")
        for key, want in figs.items():
            got = figures[i][key]
            if math.isnan(want):
                assert math.isnan(got), (i, key, got)
            else:
                assert got == pytest.approx(want, rel=1e-9, abs=1e-12), (i, key)


@pytest.mark.parametrize(
    "variant, fixed",
    [
        ("no anti-windup", {}),
        ("Tt=1", {}),
        ("Tt=1", {"controller.antiwindup": "clamping"}),
        ("Tt=1 actuator model", {}),
    ],
)
def test_windup_points_equal_scalar_runs_exactly(variant: str, fixed: dict[str, object]) -> None:
    scenarios = _points(
        "scenarios/windup.toml",
        variant,
        {
            "controller.K": (0.5, 1.0),
            "controller.Tt": (0.05, 5.0),
            "drive.torque_limit": (0.05, 0.2),
            "controller.Td": (1.0, 3.0),
        },
        3,
        {"scenario.duration": 30.0, **fixed},
    )
    _compare(scenarios, exact=True)


@pytest.mark.parametrize(
    "variant, draws",
    [
        (
            "P + estimation",
            {"controller.compensation.adaptive_coulomb.k": (5.0, 20.0), "plant.friction.Fc": (0.5, 1.5)},
        ),
        ("P + coulomb ff", {"plant.friction.Fc": (0.5, 1.5)}),
        ("PI", {"controller.K": (1.0, 4.0)}),
    ],
)
def test_velocity_control_points_equal_scalar_runs_exactly(variant: str, draws: dict) -> None:
    _compare(_points("scenarios/control_velocity.toml", variant, draws, 3), exact=True)


@pytest.mark.slow
@pytest.mark.parametrize(
    "variant, draws",
    [
        ("PID", {"plant.friction.Fc": (0.8, 1.2), "plant.friction.Fs": (1.3, 1.7)}),
        ("deadzone eta=0.03", {"controller.deadzone": (0.01, 0.1)}),
        ("knocker", {"controller.compensation.knocker.a": (0.2, 0.8)}),
        ("coulomb ff", {"plant.friction.Fc": (0.8, 1.2)}),
        ("dither", {"controller.compensation.dither.amplitude": (0.1, 0.6)}),
    ],
)
def test_hunting_points_equal_scalar_runs_to_round_off(variant: str, draws: dict) -> None:
    _compare(_points("scenarios/control_hunting.toml", variant, draws, 2, {"scenario.duration": 40.0}), exact=False)


def test_a_law_without_batch_form_is_refused_with_the_reason() -> None:
    scenarios = _points("scenarios/control_hunting.toml", "lugre observer", {}, 2, {"scenario.duration": 1.0})
    with pytest.raises(Unbatchable, match="LuGreObserver has no batch form"):
        run_batch(scenarios)


def test_points_of_different_structure_are_not_stepped_together() -> None:
    a = _points("scenarios/windup.toml", "Tt=1", {}, 1, {"scenario.duration": 1.0})
    b = _points("scenarios/windup.toml", "Tt=1", {}, 1, {"scenario.duration": 1.0, "controller.antiwindup": "none"})
    with pytest.raises(Unbatchable, match="antiwindup differs"):
        run_batch(a + b)
