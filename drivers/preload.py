"""Torque equalisation (electronic preload) of a master–slave double-pinion drive.

Two motors drive one rack. Each has its velocity PI (master ``M``, slave ``S``); the
*torque-equalisation controller* ``Q`` (docs/physics.md §2, corrected form of the paper's Fig. 1
and eqs. 7–14) turns the weighted torque difference, compared with the tension torque
``M_T``, into an extra speed setpoint, ``+u`` for the master and ``−u`` for the slave::

    e_Q = M_T − (K_TM·τ1 − K_TS·τ2),    u = Q·e_Q,    Q = Kp·(1 + 1/(Ti·s))
    τ1 = M·(φ̇set + u − φ̇1),            τ2 = S·(φ̇set − u − φ̇2)

At standstill this settles at τ1 = +M_T and τ2 = −M_T: opposite static torques, no net
force on the axis. With Δ = 1 + K_TM·M·Q + K_TS·Q·S the eight transfer functions are
:func:`equalisation_responses`.

The loop is algebraic within a drive tick (the PIs and Q all have feedthrough). The
implementation solves it exactly each tick: it probes each firmware for its torque as an
affine function of its velocity offset, ``τ_i = a_i + b_i·offset_i`` (the firmware's
velocity offset is CiA 402 0x60B1, exactly where the preload term enters), solves for
``u``, then runs the firmware ticks with ``+u`` and ``−u``. So the implemented map equals
the corrected transfer functions with M, S and Q Tustin-discretised at the tick.

* :class:`PreloadController` is ``Q`` with its per-tick solve; :class:`MasterSlaveFirmware`
  couples two :class:`drivers.firmware.PythonFirmware` through it. Both follow
  ``fmus/rackpinion/preload.c`` and ``model.c:model_tick`` operation for operation, so the
  Python path and the FMU's C fast path agree to rounding (tests/test_preload.py).
* :func:`tension_torque_Nm` converts the CNC's tension torque in % of rated torque.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from drivers.errors import FirmwareError
from drivers.firmware import PythonFirmware
from drivers.firmware_api import ExcitationPoint, FirmwareGains, FirmwareMode
from drivers.timebase import DRIVE_TICK_NS

__all__ = [
    "EQUALISATION_INPUTS",
    "RATED_TORQUE_NM",
    "MasterSlaveFirmware",
    "PreloadController",
    "PreloadGains",
    "check_preload_gains",
    "equalisation_responses",
    "pi_tustin_response",
    "tension_torque_Nm",
]

#: Rated motor torque of the paper's machine, N m (M_T 10 % = 7 N m).
RATED_TORQUE_NM = 70.0
#: Input order of :func:`equalisation_responses` (columns of the controller matrix).
EQUALISATION_INPUTS: tuple[str, ...] = ("phi_set", "M_T", "phi1", "phi2")

_CSV = int(FirmwareMode.CSV)
_CSP = int(FirmwareMode.CSP)
_EXC_VELOCITY = int(ExcitationPoint.VELOCITY)


@dataclass(frozen=True)
class PreloadGains:
    """Gains of the torque-equalisation controller (defaults: docs/physics.md §2).

    Attributes
    ----------
    Kp : float
        Proportional gain, (rad/s)/(N m): a torque error becomes a speed setpoint (the
        paper's nomenclature says N m s/rad, which is the velocity PIs' unit).
    Ti_s : float
        Integral time, s (> 0); the integral gain is ``Kp/Ti_s``.
    K_TM, K_TS : float
        Torque weighting factors of master and slave (0.5 each for identical motors).
    """

    Kp: float = 0.1
    Ti_s: float = 0.05
    K_TM: float = 0.5
    K_TS: float = 0.5


def check_preload_gains(gains: PreloadGains) -> None:
    """Validate preload gains (the rules of ``preload_check_gains`` in C).

    Raises
    ------
    drivers.errors.FirmwareError
        If a gain is not finite or out of range; the message names it and its value.
    """
    for name, strict in (("Kp", False), ("Ti_s", True), ("K_TM", False), ("K_TS", False)):
        value = getattr(gains, name)
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        ok = ok and math.isfinite(value) and (value > 0.0 if strict else value >= 0.0)
        if not ok:
            rule = "> 0" if strict else ">= 0"
            raise FirmwareError(f"preload {name} = {value!r} must be finite and {rule}")


def tension_torque_Nm(percent: float, rated_torque_Nm: float = RATED_TORQUE_NM) -> float:
    """Tension torque M_T in N m from the CNC's setting in % of rated motor torque.

    Parameters
    ----------
    percent : float
        Tension torque, % of ``rated_torque_Nm`` (the paper uses 1–10 %; 10–30 % is typical).
    rated_torque_Nm : float
        Rated motor torque, N m (70 N m on the paper's machine).

    Returns
    -------
    float
        M_T, N m (10 % of 70 N m is 7 N m).

    Raises
    ------
    drivers.errors.FirmwareError
        If ``percent`` is not finite or outside 0..100, or the rated torque is not > 0.
    """
    if not (math.isfinite(rated_torque_Nm) and rated_torque_Nm > 0.0):
        raise FirmwareError(f"rated_torque_Nm = {rated_torque_Nm!r} must be finite and > 0")
    if not (math.isfinite(percent) and 0.0 <= percent <= 100.0):
        raise FirmwareError(f"tension torque percent = {percent!r} must be in 0..100 %")
    return percent / 100.0 * rated_torque_Nm


class PreloadController:
    """The preload PI ``Q`` with the per-tick solve of the equalisation loop.

    Mirrors ``fmus/rackpinion/preload.c`` (same expressions, same order).

    Parameters
    ----------
    gains : PreloadGains
        Initial gains (validated).

    Attributes
    ----------
    integrator : float
        Tustin integral state, rad/s.
    e_prev : float
        Torque error of the previous tick, N m.
    u : float
        Speed offset of the last tick, rad/s (+ to the master, − to the slave).
    e : float
        Torque error ``M_T − (K_TM·τ1 − K_TS·τ2)`` of the last tick, N m.
    """

    def __init__(self, gains: PreloadGains | None = None) -> None:
        self.gains = PreloadGains() if gains is None else gains
        check_preload_gains(self.gains)
        self.reset()

    def reset(self) -> None:
        """Clear the state (u = 0)."""
        self.integrator = 0.0
        self.e_prev = 0.0
        self.u = 0.0
        self.e = 0.0

    def solve(self, M_T_Nm: float, a1: float, b1: float, a2: float, b2: float,
              dt_s: float) -> float:  # fmt: skip
        """Speed offset ``u`` (rad/s) that closes this tick's loop.

        With the firmware maps ``τ1 = a1 + b1·u`` and ``τ2 = a2 − b2·u`` the error is
        ``e(u) = E0 − B·u`` (``E0 = M_T − (K_TM·a1 − K_TS·a2)``, ``B = K_TM·b1 + K_TS·b2``)
        and the Tustin PI gives ``u = G·e + H`` (``G = Kp + c``, ``H = I + c·e_prev``,
        ``c = Kp/Ti·dt/2``), so ``u = (G·E0 + H)/(1 + G·B)``.

        Parameters
        ----------
        M_T_Nm : float
            Tension torque, N m.
        a1, b1, a2, b2 : float
            Firmware torque maps in their velocity offsets (N m, N m per rad/s).
        dt_s : float
            Drive tick, s.

        Returns
        -------
        float
            ``u``, rad/s; also stored with the error in :attr:`u` and :attr:`e`.
        """
        g = self.gains
        c = g.Kp / g.Ti_s * dt_s / 2.0
        E0 = M_T_Nm - (g.K_TM * a1 - g.K_TS * a2)
        B = g.K_TM * b1 + g.K_TS * b2
        G = g.Kp + c
        H = self.integrator + c * self.e_prev
        u = (G * E0 + H) / (1.0 + G * B)
        self.e = E0 - B * u
        self.u = u
        return u

    def commit(self, frozen: bool, dt_s: float) -> None:
        """Advance the integral with this tick's error; ``frozen`` (a torque limit clipped)
        keeps the old integral (conditional anti-windup)."""
        g = self.gains
        c = g.Kp / g.Ti_s * dt_s / 2.0
        integrator_new = self.integrator + c * (self.e + self.e_prev)
        self.e_prev = self.e
        if not frozen:
            self.integrator = integrator_new


def _probe(fw: PythonFirmware, unlimited: FirmwareGains, k: int, n: int, theta: float,
           acc: float) -> tuple[float, float]:  # fmt: skip
    """``(a, b)`` of ``τ = a + b·offset`` for one tick, on a copy with the limit lifted."""
    tmp = copy.copy(fw)
    tmp.gains = unlimited
    a = tmp.tick(k, n, theta, acc)
    tmp = copy.copy(fw)
    tmp.gains = unlimited
    tmp.velocity_offset = fw.velocity_offset + 1.0
    t1 = tmp.tick(k, n, theta, acc)
    return a, t1 - a


class MasterSlaveFirmware:
    """Two drive firmwares coupled by the torque-equalisation controller (Python path).

    The same per-tick algorithm as the rack-and-pinion FMU's fast path
    (``fmus/rackpinion/model.c:model_tick``):

    1. with ``follow`` and the slave in CSV, the slave's velocity target is the master's
       speed setpoint ``(velocity_target + velocity_offset) + velocity excitation``;
    2. with the preload enabled and both drives in CSV or CSP, each firmware is probed for
       ``τ_i = a_i + b_i·offset_i``, :meth:`PreloadController.solve` gives ``u``, and the
       master runs with offset ``+u``, the slave with ``−u``; a clipped torque freezes the
       preload integral; otherwise the preload state is cleared;
    3. each firmware ticks (:meth:`drivers.firmware.PythonFirmware.tick`).

    Parameters
    ----------
    master, slave : FirmwareGains
        Velocity-loop gains of motor 1 and motor 2 (velocity unit rad/s: feedback_scale 1).
    preload : PreloadGains, optional
        Preload gains (default docs/physics.md §2).
    tick_s : float
        Drive tick, s.
    follow : bool
        The slave in CSV follows the master's speed setpoint (``pl_follow`` of the FMU).
    preload_enabled : bool
        Run the preload controller (``pl_enable``).

    Attributes
    ----------
    master, slave : PythonFirmware
        The two firmwares; set their commands per cycle with ``set_command``.
    preload : PreloadController
        The equalisation controller.
    tension_torque_Nm : float
        M_T, N m (the FMU input ``pl_M_T``).
    """

    def __init__(
        self,
        master: FirmwareGains,
        slave: FirmwareGains,
        preload: PreloadGains | None = None,
        *,
        tick_s: float = DRIVE_TICK_NS / 1e9,
        follow: bool = True,
        preload_enabled: bool = True,
    ) -> None:
        self.master = PythonFirmware(master, tick_s)
        self.slave = PythonFirmware(slave, tick_s)
        self.preload = PreloadController(preload)
        self.tick_s = self.master.tick_s
        self.follow = bool(follow)
        self.preload_enabled = bool(preload_enabled)
        self.tension_torque_Nm = 0.0
        self._unlimited: dict[int, tuple[FirmwareGains, FirmwareGains]] = {}

    def set_tension_torque(self, M_T_Nm: float) -> None:
        """Set M_T, N m (e.g. ``tension_torque_Nm(10.0)`` = 7 N m).

        Raises
        ------
        drivers.errors.FirmwareError
            If the value is not finite.
        """
        if not math.isfinite(M_T_Nm):
            raise FirmwareError(f"tension torque M_T = {M_T_Nm!r} N m must be finite")
        self.tension_torque_Nm = float(M_T_Nm)

    def _unlimited_gains(self, fw: PythonFirmware) -> FirmwareGains:
        # the probe's gains: the firmware's own with the torque limit lifted, cached until
        # the gains object changes
        hit = self._unlimited.get(id(fw))
        if hit is None or hit[0] is not fw.gains:
            hit = (fw.gains, replace(fw.gains, torque_limit_Nm=math.inf))
            self._unlimited[id(fw)] = hit
        return hit[1]

    def tick(self, k: int, n: int, theta1_rad: float, theta2_rad: float, a_load1: float,
             a_load2: float) -> tuple[float, float]:  # fmt: skip
        """Run drive tick ``k`` of a cycle of ``n`` ticks for both motors.

        Parameters
        ----------
        k, n : int
            Tick index in the cycle and ticks per cycle.
        theta1_rad, theta2_rad : float
            Motor angles at the tick start, rad.
        a_load1, a_load2 : float
            Load acceleration at the tick start in each firmware's velocity unit per s
            (``feedback_scale·a_carriage/r``), used with ``acc_gain_s``.

        Returns
        -------
        (float, float)
            Torques of motor 1 and motor 2 to hold over the tick, N m.
        """
        m, s = self.master, self.slave
        dt = self.tick_s
        base_off1 = m.velocity_offset
        base_off2 = s.velocity_offset
        base_vt2 = s.velocity_target
        try:
            if self.follow and s.mode == _CSV:
                exc1 = 0.0
                if m.exc_point == _EXC_VELOCITY and k < len(m.exc):
                    exc1 = float(m.exc[k])
                s.velocity_target = (m.velocity_target + m.velocity_offset) + exc1
            on = (self.preload_enabled and m.mode in (_CSV, _CSP) and s.mode in (_CSV, _CSP))
            if on:
                pl = self.preload
                a1, b1 = _probe(m, self._unlimited_gains(m), k, n, theta1_rad, a_load1)
                a2, b2 = _probe(s, self._unlimited_gains(s), k, n, theta2_rad, a_load2)
                u = pl.solve(self.tension_torque_Nm, a1, b1, a2, b2, dt)
                m.velocity_offset = base_off1 + u
                s.velocity_offset = base_off2 - u
                tau1 = m.tick(k, n, theta1_rad, a_load1)
                tau2 = s.tick(k, n, theta2_rad, a_load2)
                pl.commit(m.limited or s.limited, dt)
            else:
                self.preload.reset()
                tau1 = m.tick(k, n, theta1_rad, a_load1)
                tau2 = s.tick(k, n, theta2_rad, a_load2)
        finally:
            m.velocity_offset = base_off1
            s.velocity_offset = base_off2
            s.velocity_target = base_vt2
        return tau1, tau2


# ----------------------------------------------------------------------------- linear map


def pi_tustin_response(Kp: float, Ti_s: float, f_Hz: ArrayLike,
                       dt_s: float | None) -> NDArray[np.complex128]:  # fmt: skip
    """Frequency response of ``Kp·(1 + 1/(Ti·s))``, Tustin-discretised or continuous.

    Tustin: ``Kp + (Kp/Ti)·(dt/2)·(z + 1)/(z − 1)`` at ``z = exp(j·2π·f·dt)``, the
    firmware's ``u = Kp·e + I``, ``I += Ki·dt/2·(e + e_prev)`` with ``Ki = Kp/Ti``.

    Parameters
    ----------
    Kp : float
        Proportional gain (N m s/rad for the velocity PIs, (rad/s)/N m for the preload).
    Ti_s : float
        Integral time, s (``inf`` for a P controller).
    f_Hz : array_like
        Frequencies, Hz (> 0).
    dt_s : float or None
        Sampling period, s; None for the continuous PI.

    Returns
    -------
    ndarray of complex
        The response at each frequency.
    """
    f = np.asarray(f_Hz, dtype=float)
    ki = 0.0 if math.isinf(Ti_s) else Kp / Ti_s
    if dt_s is None:
        return np.asarray(Kp + ki / (1j * 2.0 * np.pi * f), dtype=complex)
    z = np.exp(1j * 2.0 * np.pi * f * dt_s)
    return np.asarray(Kp + ki * dt_s / 2.0 * (z + 1.0) / (z - 1.0), dtype=complex)


def equalisation_responses(
    M: ArrayLike, S: ArrayLike, Q: ArrayLike, K_TM: float = 0.5, K_TS: float = 0.5
) -> NDArray[np.complex128]:
    """The eight corrected transfer functions of the master–slave velocity controller.

    docs/physics.md §2 (the paper's eqs. 7–14 with master/slave labels and the sign of (12)
    corrected), with ``Δ = 1 + K_TM·M·Q + K_TS·Q·S``::

        τ1/φ̇set = M(2·K_TS·Q·S + 1)/Δ   τ1/M_T = M·Q/Δ    τ1/φ̇1 = −M(K_TS·Q·S + 1)/Δ
        τ1/φ̇2 = −K_TS·M·Q·S/Δ
        τ2/φ̇set = S(2·K_TM·M·Q + 1)/Δ   τ2/M_T = −Q·S/Δ   τ2/φ̇1 = −K_TM·M·Q·S/Δ
        τ2/φ̇2 = −S(K_TM·M·Q + 1)/Δ

    Parameters
    ----------
    M, S, Q : array_like of complex
        Master and slave velocity PIs (N m per rad/s) and the preload PI ((rad/s)/N m),
        evaluated on one frequency grid (e.g. :func:`pi_tustin_response`).
    K_TM, K_TS : float
        Torque weighting factors.

    Returns
    -------
    ndarray of complex, shape (n_f, 2, 4)
        Rows τ1, τ2 (N m); columns :data:`EQUALISATION_INPUTS` (φ̇set, M_T, φ̇1, φ̇2).
    """
    M_ = np.atleast_1d(np.asarray(M, dtype=complex))
    S_ = np.atleast_1d(np.asarray(S, dtype=complex))
    Q_ = np.atleast_1d(np.asarray(Q, dtype=complex))
    D = 1.0 + K_TM * M_ * Q_ + K_TS * Q_ * S_
    out = np.empty((D.size, 2, 4), dtype=complex)
    out[:, 0, 0] = M_ * (2.0 * K_TS * Q_ * S_ + 1.0) / D
    out[:, 0, 1] = M_ * Q_ / D
    out[:, 0, 2] = -M_ * (K_TS * Q_ * S_ + 1.0) / D
    out[:, 0, 3] = -K_TS * M_ * Q_ * S_ / D
    out[:, 1, 0] = S_ * (2.0 * K_TM * M_ * Q_ + 1.0) / D
    out[:, 1, 1] = -Q_ * S_ / D
    out[:, 1, 2] = -K_TM * M_ * Q_ * S_ / D
    out[:, 1, 3] = -S_ * (K_TM * M_ * Q_ + 1.0) / D
    return out
