"""Dahl model (1968/1976): rate-independent hysteresis without stiction.

    dF/dx = sigma (1 - (F/Fc) sgn v)^alpha,   i.e.  dF/dt = sigma (1 - (F/Fc) sgn v)^alpha v

With u = 1 - (F/Fc) sgn v the equation over a step with frozen sgn v is du/dx = -(sigma/Fc) u^alpha,
which has an exact solution; each step therefore depends only on the displacement dt*v, which makes
the discrete model exactly rate independent and keeps |F| <= Fc.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant_emulator.friction._params import check_fields, param, step_input_error
from plant_emulator.friction.base import BatchFrictionModel, FrictionModel


@dataclass(frozen=True, slots=True)
class DahlParams:
    sigma: float = param(1e5, "N/m", "rest stiffness dF/dx at F = 0", gt=0)
    Fc: float = param(1.0, "N", "Coulomb level (asymptotic sliding force)", gt=0)
    alpha: float = param(1.0, "-", "shape exponent (1 is the usual choice)", gt=0)

    def __post_init__(self) -> None:
        check_fields(self)


def dahl_update(F: float, dx: float, sigma: float, Fc: float, alpha: float) -> float:
    """Exact Dahl force after a displacement dx in one direction (scalar)."""
    if dx == 0.0:
        return F
    s = 1.0 if dx > 0 else -1.0
    beta = sigma * abs(dx) / Fc
    u0 = 1.0 - F * s / Fc
    if alpha == 1.0:
        u1 = u0 * math.exp(-beta)
    elif u0 <= 0.0:
        u1 = 0.0
    elif alpha > 1.0:
        u1 = (u0 ** (1.0 - alpha) + (alpha - 1.0) * beta) ** (1.0 / (1.0 - alpha))
    else:
        u1 = max(0.0, u0 ** (1.0 - alpha) - (1.0 - alpha) * beta) ** (1.0 / (1.0 - alpha))
    return s * Fc * (1.0 - u1)


class Dahl(FrictionModel):
    name = "dahl"
    Params = DahlParams

    def __init__(self, params: DahlParams | None = None) -> None:
        self.params = DahlParams() if params is None else params
        self.F = 0.0

    def reset(self, v0: float = 0.0) -> None:
        self.F = 0.0 if v0 == 0.0 else math.copysign(self.params.Fc, v0)

    def steady_state_force(self, v: float) -> float:
        return 0.0 if v == 0.0 else math.copysign(self.params.Fc, v)

    def step(self, v: float, f_ext: float, mass: float, dt: float) -> tuple[float, float]:
        if not (dt > 0.0 and mass > 0.0):
            raise step_input_error(mass, dt)
        p = self.params
        F = self.F
        if p.alpha == 1.0:  # inline fast path: F1 = Fss + (F - Fss) exp(-sigma |dx| / Fc)
            if v != 0.0:
                Fss = p.Fc if v > 0 else -p.Fc
                F = Fss + (F - Fss) * math.exp(-p.sigma * abs(v) * dt / p.Fc)
        else:
            F = dahl_update(F, v * dt, p.sigma, p.Fc, p.alpha)
        self.F = F
        return v + dt * (f_ext - F) / mass, F

    def state(self) -> dict[str, float]:
        return {"F": self.F, "z": self.F / self.params.sigma}


class BatchDahl(BatchFrictionModel):
    name = "dahl"

    def __init__(self, params: dict[str, np.ndarray], n: int) -> None:
        self.n = n
        self.sigma, self.Fc, self.alpha = params["sigma"], params["Fc"], params["alpha"]
        self.F = np.zeros(n)

    def reset(self, v0: np.ndarray | float = 0.0) -> None:
        self.F = np.sign(np.broadcast_to(np.asarray(v0, dtype=float), (self.n,))) * self.Fc

    def steady_state_force(self, v: np.ndarray) -> np.ndarray:
        return np.sign(np.asarray(v, dtype=float)) * self.Fc

    def step(
        self, v: np.ndarray, f_ext: np.ndarray, mass: np.ndarray | float, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        if not (dt > 0.0 and np.all(mass > 0.0)):
            raise step_input_error(mass, dt)
        v = np.asarray(v, dtype=float)
        s = np.sign(v)
        beta = self.sigma * np.abs(v) * dt / self.Fc
        u0 = np.clip(1.0 - self.F * s / self.Fc, 0.0, 2.0)
        one = self.alpha == 1.0
        e = np.where(one, 0.5, 1.0 - self.alpha)  # no mutate(0.5 -> 1.0): a placeholder, masked out (alpha == 1)
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            base = u0**e - e * beta
            general = np.where(u0 > 0.0, np.maximum(base, 0.0) ** (1.0 / e), 0.0)
            general = np.where(self.alpha > 1.0, np.where(u0 > 0.0, base ** (1.0 / e), 0.0), general)
        u1 = np.where(one, u0 * np.exp(-beta), general)
        F = np.where(s != 0.0, s * self.Fc * (1.0 - u1), self.F)
        self.F = F
        return v + dt * (f_ext - F) / mass, F

    def state(self) -> dict[str, np.ndarray]:
        return {"F": self.F, "z": self.F / self.sigma}
