"""can-utils and python-can on the same vcan0: cansend/cangen -> python-can, python-can -> candump -L."""

from __future__ import annotations

import io
import os
import select
import shutil
import subprocess

import can
import pytest

pytestmark = [
    pytest.mark.vcan,
    pytest.mark.skipif(shutil.which("candump") is None, reason="can-utils not installed (apt-get install can-utils)"),
]

END = 0x7EF


def test_cansend_frames_reach_python_can(socketcan_bus, vcan_channel, recv_until):
    rx = socketcan_bus()
    cases = [
        ("123#DEADBEEF", 0x123, False, b"\xde\xad\xbe\xef", False),
        ("12345678#0102", 0x12345678, True, b"\x01\x02", False),
        ("7FF#", 0x7FF, False, b"", False),
        ("321#R", 0x321, False, b"", True),
    ]
    for spec, arb, ext, data, rtr in cases:
        subprocess.run(["cansend", vcan_channel, spec], check=True)
        msg = recv_until(rx, lambda m: True)
        assert (msg.arbitration_id, msg.is_extended_id, bytes(msg.data), msg.is_remote_frame) == (
            arb,
            ext,
            data,
            rtr,
        ), spec


def test_cangen_count_and_payloads(socketcan_bus, vcan_channel, recv_until):
    rx = socketcan_bus(can_filters=[{"can_id": 0x2A0, "can_mask": 0x7FF, "extended": False}])
    # -D i: incrementing payload; -L 8: 8 bytes; -n 10: exactly 10 frames; -g 1: 1 ms gap.
    subprocess.run(["cangen", vcan_channel, "-I", "2A0", "-L", "8", "-D", "i", "-n", "10", "-g", "1"], check=True)
    got = [recv_until(rx, lambda m: True) for _ in range(10)]
    assert [m.data[0] for m in got] == list(range(10))
    assert all(m.dlc == 8 for m in got)
    assert rx.recv(timeout=0.5) is None


def _start_candump(channel: str, tx: can.BusABC) -> tuple[subprocess.Popen[bytes], bytes]:
    """candump -L, and proof it listens: probe frames are sent until one shows up in its output."""
    dump = subprocess.Popen(["candump", "-L", channel], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert dump.stdout is not None
    buf = b""
    for _ in range(200):
        tx.send(can.Message(arbitration_id=0x7EE, data=b"probe", is_extended_id=False))
        if select.select([dump.stdout], [], [], 0.2)[0]:
            buf += os.read(dump.stdout.fileno(), 65536)
            if b"7EE#" in buf:
                return dump, buf
    dump.kill()
    pytest.fail("candump printed nothing for the probe frames")


def test_candump_log_of_python_can_frames_parses_back(socketcan_bus, vcan_channel):
    tx = socketcan_bus()
    sent = [
        can.Message(arbitration_id=0x100, data=bytes(range(8)), is_extended_id=False),
        can.Message(arbitration_id=0x200, data=b"\x00\xff", is_extended_id=False),
        can.Message(arbitration_id=0x1ABCDEF0, data=b"\x42", is_extended_id=True),
        can.Message(arbitration_id=0x55, data=b"", is_extended_id=False),
    ]
    dump, buf = _start_candump(vcan_channel, tx)
    try:
        for m in sent:
            tx.send(m)
        tx.send(can.Message(arbitration_id=END, is_extended_id=False))
        assert dump.stdout is not None
        while f"{END:03X}#".encode() not in buf:
            assert select.select([dump.stdout], [], [], 10)[0], "candump output stopped"
            chunk = os.read(dump.stdout.fileno(), 65536)
            assert chunk, "candump exited"
            buf += chunk
    finally:
        dump.terminate()
        dump.wait(timeout=10)
    lines = [ln for ln in buf.decode().splitlines() if ln.strip()]
    assert all(ln.split()[1] == vcan_channel for ln in lines)  # "(ts) vcan0 ID#DATA"
    # python-can's own reader of the candump -L format must give back exactly what was sent.
    parsed = list(can.io.CanutilsLogReader(io.StringIO("\n".join(lines) + "\n")))
    frames = [m for m in parsed if m.arbitration_id not in (0x7EE, END)]
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in frames] == [
        (m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in sent
    ]
