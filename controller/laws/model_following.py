"""State feedback with observer and a reference model, as on the lecture's slide (Åström and
Wittenmark, "Computer-Controlled Systems", 1997, ch. 4.6; Åström and Hägglund, "Advanced PID
Control", 2006, ch. 3.5 for the anti-windup):

    x_m(k+1) = Phi x_m + Gamma u_m,   u_m = sat_m(L_m (N r - x_m))    reference model: desired state x_m
                                                                      and the input u_m that produces it
    v = L (x_m - xhat) + u_m - q,   u = sat(v)                        feedback on the model error, plus
                                                                      feed-forward u_m (optional)
    xhat(k+1) = Phi xhat + Gamma u_act + K (y - C xhat)               observer fed the actuator OUTPUT
    q(k+1) = q + Li h (y - C x_m) + (h/Tt)(v - u_act)                 optional integral action + tracking

The model's own limit sat_m (``model_limit``) keeps the desired trajectory within what the actuator
can do, so the feedback only corrects deviations. u_act is the torque the drive reports it applied
(``source = "applied"``: the actuator output measured) or the law's own saturation model
(``source = "model"``, limits u_min/u_max: "a model of the saturation if sat(v) is not measurable").
``antiwindup = "none"`` feeds the observer the unsaturated v and does not track (the naive form).
"""

from __future__ import annotations

import math
from typing import Annotated, Any

import numpy as np

from controller.laws.actuator import APPLIED, NO_LOWER, NO_UPPER, ActuatorOutput, Limit, Source
from controller.laws.base import POSITION, ControlLaw, Feedback, Measurement
from controller.laws.checks import sat
from controller.laws.params import anything, choice, number, validated
from controller.laws.statespace import as_square, as_vector

ANTIWINDUP = ("none", "tracking", "hold")


class ModelFollowing(ControlLaw):
    name = "model_following"

    def __init__(
        self,
        dt: float,
        Phi: Annotated[Any, anything("-", "plant model: state transition (n x n)")],
        Gamma: Annotated[Any, anything("-", "plant model: input vector (n)")],
        L: Annotated[Any, anything("-", "state feedback gain (n)")],
        K: Annotated[Any, anything("-", "observer gain (n)")],
        Lm: Annotated[Any, anything("-", "reference model's own feedback gain (n)")],
        C: Annotated[Any, anything("-", "output row (n); None: [1, 0, ...]")] = None,
        *,
        N: Annotated[Any, anything("-", "reference to model state (n); None: [1, 0, ...]")] = None,
        Li: Annotated[float, number("-", "integral gain; 0: no integral action")] = 0.0,
        feedforward: Annotated[bool, anything("-", "add the model's input u_m to the feedback")] = True,
        model_limit: Annotated[
            float, number("N or Nm", "|u_m| <= this (the model respects the actuator)", gt=0, allow_inf=True)
        ] = math.inf,
        antiwindup: Annotated[
            str, choice(ANTIWINDUP, "none (observer fed v), tracking, or hold the integral state while saturated")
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
        p = validated(ModelFollowing, locals())
        self.Phi = as_square("Phi", Phi)
        n = self.Phi.shape[0]
        self.Gamma = as_vector("Gamma", Gamma, n)
        self.C = as_vector("C", np.eye(n)[0] if C is None else C, n)
        self.L = as_vector("L", L, n)
        self.K = as_vector("K", K, n)
        self.Lm = as_vector("Lm", Lm, n)
        self.N = as_vector("N", np.eye(n)[0] if N is None else N, n)
        self.Li, self.feedforward, self.model_limit = p["Li"], bool(p["feedforward"]), p["model_limit"]
        self.antiwindup, self.Tt, self.feedback = p["antiwindup"], p["Tt"], p["feedback"]
        self.actuator = ActuatorOutput(p["source"], p["u_min"], p["u_max"])
        self.reset()

    @property
    def source(self) -> str:
        return self.actuator.source

    def set_limits(self, u_min: float, u_max: float) -> None:
        self.actuator.set_limits(u_min, u_max)

    def reset(self) -> None:
        n = self.Phi.shape[0]
        self.x_hat = np.zeros(n)
        self.x_m = np.zeros(n)
        self.q = 0.0
        self._pending: tuple[float, float, float, float] | None = None  # y, C x_m, v, sat model(v)
        self._sig = {
            "v": 0.0,
            "u": 0.0,
            "u_m": 0.0,
            "q": 0.0,
            **{f"x_m{i}": 0.0 for i in range(n)},
            **{f"x_hat{i}": 0.0 for i in range(n)},
        }

    def update(self, reference: float, meas: Measurement) -> float:
        y = meas.position if self.feedback == "position" else meas.velocity
        if self._pending is not None:
            y_p, ym_p, v_p, u_model = self._pending
            u_act, limited = self.actuator.output(meas, v_p, u_model)
            u_obs = v_p if self.antiwindup == "none" else u_act
            self.x_hat = self.Phi @ self.x_hat + self.Gamma * u_obs + self.K * (y_p - float(self.C @ self.x_hat))
            if self.Li != 0.0:
                q = self.q + self.Li * self.dt * (y_p - ym_p)
                if self.antiwindup == "tracking":
                    q = q + self.dt / self.Tt * (v_p - u_act)
                elif self.antiwindup == "hold" and limited:
                    q = self.q
                self.q = q
        u_m = sat(float(self.Lm @ (self.N * reference - self.x_m)), -self.model_limit, self.model_limit)
        v = float(self.L @ (self.x_m - self.x_hat)) + (u_m if self.feedforward else 0.0) - self.q
        u = self.actuator.limit(v)
        self._pending = (y, float(self.C @ self.x_m), v, u)
        self._sig = {
            "v": v,
            "u": u,
            "u_m": u_m,
            "q": self.q,
            **{f"x_m{i}": float(x) for i, x in enumerate(self.x_m)},
            **{f"x_hat{i}": float(x) for i, x in enumerate(self.x_hat)},
        }
        self.x_m = self.Phi @ self.x_m + self.Gamma * u_m  # the model moves on by itself
        return u

    def signals(self) -> dict[str, float]:
        return dict(self._sig)
