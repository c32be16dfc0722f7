"""Stabilisation chart of a modal fit (PNG) with matplotlib's Agg canvas.

:func:`stabilisation_figure` draws a
:class:`~cosim.analysis.stabilisation.StabilisationDiagram`: model order (number of poles)
over frequency, one marker per in-band pole, its kind saying whether the pole is stable
against the previous order in f and ζ (filled circle), in f only (open diamond) or not
(small cross); the FRF's magnitude behind it on a secondary axis, and the chosen order
and modes of a :class:`~cosim.analysis.modal_fit.ModalFit` when given. As in
:mod:`cosim.plots`, figures are built on :class:`matplotlib.figure.Figure` with an explicit
Agg canvas (no pyplot state); :func:`stabilisation_plot` writes the PNG.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cosim.analysis.frf import Frf
from cosim.analysis.modal_fit import ModalFit
from cosim.analysis.stabilisation import StabilisationDiagram
from cosim.errors import AnalysisError

__all__ = ["STABILITY_MARKERS", "stabilisation_figure", "stabilisation_plot"]

#: Legend label -> (marker, face colour, edge colour) of each kind of pole.
STABILITY_MARKERS: dict[str, tuple[str, str, str]] = {
    "stable in f and ζ": ("o", "tab:green", "tab:green"),
    "stable in f": ("D", "none", "tab:blue"),
    "not stable": ("x", "tab:red", "tab:red"),
}


def stabilisation_figure(
    diagram: StabilisationDiagram,
    frf: Frf | None = None,
    fit: ModalFit | None = None,
    *,
    title: str = "Stabilisation diagram",
    figsize_in: tuple[float, float] = (8.0, 5.0),
) -> Figure:
    """The stabilisation chart of ``diagram``.

    Parameters
    ----------
    diagram : StabilisationDiagram
        Poles per model order (:func:`cosim.analysis.stabilisation.stabilisation_diagram`,
        or ``ModalFit.stabilisation``).
    frf : Frf, optional
        Single-output FRF whose magnitude (dB re 1 SI unit of the FRF) is drawn behind the
        poles on a secondary axis, over the diagram's band.
    fit : ModalFit, optional
        The fit chosen from the diagram: its order as a horizontal line and its modes as
        vertical lines.
    title : str
        Figure title.
    figsize_in : (float, float)
        Figure size, inches.

    Returns
    -------
    matplotlib.figure.Figure
        One axes: x frequency (Hz), y model order; the FRF's magnitude, if given, on a
        twin axis.

    Raises
    ------
    AnalysisError
        If the diagram has no orders, or ``frf`` has several outputs.
    """
    if not diagram.orders:
        raise AnalysisError("the stabilisation diagram has no orders to draw")
    fig = Figure(figsize=figsize_in, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    lo, hi = diagram.band_Hz
    if frf is not None:
        if frf.n_outputs != 1:
            raise AnalysisError(f"the FRF has {frf.n_outputs} outputs; select one")
        sel = (frf.f_Hz >= lo) & (frf.f_Hz <= hi)
        mag = np.abs(np.asarray(frf.H).reshape(frf.f_Hz.size, -1)[sel, 0])
        axm = ax.twinx()
        with np.errstate(divide="ignore"):
            axm.plot(frf.f_Hz[sel], 20.0 * np.log10(mag), color="0.6", lw=1.0,
                     label="|H| (right axis)")
        axm.set_ylabel("|H| [dB re 1 SI unit]")
        ax.set_zorder(axm.get_zorder() + 1)
        ax.patch.set_visible(False)
    groups: dict[str, tuple[list[float], list[int]]] = {k: ([], []) for k in STABILITY_MARKERS}
    for row in diagram.orders:
        for pole in row.poles:
            key = ("stable in f and ζ" if pole.stable
                   else "stable in f" if pole.stable_f else "not stable")
            groups[key][0].append(pole.mode.f_Hz)
            groups[key][1].append(row.n_poles)
    for label, (fs, ns) in groups.items():
        marker, face, edge = STABILITY_MARKERS[label]
        ax.scatter(fs, ns, marker=marker, s=28 if marker != "x" else 18,
                   facecolors=face, edgecolors=edge if marker != "x" else None,
                   label=label, zorder=3)
    if fit is not None:
        if fit.n_poles:
            ax.axhline(fit.n_poles, color="0.3", ls="--", lw=0.8,
                       label=f"chosen order ({fit.n_poles} poles)")
        for i, m in enumerate(fit.modes):
            ax.axvline(m.f_Hz, color="tab:purple", ls=":", lw=1.0,
                       label="fitted modes" if i == 0 else None)
    ax.set_xlim(lo, hi)
    orders = [r.n_poles for r in diagram.orders]
    ax.set_ylim(min(orders) - 1, max(orders) + 1)
    ax.set_xlabel("f [Hz]")
    ax.set_ylabel("model order [poles]")
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small", framealpha=0.9)
    return fig


def stabilisation_plot(
    path_png: str | Path,
    diagram: StabilisationDiagram,
    frf: Frf | None = None,
    fit: ModalFit | None = None,
    *,
    title: str = "Stabilisation diagram",
    dpi: int = 120,
) -> Path:
    """Write :func:`stabilisation_figure` to ``path_png``; returns the path."""
    path = Path(path_png)
    if path.suffix.lower() != ".png":
        raise AnalysisError(f"{path} must be a .png file")
    fig = stabilisation_figure(diagram, frf, fit, title=title)
    fig.savefig(path, dpi=dpi)
    fig.clear()
    return path
