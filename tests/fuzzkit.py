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
from collections import deque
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


# -- any profile ------------------------------------------------------------------------------------


class RunOver(Exception):  # not an error: the fuzzed run ended (the harness starts the next)
    """The fuzzed run cannot go on (the master stopped on a fault, the drive ended the run, a fault
    latched): the harness starts a fresh one. Never raised for anything the drive side did wrong."""


class ProfileDriveUnderFuzz:
    """Any profile's emulated drive on a plant, started and kept running by that profile's own master
    (its start-up handshake, then per period: open, feedback, command), taking fuzzed frames between
    the master's the way DriveLoop hands them over, with the profile-independent invariants checked
    after every fuzzed frame:

    - every frame is counted exactly once: one the drive does not accept goes to the census (and
      changes nothing in the drive); one it accepts is used or rejected (``rejected_frames``), never
      put in the census;
    - nothing invalid is applied: the power stage's command is finite, what it applies is finite,
      within the torque limit, and zero unless it is enabled; a frame the drive rejected or did not
      accept never changes the command;
    - the rejection bookkeeping stays bounded (the error log, the census' id table).

    The canhil-specific :class:`DriveUnderFuzz` adds what needs its codec (the command changes only on
    a frame that decodes as a TorqueCmd)."""

    def __init__(self, profile: str, mode: str = "lockstep", scenario: Path = WINDUP, variant: str = "Tt=1") -> None:
        from hil.process.loop import attach
        from hil.scenario import profile_options
        from hil.wire.profile import get_profile

        self.profile, self.mode = profile, mode
        self.scn = scn = load_scenarios(scenario, [variant])[0]
        settings = ProfileSettings(
            mode=mode,
            period=scn.dt,
            counts_per_unit=scn.drive.encoder_counts_per_unit,
            options=profile_options(scn, profile),
        )
        prof = get_profile(profile)
        self.side, self.master = prof.make_drive(settings), prof.make_master(settings)
        attach(self.side, None)
        attach(self.master, None)
        self.node = PlantNode(scn)
        self.plant = RealtimePlant(self.node) if mode == "realtime" else LockstepPlant(self.node)
        self.census = FrameCensus()
        self.tally = Tally()
        self.limit = scn.drive.torque_limit
        self.now = 0.0  # the nodes' clock (virtual; realtime: the plant's wall clock too)
        self.k = 0  # the master's next period
        self.inbox: deque[Frame] = deque()  # the drive's answers, for the master
        self.templates: list[Frame] = []  # what the master sent the drive: shapes to fuzz
        self.echoes: list[Frame] = []  # what the drive sent: a second drive's shapes
        self.ids: set[int] = set()  # the ids the master sends: where a fuzzer's ids hit often
        self.master_stops = 0  # faults the master raised (the harness goes on: the drive is under test)
        self._missed = self._faulted = 0  # periods in a row without feedback / with a latched fault
        self.stopped = 0  # fuzzed frames that (rightly) ended the run: another drive with our node id
        self._start()

    # -- the run the fuzzed frames fall into ---------------------------------------------------------
    def _tick(self, dt: float) -> None:
        self.now += dt
        self.plant.catch_up(self.now)
        self.inbox.extend(self.side.cyclic(self.plant, self.now))

    def _send(self, frames) -> None:
        """The master's frames to the drive (unchecked: they are the run, not the fuzz)."""
        for f in frames:
            self.ids.add(f.arbitration_id)
            if len(self.templates) < 64 and f not in self.templates:
                self.templates.append(f)
            self.plant.catch_up(self.now)
            if self.side.accepts(f):
                self.inbox.extend(self.side.on_frame(f, self.plant, self.now))
        if self.side.done:
            raise RunOver(f"the drive ended the run: {self.side.exit_reason}")

    def _pump(self):
        """The drive's answers to the master; the feedback of the open period, if it completed."""
        from hil.wire.profile import DriveSilent

        fb = None
        while self.inbox:
            f = self.inbox.popleft()
            if len(self.echoes) < 16 and f not in self.echoes:
                self.echoes.append(f)
            if not self.master.accepts(f):
                continue
            try:
                got = self.master.on_frame(f, self.now)
                self.master.check(self.now)
            except ValueError:
                continue  # the master's loop logs it and goes on
            except (DriveFault, DriveSilent, BusBusy):
                # the master would stop the run here; the drive is what is under test: go on
                self.master_stops += 1
                continue
            fb = got or fb
        return fb

    def _start(self) -> None:
        self._send(self.master.startup(self.now))
        end = self.now + 30.0
        while not self.master.ready(self.now):
            if self.now > end:
                raise RuntimeError(f"{self.profile}: start-up did not finish: {self.master.waiting_for()}")
            self._send(self.master.cyclic(self.now))
            self._pump()
            if not self.master.ready(self.now):
                self._tick(0.01)
        for _ in range(3):
            self.next_period()
        self.tally = Tally()

    def next_period(self) -> None:
        """One period of the master: open it, wait for its feedback (a fuzzed frame may have cost
        it: then the period is opened again, as the lockstep loop does), command a small torque."""
        k, dt = self.k, self.scn.dt
        for _attempt in range(3):
            self._send(self.master.open_period(k))
            self._send(self.master.cyclic(self.now))
            fb = self._pump()
            waited = 0.0
            while (fb is None or fb.cycle != k) and waited < 0.2:
                self._tick(dt / 4)
                waited += dt / 4
                self._send(self.master.cyclic(self.now))
                fb = self._pump()
            if fb is not None and fb.cycle == k:
                self._missed = 0
                break
        else:
            self._missed += 1
            if self._missed >= 5:  # a fuzzed frame stopped the drive's answers (NMT stop, a new node id)
                raise RunOver("no feedback for 5 periods")
            return
        lo, hi = self.master.torque_range
        self._send(self.master.command(k, min(max(0.05, lo), hi)))
        self._pump()
        self.k += 1
        self._tick(dt)
        self._faulted = self._faulted + 1 if self.node.drive.state == DriveState.FAULT else 0
        if self._faulted >= 20:  # latched for good (the master does not clear it): nothing more to apply
            raise RunOver(f"the drive latched a fault: {self.node.drive.fault}")

    # -- a fuzzed frame -------------------------------------------------------------------------------
    def fuzz_frame(self, rng: random.Random) -> Frame | None:
        """A fuzzed frame for this run: of the master's shapes with hostile contents, now and then of
        the drive's own (a second drive), else anything (:func:`random_frame` over the master's ids)."""
        r = rng.random()
        if r < 0.3:
            return hostile_variant(rng, rng.choice(self.templates))
        if r < 0.32 and self.echoes:
            return hostile_variant(rng, rng.choice(self.echoes))
        return random_frame(rng, tuple(self.ids))

    def deliver(self, frame: Frame) -> None:
        if self.mode == "realtime":
            self.now += self.scn.dt / 8
        self.plant.catch_up(self.now)
        d = self.node.drive
        before_cmd, before_rej, before_ign = d.command, d.rejected_frames, self.census.total
        accepted = self.side.accepts(frame)
        t = self.tally
        if accepted:
            try:
                self.inbox.extend(self.side.on_frame(frame, self.plant, self.now))
            except BusBusy as exc:  # another drive with our node id answers: the run ends, as it must
                t.frames += 1
                t.used += 1
                self.stopped += 1
                raise RunOver(f"the drive stopped: {exc}") from exc
        else:
            self.census.count(frame)  # what the node's link does with a frame no side takes
        t.frames += 1
        rejected = d.rejected_frames - before_rej
        ignored = self.census.total - before_ign
        if accepted and (ignored or rejected < 0):
            raise InvariantBroken(f"{self.profile}: {frame}: accepted, yet {ignored} in the census")
        if not accepted and (ignored != 1 or rejected):
            raise InvariantBroken(f"{self.profile}: {frame}: not accepted, counted {ignored} ignored + {rejected}")
        if ignored:
            t.ignored += 1
        elif rejected:
            t.rejected += 1
        else:
            t.used += 1
        if (ignored or rejected) and d.command != before_cmd and d.state == DriveState.ENABLED:
            raise InvariantBroken(
                f"{self.profile}: {frame}: {'rejected' if rejected else 'not accepted'}, yet the command "
                f"changed {before_cmd!r} -> {d.command!r}"
            )
        if not math.isfinite(d.command):
            raise InvariantBroken(f"{self.profile}: {frame}: command {d.command!r}")
        applied, _ = d.applied()
        if not (math.isfinite(applied) and abs(applied) <= self.limit):
            raise InvariantBroken(f"{self.profile}: {frame}: applies {applied!r}, limit {self.limit}")
        if applied != 0.0 and d.state != DriveState.ENABLED:
            raise InvariantBroken(f"{self.profile}: {frame}: applies {applied!r} while {DriveState(d.state).name}")
        if len(self.census.unknown_ids) > FrameCensus.MAX_IDS or self.node.errors.kept > 100:
            raise InvariantBroken(f"{self.profile}: the rejection bookkeeping grew past its bound")
        if self.side.done:
            raise RunOver(f"a fuzzed frame ended the run: {self.side.exit_reason}")


def hostile_variant(rng: random.Random, template: Frame) -> Frame:
    """A frame of the profile's own shape (id, kind, often its length) with hostile contents: what a
    fuzzer needs to reach the decoders behind the id and length checks."""
    n = len(template.data)
    r = rng.random()
    if r < 0.15:  # a length the protocol does not use for this id
        n = rng.randrange(9)
    data = bytearray(template.data[:n].ljust(n, b"\0"))
    if n and r >= 0.15:
        for _ in range(rng.randrange(1, 3)):
            at = rng.randrange(n)
            data[at] = rng.randrange(256)
    if n >= 4 and rng.random() < 0.5:
        pat = rng.choice(HOSTILE_F32 + HOSTILE_INT)
        at = rng.randrange(n - 3)
        data[at : at + 4] = pat
    if n >= 8 and rng.random() < 0.1:
        data[0:8] = rng.choice(HOSTILE_F64)
    return Frame(template.arbitration_id, bytes(data), template.is_extended_id, template.is_remote_frame, None, False)
