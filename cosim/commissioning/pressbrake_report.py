"""``report.md`` of the press-brake commissioning."""

from __future__ import annotations

from pathlib import Path

from cosim.busload_report import report_section
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.verdict import verdict_section
from cosim.report import Section, Table, event_table, write_report


def write_pressbrake_report(result: CommissioningResult, out_dir: Path) -> Path:
    """Write ``report.md``: natural frequency, bending cycle, supply, plot, bus load, log."""
    s = result.summary
    h, b, sp = s["hydraulic"], s["bend"], s["supply_pressure"]
    hyd = Table(["", "f [Hz]"], [
        [(f"measured (FRF at y = {h['position_m'] * 1e3:.1f} mm, min coherence "
          f"{h['min_coherence']:.3f})"), f"{h['wn_measured_Hz']:.2f}"],
        ["formula √(β(A_A²/V_A + A_B²/V_B)/m)", f"{h['wn_formula_Hz']:.2f}"],
        ["deviation [%]", f"{100 * (h['wn_measured_Hz'] / h['wn_formula_Hz'] - 1):+.2f}"],
    ])
    bend = Table(["quantity", "Y1", "Y2"], [
        ["programmed depth [mm]", f"{b['depth_Y1_m'] * 1e3:.3f}", f"{b['depth_Y2_m'] * 1e3:.3f}"],
        ["depth error after the dwell [µm]", f"{b['depth_error_m'][0] * 1e6:+.2f}",
         f"{b['depth_error_m'][1] * 1e6:+.2f}"],
        ["max bending force [kN]", f"{b['bend_force_max_N'][0] * 1e-3:.1f}",
         f"{b['bend_force_max_N'][1] * 1e-3:.1f}"],
        ["max cap pressure [bar]", f"{b['cap_pressure_max_Pa'][0] * 1e-5:.1f}",
         f"{b['cap_pressure_max_Pa'][1] * 1e-5:.1f}"],
    ])
    cyc = Table(["quantity", "value"], [
        ["tilt reached / programmed [°]",
         f"{b['tilt_rad'] * 57.29577951308232:.4f} / {b['tilt_program_rad'] * 57.29577951308232:.4f}"],
        ["max overshoot into the sheet [µm]", f"{b['max_overshoot_m'] * 1e6:.2f}"],
        [("max Y1/Y2 parallelism deviation [µm] (TPDO positions against the targets they "
          "answer, as recorded and watched by the CNC)"), f"{b['parallelism_max_m'] * 1e6:.1f}"],
        ["cycle time [s]", f"{b['cycle_time_s']:.3f}"],
        ["supply min / max [bar]", f"{sp['min_Pa'] * 1e-5:.1f} / {sp['max_Pa'] * 1e-5:.1f}"],
        ["real-time factor (lockstep, CAN)", f"{s['realtime_factor']:.1f}"],
        ["bus load [%] / frames", f"{s['bus']['load_percent']:.1f} / {s['bus']['frames']}"],
    ])
    load_text, load_tables = report_section(s)
    log = event_table(result.artifacts["events"].t_ns, result.artifacts["events"].text)
    sections = [
        verdict_section(result.verdicts),
        Section("Hydraulic natural frequency", [
            ("Measured on the plant FMU alone: both valves at 0.2 opening plus a periodic "
             "multisine 40-140 Hz while the ram moves down through mid-stroke; H1 of the "
             "cylinder velocity over the spool position, two-pole rational fit."),
        ], [hyd], [("plant FRF v1/xv1 with the fit", out_dir / "frf_hydraulic.png")]),
        Section("Bending cycle", [
            ("Both hydraulic axes in CSP over CAN (1 kHz), the same time profile on Y1 and Y2 "
             "with the programmed offset ramped in while pressing. Position PI with flow "
             "linearisation and dynamic pressure feedback in each axis controller: the "
             "integral removes the load error a plain P loop leaves. The CNC quick-stops both "
             "axes when the Y1/Y2 deviation from the programmed offset exceeds its limit."),
        ], [bend, cyc], [("positions, pressures, force and parallelism",
                                  out_dir / "bend_cycle.png")]),
        *([Section("Bus", load_text, load_tables)] if load_tables else []),
        Section("Commissioning log", [], [log]),
    ]
    return write_report(out_dir / "report.md", "Commissioning report: press brake", sections)
