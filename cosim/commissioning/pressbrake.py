"""Virtual commissioning of the electrohydraulic press brake (docs/physics.md §3).

Over the bus, as on the machine:

1. **bring-up** of the two hydraulic axis drives Y1 and Y2 (their ``[[axes]]``
   ``node_id``) by SDO in CSP (the CiA 402-like mapping of :mod:`cosim.hydraulic_plant`:
   one 5 µm encoder count per increment; 0x6085 quick-stop deceleration among the writes),
   then 0x6080 (max speed) by SDO, and Operation enabled through the CiA 402 state machine;
2. the **CNC bending cycle** at 1 kHz in CSP, one target per cylinder from the same time
   profile (:func:`bend_targets`): rapid approach, speed-change point above the sheet,
   pressing with the Y1/Y2 offset ramped in with the heave (the tilt), dwell, decompression,
   return. The CNC watches the parallelism: when ``|(y2 − y1) − programmed offset|``
   (TPDO positions) exceeds ``pressbrake.deviation_limit_m`` it quick-stops both axes
   (:meth:`cosim.cnc.axis_node.CncAxisNode.quick_stop`);
3. the **hydraulic natural frequency** measured at the plant level, exactly as
   tests/test_fmu_pressbrake.py does: the FMU alone (controllers off), both valves at a
   constant 0.2 opening plus a periodic multisine (40–140 Hz on a 4 Hz grid) while the ram
   moves down through mid-stroke, H1 of cylinder velocity over spool position (the valve's
   85 Hz dynamics drop out), a two-pole rational fit; beside it
   :func:`cosim.analysis.hydraulics.natural_frequency` at the mean position.

Bad input is refused with a :class:`~cosim.errors.ScenarioError` naming it before anything
runs (:func:`check_pressbrake`).

``summary.json`` (SI units): ``bend.depth_error_m`` = plant position after the last dwell
cycle minus the programmed depth, [Y1, Y2]; ``bend.tilt_rad`` the FMU's ram tilt then;
``bend.max_overshoot_m`` the largest excursion beyond the programmed depth up to the end of
the dwell (either side); ``bend.parallelism_max_m`` the largest
``|(y2 − y1) − (d2 − d1)|`` over the cycle, with the TPDO positions and the targets d they
answer (:func:`parallelism_deviation`: the CNC's watch, and the recording's
``/pressbrake/parallelism_deviation`` whose peak it is); ``bend.cap_pressure_limit_Pa``
the axis controllers' limits; ``bend.cycle_time_s`` from the first target to
both cylinders back within 0.1 mm of the start; ``supply_pressure`` min/max over the cycle;
``realtime_factor`` simulated over wall-clock time of the lockstep cycles (CAN included);
``bus_load_table`` the cyclic budget on classic CAN and CAN FD (:mod:`cosim.busload_report`);
``verdicts`` and ``ok`` the criteria (:func:`pressbrake_verdicts`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from cosim.analysis import hydraulics as hyd
from cosim.analysis.frf import Frf, h1_frf
from cosim.analysis.modal import RationalFit, dominant_mode, fit_rational
from cosim.analysis.motion_metrics import peak_error
from cosim.busload_report import run_entry
from cosim.cnc.axis_node import CncAxisNode
from cosim.cnc.position_loop import following_error
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.session import CommissioningSession, DerivedSignal
from cosim.commissioning.verdict import Verdict, at_least, at_most, bus_fit_of
from cosim.errors import AnalysisError, CommissioningError, ScenarioError
from cosim.fmu import FmuSlave
from cosim.plant import PlantStepper
from cosim.scenario import PressBrakeSection, Scenario
from cosim.scenario_limits import check_units
from drivers.cia402 import OperationMode

ENTITY = "/pressbrake/y1"  # the first axis of the machine file; Y2 is /pressbrake/y2
#: The recorded Y1/Y2 parallelism deviation (:func:`parallelism_deviation`).
PARALLELISM = "/pressbrake/parallelism_deviation"
PLOTS = {"bend": "bend_cycle.png", "hydraulic_frf": "frf_hydraulic.png"}
#: Programmable tilt limit (the FMU's mechanical stop is 3.2°).
MAX_TILT_RAD = math.radians(3.0)
#: Plant outputs recorded every cycle of the bending cycle.
RECORD = ("y1", "y2", "pA1", "pB1", "pA2", "pB2", "p_supply", "F_bend1", "F_bend2",
          "hy1_force", "hy2_force", "tilt", "heave")  # fmt: skip
_CYCLE_S = 1e-3


def plant_value(sc: Scenario, name: str) -> float:
    """A press-brake FMU parameter: the scenario's ``[plant]`` value or the FMU default."""
    from fmus.variables import load_table

    if name in sc.plant:
        return float(sc.plant[name])
    start = load_table(hyd.VARIABLE_TABLE).by_name()[name].start
    if not isinstance(start, (int, float)):
        raise ScenarioError(f"plant.{name} has no numeric default in the FMU's table")
    return float(start)


