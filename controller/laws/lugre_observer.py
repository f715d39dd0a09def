"""LuGre friction observer (Canudas de Wit et al. 1995, Sec. V.B; docs/theory.md §comp-lugre-observer):

    zhat' = v - sigma0 |v| zhat / g(v) - k e,   Fhat = sigma0 zhat + sigma1 zhat' + sigma2 v,
    g(v) = Fc + (Fs - Fc) exp(-(v/vs)^2),       e = y - r (position error)

It uses only the measured velocity and position and its own model; it never reads the plant's z
(the auralius/LuGre PR #3 bug). zhat is stiff (rate sigma0 |v|/g up to 1e4 1/s), so it is advanced with
the exact solution for v and e held over the step (the exponential integrator of docs/theory.md §lugre-step), and
zhat' in Fhat is the mean rate over that step, which stays bounded where the instantaneous rate jumps.
"""

from __future__ import annotations

import math
from typing import Annotated

from controller.laws.base import Measurement
from controller.laws.composite import Compensator
from controller.laws.params import number, schema, validated


class LuGreObserver(Compensator):
    name = "lugre_observer"

    # defaults: Table I of Canudas de Wit et al. (1995), docs/theory.md §lugre
    def __init__(
        self,
        dt: float,
        sigma0: Annotated[float, number("N/m", "bristle stiffness of the model", gt=0)] = 1e5,
        sigma1: Annotated[float, number("N s/m", "bristle damping of the model", ge=0)] = math.sqrt(1e5),
        sigma2: Annotated[float, number("N s/m", "viscous coefficient of the model", ge=0)] = 0.4,
        Fc: Annotated[float, number("N", "Coulomb level of the model", gt=0)] = 1.0,
        Fs: Annotated[float, number("N", "static level of the model, >= Fc", ge=0)] = 1.5,
        vs: Annotated[float, number("m/s", "Stribeck velocity of the model", gt=0)] = 1e-3,
        k: Annotated[float, number("1/s", "observer gain on the position error", ge=0)] = 0.0,
    ) -> None:
        super().__init__(dt)
        p = validated(LuGreObserver, locals())
        self.sigma0, self.sigma1, self.sigma2 = p["sigma0"], p["sigma1"], p["sigma2"]
        self.Fc, self.Fs, self.vs, self.k = p["Fc"], p["Fs"], p["vs"], p["k"]
        if self.Fs < self.Fc:
            raise ValueError(f"Fs: must be >= Fc = {Fc!r}, got {Fs!r}")
        self.reset()

    def g(self, v: float) -> float:
        return self.Fc + (self.Fs - self.Fc) * math.exp(-((v / self.vs) ** 2))

    def reset(self) -> None:
        self.z_hat = 0.0
        self.z_rate = 0.0
        self.F_hat = 0.0

    def update(self, reference: float, meas: Measurement, u_base: float) -> float:
        v, e = meas.velocity, meas.position - reference
        rate = self.sigma0 * abs(v) / self.g(v)  # decay rate of zhat
        drive = v - self.k * e
        z = self.z_hat
        if rate * self.dt > 1e-12:
            z_ss = drive / rate
            z_next = z_ss + (z - z_ss) * math.exp(-rate * self.dt)
        else:
            z_next = z + self.dt * drive
        self.z_rate = (z_next - z) / self.dt
        self.F_hat = self.sigma0 * z + self.sigma1 * self.z_rate + self.sigma2 * v
        self.z_hat = z_next
        return self.F_hat

    def signals(self) -> dict[str, float]:
        return {"z_hat": self.z_hat, "z_rate": self.z_rate, "F_hat": self.F_hat}


#: the observer's default model: Table I of the 1995 paper (read from the signature, stated there once)
STANDARD = {e.name: e.default for e in schema(LuGreObserver) if e.name != "k"}
