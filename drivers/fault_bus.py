"""Seeded, deterministic fault injection on the send side of python-can buses.

A :class:`FaultInjector` holds a list of :class:`FaultRule` and one seeded random generator;
:meth:`FaultInjector.wrap` puts a :class:`FaultyBus` around each bus handle whose sent frames
should be disturbed (in a session: the CNC's bus and every drive's bus). Every frame a node
sends goes through :meth:`FaultInjector.process`, which applies the first rule that fires:

``drop``
    the frame never reaches the bus;
``delay``
    the frame is held and sent ``delay_cycles`` bus cycles later, right after the SYNC that
    opens that cycle (so a delayed RPDO misses the SYNC it was meant for, and a delayed TPDO
    reaches the CNC with the time stamp of an earlier SYNC);
``duplicate``
    the frame is sent twice in a row;
``corrupt_dlc``
    the frame is sent with a DLC shorter than its payload (``dlc`` bytes, default one byte
    fewer), as a receiver would see a frame whose DLC field was corrupted.

Bus cycles are counted by the SYNC frames (COB-ID 0x080, CiA 301 0x1005 default) sent through
any bus of the injector, or by :meth:`FaultInjector.tick` where no SYNC passes. Frames sent
before the first SYNC belong to cycle 0. A rule may be limited to cycles ``>= from_cycle``;
its frame indices count the matching frames from that cycle on (0 is the first).

Determinism: the generator is :class:`random.Random` seeded with the injector's seed, and each
probabilistic rule draws exactly one number per matching frame whatever the outcome, so the
same seed and the same traffic give the same faults, bit for bit.

The injector never raises into a node: a frame the rules cannot handle is sent unchanged.
Errors of the wrapped bus itself (a closed bus) propagate as they would without the wrapper.

The CNC side detects late TPDOs by time stamp (:attr:`FaultyBus.late_tpdos`): in lockstep
each TPDO carries the time of the SYNC it answers, so a TPDO received with a time stamp
older than the last SYNC this bus sent is stale.
"""

from __future__ import annotations

import enum
import random
import threading
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import can

from drivers.errors import BusConfigError

#: Default SYNC COB-ID (CiA 301, object 0x1005).
SYNC_COB_ID = 0x080


class FaultKind(enum.Enum):
    """What a rule does to a matching frame."""

    DROP = "drop"
    DELAY = "delay"
    DUPLICATE = "duplicate"
    CORRUPT_DLC = "corrupt_dlc"


#: COB-ID ranges of the CiA 301 predefined connection set, per frame function
#: (node IDs 1..127). Remapped PDO COB-IDs outside these ranges need a ``cob_id`` rule.
FUNCTION_COB_IDS: dict[str, tuple[range, ...]] = {
    "nmt": (range(1),),  # COB-ID 0x000 only
    "sync": (range(SYNC_COB_ID, SYNC_COB_ID + 1),),
    "emcy": (range(0x081, 0x100),),
    "tpdo": tuple(range(base + 1, base + 0x80) for base in (0x180, 0x280, 0x380, 0x480)),
    "rpdo": tuple(range(base + 1, base + 0x80) for base in (0x200, 0x300, 0x400, 0x500)),
    "sdo": (range(0x581, 0x600), range(0x601, 0x680)),
    "heartbeat": (range(0x701, 0x780),),
}


def _is_function(cob_id: int, function: str) -> bool:
    return any(cob_id in r for r in FUNCTION_COB_IDS[function])


@dataclass(frozen=True)
class FaultRule:
    """One fault rule.

    Parameters
    ----------
    kind : FaultKind or str
        ``drop``, ``delay``, ``duplicate`` or ``corrupt_dlc``.
    cob_id : int, optional
        Match only this 11-bit COB-ID.
    function : str, optional
        Match only frames of this function (a key of :data:`FUNCTION_COB_IDS`: ``sync``,
        ``rpdo``, ``tpdo``, ``emcy``, ``sdo``, ``heartbeat``, ``nmt``). With neither
        ``cob_id`` nor ``function`` every frame matches.
    probability : float
        Chance in [0, 1] that a matching frame is hit (ignored when ``frames`` is given).
    frames : sequence of int
        Exact indices (0-based) of the matching frames to hit, counted from ``from_cycle``.
    delay_cycles : int
        Bus cycles a ``delay`` holds the frame (>= 1).
    dlc : int, optional
        DLC of a ``corrupt_dlc`` frame (< its payload length); default payload length − 1.
    from_cycle : int
        First bus cycle (SYNC count) the rule applies in.

    Raises
    ------
    drivers.errors.BusConfigError
        For an unknown kind or function or a value out of range (the message names it).
    """

    kind: FaultKind | str
    cob_id: int | None = None
    function: str | None = None
    probability: float = 0.0
    frames: Sequence[int] = ()
    delay_cycles: int = 1
    dlc: int | None = None
    from_cycle: int = 0

    def __post_init__(self) -> None:
        try:
            kind = FaultKind(self.kind)
        except ValueError as err:
            raise BusConfigError(
                f"fault kind {self.kind!r} unknown; use one of "
                f"{', '.join(k.value for k in FaultKind)}"
            ) from err
        object.__setattr__(self, "kind", kind)
        object.__setattr__(self, "frames", tuple(self.frames))
        if self.cob_id is not None and not 0 <= self.cob_id <= 0x7FF:
            raise BusConfigError(f"fault cob_id = {self.cob_id!r} is not an 11-bit COB-ID")
        if self.function is not None and self.function not in FUNCTION_COB_IDS:
            raise BusConfigError(
                f"fault function {self.function!r} unknown; use one of "
                f"{', '.join(FUNCTION_COB_IDS)}"
            )
        if not 0.0 <= self.probability <= 1.0:
            raise BusConfigError(f"fault probability = {self.probability!r} must be in [0, 1]")
        if any(i < 0 for i in self.frames):
            raise BusConfigError(f"fault frames = {list(self.frames)} must be >= 0")
        if self.delay_cycles < 1:
            raise BusConfigError(f"fault delay_cycles = {self.delay_cycles} must be >= 1")
        if self.dlc is not None and not 0 <= self.dlc <= 8:
            raise BusConfigError(f"fault dlc = {self.dlc} must be in 0..8")
        if self.from_cycle < 0:
            raise BusConfigError(f"fault from_cycle = {self.from_cycle} must be >= 0")

    def matches(self, cob_id: int) -> bool:
        """True when a frame with this COB-ID is subject to the rule."""
        if self.cob_id is not None and cob_id != self.cob_id:
            return False
        return self.function is None or _is_function(cob_id, self.function)


