"""unixcan's one order: the wire lock every sender holds, and the tap that reads the wire record."""

from __future__ import annotations

import os
import threading
import time

import can
import pytest

from hil.bus import arbiter, unixcan
from hil.bus.arbiter import open_wire
from hil.bus.unixcan import UnixCanBus


def make(buses: list[UnixCanBus], **kw) -> UnixCanBus:
    bus = UnixCanBus("rig", **kw)
    buses.append(bus)
    return bus


def msg(sender: int, i: int) -> can.Message:
    return can.Message(arbitration_id=0x100 + sender, data=i.to_bytes(4, "little"))


def drain(bus: UnixCanBus) -> list[can.Message]:
    return list(iter(lambda: bus.recv(0), None))


def test_a_tap_that_does_not_read_for_thousands_of_frames_loses_none_and_nobody_waits(
    buses: list[UnixCanBus], monkeypatch: pytest.MonkeyPatch
) -> None:
    a, tap = make(buses), make(buses, tap=True)
    assert tap.path.endswith(".tap") and a.peers == []  # nobody sends to a tap's socket

    def no_waiting(*args: object) -> bool:
        raise AssertionError("send() waited for a receiver")

    monkeypatch.setattr(a, "_send_blocking", no_waiting)
    n = 5000  # the socket queue holds 10 (net.unix.max_dgram_qlen), a sender's backlog 256
    for i in range(n):
        a.send(msg(0, i))
    got = drain(tap)
    assert [int.from_bytes(m.data, "little") for m in got] == list(range(n))
    assert all(m.is_rx and m.channel == "rig" for m in got)
    assert tap.stats.rx_lost == 0 and a.stats.dropped_full == 0


def test_a_tap_more_than_the_record_behind_counts_exactly_what_it_missed(buses: list[UnixCanBus]) -> None:
    a, tap = make(buses), make(buses, tap=True)
    extra = 100
    for i in range(arbiter.SLOTS + extra):
        a.send(msg(0, i))
    got = [int.from_bytes(m.data, "little") for m in drain(tap)]
    assert got == list(range(extra, arbiter.SLOTS + extra))  # the newest SLOTS, in order
    assert tap.stats.rx_lost == extra


