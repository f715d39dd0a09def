"""Inertia, viscous and Coulomb friction from torque steps at speeds well above the Stribeck region.

Over a window of N periods in which the axis slides fast in one direction, the equation of motion
m dv/dt + sigma2 v + Fc sgn(v) = u integrates exactly to

    m (v_b - v_a) + sigma2 (x_b - x_a) + Fc sgn(v) N dt = sum(u) dt

(the Stribeck term has died out there; Armstrong-Hélouvry et al. 1994, Sec. 2.2). One row per window,
ordinary least squares for (m, sigma2, Fc). Positions and velocities enter as differences, so encoder
offsets do not matter and the noise of a differentiated velocity is avoided.

A window near a reversal of the torque is left out (one that spans it, or lies within ``REVERSAL_MARGIN``
periods of it): its impulse sum(u) dt depends on when within its period the reversal took effect. That
is exact in lockstep, but in realtime a command lands somewhere in the drive's period and the sample
that reports it may trail (canhil, ODrive, CiA 402) or lead (MIT) the torque that acted by up to a
period, jittered: an impulse error of up to 2 U dt, as large as a short window's whole momentum change
(at 100 Hz on a loaded host, m came out 5 to 16 % low, sigma2 several times too large). At constant
torque the timing does not matter. Pure numpy.
"""

from __future__ import annotations

import numpy as np

from controller.identification.fit_data import Series
from controller.identification.fit_stats import FitResult, linear_fit

NAMES = ("m", "sigma2", "Fc")
#: periods on either side of a torque reversal whose windows are left out: the reported torque may be a
#: period off the acting one in realtime, and one more for the jitter
REVERSAL_MARGIN = 2


def fit_inertia(data: Series, min_speed: float, window: int = 10) -> FitResult:
    """(m, sigma2, Fc) from all windows of ``window`` periods where |v| > min_speed with one sign and the
    torque keeps its sign (over the window and REVERSAL_MARGIN periods on either side)."""
    fast = (np.abs(data.v) > min_speed) & np.isfinite(data.x)  # nan (a missed sample) is never fast
    sgn = np.sign(data.v)
    sgn_u = np.sign(data.u)
    rows, rhs = [], []
    k, n = 0, len(data.u)
    while k + window <= n:
        seg = slice(k, k + window + 1)
        torque = sgn_u[max(0, k - REVERSAL_MARGIN) : k + window + REVERSAL_MARGIN]
        if fast[seg].all() and np.all(sgn[seg] == sgn[k]) and np.all(torque == torque[-1]):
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
