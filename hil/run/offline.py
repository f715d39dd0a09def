"""Offline mode: plant and controller nodes in one process, no bus, as fast as the CPU goes.

Frames still go through the DBC codec, so the values are quantised exactly as on the bus; the
sequence per cycle is the lockstep one (SYNC k: advance one period, sample; controller answers).
"""

from __future__ import annotations

from dataclasses import dataclass

from controller.node import ControllerNode
from hil.scenario import Scenario
from hil.wire.protocol import DriveStatus, EncoderFb, RigProtocol
from plant_emulator.node import PlantNode


@dataclass
class OfflineResult:
    plant: PlantNode
    controller: ControllerNode


def run_offline(scn: Scenario, protocol: RigProtocol | None = None) -> OfflineResult:
    proto = protocol or RigProtocol()
    plant = PlantNode(scn, proto)
    ctrl = ControllerNode(scn, proto)
    fb_id, st_id = proto.fb.frame_id, proto.status.frame_id
    for k in range(scn.cycles):
        if k:
            plant.advance_period()
        fb_data, st_data = plant.sample(k)
        fb = proto.decode(fb_id, fb_data)
        st = proto.decode(st_id, st_data)
        assert isinstance(fb, EncoderFb) and isinstance(st, DriveStatus)
        plant.handle_command(ctrl.compute(k, fb, st), now=k * scn.dt)
    # the final SYNC: the last command is applied over the final period too (as in lockstep)
    plant.advance_period()
    plant.sample(scn.cycles)
    plant.trace.trim("t")  # the closing sample has no period of its own
    return OfflineResult(plant, ctrl)