@dataclass(frozen=True)
class InjectedFault:
    """One fault that was applied: bus cycle, kind, COB-ID and the sending bus's name."""

    cycle: int
    kind: FaultKind
    cob_id: int
    sender: str


@dataclass
class FaultCounters:
    """How many faults of each kind were injected (and what became of delayed frames)."""

    dropped: int = 0
    delayed: int = 0
    released: int = 0  # delayed frames sent later
    release_failed: int = 0  # delayed frames whose bus was closed or full at release time
    duplicated: int = 0
    corrupted: int = 0


@dataclass
class _Held:
    due_cycle: int
    msg: can.Message
    bus: can.BusABC


@dataclass
class _RuleState:
    rule: FaultRule
    matched: int = 0  # matching frames seen since from_cycle
    hits: int = 0


def _copy(msg: can.Message, data: bytes | None = None) -> can.Message:
    """An independent copy of ``msg`` (the sender may reuse its Message), with ``data``."""
    payload = bytes(msg.data) if data is None else data
    return can.Message(
        timestamp=msg.timestamp, arbitration_id=msg.arbitration_id,
        is_extended_id=msg.is_extended_id, is_remote_frame=msg.is_remote_frame,
        is_error_frame=msg.is_error_frame, channel=msg.channel, dlc=len(payload),
        data=payload, is_fd=msg.is_fd, bitrate_switch=msg.bitrate_switch,
        error_state_indicator=msg.error_state_indicator, check=False,
    )


