"""``cosim run pressbrake``: the two hydraulic axes on CAN and the CNC bending cycle.

The full job runs once (module fixture, ≈ 5 s): both drives brought up by SDO in CSP and
enabled through CiA 402, the bending cycle of the shipped scenario (Y1 4 mm / Y2 10 mm into
the sheet, 0.132° tilt), the plant-level FRF of the hydraulic mode. Tolerances:
depth within 0.01 mm on both sides, tilt within two encoder counts over the span,
no overshoot into the sheet beyond 0.05 mm, supply within 210 bar ± 10 %, the cap pressure
below the controllers' 200 bar limit, ω_h within 5 % of √(β(A_A²/V_A + A_B²/V_B)/m) ≈ 83 Hz.
Then: the bad inputs refused before anything runs, the Y1/Y2 deviation stop of both axes,
and the CiA 402-like channel mapping on its own.
"""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from cosim.analysis import hydraulics as hyd
from cosim.commissioning.pressbrake import (
    ENTITY,
    BendCycle,
    bend_targets,
    bring_up,
    drive_scenario,
    run_pressbrake,
)
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.session import CommissioningSession
from cosim.errors import CommissioningError, ScenarioError
from cosim.fmu import FmuSlave
from cosim.hydraulic_plant import HydraulicChannel
from cosim.rerun_read import read_transform_3d
from cosim.scenario import load_scenario
from drivers.cia402 import State
from drivers.errors import FirmwareError
from drivers.firmware_api import ExcitationPoint, FirmwareGains, FirmwareMode
from fmus.build import ensure_fmu

ENC_M = 5e-6
SPAN_M = 2.6
P_S_PA = 210e5
P_LIMIT_PA = 200e5  # hy<i>_p_limit default
QUIET = ["output.rerun=false", "output.report=false", "output.bus_log=false"]


@pytest.fixture(scope="module")
def bend(shipped_run) -> CommissioningResult:
    return shipped_run("pressbrake")  # shared with the other tests of the session


def test_final_depth_within_10_um_on_both_sides(bend: CommissioningResult) -> None:
    errors = bend.summary["bend"]["depth_error_m"]
    assert len(errors) == 2
    assert max(abs(e) for e in errors) <= 1e-5, errors
    rec, tg = bend.artifacts["record"], bend.artifacts["targets"]
    # the summary's figure is the plant's own position after the dwell
    assert rec["y2"][tg.dwell_end + 1] == pytest.approx(0.210, abs=1e-5)


def test_programmed_tilt_reached(bend: CommissioningResult) -> None:
    b = bend.summary["bend"]
    program = math.asin((0.210 - 0.204) / SPAN_M)  # 0.132°
    assert b["tilt_program_rad"] == pytest.approx(program, rel=1e-12)
    assert b["tilt_rad"] == pytest.approx(program, abs=2 * ENC_M / SPAN_M)
    # both sides kept the same time profile: the offset never left the program by more
    # than the CNC's deviation limit (1 mm), which did not trip
    assert 0.0 < b["parallelism_max_m"] < 1e-3


def test_no_overshoot_into_the_sheet(bend: CommissioningResult) -> None:
    assert 0.0 <= bend.summary["bend"]["max_overshoot_m"] <= 5e-5


def test_supply_in_band_and_pressure_limit_respected(bend: CommissioningResult) -> None:
    sp = bend.summary["supply_pressure"]
    assert 0.9 * P_S_PA <= sp["min_Pa"] <= sp["max_Pa"] <= 1.1 * P_S_PA
    cap = bend.summary["bend"]["cap_pressure_max_Pa"]
    assert all(60e5 < p < P_LIMIT_PA for p in cap), cap  # the bend needs ≈ 100 bar
    # the bending force really was taken by the cylinders (≈ 270 / 290 kN)
    force = bend.summary["bend"]["bend_force_max_N"]
    assert all(200e3 < f < 400e3 for f in force), force
    assert bend.ok, bend.checks


