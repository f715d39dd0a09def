"""Stepping core shared by the static maps, model c and Karnopp: a sliding map plus stick handling.

Sliding map:  F_slide(v) = C(|v|) sgn v + Fv v   (C from :mod:`stribeck`; C = Fc without Stribeck).

Per step (f_ext held):
- |v| <= DV (DV = 0: exactly v == 0) and |f_ext| <= F_stick: stick; v_next = 0 and F = f_ext.
- |v| <= DV and |f_ext| > F_stick: break away in direction sgn(f_ext) (v is 0, so sgn v says nothing).
  Model c / static maps apply the sliding force C(0+) at once; Karnopp keeps F = F_stick sgn(f_ext)
  while the velocity is inside its window.
- sliding: Coulomb/Stribeck part explicit, viscous part implicit (stable for any Fv*dt/m).
  If friction would carry v through zero within the step, the body stops at exactly v = 0 with the
  force that does it (F = f_ext + m v/dt); the next step decides stick or break-away. Without this
  clamp Coulomb friction makes v chatter around 0 with amplitude ~ dt*Fc/m.

``mass = math.inf`` prescribes the velocity (v_next = v): used by velocity-driven experiments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from plant_emulator.friction._params import step_input_error
from plant_emulator.friction.base import BatchFrictionModel, FrictionModel
from plant_emulator.friction.stribeck import stribeck_magnitude, stribeck_magnitude_np


@dataclass(frozen=True, slots=True)
class SlidingCoefficients:
    """Normalised coefficients every model of this family reduces to."""

    Fc: float  # Coulomb level of the sliding map [N]
    Fs_map: float  # sliding-map magnitude at v = 0+ (= Fc without a Stribeck term) [N]
    vs: float  # Stribeck velocity [m/s] (unused when Fs_map == Fc)
    d: float  # Stribeck exponent [-]
    lorentzian: bool  # Stribeck shape 1/(1+r^d) instead of exp(-r^d)
    Fv: float  # viscous coefficient [N s/m]
    F_stick: float  # largest |f_ext| held at zero velocity [N]
    DV: float  # zero-velocity window half-width [m/s] (0: exact v == 0 only)
    karnopp: bool  # inside the window keep F = F_stick sgn(f_ext) while breaking away


class SlidingStickModel(FrictionModel):
    """A memoryless sliding map with exact stick at zero velocity (see module docstring)."""

    def __init__(self, c: SlidingCoefficients) -> None:
        self._c = c
        self._stribeck = c.Fs_map != c.Fc
        self.reset()

    def reset(self, v0: float = 0.0) -> None:
        self._stuck = v0 == 0.0

    def magnitude(self, speed: float) -> float:
        c = self._c
        if not self._stribeck:
            return c.Fc
        return stribeck_magnitude(speed, c.Fc, c.Fs_map, c.vs, c.d, c.lorentzian)

    def steady_state_force(self, v: float) -> float:
        if v == 0.0:
            return 0.0
        m = self.magnitude(abs(v))
        return (m if v > 0 else -m) + self._c.Fv * v

    def step(self, v: float, f_ext: float, mass: float, dt: float) -> tuple[float, float]:
        if not (dt > 0.0 and mass > 0.0):
            raise step_input_error(mass, dt)
        c = self._c
        if -c.DV <= v <= c.DV:
            if -c.F_stick <= f_ext <= c.F_stick:
                self._stuck = True
                return 0.0, f_ext
            self._stuck = False
            if c.karnopp:
                F = c.F_stick if f_ext > 0 else -c.F_stick
                return v + dt * (f_ext - F) / mass, F
            F = c.Fs_map if f_ext > 0 else -c.Fs_map
            return dt * (f_ext - F) / mass, F
        self._stuck = False
        cm = self.magnitude(abs(v))
        fc = cm if v > 0 else -cm  # no mutate(> -> >=): v != 0 here: |v| > DV >= 0 outside the window
        v1 = (v + dt * (f_ext - fc) / mass) / (1.0 + dt * c.Fv / mass)
        if cm > 0.0 and v1 * v < 0.0:  # no mutate(* -> /): v != 0 here, so v1 / v and v1 * v have one sign
            return 0.0, f_ext + mass * v / dt
        return v1, fc + c.Fv * v1

    def state(self) -> dict[str, float]:
        return {"stuck": float(self._stuck)}


class BatchSlidingStickModel(BatchFrictionModel):
    """The same stepping rules over N coefficient sets (one SlidingCoefficients per element)."""

    def __init__(self, coeffs: list[SlidingCoefficients]) -> None:
        def col(name: str) -> np.ndarray:
            return np.array([getattr(c, name) for c in coeffs], dtype=float)

        self.n = len(coeffs)
        self.Fc, self.Fs_map, self.vs, self.d = col("Fc"), col("Fs_map"), col("vs"), col("d")
        self.lorentzian = col("lorentzian").astype(bool)
        self.Fv, self.F_stick, self.DV = col("Fv"), col("F_stick"), col("DV")
        self.karnopp = col("karnopp").astype(bool)
        self.stuck = np.zeros(self.n, dtype=bool)

    def reset(self, v0: np.ndarray | float = 0.0) -> None:
        self.stuck = np.broadcast_to(np.asarray(v0, dtype=float) == 0.0, (self.n,)).copy()

    def steady_state_force(self, v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        c = stribeck_magnitude_np(np.abs(v), self.Fc, self.Fs_map, self.vs, self.d, self.lorentzian)
        return np.sign(v) * c + self.Fv * v

    def step(
        self, v: np.ndarray, f_ext: np.ndarray, mass: np.ndarray | float, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        if not (dt > 0.0 and np.all(mass > 0.0)):
            raise step_input_error(mass, dt)
        v = np.asarray(v, dtype=float)
        f_ext = np.asarray(f_ext, dtype=float)
        s = np.sign(v)
        cm = stribeck_magnitude_np(np.abs(v), self.Fc, self.Fs_map, self.vs, self.d, self.lorentzian)
        fc = s * cm
        v1 = (v + dt * (f_ext - fc) / mass) / (1.0 + dt * self.Fv / mass)
        F = fc + self.Fv * v1
        with np.errstate(invalid="ignore"):  # mass = inf: the clamp branch is never selected
            crossed = (cm > 0.0) & (v1 * v < 0.0)
            F = np.where(crossed, f_ext + mass * v / dt, F)
        v1 = np.where(crossed, 0.0, v1)
        # zero-velocity window: stick or break away in direction sgn(f_ext)
        window = np.abs(v) <= self.DV
        hold = window & (np.abs(f_ext) <= self.F_stick)
        sf = np.sign(f_ext)
        F_break = np.where(self.karnopp, self.F_stick, self.Fs_map) * sf  # no mutate(* -> /): sf is +-1 where used
        v_break = np.where(self.karnopp, v, 0.0) + dt * (f_ext - F_break) / mass
        breaking = window & ~hold
        F = np.where(hold, f_ext, np.where(breaking, F_break, F))
        v1 = np.where(hold, 0.0, np.where(breaking, v_break, v1))
        self.stuck = hold
        return v1, F

    def state(self) -> dict[str, np.ndarray]:
        return {"stuck": self.stuck.astype(float)}
