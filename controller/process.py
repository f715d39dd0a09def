"""The controller process: runs a control law against a drive on a CAN bus, through a drive profile.

It is the period master. lockstep: open period k (canhil: SYNC k), wait for the drive's answer to k,
send the command, next period — no wall clock in the loop. realtime: period k opens at the absolute
deadline t0 + k*dt; an answer that misses the next deadline counts as an overrun (the drive keeps the
previous command). Both are ``hil.process.loop.MasterLoop``, as offline is; only clock and transport
differ. It measures wake-up lateness, open-to-feedback round trip and command-to-feedback latency
(from sending command c to the first feedback that echoes c as applied, where the profile tells).

On every exit path the profile's stop sequence is sent (zero torque, disable; canhil: Enable = 0 and
Done), and trace/recording/result are written.
"""

from __future__ import annotations

import can

from controller.node import ControlError, ControllerNode
from hil.clock import percentiles
from hil.log.layout import blueprint_groups, controller_layout, labels, prefixed, row_reader
from hil.log.trace import Trace
from hil.process import timeline
from hil.process.loop import TIMING_COLUMNS, BusLink, LockstepClock, MasterLoop, WallClock, attach
from hil.process.node_io import (
    NodeOptions,
    NoRecorder,
    bus_counters,
    fault_groups,
    knobs,
    make_recorder,
    open_node_bus,
    profile_settings,
    run_all,
    run_node,
    write_result,
)
from hil.process.realtime import loop_section
from hil.scenario import Scenario
from hil.wire.profile import BusBusy, DriveFault, DriveSilent, get_profile


class _ControllerRun:
    def __init__(self, scn: Scenario, opts: NodeOptions) -> None:
        self.scn, self.opts = scn, opts
        profile = get_profile(opts.profile)
        self.master = profile.make_master(profile_settings(scn, opts))
        self.node = ControllerNode(scn, self.master.torque_range)
        realtime = opts.mode == "realtime"
        self.layout = controller_layout(self.node.signal_names, realtime)  # built once, used every cycle
        faults = fault_groups(opts.faults, opts.prefix, "controller")
        self.groups = {**prefixed(opts.prefix, labels(self.layout)), **faults}
        self.g = list(self.groups)
        self.with_faults = bool(faults)
        blueprint = None
        if opts.send_blueprint and opts.rerun.writes_file:
            from hil.log.rerun_log import rig_blueprint

            friction_state = ()  # the plant's state names are not known here; friction force is
            fault_plots = fault_groups(opts.faults, "", "controller", "plant")
            blueprint = rig_blueprint(
                opts.blueprint_variants or [opts.prefix],
                {**blueprint_groups(self.node.signal_names, friction_state, realtime), **fault_plots},
                scn.name,
                scn.metrics.signal,
                scn.duration,
            )
        self.rec = make_recorder("controller", opts, self.groups, scn.dt, blueprint=blueprint)
        try:
            self.bus = open_node_bus(opts, self.master.can_filters())
        except BaseException:
            self.rec.close()
            raise
        self.link = BusLink(self.bus, notifier=self.master.needs_notifier)
        self.timing = Trace(TIMING_COLUMNS, capacity=scn.cycles + 1)
        self.row = row_reader(self.layout, self.node.trace, self.timing)  # a cycle's recorded values
        # a long run's traces on disk, not in memory
        self.node.trace.spill_to(opts.out_dir / "controller.rows")
        self.timing.spill_to(opts.out_dir / "timing.rows")
        self.exit_reason = "running"
        self.priority = "SCHED_OTHER"
        self.knobs = ""  # what the realtime knobs obtained (hil.process.realtime)
        rt = scn.realtime
        clock = (
            WallClock(scn.dt, rt.start_delay, rt.spin_us if rt.wait == "hybrid" else 0.0)
            if realtime
            else LockstepClock()
        )
        self.loop = MasterLoop(
            self.master,
            self.node.compute,
            self.link,
            clock,
            cycles=scn.cycles,
            startup_timeout=opts.startup_timeout,
            liveness_timeout=opts.liveness_timeout,
            bus_name=opts.bus,
            event=self.rec.event,
            on_cycle=None if isinstance(self.rec, NoRecorder) else self.log_cycle,  # --rerun off: no rows
            on_ready=self.started,
            timing=self.timing,
        )

    def log_cycle(self, k: int) -> None:
        if self.with_faults:
            totals = self.bus.totals()  # type: ignore[attr-defined]  # a FaultyBus (hil.bus.faults)
            self.rec.append_row(k, self.row(k) + tuple(totals))
        else:
            self.rec.append_row(k, self.row(k))

    def started(self) -> None:
        timeline.mark("controller", "drive found")
        if self.opts.mode == "realtime":
            self.rec.event(f"drive found: realtime run at {self.scn.rate_hz:g} Hz starts ({self.priority})", "INFO", 0)
        else:
            self.rec.event("drive found: lockstep run starts", "INFO", 0)

    def run(self) -> None:
        with loop_section(knobs(self.opts), "controller") as got:
            self.knobs, self.priority = str(got), got.priority
            attach(self.master, self.link)
            self.loop.run()

    # -- lifecycle ---------------------------------------------------------------------------------
    def stop_drive(self) -> None:
        try:
            self.loop.stop()
        except can.CanError as exc:
            self.rec.event(f"could not tell the drive to stop: {exc}", "ERROR", self.loop.cycles_done)

    def stop(self, reason: str) -> None:
        self.exit_reason = reason  # close() sends the profile's stop sequence

    def finished(self) -> int:
        self.exit_reason = "completed"
        return 0

    def result(self) -> dict:
        tr = self.timing
        timing = {}
        if tr.length:
            timing = {key: percentiles(tr.column(key)) for key in ("wake_late_us", "rtt_us", "cmd_to_fb_us")}
        loop = self.loop
        return {
            "role": "controller",
            "mode": self.opts.mode,
            "bus": self.opts.bus,
            "profile": self.opts.profile,
            "exit": self.exit_reason,
            "cycles_planned": self.scn.cycles,
            "cycles_done": loop.cycles_done,
            "overruns": loop.overruns,
            "periods_reopened": loop.retries,
            "stale_frames": self.master.stale_frames,
            "clamped": self.node.clamped,
            "drive_faults": loop.drive_faults,
            "priority": self.priority,
            "knobs": self.knobs,
            "timing": timing,
            "ignored_frames": self.link.census.as_dict(),
            "bus_counters": bus_counters(self.bus),
        }

    def close(self) -> None:
        """Every step on its own: one that fails must not cost the others (the drive's stop first)."""
        run_all(
            (
                self.stop_drive,
                lambda: self.node.trace.save(self.opts.out_dir / "controller.npz"),
                lambda: self.timing.save(self.opts.out_dir / "timing.npz"),
                lambda: write_result(self.opts, "controller", self.result()),
                self.node.trace.close,
                self.timing.close,
                lambda: self.rec.event(f"controller exits: {self.exit_reason}", "INFO", self.loop.cycles_done),
                self.rec.close,
                self.link.close,
                self.bus.shutdown,
            )
        )


def run_controller(scn: Scenario, opts: NodeOptions) -> int:
    """Run the scenario's control law for its duration; 0 on a clean end."""
    return run_node(
        "controller", opts, lambda: _ControllerRun(scn, opts), expected=(DriveSilent, BusBusy, DriveFault, ControlError)
    )
