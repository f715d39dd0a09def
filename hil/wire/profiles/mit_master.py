"""The controller's end of MIT mode: enter motor mode, torque by t_ff with kp = kd = 0, exit.

Start-up: probe with "exit motor mode" (harmless: it zeroes the commands) every ``probe_period`` until
the motor answers — the firmware answers every frame, so a reply says it is there and, with the
CubeMars 8-byte reply, that its error byte is clear (else :class:`DriveFault`); wait a moment for
answers to earlier probes, then send "enter motor mode" once and start on its reply. The 6-byte Katz
reply carries no state: an answering motor counts as enabled.

Per period (reply-clocked): :meth:`open_period` sends "enter motor mode" again — the firmware ignores
it in motor mode but answers it like every frame, so its reply is the state at the start of the period
(the emulated motor opens the period on it). Replies are matched to requests by order (each frame gets
exactly one reply, and a reply says nothing of which frame it answers); replies to commands are not
feedback.

In realtime a period's reply may come after its deadline. The count of requests still unanswered is
kept across periods, so a late reply is matched to its own request and dropped as stale
(``stale_frames``), never taken for a later period's (:meth:`close_period`: the loop hands over what
arrived before each period opens; a reply with no request left to answer, a duplicate, is stale too).
A reply that never comes (a lost frame) leaves one request too many counted: every later reply would
look one request old and no period would be answered. No reply says which request it answers, so
only timing tells a lost reply from a late one: a count held up at every period start for
``RESYNC_S`` (at least ``RESYNC_MIN_PERIODS`` starts in a row) while the motor answered in each of
those periods means a lost reply, and the oldest requests are given up (``lost_answers``); late replies
drain the count within a few periods instead. A round trip that stays longer than a period looks the
same: each reply comes during the next period, and once the count is given up that period takes it
(a sample less than a period old; on a bus that loses nothing, ``lost_answers`` says so).

In lockstep the loop waits for each period's reply and, none within its ``RETRY_S`` (0.2 s), opens the
period again: the poll is sent again. After that long nothing sent before is still to be answered (the
request or its reply was lost), so the count starts afresh (the unanswered requests are counted in
``lost_answers``). The emulated motor answers the repeated poll with the same sample, without moving
the plant (see ``mit_drive``).

Each command is clamped to ``torque_ceiling`` (the controller's own limit) and ±t_max, and quantised
to 12 bits as the wire carries it. The reply's torque is what the drive applied (12-bit); ``saturated``
is derived against the quantised command.

Safety: an error byte raises DriveFault; no reply within ``reply_timeout`` raises DriveSilent (the loop's
liveness timeout covers a motor that answers nothing at all); :meth:`stop` sends zero torque, then "exit
motor mode".
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

from hil.wire.frames import DriveState
from hil.wire.profile import (
    Clocking,
    DriveFault,
    DriveSilent,
    Feedback,
    FeedbackQuanta,
    Filters,
    Frame,
    MasterSide,
    ProfileSettings,
)
from hil.wire.profiles.answer_order import give_up_lost
from hil.wire.profiles.mit_drive import mit_settings
from hil.wire.profiles.mit_wire import (
    ENTER_MOTOR_MODE,
    ERROR_CODES,
    EXIT_MOTOR_MODE,
    MitCommand,
    pack_command,
    unpack_command,
    unpack_reply,
)

_STARTUP, _COMMAND, _PROBE, _NONE = -1, -2, -3, -4  # reply tags that are not a period's feedback
# realtime: requests of earlier periods unanswered at every period start for RESYNC_S (and at least
# RESYNC_MIN_PERIODS starts) while the motor answers were lost. A motor that is merely late drains the
# count within a few periods: on a loaded 2-core host at 1 kHz, 1 in 10^4 period starts began a run of 5
# such starts (none longer); at 100 Hz none ran to 2.
RESYNC_S = 0.005
RESYNC_MIN_PERIODS = 3
PROBE_PERIOD = 0.1  # s between start-up probes
SETTLE = 0.1  # s after the first answer before entering motor mode (late answers to probes arrive)


class MitMaster(MasterSide):
    clocking = Clocking.REPLY
    answers_in_order = True

    def __init__(self, profile: ProfileSettings) -> None:
        self.s = mit_settings(profile)
        self.r = self.s.ranges
        limit = min(self.s.torque_ceiling, self.r.t_max)
        self.torque_range = (-limit, limit)
        self.realtime = profile.mode == "realtime"
        per_resync = RESYNC_S / profile.period if profile.period > 0 else 0.0  # the scenario checks the rate
        self.resync_periods = max(RESYNC_MIN_PERIODS, math.ceil(per_resync - 1e-9))
        self.stale_frames = 0
        self.lost_answers = 0
        self.phase = "probing"  # -> "settling" -> "entering" -> "running" -> "stopped"
        self.next_probe = 0.0
        self.settle_until = 0.0
        self.started_at: float | None = None
        self.pending: deque[int] = deque()  # what each reply still to come answers (a cycle or a tag)
        self.last_reply: float | None = None
        self.open_cycle: int | None = None
        self.replies_in_period = 0  # replies since the open period opened
        self.carry_run = 0  # period starts in a row with earlier requests unanswered, the motor answering
        self.carry_least = 0  # ... and the fewest such requests at any of them
        self.last_command = 0.0  # as quantised on the wire
        self.clamped = 0

    def can_filters(self) -> Filters:
        return [{"can_id": self.s.master_id, "can_mask": 0x7FF, "extended": False}]

    def accepts(self, frame: Frame) -> bool:
        return (
            not (frame.is_extended_id or frame.is_remote_frame)
            and frame.arbitration_id == self.s.master_id
            and len(frame.data) in (6, 8)
            and frame.data[0] == self.s.motor_id
        )

    def _send(self, data: bytes, tag: int) -> Frame:
        self.pending.append(tag)
        return Frame(self.s.motor_id, data)

    # -- start-up ------------------------------------------------------------------------------------
    def startup(self, now: float) -> Sequence[Frame]:
        self.started_at = now
        return self.cyclic(now)

    def cyclic(self, now: float) -> Sequence[Frame]:
        if self.phase == "probing" and now >= self.next_probe:
            self.next_probe = now + PROBE_PERIOD
            return (self._send(EXIT_MOTOR_MODE, _PROBE),)
        if self.phase == "settling" and now >= self.settle_until:
            self.phase = "entering"
            self.pending.clear()  # every probe is answered by now (or lost)
            return (self._send(ENTER_MOTOR_MODE, _STARTUP),)
        return ()

    def ready(self, now: float) -> bool:
        return self.phase == "running"

    def waiting_for(self) -> str:
        return (
            f"no reply from MIT motor {self.s.motor_id} (to 'enter motor mode', replies on id 0x{self.s.master_id:03X})"
        )

    # -- feedback ------------------------------------------------------------------------------------
    def on_frame(self, frame: Frame, now: float) -> Feedback | None:
        reply = unpack_reply(bytes(frame.data), self.r)  # ValueError: the loop logs and ignores it
        self.last_reply = now
        tag = self.pending.popleft() if self.pending else _NONE
        if reply.error:
            self.phase = "stopped"
            raise DriveFault(
                f"MIT motor {self.s.motor_id} reports error {reply.error} "
                f"({ERROR_CODES.get(reply.error, 'unknown')}), temperature {reply.temperature} °C"
            )
        if self.phase == "probing":
            self.phase = "settling"
            self.settle_until = now + SETTLE
            return None
        if self.phase in ("settling", "entering"):
            if tag == _STARTUP:
                self.phase = "running"
            return None
        self.replies_in_period += 1
        if tag != self.open_cycle or tag < 0:
            if tag >= 0 or tag == _NONE:  # an earlier period's reply, or one more than was asked for
                self.stale_frames += 1
            return None
        self.open_cycle = None
        return Feedback(
            cycle=tag,
            position=reply.position * self.s.units_per_rad,
            velocity=reply.velocity * self.s.units_per_rad,
            applied_torque=reply.torque,
            saturated=abs(reply.torque - self.last_command) > 1.5 * self.r.torque_lsb,
            state=DriveState.ENABLED,
            extra={"temperature": float(reply.temperature)} if reply.temperature is not None else {},
        )

    def feedback_quanta(self, counts_per_unit: float) -> FeedbackQuanta:
        """The reply's fixed point (16-bit position, 12-bit velocity and torque over the motor's ranges),
        or the emulated encoder's count where that is coarser."""
        r, k = self.r, self.s.units_per_rad
        return FeedbackQuanta(
            position=max(2 * r.p_max / 65535 * k, 1.0 / counts_per_unit),
            velocity=max(2 * r.v_max / 4095 * k, 1.0 / counts_per_unit),
            torque=r.torque_lsb,
            position_range=(-r.p_max * k, r.p_max * k),
        )

    def describe(self, frame: Frame) -> tuple[str, dict[str, float | str]]:
        """A reply as ``hil monitor`` shows it: message name and values (no side effects)."""
        r = unpack_reply(bytes(frame.data), self.r)
        out: dict[str, float | str] = {
            "position": r.position * self.s.units_per_rad,
            "velocity": r.velocity * self.s.units_per_rad,
            "torque": r.torque,
        }
        if r.error is not None:
            out["errors"] = "none" if not r.error else f"{r.error} ({ERROR_CODES.get(r.error, 'unknown')})"
            out["temperature"] = float(r.temperature or 0)
        return "Reply", out

    # -- per period ----------------------------------------------------------------------------------
    def close_period(self) -> None:
        self.open_cycle = None  # a reply to it from now on is stale

    def open_period(self, cycle: int) -> Sequence[Frame]:
        if self.realtime:
            give_up_lost(self, self.replies_in_period)
        elif cycle == self.open_cycle:
            # lockstep, the period opened again (the loop's retry after RETRY_S without its reply): a
            # request or its reply was lost, and nothing sent before is still to be answered. Count
            # afresh, or the count stays one too high and every later period needs a retry too.
            self.lost_answers += len(self.pending)
            self.pending.clear()
        self.open_cycle = cycle
        self.replies_in_period = 0
        return (self._send(ENTER_MOTOR_MODE, cycle),)

    def command(self, cycle: int, torque: float) -> Sequence[Frame]:
        if not math.isfinite(torque):
            raise DriveFault(f"torque command {torque!r} at cycle {cycle} is not a number; not sent")
        lo, hi = self.torque_range
        if not lo <= torque <= hi:  # the loop clamps already; this side never trusts it
            torque = min(max(torque, lo), hi)
            self.clamped += 1
        data = pack_command(MitCommand(0.0, 0.0, 0.0, 0.0, torque), self.r)
        self.last_command = unpack_command(data, self.r).t_ff
        return (self._send(data, _COMMAND),)

    def stop(self, cycle: int) -> Sequence[Frame]:
        self.phase = "stopped"
        zero = pack_command(MitCommand(0.0, 0.0, 0.0, 0.0, 0.0), self.r)
        return (self._send(zero, _COMMAND), self._send(EXIT_MOTOR_MODE, _COMMAND))

    def check(self, now: float) -> None:
        if self.phase != "running" or self.last_reply is None:
            return
        if self.pending and now - self.last_reply > self.s.reply_timeout:
            self.phase = "stopped"
            raise DriveSilent(
                f"MIT motor {self.s.motor_id}: no reply for {now - self.last_reply:.3g} s "
                f"(timeout {self.s.reply_timeout:g} s)"
            )