def test_hydraulic_natural_frequency_beside_its_formula(bend: CommissioningResult) -> None:
    h = bend.summary["hydraulic"]
    assert 0.10 < h["position_m"] < 0.15  # about mid-stroke
    assert h["wn_formula_Hz"] == pytest.approx(
        hyd.natural_frequency(h["position_m"]) / (2 * math.pi), rel=1e-12
    )
    assert h["wn_formula_Hz"] == pytest.approx(83.0, abs=1.0)
    assert h["wn_measured_Hz"] == pytest.approx(h["wn_formula_Hz"], rel=0.05)
    assert h["min_coherence"] > 0.8


def test_outputs_summary_report_recording_and_bus_log(bend: CommissioningResult) -> None:
    out = bend.out_dir
    summary = json.loads((out / "summary.json").read_text())
    assert set(summary["hydraulic"]) >= {"wn_measured_Hz", "wn_formula_Hz"}
    assert set(summary["bend"]) >= {"depth_error_m", "tilt_rad", "max_overshoot_m",
                                    "parallelism_max_m", "cycle_time_s"}
    assert set(summary["supply_pressure"]) == {"min_Pa", "max_Pa"}
    assert summary["realtime_factor"] > 1.0
    # rapid 195 mm at 60 mm/s + press 7 mm at 10 mm/s + dwell + return 210 mm at 50 mm/s
    assert 8.5 < summary["bend"]["cycle_time_s"] < 10.0
    report = (out / "report.md").read_text()
    assert "bend_cycle.png" in report and (out / "bend_cycle.png").stat().st_size > 10_000
    # the ram as a 3D box tilting: the pose's rotation about y is half the tilt angle
    ram = read_transform_3d(out / "recording.rrd", "/pressbrake/ram")
    tilt_q = 2.0 * np.arcsin(ram.quaternion_xyzw[:, 1].astype(float))
    assert np.max(tilt_q) == pytest.approx(bend.summary["bend"]["tilt_rad"], rel=0.05)
    assert float(np.min(ram.translation_m[:, 2])) == pytest.approx(-0.207, abs=1e-4)
    # both drives on the bus: the CNC's RPDO1 to node 1 and node 2, their TPDO1 back
    log = (out / "bus.log").read_text()
    for cob in ("201", "202", "181", "182"):
        assert f" {cob}#" in log, cob
    texts = bend.artifacts["events"].text
    assert any("bring-up node 1" in t and "CSP" in t for t in texts)
    assert any("bring-up node 2" in t and "CSP" in t for t in texts)
    assert any("Operation enabled" in t for t in texts)


def test_parallelism_is_one_signal_in_recording_summary_report_and_watch(
        bend: CommissioningResult) -> None:
    from cosim.commissioning.pressbrake import PARALLELISM
    from cosim.rerun_read import read_recording

    out = bend.out_dir
    summary = json.loads((out / "summary.json").read_text())
    data = read_recording(out / "recording.rrd", "/pressbrake/**")
    _, dev = data[PARALLELISM]
    _, fe1 = data["/pressbrake/y1/following_error"]
    _, fe2 = data["/pressbrake/y2/following_error"]
    cyc = np.isfinite(dev)
    peak = float(np.max(np.abs(dev[cyc])))
    assert peak == summary["bend"]["parallelism_max_m"]
    np.testing.assert_array_equal(dev[cyc], fe1[cyc] - fe2[cyc])
    # the CNC's watch saw the same deviation (the recorder's sample after each cycle is the
    # watch's at the next one)
    watch = bend.artifacts["deviation"]
    np.testing.assert_array_equal(watch, dev[cyc][: watch.size])
    assert f"{peak * 1e6:.1f}" in (out / "report.md").read_text()
    verdict = next(v for v in summary["verdicts"] if "parallelism" in v["criterion"])
    assert verdict["limit"] == 1e-3 and verdict["passed"]
    # both cylinders send TPDO1 only: the cycle fits classic CAN at 1 Mbit/s
    bus = [v for v in summary["verdicts"] if v["criterion"].startswith("bus fit")]
    assert [(v["passed"], v["advisory"]) for v in bus] == [(True, False), (True, False)]
    assert bus[0]["value"] == pytest.approx(55.76, abs=0.01)
    assert summary["ok"] is True


