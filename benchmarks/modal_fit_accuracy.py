"""Accuracy of the tool-tip modal fit over randomised rack-and-pinion plants, and sdypy-EMA's.

Each plant is the project's linear rack-and-pinion model
(:mod:`cosim.analysis.rackpinion_model`) with randomised structure and gains: the ram
(mass, stiffness, damping), the tool-tip-only mode near 32 Hz, the mesh stiffnesses, the
velocity PI (Kp, Ti), the position gain Kv and the torque-equalisation PI. Plants whose
structural mode has a closed-loop damping ratio outside 1–8 % are drawn again. For each
plant:

* the **truth** is the closed-loop eigenvalue of the structural mode
  (:func:`structural_mode`: the in-band pole pair of :func:`closed_loop_ss` with the highest
  tool-tip compliance peak, the decoupled tool-tip-only mode aside);
* the **FRF** is the tool-tip accelerance of the same loop by the paper's two LFTs
  (:func:`closed_loop_frf` with continuous controllers, so that it is exactly the state
  space's), on the commissioning's grid (25–100 Hz, 0.1 Hz) and band (25–100 Hz), fitted
  as the commissioning calls it, ``fit_modes(frf, (25, 100), 2, frf_kind="accelerance")``,
  once with ``order="stabilised"`` (the default: further poles as the FRF supports them)
  and once with ``order="minimal"`` (the two modes and the residual terms);
* **sdypy-EMA** (optional) gets the same accelerance: ``EMA.Model(frf, freq, 25, 100,
  pol_order_high=60, frf_form="accelerance")``, ``get_poles(method="lscf")`` and
  ``select_closest_poles`` (its non-interactive selection from the stabilisation chart)
  with the approximate natural frequencies of the two structural modes (the true ones
  rounded to 0.5 Hz) and a 4 Hz search window (its default of 50 Hz spans both modes and
  lets them pick the same pole).

The table gives, per plant, the true and fitted f and ζ, the errors (Δf in %, Δζ in
percentage points), the model order the fit chose, and the distance of the nearest servo
mode from the structural one; then max and median of |Δf| and |Δζ| for each fit.
``benchmarks/modal_fit_noise.py`` runs the same plants and fits on simulated noisy H1
measurements.

    .venv/bin/python benchmarks/modal_fit_accuracy.py [--plants 50] [--seed 7]
        [--no-ema] [--ema-order 60] [--reference-fit FILE]

sdypy-EMA is not a dependency of the project: install it with ``pip install sdypy-EMA``
(or ``pip install -e '.[ema]'``); without it the sdypy-EMA columns are skipped.
``--reference-fit FILE`` adds the columns of another ``fit_modes`` (a Python file defining
it with the same signature, e.g. an earlier version of ``cosim/analysis/modal_fit.py``
written out with ``git show <commit>:cosim/analysis/modal_fit.py > FILE``).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import inspect
import io
import sys
import warnings
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.analysis import rackpinion_model as rm
from cosim.analysis.frf import Frf
from cosim.analysis.modal import fit_modes
from cosim.analysis.modes import Mode
from cosim.errors import AnalysisError
from drivers.preload import PreloadGains

#: Fit band of the commissioning's shaker test, Hz.
BAND_HZ: tuple[float, float] = (25.0, 100.0)
#: Closed-loop damping ratios of the structural mode that the study keeps.
ZETA_RANGE: tuple[float, float] = (0.01, 0.08)
#: Accuracy targets: |Δf| in %, |Δζ| in percentage points.
TARGET_DF_PERCENT = 0.1
TARGET_DZETA_PP = 0.1


@dataclass(frozen=True)
class AccuracyCase:
    """One randomised plant of the study.

    Attributes
    ----------
    plant : RackPinionParameters
        The plant (ram and tool-tip-only mode randomised).
    controller : ControllerSettings
        Gains (continuous controllers: ``sampled=False``).
    truth : Mode
        Closed-loop eigenvalue of the structural mode.
    tool_only : Mode
        The tool-tip-only mode (decoupled from the loop: its plant values).
    servo_gap : float
        Relative frequency distance of the nearest other closed-loop pole pair (a servo
        mode) from the structural mode, ``|f_servo/f_true − 1|``.
    """

    plant: rm.RackPinionParameters
    controller: rm.ControllerSettings
    truth: Mode
    tool_only: Mode
    servo_gap: float


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(np.exp(rng.uniform(np.log(lo), np.log(hi))))


def random_plant(
    rng: np.random.Generator,
) -> tuple[rm.RackPinionParameters, rm.ControllerSettings]:
    """One plant and controller drawn from the study's ranges.

    Ram 300–700 kg at 31–42 Hz on a fixed base, ζ 1–8 %; tool-tip-only mode 28–33 Hz,
    700–1500 kg, ζ 1–5 %; mesh stiffnesses ±30 %; Kp 0.3–6 N m s/rad and Ti 4–50 ms (log
    uniform), Kv 0.5–2 (m/min)/mm, equalisation PI Kp 0.05–0.3, Ti 20–100 ms.
    """
    m = rng.uniform(300.0, 700.0)
    f = rng.uniform(31.0, 42.0)
    ram = rm.ModeRow(m, m * (2 * np.pi * f) ** 2, rng.uniform(0.01, 0.08), 1.0, 1.0)
    m2 = rng.uniform(700.0, 1500.0)
    f2 = rng.uniform(28.0, 33.0)
    tool = rm.ModeRow(m2, m2 * (2 * np.pi * f2) ** 2, rng.uniform(0.01, 0.05), 1.0, 0.0)
    p = rm.RackPinionParameters(
        k_mesh1=30.0e6 * rng.uniform(0.7, 1.3), k_mesh2=28.5e6 * rng.uniform(0.7, 1.3),
        modes=(ram, tool),
    )
    c = rm.ControllerSettings(
        Kp=_log_uniform(rng, 0.3, 6.0), Ti_s=_log_uniform(rng, 0.004, 0.05),
        Kv=rm.kv_from_m_per_min_per_mm(rng.uniform(0.5, 2.0)),
        preload=PreloadGains(Kp=rng.uniform(0.05, 0.3), Ti_s=rng.uniform(0.02, 0.1)),
        sampled=False,
    )
    return p, c


def structural_mode(
    p: rm.RackPinionParameters, c: rm.ControllerSettings, band_Hz: tuple[float, float] = BAND_HZ
) -> tuple[Mode, Mode, float]:
    """The structural mode's closed-loop eigenvalue, the tool-tip-only mode, the servo gap.

    The structural mode is the pole pair of :func:`closed_loop_ss` with f_n in the band
    whose term of the tool-tip compliance ``x_tool/F_tool`` peaks highest (residue over
    |Re p|), the tool-tip-only mode (``phi_carriage = 0``: not coupled to the loop, its
    pole stays at its plant value) aside.

    Returns
    -------
    (Mode, Mode, float)
        Structural mode, tool-tip-only mode, and ``|f_servo/f − 1|`` of the nearest other
        oscillating closed-loop pole (inf if none).
    """
    sys_cl = rm.closed_loop_ss(p, c)
    A = np.asarray(sys_cl.A)
    b = np.asarray(sys_cl.B)[:, list(sys_cl.input_labels).index("F_tool")]
    cx = np.asarray(sys_cl.C)[list(sys_cl.output_labels).index("x_tool")]
    lam, V = np.linalg.eig(A)
    residue = (cx @ V) * np.linalg.solve(V, b)
    row = p.modes[1]
    wn2 = np.sqrt(row.k / row.m)
    tool_only = Mode(float(wn2), float(row.zeta))
    is_tool = np.abs(lam - tool_only.root) < 1e-6 * wn2
    f = np.abs(lam) / (2 * np.pi)
    osc = (lam.imag > 1e-9 * np.abs(lam)) & ~is_tool
    cand = np.flatnonzero(osc & (f >= band_Hz[0]) & (f <= band_Hz[1]))
    k = cand[np.argmax(np.abs(residue[cand]) / np.abs(lam[cand].real))]
    truth = Mode.from_root(complex(lam[k]))
    others = np.flatnonzero(osc)
    others = others[others != k]
    gap = float(np.min(np.abs(f[others] / truth.f_Hz - 1.0))) if others.size else float("inf")
    return truth, tool_only, gap


def accuracy_cases(n: int, seed: int) -> list[AccuracyCase]:
    """``n`` plants from a seeded generator, structural ζ within :data:`ZETA_RANGE`."""
    rng = np.random.default_rng(seed)
    out: list[AccuracyCase] = []
    while len(out) < n:
        p, c = random_plant(rng)
        truth, tool_only, gap = structural_mode(p, c)
        if ZETA_RANGE[0] <= truth.zeta <= ZETA_RANGE[1]:
            out.append(AccuracyCase(p, c, truth, tool_only, gap))
    return out


def tool_tip_accelerance(case: AccuracyCase) -> Frf:
    """Tool-tip accelerance a_tool/F_tool ((m/s²)/N) on the commissioning's grid."""
    return rm.closed_loop_frf(case.plant, case.controller, rm.DEFAULT_GRID_HZ).output("a_tool")


