"""The unixcan bus's one order: an arbiter every sender passes, and the wire's record that a tap reads.

A real CAN bus carries one frame at a time, so every node sees the same order. unixcan delivers a
frame by one ``sendto`` per receiver, so without help two senders interleave differently at each
receiver and a logger sees a bus that never existed (a drive's answer before the SYNC it answers).

One small file per channel, ``<channel>/wire``, shared by every member through ``mmap``:

- **arbitration**: ``flock`` on it is the bus; a sender holds it while it takes the next sequence
  number, stamps the frame with the bus clock and hands it to every receiver, so frames reach each
  socket in one order. The kernel drops the lock of a process that dies, so a killed member never
  blocks the bus;
- **clock**: the timestamp is ``time.time()`` taken under the lock and never earlier than the last
  one (a wall clock stepped back by NTP would otherwise make the bus run backwards);
- **record**: the last ``SLOTS`` frames, slot ``seq % SLOTS``, written under the same lock. A tap
  (a bus logger) reads them in sequence order, in batches: no socket queue to overflow
  (``net.unix.max_dgram_qlen`` is 10 on many hosts and not ours to change), nothing ever waits for it,
  and what it missed because it fell more than ``SLOTS`` frames behind is known exactly (a gap in the
  sequence), never silent.

- **membership**: a counter every member bumps, under the lock, when it joins or leaves; a sender
  reads it under the lock and lists the channel's members again only when it moved, so every frame
  stamped after a join reaches the new member, at no system call per frame;
- **history**: the record also tells a member what was on the bus just before it joined
  (:meth:`Wire.before`): a controller that must have heard the bus for a while before it may start
  (canhil: three heartbeat periods with no other controller) reads that instead of waiting for it.

Header (64 B): magic, version, slots, slot size, next sequence number, last timestamp, membership
counter. Slot: sequence number + 1 (0 = never written), datagram length, datagram (a unixcan datagram:
frame + trailer, whose first 8 of 16 bytes are the timestamp).
"""

from __future__ import annotations

import contextlib
import fcntl
import mmap
import os
import struct
import time
from collections.abc import Callable, Iterator

WIRE_NAME = "wire"
SLOTS = 32768  # > 8 s of a 1 kHz rig's ~4 frames per period: a logger may stall that long losing nothing
_MAX_DATAGRAM = 88  # CANFD_MTU + the unixcan trailer
_HEADER = struct.Struct("=IIIIQdQ")  # magic, version, slots, slot size, next seq, last timestamp, members
_HEADER_SIZE = 64
_SLOT_HEAD = struct.Struct("=QI4x")  # seq + 1, datagram length
_SLOT_SIZE = _SLOT_HEAD.size + _MAX_DATAGRAM
_MAGIC = 0x57495245  # "WIRE"
_VERSION = 2  # 2: the membership counter (a version-1 member would join without bumping it)
_SEQ_OFFSET = 16  # offset of (next seq, last timestamp) in the header
_SEQ_TS = struct.Struct("=Qd")
_MEMBERS_OFFSET = 32  # offset of the membership counter
_COUNTER = struct.Struct("=Q")
_TRAILER_TS = struct.Struct("=d")  # a datagram's trailer (its last 16 bytes) starts with the timestamp
_TRAILER_SIZE = 16
READ_BATCH = 512  # slots copied per lock hold by a reader (52 kB): bounds how long it holds the bus

# fork generation: a child of os.fork shares its parent's lock (flock is per open file), so a Wire
# opened before the fork must be reopened; counting forks tells that without a getpid per frame
_forks = 0


def _after_fork_in_child() -> None:
    global _forks
    _forks += 1


os.register_at_fork(after_in_child=_after_fork_in_child)


def _slot(index: int) -> int:
    """Byte offset of slot ``index`` in the file."""
    return _HEADER_SIZE + index * _SLOT_SIZE


class WireError(OSError):
    """The channel's wire file is unusable (not ours, wrong format)."""


