"""Safety of the cia402 controller side against a faulted, silenced and killed drive, and of the emulated
drive against a killed controller: refuse to start on a fault, exit non-zero with one line, zero torque
then disable as the last frames; the drive's command timeout trips with EMCY 0x8250."""

from __future__ import annotations

import os
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from hil.bus.spec import open_bus
from hil.process.runtime import read_json
from hil.wire.profiles.cia402.drive import Cia402Drive
from tests.cia402util import DriveOnBus, plant_for, scenario, to_frame
from tests.rigutil import ROOT, SCENARIOS

pytestmark = pytest.mark.bus
NODE = 1
WINDUP = str(SCENARIOS / "windup.toml")


def controller(bus: str, out: Path, *extra: str, mode: str = "lockstep") -> subprocess.Popen[str]:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "controller",
            WINDUP,
            "--variant",
            "Tt=1",
            "--profile",
            "cia402",
            "--bus",
            bus,
            "--mode",
            mode,
            "--rerun",
            "off",
            "--out",
            str(out),
            "--liveness-timeout",
            "1",
            *extra,
        ],
        cwd=ROOT,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


class Recorder:
    """Every frame on the bus, as a thread collects it."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus, self.frames, self._stop = bus, [], threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.05)
            if msg is not None and not msg.is_error_frame:
                self.frames.append(to_frame(msg))

    def stop(self) -> list:
        self._stop.set()
        self.thread.join(5)
        self.bus.shutdown()
        return self.frames


class SilentAfter(DriveOnBus):
    """The emulated drive that stops answering at SYNC ``n`` (power loss of its bus side)."""

    def __init__(self, *args, n: int) -> None:
        super().__init__(*args)
        self.n = n

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.bus.recv(0.01)
            if msg is None or self.drive.syncs >= self.n:
                continue
            frame = to_frame(msg)
            if self.drive.accepts(frame):
                for f in [
                    *self.drive.on_frame(frame, self.plant, time.monotonic()),
                    *self.drive.cyclic(self.plant, time.monotonic()),
                ]:
                    self.bus.send(can.Message(arbitration_id=f.arbitration_id, data=f.data, is_extended_id=False))


def sdo_writes_to(frames, index: int) -> list[int]:
    """Values of expedited SDO downloads to ``index`` (the master's writes), in order."""
    out = []
    for f in frames:
        if (
            f.arbitration_id == 0x600 + NODE
            and f.data[0] & 0xE0 == 0x20
            and struct.unpack_from("<H", f.data, 1)[0] == index
        ):
            out.append(struct.unpack_from("<h" if index == 0x6071 else "<H", f.data, 4)[0])
    return out


def test_refuses_a_drive_in_fault(tmp_path: Path, private_bus: str) -> None:
    plant = plant_for(scenario())
    drive = Cia402Drive(NODE)
    drive.cyclic(plant, 0.0)
    plant.stage.trip("watchdog")
    drive.cyclic(plant, 0.0)
    rec = Recorder(open_bus(private_bus))
    with DriveOnBus(open_bus(private_bus), drive, plant):
        proc = controller(private_bus, tmp_path)
        _, err = proc.communicate(timeout=120)
    frames = rec.stop()
    assert proc.returncode == 4
    assert "is in FAULT with error code 0x8250" in err and len(err.strip().splitlines()) == 1, err
    assert sdo_writes_to(frames, 0x6040) == []  # never tried to enable
    assert drive.power.state == "FAULT"


def test_drive_silent_mid_run_stops_with_zero_torque_then_disable(tmp_path: Path, private_bus: str) -> None:
    plant = plant_for(scenario())
    drive = Cia402Drive(NODE)
    rec = Recorder(open_bus(private_bus))
    with SilentAfter(open_bus(private_bus), drive, plant, n=50):
        proc = controller(private_bus, tmp_path)
        _, err = proc.communicate(timeout=120)
    frames = rec.stop()
    assert proc.returncode == 4 and "did not answer period 50" in err, err
    # the last frames: RPDO torque 0, SDO target torque 0, SDO controlword 0 (disable voltage), NMT stop
    assert sdo_writes_to(frames, 0x6071)[-1] == 0 and sdo_writes_to(frames, 0x6040)[-1] == 0x0000
    last = frames[-1]
    assert (last.arbitration_id, last.data) == (0x000, bytes([0x02, NODE]))
    stop_rpdos = [struct.unpack("<Hh", f.data) for f in frames if f.arbitration_id == 0x200 + NODE][-2:]
    assert stop_rpdos == [(0x0F, 0), (0x00, 0)]  # zero torque first, then disable
    result = read_json(tmp_path / "controller.json")
    assert result["cycles_done"] == 50 and "did not answer" in result["exit"]


def test_killed_drive_process_is_a_clear_error(tmp_path: Path, private_bus: str) -> None:
    plant = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "plant",
            WINDUP,
            "--variant",
            "Tt=1",
            "--profile",
            "cia402",
            "--bus",
            private_bus,
            "--mode",
            "lockstep",
            "--rerun",
            "off",
            "--out",
            str(tmp_path / "plant"),
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    listener = open_bus(private_bus)
    try:
        proc = controller(private_bus, tmp_path / "ctrl")
        deadline = time.monotonic() + 60
        seen = 0
        while seen < 100 and time.monotonic() < deadline:  # well into the run: TPDOs flowing
            msg = listener.recv(0.5)
            seen += msg is not None and msg.arbitration_id == 0x280 + NODE
        assert seen >= 100
        plant.send_signal(signal.SIGKILL)
        _, err = proc.communicate(timeout=60)
    finally:
        listener.shutdown()
        for p in (plant,):
            if p.poll() is None:
                p.kill()
            p.communicate()
    assert proc.returncode == 4 and len(err.strip().splitlines()) == 1, err
    assert "did not answer period" in err or "no TPDO" in err or "no heartbeat" in err, err


def test_killed_controller_trips_the_drives_command_timeout(tmp_path: Path, private_bus: str) -> None:
    """Realtime: the controller vanishes mid-run; the emulated drive's command timeout trips on the wall
    clock: EMCY 0x8250 (RPDO timeout) on the bus, torque to zero, FAULT."""
    plant = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "plant",
            WINDUP,
            "--variant",
            "Tt=1",
            "--profile",
            "cia402",
            "--bus",
            private_bus,
            "--mode",
            "realtime",
            "--rerun",
            "off",
            "--out",
            str(tmp_path / "plant"),
            "--liveness-timeout",
            "3",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    rec = Recorder(open_bus(private_bus))
    try:
        proc = controller(private_bus, tmp_path / "ctrl", mode="realtime")
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and sum(f.arbitration_id == 0x280 + NODE for f in rec.frames) < 50:
            time.sleep(0.1)
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=30)
        plant.communicate(timeout=60)
    finally:
        for p in (plant,):
            if p.poll() is None:
                p.kill()
                p.communicate()
    frames = rec.stop()
    emcy = [struct.unpack_from("<HB", f.data) for f in frames if f.arbitration_id == 0x80 + NODE]
    assert (0x8250, 0x11) in emcy, emcy
    result = read_json(tmp_path / "plant" / "plant.json")
    assert result["watchdog_trips"] >= 1 and result["final_state"] == "FAULT"


def test_ctrl_c_stops_with_zero_torque_then_disable(tmp_path: Path, private_bus: str) -> None:
    plant = plant_for(scenario())
    drive = Cia402Drive(NODE)
    rec = Recorder(open_bus(private_bus))
    with DriveOnBus(open_bus(private_bus), drive, plant):
        proc = controller(private_bus, tmp_path)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and drive.syncs < 100:
            time.sleep(0.05)
        assert drive.syncs >= 100 and drive.power.state == "OPERATION ENABLED"
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
        time.sleep(0.2)
    frames = rec.stop()
    assert proc.returncode == 130
    assert sdo_writes_to(frames, 0x6071)[-1] == 0 and sdo_writes_to(frames, 0x6040)[-1] == 0x0000
    sent = [f for f in frames if f.arbitration_id in (0x000, 0x080, 0x200 + NODE, 0x600 + NODE)]  # the master's
    assert (sent[-1].arbitration_id, sent[-1].data) == (0x000, bytes([0x02, NODE]))
    assert drive.power.state == "SWITCH ON DISABLED" and plant.stage.applied() == (0.0, False)
    assert drive.done  # NMT STOPPED
