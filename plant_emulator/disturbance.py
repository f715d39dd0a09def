"""Disturbances acting on the emulated axis: load torque, and friction whose level drifts slowly.

Load torque: a sum of terms, each a step, a ramp or a sinusoid, added to the external force on the
body at every physics substep (like the constant ``load_force``, but a function of time).

Friction level: a factor s(t) multiplying the model's Coulomb and static levels (Fc and Fs; their
ratio, the Stribeck shape and the stiffnesses stay), either a function of time (ramp, sinusoid) or
of a first-order thermal model heated by the power the contact dissipates:

    C dT/dt = P - (T - T_amb) / R_th,   P = mean |F v| over the control period,
    s = max(s_min, 1 + alpha (T - T_amb))          (alpha < 0: warm lubricant, less friction)

The level changes once per control period (friction that varies slowly, by construction), from the
plant's own state, so offline, lockstep and realtime runs see the same drift. Pure math.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

from plant_emulator.friction.base import FrictionModel
from plant_emulator.friction.lugre import LuGre
from plant_emulator.friction.sliding import SlidingStickModel

LOAD_KINDS = ("step", "ramp", "sine")
LEVEL_KINDS = ("constant", "ramp", "sine", "temperature")


@dataclass(frozen=True, slots=True)
class LoadTerm:
    """step: amplitude from t0 (until t1); ramp: slope (t - t0) between t0 and t1, held after t1;
    sine: amplitude sin(2 pi frequency (t - t0) + phase) from t0 (until t1)."""

    kind: str
    amplitude: float = 0.0
    slope: float = 0.0
    frequency: float = 0.0
    phase: float = 0.0
    t0: float = 0.0
    t1: float = math.inf

    def __post_init__(self) -> None:
        if self.kind not in LOAD_KINDS:
            raise ValueError(f"kind: expected one of {', '.join(map(repr, LOAD_KINDS))}, got {self.kind!r}")
        if not self.t1 > self.t0:
            raise ValueError(f"t1: must be > t0 = {self.t0!r}, got {self.t1!r}")

    def __call__(self, t: float) -> float:
        if t < self.t0:
            return 0.0
        if self.kind == "ramp":
            return self.slope * (min(t, self.t1) - self.t0)
        if t >= self.t1:
            return 0.0
        if self.kind == "step":
            return self.amplitude
        return self.amplitude * math.sin(2.0 * math.pi * self.frequency * (t - self.t0) + self.phase)


class LoadDisturbance:
    """The sum of the terms: external force [N or Nm] at time t."""

    __slots__ = ("terms",)

    def __init__(self, terms: list[LoadTerm]) -> None:
        self.terms = tuple(terms)

    def __call__(self, t: float) -> float:
        return sum(term(t) for term in self.terms)


@dataclass(frozen=True, slots=True)
class LevelParams:
    kind: str = "constant"
    slope: float = 0.0  #: ramp: change of s per second (from t0, held after t1)
    amplitude: float = 0.0  #: sine: s = 1 + amplitude sin(2 pi frequency (t - t0) + phase)
    frequency: float = 0.0  #: sine [Hz]
    phase: float = 0.0
    t0: float = 0.0
    t1: float = math.inf
    heat_capacity: float = 1.0  #: temperature: C [J/K]
    thermal_resistance: float = 1.0  #: temperature: R_th to ambient [K/W]
    coefficient: float = 0.0  #: temperature: alpha, relative change of the level per kelvin [1/K]
    min_level: float = 0.05  #: s never drops below this (friction never vanishes)

    def __post_init__(self) -> None:
        if self.kind not in LEVEL_KINDS:
            raise ValueError(f"kind: expected one of {', '.join(map(repr, LEVEL_KINDS))}, got {self.kind!r}")
        for name in ("heat_capacity", "thermal_resistance", "min_level"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: must be > 0, got {getattr(self, name)!r}")
        if self.kind == "sine" and not abs(self.amplitude) < 1 - self.min_level:
            raise ValueError(
                f"amplitude: |amplitude| must be < 1 - min_level = {1 - self.min_level:g} "
                f"(the friction level 1 + amplitude sin(...) must stay positive), got {self.amplitude!r}"
            )


class FrictionLevel:
    """The drifting factor s on the friction levels, and (temperature kind) the contact temperature."""

    def __init__(self, params: LevelParams, model: FrictionModel) -> None:
        self.p = params
        self.model = model
        self.level = 1.0
        self.temperature = 0.0  # above ambient [K]
        self._apply = _level_setter(model) if params.kind != "constant" else None
        self.needs_power = params.kind == "temperature"

    def at(self, t: float, heat: float, period: float) -> float:
        """Advance to time t (the end of a period in which the contact dissipated ``heat`` joules over
        ``period`` seconds) and set the model's levels. Returns the new factor."""
        p = self.p
        if p.kind == "constant":
            return 1.0
        if p.kind == "temperature":
            # exact step of the first-order model with the period's mean power held
            tau = p.heat_capacity * p.thermal_resistance
            T_ss = heat / period * p.thermal_resistance
            self.temperature = T_ss + (self.temperature - T_ss) * math.exp(-period / tau)
            s = 1.0 + p.coefficient * self.temperature
        elif t < p.t0:
            s = 1.0
        elif p.kind == "ramp":
            s = 1.0 + p.slope * (min(t, p.t1) - p.t0)
        else:
            s = 1.0 + p.amplitude * math.sin(2.0 * math.pi * p.frequency * (min(t, p.t1) - p.t0) + p.phase)
        s = max(s, p.min_level)
        if s != self.level and self._apply is not None:
            self._apply(s)
            self.level = s
        return s


#: friction models whose Fc and Fs can drift (the others have no such pair of levels)
LEVEL_MODELS = ("coulomb", "coulomb_viscous", "stribeck", "model_c", "karnopp", "lugre")


def _level_setter(model: FrictionModel):
    """A function s -> None that scales the model's Coulomb and static levels to s times nominal."""
    if isinstance(model, LuGre):
        p0 = model.params

        def set_lugre(s: float) -> None:
            model.params = dataclasses.replace(p0, Fc=p0.Fc * s, Fs=p0.Fs * s)
            model._Fc, model._dF = p0.Fc * s, (p0.Fs - p0.Fc) * s

        return set_lugre
    if isinstance(model, SlidingStickModel) and model.name in LEVEL_MODELS:
        c0 = model._c

        def set_sliding(s: float) -> None:
            model._c = dataclasses.replace(c0, Fc=c0.Fc * s, Fs_map=c0.Fs_map * s, F_stick=c0.F_stick * s)

        return set_sliding
    raise ValueError(
        f"friction_level: the friction model {model.name!r} has no Coulomb/static levels "
        f"to vary; use one of {', '.join(LEVEL_MODELS)}"
    )
