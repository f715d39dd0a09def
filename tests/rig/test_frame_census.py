"""Frames addressed to nobody are counted by kind, and rejections cost bounded memory.

Issue 15, item 8: the drive's error list grew ~100 B per rejected frame and was never freed; unknown-id,
RTR, extended, error and FD frames were dropped without being counted.
"""

from __future__ import annotations

import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import can
import pytest

from hil.bus.spec import open_bus
from hil.process.runtime import read_json
from hil.scenario import load_scenarios
from hil.wire.census import FrameCensus, kind_of
from hil.wire.profile import Frame, ProfileSettings
from hil.wire.profiles.canhil import CanhilCodec, CanhilDrive
from plant_emulator.node import LockstepPlant, PlantNode
from tests.rigutil import ROOT, SCENARIOS

WINDUP = SCENARIOS / "windup.toml"


def test_a_flood_of_rejected_commands_costs_bounded_memory() -> None:
    scn = load_scenarios(WINDUP, ["Tt=1"])[0]
    node = PlantNode(scn)
    plant = LockstepPlant(node)
    side = CanhilDrive(ProfileSettings(period=scn.dt, counts_per_unit=scn.drive.encoder_counts_per_unit))
    cmd_id = side.codec.cmd.frame_id
    for i in range(2000):  # warm up: caches, the kept messages at their bound
        side.on_frame(Frame(cmd_id, bytes([i & 0xFF]) * 7), plant, 0.0)
    tracemalloc.start()
    before = tracemalloc.get_traced_memory()[0]
    n = 50_000
    for i in range(n):
        side.on_frame(Frame(cmd_id, bytes([i & 0xFF]) * (i % 8)), plant, 0.0)  # every length but the right one
    grown = tracemalloc.get_traced_memory()[0] - before
    tracemalloc.stop()
    assert node.drive.rejected_frames == n + 2000
    assert len(node.errors) == n + 2000  # every rejection is counted...
    assert grown < 200_000, f"{grown} B for {n} rejected frames"  # ...but not kept (~100 B each before)
    assert sum(node.errors.by_reason.values()) == n + 2000
    assert "frame of 7 bytes" in node.errors[-1]


@pytest.mark.parametrize(
    ("msg", "kind"),
    [
        (can.Message(arbitration_id=0x7F0, data=b"\x00", is_extended_id=False), "unknown_id"),
        (can.Message(arbitration_id=0x201, is_remote_frame=True, dlc=8, is_extended_id=False), "remote"),
        (can.Message(arbitration_id=0x201, is_extended_id=True, data=bytes(8)), "extended"),
        (can.Message(arbitration_id=0x201, is_fd=True, data=bytes(64), is_extended_id=False), "fd"),
        (can.Message(arbitration_id=0x201, is_error_frame=True, is_extended_id=False), "error"),
        (can.Message(arbitration_id=0x201, data=bytes(8), is_extended_id=False), None),
    ],
)
def test_kind_of_a_frame(msg: can.Message, kind: str | None) -> None:
    assert kind_of(msg, {0x201}) == kind


def test_census_remembers_a_bounded_number_of_ids_but_counts_all() -> None:
    census = FrameCensus({1})
    for i in range(2, 10_002):  # extended ids by python-can's default: counted as such
        assert census.ignore(can.Message(arbitration_id=i, data=b""))
    assert census.counts["extended"] == 10_000
    for i in range(2, 2002):
        census.ignore(can.Message(arbitration_id=i, data=b"", is_extended_id=False))
    assert census.counts["unknown_id"] == 2000 and census.total == 12_000
    assert len(census.unknown_ids) == FrameCensus.MAX_IDS


