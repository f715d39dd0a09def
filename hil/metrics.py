"""Result figures of one run: step response, saturation, stick and limit-cycle measures.

Pure numpy on the per-cycle traces; the same functions score offline, lockstep and realtime runs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np


def _final_step(ref: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(start, target): where the output starts and the final reference (a step at t = 0 has
    ref[0] equal to the target already, so the start is the output's initial value)."""
    return float(y[0]), float(ref[-1])


def overshoot_percent(ref: np.ndarray, y: np.ndarray) -> float:
    """Peak beyond the final reference, in % of the step size (0 if it never passes it)."""
    if not len(y):
        return math.nan
    r0, r1 = _final_step(ref, y)
    step = r1 - r0
    if step == 0:
        return math.nan
    peak = np.nanmax((y - r1) * np.sign(step))  # no mutate(* -> /): sign(step) is +-1 here (step != 0)
    return float(max(peak, 0.0) / abs(step) * 100.0)


def settling_time(t: np.ndarray, ref: np.ndarray, y: np.ndarray, band: float = 0.02) -> float:
    """First time after which y stays within ±band·|step| of the final reference (NaN if never)."""
    if not len(y):
        return math.nan
    r0, r1 = _final_step(ref, y)
    step = abs(r1 - r0)
    if step == 0:
        return math.nan
    outside = np.abs(y - r1) > band * step
    if not outside.any():
        return float(t[0])
    last = int(np.nonzero(outside)[0][-1])
    return math.nan if last == len(t) - 1 else float(t[last + 1])


def iae(t: np.ndarray, ref: np.ndarray, y: np.ndarray) -> float:
    """Integral of |r - y| dt (rectangle rule on the control samples)."""
    if len(t) < 2:
        return math.nan
    dt = float(np.median(np.diff(t)))
    return float(np.nansum(np.abs(ref - y)) * dt)


def time_fraction(flag: np.ndarray) -> float:
    f = np.asarray(flag, dtype=float)
    f = f[np.isfinite(f)]
    return float(f.mean()) if f.size else math.nan


MIN_FULL_CYCLES = 2  # a limit-cycle period is only reported from at least this many full cycles


def limit_cycle(
    t: np.ndarray,
    x: np.ndarray,
    window: float = 0.25,
    min_amplitude: float = 1e-6,  # no mutate(1e-06 -> 2e-06): every caller passes min_amplitude
) -> tuple[float, float]:
    """(amplitude, period) of a sustained oscillation over the last ``window`` fraction of the run.

    x is detrended by a straight line first, so a stick-slip staircase (a mass dragged along by a
    spring) counts as an oscillation about its mean motion. Amplitude is half the peak-to-peak of
    what remains; the period is the mean spacing of upward zero crossings, and only from at least
    two full cycles (three crossings): from fewer, the straight-line detrend over a fraction of a
    cycle biases the crossings (a stick-slip period of 7.611 s read as 7.80 s from 1.6 cycles), so
    the period is left out (NaN; the run's table says why). (0, NaN) when the motion has settled
    (amplitude below min_amplitude).
    """
    if len(t) < 4:
        return math.nan, math.nan
    start = int(len(t) * (1 - window))
    tw, xw = t[start:], x[start:]
    if len(tw) > 2 and np.ptp(tw) > 0:
        xw = xw - np.polyval(np.polyfit(tw, xw, 1), tw)
    else:  # <= 2 samples or one instant: < 3 crossings or spacing 0, no period; amplitude same either way
        xw = xw - np.nanmean(xw)  # no mutate(- -> +): half the peak-to-peak is the same about -mean or +mean
    amp = float((np.nanmax(xw) - np.nanmin(xw)) / 2)
    if amp < min_amplitude:
        return 0.0, math.nan
    up = np.nonzero((xw[:-1] < 0) & (xw[1:] >= 0))[0]
    if len(up) < MIN_FULL_CYCLES + 1:
        return amp, math.nan
    return amp, float(np.mean(np.diff(tw[up])))


