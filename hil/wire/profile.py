"""The drive-profile seam: what the rig needs from a drive protocol, on the drive side and the master side.

A *profile* is everything about one drive protocol, found from one name (``canhil``, ``odrive-0.6``,
``cia402``, ``mit``): one module plus its DBC (or EDS) under ``dbc/``, holding the emulated drive's side
of the protocol (:class:`DriveSide`) and the controller's, the master's, side (:class:`MasterSide`).
The module exposes a :class:`Profile` value; it is registered in the ``canhil.profiles`` entry-point
group, as python-can registers interfaces in ``can.interface``, so a third-party package adds one
without editing canhil::

    [project.entry-points."canhil.profiles"]
    mydrive = "mypackage.mydrive:PROFILE"

canhil's own profiles are also listed in :data:`BUILTIN` (found without an installed entry point); an
entry point of the same name wins, as in python-can. ``hil profiles`` lists them; ``--profile NAME``
(default ``canhil``) and ``--node N`` choose one on ``hil run``, ``hil plant`` and ``hil controller``.

**Units.** Both sides speak the scenario's SI units (position in m or rad, velocity in m/s or rad/s,
torque in N or Nm) and convert at this edge; the wire quantisation (encoder counts, a 12-bit MIT torque)
is the profile's. Nothing here knows physics, Rerun or a clock: time is passed in.

**Frames.** Both sides exchange :class:`Frame` values (a python-can ``Message`` is built only at the
bus). Every frame a side sends is returned from one of its methods; the loop sends it. A side never
sleeps or blocks; it is asked, at every pass of the loop, what it has to send (:meth:`DriveSide.cyclic`,
:meth:`MasterSide.cyclic`).

**The one loop** (``hil.process.loop``) is the same in every mode; a mode only picks its clock and its
transport. On the master it runs::

    master.attach(bus)                       # bus modes: the python-can bus; offline: None
    send(master.startup(now))
    until master.ready(now):   send(master.cyclic(now)); master.on_frame(received, now)
    for k in 0 .. cycles-1:                  # realtime: k opens at the absolute deadline t0 + k*dt
        send(master.open_period(k)); send(master.cyclic(now))
        feedback = master.on_frame(...) until it returns the Feedback of period k
        send(master.command(k, law(feedback)))
    send(master.open_period(cycles)); wait for its Feedback   # the final period: the last command
                                                              # is applied over a whole period too
    send(master.stop(cycles))                # on every exit path once ready() was reached

and on the drive, for every received frame it ``accepts()``: ``send(drive.on_frame(frame, plant,
now))``, plus ``send(drive.cyclic(plant, now))`` on every pass, until ``drive.done``.

**Clocking** (:class:`Clocking`) is the profile's: whichever frame opens period k on the drive side,
the drive side calls :meth:`PlantPort.open_period` (k) for it and answers with the feedback of period k
(built from :meth:`PlantPort.sample`). In lockstep ``open_period`` runs one control period of physics
(and the watchdog at every period start); in realtime the wall clock moves the physics and
``open_period`` only starts it. *offline* is lockstep without a bus: the master's frames are handed to
the drive side in memory and its answers back (a virtual clock runs start-up), so a profile's offline
run exchanges the very frames of its lockstep run, and lockstep equals offline bit for bit.

**Time.** ``now`` passed to either side is the node's liveness clock in seconds (monotonic wall time on
a bus, a virtual clock offline): for heartbeats, start-up and timeouts only. The drive side stamps
commands with :attr:`PlantPort.time` (the plant's time, which the watchdog uses); control time on the
master is ``cycle * period``.

**Errors.** A frame that does not decode raises ``ValueError`` (the codec's ``FrameError`` is one) from
``MasterSide.on_frame``; the loop logs and ignores it. A drive side reports a refused frame with
:meth:`PlantPort.reject` (the drive counts it) and does not raise. :class:`BusBusy` (another node of the
same role is on the bus), :class:`DriveFault` and :class:`DriveSilent` end a run with a one-line error.

**Owning bus I/O.** A profile whose start-up needs a library of its own on the bus (the ``canopen``
library's ``Network`` with its SDO client and notifier threads) gets the python-can bus the process
opened from ``attach(bus)`` before ``startup``. Set ``needs_notifier = True`` on the side: the process
then reads the bus through one ``can.Notifier`` and calls ``attach(bus, notifier)``; add your listeners
to that notifier (``network.bus = bus; network.notifier = notifier;
notifier.add_listener(network.listeners[0])``) instead of starting a second reader on the same bus.
Frames keep reaching ``on_frame`` as well. Offline ``attach(None, None)`` is called.
"""

