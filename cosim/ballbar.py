"""``cosim ballbar``: the ISO 230-4 circular test of two axes, through the whole stack.

The test is what a commissioning engineer runs with a ballbar (Renishaw QC20-W): the CNC
moves two axes around a circle of radius R at feed F, and the deviation of the measured
path from the circle shows how the servo settings shape the contour. Here every part is
the one a commissioning run uses:

* the program is a part program (``ballbar_ccw.nc``, written beside the results): a
  radial feed-in, a lead-in arc, the 360° data arc and a lead-out arc, then back to the
  centre (:mod:`cosim.cnc.part_program`);
* the CNC interpolates it at the bus cycle with jerk-limited feed
  (:class:`~cosim.cnc.interpolation.PathInterpolator`) and closes each axis's P position
  loop with velocity feed-forward (:class:`~cosim.cnc.path_follower.PathFollower`, its own
  ``Kv`` per axis);
* the targets go to the CiA 402 drives as CSV RPDOs over the bus, the plant FMUs move, and
  the drives' TPDOs bring back the positions of the linear scales (the measuring system);
* the measured path over the data arc is analysed as a ballbar report does
  (:func:`cosim.analysis.ballbar.analyse_ballbar`): circular deviation G, radial deviation
  F, the radius change, the best-fit centre, the reversal spikes at the quadrants and the
  ellipse of a Kv mismatch, beside the first-order theory of the same loops.

Outputs in the run folder: ``summary.json``, ``report.md``, ``ballbar_<dir>.png`` (the polar
plot, error magnified), ``ballbar_<dir>.nc`` (the programs), and as the machine file's
``[output]`` asks the bus trace and ``recording.rrd`` (the axes' signals, and under
``/<machine>/ballbar/<dir>`` the nominal circle and the measured path in 3D, its radial
error magnified and coloured).
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from cosim.cnc.part_program_plan import LOOP_DELAY_CYCLES, xy_axes
from cosim.errors import CommissioningError, ScenarioError
from cosim.scenario import Scenario

if TYPE_CHECKING:  # the analysis (SciPy, matplotlib) loads when a test runs, not with the CLI
    from cosim.analysis.ballbar import BallbarResult

#: Arc run before and after the 360° data arc, deg (ISO 230-4 asks for an arc of run-in
#: and run-out so that the data arc is at constant feed; 90° is what ballbar software uses
#: for a full-circle test).
OVERSHOOT_DEG = 90.0
#: Directions a test may run, as ``--direction`` names them.
DIRECTIONS = {"ccw": (True,), "cw": (False,), "both": (True, False)}


@dataclass(frozen=True)
class BallbarSpec:
    """What one ``cosim ballbar`` runs.

    Attributes
    ----------
    radius_m : float
        Nominal radius R, m.
    feed_m_s : float
        Feed along the circle, m/s.
    ccw : tuple of bool
        The runs, in order (True: counter-clockwise, G3).
    Kv_1_s : (float, float)
        Position gain of X and Y, 1/s.
    feedforward : float
        Velocity feed-forward fraction (0..1).
    overshoot_deg : float
        Lead-in and lead-out arcs, deg.
    """

    radius_m: float
    feed_m_s: float
    ccw: tuple[bool, ...]
    Kv_1_s: tuple[float, float]
    feedforward: float
    overshoot_deg: float = OVERSHOOT_DEG

    def check(self) -> None:
        """Refuse values no test can run, naming the option.

        Raises
        ------
        ScenarioError
            For a radius or feed that is not positive and finite, a Kv that is not, a
            feed-forward outside 0..1 or an overshoot outside 0..180°.
        """
        for name, value in (("--radius", self.radius_m), ("--feed", self.feed_m_s)):
            if not (math.isfinite(value) and value > 0.0):
                raise ScenarioError(f"{name} = {value!r} must be positive and finite")
        for name, kv in zip(("X", "Y"), self.Kv_1_s, strict=True):
            if not (math.isfinite(kv) and kv > 0.0):
                raise ScenarioError(f"--kv of axis {name} = {kv!r} 1/s must be positive")
        if not (math.isfinite(self.feedforward) and 0.0 <= self.feedforward <= 1.0):
            raise ScenarioError(f"--feedforward = {self.feedforward!r} must be in 0..1")
        if not (0.0 <= self.overshoot_deg <= 180.0):
            raise ScenarioError(f"overshoot = {self.overshoot_deg!r} deg must be in 0..180")


def circle_program(radius_m: float, feed_m_s: float, ccw: bool,
                   overshoot_deg: float = OVERSHOOT_DEG) -> tuple[str, int]:
    """The part program of one circular test about the origin, and the line of its data arc.

    The tool feeds in radially from the centre to (R, 0), runs ``overshoot_deg`` of lead-in
    arc, the 360° data arc from there, ``overshoot_deg`` of lead-out, and returns to the
    centre. All arcs are of the one circle, so the interpolator runs them at one feed.

    Returns
    -------
    (str, int)
        The program text (mm, mm/min) and the number of its data-arc line.
    """
    r_mm = radius_m * 1e3
    f = feed_m_s * 60e3
    g = "G3" if ccw else "G2"
    sign = 1.0 if ccw else -1.0
    a_in = math.radians(sign * overshoot_deg)
    a_out = math.radians(sign * 2.0 * overshoot_deg)

    def xy(angle: float) -> tuple[float, float]:
        return r_mm * math.cos(angle), r_mm * math.sin(angle)

    def num(v: float) -> str:
        return f"{0.0 if abs(v) < 5e-7 else v:.6f}"  # no "-0.000000"

    def at(x: float, y: float) -> str:
        return f"X{num(x)} Y{num(y)}"

    x1, y1 = xy(a_in)
    x2, y2 = xy(a_out)
    lines = [
        (f"(ISO 230-4 circular test: R = {r_mm:g} mm, F = {f:g} mm/min, "
         f"{'counter-clockwise' if ccw else 'clockwise'})"),
        "G21 G90 G17",
        f"G1 {at(r_mm, 0.0)} F{num(f)}",                               # feed in to the circle
    ]
    if overshoot_deg > 0.0:
        lines.append(f"{g} {at(x1, y1)} I{num(-r_mm)} J0")             # lead-in
    cx, cy = xy(a_in)
    lines.append(f"{g} {at(cx, cy)} I{num(-cx)} J{num(-cy)}")          # the 360° data arc
    data_line = len(lines)
    if overshoot_deg > 0.0:
        lines.append(f"{g} {at(x2, y2)} I{num(-cx)} J{num(-cy)}")      # lead-out
    lines += ["G1 X0 Y0", "M30"]
    return "\n".join(lines) + "\n", data_line


@dataclass
class BallbarRun:
    """One direction of the test: the measured path and its figures.

    Attributes
    ----------
    ccw : bool
        Direction.
    program : str
        The part program text.
    t_s, x_m, y_m : ndarray
        Time and measured position over the data arc, about the nominal centre, s and m.
    result : BallbarResult
        The ISO 230-4 figures.
    """

    ccw: bool
    program: str
    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    result: BallbarResult


@dataclass
class BallbarOutcome:
    """Everything ``cosim ballbar`` measured.

    Attributes
    ----------
    spec : BallbarSpec
        What ran.
    runs : list of BallbarRun
        One per direction, in order.
    theory : dict
        First-order predictions of the same loops (radius loss, ellipse).
    hysteresis_m : float or None
        Circular hysteresis H between the two directions (``both`` only), m.
    realtime_factor : float
        Simulated over wall time of the runs.
    files : dict of str to Path
        What was written.
    """

    spec: BallbarSpec
    runs: list[BallbarRun] = field(default_factory=list)
    theory: dict[str, Any] = field(default_factory=dict)
    hysteresis_m: float | None = None
    realtime_factor: float = math.nan
    files: dict[str, Path] = field(default_factory=dict)

    def summary(self) -> dict[str, Any]:
        """The figures as ``summary.json`` holds them (SI units)."""
        s = self.spec
        runs = {}
        for run in self.runs:
            r = run.result
            runs["ccw" if run.ccw else "cw"] = {
                "circular_deviation_G_m": r.circular_deviation_G_m,
                "radial_deviation_F_m": r.radial_deviation_F_m,
                "radial_deviation_F_max_m": r.radial_deviation_F_max_m,
                "radial_deviation_F_min_m": r.radial_deviation_F_min_m,
                "radius_change_m": r.radius_change_m,
                "centre_offset_m": list(r.centre_offset_m),
                "reversal_spikes_m": {f"{k:g}": v for k, v in r.reversal_spikes_m.items()},
                "ellipse_axes_difference_m": r.ellipse_axes_difference_m,
                "ellipse_orientation_deg": r.ellipse_orientation_deg,
                "samples": int(run.x_m.size),
            }
        return {
            "radius_m": s.radius_m, "feed_m_s": s.feed_m_s, "Kv_1_s": list(s.Kv_1_s),
            "feedforward": s.feedforward, "overshoot_deg": s.overshoot_deg,
            "runs": runs, "hysteresis_m": self.hysteresis_m, "theory": self.theory,
            "realtime_factor": self.realtime_factor,
        }


def theory_of(spec: BallbarSpec, cycle_s: float) -> dict[str, Any]:
    """Predictions of the test's loops, per axis (X, Y) where they differ: the radius loss
    of a first-order P loop (exact, and the textbook ``v²/(2·R·Kv²)``), the same loop with
    the bus delay (:data:`LOOP_DELAY_CYCLES`; without feed-forward), and the ellipse of a
    Kv mismatch for the first run's direction. An ideal velocity loop is assumed."""
    from cosim.analysis.ballbar import (
        ellipse_first_order,
        radius_loss_approx,
        radius_loss_delayed,
        radius_loss_first_order,
    )

    R, v = spec.radius_m, spec.feed_m_s
    ff = spec.feedforward
    kx, ky = spec.Kv_1_s
    ell = ellipse_first_order(R, v, kx, ky, ccw=spec.ccw[0], feedforward=ff)
    out: dict[str, Any] = {
        "radius_loss_first_order_m": [radius_loss_first_order(R, v, k, ff) for k in (kx, ky)],
        "radius_loss_textbook_m": [radius_loss_approx(R, v, k, ff) for k in (kx, ky)],
        "loop_delay_s": LOOP_DELAY_CYCLES * cycle_s,
        "radius_loss_delayed_m": ([radius_loss_delayed(R, v, k, LOOP_DELAY_CYCLES * cycle_s)
                                   for k in (kx, ky)] if ff == 0.0 else None),
        "ellipse_axes_difference_m": ell.axes_difference_m,
        "ellipse_orientation_deg": ell.orientation_deg,
    }
    return out


