"""Cascade: a position PID (outer) whose output is the velocity reference of a velocity PID (inner).

Anti-windup of the outer loop (docs/theory.md §aw-cascade) while the inner loop saturates:
- ``conditional``: the outer integrator is not updated for a sample on which the inner loop saturated;
- ``tracking``: the outer PID tracks the inner set-point that was actually achievable,
  r_ach = r_v + (u_act - v_inner) / (K_inner b_inner), the set-point that would have put the inner
  output exactly at what the drive applied (Hanus' conditioned set-point). The outer's own
  anti-windup (tracking or clamping) then uses r_ach in place of its output;
- ``none``: the outer loop sees only its own output limits.
The outer loop's anti-windup always works on its own output (the velocity reference) with its own
limits, never on the drive's torque.
"""

from __future__ import annotations

from typing import Annotated

from controller.laws.base import ControlLaw, Measurement
from controller.laws.params import choice, validated
from controller.laws.pid import PID

ANTIWINDUP = ("none", "conditional", "tracking")


class Cascade(ControlLaw):
    name = "cascade"

    def __init__(
        self,
        outer: PID,
        inner: PID,
        antiwindup: Annotated[
            str,
            choice(
                ANTIWINDUP,
                "outer loop while the inner saturates: hold its integrator, track the achievable set-point, or none",
            ),
        ] = "conditional",
    ) -> None:
        super().__init__(outer.dt)
        if inner.dt != outer.dt:
            raise ValueError(f"inner.dt: must equal outer.dt = {outer.dt!r}, got {inner.dt!r}")
        if outer.feedback != "position":
            raise ValueError(f"outer.feedback: must be 'position', got {outer.feedback!r}")
        if inner.feedback != "velocity":
            raise ValueError(f"inner.feedback: must be 'velocity', got {inner.feedback!r}")
        self.antiwindup = validated(Cascade, locals())["antiwindup"]
        if antiwindup == "tracking":
            if outer.antiwindup == "none":
                raise ValueError(
                    "outer.antiwindup: must be 'tracking' or 'clamping' for cascade antiwindup = 'tracking', got 'none'"
                )
            if inner.K * inner.b == 0.0:
                raise ValueError(f"inner.K: K*b must be nonzero for cascade tracking, got K={inner.K!r}, b={inner.b!r}")
        self.outer, self.inner = outer, inner
        self.reset()

    def reset(self) -> None:
        self.outer.reset()
        self.inner.reset()
        self._prev: tuple[float, float, float] | None = None  # outer u, inner v, inner sat model(v)
        self._sig = self._collect(0.0, 0.0)

    def update(self, reference: float, meas: Measurement) -> float:
        hold, track = False, None
        if self._prev is not None:
            r_v, v_in, u_in_model = self._prev
            u_act, inner_saturated = self.inner.actuator.output(meas, v_in, u_in_model)
            track = r_v  # the outer loop's own (limited) output
            if self.antiwindup == "conditional":
                hold = inner_saturated
            elif self.antiwindup == "tracking":
                track = r_v + (u_act - v_in) / (self.inner.K * self.inner.b)
        r_v = self.outer.update(reference, meas, u_track=track, hold=hold)
        u = self.inner.update(r_v, meas)
        inner_sig = self.inner.signals()
        self._prev = (r_v, inner_sig["v"], inner_sig["u"])
        self._sig = self._collect(u, r_v)
        return u

    def _collect(self, u: float, v_ref: float) -> dict[str, float]:
        return {
            **{f"outer.{k}": x for k, x in self.outer.signals().items()},
            **{f"inner.{k}": x for k, x in self.inner.signals().items()},
            "u": u,
            "v_ref": v_ref,
        }

    def signals(self) -> dict[str, float]:
        return dict(self._sig)
