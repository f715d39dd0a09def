"""The plant emulator process: an emulated servo drive on a CAN bus.

lockstep: simulated time advances only on SYNC (one control period per SYNC), so the run is
          deterministic and reproduces the offline run sample for sample.
realtime: the physics follows the wall clock at substep granularity from the first SYNC on; a
          command takes effect at the next substep, SYNC is answered at once with the latest sample,
          and a watchdog on wall time drops the torque to zero when commands stop.

Whatever ends the run (the controller's Done heartbeat, Ctrl-C, SIGTERM, a vanished controller),
the torque goes to zero and the trace, the recording and the result file are written.
"""

from __future__ import annotations

import math
import time

import can

from hil.log.layout import labels, plant_layout, prefixed, row_values
from hil.process.node_io import (
    BusBusy,
    Heartbeat,
    NodeOptions,
    bus_counters,
    make_recorder,
    open_node_bus,
    run_all,
    run_node,
    send,
    write_result,
)
from hil.scenario import Scenario
from hil.wire.census import FrameCensus
from hil.wire.codec import FrameError
from hil.wire.protocol import DriveState, Mode, NodeState, RigProtocol, Sync
from hil.wire.protocol import Heartbeat as HeartbeatFrame
from plant_emulator.node import PlantNode


class _PlantRun:
    def __init__(self, scn: Scenario, opts: NodeOptions) -> None:
        self.scn, self.opts = scn, opts
        self.proto = RigProtocol(opts.dbc)
        self.node = PlantNode(scn, self.proto)
        p = self.proto
        # drive heartbeats too: a second drive answering the same SYNCs would corrupt both runs
        self.ids = {"cmd": p.cmd.frame_id, "sync": p.sync.frame_id, "ctrl_hb": p.ctrl_hb.frame_id,
                    "drive_hb": p.drive_hb.frame_id}
        self.census = FrameCensus(set(self.ids.values()))  # what arrives for nobody here, by kind
        self.layout = plant_layout(self.node.friction_state_names)  # built once, used every period
        self.groups = prefixed(opts.prefix, labels(self.layout))
        self.rec = make_recorder("plant", opts, self.groups, scn.dt)
        try:
            self.bus = open_node_bus(opts, list(self.ids.values()))
        except BaseException:
            self.rec.close()
            raise
        self.g = list(self.groups)
        self.hb = Heartbeat()
        self.started = False
        self.done = False
        self.exit_reason = "running"
        self.syncs = 0
        self.last_rx = time.monotonic()
        self.t_origin = 0.0  # realtime: wall time of SYNC 0
        self.node.on_period_done = self.log_period
        self.mode = Mode.of(opts.mode)
        self.warned_mode = False

    # -- shared ------------------------------------------------------------------------------------
    def heartbeat(self, now: float) -> None:
        if self.hb.due(now):
            if self.node.drive.state == DriveState.FAULT:
                state = NodeState.FAULT
            else:
                state = NodeState.RUNNING if self.started else NodeState.READY
            send(self.bus, self.proto.drive_hb.frame_id,
                 self.proto.encode_heartbeat("drive", state, self.hb.counter, self.mode))

    def answer_sync(self, cycle: int) -> None:
        fb, st = self.node.sample(cycle)
        send(self.bus, self.proto.fb.frame_id, fb)
        send(self.bus, self.proto.status.frame_id, st)
        self.syncs += 1

    def log_period(self, row: int) -> None:
        """A completed period goes to Rerun (truth at its start, what the drive applied over it)."""
        values = row_values(self.layout, self.node.trace, row)
        self.rec.append(row, dict(zip(self.g, values, strict=True)))

    def on_frame(self, msg: can.Message, sim_now: float) -> Sync | None:
        """Commands go to the drive; returns a decoded SYNC for the caller's timing policy."""
        fid = msg.arbitration_id
        if self.census.ignore(msg):  # error, RTR, extended, FD or unknown id: counted, never used
            return None
        if fid == self.ids["cmd"]:
            before = len(self.node.errors)
            self.node.handle_command(msg.data, sim_now)
            if len(self.node.errors) > before:
                self.rec.event(f"rejected command frame: {self.node.errors[-1]}", "WARN", self.node.period)
            return None
        try:
            frame = self.proto.decode(fid, msg.data)
        except FrameError as exc:
            self.node.reject(str(exc))
            self.rec.event(f"rejected frame: {exc}", "WARN", self.node.period)
            return None
        if isinstance(frame, HeartbeatFrame):
            if frame.sender == "drive":
                if not self.started:
                    raise BusBusy(f"another drive is already on bus {self.opts.bus!r} (its heartbeat "
                                  f"0x{fid:X} is on the bus); stop it or use another bus/channel")
                return None
            if frame.state != NodeState.DONE and frame.mode != self.mode:
                # the controller refuses by itself when it sees our heartbeat; the drive stays up
                if not self.warned_mode:
                    self.warned_mode = True
                    self.rec.event(f"a controller in {Mode(frame.mode).name.lower()} mode is on the bus; "
                                   f"this drive runs {self.opts.mode}", "WARN", self.node.period)
                return None
            if frame.state == NodeState.DONE:
                self.done = True
                self.exit_reason = "controller finished"
            return None
        return frame if isinstance(frame, Sync) else None

    def safe_stop(self, why: str) -> None:
        self.node.zero_torque()
        self.rec.event(f"zero torque: {why}", "WARN", self.node.period)

    def stop(self, reason: str) -> None:
        self.exit_reason = reason
        self.safe_stop(reason)

    def finished(self) -> int:
        return 0 if self.done else 3

    # -- lockstep ----------------------------------------------------------------------------------
    def run_lockstep(self) -> None:
        t_start = time.monotonic()
        while not self.done:
            now = time.monotonic()
            self.heartbeat(now)
            msg = self.bus.recv(timeout=max(0.0, min(self.hb.next - now, 0.1)))
            now = time.monotonic()
            if msg is None:
                if self._peer_gone(now, t_start):
                    return
                continue
            self.last_rx = now
            sync = self.on_frame(msg, self.node.period * self.scn.dt)
            if sync is None:
                continue
            k = sync.cycle
            # lockstep time is the SYNC count: exactly SYNC 0, 1, 2, ...; anything else (a stray
            # frame, a second controller) must not move the plant
            expected = self.node.period + 1 if self.started else 0
            if k != expected:
                self.node.reject(f"SYNC {k} out of sequence (expected {expected}): ignored")
                self.rec.event(self.node.errors[-1], "WARN", self.node.period)
                continue
            if not self.started:
                self.started = True
                self.rec.event("SYNC 0: lockstep run started", "INFO", 0)
            while self.node.period < k:
                if self.node.drive.check_watchdog(self.node.period * self.scn.dt):
                    self.rec.event("watchdog: commands stopped, torque -> 0", "ERROR", self.node.period)
                self.node.advance_period()
            self.answer_sync(k)

    def _peer_gone(self, now: float, t_start: float) -> bool:
        if not self.started and now - t_start > self.opts.startup_timeout:
            self.exit_reason = f"no SYNC from a controller within {self.opts.startup_timeout:g} s"
            return True
        if self.started and now - self.last_rx > self.opts.liveness_timeout:
            self.exit_reason = f"controller silent for {self.opts.liveness_timeout:g} s"
            self.safe_stop(self.exit_reason)
            return True
        return False

    # -- realtime ----------------------------------------------------------------------------------
    def run_realtime(self) -> None:
        t_start = time.monotonic()
        while not self.done:
            now = time.monotonic()
            self.heartbeat(now)
            if self.started:
                self.catch_up(now)
                # wake once per control period (watchdog, logging); frames wake it in between and
                # catch the physics up to their arrival at substep resolution
                next_tick = self.t_origin + (self.node.period + 1) * self.scn.dt
                timeout = max(0.0, min(next_tick - now, self.hb.next - now))
            else:
                timeout = max(0.0, min(self.hb.next - now, 0.1))
            msg = self.bus.recv(timeout=timeout)
            now = time.monotonic()
            if msg is None:
                if self._peer_gone(now, t_start):
                    return
                continue
            self.last_rx = now
            if self.started:
                self.catch_up(now)
            sim_now = now - self.t_origin if self.started else 0.0
            sync = self.on_frame(msg, sim_now)
            if sync is None:
                continue
            if not self.started:
                self.started = True
                self.t_origin = now
                self.rec.event("SYNC 0: realtime run started", "INFO", 0)
            self.answer_sync(sync.cycle)

    def catch_up(self, now: float) -> None:
        """Advance the physics to the wall clock; the watchdog runs on the same time base. After a
        stall the old command is applied only up to the watchdog's deadline, not over the whole gap."""
        node, drive = self.node, self.node.drive
        target = math.floor((now - self.t_origin) / node.h)
        if target <= node.substep:
            return
        if drive.state == DriveState.ENABLED and drive.last_command_time is not None:
            trip_at = drive.last_command_time + self.scn.drive.watchdog_timeout
            trip_step = math.floor(trip_at / node.h) + 1  # the first substep that starts after it
            if trip_step < target:
                node.advance_substeps(max(0, trip_step - node.substep))
                if drive.check_watchdog(trip_step * node.h):
                    self.rec.event(f"watchdog: no command for {self.scn.drive.watchdog_timeout:g} s, "
                                   "torque -> 0", "ERROR", node.period)
        node.advance_substeps(target - node.substep)

    # -- lifecycle ---------------------------------------------------------------------------------
    def result(self) -> dict:
        d = self.node.drive
        return {
            "role": "plant", "mode": self.opts.mode, "bus": self.opts.bus, "exit": self.exit_reason,
            "periods": self.node.period, "syncs_answered": self.syncs,
            "rejected_frames": d.rejected_frames, "watchdog_trips": d.watchdog_trips,
            "errors": self.node.errors[:], "rejections": {"total": self.node.errors.total,
                                                          "by_reason": dict(self.node.errors.by_reason)},
            "ignored_frames": self.census.as_dict(), "bus_counters": bus_counters(self.bus),
            "final_state": DriveState(d.state).name,
        }

    def close(self) -> None:
        """Every step on its own: one that fails must not cost the others (trace, result, recording)."""
        steps = (
            lambda: self.node.trace.trim("t"),  # the closing sample has no period of its own
            lambda: self.node.trace.save(self.opts.out_dir / "plant.npz"),
            lambda: write_result(self.opts, "plant", self.result()),
            lambda: self.rec.event(f"plant exits: {self.exit_reason}", "INFO", self.node.period),
            self.rec.close,
            self.bus.shutdown,
        )
        run_all(steps)


def run_plant(scn: Scenario, opts: NodeOptions) -> int:
    """Run the emulator until the controller says Done; 0 on a clean end, 3 if it vanished."""
    return run_node("plant", opts, lambda: _PlantRun(scn, opts), expected=(BusBusy,))
