"""What a CANopen device checks before it stores a PDO parameter (CiA 301, the PDO communication
and mapping records 0x1400..0x1BFF).

``canopen.LocalNode`` stores whatever an SDO client writes there, and reads the PDO maps back from
those values: a mapping count past the entries, an entry naming an object that does not exist or
does not fit, more than 64 bits in one PDO, or a COB-ID the drive cannot use then breaks the drive at
its next map reload, RPDO or TPDO (an uncaught ``KeyError`` or ``struct.error``, a 15-byte TPDO). A
real device refuses such a write with an SDO abort and keeps the old value; so does this module (the
drive calls :func:`check_pdo_write` from its write callback, which runs before the store).
"""

from __future__ import annotations

from collections.abc import Callable

import canopen
from canopen.sdo import SdoAbortedError

ABORT_CANNOT_MAP = 0x06040041  # object cannot be mapped to the PDO
ABORT_PDO_LENGTH = 0x06040042  # number and length of objects to be mapped would exceed the PDO length
ABORT_VALUE_RANGE = 0x06090030  # value range of parameter exceeded
PDO_BITS = 64  # a classical CAN frame's data
MAX_ENTRIES = 64  # CiA 301: mapping sub-indices 1..64

RPDO_COMM, RPDO_MAP = range(0x1400, 0x1600), range(0x1600, 0x1800)
TPDO_COMM, TPDO_MAP = range(0x1800, 0x1A00), range(0x1A00, 0x1C00)

COB_INVALID = 1 << 31  # the PDO does not exist / is off
COB_EXTENDED = 1 << 29  # a 29-bit COB-ID


def restricted_cob_id(cob: int) -> bool:
    """CiA 301's restricted CAN-IDs (NMT, SYNC/EMCY, TIME, SDO, heartbeat, LSS): never a PDO's."""
    return (
        cob <= 0x07F
        or 0x101 <= cob <= 0x180
        or 0x581 <= cob <= 0x5FF
        or 0x601 <= cob <= 0x67F
        or 0x6E0 <= cob <= 0x6FF
        or 0x701 <= cob <= 0x77F
        or cob >= 0x780
    )


def check_pdo_write(
    od: canopen.ObjectDictionary, stored: Callable[[int, int], int], index: int, subindex: int, value: int
) -> None:
    """Raise :class:`SdoAbortedError` if storing ``value`` at ``index``:``subindex`` would leave a
    PDO parameter the device cannot honour; ``stored(index, subindex)`` reads the current values."""
    if (index in RPDO_COMM or index in TPDO_COMM) and subindex == 1:
        _check_cob_id(value)
    elif (index in RPDO_COMM or index in TPDO_COMM) and subindex == 2:
        if 241 <= value <= 251:  # reserved transmission types
            raise SdoAbortedError(ABORT_VALUE_RANGE)
    elif index in RPDO_MAP or index in TPDO_MAP:
        receive = index in RPDO_MAP
        if subindex == 0:
            if value > MAX_ENTRIES:
                raise SdoAbortedError(ABORT_VALUE_RANGE)
            entries = [stored(index, s) for s in range(1, value + 1)]
        else:
            count = stored(index, 0)
            entry_bits(od, value, receive)  # the entry itself, whatever the count
            entries = [value if s == subindex else stored(index, s) for s in range(1, count + 1)]
        if sum(entry_bits(od, e, receive) for e in entries) > PDO_BITS:
            raise SdoAbortedError(ABORT_PDO_LENGTH)


def _check_cob_id(value: int) -> None:
    if value & COB_INVALID:
        return  # switched off: any id may wait there
    if value & COB_EXTENDED or value & 0x1FFFF800 or restricted_cob_id(value & 0x7FF):
        raise SdoAbortedError(ABORT_VALUE_RANGE)  # this drive takes 11-bit PDO ids outside the reserved ones


def entry_bits(od: canopen.ObjectDictionary, entry: int, receive: bool) -> int:
    """The bits a mapping entry (index << 16 | subindex << 8 | length) takes; 0 for an empty one."""
    if entry == 0:
        return 0
    index, subindex, bits = entry >> 16, (entry >> 8) & 0xFF, entry & 0xFF
    try:
        obj = od[index]
        var = obj if isinstance(obj, canopen.objectdictionary.ODVariable) else obj[subindex]
    except KeyError:
        raise SdoAbortedError(ABORT_CANNOT_MAP) from None
    if isinstance(obj, canopen.objectdictionary.ODVariable) and subindex != 0:
        raise SdoAbortedError(ABORT_CANNOT_MAP)
    movable = var.writable if receive else var.readable
    if not (var.pdo_mappable and movable) or bits == 0 or bits != len(var):
        raise SdoAbortedError(ABORT_CANNOT_MAP)
    return bits
