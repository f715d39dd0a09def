"""Rerun logging for one rig process: the ``--rerun`` option, a real-time-safe recorder, a default
blueprint and merging the per-process .rrd files of one run.

Why this shape (rerun-sdk 0.41, measured on the rig box):

* ``rr.log`` costs ~100 µs per call, far too slow per sample at 1 kHz.  The control loop therefore
  only stores floats into preallocated numpy blocks; a worker thread ships each block with one
  ``send_columns`` per signal group, with explicit ``TimeColumn`` s (``set_time`` is thread-local,
  so the worker could not inherit the loop's time anyway).  With ``isolate=True`` (realtime runs)
  even that work leaves the loop's process and its GIL: rows go into a shared-memory ring read by
  a logging process (``hil.log.log_process``).
* ``send_columns`` chunks bypass the SDK batcher and the file sink writes them promptly, so after a
  SIGKILL the .rrd holds every block handed over; the loss is bounded by the block age
  (``max_latency_s``), not by the batcher.
* Both processes of a run pass the same ``recording_id`` (there is no env var for it and a
  subprocess gets a random one otherwise); each writes its own file; :func:`merge_recordings` joins
  them into one recording.
* Never ``rr.spawn()`` (blocks ~11 s headless).  A ``GrpcSink`` with nobody listening makes
  ``disconnect`` block ~10 s, so ``connect`` probes the port first and falls back to file only.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import queue
import select
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from hil.log.entity import (
    _split_unescaped,
    entity_path,
    join_entity,
    normalize_entity,
    shared_entity,
    shared_name,
)
from hil.log.layout import LectureView, lecture_views
from hil.log.live_spec import (
    DEFAULT_CONNECT_URL,
    DEFAULT_SERVE_PORT,
    LiveSpec,
    RerunModeError,
    add_rerun_argument,
    new_recording_id,
    parse_rerun_mode,
)
from hil.log.recording import readable_rrd


# the --rerun option (LiveSpec and its parser) lives in hil.log.live_spec, which imports no Rerun: a
# command line can parse it without paying for ``import rerun``; re-exported here for old callers
def _listening(url: str, timeout_s: float = 0.3) -> bool:
    parts = urlsplit(url)
    try:
        with socket.create_connection((parts.hostname, parts.port), timeout=timeout_s):
            return True
    except OSError:
        return False


def raise_on_sigterm() -> None:
    """Turn SIGTERM into ``SystemExit(143)`` so ``finally:`` blocks and ``atexit`` (hence
    :meth:`RigRecorder.close`) run; the default SIGTERM action kills the process outright."""

    def _handler(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _handler)


# ---------------------------------------------------------------------------------------------
# recorder

_BLOCK, _EVENT, _STOP = 0, 1, 2
_POOL_BLOCKS = 3  # spare blocks ready for the loop


class _Block:
    """One preallocated block: cycles plus a (block, width) float64 array per group, the groups side by
    side in one array (``data``), so one row of every group is one store (:meth:`RigRecorder.append_row`)."""

    __slots__ = ("cycles", "data", "values")

    def __init__(self, size: int, widths: Mapping[str, int]) -> None:
        self.cycles = np.zeros(size, dtype=np.int64)
        self.data = np.zeros((size, sum(widths.values())), dtype=np.float64)
        self.values: dict[str, np.ndarray] = {}
        start = 0
        for key, w in widths.items():
            self.values[key] = self.data[:, start : start + w]
            start += w


def _entities(groups: Mapping[str, Sequence[str]]) -> dict[str, tuple[list[str], list[str]]]:
    """entity path -> (its groups, its series names): one entity per group, except the layout's
    shared groups, which share their side's entity (hil.log.layout.SHARED_GROUPS)."""
    out: dict[str, tuple[list[str], list[str]]] = {}
    for key, names in groups.items():
        shared = shared_entity(key)
        if shared is None:
            out[normalize_entity(key)] = ([key], list(names))
            continue
        entity, leaf = shared
        keys, series = out.setdefault(entity, ([], []))
        if keys and shared_entity(keys[0]) is None:
            raise ValueError(f"RigRecorder: group {keys[0]!r} is also the shared entity of {key!r}")
        keys.append(key)
        series.extend(shared_name(leaf, n) for n in names)
    return out


