"""unixcan in one process: several bus instances on one channel behave like SocketCAN sockets on vcan."""

from __future__ import annotations

import os
import select
import socket
import threading
import time

import can
import pytest
from can.interfaces.socketcan.socketcan import build_can_frame, dissect_can_frame

from hil.bus import unixcan
from hil.bus.arbiter import open_wire
from hil.bus.unixcan import UnixCanBus, UnixCanError
from hil.wire.profile import Frame


def make(buses: list[UnixCanBus], channel: str = "rig", **kw) -> UnixCanBus:
    bus = UnixCanBus(channel, **kw)
    buses.append(bus)
    return bus


def test_broadcast_reaches_all_others_but_not_the_sender(buses: list[UnixCanBus]) -> None:
    a, b, c = make(buses), make(buses), make(buses)
    a.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01\x02"))
    for bus in (b, c):
        rx = bus.recv(1.0)
        assert rx is not None
        assert (rx.arbitration_id, bytes(rx.data), rx.is_rx, rx.channel) == (0x123, b"\x01\x02", True, "rig")
    assert a.recv(0.05) is None
    assert a.stats.delivered == 2


def test_channels_are_separate(buses: list[UnixCanBus]) -> None:
    a, other = make(buses, "rig"), make(buses, "other")
    a.send(can.Message(arbitration_id=1, is_extended_id=False))
    assert other.recv(0.05) is None


def test_receive_own_messages(buses: list[UnixCanBus]) -> None:
    a, b = make(buses, receive_own_messages=True), make(buses)
    a.send(can.Message(arbitration_id=0x42, is_extended_id=False, data=b"x"))
    own = a.recv(1.0)
    assert own is not None and own.arbitration_id == 0x42 and own.is_rx is False
    other = b.recv(1.0)
    assert other is not None and other.is_rx is True
    assert abs(own.timestamp - other.timestamp) < 1e-9  # one frame on the wire, one timestamp


def test_filters_match_like_python_can(buses: list[UnixCanBus]) -> None:
    a = make(buses)
    b = make(buses, can_filters=[{"can_id": 0x100, "can_mask": 0x7F0, "extended": False}])
    sent = [
        can.Message(arbitration_id=0x105, is_extended_id=False),
        can.Message(arbitration_id=0x205, is_extended_id=False),
        can.Message(arbitration_id=0x105, is_extended_id=True),
        can.Message(arbitration_id=0x10F, is_extended_id=False, data=b"z"),
    ]
    for m in sent:
        a.send(m)
    got = [(m.arbitration_id, m.is_extended_id) for m in iter(lambda: b.recv(0.05), None)]
    assert got == [(0x105, False), (0x10F, False)]
    b.set_filters(None)
    a.send(can.Message(arbitration_id=0x205, is_extended_id=False))
    assert b.recv(1.0) is not None


def test_error_frames_bypass_id_filters_unless_ignored(buses: list[UnixCanBus]) -> None:
    a = make(buses)
    b = make(buses, can_filters=[{"can_id": 0x100, "can_mask": 0x7FF}])
    c = make(buses, ignore_rx_error_frames=True)
    a.send(can.Message(arbitration_id=0x4, is_error_frame=True, is_extended_id=False, data=bytes(8)))
    rx = b.recv(1.0)
    assert rx is not None and rx.is_error_frame
    assert c.recv(0.05) is None


FRAMES = [
    can.Message(arbitration_id=0x7FF, is_extended_id=False, data=bytes(range(8))),
    can.Message(arbitration_id=0x000, is_extended_id=False, data=b""),
    can.Message(arbitration_id=0x1ABCDEF0, is_extended_id=True, data=b"\xde\xad\xbe\xef"),
    can.Message(arbitration_id=0x321, is_extended_id=False, is_remote_frame=True, dlc=4),
    can.Message(arbitration_id=0x1234567, is_extended_id=True, is_remote_frame=True, dlc=0),
    can.Message(arbitration_id=0x7FF, is_extended_id=False, dlc=12, data=bytes(range(8))),  # len8_dlc
    can.Message(arbitration_id=0x004, is_extended_id=False, is_error_frame=True, data=bytes([0, 4, 0, 0])),
    can.Message(
        arbitration_id=0x100,
        is_extended_id=False,
        is_fd=True,
        data=bytes(range(64)),
        bitrate_switch=True,
        error_state_indicator=True,
    ),
    can.Message(arbitration_id=0x1FFFFFFF, is_extended_id=True, is_fd=True, data=bytes(range(12))),
    can.Message(arbitration_id=0x101, is_extended_id=False, is_fd=True, data=b"\x01"),
]