def check_pressbrake(sc: Scenario) -> None:
    """Refuse bad press-brake input before the run (the message names the key and value).

    Raises
    ------
    ScenarioError
        For a physically invalid ``[plant]`` parameter (e.g. a negative bulk modulus
        ``plant.beta``), a depth outside the stroke or above the sheet, a programmed tilt
        beyond 3°, or a speed-change point outside the stroke.
    """
    pb = sc.pressbrake
    known = set(hyd.PressBrakeParameters.__dataclass_fields__)
    try:
        hyd.PressBrakeParameters.defaults(**{k: v for k, v in sc.plant.items() if k in known})
    except AnalysisError as err:
        raise ScenarioError(f"plant: {err}") from err
    stroke = plant_value(sc, "stroke")
    sheet = plant_value(sc, "sheet_top")
    span = plant_value(sc, "span")
    for key in ("depth_Y1_m", "depth_Y2_m"):
        depth = getattr(pb, key)
        if not depth < stroke:
            raise ScenarioError(
                f"pressbrake.{key} = {depth!r} m is beyond the stroke plant.stroke = {stroke} m"
            )
        if not depth > sheet:
            raise ScenarioError(
                f"pressbrake.{key} = {depth!r} m does not reach the sheet (plant.sheet_top = "
                f"{sheet} m)"
            )
    offset = pb.depth_Y2_m - pb.depth_Y1_m
    if abs(offset) >= span:
        raise ScenarioError(f"pressbrake Y2 - Y1 offset {offset!r} m exceeds the span {span} m")
    tilt = math.asin(offset / span)
    if abs(tilt) > MAX_TILT_RAD:
        raise ScenarioError(
            f"pressbrake tilt {math.degrees(tilt):.3f}° (depth_Y2_m - depth_Y1_m = {offset!r} m "
            f"over the span {span} m) is beyond the programmable 3°"
        )
    if not 0.0 < sheet - pb.speed_change_m:
        raise ScenarioError(
            f"pressbrake.speed_change_m = {pb.speed_change_m!r} m puts the speed-change point "
            f"above the top of stroke (sheet at {sheet} m)"
        )
    # What bring_up writes by SDO, in increments of the encoder resolution.
    res = plant_value(sc, "encoder_resolution")
    check_units(f"drive.quick_stop_decel_m_s2 = {sc.drive.quick_stop_decel_m_s2:g} m/s² over "
                f"plant.encoder_resolution = {res:g} m", sc.drive.quick_stop_decel_m_s2 / res,
                "increments/s²", "quick stop deceleration (UNSIGNED32)", whole=False)
    v_max = _max_speed_m_s(pb)
    check_units(f"plant.encoder_resolution = {res:g} m at the maximum speed {v_max:g} m/s "
                "(1.5 × pressbrake.rapid_speed_m_s or 3 × pressbrake.return_speed_m_s)",
                math.ceil(v_max / res * 60.0), "increments/min", "max motor speed (UNSIGNED32)")


def _max_speed_m_s(pb: PressBrakeSection) -> float:
    """The maximum speed written to 0x6080: 1.5 × the fastest programmed speed (the return
    speed of Y2 may be up to twice that of Y1)."""
    return 1.5 * max(pb.rapid_speed_m_s, pb.return_speed_m_s * 2.0)


def planned_simulated_time_s(sc: Scenario, targets: BendTargets | None = None) -> float:
    """Simulated time of one bending cycle from ``plant.y1_start`` (``targets``, when
    already computed), s: the commissioning's cycle (the progress bar's total) and one
    program cycle of ``cosim cnc``; checked against ``limits.max_simulated_time_s``."""
    if targets is None:
        targets = bend_targets(sc.pressbrake, plant_value(sc, "sheet_top"),
                               plant_value(sc, "y1_start"))
    return targets.y1_m.size * _CYCLE_S


def drive_scenario(sc: Scenario) -> Scenario:
    """The scenario with the hydraulic drive scaling: 1 increment per "revolution", the feed
    constant and the scale = the encoder resolution, the force limit as 0x6072 of a rated
    force 0x6076 = 1.25 × the limit (so the limit is 800 ‰)."""
    res = plant_value(sc, "encoder_resolution")
    pb = sc.pressbrake
    gains = replace(sc.drive.gains, torque_limit_Nm=pb.force_limit_N)
    drive = replace(sc.drive, encoder_counts=1, scale_resolution_m=res,
                    rated_torque_Nm=1.25 * pb.force_limit_N, gains=gains)  # fmt: skip
    return replace(sc, drive=drive)


def _move(x0_m: float, x1_m: float, v_max_m_s: float, acc_m_s2: float) -> np.ndarray:
    """Trapezoidal (or triangular) move from x0 to x1, sampled at the end of each 1 ms."""
    dist = abs(x1_m - x0_m)
    if dist == 0.0:
        return np.array([x1_m])
    sign = 1.0 if x1_m >= x0_m else -1.0
    t_acc = v_max_m_s / acc_m_s2
    if dist < v_max_m_s * t_acc:
        t_acc = math.sqrt(dist / acc_m_s2)
        v_max_m_s = acc_m_s2 * t_acc
    t_const = (dist - v_max_m_s * t_acc) / v_max_m_s
    total = 2.0 * t_acc + t_const
    t = np.minimum(np.arange(1, math.ceil(total / _CYCLE_S) + 1) * _CYCLE_S, total)
    s = np.where(
        t < t_acc,
        0.5 * acc_m_s2 * t**2,
        np.where(t < t_acc + t_const, 0.5 * acc_m_s2 * t_acc**2 + v_max_m_s * (t - t_acc),
                 dist - 0.5 * acc_m_s2 * (total - t) ** 2),
    )  # fmt: skip
    return x0_m + sign * s


