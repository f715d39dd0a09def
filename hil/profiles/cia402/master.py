"""The controller's side of a CiA 402 drive in cyclic synchronous torque, on ``canopen.BaseNode402``.

Start-up is a conversation (SDO requests that block for their answers), which the library runs
itself: :meth:`Cia402Master.connect` gets a :class:`FrameLink` (the bus in the rig's processes, an
in-memory link to the emulated drive offline), runs a receive thread for the library while it lasts,
and does, all through canopen's own calls:

1. NMT PRE-OPERATIONAL; SDO 0x1000 must say "CiA 402" (no answer: :class:`DriveSilent`);
2. refuse a drive in FAULT (0x6041), reporting 0x603F (:class:`DriveFault`);
3. read the rated torque 0x6076 (the unit of 0x6071/0x6077) and the heartbeat period 0x1017;
4. PDO mapping by SDO (``pdo.save()``): RPDO1 = controlword + target torque, TPDO1 = statusword +
   torque actual, TPDO2 = position + velocity actual, all synchronous (transmission type 1), the rest off;
5. target torque 0 by SDO, ``op_mode = 'CYCLIC SYNCHRONOUS TORQUE'`` (checked by 0x6061);
6. NMT OPERATIONAL; ``state = 'OPERATION ENABLED'`` (the library's walk of the state machine, over SDO
   because no SYNC runs yet, so the walk is the same in every mode and never depends on a timer).

After that every period is frames only: ``open_period`` is the SYNC, ``on_frame`` decodes the two TPDOs
through canopen's PDO maps into :class:`Feedback` (position = increments / counts per unit, torque =
per mille x rated torque), ``command`` fills RPDO1 through the same maps. Safety: a torque ceiling of
the controller's own (``torque_ceiling``, besides the INT16 range of 0x6071), an EMCY or a FAULT in the
statusword or a drive that leaves OPERATION ENABLED -> :class:`DriveFault`; heartbeat or TPDOs overdue
-> :class:`DriveSilent`; ``stop`` (every exit path) = target torque 0, then disable voltage.
"""

from __future__ import annotations

import contextlib
import logging
import math
import struct
import threading
import time
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Protocol

import canopen
from canopen.profiles.p402 import BaseNode402
from canopen.sdo import SdoAbortedError, SdoCommunicationError
from canopen.sdo.constants import EXPEDITED, REQUEST_DOWNLOAD, SDO_STRUCT, SIZE_SPECIFIED

from hil.profiles.cia402 import objects as od
from hil.profiles.cia402.network import FrameNetwork
from hil.profiles.cia402.power import SW_INTERNAL_LIMIT, PowerState, decode_statusword
from hil.wire.profile import Clocking, DriveFault, DriveSilent, Feedback, Frame, MasterSide

CW_ENABLE_OPERATION = 0x000F
CW_DISABLE_VOLTAGE = 0x0000


class FrameLink(Protocol):
    """Where a start-up conversation goes: the bus (rig processes) or the emulated drive (offline)."""

    def send(self, frame: Frame) -> None: ...
    def recv(self, timeout: float) -> Frame | None: ...


