"""A drive profile from outside canhil, registered the way a third-party package registers one.

The profile lives in a temporary folder with a ``*.dist-info/entry_points.txt`` naming it in the
``canhil.profiles`` group; the ``hil`` child processes find it through ``importlib.metadata`` on their
``sys.path``, nothing in canhil is edited or patched. It is a different protocol from canhil (reply
clocked: each command is answered with the drive's state; float32 position, 16-bit velocity; its own frame
ids), and a scenario run through it offline equals the run through it in lockstep over a real bus.
"""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from hil.log.trace import load_trace
from hil.process.runtime import read_json
from tests.rigutil import ROOT, SCENARIOS, assert_same_traces

MINIPROF = '''
"""A minimal reply-clocked drive profile: Poll or Command in, State (float32 x, int16 v and applied) out."""
import struct

from hil.wire.frames import DriveState
from hil.wire.profile import Clocking, DriveSide, Feedback, Frame, MasterSide, Profile

HEARTBEAT, POLL, COMMAND, STATE = 0x740, 0x340, 0x240, 0x2C0  # + node


class MiniDrive(DriveSide):
    clocking = Clocking.REPLY

    def __init__(self, settings):
        self.node = 5 if settings.node is None else settings.node
        self.next_hb = None
        self.k = 0  # the period the next reply answers

    def can_filters(self):
        return [{"can_id": i + self.node, "can_mask": 0x7FF, "extended": False} for i in (POLL, COMMAND)]

    def accepts(self, frame):
        return frame.arbitration_id in (POLL + self.node, COMMAND + self.node)

    def on_frame(self, frame, plant, now):
        if frame.arbitration_id == COMMAND + self.node:
            if len(frame.data) != 5:
                plant.reject(f"Command: {len(frame.data)} bytes, expected 5")
                return ()
            torque, enable = struct.unpack("<fB", frame.data)
            plant.stage.feed_watchdog(plant.time)
            if not enable:
                plant.stage.disable()
                self.done, self.exit_reason = True, "disabled by the master"
                return ()
            plant.stage.enable()
            plant.stage.set_torque(torque, plant.time)
        plant.open_period(self.k)  # a poll opens period 0; every command's reply opens the next
        s = plant.sample(self.k)
        self.k += 1
        data = struct.pack("<fhh", s.position_counts / s.counts_per_unit,
                           round(s.velocity_counts / s.counts_per_unit * 1e3), round(s.applied_torque * 1e4))
        return (Frame(STATE + self.node, data),)

    def cyclic(self, plant, now):
        if self.next_hb is not None and now < self.next_hb:
            return ()
        self.next_hb = now + 0.1
        return (Frame(HEARTBEAT + self.node, b"\\x01"),)

    def next_due(self, now):
        return self.next_hb


class MiniMaster(MasterSide):
    clocking = Clocking.REPLY
    torque_range = (-100.0, 100.0)

    def __init__(self, settings):
        self.node = 5 if settings.node is None else settings.node
        self.heard = False
        self.want = None

    def can_filters(self):
        return [{"can_id": i + self.node, "can_mask": 0x7FF, "extended": False} for i in (HEARTBEAT, STATE)]

    def accepts(self, frame):
        return frame.arbitration_id in (HEARTBEAT + self.node, STATE + self.node)

    def startup(self, now):
        return ()

    def ready(self, now):
        return self.heard

    def on_frame(self, frame, now):
        if frame.arbitration_id == HEARTBEAT + self.node:
            self.heard = True
            return None
        x, v, applied = struct.unpack("<fhh", frame.data)
        return Feedback(cycle=self.want, position=x, velocity=v * 1e-3, applied_torque=applied * 1e-4, saturated=None,
                        state=DriveState.ENABLED)

    def open_period(self, cycle):
        self.want = cycle
        return (Frame(POLL + self.node),) if cycle == 0 else ()  # later periods open with the reply

    def command(self, cycle, torque):
        return (Frame(COMMAND + self.node, struct.pack("<fB", torque, 1)),)

    def stop(self, cycle):
        return (Frame(COMMAND + self.node, struct.pack("<fB", 0.0, 0)),)


PROFILE = Profile(name="mini", summary="a minimal reply-clocked test profile", clocking=Clocking.REPLY,
                  make_drive=MiniDrive, make_master=MiniMaster, default_node=5)
'''


