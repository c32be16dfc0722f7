"""Linear model of the rack-and-pinion master–slave axis with its P-PI cascade (docs/physics.md §2).

**Plant** (:mod:`cosim.analysis.rackpinion_plant`: the FMU ``fmus/rackpinion`` without
backlash, or with every pinion engaged). Two motors (angles θ1, θ2) drive one carriage
(x_c) through mesh springs at the rack, ``F_i = k_i·(r·θ_i − x_c) + c_i·(r·θ̇_i − ẋ_c)``
with ``c_i = 2·ζ_mesh·√(k_i·J_i/r²)``, ``J_i·θ̈_i = T_i − r·F_i``. The structure on the
carriage is a floating-frame modal table (mass m_j, stiffness k_j, damping ratio ζ_j,
participation φ_tip at the tool tip and φ_car at the carriage)::

    m_j q̈_j + c_j q̇_j + k_j q_j = φ_tip,j F_tool − φ_car,j m_j ẍ_c
    m_c ẍ_c = F_1 + F_2 − b ẋ_c + (1 − Σ φ_car,j φ_tip,j) F_tool + Σ φ_car,j (c_j q̇_j + k_j q_j)
    x_tool = x_c + Σ φ_tip,j q_j

The defaults reproduce Table 2 of the paper: the ram (448 kg on 20.94 N/µm, ζ 2.23 %,
driven by the carriage) and the 32 Hz mode (1000 kg, ζ 3 %, at the tool tip only).
:func:`rackpinion_parameters_from_plant` builds the plant from the FMU's parameter values
(the modal table included) and lists what of them the linear model does not represent.

**Controller** (:mod:`cosim.analysis.rackpinion_controller`): velocity PIs M (master) and
S (slave) on the motor velocities (rad/s), the torque-equalisation PI Q with weights K_TM,
K_TS (:mod:`drivers.preload`), and a position P loop ``φ̇set = Kv·(x_set − x_scale)/r`` on
the linear scale.

Two evaluations:

* :func:`closed_loop_ss` is the continuous-time closed loop (python-control state space);
  its poles are the values docs/physics.md quotes (35.66 Hz, 3.20 % at Kp 0.5, ...).
* :func:`closed_loop_frf` follows the paper's prediction method: the plant FRF matrix ``P``
  closed with the lower LFT ``F_l(P, K) = P11 + P12·K·(I − P22·K)⁻¹·P21``, velocity loop
  first, then position loop (:func:`cosim.analysis.lft.predict_closed_loop` of the model's
  P), each controller Tustin-discretised at its own rate (8 kHz, 1 kHz) and evaluated at
  ``z = exp(jωT)``. As run by the firmware (``fmus/rackpinion/model.c``) the torque is held
  over each tick (factor ``H_zoh(jω) = (1 − e^{−jωT})/(jωT)``), the velocity feedback is the
  backward difference of the sampled motor angle (another ``H_zoh``), and the position
  command is computed from the scale value latched one bus cycle earlier and held over the
  cycle (``e^{−jω·d·T_pos}·H_zoh,pos``). Sampler aliasing is neglected (it is far below the
  35 Hz mode at these rates).

The plant's and the controller's names (:class:`RackPinionParameters`,
:class:`ControllerSettings`, :func:`plant_ss`, ...) are importable from here.
"""

from __future__ import annotations

import re
from collections.abc import Mapping

import control as ct
import numpy as np
from numpy.typing import ArrayLike, NDArray

from cosim.analysis.frf import Frf
from cosim.analysis.lft import plant_mimo_frf, predict_closed_loop
from cosim.analysis.modal import Mode, fit_modes, modes_from_roots
from cosim.analysis.rackpinion_controller import (
    ControllerSettings,
    PlantInterface,
    kv_from_m_per_min_per_mm,
    velocity_controller_frf,
)
from cosim.analysis.rackpinion_plant import (
    DEFAULT_MODES,
    MAX_MODES,
    PLANT_INPUTS,
    PLANT_OUTPUTS,
    ModeRow,
    RackPinionParameters,
    frequency_grid,
    plant_frf,
    plant_ss,
)
from cosim.errors import AnalysisError

