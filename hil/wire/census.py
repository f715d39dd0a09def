"""Counting what a node receives but does not use, and a bounded record of what it rejected.

A node that silently drops a frame cannot tell a user that something else is talking on its bus; a
node that keeps every rejection message grows without bound under a flood of bad frames. So frames
that are addressed to nobody here are counted by kind, and rejections are counted by reason with
only the last few messages kept. Stdlib only (pure nodes use it).
"""

from __future__ import annotations

import re
from collections import Counter, deque
from collections.abc import Iterator
from typing import Any, Protocol

# kinds of frames that no handler of this node consumes
KINDS = ("error", "remote", "extended", "fd", "unknown_id")


class _FrameLike(Protocol):
    arbitration_id: int
    is_remote_frame: bool
    is_extended_id: bool
    is_fd: bool


def kind_of(msg: _FrameLike, known_ids: frozenset[int] | set[int] | None = None) -> str | None:
    """Why ``msg`` is addressed to nobody here (one of KINDS), or None if a handler wants it.

    The rig's frames are classical CAN data frames with 11-bit ids: an RTR, extended or FD frame with
    a known id is still not one of ours (an FD frame's 64 bytes must not be cut to a command).
    ``known_ids`` None: the caller already knows nobody wants it, only its kind is asked."""
    if getattr(msg, "is_error_frame", False):
        return "error"
    if msg.is_remote_frame:
        return "remote"
    if msg.is_extended_id:
        return "extended"
    if msg.is_fd:
        return "fd"
    if known_ids is None or msg.arbitration_id not in known_ids:
        return "unknown_id"
    return None


class FrameCensus:
    """Counts of frames addressed to nobody here, by kind, and of the unknown ids seen."""

    MAX_IDS = 64  # distinct unknown ids remembered (a fuzzer sends thousands; the total still counts)

    def __init__(self, known_ids: set[int] | frozenset[int] | None = None) -> None:
        self.known = None if known_ids is None else frozenset(known_ids)
        self.counts: Counter[str] = Counter()
        self.unknown_ids: Counter[int] = Counter()

    def ignore(self, msg: _FrameLike) -> bool:
        """True (and counted) if no handler here wants ``msg`` (by ``known_ids``)."""
        kind = kind_of(msg, self.known)
        if kind is None:
            return False
        self.count(msg, kind)
        return True

    def count(self, msg: _FrameLike, kind: str | None = None) -> None:
        """Count a frame that nobody here took, by its kind."""
        kind = kind or kind_of(msg) or "unknown_id"
        self.counts[kind] += 1
        if kind == "unknown_id" and (msg.arbitration_id in self.unknown_ids or len(self.unknown_ids) < self.MAX_IDS):
            self.unknown_ids[msg.arbitration_id] += 1

    @property
    def total(self) -> int:
        return sum(self.counts.values())

    def as_dict(self) -> dict[str, Any]:
        return {
            "total": self.total,
            **{k: self.counts.get(k, 0) for k in KINDS},
            "unknown_ids": {f"0x{i:X}": n for i, n in sorted(self.unknown_ids.items())},
        }


_NUMBER = re.compile(r"-?\b(0x[0-9A-Fa-f]+|\d+(\.\d+)?(e[-+]?\d+)?)\b")


def reason_of(message: str) -> str:
    """The message with its numbers replaced: "SYNC 5 out of sequence (expected 4)" and "SYNC 9 ..."
    are one reason."""
    return _NUMBER.sub("#", message)[:120]


class ErrorLog:
    """Rejection messages: counted per reason (bounded), only the last ``keep`` kept in full.

    Behaves like the list it replaces where the nodes use it: ``append``, ``len`` (every message ever
    appended), indexing and slicing over the messages kept (``log[-1]`` is the latest)."""

    MAX_REASONS = 64

    def __init__(self, keep: int = 100) -> None:
        self._last: deque[str] = deque(maxlen=keep)
        self.total = 0
        self.by_reason: Counter[str] = Counter()

    def append(self, message: str) -> None:
        self.total += 1
        self._last.append(message)
        reason = reason_of(message)
        if reason not in self.by_reason and len(self.by_reason) >= self.MAX_REASONS:
            reason = "(other reasons)"
        self.by_reason[reason] += 1

    def __len__(self) -> int:
        return self.total

    def __bool__(self) -> bool:
        return self.total > 0

    def __getitem__(self, index: int | slice) -> Any:
        return list(self._last)[index] if isinstance(index, slice) else self._last[index]

    def __iter__(self) -> Iterator[str]:
        return iter(list(self._last))

    @property
    def kept(self) -> int:
        return len(self._last)

    def as_dict(self) -> dict[str, Any]:
        return {"total": self.total, "by_reason": dict(self.by_reason.most_common()), "last": list(self._last)}
