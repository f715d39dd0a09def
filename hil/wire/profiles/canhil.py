"""The ``canhil`` profile: the rig's own drive protocol (``dbc/canhil.dbc``), both of its sides.

Clocking is a SYNC echo: the master sends ``Sync`` (cycle k); the drive answers with ``EncoderFb`` and
``DriveStatus`` that carry the low byte of k; the master then sends ``TorqueCmd`` (torque, a rolling
counter, Enable, Fault_Reset, and a CRC as AUTOSAR E2E Profile 1 computes it: :mod:`hil.wire.e2e`),
which the drive applies from then on and echoes in the next status. A command whose CRC does not match
is rejected and counted (``crc_errors``), never applied.
Both nodes send a heartbeat every 100 ms with their state and their mode (lockstep or realtime), which
is the start-up handshake: a master starts only after hearing a drive for three heartbeat periods with
no other master on the bus, and ends the run with Enable = 0 and a ``Done`` heartbeat.

Which messages and signals the protocol needs is fixed here; where they sit in the frame, their scaling
and ranges come from the DBC, so a DBC that moves a signal or changes a scale changes the wire format
without touching code. The node id (default 1) moves the drive's own frames as CANopen's pre-defined
connection set does (``0x100 + node``, ``0x180 + node``, ``0x280 + node``, ``0x700 + node``); SYNC and the
controller heartbeat are bus-wide.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

from hil.wire.codec import DbcError, FrameError, FrameIdError, MessageCodec, shared_codec
from hil.wire.e2e import e2e_p01_crc_of, e2e_p01_source
from hil.wire.frames import DriveState, Mode
from hil.wire.profile import (
    NO_EXTRA,
    BusBusy,
    Clocking,
    DriveFault,
    DriveSample,
    DriveSide,
    DriveSilent,
    Feedback,
    Filters,
    Frame,
    FusedPeriods,
    MasterSide,
    PlantPort,
    PowerStage,
    Profile,
    ProfileSettings,
)
from hil.wire.profiles.canhil_offline import fused_periods

DBC = Path(__file__).resolve().parents[3] / "dbc" / "canhil.dbc"
DEFAULT_NODE = 1
HEARTBEAT_PERIOD = 0.1  # s, the DBC's GenMsgCycleTime of both heartbeats
LISTEN_PERIODS = 3  # heartbeat periods a master listens for another master before it starts


class NodeState(IntEnum):
    """Heartbeat states of both nodes."""

    BOOT = 0
    READY = 1
    RUNNING = 2
    DONE = 3
    FAULT = 4


# The typed messages below are plain slotted dataclasses (a frozen __init__ costs several times more);
# the per-period paths of both sides work on the codec's value tuples and build none of them.
@dataclass(slots=True)
class Sync:
    cycle: int


@dataclass(slots=True)
class TorqueCmd:
    torque: float
    counter: int
    enable: bool
    fault_reset: bool = False


@dataclass(slots=True)
class EncoderFb:
    position_cnt: int
    velocity_cnt: int
    sync: int


@dataclass(slots=True)
class DriveStatus:
    applied_torque: float
    cmd_counter: int
    state: int
    saturated: bool
    fault_watchdog: bool
    fault_bad_frame: bool
    sync: int
    rejected_frames: int


@dataclass(slots=True)
class Heartbeat:
    sender: str  # "drive" or "controller"
    state: int
    counter: int
    mode: int = 0  # a Mode value: how the sender keeps time


CanhilFrame = Sync | TorqueCmd | EncoderFb | DriveStatus | Heartbeat

# message -> the signals the rig reads/writes, in the order of the dataclass fields
_LAYOUT: dict[str, tuple[str, ...]] = {
    "Sync": ("Sync_Cycle",),
    "TorqueCmd": ("Torque_Cmd", "Cmd_Counter", "Enable", "Fault_Reset", "Cmd_Crc"),
    "EncoderFb": ("Position_Cnt", "Velocity_Cnt", "Fb_Sync"),
    "DriveStatus": (
        "Applied_Torque",
        "Cmd_Counter_Echo",
        "Drive_State",
        "Saturated",
        "Fault_Watchdog",
        "Fault_Bad_Frame",
        "Status_Sync",
        "Rejected_Frames",
    ),
    "Drive_Heartbeat": ("Drive_Hb_State", "Drive_Hb_Counter", "Drive_Hb_Mode"),
    "Controller_Heartbeat": ("Ctrl_Hb_State", "Ctrl_Hb_Counter", "Ctrl_Hb_Mode"),
}
_PER_NODE = ("TorqueCmd", "EncoderFb", "DriveStatus", "Drive_Heartbeat")  # ids move with the node id


_BYTES = tuple(bytes((b,)) for b in range(256))  # a CRC value as its one-byte string


class FrameCrcError(FrameError):
    """A frame whose end-to-end CRC does not match its data id and payload (corrupted on the way)."""


def _crc_byte(codec: MessageCodec, signal: str, dbc_name: str) -> int:
    """The byte that carries ``signal``: the E2E CRC must be one whole unscaled byte of the frame."""
    sig = next(s for s in codec.message.signals if s.name == signal)
    little = sig.byte_order == "little_endian"
    aligned = sig.start % 8 == (0 if little else 7)
    if sig.length != 8 or not aligned or sig.is_signed or sig.scale != 1 or sig.offset != 0:
        raise DbcError(
            f"{dbc_name}: {codec.name}.{signal} must be one whole unsigned byte (8 bits from a byte "
            f"boundary, scale 1, offset 0) to carry the E2E CRC; got start {sig.start}, length {sig.length}"
        )
    return sig.start // 8


class _Port:
    """Encode/decode one message by the rig's field order, whatever order the DBC lists signals in."""

    def __init__(self, codec: MessageCodec, fields: tuple[str, ...], frame_id: int) -> None:
        self.codec = codec
        self.frame_id = frame_id
        self.is_extended_id = codec.is_extended_id
        order = [codec.signals.index(f) for f in fields]
        self.identity = order == list(range(len(codec.signals)))  # the DBC lists them in the rig's order
        self._order = order
        self._n = len(codec.signals)
        self.limits = {f: codec.limits[f] for f in fields}
        # in the DBC's own order (the rig's DBC): the compiled functions themselves, no call in between
        self.encode: Callable[..., bytes] = codec.encode if self.identity else self._encode_reordered
        self.decode: Callable[[bytes | bytearray], tuple] = codec.decode if self.identity else self._decode_reordered

    def _encode_reordered(self, *values: float | int) -> bytes:
        full: list[float | int] = [0] * self._n
        for pos, value in zip(self._order, values, strict=True):
            full[pos] = value
        return self.codec.encode(*full)

    def _decode_reordered(self, data: bytes | bytearray) -> tuple:
        raw = self.codec.decode(data)
        return tuple(raw[i] for i in self._order)


