"""Our controller's CiA 402 master (BaseNode402 underneath) against the drive emulated by the same code:
start-up, the CST loop and its physics, and every safety path (refuse FAULT, EMCY, lost TPDOs, ceiling, stop)."""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest

from hil.process.loop import LockstepClock, MasterLoop, MemoryLink, VirtualClock
from hil.run.offline import run_offline
from hil.scenario import load_scenarios
from hil.wire.frames import DriveState
from hil.wire.profile import DriveFault, DriveSilent, Frame
from hil.wire.profiles.cia402.drive import Cia402Drive
from hil.wire.profiles.cia402.master import Cia402Master
from tests.cia402util import exchange, plant_for, scenario, start
from tests.rigutil import SCENARIOS

NODE = 7


def started(**scn_over):
    plant = plant_for(scenario(**scn_over))
    drive = Cia402Drive(NODE, rated_torque=1.0)
    master = Cia402Master(NODE, counts_per_unit=1e5)
    start(master, drive, plant)
    return drive, plant, master


def test_startup_maps_pdos_sets_cst_and_enables():
    drive, plant, master = started()
    assert master.ready(0.0) and master.rated_torque == 1.0
    assert drive.power.state == "OPERATION ENABLED" and drive.nmt_state == "OPERATIONAL" and drive.mode == 10
    # the drive took the master's mapping (written by SDO) and runs it
    rx = drive.node.rpdo[1]
    assert [(v.index, v.length) for v in rx.map] == [(0x6040, 16), (0x6071, 16)] and rx.trans_type == 1
    tx = [[v.index for v in drive.node.tpdo[n].map] for n in (1, 2)]
    assert tx == [[0x6041, 0x6077], [0x6064, 0x606C]]
    assert not drive.node.tpdo[3].enabled and not drive.node.rpdo[2].enabled
    assert plant.stage.state == DriveState.ENABLED and plant.stage.command == 0.0


def test_constant_torque_ramps_velocity_through_the_master():
    drive, plant, master = started(plant={"inertia": 0.5})
    vel = []
    for k in range(30):
        _, fb = exchange(drive, plant, master.open_period(k), master)
        vel.append(fb.velocity)
        exchange(drive, plant, master.command(k, 0.1))
    # 0.1 N on 0.5 kg: 0.2 m/s^2 -> 0.002 m/s per 10 ms period, from SYNC 2 on (command after SYNC 0
    # takes effect at SYNC 1, acts over the period SYNC 1 -> SYNC 2)
    assert vel[:2] == [0.0, 0.0]
    assert np.allclose(np.diff(vel[1:]), 0.002, atol=1e-5)
    assert fb.applied_torque == pytest.approx(0.1) and fb.state == DriveState.ENABLED and not fb.saturated


def test_windup_runs_through_cia402_and_saturates_at_the_drive_limit():
    scn = load_scenarios(SCENARIOS / "windup.toml", ["Tt=1"])[0]
    res = run_offline(scn, "cia402")
    c = res.controller.trace
    applied, command, position = c.column("applied"), c.column("command"), c.column("position")
    assert abs(applied).max() == pytest.approx(scn.drive.torque_limit)  # the drive's limit, reported by 0x6077
    assert abs(command).max() > 2 * scn.drive.torque_limit  # the law asked for more: saturation happened
    assert abs(position[-1] - 1.0) < 2e-3  # tracking anti-windup reaches the set-point (1 mNm steps)
    assert position.max() < 1.02  # and barely overshoots (no windup)
    assert res.plant.drive.state == DriveState.DISABLED  # stop(): zero torque, then disable voltage


