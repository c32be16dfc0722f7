"""Our CNC's commissioning operations, over any master: in-process or over a real bus.

:class:`CncController` does what the CNC does to its drives, through CAN frames only:

* :meth:`CncController.configure` — SDO bring-up of every drive (PDO mapping, cycle,
  mode, scaling, gains, heartbeats) and NMT start (:func:`cosim.cnc.bringup.bring_up`); a
  drive already brought up with an RPDO for the new mode is only switched to it (0x6060,
  :func:`cosim.cnc.bringup.switch_mode`), and after each bring-up the run's outputs write
  the DBC of its trace and the drives' DCFs (:mod:`cosim.cnc.bringup_outputs`);
* :meth:`CncController.enable` — walk CiA 402 to Operation enabled with cyclic controlwords;
* :meth:`CncController.sdo_write` — expedited SDO writes inside the cyclic exchange;
* :meth:`CncController.run` — run a setpoint program for a number of cycles, and stop the
  axis safely when the program or a drive fails.

The *master* steps the bus cycles: :class:`cosim.master.LockstepMaster` when the virtual
machine runs in this process, :class:`cosim.cnc.bus_master.BusMaster` when the drives are
elsewhere (a ``cosim machine`` process, real drives). The controller cannot tell them apart,
which is what makes an in-process run and a two-process run of the same job identical.
"""

from __future__ import annotations

import contextlib
import dataclasses
import time
from collections.abc import Callable, Sequence
from contextlib import AbstractContextManager
from typing import TYPE_CHECKING, Protocol

import can

from cosim.clock import TickClock
from cosim.cnc.axis_node import CncAxisNode, Program
from cosim.cnc.bringup import BringUpReport, bring_up, switch_mode
from cosim.cnc.cyclic import CyclicAxis
from cosim.cnc.drive_config import DriveConfig
from cosim.errors import CommissioningError, CosimError, OutputWriteError
from drivers.cia402 import State
from drivers.nmt import NmtState

if TYPE_CHECKING:
    from cosim.cnc.bringup_outputs import BringUpOutputs

#: Cycles the controller lets a quick stop or fault reaction run before it reports.
STOP_CYCLES = 2000
#: What a drive switched to another mode keeps: the same node, EDS, DCF and mapping rules.
_SAME_DRIVE = ("node_id", "eds_path", "dcf", "rpdo", "tpdo", "keep_mapping",
               "manufacturer_objects", "cycle_us")


def state_name(state: State | int | None) -> str:
    """A drive state by name (``QUICK_STOP_ACTIVE``), for messages; ``no statusword yet``
    before the first TPDO."""
    if state is None:
        return "no statusword yet"
    try:
        return State(state).name
    except ValueError:
        return f"state {int(state)} (not a CiA 402 state)"


class Stepper(Protocol):
    """What the controller needs of a master (LockstepMaster, BusMaster)."""

    clock: TickClock

    def run_cycles(self, n_cycles: int, until: Callable[[], bool] | None = None) -> int: ...