@dataclass(frozen=True)
class FitResult:
    """One fit of one plant: the fitted structural mode and the model order (0: unknown)."""

    mode: Mode | None
    order: int = 0

    def errors(self, truth: Mode) -> tuple[float, float]:
        """(Δf in %, Δζ in percentage points); NaN when the fit failed."""
        if self.mode is None:
            return float("nan"), float("nan")
        return 100.0 * (self.mode.f_Hz / truth.f_Hz - 1.0), 100.0 * (self.mode.zeta - truth.zeta)


FitFn = Callable[..., Any]


def _stabilised(*args: Any, **kwargs: Any) -> Any:
    return fit_modes(*args, order="stabilised", **kwargs)


def _minimal(*args: Any, **kwargs: Any) -> Any:
    return fit_modes(*args, order="minimal", **kwargs)


def fit_ours(frf: Frf, case: AccuracyCase, fit: FitFn = _stabilised) -> FitResult:
    """The fit with the order from the stabilisation diagram (or ``fit``); the fitted mode
    nearest the true frequency."""
    try:
        res = fit(frf, BAND_HZ, 2, frf_kind="accelerance")
    except AnalysisError:  # a failed fit is a result of the study, not an error of the script
        return FitResult(None)
    mode = min(res.modes, key=lambda m: abs(m.f_Hz - case.truth.f_Hz))
    return FitResult(mode, int(getattr(res, "n_poles", 0)))


