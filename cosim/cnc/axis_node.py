"""The CNC side of one axis in the lockstep loop: setpoint program, RPDO, SYNC, TPDOs.

:class:`CncAxisNode` implements :class:`cosim.master.CncNode`. Each cycle it

1. asks its *program* for the target (CSV: velocity m/s, CSP: position m, CST: torque N m)
   from the actual values received last cycle, walks the CiA 402 state machine with the
   controlword, and sends the RPDO, any queued SDO requests, then the SYNC;
2. after the drives and the plant ran, collects the TPDOs, EMCYs, heartbeats and SDO
   answers.

Heartbeats (CiA 301 §7.2.8.3.2.2): the node produces the CNC's own heartbeat every
:attr:`CncAxisNode.heartbeat_ms` of simulation time (the drives consume it, 0x1016), and it
consumes the drives' heartbeats: when a drive's heartbeat is missing for longer than
:attr:`CncAxisNode.heartbeat_timeout_ms`, the node quick-stops every drive of the axis and
keeps the error in :attr:`CncAxisNode.error`, exactly like a refused target.

A NaN or infinite target from the program is refused by :class:`~cosim.cnc.cyclic.CyclicAxis`
(the message names the value): the node then sends a quick stop, so the drive ramps the
axis to a stop while the run and its recording go on, and keeps the error in
:attr:`CncAxisNode.error` for the caller to raise once the axis has stopped.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from typing import Final

import can

from cosim.cnc.cyclic import SYNC_COB_ID, AxisActuals, CyclicAxis, sync_frame
from cosim.errors import CommissioningError
from drivers.cia402 import State
from drivers.nmt import HEARTBEAT_BASE, NmtState, heartbeat_frame
from drivers.virtual_bus import FastVirtualBus, RecordPort

#: Below this speed an axis is at standstill (the stop after a fault or quick stop), m/s.
#: Bound once (the compiled module looks a name up per call).
_isfinite: Final = math.isfinite
STANDSTILL_M_S: Final = 1e-4

#: A setpoint program: (time_ns, actual values received last cycle) -> target in SI units,
#: one float for every drive of the axis, or a sequence with one target per drive (a press
#: brake's Y1 and Y2, master first).
Program = Callable[[int, AxisActuals], float | Sequence[float]]


def _tpdo_axes(axes: list[CyclicAxis]) -> dict[int, int]:
    """TPDO CAN-ID -> the index of the axis that decodes it: the one that asking each axis
    in order would find first (an ID an earlier axis takes for anything stays with that
    axis)."""
    out: dict[int, int] = {}
    claimed: set[int] = set()
    for i, ax in enumerate(axes):
        for cob_id in ax.tpdo_cob_ids:
            if cob_id not in claimed and cob_id not in out:
                out[cob_id] = i
        claimed |= ax.own_cob_ids
    return out


class CncAxisNode:
    """CNC for one axis, stepped by the master; the axis may have several drives.

    A gantry or a master–slave rack-and-pinion axis has one drive per motor: every drive
    gets its own RPDO with the same target (a slave that follows its master's setpoint in the
    drive ignores it), all before the one SYNC of the cycle. A program may instead return one
    target per drive (the two cylinders of a press brake, with their programmed offset).
    The state machine of every drive is walked together; the program sees the actual values
    of the first (master) drive.

    Parameters
    ----------
    bus : can.BusABC
        The CNC's bus handle.
    axis : CyclicAxis or list of CyclicAxis
        Codecs and state of the configured drive(s), master first.
    node_id : int
        The CNC's own node-ID, for its heartbeat (0x700 + node_id).
    heartbeat_ms : int
        The CNC's heartbeat producer time, ms of simulation time (0: none).
    heartbeat_timeout_ms : int
        Consumer time of the drives' heartbeats, ms (0: not watched).
    """

    def __init__(
        self,
        bus: can.BusABC,
        axis: CyclicAxis | list[CyclicAxis],
        *,
        node_id: int = 0x7F,
        heartbeat_ms: int = 0,
        heartbeat_timeout_ms: int = 0,
    ) -> None:
        self.bus = bus
        self.axes: list[CyclicAxis] = list(axis) if isinstance(axis, list) else [axis]
        self.goal = State.OPERATION_ENABLED
        self.program: Program | None = None
        self.target = 0.0
        #: The target sent to each drive in the last cycle (SI units), master first.
        self.targets: list[float] = [0.0] * len(self.axes)
        self.error: CommissioningError | None = None
        self._queued: list[can.Message] = []
        self._sync = sync_frame()
        self._still_cycles = 0
        self._still_anchor_m: dict[int, float] = {}  # drive -> position, m
        self.fault_latched = False
        self._was_faulted = False
        self._quick_stop_all = False
        #: Hold each drive at its own actual position (two independent cylinders) instead
        #: of sending every drive the master's hold target (a gantry, master–slave axis).
        self.per_drive_hold = False
        self.node_id = node_id
        self.heartbeat_ms = heartbeat_ms
        self.heartbeat_timeout_ms = heartbeat_timeout_ms
        self._heartbeat = heartbeat_frame(node_id, NmtState.OPERATIONAL)
        self._next_heartbeat_ns = 0
        self._heartbeat_cob_ids = {HEARTBEAT_BASE + a.node_id for a in self.axes}
        self._tpdo_axis = _tpdo_axes(self.axes)
        # On the in-process bus the cyclic frames go as records (drivers.frame_records).
        self._fast_bus = bus if isinstance(bus, FastVirtualBus) else None
        self._port: RecordPort | None = (bus.record_port if isinstance(bus, FastVirtualBus)
                                         else None)
        self._last_heartbeat_ns: dict[int, int] = {}
        self._now_ns = 0
        self.heartbeats_lost: list[int] = []
        #: Stamp the TPDOs with the time of the SYNC they answer (over a real bus, where a
        #: frame's timestamp is its receive time); in-process the drive stamps them itself.
        self.stamp_tpdos_with_sync = False

    def quick_stop(self, error: CommissioningError) -> None:
        """Quick-stop every drive of the axis from the next cycle on (controlword 0x0002,
        CiA 402 transition 11: the drives ramp with 0x6085), keeping ``error`` in
        :attr:`error` for the caller; e.g. a Y1/Y2 deviation over its limit."""
        self.error = self.error or error
        self._quick_stop_all = True

    def acknowledge_fault(self) -> None:
        """Allow the fault reset (0x6040 bit 7 edge) and re-enabling towards :attr:`goal`."""
        self.fault_latched = False

    def queue(self, msg: can.Message) -> None:
        """Send ``msg`` (e.g. an SDO request) in the next cycle, before the SYNC."""
        self._queued.append(msg)

    @property
    def axis(self) -> CyclicAxis:
        """The first (master) drive of the axis."""
        return self.axes[0]

    @axis.setter
    def axis(self, value: CyclicAxis) -> None:
        self.axes[0] = value
        self._tpdo_axis = _tpdo_axes(self.axes)

    @property
    def enabled(self) -> bool:
        """True when every drive reports Operation enabled."""
        return all(a.enabled for a in self.axes)

    @property
    def faulted(self) -> bool:
        """True when any drive reports Fault or Fault reaction active."""
        return any(a.faulted for a in self.axes)

    def send_cycle(self, time_ns: int) -> None:
        """Compute the target and send the RPDOs, queued frames and SYNC."""
        ts = time_ns * 1e-9
        axis = self.axes[0]
        faulted = self.faulted
        if faulted and not self._was_faulted:
            # A CNC never resets a drive fault on its own: it holds "disable voltage" until
            # the operator acknowledges the fault (:meth:`acknowledge_fault`).
            self.fault_latched = True
        self._was_faulted = faulted
        targets: float | Sequence[float] | None
        if self.program is not None and self.enabled and self.error is None:
            targets = self.program(time_ns, axis.actual)
        else:
            targets = None  # each drive holds where it is
        send = self.bus.send
        fast = self._port if self._fast_bus is self.bus else None
        for i, ax in enumerate(self.axes):
            if targets is None:
                target = ax.hold_target() if self.per_drive_hold else axis.hold_target()
            elif isinstance(targets, (int, float)):
                target = targets
            else:
                target = targets[i]
            if self._quick_stop_all:
                send(ax.quick_stop_frame(timestamp_s=ts))
                continue
            cw = 0x0000 if self.fault_latched else ax.next_controlword(self.goal)
            try:
                if fast is not None:
                    fast.send(ax.rpdo_cob_id, ax.rpdo_data(cw, target), ts)
                else:
                    send(ax.rpdo_frame(cw, target, timestamp_s=ts))
                self.targets[i] = target
                if i == 0:
                    self.target = target
            except CommissioningError as err:
                self.error = self.error or err
                send(ax.quick_stop_frame(timestamp_s=ts))
        if self._queued:
            for msg in self._queued:
                msg.timestamp = ts
                send(msg)
            self._queued.clear()
        if self.heartbeat_ms and time_ns >= self._next_heartbeat_ns:
            self._next_heartbeat_ns = time_ns + self.heartbeat_ms * 1_000_000
            self._heartbeat.timestamp = ts
            send(self._heartbeat)
        if self.stamp_tpdos_with_sync:
            for ax in self.axes:
                ax.sync_time_s = ts
        if fast is not None:
            fast.send(SYNC_COB_ID, b"", ts)
        else:
            self._sync.timestamp = ts
            send(self._sync)

    def on_frame(self, msg: can.Message) -> bool:
        """Hand one received frame to the drive it belongs to; True when one took it."""
        return self.on_data(msg.arbitration_id, msg.data, msg.timestamp)

    def on_data(self, can_id: int, data: bytes | bytearray, timestamp_s: float) -> bool:
        """:meth:`on_frame` of a frame given by its CAN-ID, payload and time (s)."""
        if can_id in self._heartbeat_cob_ids:
            self._last_heartbeat_ns[can_id - HEARTBEAT_BASE] = self._now_ns
        i = self._tpdo_axis.get(can_id)
        axes = self.axes
        if i is not None and i < len(axes) and axes[i].on_data(can_id, data, timestamp_s):
            return True  # a TPDO, straight to its axis
        for ax in axes:
            if ax.on_data(can_id, data, timestamp_s):
                return True
        return False

    def receive_cycle(self, time_ns: int) -> None:
        """Collect everything the drives sent; watch their heartbeats."""
        self._now_ns = time_ns
        port = self._port
        if port is not None and self._fast_bus is self.bus:
            while (record := port.recv(0.0)) is not None:
                self.on_data(record[0], record[1], record[2])
        else:
            recv = self.bus.recv
            on_frame = self.on_frame
            while (msg := recv(0.0)) is not None:
                on_frame(msg)
        still = True
        axes = self.axes
        for i in range(len(axes)):
            if not self._still(i, axes[i].actual):
                still = False
                break
        self._still_cycles = self._still_cycles + 1 if still else 0
        if self.heartbeat_timeout_ms:
            self._watch_heartbeats(time_ns)

    def _watch_heartbeats(self, time_ns: int) -> None:
        timeout_ns = self.heartbeat_timeout_ms * 1_000_000
        for ax in self.axes:
            if not ax.produces_heartbeat:
                continue  # the drive has no heartbeat producer (0x1017) to watch
            node = ax.node_id
            last = self._last_heartbeat_ns.setdefault(node, time_ns)  # watched from now on
            if time_ns - last > timeout_ns and node not in self.heartbeats_lost:
                self.heartbeats_lost.append(node)
                self.fault_latched = True
                self.quick_stop(CommissioningError(
                    f"heartbeat of drive node {node} lost: none for {(time_ns - last) * 1e-6:.0f}"
                    f" ms (consumer time {self.heartbeat_timeout_ms} ms); axis quick-stopped"
                ))

    def set_axes(self, axes: list[CyclicAxis]) -> None:
        """Replace the drives' codecs (after a new bring-up), keeping heartbeat watching."""
        self.axes = list(axes)
        if len(self.targets) != len(self.axes):
            self.targets = [0.0] * len(self.axes)
        self._heartbeat_cob_ids = {HEARTBEAT_BASE + a.node_id for a in self.axes}
        self._tpdo_axis = _tpdo_axes(self.axes)
        self._still_anchor_m.clear()

    def _still(self, i: int, actual: AxisActuals) -> bool:
        """Whether drive ``i`` is at standstill: its reported velocity (0x606C) below
        :data:`STANDSTILL_M_S`, or, when it sends none, its position (0x6064) within one
        position unit of where the still stretch began (over the 20 cycles of
        :attr:`stopped`, 5 um of the press brake's encoder in 20 ms: 0.25 mm/s, the finest a
        position-derived speed resolves there)."""
        v = actual.velocity_m_s
        if _isfinite(v):
            return abs(v) < STANDSTILL_M_S
        x = actual.position_m
        if not _isfinite(x):
            return False
        anchor = self._still_anchor_m.get(i)
        if anchor is not None and abs(x - anchor) <= self.axes[i].position_unit_m * (1 + 1e-9):
            return True
        self._still_anchor_m[i] = x  # moved: a new stretch begins here
        return False

    @property
    def stopped(self) -> bool:
        """True when the axis is faulted or quick-stopped and every drive's speed has stayed
        below :data:`STANDSTILL_M_S` for 20 cycles (the structure rings down after the stop
        ramp)."""
        return (self.faulted or self.error is not None) and self._still_cycles >= 20
