"""``report.md`` of ``cosim tune``: the machine file's gains beside the proposal, predicted
and confirmed, the acceleration-feedback designs, the position loop, the step and the move,
with the open loops as Bode and Nyquist plots."""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from cosim.analysis.frf import Frf
from cosim.analysis.loop_tuning import AGREEMENT, DESIGN_RESERVE, LoopMargins
from cosim.commissioning.verdict import verdict_section
from cosim.report import Section, Table, write_report

if TYPE_CHECKING:
    from cosim.commissioning.result import CommissioningResult
    from cosim.commissioning.tuning import AxisTuning
    from cosim.scenario import Scenario

_MARGIN_HEADER = ["crossover [Hz]", "phase margin [°]", "gain margin [dB]", "Ms"]


def _m(m: LoopMargins | None) -> list[object]:
    if m is None:
        return ["—"] * 4
    return [m.crossover_Hz, m.pm_deg, m.gm_dB, m.ms]


def _plots(t: AxisTuning, out_dir: Path, suffix: str, ms: float) -> list[tuple[str, Path]]:
    from cosim.plots import bode_plot, nyquist_plot

    def frf(key: str) -> Frf | None:
        if key not in t.frfs:
            return None
        f, H = t.frfs[key]
        return Frf(f, H, None, "e", ("L",))

    out: list[tuple[str, Path]] = []
    conf, pred = frf("confirmed"), frf("predicted")
    file_m, file_p = frf("file_measured"), frf("file_predicted")
    if conf is not None:
        measured = [x for x in (conf, file_m) if x is not None]
        labels = ["L at the proposal, confirmation run"] + (
            ["L at the machine file's gains, measured"] if file_m is not None else [])
        fits: dict[str, Any] = {}
        if pred is not None:
            fits["L at the proposal, predicted"] = pred
        if file_p is not None and file_m is not None:
            fits["L at the machine file's gains, predicted"] = file_p
        path = out_dir / f"tune_velocity_loop{suffix}.png"
        bode_plot(path, measured, fits, f"Open velocity loop {t.run.name}", labels=labels,
                  quantities=["L"] * len(measured), fit_of=[0, 1][:len(fits)],
                  show_coherence=False)
        out.append((("open velocity loop: predicted from the torque-chirp FRF (dashed), "
                     "recomputed from the closed-loop measurement (solid)"), path))
        loops = [("proposal, confirmation run", conf)]
        if pred is not None:
            loops.append(("proposal, predicted", pred))
        if file_m is not None:
            loops.append(("machine file's gains, measured", file_m))
        path = out_dir / f"tune_nyquist{suffix}.png"
        nyquist_plot(path, loops, ms, f"Velocity loop {t.run.name}: Nyquist",
                     styles=[{"color": "tab:blue"}, {"color": "tab:blue", "ls": "--"},
                             {"color": "tab:gray"}][:len(loops)])
        out.append(("Nyquist plot of the velocity loop and the Ms circle", path))
    pc, pp = frf("position_confirmed"), frf("position_predicted")
    if pc is not None:
        path = out_dir / f"tune_position_loop{suffix}.png"
        bode_plot(path, [pc], {"L_p predicted from the closed velocity loop": pp} if pp else {},
                  f"Open position loop {t.run.name} (Kv {t.Kv_1_s:.4g} 1/s)",
                  labels=["L_p, chirp on the demand"], quantities=["L_p"],
                  show_coherence=False)
        out.append((("open position loop: predicted (dashed) and measured with a chirp on "
                     "the position demand (solid)"), path))
    return out


