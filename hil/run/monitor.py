"""``hil monitor``: watch a drive on a live bus (or in a candump log) through a profile, sending nothing.

The frames the profile's master side accepts (those from its drive) are decoded with the master's own
decoding — ``MasterSide.describe(frame)`` where the profile has it, else the profile's DBC by frame id,
else shown raw — and the monitor prints what the drive is doing: state and errors as they change, and
every ``--interval`` seconds a line with position, velocity, torque and the rate of each message.
``--rrd FILE`` also logs every value to a Rerun recording.

It never sends: the bus is opened with ``receive_own_messages=False``, in listen-only (error-passive)
state where the interface can (python-can ``BusState.PASSIVE``: PCAN, Kvaser, ...; on SocketCAN set
``ip link set CAN listen-only on`` yourself), and the monitor holds it only through :class:`ReadOnlyBus`,
which has no ``send``. On our ``unixcan`` bus it joins as a member senders never wait for.
"""

from __future__ import annotations

import math
import sys
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import can

from hil.bus.spec import open_bus, parse_bus_spec
from hil.wire.profile import Frame as WireFrame
from hil.wire.profile import MasterSide, Profile, ProfileSettings, get_profile

_SHOWN = ("state", "errors", "position", "velocity", "torque")


class ReadOnlyBus:
    """A python-can bus with receiving only: the monitor cannot send, by construction."""

    def __init__(self, bus: can.BusABC) -> None:
        self._bus = bus

    def recv(self, timeout: float) -> can.Message | None:
        return self._bus.recv(timeout)

    def shutdown(self) -> None:
        self._bus.shutdown()


def open_listen_only(spec: str) -> tuple[ReadOnlyBus, str]:
    """The bus, and how it listens ("listen-only" or why not)."""
    parsed = parse_bus_spec(spec)
    if parsed.interface == "unixcan" and "drop_when_full" not in parsed.options:
        parsed = parse_bus_spec(f"{spec},drop_when_full=True")  # a slow monitor never stalls the loop
    bus = open_bus(parsed, receive_own_messages=False)
    try:
        bus.state = can.BusState.PASSIVE
        how = "listen-only (interface state PASSIVE)"
    except Exception as exc:  # most interfaces: NotImplementedError
        how = (
            f"receive only; interface {parsed.interface!r} has no listen-only switch here "
            f"({type(exc).__name__}), and the monitor never sends"
        )
    return ReadOnlyBus(bus), how


def _frame(msg: can.Message) -> WireFrame:
    return WireFrame(
        msg.arbitration_id,
        bytes(msg.data) if not msg.is_remote_frame else b"",
        msg.is_extended_id,
        msg.is_remote_frame,
        msg.dlc if msg.is_remote_frame else None,
    )


class Monitor:
    """Decodes the drive's frames against a profile and keeps what the drive is doing."""

    def __init__(
        self,
        profile: Profile,
        node: int | None,
        options: dict[str, Any] | None = None,
        out: TextIO = sys.stdout,
        interval: float = 1.0,
        recording: Any = None,
    ) -> None:
        self.profile = profile
        self.master: MasterSide = profile.make_master(
            ProfileSettings(mode="realtime", node=node, options=options or {})
        )
        self.out, self.interval, self.rec = out, interval, recording
        self.dbc = None
        if profile.dbc is not None and Path(profile.dbc).suffix.lower() == ".dbc" and Path(profile.dbc).is_file():
            from hil.wire.codec import DbcCodec

            self.dbc = DbcCodec(profile.dbc)
        self.values: dict[str, float | str] = {}
        self.counts: Counter[str] = Counter()
        self.window: Counter[str] = Counter()
        self.other_frames = 0
        self.bad_frames = 0
        self.t0: float | None = None
        self.last_line: float | None = None

    # -- decoding -------------------------------------------------------------------------------------
    def describe(self, frame: WireFrame) -> tuple[str, dict[str, float | str]]:
        describe = getattr(self.master, "describe", None)
        if describe is not None:
            return describe(frame)
        if self.dbc is not None:
            codec = self.dbc.by_id.get(frame.arbitration_id)
            if codec is not None:
                return codec.name, dict(zip(codec.signals, (float(v) for v in codec.decode(frame.data)), strict=True))
        return f"0x{frame.arbitration_id:03X}", {"data": frame.data.hex() if not frame.is_remote_frame else "RTR"}

    def feed(self, msg: can.Message, t: float) -> None:
        if msg.is_error_frame:
            return
        if self.t0 is None:
            self.t0 = self.last_line = t
        rel = t - self.t0
        frame = _frame(msg)
        if not self.master.accepts(frame):
            self.other_frames += 1
        else:
            try:
                name, values = self.describe(frame)
            except ValueError as exc:  # the codec's FrameError is one
                self.bad_frames += 1
                self.print(f"{rel:9.3f} s  bad frame 0x{frame.arbitration_id:03X} [{frame.data.hex()}]: {exc}")
            else:
                self.counts[name] += 1
                self.window[name] += 1
                self.update(rel, name, values)
        assert self.last_line is not None
        if t - self.last_line >= self.interval:
            self.status(rel, t - self.last_line)
            self.last_line = t

    def update(self, rel: float, name: str, values: dict[str, float | str]) -> None:
        for key in ("state", "errors"):
            if key in values and values[key] != self.values.get(key):
                before = self.values.get(key)
                self.print(f"{rel:9.3f} s  {key} {before if before is not None else '-'} -> {values[key]}  ({name})")
                if self.rec is not None:
                    import rerun as rr

                    self.rec.set_time("bus_time", duration=rel)
                    self.rec.log(
                        "monitor/events",
                        rr.TextLog(f"{key}: {values[key]}", level="WARN" if key == "errors" else "INFO"),
                    )
        self.values.update(values)
        if self.rec is not None:
            import rerun as rr

            self.rec.set_time("bus_time", duration=rel)
            for key, value in values.items():
                if isinstance(value, float | int) and math.isfinite(value):
                    self.rec.log(f"monitor/{name}/{key}", rr.Scalars([float(value)]))

    # -- output ---------------------------------------------------------------------------------------
    def print(self, line: str) -> None:
        print(line, file=self.out, flush=True)

    def status(self, rel: float, span: float) -> None:
        keys = [k for k in _SHOWN if k in self.values] or list(self.values)[:10]  # DBC fallback: its signals
        parts = []
        for key in keys:
            v = self.values[key]
            parts.append(f"{key} {v:.6g}" if isinstance(v, float) else f"{key} {v}")
        rates = "  ".join(f"{name} {n / span:.1f}/s" for name, n in sorted(self.window.items()))
        self.print(f"{rel:9.3f} s  {'  '.join(parts) or 'nothing from the drive yet'}  |  {rates or 'no frames'}")
        self.window.clear()

    def summary(self) -> None:
        total = sum(self.counts.values())
        self.print(
            f"frames from the drive: {total} ({', '.join(f'{k} {v}' for k, v in sorted(self.counts.items()))})"
            f"; other frames: {self.other_frames}; not decodable: {self.bad_frames}; sent: 0"
        )


