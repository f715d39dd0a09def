"""Object-dictionary indices, EMCY codes and units of the canhil CiA 402 drive (CiA 301 / CiA 402)."""

from __future__ import annotations

from pathlib import Path

EDS_PATH = Path(__file__).resolve().parents[4] / "dbc" / "canhil-cia402.eds"

NMT = 0x000
SYNC = 0x080
EMCY_BASE = 0x080
TPDO_BASE = (0x180, 0x280, 0x380, 0x480)
RPDO_BASE = (0x200, 0x300, 0x400, 0x500)
SDO_TX_BASE = 0x580  # server -> client
SDO_RX_BASE = 0x600  # client -> server
HEARTBEAT_BASE = 0x700

DEVICE_TYPE = 0x1000
ERROR_REGISTER = 0x1001
HEARTBEAT_TIME = 0x1017
ERROR_CODE = 0x603F
CONTROLWORD = 0x6040
STATUSWORD = 0x6041
MODES_OF_OPERATION = 0x6060
MODES_OF_OPERATION_DISPLAY = 0x6061
POSITION_ACTUAL = 0x6064
VELOCITY_ACTUAL = 0x606C
TARGET_TORQUE = 0x6071
RATED_TORQUE = 0x6076  # mNm (mN on a linear axis)
TORQUE_ACTUAL = 0x6077
SUPPORTED_DRIVE_MODES = 0x6502

PDO_PARAMETERS = range(0x1400, 0x1C00)  # RPDO/TPDO communication and mapping records

MODE_CST = 10
SUPPORTS_CST = 1 << 9  # 0x6502 bit of cyclic synchronous torque
DEVICE_TYPE_402 = 0x0192  # low word of 0x1000: the device profile number

PER_MILLE = 1000.0
INT16 = (-0x8000, 0x7FFF)
INT32 = (-0x80000000, 0x7FFFFFFF)

# EMCY error codes (CiA 301 table "emergency error codes") and error register bits (0x1001)
EMCY_RESET = 0x0000
EMCY_GENERIC = 0x1000
EMCY_PDO_LENGTH = 0x8210  # PDO not processed due to length error
EMCY_PDO_LENGTH_EXCEEDED = 0x8220
EMCY_SYNC_LENGTH = 0x8240  # unexpected SYNC data length
EMCY_RPDO_TIMEOUT = 0x8250
ERR_REG_GENERIC = 0x01
ERR_REG_COMMUNICATION = 0x10

# Power-stage fault name -> (EMCY code, error register) the drive reports it with
FAULT_EMCY: dict[str, tuple[int, int]] = {
    "watchdog": (EMCY_RPDO_TIMEOUT, ERR_REG_GENERIC | ERR_REG_COMMUNICATION),
}
