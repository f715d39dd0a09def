"""The actuator output a law with anti-windup feeds back: what the drive applied, or a saturation model.

Anti-windup needs what the actuator really did with the previous output v (docs/theory.md,
§aw-actuator-output). Two sources, one choice for every law:

- ``"applied"``: the drive reports the torque it applied over the previous period and whether it
  limited (``Measurement.applied_torque``, ``Measurement.saturated``): the actuator output is measured;
- ``"model"``: the law's own saturation model u = sat(v, u_min, u_max): it is not.

Either way the law's own output is limited to [u_min, u_max]. Because the drive reports the applied
torque one sample late, a law finishes the state update of sample k-1 at sample k; with the model source
that is the same arithmetic as updating at the end of sample k-1.
"""

from __future__ import annotations

import math
from typing import Annotated

from controller.laws.base import Measurement
from controller.laws.checks import LIMIT, check_limits, sat
from controller.laws.params import choice

SOURCES = ("applied", "model")

#: the ``source`` parameter of every law with anti-windup
Source = Annotated[
    str, choice(SOURCES, "actuator output for anti-windup: the drive's applied torque or the law's saturation model")
]
#: the ``u_min`` / ``u_max`` parameters: the law's output limits (its saturation model)
Limit = Annotated[float, LIMIT]
APPLIED = "applied"
NO_LOWER, NO_UPPER = -math.inf, math.inf


class ActuatorOutput:
    """The law's output limit and the source of the actuator output its anti-windup reads."""

    __slots__ = ("source", "u_max", "u_min")

    def __init__(self, source: str, u_min: float, u_max: float, *, model_needed: bool = False) -> None:
        self.source = source
        self.u_min, self.u_max = check_limits(u_min, u_max)
        if model_needed and source == "model" and math.isinf(self.u_min) and math.isinf(self.u_max):
            raise ValueError(
                "u_min: source='model' needs a finite u_min or u_max (its saturation model), "
                f"got u_min={u_min!r}, u_max={u_max!r}"
            )

    def set_limits(self, u_min: float, u_max: float) -> None:
        """New output limits (and saturation model), effective from the next update."""
        self.u_min, self.u_max = check_limits(u_min, u_max)

    def limit(self, v: float) -> float:
        """The law's output: v clipped to its limits (v itself, bit for bit, inside them)."""
        return sat(v, self.u_min, self.u_max)

    def output(self, meas: Measurement, v: float, u_model: float) -> tuple[float, bool]:
        """(actuator output, limited?) of the previous sample, whose unlimited output was ``v`` and
        whose modelled output was ``u_model`` = limit(v); ``meas`` is the sample that reports it."""
        if self.source == "applied":
            # the drive's own flag: comparing its reported torque with v would see the wire's torque
            # quantisation as saturation on every sample
            return meas.applied_torque, meas.saturated
        return u_model, u_model != v