# ====================================================================== bad input


@pytest.mark.parametrize(
    ("overrides", "pattern"),
    [
        (["plant.beta=-1e9"], r"plant: beta = -1000000000.0 must be > 0"),
        (["pressbrake.depth_Y2_m=0.26"], r"pressbrake.depth_Y2_m = 0.26 m is beyond the stroke"),
        (["pressbrake.depth_Y1_m=0.195"], r"depth_Y1_m = 0.195 m does not reach the sheet"),
        # 150 mm over the 2.6 m span is 3.307°: beyond the programmable 3° (a longer stroke
        # so that only the tilt is wrong)
        (["plant.stroke=0.40", "pressbrake.depth_Y1_m=0.201", "pressbrake.depth_Y2_m=0.351"],
         r"tilt 3\.307° \(depth_Y2_m - depth_Y1_m = 0\.149\d* m .*beyond the programmable 3°"),
    ],
)
def test_bad_input_refused_before_the_run(
    tmp_path: Path, overrides: list[str], pattern: str
) -> None:
    sc = load_scenario("pressbrake", [*overrides, *QUIET])
    out = tmp_path / "out"
    with pytest.raises(ScenarioError, match=pattern):
        run_pressbrake(sc, out, progress=False)
    assert not out.exists()  # nothing ran: no session, no files


def test_tilt_just_inside_3_degrees_is_accepted() -> None:
    from cosim.commissioning.pressbrake import check_pressbrake

    sc = load_scenario("pressbrake", QUIET)
    offset = SPAN_M * math.sin(math.radians(2.99))
    sc = replace(sc, plant={**sc.plant, "stroke": 0.40},
                 pressbrake=replace(sc.pressbrake, depth_Y1_m=0.201, depth_Y2_m=0.201 + offset))
    check_pressbrake(sc)  # no error


# ====================================================================== deviation stop


