"""Fault injection: a python-can bus that loses, delays, duplicates and corrupts frames on purpose.

``FaultyBus(inner, FaultSpec.parse("drop=0.01,delay=2ms,jitter=1ms,seed=7"))`` wraps any opened bus
(unixcan, socketcan, virtual, a real adapter) on either side of the rig and behaves like it, except
for the faults it was asked for. Every decision comes from one seeded generator, drawn in frame order,
so the same spec on the same frame sequence injects the same faults.

Spec keys (comma-separated ``key=value``; durations take ``s``, ``ms`` or ``us``):

- ``drop=P``        each frame is lost with probability P
- ``burst=N@P``     with probability P a frame starts a burst: it and the next N-1 frames are lost
- ``duplicate=P``   a frame is delivered twice
- ``corrupt=P``     a bit error on the wire: CAN's CRC catches it, so receivers see an error frame
                    and the sender retransmits (the frame arrives after the error frame)
- ``flip=P``        one payload bit flipped that CAN's CRC did *not* catch (the residual error an
                    end-to-end check must catch): the frame arrives altered
- ``delay=D``       every frame arrives D later ...
- ``jitter=J``      ... plus a uniform 0..J (frames may then overtake each other, as after a retry)
- ``busoff=D@T``    T after the bus was opened, it goes bus-off for D: nothing is sent or received
- ``on=tx|rx|both`` which direction the frame faults apply to (default tx: each frame is faulted
                    once, at its sender; bus-off always silences both directions)
- ``seed=N``        the generator's seed (default 0)

Counts of what was injected are in ``counts`` (they go into the node's result file and summary.json).
"""

from __future__ import annotations

import heapq
import random
import threading
import time
from collections import Counter
from dataclasses import dataclass, fields
from typing import Any

import can

from hil.config import ConfigError
from hil.keyvalue import key_value, number

_UNITS = {"s": 1.0, "ms": 1e-3, "us": 1e-6, "µs": 1e-6}

# What FaultyBus.totals() reports, in this order: one series each on the recording's fault plot.
FAULT_KINDS = (
    "dropped",
    "burst_dropped",
    "duplicated",
    "corrupted",
    "flipped",
    "delayed",
    "busoff_dropped",
)


class FaultSpecError(ConfigError):
    """A --faults spec that does not parse; the message names the key and the bad value."""


@dataclass(frozen=True)
class FaultSpec:
    drop: float = 0.0
    burst_len: int = 0
    burst_p: float = 0.0
    duplicate: float = 0.0
    corrupt: float = 0.0
    flip: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    busoff_for: float = 0.0
    busoff_at: float = 0.0
    on: str = "tx"
    seed: int = 0
    text: str = ""

    @classmethod
    def parse(cls, text: str) -> FaultSpec:
        values: dict[str, Any] = {"text": text}
        seen: set[str] = set()
        for item in (p.strip() for p in text.split(",")):
            if not item:
                continue
            key, given = key_value(item)
            key, value = key.strip(), (given or "").strip()
            if not value:
                raise FaultSpecError(f"--faults: {item!r}: expected key=value (e.g. drop=0.01)")
            if key in seen:
                raise FaultSpecError(f"--faults: {key} given twice")
            seen.add(key)
            if key in ("drop", "duplicate", "corrupt", "flip"):
                values[key] = _probability(key, value)
            elif key in ("delay", "jitter"):
                values[key] = _duration(key, value)
            elif key == "burst":
                n, p = _pair(key, value, "N@P, e.g. burst=5@0.0005")
                if not (n.isascii() and n.isdigit()) or int(n) < 1:  # '²'.isdigit() is true, int('²') fails
                    raise FaultSpecError(f"--faults: burst={value}: the length {n!r} must be an integer >= 1")
                values["burst_len"], values["burst_p"] = int(n), _probability(key, p)
            elif key == "busoff":
                d, t = _pair(key, value, "D@T, e.g. busoff=3s@20s")
                values["busoff_for"], values["busoff_at"] = _duration(key, d), _duration(key, t)
            elif key == "on":
                if value not in ("tx", "rx", "both"):
                    raise FaultSpecError(f"--faults: on={value}: expected tx, rx or both")
                values["on"] = value
            elif key == "seed":
                values["seed"] = number(value, _integer, FaultSpecError, f"--faults: seed={value}: expected an integer")
            else:
                known = "drop, burst, duplicate, corrupt, flip, delay, jitter, busoff, on, seed"
                raise FaultSpecError(f"--faults: unknown key {key!r} (known: {known})")
        return cls(**values)

    def derive(self, salt: int) -> FaultSpec:
        """The same faults from another seed (the second node of a run must not mirror the first)."""
        return FaultSpec(**{**{f.name: getattr(self, f.name) for f in fields(self)}, "seed": self.seed + salt})

    @property
    def any(self) -> bool:
        return bool(
            self.drop
            or self.burst_p
            or self.duplicate
            or self.corrupt
            or self.flip
            or self.delay
            or self.jitter
            or self.busoff_for
        )


