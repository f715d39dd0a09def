"""General discrete state-space controller with observer-form anti-windup (docs/theory.md §aw-observer):

    v = C xc + D y + E r,   u = sat(v)
    xc(k+1) = F xc + G y + H r + K (u_act - v) = (F - K C) xc + (G - K D) y + (H - K E) r + K u_act

Unchanged input-output behaviour while unsaturated; while saturated the controller's poles are
eig(F0) = eig(F - K C), chosen by pole placement. K = 0 means no anti-windup. The actuator output
u_act of sample k is the drive's applied torque (read at k+1) or the law's own saturation model, so the
state update of sample k is finished at sample k+1.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Annotated, Any

import numpy as np

from controller.laws.actuator import APPLIED, NO_LOWER, NO_UPPER, ActuatorOutput, Limit, Source
from controller.laws.base import POSITION, ControlLaw, Feedback, Measurement
from controller.laws.params import anything, number, validated
from controller.laws.placement import check_monic, observer_gain, poly_from_roots


def as_vector(name: str, value: Sequence[float] | np.ndarray, n: int) -> np.ndarray:
    out = np.asarray(value, dtype=float).reshape(-1)
    if out.shape != (n,) or not np.all(np.isfinite(out)):
        raise ValueError(f"{name}: expected {n} finite numbers, got {np.asarray(value).tolist()!r}")
    return out


def as_square(name: str, value: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
    out = np.atleast_2d(np.asarray(value, dtype=float))
    if out.ndim != 2 or out.shape[0] != out.shape[1] or not np.all(np.isfinite(out)):
        raise ValueError(f"{name}: expected a square matrix of finite numbers, got {np.asarray(value).tolist()!r}")
    return out


def antiwindup_gain(
    F: np.ndarray,
    C: np.ndarray,
    *,
    gain: Sequence[float] | None = None,
    poles: Sequence[complex] | None = None,
    poly: Sequence[float] | None = None,
) -> np.ndarray:
    """K from exactly one of: the gain itself, the eigenvalues of F - K C, or their polynomial."""
    n = F.shape[0]
    given = [x is not None for x in (gain, poles, poly)]
    if sum(given) > 1:
        raise ValueError("aw_gain: give at most one of aw_gain, aw_poles, aw_poly")
    if gain is not None:
        return as_vector("aw_gain", gain, n)
    if poles is not None:
        if len(poles) != n:
            raise ValueError(f"aw_poles: expected {n} eigenvalues, got {list(poles)!r}")
        return observer_gain(F, C, poly_from_roots(poles))
    if poly is not None:
        return observer_gain(F, C, check_monic("aw_poly", poly, n))
    return np.zeros(n)


class StateSpaceController(ControlLaw):
    name = "statespace"

    def __init__(
        self,
        dt: float,
        F: Annotated[Any, anything("-", "controller dynamics (n x n)")],
        G: Annotated[Any, anything("-", "input vector of the measurement y (n)")],
        C: Annotated[Any, anything("-", "output row (n)")],
        D: Annotated[float, number("-", "feedthrough of y")] = 0.0,
        H: Annotated[Any, anything("-", "input vector of the reference r (n); None: zero")] = None,
        E: Annotated[float, number("-", "feedthrough of r")] = 0.0,
        *,
        aw_gain: Annotated[Any, anything("-", "anti-windup gain K (n)")] = None,
        aw_poles: Annotated[Any, anything("-", "eigenvalues of F - K C (n), K by placement")] = None,
        aw_poly: Annotated[Any, anything("-", "monic polynomial [1, a1, ..., an] of F - K C")] = None,
        source: Source = APPLIED,
        u_min: Limit = NO_LOWER,
        u_max: Limit = NO_UPPER,
        feedback: Feedback = POSITION,
    ) -> None:
        super().__init__(dt)
        p = validated(StateSpaceController, locals())
        self.F = as_square("F", F)
        n = self.F.shape[0]
        self.G = as_vector("G", G, n)
        self.C = as_vector("C", C, n)
        self.H = np.zeros(n) if H is None else as_vector("H", H, n)
        self.D, self.E = p["D"], p["E"]
        self.K = antiwindup_gain(self.F, self.C, gain=aw_gain, poles=aw_poles, poly=aw_poly)
        self.feedback = p["feedback"]
        self.actuator = ActuatorOutput(p["source"], p["u_min"], p["u_max"])
        self.reset()

    @property
    def source(self) -> str:
        return self.actuator.source

    @property
    def F0(self) -> np.ndarray:
        """The controller's dynamics while saturated."""
        return self.F - np.outer(self.K, self.C)

    def set_limits(self, u_min: float, u_max: float) -> None:
        self.actuator.set_limits(u_min, u_max)

    def reset(self) -> None:
        self.x = np.zeros(self.F.shape[0])
        self._pending: tuple[float, float, float, float] | None = None  # y, r, v, sat model(v)
        self._sig = {"v": 0.0, "u": 0.0, **{f"x{i}": 0.0 for i in range(self.x.size)}}

    def update(self, reference: float, meas: Measurement) -> float:
        y = meas.position if self.feedback == "position" else meas.velocity
        if self._pending is not None:
            y_p, r_p, v_p, u_model = self._pending
            u_act, _ = self.actuator.output(meas, v_p, u_model)
            self.x = self.F @ self.x + self.G * y_p + self.H * r_p + self.K * (u_act - v_p)
        v = float(self.C @ self.x) + self.D * y + self.E * reference
        u = self.actuator.limit(v)
        self._pending = (y, reference, v, u)
        self._sig = {"v": v, "u": u, **{f"x{i}": float(xi) for i, xi in enumerate(self.x)}}
        return u

    def signals(self) -> dict[str, float]:
        return dict(self._sig)