@pytest.mark.parametrize("msg", FRAMES, ids=lambda m: str(m)[40:80].strip())
def test_frames_round_trip_exactly(buses: list[UnixCanBus], msg: can.Message) -> None:
    a, b = make(buses, fd=True), make(buses, fd=True)
    before = time.time()
    a.send(msg)
    rx = b.recv(1.0)
    assert rx is not None
    assert msg.equals(rx, timestamp_delta=None, check_channel=False), f"sent {msg}\n got {rx}"
    assert before <= rx.timestamp <= time.time()


def _frame(msg: can.Message) -> Frame:
    return Frame(
        msg.arbitration_id,
        b"" if msg.is_remote_frame else bytes(msg.data),
        msg.is_extended_id,
        msg.is_remote_frame,
        msg.dlc if msg.is_remote_frame else None,
        msg.is_fd,
    )


# what a node's Frame can say: no error frames, no FD flags, no len8_dlc
LOOP_FRAMES = [
    m
    for m in FRAMES
    if not (m.is_error_frame or m.bitrate_switch or m.error_state_indicator) and (m.is_remote_frame or m.dlc <= 8)
]


@pytest.mark.parametrize("msg", LOOP_FRAMES, ids=lambda m: str(m)[40:80].strip())
def test_send_frames_and_recv_data_carry_what_send_and_recv_carry(buses: list[UnixCanBus], msg: can.Message) -> None:
    """The loop's path without can.Message: the same datagram on the wire (the record keeps it with
    its stamp), the same fields out, for every kind of frame a node sends."""
    a, b = make(buses, fd=True), make(buses, fd=True)
    a.send(msg)
    a.send_frames([_frame(msg)])
    with a._wire.held():
        first, second = a._wire.before(a._wire.head(), 0.0)[-2:]  # type: ignore[index]
    assert first[:-16] == second[:-16]  # the trailers differ in the stamp only
    via_recv, via_data = b.recv(1.0), b.recv_data(1.0)
    assert via_recv is not None and via_data is not None
    assert via_data == (
        via_recv.arbitration_id,
        b"" if via_recv.is_remote_frame else bytes(via_recv.data),
        via_recv.is_extended_id,
        via_recv.is_remote_frame,
        via_recv.dlc,
        via_recv.is_fd,
        via_recv.is_error_frame,
    )
    assert b.stats.received == 2


def test_frames_sent_together_are_one_after_the_other_on_the_wire(buses: list[UnixCanBus]) -> None:
    a, b, c = make(buses), make(buses), make(buses)
    tap = make(buses, tap=True)
    a.send_frames([Frame(0x10, b"\x01"), Frame(0x11, b"\x02"), Frame(0x12, b"\x03", is_remote_frame=False)])
    c.send_frames([Frame(0x20, b"\x04")])
    want = [0x10, 0x11, 0x12, 0x20]
    assert [m.arbitration_id for m in iter(lambda: tap.recv(0), None)] == want
    assert [m.arbitration_id for m in iter(lambda: b.recv(0), None)] == want
    assert a.stats.sent == 3 and a.stats.delivered == 6  # to b and c, the tap reads the record


def test_recv_data_skips_what_recv_skips_and_counts_it(buses: list[UnixCanBus]) -> None:
    a, b = make(buses, fd=True), make(buses, ignore_rx_error_frames=True)
    a.send(can.Message(arbitration_id=1, is_fd=True, data=b"12345678"))  # a classical bus ignores FD
    a.send(can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(4)))  # ignored error frame
    a.send_frames([Frame(2, b"\x01")])
    assert b.recv_data(1.0) == (2, b"\x01", False, False, 1, False, False)
    assert b.recv_data(0.0) is None
    assert b.stats.rx_ignored == 1
    c = make(buses)
    c.set_filters([{"can_id": 3, "can_mask": 0x7FF, "extended": False}])
    a.send_frames([Frame(2, b""), Frame(3, b"\x03")])
    assert c.recv_data(1.0) == (3, b"\x03", False, False, 1, False, False)  # id filters apply too