def tracking_errors(ref: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """(RMS, max) of |r - y| over the run: for references that keep moving (sines, reversals)."""
    e = np.abs(ref - y)
    e = e[np.isfinite(e)]
    if not e.size:
        return math.nan, math.nan
    return float(np.sqrt(np.mean(e * e))), float(np.max(e))


def reversal_times(t: np.ndarray, ref: np.ndarray, signal: str = "position") -> np.ndarray:
    """Times at which the commanded motion reverses: sign changes of the reference itself for a
    velocity loop, of its slope for a position loop. Zeros are skipped, so a sine that starts at 0
    has no reversal at t = 0."""
    w = ref if signal == "velocity" else np.diff(ref, prepend=ref[:1])
    s = np.sign(w)
    nz = np.nonzero(s)[0]
    if len(nz) < 2:
        return np.zeros(0)
    flips = nz[1:][s[nz[1:]] != s[nz[:-1]]]
    return t[flips]


def reversal_error(
    t: np.ndarray, ref: np.ndarray, y: np.ndarray, signal: str = "position", window: float | None = None
) -> float:
    """Worst |r - y| within ``window`` seconds after a reversal (friction holds the axis while the
    reference has already turned). Default window: a quarter of the shortest spacing between
    reversals (an eighth of the run with only one). NaN without reversals."""
    rev = reversal_times(t, ref, signal)
    if not rev.size:
        return math.nan
    if window is None:
        window = float(np.min(np.diff(rev))) / 4 if rev.size > 1 else float(t[-1] - t[0]) / 8
    e = np.abs(ref - y)
    worst = [np.nanmax(e[(t >= r) & (t <= r + window)]) for r in rev]
    return float(max(worst))


def last_finite(controller: Mapping[str, np.ndarray], suffix: str) -> float:
    """Final value of the first law signal whose column ends with ``suffix`` (e.g. the adaptive
    Coulomb estimate ``law_adaptive_coulomb.a_hat``); NaN if the law logs none."""
    for key in sorted(controller):
        if key.startswith("law_") and key.endswith(suffix):
            x = np.asarray(controller[key], dtype=float)
            x = x[np.isfinite(x)]
            return float(x[-1]) if x.size else math.nan
    return math.nan


#: integrator state of the law, outermost first (cascade outer PID, PID, state feedback q)
INTEGRATOR_COLUMNS = ("law_outer.I", "law_I", "law_q")


def integrator_peak(controller: Mapping[str, np.ndarray]) -> float:
    """max |I| of the law's (outer) integrator: how far it wound up. NaN if the law has none."""
    for key in INTEGRATOR_COLUMNS:
        if key in controller:
            x = np.abs(np.asarray(controller[key], dtype=float))
            x = x[np.isfinite(x)]
            return float(x.max()) if x.size else math.nan
    return math.nan


def breakaway_force(plant: Mapping[str, np.ndarray], velocity: float) -> float:
    """The external force on the body when |v| first exceeds ``velocity`` after a rest (NaN if never)."""
    v, f = plant.get("v"), plant.get("f_ext")
    if v is None or f is None:
        return math.nan
    moving = np.nonzero(np.abs(np.nan_to_num(v)) > velocity)[0]
    return float(abs(f[moving[0]])) if moving.size else math.nan


def windup_area(controller: Mapping[str, np.ndarray], plant: Mapping[str, np.ndarray]) -> float:
    """How much the controller's unsaturated output wound up past what the actuator delivered:
    the integral of |v - u| dt, from the drive (command vs applied over the same period) or, for a
    law with its own actuator model (which never commands past its limit), from the law's v and u."""
    t = plant.get("t")
    if t is None or np.sum(np.isfinite(t)) < 2:
        return math.nan
    dt = float(np.nanmedian(np.diff(t)))
    areas = []
    if "command" in plant and "applied" in plant:
        areas.append(np.nansum(np.abs(plant["command"] - plant["applied"])) * dt)
    if "law_v" in controller and "law_u" in controller:
        areas.append(np.nansum(np.abs(controller["law_v"] - controller["law_u"])) * dt)
    return float(max(areas)) if areas else math.nan


def steady_figures(
    controller: Mapping[str, np.ndarray], plant: Mapping[str, np.ndarray], window: float
) -> tuple[float, float, float, float]:
    """(mean error r - x, RMS error, mean integrator, std of the integrator) over the last ``window`` fraction of
    the run, on the emulator's true position (not the noisy measurement): where the loop really sits
    once the transient is over, and where its integrator rests."""
    x, ref = plant.get("x"), controller.get("reference")
    if x is None or ref is None:
        return math.nan, math.nan, math.nan, math.nan
    n = min(len(x), len(ref))
    start = int(n * (1 - window))
    e = (ref[:n] - x[:n])[start:]
    e = e[np.isfinite(e)]
    mean_e = float(e.mean()) if e.size else math.nan
    rms_e = float(np.sqrt(np.mean(e * e))) if e.size else math.nan
    for key in INTEGRATOR_COLUMNS:
        if key in controller:
            i = np.asarray(controller[key], dtype=float)[start:n]
            i = i[np.isfinite(i)]
            if i.size:
                return mean_e, rms_e, float(i.mean()), float(i.std())
    return mean_e, rms_e, math.nan, math.nan


def _abs_max(a: np.ndarray | None) -> float:
    if a is None:
        return math.nan
    a = np.abs(a[np.isfinite(a)])
    return float(a.max()) if a.size else math.nan


def summarize(
    controller: Mapping[str, np.ndarray],
    plant: Mapping[str, np.ndarray],
    *,
    signal: str = "position",
    settle_band: float = 0.02,
    steady_window: float = 0.25,
    stuck_velocity: float = 1e-6,
    torque_limit: float = math.inf,
    resolution: float = 1e-6,
    reversal_window: float | None = None,
    breakaway_velocity: float = 1e-3,
) -> dict[str, float]:
    """The figures of one variant from the controller trace (what the bus carried) and the plant
    trace (the emulator's truth)."""
    rows = np.isfinite(controller["t"]) & np.isfinite(controller[signal])  # realtime overruns leave holes
    n = int(rows.sum())
    t = controller["t"][rows]
    ref = controller["reference"][rows]
    y = controller[signal][rows]
    # saturated: the drive limited the command, or the command sat at the limit (a controller with
    # its own actuator model never asks for more than the limit, but is just as saturated)
    applied = plant.get("applied", np.zeros(0))
    sat = np.where(
        np.isfinite(applied),
        (plant.get("saturated", np.zeros_like(applied)) > 0) | (np.abs(applied) >= torque_limit * (1 - 1e-9)),
        np.nan,
    )
    v_true = plant["v"][np.isfinite(plant["v"])] if "v" in plant else np.zeros(0)
    # the limit cycle of the controlled quantity, in the emulator's truth
    truth = plant.get("x" if signal == "position" else "v", np.zeros(0))
    pt = plant["t"] if "t" in plant else np.zeros(0)
    ok = np.isfinite(truth) & np.isfinite(pt)
    amp, period = (
        limit_cycle(pt[ok], truth[ok], steady_window, min_amplitude=2 * resolution)
        if ok.sum() > 4
        else (math.nan, math.nan)
    )
    rms, emax = tracking_errors(ref, y)
    steady_error, steady_rms, integrator_mean, integrator_std = steady_figures(controller, plant, steady_window)
    return {
        "cycles": n,
        "overshoot_pct": overshoot_percent(ref, y),
        "settling_s": settling_time(t, ref, y, settle_band),
        "iae": iae(t, ref, y),
        "saturated_frac": time_fraction(sat),
        "stuck_frac": float(np.mean(np.abs(v_true) < stuck_velocity)) if v_true.size else math.nan,
        "final_error": float(ref[-1] - y[-1]) if n else math.nan,
        "limit_cycle_amp": amp,
        "limit_cycle_period_s": period,
        "rms_error": rms,
        "max_error": emax,
        "reversal_error": reversal_error(t, ref, y, signal, reversal_window) if n else math.nan,
        "a_hat_final": last_finite(controller, "a_hat"),
        "integrator_peak": integrator_peak(controller),
        "windup_area": windup_area(controller, plant),
        "friction_peak": _abs_max(plant.get("friction")),
        "breakaway_force": breakaway_force(plant, breakaway_velocity),
        "x_max": _abs_max(plant.get("x")),
        "steady_error": steady_error,
        "steady_rms_error": steady_rms,
        "integrator_mean": integrator_mean,
        "integrator_std": integrator_std,
    }


#: every figure of :func:`summarize` with its table heading and display scale
METRICS: dict[str, tuple[str, float]] = {
    "overshoot_pct": ("overshoot %", 1.0),
    "settling_s": ("settling s", 1.0),
    "iae": ("IAE", 1.0),
    "rms_error": ("RMS error", 1.0),
    "max_error": ("max error", 1.0),
    "reversal_error": ("reversal error", 1.0),
    "final_error": ("final error", 1.0),
    "saturated_frac": ("saturated %", 100.0),
    "stuck_frac": ("at rest %", 100.0),
    "limit_cycle_amp": ("LC amp", 1.0),
    "limit_cycle_period_s": ("LC period s", 1.0),
    "a_hat_final": ("a_hat end", 1.0),
    "integrator_peak": ("|I| peak", 1.0),
    "windup_area": ("∫|v-u|dt", 1.0),
    "friction_peak": ("|F| peak", 1.0),
    "breakaway_force": ("break-away F", 1.0),
    "x_max": ("|x| max", 1.0),
    "cycles": ("cycles", 1.0),
    "steady_error": ("steady error", 1.0),
    "steady_rms_error": ("steady RMS error", 1.0),
    "integrator_mean": ("I steady", 1.0),
    "integrator_std": ("I std", 1.0),
}

STEP_COLUMNS = (
    "overshoot_pct",
    "settling_s",
    "iae",
    "final_error",
    "saturated_frac",
    "stuck_frac",
    "limit_cycle_amp",
    "limit_cycle_period_s",
)
TRACKING_COLUMNS = (
    "rms_error",
    "max_error",
    "reversal_error",
    "saturated_frac",
    "stuck_frac",
    "limit_cycle_amp",
    "limit_cycle_period_s",
)


def format_figure(x) -> str:
    """A figure as the comparison tables print it: "-" where there is none, 3 significant digits."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    if isinstance(x, int):
        return str(x)
    if abs(x) >= 100:
        return f"{x:.0f}"
    if abs(x) >= 1:
        return f"{x:.2f}"
    return f"{x:.3g}"