def _probability(key: str, value: str) -> float:
    message = f"--faults: {key}={value}: expected a probability between 0 and 1"
    return number(value, float, FaultSpecError, message, low=0.0, high=1.0)


def _integer(text: str) -> int:
    return int(text, 0)  # 0x1F and 0b101 too


def _duration(key: str, value: str) -> float:
    for unit in sorted(_UNITS, key=len, reverse=True):
        if value.endswith(unit):
            number, scale = value[: -len(unit)], _UNITS[unit]
            break
    else:
        raise FaultSpecError(f"--faults: {key}: {value!r} needs a unit: s, ms or us (e.g. 2ms)")
    try:
        seconds = float(number) * scale
    except ValueError:
        raise FaultSpecError(f"--faults: {key}: {value!r} is not a duration (e.g. 2ms)") from None
    if not (seconds >= 0.0 and seconds < 1e6):
        raise FaultSpecError(f"--faults: {key}: {value!r} must be >= 0 and finite")
    return seconds


def _pair(key: str, value: str, form: str) -> tuple[str, str]:
    a, sep, b = value.partition("@")
    if not sep or not a or not b:
        raise FaultSpecError(f"--faults: {key}={value}: expected {form}")
    return a.strip(), b.strip()


class FaultInjector:
    """The decisions, separated from any bus: ``plan(msg)`` -> the frames to deliver and when."""

    def __init__(self, spec: FaultSpec) -> None:
        self.spec = spec
        self.rng = random.Random(spec.seed)
        self.counts: Counter[str] = Counter()
        self._burst_left = 0

    def plan(self, msg: can.Message, now: float) -> list[tuple[float, can.Message]]:
        s, rng = self.spec, self.rng
        self.counts["frames"] += 1
        if self._burst_left:
            self._burst_left -= 1
            self.counts["burst_dropped"] += 1
            return []
        if s.burst_p and rng.random() < s.burst_p:
            self._burst_left = s.burst_len - 1
            self.counts["bursts"] += 1
            self.counts["burst_dropped"] += 1
            return []
        if s.drop and rng.random() < s.drop:
            self.counts["dropped"] += 1
            return []
        out: list[tuple[float, can.Message]] = []
        if s.corrupt and rng.random() < s.corrupt:
            out.append((now, _error_frame(msg)))  # what every node sees of the damaged attempt
            self.counts["corrupted"] += 1
        if s.flip and msg.data and rng.random() < s.flip:
            data = bytearray(msg.data)
            bit = rng.randrange(len(data) * 8)
            data[bit // 8] ^= 1 << (bit % 8)
            msg = _copy(msg, data)
            self.counts["flipped"] += 1
        copies = 1
        if s.duplicate and rng.random() < s.duplicate:
            copies = 2
            self.counts["duplicated"] += 1
        for _ in range(copies):
            lag = s.delay + (rng.uniform(0.0, s.jitter) if s.jitter else 0.0)
            if lag:
                self.counts["delayed"] += 1
            out.append((now + lag, msg))
        return out


def _error_frame(msg: can.Message) -> can.Message:
    # SocketCAN's CAN_ERR_PROT | CAN_ERR_PROT_LOC_CRC_SEQ in the error frame's class/location bytes
    return can.Message(
        timestamp=msg.timestamp,
        arbitration_id=0x008,
        is_error_frame=True,
        is_extended_id=False,
        dlc=8,
        data=bytes([0, 0, 0x08, 0x08, 0, 0, 0, 0]),
        channel=msg.channel,
    )


def _copy(msg: can.Message, data: bytes | bytearray) -> can.Message:
    return can.Message(
        timestamp=msg.timestamp,
        arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id,
        is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame,
        is_fd=msg.is_fd,
        bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator,
        dlc=msg.dlc,
        data=bytes(data),
        channel=msg.channel,
        is_rx=msg.is_rx,
    )


class FaultyBus(can.BusABC):
    """``inner`` with the faults of ``spec`` (see the module docstring). Owns ``inner``: shuts it down."""

    def __init__(self, inner: can.BusABC, spec: FaultSpec) -> None:
        self.inner = inner
        self.spec = spec
        self.channel_info = f"{getattr(inner, 'channel_info', 'bus')} with faults {spec.text!r}"
        self._tx = FaultInjector(spec)
        self._rx = FaultInjector(spec.derive(0x5EED))
        self._opened = time.monotonic()
        self._lock = threading.Condition()
        self._tx_heap: list[tuple[float, int, can.Message]] = []
        self._rx_heap: list[tuple[float, int, can.Message]] = []
        self._seq = 0
        self._stopping = False
        self._sender: threading.Thread | None = None
        self.stats = getattr(inner, "stats", None)  # the interface's own counters stay visible
        super().__init__(channel=getattr(inner, "channel", ""))

    # -- faults ------------------------------------------------------------------------------------
    def bus_off(self, now: float) -> bool:
        s = self.spec
        if not s.busoff_for:
            return False
        t = now - self._opened
        off = s.busoff_at <= t < s.busoff_at + s.busoff_for
        if off and not self._tx.counts["busoff"]:
            self._tx.counts["busoff"] = 1  # it happened (once)
        return off

    @property
    def counts(self) -> dict[str, Any]:
        return {"spec": self.spec.text, "tx": dict(self._tx.counts), "rx": dict(self._rx.counts)}

    def totals(self) -> tuple[float, ...]:
        """Faults injected so far per kind of ``FAULT_KINDS``, both directions together (cheap
        enough to record every cycle)."""
        tx, rx = self._tx.counts, self._rx.counts
        return tuple(float(tx[k] + rx[k]) for k in FAULT_KINDS)

    # -- sending -----------------------------------------------------------------------------------
    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        now = time.monotonic()
        if self.bus_off(now):
            self._tx.counts["busoff_dropped"] += 1
            return
        if self.spec.on == "rx":
            self.inner.send(msg, timeout)
            return
        for due, m in self._tx.plan(msg, now):
            if due > now:
                self._schedule(due, m)
            elif m.is_error_frame:
                try:  # SocketCAN refuses to send error frames: then receivers miss only the frame's echo
                    self.inner.send(m, timeout)
                except can.CanError:
                    self._tx.counts["error_frames_not_sendable"] += 1
            else:
                self.inner.send(m, timeout)

    def _schedule(self, due: float, msg: can.Message) -> None:
        with self._lock:
            self._seq += 1
            heapq.heappush(self._tx_heap, (due, self._seq, msg))
            if self._sender is None:
                self._sender = threading.Thread(target=self._send_later, name="faults-delay", daemon=True)
                self._sender.start()
            self._lock.notify()

    def _send_later(self) -> None:
        while True:
            with self._lock:
                while not self._stopping and (not self._tx_heap or self._tx_heap[0][0] > time.monotonic()):
                    wait = self._tx_heap[0][0] - time.monotonic() if self._tx_heap else None
                    self._lock.wait(wait)
                if self._stopping:
                    return
                _, _, msg = heapq.heappop(self._tx_heap)
            try:
                self.inner.send(msg)
            except can.CanError:
                self._tx.counts["delayed_send_failed"] += 1

    # -- receiving ---------------------------------------------------------------------------------
    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        end = None if timeout is None else time.monotonic() + timeout
        while True:
            now = time.monotonic()
            if self._rx_heap and self._rx_heap[0][0] <= now:
                return heapq.heappop(self._rx_heap)[2], False
            wait = None if end is None else max(0.0, end - now)
            if self._rx_heap:
                wait = min(self._rx_heap[0][0] - now, wait if wait is not None else 1e9)
            msg = self.inner.recv(wait)
            now = time.monotonic()
            if msg is not None:
                if self.bus_off(now):
                    self._rx.counts["busoff_dropped"] += 1
                elif self.spec.on == "tx":
                    return msg, False
                else:
                    for due, m in self._rx.plan(msg, now):
                        self._seq += 1
                        heapq.heappush(self._rx_heap, (due, self._seq, m))
            if end is not None and now >= end and not (self._rx_heap and self._rx_heap[0][0] <= now):
                return None, False

    # -- lifecycle ---------------------------------------------------------------------------------
    def fileno(self) -> int:
        return self.inner.fileno()

    @property  # type: ignore[misc]  # read-only here: the inner bus owns its state
    def state(self) -> can.BusState:
        return self.inner.state

    def shutdown(self) -> None:
        if self._is_shutdown:
            return
        with self._lock:
            self._stopping = True
            self._lock.notify_all()
        if self._sender is not None:
            self._sender.join(timeout=1.0)
        super().shutdown()
        self.inner.shutdown()
