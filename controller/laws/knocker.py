"""The Knocker (Hägglund 2002; docs/theory.md §comp-knocker): Coulomb compensation plus square-wave dither.

A pulse of amplitude a and width tau starts every hk seconds. Its sign is the sign of the change of the
controller output u_c since the previous pulse start (the sign of du_c/dt over one period), latched for
the whole pulse, so each pulse is a full rectangle and the mean offset is a tau/hk sgn(du_c/dt).
Changes within +-deadband count as no change (no pulse), so a constant u_c gives no pulses.
tau and hk are rounded to whole samples.
"""

from __future__ import annotations

from typing import Annotated

from controller.laws.base import Measurement
from controller.laws.checks import sign
from controller.laws.composite import Compensator
from controller.laws.params import number, validated


class Knocker(Compensator):
    name = "knocker"

    def __init__(
        self,
        dt: float,
        a: Annotated[float, number("N or Nm", "pulse amplitude", ge=0)],
        tau: Annotated[float, number("s", "pulse width (whole samples, shorter than hk)", gt=0)],
        hk: Annotated[float, number("s", "pulse period (whole samples)", gt=0)],
        deadband: Annotated[float, number("N or Nm", "changes of u_c within +-deadband give no pulse", ge=0)] = 0.0,
    ) -> None:
        super().__init__(dt)
        p = validated(Knocker, locals())
        self.a, self.deadband = p["a"], p["deadband"]
        self.tau_n = round(tau / dt)
        self.hk_n = round(hk / dt)
        if self.tau_n < 1:
            raise ValueError(f"tau: must be at least one sample dt = {dt!r}, got {tau!r}")
        if self.tau_n >= self.hk_n:
            raise ValueError(f"tau: must be shorter than hk = {hk!r} (in whole samples), got {tau!r}")
        self.reset()

    @property
    def tau(self) -> float:
        return self.tau_n * self.dt

    @property
    def hk(self) -> float:
        return self.hk_n * self.dt

    def reset(self) -> None:
        self._n = 0
        self._uc_at_pulse: float | None = None
        self._sign = 0.0
        self._u = 0.0

    def update(self, reference: float, meas: Measurement, u_base: float) -> float:
        phase = self._n % self.hk_n
        if phase == 0:
            previous = self._uc_at_pulse
            self._sign = 0.0 if previous is None else sign(u_base - previous, self.deadband)
            self._uc_at_pulse = u_base
        self._u = self.a * self._sign if phase < self.tau_n else 0.0
        self._n += 1
        return self._u

    def signals(self) -> dict[str, float]:
        return {"sign": self._sign}