@dataclass(frozen=True)
class BendTargets:
    """CSP targets of the bending cycle, one per 1 ms cycle.

    Attributes
    ----------
    y1_m, y2_m : numpy.ndarray
        Targets of Y1 and Y2, m.
    press_start : int
        Index of the first pressing cycle (speed-change point passed).
    dwell_end : int
        Index of the last dwell cycle (depth measured here).
    return_end : int
        Index of the cycle at which both targets are back at the top.
    """

    y1_m: np.ndarray
    y2_m: np.ndarray
    press_start: int
    dwell_end: int
    return_end: int


def bend_targets(pb: PressBrakeSection, sheet_top_m: float, start_m: float = 0.0) -> BendTargets:
    """The bending cycle: rapid approach to ``speed_change_m`` above the sheet, pressing at
    ``press_speed_m_s`` with the Y1/Y2 offset ramped in proportionally to the pressing
    progress (same time profile on both sides), dwell, decompression, return (Y2 scaled so
    that both arrive together), then 200 ms holding at the top."""
    scp = sheet_top_m - pb.speed_change_m
    rapid = _move(start_m, scp, pb.rapid_speed_m_s, pb.rapid_acc_m_s2)
    mid = 0.5 * (pb.depth_Y1_m + pb.depth_Y2_m)
    press = _move(scp, mid, pb.press_speed_m_s, pb.press_acc_m_s2)
    heave = np.concatenate([rapid, press])
    progress = np.concatenate([np.zeros(rapid.size), (press - scp) / (mid - scp)])
    half = 0.5 * (pb.depth_Y2_m - pb.depth_Y1_m)
    n_dwell = max(1, round(pb.dwell_s / _CYCLE_S))
    y1 = np.concatenate([heave - half * progress, np.full(n_dwell, pb.depth_Y1_m)])
    y2 = np.concatenate([heave + half * progress, np.full(n_dwell, pb.depth_Y2_m)])
    dwell_end = y1.size - 1
    n_dec = max(1, round(pb.decompression_s / _CYCLE_S))
    lift = np.linspace(0.0, pb.decompression_m, n_dec + 1)[1:]
    y1 = np.concatenate([y1, pb.depth_Y1_m - lift])
    y2 = np.concatenate([y2, pb.depth_Y2_m - lift])
    ratio = (y2[-1] - start_m) / (y1[-1] - start_m)
    up1 = _move(float(y1[-1]), start_m, pb.return_speed_m_s, pb.rapid_acc_m_s2)
    up2 = _move(float(y2[-1]), start_m, pb.return_speed_m_s * ratio, pb.rapid_acc_m_s2 * ratio)
    n = max(up1.size, up2.size)
    up1 = np.concatenate([up1, np.full(n - up1.size + 200, start_m)])
    up2 = np.concatenate([up2, np.full(n - up2.size + 200, start_m)])
    return_end = y1.size + n - 1
    return BendTargets(np.concatenate([y1, up1]), np.concatenate([y2, up2]), rapid.size,
                       dwell_end, return_end)  # fmt: skip


def parallelism_deviation(following_error_y1: float, following_error_y2: float) -> float:
    """The Y1/Y2 parallelism deviation ``(y2 − y1) − (d2 − d1)`` from the following errors
    ``d − y`` of both sides (demand and position of one instant), m: the one definition of
    the CNC's watch, the recording's ``/pressbrake/parallelism_deviation``, the summary's
    ``bend.parallelism_max_m`` and the report (works on arrays as well)."""
    return following_error_y1 - following_error_y2


