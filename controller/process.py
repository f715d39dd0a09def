"""The controller process: runs a control law against a drive on a CAN bus.

It is the SYNC master. lockstep: SYNC k, wait for the drive's answer to k, send the command, next
cycle — no wall clock in the loop. realtime: SYNC k at the absolute deadline t0 + k*dt; an answer
that misses the next deadline counts as an overrun (the drive keeps the previous command).
It measures wake-up lateness, SYNC-to-feedback round trip and command-to-feedback latency (from
sending command c to the first status that echoes c as applied).

On every exit path the drive is told Enable = 0 and Done, and trace/recording/result are written.
"""

from __future__ import annotations

import time

import can

from controller.node import ControlError, ControllerNode
from hil.clock import PeriodicClock, percentiles, try_realtime_priority
from hil.log.layout import blueprint_groups, controller_layout, labels, prefixed, row_values
from hil.log.rerun_log import rig_blueprint
from hil.log.trace import Trace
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
from hil.wire.protocol import DriveStatus, EncoderFb, Mode, NodeState, RigProtocol
from hil.wire.protocol import Heartbeat as HeartbeatFrame

TIMING_COLUMNS = ("wake_late_us", "rtt_us", "cmd_to_fb_us", "overrun")


class DriveSilent(RuntimeError):
    """The drive stopped answering."""