__all__ = [
    "CLOSED_LOOP_OUTPUTS",
    "CONTROLLER_PARAMETER_PREFIXES",
    "DEFAULT_GRID_HZ",
    "DEFAULT_MODES",
    "IRRELEVANT_PARAMETERS",
    "MAX_MODES",
    "MODELLED_PARAMETERS",
    "MODE_FIELDS",
    "NONLINEAR_PARAMETERS",
    "PLANT_INPUTS",
    "PLANT_OUTPUTS",
    "ControllerSettings",
    "ModeRow",
    "RackPinionParameters",
    "closed_loop_frf",
    "closed_loop_modes",
    "closed_loop_ss",
    "kv_from_m_per_min_per_mm",
    "plant_frf",
    "plant_ss",
    "rackpinion_parameters_from_plant",
    "tool_tip_compliance",
    "tool_tip_modes",
    "velocity_controller_frf",
]

_DEFAULT_PLANT = RackPinionParameters()
_DEFAULT_CONTROLLER = ControllerSettings()
#: The shaker test's band (paper §3: chirp 25 -> 100 Hz) on a 0.1 Hz grid.
DEFAULT_GRID_HZ: NDArray[np.float64] = np.linspace(25.0, 100.0, 751)
DEFAULT_GRID_HZ.setflags(write=False)


# ------------------------------------------------------------------ from the plant's values

#: Scalar plant parameters of ``fmus/rackpinion/variables.toml`` the model takes over
#: (:class:`RackPinionParameters`), with ``n_modes``, the rows of the modal table in use.
MODELLED_PARAMETERS: tuple[str, ...] = (
    "J_m1", "J_m2", "r_pinion", "k_mesh1", "k_mesh2", "zeta_mesh", "m_carriage", "b_guide",
    "n_modes",
)  # fmt: skip
#: Columns of the modal table: ``mode<j>_<field>`` for j = 1..:data:`MAX_MODES`; the rows
#: up to ``n_modes`` are taken over, the FMU ignores the others.
MODE_FIELDS: tuple[str, ...] = ("m", "k", "zeta", "phi_tip", "phi_carriage")
#: Nonlinear plant parameters, reported as not modelled when not 0: the backlash dead
#: zones (the linear model holds while both pinions stay engaged).
NONLINEAR_PARAMETERS: tuple[str, ...] = ("backlash1", "backlash2")
#: Plant parameters without effect on the linear dynamics the model describes, and why.
IRRELEVANT_PARAMETERS: Mapping[str, str] = {
    "scale_resolution": "quantisation of the linear scale (a sensor, not the dynamics)",
    "max_substep": "sub-step of the FMU's RK4 integrator",
    "tick": "drive tick (the controller settings hold the sampling periods)",
}
#: Prefixes of the two drives' firmware and of the preload controller in the FMU: the
#: controller, which the model takes from :class:`ControllerSettings`, not from the plant.
CONTROLLER_PARAMETER_PREFIXES: tuple[str, ...] = ("fw1_", "fw2_", "pl_")

_MODE_NAME = re.compile(r"mode(\d+)_(" + "|".join(MODE_FIELDS) + r")")


def _value_text(value: object) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int):
        return str(value)
    return f"{float(value):g}"  # type: ignore[arg-type]


