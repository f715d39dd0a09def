"""The ``mit`` profile: MIT mode (Katz motor-control firmware; CubeMars/T-Motor AK), both sides (see
``mit_drive``, ``mit_master``, ``mit_wire``). Options are the fields of
:class:`~hil.wire.profiles.mit_wire.MitSettings` (the motor's ranges: default AK80-9); ``--node`` sets the
motor's CAN id (default 1)."""

from __future__ import annotations

from pathlib import Path

from hil.wire.profile import Clocking, Profile
from hil.wire.profiles.mit_drive import MitDrive
from hil.wire.profiles.mit_master import MitMaster

DBC = Path(__file__).resolve().parents[3] / "dbc" / "mit-ak80-9.dbc"

PROFILE = Profile(
    name="mit",
    summary="MIT mode (Mini-Cheetah / CubeMars AK): bit-packed p, v, kp, kd, t_ff; every frame answered",
    clocking=Clocking.REPLY,
    make_drive=MitDrive,
    make_master=MitMaster,
    dbc=DBC,
    default_node=1,
)
