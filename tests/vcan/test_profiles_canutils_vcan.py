"""can-utils against the odrive-0.5, odrive-0.6 and mit profiles on real SocketCAN (vcan0).

cansend is the controller: frames built from the profile's own DBC (dbc/odrive-cansimple-0.x.dbc,
dbc/mit-ak80-9.dbc) move the emulated drive, whose answers decode with the same DBC; and candump of a
rig run decodes frame by frame with the DBC, its torque commands being the controller's. Lockstep, so
the slow clock of the user-mode Linux guest cannot change the result.
"""

from __future__ import annotations

import math
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import cantools
import numpy as np
import pytest

from hil.log.trace import load_trace
from tests.rigutil import ROOT, SCENARIOS, hil

pytestmark = [
    pytest.mark.vcan,
    pytest.mark.skipif(shutil.which("cansend") is None, reason="can-utils not installed (apt-get install can-utils)"),
]
WINDUP = str(SCENARIOS / "windup.toml")
ODRIVE_DBC = {
    "odrive-0.5": ROOT / "dbc" / "odrive-cansimple-0.5.dbc",
    "odrive-0.6": ROOT / "dbc" / "odrive-cansimple-0.6.dbc",
}
MIT_DBC = ROOT / "dbc" / "mit-ak80-9.dbc"
ENTER, EXIT = "FFFFFFFFFFFFFFFC", "FFFFFFFFFFFFFFFD"
DT = 0.01  # scenarios/windup.toml: 100 Hz
STEP = 100000  # counts per m


def _cansend(channel: str, spec: str) -> None:
    subprocess.run(["cansend", channel, spec], check=True, timeout=10)


def _send(channel: str, frame_id: int, data: bytes) -> None:
    _cansend(channel, f"{frame_id:03X}#{data.hex().upper()}")


def _plant(profile: str, channel: str, tmp_path: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "plant",
            WINDUP,
            "--variant",
            "Tt=1",
            "--profile",
            profile,
            "--mode",
            "lockstep",
            "--bus",
            f"socketcan:{channel}",
            "--out",
            str(tmp_path),
            "--rerun",
            "off",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )


def _end(plant: subprocess.Popen) -> None:
    if plant.poll() is None:
        plant.send_signal(signal.SIGTERM)
        plant.wait(timeout=10)


@pytest.mark.parametrize("profile", ["odrive-0.5", "odrive-0.6"])
def test_cansend_frames_from_the_dbc_move_the_emulated_odrive(
    tmp_path: Path, vcan_channel: str, socketcan_bus, recv_until, profile: str
) -> None:
    db = cantools.database.load_file(str(ODRIVE_DBC[profile]))
    msg = db.get_message_by_name
    listener = socketcan_bus()
    plant = _plant(profile, vcan_channel, tmp_path)
    try:
        hb = recv_until(listener, lambda m: m.arbitration_id == 0x001, 60)  # node 0: id = cmd
        assert msg("Heartbeat").decode(hb.data, decode_choices=False)["Axis_State"] == 1  # IDLE
        _send(vcan_channel, 0x00B, msg("Set_Controller_Mode").encode({"Control_Mode": 1, "Input_Mode": 1}))
        torque = msg("Set_Input_Torque").encode({"Input_Torque": 0.05})
        _send(vcan_channel, 0x00E, torque)
        _send(vcan_channel, 0x007, msg("Set_Axis_State").encode({"Axis_Requested_State": 8}))
        recv_until(
            listener,
            lambda m: (
                m.arbitration_id == 0x001 and msg("Heartbeat").decode(m.data, decode_choices=False)["Axis_State"] == 8
            ),
            30,
        )
        turns = []
        for _ in range(40):
            _send(vcan_channel, 0x00E, torque)  # also feeds the watchdog
            _cansend(vcan_channel, "009#R8")  # the poll: opens the next period
            est = recv_until(listener, lambda m: m.arbitration_id == 0x009 and not m.is_remote_frame)
            turns.append(msg("Get_Encoder_Estimates").decode(est.data)["Pos_Estimate"])
        feedback = "Get_Torques" if profile == "odrive-0.6" else "Get_Iq"
        _cansend(vcan_channel, f"{db.get_message_by_name(feedback).frame_id:03X}#R8")
        reply = recv_until(listener, lambda m: m.arbitration_id == msg(feedback).frame_id and not m.is_remote_frame)
        values = msg(feedback).decode(reply.data)
        applied = values["Torque_Target"] if profile == "odrive-0.6" else values["Iq_Setpoint"] * 0.04
        assert applied == pytest.approx(0.05, rel=1e-5)  # below the 0.1 limit: applied as sent
        x = np.asarray(turns) * 2 * math.pi  # rad (units_per_turn) = m of the scenario
        assert np.all(np.diff(x) >= 0) and x[-1] > x[10] > 0
        assert x[-1] == pytest.approx(0.5 * 0.05 * (39 * DT) ** 2, rel=0.1)
        _send(vcan_channel, 0x007, msg("Set_Axis_State").encode({"Axis_Requested_State": 1}))  # IDLE: the end
        assert plant.wait(timeout=30) == 0
    finally:
        _end(plant)


