"""The interface every friction model of the emulator implements.

Sign convention: the friction force F acts against motion; the body obeys  m dv/dt = f_ext - F.
A model owns the velocity update of the body it sits on, because stick handling (model c, Karnopp,
Armstrong) must be able to hold v at exactly zero while |f_ext| stays below the break-away force.
Pure math: no bus, no clock, no logging.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np


class FrictionModel(ABC):
    """One contact with explicit state, stepped with an explicit dt (SI units: N, m, m/s, kg;
    or Nm, rad, rad/s, kg m^2 for a rotary axis)."""

    #: short name used in scenario files (``plant.friction.model``)
    name: str = ""

    @abstractmethod
    def reset(self, v0: float = 0.0) -> None:
        """Forget all internal state; start at velocity v0 (steady state where the model has one)."""

    @abstractmethod
    def step(self, v: float, f_ext: float, mass: float, dt: float) -> tuple[float, float]:
        """Advance one fixed step with f_ext held (zero-order hold).

        v     -- velocity at the start of the step
        f_ext -- net non-friction force on the body over the step (drive torque + spring + load)
        mass  -- mass or inertia the contact acts on
        Returns (v_next, F): the velocity at the end of the step and the friction force applied over it.
        """

    @abstractmethod
    def steady_state_force(self, v: float) -> float:
        """Friction force in steady sliding at constant velocity v (the Stribeck curve of the model)."""

    def state(self) -> dict[str, float]:
        """Internal state to log (e.g. {'z': ...}); empty for memoryless models."""
        return {}

    def state_values(self) -> tuple[float, ...]:
        """The values of :meth:`state`, in its order (the plant's per-period row: no dict)."""
        return tuple(self.state().values())

    def advance(
        self, x: float, v: float, f_ext: float, mass: float, dt: float, n: int, f_sum: float
    ) -> tuple[float, float, float, float]:
        """``n`` steps of a free body (symplectic Euler: x += dt v_next) with f_ext held over all of them.

        Exactly ``n`` calls of :meth:`step` with the position update in between; ``f_sum`` accumulates
        each step's friction force. Returns (x, v, F of the last step, f_sum). A model may override it
        with the same arithmetic in one loop (no call per step); it must stay bit for bit equal."""
        step = self.step
        f = math.nan
        for _ in range(n):
            v, f = step(v, f_ext, mass, dt)
            x += dt * v
            f_sum += f
        return x, v, f, f_sum


class BatchFrictionModel(ABC):
    """The same model over N parameter sets or initial conditions at once (numpy arrays of shape (N,))."""

    name: str = ""

    @abstractmethod
    def reset(self, v0: np.ndarray | float = 0.0) -> None: ...

    @abstractmethod
    def step(
        self, v: np.ndarray, f_ext: np.ndarray, mass: np.ndarray | float, dt: float
    ) -> tuple[np.ndarray, np.ndarray]: ...