def run_ballbar(scenario: Scenario, out_dir: Path, spec: BallbarSpec, *,
                progress: bool = True) -> BallbarOutcome:
    """Run the circular test of ``spec`` on the machine and analyse it.

    Parameters
    ----------
    scenario : Scenario
        A machine with two servo axes (``x`` and ``y``).
    out_dir : Path
        Where the results go (created).
    spec : BallbarSpec
        Radius, feed, directions, gains.
    progress : bool
        Show a progress bar.

    Returns
    -------
    BallbarOutcome

    Raises
    ------
    ScenarioError
        If the machine or the spec cannot run the test.
    CommissioningError
        If a drive faults or refuses a target (the axes are stopped first; the recording so
        far is kept).
    """
    from cosim.analysis.ballbar import analyse_ballbar, circular_hysteresis
    from cosim.cnc.interpolation import PathInterpolator
    from cosim.cnc.part_program import parse_program
    from cosim.cnc.path_follower import PathFollower
    from cosim.commissioning.session import CommissioningSession
    from drivers.cia402 import OperationMode

    spec.check()
    ix, iy = xy_axes(scenario)
    mv = scenario.experiments.move
    cycle_ns = scenario.timing.bus_cycle_us * 1000
    cycle_s = cycle_ns * 1e-9
    out_dir.mkdir(parents=True, exist_ok=True)
    outcome = BallbarOutcome(spec)
    machine = scenario.machine.name
    programs = [circle_program(spec.radius_m, spec.feed_m_s, ccw, spec.overshoot_deg)
                for ccw in spec.ccw]
    paths = [PathInterpolator(parse_program(text, rapid_feed_m_s=mv.v_max_m_s), cycle_s,
                              mv.v_max_m_s, mv.a_max_m_s2, mv.j_max_m_s3, start_m=(0.0, 0.0))
             for text, _ in programs]
    settle_s = max(mv.dwell_s, 5.0 / min(spec.Kv_1_s))
    total_s = sum(p.duration_s + settle_s for p in paths) + 1.0
    entity = f"/{machine}/{scenario.axes[ix].name}"
    session = CommissioningSession(scenario, out_dir, entity=entity, blueprint_images=[],
                                   total_sim_s=total_s, progress=progress,
                                   extra_tabs=_path_views(machine, spec) if
                                   scenario.output.rerun else ())
    with session:
        session.configure(OperationMode.CSV)
        session.enable()
        sig = session.signals
        names = [f"/{machine}/{scenario.axes[i].name}/position" for i in (ix, iy)]
        if session.entity != f"/{machine}/{scenario.axes[ix].name}":
            names[0] = f"{session.entity}/position"
        for (text, data_line), path, ccw in zip(programs, paths, spec.ccw, strict=True):
            a_x = session.cnc.axes[ix].actual
            a_y = session.cnc.axes[iy].actual
            centre = (a_x.feedback_position_m, a_y.feedback_position_m)
            if not all(math.isfinite(c) for c in centre):
                raise CommissioningError(f"no position from the drives of {names}")
            t0_ns = session.master.clock.time_ns
            follower = PathFollower(path, t0_ns, session.cnc, (ix, iy), spec.Kv_1_s,
                                    spec.feedforward, lead_s=LOOP_DELAY_CYCLES * cycle_s,
                                    feedback=mv.position_feedback, offset_m=centre)
            n0 = sig.count
            n_cycles = math.ceil((path.duration_s + settle_s) / cycle_s)
            session.event(f"circular test {'CCW' if ccw else 'CW'}: R = {spec.radius_m} m, "
                          f"F = {spec.feed_m_s} m/s about {centre}")
            session.run(n_cycles, follower)
            name = "ccw" if ccw else "cw"
            nc = out_dir / f"ballbar_{name}.nc"
            nc.write_text(text, encoding="utf-8")
            outcome.files[f"program_{name}"] = nc
            plan = next(p for p in path.plans if p.segment.line_no == data_line)
            t = sig.t_ns[n0:] * 1e-9
            # the positions each cycle received were latched one bus cycle earlier (SYNC)
            t_meas = t - cycle_s
            t_a = t0_ns * 1e-9 + plan.t_start_s
            keep = (t_meas >= t_a) & (t_meas < t_a + plan.duration_s)
            x = sig.values(names[0])[n0:][keep] - centre[0]
            y = sig.values(names[1])[n0:][keep] - centre[1]
            result = analyse_ballbar(x, y, spec.radius_m, ccw=ccw, feed_m_s=spec.feed_m_s)
            outcome.runs.append(BallbarRun(ccw, text, t_meas[keep], x, y, result))
            if session.recorder is not None:
                _record_path(session.recorder, f"/{machine}/ballbar/{name}", outcome.runs[-1],
                             centre)
        outcome.realtime_factor = session.timing.realtime_factor
    if len(outcome.runs) == 2:
        outcome.hysteresis_m = circular_hysteresis(outcome.runs[0].result,
                                                   outcome.runs[1].result)
    outcome.theory = theory_of(spec, cycle_s)
    _write_outputs(outcome, out_dir, machine)
    return outcome


