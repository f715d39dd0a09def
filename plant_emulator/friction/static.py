"""Static friction maps of the lecture: none, Coulomb, viscous, Coulomb + viscous, Stribeck, model c.

All except ``none`` hold the body at exactly v = 0 while |f_ext| is below the map's value at v = 0+
(the set-valued reading of sgn(0)); model c adds a separate stiction level Fs > Fc at v = 0:

    v != 0:  F = Fc sgn v + Fv v
    v == 0:  F = max(min(Fe, Fs), -Fs)           (Fe = f_ext, the net non-friction force)
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from plant_emulator.friction._params import check_fields, param, require, step_input_error
from plant_emulator.friction.base import FrictionModel
from plant_emulator.friction.sliding import SlidingCoefficients, SlidingStickModel
from plant_emulator.friction.stribeck import STRIBECK_FORMS


def _coeffs(
    Fc: float = 0.0,
    Fs_map: float | None = None,
    vs: float = 1.0,
    d: float = 2.0,
    lorentzian: bool = False,
    Fv: float = 0.0,
    F_stick: float | None = None,
    DV: float = 0.0,
    karnopp: bool = False,
) -> SlidingCoefficients:
    Fs_map = Fc if Fs_map is None else Fs_map
    return SlidingCoefficients(Fc, Fs_map, vs, d, lorentzian, Fv, Fs_map if F_stick is None else F_stick, DV, karnopp)


@dataclass(frozen=True, slots=True)
class NoFrictionParams:
    """Frictionless contact: no parameters."""

    def coefficients(self) -> SlidingCoefficients:
        return _coeffs()


@dataclass(frozen=True, slots=True)
class CoulombParams:
    Fc: float = param(1.0, "N", "Coulomb friction level", ge=0)

    def __post_init__(self) -> None:
        check_fields(self)

    def coefficients(self) -> SlidingCoefficients:
        return _coeffs(Fc=self.Fc)


@dataclass(frozen=True, slots=True)
class ViscousParams:
    Fv: float = param(0.4, "N s/m", "viscous coefficient", ge=0)

    def __post_init__(self) -> None:
        check_fields(self)

    def coefficients(self) -> SlidingCoefficients:
        return _coeffs(Fv=self.Fv)


@dataclass(frozen=True, slots=True)
class CoulombViscousParams:
    Fc: float = param(1.0, "N", "Coulomb friction level", ge=0)
    Fv: float = param(0.4, "N s/m", "viscous coefficient", ge=0)

    def __post_init__(self) -> None:
        check_fields(self)

    def coefficients(self) -> SlidingCoefficients:
        return _coeffs(Fc=self.Fc, Fv=self.Fv)


@dataclass(frozen=True, slots=True)
class StribeckParams:
    Fc: float = param(1.0, "N", "Coulomb level (high-speed limit of the Stribeck part)", ge=0)
    Fs: float = param(1.5, "N", "static level: the map at v = 0+ and the break-away force")
    Fv: float = param(0.4, "N s/m", "viscous coefficient", ge=0)
    vs: float = param(0.001, "m/s", "Stribeck velocity", gt=0)
    d: float = param(2.0, "-", "Stribeck exponent (2 Gaussian, 1 Tustin)", gt=0)
    form: str = param("exponential", "-", "Stribeck shape exp(-r^d) or 1/(1+r^d)", STRIBECK_FORMS)

    def __post_init__(self) -> None:
        check_fields(self)
        require(self, self.Fs >= self.Fc, "Fs", f"must be >= Fc = {self.Fc!r}")

    def coefficients(self) -> SlidingCoefficients:
        return _coeffs(
            Fc=self.Fc, Fs_map=self.Fs, vs=self.vs, d=self.d, lorentzian=self.form == "lorentzian", Fv=self.Fv
        )


@dataclass(frozen=True, slots=True)
class ModelCParams:
    """Lecture model c: stiction + Coulomb + viscous."""

    Fc: float = param(1.0, "N", "Coulomb friction while sliding", ge=0)
    Fs: float = param(1.5, "N", "stiction: largest external force held at v = 0")
    Fv: float = param(0.0, "N s/m", "viscous coefficient", ge=0)

    def __post_init__(self) -> None:
        check_fields(self)
        require(self, self.Fs >= self.Fc, "Fs", f"must be >= Fc = {self.Fc!r}")

    def coefficients(self) -> SlidingCoefficients:
        return _coeffs(Fc=self.Fc, Fv=self.Fv, F_stick=self.Fs)


class _StaticMap(SlidingStickModel):
    Params: ClassVar[type] = NoFrictionParams
    params: Any  #: an instance of Params

    def __init__(self, params: object | None = None) -> None:
        given: Any = self.Params() if params is None else params
        if not isinstance(given, self.Params):
            raise TypeError(f"{type(self).__name__}: params must be {self.Params.__name__}, got {type(given).__name__}")
        self.params = given
        super().__init__(self.params.coefficients())


class Coulomb(_StaticMap):
    name = "coulomb"
    Params = CoulombParams


class Viscous(_StaticMap):
    name = "viscous"
    Params = ViscousParams


class CoulombViscous(_StaticMap):
    name = "coulomb_viscous"
    Params = CoulombViscousParams


class Stribeck(_StaticMap):
    name = "stribeck"
    Params = StribeckParams


class ModelC(_StaticMap):
    name = "model_c"
    Params = ModelCParams


class NoFriction(FrictionModel):
    """Frictionless body: F = 0, v_next = v + dt f_ext / m."""

    name = "none"
    Params = NoFrictionParams

    def __init__(self, params: NoFrictionParams | None = None) -> None:
        self.params = NoFrictionParams() if params is None else params

    def reset(self, v0: float = 0.0) -> None:
        pass

    def step(self, v: float, f_ext: float, mass: float, dt: float) -> tuple[float, float]:
        if not (dt > 0.0 and mass > 0.0):
            raise step_input_error(mass, dt)
        return v + dt * f_ext / mass, 0.0

    def advance(
        self, x: float, v: float, f_ext: float, mass: float, dt: float, n: int, f_sum: float
    ) -> tuple[float, float, float, float]:
        """``n`` of :meth:`step` with the position update, in one loop (bit for bit the same)."""
        if not (dt > 0.0 and mass > 0.0):
            raise step_input_error(mass, dt)
        for _ in range(n):
            v = v + dt * f_ext / mass
            x += dt * v
            f_sum += 0.0
        return x, v, 0.0 if n else math.nan, f_sum

    def steady_state_force(self, v: float) -> float:
        return 0.0
