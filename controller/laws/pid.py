"""Discrete PID in the Åström–Hägglund form (docs/theory.md §pid-discrete) with anti-windup.

    v = K (b r - y) + I + D + u_ff,   u = sat(v, u_min, u_max)
    D = ad D + bd ((c r - y) - (c r_old - y_old))            backward difference, filter N
    I(k) = I(k-1) + bi ehat(k-1) [+ ao (u_act(k-1) - v(k-1))]  forward difference: no feedthrough

Anti-windup: ``none``; ``tracking`` (back-calculation with time constant Tt, §aw-tracking); ``clamping``
(conditional integration on the total P + I + D + u_ff, §aw-clamping). The actuator output u_act of the
previous sample is the drive's applied torque or the law's saturation model (``source``, see
:mod:`controller.laws.actuator`, §aw-actuator-output); the integrator update of sample k-1 is finished at
sample k, when the drive has reported it.

Design choices against the known bugs of public PIDs (docs/theory.md §pid-discrete):
- no integral action (Ti = inf) means no tracking either, so P/PD cannot diverge;
- tracking is parameterised by Tt (ao = h/Tt), never by 1/K, so K = 0 is fine and K < 0 (reverse acting)
  works; clamping tests the sign of the integrator increment bi*e, which respects reverse action;
- anti-windup acts on the saturation of the total output, not on the I term alone;
- gain and set-point-weight changes are bumpless (set_K, set_b); limits can change at run time.
"""

from __future__ import annotations

import math
from typing import Annotated

from controller.laws.actuator import APPLIED, NO_LOWER, NO_UPPER, SOURCES, ActuatorOutput, Limit, Source
from controller.laws.base import FEEDBACK, POSITION, ControlLaw, Feedback, Measurement
from controller.laws.checks import sign
from controller.laws.params import checked, choice, number, validated

ANTIWINDUP = ("none", "tracking", "clamping")
SIGNALS = ("e", "P", "I", "D", "u_ff", "v", "u")  # signals(), in this order
_isfinite = math.isfinite
DERIVATIVE = ("filter", "velocity")
__all__ = ["ANTIWINDUP", "DERIVATIVE", "FEEDBACK", "PID", "SOURCES", "default_Tt"]


def default_Tt(Ti: float, Td: float) -> float:
    """The default tracking time sqrt(Ti Td) (§aw-tracking); Ti when there is no derivative action."""
    return math.sqrt(Ti * Td) if Td > 0 else Ti


