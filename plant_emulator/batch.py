"""The plant of plant_emulator/node.py over N points at once: mechanics, friction, the drive's torque
limit and the encoder, stepped with numpy.

It covers what an offline run exercises (the drive enabled by the first command and commanded every
period, so neither watchdog nor fault paths are reached) and mirrors the scalar code operation for
operation: Axis.step (symplectic Euler with the friction model owning the velocity update),
EmulatedDrive.applied and EmulatedDrive.encoder. Pure: no bus, no clock, no logging.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import fields

import numpy as np

from plant_emulator.drive import DriveParams
from plant_emulator.friction import BATCH_FRICTION_MODELS, build_batch_friction
from plant_emulator.friction.base import BatchFrictionModel, FrictionModel
from plant_emulator.mechanics import MechanicsParams


class PlantNotBatchable(ValueError):
    """The points' plants differ in structure, or their friction model has no batch form."""


class BatchNoFriction(BatchFrictionModel):
    """static.NoFriction over N bodies: v + dt f_ext / m, F = 0 (the sliding-family batch form would do
    the stick-window work of a model whose window is empty)."""

    name = "none"

    def __init__(self, n: int) -> None:
        self.n = n
        self._zero = np.zeros(n)

    def reset(self, v0: np.ndarray | float = 0.0) -> None:
        pass

    def step(
        self, v: np.ndarray, f_ext: np.ndarray, mass: np.ndarray | float, dt: float
    ) -> tuple[np.ndarray, np.ndarray]:
        return v + dt * f_ext / mass, self._zero

    def steady_state_force(self, v: np.ndarray) -> np.ndarray:
        return np.zeros_like(np.asarray(v, dtype=float))


def batch_friction(models: Sequence[FrictionModel]) -> BatchFrictionModel:
    names = {m.name for m in models}
    if len(names) != 1:
        raise PlantNotBatchable(f"plant.friction.model differs between points ({sorted(names)})")
    name = names.pop()
    if name == "none":
        return BatchNoFriction(len(models))
    if name not in BATCH_FRICTION_MODELS:
        raise PlantNotBatchable(
            f"friction model {name!r} has no batch form (batch forms: {', '.join(BATCH_FRICTION_MODELS)})"
        )
    params = [m.params for m in models]  # type: ignore[attr-defined]
    pcls = type(params[0])
    columns = {f.name: np.array([getattr(p, f.name) for p in params]) for f in fields(pcls)}
    return build_batch_friction(name, columns, len(models))


class BatchPlant:
    """N axes, each with its drive; ``sample`` then ``command`` then ``advance_period``, as offline."""

    def __init__(
        self,
        mechanics: Sequence[MechanicsParams],
        drives: Sequence[DriveParams],
        friction: Sequence[FrictionModel],
        dt: float,
        substeps: int,
        position_range: tuple[int, int],
        velocity_range: tuple[int, int],
    ) -> None:
        self.n = n = len(mechanics)
        estimates = {d.velocity_estimate for d in drives}
        if len(estimates) != 1:
            raise PlantNotBatchable(f"drive.velocity_estimate differs between points ({sorted(estimates)})")
        self.velocity_estimate = estimates.pop()

        def col(objs: Sequence[object], attr: str) -> np.ndarray:
            return np.array([getattr(o, attr) for o in objs], dtype=float)

        self.m, self.k = col(mechanics, "inertia"), col(mechanics, "spring_stiffness")
        self.y0, self.vy = col(mechanics, "anchor_position"), col(mechanics, "anchor_velocity")
        self.load = col(mechanics, "load_force")
        self.has_spring = self.k != 0.0
        self.limit, self.cpu = col(drives, "torque_limit"), col(drives, "encoder_counts_per_unit")
        self.friction = batch_friction(friction)
        self.x, self.v = col(mechanics, "x0"), col(mechanics, "v0")
        self.friction.reset(self.v)
        self.t = 0.0  # the same substep clock for every point: a Python float, summed like Axis.t
        self.dt, self.substeps, self.h = dt, substeps, dt / substeps
        self.enabled = False
        self.command = np.zeros(n)
        self.pos_lo, self.pos_hi = position_range
        self.vel_lo, self.vel_hi = velocity_range
        self._last_counts: np.ndarray | None = None
        self._last_t = -math.inf
        self._last_vel = np.zeros(n, dtype=np.int64)
        # what the drive applied over the period that just ended (DriveStatus), and its row of the trace
        self.applied = np.zeros(n)
        self.saturated = np.zeros(n, dtype=bool)

    # -- the drive ---------------------------------------------------------------------------------
    def set_command(self, torque: np.ndarray) -> None:
        """An accepted, enabled TorqueCmd for every point."""
        self.enabled = True
        self.command = torque

    def _applied(self) -> tuple[np.ndarray, np.ndarray]:
        if not self.enabled:
            return np.zeros(self.n), np.zeros(self.n, dtype=bool)
        u, lim = self.command, self.limit
        out = np.clip(u, -lim, lim)  # EmulatedDrive.applied: the limit outside, u itself inside
        return out, out != u

    def sample(self) -> tuple[np.ndarray, np.ndarray]:
        """(position counts, velocity counts) as EncoderFb carries them (int64 arrays)."""
        counts = np.floor(self.x * self.cpu + 0.5).astype(np.int64)
        if self.velocity_estimate == "difference":
            if self._last_counts is None:
                vel = np.zeros(self.n, dtype=np.int64)
            elif self.t > self._last_t:
                vel = np.rint((counts - self._last_counts) / (self.t - self._last_t)).astype(np.int64)
            else:
                vel = self._last_vel
        else:
            vel = np.rint(self.v * self.cpu).astype(np.int64)
        self._last_counts, self._last_t, self._last_vel = counts, self.t, vel
        span = self.pos_hi - self.pos_lo + 1
        counts = (counts - self.pos_lo) % span + self.pos_lo  # a real encoder counter wraps
        vel = np.clip(vel, self.vel_lo, self.vel_hi)
        return counts, vel

    # -- the mechanics ------------------------------------------------------------------------------
    def _spring(self) -> np.ndarray:
        return np.where(self.has_spring, self.k * (self.y0 + self.vy * self.t - self.x), 0.0)

    def advance_period(self) -> dict[str, np.ndarray]:
        """One control period with the applied torque held; returns the period's trace row."""
        torque, saturated = self._applied()
        springs = bool(self.has_spring.any())
        # Axis.external_force: torque + spring_force() + load, the spring force 0.0 without a spring
        f_ext = torque + self._spring() + self.load if springs else torque + 0.0 + self.load
        row = {
            "t": self.t,
            "x": self.x,
            "v": self.v,
            "f_ext": f_ext,
            "command": self.command if self.enabled else np.zeros(self.n),
            "applied": torque,
            "saturated": saturated,
        }
        friction_sum = np.zeros(self.n)
        h, m, step = self.h, self.m, self.friction.step
        for _ in range(self.substeps):
            if springs:
                f_ext = torque + self._spring() + self.load
            v1, F = step(self.v, f_ext, m, h)
            self.x = self.x + h * v1
            self.v = v1
            self.t += h
            friction_sum = friction_sum + F
        row["friction"] = friction_sum / self.substeps
        self.applied, self.saturated = torque, saturated
        return row
