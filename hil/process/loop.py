"""The one loop: the per-period exchange of a master and a drive, the same in every mode.

As a simulator steps the same blocks whatever drives its clock, a mode here only picks a clock and a
transport; the step is written once:

- offline: a virtual clock (time passes only while nothing is in flight); :class:`MemoryLink` hands
  the master's frames to the drive side and its answers back;
- lockstep: no clock, the opened periods are time (canhil: SYNC); :class:`BusLink` over python-can;
- realtime: absolute wall-clock deadlines (:class:`WallClock`); :class:`BusLink` over python-can.

:class:`MasterLoop` runs a profile's :class:`~hil.wire.profile.MasterSide` with a control law (offline
and in the controller process); :class:`DriveLoop` feeds a profile's
:class:`~hil.wire.profile.DriveSide` the frames from a bus (the plant process; offline the
:class:`MemoryLink` calls the drive side itself). The final-period convention lives here alone: after
the last command one more period is opened and answered, so the drive applies that command over a
whole period, in every mode.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from typing import Any, Protocol, cast

import can

from hil.clock import PeriodicClock
from hil.log.trace import Trace
from hil.wire.census import FrameCensus
from hil.wire.profile import DriveSide, DriveSilent, Feedback, Frame, MasterSide, PlantPort

TIMING_COLUMNS = ("wake_late_us", "rtt_us", "cmd_to_fb_us", "overrun")
STARTUP_POLL = 0.05  # s: how often start-up asks the master what to send


class Link(Protocol):
    """Where frames travel: the bus, or memory."""

    stop_spacing: float  # s between the frames of a stop sequence (a busy bus may drop one)

    def send(self, frames: Sequence[Frame]) -> None: ...
    def recv(self, timeout: float) -> Frame | None: ...


class Clock(Protocol):
    """The master's clock: liveness time ``now()`` in s; period k opens at ``wait(k)`` (its lateness in
    ns); ``budget(k)`` is how long period k's answer may take (None: the liveness timeout)."""

    realtime: bool

    def now(self) -> float: ...
    def begin(self) -> None: ...
    def wait(self, k: int) -> int: ...
    def budget(self, k: int) -> float | None: ...


# -- clocks ------------------------------------------------------------------------------------------
class VirtualClock:
    """Offline: time passes only while nobody has anything to say (the start-up handshake)."""

    realtime = False

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def advance(self, dt: float) -> None:
        self.t += max(dt, 0.0)

    def begin(self) -> None:
        return None

    def wait(self, k: int) -> int:
        return 0

    def budget(self, k: int) -> float | None:
        return None


class LockstepClock(VirtualClock):
    """Lockstep: a period opens as soon as the previous one is answered; liveness on the wall clock."""

    def now(self) -> float:
        return time.monotonic()


class WallClock:
    """Realtime: period k opens at the absolute deadline t0 + k * dt; its answer may take until k + 1."""

    realtime = True

    def __init__(self, period: float, start_delay: float = 0.0, spin_us: float = 0.0) -> None:
        self.period, self.start_delay, self.spin_us = period, start_delay, spin_us
        self.clock: PeriodicClock | None = None

    def now(self) -> float:
        return time.monotonic()

    def begin(self) -> None:
        self.clock = PeriodicClock(self.period, time.monotonic_ns() + int(self.start_delay * 1e9), self.spin_us)

    def wait(self, k: int) -> int:
        assert self.clock is not None
        return self.clock.wait(k)

    def budget(self, k: int) -> float | None:
        assert self.clock is not None
        return max(0.0, (self.clock.deadline(k + 1) - time.monotonic_ns()) / 1e9)

    @property
    def period_ns(self) -> int:
        assert self.clock is not None
        return self.clock.period_ns