class RigRecorder:
    """Logs one rig process's signals into its own .rrd (and optionally live).

    ``groups`` maps an entity path (e.g. ``"windup/Tt=1/plant/state"``; see
    :func:`normalize_entity`) to the names of its k signals; each group is one entity with a k-wide
    ``Scalars`` row per cycle, except the layout's shared groups (``<variant>/plant/position``...),
    which are series ``"position: true"``... of one entity per side (``<variant>/plant``).
    :meth:`append` is the only call meant for the real-time loop.

    A block is handed to the worker when it is full (``block`` rows) or when its data is older
    than ``max_latency_s`` of wall time, whichever comes first: that bounds what a SIGKILL can
    lose and how stale the live viewer gets, while a loop faster than real time (lockstep,
    offline) still ships large chunks.

    ``footer=False``: the .rrd gets no footer, so the sink keeps nothing per chunk in memory; what a
    process that records for hours needs (Rerun's ``FileSink(write_footer=...)``).
    """

    def __init__(
        self,
        role: str,
        recording_id: str,
        rrd_path: Path | None,
        live: LiveSpec | None,
        groups: Mapping[str, Sequence[str]],
        period_s: float,
        block: int = 4096,
        blueprint: rrb.BlueprintLike | None = None,
        application_id: str = "canhil",
        *,
        max_latency_s: float = 0.1,
        log_prefix: str = "",
        isolate: bool = False,
        footer: bool = True,
    ) -> None:
        if not groups:
            raise ValueError("RigRecorder: groups must not be empty")
        if not period_s > 0:
            raise ValueError(f"RigRecorder: period_s must be > 0, got {period_s!r}")
        if block < 1:
            raise ValueError(f"RigRecorder: block must be >= 1, got {block!r}")
        live = live or LiveSpec()
        self.role = role
        self.recording_id = str(recording_id)
        self.rrd_path = Path(rrd_path) if rrd_path is not None and live.writes_file else None
        self.live_url: str | None = None
        self.period_s = float(period_s)
        self._period_ns = round(self.period_s * 1e9)
        self._entities = _entities(groups)
        widths = {key: len(names) for key, names in groups.items()}
        for key, w in widths.items():
            if w < 1:
                raise ValueError(f"RigRecorder: group {key!r} has no signal names")
        self._widths = widths
        self._ngroups = len(widths)
        self._width = sum(widths.values())
        if not max_latency_s > 0:
            raise ValueError(f"RigRecorder: max_latency_s must be > 0, got {max_latency_s!r}")
        # The block bounds memory only; what a SIGKILL can lose is bounded by the wall-clock age of
        # the block (checked on every append), so a lockstep or offline loop that runs faster than
        # real time ships few large chunks instead of many small ones.
        self.block = int(block)
        self._max_age_ns = int(min(max_latency_s, 1e9) * 1e9)
        self._log_entity = join_entity(log_prefix, "log", role)
        self._closed = False
        self._stop_sent = False
        self._last_put: _Block | None = None
        self._last_cycle: int | None = None
        self._errors = 0
        self._proc: subprocess.Popen[bytes] | None = None
        self._footer = footer

        if isolate and (self.rrd_path is not None or live.live):
            self._start_process(
                live, groups, blueprint, application_id, max_latency_s=max_latency_s, log_prefix=log_prefix
            )
            return
        sinks = self._make_sinks(live)
        if not sinks:
            # "off" (or nothing to write to): no stream at all, because a RecordingStream without
            # sinks buffers everything in memory.  append() becomes a no-op.
            self.stream: rr.RecordingStream | None = None
            self.append = self._append_off  # type: ignore[method-assign]
            self.append_row = self._append_off  # type: ignore[method-assign,assignment]
            self.event = self._event_off  # type: ignore[method-assign]
            self._closed = True
            return

        self.stream = rr.RecordingStream(application_id, recording_id=self.recording_id)
        self.stream.set_sinks(*sinks, default_blueprint=blueprint)
        # Static styling, logged once; it also pays the ~0.3 s first-call cost before the loop runs.
        for entity, (_, names) in self._entities.items():
            self.stream.log(entity, rr.SeriesLines(names=names), static=True)
        self._warm_up()

        self._pool: queue.SimpleQueue[_Block] = queue.SimpleQueue()
        for _ in range(_POOL_BLOCKS):
            self._pool.put(_Block(self.block, widths))
        self._q: queue.SimpleQueue[tuple] = queue.SimpleQueue()
        self._buf = _Block(self.block, widths)
        self._n = 0
        self._deadline_ns = time.perf_counter_ns() + self._max_age_ns
        self._worker = threading.Thread(target=self._run, name=f"rerun-{role}", daemon=True)
        self._worker.start()
        atexit.register(self.close)

    # -- setup -------------------------------------------------------------------------------

    def _start_process(
        self,
        live: LiveSpec,
        groups: Mapping[str, Sequence[str]],
        blueprint: rrb.BlueprintLike | None,
        application_id: str,
        *,
        max_latency_s: float,
        log_prefix: str,
    ) -> None:
        """Hand the Rerun side to a logging process (hil.log.log_process); this process keeps
        only a ring of rows in shared memory and a pipe for events."""
        import hil
        from hil.log import ring

        self.stream = None
        rows = ring.RING_ROWS
        ring_path = ring.ring_file(self.role)
        root = str(Path(hil.__file__).resolve().parents[1])  # the child imports this very hil
        env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [root, os.environ.get("PYTHONPATH")]))}
        try:
            self._ring = ring.Ring(ring_path, self._widths, rows, create=True)
            self._proc = subprocess.Popen(
                [sys.executable, "-m", "hil.log.log_process"],
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                env=env,
            )
            assert self._proc.stdin is not None and self._proc.stdout is not None
            settings = {
                "role": self.role,
                "recording_id": self.recording_id,
                "rrd_path": self.rrd_path,
                "live": live,
                "groups": {k: list(v) for k, v in groups.items()},
                "period_s": self.period_s,
                "blueprint": blueprint,
                "application_id": application_id,
                "max_latency_s": max_latency_s,
                "log_prefix": log_prefix,
                "footer": self._footer,  # the child records as long as the node: same memory rule
                "ring": str(ring_path),
                "ring_rows": rows,
            }
            ring.send_message(self._proc.stdin.fileno(), settings)
            # it imports Rerun and opens the sinks first; a child that hangs must not hang us
            started, _, _ = select.select([self._proc.stdout], [], [], 60.0)
            line = self._proc.stdout.readline().decode(errors="replace").split() if started else []
            if not line or line[0] != "ready":
                raise RuntimeError(f"rerun: {self.role}: the logging process did not start")
        except BaseException:
            if self._proc is not None:
                self._proc.kill()
                self._proc.wait()
            ring_path.unlink(missing_ok=True)
            raise
        self.live_url = None if line[1:] == ["-"] else " ".join(line[1:])
        self._send = ring.send_message
        self._fd = self._proc.stdin.fileno()
        self._rows = rows
        self._written = 0
        self._room_until = rows  # rows may be written up to here before looking at what was shipped
        self._ring_lost = False
        self.append = self._append_ring  # type: ignore[method-assign]
        self.append_row = self._append_ring_row  # type: ignore[method-assign]
        self.event = self._event_pipe  # type: ignore[method-assign]
        atexit.register(self.close)

    def _make_sinks(self, live: LiveSpec) -> list[Any]:
        sinks: list[Any] = []
        if self.rrd_path is not None:
            self.rrd_path.parent.mkdir(parents=True, exist_ok=True)
            # without a footer the sink keeps no per-chunk metadata (it grows with every block sent);
            # the file stays a valid RRD, and merge_recordings reads it
            sinks.append(rr.FileSink(str(self.rrd_path), write_footer=self._footer))
        if live.mode == "connect" and live.url:
            if live.probe and not _listening(live.url):
                warnings.warn(
                    f"rerun: nobody listens on {live.url}; logging to the file only "
                    "(start the viewer first, or use --rerun serve)",
                    RuntimeWarning,
                    stacklevel=3,
                )
            else:
                sinks.append(rr.GrpcSink(live.url))
                self.live_url = live.url
        elif live.mode == "serve" and live.port and live.url and _listening(live.url):
            # Port already served (typically by the other process of the run, given the same
            # --rerun serve): push into that server; a second bind would fail with logged errors only.
            sinks.append(rr.GrpcSink(live.url))
            self.live_url = live.url
            print(f"rerun: {self.role} pushing into the server already on {live.url}", file=sys.stderr, flush=True)
        elif live.mode == "serve" and live.port:
            sink = rr.GrpcServerSink(bind_ip="127.0.0.1", port=live.port)
            sinks.append(sink)
            self.live_url = sink.uri if getattr(sink, "uri", None) else live.url
            print(
                f"rerun: {self.role} serving on {self.live_url}  (open with: rerun {self.live_url})",
                file=sys.stderr,
                flush=True,
            )
        return sinks

    def _warm_up(self) -> None:
        # Build (not send) one column batch so the worker's first send is not the slow first call.
        t = np.zeros(2, dtype=np.int64)
        self._time_columns(t)
        rr.Scalars.columns(scalars=np.zeros(4)).partition(lengths=[2, 2])

    def _time_columns(self, cycles: np.ndarray) -> list[rr.TimeColumn]:
        sim_ns = (cycles * self._period_ns).astype("timedelta64[ns]")
        return [rr.TimeColumn("cycle", sequence=cycles), rr.TimeColumn("sim_time", duration=sim_ns)]

    # -- real-time side ----------------------------------------------------------------------

    def append(self, cycle: int, values: Mapping[str, Sequence[float]]) -> None:
        """Record one cycle: ``values[group]`` holds that group's k floats.  Every group must be
        given every cycle.  Only numpy stores here; no allocation, no Rerun call, no lock."""
        if len(values) != self._ngroups:
            self._bad_groups(values)
        n = self._n
        buf = self._buf
        vals = buf.values
        for key, v in values.items():
            vals[key][n] = v
        buf.cycles[n] = cycle
        n += 1
        self._n = n  # last, so an interrupted append leaves no half-written row
        if n == self.block or time.perf_counter_ns() > self._deadline_ns:
            self._handover()

    def append_row(self, cycle: int, row: Sequence[float]) -> None:
        """:meth:`append` with every group's values side by side, in the order of ``groups`` (the
        loop's path: one tuple, no dict per cycle)."""
        if len(row) != self._width:
            self._bad_row(row)
        n = self._n
        buf = self._buf
        buf.data[n] = row
        buf.cycles[n] = cycle
        n += 1
        self._n = n  # last, so an interrupted append leaves no half-written row
        if n == self.block or time.perf_counter_ns() > self._deadline_ns:
            self._handover()

    def _bad_row(self, row: Sequence[float]) -> None:
        raise ValueError(f"RigRecorder.append_row: a row of {self._width} values (the groups' widths), got {len(row)}")

    def _handover(self) -> None:
        full = self._buf
        self._q.put((_BLOCK, full, self._n))
        self._last_put = full  # lets close() detect an interrupt between put and swap
        try:
            nxt = self._pool.get_nowait()
        except queue.Empty:  # worker behind: allocate rather than block the loop
            nxt = _Block(self.block, self._widths)
        self._last_cycle = int(full.cycles[self._n - 1])
        self._buf, self._n = nxt, 0
        self._last_put = None
        self._deadline_ns = time.perf_counter_ns() + self._max_age_ns

    def _append_ring(self, cycle: int, values: Mapping[str, Sequence[float]]) -> None:
        """isolate=True: the row goes into the shared ring; publishing it is one counter store."""
        if len(values) != self._ngroups:
            self._bad_groups(values)
        w = self._written
        if w >= self._room_until:
            self._wait_for_room(w)
        i = w % self._rows
        ring = self._ring
        vals = ring.values
        for key, v in values.items():
            vals[key][i] = v
        ring.cycles[i] = cycle
        self._written = w + 1
        ring.header[0] = w + 1  # last: the logging process never sees half a row
        self._last_cycle = cycle

    def _append_ring_row(self, cycle: int, row: Sequence[float]) -> None:
        if len(row) != self._width:
            self._bad_row(row)
        values, start = {}, 0
        for key, w in self._widths.items():
            values[key] = row[start : start + w]
            start += w
        self._append_ring(cycle, values)

    def _wait_for_room(self, w: int) -> None:
        assert self._proc is not None
        while True:
            self._room_until = int(self._ring.header[1]) + self._rows
            if w < self._room_until:
                return
            if self._proc.poll() is not None:  # nothing will ever ship these rows
                if not self._ring_lost:
                    print(f"rerun: {self.role}: the logging process is gone; rows are lost", file=sys.stderr)
                    self._ring_lost = True
                self._room_until = w + self._rows
                return
            time.sleep(0.001)  # 32 s of 1 kHz rows behind: wait rather than overwrite

    def _event_pipe(self, text: str, level: str = "INFO", cycle: int | None = None, prefix: str | None = None) -> None:
        if self._closed:
            raise RuntimeError("RigRecorder.event after close()")
        if cycle is None:
            cycle = self._last_cycle
        with contextlib.suppress(OSError):  # the logging process is gone
            self._send(self._fd, ("event", str(text)[:2000], str(level).upper(), cycle, prefix))

    def _close_process(self) -> None:
        assert self._proc is not None
        if not self._stop_sent:
            with contextlib.suppress(OSError):
                self._send(self._fd, ("close",))
            self._stop_sent = True
        try:
            self._proc.wait(timeout=60.0)
        except subprocess.TimeoutExpired:
            print(f"rerun: {self.role}: the logging process did not finish; killed", file=sys.stderr, flush=True)
            self._proc.kill()
            self._proc.wait()
        for pipe in (self._proc.stdin, self._proc.stdout):
            if pipe is not None:
                pipe.close()
        self._ring.close()
        self._closed = True
        self.append = self._append_closed  # type: ignore[method-assign]
        self.append_row = self._append_closed  # type: ignore[method-assign,assignment]
        atexit.unregister(self.close)

    def _bad_groups(self, values: Mapping[str, Sequence[float]]) -> None:
        missing = sorted(set(self._widths) - set(values))
        unknown = sorted(set(values) - set(self._widths))
        raise KeyError(f"RigRecorder.append: missing groups {missing}, unknown groups {unknown}")

    def _append_closed(self, cycle: int, values: Any) -> None:
        raise RuntimeError(f"RigRecorder({self.role!r}).append after close()")

    def _append_off(self, cycle: int, values: Any) -> None:
        pass

    def _event_off(self, text: str, level: str = "INFO", cycle: int | None = None, prefix: str | None = None) -> None:
        pass

    def event(self, text: str, level: str = "INFO", cycle: int | None = None, prefix: str | None = None) -> None:
        """Log a rare event as a TextLog under ``<prefix>/log/<role>`` (prefix defaults to
        ``log_prefix``).  Without ``cycle`` it is stamped with the last appended cycle, so it lines
        up on the ``cycle`` timeline.  Queued to the worker: cheap enough for the loop."""
        if self._closed:
            raise RuntimeError("RigRecorder.event after close()")
        if cycle is None:
            cycle = int(self._buf.cycles[self._n - 1]) if self._n else self._last_cycle
        entity = self._log_entity if prefix is None else join_entity(prefix, "log", self.role)
        self._q.put((_EVENT, entity, str(text), str(level).upper(), cycle))

    # -- worker side -------------------------------------------------------------------------

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item[0] == _STOP:
                return
            try:
                if item[0] == _BLOCK:
                    self._send_rows(item[1].cycles[: item[2]], item[1].values)
                    # A fresh block, never the sent one: pyarrow may still reference its memory.
                    # Only up to the pool's size: a loop that outran the worker allocated extra blocks,
                    # and refilling one per block sent would keep the largest backlog ever seen for good
                    if self._pool.qsize() < _POOL_BLOCKS:
                        self._pool.put(_Block(self.block, self._widths))
                else:
                    self._send_event(*item[1:])
            except Exception as exc:  # keep the worker alive; a dead worker would lose everything
                self._errors += 1
                if self._errors == 1:
                    print(f"rerun: {self.role}: logging failed: {exc!r}", file=sys.stderr, flush=True)

    def ship(self, cycles: np.ndarray, values: Mapping[str, np.ndarray]) -> None:
        """Send rows now, from the calling thread: the logging process's way in (it reads them
        from the ring; ``values[group]`` has at least ``len(cycles)`` rows)."""
        try:
            self._send_rows(cycles, values)
        except Exception as exc:
            self._errors += 1
            if self._errors == 1:
                print(f"rerun: {self.role}: logging failed: {exc!r}", file=sys.stderr, flush=True)

    def _send_rows(self, cycles: np.ndarray, values: Mapping[str, np.ndarray]) -> None:
        assert self.stream is not None
        n = len(cycles)
        idx = self._time_columns(cycles)
        for entity, (keys, names) in self._entities.items():
            # a shared entity's row is its groups side by side (one copy, in the worker)
            arr = values[keys[0]][:n] if len(keys) == 1 else np.hstack([values[k][:n] for k in keys])
            cols = rr.Scalars.columns(scalars=arr.ravel())
            if len(names) > 1:
                cols = cols.partition(lengths=np.full(n, len(names), dtype=np.int32))
            self.stream.send_columns(entity, indexes=idx, columns=cols)

    def _send_event(self, entity: str, text: str, level: str, cycle: int | None) -> None:
        assert self.stream is not None
        # Only this thread calls set_time on this stream (it is thread-local), so this is safe.
        if cycle is not None:
            self.stream.set_time("cycle", sequence=cycle)
            self.stream.set_time("sim_time", duration=np.timedelta64(cycle * self._period_ns, "ns"))
        self.stream.log(entity, rr.TextLog(text, level=level))
        self.stream.reset_time()

    # -- shutdown ----------------------------------------------------------------------------

    def close(self) -> None:
        """Flush everything (partial block included), write the footer, stop the worker.

        Idempotent; safe from ``finally:`` after KeyboardInterrupt/SIGTERM (see
        :func:`raise_on_sigterm`) and registered with ``atexit``.  If a second interrupt hits
        while closing, calling it again (or atexit) finishes the job."""
        if self._closed:
            return
        if self._proc is not None:
            self._close_process()
            return
        if not self._stop_sent:
            if self._n and self._buf is not self._last_put:
                self._q.put((_BLOCK, self._buf, self._n))
                self._n = 0
            self._q.put((_STOP,))
            self._stop_sent = True
        self._worker.join()
        assert self.stream is not None
        try:
            self.stream.flush(timeout_sec=10.0)
        except Exception as exc:  # a vanished live viewer must not cost us the file footer
            print(f"rerun: {self.role}: flush: {exc}", file=sys.stderr, flush=True)
        self.stream.disconnect()  # writes the .rrd footer
        self._closed = True
        self.append = self._append_closed  # type: ignore[method-assign]
        self.append_row = self._append_closed  # type: ignore[method-assign,assignment]
        atexit.unregister(self.close)

    def __enter__(self) -> RigRecorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class LiveServer:
    """The run's live endpoint hosted by a long-lived process (e.g. ``hil run`` itself), so one
    viewer sees every variant while the node processes come and go; give the nodes
    :attr:`peer_spec`.  Binds 127.0.0.1 only; the buffered history dies with this process."""

    def __init__(
        self,
        spec: LiveSpec,
        recording_id: str,
        application_id: str = "canhil",
        blueprint: rrb.BlueprintLike | None = None,
    ) -> None:
        if spec.mode != "serve" or not spec.port:
            raise ValueError(f"LiveServer needs a serve spec, got {str(spec)!r}")
        self.stream = rr.RecordingStream(application_id, recording_id=str(recording_id))
        sink = rr.GrpcServerSink(bind_ip="127.0.0.1", port=spec.port)
        self.stream.set_sinks(sink, default_blueprint=blueprint)
        self.url: str = getattr(sink, "uri", None) or str(spec.url)
        self.peer_spec = LiveSpec("connect", url=self.url, probe=False)
        print(f"rerun: serving on {self.url}  (open with: rerun {self.url})", file=sys.stderr, flush=True)

    def close(self) -> None:
        self.stream.disconnect()


