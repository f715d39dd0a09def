"""Model-based Coulomb friction feed-forward: u_f = Fc sgn(w), w the measured velocity, the reference
velocity (backward difference of a position reference) or the reference itself (velocity loops).

The deadband keeps the compensation off around zero velocity, where sgn(v) of a noisy measurement
would chatter by +-Fc.
"""

from __future__ import annotations

from typing import Annotated

from controller.laws.base import Measurement
from controller.laws.checks import sign
from controller.laws.composite import Compensator
from controller.laws.params import choice, number, validated

SIGN_OF = ("velocity", "reference_velocity", "reference")


class CoulombFeedforward(Compensator):
    name = "coulomb"

    def __init__(
        self,
        dt: float,
        Fc: Annotated[float, number("N or Nm", "Coulomb level to compensate", ge=0)],
        sign_of: Annotated[
            str, choice(SIGN_OF, "whose sign: measured velocity, reference velocity, or the reference itself")
        ] = "velocity",
        deadband: Annotated[float, number("m/s or rad/s", "no compensation while |w| <= deadband", ge=0)] = 0.0,
    ) -> None:
        super().__init__(dt)
        p = validated(CoulombFeedforward, locals())
        self.Fc, self.sign_of, self.deadband = p["Fc"], p["sign_of"], p["deadband"]
        self.reset()

    def reset(self) -> None:
        self._r_old: float | None = None
        self._w = 0.0
        self._u = 0.0

    def update(self, reference: float, meas: Measurement, u_base: float) -> float:
        if self.sign_of == "velocity":
            w = meas.velocity
        elif self.sign_of == "reference":
            w = reference
        else:
            w = 0.0 if self._r_old is None else (reference - self._r_old) / self.dt
            self._r_old = reference
        self._w = w
        self._u = self.Fc * sign(w, self.deadband)
        return self._u

    def signals(self) -> dict[str, float]:
        return {"w": self._w}
