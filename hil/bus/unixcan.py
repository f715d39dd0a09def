"""``unixcan``: a broadcast CAN bus between processes on one host over AF_UNIX datagram sockets.

No kernel CAN, no root, no network, no broker process. Every bus instance binds one socket file in a
per-channel directory; sending a frame is a ``sendto`` to every other member's socket file.

Layout on disk::

    $CANHIL_UNIXCAN_DIR/<channel>/<pid>-<token>.sock       (if the env var is set, or socket_dir=), else
    $XDG_RUNTIME_DIR/canhil-unixcan/<channel>/...          (if set), else
    <tempdir>/canhil-unixcan-<uid>/<channel>/...

Datagram = Linux ``struct can_frame`` (16 B) or ``struct canfd_frame`` (72 B), exactly as SocketCAN
writes them (can_id with EFF/RTR/ERR flags, len, flags, len8_dlc, data), followed by a 16-byte trailer:
send timestamp (float64, ``time.time()``; on vcan the kernel also stamps at send time), sender id,
count of frames this sender had to drop for this receiver since the last delivered one, magic, flags.
Frame kind is told by datagram length, like SocketCAN's CAN_MTU / CANFD_MTU.

Semantics follow python-can's ``socketcan`` interface:

- own frames are not received unless ``receive_own_messages=True`` (then with ``is_rx=False``);
- ``fd=False`` ignores received CAN FD frames and refuses to send them;
- ``can_filters`` are matched in software (python-can's ``_matches_filters``); error frames bypass the
  id filters (SocketCAN routes them through the separate error mask) unless ``ignore_rx_error_frames``;
- sending with no other member succeeds and the frame is discarded (vcan has no ACK either; a real
  controller would retry and go error-passive, which is not useful for a test rig).

Full receive queue (Linux caps an AF_UNIX datagram queue at ``net.unix.max_dgram_qlen`` frames, 10 by
default, 512 on systemd hosts): a sender never waits for a slow or silent receiver (a send-only tool
that never reads must not hold up the rig). The frame is held for that receiver alone, in a backlog of
up to ``BACKLOG`` frames that later sends and receives hand over as soon as it has room, in order;
beyond that the frame is dropped *for that receiver only* and counted (``stats.dropped_full``), like a
SocketCAN socket whose receive buffer is full. ``shutdown()`` waits at most 0.2 s for held frames.
Opt-in: ``peer_timeout`` > 0 makes the sender wait up to that long for a full receiver instead (a tool
replaying a log that must not lose frames); after one timeout that receiver is marked congested and not
waited for again until a frame gets through. The receiver learns how
many frames it missed from the next frame's trailer (``stats.rx_lost``), like SO_RXQ_OVFL.
A member opened with ``drop_when_full=True`` (a bus monitor, a logger) asks never to be waited for:
senders drop its frames at once when its queue is full, exactly like a SocketCAN socket, so a slow
monitor cannot stall a control loop. It says so in its socket file name (``*.drop.sock``).

One order (``hil.bus.arbiter``): a sender holds the channel's wire lock (``flock`` on
``<channel>/wire``) while it stamps a frame with the bus clock and hands it to every receiver, so all
sockets get frames in one order with non-decreasing timestamps, like the one wire of a real bus (a
frame held for a full receiver still reaches that receiver late; waits asked for with
``peer_timeout`` happen after the lock is released, so nobody else waits). The same lock hold writes
the frame into the wire record, the channel's last ``arbiter.SLOTS`` frames in shared memory. A member
opened with ``tap=True`` (a bus logger) is listen-only and reads that record instead of a socket: every
frame of every sender, in bus order, in batches, with no socket queue to overflow and nobody ever
waiting for it; if it falls more than ``SLOTS`` frames behind, the overwritten frames are counted in
``stats.rx_lost`` (never silent). Its socket file (``*.tap``) only marks it present.

Member discovery: a member binds its socket and bumps the wire's membership counter under the wire
lock, and so does one that leaves; a sender reads the counter under the same lock and re-lists the
directory only when it moved, so a member that joins is reached by every frame stamped after its
bind() returned (and no frame costs a ``stat``). A socket file whose process died answers
ECONNREFUSED; it is unlinked (at join by a connect() probe, later on the first failed send). Sockets
live in a per-user 0700 directory: members of one channel must run as the same user.

What was on the bus before a member joined: :meth:`UnixCanBus.heard_before_join` gives the frames of
the last seconds before the join from members still on the channel, from the wire record, so a node
that must have listened for a while before it acts (a canhil controller: three heartbeat periods with
no other controller) need not wait for it. Nodes reach it through ``hil.process.loop.BusLink``, which
also sends and receives through :meth:`UnixCanBus.send_frames` / :meth:`UnixCanBus.recv_data`: the
same frames as ``send``/``recv``, without a ``can.Message`` each way, and a period's frames of one
node in one hold of the wire.
"""

from __future__ import annotations

import collections
import contextlib
import logging
import math
import os
import re
import secrets
import select
import socket
import stat
import struct
import tempfile
import threading
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import can
from can.bus import CanProtocol

from hil.bus.arbiter import WIRE_NAME, Wire, WireError, open_wire, remove_dead_channel

log = logging.getLogger(__name__)

CAN_EFF_FLAG = 0x80000000
CAN_RTR_FLAG = 0x40000000
CAN_ERR_FLAG = 0x20000000
CAN_EFF_MASK = 0x1FFFFFFF
CAN_SFF_MASK = 0x000007FF
CANFD_BRS = 0x01
CANFD_ESI = 0x02
CANFD_FDF = 0x04
CAN_MTU = 16
CANFD_MTU = 72

