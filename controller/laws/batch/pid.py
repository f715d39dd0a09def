"""The PID of controller/laws/pid.py over N parameter sets, operation for operation.

Structural choices (anti-windup kind, actuator-output source, feedback signal, derivative form,
integral action on or off) must be shared by the batch; gains, filter, limits, Tt and the deadzone
width are arrays.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from controller.laws.batch.base import BatchLaw, BatchMeasurement, column, deadzone, same, sat, sign
from controller.laws.pid import PID


class BatchPID(BatchLaw):
    def __init__(self, laws: Sequence[PID]) -> None:
        super().__init__(float(same([law.dt for law in laws], "dt")), len(laws))  # type: ignore[arg-type]
        self.antiwindup = same([law.antiwindup for law in laws], "controller.antiwindup")
        self.source = same([law.source for law in laws], "controller.source")
        self.feedback = same([law.feedback for law in laws], "controller.feedback")
        self.derivative = same([law.derivative for law in laws], "controller.derivative")
        self.has_integral = same([law.has_integral for law in laws], "integral action (Ti finite)")
        self.K, self.Td, self.b, self.c = (column(laws, k) for k in ("K", "Td", "b", "c"))
        self.bi, self.ad, self.bd, self.ao = (column(laws, k) for k in ("bi", "ad", "bd", "ao"))
        self.u_min, self.u_max, self.u_ff = (column(laws, k) for k in ("u_min", "u_max", "u_ff"))
        self.eta = column(laws, "eta")
        self.reset()

    def reset(self) -> None:
        n = self.n
        self.I = np.zeros(n)
        self.D = np.zeros(n)
        self._last: tuple[np.ndarray, np.ndarray] | None = None
        self._pending: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        zero = np.zeros(n)
        self._sig = dict.fromkeys(("e", "P", "I", "D", "u_ff", "v", "u"), zero)

    def update(self, reference: np.ndarray, meas: BatchMeasurement, u_ff: np.ndarray | None = None) -> np.ndarray:
        r = reference
        y = meas.position if self.feedback == "position" else meas.velocity
        if self._pending is not None:
            increment, v_prev, u_model = self._pending
            if self.source == "applied":
                u_prev, limited = meas.applied_torque, meas.saturated
            else:
                u_prev, limited = u_model, u_model != v_prev
            self._integrate(increment, v_prev, u_prev, limited)
        if self._last is None:
            self._last = (r, y)
        r_old, y_old = self._last
        P = self.K * (self.b * r - y)
        if self.derivative == "filter":
            self.D = self.ad * self.D + self.bd * ((self.c * r - y) - (self.c * r_old - y_old))
        else:
            self.D = self.K * self.Td * (self.c * (r - r_old) / self.dt - meas.velocity)
        ff = self.u_ff if u_ff is None else u_ff
        v = P + self.I + self.D + ff
        u = sat(v, self.u_min, self.u_max)
        e = r - y
        self._pending = (self.bi * deadzone(e, self.eta), v, u)
        self._last = (r, y)
        self._sig = {"e": e, "P": P, "I": self.I, "D": self.D, "u_ff": ff, "v": v, "u": u}
        return u

    def _integrate(self, increment: np.ndarray, v: np.ndarray, u: np.ndarray, limited: np.ndarray) -> None:
        if not self.has_integral:
            return
        if self.antiwindup == "tracking":
            self.I = self.I + increment + self.ao * (u - v)
        elif self.antiwindup == "clamping":
            keep = ~limited | (sign(increment) != sign(v - u))
            self.I = np.where(keep, self.I + increment, self.I)
        else:
            self.I = self.I + increment

    def signals(self) -> dict[str, np.ndarray]:
        return dict(self._sig)
