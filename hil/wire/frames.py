"""The rig's frames as plain values: drive and node states, one dataclass per message.

Stdlib only, so pure logic (the emulated drive, control laws) can use the frame types without
importing the DBC codec, cantools or python-can. ``hil.wire.protocol`` re-exports everything here and
adds the wire encoding.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class DriveState(IntEnum):
    INIT = 0
    DISABLED = 1
    ENABLED = 2
    FAULT = 3


class Mode(IntEnum):
    """How a node keeps time; drive and controller must agree (heartbeats carry it)."""

    LOCKSTEP = 0
    REALTIME = 1

    @classmethod
    def of(cls, name: str) -> Mode:
        return cls.REALTIME if name == "realtime" else cls.LOCKSTEP


class NodeState(IntEnum):
    """Heartbeat states of both nodes."""

    BOOT = 0
    READY = 1
    RUNNING = 2
    DONE = 3
    FAULT = 4


@dataclass(frozen=True, slots=True)
class Sync:
    cycle: int


@dataclass(frozen=True, slots=True)
class TorqueCmd:
    torque: float
    counter: int
    enable: bool
    fault_reset: bool = False


@dataclass(frozen=True, slots=True)
class EncoderFb:
    position_cnt: int
    velocity_cnt: int
    sync: int


@dataclass(frozen=True, slots=True)
class DriveStatus:
    applied_torque: float
    cmd_counter: int
    state: int
    saturated: bool
    fault_watchdog: bool
    fault_bad_frame: bool
    sync: int
    rejected_frames: int


@dataclass(frozen=True, slots=True)
class Heartbeat:
    sender: str  # "drive" or "controller"
    state: int
    counter: int
    mode: int = 0  # a Mode value: how the sender keeps time


Frame = Sync | TorqueCmd | EncoderFb | DriveStatus | Heartbeat
