"""The drive-profile seam: what the rig needs from a drive protocol, on the drive side and the master side.

A *profile* is everything about one drive protocol, found from one name (``canhil``, ``odrive-0.6``,
``cia402``, ``mit``): its DBC (or EDS), its frames, the emulated drive's side of the protocol and the
controller's (master's) side. Profiles are registered in the ``canhil.profiles`` entry-point group, as
python-can registers interfaces in ``can.interface``, so a third-party package adds one without editing
canhil::

    [project.entry-points."canhil.profiles"]
    mydrive = "mypackage.mydrive:PROFILE"

Both sides speak SI units of the scenario (position in m or rad, velocity in m/s or rad/s, torque in
N or Nm) and convert at this edge; the wire quantisation (encoder counts, a 12-bit MIT torque) is the
profile's. Nothing here knows physics, a clock or Rerun: the emulated power stage is reached through the
small :class:`PowerStage` protocol, the plant's time through :class:`PlantPort`.

How a period is clocked (:class:`Clocking`) is the profile's: in lockstep a period advances only when
the drive side says so (it calls :meth:`PlantPort.advance_period`), which keeps a lockstep run over a
bus equal to the offline run that exchanges the same frames in memory.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from enum import StrEnum
from importlib import metadata
from typing import Any, Protocol

ENTRY_POINT_GROUP = "canhil.profiles"


class Clocking(StrEnum):
    """What opens a period in lockstep."""

    SYNC_ECHO = "sync-echo"  # master sends SYNC(k), the drive answers with feedback for k (canhil)
    SYNC_PDO = "sync-pdo"  # CANopen SYNC; TPDOs answer, RPDOs take effect at the next SYNC (cia402)
    POLL = "poll"  # master polls with RTR frames; the poll of the encoder opens a period (odrive)
    REPLY = "reply"  # every command is answered with the drive's state (mit)


@dataclass(frozen=True, slots=True)
class Frame:
    """One CAN frame as both sides exchange it (a python-can Message is built only at the bus)."""

    arbitration_id: int
    data: bytes = b""
    is_extended_id: bool = False
    is_remote_frame: bool = False
    dlc: int | None = None  # for RTR frames: the requested length

    def __post_init__(self) -> None:
        if not 0 <= self.arbitration_id < (1 << (29 if self.is_extended_id else 11)):
            raise ValueError(f"frame id 0x{self.arbitration_id:X} does not fit a "
                             f"{'29' if self.is_extended_id else '11'}-bit identifier")


@dataclass(frozen=True, slots=True)
class Feedback:
    """What the master decoded for one period, in scenario units."""

    cycle: int
    position: float
    velocity: float
    applied_torque: float | None  # None: the profile does not report it (anti-windup then models it)
    saturated: bool | None  # None: not reported
    enabled: bool
    faults: tuple[str, ...] = ()
    extra: Mapping[str, float] = field(default_factory=dict)  # profile-specific values worth logging


class DriveFault(RuntimeError):
    """The drive reports a fault, or refuses to enable: the master stops, zero torque, then disable."""


class DriveSilent(RuntimeError):
    """Lost feedback: no heartbeat or no encoder frame within the profile's timeout."""


class PowerStage(Protocol):
    """The emulated drive's power stage (limits, watchdog, fault latch), as a drive side drives it."""

    @property
    def enabled(self) -> bool: ...
    @property
    def fault(self) -> str | None: ...  # latched fault name ("watchdog", "estop", ...), None if none

    def enable(self) -> None: ...
    def disable(self) -> None: ...
    def set_torque(self, torque: float, now: float) -> None: ...  # feeds the watchdog
    def feed_watchdog(self, now: float) -> None: ...
    def trip(self, fault: str) -> None: ...  # latch a fault: zero torque
    def clear_fault(self) -> None: ...


@dataclass(frozen=True, slots=True)
class DriveSample:
    """What the emulated encoder and power stage report at one sampling instant."""

    cycle: int
    t: float
    position_counts: int  # encoder counts (quantised, wrapped by the profile if its field is narrower)
    velocity_counts: int  # counts per second
    counts_per_unit: float
    applied_torque: float  # over the period that just ended
    saturated: bool
    enabled: bool
    fault: str | None
    rejected_frames: int


