"""Modal parameters from measured FRFs: rational fits with delay, and modal (residue) fits.

Two fits are offered; this module re-exports them, and the modal parameters they give,
from the modules that hold them:

* :func:`fit_rational` (:mod:`cosim.analysis.rational_fit`) fits a continuous-time rational
  model with an optional rigid-body integrator and a pure delay,
  ``H(s) = K·Π(s − z_i)/Π(s − p_j)·s^(−integrator)·exp(−s·τ)``; the delay absorbs the
  zero-order hold and the sampling delay of a 125 µs drive tick.
* :mod:`cosim.analysis.mode_extraction` turns such a fit into modes:
  :func:`two_inertia_modes`, :func:`dominant_mode`, and the fit-and-extract shortcuts
  :func:`fit_two_inertia` and :func:`fit_dominant_mode`; :func:`peak_attenuation_dB`
  compares two FRF peaks.
* :func:`fit_modes` (:mod:`cosim.analysis.modal_fit`) fits ``n`` modes in pole-residue
  form to a compliance FRF (or a mobility/accelerance FRF converted to compliance), with
  residual terms for the modes outside the band, and further pole pairs for what else
  shapes the FRF (servo modes), their number chosen from a stabilisation diagram; it
  returns modal stiffness and modal mass at the measurement point.
* :func:`stabilisation_diagram` (:mod:`cosim.analysis.stabilisation`) gives the poles of
  vector fits of rising order, each marked stable in f and ζ against the previous order
  (drawn by :mod:`cosim.modal_plots`).

Both weight the points of the band alike (:mod:`cosim.analysis.fit_points`). Modes are
reported as ω_n (rad/s) and ζ (:class:`Mode`, :mod:`cosim.analysis.modes`): a root
``p = −ζ·ω_n ± j·ω_n·√(1 − ζ²)``.
"""

from __future__ import annotations

from cosim.analysis.fit_points import Weights
from cosim.analysis.modal_fit import FrfKind, ModalFit, fit_modes
from cosim.analysis.mode_extraction import (
    dominant_mode,
    fit_dominant_mode,
    fit_two_inertia,
    peak_attenuation_dB,
    two_inertia_modes,
)
from cosim.analysis.modes import Mode, modes_from_roots
from cosim.analysis.rational_fit import RationalFit, fit_rational
from cosim.analysis.stabilisation import StabilisationDiagram, stabilisation_diagram

__all__ = [
    "FrfKind",
    "ModalFit",
    "Mode",
    "RationalFit",
    "StabilisationDiagram",
    "Weights",
    "dominant_mode",
    "fit_dominant_mode",
    "fit_modes",
    "fit_rational",
    "fit_two_inertia",
    "modes_from_roots",
    "peak_attenuation_dB",
    "stabilisation_diagram",
    "two_inertia_modes",
]