def rackpinion_parameters_from_plant(
    values: Mapping[str, float],
) -> tuple[RackPinionParameters, list[str]]:
    """The linear plant as the FMU runs it, and what of the plant the model does not represent.

    Every name of ``values`` is accounted for: taken over (:data:`MODELLED_PARAMETERS`,
    the modal table ``mode<j>_*`` of :data:`MODE_FIELDS`), checked
    (:data:`NONLINEAR_PARAMETERS`), without effect on the linear dynamics
    (:data:`IRRELEVANT_PARAMETERS`, and the table rows beyond ``n_modes``, which the FMU
    ignores), or a controller parameter (:data:`CONTROLLER_PARAMETER_PREFIXES`). Any other
    name, e.g. a parameter added to the FMU's variable table later, is reported as not
    modelled.

    Parameters
    ----------
    values : mapping
        Every plant parameter of the FMU by name, as read from the running FMU (e.g.
        ``{n: slave.get(n) for n in parameter_names}``); firmware and preload parameters
        may be included.

    Returns
    -------
    (RackPinionParameters, list of str)
        The plant (the modal table rows 1..n_modes, backlash included so that
        :func:`closed_loop_frf` checks the operating point), and one sentence per plant
        parameter the model does not represent at its current value (empty when the model
        is the plant's linear dynamics).

    Raises
    ------
    AnalysisError
        If a scalar of :data:`MODELLED_PARAMETERS` or a column of a row in use is missing,
        or a value is invalid for the model.
    """
    missing = [n for n in MODELLED_PARAMETERS if n not in values]
    n_modes = int(values["n_modes"]) if "n_modes" in values else 0
    if not 0 <= n_modes <= MAX_MODES:
        raise AnalysisError(f"n_modes = {n_modes} must be in 0..{MAX_MODES}")
    missing += [f"mode{j}_{c}" for j in range(1, n_modes + 1) for c in MODE_FIELDS
                if f"mode{j}_{c}" not in values]  # fmt: skip
    if missing:
        raise AnalysisError(f"the plant values lack {missing}")
    unmodelled: list[str] = []
    for name, value in values.items():
        if name in MODELLED_PARAMETERS or name in IRRELEVANT_PARAMETERS:
            continue
        if name.startswith(CONTROLLER_PARAMETER_PREFIXES):
            continue
        row = _MODE_NAME.fullmatch(name)
        if row is not None and 1 <= int(row.group(1)) <= MAX_MODES:
            continue  # in use (taken over below) or a row the FMU ignores
        if name in NONLINEAR_PARAMETERS:
            if float(value) != 0.0:
                unmodelled.append(
                    f"{name} = {_value_text(value)} m (dead zone of pinion {name[-1]}: "
                    "nonlinear, not modelled; the model assumes the pinion stays engaged "
                    "under the tension torque)"
                )
            continue
        unmodelled.append(f"{name} = {_value_text(value)} (a plant parameter the analytic "
                          "model does not know: not modelled)")  # fmt: skip
    modes = tuple(
        ModeRow(*(float(values[f"mode{j}_{c}"]) for c in MODE_FIELDS))
        for j in range(1, n_modes + 1)
    )
    scalars = {n: float(values[n]) for n in MODELLED_PARAMETERS if n != "n_modes"}
    p = RackPinionParameters(
        **scalars, modes=modes, backlash1=float(values.get("backlash1", 0.0)),
        backlash2=float(values.get("backlash2", 0.0)),
    )  # fmt: skip
    return p, unmodelled


# ------------------------------------------------------------------------------ closed loop

#: Outputs of :func:`closed_loop_frf`.
CLOSED_LOOP_OUTPUTS: tuple[str, ...] = ("x_tool", "a_tool", "x_scale", "omega_m1", "omega_m2",
                                        "torque1", "torque2")  # fmt: skip
_CL_UNITS = ("m", "m/s2", "m", "rad/s", "rad/s", "N m", "N m")
#: The plant outputs closed_loop_frf carries through the LFTs (CLOSED_LOOP_OUTPUTS without
#: the torques, which the prediction appends).
_CL_PLANT_OUTPUTS = CLOSED_LOOP_OUTPUTS[:5]


def _check_engaged(p: RackPinionParameters, c: ControllerSettings) -> None:
    if (p.backlash1 > 0 or p.backlash2 > 0) and c.tension_torque_Nm <= 0:
        raise AnalysisError(
            f"backlash ({p.backlash1}, {p.backlash2}) m with tension torque "
            f"{c.tension_torque_Nm} N m: the pinions float in their backlash, so there is no "
            "linear operating point; set tension_torque_Nm > 0"
        )


