"""The observer and integral state of the state-feedback laws, written out for the equation tests
(docs/theory.md §aw-state-feedback; test_state_feedback_equations, test_model_following_equations).

xhat(k+1) = Phi xhat + Gamma u + K (y - C xhat), the naive form (antiwindup "none") feeding v instead
of u; q(k+1) = q + Li h e + (h/Tt)(v - u) (tracking), or q held on a saturated sample (hold), e being
the law's integral error (y - r for state feedback, y - C x_m for model following).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.laws.base import Measurement


def meas(y: float, v: float = 0.0) -> Measurement:
    return Measurement(t=0.0, position=y, velocity=v, applied_torque=0.0, saturated=False)


@dataclass(frozen=True)
class ObserverAndIntegral:
    Phi: np.ndarray
    Gamma: np.ndarray
    K: np.ndarray
    C: np.ndarray
    Li: float
    h: float
    Tt: float
    antiwindup: str

    def step(self, xhat: np.ndarray, q: float, *, y: float, e: float, v: float, u: float) -> tuple[np.ndarray, float]:
        """(xhat, q) one period on, from the previous period's output y, integral error e, v and u."""
        xhat = self.Phi @ xhat + self.Gamma * (v if self.antiwindup == "none" else u) + self.K * (y - self.C @ xhat)
        if self.Li:
            q_new = q + self.Li * self.h * e
            if self.antiwindup == "tracking":
                q_new += self.h / self.Tt * (v - u)
            elif self.antiwindup == "hold" and u != v:
                q_new = q
            q = q_new
        return xhat, q