@pytest.fixture
def third_party(tmp_path: Path) -> dict[str, str]:
    """A folder that looks like an installed package registering profile "mini": its environment."""
    site = tmp_path / "site"
    dist = site / "miniprof-0.1.dist-info"
    dist.mkdir(parents=True)
    (site / "miniprof.py").write_text(textwrap.dedent(MINIPROF))
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: miniprof\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text("[canhil.profiles]\nmini = miniprof:PROFILE\n")
    env = {**os.environ, "PYTHONUNBUFFERED": "1", "PYTHONPATH": os.pathsep.join([str(site), str(ROOT)])}
    env.pop("CANHIL_BUS", None)
    return env


def _hil(env: dict[str, str], *args: str, check: bool = True) -> subprocess.CompletedProcess:
    res = subprocess.run(
        [sys.executable, "-m", "hil.cli", *args], cwd=ROOT, env=env, capture_output=True, text=True, timeout=300
    )
    if check and res.returncode != 0:
        raise AssertionError(f"hil {' '.join(args)} exited {res.returncode}\n{res.stdout}\n{res.stderr}")
    return res


def test_a_profile_from_an_entry_point_is_listed(third_party: dict[str, str]) -> None:
    listed = _hil(third_party, "profiles").stdout.splitlines()
    assert any(line.startswith("mini ") and "reply" in line and "miniprof:PROFILE" in line for line in listed)
    assert any(line.startswith("canhil ") for line in listed)
    # without the registration it is unknown, and the error names the registered ones
    res = _hil(
        {**third_party, "PYTHONPATH": str(ROOT)},
        "run",
        str(SCENARIOS / "windup.toml"),
        "--mode",
        "offline",
        "--profile",
        "mini",
        check=False,
    )
    assert res.returncode == 2 and "no drive profile 'mini' (registered: canhil" in res.stderr
    assert "Traceback" not in res.stderr


@pytest.mark.bus
def test_a_scenario_through_a_third_party_profile_lockstep_equals_offline(
    tmp_path: Path, private_bus: str, third_party: dict[str, str]
) -> None:
    common = [
        "run",
        str(SCENARIOS / "windup.toml"),
        "--variant",
        "Tt=1",
        "--duration",
        "6",
        "--profile",
        "mini",
        "--node",
        "7",
        "--rerun",
        "off",
    ]
    _hil(third_party, *common, "--mode", "offline", "--out", str(tmp_path / "off"))
    _hil(third_party, *common, "--mode", "lockstep", "--bus", private_bus, "--out", str(tmp_path / "bus"))
    assert_same_traces(tmp_path / "off", tmp_path / "bus", "Tt=1")
    ctrl = load_trace(tmp_path / "bus" / "Tt=1" / "controller.npz")
    plant = load_trace(tmp_path / "bus" / "Tt=1" / "plant.npz")
    assert len(ctrl["t"]) == 600 and np.max(ctrl["position"]) > 0.5  # it moved: not two flat lines
    # what the controller saw went through this profile's wire format: float32 of the encoder reading
    np.testing.assert_array_equal(ctrl["position"], plant["x_meas"][:600].astype(np.float32).astype(float))
    summary = read_json(tmp_path / "bus" / "summary.json")
    assert summary["ok"], summary
    assert summary["variants"][0]["controller"]["profile"] == "mini"
    # the node id moved its frames: the bus log holds the State answers of node 7 (0x2C7)
    assert " 2C7#" in (tmp_path / "bus" / "bus.log").read_text()
