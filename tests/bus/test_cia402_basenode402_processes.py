"""An unmodified canopen.BaseNode402 in this process, with its own Network and threads, drives the
emulated CiA 402 drive running as a real ``hil plant --profile cia402`` process, over unixcan:
start-up to OPERATION ENABLED, CST, torque by RPDO on SYNC, position/velocity/torque by TPDO; the
physics holds (constant torque on a free inertia: the velocity ramps by torque/inertia); NMT STOPPED
ends the drive's run cleanly."""

from __future__ import annotations

import itertools
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import canopen
import pytest

from hil.bus.spec import open_bus
from hil.process.runtime import read_json
from hil.wire.profiles.cia402.objects import EDS_PATH
from tests.rigutil import ROOT

pytestmark = pytest.mark.bus

NODE = 9
DT = 0.01
INERTIA = 2.0
CPU = 100000

SCENARIO = f"""
[scenario]
name = "cia402-free-inertia"
duration = 60.0
rate_hz = {1 / DT:g}
substeps = 10

[plant]
inertia = {INERTIA}
friction = {{ model = "none" }}

[drive]
torque_limit = 1.0
encoder_counts_per_unit = {CPU}
watchdog_timeout = 1.0

[controller]
law = "pid"
K = 1.0

[reference]
kind = "step"
amplitude = 0.0
"""


def test_basenode402_drives_the_plant_process(tmp_path: Path, private_bus: str) -> None:
    scenario = tmp_path / "free.toml"
    scenario.write_text(SCENARIO)
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    network = canopen.Network(open_bus(private_bus))
    network.connect()
    plant = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "plant",
            str(scenario),
            "--profile",
            "cia402",
            "--node",
            str(NODE),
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
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        node = canopen.BaseNode402(NODE, str(EDS_PATH))
        network.add_node(node)
        assert node.nmt.wait_for_heartbeat(timeout=30.0) == "PRE-OPERATIONAL"
        node.setup_402_state_machine()
        node.nmt.state = "OPERATIONAL"
        network.sync.start(DT)
        node.rpdo[1].start(DT)
        node.state = "OPERATION ENABLED"
        node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
        assert node.state == "OPERATION ENABLED" and node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"

        samples: list[tuple[int | None, int, int]] = []
        lock = threading.Lock()
        torque = {}
        node.tpdo[1].add_callback(lambda pdo: torque.__setitem__("pm", pdo[0x6077].raw))

        def on_tpdo2(pdo):
            with lock:
                samples.append((torque.get("pm"), pdo[0x6064].raw, pdo[0x606C].raw))

        node.tpdo[2].add_callback(on_tpdo2)
        node.rpdo[1][0x6071].raw = -400  # -0.4 Nm
        deadline = time.monotonic() + 20
        steady: list[tuple[int | None, int, int]] = []
        while time.monotonic() < deadline and len(steady) < 30:
            time.sleep(0.05)
            with lock:
                steady = [s for s in samples if s[0] == -400]
        assert len(steady) >= 30, f"only {len(steady)} TPDOs with the torque applied"
        dv = {b[2] - a[2] for a, b in itertools.pairwise(steady)}
        assert dv == {round(-0.4 / INERTIA * DT * CPU)}, dv  # -0.2 rad/s^2: -200 increments/s per period

        node.rpdo[1][0x6071].raw = 0
        node.state = "SWITCH ON DISABLED"
        network.sync.stop()
        node.rpdo[1].stop()
        node.nmt.state = "STOPPED"  # ends the emulated drive's run
        _, err = plant.communicate(timeout=30)
    finally:
        if plant.poll() is None:
            plant.kill()
            plant.communicate()
        network.disconnect()
    assert plant.returncode == 0, err
    result = read_json(tmp_path / "plant" / "plant.json")
    assert result["exit"] == "the master put the drive into NMT STOPPED" and result["final_state"] == "DISABLED"
    assert result["rejected_frames"] == 0 and result["watchdog_trips"] == 0
