"""The canhil profile's offline periods in one function: both sides' per-period logic inlined.

An offline period over a MemoryLink is a dozen method calls between the two sides of the profile
(:mod:`hil.wire.profiles.canhil`), each looking up its state again: SYNC out of the master, into the
drive, EncoderFb and DriveStatus back, TorqueCmd out and in. :func:`fused_periods` runs the same steps
in one loop with the state in locals: the master encodes SYNC k, the drive decodes it, opens the
plant's period and encodes its answers, the master decodes them into the period's Feedback, the law
runs, the master encodes the command with its counter and E2E CRC, the drive checks the CRC and the
counter and applies the torque. Every frame is encoded and decoded by the same codec functions as in a
lockstep run, so the values are quantised as on the bus; both sides' attributes are kept as their own
methods keep them, so the sides can take over at any period boundary (and they do for everything out
of the ordinary: a SYNC the plant does not expect, a heartbeat due, an answer that does not decode, a
period already open). Bit for bit the general path: tests/scenarios/test_fused_offline.py runs every
scenario variant both ways.

It imports nothing of the sides' module (which builds it: :meth:`CanhilMaster.fused_offline`); the
steps it inlines are named after the methods they stand for.
"""

from __future__ import annotations

from collections import deque
from typing import Any

from hil.wire.codec import FrameError
from hil.wire.frames import DriveState
from hil.wire.profile import NO_EXTRA, Feedback, Frame, FusedPeriods, OfflineLoop, PlantPort

_STATES = dict(DriveState._value2member_map_)  # Drive_State value -> DriveState (an unknown one: FAULT)
_FAULT = DriveState.FAULT
_WATCHDOG = ("watchdog",)
_LATCHED = ("latched",)
_NONE: tuple[str, ...] = ()

# methods whose logic is inlined here: a side that has one of them replaced on the instance (a test
# watching frames) keeps the general path
_MASTER_INLINED = ("accepts", "on_frame", "open_period", "command", "cyclic", "check", "_feedback")
_DRIVE_INLINED = ("accepts", "on_frame", "_on_sync", "_answer", "_check_counter", "_counter_rejected")


def fused_periods(master: Any, drive: Any) -> FusedPeriods | None:
    """The fused periods of a CanhilMaster and a CanhilDrive (the caller checks their exact types), or
    None where the general path must run: instance overrides, or sides that do not talk to each other
    (another node id, another DBC's frame ids)."""
    if any(name in vars(master) for name in _MASTER_INLINED) or any(name in vars(drive) for name in _DRIVE_INLINED):
        return None
    ids = (master._sync_id, master._cmd_id, master.fb_id, master.st_id)
    if ids != (drive._sync_id, drive._cmd_id, drive._fb_id, drive._status_id):
        return None
    if not (drive.accepts(Frame(master._sync_id)) and drive.accepts(Frame(master._cmd_id))):
        return None
    if not (master.accepts(Frame(drive._fb_id)) and master.accepts(Frame(drive._status_id))):
        return None

    def run(
        loop: OfflineLoop, plant: PlantPort, inbox: deque[Frame], now: float, k: int, cycles: int
    ) -> tuple[int, bool]:
        return _run(master, drive, loop, plant, inbox, now, k, cycles)

    return run


