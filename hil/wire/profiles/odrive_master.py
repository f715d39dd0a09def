"""The controller's end of ODrive CAN Simple (0.5 or 0.6): start-up, per-period poll, torque, safe stop.

Start-up (ODrive's documented torque-control sequence, checked at every step):

1. wait for the axis's Heartbeat (its state and errors);
2. refuse to start if it reports an error (:class:`DriveFault` naming the bits) — unless the profile
   option ``clear_errors`` asks to send Clear_Errors first;
3. Set_Controller_Mode(TORQUE_CONTROL, PASSTHROUGH), Set_Input_Torque(0) (a real axis applies its stored
   input torque on entering closed loop), Set_Axis_State(CLOSED_LOOP_CONTROL);
4. ready when a Heartbeat shows CLOSED_LOOP_CONTROL with no error; an error, or no closed loop within
   ``startup_timeout``: DriveFault.

Per period: RTR Get_Encoder_Estimates (on the drive, the poll opens the period) and RTR for the applied
torque — Get_Torques.Torque_Target in 0.6 (the torque setpoint after the drive's limits), Get_Iq.Iq_Setpoint
× ``torque_constant`` in 0.5. The period's feedback is complete once an estimate and a torque answer
arrived after the period was opened. So anti-windup gets the torque the drive applied; ``saturated`` is
derived by comparing it with the last command (CAN Simple has no such flag).

In realtime an answer may come after its period's deadline, and CAN Simple answers carry no period
number. The axis answers every RTR, in order, so the torque answers are matched to the polls by order:
one torque RTR per period, the count of those unanswered kept across periods (``pending``). A period is
complete on the torque answer to its own poll, with the latest estimate before it (the answer to the
same poll, or a cyclic estimate sent after it: newer still). A torque answer to an earlier period's poll
is stale (``stale_frames``, with the estimate that came with it), never taken for the open period's; so
is one with no poll left to answer (a duplicate). A poll whose answer never comes (a lost frame) would
make every later answer look one poll old: when polls of earlier periods are still unanswered at
``resync_periods`` period starts in a row (5 ms, at least 3) while the axis answers, the oldest are given
up (``lost_answers``), as the MIT master does. A round trip longer than a period cannot be
told from a lost answer: it is counted there too, and a period then takes an answer less than a period
old. Before a period opens the loop hands the master what has already arrived (``answers_in_order``,
:meth:`close_period`), so a duplicate is stale rather than taken for the next period's. Lockstep waits
for each period's answers and is unchanged.

CAN Simple reports the axis state and errors only in the Heartbeat, so a fault reaches the controller
within a heartbeat period (100 ms by default) of wall time — in lockstep that may be many periods; the
drive itself has zeroed the torque by then.

Safety: the torque range the controller may send is ±``torque_ceiling`` (the controller's own limit,
independent of the drive's; commands are clamped to it here too); a Heartbeat with an error or out of
closed loop while running raises DriveFault; no Heartbeat within ``heartbeat_timeout`` raises
DriveSilent; :meth:`stop` is zero torque, then IDLE.
"""

from __future__ import annotations

import math
import struct
from collections import deque
from collections.abc import Sequence

from hil.wire.frames import DriveState
from hil.wire.profile import (
    Clocking,
    DriveFault,
    DriveSilent,
    Feedback,
    Filters,
    Frame,
    MasterSide,
    ProfileSettings,
)
from hil.wire.profiles.answer_order import give_up_lost
from hil.wire.profiles.odrive_drive import odrive_settings
from hil.wire.profiles.odrive_wire import (
    GENERATIONS,
    AxisState,
    Cmd,
    ControlMode,
    InputMode,
    OdriveCodec,
    error_names,
    frame_id,
    split_id,
)

_FROM_DRIVE = (Cmd.HEARTBEAT, Cmd.GET_ENCODER_ESTIMATES, Cmd.GET_IQ, Cmd.GET_TORQUES, Cmd.GET_ERROR)
_F32 = struct.Struct("<f")
# realtime: a poll unanswered for RESYNC_S (at least RESYNC_MIN_PERIODS periods) is given up as lost
RESYNC_S = 0.005
RESYNC_MIN_PERIODS = 3


def f32(x: float) -> float:
    """x as the drive holds it (IEEE single)."""
    return _F32.unpack(_F32.pack(x))[0]