#: Magnification of the radial error in the recording's 3D path (as on the polar plot).
PATH_MAGNIFICATION = 200.0


def _path_views(machine: str, spec: BallbarSpec) -> list[Any]:
    """The recording's tab of the circular test: the nominal circle and the measured path
    of each direction, seen from above with a fixed camera (the circle is about where the
    axes stand at the start, near the machine's origin)."""
    import rerun.blueprint as rrb

    r = spec.radius_m
    return [rrb.Spatial3DView(
        origin=f"/{machine}/ballbar", name="circular test (error × 200)",
        contents=[f"/{machine}/ballbar/**"],
        eye_controls=rrb.EyeControls3D(position=(0.0, -0.5 * r, 5.0 * r),
                                       look_target=(0.0, 0.0, 0.0), eye_up=(0.0, 1.0, 0.0)),
    )]


def _record_path(recorder: Any, entity: str, run: BallbarRun,
                 centre: tuple[float, float]) -> None:
    """The measured path in 3D, in machine coordinates (m): the nominal circle, and the
    measured points at ``R + PATH_MAGNIFICATION·(r − R)`` about the nominal centre,
    coloured by their radial error (blue inside, red outside, ±F)."""
    r_nom = run.result.radius_m
    th = np.arctan2(run.y_m, run.x_m)
    err = np.hypot(run.x_m, run.y_m) - r_nom
    rho = r_nom + PATH_MAGNIFICATION * err
    z = np.zeros_like(th)
    pts = np.column_stack([centre[0] + rho * np.cos(th), centre[1] + rho * np.sin(th), z])
    span = max(float(np.max(np.abs(err))), 1e-12)
    u = np.clip(0.5 + 0.5 * err / span, 0.0, 1.0)  # 0 inside .. 1 outside
    colors = np.column_stack([255 * u, 80 + 0 * u, 255 * (1.0 - u)]).astype(np.uint8)
    recorder.path_3d(f"{entity}/measured", pts, colors=colors, strip=False, radius_m=2e-4)
    ang = np.linspace(0.0, 2.0 * math.pi, 361)
    circle = np.column_stack([centre[0] + r_nom * np.cos(ang), centre[1] + r_nom * np.sin(ang),
                              np.zeros_like(ang)])
    recorder.path_3d(f"{entity}/nominal", circle, colors=np.full((361, 3), 160, np.uint8))