from __future__ import annotations

import os
import sys
from abc import ABC, abstractmethod
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from importlib import metadata
from pathlib import Path
from types import MappingProxyType
from typing import Any, ClassVar, Protocol

from hil.wire.frames import DriveState

ENTRY_POINT_GROUP = "canhil.profiles"
NO_EXTRA: Mapping[str, float] = MappingProxyType({})  # Feedback.extra when a profile adds nothing (read-only)

#: canhil's own profiles, found without an installed entry point (name -> "module:attribute")
BUILTIN: dict[str, str] = {
    "canhil": "hil.wire.profiles.canhil:PROFILE",
    "cia402": "hil.wire.profiles.cia402:PROFILE",
    "odrive-0.5": "hil.wire.profiles.odrive:PROFILE_05",
    "odrive-0.6": "hil.wire.profiles.odrive:PROFILE_06",
    "mit": "hil.wire.profiles.mit:PROFILE",
}


class Clocking(StrEnum):
    """What opens a period in lockstep (and what ``hil profiles`` prints)."""

    SYNC_ECHO = "sync-echo"  # master sends SYNC(k), the drive answers with feedback for k (canhil)
    SYNC_PDO = "sync-pdo"  # CANopen SYNC; TPDOs answer, RPDOs take effect at the next SYNC (cia402)
    POLL = "poll"  # master polls with RTR frames; the poll of the encoder opens a period (odrive)
    REPLY = "reply"  # every command is answered with the drive's state (mit)


# The values exchanged every period (Frame, Feedback, DriveSample) are plain slotted dataclasses, not
# frozen ones: a frozen dataclass's __init__ sets each field through object.__setattr__, four to five
# times the cost, and a few of them per period were a good part of an offline run. Treat them as
# values all the same: nobody changes one after it is built.
@dataclass(slots=True, unsafe_hash=True, init=False)
class Frame:
    """One CAN frame as both sides exchange it (a python-can Message is built only at the bus)."""

    arbitration_id: int
    data: bytes
    is_extended_id: bool
    is_remote_frame: bool
    dlc: int | None  # for RTR frames: the requested length
    is_fd: bool  # CAN FD: up to 64 data bytes (moteus); classical CAN: up to 8

    def __init__(
        self,
        arbitration_id: int,
        data: bytes = b"",
        is_extended_id: bool = False,
        is_remote_frame: bool = False,
        dlc: int | None = None,
        is_fd: bool = False,
    ) -> None:
        # checked here, not only at the bus: offline must refuse what a bus would refuse
        if not 0 <= arbitration_id < (0x20000000 if is_extended_id else 0x800):
            raise ValueError(
                f"frame id 0x{arbitration_id:X} does not fit a {'29' if is_extended_id else '11'}-bit identifier"
            )
        if len(data) > (64 if is_fd else 8):
            raise ValueError(
                f"frame 0x{arbitration_id:X}: {len(data)} data bytes, more than "
                f"{'CAN FD' if is_fd else 'classical CAN'} carries"
            )
        self.arbitration_id = arbitration_id
        self.data = data
        self.is_extended_id = is_extended_id
        self.is_remote_frame = is_remote_frame
        self.dlc = dlc
        self.is_fd = is_fd


@dataclass(slots=True)
class Feedback:
    """What the master decoded for one period, in scenario units."""

    cycle: int
    position: float
    velocity: float
    applied_torque: float | None  # over the period that just ended; None: not reported (anti-windup models it)
    saturated: bool | None  # the drive limited the last command; None: not reported
    state: DriveState  # the power stage, mapped onto the four generic states
    faults: tuple[str, ...] = ()  # latched faults by name ("watchdog", ...); empty: none
    rejected_frames: int | None = None  # frames the drive refused, as it reports them; None: not reported
    command_echo: int | None = None  # the cycle whose command the drive applied, if the wire tells
    extra: Mapping[str, float] = field(default_factory=lambda: NO_EXTRA)  # profile-specific values worth logging


@dataclass(frozen=True, slots=True)
class FeedbackQuanta:
    """The wire's resolution of the feedback, in scenario units: the smallest step of the position,
    velocity and torque a master decodes, and the position range the field holds (None: unbounded,
    e.g. an encoder count that wraps far beyond any travel). Identification decides from these what the
    protocol can resolve (``hil identify``)."""

    position: float
    velocity: float
    torque: float | None = None  # None: a float on the wire (finer than anything measured)
    position_range: tuple[float, float] | None = None


