"""Frequency response functions: the H1 estimator with coherence, and model evaluation.

A measured FRF comes from a simulated experiment run like the real one (docs/architecture.md
"Analysis"): an excitation ``u`` injected at a drive setpoint and one or more responses
``y`` traced at the drive tick. The H1 estimator (Bendat & Piersol, *Random Data*)

    H1(f) = G_uy(f) / G_uu(f)

is unbiased by noise on the output, and the ordinary coherence

    γ²(f) = |G_uy(f)|² / (G_uu(f) · G_yy(f))

tells where the estimate can be trusted (γ² → 1 for a linear, noise-free path).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from cosim.errors import AnalysisError

__all__ = ["Frf", "frf_from_model", "h1_frf"]


@dataclass(frozen=True, eq=False)  # holds arrays: compare fields explicitly
class Frf:
    """A frequency response function on a frequency grid.

    Attributes
    ----------
    f_Hz : ndarray, shape (n_f,)
        Frequency grid, Hz, strictly increasing.
    H : ndarray of complex, shape (n_f,) or (n_f, n_out)
        Response per unit input; one column per output for a single-input, multi-output FRF.
    coherence : ndarray or None
        Ordinary coherence γ² (0..1), same shape as ``H``; None for a model FRF.
    input_label, output_labels : str, tuple of str
        Signal names, e.g. ``"torque"`` and ``("omega_m",)``.
    input_unit, output_units : str, tuple of str
        Units, e.g. ``"N m"`` and ``("rad/s",)``; the FRF unit is output/input.
    """

    f_Hz: NDArray[np.float64]
    H: NDArray[np.complex128]
    coherence: NDArray[np.float64] | None = None
    input_label: str = "u"
    output_labels: tuple[str, ...] = field(default_factory=tuple)
    input_unit: str = ""
    output_units: tuple[str, ...] = field(default_factory=tuple)

    def __post_init__(self) -> None:
        f = np.asarray(self.f_Hz, dtype=float)
        H = np.asarray(self.H, dtype=complex)
        if f.ndim != 1 or f.size == 0:
            raise AnalysisError(f"f_Hz must be a non-empty 1-D array, got shape {f.shape}")
        if H.shape[0] != f.size or H.ndim not in (1, 2):
            raise AnalysisError(
                f"H has shape {H.shape}; expected ({f.size},) or ({f.size}, n_out) for "
                f"{f.size} frequencies"
            )
        if not np.all(np.isfinite(f)) or np.any(np.diff(f) <= 0):
            raise AnalysisError("f_Hz must be finite and strictly increasing")
        coh = self.coherence
        if coh is not None:
            coh = np.asarray(coh, dtype=float)
            if coh.shape != H.shape:
                raise AnalysisError(f"coherence shape {coh.shape} differs from H shape {H.shape}")
        n_out = 1 if H.ndim == 1 else H.shape[1]
        labels = tuple(self.output_labels) or tuple(
            ("y",) if n_out == 1 else (f"y{i}" for i in range(n_out))
        )
        units = tuple(self.output_units) or ("",) * n_out
        if len(labels) != n_out or len(units) != n_out:
            raise AnalysisError(
                f"{n_out} output(s) but {len(labels)} output_labels and {len(units)} output_units"
            )
        # frozen dataclass: normalise the stored arrays through object.__setattr__
        object.__setattr__(self, "f_Hz", f)
        object.__setattr__(self, "H", H)
        object.__setattr__(self, "coherence", coh)
        object.__setattr__(self, "output_labels", labels)
        object.__setattr__(self, "output_units", units)

    # ----------------------------------------------------------------- views
    @property
    def n_outputs(self) -> int:
        """Number of outputs (columns of ``H``)."""
        return 1 if self.H.ndim == 1 else int(self.H.shape[1])

    @property
    def omega_rad_s(self) -> NDArray[np.float64]:
        """Frequency grid in rad/s."""
        return 2.0 * np.pi * self.f_Hz

    def output(self, which: int | str) -> Frf:
        """The single-output FRF of one output.

        Parameters
        ----------
        which : int or str
            Output index or label.

        Raises
        ------
        AnalysisError
            If the output does not exist.
        """
        if isinstance(which, str):
            if which not in self.output_labels:
                raise AnalysisError(f"no output {which!r}; outputs are {self.output_labels}")
            idx = self.output_labels.index(which)
        else:
            idx = int(which)
            if not -self.n_outputs <= idx < self.n_outputs:
                raise AnalysisError(f"output index {which} out of range for {self.n_outputs}")
            idx %= self.n_outputs
        if self.H.ndim == 1:
            return self
        return Frf(
            self.f_Hz,
            self.H[:, idx],
            None if self.coherence is None else self.coherence[:, idx],
            self.input_label,
            (self.output_labels[idx],),
            self.input_unit,
            (self.output_units[idx],),
        )

    def band(self, f_lo_Hz: float, f_hi_Hz: float) -> Frf:
        """The part of the FRF with ``f_lo_Hz <= f <= f_hi_Hz``.

        Raises
        ------
        AnalysisError
            If the band is empty, inverted or not finite.
        """
        if not (np.isfinite(f_lo_Hz) and np.isfinite(f_hi_Hz)) or f_hi_Hz <= f_lo_Hz:
            raise AnalysisError(f"band ({f_lo_Hz}, {f_hi_Hz}) Hz must be finite and increasing")
        sel = (self.f_Hz >= f_lo_Hz) & (self.f_Hz <= f_hi_Hz)
        if np.count_nonzero(sel) == 0:
            raise AnalysisError(
                f"band ({f_lo_Hz}, {f_hi_Hz}) Hz holds no frequency of the grid "
                f"[{self.f_Hz[0]:.4g}, {self.f_Hz[-1]:.4g}] Hz"
            )
        return Frf(
            self.f_Hz[sel],
            self.H[sel],
            None if self.coherence is None else self.coherence[sel],
            self.input_label,
            self.output_labels,
            self.input_unit,
            self.output_units,
        )

    def magnitude_dB(self) -> NDArray[np.float64]:
        """20·log10|H| in dB (−inf where H is 0)."""
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(np.abs(self.H))

    def phase_rad(self, unwrap: bool = True) -> NDArray[np.float64]:
        """Phase of H in rad, unwrapped along frequency by default."""
        ph = np.angle(self.H)
        return np.unwrap(ph, axis=0) if unwrap else ph

    def phase_deg(self, unwrap: bool = True) -> NDArray[np.float64]:
        """Phase of H in degrees, unwrapped along frequency by default."""
        return np.degrees(self.phase_rad(unwrap))

    def ratio(self, denominator: Frf) -> Frf:
        """The FRF ``self / denominator`` on the same grid (e.g. G_t = G_L / G_m).

        Both FRFs must share the input, so the ratio is output-to-output. The coherence of
        the ratio is taken as the product of both coherences (an upper bound on how far
        the estimate can be trusted; None if either is None).

        Raises
        ------
        AnalysisError
            If the grids or output counts differ.
        """
        if self.f_Hz.shape != denominator.f_Hz.shape or not np.allclose(
            self.f_Hz, denominator.f_Hz, rtol=1e-12, atol=0.0
        ):
            raise AnalysisError("ratio of FRFs on different frequency grids")
        if denominator.n_outputs != 1 and denominator.n_outputs != self.n_outputs:
            raise AnalysisError(
                f"cannot divide {self.n_outputs} outputs by {denominator.n_outputs} outputs"
            )
        den = denominator.H if denominator.H.ndim == self.H.ndim else denominator.H[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            H = self.H / den
        coh = None
        if self.coherence is not None and denominator.coherence is not None:
            dc = denominator.coherence
            if dc.ndim != self.coherence.ndim:
                dc = dc[:, None]
            coh = self.coherence * dc
        out_units = tuple(
            f"({u})/({denominator.output_units[0]})" if u or denominator.output_units[0] else ""
            for u in self.output_units
        )
        return Frf(
            self.f_Hz,
            H,
            coh,
            denominator.output_labels[0],
            self.output_labels,
            denominator.output_units[0],
            out_units,
        )


def _as_signal(name: str, x: ArrayLike) -> NDArray[np.float64]:
    arr = np.asarray(x, dtype=float)
    if arr.size == 0:
        raise AnalysisError(f"{name} is empty")
    bad = ~np.isfinite(arr)
    if np.any(bad):
        first = int(np.flatnonzero(bad.reshape(arr.shape[0], -1).any(axis=1))[0])
        raise AnalysisError(
            f"{name} holds {int(np.count_nonzero(bad))} non-finite value(s) (NaN/Inf), the "
            f"first at sample {first}"
        )
    return arr


def h1_frf(
    u: ArrayLike,
    y: ArrayLike,
    fs_Hz: float,
    *,
    nperseg: int | None = None,
    noverlap: int | None = None,
    window: str | tuple[Any, ...] = "hann",
    detrend: str | bool = "constant",
    input_label: str = "u",
    output_labels: Sequence[str] | None = None,
    input_unit: str = "",
    output_units: Sequence[str] | None = None,
    sweep_samples: int | None = None,
) -> Frf:
    """H1 estimate and coherence of one input and one or several outputs (Welch averaging).

    Parameters
    ----------
    u : array_like, shape (n,)
        Excitation (input) samples, taken at ``fs_Hz``.
    y : array_like, shape (n,) or (n, n_out)
        Response samples, time along the first axis, synchronous with ``u``.
    fs_Hz : float
        Sample rate, Hz (8000 for the drive trace).
    nperseg : int, optional
        Samples per Welch segment; default ``n // 8`` (at least 16, at most ``n``), so
        about 15 segments with 50 % overlap are averaged.
    noverlap : int, optional
        Overlap, samples; default ``nperseg // 2``.
    window : str or tuple
        Window passed to :func:`scipy.signal.get_window` (default Hann).
    detrend : str or False
        Segment detrending for :func:`scipy.signal.csd` (default removes the mean).
    input_label, output_labels, input_unit, output_units
        Names and units carried into the :class:`Frf`.
    sweep_samples : int, optional
        The record is several sweeps of this many samples each, taken apart (e.g. forth and
        back while the axis traverses): no Welch segment spans two, and the spectra of all
        sweeps' segments are averaged. Must divide the record and be at least ``nperseg``.

    Returns
    -------
    Frf
        ``H`` = G_uy/G_uu and ``coherence`` = |G_uy|²/(G_uu·G_yy) on the one-sided grid
        ``0..fs/2`` (shape (n_f,) for 1-D ``y``, (n_f, n_out) for 2-D ``y``).

    Raises
    ------
    AnalysisError
        If the lengths differ, a signal holds NaN/Inf, ``fs_Hz`` is not positive and finite,
        the segment parameters are invalid, or the input has no power.

    Notes
    -----
    Welch averaging assumes a stationary excitation. One slow sweep cut into segments is
    not: near a lightly damped mode it biases H1 by a few percent while γ² stays above
    0.99 (2–3 % at ζ = 5 % with 0.5 s Hann segments). Repeat the chirp (several sweeps
    per record, as the paper's shaker test does), add broadband noise, and choose
    ``nperseg`` so the bin spacing ``fs/nperseg`` is well below the half-power bandwidth
    2ζf of the mode. For a periodic excitation whose period is exactly ``nperseg``,
    ``window="boxcar"`` with ``noverlap=0`` is leakage-free.
    """
    if not np.isfinite(fs_Hz) or fs_Hz <= 0:
        raise AnalysisError(f"fs_Hz = {fs_Hz} must be positive and finite")
    uu = _as_signal("u", u)
    yy = _as_signal("y", y)
    if uu.ndim != 1:
        raise AnalysisError(f"u must be 1-D (one input), got shape {uu.shape}")
    if yy.ndim not in (1, 2):
        raise AnalysisError(f"y must be 1-D or 2-D (n, n_out), got shape {yy.shape}")
    n = uu.size
    if yy.shape[0] != n:
        raise AnalysisError(f"u has {n} samples but y has {yy.shape[0]}")
    if nperseg is None:
        nperseg = min(n, max(16, n // 8))
    if not 2 <= nperseg <= n:
        raise AnalysisError(f"nperseg = {nperseg} must be in [2, {n}] (the signal length)")
    if noverlap is None:
        noverlap = nperseg // 2
    if not 0 <= noverlap < nperseg:
        raise AnalysisError(f"noverlap = {noverlap} must be in [0, nperseg = {nperseg})")
    if np.ptp(uu) == 0.0:
        raise AnalysisError("u is constant: the input has no power, H1 is undefined")

    y2 = yy if yy.ndim == 2 else yy[:, None]
    kw: dict[str, Any] = {
        "fs": fs_Hz, "window": window, "nperseg": nperseg, "noverlap": noverlap, "detrend": detrend
    }
    m = n if sweep_samples is None else int(sweep_samples)
    if not nperseg <= m <= n or n % m:
        raise AnalysisError(f"sweep_samples = {sweep_samples!r} must divide the {n} samples "
                            f"into sweeps of at least nperseg = {nperseg}")
    Puu = Puy = Pyy = None
    for k in range(0, n, m):  # equal sweeps: the mean of their Welch averages is theirs
        f, puu_k = signal.welch(uu[k:k + m], **kw)
        # csd(x, y) = conj(X)·Y averaged: that is G_uy, the numerator of H1.
        _, puy_k = signal.csd(uu[None, k:k + m], y2.T[:, k:k + m], axis=-1, **kw)
        _, pyy_k = signal.welch(y2.T[:, k:k + m], axis=-1, **kw)
        Puu = puu_k if Puu is None else Puu + puu_k
        Puy = puy_k if Puy is None else Puy + puy_k
        Pyy = pyy_k if Pyy is None else Pyy + pyy_k
    assert Puu is not None and Puy is not None and Pyy is not None
    Puy = Puy.T
    Pyy = Pyy.T
    if np.max(Puu) <= 0.0:
        raise AnalysisError("u has no power after detrending; H1 is undefined")
    # Bins with zero input power (e.g. DC after detrending) are NaN, not a silent 0.
    puu = Puu[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):
        H = np.where(puu > 0, Puy / np.where(puu > 0, puu, 1.0), np.nan + 0j)
        den = puu * Pyy
        coh = np.where(den > 0, np.abs(Puy) ** 2 / np.where(den > 0, den, 1.0), 0.0)
    coh = np.clip(coh, 0.0, 1.0)
    if yy.ndim == 1:
        H = H[:, 0]
        coh = coh[:, 0]
    n_out = 1 if yy.ndim == 1 else yy.shape[1]
    return Frf(
        f,
        H,
        coh,
        input_label,
        tuple(output_labels) if output_labels is not None else (),
        input_unit,
        tuple(output_units) if output_units is not None else ("",) * n_out,
    )


def zoh_aligned(frf: Frf, tick_s: float) -> Frf:
    """The FRF of a held input against a response sampled at the end of each tick, as the
    continuous system's FRF.

    An input sample k held over tick k and the response sampled at its end relate as
    ``G·H_zoh·e^{jωT} = G·(e^{jωT} − 1)/(jωT)``: half a tick of apparent advance (a fit
    would give a negative pure delay, −T/2 = −62.5 µs at 8 kHz) and the hold's magnitude
    droop. That factor is divided out here.

    Parameters
    ----------
    frf : Frf
        The measured FRF (one or several outputs).
    tick_s : float
        The sample period T, s.
    """
    jwT = 2j * np.pi * frf.f_Hz * tick_s
    with np.errstate(invalid="ignore", divide="ignore"):
        factor = np.where(jwT == 0, 1.0, (np.exp(jwT) - 1.0) / np.where(jwT == 0, 1.0, jwT))
    H = np.asarray(frf.H)
    return replace(frf, H=H / (factor if H.ndim == 1 else factor[:, None]))


def frf_from_model(
    sys: ct.LTI,
    f_Hz: ArrayLike,
    *,
    input_label: str = "u",
    output_labels: Sequence[str] | None = None,
    input_unit: str = "",
    output_units: Sequence[str] | None = None,
) -> Frf:
    """Evaluate a python-control LTI system on a frequency grid.

    Parameters
    ----------
    sys : control.LTI
        A single-input system (``TransferFunction`` or ``StateSpace``), continuous
        (evaluated at s = j2πf) or discrete (evaluated at z = exp(j2πf·dt)).
    f_Hz : array_like
        Frequencies, Hz, strictly increasing and positive; below Nyquist for a discrete
        system.
    input_label, output_labels, input_unit, output_units
        Names and units; the output labels default to the system's output names.

    Returns
    -------
    Frf
        Model FRF without coherence; ``H`` is 1-D for one output, (n_f, n_out) otherwise.

    Raises
    ------
    AnalysisError
        If the system has several inputs, the grid is invalid, or a frequency of a discrete
        system is above its Nyquist frequency.
    """
    f = np.asarray(f_Hz, dtype=float)
    if f.ndim != 1 or f.size == 0 or not np.all(np.isfinite(f)) or np.any(f < 0):
        raise AnalysisError("f_Hz must be a non-empty 1-D array of finite frequencies >= 0")
    if sys.ninputs != 1:
        raise AnalysisError(f"frf_from_model needs a single-input system, got {sys.ninputs}")
    if ct.isdtime(sys, strict=True):
        dt = float(sys.dt) if sys.dt is not True else 1.0
        f_nyq = 0.5 / dt
        if f[-1] > f_nyq * (1.0 + 1e-12):
            raise AnalysisError(
                f"frequency {f[-1]} Hz is above the Nyquist frequency {f_nyq} Hz of the "
                f"discrete system (dt = {dt} s)"
            )
        x = np.exp(1j * 2.0 * np.pi * f * dt)
    else:
        x = 1j * 2.0 * np.pi * f
    resp = np.asarray(sys(x, squeeze=False))  # shape (n_out, 1, n_f)
    H = resp[:, 0, :].T
    if sys.noutputs == 1:
        H = H[:, 0]
    if output_labels is None:
        names = getattr(sys, "output_labels", None)
        output_labels = tuple(names) if names else ()
    return Frf(
        f,
        H,
        None,
        input_label,
        tuple(output_labels),
        input_unit,
        tuple(output_units) if output_units is not None else ("",) * sys.noutputs,
    )
