"""Dither (docs/theory.md §comp-dither): a high-frequency additive signal that smooths Coulomb friction on average.

Choose the frequency well above the loop bandwidth but within the actuator bandwidth, and the amplitude
large enough to break stiction (about Fs - Fc at u).
"""

from __future__ import annotations

import math
from typing import Annotated

from controller.laws.base import Measurement
from controller.laws.composite import Compensator
from controller.laws.params import choice, number, validated

WAVEFORMS = ("sine", "square")


class Dither(Compensator):
    """u_d = A sin(2 pi f t + phase) or its square-wave counterpart (+A in the first half period)."""

    name = "dither"

    def __init__(
        self,
        dt: float,
        amplitude: Annotated[float, number("N or Nm", "amplitude A", ge=0)],
        frequency: Annotated[float, number("Hz", "frequency f, at most the Nyquist frequency", gt=0)],
        waveform: Annotated[str, choice(WAVEFORMS, "sine or square wave")] = "sine",
        phase: Annotated[float, number("rad", "phase at t = 0")] = 0.0,
    ) -> None:
        super().__init__(dt)
        p = validated(Dither, locals())
        self.amplitude, self.frequency, self.waveform, self.phase = (
            p[k] for k in ("amplitude", "frequency", "waveform", "phase")
        )
        if self.frequency * dt > 0.5:
            raise ValueError(
                f"frequency: must be <= the Nyquist frequency 1/(2 dt) = {0.5 / dt:g} Hz, got {frequency!r}"
            )
        self.reset()

    def reset(self) -> None:
        self._u = 0.0

    def update(self, reference: float, meas: Measurement, u_base: float) -> float:
        angle = 2.0 * math.pi * self.frequency * meas.t + self.phase
        if self.waveform == "sine":
            self._u = self.amplitude * math.sin(angle)
        else:
            self._u = self.amplitude if (angle / (2.0 * math.pi)) % 1.0 < 0.5 else -self.amplitude
        return self._u
