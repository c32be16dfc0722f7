"""Auto-tuning of torque-in servo axes from measured FRFs (``cosim tune``).

What a drive vendor's tuning assistant does, through the bus only, for each axis of the
machine file in turn:

1. **measurement run** (``measurement/``): bring-up in cyclic synchronous velocity at the
   machine file's gains; while the axis traverses forth and back at a constant speed (its
   friction a constant offset, :func:`_traversing`), the drive's measuring function adds
   an exponential torque chirp behind the PI and traces torque, motor velocity and load
   acceleration at the drive tick: the velocity loop's plant as the firmware sees it,
   referred to the excitation (:func:`cosim.analysis.loop_tuning.loop_plant_from_trace`).
   Then the closed loop at the file's gains is measured with a chirp on the velocity
   set-point and its open loop recomputed
   (:func:`~cosim.analysis.loop_tuning.loop_from_closed_loop`): the prediction of the
   file's margins is checked against a measurement before anything is proposed; the
   position step and the move at the file's gains follow.
2. **velocity-loop design**: the PI with the highest crossover that meets the phase margin,
   gain margin and Ms bounds on that FRF, with the 8 kHz PI, current loop and sampling as
   the firmware runs them, and the acceleration feedback on an axis that has an
   acceleration signal (:func:`~cosim.analysis.loop_tuning.tune_velocity_pi`).
3. **confirmation run** (``confirmation/``): a second bring-up at the file's gains, the
   proposed gains written by SDO (0x2000.1, .2, .5) as they would be to a real drive, the
   closed velocity loop measured again and its margins recomputed from that FRF alone;
   from the measured closed velocity loop the CNC's position gain ``Kv`` is designed
   (:func:`~cosim.analysis.loop_tuning.tune_position_gain`), the closed position loop
   measured with a chirp on the position demand and its margins recomputed; then a
   position step and the machine file's move at the proposed gains, with feed-forward.
4. **verdicts**: the confirmed margins against the bounds and against their predictions.
   A proposal that fails is reported as failed (exit code 1) and its gains files are not
   written.
5. **gains files** (only when confirmed): ``gains.toml``, a machine-file fragment, and per
   drive a DCF and a concise DCF of the SDO writes (:mod:`cosim.commissioning.tuning_files`).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from cosim.analysis.frf import h1_frf
from cosim.analysis.loop_tuning import (
    AGREEMENT,
    DriveLoop,
    LoopMargins,
    LoopPlant,
    MarginBounds,
    PiProposal,
    TuningError,
    bandwidth_Hz,
    controller_response,
    load_velocity_loop,
    loop_from_closed_loop,
    loop_from_tracking,
    loop_margins,
    loop_plant_from_trace,
    position_loop,
    tune_position_gain,
    tune_velocity_pi,
    velocity_loop,
)
from cosim.analysis.motion_metrics import overshoot, settling_time
from cosim.cnc.cyclic import AxisActuals
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.session import OBJ_GAINS, CommissioningSession
from cosim.commissioning.torque_axes import (
    AxisRun,
    HoldOthers,
    axis_runs,
    check_torque_axes,
    move_figures,
    run_move,
)
from cosim.commissioning.verdict import Verdict, at_least, at_most
from cosim.errors import ScenarioError
from cosim.scenario import Scenario
from cosim.scenario_limits import check_simulated_time
from drivers.cia402 import OperationMode
from drivers.firmware_api import ExcitationPoint
from drivers.measuring import Measurement, Sweep
from drivers.unit_scaling import GAIN_SUBINDEX

#: The confirmation run's raw traces (:func:`write_traces`), in its folder.
TRACES_FILE = "traces.npz"
#: Which loops ``--loop`` tunes.
LOOPS = ("velocity", "position", "both")
#: The acceleration-feedback gains tried, in units of the machine file's 1/ω0.
ACC_GRID = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0)
#: The plant is measured while the axis traverses at this share of the move's top speed,
#: forth and back, after settling this long at each speed, s.
TRAVERSE_SHARE = 0.05
TRAVERSE_SETTLE_S = 0.05
TRAVERSE_OVER_CHIRP = 2.0
#: The share of the torque limit the velocity-loop chirps' predicted peak torque takes.
CHIRP_TORQUE_SHARE = 0.3
#: The tuner's chirps: 10 Hz up to this fraction of the drive tick's Nyquist frequency.
CHIRP_F_START_HZ = 10.0
CHIRP_TOP_OF_NYQUIST = 0.75
#: The closed-velocity-loop chirp the position gain is designed on: from 1 Hz to this
#: fraction of the bus cycle's Nyquist frequency.
POSITION_VELOCITY_F_START_HZ = 1.0
POSITION_VELOCITY_TOP = 0.9
#: The position-loop chirp on the demand: amplitude (m) and band (Hz).
POSITION_CHIRP_M = 20e-6
POSITION_CHIRP_S = 8.0
POSITION_CHIRP_HZ = (2.0, 250.0)
POSITION_BAND_HZ = (4.0, 150.0)
#: The position step of the confirmation, m, and its settling band (fraction of the step).
STEP_M = 1e-4
STEP_SETTLE = 0.02
STEP_S = 0.25


@dataclass(frozen=True)
class TuneOptions:
    """What ``cosim tune`` tunes, and its bounds.

    Attributes
    ----------
    loop : {"velocity", "position", "both"}
        ``position`` keeps the machine file's velocity gains and designs ``Kv`` only.
    bounds : MarginBounds
        Phase margin, gain margin and Ms, for every loop tuned.
    max_load_peak : float
        Largest resonance peak of the load velocity over the velocity set-point in closed
        loop (1.12: 1 dB).
    max_position_peak : float
        Largest peak of the closed position loop ``|x/x_d|`` (1.05: 0.4 dB, a step
        overshoots by a few per cent at most).
    integral_ratio : float or None
        The velocity PI's integral corner as crossover/ratio; None keeps the machine file's
        corner ``Ki/Kp`` (with velocity feed-forward alone, a stiffer integral in the
        velocity loop overshoots after each acceleration and costs following error).
    """

    loop: str = "both"
    bounds: MarginBounds = dataclasses.field(default_factory=MarginBounds)
    max_load_peak: float = 1.12
    max_position_peak: float = 1.05
    integral_ratio: float | None = None

    def __post_init__(self) -> None:
        if self.loop not in LOOPS:
            raise ScenarioError(f"loop = {self.loop!r} must be one of {', '.join(LOOPS)}")
        for name in ("max_load_peak", "max_position_peak"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 1.0):
                raise ScenarioError(f"{name} = {v!r} must be finite and >= 1 (0 dB)")
        r = self.integral_ratio
        if r is not None and not (math.isfinite(r) and r > 1.0):
            raise ScenarioError(f"integral_ratio = {r!r} must be finite and > 1")

    def velocity_design(self, sc: Scenario) -> dict[str, Any]:
        """The keywords of :func:`~cosim.analysis.loop_tuning.tune_velocity_pi` for ``sc``."""
        kw: dict[str, Any] = {"max_load_peak": self.max_load_peak, "objective": "first_crossover"}
        if self.integral_ratio is None:
            g = sc.drive.gains
            kw["integral_corner_rad_s"] = g.Ki / g.Kp if g.Kp > 0 else 0.0
        else:
            kw["integral_ratios"] = (self.integral_ratio,)
        return kw


@dataclass
class AxisTuning:
    """One axis: what was measured, proposed and confirmed."""

    run: AxisRun
    plant: LoopPlant | None = None
    file_gains: dict[str, float] = dataclasses.field(default_factory=dict)
    file_predicted: LoopMargins | None = None
    file_measured: LoopMargins | None = None
    proposal: PiProposal | None = None
    no_acc: PiProposal | None = None
    no_acc_error: str = ""
    per_acc: list[PiProposal] = dataclasses.field(default_factory=list)
    confirmed: LoopMargins | None = None
    #: −3 dB bandwidths of the load velocity over the velocity set-point, Hz.
    file_load_bw_predicted: float = math.nan
    file_load_bw_measured: float = math.nan
    confirmed_load_bw: float = math.nan
    #: Peaks of the load velocity over the velocity set-point.
    file_load_peak_predicted: float = math.nan
    file_load_peak_measured: float = math.nan
    confirmed_load_peak: float = math.nan
    Kv_1_s: float = math.nan
    Kv_predicted: LoopMargins | None = None
    Kv_confirmed: LoopMargins | None = None
    file_Kv_predicted: LoopMargins | None = None
    step: dict[str, float] = dataclasses.field(default_factory=dict)
    move: dict[str, Any] = dataclasses.field(default_factory=dict)
    #: The same at the machine file's gains (the measurement run).
    file_step: dict[str, float] = dataclasses.field(default_factory=dict)
    file_move: dict[str, Any] = dataclasses.field(default_factory=dict)
    frfs: dict[str, tuple[np.ndarray, np.ndarray]] = dataclasses.field(default_factory=dict)
    #: Why no design was proposed (the bounds cannot be met), else empty.
    error: str = ""
    #: The confirmation run's raw traces (``traces.npz``), by name.
    traces: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)


def _drive_loop(sc: Scenario) -> DriveLoop:
    g = sc.drive.gains
    return DriveLoop(Ka=g.Ka, Kt=g.Kt, current_tau_s=g.current_tau_s)


def _chirp_band(sc: Scenario) -> tuple[float, float]:
    tick_s = sc.timing.drive_tick_us * 1e-6
    return CHIRP_F_START_HZ, CHIRP_TOP_OF_NYQUIST * 0.5 / tick_s


def _analysis_band(sc: Scenario) -> tuple[float, float]:
    f0, f1 = _chirp_band(sc)
    return 1.5 * f0, 0.95 * f1


def _nperseg(m: Measurement, sweep_s: float) -> int:
    """Welch segment: 1 Hz lines, never longer than one sweep."""
    fs = 1.0 / m.tick_s
    return int(min(fs, sweep_s * fs))


def planned_simulated_time_s(sc: Scenario) -> float:
    """Simulated time of both runs, s (the progress bars' totals)."""
    ex = sc.experiments
    per_axis = (ex.mechanics.duration_s * ex.mechanics.repeats
                + 2 * ex.velocity_loop.duration_s * ex.velocity_loop.repeats
                + ex.velocity_loop.duration_s * ex.velocity_loop.repeats
                + POSITION_CHIRP_S + 2 * (STEP_S + 1.0 + ex.move.dwell_s))
    return per_axis * len(sc.axes)


def check_tunable(sc: Scenario) -> None:
    """Refuse a machine file the tuner cannot tune, before anything runs.

    Raises
    ------
    ScenarioError
        For what :func:`~cosim.commissioning.torque_axes.check_torque_axes` refuses, a run
        longer than ``limits.max_simulated_time_s``, and for
        a drive whose EDS has no 0x2000 gains (a vendor's drive: its tuning objects are the
        vendor's, which this tuner does not know).
    """
    check_torque_axes(sc)
    check_simulated_time(sc, planned_simulated_time_s(sc),
                         "the tuning's measurement and confirmation runs (its [experiments] "
                         "chirp durations × repeats, the position chirp, steps and moves)")
    if not sc.drive.manufacturer_objects:
        raise ScenarioError(
            "drive.manufacturer_objects = false: cosim tune writes the proposed gains by SDO "
            "to the drive's 0x2000 gains, which this drive's EDS does not have")


def _measure(session: CommissioningSession, point: ExcitationPoint, amplitude: float,
             sc: Scenario, duration_s: float, repeats: int, node: int,
             program: Any = None, sweep: Sweep = Sweep.LINEAR_CHIRP) -> Measurement:
    f0, f1 = _chirp_band(sc)
    return session.measure(point, amplitude, f0, f1, duration_s, repeats=repeats, node=node,
                           program=program, sweep=sweep)


def _file_gains(sc: Scenario, has_acceleration: bool) -> dict[str, float]:
    g = sc.drive.gains
    acc = 1.0 / sc.experiments.active_damping.omega0_rad_s if has_acceleration else 0.0
    return {"Kp": g.Kp, "Ki": g.Ki, "acc_gain_s": acc}


def _velocity_chirp_amplitude(plant: LoopPlant, L: np.ndarray, Kp: float, Ki: float,
                              drive: DriveLoop, sc: Scenario) -> float:
    """The velocity-set-point chirp amplitude, velocity units: the machine file's
    ``experiments.velocity_loop.amplitude``, or less where the torque it takes, predicted
    ``|K/(1 + L)|`` at its peak, would exceed :data:`CHIRP_TORQUE_SHARE` of the torque limit
    (the file's amplitude is for the file's gains)."""
    K = controller_response(Kp, Ki, drive, plant.f_Hz, plant.tick_s)
    peak = float(np.max(np.abs(K / (1.0 + L))))
    return min(sc.experiments.velocity_loop.amplitude,
               CHIRP_TORQUE_SHARE * sc.drive.gains.torque_limit_Nm / peak)


def _velocity_targets(runs: list[AxisRun], index: int, v: float
                      ) -> Callable[[int, Any], float | tuple[float, ...]]:
    """A CSV program: ``v`` for drive ``index``, 0 for the others."""
    if len(runs) == 1:
        return lambda t_ns, a: v
    targets = tuple(v if i == index else 0.0 for i in range(len(runs)))
    return lambda t_ns, a: targets


def _traverse_speed(sc: Scenario, chirp_amplitude: float = 0.0) -> float:
    """The speed an axis traverses at while it is measured, velocity units:
    :data:`TRAVERSE_SHARE` of the move's top speed, and at least
    :data:`TRAVERSE_OVER_CHIRP` times a velocity chirp's amplitude, so that the axis never
    stops (its friction stays a constant offset, its encoder increments keep passing)."""
    return max(TRAVERSE_SHARE * sc.experiments.move.v_max_m_s,
               TRAVERSE_OVER_CHIRP * chirp_amplitude)


def _traversing(session: CommissioningSession, sc: Scenario, r: AxisRun,
                runs: list[AxisRun], measure: Callable[[Any], Measurement],
                sweeps: int, v: float) -> Measurement:
    """``sweeps`` measurements ``measure(program)`` of axis ``r`` while it traverses at
    ±``v`` (forth, back, ...), then at rest again: their traces back to back (estimate
    them with ``sweep_samples``, :func:`_sweep_samples`)."""
    cycles = math.ceil(TRAVERSE_SETTLE_S * 1e9 / session.master.clock.cycle_ns)
    parts = []
    for k in range(sweeps):
        program = _velocity_targets(runs, r.index, v if k % 2 == 0 else -v)
        session.run(cycles, program)
        parts.append(measure(program))
    session.run(cycles, _velocity_targets(runs, r.index, 0.0))
    if len(parts) == 1:
        return parts[0]
    first = parts[0]
    return dataclasses.replace(
        first, duration_s=first.duration_s * len(parts),
        excitation=np.concatenate([p.excitation for p in parts]),
        signals={k: np.concatenate([p.signals[k] for p in parts]) for k in first.signals})


def _velocity_chirps(session: CommissioningSession, sc: Scenario, r: AxisRun,
                     runs: list[AxisRun], plant: LoopPlant, L: np.ndarray, Kp: float,
                     Ki: float) -> Measurement:
    """The closed velocity loop's chirps on the set-point (the machine file's
    ``experiments.velocity_loop``), the axis traversing."""
    ex = sc.experiments
    amp = _velocity_chirp_amplitude(plant, L, Kp, Ki, _drive_loop(sc), sc)

    def chirp(program: Any) -> Measurement:
        return _measure(session, ExcitationPoint.VELOCITY, amp, sc,
                        ex.velocity_loop.duration_s, 1, r.index, program)

    return _traversing(session, sc, r, runs, chirp, ex.velocity_loop.repeats,
                       _traverse_speed(sc, amp))


def _sweep_samples(m: Measurement, sweeps: int) -> int:
    """The samples of each of the ``sweeps`` sweeps of a traversing measurement."""
    return m.excitation.size // sweeps


def _load_response(m: Measurement, band: tuple[float, float],
                   sweep_s: float, sweeps: int) -> tuple[float, float]:
    """The measured −3 dB bandwidth (Hz) and peak of the load velocity over the velocity
    set-point."""
    frf = h1_frf(m.excitation, m.signals["v_load_m_s"], 1.0 / m.tick_s,
                 nperseg=_nperseg(m, sweep_s), detrend="linear",
                 sweep_samples=_sweep_samples(m, sweeps))
    keep = (frf.f_Hz >= band[0]) & (frf.f_Hz <= band[1])
    H = frf.H[keep]
    return bandwidth_Hz(frf.f_Hz[keep], H), float(np.max(np.abs(H)))


def _velocity_feedback(m: Measurement, r: AxisRun, feedback: str) -> np.ndarray:
    """The position feedback's velocity in the trace, m/s."""
    if feedback == "scale":
        return np.asarray(m.signals["v_load_m_s"])
    return np.asarray(m.signals["omega_m_rad_s"]) * r.r_g


def _measurement_run(sc: Scenario, out_dir: Path, progress: bool,
                     axes: list[AxisTuning] | None = None) -> list[AxisTuning]:
    """The plant of every axis, and its closed loop at the machine file's gains."""
    ex = sc.experiments
    session = CommissioningSession(sc, out_dir, entity=f"/{sc.machine.name}/{sc.axes[0].name}",
                                   blueprint_images=[], total_sim_s=planned_simulated_time_s(sc),
                                   progress=progress)
    drive = _drive_loop(sc)
    band = _analysis_band(sc)
    with session:
        runs = axis_runs(session, sc)
        tunings = [AxisTuning(r) for r in runs]
        tunings_runs = runs
        session.cnc.per_drive_hold = len(runs) > 1
        session.configure(OperationMode.CSV)
        session.enable()
        session.step_done("bring-up (CSV)")
        for t in tunings:
            r = t.run
            t.file_gains = _file_gains(sc, r.has_acceleration)
            if t.file_gains["acc_gain_s"]:
                session.sdo_write((OBJ_GAINS, GAIN_SUBINDEX["acc_gain_s"],
                                   t.file_gains["acc_gain_s"]), node=r.index)
            # The plant in closed loop at the machine file's gains, the axis traversing at a
            # constant velocity so that its friction is a constant offset, not stick-slip.
            def torque_chirp(program: Any, node: int = r.index) -> Measurement:
                return _measure(session, ExcitationPoint.TORQUE, ex.mechanics.amplitude, sc,
                                ex.mechanics.duration_s, 1, node, program,
                                Sweep.EXPONENTIAL_CHIRP)

            m = _traversing(session, sc, r, runs, torque_chirp, ex.mechanics.repeats,
                            _traverse_speed(sc))
            r.mechanics = m
            t.plant = loop_plant_from_trace(
                m.signals["torque_Nm"], m.signals["omega_m_rad_s"], m.signals["v_load_m_s"],
                m.signals["a_load_m_s2"] if r.has_acceleration else None, m.tick_s,
                r.r_g, band, _nperseg(m, ex.mechanics.duration_s), excitation=m.excitation,
                sweep_samples=_sweep_samples(m, ex.mechanics.repeats))
            session.step_done(f"loop plant {r.name}")
        for t in tunings:
            r = t.run
            fg = t.file_gains
            assert t.plant is not None
            L_file = velocity_loop(t.plant, fg["Kp"], fg["Ki"], fg["acc_gain_s"], drive)
            m = _velocity_chirps(session, sc, r, runs, t.plant, L_file, fg["Kp"], fg["Ki"])
            r.velocity_loop = m
            t.file_predicted = loop_margins(t.plant.f_Hz, L_file)
            T_load = load_velocity_loop(t.plant, L_file, fg["Kp"], fg["Ki"], drive)
            t.file_load_bw_predicted = bandwidth_Hz(t.plant.f_Hz, T_load)
            t.file_load_peak_predicted = float(np.max(np.abs(T_load)))
            t.file_load_bw_measured, t.file_load_peak_measured = _load_response(
                m, band, ex.velocity_loop.duration_s, ex.velocity_loop.repeats)
            t.frfs["file_predicted"] = (t.plant.f_Hz, L_file)
            L = loop_from_closed_loop(m.excitation, m.signals["torque_Nm"], fg["Kp"], fg["Ki"],
                                      drive, m.tick_s, band,
                                      _nperseg(m, ex.velocity_loop.duration_s),
                                      _sweep_samples(m, ex.velocity_loop.repeats))
            t.file_measured = loop_margins(L.f_Hz, L.H)
            session.run(5)
            t.file_step, t.file_move = _step_and_move(session, sc, r, tunings_runs,
                                                      sc.experiments.move.Kv_1_s)
            t.frfs["file_measured"] = (L.f_Hz, L.H)
            session.step_done(f"velocity loop at the file's gains {r.name}")
        session.stop()
    return tunings


def _design_velocity(t: AxisTuning, sc: Scenario, opts: TuneOptions) -> None:
    assert t.plant is not None
    drive = _drive_loop(sc)
    if opts.loop == "position":
        fg = t.file_gains
        t.proposal = PiProposal(fg["Kp"], fg["Ki"], fg["acc_gain_s"], t.file_predicted)  # type: ignore[arg-type]
        return
    base = 1.0 / sc.experiments.active_damping.omega0_rad_s
    if t.run.has_acceleration:
        try:  # beside it, for the report: the best this axis does without
            t.no_acc, _ = tune_velocity_pi(t.plant, drive, opts.bounds,
                                           **opts.velocity_design(sc))
        except TuningError as err:
            t.no_acc_error = str(err)
        t.proposal, t.per_acc = tune_velocity_pi(
            t.plant, drive, opts.bounds, acc_gains_s=[c * base for c in ACC_GRID],
            **opts.velocity_design(sc))
    else:
        t.proposal, _ = tune_velocity_pi(t.plant, drive, opts.bounds,
                                         **opts.velocity_design(sc))
        t.no_acc = t.proposal
    L = velocity_loop(t.plant, t.proposal.Kp, t.proposal.Ki, t.proposal.acc_gain_s, drive)
    t.frfs["predicted"] = (t.plant.f_Hz, L)


class DemandChirp:
    """The CNC position loop ``v = Kv·(x_d − x)`` without feed-forward, the demand an
    exponential chirp about the start position, compared at the instant the drive latched ``x``; keeps
    (demand, actual) per cycle."""

    def __init__(self, Kv: float, x0: float, scale: bool, t0_s: float, duration_s: float,
                 amplitude_m: float, f_Hz: tuple[float, float]) -> None:
        self.Kv, self.x0, self.scale, self.t0_s = Kv, x0, scale, t0_s
        self.T, self.A, (self.f0, self.f1) = duration_s, amplitude_m, f_Hz
        self.demand: list[float] = []
        self.actual: list[float] = []

    def x_d(self, t_s: float) -> float:
        tau = t_s - self.t0_s
        if not 0.0 <= tau <= self.T:
            return self.x0
        # An exponential chirp (equal time per octave: the low frequencies, where the loop
        # tracks and T/(1 − T) is steep, get their share), Hann-tapered over its first and
        # last 5 % so the loop starts and ends at rest.
        rate = math.log(self.f1 / self.f0) / self.T
        taper = min(1.0, tau / (0.05 * self.T), (self.T - tau) / (0.05 * self.T))
        w = 0.5 - 0.5 * math.cos(math.pi * taper)
        phase = 2.0 * math.pi * self.f0 * (math.exp(rate * tau) - 1.0) / rate
        return self.x0 + self.A * w * math.sin(phase)

    def __call__(self, t_ns: int, a: AxisActuals) -> float:
        x = a.scale_position_m if self.scale else a.position_m
        d = self.x_d(a.time_s)
        self.demand.append(d)
        self.actual.append(x)
        return self.Kv * (d - x)


class _Step(DemandChirp):
    """A position step of the P loop (no feed-forward)."""

    def __init__(self, Kv: float, x0: float, scale: bool, t0_s: float, step_m: float) -> None:
        super().__init__(Kv, x0, scale, t0_s, 0.0, 0.0, (0.0, 0.0))
        self.step_m = step_m
        self.t_s: list[float] = []

    def x_d(self, t_s: float) -> float:
        return self.x0 + (self.step_m if t_s >= self.t0_s else 0.0)

    def __call__(self, t_ns: int, a: AxisActuals) -> float:
        self.t_s.append(a.time_s)
        return super().__call__(t_ns, a)


def _program(session: CommissioningSession, r: AxisRun, runs: list[AxisRun],
             loop: Callable[[int, AxisActuals], float], Kv: float, feedback: str
             ) -> Callable[[int, Any], float | tuple[float, ...]]:
    if len(runs) == 1:
        return loop
    return HoldOthers(session, r.index, loop, Kv, feedback)


def _position(a: AxisActuals, feedback: str) -> float:
    return a.scale_position_m if feedback == "scale" else a.position_m


def _confirmation_run(sc: Scenario, out_dir: Path, progress: bool, tunings: list[AxisTuning],
                      opts: TuneOptions) -> None:
    ex = sc.experiments
    mv = ex.move
    drive = _drive_loop(sc)
    band = _analysis_band(sc)
    session = CommissioningSession(sc, out_dir, entity=f"/{sc.machine.name}/{sc.axes[0].name}",
                                   blueprint_images=[], total_sim_s=planned_simulated_time_s(sc),
                                   progress=progress)
    with session:
        runs = axis_runs(session, sc)
        session.cnc.per_drive_hold = len(runs) > 1
        session.configure(OperationMode.CSV)
        session.enable()
        session.step_done("bring-up (CSV)")
        cycle_s = session.master.clock.cycle_ns * 1e-9
        scale = mv.position_feedback == "scale"
        for t, r in zip(tunings, runs, strict=True):
            p = t.proposal
            assert p is not None
            sub = GAIN_SUBINDEX
            session.sdo_write((OBJ_GAINS, sub["Kp"], p.Kp), (OBJ_GAINS, sub["Ki"], p.Ki),
                              (OBJ_GAINS, sub["acc_gain_s"], p.acc_gain_s), node=r.index)
            on = "" if len(runs) == 1 else f"{r.name}: "
            session.event(f"{on}proposed gains written: Kp {p.Kp:.6g}, Ki {p.Ki:.6g}, "
                          f"acceleration feedback {p.acc_gain_s:.6g} s")
            assert t.plant is not None
            m = _velocity_chirps(session, sc, r, runs, t.plant,
                                 velocity_loop(t.plant, p.Kp, p.Ki, p.acc_gain_s, drive),
                                 p.Kp, p.Ki)
            r.velocity_loop = m
            L = loop_from_closed_loop(m.excitation, m.signals["torque_Nm"], p.Kp, p.Ki, drive,
                                      m.tick_s, band, _nperseg(m, ex.velocity_loop.duration_s),
                                      _sweep_samples(m, ex.velocity_loop.repeats))
            t.traces.update({"velocity_excitation": m.excitation,
                             "velocity_torque_Nm": m.signals["torque_Nm"],
                             "velocity_v_load": m.signals["v_load_m_s"],
                             "velocity_sweeps": np.array(ex.velocity_loop.repeats),
                             "tick_s": np.array(m.tick_s)})
            t.confirmed = loop_margins(L.f_Hz, L.H)
            t.confirmed_load_bw, t.confirmed_load_peak = _load_response(
                m, band, ex.velocity_loop.duration_s, ex.velocity_loop.repeats)
            t.frfs["confirmed"] = (L.f_Hz, L.H)
            session.step_done(f"velocity loop confirmed {r.name}")
            # The position loop's plant: the closed velocity loop to the position feedback's
            # velocity, measured again with a chirp down to 1 Hz (where the position loop
            # crosses over) and up to the bus cycle's Nyquist frequency.
            f_top = POSITION_VELOCITY_TOP * 0.5 / cycle_s
            amp = ex.velocity_loop.amplitude
            def low_chirp(program: Any, node: int = r.index, f1: float = f_top,
                          a: float = amp) -> Measurement:
                return session.measure(
                    ExcitationPoint.VELOCITY, a, POSITION_VELOCITY_F_START_HZ, f1,
                    ex.velocity_loop.duration_s, node=node, program=program,
                    sweep=Sweep.EXPONENTIAL_CHIRP)

            mlow = _traversing(session, sc, r, runs, low_chirp, ex.velocity_loop.repeats,
                               _traverse_speed(sc, amp))
            tv = h1_frf(mlow.excitation, _velocity_feedback(mlow, r, mv.position_feedback),
                        1.0 / mlow.tick_s, nperseg=_nperseg(mlow, ex.velocity_loop.duration_s),
                        detrend="linear",
                        sweep_samples=_sweep_samples(mlow, ex.velocity_loop.repeats))
            keep = (tv.f_Hz >= 2.0 * POSITION_VELOCITY_F_START_HZ) & (tv.f_Hz <= f_top)
            f_v, T_v = tv.f_Hz[keep], tv.H[keep]
            t.frfs["velocity_closed_loop"] = (f_v, T_v)
            t.file_Kv_predicted = loop_margins(f_v, position_loop(f_v, T_v, mv.Kv_1_s, cycle_s))
            if opts.loop in ("position", "both"):
                t.Kv_1_s, t.Kv_predicted = tune_position_gain(f_v, T_v, cycle_s, opts.bounds,
                                                              max_peak=opts.max_position_peak)
            else:
                t.Kv_1_s, t.Kv_predicted = mv.Kv_1_s, t.file_Kv_predicted
            # The closed position loop, a chirp on the demand (no feed-forward).
            session.run(5)
            x0 = _position(session.cnc.axes[r.index].actual, mv.position_feedback)
            t0_s = session.master.clock.time_ns * 1e-9 + 2 * cycle_s
            dur = POSITION_CHIRP_S
            chirp = DemandChirp(t.Kv_1_s, x0, scale, t0_s, dur, POSITION_CHIRP_M,
                                 POSITION_CHIRP_HZ)
            session.run(math.ceil((dur + 0.2) / cycle_s),
                        _program(session, r, runs, chirp, t.Kv_1_s, mv.position_feedback))
            d, x = np.asarray(chirp.demand), np.asarray(chirp.actual)
            t.traces.update({"position_demand_m": d, "position_actual_m": x,
                             "cycle_s": np.array(cycle_s)})
            Lp = loop_from_tracking(d, x, cycle_s, POSITION_BAND_HZ, round(1.0 / cycle_s))
            t.Kv_confirmed = loop_margins(Lp.f_Hz, Lp.H)
            t.frfs["position_confirmed"] = (Lp.f_Hz, Lp.H)
            t.frfs["position_predicted"] = (
                f_v, position_loop(f_v, T_v, t.Kv_1_s, cycle_s))
            session.step_done(f"position loop confirmed {r.name}")
            t.step, t.move = _step_and_move(session, sc, r, runs, t.Kv_1_s)
        session.stop()


def _step_and_move(session: CommissioningSession, sc: Scenario, r: AxisRun,
                   runs: list[AxisRun], Kv_1_s: float) -> tuple[dict[str, float],
                                                             dict[str, Any]]:
    """A position step of the P loop, then the machine file's move with feed-forward, at
    the position gain ``Kv_1_s`` and the drive's gains as they are: their figures."""
    mv = sc.experiments.move
    cycle_s = session.master.clock.cycle_ns * 1e-9
    x0 = _position(session.cnc.axes[r.index].actual, mv.position_feedback)
    t0_s = session.master.clock.time_ns * 1e-9 + 3 * cycle_s
    step = _Step(Kv_1_s, x0, mv.position_feedback == "scale", t0_s, STEP_M)
    session.run(math.ceil(STEP_S / cycle_s),
                _program(session, r, runs, step, Kv_1_s, mv.position_feedback))
    session.step_done(f"position step {r.name}")
    sc_kv = dataclasses.replace(sc, experiments=dataclasses.replace(
        sc.experiments, move=dataclasses.replace(mv, Kv_1_s=Kv_1_s)))
    move = move_figures(run_move(session, sc_kv, r, runs), sc_kv.experiments.move)
    session.step_done(f"move {r.name}")
    return _step_figures(step), move


def _step_figures(step: _Step) -> dict[str, float]:
    t = np.asarray(step.t_s) - step.t0_s
    x = np.asarray(step.actual) - step.x0
    after = t >= 0.0
    t, x = t[after], x[after]
    s = step.step_m
    i10 = int(np.argmax(x >= 0.1 * s))
    i90 = int(np.argmax(x >= 0.9 * s))
    rise = float(t[i90] - t[i10]) if x.max() >= 0.9 * s else math.inf
    return {
        "step_m": s,
        "overshoot_percent": 100.0 * overshoot(x, 0.0, s) / s,
        "rise_time_s": rise,
        "settling_time_s": settling_time(t, x, s, STEP_SETTLE * s, 0.0),
    }


def _margins_dict(m: LoopMargins | None) -> dict[str, Any] | None:
    return None if m is None else m.as_dict()


def _proposal_dict(p: PiProposal | None) -> dict[str, Any] | None:
    if p is None:
        return None
    return {"Kp": p.Kp, "Ki": p.Ki, "acc_gain_s": p.acc_gain_s,
            "integral_corner_rad_s": p.Ki / p.Kp, "load_bandwidth_Hz": p.load_bandwidth_Hz,
            "load_peak": p.load_peak,
            "predicted": p.margins.as_dict()}


def tuning_verdicts(tunings: list[AxisTuning], opts: TuneOptions,
                    multi: bool) -> list[Verdict]:
    """The confirmed margins against the bounds, and against their predictions."""
    b = opts.bounds
    out: list[Verdict] = []
    for t in tunings:
        on = f"{t.run.name}: " if multi else ""
        pv = t.proposal.margins if t.proposal is not None else None
        for loop, conf, pred in (("velocity loop", t.confirmed, pv),
                                 ("position loop", t.Kv_confirmed, t.Kv_predicted)):
            if conf is None or pred is None:
                continue
            out += [
                at_least(f"{on}{loop}: phase margin (confirmation run)", conf.pm_deg, b.pm_deg,
                         "deg"),
                at_least(f"{on}{loop}: gain margin (confirmation run)", conf.gm_dB, b.gm_dB,
                         "dB"),
                at_most(f"{on}{loop}: Ms (confirmation run)", conf.ms, b.ms, ""),
                at_most(f"{on}{loop}: |phase margin − predicted|", abs(conf.pm_deg - pred.pm_deg),
                        AGREEMENT.pm_deg, "deg"),
                at_most(f"{on}{loop}: |Ms / predicted − 1|", abs(conf.ms / pred.ms - 1.0),
                        AGREEMENT.ms - 1.0, ""),
            ]
            # The closed-loop peaks are the design's limits; measured through a resonance
            # they carry the estimator's bias near a lightly damped mode (a few per cent),
            # so they are reported beside the margins, which decide.
            if loop == "velocity loop" and opts.loop != "position":
                out.append(at_most(f"{on}velocity loop: peak of |v_load/v_set| (confirmation "
                                   "run)", t.confirmed_load_peak, opts.max_load_peak, "",
                                   advisory=True))
            if loop == "position loop" and opts.loop != "velocity":
                out.append(at_most(f"{on}position loop: peak of |x/x_d| (confirmation run)",
                                   conf.mt, opts.max_position_peak, "", advisory=True))
            if math.isfinite(conf.gm_dB) and math.isfinite(pred.gm_dB):
                out.append(at_most(f"{on}{loop}: |gain margin − predicted|",
                                   abs(conf.gm_dB - pred.gm_dB), AGREEMENT.gm_dB, "dB"))
    return out


def run_tune(scenario: Scenario, out_dir: Path, options: TuneOptions | None = None, *,
             progress: bool = True) -> CommissioningResult:
    """Tune every axis of a torque-in machine and confirm the proposal (see the module
    docstring); writes ``summary.json``, ``report.md``, the plots and, when confirmed, the
    gains files into ``out_dir``.

    Returns
    -------
    CommissioningResult
        ``ok`` is False when the confirmation fails; its verdicts say which bound.

    Raises
    ------
    TuningError
        When the bounds cannot be met on the measured FRF (nothing is proposed).
    ScenarioError
        For a machine file the tuner cannot tune (:func:`check_tunable`).
    cosim.errors.CommissioningError
        If a run fails (a drive fault, a refused SDO write); the files so far are kept.
    """
    from cosim.commissioning.tuning_files import write_gains_files
    from cosim.commissioning.tuning_report import write_tuning_report

    opts = options or TuneOptions()
    check_tunable(scenario)
    t_wall0 = time.perf_counter()
    tunings = _measurement_run(scenario, out_dir / "measurement", progress)
    multi = len(tunings) > 1
    refused: list[Verdict] = []
    for t in tunings:
        try:
            _design_velocity(t, scenario, opts)
        except TuningError as err:
            t.error = str(err)
            on = f"{t.run.name}: " if multi else ""
            refused.append(at_least(f"{on}velocity loop: a design meets the bounds", 0.0, 1.0,
                                    ""))
    if refused:
        verdicts = refused
    else:
        try:
            _confirmation_run(scenario, out_dir / "confirmation", progress, tunings, opts)
        except TuningError as err:  # Kv: no position gain meets the bounds
            for t in tunings:
                if math.isnan(t.Kv_1_s):
                    t.error = str(err)
            refused.append(at_least("position loop: a design meets the bounds", 0.0, 1.0, ""))
        verdicts = refused + tuning_verdicts(tunings, opts, multi)
        write_traces(out_dir / "confirmation" / TRACES_FILE, tunings)
    summary: dict[str, Any] = {
        "machine": scenario.machine.name,
        "command": "tune",
        "loop": opts.loop,
        "bounds": dataclasses.asdict(opts.bounds),
        "max_load_peak": opts.max_load_peak,
        "max_position_peak": opts.max_position_peak,
        "integral_ratio": opts.integral_ratio,
        "axes": {t.run.name: _axis_summary(t, scenario) for t in tunings},
    }
    result = CommissioningResult(summary, out_dir, verdicts, artifacts={"tunings": tunings})
    summary["files"] = write_gains_files(result, scenario, tunings) if result.ok else {}
    summary["wall_time_s"] = time.perf_counter() - t_wall0
    result.write_summary()
    if scenario.output.report:
        write_tuning_report(result, scenario, out_dir)
    return result


def write_traces(path: Path, tunings: list[AxisTuning]) -> None:
    """The confirmation run's raw traces as ``<axis>/<name>`` arrays of an ``.npz``: the
    velocity-set-point chirp and the torque and load velocity it drove (drive tick), the
    position demand and the latched position of the position chirp (bus cycle), and the
    proposed gains; what anyone recomputes the confirmed margins from."""
    arrays: dict[str, np.ndarray] = {}
    for t in tunings:
        p = t.proposal
        gains = {} if p is None else {"Kp": p.Kp, "Ki": p.Ki, "acc_gain_s": p.acc_gain_s,
                                      "Kv_1_s": t.Kv_1_s}
        for k, v in {**t.traces, **{k: np.array(v) for k, v in gains.items()}}.items():
            arrays[f"{t.run.name}/{k}"] = np.asarray(v)
    if arrays:
        np.savez_compressed(path, **arrays)  # type: ignore[arg-type]


def _axis_summary(t: AxisTuning, sc: Scenario) -> dict[str, Any]:
    return {
        "error": t.error or None,
        "file_gains": t.file_gains,
        "file_velocity_loop": {"predicted": _margins_dict(t.file_predicted),
                               "measured": _margins_dict(t.file_measured),
                               "load_bandwidth_predicted_Hz": t.file_load_bw_predicted,
                               "load_bandwidth_measured_Hz": t.file_load_bw_measured,
                               "load_peak_predicted": t.file_load_peak_predicted,
                               "load_peak_measured": t.file_load_peak_measured},
        "proposal": _proposal_dict(t.proposal),
        "without_acceleration_feedback": _proposal_dict(t.no_acc) or t.no_acc_error,
        "acceleration_feedback_designs": [_proposal_dict(p) for p in t.per_acc],
        "velocity_loop_confirmed": _margins_dict(t.confirmed),
        "load_bandwidth_confirmed_Hz": t.confirmed_load_bw,
        "load_peak_confirmed": t.confirmed_load_peak,
        "position_loop": {
            "file_Kv_1_s": sc.experiments.move.Kv_1_s,
            "file_Kv_predicted": _margins_dict(t.file_Kv_predicted),
            "Kv_1_s": t.Kv_1_s,
            "predicted": _margins_dict(t.Kv_predicted),
            "confirmed": _margins_dict(t.Kv_confirmed),
        },
        "step": t.step,
        "move": t.move,
        "file_step": t.file_step,
        "file_move": t.file_move,
    }
