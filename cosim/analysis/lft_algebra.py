"""The lower linear fractional transformation, batched over frequency.

A generalised plant ``P`` maps ``[w; u]`` to ``[z; y]``; the controller closes ``u = K·y``
and the closed loop from ``w`` to ``z`` is the lower LFT (the paper's eq. 3)::

    F_l(P, K) = P11 + P12·K·(I − P22·K)⁻¹·P21

:func:`lower_lft` evaluates it per frequency and refuses a loop that is not well posed;
:func:`zoh_factor` is the frequency response of a sample-and-hold, which the sampled
controllers' blocks are built with.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cosim.errors import AnalysisError

__all__ = ["first_singular_index", "lower_lft", "zoh_factor"]

#: Condition number above which a matrix counts as singular.
SINGULAR_CONDITION = 1e14


def first_singular_index(A: NDArray[np.complex128]) -> int:
    """Index of the first matrix of a batch ``A`` (shape (n, m, m)) that is singular.

    A matrix counts as singular when its condition number is not finite or above
    :data:`SINGULAR_CONDITION`.

    Returns
    -------
    int
        The index, or -1 when every matrix is regular.
    """
    with np.errstate(all="ignore"):
        cond = np.linalg.cond(A)
    bad = np.flatnonzero(~np.isfinite(cond) | (cond > SINGULAR_CONDITION))
    return int(bad[0]) if bad.size else -1


def zoh_factor(f_Hz: NDArray[np.float64], T_s: float) -> NDArray[np.complex128]:
    """Zero-order hold over ``T_s``: ``(1 − e^{−jωT})/(jωT)`` at ``f_Hz`` (1 at DC).

    Parameters
    ----------
    f_Hz : ndarray
        Frequencies, Hz.
    T_s : float
        Hold time, s.

    Returns
    -------
    ndarray of complex, the shape of ``f_Hz``
    """
    x = 1j * 2.0 * np.pi * np.asarray(f_Hz, dtype=float) * T_s
    out = np.ones_like(x)
    nz = x != 0
    out[nz] = (1.0 - np.exp(-x[nz])) / x[nz]
    return out


def lower_lft(P: ArrayLike, K: ArrayLike, n_u: int, n_y: int) -> NDArray[np.complex128]:
    """Lower LFT ``F_l(P, K) = P11 + P12·K·(I − P22·K)⁻¹·P21``, batched over frequency.

    ``P`` maps ``[w; u]`` to ``[z; y]`` with the controlled inputs ``u`` in its last
    ``n_u`` columns and the measured outputs ``y`` in its last ``n_y`` rows; the controller
    closes ``u = K·y``.

    Parameters
    ----------
    P : array_like of complex, shape (n_f, n_z + n_y, n_w + n_u)
        Generalised plant per frequency.
    K : array_like of complex, shape (n_f, n_u, n_y) or (n_u, n_y)
        Controller per frequency (or constant).
    n_u, n_y : int
        Number of controlled inputs and measured outputs (> 0).

    Returns
    -------
    ndarray of complex, shape (n_f, n_z, n_w)
        The closed loop from ``w`` to ``z``.

    Raises
    ------
    AnalysisError
        If the shapes do not fit, or ``I − P22·K`` is singular at some frequency (the
        loop is not well posed there; the message gives the frequency index).
    """
    P_ = np.asarray(P, dtype=complex)
    K_ = np.asarray(K, dtype=complex)
    if P_.ndim != 3:
        raise AnalysisError(f"P must have shape (n_f, n_out, n_in), got {P_.shape}")
    nf, n_out, n_in = P_.shape
    if not (0 < n_u < n_in + 1 and 0 < n_y < n_out + 1):
        raise AnalysisError(
            f"n_u = {n_u}, n_y = {n_y} do not fit P of {n_out} outputs x {n_in} inputs"
        )
    if K_.ndim == 2:
        K_ = np.broadcast_to(K_, (nf, *K_.shape))
    if K_.shape != (nf, n_u, n_y):
        raise AnalysisError(f"K has shape {K_.shape}; expected ({nf}, {n_u}, {n_y})")
    nz, nw = n_out - n_y, n_in - n_u
    P11, P12 = P_[:, :nz, :nw], P_[:, :nz, nw:]
    P21, P22 = P_[:, nz:, :nw], P_[:, nz:, nw:]
    A = np.eye(n_y) - P22 @ K_
    bad = first_singular_index(A)
    if bad >= 0:
        raise AnalysisError(f"I − P22·K is singular at frequency index {bad}: the loop is "
                            "not well posed there")  # fmt: skip
    return np.asarray(P11 + P12 @ K_ @ np.linalg.solve(A, P21), dtype=complex)
