"""The CiA 402 power state machine against the standard's transition table and statusword patterns."""

from __future__ import annotations

import pytest
from canopen.profiles.p402 import State402

from hil.wire.profiles.cia402.power import PowerState, PowerStateMachine, decode_statusword

S = PowerState


def machine(state: PowerState, cw: int = 0) -> PowerStateMachine:
    return PowerStateMachine(state=state, controlword=cw)


@pytest.mark.parametrize(
    ("start", "cw", "end"),
    [
        (S.SWITCH_ON_DISABLED, 0x06, S.READY_TO_SWITCH_ON),  # 2 shutdown
        (S.READY_TO_SWITCH_ON, 0x07, S.SWITCHED_ON),  # 3 switch on
        (S.READY_TO_SWITCH_ON, 0x0F, S.OPERATION_ENABLED),  # 3 + 4
        (S.SWITCHED_ON, 0x0F, S.OPERATION_ENABLED),  # 4 enable operation
        (S.OPERATION_ENABLED, 0x07, S.SWITCHED_ON),  # 5 disable operation
        (S.SWITCHED_ON, 0x06, S.READY_TO_SWITCH_ON),  # 6
        (S.READY_TO_SWITCH_ON, 0x00, S.SWITCH_ON_DISABLED),  # 7 disable voltage
        (S.READY_TO_SWITCH_ON, 0x02, S.SWITCH_ON_DISABLED),  # 7 quick stop
        (S.OPERATION_ENABLED, 0x06, S.READY_TO_SWITCH_ON),  # 8
        (S.OPERATION_ENABLED, 0x00, S.SWITCH_ON_DISABLED),  # 9
        (S.SWITCHED_ON, 0x00, S.SWITCH_ON_DISABLED),  # 10
        (S.OPERATION_ENABLED, 0x02, S.QUICK_STOP_ACTIVE),  # 11
        (S.OPERATION_ENABLED, 0x0B, S.QUICK_STOP_ACTIVE),  # 11: bit 2 low with the others high
        (S.QUICK_STOP_ACTIVE, 0x00, S.SWITCH_ON_DISABLED),  # 12
        (S.QUICK_STOP_ACTIVE, 0x0F, S.OPERATION_ENABLED),  # 16
        (S.FAULT, 0x80, S.SWITCH_ON_DISABLED),  # 15 fault reset (rising edge)
        (S.FAULT, 0x0F, S.FAULT),  # no way out of FAULT but the reset
        (S.SWITCH_ON_DISABLED, 0x0F, S.SWITCH_ON_DISABLED),  # no shortcut from SOD to enabled
        (S.SWITCH_ON_DISABLED, 0x07, S.SWITCH_ON_DISABLED),
    ],
)
def test_transitions(start, cw, end):
    assert machine(start).command(cw) == end


def test_fault_reset_needs_a_rising_edge():
    m = machine(S.FAULT, cw=0x80)  # bit 7 already high
    assert m.command(0x80) == S.FAULT
    assert m.command(0x00) == S.FAULT
    assert m.command(0x80) == S.SWITCH_ON_DISABLED


def test_statusword_decodes_as_basenode402_reads_it():
    """Every state's statusword matches the library's (mask, value) pair for that state and no other."""
    for state in PowerState:
        sw = PowerStateMachine(state=state).statusword(saturated=True, cyclic_mode=True)
        assert decode_statusword(sw) == state
        matches = [name for name, (mask, value) in State402.SW_MASK.items() if sw & mask == value]
        assert matches == [str(state)], (state, hex(sw), matches)


def test_library_transition_table_agrees():
    """Each controlword canopen's BaseNode402 sends for a transition takes our machine there."""
    for (start, end), cw in State402.TRANSITIONTABLE.items():
        if start in ("START", "NOT READY TO SWITCH ON", "FAULT REACTION ACTIVE"):
            continue  # automatic transitions
        assert machine(PowerState(start)).command(cw) == PowerState(end), (start, end, hex(cw))


def test_status_bits_in_operation_enabled():
    m = PowerStateMachine(state=S.OPERATION_ENABLED)
    assert m.statusword() & 0x0800 == 0
    assert m.statusword(saturated=True) & 0x0800  # internal limit active
    assert m.statusword(cyclic_mode=True) & 0x1000  # follows the command value
    assert m.statusword() & 0x0200  # remote
