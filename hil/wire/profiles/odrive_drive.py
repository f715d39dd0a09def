"""The emulated ODrive axis: CAN Simple 0.5 (v3.x firmware) or 0.6 (Pro/S1), driving the rig's power stage.

Behaviour follows ODrive's firmware (``Firmware/communication/can/can_simple.cpp``, ``MotorControl/axis.cpp``
of odriverobotics/ODrive, 0.5 line; the 0.6 firmware is not public: its documented differences are in
``odrive_wire``, and otherwise it is emulated like 0.5):

- every frame addressed to the axis feeds the watchdog (``do_command`` calls ``watchdog_feed()`` first);
  expiry latches WATCHDOG_TIMER_EXPIRED and the axis falls back to IDLE;
- Set_Axis_State is a *request*: CLOSED_LOOP_CONTROL is entered only while the axis has no error (the
  idle loop ends on the request, ``check_for_errors()`` fails, the task chain is dropped: IDLE);
- Set_Input_Torque stores ``input_torque`` in any state; it drives the motor only in CLOSED_LOOP_CONTROL
  with TORQUE_CONTROL and PASSTHROUGH (the stored value takes effect on entering closed loop, as on a
  real axis: the master zeroes it first). In other control modes the emulator applies zero torque (it
  emulates the torque path only; a real axis would run its position/velocity loop);
- Estop latches ESTOP_REQUESTED (the motor disarms, IDLE); Clear_Errors clears every error;
- Get_* requests are answered on RTR; 0.5 also answers a DLC-0 data frame (``msg.rtr || msg.len == 0``);
- the cyclic Heartbeat and Get_Encoder_Estimates go out on the drive's own clock at their configured
  rates (``now - last >= rate``, the firmware's ``service_stack``).

Not emulated: calibration (the motor is calibrated; calibration requests end in IDLE at once), the
position/velocity loops and input filters, Get_Motor_Error/Get_Encoder_Error (0.5's 0x03/0x04), and 0.5's
watchdog running down while IDLE (here it runs in closed loop, as the power stage's watchdog).

Timing: the master's RTR poll of Get_Encoder_Estimates opens a period (``PlantPort.open_period``): in
lockstep the plant runs one control period of physics up to it, which keeps a lockstep run equal to the
offline run. Lockstep emulates an axis configured for polling (encoder rate 0; heartbeats stay cyclic on
the liveness clock); realtime also sends the cyclic estimates at ``encoder_rate_ms`` on the wall clock.
The emulator's run ends (``done``) when the master requests IDLE after the first period.

Lockstep, a repeated poll: when a period's answers do not come (a poll or an answer was lost) the
master polls again (the loop's retry). CAN Simple frames carry no period number; the master sends each
period's Set_Input_Torque with the next period's polls, so a poll with no Set_Input_Torque since the last
poll is a repeat: answered with the same sample, without a second period of physics (which would leave
the run no longer the offline run). What this cannot tell apart: a lost Set_Input_Torque (the next poll
then looks like a repeat, and the plant's periods lag the master's by one from there on).

Units: the scenario's position unit per turn is the profile setting ``units_per_turn`` (default 2π: rad);
torque is passed 1:1 (Nm, or N on a linear axis).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from hil.wire.codec import FrameError
from hil.wire.frames import DriveState
from hil.wire.profile import (
    BusBusy,
    Clocking,
    DriveSample,
    DriveSide,
    Filters,
    Frame,
    PlantPort,
    ProfileError,
    ProfileSettings,
)
from hil.wire.profiles.odrive_wire import (
    GENERATIONS,
    AxisState,
    Cmd,
    ControlMode,
    InputMode,
    OdriveCodec,
    OdriveSettings,
    ProcedureResult,
    frame_id,
    split_id,
)

# Get_* requests the emulated axis answers (RTR; in 0.5 also DLC 0)
_REQUESTS = (Cmd.GET_ENCODER_ESTIMATES, Cmd.GET_IQ, Cmd.GET_TORQUES, Cmd.GET_ERROR)
# stage faults other than the watchdog, as the axis reports them
_FAULT_BITS_05 = {"estop": 0x4000}
_MOTOR_FAILED_05 = 0x40
_FAULT_BITS_06 = {"estop": 0x2000000}
_DRV_FAULT_06 = 0x20


class OdriveDrive(DriveSide):
    """One emulated ODrive axis (node id from the settings)."""

    clocking = Clocking.POLL

    def __init__(self, generation: str, profile: ProfileSettings) -> None:
        self.gen = GENERATIONS[generation]
        self.s = settings = odrive_settings(profile)
        self.codec = OdriveCodec(self.gen, profile.dbc)
        self.node = settings.node_id
        self.realtime = profile.mode == "realtime"
        self.bus_name = profile.bus
        self.done = False
        self.exit_reason = ""
        self.state = AxisState.IDLE
        self.axis_error = 0
        self.motor_error = False  # 0.5 heartbeat flag
        self.procedure_result = ProcedureResult.SUCCESS
        self.control_mode: int = ControlMode.POSITION_CONTROL  # firmware default
        self.input_mode: int = InputMode.PASSTHROUGH
        self.input_torque = 0.0
        self.polls = 0
        self.commanded = False  # Set_Input_Torque since the last poll (lockstep: tells a repeated poll)
        self.last_sample: DriveSample | None = None
        self._seen_fault: str | None = None
        # cyclic messages: rate [s] (0 = off) and when each was last sent
        encoder_rate = settings.encoder_rate_ms if self.realtime else 0  # lockstep: an axis set up for polling
        self._rates = {Cmd.HEARTBEAT: settings.heartbeat_rate_ms / 1000, Cmd.GET_ENCODER_ESTIMATES: encoder_rate / 1000}
        self._last_sent: dict[Cmd, float] = {}

    # -- addressing ----------------------------------------------------------------------------------
    def can_filters(self) -> Filters:
        return [{"can_id": self.node << 5, "can_mask": 0x7E0, "extended": False}]

    def accepts(self, frame: Frame) -> bool:
        return not frame.is_extended_id and split_id(frame.arbitration_id)[0] == self.node

    def waiting_for(self) -> str:
        enc = frame_id(self.node, Cmd.GET_ENCODER_ESTIMATES)
        return f"no Get_Encoder_Estimates poll (RTR 0x{enc:03X}) from a controller for ODrive node {self.node}"

    def _frame(self, cmd: Cmd, data: bytes) -> Frame:
        return Frame(frame_id(self.node, cmd), data)

    # -- frames in -----------------------------------------------------------------------------------
    def on_frame(self, frame: Frame, plant: PlantPort, now: float) -> Sequence[Frame]:
        cmd = split_id(frame.arbitration_id)[1]
        if cmd == Cmd.HEARTBEAT and not frame.is_remote_frame and frame.data:
            raise BusBusy(
                f"another ODrive with node id {self.node} is on bus {self.bus_name!r} (its heartbeat "
                f"0x{frame.arbitration_id:03X}); stop it or use another --node"
            )
        self._follow_stage(plant)
        plant.stage.feed_watchdog(plant.time)  # do_command(): any frame to the axis feeds it
        if cmd in _REQUESTS and (frame.is_remote_frame or (self.gen.rtr_or_empty_requests and not frame.data)):
            return self._answer(Cmd(cmd), plant)
        if frame.is_remote_frame:
            return ()  # an RTR for something the axis does not answer (e.g. Heartbeat in 0.5)
        try:
            if cmd == Cmd.ESTOP:
                self._disarm(plant, self.gen.estop_error)
            elif cmd == Cmd.SET_AXIS_STATE:
                (requested,) = self.codec.decode_lenient(cmd, frame.data, 4)
                self._request_state(int(requested), plant)
            elif cmd == Cmd.SET_CONTROLLER_MODE:
                control, inp = self.codec.decode_lenient(cmd, frame.data, 8)
                self.control_mode, self.input_mode = int(control), int(inp)
                self._apply(plant)
            elif cmd == Cmd.SET_INPUT_TORQUE:
                (torque,) = self.codec.decode_lenient(cmd, frame.data, 4)
                if not math.isfinite(torque):
                    raise FrameError(f"Set_Input_Torque.Input_Torque = {torque!r} is not a finite number")
                self.input_torque = float(torque)
                self.commanded = True
                self._apply(plant)
            elif cmd == Cmd.CLEAR_ERRORS:
                if self.gen.name == "0.6" and len(frame.data) > 1:
                    raise FrameError(f"Clear_Errors: frame of {len(frame.data)} bytes, 0.6 sends 0 or 1 (Identify)")
                self._clear_errors(plant)
            # anything else addressed to the axis (NMT, other commands, another node's replies) only fed
            # the watchdog, as in the firmware's switch
        except FrameError as exc:
            plant.reject(f"node {self.node}: {exc}")
            plant.event(f"rejected frame 0x{frame.arbitration_id:03X}: {exc}", "WARN")
        return ()

    def _request_state(self, requested: int, plant: PlantPort) -> None:
        if requested == AxisState.IDLE:
            self._go_idle(plant)
            if plant.started and not self.done:  # the master stops the run (the emulator then exits)
                self.done = True
                self.exit_reason = "the master set the axis to IDLE"
        elif requested == AxisState.CLOSED_LOOP_CONTROL:
            self._follow_stage(plant)
            if self.axis_error:  # check_for_errors() fails: the request ends in IDLE
                self.state = AxisState.IDLE
                self.procedure_result = ProcedureResult.DISARMED
                return
            plant.stage.enable()
            plant.stage.feed_watchdog(plant.time)  # entering closed loop feeds the watchdog
            self.state = AxisState.CLOSED_LOOP_CONTROL
            self.procedure_result = ProcedureResult.SUCCESS
            self._apply(plant)
        elif requested in (
            AxisState.FULL_CALIBRATION_SEQUENCE,
            AxisState.MOTOR_CALIBRATION,
            AxisState.STARTUP_SEQUENCE,
        ):
            self._go_idle(plant)  # the emulated motor is calibrated: the sequence ends in IDLE at once
        elif requested != AxisState.UNDEFINED:
            # states the emulator does not run: the firmware's "invalid_state_label" (0.5 INVALID_STATE)
            if self.gen.name == "0.5":
                self.axis_error |= 0x1
            self._go_idle(plant)

    def _apply(self, plant: PlantPort) -> None:
        if self.state != AxisState.CLOSED_LOOP_CONTROL:
            return
        torque_path = self.control_mode == ControlMode.TORQUE_CONTROL and self.input_mode == InputMode.PASSTHROUGH
        plant.stage.set_torque(self.input_torque if torque_path else 0.0, plant.time)

    def _go_idle(self, plant: PlantPort) -> None:
        self.state = AxisState.IDLE
        plant.stage.disable()

    def _disarm(self, plant: PlantPort, error_bit: int) -> None:
        self.axis_error |= error_bit
        self.procedure_result = ProcedureResult.DISARMED
        self._go_idle(plant)

    def _clear_errors(self, plant: PlantPort) -> None:
        self.axis_error = 0
        self.motor_error = False
        plant.stage.clear_fault()
        self._seen_fault = None

    def _follow_stage(self, plant: PlantPort) -> None:
        """A fault the power stage latched (its watchdog, an injected fault) shows as the axis error."""
        fault = plant.stage.fault
        if fault is None or fault == self._seen_fault:
            return
        self._seen_fault = fault
        if fault == "watchdog":
            bit = self.gen.watchdog_error
        elif self.gen.name == "0.5":
            bit = _FAULT_BITS_05.get(fault, _MOTOR_FAILED_05)
            self.motor_error = bit == _MOTOR_FAILED_05
        else:
            bit = _FAULT_BITS_06.get(fault, _DRV_FAULT_06)
        self._disarm(plant, bit)

    def drive_state(self) -> DriveState:
        if self.axis_error:
            return DriveState.FAULT
        return DriveState.ENABLED if self.state == AxisState.CLOSED_LOOP_CONTROL else DriveState.DISABLED

    # -- frames out ----------------------------------------------------------------------------------
    def _answer(self, cmd: Cmd, plant: PlantPort) -> Sequence[Frame]:
        if cmd == Cmd.GET_ENCODER_ESTIMATES:
            expected = plant.expected_period()  # lockstep: exactly 0, 1, 2, ...; realtime: None
            if expected is not None and plant.started and not self.commanded and self.last_sample is not None:
                return (self._encoder_frame(self.last_sample),)  # lockstep: a repeated poll (module doc)
            self.commanded = False
            k = self.polls if expected is None else expected
            plant.open_period(k)
            sample = plant.sample(k)
            self.polls += 1
            self.last_sample = sample
            self._follow_stage(plant)
            frame = self._encoder_frame(sample)
            reported = getattr(plant, "reported", None)
            if reported is not None:  # the plant's trace records what the wire carried (f32 turns)
                pos, vel = self.codec.decode(Cmd.GET_ENCODER_ESTIMATES, frame.data)
                per_turn = sample.counts_per_unit * self.s.units_per_turn
                reported(k, round(pos * per_turn), round(vel * per_turn))
            return (frame,)
        if cmd == Cmd.GET_ERROR:
            if self.gen.name != "0.6":
                return ()  # 0.5's 0x03 is Get_Motor_Error, which the emulator does not model
            return (self._frame(cmd, self.codec.encode(cmd, self.axis_error, self.axis_error)),)
        applied = self.last_sample.applied_torque if self.last_sample is not None else 0.0
        if cmd == Cmd.GET_TORQUES:
            if self.gen.name != "0.6":
                return ()  # 0.5's 0x1C is Get_ADC_Voltage
            return (self._frame(cmd, self.codec.encode(cmd, applied, applied)),)
        iq = applied / self.s.torque_constant  # Iq_Setpoint is after the current limit: the applied torque
        return (self._frame(Cmd.GET_IQ, self.codec.encode(Cmd.GET_IQ, iq, iq)),)

    def _encoder_frame(self, sample: DriveSample) -> Frame:
        per_turn = sample.counts_per_unit * self.s.units_per_turn  # counts per turn
        pos = sample.position_counts / per_turn
        vel = sample.velocity_counts / per_turn
        return self._frame(Cmd.GET_ENCODER_ESTIMATES, self.codec.encode(Cmd.GET_ENCODER_ESTIMATES, pos, vel))

    def heartbeat(self) -> Frame:
        state = int(self.state)
        if self.gen.name == "0.5":
            data = self.codec.encode(Cmd.HEARTBEAT, self.axis_error, state, int(self.motor_error), 0, 0, 1)
        else:
            data = self.codec.encode(Cmd.HEARTBEAT, self.axis_error, state, int(self.procedure_result), 1)
        return self._frame(Cmd.HEARTBEAT, data)

    def cyclic(self, plant: PlantPort, now: float) -> Sequence[Frame]:
        self._follow_stage(plant)
        out: list[Frame] = []
        for cmd, rate in self._rates.items():
            if rate <= 0:
                continue
            last = self._last_sent.get(cmd)
            if last is not None and now - last < rate - 1e-9:  # the firmware counts whole ms ticks
                continue
            self._last_sent[cmd] = now
            if cmd == Cmd.HEARTBEAT:
                out.append(self.heartbeat())
            elif plant.started:  # the encoder runs with the physics, from the first period on
                sample = plant.sample(plant.period)
                self.last_sample = sample
                out.append(self._encoder_frame(sample))
        return out

    def next_due(self, now: float) -> float | None:
        due = [
            now if cmd not in self._last_sent else self._last_sent[cmd] + rate
            for cmd, rate in self._rates.items()
            if rate > 0
        ]
        return min(due) if due else None


def odrive_settings(profile: ProfileSettings) -> OdriveSettings:
    """The ODrive settings of a run: the profile options, with ``--node`` as the node id."""
    options = dict(profile.options)
    if profile.node is not None:
        options["node_id"] = profile.node
    try:
        return OdriveSettings.from_mapping(options)
    except ValueError as exc:
        raise ProfileError(str(exc)) from None
