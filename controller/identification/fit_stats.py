"""Least squares with confidence intervals from the residuals (pure numpy/scipy).

For residuals r(p) at the optimum with Jacobian J, n residuals and k parameters, the estimate of the noise
variance is s^2 = |r|^2 / (n - k) and the covariance of the parameters is s^2 (J^T J)^-1; the 95 %
half-width of parameter i is t(0.975, n - k) sqrt(C_ii) (Gauss-Newton linearisation, e.g. Ljung,
"System Identification", 2nd ed. 1999, Sec. 9.2). Residuals that are correlated (quantisation, model
error) make these intervals optimistic: they say how well the data pin a parameter down in the model,
not how far the model is from the axis.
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


def half_widths(jac: np.ndarray, residuals: np.ndarray, level: float = 0.95) -> np.ndarray:
    """95 % half-widths sqrt(diag(s^2 (J^T J)^-1)) * t(0.975, n - k); nan where J^T J is singular."""
    from scipy import stats

    n, k = jac.shape
    dof = n - k
    if dof <= 0:
        return np.full(k, math.nan)
    s2 = float(residuals @ residuals) / dof
    try:
        cov = np.linalg.inv(jac.T @ jac) * s2
    except np.linalg.LinAlgError:
        return np.full(k, math.nan)
    diag = np.diag(cov)
    t = float(stats.t.ppf(0.5 + level / 2, dof))
    return np.where(diag >= 0, t * np.sqrt(np.abs(diag)), math.nan)


def linear_fit(A: np.ndarray, b: np.ndarray, names: tuple[str, ...]) -> FitResult:
    """Ordinary least squares A p = b with intervals."""
    p, *_ = np.linalg.lstsq(A, b, rcond=None)
    r = A @ p - b
    return FitResult(names, p, half_widths(A, r), float(np.sqrt(np.mean(r * r))), len(b))


def nonlinear_fit(fun, p0: np.ndarray, names: tuple[str, ...], bounds=(-np.inf, np.inf), **kw) -> FitResult:
    """``scipy.optimize.least_squares`` on fun(p) -> residuals, with intervals from its Jacobian."""
    from scipy.optimize import least_squares

    sol = least_squares(fun, p0, bounds=bounds, x_scale="jac", **kw)
    r = sol.fun
    res = FitResult(names, sol.x, half_widths(sol.jac, r), float(np.sqrt(np.mean(r * r))), len(r))
    res.extra["cost"] = float(sol.cost)
    res.extra["status"] = int(sol.status)
    return res
