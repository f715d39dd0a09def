"""The controller of the rig: one period of the control law on the drive's feedback.

The profile's master side turns the drive's frames into a :class:`~hil.wire.profile.Feedback` in SI
units and the command back into frames; this node sees only what the bus carried, whatever the mode
and whatever the protocol.
"""

from __future__ import annotations

import math

from controller.laws.base import Measurement
from controller.laws.registry import build_law
from controller.reference import build_reference
from hil.config import Section
from hil.log.trace import Trace
from hil.scenario import Scenario
from hil.wire.profile import Feedback

CONTROLLER_COLUMNS = (
    "t",
    "reference",
    "position",
    "velocity",
    "command",
    "applied",
    "saturated",
    "drive_state",
    "fault_watchdog",
    "rejected",
    "clamped",
)


_NAN = math.nan
_isfinite = math.isfinite


class ControlError(RuntimeError):
    """The control law produced something that must never reach a drive."""


class ControllerNode:
    def __init__(self, scn: Scenario, torque_range: tuple[float, float]) -> None:
        """``torque_range``: what the wire can carry (the profile's); commands beyond it are clamped."""
        self.scn = scn
        self.dt = scn.dt
        self.law = build_law(Section(scn.controller, "controller"), scn.dt)
        self.reference = build_reference(Section(scn.reference, "reference"))
        self.signal_names = tuple(self.law.signals())
        self.trace = Trace(
            CONTROLLER_COLUMNS + tuple(f"law_{n}" for n in self.signal_names),
            capacity=scn.cycles + 1,
            limit=scn.cycles + 1,
        )
        self.torque_lo, self.torque_hi = torque_range
        self.clamped = 0
        # the cycle's row by position (the loop's path: no dict per cycle)
        self._write_row = self.trace.writer(CONTROLLER_COLUMNS + tuple(f"law_{n}" for n in self.signal_names))

    def measurement(self, cycle: int, fb: Feedback) -> Measurement:
        applied = math.nan if fb.applied_torque is None else fb.applied_torque
        return Measurement(
            t=cycle * self.dt,
            position=fb.position,
            velocity=fb.velocity,
            applied_torque=applied,
            saturated=bool(fb.saturated),
        )

    def compute(self, cycle: int, fb: Feedback) -> float:
        """The torque command for this cycle (within the wire's range); records the cycle's row."""
        t = cycle * self.dt
        applied = fb.applied_torque
        if applied is None:
            applied = math.nan
        saturated = fb.saturated
        position, velocity = fb.position, fb.velocity
        meas = Measurement(t, position, velocity, applied, bool(saturated))  # as measurement()
        ref = self.reference(t)
        law = self.law
        u = law.update(ref, meas)
        if not _isfinite(u):
            raise ControlError(
                f"controller.law {self.scn.controller.get('law')!r} returned {u!r} "
                f"at cycle {cycle} (t = {meas.t:g} s); not sent to the drive"
            )
        # the wire cannot carry more than the DBC range: clamp and count rather than fail mid-run
        if u > self.torque_hi:
            u, self.clamped = self.torque_hi, self.clamped + 1
        elif u < self.torque_lo:
            u, self.clamped = self.torque_lo, self.clamped + 1
        rejected = fb.rejected_frames
        # a law may only report its signals from the first sample: the others stay NaN
        self._write_row(
            cycle,
            t,
            ref,
            position,
            velocity,
            u,
            applied,
            _NAN if saturated is None else float(saturated),
            float(fb.state),
            float("watchdog" in fb.faults),
            _NAN if rejected is None else float(rejected),
            float(self.clamped),
            *law.signal_values(self.signal_names),
        )
        return u