class CncController:
    """See the module docstring.

    Parameters
    ----------
    cnc : CncAxisNode
        The CNC node the master steps.
    master : Stepper
        Steps the bus cycles.
    bus : can.BusABC
        The CNC's bus (the SDO client of the bring-up runs on it).
    serving : callable, optional
        ``serving(i)`` returns a context manager under which drive ``i`` answers SDO requests
        by itself (an in-process virtual drive's ``serving()``); None when the drives answer
        on their own (another process, real drives).
    event : callable, optional
        ``event(text, level)`` records what happens (bring-up, faults).
    fault_text : callable, optional
        ``fault_text(i)`` describes drive ``i``'s fault beyond its EMCY codes (an in-process
        drive's fault log); default: the EMCY codes only.
    drive_faulted : callable, optional
        ``drive_faulted(i)`` is True when drive ``i`` is faulted by its own account (an
        in-process drive, seen before its next TPDO); default: its last statusword.
    outputs : BringUpOutputs, optional
        Writes the DBC of the run's trace and the drives' DCFs around each bring-up.
    """

    def __init__(
        self,
        cnc: CncAxisNode,
        master: Stepper,
        bus: can.BusABC,
        *,
        serving: Callable[[int], AbstractContextManager[object]] | None = None,
        event: Callable[[str, str], None] | None = None,
        fault_text: Callable[[int], str] | None = None,
        drive_faulted: Callable[[int], bool] | None = None,
        outputs: BringUpOutputs | None = None,
    ) -> None:
        self.cnc = cnc
        self.master = master
        self.bus = bus
        self._serving = serving
        self._event = event or (lambda text, level: None)
        self._fault_text = fault_text
        self._drive_faulted = drive_faulted
        self.outputs = outputs
        self.wall_s = 0.0
        self.sim_s = 0.0
        #: The bring-up report of every drive of the last :meth:`configure`, by node-ID.
        self.reports: dict[int, BringUpReport] = {}

    def event(self, text: str, level: str = "INFO") -> None:
        """Record an event (passed to the ``event`` callback)."""
        self._event(text, level)

    def configure(self, configs: Sequence[DriveConfig], *, timeout_s: float = 2.0
                  ) -> BringUpReport:
        """Bring every drive up by SDO (disabling the axis first if it runs).

        A drive this controller brought up before, whose layout has an RPDO for the new
        mode (a mode of the run it was brought up for) and which is still operational (no
        heartbeat says otherwise), is only switched to the mode: 0x6060 and whatever else
        differs is written (:func:`cosim.cnc.bringup.switch_mode`), no NMT command, no PDO
        parameter. Every other drive gets a full bring-up (:func:`cosim.cnc.bringup.bring_up`).

        Returns
        -------
        BringUpReport
            The last drive's report (all of them: :attr:`reports`).

        Raises
        ------
        CommissioningError
            On an SDO abort (naming object and abort code), a drive that does not answer,
            or a state that will not leave.
        cosim.errors.OutputWriteError
            When the trace's DBC or a DCF cannot be written (a full disk).
        """
        if not configs:
            raise CommissioningError("no drive to configure")
        cnc = self.cnc

        def all_disabled() -> bool:
            return all(a.actual.state in (None, State.SWITCH_ON_DISABLED) for a in cnc.axes)

        if not all_disabled():
            cnc.goal = State.SWITCH_ON_DISABLED
            self.master.run_cycles(50, all_disabled)
        targets = [self._switch_target(i, config) for i, config in enumerate(configs)]
        final = [t if t is not None else c for t, c in zip(targets, configs, strict=True)]
        if self.outputs is not None and any(t is None for t in targets):
            note = self.outputs.before_bringup(final)
            if note:
                self.event(note)
        axes: list[CyclicAxis] = []
        report: BringUpReport | None = None
        reports: list[BringUpReport] = []
        for i, config in enumerate(final):
            serving = self._serving(i) if self._serving else contextlib.nullcontext()
            previous = self.reports.get(config.node_id)
            with serving:
                if targets[i] is not None and previous is not None:
                    report = switch_mode(self.bus, previous, config, timeout_s=timeout_s)
                else:
                    report = bring_up(self.bus, config, timeout_s=timeout_s)
            while self.bus.recv(0.0) is not None:  # SDO answers canopen already consumed
                pass
            self.reports[config.node_id] = report
            reports.append(report)
            axes.append(CyclicAxis(config, rpdo_values=report.rpdo_values,
                                   units=report.units))
            if report.switched:
                objects = ", ".join(f"0x{w.index:04X}" + (f":{w.subindex:02X}" if w.subindex
                                                          else "") for w in report.writes)
                self.event(
                    f"mode switch node {config.node_id}: {config.mode.name} "
                    f"({objects or 'nothing'} written; {report.sdo_transfers} SDO transfers, "
                    f"RPDO{config.rpdo_numbers[config.rpdo_index() or 0]})")
                continue
            modes = ", ".join(m.name for m in config.run_modes) or config.mode.name
            source = f" from {config.dcf.name}" if config.dcf is not None else ""
            self.event(
                f"bring-up node {config.node_id}{source}: {report.sdo_transfers} SDO "
                f"transfers, mode {config.mode.name} (RPDOs for {modes}), NMT operational"
            )
            for text in report.skipped:
                self.event(f"bring-up node {config.node_id}: {text}", "WARN")
        cnc.set_axes(axes)
        cnc.goal = State.OPERATION_ENABLED
        if self.outputs is not None:
            try:
                written = self.outputs.after_bringup(final, reports)
            except OutputWriteError:
                raise
            except CosimError as err:  # the run goes on without that file
                self.event(f"bring-up files not written: {err}", "WARN")
            else:
                if written:
                    self.event(f"bring-up files: {', '.join(written)}")
        assert report is not None
        return report

    def _switch_target(self, i: int, config: DriveConfig) -> DriveConfig | None:
        """``config`` with the modes of drive ``i``'s current layout when a mode switch
        takes the drive there (see :meth:`configure`); None when it needs a bring-up."""
        previous = self.reports.get(config.node_id)
        if previous is None or previous.plan is None or i >= len(self.cnc.axes):
            return None
        if self.cnc.axes[i].nmt_state not in (None, NmtState.OPERATIONAL):
            return None  # reset or stopped since: its configuration is gone
        current = previous.plan.config
        if not {config.mode, *config.modes} <= set(current.run_modes) or any(
                getattr(config, name) != getattr(current, name) for name in _SAME_DRIVE):
            return None
        others = tuple(m for m in (*current.run_modes, *current.unmapped_modes)
                       if m != config.mode)
        try:
            candidate = dataclasses.replace(config, modes=others)
        except CosimError:
            return None
        return candidate if candidate.pdo_layout == current.pdo_layout else None

    def enable(self, max_cycles: int = 100) -> int:
        """Walk every drive to Operation enabled with cyclic controlwords.

        Returns
        -------
        int
            Cycles it took.

        Raises
        ------
        CommissioningError
            If a drive is not enabled after ``max_cycles``.
        """
        cnc = self.cnc
        cnc.goal = State.OPERATION_ENABLED
        cnc.acknowledge_fault()
        n = self.master.run_cycles(max_cycles, lambda: cnc.enabled)
        if not cnc.enabled:
            states = ", ".join(f"node {a.node_id}: {state_name(a.actual.state)}"
                               for a in cnc.axes)
            raise CommissioningError(
                f"drives not Operation enabled after {max_cycles} cycles ({states})"
            )
        self.event(f"Operation enabled after {n} cycles")
        return n

    def sdo_write(self, *items: tuple[int, int, float | int], node: int = 0) -> None:
        """Expedited SDO writes ``(index, subindex, value)`` to drive number ``node`` (0: the
        master), sent in one cycle of the cyclic exchange, in order; waits for every answer.

        Raises
        ------
        CommissioningError
            On an abort (naming the object and the abort code) or a missing answer.
        """
        axis = self.cnc.axes[node]
        n_before = len(axis.sdo_responses)
        for index, subindex, value in items:
            self.cnc.queue(axis.sdo_write_frame(index, subindex, value))
        self.master.run_cycles(20, lambda: len(axis.sdo_responses) >= n_before + len(items))
        answers = axis.sdo_responses[n_before:]
        if len(answers) < len(items):
            index, subindex, value = items[len(answers)]
            raise CommissioningError(
                f"no SDO answer from node {axis.node_id} for 0x{index:04X}:{subindex:02X} = "
                f"{value!r}"
            )
        for (index, subindex, value), answer in zip(items, answers, strict=False):
            if answer.abort_code:
                raise CommissioningError(
                    f"SDO write 0x{index:04X}:{subindex:02X} = {value!r} to node "
                    f"{axis.node_id} aborted with 0x{answer.abort_code:08X}"
                )

    def run(self, n_cycles: int, program: Program | None = None,
            until: Callable[[], bool] | None = None) -> int:
        """Run ``n_cycles`` bus cycles with ``program`` giving the targets.

        Returns
        -------
        int
            Cycles run.

        Raises
        ------
        CommissioningError
            If the program produced a refused target, a drive's heartbeat was lost, or a
            drive faulted; the program ends in the cycle it happened, and the axis is
            brought to a stop first (and recorded).
        """
        cnc = self.cnc
        cnc.program = program

        def ended() -> bool:
            return (cnc.error is not None or cnc.fault_latched
                    or (until is not None and until()))

        t0 = time.perf_counter()
        sim0 = self.master.clock.time_ns
        try:
            n = self.master.run_cycles(n_cycles, ended)
        finally:
            cnc.program = None
            self.wall_s += time.perf_counter() - t0
            self.sim_s += (self.master.clock.time_ns - sim0) * 1e-9
        self.check_axis()
        return n

    def check_axis(self) -> None:
        """Raise when the axis has a refused target, a lost drive or a drive fault, after
        running the stop (at most :data:`STOP_CYCLES` cycles) so the recording shows it.

        Raises
        ------
        CommissioningError
            Naming the target, the lost node, or the faulted node and its EMCY codes.
        """
        cnc = self.cnc
        if cnc.error is not None:
            err = cnc.error
            self.master.run_cycles(STOP_CYCLES, lambda: cnc.stopped)
            self.event(f"axis stopped: {err}", "ERROR")
            raise err
        for i, axis in enumerate(cnc.axes):
            if axis.faulted or (self._drive_faulted is not None and self._drive_faulted(i)):
                self.master.run_cycles(
                    STOP_CYCLES, lambda: cnc.faulted and all(
                        a.actual.state is not State.FAULT_REACTION_ACTIVE for a in cnc.axes))
                codes = ", ".join(f"0x{m.code:04X}" for m in axis.emcy) or "none received"
                text = self._fault_text(i) if self._fault_text else "drive fault"
                self.event(f"drive fault: {text} (EMCY {codes})", "ERROR")
                raise CommissioningError(
                    f"drive node {axis.node_id} faulted: {text} (EMCY {codes})"
                )