def test_y1_y2_deviation_quick_stops_both_axes_and_the_ram_is_held(tmp_path: Path) -> None:
    # Y2's controller believes its valve 4x bigger than it is (a commissioning error): its
    # flow linearisation opens the valve a quarter of what it should, so Y2 lags by
    # ≈ 0.75 v/Kv = 1.5 mm in the 60 mm/s rapid: beyond the 1 mm limit.
    sc = load_scenario("pressbrake", [*QUIET, "plant.hy2_K_valve=2.7e-6"])
    targets = bend_targets(sc.pressbrake, 0.200)
    with CommissioningSession(drive_scenario(sc), tmp_path, entity=ENTITY,
                              blueprint_images=[], total_sim_s=1.0, progress=False) as s:
        bring_up(s, sc)
        cycle = BendCycle(s.cnc, targets, sc.pressbrake.deviation_limit_m,
                          plant=s.machine.plant)
        t0_ns = s.master.clock.time_ns
        with pytest.raises(CommissioningError, match=r"Y1/Y2 deviation -1\.0\d+ mm beyond"):
            s.run(targets.y1_m.size, cycle)
        assert cycle.tripped is not None
        assert cycle.k < 200  # tripped in the rapid approach, long before the sheet
        plant = s.machine.plant
        for drive in s.machine.drives:
            steps = [n for _, n in drive.transitions]
            assert 11 in steps  # CiA 402 transition 11: quick stop
            assert drive.state is not State.OPERATION_ENABLED
        # Both cylinders stopped (the quick-stop ramp at 0x6085 = 0.5 m/s² from 60 mm/s takes
        # 120 ms), valves closed. The drives send no velocity (TPDO1 only): the CNC saw the
        # standstill in their positions (within one 5 um count for 20 cycles), and ended the
        # stop there, long before its bound of STOP_CYCLES = 2000 cycles.
        assert math.isnan(s.cnc.axes[0].actual.velocity_m_s) and s.cnc.stopped
        stop_ms = (s.master.clock.time_ns - t0_ns) * 1e-6 - cycle.k
        assert 120 < stop_ms < 400
        assert plant.output("hy1_valve") == 0.0 and plant.output("hy2_valve") == 0.0
        # what moves is the leakage creep below (0.1 mm/s) and the ring-down of the ramp
        assert abs(plant.output("v1")) < 5e-4 and abs(plant.output("v2")) < 5e-4
        y1, y2 = plant.output("y1"), plant.output("y2")
        assert y1 < 0.02 and y2 < 0.02
        # Held with the valves closed (controllers OFF after the stop): only cross-piston
        # leakage lets the ram creep down, C_i·Δp/A_B, a few 0.1 mm/s while the chambers'
        # pressures even out (measured 63 / 82 µm in the first 0.3 s after the stop, 62 / 81 µm in the next).
        for _ in range(2):
            s.master.run_cycles(300)
            assert 0.0 <= plant.output("y1") - y1 < 100e-6
            assert 0.0 <= plant.output("y2") - y2 < 100e-6
            y1, y2 = plant.output("y1"), plant.output("y2")
        assert plant.output("hy1_valve") == 0.0 and plant.output("hy2_valve") == 0.0


def test_pressure_limit_holds_and_faults_the_drive(tmp_path: Path) -> None:
    # a 95 bar cap-pressure limit: the 10 mm bend at Y2 needs ≈ 105 bar
    limit = 95e5
    sc = load_scenario("pressbrake", [*QUIET, f"plant.hy1_p_limit={limit}",
                                      f"plant.hy2_p_limit={limit}"])
    targets = bend_targets(sc.pressbrake, 0.200)
    with CommissioningSession(drive_scenario(sc), tmp_path, entity=ENTITY,
                              blueprint_images=[], total_sim_s=1.0, progress=False) as s:
        bring_up(s, sc)
        cycle = BendCycle(s.cnc, targets, sc.pressbrake.deviation_limit_m,
                          plant=s.machine.plant)
        # the limit held for longer than 0x2001.1 = 100 ms: EMCY 0x8311, fault reaction
        with pytest.raises(CommissioningError, match=r"node 2 faulted: .*torque limited"):
            s.run(targets.y1_m.size, cycle)
        rec = cycle.record()
        assert max(rec["pA1"].max(), rec["pA2"].max()) <= limit + 1e5  # the override's droop
        assert rec["y2"].max() < 0.210 - 1e-3  # stopped short of the depth
        assert [m.code for m in s.cnc.axes[1].emcy] == [0x8311]
        assert all(d.state is not State.OPERATION_ENABLED for d in s.machine.drives)
        assert cycle.tripped is None  # the pressure limit, not the parallelism watch


# ====================================================================== the channel