def _write_outputs(outcome: BallbarOutcome, out_dir: Path, machine: str) -> None:
    """The polar plots and ``report.md`` (``summary.json`` is the run folder's)."""
    from cosim.analysis.ballbar import ballbar_polar_plot
    from cosim.json_out import atomic_write_text

    for run in outcome.runs:
        name = "ccw" if run.ccw else "cw"
        fig = ballbar_polar_plot(run.result)
        png = out_dir / f"ballbar_{name}.png"
        fig.savefig(png, dpi=110)
        outcome.files[f"plot_{name}"] = png
    atomic_write_text(out_dir / "report.md", report_text(outcome, machine))


def _um(x: float | None) -> str:
    return "–" if x is None or not math.isfinite(x) else f"{x * 1e6:.2f}"


def report_text(outcome: BallbarOutcome, machine: str) -> str:
    """``report.md``: the figures per direction against the first-order theory."""
    s = outcome.spec
    th = outcome.theory
    lines = [
        f"# Circular test (ISO 230-4) on {machine}", "",
        (f"R = {s.radius_m * 1e3:g} mm, F = {s.feed_m_s * 60e3:g} mm/min, "
         f"Kv = {s.Kv_1_s[0]:g} / {s.Kv_1_s[1]:g} 1/s (X / Y), velocity feed-forward "
         f"{s.feedforward:g}; measured with the drives' position feedback over the 360° "
         f"data arc, after {s.overshoot_deg:g}° of lead-in."), "",
        "| figure | " + " | ".join("CCW" if r.ccw else "CW" for r in outcome.runs) + " |",
        "|---|" + "---|" * len(outcome.runs),
    ]
    rows = [
        ("circular deviation G [µm]", lambda r: _um(r.circular_deviation_G_m)),
        ("radial deviation F [µm]", lambda r: _um(r.radial_deviation_F_m)),
        ("radius change ΔR [µm]", lambda r: _um(r.radius_change_m)),
        ("centre offset X, Y [µm]", lambda r: f"{_um(r.centre_offset_m[0])}, "
                                             f"{_um(r.centre_offset_m[1])}"),
        ("ellipse: axes difference [µm]", lambda r: _um(r.ellipse_axes_difference_m)),
        ("ellipse: orientation [°]", lambda r: f"{r.ellipse_orientation_deg:.1f}"),
    ]
    for label, fn in rows:
        lines.append(f"| {label} | " + " | ".join(fn(r.result) for r in outcome.runs) + " |")
    for k in (0.0, 90.0, 180.0, 270.0):
        lines.append(f"| reversal spike at {k:g}° [µm] | " + " | ".join(
            _um(r.result.reversal_spikes_m.get(k)) for r in outcome.runs) + " |")
    if outcome.hysteresis_m is not None:
        lines += ["", f"Circular hysteresis H: {_um(outcome.hysteresis_m)} µm."]
    measured = ", ".join(f"{'CCW' if r.ccw else 'CW'} {_um(-r.result.radius_change_m)} µm"
                         for r in outcome.runs)
    book = th["radius_loss_textbook_m"]
    lines += [
        "", "## Against the theory of the same loops (ideal velocity loop)", "",
        (f"- Radius loss measured: {measured}. Textbook (1 − ff²)·v²/(2·R·Kv²): X "
         f"{_um(book[0])} µm, Y {_um(book[1])} µm."),
    ]
    if th["radius_loss_delayed_m"] is not None:
        d = th["radius_loss_delayed_m"]
        lines.append(
            f"- With the loop's bus delay of {th['loop_delay_s'] * 1e3:g} ms (the position "
            f"latched at the last SYNC, the command held over the cycle): X {_um(d[0])} µm, "
            f"Y {_um(d[1])} µm.")
    lines += [
        (f"- Ellipse of the Kv mismatch predicted: axes difference "
         f"{_um(th['ellipse_axes_difference_m'])} µm at {th['ellipse_orientation_deg']:.1f}° "
         f"(first run's direction)."),
        "", f"Real-time factor of the runs: {outcome.realtime_factor:.1f}.", "",
    ]
    lines += [f"![{k}]({v.name})" for k, v in outcome.files.items() if k.startswith("plot_")]
    return "\n".join(lines) + "\n"


