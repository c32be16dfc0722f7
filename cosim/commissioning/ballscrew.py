"""Virtual commissioning of the ballscrew feed drive (textbook §6.6, physics.md §1).

The job does, over the bus only, what a commissioning engineer does at a real axis:

1. **bring-up**: NMT, PDO mapping, 0x60C2/0x1006 and gains by SDO, CiA 402 state machine
   to Operation enabled;
2. **mechanics FRF** in cyclic synchronous torque mode: the drive's measuring function
   injects a torque chirp and traces torque, motor and table velocity at the drive tick;
   G_m = ω_m/T_m and G_t = ω_L/ω_m are estimated (H1) and fitted (motor mode and table
   anti-resonance);
3. **closed velocity-loop FRF** in cyclic synchronous velocity mode, chirp at the velocity
   setpoint, without and then with acceleration feedback s/ω0 (active damping);
4. **a point-to-point move**: jerk-limited profile, CNC position P loop at the bus cycle with
   velocity feed-forward, velocity PI in the drive at the drive tick; following error and
   settling time.

Each figure is measured from the simulated system; the python-control model of the same
parameters (:mod:`cosim.analysis.ballscrew_model`) stands beside it with the deviation.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Any

from cosim.analysis.ballscrew_model import BallscrewParameters, analytic_summary
from cosim.analysis.frf import Frf, h1_frf
from cosim.analysis.modal import (
    Mode,
    RationalFit,
    dominant_mode,
    fit_rational,
    modes_from_roots,
    peak_attenuation_dB,
    two_inertia_modes,
)
from cosim.analysis.motion_metrics import max_following_error, overshoot, settling_time
from cosim.busload_report import run_entry
from cosim.cnc.position_loop import PositionLoop
from cosim.cnc.profile import JerkLimitedProfile
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.session import OBJ_GAINS, CommissioningSession
from cosim.scenario import ChirpSection, Scenario
from drivers.busload import bus_load_percent
from drivers.cia402 import OperationMode
from drivers.firmware_api import ExcitationPoint
from drivers.measuring import Measurement

ENTITY = "/ballscrew/x"
PLOTS = {
    "mechanics": "frf_mechanics.png",
    "velocity_loop": "frf_velocity_loop.png",
    "move": "move_following_error.png",
    "bus": "bus_load.png",
}


def _mode_dict(mode: Mode) -> dict[str, float]:
    return {"wn_rad_s": mode.wn_rad_s, "zeta": mode.zeta, "f_Hz": mode.f_Hz}


def _frf_segment(m: Measurement, sweep_s: float) -> int:
    """Welch segment length: about 1 Hz resolution, and never longer than one sweep."""
    fs = 1.0 / m.tick_s
    return int(min(fs, sweep_s * fs))


def mechanics_frfs(m: Measurement, r_g: float, sweep_s: float) -> tuple[Frf, Frf]:
    """G_m = ω_m/T_m ((rad/s)/(N m)) and G_t = ω_L/ω_m (1) from a torque-chirp trace."""
    fs = 1.0 / m.tick_s
    nper = _frf_segment(m, sweep_s)
    torque = m.signals["torque_Nm"]
    omega_m = m.signals["omega_m_rad_s"]
    omega_L = m.signals["v_load_m_s"] / r_g
    g_m = h1_frf(torque, omega_m, fs, nperseg=nper, detrend="linear", input_label="T_m",
                 output_labels=["omega_m"], input_unit="N m", output_units=["rad/s"])
    g_t = h1_frf(omega_m, omega_L, fs, nperseg=nper, detrend="linear", input_label="omega_m",
                 output_labels=["omega_L"], input_unit="rad/s", output_units=["rad/s"])
    return g_m, g_t


def velocity_loop_frf(m: Measurement, sweep_s: float) -> Frf:
    """Closed velocity loop: table velocity over the velocity setpoint ((m/s)/(m/s))."""
    fs = 1.0 / m.tick_s
    return h1_frf(m.excitation, m.signals["v_load_m_s"], fs, nperseg=_frf_segment(m, sweep_s),
                  detrend="linear", input_label="v_set", output_labels=["v_table"],
                  input_unit="m/s", output_units=["m/s"])


def _closest(modes: list[Mode], wn_guess: float) -> Mode:
    return min(modes, key=lambda md: abs(md.wn_rad_s - wn_guess))


def _deviation(measured: float, reference: float) -> float:
    return 100.0 * (measured - reference) / reference if reference else math.nan


def _with_deviation(analytic: dict[str, Any], measured: dict[str, Any]) -> dict[str, Any]:
    out = dict(analytic)
    for key in ("wn_rad_s", "zeta", "peak_attenuation_dB"):
        if key in analytic and key in measured:
            out[f"deviation_{key}_percent"] = _deviation(measured[key], analytic[key])
    out.pop("poles_rad_s", None)
    return out


def _analytic_block(model: dict[str, Any], measured: dict[str, Any]) -> dict[str, Any]:
    ol = model["open_loop"]
    return {
        "open_loop": {
            "motor_mode": _with_deviation(ol["motor_mode"], measured["open_loop"]["motor_mode"]),
            "table_antiresonance": _with_deviation(
                ol["table_antiresonance"], measured["open_loop"]["table_antiresonance"]
            ),
        },
        "velocity_loop": _with_deviation(model["velocity_loop"], measured["velocity_loop"]),
        "velocity_loop_active_damping": _with_deviation(
            model["velocity_loop_active_damping"], measured["velocity_loop_active_damping"]
        ),
    }


def _parameters(scenario: Scenario, session: CommissioningSession) -> BallscrewParameters:
    slave = session.machine.plant.slave
    g = scenario.drive.gains
    return BallscrewParameters(
        J_m=slave.get("J_m"), J_L=slave.get("J_L"), k=slave.get("k_t"), c=slave.get("c"),
        h_p=slave.get("h_p"), Ka=g.Ka, Kt=g.Kt, Kp=g.Kp, Ki=g.Ki,
        omega0=scenario.experiments.active_damping.omega0_rad_s,
    )


def _total_sim_s(sc: Scenario) -> float:
    ex = sc.experiments
    mv = ex.move
    prof = JerkLimitedProfile(0.0, mv.distance_m, mv.v_max_m_s, mv.a_max_m_s2, mv.j_max_m_s3)
    return (
        ex.mechanics.duration_s * ex.mechanics.repeats
        + 2 * ex.velocity_loop.duration_s * ex.velocity_loop.repeats
        + prof.duration_s + mv.dwell_s + 0.1
    )


def _measure(
    session: CommissioningSession, point: ExcitationPoint, ch: ChirpSection
) -> Measurement:
    return session.measure(point, ch.amplitude, ch.f_start_Hz, ch.f_end_Hz, ch.duration_s,
                           repeats=ch.repeats)


def run_ballscrew(
    scenario: Scenario, out_dir: Path, *, progress: bool = True
) -> CommissioningResult:
    """Run the ballscrew commissioning and write its results into ``out_dir``.

    Returns
    -------
    CommissioningResult

    Raises
    ------
    cosim.errors.CommissioningError
        If a step fails (bring-up, a drive fault, a refused target); the files written so
        far (recording, bus trace) are kept.
    """
    t_wall0 = time.perf_counter()
    images = [f"{ENTITY}/plots/{name}" for name in PLOTS]
    session = CommissioningSession(
        scenario, out_dir, entity=ENTITY, blueprint_images=images,
        total_sim_s=_total_sim_s(scenario), progress=progress,
    )
    with session:
        try:
            raw = _run_experiments(session, scenario)
        except BaseException as err:
            session.stop(err)
            raise
        session.stop()
        params = _parameters(scenario, session)
        result = _analyse(scenario, session, raw, params, out_dir)
        if session.recorder is not None:
            for name, file in PLOTS.items():
                path = out_dir / file
                if path.exists():
                    session.recorder.image(f"{ENTITY}/plots/{name}", path)
        result.summary["wall_time_s"] = time.perf_counter() - t_wall0
    result.write_summary()
    if scenario.output.report:
        from cosim.commissioning.ballscrew_report import write_ballscrew_report

        write_ballscrew_report(result, out_dir)
    return result


def _run_experiments(session: CommissioningSession, sc: Scenario) -> dict[str, Any]:
    ex = sc.experiments
    raw: dict[str, Any] = {}
    # 1-2: bring-up in CST, mechanics FRF with a torque chirp.
    raw["bringup_cst"] = session.configure(OperationMode.CST)
    raw["enable_cycles"] = session.enable()
    raw["mechanics"] = _measure(session, ExcitationPoint.TORQUE, ex.mechanics)
    # 3: closed velocity loop, then with acceleration feedback s/ω0 (0x2000.5 = 1/ω0).
    raw["bringup_csv"] = session.configure(OperationMode.CSV)
    session.enable()
    raw["velocity_loop"] = _measure(session, ExcitationPoint.VELOCITY, ex.velocity_loop)
    acc_gain = 1.0 / ex.active_damping.omega0_rad_s
    session.sdo_write((OBJ_GAINS, 5, acc_gain))
    session.event(f"active damping on: 0x2000.5 = 1/ω0 = {acc_gain:.4e} s")
    raw["active_damping"] = _measure(session, ExcitationPoint.VELOCITY, ex.velocity_loop)
    # 4: point-to-point move under the CNC position loop, active damping kept on.
    raw["move"] = _run_move(session, sc)
    return raw


def _run_move(session: CommissioningSession, sc: Scenario) -> dict[str, Any]:
    mv = sc.experiments.move
    cnc = session.cnc
    session.run(5)  # settle the actual values after the FRF
    a = cnc.axis.actual
    start = a.scale_position_m if mv.position_feedback == "scale" else a.position_m
    profile = JerkLimitedProfile(start, start + mv.distance_m, mv.v_max_m_s, mv.a_max_m_s2,
                                 mv.j_max_m_s3)
    clock = session.master.clock
    t0 = clock.time_ns
    cycle_s = clock.cycle_ns * 1e-9
    loop = PositionLoop(profile, t0, mv.Kv_1_s, mv.feedforward, lead_s=1.5 * cycle_s,
                        feedback=mv.position_feedback)

    def program(t_ns: int, actual: Any) -> float:
        v = loop(t_ns, actual)
        session.demand_m = loop.demand_m
        return v

    n0 = len(session.signals.t_ns)
    session.demand_m = start
    n_cycles = int(math.ceil((profile.duration_s + mv.dwell_s) / cycle_s))
    session.event(f"move {mv.distance_m} m from {start:.6f} m, {n_cycles} cycles")
    session.run(n_cycles, program)
    session.demand_m = math.nan
    t = session.signals.t_ns[n0:] * 1e-9
    # Each recorded sample is taken after the cycle; the position it shows was latched at the
    # start of that cycle, i.e. one cycle earlier.
    t_meas = t - cycle_s - t0 * 1e-9
    x = session.signals.values(f"{ENTITY}/position")[n0:]
    demand, _, _, _ = profile.sample(t_meas)
    return {"t_s": t_meas, "x_m": x.copy(), "demand_m": demand, "profile": profile,
            "start_m": start, "t0_ns": t0}


def _fit_or_nan(fn, *args, **kw):  # type: ignore[no-untyped-def]
    try:
        return fn(*args, **kw)
    except Exception:  # noqa: BLE001 - a failed fit is reported as NaN, the run goes on
        return None


def _analyse(
    sc: Scenario,
    session: CommissioningSession,
    raw: dict[str, Any],
    params: BallscrewParameters,
    out_dir: Path,
) -> CommissioningResult:
    ex = sc.experiments
    r_g = params.r_g
    band_m = tuple(ex.mechanics.band_Hz)
    band_v = tuple(ex.velocity_loop.band_Hz)
    g_m, g_t = mechanics_frfs(raw["mechanics"], r_g, ex.mechanics.duration_s)
    fit_m: RationalFit = fit_rational(g_m, band_m, 2, 2, integrator=True)
    motor_mode, anti_zero = two_inertia_modes(fit_m)
    fit_t: RationalFit = fit_rational(g_t, band_m, 1, 2, fit_delay=False)
    table_mode = _closest(modes_from_roots(fit_t.poles), anti_zero.wn_rad_s)
    frf_v = velocity_loop_frf(raw["velocity_loop"], ex.velocity_loop.duration_s)
    frf_ad = velocity_loop_frf(raw["active_damping"], ex.velocity_loop.duration_s)
    fit_v = fit_rational(frf_v, band_v, 1, 4)
    fit_ad = fit_rational(frf_ad, band_v, 1, 4)
    vl_mode = dominant_mode(fit_v)
    ad_mode = dominant_mode(fit_ad)
    attenuation = peak_attenuation_dB(frf_v, frf_ad, band_v)

    mv = raw["move"]
    t, x, demand = mv["t_s"], mv["x_m"], mv["demand_m"]
    prof: JerkLimitedProfile = mv["profile"]
    target = mv["start_m"] + ex.move.distance_m
    fe_max = max_following_error(t, demand, x)
    settle = settling_time(t, x, target, ex.move.settle_tolerance_m, prof.duration_s)
    over = overshoot(x, mv["start_m"], target)

    bitrate = sc.bus.bitrate
    config_frames = session.cnc.axis.config.periodic_frames("x")
    from drivers.busload import PeriodicFrame

    cycle_s = session.master.clock.cycle_ns * 1e-9
    budget = config_frames + [PeriodicFrame("SYNC", 0, cycle_s)]
    load_budget = bus_load_percent(budget, bitrate, warn=False)  # run_entry warns (below)
    # classic CAN 125 k..1 M and CAN FD over the drive as brought up (cosim.busload_report)
    load_table = run_entry([axis.config for axis in session.cnc.axes], bitrate,
                           session.cnc.heartbeat_ms)
    session.load.stop()
    measured: dict[str, Any] = {
        "open_loop": {
            "motor_mode": _mode_dict(motor_mode),
            "table_antiresonance": _mode_dict(table_mode),
            "motor_frf_antiresonance": _mode_dict(anti_zero),
        },
        "velocity_loop": _mode_dict(vl_mode),
        "velocity_loop_active_damping": {
            **_mode_dict(ad_mode),
            "peak_attenuation_dB": attenuation,
        },
    }
    model = analytic_summary(params, session.master.clock.tick_ns * 1e-9)
    summary: dict[str, Any] = {
        "machine": sc.machine.name,
        "firmware_path": sc.machine.firmware_path,
        **measured,
        "move": {
            "max_following_error_m": fe_max,
            "settling_time_s": settle,
            "overshoot_m": over,
            "distance_m": ex.move.distance_m,
            "Kv_1_s": ex.move.Kv_1_s,
            "profile_duration_s": prof.duration_s,
            "position_feedback": ex.move.position_feedback,
        },
        "bus": {
            "bitrate": bitrate,
            "load_percent": session.load.mean_percent(),
            "load_percent_peak": session.load.peak_percent,
            "load_percent_cyclic_budget": load_budget,
            "frames": session.bus_trace.count,
            "drive_counters": dict(vars(session.machine.drive.counters)),
        },
        "bus_load_table": load_table,
        "realtime_factor": session.timing.realtime_factor,
        "simulated_time_s": session.master.clock.time_s,
        "analytic": {
            "model": "python-control state space of the same parameters",
            "continuous": _analytic_block(model["continuous"], measured),
            "discrete": _analytic_block(model["discrete"], measured),
            "tick_s": model["tick_s"],
        },
        "fits": {
            "mechanics_band_Hz": list(band_m),
            "velocity_loop_band_Hz": list(band_v),
            "motor_frf_delay_s": fit_m.delay_s,
            "rms_log_error": {"G_m": fit_m.rms_log_error, "G_t": fit_t.rms_log_error,
                              "velocity_loop": fit_v.rms_log_error,
                              "active_damping": fit_ad.rms_log_error},
        },
    }
    checks = {
        "move settled": math.isfinite(settle),
        "active damping attenuates": attenuation > 0,
    }
    result = CommissioningResult(summary=summary, out_dir=out_dir, checks=checks)
    result.artifacts.update(
        frfs={"G_m": g_m, "G_t": g_t, "velocity_loop": frf_v, "active_damping": frf_ad},
        fits={"G_m": fit_m, "G_t": fit_t, "velocity_loop": fit_v, "active_damping": fit_ad},
        move=mv,
        bus_frames=budget,
        events=session.events,
        signals=(session.signals.t_ns.copy(),
                 {k: v.copy() for k, v in session.signals.as_dict().items()}),
    )
    _plots(result, out_dir)
    return result


def _plots(result: CommissioningResult, out_dir: Path) -> None:
    from cosim.plots import bar_plot, bode_plot, time_plot
    from drivers.busload import bus_load_percent

    frfs, fits = result.artifacts["frfs"], result.artifacts["fits"]
    bode_plot(out_dir / PLOTS["mechanics"], [frfs["G_m"], frfs["G_t"]],
              fits={"G_m fit": fits["G_m"], "G_t fit": fits["G_t"]},
              title="Mechanics (CST, torque chirp): G_m = ω_m/T_m and G_t = ω_L/ω_m",
              labels=["G_m measured", "G_t measured"], f_range_Hz=(20.0, 1000.0))
    bode_plot(out_dir / PLOTS["velocity_loop"], [frfs["velocity_loop"], frfs["active_damping"]],
              fits={"fit": fits["velocity_loop"], "fit, active damping": fits["active_damping"]},
              title="Closed velocity loop v_table/v_set, without and with acceleration feedback",
              labels=["velocity loop", "with active damping s/ω0"], f_range_Hz=(20.0, 1000.0))
    mv = result.artifacts["move"]
    time_plot(out_dir / PLOTS["move"], mv["t_s"],
              {"demand [mm]": 1e3 * (mv["demand_m"] - mv["start_m"]),
               "scale [mm]": 1e3 * (mv["x_m"] - mv["start_m"]),
               "following error [µm]": 1e6 * (mv["demand_m"] - mv["x_m"])},
              title="Point-to-point move (CSV, CNC position loop with feed-forward)",
              panels=[["demand [mm]", "scale [mm]"], ["following error [µm]"]],
              ylabels=["position [mm]", "error [µm]"])
    frames = result.artifacts["bus_frames"]
    bitrate = result.summary["bus"]["bitrate"]
    labels = [f.name for f in frames] + ["total"]
    values = [bus_load_percent([f], bitrate, warn=False) for f in frames]
    values.append(sum(values))
    bar_plot(out_dir / PLOTS["bus"], labels, values,
             title=f"Cyclic bus load per frame at {bitrate / 1e3:.0f} kbit/s (worst-case stuffing)",
             limit=100.0, warn=80.0)
