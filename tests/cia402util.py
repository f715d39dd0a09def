"""Test helpers for the CiA 402 profile: a PlantPort over the rig's plant, links and a drive on a bus.

``RigPlant`` adapts the existing PlantNode/EmulatedDrive to the seam's PlantPort/PowerStage until the
seam provides its own; ``DriveLink`` is the in-memory FrameLink (offline); ``DriveOnBus`` runs the
emulated drive on a python-can bus in a thread, as the plant process does, for third-party masters.
"""

from __future__ import annotations

import queue
import threading
import time

import can

from controller.laws.base import Measurement
from controller.laws.registry import build_law
from controller.reference import build_reference
from hil.config import Section
from hil.profiles.cia402.drive import Cia402Drive
from hil.profiles.cia402.master import Cia402Master
from hil.scenario import Scenario, scenarios_from_dict
from hil.wire.frames import DriveState
from hil.wire.profile import DriveSample, Frame
from hil.wire.protocol import RigProtocol
from plant_emulator.node import PlantNode


class RigStage:
    """The seam's PowerStage over the rig's EmulatedDrive."""

    def __init__(self, node: PlantNode) -> None:
        self.d = node.drive

    @property
    def enabled(self) -> bool:
        return self.d.state == DriveState.ENABLED

    @property
    def fault(self) -> str | None:
        if self.d.state != DriveState.FAULT:
            return None
        return "watchdog" if self.d.fault_watchdog else "fault"

    def enable(self) -> None:
        if self.d.state != DriveState.FAULT:
            self.d.state = DriveState.ENABLED
            self.d.last_command_time = None

    def disable(self) -> None:
        if self.d.state != DriveState.FAULT:
            self.d.state = DriveState.DISABLED
        self.d.command = 0.0

    def set_torque(self, torque: float, now: float) -> None:
        self.d.command = torque
        self.d.last_command_time = now

    def feed_watchdog(self, now: float) -> None:
        self.d.last_command_time = now

    def trip(self, fault: str) -> None:
        self.d.state = DriveState.FAULT
        self.d.command = 0.0
        self.d.fault_watchdog = fault == "watchdog"

    def clear_fault(self) -> None:
        self.d.state = DriveState.DISABLED
        self.d.fault_watchdog = False
        self.d.command = 0.0
        self.d.last_command_time = None


class RigPlant:
    """The seam's PlantPort over the rig's PlantNode, clocked in lockstep (one period per call)."""

    def __init__(self, scn: Scenario) -> None:
        self.node = PlantNode(scn, RigProtocol())
        self.stage = RigStage(self.node)
        self.cpu = scn.drive.encoder_counts_per_unit
        self.dt = scn.dt

    @property
    def now(self) -> float:
        return self.node.period * self.dt

    def advance_period(self) -> None:
        if self.node.drive.check_watchdog(self.now):
            pass  # the drive side sees the latched fault on its next look at the stage
        self.node.advance_period()

    def sample(self, cycle: int) -> DriveSample:
        n, d = self.node, self.node.drive
        counts, vel = d.encoder(n.axis.x, n.axis.v, n.axis.t)
        n.trace.put(cycle, {"x_meas": counts / self.cpu, "v_meas": vel / self.cpu})
        return DriveSample(
            cycle=cycle,
            t=n.axis.t,
            position_counts=counts,
            velocity_counts=vel,
            counts_per_unit=self.cpu,
            applied_torque=n._last_applied(),
            saturated=n._last_saturated(),
            enabled=self.stage.enabled,
            fault=self.stage.fault,
            rejected_frames=d.rejected_frames,
        )

    def reject(self, reason: str) -> None:
        self.node.reject(reason)


class DriveLink:
    """FrameLink to an emulated drive in this process: ``send`` runs the drive, its answers wait for ``recv``."""

    def __init__(self, drive: Cia402Drive, plant: RigPlant) -> None:
        self.drive, self.plant = drive, plant
        self.answers: queue.Queue[Frame] = queue.Queue()
        self.sent: list[Frame] = []

    def send(self, frame: Frame) -> None:
        self.sent.append(frame)
        if self.drive.accepts(frame):
            for answer in self.drive.on_frame(frame, self.plant, self.plant.now):
                self.answers.put(answer)

    def recv(self, timeout: float) -> Frame | None:
        try:
            return self.answers.get(timeout=timeout)
        except queue.Empty:
            return None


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
        bytes(msg.data),
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        dlc=msg.dlc if msg.is_remote_frame else None,
    )


class DriveOnBus:
    """The emulated drive on a python-can bus, in a thread: every SYNC is one period (lockstep clocking)."""

    def __init__(self, bus: can.BusABC, drive: Cia402Drive, plant: RigPlant) -> None:
        self.bus, self.drive, self.plant = bus, drive, plant
        self.lock = threading.Lock()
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
                with self.lock:
                    out = self.drive.on_frame(frame, self.plant, self.plant.now)
                for f in out:
                    self.bus.send(to_message(f))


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


def exchange(drive: Cia402Drive, plant: RigPlant, frames, master: Cia402Master | None = None):
    """Frames to the drive; the drive's answers to the master. Returns (answers, feedback or None)."""
    answers, fb = [], None
    for f in frames:
        if drive.accepts(f):
            answers += drive.on_frame(f, plant, plant.now)
    if master is not None:
        for a in answers:
            if master.accepts(a):
                got = master.on_frame(a, plant.now)
                fb = fb or got
    return answers, fb


def run_offline(scn: Scenario, node: int = 1):
    """The CST loop offline (interim, until the seam's loop runs profiles): returns (plant, master, rows)."""
    plant = RigPlant(scn)
    drive = Cia402Drive(node, rated_torque=scn.drive.torque_limit)
    master = Cia402Master(node, counts_per_unit=scn.drive.encoder_counts_per_unit)
    master.connect(DriveLink(drive, plant))
    law = build_law(Section(scn.controller, "controller"), scn.dt)
    ref = build_reference(Section(scn.reference, "reference"))
    rows = []
    for k in range(scn.cycles):
        _, fb = exchange(drive, plant, master.open_period(k), master)
        assert fb is not None, f"no feedback for SYNC {k}"
        t = k * scn.dt
        u = law.update(
            ref(t),
            Measurement(
                t=t,
                position=fb.position,
                velocity=fb.velocity,
                applied_torque=fb.applied_torque,
                saturated=fb.saturated,
            ),
        )
        rows.append((t, fb.position, fb.velocity, fb.applied_torque, u))
        exchange(drive, plant, master.command(k, u))
    exchange(drive, plant, master.open_period(scn.cycles), master)
    exchange(drive, plant, master.stop())
    return plant, drive, master, rows
