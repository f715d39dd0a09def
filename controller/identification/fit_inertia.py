"""Inertia, viscous and Coulomb friction from torque steps at speeds well above the Stribeck region.

Over a window of N periods in which the axis slides fast in one direction, the equation of motion
m dv/dt + sigma2 v + Fc sgn(v) = u integrates exactly to

    m (v_b - v_a) + sigma2 (x_b - x_a) + Fc sgn(v) N dt = sum(u) dt

(the Stribeck term has died out there; Armstrong-Hélouvry et al. 1994, Sec. 2.2). One row per window,
ordinary least squares for (m, sigma2, Fc). Positions and velocities enter as differences, so encoder
offsets do not matter and the noise of a differentiated velocity is avoided. Pure numpy.
"""

from __future__ import annotations

import numpy as np

from controller.identification.fit_data import Series
from controller.identification.fit_stats import FitResult, linear_fit

NAMES = ("m", "sigma2", "Fc")


def fit_inertia(data: Series, min_speed: float, window: int = 10) -> FitResult:
    """(m, sigma2, Fc) from all windows of ``window`` periods where |v| > min_speed with one sign."""
    fast = (np.abs(data.v) > min_speed) & np.isfinite(data.x)  # nan (a missed sample) is never fast
    sgn = np.sign(data.v)
    rows, rhs = [], []
    k, n = 0, len(data.u)
    while k + window <= n:
        seg = slice(k, k + window + 1)
        if fast[seg].all() and np.all(sgn[seg] == sgn[k]):
            rows.append([data.v[k + window] - data.v[k], data.x[k + window] - data.x[k], sgn[k] * window * data.dt])
            rhs.append(float(np.sum(data.u[k : k + window])) * data.dt)
            k += window
        else:
            k += 1
    if len(rows) < 6:
        raise ValueError(
            f"inertia: only {len(rows)} windows of {window} periods above {min_speed:g}; "
            "raise identify.step_torques or lower identify.step_speed"
        )
    A, b = np.array(rows), np.array(rhs)
    res = linear_fit(A, b, NAMES)
    res.extra["windows"] = len(rows)
    return res
