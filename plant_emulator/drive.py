"""The emulated servo drive: state machine, torque limit, encoder, watchdog.

What a real drive does between the bus and the motor: it accepts commands only while enabled,
limits them (the actuator saturation of the lecture), reports what it really applied, quantises
position to encoder counts, and drops to zero torque with a latched fault when commands stop.
Pure: time is passed in (simulated time in lockstep, wall time in realtime), no bus, no clock.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from hil.wire.frames import DriveState  # stdlib only: no codec, cantools or python-can here
from plant_emulator.mechanics import BIG
from plant_emulator.params import check_fields, param

# Slack on the watchdog comparison: in lockstep both times are period * dt, and float rounding of
# (p * dt - k * dt) must not decide whether "exactly the timeout" trips (it did for ~40% of k).
_TIME_EPS = 1e-9  # s


@dataclass(frozen=True, slots=True)
class DriveParams:
    """The ``[drive]`` table: every key's default, unit and bounds (errors name ``drive.KEY``)."""

    torque_limit: float = param(1.0, "N or Nm", "|applied torque| <= this", gt=0, le=BIG)
    encoder_counts_per_unit: float = param(1e5, "1/m or 1/rad", "encoder counts per m (or per rad)", gt=0, le=BIG)
    watchdog_timeout: float = param(0.05, "s", "without an accepted command: zero torque and a fault", gt=0, le=3600)
    velocity_estimate: str = param(
        "true", "-", "'true': quantised true velocity; 'difference': of counts", ("true", "difference")
    )

    def __post_init__(self) -> None:
        check_fields(self, owner="drive")


class EmulatedDrive:
    """Commands in, applied torque and encoder counts out: the power stage every profile drives
    (``hil.wire.profile.PowerStage``); what a protocol's frames mean is the profile's."""

    def __init__(self, params: DriveParams) -> None:
        self.p = params
        self.state = DriveState.DISABLED
        self.command = 0.0
        self.last_command_time: float | None = None
        self.fault: str | None = None  # the latched fault ("watchdog"), None if none
        self.fault_bad_frame = False
        self.rejected_frames = 0
        self.watchdog_trips = 0
        self._last_counts: int | None = None
        self._last_t: float | None = None
        self._last_vel = 0  # no mutate(0 -> 1): read only after a first sample has set it

    # -- commands (the PowerStage protocol) ----------------------------------------------------------
    @property
    def fault_watchdog(self) -> bool:
        return self.fault == "watchdog"

    def feed_watchdog(self, now: float) -> None:
        """An accepted command frame, whatever it asks: the controller is alive."""
        self.last_command_time = now

    def enable(self) -> None:
        if self.state != DriveState.FAULT:
            self.state = DriveState.ENABLED

    def disable(self) -> None:
        if self.state != DriveState.FAULT:
            self.state = DriveState.DISABLED
            self.command = 0.0

    def set_torque(self, torque: float, now: float) -> None:
        """The commanded torque before the limit; applied only while enabled. Feeds the watchdog."""
        self.last_command_time = now
        if self.state == DriveState.ENABLED:
            self.command = torque

    def trip(self, fault: str) -> None:
        """Latch a fault: zero torque until :meth:`clear_fault`."""
        self.state = DriveState.FAULT
        self.fault = fault
        self.command = 0.0

    def clear_fault(self) -> None:
        """A latched fault cleared leads to DISABLED, as a CiA 402 fault reset does: torque needs a
        later enable, never the clearing itself."""
        if self.state == DriveState.FAULT:
            self.fault = None
            self.state = DriveState.DISABLED
            self.command = 0.0

    def on_bad_frame(self) -> None:
        """A frame for the drive that did not decode: never applied, counted, flagged."""
        self.rejected_frames += 1
        self.fault_bad_frame = True

    def check_watchdog(self, now: float) -> bool:
        """Trip when commands stopped for longer than the timeout. Returns True on the trip itself."""
        if self.state != DriveState.ENABLED or self.last_command_time is None:
            return False
        if now - self.last_command_time > self.p.watchdog_timeout + _TIME_EPS:
            self.trip("watchdog")
            self.watchdog_trips += 1
            return True
        return False

    # -- outputs -----------------------------------------------------------------------------------
    def applied(self) -> tuple[float, bool]:
        """(torque actually applied, saturated?)."""
        if self.state != DriveState.ENABLED:
            return 0.0, False
        lim = self.p.torque_limit
        u = self.command
        if u > lim:
            return lim, True
        if u < -lim:
            return -lim, True
        return u, False

    def encoder(self, x: float, v: float, t: float) -> tuple[int, int]:
        """Position and velocity in counts as the encoder reports them at this sample (time t).

        "difference" divides by the time since the previous sample, not by a nominal period: in
        realtime samples can be further apart. The first sample reports 0."""
        cpu = self.p.encoder_counts_per_unit
        counts = math.floor(x * cpu + 0.5)
        if self.p.velocity_estimate == "difference":
            if self._last_counts is None or self._last_t is None:
                vel = 0
            elif t > self._last_t:
                vel = round((counts - self._last_counts) / (t - self._last_t))
            else:
                vel = self._last_vel  # same instant sampled again (repeated SYNC): nothing new
        else:
            vel = round(v * cpu)
        self._last_counts = counts
        self._last_t = t
        self._last_vel = vel
        return counts, vel

    def end_period(self) -> None:
        """The bad-frame flag reports one period, like a status bit that is read and cleared."""
        self.fault_bad_frame = False