class BendCycle:
    """The CNC program of the bending cycle: both targets per cycle, the parallelism watch,
    and (in-process) a record of the plant's outputs.

    Parameters
    ----------
    cnc : CncAxisNode
        The CNC node, enabled in CSP with the two drives (Y1 first).
    targets : BendTargets
        The cycle.
    deviation_limit_m : float
        Parallelism limit; beyond it both axes are quick-stopped.
    plant : PlantStepper, optional
        The in-process plant, whose outputs :data:`RECORD` are kept each cycle; None when
        the machine is elsewhere (``cosim cnc``).
    """

    def __init__(
        self, cnc: CncAxisNode, targets: BendTargets, deviation_limit_m: float,
        plant: PlantStepper | None = None,
    ) -> None:
        self.cnc = cnc
        self.targets = targets
        self.limit = deviation_limit_m
        self.k = 0
        self.plant = plant
        self._index = [plant.output_index(n) for n in RECORD] if plant is not None else []
        self.rows: list[np.ndarray] = []
        self.deviation_m: list[float] = []
        self.tripped: str | None = None
        #: Simulation time of the first cycle (its first call), ns.
        self.t0_ns: int | None = None

    def targets_at(self, t_s: float) -> tuple[float, float]:
        """The targets of Y1 and Y2 that the actual positions latched at simulation time
        ``t_s`` answer: those of the cycle before (the drive takes a target at SYNC and
        reaches it over the cycle), as :meth:`cosim.machines.pressbrake.BendPrograms.demand_at`
        counts; NaN before the cycle started or for a NaN time, m."""
        if self.t0_ns is None or not math.isfinite(t_s):
            return math.nan, math.nan
        tg = self.targets
        k = round((t_s * 1e9 - self.t0_ns) * 1e-9 / _CYCLE_S) - 1
        k = min(max(k, 0), tg.y1_m.size - 1)
        return float(tg.y1_m[k]), float(tg.y2_m[k])

    def __call__(self, t_ns: int, actual: Any) -> tuple[float, float]:
        tg = self.targets
        if self.t0_ns is None:
            self.t0_ns = t_ns
        k = min(self.k, tg.y1_m.size - 1)
        if self.plant is not None:
            self.rows.append(self.plant.outputs[self._index].copy())
        a1, a2 = (ax.actual for ax in self.cnc.axes)
        if self.k > 0 and math.isfinite(a1.position_m) and math.isfinite(a2.position_m):
            d1, d2 = self.targets_at(a1.time_s)  # both latched at the same SYNC
            dev = parallelism_deviation(following_error(d1, a1.position_m),
                                        following_error(d2, a2.position_m))
            self.deviation_m.append(dev)
            if abs(dev) > self.limit and self.tripped is None:
                self.tripped = (
                    f"Y1/Y2 deviation {dev * 1e3:+.3f} mm beyond the limit "
                    f"{self.limit * 1e3:.3f} mm at t = {t_ns * 1e-9:.3f} s: quick stop of both "
                    "axes"
                )
                self.cnc.quick_stop(CommissioningError(self.tripped))
        self.k += 1
        return float(tg.y1_m[k]), float(tg.y2_m[k])

    def record(self) -> dict[str, np.ndarray]:
        """The recorded outputs by name (row i: the plant state before cycle i's targets)."""
        rec = np.array(self.rows) if self.rows else np.zeros((0, len(RECORD)))
        return {name: rec[:, i] for i, name in enumerate(RECORD)}


def bring_up(session: CommissioningSession, sc: Scenario) -> None:
    """Configure both drives in CSP (the bring-up writes the quick-stop deceleration 0x6085
    from ``drive.quick_stop_decel_m_s2``), write the max speed, enable."""
    pb = sc.pressbrake
    res = plant_value(sc, "encoder_resolution")
    session.configure(OperationMode.CSP)
    v_max = _max_speed_m_s(pb)
    rpm = math.ceil(v_max / res * 60.0)  # 0x6080 in rpm of 1 inc/"rev"
    for node in range(len(session.cnc.axes)):
        session.sdo_write((0x6080, 0, rpm), node=node)
    session.event(f"0x6080 max motor speed = {rpm} rpm of 1 inc/rev ({v_max:.4g} m/s) on both "
                  "drives by SDO")
    session.cnc.per_drive_hold = True
    session.enable()


@dataclass(frozen=True)
class HydraulicFrf:
    """The plant-level FRF the hydraulic natural frequency is identified from.

    Attributes
    ----------
    frf : Frf
        H1 of the cylinder velocity v1 (m/s) over the spool position xv1 (normalised, 1),
        every line of the 4 Hz grid.
    fit : RationalFit
        The two-pole rational fit over 40-140 Hz.
    f_Hz : float
        The fitted natural frequency, Hz.
    position_m : float
        Mean position of Y1 during the measurement, m.
    min_coherence : float
        Minimum coherence on the excited lines.
    """

    frf: Frf
    fit: RationalFit
    f_Hz: float
    position_m: float
    min_coherence: float