# ---------------------------------------------------------------------------------------------
# blueprint


def _is_timing(group: str) -> bool:
    return any(p.startswith("timing") or p == "faults" for p in _split_unescaped(group))


def _tab_of(group: str) -> str:
    parts = _split_unescaped(group)
    if _is_timing(group) or group.endswith("plant/drive"):
        return "drive & timing"
    if parts and parts[-1] == "law":
        return "law"
    return "plant" if parts and parts[0] == "plant" else "controller"


def _readable(variant: str) -> str:
    return variant.replace("_", " ") or "run"


class _Plots:
    """The entities of one plot and their visualizer overrides, per group shown: a shared group
    (hil.log.layout.SHARED_GROUPS) is its columns of the side's entity, the side's other series
    hidden and unnamed there (so that they take no legend entry of their own)."""

    def __init__(self, groups: Mapping[str, Sequence[str]]) -> None:
        self.groups = groups
        self.shown: dict[str, dict[str, tuple[list[str] | None, list[bool] | None]]] = {}

    def add(self, variant: str, group: str, legend: list[str] | None = None, visible: list[bool] | None = None) -> str:
        shared = shared_entity(group)
        path = join_entity(variant, shared[0]) if shared else join_entity(variant, group)
        self.shown.setdefault(path, {})[group] = (legend, visible)
        return path

    @property
    def contents(self) -> list[str]:
        return list(self.shown)

    def overrides(self) -> dict[Any, Any] | None:
        out: dict[Any, Any] = {}
        for path, per_group in self.shown.items():
            ((first, (legend, visible)),) = list(per_group.items())[:1]
            shared = shared_entity(first)
            if shared is None:
                if legend is not None or visible is not None:
                    out[path] = rr.SeriesLines(names=legend, visible_series=visible)
                continue
            names: list[str] = []
            shows: list[bool] = []
            for member, labels in self.groups.items():
                if (s := shared_entity(member)) is None or s[0] != shared[0]:
                    continue
                legend, visible = per_group.get(member, (None, [False] * len(labels)))
                on = visible if visible is not None else [True] * len(labels)
                names.extend(legend if legend is not None else labels)
                shows.extend(on)
                if member not in per_group:
                    names[-len(labels) :] = [""] * len(labels)
            out[path] = rr.SeriesLines(names=names, visible_series=shows)
        return out or None