class Cia402Master(MasterSide):
    """BaseNode402 driving one CiA 402 drive (node ``node``) in CST."""

    clocking = Clocking.SYNC_PDO

    def __init__(
        self,
        node: int = 1,
        counts_per_unit: float = 1e5,
        torque_ceiling: float | None = None,
        eds: str | Path = od.EDS_PATH,
        tpdo_timeout: float = 0.5,
        sdo_timeout: float = 0.5,
    ) -> None:
        if not 1 <= node <= 127:
            raise ValueError(f"cia402.node: a CANopen node id is 1..127, got {node!r}")
        if not counts_per_unit > 0:
            raise ValueError(f"cia402.counts_per_unit: must be > 0, got {counts_per_unit!r}")
        if torque_ceiling is not None and not (torque_ceiling > 0 and math.isfinite(torque_ceiling)):
            raise ValueError(f"cia402.torque_ceiling: must be a finite number > 0, got {torque_ceiling!r}")
        self.node_id = node
        self.counts_per_unit = counts_per_unit
        self.torque_ceiling = torque_ceiling
        self.tpdo_timeout = tpdo_timeout
        self._link: FrameLink | None = None
        self._outbox: list[Frame] = []
        self.net = FrameNetwork(self._send)
        self.node = BaseNode402(node, str(eds))
        self.node.sdo.RESPONSE_TIMEOUT = sdo_timeout
        self.net.add_node(self.node)
        self.node.emcy.add_callback(self._on_emcy)
        self.rated_torque = 0.0  # scenario units per 1000 per mille, read from 0x6076
        self.heartbeat_period: float | None = None
        self._ready = False
        self._cycle: int | None = None
        self._got: set[int] = set()
        self._problem: DriveFault | None = None
        self._last_heartbeat: float | None = None
        self._last_tpdo: float | None = None
        self.clamped = 0
        self.faults: list[str] = []

    # -- start-up ----------------------------------------------------------------------------------
    def startup(self) -> Sequence[Frame]:
        return ()  # the start-up is the conversation of connect()

    def connect(self, link: FrameLink, timeout: float = 10.0) -> None:
        """The blocking start-up conversation (see the module docstring). Raises DriveSilent/DriveFault."""
        self._link = link
        stop = threading.Event()
        pump = threading.Thread(target=self._pump, args=(link, stop), name="cia402-startup", daemon=True)
        pump.start()
        try:
            with _quiet_sdo_fallback_warnings():
                self._converse()
        finally:
            stop.set()
            pump.join()
            self._link = None
        self._ready = True

    def _pump(self, link: FrameLink, stop: threading.Event) -> None:
        while not stop.is_set():
            frame = link.recv(0.02)
            if frame is not None and self.accepts(frame):
                self.net.feed(frame, time.monotonic())

    def _converse(self) -> None:
        node, n = self.node, self.node_id
        node.nmt.state = "PRE-OPERATIONAL"
        try:
            device_type = node.sdo[od.DEVICE_TYPE].raw
        except SdoCommunicationError:
            raise DriveSilent(
                f"no SDO answer from CANopen node {n} (read of 0x1000 timed out): is the drive "
                "powered and on this bus, with this node id and bitrate?"
            ) from None
        if device_type & 0xFFFF != od.DEVICE_TYPE_402:
            raise DriveFault(f"CANopen node {n} is not a CiA 402 drive (0x1000 = 0x{device_type:08X})")
        try:
            statusword = node.sdo[od.STATUSWORD].raw
            state = decode_statusword(statusword)
            if state in (PowerState.FAULT, PowerState.FAULT_REACTION_ACTIVE):
                code = node.sdo[od.ERROR_CODE].raw
                raise DriveFault(
                    f"CiA 402 drive (node {n}) is in {state} with error code 0x{code:04X} "
                    f"({_emcy_text(code)}): clear the fault at the drive; canhil does not reset "
                    "faults at start-up"
                )
            rated_mnm = node.sdo[od.RATED_TORQUE].raw
            if rated_mnm <= 0:
                raise DriveFault(f"CiA 402 drive (node {n}) reports a rated torque 0x6076 of {rated_mnm} mNm")
            self.rated_torque = rated_mnm / 1000.0
            heartbeat_ms = node.sdo[od.HEARTBEAT_TIME].raw
            self.heartbeat_period = heartbeat_ms / 1000.0 if heartbeat_ms else None
            self._map_pdos()
            node.sdo[od.TARGET_TORQUE].raw = 0
            node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"  # BaseNode402 logs, not raises, when this fails
            shown = node.sdo[od.MODES_OF_OPERATION_DISPLAY].raw
            if shown != od.MODE_CST:
                raise DriveFault(
                    f"CiA 402 drive (node {n}) did not switch to cyclic synchronous torque "
                    f"(0x6061 = {shown}, 0x6502 = 0x{node.sdo[od.SUPPORTED_DRIVE_MODES].raw:X})"
                )
            node.nmt.state = "OPERATIONAL"
            try:
                node.state = "OPERATION ENABLED"
            except RuntimeError:
                sw = node.sdo[od.STATUSWORD].raw
                raise DriveFault(
                    f"CiA 402 drive (node {n}) did not reach OPERATION ENABLED: it stays in "
                    f"{decode_statusword(sw)} (statusword 0x{sw:04X})"
                ) from None
        except SdoCommunicationError as exc:
            raise DriveSilent(f"CiA 402 drive (node {n}) stopped answering SDO during start-up: {exc}") from None
        except SdoAbortedError as exc:
            raise DriveFault(f"CiA 402 drive (node {n}) refused an SDO request during start-up: {exc}") from None

    def _map_pdos(self) -> None:
        node = self.node
        node.rpdo.read()
        node.tpdo.read()
        wanted = {
            ("rx", 1): (od.CONTROLWORD, od.TARGET_TORQUE),
            ("tx", 1): (od.STATUSWORD, od.TORQUE_ACTUAL),
            ("tx", 2): (od.POSITION_ACTUAL, od.VELOCITY_ACTUAL),
        }
        for kind, pdos in (("rx", node.rpdo), ("tx", node.tpdo)):
            for no, pdo in pdos.map.items():
                pdo.clear()
                objects = wanted.get((kind, no), ())
                for index in objects:
                    pdo.add_variable(index)
                pdo.enabled = bool(objects)
                pdo.trans_type = 1  # synchronous: every SYNC
                if pdo.cob_id is None and pdo.predefined_cob_id is not None:
                    pdo.cob_id = pdo.predefined_cob_id
        node.rpdo.save()
        node.tpdo.save()
        for no in (1, 2):
            node.tpdo[no].add_callback(self._on_tpdo)
        self._rpdo = node.rpdo[1]
        self._tpdo_cobs = {node.tpdo[1].cob_id: 1, node.tpdo[2].cob_id: 2}

    def ready(self) -> bool:
        return self._ready

    # -- per period --------------------------------------------------------------------------------
    def accepts(self, frame: Frame) -> bool:
        if frame.is_extended_id:
            return False
        fid, n = frame.arbitration_id, self.node_id
        return fid in (od.EMCY_BASE + n, od.HEARTBEAT_BASE + n, od.SDO_TX_BASE + n) or fid in getattr(
            self, "_tpdo_cobs", {}
        )

    def open_period(self, cycle: int) -> Sequence[Frame]:
        self._cycle = cycle
        self._got.clear()
        return (Frame(od.SYNC, b""),)

    def on_frame(self, frame: Frame, now: float) -> Feedback | None:
        fid = frame.arbitration_id
        if fid == od.HEARTBEAT_BASE + self.node_id:
            self._last_heartbeat = now
            if self._ready and frame.data and frame.data[0] & 0x7F != 5:
                state = canopen.nmt.NMT_STATES.get(frame.data[0] & 0x7F, f"state {frame.data[0]}")
                self._fail(f"CiA 402 drive (node {self.node_id}) left NMT OPERATIONAL: its heartbeat says {state}")
        self._got_now = now
        self.net.feed(frame, now)
        if self._problem is not None:
            problem, self._problem = self._problem, None
            raise problem
        if self._ready and self._got == {1, 2} and self._cycle is not None:
            self._got.add(0)  # reported once per period
            return self._feedback(self._cycle)
        return None

    def _on_tpdo(self, pdo: canopen.pdo.PdoMap) -> None:
        self._last_tpdo = self._got_now
        self._got.add(self._tpdo_cobs[pdo.cob_id])

    def _on_emcy(self, error: canopen.emcy.EmcyError) -> None:
        if error.code & 0xFF00 == 0:
            return  # "error reset / no error"
        self._fail(
            f"CiA 402 drive (node {self.node_id}) sent EMCY 0x{error.code:04X} ({_emcy_text(error.code)}), "
            f"error register 0x{error.register:02X}"
        )

    def _fail(self, text: str) -> None:
        self.faults.append(text)
        if self._problem is None:
            self._problem = DriveFault(text)

    def _feedback(self, cycle: int) -> Feedback:
        t1, t2 = self.node.tpdo[1], self.node.tpdo[2]
        sw = t1[od.STATUSWORD].raw
        state = decode_statusword(sw)
        if state in (PowerState.FAULT, PowerState.FAULT_REACTION_ACTIVE):
            self._fail(f"CiA 402 drive (node {self.node_id}) reports {state} (statusword 0x{sw:04X})")
        elif state != PowerState.OPERATION_ENABLED:
            self._fail(f"CiA 402 drive (node {self.node_id}) left OPERATION ENABLED: {state} (statusword 0x{sw:04X})")
        if self._problem is not None:
            problem, self._problem = self._problem, None
            raise problem
        torque_pm = t1[od.TORQUE_ACTUAL].raw
        cpu = self.counts_per_unit
        return Feedback(
            cycle=cycle,
            position=t2[od.POSITION_ACTUAL].raw / cpu,
            velocity=t2[od.VELOCITY_ACTUAL].raw / cpu,
            applied_torque=torque_pm / od.PER_MILLE * self.rated_torque,
            saturated=bool(sw & SW_INTERNAL_LIMIT),
            enabled=True,
            extra={"statusword": float(sw), "torque_actual_per_mille": float(torque_pm)},
        )

    def command(self, cycle: int, torque: float) -> Sequence[Frame]:
        if not math.isfinite(torque):
            raise ValueError(f"torque command {torque!r} at cycle {cycle}: not sent to the drive")
        if self.torque_ceiling is not None and abs(torque) > self.torque_ceiling:
            torque = math.copysign(self.torque_ceiling, torque)
            self.clamped += 1
        per_mille = round(torque / self.rated_torque * od.PER_MILLE)
        if not od.INT16[0] <= per_mille <= od.INT16[1]:
            per_mille = min(max(per_mille, od.INT16[0]), od.INT16[1])
            self.clamped += 1
        return (self._rpdo_frame(CW_ENABLE_OPERATION, per_mille),)

    def torque_step(self) -> float:
        """The wire's torque resolution (1 per mille of the rated torque), in scenario units."""
        return self.rated_torque / od.PER_MILLE

    def _rpdo_frame(self, controlword: int, per_mille: int) -> Frame:
        rpdo = self._rpdo
        rpdo[od.CONTROLWORD].raw = controlword
        rpdo[od.TARGET_TORQUE].raw = per_mille
        return Frame(rpdo.cob_id, bytes(rpdo.data))

    def stop(self) -> Sequence[Frame]:
        """Zero torque, then disable voltage: by RPDO (for the next SYNC) and by SDO (at once, no SYNC needed)."""
        frames: list[Frame] = []
        if self._ready:
            frames.append(self._rpdo_frame(CW_ENABLE_OPERATION, 0))
        frames.append(self._sdo_download(od.TARGET_TORQUE, struct.pack("<h", 0)))
        frames.append(self._sdo_download(od.CONTROLWORD, struct.pack("<H", CW_DISABLE_VOLTAGE)))
        if self._ready:
            frames.append(self._rpdo_frame(CW_DISABLE_VOLTAGE, 0))  # a later SYNC must not re-enable
        return frames

    def _sdo_download(self, index: int, data: bytes) -> Frame:
        """An expedited SDO download that is not waited for (the exit path cannot block on an answer)."""
        command = REQUEST_DOWNLOAD | EXPEDITED | SIZE_SPECIFIED | ((4 - len(data)) << 2)
        request = bytearray(8)
        SDO_STRUCT.pack_into(request, 0, command, index, 0)
        request[4 : 4 + len(data)] = data
        return Frame(od.SDO_RX_BASE + self.node_id, bytes(request))

    def check(self, now: float) -> None:
        if not self._ready:
            return
        hb = self.heartbeat_period
        if hb and self._last_heartbeat is not None and now - self._last_heartbeat > 3 * hb:
            raise DriveSilent(
                f"no heartbeat from CiA 402 drive (node {self.node_id}) for "
                f"{now - self._last_heartbeat:.3g} s (period {hb:g} s)"
            )
        if self._last_tpdo is not None and now - self._last_tpdo > self.tpdo_timeout:
            raise DriveSilent(f"no TPDO from CiA 402 drive (node {self.node_id}) for {now - self._last_tpdo:.3g} s")

    # -- plumbing ----------------------------------------------------------------------------------
    def _send(self, frame: Frame) -> None:
        if self._link is not None:
            self._link.send(frame)
        else:
            self._outbox.append(frame)

    _got_now = 0.0


def _emcy_text(code: int) -> str:
    return canopen.emcy.EmcyError(code, 0, b"", 0.0).get_desc() or "no description"


@contextlib.contextmanager
def _quiet_sdo_fallback_warnings() -> Iterator[None]:
    """BaseNode402 warns on every statusword read over SDO; at start-up that is the plan, not a problem."""
    log = logging.getLogger("canopen.profiles.p402")
    level = log.level
    log.setLevel(logging.ERROR)
    try:
        yield
    finally:
        log.setLevel(level)
