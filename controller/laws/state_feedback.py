"""State feedback with observer, optionally with integral action (reference C.5, the lecture exercise).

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

import numpy as np

from controller.laws.base import ControlLaw, Measurement
from controller.laws.checks import check_choice, check_limits, check_number, sat
from controller.laws.pid import FEEDBACK, SOURCES
from controller.laws.placement import feedback_gain, poly_from_roots
from controller.laws.statespace import as_square, as_vector

ANTIWINDUP = ("none", "tracking", "hold")


def double_integrator(dt: float, mass: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact ZOH sampling of m x'' = u with state (x, v)."""
    mass = check_number("mass", mass, min=0.0, min_exclusive=True)
    return np.array([[1.0, dt], [0.0, 1.0]]), np.array([dt * dt / (2 * mass), dt / mass])


def gains_by_placement(Phi: np.ndarray, Gamma: np.ndarray, C: np.ndarray, dt: float,
                       poles: Sequence[complex], integral: bool) -> tuple[np.ndarray, float]:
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

    def __init__(self, dt: float, Phi, Gamma, L, K, C=None, *, Li: float = 0.0, Nx=None,
                 antiwindup: str = "tracking", Tt: float = math.inf, source: str = "applied",
                 u_min: float = -math.inf, u_max: float = math.inf, feedback: str = "position") -> None:
        super().__init__(dt)
        self.Phi = as_square("Phi", Phi)
        n = self.Phi.shape[0]
        self.Gamma = as_vector("Gamma", Gamma, n)
        self.C = as_vector("C", np.eye(n)[0] if C is None else C, n)
        self.L = as_vector("L", L, n)
        self.K = as_vector("K", K, n)
        self.Nx = as_vector("Nx", np.eye(n)[0] if Nx is None else Nx, n)
        self.Li = check_number("Li", Li)
        self.antiwindup = check_choice("antiwindup", antiwindup, ANTIWINDUP)
        self.Tt = check_number("Tt", Tt, min=0.0, min_exclusive=True, allow_inf=True)
        self.source = check_choice("source", source, SOURCES)
        self.feedback = check_choice("feedback", feedback, FEEDBACK)
        self.u_min, self.u_max = check_limits(u_min, u_max)
        self.reset()

    def set_limits(self, u_min: float, u_max: float) -> None:
        self.u_min, self.u_max = check_limits(u_min, u_max)

    def reset(self) -> None:
        self.x_hat = np.zeros(self.Phi.shape[0])
        self.q = 0.0
        self._pending: tuple[float, float, float, float] | None = None  # y, r, v, sat model(v)
        self._sig = {"v": 0.0, "u": 0.0, "q": 0.0, **{f"x_hat{i}": 0.0 for i in range(self.x_hat.size)}}

    def update(self, reference: float, meas: Measurement) -> float:
        y = meas.position if self.feedback == "position" else meas.velocity
        if self._pending is not None:
            y_p, r_p, v_p, u_model = self._pending
            if self.source == "applied":  # the drive's flag: its reported torque is quantised
                u_act, limited = meas.applied_torque, meas.saturated
            else:
                u_act, limited = u_model, u_model != v_p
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
        u = sat(v, self.u_min, self.u_max)
        self._pending = (y, reference, v, u)
        self._sig = {"v": v, "u": u, "q": self.q,
                     **{f"x_hat{i}": float(xi) for i, xi in enumerate(self.x_hat)}}
        return u

    def signals(self) -> dict[str, float]:
        return dict(self._sig)
