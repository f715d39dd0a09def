"""The ``cia402`` profile: CANopen CiA 402 in cyclic synchronous torque (CST), both of its sides.

The emulated drive (:mod:`.drive`) is ``canopen.LocalNode`` with the EDS ``dbc/canhil-cia402.eds``
plus the CiA 402 power state machine (:mod:`.power`); the master (:mod:`.master`) is the library's
``BaseNode402``. Clocking is CANopen SYNC: a SYNC opens period k on the drive (lockstep: one period of
physics), which answers with its synchronous TPDOs; the RPDO the master sends after it takes effect at
the next SYNC.

What the profile needs from the seam (``hil.wire.profile``) and how it fits:

- canopen wants to own bus I/O (a Network with a Notifier thread; the SDO client blocks for answers).
  Neither side gets a bus here: both run canopen on :class:`~.network.FrameNetwork`, a Network whose
  ``send_message`` goes to the side's outbox and which the side feeds received frames by ``notify``
  (the library's documented custom-backend seam). So ``needs_notifier`` stays False and ``attach`` is
  not used, and offline, lockstep and realtime exchange the same frames.
- the drive side is frame-in/frame-out as it stands (SDO server, NMT, heartbeat via ``cyclic``).
- the master's start-up is canopen's blocking conversation on a thread (``startup`` starts it); it
  relies on the loop calling ``cyclic`` and ``on_frame`` during start-up, as ``MasterLoop.start`` does.
  ``cyclic`` blocks briefly (a handshake with that thread, at most until the conversation's next request
  or answer wait), the one exception to "a side never blocks".
- the emulated drive ends its run (``done``) on NMT STOPPED, the last frame of the master's ``stop``.
- ``MasterSide.describe(frame)`` (what ``hil monitor`` uses where a profile has it) decodes heartbeat,
  EMCY, SDO answers and the TPDOs with the mapping start-up writes (the EDS default), sending nothing.
- In realtime a TPDO that comes after the next SYNC counts for the period then open: CANopen PDOs carry
  no period number (the drive answers every SYNC in lockstep, so lockstep and offline are exact).
- one line in :data:`hil.wire.profile.BUILTIN` (and the pyproject entry point).
- ``ProfileSettings.options`` (a scenario's ``[profile.cia402]`` table, where the rig reads one):
  ``rated_torque`` (0x6076 of the emulated drive, and the master's
  expectation before it reads 0x6076; default 1.0 Nm, so 1 per mille = 1 mNm), ``torque_ceiling`` (the
  controller's own limit), ``heartbeat_ms`` (0x1017, default the EDS's 100 ms); ``dbc`` overrides the EDS.
"""

from __future__ import annotations

from typing import Any

from hil.wire.profile import Clocking, Profile, ProfileSettings
from hil.wire.profiles.cia402.drive import Cia402Drive
from hil.wire.profiles.cia402.master import Cia402Master
from hil.wire.profiles.cia402.objects import EDS_PATH

DEFAULT_NODE = 1


OPTIONS = ("rated_torque", "torque_ceiling", "heartbeat_ms")


def _option(settings: ProfileSettings, name: str, default: Any, kind: type) -> Any:
    unknown = sorted(set(settings.options) - set(OPTIONS))
    if unknown:
        raise ValueError(f"cia402 option {unknown[0]!r}: unknown (known: {', '.join(OPTIONS)})")
    value = settings.options.get(name, default)
    if value is None:
        return None
    try:
        return kind(value)
    except (TypeError, ValueError):
        raise ValueError(f"cia402 option {name}: expected a {kind.__name__}, got {value!r}") from None


def make_drive(settings: ProfileSettings) -> Cia402Drive:
    return Cia402Drive(
        node=settings.node or DEFAULT_NODE,
        rated_torque=_option(settings, "rated_torque", 1.0, float),
        heartbeat_ms=_option(settings, "heartbeat_ms", None, int),
        eds=settings.dbc or EDS_PATH,
    )


def make_master(settings: ProfileSettings) -> Cia402Master:
    return Cia402Master(
        node=settings.node or DEFAULT_NODE,
        counts_per_unit=settings.counts_per_unit,
        rated_torque=_option(settings, "rated_torque", 1.0, float),
        torque_ceiling=_option(settings, "torque_ceiling", None, float),
        eds=settings.dbc or EDS_PATH,
    )


PROFILE = Profile(
    name="cia402",
    summary="CANopen CiA 402 drive in cyclic synchronous torque (canopen LocalNode / BaseNode402)",
    clocking=Clocking.SYNC_PDO,
    make_drive=make_drive,
    make_master=make_master,
    dbc=EDS_PATH,
    default_node=DEFAULT_NODE,
)