class CanhilCodec:
    """Typed access to the canhil frames of one node. Raises FrameError (naming message, signal and value)."""

    def __init__(self, dbc_path: str | Path | None = None, node: int | None = None) -> None:
        self.dbc = shared_codec(dbc_path or DBC)
        self.node = DEFAULT_NODE if node is None else node
        if not 1 <= self.node <= 127:
            raise FrameError(f"--node: the canhil node id must be 1..127, got {self.node}")
        ports: dict[str, _Port] = {}
        for name, fields in _LAYOUT.items():
            codec = self.dbc.require(name, fields)
            shift = self.node - DEFAULT_NODE if name in _PER_NODE else 0
            ports[name] = _Port(codec, fields, codec.frame_id + shift)
        self.sync, self.cmd, self.fb = ports["Sync"], ports["TorqueCmd"], ports["EncoderFb"]
        self.status = ports["DriveStatus"]
        self.drive_hb, self.ctrl_hb = ports["Drive_Heartbeat"], ports["Controller_Heartbeat"]
        self.sync_modulus = 1 << 32
        self.counter_modulus = 256
        # E2E: the command's CRC covers its frame id (the data id) and every other byte of the frame
        self.cmd_crc_byte = _crc_byte(self.cmd.codec, "Cmd_Crc", self.dbc.path.name)
        self._cmd_length = self.cmd.codec.length
        # the CRC as a function of this node's command bytes alone (the data id folded in ahead)
        self._cmd_crc = e2e_p01_crc_of(self.cmd.frame_id, self._cmd_length, self.cmd_crc_byte)
        # ... and compiled into the command's own encode (the CRC filled in) and decode (None: the CRC does
        # not match), where the DBC lists the command's signals in the rig's order (CRC last)
        crc = e2e_p01_source(self.cmd.frame_id, self._cmd_length, self.cmd_crc_byte)
        self.cmd_e2e = self.cmd.codec.with_crc("Cmd_Crc", crc) if self.cmd.identity else None
        ids = [p.frame_id for p in ports.values()]
        if len(set(ids)) != len(ids) or max(ids) >= 0x800:
            raise FrameError(
                f"{self.dbc.path.name}: node {self.node}: the rig's messages must have distinct 11-bit "
                f"frame ids, got {', '.join(f'{n} 0x{p.frame_id:X}' for n, p in ports.items())}"
            )
        self._decoders: dict[int, Callable[[bytes | bytearray], CanhilFrame]] = {
            self.sync.frame_id: self._dec_sync,
            self.cmd.frame_id: self._dec_cmd,
            self.fb.frame_id: self._dec_fb,
            self.status.frame_id: self._dec_status,
            self.drive_hb.frame_id: self._dec_drive_hb,
            self.ctrl_hb.frame_id: self._dec_ctrl_hb,
        }

    @property
    def torque_range(self) -> tuple[float, float]:
        return self.cmd.limits["Torque_Cmd"]

    # -- encode ----------------------------------------------------------------------------------
    def encode_sync(self, cycle: int) -> bytes:
        return self.sync.encode(cycle % self.sync_modulus)

    def encode_cmd(self, torque: float, counter: int, enable: bool, fault_reset: bool = False) -> bytes:
        if self.cmd_e2e is not None:
            return self.cmd_e2e[0](torque, counter % self.counter_modulus, int(enable), int(fault_reset))
        data = self.cmd.encode(torque, counter % self.counter_modulus, int(enable), int(fault_reset), 0)
        i = self.cmd_crc_byte  # the CRC skips its own byte: computed on the frame with a 0 there
        return data[:i] + _BYTES[self._cmd_crc(data)] + data[i + 1 :]

    def cmd_crc_problem(self, data: bytes | bytearray) -> str | None:
        """Why a TorqueCmd payload fails the E2E check (None if it passes; a wrong length is the
        codec's to report)."""
        if len(data) != self._cmd_length:
            return None
        want = self._cmd_crc(data)
        got = data[self.cmd_crc_byte]
        if got == want:
            return None
        return f"TorqueCmd: E2E CRC 0x{got:02X} does not match the payload (expected 0x{want:02X})"

    def encode_fb(self, position_cnt: int, velocity_cnt: int, sync: int) -> bytes:
        return self.fb.encode(position_cnt, velocity_cnt, sync & 0xFF)

    def encode_status(self, s: DriveStatus) -> bytes:
        return self.status.encode(
            s.applied_torque,
            s.cmd_counter,
            int(s.state),
            int(s.saturated),
            int(s.fault_watchdog),
            int(s.fault_bad_frame),
            s.sync & 0xFF,
            min(s.rejected_frames, 255),
        )

    def encode_heartbeat(self, sender: str, state: int, counter: int, mode: int = 0) -> bytes:
        port = self.drive_hb if sender == "drive" else self.ctrl_hb
        return port.encode(int(state), counter & 0xFF, int(mode))

    # -- decode ----------------------------------------------------------------------------------
    def decode(self, frame_id: int, data: bytes | bytearray) -> CanhilFrame:
        decoder = self._decoders.get(frame_id)
        if decoder is None:
            raise FrameIdError(f"frame id 0x{frame_id:X} is not a canhil rig frame")
        return decoder(data)

    def _dec_sync(self, data: bytes | bytearray) -> Sync:
        return Sync(*self.sync.decode(data))

    def _dec_cmd(self, data: bytes | bytearray) -> TorqueCmd:
        # integrity before content: a corrupted frame is a CRC error, whatever its signals say
        problem = self.cmd_crc_problem(data)
        if problem:
            raise FrameCrcError(problem)
        t, c, e, r, _crc = self.cmd.decode(data)
        return TorqueCmd(t, c, bool(e), bool(r))

    def _dec_fb(self, data: bytes | bytearray) -> EncoderFb:
        return EncoderFb(*self.fb.decode(data))

    def _dec_status(self, data: bytes | bytearray) -> DriveStatus:
        t, c, st, sat, wd, bad, sy, rej = self.status.decode(data)
        return DriveStatus(t, c, st, bool(sat), bool(wd), bool(bad), sy, rej)

    def _dec_drive_hb(self, data: bytes | bytearray) -> Heartbeat:
        return Heartbeat("drive", *self.drive_hb.decode(data))

    def _dec_ctrl_hb(self, data: bytes | bytearray) -> Heartbeat:
        return Heartbeat("controller", *self.ctrl_hb.decode(data))


