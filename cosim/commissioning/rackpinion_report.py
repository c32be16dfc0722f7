"""``report.md`` of the rack-and-pinion commissioning."""

from __future__ import annotations

from pathlib import Path

from cosim.analysis.deviation import format_deviation_of, unmodelled_statement
from cosim.busload_report import report_section
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.verdict import verdict_section
from cosim.report import Section, Table, event_table, write_report


def write_rackpinion_report(result: CommissioningResult, out_dir: Path) -> Path:
    """Write ``report.md``: tool-tip modes against the model, preload, bus, plots.

    Reads ``analytic.tool_tip_mode_deviation`` (``deviation_<q>_percent`` or
    ``deviation_<q>_abs`` per quantity, :func:`cosim.analysis.deviation.deviation_fields`)
    and the optional ``analytic.unmodelled_parameters`` (list of str), stated above the
    comparison table.
    """
    s = result.summary
    m, a = s["tool_tip_mode"], s["analytic"]["tool_tip_mode"]
    dev = s["analytic"]["tool_tip_mode_deviation"]
    modal = Table(["", "f [Hz]", "ζ [%]", "modal stiffness [N/µm]", "modal mass [kg]"], [
        ["measured (shaker, H1, modal fit)", f"{m['f_Hz']:.3f}", f"{100 * m['zeta']:.3f}",
         f"{m['modal_stiffness_N_per_m'] * 1e-6:.2f}", f"{m['modal_mass_kg']:.0f}"],
        ["model", f"{a['f_Hz']:.3f}", f"{100 * a['zeta']:.3f}",
         f"{a['modal_stiffness_N_per_m'] * 1e-6:.2f}", f"{a['modal_mass_kg']:.0f}"],
        ["deviation", format_deviation_of(dev, "f_Hz", "Hz"),
         format_deviation_of(dev, "zeta", "pp", 100.0),
         format_deviation_of(dev, "modal_stiffness_N_per_m", "N/µm", 1e-6),
         format_deviation_of(dev, "modal_mass_kg", "kg")],
    ])
    others = Table(["fitted mode", "f [Hz]", "ζ [%]", "k [N/µm]", "m [kg]"], [
        [str(i + 1), f"{x['f_Hz']:.3f}", f"{100 * x['zeta']:.3f}",
         f"{x['modal_stiffness_N_per_m'] * 1e-6:.2f}", f"{x['modal_mass_kg']:.0f}"]
        for i, x in enumerate(s["modes"])
    ])
    p = s["preload"]
    pre = Table(["quantity", "value"], [
        ["tension torque M_T [% / N m]", f"{p['M_T_percent']} / {p['M_T_Nm']:.2f}"],
        ["master static torque [N m]", f"{p['torque_master_Nm']:+.3f}"],
        ["slave static torque [N m]", f"{p['torque_slave_Nm']:+.3f}"],
    ])
    b = s["bus"]
    bus = Table(["quantity", "value"], [
        ["axes on the bus", b["axes"]], ["bit rate [bit/s]", b["bitrate"]],
        ["measured mean load [%]", b["load_percent"]],
        ["cyclic budget, both drives + SYNC [%]", b["load_percent_cyclic_budget"]],
        ["frames", b["frames"]],
    ])
    load_text, load_tables = report_section(s)
    st = s["settings"]
    log = event_table(result.artifacts["events"].t_ns, result.artifacts["events"].text)
    sentence = unmodelled_statement(s["analytic"].get("unmodelled_parameters", []))
    sections = [
        verdict_section(result.verdicts),
        Section("Tool-tip mode", [
            (f"Kp {st['Kp_Nms_rad']} N m s/rad, Ti {1e3 * st['Ti_s']:.0f} ms, Kv "
             f"{st['Kv_m_min_mm']} (m/min)/mm, preload {st['preload_percent']} %. Simulated "
             f"{s['simulated_time_s']:.1f} s at a real-time factor of "
             f"{s['realtime_factor']:.1f}."),
            ("A shaker chirp at the tool tip, traced synchronously with the scale and both "
             "motor encoders at the drive tick; the H1 accelerance is fitted with "
             f"{len(s['modes'])} modes at once (so the 32 Hz mode does not bias the 35 Hz "
             f"one). Minimum coherence in the band: {s['frf']['min_coherence_in_band']:.4f}. "
             "The model is built from the plant FMU's parameter values; deviations are "
             "(measured − model)/model in %, or Δ = measured − model where the model value "
             "is 0 (ζ in percentage points, pp)."),
            *([sentence] if sentence else []),
        ], [modal, others], [("tool-tip FRF", out_dir / "frf_tool_tip.png")]),
        Section("Preload", [], [pre], [("motor torques", out_dir / "preload_torques.png")]),
        Section("Bus", load_text, [bus, *load_tables]),
        Section("Commissioning log", [], [log]),
    ]
    return write_report(out_dir / "report.md",
                        "Commissioning report: rack-and-pinion master–slave axis", sections)