class DriveFault(RuntimeError):
    """The drive reports a fault, or refuses to enable: the master stops, zero torque, then disable."""


class DriveSilent(RuntimeError):
    """Lost feedback: no heartbeat or no feedback within the timeout."""


class BusBusy(RuntimeError):
    """Another node of the same role (a master, a drive with this node id) is already on the bus."""


class PowerStage(Protocol):
    """The emulated drive's power stage (limits, watchdog, fault latch), as a drive side drives it.

    ``plant_emulator.drive.EmulatedDrive`` is the one implementation: its torque limit, encoder and
    watchdog are the scenario's ``[drive]`` table, whatever the profile."""

    @property
    def state(self) -> DriveState: ...
    @property
    def fault(self) -> str | None: ...  # latched fault name ("watchdog", ...), None if none

    def enable(self) -> None: ...  # DISABLED -> ENABLED; no effect while a fault is latched
    def disable(self) -> None: ...  # zero torque, DISABLED; no effect on a latched fault
    def set_torque(self, torque: float, now: float) -> None: ...  # before the limit; feeds the watchdog
    def feed_watchdog(self, now: float) -> None: ...  # an accepted frame that carries no torque
    def trip(self, fault: str) -> None: ...  # latch a fault: zero torque
    def clear_fault(self) -> None: ...  # FAULT -> DISABLED with zero torque, never straight to ENABLED


@dataclass(slots=True)
class DriveSample:
    """What the emulated encoder and power stage report at one sampling instant."""

    cycle: int
    t: float  # plant time of the sample [s]
    position_counts: int  # encoder counts (quantised; the profile wraps them if its field is narrower)
    velocity_counts: int  # counts per second
    counts_per_unit: float
    applied_torque: float  # over the period that just ended
    saturated: bool  # ... and whether the limit cut it
    state: DriveState
    fault: str | None  # latched fault name, None if none
    bad_frame: bool  # a frame was rejected since the previous sample
    rejected_frames: int  # all rejected so far


class PlantPort(Protocol):
    """The emulated plant as a drive side sees it (one per mode: lockstep physics or the wall clock)."""

    @property
    def stage(self) -> PowerStage: ...
    @property
    def time(self) -> float: ...  # plant time now [s]: stamp commands with it (the watchdog's time)
    @property
    def period(self) -> int: ...  # control periods completed
    @property
    def started(self) -> bool: ...  # the first period was opened

    def expected_period(self) -> int | None:
        """Lockstep: the period the next opening frame must open (0, then ``period + 1``); anything else
        must not move the plant (reject it). Realtime: None, any."""

    def open_period(self, cycle: int) -> None:
        """Lockstep: physics up to the start of period ``cycle`` (the watchdog checked at every period
        start). Realtime: the first call starts the wall clock; later ones change nothing."""

    def sample(self, cycle: int) -> DriveSample:
        """The encoder and status answering period ``cycle`` (once per period: clears ``bad_frame``)."""

    def reported(self, cycle: int, position_counts: int, velocity_counts: int) -> None:
        """What the wire really carried for ``cycle``, if the profile wrapped or clamped the sample's
        counts to its fields (the plant's trace records what the encoder reported on the bus)."""

    def reject(self, reason: str) -> None:
        """Count a frame addressed to the drive that it refuses (bad length, range, sequence)."""

    def event(self, text: str, level: str = "INFO") -> None:
        """Put a line in the drive's log (WARN/ERROR for what a user should see)."""


Filters = list[dict[str, Any]] | None  # python-can can_filters for the frames a side consumes; None: all


class DriveSide(ABC):
    """The emulated drive's end of the protocol for one node: frames in, the power stage and frames out."""

    clocking: ClassVar[Clocking]
    needs_notifier: ClassVar[bool] = False  # see "Owning bus I/O" above
    done: bool = False  # the master ended the run (the drive process then exits cleanly)
    exit_reason: str = ""  # why ``done`` became True

    def attach(self, bus: Any, notifier: Any = None) -> None:
        """Bus modes: the python-can bus (and notifier), once before the first frame; offline: None."""
        return None

    @abstractmethod
    def can_filters(self) -> Filters:
        """The frames this drive consumes (kernel/driver filters; :meth:`accepts` still decides)."""

    @abstractmethod
    def accepts(self, frame: Frame) -> bool:
        """Is this frame addressed to this drive (its node)? Only accepted frames reach on_frame."""

    @abstractmethod
    def on_frame(self, frame: Frame, plant: PlantPort, now: float) -> Sequence[Frame]:
        """Act on one frame addressed to the drive; return the frames to send in answer. May raise
        :class:`BusBusy` (e.g. another drive with this node id answers)."""

    def waiting_for(self) -> str:
        """What the drive waits for before its first period, for the timeout (e.g. "no SYNC from a controller")."""
        return "no controller opened a period"

    def cyclic(self, plant: PlantPort, now: float) -> Sequence[Frame]:
        """Frames due at ``now`` on the drive's own clock (heartbeats, cyclic estimates). Called on every
        pass of the loop; return () when nothing is due."""
        return ()

    def next_due(self, now: float) -> float | None:
        """When :meth:`cyclic` next has something to send (the loop sleeps at most until then), or None."""
        return None

    def shutdown(self, plant: PlantPort, now: float) -> Sequence[Frame]:
        """Frames a drive sends as it goes away (e.g. a final heartbeat)."""
        return ()