class HeartbeatTimer:
    """A heartbeat due every ``period`` seconds of the node's liveness clock, the first at once."""

    def __init__(self, period: float = HEARTBEAT_PERIOD) -> None:
        self.period = period
        self.next: float | None = None
        self.counter = 0

    def due(self, now: float) -> bool:
        if self.next is None or now >= self.next:
            self.next = now + self.period
            self.counter = (self.counter + 1) & 0xFF
            return True
        return False


def apply_command(stage: PowerStage, cmd: TorqueCmd, now: float) -> None:
    """What a canhil drive does with an accepted (decoded, in-range) command; it feeds the watchdog.

    A latched fault gives zero torque until the controller clears it (Fault_Reset, or Enable = 0).
    Clearing leads to DISABLED, as a CiA 402 fault reset does: torque needs a later enabled command,
    never the clearing frame itself."""
    apply_torque(stage, cmd.torque, cmd.enable, cmd.fault_reset, now)


def apply_torque(stage: PowerStage, torque: float, enable: bool, fault_reset: bool, now: float) -> None:
    """:func:`apply_command` on the decoded values (the drive's per-period path builds no TorqueCmd)."""
    stage.feed_watchdog(now)
    if stage.state == DriveState.FAULT:
        if fault_reset or not enable:
            stage.clear_fault()
        return
    if enable:
        stage.enable()
        stage.set_torque(torque, now)
    else:
        stage.disable()


