"""The paper's LFT prediction: open-loop P from a low-gain experiment, closed loop for any gains.

A multivariable FRF ``P`` of the machine (tool-tip force and both motor torques in; tool
tip, motor velocities and linear scale out) is closed with the controller ``K`` by the
lower linear fractional transformation (paper eq. 3)::

    [z; y] = P [w; u],  u = K y   =>   z/w = F_l(P, K) = P11 + P12·K·(I − P22·K)⁻¹·P21

:func:`lower_lft` evaluates it batched over frequency. The controller is the P-PI cascade of
:mod:`cosim.analysis.rackpinion_controller` (the eight corrected transfer functions of
docs/physics.md §2, Tustin at the 8 kHz tick, the position P loop at 1 kHz with its transport
delay), so any (Kp, Ti, Kv, M_T) can be predicted from one measured ``P``:

* :func:`predict_closed_loop` / :func:`predict_compliance` close the velocity loop first
  (paper eq. 15) and then the position loop on the result (eq. 16). The linear model's
  closed loop (:func:`cosim.analysis.rackpinion_model.closed_loop_frf`) is this
  prediction of the model's own P.
* :func:`identify_open_loop` recovers ``P`` from closed-loop FRFs measured at low gains
  (paper §3.2: Kv 1, Ti 50 ms, Kp 0.05, preload 10 %), with the tool-tip force and
  torque chirps added to the drives' torque commands as inputs.
* :func:`closed_loop_experiment` gives the FRFs that experiment measures, from a ``P``
  (the model of the experiment, for tests and quick studies); :func:`from_tick_traces`
  brings FRFs estimated from the FMU's per-tick traces to the same conventions.

Where P ends and K begins is a :class:`PlantInterface`: P from the linear model
(:func:`plant_mimo_frf` of :func:`cosim.analysis.rackpinion_plant.plant_frf`) has the
torque applied to the motor as input and the true motor velocity as output, so the torque
hold and the encoder difference belong to K; P estimated from a drive's traces (commanded
torque, velocity actual) holds them already, and K must then leave them out.

:class:`MimoFrf` is the container for such matrices; :mod:`cosim.analysis.uff` writes and
reads it as UFF type 58 files, so FRFs measured on a real machine can stand in for the
simulated P.

This module holds the method (prediction, experiment, identification). Its building blocks
live in modules of their own and are importable from here as well: the container
(:mod:`cosim.analysis.mimo_frf`: :class:`Dof`, :class:`MimoFrf`), the LFT algebra
(:mod:`cosim.analysis.lft_algebra`: :func:`lower_lft`) and the controller blocks
(:mod:`cosim.analysis.rackpinion_controller`: :class:`PlantInterface` and the ``*_frf``
controllers).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cosim.analysis import rackpinion_plant as rp
from cosim.analysis.frf import Frf
from cosim.analysis.lft_algebra import first_singular_index, lower_lft, zoh_factor
from cosim.analysis.mimo_frf import Dof, MimoFrf
from cosim.analysis.rackpinion_controller import (
    ControllerSettings,
    PlantInterface,
    cascade_controller_frf,
    excitation_gain_frf,
    position_controller_frf,
    velocity_loop_controller_frf,
)
from cosim.analysis.rackpinion_plant import RackPinionParameters
from cosim.clock import DRIVE_TICK_NS
from cosim.errors import AnalysisError

__all__ = [
    "EXPERIMENT_INPUTS",
    "MEASURED_OUTPUTS",
    "PLANT_INPUTS",
    "PLANT_INPUT_UNITS",
    "PREDICTION_INPUTS",
    "TORQUE_OUTPUTS",
    "Dof",
    "MimoFrf",
    "PlantInterface",
    "cascade_controller_frf",
    "closed_loop_experiment",
    "excitation_gain_frf",
    "from_tick_traces",
    "identify_open_loop",
    "lower_lft",
    "plant_mimo_frf",
    "position_controller_frf",
    "predict_closed_loop",
    "predict_compliance",
    "velocity_loop_controller_frf",
]

#: Inputs of the open-loop P: tool-tip force (N) and the two motor torques (N m); the
#: exogenous input first, as the LFT partition wants (rackpinion_plant.plant_frf orders
#: its columns T_m1, T_m2, F_tool).
PLANT_INPUTS: tuple[str, ...] = ("F_tool", "T_m1", "T_m2")
PLANT_INPUT_UNITS: tuple[str, ...] = ("N", "N m", "N m")
#: Outputs of P the controllers use (rad/s, rad/s, m), in the order of the controller's inputs.
MEASURED_OUTPUTS: tuple[str, ...] = ("omega_m1", "omega_m2", "x_scale")
#: Inputs of the identification experiment: shaker force (N), and torque chirps (N m) added
#: to the master's and the slave's torque command (CiA 402 0x60B2 analogue, the paper's
#: "compiled cycle").
EXPERIMENT_INPUTS: tuple[str, ...] = ("F_tool", "T_exc1", "T_exc2")
#: Exogenous inputs of the predicted closed loop: force (N), position setpoint (m), M_T (N m).
PREDICTION_INPUTS: tuple[str, ...] = ("F_tool", "x_set", "M_T")
_PREDICTION_UNITS: tuple[str, ...] = ("N", "m", "N m")
#: Torque outputs appended to closed-loop results: the torques at P's torque inputs.
TORQUE_OUTPUTS: tuple[str, ...] = ("T_m1", "T_m2")

_DEFAULT_INTERFACE = PlantInterface()


# ============================================================================ model P


def plant_mimo_frf(
    p: RackPinionParameters,
    f_Hz: ArrayLike,
    outputs: Sequence[str] = ("x_tool", *MEASURED_OUTPUTS),
) -> MimoFrf:
    """The open-loop P of the linear model (:func:`rackpinion_plant.plant_frf`) as a MimoFrf.

    Inputs :data:`PLANT_INPUTS` (torques applied to the motors: :class:`PlantInterface`
    defaults), outputs chosen among :data:`rackpinion_plant.PLANT_OUTPUTS` (default
    ``x_tool`` and the measured outputs: the 4 x 3 P of the paper's Fig. 2b, with
    displacement in place of acceleration at the tool tip).

    Raises
    ------
    AnalysisError
        If an output is unknown or the grid is invalid.
    """
    units = {"theta_m1": "rad", "omega_m1": "rad/s", "theta_m2": "rad", "omega_m2": "rad/s",
             "x_carriage": "m", "v_carriage": "m/s", "a_carriage": "m/s2", "x_scale": "m",
             "x_tool": "m", "v_tool": "m/s", "a_tool": "m/s2", "F_mesh1": "N",
             "F_mesh2": "N"}  # fmt: skip
    for name in outputs:
        if name not in rp.PLANT_OUTPUTS:
            raise AnalysisError(f"no plant output {name!r}; outputs are {rp.PLANT_OUTPUTS}")
    f = np.atleast_1d(np.asarray(f_Hz, dtype=float))
    G = rp.plant_frf(p, f)
    rows = [rp.PLANT_OUTPUTS.index(n) for n in outputs]
    cols = [rp.PLANT_INPUTS.index(n) for n in PLANT_INPUTS]
    return MimoFrf(f, G[:, rows][:, :, cols], PLANT_INPUTS, tuple(outputs),
                   PLANT_INPUT_UNITS, tuple(units[n] for n in outputs))  # fmt: skip


# ============================================================================ prediction


def _require(m: MimoFrf, inputs: Sequence[str], outputs: Sequence[str], what: str) -> None:
    missing = [n for n in inputs if n not in m.input_names]
    missing += [n for n in outputs if n not in m.output_names]
    if missing:
        raise AnalysisError(f"{what} lacks {missing}; it has inputs {m.input_names} and "
                            f"outputs {m.output_names}")  # fmt: skip
    if not np.all(np.isfinite(m.H)):
        k, i, j = np.argwhere(~np.isfinite(m.H))[0]
        raise AnalysisError(
            f"{what} element {m.output_names[i]}/{m.input_names[j]} is not finite at "
            f"{m.f_Hz[k]} Hz (band-limit the FRF first)"
        )
    if np.any(m.f_Hz <= 0):
        raise AnalysisError(f"{what} holds f = {m.f_Hz[0]} Hz; frequencies must be > 0")


def predict_closed_loop(
    P: MimoFrf,
    settings: ControllerSettings,
    interface: PlantInterface = _DEFAULT_INTERFACE,
) -> MimoFrf:
    """The closed loop for the given gains from an open-loop P, velocity loop first.

    **Velocity loop** (paper Fig. 2, eq. 15): ``w = [F_tool, φ̇set, M_T]``, ``u = [T_m1,
    T_m2]``, measured ``v = [φ̇set, M_T, ω1, ω2]`` (the exogenous setpoints pass to the
    controller), ``K =`` :func:`velocity_loop_controller_frf`; the outputs are all of P's
    and the torques. **Position loop** on that result ``V`` (Fig. 3, eq. 16): ``w' =
    [F_tool, x_set, M_T]``, ``u' = φ̇set``, ``v' = x_set − x_scale``, ``K_pos =``
    :func:`position_controller_frf`.

    Parameters
    ----------
    P : MimoFrf
        Open-loop FRFs with inputs :data:`PLANT_INPUTS` and at least the outputs
        :data:`MEASURED_OUTPUTS` (any further outputs, e.g. ``x_tool`` or ``a_tool``, are
        carried through). Measured on a machine (:func:`identify_open_loop`, or read from
        UFF) or from a model (:func:`plant_mimo_frf`).
    settings : ControllerSettings
        Gains (Kp, Ti, Kv, preload PI) and rates to predict.
    interface : PlantInterface
        What P's torque inputs and velocity outputs are, and the pinion ratio.

    Returns
    -------
    MimoFrf
        Inputs :data:`PREDICTION_INPUTS`; outputs P's outputs then :data:`TORQUE_OUTPUTS`.

    Raises
    ------
    AnalysisError
        If P lacks a required signal, holds non-finite values or f <= 0, or a loop is not
        well posed.
    """
    _require(P, PLANT_INPUTS, MEASURED_OUTPUTS, "P")
    Pp = P.select(inputs=PLANT_INPUTS)
    f, G = Pp.f_Hz, Pp.H
    nf, ny = f.size, Pp.n_outputs
    o = {n: i for i, n in enumerate(Pp.output_names)}
    # velocity loop: rows [z = P outputs, T_m1, T_m2; v = phi_set, M_T, w1, w2],
    # columns [w = F_tool, phi_set, M_T; u = T_m1, T_m2]
    Pv = np.zeros((nf, ny + 2 + 4, 5), dtype=complex)
    Pv[:, :ny, 0] = G[:, :, 0]
    Pv[:, :ny, 3:] = G[:, :, 1:]
    Pv[:, ny, 3] = Pv[:, ny + 1, 4] = 1.0
    Pv[:, ny + 2, 1] = Pv[:, ny + 3, 2] = 1.0
    for row, name in ((ny + 4, "omega_m1"), (ny + 5, "omega_m2")):
        Pv[:, row, 0] = G[:, o[name], 0]
        Pv[:, row, 3:] = G[:, o[name], 1:]
    V = lower_lft(Pv, velocity_loop_controller_frf(settings, f, interface), n_u=2, n_y=4)
    # position loop: rows [z; v' = x_set - x_scale], columns [F_tool, x_set, M_T; phi_set]
    xs = o["x_scale"]
    Pq = np.zeros((nf, ny + 2 + 1, 4), dtype=complex)
    Pq[:, : ny + 2, 0] = V[:, :, 0]
    Pq[:, : ny + 2, 2] = V[:, :, 2]
    Pq[:, : ny + 2, 3] = V[:, :, 1]
    Pq[:, ny + 2, 0] = -V[:, xs, 0]
    Pq[:, ny + 2, 1] = 1.0
    Pq[:, ny + 2, 2] = -V[:, xs, 2]
    Pq[:, ny + 2, 3] = -V[:, xs, 1]
    k_pos = position_controller_frf(settings, f, interface)[:, None, None]
    Z = lower_lft(Pq, k_pos, n_u=1, n_y=1)
    return MimoFrf(f, Z, PREDICTION_INPUTS, Pp.output_names + TORQUE_OUTPUTS, _PREDICTION_UNITS,
                   Pp.output_units + PLANT_INPUT_UNITS[1:])  # fmt: skip


def predict_compliance(
    P: MimoFrf,
    settings: ControllerSettings,
    interface: PlantInterface = _DEFAULT_INTERFACE,
) -> Frf:
    """Predicted closed-loop tool-tip compliance x_tool/F_tool (m/N) for ``settings``.

    :func:`predict_closed_loop` of ``P`` (which must have the output ``x_tool``).

    Raises
    ------
    AnalysisError
        As :func:`predict_closed_loop`, or if P has no output ``x_tool``.
    """
    _require(P, (), ("x_tool",), "P")
    return predict_closed_loop(P, settings, interface).element("x_tool", "F_tool")


# ============================================================================ the experiment


def closed_loop_experiment(
    P: MimoFrf,
    settings: ControllerSettings,
    interface: PlantInterface = _DEFAULT_INTERFACE,
) -> MimoFrf:
    """The closed-loop FRFs the identification experiment measures, from a P.

    The axis holds position (``x_set = 0``) under the cascade ``K_c``
    (:func:`cascade_controller_frf`) while the shaker force and the torque chirps
    ``e = [T_exc1, T_exc2]`` excite it; ``u = K_c·y + E·e`` (:func:`excitation_gain_frf`).
    As one lower LFT on ``[w; e; u']`` with ``u = u' + E·e``::

        [y; u; y_m] = [[P_yw, P_yu·E, P_yu], [0, E, I], [P_mw, P_mu·E, P_mu]] · [w; e; u']

    Parameters
    ----------
    P, settings, interface
        As :func:`predict_closed_loop`.

    Returns
    -------
    MimoFrf
        Inputs :data:`EXPERIMENT_INPUTS`; outputs P's then :data:`TORQUE_OUTPUTS` (torques
        at P's torque inputs).

    Raises
    ------
    AnalysisError
        As :func:`predict_closed_loop`.
    """
    _require(P, PLANT_INPUTS, MEASURED_OUTPUTS, "P")
    Pp = P.select(inputs=PLANT_INPUTS)
    f, G = Pp.f_Hz, Pp.H
    nf, ny = f.size, Pp.n_outputs
    E = excitation_gain_frf(settings, f, interface)
    m = [Pp.output_names.index(n) for n in MEASURED_OUTPUTS]
    Pw, Pu = G[:, :, :1], G[:, :, 1:]
    Pa = np.zeros((nf, ny + 2 + 3, 5), dtype=complex)
    Pa[:, :ny, :1] = Pw
    Pa[:, :ny, 1:3] = Pu @ E
    Pa[:, :ny, 3:] = Pu
    Pa[:, ny : ny + 2, 1:3] = E
    Pa[:, ny : ny + 2, 3:] = np.eye(2)
    Pa[:, ny + 2 :, :] = Pa[:, m, :]
    T = lower_lft(Pa, cascade_controller_frf(settings, f, interface), n_u=2, n_y=3)
    return MimoFrf(f, T, EXPERIMENT_INPUTS, Pp.output_names + TORQUE_OUTPUTS,
                   ("N", "N m", "N m"), Pp.output_units + PLANT_INPUT_UNITS[1:])  # fmt: skip


def from_tick_traces(
    measured: MimoFrf,
    tick_s: float = DRIVE_TICK_NS * 1e-9,
    *,
    interface: PlantInterface = _DEFAULT_INTERFACE,
    force_inputs: Sequence[str] = ("F_tool",),
    torque_outputs: Sequence[str] = TORQUE_OUTPUTS,
) -> MimoFrf:
    """Bring FRFs estimated from the FMU's per-tick traces to this module's conventions.

    The rack-and-pinion FMU samples its ``tr_*`` outputs at the end of each tick, holds
    an input sample over its tick (the shaker force ``F_exc``) and traces the torque
    *command* held during the tick (``tr_torque*``). As sequences indexed by the tick
    (no aliasing, f ≪ 1/T), with ``H = H_zoh(jω, T)`` and ``e`` the torque chirps::

        y_k/F_k = G·H·e^{jωT}      y_k/e_k = G_e·e^{jωT}
        τ_k/F_k = T_τF·c_F         τ_k/e_k = T_τe·c_e

    where G, T_τ are the responses of :func:`closed_loop_experiment` (continuous force,
    torques at P's torque inputs) and ``(c_F, c_e) = (1, 1/H)`` when P's torque input is
    the applied torque (hold outside P, the default interface) or ``(H, 1)`` when it is
    the command (``interface.torque_hold_in_plant``). This divides those factors out.

    Parameters
    ----------
    measured : MimoFrf
        FRFs of traced outputs per excitation sequence (e.g. H1 of ``tr_x_tool`` against
        the ``F_exc`` samples).
    tick_s : float
        Drive tick T, s.
    interface : PlantInterface
        The interface P will be identified and predicted with. The FMU traces true motor
        velocities, so ``velocity_difference_in_plant`` must be False.
    force_inputs : sequence of str
        Inputs held over the tick as a continuous force (the others are torque chirps).
    torque_outputs : sequence of str
        Outputs that are traced torque commands.

    Returns
    -------
    MimoFrf
        The same matrix in the conventions of :func:`identify_open_loop`.

    Raises
    ------
    AnalysisError
        If ``tick_s`` is not finite and > 0, or the interface expects velocity actual
        values.
    """
    if not (np.isfinite(tick_s) and tick_s > 0):
        raise AnalysisError(f"tick_s = {tick_s} must be finite and > 0")
    if interface.velocity_difference_in_plant:
        raise AnalysisError("the FMU traces true motor velocities (tr_omega_m*); use an "
                            "interface with velocity_difference_in_plant=False")  # fmt: skip
    f = measured.f_Hz
    h = zoh_factor(f, tick_s)
    advance = np.exp(1j * 2.0 * np.pi * f * tick_s)
    held = interface.torque_hold_in_plant
    H = measured.H.copy()
    for i, name in enumerate(measured.output_names):
        for j, inp in enumerate(measured.input_names):
            force = inp in force_inputs
            if name in torque_outputs:
                if force and held:
                    H[:, i, j] /= h
                elif not force and not held:
                    H[:, i, j] *= h
            else:
                H[:, i, j] /= advance * (h if force else 1.0)
    return replace(measured, H=H)


def _solve_right(T: NDArray[np.complex128], U: NDArray[np.complex128],
                 f: NDArray[np.float64]) -> NDArray[np.complex128]:  # fmt: skip
    """``T·U⁻¹`` per frequency (``U^T·X^T = T^T``)."""
    bad = first_singular_index(U)
    if bad >= 0:
        raise AnalysisError(
            f"the plant-input FRF matrix is singular at {f[bad]} Hz: the experiment does "
            "not separate the inputs there"
        )
    X = np.linalg.solve(np.swapaxes(U, 1, 2), np.swapaxes(T, 1, 2))
    return np.asarray(np.swapaxes(X, 1, 2), dtype=complex)


def identify_open_loop(
    closed_loop: MimoFrf,
    settings: ControllerSettings | None,
    interface: PlantInterface = _DEFAULT_INTERFACE,
) -> MimoFrf:
    """Recover the open-loop P from closed-loop FRFs of the low-gain experiment.

    The experiment's inputs are ``r = [w; e]`` (:data:`EXPERIMENT_INPUTS`: shaker force,
    torque chirps) and it measures ``T = y/r`` for the plant outputs ``y``. With P's inputs
    ``[w; u]`` as functions of ``r``, ``[w; u] = U·r``, the plant satisfies ``T = P·U``,
    so (the paper's eqs. 17–19, ``G = X·inv(U)``, with every input at once)::

        P = T·U⁻¹,   U = [[I, 0], [T_uw, T_ue]]

    ``T_u`` (the torques per input) is either

    * computed from the known low-gain controller (``settings`` given): ``u = K_c·y_m +
      E·e`` gives ``T_uw = K_c·T_mw`` and ``T_ue = K_c·T_me + E``
      (:func:`cascade_controller_frf`, :func:`excitation_gain_frf`; ``y_m`` the
      :data:`MEASURED_OUTPUTS` rows of T); or
    * measured (``settings`` None): ``closed_loop`` must have the outputs
      :data:`TORQUE_OUTPUTS`, the torques at P's torque inputs (per ``interface``).

    ``U`` is block triangular with ``T_ue = (I − K_c·P_mu)⁻¹·E``, so it is invertible
    whenever the loop is well posed and the chirps reach the motors (E ≈ H_zoh·I); at low
    gains it is close to ``I``, so noise on T is hardly amplified (the paper's reason for
    identifying at low gains).

    Parameters
    ----------
    closed_loop : MimoFrf
        Inputs exactly :data:`EXPERIMENT_INPUTS`; outputs at least
        :data:`MEASURED_OUTPUTS` (``x_tool`` and others are identified too).
    settings : ControllerSettings or None
        The controller during the experiment (paper: Kp 0.05, Ti 50 ms, Kv 1, preload
        10 %), or None to use the measured torques.
    interface : PlantInterface
        What P's torque inputs and velocity outputs are (as for the prediction).

    Returns
    -------
    MimoFrf
        P with inputs :data:`PLANT_INPUTS`, outputs those of ``closed_loop`` other than
        :data:`TORQUE_OUTPUTS`; no coherence.

    Raises
    ------
    AnalysisError
        If inputs or outputs are missing, values are not finite, or ``U`` is singular.
    """
    if closed_loop.input_names != EXPERIMENT_INPUTS:
        raise AnalysisError(f"closed_loop inputs are {closed_loop.input_names}; expected "
                            f"{EXPERIMENT_INPUTS}")  # fmt: skip
    need = MEASURED_OUTPUTS + (TORQUE_OUTPUTS if settings is None else ())
    _require(closed_loop, (), need, "closed_loop")
    keep = [n for n in closed_loop.output_names if n not in TORQUE_OUTPUTS]
    Ty = closed_loop.select(outputs=keep)
    f, T = Ty.f_Hz, Ty.H
    nf = f.size
    U = np.zeros((nf, 3, 3), dtype=complex)
    U[:, 0, 0] = 1.0
    if settings is None:
        U[:, 1:, :] = closed_loop.select(outputs=TORQUE_OUTPUTS).H
    else:
        Tm = closed_loop.select(outputs=MEASURED_OUTPUTS).H
        Kc = cascade_controller_frf(settings, f, interface)
        U[:, 1:, :] = Kc @ Tm
        U[:, 1:, 1:] += excitation_gain_frf(settings, f, interface)
    return MimoFrf(f, _solve_right(T, U, f), PLANT_INPUTS, Ty.output_names, PLANT_INPUT_UNITS,
                   Ty.output_units, None, None, Ty.output_dofs)  # fmt: skip