def _lecture_view(
    view: LectureView, vs: list[str], labels: list[str], groups: Mapping[str, Sequence[str]], duration: float | None
) -> rrb.TimeSeriesView | None:
    """Variants overlaid, one legend entry each (the variant's name), the reference once.

    A group's other series stay hidden; series of one name share one legend entry (and toggle),
    so each hidden signal, and the reference every variant follows, takes one entry, not one per
    variant."""
    names = list(groups.get(view.group, ()))
    shown = [n for n in view.series if n in names]
    if not shown:
        return None
    ref_group = view.reference_group or view.group
    ref_names = list(groups.get(ref_group, ()))
    plots = _Plots(groups)
    for v, label in zip(vs, labels, strict=True):
        legend = [(label if len(shown) == 1 else f"{n} {label}") if n in shown else n for n in names]
        visible = [n in shown for n in names]
        if view.reference in names and ref_group == view.group:
            legend[names.index(view.reference)] = "reference"
            visible[names.index(view.reference)] = True
        plots.add(v, view.group, legend, visible)
    if view.reference in ref_names and ref_group != view.group:
        plots.add(
            vs[0],
            ref_group,
            ["reference" if n == view.reference else n for n in ref_names],
            [n == view.reference for n in ref_names],
        )
    return rrb.TimeSeriesView(
        name=view.title,
        origin="/",
        contents=plots.contents,
        overrides=plots.overrides(),
        plot_legend=rrb.PlotLegend(getattr(rrb.Corner2D, view.legend), visible=True),
        time_ranges=_WHOLE_RUN,
        axis_x=_time_axis(duration),
    )


