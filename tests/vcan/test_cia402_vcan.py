"""can-utils and the cia402 profile on real SocketCAN: ``cansend`` frames, built from the PDO mapping
in the drive's own EDS, move the emulated CiA 402 drive; ``candump`` of a run decodes with the EDS to
the values the controller logged. Function, not speed (the guest's clock is slow)."""

from __future__ import annotations

import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import canopen
import numpy as np
import pytest

from hil.log.trace import load_trace
from hil.wire.profiles.cia402.objects import EDS_PATH
from tests.rigutil import ROOT, SCENARIOS, hil

pytestmark = pytest.mark.vcan
NODE = 5
CPU = 100000
INERTIA = 2.0
DT = 0.01

FREE_INERTIA = f"""
[scenario]
name = "cia402-free-inertia"
duration = 30.0
rate_hz = {1 / DT:g}
substeps = 10

[plant]
inertia = {INERTIA}
friction = {{ model = "none" }}

[drive]
torque_limit = 1.0
encoder_counts_per_unit = {CPU}
watchdog_timeout = 5.0

[controller]
law = "pid"
K = 1.0

[reference]
kind = "step"
amplitude = 0.0
"""


class PdoLayout:
    """One PDO as the EDS maps it by default (0x1600.. / 0x1A00..): encode and decode its frames."""

    def __init__(self, od: canopen.ObjectDictionary, mapping_index: int) -> None:
        record = od[mapping_index]
        self.objects = []
        for sub in range(1, record[0].default + 1):
            entry = record[sub].default
            index, subindex, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
            var = od[index] if isinstance(od[index], canopen.objectdictionary.ODVariable) else od[index][subindex]
            assert len(var) == bits
            self.objects.append(var)

    def encode(self, **values: int) -> bytes:
        return b"".join(var.encode_raw(values[hex(var.index)]) for var in self.objects)

    def decode(self, data: bytes) -> dict[int, int]:
        out, offset = {}, 0
        for var in self.objects:
            n = len(var) // 8
            out[var.index] = var.decode_raw(data[offset : offset + n])
            offset += n
        return out


@pytest.fixture(scope="module")
def eds() -> canopen.ObjectDictionary:
    return canopen.import_od(str(EDS_PATH), NODE)


def _cansend(channel: str, frame_id: int, data: bytes) -> None:
    subprocess.run(["cansend", channel, f"{frame_id:03X}#{data.hex().upper()}"], check=True, timeout=10)


def _sdo_write(channel: str, index: int, value: int, size: int) -> None:
    command = 0x23 | ((4 - size) << 2)  # expedited download, size indicated
    data = struct.pack("<BHB", command, index, 0) + value.to_bytes(size, "little", signed=value < 0).ljust(4, b"\0")
    _cansend(channel, 0x600 + NODE, data)


