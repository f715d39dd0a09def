"""MIT mode (Ben Katz's Mini-Cheetah motor controller; CubeMars/T-Motor AK series): frame packing.

Pure (stdlib only). The firmware's fixed point, in IEEE single precision as the C code computes it::

    float_to_uint(x, lo, hi, bits) = (int)((x - lo) * ((1 << bits) - 1) / (hi - lo))   # truncates
    uint_to_float(u, lo, hi, bits) = u * (hi - lo) / ((1 << bits) - 1) + lo

Command, 8 bytes, big-endian bit fields: p_des 16, v_des 12, kp 12, kd 12, t_ff 12::

    [p15-8][p7-0][v11-4][v3-0|kp11-8][kp7-0][kd11-4][kd3-0|t11-8][t7-0]

Reply (to every frame the drive receives), 6 bytes ``[id][p15-8][p7-0][v11-4][v3-0|t11-8][t7-0]``; the
CubeMars AK firmware appends ``[temperature °C][error]`` (8 bytes). Special frames: ``FF×7 FC`` enter
motor mode, ``FD`` exit, ``FE`` set the current position as zero.

Values outside a range are clamped before packing (the C code would wrap them into other bits).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass, fields
from typing import Any

ENTER_MOTOR_MODE = b"\xff" * 7 + b"\xfc"
EXIT_MOTOR_MODE = b"\xff" * 7 + b"\xfd"
SET_ZERO = b"\xff" * 7 + b"\xfe"
SPECIAL = (ENTER_MOTOR_MODE, EXIT_MOTOR_MODE, SET_ZERO)

# CubeMars AK error byte
ERROR_CODES = {
    0: "none",
    1: "over-temperature",
    2: "over-current",
    3: "over-voltage",
    4: "under-voltage",
    5: "encoder",
    6: "phase current unbalance",
}

_F = struct.Struct("<f")


def _f32(x: float) -> float:
    return _F.unpack(_F.pack(x))[0]


def float_to_uint(x: float, lo: float, hi: float, bits: int) -> int:
    """The firmware's conversion, each operation rounded to single precision; x is clamped to [lo, hi]."""
    x = min(max(x, lo), hi)
    span = _f32(_f32(hi) - _f32(lo))
    scaled = _f32(_f32(_f32(x) - _f32(lo)) * _f32(float((1 << bits) - 1)))
    return min(int(_f32(scaled / span)), (1 << bits) - 1)  # int() truncates toward zero, as the C cast


def uint_to_float(u: int, lo: float, hi: float, bits: int) -> float:
    span = _f32(_f32(hi) - _f32(lo))
    return _f32(_f32(_f32(_f32(float(u)) * span) / _f32(float((1 << bits) - 1))) + _f32(lo))


@dataclass(frozen=True)
class MitRanges:
    """The motor model's ranges (profile settings). Default: AK80-9."""

    p_max: float = 12.5  # rad, symmetric
    v_max: float = 50.0  # rad/s
    kp_max: float = 500.0  # Nm/rad (kp_min = 0)
    kd_max: float = 5.0  # Nm s/rad (kd_min = 0)
    t_max: float = 18.0  # Nm

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"profile setting {f.name}: expected a finite number > 0, got {value!r}")

    @property
    def torque_lsb(self) -> float:
        return 2 * self.t_max / 4095


@dataclass(frozen=True, slots=True)
class MitCommand:
    p_des: float
    v_des: float
    kp: float
    kd: float
    t_ff: float


@dataclass(frozen=True, slots=True)
class MitReply:
    motor_id: int
    position: float
    velocity: float
    torque: float
    temperature: int | None = None  # CubeMars 8-byte reply only
    error: int | None = None


def pack_command(c: MitCommand, r: MitRanges) -> bytes:
    p = float_to_uint(c.p_des, -r.p_max, r.p_max, 16)
    v = float_to_uint(c.v_des, -r.v_max, r.v_max, 12)
    kp = float_to_uint(c.kp, 0.0, r.kp_max, 12)
    kd = float_to_uint(c.kd, 0.0, r.kd_max, 12)
    t = float_to_uint(c.t_ff, -r.t_max, r.t_max, 12)
    return bytes(
        (
            p >> 8,
            p & 0xFF,
            v >> 4,
            ((v & 0xF) << 4) | (kp >> 8),
            kp & 0xFF,
            kd >> 4,
            ((kd & 0xF) << 4) | (t >> 8),
            t & 0xFF,
        )
    )


