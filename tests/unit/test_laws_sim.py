"""Test helper (no tests): a small fixed-step loop of a law, a saturating "drive" and simple plants.

Timing as on the rig: at sample k the law gets y_k and the drive's applied torque for command k-1,
returns u_k, and the drive holds sat(u_k) over [k h, (k+1) h).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from controller.laws.base import ControlLaw, Measurement


class DoubleIntegrator:
    """m x'' = g u - F (exact ZOH without friction); optional friction model c): Coulomb level F_c while
    sliding, stuck at v = 0 while |g u| <= F_s (stiction, F_s = F_c unless given)."""

    def __init__(
        self,
        mass: float = 1.0,
        gain: float = 1.0,
        coulomb: float = 0.0,
        x0: float = 0.0,
        v0: float = 0.0,
        stiction: float | None = None,
    ) -> None:
        self.m, self.g, self.fc = mass, gain, coulomb
        self.fs = coulomb if stiction is None else stiction
        self.x, self.v = x0, v0

    def step(self, u: float, h: float) -> None:
        f = self.g * u
        if self.fc == 0.0:
            self.x += h * self.v + h * h * f / (2 * self.m)
            self.v += h * f / self.m
            return
        if self.v == 0.0 and abs(f) <= self.fs:
            return  # stuck
        direction = np.sign(self.v) if self.v != 0.0 else np.sign(f)
        a = (f - self.fc * direction) / self.m
        v_new = self.v + h * a
        if self.v != 0.0 and np.sign(v_new) != np.sign(self.v):
            t_stop = -self.v / a  # velocity reaches zero inside the step: stick there
            self.x += self.v * t_stop + a * t_stop * t_stop / 2
            self.v = 0.0
            return
        self.x += h * self.v + h * h * a / 2
        self.v = v_new


class LuGreMass:
    """m x'' = u - F with LuGre friction (standard set), exp-z integration on ``substeps`` sub-steps.
    Independent of the emulator's implementation; the laws only ever see x and v."""

    def __init__(
        self,
        substeps: int = 5,
        sigma0: float = 1e5,
        sigma1: float = math.sqrt(1e5),
        sigma2: float = 0.4,
        Fc: float = 1.0,
        Fs: float = 1.5,
        vs: float = 1e-3,
    ) -> None:
        self.n, self.s0, self.s1, self.s2 = substeps, sigma0, sigma1, sigma2
        self.Fc, self.Fs, self.vs = Fc, Fs, vs
        self.x = self.v = self.z = 0.0

    def step(self, u: float, h: float) -> None:
        dt = h / self.n
        for _ in range(self.n):
            v = self.v
            rate = self.s0 * abs(v) / (self.Fc + (self.Fs - self.Fc) * math.exp(-((v / self.vs) ** 2)))
            z_next = v / rate + (self.z - v / rate) * math.exp(-rate * dt) if rate > 0 else self.z
            F = self.s0 * self.z + self.s1 * (z_next - self.z) / dt + self.s2 * v
            self.z = z_next
            self.v = v + dt * (u - F)
            self.x += dt * (v + self.v) / 2


def simulate(
    law: ControlLaw,
    plant: DoubleIntegrator,
    reference: Callable[[float], float],
    n: int,
    limits: tuple[float, float] = (-math.inf, math.inf),
    each: Callable[[int, ControlLaw], None] | None = None,
) -> dict[str, np.ndarray]:
    """Run n samples; returns arrays t, r, x, v, u (command), ua (applied) and every logged signal."""
    h = law.dt
    lo, hi = limits
    applied, saturated = 0.0, False
    rows: dict[str, list[float]] = {k: [] for k in ("t", "r", "x", "v", "u", "ua")}
    sig_rows: dict[str, list[float]] = {}
    for k in range(n):
        if each is not None:
            each(k, law)
        t = k * h
        r = reference(t)
        u = law.update(r, Measurement(t, plant.x, plant.v, applied, saturated))
        ua = min(max(u, lo), hi)
        saturated = ua != u
        for key, val in zip(rows, (t, r, plant.x, plant.v, u, ua), strict=True):
            rows[key].append(val)
        for key, val in law.signals().items():
            sig_rows.setdefault(key, []).append(val)
        plant.step(ua, h)
        applied = ua
    out = {k: np.array(v) for k, v in rows.items()}
    out.update({f"sig.{k}": np.array(v) for k, v in sig_rows.items()})
    return out


def overshoot(y: np.ndarray, final: float = 1.0) -> float:
    return float(np.max(y) - final)
