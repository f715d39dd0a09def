"""ODrive "CAN Simple": frame ids, enums, error bitmasks and the DBC codec, for firmware 0.5 and 0.6.

Shared by the emulated ODrive (``odrive_drive``), the controller's master (``odrive_master``) and
``hil monitor``. Both generations share the command ids the rig uses (0x07 state, 0x09 encoder
estimates, 0x0B mode, 0x0E torque) and differ in the heartbeat layout, the error bitmask (0.5:
per-component masks; 0.6: one shared mask), Clear_Errors (0.5: no payload; 0.6: an Identify byte) and
the applied-torque message (0.5: Get_Iq only; 0.6: Get_Torques).

Addressing: ``frame id = node_id << 5 | cmd_id`` (6-bit node, 5-bit command, standard ids). Our DBCs
(``dbc/odrive-cansimple-0.5.dbc``, ``-0.6.dbc``) hold the messages of node 0, so the frame id of a DBC
message *is* its command id: any node's frame decodes with ``frame_id & 0x1F``. The official DBCs
generate ``Axis0_``..``Axis7_`` copies instead and so cover nodes 0-7 only; an ODrive may be 0-63.

Units on the wire: turns, turns/s, Nm (f32, little-endian).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields
from enum import IntEnum
from pathlib import Path
from typing import Any

from hil.wire.codec import FrameError, MessageCodec, shared_codec

DBC_DIR = Path(__file__).resolve().parents[3] / "dbc"
NODE_BITS = 5  # the command id's width: node_id << 5
CMD_MASK = 0x1F
MAX_NODE_ID = 0x3F  # standard 11-bit ids: 6 bits of node id


class Cmd(IntEnum):
    HEARTBEAT = 0x01
    ESTOP = 0x02
    GET_ERROR = 0x03  # 0.6 only (0.5: Get_Motor_Error)
    SET_AXIS_STATE = 0x07
    GET_ENCODER_ESTIMATES = 0x09
    SET_CONTROLLER_MODE = 0x0B
    SET_INPUT_TORQUE = 0x0E
    GET_IQ = 0x14
    CLEAR_ERRORS = 0x18
    GET_TORQUES = 0x1C  # 0.6 only (0.5: Get_ADC_Voltage)


class AxisState(IntEnum):
    UNDEFINED = 0
    IDLE = 1
    STARTUP_SEQUENCE = 2
    FULL_CALIBRATION_SEQUENCE = 3
    MOTOR_CALIBRATION = 4
    CLOSED_LOOP_CONTROL = 8


class ControlMode(IntEnum):
    VOLTAGE_CONTROL = 0
    TORQUE_CONTROL = 1
    VELOCITY_CONTROL = 2
    POSITION_CONTROL = 3


class InputMode(IntEnum):
    INACTIVE = 0
    PASSTHROUGH = 1
    VEL_RAMP = 2
    POS_FILTER = 3
    TRAP_TRAJ = 5
    TORQUE_RAMP = 6


class ProcedureResult(IntEnum):  # 0.6 heartbeat byte 5
    SUCCESS = 0
    BUSY = 1
    CANCELLED = 2
    DISARMED = 3


# Axis error bits (the VAL_ tables of the official DBCs; 0.6 shares one mask for axis/active/disarm).
AXIS_ERRORS_05: dict[int, str] = {
    0x1: "INVALID_STATE",
    0x40: "MOTOR_FAILED",
    0x80: "SENSORLESS_ESTIMATOR_FAILED",
    0x100: "ENCODER_FAILED",
    0x200: "CONTROLLER_FAILED",
    0x800: "WATCHDOG_TIMER_EXPIRED",
    0x1000: "MIN_ENDSTOP_PRESSED",
    0x2000: "MAX_ENDSTOP_PRESSED",
    0x4000: "ESTOP_REQUESTED",
    0x20000: "HOMING_WITHOUT_ENDSTOP",
    0x40000: "OVER_TEMP",
    0x80000: "UNKNOWN_POSITION",
}
AXIS_ERRORS_06: dict[int, str] = {
    0x1: "INITIALIZING",
    0x2: "SYSTEM_LEVEL",
    0x4: "TIMING_ERROR",
    0x8: "MISSING_ESTIMATE",
    0x10: "BAD_CONFIG",
    0x20: "DRV_FAULT",
    0x40: "MISSING_INPUT",
    0x100: "DC_BUS_OVER_VOLTAGE",
    0x200: "DC_BUS_UNDER_VOLTAGE",
    0x400: "DC_BUS_OVER_CURRENT",
    0x800: "DC_BUS_OVER_REGEN_CURRENT",
    0x1000: "CURRENT_LIMIT_VIOLATION",
    0x2000: "MOTOR_OVER_TEMP",
    0x4000: "INVERTER_OVER_TEMP",
    0x8000: "VELOCITY_LIMIT_VIOLATION",
    0x10000: "POSITION_LIMIT_VIOLATION",
    0x1000000: "WATCHDOG_TIMER_EXPIRED",
    0x2000000: "ESTOP_REQUESTED",
    0x4000000: "SPINOUT_DETECTED",
    0x8000000: "BRAKE_RESISTOR_DISARMED",
    0x10000000: "THERMISTOR_DISCONNECTED",
    0x40000000: "CALIBRATION_ERROR",
}


def error_names(bits: int, table: dict[int, str]) -> tuple[str, ...]:
    """The names of the set bits, unknown bits as hex."""
    names = [name for bit, name in table.items() if bits & bit]
    unknown = bits & ~sum(table)
    if unknown:
        names.append(f"0x{unknown:X}")
    return tuple(names)


@dataclass(frozen=True)
class Generation:
    """What differs between firmware 0.5 and 0.6 on the wire."""

    name: str  # "0.5" or "0.6"
    dbc: Path
    errors: dict[int, str]
    watchdog_error: int
    estop_error: int
    rtr_or_empty_requests: bool  # 0.5 answers a Get_* sent as RTR *or* as a DLC-0 data frame
    torque_feedback: Cmd  # which message reports the applied torque


GEN_05 = Generation("0.5", DBC_DIR / "odrive-cansimple-0.5.dbc", AXIS_ERRORS_05, 0x800, 0x4000, True, Cmd.GET_IQ)
GEN_06 = Generation(
    "0.6", DBC_DIR / "odrive-cansimple-0.6.dbc", AXIS_ERRORS_06, 0x1000000, 0x2000000, False, Cmd.GET_TORQUES
)
GENERATIONS = {"0.5": GEN_05, "0.6": GEN_06}


def frame_id(node_id: int, cmd: int) -> int:
    return (node_id << NODE_BITS) | cmd


def split_id(arbitration_id: int) -> tuple[int, int]:
    """(node id, command id) of a CAN Simple frame id."""
    return arbitration_id >> NODE_BITS, arbitration_id & CMD_MASK


class OdriveCodec:
    """Our DBC of one generation, addressed by command id (the DBC holds node 0's messages)."""

    def __init__(self, gen: Generation, dbc_path: str | Path | None = None) -> None:
        self.gen = gen
        self.dbc = shared_codec(dbc_path or gen.dbc)
        self.by_cmd: dict[int, MessageCodec] = {}
        for codec in self.dbc.messages.values():
            if codec.frame_id > CMD_MASK:
                raise FrameError(
                    f"{self.dbc.path.name}: message {codec.name} has frame id 0x{codec.frame_id:X}; "
                    "an ODrive DBC for canhil holds node 0's messages (ids 0x00-0x1F)"
                )
            self.by_cmd[codec.frame_id] = codec

    def message(self, cmd: int) -> MessageCodec:
        try:
            return self.by_cmd[cmd]
        except KeyError:
            raise FrameError(f"{self.dbc.path.name}: no message for command 0x{cmd:02X}") from None

    def encode(self, cmd: int, *values: float | int) -> bytes:
        return self.message(cmd).encode(*values)

    def decode(self, cmd: int, data: bytes | bytearray) -> tuple[float | int, ...]:
        return self.message(cmd).decode(data)

    def decode_lenient(self, cmd: int, data: bytes | bytearray, needed: int) -> tuple[float | int, ...]:
        """As the firmware reads a command: the first ``needed`` bytes must be there, the rest is ignored
        (ODrive's own examples send Set_Axis_State as 4 bytes). Shorter frames raise FrameError."""
        codec = self.message(cmd)
        if len(data) < needed:
            raise FrameError(f"{codec.name}: frame of {len(data)} bytes, needs at least {needed}")
        padded = bytes(data[: codec.length]).ljust(codec.length, b"\0")
        return codec.decode(padded)


@dataclass(frozen=True)
class OdriveSettings:
    """Profile settings of an ODrive axis, both sides (defaults are the firmware's where it has one)."""

    node_id: int = 0
    units_per_turn: float = 2 * math.pi  # scenario position units per motor turn (rad by default)
    heartbeat_rate_ms: int = 100  # axis.config.can.heartbeat_rate_ms (0.6: heartbeat_msg_rate_ms)
    encoder_rate_ms: int = 10  # axis.config.can.encoder_rate_ms (0.6: encoder_msg_rate_ms); 0 = RTR only
    torque_constant: float = 0.04  # Nm/A, motor.config.torque_constant: 0.5's Get_Iq -> Nm
    # master side
    torque_ceiling: float = 10.0  # Nm: the controller's own limit, independent of the drive's
    heartbeat_timeout: float = 0.5  # s without a heartbeat -> DriveSilent
    encoder_timeout: float = 0.5  # s without encoder estimates while running (realtime) -> DriveSilent
    startup_timeout: float = 2.0  # s for the axis to reach CLOSED_LOOP_CONTROL
    clear_errors: bool = False  # send Clear_Errors before enabling (default: refuse to start on an error)

    def __post_init__(self) -> None:
        if not (isinstance(self.node_id, int) and 0 <= self.node_id <= MAX_NODE_ID):
            raise ValueError(f"node id (--node): expected an integer 0..{MAX_NODE_ID}, got {self.node_id!r}")
        for name in (
            "units_per_turn",
            "torque_constant",
            "torque_ceiling",
            "heartbeat_timeout",
            "encoder_timeout",
            "startup_timeout",
        ):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"profile setting {name}: expected a finite number > 0, got {value!r}")
        for name in ("heartbeat_rate_ms", "encoder_rate_ms"):
            value = getattr(self, name)
            if not (isinstance(value, int) and 0 <= value <= 65535):
                raise ValueError(f"profile setting {name}: expected an integer 0..65535 ms, got {value!r}")

    @classmethod
    def from_mapping(cls, values: dict[str, Any] | None) -> OdriveSettings:
        """Settings from a profile's mapping; unknown keys are a clear error (a typo must not pass)."""
        values = dict(values or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known - IGNORED_KEYS)
        if unknown:
            raise ValueError(
                f"unknown ODrive profile setting(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})"
            )
        return cls(**{k: v for k, v in values.items() if k in known})


# keys a caller may pass to every profile (the seam's common settings) that ODrive does not use
IGNORED_KEYS: frozenset[str] = frozenset()
