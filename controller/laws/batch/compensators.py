"""The additive compensators of controller/laws/ over N parameter sets, and their composition with a
batch base law (controller/laws/composite.py), operation for operation."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from controller.laws.batch.base import BatchLaw, BatchMeasurement, column, same, sign
from controller.laws.coulomb_adaptive import AdaptiveCoulomb
from controller.laws.coulomb_feedforward import CoulombFeedforward
from controller.laws.dither import Dither
from controller.laws.knocker import Knocker


class BatchCompensator:
    name = ""

    def __init__(self, n: int) -> None:
        self.n = n

    def update(self, reference: np.ndarray, meas: BatchMeasurement, u_base: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def signals(self) -> dict[str, np.ndarray]:
        return {}


class BatchCoulomb(BatchCompensator):
    name = "coulomb"

    def __init__(self, comps: Sequence[CoulombFeedforward]) -> None:
        super().__init__(len(comps))
        self.dt = float(comps[0].dt)
        self.Fc, self.deadband = column(comps, "Fc"), column(comps, "deadband")
        self.sign_of = same([c.sign_of for c in comps], "coulomb.sign_of")
        self._r_old: np.ndarray | None = None
        self._w = np.zeros(self.n)

    def update(self, reference: np.ndarray, meas: BatchMeasurement, u_base: np.ndarray) -> np.ndarray:
        if self.sign_of == "velocity":
            w = meas.velocity
        elif self.sign_of == "reference":
            w = reference
        else:
            w = np.zeros(self.n) if self._r_old is None else (reference - self._r_old) / self.dt
            self._r_old = reference
        self._w = w
        return self.Fc * sign(w, self.deadband)

    def signals(self) -> dict[str, np.ndarray]:
        return {"w": self._w}


class BatchAdaptiveCoulomb(BatchCompensator):
    name = "adaptive_coulomb"

    def __init__(self, comps: Sequence[AdaptiveCoulomb]) -> None:
        super().__init__(len(comps))
        self.dt = float(comps[0].dt)
        self.k, self.mass, self.v_eps = column(comps, "k"), column(comps, "mass"), column(comps, "v_eps")
        self.z = column(comps, "a0")
        self.a_hat = column(comps, "a0")

    def update(self, reference: np.ndarray, meas: BatchMeasurement, u_base: np.ndarray) -> np.ndarray:
        v = meas.velocity
        s = sign(v, self.v_eps)
        self.a_hat = self.z - self.k * self.mass * np.abs(v)
        u = self.a_hat * s
        self.z = self.z + self.dt * self.k * u_base * s
        return u

    def signals(self) -> dict[str, np.ndarray]:
        return {"a_hat": self.a_hat, "z": self.z}


class BatchKnocker(BatchCompensator):
    name = "knocker"

    def __init__(self, comps: Sequence[Knocker]) -> None:
        super().__init__(len(comps))
        self.a, self.deadband = column(comps, "a"), column(comps, "deadband")
        self.tau_n = np.array([c.tau_n for c in comps])
        self.hk_n = np.array([c.hk_n for c in comps])
        self._k = 0
        self._uc_at_pulse: np.ndarray | None = None
        self._has_prev = np.zeros(self.n, dtype=bool)
        self._sign = np.zeros(self.n)

    def update(self, reference: np.ndarray, meas: BatchMeasurement, u_base: np.ndarray) -> np.ndarray:
        phase = self._k % self.hk_n
        start = phase == 0
        if start.any():
            prev = u_base if self._uc_at_pulse is None else self._uc_at_pulse
            new_sign = np.where(self._has_prev, sign(u_base - prev, self.deadband), 0.0)
            self._sign = np.where(start, new_sign, self._sign)
            self._uc_at_pulse = u_base if self._uc_at_pulse is None else np.where(start, u_base, self._uc_at_pulse)
            self._has_prev = self._has_prev | start
        self._k += 1
        return np.where(phase < self.tau_n, self.a * self._sign, 0.0)

    def signals(self) -> dict[str, np.ndarray]:
        return {"sign": self._sign}


class BatchDither(BatchCompensator):
    name = "dither"

    def __init__(self, comps: Sequence[Dither]) -> None:
        super().__init__(len(comps))
        self.amplitude, self.frequency = column(comps, "amplitude"), column(comps, "frequency")
        self.phase = column(comps, "phase")
        self.waveform = same([c.waveform for c in comps], "dither.waveform")

    def update(self, reference: np.ndarray, meas: BatchMeasurement, u_base: np.ndarray) -> np.ndarray:
        # math.sin per point: numpy's vectorised sin may differ from libm in the last bit
        angle = 2.0 * math.pi * self.frequency * meas.t + self.phase
        if self.waveform == "sine":
            return self.amplitude * np.array([math.sin(a) for a in angle.tolist()])
        return np.where((angle / (2.0 * math.pi)) % 1.0 < 0.5, self.amplitude, -self.amplitude)


BATCH_COMPENSATORS: dict[type, Callable[[Sequence[Any]], BatchCompensator]] = {
    CoulombFeedforward: BatchCoulomb,
    AdaptiveCoulomb: BatchAdaptiveCoulomb,
    Knocker: BatchKnocker,
    Dither: BatchDither,
}


class BatchCompensated(BatchLaw):
    """composite.CompensatedLaw over N points: base law plus additive compensators."""

    def __init__(self, base: BatchLaw, compensators: Sequence[BatchCompensator]) -> None:
        super().__init__(base.dt, base.n)
        self.base = base
        self.compensators = list(compensators)
        self._u_comp_prev = np.zeros(self.n)
        self._parts = [np.zeros(self.n) for _ in self.compensators]
        self._u_base = np.zeros(self.n)

    def update(self, reference: np.ndarray, meas: BatchMeasurement) -> np.ndarray:
        base_meas = BatchMeasurement(
            meas.t, meas.position, meas.velocity, meas.applied_torque - self._u_comp_prev, meas.saturated
        )
        u_base = self.base.update(reference, base_meas)
        parts = [comp.update(reference, meas, u_base) for comp in self.compensators]
        u_comp = sum(parts, np.zeros(self.n))  # sum() starts at 0, as the scalar law's does
        self._u_comp_prev = u_comp
        self._parts, self._u_base = parts, u_base
        return u_base + u_comp

    def signals(self) -> dict[str, np.ndarray]:
        sig = dict(self.base.signals())
        for comp, part in zip(self.compensators, self._parts, strict=True):
            sig[f"{comp.name}.u"] = part
            for key, value in comp.signals().items():
                sig[f"{comp.name}.{key}"] = value
        sig["u_base"] = self._u_base
        sig["u_comp"] = sum(self._parts, np.zeros(self.n))
        return sig
