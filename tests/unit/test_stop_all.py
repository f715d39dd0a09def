"""hil run stops a variant's nodes together: each stop signal reaches all of them in one delivery."""

from __future__ import annotations

import signal

import pytest

from hil.run import runner
from hil.run.runner import _stop_all


class Clock:
    """A virtual clock for the graces between signals (sleep moves it on)."""

    def __init__(self) -> None:
        self.now = 0.0

    def monotonic(self) -> float:
        return self.now

    def sleep(self, s: float) -> None:
        self.now += s


class Node:
    """A node process that leaves on the signal in ``leaves_on`` (None: never, until SIGKILL)."""

    def __init__(self, leaves_on: int | None) -> None:
        self.leaves_on = leaves_on
        self.code: int | None = None
        self.got: list[int] = []

    def poll(self) -> int | None:
        return self.code

    def send_signal(self, sig: int) -> None:
        self.got.append(sig)
        if sig in (self.leaves_on, signal.SIGKILL):
            self.code = -sig


def test_one_delivery_per_stop_signal_reaches_every_node() -> None:
    nodes = {"plant": Node(signal.SIGINT), "controller": Node(signal.SIGINT)}
    deliveries: list[int] = []

    def signal_all(sig: int) -> None:  # what NodePool.signal does: one killpg of the nodes' group
        deliveries.append(sig)
        for n in nodes.values():
            n.send_signal(sig)

    problems: list[str] = []
    _stop_all(nodes, problems, signal_all)
    assert deliveries == [signal.SIGINT] and problems == []
    assert all(n.got == [signal.SIGINT] for n in nodes.values())


def test_sigkill_goes_to_each_node_still_running_alone(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(runner, "time", Clock())
    # SIGKILL through the group would also kill the nodes' logging processes, which outlive their node
    # to flush the recording: it goes to the stuck node only
    stuck, fine = Node(None), Node(signal.SIGTERM)
    nodes = {"plant": stuck, "controller": fine}
    deliveries: list[int] = []

    def signal_all(sig: int) -> None:
        deliveries.append(sig)
        for n in nodes.values():
            if n.poll() is None:
                n.send_signal(sig)

    problems: list[str] = []
    _stop_all(nodes, problems, signal_all)
    assert deliveries == [signal.SIGINT, signal.SIGTERM]
    assert stuck.got == [signal.SIGINT, signal.SIGTERM, signal.SIGKILL] and fine.got == [signal.SIGINT, signal.SIGTERM]
    assert problems == ["a process did not stop and was killed"]
