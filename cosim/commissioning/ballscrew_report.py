"""``report.md`` of the ballscrew commissioning."""

from __future__ import annotations

from pathlib import Path

from cosim.analysis.deviation import format_deviation_of, unmodelled_statement
from cosim.busload_report import report_section
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.torque_axes_report import bus_table, move_table
from cosim.commissioning.verdict import verdict_section
from cosim.report import Section, Table, event_table, write_report

_ROWS = (
    ("open-loop motor mode", ("open_loop", "motor_mode")),
    ("table anti-resonance", ("open_loop", "table_antiresonance")),
    ("velocity loop, dominant mode", ("velocity_loop",)),
    ("velocity loop with active damping", ("velocity_loop_active_damping",)),
)


def _get(d: dict, path: tuple[str, ...]) -> dict:
    for key in path:
        d = d[key]
    return d


def _modal_cells(block: dict) -> list[str]:
    """ω_n, ζ of a summary block, then its deviations (ζ absolute in percentage points)."""
    zeta = 100.0 * block["zeta"] + 0.0  # + 0.0: a model ζ of -0.0 reads 0.000
    return [f"{block['wn_rad_s']:.1f}", f"{zeta:.3f}",
            format_deviation_of(block, "wn_rad_s", "rad/s"),
            format_deviation_of(block, "zeta", "pp", 100.0)]  # fmt: skip


def write_ballscrew_report(result: CommissioningResult, out_dir: Path) -> Path:
    """Write ``report.md`` with the modal table, the move, the bus and the plots.

    Reads the summary's ``analytic`` section: ``continuous`` and ``discrete`` with
    ``deviation_<q>_percent`` or ``deviation_<q>_abs`` per quantity
    (:func:`cosim.analysis.deviation.deviation_fields`), and the optional
    ``unmodelled_parameters`` (list of str), stated above the comparison table.
    """
    s = result.summary
    cont = s["analytic"]["continuous"]
    disc = s["analytic"]["discrete"]
    modal = Table(
        ["quantity", "measured ω_n [rad/s]", "measured ζ [%]", "model ω_n [rad/s]",
         "model ζ [%]", "Δω_n", "Δζ", "8 kHz model ω_n", "8 kHz model ζ [%]",
         "Δω_n vs 8 kHz", "Δζ vs 8 kHz"]
    )
    for label, path in _ROWS:
        m, c, d = _get(s, path), _get(cont, path), _get(disc, path)
        modal.rows.append(
            [label, f"{m['wn_rad_s']:.1f}", f"{100 * m['zeta']:.3f}", *_modal_cells(c),
             *_modal_cells(d)]
        )
    ad = s["velocity_loop_active_damping"]
    c_ad, d_ad = cont["velocity_loop_active_damping"], disc["velocity_loop_active_damping"]
    att = Table(["quantity", "measured", "model (continuous)", "Δ", "model (8 kHz)",
                 "Δ vs 8 kHz"], [[
        "resonance peak attenuation by active damping [dB]", ad["peak_attenuation_dB"],
        c_ad["peak_attenuation_dB"], format_deviation_of(c_ad, "peak_attenuation_dB", "dB"),
        d_ad["peak_attenuation_dB"], format_deviation_of(d_ad, "peak_attenuation_dB", "dB"),
    ]])  # fmt: skip
    move = move_table(s["move"])
    b = s["bus"]
    bus = bus_table(b, [
        "frames ignored by the drive (unknown COB-ID / short RPDO)",
        b["drive_counters"]["unknown_cob_id"] + b["drive_counters"]["rpdo_too_short"]])
    sentence = unmodelled_statement(s["analytic"].get("unmodelled_parameters", []))
    unmodelled = [sentence] if sentence else []
    load_text, load_tables = report_section(s)
    log = event_table(result.artifacts["events"].t_ns, result.artifacts["events"].text)
    sections = [
        verdict_section(result.verdicts),
        Section("Summary", [
            (f"Machine `{s['machine']}`, drive firmware on the **{s['firmware_path']}** path. "
             f"Simulated {s['simulated_time_s']:.2f} s at a real-time factor of "
             f"{s['realtime_factor']:.1f} (lockstep, one process)."),
            ("Every value below is measured on the simulated axis through the bus, as on a "
             "real machine: the drive's measuring function injects a chirp and traces at the "
             "drive tick; H1 FRFs are fitted with a rational model (with a pure delay). The "
             "model columns come from a python-control model of the plant's parameters: "
             "continuous, and discretised at the 125 µs drive tick (ZOH plant, Tustin PI, "
             "encoder backward-difference velocity) as the firmware runs. Deviations are "
             "(measured − model)/model in %; where the model value is 0 they are the "
             "difference Δ = measured − model (for ζ in percentage points, pp)."),
            *unmodelled,
        ], [modal, att]),
        Section("Frequency responses", [], [], [
            ("mechanics FRFs", out_dir / "frf_mechanics.png"),
            ("closed velocity loop FRFs", out_dir / "frf_velocity_loop.png"),
        ]),
        Section("Point-to-point move", [], [move], [
            ("following error", out_dir / "move_following_error.png")
        ]),
        Section("Bus", load_text, [bus, *load_tables], [("bus load", out_dir / "bus_load.png")]),
        Section("Commissioning log", [], [log]),
    ]
    return write_report(
        out_dir / "report.md", "Commissioning report: ballscrew feed drive", sections
    )
