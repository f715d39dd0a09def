"""Composition of a base law with additive compensators:  u = base(r, meas) + sum_i comp_i.

A compensator sees the reference, the measurement and the base law's command (the adaptive Coulomb
estimator needs u_PID, the Knocker needs u_c). The base law's anti-windup must see only its own share of
what the drive applied, so the previous compensation is subtracted from ``applied_torque`` before the
base law reads it: with tracking on the applied torque, the base output then tracks
(drive limit - compensation), i.e. the saturation of the *total* command.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence

from controller.laws.base import ControlLaw, Measurement


class Compensator(ABC):
    """An additive signal (friction compensation, dither ...) with its own state."""

    #: short name used in scenario files and as the prefix of its logged signals
    name: str = ""

    def __init__(self, dt: float) -> None:
        if not dt > 0:
            raise ValueError(f"dt: must be > 0, got {dt!r}")
        self.dt = dt

    @abstractmethod
    def reset(self) -> None: ...

    @abstractmethod
    def update(self, reference: float, meas: Measurement, u_base: float) -> float:
        """The additive command for this sample."""

    def signals(self) -> dict[str, float]:
        return {}


class CompensatedLaw(ControlLaw):
    """A base law plus a list of compensators; ``signals()`` merges all, prefixed by compensator name."""

    def __init__(self, base: ControlLaw, compensators: Sequence[Compensator]) -> None:
        super().__init__(base.dt)
        for comp in compensators:
            if comp.dt != base.dt:
                raise ValueError(f"{comp.name}.dt: must equal the base law's dt = {base.dt!r}, got {comp.dt!r}")
        self.base = base
        self.compensators = list(compensators)
        self.name = base.name
        self.reset()

    def reset(self) -> None:
        self.base.reset()
        for comp in self.compensators:
            comp.reset()
        self._u_comp_prev = 0.0
        self._sig = self._collect([0.0] * len(self.compensators), 0.0)

    def update(self, reference: float, meas: Measurement) -> float:
        base_meas = Measurement(
            meas.t, meas.position, meas.velocity, meas.applied_torque - self._u_comp_prev, meas.saturated
        )
        u_base = self.base.update(reference, base_meas)
        parts = [comp.update(reference, meas, u_base) for comp in self.compensators]
        u_comp = sum(parts)
        self._u_comp_prev = u_comp
        self._sig = self._collect(parts, u_base)
        return u_base + u_comp

    def _collect(self, parts: list[float], u_base: float) -> dict[str, float]:
        sig = dict(self.base.signals())
        for comp, part in zip(self.compensators, parts, strict=True):
            sig[f"{comp.name}.u"] = part
            for key, value in comp.signals().items():
                sig[f"{comp.name}.{key}"] = value
        sig["u_base"] = u_base
        sig["u_comp"] = sum(parts)
        return sig

    def signals(self) -> dict[str, float]:
        return dict(self._sig)
