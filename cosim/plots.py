"""Report figures (PNG) with matplotlib's Agg canvas: Bode/FRF, time series and bar plots.

Rerun has no log-frequency axis (docs/architecture.md "Observers"), so FRFs are drawn here and the
PNGs go into the report and, as images, into the recording. Figures are built on
:class:`matplotlib.figure.Figure` with an explicit Agg canvas: pyplot and its global
state (and any GUI backend) are never touched, so plotting is safe in worker processes
and threads; each figure is released after saving. (python-control imports pyplot on
its own; this module never creates figures through it.)

Every figure has a builder (:func:`bode_figure`, :func:`time_figure`, :func:`bar_figure`)
returning the :class:`~matplotlib.figure.Figure`, for tests that read its axes, lines and
legends, and a ``*_plot`` function writing it to a PNG. Conventions an engineer reads at a
glance:

* measured data are solid lines, with their coherence in a panel below; fits and models
  are dashed, in a darker shade of their data's colour, drawn on top;
* every axis names its quantity and unit; magnitudes in dB say their reference
  (``|G_m| [dB re 1 (rad/s)/(N m)]``), and FRFs of different units get their own
  magnitude axis;
* the frequency axis is in the unit of the report's tables (Hz or rad/s), with the other
  one on a secondary axis on top; log ticks are plain numbers (1-2-5 and the like), minor
  ticks unlabelled;
* limits and tolerances (:class:`Level`) and table values (:class:`Mark`, frequency marks)
  are drawn and named in the legend.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.colors import to_rgb
from matplotlib.figure import Figure
from matplotlib.ticker import FixedLocator, FuncFormatter, LogLocator, NullFormatter
from numpy.typing import ArrayLike, NDArray

from cosim.analysis.frf import Frf
from cosim.errors import AnalysisError

__all__ = [
    "Level",
    "Mark",
    "bar_figure",
    "bar_plot",
    "bode_figure",
    "bode_plot",
    "darker",
    "frf_unit",
    "log_ticks",
    "time_figure",
    "time_plot",
]

#: A model overlay: an :class:`Frf`, or a callable mapping f_Hz to complex H (such as
#: :class:`cosim.analysis.modal.RationalFit` or :class:`~cosim.analysis.modal.ModalFit`).
FrfModel = Frf | Callable[[NDArray[np.float64]], NDArray[np.complex128]]
FreqUnit = Literal["Hz", "rad/s"]

#: Line style of measured data and of fits/models.
DATA_STYLE: dict[str, Any] = {"ls": "-", "lw": 1.6}
FIT_STYLE: dict[str, Any] = {"ls": "--", "lw": 1.3}
_TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class Level:
    """A limit, tolerance or instant drawn as a line across a panel and named in the legend.

    Attributes
    ----------
    value : float
        Where, in the panel's y unit (or its x unit when ``vertical``).
    label : str
        Legend text, e.g. ``"deviation limit ±1000 µm (quick stop)"``.
    panel : int
        Index of the panel (top to bottom) of a :func:`time_figure`.
    symmetric : bool
        Also draw the line at ``-value`` (a ± band), under the same legend entry.
    vertical : bool
        A vertical line at x = ``value`` (an instant, e.g. the end of the profile).
    color, ls : str
        Line colour and style.
    """

    value: float
    label: str
    panel: int = 0
    symmetric: bool = False
    vertical: bool = False
    color: str = "tab:red"
    ls: str = "--"


@dataclass(frozen=True)
class Mark:
    """A point marked on a panel, e.g. the peak a table reports, named in the legend."""

    x: float
    y: float
    label: str
    panel: int = 0
    marker: str = "v"
    color: str = "black"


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


def _check_png(path_png: str | Path) -> None:
    if Path(path_png).suffix.lower() != ".png":
        raise AnalysisError(f"path_png = {str(path_png)!r} must end in .png")


def _new_figure(figsize_in: tuple[float, float]) -> Figure:
    fig = Figure(figsize=figsize_in)
    FigureCanvasAgg(fig)  # a canvas to draw on (tests measure text extents)
    return fig


# ----------------------------------------------------------------------------- units
def _pretty_unit(unit: str) -> str:
    return unit.replace("s2", "s²").replace("m2", "m²").strip()


def _paren(unit: str) -> str:
    return f"({unit})" if any(c in unit for c in " /·*") else unit


def frf_unit(frf: Frf, output: int = 0) -> str:
    """The unit of an FRF (output over input), e.g. ``"(rad/s)/(N m)"``, ``"m/N"``, ``"1"``.

    Returns ``""`` when the FRF names neither unit.
    """
    out = _pretty_unit(frf.output_units[output])
    inp = _pretty_unit(frf.input_unit)
    if out and out == inp:
        return "1"
    if inp in ("", "1"):
        return out
    return f"{_paren(out or '1')}/{_paren(inp)}"


def _db_label(quantities: Sequence[str], unit: str) -> str:
    names = ", ".join(f"|{q}|" for q in dict.fromkeys(quantities))
    ref = f"dB re 1 {unit}" if unit and unit != "1" else "dB re 1"
    return f"{names} [{ref}]"


# ----------------------------------------------------------------------------- log ticks
_TICK_SUBS: tuple[tuple[float, ...], ...] = (
    (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0),
    (1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 8.0),
    (1.0, 2.0, 3.0, 5.0, 7.0),
    (1.0, 2.0, 5.0),
    (1.0, 3.0),
    (1.0,),
)


def log_ticks(lo: float, hi: float, max_ticks: int = 10, min_gap: float = 0.07) -> list[float]:
    """Major ticks for a log axis from ``lo`` to ``hi``: the densest of the 1…9,
    1-1.5-2-3-4-5-6-8, 1-2-3-5-7, 1-2-5, 1-3 and decade series with at most ``max_ticks`` ticks whose labels stay
    ``min_gap`` (a fraction of the axis) apart, so their labels cannot overlap."""
    span = math.log10(hi / lo)
    best: list[float] = []
    for subs in _TICK_SUBS:
        ticks = [
            s * 10.0 ** e
            for e in range(math.floor(math.log10(lo)) - 1, math.ceil(math.log10(hi)) + 1)
            for s in subs
            if lo * (1 - 1e-9) <= s * 10.0 ** e <= hi * (1 + 1e-9)
        ]
        gaps = np.diff(np.log10(ticks)) / span if len(ticks) > 1 else np.array([1.0])
        if len(ticks) <= max_ticks and float(np.min(gaps)) >= min_gap and len(ticks) >= 2:
            return ticks
        if len(ticks) >= 2 and not best:
            best = ticks
    return best[:: max(1, math.ceil(len(best) / max_ticks))] or [lo, hi]


def _tick_text(v: float, _pos: float | None = None) -> str:
    return f"{v:.4g}"


def _log_axis(ax: Axes | Any, lo: float, hi: float, axis: str = "x") -> None:
    """Plain-number major ticks (:func:`log_ticks`) and unlabelled minor ticks."""
    target = ax.xaxis if axis == "x" else ax.yaxis
    target.set_major_locator(FixedLocator(log_ticks(lo, hi)))
    target.set_major_formatter(FuncFormatter(_tick_text))
    target.set_minor_locator(LogLocator(subs="all", numticks=100))
    target.set_minor_formatter(NullFormatter())


def _legend_outside(ax: Axes) -> None:
    """The legend right of the axes: it never hides a resonance peak or a limit."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0,
              fontsize="small")