def _time_axis(duration: float | None) -> rrb.TimeAxis:
    """The whole run on the time axis (sim_time, in seconds), not a window around the time cursor."""
    from rerun.encodings import TimeRange

    if duration is None:
        return rrb.TimeAxis()
    whole = TimeRange(
        start=rrb.TimeRangeBoundary.absolute(seconds=0.0), end=rrb.TimeRangeBoundary.absolute(seconds=float(duration))
    )
    return rrb.TimeAxis(view_range=whole)


# the whole run, wherever the time cursor is (the default window follows the cursor)
_WHOLE_RUN = [
    rrb.VisibleTimeRange(tl, start=rrb.TimeRangeBoundary.infinite(), end=rrb.TimeRangeBoundary.infinite())
    for tl in ("sim_time", "cycle")
]


def rig_blueprint(
    variants: Sequence[str],
    groups: Mapping[str, Sequence[str]],
    experiment: str | None = None,
    signal: str = "position",
    duration: float | None = None,
) -> rrb.Blueprint:
    """Default layout, in tabs. First the lecture's figures of the experiment (``lecture_views``):
    the few plots that matter, variants overlaid with one readable legend entry each, in the corner
    that covers the least data. Then every signal group (entities ``<variant>/<group>``, every
    variant overlaid, the variant appended to each legend entry) in a "controller" and a "plant"
    tab, the control law's internals one plot per variant (a law logs many signals), and the drive
    state, timing groups (a component starting with ``timing``) and the event log (``/log/**`` and
    ``<variant>/log/**``) in a tab of their own."""
    vs = [normalize_entity(v) for v in variants] or ["/"]
    labels = [_readable(v) for v in variants] or [""]
    tabs: dict[str, list[Any]] = {"controller": [], "plant": [], "law": [], "drive & timing": []}
    for group, names in groups.items():
        tab = _tab_of(group)
        if tab == "law" and len(vs) > 1:
            for v, label in zip(vs, labels, strict=True):
                tabs[tab].append(
                    rrb.TimeSeriesView(
                        name=f"{group} [{label}]",
                        origin="/",
                        contents=[join_entity(v, group)],
                        time_ranges=_WHOLE_RUN,
                        axis_x=_time_axis(duration),
                        plot_legend=rrb.PlotLegend(rrb.Corner2D.RightTop, visible=True),
                    )
                )
            continue
        plots = _Plots(groups)
        for v, label in zip(vs, labels, strict=True):
            legend = [f"{n} [{label}]" for n in names] if len(vs) > 1 else None
            plots.add(v, group, legend)
        tabs[tab].append(
            rrb.TimeSeriesView(
                name=group,
                origin="/",
                contents=plots.contents,
                overrides=plots.overrides(),
                plot_legend=rrb.PlotLegend(rrb.Corner2D.RightTop, visible=True),
                time_ranges=_WHOLE_RUN,
                axis_x=_time_axis(duration),
            )
        )
    log_contents = ["/log/**"] + [f"{v}/log/**" for v in vs if v != "/"]
    tabs["drive & timing"].append(rrb.TextLogView(name="events", origin="/", contents=log_contents))
    first = [
        view for lv in lecture_views(experiment, signal) if (view := _lecture_view(lv, vs, labels, groups, duration))
    ]
    containers: list[Any] = []
    if first:
        containers.append(rrb.Vertical(*first, name=experiment or "lecture"))
    for name, views in tabs.items():
        if not views:
            continue
        grid = name == "law" and len(views) > 2
        containers.append(rrb.Grid(*views, name=name) if grid else rrb.Vertical(*views, name=name))
    return rrb.Blueprint(
        rrb.Tabs(*containers, active_tab=0),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(state="collapsed", timeline="sim_time", play_state="paused"),
        collapse_panels=False,
    )