_HDR = struct.Struct("=IBBBB")  # can_id, len, flags (pad for classical), res0, len8_dlc (res1 for FD)
_TRAILER = struct.Struct("=dIHBB")  # timestamp, sender id, lost-before, magic, flags
_MAGIC = 0xCA
_F_ECHO = 0x01  # the frame is the sender's own echo (receive_own_messages)
# a classical data frame in one pack: can_id, len, (flags, res0, len8_dlc = 0), data padded to 8 bytes
_CLASSIC_BODY = struct.Struct("=IB3x8s")
# a whole classical datagram in one unpack: can_id, len, flags, res0, len8_dlc, data, then the trailer
_CLASSIC = struct.Struct("=IBBBB8sdIHBB")
_DONTWAIT = socket.MSG_DONTWAIT
_CLASSIC_SIZE = CAN_MTU + _TRAILER.size
_FD_SIZE = CANFD_MTU + _TRAILER.size
_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)
# len -> smallest valid CAN FD payload length >= len (the kernel pads FD payloads to a DLC step)
_FD_PAD = [next(n for n in _FD_LENGTHS if n >= i) for i in range(65)]

_SUN_PATH_MAX = 107  # sizeof(sun_path) - 1 for the NUL
_CHANNEL_RE = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,31}")
_SOCK_SUFFIX = ".sock"
_DROP_SUFFIX = ".drop.sock"  # member asks senders never to wait for it
_TAP_SUFFIX = ".tap"  # a listen-only tap: present on the channel, but nobody sends to its socket
TAP_POLL_S = 0.002  # how often an idle tap looks at the wire record (it only logs: latency is free)
ENV_DIR = "CANHIL_UNIXCAN_DIR"
# Bit timing means nothing on a loopback bus; accept and ignore it so specs written for real hardware
# (pcan:...,bitrate=500000 -> unixcan:...,bitrate=500000) still open.
IGNORED_OPTIONS = frozenset(
    {
        "bitrate",
        "data_bitrate",
        "timing",
        "f_clock",
        "sjw",
        "tseg1",
        "tseg2",
        "nof_samples",
        "btr0",
        "btr1",
        "local_loopback",
    }
)
# What a unixcan spec may set (hil.bus.spec checks specs against this; the bus itself ignores unknown
# keyword arguments like every python-can interface, because python-can tools pass extras such as
# single_handle).
OPTIONS = frozenset(
    {"receive_own_messages", "fd", "ignore_rx_error_frames", "peer_timeout", "drop_when_full", "socket_dir", "tap"}
)


class UnixCanError(can.CanInitializationError):
    """The unixcan bus could not be opened (bad channel, unusable socket directory)."""


@dataclass
class UnixCanStats:
    """Counters of one bus instance; read them to see whether anything was lost."""

    sent: int = 0  # frames passed to send()
    delivered: int = 0  # datagrams handed to other members' sockets
    dropped_full: int = 0  # frames not delivered to a member whose receive queue stayed full
    received: int = 0  # frames returned from the socket (before filters)
    rx_lost: int = 0  # frames senders reported dropped for us (our queue was full)
    rx_ignored: int = 0  # FD frames on a non-FD bus, malformed datagrams
    stale_removed: int = 0  # socket files of dead processes that we unlinked


def socket_root() -> str:
    """The directory holding one subdirectory per unixcan channel."""
    env = os.environ.get(ENV_DIR)
    if env:
        return env
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    if runtime and os.path.isdir(runtime) and os.access(runtime, os.W_OK | os.X_OK):
        return os.path.join(runtime, "canhil-unixcan")
    return os.path.join(tempfile.gettempdir(), f"canhil-unixcan-{os.getuid()}")


def validate_channel(channel: object) -> str:
    """Return the channel name as a string, or raise ValueError naming the bad value."""
    if isinstance(channel, int) and not isinstance(channel, bool) and channel >= 0:
        channel = str(channel)
    if not isinstance(channel, str) or not _CHANNEL_RE.fullmatch(channel):
        raise ValueError(
            f"unixcan channel {channel!r} is invalid: use 1-32 characters from A-Z a-z 0-9 _ . -, "
            "not starting with '.' or '-' (it names a directory)"
        )
    return channel


def _ensure_private_dir(path: str) -> None:
    """Create ``path`` (mode 0700) or check that an existing one is a real directory we own.

    The default root lives in a shared temp dir, so refuse a symlink or another user's directory.
    """
    try:
        os.makedirs(path, mode=0o700, exist_ok=True)
        st = os.lstat(path)
    except OSError as exc:
        raise UnixCanError(f"unixcan: cannot create socket directory {path!r}: {exc.strerror}") from exc
    if not stat.S_ISDIR(st.st_mode):
        raise UnixCanError(f"unixcan: socket directory {path!r} exists but is not a directory")
    if st.st_uid != os.getuid():
        raise UnixCanError(
            f"unixcan: socket directory {path!r} belongs to uid {st.st_uid}, not to us "
            f"(uid {os.getuid()}); set {ENV_DIR} to a directory of your own"
        )
    if st.st_mode & 0o022:
        # another user could plant socket files (frames from a rogue "drive") or remove ours
        raise UnixCanError(
            f"unixcan: socket directory {path!r} has mode {stat.S_IMODE(st.st_mode):04o}: others may "
            f"write to it; make it 0700 (chmod 700 it, or set {ENV_DIR} to a private directory)"
        )


