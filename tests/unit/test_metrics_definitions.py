"""hil/metrics.py figure by figure: each is its definition on a synthetic trace whose answer is known.

The step figures (overshoot, settling, IAE) are pinned on formula responses in
test_pinned_from_first_principles.py; here: the edges each definition states (inclusive bands, the
fewest samples and crossings a figure needs, missing columns), ``summarize`` against the functions it
composes on a run with every column, the defaults that must agree with the ``[metrics]`` table and the
batched figures, and the comparison table's headings and display scales.
"""

from __future__ import annotations

import inspect
import math

import numpy as np
import pytest

from hil import batch_metrics, metrics
from hil.scenario import MetricsConfig

# -- edges of the definitions ---------------------------------------------------------------------


def test_the_settling_band_is_inclusive() -> None:
    # "stays within ±band·|step|": a sample exactly on the band edge is inside (0.5 is exact in binary)
    t = np.arange(4.0)
    y = np.array([0.0, 0.5, 1.0, 1.0])
    assert metrics.settling_time(t, np.ones(4), y, band=0.5) == 1.0
    assert metrics.settling_time(t, np.ones(4), y, band=0.25) == 2.0
    # the band is relative to the step: a step of 4 with band 0.25 allows |y - r| <= 1
    assert metrics.settling_time(t, np.full(4, 4.0), np.array([0.0, 3.0, 4.0, 4.0]), band=0.25) == 1.0
    assert metrics.settling_time(t, np.full(4, 4.0), np.array([0.0, 2.9, 4.0, 4.0]), band=0.25) == 2.0


def test_iae_needs_two_samples_and_no_more() -> None:
    t = np.array([0.0, 0.5])
    assert metrics.iae(t, np.ones(2), np.array([0.0, 0.5])) == pytest.approx((1.0 + 0.5) * 0.5)


def test_a_limit_cycle_period_from_exactly_two_full_cycles() -> None:
    period, dt = 1.0, 1e-3
    t = np.arange(0.0, 2.5 * period, dt)
    x = np.sin(2 * math.pi * (t - 0.25 * period) / period)  # upward crossings at 0.25, 1.25, 2.25
    assert metrics.MIN_FULL_CYCLES == 2  # the docstring's "at least two full cycles (three crossings)"
    amp, p = metrics.limit_cycle(t, x, window=1.0)
    assert p == pytest.approx(period, rel=0.02) and amp == pytest.approx(1.0, rel=0.05)
    # one and a half cycles (two crossings): no period
    short = t < 1.5 * period
    amp, p = metrics.limit_cycle(t[short], x[short], window=1.0)
    assert amp > 0.5 and math.isnan(p)


def test_limit_cycle_edges() -> None:
    # four samples are enough to tell a settled axis; three are not
    t = np.arange(4.0)
    assert metrics.limit_cycle(t, 2.0 * t, window=1.0) == (0.0, pytest.approx(math.nan, nan_ok=True))
    assert all(math.isnan(v) for v in metrics.limit_cycle(t[:3], t[:3], window=1.0))
    # a window of two samples is too short for a straight line: the amplitude is about the mean
    t = np.arange(8.0)
    x = np.array([0.0] * 6 + [0.0, 1.0])
    amp, p = metrics.limit_cycle(t, x, window=0.25)
    assert amp == 0.5 and math.isnan(p)
    # "(0, NaN) when the amplitude is below min_amplitude": exactly at it is not below
    assert metrics.limit_cycle(t, x, window=0.25, min_amplitude=0.5)[0] == 0.5
    assert metrics.limit_cycle(t, x, window=0.25, min_amplitude=0.5000001)[0] == 0.0
    # all samples at one instant: no line to fit either
    same = np.zeros(8)
    x = np.array([0.0, 1.0] * 4)
    amp, _ = metrics.limit_cycle(same, x, window=1.0)
    assert amp == 0.5


def test_one_reversal_from_two_moving_samples() -> None:
    t = np.array([0.0, 1.0, 2.0])
    assert list(metrics.reversal_times(t, np.array([0.0, 1.0, 0.0]))) == [2.0]  # up, then down
    assert list(metrics.reversal_times(t, np.array([0.0, 1.0, 1.0]))) == []
    assert list(metrics.reversal_times(t, np.array([1.0, 1.0, -1.0]), "velocity")) == [2.0]


