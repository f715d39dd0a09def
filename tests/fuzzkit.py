"""Hostile frames into a running emulated drive and controller side, with the invariants checked per frame.

Shared by the fuzz tier (``tests/fuzz``, hypothesis chooses the frames) and ``python -m bench fuzz``
(a seeded generator, 10^6 frames). Each frame takes the path the node loops give it
(``hil.process.loop``): a side that ``accepts`` it gets it, anything else is counted by the link's
census; so the invariants are about the real code path, not a copy of it:

- nothing invalid is applied: the drive's command is finite and inside the DBC range, what it applies
  is within its torque limit, and the command changes only on a frame that decodes as a TorqueCmd;
- every frame addressed to the node is counted: each frame ends up exactly once as decoded and used,
  rejected (the drive's rejected_frames) or ignored (the census by kind);
- the master's feedback is finite and belongs to the open period;
- what the drive keeps about rejections stays bounded (the error log, the census' id table).
"""

from __future__ import annotations

import math
import random
import struct
from dataclasses import dataclass, field
from pathlib import Path

from hil.scenario import load_scenarios
from hil.wire.census import FrameCensus
from hil.wire.codec import FrameError
from hil.wire.frames import DriveState
from hil.wire.profile import BusBusy, DriveFault, Frame, ProfileSettings
from hil.wire.profiles.canhil import CanhilCodec, CanhilDrive, CanhilMaster, NodeState, TorqueCmd
from plant_emulator.node import LockstepPlant, PlantNode, RealtimePlant

ROOT = Path(__file__).resolve().parents[1]
WINDUP = ROOT / "scenarios" / "windup.toml"
FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)

# float patterns that break naive code: NaN (quiet, signalling, negative), infinities, denormals,
# the extremes, negative zero
HOSTILE_F32 = [
    struct.pack("<I", b)
    for b in (
        0x7FC00000,
        0x7F800001,
        0xFFC00000,
        0x7F800000,
        0xFF800000,
        0x00000001,
        0x807FFFFF,
        0x7F7FFFFF,
        0xFF7FFFFF,
        0x80000000,
    )
]
HOSTILE_F64 = [
    struct.pack("<d", x) for x in (math.nan, math.inf, -math.inf, 5e-324, -5e-324, 1.7976931348623157e308, -0.0)
]
HOSTILE_INT = [struct.pack("<i", x) for x in (-(2**31), 2**31 - 1, -1, 0)] + [b"\xff" * 4, b"\x80\x00\x00\x00"]


class InvariantBroken(AssertionError):
    """A frame broke one of the invariants (the message names the frame)."""


@dataclass
class Tally:
    frames: int = 0
    used: int = 0  # decoded and acted on (or deliberately ignored as harmless, e.g. a peer heartbeat)
    rejected: int = 0  # the drive counted it as bad
    ignored: int = 0  # nobody here takes it: in the census
    commands: int = 0  # valid TorqueCmd applied
    kinds: dict[str, int] = field(default_factory=dict)


class DriveUnderFuzz:
    """A canhil drive side on a plant, started (SYNC 0, enabled), taking frames as DriveLoop does."""

    def __init__(self, mode: str = "lockstep", scenario: Path = WINDUP, variant: str = "Tt=1") -> None:
        self.scn = scn = load_scenarios(scenario, [variant])[0]
        self.node = PlantNode(scn)
        self.mode = mode
        self.plant = RealtimePlant(self.node) if mode == "realtime" else LockstepPlant(self.node)
        self.side = CanhilDrive(
            ProfileSettings(mode=mode, period=scn.dt, counts_per_unit=scn.drive.encoder_counts_per_unit)
        )
        self.codec: CanhilCodec = self.side.codec
        self.census = FrameCensus()
        self.tally = Tally()
        self.lo, self.hi = self.codec.torque_range
        self.limit = scn.drive.torque_limit
        self.wall = 0.0
        self.cycle = 0
        self._start()

    def _start(self) -> None:
        c = self.codec
        self.deliver(Frame(c.sync.frame_id, c.encode_sync(0)), check=False)
        self.deliver(Frame(c.cmd.frame_id, c.encode_cmd(0.05, 0, True)), check=False)
        self.tally = Tally()
        assert self.node.drive.state == DriveState.ENABLED

    def _advance_wall(self) -> None:
        if self.mode == "realtime":
            self.wall += self.scn.dt / 4
            self.plant.catch_up(self.wall)

    def deliver(self, frame: Frame, check: bool = True) -> None:
        """One frame the way DriveLoop hands it over, then the invariants."""
        self._advance_wall()
        d = self.node.drive
        before_cmd, before_rej, before_ign = d.command, d.rejected_frames, self.census.total
        decoded = self._decode(frame) if self.side.accepts(frame) else None
        if self.side.accepts(frame):
            self.side.on_frame(frame, self.plant, self.wall)
        else:
            self.census.count(frame)
        if self.side.done:  # a valid Done heartbeat ends the run: start a fresh one (still counted)
            self.side.done = False
        if not check:
            return
        t = self.tally
        t.frames += 1
        rejected = d.rejected_frames - before_rej
        ignored = self.census.total - before_ign
        if rejected not in (0, 1) or ignored not in (0, 1) or rejected + ignored > 1:
            raise InvariantBroken(f"{frame}: counted {rejected} rejected + {ignored} ignored")
        if ignored:
            t.ignored += 1
        elif rejected:
            t.rejected += 1
        else:
            if decoded is None:
                raise InvariantBroken(f"{frame}: does not decode, yet neither rejected nor ignored")
            t.used += 1
        if decoded is None or not isinstance(decoded, TorqueCmd):
            if d.command != before_cmd and d.state == DriveState.ENABLED:
                raise InvariantBroken(
                    f"{frame}: changed the command {before_cmd!r} -> {d.command!r} without being a valid TorqueCmd"
                )
        elif isinstance(decoded, TorqueCmd):
            t.commands += 1
        if not (math.isfinite(d.command) and self.lo <= d.command <= self.hi):
            raise InvariantBroken(f"{frame}: command {d.command!r} outside the DBC range [{self.lo}, {self.hi}]")
        applied, _ = d.applied()
        if not (math.isfinite(applied) and abs(applied) <= self.limit):
            raise InvariantBroken(f"{frame}: applies {applied!r}, limit {self.limit}")
        if len(self.census.unknown_ids) > FrameCensus.MAX_IDS or self.node.errors.kept > 100:
            raise InvariantBroken("the rejection bookkeeping grew past its bound")

    def _decode(self, frame: Frame):
        try:
            return self.codec.decode(frame.arbitration_id, frame.data)
        except FrameError:
            return None

    def next_period(self) -> None:
        """Keep the run going between fuzz frames: the next SYNC and a valid command."""
        c = self.codec
        self.cycle += 1
        self.deliver(Frame(c.sync.frame_id, c.encode_sync(self.plant.expected_period() or self.cycle)), check=False)
        self.deliver(Frame(c.cmd.frame_id, c.encode_cmd(0.05, self.cycle & 0xFF, True)), check=False)


