"""Unit scaling of the virtual drive: the firmware's SI values <-> CiA 402 drive units.

The drive's "user units" on the bus:

=================  ====================================================================
quantity           drive unit
=================  ====================================================================
position           motor encoder increments: 0x608F.1 / 0x608F.2 increments per revolution
velocity           increments/s; 0x6080 (maximum motor speed) in rpm
acceleration       increments/s² (0x6085 quick-stop deceleration)
torque             ‰ of the rated torque 0x6076 (mN m); 0x6072 the limit in ‰
linear scale       increments of 0x2200.1 nm (0x60E4.1)
=================  ====================================================================

The firmware works in SI and in its *velocity unit*, ``feedback_scale`` × rad/s with
``feedback_scale`` = feed constant (0x2200.2, nm per revolution) / 2π: m/s of the
motor-side linear axis. One increment is ``feed / counts`` m of that axis.

Position feedback: on a rotary axis the encoder count of the motor angle,
``floor(θm·counts/2π)`` (the encoder truncates); on a linear axis
(:attr:`drivers.firmware_api.FirmwareChannel.linear_axis`) the nearest increment of the
linear-encoder reading ``x_scale_m``, which the plant has already quantised.
"""

from __future__ import annotations

import math

from drivers.firmware_api import Actuals, FirmwareGains
from drivers.od import ObjectDictionary, Value, ValueRangeError

TWO_PI = 2.0 * math.pi
_INT32_WRAP = 1 << 32
_INT32_HALF = 1 << 31


def wrap_int32(value: int) -> int:
    """Two's-complement wrap into INTEGER32 (position counters roll over like a real drive)."""
    return (value + _INT32_HALF) % _INT32_WRAP - _INT32_HALF


def clip_int16(value: int) -> int:
    """Saturate into INTEGER16 (the torque objects 0x6071/0x6077)."""
    return max(-32768, min(32767, value))


