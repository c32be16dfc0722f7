"""CiA 402 state machine (drivers.cia402): every numbered transition, ignored commands, and
the master-side walk to Operation enabled."""

from __future__ import annotations

import pytest

from drivers.cia402 import (
    TRANSITIONS,
    Cia402StateMachine,
    Event,
    OperationMode,
    State,
    controlword_towards,
    decode_controlword,
    decode_statusword,
    modes_from_bits,
    supported_modes_bits,
)
from drivers.errors import ProtocolError

S = State
# Controlwords written out as a master sends them (CiA 402-2 table 28).
SHUTDOWN, SWITCH_ON, ENABLE, DISABLE_VOLTAGE, QUICK_STOP, FAULT_RESET = (
    0x06, 0x07, 0x0F, 0x00, 0x02, 0x80,
)
# Statusword of each state with this drive's constant bits (4 voltage enabled, 9 remote).
STATUSWORD = {
    S.NOT_READY_TO_SWITCH_ON: 0x0200,
    S.SWITCH_ON_DISABLED: 0x0250,
    S.READY_TO_SWITCH_ON: 0x0231,
    S.SWITCHED_ON: 0x0233,
    S.OPERATION_ENABLED: 0x0237,
    S.QUICK_STOP_ACTIVE: 0x0217,
    S.FAULT_REACTION_ACTIVE: 0x021F,
    S.FAULT: 0x0218,
}
# Controlwords that bring a powered-on machine (Switch on disabled) to each state.
PATH = {
    S.SWITCH_ON_DISABLED: [],
    S.READY_TO_SWITCH_ON: [SHUTDOWN],
    S.SWITCHED_ON: [SHUTDOWN, SWITCH_ON],
    S.OPERATION_ENABLED: [SHUTDOWN, SWITCH_ON, ENABLE],
    S.QUICK_STOP_ACTIVE: [SHUTDOWN, SWITCH_ON, ENABLE, QUICK_STOP],
}


def machine_in(state: State, quick_stop_option_code: int = 2) -> Cia402StateMachine:
    sm = Cia402StateMachine(quick_stop_option_code)
    assert sm.power_on() == (0, 1)
    if state in (S.FAULT_REACTION_ACTIVE, S.FAULT):
        for cw in PATH[S.OPERATION_ENABLED]:
            sm.on_controlword(cw)
        sm.on_event(Event.FAULT)
        if state is S.FAULT:
            sm.on_event(Event.FAULT_REACTION_DONE)
    else:
        for cw in PATH[state]:
            sm.on_controlword(cw)
    assert sm.state is state
    return sm


def test_power_on_takes_transitions_0_and_1() -> None:
    sm = Cia402StateMachine()
    assert sm.state is S.START
    assert sm.power_on() == (0, 1)
    assert sm.state is S.SWITCH_ON_DISABLED
    assert sm.statusword() == 0x0250


