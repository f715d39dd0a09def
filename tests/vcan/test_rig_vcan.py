"""The rig over real SocketCAN: both processes on vcan0, and can-utils talking to the emulated drive.

Inside the user-mode Linux guest the clock is slow: the realtime test checks function (frames
flow, the run completes, the drive ends safe), never speed.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import cantools
import numpy as np
import pytest

from hil.log.bus_order import check_bus_log
from hil.log.trace import load_trace
from hil.process.runtime import read_json
from hil.wire.profiles.canhil import CanhilCodec
from tests.rigutil import ROOT, SCENARIOS, assert_same_traces, hil

pytestmark = pytest.mark.vcan
WINDUP = str(SCENARIOS / "windup.toml")
DBC = ROOT / "dbc" / "canhil.dbc"


def test_lockstep_on_vcan_equals_offline(tmp_path: Path, vcan_channel: str) -> None:
    common = ["run", WINDUP, "--variant", "Tt=1", "--duration", "4", "--rerun", "off"]
    hil(*common, "--mode", "offline", "--out", str(tmp_path / "off"))
    hil(*common, "--mode", "lockstep", "--bus", f"socketcan:{vcan_channel}", "--out", str(tmp_path / "bus"))
    assert_same_traces(tmp_path / "off", tmp_path / "bus", "Tt=1", "offline and lockstep over SocketCAN")
    summary = read_json(tmp_path / "bus" / "summary.json")
    assert summary["bus"] == f"socketcan:{vcan_channel}" and summary["ok"]
    # SocketCAN stamps frames in the kernel as they pass the one vcan queue: the log is in bus order
    order = check_bus_log(tmp_path / "bus" / "bus.log")
    (v,) = summary["variants"]
    assert order.syncs == 401 and order.sync_repeats == v["controller"]["periods_reopened"], order.summary()
    assert order.in_order and order.sync_gaps == 0, order.summary()


def test_realtime_on_vcan_runs_and_ends_safe(tmp_path: Path, vcan_channel: str) -> None:
    """Function, not speed: in the guest (slow clock, one CPU) answers may miss their periods and
    the commands may even stop for longer than the watchdog allows. Then the run reports it, and
    the drive must have dropped to zero torque; either way frames flowed and the end is safe."""
    res = hil(
        "run",
        WINDUP,
        "--variant",
        "Tt=1",
        "--duration",
        "3",
        "--mode",
        "realtime",
        "--bus",
        f"socketcan:{vcan_channel}",
        "--out",
        str(tmp_path),
        check=False,
    )
    summary = read_json(tmp_path / "summary.json")
    (v,) = summary["variants"]
    ctrl, plant = v["controller"], v["plant"]
    assert ctrl["cycles_done"] == ctrl["cycles_planned"] == 300
    assert plant["syncs_answered"] > 0 and summary["bus_log"]["frames"] >= plant["syncs_answered"]
    assert plant["syncs_answered"] >= ctrl["cycles_planned"] - ctrl["overruns"]
    assert plant["final_state"] in ("DISABLED", "FAULT")
    if plant["watchdog_trips"]:
        assert res.returncode == 1 and any("watchdog" in p for p in v["problems"])
        trace = load_trace(tmp_path / "Tt=1" / "plant.npz")
        fault = np.nonzero(trace["fault_watchdog"] == 1.0)[0]
        assert np.all(trace["applied"][fault[0] :][np.isfinite(trace["applied"][fault[0] :])] == 0.0)
    else:
        assert res.returncode == 0 and v["ok"], v["problems"]


def _cansend(channel: str, frame_id: int, data: bytes) -> None:
    subprocess.run(["cansend", channel, f"{frame_id:03X}#{data.hex().upper()}"], check=True, timeout=10)


def test_cansend_frames_move_the_emulated_drive(tmp_path: Path, vcan_channel: str, socketcan_bus, recv_until) -> None:
    """can-utils as the controller: frames encoded from our DBC, sent with cansend."""
    proto = CanhilCodec()
    listener = socketcan_bus()
    plant = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "plant",
            WINDUP,
            "--variant",
            "Tt=1",
            "--mode",
            "lockstep",
            "--bus",
            f"socketcan:{vcan_channel}",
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
    try:
        recv_until(listener, lambda m: m.arbitration_id == proto.drive_hb.frame_id, 60)
        positions = []
        for k in range(40):
            _cansend(vcan_channel, proto.cmd.frame_id, proto.encode_cmd(0.05, k, True))
            _cansend(vcan_channel, proto.sync.frame_id, proto.encode_sync(k))
            fb = recv_until(listener, lambda m: m.arbitration_id == proto.fb.frame_id)
            st = recv_until(listener, lambda m: m.arbitration_id == proto.status.frame_id)
            positions.append(proto.decode(fb.arbitration_id, fb.data).position_cnt)
            status = proto.decode(st.arbitration_id, st.data)
        assert status.applied_torque == pytest.approx(0.05)  # within the 0.1 limit: applied as sent
        # x = a t^2 / 2 with a = 0.05 / m: the mass accelerates, monotonically
        assert positions[-1] > positions[10] > positions[1] >= 0
        t = 39 * 0.01
        counts = 100000
        assert positions[-1] == pytest.approx(0.5 * 0.05 * t * t * counts, rel=0.1)
        _cansend(vcan_channel, proto.ctrl_hb.frame_id, proto.encode_heartbeat("controller", 3, 0))
        assert plant.wait(timeout=30) == 0
    finally:
        if plant.poll() is None:
            plant.send_signal(signal.SIGTERM)
            plant.wait(timeout=10)


def test_candump_of_a_rig_run_decodes_with_the_dbc(tmp_path: Path, vcan_channel: str) -> None:
    dump = subprocess.Popen(["candump", "-L", vcan_channel], stdout=subprocess.PIPE, text=True)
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
            "--bus",
            f"socketcan:{vcan_channel}",
            "--out",
            str(tmp_path),
        )
        time.sleep(0.5)
    finally:
        dump.send_signal(signal.SIGINT)
        out, _ = dump.communicate(timeout=10)
    db = cantools.database.load_file(str(DBC))
    counts: dict[str, int] = {}
    torques = []
    for line in out.splitlines():
        _, _, frame = line.split()
        fid, data = frame.split("#")
        msg = db.get_message_by_frame_id(int(fid, 16))
        decoded = msg.decode(bytes.fromhex(data))
        counts[msg.name] = counts.get(msg.name, 0) + 1
        if msg.name == "TorqueCmd":
            torques.append(decoded["Torque_Cmd"])
    cycles = 200
    assert counts["Sync"] == cycles + 1  # plus the final SYNC that closes the last period
    assert counts["EncoderFb"] == counts["DriveStatus"] == cycles + 1
    assert counts["TorqueCmd"] == cycles + 1  # plus Enable = 0 at the end
    ctrl = load_trace(tmp_path / "Tt=1" / "controller.npz")
    np.testing.assert_allclose(torques[:cycles], ctrl["command"], atol=1e-6)  # DBC resolution
    # the rig's own bus log holds the same frames as candump saw
    logged = [line.split()[2] for line in (tmp_path / "bus.log").read_text().splitlines()]
    dumped = [line.split()[2] for line in out.splitlines()]
    assert logged == dumped
