"""Break-away force against the force rate: measured, and predicted by the fitted model (a check).

A ramp u = r t from rest breaks the contact away when the velocity first exceeds a threshold; with a
dynamic friction model the force at that moment depends on the rate (Canudas de Wit et al. 1995,
Sec. III.C and Fig. 4; Olsson et al. 1998, Sec. 3). The same detection is applied to the measured ramps
and to the fitted LuGre model driven by the same ideal ramps from rest, and the two are compared.
"""

from __future__ import annotations

import math

import numpy as np

from controller.identification.fit_data import Series
from controller.identification.lugre_sim import LuGreModel, simulate


def measured_breakaway(data: Series, ramps, threshold: float) -> list[float]:
    """The force applied over the period before |v| first exceeded ``threshold``, for each ramp (nan: none)."""
    out = []
    for r in ramps:
        a, b = data.index(r.start), min(data.index(r.end) + 2, len(data.u))
        above = np.nonzero(np.abs(data.v[a + 1 : b + 1]) > threshold)[0]
        out.append(float(data.u[a + above[0]]) if len(above) else math.nan)
    return out


def predicted_breakaway(
    model: LuGreModel, rate: float, dt: float, limit: float, threshold: float, substeps: int
) -> float:
    """The same detection on the model under u_k = rate k dt (zero-order hold) from rest, z = 0."""
    n = int(limit / abs(rate) / dt) + 1
    u = rate * dt * np.arange(n)
    _, v = simulate(model, u, dt, substeps, stop_speed=threshold)
    above = np.nonzero(np.abs(v[1:]) > threshold)[0]
    return float(u[above[0]]) if len(above) else math.nan