def _wrap(value: int, lo: int, hi: int) -> int:
    span = hi - lo + 1
    return (value - lo) % span + lo


_STATES = dict(DriveState._value2member_map_)  # Drive_State value -> DriveState (an unknown one: FAULT)
HB_WINDOW = 10  # drive heartbeats looked at for a second source
HB_ANOMALIES = 3  # counter going back or standing still this often in the window: two drives
COUNTER_MAX_DELTA = 3  # lockstep: a counter may move on by up to this (two commands lost in between)
COUNTER_ERRORS_TO_FAULT = 3  # rejections for the counter in a row that latch a fault


class CanhilDrive(DriveSide):
    """The emulated drive's side: SYNC echo, TorqueCmd, EncoderFb + DriveStatus, heartbeats."""

    clocking = Clocking.SYNC_ECHO

    def __init__(self, settings: ProfileSettings) -> None:
        self.codec = c = CanhilCodec(settings.dbc, settings.node)
        self.mode = Mode.of(settings.mode)
        self.mode_name = "lockstep" if self.mode == Mode.LOCKSTEP else "realtime"
        self.bus_name = settings.bus
        self.hb = HeartbeatTimer()
        self.counter = 0  # Cmd_Counter of the last accepted command, echoed in DriveStatus
        self.started = False
        self.warned_mode = False
        self.done = False
        self.exit_reason = ""
        self.last_sync: int | None = None  # the last SYNC answered
        # TorqueCmd's rolling counter, checked the way AUTOSAR E2E profiles do: a duplicate, a stale
        # (older) or a jumped counter is rejected and counted; N rejections in a row latch a fault
        opts = settings.options
        # realtime: an overrun skips whole periods, so their commands never exist; only duplicates and
        # stale (older) counters are errors there
        default_delta = COUNTER_MAX_DELTA if self.mode == Mode.LOCKSTEP else 127
        self.counter_max_delta = int(opts.get("counter_max_delta", default_delta))
        self.counter_errors_to_fault = int(opts.get("counter_errors_to_fault", COUNTER_ERRORS_TO_FAULT))
        if not 1 <= self.counter_max_delta < 128 or self.counter_errors_to_fault < 1:
            raise ValueError(
                f"canhil: counter_max_delta must be 1..127 and counter_errors_to_fault >= 1, got "
                f"{self.counter_max_delta!r} and {self.counter_errors_to_fault!r}"
            )
        self._last_counter: int | None = None
        self.counter_errors = 0  # commands rejected for their counter
        self.crc_errors = 0  # commands rejected for their E2E CRC (corrupted on the way)
        self.commands_lost = 0  # gaps in the counter of accepted commands
        self._counter_errors_in_row = 0
        self._last_answer: tuple[bytes, bytes] | None = None  # (EncoderFb, DriveStatus) data of last_sync
        self.repeated_syncs = 0  # lockstep: SYNCs the master sent again (its answer was lost): re-answered
        # realtime: how far a SYNC may lead the drive's own clock (first SYNC late, jitter) and still be real
        self._sync_lead = max(50, math.ceil(0.25 / settings.period)) if settings.period else 50
        # drive heartbeats and answers too: a second drive answering the same SYNCs would corrupt both runs
        # (our own frames never come back to us: whoever sends these is another drive)
        self._ids = (
            c.cmd.frame_id,
            c.sync.frame_id,
            c.ctrl_hb.frame_id,
            c.drive_hb.frame_id,
            c.fb.frame_id,
            c.status.frame_id,
        )
        self.second_drive: str | None = None  # what gave another drive away, once seen
        self._ctrl_counter: int | None = None  # the running controller's heartbeat counter, last seen
        self.foreign_done = 0  # Done heartbeats not from the controller running us: ignored
        lo, hi = c.fb.limits["Position_Cnt"]
        self._pos_range = (int(lo), int(hi))
        vlo, vhi = c.fb.limits["Velocity_Cnt"]
        self._vel_range = (int(vlo), int(vhi))
        # the per-period path: frame ids and the codec's functions, looked up once
        self._sync_id, self._cmd_id = c.sync.frame_id, c.cmd.frame_id
        self._fb_id, self._status_id = c.fb.frame_id, c.status.frame_id
        self._decode_sync, self._decode_cmd = c.sync.decode, c.cmd.decode
        self._cmd_crc_problem = c.cmd_crc_problem
        self._encode_fb, self._encode_status = c.fb.encode, c.status.encode

    def can_filters(self) -> Filters:
        return [{"can_id": fid, "can_mask": 0x7FF, "extended": False} for fid in self._ids]

    def accepts(self, frame: Frame) -> bool:
        # classical data frames only: an FD frame's payload under a known id is not a command
        return not (frame.is_extended_id or frame.is_remote_frame or frame.is_fd) and frame.arbitration_id in self._ids

    def on_frame(self, frame: Frame, plant: PlantPort, now: float) -> Sequence[Frame]:
        c, fid = self.codec, frame.arbitration_id
        # the two frames of every period, on the codec's value tuples; a frame that does not decode
        # takes the general path below, which rejects it
        if fid == self._sync_id:
            try:
                (k,) = self._decode_sync(frame.data)
            except FrameError:
                pass
            else:
                return self._on_sync(k, plant)
        elif fid == self._cmd_id and self._cmd_crc_problem(frame.data) is None:
            # integrity before content: a frame failing its CRC takes the general path, which counts it
            try:
                torque, counter, enable, fault_reset, _crc = self._decode_cmd(frame.data)
            except FrameError:
                pass
            else:
                problem = self._check_counter(counter)
                if problem:
                    self._counter_rejected(counter, problem, plant)
                    return ()
                self._counter_errors_in_row = 0
                self.counter = counter
                apply_torque(plant.stage, torque, bool(enable), bool(fault_reset), plant.time)
                return ()
        try:
            decoded = c.decode(fid, frame.data)
        except FrameCrcError as exc:
            self.crc_errors += 1
            plant.reject(f"{exc}: not applied")
            plant.event(f"rejected command frame: {exc}", "WARN")
            return ()
        except FrameError as exc:
            plant.reject(str(exc))  # never applied, counted, flagged in the next status
            what = "command frame" if fid == c.cmd.frame_id else "frame"
            plant.event(f"rejected {what}: {exc}", "WARN")
            return ()
        if isinstance(decoded, TorqueCmd):
            problem = self._check_counter(decoded.counter)
            if problem:
                self._counter_rejected(decoded.counter, problem, plant)
                return ()
            self._counter_errors_in_row = 0
            self.counter = decoded.counter
            apply_command(plant.stage, decoded, plant.time)
            return ()
        if isinstance(decoded, Sync):
            return self._on_sync(decoded.cycle, plant)
        if isinstance(decoded, Heartbeat):
            self._on_heartbeat(decoded, fid, plant)
        elif isinstance(decoded, EncoderFb | DriveStatus):
            self._another_drive(f"its {type(decoded).__name__} 0x{fid:X}", plant)
        return ()

    def _another_drive(self, evidence: str, plant: PlantPort) -> None:
        """A second source of this drive's frames is on the bus: neither answer can be trusted. Before the
        run: refuse to start; during it: latch a fault (zero torque), which the master sees in our status."""
        if not self.started:
            raise BusBusy(
                f"another drive is already on bus {self.bus_name!r} ({evidence} is on the bus); "
                "stop it or use another bus/channel"
            )
        if self.second_drive is None:
            self.second_drive = evidence
            plant.stage.trip("second drive")
            plant.event(f"another drive answers on this bus ({evidence}): fault, torque -> 0", "ERROR")

    def _check_counter(self, counter: int) -> str | None:
        """Why a command with this counter must not be applied; None if it may."""
        last = self._last_counter
        if last is None:  # the first command of the run: nothing to compare
            self._last_counter = counter
            return None
        delta = (counter - last) % 256
        if delta == 0:
            return "duplicate of the last accepted command (a repeated or replayed frame)"
        if delta >= 128:
            return f"stale: behind the last accepted counter {last}"
        if delta > self.counter_max_delta:
            self._last_counter = counter  # resynchronise: the next one in order is accepted again
            return f"jumped by {delta} from {last} (more than {self.counter_max_delta - 1} command(s) lost)"
        self._last_counter = counter
        self.commands_lost += delta - 1  # accepted, but the ones in between never arrived
        return None

    def _counter_rejected(self, counter: int, problem: str, plant: PlantPort) -> None:
        self.counter_errors += 1
        self._counter_errors_in_row += 1
        reason = f"TorqueCmd counter {counter}: {problem}: not applied"
        plant.reject(reason)
        plant.event(reason, "WARN")
        stage = plant.stage
        if self._counter_errors_in_row >= self.counter_errors_to_fault and stage.state == DriveState.ENABLED:
            stage.trip("counter")
            plant.event(f"{self._counter_errors_in_row} command counter errors in a row: fault, torque -> 0", "ERROR")

    def _on_sync(self, k: int, plant: PlantPort) -> Sequence[Frame]:
        # lockstep time is the SYNC count: exactly SYNC 0, 1, 2, ...; anything else (a stray frame, a
        # second controller) must not move the plant
        expected = plant.expected_period()
        if expected is not None and k != expected and k == self.last_sync:
            # the master sent SYNC k again: our answer to it was lost. Answer again, do not advance
            self.repeated_syncs += 1
            plant.event(f"SYNC {k} again (the answer was lost): answered again", "WARN")
            return self._frames(self._last_answer) if self._last_answer is not None else ()
        if expected is None:
            # realtime: SYNCs only move forward (overruns skip some), and never far ahead of the drive's
            # own clock: SYNC 0xFFFFFFFF or 3,000,000 from a stray node is not a period of this run
            last = self.last_sync
            lead = plant.period + self._sync_lead
            if (last is not None and k <= last) or k > lead:
                why = (
                    f"not after SYNC {last}"
                    if last is not None and k <= last
                    else f"more than {self._sync_lead} periods ahead of the drive's period {plant.period}"
                )
                reason = f"SYNC {k} out of sequence ({why}): ignored"
                plant.reject(reason)
                plant.event(reason, "WARN")
                return ()
        elif k != expected:
            reason = f"SYNC {k} out of sequence (expected {expected}): ignored"
            plant.reject(reason)
            plant.event(reason, "WARN")
            return ()
        if not self.started:
            self.started = True
            plant.event(f"SYNC 0: {self.mode_name} run started", "INFO")
        plant.open_period(k)
        self.last_sync = k
        self._last_answer = answer = self._answer(plant.sample(k), k, plant)
        return self._frames(answer)

    def _frames(self, answer: tuple[bytes, bytes]) -> tuple[Frame, Frame]:
        return (Frame(self._fb_id, answer[0]), Frame(self._status_id, answer[1]))

    def _answer(self, s: DriveSample, k: int, plant: PlantPort) -> tuple[bytes, bytes]:
        """The data of period k's EncoderFb and DriveStatus (kept as data: a Frame is built only to send)."""
        # what encode_fb and encode_status do, on the values (no DriveStatus built per period)
        pos, vel = s.position_counts, s.velocity_counts
        lo, hi = self._pos_range
        counts = pos if lo <= pos <= hi else _wrap(pos, lo, hi)  # a real encoder counter wraps
        vlo, vhi = self._vel_range
        if vel < vlo or vel > vhi:
            vel = vlo if vel < vlo else vhi
        if counts != pos or vel != s.velocity_counts:
            plant.reported(k, counts, vel)
        low = k & 0xFF
        status = self._encode_status(
            s.applied_torque,
            self.counter,
            int(s.state),
            int(s.saturated),
            int(s.fault == "watchdog"),
            int(s.bad_frame),
            low,
            s.rejected_frames if s.rejected_frames < 255 else 255,
        )
        return (self._encode_fb(counts, vel, low), status)

    def _on_heartbeat(self, hb: Heartbeat, fid: int, plant: PlantPort) -> None:
        if hb.sender == "drive":
            self._another_drive(f"its heartbeat 0x{fid:X}", plant)
            return
        if hb.state == NodeState.DONE:
            if self._from_our_controller(hb):
                self.done = True
                self.exit_reason = "controller finished"
            else:
                # a tool, or a second controller that gave up its handshake, says Done: not ours to end
                self.foreign_done += 1
                plant.event(
                    f"a Done heartbeat (counter {hb.counter}) not from the controller running this drive: ignored",
                    "WARN",
                )
            return
        if self.started and hb.state == NodeState.RUNNING:
            self._ctrl_counter = hb.counter
        if hb.mode != self.mode and not self.warned_mode:
            # the controller refuses by itself when it sees our heartbeat; the drive stays up
            self.warned_mode = True
            plant.event(
                f"a controller in {Mode(hb.mode).name.lower()} mode is on the bus; this drive runs {self.mode_name}",
                "WARN",
            )

    def _from_our_controller(self, hb: Heartbeat) -> bool:
        """Only the controller that runs this drive ends the run: it has started it (SYNC 0), and its
        Done continues its own heartbeat counter (it repeats the last one, or a few were lost)."""
        if not self.started:
            return False
        if self._ctrl_counter is None:  # no heartbeat of it seen yet (a test playing controller): trust it
            return True
        return (hb.counter - self._ctrl_counter) % 256 <= 3

    def shutdown(self, plant: PlantPort, now: float) -> Sequence[Frame]:
        """A last heartbeat on every exit path (SIGTERM, Ctrl-C, the master gone, done): DONE, the drive
        left. A master still running learns it at once instead of after its liveness timeout."""
        c = self.codec
        counter = (self.hb.counter + 1) & 0xFF
        return (Frame(c.drive_hb.frame_id, c.encode_heartbeat("drive", NodeState.DONE, counter, self.mode)),)

    def waiting_for(self) -> str:
        return "no SYNC from a controller"

    def cyclic(self, plant: PlantPort, now: float) -> Sequence[Frame]:
        if not self.hb.due(now):
            return ()
        if plant.stage.state == DriveState.FAULT:
            state = NodeState.FAULT
        else:
            state = NodeState.RUNNING if self.started else NodeState.READY
        c = self.codec
        return (Frame(c.drive_hb.frame_id, c.encode_heartbeat("drive", state, self.hb.counter, self.mode)),)

    def next_due(self, now: float) -> float | None:
        return self.hb.next