def test_the_default_reversal_window_is_a_quarter_of_the_shortest_spacing() -> None:
    dt = 0.01
    t = np.arange(0.0, 3.0, dt)
    ref = np.where(t < 1, t, np.where(t < 2, 2 - t, t - 2))  # reversals at t = 1 and t = 2: window 0.25 s
    y = ref.copy()
    y[np.isclose(t, 1.2)] += 0.3  # 0.2 s after a reversal: counted
    y[np.isclose(t, 2.3)] += 0.9  # 0.3 s after one: outside the window
    assert metrics.reversal_error(t, ref, y) == pytest.approx(0.3)
    # with one reversal (at 1.01 s, the first sample moving down): an eighth of the run, 1.99 s / 8
    one = t < 2
    y = ref[one].copy()
    y[np.isclose(t[one], 1.2)] += 0.4
    y[np.isclose(t[one], 1.3)] += 0.8
    assert metrics.reversal_error(t[one], ref[one], y) == pytest.approx(0.4)


def test_missing_columns_give_nan_not_an_error() -> None:
    v = np.array([0.0, 1.0])
    assert math.isnan(metrics.breakaway_force({"v": v}, 0.5))
    assert math.isnan(metrics.breakaway_force({"f_ext": v}, 0.5))
    plant = {"t": np.array([0.0, 0.1, 0.2]), "command": np.ones(3)}
    assert math.isnan(metrics.windup_area({"law_v": np.ones(3)}, plant))
    plant["applied"] = np.zeros(3)
    assert metrics.windup_area({"law_v": np.ones(3)}, plant) == pytest.approx(0.3)
    assert metrics.windup_area({"law_v": 3 * np.ones(3), "law_u": np.zeros(3)}, plant) == pytest.approx(0.9)
    two = {"t": np.array([0.0, 0.1]), "command": np.ones(2), "applied": np.zeros(2)}  # two samples suffice
    assert metrics.windup_area({}, two) == pytest.approx(0.2)
    assert math.isnan(metrics.windup_area({}, {"t": np.array([0.0, np.nan]), "command": np.ones(2)}))


# -- summarize on a run with every column ---------------------------------------------------------