class OdriveMaster(MasterSide):
    clocking = Clocking.POLL
    answers_in_order = True  # realtime: the loop hands over what arrived before a period opens

    def __init__(self, generation: str, profile: ProfileSettings) -> None:
        self.gen = GENERATIONS[generation]
        self.s = settings = odrive_settings(profile)
        self.codec = OdriveCodec(self.gen, profile.dbc)
        self.node = settings.node_id
        self.torque_range = (-settings.torque_ceiling, settings.torque_ceiling)
        self.realtime = profile.mode == "realtime"
        self.last_estimate: float | None = None
        self.stale_frames = 0
        self.lost_answers = 0  # realtime: polls given up (their answers lost, or later than resync_periods)
        per_resync = RESYNC_S / profile.period if profile.period > 0 else 0.0
        self.resync_periods = max(RESYNC_MIN_PERIODS, math.ceil(per_resync - 1e-9))
        self.pending: deque[int] = deque()  # realtime: the period of each torque RTR not yet answered
        self.answers_in_period = 0  # realtime: torque answers since the open period opened
        self.carry_run = 0  # period starts in a row with earlier polls unanswered, the axis answering
        self.carry_least = 0  # ... and the fewest such polls at any of them
        self.phase = "wait-heartbeat"  # -> "enabling" -> "running" -> "stopped"
        self.started_at: float | None = None
        self.enable_at: float | None = None
        self.last_heartbeat: float | None = None
        self.axis_state: int | None = None
        self.axis_error = 0
        self.position_turns = math.nan
        self.velocity_turns = math.nan
        self.applied: float | None = None
        self.open_cycle: int | None = None
        self.have_estimate = False
        self.have_torque = False
        self.last_command = 0.0
        self.clamped = 0
        self._outbox: list[Frame] = []
        self.torque_cmd = self.gen.torque_feedback

    # -- frames --------------------------------------------------------------------------------------
    def _frame(self, cmd: Cmd, *values: float | int) -> Frame:
        return Frame(frame_id(self.node, cmd), self.codec.encode(cmd, *values))

    def _rtr(self, cmd: Cmd) -> Frame:
        return Frame(frame_id(self.node, cmd), b"", is_remote_frame=True, dlc=8)

    def can_filters(self) -> Filters:
        return [{"can_id": self.node << 5, "can_mask": 0x7E0, "extended": False}]

    def accepts(self, frame: Frame) -> bool:
        if frame.is_extended_id or frame.is_remote_frame:
            return False
        node, cmd = split_id(frame.arbitration_id)
        return node == self.node and cmd in _FROM_DRIVE

    # -- start-up ------------------------------------------------------------------------------------
    def startup(self, now: float) -> Sequence[Frame]:
        self.started_at = now
        return ()  # first the axis's heartbeat: its state and errors decide what to send

    def ready(self, now: float) -> bool:
        return self.phase == "running"

    def waiting_for(self) -> str:
        if self.phase == "wait-heartbeat":
            return f"no ODrive {self.gen.name} Heartbeat from node {self.node} (frame 0x{frame_id(self.node, 1):03X})"
        return f"{self._fault_text()}: not in CLOSED_LOOP_CONTROL"

    def cyclic(self, now: float) -> Sequence[Frame]:
        # counted from the enable request: the loop's own start-up timeout covers waiting for the drive
        if self.phase == "enabling" and self.enable_at is not None and now - self.enable_at > self.s.startup_timeout:
            self.phase = "stopped"
            raise DriveFault(f"{self._fault_text()}: not in CLOSED_LOOP_CONTROL after {self.s.startup_timeout:g} s")
        out, self._outbox = self._outbox, []
        return out

    def _enable_sequence(self) -> list[Frame]:
        frames = []
        if self.s.clear_errors:
            frames.append(Frame(frame_id(self.node, Cmd.CLEAR_ERRORS), b"" if self.gen.name == "0.5" else b"\0"))
        frames += [
            self._frame(Cmd.SET_CONTROLLER_MODE, ControlMode.TORQUE_CONTROL, InputMode.PASSTHROUGH),
            self._frame(Cmd.SET_INPUT_TORQUE, 0.0),
            self._frame(Cmd.SET_AXIS_STATE, AxisState.CLOSED_LOOP_CONTROL),
        ]
        return frames

    def _fault_text(self) -> str:
        names = ", ".join(error_names(self.axis_error, self.gen.errors)) or "none"
        known = self.axis_state is not None and self.axis_state in AxisState._value2member_map_
        state = AxisState(self.axis_state).name if known and self.axis_state is not None else self.axis_state
        return f"ODrive {self.gen.name} node {self.node}: axis error 0x{self.axis_error:X} ({names}), state {state}"

    # -- feedback ------------------------------------------------------------------------------------
    def on_frame(self, frame: Frame, now: float) -> Feedback | None:
        cmd = split_id(frame.arbitration_id)[1]
        values = self.codec.decode(cmd, frame.data)  # FrameError (a ValueError): the loop logs, ignores
        if cmd == Cmd.HEARTBEAT:
            self._on_heartbeat(values, now)
            return None
        if self.realtime:
            return self._on_answer_realtime(cmd, values, now)
        if self.open_cycle is None:
            self.stale_frames += 1
            return None
        if cmd == Cmd.GET_ENCODER_ESTIMATES:
            self.position_turns, self.velocity_turns = float(values[0]), float(values[1])
            self.have_estimate = True
            self.last_estimate = now
        elif cmd == self.torque_cmd:
            torque = float(values[0])
            self.applied = torque * self.s.torque_constant if cmd == Cmd.GET_IQ else torque
            self.have_torque = True
        if self.have_estimate and self.have_torque:
            return self._feedback()
        return None

    def _on_answer_realtime(self, cmd: int, values: tuple, now: float) -> Feedback | None:
        """Realtime: the torque answer says which poll it answers (by order); see the module doc."""
        if cmd == Cmd.GET_ENCODER_ESTIMATES:
            if self.have_estimate and self.s.encoder_rate_ms == 0:
                self.stale_frames += 1  # polled only: a second estimate before a torque answer is a duplicate
            self.position_turns, self.velocity_turns = float(values[0]), float(values[1])
            self.have_estimate = True
            self.last_estimate = now
            return None
        if cmd != self.torque_cmd:
            return None
        self.answers_in_period += 1
        poll = self.pending.popleft() if self.pending else None
        with_estimate, self.have_estimate = self.have_estimate, False
        if poll is None or poll != self.open_cycle or not with_estimate:
            # an earlier period's answer, or one more than was asked for: stale, with its estimate
            self.stale_frames += 1 + int(with_estimate)
            return None
        torque = float(values[0])
        self.applied = torque * self.s.torque_constant if cmd == Cmd.GET_IQ else torque
        self.have_torque = True
        return self._feedback()

    def _on_heartbeat(self, values: tuple, now: float) -> None:
        self.last_heartbeat = now
        self.axis_error, self.axis_state = int(values[0]), int(values[1])
        if self.phase == "wait-heartbeat":
            if self.axis_error and not self.s.clear_errors:
                self.phase = "stopped"
                raise DriveFault(
                    f"{self._fault_text()}: refusing to start (clear the errors, or set the profile "
                    "option clear_errors = true to clear them at start-up)"
                )
            self.phase = "enabling"
            self.enable_at = now
            self._outbox += self._enable_sequence()
            return
        if self.phase == "enabling":
            if self.axis_state == AxisState.CLOSED_LOOP_CONTROL and not self.axis_error:
                self.phase = "running"
            elif self.axis_error and not self._outbox:
                self.phase = "stopped"
                raise DriveFault(f"{self._fault_text()}: did not enter CLOSED_LOOP_CONTROL")
            return
        if self.phase == "running" and (self.axis_error or self.axis_state != AxisState.CLOSED_LOOP_CONTROL):
            self.phase = "stopped"
            raise DriveFault(f"{self._fault_text()}: the axis left closed loop while running")

    def _state(self) -> DriveState:
        if self.axis_error:
            return DriveState.FAULT
        return DriveState.ENABLED if self.axis_state == AxisState.CLOSED_LOOP_CONTROL else DriveState.DISABLED

    def _feedback(self) -> Feedback:
        cycle, self.open_cycle = self.open_cycle, None
        assert cycle is not None
        applied = self.applied if self.applied is not None else 0.0
        state = self._state()
        # the drive reports its torque after its limits; it differs from what we asked only when limited
        saturated = state == DriveState.ENABLED and abs(applied - self.last_command) > 1e-5 * max(
            1.0, abs(self.last_command)
        )
        return Feedback(
            cycle=cycle,
            position=self.position_turns * self.s.units_per_turn,
            velocity=self.velocity_turns * self.s.units_per_turn,
            applied_torque=applied,
            saturated=saturated,
            state=state,
            faults=error_names(self.axis_error, self.gen.errors),
            extra={
                "axis_state": float(self.axis_state or 0),
                "axis_error": float(self.axis_error),
                "pos_turns": self.position_turns,
                "vel_turns": self.velocity_turns,
            },
        )

    def describe(self, frame: Frame) -> tuple[str, dict[str, float | str]]:
        """A frame from the axis as ``hil monitor`` shows it: message name and values (no side effects)."""
        cmd = split_id(frame.arbitration_id)[1]
        name = self.codec.message(cmd).name
        values = self.codec.decode(cmd, frame.data)
        if cmd == Cmd.HEARTBEAT:
            error, state = int(values[0]), int(values[1])
            out: dict[str, float | str] = {
                "state": AxisState(state).name if state in AxisState._value2member_map_ else str(state),
                "errors": ", ".join(error_names(error, self.gen.errors)) or "none",
                "axis_error": float(error),
            }
            if self.gen.name == "0.5":
                out["motor_error_flag"] = float(values[2])
            else:
                out["procedure_result"] = float(values[2])
            return name, out
        if cmd == Cmd.GET_ENCODER_ESTIMATES:
            upt = self.s.units_per_turn
            return name, {
                "position": values[0] * upt,
                "velocity": values[1] * upt,
                "pos_turns": values[0],
                "vel_turns": values[1],
            }
        if cmd == Cmd.GET_IQ:
            return name, {
                "torque": values[0] * self.s.torque_constant,
                "iq_setpoint": values[0],
                "iq_measured": values[1],
            }
        if cmd == Cmd.GET_TORQUES:
            return name, {"torque": values[0], "torque_estimate": values[1]}
        if cmd == Cmd.GET_ERROR:
            return name, {
                "errors": ", ".join(error_names(int(values[0]), self.gen.errors)) or "none",
                "disarm_reason": ", ".join(error_names(int(values[1]), self.gen.errors)) or "none",
            }
        return name, dict(zip(self.codec.message(cmd).signals, (float(v) for v in values), strict=True))

    # -- per period ----------------------------------------------------------------------------------
    def open_period(self, cycle: int) -> Sequence[Frame]:
        if self.realtime:
            give_up_lost(self, self.answers_in_period)
            self.answers_in_period = 0
            self.pending.append(cycle)
            self.open_cycle = cycle
            return (self._rtr(Cmd.GET_ENCODER_ESTIMATES), self._rtr(self.torque_cmd))
        if self.open_cycle is not None:
            self.stale_frames += int(self.have_estimate) + int(self.have_torque)
        self.open_cycle = cycle
        self.have_estimate = self.have_torque = False
        return (self._rtr(Cmd.GET_ENCODER_ESTIMATES), self._rtr(self.torque_cmd))

    def close_period(self) -> None:
        self.open_cycle = None  # an answer to it from now on is stale (the loop hands over what arrived)

    def command(self, cycle: int, torque: float) -> Sequence[Frame]:
        if not math.isfinite(torque):
            raise DriveFault(f"torque command {torque!r} at cycle {cycle} is not a number; not sent")
        ceiling = self.s.torque_ceiling
        if abs(torque) > ceiling:  # the loop clamps to torque_range already; this side never trusts it
            torque = math.copysign(ceiling, torque)
            self.clamped += 1
        self.last_command = f32(torque)
        return (self._frame(Cmd.SET_INPUT_TORQUE, torque),)

    def stop(self, cycle: int) -> Sequence[Frame]:
        self.phase = "stopped"
        self.last_command = 0.0
        return (self._frame(Cmd.SET_INPUT_TORQUE, 0.0), self._frame(Cmd.SET_AXIS_STATE, AxisState.IDLE))

    def check(self, now: float) -> None:
        if self.phase == "stopped" or self.last_heartbeat is None:
            return
        if now - self.last_heartbeat > self.s.heartbeat_timeout:
            self.phase = "stopped"
            raise DriveSilent(
                f"ODrive {self.gen.name} node {self.node}: no Heartbeat for "
                f"{now - self.last_heartbeat:.3g} s (timeout {self.s.heartbeat_timeout:g} s)"
            )
        # realtime: a drive that heartbeats but no longer answers the encoder poll (lockstep: the loop's
        # liveness timeout covers a missing answer)
        if (
            self.realtime
            and self.phase == "running"
            and self.last_estimate is not None
            and now - self.last_estimate > self.s.encoder_timeout
        ):
            self.phase = "stopped"
            raise DriveSilent(
                f"ODrive {self.gen.name} node {self.node}: no Get_Encoder_Estimates for "
                f"{now - self.last_estimate:.3g} s (timeout {self.s.encoder_timeout:g} s)"
            )