class Wire:
    """One member's handle on its channel's wire file (see the module docstring).

    ``open_wire`` returns it locked; the caller binds its socket, then calls ``release``: a member that
    leaves checks under the lock whether it was the last one, so a join cannot race that check.
    """

    def __init__(self, path: str, fd: int) -> None:
        self.path = path
        self._fd = fd
        self._fork = _forks
        self._map = mmap.mmap(fd, _HEADER_SIZE + SLOTS * _SLOT_SIZE)
        self._locked = True
        self.closed = False

    # ---- lock -------------------------------------------------------------------------------------

    def acquire(self) -> None:
        fcntl.flock(self._fd, fcntl.LOCK_EX)
        self._locked = True

    def release(self) -> None:
        self._locked = False
        fcntl.flock(self._fd, fcntl.LOCK_UN)

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        self.acquire()
        try:
            yield
        finally:
            self.release()

    @property
    def fd(self) -> int:
        """The file whose flock is the bus (a sender's per-frame path locks it directly)."""
        return self._fd

    @property
    def forked(self) -> bool:
        """True in a forked child: it shares the parent's lock (flock is per open file), so must reopen."""
        return self._fork != _forks

    # ---- the bus clock and record (call with the lock held) ---------------------------------------

    def stamp(self) -> tuple[int, float]:
        """The next frame's sequence number and timestamp (non-decreasing along the sequence)."""
        seq, last = _SEQ_TS.unpack_from(self._map, _SEQ_OFFSET)
        now = time.time()
        return seq, now if now > last else last

    def record(self, seq: int, ts: float, datagram: bytes) -> None:
        """Keep ``datagram`` as frame ``seq`` (taken from ``stamp`` under the same lock hold)."""
        off = _slot(seq % SLOTS)
        self._map[off + _SLOT_HEAD.size : off + _SLOT_HEAD.size + len(datagram)] = datagram
        _SLOT_HEAD.pack_into(self._map, off, seq + 1, len(datagram))
        _SEQ_TS.pack_into(self._map, _SEQ_OFFSET, seq + 1, ts)

    def head(self) -> int:
        """The sequence number the next frame will get."""
        return int(_SEQ_TS.unpack_from(self._map, _SEQ_OFFSET)[0])

    def members(self) -> int:
        """The membership counter: it moves whenever a member joins or leaves (read under the lock)."""
        return int(_COUNTER.unpack_from(self._map, _MEMBERS_OFFSET)[0])

    def membership_changed(self) -> None:
        """A member joined or leaves (call with the lock held): senders list the members again."""
        _COUNTER.pack_into(self._map, _MEMBERS_OFFSET, (self.members() + 1) & 0xFFFFFFFFFFFFFFFF)

    def before(self, end: int, since: float) -> list[bytes] | None:
        """The datagrams of frames ``..end`` (sequence numbers below ``end``) stamped at or after
        ``since`` (bus clock), oldest first; None when the record no longer reaches back to ``since``
        (overwritten, or torn by a writer killed mid-record). Call with the lock held."""
        out: list[bytes] = []
        head = self.head()
        seq = min(end, head) - 1
        oldest = max(0, head - SLOTS)
        while seq >= oldest:
            off = _slot(seq % SLOTS)
            tag, size = _SLOT_HEAD.unpack_from(self._map, off)
            if tag != seq + 1 or not _TRAILER_SIZE <= size <= _MAX_DATAGRAM:
                return None
            start = off + _SLOT_HEAD.size
            (ts,) = _TRAILER_TS.unpack_from(self._map, start + size - _TRAILER_SIZE)
            if ts < since:
                break  # stamps never fall along the sequence: everything older is older still
            out.append(self._map[start : start + size])
            seq -= 1
        else:
            if oldest > 0:
                return None  # the slot that would tell is already overwritten
        out.reverse()
        return out

    def read(self, start: int, limit: int = READ_BATCH) -> tuple[list[bytes], int, int]:
        """Frames from sequence number ``start`` on: (datagrams, missed, next start).

        Holds the lock only to copy the slots (one or two slices of memory: microseconds, so a reader
        never holds up a sender); ``missed`` counts frames already overwritten (the reader fell more
        than SLOTS behind) or torn (a writer killed mid-record).
        """
        with self.held():
            head = self.head()
            missed = 0
            if head - start > SLOTS:
                missed = head - SLOTS - start
                start = head - SLOTS
            end = min(head, start + limit)
            first, count = start % SLOTS, end - start
            if first + count <= SLOTS:
                raw = self._map[_slot(first) : _slot(first + count)]
            else:  # the range wraps around the end of the ring
                raw = self._map[_slot(first) : _slot(SLOTS)] + self._map[_slot(0) : _slot(first + count - SLOTS)]
        out: list[bytes] = []
        for n, seq in enumerate(range(start, end)):
            off = n * _SLOT_SIZE
            tag, size = _SLOT_HEAD.unpack_from(raw, off)
            if tag != seq + 1 or size > _MAX_DATAGRAM:
                missed += 1
                continue
            out.append(raw[off + _SLOT_HEAD.size : off + _SLOT_HEAD.size + size])
        return out, missed, end

    # ---- lifecycle --------------------------------------------------------------------------------

    def detach(self) -> None:
        """Forget an inherited handle (a forked child) without touching the lock it shares."""
        self.closed = True
        with contextlib.suppress(ValueError, BufferError):
            self._map.close()
        with contextlib.suppress(OSError):
            os.close(self._fd)  # the parent still holds the open file: its lock stays

    def close(self, unlink: bool = False) -> None:
        """Close the handle; ``unlink`` (the last member, lock held) removes the file too."""
        self.closed = True
        if unlink:
            with contextlib.suppress(OSError):
                os.unlink(self.path)
        with contextlib.suppress(ValueError, BufferError):
            self._map.close()
        with contextlib.suppress(OSError):
            os.close(self._fd)  # also drops our lock


