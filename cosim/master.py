"""The fixed-step multi-rate co-simulation master (lockstep).

One bus cycle (docs/architecture.md "One bus cycle"):

1. the CNC reads the actual values received last cycle, computes its position loop and
   sends one RPDO per axis, then SYNC (:meth:`CncNode.send_cycle`);
2. each drive node is polled (:meth:`DriveNode.poll`): on SYNC it sends its TPDOs with the
   values latched at SYNC and takes the new targets;
3. the plant (with the drive firmware inside, or stepped per drive tick from Python) is
   stepped one bus cycle, ``ticks_per_cycle`` drive ticks (:meth:`PlantNode.step_cycle`);
4. each drive checks its faults (:meth:`DriveNode.after_cycle`);
5. the CNC collects the TPDOs (:meth:`CncNode.receive_cycle`);
6. the observers are called (recording, Rerun, progress, bus trace). The master knows
   nothing of what they do; it never imports rerun.

The nodes are polled in a fixed order from one thread, with no sleep, so the run is a pure
function of the scenario and the seed. Time is the integer :class:`~cosim.clock.TickClock`.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

from cosim.clock import TickClock
from cosim.errors import CosimError
from cosim.realtime import RealtimePacer


class CncNode(Protocol):
    """The controller side of the bus, as the master drives it."""

    def send_cycle(self, time_ns: int) -> None:
        """Compute and send this cycle's RPDOs and the SYNC."""

    def receive_cycle(self, time_ns: int) -> None:
        """Collect the TPDOs the drives answered with."""


class DriveNode(Protocol):
    """A drive on the bus (virtual CiA 402 drive)."""

    def poll(self, time_ns: int) -> bool:
        """Handle pending frames; True when a SYNC arrived (the plant must be stepped)."""

    def after_cycle(self, time_ns: int) -> None:
        """Check faults and capture the trace after the plant step."""


class PlantNode(Protocol):
    """The plant FMU (with its drive firmware), stepped by the master."""

    def step_cycle(self) -> None:
        """Advance one bus cycle."""


class CycleObserver(Protocol):
    """Called by the master; never changes the simulation.

    Lifecycle: :meth:`on_start` once, :meth:`on_cycle` after every bus cycle, and
    :meth:`on_stop` once, also when the run fails (``error`` is then the exception) so that
    recordings are kept.
    """

    def on_start(self, master: CycleLoop) -> None: ...

    def on_cycle(self, master: CycleLoop) -> None: ...

    def on_stop(self, master: CycleLoop, error: BaseException | None) -> None: ...


class CycleLoop:
    """The cycle loop shared by the masters: observers, :meth:`run_cycles`, :meth:`stop`.

    A subclass sets ``clock`` and ``observers`` and implements :meth:`step` (one bus cycle).
    """

    clock: TickClock
    observers: list[CycleObserver]
    _started: bool = False

    def step(self) -> None:
        """Run exactly one bus cycle."""
        raise NotImplementedError

    def start(self) -> None:
        """Call the observers' ``on_start``; done automatically by :meth:`run_cycles`."""
        if not self._started:
            self._started = True
            for obs in self.observers:
                obs.on_start(self)

    def run_cycles(self, n_cycles: int, until: Callable[[], bool] | None = None) -> int:
        """Run up to ``n_cycles`` bus cycles, stopping early when ``until()`` is true.

        Returns
        -------
        int
            The number of cycles run.
        """
        if n_cycles < 0:
            raise CosimError(f"n_cycles = {n_cycles} must be >= 0")
        self.start()
        for i in range(n_cycles):
            self.step()
            if until is not None and until():
                return i + 1
        return n_cycles

    def stop(self, error: BaseException | None = None) -> None:
        """Call every observer's ``on_stop`` (all of them, even if one raises)."""
        first: BaseException | None = None
        for obs in self.observers:
            try:
                obs.on_stop(self, error)
            except BaseException as err:  # noqa: BLE001 - stop the others, re-raise the first
                first = first or err
        self._started = False
        if first is not None:
            raise first


class LockstepMaster(CycleLoop):
    """Steps CNC, drives and plant cycle by cycle in a fixed order.

    Parameters
    ----------
    clock : TickClock
        The simulation clock (drive tick and bus cycle).
    cnc : CncNode
        The controller.
    drives : sequence of DriveNode
        Drive nodes, polled in this order.
    plant : PlantNode
        The plant stepper.
    observers : sequence of CycleObserver
        Recording, visualisation and progress.
    pacer : RealtimePacer, optional
        Real-time mode: start each cycle at its deadline on the wall clock.
    """

    def __init__(
        self,
        clock: TickClock,
        cnc: CncNode,
        drives: Sequence[DriveNode],
        plant: PlantNode,
        observers: Sequence[CycleObserver] = (),
        pacer: RealtimePacer | None = None,
    ) -> None:
        self.clock = clock
        self.cnc = cnc
        self.drives = list(drives)
        self.plant = plant
        self.observers = list(observers)
        self._started = False
        self.missed_syncs = 0
        self.pacer = pacer

    def step(self) -> None:
        """Run exactly one bus cycle (steps 1–6 of the module docstring)."""
        if self.pacer is not None:
            self.pacer.wait()
        t_ns = self.clock.time_ns
        self.cnc.send_cycle(t_ns)
        synced = False
        for drive in self.drives:
            synced = drive.poll(t_ns) or synced
        if not synced:
            # No drive saw the SYNC (lost frame, drive not operational on the bus): the
            # plant still runs its cycle with the firmware holding its last command.
            self.missed_syncs += 1
        self.plant.step_cycle()
        self.clock.advance_cycle()
        t_end = self.clock.time_ns
        for drive in self.drives:
            drive.after_cycle(t_end)
        self.cnc.receive_cycle(t_end)
        for obs in self.observers:
            obs.on_cycle(self)
