"""The controller side of the rig as a frame-in/frame-out node, independent of how frames travel.

It turns the drive's encoder and status frames into a Measurement in SI units, runs the control
law, and encodes the torque command. It sees only what the bus carries.
"""

from __future__ import annotations

import math

from controller.laws.base import Measurement
from controller.laws.registry import build_law
from controller.reference import build_reference
from hil.config import Section
from hil.log.trace import Trace
from hil.scenario import Scenario
from hil.wire.protocol import DriveStatus, EncoderFb, RigProtocol

CONTROLLER_COLUMNS = ("t", "reference", "position", "velocity", "command", "applied", "saturated",
                      "drive_state", "fault_watchdog", "rejected", "clamped")


class ControlError(RuntimeError):
    """The control law produced something that must never reach a drive."""


class ControllerNode:
    def __init__(self, scn: Scenario, protocol: RigProtocol) -> None:
        self.scn = scn
        self.proto = protocol
        self.dt = scn.dt
        self.law = build_law(Section(scn.controller, "controller"), scn.dt)
        self.reference = build_reference(Section(scn.reference, "reference"))
        self.counts_per_unit = scn.drive.encoder_counts_per_unit
        self.signal_names = tuple(self.law.signals())
        self.trace = Trace(CONTROLLER_COLUMNS + tuple(f"law_{n}" for n in self.signal_names),
                           capacity=scn.cycles + 1)
        self.torque_lo, self.torque_hi = protocol.torque_range
        self.clamped = 0

    def measurement(self, cycle: int, fb: EncoderFb, st: DriveStatus) -> Measurement:
        cpu = self.counts_per_unit
        return Measurement(t=cycle * self.dt, position=fb.position_cnt / cpu,
                           velocity=fb.velocity_cnt / cpu, applied_torque=st.applied_torque,
                           saturated=st.saturated)

    def compute(self, cycle: int, fb: EncoderFb, st: DriveStatus) -> bytes:
        """The TorqueCmd payload for this cycle; records the cycle's row."""
        meas = self.measurement(cycle, fb, st)
        ref = self.reference(meas.t)
        u = self.law.update(ref, meas)
        if not math.isfinite(u):
            raise ControlError(f"controller.law {self.scn.controller.get('law')!r} returned {u!r} "
                               f"at cycle {cycle} (t = {meas.t:g} s); not sent to the drive")
        # the wire cannot carry more than the DBC range: clamp and count rather than fail mid-run
        if u > self.torque_hi:
            u, self.clamped = self.torque_hi, self.clamped + 1
        elif u < self.torque_lo:
            u, self.clamped = self.torque_lo, self.clamped + 1
        row = {"t": meas.t, "reference": ref, "position": meas.position, "velocity": meas.velocity,
               "command": u, "applied": st.applied_torque, "saturated": float(st.saturated),
               "drive_state": float(st.state), "fault_watchdog": float(st.fault_watchdog),
               "rejected": float(st.rejected_frames), "clamped": float(self.clamped)}
        for name, value in self.law.signals().items():
            if name in self.signal_names:  # a law may only report its signals from the first sample
                row[f"law_{name}"] = value
        self.trace.put(cycle, row)
        return self.proto.encode_cmd(u, cycle, enable=True)
