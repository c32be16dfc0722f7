"""The P-PI cascade with torque equalisation of the rack-and-pinion axis, as FRFs
(docs/physics.md §2).

Velocity PIs M (master) and S (slave) on the motor velocities (rad/s), the
torque-equalisation PI Q with weights K_TM, K_TS (:mod:`drivers.preload`), and a position P
loop ``φ̇set = Kv·(x_set − x_scale)/r`` on the linear scale (:class:`ControllerSettings`).

As run by the firmware, each controller is Tustin-discretised at its own rate (8 kHz,
1 kHz) and evaluated at ``z = exp(jωT)``: the torque is held over each tick (factor
``H_zoh(jω) = (1 − e^{−jωT})/(jωT)``), the velocity feedback is the backward difference of
the sampled motor angle (another ``H_zoh``), and the position command is computed from the
scale value latched one bus cycle earlier and held over the cycle
(``e^{−jω·d·T_pos}·H_zoh,pos``). Sampler aliasing is neglected (it is far below the 35 Hz
mode at these rates).

These are the controller blocks ``K`` of the lower LFTs (:mod:`cosim.analysis.lft`); where
the plant P ends and K begins is a :class:`PlantInterface`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cosim.analysis.lft_algebra import zoh_factor
from cosim.analysis.rackpinion_plant import RackPinionParameters, frequency_grid
from cosim.clock import BUS_CYCLE_NS, DRIVE_TICK_NS
from cosim.errors import AnalysisError
from drivers.preload import PreloadGains, equalisation_responses, pi_tustin_response

__all__ = [
    "ControllerSettings",
    "PlantInterface",
    "cascade_controller_frf",
    "excitation_gain_frf",
    "kv_from_m_per_min_per_mm",
    "position_controller_frf",
    "velocity_controller_frf",
    "velocity_loop_controller_frf",
]

_DEFAULT_R_PINION = RackPinionParameters().r_pinion


def kv_from_m_per_min_per_mm(kv: float) -> float:
    """Position loop gain in 1/s from the CNC's (m/min)/mm (1 (m/min)/mm = 16.67 1/s)."""
    return kv * 1000.0 / 60.0


@dataclass(frozen=True)
class ControllerSettings:
    """The P-PI cascade with torque equalisation (defaults: Table 2's Kp = 1 row).

    Attributes
    ----------
    Kp : float
        Velocity PI gain of the master, N m s/rad.
    Ti_s : float
        Velocity PI integral time of the master, s.
    Kv : float
        Position loop gain, 1/s (:func:`kv_from_m_per_min_per_mm`: 1 (m/min)/mm = 16.67).
    tension_torque_Nm : float
        M_T, N m (10 % of 70 N m). It sets the operating point only: the linear model's
        compliance does not depend on it, but with backlash it must be > 0 to keep both
        pinions engaged.
    preload : PreloadGains
        Torque-equalisation gains and weights.
    Kp_slave, Ti_slave_s : float or None
        Slave PI; None: the same as the master (as in the paper).
    velocity_tick_s : float
        Velocity loop sampling period, s (8 kHz).
    position_cycle_s : float
        Position loop sampling period, s (1 kHz).
    position_delay_cycles : int
        Bus cycles between latching the scale and applying the command (1 in lockstep:
        docs/architecture.md "One bus cycle").
    sampled : bool
        False: continuous controllers, no holds and delays (the paper's idealisation).
    """

    Kp: float = 1.0
    Ti_s: float = 0.010
    Kv: float = 1000.0 / 60.0
    tension_torque_Nm: float = 7.0
    preload: PreloadGains = field(default_factory=PreloadGains)
    Kp_slave: float | None = None
    Ti_slave_s: float | None = None
    velocity_tick_s: float = DRIVE_TICK_NS * 1e-9
    position_cycle_s: float = BUS_CYCLE_NS * 1e-9
    position_delay_cycles: int = 1
    sampled: bool = True

    def __post_init__(self) -> None:
        for name in ("Kp", "Ti_s", "Kv", "tension_torque_Nm", "velocity_tick_s",
                     "position_cycle_s"):  # fmt: skip
            value = getattr(self, name)
            if not np.isfinite(value) or value < 0:
                raise AnalysisError(f"{name} = {value} must be finite and >= 0")
        for name in ("Ti_s", "velocity_tick_s", "position_cycle_s"):
            if getattr(self, name) <= 0:
                raise AnalysisError(f"{name} = {getattr(self, name)} must be > 0")
        for name in ("Kp_slave", "Ti_slave_s"):
            value = getattr(self, name)
            if value is not None and (not np.isfinite(value) or value <= 0):
                raise AnalysisError(f"{name} = {value} must be finite and > 0 (or None)")
        if self.position_delay_cycles < 0:
            raise AnalysisError(
                f"position_delay_cycles = {self.position_delay_cycles} must be >= 0"
            )

    @property
    def slave_gains(self) -> tuple[float, float]:
        """(Kp, Ti_s) of the slave PI."""
        kp = self.Kp if self.Kp_slave is None else self.Kp_slave
        ti = self.Ti_s if self.Ti_slave_s is None else self.Ti_slave_s
        return kp, ti


