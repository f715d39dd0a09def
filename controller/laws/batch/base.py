"""What every batch law shares: the measurement arrays it reads, and the helpers it computes with."""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


class NotBatchable(ValueError):
    """These laws have no common batch form (another law, another structure); the reason says which."""


@dataclass(frozen=True, slots=True)
class BatchMeasurement:
    """One sample for N points (arrays of shape (N,)); the batch twin of laws.base.Measurement."""

    t: float
    position: np.ndarray
    velocity: np.ndarray
    applied_torque: np.ndarray
    saturated: np.ndarray  # bool


class BatchLaw(ABC):
    """N laws of one structure; ``update`` returns the N commands of one sample."""

    def __init__(self, dt: float, n: int) -> None:
        self.dt, self.n = dt, n

    @abstractmethod
    def update(self, reference: np.ndarray, meas: BatchMeasurement) -> np.ndarray: ...

    def signals(self) -> dict[str, np.ndarray]:
        """The scalar law's signals, each as an array of shape (N,)."""
        return {}


def same(values: Sequence[object], what: str) -> object:
    """The one value all N laws share for a structural choice; NotBatchable when they differ."""
    first = values[0]
    if any(v != first for v in values[1:]):
        raise NotBatchable(f"{what} differs between points ({sorted({str(v) for v in values})})")
    return first


def column(laws: Sequence[object], attr: str) -> np.ndarray:
    return np.array([getattr(law, attr) for law in laws], dtype=float)


def sat(v: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """checks.sat elementwise: hi above, lo below, v itself (bit for bit) inside."""
    return np.clip(v, lo, hi)


def sign(x: np.ndarray, deadband: np.ndarray | float = 0.0) -> np.ndarray:
    """checks.sign elementwise: 0 for |x| <= deadband."""
    return np.where(x > deadband, 1.0, np.where(x < -deadband, -1.0, 0.0))


def deadzone(x: np.ndarray, eta: np.ndarray) -> np.ndarray:
    """checks.deadzone elementwise: 0 inside [-eta, eta], shifted by eta outside."""
    return np.where(x > eta, x - eta, np.where(x < -eta, x + eta, 0.0))