def _axis_sections(t: AxisTuning, sc: Scenario, out_dir: Path, single: bool,
                   ms: float) -> list[Section]:
    name = t.run.name
    on = "" if single else f" {name}"
    omega0 = sc.experiments.active_damping.omega0_rad_s
    fg, p = t.file_gains, t.proposal
    head = ["gains", "Kp", "Ki", "acc. feedback [×1/ω0]", "", *_MARGIN_HEADER,
            "bandwidth v_load/v_set [Hz]", "peak v_load/v_set"]
    rows: list[Sequence[object]] = [
        ["machine file", fg["Kp"], fg["Ki"], fg["acc_gain_s"] * omega0, "predicted",
         *_m(t.file_predicted), t.file_load_bw_predicted, t.file_load_peak_predicted],
        ["machine file", fg["Kp"], fg["Ki"], fg["acc_gain_s"] * omega0,
         "measured (closed loop)", *_m(t.file_measured), t.file_load_bw_measured,
         t.file_load_peak_measured],
    ]
    if p is not None:
        rows += [
            ["**proposal**", p.Kp, p.Ki, p.acc_gain_s * omega0, "predicted", *_m(p.margins),
             p.load_bandwidth_Hz, p.load_peak],
            ["**proposal**", p.Kp, p.Ki, p.acc_gain_s * omega0, "confirmation run",
             *_m(t.confirmed), t.confirmed_load_bw, t.confirmed_load_peak],
        ]
    if t.no_acc is not None and t.no_acc is not p:
        q = t.no_acc
        rows.append(["best without acc. feedback", q.Kp, q.Ki, 0.0, "predicted",
                     *_m(q.margins), q.load_bandwidth_Hz, q.load_peak])
    text = [(
        f"ω0 = {omega0:g} rad/s is the machine file's `experiments.active_damping`. The "
        "predicted rows are the open loop built from the torque-chirp FRF with the 8 kHz PI, "
        "current loop and sampling as the firmware runs them; the measured rows are "
        "recomputed from a chirp on the velocity set-point in closed loop, "
        "`L = K/(T/r) − 1`, with no plant model.")]
    if t.no_acc is None and t.no_acc_error:
        text.append(f"Without acceleration feedback: {t.no_acc_error}.")
    tables = [Table(head, rows)]
    if t.per_acc:
        tables.append(Table(
            ["acc. feedback [×1/ω0]", "Kp", "Ki", *_MARGIN_HEADER, "bandwidth [Hz]", "peak"],
            [[q.acc_gain_s * omega0, q.Kp, q.Ki, *_m(q.margins), q.load_bandwidth_Hz,
              q.load_peak] for q in t.per_acc]))
        text.append("The second table: the best design at each acceleration-feedback gain "
                    "tried (at the proposal's integral ratio).")
    mv = sc.experiments.move
    pos_rows: list[Sequence[object]] = [
        ["machine file", mv.Kv_1_s, "predicted", *_m(t.file_Kv_predicted)],
        ["**proposal**", t.Kv_1_s, "predicted", *_m(t.Kv_predicted)],
        ["**proposal**", t.Kv_1_s, "confirmation run (chirp on the demand)",
         *_m(t.Kv_confirmed)],
    ]
    pos = Table(["gains", "Kv [1/s]", "", *_MARGIN_HEADER], pos_rows)
    def figures(st: dict[str, Any], mo: dict[str, Any]) -> list[object]:
        return [1e6 * st.get("step_m", math.nan), st.get("overshoot_percent"),
                1e3 * st.get("rise_time_s", math.nan), 1e3 * st.get("settling_time_s", math.nan),
                1e6 * mo.get("max_following_error_m", math.nan),
                1e3 * mo.get("settling_time_s", math.nan), 1e6 * mo.get("overshoot_m", math.nan)]

    mo = t.move or t.file_move
    motion = Table(
        ["gains", "Kv [1/s]", "step [µm]", "step overshoot [%]", "rise 10–90 % [ms]",
         "settling ±2 % [ms]",
         f"move {mo.get('distance_m', math.nan) * 1e3:g} mm: max following error [µm]",
         "move settling [ms]", "move overshoot [µm]"],
        [["machine file", mv.Kv_1_s, *figures(t.file_step, t.file_move)],
         ["**proposal**", t.Kv_1_s, *figures(t.step, t.move)]])
    images = _plots(t, out_dir, "" if single else f"_{name}", ms)
    return [
        Section(f"Velocity loop{on}", text, tables),
        Section(f"Position loop{on}", [(
            "The CNC's position loop at the bus cycle, designed on the closed velocity loop "
            "measured at the proposed gains (`L_p = Kv·z⁻¹·Tc/(z − 1)·T_v`), then measured "
            "with a chirp on the position demand (`L_p = T/(1 − T)`).")], [pos]),
        Section(f"Step and move{on}", [
            ("A position step of the P loop (no feed-forward), then the machine file's move "
            f"with feed-forward {mv.feedforward:g}: at the machine file's gains in the "
            "measurement run, at the proposal in the confirmation run.")], [motion], images),
    ]


