"""State feedback with observer, optionally with integral action (docs/theory.md §aw-state-feedback).

    xhat(k+1) = Phi xhat + Gamma u_act + K (y - C xhat)      observer fed the SATURATED input
    v = L (Nx r - xhat) - q,   u = sat(v)                     q = Li xi: integral state in output units
    q(k+1) = q + Li h (y - r) + (h/Tt) (v - u_act)            tracking drives v toward u_act

``antiwindup``: ``tracking`` (as above), ``hold`` (q frozen on saturated samples) or ``none`` (the naive
implementation: observer fed the unsaturated v and no tracking; kept to show windup). u_act of sample k
comes from the drive (applied torque, read at k+1) or the law's own saturation model.
The plant model is (Phi, Gamma, C) discrete, or the exact ZOH double integrator m x'' = u.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Annotated, Any

import numpy as np

from controller.laws.actuator import APPLIED, NO_LOWER, NO_UPPER, ActuatorOutput, Limit, Source
from controller.laws.base import POSITION, ControlLaw, Feedback, Measurement
from controller.laws.params import anything, checked, choice, number, validated
from controller.laws.placement import feedback_gain, poly_from_roots
from controller.laws.statespace import as_square, as_vector

ANTIWINDUP = ("none", "tracking", "hold")


def double_integrator(
    dt: float, mass: Annotated[float, number("kg or kg m^2", "mass (inertia) of the model", gt=0)] = 1.0
) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH sampling of m x'' = u with state (x, v)."""
    mass = checked(double_integrator, "mass", mass)
    return np.array([[1.0, dt], [0.0, 1.0]]), np.array([dt * dt / (2 * mass), dt / mass])


def gains_by_placement(
    Phi: np.ndarray, Gamma: np.ndarray, C: np.ndarray, dt: float, poles: Sequence[complex], integral: bool
) -> tuple[np.ndarray, float]:
    """(L, Li) placing eig of the closed loop (augmented by xi(k+1) = xi + h (C x - r) if integral)."""
    n = Phi.shape[0]
    m = n + 1 if integral else n
    if len(poles) != m:
        raise ValueError(f"poles: expected {m} closed-loop eigenvalues, got {list(poles)!r}")
    if not integral:
        return feedback_gain(Phi, Gamma, poly_from_roots(poles)), 0.0
    Phi_a = np.block([[Phi, np.zeros((n, 1))], [dt * C[None, :], np.ones((1, 1))]])
    Gamma_a = np.concatenate([Gamma, [0.0]])
    La = feedback_gain(Phi_a, Gamma_a, poly_from_roots(poles))
    return La[:n], float(La[n])


class StateFeedbackObserver(ControlLaw):
    name = "state_feedback"

    def __init__(
        self,
        dt: float,
        Phi: Annotated[Any, anything("-", "plant model: state transition (n x n)")],
        Gamma: Annotated[Any, anything("-", "plant model: input vector (n)")],
        L: Annotated[Any, anything("-", "state feedback gain (n)")],
        K: Annotated[Any, anything("-", "observer gain (n)")],
        C: Annotated[Any, anything("-", "output row (n); None: [1, 0, ...]")] = None,
        *,
        Li: Annotated[float, number("-", "integral gain; 0: no integral action")] = 0.0,
        Nx: Annotated[Any, anything("-", "reference to state (n); None: [1, 0, ...]")] = None,
        antiwindup: Annotated[
            str, choice(ANTIWINDUP, "none (naive), tracking, or hold the integral state while saturated")
        ] = "tracking",
        Tt: Annotated[
            float, number("s", "tracking time constant of the integral state", gt=0, allow_inf=True)
        ] = math.inf,
        source: Source = APPLIED,
        u_min: Limit = NO_LOWER,
        u_max: Limit = NO_UPPER,
        feedback: Feedback = POSITION,
    ) -> None:
        super().__init__(dt)
        p = validated(StateFeedbackObserver, locals())
        self.Phi = as_square("Phi", Phi)
        n = self.Phi.shape[0]
        self.Gamma = as_vector("Gamma", Gamma, n)
        self.C = as_vector("C", np.eye(n)[0] if C is None else C, n)
        self.L = as_vector("L", L, n)
        self.K = as_vector("K", K, n)
        self.Nx = as_vector("Nx", np.eye(n)[0] if Nx is None else Nx, n)
        self.Li, self.antiwindup, self.Tt, self.feedback = p["Li"], p["antiwindup"], p["Tt"], p["feedback"]
        self.actuator = ActuatorOutput(p["source"], p["u_min"], p["u_max"])
        self.reset()

    @property
    def source(self) -> str:
        return self.actuator.source

    def set_limits(self, u_min: float, u_max: float) -> None:
        self.actuator.set_limits(u_min, u_max)

    def reset(self) -> None:
        self.x_hat = np.zeros(self.Phi.shape[0])
        self.q = 0.0
        self._pending: tuple[float, float, float, float] | None = None  # y, r, v, sat model(v)
        self._sig = {"v": 0.0, "u": 0.0, "q": 0.0, **{f"x_hat{i}": 0.0 for i in range(self.x_hat.size)}}

    def update(self, reference: float, meas: Measurement) -> float:
        y = meas.position if self.feedback == "position" else meas.velocity
        if self._pending is not None:
            y_p, r_p, v_p, u_model = self._pending
            u_act, limited = self.actuator.output(meas, v_p, u_model)
            u_obs = v_p if self.antiwindup == "none" else u_act
            innovation = y_p - float(self.C @ self.x_hat)
            self.x_hat = self.Phi @ self.x_hat + self.Gamma * u_obs + self.K * innovation
            if self.Li != 0.0:  # no integrator, nothing to wind up
                q = self.q + self.Li * self.dt * (y_p - r_p)
                if self.antiwindup == "tracking":
                    q = q + self.dt / self.Tt * (v_p - u_act)
                elif self.antiwindup == "hold" and limited:
                    q = self.q
                self.q = q
        v = float(self.L @ (self.Nx * reference - self.x_hat)) - self.q
        u = self.actuator.limit(v)
        self._pending = (y, reference, v, u)
        self._sig = {"v": v, "u": u, "q": self.q, **{f"x_hat{i}": float(xi) for i, xi in enumerate(self.x_hat)}}
        return u

    def signals(self) -> dict[str, float]:
        return dict(self._sig)
