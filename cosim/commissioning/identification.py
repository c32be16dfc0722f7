"""The paper's open-loop identification on the virtual machine (paper §3.2, docs/physics.md §2).

At low gains (Kv 1, Ti 50 ms, Kp 0.05, preload 10 %) three experiments are run over the bus,
each traced synchronously at the drive tick with force, tool tip, both motor velocities, the
scale and both motor torques:

1. the shaker at the tool tip (``F_tool``);
2. a torque chirp added to the master's torque command, outside its velocity loop, by the
   drive's measuring function started by SDO (``T_exc1``, the paper's "compiled cycle");
3. the same on the slave (``T_exc2``).

The recording keeps the views of the rack-and-pinion layout that the run fills: the hold's
position and following error, both motor torques (the slave's while the hold runs: the
settling and the shaker test), the drive states, the events and the bus, and the axis in 3D,
its ram's deflection (tool tip − scale, from the acquisitions) drawn magnified. The 8 kHz
acquisitions themselves are not logged (three experiments of ``duration_s × repeats`` each
would triple the recording), so neither is the shaker tab.

The H1 columns form the closed-loop FRF matrix T, from which
:func:`cosim.analysis.lft.identify_open_loop` recovers the open-loop P with the measured
torques. P is written as a UFF type 58 file, and the closed loop for any other gains is then
predicted with the lower LFT (:func:`cosim.analysis.lft.predict_compliance`).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from cosim.analysis.frf import Frf, h1_frf
from cosim.analysis.lft import MimoFrf, PlantInterface, from_tick_traces, identify_open_loop
from cosim.commissioning.rackpinion import (
    ENTITY,
    KV_UNIT_1_S,
    PositionHold,
    _log_scene,
    _log_scene_poses,
    _log_slave_torque,
    daq_times,
    drive_scenario,
    pinion_radius_m,
)
from cosim.commissioning.session import CommissioningSession
from cosim.commissioning.shaker import InstrumentedPlant, Shaker
from cosim.machine import OBJ_TENSION_TORQUE
from cosim.scenario import Scenario
from drivers.cia402 import OperationMode
from drivers.firmware_api import ExcitationPoint

if TYPE_CHECKING:
    from cosim.rerun_layouts import Scene3D  # rerun is loaded when a recording is made

#: DAQ channels of the identification and the closed-loop outputs they give.
DAQ = ["tr_F_tool", "tr_x_tool", "tr_omega_m1", "tr_omega_m2", "tr_x_scale", "tr_torque1",
       "tr_torque2"]
OUTPUTS = ("x_tool", "omega_m1", "omega_m2", "x_scale", "T_m1", "T_m2")
OUTPUT_UNITS = ("m", "rad/s", "rad/s", "m", "N m", "N m")
TORQUE_CHIRP_NM = 5.0


def plant_interface(sc: Scenario) -> PlantInterface:
    """P measured from the FMU's traces: the traced torque is the command held over each
    tick (the hold is in P); the traced motor velocity is the true one (the firmware's
    encoder difference stays in the controller)."""
    return PlantInterface(pinion_radius_m(sc), torque_hold_in_plant=True,
                          velocity_difference_in_plant=False)


def _column(daq: dict[str, np.ndarray], u: np.ndarray, starts: list[int], n_sweep: int,
            fs_Hz: float, label: str, unit: str) -> Frf:
    """H1 of one experiment, one boxcar segment exactly per sweep (leakage-free)."""
    def cut(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x[s:s + n_sweep] for s in starts])

    y = np.column_stack([cut(daq[name]) for name in DAQ[1:]])
    return h1_frf(cut(u), y, fs_Hz, nperseg=n_sweep, noverlap=0, window="boxcar",
                  detrend="constant", input_label=label, output_labels=list(OUTPUTS),
                  input_unit=unit, output_units=list(OUTPUT_UNITS))


def _log_poses(session: CommissioningSession, scene: Scene3D | None,
               acquired: list[tuple[int, dict[str, np.ndarray]]], tick_ns: int) -> None:
    """The axis's poses in 3D: the carriage from the recorded signals, the ram from the
    experiments' acquisitions (each stopped at its ``t_end_ns``)."""
    times, kept = [], []
    for t_end_ns, daq in acquired:
        n = len(daq["tr_x_tool"])
        if n:
            times.append(daq_times(n, tick_ns, t_end_ns))
            kept.append(daq)
    traces = {name: np.concatenate([d[name] for d in kept]) if kept else np.zeros(0)
              for name in ("tr_x_tool", "tr_x_scale")}
    _log_scene_poses(session, scene, traces,
                     np.concatenate(times) if times else np.zeros(0, np.int64))


def planned_simulated_time_s(sc: Scenario) -> float:
    """Simulated time of :func:`run_identification`, s: settling, then the shaker and one
    torque chirp per drive, each ``experiments.shaker.duration_s`` × ``repeats``."""
    sh = sc.experiments.shaker
    return sh.settle_s + 3 * sh.duration_s * sh.repeats


