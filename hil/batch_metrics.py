"""The figures of hil/metrics.py ``summarize`` for N runs at once, over time-major (cycles, N) traces.

A batched sweep keeps its traces cycle by cycle (one contiguous row per period for all points), so its
figures are reductions along axis 0 instead of N calls of ``summarize`` on strided columns. Each
figure follows its scalar definition; only summation order may differ (numpy reduces along axis 0
row by row), so values agree with ``summarize`` to round-off (tests/unit/test_batch_metrics.py).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from hil.metrics import INTEGRATOR_COLUMNS, MIN_FULL_CYCLES, reversal_times


def _last_true(mask: np.ndarray) -> np.ndarray:
    """Index of the last True along axis 0 per column; -1 where none."""
    c = mask.shape[0]
    any_ = mask.any(axis=0)
    last = c - 1 - np.argmax(mask[::-1], axis=0)
    return np.where(any_, last, -1)


def _first_true(mask: np.ndarray) -> np.ndarray:
    any_ = mask.any(axis=0)
    return np.where(any_, np.argmax(mask, axis=0), -1)


def overshoot_percent(ref: np.ndarray, y: np.ndarray) -> np.ndarray:
    r0, r1 = y[0], ref[-1]
    step = r1 - r0
    with np.errstate(invalid="ignore", divide="ignore"):
        peak = np.nanmax((y - r1) * np.sign(step), axis=0)
        out = np.maximum(peak, 0.0) / np.abs(step) * 100.0
    return np.where(step == 0, math.nan, out)


def settling_time(t: np.ndarray, ref: np.ndarray, y: np.ndarray, band: float) -> np.ndarray:
    r0, r1 = y[0], ref[-1]
    step = np.abs(r1 - r0)
    outside = np.abs(y - r1) > band * step
    last = _last_true(outside)
    c = len(t)
    settled = np.where(last < 0, t[0], t[np.minimum(last + 1, c - 1)])
    out = np.where(last == c - 1, math.nan, settled)
    return np.where(step == 0, math.nan, out)


def limit_cycle(
    t: np.ndarray, x: np.ndarray, window: float, min_amplitude: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """hil.metrics.limit_cycle per column: detrend by a straight line over the window, half the
    peak-to-peak as amplitude, the mean spacing of upward zero crossings as period."""
    n = x.shape[1]
    if len(t) < 4:
        return np.full(n, math.nan), np.full(n, math.nan)
    start = int(len(t) * (1 - window))
    tw, xw = t[start:], x[start:]
    if len(tw) > 2 and np.ptp(tw) > 0:
        coef = np.polynomial.polynomial.polyfit(tw, xw, 1)  # (2, N): intercept, slope
        xw = xw - (coef[0] + np.outer(tw, coef[1]))
    else:
        xw = xw - np.nanmean(xw, axis=0)
    amp = (np.nanmax(xw, axis=0) - np.nanmin(xw, axis=0)) / 2
    up = (xw[:-1] < 0) & (xw[1:] >= 0)
    count = up.sum(axis=0)
    first, last = _first_true(up), _last_true(up)
    with np.errstate(invalid="ignore", divide="ignore"):
        period = (tw[np.maximum(last, 0)] - tw[np.maximum(first, 0)]) / (count - 1)
    period = np.where(count >= MIN_FULL_CYCLES + 1, period, math.nan)  # the scalar rule: two full cycles
    settled = amp < min_amplitude
    return np.where(settled, 0.0, amp), np.where(settled, math.nan, period)


def reversal_error(t: np.ndarray, ref: np.ndarray, e: np.ndarray, signal: str) -> np.ndarray:
    """hil.metrics.reversal_error per column, with the reversal times found once per distinct reference."""
    out = np.full(ref.shape[1], math.nan)
    groups: dict[bytes, list[int]] = {}
    for i in range(ref.shape[1]):
        groups.setdefault(ref[:, i].tobytes(), []).append(i)
    for cols in groups.values():
        rev = reversal_times(t, ref[:, cols[0]], signal)
        if not rev.size:
            continue
        window = float(np.min(np.diff(rev))) / 4 if rev.size > 1 else float(t[-1] - t[0]) / 8
        worst = np.stack([np.nanmax(e[(t >= r) & (t <= r + window)][:, cols], axis=0) for r in rev])
        out[cols] = worst.max(axis=0)
    return out


def summarize_batch(
    controller: Mapping[str, np.ndarray],
    plant: Mapping[str, np.ndarray],
    *,
    signal: str = "position",
    settle_band: float = 0.02,
    steady_window: float = 0.25,
    stuck_velocity: float = 1e-6,
    torque_limit: np.ndarray | float = math.inf,
    resolution: np.ndarray | float = 1e-6,
    breakaway_velocity: float = 1e-3,
) -> dict[str, np.ndarray]:
    """``summarize`` for N runs: columns are (cycles, N) arrays, ``t`` of both traces is (cycles,).
    The traces must be complete (no missing rows), as an offline run's are."""
    t, ref, y = controller["t"], controller["reference"], controller[signal]
    n_cycles, n = y.shape
    dt = float(np.median(np.diff(t))) if len(t) >= 2 else math.nan
    applied, saturated = plant["applied"], plant["saturated"]
    sat = (saturated > 0) | (np.abs(applied) >= np.asarray(torque_limit) * (1 - 1e-9))
    truth = plant["x" if signal == "position" else "v"]
    amp, period = limit_cycle(plant["t"], truth, steady_window, 2 * np.asarray(resolution, dtype=float))
    e = np.abs(ref - y)
    with np.errstate(invalid="ignore"):
        out: dict[str, np.ndarray] = {
            "cycles": np.full(n, n_cycles),
            "overshoot_pct": overshoot_percent(ref, y),
            "settling_s": settling_time(t, ref, y, settle_band),
            "iae": np.nansum(e, axis=0) * dt if len(t) >= 2 else np.full(n, math.nan),
            "saturated_frac": sat.mean(axis=0),
            "stuck_frac": (np.abs(plant["v"]) < stuck_velocity).mean(axis=0),
            "final_error": ref[-1] - y[-1],
            "limit_cycle_amp": amp,
            "limit_cycle_period_s": period,
            "rms_error": np.sqrt(np.mean(e * e, axis=0)),
            "max_error": np.max(e, axis=0),
            "reversal_error": reversal_error(t, ref, e, signal),
        }
    out["a_hat_final"] = np.full(n, math.nan)
    for key in sorted(controller):
        if key.startswith("law_") and key.endswith("a_hat"):
            out["a_hat_final"] = controller[key][-1]
            break
    out["integrator_peak"] = np.full(n, math.nan)
    for key in INTEGRATOR_COLUMNS:
        if key in controller:
            out["integrator_peak"] = np.nanmax(np.abs(controller[key]), axis=0)
            break
    pt = plant["t"]
    pdt = float(np.nanmedian(np.diff(pt))) if len(pt) >= 2 else math.nan
    areas = [np.nansum(np.abs(plant["command"] - plant["applied"]), axis=0) * pdt]
    if "law_v" in controller and "law_u" in controller:
        areas.append(np.nansum(np.abs(controller["law_v"] - controller["law_u"]), axis=0) * pdt)
    out["windup_area"] = np.maximum.reduce(areas)
    out["friction_peak"] = np.nanmax(np.abs(plant["friction"]), axis=0)
    moving = _first_true(np.abs(plant["v"]) > breakaway_velocity)
    out["breakaway_force"] = np.where(
        moving >= 0, np.abs(plant["f_ext"][np.maximum(moving, 0), np.arange(n)]), math.nan
    )
    out["x_max"] = np.nanmax(np.abs(plant["x"]), axis=0)
    out.update(steady_figures(controller, plant, steady_window))
    return out


def steady_figures(
    controller: Mapping[str, np.ndarray], plant: Mapping[str, np.ndarray], window: float
) -> dict[str, np.ndarray]:
    """hil.metrics.steady_figures per column: error r - x on the true position and the integrator's
    mean and spread over the last ``window`` fraction of the run."""
    x, ref = plant["x"], controller["reference"]
    n = min(len(x), len(ref))
    start = int(n * (1 - window))
    e = (ref[:n] - x[:n])[start:]
    nan = np.full(x.shape[1], math.nan)
    out = {
        "steady_error": e.mean(axis=0) if len(e) else nan,
        "steady_rms_error": np.sqrt(np.mean(e * e, axis=0)) if len(e) else nan,
        "integrator_mean": nan,
        "integrator_std": nan,
    }
    for key in INTEGRATOR_COLUMNS:
        if key in controller:
            i = controller[key][start:n]
            if len(i):
                out["integrator_mean"], out["integrator_std"] = i.mean(axis=0), i.std(axis=0)
            break
    return out
