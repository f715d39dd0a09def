"""A second drive that joins a running realtime run is detected by both sides and fails the run.

Issue 15, item 3: the drive-heartbeat check only ran before the first SYNC; a rogue drive that joined
later had the controller use its positions in 228 of 800 cycles, and both processes exited 0.
"""

from __future__ import annotations

import time
from pathlib import Path

import can
import pytest

from hil.bus.spec import open_bus
from hil.process.runtime import read_json
from hil.wire.profiles.canhil import CanhilCodec, DriveStatus, NodeState
from tests.rig.test_supervision import start_run, wait_until_running

pytestmark = pytest.mark.bus


def test_a_rogue_drive_joining_a_running_run_fails_it_on_both_sides(tmp_path: Path, private_bus: str) -> None:
    c = CanhilCodec()
    proc = start_run(tmp_path, private_bus, duration="8")
    wait_until_running(tmp_path, proc)
    bus = open_bus(private_bus)
    answered = 0
    try:
        end = time.monotonic() + 20
        counter = 77
        next_hb = 0.0
        while proc.poll() is None and time.monotonic() < end:
            now = time.monotonic()
            if now >= next_hb:  # a rogue drive's heartbeat, with a counter of its own
                counter = (counter + 1) & 0xFF
                bus.send(
                    can.Message(
                        arbitration_id=c.drive_hb.frame_id,
                        is_extended_id=False,
                        data=c.encode_heartbeat("drive", NodeState.RUNNING, counter, 1),
                    )
                )
                next_hb = now + 0.1
            msg = bus.recv(0.02)
            if msg is not None and msg.arbitration_id == c.sync.frame_id:
                k = c.decode(msg.arbitration_id, msg.data).cycle & 0xFF
                bus.send(
                    can.Message(arbitration_id=c.fb.frame_id, is_extended_id=False, data=c.encode_fb(999_999, 0, k))
                )  # a position of its own
                bus.send(
                    can.Message(
                        arbitration_id=c.status.frame_id,
                        is_extended_id=False,
                        data=c.encode_status(DriveStatus(0.0, 0, 2, False, False, False, k, 0)),
                    )
                )
                answered += 1
        proc.communicate(timeout=60)
    finally:
        bus.shutdown()
        if proc.poll() is None:
            proc.kill()
    assert answered > 0
    assert proc.returncode == 1, "a run with a second drive on the bus must fail"
    summary = read_json(tmp_path / "summary.json")
    assert summary["ok"] is False
    ctrl = read_json(tmp_path / "Tt=1" / "controller.json")
    plant = read_json(tmp_path / "Tt=1" / "plant.json")
    assert "two drives" in ctrl["exit"], ctrl["exit"]
    # the drive latched a fault (zero torque) when it heard the rogue; the controller's Enable = 0 on its
    # way out then cleared it to DISABLED, as a CiA 402 fault reset does
    assert plant["second_drive"] is not None, plant
    assert plant["final_state"] in ("FAULT", "DISABLED")
