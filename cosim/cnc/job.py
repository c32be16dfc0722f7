"""``cosim cnc``: our CNC's job on the drives of a scenario, wherever those drives are.

The job is what a CNC does at a commissioned axis, through the bus only:

1. bring every drive of the scenario up by SDO (node IDs, EDS/DCF, PDO mapping, scaling,
   heartbeats from the scenario's ``[drive]`` and ``[cnc]`` sections), NMT start;
2. enable them through CiA 402 (a rack-and-pinion master also gets its preload M_T by SDO);
3. run point-to-point moves under the CNC position loop (``[experiments.move]``: a
   jerk-limited profile, P loop with velocity feed-forward, CSV), forward and back, for
   ``moves`` moves or until ``duration_s`` of simulated time;
4. record what the CNC sees (demand, actual positions, following error, velocity, torque,
   statusword; per cycle), the bus trace, and write ``summary.json``, ``signals.arrow``
   (streamed block by block as the run goes, :mod:`cosim.signals`) and, if enabled,
   ``recording.rrd``; after the bring-up the DBC of the trace (``bus.dbc``) and each
   drive's DCF (``drives/``, :mod:`cosim.cnc.bringup_outputs`). A drive given a DCF
   (``axes[i].dcf``, ``cosim cnc --dcf``) is brought up with exactly its values.

The Rerun recording has every axis under its machine-file name (``/{machine}/{axis}/...``:
the signals of the first drive of each ``[[axes]]`` name; the demand and the following error
of the axis the program moves; the positions and torques of further drives of one axis as
``position_node<N>``, ``torque_node<N>``). Its ``velocity`` is the drive's 0x606C where the
drive sends it, else the difference of the actual positions it sent over their latch times
(named so in the legend). A run in lockstep also records the bus frames and the EMCY
telegrams, as ``cosim run`` does; a real-time run does not (formatting them would hold a
cycle up). The signals file keeps its own columns (:data:`SIGNALS`), whatever the recording.

Where the drives are is the caller's choice:

* ``in_process=True``: a :class:`~cosim.machine.VirtualMachine` of the scenario in this
  process, stepped by :class:`~cosim.master.LockstepMaster` (the reference run);
* otherwise the drives answer on ``bus.spec`` (a ``cosim machine`` process on
  ``socketcan:vcan0``, or real drives), stepped by :class:`~cosim.cnc.bus_master.BusMaster`.

In lockstep both give bit-identical signals for the same scenario and seed. With
``realtime=True`` the cycles are paced to the wall clock and the timing is reported.
A fault (a refused target, a drive fault, a lost heartbeat, a drive that does not answer)
stops the axis, keeps the recording up to the fault and is reported in the summary.
"""

from __future__ import annotations

import gc
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Self

import numpy as np

from cosim.cnc.axis_node import CncAxisNode
from cosim.cnc.bringup_outputs import BringUpOutputs
from cosim.cnc.bus_master import BusMaster
from cosim.cnc.controller import CncController
from cosim.cnc.cyclic import AxisActuals
from cosim.cnc.drive_config import DriveConfig
from cosim.cnc.plan import CncPlan, CncProgram, ReversingMoves
from cosim.cnc.position_loop import following_error
from cosim.cnc.scenario_drives import cnc_node_for, drive_config_of, feed_constants_of
from cosim.errors import CommissioningError, CosimError, OutputWriteError, ScenarioError
from cosim.master import CycleLoop, LockstepMaster
from cosim.observers import BusTrace, Progress, SignalRecorder
from cosim.realtime import RealtimePacer
from cosim.run_folder import write_summary
from cosim.scenario import Scenario
from cosim.signals import SIGNALS_FILE, SignalData, SignalWriter, read_signals
from drivers import compiled
from drivers.bus import BusSpec, open_bus
from drivers.busload import BusLoadMeter
from drivers.cia402 import OperationMode

if TYPE_CHECKING:
    from cosim.rerun_log import RerunRecorder

#: Signals the CNC records each cycle (suffix, unit), for the master drive of the axis.
SIGNALS: tuple[tuple[str, str], ...] = (
    ("position_demand", "m"),
    ("position", "m"),
    ("position_motor", "m"),
    ("following_error", "m"),
    ("velocity_command", "m/s"),
    ("velocity", "m/s"),
    ("torque", "N m"),
    ("statusword", ""),
)


