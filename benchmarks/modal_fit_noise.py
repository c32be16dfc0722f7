"""Accuracy of the tool-tip modal fit on noisy FRFs of the randomised rack-and-pinion plants.

The plants, the truth (the structural mode's closed-loop eigenvalue) and the fits are those
of ``benchmarks/modal_fit_accuracy.py``; each plant's tool-tip accelerance is turned into a
simulated H1 measurement (:func:`noisy_h1`) at a few noise levels before it is fitted with
``fit_modes(frf, (25, 100), 2, frf_kind="accelerance", order=...)`` (the commissioning's
call, coherence weights) for ``order="minimal"`` and ``order="stabilised"``, and with
sdypy-EMA's LSCF if it is installed (as in ``modal_fit_accuracy.py``).

**Noise model** (:func:`noisy_h1`): the H1 estimate from ``n_avg`` averages (2, as the
short shaker test) of a flat-spectrum excitation ``X = 1``; each average's response is
``Y_i = H·(1 + d_i) + n_i`` with ``d_i`` a disturbance entering with the force (relative
complex Gaussian noise, the measured shaker FRF's kind: about constant relative error) and
``n_i`` a sensor noise floor of constant level (its relative error grows where |H| dips,
at the antiresonances). Both have the standard deviation ``sigma·√n_avg`` per average,
relative to |H| and to the band's median |H| respectively, so that the average's relative
error is about ``sigma`` where |H| is at its median and several times ``sigma`` at the
antiresonances. The coherence is the estimate from the same averages,
``γ² = |ΣY_i|²/(n_avg·Σ|Y_i|²)``: with two averages it is itself very noisy (and biased
upwards), as in the measurement.

**Spurious modes**: a fit counts as spurious when its two reported modes are not one near
the structural mode and one near the tool-tip-only mode (each within 2 % in f), e.g. a mode
split in two or a noise pole reported as a mode; *failed* counts fits that raise.

    .venv/bin/python benchmarks/modal_fit_noise.py [--plants 50] [--seed 7]
        [--levels 0.01,0.05,0.2] [--n-avg 2] [--noise-seeds 1,2,3] [--no-ema]

Prints, per level and method, max and median |Δf| (%) and |Δζ| (percentage points) over
the plants whose fit is not spurious, the counts of spurious and failed fits, and the mean
time per fit. OpenBLAS runs single-threaded here unless ``OPENBLAS_NUM_THREADS`` is set:
the fits' small least-squares problems run an order of magnitude slower with several BLAS
threads on a busy machine.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # (after the BLAS setting: it must precede numpy's import)
import importlib
import importlib.util
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.analysis.frf import Frf
from cosim.analysis.modal import fit_modes
from cosim.analysis.modes import Mode
from cosim.errors import AnalysisError

#: Default noise levels (relative error of the H1 estimate where |H| is at its median).
LEVELS: tuple[float, ...] = (0.01, 0.05, 0.2)
#: A reported mode belongs to a true one within this relative frequency distance.
MATCH_F = 0.02


def _accuracy_module() -> ModuleType:
    path = Path(__file__).resolve().parent / "modal_fit_accuracy.py"
    spec = importlib.util.spec_from_file_location("modal_fit_accuracy", path)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot load {path}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


ACC = _accuracy_module()


def noisy_h1(frf: Frf, sigma: float, n_avg: int, rng: np.random.Generator) -> Frf:
    """A simulated H1 measurement of the model FRF ``frf``, with its coherence.

    Parameters
    ----------
    frf : Frf
        Noise-free single-output FRF (any unit).
    sigma : float
        Relative error of the averaged estimate where |H| is at its band median (1):
        input-referred relative noise and an output noise floor of ``sigma·median|H|``,
        each with standard deviation ``sigma·√n_avg`` per average.
    n_avg : int
        Number of averages (>= 1).
    rng : numpy.random.Generator
        Source of the noise.

    Returns
    -------
    Frf
        H1 = ΣY_i/n_avg and the estimated coherence ``|ΣY_i|²/(n_avg·Σ|Y_i|²)``.
    """
    H = np.asarray(frf.H, dtype=complex).reshape(-1)
    n = H.size
    s_i = sigma * np.sqrt(n_avg)

    def cn() -> np.ndarray:
        return (rng.standard_normal((n_avg, n)) + 1j * rng.standard_normal((n_avg, n))) / np.sqrt(2)

    Y = H * (1.0 + s_i * cn()) + s_i * float(np.median(np.abs(H))) * cn()
    H1 = Y.mean(axis=0)
    coh = np.abs(Y.sum(axis=0)) ** 2 / (n_avg * np.sum(np.abs(Y) ** 2, axis=0))
    return Frf(frf.f_Hz, H1, np.clip(coh, 0.0, 1.0))


def classify(modes: list[Mode], truth: Mode, tool_only: Mode) -> tuple[Mode | None, bool]:
    """The reported mode of the structural mode, and whether the fit is spurious.

    Spurious: the two reported modes are not one within :data:`MATCH_F` of each true mode
    (structural and tool-tip-only)."""
    near_truth = [m for m in modes if abs(m.f_Hz / truth.f_Hz - 1.0) <= MATCH_F]
    near_tool = [m for m in modes if abs(m.f_Hz / tool_only.f_Hz - 1.0) <= MATCH_F]
    mode = min(modes, key=lambda m: abs(m.f_Hz - truth.f_Hz)) if modes else None
    ok = (len(modes) == 2 and len(near_truth) == 1 and len(near_tool) == 1
          and near_truth[0] is not near_tool[0])
    return mode, not ok


def run(plants: int, seed: int, levels: tuple[float, ...], n_avg: int,
        noise_seeds: tuple[int, ...], ema: Any) -> dict[tuple[float, str], dict[str, Any]]:
    """Fit every plant at every level, for every noise seed, with every method; per
    (level, method) the errors (Δf %, Δζ pp) of the non-spurious fits, the spurious and
    failed counts and the total time (s)."""
    cases = ACC.accuracy_cases(plants, seed)
    methods = ["minimal", "stabilised"] + (["sdypy-EMA"] if ema is not None else [])
    out: dict[tuple[float, str], dict[str, Any]] = {}
    clean = [ACC.tool_tip_accelerance(case) for case in cases]
    for level in levels:
        for m in methods:
            out[(level, m)] = {"err": [], "spurious": 0, "failed": 0, "time_s": 0.0}
        for noise_seed in noise_seeds:
            rng = np.random.default_rng(noise_seed)
            _fit_all(cases, clean, level, n_avg, rng, methods, ema, out)
    return out


def _fit_all(cases: list[Any], clean: list[Frf], level: float, n_avg: int,
             rng: np.random.Generator, methods: list[str], ema: Any,
             out: dict[tuple[float, str], dict[str, Any]]) -> None:
    """One noise draw per plant at ``level``, fitted with every method (into ``out``)."""
    for case, frf0 in zip(cases, clean, strict=True):
        frf = noisy_h1(frf0, level, n_avg, rng) if level > 0 else frf0
        for m in methods:
            rec = out[(level, m)]
            t0 = time.perf_counter()
            if m == "sdypy-EMA":
                res = ACC.fit_ema(frf, case, ema)
                rec["time_s"] += time.perf_counter() - t0
                if res.mode is None:
                    rec["failed"] += 1
                elif abs(res.mode.f_Hz / case.truth.f_Hz - 1.0) > MATCH_F:
                    rec["spurious"] += 1
                else:
                    rec["err"].append(res.errors(case.truth))
                continue
            try:
                fit = fit_modes(frf, ACC.BAND_HZ, 2, frf_kind="accelerance", order=m)  # type: ignore[arg-type]
            except AnalysisError:
                rec["failed"] += 1
                rec["time_s"] += time.perf_counter() - t0
                continue
            rec["time_s"] += time.perf_counter() - t0
            mode, spurious = classify(fit.modes, case.truth, case.tool_only)
            if spurious or mode is None:
                rec["spurious"] += 1
            else:
                rec["err"].append(ACC.FitResult(mode).errors(case.truth))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    ap.add_argument("--plants", type=int, default=50)
    ap.add_argument("--seed", type=int, default=7, help="seed of the plant generator")
    ap.add_argument("--levels", default=",".join(str(x) for x in LEVELS),
                    help="noise levels sigma, comma-separated (0: noise-free)")
    ap.add_argument("--n-avg", type=int, default=2, help="averages of the H1 estimate")
    ap.add_argument("--noise-seeds", default="1",
                    help="seeds of the noise, comma-separated (each gives one draw per plant)")
    ap.add_argument("--no-ema", action="store_true", help="skip sdypy-EMA")
    args = ap.parse_args(argv)
    ema: Any = None
    if not args.no_ema:
        try:
            ema = importlib.import_module("sdypy.EMA")
        except ImportError:
            print("sdypy-EMA is not installed: its rows are skipped")
    levels = tuple(float(x) for x in args.levels.split(","))
    noise_seeds = tuple(int(x) for x in args.noise_seeds.split(","))
    res = run(args.plants, args.seed, levels, args.n_avg, noise_seeds, ema)
    n_fits = args.plants * len(noise_seeds)
    print(f"{args.plants} plants (seed {args.seed}) x noise seeds {args.noise_seeds} = {n_fits} "
          f"fits per level and method, H1 with {args.n_avg} averages; errors against the "
          f"closed-loop eigenvalue, over the non-spurious fits")
    print(f"{'sigma':>6} {'method':<11} {'max|Δf|%':>9} {'med|Δf|%':>9} {'max|Δζ|pp':>10} "
          f"{'med|Δζ|pp':>10} {'spurious':>8} {'failed':>6} {'s/fit':>6}")
    for (level, m), rec in res.items():
        e = np.abs(np.array(rec["err"], dtype=float)).reshape(-1, 2)
        if e.size:
            mx, md = e.max(axis=0), np.median(e, axis=0)
        else:
            mx = md = np.array([np.nan, np.nan])
        print(f"{level:6.3f} {m:<11} {mx[0]:9.4f} {md[0]:9.4f} {mx[1]:10.4f} {md[1]:10.4f} "
              f"{rec['spurious']:8d} {rec['failed']:6d} {rec['time_s'] / n_fits:6.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
