"""The emulated CiA 402 drive at the frame level: NMT gating, heartbeat, SYNC timing, bad frames, resets."""

from __future__ import annotations

import struct

import pytest

from hil.wire.frames import DriveState
from hil.wire.profile import Frame
from hil.wire.profiles.cia402.drive import Cia402Drive
from hil.wire.profiles.cia402.master import Cia402Master
from tests.cia402util import exchange, plant_for, scenario, start

NODE = 3
SYNC = Frame(0x80, b"")


def sdo_write(index: int, value: int, size: int, sub: int = 0) -> Frame:
    cmd = 0x23 | ((4 - size) << 2)
    return Frame(
        0x600 + NODE,
        struct.pack("<BHB", cmd, index, sub) + value.to_bytes(size, "little", signed=value < 0) + bytes(4 - size),
    )


def sdo_read(index: int, sub: int = 0) -> Frame:
    return Frame(0x600 + NODE, struct.pack("<BHB", 0x40, index, sub) + bytes(4))


def rpdo1(cw: int, torque_pm: int) -> Frame:
    return Frame(0x200 + NODE, struct.pack("<Hh", cw, torque_pm))


@pytest.fixture
def rig():
    scn = scenario(drive={"watchdog_timeout": 0.05})
    plant = plant_for(scn)
    drive = Cia402Drive(NODE, rated_torque=1.0)
    return drive, plant


def sdo_answers(frames) -> list[Frame]:
    return [f for f in frames if f.arbitration_id == 0x580 + NODE]


def ids(frames) -> list[int]:
    return [f.arbitration_id for f in frames]


def test_boot_up_then_heartbeat_in_pre_operational(rig):
    drive, plant = rig
    first = drive.cyclic(plant, 0.0)
    assert (first[0].arbitration_id, first[0].data) == (0x700 + NODE, b"\x00")  # boot-up
    assert first[1].data == b"\x7f"  # heartbeat: PRE-OPERATIONAL
    assert drive.cyclic(plant, 0.05) == []
    assert [f.data for f in drive.cyclic(plant, 0.1)] == [b"\x7f"]  # 0x1017 = 100 ms
    exchange(drive, plant, [Frame(0, bytes([1, NODE]))])
    assert [f.data for f in drive.cyclic(plant, 0.2)] == [b"\x05"]  # OPERATIONAL


def test_no_pdos_outside_operational(rig):
    drive, plant = rig
    for f in (sdo_write(0x6060, 10, 1), sdo_write(0x6040, 0x06, 2), sdo_write(0x6040, 0x0F, 2)):
        exchange(drive, plant, [f])
    assert drive.power.state == "OPERATION ENABLED"  # the power state machine does not depend on NMT
    answers, _ = exchange(drive, plant, [rpdo1(0x0F, 400), SYNC, SYNC])
    assert answers == []  # PRE-OPERATIONAL: no TPDO, and the RPDO was not taken
    assert drive.target == 0
    exchange(drive, plant, [Frame(0, bytes([1, 0]))])  # NMT start, all nodes
    answers, _ = exchange(drive, plant, [rpdo1(0x0F, 400), SYNC])
    assert ids(answers) == [0x180 + NODE, 0x280 + NODE]
    assert drive.target == 400
    # NMT stop while enabled: abort connection option 2 = disable voltage, torque off
    exchange(drive, plant, [Frame(0, bytes([2, NODE]))])
    assert drive.power.state == "SWITCH ON DISABLED" and plant.stage.state == DriveState.DISABLED


def test_synchronous_rpdo_takes_effect_at_the_next_sync(rig):
    drive, plant = rig
    start(Cia402Master(NODE, counts_per_unit=1e5), drive, plant)
    exchange(drive, plant, [SYNC])
    exchange(drive, plant, [rpdo1(0x0F, 250)])
    assert plant.stage.command == 0.0  # held until the SYNC
    exchange(drive, plant, [SYNC])
    assert plant.stage.command == pytest.approx(0.25)
    # the last of two RPDOs in one period wins
    exchange(drive, plant, [rpdo1(0x0F, 100), rpdo1(0x0F, -100), SYNC])
    assert plant.stage.command == pytest.approx(-0.1)


