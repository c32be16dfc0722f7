"""CiA 402 drive state machine as a table (CiA 402-2 §8.1, "device control"), both sides.

Drive side: :class:`Cia402StateMachine` decodes the controlword (0x6040), takes the numbered
transitions 0..16 of CiA 402 exactly as listed in :data:`TRANSITIONS`, and codes the state
into the statusword (0x6041).

CNC side: :func:`decode_statusword` gives the state of a received statusword, and
:func:`controlword_towards` the controlword to send next to walk a drive to a goal state
(Operation enabled, Switch on disabled, ...), including the 0->1 edge of the fault reset bit.

Like canopen's ``p402`` the states are mask/value pairs and every transition sits next to its
number; unlike it, states are an :class:`enum.IntEnum` and nothing waits on the wall clock.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Final

from drivers.errors import ProtocolError


class State(enum.IntEnum):
    """Drive states of the CiA 402 power drive system state machine."""

    START = -1  # before power-on; only transition 0 leaves it
    NOT_READY_TO_SWITCH_ON = 0
    SWITCH_ON_DISABLED = 1
    READY_TO_SWITCH_ON = 2
    SWITCHED_ON = 3
    OPERATION_ENABLED = 4
    QUICK_STOP_ACTIVE = 5
    FAULT_REACTION_ACTIVE = 6
    FAULT = 7


#: Statusword coding of each state: (mask, value) on bits 0,1,2,3,5,6 (CiA 402-2 table 30).
STATUSWORD_CODING: dict[State, tuple[int, int]] = {
    State.NOT_READY_TO_SWITCH_ON: (0x4F, 0x00),  # xxxx xxxx x0xx 0000
    State.SWITCH_ON_DISABLED: (0x4F, 0x40),  # xxxx xxxx x1xx 0000
    State.READY_TO_SWITCH_ON: (0x6F, 0x21),  # xxxx xxxx x01x 0001
    State.SWITCHED_ON: (0x6F, 0x23),  # xxxx xxxx x01x 0011
    State.OPERATION_ENABLED: (0x6F, 0x27),  # xxxx xxxx x01x 0111
    State.QUICK_STOP_ACTIVE: (0x6F, 0x07),  # xxxx xxxx x00x 0111
    State.FAULT_REACTION_ACTIVE: (0x4F, 0x0F),  # xxxx xxxx x0xx 1111
    State.FAULT: (0x4F, 0x08),  # xxxx xxxx x0xx 1000
}

# Statusword bits besides the state coding (CiA 402-2 §8.4.2, 0x6041).
SW_VOLTAGE_ENABLED: Final = 1 << 4  # high voltage applied to the power stage
SW_WARNING: Final = 1 << 7
SW_REMOTE: Final = 1 << 9  # the controlword is processed (the drive is under bus control)
SW_TARGET_REACHED: Final = 1 << 10
SW_INTERNAL_LIMIT_ACTIVE: Final = 1 << 11
SW_DRIVE_FOLLOWS_COMMAND: Final = 1 << 12  # CSP/CSV/CST: target value is followed (bit 12)
SW_IP_MODE_ACTIVE: Final = 1 << 12  # interpolated position: the data records are followed (bit 12)
SW_FOLLOWING_ERROR: Final = 1 << 13  # CSP: following error (bit 13)


class Command(enum.Enum):
    """Controlword device control commands (CiA 402-2 table 28).

    A plain :class:`enum.Enum` (not IntEnum), so a command never compares equal to an
    :class:`Event` in the transition table.
    """

    SHUTDOWN = 1
    SWITCH_ON = 2  # also "disable operation" (same coding; transition 5 from Operation enabled)
    ENABLE_OPERATION = 3  # also "switch on + enable operation" (transitions 3+4)
    DISABLE_VOLTAGE = 4
    QUICK_STOP = 5
    FAULT_RESET = 6  # the 0->1 edge of bit 7


class Event(enum.Enum):
    """Drive-internal triggers of the automatic transitions."""

    POWER_ON = 1  # transition 0
    INITIALISED = 2  # transition 1
    FAULT = 3  # transition 13
    FAULT_REACTION_DONE = 4  # transition 14
    QUICK_STOP_DONE = 5  # transition 12 for quick stop option codes 1..4


#: Controlword (mask, value) of each command, tried in this order; every mask includes bit 7
#: so that no level command is decoded while the fault reset bit is high (CiA 402-2 table 28).
CONTROLWORD_CODING: tuple[tuple[Command, int, int], ...] = (
    (Command.DISABLE_VOLTAGE, 0x82, 0x00),  # 0xxx xx0x
    (Command.QUICK_STOP, 0x86, 0x02),  # 0xxx x01x
    (Command.SHUTDOWN, 0x87, 0x06),  # 0xxx x110
    (Command.SWITCH_ON, 0x8F, 0x07),  # 0xxx 0111
    (Command.ENABLE_OPERATION, 0x8F, 0x0F),  # 0xxx 1111
)

#: Controlwords a master sends for each command.
CW_SHUTDOWN: Final = 0x0006
CW_SWITCH_ON: Final = 0x0007
CW_DISABLE_OPERATION: Final = 0x0007
CW_ENABLE_OPERATION: Final = 0x000F
CW_DISABLE_VOLTAGE: Final = 0x0000
CW_QUICK_STOP: Final = 0x0002
CW_FAULT_RESET: Final = 0x0080
#: Bit 7 of the controlword: fault reset on its rising edge.
CW_FAULT_RESET_BIT: Final = 0x0080
CW_HALT_BIT: Final = 0x0100  # halt: stop on the 0x605D ramp, hold while set (CiA 402 bit 8)
#: Interpolated position mode: enable ip mode (CiA 402 controlword bit 4, operation-mode
#: specific): while set in Operation enabled the drive follows the data records 0x60C1.
CW_ENABLE_IP_BIT: Final = 0x0010


@dataclass(frozen=True)
class Transition:
    """One numbered CiA 402 transition."""

    number: int
    source: State
    trigger: Command | Event
    target: State


_S = State
_C = Command
_E = Event

#: The CiA 402 state machine (CiA 402-2 figure 26 and table 29), one row per edge.
TRANSITIONS: tuple[Transition, ...] = (
    Transition(0, _S.START, _E.POWER_ON, _S.NOT_READY_TO_SWITCH_ON),
    Transition(1, _S.NOT_READY_TO_SWITCH_ON, _E.INITIALISED, _S.SWITCH_ON_DISABLED),
    Transition(2, _S.SWITCH_ON_DISABLED, _C.SHUTDOWN, _S.READY_TO_SWITCH_ON),
    Transition(3, _S.READY_TO_SWITCH_ON, _C.SWITCH_ON, _S.SWITCHED_ON),
    # 3 again: "switch on + enable operation" passes Switched on and continues with 4.
    Transition(3, _S.READY_TO_SWITCH_ON, _C.ENABLE_OPERATION, _S.SWITCHED_ON),
    Transition(4, _S.SWITCHED_ON, _C.ENABLE_OPERATION, _S.OPERATION_ENABLED),
    Transition(5, _S.OPERATION_ENABLED, _C.SWITCH_ON, _S.SWITCHED_ON),  # disable operation
    Transition(6, _S.SWITCHED_ON, _C.SHUTDOWN, _S.READY_TO_SWITCH_ON),
    Transition(7, _S.READY_TO_SWITCH_ON, _C.DISABLE_VOLTAGE, _S.SWITCH_ON_DISABLED),
    Transition(7, _S.READY_TO_SWITCH_ON, _C.QUICK_STOP, _S.SWITCH_ON_DISABLED),
    Transition(8, _S.OPERATION_ENABLED, _C.SHUTDOWN, _S.READY_TO_SWITCH_ON),
    Transition(9, _S.OPERATION_ENABLED, _C.DISABLE_VOLTAGE, _S.SWITCH_ON_DISABLED),
    Transition(10, _S.SWITCHED_ON, _C.DISABLE_VOLTAGE, _S.SWITCH_ON_DISABLED),
    Transition(10, _S.SWITCHED_ON, _C.QUICK_STOP, _S.SWITCH_ON_DISABLED),
    Transition(11, _S.OPERATION_ENABLED, _C.QUICK_STOP, _S.QUICK_STOP_ACTIVE),
    Transition(12, _S.QUICK_STOP_ACTIVE, _C.DISABLE_VOLTAGE, _S.SWITCH_ON_DISABLED),
    Transition(12, _S.QUICK_STOP_ACTIVE, _E.QUICK_STOP_DONE, _S.SWITCH_ON_DISABLED),
    # 13: a fault in any state but the two fault states.
    Transition(13, _S.NOT_READY_TO_SWITCH_ON, _E.FAULT, _S.FAULT_REACTION_ACTIVE),
    Transition(13, _S.SWITCH_ON_DISABLED, _E.FAULT, _S.FAULT_REACTION_ACTIVE),
    Transition(13, _S.READY_TO_SWITCH_ON, _E.FAULT, _S.FAULT_REACTION_ACTIVE),
    Transition(13, _S.SWITCHED_ON, _E.FAULT, _S.FAULT_REACTION_ACTIVE),
    Transition(13, _S.OPERATION_ENABLED, _E.FAULT, _S.FAULT_REACTION_ACTIVE),
    Transition(13, _S.QUICK_STOP_ACTIVE, _E.FAULT, _S.FAULT_REACTION_ACTIVE),
    Transition(14, _S.FAULT_REACTION_ACTIVE, _E.FAULT_REACTION_DONE, _S.FAULT),
    Transition(15, _S.FAULT, _C.FAULT_RESET, _S.SWITCH_ON_DISABLED),
    # 16 only for quick stop option codes 5..8 (checked by the state machine).
    Transition(16, _S.QUICK_STOP_ACTIVE, _C.ENABLE_OPERATION, _S.OPERATION_ENABLED),
)

_TABLE: dict[tuple[State, Command | Event], Transition] = {
    (t.source, t.trigger): t for t in TRANSITIONS
}
#: Quick stop option codes (0x605A) that stay in Quick stop active (CiA 402-2 table 41).
QUICK_STOP_STAY_CODES: Final = frozenset({5, 6, 7, 8})
#: States in which the power stage drives the motor.
POWER_ENABLED_STATES = frozenset(
    {State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE}
)


class OperationMode(enum.IntEnum):
    """Modes of operation (0x6060 / 0x6061 values, CiA 402-2 table 44)."""

    PROFILE_POSITION = 1
    VELOCITY = 2
    PROFILE_VELOCITY = 3
    PROFILE_TORQUE = 4
    HOMING = 6
    INTERPOLATED_POSITION = 7
    CSP = 8
    CSV = 9
    CST = 10


#: The target object of each mode a controller drives cyclically (CiA 402-2): the target
#: position, velocity or torque, and in interpolated position the data record 0x60C1.1.
MODE_TARGET: dict[OperationMode, tuple[int, int]] = {
    OperationMode.CSP: (0x607A, 0),  # target position, position units
    OperationMode.CSV: (0x60FF, 0),  # target velocity, position units/s
    OperationMode.CST: (0x6071, 0),  # target torque, ‰ of 0x6076
    OperationMode.INTERPOLATED_POSITION: (0x60C1, 1),  # interpolation data record, position
}
#: The modes of :data:`MODE_TARGET` whose target is a position.
POSITION_MODES: Final = frozenset({OperationMode.CSP, OperationMode.INTERPOLATED_POSITION})
#: Short names of the modes of :data:`MODE_TARGET` (``[cnc] mode``, ``--mode``).
MODE_NAMES: dict[str, OperationMode] = {
    "CSV": OperationMode.CSV,
    "CSP": OperationMode.CSP,
    "CST": OperationMode.CST,
    "IP": OperationMode.INTERPOLATED_POSITION,
}


def supported_modes_bits(modes: list[OperationMode] | tuple[OperationMode, ...]) -> int:
    """0x6502 value: bit (mode − 1) set for each supported mode (CSP bit 7, CSV 8, CST 9)."""
    bits = 0
    for mode in modes:
        bits |= 1 << (int(mode) - 1)
    return bits


def modes_from_bits(bits: int) -> tuple[OperationMode, ...]:
    """Modes whose bit is set in a 0x6502 value."""
    return tuple(m for m in OperationMode if bits & (1 << (int(m) - 1)))


def decode_controlword(controlword: int) -> Command | None:
    """The level command a controlword codes, or None (e.g. while bit 7 is set)."""
    for command, mask, value in CONTROLWORD_CODING:
        if controlword & mask == value:
            return command
    return None


def decode_statusword(statusword: int) -> State:
    """State coded in a statusword.

    Raises
    ------
    drivers.errors.ProtocolError
        If the bits match no CiA 402 state; the message gives the statusword.
    """
    for state, (mask, value) in STATUSWORD_CODING.items():
        if statusword & mask == value:
            return state
    raise ProtocolError(f"statusword 0x{statusword:04X} codes no CiA 402 state")


def statusword_of(state: State, extra_bits: int = 0) -> int:
    """Statusword of a drive in ``state``: coding value, voltage-enabled and remote bits, and
    the mode-specific ``extra_bits``."""
    if state is State.START:
        raise ProtocolError("the START pseudo-state has no statusword")
    value = STATUSWORD_CODING[state][1] | SW_REMOTE | extra_bits
    if state is not State.NOT_READY_TO_SWITCH_ON:
        value |= SW_VOLTAGE_ENABLED  # the virtual DC link is always charged
    return value


#: Controlword that walks a state towards Operation enabled.
_TOWARDS_ENABLED: dict[State, int] = {
    State.NOT_READY_TO_SWITCH_ON: CW_DISABLE_VOLTAGE,  # wait for transition 1
    State.SWITCH_ON_DISABLED: CW_SHUTDOWN,  # 2
    State.READY_TO_SWITCH_ON: CW_SWITCH_ON,  # 3
    State.SWITCHED_ON: CW_ENABLE_OPERATION,  # 4
    State.OPERATION_ENABLED: CW_ENABLE_OPERATION,  # stay
    State.QUICK_STOP_ACTIVE: CW_DISABLE_VOLTAGE,  # 12, then start over
    State.FAULT_REACTION_ACTIVE: CW_DISABLE_VOLTAGE,  # wait for 14, keep bit 7 low
}
_TOWARDS_READY: dict[State, int] = {
    State.NOT_READY_TO_SWITCH_ON: CW_DISABLE_VOLTAGE,
    State.SWITCH_ON_DISABLED: CW_SHUTDOWN,  # 2
    State.READY_TO_SWITCH_ON: CW_SHUTDOWN,  # stay
    State.SWITCHED_ON: CW_SHUTDOWN,  # 6
    State.OPERATION_ENABLED: CW_SHUTDOWN,  # 8
    State.QUICK_STOP_ACTIVE: CW_DISABLE_VOLTAGE,  # 12
    State.FAULT_REACTION_ACTIVE: CW_DISABLE_VOLTAGE,
}
_TOWARDS_SWITCHED_ON: dict[State, int] = {
    State.NOT_READY_TO_SWITCH_ON: CW_DISABLE_VOLTAGE,
    State.SWITCH_ON_DISABLED: CW_SHUTDOWN,  # 2
    State.READY_TO_SWITCH_ON: CW_SWITCH_ON,  # 3
    State.SWITCHED_ON: CW_SWITCH_ON,  # stay
    State.OPERATION_ENABLED: CW_DISABLE_OPERATION,  # 5
    State.QUICK_STOP_ACTIVE: CW_DISABLE_VOLTAGE,  # 12
    State.FAULT_REACTION_ACTIVE: CW_DISABLE_VOLTAGE,
}


def controlword_towards(
    state: State, goal: State = State.OPERATION_ENABLED, *, last_controlword: int = 0
) -> int:
    """The controlword a master sends next to bring a drive from ``state`` to ``goal``.

    Parameters
    ----------
    state : State
        Present state (from :func:`decode_statusword`).
    goal : State
        OPERATION_ENABLED, SWITCHED_ON, READY_TO_SWITCH_ON ("shut down") or
        SWITCH_ON_DISABLED ("disable voltage"). For a quick stop send :data:`CW_QUICK_STOP`.
    last_controlword : int
        The controlword sent last cycle; in Fault the reset needs a 0->1 edge of bit 7, so a
        high bit 7 is first brought low.

    Returns
    -------
    int

    Raises
    ------
    ValueError
        If ``goal`` is not one of the four goals above.
    """
    if state is State.FAULT:
        # Transition 15 on the rising edge of bit 7.
        return CW_DISABLE_VOLTAGE if last_controlword & CW_FAULT_RESET_BIT else CW_FAULT_RESET
    if goal is State.OPERATION_ENABLED:
        return _TOWARDS_ENABLED[state]
    if goal is State.SWITCHED_ON:
        return _TOWARDS_SWITCHED_ON[state]
    if goal is State.READY_TO_SWITCH_ON:
        return _TOWARDS_READY[state]
    if goal is State.SWITCH_ON_DISABLED:
        return CW_DISABLE_VOLTAGE
    raise ValueError(f"goal {goal!r} is not a state a master walks a drive to")


class Cia402StateMachine:
    """Drive-side CiA 402 state machine.

    Parameters
    ----------
    quick_stop_option_code : int
        0x605A; codes 5..8 stay in Quick stop active and allow transition 16.

    Notes
    -----
    :meth:`power_on` takes transitions 0 and 1. :meth:`on_controlword` is called with every
    controlword the drive processes (at SYNC for an RPDO, at once for an SDO write) and
    :meth:`on_event` with the drive's own events. Both return the numbers of the transitions
    taken, () when the command is not valid in the present state (it is then ignored, as
    CiA 402 requires).
    """

    def __init__(self, quick_stop_option_code: int = 2) -> None:
        self.state = State.START
        self.quick_stop_option_code = quick_stop_option_code
        self.last_controlword = 0
        self.history: list[int] = []  # numbers of all transitions taken
        # The last controlword that took no transition, with the state and the quick stop
        # option code it met: the same again takes none either (a drive gets the same
        # controlword every SYNC), so it is not decoded again.
        self._idle: tuple[int, State, int] | None = None

    def _take(self, trigger: Command | Event) -> tuple[int, ...]:
        row = _TABLE.get((self.state, trigger))
        if row is None:
            return ()
        if row.number == 16 and self.quick_stop_option_code not in QUICK_STOP_STAY_CODES:
            return ()
        if (
            row.number == 12
            and trigger is Event.QUICK_STOP_DONE
            and self.quick_stop_option_code in QUICK_STOP_STAY_CODES
        ):
            return ()
        self.state = row.target
        self.history.append(row.number)
        if row.number == 3 and trigger is Command.ENABLE_OPERATION:
            return (3, *self._take(Command.ENABLE_OPERATION))
        return (row.number,)

    def power_on(self) -> tuple[int, ...]:
        """Transitions 0 and 1 (the virtual drive initialises at once)."""
        self.state = State.START
        return self._take(Event.POWER_ON) + self._take(Event.INITIALISED)

    def on_controlword(self, controlword: int) -> tuple[int, ...]:
        """Process a controlword; returns the transitions taken."""
        idle = self._idle
        if (idle is not None and idle[0] == controlword and controlword == self.last_controlword
                and idle[1] is self.state and idle[2] == self.quick_stop_option_code):
            return ()  # as before: no edge of bit 7, the same command in the same state
        rising_reset = bool(controlword & CW_FAULT_RESET_BIT) and not (
            self.last_controlword & CW_FAULT_RESET_BIT
        )
        self.last_controlword = controlword
        taken: tuple[int, ...]
        if self.state is State.FAULT:
            taken = self._take(Command.FAULT_RESET) if rising_reset else ()
        else:
            command = decode_controlword(controlword)
            taken = () if command is None else self._take(command)
        self._idle = None if taken else (controlword, self.state, self.quick_stop_option_code)
        return taken

    def on_event(self, event: Event) -> tuple[int, ...]:
        """Take the transition of a drive event (13 fault, 14 reaction done, 12 stop done)."""
        return self._take(event)

    def statusword(self, extra_bits: int = 0) -> int:
        """Statusword of the present state (see :func:`statusword_of`)."""
        return statusword_of(self.state, extra_bits)

    @property
    def power_enabled(self) -> bool:
        """True in Operation enabled, Quick stop active and Fault reaction active."""
        return self.state in POWER_ENABLED_STATES
