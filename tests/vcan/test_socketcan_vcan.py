"""python-can's socketcan interface on a real vcan0: filters, echo, two processes, error frames, BCM.

Counts and contents only: timing inside the user-mode Linux guest (CANHIL_IN_UML=1) is not representative.
"""

from __future__ import annotations

import subprocess
import sys
import textwrap

import can
import pytest

pytestmark = pytest.mark.vcan

END = 0x7EF  # sentinel id: "everything before me has been sent"


def frame(arbitration_id: int, data: bytes = b"", **kw: object) -> can.Message:
    return can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=arbitration_id > 0x7FF, **kw)


def test_kernel_filters_pass_only_matching_ids(socketcan_bus, until_end):
    tx = socketcan_bus()
    rx = socketcan_bus(
        can_filters=[
            {"can_id": 0x120, "can_mask": 0x7F0, "extended": False},  # 0x120..0x12F
            {"can_id": END, "can_mask": 0x7FF, "extended": False},
        ]
    )
    assert rx._is_filtered  # the filter went into the kernel, not python-can's software fallback
    ids = [0x100, 0x120, 0x12F, 0x130, 0x7FF, 0x121]
    for i in ids:
        tx.send(frame(i, bytes([i & 0xFF])))
    tx.send(frame(END))
    assert [m.arbitration_id for m in until_end(rx, END)] == [0x120, 0x12F, 0x121]


def test_extended_and_standard_ids_are_distinct_to_filters(socketcan_bus, until_end):
    tx = socketcan_bus()
    rx = socketcan_bus(
        can_filters=[
            {"can_id": 0x123, "can_mask": 0x1FFFFFFF, "extended": True},
            {"can_id": END, "can_mask": 0x7FF, "extended": False},
        ]
    )
    tx.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01"))
    tx.send(can.Message(arbitration_id=0x123, is_extended_id=True, data=b"\x02"))
    tx.send(frame(END))
    got = until_end(rx, END)
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got] == [(0x123, True, b"\x02")]


@pytest.mark.parametrize("own", [True, False])
def test_receive_own_messages(socketcan_bus, recv_until, until_end, own):
    me = socketcan_bus(receive_own_messages=own)
    peer = socketcan_bus()
    me.send(frame(0x321, b"\xca\xfe"))
    # The peer always sees it (local loopback); a marker from the peer ends what `me` may receive.
    assert bytes(recv_until(peer, lambda m: m.arbitration_id == 0x321).data) == b"\xca\xfe"
    peer.send(frame(END))
    assert [m.arbitration_id for m in until_end(me, END)] == ([0x321] if own else [])


CHILD = textwrap.dedent(
    """
    import sys, can
    bus = can.Bus(interface="socketcan", channel=sys.argv[1],
                  can_filters=[{"can_id": 0x101, "can_mask": 0x7FF, "extended": False}])
    bus.send(can.Message(arbitration_id=0x7F0, data=b"ready", is_extended_id=False))
    n = 0
    while n < int(sys.argv[2]):
        msg = bus.recv(timeout=30)
        if msg is None:
            sys.exit("child: no request within 30 s")
        # echo: the payload with every byte + 1, under the reply id
        bus.send(can.Message(arbitration_id=0x102, data=bytes((b + 1) & 0xFF for b in msg.data),
                             is_extended_id=False))
        n += 1
    bus.shutdown()
    """
)


def test_two_processes_exchange_frames(socketcan_bus, vcan_channel, recv_until):
    rounds = 25
    bus = socketcan_bus(can_filters=[{"can_id": 0x100, "can_mask": 0x700, "extended": False}])  # 0x1xx
    bus2 = socketcan_bus(can_filters=[{"can_id": 0x7F0, "can_mask": 0x7FF, "extended": False}])
    child = subprocess.Popen([sys.executable, "-c", CHILD, vcan_channel, str(rounds)])
    try:
        assert bytes(recv_until(bus2, lambda m: m.arbitration_id == 0x7F0, timeout=60).data) == b"ready"
        for k in range(rounds):
            payload = bytes([k, 255 - k, 7])
            bus.send(frame(0x101, payload))
            reply = recv_until(bus, lambda m: m.arbitration_id == 0x102)
            assert bytes(reply.data) == bytes((b + 1) & 0xFF for b in payload)
        assert child.wait(timeout=60) == 0
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()


def test_error_frames_pass_through_vcan(socketcan_bus, until_end):
    tx = socketcan_bus()
    rx = socketcan_bus()  # python-can enables error frames by default
    rx_ignoring = socketcan_bus(ignore_rx_error_frames=True)
    # CAN_ERR_CRTL (0x004) with "RX passive" in data[1]: vcan does not interpret it, it forwards it.
    err = can.Message(arbitration_id=0x004, data=bytes([0, 0x10, 0, 0, 0, 0, 0, 0]), is_error_frame=True)
    tx.send(err)
    tx.send(frame(END))
    got = until_end(rx, END)
    assert [(m.is_error_frame, m.arbitration_id, bytes(m.data)) for m in got] == [(True, 0x004, bytes(err.data))]
    assert until_end(rx_ignoring, END) == []


def test_remote_frames(socketcan_bus, recv_until):
    tx, rx = socketcan_bus(), socketcan_bus()
    tx.send(can.Message(arbitration_id=0x7FF, is_remote_frame=True, dlc=4, is_extended_id=False))
    got = recv_until(rx, lambda m: m.arbitration_id == 0x7FF)
    assert got.is_remote_frame and got.dlc == 4


def test_bcm_periodic_with_duration_sends_exact_count(socketcan_bus, recv_until, drain):
    tx = socketcan_bus()
    rx = socketcan_bus(can_filters=[{"can_id": 0x1A0, "can_mask": 0x7FF, "extended": False}])
    task = tx.send_periodic(frame(0x1A0, b"\x11\x22"), period=0.01, duration=0.2)
    assert isinstance(task, can.interfaces.socketcan.CyclicSendTask)  # kernel BCM, not a Python thread
    # python-can programs the BCM with count = int(duration / period) = 20 frames, then it stops.
    got = [recv_until(rx, lambda m: True) for _ in range(20)]
    assert all(bytes(m.data) == b"\x11\x22" for m in got)
    assert drain(rx, quiet=0.5) == []  # no 21st frame


def test_bcm_periodic_modify_and_stop(socketcan_bus, recv_until, drain):
    tx = socketcan_bus()
    rx = socketcan_bus(can_filters=[{"can_id": 0x1B0, "can_mask": 0x7FF, "extended": False}])
    task = tx.send_periodic(frame(0x1B0, b"\x01"), period=0.005)
    for _ in range(5):
        assert bytes(recv_until(rx, lambda m: True).data) == b"\x01"
    task.modify_data(frame(0x1B0, b"\x02"))
    recv_until(rx, lambda m: bytes(m.data) == b"\x02")
    for _ in range(5):
        assert bytes(recv_until(rx, lambda m: True).data) == b"\x02"
    task.stop()
    drain(rx)  # what was already queued when the task stopped
    assert drain(rx) == []  # and nothing after