# ---------------------------------------------------------------------------------------------
# merging


def _rerun_cli() -> str | None:
    # The wheel's binary itself: the `rerun` script is a Python shim that spawns it as a child.
    try:
        import rerun_cli

        exe = Path(rerun_cli.__file__).with_name("rerun")
        if exe.exists():
            return str(exe)
    except ImportError:
        pass
    return shutil.which("rerun")


def merge_recordings(paths: Sequence[Path], out: Path) -> Path:
    """Merge the per-process .rrd files of one run into ``out`` (one recording id), compacted.

    ``rerun rrd optimize`` merges and compacts in one pass: the per-process files hold one chunk
    per block and entity (small, so the live viewer and a SIGKILL see fresh data), the merged file
    holds few large ones, compressed (several times smaller, and ``rerun rrd stats`` finds nothing
    to optimise); it keeps the blueprint.  Inputs without footer or with a torn last message (a
    killed process) are accepted.  All inputs must carry the same recording id.  Without the CLI,
    or if it fails, the recording is merged in Python (uncompacted; a blueprint is dropped with a
    warning: the Python API writes exactly one store)."""
    from rerun.chunk import LazyChunkStream, RrdReader

    out = Path(out)
    if not paths:
        raise ValueError("merge_recordings: no input files")
    with readable_rrd(*paths) as fixed:
        stores = [_quiet(lambda p=p: RrdReader(p).recordings()) for p in fixed]
        ids = {(s.application_id, s.recording_id) for ss in stores for s in ss}
        if len(ids) != 1:
            raise ValueError(f"merge_recordings: inputs hold {len(ids)} recordings, expected one: {sorted(ids)}")
        ((app_id, rec_id),) = ids
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp = out.with_name(out.name + ".part")
        cli = _rerun_cli()
        if cli:
            res = subprocess.run(
                [cli, "rrd", "optimize", *COMPACTION, *map(str, fixed), "-o", str(tmp)],
                capture_output=True,
                text=True,
                env={**os.environ, "RERUN_ANALYTICS": "0"},
            )
            if res.returncode == 0:
                os.replace(tmp, out)
                return out
            warnings.warn(
                f"rerun rrd optimize failed ({res.stderr.strip()[-300:]}); merging in Python, uncompacted",
                RuntimeWarning,
                stacklevel=2,
            )
        if any(_quiet(lambda p=p: RrdReader(p).blueprints()) for p in fixed):
            warnings.warn("rerun CLI not usable; the merged file has no blueprint", RuntimeWarning, stacklevel=2)
        streams = [_quiet(lambda p=p: RrdReader(p).stream()) for p in fixed]
        LazyChunkStream.merge(*streams).write_rrd(tmp, application_id=app_id, recording_id=rec_id)
        os.replace(tmp, out)
    return out


# Chunks of up to 2 MiB (the size ``rerun rrd stats`` measures against), any number of rows.
COMPACTION = ("--profile", "object-store", "--max-size", "2MiB")


def rrd_stats_warns(path: Path) -> bool | None:
    """True if ``rerun rrd stats`` calls the recording unoptimised, None without the CLI."""
    cli = _rerun_cli()
    if not cli:
        return None
    res = subprocess.run(
        [cli, "rrd", "stats", str(path)], capture_output=True, text=True, env={**os.environ, "RERUN_ANALYTICS": "0"}
    )
    return "unoptimized" in (res.stdout + res.stderr)


def _quiet(fn: Any) -> Any:
    # Footer-less files are expected (killed processes); the reader warns about each one.
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*no footer.*")
        return fn()


__all__ = [
    "DEFAULT_CONNECT_URL",
    "DEFAULT_SERVE_PORT",
    "LiveServer",
    "LiveSpec",
    "RerunModeError",
    "RigRecorder",
    "add_rerun_argument",
    "entity_path",
    "join_entity",
    "merge_recordings",
    "new_recording_id",
    "normalize_entity",
    "parse_rerun_mode",
    "raise_on_sigterm",
    "rig_blueprint",
    "rrd_stats_warns",
]
