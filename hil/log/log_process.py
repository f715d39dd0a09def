"""A logging process: a RigRecorder's Rerun work done outside the loop's process.

With a worker *thread*, every block's arrow conversion and ``send_columns`` runs under the loop's
GIL and steals its wake-ups; at 1 kHz that shows as overruns.  With ``RigRecorder(isolate=True)``
the loop process only stores each cycle's floats into a ring of rows in shared memory (an mmap'd
file, unlinked once both sides have mapped it) and bumps a row counter; this process, started with
a lower priority (nice), polls the ring every ``max_latency_s``, ships what is new with
``send_columns`` (so the live viewer still updates several times a second) and owns the sinks.

Exit paths: the loop process sends "close" (or dies: its end of the pipe closes), this process
ships every row written so far, flushes and writes the footer, then exits.  It ignores SIGINT and
SIGTERM, which reach the whole process group on Ctrl-C: it must outlive the loop process to
flush, and it exits as soon as that process is gone.  So a SIGKILL of the loop process loses
nothing that reached the ring.

Protocol on the child's stdin: length-prefixed pickles; the first is the recorder's settings,
then ``("event", text, level, cycle, prefix)`` and ``("close",)``.  On its stdout: one line,
``ready <live url or ->``.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import signal
import sys
from pathlib import Path
from typing import Any

from hil.log.ring import LEN, MAX_SEND_ROWS, Ring, messages, read_exact, unlink_quietly


def _ship(ring: Ring, rec: Any, shipped: int) -> int:
    written = int(ring.header[0])
    while shipped < written:
        stop = min(written, shipped + MAX_SEND_ROWS)
        cycles, values = ring.take(shipped, stop)
        rec.ship(cycles, values)
        shipped = stop
        ring.header[1] = shipped  # room for the loop side again
    return shipped


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    with contextlib.suppress(OSError):
        os.nice(10)  # below the loop: logging waits, the loop does not
    fin = sys.stdin.buffer
    (n,) = LEN.unpack(read_exact(fin, LEN.size))
    cfg = pickle.loads(read_exact(fin, n))
    from hil.log.rerun_log import RigRecorder

    widths = {k: len(v) for k, v in cfg["groups"].items()}
    ring = Ring(Path(cfg["ring"]), widths, cfg["ring_rows"], create=False)
    unlink_quietly(Path(cfg["ring"]))
    rec = RigRecorder(
        cfg["role"],
        cfg["recording_id"],
        cfg["rrd_path"],
        cfg["live"],
        cfg["groups"],
        cfg["period_s"],
        blueprint=cfg["blueprint"],
        application_id=cfg["application_id"],
        max_latency_s=cfg["max_latency_s"],
        log_prefix=cfg["log_prefix"],
        footer=cfg.get("footer", True),
    )
    sys.stdout.write(f"ready {rec.live_url or '-'}\n")
    sys.stdout.flush()
    poll_s = min(float(cfg["max_latency_s"]), 1.0)
    fd = fin.fileno()
    pending = bytearray()
    shipped, done = 0, False
    try:
        while not done:
            ready, _, _ = select.select([fd], [], [], poll_s)
            if ready:
                data = os.read(fd, 1 << 16)
                if not data:
                    done = True  # the loop process is gone (or closed its end)
                pending += data
                for msg in messages(pending):
                    if msg[0] == "event":
                        rec.event(*msg[1:])
                    elif msg[0] == "close":
                        done = True
            shipped = _ship(ring, rec, shipped)
    finally:
        _ship(ring, rec, shipped)
        rec.close()
        ring.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
