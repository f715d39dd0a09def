"""The ``odrive-0.5`` and ``odrive-0.6`` profiles: ODrive CAN Simple, both sides (see ``odrive_drive``,
``odrive_master``, ``odrive_wire``). Options (``ProfileSettings.options``) are the fields of
:class:`~hil.wire.profiles.odrive_wire.OdriveSettings`; ``--node`` sets the node id (default 0)."""

from __future__ import annotations

from hil.wire.profile import Clocking, Profile, ProfileSettings
from hil.wire.profiles.odrive_drive import OdriveDrive
from hil.wire.profiles.odrive_master import OdriveMaster
from hil.wire.profiles.odrive_wire import GEN_05, GEN_06


def _drive_05(s: ProfileSettings) -> OdriveDrive:
    return OdriveDrive("0.5", s)


def _master_05(s: ProfileSettings) -> OdriveMaster:
    return OdriveMaster("0.5", s)


def _drive_06(s: ProfileSettings) -> OdriveDrive:
    return OdriveDrive("0.6", s)


def _master_06(s: ProfileSettings) -> OdriveMaster:
    return OdriveMaster("0.6", s)


PROFILE_05 = Profile(
    name="odrive-0.5",
    summary="ODrive CAN Simple, firmware 0.5 (v3.x): RTR-polled encoder estimates, Get_Iq torque, heartbeats",
    clocking=Clocking.POLL,
    make_drive=_drive_05,
    make_master=_master_05,
    dbc=GEN_05.dbc,
    default_node=0,
)

PROFILE_06 = Profile(
    name="odrive-0.6",
    summary="ODrive CAN Simple, firmware 0.6 (Pro/S1): RTR-polled encoder estimates, Get_Torques, heartbeats",
    clocking=Clocking.POLL,
    make_drive=_drive_06,
    make_master=_master_06,
    dbc=GEN_06.dbc,
    default_node=0,
)