def _ema_kwargs(EMA: Any) -> dict[str, str]:
    """Argument names of sdypy-EMA's Model (the band limits were renamed in 0.32)."""
    params = inspect.signature(EMA.Model).parameters
    if "freq_lower" in params:
        return {"lo": "freq_lower", "hi": "freq_upper", "form": "frf_form"}
    form = "frf_form" if "frf_form" in params else "frf_type"
    return {"lo": "lower", "hi": "upper", "form": form}


def fit_ema(frf: Frf, case: AccuracyCase, EMA: Any, pol_order_high: int = 60) -> FitResult:
    """sdypy-EMA's LSCF poles, picked by ``select_closest_poles`` from its stability chart."""
    names = _ema_kwargs(EMA)
    approx = [round(2 * case.tool_only.f_Hz) / 2, round(2 * case.truth.f_Hz) / 2]
    try:
        with warnings.catch_warnings(), contextlib.redirect_stderr(io.StringIO()):
            warnings.simplefilter("ignore")
            model = EMA.Model(frf=np.asarray(frf.H).reshape(1, -1), freq=frf.f_Hz,
                              pol_order_high=pol_order_high,
                              **{names["lo"]: BAND_HZ[0], names["hi"]: BAND_HZ[1],
                                 names["form"]: "accelerance"})
            model.get_poles(method="lscf", show_progress=False)
            model.select_closest_poles(approx, f_window=4)
        fn = getattr(model, "natural_freq", None)
        xi = getattr(model, "damping_ratio", None)
        if fn is None or xi is None:
            fn, xi = model.nat_freq, model.nat_xi
        f_n, z = float(np.asarray(fn)[1]), float(np.asarray(xi)[1])
    except Exception:  # noqa: BLE001 - sdypy-EMA raises bare Exception; recorded as failed
        return FitResult(None)
    if not (np.isfinite(f_n) and f_n > 0 and np.isfinite(z)):
        return FitResult(None)
    return FitResult(Mode(2 * np.pi * f_n, z), 2 * pol_order_high)