def _run(
    master: Any, drive: Any, loop: OfflineLoop, plant: PlantPort, inbox: deque[Frame], now: float, k: int, cycles: int
) -> tuple[int, bool]:
    # the master's heartbeat: cyclic(now) sends nothing while the clock stands before its next beat
    hb_next = master.hb.next
    if inbox or hb_next is None or now >= hb_next or k >= cycles:
        return k, False
    # the master's side
    encode_sync, encode_cmd = master._encode_sync, master._encode_cmd
    decode_fb, decode_status = master._decode_fb, master._decode_status
    sync_id, cmd_id, fb_id, st_id = master._sync_id, master._cmd_id, master.fb_id, master.st_id
    answer_data: dict[int, bytes] = master._answer_data
    cpu = master.cpu
    # the drive's side
    decode_sync, decode_cmd = drive._decode_sync, drive._decode_cmd
    encode_fb, encode_status = drive._encode_fb, drive._encode_status
    crc_problem = drive._cmd_crc_problem
    # the command's encode and its check-and-decode compiled with the CRC in them, where the sides use
    # the codec's own functions (a test may have put others in): the same bytes, one call each
    m_codec, d_codec = master.codec, drive.codec
    encode_e2e = m_codec.cmd_e2e[0] if m_codec.cmd_e2e is not None and encode_cmd == m_codec.encode_cmd else None
    decode_e2e = (
        d_codec.cmd_e2e[1]
        if d_codec.cmd_e2e is not None and crc_problem == d_codec.cmd_crc_problem and decode_cmd == d_codec.cmd.decode
        else None
    )
    check_counter, counter_rejected = drive._check_counter, drive._counter_rejected
    d_on_frame = drive.on_frame
    lo, hi = drive._pos_range
    vlo, vhi = drive._vel_range
    span = hi - lo + 1
    # the plant and the loop
    expected_period, open_period, sample = plant.expected_period, plant.open_period, plant.sample
    open_and_sample = getattr(plant, "open_and_sample", None)
    stage = plant.stage
    compute, on_cycle = loop.compute, loop.on_cycle
    while k < cycles:
        # -- the drive must take SYNC k as the next period (anything else: its own general path)
        if expected_period() != k or master._want == k:
            return k, False
        # -- CanhilMaster.open_period(k): a new period (its answers are not seen yet)
        master.running = True
        answer_data.clear()
        master._want, master._complete, master._fb, master._st = k, False, None, None
        sync = encode_sync(k % 4294967296)
        # -- CanhilDrive.on_frame(SYNC) -> _on_sync(k): expected, so the plant moves one period on
        try:
            (kk,) = decode_sync(sync)
        except FrameError:
            inbox.extend(d_on_frame(Frame(sync_id, sync), plant, now))
            return k, True
        if kk != k:  # a DBC whose SYNC field does not carry k as it is: the drive's general path
            inbox.extend(d_on_frame(Frame(sync_id, sync), plant, now))
            return k, True
        if not drive.started:
            drive.started = True
            plant.event(f"SYNC 0: {drive.mode_name} run started", "INFO")
        if open_and_sample is None:
            open_period(k)
            drive.last_sync = k
            s = sample(k)
        else:  # a plant that runs the period and samples it in one call (LockstepPlant)
            s = open_and_sample(k)
            drive.last_sync = k  # (before the sample on the sides' path: nobody reads it in between)
        # -- CanhilDrive._answer: the encoder counter wraps, the velocity field clamps
        pos = s.position_counts
        vel = s.velocity_counts
        counts = pos if lo <= pos <= hi else (pos - lo) % span + lo
        if vel < vlo or vel > vhi:
            vel = vlo if vel < vlo else vhi
        if counts != pos or vel != s.velocity_counts:
            plant.reported(k, counts, vel)
        low = k & 0xFF
        rejected = s.rejected_frames
        status = encode_status(
            s.applied_torque,
            drive.counter,
            int(s.state),
            int(s.saturated),
            int(s.fault == "watchdog"),
            int(s.bad_frame),
            low,
            rejected if rejected < 255 else 255,
        )
        fb_data = encode_fb(counts, vel, low)
        drive._last_answer = (fb_data, status)
        # -- the loop hands both to CanhilMaster.on_frame; the second completes the period's feedback
        loop.heard = now
        try:
            fb = decode_fb(fb_data)
            st = decode_status(status)
        except ValueError:  # an answer that does not decode: the loop's collect logs and drops it
            inbox.extend((Frame(fb_id, fb_data), Frame(st_id, status)))
            return k, True
        if fb[2] != low or st[6] != low:  # (the same DBC both ways echoes k: a stale answer otherwise)
            inbox.extend((Frame(fb_id, fb_data), Frame(st_id, status)))
            return k, True
        answer_data[fb_id] = fb_data
        master._fb = fb
        answer_data[st_id] = status
        master._st = st
        master._complete = True
        # -- CanhilMaster._feedback
        torque, echo, state, saturated, watchdog, _, _, rejected = st
        feedback = Feedback(
            k,
            fb[0] / cpu,
            fb[1] / cpu,
            torque,
            bool(saturated),
            _STATES.get(state, _FAULT),
            _WATCHDOG if watchdog else _LATCHED if state == _FAULT else _NONE,
            rejected,
            k - ((k - echo) % 256),
            NO_EXTRA,
        )
        # -- the loop: a reported fault, the law
        if feedback.faults and not loop.drive_faults:
            loop.report_fault(k, feedback)
        u = compute(k, feedback)
        # -- CanhilMaster.command(k, u) -> CanhilDrive.on_frame(TorqueCmd): CRC, then counter, then apply
        cmd = encode_cmd(u, k, True) if encode_e2e is None else encode_e2e(u, k % 256, 1, 0)
        try:
            if decode_e2e is None:
                values = decode_cmd(cmd) if crc_problem(cmd) is None else None
            else:
                values = decode_e2e(cmd)  # None: the CRC does not match
        except FrameError:
            values = None
        if values is None:
            inbox.extend(d_on_frame(Frame(cmd_id, cmd), plant, now))  # rejected there, and counted
        else:
            torque, counter, enable, fault_reset, _crc = values
            last = drive._last_counter
            if last is not None and (counter - last) % 256 == 1:  # _check_counter's usual case
                drive._last_counter = counter
                problem = None
            else:
                problem = check_counter(counter)
            if problem:
                counter_rejected(counter, problem, plant)
            else:
                drive._counter_errors_in_row = 0
                drive.counter = counter
                # apply_torque(stage, torque, enable, fault_reset, plant.time)
                t = plant.time
                stage.feed_watchdog(t)
                if stage.state == _FAULT:
                    if fault_reset or not enable:
                        stage.clear_fault()
                elif enable:
                    stage.enable()
                    stage.set_torque(torque, t)
                else:
                    stage.disable()
        k += 1
        loop.cycles_done = k
        if on_cycle is not None:
            on_cycle(k - 1)
    return k, False