class MasterSide(ABC):
    """The controller's end of the protocol for one drive: start-up, per-period exchange, stop."""

    clocking: ClassVar[Clocking]
    needs_notifier: ClassVar[bool] = False  # see "Owning bus I/O" above
    torque_range: tuple[float, float]  # what the wire carries; the controller clamps to it and counts
    stale_frames: int = 0  # answers to an earlier period, dropped (reported in the result)

    def attach(self, bus: Any, notifier: Any = None) -> None:
        """Bus modes: the python-can bus (and notifier), once before :meth:`startup`; offline: None."""
        return None

    @abstractmethod
    def can_filters(self) -> Filters:
        """The frames this master consumes (kernel/driver filters; :meth:`accepts` still decides)."""

    @abstractmethod
    def accepts(self, frame: Frame) -> bool:
        """Is this frame from our drive (or one the start-up must see, e.g. another master)?"""

    @abstractmethod
    def startup(self, now: float) -> Sequence[Frame]:
        """The first frames of the start-up sequence (e.g. clear errors, set mode, request enable)."""

    @abstractmethod
    def ready(self, now: float) -> bool:
        """Start-up done: the drive is ours, enabled or enabling, and may receive torque."""

    def waiting_for(self) -> str:
        """What start-up waits for, for the timeout message (e.g. "no drive heartbeat (frame 0x701)")."""
        return "no answer from the drive"

    @property
    def listen_s(self) -> float:
        """How long start-up must have heard the bus before :meth:`ready` (canhil: three heartbeat
        periods with no other master); 0: no such wait."""
        return 0.0

    def heard_since(self, t: float) -> None:
        """Start-up has been given everything on the bus since liveness time ``t`` (earlier than
        :meth:`startup`: a bus that records its traffic replayed what was on it before this node
        joined); a wait of :attr:`listen_s` counts from then."""
        return None

    def cyclic(self, now: float) -> Sequence[Frame]:
        """Frames due at ``now`` on the master's own clock (heartbeats); called on every pass of the loop."""
        return ()

    @abstractmethod
    def on_frame(self, frame: Frame, now: float) -> Feedback | None:
        """Decode one accepted frame; return the feedback of the open period once it is complete (its
        ``cycle`` is the open period's: the loop drops feedback of any other period).
        Raises ValueError for a frame that does not decode (logged, ignored), :class:`BusBusy` or
        :class:`DriveFault`."""

    @abstractmethod
    def open_period(self, cycle: int) -> Sequence[Frame]:
        """Frames that open period ``cycle`` (SYNC, polls; nothing for reply-clocked profiles). From now
        on, :meth:`on_frame` completes the feedback of ``cycle`` (older answers are stale)."""

    @abstractmethod
    def command(self, cycle: int, torque: float) -> Sequence[Frame]:
        """The frames that carry this period's torque command (already within :attr:`torque_range`)."""

    @abstractmethod
    def stop(self, cycle: int) -> Sequence[Frame]:
        """Zero torque, then disable (and tell the drive the run is over): sent on every exit path once
        :meth:`ready` was reached. ``cycle`` is the number of periods done."""

    def check(self, now: float) -> None:
        """Raise :class:`DriveSilent` when the drive's heartbeat or feedback is overdue (profile timeouts)."""
        return None

    def fused_offline(self, drive: DriveSide) -> FusedPeriods | None:
        """Offline: this profile's ordinary periods of this master and ``drive`` in one function (the two
        sides' per-period logic inlined, the same frames encoded and decoded), or None (the default):
        the loop calls the sides one by one. See :data:`FusedPeriods`."""
        return None

    def feedback_quanta(self, counts_per_unit: float) -> FeedbackQuanta:
        """The feedback's resolution on this wire. Default: one encoder count of position and one count
        per second of velocity (integer count fields); a profile with a coarser field overrides it."""
        return FeedbackQuanta(1.0 / counts_per_unit, 1.0 / counts_per_unit)


