"""``hil replay LOG``: decode a CAN frame log with the DBC into a Rerun recording.

Reads every log format python-can knows (can-utils ``candump -l`` .log, .asc, .blf, .csv, .trc),
decodes each frame with the DBC codec, and writes one entity per message (``/bus/<Message>``,
one series per signal) on a ``bus_time`` timeline (seconds since the first frame) plus a
``frame`` sequence. Frames the DBC does not know, or that do not decode, are counted and listed
as events, never silently dropped.
"""

from __future__ import annotations

import argparse
import io
import math
import sys
from collections import Counter, defaultdict
from collections.abc import Iterator
from pathlib import Path

import can
import numpy as np

from hil.wire.codec import DbcCodec, FrameError
from hil.wire.profiles.canhil import DBC as DEFAULT_DBC


class ReplayError(ValueError):
    """The log cannot be read."""


def decode_log(log: Path, dbc: Path = DEFAULT_DBC) -> tuple[dict[str, dict], Counter, list[str]]:
    """{message: {"t": [...], "frame": [...], "values": [[...], ...], "signals": names}}, unknown ids,
    errors."""
    if not log.is_file():
        raise ReplayError(f"log file {log} does not exist")
    codec = DbcCodec(dbc)
    series: dict[str, dict] = defaultdict(lambda: {"t": [], "frame": [], "values": []})
    unknown: Counter = Counter()
    errors: list[str] = []
    t0 = None
    for i, (where, msg) in enumerate(_frames(log)):
        if not math.isfinite(msg.timestamp):
            # a NaN time would silently drop the message's whole series from every time-based view
            raise ReplayError(f"{log}: {where}: timestamp {msg.timestamp!r} is not a finite number")
        if msg.is_error_frame or msg.is_remote_frame:
            continue
        t0 = msg.timestamp if t0 is None else t0
        mc = codec.by_id.get(msg.arbitration_id)
        if mc is None:
            unknown[msg.arbitration_id] += 1
            continue
        try:
            values = mc.decode(msg.data)
        except FrameError as exc:
            errors.append(f"frame {i} at {msg.timestamp - t0:.6f} s: {exc}")
            continue
        s = series[mc.name]
        s["signals"] = mc.signals
        s["t"].append(msg.timestamp - t0)
        s["frame"].append(i)
        s["values"].append([float(v) for v in values])
    return dict(series), unknown, errors


def _frames(log: Path) -> Iterator[tuple[str, can.Message]]:
    """(where, frame) for every frame; a line or record that does not parse is a ReplayError naming it.

    candump -l logs are read line by line so that an error names the line; other formats through
    python-can's readers, naming the frame's index."""
    if log.suffix.lower() == ".log":
        try:
            lines = log.read_text(encoding="utf-8").splitlines()
        except (OSError, UnicodeDecodeError) as exc:
            raise ReplayError(f"cannot read {log}: {exc}") from exc
        for n, line in enumerate(lines, 1):
            if not line.strip():
                continue
            try:
                msgs = list(can.CanutilsLogReader(io.StringIO(line + "\n")))
            except Exception as exc:
                raise ReplayError(
                    f"{log}: line {n}: not a candump -l line ({type(exc).__name__}: {exc}): {line[:80]!r}"
                ) from exc
            for msg in msgs:
                yield f"line {n}", msg
        return
    try:
        reader = can.LogReader(str(log))
    except Exception as exc:
        raise ReplayError(f"cannot read {log}: {exc}") from exc
    i = 0
    try:
        for i, msg in enumerate(reader):
            yield f"frame {i}", msg
    except ReplayError:
        raise
    except Exception as exc:
        raise ReplayError(f"{log}: after frame {i}: cannot parse ({type(exc).__name__}: {exc})") from exc


def replay_to_rerun(log: Path, out: Path, dbc: Path = DEFAULT_DBC, application_id: str = "canhil") -> dict:
    import rerun as rr

    series, unknown, errors = decode_log(log, dbc)
    rec = rr.RecordingStream(application_id, recording_id=f"replay-{log.stem}")
    rec.save(str(out))
    for name, s in series.items():
        rec.log(f"bus/{name}", rr.SeriesLines(names=list(s["signals"])), static=True)
        values = np.asarray(s["values"], dtype=float)
        n, k = values.shape
        cols = rr.Scalars.columns(scalars=values.ravel())
        if k > 1:
            cols = cols.partition(lengths=np.full(n, k))
        rec.send_columns(
            f"bus/{name}",
            indexes=[
                rr.TimeColumn("bus_time", duration=np.asarray(s["t"])),
                rr.TimeColumn("frame", sequence=np.asarray(s["frame"], dtype=np.int64)),
            ],
            columns=cols,
        )
    for fid, count in sorted(unknown.items()):
        rec.log("bus/log", rr.TextLog(f"{count} frame(s) with id 0x{fid:X} not in {dbc.name}", level="WARN"))
    for err in errors[:1000]:
        rec.log("bus/log", rr.TextLog(err, level="ERROR"))
    rec.disconnect()
    return {"messages": {n: len(s["t"]) for n, s in series.items()}, "unknown": dict(unknown), "errors": len(errors)}


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "replay",
        help="decode a bus log (candump -l, .asc, .blf ...) into a Rerun recording",
        description="Decode every frame of a CAN log with the DBC and write a Rerun "
        "recording with one plot per message. Logs from `hil run` (OUT/bus.log) or "
        "from `candump -l` both work.",
    )
    p.add_argument("log", type=Path)
    p.add_argument("--dbc", type=Path, default=DEFAULT_DBC)
    p.add_argument("-o", "--out", type=Path, help="recording to write (default: LOG with .rrd)")
    p.set_defaults(func=cmd_replay)


def cmd_replay(args: argparse.Namespace) -> int:
    out = args.out or args.log.with_suffix(".rrd")
    if out.is_dir():
        print(f"hil replay: error: -o {str(out)!r} is a folder; name the recording file to write", file=sys.stderr)
        return 2
    if not out.parent.is_dir():
        print(f"hil replay: error: -o {str(out)!r}: folder {str(out.parent)!r} does not exist", file=sys.stderr)
        return 2
    try:
        stats = replay_to_rerun(args.log, out, args.dbc)
    except ReplayError as exc:
        print(f"hil replay: error: {exc}", file=sys.stderr)
        return 2
    for name, count in sorted(stats["messages"].items()):
        print(f"{name:24s} {count:8d} frames")
    for fid, count in sorted(stats["unknown"].items()):
        print(f"unknown id 0x{fid:X}       {count:8d} frames")
    if stats["errors"]:
        print(f"{stats['errors']} frame(s) did not decode (see the recording's bus/log)")
    print(f"recording: {out}")
    return 0
