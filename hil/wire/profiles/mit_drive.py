"""The emulated MIT-mode motor (Katz motor-control firmware; CubeMars/T-Motor AK in MIT mode).

As the firmware (bgkatz/motorcontrol, ``CAN1_RX0_IRQHandler``, ``update_fsm`` and ``torque_control``):

- every frame to the motor's id is answered with a reply holding position, velocity and torque;
- ``FF…FC`` enters motor mode (power stage on, zero commands); in motor mode it is ignored (but still
  answered) — the rig's master uses it as the poll that opens a period; ``FF…FD`` leaves motor mode (zero
  commands, stage off); ``FF…FE`` sets the current position as zero, only outside motor mode;
- any other 8-byte frame is a command: the drive applies ``kp (p_des - p) + kd (v_des - v) + t_ff``,
  limited to ±t_max; a command resets the CAN timeout. When commands stop, the firmware zeroes them and
  stays in motor mode: here the power stage's watchdog drops the torque, and the next command resumes.

The position/velocity terms are evaluated when a command arrives, with the drive's latest sample, and
held until the next (the firmware re-evaluates them every current-loop cycle); with kp = kd = 0, as the
rig's controller sends, the applied torque is exactly the 12-bit t_ff.

Timing ("command → reply"): a poll (enter-motor-mode while in motor mode) opens the next period
(``PlantPort.open_period``; in lockstep one control period of physics with the held command) and its
reply is that period's feedback. A command's reply carries the latest sample. The emulator's run ends
(``done``) when the master leaves motor mode after the first period.

Lockstep, a repeated poll: the master sends each period's command with the next period's poll, and when
a period's reply does not come (the poll or the reply was lost) it sends the poll again. A real motor has
no periods; the emulated one must not run a period of physics twice (the run would no longer be the
offline run, and the master's count would be one reply ahead). MIT frames carry no period number, so a
poll with no command since the last poll is taken as a repeat: answered with the same sample, the plant
not moved. What this cannot tell apart: a lost *command* frame (the next poll then looks like a repeat,
and the plant's periods lag the master's by one from there on, like a realtime skipped period). Realtime
is unchanged: the wall clock moves the plant, each poll samples it.
"""

from __future__ import annotations

from collections.abc import Sequence

from hil.wire.profile import Clocking, DriveSample, DriveSide, Filters, Frame, PlantPort, ProfileError, ProfileSettings
from hil.wire.profiles.mit_wire import (
    ENTER_MOTOR_MODE,
    EXIT_MOTOR_MODE,
    SET_ZERO,
    MitReply,
    MitSettings,
    pack_reply,
    unpack_command,
    unpack_reply,
)

# stage faults as the CubeMars error byte reports them (the CAN timeout is no fault in MIT mode)
_ERROR_OF_FAULT = {"over_temperature": 1, "over_current": 2, "over_voltage": 3, "under_voltage": 4, "encoder": 5}


def mit_settings(profile: ProfileSettings) -> MitSettings:
    """The MIT settings of a run: the profile options, with ``--node`` as the motor id."""
    options = dict(profile.options)
    if profile.node is not None:
        options["motor_id"] = profile.node
    try:
        return MitSettings.from_mapping(options)
    except ValueError as exc:
        raise ProfileError(str(exc)) from None


