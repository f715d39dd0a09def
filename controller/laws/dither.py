"""Dither (reference C.8): a high-frequency additive signal that smooths Coulomb friction on average.

Choose the frequency well above the loop bandwidth but within the actuator bandwidth, and the amplitude
large enough to break stiction (about Fs - Fc at u).
"""

from __future__ import annotations

import math

from controller.laws.base import Measurement
from controller.laws.checks import check_choice, check_number
from controller.laws.composite import Compensator

WAVEFORMS = ("sine", "square")


class Dither(Compensator):
    """u_d = A sin(2 pi f t + phase) or its square-wave counterpart (+A in the first half period)."""

    name = "dither"

    def __init__(self, dt: float, amplitude: float, frequency: float, waveform: str = "sine",
                 phase: float = 0.0) -> None:
        super().__init__(dt)
        self.amplitude = check_number("amplitude", amplitude, min=0.0)
        self.frequency = check_number("frequency", frequency, min=0.0, min_exclusive=True)
        self.waveform = check_choice("waveform", waveform, WAVEFORMS)
        self.phase = check_number("phase", phase)
        if self.frequency * dt > 0.5:
            raise ValueError(f"frequency: must be <= the Nyquist frequency 1/(2 dt) = {0.5 / dt:g} Hz, "
                             f"got {frequency!r}")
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