def _live(bus: ReadOnlyBus, duration: float | None) -> Iterator[tuple[can.Message | None, float]]:
    end = None if duration is None else time.monotonic() + duration
    while end is None or time.monotonic() < end:
        timeout = 0.2 if end is None else max(0.0, min(0.2, end - time.monotonic()))
        msg = bus.recv(timeout)
        yield msg, time.monotonic()


def run_monitor(
    profile_name: str,
    *,
    node: int | None = None,
    bus: str | None = None,
    log: Path | None = None,
    duration: float | None = None,
    interval: float = 1.0,
    rrd: Path | None = None,
    options: dict[str, Any] | None = None,
    out: TextIO = sys.stdout,
) -> int:
    profile = get_profile(profile_name)
    recording = None
    if rrd is not None:
        import rerun as rr

        recording = rr.RecordingStream("canhil", recording_id=f"monitor-{profile.name}")
        recording.save(str(rrd))
    mon = Monitor(profile, node, options, out=out, interval=interval, recording=recording)
    try:
        if log is not None:
            if not log.is_file():
                raise FileNotFoundError(f"--log: {log} does not exist")
            mon.print(f"monitor: profile {profile.name}, log {log}")
            for msg in can.LogReader(str(log)):
                mon.feed(msg, msg.timestamp)
            if mon.t0 is not None and mon.last_line is not None:
                mon.status(msg.timestamp - mon.t0, max(msg.timestamp - mon.last_line, 1e-9))
        else:
            assert bus is not None
            ro, how = open_listen_only(bus)
            mon.print(f"monitor: profile {profile.name}, bus {bus}: {how}")
            try:
                for frame, t in _live(ro, duration):
                    if frame is not None:
                        mon.feed(frame, t)
                    elif mon.last_line is not None and t - mon.last_line >= interval:
                        mon.status(t - (mon.t0 or t), t - mon.last_line)
                        mon.last_line = t
            except KeyboardInterrupt:
                pass
            finally:
                ro.shutdown()
        mon.summary()
    finally:
        if recording is not None:
            recording.flush()
            recording.disconnect()
    return 0


def register(sub: Any) -> None:
    p = sub.add_parser(
        "monitor",
        help="decode a live bus (or a candump log) against a drive profile; sends nothing",
        description="Watch a drive: state, errors, position, velocity, torque and message rates, "
        "decoded as the profile's controller side decodes them. Listen-only where the interface "
        "supports it; never sends a frame. Use it before enabling torque on a real drive.",
    )
    p.add_argument("--profile", default="canhil", help="drive profile (hil profiles lists them; default canhil)")
    p.add_argument("--node", type=int, help="the drive's node id (default: the profile's)")
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--bus", help="bus spec, e.g. socketcan:can0, pcan:PCAN_USBBUS1,bitrate=250000")
    src.add_argument("--log", type=Path, help="a bus log instead (candump -l, .asc, .blf ...)")
    p.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    p.add_argument("--interval", type=float, default=1.0, help="seconds between status lines (default 1)")
    p.add_argument("--rrd", type=Path, help="also log every decoded value to this Rerun recording")
    p.add_argument(
        "--option",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a profile option, e.g. units_per_turn=1 or t_max=12 (repeatable)",
    )
    p.set_defaults(func=cmd_monitor)


def parse_options(items: list[str]) -> dict[str, Any]:
    import tomllib

    options: dict[str, Any] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"--option {item!r}: expected KEY=VALUE")
        try:
            options[key.strip()] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            options[key.strip()] = text
    return options


def cmd_monitor(args: Any) -> int:
    try:
        options = parse_options(args.option)
        return run_monitor(
            args.profile,
            node=args.node,
            bus=args.bus,
            log=args.log,
            duration=args.duration,
            interval=args.interval,
            rrd=args.rrd,
            options=options,
        )
    except (ValueError, FileNotFoundError) as exc:  # ProfileError and bad options are ValueErrors
        print(f"hil monitor: error: {exc}", file=sys.stderr)
        return 2
