"""The plant side of the rig as a frame-in/frame-out node, independent of how frames travel.

Offline runs call it directly; the plant process feeds it frames from a python-can bus. Using the
same node (and the same codec) in every mode is what makes a lockstep run over the bus reproduce
the offline run sample for sample.
"""

from __future__ import annotations

from collections.abc import Callable

from hil.config import Section
from hil.log.trace import Trace
from hil.scenario import Scenario
from hil.wire.census import ErrorLog
from hil.wire.codec import FrameError
from hil.wire.protocol import DriveState, DriveStatus, RigProtocol, TorqueCmd
from plant_emulator.drive import EmulatedDrive
from plant_emulator.friction.registry import build_friction
from plant_emulator.mechanics import Axis

PLANT_COLUMNS = ("t", "x", "v", "x_meas", "v_meas", "friction", "f_ext", "anchor",
                 "command", "applied", "saturated", "state", "fault_watchdog", "rejected", "last_cmd_t")


class PlantNode:
    """Emulated drive + mechanics. ``sample`` answers a SYNC, ``advance_period`` moves time on."""

    def __init__(self, scn: Scenario, protocol: RigProtocol) -> None:
        self.scn = scn
        self.proto = protocol
        self.friction = build_friction(Section(scn.friction, "plant.friction"))
        self.axis = Axis(scn.mechanics, self.friction)
        self.drive = EmulatedDrive(scn.drive)
        self.dt = scn.dt
        self.h = scn.dt / scn.substeps
        self.substeps = scn.substeps
        self.period = 0  # control periods completed
        self.substep = 0
        self._friction_sum = 0.0
        self.friction_state_names = tuple(self.friction.state())
        self.trace = Trace(PLANT_COLUMNS + tuple(f"fs_{n}" for n in self.friction_state_names),
                           capacity=scn.cycles + 2)
        self.errors = ErrorLog()  # bounded: a flood of bad frames must not grow memory
        self.on_period_done: Callable[[int], None] | None = None
        self.cmd_id = protocol.cmd.frame_id
        lo, hi = protocol.fb.limits["Position_Cnt"]
        self._pos_range = (int(lo), int(hi))
        vlo, vhi = protocol.fb.limits["Velocity_Cnt"]
        self._vel_range = (int(vlo), int(vhi))

    # -- inputs ------------------------------------------------------------------------------------
    def handle_command(self, data: bytes | bytearray, now: float) -> TorqueCmd | None:
        """A TorqueCmd frame from the bus. A frame that does not decode is never applied."""
        try:
            cmd = self.proto.decode(self.cmd_id, data)
        except FrameError as exc:
            self.drive.on_bad_frame()
            self.errors.append(str(exc))
            return None
        assert isinstance(cmd, TorqueCmd)
        self.drive.on_command(cmd, now)
        return cmd

    def reject(self, reason: str) -> None:
        self.drive.on_bad_frame()
        self.errors.append(reason)

    # -- time --------------------------------------------------------------------------------------
    def advance_period(self) -> None:
        """One control period with the applied torque held (zero-order hold), in substeps."""
        self.advance_substeps(self.substeps - self.substep % self.substeps)

    def advance_substeps(self, n: int) -> None:
        """n physics substeps. A period's row holds the truth at its start and what the drive
        applied over it; its friction column is the mean friction force over the period, written
        when the period ends, then ``on_period_done(row)`` fires. Realtime catch-up calls this with
        however many substeps the wall clock says have passed."""
        ax, d, steps = self.axis, self.drive, self.substeps
        for _ in range(n):
            torque, saturated = d.applied()
            if self.substep % steps == 0:
                row = {
                    "t": ax.t, "x": ax.x, "v": ax.v,
                    "f_ext": ax.external_force(torque), "anchor": ax.anchor(),
                    "command": d.command, "applied": torque, "saturated": float(saturated),
                    "state": float(d.state), "fault_watchdog": float(d.fault_watchdog),
                    "rejected": float(d.rejected_frames),
                    "last_cmd_t": d.last_command_time if d.last_command_time is not None else float("nan"),
                }
                for name, value in self.friction.state().items():
                    row[f"fs_{name}"] = value
                self.trace.put(self.period, row)
                self._friction_sum = 0.0
            ax.step(torque, self.h)
            self._friction_sum += ax.friction_force
            self.substep += 1
            if self.substep % steps == 0:
                self.trace.set(self.period, "friction", self._friction_sum / steps)
                self.period += 1
                if self.on_period_done is not None:
                    self.on_period_done(self.period - 1)

    # -- outputs -----------------------------------------------------------------------------------
    def sample(self, sync: int) -> tuple[bytes, bytes]:
        """EncoderFb and DriveStatus payloads for this SYNC; records what the encoder reported."""
        ax, d = self.axis, self.drive
        counts, vel = d.encoder(ax.x, ax.v, ax.t)
        counts = _wrap(counts, *self._pos_range)  # a real encoder counter wraps
        vel = min(max(vel, self._vel_range[0]), self._vel_range[1])
        status = DriveStatus(
            applied_torque=self._last_applied(), cmd_counter=d.counter, state=int(d.state),
            saturated=self._last_saturated(), fault_watchdog=d.fault_watchdog,
            fault_bad_frame=d.fault_bad_frame, sync=sync, rejected_frames=d.rejected_frames,
        )
        cpu = self.scn.drive.encoder_counts_per_unit
        # row of the SYNC's cycle: in realtime the plant's own period may lag or lead it by one
        self.trace.put(sync, {"x_meas": counts / cpu, "v_meas": vel / cpu})
        d.end_period()
        return self.proto.encode_fb(counts, vel, sync), self.proto.encode_status(status)

    def _last_applied(self) -> float:
        """Torque applied over the period that just ended (what DriveStatus reports)."""
        if self.period == 0:
            return 0.0
        return self.trace.get(self.period - 1, "applied")

    def _last_saturated(self) -> bool:
        if self.period == 0:
            return False
        return bool(self.trace.get(self.period - 1, "saturated"))

    def zero_torque(self) -> None:
        """Safe state: power stage off (used when the controller vanished)."""
        if self.drive.state == DriveState.ENABLED:
            self.drive.state = DriveState.FAULT
            self.drive.fault_watchdog = True
            self.drive.command = 0.0


def _wrap(value: int, lo: int, hi: int) -> int:
    span = hi - lo + 1
    return (value - lo) % span + lo