@dataclass
class CncJobResult:
    """What a CNC job leaves behind (also written to its output folder).

    The job keeps no signals in memory, whatever its length: :attr:`t_ns` and
    :attr:`signals` are read back from ``signals.arrow`` on first use (bit for bit as
    recorded), and then kept by this result.

    Attributes
    ----------
    summary : dict
        ``summary.json``.
    out_dir : pathlib.Path
        The output folder holding the signals file.
    stamp : tuple of int, optional
        ``(inode, size, mtime_ns)`` of the file when the job closed it: a later run in the
        same folder replaces the file, and reading this result's signals then raises
        rather than return that run's.
    """

    summary: dict[str, Any]
    out_dir: Path
    stamp: tuple[int, int, int] | None = None
    _data: SignalData | None = field(default=None, init=False, repr=False, compare=False)

    def _read(self) -> SignalData:
        if self._data is None:
            path = self.out_dir / SIGNALS_FILE
            if self.stamp is not None and _stamp(path) != self.stamp:
                raise CosimError(f"{path} was replaced after this job (by a later run in the "
                                 "same folder?); its signals are no longer on disk")
            self._data = read_signals(path)
        return self._data

    @property
    def t_ns(self) -> np.ndarray:
        """Time of each recorded cycle, ns."""
        return self._read().t_ns

    @property
    def signals(self) -> dict[str, np.ndarray]:
        """The recorded signals by name (see :data:`SIGNALS`; positions and torques of
        further drives as ``position_node<N>``, ``torque_node<N>``)."""
        return self._read().signals

    @property
    def ok(self) -> bool:
        """True when the job ended without a fault or error."""
        return self.summary.get("error") is None

    @property
    def stopped_by_error(self) -> bool:
        """True when the job could not go on (the bring-up failed, or a drive stopped
        answering), as opposed to an axis stopped by a fault reaction (a drive fault, a lost
        heartbeat, a refused target, the parallelism watch)."""
        return (self.summary.get("error_stage") in ("set-up", "bring-up")
                or self.summary.get("error_kind") == "DriveSilentError")

    def text_summary(self) -> str:
        """A few lines for the console."""
        s = self.summary

        def fig(key: str, fmt: str, scale: float = 1.0, unit: str = "") -> str:
            v = s.get(key)  # null in summary.json when there is no such figure
            if v is None:
                note = s.get(key.removesuffix("_m") + "_note")
                return "n/a" + (f" ({note})" if note else "")
            return f"{v * scale:{fmt}}{unit}"

        lines = [
            (f"{s['machine']} over {s['bus']} ({s['stepping']}): {s['cycles']} cycles, "
             f"{s['simulated_time_s']:.3f} s simulated at a real-time factor of "
             f"{fig('realtime_factor', '.1f')}"),
            (f"moves: {s['moves_done']}, max |following error| "
             f"{fig('max_following_error_m', '.2f', 1e6, ' µm')}, end error "
             f"{fig('final_position_error_m', '+.2f', 1e6, ' µm')}"),
        ]
        if s.get("realtime"):
            rt = s["realtime"]
            lines.append(
                f"real-time: start jitter median {rt['jitter_median_us']:.1f} µs, p99 "
                f"{rt['jitter_p99_us']:.1f} µs, max {rt['jitter_max_us']:.1f} µs, "
                f"{rt['overruns']} overrun(s), {s['late_cycles']} cycle(s) with late TPDOs"
            )
        if s.get("error"):
            lines.append(f"STOPPED: {s['error']}")
        return "\n".join(lines)


