"""Is a bus log in bus order? Figures over a ``candump -l`` file, shared by the tests and the bench.

A log in bus order has non-decreasing timestamps, and the drive's answers to SYNC k come after SYNC k
and before SYNC k+1 whenever the bus carried them so (always in lockstep, where the controller sends
the next SYNC only once it has the answers). A logger that interleaves several senders' streams on
its own shows answers after the next SYNC ("overtakes") and timestamps that run backwards.

The answers are attributed by the SYNC counter they carry (canhil: ``EncoderFb.Fb_Sync`` and
``DriveStatus.Status_Sync``, the low byte of ``Sync.Sync_Cycle``), so an answer that merely arrives
late is told from one that answers the newer SYNC. Reads the file only: no bus, no decoding library.

``python -m hil.log.bus_order OUT/bus.log`` prints the figures.
"""

from __future__ import annotations

import argparse
import collections
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class SyncProtocol:
    """Where a profile's SYNC counter and its answers' echo of it sit in the frames."""

    sync_id: int
    answers: Mapping[int, int]  # answer frame id -> byte offset of the low byte of the SYNC it answers
    sync_counter: tuple[int, int] = (0, 4)  # SYNC frame: (byte offset, length) of its little-endian counter


# dbc/canhil.dbc: Sync 0x080 (Sync_Cycle bits 0..31), EncoderFb 0x181 (Fb_Sync bits 56..63),
# DriveStatus 0x281 (Status_Sync bits 48..55); tests/unit/test_bus_order.py checks these against the DBC
CANHIL = SyncProtocol(sync_id=0x080, answers={0x181: 7, 0x281: 6})
_WINDOW = 256  # SYNCs remembered to attribute an answer (its counter is one byte)


@dataclass(frozen=True)
class BusLogOrder:
    """Order figures of one bus log."""

    frames: int
    backwards: int  # timestamp decreases from one line to the next
    max_backwards_s: float  # the largest of them (0.0 if none)
    syncs: int  # SYNCs, a repeat of the same counter (a period opened again) counted once
    sync_overtakes: int  # SYNCs k still lacking an answer at SYNC k+1 that was logged after it
    unanswered: int  # SYNCs k followed by a SYNC k+1 with some answer to k never logged
    orphan_answers: int  # answers whose SYNC is not in the log (before its SYNC, or that SYNC lost)
    sync_gaps: int  # SYNC counter values skipped within a run (counter restarts at a new variant)
    sync_repeats: int = 0  # SYNCs that repeated the previous counter (lockstep opened the period again)
    lost: int | None = None  # frames the logger itself reported lost (the run's summary), where known
    bad_lines: list[str] = field(default_factory=list)

    @property
    def in_order(self) -> bool:
        """Non-decreasing timestamps and every SYNC's answers logged before the next SYNC."""
        return self.backwards == 0 and self.sync_overtakes == 0 and self.unanswered == 0 and not self.bad_lines

    def summary(self) -> str:
        lost = "unknown" if self.lost is None else str(self.lost)
        return (
            f"{self.frames} frames, {self.syncs} SYNCs: timestamps backwards {self.backwards} times "
            f"(max {self.max_backwards_s * 1e3:.3f} ms); SYNC overtaken by the next {self.sync_overtakes}, "
            f"unanswered {self.unanswered}, orphan answers {self.orphan_answers}, SYNC gaps {self.sync_gaps}, "
            f"repeats {self.sync_repeats}; "
            f"frames lost by the logger {lost}"
            + (f"; {len(self.bad_lines)} unreadable line(s)" if self.bad_lines else "")
        )


def parse_candump_line(line: str) -> tuple[float, int, bytes] | None:
    """(timestamp, can id, data) of one ``candump -l`` line; None if it is not one.

    ``(1700000000.000123) can0 181#0102...`` (classical), ``...#R`` (remote, no data), ``...##1AABB``
    (CAN FD: one flags digit, then data); python-can appends `` R``/`` T`` (rx/tx), ignored here.
    """
    parts = line.split()
    if len(parts) < 3 or not (parts[0].startswith("(") and parts[0].endswith(")")):
        return None
    try:
        ts = float(parts[0][1:-1])
        ident, _, data = parts[2].partition("#")
        can_id = int(ident, 16)
        if data.startswith("#"):
            data = data[2:]  # FD flags digit
        payload = b"" if data.startswith("R") else bytes.fromhex(data)
    except ValueError:
        return None
    return ts, can_id, payload