def darker(color: Any, k: float = 0.55) -> tuple[float, float, float]:
    """A darker shade of ``color``: that of a fit or model drawn over its data."""
    r, g, b = to_rgb(color)
    return (r * k, g * k, b * k)


# ----------------------------------------------------------------------------- Bode/FRF
@dataclass
class _Curve:
    label: str
    quantity: str
    unit: str
    f: NDArray[np.float64]
    H: NDArray[np.complex128]
    coh: NDArray[np.float64] | None
    style: dict[str, Any]


def _curves(frf: Frf) -> list[tuple[str, str, NDArray[np.float64], NDArray[np.complex128],
                                    NDArray[np.float64] | None]]:
    """(output/input, unit, f, H, coherence) per output, positive frequencies only."""
    sel = frf.f_Hz > 0
    out = []
    for i in range(frf.n_outputs):
        one = frf.output(i)
        name = f"{one.output_labels[0]}/{one.input_label}"
        coh = None if one.coherence is None else one.coherence[sel]
        out.append((name, frf_unit(one), one.f_Hz[sel], one.H[sel], coh))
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


def _mag_phase(H: NDArray[np.complex128]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    with np.errstate(divide="ignore"):
        mag = 20.0 * np.log10(np.abs(H))
    return mag, np.degrees(np.unwrap(np.angle(H)))


_MARK_COLORS = ("tab:purple", "tab:brown", "tab:olive", "tab:cyan", "tab:pink", "tab:gray")


def bode_figure(
    frfs: Frf | Sequence[Frf],
    fits: Mapping[str, FrfModel] | None = None,
    title: str = "",
    *,
    labels: Sequence[str] | None = None,
    quantities: Sequence[str] | None = None,
    fit_of: Sequence[int] | None = None,
    styles: Sequence[Mapping[str, Any] | None] | None = None,
    f_range_Hz: tuple[float, float] | None = None,
    freq_unit: FreqUnit = "Hz",
    secondary_axis: bool = True,
    freq_marks_Hz: Sequence[tuple[float, str]] = (),
    show_coherence: bool = True,
    n_fit_points: int = 800,
    figsize_in: tuple[float, float] | None = None,
) -> Figure:
    """Magnitude, phase and coherence of measured FRFs, with fitted models overlaid.

    Layout, top to bottom: one magnitude axis per FRF unit (G_m in (rad/s)/(N m) and G_t
    in 1 do not share one), the phase, and the coherence (when a measured FRF carries it).

    Parameters
    ----------
    frfs : Frf or sequence of Frf
        Measured FRFs (solid lines); every output of a multi-output FRF is drawn.
    fits : mapping of str to model, optional
        Overlays by legend label: an :class:`Frf` or a callable ``f_Hz -> H`` (e.g. a
        ``RationalFit``), drawn dashed on a log grid over the plotted range in a darker
        shade of the measured curve they belong to; a model with ``band_Hz`` gets its fit
        band shaded and named in the legend.
    title : str
        Figure title.
    labels : sequence of str, optional
        Legend labels for the measured curves (default ``output/input``).
    quantities : sequence of str, optional
        Symbol per measured curve for the magnitude axis label, e.g. ``"G_m"``
        (default ``output/input``).
    fit_of : sequence of int, optional
        Index of the measured curve each fit belongs to (its axis, colour and phase
        branch); default: the i-th fit to the i-th curve (the last curve for the rest).
    styles : sequence of mapping, optional
        Line keywords per measured curve (``color``, ``ls``, ``lw``, ...), e.g. to tell
        simulated rows (solid) from LFT predictions (dashed) of the same colour.
    f_range_Hz : (float, float), optional
        Frequency axis limits, Hz (default: the positive range of the data).
    freq_unit : {"Hz", "rad/s"}
        Unit of the frequency axis (that of the report's tables); the other unit is on a
        secondary axis on top when ``secondary_axis``.
    freq_marks_Hz : sequence of (float, str)
        Vertical lines at table frequencies, Hz, with their legend text.
    show_coherence : bool
        Add the coherence panel when a measured FRF carries coherence.
    n_fit_points : int
        Points of the log grid used to draw callable models.
    figsize_in : (float, float), optional
        Figure size in inches (default 11.5 wide, the legends right of the axes; taller
        with more magnitude axes).

    Raises
    ------
    AnalysisError
        If there is nothing to plot, the labels do not match, or the range is invalid.
    """
    import matplotlib as mpl

    if freq_unit not in ("Hz", "rad/s"):
        raise AnalysisError(f"freq_unit = {freq_unit!r} must be 'Hz' or 'rad/s'")
    frf_list = [frfs] if isinstance(frfs, Frf) else list(frfs)
    if not frf_list:
        raise AnalysisError("bode_plot needs at least one FRF")
    raw = [c for frf in frf_list for c in _curves(frf)]
    if not raw or any(c[2].size == 0 for c in raw):
        raise AnalysisError("an FRF has no positive frequency to plot")
    n = len(raw)
    for name, seq in (("labels", labels), ("quantities", quantities), ("styles", styles)):
        if seq is not None and len(seq) != n:
            raise AnalysisError(f"{len(seq)} {name} for {n} measured curves")
    cycle = mpl.rcParams["axes.prop_cycle"].by_key()["color"]
    curves: list[_Curve] = []
    for i, (name, unit, f, H, coh) in enumerate(raw):
        style = {"color": cycle[i % len(cycle)], **DATA_STYLE, **dict((styles or [None] * n)[i]
                                                                      or {})}
        curves.append(_Curve(labels[i] if labels is not None else name,
                             quantities[i] if quantities is not None else name,
                             unit, f, H, coh, style))
    if f_range_Hz is None:
        f_lo = min(float(c.f[0]) for c in curves)
        f_hi = max(float(c.f[-1]) for c in curves)
    else:
        f_lo, f_hi = float(f_range_Hz[0]), float(f_range_Hz[1])
    if not (np.isfinite(f_lo) and np.isfinite(f_hi)) or not 0 < f_lo < f_hi:
        raise AnalysisError(f"frequency range ({f_lo}, {f_hi}) Hz must be positive, increasing")
    fit_items = list((fits or {}).items())
    if fit_of is None:
        fit_of = [min(i, n - 1) for i in range(len(fit_items))]
    if len(fit_of) != len(fit_items) or any(not 0 <= k < n for k in fit_of):
        raise AnalysisError(f"fit_of = {list(fit_of)} must name one of {n} curves per fit")
    with_coh = show_coherence and any(c.coh is not None for c in curves)

    units = list(dict.fromkeys(c.unit for c in curves))
    n_mag = len(units)
    n_rows = n_mag + 1 + int(with_coh)
    ratios = [3.0] * n_mag + [2.0] + ([1.2] if with_coh else [])
    fig = _new_figure(figsize_in or (11.5, 5.2 + 2.8 * n_mag))
    axes = list(np.atleast_1d(fig.subplots(n_rows, 1, sharex=True,
                                           gridspec_kw={"height_ratios": ratios})))
    mag_ax = {u: axes[k] for k, u in enumerate(units)}
    ax_ph = axes[n_mag]
    ax_coh = axes[-1] if with_coh else None
    scale = 1.0 if freq_unit == "Hz" else _TWO_PI
    ref: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
    phases: list[tuple[NDArray[np.float64], NDArray[np.float64]]] = []
    for c in curves:
        mag, ph = _mag_phase(c.H)
        ph = _align_phase(ph, c.f, ref)
        ref = ref or (c.f, ph)
        phases.append((c.f, ph))
        kw = {"zorder": 2, **c.style}
        mag_ax[c.unit].semilogx(scale * c.f, mag, label=c.label, **kw)
        ax_ph.semilogx(scale * c.f, ph, **kw)
        if ax_coh is not None and c.coh is not None:
            ax_coh.semilogx(scale * c.f, c.coh, label=f"γ² {c.label}", **{**kw, "lw": 1.1})
    f_grid = np.logspace(np.log10(f_lo), np.log10(f_hi), int(n_fit_points))
    bands: dict[tuple[float, float], list[tuple[str, Any, str]]] = {}
    for (fit_label, model), k in zip(fit_items, fit_of, strict=True):
        c = curves[k]
        if isinstance(model, Frf):
            sel = model.f_Hz > 0
            f_m, H_m = model.f_Hz[sel], np.asarray(model.output(0).H)[sel]
        elif callable(model):
            f_m, H_m = f_grid, np.asarray(model(f_grid), dtype=complex)
        else:
            raise AnalysisError(f"fit {fit_label!r} is neither an Frf nor callable")
        mag, ph = _mag_phase(H_m)
        ph = _align_phase(ph, f_m, phases[k])
        color = darker(c.style["color"])
        mag_ax[c.unit].semilogx(scale * f_m, mag, color=color, label=fit_label, zorder=3,
                                **FIT_STYLE)
        ax_ph.semilogx(scale * f_m, ph, color=color, zorder=3, **FIT_STYLE)
        band = getattr(model, "band_Hz", None)
        if band is not None:
            key = (float(band[0]), float(band[1]))
            bands.setdefault(key, []).append((fit_label, c.style["color"], c.unit))
    for (b_lo, b_hi), owners in bands.items():
        band_color = owners[0][1]
        text = (f"fit band {scale * b_lo:.4g}–{scale * b_hi:.4g} {freq_unit} "
                f"({', '.join(o[0] for o in owners)})")
        for ax in axes:
            ax.axvspan(scale * b_lo, scale * b_hi, color=band_color, alpha=0.07, lw=0,
                       label=text if ax is mag_ax[owners[0][2]] else None, zorder=0)
    for j, (f_mark, text) in enumerate(freq_marks_Hz):
        for ax in axes:
            ax.axvline(scale * float(f_mark), color=_MARK_COLORS[j % len(_MARK_COLORS)], ls=":", lw=1.3,
                       label=text if ax is axes[0] else None, zorder=1)
    f_name = "frequency f [Hz]" if freq_unit == "Hz" else "angular frequency ω [rad/s]"
    for u, ax in mag_ax.items():
        ax.set_ylabel(_db_label([c.quantity for c in curves if c.unit == u], u))
        _legend_outside(ax)
    ax_ph.set_ylabel("phase [°]")
    if ax_coh is not None:
        ax_coh.set_ylabel("coherence γ² [1]")
        ax_coh.set_ylim(0.0, 1.05)
    x_lo, x_hi = scale * f_lo, scale * f_hi
    axes[-1].set_xlabel(f_name)
    axes[-1].set_xlim(x_lo, x_hi)
    _log_axis(axes[-1], x_lo, x_hi)
    for ax in axes:
        ax.grid(True, which="major", alpha=0.35)
        ax.grid(True, which="minor", alpha=0.12)
    if secondary_axis:
        if freq_unit == "Hz":
            sec = axes[0].secondary_xaxis("top", functions=(lambda f: _TWO_PI * f,
                                                            lambda w: w / _TWO_PI))
            sec.set_xlabel("angular frequency ω [rad/s]")
            _log_axis(sec, _TWO_PI * x_lo, _TWO_PI * x_hi)
        else:
            sec = axes[0].secondary_xaxis("top", functions=(lambda w: w / _TWO_PI,
                                                            lambda f: _TWO_PI * f))
            sec.set_xlabel("frequency f [Hz]")
            _log_axis(sec, x_lo / _TWO_PI, x_hi / _TWO_PI)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def bode_plot(
    path_png: str | Path,
    frfs: Frf | Sequence[Frf],
    fits: Mapping[str, FrfModel] | None = None,
    title: str = "",
    *,
    dpi: int = 110,
    **options: Any,
) -> Path:
    """:func:`bode_figure` written to ``path_png`` (``.png``; parent folders are created).

    ``options`` are :func:`bode_figure`'s keywords. Returns the written PNG.

    Raises
    ------
    AnalysisError
        As :func:`bode_figure`, or when the path does not end in ``.png``.
    """
    _check_png(path_png)
    return _save(bode_figure(frfs, fits, title, **options), path_png, dpi)


# ----------------------------------------------------------------------------- time series
def time_figure(
    t: ArrayLike,
    series: Mapping[str, ArrayLike],
    title: str = "",
    *,
    panels: Sequence[Sequence[str]] | None = None,
    ylabels: Sequence[str] | None = None,
    xlabel: str = "time t [s]",
    styles: Mapping[str, Mapping[str, Any]] | None = None,
    levels: Sequence[Level] = (),
    marks: Sequence[Mark] = (),
    figsize_in: tuple[float, float] = (12.0, 5.0),
) -> Figure:
    """Time series on a shared time axis, in one panel or stacked panels.

    Parameters
    ----------
    t : array_like
        Time, s (or the unit named by ``xlabel``).
    series : mapping of str to array_like
        Legend label to samples, each as long as ``t``.
    title : str
        Figure title.
    panels : sequence of sequences of str, optional
        Labels per stacked panel, top to bottom (default: all in one panel).
    ylabels : sequence of str, optional
        Y-axis label per panel: quantity and unit, e.g. ``"position y [mm]"``.
    xlabel : str
        X-axis label with its unit.
    styles : mapping of str to mapping, optional
        Line keywords per series label (``ls``, ``lw``, ``color``, ...).
    levels : sequence of Level
        Limits, tolerances and instants, drawn as lines and named in the legend.
    marks : sequence of Mark
        Marked points (e.g. the peak a table reports), named in the legend.
    figsize_in : (float, float)
        Figure size, inches (the legends are right of the axes).

    Raises
    ------
    AnalysisError
        If a series has the wrong length, a panel names an unknown series, the ylabels do
        not match the panels, or a level or mark names a panel that does not exist.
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
    placed: list[Level | Mark] = [*levels, *marks]
    for item in placed:
        if not 0 <= item.panel < len(groups):
            raise AnalysisError(f"{item.label!r} names panel {item.panel} of {len(groups)}")
    fig = _new_figure(figsize_in)
    axes = np.atleast_1d(fig.subplots(len(groups), 1, sharex=True, squeeze=False)[:, 0])
    for i, (ax, g) in enumerate(zip(axes, groups, strict=True)):
        for name in g:
            style = {"lw": 1.1, **dict((styles or {}).get(name, {}))}
            ax.plot(tt, data[name], label=name, **style)
        for lv in (lv for lv in levels if lv.panel == i):
            values = [lv.value, -lv.value] if lv.symmetric else [lv.value]
            for k, v in enumerate(values):
                line = ax.axvline if lv.vertical else ax.axhline
                line(v, color=lv.color, ls=lv.ls, lw=1.2, label=lv.label if k == 0 else None)
        for mk in (mk for mk in marks if mk.panel == i):
            ax.plot([mk.x], [mk.y], ls="none", marker=mk.marker, color=mk.color, ms=7,
                    label=mk.label, zorder=4)
        if ylabels is not None:
            ax.set_ylabel(ylabels[i])
        ax.grid(True, alpha=0.3)
        _legend_outside(ax)
    axes[-1].set_xlabel(xlabel)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return fig


def time_plot(
    path_png: str | Path,
    t: ArrayLike,
    series: Mapping[str, ArrayLike],
    title: str = "",
    *,
    dpi: int = 110,
    **options: Any,
) -> Path:
    """:func:`time_figure` written to ``path_png`` (``.png``); returns the written PNG.

    Raises
    ------
    AnalysisError
        As :func:`time_figure`, or when the path does not end in ``.png``.
    """
    _check_png(path_png)
    return _save(time_figure(t, series, title, **options), path_png, dpi)


# ----------------------------------------------------------------------------- bars
def bar_figure(
    labels: Sequence[str],
    values: ArrayLike,
    title: str = "",
    *,
    ylabel: str = "bus load [%]",
    xlabel: str = "",
    limit: float | None = None,
    warn: float | None = None,
    figsize_in: tuple[float, float] = (8.0, 4.5),
    annotate: bool = True,
) -> Figure:
    """Bars (e.g. bus load per scenario and bit rate) with optional warn and limit lines.

    Bars at or above ``warn`` are drawn orange, at or above ``limit`` red.

    Parameters
    ----------
    labels : sequence of str
        Bar labels.
    values : array_like
        One finite value per label.
    title, ylabel, xlabel : str
        Title, y-axis label (quantity and unit) and what the bars are (x axis).
    limit, warn : float, optional
        Horizontal lines, e.g. 100 % and a 70 % warning level, named in the legend.
    figsize_in, annotate
        Figure size (inches) and whether to print values on the bars.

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
    fig = _new_figure(figsize_in)
    ax = fig.subplots()
    x = np.arange(vals.size)
    bars = ax.bar(x, vals, color=colors)
    ax.set_xticks(x, list(labels), rotation=30 if vals.size > 4 else 0, ha="right"
                  if vals.size > 4 else "center")
    unit = ylabel[ylabel.rfind("[") + 1:-1] if ylabel.endswith("]") and "[" in ylabel else ""
    if warn is not None:
        ax.axhline(warn, color="tab:orange", ls="--", lw=1.0, label=f"warn {warn:g} {unit}")
    if limit is not None:
        ax.axhline(limit, color="tab:red", ls="-", lw=1.2, label=f"limit {limit:g} {unit}")
    if warn is not None or limit is not None:
        ax.legend(loc="best", fontsize="small")
    if annotate:
        ax.bar_label(bars, fmt="%.3g", fontsize="small")
    ax.set_ylabel(ylabel)
    if xlabel:
        ax.set_xlabel(xlabel)
    ax.grid(True, axis="y", alpha=0.3)
    if title:
        ax.set_title(title)
    fig.tight_layout()
    return fig


def bar_plot(
    path_png: str | Path,
    labels: Sequence[str],
    values: ArrayLike,
    title: str = "",
    *,
    dpi: int = 110,
    **options: Any,
) -> Path:
    """:func:`bar_figure` written to ``path_png`` (``.png``); returns the written PNG.

    Raises
    ------
    AnalysisError
        As :func:`bar_figure`, or when the path does not end in ``.png``.
    """
    _check_png(path_png)
    return _save(bar_figure(labels, values, title, **options), path_png, dpi)


# ----------------------------------------------------------------------------- Nyquist
def nyquist_figure(
    loops: Sequence[tuple[str, Frf]],
    ms_limit: float | None = None,
    title: str = "",
    *,
    styles: Sequence[Mapping[str, Any] | None] | None = None,
    figsize_in: tuple[float, float] = (7.5, 6.5),
) -> Figure:
    """Open loops ``L`` in the complex plane around −1, with the circle a loop must stay
    outside to keep its maximum sensitivity below ``ms_limit`` (centre −1, radius 1/Ms).

    Parameters
    ----------
    loops : sequence of (str, Frf)
        Legend label and open loop (its first output).
    ms_limit : float, optional
        The Ms bound; its circle is drawn and named.
    title : str
        Figure title.
    styles : sequence of mapping, optional
        Line keywords per loop (``color``, ``ls``, ...).
    figsize_in : (float, float)
        Figure size, inches.
    """
    fig = _new_figure(figsize_in)
    ax = fig.add_subplot(1, 1, 1)
    for k, (label, frf) in enumerate(loops):
        H = frf.H if frf.H.ndim == 1 else frf.H[:, 0]
        style = dict((styles[k] if styles and k < len(styles) else None) or {})
        ax.plot(H.real, H.imag, label=label, lw=style.pop("lw", 1.4), **style)
    ax.plot([-1.0], [0.0], "k+", ms=12, mew=2, label="−1")
    if ms_limit is not None:
        phi = np.linspace(0.0, 2.0 * np.pi, 361)
        r = 1.0 / ms_limit
        ax.plot(-1.0 + r * np.cos(phi), r * np.sin(phi), color="tab:red", ls="--",
                label=f"Ms = {ms_limit:g} (radius 1/Ms about −1)")
    ax.set_xlim(-3.0, 1.5)
    ax.set_ylim(-2.5, 2.0)
    ax.set_aspect("equal")
    ax.axhline(0.0, color="0.7", lw=0.8)
    ax.axvline(0.0, color="0.7", lw=0.8)
    ax.set_xlabel("Re L")
    ax.set_ylabel("Im L")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="upper left", fontsize="small")
    if title:
        ax.set_title(title)
    return fig


def nyquist_plot(path_png: str | Path, loops: Sequence[tuple[str, Frf]],
                 ms_limit: float | None = None, title: str = "", *, dpi: int = 110,
                 **options: Any) -> Path:
    """:func:`nyquist_figure` written to ``path_png``; returns it."""
    _check_png(path_png)
    return _save(nyquist_figure(loops, ms_limit, title, **options), path_png, dpi)
