"""Our controller's CiA 402 master (BaseNode402 underneath) against the drive emulated by the same code:
start-up, the CST loop and its physics, and every safety path (refuse FAULT, EMCY, lost TPDOs, ceiling, stop)."""

from __future__ import annotations

import struct

import numpy as np
import pytest

from hil.profiles.cia402.drive import Cia402Drive
from hil.profiles.cia402.master import Cia402Master
from hil.scenario import load_scenarios
from hil.wire.profile import DriveFault, DriveSilent, Frame
from tests.cia402util import DriveLink, RigPlant, exchange, run_offline, scenario
from tests.rigutil import SCENARIOS

NODE = 7


def started(**scn_over):
    plant = RigPlant(scenario(**scn_over))
    drive = Cia402Drive(NODE, rated_torque=1.0)
    master = Cia402Master(NODE, counts_per_unit=1e5)
    master.connect(DriveLink(drive, plant))
    return drive, plant, master


def test_startup_maps_pdos_sets_cst_and_enables():
    drive, plant, master = started()
    assert master.ready() and master.rated_torque == 1.0
    assert drive.power.state == "OPERATION ENABLED" and drive.nmt_state == "OPERATIONAL" and drive.mode == 10
    # the drive took the master's mapping (written by SDO) and runs it
    rx = drive.node.rpdo[1]
    assert [(v.index, v.length) for v in rx.map] == [(0x6040, 16), (0x6071, 16)] and rx.trans_type == 1
    tx = [[v.index for v in drive.node.tpdo[n].map] for n in (1, 2)]
    assert tx == [[0x6041, 0x6077], [0x6064, 0x606C]]
    assert not drive.node.tpdo[3].enabled and not drive.node.rpdo[2].enabled
    assert plant.stage.enabled and plant.node.drive.command == 0.0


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
    assert fb.applied_torque == pytest.approx(0.1) and fb.enabled and not fb.saturated


def test_windup_runs_through_cia402_and_saturates_at_the_drive_limit():
    scn = load_scenarios(SCENARIOS / "windup.toml", ["Tt=1"])[0]
    plant, drive, _, rows = run_offline(scn)
    r = np.array(rows)
    assert abs(r[:, 3]).max() == pytest.approx(scn.drive.torque_limit)  # the drive's limit, reported by 0x6077
    assert abs(r[:, 4]).max() > 2 * scn.drive.torque_limit  # the law asked for more: saturation happened
    assert abs(r[-1, 1] - 1.0) < 1e-3  # tracking anti-windup reaches the set-point
    assert r[:, 1].max() < 1.02  # and barely overshoots (no windup)
    assert drive.power.state == "SWITCH ON DISABLED"  # stop(): zero torque, then disable voltage
    assert not plant.stage.enabled


def test_refuses_a_drive_in_fault():
    plant = RigPlant(scenario())
    drive = Cia402Drive(NODE, rated_torque=1.0)
    drive.cyclic(plant, 0.0)
    plant.stage.trip("watchdog")
    drive.cyclic(plant, 0.0)
    assert drive.power.state == "FAULT"
    master = Cia402Master(NODE, counts_per_unit=1e5)
    link = DriveLink(drive, plant)
    with pytest.raises(DriveFault, match=r"FAULT with error code 0x8250 \(Monitoring\)"):
        master.connect(link)
    assert not master.ready() and drive.power.state == "FAULT"
    writes = [f for f in link.sent if f.arbitration_id == 0x600 + NODE and f.data[0] & 0xE0 == 0x20]
    assert not any(struct.unpack_from("<H", f.data, 1)[0] == 0x6040 for f in writes)  # never tried to enable


class Silence:
    def send(self, frame: Frame) -> None:
        pass

    def recv(self, timeout: float) -> Frame | None:
        return None


def test_no_drive_is_a_clear_error():
    master = Cia402Master(NODE, counts_per_unit=1e5, sdo_timeout=0.05)
    with pytest.raises(DriveSilent, match="no SDO answer from CANopen node 7"):
        master.connect(Silence())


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
    assert drive.power.state == "FAULT" and plant.node.drive.applied() == (0.0, False)
    exchange(drive, plant, master.stop())
    assert drive.power.state == "FAULT"  # stop never resets a fault


def test_stop_zeroes_torque_then_disables_and_a_later_sync_does_not_re_enable():
    drive, plant, master = started()
    exchange(drive, plant, master.open_period(0), master)
    exchange(drive, plant, master.command(0, 0.4))
    exchange(drive, plant, master.open_period(1), master)
    assert plant.node.drive.command == pytest.approx(0.4)
    stop = master.stop()
    exchange(drive, plant, stop)
    assert drive.power.state == "SWITCH ON DISABLED" and not plant.stage.enabled and drive.target == 0
    exchange(drive, plant, [Frame(0x80, b"")] * 2)
    assert drive.power.state == "SWITCH ON DISABLED" and plant.node.drive.applied() == (0.0, False)


def test_torque_ceiling_of_the_controllers_own():
    drive, plant, _ = started()
    master = Cia402Master(NODE, counts_per_unit=1e5, torque_ceiling=0.25)
    master.connect(DriveLink(drive, plant))
    (frame,) = master.command(0, 5.0)
    assert struct.unpack("<Hh", frame.data) == (0x0F, 250) and master.clamped == 1
    (frame,) = master.command(1, -0.1)
    assert struct.unpack("<Hh", frame.data) == (0x0F, -100) and master.clamped == 1
    with pytest.raises(ValueError, match="not sent"):
        master.command(2, float("nan"))


def test_lost_tpdos_and_heartbeat_are_drive_silent():
    drive, plant, master = started()
    _, fb = exchange(drive, plant, master.open_period(0), master)
    assert fb is not None
    master.check(plant.now + 0.1)
    with pytest.raises(DriveSilent, match="no TPDO"):
        master.check(plant.now + 1.0)
    hb = Frame(0x700 + NODE, b"\x05")
    master.on_frame(hb, 10.0)
    with pytest.raises(DriveSilent, match="no heartbeat"):
        master.check(10.35)


def test_drive_that_leaves_operational_is_a_fault():
    _, _, master = started()
    with pytest.raises(DriveFault, match=r"left NMT OPERATIONAL.*PRE-OPERATIONAL"):
        master.on_frame(Frame(0x700 + NODE, b"\x7f"), 0.0)