def test_refuses_a_drive_in_fault():
    plant = plant_for(scenario())
    drive = Cia402Drive(NODE, rated_torque=1.0)
    drive.cyclic(plant, 0.0)
    plant.stage.trip("watchdog")
    drive.cyclic(plant, 0.0)
    assert drive.power.state == "FAULT"
    master = Cia402Master(NODE, counts_per_unit=1e5)
    sent: list[Frame] = []
    drive_on_frame = drive.on_frame
    drive.on_frame = lambda f, p, now: (sent.append(f), drive_on_frame(f, p, now))[1]
    with pytest.raises(DriveFault, match=r"FAULT with error code 0x8250 \(Monitoring\)"):
        start(master, drive, plant)
    assert drive.power.state == "FAULT"
    writes = [f for f in sent if f.arbitration_id == 0x600 + NODE and f.data[0] & 0xE0 == 0x20]
    assert not any(struct.unpack_from("<H", f.data, 1)[0] == 0x6040 for f in writes)  # never tried to enable


class Silence(MemoryLink):
    """No drive on the bus: frames go nowhere, nothing comes back."""

    def send(self, frames) -> None:
        pass

    def recv(self, timeout: float) -> Frame | None:
        self.clock.advance(timeout)
        return None


def test_no_drive_is_a_clear_error():
    master = Cia402Master(NODE, counts_per_unit=1e5, sdo_timeout=0.05)
    clock = VirtualClock()
    loop = MasterLoop(master, lambda k, fb: 0.0, Silence(None, None, clock), clock, cycles=0)
    with pytest.raises(DriveSilent, match=r"CiA 402 drive \(node 7\) at start-up step .*heartbeat or boot-up"):
        loop.start()


class SilentBus(Silence):
    def recv(self, timeout: float) -> Frame | None:
        time.sleep(timeout)
        return None


def test_no_drive_on_a_bus_is_a_clear_error():
    """On a bus (wall clock) the SDO timeout speaks first, naming the node."""
    master = Cia402Master(NODE, counts_per_unit=1e5, sdo_timeout=0.05, heartbeat_wait=0.1)
    clock = LockstepClock()
    loop = MasterLoop(master, lambda k, fb: 0.0, SilentBus(None, None, clock), clock, cycles=0)
    with pytest.raises(DriveSilent, match=r"no SDO answer from CANopen node 7 .*no heartbeat within 0.1 s.*bitrate"):
        loop.start()


def test_commands_stop_the_drive_faults_and_the_master_stops():
    """The controller stops commanding (SYNC goes on): the drive's command timeout trips, its EMCY
    reaches the master as DriveFault; the stop frames then leave the drive disabled."""
    drive, plant, master = started(drive={"watchdog_timeout": 0.05})
    for k in range(3):
        exchange(drive, plant, master.open_period(k), master)
        exchange(drive, plant, master.command(k, 0.3))
    with pytest.raises(DriveFault, match="EMCY 0x8250"):
        for k in range(3, 20):
            exchange(drive, plant, master.open_period(k), master)
    assert drive.power.state == "FAULT" and plant.stage.applied() == (0.0, False)
    exchange(drive, plant, master.stop())
    assert drive.power.state == "FAULT"  # stop never resets a fault


def test_stop_zeroes_torque_then_disables_and_a_later_sync_does_not_re_enable():
    drive, plant, master = started()
    exchange(drive, plant, master.open_period(0), master)
    exchange(drive, plant, master.command(0, 0.4))
    exchange(drive, plant, master.open_period(1), master)
    assert plant.stage.command == pytest.approx(0.4)
    stop = master.stop()
    exchange(drive, plant, stop)
    assert drive.power.state == "SWITCH ON DISABLED" and plant.stage.state == DriveState.DISABLED
    assert drive.target == 0
    assert drive.done and drive.nmt_state == "STOPPED"  # the last stop frame ends the emulated drive's run
    exchange(drive, plant, [Frame(0x80, b"")] * 2)
    assert drive.power.state == "SWITCH ON DISABLED" and plant.stage.applied() == (0.0, False)