@dataclass
class FaultInjector:
    """Seeded fault injection shared by every bus it wraps (see the module docstring).

    Parameters
    ----------
    rules : iterable of FaultRule
        Applied in order; the first rule that fires on a frame wins.
    seed : int
        Seed of the random generator.
    sync_cob_id : int
        COB-ID whose frames count bus cycles.

    Attributes
    ----------
    cycle : int
        Bus cycles counted so far.
    counters : FaultCounters
        Injected faults by kind.
    log : list of InjectedFault
        Every injected fault, in order.
    """

    rules: Iterable[FaultRule] = ()
    seed: int = 0
    sync_cob_id: int = SYNC_COB_ID
    cycle: int = 0
    counters: FaultCounters = field(default_factory=FaultCounters)
    log: list[InjectedFault] = field(default_factory=list)

    def __post_init__(self) -> None:
        self._states = [_RuleState(r) for r in self.rules]
        self.rules = tuple(s.rule for s in self._states)
        self._rng = random.Random(self.seed)
        self._held: list[_Held] = []
        # canopen's SDO client and the lockstep loop may send from different threads.
        self._lock = threading.RLock()

    def add_rule(self, rule: FaultRule) -> None:
        """Append a rule; it applies from ``max(rule.from_cycle, current cycle)`` on."""
        with self._lock:
            self._states.append(_RuleState(rule))
            self.rules = tuple(s.rule for s in self._states)

    def hits(self, rule_index: int) -> int:
        """Faults rule number ``rule_index`` injected."""
        return self._states[rule_index].hits

    @property
    def held(self) -> int:
        """Delayed frames not yet released."""
        return len(self._held)

    def wrap(self, bus: can.BusABC, name: str) -> FaultyBus:
        """A :class:`FaultyBus` that sends through this injector; ``name`` tags the log."""
        return FaultyBus(bus, self, name)

    def tick(self) -> None:
        """Start the next bus cycle and release the delayed frames due in it.

        Called automatically for every SYNC sent through a wrapped bus (after the SYNC).
        """
        with self._lock:
            self.cycle += 1
            self._release()

    def _release(self) -> None:
        due = [h for h in self._held if h.due_cycle <= self.cycle]
        if not due:
            return
        self._held = [h for h in self._held if h.due_cycle > self.cycle]
        for h in due:
            try:
                h.bus.send(h.msg)
            except can.CanError:
                # The sender's bus was closed (end of the run) or a queue was full: the frame
                # is lost on the bus, as it would be on a real one; counted, not raised.
                self.counters.release_failed += 1
            else:
                self.counters.released += 1

    def _fire(self, state: _RuleState) -> bool:
        rule = state.rule
        index = state.matched
        state.matched += 1
        if rule.frames:
            return index in rule.frames
        # One draw per matching frame, whether it hits or not (determinism).
        return self._rng.random() < rule.probability

    def process(self, bus: can.BusABC, name: str, msg: can.Message) -> None:
        """Send ``msg`` on ``bus`` with the rules applied (see the module docstring).

        Raises
        ------
        can.CanError
            Only from ``bus`` itself (as without the injector).
        """
        with self._lock:
            is_sync = msg.arbitration_id == self.sync_cob_id and not msg.is_extended_id
            if is_sync:
                self.cycle += 1
            kind: FaultKind | None = None
            chosen: _RuleState | None = None
            if not msg.is_extended_id:
                for state in self._states:
                    rule = state.rule
                    if self.cycle < rule.from_cycle or not rule.matches(msg.arbitration_id):
                        continue
                    if self._fire(state):
                        kind, chosen = FaultKind(rule.kind), state
                        break
            if chosen is not None and kind is not None:
                chosen.hits += 1
                self.log.append(InjectedFault(self.cycle, kind, msg.arbitration_id, name))
                rule = chosen.rule
                if kind is FaultKind.DROP:
                    self.counters.dropped += 1
                elif kind is FaultKind.DELAY:
                    self.counters.delayed += 1
                    self._held.append(_Held(self.cycle + rule.delay_cycles, _copy(msg), bus))
                elif kind is FaultKind.DUPLICATE:
                    self.counters.duplicated += 1
                    bus.send(msg)
                    bus.send(msg)
                else:
                    n = len(msg.data)
                    dlc = max(n - 1, 0) if rule.dlc is None else min(rule.dlc, n)
                    self.counters.corrupted += 1
                    bus.send(_copy(msg, bytes(msg.data[:dlc])))
            else:
                bus.send(msg)
            if is_sync:
                self._release()


class FaultyBus(can.BusABC):
    """A python-can bus whose ``send`` goes through a :class:`FaultInjector`.

    Receiving, filters and shutdown are those of the wrapped bus.

    Parameters
    ----------
    bus : can.BusABC
        The wrapped bus (it is shut down with this one).
    injector : FaultInjector
        Applies the fault rules.
    name : str
        Sender name in the injector's log (``"cnc"``, ``"drive 1"``).

    Attributes
    ----------
    late_tpdos : int
        TPDOs received with a time stamp older than the last SYNC this bus sent (stale
        actual values, as the CNC sees a late TPDO).
    """

    def __init__(self, bus: can.BusABC, injector: FaultInjector, name: str) -> None:
        # BusABC.__init__ would apply filters and a protocol of its own; the wrapped bus
        # keeps those, so only the attributes BusABC's own methods use are set here.
        self.inner = bus
        self.injector = injector
        self.name = name
        self.channel_info = f"fault injection ({name}) on {bus.channel_info}"
        self._periodic_tasks: list[Any] = []
        self._filters = None
        self._is_shutdown = False
        self._can_protocol = bus.protocol
        self.late_tpdos = 0
        self._last_sync_s: float | None = None
        self._tpdo_ids = FUNCTION_COB_IDS["tpdo"]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send ``msg`` with the injector's rules applied."""
        if msg.arbitration_id == self.injector.sync_cob_id and not msg.is_extended_id:
            self._last_sync_s = msg.timestamp
        self.injector.process(self.inner, self.name, msg)

    def recv(self, timeout: float | None = None) -> can.Message | None:
        """Receive from the wrapped bus, counting late TPDOs by time stamp."""
        msg = self.inner.recv(timeout)
        if msg is not None and self._last_sync_s is not None:
            cob_id = msg.arbitration_id
            if msg.timestamp < self._last_sync_s and any(cob_id in r for r in self._tpdo_ids):
                self.late_tpdos += 1
        return msg

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        return self.recv(timeout), True

    def set_filters(self, filters: Any = None) -> None:
        """Set the wrapped bus's filters."""
        self.inner.set_filters(filters)

    def fileno(self) -> int:
        """The wrapped bus's file descriptor (for python-can's Notifier)."""
        return self.inner.fileno()

    @property
    def state(self) -> can.BusState:
        """The wrapped bus's state."""
        return self.inner.state

    @state.setter
    def state(self, new_state: can.BusState) -> None:
        self.inner.state = new_state

    def shutdown(self) -> None:
        """Shut down the wrapped bus (idempotent)."""
        if self._is_shutdown:
            return
        self._is_shutdown = True
        self.stop_all_periodic_tasks()
        self.inner.shutdown()
