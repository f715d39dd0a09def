"""Emulated mechanics of one axis: inertia, optional spring to a moving anchor, constant load, friction.

SI units inside (kg, m, N for a linear axis; kg m^2, rad, Nm for a rotary one: the equations are
the same). The friction model owns the velocity update so that stick holds v at exactly zero.
Pure math: no bus, no clock, no logging.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import reduce as _reduce
from itertools import repeat as _repeat
from operator import add as _add

from plant_emulator.friction.base import FrictionModel
from plant_emulator.params import check_fields, param

# Beyond any physical axis: a bound that turns 1e308 into a clear error instead of an overflow mid-run.
BIG = 1e9


@dataclass(frozen=True, slots=True)
class MechanicsParams:
    """The ``[plant]`` table (the spring's keys are those of ``[plant.spring]`` without ``spring_``)."""

    inertia: float = param(1.0, "kg or kg m^2", "mass or inertia", gt=0, le=BIG)
    spring_stiffness: float = param(0.0, "N/m", "k of a spring from the body to the anchor", ge=0, le=BIG * 1e3)
    anchor_position: float = param(0.0, "m", "anchor position at t = 0", ge=-BIG, le=BIG)
    anchor_velocity: float = param(0.0, "m/s", "the anchor moves at this speed (the pulled spring)", ge=-BIG, le=BIG)
    load_force: float = param(0.0, "N", "constant external force, e.g. gravity on a vertical axis", ge=-BIG, le=BIG)
    x0: float = param(0.0, "m", "initial position", ge=-BIG, le=BIG)
    v0: float = param(0.0, "m/s", "initial velocity", ge=-BIG, le=BIG)

    def __post_init__(self) -> None:
        check_fields(self, owner="plant")


class Axis:
    """State (x, v, t) of one body; ``step`` advances one physics substep with the torque held."""

    __slots__ = ("disturbance", "friction", "friction_force", "k", "load", "m", "p", "t", "v", "vy", "x", "y0")

    def __init__(self, params: MechanicsParams, friction: FrictionModel) -> None:
        self.p = params
        self.friction = friction
        self.m = params.inertia
        self.k = params.spring_stiffness
        self.y0 = params.anchor_position
        self.vy = params.anchor_velocity
        self.load = params.load_force
        #: time-varying load t -> force (plant_emulator.disturbance), on top of the constant load
        self.disturbance: Callable[[float], float] | None = None
        self.reset()

    def reset(self) -> None:
        self.x = self.p.x0
        self.v = self.p.v0
        self.t = 0.0
        self.friction_force = 0.0
        self.friction.reset(self.v)

    def anchor(self) -> float:
        return self.y0 + self.vy * self.t

    def spring_force(self) -> float:
        return self.k * (self.y0 + self.vy * self.t - self.x) if self.k else 0.0

    def external_force(self, torque: float) -> float:
        spring = self.k * (self.y0 + self.vy * self.t - self.x) if self.k else 0.0  # spring_force()
        if self.disturbance is not None:
            return torque + spring + self.load + self.disturbance(self.t)
        return torque + spring + self.load

    def step(self, torque: float, h: float) -> None:
        # symplectic Euler: the friction model gives v(t+h), position follows with the new velocity
        v1, f = self.friction.step(self.v, self.external_force(torque), self.m, h)
        self.x += h * v1
        self.v = v1
        self.t += h
        self.friction_force = f

    def advance(self, torque: float, h: float, n: int, f_sum: float) -> float:
        """``n`` of :meth:`step` with the torque held; returns ``f_sum`` plus each step's friction force.

        Without a spring or a time-varying load the external force is the same at every step, and the
        friction model runs all n steps in one call (:meth:`FrictionModel.advance`: the same arithmetic
        as n calls of ``step``, bit for bit); otherwise it is :meth:`step`, n times."""
        if n <= 0:
            return f_sum
        if self.k or self.disturbance is not None:
            for _ in range(n):
                self.step(torque, h)
                f_sum += self.friction_force
            return f_sum
        return self.advance_free(self.external_force(torque), h, n, f_sum)

    def advance_free(self, f_ext: float, h: float, n: int, f_sum: float) -> float:
        """:meth:`advance` of a body without a spring or a time-varying load, whose external force
        ``f_ext`` (``external_force(torque)``) is then the same at every step."""
        if n <= 0:
            return f_sum
        self.x, self.v, self.friction_force, f_sum = self.friction.advance(self.x, self.v, f_ext, self.m, h, n, f_sum)
        # summed step by step, as ``step`` does (t is compared with event times): t + h + h + ..., in C
        self.t = _reduce(_add, _repeat(h, n), self.t)
        return f_sum
