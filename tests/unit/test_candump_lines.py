"""The bus logger's batch path (unixcan's wire record as fields, hil.log.candump) writes the very text
python-can's CanutilsLogWriter writes for the same frames read one by one through a tap."""

from __future__ import annotations

import io
import shutil
import tempfile
from collections.abc import Iterator

import can
import pytest

from hil.bus import arbiter, unixcan
from hil.bus.unixcan import UnixCanBus
from hil.log.candump import write_frames
from hil.run.runner import BusMonitor

FRAMES = [
    can.Message(arbitration_id=0x080, is_extended_id=False, data=bytes([1, 0, 0, 0])),
    can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(range(8))),
    can.Message(arbitration_id=0x000, is_extended_id=False, data=b""),
    can.Message(arbitration_id=0x1ABCDEF0, is_extended_id=True, data=b"\xde\xad\xbe\xef"),
    can.Message(arbitration_id=0x321, is_extended_id=False, is_remote_frame=True, dlc=4),
    can.Message(arbitration_id=0x1234567, is_extended_id=True, is_remote_frame=True, dlc=0),
    can.Message(arbitration_id=0x004, is_extended_id=False, is_error_frame=True, data=bytes([0, 4, 0, 0])),
    can.Message(
        arbitration_id=0x100, is_fd=True, data=bytes(range(64)), bitrate_switch=True, error_state_indicator=True
    ),
    can.Message(arbitration_id=0x1FFFFFFF, is_extended_id=True, is_fd=True, data=bytes(range(12))),
    can.Message(arbitration_id=0x101, is_extended_id=False, is_fd=True, data=b"\x01", bitrate_switch=True),
]


@pytest.fixture
def root(monkeypatch: pytest.MonkeyPatch) -> Iterator[str]:
    path = tempfile.mkdtemp(prefix="cd")  # short: AF_UNIX paths must stay under 108 bytes
    monkeypatch.setenv(unixcan.ENV_DIR, path)
    yield path
    shutil.rmtree(path, ignore_errors=True)


@pytest.mark.parametrize("channel", ["rig", "7"])
@pytest.mark.parametrize("fd", [True, False])
def test_batch_lines_are_the_writers_lines(root: str, channel: str, fd: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    sender = UnixCanBus(channel, fd=True)
    one, batch = UnixCanBus(channel, tap=True, fd=fd), UnixCanBus(channel, tap=True, fd=fd)
    try:
        now = arbiter.time.time()
        for i, msg in enumerate(FRAMES * 3):
            if i == 5:  # a stamp below the first frame's: python-can logs the first one's instead
                with monkeypatch.context() as patch:
                    patch.setattr(arbiter.time, "time", lambda: now - 10.0)
                    wire = sender._wire
                    with wire.held():  # the wire's clock never falls: set the floor back for this test
                        seq, _ = wire.stamp()
                        arbiter._SEQ_TS.pack_into(wire._map, arbiter._SEQ_OFFSET, seq, 0.0)
                    sender.send(msg)
                continue
            sender.send(msg)
        by_message, by_fields = io.StringIO(), io.StringIO()
        w1, w2 = can.CanutilsLogWriter(by_message, channel="x"), can.CanutilsLogWriter(by_fields, channel="x")
        for msg in iter(lambda: one.recv(0.05), None):  # (recv(0) gives up at a frame a bus ignores)
            w1.on_message_received(msg)
        frames = batch.recv_record(0.5)
        assert len(frames) == sum(1 for m in FRAMES * 3 if fd or not m.is_fd)  # a classical tap ignores FD
        assert write_frames(w2, frames, channel) == len(frames)
        assert by_fields.getvalue() == by_message.getvalue()
        assert batch.recv_record(0.0) == [] and batch.stats.rx_ignored == one.stats.rx_ignored
    finally:
        for bus in (sender, one, batch):
            bus.shutdown()


def test_the_bus_monitor_logs_every_frame_in_bus_order(root: str, tmp_path) -> None:  # type: ignore[no-untyped-def]
    monitor = BusMonitor("unixcan:rig", tmp_path / "bus.log")
    monitor.start()
    sender = UnixCanBus("rig")
    try:
        for i in range(5000):
            sender.send(can.Message(arbitration_id=0x80 + i % 3, is_extended_id=False, data=i.to_bytes(4, "little")))
    finally:
        sender.shutdown()
        monitor.stop()
    lines = (tmp_path / "bus.log").read_text().splitlines()
    assert monitor.frames == len(lines) == 5000 and monitor.lost == 0 and monitor.error is None
    assert [int.from_bytes(bytes.fromhex(line.split("#")[1].split()[0]), "little") for line in lines] == list(
        range(5000)
    )
