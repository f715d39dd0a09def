"""Karnopp (1985) zero-velocity window of half-width DV around a sliding map.

    |v| < DV:  F = max(min(Fe, Fs), -Fs)   (stuck: v is reset to 0 while |Fe| <= Fs)
    else:      F = F_slide(v)               (Coulomb + viscous, or Stribeck)

DV is a numerical parameter: choose DV >= dt*max(|Fe| - Fc)/m so that the body cannot jump across
the window in one step, and small against the velocities of interest: inside the window F = Fs, so
after break-away under a force rising at rate r the body needs ~sqrt(2 DV m / r) to leave it, which
biases stick-slip periods by that much (it vanishes like sqrt(DV)).
"""

from __future__ import annotations

from dataclasses import dataclass

from plant_emulator.friction._params import check_fields, param, require
from plant_emulator.friction.sliding import SlidingCoefficients, SlidingStickModel

KARNOPP_SLIDING = ("coulomb_viscous", "exponential", "lorentzian")


@dataclass(frozen=True, slots=True)
class KarnoppParams:
    Fc: float = param(1.0, "N", "Coulomb level of the sliding map", ge=0)
    Fs: float = param(1.5, "N", "stiction: largest |Fe| held inside the window (and Stribeck peak)")
    Fv: float = param(0.0, "N s/m", "viscous coefficient", ge=0)
    DV: float = param(1e-4, "m/s", "half-width of the zero-velocity window", gt=0)
    sliding: str = param("coulomb_viscous", "-", "sliding map outside the window", KARNOPP_SLIDING)
    vs: float = param(0.001, "m/s", "Stribeck velocity (Stribeck sliding maps only)", gt=0)
    d: float = param(2.0, "-", "Stribeck exponent (Stribeck sliding maps only)", gt=0)

    def __post_init__(self) -> None:
        check_fields(self)
        require(self, self.Fs >= self.Fc, "Fs", f"must be >= Fc = {self.Fc!r}")

    def coefficients(self) -> SlidingCoefficients:
        stribeck = self.sliding != "coulomb_viscous"
        return SlidingCoefficients(
            Fc=self.Fc,
            Fs_map=self.Fs if stribeck else self.Fc,
            vs=self.vs,
            d=self.d,
            lorentzian=self.sliding == "lorentzian",
            Fv=self.Fv,
            F_stick=self.Fs,
            DV=self.DV,
            karnopp=True,
        )


class Karnopp(SlidingStickModel):
    name = "karnopp"
    Params = KarnoppParams

    def __init__(self, params: KarnoppParams | None = None) -> None:
        self.params = KarnoppParams() if params is None else params
        super().__init__(self.params.coefficients())
