"""unixcan between real OS processes: ping-pong, a killed member, and python-can's own CLI tools."""

from __future__ import annotations

import os
import queue
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator

import can
import pytest

from hil.bus import unixcan
from hil.bus.unixcan import UnixCanBus

pytestmark = pytest.mark.bus

# Echo server: answers ping k (id 0x100) with pong (id 0x200) carrying k and 2k; checks the order.
ECHO = r"""
import sys, can
from hil.bus.unixcan import UnixCanBus
n, channel = int(sys.argv[1]), sys.argv[2]
bus = UnixCanBus(channel)
print("ready", flush=True)
for k in range(n):
    m = bus.recv(5.0)
    if m is None:
        sys.exit(f"echo: timeout waiting for ping {k}")
    got = int.from_bytes(m.data[:4], "little")
    if m.arbitration_id != 0x100 or got != k:
        sys.exit(f"echo: expected ping {k}, got id {m.arbitration_id:#x} counter {got}")
    bus.send(can.Message(arbitration_id=0x200, is_extended_id=False,
                         data=k.to_bytes(4, "little") + (2 * k).to_bytes(4, "little")))
print(f"done {k + 1} dropped={bus.stats.dropped_full} lost={bus.stats.rx_lost}", flush=True)
bus.shutdown()
"""

# Floods 5000 numbered frames as fast as it can; the parent must see all of them, in order.
FLOOD = r"""
import sys, can
from hil.bus.unixcan import UnixCanBus
bus = UnixCanBus("rig", peer_timeout=0.5)  # a flood that asks to wait for its reader rather than drop
print("ready", flush=True)
sys.stdin.readline()  # go
for k in range(5000):
    bus.send(can.Message(arbitration_id=0x300, is_extended_id=False, data=k.to_bytes(4, "little")))
print(f"dropped={bus.stats.dropped_full}", flush=True)
bus.shutdown()
"""

SLEEPER = r"""
import time
from hil.bus.unixcan import UnixCanBus
bus = UnixCanBus("rig")
print("ready", flush=True)
time.sleep(60)
"""


@pytest.fixture
def env(monkeypatch: pytest.MonkeyPatch) -> Iterator[dict[str, str]]:
    path = tempfile.mkdtemp(prefix="cu")  # short: AF_UNIX paths are limited to 108 bytes
    monkeypatch.setenv(unixcan.ENV_DIR, path)
    yield dict(os.environ)
    shutil.rmtree(path, ignore_errors=True)


def spawn(env: dict[str, str], *args: str) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, *args], env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def wait_for_members(bus: UnixCanBus, n: int, proc: subprocess.Popen[str], limit: float = 10.0) -> None:
    end = time.monotonic() + limit
    while len(bus.peers) < n:
        if proc.poll() is not None:
            pytest.fail(f"child exited early: {proc.communicate()}")
        if time.monotonic() > end:
            pytest.fail("child never joined the bus")
        time.sleep(0.02)


def test_ping_pong_1000_frames_between_processes(env: dict[str, str]) -> None:
    n = 1000
    with UnixCanBus("rig") as bus:
        child = spawn(env, "-c", ECHO, str(n), "rig")
        try:
            assert child.stdout is not None
            assert child.stdout.readline().strip() == "ready", child.communicate()
            for k in range(n):
                ping = can.Message(arbitration_id=0x100, is_extended_id=False, data=k.to_bytes(4, "little"))
                bus.send(ping)
                pong = bus.recv(5.0)
                assert pong is not None, f"no pong for ping {k}"
                assert pong.arbitration_id == 0x200
                assert int.from_bytes(pong.data[:4], "little") == k
                assert int.from_bytes(pong.data[4:], "little") == 2 * k
            out, err = child.communicate(timeout=10)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
        assert child.returncode == 0, err
        assert out.strip().endswith(f"done {n} dropped=0 lost=0")
        assert bus.stats.dropped_full == 0 and bus.stats.rx_lost == 0
        assert bus.stats.received == n


