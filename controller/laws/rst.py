"""Polynomial (RST) controller with anti-windup (docs/theory.md §aw-rst), coefficients in the delay operator q^-1:

    R(q^-1) u = T(q^-1) r - S(q^-1) y                      plain controller
    Aaw v = T r - S y + (Aaw - R) u_act,   u = sat(v)       anti-windup form

R and Aaw are monic (leading 1) of the same length, so Aaw - R has no q^0 term: the feedback from the
actuator output is strictly causal (no algebraic loop). Aaw = Ao (observer polynomial) is the usual
choice; Aaw = R (the default) means no anti-windup. While saturated the controller's poles are the
roots of Aaw. Past actuator outputs come from the drive (applied torque, one sample late) or the law's
own saturation model.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from typing import Annotated

import numpy as np

from controller.laws.actuator import APPLIED, NO_LOWER, NO_UPPER, ActuatorOutput, Limit, Source
from controller.laws.base import POSITION, ControlLaw, Feedback, Measurement
from controller.laws.params import anything, validated


def _coeffs(name: str, value: Sequence[float], min_length: int = 1) -> np.ndarray:
    out = np.asarray(value, dtype=float).reshape(-1)
    if out.size < min_length or not np.all(np.isfinite(out)):
        raise ValueError(f"{name}: expected at least {min_length} finite coefficients, got {list(value)!r}")
    return out


class RST(ControlLaw):
    name = "rst"

    def __init__(
        self,
        dt: float,
        R: Annotated[Sequence[float], anything("-", "R(q^-1): coefficients of u, leading one nonzero")],
        S: Annotated[Sequence[float], anything("-", "S(q^-1): coefficients of y")],
        T: Annotated[Sequence[float], anything("-", "T(q^-1): coefficients of r")],
        Aaw: Annotated[
            Sequence[float] | None,
            anything("-", "anti-windup polynomial, monic, as long as R; None: R (no anti-windup)"),
        ] = None,
        *,
        source: Source = APPLIED,
        u_min: Limit = NO_LOWER,
        u_max: Limit = NO_UPPER,
        feedback: Feedback = POSITION,
    ) -> None:
        super().__init__(dt)
        p = validated(RST, locals())
        R_ = _coeffs("R", R)
        if R_[0] == 0.0:
            raise ValueError(f"R: the leading coefficient must be nonzero (causal), got {list(R)!r}")
        # normalise so that R is monic
        self.R = R_ / R_[0]
        self.S = _coeffs("S", S) / R_[0]
        self.T = _coeffs("T", T) / R_[0]
        if Aaw is None:
            self.Aaw = self.R.copy()
        else:
            A = _coeffs("Aaw", Aaw)
            if A.size != self.R.size or A[0] != 1.0:
                raise ValueError(f"Aaw: must be monic with {self.R.size} coefficients like R, got {list(Aaw)!r}")
            self.Aaw = A
        self.AmR = self.Aaw - self.R  # AmR[0] == 0: strictly causal feedback from u
        self.feedback = p["feedback"]
        self.actuator = ActuatorOutput(p["source"], p["u_min"], p["u_max"])
        self.reset()

    @property
    def source(self) -> str:
        return self.actuator.source

    def set_limits(self, u_min: float, u_max: float) -> None:
        self.actuator.set_limits(u_min, u_max)

    def reset(self) -> None:
        nR = self.R.size - 1
        self._r = deque([0.0] * self.T.size, maxlen=self.T.size)  # r_k, r_{k-1}, ...
        self._y = deque([0.0] * self.S.size, maxlen=self.S.size)
        self._v = deque([0.0] * nR, maxlen=max(nR, 1))  # v_{k-1}, v_{k-2}, ...
        self._u = deque([0.0] * nR, maxlen=max(nR, 1))  # u_act_{k-1}, ...
        self._u_model_prev = 0.0
        self._v_now = 0.0  # v of the previous sample (read only once started)
        self._started = False
        self._sig = {"v": 0.0, "u": 0.0}

    def update(self, reference: float, meas: Measurement) -> float:
        y = meas.position if self.feedback == "position" else meas.velocity
        nR = self.R.size - 1
        if self._started and nR > 0:
            u_act, _ = self.actuator.output(meas, self._v_now, self._u_model_prev)
            self._u.appendleft(u_act)
            self._v.appendleft(self._v_now)
        self._r.appendleft(reference)
        self._y.appendleft(y)
        v = float(self.T @ np.fromiter(self._r, float, self.T.size) - self.S @ np.fromiter(self._y, float, self.S.size))
        if nR > 0:
            past_v = np.fromiter(self._v, float, nR)
            past_u = np.fromiter(self._u, float, nR)
            v += float(-(self.Aaw[1:] @ past_v) + self.AmR[1:] @ past_u)
        u = self.actuator.limit(v)
        self._v_now, self._u_model_prev, self._started = v, u, True
        self._sig = {"v": v, "u": u}
        return u

    def signals(self) -> dict[str, float]:
        return dict(self._sig)