def test_cansend_frames_move_the_emulated_drive(
    tmp_path: Path, vcan_channel: str, socketcan_bus, recv_until, eds
) -> None:
    rpdo1, tpdo1, tpdo2 = PdoLayout(eds, 0x1600), PdoLayout(eds, 0x1A00), PdoLayout(eds, 0x1A01)
    cob = {n: eds[0x1400 + n - 1][1].default & 0x7FF for n in (1,)}
    tcob = {n: eds[0x1800 + n - 1][1].default & 0x7FF for n in (1, 2)}
    scenario = tmp_path / "free.toml"
    scenario.write_text(FREE_INERTIA)
    listener = socketcan_bus()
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
            "--mode",
            "lockstep",
            "--bus",
            f"socketcan:{vcan_channel}",
            "--out",
            str(tmp_path / "plant"),
            "--rerun",
            "off",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        recv_until(listener, lambda m: m.arbitration_id == 0x700 + NODE, 60)  # boot-up / heartbeat
        _sdo_write(vcan_channel, 0x6060, 10, 1)  # cyclic synchronous torque
        recv_until(listener, lambda m: m.arbitration_id == 0x580 + NODE)
        for cw in (0x06, 0x0F):  # shutdown, switch on + enable operation
            _sdo_write(vcan_channel, 0x6040, cw, 2)
            answer = recv_until(listener, lambda m: m.arbitration_id == 0x580 + NODE)
            assert answer.data[0] == 0x60, answer  # download confirmed, no abort
        _cansend(vcan_channel, 0x000, bytes([0x01, NODE]))  # NMT start
        torque_pm = 250
        velocities, torques, statuswords = [], [], []
        for _ in range(30):
            _cansend(vcan_channel, cob[1], rpdo1.encode(**{"0x6040": 0x0F, "0x6071": torque_pm}))
            _cansend(vcan_channel, 0x080, b"")
            t1 = recv_until(listener, lambda m: m.arbitration_id == tcob[1])
            t2 = recv_until(listener, lambda m: m.arbitration_id == tcob[2])
            v1, v2 = tpdo1.decode(bytes(t1.data)), tpdo2.decode(bytes(t2.data))
            statuswords.append(v1[0x6041])
            torques.append(v1[0x6077])
            velocities.append(v2[0x606C])
        assert all(sw & 0x6F == 0x27 for sw in statuswords)  # OPERATION ENABLED throughout
        assert torques[-1] == torque_pm  # torque actual in per mille of 0x6076, as sent
        # each RPDO takes effect at the next SYNC: from then on +0.25 Nm / 2 kg m^2 * 10 ms per SYNC
        ramp = np.diff(velocities[2:])
        assert np.all(ramp == round(torque_pm / 1000 / INERTIA * DT * CPU)), velocities
        _cansend(vcan_channel, 0x000, bytes([0x02, NODE]))  # NMT stop: the emulated drive's run ends
        assert plant.wait(timeout=30) == 0
    finally:
        if plant.poll() is None:
            plant.send_signal(signal.SIGTERM)
            plant.wait(timeout=10)


def test_candump_of_a_cia402_run_decodes_with_the_eds(tmp_path: Path, vcan_channel: str, eds) -> None:
    dump = subprocess.Popen(["candump", "-L", vcan_channel], stdout=subprocess.PIPE, text=True)
    try:
        time.sleep(0.5)
        hil(
            "run",
            str(SCENARIOS / "windup.toml"),
            "--variant",
            "Tt=1",
            "--duration",
            "2",
            "--rerun",
            "off",
            "--profile",
            "cia402",
            "--bus",
            f"socketcan:{vcan_channel}",
            "--out",
            str(tmp_path),
        )
        time.sleep(0.5)
    finally:
        dump.send_signal(signal.SIGINT)
        out, _ = dump.communicate(timeout=10)
    node = 1  # the profile's default
    rpdo1, tpdo1, tpdo2 = (PdoLayout(canopen.import_od(str(EDS_PATH), node), i) for i in (0x1600, 0x1A00, 0x1A01))
    rated = eds[0x6076].default / 1000.0  # Nm per 1000 per mille
    frames: dict[int, list[bytes]] = {}
    for line in out.splitlines():
        _, _, frame = line.split()
        fid, data = frame.split("#")
        frames.setdefault(int(fid, 16), []).append(bytes.fromhex(data))
    cycles = 200
    assert len(frames[0x080]) == cycles + 1  # SYNC, plus the one that closes the last period
    assert len(frames[0x180 + node]) == len(frames[0x280 + node]) == cycles + 1
    ctrl = load_trace(tmp_path / "Tt=1" / "controller.npz")
    positions = [tpdo2.decode(d)[0x6064] / CPU for d in frames[0x280 + node]]
    np.testing.assert_array_equal(positions[:cycles], ctrl["position"])
    applied = [tpdo1.decode(d)[0x6077] / 1000 * rated for d in frames[0x180 + node]]
    np.testing.assert_allclose(applied[:cycles], ctrl["applied"], atol=1e-12)
    commands = [rpdo1.decode(d) for d in frames[0x200 + node]]
    streamed = [c[0x6071] / 1000 * rated for c in commands if c[0x6040] == 0x0F][:cycles]
    np.testing.assert_allclose(streamed, np.round(ctrl["command"] / rated * 1000) / 1000 * rated, atol=1e-12)
    assert commands[-1] == {0x6040: 0x0000, 0x6071: 0}  # the stop sequence: disable voltage, zero torque
    assert frames[0x000][-1] == bytes([0x02, node])  # and NMT STOPPED last