def test_fd_payload_is_padded_to_a_valid_length_like_socketcan(buses: list[UnixCanBus]) -> None:
    a, b = make(buses, fd=True), make(buses, fd=True)
    a.send(can.Message(arbitration_id=1, is_extended_id=False, is_fd=True, data=bytes([9] * 13)))
    rx = b.recv(1.0)
    assert rx is not None and rx.dlc == 16 and bytes(rx.data) == bytes([9] * 13) + bytes(3)


def _raw_member(directory: str) -> socket.socket:
    """A plain AF_UNIX socket posing as a member, to see the datagrams as any C program would. It joins
    as members do: bound under the wire lock, then the membership counter moved (senders list again)."""
    os.makedirs(directory, mode=0o700, exist_ok=True)
    wire = open_wire(directory)
    try:
        raw = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        raw.bind(os.path.join(directory, "raw-member.sock"))
        wire.membership_changed()
    finally:
        wire.close()
    return raw


@pytest.mark.parametrize("msg", FRAMES, ids=lambda m: str(m)[40:80].strip())
def test_wire_layout_is_linux_can_frame(root: str, buses: list[UnixCanBus], msg: can.Message) -> None:
    raw = _raw_member(os.path.join(root, "rig"))
    try:
        make(buses, fd=True).send(msg)
        datagram = raw.recv(256)
    finally:
        raw.close()
    frame = datagram[: len(datagram) - 16]
    ref = build_can_frame(msg)
    assert len(frame) == len(ref) == (72 if msg.is_fd else 16)
    # can_id, len, flags and data as SocketCAN writes them; byte 7 is len8_dlc / reserved
    assert frame[:7] == ref[:7] and frame[8:] == ref[8:]
    assert dissect_can_frame(frame)[:3] == dissect_can_frame(ref)[:3]


def test_fd_frames_are_ignored_by_a_classical_bus_and_refused_on_send(buses: list[UnixCanBus]) -> None:
    a, b = make(buses, fd=True), make(buses)
    a.send(can.Message(arbitration_id=1, is_fd=True, data=b"12345678"))
    a.send(can.Message(arbitration_id=2, data=b"1"))
    rx = b.recv(1.0)
    assert rx is not None and rx.arbitration_id == 2 and b.recv(0.05) is None
    assert b.stats.rx_ignored == 1
    with pytest.raises(can.CanOperationError, match="fd=False"):
        b.send(can.Message(arbitration_id=1, is_fd=True, data=b"1"))
    with pytest.raises(can.CanOperationError, match="9 bytes > 8"):
        b.send(can.Message(arbitration_id=1, data=bytes(9)))


def test_ordering_and_no_loss_over_10k_frames(buses: list[UnixCanBus]) -> None:
    a, b = make(buses, peer_timeout=0.5), make(buses)  # a sender that asks to wait rather than drop
    n = 10_000
    got: list[int] = []

    def reader() -> None:
        while len(got) < n:
            m = b.recv(2.0)
            if m is None:
                return
            got.append(int.from_bytes(m.data[:4], "little"))

    t = threading.Thread(target=reader)
    t.start()
    for i in range(n):
        a.send(can.Message(arbitration_id=0x10, data=i.to_bytes(4, "little")))
    t.join(10)
    assert got == list(range(n))
    assert a.stats.dropped_full == 0 and b.stats.rx_lost == 0


def test_frames_sent_together_to_a_sender_that_waits_keep_their_order(buses: list[UnixCanBus]) -> None:
    """peer_timeout: a batch whose first frame must wait for a full receiver does not overtake it."""
    a, b = make(buses, peer_timeout=0.5), make(buses)
    n = 3000
    got: list[int] = []

    def reader() -> None:
        while len(got) < n:
            m = b.recv(2.0)
            if m is None:
                return
            got.append(int.from_bytes(m.data[:4], "little"))

    t = threading.Thread(target=reader)
    t.start()
    for i in range(0, n, 3):
        a.send_frames([Frame(0x10, j.to_bytes(4, "little")) for j in range(i, i + 3)])
    t.join(10)
    assert got == list(range(n))
    assert a.stats.dropped_full == 0 and b.stats.rx_lost == 0