def velocity_controller_frf(c: ControllerSettings, f_Hz: ArrayLike) -> NDArray[np.complex128]:
    """The velocity controller with torque equalisation as a continuous-equivalent FRF.

    Rows ``τ1, τ2`` (N m); columns ``φ̇set, M_T, ω1, ω2`` where ω_i is the true motor
    velocity (rad/s). The eight corrected transfer functions
    (:func:`drivers.preload.equalisation_responses`) with M, S, Q Tustin-discretised at the
    tick; with ``c.sampled`` the torque hold multiplies every column and the
    encoder difference the ω columns (both ``H_zoh``).

    Returns
    -------
    ndarray of complex, shape (n_f, 2, 4)
    """
    f = frequency_grid(f_Hz)
    T = c.velocity_tick_s if c.sampled else None
    kps, tis = c.slave_gains
    M = pi_tustin_response(c.Kp, c.Ti_s, f, T)
    S = pi_tustin_response(kps, tis, f, T)
    Q = pi_tustin_response(c.preload.Kp, c.preload.Ti_s, f, T)
    K = equalisation_responses(M, S, Q, c.preload.K_TM, c.preload.K_TS)
    if c.sampled:
        h = zoh_factor(f, c.velocity_tick_s)
        K = K * h[:, None, None]
        K[:, :, 2:] *= h[:, None, None]
    return K


@dataclass(frozen=True)
class PlantInterface:
    """Where the measured P ends and the controller begins.

    Attributes
    ----------
    r_pinion_m_per_rad : float
        Rack travel per motor radian, m/rad: the CNC's conversion of the position loop's
        velocity command to a motor speed (``φ̇set = Kv·(x_set − x_scale)/r``).
    torque_hold_in_plant : bool
        False: P's torque inputs are the torques applied to the motors (the linear model);
        the drive's hold of its torque command over each tick ``H_zoh`` is part of K.
        True: P's torque inputs are the drives' torque commands (traced torque), so P holds
        it already.
    velocity_difference_in_plant : bool
        False: P's velocity outputs are the true motor velocities; the firmware's backward
        difference of the sampled encoder (``H_zoh`` again) is part of K. True: they are the
        drives' velocity actual values.

    Only meaningful with ``ControllerSettings.sampled`` (continuous controllers hold no
    sampler). :meth:`drive_traces` is the interface of P measured from drive traces.
    """

    r_pinion_m_per_rad: float = _DEFAULT_R_PINION
    torque_hold_in_plant: bool = False
    velocity_difference_in_plant: bool = False

    def __post_init__(self) -> None:
        r = self.r_pinion_m_per_rad
        if not (np.isfinite(r) and r > 0):
            raise AnalysisError(f"r_pinion_m_per_rad = {r} must be finite and > 0")

    @classmethod
    def drive_traces(cls, r_pinion_m_per_rad: float = _DEFAULT_R_PINION) -> PlantInterface:
        """P estimated from the drives' commanded-torque and velocity-actual traces."""
        return cls(r_pinion_m_per_rad, True, True)


def velocity_loop_controller_frf(
    c: ControllerSettings, f_Hz: ArrayLike, interface: PlantInterface = PlantInterface()
) -> NDArray[np.complex128]:
    """The velocity controller with torque equalisation, as K of the velocity-loop LFT.

    :func:`velocity_controller_frf` (rows τ1, τ2; columns φ̇set, M_T,
    ω1, ω2), without the torque hold and/or the encoder difference when P already holds
    them (:class:`PlantInterface`).

    Returns
    -------
    ndarray of complex, shape (n_f, 2, 4)
    """
    f = np.atleast_1d(np.asarray(f_Hz, dtype=float))
    K = velocity_controller_frf(c, f)
    if c.sampled:
        h = zoh_factor(f, c.velocity_tick_s)[:, None, None]
        if interface.torque_hold_in_plant:
            K = K / h
        if interface.velocity_difference_in_plant:
            K[:, :, 2:] = K[:, :, 2:] / h
    return K