def hydraulic_frf(fmu_path: Path, parameters: dict[str, Any]) -> HydraulicFrf:
    """The hydraulic natural frequency by FRF at the plant level (module docstring, step 3),
    with the FRF and its fit (for the plot)."""
    fs_Hz, tick_ns = 8000.0, 125_000
    u0, amp, period_s, periods = 0.2, 0.0015, 0.25, 4
    freqs = np.arange(40.0, 140.0 + 1e-9, 4.0)
    phases = np.random.default_rng(1).uniform(0.0, 2 * np.pi, freqs.size)
    n_period = round(period_s * fs_Hz)
    n_settle, n_meas = 3 * n_period, periods * n_period
    k = np.arange(n_settle + n_meas)
    exc = amp * np.sin(2 * np.pi * freqs[None, :] * (k[:, None] / fs_Hz) + phases).sum(axis=1)
    exc[: 2 * n_period] = 0.0
    # mid-stroke start, no sheet (the ram passes through it)
    params = {k_: v for k_, v in parameters.items() if not k_.startswith("hy")}
    with FmuSlave(fmu_path) as fmu:
        fmu.initialize({**params, "y1_start": 0.105, "y2_start": 0.105, "F_b": 0.0})
        pin = fmu.real_port(["u1", "u2"])
        pout = fmu.real_port(["xv1", "v1", "y1"])
        rec = np.empty((n_meas, 3))
        for i in range(k.size):
            pin.values[:] = u0 + exc[i]
            fmu.set_port(pin)
            fmu.do_step(tick_ns)
            if i >= n_settle:
                rec[i - n_settle] = fmu.get_port(pout)
    frf = h1_frf(rec[:, 0], rec[:, 1], fs_Hz, nperseg=n_period, noverlap=0, window="boxcar",
                 input_label="x_v1", output_labels=["v_1"], input_unit="1",
                 output_units=["m/s"])
    fit = fit_rational(frf, (40.0, 140.0), 0, 2, fit_delay=False)
    mode = dominant_mode(fit)
    lines = np.isin(np.round(frf.f_Hz, 6), np.round(freqs, 6))
    coherence = float(frf.coherence[lines].min()) if frf.coherence is not None else math.nan
    return HydraulicFrf(frf, fit, float(mode.f_Hz), float(rec[:, 2].mean()), coherence)


def measure_natural_frequency(
    fmu_path: Path, parameters: dict[str, Any]
) -> tuple[float, float, float]:
    """The hydraulic natural frequency by FRF at the plant level (module docstring, step 3).

    Returns
    -------
    tuple of float
        (f_measured_Hz, mean position y_m, minimum coherence on the excited lines).
    """
    h = hydraulic_frf(fmu_path, parameters)
    return h.f_Hz, h.position_m, h.min_coherence


def run_pressbrake(sc: Scenario, out_dir: Path, *, progress: bool = True) -> CommissioningResult:
    """Run the press-brake commissioning and write its results into ``out_dir``.

    Raises
    ------
    cosim.errors.ScenarioError
        For bad input, before anything runs (:func:`check_pressbrake`).
    cosim.errors.CommissioningError
        If a step fails, e.g. the parallelism watch quick-stopped both axes.
    """
    check_pressbrake(sc)
    t_wall0 = time.perf_counter()
    pb = sc.pressbrake
    dsc = drive_scenario(sc)
    sheet = plant_value(sc, "sheet_top")
    start = plant_value(sc, "y1_start")
    targets = bend_targets(pb, sheet, start)
    images = [f"{ENTITY}/plots/{name}" for name in PLOTS]
    # the session's entities: ENTITY for the first axis, /pressbrake/<name> for the second
    y2 = f"{ENTITY.rsplit('/', 1)[0]}/{sc.axes[1].name}"
    derived = [DerivedSignal(PARALLELISM, "m", (f"{ENTITY}/following_error",
                                                f"{y2}/following_error"),
                             parallelism_deviation)]
    session = CommissioningSession(dsc, out_dir, entity=ENTITY, blueprint_images=images,
                                   total_sim_s=planned_simulated_time_s(sc, targets),
                                   progress=progress, derived=derived)
    with session:
        try:
            bring_up(session, sc)
            t0_ns = session.master.clock.time_ns
            cycle = BendCycle(session.cnc, targets, pb.deviation_limit_m,
                              plant=session.machine.plant)
            # the demands the recorder takes at each latch instant: the targets answered
            session.demand_at[0] = lambda t_s: cycle.targets_at(t_s)[0]
            session.demand_at[1] = lambda t_s: cycle.targets_at(t_s)[1]
            n0 = len(session.signals.t_ns)
            session.step_done("bring-up (CSP)")
            session.event("bending cycle started")
            session.run(targets.y1_m.size, cycle)
            session.event("bending cycle done")
            session.step_done("bending cycle")
        except BaseException as err:
            session.stop(err)
            raise
        session.stop()
        rec = cycle.record()
        rec_t_ns = t0_ns + np.arange(len(rec["y1"]), dtype=np.int64) * session.master.clock.cycle_ns
        if session.recorder is not None:
            _log_recording(session, rec, rec_t_ns, plant_value(sc, "span"))
        hfrf = hydraulic_frf(session.machine.fmu_path, sc.plant)
        f_meas, y_mean, coherence = hfrf.f_Hz, hfrf.position_m, hfrf.min_coherence
        params = hyd.PressBrakeParameters.defaults(**{
            k: v for k, v in sc.plant.items() if k in hyd.PressBrakeParameters.__dataclass_fields__
        })
        f_formula = hyd.natural_frequency(y_mean, params) / (2 * math.pi)
        result = _analyse(sc, session, cycle, rec, targets, (f_meas, f_formula, y_mean, coherence),
                          out_dir, hfrf, n0)
        session.step_done("natural frequency, analysis and plots")
        if session.recorder is not None:
            for name, file in PLOTS.items():
                if (out_dir / file).exists():
                    session.recorder.image(f"{ENTITY}/plots/{name}", out_dir / file)
        result.summary["wall_time_s"] = time.perf_counter() - t_wall0
    result.write_summary()
    if sc.output.report:
        from cosim.commissioning.pressbrake_report import write_pressbrake_report

        write_pressbrake_report(result, out_dir)
        session.step_done("report")
    return result


