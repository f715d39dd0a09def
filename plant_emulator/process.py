"""The plant emulator process: an emulated servo drive on a CAN bus, speaking a drive profile.

lockstep: simulated time advances only when the profile's drive side opens a period (canhil: SYNC),
          one control period each, so the run is deterministic and reproduces the offline run sample
          for sample.
realtime: the physics follows the wall clock at substep granularity from the first opened period on;
          a command takes effect at the next substep, the opening frame is answered at once with the
          latest sample, and a watchdog on wall time drops the torque to zero when commands stop.

Both are ``hil.process.loop.DriveLoop``; only the plant's clock (``LockstepPlant``/``RealtimePlant``)
differs. Whatever ends the run (the master's end of run, Ctrl-C, SIGTERM, a vanished controller), the
torque goes to zero and the trace, the recording and the result file are written.
"""

from __future__ import annotations

from collections import deque

from hil.log.layout import labels, plant_layout, prefixed, row_reader
from hil.process.loop import BusLink, DriveLoop, attach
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
from hil.wire.frames import DriveState
from hil.wire.profile import BusBusy, get_profile
from plant_emulator.node import LockstepPlant, PlantNode, RealtimePlant


class _PlantRun:
    def __init__(self, scn: Scenario, opts: NodeOptions) -> None:
        self.scn, self.opts = scn, opts
        profile = get_profile(opts.profile)
        self.drive = profile.make_drive(profile_settings(scn, opts))
        self.node = PlantNode(scn)
        self.plant = RealtimePlant(self.node) if opts.mode == "realtime" else LockstepPlant(self.node)
        self.layout = plant_layout(self.node.friction_state_names)  # built once, used every period
        faults = fault_groups(opts.faults, opts.prefix, "plant")
        self.groups = {**prefixed(opts.prefix, labels(self.layout)), **faults}
        self.with_faults = bool(faults)
        self.rec = make_recorder("plant", opts, self.groups, scn.dt)
        try:
            self.bus = open_node_bus(opts, self.drive.can_filters())
        except BaseException:
            self.rec.close()
            raise
        self.link = BusLink(self.bus, notifier=self.drive.needs_notifier)
        self.node.trace.spill_to(opts.out_dir / "plant.rows")  # a long run's trace on disk, not in memory
        self.row = row_reader(self.layout, self.node.trace)  # a period's recorded values
        # lockstep: a period's row is recorded once the SYNC that ended it is answered (the master
        # waits for the answer, not for the row); realtime: at once, as the wall clock ends it
        self._done: deque[tuple[int, tuple[float, ...]]] = deque()
        lockstep = opts.mode != "realtime"
        recording = not isinstance(self.rec, NoRecorder)  # --rerun off: no rows to build
        self.node.on_period_done = (self._period_done if lockstep else self.log_period) if recording else None
        self.node.on_event = self.rec.event
        self.knobs = ""  # what the realtime knobs obtained (hil.process.realtime)
        self.loop = DriveLoop(
            self.drive,
            self.plant,
            self.link,
            startup_timeout=opts.startup_timeout,
            liveness_timeout=opts.liveness_timeout,
            safe_stop=self.safe_stop,
            after_answer=self.log_done if lockstep and recording else None,
        )

    def log_period(self, row: int, faults: tuple[float, ...] = ()) -> None:
        """A completed period goes to Rerun (truth at its start, what the drive applied over it)."""
        if self.with_faults:
            totals = faults or self.bus.totals()  # type: ignore[attr-defined]  # a FaultyBus (hil.bus.faults)
            self.rec.append_row(row, self.row(row) + tuple(totals))
        else:
            self.rec.append_row(row, self.row(row))

    def _period_done(self, row: int) -> None:
        # the faults injected so far are taken now, as an immediate row would take them
        self._done.append((row, self.bus.totals() if self.with_faults else ()))  # type: ignore[attr-defined]

    def log_done(self) -> None:
        """The rows of the periods that ended, in order (and on every exit path: close())."""
        done = self._done
        while done:
            self.log_period(*done.popleft())

    def run(self) -> None:
        with loop_section(knobs(self.opts), "plant") as got:
            self.knobs = str(got)
            attach(self.drive, self.link)
            self.loop.run()

    def safe_stop(self, why: str) -> None:
        self.node.zero_torque()
        self.rec.event(f"zero torque: {why}", "WARN", self.node.period)

    def stop(self, reason: str) -> None:
        self.loop.exit_reason = reason
        self.safe_stop(reason)

    def finished(self) -> int:
        return 0 if self.drive.done else 3

    # -- lifecycle ---------------------------------------------------------------------------------
    def result(self) -> dict:
        d = self.node.drive
        return {
            "role": "plant",
            "mode": self.opts.mode,
            "bus": self.opts.bus,
            "profile": self.opts.profile,
            "exit": self.loop.exit_reason,
            "knobs": self.knobs,
            "periods": self.node.period,
            "syncs_answered": self.node.samples,
            "rejected_frames": d.rejected_frames,
            "watchdog_trips": d.watchdog_trips,
            "errors": self.node.errors[:50],
            "final_state": DriveState(d.state).name,
            "rejections": {"total": self.node.errors.total, "by_reason": dict(self.node.errors.by_reason)},
            "ignored_frames": self.link.census.as_dict(),
            "bus_counters": bus_counters(self.bus),
            "syncs_repeated": getattr(self.drive, "repeated_syncs", 0),
            "counter_errors": getattr(self.drive, "counter_errors", 0),
            "crc_errors": getattr(self.drive, "crc_errors", 0),  # commands failing the E2E CRC
            "second_drive": getattr(self.drive, "second_drive", None),
            "foreign_done": getattr(self.drive, "foreign_done", 0),
            "commands_lost": getattr(self.drive, "commands_lost", 0),
            "trace_rows_refused": self.node.trace.beyond,
        }

    def close(self) -> None:
        """Every step on its own: one that fails must not cost the others (trace, result, recording)."""
        steps = (
            lambda: self.link.send(self.drive.shutdown(self.plant, 0.0)),
            self.log_done,
            lambda: self.node.trace.trim("t"),  # the closing sample has no period of its own
            lambda: self.node.trace.save(self.opts.out_dir / "plant.npz"),
            self.node.trace.close,
            lambda: write_result(self.opts, "plant", self.result()),
            lambda: self.rec.event(f"plant exits: {self.loop.exit_reason}", "INFO", self.node.period),
            self.rec.close,
            self.link.close,
            self.bus.shutdown,
        )
        run_all(steps)


def run_plant(scn: Scenario, opts: NodeOptions) -> int:
    """Run the emulator until the master ends the run; 0 on a clean end, 3 if it vanished."""
    return run_node("plant", opts, lambda: _PlantRun(scn, opts), expected=(BusBusy,))
