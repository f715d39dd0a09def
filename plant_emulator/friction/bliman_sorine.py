"""Bliman-Sorine models (1991-1995): rate-independent, written in the path variable s = int |v| dt.

    dX/ds = A X + B sgn v,   F = C X

First order:  A = -1/eps_f, B = f1/eps_f          (= Dahl with alpha = 1, Fc = f1, sigma = f1/eps_f).
Second order: a fast Dahl element (f1, length eta*eps_f) in parallel with a slow negative one
(-f2, length eps_f): F peaks near f1 after a short travel and settles to f1 - f2 ("Stribeck in space").
Both are linear in s, so each step uses the exact exponential over ds = |v| dt: rate independent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant_emulator.friction._params import check_fields, param, require, step_input_error
from plant_emulator.friction.base import FrictionModel


@dataclass(frozen=True, slots=True)
class BlimanSorine1Params:
    f1: float = param(1.0, "N", "sliding force level", gt=0)
    eps_f: float = param(1e-5, "m", "characteristic travel (rest stiffness f1/eps_f)", gt=0)

    def __post_init__(self) -> None:
        check_fields(self)


@dataclass(frozen=True, slots=True)
class BlimanSorine2Params:
    f1: float = param(1.5, "N", "level of the fast element (about the peak force)", gt=0)
    f2: float = param(0.5, "N", "level of the slow negative element; sliding force f1 - f2", ge=0)
    eps_f: float = param(1e-4, "m", "travel of the slow element", gt=0)
    eta: float = param(0.1, "-", "fast/slow travel ratio, 0 < eta < 1", gt=0)

    def __post_init__(self) -> None:
        check_fields(self)
        require(self, self.eta < 1.0, "eta", "must be < 1")
        require(self, self.f2 < self.f1, "f2", f"must be < f1 = {self.f1!r} (sliding force f1 - f2 > 0)")


class BlimanSorine1(FrictionModel):
    name = "bliman_sorine1"
    Params = BlimanSorine1Params

    def __init__(self, params: BlimanSorine1Params | None = None) -> None:
        self.params = BlimanSorine1Params() if params is None else params
        self.X = 0.0
        self.s = 0.0

    def reset(self, v0: float = 0.0) -> None:
        self.X = 0.0 if v0 == 0.0 else math.copysign(self.params.f1, v0)
        self.s = 0.0

    def steady_state_force(self, v: float) -> float:
        return 0.0 if v == 0.0 else math.copysign(self.params.f1, v)

    def step(self, v: float, f_ext: float, mass: float, dt: float) -> tuple[float, float]:
        if not (dt > 0.0 and mass > 0.0):
            raise step_input_error(mass, dt)
        if v != 0.0:
            ds = abs(v) * dt
            Xss = self.params.f1 if v > 0 else -self.params.f1
            self.X = Xss + (self.X - Xss) * math.exp(-ds / self.params.eps_f)
            self.s += ds
        return v + dt * (f_ext - self.X) / mass, self.X

    def state(self) -> dict[str, float]:
        return {"X": self.X, "s": self.s}


class BlimanSorine2(FrictionModel):
    name = "bliman_sorine2"
    Params = BlimanSorine2Params

    def __init__(self, params: BlimanSorine2Params | None = None) -> None:
        self.params = BlimanSorine2Params() if params is None else params
        self.X1 = self.X2 = self.s = 0.0

    def reset(self, v0: float = 0.0) -> None:
        p = self.params
        sg = 0.0 if v0 == 0.0 else math.copysign(1.0, v0)
        self.X1, self.X2, self.s = sg * p.f1, -sg * p.f2, 0.0

    def steady_state_force(self, v: float) -> float:
        p = self.params
        return 0.0 if v == 0.0 else math.copysign(p.f1 - p.f2, v)

    def step(self, v: float, f_ext: float, mass: float, dt: float) -> tuple[float, float]:
        if not (dt > 0.0 and mass > 0.0):
            raise step_input_error(mass, dt)
        p = self.params
        if v != 0.0:
            ds = abs(v) * dt
            sg = 1.0 if v > 0 else -1.0
            self.X1 = sg * p.f1 + (self.X1 - sg * p.f1) * math.exp(-ds / (p.eta * p.eps_f))
            self.X2 = -sg * p.f2 + (self.X2 + sg * p.f2) * math.exp(-ds / p.eps_f)
            self.s += ds
        F = self.X1 + self.X2
        return v + dt * (f_ext - F) / mass, F

    def state(self) -> dict[str, float]:
        return {"X1": self.X1, "X2": self.X2, "s": self.s}
