"""The drive firmware in Python (the Python path), and the checks both paths share.

The two firmware paths implement :class:`drivers.firmware_api.FirmwareChannel` and run the
same per-tick algorithm (``fmus/common/drive_firmware.c``):

1. encoder: ``θq = floor(θm·counts/2π)·2π/counts``, ``v_fb = scale·(θq − θq_prev)/dt``
   (``θq_prev := θq`` on the first tick after OFF);
2. acceleration feedback: ``v_fb += acc_gain·a_load`` (load acceleration at the tick start);
3. setpoint: CSP interpolates the target linearly across the cycle,
   ``v_set = Kv_pos·(x_t − scale·θq) + velocity_offset``; CSV
   ``v_set = velocity_target + velocity_offset``; velocity excitation is added here;
4. velocity PI by Tustin: ``I += Ki·dt/2·(e + e_prev)``, ``u = Kp·e + I``;
5. current loop ``i = Ka·u`` (or a Tustin first-order lag), ``torque = Kt·i + offset``;
   CST: ``torque = torque_target + offset`` (PI at rest); torque excitation; clip to
   ±limit, and a clipped tick keeps the old integral (conditional anti-windup);
6. OFF: zero torque, integrators cleared.

:class:`PythonFirmware` follows the C source operation for operation, so the two paths
agree to rounding (tests/test_firmware_paths.py checks 1e-9).

* :class:`PythonFirmwareChannel` (Python path) holds a :class:`PythonFirmware`; the plant
  stepper calls it once per drive tick.
* The fast path's channel, which reads and writes the firmware variables of a plant FMU,
  belongs to the plant layer (``cosim.firmware_channels.FmuFirmwareChannel``); it shares
  the checks of this module (:func:`check_gains`, :func:`check_command`,
  :func:`check_excitation`) and its :class:`ExcitationLatch`, so both paths refuse the same
  values with the same messages.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from drivers.errors import FirmwareError
from drivers.firmware_api import (
    TRACE_SIGNALS,
    Actuals,
    ExcitationPoint,
    FirmwareChannel,
    FirmwareGains,
    FirmwareMode,
)
from drivers.firmware_command import check_command
from drivers.timebase import DRIVE_TICK_NS
from fmus.firmware_templates import template_limits

#: 2π as the same double literal as FW_TWO_PI in drive_firmware.h.
TWO_PI = 6.283185307179586

_MODE_OFF = int(FirmwareMode.OFF)
_MODE_CSP = int(FirmwareMode.CSP)
_MODE_CST = int(FirmwareMode.CST)
_EXC_TORQUE = int(ExcitationPoint.TORQUE)
_EXC_VELOCITY = int(ExcitationPoint.VELOCITY)
_VALID_POINTS = {int(p) for p in ExcitationPoint}

#: FirmwareGains field -> member of the firmware template (``fmus/firmware_blocks.toml``).
_GAIN_MEMBERS: dict[str, str] = {
    "Kp": "Kp",
    "Ki": "Ki",
    "Ka": "Ka",
    "Kt": "Kt",
    "torque_limit_Nm": "torque_limit",
    "acc_gain_s": "acc_gain",
    "current_tau_s": "current_tau",
    "Kv_pos": "Kv_pos",
    "feedback_scale": "feedback_scale",
}
#: The gain limits: one source for the C firmware (through its generated header) and this
#: Python twin, the drive-firmware template of the FMU build.
_LIMITS = template_limits("drive_firmware")
if set(_LIMITS) != {*_GAIN_MEMBERS.values(), "encoder_counts"}:  # pragma: no cover
    raise FirmwareError(f"the drive_firmware template's rules {sorted(_LIMITS)} are not all "
                        "checked by the Python firmware")


def check_gains(gains: FirmwareGains) -> None:
    """Validate firmware gains (the rules of the firmware template, which the C firmware's
    ``drive_firmware_check_gains`` applies too).

    Raises
    ------
    drivers.errors.FirmwareError
        If a gain is not finite or out of range; the message names it and its value.
    """
    for name, member in _GAIN_MEMBERS.items():
        value, limit = getattr(gains, name), _LIMITS[member]
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not limit.admits(value):
            raise FirmwareError(f"{name} = {value!r} must be finite and {limit.rule}")
    counts = gains.encoder_counts
    if (isinstance(counts, bool) or not isinstance(counts, int) or counts >= 2**31
            or not _LIMITS["encoder_counts"].admits(counts)):
        raise FirmwareError(f"encoder_counts = {counts!r} must be an integer in 1..2**31-1")


def check_excitation(
    point: ExcitationPoint | int, samples: np.ndarray, n: int
) -> tuple[int, np.ndarray]:
    """Validate the excitation of one cycle (:meth:`FirmwareChannel.set_excitation`).

    Parameters
    ----------
    point : ExcitationPoint or int
        Injection point.
    samples : array_like
        One sample per drive tick (N m at the torque point, velocity unit at the velocity
        point).
    n : int
        Drive ticks per bus cycle.

    Returns
    -------
    tuple of (int, numpy.ndarray)
        The point as its integer value and the samples as floats, shape ``(n,)``.

    Raises
    ------
    drivers.errors.FirmwareError
        If the point is unknown, or the samples have the wrong shape or are not finite.
    """
    p = int(point)
    if p not in _VALID_POINTS:
        raise FirmwareError(f"excitation point {point!r} is not an ExcitationPoint (0, 1, 2)")
    arr = np.asarray(samples, dtype=float)
    if arr.shape != (n,):
        raise FirmwareError(f"excitation samples have shape {arr.shape}, expected ({n},)")
    if not np.all(np.isfinite(arr)):
        bad = int(np.flatnonzero(~np.isfinite(arr))[0])
        raise FirmwareError(f"excitation sample {bad} = {arr[bad]!r} is not finite")
    return p, arr


class PythonFirmware:
    """The drive firmware in Python, one :meth:`tick` per drive tick.

    Mirrors ``drive_firmware_tick`` in ``fmus/common/drive_firmware.c`` operation for
    operation (same expression order, same 2π literal), so that both paths round alike.

    Parameters
    ----------
    gains : FirmwareGains
        Initial gains (validated).
    tick_s : float
        Drive tick, s (pass ``tick_ns / 1e9``; the FMU's ``tick`` parameter is the same
        double).

    Attributes
    ----------
    integrator : float
        Velocity PI integral state, V.
    limited : bool
        The torque limit clipped during the last tick.
    """

    def __init__(self, gains: FirmwareGains | None = None, tick_s: float = DRIVE_TICK_NS / 1e9):
        self.gains = FirmwareGains() if gains is None else gains
        check_gains(self.gains)
        if not (math.isfinite(tick_s) and tick_s > 0.0):
            raise FirmwareError(f"tick_s = {tick_s!r} must be finite and > 0")
        self.tick_s = float(tick_s)
        # command, latched per cycle
        self.mode = _MODE_OFF
        self.position_target = 0.0
        self.velocity_target = 0.0
        self.torque_target_Nm = 0.0
        self.velocity_offset = 0.0
        self.torque_offset_Nm = 0.0
        self.exc_point = 0
        self.exc: np.ndarray = np.zeros(0)
        self.reset()

    def reset(self) -> None:
        """Power-on state: OFF, integrators and filters cleared (``drive_firmware_reset``)."""
        self.first = True
        self.mode_prev = _MODE_OFF
        self.theta_q_prev = 0.0
        self.integrator = 0.0
        self.e_prev = 0.0
        self.w_prev = 0.0
        self.i_prev = 0.0
        self.x_prev_target = 0.0
        self.limited = False

    def set_command(
        self,
        mode: FirmwareMode | int,
        position_target: float = 0.0,
        velocity_target: float = 0.0,
        torque_target_Nm: float = 0.0,
        velocity_offset: float = 0.0,
        torque_offset_Nm: float = 0.0,
    ) -> None:
        """Latch the targets for the next cycle (units as in
        :meth:`drivers.firmware_api.FirmwareChannel.set_command`).

        Raises
        ------
        drivers.errors.FirmwareError
            If the mode is unknown or a target is not finite.
        """
        self.mode = check_command(mode, position_target, velocity_target, torque_target_Nm,
                                  velocity_offset, torque_offset_Nm)  # fmt: skip
        self.position_target = float(position_target)
        self.velocity_target = float(velocity_target)
        self.torque_target_Nm = float(torque_target_Nm)
        self.velocity_offset = float(velocity_offset)
        self.torque_offset_Nm = float(torque_offset_Nm)

    def tick(self, k: int, n: int, theta_m_rad: float, a_load: float) -> float:
        """Run drive tick ``k`` (0-based) of a cycle of ``n`` ticks.

        Parameters
        ----------
        k, n : int
            Tick index in the cycle and ticks per cycle.
        theta_m_rad : float
            Motor angle at the tick start, rad.
        a_load : float
            Load acceleration at the tick start (velocity unit/s), used with acc_gain.

        Returns
        -------
        float
            Motor torque to hold over the tick, N m.
        """
        mode = self.mode
        if mode == _MODE_OFF:
            self.reset()
            self.x_prev_target = self.position_target
            return 0.0
        g = self.gains
        dt = self.tick_s
        counts = g.encoder_counts
        theta_q = math.floor(theta_m_rad * counts / TWO_PI) * TWO_PI / counts
        if self.first:
            self.theta_q_prev = theta_q
            self.first = False
        v_fb = g.feedback_scale * (theta_q - self.theta_q_prev) / dt
        self.theta_q_prev = theta_q
        if g.acc_gain_s != 0.0:
            v_fb += g.acc_gain_s * a_load
        exc = self.exc[k] if k < len(self.exc) else 0.0
        integrator_new = 0.0
        if mode == _MODE_CST:
            self.integrator = 0.0
            self.e_prev = 0.0
            self.w_prev = 0.0
            self.i_prev = 0.0
            torque = self.torque_target_Nm + self.torque_offset_Nm
        else:
            if mode == _MODE_CSP:
                if k == 0 and self.mode_prev != _MODE_CSP:
                    self.x_prev_target = self.position_target
                diff = self.position_target - self.x_prev_target
                x_t = self.x_prev_target + diff * float(k + 1) / float(n)
                v_set = g.Kv_pos * (x_t - g.feedback_scale * theta_q) + self.velocity_offset
            else:
                v_set = self.velocity_target + self.velocity_offset
            if self.exc_point == _EXC_VELOCITY:
                v_set += exc
            e = v_set - v_fb
            integrator_new = self.integrator + g.Ki * dt / 2.0 * (e + self.e_prev)
            self.e_prev = e
            u = g.Kp * e + integrator_new
            w = g.Ka * u
            if g.current_tau_s > 0.0:
                den = 2.0 * g.current_tau_s + dt
                i = (2.0 * g.current_tau_s - dt) / den * self.i_prev + dt / den * (w + self.w_prev)
            else:
                i = w
            self.w_prev = w
            self.i_prev = i
            torque = g.Kt * i + self.torque_offset_Nm
        if self.exc_point == _EXC_TORQUE:
            torque += exc
        limit = g.torque_limit_Nm
        self.limited = False
        if torque > limit:
            torque = limit
            self.limited = True
        elif torque < -limit:
            torque = -limit
            self.limited = True
        if not self.limited and mode != _MODE_CST:
            self.integrator = integrator_new
        self.mode_prev = mode
        if k == n - 1:
            self.x_prev_target = self.position_target
        return float(torque)


@dataclass(frozen=True)
class PlantSignalNames:
    """Names of the plant FMU outputs one drive reads (its sensors).

    Attributes
    ----------
    theta_m : str
        Motor angle, rad.
    omega_m : str
        Motor angular velocity, rad/s.
    x_load : str
        Load position (m for a ballscrew table).
    v_load : str
        Load velocity.
    a_load : str or None
        Load acceleration (needed for acceleration feedback); None if the plant has none.
    x_scale : str or None
        Linear scale reading; None to report ``x_load`` instead.
    """

    theta_m: str = "theta_m"
    omega_m: str = "omega_m"
    x_load: str = "x_table"
    v_load: str = "v_table"
    a_load: str | None = "a_table"
    x_scale: str | None = "x_scale"


class ExcitationLatch:
    """Excitation samples that apply to the next cycle only (both firmware paths).

    Parameters
    ----------
    n : int
        Drive ticks per bus cycle (the length of :attr:`samples`).

    Attributes
    ----------
    point : int
        Injection point of the armed samples (an :class:`ExcitationPoint` value).
    samples : numpy.ndarray
        The armed samples, one per drive tick.
    armed : bool
        :meth:`arm` was called since the last cycle began; the channel clears it when it
        hands the samples to the firmware.
    active : bool
        The last cycle ran with an excitation (so the next one must clear it).
    """

    def __init__(self, n: int) -> None:
        self.point = 0
        self.samples = np.zeros(n)
        self.armed = False
        self.active = False

    def arm(self, point: int, samples: np.ndarray) -> None:
        """Latch ``samples`` at ``point`` for the next cycle (already validated)."""
        self.point = point
        self.samples[:] = samples
        self.armed = True


class PythonFirmwareChannel(FirmwareChannel):
    """Python path: the firmware runs in Python, stepped per drive tick by the plant stepper.

    Parameters
    ----------
    gains : FirmwareGains, optional
        Initial gains.
    ticks_per_cycle : int
        Drive ticks per bus cycle.
    tick_s : float
        Drive tick, s.
    has_acceleration : bool
        Whether the plant provides the load acceleration; without it a non-zero
        ``acc_gain_s`` is refused.
    """

    def __init__(
        self,
        gains: FirmwareGains | None = None,
        *,
        ticks_per_cycle: int = 8,
        tick_s: float = DRIVE_TICK_NS / 1e9,
        has_acceleration: bool = True,
    ) -> None:
        if ticks_per_cycle <= 0:
            raise FirmwareError(f"ticks_per_cycle = {ticks_per_cycle} must be > 0")
        self.ticks_per_cycle = ticks_per_cycle
        self._has_acceleration = has_acceleration
        gains = FirmwareGains() if gains is None else gains
        self._check_acc(gains)
        self.firmware = PythonFirmware(gains, tick_s)
        self._exc = ExcitationLatch(ticks_per_cycle)
        self._no_exc = np.zeros(0)
        self._actual = Actuals()
        self._trace = np.zeros((len(TRACE_SIGNALS), ticks_per_cycle))
        self._limited_in_cycle = False

    def _check_acc(self, gains: FirmwareGains) -> None:
        if gains.acc_gain_s != 0.0 and not self._has_acceleration:
            raise FirmwareError(
                f"acc_gain_s = {gains.acc_gain_s} needs a load acceleration output, which "
                "this plant does not provide"
            )

    @property
    def gains(self) -> FirmwareGains:
        """The gains in force."""
        return self.firmware.gains

    def set_gains(self, gains: FirmwareGains) -> None:
        """Apply new gains from the next drive tick.

        Raises
        ------
        drivers.errors.FirmwareError
            If a gain is invalid.
        """
        check_gains(gains)
        self._check_acc(gains)
        self.firmware.gains = gains

    def set_command(
        self,
        mode: FirmwareMode,
        position_target: float = 0.0,
        velocity_target: float = 0.0,
        torque_target_Nm: float = 0.0,
        velocity_offset: float = 0.0,
        torque_offset_Nm: float = 0.0,
    ) -> None:
        """Latch the targets for the next cycle (see :meth:`PythonFirmware.set_command`)."""
        self.firmware.set_command(
            mode, position_target, velocity_target, torque_target_Nm, velocity_offset,
            torque_offset_Nm,
        )  # fmt: skip

    def set_excitation(self, point: ExcitationPoint, samples: np.ndarray) -> None:
        """Add ``samples`` (one per drive tick) at ``point`` during the next cycle only.

        Raises
        ------
        drivers.errors.FirmwareError
            If the point is unknown or the samples have the wrong length or are not finite.
        """
        p, arr = check_excitation(point, samples, self.ticks_per_cycle)
        self._exc.arm(p, arr)

    # -- called by the plant stepper, in this order, once per bus cycle
    def begin_cycle(self) -> None:
        """Arm this cycle's excitation (or clear the last one)."""
        exc = self._exc
        fw = self.firmware
        if exc.armed:
            fw.exc_point = exc.point
            fw.exc = exc.samples
            exc.armed = False
            exc.active = True
        elif exc.active:
            fw.exc_point = 0
            fw.exc = self._no_exc
            exc.active = False
        self._limited_in_cycle = False

    def tick(self, k: int, theta_m_rad: float, a_load: float) -> float:
        """Drive tick ``k`` of the cycle: the torque to apply (N m)."""
        torque = self.firmware.tick(k, self.ticks_per_cycle, theta_m_rad, a_load)
        if self.firmware.limited:
            self._limited_in_cycle = True
        return torque

    def end_cycle(
        self,
        theta_m_rad: float,
        omega_m_rad_s: float,
        x_load_m: float,
        v_load_m_s: float,
        a_load_m_s2: float,
        x_scale_m: float,
        torque_Nm: float,
    ) -> None:
        """Latch the actual values at the end of the cycle."""
        a = self._actual
        a.theta_m_rad = theta_m_rad
        a.omega_m_rad_s = omega_m_rad_s
        a.x_load_m = x_load_m
        a.v_load_m_s = v_load_m_s
        a.a_load_m_s2 = a_load_m_s2
        a.x_scale_m = x_scale_m
        a.torque_Nm = torque_Nm
        a.torque_limited = self._limited_in_cycle

    @property
    def trace_buffer(self) -> np.ndarray:
        """The writable trace array the stepper fills (same object as :attr:`trace`)."""
        return self._trace

    @property
    def actual(self) -> Actuals:
        """Values at the end of the last cycle (one object, updated in place)."""
        return self._actual

    @property
    def trace(self) -> np.ndarray:
        """Per-tick samples of the last cycle, ``(len(TRACE_SIGNALS), ticks_per_cycle)``."""
        return self._trace


__all__ = [
    "TWO_PI",
    "ExcitationLatch",
    "PlantSignalNames",
    "PythonFirmware",
    "PythonFirmwareChannel",
    "check_command",
    "check_excitation",
    "check_gains",
]