def test_full_queue_drops_and_counts_then_reports_loss(buses: list[UnixCanBus]) -> None:
    a, b = make(buses, peer_timeout=0.01), make(buses)
    for i in range(100):  # nobody reads b: its queue (net.unix.max_dgram_qlen) fills up
        a.send(can.Message(arbitration_id=0x10, data=i.to_bytes(4, "little")))
    dropped = a.stats.dropped_full
    assert dropped > 0
    got = [int.from_bytes(m.data, "little") for m in iter(lambda: b.recv(0.05), None)]
    assert got == list(range(len(got)))  # what was queued arrives in order
    assert len(got) + dropped == 100
    a.send(can.Message(arbitration_id=0x10, data=b"next"))  # b reads again: delivery resumes
    rx = b.recv(1.0)
    assert rx is not None and bytes(rx.data) == b"next"
    assert b.stats.rx_lost == dropped  # the receiver learns how many it missed


def test_drop_when_full_member_is_never_waited_for(buses: list[UnixCanBus]) -> None:
    # peer_timeout is huge: if the sender waited for the monitor at all, this test would hang
    a, monitor = make(buses, peer_timeout=3600), make(buses, drop_when_full=True)
    assert monitor.path.endswith(".drop.sock")
    for i in range(50):
        a.send(can.Message(arbitration_id=0x10, data=i.to_bytes(4, "little")))
    got = [int.from_bytes(m.data, "little") for m in iter(lambda: monitor.recv(0.05), None)]
    assert got == list(range(len(got))) and len(got) + a.stats.dropped_full == 50


def test_sending_with_no_other_member_succeeds(buses: list[UnixCanBus]) -> None:
    lonely = make(buses)
    lonely.send(can.Message(arbitration_id=1))
    assert lonely.stats.sent == 1 and lonely.stats.delivered == 0


def test_join_is_seen_even_if_directory_mtime_did_not_change(root: str, buses: list[UnixCanBus]) -> None:
    a = make(buses)
    a.send(can.Message(arbitration_id=1))  # a has listed the (empty) channel
    directory = os.path.join(root, "rig")
    st = os.stat(directory)
    b = make(buses)
    # coarse mtime: a join in the same tick leaves mtime unchanged; simulate that
    os.utime(directory, ns=(st.st_atime_ns, st.st_mtime_ns))
    a.send(can.Message(arbitration_id=2))
    rx = b.recv(1.0)
    assert rx is not None and rx.arbitration_id == 2


def test_members_that_leave_are_forgotten(buses: list[UnixCanBus]) -> None:
    a, b = make(buses), make(buses)
    a.send(can.Message(arbitration_id=1))
    assert a.peers == [b.path]
    b.shutdown()
    a.send(can.Message(arbitration_id=2))
    assert a.peers == []


def test_stale_socket_of_a_dead_process_is_removed(root: str, buses: list[UnixCanBus]) -> None:
    directory = os.path.join(root, "rig")
    dead = _raw_member(directory)
    dead_path = dead.getsockname()
    dead.close()  # file stays behind, as after SIGKILL
    a = make(buses)  # prunes at join
    assert not os.path.exists(dead_path) and a.stats.stale_removed == 1
    dead = _raw_member(directory)
    dead.close()
    a.send(can.Message(arbitration_id=1))  # and on ECONNREFUSED while sending
    assert not os.path.exists(dead_path)
    assert a.peers == []


def test_shutdown_removes_socket_file_and_empty_directory(root: str) -> None:
    a, b = UnixCanBus("rig"), UnixCanBus("rig")
    assert os.path.exists(a.path) and os.path.exists(b.path)
    a.shutdown()
    assert not os.path.exists(a.path) and os.path.isdir(b.directory)
    a.shutdown()  # idempotent
    b.shutdown()
    assert not os.path.exists(b.directory)
    with pytest.raises(can.CanOperationError, match="shut down"):
        b.send(can.Message(arbitration_id=1))


def test_fileno_works_with_select_and_notifier(buses: list[UnixCanBus]) -> None:
    a, b = make(buses), make(buses)
    a.send(can.Message(arbitration_id=7))
    ready, _, _ = select.select([b.fileno()], [], [], 1.0)
    assert ready == [b.fileno()]
    assert b.recv(0) is not None
    reader = can.BufferedReader()
    notifier = can.Notifier(b, [reader], timeout=0.05)
    try:
        for i in range(5):
            a.send(can.Message(arbitration_id=i))
        got = [reader.get_message(1.0) for _ in range(5)]
    finally:
        notifier.stop()
    assert [m.arbitration_id for m in got if m] == list(range(5))


