"""The fit's own simulation of a mass with LuGre friction under a zero-order-held force (pure, math only).

    m dv/dt = u - F,  F = sigma0 z + sigma1 dz/dt + sigma2 v,  dz/dt = v - sigma0 |v| z / g(v),
    g(v) = Fc + (Fs - Fc) exp(-|v / vs|^delta)           (Canudas de Wit et al. 1995)

Stepped with the velocity frozen over a substep, where the z equation is linear and solved exactly
(stable for the stiff sliding contact), and symplectic Euler for the mass. Used to fit the pre-sliding
parameters to a measured response and to predict break-away forces of the fitted model.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class LuGreModel:
    m: float
    sigma0: float
    sigma1: float
    sigma2: float
    Fc: float
    Fs: float
    vs: float
    delta: float = 2.0


def simulate(
    model: LuGreModel,
    u: np.ndarray,
    dt: float,
    substeps: int,
    v0: float = 0.0,
    z0: float = 0.0,
    stop_speed: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Positions (relative to the start) and velocities at the len(u) + 1 sample instants.

    With ``stop_speed`` the simulation ends at the first sample with |v| > stop_speed (the rest is nan)."""
    m, s0, s1, s2 = model.m, model.sigma0, model.sigma1, model.sigma2
    Fc, dF, vs, d = model.Fc, model.Fs - model.Fc, model.vs, model.delta
    h = dt / substeps
    n = len(u)
    xs = np.full(n + 1, math.nan)
    vv = np.full(n + 1, math.nan)
    x, v, z = 0.0, v0, z0
    xs[0], vv[0] = x, v
    exp, expm1 = math.exp, math.expm1
    square = d == 2.0
    for k in range(n):
        f = float(u[k])
        for _ in range(substeps):
            speed = v if v >= 0.0 else -v
            r = speed / vs
            g = Fc + dF * exp(-(r * r if square else r**d))
            a = s0 * speed / g * h
            if a > 0.0:
                zss = g / s0 if v >= 0.0 else -g / s0
                z1 = z - (zss - z) * expm1(-a)
            else:
                z1 = z + h * v
            F = s0 * z1 + s1 * (z1 - z) / h + s2 * v
            z = z1
            v += h * (f - F) / m
            x += h * v
        xs[k + 1], vv[k + 1] = x, v
        if stop_speed is not None and abs(v) > stop_speed:
            break
    return xs, vv