@pytest.mark.parametrize(
    ("number", "start", "controlword", "end"),
    [
        (2, S.SWITCH_ON_DISABLED, SHUTDOWN, S.READY_TO_SWITCH_ON),
        (3, S.READY_TO_SWITCH_ON, SWITCH_ON, S.SWITCHED_ON),
        (4, S.SWITCHED_ON, ENABLE, S.OPERATION_ENABLED),
        (5, S.OPERATION_ENABLED, SWITCH_ON, S.SWITCHED_ON),  # disable operation
        (6, S.SWITCHED_ON, SHUTDOWN, S.READY_TO_SWITCH_ON),
        (7, S.READY_TO_SWITCH_ON, DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
        (7, S.READY_TO_SWITCH_ON, QUICK_STOP, S.SWITCH_ON_DISABLED),
        (8, S.OPERATION_ENABLED, SHUTDOWN, S.READY_TO_SWITCH_ON),
        (9, S.OPERATION_ENABLED, DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
        (10, S.SWITCHED_ON, DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
        (10, S.SWITCHED_ON, QUICK_STOP, S.SWITCH_ON_DISABLED),
        (11, S.OPERATION_ENABLED, QUICK_STOP, S.QUICK_STOP_ACTIVE),
        (12, S.QUICK_STOP_ACTIVE, DISABLE_VOLTAGE, S.SWITCH_ON_DISABLED),
        (15, S.FAULT, FAULT_RESET, S.SWITCH_ON_DISABLED),
    ],
)
def test_controlword_transitions(number: int, start: State, controlword: int, end: State) -> None:
    sm = machine_in(start)
    assert sm.on_controlword(controlword) == (number,)
    assert sm.state is end
    assert sm.statusword() == STATUSWORD[end]
    # don't-care bits do not change the command: bit 3 for shutdown, bits 0/2/3 for disable
    # voltage, bits 0/3 for quick stop, manufacturer bits 11..15 for all.
    variants = {SHUTDOWN: 0x0E, DISABLE_VOLTAGE: 0x0D, QUICK_STOP: 0x0B}
    if controlword in variants:
        other = machine_in(start)
        assert other.on_controlword(variants[controlword] | 0x4800) == (number,)


def test_switch_on_and_enable_in_one_command_takes_3_then_4() -> None:
    sm = machine_in(S.READY_TO_SWITCH_ON)
    assert sm.on_controlword(ENABLE) == (3, 4)
    assert sm.state is S.OPERATION_ENABLED


@pytest.mark.parametrize(
    "start",
    [S.SWITCH_ON_DISABLED, S.READY_TO_SWITCH_ON, S.SWITCHED_ON, S.OPERATION_ENABLED,
     S.QUICK_STOP_ACTIVE],
)
def test_transition_13_fault_from_any_state(start: State) -> None:
    sm = machine_in(start)
    assert sm.on_event(Event.FAULT) == (13,)
    assert sm.state is S.FAULT_REACTION_ACTIVE
    assert sm.statusword() == 0x021F
    assert sm.on_event(Event.FAULT_REACTION_DONE) == (14,)
    assert sm.state is S.FAULT
    assert sm.statusword() == 0x0218


def test_transition_12_after_quick_stop_depends_on_option_code() -> None:
    # 0x605A = 2: slow down on the quick-stop ramp and go to Switch on disabled
    sm = machine_in(S.QUICK_STOP_ACTIVE, quick_stop_option_code=2)
    assert sm.on_event(Event.QUICK_STOP_DONE) == (12,)
    assert sm.state is S.SWITCH_ON_DISABLED
    # 0x605A = 6: stay in Quick stop active; then 16 (enable operation) is allowed
    sm = machine_in(S.QUICK_STOP_ACTIVE, quick_stop_option_code=6)
    assert sm.on_event(Event.QUICK_STOP_DONE) == ()
    assert sm.state is S.QUICK_STOP_ACTIVE
    assert sm.on_controlword(ENABLE) == (16,)
    assert sm.state is S.OPERATION_ENABLED
    assert sm.statusword() == 0x0237


def test_transition_16_refused_for_option_code_2() -> None:
    sm = machine_in(S.QUICK_STOP_ACTIVE, quick_stop_option_code=2)
    assert sm.on_controlword(ENABLE) == ()
    assert sm.state is S.QUICK_STOP_ACTIVE


def test_fault_reset_needs_a_rising_edge_of_bit_7() -> None:
    sm = machine_in(S.OPERATION_ENABLED)
    sm.on_controlword(FAULT_RESET)  # bit 7 already high when the fault comes (no command)
    assert sm.state is S.OPERATION_ENABLED
    sm.on_event(Event.FAULT)
    sm.on_event(Event.FAULT_REACTION_DONE)
    assert sm.on_controlword(FAULT_RESET) == ()  # still high: no edge
    assert sm.on_controlword(0x00) == ()
    assert sm.on_controlword(FAULT_RESET) == (15,)
    assert sm.state is S.SWITCH_ON_DISABLED


def test_a_repeated_controlword_is_processed_again_when_its_outcome_may_differ() -> None:
    """A drive gets the same controlword every SYNC; one that took no transition is not
    decoded again, unless the state or the quick stop option code changed since (then it
    may take one), and never across a fault reset's edge."""
    sm = machine_in(S.QUICK_STOP_ACTIVE, quick_stop_option_code=2)
    for _ in range(3):
        assert sm.on_controlword(ENABLE) == ()  # 16 refused with 0x605A = 2
    sm.quick_stop_option_code = 6  # an SDO write of 0x605A
    assert sm.on_controlword(ENABLE) == (16,)
    assert sm.state is S.OPERATION_ENABLED
    assert sm.on_controlword(ENABLE) == ()  # already there
    sm.on_event(Event.FAULT)
    assert sm.on_controlword(ENABLE) == ()  # in Fault reaction active: ignored
    sm.on_event(Event.FAULT_REACTION_DONE)
    assert sm.on_controlword(ENABLE) == ()  # in Fault: no reset edge
    assert sm.on_controlword(FAULT_RESET) == (15,)
    assert sm.on_controlword(SHUTDOWN) == (2,)
    assert sm.history[-3:] == [14, 15, 2]


@pytest.mark.parametrize(
    ("start", "controlword"),
    [
        (S.SWITCH_ON_DISABLED, SWITCH_ON),  # 3 needs Ready to switch on
        (S.SWITCH_ON_DISABLED, ENABLE),
        (S.SWITCH_ON_DISABLED, QUICK_STOP),
        (S.READY_TO_SWITCH_ON, SHUTDOWN),  # already there
        (S.SWITCHED_ON, SWITCH_ON),
        (S.OPERATION_ENABLED, ENABLE),
        (S.OPERATION_ENABLED, 0x8F),  # bit 7 high: no level command is decoded
        (S.QUICK_STOP_ACTIVE, SHUTDOWN),
        (S.QUICK_STOP_ACTIVE, SWITCH_ON),
        (S.FAULT_REACTION_ACTIVE, FAULT_RESET),  # reset only in Fault
        (S.FAULT_REACTION_ACTIVE, ENABLE),
        (S.FAULT, ENABLE),
        (S.FAULT, SHUTDOWN),
        (S.FAULT, DISABLE_VOLTAGE),
    ],
)
def test_unreachable_commands_are_ignored(start: State, controlword: int) -> None:
    sm = machine_in(start)
    before = sm.statusword()
    assert sm.on_controlword(controlword) == ()
    assert sm.state is start
    assert sm.statusword() == before


def test_events_outside_their_state_are_ignored() -> None:
    sm = machine_in(S.FAULT)
    assert sm.on_event(Event.FAULT) == ()  # a second fault: stays in Fault
    sm = machine_in(S.OPERATION_ENABLED)
    assert sm.on_event(Event.FAULT_REACTION_DONE) == ()
    assert sm.on_event(Event.QUICK_STOP_DONE) == ()


def test_table_numbers_each_edge_as_cia402() -> None:
    numbers = sorted({t.number for t in TRANSITIONS})
    assert numbers == list(range(17))
    by_number = {(t.number, t.source, t.target) for t in TRANSITIONS}
    assert (14, S.FAULT_REACTION_ACTIVE, S.FAULT) in by_number
    assert (15, S.FAULT, S.SWITCH_ON_DISABLED) in by_number


# ------------------------------------------------------------------ master side


@pytest.mark.parametrize(
    ("statusword", "state"),
    [
        (0x0000, S.NOT_READY_TO_SWITCH_ON),
        (0x0250, S.SWITCH_ON_DISABLED),
        (0x0270, S.SWITCH_ON_DISABLED),  # bit 5 is don't care there
        (0x0231, S.READY_TO_SWITCH_ON),
        (0x0233, S.SWITCHED_ON),
        (0x1237, S.OPERATION_ENABLED),  # with bit 12 "drive follows the command"
        (0x3637, S.OPERATION_ENABLED),  # following error + target reached bits
        (0x0217, S.QUICK_STOP_ACTIVE),
        (0x021F, S.FAULT_REACTION_ACTIVE),
        (0x0218, S.FAULT),
        (0x0238, S.FAULT),
    ],
)
def test_decode_statusword(statusword: int, state: State) -> None:
    assert decode_statusword(statusword) is state


def test_decode_statusword_rejects_impossible_codes() -> None:
    with pytest.raises(ProtocolError, match="0x0001"):
        decode_statusword(0x0001)


def test_decode_controlword_masks() -> None:
    assert decode_controlword(0x0006) is not None
    assert decode_controlword(0x0086) is None  # bit 7 set: only the reset edge counts


@pytest.mark.parametrize("start", [s for s in State if s not in (S.START,)])
def test_master_walks_any_state_to_operation_enabled(start: State) -> None:
    if start is S.NOT_READY_TO_SWITCH_ON:
        sm = Cia402StateMachine()
        sm.power_on()
    else:
        sm = machine_in(start)
    if start is S.FAULT_REACTION_ACTIVE:
        # the drive finishes its reaction by itself; the master keeps bit 7 low meanwhile
        assert controlword_towards(sm.state, last_controlword=0x0F) == 0x00
        sm.on_event(Event.FAULT_REACTION_DONE)
    last = 0x0F  # whatever the master sent before
    for _ in range(8):
        if sm.state is S.OPERATION_ENABLED:
            break
        last = controlword_towards(sm.state, last_controlword=last)
        sm.on_controlword(last)
    assert sm.state is S.OPERATION_ENABLED


def test_master_fault_reset_produces_an_edge() -> None:
    assert controlword_towards(S.FAULT, last_controlword=0x0F) == 0x80
    assert controlword_towards(S.FAULT, last_controlword=0x80) == 0x00


def test_master_shutdown_and_disable_goals() -> None:
    assert controlword_towards(S.OPERATION_ENABLED, S.READY_TO_SWITCH_ON) == SHUTDOWN
    assert controlword_towards(S.OPERATION_ENABLED, S.SWITCHED_ON) == SWITCH_ON
    assert controlword_towards(S.OPERATION_ENABLED, S.SWITCH_ON_DISABLED) == DISABLE_VOLTAGE
    with pytest.raises(ValueError, match="FAULT"):
        controlword_towards(S.SWITCHED_ON, S.FAULT)


def test_supported_modes_bits() -> None:
    # 0x6502 of the drive: CSP bit 7, CSV bit 8, CST bit 9
    modes = (OperationMode.CSP, OperationMode.CSV, OperationMode.CST)
    assert supported_modes_bits(modes) == 0x0380
    assert modes_from_bits(0x0380) == modes