def test_opens_through_python_can_entry_point(buses: list[UnixCanBus]) -> None:
    a = can.Bus(interface="unixcan", channel="rig")
    b = can.Bus(interface="unixcan", channel="rig", bitrate=500000, single_handle=True)  # ignored
    buses += [a, b]
    assert isinstance(a, UnixCanBus)
    a.send(can.Message(arbitration_id=3))
    assert b.recv(1.0) is not None
    assert {"interface": "unixcan", "channel": "rig"} in UnixCanBus._detect_available_configs()


@pytest.mark.parametrize("channel", ["", "a/b", "..", ".hidden", "-x", "x" * 33, "sp ace", None, 1.5, True])
def test_bad_channel_names_the_value(root: str, channel: object) -> None:
    with pytest.raises(ValueError, match="unixcan channel"):
        UnixCanBus(channel)


def test_int_channel_and_bad_peer_timeout(root: str) -> None:
    bus = UnixCanBus(0)
    assert bus.channel == "0"
    bus.shutdown()
    with pytest.raises(ValueError, match="peer_timeout"):
        UnixCanBus("rig", peer_timeout=-1)


def test_too_long_socket_path_is_explained(monkeypatch: pytest.MonkeyPatch, root: str) -> None:
    monkeypatch.setenv(unixcan.ENV_DIR, os.path.join(root, "d" * 100))
    with pytest.raises(UnixCanError, match="longer than AF_UNIX allows"):
        UnixCanBus("rig")


def test_a_member_that_never_reads_holds_up_nobody(buses: list[UnixCanBus], monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 15 item 11: a send-only tool on the channel (it never reads) used to make every sender
    wait for it; now its frames are held, then dropped and counted for it alone, and nobody waits."""
    a, b, silent = make(buses), make(buses), make(buses)

    def no_waiting(*args: object) -> bool:
        raise AssertionError("send() waited for a full receiver")

    monkeypatch.setattr(a, "_send_blocking", no_waiting)
    n = 2000
    got = []
    for i in range(n):
        a.send(can.Message(arbitration_id=0x10, data=i.to_bytes(4, "little")))
        m = b.recv(5.0)
        assert m is not None, f"frame {i} did not arrive"
        got.append(int.from_bytes(m.data, "little"))
    assert got == list(range(n))  # the reading member lost nothing
    with a._tx_lock:  # a's backlog flusher would hand held frames over as the drain below makes room
        held = len(a._peers[silent.path].backlog)
        assert held == unixcan.BACKLOG
        queued = [int.from_bytes(m.data, "little") for m in iter(lambda: silent.recv(0), None)]
    assert a.stats.dropped_full == n - len(queued) - held > 0  # the rest: dropped for it alone, counted
    assert queued == list(range(len(queued)))
    monkeypatch.undo()  # shutdown may wait (bounded) for the held frames


def test_a_slow_reader_gets_its_held_frames_late_and_in_order(buses: list[UnixCanBus]) -> None:
    a, slow = make(buses), make(buses)
    n = 200  # more than the socket queue, less than the backlog
    for i in range(n):
        a.send(can.Message(arbitration_id=0x10, data=i.to_bytes(4, "little")))
    assert a.stats.dropped_full == 0
    got = []
    while len(got) < n:
        m = slow.recv(0.5)
        if m is None:
            a.flush_tx_buffer()  # what a later send or receive of the sender does as well
            continue
        got.append(int.from_bytes(m.data, "little"))
    assert got == list(range(n)) and slow.stats.rx_lost == 0


def test_channel_directory_of_another_mode_is_refused(root: str) -> None:
    """Issue 15 item 10: the channel sub-directory was not checked, only the root."""
    channel_dir = os.path.join(root, "open")
    os.mkdir(channel_dir)
    os.chmod(channel_dir, 0o777)
    with pytest.raises(UnixCanError, match=r"mode 0777: others may write to it"):
        UnixCanBus("open")
    os.chmod(channel_dir, 0o700)
    os.rmdir(channel_dir)
    os.symlink(root, channel_dir)  # a symlink planted where the channel directory goes
    with pytest.raises(UnixCanError, match="not a directory"):
        UnixCanBus("open")