class PlantPort(Protocol):
    """The emulated plant as a drive side sees it."""

    stage: PowerStage

    def advance_period(self) -> None:
        """Lockstep: one control period of physics. Realtime: nothing (the wall clock moves it)."""

    def sample(self, cycle: int) -> DriveSample: ...

    def reject(self, reason: str) -> None:
        """Count a frame addressed to the drive that it refuses (bad length, range, sequence)."""


class DriveSide(ABC):
    """The emulated drive's end of the protocol for one node: frames in, the power stage and frames out."""

    clocking: Clocking

    @abstractmethod
    def accepts(self, frame: Frame) -> bool:
        """Is this frame addressed to this drive (its node)? Everything it accepts is counted."""

    @abstractmethod
    def on_frame(self, frame: Frame, plant: PlantPort, now: float) -> Sequence[Frame]:
        """Act on one frame addressed to the drive; return the frames to send in answer."""

    def cyclic(self, plant: PlantPort, now: float) -> Sequence[Frame]:
        """Realtime: the frames due at ``now`` on the drive's own clock (heartbeats, cyclic estimates)."""
        return ()

    def next_due(self, now: float) -> float | None:
        """When :meth:`cyclic` next has something to send, or None."""
        return None

    def shutdown(self, plant: PlantPort, now: float) -> Sequence[Frame]:
        """Frames a drive sends as it goes away (e.g. a final heartbeat)."""
        return ()


class MasterSide(ABC):
    """The controller's end of the protocol for one drive: start-up, per-period exchange, stop."""

    clocking: Clocking

    @abstractmethod
    def accepts(self, frame: Frame) -> bool:
        """Is this frame from our drive?"""

    @abstractmethod
    def startup(self) -> Sequence[Frame]:
        """The first frames of the start-up sequence (e.g. clear errors, set mode, request enable)."""

    @abstractmethod
    def on_frame(self, frame: Frame, now: float) -> Feedback | None:
        """Decode one frame from the drive; return the period's feedback once it is complete.
        Raises :class:`DriveFault` on a fault the drive reports."""

    @abstractmethod
    def ready(self) -> bool:
        """Start-up done: the drive is enabled and may receive torque."""

    @abstractmethod
    def open_period(self, cycle: int) -> Sequence[Frame]:
        """Frames that open period ``cycle`` (SYNC, polls; nothing for reply-clocked profiles)."""

    @abstractmethod
    def command(self, cycle: int, torque: float) -> Sequence[Frame]:
        """The frames that carry this period's torque command."""

    @abstractmethod
    def stop(self) -> Sequence[Frame]:
        """Zero torque, then disable: sent on every exit path."""

    def check(self, now: float) -> None:
        """Raise :class:`DriveSilent` when the drive's heartbeat or feedback is overdue."""
        return None


@dataclass(frozen=True)
class Profile:
    """A registered drive profile."""

    name: str
    summary: str
    make_drive: Any  # Callable[[ProfileSettings], DriveSide]
    make_master: Any  # Callable[[ProfileSettings], MasterSide]
    settings: Mapping[str, Any] = field(default_factory=dict)  # defaults: node id, rates, ranges ...


class ProfileError(ValueError):
    """An unknown profile name, or a profile entry point that does not load."""


def available_profiles() -> dict[str, Profile]:
    """Every registered profile by name (entry-point group ``canhil.profiles``)."""
    found: dict[str, Profile] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        try:
            profile = ep.load()
        except Exception as exc:  # a broken third-party profile must not hide the others
            raise ProfileError(f"profile {ep.name!r} ({ep.value}) does not load: {exc}") from exc
        if not isinstance(profile, Profile):
            raise ProfileError(f"profile {ep.name!r} ({ep.value}) is a {type(profile).__name__}, not a Profile")
        found[ep.name] = profile
    return found


def get_profile(name: str) -> Profile:
    profiles = available_profiles()
    try:
        return profiles[name]
    except KeyError:
        raise ProfileError(f"no drive profile {name!r} (registered: {', '.join(sorted(profiles)) or 'none'})") from None