def test_channel_maps_encoder_counts_csv_ramp_and_refusals() -> None:
    with FmuSlave(ensure_fmu("pressbrake")) as fmu:
        fmu.initialize({"hy1_enable": True, "y1_start": 0.1, "y2_start": 0.1})
        ch = HydraulicChannel(fmu, "hy1_", ticks_per_cycle=8, cycle_s=1e-3)
        ch.set_gains(FirmwareGains(feedback_scale=ENC_M / (2 * math.pi), encoder_counts=1,
                                   torque_limit_Nm=600e3))
        assert ch.force_limit_N == 600e3
        a = ch.actual
        # a linear axis: position in m, no motor angle; the drive's 0x6064 (1 inc per 5 µm
        # "revolution") is the nearest increment of the encoder reading
        assert ch.linear_axis and math.isnan(a.theta_m_rad) and math.isnan(a.omega_m_rad_s)
        assert a.x_scale_m == fmu.get("y1_enc")
        assert math.floor(a.x_scale_m / ENC_M + 0.5) == 20000
        assert a.torque_Nm == pytest.approx(fmu.get("F_hyd1"))  # "torque" = force in N
        # + down: at rest the cylinder pushes up with the weight of its half of the ram
        assert a.torque_Nm == pytest.approx(-1200 * 9.81, rel=0.02)
        # CSV: 10 mm/s integrated into the position target for 100 ms -> 1 mm down
        for _ in range(100):
            ch.set_command(FirmwareMode.CSV, velocity_target=0.010)
            ch.write_inputs()
            fmu.do_step(1_000_000)
            ch.read_outputs()
        assert ch.position_target_m == pytest.approx(0.101, abs=1e-9)
        assert ch.actual.x_load_m == pytest.approx(0.101, abs=0.1e-3)
        assert ch.actual.v_load_m_s == pytest.approx(0.010, rel=0.1)
        assert math.isnan(ch.actual.omega_m_rad_s)  # the velocity is v_load_m_s, m/s
        with pytest.raises(FirmwareError, match="CST"):
            ch.set_command(FirmwareMode.CST, torque_target_Nm=1.0)
        with pytest.raises(FirmwareError, match="position_target = nan"):
            ch.set_command(FirmwareMode.CSP, position_target=math.nan)
        with pytest.raises(FirmwareError, match="excitation point"):
            ch.set_excitation(ExcitationPoint.TORQUE, np.zeros(8))
        with pytest.raises(FirmwareError, match="prefix = 'hy3_'"):
            HydraulicChannel(fmu, "hy3_", ticks_per_cycle=8, cycle_s=1e-3)


def test_python_firmware_path_refused() -> None:
    from cosim.machines import load_machine

    with pytest.raises(ScenarioError, match="firmware_path = 'python'.*in the FMU only"):
        load_machine("pressbrake", [*QUIET, 'machine.firmware_path="python"'])


def test_lost_supply_ends_with_the_ram_held(tmp_path: Path) -> None:
    """Supply lost mid-stroke (pump stopped, accumulator dumped to tank) while the CNC holds
    the ram: the counterbalance valves lock it; it must not fall under its own weight."""
    sc = load_scenario("pressbrake", QUIET)
    with CommissioningSession(drive_scenario(sc), tmp_path, entity=ENTITY,
                              blueprint_images=[], total_sim_s=3.0, progress=False) as s:
        bring_up(s, sc)
        plant = s.machine.plant
        targets = bend_targets(sc.pressbrake, 0.200)
        cycle = BendCycle(s.cnc, targets, sc.pressbrake.deviation_limit_m,
                          plant=s.machine.plant)
        s.run(1500, cycle)  # 1.5 s of the rapid approach: the ram is moving down mid-stroke
        y_hold = (plant.output("y1"), plant.output("y2"))
        assert 0.03 < y_hold[0] < 0.2

        def hold(t_ns: int, actual) -> tuple[float, float]:
            return y_hold

        s.run(200, hold)  # the CNC holds the ram where it is
        y0 = (plant.output("y1"), plant.output("y2"))
        plant.slave.set("pump_enable", False)
        plant.slave.set("supply_dump", True)
        try:
            s.run(2000, hold)  # 2 s without supply
        except CommissioningError:
            pass  # a drive may fault on its following error: it closes its valve, still held
        assert plant.output("p_supply") < 0.2 * P_S_PA  # the supply really is gone
        for y_before, name in zip(y0, ("y1", "y2")):
            assert abs(plant.output(name) - y_before) < 0.5e-3, name  # held within 0.5 mm
        s.stop()