def test_short_rpdo_is_not_processed(rig):
    drive, plant = rig
    start(Cia402Master(NODE, counts_per_unit=1e5), drive, plant)
    answers, _ = exchange(drive, plant, [Frame(0x200 + NODE, b"\x0f\x00\x10"), SYNC])
    emcy = [f for f in answers if f.arbitration_id == 0x80 + NODE]
    assert emcy and struct.unpack_from("<H", emcy[0].data)[0] == 0x8210
    assert plant.stage.rejected_frames == 1 and plant.stage.command == 0.0


def test_only_cst_is_accepted(rig):
    drive, plant = rig
    answers = sdo_answers(exchange(drive, plant, [sdo_write(0x6060, 8, 1)])[0])  # CSP: not this drive
    assert answers[0].data[0] == 0x80  # SDO abort
    assert struct.unpack_from("<I", answers[0].data, 4)[0] == 0x06090030
    answers = sdo_answers(exchange(drive, plant, [sdo_write(0x6060, 10, 1), sdo_read(0x6061)])[0])
    assert answers[1].data[4] == 10


def test_read_only_objects_refuse_writes(rig):
    drive, plant = rig
    answers = sdo_answers(exchange(drive, plant, [sdo_write(0x6041, 0x27, 2)])[0])
    assert answers[0].data[0] == 0x80 and struct.unpack_from("<I", answers[0].data, 4)[0] == 0x06010002


def test_reset_node_returns_to_boot_state(rig):
    drive, plant = rig
    start(Cia402Master(NODE, counts_per_unit=1e5), drive, plant)
    assert plant.stage.state == DriveState.ENABLED
    answers, _ = exchange(drive, plant, [Frame(0, bytes([0x81, NODE]))])
    assert (answers[0].arbitration_id, answers[0].data) == (0x700 + NODE, b"\x00")  # boot-up
    assert drive.nmt_state == "PRE-OPERATIONAL"
    assert drive.power.state == "SWITCH ON DISABLED" and plant.stage.state == DriveState.DISABLED
    answers = sdo_answers(exchange(drive, plant, [sdo_read(0x1800, 1)])[0])
    assert struct.unpack_from("<I", answers[0].data, 4)[0] == 0x180 + NODE  # mapping back to the EDS defaults


def test_tpdo_values_in_drive_units(rig):
    """A constant torque on the unit inertia: TPDO2 carries increments and increments/s, TPDO1 the per mille."""
    drive, plant = rig
    m = Cia402Master(NODE, counts_per_unit=1e5)
    start(m, drive, plant)
    exchange(drive, plant, m.open_period(0))
    exchange(drive, plant, m.command(0, 0.2))
    for k in range(1, 12):
        answers, _ = exchange(drive, plant, m.open_period(k))
        exchange(drive, plant, m.command(k, 0.2))
    t1, t2 = answers
    sw, torque_pm = struct.unpack("<Hh", t1.data)
    pos, vel = struct.unpack("<ii", t2.data)
    assert torque_pm == 200 and sw & 0x6F == 0x27
    # applied from SYNC 1 on: 10 periods of 0.2 m/s^2 at 100 Hz
    assert vel == round(0.2 * 10 * 0.01 * 1e5)
    # a t^2 / 2 = 100 increments, within the plant's semi-implicit Euler error (a h t / 2 = 1 increment)
    assert abs(pos - 0.5 * 0.2 * (10 * 0.01) ** 2 * 1e5) <= 1


def test_waiting_for_names_the_sync_and_the_drives_state(rig):
    drive, _ = rig
    assert (
        drive.waiting_for() == f"no SYNC from a CANopen master (node {NODE} is NMT PRE-OPERATIONAL, SWITCH ON DISABLED)"
    )
