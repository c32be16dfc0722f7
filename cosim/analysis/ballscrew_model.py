"""Analytic (python-control) model of the textbook ballscrew drive, docs/physics.md §1.

Two-inertia plant (text eqs. 6.88–6.93), with damping c *between* the inertias and the
linear viscous friction to ground of the FMU (``fmus/ballscrew/model.c``): B_m at the motor
(N m s/rad) and b_L at the table (N s/m, reflected to the motor side as b_L·r_g²)::

    J_m θm'' + c(θm' − θL') + k(θm − θL) + B_m θm' = T_m
    J_L θL'' + c(θL' − θm') + k(θL − θm) + b_L r_g² θL' = 0

Both friction terms are 0 by default (docs/physics.md §1). The FMU's Coulomb friction and its
position-dependent stiffness are not linear: :func:`ballscrew_parameters_from_plant` maps
the plant's parameter values onto this model and lists what it does not represent.

The state is ``[twist = θm − θL, ω_m, ω_L]``: the rigid-body angle is not a state, so the
velocity loops have no spurious pole at 0 and every pole comes from one eigenvalue
problem (no chain of transfer-function products with near-cancelled roots).

Velocity loop with indirect feedback: the PI acts on the linear velocity error
``e = v_set − r_g·ω_m`` (motor encoder scaled by r_g = h_p/2π), ``T_m = K_a·K_t·(K_p·e +
K_i∫e)``. Active damping adds the table acceleration scaled by 1/ω0 to the feedback:
``e = v_set − r_g·ω_m − r_g·ω_L'/ω0``.

The discrete loops model the drive firmware at its tick (``fmus/common/drive_firmware.c``):
the plant is held (ZOH) over each tick, the velocity feedback is the backward difference
of the motor angle sampled at the tick start, the table acceleration is the plant's at the
tick start, and the PI is Tustin-discretised; the torque computed at tick k is applied
during tick k (no extra computation delay).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass
from typing import Any

import control as ct
import numpy as np
from numpy.typing import NDArray
from scipy import linalg, optimize

from cosim.analysis.modal import Mode, modes_from_roots
from cosim.clock import DRIVE_TICK_NS
from cosim.errors import AnalysisError

__all__ = [
    "CONTROLLER_PARAMETER_PREFIXES",
    "IRRELEVANT_PARAMETERS",
    "MODELLED_PARAMETERS",
    "NONLINEAR_PARAMETERS",
    "BallscrewParameters",
    "analytic_summary",
    "ballscrew_parameters_from_plant",
    "closed_loop_poles",
    "motor_tf",
    "open_loop_discrete_ss",
    "open_loop_ss",
    "peak_attenuation_dB",
    "peak_gain",
    "stiffness_at",
    "table_tf",
    "velocity_loop_discrete_ss",
    "velocity_loop_ss",
]


@dataclass(frozen=True)
class BallscrewParameters:
    """Parameters of the ballscrew drive and its velocity loop (defaults: docs/physics.md §1).

    Attributes
    ----------
    J_m : float
        Motor-side inertia, kg m².
    J_L : float
        Table and screw inertia reflected to the motor, kg m².
    k : float
        Torsional stiffness between the inertias, N m/rad.
    c : float
        Damping between the inertias, N m s/rad.
    h_p : float
        Screw pitch, m (r_g = h_p/2π, m/rad).
    Ka : float
        Current amplifier gain, A/V.
    Kt : float
        Motor torque constant, N m/A.
    Kp : float
        Velocity PI proportional gain, V/(m/s).
    Ki : float
        Velocity PI integral gain, V/m.
    omega0 : float
        Scaling of the acceleration feedback s/ω0, rad/s.
    B_m : float
        Viscous friction of the motor to ground, N m s/rad.
    b_L : float
        Viscous friction of the table to ground (guideways), N s/m; b_L·r_g² N m s/rad at
        the motor side.
    """

    J_m: float = 5.0853e-4
    J_L: float = 2.6274e-4
    k: float = 418.15
    c: float = 0.0121
    h_p: float = 0.020
    Ka: float = 0.887
    Kt: float = 0.72
    Kp: float = 700.0
    Ki: float = 500.0
    omega0: float = 1553.6
    B_m: float = 0.0
    b_L: float = 0.0

    def __post_init__(self) -> None:
        for name, value in asdict(self).items():
            if not np.isfinite(value):
                raise AnalysisError(f"{name} = {value} must be finite")
            if name in ("J_m", "J_L", "k", "h_p", "omega0") and value <= 0:
                raise AnalysisError(f"{name} = {value} must be > 0")
            if name in ("c", "B_m", "b_L") and value < 0:
                raise AnalysisError(f"{name} = {value} must be >= 0")

    @property
    def r_g(self) -> float:
        """Screw lead per motor radian h_p/2π, m/rad."""
        return self.h_p / (2.0 * np.pi)

    @property
    def loop_gain(self) -> float:
        """Torque per unit PI output K_a·K_t, N m/V."""
        return self.Ka * self.Kt

    @property
    def b_L_motor_side(self) -> float:
        """Table viscous friction reflected to the motor side b_L·r_g², N m s/rad."""
        return self.b_L * self.r_g**2


_DEFAULT = BallscrewParameters()


# ------------------------------------------------------------------ from the plant's values

#: Plant parameters of ``fmus/ballscrew/variables.toml`` the model takes over: inertias,
#: stiffness (``k_t``, or the position-dependent formula of ``stiffness_model`` 1 with its
#: bearing/screw/nut/coupling values), damping, pitch and the viscous friction.
MODELLED_PARAMETERS: tuple[str, ...] = (
    "J_m", "J_L", "k_t", "c", "h_p", "B_m", "b_L", "stiffness_model", "k_bearing_left",
    "k_bearing_right", "k_screw", "L_screw", "k_nut", "k_coupling", "x_nut0",
    "bearing_right_preloaded",
)  # fmt: skip
#: Nonlinear plant parameters: reported as not modelled when the friction is not 0
#: (``w_s``, the tanh smoothing velocity, only matters with Coulomb friction).
NONLINEAR_PARAMETERS: tuple[str, ...] = ("T_c_m", "F_c_L", "w_s")
#: Plant parameters without effect on the linear dynamics the model describes, and why.
IRRELEVANT_PARAMETERS: Mapping[str, str] = {
    "scale_resolution": "quantisation of the linear scale (a sensor, not the dynamics)",
    "max_substep": "sub-step of the FMU's RK4 integrator",
    "tick": "drive tick (the discrete model takes it as tick_s)",
}
#: Prefixes of the drive firmware's parameters in the FMU: the controller, which the
#: model takes from its gains (Ka, Kt, Kp, Ki, ω0), not from the plant.
CONTROLLER_PARAMETER_PREFIXES: tuple[str, ...] = ("fw_",)

_MIN_SEGMENT_M = 1e-3  # model.c MIN_SEGMENT_M: shorter screw segments are clamped
_STIFFNESS_PARAMETERS = ("k_bearing_left", "k_bearing_right", "k_screw", "L_screw", "k_nut",
                         "k_coupling", "x_nut0", "bearing_right_preloaded")  # fmt: skip


def _value_text(value: object) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int):
        return str(value)
    return f"{float(value):g}"  # type: ignore[arg-type]


def stiffness_at(values: Mapping[str, float], x_table_m: float = 0.0) -> float:
    """Torsional stiffness of the FMU's ``stiffness_model`` 1 at a table position, N m/rad.

    The formula of ``fmus/ballscrew/model.c``: the screw between a bearing and the nut is a
    segment of length l (clamped to 1 mm) with stiffness ``k_screw·L_screw/l``; each bearing
    is in series with its segment, the two paths act in parallel when the right bearing is
    preloaded (else the left path alone), and nut and coupling are in series with them.

    Parameters
    ----------
    values : mapping
        Plant parameter values by name: ``k_bearing_left``, ``k_bearing_right``,
        ``k_screw`` (N m/rad), ``L_screw`` (m), ``k_nut``, ``k_coupling`` (N m/rad),
        ``x_nut0`` (m, nut distance from the left bearing at x_table = 0) and
        ``bearing_right_preloaded``.
    x_table_m : float
        Table position, m.

    Returns
    -------
    float
        The effective stiffness between motor and table, N m/rad (the FMU's ``k_eff``).

    Raises
    ------
    AnalysisError
        If a value is missing, or the nut lies outside the screw at that position.
    """
    missing = [n for n in _STIFFNESS_PARAMETERS if n not in values]
    if missing:
        raise AnalysisError(f"the position-dependent stiffness needs {missing}")
    length = float(values["L_screw"])
    x_nut = float(values["x_nut0"]) + float(x_table_m)
    if not 0.0 < x_nut < length:
        raise AnalysisError(f"x_nut = x_nut0 + x_table = {x_nut} m lies outside the screw "
                            f"(0, L_screw = {length} m)")  # fmt: skip

    def series(a: float, b: float) -> float:
        return 1.0 / (1.0 / a + 1.0 / b)

    k_screw = float(values["k_screw"])
    left = series(float(values["k_bearing_left"]), k_screw * length / max(x_nut, _MIN_SEGMENT_M))
    right = series(float(values["k_bearing_right"]),
                   k_screw * length / max(length - x_nut, _MIN_SEGMENT_M))  # fmt: skip
    paths = left + right if bool(values["bearing_right_preloaded"]) else left
    return 1.0 / (1.0 / paths + 1.0 / float(values["k_nut"]) + 1.0 / float(values["k_coupling"]))


def ballscrew_parameters_from_plant(
    values: Mapping[str, float],
    *,
    Ka: float,
    Kt: float,
    Kp: float,
    Ki: float,
    omega0: float,
    x_table_m: float = 0.0,
) -> tuple[BallscrewParameters, list[str]]:
    """The model of the plant as it runs, and what of the plant the model does not represent.

    Every name of ``values`` is accounted for: taken over (:data:`MODELLED_PARAMETERS`),
    checked (:data:`NONLINEAR_PARAMETERS`), without effect on the linear dynamics
    (:data:`IRRELEVANT_PARAMETERS`), or a firmware parameter
    (:data:`CONTROLLER_PARAMETER_PREFIXES`: the controller is given by the gains). Any
    other name, e.g. a parameter added to the FMU's variable table later, is reported as
    not modelled.

    * ``B_m`` (N m s/rad) and ``b_L`` (N s/m) are linear and part of the model.
    * ``T_c_m`` (N m) and ``F_c_L`` (N), Coulomb friction, are nonlinear: reported when
      not 0.
    * ``stiffness_model`` 0: ``k = k_t``. ``stiffness_model`` 1: k is the FMU's
      position-dependent stiffness (:func:`stiffness_at`) at ``x_table_m``, where the FRFs
      are measured; reported, with that value, because its change with the position is
      not modelled.

    Parameters
    ----------
    values : mapping
        Every plant parameter of the FMU by name, as read from the running FMU (e.g.
        ``{n: slave.get(n) for n in parameter_names}``); firmware parameters may be
        included.
    Ka, Kt, Kp, Ki, omega0 : float
        Controller: current amplifier gain (A/V), torque constant (N m/A), velocity PI
        gains (V/(m/s), V/m) and the acceleration-feedback scaling ω0 (rad/s).
    x_table_m : float
        Table position of the measurement, m (the commissioning measures from rest at 0).

    Returns
    -------
    (BallscrewParameters, list of str)
        The parameters, and one sentence per plant parameter the model does not represent
        at its current value (empty when the model is the plant's linear dynamics).

    Raises
    ------
    AnalysisError
        If ``J_m``, ``J_L``, ``k_t``, ``c`` or ``h_p`` is missing, ``stiffness_model`` is
        neither 0 nor 1, or a value is invalid for the model.
    """
    required = ("J_m", "J_L", "k_t", "c", "h_p")
    missing = [n for n in required if n not in values]
    if missing:
        raise AnalysisError(f"the plant values lack {missing}")

    def get(name: str, default: float = 0.0) -> float:
        return float(values.get(name, default))

    unmodelled: list[str] = []
    w_s = get("w_s", math.nan)
    k = get("k_t")
    for name, value in values.items():
        if name in MODELLED_PARAMETERS or name in IRRELEVANT_PARAMETERS or name == "w_s":
            if name == "stiffness_model":
                model = int(value)
                if model not in (0, 1):
                    raise AnalysisError(f"stiffness_model = {value} is neither 0 nor 1")
                if model == 1:
                    k = stiffness_at(values, x_table_m)
                    unmodelled.append(
                        f"stiffness_model = 1 (position-dependent stiffness): modelled by its "
                        f"value at the measuring position x_table = {x_table_m:g} m, "
                        f"k = {k:.6g} N m/rad (the FMU's formula; k_t is not used); its "
                        "change with the table position is not modelled"
                    )
            continue
        if name.startswith(CONTROLLER_PARAMETER_PREFIXES):
            continue
        if name in ("T_c_m", "F_c_L"):
            if float(value) != 0.0:
                what, unit = (("motor", "N m") if name == "T_c_m" else ("table", "N"))
                unmodelled.append(
                    f"{name} = {_value_text(value)} {unit} ({what} Coulomb friction, "
                    f"tanh-smoothed over w_s = {w_s:g} rad/s: nonlinear, not modelled)"
                )
            continue
        unmodelled.append(f"{name} = {_value_text(value)} (a plant parameter the analytic "
                          "model does not know: not modelled)")  # fmt: skip
    p = BallscrewParameters(
        J_m=get("J_m"), J_L=get("J_L"), k=k, c=get("c"), h_p=get("h_p"), Ka=Ka, Kt=Kt,
        Kp=Kp, Ki=Ki, omega0=omega0, B_m=get("B_m"), b_L=get("b_L"),
    )  # fmt: skip
    return p, unmodelled


def _plant_matrices(p: BallscrewParameters) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """A, B of the state [twist, ω_m, ω_L] with input T_m (N m)."""
    b_l = p.b_L_motor_side
    A = np.array(
        [
            [0.0, 1.0, -1.0],
            [-p.k / p.J_m, -(p.c + p.B_m) / p.J_m, p.c / p.J_m],
            [p.k / p.J_L, p.c / p.J_L, -(p.c + b_l) / p.J_L],
        ]
    )
    B = np.array([[0.0], [1.0 / p.J_m], [0.0]])
    return A, B


def open_loop_ss(p: BallscrewParameters = _DEFAULT) -> ct.StateSpace:
    """Open-loop plant, input ``T_m`` (N m), outputs ``omega_m``, ``omega_L`` (rad/s).

    States ``twist`` (θm − θL, rad), ``omega_m``, ``omega_L`` (rad/s). Its eigenvalues are
    the rigid-body pole (0 without viscous friction to ground, about
    −(B_m + b_L·r_g²)/(J_m + J_L) with it) and the motor-mode pair; the zeros of the
    ``omega_m`` output are the table anti-resonance.
    """
    A, B = _plant_matrices(p)
    C = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    return ct.ss(A, B, C, np.zeros((2, 1)), inputs=["T_m"], outputs=["omega_m", "omega_L"],
                 states=["twist", "omega_m", "omega_L"], name="ballscrew")


def motor_tf(p: BallscrewParameters = _DEFAULT) -> ct.TransferFunction:
    """G_m(s) = ω_m/T_m = (J_L s² + (c + b) s + k)/D(s), b = b_L·r_g².

    ``D(s) = J_m J_L s³ + [c(J_m+J_L) + J_m b + J_L B_m] s² + [k(J_m+J_L) + c(B_m + b) +
    B_m b] s + k(B_m + b)``; without friction to ground (B_m = b = 0) it is
    ``s·[J_m J_L s² + c(J_m+J_L) s + k(J_m+J_L)]``.
    """
    b = p.b_L_motor_side
    num = [p.J_L, p.c + b, p.k]
    den = [
        p.J_m * p.J_L,
        p.c * (p.J_m + p.J_L) + p.J_m * b + p.J_L * p.B_m,
        p.k * (p.J_m + p.J_L) + p.c * (p.B_m + b) + p.B_m * b,
        p.k * (p.B_m + b),
    ]
    return ct.tf(num, den, inputs=["T_m"], outputs=["omega_m"])


def table_tf(p: BallscrewParameters = _DEFAULT) -> ct.TransferFunction:
    """G_t(s) = ω_L/ω_m = (c s + k)/(J_L s² + (c + b_L·r_g²) s + k)."""
    return ct.tf([p.c, p.k], [p.J_L, p.c + p.b_L_motor_side, p.k], inputs=["omega_m"],
                 outputs=["omega_L"])  # fmt: skip


def _check_tick(tick_s: float) -> float:
    if not np.isfinite(tick_s) or tick_s <= 0:
        raise AnalysisError(f"tick_s = {tick_s} must be positive and finite")
    return float(tick_s)


def open_loop_discrete_ss(
    p: BallscrewParameters = _DEFAULT, tick_s: float = DRIVE_TICK_NS * 1e-9
) -> ct.StateSpace:
    """The open-loop plant ZOH-discretised at the drive tick (same signals as
    :func:`open_loop_ss`); its poles map exactly (z = e^{sT}), its zeros shift slightly."""
    return ct.sample_system(open_loop_ss(p), _check_tick(tick_s), method="zoh")


def velocity_loop_ss(
    p: BallscrewParameters = _DEFAULT, *, active_damping: bool = False
) -> ct.StateSpace:
    """Continuous closed velocity loop, input ``v_set`` (m/s).

    Outputs ``v_motor`` = r_g·ω_m (the measured, indirect feedback) and ``v_table`` =
    r_g·ω_L, m/s. States ``twist``, ``omega_m``, ``omega_L``, ``pi_int`` (∫e dt, m).

    Parameters
    ----------
    p : BallscrewParameters
        Plant and gains.
    active_damping : bool
        Add the table acceleration times 1/ω0 to the velocity feedback.
    """
    A, B = _plant_matrices(p)
    # Feedback signal r_g·ω_m (+ r_g·ω_L'/ω0); ω_L' = A[2]·x, the torque does not enter it.
    C_fb = p.r_g * np.array([0.0, 1.0, 0.0])
    if active_damping:
        C_fb = C_fb + p.r_g / p.omega0 * A[2]
    K = p.loop_gain
    A_cl = np.zeros((4, 4))
    A_cl[:3, :3] = A - K * p.Kp * B @ C_fb[None, :]
    A_cl[:3, 3:] = K * p.Ki * B
    A_cl[3, :3] = -C_fb
    B_cl = np.zeros((4, 1))
    B_cl[:3] = K * p.Kp * B
    B_cl[3, 0] = 1.0
    C = p.r_g * np.array([[0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    return ct.ss(A_cl, B_cl, C, np.zeros((2, 1)), inputs=["v_set"],
                 outputs=["v_motor", "v_table"],
                 states=["twist", "omega_m", "omega_L", "pi_int"],
                 name="velocity_loop_ad" if active_damping else "velocity_loop")


def velocity_loop_discrete_ss(
    p: BallscrewParameters = _DEFAULT,
    tick_s: float = DRIVE_TICK_NS * 1e-9,
    *,
    active_damping: bool = False,
) -> ct.StateSpace:
    """Closed velocity loop as the firmware runs it at the drive tick (discrete, dt = tick).

    Per tick k: ``v_fb(k) = r_g·(θm(k) − θm(k−1))/T`` (+ ``r_g·ω_L'(k)/ω0`` with active
    damping), ``e = v_set − v_fb``; Tustin PI ``I(k) = I(k−1) + K_i·T/2·(e(k) + e(k−1))``,
    ``u = K_p·e + I``; torque ``K_a·K_t·u`` held over the tick (ZOH plant).

    Input ``v_set`` (m/s). Outputs at the tick instants: ``v_motor`` = r_g·ω_m,
    ``v_table`` = r_g·ω_L and ``v_fb`` (encoder-differentiated feedback without the
    acceleration term), m/s. States ``twist``, ``omega_m``, ``omega_L``, ``dtheta_m``
    (motor angle increment over the last tick, rad) and ``pi_state`` (I(k−1) +
    K_i·T/2·e(k−1), V).
    """
    T = _check_tick(tick_s)
    A, B = _plant_matrices(p)
    # Augment with θm (θm' = ω_m) to get the exact ZOH angle increment over one tick.
    Aa = np.zeros((4, 4))
    Aa[:3, :3] = A
    Aa[3, 1] = 1.0
    Ba = np.vstack([B, [[0.0]]])
    M = np.zeros((5, 5))
    M[:4, :4] = Aa * T
    M[:4, 4:] = Ba * T
    E = linalg.expm(M)
    Phi, Gam = E[:3, :3], E[:3, 4:]
    phi_th, gam_th = E[3, :3], E[3, 4]

    # e(k) = v_set(k) − C_e·[x(k); dθ(k)], with no feedthrough of u(k) (sampled at tick start).
    C_e = np.zeros(4)
    C_e[3] = p.r_g / T
    if active_damping:
        C_e[:3] = p.r_g / p.omega0 * A[2]
    alpha = p.Ki * T / 2.0
    K = p.loop_gain
    # u_torque(k) = K·(ξ(k) + (Kp + α)·e(k));  ξ(k+1) = ξ(k) + 2α·e(k)
    g = K * (p.Kp + alpha)
    Ad = np.zeros((5, 5))
    Bd = np.zeros((5, 1))
    # x(k+1) = Φx + Γu
    Ad[:3, :3] = Phi
    Ad[:3, :4] -= g * Gam @ C_e[None, :]
    Ad[:3, 4:] += K * Gam
    Bd[:3, 0] = g * Gam[:, 0]
    # dθ(k+1) = φ_θ·x + γ_θ·u
    Ad[3, :3] = phi_th
    Ad[3, :4] -= g * gam_th * C_e
    Ad[3, 4] += K * gam_th
    Bd[3, 0] = g * gam_th
    # ξ(k+1) = ξ + 2α(v_set − C_e·[x; dθ])
    Ad[4, :4] = -2.0 * alpha * C_e
    Ad[4, 4] = 1.0
    Bd[4, 0] = 2.0 * alpha
    C = np.zeros((3, 5))
    C[0, 1] = p.r_g
    C[1, 2] = p.r_g
    C[2, 3] = p.r_g / T
    return ct.ss(Ad, Bd, C, np.zeros((3, 1)), T, inputs=["v_set"],
                 outputs=["v_motor", "v_table", "v_fb"],
                 states=["twist", "omega_m", "omega_L", "dtheta_m", "pi_state"],
                 name="velocity_loop_ad_discrete" if active_damping else "velocity_loop_discrete")


def _s_domain_poles(sys: ct.StateSpace) -> NDArray[np.complex128]:
    """Eigenvalues of A, mapped s = ln(z)/T for a discrete system (z = 0 dropped)."""
    ev = np.linalg.eigvals(np.asarray(sys.A, dtype=float)).astype(complex)
    if ct.isdtime(sys, strict=True):
        ev = ev[np.abs(ev) > 1e-12]
        return np.log(ev) / float(sys.dt)
    return ev


def closed_loop_poles(
    p: BallscrewParameters = _DEFAULT,
    *,
    active_damping: bool = False,
    tick_s: float | None = None,
) -> NDArray[np.complex128]:
    """Closed velocity-loop poles in rad/s, sorted by real part (most negative first).

    Parameters
    ----------
    p : BallscrewParameters
        Plant and gains.
    active_damping : bool
        With acceleration feedback s/ω0.
    tick_s : float, optional
        If given, the poles of the discrete loop at this tick, mapped s = ln(z)/T.
    """
    sys = (velocity_loop_ss(p, active_damping=active_damping) if tick_s is None
           else velocity_loop_discrete_ss(p, tick_s, active_damping=active_damping))
    ev = _s_domain_poles(sys)
    return ev[np.lexsort((ev.imag, ev.real))]


def peak_gain(sys: ct.StateSpace, output: str = "v_table") -> tuple[float, float]:
    """Maximum of |H(jω)| of one output and the frequency where it occurs.

    The search covers 1 rad/s to 1e5 rad/s (continuous) or to the Nyquist frequency
    (discrete) on a dense log grid, refined by a bounded scalar search.

    Parameters
    ----------
    sys : control.StateSpace
        Single-input system, continuous or discrete.
    output : str
        Output label (``v_table`` by default).

    Returns
    -------
    (float, float)
        Peak gain (output per input) and its frequency in rad/s.

    Raises
    ------
    AnalysisError
        If the output does not exist.
    """
    if output not in sys.output_labels:
        raise AnalysisError(f"no output {output!r}; outputs are {sys.output_labels}")
    sub = sys[sys.output_labels.index(output), 0]
    discrete = ct.isdtime(sys, strict=True)
    w_hi = np.pi / float(sys.dt) if discrete else 1e5

    def mag(w: float | NDArray[np.float64]) -> NDArray[np.float64]:
        x = np.exp(1j * np.asarray(w) * sys.dt) if discrete else 1j * np.asarray(w)
        return np.abs(np.asarray(sub(np.atleast_1d(x), squeeze=True))).ravel()

    grid = np.logspace(0.0, np.log10(w_hi), 4000)
    m = mag(grid)
    i = int(np.argmax(m))
    lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, grid.size - 1)]
    res = optimize.minimize_scalar(lambda w: -mag(w)[0], bounds=(lo, hi), method="bounded",
                                   options={"xatol": 1e-6 * grid[i]})
    if -res.fun >= m[i]:
        return float(-res.fun), float(res.x)
    return float(m[i]), float(grid[i])


def peak_attenuation_dB(
    p: BallscrewParameters = _DEFAULT, *, tick_s: float | None = None
) -> float:
    """Drop of the resonance peak of v_table/v_set by active damping, dB.

    ``20·log10(max|T_vt| without / max|T_vt| with acceleration feedback)``; the table
    velocity is used because the motor-side response shows the mode only weakly (its
    anti-resonance zeros sit near the closed-loop pair).
    """
    if tick_s is None:
        a = velocity_loop_ss(p)
        b = velocity_loop_ss(p, active_damping=True)
    else:
        a = velocity_loop_discrete_ss(p, tick_s)
        b = velocity_loop_discrete_ss(p, tick_s, active_damping=True)
    return float(20.0 * np.log10(peak_gain(a)[0] / peak_gain(b)[0]))


def _mode_dict(m: Mode) -> dict[str, float]:
    return {"wn_rad_s": m.wn_rad_s, "zeta": m.zeta, "f_Hz": m.f_Hz}


def _dominant(poles: NDArray[np.complex128]) -> Mode:
    modes = modes_from_roots(poles)
    if not modes:
        raise AnalysisError(f"no complex pole pair among {poles}")
    return min(modes, key=lambda m: m.zeta)


def _summary(p: BallscrewParameters, tick_s: float | None) -> dict[str, Any]:
    if tick_s is None:
        ol = open_loop_ss(p)
        ol_poles = np.linalg.eigvals(ol.A).astype(complex)
        zeros = np.roots([p.J_L, p.c + p.b_L_motor_side, p.k]).astype(complex)
    else:
        ol = open_loop_discrete_ss(p, tick_s)
        ol_poles = _s_domain_poles(ol)
        zd = np.asarray(ct.zeros(ol[0, 0]), dtype=complex)
        zd = zd[np.abs(zd) > 1e-12]
        zeros = np.log(zd) / tick_s
    out: dict[str, Any] = {
        "open_loop": {
            "motor_mode": _mode_dict(_dominant(ol_poles)),
            "table_antiresonance": _mode_dict(_dominant(zeros)),
        }
    }
    vl = closed_loop_poles(p, tick_s=tick_s)
    ad = closed_loop_poles(p, active_damping=True, tick_s=tick_s)
    out["velocity_loop"] = _mode_dict(_dominant(vl))
    out["velocity_loop"]["poles_rad_s"] = [[float(z.real), float(z.imag)] for z in vl]
    out["velocity_loop_active_damping"] = _mode_dict(_dominant(ad))
    out["velocity_loop_active_damping"]["poles_rad_s"] = [
        [float(z.real), float(z.imag)] for z in ad
    ]
    out["velocity_loop_active_damping"]["peak_attenuation_dB"] = peak_attenuation_dB(
        p, tick_s=tick_s
    )
    return out


def analytic_summary(
    p: BallscrewParameters = _DEFAULT, tick_s: float = DRIVE_TICK_NS * 1e-9
) -> dict[str, Any]:
    """Expected modal values of the ballscrew drive, continuous and at the drive tick.

    Parameters
    ----------
    p : BallscrewParameters
        Plant and gains (default: docs/physics.md §1).
    tick_s : float
        Drive tick for the discrete values, s (125 µs).

    Returns
    -------
    dict
        ``{"continuous": S, "discrete": S, "tick_s": T, "parameters": {...}}`` where each
        ``S`` has ``open_loop.motor_mode``, ``open_loop.table_antiresonance``,
        ``velocity_loop`` and ``velocity_loop_active_damping`` (nested dicts with
        ``wn_rad_s``, ``zeta``, ``f_Hz``; the loops add ``poles_rad_s`` as [re, im] pairs
        and active damping adds ``peak_attenuation_dB``). Discrete values are the
        s-domain equivalents ln(z)/T. All values are plain floats (JSON-serialisable).
    """
    T = _check_tick(tick_s)
    return {
        "continuous": _summary(p, None),
        "discrete": _summary(p, T),
        "tick_s": T,
        "parameters": asdict(p),
    }
