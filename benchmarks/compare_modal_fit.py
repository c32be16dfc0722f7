"""Our modal fit against sdypy-EMA (LSCF poles + LSFD constants) on the rack-and-pinion FRF.

Runs one rack-and-pinion commissioning (shaker at the tool tip, H1 accelerance), fits the
35 Hz and 32 Hz modes with :func:`cosim.analysis.modal.fit_modes` and with sdypy-EMA, and
prints f, ζ and modal mass of both, the reconstruction error of each on the band, and the
poles of the python-control model of the same plant and controller for reference.

    .venv/bin/python benchmarks/compare_modal_fit.py   (needs `pip install sdypy-EMA`)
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
    from sdypy import EMA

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

    model = EMA.Model(frf=A[None, :], freq=f, lower=band[0], upper=band[1],
                      pol_order_high=POL_ORDER, frf_type="accelerance")
    model.get_poles(show_progress=False)
    model.select_closest_poles([32.0, 35.7])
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
