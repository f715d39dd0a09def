"""The plant side of the rig: emulated drive (power stage, encoder) and mechanics, and its clocks.

A profile's drive side reaches it through a :class:`hil.wire.profile.PlantPort`: :class:`LockstepPlant`
moves one control period of physics per period the drive side opens (offline and lockstep), and
:class:`RealtimePlant` lets the wall clock move it. The node knows no frames and no protocol; using the
same node and the same profile in every mode is what makes a lockstep run over the bus reproduce the
offline run sample for sample.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import reduce as _reduce
from itertools import repeat as _repeat
from operator import add as _add

from hil.config import Section
from hil.log.trace import Trace
from hil.scenario import Scenario
from hil.wire.census import ErrorLog
from hil.wire.frames import DriveState
from hil.wire.profile import DriveSample
from plant_emulator.drive import EmulatedDrive
from plant_emulator.friction.registry import build_friction
from plant_emulator.inputs import INPUT_COLUMNS, INPUT_ROW_COLUMNS, PlantInputs
from plant_emulator.mechanics import Axis

_ENABLED = DriveState.ENABLED
_floor = math.floor

PLANT_COLUMNS = (
    "t",
    "x",
    "v",
    "x_meas",
    "v_meas",
    "friction",
    "f_ext",
    "anchor",
    "command",
    "applied",
    "saturated",
    "state",
    "fault_watchdog",
    "rejected",
    "last_cmd_t",
    *INPUT_COLUMNS,
)
#: written later in a period, each by its own writer: the encoder sample, the period's mean friction
_LATER_COLUMNS = ("x_meas", "v_meas", "friction")
#: written when a period starts, in this order (then the friction state, then INPUT_ROW_COLUMNS)
PERIOD_START_COLUMNS = tuple(c for c in PLANT_COLUMNS if c not in _LATER_COLUMNS + INPUT_COLUMNS)


def _overrun_rows(dt: float) -> int:
    """Rows past the planned run a realtime drive may still fill (its periods follow the wall clock until
    the master's Done or its liveness timeout); beyond them rows from the bus are refused."""
    return min(100_000, math.ceil(5.0 / dt))


class PlantNode:
    """Emulated drive + mechanics. ``sample`` answers a SYNC, ``advance_period`` moves time on."""

    def __init__(self, scn: Scenario) -> None:
        self.scn = scn
        self.friction = build_friction(Section(scn.friction, "plant.friction"))
        self.axis = Axis(scn.mechanics, self.friction)
        self.drive = EmulatedDrive(scn.drive)
        # noise, load disturbance and friction drift of the scenario (all none by default)
        self.inputs = PlantInputs(scn.noise, scn.disturbance, self.friction, scn.cycles + 2)
        self.axis.disturbance = self.inputs.load
        self._heat = 0.0
        self.dt = scn.dt
        self.h = scn.dt / scn.substeps
        self.substeps = scn.substeps
        self.period = 0  # control periods completed
        self.substep = 0
        self._friction_sum = 0.0
        self.friction_state_names = tuple(self.friction.state())
        fs_columns = tuple(f"fs_{n}" for n in self.friction_state_names)
        # PLANT_COLUMNS in the order the per-period writers fill them: each period's values lie side by
        # side in the row and go in with one store (Trace.writer)
        order = PERIOD_START_COLUMNS + fs_columns + INPUT_ROW_COLUMNS + ("friction", "x_meas", "v_meas", "noise")
        assert sorted(order) == sorted(PLANT_COLUMNS + fs_columns)
        self.trace = Trace(
            order,
            capacity=scn.cycles + 2,
            limit=scn.cycles + 2 + _overrun_rows(scn.dt),
        )
        # the per-period rows, by position (the loop's path: no dict per period)
        self._write_start = self.trace.writer(
            PERIOD_START_COLUMNS + tuple(f"fs_{n}" for n in self.friction_state_names) + INPUT_ROW_COLUMNS
        )
        self._write_friction = self.trace.writer(("friction",))
        self._write_period = self.trace.writer(  # _write_start and _write_friction in one, for step()
            PERIOD_START_COLUMNS
            + tuple(f"fs_{n}" for n in self.friction_state_names)
            + INPUT_ROW_COLUMNS
            + ("friction",)
        )
        self._write_sample = self.trace.writer(("x_meas", "v_meas", "noise"))
        self._write_encoder = self.trace.writer(("x_meas", "v_meas"))
        self._cpu = scn.drive.encoder_counts_per_unit
        # (row, applied, saturated) of the last period-start row written: what DriveStatus reports
        self._started: tuple[int, float, bool] = (-1, 0.0, False)
        self._kept = self.trace.limit if self.trace.limit is not None else math.inf  # rows below are kept
        self.errors = ErrorLog()  # bounded: a flood of bad frames must not grow memory
        self.samples = 0  # periods answered
        self.on_period_done: Callable[[int], None] | None = None
        self.on_event: Callable[[str, str, int], None] | None = None  # (text, level, period)
        # step() runs a period in one piece for a free body (no spring, no time-varying load), no heat to
        # integrate, no encoder noise, the true velocity quantised: every input fixed for the whole run
        self._plain = (
            not self.axis.k
            and self.axis.disturbance is None
            and not self.inputs.needs_power
            and self.inputs.noise is None
            and self.drive.p.velocity_estimate == "true"
        )

    # -- inputs ------------------------------------------------------------------------------------
    def reject(self, reason: str) -> None:
        """A frame for the drive that it refuses: never applied, counted, flagged in the next sample."""
        self.drive.on_bad_frame()
        self.errors.append(reason)

    # -- time --------------------------------------------------------------------------------------
    def advance_period(self) -> None:
        """One control period with the applied torque held (zero-order hold), in substeps."""
        steps = self.substeps
        if not self.substep % steps and not self.inputs.needs_power:
            self._whole_period()  # what advance_substeps(steps) does from a period start
        else:
            self.advance_substeps(steps - self.substep % steps)

    def advance_substeps(self, n: int) -> None:
        """n physics substeps. A period's row holds the truth at its start and what the drive
        applied over it; its friction column is the mean friction force over the period, written
        when the period ends, then ``on_period_done(row)`` fires. Realtime catch-up calls this with
        however many substeps the wall clock says have passed. The drive's state does not change
        within one call, so the torque is read once per run of substeps."""
        ax, d, steps, h = self.axis, self.drive, self.substeps, self.h
        inputs = self.inputs
        if n == steps and not self.substep % steps and not inputs.needs_power:
            self._whole_period()  # every offline and lockstep period: the loop below, straight through
            return
        torque, saturated = d.applied()
        while n > 0:
            within = self.substep % steps
            if within == 0:
                fs = self.friction.state()
                last_cmd = d.last_command_time
                self._write_start(
                    self.period,
                    ax.t,
                    ax.x,
                    ax.v,
                    ax.external_force(torque),
                    ax.anchor(),
                    d.command,
                    torque,
                    float(saturated),
                    float(d.state),
                    float(d.fault == "watchdog"),
                    float(d.rejected_frames),
                    last_cmd if last_cmd is not None else math.nan,
                    *map(fs.__getitem__, self.friction_state_names),
                    *inputs.row_values(ax.t),
                )
                self._started = (self.period, torque, saturated)
                self._friction_sum = 0.0
                self._heat = 0.0
            m = steps - within if n > steps - within else n
            if inputs.needs_power:  # the heat of each substep: one step at a time
                for _ in range(m):
                    ax.step(torque, h)
                    self._friction_sum += ax.friction_force
                    self._heat += abs(ax.friction_force * ax.v) * h
            else:
                self._friction_sum = ax.advance(torque, h, m, self._friction_sum)
            self.substep += m
            n -= m
            if within + m == steps:
                self._write_friction(self.period, self._friction_sum / steps)
                if inputs.drifts:  # what end_period does first (no call per period without drift)
                    inputs.end_period(ax.t, self._heat, self.dt)
                self.period += 1
                if self.on_period_done is not None:
                    self.on_period_done(self.period - 1)

    def _whole_period(self) -> None:
        """One whole period from its start, without heat to integrate: what the loop of
        :meth:`advance_substeps` does for it, the same writes and the same steps in the same order."""
        ax, d, inputs = self.axis, self.drive, self.inputs
        torque, saturated = d.applied()
        period, t = self.period, ax.t
        last_cmd = d.last_command_time
        load, level = inputs.load, inputs.level
        f_ext = ax.external_force(torque)
        self._write_start(
            period,
            t,
            ax.x,
            ax.v,
            f_ext,
            ax.anchor(),
            d.command,
            torque,
            float(saturated),
            float(d.state),
            float(d.fault == "watchdog"),
            float(d.rejected_frames),
            last_cmd if last_cmd is not None else math.nan,
            *self.friction.state_values(),
            load(t) if load is not None else 0.0,  # inputs.row_values(t)
            level.level,
            level.temperature,
        )
        self._started = (period, torque, saturated)
        self._heat = 0.0
        steps = self.substeps
        if ax.k or ax.disturbance is not None:
            f_sum = ax.advance(torque, self.h, steps, 0.0)
        else:
            f_sum = ax.advance_free(f_ext, self.h, steps, 0.0)  # ax.advance, f_ext computed once
        self._friction_sum = f_sum
        self.substep += steps
        self._write_friction(period, f_sum / steps)
        if inputs.drifts:
            inputs.end_period(ax.t, self._heat, self.dt)
        self.period = period + 1
        if self.on_period_done is not None:
            self.on_period_done(period)

    # -- outputs -----------------------------------------------------------------------------------
    def event(self, text: str, level: str = "INFO") -> None:
        if self.on_event is not None:
            self.on_event(text, level, self.period)

    def sample(self, cycle: int) -> DriveSample:
        """What the encoder and the power stage report for period ``cycle``; records the encoder."""
        ax, d = self.axis, self.drive
        if self.inputs.noise is None:  # what measure() returns without noise, without the call
            x_sensed, v_sensed, noise = ax.x, ax.v, 0.0
        else:
            x_sensed, v_sensed, noise = self.inputs.measure(cycle, ax.x, ax.v)
        counts, vel = d.encoder(x_sensed, v_sensed, ax.t)
        cpu = self._cpu
        self._write_sample(cycle, counts / cpu, vel / cpu, noise)  # as record_encoder, and the noise
        row, applied, saturated = self._started
        if self.period == 0:
            applied, saturated = 0.0, False
        elif row != self.period - 1 or row >= self._kept:  # not the period that just ended, or not kept
            applied, saturated = self._last_applied(), self._last_saturated()
        out = DriveSample(
            cycle,
            ax.t,
            counts,
            vel,
            cpu,
            applied,  # torque applied over the period that just ended, and whether it was limited
            saturated,
            d.state,
            d.fault,
            d.fault_bad_frame,
            d.rejected_frames,
        )
        d.end_period()
        self.samples += 1
        return out

    def step(self, cycle: int) -> DriveSample:
        """Lockstep: :meth:`LockstepPlant.open_period` (cycle) then :meth:`sample` (cycle), the period
        between them run in one piece where it is plain (see ``_plain``): the watchdog at the period's
        start, its row, the substeps, its friction, then the encoder. The same arithmetic in the same
        order as the general path, bit for bit (tests/scenarios/test_fused_offline.py)."""
        if cycle != self.period + 1 or not self._plain or self.substep % self.substeps:
            return self._step_general(cycle)
        ax, d, inputs = self.axis, self.drive, self.inputs
        period = self.period
        if d.check_watchdog(period * self.dt):
            self.event("watchdog: commands stopped, torque -> 0", "ERROR")
        # -- _whole_period
        if d.state != _ENABLED:  # d.applied()
            torque, saturated = 0.0, False
        else:
            limit, command = d.p.torque_limit, d.command
            if command > limit:
                torque, saturated = limit, True
            elif command < -limit:
                torque, saturated = -limit, True
            else:
                torque, saturated = command, False
        t, x, v = ax.t, ax.x, ax.v
        f_ext = torque + 0.0 + ax.load  # ax.external_force(torque): no spring, no disturbance
        anchor = ax.y0 + ax.vy * t  # ax.anchor()
        last_cmd = d.last_command_time
        fs = self.friction.state_values()
        self._started = (period, torque, saturated)
        self._heat = 0.0
        steps, h = self.substeps, self.h
        ax.x, ax.v, ax.friction_force, f_sum = self.friction.advance(x, v, f_ext, ax.m, h, steps, 0.0)
        ax.t = _reduce(_add, _repeat(h, steps), t)  # ax.advance_free
        self._friction_sum = f_sum
        self.substep += steps
        level = inputs.level
        self._write_period(
            period,
            t,
            x,
            v,
            f_ext,
            anchor,
            d.command,
            torque,
            float(saturated),
            float(d.state),
            float(d.fault == "watchdog"),
            float(d.rejected_frames),
            last_cmd if last_cmd is not None else math.nan,
            *fs,
            0.0,  # inputs.row_values(t): no load
            level.level,
            level.temperature,
            f_sum / steps,
        )
        if inputs.drifts:
            inputs.end_period(ax.t, self._heat, self.dt)
        self.period = period + 1
        if self.on_period_done is not None:
            self.on_period_done(period)
        # -- sample(cycle): the encoder (d.encoder, true velocity), the status of the period just run
        x, v, t = ax.x, ax.v, ax.t
        cpu = self._cpu
        counts = _floor(x * d.p.encoder_counts_per_unit + 0.5)
        vel = round(v * d.p.encoder_counts_per_unit)
        d._last_counts, d._last_t, d._last_vel = counts, t, vel
        self._write_sample(cycle, counts / cpu, vel / cpu, 0.0)
        if period >= self._kept:  # the period's row is not kept: what sample() reads instead
            torque, saturated = self._last_applied(), self._last_saturated()
        out = DriveSample(
            cycle, t, counts, vel, cpu, torque, saturated, d.state, d.fault, d.fault_bad_frame, d.rejected_frames
        )
        d.fault_bad_frame = False  # d.end_period()
        self.samples += 1
        return out

    def _step_general(self, cycle: int) -> DriveSample:
        drive = self.drive
        while self.period < cycle:  # LockstepPlant.open_period
            if drive.check_watchdog(self.period * self.dt):
                self.event("watchdog: commands stopped, torque -> 0", "ERROR")
            self.advance_period()
        return self.sample(cycle)

    def record_encoder(self, cycle: int, counts: int, vel: int) -> None:
        """What the encoder reported for ``cycle`` (row of the period's cycle: in realtime the plant's
        own period may lag or lead it by one)."""
        cpu = self.scn.drive.encoder_counts_per_unit
        self._write_encoder(cycle, counts / cpu, vel / cpu)

    def _last_applied(self) -> float:
        """Torque applied over the period that just ended (what DriveStatus reports)."""
        if self.period == 0:
            return 0.0
        value = self.trace.get(self.period - 1, "applied")
        # past the trace's limit (a realtime drive running on after the plan) the row is not kept
        return value if value == value else self.drive.applied()[0]

    def _last_saturated(self) -> bool:
        if self.period == 0:
            return False
        value = self.trace.get(self.period - 1, "saturated")
        return bool(value) if value == value else self.drive.applied()[1]

    def zero_torque(self) -> None:
        """Safe state: power stage off (used when the controller vanished)."""
        if self.drive.state == DriveState.ENABLED:
            self.drive.trip("watchdog")


class LockstepPlant:
    """The plant as a drive side sees it in offline and lockstep runs: time is the count of periods
    the drive side opened, exactly 0, 1, 2, ...; each moves one control period of physics."""

    def __init__(self, node: PlantNode) -> None:
        self.node = node
        self.started = False
        self.stage: EmulatedDrive = node.drive  # the node's drive for good (an attribute: read every period)

    @property
    def time(self) -> float:
        return self.node.period * self.node.dt

    @property
    def period(self) -> int:
        return self.node.period

    def expected_period(self) -> int | None:
        return self.node.period + 1 if self.started else 0

    def open_period(self, cycle: int) -> None:
        self.started = True
        node = self.node
        drive = node.drive
        while node.period < cycle:
            if drive.check_watchdog(node.period * node.dt):
                node.event("watchdog: commands stopped, torque -> 0", "ERROR")
            node.advance_period()

    def sample(self, cycle: int) -> DriveSample:
        return self.node.sample(cycle)

    def open_and_sample(self, cycle: int) -> DriveSample:
        """:meth:`open_period` (cycle), then :meth:`sample` (cycle): one call, one piece (PlantNode.step)."""
        self.started = True
        return self.node.step(cycle)

    def reported(self, cycle: int, position_counts: int, velocity_counts: int) -> None:
        self.node.record_encoder(cycle, position_counts, velocity_counts)

    def reject(self, reason: str) -> None:
        self.node.reject(reason)

    def event(self, text: str, level: str = "INFO") -> None:
        self.node.event(text, level)

    def catch_up(self, wall: float) -> None:
        """Lockstep time does not follow the wall clock."""

    def next_tick(self) -> float | None:
        return None


class RealtimePlant(LockstepPlant):
    """The plant in a realtime run: physics follows the wall clock at substep granularity from the
    first opened period on; the process calls :meth:`catch_up` before every frame and on every wake."""

    def __init__(self, node: PlantNode) -> None:
        super().__init__(node)
        self.t_origin = 0.0  # wall time of the first opened period
        self.wall = 0.0  # wall time of the frame being handled

    @property
    def time(self) -> float:
        return self.wall - self.t_origin if self.started else 0.0

    def expected_period(self) -> int | None:
        return None

    def open_period(self, cycle: int) -> None:
        if not self.started:
            self.started = True
            self.t_origin = self.wall

    def open_and_sample(self, cycle: int) -> DriveSample:
        self.open_period(cycle)  # the wall clock moves the physics, not the period
        return self.node.sample(cycle)

    def catch_up(self, wall: float) -> None:
        """Advance the physics to the wall clock; the watchdog runs on the same time base. After a
        stall the old command is applied only up to the watchdog's deadline, not over the whole gap."""
        self.wall = wall
        if not self.started:
            return
        node, drive = self.node, self.node.drive
        target = math.floor((wall - self.t_origin) / node.h)
        if target <= node.substep:
            return
        if drive.state == DriveState.ENABLED and drive.last_command_time is not None:
            trip_at = drive.last_command_time + drive.p.watchdog_timeout
            trip_step = math.floor(trip_at / node.h) + 1  # the first substep that starts after it
            if trip_step < target:
                node.advance_substeps(max(0, trip_step - node.substep))
                if drive.check_watchdog(trip_step * node.h):
                    node.event(f"watchdog: no command for {drive.p.watchdog_timeout:g} s, torque -> 0", "ERROR")
        node.advance_substeps(target - node.substep)

    def next_tick(self) -> float | None:
        """Wall time of the next period boundary (the process wakes then: watchdog, logging)."""
        return self.t_origin + (self.node.period + 1) * self.node.dt