class CanhilMaster(MasterSide):
    """The controller's side: heartbeat handshake, SYNC, matching the echo, Enable = 0 + Done on exit."""

    clocking = Clocking.SYNC_ECHO

    def __init__(self, settings: ProfileSettings) -> None:
        self.codec = c = CanhilCodec(settings.dbc, settings.node)
        self.mode = Mode.of(settings.mode)
        self.mode_name = "lockstep" if self.mode == Mode.LOCKSTEP else "realtime"
        self.bus_name = settings.bus
        self.cpu = settings.counts_per_unit
        self.torque_range = c.torque_range
        self.hb = HeartbeatTimer()
        self.stale_frames = 0
        self.running = False
        self._started_at: float | None = None
        self._drive_seen = False
        self._want: int | None = None  # the open period
        self._complete = True
        # the open period's EncoderFb and DriveStatus as the codec's value tuples (DBC signal order)
        self._fb: tuple | None = None
        self._st: tuple | None = None
        # a second source of the drive's frames: a different answer for the same period, or the drive's
        # heartbeat counter going backwards or standing still again and again (two counters interleaved)
        self._answer_data: dict[int, bytes] = {}
        self._hb_counter: int | None = None
        self._hb_anomalies: deque[bool] = deque(maxlen=HB_WINDOW)
        self.fb_id, self.st_id, self.hb_id = c.fb.frame_id, c.status.frame_id, c.drive_hb.frame_id
        # the other controllers' heartbeats too: two SYNC masters on one bus must never run together
        self.other_ctrl_id = c.ctrl_hb.frame_id
        self._ids = (self.fb_id, self.st_id, self.hb_id, self.other_ctrl_id)
        self._decode_fb, self._decode_status = c.fb.decode, c.status.decode
        self._encode_sync, self._encode_cmd = c.sync.encode, c.encode_cmd
        self._sync_id, self._cmd_id = c.sync.frame_id, c.cmd.frame_id

    def can_filters(self) -> Filters:
        return [{"can_id": fid, "can_mask": 0x7FF, "extended": False} for fid in self._ids]

    def accepts(self, frame: Frame) -> bool:
        return not (frame.is_extended_id or frame.is_remote_frame or frame.is_fd) and frame.arbitration_id in self._ids

    # -- start-up ------------------------------------------------------------------------------------
    def startup(self, now: float) -> Sequence[Frame]:
        self._started_at = now
        return ()

    def ready(self, now: float) -> bool:
        """A drive heartbeat was seen, and for a few heartbeat periods no other controller was heard,
        nor a drive already running (frames to nobody are lost, so SYNC 0 waits for the drive)."""
        start = now if self._started_at is None else self._started_at
        return self._drive_seen and now - start >= LISTEN_PERIODS * self.hb.period

    def waiting_for(self) -> str:
        return f"no drive heartbeat (frame 0x{self.hb_id:X})"

    @property
    def listen_s(self) -> float:
        return LISTEN_PERIODS * self.hb.period

    def heard_since(self, t: float) -> None:
        if self._started_at is None or t < self._started_at:
            self._started_at = t

    def cyclic(self, now: float) -> Sequence[Frame]:
        if not self.hb.due(now):
            return ()
        state = NodeState.RUNNING if self.running else NodeState.READY
        c = self.codec
        return (Frame(c.ctrl_hb.frame_id, c.encode_heartbeat("controller", state, self.hb.counter, self.mode)),)

    # -- per period ----------------------------------------------------------------------------------
    def on_frame(self, frame: Frame, now: float) -> Feedback | None:
        fid = frame.arbitration_id
        if fid == self.other_ctrl_id:
            if not self.running:
                raise BusBusy(
                    f"another controller is already running on bus {self.bus_name!r} (its heartbeat "
                    f"0x{fid:X} is on the bus); stop it or use another bus/channel"
                )
            return None
        if fid == self.hb_id:
            if not self.running:
                self._check_drive(frame)
            else:
                self._check_heartbeat_sequence(frame)
            return None
        is_fb = fid == self.fb_id
        if not is_fb and fid != self.st_id:
            self.codec.decode(fid, frame.data)  # FrameIdError for an id that is none of the rig's
            return None  # a rig frame the drive never sends (SYNC, TorqueCmd): nothing to complete
        # EncoderFb or DriveStatus, as the codec's value tuples (FrameError: the loop logs and ignores it)
        values = self._decode_fb(frame.data) if is_fb else self._decode_status(frame.data)
        sync = values[2] if is_fb else values[6]
        want = self._want
        if want is not None and sync == want & 0xFF:
            seen = self._answer_data.get(fid)
            if seen is not None and seen != frame.data:
                raise DriveFault(
                    f"two drives answer on bus {self.bus_name!r}: period {want} got two "
                    f"different {'EncoderFb' if is_fb else 'DriveStatus'} frames (0x{fid:X}); stopped"
                )
            self._answer_data[fid] = frame.data
        if want is None or self._complete:
            self.stale_frames += 1
            return None
        if sync != want & 0xFF:
            self.stale_frames += 1
        elif is_fb:
            self._fb = values
        else:
            self._st = values
        if self._fb is None or self._st is None:
            return None
        self._complete = True
        return self._feedback(want, self._fb, self._st)

    def _check_heartbeat_sequence(self, frame: Frame) -> None:
        try:
            hb = self.codec.decode(frame.arbitration_id, frame.data)
        except FrameError:
            return
        if not isinstance(hb, Heartbeat):
            return
        if hb.state == NodeState.DONE:
            raise DriveSilent(
                f"the drive on bus {self.bus_name!r} left the run (its last heartbeat says so) at period {self._want}"
            )
        last, self._hb_counter = self._hb_counter, hb.counter
        if last is None:
            return
        delta = (hb.counter - last) % 256
        self._hb_anomalies.append(delta == 0 or delta >= 128)  # lost ones only jump forward
        if sum(self._hb_anomalies) >= HB_ANOMALIES:
            raise DriveFault(
                f"two drives on bus {self.bus_name!r}: the drive heartbeat's counter went back or "
                f"repeated {sum(self._hb_anomalies)} times in its last {len(self._hb_anomalies)} "
                "beats; stopped"
            )

    def _check_drive(self, frame: Frame) -> None:
        try:
            hb = self.codec.decode(frame.arbitration_id, frame.data)
        except FrameError:
            return
        if not isinstance(hb, Heartbeat):
            return
        if hb.state == NodeState.RUNNING:
            raise BusBusy(
                f"the drive on bus {self.bus_name!r} is already running for another controller; stop "
                "that run or use another bus/channel"
            )
        if hb.mode != self.mode:
            raise BusBusy(
                f"the drive on bus {self.bus_name!r} runs in {Mode(hb.mode).name.lower()} mode, this "
                f"controller in {self.mode_name}: start both with the same --mode"
            )
        self._drive_seen = True

    def _feedback(self, k: int, fb: tuple, st: tuple) -> Feedback:
        """The period's Feedback from EncoderFb (position, velocity, sync) and DriveStatus (torque,
        counter echo, state, saturated, watchdog, bad frame, sync, rejected) values."""
        cpu = self.cpu
        torque, echo, state, saturated, watchdog, _, _, rejected = st
        return Feedback(
            k,
            fb[0] / cpu,
            fb[1] / cpu,
            torque,
            bool(saturated),
            _STATES.get(state, DriveState.FAULT),
            # a latched fault other than the watchdog (e.g. command counter errors) says only FAULT
            ("watchdog",) if watchdog else ("latched",) if state == DriveState.FAULT else (),
            rejected,
            # the counter is the cycle modulo 256: the latest cycle up to k with that low byte
            k - ((k - echo) % 256),
            NO_EXTRA,
        )

    def open_period(self, cycle: int) -> Sequence[Frame]:
        self.running = True
        if cycle != self._want:
            self._answer_data.clear()
        self._want, self._complete, self._fb, self._st = cycle, False, None, None
        return (Frame(self._sync_id, self._encode_sync(cycle % 4294967296)),)  # what encode_sync does

    def command(self, cycle: int, torque: float) -> Sequence[Frame]:
        return (Frame(self._cmd_id, self._encode_cmd(torque, cycle, True)),)

    def fused_offline(self, drive: DriveSide) -> FusedPeriods | None:
        """Offline with a CanhilDrive: both sides' periods in one function (:mod:`.canhil_offline`)."""
        if type(self) is not CanhilMaster or type(drive) is not CanhilDrive:
            return None  # a subclass may change any step: the sides one by one
        return fused_periods(self, drive)

    def stop(self, cycle: int) -> Sequence[Frame]:
        """Enable = 0 (zero torque), then Done three times (a heartbeat can be lost on a busy bus; Done
        is idempotent): the drive ends its run too."""
        c = self.codec
        done = Frame(c.ctrl_hb.frame_id, c.encode_heartbeat("controller", NodeState.DONE, self.hb.counter, self.mode))
        return (Frame(c.cmd.frame_id, c.encode_cmd(0.0, cycle, False)), done, done, done)


PROFILE = Profile(
    name="canhil",
    summary="the rig's own protocol: SYNC echo, torque command with counter, encoder + status, heartbeats",
    clocking=Clocking.SYNC_ECHO,
    make_drive=CanhilDrive,
    make_master=CanhilMaster,
    dbc=DBC,
    default_node=DEFAULT_NODE,
)
