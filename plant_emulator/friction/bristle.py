"""Bristle model (Haessig & Friedland 1991): N elastic bristles bonded to the opposite surface.

    F = sum_i sigma0 (x - b_i) + sigma1 v

Bristle i snaps when |x - b_i| > delta_s and re-bonds at a new place: the original draws it at random;
here the draw comes from a seeded generator (``seed``), so a run is repeatable and ``reset`` repeats it.
A new bond leaves the bristle with a deflection uniform in [-delta_s, delta_s], so steady sliding gives
about N sigma0 delta_s / 3 while the first break-away (all bristles unloaded at rest) peaks at
N sigma0 delta_s. A reference concept: slow (N states) and oscillatory without sigma1.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

from plant_emulator.friction._params import check_fields, param, step_input_error
from plant_emulator.friction.base import FrictionModel


@dataclass(frozen=True, slots=True)
class BristleParams:
    n: int = param(20, "-", "number of bristles", ge=1)
    sigma0: float = param(5e3, "N/m", "stiffness of one bristle", gt=0)
    delta_s: float = param(1.5e-5, "m", "break deflection of a bristle", gt=0)
    sigma1: float = param(0.0, "N s/m", "damping of the contact (0 = original, undamped)", ge=0)
    seed: int = param(0, "-", "seed of the re-bonding draws")

    def __post_init__(self) -> None:
        check_fields(self)


class Bristle(FrictionModel):
    name = "bristle"
    Params = BristleParams

    def __init__(self, params: BristleParams | None = None) -> None:
        self.params = BristleParams() if params is None else params
        self.reset()

    def reset(self, v0: float = 0.0) -> None:
        p = self.params
        self._rng = random.Random(p.seed)
        self.x = 0.0
        self.bonds = [0.0] * p.n  # unloaded at rest (v0 != 0 settles within a few delta_s)
        self.snaps = 0

    def steady_state_force(self, v: float) -> float:
        """Expected sliding force N sigma0 delta_s / 3 (uniform re-bond deflection) + sigma1 v."""
        p = self.params
        if v == 0.0:
            return 0.0
        f = p.n * p.sigma0 * p.delta_s / 3.0
        return (f if v > 0 else -f) + p.sigma1 * v

    def step(self, v: float, f_ext: float, mass: float, dt: float) -> tuple[float, float]:
        if not (dt > 0.0 and mass > 0.0):
            raise step_input_error(mass, dt)
        p = self.params
        x = self.x + dt * v
        ds = p.delta_s
        bonds = self.bonds
        total = 0.0
        for i, b in enumerate(bonds):
            e = x - b
            if e > ds or e < -ds:  # no mutate(> -> >=): a deflection exactly at the break value: measure zero
                b = x - ds * (2.0 * self._rng.random() - 1.0)
                bonds[i] = b
                self.snaps += 1
            total += x - b
        self.x = x
        F = p.sigma0 * total + p.sigma1 * v
        return v + dt * (f_ext - F) / mass, F

    def state(self) -> dict[str, float]:
        p = self.params
        return {"x": self.x, "deflection_mean": sum(self.x - b for b in self.bonds) / p.n, "snaps": float(self.snaps)}