def load_reference_fit(path: Path) -> FitFn:
    """``fit_modes`` of a Python file (e.g. an earlier version of the modal fit)."""
    spec = importlib.util.spec_from_file_location("reference_modal_fit", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module.fit_modes  # type: ignore[no-any-return]


def _summary(name: str, errs: np.ndarray) -> str:
    a = np.abs(errs)
    ok = np.isfinite(a).all(axis=1)
    n_ok = int(np.sum(ok & (a[:, 0] <= TARGET_DF_PERCENT) & (a[:, 1] <= TARGET_DZETA_PP)))
    if not ok.any():
        return f"{name:<12} no successful fit"
    mx, md = np.max(a[ok], axis=0), np.median(a[ok], axis=0)
    return (f"{name:<12} max |Δf| {mx[0]:.4f} %  median |Δf| {md[0]:.4f} %  "
            f"max |Δζ| {mx[1]:.4f} pp  median |Δζ| {md[1]:.4f} pp  "
            f"within target {n_ok}/{len(a)}" + ("" if ok.all() else f"  failed {int(np.sum(~ok))}"))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--plants", type=int, default=50, help="number of plants (default 50)")
    ap.add_argument("--seed", type=int, default=7, help="seed of the plant generator")
    ap.add_argument("--no-ema", action="store_true", help="skip sdypy-EMA")
    ap.add_argument("--ema-order", type=int, default=60,
                    help="sdypy-EMA's pol_order_high (default 60, as in its documentation)")
    ap.add_argument("--reference-fit", type=Path, default=None,
                    help="a Python file with another fit_modes to compare")
    args = ap.parse_args(argv)

    EMA: Any = None
    if not args.no_ema:
        try:
            EMA = importlib.import_module("sdypy.EMA")
        except ImportError:
            print("sdypy-EMA is not installed (pip install sdypy-EMA): its columns are "
                  "skipped")
    # the second column: another fit_modes, by default the minimal order
    ref = load_reference_fit(args.reference_fit) if args.reference_fit else _minimal

    cases = accuracy_cases(args.plants, args.seed)
    head = (f"{'#':>3} {'f true':>8} {'f fit':>8} {'Δf %':>8} {'ζ true%':>8} {'ζ fit%':>7} "
            f"{'Δζ pp':>7} {'order':>5} {'servo':>6}")
    if ref is not None:
        head += f" | {'ref Δf%':>8} {'ref Δζpp':>8}"
    if EMA is not None:
        head += f" | {'EMA f':>8} {'EMA ζ%':>7} {'Δf %':>8} {'Δζ pp':>7}"
    print(f"{len(cases)} plants, seed {args.seed}; truth: closed-loop eigenvalue; "
          f"'servo': distance of the nearest servo mode, %"
          + (f"; sdypy-EMA pol_order_high {args.ema_order}" if EMA is not None else ""))
    print(head)
    ref_name = "reference" if args.reference_fit else "minimal order"
    rows: dict[str, list[tuple[float, float]]] = {"stabilised order": [], ref_name: [],
                                                  "sdypy-EMA": []}
    for i, case in enumerate(cases):
        frf = tool_tip_accelerance(case)
        ours = fit_ours(frf, case)
        e = ours.errors(case.truth)
        rows["stabilised order"].append(e)
        t = case.truth
        fit_f = ours.mode.f_Hz if ours.mode else float("nan")
        fit_z = 100 * ours.mode.zeta if ours.mode else float("nan")
        line = (f"{i:>3} {t.f_Hz:8.3f} {fit_f:8.3f} {e[0]:+8.4f} {100 * t.zeta:8.3f} "
                f"{fit_z:7.3f} {e[1]:+7.4f} {ours.order:>5} {100 * case.servo_gap:6.1f}")
        if ref is not None:
            er = fit_ours(frf, case, ref).errors(t)
            rows[ref_name].append(er)
            line += f" | {er[0]:+8.4f} {er[1]:+8.4f}"
        if EMA is not None:
            ema = fit_ema(frf, case, EMA, args.ema_order)
            ee = ema.errors(t)
            rows["sdypy-EMA"].append(ee)
            ef = ema.mode.f_Hz if ema.mode else float("nan")
            ez = 100 * ema.mode.zeta if ema.mode else float("nan")
            line += f" | {ef:8.3f} {ez:7.3f} {ee[0]:+8.4f} {ee[1]:+7.4f}"
        print(line, flush=True)
    print(f"target: |Δf| <= {TARGET_DF_PERCENT} %, |Δζ| <= {TARGET_DZETA_PP} pp")
    for name, errs in rows.items():
        if errs:
            print(_summary(name, np.array(errs, dtype=float)))
    ours_a = np.abs(np.array(rows["stabilised order"], dtype=float))
    if rows["sdypy-EMA"]:
        ema_a = np.abs(np.array(rows["sdypy-EMA"], dtype=float))
        for j, (q, unit) in enumerate((("f", "%"), ("ζ", "pp"))):
            mo, me = np.nanmax(ours_a[:, j]), np.nanmax(ema_a[:, j])
            do, de = np.nanmedian(ours_a[:, j]), np.nanmedian(ema_a[:, j])
            closer = "ours" if mo <= me else "sdypy-EMA"
            print(f"|Δ{q}|: {closer} is closer in the worst case (max {mo:.4f} vs {me:.4f} "
                  f"{unit}); median {do:.4f} vs {de:.4f} {unit}")
    return 0 if np.all(np.isfinite(ours_a)) else 1


if __name__ == "__main__":
    raise SystemExit(main())
