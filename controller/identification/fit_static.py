"""The static friction map from a velocity staircase (pure numpy/scipy).

At a constant velocity the force the drive applies equals the friction force, so each plateau of the
staircase gives one point (v, F_ss(v)) of the Stribeck curve. The map fitted is the one of the LuGre
model's steady state (Canudas de Wit et al. 1995, eq. (5); exponent delta as in Olsson et al. 1998):

    F_ss(v) = sgn(v) [Fc + (Fs - Fc) exp(-|v / vs|^delta)] + sigma2 v

by least squares over both directions. A Lorentzian (Armstrong-Hélouvry 1991) or Tustin curve is not
assumed; the free exponent lets the exponential form follow either closely over the measured speeds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.identification.fit_data import Series
from controller.identification.fit_stats import FitResult, linear_fit, nonlinear_fit
from controller.identification.resolution import Quanta, slope, slope_is_finer

NAMES = ("Fc", "Fs", "vs", "delta", "sigma2")


def stribeck(v: np.ndarray, Fc: float, Fs: float, vs: float, delta: float, sigma2: float) -> np.ndarray:
    v = np.asarray(v, dtype=float)
    return np.sign(v) * (Fc + (Fs - Fc) * np.exp(-(np.abs(v / vs) ** delta))) + sigma2 * v


@dataclass
class PlateauPoints:
    """One point per plateau with samples: mean velocity, friction force, the force's spread, the target
    speed and the spread of the reported velocity."""

    v: np.ndarray
    F: np.ndarray
    sd: np.ndarray
    target: np.ndarray
    v_sd: np.ndarray

    def held(self, share: float = 0.5) -> np.ndarray:
        """Plateaus the velocity loop held: mean speed within ``share`` of the target and its spread below
        ``share`` of it. One that was not (the axis stuck, or slipped in a stick-slip cycle: a loop gain
        below the falling slope of the Stribeck curve there) is no point of the steady-state map."""
        scale = share * np.abs(self.target)
        return (np.abs(self.v - self.target) <= scale) & (self.v_sd <= scale)


def plateau_points(
    data: Series, plateaus, window: float = 0.4, quanta: Quanta | None = None, mass: float | None = None
) -> PlateauPoints:
    """(mean velocity, friction force, standard deviation of the force, target speed) over the last
    ``window`` of each plateau (the loop and the contact have settled by then). With ``quanta`` whose
    position slope over the window is finer than the reported velocity (a coarse velocity field, MIT's 12
    bits), the velocity is the least-squares slope of the positions over the window instead of the mean.

    With ``mass``, the force is corrected for what the axis still accelerates over the window: the mean
    friction is mean(u) - m a (momentum balance over the window), a the least-squares slope of the
    reported velocities (a line through many samples: robust to a coarse velocity quantum, and unlike the
    positions unmoved by realtime's jitter of when a sample was taken, about v dt). A settled plateau
    has a = 0; one the loop has not quite settled (in realtime, where a delay-tolerant loop trails the
    reference into the plateau) would otherwise report m a as friction: 2 to 4 % at the fastest plateau
    at 100 Hz."""
    vs, fs, sd, target, v_sd = [], [], [], [], []
    for p in plateaus:
        a = data.index(p.end - window * (p.end - p.start))
        b = data.index(p.end)
        if b - a < 2 or b > len(data.u):
            raise ValueError(
                f"staircase: the plateau at {p.speed:g} ({p.start:g}..{p.end:g} s) is not in the "
                f"trace of {len(data.u)} periods"
            )
        if not np.isfinite(data.v[a:b]).any():
            continue  # realtime: every sample of the window came late; left out like any missing sample
        if quanta is not None and slope_is_finer(quanta, (b - a) * data.dt):
            vs.append(slope(data.x[a : b + 1], data.dt))
        else:
            vs.append(float(np.nanmean(data.v[a:b])))
        force = float(np.mean(data.u[a:b]))
        if mass is not None:
            force -= mass * slope(data.v[a : b + 1], data.dt)
        fs.append(force)
        sd.append(float(np.std(data.u[a:b])))
        target.append(p.speed)
        v_sd.append(float(np.nanstd(data.v[a:b])))
    return PlateauPoints(*(np.array(c) for c in (vs, fs, sd, target, v_sd)))


def plateau_means(
    data: Series, plateaus, window: float = 0.4, quanta: Quanta | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(mean velocity, mean applied force, standard deviation of the force) of each plateau with samples
    (see :func:`plateau_points`, without the acceleration correction)."""
    pts = plateau_points(data, plateaus, window, quanta)
    return pts.v, pts.F, pts.sd


def _initial(v: np.ndarray, F: np.ndarray) -> list[np.ndarray]:
    speed, mag = np.abs(v), np.abs(F)
    order = np.argsort(speed)
    fast = order[-max(3, len(order) // 4) :]
    sigma2, Fc = np.polyfit(speed[fast], mag[fast], 1)
    sigma2, Fc = max(float(sigma2), 0.0), max(float(Fc), 1e-9)
    Fs = max(float(mag.max()), Fc * 1.001)
    excess = mag - (Fc + sigma2 * speed)
    below = speed[excess < (Fs - Fc) / np.e]
    vs = float(below.min()) if len(below) else float(np.median(speed))
    return [np.array([Fc, Fs, vs, d, sigma2]) for d in (2.0, 1.0, 0.7)]


def fit_static_map(v: np.ndarray, F: np.ndarray) -> FitResult:
    """Least squares for (Fc, Fs, vs, delta, sigma2) from plateau points of both signs."""
    v, F = np.asarray(v, dtype=float), np.asarray(F, dtype=float)
    if len(v) < 6:
        raise ValueError(f"static map: need at least 6 plateaus, got {len(v)}")

    def residuals(p: np.ndarray) -> np.ndarray:
        return stribeck(v, *p) - F

    lower = [0.0, 0.0, 1e-12, 0.2, 0.0]
    upper = [np.inf, np.inf, np.inf, 10.0, np.inf]
    best = None
    for p0 in _initial(v, F):
        p0 = np.clip(p0, np.array(lower) + 1e-15, upper)
        res = nonlinear_fit(residuals, p0, NAMES, bounds=(lower, upper))
        if best is None or res.extra["cost"] < best.extra["cost"]:
            best = res
    assert best is not None
    best.extra["v"], best.extra["F"] = v, F
    return best


def fit_coulomb_viscous(v: np.ndarray, F: np.ndarray) -> FitResult:
    """Least squares for (Fc, sigma2) of F = sgn(v) Fc + sigma2 v: the static map where the plateaus
    lie above the Stribeck region (its Fs, vs, delta are not identifiable from them)."""
    v, F = np.asarray(v, dtype=float), np.asarray(F, dtype=float)
    if len(v) < 3:
        raise ValueError(f"static map: need at least 3 plateaus, got {len(v)}")
    res = linear_fit(np.column_stack([np.sign(v), v]), F, ("Fc", "sigma2"))
    res.extra["v"], res.extra["F"] = v, F
    return res
