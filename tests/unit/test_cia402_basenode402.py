"""An unmodified canopen.BaseNode402 (the library's own master, its own Network and threads) drives the
emulated CiA 402 drive over the python-can virtual bus: NMT, SDO, PDO remap, the power state machine to
OPERATION ENABLED, CST, torque streamed by RPDO on SYNC, position/velocity/torque read back by TPDO.
The physics must hold: a constant torque on a free inertia ramps the velocity by torque/inertia per second."""

from __future__ import annotations

import itertools
import threading
import time
import uuid

import can
import canopen
import pytest

from hil.wire.frames import DriveState
from hil.wire.profiles.cia402.drive import Cia402Drive
from hil.wire.profiles.cia402.objects import EDS_PATH
from tests.cia402util import DriveOnBus, plant_for, scenario

NODE = 5
DT = 0.01
INERTIA = 2.0
RATED = 1.0  # Nm: 1 per mille = 1 mNm
CPU = 100000  # increments per rad


@pytest.fixture
def drive_and_master(request):
    channel = f"cia402-{uuid.uuid4().hex}"
    watchdog = getattr(request, "param", 5.0)  # long by default: thread timing must not trip it
    scn = scenario(
        plant={"inertia": INERTIA},
        drive={"torque_limit": 1.0, "watchdog_timeout": watchdog, "encoder_counts_per_unit": CPU},
    )
    plant = plant_for(scn)
    drive = Cia402Drive(NODE, rated_torque=RATED)
    drive_bus = can.Bus(interface="virtual", channel=channel)
    network = canopen.Network()
    network.connect(interface="virtual", channel=channel)
    try:
        with DriveOnBus(drive_bus, drive, plant):
            node = canopen.BaseNode402(NODE, str(EDS_PATH))
            network.add_node(node)
            yield drive, plant, network, node
            network.sync.stop()
            for pdo in node.rpdo.map.values():
                pdo.stop()
    finally:
        network.disconnect()
        drive_bus.shutdown()


def test_basenode402_enables_cst_and_streams_torque(drive_and_master):
    drive, plant, network, node = drive_and_master
    assert node.nmt.wait_for_heartbeat(timeout=2.0) == "PRE-OPERATIONAL"

    # the third-party master remaps a PDO by SDO: TPDO3 = torque actual + position, synchronous
    node.tpdo.read()
    node.tpdo[3].clear()
    node.tpdo[3].add_variable(0x6077)
    node.tpdo[3].add_variable(0x6064)
    node.tpdo[3].trans_type = 1
    node.tpdo[3].enabled = True
    node.tpdo.save()
    node.setup_402_state_machine()  # reads every PDO map back by SDO
    assert 0x6040 in node.rpdo_pointers and 0x6041 in node.tpdo_pointers

    node.nmt.state = "OPERATIONAL"
    network.sync.start(DT)
    node.rpdo[1].start(DT)  # RPDO1 (controlword + target torque) is synchronous: stream it
    node.state = "OPERATION ENABLED"
    assert node.state == "OPERATION ENABLED"
    node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"
    assert node.op_mode == "CYCLIC SYNCHRONOUS TORQUE"
    assert drive.power.state == "OPERATION ENABLED" and plant.stage.state == DriveState.ENABLED

    samples: list[tuple[int, int, int]] = []  # (torque per mille, position, velocity) per SYNC
    lock = threading.Lock()
    last_torque = {}

    def on_tpdo1(pdo):
        last_torque["pm"] = pdo[0x6077].raw

    def on_tpdo2(pdo):
        with lock:
            samples.append((last_torque.get("pm"), pdo[0x6064].raw, pdo[0x606C].raw))

    remapped: list[tuple[int, int]] = []
    node.tpdo[1].add_callback(on_tpdo1)
    node.tpdo[2].add_callback(on_tpdo2)
    node.tpdo[3].add_callback(lambda pdo: remapped.append((pdo[0x6077].raw, pdo[0x6064].raw)))

    torque_pm = 500  # 0.5 Nm
    node.rpdo[1][0x6071].raw = torque_pm
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline:
        with lock:
            steady = [s for s in samples if s[0] == torque_pm]
        if len(steady) >= 40:
            break
        time.sleep(0.05)
    assert len(steady) >= 40, f"only {len(steady)} TPDOs with the torque applied"

    # a = 0.5 / 2 = 0.25 rad/s^2: 0.0025 rad/s = 250 increments/s more per SYNC period, exactly
    # (the velocity is the quantised true velocity); position: second difference a dt^2 = 2.5 increments
    dv = [b[2] - a[2] for a, b in itertools.pairwise(steady)]
    assert dv and all(d == round(torque_pm / 1000 * RATED / INERTIA * DT * CPU) for d in dv), dv
    ddx = [c[1] - 2 * b[1] + a[1] for a, b, c in zip(steady, steady[1:], steady[2:], strict=False)]
    assert all(abs(d - 0.25 * DT**2 * CPU) <= 1.0 for d in ddx), ddx
    assert remapped and all(t == torque_pm for t, _ in remapped[-10:])
    # the remapped TPDO3 carries the same position as TPDO2 of the same SYNC
    assert remapped[-1][1] in {s[1] for s in samples}

    node.rpdo[1][0x6071].raw = 0
    node.state = "SWITCH ON DISABLED"
    assert drive.power.state == "SWITCH ON DISABLED" and plant.stage.state == DriveState.DISABLED


def _enable(network, node):
    assert node.nmt.wait_for_heartbeat(timeout=2.0) == "PRE-OPERATIONAL"
    node.setup_402_state_machine()
    node.nmt.state = "OPERATIONAL"
    network.sync.start(DT)
    node.rpdo[1].start(DT)
    node.state = "OPERATION ENABLED"
    node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"


@pytest.mark.parametrize("drive_and_master", [0.5], indirect=True)  # 50 SYNC periods without an RPDO
def test_rpdo_timeout_faults_with_emcy_and_the_library_resets_it(drive_and_master):
    """RPDOs stop while SYNC goes on: the command timeout trips, EMCY 0x8250 and FAULT; reset_from_fault()
    (the library's own path: controlword 0x80 edge, then the walk to OPERATION ENABLED) recovers."""
    _, plant, network, node = drive_and_master
    _enable(network, node)
    node.rpdo[1][0x6071].raw = 300
    deadline = time.monotonic() + 10  # a guard against hanging only (threads on a loaded host)
    while plant.stage.command != pytest.approx(0.3) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert plant.stage.state == DriveState.ENABLED and plant.stage.command == pytest.approx(0.3)

    node.emcy.reset()
    node.rpdo[1].stop()  # the controller "hangs": no more RPDOs, the SYNC producer keeps running
    emcy = node.emcy.wait(0x8250, timeout=10.0)
    assert emcy is not None and emcy.code == 0x8250 and emcy.register & 0x10  # communication error
    node.check_statusword()
    assert node.state == "FAULT"
    assert node.sdo[0x603F].raw == 0x8250 and node.sdo[0x1001].raw == 0x11
    assert plant.stage.state == DriveState.FAULT and plant.stage.applied() == (0.0, False)

    node.rpdo[1][0x6071].raw = 0
    node.rpdo[1].start(DT)
    node.reset_from_fault()
    assert node.state == "OPERATION ENABLED"
    assert node.sdo[0x603F].raw == 0 and node.sdo[0x1001].raw == 0
    assert any(e.code == 0 for e in node.emcy.log)  # the EMCY "error reset"
    assert plant.stage.state == DriveState.ENABLED
