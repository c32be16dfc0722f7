"""Virtual commissioning of torque-in servo axes: any plant FMU, one or more axes.

This is the sequence a commissioning engineer runs at every servo axis, over the bus only,
for each axis of the machine file in turn (the other axes hold still):

1. **bring-up**: NMT, PDO mapping, 0x60C2/0x1006 and gains by SDO, CiA 402 state machine
   to Operation enabled;
2. **mechanics FRF** in cyclic synchronous torque mode: the drive's measuring function
   injects a torque chirp and traces torque, motor and load velocity at the drive tick;
   G_m = ω_m/T_m and G_t = ω_L/ω_m are estimated (H1) and fitted: the motor-side mode
   (resonance) and anti-resonance, and the load-side mode;
3. **closed velocity-loop FRF** in cyclic synchronous velocity mode, chirp at the velocity
   setpoint; then, on an axis with an acceleration signal, again with the acceleration
   feedback s/ω0 (active damping) and the attenuation of the resonance peak;
4. **a point-to-point move**: jerk-limited profile, CNC position P loop at the bus cycle
   with velocity feed-forward; following error, settling time, overshoot.

The figures are measured from the simulated system alone. A machine type with an analytic
model (the ballscrew) adds the model's figures beside them through :class:`AnalyticModel`;
without one the report says so and shows the measured figures.

The summary has one section per axis under ``axes``; the first axis's sections are also at
the top level (``open_loop``, ``velocity_loop``, ``velocity_loop_active_damping``, ``move``),
as a single-axis machine's report reads them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cosim.analysis.frf import Frf, h1_frf, zoh_aligned
from cosim.analysis.modal import (
    Mode,
    RationalFit,
    dominant_mode,
    fit_rational,
    modes_from_roots,
    peak_attenuation_dB,
    two_inertia_modes,
)
from cosim.analysis.motion_metrics import overshoot, peak_error, settling_time
from cosim.busload_report import run_entry
from cosim.cnc.cyclic import AxisActuals
from cosim.cnc.position_loop import PositionLoop
from cosim.cnc.profile import JerkLimitedProfile
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.session import OBJ_GAINS, CommissioningSession
from cosim.commissioning.torque_axes_report import write_torque_axes_report
from cosim.commissioning.verdict import Verdict, at_most, bus_fit_of
from cosim.errors import ScenarioError
from cosim.scenario import ChirpSection, Scenario
from cosim.scenario_sections import MoveSection
from drivers.busload import PeriodicFrame, bus_load_percent
from drivers.cia402 import OperationMode
from drivers.firmware_api import ExcitationPoint
from drivers.measuring import Measurement

if TYPE_CHECKING:
    from cosim.rerun_layouts import Scene3D  # rerun is loaded when a recording is made

#: Plot files per axis (``<stem>.png``, or ``<stem>_<axis>.png`` on a machine of several).
PLOTS = {
    "mechanics": "frf_mechanics",
    "velocity_loop": "frf_velocity_loop",
    "move": "move_following_error",
}
BUS_PLOT = "bus_load.png"


@dataclass
class AxisRun:
    """What the experiments of one axis left: its traces and its move.

    Attributes
    ----------
    index : int
        The drive's index in ``[[axes]]``.
    name : str
        The axis name.
    entity : str
        Its entity, ``/{machine}/{axis}``.
    feed_m : float
        Load travel per motor revolution, m.
    has_acceleration : bool
        The axis has an acceleration port: active damping is measured.
    mechanics, velocity_loop, active_damping : Measurement or None
        The measuring function's traces.
    move : dict
        Time, position, demand and profile of the move.
    """

    index: int
    name: str
    entity: str
    feed_m: float
    has_acceleration: bool
    mechanics: Measurement | None = None
    velocity_loop: Measurement | None = None
    active_damping: Measurement | None = None
    move: dict[str, Any] = field(default_factory=dict)

    @property
    def r_g(self) -> float:
        """Load travel per motor radian, m/rad."""
        return self.feed_m / (2.0 * math.pi)


#: The cyclic modes of the commissioning: the mechanics FRF in CST, the rest in CSV. Both
#: RPDOs are enabled at bring-up (:class:`cosim.cnc.drive_config.DriveConfig` ``modes``); the
#: machine types of this job declare the same (``MachineType.run_modes``).
RUN_MODES = (OperationMode.CST, OperationMode.CSV)

#: A machine type's analytic model: (scenario, session, runs, measured sections per axis)
#: -> the ``analytic`` section of the summary (with deviations), or None without a model.
AnalyticModel = Callable[[Scenario, CommissioningSession, list[AxisRun],
                          dict[str, dict[str, Any]]], "dict[str, Any] | None"]
#: A machine type's own criteria: summary -> verdicts.
Criteria = Callable[[dict[str, Any]], list[Verdict]]


def mode_dict(mode: Mode) -> dict[str, float]:
    """A mode as summary values: ω_n in rad/s, ζ as a fraction, f in Hz."""
    return {"wn_rad_s": mode.wn_rad_s, "zeta": mode.zeta, "f_Hz": mode.f_Hz}


def _frf_segment(m: Measurement, sweep_s: float) -> int:
    """Welch segment length: about 1 Hz resolution, and never longer than one sweep."""
    fs = 1.0 / m.tick_s
    return int(min(fs, sweep_s * fs))


def mechanics_frfs(m: Measurement, r_g: float, sweep_s: float) -> tuple[Frf, Frf]:
    """G_m = ω_m/T_m ((rad/s)/(N m)) and G_t = ω_L/ω_m (1) from a torque-chirp trace.

    The torque is held over each tick and the velocities are sampled at its end, so G_m is
    aligned by the hold (:func:`~cosim.analysis.frf.zoh_aligned`; without it a fit needs
    a pure delay of −T/2); G_t relates two signals sampled at the same instant."""
    fs = 1.0 / m.tick_s
    nper = _frf_segment(m, sweep_s)
    torque = m.signals["torque_Nm"]
    omega_m = m.signals["omega_m_rad_s"]
    omega_L = m.signals["v_load_m_s"] / r_g
    g_m = zoh_aligned(h1_frf(torque, omega_m, fs, nperseg=nper, detrend="linear",
                             input_label="T_m", output_labels=["omega_m"], input_unit="N m",
                             output_units=["rad/s"]), m.tick_s)
    g_t = h1_frf(omega_m, omega_L, fs, nperseg=nper, detrend="linear", input_label="omega_m",
                 output_labels=["omega_L"], input_unit="rad/s", output_units=["rad/s"])
    return g_m, g_t


def velocity_loop_frf(m: Measurement, sweep_s: float) -> Frf:
    """Closed velocity loop: load velocity over the velocity setpoint ((m/s)/(m/s))."""
    fs = 1.0 / m.tick_s
    return h1_frf(m.excitation, m.signals["v_load_m_s"], fs, nperseg=_frf_segment(m, sweep_s),
                  detrend="linear", input_label="v_set", output_labels=["v_table"],
                  input_unit="m/s", output_units=["m/s"])


def check_torque_axes(sc: Scenario) -> None:
    """Refuse a machine file this job cannot commission (before anything runs).

    Raises
    ------
    ScenarioError
        For two drives on one axis (a master–slave axis needs its machine type's own job)
        or a move on the linear scale of an axis without one.
    """
    names = [ax.name for ax in sc.axes]
    for i, name in enumerate(names):
        if name in names[:i]:
            raise ScenarioError(
                f"axes[{i}].name = {name!r}: machine type {sc.machine.type!r} commissions "
                "independent axes, one drive each; a master–slave or gantry axis needs a "
                "machine type of its own"
            )
    if sc.experiments.move.position_feedback == "scale":
        for i, ax in enumerate(sc.axes):
            if not ax.ports.x_scale:
                raise ScenarioError(
                    f"experiments.move.position_feedback = 'scale', but axes[{i}] ({ax.name}) "
                    "has no ports.x_scale: set it, or use 'motor'"
                )


def planned_simulated_time_s(sc: Scenario) -> float:
    """Simulated time of the commissioning of every axis, s: the mechanics chirps, the
    velocity-loop chirps with and without active damping (each times its repeats), the move
    and its dwell (the progress bar's total; checked against
    ``limits.max_simulated_time_s`` before the run)."""
    ex = sc.experiments
    mv = ex.move
    prof = JerkLimitedProfile(0.0, mv.distance_m, mv.v_max_m_s, mv.a_max_m_s2, mv.j_max_m_s3)
    one = (
        ex.mechanics.duration_s * ex.mechanics.repeats
        + 2 * ex.velocity_loop.duration_s * ex.velocity_loop.repeats
        + prof.duration_s + mv.dwell_s + 0.1
    )
    return one * len(sc.axes)


def _measure(
    session: CommissioningSession, point: ExcitationPoint, ch: ChirpSection, node: int
) -> Measurement:
    return session.measure(point, ch.amplitude, ch.f_start_Hz, ch.f_end_Hz, ch.duration_s,
                           repeats=ch.repeats, node=node)


def plot_files(runs: list[AxisRun]) -> dict[str, dict[str, str]]:
    """Plot file names per axis name and plot (suffixed by the axis on several axes)."""
    single = len(runs) == 1
    return {r.name: {k: f"{stem}.png" if single else f"{stem}_{r.name}.png"
                     for k, stem in PLOTS.items()} for r in runs}


def run_torque_axes(
    scenario: Scenario,
    out_dir: Path,
    *,
    progress: bool = True,
    model: AnalyticModel | None = None,
    report: Callable[[CommissioningResult, Path], Path] | None = None,
    criteria: Criteria | None = None,
) -> CommissioningResult:
    """Commission every axis of a torque-in machine and write the results into ``out_dir``.

    Parameters
    ----------
    scenario : Scenario
        The machine, as :func:`cosim.machines.load_machine` gives it.
    out_dir : Path
        Output folder: ``summary.json``, ``report.md`` with its plots, ``recording.rrd``,
        the bus trace.
    progress : bool
        Show a progress bar.
    model : AnalyticModel, optional
        The machine type's analytic model; without one the figures are measured only.
    report : callable, optional
        The machine type's report writer ``report(result, out_dir)`` (default: the report
        of measured figures, :func:`~cosim.commissioning.torque_axes_report.write_torque_axes_report`).
    criteria : callable, optional
        The machine type's own criteria from the summary (e.g. the deviation from its
        model), after those of every axis (:func:`move_verdicts`) and the bus fit.

    Returns
    -------
    CommissioningResult

    Raises
    ------
    cosim.errors.CommissioningError
        If a step fails (bring-up, a drive fault, a refused target); the files written so
        far (recording, bus trace) are kept.
    ScenarioError
        For a machine file this job cannot run (:func:`check_torque_axes`).
    """
    check_torque_axes(scenario)
    t_wall0 = time.perf_counter()
    machine = scenario.machine.name
    first = f"/{machine}/{scenario.axes[0].name}"
    names = [ax.name for ax in scenario.axes]
    images = [f"/{machine}/{n}/plots/{k}" for n in names for k in PLOTS]
    images.append(f"{first}/plots/bus")
    session = CommissioningSession(
        scenario, out_dir, entity=first, blueprint_images=images,
        total_sim_s=planned_simulated_time_s(scenario), progress=progress,
    )
    with session:
        scene = _log_scene(session, scenario)
        try:
            runs = _run_experiments(session, scenario)
        except BaseException as err:
            session.stop(err)
            with contextlib.suppress(Exception):  # the poses up to the fault, if it can
                _log_scene_poses(session, scene)
            raise
        session.stop()
        _log_scene_poses(session, scene)
        result = _analyse(scenario, session, runs, out_dir, model, criteria)
        session.step_done("analysis and plots")
        if session.recorder is not None:
            files = plot_files(runs)
            for r in runs:
                for key, file in files[r.name].items():
                    path = out_dir / file
                    if path.exists():
                        session.recorder.image(f"/{machine}/{r.name}/plots/{key}", path)
            if (out_dir / BUS_PLOT).exists():
                session.recorder.image(f"{first}/plots/bus", out_dir / BUS_PLOT)
        result.summary["wall_time_s"] = time.perf_counter() - t_wall0
    result.write_summary()
    if scenario.output.report:
        (report or write_torque_axes_report)(result, out_dir)
        session.step_done("report")
    return result


def _log_scene(session: CommissioningSession, sc: Scenario) -> Scene3D | None:
    """The machine in 3D, for a machine type whose geometry is known (the ballscrew's,
    :func:`cosim.rerun_layouts.ballscrew_scene`): its fixed parts and the table logged
    before the run; None without one or without a recording."""
    if session.recorder is None:
        return None
    from cosim.rerun_layouts import ballscrew_scene

    scene = ballscrew_scene(sc, [session.entity])
    if scene is not None:
        scene.log_static(session.recorder, "table at its position (true scale)")
    return scene


def _log_scene_poses(session: CommissioningSession, scene: Scene3D | None) -> None:
    """The table's poses: its translation along x is the recorded table position
    ``{entity}/plant/table_position`` (m, not magnified) at
    :data:`~cosim.rerun_layouts.SCENE_POSE_RATE_HZ` (the first sample of each period), from
    the first recorded sample on."""
    if scene is None or session.recorder is None:
        return
    from cosim.rerun_layouts import SCENE_POSE_RATE_HZ, pose_samples

    t = session.signals.t_ns
    x = session.signals.values(f"{session.entity}/plant/table_position")
    keep = pose_samples(t, SCENE_POSE_RATE_HZ)
    keep = keep[np.isfinite(x[keep])]
    zero = np.zeros(keep.size)
    session.recorder.ram_3d(scene.box(f"{scene.origin}/table").entity, t[keep],
                            np.column_stack([x[keep], zero, zero]))


def axis_runs(session: CommissioningSession, sc: Scenario) -> list[AxisRun]:
    """One :class:`AxisRun` per ``[[axes]]`` entry, in its order."""
    machine = sc.machine.name
    return [
        AxisRun(index=i, name=ax.name, entity=f"/{machine}/{ax.name}",
                feed_m=session.machine.feeds_m[i], has_acceleration=bool(ax.ports.a_load))
        for i, ax in enumerate(sc.axes)
    ]


def _run_experiments(session: CommissioningSession, sc: Scenario) -> list[AxisRun]:
    ex = sc.experiments
    runs = axis_runs(session, sc)
    session.cnc.per_drive_hold = len(runs) > 1
    # 1-2: bring-up in CST, with the CSV RPDO enabled too (the switch to CSV writes 0x6060
    # only, and one DBC decodes the whole trace); mechanics FRF with a torque chirp.
    session.configure(OperationMode.CST, modes=RUN_MODES)
    session.enable()
    session.step_done("bring-up (CST)")
    for r in runs:
        r.mechanics = _measure(session, ExcitationPoint.TORQUE, ex.mechanics, r.index)
        session.step_done(f"mechanics FRF {r.name}")
    # 3: closed velocity loop (a mode switch to CSV), then with acceleration feedback s/ω0
    # (0x2000.5 = 1/ω0).
    session.configure(OperationMode.CSV)
    session.enable()
    session.step_done("bring-up (CSV)")
    for r in runs:
        r.velocity_loop = _measure(session, ExcitationPoint.VELOCITY, ex.velocity_loop, r.index)
        session.step_done(f"velocity-loop FRF {r.name}")
    acc_gain = 1.0 / ex.active_damping.omega0_rad_s
    for r in runs:
        if r.has_acceleration:
            session.sdo_write((OBJ_GAINS, 5, acc_gain), node=r.index)
            on = "" if len(runs) == 1 else f"{r.name}: "
            session.event(f"{on}active damping on: 0x2000.5 = 1/ω0 = {acc_gain:.4e} s")
            r.active_damping = _measure(session, ExcitationPoint.VELOCITY, ex.velocity_loop,
                                        r.index)
            session.step_done(f"active-damping FRF {r.name}")
    # 4: point-to-point move under the CNC position loop, active damping kept on.
    for r in runs:
        r.move = run_move(session, sc, r, runs)
        session.step_done(f"move {r.name}")
    return runs


class HoldOthers:
    """Per-drive targets: the moving axis from its position loop, every other axis held at
    its position by a P loop of the same gain (CSV velocities, m/s)."""

    def __init__(self, session: CommissioningSession, moving: int,
                 loop: Callable[[int, AxisActuals], float],
                 Kv_1_s: float, feedback: str) -> None:
        self.axes = session.cnc.axes
        self.moving = moving
        self.loop = loop
        self.Kv = Kv_1_s
        self.scale = feedback == "scale"
        self.hold = [self._x(ax.actual) for ax in self.axes]

    def _x(self, a: AxisActuals) -> float:
        return a.scale_position_m if self.scale else a.position_m

    def __call__(self, t_ns: int, actual: AxisActuals) -> tuple[float, ...]:
        out = []
        for i, ax in enumerate(self.axes):
            if i == self.moving:
                out.append(self.loop(t_ns, ax.actual))
            else:
                out.append(self.Kv * (self.hold[i] - self._x(ax.actual)))
        return tuple(out)


def run_move(session: CommissioningSession, sc: Scenario, r: AxisRun,
             runs: list[AxisRun]) -> dict[str, Any]:
    """The point-to-point move of ``[experiments.move]`` on axis ``r`` under the CNC
    position loop (every other axis held): time, position, demand, following error,
    profile, start and start time."""
    mv = sc.experiments.move
    cnc = session.cnc
    session.run(5)  # settle the actual values after the FRF
    a = cnc.axes[r.index].actual
    start = a.scale_position_m if mv.position_feedback == "scale" else a.position_m
    profile = JerkLimitedProfile(start, start + mv.distance_m, mv.v_max_m_s, mv.a_max_m_s2,
                                 mv.j_max_m_s3)
    clock = session.master.clock
    t0 = clock.time_ns
    cycle_s = clock.cycle_ns * 1e-9
    loop = PositionLoop(profile, t0, mv.Kv_1_s, mv.feedforward, lead_s=1.5 * cycle_s,
                        feedback=mv.position_feedback)
    if len(runs) == 1:
        program: Callable[[int, Any], float | tuple[float, ...]] = loop
    else:
        program = HoldOthers(session, r.index, loop, mv.Kv_1_s, mv.position_feedback)
    t0_s = t0 * 1e-9
    at = profile.at

    def demand_at(t_s: float) -> float:  # as the loop forms its demand (PositionLoop)
        return at(t_s - t0_s)[0] if math.isfinite(t_s) else math.nan

    n0 = len(session.signals.t_ns)
    session.demand_at[r.index] = demand_at
    n_cycles = math.ceil((profile.duration_s + mv.dwell_s) / cycle_s)
    on = "" if len(runs) == 1 else f"{r.name}: "
    session.event(f"{on}move {mv.distance_m} m from {start:.6f} m, {n_cycles} cycles")
    try:
        session.run(n_cycles, program)
    finally:
        session.demand_at.pop(r.index, None)
    # Each recorded sample is taken after the cycle; the position it shows was latched at the
    # start of that cycle, i.e. one cycle earlier, and the recorded demand is the profile at
    # that latch instant (CommissioningSession.demand_at): the recording's following error is
    # the move's.
    t_meas = session.signals.t_ns[n0:] * 1e-9 - cycle_s - t0_s
    e = r.entity if r.index != runs[0].index else session.entity
    signal = session.signals.values
    return {"t_s": t_meas, "x_m": signal(f"{e}/position")[n0:].copy(),
            "demand_m": signal(f"{e}/position_demand")[n0:].copy(),
            "following_error_m": signal(f"{e}/following_error")[n0:].copy(),
            "profile": profile, "start_m": start, "t0_ns": t0}


def move_figures(move: dict[str, Any], spec: MoveSection) -> dict[str, Any]:
    """The figures of a move (:func:`run_move`'s result) made to ``spec``: the largest
    recorded following error, the settling time after the profile, the overshoot, m/s."""
    t, x = move["t_s"], move["x_m"]
    prof: JerkLimitedProfile = move["profile"]
    target = move["start_m"] + spec.distance_m
    return {
        # the recorded following error (the recording's /{machine}/{axis}/following_error)
        "max_following_error_m": peak_error(t, move["following_error_m"]),
        "settling_time_s": settling_time(t, x, target, spec.settle_tolerance_m,
                                         prof.duration_s),
        "settle_tolerance_m": spec.settle_tolerance_m,
        "dwell_s": spec.dwell_s,
        "overshoot_m": overshoot(x, move["start_m"], target),
        "distance_m": spec.distance_m,
        "Kv_1_s": spec.Kv_1_s,
        "feedforward": spec.feedforward,
        "profile_duration_s": prof.duration_s,
        "position_feedback": spec.position_feedback,
    }


def _closest(modes: list[Mode], wn_guess: float) -> Mode:
    return min(modes, key=lambda md: abs(md.wn_rad_s - wn_guess))


def _analyse_axis(sc: Scenario, r: AxisRun) -> tuple[dict[str, Any], dict[str, Any]]:
    """The measured sections of one axis and its in-memory artifacts."""
    ex = sc.experiments
    band_m = (ex.mechanics.band_Hz[0], ex.mechanics.band_Hz[1])
    band_v = (ex.velocity_loop.band_Hz[0], ex.velocity_loop.band_Hz[1])
    assert r.mechanics is not None and r.velocity_loop is not None
    g_m, g_t = mechanics_frfs(r.mechanics, r.r_g, ex.mechanics.duration_s)
    # a causal delay: what remains of the loop's sampling once G_m is aligned (>= 0)
    fit_m: RationalFit = fit_rational(g_m, band_m, 2, 2, integrator=True, min_delay_s=0.0)
    motor_mode, anti_zero = two_inertia_modes(fit_m)
    fit_t: RationalFit = fit_rational(g_t, band_m, 1, 2, fit_delay=False)
    table_mode = _closest(modes_from_roots(fit_t.poles), anti_zero.wn_rad_s)
    frf_v = velocity_loop_frf(r.velocity_loop, ex.velocity_loop.duration_s)
    fit_v = fit_rational(frf_v, band_v, 1, 4)
    vl_mode = dominant_mode(fit_v)
    frfs: dict[str, Frf] = {"G_m": g_m, "G_t": g_t, "velocity_loop": frf_v}
    fits: dict[str, RationalFit] = {"G_m": fit_m, "G_t": fit_t, "velocity_loop": fit_v}
    measured: dict[str, Any] = {
        "open_loop": {
            "motor_mode": mode_dict(motor_mode),
            "table_antiresonance": mode_dict(table_mode),
            "motor_frf_antiresonance": mode_dict(anti_zero),
        },
        "velocity_loop": mode_dict(vl_mode),
    }
    rms = {"G_m": fit_m.rms_log_error, "G_t": fit_t.rms_log_error,
           "velocity_loop": fit_v.rms_log_error}
    if r.active_damping is not None:
        frf_ad = velocity_loop_frf(r.active_damping, ex.velocity_loop.duration_s)
        fit_ad = fit_rational(frf_ad, band_v, 1, 4)
        measured["velocity_loop_active_damping"] = {
            **mode_dict(dominant_mode(fit_ad)),
            "peak_attenuation_dB": peak_attenuation_dB(frf_v, frf_ad, band_v),
        }
        frfs["active_damping"] = frf_ad
        fits["active_damping"] = fit_ad
        rms["active_damping"] = fit_ad.rms_log_error

    measured["move"] = move_figures(r.move, ex.move)
    measured["fits"] = {
        "mechanics_band_Hz": list(band_m),
        "velocity_loop_band_Hz": list(band_v),
        "motor_frf_delay_s": fit_m.delay_s,
        "rms_log_error": rms,
    }
    measured["feed_constant_m"] = r.feed_m
    return measured, {"frfs": frfs, "fits": fits, "move": r.move}


def _bus_section(sc: Scenario, session: CommissioningSession) -> tuple[dict[str, Any], Any,
                                                                       list[PeriodicFrame]]:
    bitrate = sc.bus.bitrate
    cycle_s = session.master.clock.cycle_ns * 1e-9
    budget: list[PeriodicFrame] = []
    for ax, axis in zip(sc.axes, session.cnc.axes, strict=True):
        label = ax.name if len(sc.axes) == 1 else f"{ax.name}@{ax.node_id}"
        budget += axis.config.periodic_frames(label)
    budget.append(PeriodicFrame("SYNC", 0, cycle_s))
    load_budget = bus_load_percent(budget, bitrate, warn=False)  # run_entry warns (below)
    # classic CAN 125 k..1 M and CAN FD over the drives as brought up (cosim.busload_report)
    load_table = run_entry([axis.config for axis in session.cnc.axes], bitrate,
                           session.cnc.heartbeat_ms)
    session.load.stop()
    bus = {
        "bitrate": bitrate,
        "load_percent": session.load.mean_percent(),
        "load_percent_peak": session.load.peak_percent,
        "load_percent_cyclic_budget": load_budget,
        "frames": session.bus_trace.count,
        "drive_counters": dataclasses.asdict(session.machine.drive.counters),
    }
    return bus, load_table, budget


def move_verdicts(sc: Scenario, runs: list[AxisRun],
                  per_axis: dict[str, dict[str, Any]]) -> list[Verdict]:
    """The criteria of every axis: the peak following error of its move within the drive's
    following error window, the move settles into the settling band within the dwell, and, on an axis with an acceleration signal, active damping lowers the
    resonance peak (the axis name leads each criterion on a machine of several axes)."""
    out: list[Verdict] = []
    tol_um = 1e6 * sc.experiments.move.settle_tolerance_m
    for r in runs:
        on = "" if len(runs) == 1 else f"{r.name}: "
        s = per_axis[r.name]
        mv = s["move"]
        out.append(at_most(
            f"{on}move: peak following error within the drive's following error window "
            "(0x6065, drive.following_error_window_m)", mv["max_following_error_m"],
            sc.drive.following_error_window_m, "m"))
        out.append(at_most(
            f"{on}move settles within ±{tol_um:g} µm of the target within the dwell (time "
            "after the profile end until the position stays in the band)",
            mv["settling_time_s"], mv["dwell_s"], "s"))
        if "velocity_loop_active_damping" in s:
            out.append(Verdict(
                f"{on}active damping lowers the velocity-loop resonance peak",
                s["velocity_loop_active_damping"]["peak_attenuation_dB"], 0.0, "dB", ">"))
    return out


def _analyse(
    sc: Scenario,
    session: CommissioningSession,
    runs: list[AxisRun],
    out_dir: Path,
    model: AnalyticModel | None,
    criteria: Criteria | None = None,
) -> CommissioningResult:
    per_axis: dict[str, dict[str, Any]] = {}
    artifacts: dict[str, dict[str, Any]] = {}
    for r in runs:
        per_axis[r.name], artifacts[r.name] = _analyse_axis(sc, r)
    bus, load_table, budget = _bus_section(sc, session)
    first = per_axis[runs[0].name]
    summary: dict[str, Any] = {
        "machine": sc.machine.name,
        "machine_type": sc.machine.type,
        "plant_fmu": Path(session.machine.fmu_path).name,
        "firmware_path": sc.machine.firmware_path,
        **{k: v for k, v in first.items() if k not in ("fits", "feed_constant_m")},
        "axes": per_axis,
        "bus": bus,
        "bus_load_table": load_table,
        "realtime_factor": session.timing.realtime_factor,
        "simulated_time_s": session.master.clock.time_s,
        "fits": first["fits"],
    }
    analytic = model(sc, session, runs, per_axis) if model is not None else None
    summary["analytic"] = analytic if analytic is not None else {
        "model": None,
        "note": f"no analytic model for machine type {sc.machine.type!r}: the figures are "
                "measured from the simulated plant alone",
    }
    verdicts = move_verdicts(sc, runs, per_axis) + bus_fit_of(summary)
    if criteria is not None:
        verdicts += criteria(summary)
    result = CommissioningResult(summary=summary, out_dir=out_dir, verdicts=verdicts)
    a0 = artifacts[runs[0].name]
    result.artifacts.update(
        frfs=a0["frfs"], fits=a0["fits"], move=a0["move"], axes=artifacts,
        bus_frames=budget,
        events=session.events,
        signals=(session.signals.t_ns.copy(),
                 {k: v.copy() for k, v in session.signals.as_dict().items()}),
    )
    _plots(result, runs, out_dir, sc.experiments.move.settle_tolerance_m)
    return result


def _plots(result: CommissioningResult, runs: list[AxisRun], out_dir: Path,
           settle_tolerance_m: float) -> None:
    from cosim.plots import Level, Mark, bar_plot, bode_plot, time_plot

    files = plot_files(runs)
    for r in runs:
        art = result.artifacts["axes"][r.name]
        frfs, fits = art["frfs"], art["fits"]
        s = result.summary["axes"][r.name]
        on = "" if len(runs) == 1 else f" of axis {r.name}"

        def mark(text: str, m: dict[str, Any]) -> tuple[float, str]:
            return m["f_Hz"], f"{text} ω_n = {m['wn_rad_s']:.1f} rad/s (table)"

        ol = s["open_loop"]
        bode_plot(out_dir / files[r.name]["mechanics"], [frfs["G_m"], frfs["G_t"]],
                  fits={"G_m fit": fits["G_m"], "G_t fit": fits["G_t"]},
                  title=f"Mechanics{on} (CST, torque chirp): G_m = ω_m/T_m and G_t = ω_L/ω_m",
                  labels=["G_m measured (H1)", "G_t measured (H1)"], quantities=["G_m", "G_t"],
                  f_range_Hz=(20.0, 1000.0), freq_unit="rad/s",
                  freq_marks_Hz=[mark("motor mode", ol["motor_mode"]),
                                 mark("anti-resonance of G_m", ol["motor_frf_antiresonance"]),
                                 mark("load-side mode (table anti-resonance)",
                                      ol["table_antiresonance"])])
        vl = [frfs["velocity_loop"]]
        vl_fits = {"velocity loop fit": fits["velocity_loop"]}
        labels = ["velocity loop measured (H1)"]
        marks = [mark("velocity loop", s["velocity_loop"])]
        if "active_damping" in frfs:
            vl.append(frfs["active_damping"])
            vl_fits["with active damping, fit"] = fits["active_damping"]
            labels.append("with active damping s/ω0, measured (H1)")
            marks.append(mark("with active damping", s["velocity_loop_active_damping"]))
        bode_plot(out_dir / files[r.name]["velocity_loop"], vl, fits=vl_fits,
                  title=f"Closed velocity loop{on} v_load/v_set"
                        + (", without and with acceleration feedback" if len(vl) > 1 else ""),
                  labels=labels, quantities=["v_load/v_set"] * len(vl),
                  f_range_Hz=(20.0, 1000.0), freq_unit="rad/s", freq_marks_Hz=marks)
        mv, sm = art["move"], s["move"]
        # the recorded following error, as the table's maximum (demand − actual)
        fe_um = 1e6 * mv.get("following_error_m", mv["demand_m"] - mv["x_m"])
        k_max = int(np.argmax(np.abs(fe_um))) if np.all(np.isfinite(fe_um)) else 0
        t_end, t_settle = sm["profile_duration_s"], sm["settling_time_s"]
        tol_um = 1e6 * settle_tolerance_m
        levels = [Level(tol_um, f"settling tolerance ±{tol_um:g} µm on |x − target| "
                                "(after the profile end)", panel=1, symmetric=True,
                        color="tab:green"),
                  Level(t_end, "profile end", panel=1, vertical=True, color="0.4", ls=":")]
        if math.isfinite(t_settle):
            levels.append(Level(t_end + t_settle, f"settled, {1e3 * t_settle:.1f} ms after "
                                "the profile end (table)", panel=1, vertical=True,
                                color="tab:green", ls=":"))
        time_plot(out_dir / files[r.name]["move"], mv["t_s"],
                  {"demand": 1e3 * (mv["demand_m"] - mv["start_m"]),
                   "actual (position feedback)": 1e3 * (mv["x_m"] - mv["start_m"]),
                   "following error demand − actual": fe_um},
                  title=f"Point-to-point move{on} (CSV, CNC position loop with feed-forward)",
                  panels=[["demand", "actual (position feedback)"],
                          ["following error demand − actual"]],
                  ylabels=["position x from the start [mm]", "following error e [µm]"],
                  xlabel="time t from the move start [s]",
                  styles={"demand": {"ls": "--", "color": "0.3"}},
                  levels=levels,
                  marks=[Mark(float(mv["t_s"][k_max]), float(fe_um[k_max]),
                              f"max |e| = {1e6 * sm['max_following_error_m']:.1f} µm (table)",
                              panel=1)])
    frames = result.artifacts["bus_frames"]
    bitrate = result.summary["bus"]["bitrate"]
    labels = [f.name for f in frames] + ["total"]
    values = [bus_load_percent([f], bitrate, warn=False) for f in frames]
    values.append(float(np.sum(values)))
    bar_plot(out_dir / BUS_PLOT, labels, values,
             title=f"Cyclic bus load per frame at {bitrate / 1e3:.0f} kbit/s (worst-case stuffing)",
             ylabel="bus load [%]", xlabel="cyclic frame", limit=100.0, warn=80.0)
