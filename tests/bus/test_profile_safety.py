"""The controller's safety per profile, as a user runs it: ``hil controller`` against a drive that is
faulted, silenced or killed. The drive here is the profile's emulated drive side, hosted by the test on
the same unixcan bus so that it can be made to misbehave at a chosen period; a killed drive is a real
``hil plant`` process killed with SIGKILL.

What must hold: the controller refuses to start on a drive fault (no enable, no torque); on lost
feedback or a fault while running it exits non-zero with a one-line DriveSilent/DriveFault message,
and the last frames it sends are zero torque, then disable.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import can
import pytest

from hil.bus.unixcan import UnixCanBus
from hil.wire.profile import Frame, ProfileSettings, get_profile
from hil.wire.profiles.mit_wire import EXIT_MOTOR_MODE, MitCommand, pack_command
from hil.wire.profiles.odrive_wire import AxisState, Cmd, OdriveCodec, frame_id
from tests.profile_harness import StubPlant, StubStage

pytestmark = pytest.mark.bus
ROOT = Path(__file__).resolve().parents[2]
WINDUP = ROOT / "scenarios" / "windup.toml"


class HostedDrive(threading.Thread):
    """A profile's emulated drive side on a unixcan bus; ``misbehave(period, plant, drive)`` returns
    "silent" to stop answering, or does something to the plant (trip a fault) and returns None."""

    def __init__(
        self,
        profile: str,
        channel: str,
        socket_dir: str,
        options: dict,
        misbehave: Callable[[int, StubPlant], str | None] | None = None,
    ) -> None:
        super().__init__(daemon=True)
        prof = get_profile(profile)
        self.drive = prof.make_drive(ProfileSettings(mode="lockstep", options=options))
        self.plant = StubPlant(StubStage(1.0, 0.1))
        self.bus = UnixCanBus(channel, socket_dir=socket_dir)
        self.misbehave = misbehave
        self.received: list[Frame] = []  # everything the controller sent
        self.silent = False
        self.halt = threading.Event()

    def send(self, frames) -> None:
        if self.silent:
            return
        for f in frames:
            self.bus.send(
                can.Message(
                    arbitration_id=f.arbitration_id,
                    data=f.data,
                    is_extended_id=False,
                    is_remote_frame=f.is_remote_frame,
                    dlc=f.dlc if f.is_remote_frame else None,
                )
            )

    def run(self) -> None:
        while not self.halt.is_set():
            self.send(self.drive.cyclic(self.plant, time.monotonic()))
            msg = self.bus.recv(0.01)
            if msg is None:
                continue
            f = Frame(
                msg.arbitration_id,
                bytes(msg.data) if not msg.is_remote_frame else b"",
                False,
                msg.is_remote_frame,
                msg.dlc if msg.is_remote_frame else None,
            )
            self.received.append(f)
            if self.misbehave is not None and not self.silent:
                self.silent = self.misbehave(self.plant.period, self.plant) == "silent"
            if self.drive.accepts(f):
                self.send(self.drive.on_frame(f, self.plant, time.monotonic()))

    def close(self) -> None:
        self.halt.set()
        self.join(5)
        self.bus.shutdown()


def scenario(tmp_path: Path, profile_table: str = "") -> Path:
    """windup.toml with a [profile.NAME] table of options appended."""
    path = tmp_path / "windup.toml"
    path.write_text(WINDUP.read_text() + "\n" + profile_table + "\n")
    return path


def controller(profile: str, channel: str, env: dict, scn: Path = WINDUP) -> subprocess.CompletedProcess:
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "controller",
            str(scn),
            "--profile",
            profile,
            "--bus",
            f"unixcan:{channel}",
            "--mode",
            "lockstep",
            "--duration",
            "30",  # long enough (lockstep is fast) for the heartbeat after the fault: ODrive tells errors only there
            "--rerun",
            "off",
            "--startup-timeout",
            "10",
            "--liveness-timeout",
            "1",
        ],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
    )


def _env(tmp_path: Path) -> dict:
    return {**os.environ, "PYTHONUNBUFFERED": "1", "CANHIL_UNIXCAN_DIR": str(tmp_path)}


def _stop_sequence_ok(profile: str, frames: list[Frame]) -> None:
    """The controller's last frames: zero torque, then disable."""
    if profile == "mit":
        zero = pack_command(MitCommand(0, 0, 0, 0, 0), get_profile("mit").make_master(ProfileSettings()).r)
        assert [f.data for f in frames[-2:]] == [zero, EXIT_MOTOR_MODE], frames[-4:]
        return
    codec = OdriveCodec(get_profile(profile).make_master(ProfileSettings()).gen)
    last = [f for f in frames if not f.is_remote_frame][-2:]
    assert [f.arbitration_id for f in last] == [frame_id(0, Cmd.SET_INPUT_TORQUE), frame_id(0, Cmd.SET_AXIS_STATE)]
    assert codec.decode(Cmd.SET_INPUT_TORQUE, last[0].data) == (0.0,)
    assert codec.decode(Cmd.SET_AXIS_STATE, last[1].data) == (AxisState.IDLE,)


def _trip_at(period: int, fault: str) -> Callable[[int, StubPlant], None]:
    def misbehave(k: int, plant: StubPlant) -> None:
        if k == period and plant.stage.fault is None:
            plant.stage.trip(fault)

    return misbehave


def _silent_at(period: int) -> Callable[[int, StubPlant], str | None]:
    return lambda k, plant: "silent" if k >= period else None