def test_cansend_frames_from_the_dbc_move_the_emulated_mit_motor(
    tmp_path: Path, vcan_channel: str, socketcan_bus, recv_until
) -> None:
    db = cantools.database.load_file(str(MIT_DBC))
    command, reply = db.get_message_by_name("Command"), db.get_message_by_name("Reply")
    listener = socketcan_bus(can_filters=[{"can_id": 0x000, "can_mask": 0x7FF, "extended": False}])
    plant = _plant("mit", vcan_channel, tmp_path)
    try:
        deadline = time.monotonic() + 60
        while True:  # the motor answers every frame: probe with exit-motor-mode until it is there
            _cansend(vcan_channel, f"001#{EXIT}")
            if listener.recv(timeout=1.0) is not None:
                break
            assert time.monotonic() < deadline, "the emulated motor never answered"
        while listener.recv(timeout=0.3) is not None:  # late answers to earlier probes
            pass
        _cansend(vcan_channel, f"001#{ENTER}")
        listener.recv(timeout=10)
        cmd = command.encode({"P_des": 0.0, "V_des": 0.0, "Kp": 0.0, "Kd": 0.0, "T_ff": 0.1})
        position = []
        for _ in range(80):
            _send(vcan_channel, 0x001, cmd)
            assert listener.recv(timeout=10) is not None  # every frame is answered
            _cansend(vcan_channel, f"001#{ENTER}")  # in motor mode: the poll that opens a period
            r = reply.decode(listener.recv(timeout=10).data)
            assert r["Motor_ID"] == 1
            position.append(r["Position"])
        x = np.asarray(position)
        assert x[-1] > x[20] > x[0] - 1e-3
        # 0.1 Nm (the drive's limit; T_ff from the DBC is 0.1011) on a unit inertia from period 0
        assert x[-1] - x[0] == pytest.approx(0.5 * 0.1 * (79 * DT) ** 2, rel=0.1)
        assert r["Torque"] == pytest.approx(0.1, abs=36 / 4095)  # 12 bits over +-18 Nm
        _cansend(vcan_channel, f"001#{EXIT}")  # the end
        assert plant.wait(timeout=30) == 0
    finally:
        _end(plant)


def _candump_run(tmp_path: Path, channel: str, profile: str) -> list[tuple[int, bytes | None]]:
    """(id, data or None for an RTR) of every frame candump saw during a rig run of ``profile``."""
    dumped = tmp_path / "candump.log"
    with dumped.open("w") as sink:  # a file, not a pipe: a full pipe would stall candump and drop frames
        dump = subprocess.Popen(["candump", "-L", channel], stdout=sink)
        try:
            time.sleep(0.5)
            hil(
                "run",
                WINDUP,
                "--variant",
                "Tt=1",
                "--duration",
                "2",
                "--rerun",
                "off",
                "--profile",
                profile,
                "--bus",
                f"socketcan:{channel}",
                "--out",
                str(tmp_path / "run"),
            )
            time.sleep(0.5)
        finally:
            dump.send_signal(signal.SIGINT)
            dump.wait(timeout=10)
    lines = [line.split()[2] for line in dumped.read_text().splitlines() if line.strip()]
    frames = []
    for text in lines:
        fid, data = text.split("#")
        frames.append((int(fid, 16), None if data.startswith("R") else bytes.fromhex(data)))
    # the rig's own bus log holds the same frames (python-can writes an RTR without its length digit)
    logged = [line.split()[2] for line in (tmp_path / "run" / "bus.log").read_text().splitlines()]
    assert [re.sub(r"#R\d$", "#R", t) for t in lines] == logged
    return frames


@pytest.mark.parametrize("profile", ["odrive-0.5", "odrive-0.6"])
def test_candump_of_an_odrive_run_decodes_with_the_dbc(tmp_path: Path, vcan_channel: str, profile: str) -> None:
    db = cantools.database.load_file(str(ODRIVE_DBC[profile]))
    frames = _candump_run(tmp_path, vcan_channel, profile)
    counts: dict[str, int] = {}
    torques = []
    for fid, data in frames:
        msg = db.get_message_by_frame_id(fid & 0x1F)  # node 0
        if data is None:
            continue  # the polls (RTR)
        decoded = msg.decode(data)
        counts[msg.name] = counts.get(msg.name, 0) + 1
        if msg.name == "Set_Input_Torque":
            torques.append(decoded["Input_Torque"])
    cycles = 200
    assert counts["Get_Encoder_Estimates"] == cycles + 1  # plus the final period's
    assert counts["Heartbeat"] >= 1 and counts["Set_Axis_State"] == 2  # closed loop, then IDLE
    ctrl = load_trace(tmp_path / "run" / "Tt=1" / "controller.npz")
    # start-up zero, one per period, the stop's zero; f32 on the wire
    assert torques[0] == 0.0 and torques[-1] == 0.0 and len(torques) == cycles + 2
    np.testing.assert_array_equal(np.float32(torques[1:-1]), np.float32(ctrl["command"]))


def test_candump_of_a_mit_run_decodes_with_the_dbc(tmp_path: Path, vcan_channel: str) -> None:
    db = cantools.database.load_file(str(MIT_DBC))
    frames = _candump_run(tmp_path, vcan_channel, "mit")
    commands, replies = [], 0
    for fid, data in frames:
        assert data is not None
        if fid == 0x001 and data.hex().upper() in (ENTER, EXIT):
            continue
        msg = db.get_message_by_frame_id(fid)
        decoded = msg.decode(data)
        if msg.name == "Command":
            assert decoded["Kp"] == decoded["Kd"] == 0.0  # torque only
            commands.append(decoded["T_ff"])
        else:
            replies += 1
    cycles = 200
    ctrl = load_trace(tmp_path / "run" / "Tt=1" / "controller.npz")
    assert len(commands) == cycles + 1  # plus the stop's zero
    np.testing.assert_allclose(commands[:cycles], ctrl["command"], atol=36 / 4095)  # 12 bits over +-18 Nm
    assert replies >= 2 * cycles  # every frame to the motor is answered
