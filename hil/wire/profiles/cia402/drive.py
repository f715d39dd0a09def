"""The emulated CiA 402 servo drive in cyclic synchronous torque: canopen's LocalNode plus what it lacks.

``canopen.LocalNode`` gives the object dictionary (from ``dbc/canhil-cia402.eds``), the SDO server, the
NMT slave with its heartbeat producer and an EMCY producer. This module adds what a real drive does
on top (CiA 301 / CiA 402), which the library leaves to the application:

- the CiA 402 power state machine (:mod:`.power`) on writes of the controlword 0x6040, the statusword
  0x6041, modes of operation 0x6060 mirrored to 0x6061 (only 10 = CST is accepted);
- NMT gating: PDOs are received and sent only in OPERATIONAL; leaving OPERATIONAL while the power
  stage is on disables the voltage (abort connection option 0x6007 = 2);
- RPDO -> object dictionary; synchronous RPDOs (transmission type 0..240) are held and take effect at
  the next SYNC, asynchronous ones (254/255) at once; a short RPDO is not processed (EMCY 0x8210);
- the SYNC consumer: a SYNC opens the next period (``PlantPort.open_period``: in lockstep one period of
  physics), applies the held RPDOs, samples the encoder and sends the synchronous TPDOs (type n: every
  n-th SYNC). So the torque of an RPDO sent after SYNC k acts from SYNC k + 1 on, one period later than
  canhil's own protocol, as on a real CiA 402 drive;
- PDO remapping by SDO (0x1400..0x1BFF) is honoured: the maps are reloaded after the write; a
  write the drive could not honour (a mapping past 64 bits or of an object that does not fit, a
  reserved COB-ID) is refused with the SDO abort CiA 301 names (:mod:`.pdo_rules`);
- SDO requests that are not 8 bytes, segments without a transfer and block transfers are refused
  (counted as rejected frames) before canopen's server sees them;
- faults: the power stage's command timeout (no RPDO carrying the target torque for the watchdog time
  while OPERATION ENABLED) latches FAULT, sends EMCY 0x8250 "RPDO timeout" with error register 0x11
  and sets 0x603F; a fault reset (controlword bit 7, rising edge) clears it and sends the EMCY
  "error reset" (code 0). Chosen over a heartbeat consumer (0x1016) because every master streams
  RPDOs in CST while few produce a heartbeat (canopen's Network does not), and it is the same
  command timeout as the rig's own drive.

The run ends (``done``) when the master puts the node into NMT STOPPED, which the rig's master does last
in its stop sequence (after zero torque and disable voltage); a drive only stops its PDOs there.

Units: position 0x6064 in increments (encoder counts), velocity 0x606C in increments/s, torque
0x6071/0x6077 in per mille of the rated torque 0x6076 (mNm; mN for a linear axis).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from pathlib import Path

import canopen
from canopen.sdo import SdoAbortedError
from canopen.sdo.constants import (
    ABORT_INVALID_COMMAND_SPECIFIER,
    REQUEST_BLOCK_DOWNLOAD,
    REQUEST_BLOCK_UPLOAD,
    REQUEST_SEGMENT_DOWNLOAD,
    REQUEST_SEGMENT_UPLOAD,
)

from hil.wire.profile import Clocking, DriveSample, DriveSide, Filters, Frame, PlantPort
from hil.wire.profiles.cia402 import objects as od
from hil.wire.profiles.cia402.network import FrameNetwork
from hil.wire.profiles.cia402.pdo_rules import check_pdo_write
from hil.wire.profiles.cia402.power import CW_HALT, PowerState, PowerStateMachine

_ABORT_VALUE_RANGE = 0x06090030  # SDO abort: value range of parameter exceeded
_OPERATIONAL = "OPERATIONAL"


class Cia402Drive(DriveSide):
    """One emulated CiA 402 drive (node ``node``) on the frames of one bus."""

    clocking = Clocking.SYNC_PDO

    def __init__(
        self, node: int = 1, rated_torque: float = 1.0, heartbeat_ms: int | None = None, eds: str | Path = od.EDS_PATH
    ) -> None:
        if not 1 <= node <= 127:
            raise ValueError(f"cia402.node: a CANopen node id is 1..127, got {node!r}")
        rated_mnm = round(rated_torque * 1000)
        if not 1 <= rated_mnm <= 0xFFFFFFFF:
            raise ValueError(f"cia402.rated_torque: must be at least 0.001 (1 mNm), got {rated_torque!r}")
        self.node_id = node
        self.rated_torque = rated_mnm / 1000.0  # what 0x6076 can hold
        self._outbox: list[Frame] = []
        self.net = FrameNetwork(self._outbox.append)
        self.node = canopen.LocalNode(node, str(eds))
        self.net.add_node(self.node)
        self.node.add_write_callback(self._on_write)
        self.power = PowerStateMachine()
        self._heartbeat_ms = heartbeat_ms
        self._plant: PlantPort | None = None
        self._now = 0.0
        self._rx_time: float | None = None  # reception time of the RPDO being applied (feeds the command timeout)
        self._held: dict[int, tuple[bytes, float]] = {}  # synchronous RPDO cob-id -> (data, received at)
        self._rpdo_by_cob: dict[int, canopen.pdo.PdoMap] = {}
        self._tpdo_last: dict[int, bytes] = {}
        self._reload = False
        self.syncs = 0
        self.target = 0  # 0x6071 [per mille], as last written
        self.mode = 0
        self.fault: str | None = None
        self.emcy_sent: list[int] = []
        self._boot(application=True)

    # -- DriveSide ---------------------------------------------------------------------------------
    def can_filters(self) -> Filters:
        return None  # every frame: a master may move the RPDO COB-IDs (0x1400..0x1403 sub 1) at run time

    def accepts(self, frame: Frame) -> bool:
        if frame.is_extended_id:
            return False
        fid = frame.arbitration_id
        return fid in (od.NMT, od.SYNC, od.SDO_RX_BASE + self.node_id) or fid in self._rpdo_by_cob

    def on_frame(self, frame: Frame, plant: PlantPort, now: float) -> Sequence[Frame]:
        self._plant, self._now = plant, now
        fid = frame.arbitration_id
        if frame.is_remote_frame:
            pass  # no RTR-triggered PDOs on this drive
        elif fid == od.SYNC:
            self._on_sync(frame, plant)
        elif fid == od.NMT:
            self._on_nmt(frame)
        elif fid in self._rpdo_by_cob:
            self._on_rpdo(self._rpdo_by_cob[fid], frame, plant.time)
        else:
            self._sdo_request(frame, now)  # SDO server
        if self._reload:
            self._load_pdo_maps()
        return self._drain()

    def waiting_for(self) -> str:
        return f"no SYNC from a CANopen master (node {self.node_id} is NMT {self.nmt_state}, {self.power.state})"

    def cyclic(self, plant: PlantPort, now: float) -> Sequence[Frame]:
        self._plant, self._now = plant, now
        self._check_stage()
        return self._drain() + self.net.due(now)

    def next_due(self, now: float) -> float | None:
        due = self.net.next_due()
        return None if due is None else max(due, now)

    def shutdown(self, plant: PlantPort, now: float) -> Sequence[Frame]:
        plant.stage.disable()
        return self._drain()

    # -- NMT ---------------------------------------------------------------------------------------
    @property
    def nmt_state(self) -> str:
        return self.node.nmt.state

    def _boot(self, application: bool) -> None:
        """Power-on / NMT reset: object dictionary to its defaults, boot-up message, PRE-OPERATIONAL."""
        store = self.node.data_store
        for index in list(store):
            if application or index < 0x2000:
                del store[index]
        if self._heartbeat_ms is not None:
            self._store(od.HEARTBEAT_TIME, self._heartbeat_ms)
        self._store(od.RATED_TORQUE, round(self.rated_torque * 1000))
        if application:
            self.power.boot()
            self.target = self.mode = 0
            self.fault = None
            if self._plant is not None:
                self._plant.stage.disable()
                self._plant.stage.clear_fault()
        self._held.clear()
        self._load_pdo_maps()
        self._publish_state()
        self.node.nmt.send_command(0x81 if application else 0x82)  # state 0: sends the boot-up frame
        self.node.nmt.send_command(0x80)  # -> PRE-OPERATIONAL; starts the heartbeat (0x1017)

    def _on_nmt(self, frame: Frame) -> None:
        if len(frame.data) != 2:
            self._reject(f"NMT frame with {len(frame.data)} data bytes (expected 2): ignored")
            return
        cmd, target = frame.data[0], frame.data[1]
        if target not in (0, self.node_id):
            return
        was = self.nmt_state
        if cmd in (0x81, 0x82):
            self._boot(application=cmd == 0x81)
            return
        self.net.feed(frame, self._now)
        if self.nmt_state == "STOPPED":
            self.done = True
            self.exit_reason = "the master put the drive into NMT STOPPED"
            if self._plant is not None:
                self._plant.stage.disable()
        if was == _OPERATIONAL and self.nmt_state != _OPERATIONAL:
            self._held.clear()
            if self.power.state in (
                PowerState.OPERATION_ENABLED,
                PowerState.QUICK_STOP_ACTIVE,
                PowerState.SWITCHED_ON,
                PowerState.READY_TO_SWITCH_ON,
            ):
                self._set_power(PowerState.SWITCH_ON_DISABLED)  # 0x6007 = 2: disable voltage

    # -- PDOs --------------------------------------------------------------------------------------
    def _load_pdo_maps(self) -> None:
        self._reload = False
        self.node.rpdo.read()
        self.node.tpdo.read()
        self._rpdo_by_cob = {m.cob_id: m for m in self.node.rpdo.values() if m.enabled}
        self._tpdo_last.clear()

    def _on_rpdo(self, pdo: canopen.pdo.PdoMap, frame: Frame, now: float) -> None:
        if self.nmt_state != _OPERATIONAL:
            return  # CiA 301: no PDOs outside OPERATIONAL
        need = (pdo.length + 7) // 8
        if len(frame.data) < need:
            self._emcy(od.EMCY_PDO_LENGTH, od.ERR_REG_GENERIC | od.ERR_REG_COMMUNICATION)
            self._reject(
                f"RPDO 0x{frame.arbitration_id:03X} with {len(frame.data)} bytes, its mapping needs "
                f"{need}: not processed"
            )
            return
        if len(frame.data) > need:
            self._emcy(od.EMCY_PDO_LENGTH_EXCEEDED, od.ERR_REG_GENERIC | od.ERR_REG_COMMUNICATION)
        data = bytes(frame.data[:need])
        if pdo.trans_type is not None and pdo.trans_type <= 240:
            self._held[frame.arbitration_id] = (data, now)  # takes effect at the next SYNC
        else:
            self._apply_rpdo(pdo, data, now)

    def _apply_rpdo(self, pdo: canopen.pdo.PdoMap, data: bytes, received: float) -> None:
        pdo.data = bytearray(data)
        self._rx_time = received
        try:
            for var in pdo.map:
                if not var.length:
                    continue
                try:
                    self.node.set_data(var.index, var.subindex, var.get_data())
                except SdoAbortedError as exc:
                    self._reject(f"RPDO 0x{pdo.cob_id:03X}: 0x{var.index:04X}:{var.subindex:02X} refused ({exc})")
        finally:
            self._rx_time = None

    def _on_sync(self, frame: Frame, plant: PlantPort) -> None:
        if len(frame.data) > 1:
            self._emcy(od.EMCY_SYNC_LENGTH, od.ERR_REG_GENERIC | od.ERR_REG_COMMUNICATION)
            self._reject(f"SYNC with {len(frame.data)} data bytes (expected 0 or 1): ignored")
            return
        # a CANopen SYNC carries no period number: lockstep opens the next one, realtime counts SYNCs
        expected = plant.expected_period()
        cycle = self.syncs if expected is None else expected
        plant.open_period(cycle)  # lockstep: physics up to the start of this period; realtime: nothing
        self.syncs += 1
        self._check_stage()
        if self.nmt_state == _OPERATIONAL:
            held, self._held = self._held, {}
            for cob, (data, received) in held.items():
                pdo = self._rpdo_by_cob.get(cob)
                if pdo is not None:
                    self._apply_rpdo(pdo, data, received)
        self._publish_sample(plant.sample(cycle), plant)
        if self.nmt_state == _OPERATIONAL:
            self._send_tpdos(self.syncs)

    def _send_tpdos(self, sync_count: int) -> None:
        for no, pdo in self.node.tpdo.items():
            if not pdo.enabled or pdo.trans_type is None or 241 <= pdo.trans_type <= 251:
                continue
            for var in pdo.map:
                if var.length:
                    var.set_data(self.node.get_data(var.index, var.subindex))
            data = bytes(pdo.data)
            kind = pdo.trans_type
            if 1 <= kind <= 240:
                due = sync_count % kind == 0
            else:  # 0 (acyclic synchronous), 252/253 (RTR only: never), 254/255 (on change)
                due = kind in (0, 254, 255) and self._tpdo_last.get(no) != data
            if due:
                self._tpdo_last[no] = data
                pdo.transmit()

    # -- the object dictionary and the power stage -------------------------------------------------
    def _on_write(self, index: int, subindex: int, od: canopen.objectdictionary.ODVariable, data: bytes) -> None:
        """Every write (SDO or RPDO) runs this before the value is stored."""
        if index == 0x6040:
            self._on_controlword(int.from_bytes(data[:2], "little"))
        elif index == 0x6060:
            mode = struct.unpack("<b", bytes(data[:1]))[0]
            if mode not in (0, 10):
                raise SdoAbortedError(_ABORT_VALUE_RANGE)  # CST is the only mode this drive has
            self.mode = mode
            self._store(0x6061, mode)
        elif index == 0x6071:
            self.target = struct.unpack("<h", bytes(data[:2]))[0]
            self._command_torque(self._stamp())
        elif 0x1400 <= index < 0x1C00:
            # refused before the store if the drive could not honour it (CiA 301): the maps stay valid
            check_pdo_write(self.node.object_dictionary, self._stored, index, subindex, int.from_bytes(data, "little"))
            self._reload = True  # after the store: the maps are read back from the dictionary

    def _on_controlword(self, cw: int) -> None:
        before = self.power.state
        after = self.power.command(cw)
        if before == PowerState.FAULT and after != PowerState.FAULT:
            self._clear_fault()
        self._enter(before, after)
        if after == PowerState.OPERATION_ENABLED:
            self._command_torque(self._stamp())

    def _stamp(self) -> float:
        """Plant time of the command being applied: an RPDO's reception, else now (SDO)."""
        if self._rx_time is not None:
            return self._rx_time
        return self._plant.time if self._plant is not None else 0.0

    def _set_power(self, state: PowerState) -> None:
        before = self.power.state
        self.power.state = state
        self._enter(before, state)

    def _enter(self, before: PowerState, after: PowerState) -> None:
        stage = self._plant.stage if self._plant is not None else None
        if stage is not None:
            if after == PowerState.OPERATION_ENABLED and before != after:
                stage.enable()
            elif after != PowerState.OPERATION_ENABLED and before == PowerState.OPERATION_ENABLED:
                stage.disable()
        self._publish_state()

    def _command_torque(self, now: float) -> None:
        if self.power.state != PowerState.OPERATION_ENABLED or self._plant is None:
            return
        halted = self.power.controlword & CW_HALT
        torque = 0.0 if halted or self.mode != od.MODE_CST else self.target / od.PER_MILLE * self.rated_torque
        self._plant.stage.set_torque(torque, now)

    def _check_stage(self) -> None:
        """A fault the power stage latched (its command timeout) becomes the drive's FAULT and an EMCY."""
        if self._plant is None or self.power.state == PowerState.FAULT:
            return
        fault = self._plant.stage.fault
        if fault is not None:
            self._trip(fault)

    def _trip(self, fault: str) -> None:
        self.fault = fault
        before = self.power.state
        self.power.fault()
        if self._plant is not None and self._plant.stage.fault is None:
            self._plant.stage.trip(fault)
        if self._plant is not None and before == PowerState.OPERATION_ENABLED:
            self._plant.stage.disable()
        code, register = od.FAULT_EMCY.get(fault, (od.EMCY_GENERIC, od.ERR_REG_GENERIC))
        self._store(od.ERROR_CODE, code)
        self._store(od.ERROR_REGISTER, register)
        self._emcy(code, register)
        self._publish_state()

    def _clear_fault(self) -> None:
        if self._plant is not None:
            self._plant.stage.clear_fault()
        self.fault = None
        self._store(od.ERROR_CODE, 0)
        self._store(od.ERROR_REGISTER, 0)
        self.node.emcy.reset()
        self.emcy_sent.append(od.EMCY_RESET)

    def _emcy(self, code: int, register: int) -> None:
        self.node.emcy.send(code, register)
        self.emcy_sent.append(code)

    def _publish_state(self, saturated: bool = False) -> None:
        self._store(od.STATUSWORD, self.power.statusword(saturated=saturated, cyclic_mode=self.mode == od.MODE_CST))

    def _publish_sample(self, s: DriveSample, plant: PlantPort) -> None:
        position, velocity = _wrap_int32(s.position_counts), _clamp(s.velocity_counts, *od.INT32)
        if (position, velocity) != (s.position_counts, s.velocity_counts):
            plant.reported(s.cycle, position, velocity)
        self._store(od.POSITION_ACTUAL, position)
        self._store(od.VELOCITY_ACTUAL, velocity)
        per_mille = round(s.applied_torque / self.rated_torque * od.PER_MILLE) if math.isfinite(s.applied_torque) else 0
        self._store(od.TORQUE_ACTUAL, _clamp(per_mille, *od.INT16))
        self._publish_state(saturated=s.saturated)

    def _store(self, index: int, value: int, subindex: int = 0) -> None:
        """Set an object as the drive itself does (no write callbacks, read-only objects too)."""
        var = self.node.object_dictionary[index]
        if not isinstance(var, canopen.objectdictionary.ODVariable):
            var = var[subindex]
        self.node.data_store.setdefault(index, {})[subindex] = var.encode_raw(value)

    def _stored(self, index: int, subindex: int) -> int:
        """An unsigned object's current value (what a PDO parameter holds now)."""
        return int.from_bytes(self.node.get_data(index, subindex), "little")

    def _sdo_request(self, frame: Frame, now: float) -> None:
        """An SDO request to our server. CiA 301 SDO frames carry 8 bytes; canopen's server reads the
        command byte before its own error handling (an empty frame raised), and answers a segment
        without a transfer under way or a block transfer (it has none) with an exception it logs
        whole: those are refused here, with the abort a device sends, and counted."""
        data = frame.data
        if len(data) != 8:
            self._reject(f"SDO request of {len(data)} bytes (CiA 301: 8): ignored")
            return
        ccs = data[0] & 0xE0
        server = self.node.sdo
        idle = getattr(server, "_buffer", None) is None
        if ccs in (REQUEST_BLOCK_UPLOAD, REQUEST_BLOCK_DOWNLOAD) or (
            idle and ccs in (REQUEST_SEGMENT_UPLOAD, REQUEST_SEGMENT_DOWNLOAD)
        ):
            server.abort(ABORT_INVALID_COMMAND_SPECIFIER)
            self._reject(
                f"SDO command 0x{data[0]:02X}: no such transfer here (abort 0x{ABORT_INVALID_COMMAND_SPECIFIER:08X})"
            )
            return
        self.net.feed(frame, now)

    def _reject(self, reason: str) -> None:
        if self._plant is not None:
            self._plant.reject(reason)

    def _drain(self) -> list[Frame]:
        out, self._outbox[:] = list(self._outbox), []
        return out


def _clamp(value: int, lo: int, hi: int) -> int:
    return min(max(int(value), lo), hi)


def _wrap_int32(value: int) -> int:
    return (int(value) + 0x80000000) % 0x100000000 - 0x80000000