class _ControllerRun:
    def __init__(self, scn: Scenario, opts: NodeOptions) -> None:
        self.scn, self.opts = scn, opts
        self.proto = RigProtocol(opts.dbc)
        self.node = ControllerNode(scn, self.proto)
        p = self.proto
        self.fb_id, self.st_id, self.hb_id = p.fb.frame_id, p.status.frame_id, p.drive_hb.frame_id
        # the other controllers' heartbeats too: two SYNC masters on one bus must never run together
        self.other_ctrl_id = p.ctrl_hb.frame_id
        self._bus_ids = [self.fb_id, self.st_id, self.hb_id, self.other_ctrl_id]
        self.census = FrameCensus(set(self._bus_ids))  # what arrives for nobody here, by kind
        realtime = opts.mode == "realtime"
        self.layout = controller_layout(self.node.signal_names, realtime)  # built once, used every cycle
        self.groups = prefixed(opts.prefix, labels(self.layout))
        self.g = list(self.groups)
        blueprint = None
        if opts.send_blueprint:
            friction_state = ()  # the plant's state names are not known here; friction force is
            blueprint = rig_blueprint(opts.blueprint_variants or [opts.prefix],
                                      blueprint_groups(self.node.signal_names, friction_state, realtime))
        self.rec = make_recorder("controller", opts, self.groups, scn.dt, blueprint=blueprint)
        try:
            self.bus = open_node_bus(opts, self._bus_ids)
        except BaseException:
            self.rec.close()
            raise
        self.timing = Trace(TIMING_COLUMNS, capacity=scn.cycles + 1)
        self.hb = Heartbeat()
        self.cycles_done = 0
        self.overruns = 0
        self.stale_frames = 0
        self.drive_faults: list[str] = []
        self.exit_reason = "running"
        self.sent_at: dict[int, int] = {}  # command counter -> send time (ns)
        self.last_echo = -1
        self.priority = "SCHED_OTHER"
        self.owns_drive = False  # set once the handshake succeeded; only then may we stop the drive
        self.drive_heard = time.monotonic()  # last frame of any kind from the drive

    # -- bus helpers -------------------------------------------------------------------------------
    def heartbeat(self, state: NodeState) -> None:
        if self.hb.due(time.monotonic()):
            send(self.bus, self.proto.ctrl_hb.frame_id,
                 self.proto.encode_heartbeat("controller", state, self.hb.counter, Mode.of(self.opts.mode)))

    def wait_for_drive(self) -> None:
        """Handshake: a drive heartbeat must be seen before SYNC 0 (frames to nobody are lost), and
        for a few heartbeat periods no other controller may be heard, nor a drive already running."""
        start = time.monotonic()
        deadline = start + self.opts.startup_timeout
        listen = 3 * self.hb.period
        drive_ready = False
        while time.monotonic() < deadline:
            self.heartbeat(NodeState.READY)
            msg = self.bus.recv(timeout=0.05)
            if msg is not None and msg.arbitration_id == self.other_ctrl_id:
                raise BusBusy(f"another controller is already running on bus {self.opts.bus!r} (its heartbeat "
                              f"0x{self.other_ctrl_id:X} is on the bus); stop it or use another bus/channel")
            if msg is not None and msg.arbitration_id == self.hb_id:
                try:
                    hb = self.proto.decode(self.hb_id, msg.data)
                except FrameError:
                    continue
                if isinstance(hb, HeartbeatFrame) and hb.state == NodeState.RUNNING:
                    raise BusBusy(f"the drive on bus {self.opts.bus!r} is already running for another "
                                  "controller; stop that run or use another bus/channel")
                if isinstance(hb, HeartbeatFrame) and hb.mode != Mode.of(self.opts.mode):
                    raise BusBusy(f"the drive on bus {self.opts.bus!r} runs in {Mode(hb.mode).name.lower()} "
                                  f"mode, this controller in {self.opts.mode}: start both with the same --mode")
                drive_ready = True
            if drive_ready and time.monotonic() - start >= listen:
                self.owns_drive = True
                return
        raise DriveSilent(f"no drive heartbeat (frame 0x{self.hb_id:X}) on bus {self.opts.bus!r} within "
                          f"{self.opts.startup_timeout:g} s: is the drive (hil plant) running on this bus?")

    def collect(self, cycle: int, timeout_s: float) -> tuple[EncoderFb, DriveStatus, int] | None:
        """The drive's EncoderFb and DriveStatus answering SYNC ``cycle``; None on timeout."""
        want = cycle & 0xFF
        fb = st = None
        end = time.monotonic() + timeout_s
        while fb is None or st is None:
            remaining = end - time.monotonic()
            if remaining <= 0:
                return None
            msg = self.bus.recv(timeout=remaining)
            if msg is None:
                return None
            fid = msg.arbitration_id
            if self.census.ignore(msg):  # error, RTR, extended, FD or unknown id: counted, never used
                continue
            if fid == self.hb_id:
                self.drive_heard = time.monotonic()  # alive, even if its answers come late
                continue
            if fid == self.other_ctrl_id:
                continue
            self.drive_heard = time.monotonic()
            try:
                frame = self.proto.decode(fid, msg.data)
            except FrameError as exc:
                self.rec.event(f"bad frame from drive ignored: {exc}", "WARN", cycle)
                continue
            if isinstance(frame, EncoderFb):
                if frame.sync == want:
                    fb = frame
                else:
                    self.stale_frames += 1
            elif isinstance(frame, DriveStatus):
                if frame.sync == want:
                    st = frame
                else:
                    self.stale_frames += 1
        return fb, st, time.monotonic_ns()

    def step(self, k: int, fb: EncoderFb, st: DriveStatus, t_sync: int, t_rx: int, late_ns: int) -> None:
        if st.fault_watchdog and not self.drive_faults:
            self.drive_faults.append(f"drive reports watchdog fault at cycle {k}")
            self.rec.event(self.drive_faults[-1], "ERROR", k)
        cmd = self.node.compute(k, fb, st)
        send(self.bus, self.proto.cmd.frame_id, cmd)
        t_cmd = time.monotonic_ns()
        counter = k & 0xFF
        self.sent_at[counter] = t_cmd
        cmd_lat = float("nan")
        if st.cmd_counter != self.last_echo and st.cmd_counter in self.sent_at:
            cmd_lat = (t_rx - self.sent_at[st.cmd_counter]) / 1e3
            self.last_echo = st.cmd_counter
        rtt = (t_rx - t_sync) / 1e3
        self.timing.put(k, {"wake_late_us": late_ns / 1e3, "rtt_us": rtt, "cmd_to_fb_us": cmd_lat,
                            "overrun": 0.0})
        values = row_values(self.layout, self.node.trace, k, self.timing)
        self.rec.append(k, dict(zip(self.g, values, strict=True)))
        self.cycles_done = k + 1

    # -- loops -------------------------------------------------------------------------------------
    def run_lockstep(self) -> None:
        self.wait_for_drive()
        self.rec.event("drive found: lockstep run starts", "INFO", 0)
        sync_id = self.proto.sync.frame_id
        for k in range(self.scn.cycles):
            self.heartbeat(NodeState.RUNNING)
            t_sync = time.monotonic_ns()
            send(self.bus, sync_id, self.proto.encode_sync(k))
            got = self.collect(k, self.opts.liveness_timeout)
            if got is None:
                raise DriveSilent(f"the drive did not answer SYNC {k} within {self.opts.liveness_timeout:g} s")
            fb, st, t_rx = got
            self.step(k, fb, st, t_sync, t_rx, 0)
        # one more SYNC: the drive applies the last command over the final period, as offline
        send(self.bus, sync_id, self.proto.encode_sync(self.scn.cycles))
        self.collect(self.scn.cycles, self.opts.liveness_timeout)

    def run_realtime(self) -> None:
        if self.opts.rt_priority > 0:
            self.priority = try_realtime_priority(self.opts.rt_priority)
        self.wait_for_drive()
        rt = self.scn.realtime
        spin = rt.spin_us if rt.wait == "hybrid" else 0.0
        clock = PeriodicClock(self.scn.dt, time.monotonic_ns() + int(rt.start_delay * 1e9), spin)
        self.rec.event(f"drive found: realtime run at {self.scn.rate_hz:g} Hz starts ({self.priority})",
                       "INFO", 0)
        sync_id = self.proto.sync.frame_id
        period = clock.period_ns
        k = 0
        while k < self.scn.cycles:
            late = clock.wait(k)
            if late >= period:
                # missed whole periods (preempted, a slow answer): count them, do not try to catch
                # up by running cycles back to back, which would only push the lateness forward
                missed = min(late // period, self.scn.cycles - k)
                for j in range(k, k + missed):
                    self.timing.put(j, {"wake_late_us": (late - (j - k) * period) / 1e3, "overrun": 1.0})
                self.overruns += missed
                k += missed
                self.cycles_done = k
                late -= missed * period
                if k >= self.scn.cycles:
                    break
            t_sync = time.monotonic_ns()
            send(self.bus, sync_id, self.proto.encode_sync(k))
            self.heartbeat(NodeState.RUNNING)
            # the answer may use the rest of this period; past the next deadline it is an overrun
            budget = max(0.0, (clock.deadline(k + 1) - time.monotonic_ns()) / 1e9)
            got = self.collect(k, budget)
            if got is None:
                self.overruns += 1
                self.timing.put(k, {"wake_late_us": late / 1e3, "overrun": 1.0})
                # late answers are overruns; only a drive that sends nothing at all is gone
                if time.monotonic() - self.drive_heard > self.opts.liveness_timeout:
                    raise DriveSilent(f"nothing heard from the drive for {self.opts.liveness_timeout:g} s "
                                      f"(at cycle {k})")
                k += 1
                self.cycles_done = k
                continue
            fb, st, t_rx = got
            self.step(k, fb, st, t_sync, t_rx, late)
            k += 1

    # -- lifecycle ---------------------------------------------------------------------------------
    def stop_drive(self) -> None:
        """Enable = 0 (zero torque) and Done: the drive ends its run too."""
        if not self.owns_drive:
            return  # e.g. another controller was on the bus: its drive is none of our business
        try:
            send(self.bus, self.proto.cmd.frame_id, self.proto.encode_cmd(0.0, self.cycles_done, False))
            for _ in range(3):  # a heartbeat can be lost on a busy bus; Done is idempotent
                send(self.bus, self.proto.ctrl_hb.frame_id,
                     self.proto.encode_heartbeat("controller", NodeState.DONE, self.hb.counter,
                                                 Mode.of(self.opts.mode)))
                time.sleep(0.01)
        except can.CanError as exc:
            self.rec.event(f"could not tell the drive to stop: {exc}", "ERROR", self.cycles_done)

    def stop(self, reason: str) -> None:
        self.exit_reason = reason  # close() tells the drive Enable = 0 and Done

    def finished(self) -> int:
        self.exit_reason = "completed"
        return 0

    def result(self) -> dict:
        tr = self.timing
        timing = {}
        if tr.length:
            timing = {key: percentiles(tr.column(key)) for key in ("wake_late_us", "rtt_us", "cmd_to_fb_us")}
        return {
            "role": "controller", "mode": self.opts.mode, "bus": self.opts.bus,
            "exit": self.exit_reason, "cycles_planned": self.scn.cycles, "cycles_done": self.cycles_done,
            "overruns": self.overruns, "stale_frames": self.stale_frames, "clamped": self.node.clamped,
            "drive_faults": self.drive_faults, "priority": self.priority, "timing": timing,
            "ignored_frames": self.census.as_dict(), "bus_counters": bus_counters(self.bus),
        }

    def close(self) -> None:
        """Every step on its own: one that fails must not cost the others (the drive's stop first)."""
        run_all((
            self.stop_drive,
            lambda: self.node.trace.save(self.opts.out_dir / "controller.npz"),
            lambda: self.timing.save(self.opts.out_dir / "timing.npz"),
            lambda: write_result(self.opts, "controller", self.result()),
            lambda: self.rec.event(f"controller exits: {self.exit_reason}", "INFO", self.cycles_done),
            self.rec.close,
            self.bus.shutdown,
        ))


def run_controller(scn: Scenario, opts: NodeOptions) -> int:
    """Run the scenario's control law for its duration; 0 on a clean end."""
    return run_node("controller", opts, lambda: _ControllerRun(scn, opts),
                    expected=(DriveSilent, BusBusy, ControlError))