class MasterUnderFuzz:
    """A canhil master side in a period, taking frames as MasterLoop.collect does."""

    def __init__(self, mode: str = "lockstep") -> None:
        self.mode = mode
        self.census = FrameCensus()
        self.frames = self.used = self.bad = self.stopped = 0
        self._new_side()

    def _new_side(self) -> None:
        self.side = CanhilMaster(ProfileSettings(mode=self.mode, period=0.01, counts_per_unit=1e5))
        self.codec = self.side.codec
        self.k = 0
        self.side.open_period(self.k)

    def deliver(self, frame: Frame) -> None:
        self.frames += 1
        if not self.side.accepts(frame):
            self.census.count(frame)
            return
        try:
            fb = self.side.on_frame(frame, 0.0)
        except ValueError:  # FrameError: MasterLoop logs it and never uses the frame
            self.bad += 1
            return
        except (DriveFault, BusBusy):  # a second drive detected: the run stops (correctly); start anew
            self.stopped += 1
            self._new_side()
            return
        self.used += 1
        if fb is not None:
            if fb.cycle != self.k:
                raise InvariantBroken(f"{frame}: feedback for period {fb.cycle} while {self.k} is open")
            for name in ("position", "velocity", "applied_torque"):
                if not math.isfinite(getattr(fb, name)):
                    raise InvariantBroken(f"{frame}: feedback {name} = {getattr(fb, name)!r}")
            self.k += 1
            self.side.open_period(self.k)


# -- a seeded generator for the benchmark (hypothesis builds its own from the strategies in the tests) ---


def random_frame(rng: random.Random, known: tuple[int, ...]) -> Frame | None:
    """A frame of any kind; None stands for an error frame (it never leaves python-can's recv as a
    Frame: BusLink counts it in its census)."""
    kind = rng.random()
    if kind < 0.02:
        return None
    extended = rng.random() < 0.1
    fd = rng.random() < 0.1
    rtr = not fd and rng.random() < 0.05
    if extended:
        fid = rng.choice(known) if rng.random() < 0.5 else rng.randrange(1 << 29)
    else:
        fid = rng.choice(known) if rng.random() < 0.7 else rng.randrange(1 << 11)
    if rtr:
        return Frame(fid, b"", extended, True, rng.randrange(9))
    n = rng.choice(FD_LENGTHS) if fd else rng.randrange(9)
    data = bytearray(rng.randbytes(n))
    if n >= 4 and rng.random() < 0.3:
        pat = rng.choice(HOSTILE_F32 + HOSTILE_INT)
        at = rng.randrange(n - 3)
        data[at : at + 4] = pat
    if n >= 8 and rng.random() < 0.1:
        data[0:8] = rng.choice(HOSTILE_F64)
    return Frame(fid, bytes(data), extended, False, None, fd)


def valid_controller_frames(codec: CanhilCodec, rng: random.Random) -> Frame:
    """Well-formed frames mixed in: a fuzzer that only sends garbage never reaches the decoded paths."""
    r = rng.random()
    if r < 0.4:
        return Frame(
            codec.cmd.frame_id,
            codec.encode_cmd(rng.uniform(-2000, 2000), rng.randrange(256), rng.random() < 0.8, rng.random() < 0.1),
        )
    if r < 0.7:
        return Frame(codec.sync.frame_id, codec.encode_sync(rng.randrange(1 << 32)))
    state = rng.choice([NodeState.READY, NodeState.RUNNING, NodeState.FAULT, NodeState.BOOT])
    return Frame(codec.ctrl_hb.frame_id, codec.encode_heartbeat("controller", state, rng.randrange(256), 0))
