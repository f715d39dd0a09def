"""The one loop's pieces: the bus link (also read through a notifier a profile can join), the start-up
timeout, the stop sequence only for a drive start-up made ours, and the final period."""

from __future__ import annotations

import shutil
import tempfile
import uuid

import can
import pytest

from hil.process.loop import BusLink, MasterLoop, MemoryLink, VirtualClock
from hil.scenario import scenarios_from_dict
from hil.wire.profile import DriveSilent, Frame, ProfileSettings
from hil.wire.profiles.canhil import CanhilCodec, CanhilDrive, CanhilMaster
from plant_emulator.node import LockstepPlant, PlantNode

_SCENARIO = {
    "scenario": {"name": "loop", "duration": 0.2, "rate_hz": 100, "substeps": 10},
    "plant": {"inertia": 1.0, "friction": {"model": "none"}},
    "drive": {"torque_limit": 0.1, "encoder_counts_per_unit": 100000, "watchdog_timeout": 0.1},
}


@pytest.mark.parametrize(("interface", "notifier"), [("virtual", False), ("virtual", True), ("unixcan", False)])
def test_bus_link_carries_frames_and_skips_error_frames(
    interface: str, notifier: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Also over unixcan, whose send_frames/recv_data the link uses instead of can.Message."""
    channel = f"loop-{uuid.uuid4().hex[:8]}"
    root = tempfile.mkdtemp(prefix="lp")  # short: AF_UNIX paths must stay under 108 bytes
    monkeypatch.setenv("CANHIL_UNIXCAN_DIR", root)
    peer = can.Bus(interface=interface, channel=channel)
    link = BusLink(can.Bus(interface=interface, channel=channel), notifier=notifier)
    if interface == "unixcan":
        assert link._recv_data is not None and link._send_frames is not None
    seen: list[can.Message] = []
    if notifier:  # what a profile with its own library (canopen's Network) does: join the one reader
        assert link.notifier is not None
        link.notifier.add_listener(seen.append)
    try:
        peer.send(can.Message(arbitration_id=0x123, is_error_frame=True, is_extended_id=False))
        peer.send(can.Message(arbitration_id=0x181, data=b"\x01\x02", is_extended_id=False))
        peer.send(can.Message(arbitration_id=0x601, is_remote_frame=True, dlc=8, is_extended_id=False))
        assert link.recv(2.0) == Frame(0x181, b"\x01\x02")
        assert link.recv(2.0) == Frame(0x601, b"", is_remote_frame=True, dlc=8)
        assert link.recv(0.05) is None
        link.send([Frame(0x080, b"\x00\x00\x00\x00"), Frame(0x700, is_remote_frame=True, dlc=1)])
        got = [peer.recv(2.0), peer.recv(2.0)]
        assert [(m.arbitration_id, bytes(m.data), m.is_remote_frame) for m in got if m] == [
            (0x080, b"\x00\x00\x00\x00", False),
            (0x700, b"", True),
        ]
        if notifier:
            assert [m.arbitration_id for m in seen] == [0x123, 0x181, 0x601]
        assert link.census.counts["error"] == 1
    finally:
        link.close()
        link.bus.shutdown()
        peer.shutdown()
        shutil.rmtree(root, ignore_errors=True)


class _Deaf(CanhilDrive):
    """A drive that never says anything."""

    def cyclic(self, plant, now):  # type: ignore[no-untyped-def]
        return ()


def _offline(drive_cls=CanhilDrive, cycles: int = 5):  # type: ignore[no-untyped-def]
    (scn,) = scenarios_from_dict(_SCENARIO)
    settings = ProfileSettings(mode="offline", period=scn.dt, counts_per_unit=1e5)
    node = PlantNode(scn)
    clock = VirtualClock()
    master = CanhilMaster(settings)
    link = MemoryLink(drive_cls(settings), LockstepPlant(node), clock)
    sent: list[Frame] = []
    real_send = link.send

    def send(frames):  # type: ignore[no-untyped-def]
        sent.extend(frames)
        real_send(frames)

    link.send = send  # type: ignore[method-assign]
    commands = iter([0.05] * cycles)
    loop = MasterLoop(master, lambda k, fb: next(commands), link, clock, cycles=cycles, startup_timeout=3.0)
    return loop, node, sent, clock


def test_startup_times_out_naming_what_it_waited_for() -> None:
    loop, _, sent, clock = _offline(_Deaf)
    with pytest.raises(DriveSilent, match=r"no drive heartbeat \(frame 0x701\) on bus '' within 3 s"):
        loop.run()
    assert clock.now() >= 3.0  # virtual time: the timeout took no wall time
    loop.stop()
    assert sent and all(f.arbitration_id == 0x710 for f in sent)  # heartbeats only: no stop for a stranger


def test_final_period_and_stop_sequence() -> None:
    loop, node, sent, _ = _offline(cycles=5)
    loop.run()
    loop.stop()
    codec = CanhilCodec()
    syncs = [codec.decode(f.arbitration_id, f.data).cycle for f in sent if f.arbitration_id == 0x080]
    assert syncs == [0, 1, 2, 3, 4, 5]  # one more SYNC than cycles: the last command gets its period
    assert node.period == 5 and loop.cycles_done == 5
    # the command of period k is applied over period k, the last one too
    node.trace.trim("t")  # the closing sample has no period of its own
    assert list(node.trace.column("applied")) == [pytest.approx(0.05, abs=1e-6)] * 5
    # the stop: Enable = 0, then Done (three times); the drive is disabled and its run ends
    cmd, *done = [codec.decode(f.arbitration_id, f.data) for f in sent[-4:]]
    assert cmd.enable is False and cmd.torque == 0.0
    assert [d.state for d in done] == [3, 3, 3]
    assert loop.link.drive.done and node.drive.applied() == (0.0, False)  # type: ignore[attr-defined]