@pytest.mark.bus
def test_a_running_drive_counts_frames_addressed_to_nobody_by_kind(tmp_path: Path, private_bus: str) -> None:
    proto = CanhilCodec()
    plant = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "plant",
            str(WINDUP),
            "--variant",
            "Tt=1",
            "--mode",
            "lockstep",
            "--bus",
            private_bus,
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
    bus = open_bus(private_bus + ",fd=True")
    cmd = proto.cmd.frame_id
    try:
        end = time.monotonic() + 30
        while time.monotonic() < end:  # the drive's heartbeat says it is listening
            msg = bus.recv(timeout=0.5)
            if msg is not None and msg.arbitration_id == proto.drive_hb.frame_id:
                break
        else:
            raise AssertionError("no drive heartbeat")
        sent = {"unknown_id": 3, "remote": 2, "extended": 4, "error": 1}
        for i in range(3):
            bus.send(can.Message(arbitration_id=0x7E0 + i, data=b"\x01", is_extended_id=False))
        for _ in range(2):
            bus.send(can.Message(arbitration_id=cmd, is_remote_frame=True, dlc=8, is_extended_id=False))
        for _ in range(4):  # a command's payload under an extended id is not a command
            bus.send(can.Message(arbitration_id=cmd, is_extended_id=True, data=proto.encode_cmd(0.05, 1, True)))
        bus.send(can.Message(arbitration_id=cmd, is_error_frame=True, is_extended_id=False))
        bus.send(can.Message(arbitration_id=cmd, is_fd=True, data=bytes(16), is_extended_id=False))
        bus.send(can.Message(arbitration_id=proto.sync.frame_id, data=proto.encode_sync(0), is_extended_id=False))
        got = 0
        while got < 2:
            msg = bus.recv(timeout=5)
            assert msg is not None, "drive did not answer"
            got += msg.arbitration_id in (proto.fb.frame_id, proto.status.frame_id)
        bus.send(
            can.Message(
                arbitration_id=proto.ctrl_hb.frame_id,
                is_extended_id=False,
                data=proto.encode_heartbeat("controller", 3, 0),
            )
        )  # Done
        assert plant.wait(timeout=30) == 0
    finally:
        bus.shutdown()
        if plant.poll() is None:
            plant.kill()
    result = read_json(tmp_path / "plant.json")
    ignored = result["ignored_frames"]
    for kind, n in sent.items():
        assert ignored[kind] == n, (kind, ignored)
    assert ignored["unknown_id"] == 3 and set(ignored["unknown_ids"]) == {"0x7E0", "0x7E1", "0x7E2"}
    assert result["bus_counters"]["rx_ignored"] == 1  # the FD frame: a classical bus never delivers it
    assert result["rejected_frames"] == 0  # none of them was taken for a bad command


@pytest.mark.bus
def test_a_plant_stopped_by_sigterm_sends_a_final_heartbeat(tmp_path: Path, private_bus: str) -> None:
    """Issue 15, item 10: a plant stopped by SIGTERM used to leave without a word."""
    import signal

    proto = CanhilCodec()
    plant = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "plant",
            str(WINDUP),
            "--variant",
            "Tt=1",
            "--mode",
            "lockstep",
            "--bus",
            private_bus,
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
    bus = open_bus(private_bus)
    hb_id = proto.drive_hb.frame_id
    try:
        end = time.monotonic() + 30
        while time.monotonic() < end:
            msg = bus.recv(timeout=0.5)
            if msg is not None and msg.arbitration_id == hb_id:
                break
        else:
            raise AssertionError("no drive heartbeat")
        plant.send_signal(signal.SIGTERM)
        states = []
        end = time.monotonic() + 20
        while plant.poll() is None or time.monotonic() < end:
            msg = bus.recv(timeout=0.2)
            if msg is None and plant.poll() is not None:
                break
            if msg is not None and msg.arbitration_id == hb_id:
                states.append(proto.decode(hb_id, msg.data).state)
    finally:
        bus.shutdown()
        if plant.poll() is None:
            plant.kill()
    assert plant.returncode == 130
    assert states and states[-1] == 3, states  # the last word: DONE, the drive left