def tuning_text(result: CommissioningResult) -> str:
    """A few lines for the terminal: per axis the proposal and its confirmed margins."""
    lines = []
    for name, a in result.summary["axes"].items():
        p, c = a.get("proposal"), a.get("velocity_loop_confirmed")
        if a.get("error"):
            lines.append(f"{name}: no proposal: {a['error']}")
            continue
        if p and c:
            lines.append(
                f"{name}: velocity loop Kp {p['Kp']:.5g}, Ki {p['Ki']:.5g}, acceleration "
                f"feedback {p['acc_gain_s']:.4g} s: crossover {c['crossover_Hz']:.0f} Hz, "
                f"phase margin {c['pm_deg']:.1f}°, gain margin {c['gm_dB']:.1f} dB, Ms "
                f"{c['ms']:.2f} (confirmed; predicted {p['predicted']['pm_deg']:.1f}°, "
                f"{p['predicted']['gm_dB']:.1f} dB, {p['predicted']['ms']:.2f})")
        pl = a.get("position_loop") or {}
        pc = pl.get("confirmed")
        if pc:
            lines.append(
                f"{name}: position loop Kv {pl['Kv_1_s']:.4g} 1/s: crossover "
                f"{pc['crossover_Hz']:.1f} Hz, phase margin {pc['pm_deg']:.1f}°, gain margin "
                f"{pc['gm_dB']:.1f} dB, Ms {pc['ms']:.2f} (confirmed)")
        mv = a.get("move") or {}
        if mv:
            lines.append(f"{name}: move: max following error "
                         f"{1e6 * mv['max_following_error_m']:.2f} µm")
    files = result.summary.get("files") or {}
    lines.append("gains written: " + ", ".join(files.values()) if files else
                 "no gains written: the proposal did not pass (see report.md)")
    return "\n".join(lines)


def write_tuning_report(result: CommissioningResult, sc: Scenario, out_dir: Path) -> Path:
    """Write ``report.md`` of a tuning run."""
    s = result.summary
    b = s["bounds"]
    tunings: list[AxisTuning] = result.artifacts["tunings"]
    single = len(tunings) == 1
    files = s.get("files") or {}
    if s.get("integral_ratio") is None:
        integral = ("keeps the machine file's integral corner `Ki/Kp` (with velocity "
                    "feed-forward alone, a stiffer integral overshoots after each "
                    "acceleration and costs following error; give `--integral-ratio` to "
                    "set it from the crossover)")
    else:
        integral = (f"sets the integral corner `Ki/Kp` to the crossover / "
                    f"{s['integral_ratio']:g}")
    intro = [
        (f"Machine `{s['machine']}`, loops tuned: **{s['loop']}**. Bounds: phase margin ≥ "
         f"{b['pm_deg']:g}°, gain margin ≥ {b['gm_dB']:g} dB, Ms ≤ {b['ms']:g}. The design "
         f"keeps a reserve inside them ({DESIGN_RESERVE.pm_deg:g}°, {DESIGN_RESERVE.gm_dB:g} "
         f"dB, Ms and peaks /{DESIGN_RESERVE.ms:g}) so that the confirmation, measured with "
         "its own noise, meets the bounds themselves; it must also agree with its prediction "
         f"within {AGREEMENT.pm_deg:g}°, {AGREEMENT.gm_dB:g} dB and "
         f"{100 * (AGREEMENT.ms - 1):g} % of Ms."),
        ("The velocity PI (and the acceleration feedback, on an axis that has an "
         "acceleration signal) maximises the crossover of the velocity loop, with the "
         "resonance peak of the load velocity over the velocity set-point at most "
         f"{s['max_load_peak']:g} ({20 * math.log10(s['max_load_peak']):.1f} dB: the load's "
         f"mode stays damped); it {integral}. The position gain Kv is the largest that "
         "meets the bounds with the closed position loop peaking at most "
         f"{s['max_position_peak']:g} ({20 * math.log10(s['max_position_peak']):.1f} dB)."),
    ]
    if files:
        intro.append("Written (the proposal was confirmed): " + ", ".join(
            f"`{v}`" for v in files.values()) + ".")
    else:
        intro.append("**No gains files were written: the proposal failed its "
                     "confirmation** (see the verdicts).")
    sections = [verdict_section(result.verdicts), Section("Summary", intro, [])]
    for t in tunings:
        sections += _axis_sections(t, sc, out_dir, single, float(b["ms"]))
    return write_report(out_dir / "report.md", f"Tuning report: {s['machine']}", sections)