def _stamp(path: Path) -> tuple[int, int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return st.st_ino, st.st_size, st.st_mtime_ns


def _check(scenario: Scenario, plan: CncPlan, moves: int, duration_s: float | None) -> None:
    plan.check(scenario)
    if moves < 1:
        raise ScenarioError(f"moves = {moves!r} must be >= 1")
    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise ScenarioError(f"duration_s = {duration_s!r} must be a positive number of seconds")


class CncJob:
    """One run of the job (see the module docstring); use :func:`run_cnc_job`.

    Parameters
    ----------
    scenario : Scenario
        The scenario (drives, move, bus, output).
    out_dir : Path
        Output folder (created).
    in_process : bool
        Serve the scenario's virtual machine in this process (lockstep reference).
    realtime : bool
        Pace the cycles to the wall clock.
    progress : bool
        Show a progress bar.
    plan : CncPlan, optional
        What the job does on this machine type (default :class:`CncPlan`: CSV moves);
        :func:`cosim.machines.machine_type` gives each type's.
    """

    def __init__(self, scenario: Scenario, out_dir: Path, *, in_process: bool = False,
                 realtime: bool = False, progress: bool = False,
                 plan: CncPlan | None = None) -> None:
        from cosim.machine import bus_spec_of, scenario_clock

        self.plan = plan or CncPlan()
        self.scenario = scenario
        self.out_dir = out_dir
        out_dir.mkdir(parents=True, exist_ok=True)
        self.in_process = in_process
        self.realtime = realtime
        self.spec: BusSpec = bus_spec_of(scenario)
        self._closers: list = []
        self.events: list[tuple[int, str, str]] = []
        self.machine = None
        self.stage = "set-up"
        clock = scenario_clock(scenario)
        try:
            if in_process:
                from cosim.machine import VirtualMachine

                self.machine = VirtualMachine(scenario, self.spec)
                self._closers.append(self.machine.close)
                self._feeds_m = self.machine.feeds_m
            else:
                self._feeds_m = feed_constants_of(scenario)
            self._acc_gain_s = self.plan.acc_gain_s(scenario)
            self.mode = self.plan.mode_for(scenario)
            self._scale_feedback = scenario.experiments.move.position_feedback == "scale"
            self.configs = self.configs_for(self.mode)
            self.bus = open_bus(self.spec, preserve_timestamps=True)
            self._closers.append(self.bus.shutdown)
            self.load = BusLoadMeter(scenario.bus.bitrate)
            out = scenario.output
            trace_file = out_dir / out.trace if out.bus_log else None
            # The frames are kept for the recording of a lockstep run only (see the module
            # docstring); the trace sees the same frames either way.
            self.trace = BusTrace(open_bus(self.spec, preserve_timestamps=True), trace_file,
                                  [self.load], keep_frames=out.rerun and not realtime)
            self._closers.append(self.trace.close)
            self.cnc: CncAxisNode = cnc_node_for(scenario, self.bus, self.configs)
            self.program: CncProgram | None = None
            entity = f"/{scenario.machine.name}/{scenario.axes[0].name}"
            extra = [(f"{q}_node{c.node_id}", u) for c in self.configs[1:]
                     for q, u in (("position", "m"), ("torque", "N m"))]
            self.units = {f"{entity}/{n}": u for n, u in (*SIGNALS, *extra)}
            self.names = list(self.units)
            # Streamed: each block of samples goes to signals.arrow (and to the Rerun
            # recording) as it fills, and the recorder reuses it (flat memory).
            self.signals = SignalRecorder(self.names, self._sample, keep=False)
            self.signal_file = SignalWriter(
                out_dir, [n.rsplit("/", 1)[-1] for n in self.names],
                {n.rsplit("/", 1)[-1]: u for n, u in self.units.items()},
                metadata={"machine": scenario.machine.name, "entity": entity,
                          "bus_cycle_ns": str(clock.cycle_ns)},
            )
            self._closers.append(self.signal_file.close)
            self.signals.add_listener(self.signal_file.write)
            observers: list = [self.signals, self.trace]
            self.recorder: RerunRecorder | None = None
            if out.rerun:
                observers += self._rerun_observers(entity)
            self.pacer = (RealtimePacer(clock.cycle_ns,
                                        spin_ns=scenario.timing.realtime_spin_us * 1000)
                          if realtime else None)
            observers.append(Progress(0.0, "cnc", enabled=progress))
            self.master: CycleLoop
            if self.machine is not None:
                self.master = LockstepMaster(clock, self.cnc, self.machine.drives,
                                             self.machine.plant, observers, pacer=self.pacer)
                drives = self.machine.drives
                serving = lambda i: drives[i].serving()
            else:
                self.cnc.stamp_tpdos_with_sync = True
                self.master = BusMaster(clock, self.cnc, self.bus, observers, pacer=self.pacer,
                                        tpdo_timeout_s=scenario.cnc.tpdo_timeout_ms * 1e-3)
                serving = None
            self.controller = CncController(
                self.cnc, self.master, self.bus, serving=serving, event=self.event,
                outputs=BringUpOutputs.of(scenario, out_dir, self.trace))
            self.trace.on_start(None)
        except BaseException:
            self.close()
            raise

    def _rerun_observers(self, entity: str) -> list[object]:
        """The observers of the job's Rerun recording: a sampler of every axis's signals
        for it (:meth:`_rerun_sampler`) and the Rerun observer that logs them, under the
        machine type's layout of every axis, with only the views of what the job records
        (its signals, their display series, the decoded drive states, the job's events and,
        in lockstep, the bus frames; the limit lines and EMCY beside them), and a tab of the
        positions and torques of every drive of an axis that has several."""
        from cosim.rerun_conventions import BUS_FRAMES_ENTITY, EMCY_ENTITY
        from cosim.rerun_layouts import recorded_views, recording_layout, with_tabs
        from cosim.rerun_log import RerunRecorder
        from cosim.rerun_observer import RerunObserver

        machine = self.scenario.machine.name
        names, sample, legend = self._rerun_sampler(entity)
        axes = list(dict.fromkeys(n.rsplit("/", 1)[0] for n in names))
        si = dict(SIGNALS)
        units = {n: si[n.rsplit("/", 1)[-1].split("_node")[0]] for n in names}
        layout = recording_layout(self.scenario, axes, [])
        recorded = {
            *names, f"/{machine}/events",
            *(d.entity for d in layout.display if d.source in names),
            *(state for source, state in layout.states.items() if source in names),
            *((BUS_FRAMES_ENTITY,) if self.trace.kept is not None else ()),
        }
        layout = recorded_views(layout, recorded,
                                [EMCY_ENTITY, *(lim.entity for lim in layout.limits)])
        several = {a: [n for n in names if n.startswith(f"{a}/position_node")] for a in axes}
        several = {a: v for a, v in several.items() if v}
        if several:  # the other drives of an axis: no view of the machine type shows them
            import rerun.blueprint as rrb

            def plot(a: str, title: str, quantity: str) -> rrb.TimeSeriesView:
                label = "" if len(several) == 1 else f"{a.rsplit('/', 1)[-1].upper()} "
                nodes = [n.rsplit("_node", 1)[-1] for n in several[a]]
                return rrb.TimeSeriesView(
                    origin="/", name=f"{label}{title}",
                    contents=[f"{a}/{quantity}", *(f"{a}/{quantity}_node{k}" for k in nodes)],
                    axis_x=rrb.TimeAxis(link="LinkToGlobal"),
                    plot_legend=rrb.PlotLegend(corner="LeftTop", visible=True))

            layout = with_tabs(layout, [rrb.Vertical(
                *(p for a in several for p in (plot(a, "position, every drive", "position"),
                                               plot(a, "torque, every drive", "torque"))),
                name="drives")])
        recorder = RerunRecorder(self.out_dir / "recording.rrd",
                                 app_id=f"feeddrive-{machine}-cnc", blueprint=layout.blueprint)
        self.recorder = recorder
        self._closers.append(recorder.close)
        signals = SignalRecorder(names, sample, keep=False)
        return [signals, RerunObserver(recorder, signals, units, self.trace, layout=layout,
                                       names=legend)]

    def _rerun_sampler(self, entity: str
                       ) -> tuple[list[str], Callable[[], tuple[float, ...]], dict[str, str]]:
        """The signals of the Rerun recording, each cycle: per axis (the first drive of each
        ``[[axes]]`` name, the first axis as ``entity``) its position, motor position,
        velocity command, velocity, torque and statusword, the first axis also its demand
        and following error (the values :meth:`_sample` takes, bit for bit); per further
        drive of an axis its position and torque (``position_node<N>``, ``torque_node<N>``).

        Returns
        -------
        names : list of str
            The entities, in the order of the sampled values.
        sample : callable
            ``sample() -> values`` of one cycle.
        legend : dict of str to str
            Legend names, filled as the run goes: a ``velocity`` derived from the positions.
        """
        machine = self.scenario.machine.name
        first: dict[str, int] = {}  # axis entity -> its first drive
        further: list[tuple[str, int]] = []  # (axis entity, drive) of the other drives
        for i, ax in enumerate(self.scenario.axes[:len(self.configs)]):
            e = entity if i == 0 else f"/{machine}/{ax.name}"
            if e in first:
                further.append((e, i))
            else:
                first[e] = i
        own = ("position", "position_motor", "velocity_command", "velocity", "torque",
               "statusword")
        names: list[str] = []
        for e, i in first.items():
            names += [f"{e}/{q}" for q in (q for q, _ in SIGNALS)
                      if i == 0 or q in own]
        names += [f"{e}/{q}_node{self.configs[i].node_id}"
                  for e, i in further for q in ("position", "torque")]
        legend: dict[str, str] = {}
        derived = {i: f"{e}/velocity" for e, i in first.items()}
        last = {i: (math.nan, math.nan, math.nan) for i in derived}  # (t, x, v)
        cnc = self.cnc
        nan = math.nan
        csv = self.mode is OperationMode.CSV
        scale = self._scale_feedback

        def velocity(i: int, a: AxisActuals, x: float) -> float:
            """The drive's velocity, else the slope of its actual positions over their
            latch times (the cycle's time where the drive sends none)."""
            v = a.velocity_m_s
            if not math.isnan(v) or math.isnan(x):
                return v
            t = a.time_s if math.isfinite(a.time_s) else self.master.clock.time_ns * 1e-9
            t0, x0, v0 = last[i]
            if t == t0:  # no new position: the last slope
                return v0
            v = (x - x0) / (t - t0) if math.isfinite(t0) else nan
            last[i] = (t, x, v)
            if not math.isnan(v) and derived[i] not in legend:
                legend[derived[i]] = "velocity (Δ actual position / Δt)"
            return v

        def sample() -> tuple[float, ...]:
            prog = self.program
            out: list[float] = []
            for i in first.values():
                ax = cnc.axes[i]
                a = ax.actual
                x = a.feedback_position_m if scale else a.position_m
                target = cnc.target if i == 0 else cnc.targets[i]
                v_cmd = target if csv else nan
                if i == 0:  # as _sample: the demand at the latch instant of the position
                    demand = prog.demand_at(a.time_s) if prog is not None and \
                        cnc.program is prog else nan
                    out += (demand, x, a.position_m, following_error(demand, x), v_cmd,
                            velocity(i, a, x), a.torque_Nm, float(a.statusword or 0))
                else:
                    out += (x, a.position_m, v_cmd, velocity(i, a, x), a.torque_Nm,
                            float(a.statusword or 0))
            for _, i in further:
                a = cnc.axes[i].actual
                out += (a.position_m, a.torque_Nm)
            return tuple(out)

        return names, sample, legend

    def event(self, text: str, level: str = "INFO") -> None:
        """Record a job event at the current simulation time."""
        self.events.append((self.master.clock.time_ns, text, level))

    def _sample(self) -> tuple[float, ...]:
        cnc = self.cnc
        a = cnc.axes[0].actual
        prog = self.program
        # The demand at the instant the drive latched the position just received: so the
        # difference is the following error of that instant (the loop's own error lags a cycle).
        demand = prog.demand_at(a.time_s) if prog is not None and cnc.program is prog \
            else math.nan
        x = a.feedback_position_m if self._scale_feedback else a.position_m
        v_cmd = cnc.target if self.mode is OperationMode.CSV else math.nan
        others = [v for ax in cnc.axes[1:] for v in (ax.actual.position_m, ax.actual.torque_Nm)]
        return (demand, x, a.position_m, following_error(demand, x), v_cmd, a.velocity_m_s,
                a.torque_Nm, float(a.statusword or 0), *others)

    def configs_for(self, mode: OperationMode) -> list[DriveConfig]:
        """The bring-up configuration of every drive of the scenario for ``mode``."""
        return [
            drive_config_of(self.scenario, mode, i, feed_m_per_rev=feed,
                            acc_gain_s=self._acc_gain_s)
            for i, feed in enumerate(self._feeds_m)
        ]

    # The operations a commissioning step uses (the session's names, so that e.g. the press
    # brake's bring-up runs unchanged on this job).

    def configure(self, mode: OperationMode) -> None:
        """Bring every drive up for ``mode`` by SDO; the real-time schedule starts after."""
        self.configs = self.configs_for(mode)
        self.controller.configure(self.configs)
        self.stage = "cyclic"
        if self.pacer is not None:
            # A full collection now, and everything that exists moved out of the collector's
            # reach: a later generation-2 pass over the whole heap (FMU, EDS, canopen
            # objects) would stall one cycle by about 100 ms.
            gc.collect()
            gc.freeze()
            self.pacer.resync()  # the SYNC starts after the bring-up

    def enable(self, max_cycles: int = 100) -> int:
        """Walk every drive to Operation enabled."""
        return self.controller.enable(max_cycles)

    def sdo_write(self, *items: tuple[int, int, float | int], node: int = 0) -> None:
        """Expedited SDO writes to drive number ``node`` within the cyclic exchange."""
        self.controller.sdo_write(*items, node=node)

    def run(self, moves: int = 2, duration_s: float | None = None) -> CncJobResult:
        """Bring up, enable, run the moves; write the results.

        Parameters
        ----------
        moves : int
            Moves (alternately forward and back) when ``duration_s`` is not given.
        duration_s : float, optional
            Run moves for this much simulated time instead, s.
        """
        sc = self.scenario
        plan = self.plan
        _check(sc, plan, moves, duration_s)
        error: BaseException | None = None
        t_wall = time.perf_counter()
        try:
            self.stage = "bring-up"  # until the drives are configured by SDO
            self.cnc.per_drive_hold = plan.per_drive_hold
            plan.bring_up(self, sc)
            plan.start(self, sc)
            self.controller.run(5)
            cycle_ns = self.master.clock.cycle_ns
            t0 = self.master.clock.time_ns
            self.program, what = plan.program(self, sc, t0, cycle_ns)
            assert self.program is not None
            n = (math.ceil(duration_s * 1e9 / cycle_ns) if duration_s is not None
                 else self.program.cycles_for(moves))
            self.event(f"{what}, {n} cycles")
            self.controller.run(n, self.program)
            self.program.moves_done = max(self.program.moves_done,
                                          -(-n * cycle_ns // self.program.move_ns))
        except OutputWriteError as err:  # a full disk: no result to go on with
            self._finish_after(err, t_wall)
            raise
        except (CommissioningError, CosimError) as err:
            error = err
            self.event(str(err), "ERROR")
        except BaseException as err:
            self._finish_after(err, t_wall)
            raise
        return self._finish(error, t_wall)

    def _finish_after(self, error: BaseException, t_wall: float) -> None:
        """:meth:`_finish` on the way out of an exception (an interruption, a full disk): a
        further failure to write (the disk is still full) must not hide ``error``; the run
        folder records the outcome (:mod:`cosim.run_folder`)."""
        try:
            self._finish(error, t_wall)
        except Exception as err:  # noqa: BLE001 - error propagates; this one is noted
            self.event(f"results not written: {err}", "ERROR")

    def _finish(self, error: BaseException | None, t_wall: float) -> CncJobResult:
        closing: OutputWriteError | OSError | None = None
        try:
            try:
                self.master.stop(error)  # the recorder hands its last samples to the file
            finally:
                self.signal_file.close()  # the footer: a complete Arrow IPC file
            self.trace.drain()
        except OSError as err:  # a full disk: the summary says so, then the error goes on
            closing = err
        summary = self._summary(error if error is not None else closing, t_wall)
        write_summary(self.out_dir, summary, summary["status"])
        if closing is not None:
            raise closing
        if self.recorder is not None and self.events and not self.recorder.closed:
            self.recorder.text_log(
                f"/{self.scenario.machine.name}/events",
                np.asarray([e[0] for e in self.events], dtype=np.int64),
                [e[1] for e in self.events], level=[e[2] for e in self.events],
            )
        return CncJobResult(summary, self.out_dir, _stamp(self.signal_file.path))

    def _summary(self, error: BaseException | None, t_wall: float) -> dict[str, Any]:
        sc = self.scenario
        # From the recorder's running figures: the samples themselves are on disk.
        rec, entity = self.signals, self.names[0].rsplit("/", 1)[0]
        fe_max = rec.max_abs(f"{entity}/following_error")
        prog = self.program
        x_end = rec.last(f"{entity}/position")
        demand_end = rec.last(f"{entity}/position_demand")
        # The end error of the last move, when the run ended at rest on it (not mid-move, as
        # a --duration run may).
        final_err: float | None = None
        if prog is not None and rec.count and demand_end == prog.target_m:
            final_err = prog.target_m - x_end
        # JSON has no NaN: a figure that does not exist is null, with the reason beside it.
        notes: dict[str, str] = {}
        if final_err is None:
            notes["final_position_error_note"] = (
                "no move ran" if prog is None or not rec.count
                else "stopped mid-move" if error is not None else "ended mid-move")
        if not math.isfinite(fe_max):
            notes["max_following_error_note"] = "no sample with a position demand"
        sim_s = self.master.clock.time_ns * 1e-9
        wall = time.perf_counter() - t_wall
        stepping = ("lockstep, machine in this process" if self.in_process
                    else "lockstep over the bus" if not self.realtime else "real time")
        if self.in_process and self.realtime:
            stepping = "real time, machine in this process"
        out: dict[str, Any] = {
            "status": ("complete" if error is None else "interrupted"
                       if isinstance(error, KeyboardInterrupt) else "failed"),
            "machine": sc.machine.name, "bus": str(self.spec), "stepping": stepping,
            "seed": sc.seed, "drives": [c.node_id for c in self.configs],
            "cycles": int(self.master.clock.cycles), "simulated_time_s": sim_s,
            "wall_time_s": wall, "realtime_factor": sim_s / wall if wall > 0 else None,
            "hot_path": compiled.summary_entry(),
            "moves_done": prog.moves_done if prog is not None else 0,
            "completed": ([] if self.stage in ("set-up", "bring-up") else ["bring-up"]) + (
                [f"{prog.moves_done} move(s)"] if prog is not None and prog.moves_done else []),
            "max_following_error_m": fe_max if math.isfinite(fe_max) else None,
            "final_position_error_m": final_err,
            **notes,
            "late_cycles": getattr(self.master, "late_cycles", 0),
            "missing_tpdos": getattr(self.master, "missing_tpdos", 0),
            "heartbeats_lost": list(self.cnc.heartbeats_lost),
            "emcy": {str(a.node_id): [f"0x{m.code:04X}" for m in a.emcy] for a in self.cnc.axes},
            "states": {str(a.node_id): (a.actual.state.name if a.actual.state else None)
                       for a in self.cnc.axes},
            "identity": {str(node): r.identity
                         for node, r in self.controller.reports.items()},
            "bus_frames": self.trace.count,
            "bus_load_mean_percent": self.load.mean_percent(),
            "events": [{"t_s": t * 1e-9, "text": text, "level": lvl}
                       for t, text, lvl in self.events],
            "error": None if error is None else str(error),
            "error_stage": None if error is None else self.stage,
            "error_kind": None if error is None else type(error).__name__,
        }
        if self.pacer is not None:
            out["realtime"] = self.pacer.timing().as_dict()
        return out

    def close(self) -> None:
        """Close recorder, trace, buses and the in-process machine (idempotent)."""
        while self._closers:
            closer = self._closers.pop()
            try:
                closer()
            except Exception:  # noqa: BLE001, S110 - closing must go on
                pass

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_cnc_job(
    scenario: Scenario,
    out_dir: Path,
    *,
    in_process: bool = False,
    realtime: bool = False,
    moves: int = 2,
    duration_s: float | None = None,
    progress: bool = False,
    plan: CncPlan | None = None,
) -> CncJobResult:
    """Run our CNC's job on the scenario's drives (see the module docstring).

    Parameters
    ----------
    scenario : Scenario
        The scenario; ``bus.spec`` is where the drives are (unless ``in_process``).
    out_dir : Path
        Output folder: ``summary.json``, ``signals.arrow``, the bus trace, ``recording.rrd``.
    in_process : bool
        Run the scenario's virtual machine in this process (the lockstep reference).
    realtime : bool
        Pace the cycles to the wall clock and report jitter and overruns.
    moves : int
        Number of moves (forward, back, ...) when ``duration_s`` is not given.
    duration_s : float, optional
        Run moves for this much simulated time instead, s.
    progress : bool
        Show a progress bar.
    plan : CncPlan, optional
        What the job does on this machine type (default: CSV moves, :class:`CncPlan`).

    Returns
    -------
    CncJobResult
        Also when the axis was stopped by a fault (``result.ok`` is then False).

    Raises
    ------
    ScenarioError
        For a scenario this job cannot run, before anything is sent.
    """
    plan = plan or CncPlan()
    _check(scenario, plan, moves, duration_s)
    with CncJob(scenario, out_dir, in_process=in_process, realtime=realtime,
                progress=progress, plan=plan) as job:
        return job.run(moves, duration_s)


__all__ = ["CncJob", "CncJobResult", "ReversingMoves", "run_cnc_job"]
