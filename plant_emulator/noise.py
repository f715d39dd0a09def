"""Measurement noise of the encoder: white Gaussian, seeded, added before the encoder quantises.

A real encoder sees its noise (vibration, electrical pick-up on an analogue sensor, interpolation
error) before it counts, so the noise is added to the true position and then floored to counts like
the position itself: noise much smaller than a count disappears, as it does on a real sensor.

The sequence is drawn from the seed once and indexed by the SYNC number, not by how often the
encoder is read, so a lockstep run (where a SYNC can be answered twice) sees exactly the noise of
the offline run. Pure: numpy only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, slots=True)
class NoiseParams:
    position_sigma: float = 0.0  #: standard deviation of the position noise [m or rad]
    velocity_sigma: float = 0.0  #: standard deviation of the velocity-reading noise [m/s or rad/s]
    seed: int = 0  #: seed of the generator: same seed, same noise in every mode

    def __post_init__(self) -> None:
        for name in ("position_sigma", "velocity_sigma"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"{name}: must be a finite number >= 0, got {value!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: must be an integer >= 0, got {self.seed!r}")

    @property
    def active(self) -> bool:
        return self.position_sigma > 0 or self.velocity_sigma > 0


class EncoderNoise:
    """noise(sync) -> (position noise, velocity noise) of that sample."""

    def __init__(self, params: NoiseParams, samples: int) -> None:
        self.p = params
        rng = np.random.default_rng(params.seed)
        n = max(int(samples), 1)
        # two independent streams from one seed; drawn once so reading order cannot change them
        self._pos = rng.standard_normal(n) * params.position_sigma
        self._vel = rng.standard_normal(n) * params.velocity_sigma

    def __call__(self, sync: int) -> tuple[float, float]:
        if 0 <= sync < self._pos.size:
            return float(self._pos[sync]), float(self._vel[sync])
        # past the planned run (a realtime plant answering late SYNCs): still a function of the SYNC
        extra = np.random.default_rng([self.p.seed, sync]).standard_normal(2)
        return float(extra[0] * self.p.position_sigma), float(extra[1] * self.p.velocity_sigma)
