"""The open-loop command of controller/laws/open_loop.py over N points (friction experiments)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controller.laws.batch.base import BatchLaw, BatchMeasurement, same
from controller.laws.open_loop import OpenLoop


class BatchOpenLoop(BatchLaw):
    def __init__(self, laws: Sequence[OpenLoop]) -> None:
        super().__init__(float(laws[0].dt), len(laws))
        self.command = same([law.command for law in laws], "controller.command")
        self.profiles = [law.profile for law in laws]
        self._u = np.zeros(self.n)

    def update(self, reference: np.ndarray, meas: BatchMeasurement) -> np.ndarray:
        if self.command == "reference":
            self._u = np.array(reference, dtype=float)
        elif self.command == "profile":
            self._u = np.array([float(p(meas.t)) for p in self.profiles])  # type: ignore[misc]
        else:
            self._u = np.zeros(self.n)
        return self._u

    def signals(self) -> dict[str, np.ndarray]:
        return {"u": self._u}