# -- transports --------------------------------------------------------------------------------------
class BusLink:
    """Frames over a python-can bus. With ``notifier`` the bus is read by one ``can.Notifier`` that a
    profile may add listeners to (the canopen library's Network); the loop reads a buffer on it.

    A bus that offers ``send_frames``/``recv_data`` (unixcan) carries the frames without a
    ``can.Message`` each way (the same frames, two of them every period on each side), and the frames
    of one ``send`` back to back."""

    stop_spacing = 0.01

    def __init__(self, bus: can.BusABC, notifier: bool = False) -> None:
        self.bus = bus
        self.census = FrameCensus()  # frames nobody here took, by kind (error frames never leave recv)
        self.notifier: can.Notifier | None = None
        self._reader: can.BufferedReader | None = None
        if notifier:
            self._reader = can.BufferedReader()
            self.notifier = can.Notifier(bus, [self._reader], timeout=0.05)
        self._send_frames = getattr(bus, "send_frames", None)
        self._recv_data = None if notifier else getattr(bus, "recv_data", None)
        if self._send_frames is not None:
            # unixcan neither refuses a frame (no transmit queue to fill) nor drops one for a receiver
            # that reads (it holds it): the stop sequence needs no spacing there
            self.stop_spacing = 0.0

    def send(self, frames: Sequence[Frame]) -> None:
        if self._send_frames is not None:
            if frames:
                self._send_frames(frames)
            return
        for f in frames:
            dlc = f.dlc if f.is_remote_frame and f.dlc is not None else None
            self.bus.send(
                can.Message(
                    arbitration_id=f.arbitration_id,
                    data=f.data,
                    is_extended_id=f.is_extended_id,
                    is_remote_frame=f.is_remote_frame,
                    is_fd=f.is_fd,
                    dlc=dlc,
                )
            )

    def recv(self, timeout: float) -> Frame | None:
        if self._recv_data is not None:
            return self._recv_fields(timeout)
        end = time.monotonic() + timeout
        while True:
            remaining = max(0.0, end - time.monotonic())
            msg = self._reader.get_message(remaining) if self._reader is not None else self.bus.recv(remaining)
            if msg is None:
                return None
            if msg.is_error_frame:
                self.census.count(msg, "error")
            else:
                return Frame(
                    msg.arbitration_id,
                    bytes(msg.data) if not msg.is_remote_frame else b"",
                    msg.is_extended_id,
                    msg.is_remote_frame,
                    msg.dlc if msg.is_remote_frame else None,
                    msg.is_fd,
                )
            if remaining <= 0:
                return None

    def _recv_fields(self, timeout: float) -> Frame | None:
        """recv() through the bus's ``recv_data``: the frame's fields, no can.Message."""
        assert self._recv_data is not None
        got = self._recv_data(timeout)
        end = None
        while got is not None:
            arbitration_id, data, ext, rtr, dlc, fd, err = got
            if not err:
                return Frame(arbitration_id, data, ext, rtr, dlc if rtr else None, fd)
            self.census.count(Frame(arbitration_id, b"", ext, rtr, None, fd), "error")
            if end is None:  # error frames cost time too: the rest of the timeout for the next frame
                end = time.monotonic() + timeout
            remaining = end - time.monotonic()
            if remaining <= 0:
                return None
            got = self._recv_data(remaining)
        return None

    def heard_before_join(self, span: float) -> tuple[list[Frame], float] | None:
        """The frames of the ``span`` seconds before this node joined the bus, from nodes still on it,
        and how long ago (s) it joined; None where the bus keeps no such record (only listening
        tells) — see ``hil.bus.unixcan.UnixCanBus.heard_before_join``."""
        history = getattr(self.bus, "heard_before_join", None)
        joined = getattr(self.bus, "joined_at", None)
        if history is None or joined is None:
            return None
        msgs = history(span)
        if msgs is None:
            return None
        frames = [
            Frame(
                m.arbitration_id,
                bytes(m.data) if not m.is_remote_frame else b"",
                m.is_extended_id,
                m.is_remote_frame,
                m.dlc if m.is_remote_frame else None,
                m.is_fd,
            )
            for m in msgs
            if not m.is_error_frame
        ]
        return frames, time.monotonic() - joined

    def close(self) -> None:
        if self.notifier is not None:
            self.notifier.stop()