# what recv_data returns: arbitration_id, data, is_extended_id, is_remote_frame, dlc, is_fd, is_error_frame
RawFrame = tuple[int, bytes, bool, bool, int, bool, bool]


# what recv_record returns per frame: timestamp, arbitration_id, data, is_extended_id, is_remote_frame,
# is_error_frame, is_fd, bitrate_switch, error_state_indicator
LoggedFrame = tuple[float, int, bytes, bool, bool, bool, bool, bool, bool]


def _logged(msg: can.Message) -> LoggedFrame:
    data = b"" if msg.is_remote_frame else bytes(msg.data)
    ext, rtr, err = msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame
    return (
        msg.timestamp,
        msg.arbitration_id,
        data,
        ext,
        rtr,
        err,
        msg.is_fd,
        msg.bitrate_switch,
        msg.error_state_indicator,
    )


def _member_id(path: str) -> int | None:
    """The sender id in a member's socket file name (``<pid>-<id:08x>.sock``); None if not one of ours."""
    name = os.path.basename(path)
    try:
        return int(name.split("-", 1)[1].split(".", 1)[0], 16)
    except (IndexError, ValueError):
        return None


BACKLOG = 256  # frames held per receiver whose queue is full (the kernel holds only max_dgram_qlen)


class _Peer:
    __slots__ = ("backlog", "congested", "lossy", "lost", "path")

    def __init__(self, path: str) -> None:
        self.path = path
        self.lossy = path.endswith(_DROP_SUFFIX)  # it prefers drops to making us wait
        self.lost = 0  # frames dropped for this peer since the last delivered (or queued) one
        self.congested = False  # last frame timed out: do not wait again until one gets through
        # frames for this receiver that did not fit its socket queue, oldest first; handed over on
        # later sends/receives without ever waiting (a slow reader gets them late, nobody else waits)
        self.backlog: collections.deque[bytes] = collections.deque()


