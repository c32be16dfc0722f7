"""Modes of a fitted FRF: a complex-conjugate root pair as ω_n (rad/s) and ζ.

A root ``p = −ζ·ω_n ± j·ω_n·√(1 − ζ²)``; :func:`modes_from_roots` picks the modes among the
poles or zeros of a fit. Both fits of :mod:`cosim.analysis.modal` report their modes as
:class:`Mode`, and so do the analytic models (``cosim.analysis.*_model``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from cosim.errors import AnalysisError


@dataclass(frozen=True)
class Mode:
    """One mode (a complex-conjugate root pair) of a fitted FRF.

    Attributes
    ----------
    wn_rad_s : float
        Undamped natural frequency ω_n = |p|, rad/s.
    zeta : float
        Damping ratio ζ = −Re(p)/|p| (negative for an unstable root).
    modal_stiffness_N_per_m : float or None
        Modal stiffness k_r = ω_n²·m_r at the measurement point (compliance fits only).
    modal_mass_kg : float or None
        Modal mass m_r = 1/A_r from the modal constant A_r (compliance fits only).
    """

    wn_rad_s: float
    zeta: float
    modal_stiffness_N_per_m: float | None = None
    modal_mass_kg: float | None = None

    @property
    def f_Hz(self) -> float:
        """Undamped natural frequency ω_n/2π, Hz."""
        return self.wn_rad_s / (2.0 * np.pi)

    @property
    def damped_f_Hz(self) -> float:
        """Damped natural frequency ω_n·√(1 − ζ²)/2π, Hz (0 for ζ >= 1)."""
        return self.f_Hz * float(np.sqrt(max(0.0, 1.0 - self.zeta**2)))

    @property
    def root(self) -> complex:
        """The root with positive imaginary part, rad/s."""
        return complex(
            -self.zeta * self.wn_rad_s,
            self.wn_rad_s * np.sqrt(max(0.0, 1.0 - self.zeta**2)),
        )

    @classmethod
    def from_root(cls, root: complex) -> Mode:
        """The mode of one root of a complex pair (either sign of the imaginary part)."""
        wn = abs(root)
        if wn == 0.0 or not np.isfinite(wn):
            raise AnalysisError(f"root {root} has no natural frequency")
        return cls(float(wn), float(-root.real / wn))


def modes_from_roots(roots: ArrayLike, *, imag_tol: float = 1e-9) -> list[Mode]:
    """The modes (complex-conjugate pairs) among polynomial roots, sorted by ω_n.

    Parameters
    ----------
    roots : array_like of complex
        Poles or zeros, rad/s (continuous time). Real roots are not modes and are skipped.
    imag_tol : float
        A root counts as complex when ``|Im p| > imag_tol·|p|``.

    Returns
    -------
    list of Mode
        One entry per pair (the root with positive imaginary part), ascending ω_n.
    """
    r = np.atleast_1d(np.asarray(roots, dtype=complex))
    out = [Mode.from_root(complex(p)) for p in r if p.imag > imag_tol * abs(p) and np.isfinite(p)]
    return sorted(out, key=lambda m: m.wn_rad_s)