def test_flood_from_another_process_arrives_complete_and_in_order(env: dict[str, str]) -> None:
    with UnixCanBus("rig") as bus:
        child = subprocess.Popen(
            [sys.executable, "-c", FLOOD],
            env=env,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        try:
            assert child.stdout is not None and child.stdin is not None
            assert child.stdout.readline().strip() == "ready", child.communicate()
            child.stdin.write("go\n")
            child.stdin.flush()
            got = []
            while len(got) < 5000 and (m := bus.recv(5.0)) is not None:
                got.append(int.from_bytes(m.data, "little"))
            out, err = child.communicate(timeout=10)
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
    assert got == list(range(5000)), err
    assert out.strip() == "dropped=0" and bus.stats.rx_lost == 0


def test_forked_child_closing_its_copy_keeps_the_parent_on_the_bus(env: dict[str, str]) -> None:
    with UnixCanBus("rig") as bus, UnixCanBus("rig") as other:
        pid = os.fork()
        if pid == 0:  # child: drop the inherited bus the way garbage collection would, then leave
            bus.shutdown()
            os._exit(0)
        os.waitpid(pid, 0)
        assert os.path.exists(bus.path)
        other.send(can.Message(arbitration_id=9))
        rx = bus.recv(1.0)
        assert rx is not None and rx.arbitration_id == 9


def test_member_killed_with_sigkill_is_cleaned_up(env: dict[str, str]) -> None:
    with UnixCanBus("rig") as bus:
        child = spawn(env, "-c", SLEEPER)
        try:
            assert child.stdout is not None and child.stdout.readline().strip() == "ready"
            (path,) = bus.peers
            os.kill(child.pid, signal.SIGKILL)
            child.wait()
        finally:
            if child.poll() is None:
                child.kill()
                child.wait()
        assert os.path.exists(path)  # a killed process cannot clean up after itself
        bus.send(can.Message(arbitration_id=1))  # ECONNREFUSED -> unlinked, send still succeeds
        assert not os.path.exists(path)
        assert bus.peers == [] and bus.stats.stale_removed == 1


def test_python_can_logger_prints_unixcan_traffic(env: dict[str, str]) -> None:
    sent = [can.Message(arbitration_id=0x100 + i, is_extended_id=False, data=bytes([i] * (i % 9))) for i in range(20)]
    lines: queue.Queue[str] = queue.Queue()
    with UnixCanBus("rig") as bus:
        logger = spawn({**env, "PYTHONUNBUFFERED": "1"}, "-m", "can.logger", "-i", "unixcan", "-c", "rig")
        try:
            assert logger.stdout is not None
            threading.Thread(target=lambda: [lines.put(x) for x in logger.stdout], daemon=True).start()
            wait_for_members(bus, 1, logger)
            for m in sent:
                bus.send(m)
            printed = []
            while len(printed) < len(sent):
                line = lines.get(timeout=10)  # the logger prints one line per frame it received
                if "ID:" in line:
                    printed.append(line)
        finally:
            logger.send_signal(signal.SIGINT)
            try:
                logger.wait(10)
            except subprocess.TimeoutExpired:
                logger.kill()
                logger.wait()
    for m, line in zip(sent, printed, strict=True):
        pattern = rf"ID:\s+0*{m.arbitration_id:x}\s+S Rx\s+DL:\s+{m.dlc}\s+{m.data.hex(' ')}\s"
        assert re.search(pattern, line), (pattern, line)


def test_python_can_player_replays_onto_unixcan(env: dict[str, str]) -> None:
    out_dir = tempfile.mkdtemp(prefix="cp")
    log_file = os.path.join(out_dir, "replay.log")
    frames = [
        can.Message(
            timestamp=1000.0 + i * 1e-3,
            arbitration_id=0x18FF0000 + i,
            is_extended_id=True,
            data=i.to_bytes(2, "little"),
            channel="rig",
        )
        for i in range(20)
    ]
    try:
        with can.Logger(log_file) as writer:
            for m in frames:
                writer(m)
        with UnixCanBus("rig") as bus:
            args = ["-m", "can.player", "-i", "unixcan", "-c", "rig", "--ignore-timestamps", log_file]
            player = spawn(env, *args)
            try:
                got = [bus.recv(10.0) for _ in frames]
                _, err = player.communicate(timeout=10)
            finally:
                if player.poll() is None:
                    player.kill()
                    player.wait()
        assert player.returncode == 0, err
        assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got if m] == [
            (m.arbitration_id, True, bytes(m.data)) for m in frames
        ]
    finally:
        shutil.rmtree(out_dir, ignore_errors=True)
