"""Test helpers for the CiA 402 profile: scenarios, the master's start-up in memory, a drive on a bus."""

from __future__ import annotations

import threading
import time

import can

from hil.process.loop import MasterLoop, MemoryLink, VirtualClock
from hil.scenario import Scenario, scenarios_from_dict
from hil.wire.profile import Frame
from hil.wire.profiles.cia402.drive import Cia402Drive
from hil.wire.profiles.cia402.master import Cia402Master
from plant_emulator.node import LockstepPlant, PlantNode


def scenario(**over) -> Scenario:
    """A small scenario: free unit inertia by default, 100 Hz, 1 s."""
    raw = {
        "scenario": {"name": "cia402-test", "duration": 1.0, "rate_hz": 100, "substeps": 10},
        "plant": {"inertia": 1.0, "friction": {"model": "none"}},
        "drive": {"torque_limit": 1.0, "encoder_counts_per_unit": 100000, "watchdog_timeout": 0.05},
        "controller": {"law": "pid", "K": 1.0},
        "reference": {"kind": "step", "amplitude": 0.0},
    }
    for key, table in over.items():
        raw[key] = {**raw.get(key, {}), **table}
    return scenarios_from_dict(raw)[0]


def plant_for(scn: Scenario) -> LockstepPlant:
    return LockstepPlant(PlantNode(scn))


def start(master: Cia402Master, drive: Cia402Drive, plant: LockstepPlant) -> MemoryLink:
    """The master's start-up against the drive in memory, as offline runs do it (the seam's loop)."""
    clock = VirtualClock()
    link = MemoryLink(drive, plant, clock)
    MasterLoop(master, lambda k, fb: 0.0, link, clock, cycles=0, startup_timeout=20.0).start()
    return link


def exchange(drive: Cia402Drive, plant: LockstepPlant, frames, master: Cia402Master | None = None):
    """Frames to the drive; the drive's answers to the master. Returns (answers, feedback or None)."""
    answers, fb = [], None
    for f in frames:
        if drive.accepts(f):
            answers += drive.on_frame(f, plant, 0.0)
    if master is not None:
        for a in answers:
            if master.accepts(a):
                got = master.on_frame(a, plant.time)
                fb = fb or got
    return answers, fb


def to_message(frame: Frame) -> can.Message:
    return can.Message(
        arbitration_id=frame.arbitration_id,
        data=frame.data,
        is_extended_id=frame.is_extended_id,
        is_remote_frame=frame.is_remote_frame,
        dlc=frame.dlc if frame.is_remote_frame else None,
    )


def to_frame(msg: can.Message) -> Frame:
    return Frame(
        msg.arbitration_id,
        bytes(msg.data) if not msg.is_remote_frame else b"",
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        dlc=msg.dlc if msg.is_remote_frame else None,
    )


class DriveOnBus:
    """The emulated drive on a python-can bus, in a thread (lockstep clocking: every SYNC is one period),
    for masters that own their own Network and threads (canopen.BaseNode402 in a test)."""

    def __init__(self, bus: can.BusABC, drive: Cia402Drive, plant: LockstepPlant) -> None:
        self.bus, self.drive, self.plant = bus, drive, plant
        self._stop = threading.Event()
        self.thread = threading.Thread(target=self._run, name="cia402-drive", daemon=True)

    def __enter__(self) -> DriveOnBus:
        self.thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self.thread.join(5)

    def _run(self) -> None:
        while not self._stop.is_set():
            for f in self.drive.cyclic(self.plant, time.monotonic()):
                self.bus.send(to_message(f))
            msg = self.bus.recv(0.01)
            if msg is None or msg.is_error_frame:
                continue
            frame = to_frame(msg)
            if self.drive.accepts(frame):
                for f in self.drive.on_frame(frame, self.plant, time.monotonic()):
                    self.bus.send(to_message(f))
