"""Emulated mechanics of one axis: inertia, optional spring to a moving anchor, constant load, friction.

SI units inside (kg, m, N for a linear axis; kg m^2, rad, Nm for a rotary one: the equations are
the same). The friction model owns the velocity update so that stick holds v at exactly zero.
Pure math: no bus, no clock, no logging.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from plant_emulator.friction.base import FrictionModel


@dataclass(frozen=True, slots=True)
class MechanicsParams:
    inertia: float = 1.0            #: mass [kg] or inertia [kg m^2]
    spring_stiffness: float = 0.0   #: k of a spring from the body to the anchor [N/m]
    anchor_position: float = 0.0    #: anchor position at t = 0 [m]
    anchor_velocity: float = 0.0    #: the anchor moves at this speed (the lecture's pulled spring) [m/s]
    load_force: float = 0.0         #: constant external force, e.g. gravity on a vertical axis [N]
    x0: float = 0.0
    v0: float = 0.0

    def __post_init__(self) -> None:
        if not self.inertia > 0:
            raise ValueError(f"plant.inertia: must be > 0, got {self.inertia!r}")
        if not self.spring_stiffness >= 0:
            raise ValueError(f"plant.spring.stiffness: must be >= 0, got {self.spring_stiffness!r}")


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
        if self.disturbance is not None:
            return torque + self.spring_force() + self.load + self.disturbance(self.t)
        return torque + self.spring_force() + self.load

    def step(self, torque: float, h: float) -> None:
        # symplectic Euler: the friction model gives v(t+h), position follows with the new velocity
        v1, f = self.friction.step(self.v, self.external_force(torque), self.m, h)
        self.x += h * v1
        self.v = v1
        self.t += h
        self.friction_force = f
