"""Our modal fit against sdypy-EMA (LSCF poles + LSFD constants) on the rack-and-pinion FRF.

Runs one rack-and-pinion commissioning (shaker at the tool tip, H1 accelerance), fits the
35 Hz and 32 Hz modes with :func:`cosim.analysis.modal.fit_modes` and with sdypy-EMA, and
prints f, ζ and modal mass of both, the reconstruction error of each on the band, and the
poles of the python-control model of the same plant and controller for reference.

    .venv/bin/python benchmarks/compare_modal_fit.py [POL_ORDER]

sdypy-EMA is not a dependency of the project: ``pip install sdypy-EMA`` (or
``pip install -e '.[ema]'``); without it only our fit is printed. Its poles are picked with
``select_closest_poles`` in a 4 Hz window (its default of 50 Hz spans both modes and lets
them take the same pole). ``benchmarks/modal_fit_accuracy.py`` compares both fits with the
closed-loop eigenvalues over many plants.
"""

from __future__ import annotations

import sys
import tempfile
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cosim.analysis.modal import fit_modes
from cosim.commissioning.rackpinion import run_rackpinion
from cosim.scenario import load_scenario

POL_ORDER = int(sys.argv[1]) if len(sys.argv) > 1 else 60


def main() -> None:
    try:
        from sdypy import EMA
    except ImportError:
        EMA = None
        print("sdypy-EMA is not installed (pip install sdypy-EMA): only our fit is shown")

    warnings.simplefilter("ignore")
    sc = load_scenario("rackpinion", ["output.rerun=false", "output.bus_log=false",
                                      "output.report=false"])
    res = run_rackpinion(sc, Path(tempfile.mkdtemp(prefix="cmp-")), progress=False)
    frf = res.artifacts["frf"]
    band = (25.0, 100.0)
    sel = (frf.f_Hz >= band[0]) & (frf.f_Hz <= band[1])
    f, A = frf.f_Hz[sel], np.asarray(frf.H).reshape(-1)[sel]

    ours = fit_modes(frf, band, 2, frf_kind="accelerance")
    A_ours = ours(f)
    err_ours = np.max(np.abs(A_ours - A)) / np.max(np.abs(A))

    print(f"ours: model order {ours.n_poles} poles ({len(ours.extra_pairs)} extra pairs), "
          f"RMS relative error {ours.rms_rel_error:.2e}")
    if EMA is None:
        for m in ours.modes:
            print(f"  {m.f_Hz:10.3f} Hz {100 * m.zeta:7.3f} % {m.modal_mass_kg:8.0f} kg")
        print(f"max reconstruction error / peak on 25-100 Hz: ours {err_ours:.2e}")
        return
    model = EMA.Model(frf=A[None, :], freq=f, lower=band[0], upper=band[1],
                      pol_order_high=POL_ORDER, frf_form="accelerance")
    model.get_poles(method="lscf", show_progress=False)
    model.select_closest_poles([32.0, 35.7], f_window=4)
    H_rec, _ = model.get_constants(whose_poles="own", FRF_ind="all")
    err_ema = np.max(np.abs(np.asarray(H_rec).reshape(-1)[: len(A)] - A)) / np.max(np.abs(A))

    print("mode     ours: f [Hz]   ζ [%]   m [kg]  |  sdypy-EMA: f [Hz]   ζ [%]")
    for m, fe, ze in zip(ours.modes, model.nat_freq, model.nat_xi, strict=False):
        print(f"         {m.f_Hz:10.3f} {100 * m.zeta:7.3f} {m.modal_mass_kg:8.0f}  |"
              f"  {fe:14.3f} {100 * ze:7.3f}")
    print(f"max reconstruction error / peak on 25-100 Hz: ours {err_ours:.2e}, "
          f"sdypy-EMA {err_ema:.2e}")


if __name__ == "__main__":
    main()
