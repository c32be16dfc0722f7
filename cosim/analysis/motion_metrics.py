"""Figures of merit of a point-to-point move: following error, settling time, overshoot.

All functions take sampled signals on a common time grid (s) and positions in one unit
(normally m). Non-finite samples of the actual position are never treated as "good": a
NaN counts as outside every tolerance, so a run that blew up cannot look settled.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cosim.errors import AnalysisError

__all__ = ["max_following_error", "overshoot", "peak_error", "settling_time"]


def _series(name: str, x: ArrayLike, n: int | None = None) -> NDArray[np.float64]:
    arr = np.asarray(x, dtype=float)
    if arr.ndim != 1 or arr.size == 0:
        raise AnalysisError(f"{name} must be a non-empty 1-D array, got shape {arr.shape}")
    if n is not None and arr.size != n:
        raise AnalysisError(f"{name} has {arr.size} samples, expected {n}")
    return arr


def _time(t: ArrayLike) -> NDArray[np.float64]:
    tt = _series("t", t)
    if not np.all(np.isfinite(tt)):
        raise AnalysisError("t holds a non-finite time")
    if np.any(np.diff(tt) <= 0):
        raise AnalysisError("t must be strictly increasing")
    return tt


def max_following_error(
    t: ArrayLike,
    demand: ArrayLike,
    actual: ArrayLike,
    *,
    window_s: tuple[float, float] | None = None,
) -> float:
    """Largest |demand − actual| (the CNC's following error), in the unit of the inputs.

    Parameters
    ----------
    t : array_like
        Sample times, s, strictly increasing.
    demand, actual : array_like
        Demanded and actual position on ``t``.
    window_s : (float, float), optional
        Only samples with ``window_s[0] <= t <= window_s[1]`` count.

    Returns
    -------
    float
        Maximum absolute error; ``inf`` if any sample in the window is NaN or infinite.

    Raises
    ------
    AnalysisError
        If the arrays differ in length, ``t`` is not increasing, or the window holds no
        sample.
    """
    tt = _time(t)
    d = _series("demand", demand, tt.size)
    a = _series("actual", actual, tt.size)
    return peak_error(tt, d - a, window_s=window_s)


def peak_error(
    t: ArrayLike,
    error: ArrayLike,
    *,
    window_s: tuple[float, float] | None = None,
) -> float:
    """Largest |error| of an error signal already formed (e.g. the recorded following
    error, or the press brake's parallelism deviation), in its unit.

    Parameters
    ----------
    t : array_like
        Sample times, s, strictly increasing.
    error : array_like
        The error on ``t``.
    window_s : (float, float), optional
        Only samples with ``window_s[0] <= t <= window_s[1]`` count.

    Returns
    -------
    float
        Maximum absolute error; ``inf`` if any sample in the window is NaN or infinite.

    Raises
    ------
    AnalysisError
        If the lengths differ, ``t`` is not increasing, or the window holds no sample.
    """
    tt = _time(t)
    e = _series("error", error, tt.size)
    sel = np.ones(tt.size, dtype=bool)
    if window_s is not None:
        sel = (tt >= window_s[0]) & (tt <= window_s[1])
        if not np.any(sel):
            raise AnalysisError(f"window {window_s} s holds no sample of t")
    err = np.abs(e[sel])
    if not np.all(np.isfinite(err)):
        return float("inf")
    return float(np.max(err))


def settling_time(
    t: ArrayLike,
    actual: ArrayLike,
    target: float,
    tol: float,
    t_move_end: float,
) -> float:
    """Time after the end of the demand profile until the error stays within ``tol``.

    The axis is settled at the first sample ``t_i >= t_move_end`` from which every later
    sample satisfies ``|actual − target| <= tol``; the result is ``t_i − t_move_end``
    (0 if it is within the band from the end of the move on). Resolution is one sample.

    Parameters
    ----------
    t : array_like
        Sample times, s, strictly increasing.
    actual : array_like
        Actual position on ``t``.
    target : float
        Final position.
    tol : float
        Half-width of the settling band (> 0), same unit as ``actual``.
    t_move_end : float
        End time of the demand profile, s; must lie within ``t``.

    Returns
    -------
    float
        Settling time, s; ``inf`` if the last sample is outside the band (or NaN/Inf),
        i.e. the axis has not settled within the record.

    Raises
    ------
    AnalysisError
        If ``tol`` or ``target`` is invalid, the lengths differ, or ``t_move_end`` lies
        after the last sample.
    """
    tt = _time(t)
    a = _series("actual", actual, tt.size)
    if not np.isfinite(tol) or tol <= 0:
        raise AnalysisError(f"tol = {tol} must be positive and finite")
    if not np.isfinite(target):
        raise AnalysisError(f"target = {target} must be finite")
    if not np.isfinite(t_move_end) or t_move_end > tt[-1]:
        raise AnalysisError(
            f"t_move_end = {t_move_end} s must be finite and <= the last sample {tt[-1]} s"
        )
    i0 = int(np.searchsorted(tt, t_move_end, side="left"))
    err = np.abs(a[i0:] - target)
    outside = ~(err <= tol)  # NaN compares False, so it counts as outside
    if outside[-1]:
        return float("inf")
    if not np.any(outside):
        return 0.0
    last_out = int(np.flatnonzero(outside)[-1])
    return float(tt[i0 + last_out + 1] - t_move_end)


def overshoot(actual: ArrayLike, start: float, target: float) -> float:
    """Largest excursion beyond ``target`` in the direction of the move (>= 0).

    Parameters
    ----------
    actual : array_like
        Actual position samples.
    start, target : float
        Start and end of the move; they must differ.

    Returns
    -------
    float
        ``max(sign·(actual − target), 0)`` with ``sign`` the move direction, in the unit
        of ``actual``; ``inf`` if a sample is NaN or infinite.

    Raises
    ------
    AnalysisError
        If ``start == target`` (no direction) or either is not finite.
    """
    a = _series("actual", actual)
    if not (np.isfinite(start) and np.isfinite(target)):
        raise AnalysisError(f"start = {start} and target = {target} must be finite")
    if start == target:
        raise AnalysisError(f"start = target = {target}: a zero move has no overshoot")
    if not np.all(np.isfinite(a)):
        return float("inf")
    sign = 1.0 if target > start else -1.0
    return float(max(0.0, np.max(sign * (a - target))))
