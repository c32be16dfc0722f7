"""The CNC-side master for drives that are not in this process: lockstep or real time.

When the virtual machine runs in another process (``cosim machine``), or the drives are
real, our CNC steps the bus cycle alone. One cycle of :class:`BusMaster`:

1. (real time) wait for the cycle's deadline on the wall clock (:class:`RealtimePacer`);
2. the CNC sends its RPDOs, queued SDO requests, its heartbeat and the SYNC
   (:meth:`CncAxisNode.send_cycle`);
3. it waits for every TPDO the drives owe for that SYNC (the configured TPDOs of every
   drive), handing each received frame to the CNC node as it arrives;
4. the clock advances one cycle and the CNC collects the rest (:meth:`receive_cycle`);
5. the observers are called.

**Lockstep** (no pacer): the TPDO wait blocks up to ``tpdo_timeout_s``. The drives answer a
SYNC with the values latched at that SYNC and only then step, so the CNC sees exactly what
it sees in an in-process :class:`~cosim.master.LockstepMaster` run: the two runs are
bit-identical. A drive that does not answer within the time-out stops the run with a
:class:`~cosim.errors.CommissioningError` naming the node and the SYNC.

**Real time** (a pacer): the wait ends at the next cycle's deadline. A missing TPDO is then
counted in :attr:`BusMaster.late_cycles` and the CNC goes on with the values it has, as a
real CNC does; a drive that stays silent is caught by the CNC's heartbeat consumer
(``cnc.drive_heartbeat_timeout_ms``), which quick-stops the axis.

A frame that arrives after its cycle is not lost: the CNC consumes it in the next cycle.
EMCY frames that a drive sends after its plant step (a fault found in that cycle) therefore
reach the CNC one cycle later than in-process; statuswords, and so every reaction of the
CNC, arrive in the same cycle in both cases.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import can

from cosim.clock import TickClock
from cosim.cnc.axis_node import CncAxisNode
from cosim.errors import CosimError, DriveSilentError
from cosim.master import CycleLoop, CycleObserver
from cosim.realtime import RealtimePacer


class BusMaster(CycleLoop):
    """Steps our CNC against drives on a bus (see the module docstring).

    Parameters
    ----------
    clock : TickClock
        The simulation clock (advanced one bus cycle per step).
    cnc : CncAxisNode
        Our CNC node.
    bus : can.BusABC
        The CNC's bus handle (the same one the CNC node sends on).
    observers : sequence of CycleObserver
        Called after every cycle, with this master.
    pacer : RealtimePacer, optional
        Real-time mode: pace the cycles to the wall clock.
    tpdo_timeout_s : float
        Lockstep: how long to wait for a SYNC's TPDOs, s of wall time.

    Attributes
    ----------
    late_cycles : int
        Cycles whose TPDOs did not all arrive before the deadline (real time).
    missing_tpdos : int
        TPDOs missing at those deadlines, in all.
    """

    def __init__(
        self,
        clock: TickClock,
        cnc: CncAxisNode,
        bus: can.BusABC,
        observers: Sequence[CycleObserver] = (),
        *,
        pacer: RealtimePacer | None = None,
        tpdo_timeout_s: float = 2.0,
    ) -> None:
        if not tpdo_timeout_s > 0:
            raise CosimError(f"tpdo_timeout_s = {tpdo_timeout_s!r} must be > 0")
        self.clock = clock
        self.cnc = cnc
        self.bus = bus
        self.observers = list(observers)
        self.pacer = pacer
        self.tpdo_timeout_s = tpdo_timeout_s
        self.late_cycles = 0
        self.missing_tpdos = 0
        self._started = False

    def _expected(self) -> list[tuple[int, int]]:
        """(TPDOs owed per SYNC, TPDOs received so far) of every drive of the axis."""
        return [(len(a.config.tpdos), a.actual.tpdos_received) for a in self.cnc.axes]

    def step(self) -> None:
        """Run exactly one bus cycle (steps 1–5 of the module docstring).

        Raises
        ------
        cosim.errors.DriveSilentError
            Lockstep: a drive sent not all its TPDOs within ``tpdo_timeout_s``.
        """
        pacer = self.pacer
        if pacer is not None:
            pacer.wait()
        t_ns = self.clock.time_ns
        cnc = self.cnc
        before = self._expected()
        cnc.send_cycle(t_ns)
        if pacer is not None:
            deadline = time.monotonic() + 0.9 * self.clock.cycle_ns * 1e-9
        else:
            deadline = time.monotonic() + self.tpdo_timeout_s
        missing = self._await_tpdos(before, deadline)
        if any(missing):
            if pacer is None:
                nodes = ", ".join(str(a.node_id) for a, m in zip(cnc.axes, missing,
                                                                  strict=True) if m)
                raise DriveSilentError(
                    f"drive node(s) {nodes} sent {sum(missing)} TPDO(s) too few within "
                    f"{self.tpdo_timeout_s:g} s of the SYNC at t = {t_ns * 1e-9:.3f} s: "
                    "is the machine running on this bus?"
                )
            self.late_cycles += 1
            self.missing_tpdos += sum(missing)
        self.clock.advance_cycle()
        cnc.receive_cycle(self.clock.time_ns)
        for obs in self.observers:
            obs.on_cycle(self)

    def _await_tpdos(self, before: list[tuple[int, int]], deadline: float) -> list[int]:
        """Hand frames to the CNC until every drive sent its TPDOs; return what is missing
        per drive (all zero when complete)."""
        axes = self.cnc.axes
        recv = self.bus.recv
        on_frame = self.cnc.on_frame

        def missing() -> list[int]:
            return [max(0, n - (a.actual.tpdos_received - got))
                    for a, (n, got) in zip(axes, before, strict=True)]

        short = missing()
        while any(short):
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                break
            msg = recv(remaining)
            if msg is None:
                break
            on_frame(msg)
            short = missing()
        return short
