"""The CiA 402 power drive state machine (IEC 61800-7-201 / CiA 402-2 §"PDS FSA"), pure.

The controlword (0x6040) commands transitions; the statusword (0x6041) reports the state. State names
are the strings ``canopen.BaseNode402`` uses, so both sides speak the same words. Stdlib only.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum


class PowerState(StrEnum):
    NOT_READY_TO_SWITCH_ON = "NOT READY TO SWITCH ON"
    SWITCH_ON_DISABLED = "SWITCH ON DISABLED"
    READY_TO_SWITCH_ON = "READY TO SWITCH ON"
    SWITCHED_ON = "SWITCHED ON"
    OPERATION_ENABLED = "OPERATION ENABLED"
    QUICK_STOP_ACTIVE = "QUICK STOP ACTIVE"
    FAULT_REACTION_ACTIVE = "FAULT REACTION ACTIVE"
    FAULT = "FAULT"


# Controlword bits
CW_SWITCH_ON = 1 << 0
CW_ENABLE_VOLTAGE = 1 << 1
CW_QUICK_STOP = 1 << 2  # active low: 0 commands a quick stop
CW_ENABLE_OPERATION = 1 << 3
CW_FAULT_RESET = 1 << 7  # acts on the 0 -> 1 edge
CW_HALT = 1 << 8

# Statusword bits
SW_READY_TO_SWITCH_ON = 1 << 0
SW_SWITCHED_ON = 1 << 1
SW_OPERATION_ENABLED = 1 << 2
SW_FAULT = 1 << 3
SW_VOLTAGE_ENABLED = 1 << 4
SW_QUICK_STOP = 1 << 5  # active low: 0 while a quick stop is active
SW_SWITCH_ON_DISABLED = 1 << 6
SW_WARNING = 1 << 7
SW_REMOTE = 1 << 9  # the controlword is processed (the drive is under bus control)
SW_TARGET_REACHED = 1 << 10
SW_INTERNAL_LIMIT = 1 << 11  # here: the torque limit clipped the command
SW_FOLLOWS_COMMAND = 1 << 12  # cyclic synchronous modes: the drive follows the target value

# The state bits (0-3, 5, 6) of each state, plus "voltage enabled" wherever the power stage has its DC link.
STATE_BITS: dict[PowerState, int] = {
    PowerState.NOT_READY_TO_SWITCH_ON: 0x0000,
    PowerState.SWITCH_ON_DISABLED: 0x0040,
    PowerState.READY_TO_SWITCH_ON: 0x0021 | SW_VOLTAGE_ENABLED,
    PowerState.SWITCHED_ON: 0x0023 | SW_VOLTAGE_ENABLED,
    PowerState.OPERATION_ENABLED: 0x0027 | SW_VOLTAGE_ENABLED,
    PowerState.QUICK_STOP_ACTIVE: 0x0007 | SW_VOLTAGE_ENABLED,
    PowerState.FAULT_REACTION_ACTIVE: 0x000F | SW_VOLTAGE_ENABLED,
    PowerState.FAULT: 0x0008,
}

# What a statusword says, by the mask/value pairs of CiA 402 (the same table BaseNode402 reads)
_DECODE: tuple[tuple[int, int, PowerState], ...] = (
    (0x4F, 0x00, PowerState.NOT_READY_TO_SWITCH_ON),
    (0x4F, 0x40, PowerState.SWITCH_ON_DISABLED),
    (0x6F, 0x21, PowerState.READY_TO_SWITCH_ON),
    (0x6F, 0x23, PowerState.SWITCHED_ON),
    (0x6F, 0x27, PowerState.OPERATION_ENABLED),
    (0x6F, 0x07, PowerState.QUICK_STOP_ACTIVE),
    (0x4F, 0x0F, PowerState.FAULT_REACTION_ACTIVE),
    (0x4F, 0x08, PowerState.FAULT),
)


def decode_statusword(statusword: int) -> PowerState | None:
    """The state a statusword reports, or None for a pattern CiA 402 does not define."""
    for mask, value, state in _DECODE:
        if statusword & mask == value:
            return state
    return None


class Command(StrEnum):
    SHUTDOWN = "shutdown"
    SWITCH_ON = "switch on"
    ENABLE_OPERATION = "switch on + enable operation"
    DISABLE_VOLTAGE = "disable voltage"
    QUICK_STOP = "quick stop"
    FAULT_RESET = "fault reset"
    NONE = "none"


def decode_controlword(cw: int, previous_cw: int) -> Command:
    """The device control command of a controlword (CiA 402 table "device control commands").

    Disable voltage (bit 1 = 0) wins over quick stop (bit 2 = 0); fault reset is the 0 -> 1 edge of bit 7."""
    if cw & CW_FAULT_RESET and not previous_cw & CW_FAULT_RESET:
        return Command.FAULT_RESET
    if cw & CW_FAULT_RESET:
        return Command.NONE  # bit 7 held high: no new command until it drops
    if not cw & CW_ENABLE_VOLTAGE:
        return Command.DISABLE_VOLTAGE
    if not cw & CW_QUICK_STOP:
        return Command.QUICK_STOP
    if not cw & CW_SWITCH_ON:
        return Command.SHUTDOWN
    if cw & CW_ENABLE_OPERATION:
        return Command.ENABLE_OPERATION
    return Command.SWITCH_ON


S = PowerState
# (state, command) -> next state; a pair that is not listed leaves the state as it is.
_TRANSITIONS: dict[tuple[PowerState, Command], PowerState] = {
    (S.SWITCH_ON_DISABLED, Command.SHUTDOWN): S.READY_TO_SWITCH_ON,  # 2
    (S.READY_TO_SWITCH_ON, Command.SWITCH_ON): S.SWITCHED_ON,  # 3
    (S.READY_TO_SWITCH_ON, Command.ENABLE_OPERATION): S.OPERATION_ENABLED,  # 3 + 4
    (S.SWITCHED_ON, Command.ENABLE_OPERATION): S.OPERATION_ENABLED,  # 4
    (S.OPERATION_ENABLED, Command.SWITCH_ON): S.SWITCHED_ON,  # 5 (disable operation)
    (S.SWITCHED_ON, Command.SHUTDOWN): S.READY_TO_SWITCH_ON,  # 6
    (S.READY_TO_SWITCH_ON, Command.DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,  # 7
    (S.READY_TO_SWITCH_ON, Command.QUICK_STOP): S.SWITCH_ON_DISABLED,  # 7
    (S.OPERATION_ENABLED, Command.SHUTDOWN): S.READY_TO_SWITCH_ON,  # 8
    (S.OPERATION_ENABLED, Command.DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,  # 9
    (S.SWITCHED_ON, Command.DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,  # 10
    (S.SWITCHED_ON, Command.QUICK_STOP): S.SWITCH_ON_DISABLED,  # 10
    (S.OPERATION_ENABLED, Command.QUICK_STOP): S.QUICK_STOP_ACTIVE,  # 11
    (S.QUICK_STOP_ACTIVE, Command.DISABLE_VOLTAGE): S.SWITCH_ON_DISABLED,  # 12
    (S.FAULT, Command.FAULT_RESET): S.SWITCH_ON_DISABLED,  # 15
    (S.QUICK_STOP_ACTIVE, Command.ENABLE_OPERATION): S.OPERATION_ENABLED,  # 16
}


@dataclass
class PowerStateMachine:
    """One drive's power state. ``command`` applies a controlword; ``fault`` is transitions 13 + 14."""

    state: PowerState = PowerState.NOT_READY_TO_SWITCH_ON
    controlword: int = 0

    def boot(self) -> None:
        """Transitions 0 and 1: self-test done, the drive waits in SWITCH ON DISABLED."""
        self.state = PowerState.SWITCH_ON_DISABLED
        self.controlword = 0

    def command(self, cw: int) -> PowerState:
        cmd = decode_controlword(cw, self.controlword)
        self.controlword = cw
        self.state = _TRANSITIONS.get((self.state, cmd), self.state)
        return self.state

    def fault(self) -> None:
        """Any state -> FAULT REACTION ACTIVE (13); the reaction (zero torque) is immediate, so -> FAULT (14)."""
        self.state = PowerState.FAULT

    def statusword(self, *, saturated: bool = False, cyclic_mode: bool = False) -> int:
        sw = STATE_BITS[self.state] | SW_REMOTE
        if self.state == PowerState.OPERATION_ENABLED:
            if saturated:
                sw |= SW_INTERNAL_LIMIT
            if cyclic_mode:
                sw |= SW_FOLLOWS_COMMAND
        return sw

    @property
    def torque_enabled(self) -> bool:
        return self.state == PowerState.OPERATION_ENABLED