def test_two_senders_racing_are_one_order_at_the_tap_and_at_every_receiver(buses: list[UnixCanBus]) -> None:
    """Two threads send at once, round after round; the tap's record, each receiver's socket and the
    timestamps agree on one order (before the wire lock, each receiver saw its own interleaving)."""
    senders = [make(buses), make(buses)]
    receivers = [make(buses), make(buses)]
    tap = make(buses, tap=True)
    rounds, burst = 300, 4  # 2 x 4 frames in flight: below the 10 a socket queue holds, none is held
    got: list[list[tuple[int, int, float]]] = [[], []]
    barrier = threading.Barrier(4, timeout=20)

    def send(k: int) -> None:
        for r in range(rounds):
            for i in range(burst):
                senders[k].send(msg(k, r * burst + i))
            barrier.wait()

    def read(k: int) -> None:
        for _ in range(rounds):
            for _ in range(2 * burst):
                m = receivers[k].recv(5.0)
                assert m is not None
                got[k].append((m.arbitration_id, int.from_bytes(m.data, "little"), m.timestamp))
            barrier.wait()

    threads = [threading.Thread(target=f, args=(k,)) for f in (send, read) for k in (0, 1)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    n = rounds * burst
    on_tap = [(m.arbitration_id, int.from_bytes(m.data, "little"), m.timestamp) for m in drain(tap)]
    assert len(on_tap) == 2 * n and tap.stats.rx_lost == 0
    # (the senders never read: frames for each other are held and dropped, for them alone)
    assert all(not s._peers[r.path].backlog and not s._peers[r.path].lost for s in senders for r in receivers)
    stamps = [t for _, _, t in on_tap]
    assert stamps == sorted(stamps)  # the bus clock never runs backwards along the bus order
    for k in (0, 1):  # each sender's own frames in its order
        assert [i for a, i, _ in on_tap if a == 0x100 + k] == list(range(n))
    assert got[0] == on_tap and got[1] == on_tap  # every socket got the one order
    assert receivers[0].stats.rx_lost == receivers[1].stats.rx_lost == 0


def test_the_bus_is_one_frame_at_a_time_and_a_dead_holder_frees_it(root: str, buses: list[UnixCanBus]) -> None:
    a, tap = make(buses), make(buses, tap=True)
    other = open_wire(os.path.join(root, "rig"))  # another member in the middle of a frame
    done = threading.Event()
    t = threading.Thread(target=lambda: (a.send(msg(0, 1)), done.set()))
    t.start()
    assert not done.wait(0.2)  # the send waits for the wire
    other.close()  # like a member killed mid-frame: the kernel drops its lock
    assert done.wait(5.0)
    t.join()
    assert [int.from_bytes(m.data, "little") for m in drain(tap)] == [1]


def test_timestamps_never_fall_even_if_the_wall_clock_steps_back(
    buses: list[UnixCanBus], monkeypatch: pytest.MonkeyPatch
) -> None:
    a, tap = make(buses), make(buses, tap=True)
    a.send(msg(0, 0))
    now = time.time()
    monkeypatch.setattr(arbiter.time, "time", lambda: now - 3600.0)  # NTP stepped the clock back
    a.send(msg(0, 1))
    monkeypatch.undo()
    first, second = drain(tap)
    assert second.timestamp >= first.timestamp


def test_a_tap_is_listen_only_and_keeps_the_channel_until_it_leaves(root: str, buses: list[UnixCanBus]) -> None:
    a, tap = make(buses), make(buses, tap=True)
    with pytest.raises(can.CanOperationError, match="listen-only"):
        tap.send(msg(0, 0))
    with pytest.raises(NotImplementedError):
        tap.fileno()
    wire = os.path.join(root, "rig", arbiter.WIRE_NAME)
    a.shutdown()
    assert os.path.exists(wire)  # the tap is still on the channel
    b = make(buses)
    b.send(msg(1, 7))
    assert [int.from_bytes(m.data, "little") for m in drain(tap)] == [7]
    b.shutdown()
    tap.shutdown()
    assert not os.path.exists(os.path.join(root, "rig"))  # the last one out removed wire and directory


def test_a_tap_through_python_can_with_a_notifier(buses: list[UnixCanBus]) -> None:
    a = make(buses)
    tap = can.Bus(interface="unixcan", channel="rig", tap=True)
    buses.append(tap)  # type: ignore[arg-type]
    reader = can.BufferedReader()
    notifier = can.Notifier(tap, [reader], timeout=0.05)  # no fileno: python-can reads in a thread
    try:
        for i in range(20):
            a.send(msg(0, i))
        got = [reader.get_message(2.0) for _ in range(20)]
    finally:
        notifier.stop()
    assert [int.from_bytes(m.data, "little") for m in got if m] == list(range(20))


def test_tap_option_is_accepted_in_a_bus_spec() -> None:
    from hil.bus.spec import parse_bus_spec

    assert "tap" in unixcan.OPTIONS
    assert parse_bus_spec("unixcan:rig,tap=true").options == {"tap": True}


def test_a_channel_whose_members_were_all_killed_is_removed_by_the_next_join(
    root: str, buses: list[UnixCanBus]
) -> None:
    live = make(buses)  # channel "rig": alive, must stay
    dead = UnixCanBus("gone")
    dead.send(msg(0, 1))
    dead._rx.close()  # as after SIGKILL: the socket file and the wire file stay behind
    dead._wire.detach()
    gone = os.path.join(root, "gone")
    assert sorted(os.listdir(gone)) == sorted([os.path.basename(dead.path), arbiter.WIRE_NAME])
    UnixCanBus("other").shutdown()  # any join sweeps the root
    assert not os.path.exists(gone)
    assert os.path.exists(live.path) and os.path.exists(os.path.join(root, "rig", arbiter.WIRE_NAME))
