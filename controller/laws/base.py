"""The interface every control law of the controller process implements.

A law sees only what the bus carries (a Measurement); it never reads the emulator's internals.
Pure math: no bus, no clock, no logging. Time advances by the fixed sample period ``dt``.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Annotated

from controller.laws.params import choice

FEEDBACK = ("position", "velocity")
POSITION = "position"
#: the ``feedback`` parameter of a law: which measured signal it controls
Feedback = Annotated[str, choice(FEEDBACK, "measured signal fed back: position or velocity")]


@dataclass(slots=True)  # not frozen: built every sample, and a frozen __init__ costs several times more
class Measurement:
    """One sample as the drive reports it, already converted to SI units.

    t              -- time of the sample [s] (cycle * dt)
    position       -- measured position (encoder-quantised) [m or rad]
    velocity       -- measured velocity [m/s or rad/s]
    applied_torque -- force/torque the drive actually applied over the previous period, after its own
                      limit (the lecture's "actuator output available" signal) [N or Nm]
    saturated      -- the drive limited the previous command
    """

    t: float
    position: float
    velocity: float
    applied_torque: float = 0.0
    saturated: bool = False


class ControlLaw(ABC):
    """A discrete controller: one call per sample, returns the force/torque command."""

    #: short name used in scenario files (``controller.law``)
    name: str = ""

    def __init__(self, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"dt: must be > 0, got {dt!r}")
        self.dt = dt

    @abstractmethod
    def reset(self) -> None:
        """Back to the initial state (integrators, filters, estimates)."""

    @abstractmethod
    def update(self, reference: float, meas: Measurement) -> float:
        """Compute the command for this sample (output first: minimal computational delay)."""

    def signals(self) -> dict[str, float]:
        """Internal signals to log this sample (integrator state, unsaturated output v, estimates)."""
        return {}

    def signal_values(self, names: tuple[str, ...]) -> tuple[float, ...]:
        """The values of these :meth:`signals` this sample, NaN for one not reported (the controller's
        per-sample row: a law that keeps its signals in a tuple returns it without a dict)."""
        signals = self.signals()
        return tuple([signals.get(name, math.nan) for name in names])