@pytest.mark.parametrize("profile", ["odrive-0.5", "odrive-0.6", "mit"])
def test_controller_refuses_to_start_on_a_drive_fault(tmp_path: Path, profile: str) -> None:
    channel = f"sf{os.getpid()}{profile.replace('.', '')}"
    options = {"reply_length": 8} if profile == "mit" else {}
    drive = HostedDrive(profile, channel, str(tmp_path), options)
    drive.plant.stage.trip("over_current" if profile == "mit" else "drv_fault")
    drive.start()
    try:
        scn = scenario(tmp_path, "[profile.mit]\nreply_length = 8" if profile == "mit" else "")
        res = controller(profile, channel, _env(tmp_path), scn)
    finally:
        drive.close()
    assert res.returncode == 4, res.stderr
    line = res.stderr.strip().splitlines()[-1]
    assert line.startswith("hil controller: error: ") and ("refusing to start" in line or "reports error 2" in line)
    if profile == "mit":
        assert not any(len(f.data) == 8 and f.data[:7] != b"\xff" * 7 for f in drive.received)  # no command
    else:
        assert not any(f.arbitration_id & 0x1F in (Cmd.SET_AXIS_STATE, Cmd.SET_INPUT_TORQUE) for f in drive.received)
    assert drive.plant.applied_last == 0.0


@pytest.mark.parametrize("profile", ["odrive-0.5", "odrive-0.6", "mit"])
@pytest.mark.parametrize("how", ["fault", "silent"])
def test_lost_or_faulted_drive_while_running_stops_with_zero_torque_then_disable(
    tmp_path: Path, profile: str, how: str
) -> None:
    options, table = ({"reply_length": 8}, "[profile.mit]\nreply_length = 8") if profile == "mit" else ({}, "")
    misbehave = _silent_at(50) if how == "silent" else _trip_at(50, "over_current" if profile == "mit" else "drv_fault")
    channel = f"sr{os.getpid()}{how}{profile.replace('.', '')}"
    drive = HostedDrive(profile, channel, str(tmp_path), options, misbehave)
    drive.start()
    try:
        res = controller(profile, channel, _env(tmp_path), scenario(tmp_path, table))
        time.sleep(0.2)  # the stop sequence reaches the drive
    finally:
        drive.close()
    assert res.returncode == 4, res.stdout + res.stderr
    line = res.stderr.strip().splitlines()[-1]
    assert line.startswith("hil controller: error: ")
    if how == "silent":
        assert "did not answer period 5" in line, line  # lockstep: the loop's liveness timeout
    else:
        assert "over-current" in line or "DRV_FAULT" in line or "MOTOR_FAILED" in line, line
    _stop_sequence_ok(profile, drive.received)


@pytest.mark.parametrize("profile", ["odrive-0.6", "mit"])
def test_killed_plant_process_stops_the_controller(tmp_path: Path, profile: str) -> None:
    channel = f"sk{os.getpid()}{profile.replace('.', '')}"
    env = _env(tmp_path)
    common = ["--profile", profile, "--bus", f"unixcan:{channel}", "--mode", "realtime", "--rerun", "off"]
    observer = UnixCanBus(channel, socket_dir=str(tmp_path))
    seen: list[can.Message] = []
    halt = threading.Event()

    def watch() -> None:
        while not halt.is_set():
            if (m := observer.recv(0.05)) is not None:
                seen.append(m)

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    plant = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "plant",
            str(WINDUP),
            *common,
            "--duration",
            "30",
            "--out",
            str(tmp_path / "plant"),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    ctrl = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "controller",
            str(WINDUP),
            *common,
            "--duration",
            "30",
            "--liveness-timeout",
            "0.5",
            "--out",
            str(tmp_path / "ctrl"),
        ],
        cwd=ROOT,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        master_id = get_profile(profile).make_master(ProfileSettings()).accepts
        while time.monotonic() < deadline and sum(1 for m in seen if not m.is_remote_frame) < 200:
            time.sleep(0.1)  # running: the drive answers
        plant.send_signal(signal.SIGKILL)
        plant.wait(10)
        _, err = ctrl.communicate(timeout=60)
    finally:
        for p in (plant, ctrl):
            if p.poll() is None:
                p.kill()
        time.sleep(0.2)
        halt.set()
        watcher.join(5)
        observer.shutdown()
    assert ctrl.returncode == 4, err
    assert err.strip().splitlines()[-1].startswith("hil controller: error: ")
    frames = [
        Frame(m.arbitration_id, bytes(m.data), False, m.is_remote_frame, m.dlc if m.is_remote_frame else None)
        for m in seen
    ]
    from_controller = [f for f in frames if not master_id(f)]
    _stop_sequence_ok(profile, from_controller)


@pytest.mark.parametrize("profile", ["odrive-0.6", "mit"])
def test_ctrl_c_on_the_controller_stops_with_zero_torque_then_disable(tmp_path: Path, profile: str) -> None:
    channel = f"si{os.getpid()}{profile.replace('.', '')}"
    drive = HostedDrive(profile, channel, str(tmp_path), {})
    drive.start()
    ctrl = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "hil.cli",
            "controller",
            str(WINDUP),
            "--profile",
            profile,
            "--bus",
            f"unixcan:{channel}",
            "--mode",
            "lockstep",
            "--duration",
            "60",
            "--rerun",
            "off",
            "--out",
            str(tmp_path / "ctrl"),
        ],
        cwd=ROOT,
        env=_env(tmp_path),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        deadline = time.monotonic() + 60
        while drive.plant.period < 100 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert drive.plant.period >= 100, "the run did not start"
        ctrl.send_signal(signal.SIGINT)
        ctrl.communicate(timeout=60)
        time.sleep(0.2)
    finally:
        if ctrl.poll() is None:
            ctrl.kill()
        drive.close()
    assert ctrl.returncode == 130
    _stop_sequence_ok(profile, drive.received)
    assert drive.plant.stage.command == 0.0 and drive.drive.done