class MemoryLink:
    """Offline: the master's frames go straight to the drive side, its answers come back in order.
    When nothing is in flight, virtual time passes and the drive's own clock (heartbeats) runs."""

    stop_spacing = 0.0

    def __init__(self, drive: DriveSide, plant: PlantPort, clock: VirtualClock) -> None:
        self.drive, self.plant, self.clock = drive, plant, clock
        self.inbox: deque[Frame] = deque()

    def send(self, frames: Sequence[Frame]) -> None:
        drive = self.drive
        for f in frames:
            if drive.accepts(f):
                self.inbox.extend(drive.on_frame(f, self.plant, self.clock.t))

    def recv(self, timeout: float) -> Frame | None:
        if not self.inbox:
            self.clock.advance(timeout)
            self.inbox.extend(self.drive.cyclic(self.plant, self.clock.now()))
        return self.inbox.popleft() if self.inbox else None


# -- the master's loop ------------------------------------------------------------------------------
RETRY_S = 0.2  # lockstep: no answer for this long -> open the period again
Event = Callable[[str, str, int], None]  # (text, level, cycle)


class MasterLoop:
    """Start-up, then per period: open it, collect its feedback, run the law, send the command."""

    def __init__(
        self,
        master: MasterSide,
        compute: Callable[[int, Feedback], float],
        link: Link,
        clock: Clock,
        *,
        cycles: int,
        startup_timeout: float = 20.0,
        liveness_timeout: float = 2.0,
        bus_name: str = "",
        event: Event | None = None,
        on_cycle: Callable[[int], None] | None = None,
        on_ready: Callable[[], None] | None = None,
        timing: Trace | None = None,
    ) -> None:
        self.master, self.compute, self.link, self.clock = master, compute, link, clock
        self.cycles = cycles
        self.startup_timeout, self.liveness_timeout = startup_timeout, liveness_timeout
        self.bus_name = bus_name
        self.event: Event = event or (lambda text, level, cycle: None)
        self.on_cycle, self.on_ready = on_cycle, on_ready
        self.timing = timing
        self.cycles_done = 0
        self.overruns = 0
        self.retries = 0  # lockstep: periods opened again because no answer came (a frame was lost)
        self.fused_cycles = 0  # offline: periods the profile's fused step ran (MasterSide.fused_offline)
        self.drive_faults: list[str] = []
        self.owns_drive = False  # start-up succeeded; only then may we stop the drive
        self.heard = 0.0  # liveness time of the last frame from the drive
        self._sent_at: dict[int, int] = {}  # cycle -> command send time (ns)
        self._last_echo: int | None = None
        # a profile without liveness checks of its own: no call per frame for them
        self._checks = type(master).check is not MasterSide.check
        # realtime, answers matched by order (MIT): what arrived before a period opens goes to the
        # master first (see _close_period)
        self._in_order = clock.realtime and type(master).answers_in_order
        self._write_timing = timing.writer(TIMING_COLUMNS) if timing is not None else None

    def run(self) -> None:
        self.start()
        self.periods()

    # -- start-up ----------------------------------------------------------------------------------
    def start(self) -> None:
        m, clock = self.master, self.clock
        now = clock.now()
        self.link.send(m.startup(now))
        deadline = now + self.startup_timeout
        look_back = m.listen_s > 0
        while not m.ready(clock.now()):
            now = clock.now()
            if now >= deadline:
                raise DriveSilent(
                    f"{m.waiting_for()} on bus {self.bus_name!r} within {self.startup_timeout:g} s: "
                    "is the drive (hil plant) running on this bus?"
                )
            self.link.send(m.cyclic(now))
            if look_back:  # after our first heartbeat: see _heard_before
                look_back = False
                if self._heard_before(m.listen_s):
                    continue
            frame = self.link.recv(STARTUP_POLL)
            if frame is not None and m.accepts(frame):
                self._deliver(frame, 0)
        self.owns_drive = True
        self.heard = clock.now()
        clock.begin()
        if self.on_ready is not None:
            self.on_ready()

    def _heard_before(self, span: float) -> bool:
        """Start-up must have heard the bus for ``span`` s (no other master, the drive not busy): where
        the bus keeps a record of its traffic, what was on it in the ``span`` s before this node joined
        counts as heard, so start-up need not wait for it. The frames go through the master as if
        received; so does everything received since the join, which includes every frame sent before
        our first heartbeat (sent just before this): of two masters starting together, the later one
        to look hears the other's heartbeat. False where the bus cannot tell: listen the whole span."""
        history = getattr(self.link, "heard_before_join", None)
        got = history(span) if history is not None else None
        if got is None:
            return False
        frames, ago = got
        m = self.master
        for frame in frames:
            if m.accepts(frame):
                self._deliver(frame, 0)
        while (frame := self.link.recv(0.0)) is not None:
            if m.accepts(frame):
                self._deliver(frame, 0)
        m.heard_since(self.clock.now() - ago - span)
        return True

    # -- periods -----------------------------------------------------------------------------------
    def periods(self) -> None:
        clock, m = self.clock, self.master
        k = 0
        if self._in_memory():
            self._memory_periods(
                cast(MemoryLink, self.link)
            )  # offline: the same calls without the bus path's machinery
            k = self.cycles
        elif isinstance(clock, LockstepClock):
            self._lockstep_periods()
            return
        while k < self.cycles:
            late = clock.wait(k)
            if clock.realtime and late >= (period := clock.period_ns):  # type: ignore[attr-defined]
                # missed whole periods (preempted, a slow answer): count them, do not try to catch
                # up by running cycles back to back, which would only push the lateness forward
                missed = min(late // period, self.cycles - k)
                for j in range(k, k + missed):
                    self._timing(j, {"wake_late_us": (late - (j - k) * period) / 1e3, "overrun": 1.0})
                self.overruns += missed
                k += missed
                self.cycles_done = k
                late -= missed * period
                if k >= self.cycles:
                    break
            if self._in_order:
                self._close_period(k)
            t_open = time.monotonic_ns()
            self.link.send(m.open_period(k))
            due = m.cyclic(clock.now())  # a heartbeat every 100 ms; nothing to send in most periods
            if due:
                self.link.send(due)
            budget = clock.budget(k)
            if budget is None:  # lockstep: the opening frame or its answer may be lost: open the period again
                got = self._collect_retrying(k)
            else:
                got = self.collect(k, budget)
            if got is None:
                if not clock.realtime:
                    raise DriveSilent(
                        f"the drive did not answer period {k} within {self.liveness_timeout:g} s "
                        f"({self.retries} period(s) opened again so far)"
                    )
                # late answers are overruns; only a drive that sends nothing at all is gone
                self.overruns += 1
                self._timing(k, {"wake_late_us": late / 1e3, "overrun": 1.0})
                if clock.now() - self.heard > self.liveness_timeout:
                    raise DriveSilent(f"nothing heard from the drive for {self.liveness_timeout:g} s (at cycle {k})")
                k += 1
                self.cycles_done = k
                continue
            fb, t_rx = got
            self.step(k, fb, t_open, t_rx, late)
            k += 1
        # the final period: the drive applies the last command over a whole period too, as offline
        if self.cycles_done == self.cycles:
            clock.wait(self.cycles)
            if self._in_order:
                self._close_period(self.cycles)
            self.link.send(m.open_period(self.cycles))
            budget = clock.budget(self.cycles)
            self.collect(self.cycles, self.liveness_timeout if budget is None else budget)

    def _lockstep_periods(self) -> None:
        """Lockstep over a bus: the periods of :meth:`periods`, with a period's command sent together
        with the next period's opening (one hand-over to the bus: the drive wakes once for both, and
        its answer cannot come between them anyway), and the period's bookkeeping (its timing row,
        what ``on_cycle`` records) done after that, while the drive answers. The same frames in the
        same order, the same rows; both timing figures include the other frame's hand-over."""
        m, clock, send = self.master, self.clock, self.link.send
        timing = self._write_timing is not None
        command: Sequence[Frame] = ()  # the last period's command, not yet sent
        book: tuple[int, Feedback, int, int] | None = None  # the last period's, not yet done
        try:
            for k in range(self.cycles + 1):  # k == cycles: the final period (see periods())
                t_open = time.monotonic_ns()
                frames = [*command, *m.open_period(k)]
                if k < self.cycles:
                    frames += m.cyclic(clock.now())  # a heartbeat every 100 ms; nothing in most periods
                send(frames)
                if command:
                    if timing:
                        self._sent_at[k - 1] = time.monotonic_ns()
                    self.cycles_done = k
                    command = ()
                if book is not None:
                    done, book = book, None
                    self._book(*done, 0)
                if k == self.cycles:
                    self.collect(k, self.liveness_timeout)  # the drive applies the last command a whole period
                    return
                got = self._collect_retrying(k)  # the opening frame or its answer may be lost
                if got is None:
                    raise DriveSilent(
                        f"the drive did not answer period {k} within {self.liveness_timeout:g} s "
                        f"({self.retries} period(s) opened again so far)"
                    )
                fb, t_rx = got
                command = self._law(k, fb)
                book = (k, fb, t_open, t_rx)
        finally:
            if book is not None:  # an exit before the next opening went out: its rows too
                done, book = book, None
                self._book(*done, 0)

    def _close_period(self, k: int) -> None:
        """Realtime, answers without a period number (:attr:`MasterSide.answers_in_order`): before period
        k opens, the master closes the last one and is handed every frame already received. By
        causality none of them answers period k's request, not yet sent; matched by order, each must be
        counted against the request it does answer (a late reply against its own period's, a duplicate
        against none), or every later reply would be taken for the request after its own."""
        m, link, clock = self.master, self.link, self.clock
        m.close_period()
        while (frame := link.recv(0.0)) is not None:
            if not m.accepts(frame):
                _ignored(link, frame)
                continue
            now = clock.now()
            self._deliver(frame, k, now)  # feedback of a closed period: none (the master counts it stale)
            if self._checks:
                m.check(now)

    def _in_memory(self) -> bool:
        """Offline as run_offline builds it: MemoryLink's own send/recv (no subclass or instance that
        watches them), a virtual clock, no timing row."""
        link = self.link
        return (
            type(link) is MemoryLink
            and "send" not in vars(link)
            and "recv" not in vars(link)
            and type(self.clock) is VirtualClock
            and self.timing is None
        )

    def _memory_periods(self, link: MemoryLink) -> None:
        """Offline: the periods of :meth:`periods` with the drive side in memory. The master's and the
        drive side's methods are called with the same frames in the same order as over
        :class:`MemoryLink` (answers queue in its inbox; a period whose answer is not there takes
        the general path, where virtual time passes and the drive's own clock runs); what is left out
        is what a virtual clock makes constant: waits, budgets, timestamps, the timing row.

        A profile may run its ordinary periods itself (:meth:`MasterSide.fused_offline`: both sides'
        logic in one function, the same frames); the loop takes over for any period it leaves, and
        hands back at the next."""
        m, drive, plant, clock = self.master, link.drive, link.plant, link.clock
        inbox = link.inbox
        pop, extend = inbox.popleft, inbox.extend
        d_accepts, d_on_frame = drive.accepts, drive.on_frame
        m_accepts, m_on_frame, m_open, m_cyclic, m_command = (
            m.accepts,
            m.on_frame,
            m.open_period,
            m.cyclic,
            m.command,
        )
        fused = m.fused_offline(drive)
        compute, on_cycle, checks, cycles = self.compute, self.on_cycle, self._checks, self.cycles
        k = 0
        while k < cycles:
            opened = False
            if fused is not None:
                start = k
                k, opened = fused(self, plant, inbox, clock.t, k, cycles)
                self.fused_cycles += k - start
                if k >= cycles:
                    break
            if not opened:
                for f in m_open(k):
                    if d_accepts(f):
                        extend(d_on_frame(f, plant, clock.t))
                due = m_cyclic(clock.t)  # a heartbeat every 100 ms; nothing to send in most periods
                if due:
                    for f in due:
                        if d_accepts(f):
                            extend(d_on_frame(f, plant, clock.t))
            fb = None
            while inbox:  # what collect() reads before it has to wait
                frame = pop()
                if not m_accepts(frame):
                    _ignored(link, frame)
                    continue
                self.heard = now = clock.t
                try:
                    got = m_on_frame(frame, now)
                except ValueError as exc:  # as _deliver: logged, never used
                    self.event(f"bad frame from drive ignored: {exc}", "WARN", k)
                    got = None
                if checks:
                    m.check(now)
                if got is not None and got.cycle == k:
                    fb = got
                    break
            if fb is None:
                answer = self._collect_retrying(k)
                if answer is None:
                    raise DriveSilent(
                        f"the drive did not answer period {k} within {self.liveness_timeout:g} s "
                        f"({self.retries} period(s) opened again so far)"
                    )
                fb = answer[0]
            # step() without the timing row
            if fb.faults and not self.drive_faults:
                self.report_fault(k, fb)
            u = compute(k, fb)
            for f in m_command(k, u):
                if d_accepts(f):
                    extend(d_on_frame(f, plant, clock.t))
            self.cycles_done = k + 1
            if on_cycle is not None:
                on_cycle(k)
            k += 1

    def report_fault(self, k: int, fb: Feedback) -> None:
        """The first fault the drive reports: kept for the result, and an ERROR event."""
        self.drive_faults.append(f"drive reports {', '.join(fb.faults)} fault at cycle {k}")
        self.event(self.drive_faults[-1], "ERROR", k)

    def _collect_retrying(self, k: int) -> tuple[Feedback, int] | None:
        """Lockstep: a lost SYNC (or a lost answer) must not stall the run for good. No answer within
        RETRY_S: open period k again (the drive answers a repeated opening again without moving time);
        after liveness_timeout in all: None."""
        clock = self.clock
        now = clock.now()
        end = now + self.liveness_timeout
        while True:
            left = end - now
            got = self.collect(k, RETRY_S if left > RETRY_S else left if left > 0.0 else 0.0)
            now = clock.now()
            if got is not None or now >= end:
                return got
            self.retries += 1
            self.event(f"no answer to period {k} within {RETRY_S:g} s: opened again", "WARN", k)
            self.link.send(self.master.open_period(k))
            now = clock.now()

    def collect(self, k: int, timeout: float) -> tuple[Feedback, int] | None:
        """The feedback of period ``k`` and when it arrived (ns); None when the time is up."""
        clock, m = self.clock, self.master
        end = clock.now() + timeout
        while True:
            remaining = end - clock.now()
            if remaining <= 0:
                return None
            frame = self.link.recv(remaining)
            if frame is None:
                return None
            if not m.accepts(frame):
                _ignored(self.link, frame)
                continue
            now = clock.now()
            fb = self._deliver(frame, k, now)
            if self._checks:
                m.check(now)
            if fb is not None and fb.cycle == k:
                return fb, time.monotonic_ns()

    def _deliver(self, frame: Frame, cycle: int, now: float | None = None) -> Feedback | None:
        self.heard = self.clock.now() if now is None else now  # alive, even if its answers come late
        try:
            return self.master.on_frame(frame, self.heard)
        except ValueError as exc:  # a frame that does not decode: logged, never used
            self.event(f"bad frame from drive ignored: {exc}", "WARN", cycle)
            return None

    def step(self, k: int, fb: Feedback, t_open: int, t_rx: int, late_ns: int) -> None:
        """One period of the controller: the law on the feedback, the command out, the timing row."""
        self._command(k, fb)
        self._book(k, fb, t_open, t_rx, late_ns)

    def _command(self, k: int, fb: Feedback) -> None:
        """The law on period k's feedback and the command out."""
        self.link.send(self._law(k, fb))
        if self.timing is not None:  # offline has no timing: no bookkeeping for it either
            self._sent_at[k] = time.monotonic_ns()
        self.cycles_done = k + 1

    def _law(self, k: int, fb: Feedback) -> Sequence[Frame]:
        """The frames of period k's command: the law on its feedback."""
        if fb.faults and not self.drive_faults:
            self.report_fault(k, fb)
        return self.master.command(k, self.compute(k, fb))

    def _book(self, k: int, fb: Feedback, t_open: int, t_rx: int, late_ns: int) -> None:
        """Period k's timing row (after its command went out), then ``on_cycle(k)``."""
        if self._write_timing is not None:
            sent_at = self._sent_at
            sent_at.pop(k - 1024, None)  # an echo that old is never waited for
            if len(sent_at) > 2048:  # overruns skip cycles, so some k - 1024 never come by: prune
                for old in [c for c in sent_at if c < k - 1024]:
                    del sent_at[old]
            cmd_lat = math.nan
            echo = fb.command_echo
            if echo is not None and echo != self._last_echo and echo in sent_at:
                cmd_lat = (t_rx - sent_at[echo]) / 1e3
                self._last_echo = echo
            # wake_late_us, rtt_us, cmd_to_fb_us, overrun (TIMING_COLUMNS)
            self._write_timing(k, late_ns / 1e3, (t_rx - t_open) / 1e3, cmd_lat, 0.0)
        if self.on_cycle is not None:
            self.on_cycle(k)

    def _timing(self, k: int, row: dict[str, float]) -> None:
        if self.timing is not None:
            self.timing.put(k, row)

    def stop(self) -> None:
        """Zero torque and disable, on every exit path, if start-up made the drive ours."""
        if not self.owns_drive:
            return  # e.g. another controller was on the bus: its drive is none of our business
        frames = self.master.stop(self.cycles_done)
        for i, frame in enumerate(frames):
            if i and self.link.stop_spacing:  # between frames: after the last one nothing follows
                time.sleep(self.link.stop_spacing)
            self.link.send((frame,))


# -- the drive's loop ----------------------------------------------------------------------------------
class WallPlant(PlantPort, Protocol):
    """A plant port as the drive's loop sees it: ``catch_up`` moves realtime physics to the wall clock
    (lockstep: nothing), ``next_tick`` is when the loop must wake for it (lockstep: None)."""

    def catch_up(self, wall: float) -> None: ...
    def next_tick(self) -> float | None: ...


class DriveLoop:
    """Frames from the bus to the drive side and its answers back, until the master is done."""

    def __init__(
        self,
        drive: DriveSide,
        plant: WallPlant,
        link: Link,
        *,
        startup_timeout: float = 20.0,
        liveness_timeout: float = 2.0,
        safe_stop: Callable[[str], None] | None = None,
        after_answer: Callable[[], None] | None = None,
    ) -> None:
        self.drive, self.plant, self.link = drive, plant, link
        self.startup_timeout, self.liveness_timeout = startup_timeout, liveness_timeout
        self.safe_stop = safe_stop or (lambda why: None)
        # called once the answer to a frame is out: what may wait until then (lockstep: the period's
        # recording row) costs the master no time
        self.after_answer = after_answer
        self.exit_reason = "running"

    def run(self) -> None:
        drive, plant, link = self.drive, self.plant, self.link
        send, recv, after = link.send, link.recv, self.after_answer
        t_start = last_rx = time.monotonic()
        while not drive.done:
            now = time.monotonic()
            out = drive.cyclic(plant, now)
            if out:
                send(out)
            plant.catch_up(now)
            wake = now + 0.1
            due = drive.next_due(now)
            if due is not None and due < wake:
                wake = due
            if plant.started and (tick := plant.next_tick()) is not None and tick < wake:
                wake = tick
            frame = recv(wake - now if wake > now else 0.0)
            now = time.monotonic()
            if frame is None:
                if self._peer_gone(now, t_start, last_rx):
                    return
                continue
            last_rx = now
            plant.catch_up(now)
            if drive.accepts(frame):
                out = drive.on_frame(frame, plant, now)
                if out:
                    send(out)
                if after is not None:
                    after()
            else:
                _ignored(link, frame)
        self.exit_reason = drive.exit_reason or "the master finished"

    def _peer_gone(self, now: float, t_start: float, last_rx: float) -> bool:
        if not self.plant.started and now - t_start > self.startup_timeout:
            self.exit_reason = f"{self.drive.waiting_for()} within {self.startup_timeout:g} s"
            return True
        if self.plant.started and now - last_rx > self.liveness_timeout:
            self.exit_reason = f"controller silent for {self.liveness_timeout:g} s"
            self.safe_stop(self.exit_reason)
            return True
        return False


def _ignored(link: Any, frame: Frame) -> None:
    """A frame no side here takes: counted by kind where the link keeps a census (a bus link does)."""
    census = getattr(link, "census", None)
    if census is not None:
        census.count(frame)


def attach(side: Any, link: Any) -> None:
    """Hand a side the python-can bus (and the notifier, if it asked for one); offline: None."""
    side.attach(getattr(link, "bus", None), getattr(link, "notifier", None))