def _log_recording(session: CommissioningSession, rec: dict[str, np.ndarray],
                   t_ns: np.ndarray, span_m: float) -> None:
    r = session.recorder
    assert r is not None
    if t_ns.size == 0:
        return
    from cosim.rerun_conventions import DISPLAY_UNITS, display_entity
    from cosim.rerun_layouts import PRESSBRAKE_PLANT_DISPLAY

    for name in RECORD:
        unit = "Pa" if name.startswith("p") else "N" if name.startswith(("F", "hy")) else (
            "rad" if name == "tilt" else "m")
        r.series(f"/pressbrake/plant/{name}", t_ns, rec[name], unit=unit)
        # beside the SI series, the one the views show: bar, kN, mm, degrees
        suffix = PRESSBRAKE_PLANT_DISPLAY.get(name)
        if suffix is not None:
            shown, factor = DISPLAY_UNITS[suffix]
            r.series(display_entity(f"/pressbrake/plant/{name}", suffix), t_ns,
                     np.asarray(rec[name]) * factor, name=name, unit=shown)
    # the ram as a 3D box: x along the span, z up; heave moves it down, tilt about y
    half = 0.5 * rec["tilt"]
    quat = np.column_stack([np.zeros_like(half), np.sin(half), np.zeros_like(half), np.cos(half)])
    trans = np.column_stack([np.zeros_like(half), np.zeros_like(half), -rec["heave"]])
    r.ram_3d("/pressbrake/ram", t_ns, trans, quaternion_xyzw=quat,
             half_size_m=(0.5 * span_m + 0.2, 0.05, 0.4))


#: Depth error accepted after the dwell on each side, m.
DEPTH_TOLERANCE_M = 1e-5
#: Overshoot into the sheet accepted up to the end of the dwell, m.
OVERSHOOT_LIMIT_M = 5e-5
#: Supply pressure band around ``plant.p_s`` (the accumulator's ±10 %).
SUPPLY_BAND = 0.1
#: Deviation of the measured hydraulic natural frequency from its formula accepted, %.
NATURAL_FREQUENCY_TOLERANCE_PERCENT = 5.0


def pressbrake_verdicts(sc: Scenario, summary: dict[str, Any]) -> list[Verdict]:
    """The press brake's criteria from its summary: depth on both sides, overshoot, the
    parallelism against the CNC's deviation limit, the supply band, each cap pressure
    against its axis controller's limit ``plant.hy<i>_p_limit``, the natural frequency
    against its formula, and the bus fit."""
    b, sp, h = summary["bend"], summary["supply_pressure"], summary["hydraulic"]
    p_s = plant_value(sc, "p_s")
    out = [at_most(f"{side} depth error after the dwell (absolute)", abs(e),
                   DEPTH_TOLERANCE_M, "m")
           for side, e in zip(("Y1", "Y2"), b["depth_error_m"], strict=True)]
    out += [at_most(f"{side} peak following error within the drive's following error "
                    "window (0x6065)", e, b["following_error_window_m"], "m")
            for side, e in zip(("Y1", "Y2"), b["following_error_max_m"], strict=True)]
    out += [
        at_most("overshoot into the sheet", b["max_overshoot_m"], OVERSHOOT_LIMIT_M, "m"),
        at_most("Y1/Y2 parallelism deviation (the CNC's watch limit)", b["parallelism_max_m"],
                sc.pressbrake.deviation_limit_m, "m"),
        at_least("supply pressure, minimum (−10 % of plant.p_s)", sp["min_Pa"],
                 (1 - SUPPLY_BAND) * p_s, "Pa"),
        at_most("supply pressure, maximum (+10 % of plant.p_s)", sp["max_Pa"],
                (1 + SUPPLY_BAND) * p_s, "Pa"),
    ]
    out += [at_most(f"Y{i} cap pressure (the axis controller's limit hy{i}_p_limit)", p,
                    limit, "Pa")
            for i, (p, limit) in enumerate(zip(b["cap_pressure_max_Pa"],
                                               b["cap_pressure_limit_Pa"], strict=True), 1)]
    out.append(at_most("hydraulic natural frequency: deviation from √(β(A_A²/V_A + "
                       "A_B²/V_B)/m) (absolute)",
                       abs(100.0 * (h["wn_measured_Hz"] / h["wn_formula_Hz"] - 1.0)),
                       NATURAL_FREQUENCY_TOLERANCE_PERCENT, "%"))
    return out + bus_fit_of(summary)