def run_identification(sc: Scenario, out_dir: Path, *, progress: bool = False) -> MimoFrf:
    """Run the three low-gain experiments and identify the open-loop P.

    Parameters
    ----------
    sc : Scenario
        The rack-and-pinion scenario; its ``[rackpinion]`` gains are replaced by the paper's
        low identification gains, the shaker settings are kept.
    out_dir : Path
        Folder for ``P_identified.uff`` (and the session's trace).

    Returns
    -------
    MimoFrf
        P with inputs F_tool, T_m1, T_m2 and outputs x_tool, omega_m1, omega_m2, x_scale.
    """
    from cosim.analysis.uff import write_uff58

    low = _with_low_gains(sc)
    sh = low.experiments.shaker
    dsc = drive_scenario(low)
    out_dir.mkdir(parents=True, exist_ok=True)
    from cosim.rerun_layouts import rackpinion_scene

    session = CommissioningSession(
        dsc, out_dir, entity=ENTITY, blueprint_images=[],
        total_sim_s=planned_simulated_time_s(low), progress=progress,
        recorded=[*rackpinion_scene([ENTITY]).entities, f"{ENTITY}/torque_slave"])
    with session:
        scene = _log_scene(session, "ram deflection: drawn magnified during the shaker test "
                                    "and the torque chirps")
        plant = InstrumentedPlant(session.machine.plant, DAQ)
        session.master.plant = plant
        clock = session.master.clock
        tick_ns = clock.tick_ns
        fs = 1e9 / tick_ns
        # Each experiment's acquisition and the time it was stopped at, for the recording.
        acquired: list[tuple[int, dict[str, np.ndarray]]] = []
        try:
            session.configure(OperationMode.CSV)
            session.enable()
            session.sdo_write((OBJ_TENSION_TORQUE, 1, low.rackpinion.preload_percent))
            hold = PositionHold(session.cnc.axis.actual.scale_position_m,
                                low.rackpinion.Kv_m_min_mm * KV_UNIT_1_S, session)
            x_hold = hold.x_hold
            session.demand_at[0] = lambda t_s: x_hold  # recorded: the hold's error
            n0 = len(session.signals.t_ns)
            session.run(max(1, round(sh.settle_s * 1e9 / clock.cycle_ns)), hold)
            session.cnc.program = hold  # the CNC keeps holding during the SDO cycles too
            # 1: shaker.
            shaker = Shaker(sh.f_start_Hz, sh.f_end_Hz, sh.duration_s, sh.repeats,
                            sh.amplitude_start_N, sh.amplitude_end_N, tick_ns * 1e-9)
            plant.start(shaker)
            session.run(math.ceil(len(shaker.force_N) / plant.n), hold)
            # The hold has seen every cycle since n0 (the chirps' cycles it does not see).
            n_held = len(hold.torques)
            daq = plant.stop()
            acquired.append((clock.time_ns, daq))
            n = shaker.sweep_samples
            columns = [_column(daq, daq["tr_F_tool"], [i * n for i in range(sh.repeats)], n,
                               fs, "F_tool", "N")]
            # 2-3: torque chirps by each drive's measuring function, outside the velocity loop.
            for node, label in ((0, "T_exc1"), (1, "T_exc2")):
                t_daq = clock.time_ns
                plant.start(None)
                session.cnc.program = hold
                session.measure(ExcitationPoint.TORQUE, TORQUE_CHIRP_NM, sh.f_start_Hz,
                                sh.f_end_Hz, sh.duration_s, repeats=sh.repeats, node=node)
                daq = plant.stop()
                acquired.append((clock.time_ns, daq))
                parts = session.last_measurement_parts
                starts = [(m.start_time_ns - t_daq) // tick_ns for m in parts]
                u = np.zeros(len(daq["tr_F_tool"]))
                for m, s0 in zip(parts, starts, strict=True):
                    u[s0:s0 + m.n_samples] = m.excitation
                columns.append(_column(daq, u, starts, n, fs, label, "N m"))
                session.event(f"torque chirp on drive {node + 1}: {len(parts)} sweeps")
        except BaseException as err:
            session.stop(err)
            raise
        session.cnc.program = None
        session.stop()
        if session.recorder is not None:
            _log_poses(session, scene, acquired, tick_ns)
            _log_slave_torque(session, hold, n0, n_held)
    # The traces are sampled at the end of each tick and the force is held over it: bring
    # the matrix to the continuous-time conventions of the identification first.
    closed = from_tick_traces(MimoFrf.from_columns(columns), tick_ns * 1e-9,
                              interface=plant_interface(sc))
    band = closed.band(float(sh.band_Hz[0]) - 5.0, float(sh.band_Hz[1]) + 5.0)
    P = identify_open_loop(band, None, plant_interface(sc))
    write_uff58(out_dir / "P_identified.uff", P)
    return P


def _with_low_gains(sc: Scenario) -> Scenario:
    """The paper's identification gains: Kp 0.05 N m s/rad, Ti 50 ms, Kv 1, preload 10 %."""
    rp = replace(sc.rackpinion, Kp_Nms_rad=0.05, Ti_s=0.05, Kv_m_min_mm=1.0,
                 preload_percent=10.0)
    return replace(sc, rackpinion=rp)
