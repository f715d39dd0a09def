"""LuGre model (Canudas de Wit, Olsson, Åström, Lischinsky 1995), stepped with exp-z + symplectic Euler.

    dz/dt = v - sigma0 |v| z / g(v),   g(v) = Fc + (Fs - Fc) exp(-|v/vs|^d)
    F     = sigma0 z + sigma1(v) dz/dt + sigma2 v,   sigma1(v) = sigma1 exp(-(v/vd)^2) if vd > 0

Why this scheme: when sliding, the z equation has rate sigma0 |v|/g ~ 1e5 |v| 1/s, so explicit Euler
diverges at 1 kHz. With v frozen over the step the z equation is linear and its exact solution
z1 = zss + (z - zss) exp(-a dt) is unconditionally stable; dz/dt is the step average (z1 - z)/dt and
the mass is advanced with the resulting force (symplectic Euler); docs/theory.md §lugre-step.
Defaults: Table I of the 1995 paper (docs/theory.md §lugre).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant_emulator.friction._params import check_fields, param, require, step_input_error
from plant_emulator.friction.base import BatchFrictionModel, FrictionModel


@dataclass(frozen=True, slots=True)
class LuGreParams:
    sigma0: float = param(1e5, "N/m", "bristle stiffness", gt=0)
    sigma1: float = param(math.sqrt(1e5), "N s/m", "bristle damping", ge=0)
    sigma2: float = param(0.4, "N s/m", "viscous coefficient", ge=0)
    Fc: float = param(1.0, "N", "Coulomb level", gt=0)
    Fs: float = param(1.5, "N", "static (Stribeck peak) level")
    vs: float = param(0.001, "m/s", "Stribeck velocity", gt=0)
    d: float = param(2.0, "-", "Stribeck exponent", gt=0)
    vd: float = param(0.0, "m/s", "sigma1 decay velocity: sigma1 exp(-(v/vd)^2); 0 = constant sigma1", ge=0)

    def __post_init__(self) -> None:
        check_fields(self)
        require(self, self.Fs >= self.Fc, "Fs", f"must be >= Fc = {self.Fc!r}")

    def g(self, v: float) -> float:
        """Stribeck level g(v) [N]; g >= Fc > 0, so the division in dz/dt is safe."""
        r = abs(v) / self.vs
        return self.Fc + (self.Fs - self.Fc) * math.exp(-(r * r if self.d == 2.0 else r**self.d))

    def steady_state_force(self, v: float) -> float:
        if v == 0.0:
            return 0.0
        g = self.g(v)
        return (g if v > 0 else -g) + self.sigma2 * v


class LuGre(FrictionModel):
    name = "lugre"
    Params = LuGreParams

    def __init__(self, params: LuGreParams | None = None) -> None:
        self.params = LuGreParams() if params is None else params
        p = self.params
        self._sigma0, self._sigma1, self._sigma2 = p.sigma0, p.sigma1, p.sigma2
        self._Fc, self._dF, self._vs, self._d, self._vd = p.Fc, p.Fs - p.Fc, p.vs, p.d, p.vd
        self.z = 0.0
        self.zdot = 0.0

    def reset(self, v0: float = 0.0) -> None:
        """z starts at its steady state for v0 (z = 0 at rest)."""
        self.z = 0.0 if v0 == 0.0 else math.copysign(self.params.g(v0) / self._sigma0, v0)
        self.zdot = 0.0

    def steady_state_force(self, v: float) -> float:
        return self.params.steady_state_force(v)

    def step(self, v: float, f_ext: float, mass: float, dt: float) -> tuple[float, float]:
        if not (dt > 0.0 and mass > 0.0):
            raise step_input_error(mass, dt)
        z = self.z
        speed = v if v >= 0.0 else -v
        r = speed / self._vs
        g = self._Fc + self._dF * math.exp(-(r * r if self._d == 2.0 else r**self._d))
        ah = self._sigma0 * speed / g * dt
        zss = g / self._sigma0 if v >= 0.0 else -g / self._sigma0
        # expm1 keeps the exact update accurate for tiny a*dt (creep) as well as large (sliding)
        z1 = z - (zss - z) * math.expm1(-ah) if ah > 0.0 else z + dt * v
        zdot = (z1 - z) / dt
        s1 = self._sigma1
        if self._vd > 0.0:
            q = v / self._vd
            s1 *= math.exp(-q * q)
        F = self._sigma0 * z1 + s1 * zdot + self._sigma2 * v
        self.z, self.zdot = z1, zdot
        return v + dt * (f_ext - F) / mass, F

    def advance(
        self, x: float, v: float, f_ext: float, mass: float, dt: float, n: int, f_sum: float
    ) -> tuple[float, float, float, float]:
        """``n`` of :meth:`step` and the body's position update in one loop: the same arithmetic in the
        same order (bit for bit; tests/unit/test_friction_advance.py), without a call per step."""
        if not (dt > 0.0 and mass > 0.0):
            raise step_input_error(mass, dt)
        s0, s1c, s2, Fc, dF, vs, d, vd = (
            self._sigma0,
            self._sigma1,
            self._sigma2,
            self._Fc,
            self._dF,
            self._vs,
            self._d,
            self._vd,
        )
        exp, expm1 = math.exp, math.expm1
        z, zdot, F = self.z, self.zdot, math.nan
        if d == 2.0 and not vd > 0.0:
            # the usual parameters (Stribeck exponent 2, constant sigma1): the loop below with its two
            # branches decided once; the same operations on the same values
            for _ in range(n):
                speed = v if v >= 0.0 else -v
                r = speed / vs
                g = Fc + dF * exp(-(r * r))
                ah = s0 * speed / g * dt
                zss = g / s0 if v >= 0.0 else -g / s0
                z1 = z - (zss - z) * expm1(-ah) if ah > 0.0 else z + dt * v
                zdot = (z1 - z) / dt
                F = s0 * z1 + s1c * zdot + s2 * v
                z = z1
                v = v + dt * (f_ext - F) / mass
                x += dt * v
                f_sum += F
            self.z, self.zdot = z, zdot
            return x, v, F, f_sum
        for _ in range(n):
            speed = v if v >= 0.0 else -v
            r = speed / vs
            g = Fc + dF * exp(-(r * r if d == 2.0 else r**d))
            ah = s0 * speed / g * dt
            zss = g / s0 if v >= 0.0 else -g / s0
            z1 = z - (zss - z) * expm1(-ah) if ah > 0.0 else z + dt * v
            zdot = (z1 - z) / dt
            s1 = s1c
            if vd > 0.0:
                q = v / vd
                s1 *= exp(-q * q)
            F = s0 * z1 + s1 * zdot + s2 * v
            z = z1
            v = v + dt * (f_ext - F) / mass
            x += dt * v
            f_sum += F
        self.z, self.zdot = z, zdot
        return x, v, F, f_sum

    def state(self) -> dict[str, float]:
        return {"z": self.z, "zdot": self.zdot}

    def state_values(self) -> tuple[float, ...]:
        return (self.z, self.zdot)


class BatchLuGre(BatchFrictionModel):
    """LuGre over N parameter sets / initial conditions; parameters are arrays of shape (N,)."""

    name = "lugre"

    def __init__(self, params: dict[str, np.ndarray], n: int) -> None:
        self.n = n
        self.sigma0, self.sigma1, self.sigma2 = params["sigma0"], params["sigma1"], params["sigma2"]
        self.Fc, self.Fs, self.vs, self.d, self.vd = (params[k] for k in ("Fc", "Fs", "vs", "d", "vd"))
        self.z = np.zeros(n)
        self.zdot = np.zeros(n)

    def g(self, v: np.ndarray) -> np.ndarray:
        return self.Fc + (self.Fs - self.Fc) * np.exp(-((np.abs(v) / self.vs) ** self.d))

    def reset(self, v0: np.ndarray | float = 0.0) -> None:
        v0 = np.broadcast_to(np.asarray(v0, dtype=float), (self.n,))
        self.z = np.sign(v0) * self.g(v0) / self.sigma0
        self.zdot = np.zeros(self.n)

    def steady_state_force(self, v: np.ndarray) -> np.ndarray:
        v = np.asarray(v, dtype=float)
        return np.sign(v) * self.g(v) + self.sigma2 * v

    def step(
        self, v: np.ndarray, f_ext: np.ndarray, mass: np.ndarray | float, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        if not (dt > 0.0 and np.all(mass > 0.0)):
            raise step_input_error(mass, dt)
        v = np.asarray(v, dtype=float)
        g = self.g(v)
        ah = self.sigma0 * np.abs(v) / g * dt
        zss = np.sign(v) * g / self.sigma0
        z1 = self.z - (zss - self.z) * np.expm1(-ah)  # v == 0: ah = 0, z1 = z
        zdot = (z1 - self.z) / dt
        with np.errstate(divide="ignore", invalid="ignore"):
            s1 = np.where(self.vd > 0.0, self.sigma1 * np.exp(-((v / self.vd) ** 2)), self.sigma1)
        F = self.sigma0 * z1 + s1 * zdot + self.sigma2 * v
        self.z, self.zdot = z1, zdot
        return v + dt * (f_ext - F) / mass, F

    def state(self) -> dict[str, np.ndarray]:
        return {"z": self.z, "zdot": self.zdot}
