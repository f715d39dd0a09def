"""Least squares with confidence intervals from the residuals (pure numpy/scipy).

For residuals r(p) at the optimum with Jacobian J, n residuals and k parameters, the estimate of the noise
variance is s^2 = |r|^2 / (n - k) and the covariance of the parameters is s^2 (J^T J)^-1; the 95 %
half-width of parameter i is t(0.975, n - k) sqrt(C_ii) (Gauss-Newton linearisation, e.g. Ljung,
"System Identification", 2nd ed. 1999, Sec. 9.2).

Residuals of a deterministic rig are not white (quantisation, discretisation, model error follow the
signal), which makes the textbook interval optimistic. With ``correlated=True`` (the default of the fits)
the residuals are treated as AR(1) with their lag-one autocorrelation rho: the variance grows by
(1 + rho) / (1 - rho) and the degrees of freedom shrink to n (1 - rho) / (1 + rho) (the effective sample
size of an AR(1) series, e.g. Box, Jenkins & Reinsel, "Time Series Analysis", 1994). Even so the
intervals say how well the data pin a parameter down in the fitted model, not how far that model is from
the axis.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Estimate:
    value: float
    ci95: float  #: half-width of the 95 % interval (nan when it could not be computed)
    unit: str = ""
    source: str = ""  #: which experiment and fit gave it

    @property
    def interval(self) -> tuple[float, float]:
        return (self.value - self.ci95, self.value + self.ci95)

    def as_dict(self) -> dict:
        lo, hi = self.interval
        return {
            "value": self.value,
            "ci95": [lo, hi],
            "half_width": self.ci95,
            "unit": self.unit,
            "source": self.source,
        }


@dataclass
class FitResult:
    names: tuple[str, ...]
    values: np.ndarray
    half_widths: np.ndarray
    rms: float  #: RMS of the residuals
    n: int  #: number of residuals
    extra: dict = field(default_factory=dict)

    def estimate(self, name: str, unit: str = "", source: str = "") -> Estimate:
        i = self.names.index(name)
        return Estimate(float(self.values[i]), float(self.half_widths[i]), unit, source)


def lag_one_correlation(r: np.ndarray) -> float:
    """Lag-one autocorrelation of the residuals, clipped to [0, 0.999] (negative: treated as white)."""
    r = np.asarray(r, dtype=float) - float(np.mean(r))
    denom = float(r @ r)
    if len(r) < 3 or denom == 0.0:
        return 0.0
    return float(np.clip((r[:-1] @ r[1:]) / denom, 0.0, 0.999))


def half_widths(jac: np.ndarray, residuals: np.ndarray, level: float = 0.95, correlated: bool = False) -> np.ndarray:
    """95 % half-widths sqrt(diag(s^2 (J^T J)^-1)) * t(0.975, n - k); nan where J^T J is singular.
    ``correlated``: the AR(1) correction of the module docstring."""
    from scipy import stats

    n, k = jac.shape
    inflation, n_eff = 1.0, float(n)
    if correlated:
        rho = lag_one_correlation(residuals)
        inflation, n_eff = (1 + rho) / (1 - rho), n * (1 - rho) / (1 + rho)
    dof = n_eff - k
    if dof <= 0:
        return np.full(k, math.nan)
    s2 = float(residuals @ residuals) / (n - k) * inflation
    try:
        cov = np.linalg.inv(jac.T @ jac) * s2
    except np.linalg.LinAlgError:
        return np.full(k, math.nan)
    diag = np.diag(cov)
    t = float(stats.t.ppf(0.5 + level / 2, dof))
    return np.where(diag >= 0, t * np.sqrt(np.abs(diag)), math.nan)


def linear_fit(A: np.ndarray, b: np.ndarray, names: tuple[str, ...], correlated: bool = True) -> FitResult:
    """Ordinary least squares A p = b with intervals."""
    p, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = A @ p - b
    return FitResult(names, p, half_widths(A, r, correlated=correlated), float(np.sqrt(np.mean(r * r))), len(b))


def nonlinear_fit(
    fun, p0: np.ndarray, names: tuple[str, ...], bounds=(-np.inf, np.inf), correlated: bool = True, **kw
) -> FitResult:
    """``scipy.optimize.least_squares`` on fun(p) -> residuals, with intervals from its Jacobian."""
    from scipy.optimize import least_squares

    sol = least_squares(fun, p0, bounds=bounds, x_scale="jac", **kw)
    r = sol.fun
    res = FitResult(
        names, sol.x, half_widths(sol.jac, r, correlated=correlated), float(np.sqrt(np.mean(r * r))), len(r)
    )
    res.extra["cost"] = float(sol.cost)
    res.extra["status"] = int(sol.status)
    return res
