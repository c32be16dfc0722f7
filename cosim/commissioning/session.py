"""A commissioning session: the virtual machine, the CNC, the master and the observers.

The session does what a commissioning engineer does at a real axis, through the bus only:

* :meth:`CommissioningSession.configure` — NMT pre-operational, PDO mapping, cycle times
  (0x60C2, 0x1006), mode (0x6060) and gains by SDO, NMT start (:func:`cosim.cnc.bringup.bring_up`);
* :meth:`CommissioningSession.enable` — walk the CiA 402 state machine to Operation enabled
  with cyclic controlwords;
* :meth:`CommissioningSession.sdo_write` — an expedited SDO write inside the lockstep loop
  (gain changes, starting the drive's measuring function);
* :meth:`CommissioningSession.measure` — run the drive's measuring function (a chirp at the
  torque or the velocity setpoint, traced at the drive tick) and fetch its trace;
* :meth:`CommissioningSession.run` — run a setpoint program for a number of cycles.

Everything that happens is recorded: per-cycle signals, the bus trace (``bus.log`` by
python-can's logger, with ``bus.dbc`` beside it and each drive's DCF in ``drives/``,
:mod:`cosim.cnc.bringup_outputs`) and the Rerun recording, which are flushed in chunks and
closed also when a step fails, so the recording keeps everything up to the fault.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
from collections.abc import Callable, Collection, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np

from cosim.cnc.axis_node import Program
from cosim.cnc.bringup import BringUpReport
from cosim.cnc.bringup_outputs import BringUpOutputs
from cosim.cnc.controller import CncController
from cosim.cnc.drive_config import DriveConfig
from cosim.cnc.scenario_drives import cnc_node_for, drive_config_of
from cosim.errors import CommissioningError, ScenarioError
from cosim.machine import VirtualMachine
from cosim.master import LockstepMaster
from cosim.observers import BusTrace, Progress, SignalRecorder
from cosim.rerun_conventions import EMCY_ENTITY
from cosim.rerun_log import BUS_FRAMES_ENTITY, RerunRecorder
from cosim.rerun_observer import RerunObserver
from cosim.scenario import Scenario
from cosim.session_sample import AxisSignals, SessionSample, plant_signal
from drivers.bus import open_bus
from drivers.busload import BusLoadMeter
from drivers.cia402 import OperationMode, State
from drivers.firmware_api import ExcitationPoint
from drivers.measuring import Measurement, MeasurementStatus, Sweep

#: Manufacturer objects of the drive's EDS (drivers/eds/servo_drive.eds).
OBJ_GAINS = 0x2000  # sub 1 Kp, 2 Ki, 3 Ka, 4 Kt, 5 acceleration-feedback gain (s), 6 tau, 7 Kv_pos
OBJ_MEASURING = 0x2100  # sub 1 control, 2 status, 3 type, 4 point, 5 amplitude, 6 f0, 7 f1, 8 T


@dataclass(frozen=True)
class DerivedSignal:
    """A signal the session records each cycle, computed from the axis signals it records.

    Attributes
    ----------
    name : str
        Its entity, e.g. ``/pressbrake/parallelism_deviation``.
    unit : str
        Its unit.
    inputs : tuple of str
        The recorded signals (entities) it is computed from, in the order ``fn`` takes them.
    fn : callable
        ``fn(*inputs) -> float``.
    """

    name: str
    unit: str
    inputs: tuple[str, ...]
    fn: Callable[..., float]


@dataclass
class Timing:
    """Simulated and wall time spent stepping (for the real-time factor)."""

    sim_s: float = 0.0
    wall_s: float = 0.0

    @property
    def realtime_factor(self) -> float:
        """Simulated seconds per wall-clock second."""
        return self.sim_s / self.wall_s if self.wall_s > 0 else math.nan


@dataclass
class Events:
    """Time-stamped messages of the session (bring-up, faults), also logged to Rerun."""

    t_ns: list[int] = field(default_factory=list)
    text: list[str] = field(default_factory=list)
    level: list[str] = field(default_factory=list)


class CommissioningSession:
    """See the module docstring.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario.
    out_dir : Path
        Output folder (created).
    entity : str
        Entity prefix of the axis signals, ``/{machine}/{axis}``.
    blueprint_images : list of str
        Entity paths of the plots that will be logged, for the saved blueprint.
    total_sim_s : float
        Expected simulated time, for the progress bar.
    progress : bool
        Show a progress bar.
    derived : sequence of DerivedSignal
        Further signals recorded each cycle, computed from the axis signals (e.g. the press
        brake's Y1/Y2 parallelism deviation).
    extra_tabs : sequence of rerun.blueprint views or containers
        Tabs of the saved blueprint after the machine type's own
        (:func:`cosim.rerun_layouts.with_tabs`), for what the job logs besides its run.
    recorded : collection of str or None
        For a job that fills only part of the machine type's layout: the entities it logs
        besides the session's own (the signals, their display series, the decoded states,
        the limit lines, the events and the bus). The saved blueprint then keeps only the
        views of these and the session's own (:func:`cosim.rerun_layouts.recorded_views`).
        None (the default): the whole layout.

    Attributes
    ----------
    demand_at : dict of int to callable
        Per drive index, the position demand at a simulation time, ``f(t_s) -> m``: set
        by the experiment that moves the axis. Each cycle the recorder takes the demand at
        the instant the drive latched the actual position it sent (``actual.time_s``), so
        ``position_demand`` and ``position`` are of one instant and ``following_error`` is
        their difference (:func:`following_error`); without an entry both are NaN.
    """

    def __init__(
        self,
        scenario: Scenario,
        out_dir: Path,
        *,
        entity: str,
        blueprint_images: list[str],
        total_sim_s: float,
        progress: bool = True,
        derived: Sequence[DerivedSignal] = (),
        extra_tabs: Sequence[Any] = (),
        recorded: Collection[str] | None = None,
    ) -> None:
        from cosim.rerun_layouts import (  # rerun: not the master
            recorded_views,
            recording_layout,
            with_tabs,
        )

        self.scenario = scenario
        self.out_dir = out_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        self.entity = entity
        self.events = Events()
        self.timing = Timing()
        #: The steps of the job done so far (:meth:`step_done`).
        self.completed: list[str] = []
        self._closers: list = []
        try:
            self.machine = VirtualMachine(scenario)
            self._closers.append(self.machine.close)
            spec = self.machine.spec
            self.cnc_bus = open_bus(spec, preserve_timestamps=True)
            if self.machine.faults is not None:
                # [bus.faults]: the CNC's RPDOs and SYNCs pass the same seeded injector.
                self.cnc_bus = self.machine.faults.wrap(self.cnc_bus, "cnc")
            self._closers.append(self.cnc_bus.shutdown)
            sniffer = open_bus(spec, preserve_timestamps=True)
            self.load = BusLoadMeter(scenario.bus.bitrate)
            log = out_dir / scenario.output.trace if scenario.output.bus_log else None
            self.bus_trace = BusTrace(sniffer, log, [self.load])
            self._closers.append(self.bus_trace.close)
            self.bus_trace.on_start(None)
            self.cnc = cnc_node_for(scenario, self.cnc_bus, [
                self.drive_config(OperationMode.CSV, axis=i)
                for i in range(len(self.machine.drives))
            ])
            self.demand_at: dict[int, Callable[[float], float]] = {}
            self.derived = tuple(derived)
            self.signals = self._signal_sampler()
            self.units = {name: unit for name, unit in self._signal_units().items()}
            observers: list = [self.signals, self.bus_trace]
            self.recorder: RerunRecorder | None = None
            if scenario.output.rerun:
                machine = entity.strip("/").split("/")[0]
                # the machine type's layout: blueprint, display units, limits, states
                layout = with_tabs(recording_layout(
                    scenario, [e for e, _ in self._axis_drives()], blueprint_images
                ), extra_tabs)
                if recorded is not None:
                    names = set(self.units)
                    own = {*names, f"/{machine}/events", BUS_FRAMES_ENTITY,
                           *(d.entity for d in layout.display if d.source in names),
                           *(st for src, st in layout.states.items() if src in names)}
                    layout = recorded_views(layout, [*own, *recorded],
                                            [EMCY_ENTITY, *(lim.entity for lim in layout.limits)])
                self.recorder = RerunRecorder(
                    out_dir / "recording.rrd", app_id=f"feeddrive-{machine}",
                    blueprint=layout.blueprint,
                )
                self._closers.append(self.recorder.close)
                observers.append(RerunObserver(self.recorder, self.signals, self.units,
                                               self.bus_trace, layout=layout))
            self.progress = Progress(total_sim_s, "commissioning", enabled=progress)
            observers.append(self.progress)
            self.master = LockstepMaster(
                self.machine.clock, self.cnc, self.machine.drives, self.machine.plant, observers
            )
            drives = self.machine.drives
            self.controller = CncController(
                self.cnc, self.master, self.cnc_bus,
                serving=lambda i: drives[i].serving(),
                event=self.event,
                fault_text=lambda i: (drives[i].fault_log[-1].message if drives[i].fault_log
                                      else "no fault message"),
                drive_faulted=lambda i: drives[i].state in (State.FAULT,
                                                            State.FAULT_REACTION_ACTIVE),
                outputs=BringUpOutputs.of(scenario, out_dir, self.bus_trace),
            )
            self.master.start()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ set-up helpers

    def _axis_drives(self) -> list[tuple[str, int]]:
        """``(entity, drive index)`` of each axis of the machine: the first (master) drive
        of each distinct ``[[axes]]`` name."""
        machine = self.entity.strip("/").split("/")[0]
        out: list[tuple[str, int]] = []
        for i, ax in enumerate(self.scenario.axes):
            entity = f"/{machine}/{ax.name}"
            if all(e != entity for e, _ in out):
                out.append((entity, i))
        if out and out[0][0] != self.entity:  # the caller's name for the first axis wins
            out[0] = (self.entity, out[0][1])
        return out

    def _signal_units(self) -> dict[str, str]:
        units: dict[str, str] = {}
        for e, _ in self._axis_drives():
            units.update({
                f"{e}/position_demand": "m",
                f"{e}/position": "m",
                f"{e}/position_motor": "m",
                f"{e}/following_error": "m",
                f"{e}/velocity_command": "m/s",
                f"{e}/velocity": "m/s",
                f"{e}/torque": "N m",
                f"{e}/statusword": "",
                f"{e}/plant/table_position": "m",  # table or carriage (the load)
                f"{e}/plant/table_velocity": "m/s",
                f"{e}/plant/motor_velocity": "rad/s",
            })
        for d in self.derived:
            units[d.name] = d.unit
        return units

    def _signal_sampler(self) -> SignalRecorder:
        """The per-cycle signals, in the order of :meth:`_signal_units`: what the CNC
        received (1 kHz TPDO values) and, for reference, the plant's own states (the load
        position and velocity and the motor speed of the machine file's ports)."""
        cnc = self.cnc
        plant = self.machine.plant
        axes = self.scenario.axes
        picks = []
        for _, i in self._axis_drives():
            p = axes[i].ports
            picks.append((i, *(plant.output_index(n) if n else -1
                               for n in (p.x_load, p.v_load, p.omega_m))))
        names = list(self._signal_units())
        derived = [(d.fn, [names.index(n) for n in d.inputs]) for d in self.derived]
        if len(picks) == 1 and not derived:
            _, i_x, i_v, i_w = picks[0]
            if min(i_x, i_v, i_w) < 0:
                raise ScenarioError(f"axes[0] ({axes[0].name}): the recorded plant signals "
                                    "need the x_load, v_load and omega_m ports")
        signals = []
        for i, i_x, i_v, i_w in picks:
            p = axes[i].ports
            signals.append(AxisSignals(i, plant_signal(plant, p.x_load, i_x),
                                       plant_signal(plant, p.v_load, i_v),
                                       plant_signal(plant, p.omega_m, i_w)))
        return SignalRecorder(names, SessionSample(cnc, plant, signals, self.demand_at, derived))

    def step_done(self, what: str) -> None:
        """Note a completed step of the job (an experiment, the analysis): kept in
        :attr:`completed` and in the run folder's ``summary.json`` as the run goes, so an
        interrupted or killed run says what it finished (:func:`cosim.run_folder.step_done`)."""
        from cosim.run_folder import step_done

        self.completed.append(what)
        step_done(self.out_dir, what)
        if self.recorder is not None:  # its span on sim_time, for the recording's move tabs
            self.recorder.note_step(what, self.master.clock.time_ns, self.events.t_ns)

    def event(self, text: str, level: str = "INFO") -> None:
        """Record a session event at the current simulation time."""
        self.events.t_ns.append(self.master.clock.time_ns)
        self.events.text.append(text)
        self.events.level.append(level)

    # ------------------------------------------------------------------ stepping

    def run(self, n_cycles: int, program: Program | None = None, until=None) -> int:
        """Run ``n_cycles`` bus cycles with ``program`` giving the targets.

        Raises
        ------
        CommissioningError
            If the program produced a refused target (the axis was quick-stopped first) or
            the drive faulted.
        """
        sim0, wall0 = self.controller.sim_s, self.controller.wall_s
        try:
            return self.controller.run(n_cycles, program, until)
        finally:
            self.timing.sim_s += self.controller.sim_s - sim0
            self.timing.wall_s += self.controller.wall_s - wall0

    def drive_config(
        self, mode: OperationMode, acc_gain_s: float = 0.0, axis: int = 0
    ) -> DriveConfig:
        """The configuration the session brings drive number ``axis`` (default: the first,
        the master) up with for ``mode`` (the machine file's drive sections and the feed)."""
        return drive_config_of(
            self.scenario, mode, axis, feed_m_per_rev=self.machine.feeds_m[axis],
            acc_gain_s=acc_gain_s,
        )

    def configure(self, mode: OperationMode, acc_gain_s: float = 0.0,
                  modes: Sequence[OperationMode] = ()) -> BringUpReport:
        """Bring the drives up for ``mode`` by SDO (disabling them first if they run), with
        an RPDO for each of ``modes`` too: the other modes the job switches to later. A
        later call in one of them only switches the drives (0x6060,
        :meth:`cosim.cnc.controller.CncController.configure`), and the trace keeps one
        layout (its ``bus.dbc`` decodes all of it).

        Raises
        ------
        CommissioningError
            On an SDO abort (naming object and abort code) or a state that will not leave.
        """
        configs = [self.drive_config(mode, acc_gain_s, axis=i)
                   for i in range(len(self.machine.drives))]
        if modes:
            configs = [dataclasses.replace(c, modes=tuple(modes)) for c in configs]
        return self.controller.configure(configs)

    def enable(self, max_cycles: int = 100) -> int:
        """Walk the drives to Operation enabled; the cycles it took
        (:meth:`cosim.cnc.controller.CncController.enable`, which raises
        :class:`CommissioningError` when they are not enabled after ``max_cycles``)."""
        return self.controller.enable(max_cycles)

    def sdo_write(self, *items: tuple[int, int, float | int], node: int = 0) -> None:
        """Expedited SDO writes ``(index, subindex, value)`` to drive ``node`` within the
        lockstep loop (:meth:`cosim.cnc.controller.CncController.sdo_write`, which raises
        :class:`CommissioningError` naming the object on an abort or a missing answer)."""
        self.controller.sdo_write(*items, node=node)

    def measure(
        self,
        point: ExcitationPoint,
        amplitude: float,
        f_start_Hz: float,
        f_end_Hz: float,
        duration_s: float,
        repeats: int = 1,
        node: int = 0,
        program: Program | None = None,
        sweep: Sweep = Sweep.LINEAR_CHIRP,
    ) -> Measurement:
        """Run the drive's measuring function ``repeats`` times back to back.

        The chirp is configured and started by SDO (0x2100), exactly as a commissioning
        tool does on a real drive; the trace (one sample per drive tick) is then fetched from
        the drive's trace buffer. ``program`` is a setpoint program the CNC runs throughout,
        the SDO transfers included (e.g. a constant velocity in CSV, to measure while the
        axis traverses); None: each drive holds where it is (CSV 0 m/s). ``sweep`` is the
        chirp type (0x2100.3): linear, or exponential (equal time per octave).

        Returns
        -------
        Measurement
            The concatenated sweeps.

        Raises
        ------
        CommissioningError
            If the measuring function aborted (e.g. the drive faulted).
        """
        drive = self.machine.drives[node]
        parts: list[Measurement] = []
        cycle_s = self.master.clock.cycle_ns * 1e-9
        n_cycles = math.ceil(duration_s / cycle_s) + 2
        for _ in range(repeats):
            self.cnc.program = program  # through the SDO cycles too
            try:
                self.sdo_write(
                    (OBJ_MEASURING, 3, int(sweep)),
                    (OBJ_MEASURING, 4, int(point)),
                    (OBJ_MEASURING, 5, amplitude),
                    (OBJ_MEASURING, 6, f_start_Hz),
                    (OBJ_MEASURING, 7, f_end_Hz),
                    (OBJ_MEASURING, 8, duration_s),
                    (OBJ_MEASURING, 1, 1),  # start
                    node=node,
                )
            finally:
                self.cnc.program = None
            self.run(n_cycles, program)
            m = drive.measurement()
            if m.status is not MeasurementStatus.FINISHED:
                raise CommissioningError(f"measuring function ended {m.status.name}")
            parts.append(m)
            self._log_trace(m, node)
        self.last_measurement_parts = parts
        if len(parts) == 1:
            return parts[0]
        first = parts[0]
        return Measurement(
            tick_s=first.tick_s, start_time_ns=first.start_time_ns, point=first.point,
            sweep=first.sweep, amplitude=first.amplitude, f_start_Hz=first.f_start_Hz,
            f_end_Hz=first.f_end_Hz, duration_s=first.duration_s * repeats,
            excitation=np.concatenate([p.excitation for p in parts]),
            signals={k: np.concatenate([p.signals[k] for p in parts]) for k in first.signals},
            status=MeasurementStatus.FINISHED,
        )

    def _log_trace(self, m: Measurement, node: int = 0) -> None:
        entity = [e for e, i in self._axis_drives() if i == node]
        if self.recorder is None or not entity:
            return  # a slave drive's trace is not logged
        tick_ns = self.master.clock.tick_ns
        t = m.start_time_ns + tick_ns * (1 + np.arange(m.n_samples, dtype=np.int64))
        e = entity[0]
        for name, key, unit in (
            ("trace/torque", "torque_Nm", "N m"),
            ("trace/motor_velocity", "omega_m_rad_s", "rad/s"),
            ("trace/table_velocity", "v_load_m_s", "m/s"),
            ("trace/excitation", None, ""),
        ):
            values = m.excitation if key is None else m.signals[key]
            self.recorder.series(f"{e}/{name}", t, values, unit=unit)

    # ------------------------------------------------------------------ closing

    def stop(self, error: BaseException | None = None) -> None:
        """Flush every observer (also after an error) and log the events."""
        self.master.stop(error)
        if self.recorder is not None and self.events.t_ns and not self.recorder.closed:
            machine = self.entity.strip("/").split("/")[0]
            self.recorder.text_log(
                f"/{machine}/events",
                np.asarray(self.events.t_ns, dtype=np.int64),
                self.events.text,
                level=self.events.level,
            )
            self.recorder.flush()

    def close(self) -> None:
        """Close recorder, trace, buses and FMU (idempotent, in reverse order of opening)."""
        while self._closers:
            closer = self._closers.pop()
            with contextlib.suppress(Exception):  # closing must go on
                closer()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
