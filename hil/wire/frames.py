"""Plain values every profile shares: the power stage's four states and how a node keeps time.

Stdlib only, so pure logic (the emulated drive, control laws) can use them without importing the DBC
codec, cantools or python-can. The frames of one protocol live in its profile (``hil.wire.profiles``).
"""

from __future__ import annotations

from enum import IntEnum


class DriveState(IntEnum):
    """The power stage, whatever the protocol calls it (CiA 402 maps its states onto these four)."""

    INIT = 0
    DISABLED = 1
    ENABLED = 2
    FAULT = 3


class Mode(IntEnum):
    """How a node keeps time; drive and controller must agree (offline is lockstep in memory)."""

    LOCKSTEP = 0
    REALTIME = 1

    @classmethod
    def of(cls, name: str) -> Mode:
        return cls.REALTIME if name == "realtime" else cls.LOCKSTEP
