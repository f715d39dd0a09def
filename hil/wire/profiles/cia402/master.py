"""The controller's side of a CiA 402 drive in cyclic synchronous torque, on ``canopen.BaseNode402``.

Start-up is a conversation (SDO requests that block for their answers), which the library runs itself
on a thread that :meth:`Cia402Master.startup` starts. Its frames leave through ``cyclic`` and the
answers come back through ``on_frame``, in a handshake (``cyclic`` waits until the conversation has sent
its next request, waits for an answer or is done), so the loop is the same offline and on a bus and the
start-up never depends on how threads are scheduled. All of it through canopen's own calls:

1. wait for the drive's heartbeat or boot-up (up to ``heartbeat_wait``; a drive without heartbeat is
   then probed by SDO alone), NMT PRE-OPERATIONAL; SDO 0x1000 must say "CiA 402" (no answer:
   :class:`DriveSilent`);
2. refuse a drive in FAULT (0x6041), reporting 0x603F (:class:`DriveFault`);
3. read the rated torque 0x6076 (the unit of 0x6071/0x6077) and the heartbeat period 0x1017;
4. PDO mapping by SDO (``pdo.save()``): RPDO1 = controlword + target torque, TPDO1 = statusword +
   torque actual, TPDO2 = position + velocity actual, all synchronous (transmission type 1) on the
   pre-defined COB-IDs, the other PDOs off;
5. target torque 0 by SDO, ``op_mode = 'CYCLIC SYNCHRONOUS TORQUE'`` (checked by 0x6061);
6. NMT OPERATIONAL; ``state = 'OPERATION ENABLED'`` (the library's walk of the state machine, over SDO
   because no SYNC runs yet, so the walk is the same in every mode and never depends on a timer).

After that every period is frames only: ``open_period`` is the SYNC, ``on_frame`` decodes the two TPDOs
through canopen's PDO maps into :class:`Feedback` (position = increments / counts per unit, torque =
per mille x rated torque), ``command`` fills RPDO1 through the same maps. Safety: a torque ceiling of
the controller's own (``torque_ceiling``, besides the INT16 range of 0x6071), an EMCY, a FAULT in the
statusword, a drive that leaves OPERATION ENABLED or NMT OPERATIONAL -> :class:`DriveFault`; heartbeat
or TPDOs overdue -> :class:`DriveSilent`; ``stop`` (every exit path) = target torque 0, then disable
voltage, then NMT STOPPED.
"""

from __future__ import annotations

import contextlib
import logging
import math
import struct
import threading
from collections.abc import Iterator, Sequence
from pathlib import Path

import canopen
from canopen.profiles.p402 import BaseNode402
from canopen.sdo import SdoAbortedError, SdoCommunicationError
from canopen.sdo.constants import EXPEDITED, REQUEST_DOWNLOAD, SDO_STRUCT, SIZE_SPECIFIED

from hil.wire.frames import DriveState
from hil.wire.profile import Clocking, DriveFault, DriveSilent, Feedback, Filters, Frame, MasterSide
from hil.wire.profiles.cia402 import objects as od
from hil.wire.profiles.cia402.network import FrameNetwork
from hil.wire.profiles.cia402.power import SW_INTERNAL_LIMIT, PowerState, decode_statusword

CW_ENABLE_OPERATION = 0x000F
CW_DISABLE_VOLTAGE = 0x0000
NMT_STOP = 0x02


