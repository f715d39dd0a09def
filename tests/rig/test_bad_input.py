"""Bad input gets a clear error naming the field and the value; the drive never applies it."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from hil.bus.spec import open_bus
from hil.process.runtime import read_json
from hil.wire.e2e import e2e_p01_crc
from hil.wire.profiles.canhil import CanhilCodec
from tests.rigutil import ROOT, SCENARIOS, hil

WINDUP = SCENARIOS / "windup.toml"


def _scenario(tmp_path: Path, old: str, new: str) -> Path:
    text = WINDUP.read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    path.write_text(text.replace(old, new, 1))
    return path


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("torque_limit = 0.1", "torque_limit = 0.1\ntorqe_limit = 1", "unknown key(s): drive.torqe_limit"),
        ("torque_limit = 0.1", "torque_limit = -0.1", "drive.torque_limit: must be > 0, got -0.1"),
        ("K = 0.75", 'K = "fast"', "controller.K: expected a number, got 'fast'"),
        ("rate_hz = 100", "rate_hz = nan", "scenario.rate_hz: expected a finite number, got nan"),
        ('friction = { model = "none" }', 'friction = { model = "lugree" }', "plant.friction.model"),
        ('name = "Tt=2"', 'name = "Tt=1"', "duplicate variant name 'Tt=1'"),
        (
            'inertia = 1.0\nfriction = { model = "none" }',
            'inertia = 0.01\nfriction = { model = "lugre" }',
            "plant.friction (lugre): physics step h = 0.001 s is too large for inertia 0.01",
        ),
        ("watchdog_timeout = 0.1", "watchdog_timeout = 0.015", "drive.watchdog_timeout: must be at least two"),
    ],
)
def test_malformed_scenario_is_rejected_naming_key_and_value(tmp_path: Path, old: str, new: str, message: str) -> None:
    res = hil("run", str(_scenario(tmp_path, old, new)), "--mode", "offline", "--out", str(tmp_path / "o"), check=False)
    assert res.returncode == 2
    assert message in res.stderr, res.stderr
    assert "Traceback" not in res.stderr


def test_unknown_variant_lists_the_known_ones(tmp_path: Path) -> None:
    res = hil("run", str(WINDUP), "--variant", "Tt=9", "--mode", "offline", check=False)
    assert res.returncode == 2 and "no variant named 'Tt=9'" in res.stderr and "'Tt=1'" in res.stderr


def test_dbc_missing_a_signal(tmp_path: Path) -> None:
    dbc = (ROOT / "dbc" / "canhil.dbc").read_text()
    broken = tmp_path / "broken.dbc"
    broken.write_text(
        dbc.replace(' SG_ Saturated : 43|1@1+ (1,0) [0|1] "" Controller\n', "").replace(
            'CM_ SG_ 641 Saturated "The drive limited the last command.";\n', ""
        )
    )
    res = hil("run", str(WINDUP), "--mode", "offline", "--dbc", str(broken), "--out", str(tmp_path / "o"), check=False)
    assert res.returncode == 2
    assert "message DriveStatus lacks signal(s) Saturated" in res.stderr, res.stderr


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("nosuch:x", "unknown interface 'nosuch'"),
        ("socketcan:vcan9", "socketcan:vcan9"),
        ("unixcan", "socketcan:vcan0"),  # not a spec: INTERFACE:CHANNEL expected
    ],
)
def test_bus_that_does_not_open(tmp_path: Path, spec: str, message: str) -> None:
    res = hil("run", str(WINDUP), "--variant", "Tt=1", "--bus", spec, "--out", str(tmp_path), check=False, timeout=60)
    assert res.returncode == 2, res.stdout + res.stderr
    assert message in res.stderr and "Traceback" not in res.stderr, res.stderr


@pytest.mark.bus
def test_drive_rejects_bad_frames_and_never_applies_them(tmp_path: Path, private_bus: str) -> None:
    """A real emulator process; the test plays controller with hand-made frames."""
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
    proto = CanhilCodec()
    bus = open_bus(private_bus)
    try:
        end = time.monotonic() + 30
        while time.monotonic() < end:  # the drive's heartbeat says it is listening
            msg = bus.recv(timeout=0.5)
            if msg is not None and msg.arbitration_id == proto.drive_hb.frame_id:
                break
        else:
            raise AssertionError("no drive heartbeat")

        def exchange(cycle: int):
            bus.send(_msg(proto.sync.frame_id, proto.encode_sync(cycle)))
            got = {}
            while len(got) < 2:
                msg = bus.recv(timeout=5)
                assert msg is not None, "drive did not answer"
                if msg.arbitration_id in (proto.fb.frame_id, proto.status.frame_id):
                    got[msg.arbitration_id] = proto.decode(msg.arbitration_id, msg.data)
            return got[proto.status.frame_id]

        good = proto.encode_cmd(0.05, 1, True)
        too_big = bytearray(int(2100 / 1e-6).to_bytes(4, "little", signed=True) + bytes([2, 1, 0, 0]))
        too_big[7] = e2e_p01_crc(proto.cmd.frame_id, too_big, 7)  # intact on the wire: the range check's case
        bus.send(_msg(proto.cmd.frame_id, good[:7]))  # wrong length
        bus.send(_msg(proto.cmd.frame_id, bytes(too_big)))  # out of the DBC range (2100 Nm)
        st0 = exchange(0)
        st1 = exchange(1)
        assert st1.rejected_frames == 2 and st1.applied_torque == 0.0  # nothing bad was applied
        bus.send(_msg(proto.cmd.frame_id, good))
        exchange(2)
        st3 = exchange(3)
        assert st3.applied_torque == pytest.approx(0.05) and st3.cmd_counter == 1
        bus.send(_msg(proto.sync.frame_id, proto.encode_sync(4_000_000_000)))  # a stray SYNC far ahead
        st4 = exchange(4)  # lockstep time did not jump: the next SYNC is still 4
        assert st4.rejected_frames == 3 and st4.sync == 4
        bus.send(_msg(proto.ctrl_hb.frame_id, proto.encode_heartbeat("controller", 3, 0)))  # Done
        assert plant.wait(timeout=30) == 0
        del st0
    finally:
        bus.shutdown()
        if plant.poll() is None:
            plant.kill()
    result = read_json(tmp_path / "plant.json")
    assert result["rejected_frames"] == 3 and result["periods"] == 4
    assert any("SYNC 4000000000 out of sequence (expected 4)" in e for e in result["errors"])
    assert any("TorqueCmd: frame of 7 bytes, the DBC says 8" in e for e in result["errors"])
    assert any("TorqueCmd.Torque_Cmd = 2100" in e and "outside the DBC range" in e for e in result["errors"])


def _msg(frame_id: int, data: bytes):
    import can

    return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)


@pytest.mark.bus
def test_second_controller_on_a_busy_bus_refuses_to_start(tmp_path: Path, private_bus: str) -> None:
    first = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "run",
            str(WINDUP),
            "--variant",
            "Tt=1",
            "--mode",
            "realtime",
            "--duration",
            "30",
            "--bus",
            private_bus,
            "--out",
            str(tmp_path / "first"),
            "--rerun",
            "off",
        ],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    try:
        time.sleep(6)  # the first run is going
        second = hil(
            "controller",
            str(WINDUP),
            "--variant",
            "Tt=1",
            "--bus",
            private_bus,
            "--out",
            str(tmp_path / "second"),
            "--rerun",
            "off",
            check=False,
            timeout=60,
        )
        assert second.returncode == 4
        assert "already running" in second.stderr and "another controller" in second.stderr
        assert first.poll() is None  # and the first run was left alone
    finally:
        first.terminate()
        first.wait(timeout=30)


@pytest.mark.bus
def test_drive_and_controller_in_different_modes_refuse(tmp_path: Path, private_bus: str) -> None:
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
            "realtime",
            "--bus",
            private_bus,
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
        res = hil(
            "controller",
            str(WINDUP),
            "--variant",
            "Tt=1",
            "--mode",
            "lockstep",
            "--bus",
            private_bus,
            "--out",
            str(tmp_path / "ctrl"),
            "--rerun",
            "off",
            check=False,
            timeout=60,
        )
        assert res.returncode == 4
        assert "runs in realtime mode, this controller in lockstep" in res.stderr, res.stderr
    finally:
        plant.terminate()
        plant.wait(timeout=30)