def synthetic_run(n: int = 2000, dt: float = 1e-3) -> tuple[dict, dict]:
    t = np.arange(n) * dt
    ref = np.ones(n)
    y = 1 - np.exp(-t / 0.05) + 0.01 * np.sin(2 * math.pi * t / 0.1)  # a step plus a small cycle
    y[n // 2] = np.nan  # a hole the realtime loop left: dropped
    ctrl = {
        "t": t,
        "reference": ref,
        "position": y,
        "velocity": np.gradient(y, dt),
        "law_I": np.linspace(0.0, -2.0, n),
        "law_adaptive_coulomb.a_hat": np.r_[np.linspace(0.0, 0.8, n - 1), np.nan],
        "law_v": np.linspace(0.0, 3.0, n),
        "law_u": np.clip(np.linspace(0.0, 3.0, n), None, 2.0),
    }
    plant = {
        "t": t,
        "x": y.copy(),
        "v": np.where(t < 0.5, 0.0, 0.01),
        "applied": np.where(t < 0.2, 2.0, 0.5),
        "saturated": (t < 0.1).astype(float),
        "command": np.where(t < 0.2, 3.0, 0.5),
        "friction": -t,  # the peak is |F|, of either sign
        "f_ext": np.linspace(0.0, 5.0, n),
    }
    plant["x"][n // 2] = 0.5
    return ctrl, plant


def test_summarize_is_its_figures_on_the_rows_that_were_logged() -> None:
    ctrl, plant = synthetic_run()
    s = metrics.summarize(ctrl, plant, torque_limit=2.0, resolution=1e-4, breakaway_velocity=5e-3)
    ok = np.isfinite(ctrl["position"])
    t, r, y = ctrl["t"][ok], ctrl["reference"][ok], ctrl["position"][ok]
    assert s["cycles"] == ok.sum() == len(ok) - 1
    assert s["overshoot_pct"] == metrics.overshoot_percent(r, y)
    assert s["settling_s"] == metrics.settling_time(t, r, y, 0.02)
    assert s["iae"] == metrics.iae(t, r, y)
    # saturated: flagged by the drive (t < 0.1) or at the limit 2.0 (t < 0.2)
    assert s["saturated_frac"] == pytest.approx(0.1)
    assert s["stuck_frac"] == pytest.approx(0.25)  # |v| below 1e-6 for t < 0.5 of 2 s
    assert s["final_error"] == r[-1] - y[-1]
    amp, period = metrics.limit_cycle(plant["t"], plant["x"], 0.25, min_amplitude=2e-4)
    assert (s["limit_cycle_amp"], s["limit_cycle_period_s"]) == (amp, period)
    assert period == pytest.approx(0.1, rel=0.02)
    assert (s["rms_error"], s["max_error"]) == metrics.tracking_errors(r, y)
    assert math.isnan(s["reversal_error"])  # a step has no reversal
    assert s["a_hat_final"] == pytest.approx(0.8)
    assert s["integrator_peak"] == pytest.approx(2.0)
    # command - applied: 1 for 0.2 s; law v - u: (3 - 2) / 2 over the last third of 2 s: the larger
    assert s["windup_area"] == pytest.approx(np.sum(ctrl["law_v"] - ctrl["law_u"]) * 1e-3)
    assert s["friction_peak"] == pytest.approx(t[-1])
    assert s["breakaway_force"] == pytest.approx(plant["f_ext"][500])  # v = 0.01 > 5e-3 from t = 0.5
    assert s["x_max"] == pytest.approx(np.nanmax(np.abs(plant["x"])))
    mean_e, rms_e, i_mean, i_std = metrics.steady_figures(ctrl, plant, 0.25)
    assert (s["steady_error"], s["steady_rms_error"], s["integrator_mean"], s["integrator_std"]) == (
        mean_e,
        rms_e,
        i_mean,
        i_std,
    )
    assert i_mean == pytest.approx(np.mean(ctrl["law_I"][1500:]))
    assert set(s) == set(metrics.METRICS)


def test_summarize_on_velocity_uses_the_velocity_columns() -> None:
    ctrl, plant = synthetic_run()
    s = metrics.summarize(ctrl, plant, signal="velocity")
    v = ctrl["velocity"]
    assert s["final_error"] == ctrl["reference"][-1] - v[-1]
    assert s["cycles"] == np.isfinite(v).sum() == len(v) - 2  # the hole spreads to both neighbours
    assert s["limit_cycle_amp"] == metrics.limit_cycle(plant["t"], plant["v"], 0.25, 2e-6)[0]


def test_summarize_of_a_plant_without_columns() -> None:
    ctrl, _ = synthetic_run()
    s = metrics.summarize(ctrl, {})
    for key in ("saturated_frac", "stuck_frac", "limit_cycle_amp", "windup_area", "friction_peak", "x_max"):
        assert math.isnan(s[key]), key
    assert math.isnan(s["breakaway_force"]) and math.isnan(s["steady_error"])


def test_summarize_defaults_are_the_metrics_table_defaults_and_the_batch_ones() -> None:
    scalar = inspect.signature(metrics.summarize).parameters
    batch = inspect.signature(batch_metrics.summarize_batch).parameters
    cfg = MetricsConfig()
    assert scalar["settle_band"].default == cfg.settle_band
    assert scalar["steady_window"].default == cfg.steady_window
    assert scalar["stuck_velocity"].default == cfg.rest_velocity
    assert scalar["signal"].default == cfg.signal
    for name in ("settle_band", "steady_window", "stuck_velocity", "torque_limit", "resolution", "breakaway_velocity"):
        assert scalar[name].default == batch[name].default, name
    assert scalar["torque_limit"].default == math.inf  # no limit unless the drive has one
    # the functions' own defaults agree with the table's
    assert inspect.signature(metrics.settling_time).parameters["band"].default == cfg.settle_band
    assert inspect.signature(metrics.limit_cycle).parameters["window"].default == cfg.steady_window


# -- the comparison table -------------------------------------------------------------------------


def test_fractions_are_shown_in_percent_and_everything_else_as_it_is() -> None:
    for key, (heading, scale) in metrics.METRICS.items():
        if key.endswith("_frac"):
            assert scale == 100.0 and heading.endswith("%"), key
        else:
            assert scale == 1.0, key  # overshoot_pct is a percentage already
    assert set(metrics.STEP_COLUMNS) <= set(metrics.METRICS)
    assert set(metrics.TRACKING_COLUMNS) <= set(metrics.METRICS)


@pytest.mark.parametrize(
    ("x", "text"),
    [
        (None, "-"),
        (math.nan, "-"),
        (math.inf, "-"),
        (-math.inf, "-"),
        (7, "7"),
        (123.4, "123"),
        (100.0, "100"),
        (-250.0, "-250"),
        (99.5, "99.50"),
        (1.0, "1.00"),
        (-5.0, "-5.00"),
        (0.012345, "0.0123"),
        (-0.5, "-0.5"),
        (0.0, "0"),
    ],
)
def test_format_figure_three_significant_digits(x: object, text: str) -> None:
    assert metrics.format_figure(x) == text
