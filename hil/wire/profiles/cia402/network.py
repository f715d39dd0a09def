"""A ``canopen.Network`` that owns no bus: how the canopen library runs inside canhil's frame-in/frame-out sides.

The library is built around a python-can bus with a Notifier thread, but its Network has the two
documented seams for a custom backend: ``send_message`` (overridden here: frames go to a sink) and
``notify`` (the caller feeds every received frame). Periodic transmissions the library starts itself
(the NMT heartbeat producer) become :class:`PeriodicFrame` entries that the owner emits on its own clock
(:meth:`FrameNetwork.due`), so in lockstep nothing runs on a timer thread behind the rig's back.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import canopen

from hil.wire.profile import Frame


class PeriodicFrame(canopen.network.PeriodicMessageTask):
    """What ``Network.send_periodic`` returns: canopen's PeriodicMessageTask, sent by the owner's clock."""

    def __init__(self, owner: FrameNetwork, can_id: int, data: bytes | None, period: float, remote: bool) -> None:
        # not super().__init__: that starts a python-can task on a bus; here the owner sends it (due())
        self.owner = owner
        self.can_id = can_id
        self.data = bytes(data or b"")
        self.period = period
        self.remote = remote
        self.next: float | None = None  # first due at the owner's next look at the clock

    def stop(self) -> None:
        if self in self.owner.periodic:
            self.owner.periodic.remove(self)

    def update(self, data: bytes) -> None:
        self.data = bytes(data)

    def frame(self) -> Frame:
        return Frame(
            self.can_id,
            b"" if self.remote else self.data,
            is_remote_frame=self.remote,
            dlc=len(self.data) if self.remote else None,
        )


class FrameNetwork(canopen.Network):
    """canopen's Network with ``send_message`` going to ``sink`` and received frames fed by ``feed``."""

    def __init__(self, sink: Callable[[Frame], None]) -> None:
        super().__init__(bus=None)
        self.sink = sink
        self.periodic: list[PeriodicFrame] = []

    def send_message(self, can_id: int, data, remote: bool = False) -> None:
        frame = Frame(can_id, bytes(data), is_extended_id=can_id > 0x7FF, is_remote_frame=remote)
        with self.send_lock:
            self.sink(frame)

    def send_periodic(self, can_id: int, data, period: float, remote: bool = False) -> PeriodicFrame:
        task = PeriodicFrame(self, can_id, data, period, remote)
        self.periodic.append(task)
        return task

    def feed(self, frame: Frame, timestamp: float) -> None:
        """One received frame into the library (its SDO, NMT, EMCY and PDO handlers)."""
        if frame.is_remote_frame:
            return  # canopen's own listener drops RTR frames too
        self.notify(frame.arbitration_id, bytearray(frame.data), timestamp)

    def due(self, now: float) -> list[Frame]:
        """The periodic frames due at ``now``; each is then scheduled one period on."""
        out = []
        for task in list(self.periodic):
            if task.next is None or now >= task.next:
                out.append(task.frame())
                nxt = (task.next or now) + task.period
                task.next = nxt if nxt > now else now + task.period  # after a stall: no burst of catch-ups
        return out

    def next_due(self) -> float | None:
        times = [t.next for t in self.periodic if t.next is not None]
        if any(t.next is None for t in self.periodic):
            return -math.inf
        return min(times) if times else None