def unpack_command(data: bytes, r: MitRanges) -> MitCommand:
    if len(data) != 8:
        raise ValueError(f"MIT command: frame of {len(data)} bytes, expected 8")
    p = (data[0] << 8) | data[1]
    v = (data[2] << 4) | (data[3] >> 4)
    kp = ((data[3] & 0xF) << 8) | data[4]
    kd = (data[5] << 4) | (data[6] >> 4)
    t = ((data[6] & 0xF) << 8) | data[7]
    return MitCommand(
        uint_to_float(p, -r.p_max, r.p_max, 16),
        uint_to_float(v, -r.v_max, r.v_max, 12),
        uint_to_float(kp, 0.0, r.kp_max, 12),
        uint_to_float(kd, 0.0, r.kd_max, 12),
        uint_to_float(t, -r.t_max, r.t_max, 12),
    )


def pack_reply(reply: MitReply, r: MitRanges, length: int = 6) -> bytes:
    p = float_to_uint(reply.position, -r.p_max, r.p_max, 16)
    v = float_to_uint(reply.velocity, -r.v_max, r.v_max, 12)
    t = float_to_uint(reply.torque, -r.t_max, r.t_max, 12)
    out = bytes((reply.motor_id & 0xFF, p >> 8, p & 0xFF, v >> 4, ((v & 0xF) << 4) | (t >> 8), t & 0xFF))
    if length == 8:
        out += bytes((min(max(reply.temperature or 0, 0), 255), (reply.error or 0) & 0xFF))
    return out


def unpack_reply(data: bytes, r: MitRanges) -> MitReply:
    if len(data) not in (6, 8):
        raise ValueError(f"MIT reply: frame of {len(data)} bytes, expected 6 (or 8 with temperature and error)")
    p = (data[1] << 8) | data[2]
    v = (data[3] << 4) | (data[4] >> 4)
    t = ((data[4] & 0xF) << 8) | data[5]
    temp, err = (data[6], data[7]) if len(data) == 8 else (None, None)
    return MitReply(
        data[0],
        uint_to_float(p, -r.p_max, r.p_max, 16),
        uint_to_float(v, -r.v_max, r.v_max, 12),
        uint_to_float(t, -r.t_max, r.t_max, 12),
        temp,
        err,
    )


@dataclass(frozen=True)
class MitSettings:
    """Profile settings of an MIT-mode motor, both sides."""

    motor_id: int = 1  # the motor's CAN id (commands go to it)
    master_id: int = 0  # CAN_MASTER: the id replies are sent with
    reply_length: int = 6  # 6: Katz firmware; 8: CubeMars AK (adds temperature and error)
    units_per_rad: float = 1.0  # scenario position units per rad at the output
    p_max: float = 12.5
    v_max: float = 50.0
    kp_max: float = 500.0
    kd_max: float = 5.0
    t_max: float = 18.0
    # master side
    torque_ceiling: float = 10.0  # Nm: the controller's own limit, independent of the drive's
    reply_timeout: float = 0.2  # s from a command to its reply -> DriveSilent
    startup_timeout: float = 2.0  # s for the reply to "enter motor mode"

    def __post_init__(self) -> None:
        for name in ("motor_id", "master_id"):
            value = getattr(self, name)
            if not (isinstance(value, int) and 0 <= value <= 0x7FF):
                what = "motor_id (--node)" if name == "motor_id" else name
                raise ValueError(f"profile setting {what}: expected an 11-bit CAN id 0..2047, got {value!r}")
        if self.motor_id == self.master_id:
            raise ValueError(f"profile settings motor_id and master_id must differ, both are {self.motor_id}")
        if self.motor_id > 0xFF:
            raise ValueError(
                f"profile setting motor_id (--node): the reply's id byte holds 0..255, got {self.motor_id}"
            )
        if self.reply_length not in (6, 8):
            raise ValueError(f"profile setting reply_length: expected 6 or 8, got {self.reply_length!r}")
        for name in ("units_per_rad", "torque_ceiling", "reply_timeout", "startup_timeout"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ValueError(f"profile setting {name}: expected a finite number > 0, got {value!r}")
        self.ranges  # noqa: B018 - validates the ranges

    @property
    def ranges(self) -> MitRanges:
        return MitRanges(self.p_max, self.v_max, self.kp_max, self.kd_max, self.t_max)

    @classmethod
    def from_mapping(cls, values: dict[str, Any] | None) -> MitSettings:
        values = dict(values or {})
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known - IGNORED_KEYS)
        if unknown:
            raise ValueError(f"unknown MIT profile setting(s) {', '.join(unknown)} (known: {', '.join(sorted(known))})")
        return cls(**{k: v for k, v in values.items() if k in known})


IGNORED_KEYS: frozenset[str] = frozenset()
