"""Virtual commissioning of the rack-and-pinion master–slave axis (the paper, docs/physics.md §2).

Over the bus, as on the machine of the paper:

1. **bring-up** of both drives (master node 1, slave node 2) in CSV; the slave follows the
   master's speed setpoint and the torque equalisation (preload) runs in the drives;
2. **tension torque** M_T written by SDO at run time (0x2300.1, % of the rated torque), then
   the axis held by the CNC's position P loop on the linear scale at 1 kHz;
3. the **static preload torques** of both motors read from their TPDOs (opposite signs);
4. the **shaker at the tool tip**: a chirp 25→100 Hz over 20 s, 4 sweeps, 70→60 N, with a
   synchronous acquisition of force, tool-tip acceleration, scale and both motor encoders at
   the drive tick; H1 accelerance with coherence, and the 35 Hz mode fitted together with
   the 32 Hz one (f, ζ, modal stiffness, modal mass).

The python-control/NumPy model of the same plant and controller
(:mod:`cosim.analysis.rackpinion_model`) stands beside each figure with its deviation. The
model's plant is built from every parameter value of the running FMU (the modal table
included); what of the plant it does not represent (backlash, ...) is listed in the
summary (``analytic.unmodelled_parameters``) and stated in the report.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from cosim.analysis.deviation import deviation_fields
from cosim.analysis.frf import Frf, h1_frf, zoh_aligned
from cosim.analysis.modal import Mode, fit_modes
from cosim.analysis.motion_metrics import peak_error
from cosim.busload_report import run_entry
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.session import CommissioningSession
from cosim.commissioning.shaker import InstrumentedPlant, Shaker
from cosim.commissioning.verdict import Verdict, at_most, bus_fit_of
from cosim.fmu import FmuSlave
from cosim.machine import OBJ_TENSION_TORQUE
from cosim.scenario import GainsSection, Scenario
from drivers.busload import PeriodicFrame, bus_load_percent
from drivers.cia402 import OperationMode

if TYPE_CHECKING:
    from cosim.rerun_layouts import Scene3D  # rerun is loaded when a recording is made

ENTITY = "/rackpinion/x"
#: 1 (m/min)/mm in 1/s.
KV_UNIT_1_S = 1000.0 / 60.0
TRACES = ["tr_F_tool", "tr_a_tool", "tr_x_tool", "tr_x_scale", "tr_theta_m1", "tr_theta_m2"]
PLOTS = {"compliance": "frf_tool_tip.png", "preload": "preload_torques.png"}
TOOL_MODE_HZ = 35.7  # the ram mode of the paper's Table 2


def pinion_radius_m(sc: Scenario) -> float:
    """Rack travel per motor radian, m/rad (scenario ``plant.r_pinion`` or the FMU's 2 mm)."""
    return float(sc.plant.get("r_pinion", 0.002))


def drive_scenario(sc: Scenario) -> Scenario:
    """The scenario with the paper's settings turned into drive gains and plant parameters.

    The drive firmware works in m/s of the carriage (feed constant 2π·r per revolution), so a
    PI gain Kp in N m s/rad on the motor speed is Kp/r in N m/(m/s), Ki = Kp/(Ti·r), with the
    current loop a unit gain (Ka = Kt = 1: the PI output is the torque). The equalisation gain
    in (rad/s)/(N m) becomes r·Kp_pl in (m/s)/(N m).
    """
    rp = sc.rackpinion
    r = pinion_radius_m(sc)
    gains = GainsSection(
        Kp=rp.Kp_Nms_rad / r, Ki=rp.Kp_Nms_rad / (rp.Ti_s * r), Ka=1.0, Kt=1.0,
        torque_limit_Nm=rp.torque_limit_Nm, current_tau_s=0.0,
    )
    plant = {
        **sc.plant, "pl_enable": True, "pl_follow": True, "pl_Kp": rp.preload_Kp * r,
        "pl_Ti": rp.preload_Ti_s, "pl_K_TM": rp.K_TM, "pl_K_TS": rp.K_TS,
    }
    return replace(sc, drive=replace(sc.drive, gains=gains), plant=plant)


class PositionHold:
    """The CNC position P loop holding the axis on the linear scale; records both torques.

    Parameters
    ----------
    x_hold_m : float
        Position to hold, m.
    Kv_1_s : float
        Position gain, 1/s.
    session : CommissioningSession
        For the torques of both drives (TPDO 0x6077).
    """

    def __init__(self, x_hold_m: float, Kv_1_s: float, session: CommissioningSession) -> None:
        self.x_hold = x_hold_m
        self.Kv = Kv_1_s
        self.axes = session.cnc.axes
        self.torques: list[tuple[float, float]] = []

    def __call__(self, t_ns: int, actual: Any) -> float:
        self.torques.append((self.axes[0].actual.torque_Nm, self.axes[1].actual.torque_Nm))
        return self.Kv * (self.x_hold - actual.scale_position_m)


def mode_dict(m: Mode) -> dict[str, float]:
    """A fitted mode as the summary and the sweep table report it (SI, ζ a fraction; a
    modal stiffness or mass the fit could not give is NaN, null in JSON)."""
    nan = float("nan")
    k, mass = m.modal_stiffness_N_per_m, m.modal_mass_kg
    return {"f_Hz": m.f_Hz, "wn_rad_s": m.wn_rad_s, "zeta": m.zeta,
            "modal_stiffness_N_per_m": nan if k is None else k,
            "modal_mass_kg": nan if mass is None else mass}


def tool_tip_frf(traces: dict[str, np.ndarray], tick_s: float, sweep_samples: int) -> Frf:
    """H1 accelerance a_tool/F_tool ((m/s²)/N), one Welch segment per sweep (boxcar: the
    chirp starts and ends inside each segment, so the average is leakage-free).

    The force sample k is held over tick k and the response is sampled at its end, so the
    sequences relate as ``G·H_zoh·e^{jωT} = G·(e^{jωT} − 1)/(jωT)``; that factor (0.8° at
    35 Hz) is divided out (:func:`cosim.analysis.frf.zoh_aligned`), giving the continuous
    FRF a shaker measurement gives."""
    frf = h1_frf(traces["tr_F_tool"], traces["tr_a_tool"], 1.0 / tick_s,
                 nperseg=sweep_samples, noverlap=0, window="boxcar", detrend="constant",
                 input_label="F_tool", output_labels=["a_tool"], input_unit="N",
                 output_units=["m/s2"])
    return zoh_aligned(frf, tick_s)


def fit_tool_tip_modes(
    frf: Frf, band_Hz: tuple[float, float], n_modes: int,
    frf_kind: Literal["compliance", "mobility", "accelerance"] = "accelerance",
) -> tuple[Mode, list[Mode], Any]:
    """The 35 Hz tool-tip mode (fitted with its neighbours), all fitted modes, and the fit."""
    fit = fit_modes(frf, band_Hz, n_modes, frf_kind=frf_kind)
    tool = min(fit.modes, key=lambda m: abs(m.f_Hz - TOOL_MODE_HZ))
    return tool, fit.modes, fit


def controller_settings(sc: Scenario) -> Any:
    """The scenario's controller in the paper's units, as the linear model and the LFT
    prediction take it (:class:`cosim.analysis.rackpinion_model.ControllerSettings`)."""
    from cosim.analysis.rackpinion_model import ControllerSettings
    from drivers.preload import PreloadGains

    rp = sc.rackpinion
    return ControllerSettings(
        Kp=rp.Kp_Nms_rad, Ti_s=rp.Ti_s, Kv=rp.Kv_m_min_mm * KV_UNIT_1_S,
        tension_torque_Nm=abs(rp.preload_percent) / 100.0 * sc.drive.rated_torque_Nm,
        preload=PreloadGains(Kp=rp.preload_Kp, Ti_s=rp.preload_Ti_s, K_TM=rp.K_TM, K_TS=rp.K_TS),
        velocity_tick_s=sc.timing.drive_tick_us * 1e-6,
        position_cycle_s=sc.timing.bus_cycle_us * 1e-6,
    )


def plant_parameter_values(slave: FmuSlave) -> dict[str, float | int | bool]:
    """Every parameter of the plant FMU (causality ``parameter``) as the FMU holds it now.

    Parameters
    ----------
    slave : cosim.fmu.FmuSlave
        The running plant FMU.
    """
    return {name: slave.get(name) for name in slave.variable_names
            if slave.variable(name).causality == "parameter"}  # fmt: skip


def _analytic(sc: Scenario, values: dict[str, float | int | bool]) -> dict[str, Any]:
    """The model's tool-tip modes from the FMU's parameter ``values``, and what it omits."""
    from cosim.analysis.rackpinion_model import rackpinion_parameters_from_plant, tool_tip_modes

    p, unmodelled = rackpinion_parameters_from_plant(values)
    sh = sc.experiments.shaker
    band = (float(sh.band_Hz[0]), float(sh.band_Hz[1]))
    modes = tool_tip_modes(p, controller_settings(sc), band_Hz=band, n_modes=sh.n_modes)
    tool = min(modes, key=lambda m: abs(m.f_Hz - TOOL_MODE_HZ))
    return {"tool_tip_mode": mode_dict(tool), "modes": [mode_dict(m) for m in modes],
            "unmodelled_parameters": unmodelled}


def planned_simulated_time_s(sc: Scenario) -> float:
    """Simulated time of the commissioning, s: settling under the position loop, then the
    shaker's sweeps (the progress bar's total; checked against
    ``limits.max_simulated_time_s`` before the run)."""
    sh = sc.experiments.shaker
    return sh.settle_s + sh.duration_s * sh.repeats + 0.1


def run_rackpinion(sc: Scenario, out_dir: Path, *, progress: bool = True) -> CommissioningResult:
    """Run the rack-and-pinion commissioning and write its results into ``out_dir``.

    Raises
    ------
    cosim.errors.CommissioningError
        If a step fails; the files written so far are kept.
    """
    t_wall0 = time.perf_counter()
    sh = sc.experiments.shaker
    rp = sc.rackpinion
    dsc = drive_scenario(sc)
    total = planned_simulated_time_s(sc)
    images = [f"{ENTITY}/plots/{name}" for name in PLOTS]
    session = CommissioningSession(dsc, out_dir, entity=ENTITY, blueprint_images=images,
                                   total_sim_s=total, progress=progress)
    with session:
        scene = _log_scene(session)
        plant = InstrumentedPlant(session.machine.plant, TRACES)
        session.master.plant = plant
        clock = session.master.clock
        tick_s = clock.tick_ns * 1e-9
        try:
            session.configure(OperationMode.CSV)
            session.enable()
            session.sdo_write((OBJ_TENSION_TORQUE, 1, rp.preload_percent))
            session.event(f"tension torque M_T = {rp.preload_percent} % by SDO 0x2300.1")
            session.step_done("bring-up (CSV) and preload")
            hold = PositionHold(session.cnc.axis.actual.scale_position_m,
                                rp.Kv_m_min_mm * KV_UNIT_1_S, session)
            x_hold = hold.x_hold
            session.demand_at[0] = lambda t_s: x_hold  # recorded: the hold's error
            n0 = len(session.signals.t_ns)
            session.run(max(1, round(sh.settle_s * 1e9 / clock.cycle_ns)), hold)
            shaker = Shaker(sh.f_start_Hz, sh.f_end_Hz, sh.duration_s, sh.repeats,
                            sh.amplitude_start_N, sh.amplitude_end_N, tick_s)
            plant.start(shaker)
            session.event(f"shaker {sh.f_start_Hz}-{sh.f_end_Hz} Hz, {sh.repeats} x "
                          f"{sh.duration_s} s")
            n = math.ceil(len(shaker.force_N) / plant.n)
            session.run(n, hold)
            traces = plant.stop()
            session.step_done("shaker test")
        except BaseException as err:
            session.stop(err)
            raise
        session.stop()
        result = _analyse(sc, session, hold, traces, shaker.sweep_samples, tick_s, out_dir,
                          n0)
        session.step_done("analysis and plots")
        if session.recorder is not None:
            _log_traces(session, traces, clock.tick_ns)
            _log_slave_torque(session, hold, n0)
            _log_scene_poses(session, scene, traces,
                             daq_times(len(traces["tr_x_tool"]), clock.tick_ns,
                                       clock.time_ns))
            for name, file in PLOTS.items():
                if (out_dir / file).exists():
                    session.recorder.image(f"{ENTITY}/plots/{name}", out_dir / file)
        result.summary["wall_time_s"] = time.perf_counter() - t_wall0
    result.write_summary()
    if sc.output.report:
        from cosim.commissioning.rackpinion_report import write_rackpinion_report

        write_rackpinion_report(result, out_dir)
        session.step_done("report")
    return result


def daq_times(n: int, tick_ns: int, t_end_ns: int) -> np.ndarray:
    """The time stamps of an acquisition of ``n`` samples, one per drive tick, the last at
    ``t_end_ns`` (the simulation time when it was stopped), int64 ns."""
    return t_end_ns - tick_ns * np.arange(n - 1, -1, -1, dtype=np.int64)


def _log_traces(session: CommissioningSession, traces: dict[str, np.ndarray], tick_ns: int) -> None:
    n = len(traces["tr_F_tool"])
    if n == 0 or session.recorder is None:
        return
    t = daq_times(n, tick_ns, session.master.clock.time_ns)
    units = {"tr_F_tool": "N", "tr_a_tool": "m/s²", "tr_x_tool": "m", "tr_x_scale": "m",
             "tr_theta_m1": "rad", "tr_theta_m2": "rad"}
    for name, values in traces.items():
        session.recorder.series(f"{ENTITY}/daq/{name[3:]}", t, values, unit=units[name])
    for name in ("tr_x_scale", "tr_x_tool"):  # the views show these in µm
        session.recorder.series(f"{ENTITY}/daq/{name[3:]}_um", t, traces[name] * 1e6,
                                name=name[3:], unit="µm")


def _log_scene(session: CommissioningSession,
               label: str = "ram deflection: drawn magnified during the shaker test",
               ) -> Scene3D | None:
    """The axis in 3D (:func:`cosim.rerun_layouts.rackpinion_scene`): the rail, the carriage
    and the ram logged before the run, with the label ``label``; None without a
    recording."""
    if session.recorder is None:
        return None
    from cosim.rerun_layouts import rackpinion_scene

    scene = rackpinion_scene([ENTITY])
    scene.log_static(session.recorder, label)
    return scene


def ram_tilt_quaternions(deflection_m: np.ndarray, factor: float,
                         length_m: float) -> np.ndarray:
    """The rotation about y of a ram hanging down ``length_m`` from its pivot that moves its
    tip by ``factor × deflection_m`` along +x (clipped to ±``length_m``).

    Parameters
    ----------
    deflection_m : numpy.ndarray
        Tool-tip deflection, m, shape ``(n,)``.
    factor : float
        Magnification.
    length_m : float
        Ram length, pivot to tip, m.

    Returns
    -------
    numpy.ndarray
        Quaternions, scalar last, shape ``(n, 4)``.
    """
    tilt = -np.arcsin(np.clip(factor * np.asarray(deflection_m, dtype=np.float64) / length_m,
                              -1.0, 1.0))
    zero = np.zeros_like(tilt)
    return np.column_stack([zero, np.sin(0.5 * tilt), zero, np.cos(0.5 * tilt)])


def _log_scene_poses(session: CommissioningSession, scene: Scene3D | None,
                     traces: dict[str, np.ndarray], t_daq: np.ndarray) -> None:
    """The poses of the axis in 3D, from the recorded signals.

    The carriage: its translation along x is the carriage position
    ``{ENTITY}/plant/table_position`` (m, not magnified) at
    :data:`~cosim.rerun_layouts.SCENE_POSE_RATE_HZ`. The ram, hanging from the carriage's
    underside: straight at the first recorded sample (its deflection is traced during the
    acquisitions only), then tilted so that its tip moves by the tool-tip deflection
    ``x_tool − x_scale`` of the 8 kHz acquisition ``traces`` (time stamps ``t_daq``, int64
    ns, increasing; as ``{ENTITY}/daq`` logs them, m) magnified by a round factor
    (:func:`cosim.rerun_layouts.magnification`, the label says which), at
    :data:`~cosim.rerun_layouts.RAM_POSE_RATE_HZ`.
    """
    r = session.recorder
    if scene is None or r is None:
        return
    from cosim.rerun_layouts import (
        RAM_DEFLECTION_SHOWN_M,
        RAM_LENGTH_M,
        RAM_POSE_RATE_HZ,
        SCENE_POSE_RATE_HZ,
        magnification,
        pose_samples,
    )

    carriage = scene.box(f"{scene.origin}/carriage")
    t = session.signals.t_ns
    x = session.signals.values(f"{ENTITY}/plant/table_position")
    keep = pose_samples(t, SCENE_POSE_RATE_HZ)
    keep = keep[np.isfinite(x[keep])]
    zero = np.zeros(keep.size)
    r.ram_3d(carriage.entity, t[keep], np.column_stack([x[keep], zero, zero]))
    n = len(traces["tr_x_tool"])
    if n == 0 or t.size == 0:
        return
    t_daq = np.asarray(t_daq, dtype=np.int64)
    deflection = np.asarray(traces["tr_x_tool"]) - np.asarray(traces["tr_x_scale"])
    keep = pose_samples(t_daq, RAM_POSE_RATE_HZ)
    keep = keep[np.isfinite(deflection[keep]) & (t_daq[keep] > t[0])]
    factor = magnification(float(np.max(np.abs(deflection[keep]), initial=0.0)),
                           RAM_DEFLECTION_SHOWN_M)
    t_ram = np.concatenate([t[:1], t_daq[keep]])
    quat = ram_tilt_quaternions(np.concatenate([[0.0], deflection[keep]]), factor,
                                RAM_LENGTH_M)
    top = np.tile([0.0, 0.0, -carriage.half_size_m[2]], (t_ram.size, 1))
    r.ram_3d(f"{carriage.entity}/ram", t_ram, top, quaternion_xyzw=quat)
    r.label_3d(scene.label_entity, scene.label_position_m,
               f"ram deflection (tool tip − scale) × {factor:g}")


def _log_slave_torque(session: CommissioningSession, hold: PositionHold, n0: int,
                      count: int | None = None) -> None:
    """The slave motor's torque (TPDO 0x6077, N m) beside the master's ``torque``, at the
    cycles of the position hold (one sample each, from the recorder's sample ``n0`` on; its
    first ``count`` samples, default all)."""
    torques = np.asarray(hold.torques[:count], dtype=np.float64).reshape(-1, 2)
    t = np.asarray(session.signals.t_ns[n0:n0 + len(torques)], dtype=np.int64)
    if session.recorder is None or t.size == 0:
        return
    session.recorder.series(f"{ENTITY}/torque_slave", t, torques[: t.size, 1],
                            name="torque (slave)", unit="N m")


def _analyse(sc: Scenario, session: CommissioningSession, hold: PositionHold,
             traces: dict[str, np.ndarray], sweep_samples: int, tick_s: float,
             out_dir: Path, n0: int = 0) -> CommissioningResult:
    sh = sc.experiments.shaker
    rp = sc.rackpinion
    band = (float(sh.band_Hz[0]), float(sh.band_Hz[1]))
    frf = tool_tip_frf(traces, tick_s, sweep_samples)
    tool, modes, fit = fit_tool_tip_modes(frf, band, sh.n_modes)
    # Static preload: mean motor torques over the last 0.2 s before the shaker started.
    n_settle = max(1, round(sh.settle_s * 1000))
    settle = np.array(hold.torques[:n_settle])
    window = settle[-min(200, len(settle)):]
    t_master, t_slave = (float(np.mean(window[:, 0])), float(np.mean(window[:, 1])))
    analytic = _analytic(sc, plant_parameter_values(session.machine.plant.slave))
    a_tool = analytic["tool_tip_mode"]
    measured = mode_dict(tool)
    deviation: dict[str, float] = {}
    for k in ("f_Hz", "zeta", "modal_stiffness_N_per_m", "modal_mass_kg"):
        deviation.update(deviation_fields(k, measured[k], a_tool[k]))
    cycle_s = session.master.clock.cycle_ns * 1e-9
    budget = [PeriodicFrame("SYNC", 0, cycle_s)]
    for i, axis in enumerate(session.cnc.axes, 1):
        budget += axis.config.periodic_frames(f"drive{i}")
    # classic CAN 125 k..1 M and CAN FD over both drives as brought up (cosim.busload_report)
    load_table = run_entry([axis.config for axis in session.cnc.axes], sc.bus.bitrate,
                           session.cnc.heartbeat_ms)
    session.load.stop()
    assert frf.coherence is not None  # H1 always estimates it
    coh = frf.coherence[(frf.f_Hz >= band[0]) & (frf.f_Hz <= band[1])]
    summary: dict[str, Any] = {
        "machine": sc.machine.name,
        "settings": {"Kp_Nms_rad": rp.Kp_Nms_rad, "Ti_s": rp.Ti_s,
                     "Kv_m_min_mm": rp.Kv_m_min_mm, "preload_percent": rp.preload_percent},
        "tool_tip_mode": measured,
        "modes": [mode_dict(m) for m in modes],
        "preload": {
            "M_T_percent": rp.preload_percent,
            "M_T_Nm": rp.preload_percent / 100.0 * sc.drive.rated_torque_Nm,
            "torque_master_Nm": t_master,
            "torque_slave_Nm": t_slave,
        },
        "hold": {
            "position_m": hold.x_hold,
            # the recorded following error of the hold, settling and shaker
            "max_following_error_m": peak_error(
                session.signals.t_ns[n0:] * 1e-9,
                session.signals.values(f"{ENTITY}/following_error")[n0:]),
            "following_error_window_m": sc.drive.following_error_window_m,
        },
        "frf": {"band_Hz": list(band), "min_coherence_in_band": float(np.min(coh)),
                "fit_rms_rel_error": fit.rms_rel_error, "sweeps": sh.repeats},
        "bus": {
            "bitrate": sc.bus.bitrate,
            "load_percent": session.load.mean_percent(),
            # warned once, with the FD alternatives, by run_entry's BusCycleWarning
            "load_percent_cyclic_budget": bus_load_percent(budget, sc.bus.bitrate, warn=False),
            "frames": session.bus_trace.count,
            "axes": len(session.cnc.axes),
        },
        "bus_load_table": load_table,
        "realtime_factor": session.timing.realtime_factor,
        "simulated_time_s": session.master.clock.time_s,
        "analytic": {"model": "cosim.analysis.rackpinion_model (the FMU's plant parameters, "
                              "same controller, Tustin at 8 kHz, position loop at 1 kHz)",
                     **analytic, "tool_tip_mode_deviation": deviation},
    }
    result = CommissioningResult(summary=summary, out_dir=out_dir,
                                 verdicts=rackpinion_verdicts(summary))
    result.artifacts.update(frf=frf, fit=fit, torques=np.array(hold.torques),
                            events=session.events, traces=traces)
    _plots(result, out_dir, n_settle * 1e-3)
    return result


#: Largest |deviation| of the measured tool-tip mode from the model accepted: f in %, ζ in
#: percentage points (the paper's Table 2 is matched to ±0.3 pp).
MODEL_TOLERANCE = {"f_Hz": 1.0, "zeta": 0.3}


def rackpinion_verdicts(summary: dict[str, Any]) -> list[Verdict]:
    """The axis's criteria from its summary: static preload torques of opposite sign (with
    a tension torque M_T), the tool-tip mode's frequency and damping against the model, and
    the bus fit."""
    out: list[Verdict] = []
    p = summary["preload"]
    if p["M_T_percent"] != 0:
        out.append(Verdict("preload: master × slave static torque (opposite signs)",
                           p["torque_master_Nm"] * p["torque_slave_Nm"], 0.0, "N² m²", "<"))
    h = summary["hold"]
    out.append(at_most("position hold under the shaker: peak following error within the "
                       "drive's following error window (0x6065)", h["max_following_error_m"],
                       h["following_error_window_m"], "m"))
    m, a = summary["tool_tip_mode"], summary["analytic"]["tool_tip_mode"]
    out.append(at_most("tool-tip mode: f deviation from the model (absolute)",
                       abs(100.0 * (m["f_Hz"] / a["f_Hz"] - 1.0)), MODEL_TOLERANCE["f_Hz"], "%"))
    out.append(at_most("tool-tip mode: ζ deviation from the model (absolute, percentage "
                       "points)", abs(100.0 * (m["zeta"] - a["zeta"])), MODEL_TOLERANCE["zeta"],
                       "pp"))
    return out + bus_fit_of(summary)


def _plots(result: CommissioningResult, out_dir: Path, shaker_start_s: float) -> None:
    from cosim.plots import Level, bode_plot, time_plot

    frf: Frf = result.artifacts["frf"]
    fit = result.artifacts["fit"]
    s = result.summary
    marks = [(m["f_Hz"], (f"fitted mode {i + 1}: f = {m['f_Hz']:.3f} Hz, "
                         f"ζ = {100 * m['zeta']:.3f} % (table)"))
             for i, m in enumerate(s["modes"])]
    bode_plot(out_dir / PLOTS["compliance"], [frf], fits={"modal fit": fit},
              title="Tool-tip accelerance a/F (shaker 25-100 Hz), with the modal fit",
              labels=["measured H1"], quantities=["a_tool/F_tool"], f_range_Hz=(20.0, 110.0),
              freq_marks_Hz=marks)
    tq = result.artifacts["torques"]
    t = np.arange(len(tq)) * 1e-3
    p = s["preload"]
    time_plot(out_dir / PLOTS["preload"], t,
              {"master motor torque": tq[:, 0], "slave motor torque": tq[:, 1]},
              title="Motor torques (TPDO 0x6077) under preload and the shaker",
              ylabels=["motor torque M [N m]"],
              xlabel="time t from the start of the position hold [s]",
              levels=[Level(p["torque_master_Nm"], f"master static torque "
                            f"{p['torque_master_Nm']:+.3f} N m (table: mean before the "
                            "shaker)", color="tab:blue", ls=":"),
                      Level(p["torque_slave_Nm"], f"slave static torque "
                            f"{p['torque_slave_Nm']:+.3f} N m (table: mean before the "
                            "shaker)", color="tab:orange", ls=":"),
                      Level(shaker_start_s, "shaker starts", vertical=True, color="0.4",
                            ls="-.")])