def closed_loop_frf(
    p: RackPinionParameters = _DEFAULT_PLANT,
    c: ControllerSettings = _DEFAULT_CONTROLLER,
    f_Hz: ArrayLike = DEFAULT_GRID_HZ,
) -> Frf:
    """Closed-loop response to the tool-tip force, by the paper's two LFTs.

    :func:`cosim.analysis.lft.predict_closed_loop` of the model's open-loop P
    (:func:`cosim.analysis.lft.plant_mimo_frf`, torques applied to the motors and true
    motor velocities: the holds and the encoder difference belong to the controller).
    Velocity loop: ``w = [F_tool, φ̇set, M_T]``, ``u = [τ1, τ2]``, ``v = [φ̇set, M_T, ω1,
    ω2]``, ``K =`` :func:`velocity_controller_frf`. Position loop on the result ``V``:
    ``w' = [F_tool, x_set]``, ``u' = φ̇set``, ``v' = x_set − x_scale``,
    ``K_pos = Kv/r · e^{−jω·d·T_pos} · H_zoh,pos`` (Kv/r without ``sampled``).

    Parameters
    ----------
    p : RackPinionParameters
        Plant.
    c : ControllerSettings
        Gains and rates.
    f_Hz : array_like
        Frequencies, Hz.

    Returns
    -------
    Frf
        Input ``F_tool`` (N); outputs :data:`CLOSED_LOOP_OUTPUTS` (x_tool/F_tool is the
        tool-tip compliance in m/N).

    Raises
    ------
    AnalysisError
        If the grid is invalid, backlash without tension torque leaves no operating point,
        or a loop is not well posed.
    """
    _check_engaged(p, c)
    f = frequency_grid(f_Hz)
    P = plant_mimo_frf(p, f, _CL_PLANT_OUTPUTS)
    Z = predict_closed_loop(P, c, PlantInterface(r_pinion_m_per_rad=p.r_pinion))
    return Frf(f, Z.H[:, :, 0], None, input_label="F_tool", output_labels=CLOSED_LOOP_OUTPUTS,
               input_unit="N", output_units=_CL_UNITS)  # fmt: skip


def tool_tip_compliance(
    p: RackPinionParameters = _DEFAULT_PLANT,
    c: ControllerSettings = _DEFAULT_CONTROLLER,
    f_Hz: ArrayLike = DEFAULT_GRID_HZ,
) -> Frf:
    """Tool-tip compliance x_tool/F_tool (m/N) of the closed loop (:func:`closed_loop_frf`)."""
    return closed_loop_frf(p, c, f_Hz).output("x_tool")


def tool_tip_modes(
    p: RackPinionParameters = _DEFAULT_PLANT,
    c: ControllerSettings = _DEFAULT_CONTROLLER,
    f_Hz: ArrayLike = DEFAULT_GRID_HZ,
    *,
    band_Hz: tuple[float, float] = (25.0, 100.0),
    n_modes: int = 2,
) -> list[Mode]:
    """Modes of the tool-tip compliance by :func:`cosim.analysis.modal.fit_modes`.

    As in the paper's Table 2: the 35 Hz mode fitted together with the 32 Hz mode (so it
    does not bias ζ), with residual terms, on the band of the shaker test (25–100 Hz).

    Returns
    -------
    list of Mode
        Ascending frequency, with modal stiffness (N/m) and modal mass (kg).
    """
    frf = tool_tip_compliance(p, c, f_Hz)
    return fit_modes(frf, band_Hz, n_modes, frf_kind="compliance", weights="uniform").modes


# ---------------------------------------------------------------------- continuous closed loop


