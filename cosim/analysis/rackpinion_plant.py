"""Linear plant of the rack-and-pinion master–slave axis (docs/physics.md §2).

The FMU ``fmus/rackpinion`` without backlash, or with every pinion engaged. Two motors
(angles θ1, θ2) drive one carriage (x_c) through mesh springs at the rack,
``F_i = k_i·(r·θ_i − x_c) + c_i·(r·θ̇_i − ẋ_c)`` with ``c_i = 2·ζ_mesh·√(k_i·J_i/r²)``,
``J_i·θ̈_i = T_i − r·F_i``. The structure on the carriage is a floating-frame modal table
(mass m_j, stiffness k_j, damping ratio ζ_j, participation φ_tip at the tool tip and φ_car
at the carriage)::

    m_j q̈_j + c_j q̇_j + k_j q_j = φ_tip,j F_tool − φ_car,j m_j ẍ_c
    m_c ẍ_c = F_1 + F_2 − b ẋ_c + (1 − Σ φ_car,j φ_tip,j) F_tool + Σ φ_car,j (c_j q̇_j + k_j q_j)
    x_tool = x_c + Σ φ_tip,j q_j

The defaults reproduce Table 2 of the paper: the ram (448 kg on 20.94 N/µm, ζ 2.23 %,
driven by the carriage) and the 32 Hz mode (1000 kg, ζ 3 %, at the tool tip only).
:mod:`cosim.analysis.rackpinion_model` closes the loops around it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray

from cosim.errors import AnalysisError

__all__ = [
    "DEFAULT_MODES",
    "MAX_MODES",
    "PLANT_INPUTS",
    "PLANT_OUTPUTS",
    "ModeRow",
    "RackPinionParameters",
    "frequency_grid",
    "plant_frf",
    "plant_ss",
]

#: Rows of the FMU's modal table (mode1_* .. mode8_*).
MAX_MODES = 8
#: Inputs of :func:`plant_ss` (N m, N m, N).
PLANT_INPUTS: tuple[str, ...] = ("T_m1", "T_m2", "F_tool")
#: Outputs of :func:`plant_ss`, named as the FMU's outputs (x_scale: unquantised).
PLANT_OUTPUTS: tuple[str, ...] = (
    "theta_m1", "omega_m1", "theta_m2", "omega_m2", "x_carriage", "v_carriage", "a_carriage",
    "x_scale", "x_tool", "v_tool", "a_tool", "F_mesh1", "F_mesh2",
)  # fmt: skip


@dataclass(frozen=True)
class ModeRow:
    """One row of the modal table (see the module docstring).

    Attributes
    ----------
    m : float
        Modal mass, kg (normalised at the tool tip for the paper's tables).
    k : float
        Modal stiffness, N/m.
    zeta : float
        Damping ratio (c = 2·ζ·√(k·m)).
    phi_tip : float
        Participation at the tool tip (mode shape value there).
    phi_carriage : float
        Participation at the carriage (base-excitation factor L/m): 1 for a ram driven by
        the carriage, 0 for a mode seen at the tool tip only.
    """

    m: float
    k: float
    zeta: float
    phi_tip: float = 1.0
    phi_carriage: float = 0.0

    @property
    def f_Hz(self) -> float:
        """Natural frequency of the row on a fixed base, √(k/m)/2π, Hz."""
        return float(np.sqrt(self.k / self.m) / (2.0 * np.pi))

    @property
    def c(self) -> float:
        """Modal damping 2·ζ·√(k·m), N s/m."""
        return float(2.0 * self.zeta * np.sqrt(self.k * self.m))


#: docs/physics.md §2: the ram driven by the carriage, and the 32 Hz mode at the tool tip only.
DEFAULT_MODES: tuple[ModeRow, ...] = (
    ModeRow(448.0, 20.94e6, 0.0223, 1.0, 1.0),
    ModeRow(1000.0, 1000.0 * (2.0 * np.pi * 32.0) ** 2, 0.03, 1.0, 0.0),
)


@dataclass(frozen=True)
class RackPinionParameters:
    """Plant parameters (defaults: docs/physics.md §2, "A plant that reproduces Table 2").

    Attributes
    ----------
    J_m1, J_m2 : float
        Motor inertias, kg m² (0.0025 each: 625 kg at the rack).
    r_pinion : float
        Rack travel per motor radian, m/rad (2 mm/rad, rack and gearbox lumped).
    k_mesh1, k_mesh2 : float
        Mesh and gearbox stiffness of each pinion at the rack, N/m (30 and 28.5 N/µm).
    zeta_mesh : float
        Mesh damping ratio; ``c_i = 2·ζ·√(k_i·J_i/r²)``.
    m_carriage : float
        Translating mass not carried by the modes, kg.
    b_guide : float
        Guideway viscous damping, N s/m.
    modes : tuple of ModeRow
        The modal table (at most :data:`MAX_MODES` rows).
    backlash1, backlash2 : float
        Dead-zone width of each pinion, m. The linear model holds with every pinion
        engaged: without backlash, or preloaded (see
        :func:`cosim.analysis.rackpinion_model.closed_loop_frf`).
    """

    J_m1: float = 0.0025
    J_m2: float = 0.0025
    r_pinion: float = 0.002
    k_mesh1: float = 30.0e6
    k_mesh2: float = 28.5e6
    zeta_mesh: float = 0.02
    m_carriage: float = 6400.0
    b_guide: float = 1.0e5
    modes: tuple[ModeRow, ...] = DEFAULT_MODES
    backlash1: float = 0.0
    backlash2: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "modes":
                continue
            value = getattr(self, f.name)
            if not np.isfinite(value):
                raise AnalysisError(f"{f.name} = {value} must be finite")
            positive = f.name in ("J_m1", "J_m2", "r_pinion", "k_mesh1", "k_mesh2",
                                  "m_carriage")  # fmt: skip
            if positive and value <= 0:
                raise AnalysisError(f"{f.name} = {value} must be > 0")
            if not positive and value < 0:
                raise AnalysisError(f"{f.name} = {value} must be >= 0")
        if len(self.modes) > MAX_MODES:
            raise AnalysisError(f"{len(self.modes)} modes; the table holds {MAX_MODES}")
        for j, row in enumerate(self.modes, start=1):
            vals = (row.m, row.k, row.zeta, row.phi_tip, row.phi_carriage)
            if not all(np.isfinite(v) for v in vals):
                raise AnalysisError(f"mode {j} = {row} has a non-finite value")
            if row.m <= 0 or row.k <= 0 or row.zeta < 0:
                raise AnalysisError(f"mode {j}: m = {row.m}, k = {row.k} must be > 0 and "
                                    f"zeta = {row.zeta} >= 0")  # fmt: skip

    @property
    def c_mesh1(self) -> float:
        """Mesh damping of pinion 1, N s/m."""
        return float(2.0 * self.zeta_mesh * np.sqrt(self.k_mesh1 * self.J_m1) / self.r_pinion)

    @property
    def c_mesh2(self) -> float:
        """Mesh damping of pinion 2, N s/m."""
        return float(2.0 * self.zeta_mesh * np.sqrt(self.k_mesh2 * self.J_m2) / self.r_pinion)

    def fmu_parameters(self) -> dict[str, float | int]:
        """The same plant as the FMU's parameter names (``n_modes``, ``mode<j>_*``...)."""
        out: dict[str, float | int] = {
            "J_m1": self.J_m1, "J_m2": self.J_m2, "r_pinion": self.r_pinion,
            "k_mesh1": self.k_mesh1, "k_mesh2": self.k_mesh2, "zeta_mesh": self.zeta_mesh,
            "m_carriage": self.m_carriage, "b_guide": self.b_guide,
            "backlash1": self.backlash1, "backlash2": self.backlash2,
            "n_modes": len(self.modes),
        }  # fmt: skip
        for j, row in enumerate(self.modes, start=1):
            out[f"mode{j}_m"] = row.m
            out[f"mode{j}_k"] = row.k
            out[f"mode{j}_zeta"] = row.zeta
            out[f"mode{j}_phi_tip"] = row.phi_tip
            out[f"mode{j}_phi_carriage"] = row.phi_carriage
        return out


_DEFAULT_PLANT = RackPinionParameters()


def _plant_matrices(
    p: RackPinionParameters,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """A, B, C, D of the linear plant; states [θ1, ω1, θ2, ω2, x_c, v_c, q_j, q̇_j...]."""
    nm = len(p.modes)
    n = 6 + 2 * nm
    r = p.r_pinion
    # every quantity as (row over states, row over inputs)
    zx, zu = np.zeros(n), np.zeros(3)

    def mesh(i: int, k: float, c: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        row = zx.copy()
        row[2 * i] += k * r  # r θ_i
        row[2 * i + 1] += c * r
        row[4] -= k
        row[5] -= c
        return row, zu.copy()

    F1 = mesh(0, p.k_mesh1, p.c_mesh1)
    F2 = mesh(1, p.k_mesh2, p.c_mesh2)
    fc_x = F1[0] + F2[0]
    fc_x[5] -= p.b_guide
    fc_u = zu.copy()
    fc_u[2] = 1.0 - sum(m.phi_carriage * m.phi_tip for m in p.modes)
    for j, m in enumerate(p.modes):
        fc_x[6 + 2 * j] += m.phi_carriage * m.k
        fc_x[7 + 2 * j] += m.phi_carriage * m.c
    ac_x, ac_u = fc_x / p.m_carriage, fc_u / p.m_carriage
    A = np.zeros((n, n))
    B = np.zeros((n, 3))
    A[0, 1] = A[2, 3] = A[4, 5] = 1.0
    A[1] = -r * F1[0] / p.J_m1
    B[1, 0] = 1.0 / p.J_m1
    A[3] = -r * F2[0] / p.J_m2
    B[3, 1] = 1.0 / p.J_m2
    A[5], B[5] = ac_x, ac_u
    for j, m in enumerate(p.modes):
        i = 6 + 2 * j
        A[i, i + 1] = 1.0
        A[i + 1] = -m.phi_carriage * ac_x
        A[i + 1, i] -= m.k / m.m
        A[i + 1, i + 1] -= m.c / m.m
        B[i + 1] = -m.phi_carriage * ac_u
        B[i + 1, 2] += m.phi_tip / m.m
    def state(i: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        row = zx.copy()
        row[i] = 1.0
        return row, zu.copy()

    x_tool, v_tool = state(4), state(5)
    a_tool = (ac_x.copy(), ac_u.copy())
    for j, m in enumerate(p.modes):
        i = 6 + 2 * j
        x_tool[0][i] += m.phi_tip
        v_tool[0][i + 1] += m.phi_tip
        a_tool = (a_tool[0] + m.phi_tip * A[i + 1], a_tool[1] + m.phi_tip * B[i + 1])
    rows = [state(0), state(1), state(2), state(3), state(4), state(5), (ac_x, ac_u),
            state(4), x_tool, v_tool, a_tool, F1, F2]  # fmt: skip
    C = np.array([r_[0] for r_ in rows])
    D = np.array([r_[1] for r_ in rows])
    return A, B, C, D


def _state_names(p: RackPinionParameters) -> list[str]:
    names = ["theta_m1", "omega_m1", "theta_m2", "omega_m2", "x_carriage", "v_carriage"]
    for j in range(1, len(p.modes) + 1):
        names += [f"q{j}", f"dq{j}"]
    return names


def plant_ss(p: RackPinionParameters = _DEFAULT_PLANT) -> ct.StateSpace:
    """The continuous linear plant, inputs :data:`PLANT_INPUTS`, outputs :data:`PLANT_OUTPUTS`.

    States ``theta_m1, omega_m1, theta_m2, omega_m2, x_carriage, v_carriage`` and
    ``q<j>, dq<j>`` per mode (rad, rad/s, m, m/s). Its eigenvalues are a double rigid-body
    pole at 0 (the angles and x_c are not tied to ground but through b) and the modes.
    """
    A, B, C, D = _plant_matrices(p)
    return ct.ss(A, B, C, D, inputs=list(PLANT_INPUTS), outputs=list(PLANT_OUTPUTS),
                 states=_state_names(p), name="rackpinion")  # fmt: skip


def frequency_grid(f_Hz: ArrayLike) -> NDArray[np.float64]:
    """``f_Hz`` as a 1-D float array, checked: non-empty, finite, every frequency > 0 Hz.

    Raises
    ------
    AnalysisError
        If the grid is empty, not 1-D, or holds a frequency that is not finite and > 0.
    """
    f = np.atleast_1d(np.asarray(f_Hz, dtype=float))
    if f.ndim != 1 or f.size == 0 or not np.all(np.isfinite(f)) or np.any(f <= 0):
        raise AnalysisError("f_Hz must be a non-empty 1-D array of finite frequencies > 0 Hz")
    return f


def plant_frf(p: RackPinionParameters, f_Hz: ArrayLike) -> NDArray[np.complex128]:
    """Plant FRF matrix ``C (jωI − A)⁻¹ B + D``.

    Returns
    -------
    ndarray of complex, shape (n_f, 13, 3)
        Outputs :data:`PLANT_OUTPUTS` per input :data:`PLANT_INPUTS`, SI units.
    """
    f = frequency_grid(f_Hz)
    A, B, C, D = _plant_matrices(p)
    s = 1j * 2.0 * np.pi * f
    n = A.shape[0]
    X = np.linalg.solve(s[:, None, None] * np.eye(n) - A, np.broadcast_to(B, (f.size, *B.shape)))
    return np.asarray(C @ X + D, dtype=complex)
