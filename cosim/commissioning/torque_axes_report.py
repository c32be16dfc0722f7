"""``report.md`` of a torque-axes commissioning: the measured figures of every axis."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from cosim.busload_report import report_section
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.verdict import verdict_section
from cosim.report import Section, Table, event_table, write_report

_ROWS = (
    ("open-loop motor mode (resonance of G_m)", ("open_loop", "motor_mode")),
    ("open-loop anti-resonance of G_m", ("open_loop", "motor_frf_antiresonance")),
    ("load-side mode (pole of G_t)", ("open_loop", "table_antiresonance")),
    ("closed velocity loop, dominant mode", ("velocity_loop",)),
    ("velocity loop with active damping", ("velocity_loop_active_damping",)),
)
_PLOT_STEMS = {
    "mechanics": ("mechanics FRFs G_m and G_t", "frf_mechanics"),
    "velocity_loop": ("closed velocity-loop FRFs", "frf_velocity_loop"),
    "move": ("move and following error", "move_following_error"),
}


def _get(d: dict[str, Any], path: tuple[str, ...]) -> dict[str, Any] | None:
    for key in path:
        if key not in d:
            return None
        d = d[key]
    return d


def move_table(mv: dict[str, Any]) -> Table:
    """The point-to-point move of a summary's ``move`` section (SI values shown in mm, µm,
    ms)."""
    return Table(["quantity", "value"], [
        ["distance [mm]", 1e3 * mv["distance_m"]],
        ["profile duration [s]", mv["profile_duration_s"]],
        ["position gain Kv [1/s]", mv["Kv_1_s"]],
        ["position feedback", mv["position_feedback"]],
        [("max following error [µm] (demand and position at the drive's latch instant, "
          "as recorded)"), 1e6 * mv["max_following_error_m"]],
        ["settling band: ±[µm] around the target", 1e6 * mv["settle_tolerance_m"]],
        [("settling time after the profile end [ms] (0: within the band at the end)"),
         1e3 * mv["settling_time_s"]],
        ["overshoot [µm]", 1e6 * mv["overshoot_m"]],
    ])


def bus_table(b: dict[str, Any], *extra: list[Any]) -> Table:
    """The bus of a summary's ``bus`` section, with ``extra`` rows after it."""
    return Table(["quantity", "value"], [
        ["bit rate [bit/s]", b["bitrate"]],
        ["measured mean load [%]", b["load_percent"]],
        ["measured peak load (100 ms windows) [%]", b["load_percent_peak"]],
        ["cyclic budget: PDOs + SYNC [%]", b["load_percent_cyclic_budget"]],
        ["frames on the bus", b["frames"]],
        *extra,
    ])


def _axis_sections(name: str, s: dict[str, Any], out_dir: Path, single: bool) -> list[Section]:
    modal = Table(["quantity", "ω_n [rad/s]", "f [Hz]", "ζ [%]"])
    for label, path in _ROWS:
        m = _get(s, path)
        if m is not None:
            modal.rows.append([label, f"{m['wn_rad_s']:.1f}", f"{m['f_Hz']:.2f}",
                               f"{100 * m['zeta']:.3f}"])
    tables = [modal]
    ad = s.get("velocity_loop_active_damping")
    text = [f"Feed constant {1e3 * s['feed_constant_m']:.4g} mm per motor revolution."]
    if ad is not None:
        tables.append(Table(["quantity", "measured"], [
            ["resonance peak attenuation by active damping [dB]", ad["peak_attenuation_dB"]],
        ]))
    else:
        text.append("The axis has no acceleration signal: no active damping was measured.")
    move = move_table(s["move"])
    fits = s["fits"]
    fit = Table(["fit", "rms log10 error"],
                [[k, v] for k, v in fits["rms_log_error"].items()])
    suffix = "" if single else f"_{name}"
    plots = [(label, out_dir / f"{stem}{suffix}.png") for label, stem in _PLOT_STEMS.values()]
    head = "Axis" if single else f"Axis {name}"
    return [
        Section(f"{head}: modes", text, [modal, *tables[1:], fit], plots[:2]),
        Section(f"{head}: point-to-point move", [], [move], plots[2:]),
    ]


def write_torque_axes_report(result: CommissioningResult, out_dir: Path) -> Path:
    """Write ``report.md``: per axis its modes, active damping and move, then the bus."""
    s = result.summary
    axes: dict[str, dict[str, Any]] = s["axes"]
    single = len(axes) == 1
    analytic = s.get("analytic") or {}
    intro = [
        (f"Machine `{s['machine']}` (type `{s['machine_type']}`, plant FMU "
         f"`{s['plant_fmu']}`), drive firmware on the **{s['firmware_path']}** path. "
         f"Simulated {s['simulated_time_s']:.2f} s at a real-time factor of "
         f"{s['realtime_factor']:.1f} (lockstep, one process)."),
        ("Every value below is measured on the simulated axes through the bus, as on a real "
         "machine: the drive's measuring function injects a chirp and traces at the drive "
         "tick; H1 FRFs are fitted with a rational model."),
    ]
    if analytic.get("model") is None:
        intro.append(f"**No analytic model:** {analytic.get('note', 'none for this machine')}. "
                     "The figures stand alone; compare them with your own model.")
    b = s["bus"]
    bus = bus_table(b, [
        "frames ignored by the first drive (unknown COB-ID / short RPDO)",
        b["drive_counters"]["unknown_cob_id"] + b["drive_counters"]["rpdo_too_short"]])
    load_text, load_tables = report_section(s)
    log = event_table(result.artifacts["events"].t_ns, result.artifacts["events"].text)
    sections = [verdict_section(result.verdicts), Section("Summary", intro, [])]
    for name, axis in axes.items():
        sections += _axis_sections(name, axis, out_dir, single)
    sections += [
        Section("Bus", load_text, [bus, *load_tables], [("bus load", out_dir / "bus_load.png")]),
        Section("Commissioning log", [], [log]),
    ]
    return write_report(out_dir / "report.md", f"Commissioning report: {s['machine']}",
                        sections)
