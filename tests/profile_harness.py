"""A small in-memory exchange for unit tests of a profile's two sides: master frames -> drive side -> a
stub plant (a unit mass behind a power stage with a torque limit and a watchdog) -> replies -> master.

It follows the contract of ``hil.wire.profile`` (the loop there: start-up until ready, then per period
open / collect feedback / command) without the rig's processes, so a protocol's behaviour can be tested
frame by frame; the rig's own loop is exercised by the end-to-end tests.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

from hil.wire.frames import DriveState
from hil.wire.profile import DriveSample, DriveSide, Feedback, Frame, MasterSide


class StubStage:
    """The PowerStage protocol: enable/disable, a torque limit, a watchdog, a fault latch."""

    def __init__(self, torque_limit: float = 1.0, watchdog_timeout: float = 0.05) -> None:
        self.limit, self.timeout = torque_limit, watchdog_timeout
        self.state = DriveState.DISABLED
        self.fault: str | None = None
        self.command = 0.0
        self.last_feed: float | None = None

    def enable(self) -> None:
        if self.state != DriveState.FAULT:
            self.state = DriveState.ENABLED

    def disable(self) -> None:
        if self.state != DriveState.FAULT:
            self.state = DriveState.DISABLED
            self.command = 0.0

    def set_torque(self, torque: float, now: float) -> None:
        self.last_feed = now
        if self.state == DriveState.ENABLED:
            self.command = torque

    def feed_watchdog(self, now: float) -> None:
        self.last_feed = now

    def trip(self, fault: str) -> None:
        self.state, self.fault, self.command = DriveState.FAULT, fault, 0.0

    def clear_fault(self) -> None:
        if self.state == DriveState.FAULT:
            self.state, self.fault, self.command = DriveState.DISABLED, None, 0.0

    def applied(self) -> tuple[float, bool]:
        if self.state != DriveState.ENABLED:
            return 0.0, False
        u = min(max(self.command, -self.limit), self.limit)
        return u, u != self.command

    def check_watchdog(self, now: float) -> None:
        if (
            self.state == DriveState.ENABLED
            and self.last_feed is not None
            and now - self.last_feed > self.timeout + 1e-9
        ):
            self.trip("watchdog")


class StubPlant:
    """A unit mass, explicit Euler per period; encoder counts; lockstep periods as the rig's LockstepPlant."""

    def __init__(self, stage: StubStage, dt: float = 0.01, counts_per_unit: float = 1e5) -> None:
        self.stage, self.dt, self.cpu = stage, dt, counts_per_unit
        self.x = self.v = 0.0
        self.period = 0
        self.started = False
        self.applied_last = 0.0
        self.saturated_last = False
        self.rejected: list[str] = []
        self.events: list[tuple[str, str]] = []
        self.samples: list[int] = []
        self.commands: list[float] = []  # the stage's command at each period start
        self.wire_counts: dict[int, tuple[int, int]] = {}  # what the drive side says the wire carried

    @property
    def time(self) -> float:
        return self.period * self.dt

    def expected_period(self) -> int | None:
        return self.period + 1 if self.started else 0

    def open_period(self, cycle: int) -> None:
        self.started = True
        while self.period < cycle:
            self.stage.check_watchdog(self.time)
            u, sat = self.stage.applied()
            self.commands.append(self.stage.command)
            self.v += u * self.dt
            self.x += self.v * self.dt
            self.applied_last, self.saturated_last = u, sat
            self.period += 1

    def sample(self, cycle: int) -> DriveSample:
        self.samples.append(cycle)
        return DriveSample(
            cycle=cycle,
            t=self.time,
            position_counts=math.floor(self.x * self.cpu + 0.5),
            velocity_counts=round(self.v * self.cpu),
            counts_per_unit=self.cpu,
            applied_torque=self.applied_last,
            saturated=self.saturated_last,
            state=self.stage.state,
            fault=self.stage.fault,
            bad_frame=False,
            rejected_frames=len(self.rejected),
        )

    def reported(self, cycle: int, position_counts: int, velocity_counts: int) -> None:
        self.wire_counts[cycle] = (position_counts, velocity_counts)

    def reject(self, reason: str) -> None:
        self.rejected.append(reason)

    def event(self, text: str, level: str = "INFO") -> None:
        self.events.append((text, level))


@dataclass
class Exchange:
    """The drive side and the master side joined in memory on a virtual clock."""

    drive: DriveSide
    master: MasterSide
    plant: StubPlant
    now: float = 0.0
    wire: list[tuple[str, Frame]] = field(default_factory=list)  # ("m>d" | "d>m", frame), everything sent
    inbox: deque[Frame] = field(default_factory=deque)

    def to_drive(self, frames: Sequence[Frame]) -> None:
        for f in frames:
            self.wire.append(("m>d", f))
            if self.drive.accepts(f):
                self.from_drive(self.drive.on_frame(f, self.plant, self.now))

    def from_drive(self, frames: Sequence[Frame]) -> None:
        for f in frames:
            self.wire.append(("d>m", f))
            self.inbox.append(f)

    def pump(self) -> Feedback | None:
        """Deliver what the drive sent; the last feedback the master completed, if any."""
        fb = None
        while self.inbox:
            f = self.inbox.popleft()
            if self.master.accepts(f):
                got = self.master.on_frame(f, self.now)
                fb = got or fb
                self.master.check(self.now)
        return fb

    def tick(self, dt: float = 0.05) -> None:
        """Time passes with nothing in flight: the drive's own clock runs (heartbeats)."""
        self.now += dt
        self.from_drive(self.drive.cyclic(self.plant, self.now))

    def start(self, timeout: float = 5.0) -> None:
        self.to_drive(self.master.startup(self.now))
        t_end = self.now + timeout
        while not self.master.ready(self.now):
            assert self.now < t_end, f"start-up did not finish: {self.master.waiting_for()}"
            self.to_drive(self.master.cyclic(self.now))
            self.pump()
            if not self.master.ready(self.now):
                self.tick()

    def period(self, k: int, law: Callable[[Feedback], float]) -> Feedback:
        self.to_drive(self.master.open_period(k))
        self.to_drive(self.master.cyclic(self.now))
        fb = self.pump()
        assert fb is not None and fb.cycle == k, f"no feedback for period {k}: {fb}"
        self.to_drive(self.master.command(k, law(fb)))
        self.pump()
        return fb

    def run(self, cycles: int, law: Callable[[Feedback], float]) -> list[Feedback]:
        self.start()
        out = [self.period(k, law) for k in range(cycles)]
        self.to_drive(self.master.open_period(cycles))
        final = self.pump()
        assert final is not None and final.cycle == cycles
        out.append(final)
        return out

    def stop(self) -> None:
        self.to_drive(self.master.stop(len(self.plant.samples)))
        self.pump()