def open_wire(directory: str) -> Wire:
    """Open (creating if needed) the wire file of a channel directory; returned with the lock held.

    Raises FileNotFoundError if the directory vanished (a leaving member removed it: retry) and
    WireError if the file is not one of ours.
    """
    path = os.path.join(directory, WIRE_NAME)
    for _ in range(20):
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC | os.O_NOFOLLOW, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            st = os.fstat(fd)
            try:
                same = os.stat(path).st_ino == st.st_ino
            except FileNotFoundError:
                same = False
            if not same:  # the last member unlinked it between our open and our lock: a new one
                os.close(fd)
                continue
            if st.st_uid != os.getuid():
                raise WireError(f"unixcan: {path!r} belongs to uid {st.st_uid}, not to us")
            _initialise(fd, path, st.st_size)
            return Wire(path, fd)
        except BaseException:
            with contextlib.suppress(OSError):
                os.close(fd)
            raise
    raise WireError(f"unixcan: {path!r} keeps being replaced")


def _initialise(fd: int, path: str, size: int) -> None:
    total = _HEADER_SIZE + SLOTS * _SLOT_SIZE
    head = os.pread(fd, _HEADER.size, 0)
    if size == 0 or (size == total and not any(head)):  # new, or its creator died before the header
        os.ftruncate(fd, total)  # sparse: pages are only allocated as the record fills
        os.pwrite(fd, _HEADER.pack(_MAGIC, _VERSION, SLOTS, _SLOT_SIZE, 0, 0.0, 0), 0)
        return
    if len(head) < _HEADER.size:
        raise WireError(f"unixcan: {path!r} is truncated ({size} bytes); remove it")
    magic, version, slots, slot_size, _, _, _ = _HEADER.unpack(head)
    if (magic, version, slots, slot_size) != (_MAGIC, _VERSION, SLOTS, _SLOT_SIZE) or size != total:
        raise WireError(
            f"unixcan: {path!r} is not a wire file of this version (magic {magic:#x}, version {version}, "
            f"{slots} slots of {slot_size} B); remove it when no member is on the channel"
        )


def remove_dead_channel(directory: str, alive: Callable[[str], bool]) -> bool:
    """Remove a channel directory whose members all died (SIGKILL leaves socket files and the wire
    file behind); True if removed. ``alive(path)`` tells a live member's socket file.

    Under the channel's wire lock, like a member leaving: a member joining meanwhile either is seen
    alive here or finds the wire file gone and starts a new one.
    """
    path = os.path.join(directory, WIRE_NAME)
    try:
        fd = os.open(path, os.O_RDWR | os.O_CLOEXEC | os.O_NOFOLLOW)
    except OSError:
        return False
    try:
        if not _try_lock(fd):
            return False  # a member is sending right now: alive
        names = os.listdir(directory)
        others = [n for n in names if n != WIRE_NAME]
        if any(alive(os.path.join(directory, n)) for n in others):
            return False
        for n in others:
            with contextlib.suppress(OSError):
                os.unlink(os.path.join(directory, n))
        os.unlink(path)
    except OSError:
        return False
    finally:
        os.close(fd)
    with contextlib.suppress(OSError):
        os.rmdir(directory)
    return True


def _try_lock(fd: int) -> bool:
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True