class PID(ControlLaw):
    """PID on position (or velocity) with set-point weights, derivative filter and anti-windup.

    ``derivative="velocity"`` uses the measured velocity as dy/dt (no filter, no quantisation noise of a
    differenced encoder): D = K Td (c dr/dt - v_meas), with dr/dt by backward difference.
    """

    name = "pid"

    def __init__(
        self,
        dt: float,
        K: Annotated[float, number("N/m or Nm/rad", "proportional gain (negative: reverse acting)")],
        Ti: Annotated[float, number("s", "integral time; inf: no integral action", gt=0, allow_inf=True)] = math.inf,
        Td: Annotated[float, number("s", "derivative time", ge=0)] = 0.0,
        N: Annotated[
            float, number("-", "derivative filter: high-frequency gain limit K N; inf: no filter", gt=0, allow_inf=True)
        ] = 10.0,
        b: Annotated[float, number("-", "set-point weight of the proportional part")] = 1.0,
        c: Annotated[float, number("-", "set-point weight of the derivative part")] = 0.0,
        *,
        antiwindup: Annotated[
            str,
            choice(ANTIWINDUP, "anti-windup: none, tracking (back-calculation) or clamping (conditional integration)"),
        ] = "none",
        Tt: Annotated[
            float | None,
            number("s", "tracking time constant; None: sqrt(Ti Td), Ti if Td = 0", gt=0, allow_inf=True, optional=True),
        ] = None,
        source: Source = APPLIED,
        u_min: Limit = NO_LOWER,
        u_max: Limit = NO_UPPER,
        deadzone: Annotated[float, number("m or rad", "no integration while |e| <= deadzone", ge=0)] = 0.0,
        u_ff: Annotated[float, number("N or Nm", "constant feed-forward inside the limited sum")] = 0.0,
        feedback: Feedback = POSITION,
        derivative: Annotated[
            str, choice(DERIVATIVE, "derivative of the filtered error, or the measured velocity")
        ] = "filter",
    ) -> None:
        super().__init__(dt)
        p = validated(PID, locals())
        self.antiwindup, self.feedback, self.derivative = p["antiwindup"], p["feedback"], p["derivative"]
        self.actuator = ActuatorOutput(p["source"], p["u_min"], p["u_max"], model_needed=self.antiwindup != "none")
        self.K, self.Ti, self.Td, self.N, self.b, self.c = (p[k] for k in ("K", "Ti", "Td", "N", "b", "c"))
        self.eta, self.u_ff = p["deadzone"], p["u_ff"]
        self.Tt = default_Tt(self.Ti, self.Td) if p["Tt"] is None else p["Tt"]
        self._coefficients()
        self.reset()

    @property
    def source(self) -> str:
        return self.actuator.source

    @property
    def u_min(self) -> float:
        return self.actuator.u_min

    @property
    def u_max(self) -> float:
        return self.actuator.u_max

    # --- parameters -------------------------------------------------------------------------------

    def _coefficients(self) -> None:
        h = self.dt
        self.bi = self.K * h / self.Ti  # 0 for Ti = inf: no integral action
        if math.isinf(self.N):
            self.ad, self.bd = 0.0, self.K * self.Td / h
        else:
            self.ad = self.Td / (self.Td + self.N * h)
            self.bd = self.K * self.Td * self.N / (self.Td + self.N * h)
        # No tracking without an integrator (DiscretePIDs.jl #4): the I state would integrate u - v forever.
        self.ao = self.dt / self.Tt if math.isfinite(self.Ti) else 0.0

    @property
    def has_integral(self) -> bool:
        return math.isfinite(self.Ti)

    def set_K(self, K: float) -> None:
        """Change the gain without a bump in v: move the change of the P part into the integrator."""
        K = checked(PID, "K", K)
        if self._last is not None:
            r, y = self._last
            self.I += (self.K - K) * (self.b * r - y)
        self.K = K
        self._coefficients()

    def set_b(self, b: float) -> None:
        b = checked(PID, "b", b)
        if self._last is not None:
            self.I += self.K * (self.b - b) * self._last[0]
        self.b = b

    def set_Ti(self, Ti: float) -> None:
        """I is kept in output units, so changing Ti is bumpless by itself."""
        self.Ti = checked(PID, "Ti", Ti)
        self._coefficients()

    def set_Td(self, Td: float, N: float | None = None) -> None:
        self.Td = checked(PID, "Td", Td)
        if N is not None:
            self.N = checked(PID, "N", N)
        self._coefficients()

    def set_Tt(self, Tt: float) -> None:
        self.Tt = checked(PID, "Tt", Tt)
        self._coefficients()

    def set_limits(self, u_min: float, u_max: float) -> None:
        """New output limits (and saturation model), effective from the next update."""
        self.actuator.set_limits(u_min, u_max)

    # --- the law ----------------------------------------------------------------------------------

    def reset(self) -> None:
        self.I = 0.0
        self.D = 0.0
        self._last: tuple[float, float] | None = None  # (r, y) of the previous sample
        # (integrator increment, v, sat model(v)) of the previous sample, finished at the next update
        self._pending: tuple[float, float, float] | None = None
        # every signal from the start: the logger takes the signal names before the first sample
        self._values: tuple[float, ...] = (0.0,) * len(SIGNALS)

    def measured(self, meas: Measurement) -> float:
        return meas.position if self.feedback == "position" else meas.velocity

    def update(
        self,
        reference: float,
        meas: Measurement,
        u_ff: float | None = None,
        *,
        u_track: float | None = None,
        hold: bool = False,
    ) -> float:
        """One sample. Optional extras for composite laws:

        u_ff    -- feed-forward added inside the limited sum (defaults to the constant ``u_ff``)
        u_track -- the realised value of the previous output, overriding ``source`` (cascade tracking)
        hold    -- do not integrate the previous sample (conditional integration driven from outside)
        """
        r = reference
        # measured(), actuator.output(), _integrate(), actuator.limit() and deadzone() written out: the
        # same operations on the same values, without a call each per sample
        y = meas.position if self.feedback == "position" else meas.velocity
        pending = self._pending
        if pending is not None:
            increment, v_prev, u_model = pending
            if u_track is not None:
                u_prev, limited = u_track, u_track != v_prev
            elif self.actuator.source == "applied":
                u_prev, limited = meas.applied_torque, meas.saturated
            else:
                u_prev, limited = u_model, u_model != v_prev
            if not hold and _isfinite(self.Ti):  # has_integral
                antiwindup = self.antiwindup
                if antiwindup == "tracking":
                    self.I = self.I + increment + self.ao * (u_prev - v_prev)
                elif antiwindup == "clamping":
                    # Integrate unless saturated and the increment would push further into the limit.
                    if not limited or sign(increment) != sign(v_prev - u_prev):
                        self.I = self.I + increment
                else:
                    self.I = self.I + increment
        last = self._last
        if last is None:
            last = (r, y)  # no derivative kick on the first sample
        r_old, y_old = last
        K = self.K
        P = K * (self.b * r - y)
        if self.derivative == "filter":
            c = self.c
            self.D = D = self.ad * self.D + self.bd * ((c * r - y) - (c * r_old - y_old))
        else:
            self.D = D = K * self.Td * (self.c * (r - r_old) / self.dt - meas.velocity)
        ff = self.u_ff if u_ff is None else u_ff
        v = P + self.I + D + ff
        act = self.actuator
        lo, hi = act.u_min, act.u_max
        u = hi if v > hi else lo if v < lo else v  # sat(v, lo, hi)
        e = r - y
        eta = self.eta
        self._pending = (self.bi * (e - eta if e > eta else e + eta if e < -eta else 0.0), v, u)
        self._last = (r, y)
        self._values = (e, P, self.I, D, ff, v, u)
        return u

    def _integrate(self, increment: float, v: float, u: float, limited: bool) -> None:
        if not self.has_integral:
            return
        if self.antiwindup == "tracking":
            self.I = self.I + increment + self.ao * (u - v)
        elif self.antiwindup == "clamping":
            # Integrate unless saturated and the increment would push further into the limit.
            if not limited or sign(increment) != sign(v - u):
                self.I = self.I + increment
        else:
            self.I = self.I + increment

    @property
    def saturated(self) -> bool:
        """The law's own output limit was active on the last sample."""
        return self._values[6] != self._values[5]

    def signals(self) -> dict[str, float]:
        return dict(zip(SIGNALS, self._values, strict=True))

    def signal_values(self, names: tuple[str, ...]) -> tuple[float, ...]:
        return self._values if names == SIGNALS else super().signal_values(names)