class Cia402Master(MasterSide):
    """BaseNode402 driving one CiA 402 drive (node ``node``) in CST."""

    clocking = Clocking.SYNC_PDO

    def __init__(
        self,
        node: int = 1,
        counts_per_unit: float = 1e5,
        rated_torque: float = 1.0,
        torque_ceiling: float | None = None,
        eds: str | Path = od.EDS_PATH,
        tpdo_timeout: float = 0.5,
        sdo_timeout: float = 0.5,
        heartbeat_wait: float = 10.0,
    ) -> None:
        if not 1 <= node <= 127:
            raise ValueError(f"cia402.node: a CANopen node id is 1..127, got {node!r}")
        if not counts_per_unit > 0:
            raise ValueError(f"cia402.counts_per_unit: must be > 0, got {counts_per_unit!r}")
        if not (rated_torque > 0 and math.isfinite(rated_torque)):
            raise ValueError(f"cia402.rated_torque: must be a finite number > 0, got {rated_torque!r}")
        if torque_ceiling is not None and not (torque_ceiling > 0 and math.isfinite(torque_ceiling)):
            raise ValueError(f"cia402.torque_ceiling: must be a finite number > 0, got {torque_ceiling!r}")
        self.node_id = node
        self.counts_per_unit = counts_per_unit
        self.torque_ceiling = torque_ceiling
        self._set_rated_torque(rated_torque)  # expected; the drive's 0x6076 replaces it at start-up
        self.tpdo_timeout = tpdo_timeout
        self.heartbeat_wait = heartbeat_wait
        self.stale_frames = 0
        self.clamped = 0
        self.faults: list[str] = []
        self.heartbeat_period: float | None = None
        self._lock = threading.Condition()
        self._outbox: list[Frame] = []
        self.net = FrameNetwork(self._send)
        self.node = BaseNode402(node, str(eds))
        self.node.sdo.RESPONSE_TIMEOUT = sdo_timeout
        self.net.add_node(self.node)
        self.node.emcy.add_callback(self._on_emcy)
        self._thread: threading.Thread | None = None
        self._thread_done = False
        self._startup_error: BaseException | None = None
        self._heartbeats = 0  # heartbeats (and boot-ups) heard
        self._waiting: str | None = None  # what the start-up thread waits for ("sdo", "heartbeat"): the loop's turn
        self._step = "not begun"
        self._ready = False
        self._cycle: int | None = None
        self._got: set[int] = set()
        self._problem: DriveFault | None = None
        self._last_heartbeat: float | None = None
        self._last_tpdo: float | None = None
        self._now = 0.0
        # the mapping start-up writes is the EDS's default one: known before start-up, for describe()
        # (hil monitor, which never talks to the drive) and for the TPDOs the loop may see early
        self.node.tpdo.read(from_od=True)
        self._tpdo_cobs: dict[int, int] = {self.node.tpdo[n].cob_id: n for n in (1, 2)}

    def _set_rated_torque(self, rated_torque: float) -> None:
        """The unit of 0x6071/0x6077, and with it what the wire carries (INT16 per mille of it), within the
        controller's own ceiling if one is set: the ``torque_range`` the controller clamps to."""
        self.rated_torque = rated_torque
        lo = od.INT16[0] / od.PER_MILLE * rated_torque
        hi = od.INT16[1] / od.PER_MILLE * rated_torque
        if self.torque_ceiling is not None:
            lo, hi = max(lo, -self.torque_ceiling), min(hi, self.torque_ceiling)
        self.torque_range = (lo, hi)

    def can_filters(self) -> Filters:
        n = self.node_id
        ids = [od.EMCY_BASE + n, od.HEARTBEAT_BASE + n, od.SDO_TX_BASE + n, *(base + n for base in od.TPDO_BASE)]
        return [{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids]

    def accepts(self, frame: Frame) -> bool:
        if frame.is_extended_id:
            return False
        fid, n = frame.arbitration_id, self.node_id
        return fid in (od.EMCY_BASE + n, od.HEARTBEAT_BASE + n, od.SDO_TX_BASE + n) or fid in self._tpdo_cobs

    # -- start-up ----------------------------------------------------------------------------------
    def startup(self, now: float) -> Sequence[Frame]:
        self._now = now
        self._thread = threading.Thread(target=self._run_startup, name=f"cia402-startup-{self.node_id}", daemon=True)
        self._thread.start()
        return self.cyclic(now)

    def ready(self, now: float) -> bool:
        if self._startup_error is not None:
            error, self._startup_error = self._startup_error, None
            raise error
        if self._thread_done:
            self._ready = True
        return self._ready

    def waiting_for(self) -> str:
        return f"no answer from the CiA 402 drive (node {self.node_id}) at start-up step {self._step!r}"

    def cyclic(self, now: float) -> Sequence[Frame]:
        """During start-up: the conversation's frames, once it has sent its next request, waits for an
        answer or is done (the handshake); afterwards nothing (the master sends no heartbeat)."""
        self._now = now
        with self._lock:
            if self._thread is not None and not self._thread_done:
                self._lock.wait_for(lambda: self._outbox or self._waiting or self._thread_done, timeout=1.0)
            out, self._outbox = self._outbox, []
        return out

    def _send(self, frame: Frame) -> None:
        """canopen's Network sends here (the start-up thread)."""
        with self._lock:
            self._outbox.append(frame)
            if frame.arbitration_id == od.SDO_RX_BASE + self.node_id and frame.data[:1] != b"\x80":
                self._waiting = "sdo"  # every SDO request but an abort is answered
            self._lock.notify_all()

    def _run_startup(self) -> None:
        try:
            with _quiet_sdo_fallback_warnings():
                self._converse()
        except BaseException as exc:  # handed to the loop by ready()
            self._startup_error = exc
        finally:
            with self._lock:
                self._thread_done = True
                self._lock.notify_all()

    def _converse(self) -> None:
        node, n = self.node, self.node_id
        self._step = f"the drive's heartbeat or boot-up (frame 0x{od.HEARTBEAT_BASE + n:03X})"
        heard = self._wait_for_heartbeat(self.heartbeat_wait)
        self._step = "NMT PRE-OPERATIONAL, SDO read of the device type 0x1000"
        node.nmt.state = "PRE-OPERATIONAL"
        try:
            device_type = node.sdo[od.DEVICE_TYPE].raw
        except SdoCommunicationError:
            raise DriveSilent(
                f"no SDO answer from CANopen node {n} (read of 0x1000 timed out"
                f"{'' if heard else f', and no heartbeat within {self.heartbeat_wait:g} s'}): is the drive "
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
            self._set_rated_torque(rated_mnm / 1000.0)
            heartbeat_ms = node.sdo[od.HEARTBEAT_TIME].raw
            self.heartbeat_period = heartbeat_ms / 1000.0 if heartbeat_ms else None
            self._step = "PDO mapping by SDO"
            self._map_pdos()
            node.sdo[od.TARGET_TORQUE].raw = 0
            node.op_mode = "CYCLIC SYNCHRONOUS TORQUE"  # BaseNode402 logs, not raises, when this fails
            shown = node.sdo[od.MODES_OF_OPERATION_DISPLAY].raw
            if shown != od.MODE_CST:
                raise DriveFault(
                    f"CiA 402 drive (node {n}) did not switch to cyclic synchronous torque "
                    f"(0x6061 = {shown}, 0x6502 = 0x{node.sdo[od.SUPPORTED_DRIVE_MODES].raw:X})"
                )
            self._step = "NMT OPERATIONAL, enabling"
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

    def _wait_for_heartbeat(self, timeout: float) -> bool:
        """A real master talks to a drive once it has booted: wait for its heartbeat (sends nothing).
        Counted under the handshake's lock, so a heartbeat that comes before the wait starts is not missed."""
        with self._lock:
            before = self._heartbeats
            self._waiting = "heartbeat"
            self._lock.notify_all()
            heard = self._lock.wait_for(lambda: self._heartbeats != before, timeout)
            self._waiting = None
        return heard  # False: no heartbeat configured (0x1017 = 0)? SDO decides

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
            for no, pdo in pdos.items():
                pdo.clear()
                objects = wanted.get((kind, no), ())
                for index in objects:
                    pdo.add_variable(index)
                pdo.enabled = bool(objects)
                pdo.trans_type = 1  # synchronous: every SYNC
                if pdo.predefined_cob_id is not None:
                    pdo.cob_id = pdo.predefined_cob_id  # the pre-defined connection set (can_filters lists it)
        node.rpdo.save()
        node.tpdo.save()
        for no in (1, 2):
            node.tpdo[no].add_callback(self._on_tpdo)
        self._rpdo = node.rpdo[1]
        self._tpdo_cobs = {node.tpdo[1].cob_id: 1, node.tpdo[2].cob_id: 2}

    # -- per period --------------------------------------------------------------------------------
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
        self._now = now
        # the handshake: once the answer the start-up thread waits for is in, it is the thread's turn
        # (cyclic waits for it). An SDO answer is marked before it is fed (the thread may send its next
        # request as soon as it has it), a heartbeat after (the thread counts heartbeats).
        if fid == od.SDO_TX_BASE + self.node_id:
            with self._lock:
                if self._waiting == "sdo":
                    self._waiting = None
        self.net.feed(frame, now)
        if fid == od.HEARTBEAT_BASE + self.node_id:
            with self._lock:
                self._heartbeats += 1
                if self._waiting == "heartbeat":
                    self._waiting = None
                self._lock.notify_all()
        if self._problem is not None:
            problem, self._problem = self._problem, None
            raise problem
        if self._ready and self._got == {1, 2} and self._cycle is not None:
            self._got.add(0)  # reported once per period
            return self._feedback(self._cycle)
        return None

    def _on_tpdo(self, pdo: canopen.pdo.PdoMap) -> None:
        self._last_tpdo = self._now
        if 0 in self._got:
            self.stale_frames += 1  # a second answer to a period already reported
        number = self._tpdo_cobs.get(pdo.cob_id) if pdo.cob_id is not None else None
        if number is not None:
            self._got.add(number)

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
        try:  # what the TPDOs carry, as mapped at start-up: anything else is a frame that does not decode
            sw, torque_pm = t1[od.STATUSWORD].raw, t1[od.TORQUE_ACTUAL].raw
            position, velocity = t2[od.POSITION_ACTUAL].raw, t2[od.VELOCITY_ACTUAL].raw
        except (KeyError, ValueError, struct.error, canopen.objectdictionary.ObjectDictionaryError) as exc:
            raise ValueError(
                f"CiA 402 drive (node {self.node_id}): TPDO1 {bytes(t1.data).hex()} / TPDO2 {bytes(t2.data).hex()} "
                f"do not decode as mapped ({type(exc).__name__}: {exc})"
            ) from None
        state = decode_statusword(sw)
        if state in (PowerState.FAULT, PowerState.FAULT_REACTION_ACTIVE):
            self._fail(f"CiA 402 drive (node {self.node_id}) reports {state} (statusword 0x{sw:04X})")
        elif state != PowerState.OPERATION_ENABLED:
            self._fail(f"CiA 402 drive (node {self.node_id}) left OPERATION ENABLED: {state} (statusword 0x{sw:04X})")
        if self._problem is not None:
            problem, self._problem = self._problem, None
            raise problem
        cpu = self.counts_per_unit
        return Feedback(
            cycle=cycle,
            position=position / cpu,
            velocity=velocity / cpu,
            applied_torque=torque_pm / od.PER_MILLE * self.rated_torque,
            saturated=bool(sw & SW_INTERNAL_LIMIT),
            state=DriveState.ENABLED,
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

    def stop(self, cycle: int = 0) -> Sequence[Frame]:
        """Zero torque, then disable voltage, by RPDO (for a next SYNC) and by SDO (at once, no SYNC
        needed); last NMT STOPPED (no PDOs any more; the emulated drive ends its run there)."""
        frames: list[Frame] = []
        if self._ready:
            frames.append(self._rpdo_frame(CW_ENABLE_OPERATION, 0))
        frames.append(self._sdo_download(od.TARGET_TORQUE, struct.pack("<h", 0)))
        frames.append(self._sdo_download(od.CONTROLWORD, struct.pack("<H", CW_DISABLE_VOLTAGE)))
        if self._ready:
            frames.append(self._rpdo_frame(CW_DISABLE_VOLTAGE, 0))  # a later SYNC must not re-enable
        frames.append(Frame(od.NMT, bytes([NMT_STOP, self.node_id])))
        return frames

    def _sdo_download(self, index: int, data: bytes) -> Frame:
        """An expedited SDO download that is not waited for (the exit path cannot block on an answer)."""
        command = REQUEST_DOWNLOAD | EXPEDITED | SIZE_SPECIFIED | ((4 - len(data)) << 2)
        request = bytearray(8)
        SDO_STRUCT.pack_into(request, 0, command, index, 0)
        request[4 : 4 + len(data)] = data
        return Frame(od.SDO_RX_BASE + self.node_id, bytes(request))

    def describe(self, frame: Frame) -> tuple[str, dict[str, float | str]]:
        """A frame from the drive as ``hil monitor`` shows it: name and values, decoded with the PDO
        mapping start-up writes (the EDS's) and the expected rated torque. No side effects."""
        fid, n, data = frame.arbitration_id, self.node_id, bytes(frame.data)
        if fid == od.HEARTBEAT_BASE + n and data:
            state = data[0] & 0x7F
            return "heartbeat", {"nmt": "BOOT-UP" if state == 0 else canopen.nmt.NMT_STATES.get(state, str(state))}
        if fid == od.EMCY_BASE + n and len(data) == 8:
            code, register = struct.unpack_from("<HB", data)
            text = (
                "none" if code & 0xFF00 == 0 else f"0x{code:04X} {_emcy_text(code)} (error register 0x{register:02X})"
            )
            return "EMCY", {"errors": text, "emcy_code": float(code)}
        if fid == od.SDO_TX_BASE + n and len(data) == 8:
            index, sub = struct.unpack_from("<HB", data, 1)
            what = "abort" if data[0] == 0x80 else "response"
            return "SDO " + what, {"object": f"0x{index:04X}:{sub:02X}", "raw": data[4:].hex()}
        number = self._tpdo_cobs.get(fid)
        if number is None:
            return f"0x{fid:03X}", {"raw": data.hex()}
        values, offset = {}, 0
        for var in self.node.tpdo[number].map:
            size = var.length // 8
            if size and offset + size <= len(data):
                values[var.index] = var.od.decode_raw(data[offset : offset + size])
            offset += size
        out: dict[str, float | str] = {}
        if od.STATUSWORD in values:
            sw = values[od.STATUSWORD]
            out["state"] = str(decode_statusword(sw) or f"statusword 0x{sw:04X}")
            out["statusword"] = float(sw)
        if od.TORQUE_ACTUAL in values:
            out["torque"] = values[od.TORQUE_ACTUAL] / od.PER_MILLE * self.rated_torque
            out["torque_actual_per_mille"] = float(values[od.TORQUE_ACTUAL])
        if od.POSITION_ACTUAL in values:
            out["position"] = values[od.POSITION_ACTUAL] / self.counts_per_unit
            out["position_increments"] = float(values[od.POSITION_ACTUAL])
        if od.VELOCITY_ACTUAL in values:
            out["velocity"] = values[od.VELOCITY_ACTUAL] / self.counts_per_unit
            out["velocity_increments"] = float(values[od.VELOCITY_ACTUAL])
        return f"TPDO{number}", out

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
