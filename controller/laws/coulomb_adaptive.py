"""Adaptive Coulomb friction estimator (reference C.9, Friedland–Park type).

Model F = a sgn(v), m known. With u = u_PID + ahat sgn(v):
    ahat(k) = z(k) - k m |v(k)|,   z(k+1) = z(k) + h k u_PID(k) sgn(v(k))
gives e = a - ahat -> e(k+1) = (1 - k h) e(k) while sliding, without measuring acceleration (the z trick).
Inside the velocity deadband |v| <= v_eps, d|v|/dt is undefined: sgn = 0, no compensation, z frozen.
"""

from __future__ import annotations

from controller.laws.base import Measurement
from controller.laws.checks import check_number, sign
from controller.laws.composite import Compensator


class AdaptiveCoulomb(Compensator):
    name = "adaptive_coulomb"

    def __init__(self, dt: float, k: float, mass: float, v_eps: float = 0.0, a0: float = 0.0) -> None:
        super().__init__(dt)
        self.k = check_number("k", k, min=0.0, min_exclusive=True)
        if not self.k * dt < 1.0:
            raise ValueError(f"k: k*dt must be < 1 for a monotone decay (1 - k h)^n, dt = {dt!r}, got {k!r}")
        self.mass = check_number("mass", mass, min=0.0, min_exclusive=True)
        self.v_eps = check_number("v_eps", v_eps, min=0.0)
        self.a0 = check_number("a0", a0)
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