def closed_loop_ss(
    p: RackPinionParameters = _DEFAULT_PLANT, c: ControllerSettings = _DEFAULT_CONTROLLER
) -> ct.StateSpace:
    """The continuous closed loop (continuous PIs, no holds or delays), as a state space.

    The equalisation loop is algebraic in continuous time too (all three PIs have
    feedthrough); it is solved exactly. States: the plant's, then ``int_e1``, ``int_e2``
    (velocity errors, rad) and ``int_eQ`` (torque error, N m s).

    Inputs ``F_tool`` (N), ``x_set`` (m), ``M_T`` (N m); outputs ``x_tool``, ``x_scale``
    (m), ``torque1``, ``torque2`` (N m), ``omega_m1``, ``omega_m2`` (rad/s).
    """
    _check_engaged(p, c)
    plant = plant_ss(p)
    A, B, C, D = (np.asarray(m, dtype=float) for m in (plant.A, plant.B, plant.C, plant.D))
    o = {name: i for i, name in enumerate(PLANT_OUTPUTS)}
    if np.any(D[[o["omega_m1"], o["omega_m2"], o["x_scale"]]]):
        raise AnalysisError("the measured outputs must not feed through")  # by construction
    n = A.shape[0]
    N = n + 3
    kps, tis = c.slave_gains
    K_TM, K_TS = c.preload.K_TM, c.preload.K_TS
    kq, kiq = c.preload.Kp, c.preload.Kp / c.preload.Ti_s
    # signals as rows over [state (N), inputs F_tool, x_set, M_T]
    def zero() -> NDArray[np.float64]:
        return np.zeros(N + 3)

    w1, w2, xs = zero(), zero(), zero()
    w1[:n], w2[:n], xs[:n] = C[o["omega_m1"]], C[o["omega_m2"]], C[o["x_scale"]]
    phi_set = (c.Kv / p.r_pinion) * (-xs)
    phi_set[N + 1] += c.Kv / p.r_pinion
    # unknowns [tau1, tau2, u]:  tau1 = Kp(phi_set + u - w1) + Ki1 I1,
    # tau2 = Kps(phi_set - u - w2) + Ki2 I2,  u = kq (M_T - K_TM tau1 + K_TS tau2) + kiq IQ
    L = np.array([[1.0, 0.0, -c.Kp], [0.0, 1.0, kps], [kq * K_TM, -kq * K_TS, 1.0]])
    R = np.zeros((3, N + 3))
    R[0] = c.Kp * (phi_set - w1)
    R[0, n] += c.Kp / c.Ti_s
    R[1] = kps * (phi_set - w2)
    R[1, n + 1] += kps / tis
    R[2, n + 2] = kiq
    R[2, N + 2] = kq
    tau1, tau2, u = np.linalg.solve(L, R)
    e1 = phi_set + u - w1
    e2 = phi_set - u - w2
    eQ = -(K_TM * tau1 - K_TS * tau2)
    eQ[N + 2] += 1.0
    Acl = np.zeros((N, N))
    Bcl = np.zeros((N, 3))
    drive = B[:, :2] @ np.vstack([tau1, tau2])  # plant inputs T_m1, T_m2
    Acl[:n, :n] = A + drive[:, :n]
    Acl[:n, n:] = drive[:, n:N]
    Bcl[:n] = drive[:, N:]
    Bcl[:n, 0] += B[:, 2]
    for i, e in enumerate((e1, e2, eQ)):
        Acl[n + i] = e[:N]
        Bcl[n + i] = e[N:]
    Ccl = np.zeros((6, N))
    Dcl = np.zeros((6, 3))
    for i, name in enumerate(("x_tool", "x_scale")):
        Ccl[i, :n] = C[o[name]]
        Dcl[i, 0] = D[o[name], 2]
    for i, t in enumerate((tau1, tau2)):
        Ccl[2 + i], Dcl[2 + i] = t[:N], t[N:]
    Ccl[4], Ccl[5] = w1[:N], w2[:N]
    return ct.ss(Acl, Bcl, Ccl, Dcl, inputs=["F_tool", "x_set", "M_T"],
                 outputs=["x_tool", "x_scale", "torque1", "torque2", "omega_m1", "omega_m2"],
                 states=list(plant.state_labels) + ["int_e1", "int_e2", "int_eQ"],
                 name="rackpinion_closed_loop")  # fmt: skip


def closed_loop_modes(
    p: RackPinionParameters = _DEFAULT_PLANT,
    c: ControllerSettings = _DEFAULT_CONTROLLER,
    band_Hz: tuple[float, float] = (25.0, 50.0),
) -> list[Mode]:
    """Oscillating poles of :func:`closed_loop_ss` with f_n in ``band_Hz``, ascending.

    (Pole modes carry no modal stiffness or mass; use :func:`tool_tip_modes` for those.)
    """
    poles = np.linalg.eigvals(np.asarray(closed_loop_ss(p, c).A))
    return [m for m in modes_from_roots(poles) if band_Hz[0] <= m.f_Hz <= band_Hz[1]]
