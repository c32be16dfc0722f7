"""Linearised hydraulics of the press-brake cylinders (docs/physics.md §3): formulas and models.

The press-brake FMU (``fmus/pressbrake``) integrates the nonlinear model; this module holds
the closed-form figures it must reproduce and a python-control small-signal model of one
side, so tests and the commissioning report compare measurement against formula:

* hydraulic natural frequency of the differential cylinder (oil columns on both sides of
  the piston in parallel, each of stiffness β·A²/V)::

      ω_h = √(β·(A_A²/V_A + A_B²/V_B)/m),   V_A = V0_A + A_A·y,  V_B = V0_B + A_B·(L − y)

  (521 rad/s, 82.9 Hz at mid-stroke; minimum 81 Hz at y = 157 mm), and the symmetric
  textbook form ``√(4·β·A_A²/(V_t·m))`` with ``V_t = V_A + V_B`` (689 rad/s, 109.7 Hz);
* force capacity ``p_s·A_A`` (659.7 kN at 210 bar) and the stall force with the rod side at
  tank, ``p_s·A_A − p_T·A_B`` (655 kN; 589 kN at −10 % supply);
* the symmetric-valve no-load speed ``K·√(p_s/2)/A_A`` (69.6 mm/s) and the exact
  steady-state speed of this differential cylinder with its real loads
  (:func:`steady_speed`);
* :func:`linearise`: one side about an operating point (spool, chambers, piston), with the
  valve coefficients K_q = ∂Q/∂x_v and K_c = −∂Q/∂p taken from the same orifice and
  counterbalance-valve laws as the FMU.

Pressures are gauge, Pa; y is measured downwards from the top of the stroke, m; the mass
``m_side`` is the ram mass carried by each cylinder, kg. Defaults come from the FMU's
variable table, the single source of truth (:meth:`PressBrakeParameters.defaults`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from functools import lru_cache
from typing import Any

import control as ct
import numpy as np
from numpy.typing import NDArray
from scipy import optimize

from cosim.analysis.modal import Mode, modes_from_roots
from cosim.errors import AnalysisError
from fmus.build import FMUS_DIR

__all__ = [
    "PressBrakeParameters",
    "areas",
    "chamber_volumes",
    "force_capacity",
    "hold_pressures",
    "hydraulic_mode",
    "linearise",
    "minimum_natural_frequency",
    "natural_frequency",
    "natural_frequency_symmetric",
    "no_load_speed_symmetric",
    "position_gain_limit",
    "stall_force",
    "steady_speed",
    "valve_flow_gain",
]

#: The press-brake variable table (defaults of :class:`PressBrakeParameters`).
VARIABLE_TABLE = FMUS_DIR / "pressbrake" / "variables.toml"


@dataclass(frozen=True)
class PressBrakeParameters:
    """Parameters of one press-brake side, named as the FMU's parameters.

    Attributes
    ----------
    p_s, p_T : float
        Supply setting and tank pressure, Pa (gauge).
    beta : float
        Effective bulk modulus, Pa.
    K_valve : float
        Flow gain per metering edge at full opening, m³/(s·√Pa): Q = K·x_v·√Δp.
    f_valve, zeta_valve : float
        Spool natural frequency (Hz) and damping ratio.
    dp_lin : float
        Pressure drop below which the orifice law is linearised, Pa.
    d_bore, d_rod, stroke : float
        Cylinder bore, rod diameter and stroke L, m.
    V0_A, V0_B : float
        Dead volumes, m³.
    C_i : float
        Internal leakage coefficient, m³/(s·Pa).
    m_side : float
        Ram mass carried by each cylinder, kg.
    g : float
        Gravity, m/s² (acts downwards, +y).
    F_c, b_visc, v_s : float
        Coulomb friction (N), viscous friction (N·s/m) and the tanh velocity scale (m/s).
    cbv_enable : bool
        A counterbalance valve sits in the rod-side line.
    cbv_p_crack, cbv_pilot_ratio, cbv_p_band : float
        Counterbalance valve: opens when p_B + ratio·p_A exceeds p_crack (Pa), fully open
        p_band (Pa) later.
    K_cbv : float
        Counterbalance valve flow gain fully open, m³/(s·√Pa).
    """

    p_s: float
    p_T: float
    beta: float
    K_valve: float
    f_valve: float
    zeta_valve: float
    dp_lin: float
    d_bore: float
    d_rod: float
    stroke: float
    V0_A: float
    V0_B: float
    C_i: float
    m_side: float
    g: float
    F_c: float
    b_visc: float
    v_s: float
    cbv_enable: bool
    cbv_p_crack: float
    cbv_pilot_ratio: float
    cbv_p_band: float
    K_cbv: float

    def __post_init__(self) -> None:
        positive = (
            "p_s",
            "beta",
            "K_valve",
            "f_valve",
            "zeta_valve",
            "dp_lin",
            "d_bore",
            "d_rod",
            "stroke",
            "V0_A",
            "V0_B",
            "m_side",
            "v_s",
            "cbv_p_band",
            "K_cbv",
        )
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name == "cbv_enable":
                continue
            if not math.isfinite(value):
                raise AnalysisError(f"{f.name} = {value} must be finite")
            if f.name in positive and value <= 0:
                raise AnalysisError(f"{f.name} = {value} must be > 0")
            if f.name not in positive and f.name != "g" and value < 0:
                raise AnalysisError(f"{f.name} = {value} must be >= 0")
        if self.d_rod >= self.d_bore:
            raise AnalysisError(
                f"d_rod = {self.d_rod} m must be smaller than d_bore = {self.d_bore} m"
            )

    @classmethod
    def defaults(cls, **overrides: Any) -> PressBrakeParameters:
        """The FMU's default parameters (its ``variables.toml``), with ``overrides``.

        Raises
        ------
        AnalysisError
            If an override names no parameter, or a value is out of range.
        """
        known = {f.name for f in fields(cls)}
        unknown = set(overrides) - known
        if unknown:
            raise AnalysisError(f"unknown parameter(s) {sorted(unknown)}; known: {sorted(known)}")
        return replace(_table_defaults(), **overrides)

    @property
    def omega_valve(self) -> float:
        """Spool natural frequency, rad/s."""
        return 2.0 * math.pi * self.f_valve


@lru_cache(maxsize=1)
def _table_defaults() -> PressBrakeParameters:
    # Imported here: fmus is a sibling package needed only for the defaults.
    from fmus.variables import load_table

    table = load_table(VARIABLE_TABLE).by_name()
    values = {f.name: table[f.name].start for f in fields(PressBrakeParameters)}
    return PressBrakeParameters(**values)  # type: ignore[arg-type]


def _p(params: PressBrakeParameters | None) -> PressBrakeParameters:
    return _table_defaults() if params is None else params


def _check_y(p: PressBrakeParameters, y_m: float) -> float:
    if not (0.0 <= y_m <= p.stroke):
        raise AnalysisError(f"y_m = {y_m} m must lie within the stroke [0, {p.stroke}] m")
    return float(y_m)


def areas(params: PressBrakeParameters | None = None) -> tuple[float, float]:
    """Cap-side and rod-side piston areas (A_A, A_B), m²."""
    p = _p(params)
    a_a = math.pi * p.d_bore**2 / 4.0
    return a_a, a_a - math.pi * p.d_rod**2 / 4.0


def chamber_volumes(y_m: float, params: PressBrakeParameters | None = None) -> tuple[float, float]:
    """Chamber volumes (V_A, V_B) at position ``y_m`` (down from the top of stroke), m³.

    Raises
    ------
    AnalysisError
        If ``y_m`` is outside the stroke.
    """
    p = _p(params)
    y = _check_y(p, y_m)
    a_a, a_b = areas(p)
    return p.V0_A + a_a * y, p.V0_B + a_b * (p.stroke - y)


def natural_frequency(y_m: float, params: PressBrakeParameters | None = None) -> float:
    """Hydraulic natural frequency of the differential cylinder, rad/s.

    ω_h = √(β(A_A²/V_A + A_B²/V_B)/m): both oil columns act as springs on the piston
    (docs/physics.md §3; 521 rad/s = 82.9 Hz at mid-stroke with the defaults).

    Parameters
    ----------
    y_m : float
        Piston position, m (0 at the top of stroke).
    params : PressBrakeParameters, optional
        Default: the FMU's defaults.
    """
    p = _p(params)
    a_a, a_b = areas(p)
    v_a, v_b = chamber_volumes(y_m, p)
    return math.sqrt(p.beta * (a_a**2 / v_a + a_b**2 / v_b) / p.m_side)


def natural_frequency_symmetric(
    y_m: float | None = None, params: PressBrakeParameters | None = None
) -> float:
    """The symmetric-cylinder textbook form √(4βA_A²/(V_t·m)), V_t = V_A + V_B, rad/s.

    It overestimates the differential cylinder (689 rad/s = 109.7 Hz at mid-stroke against
    521 rad/s): a rod-side area half the cap side's gives a softer rod-side column.

    Parameters
    ----------
    y_m : float, optional
        Position, m; default mid-stroke.
    params : PressBrakeParameters, optional
    """
    p = _p(params)
    y = 0.5 * p.stroke if y_m is None else y_m
    a_a, _ = areas(p)
    v_a, v_b = chamber_volumes(y, p)
    return math.sqrt(4.0 * p.beta * a_a**2 / ((v_a + v_b) * p.m_side))


def minimum_natural_frequency(
    params: PressBrakeParameters | None = None,
) -> tuple[float, float]:
    """Lowest ω_h over the stroke and where it occurs: (rad/s, y in m).

    81 Hz at y = 157 mm with the defaults (docs/physics.md §3): the position a position-loop
    gain must be designed for.
    """
    p = _p(params)
    res = optimize.minimize_scalar(
        lambda y: natural_frequency(float(y), p),
        bounds=(0.0, p.stroke),
        method="bounded",
        options={"xatol": 1e-7},
    )
    return float(res.fun), float(res.x)


def force_capacity(
    params: PressBrakeParameters | None = None, p_supply_Pa: float | None = None
) -> float:
    """Force capacity per cylinder p_s·A_A, N (659.7 kN at 210 bar).

    Parameters
    ----------
    params : PressBrakeParameters, optional
    p_supply_Pa : float, optional
        Supply pressure, Pa; default the setting ``p_s``.
    """
    p = _p(params)
    ps = p.p_s if p_supply_Pa is None else p_supply_Pa
    return ps * areas(p)[0]


def stall_force(
    params: PressBrakeParameters | None = None, p_supply_Pa: float | None = None
) -> float:
    """Cylinder force stalled at full opening: p_s·A_A − p_T·A_B, N.

    With the valve open and no flow, the cap side reaches supply and the rod side tank
    pressure: 655 kN at 210 bar and 589 kN at −10 % (189 bar), docs/physics.md §3 "Capacity".

    Parameters
    ----------
    params : PressBrakeParameters, optional
    p_supply_Pa : float, optional
        Supply pressure, Pa; default the setting ``p_s``.
    """
    p = _p(params)
    ps = p.p_s if p_supply_Pa is None else p_supply_Pa
    a_a, a_b = areas(p)
    return ps * a_a - p.p_T * a_b


def no_load_speed_symmetric(params: PressBrakeParameters | None = None) -> float:
    """Textbook no-load speed K·√(p_s/2)/A_A, m/s (69.6 mm/s with the defaults).

    It is the speed of a cylinder whose two metering edges each take half the supply
    pressure, the no-load point of a symmetric cylinder. A differential cylinder with
    A_B/A_A = 0.51 on a symmetric valve runs faster extending and slower retracting; its
    steady speeds are :func:`steady_speed`.
    """
    p = _p(params)
    return p.K_valve * math.sqrt(p.p_s / 2.0) / areas(p)[0]


def valve_flow_gain(Q_rated_m3_s: float, dp_valve_Pa: float) -> float:
    """Flow gain per edge K = Q_rated/√(Δp_valve/2), m³/(s·√Pa).

    A servovalve is rated at a total drop across both edges (70 bar: 35 bar per edge);
    75.7 L/min at 70 bar gives K = 6.75e-7 (docs/physics.md §3).

    Raises
    ------
    AnalysisError
        If an argument is not positive and finite.
    """
    for name, value in (("Q_rated_m3_s", Q_rated_m3_s), ("dp_valve_Pa", dp_valve_Pa)):
        if not (math.isfinite(value) and value > 0):
            raise AnalysisError(f"{name} = {value} must be positive and finite")
    return Q_rated_m3_s / math.sqrt(dp_valve_Pa / 2.0)


def hold_pressures(
    params: PressBrakeParameters | None = None, p_supply_Pa: float | None = None
) -> tuple[float, float]:
    """Chamber pressures (p_A, p_B) holding the ram at rest with the valve near null, Pa.

    Leakage across the piston makes both metering drops equal (p_A + p_B = p_s + p_T) and
    the pressures carry the weight (p_A·A_A − p_B·A_B + m·g = 0): 69.5 and 143.5 bar with
    the defaults. The FMU starts from these.
    """
    p = _p(params)
    ps = p.p_s if p_supply_Pa is None else p_supply_Pa
    a_a, a_b = areas(p)
    pa = max(((ps + p.p_T) * a_b - p.m_side * p.g) / (a_a + a_b), p.p_T)
    return pa, (pa * a_a + p.m_side * p.g) / a_b


# ----------------------------------------------------------------------------- flow laws
# The same laws as fmus/pressbrake/model.c, so the steady states and the small-signal
# model are those of the FMU's equations, not of a textbook variant.


def _ssqrt(dp: float, dp_lin: float) -> float:
    """sgn(Δp)·√|Δp|, linearised smoothly below ~dp_lin (model.c ssqrt)."""
    return dp / math.sqrt(math.sqrt(dp * dp + dp_lin * dp_lin))


def _smoothstep(s: float) -> float:
    s = min(max(s, 0.0), 1.0)
    return s * s * (3.0 - 2.0 * s)


def _flows(
    p: PressBrakeParameters, x: float, pa: float, pb: float, ps: float
) -> tuple[float, float]:
    """(Q into A, Q into B), m³/s, for metering opening x (model.c, per side)."""
    x = min(max(x, -1.0), 1.0)
    kv = p.K_valve * abs(x)
    if x >= 0.0:
        q_a = kv * _ssqrt(ps - pa, p.dp_lin)
        p_node = p.p_T
    else:
        q_a = -kv * _ssqrt(pa - p.p_T, p.dp_lin)
        p_node = ps
    dp_b = p_node - pb
    if p.cbv_enable:
        w = 0.5 * (1.0 + dp_b / math.sqrt(dp_b * dp_b + p.dp_lin**2))
        s = _smoothstep((pb + p.cbv_pilot_ratio * pa - p.cbv_p_crack) / p.cbv_p_band)
        k_c = p.K_cbv * (s + (1.0 - s) * w)
        den = kv * kv + k_c * k_c
        k_eq = kv * k_c / math.sqrt(den) if den > 0.0 else 0.0
    else:
        k_eq = kv
    return float(q_a), float(k_eq * _ssqrt(dp_b, p.dp_lin))


def steady_speed(
    opening: float,
    params: PressBrakeParameters | None = None,
    *,
    p_supply_Pa: float | None = None,
    load_N: float = 0.0,
) -> float:
    """Steady piston speed at a fixed valve opening, m/s (+ down), with the FMU's loads.

    Solves the force balance p_A·A_A − p_B·A_B + m·g − F_c·tanh(v/v_s) − b·v − load = 0
    with the chamber pressures set by the orifice laws at the displaced flows A_A·v and
    A_B·v plus the cross-piston leakage. With the defaults, full opening gives 92 mm/s
    down (gravity helps, the rod-side edge takes only (A_B/A_A)² of the cap-side drop)
    and 62.8 mm/s up, at 210 bar.

    Parameters
    ----------
    opening : float
        Valve opening x_v in [−1, 1], not 0.
    params : PressBrakeParameters, optional
    p_supply_Pa : float, optional
        Supply pressure, Pa; default the setting ``p_s``.
    load_N : float
        Extra force resisting downward motion, N (+ up).

    Returns
    -------
    float
        Velocity, m/s, the sign of ``opening``.

    Raises
    ------
    AnalysisError
        If ``opening`` is 0 or outside [−1, 1], or the load stalls the piston.
    """
    p = _p(params)
    if not (-1.0 <= opening <= 1.0) or opening == 0.0:
        raise AnalysisError(f"opening = {opening} must be in [-1, 1] and not 0")
    ps = p.p_s if p_supply_Pa is None else p_supply_Pa
    a_a, a_b = areas(p)
    sign = 1.0 if opening > 0 else -1.0

    def balance(v: float) -> float:
        pa, pb = _operating_pressures(p, opening, v, ps)
        fric = p.F_c * math.tanh(v / p.v_s) + p.b_visc * v
        return pa * a_a - pb * a_b + p.m_side * p.g - fric - load_N

    # bracket the root: from a crawl outwards in 25 % steps from the symmetric estimate
    lo = sign * 1e-9
    f_lo = balance(lo)
    if f_lo * sign <= 0.0:  # the net force at a crawl already opposes the motion
        raise AnalysisError(
            f"no steady speed at opening {opening}: the load {load_N} N stalls the piston"
        )
    hi = sign * 0.5 * p.K_valve * abs(opening) * math.sqrt(ps / 2.0) / a_a
    for _ in range(40):
        if balance(hi) * f_lo <= 0:
            break
        lo, hi = hi, hi * 1.25
    else:
        raise AnalysisError(
            f"no steady speed at opening {opening}: the load {load_N} N stalls the piston"
        )
    lo, hi = min(lo, hi), max(lo, hi)
    return float(optimize.brentq(balance, lo, hi, xtol=1e-12, rtol=1e-12))


def linearise(
    y_m: float,
    opening: float = 0.0,
    params: PressBrakeParameters | None = None,
    *,
    p_supply_Pa: float | None = None,
    include_coulomb: bool = True,
) -> ct.StateSpace:
    """Small-signal model of one side about steady motion (or hold) at a valve opening.

    States ``xv``, ``xv_dot`` (spool), ``pA``, ``pB`` (Pa), ``v`` (m/s), ``y`` (m); inputs
    ``u`` (valve command) and ``F_ext`` (N, + down); outputs ``v``, ``y``, ``pA``, ``pB``,
    ``F_hyd`` (N). Linearised equations (model.c)::

        xv''   = ω_v²(u − xv) − 2ζ_v ω_v xv'
        C_A pA' = ∂Q_A/∂xv·xv + ∂Q_A/∂pA·pA + ∂Q_A/∂pB·pB − A_A v − C_i(pA − pB)
        C_B pB' = ∂Q_B/∂xv·xv + ∂Q_B/∂pA·pA + ∂Q_B/∂pB·pB + A_B v + C_i(pA − pB)
        m v'    = A_A pA − A_B pB − (b + F_c/v_s·sech²(v0/v_s)) v + F_ext

    with C = V/β at ``y_m`` and the flow derivatives (K_q, −K_c; the counterbalance valve
    included) by central differences of the orifice laws at the operating point. With
    ``opening = 0`` it is the hold condition (K_c = 0). There the tanh Coulomb friction
    linearises to F_c/v_s = 2e6 N·s/m and overdamps the mode; without it
    (``include_coulomb=False``) only leakage and viscous friction damp it, ζ_h ≈ 0.008
    (docs/physics.md: ≈ 0.007).

    Parameters
    ----------
    y_m : float
        Position, m.
    opening : float
        Steady valve opening (spool) of the operating point, in [−1, 1].
    params : PressBrakeParameters, optional
    p_supply_Pa : float, optional
        Supply pressure, Pa; default the setting ``p_s``.
    include_coulomb : bool
        Linearise the Coulomb friction term (its slope at the operating speed).

    Returns
    -------
    control.StateSpace
        Named states, inputs and outputs as above.

    Raises
    ------
    AnalysisError
        If ``y_m`` is outside the stroke or ``opening`` outside [−1, 1].
    """
    p = _p(params)
    y = _check_y(p, y_m)
    if not -1.0 <= opening <= 1.0:
        raise AnalysisError(f"opening = {opening} must be in [-1, 1]")
    ps = p.p_s if p_supply_Pa is None else p_supply_Pa
    a_a, a_b = areas(p)
    if opening == 0.0:
        v0 = 0.0
        pa0, pb0 = hold_pressures(p, ps)
    else:
        v0 = steady_speed(opening, p, p_supply_Pa=ps)
        pa0, pb0 = _operating_pressures(p, opening, v0, ps)
    v_a, v_b = chamber_volumes(y, p)
    c_a, c_b = v_a / p.beta, v_b / p.beta

    def jac(i: int, step: float) -> NDArray[np.float64]:
        z = np.array([opening, pa0, pb0])
        zp, zm = z.copy(), z.copy()
        zp[i] += step
        zm[i] -= step
        return (
            np.array(_flows(p, zp[0], zp[1], zp[2], ps))
            - np.array(_flows(p, zm[0], zm[1], zm[2], ps))
        ) / (2 * step)

    dq_dx = jac(0, 1e-6)
    dq_dpa = jac(1, 10.0)
    dq_dpb = jac(2, 10.0)
    fric = p.b_visc
    if include_coulomb:
        fric += p.F_c / p.v_s / math.cosh(min(abs(v0) / p.v_s, 350.0)) ** 2
    wv, zv = p.omega_valve, p.zeta_valve
    A = np.zeros((6, 6))
    B = np.zeros((6, 2))
    A[0, 1] = 1.0
    A[1, 0], A[1, 1] = -(wv**2), -2.0 * zv * wv
    B[1, 0] = wv**2
    A[2, 0] = dq_dx[0] / c_a
    A[2, 2] = (dq_dpa[0] - p.C_i) / c_a
    A[2, 3] = (dq_dpb[0] + p.C_i) / c_a
    A[2, 4] = -a_a / c_a
    A[3, 0] = dq_dx[1] / c_b
    A[3, 2] = (dq_dpa[1] + p.C_i) / c_b
    A[3, 3] = (dq_dpb[1] - p.C_i) / c_b
    A[3, 4] = a_b / c_b
    A[4, 2], A[4, 3], A[4, 4] = a_a / p.m_side, -a_b / p.m_side, -fric / p.m_side
    B[4, 1] = 1.0 / p.m_side
    A[5, 4] = 1.0
    C = np.zeros((5, 6))
    C[0, 4] = C[1, 5] = C[2, 2] = C[3, 3] = 1.0
    C[4, 2], C[4, 3] = a_a, -a_b
    return ct.ss(
        A,
        B,
        C,
        np.zeros((5, 2)),
        states=["xv", "xv_dot", "pA", "pB", "v", "y"],
        inputs=["u", "F_ext"],
        outputs=["v", "y", "pA", "pB", "F_hyd"],
        name="pressbrake_side",
    )


def _ssqrt_inverse(q: float, dp_lin: float) -> float:
    """The Δp with _ssqrt(Δp) = q: q⁴(Δp² + l²) = Δp⁴ solved for Δp² (closed form)."""
    q4 = q**4
    return math.copysign(math.sqrt(0.5 * (q4 + math.sqrt(q4 * q4 + 4.0 * q4 * dp_lin**2))), q)


def _operating_pressures(
    p: PressBrakeParameters, opening: float, v0: float, ps: float
) -> tuple[float, float]:
    """Steady chamber pressures at speed v0: orifice flows = displaced flows + leakage.

    Without leakage the cap-side flow depends on p_A alone (inverted in closed form) and
    the rod-side flow through valve edge and counterbalance valve is monotonic in p_B (a
    bracketed root); that solution starts a Newton solve with the cross-piston leakage
    C_i·(p_A − p_B) (1.4 % of the flow when retracting).
    """
    a_a, a_b = areas(p)
    kv = p.K_valve * abs(opening)
    if opening > 0:
        pa = ps - _ssqrt_inverse(a_a * v0 / kv, p.dp_lin)
        lo, hi = p.p_T - 1e3, p.p_T + 1e10
    else:
        pa = p.p_T + _ssqrt_inverse(-a_a * v0 / kv, p.dp_lin)
        lo, hi = ps - 1e10, ps + 1e3

    def residual_b(pb: float) -> float:
        return _flows(p, opening, pa, pb, ps)[1] + a_b * v0

    if residual_b(lo) * residual_b(hi) > 0:
        raise AnalysisError(f"no rod-side pressure carries v = {v0} m/s at opening {opening}")
    pb = optimize.brentq(residual_b, lo, hi, xtol=1e-6, rtol=1e-14, maxiter=500)
    if p.C_i == 0.0:
        return float(pa), float(pb)
    scale = a_a * abs(v0) + 1e-9  # flows relative to the displaced flow

    def residual(z: NDArray[np.float64]) -> NDArray[np.float64]:
        q_a, q_b = _flows(p, opening, z[0], z[1], ps)
        q_l = p.C_i * (z[0] - z[1])
        return np.array([q_a - a_a * v0 - q_l, q_b + a_b * v0 + q_l]) / scale

    z, _, ier, msg = optimize.fsolve(residual, np.array([pa, pb]), xtol=1e-12, full_output=True)
    if ier != 1:
        raise AnalysisError(f"no chamber pressures carry v = {v0} m/s at opening {opening}: {msg}")
    return float(z[0]), float(z[1])


def hydraulic_mode(sys: ct.StateSpace) -> Mode:
    """The hydraulic (oil-column) mode of :func:`linearise`'s model.

    The spool does not feel the cylinder (its equation has no hydraulic state), so the
    model's poles are the spool pair (ω_v, ζ_v) plus those of the chamber-piston block; the
    hydraulic mode is the complex pair of that block (states ``pA``, ``pB``, ``v``), told
    apart from the spool even where both lie near 85 Hz.

    Raises
    ------
    AnalysisError
        If the model lacks those states, or the block has no complex pair (the mode is
        overdamped, e.g. by Coulomb friction linearised at standstill).
    """
    names = list(sys.state_labels)
    try:
        idx = [names.index(n) for n in ("pA", "pB", "v")]
    except ValueError as err:
        raise AnalysisError(f"states {names} lack pA, pB, v: not a linearise() model") from err
    block = np.asarray(sys.A)[np.ix_(idx, idx)]
    modes = modes_from_roots(np.linalg.eigvals(block))
    if not modes:
        raise AnalysisError(
            "the chamber-piston block has no complex pole pair: the hydraulic mode is "
            f"overdamped (poles {np.linalg.eigvals(block)})"
        )
    return min(modes, key=lambda m: m.zeta)


def position_gain_limit(zeta_h: float, omega_h_rad_s: float) -> float:
    """Largest stable gain of a plain P position loop, K_v < 2·ζ_h·ω_h, 1/s.

    The valve-cylinder is an integrator with the lightly damped hydraulic pole pair; the P
    loop's crossover must stay below the resonance peak (≈ 9 1/s for ζ_h ≈ 0.008 and
    521 rad/s, docs/physics.md §3).

    Raises
    ------
    AnalysisError
        If an argument is negative or not finite.
    """
    if not (
        math.isfinite(zeta_h)
        and zeta_h >= 0
        and math.isfinite(omega_h_rad_s)
        and omega_h_rad_s >= 0
    ):
        raise AnalysisError(f"zeta_h = {zeta_h}, omega_h_rad_s = {omega_h_rad_s} must be >= 0")
    return 2.0 * zeta_h * omega_h_rad_s