class UnixCanBus(can.BusABC):
    """A SocketCAN-like broadcast bus between processes of one host (see the module docstring)."""

    def __init__(
        self,
        channel: Any = "canhil",
        can_filters: can.typechecking.CanFilters | None = None,
        receive_own_messages: bool = False,
        fd: bool = False,
        ignore_rx_error_frames: bool = False,
        peer_timeout: float = 0.0,
        drop_when_full: bool = False,
        socket_dir: str | None = None,
        tap: bool = False,
        **kwargs: Any,
    ) -> None:
        self.channel = validate_channel(channel)
        self._tap = bool(tap)
        if isinstance(peer_timeout, bool) or not isinstance(peer_timeout, int | float) or peer_timeout < 0:
            raise ValueError(f"unixcan peer_timeout must be a number >= 0 (seconds), got {peer_timeout!r}")
        self.channel_info = f"unixcan channel '{self.channel}'"
        self._receive_own = bool(receive_own_messages)
        self._fd = bool(fd)
        self._can_protocol = CanProtocol.CAN_FD if fd else CanProtocol.CAN_20
        self._ignore_err = bool(ignore_rx_error_frames)
        self._peer_timeout = float(peer_timeout)
        unknown = sorted(k for k in kwargs if k not in IGNORED_OPTIONS)
        if unknown:
            log.debug("unixcan: ignoring keyword arguments %s", ", ".join(unknown))
        self.stats = UnixCanStats()

        root = socket_dir or socket_root()
        self.directory = os.path.join(root, self.channel)
        self._id = secrets.randbits(32)
        self._pid = os.getpid()
        suffix = _TAP_SUFFIX if self._tap else _DROP_SUFFIX if drop_when_full else _SOCK_SUFFIX
        self.path = os.path.join(self.directory, f"{os.getpid()}-{self._id:08x}{suffix}")
        if len(os.fsencode(self.path)) > _SUN_PATH_MAX:
            raise UnixCanError(
                f"unixcan: socket path {self.path!r} is longer than AF_UNIX allows ({_SUN_PATH_MAX} bytes); "
                f"set {ENV_DIR} (or socket_dir) to a shorter directory"
            )
        _ensure_private_dir(root)
        self._rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._tx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)  # unbound; blocking + SO_SNDTIMEO
        self._joined_seq = 0  # the wire's sequence number at our join: frames from it on reach us
        self._joined_wall = 0.0  # bus clock (time.time) at our join
        self.joined_at = 0.0  # time.monotonic() at our join
        try:
            self._wire: Wire = self._bind()
        except BaseException:
            self._rx.close()
            self._tx.close()
            raise
        # a tap reads the wire record from the frame after its join on, in bus order
        self._tap_next = self._joined_seq
        self._tap_pending: collections.deque[bytes] = collections.deque()
        self._tx_lock = threading.Lock()  # one sender at a time keeps per-peer order and counters sane
        self._tx_timeout = -1.0  # SO_SNDTIMEO currently set on self._tx
        self._peers: dict[str, _Peer] = {}
        self._backlogged = 0  # frames in all peers' backlogs
        self._flusher: threading.Thread | None = None
        self._members = -1  # the wire's membership counter when we last listed the members
        self._sent = False  # sent since the last receive
        self._prune_stale()
        self._remove_dead_channels()
        with self._wire.held():
            self._refresh()
        kwargs.update(receive_own_messages=receive_own_messages, fd=fd)
        super().__init__(channel=self.channel, can_filters=can_filters, **kwargs)

    # ---- membership -------------------------------------------------------------------------------

    def _bind(self) -> Wire:
        """Bind our socket under the channel's wire lock (a leaving member checks, under that lock,
        whether it was the last one and removes the wire file); return the wire, unlocked."""
        # Another member's shutdown may rmdir the (empty) channel directory between our makedirs
        # and bind: retry a few times.
        for _ in range(5):
            with contextlib.suppress(FileExistsError):
                os.mkdir(self.directory, 0o700)
            try:
                _ensure_private_dir(self.directory)  # the channel directory too, not only the root
            except UnixCanError:
                if not os.path.lexists(self.directory):
                    continue  # removed by a member's shutdown between mkdir and the check
                raise
            try:
                wire = open_wire(self.directory)
            except FileNotFoundError:
                continue
            except WireError as exc:
                # e.g. a wire file of another version left by members that were all killed: a dead
                # channel is swept as any other join sweeps one; a live one of another version is refused
                if self._sweep(self.directory):
                    continue
                raise UnixCanError(f"unixcan: channel {self.channel!r}: {exc}") from exc
            except OSError as exc:
                raise UnixCanError(f"unixcan: channel {self.channel!r}: {exc}") from exc
            try:
                self._rx.bind(self.path)
            except OSError as exc:
                wire.close()
                if isinstance(exc, FileNotFoundError):
                    continue
                raise UnixCanError(
                    f"unixcan: cannot bind {self.path!r} for channel {self.channel!r}: {exc.strerror}"
                ) from exc
            # still under the lock: every frame stamped from here on reaches us (senders list the
            # members again when the counter moved), and the record before it is what we missed
            wire.membership_changed()
            self._joined_seq = wire.head()
            self._joined_wall = time.time()
            self.joined_at = time.monotonic()
            wire.release()
            return wire
        raise UnixCanError(f"unixcan: channel directory {self.directory!r} keeps disappearing")

    def _member_paths(self, taps: bool = False) -> list[str]:
        """Other members' socket files: those frames go to, and with ``taps`` the listen-only taps."""
        try:
            names = os.listdir(self.directory)
        except FileNotFoundError:
            return []
        own = os.path.basename(self.path)
        return [
            os.path.join(self.directory, n)
            for n in names
            if (n.endswith(_SOCK_SUFFIX) or (taps and n.endswith(_TAP_SUFFIX))) and n != own
        ]

    def _prune_stale(self) -> None:
        """At join, unlink socket files whose process is gone (connect answers ECONNREFUSED)."""
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as probe:
            for path in self._member_paths(taps=True):
                try:
                    probe.connect(path)
                except ConnectionRefusedError:
                    self._remove_stale(path)
                except OSError:
                    pass

    def _remove_dead_channels(self) -> None:
        """Remove other channels of this root whose members all died (each left a wire file)."""
        root = os.path.dirname(self.directory)
        try:
            names = os.listdir(root)
        except OSError:
            return
        for name in names:
            directory = os.path.join(root, name)
            if directory != self.directory and os.path.exists(os.path.join(directory, WIRE_NAME)):
                self._sweep(directory)

    @staticmethod
    def _sweep(directory: str) -> bool:
        """Remove the channel directory if all its members died; True if it was removed."""
        with socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM) as probe:

            def alive(path: str) -> bool:
                if not path.endswith((_SOCK_SUFFIX, _TAP_SUFFIX)):
                    return True  # not ours to judge: leave the directory alone
                try:
                    probe.connect(path)
                except ConnectionRefusedError:
                    return False
                except OSError:
                    return True
                return True

            return remove_dead_channel(directory, alive)

    def _remove_stale(self, path: str) -> None:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)
            self.stats.stale_removed += 1
            log.debug("unixcan %s: removed stale member %s", self.channel, path)

    def _refresh(self) -> None:
        """List the members again if one joined or left since the last listing (wire lock held)."""
        members = self._wire.members()
        if members != self._members:
            old = self._peers
            self._peers = {p: old.get(p) or _Peer(p) for p in self._member_paths()}
            self._members = members

    @property
    def peers(self) -> list[str]:
        """Socket files of the other members now (re-listed if one joined or left)."""
        with self._tx_lock:
            if self._wire.forked:
                self._reopen_wire()
            with self._wire.held():
                self._refresh()
            return sorted(self._peers)

    def heard_before_join(self, span: float) -> list[can.Message] | None:
        """The frames on the channel in the last ``span`` seconds before this member joined, from
        members still on it, in bus order (what this member would have received had it joined
        ``span`` earlier; from its join on, its socket has every frame). None when the wire record
        no longer reaches back that far: then only listening can tell."""
        if span < 0 or not math.isfinite(span):
            raise ValueError(f"unixcan heard_before_join: span must be a finite number >= 0, got {span!r}")
        with self._tx_lock:
            if self._wire.forked:
                self._reopen_wire()
            with self._wire.held():  # nobody joins or leaves meanwhile
                record = self._wire.before(self._joined_seq, self._joined_wall - span)
                present = {_member_id(p) for p in self._member_paths()}
        if record is None:
            return None
        out = []
        for data in record:
            if len(data) < _TRAILER.size:
                continue
            sender = _TRAILER.unpack_from(data, len(data) - _TRAILER.size)[1]
            if sender not in present:
                continue  # it left: a node that listened now would not hear it either
            msg = self._decode(data)
            if msg is not None and not (msg.is_error_frame and self._ignore_err) and self._matches_filters(msg):
                out.append(msg)
        return out

    # ---- sending ----------------------------------------------------------------------------------

    def _pack(self, msg: can.Message) -> bytes:
        """The Linux can_frame / canfd_frame bytes of ``msg`` (no trailer)."""
        can_id = msg.arbitration_id
        if msg.is_extended_id:
            can_id |= CAN_EFF_FLAG
        if msg.is_remote_frame:
            can_id |= CAN_RTR_FLAG
        if msg.is_error_frame:
            can_id |= CAN_ERR_FLAG
        data = bytes(msg.data) if msg.data else b""
        n = len(data)
        if msg.is_fd:
            if not self._fd:
                raise can.CanOperationError(
                    f"{self.channel_info}: cannot send a CAN FD frame on a bus opened with fd=False"
                )
            if n > 64:
                raise can.CanOperationError(f"{self.channel_info}: CAN FD payload of {n} bytes > 64")
            fdflags = CANFD_FDF
            if msg.bitrate_switch:
                fdflags |= CANFD_BRS
            if msg.error_state_indicator:
                fdflags |= CANFD_ESI
            size = _FD_PAD[n]
            hdr = _HDR.pack(can_id & 0xFFFFFFFF, size, fdflags, 0, 0)
            body = data.ljust(64, b"\x00")
        else:
            if n > 8:
                raise can.CanOperationError(f"{self.channel_info}: classical CAN payload of {n} bytes > 8")
            dlc = msg.dlc
            if msg.is_remote_frame:
                size, len8 = min(dlc, 8), 0
            else:
                size, len8 = n, (dlc if n == 8 and 8 < dlc <= 15 else 0)
            hdr = _HDR.pack(can_id & 0xFFFFFFFF, size, 0, 0, len8)
            body = data.ljust(8, b"\x00")
        return hdr + body

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Deliver ``msg`` to every other member. Never fails for lack of listeners.

        ``timeout`` bounds the total wait for full receive queues (default: ``peer_timeout``).
        """
        self._check_can_send()
        self._transmit((self._pack(msg),), timeout)

    def send_frames(self, frames: Sequence[Any]) -> None:
        """Send ``frames`` back to back, in one hold of the wire (no other member's frame between them),
        each as ``send`` of a ``can.Message`` with its fields would, without building the Message. A
        frame has python-can's field names (arbitration_id, data, is_extended_id, is_remote_frame,
        is_fd, and dlc, which only a remote frame's request length uses): ``hil.wire.profile.Frame``.
        A node's loop sends this way."""
        self._check_can_send()
        bodies = []
        for f in frames:
            data = f.data
            if f.is_extended_id or f.is_remote_frame or f.is_fd or len(data) > 8:
                msg = can.Message(
                    arbitration_id=f.arbitration_id,
                    data=data,
                    is_extended_id=f.is_extended_id,
                    is_remote_frame=f.is_remote_frame,
                    is_fd=f.is_fd,
                    dlc=f.dlc if f.is_remote_frame and f.dlc is not None else None,
                )
                bodies.append(self._pack(msg))
            else:
                # a classical data frame: what _pack makes of it (flags, res0, len8_dlc 0, data padded)
                bodies.append(_CLASSIC_BODY.pack(f.arbitration_id & 0xFFFFFFFF, len(data), data))
        if bodies:
            self._transmit(bodies, None)

    def _check_can_send(self) -> None:
        if self._is_shutdown:
            raise can.CanOperationError(f"{self.channel_info}: bus is shut down")
        if self._tap:
            raise can.CanOperationError(f"{self.channel_info}: a tap is listen-only, it cannot send")

    def _transmit(self, bodies: Sequence[bytes], timeout: float | None) -> None:
        wait = self._peer_timeout if timeout is None else max(0.0, float(timeout))
        self._sent = True
        with self._tx_lock:
            self.stats.sent += len(bodies)
            if self._wire.forked:  # a forked child shares the parent's lock: it needs a wire of its own
                self._reopen_wire()
            wire = self._wire
            waiting: list[tuple[_Peer, bytes]] = []
            sendto = self._tx.sendto
            delivered = 0
            # The frames are on the wire: one sender at a time on the whole channel, so every receiver
            # and the wire record see the same order, and the timestamps rise along it.
            wire.acquire()
            try:
                if wire.members() != self._members:
                    self._refresh()
                for body in bodies:
                    seq, ts = wire.stamp()
                    frame = body + _TRAILER.pack(ts, self._id, 0, _MAGIC, 0)
                    wire.record(seq, ts, frame)
                    gone: list[str] = []
                    for peer in self._peers.values():
                        data = frame
                        if peer.lost:  # tell the receiver how many frames it missed
                            data = body + _TRAILER.pack(ts, self._id, min(peer.lost, 0xFFFF), _MAGIC, 0)
                        if waiting and any(p is peer for p, _ in waiting):
                            waiting.append((peer, data))  # behind its earlier frame of this batch, in order
                            continue
                        try:
                            if peer.backlog and not self._flush_peer(peer):
                                raise BlockingIOError  # still full: behind the older frames, in order
                            sendto(data, _DONTWAIT, peer.path)
                        except BlockingIOError:
                            if peer.lossy or (wait > 0 and peer.congested):
                                self._drop(peer)
                                continue
                            if wait <= 0 or peer.backlog:
                                self._hold(peer, data)  # never wait: a slow reader must not stall the sender
                                continue
                            waiting.append((peer, data))  # waited for below, off the wire: nobody else waits
                            continue
                        except (ConnectionRefusedError, FileNotFoundError) as exc:
                            if isinstance(exc, ConnectionRefusedError):
                                self._remove_stale(peer.path)
                            gone.append(peer.path)
                            continue
                        except OSError as exc:
                            # e.g. EACCES on another user's socket: skip that member, keep the bus usable
                            if not peer.congested:
                                log.warning("unixcan %s: cannot send to %s: %s", self.channel, peer.path, exc)
                            self._drop(peer)
                            continue
                        if peer.lost or peer.congested:
                            peer.lost = 0
                            peer.congested = False
                        delivered += 1
                    for path in gone:
                        self._peers.pop(path, None)  # it left (or died): the next join or leave lists again
                    if self._receive_own:
                        echo = body + _TRAILER.pack(ts, self._id, 0, _MAGIC, _F_ECHO)
                        try:
                            sendto(echo, _DONTWAIT, self.path)
                        except BlockingIOError:
                            self.stats.dropped_full += 1  # we are our own reader: waiting would only stall
            finally:
                wire.release()
            self.stats.delivered += delivered
            if waiting:  # peer_timeout > 0: wait for full receivers, the bus free for the others
                deadline = time.monotonic() + wait
                for peer, data in waiting:
                    if peer.congested:  # an earlier frame of this batch timed out: drop, do not wait again
                        self._drop(peer)
                    elif self._send_blocking(data, peer.path, deadline):
                        peer.lost = 0
                        peer.congested = False
                        self.stats.delivered += 1
                    else:
                        self._drop(peer)

    def _reopen_wire(self) -> None:
        self._wire.detach()  # our copy only: the parent's lock stays the parent's
        try:
            self._wire = open_wire(self.directory)
        except (OSError, WireError) as exc:
            raise can.CanOperationError(f"{self.channel_info}: cannot reopen the wire: {exc}") from exc
        self._wire.release()
        self._members = -1  # list the members again on the next send

    def _send_blocking(self, data: bytes, path: str, deadline: float) -> bool:
        """Wait in the kernel until ``path`` has room (woken when it reads), at most until deadline."""
        left = deadline - time.monotonic()
        if left <= 0:
            return False
        left = max(left, 1e-4)
        if abs(left - self._tx_timeout) > 1e-4:
            sec = int(left)
            self._tx.setsockopt(socket.SOL_SOCKET, socket.SO_SNDTIMEO, struct.pack("@ll", sec, int((left - sec) * 1e6)))
            self._tx_timeout = left
        try:
            self._tx.sendto(data, path)
        except BlockingIOError:
            return False
        except (ConnectionRefusedError, FileNotFoundError):
            return False
        return True

    def _hold(self, peer: _Peer, data: bytes) -> None:
        """Keep a frame for a full receiver; beyond BACKLOG frames it is dropped (for it alone)."""
        if len(peer.backlog) >= BACKLOG:
            self._drop(peer)
            return
        peer.backlog.append(data)
        peer.lost = 0  # the held frame's trailer already tells the receiver
        self._backlogged += 1
        if self._flusher is None or not self._flusher.is_alive():
            # a sender that goes quiet after a burst must still get its held frames out
            self._flusher = threading.Thread(target=self._flush_in_background, name="unixcan-backlog", daemon=True)
            self._flusher.start()

    def _flush_in_background(self) -> None:
        """While frames are held: hand them over every millisecond or so, without ever waiting."""
        while not self._is_shutdown:
            time.sleep(0.001)
            with self._tx_lock:
                if self._is_shutdown:
                    return
                self._flush_backlogs()
                if not self._backlogged:
                    self._flusher = None
                    return

    def _flush_peer(self, peer: _Peer) -> bool:
        """Hand over held frames while the receiver has room; True when none is left. Never waits."""
        while peer.backlog:
            try:
                self._tx.sendto(peer.backlog[0], socket.MSG_DONTWAIT, peer.path)
            except BlockingIOError:
                return False
            except OSError:  # gone: its frames go with it
                self._backlogged -= len(peer.backlog)
                peer.backlog.clear()
                return True
            peer.backlog.popleft()
            self._backlogged -= 1
            self.stats.delivered += 1
            peer.congested = False
        return True

    def _flush_backlogs(self, wait: float = 0.0) -> None:
        """Hand over what the receivers have room for; with ``wait`` > 0 wait up to that long in all."""
        deadline = time.monotonic() + wait
        for peer in list(self._peers.values()):
            while not self._flush_peer(peer):
                if not (wait > 0 and self._send_blocking(peer.backlog[0], peer.path, deadline)):
                    break
                peer.backlog.popleft()
                self._backlogged -= 1
                self.stats.delivered += 1

    def _drop(self, peer: _Peer) -> None:
        peer.lost += 1
        if not peer.congested and not peer.lossy:
            log.warning(
                "unixcan %s: receive queue of %s stayed full; dropping frames for it until it reads",
                self.channel,
                os.path.basename(peer.path),
            )
        peer.congested = True
        self.stats.dropped_full += 1

    def flush_tx_buffer(self) -> None:
        """Hand frames held for full receivers over to those that have room now (never waits)."""
        with self._tx_lock:
            self._flush_backlogs()

    # ---- receiving --------------------------------------------------------------------------------

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._tap:
            return self._recv_tap(timeout)
        data = self._recv_datagram(timeout)
        if data is None:
            return None, False
        msg = self._unpack(data)
        if msg is None:
            return None, False
        if msg.is_error_frame:
            # SocketCAN delivers error frames by its error mask, not by the id filters
            return (None, False) if self._ignore_err else (msg, True)
        return msg, False

    def _recv_datagram(self, timeout: float | None) -> bytes | None:
        """The next datagram of our socket, waiting up to ``timeout`` (None: for ever)."""
        if self._backlogged and self._tx_lock.acquire(blocking=False):  # a receive is a chance too
            try:
                self._flush_backlogs()
            finally:
                self._tx_lock.release()
        rx = self._rx
        sent, self._sent = self._sent, False
        try:
            # just after a send (a SYNC, an answer) what we wait for is not there yet: wait at once rather
            # than first fail to read, a system call and an exception every period
            if not sent or timeout == 0:
                try:
                    return rx.recv(_FD_SIZE + 1, _DONTWAIT)
                except BlockingIOError:
                    if timeout is not None and timeout <= 0:
                        return None
            try:
                ready, _, _ = select.select([rx], [], [], timeout)
            except (OSError, ValueError) as exc:
                raise can.CanOperationError(f"{self.channel_info}: receive failed: {exc}") from exc
            if not ready:
                return None
            try:
                return rx.recv(_FD_SIZE + 1, _DONTWAIT)
            except BlockingIOError:
                return None
        except OSError as exc:
            raise can.CanOperationError(f"{self.channel_info}: receive failed: {exc}", exc.errno) from exc

    def recv_data(self, timeout: float | None) -> RawFrame | None:
        """``recv(timeout)`` as the fields of the frame instead of a ``can.Message``: (arbitration_id,
        data, is_extended_id, is_remote_frame, dlc, is_fd, is_error_frame). The same frames, filters,
        counters and waiting; a node's loop receives this way."""
        if self._tap or self._filters is not None:  # the general path: the tap's record, id filters
            msg = self.recv(timeout)
            if msg is None:
                return None
            data = b"" if msg.is_remote_frame else bytes(msg.data)
            ext, rtr = msg.is_extended_id, msg.is_remote_frame
            return (msg.arbitration_id, data, ext, rtr, msg.dlc, msg.is_fd, msg.is_error_frame)
        start = time.monotonic()
        left = timeout
        while True:
            raw = self._recv_datagram(left)
            if raw is not None:
                if len(raw) == _CLASSIC_SIZE:
                    can_id, n, _f, _r, len8, payload, _ts, _sender, lost, magic, _flags = _CLASSIC.unpack(raw)
                    if magic == _MAGIC:
                        self.stats.received += 1
                        if lost:
                            self.stats.rx_lost += lost
                            log.warning("unixcan %s: %d frame(s) lost, our receive queue was full", self.channel, lost)
                        err = bool(can_id & CAN_ERR_FLAG)
                        if not (err and self._ignore_err):
                            ext = bool(can_id & CAN_EFF_FLAG)
                            rtr = bool(can_id & CAN_RTR_FLAG)
                            n = min(n, 8)
                            return (
                                can_id & (CAN_EFF_MASK if ext else CAN_SFF_MASK),
                                b"" if rtr else payload[:n],
                                ext,
                                rtr,
                                len8 if n == 8 and 8 < len8 <= 15 else n,
                                False,
                                err,
                            )
                    else:
                        self.stats.rx_ignored += 1
                else:
                    msg = self._unpack(raw)
                    if msg is not None and not (msg.is_error_frame and self._ignore_err):
                        data = b"" if msg.is_remote_frame else bytes(msg.data)
                        ext, rtr = msg.is_extended_id, msg.is_remote_frame
                        return (msg.arbitration_id, data, ext, rtr, msg.dlc, msg.is_fd, msg.is_error_frame)
            # as BusABC.recv: a datagram nobody takes costs time; try again while some is left
            if timeout is None:
                continue
            left = timeout - (time.monotonic() - start)
            if left <= 0:
                return None

    def _fill_tap(self, timeout: float | None) -> bool:
        """Frames of the wire record into the tap's queue, waiting up to ``timeout`` for one; what was
        overwritten before the tap read it is counted. False if none came."""
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._tap_pending:
            if self._wire.forked:
                self._reopen_wire()
            frames, missed, self._tap_next = self._wire.read(self._tap_next)
            if missed:
                self.stats.rx_lost += missed
                log.warning("unixcan %s: tap fell behind the wire record: %d frame(s) lost", self.channel, missed)
            self._tap_pending.extend(frames)
            if frames:
                break
            left = TAP_POLL_S if deadline is None else min(TAP_POLL_S, deadline - time.monotonic())
            if left <= 0:
                return False
            time.sleep(left)
        return True

    def recv_record(self, timeout: float | None) -> list[LoggedFrame]:
        """A tap's next frames of the wire record, in bus order, as many as are there (none if the
        timeout ran out first): what ``recv`` would return one by one, as fields (timestamp,
        arbitration_id, data, is_extended_id, is_remote_frame, is_error_frame, is_fd, bitrate_switch,
        error_state_indicator), counted alike. A bus logger reads this way."""
        if not self._tap:
            raise can.CanOperationError(f"{self.channel_info}: recv_record is a tap's (tap=True)")
        if self._filters is not None:  # id filters: the general path, one frame
            msg = self.recv(timeout)
            return [] if msg is None else [_logged(msg)]
        if not self._fill_tap(timeout):
            return []
        out = []
        pending = self._tap_pending
        while pending:
            fields = self._parse(pending.popleft(), True)
            if fields is None:
                continue
            ts, can_id, data, fd, fdflags, _dlc, _echo = fields
            err = bool(can_id & CAN_ERR_FLAG)
            if err and self._ignore_err:
                continue
            ext = bool(can_id & CAN_EFF_FLAG)
            rtr = bool(can_id & CAN_RTR_FLAG)
            aid = can_id & (CAN_EFF_MASK if ext else CAN_SFF_MASK)
            out.append(
                (ts, aid, b"" if rtr else data, ext, rtr, err, fd, bool(fdflags & CANFD_BRS), bool(fdflags & CANFD_ESI))
            )
        return out

    def _recv_tap(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        """The next frame of the wire record, in bus order; what was overwritten is counted."""
        if not self._fill_tap(timeout):
            return None, False
        msg = self._unpack(self._tap_pending.popleft())
        if msg is None:
            return None, False
        if msg.is_error_frame:
            return (None, False) if self._ignore_err else (msg, True)
        msg.is_rx = True  # the tap sent none of them
        return msg, False

    def _decode(self, data: bytes) -> can.Message | None:
        """A datagram as the Message it carries, counting nothing (frames of the wire record)."""
        return self._unpack(data, count=False)

    def _parse(self, data: bytes, count: bool) -> tuple[float, int, bytes, bool, int, int, bool] | None:
        """(timestamp, raw can_id, payload, is_fd, fd flags, dlc, echo) of a datagram this bus takes;
        None for one it ignores (counted with ``count``, as the frames of our socket and tap are)."""
        size = len(data)
        stats = self.stats if count else UnixCanStats()
        if size == _CLASSIC_SIZE:
            is_fd = False
        elif size == _FD_SIZE:
            is_fd = True
            if not self._fd:
                stats.rx_ignored += 1  # like a SocketCAN raw socket without CAN_RAW_FD_FRAMES
                return None
        else:
            stats.rx_ignored += 1
            return None
        ts, _sender, lost, magic, flags = _TRAILER.unpack_from(data, size - _TRAILER.size)
        if magic != _MAGIC:
            stats.rx_ignored += 1
            return None
        stats.received += 1
        if lost and count:
            self.stats.rx_lost += lost
            log.warning("unixcan %s: %d frame(s) lost, our receive queue was full", self.channel, lost)
        can_id, n, fdflags, _res0, len8 = _HDR.unpack_from(data)
        if is_fd:
            n = _FD_PAD[min(n, 64)]
            dlc = n
        else:
            n = min(n, 8)
            dlc = len8 if n == 8 and 8 < len8 <= 15 else n
            fdflags = 0
        return ts, can_id, data[8 : 8 + n], is_fd, fdflags, dlc, bool(flags & _F_ECHO)

    def _unpack(self, data: bytes, count: bool = True) -> can.Message | None:
        fields = self._parse(data, count)
        if fields is None:
            return None
        ts, can_id, payload, is_fd, fdflags, dlc, echo = fields
        ext = bool(can_id & CAN_EFF_FLAG)
        rtr = bool(can_id & CAN_RTR_FLAG)
        return can.Message(
            timestamp=ts,
            arbitration_id=can_id & (CAN_EFF_MASK if ext else CAN_SFF_MASK),
            is_extended_id=ext,
            is_remote_frame=rtr,
            is_error_frame=bool(can_id & CAN_ERR_FLAG),
            is_fd=is_fd,
            bitrate_switch=bool(fdflags & CANFD_BRS),
            error_state_indicator=bool(fdflags & CANFD_ESI),
            dlc=dlc,
            data=None if rtr else payload,
            channel=self.channel,
            is_rx=not echo,
        )

    def fileno(self) -> int:
        if self._tap:
            raise NotImplementedError("a unixcan tap reads the wire record, it has no socket to select on")
        return self._rx.fileno()

    # ---- lifecycle --------------------------------------------------------------------------------

    def shutdown(self) -> None:
        """Close the sockets, remove our socket file, and the channel directory if now empty."""
        if self._is_shutdown:
            return
        if self._backlogged:
            # the last frames (a Done heartbeat, Enable = 0) must still reach a receiver that is merely
            # slow; one that never reads costs this bounded wait once, at the end
            with self._tx_lock, contextlib.suppress(OSError):
                self._flush_backlogs(wait=0.2)
        super().shutdown()
        owner = os.getpid() == self._pid  # a forked child closing its copy must not unlink ours
        if owner and not self._wire.forked and not self._wire.closed:
            # under the wire lock: a member joining now either is listed below or finds no wire file
            # and makes a new one; the last member out removes the wire file
            self._wire.acquire()
            with contextlib.suppress(OSError):
                os.unlink(self.path)
            self._wire.membership_changed()  # senders stop sending to us
            self._wire.close(unlink=not self._member_paths(taps=True))
        elif not self._wire.closed:
            self._wire.detach()
        self._rx.close()
        self._tx.close()
        if owner:
            with contextlib.suppress(OSError):
                os.rmdir(self.directory)  # fails harmlessly while other members remain

    @staticmethod
    def _detect_available_configs() -> list[can.typechecking.AutoDetectedConfig]:
        """Channels that currently have at least one socket file."""
        root = socket_root()
        try:
            names = sorted(os.listdir(root))
        except OSError:
            return []
        found: list[can.typechecking.AutoDetectedConfig] = []
        for name in names:
            with contextlib.suppress(OSError):
                if any(f.endswith(_SOCK_SUFFIX) for f in os.listdir(os.path.join(root, name))):
                    found.append({"interface": "unixcan", "channel": name})
        return found