def _analyse(sc: Scenario, session: CommissioningSession, cycle: BendCycle,
             rec: dict[str, np.ndarray], tg: BendTargets,
             wn: tuple[float, float, float, float], out_dir: Path,
             hfrf: HydraulicFrf | None = None, n0: int = 0) -> CommissioningResult:
    pb = sc.pressbrake
    span = plant_value(sc, "span")
    d = tg.dwell_end + 1  # row d: the plant after the last dwell cycle's targets
    y1, y2 = rec["y1"], rec["y2"]
    depth_error = [float(y1[d] - pb.depth_Y1_m), float(y2[d] - pb.depth_Y2_m)]
    tilt_program = math.asin((pb.depth_Y2_m - pb.depth_Y1_m) / span)
    overshoot = max(float(np.max(y1[: d + 1]) - pb.depth_Y1_m),
                    float(np.max(y2[: d + 1]) - pb.depth_Y2_m), 0.0)  # fmt: skip
    n = min(len(y1), tg.y1_m.size + 1)
    # the recorded deviation over the cycle (from sample n0, the first of the cycle)
    t_rec = session.signals.t_ns[n0:] * 1e-9
    parallelism = peak_error(t_rec, session.signals.values(PARALLELISM)[n0:])
    start = plant_value(sc, "y1_start")
    after = np.flatnonzero((np.arange(n) > d) & (np.abs(y1[:n] - start) < 0.1e-3)
                           & (np.abs(y2[:n] - start) < 0.1e-3))  # fmt: skip
    cycle_time = float(after[0]) * _CYCLE_S if after.size else math.nan
    f_meas, f_formula, y_mean, coherence = wn
    summary: dict[str, Any] = {
        "machine": sc.machine.name,
        "hydraulic": {"wn_measured_Hz": f_meas, "wn_formula_Hz": f_formula,
                      "position_m": y_mean, "min_coherence": coherence,
                      "method": "plant-level FRF v1/xv1, multisine 40-140 Hz on 0.2 valve "
                                "opening, 2-pole rational fit"},
        "bend": {
            "depth_Y1_m": pb.depth_Y1_m, "depth_Y2_m": pb.depth_Y2_m,
            "depth_error_m": depth_error,
            "tilt_rad": float(rec["tilt"][d]), "tilt_program_rad": tilt_program,
            "max_overshoot_m": overshoot,
            "parallelism_max_m": parallelism,
            "cycle_time_s": cycle_time,
            "bend_force_max_N": [float(np.max(rec["F_bend1"])), float(np.max(rec["F_bend2"]))],
            "cap_pressure_max_Pa": [float(np.max(rec["pA1"])), float(np.max(rec["pA2"]))],
        },
        "supply_pressure": {"min_Pa": float(np.min(rec["p_supply"])),
                            "max_Pa": float(np.max(rec["p_supply"]))},
        "bus": {"bitrate": sc.bus.bitrate, "load_percent": session.load.mean_percent(),
                "frames": session.bus_trace.count, "axes": len(session.cnc.axes)},
        # classic CAN 125 k..1 M and CAN FD over both axes as brought up
        "bus_load_table": run_entry([axis.config for axis in session.cnc.axes],
                                    sc.bus.bitrate, session.cnc.heartbeat_ms),
        "realtime_factor": session.timing.realtime_factor,
        "simulated_time_s": session.master.clock.time_s,
    }
    # the recorded following errors of Y1 and Y2 over the cycle
    fe = [peak_error(t_rec, session.signals.values(e)[n0:])
          for e in session.units if e.endswith("/following_error")]
    summary["bend"]["following_error_max_m"] = fe
    summary["bend"]["following_error_window_m"] = sc.drive.following_error_window_m
    slave = session.machine.plant.slave
    summary["bend"]["cap_pressure_limit_Pa"] = [float(slave.get(f"hy{i}_p_limit"))
                                                for i in (1, 2)]
    p_s = plant_value(sc, "p_s")
    result = CommissioningResult(summary=summary, out_dir=out_dir,
                                 verdicts=pressbrake_verdicts(sc, summary))
    result.artifacts.update(record=rec, targets=tg, deviation=np.array(cycle.deviation_m),
                            events=session.events, hydraulic_frf=hfrf)  # fmt: skip
    _plots(result, out_dir, pb.deviation_limit_m, p_s, session.signals.values(PARALLELISM)[n0:])
    return result


