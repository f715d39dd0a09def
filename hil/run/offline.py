"""Offline mode: plant and controller in one process, no bus, as fast as the CPU goes.

It is the lockstep run with the bus replaced by memory: the same ``MasterLoop`` and the same profile
exchange the very frames of a lockstep run (so values are quantised exactly as on the bus), handed to the
drive side in memory; a virtual clock runs the profile's start-up handshake.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from controller.node import ControllerNode
from hil.process.loop import MasterLoop, MemoryLink, VirtualClock, attach
from hil.scenario import Scenario, profile_options
from hil.wire.profile import Profile, ProfileSettings, get_profile
from plant_emulator.node import LockstepPlant, PlantNode


@dataclass
class OfflineResult:
    plant: PlantNode
    controller: ControllerNode
    events: list[tuple[str, str, int]] = field(default_factory=list)  # (text, level, cycle)
    fused_cycles: int = 0  # periods the profile's fused offline step ran (the rest: the sides one by one)


def run_offline(
    scn: Scenario, profile: Profile | str = "canhil", *, node: int | None = None, dbc: Path | None = None
) -> OfflineResult:
    prof = get_profile(profile) if isinstance(profile, str) else profile
    settings = ProfileSettings(
        mode="offline",
        node=node,
        dbc=dbc,
        period=scn.dt,
        counts_per_unit=scn.drive.encoder_counts_per_unit,
        options=profile_options(scn, prof.name),
    )
    master, drive = prof.make_master(settings), prof.make_drive(settings)
    plant = PlantNode(scn)
    events: list[tuple[str, str, int]] = []
    plant.on_event = lambda text, level, period: events.append((text, level, period))
    ctrl = ControllerNode(scn, master.torque_range)
    clock = VirtualClock()
    link = MemoryLink(drive, LockstepPlant(plant), clock)
    loop = MasterLoop(
        master,
        ctrl.compute,
        link,
        clock,
        cycles=scn.cycles,
        event=lambda text, level, cycle: events.append((text, level, cycle)),
    )
    attach(master, None)
    attach(drive, None)
    try:
        loop.run()
    finally:
        loop.stop()
    plant.trace.trim("t")  # the closing sample has no period of its own
    return OfflineResult(plant, ctrl, events, loop.fused_cycles)
