"""Adaptive Coulomb friction estimator (Friedland & Park 1992; docs/theory.md §comp-adaptive).

Model F = a sgn(v), m known. With u = u_PID + ahat sgn(v):
    ahat(k) = z(k) - k m |v(k)|,   z(k+1) = z(k) + h k u_PID(k) sgn(v(k))
gives e = a - ahat -> e(k+1) = (1 - k h) e(k) while sliding, without measuring acceleration (the z trick).
Inside the velocity deadband |v| <= v_eps, d|v|/dt is undefined: sgn = 0, no compensation, z frozen.
"""

from __future__ import annotations

from typing import Annotated

from controller.laws.base import Measurement
from controller.laws.checks import sign
from controller.laws.composite import Compensator
from controller.laws.params import number, validated


class AdaptiveCoulomb(Compensator):
    name = "adaptive_coulomb"

    def __init__(
        self,
        dt: float,
        k: Annotated[float, number("1/s", "adaptation rate; k dt < 1", gt=0)],
        mass: Annotated[float, number("kg or kg m^2", "known mass (inertia)", gt=0)],
        v_eps: Annotated[float, number("m/s or rad/s", "velocity deadband: no compensation, z frozen", ge=0)] = 0.0,
        a0: Annotated[float, number("N or Nm", "prior estimate of the Coulomb level")] = 0.0,
    ) -> None:
        super().__init__(dt)
        p = validated(AdaptiveCoulomb, locals())
        self.k = p["k"]
        if not self.k * dt < 1.0:
            raise ValueError(f"k: k*dt must be < 1 for a monotone decay (1 - k h)^n, dt = {dt!r}, got {k!r}")
        self.mass, self.v_eps, self.a0 = p["mass"], p["v_eps"], p["a0"]
        self.reset()

    def reset(self) -> None:
        self.z = self.a0  # at v = 0, ahat = z: start from the prior estimate
        self.a_hat = self.a0
        self._u = 0.0

    def update(self, reference: float, meas: Measurement, u_base: float) -> float:
        v = meas.velocity
        s = sign(v, self.v_eps)
        self.a_hat = self.z - self.k * self.mass * abs(v)
        self._u = self.a_hat * s
        self.z += self.dt * self.k * u_base * s  # frozen (s = 0) inside the deadband
        return self._u

    def signals(self) -> dict[str, float]:
        return {"a_hat": self.a_hat, "z": self.z}