def _frames(path: Path, bad: list[str]) -> Iterator[tuple[float, int, bytes]]:
    with open(path, encoding="ascii", errors="replace") as f:
        for n, line in enumerate(f, 1):
            if not line.strip():
                continue
            rec = parse_candump_line(line)
            if rec is None:
                bad.append(f"{path}: line {n}: {line.strip()[:80]!r}")
                continue
            yield rec


def check_bus_log(path: str | Path, protocol: SyncProtocol = CANHIL, lost: int | None = None) -> BusLogOrder:
    """Order figures of the ``candump -l`` log at ``path`` (see the module docstring).

    ``lost``: how many frames the logger said it missed (a log cannot tell); by default what the
    run's ``summary.json`` beside the log says (``bus_log.lost``), None where there is none.
    """
    if lost is None:
        lost = _lost_from_summary(Path(path))
    bad: list[str] = []
    frames = backwards = syncs = repeats = overtakes = unanswered = orphans = gaps = 0
    max_back = 0.0
    last_ts: float | None = None
    recent: collections.deque[int] = collections.deque(maxlen=_WINDOW)  # SYNC counters, newest last
    seen: dict[int, set[int]] = {}  # index of a SYNC in the log -> answer ids logged for it
    short: dict[int, frozenset[int]] = {}  # SYNC index -> answer ids it still lacked at the next SYNC
    late: set[int] = set()  # SYNC indices with one of those answers logged after a later SYNC
    need = frozenset(protocol.answers)
    off, size = protocol.sync_counter
    prev_cycle: int | None = None

    def settle(index: int) -> None:  # SYNC ``index`` has a successor and is beyond reach of answers
        nonlocal overtakes, unanswered
        short.pop(index, None)
        if need - seen.pop(index, set()):
            unanswered += 1
        if index in late:
            late.discard(index)
            overtakes += 1

    for ts, can_id, data in _frames(Path(path), bad):
        frames += 1
        if last_ts is not None and ts < last_ts:
            backwards += 1
            max_back = max(max_back, last_ts - ts)
        last_ts = ts
        if can_id == protocol.sync_id and len(data) >= off + size:
            cycle = int.from_bytes(data[off : off + size], "little")
            if cycle == prev_cycle:  # the same period opened again (lockstep retry): one SYNC
                repeats += 1
                continue
            if prev_cycle is not None and cycle > prev_cycle + 1:
                gaps += cycle - prev_cycle - 1
            prev_cycle = cycle
            if syncs >= _WINDOW:
                settle(syncs - _WINDOW)
            if syncs:
                short[syncs - 1] = need - seen.get(syncs - 1, set())
            syncs += 1
            recent.append(cycle)
            continue
        byte = protocol.answers.get(can_id)
        if byte is None or len(data) <= byte:
            continue
        echo = data[byte]
        # what it answers: the newest SYNC whose counter has that low byte
        for back, cycle in enumerate(reversed(recent)):
            if cycle & 0xFF == echo:
                index = syncs - 1 - back
                seen.setdefault(index, set()).add(can_id)
                if back and can_id in short.get(index, ()):
                    late.add(index)  # (a repeat of an answer it already had is not an overtake)
                break
        else:
            orphans += 1
    for index in range(max(0, syncs - _WINDOW), syncs - 1):  # the last SYNC has no successor
        settle(index)
    return BusLogOrder(
        frames=frames,
        backwards=backwards,
        max_backwards_s=max_back,
        syncs=syncs,
        sync_repeats=repeats,
        sync_overtakes=overtakes,
        unanswered=unanswered,
        orphan_answers=orphans,
        sync_gaps=gaps,
        lost=lost,
        bad_lines=bad,
    )


def _lost_from_summary(log: Path) -> int | None:
    """What the logger of a ``hil run`` reported lost, from the run's summary.json beside the log."""
    import json

    try:
        lost = json.loads((log.parent / "summary.json").read_text())["bus_log"]["lost"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return lost if isinstance(lost, int) else None


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m hil.log.bus_order", description=__doc__.split("\n\n")[0])
    ap.add_argument("log", type=Path, nargs="+", help="candump -l file(s), e.g. OUT/bus.log")
    args = ap.parse_args(argv)
    ok = True
    for path in args.log:
        if not path.is_file():
            print(f"{path}: no such file", file=sys.stderr)
            ok = False
            continue
        order = check_bus_log(path)
        print(f"{path}: {'in bus order' if order.in_order else 'NOT in bus order'}: {order.summary()}")
        ok = ok and order.in_order
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