def test_torque_ceiling_of_the_controllers_own():
    drive, plant, _ = started()
    master = Cia402Master(NODE, counts_per_unit=1e5, torque_ceiling=0.25)
    start(master, drive, plant)
    assert master.torque_range == (-0.25, 0.25)
    (frame,) = master.command(0, 5.0)
    assert struct.unpack("<Hh", frame.data) == (0x0F, 250) and master.clamped == 1
    (frame,) = master.command(1, -0.1)
    assert struct.unpack("<Hh", frame.data) == (0x0F, -100) and master.clamped == 1
    with pytest.raises(ValueError, match="not sent"):
        master.command(2, float("nan"))


def test_lost_tpdos_and_heartbeat_are_drive_silent():
    drive, plant, master = started()
    master.open_period(0)
    answers, _ = exchange(drive, plant, [Frame(0x80, b"")])
    hb = Frame(0x700 + NODE, b"\x05")
    for f in [hb, *answers]:
        master.on_frame(f, 100.0)
    master.check(100.25)  # heartbeat period 0.1 s: three may be missed; TPDO timeout 0.5 s
    with pytest.raises(DriveSilent, match="no heartbeat"):
        master.check(100.35)
    master.on_frame(hb, 100.4)
    with pytest.raises(DriveSilent, match="no TPDO"):
        master.check(100.6)


def test_drive_that_leaves_operational_is_a_fault():
    _, _, master = started()
    with pytest.raises(DriveFault, match=r"left NMT OPERATIONAL.*PRE-OPERATIONAL"):
        master.on_frame(Frame(0x700 + NODE, b"\x7f"), 0.0)


def test_profile_options_are_checked():
    from hil.wire.profile import ProfileSettings
    from hil.wire.profiles.cia402 import PROFILE

    master = PROFILE.make_master(ProfileSettings(node=4, options={"torque_ceiling": "0.5", "rated_torque": 2.0}))
    assert master.node_id == 4 and master.torque_range == (-0.5, 0.5)
    drive = PROFILE.make_drive(ProfileSettings(options={"rated_torque": 2.0, "heartbeat_ms": 50}))
    assert drive.node.sdo[0x6076].raw == 2000 and drive.node.sdo[0x1017].raw == 50
    with pytest.raises(ValueError, match="cia402 option 'torque_limit': unknown"):
        PROFILE.make_master(ProfileSettings(options={"torque_limit": 1.0}))
    with pytest.raises(ValueError, match="cia402 option torque_ceiling: expected a float"):
        PROFILE.make_master(ProfileSettings(options={"torque_ceiling": "lots"}))


def test_describe_decodes_the_drives_frames_without_talking_to_it():
    """What hil monitor shows: decoded with the mapping start-up writes, before (and without) any start-up."""
    drive, plant, master = started(drive={"watchdog_timeout": 0.05})
    exchange(drive, plant, master.open_period(0))
    exchange(drive, plant, master.command(0, 0.3))
    for k in range(1, 6):
        answers, _ = exchange(drive, plant, master.open_period(k))
        exchange(drive, plant, master.command(k, 0.3))
    monitor = Cia402Master(NODE, counts_per_unit=1e5)  # never started: sends nothing
    assert all(monitor.accepts(f) for f in answers)
    (n1, v1), (n2, v2) = (monitor.describe(f) for f in answers)
    assert (n1, v1["state"], v1["torque"]) == ("TPDO1", "OPERATION ENABLED", pytest.approx(0.3))
    assert n2 == "TPDO2" and v2["velocity"] == pytest.approx(0.3 * 4 * 0.01) and v2["position"] > 0
    assert monitor.describe(Frame(0x700 + NODE, b"\x05")) == ("heartbeat", {"nmt": "OPERATIONAL"})
    name, values = monitor.describe(Frame(0x80 + NODE, bytes.fromhex("5082110000000000")))
    assert name == "EMCY" and values["errors"].startswith("0x8250") and "0x11" in values["errors"]
    assert monitor.describe(Frame(0x80 + NODE, bytes(8)))[1]["errors"] == "none"
    assert monitor._outbox == []