class UnitScaling:
    """The conversions of one drive, cached from its object dictionary.

    Parameters
    ----------
    od : ObjectDictionary
        The drive's objects (0x608F, 0x2200, 0x6076, 0x6080, 0x6072, 0x2000).
    linear_axis : bool
        The firmware reports a linear axis (position feedback from ``x_scale_m``).

    Attributes
    ----------
    counts : int
        Encoder increments per revolution (0x608F.1 / 0x608F.2).
    feedback_scale : float
        Firmware velocity unit per motor rad/s, m/rad (feed / 2π).
    m_per_inc : float
        Motor-side linear travel per increment, m.
    feed_m : float
        Feed constant, m per revolution (0x2200.2).
    scale_res_m : float
        Linear-scale resolution, m (0x2200.1).
    rated_Nm : float
        Rated torque, N m (0x6076).
    max_speed_inc_s : float
        Maximum speed, increments/s (0x6080).

    Notes
    -----
    :meth:`refresh` must run after every write to 0x608F, 0x2200, 0x6076 or 0x6080 (the
    drive hooks it on those objects): the cyclic path reads the cached values every SYNC.
    """

    def __init__(self, od: ObjectDictionary, *, linear_axis: bool = False) -> None:
        self.od = od
        self.linear_axis = linear_axis
        self.refresh()

    def refresh(self, *_: object) -> None:
        """Re-read the scaling objects (usable as an OD ``changed`` hook)."""
        od = self.od
        counts = int(od.get(0x608F, 1)) // int(od.get(0x608F, 2))
        feed_m = int(od.get(0x2200, 2)) * 1e-9  # feed constant, nm/rev -> m/rev
        self.counts = counts
        self.feed_m = feed_m
        self.feedback_scale = feed_m / TWO_PI
        self.m_per_inc = feed_m / counts
        self.scale_res_m = int(od.get(0x2200, 1)) * 1e-9
        self.rated_Nm = int(od.get(0x6076)) * 1e-3  # 0x6076 is in mN m
        self.max_speed_inc_s = int(od.get(0x6080)) / 60.0 * counts  # 0x6080 rpm

    # ------------------------------------------------------------------ SI -> drive units

    def position_inc(self, actual: Actuals) -> int:
        """Position feedback, increments (not wrapped; see the module docstring)."""
        if self.linear_axis:
            return math.floor(actual.x_scale_m / self.m_per_inc + 0.5)
        return math.floor(actual.theta_m_rad * self.counts / TWO_PI)

    def velocity_inc_s(self, actual: Actuals) -> int:
        """Velocity feedback, increments/s (not wrapped)."""
        if self.linear_axis:
            return round(actual.v_load_m_s / self.m_per_inc)
        return round(actual.omega_m_rad_s * self.counts / TWO_PI)

    def torque_per_mille(self, torque_Nm: float) -> int:
        """Torque in ‰ of the rated torque, saturated to INTEGER16 (0x6077)."""
        return clip_int16(round(torque_Nm / self.rated_Nm * 1000.0))

    def scale_inc(self, actual: Actuals) -> int:
        """Linear-scale reading in scale increments (not wrapped; 0x60E4.1)."""
        return round(actual.x_scale_m / self.scale_res_m)

    def speed(self, actual: Actuals) -> float:
        """Actual speed in the firmware's velocity unit (m/s of the linear axis)."""
        if self.linear_axis:
            return actual.v_load_m_s
        return actual.omega_m_rad_s * self.feedback_scale

    def at_standstill(self, actual: Actuals, standstill_rpm: float) -> bool:
        """Whether the motor turns (or the linear axis moves) slower than ``standstill_rpm``
        (a linear axis' revolution is one feed constant)."""
        if self.linear_axis:
            return abs(actual.v_load_m_s) <= standstill_rpm / 60.0 * self.feed_m
        return abs(actual.omega_m_rad_s) <= standstill_rpm / 60.0 * TWO_PI

    # ------------------------------------------------------------------ drive units -> SI

    def m_of_inc(self, increments: int) -> float:
        """Increments (or increments/s, /s²) -> m (m/s, m/s²) of the linear axis."""
        return increments * self.m_per_inc

    def torque_of_per_mille(self, per_mille: int) -> float:
        """‰ of the rated torque -> N m."""
        return per_mille * 1e-3 * self.rated_Nm

    def gains(self, override: tuple[int, int, Value] | None = None) -> FirmwareGains:
        """Firmware gains from the objects, with one pending write ``(index, sub, value)``.

        Raises
        ------
        drivers.od.ValueRangeError
            If 0x608F is not a whole number of increments per revolution.
        """

        def get(index: int, sub: int) -> Value:
            if override is not None and override[:2] == (index, sub):
                return override[2]
            return self.od.get(index, sub)

        counts_num, counts_den = int(get(0x608F, 1)), int(get(0x608F, 2))
        if counts_num % counts_den:
            raise ValueRangeError(
                f"0x608F: {counts_num} increments per {counts_den} revolutions is not a whole "
                "number of increments per revolution"
            )
        feed_m = int(get(0x2200, 2)) * 1e-9
        return FirmwareGains(
            Kp=float(get(0x2000, 1)),
            Ki=float(get(0x2000, 2)),
            Ka=float(get(0x2000, 3)),
            Kt=float(get(0x2000, 4)),
            torque_limit_Nm=int(get(0x6072, 0)) * 1e-3 * int(get(0x6076, 0)) * 1e-3,
            acc_gain_s=float(get(0x2000, 5)),
            current_tau_s=float(get(0x2000, 6)),
            Kv_pos=float(get(0x2000, 7)),
            feedback_scale=feed_m / TWO_PI,
            encoder_counts=counts_num // counts_den,
        )


__all__ = ["TWO_PI", "UnitScaling", "clip_int16", "wrap_int32"]