def _kv_pair(text: str | None, default: float) -> tuple[float, float]:
    """``--kv 30`` or ``--kv 30,33`` (X, Y), 1/s."""
    if text is None:
        return default, default
    parts = [p.strip() for p in text.split(",")]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ScenarioError(f"--kv {text!r}: give one gain or X,Y gains in 1/s") from None
    if len(values) == 1:
        return values[0], values[0]
    if len(values) == 2:
        return values[0], values[1]
    raise ScenarioError(f"--kv {text!r}: give one gain or X,Y gains in 1/s")


def register(subparsers: Any, load_machine: Any) -> argparse.ArgumentParser:
    """Add ``ballbar`` to the ``cosim`` subcommands; ``load_machine`` is the machine-file
    loader the command uses (:func:`cosim.machines.load_machine`)."""
    from cosim.exit_codes import EXIT_CODES_HELP

    p: argparse.ArgumentParser = subparsers.add_parser(
        "ballbar", help="ISO 230-4 circular test of two axes through the whole stack",
        description="Run the circular test (ballbar) of the machine's X and Y axes: a part "
        "program interpolated by the CNC, CiA 402 drives over the bus, the plant FMUs and the "
        "linear scales. Writes the polar plot, G, F, the reversal spikes, the best-fit centre "
        "and the Kv-mismatch ellipse against the first-order theory (summary.json, report.md).",
        epilog=EXIT_CODES_HELP,
    )
    p.add_argument("scenario", help="machine file with x and y axes (xy_table) or its path")
    p.add_argument("--radius", type=float, required=True, metavar="MM",
                   help="nominal radius, mm")
    p.add_argument("--feed", type=float, required=True, metavar="MM_PER_MIN",
                   help="feed along the circle, mm/min")
    p.add_argument("--direction", choices=list(DIRECTIONS), default="both",
                   help="counter-clockwise, clockwise or both (default both)")
    p.add_argument("--kv", metavar="KV[,KV_Y]",
                   help="position gain of X (and Y), 1/s (default: experiments.move.Kv_1_s)")
    p.add_argument("--feedforward", type=float, metavar="FRACTION",
                   help="velocity feed-forward 0..1 (default: experiments.move.feedforward)")
    p.add_argument("--out", help="output folder (default results/<machine>-ballbar)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a machine-file value (repeatable)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_ballbar, load_machine=load_machine)
    return p


def _cmd_ballbar(args: argparse.Namespace) -> int:
    from cosim.exit_codes import EXIT_OK
    from cosim.run_folder import RunFolder

    scenario = args.load_machine(args.scenario, args.set)
    mv = scenario.experiments.move
    spec = BallbarSpec(
        radius_m=args.radius * 1e-3, feed_m_s=args.feed / 60e3, ccw=DIRECTIONS[args.direction],
        Kv_1_s=_kv_pair(args.kv, mv.Kv_1_s),
        feedforward=mv.feedforward if args.feedforward is None else args.feedforward,
    )
    spec.check()
    xy_axes(scenario)
    out = Path(args.out) if args.out else Path("results") / f"{scenario.machine.name}-ballbar"
    trace = scenario.output.trace if scenario.output.bus_log else None
    with RunFolder(out, "ballbar", machine=scenario.machine.name, trace=trace,
                   argv=getattr(args, "argv", None)) as folder:
        outcome = run_ballbar(scenario, out, spec, progress=not args.no_progress)
        folder.write_summary({"machine": scenario.machine.name, "ballbar": outcome.summary(),
                              "files": {k: v.name for k, v in outcome.files.items()}},
                             "complete")
    print((out / "report.md").read_text(encoding="utf-8"))
    return EXIT_OK
