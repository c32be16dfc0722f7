"""Report figures (PNG) with matplotlib's Agg canvas: Bode/FRF, time series and bar plots.

Rerun has no log-frequency axis (docs/architecture.md "Observers"), so FRFs are drawn here and the
PNGs go into the report and, as images, into the recording. Figures are built on
:class:`matplotlib.figure.Figure` with an explicit Agg canvas: pyplot and its global
state (and any GUI backend) are never touched, so plotting is safe in worker processes
and threads; each figure is released after saving. (python-control imports pyplot on
its own; this module never creates figures through it.)
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from cosim.analysis.frf import Frf
from cosim.errors import AnalysisError

__all__ = ["bar_plot", "bode_plot", "time_plot"]

#: A model overlay: an :class:`Frf`, or a callable mapping f_Hz to complex H (such as
#: :class:`cosim.analysis.modal.RationalFit` or :class:`~cosim.analysis.modal.ModalFit`).
FrfModel = Frf | Callable[[NDArray[np.float64]], NDArray[np.complex128]]


def _save(fig: Figure, path_png: str | Path, dpi: int) -> Path:
    path = Path(path_png)
    if path.suffix.lower() != ".png":
        raise AnalysisError(f"path_png = {str(path)!r} must end in .png")
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    try:
        fig.savefig(path, dpi=dpi, format="png")
    finally:
        fig.clear()  # release artists; no pyplot registry holds the figure
    return path


def _curves(frf: Frf) -> list[tuple[str, NDArray[np.float64], NDArray[np.complex128],
                                    NDArray[np.float64] | None]]:
    """(label, f, H, coherence) per output, positive frequencies only."""
    sel = frf.f_Hz > 0
    out = []
    for i in range(frf.n_outputs):
        one = frf.output(i)
        label = f"{one.output_labels[0]}/{one.input_label}"
        coh = None if one.coherence is None else one.coherence[sel]
        out.append((label, one.f_Hz[sel], one.H[sel], coh))
    return out


def _align_phase(
    ph_deg: NDArray[np.float64], f: NDArray[np.float64],
    ref: tuple[NDArray[np.float64], NDArray[np.float64]] | None,
) -> NDArray[np.float64]:
    """Shift an unwrapped phase by 360° multiples to overlay a reference curve."""
    if ref is None:
        return ph_deg
    f_ref, ph_ref = ref
    lo, hi = max(f[0], f_ref[0]), min(f[-1], f_ref[-1])
    m = (f >= lo) & (f <= hi) & np.isfinite(ph_deg)
    if not np.any(m):
        return ph_deg
    diff = np.interp(f[m], f_ref, ph_ref) - ph_deg[m]
    return ph_deg + 360.0 * np.round(np.nanmedian(diff) / 360.0)


def bode_plot(
    path_png: str | Path,
    frfs: Frf | Sequence[Frf],
    fits: Mapping[str, FrfModel] | None = None,
    title: str = "",
    *,
    labels: Sequence[str] | None = None,
    f_range_Hz: tuple[float, float] | None = None,
    show_coherence: bool = True,
    n_fit_points: int = 800,
    figsize_in: tuple[float, float] = (8.0, 8.0),
    dpi: int = 110,
) -> Path:
    """Magnitude, phase and coherence of measured FRFs, with fitted models overlaid.

    Parameters
    ----------
    path_png : str or Path
        Output file (``.png``); parent folders are created.
    frfs : Frf or sequence of Frf
        Measured FRFs; every output of a multi-output FRF is drawn.
    fits : mapping of str to model, optional
        Overlays by legend label: an :class:`Frf` or a callable ``f_Hz -> H`` (e.g. a
        ``RationalFit``), drawn dashed on a log grid over the plotted range.
    title : str
        Figure title.
    labels : sequence of str, optional
        Legend labels for the measured curves (default ``output/input``).
    f_range_Hz : (float, float), optional
        Frequency axis limits, Hz (default: the positive range of the data).
    show_coherence : bool
        Add the coherence panel when a measured FRF carries coherence.
    n_fit_points : int
        Points of the log grid used to draw callable models.
    figsize_in, dpi
        Figure size in inches and resolution.

    Returns
    -------
    Path
        The written PNG.

    Raises
    ------
    AnalysisError
        If there is nothing to plot, the labels do not match, or the range is invalid.
    """
    frf_list = [frfs] if isinstance(frfs, Frf) else list(frfs)
    if not frf_list:
        raise AnalysisError("bode_plot needs at least one FRF")
    curves = [c for frf in frf_list for c in _curves(frf)]
    if not curves or any(c[1].size == 0 for c in curves):
        raise AnalysisError("an FRF has no positive frequency to plot")
    if labels is not None:
        if len(labels) != len(curves):
            raise AnalysisError(f"{len(labels)} labels for {len(curves)} measured curves")
        curves = [(lab, *c[1:]) for lab, c in zip(labels, curves, strict=True)]
    if f_range_Hz is None:
        f_lo = min(float(c[1][0]) for c in curves)
        f_hi = max(float(c[1][-1]) for c in curves)
    else:
        f_lo, f_hi = float(f_range_Hz[0]), float(f_range_Hz[1])
    if not (np.isfinite(f_lo) and np.isfinite(f_hi)) or not 0 < f_lo < f_hi:
        raise AnalysisError(f"frequency range ({f_lo}, {f_hi}) Hz must be positive, increasing")
    with_coh = show_coherence and any(c[3] is not None for c in curves)

    fig = Figure(figsize=figsize_in)
    n_rows = 3 if with_coh else 2
    ratios = [3, 2, 1][:n_rows]
    axes = fig.subplots(n_rows, 1, sharex=True, gridspec_kw={"height_ratios": ratios})
    ax_mag, ax_ph = axes[0], axes[1]
    ref: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    for label, f, H, coh in curves:
        with np.errstate(divide="ignore"):
            mag = 20.0 * np.log10(np.abs(H))
        ph = np.degrees(np.unwrap(np.angle(H)))
        ph = _align_phase(ph, f, ref)
        if ref is None:
            ref = (f, ph)
        (line,) = ax_mag.semilogx(f, mag, lw=1.2, label=label)
        ax_ph.semilogx(f, ph, lw=1.2, color=line.get_color())
        if with_coh and coh is not None:
            axes[2].semilogx(f, coh, lw=1.0, color=line.get_color())
    f_grid = np.logspace(np.log10(f_lo), np.log10(f_hi), int(n_fit_points))
    for fit_label, model in (fits or {}).items():
        if isinstance(model, Frf):
            sel = model.f_Hz > 0
            f_m, H_m = model.f_Hz[sel], np.asarray(model.output(0).H)[sel]
        elif callable(model):
            f_m, H_m = f_grid, np.asarray(model(f_grid), dtype=complex)
        else:
            raise AnalysisError(f"fit {fit_label!r} is neither an Frf nor callable")
        with np.errstate(divide="ignore"):
            mag = 20.0 * np.log10(np.abs(H_m))
        ph = _align_phase(np.degrees(np.unwrap(np.angle(H_m))), f_m, ref)
        (line,) = ax_mag.semilogx(f_m, mag, "--", lw=1.4, label=fit_label)
        ax_ph.semilogx(f_m, ph, "--", lw=1.4, color=line.get_color())
        band = getattr(model, "band_Hz", None)
        if band is not None:  # shade the band the fit was made in
            for ax in axes:
                ax.axvspan(float(band[0]), float(band[1]), color=line.get_color(), alpha=0.06)
    ax_mag.set_ylabel("magnitude [dB]")
    ax_ph.set_ylabel("phase [deg]")
    if with_coh:
        axes[2].set_ylabel("coherence")
        axes[2].set_ylim(0.0, 1.05)
    axes[-1].set_xlabel("frequency [Hz]")
    axes[-1].set_xlim(f_lo, f_hi)
    for ax in axes:
        ax.grid(True, which="both", alpha=0.3)
    ax_mag.legend(loc="best", fontsize="small")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path_png, dpi)


def time_plot(
    path_png: str | Path,
    t: ArrayLike,
    series: Mapping[str, ArrayLike],
    title: str = "",
    *,
    panels: Sequence[Sequence[str]] | None = None,
    ylabels: Sequence[str] | None = None,
    xlabel: str = "time [s]",
    figsize_in: tuple[float, float] = (9.0, 5.0),
    dpi: int = 110,
) -> Path:
    """Time series on a shared time axis, in one panel or stacked panels.

    Parameters
    ----------
    path_png : str or Path
        Output file (``.png``).
    t : array_like
        Time, s (or the unit named by ``xlabel``).
    series : mapping of str to array_like
        Legend label to samples, each as long as ``t``.
    title : str
        Figure title.
    panels : sequence of sequences of str, optional
        Labels per stacked panel, top to bottom (default: all in one panel).
    ylabels : sequence of str, optional
        Y-axis label per panel (include the unit, e.g. ``"position [m]"``).
    xlabel, figsize_in, dpi
        Axis label, figure size (inches) and resolution.

    Returns
    -------
    Path

    Raises
    ------
    AnalysisError
        If a series has the wrong length, a panel names an unknown series, or the
        ylabels do not match the panels.
    """
    tt = np.asarray(t, dtype=float)
    if tt.ndim != 1 or tt.size == 0:
        raise AnalysisError(f"t must be a non-empty 1-D array, got shape {tt.shape}")
    if not series:
        raise AnalysisError("time_plot needs at least one series")
    data: dict[str, NDArray[np.float64]] = {}
    for name, y in series.items():
        arr = np.asarray(y, dtype=float)
        if arr.shape != tt.shape:
            raise AnalysisError(f"series {name!r} has shape {arr.shape}, t has {tt.shape}")
        data[name] = arr
    groups = [list(data)] if panels is None else [list(p) for p in panels]
    for g in groups:
        for name in g:
            if name not in data:
                raise AnalysisError(f"panel names unknown series {name!r}")
    if ylabels is not None and len(ylabels) != len(groups):
        raise AnalysisError(f"{len(ylabels)} ylabels for {len(groups)} panels")
    fig = Figure(figsize=figsize_in)
    axes = np.atleast_1d(fig.subplots(len(groups), 1, sharex=True, squeeze=False)[:, 0])
    for i, (ax, g) in enumerate(zip(axes, groups, strict=True)):
        for name in g:
            ax.plot(tt, data[name], lw=1.1, label=name)
        if ylabels is not None:
            ax.set_ylabel(ylabels[i])
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel(xlabel)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return _save(fig, path_png, dpi)


def bar_plot(
    path_png: str | Path,
    labels: Sequence[str],
    values: ArrayLike,
    title: str = "",
    *,
    ylabel: str = "bus load [%]",
    limit: float | None = None,
    warn: float | None = None,
    figsize_in: tuple[float, float] = (8.0, 4.5),
    dpi: int = 110,
    annotate: bool = True,
) -> Path:
    """Bars (e.g. bus load per scenario and bit rate) with optional warn and limit lines.

    Bars at or above ``warn`` are drawn orange, at or above ``limit`` red.

    Parameters
    ----------
    path_png : str or Path
        Output file (``.png``).
    labels : sequence of str
        Bar labels.
    values : array_like
        One finite value per label.
    title, ylabel : str
        Title and y-axis label (with unit).
    limit, warn : float, optional
        Horizontal lines, e.g. 100 % and a 70 % warning level.
    figsize_in, dpi, annotate
        Figure size (inches), resolution, and whether to print values on the bars.

    Returns
    -------
    Path

    Raises
    ------
    AnalysisError
        If the counts differ or a value is not finite.
    """
    vals = np.asarray(values, dtype=float)
    if vals.ndim != 1 or vals.size != len(labels) or vals.size == 0:
        raise AnalysisError(f"{vals.size} value(s) for {len(labels)} label(s)")
    if not np.all(np.isfinite(vals)):
        raise AnalysisError(f"bar values must be finite, got {vals.tolist()}")
    colors: list[Any] = []
    for v in vals:
        if limit is not None and v >= limit:
            colors.append("tab:red")
        elif warn is not None and v >= warn:
            colors.append("tab:orange")
        else:
            colors.append("tab:blue")
    fig = Figure(figsize=figsize_in)
    ax = fig.subplots()
    x = np.arange(vals.size)
    bars = ax.bar(x, vals, color=colors)
    ax.set_xticks(x, list(labels), rotation=30 if vals.size > 4 else 0, ha="right"
                  if vals.size > 4 else "center")
    if warn is not None:
        ax.axhline(warn, color="tab:orange", ls="--", lw=1.0, label=f"warn {warn:g}")
    if limit is not None:
        ax.axhline(limit, color="tab:red", ls="-", lw=1.2, label=f"limit {limit:g}")
    if warn is not None or limit is not None:
        ax.legend(loc="best", fontsize="small")
    if annotate:
        ax.bar_label(bars, fmt="%.3g", fontsize="small")
    ax.set_ylabel(ylabel)
    ax.grid(True, axis="y", alpha=0.3)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return _save(fig, path_png, dpi)
