"""Fixtures of the vcan tier: real SocketCAN on vcan0 (native kernel or the user-mode Linux guest).

Outside `./dev test` / `hil vcan exec` there is usually no vcan0: the tests skip then, with the command
to run them. The test runner sets CANHIL_REQUIRE_VCAN=1 so that a missing vcan0 fails instead.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator

import can
import pytest

CHANNEL = os.environ.get("CANHIL_VCAN", "vcan0")
# Generous receive deadline: it only guards against hanging, it is never a timing assertion.
RECV_TIMEOUT = 10.0


def _vcan_missing_reason() -> str | None:
    if not hasattr(can, "Bus"):
        return "python-can missing"
    if not os.path.exists(f"/sys/class/net/{CHANNEL}"):
        return f"no {CHANNEL} here; run this tier with `./dev test` or `hil vcan exec -- pytest -m vcan`"
    return None


@pytest.fixture(scope="session")
def vcan_channel() -> str:
    """The vcan interface name; skips (or fails under the test runner) when it does not exist."""
    reason = _vcan_missing_reason()
    if reason:
        if os.environ.get("CANHIL_REQUIRE_VCAN") == "1":
            pytest.fail(reason)
        pytest.skip(reason)
    return CHANNEL


@pytest.fixture
def socketcan_bus(vcan_channel: str) -> Iterator[Callable[..., can.BusABC]]:
    """Factory for python-can socketcan buses on vcan0; every bus it made is shut down afterwards."""
    buses: list[can.BusABC] = []

    def make(**kwargs: object) -> can.BusABC:
        bus = can.Bus(interface="socketcan", channel=vcan_channel, **kwargs)
        buses.append(bus)
        return bus

    yield make
    for bus in buses:
        bus.shutdown()


def _recv_until(bus: can.BusABC, pred: Callable[[can.Message], bool], timeout: float = RECV_TIMEOUT) -> can.Message:
    end = time.monotonic() + timeout
    while (left := end - time.monotonic()) > 0:
        msg = bus.recv(timeout=left)
        if msg is not None and pred(msg):
            return msg
    pytest.fail(f"no matching frame within {timeout} s")


def _until_end(bus: can.BusABC, end_id: int, timeout: float = RECV_TIMEOUT) -> list[can.Message]:
    out = []
    while True:
        msg = _recv_until(bus, lambda m: True, timeout)
        if msg.arbitration_id == end_id and not msg.is_error_frame:
            return out
        out.append(msg)


def _drain(bus: can.BusABC, quiet: float = 0.3) -> list[can.Message]:
    out = []
    while (msg := bus.recv(timeout=quiet)) is not None:
        out.append(msg)
    return out


@pytest.fixture
def recv_until() -> Callable[..., can.Message]:
    """recv_until(bus, pred, timeout=10): the first received frame matching PRED; fails if none comes."""
    return _recv_until


@pytest.fixture
def until_end() -> Callable[..., list[can.Message]]:
    """until_end(bus, end_id): the frames received before the sentinel frame END_ID (not included)."""
    return _until_end


@pytest.fixture
def drain() -> Callable[..., list[can.Message]]:
    """drain(bus, quiet=0.3): every frame received until the bus has been quiet for QUIET seconds.

    Only for "nothing more arrives" checks; where possible end a sequence with a sentinel frame.
    """
    return _drain