def _plots(result: CommissioningResult, out_dir: Path, deviation_limit_m: float,
           supply_nominal_Pa: float, parallelism_m: np.ndarray | None = None) -> None:
    """``parallelism_m``: the recorded parallelism deviation over the cycle, one sample per
    cycle (the summary's ``bend.parallelism_max_m`` is its peak); without it the CNC
    watch's own deviations (artifact ``deviation``) are drawn."""
    from cosim.plots import Level, Mark, bode_plot, time_plot

    rec = result.artifacts["record"]
    tg: BendTargets = result.artifacts["targets"]
    b = result.summary["bend"]
    n = len(rec["y1"])
    t = np.arange(n) * _CYCLE_S
    prog_off = np.concatenate([[0.0], tg.y2_m - tg.y1_m])[:n]
    if prog_off.size < n:
        prog_off = np.concatenate([prog_off, np.full(n - prog_off.size, prog_off[-1])])
    plant_um = ((rec["y2"] - rec["y1"]) - prog_off) * 1e6
    # the deviation the CNC watches (and the table reports): sample j after cycle j, row j + 1
    dev = np.asarray(result.artifacts["deviation"] if parallelism_m is None else parallelism_m,
                     dtype=float)[: max(0, n - 1)]
    par_um = np.full(n, np.nan)
    par_um[1:1 + dev.size] = dev * 1e6
    marks: list[Mark] = []
    if n:
        for i, side in ((0, "Y1"), (1, "Y2")):
            k = int(np.argmax(rec[f"F_bend{i + 1}"]))
            marks.append(Mark(t[k], rec[f"F_bend{i + 1}"][k] * 1e-3,
                              f"max bending force {side} {b['bend_force_max_N'][i] * 1e-3:.1f} kN "
                              "(table)", panel=2, color=("tab:blue", "tab:orange")[i]))
        if np.any(np.isfinite(par_um)):
            k = int(np.nanargmax(np.abs(par_um)))
            marks.append(Mark(t[k], par_um[k], f"max |parallelism deviation| "
                              f"{b['parallelism_max_m'] * 1e6:.1f} µm (table)", panel=3))
    lim_um = deviation_limit_m * 1e6
    time_plot(
        out_dir / PLOTS["bend"], t,
        {"Y1": rec["y1"] * 1e3, "Y2": rec["y2"] * 1e3,
         "cap pressure pA1 (Y1)": rec["pA1"] * 1e-5, "cap pressure pA2 (Y2)": rec["pA2"] * 1e-5,
         "supply pressure": rec["p_supply"] * 1e-5,
         "sheet bending force at Y1": rec["F_bend1"] * 1e-3,
         "sheet bending force at Y2": rec["F_bend2"] * 1e-3,
         "cylinder force of Y1 pA·A_A − pB·A_B (axis firmware)": rec["hy1_force"] * 1e-3,
         "cylinder force of Y2 pA·A_A − pB·A_B (axis firmware)": rec["hy2_force"] * 1e-3,
         "(y2 − y1) − (d2 − d1), TPDO positions, as the CNC watches it": par_um,
         "the same from the plant positions": plant_um},
        title="Bending cycle: positions, pressures, forces, parallelism",
        panels=[["Y1", "Y2"], ["cap pressure pA1 (Y1)", "cap pressure pA2 (Y2)",
                               "supply pressure"],
                ["sheet bending force at Y1", "sheet bending force at Y2",
                 "cylinder force of Y1 pA·A_A − pB·A_B (axis firmware)",
                 "cylinder force of Y2 pA·A_A − pB·A_B (axis firmware)"],
                ["(y2 − y1) − (d2 − d1), TPDO positions, as the CNC watches it",
                 "the same from the plant positions"]],
        ylabels=["ram position y (down) [mm]", "pressure p (gauge) [bar]", "force F [kN]",
                 "parallelism deviation [µm]"],
        xlabel="time t from the start of the bending cycle [s]",
        styles={"sheet bending force at Y1": {"color": "tab:blue"},
                "sheet bending force at Y2": {"color": "tab:orange"},
                "cylinder force of Y1 pA·A_A − pB·A_B (axis firmware)":
                    {"color": "tab:blue", "ls": "--", "lw": 0.9},
                "cylinder force of Y2 pA·A_A − pB·A_B (axis firmware)":
                    {"color": "tab:orange", "ls": "--", "lw": 0.9},
                "the same from the plant positions": {"ls": "--", "lw": 0.9}},
        levels=[Level(0.9 * supply_nominal_Pa * 1e-5, "supply tolerance ±10 % of p_s",
                      panel=1, color="tab:green"),
                Level(1.1 * supply_nominal_Pa * 1e-5, "_nolegend_", panel=1,
                      color="tab:green"),
                Level(lim_um, f"deviation limit ±{lim_um:g} µm (CNC quick stop)", panel=3,
                      symmetric=True)],
        marks=marks,
        figsize_in=(13.0, 11.0),
    )  # fmt: skip
    hfrf: HydraulicFrf | None = result.artifacts.get("hydraulic_frf")
    if hfrf is not None:
        h = result.summary["hydraulic"]
        bode_plot(
            out_dir / PLOTS["hydraulic_frf"], [hfrf.frf.band(40.0, 140.0)],
            fits={"two-pole rational fit": hfrf.fit},
            title=(f"Hydraulic natural frequency: plant FRF v1/xv1 at y = "
                   f"{h['position_m'] * 1e3:.1f} mm (multisine 40-140 Hz)"),
            labels=["measured H1 (plant FMU, excited lines)"], quantities=["v_1/x_v1"],
            f_range_Hz=(30.0, 160.0),
            freq_marks_Hz=[(h["wn_measured_Hz"], (f"ω_h measured: f = "
                                                  f"{h['wn_measured_Hz']:.2f} Hz (table)")),
                           (h["wn_formula_Hz"], (f"ω_h formula: f = "
                                                 f"{h['wn_formula_Hz']:.2f} Hz (table)"))])


__all__ = [
    "BendCycle",
    "BendTargets",
    "HydraulicFrf",
    "bend_targets",
    "bring_up",
    "check_pressbrake",
    "drive_scenario",
    "hydraulic_frf",
    "measure_natural_frequency",
    "parallelism_deviation",
    "plant_value",
    "pressbrake_verdicts",
    "run_pressbrake",
]
