"""The measured trace of one experiment as the fits see it: what the controller saw on the bus.

``x[k]``, ``v[k]`` are the encoder position and velocity at sample k (t = k dt); ``u[k]`` is the force the
drive reports having applied over the period from sample k to k + 1 (so ``u`` has one element fewer).
A sample that never arrived (a realtime overrun) is nan in x and v; u is always known (the drive holds
its last command). Pure numpy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Series:
    dt: float
    x: np.ndarray
    v: np.ndarray
    u: np.ndarray

    def __post_init__(self) -> None:
        self.x = np.asarray(self.x, dtype=float)
        self.v = np.asarray(self.v, dtype=float)
        self.u = np.asarray(self.u, dtype=float)
        if not (len(self.x) == len(self.v) == len(self.u) + 1):
            raise ValueError(
                f"series: expected len(x) == len(v) == len(u) + 1, got {len(self.x)}, {len(self.v)}, {len(self.u)}"
            )

    @property
    def t(self) -> np.ndarray:
        return np.arange(len(self.x)) * self.dt

    @classmethod
    def from_samples(cls, dt: float, position, velocity, applied) -> Series:
        """From per-sample rows as the controller logs them: applied[k] is what the drive reports at sample
        k, i.e. the force of the period before; the force over period k is therefore applied[k + 1]."""
        applied = np.asarray(applied, dtype=float)
        return cls(dt, np.asarray(position, dtype=float), np.asarray(velocity, dtype=float), applied[1:])

    def index(self, t: float) -> int:
        return round(t / self.dt)
