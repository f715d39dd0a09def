"""``hil monitor`` as a user runs it: it decodes a live drive and sends nothing (frames counted on the bus)."""

from __future__ import annotations

import os
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from hil.bus.unixcan import UnixCanBus
from hil.wire.profile import Frame, ProfileSettings, get_profile
from tests.profile_harness import Exchange, StubPlant, StubStage

pytestmark = pytest.mark.bus
ROOT = Path(__file__).resolve().parents[2]


def drive_traffic(profile: str, node: int | None) -> list[Frame]:
    """The frames of a short run of both sides, in the order they were sent."""
    prof = get_profile(profile)
    s = ProfileSettings(mode="offline", node=node)
    ex = Exchange(prof.make_drive(s), prof.make_master(s), StubPlant(StubStage(1.0, 0.05)))
    ex.run(40, lambda fb: 0.4)
    ex.stop()
    ex.tick(0.2)  # the heartbeat after the stop
    return [f for _, f in ex.wire]


def _msg(f: Frame) -> can.Message:
    return can.Message(
        arbitration_id=f.arbitration_id,
        data=f.data,
        is_extended_id=f.is_extended_id,
        is_remote_frame=f.is_remote_frame,
        dlc=f.dlc if f.is_remote_frame else None,
    )


@pytest.mark.parametrize(
    ("profile", "node", "expect"),
    [
        ("odrive-0.6", 3, "state IDLE -> CLOSED_LOOP_CONTROL  (Heartbeat)"),
        ("odrive-0.5", 0, "state CLOSED_LOOP_CONTROL -> IDLE  (Heartbeat)"),
        ("mit", None, "torque 0.4"),
    ],
)
def test_monitor_decodes_a_live_drive_and_sends_zero_frames(
    tmp_path: Path, profile: str, node: int | None, expect: str
) -> None:
    channel = f"mon{os.getpid()}{profile.replace('.', '')}"
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "CANHIL_UNIXCAN_DIR": str(tmp_path)}
    observer = UnixCanBus(channel, socket_dir=str(tmp_path))
    seen: list[tuple[int, bytes, bool]] = []
    stop = threading.Event()

    def watch() -> None:  # the observer reads all along, so nothing is dropped for it
        while not stop.is_set():
            if (m := observer.recv(0.05)) is not None:
                seen.append((m.arbitration_id, bytes(m.data), m.is_remote_frame))

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    sender = UnixCanBus(channel, socket_dir=str(tmp_path))
    args = [
        sys.executable,
        "-m",
        "hil.cli",
        "monitor",
        "--profile",
        profile,
        "--bus",
        f"unixcan:{channel}",
        "--duration",
        "4",
        "--interval",
        "0.5",
    ]
    if node is not None:
        args += ["--node", str(node)]
    mon = subprocess.Popen(args, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = mon.stdout.readline()  # printed once the bus is open
        assert first.startswith("monitor: profile"), first + mon.stderr.read()
        frames = drive_traffic(profile, node)
        for f in frames:
            sender.send(_msg(f))
            time.sleep(0.002)
        out, err = mon.communicate(timeout=30)
    finally:
        if mon.poll() is None:
            mon.kill()
        time.sleep(0.3)
        stop.set()
        watcher.join(5)
    observer.shutdown()
    sender.shutdown()
    assert mon.returncode == 0, err
    # everything on the bus came from our sender, in order: the monitor added nothing
    assert seen == [(f.arbitration_id, f.data, f.is_remote_frame) for f in frames]
    assert "sent: 0" in out
    assert expect in out, out
    from_drive = sum(1 for f in frames if get_profile(profile).make_master(ProfileSettings(node=node)).accepts(f))
    assert f"frames from the drive: {from_drive} " in out, out