class OfflineLoop(Protocol):
    """The offline loop as a fused step (:meth:`MasterSide.fused_offline`) sees it: what it calls once a
    period's feedback is in, and what it keeps up to date as the loop's own period would."""

    compute: Callable[[int, Feedback], float]  # the control law of the period: the torque command
    on_cycle: Callable[[int], None] | None
    drive_faults: list[str]  # the first fault the drive reported (report_fault adds it)
    cycles_done: int
    heard: float  # liveness time of the last frame from the drive

    def report_fault(self, cycle: int, fb: Feedback) -> None: ...  # fb.faults is not empty


#: ``(loop, plant, inbox, now, k, cycles) -> (k_stop, opened)``: periods ``k .. k_stop - 1`` run whole, as
#: the loop runs them over a MemoryLink (the same side state, frames and order; ``now`` is the virtual
#: clock, which stands still meanwhile). It stops at the first period it cannot run alone: ``opened``
#: says whether it opened that one, whose answers then wait in ``inbox`` for the loop to collect.
FusedPeriods = Callable[[OfflineLoop, PlantPort, deque[Frame], float, int, int], tuple[int, bool]]


@dataclass(frozen=True, slots=True)
class ProfileSettings:
    """What both sides of a profile are built from (``Profile.make_drive`` / ``make_master``)."""

    mode: str = "lockstep"  # "offline", "lockstep" or "realtime"
    node: int | None = None  # the drive's node id; None: the profile's default
    dbc: Path | None = None  # None: the profile's own file under dbc/
    period: float = 0.01  # control period [s]
    counts_per_unit: float = 1e5  # the emulated encoder's counts per scenario unit (scenario drive table)
    bus: str = ""  # the bus spec, for messages only ("unixcan:rig"; "" offline)
    options: Mapping[str, Any] = field(default_factory=dict)  # profile-specific


@dataclass(frozen=True)
class Profile:
    """A registered drive profile."""

    name: str
    summary: str  # one line for ``hil profiles``
    clocking: Clocking
    make_drive: Callable[[ProfileSettings], DriveSide]
    make_master: Callable[[ProfileSettings], MasterSide]
    dbc: Path | None = None  # its DBC (or EDS) under dbc/
    default_node: int | None = None  # None: the protocol has no node id


class ProfileError(ValueError):
    """An unknown profile name, or a profile entry point that does not load."""


_REGISTERED: dict[tuple[tuple[str, int], ...], dict[str, str]] = {}  # by the import path and its folders' mtimes


def registered_profiles() -> dict[str, str]:
    """Every registered profile name with where it lives ("module:attribute"), built-in ones included.

    Reading the entry points opens every installed distribution's metadata (milliseconds, and every run
    asks twice): the answer is kept while the import path and the modification times of its folders
    (which installing or removing a package changes) stay the same."""
    key = tuple((entry, _mtime(entry)) for entry in sys.path)
    found = _REGISTERED.get(key)
    if found is None:
        found = dict(BUILTIN)
        for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
            found[ep.name] = ep.value
        _REGISTERED.clear()
        found = _REGISTERED[key] = dict(sorted(found.items()))
    return dict(found)


def _mtime(path: str) -> int:
    try:
        return os.stat(path or ".").st_mtime_ns
    except OSError:
        return -1


def _load(name: str, target: str) -> Profile:
    module, _, attr = target.partition(":")
    try:
        import importlib

        obj: Any = importlib.import_module(module.strip())
        for part in attr.strip().split(".") if attr else ():
            obj = getattr(obj, part)
    except Exception as exc:  # a broken third-party profile: say which, and why
        raise ProfileError(f"profile {name!r} ({target}) does not load: {type(exc).__name__}: {exc}") from exc
    if not isinstance(obj, Profile):
        raise ProfileError(f"profile {name!r} ({target}) is a {type(obj).__name__}, not a Profile")
    return obj


def available_profiles() -> dict[str, Profile]:
    """Every registered profile by name, loaded (raises ProfileError naming one that does not load)."""
    return {name: _load(name, target) for name, target in registered_profiles().items()}


def get_profile(name: str) -> Profile:
    """The profile registered as ``name``; ProfileError naming the registered ones if there is none."""
    registered = registered_profiles()
    if name not in registered:
        raise ProfileError(f"--profile: no drive profile {name!r} (registered: {', '.join(registered) or 'none'})")
    return _load(name, registered[name])