class MitDrive(DriveSide):
    clocking = Clocking.REPLY

    def __init__(self, profile: ProfileSettings) -> None:
        self.s = mit_settings(profile)
        self.r = self.s.ranges
        self.motor_mode = False
        self.zero_offset = 0.0  # rad: where "set zero" put the reported zero
        self.polls = 0
        self.commanded = False  # a command arrived since the last poll (lockstep: tells a repeated poll)
        self.last: DriveSample | None = None
        self.temperature = 25
        self.done = False
        self.exit_reason = ""

    def can_filters(self) -> Filters:
        return [{"can_id": self.s.motor_id, "can_mask": 0x7FF, "extended": False}]

    def accepts(self, frame: Frame) -> bool:
        return not (frame.is_extended_id or frame.is_remote_frame) and frame.arbitration_id == self.s.motor_id

    def waiting_for(self) -> str:
        return f"no poll from a controller for MIT motor {self.s.motor_id} (frames to id 0x{self.s.motor_id:03X})"

    def on_frame(self, frame: Frame, plant: PlantPort, now: float) -> Sequence[Frame]:
        data = bytes(frame.data)
        stage = plant.stage
        if data == ENTER_MOTOR_MODE:
            if self.motor_mode:  # ignored by the firmware in motor mode: the rig's period poll
                expected = plant.expected_period()
                if expected is not None and plant.started and not self.commanded and self.last is not None:
                    return (self._reply(self.last, plant),)  # lockstep: a repeated poll (see the module doc)
                self.commanded = False
                k = self.polls if expected is None else expected
                plant.open_period(k)
                self.polls += 1
                self.last = plant.sample(k)
                reply = self._reply(self.last, plant)
                self._report(k, reply, plant)
                return (reply,)
            else:
                self.motor_mode = True
                stage.enable()
                stage.set_torque(0.0, plant.time)  # reset_foc(): motor mode starts from zero commands
        elif data == EXIT_MOTOR_MODE:
            if self.motor_mode:
                stage.set_torque(0.0, plant.time)
                stage.disable()
            self.motor_mode = False
            if plant.started and not self.done:  # not the master's start-up probes
                self.done = True
                self.exit_reason = "the master left motor mode"
        elif data == SET_ZERO:
            if not self.motor_mode:
                self.zero_offset += self._position(self._latest(plant))
        else:
            try:
                cmd = unpack_command(data, self.r)
            except ValueError as exc:
                plant.reject(f"motor {self.s.motor_id}: {exc}")
                plant.event(f"rejected frame 0x{frame.arbitration_id:03X}: {exc}", "WARN")
                return (self._reply(self._latest(plant), plant),)
            if stage.fault == "watchdog":
                stage.clear_fault()  # the firmware never latches its CAN timeout: commands resume
                if self.motor_mode:
                    stage.enable()
            if self.motor_mode:
                self.commanded = True
                last = self._latest(plant)
                p, v = self._position(last), self._velocity(last)
                torque = cmd.kp * (cmd.p_des - p) + cmd.kd * (cmd.v_des - v) + cmd.t_ff
                stage.set_torque(min(max(torque, -self.r.t_max), self.r.t_max), plant.time)
            else:
                stage.feed_watchdog(plant.time)
        return (self._reply(self._latest(plant), plant),)

    def _report(self, k: int, reply: Frame, plant: PlantPort) -> None:
        """The plant's trace records what the wire carried: 16-bit position, 12-bit velocity."""
        reported = getattr(plant, "reported", None)
        if reported is None or self.last is None:
            return
        r = unpack_reply(reply.data, self.r)
        per_unit = self.last.counts_per_unit * self.s.units_per_rad
        reported(k, round((r.position + self.zero_offset) * per_unit), round(r.velocity * per_unit))

    def _latest(self, plant: PlantPort) -> DriveSample:
        """The latest period's sample (sampling again would count as a period of its own)."""
        if self.last is None:
            self.last = plant.sample(0)
        return self.last

    def _position(self, sample: DriveSample) -> float:
        return sample.position_counts / sample.counts_per_unit / self.s.units_per_rad - self.zero_offset

    def _velocity(self, sample: DriveSample) -> float:
        return sample.velocity_counts / sample.counts_per_unit / self.s.units_per_rad

    def _reply(self, sample: DriveSample, plant: PlantPort) -> Frame:
        fault = plant.stage.fault
        error = 0 if fault in (None, "watchdog") else _ERROR_OF_FAULT.get(fault, 2)
        reply = MitReply(
            self.s.motor_id,
            self._position(sample),
            self._velocity(sample),
            sample.applied_torque,
            self.temperature,
            error,
        )
        return Frame(self.s.master_id, pack_reply(reply, self.r, self.s.reply_length))