def position_controller_frf(
    c: ControllerSettings, f_Hz: ArrayLike, interface: PlantInterface = PlantInterface()
) -> NDArray[np.complex128]:
    """The CNC's position P loop from ``x_set − x_scale`` (m) to ``φ̇set`` (rad/s).

    ``Kv/r`` continuous; sampled at the bus cycle ``T``: the command is computed from the
    scale value latched ``d`` cycles earlier and held over the cycle,
    ``Kv/r·e^{−jω·d·T}·H_zoh(jω, T)`` (docs/architecture.md "One bus cycle"; as in
    :func:`cosim.analysis.rackpinion_model.closed_loop_frf`).

    Returns
    -------
    ndarray of complex, shape (n_f,)
    """
    f = np.atleast_1d(np.asarray(f_Hz, dtype=float))
    k = np.full(f.size, c.Kv / interface.r_pinion_m_per_rad, dtype=complex)
    if c.sampled:
        T = c.position_cycle_s
        k = k * np.exp(-1j * 2.0 * np.pi * f * c.position_delay_cycles * T) * zoh_factor(f, T)
    return k


def cascade_controller_frf(
    c: ControllerSettings, f_Hz: ArrayLike, interface: PlantInterface = PlantInterface()
) -> NDArray[np.complex128]:
    """The whole P-PI cascade as one controller on the measured outputs.

    With ``x_set = 0`` and ``M_T`` constant (as during the identification experiment),
    ``φ̇set = −K_pos·x_scale`` and ``τ = K_φ·φ̇set + K_ω1·ω1 + K_ω2·ω2``, so

        K_c = [K_ω1, K_ω2, −K_φ·K_pos]   on  y = :data:`MEASURED_OUTPUTS`.

    Returns
    -------
    ndarray of complex, shape (n_f, 2, 3)
        Rows T_m1, T_m2 (N m, at P's torque inputs).
    """
    f = np.atleast_1d(np.asarray(f_Hz, dtype=float))
    Kv = velocity_loop_controller_frf(c, f, interface)
    kp = position_controller_frf(c, f, interface)
    out = np.empty((f.size, 2, 3), dtype=complex)
    out[:, :, 0:2] = Kv[:, :, 2:4]
    out[:, :, 2] = -Kv[:, :, 0] * kp[:, None]
    return out


def excitation_gain_frf(
    c: ControllerSettings, f_Hz: ArrayLike, interface: PlantInterface = PlantInterface()
) -> NDArray[np.complex128]:
    """How the torque chirps reach P's torque inputs, ``E`` in ``u = K_c·y + E·e``.

    The chirp ``e_i`` is added to drive i's torque command, which the equalisation
    controller feeds back (as the firmware does: ``fmus/common/drive_firmware.c`` adds the
    torque excitation before the preload probes it). It therefore enters like a change of
    the tension torque by ``−K_TM·e1 + K_TS·e2`` besides its direct path (docs/physics.md §2,
    ``e_Q = M_T − (K_TM·τ1 − K_TS·τ2)``)::

        τ_cmd = K_core·y + (I + K_MT,core·[−K_TM, K_TS])·e,    u = H_u·τ_cmd

    with ``K_MT`` the τ/M_T column of the velocity controller and ``H_u`` the torque hold
    when it lies outside P.

    Returns
    -------
    ndarray of complex, shape (n_f, 2, 2)
    """
    f = np.atleast_1d(np.asarray(f_Hz, dtype=float))
    K = velocity_loop_controller_frf(c, f, interface)  # its M_T column holds H_u already
    hu = np.ones(f.size, dtype=complex)
    if c.sampled and not interface.torque_hold_in_plant:
        hu = zoh_factor(f, c.velocity_tick_s)
    weights = np.array([-c.preload.K_TM, c.preload.K_TS])
    E = K[:, :, 1][:, :, None] * weights[None, None, :]
    E[:, 0, 0] += hu
    E[:, 1, 1] += hu
    return E
