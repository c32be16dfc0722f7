"""Unit scaling of the virtual drive: the firmware's SI values <-> CiA 402 drive units.

The drive's "user units" on the bus:

=================  ====================================================================
quantity           drive unit
=================  ====================================================================
position           *position units*: motor encoder increments (0x608F.1 / 0x608F.2
                   increments per revolution), unless the factor group says otherwise
                   (0x6092 feed constant over 0x6091 gear ratio, see below)
velocity           position units/s; 0x6080 (maximum motor speed) in rpm
acceleration       position units/s² (0x6085 quick-stop deceleration)
torque             ‰ of the rated torque 0x6076 (mN m); 0x6072 the limit in ‰
linear scale       increments of 0x2200.1 nm (0x60E4.1)
=================  ====================================================================

The firmware works in SI and in its *velocity unit*, ``feedback_scale`` × rad/s with
``feedback_scale`` = feed / 2π, the feed being the load travel per motor revolution in m
(0x2200.2 in nm on our drive): m/s of the motor-side linear axis.

Position feedback: on a rotary axis the encoder count of the motor angle,
``floor(θm·counts/2π)`` (the encoder truncates); on a linear axis
(:attr:`drivers.firmware_api.FirmwareChannel.linear_axis`) the nearest increment of the
linear-encoder reading ``x_scale_m``, which the plant has already quantised. The increment
count becomes position units by the factor group (exact integer arithmetic, truncated).

The unit rules (:class:`DriveUnits`)
------------------------------------
One pure function, :meth:`DriveUnits.from_values`, decides the units of a drive from the
values of its scaling objects and a *fallback* (the machine file's data); the virtual drive
calls it on its own object dictionary (:meth:`DriveUnits.from_od`), and a CNC calls it on the
values it read from the drive by SDO, so both sides agree:

* **encoder increments per motor revolution**: 0x608F.1 / 0x608F.2 when the drive has both
  (a whole number, else refused), else the fallback's ``counts_per_rev``;
* **position unit**: when the drive has 0x6092 (feed constant: .1 feed in position units per
  .2 driving-shaft revolutions), one motor revolution is ``feed / gear`` position units, the
  gear ratio being 0x6091 (.1 motor revolutions per .2 shaft revolutions; 1 when absent);
  without 0x6092 the fallback's ``position_per_rev`` (None: the position unit is one
  increment). 0x6091 alone does not change the unit;
* **rated torque**: 0x6076 (mN m) when the drive has it and it is > 0, else the fallback's
  ``rated_torque_Nm``;
* **feed and linear-scale resolution** (m): 0x2200.2 and 0x2200.1 (nm) on our own drive
  (``own_objects``), else the fallback's: a vendor drive has no object that holds the
  physical feed in metres (its 0x6092 is in position units).

:data:`SCALING_OBJECTS` lists what a CNC reads for it (the ones the drive has).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from fractions import Fraction
from typing import Final

from drivers.errors import DriversError
from drivers.firmware_api import Actuals, FirmwareGains
from drivers.od import ObjectDictionary, Value, ValueRangeError

#: Bound once (the compiled module looks a builtin up per call).
_round: Final = round
TWO_PI: Final = 2.0 * math.pi
_INT32_WRAP: Final = 1 << 32
_INT32_HALF: Final = 1 << 31

#: CiA 402 objects the unit rules read, (index, sub-index): encoder resolution 0x608F, gear
#: ratio 0x6091, feed constant 0x6092, motor rated torque 0x6076.
SCALING_OBJECTS: tuple[tuple[int, int], ...] = (
    (0x608F, 1), (0x608F, 2), (0x6091, 1), (0x6091, 2), (0x6092, 1), (0x6092, 2), (0x6076, 0),
)
#: Our own drive's scaling objects (drivers/eds/servo_drive.eds): 0x2200.1 linear-scale
#: resolution, nm; 0x2200.2 feed constant, nm per motor revolution.
OWN_SCALING_OBJECTS: tuple[tuple[int, int], ...] = ((0x2200, 1), (0x2200, 2))
#: 0x2000 sub-index of each firmware gain on our own drive.
GAIN_SUBINDEX: dict[str, int] = {
    "Kp": 1, "Ki": 2, "Ka": 3, "Kt": 4, "acc_gain_s": 5, "current_tau_s": 6, "Kv_pos": 7,
}


class UnitsError(DriversError, ValueError):
    """Drive units are invalid or cannot be decided (the message names the value)."""


def wrap_int32(value: int) -> int:
    """Two's-complement wrap into INTEGER32 (position counters roll over like a real drive)."""
    return (value + _INT32_HALF) % _INT32_WRAP - _INT32_HALF


def clip_int16(value: int) -> int:
    """Saturate into INTEGER16 (the torque objects 0x6071/0x6077)."""
    return max(-32768, min(32767, value))


def _positive_finite(name: str, value: float) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value) or value <= 0:
        raise UnitsError(f"{name} = {value!r} must be finite and > 0")


@dataclass(frozen=True)
class DriveUnits:
    """The units of one drive on the bus, and the machine data behind them.

    Parameters
    ----------
    counts_per_rev : int
        Motor encoder increments per motor revolution (0x608F.1 / 0x608F.2).
    feed_m_per_rev : float
        Load travel per motor revolution, m (the machine file's feed; 0x2200.2 on our drive).
    scale_resolution_m : float
        Linear-scale increment, m (the 0x60E4.1 unit; 0x2200.1 on our drive).
    rated_torque_Nm : float
        The base of the ‰ torques, N m (0x6076).
    position_per_rev : Fraction, optional
        Position units per motor revolution (the factor group's feed / gear); None: the
        position unit is one encoder increment (``counts_per_rev`` per revolution).

    Raises
    ------
    UnitsError
        If a value is not finite and > 0, or ``counts_per_rev`` is not a positive int.

    Notes
    -----
    :meth:`from_values` / :meth:`from_od` give the rules (see the module docstring). The
    conversions are the same for positions, velocities and accelerations (position units,
    per s, per s²).
    """

    counts_per_rev: int
    feed_m_per_rev: float
    scale_resolution_m: float
    rated_torque_Nm: float
    position_per_rev: Fraction | None = None

    def __post_init__(self) -> None:
        counts = self.counts_per_rev
        if isinstance(counts, bool) or not isinstance(counts, int) or counts < 1:
            raise UnitsError(f"counts_per_rev = {counts!r} must be an int >= 1")
        _positive_finite("feed_m_per_rev", self.feed_m_per_rev)
        _positive_finite("scale_resolution_m", self.scale_resolution_m)
        _positive_finite("rated_torque_Nm", self.rated_torque_Nm)
        if self.position_per_rev is not None:
            ppr = Fraction(self.position_per_rev)
            if ppr <= 0:
                raise UnitsError(f"position_per_rev = {ppr} must be > 0")
            object.__setattr__(self, "position_per_rev", ppr)

    # ------------------------------------------------------------------ derived values

    @property
    def position_units_per_rev(self) -> Fraction:
        """Position units per motor revolution (``counts_per_rev`` without a factor group)."""
        ppr = self.position_per_rev
        return Fraction(self.counts_per_rev) if ppr is None else ppr

    @property
    def position_per_inc(self) -> Fraction:
        """Position units per encoder increment (1 without a factor group)."""
        return self.position_units_per_rev / self.counts_per_rev

    @property
    def m_per_position_unit(self) -> float:
        """Load travel per position unit, m (also m/s per unit/s, m/s² per unit/s²)."""
        return self.feed_m_per_rev / float(self.position_units_per_rev)

    @property
    def m_per_inc(self) -> float:
        """Load travel per encoder increment, m."""
        return self.feed_m_per_rev / self.counts_per_rev

    @property
    def feedback_scale(self) -> float:
        """The firmware's velocity unit per motor rad/s, m/rad (feed / 2π)."""
        return self.feed_m_per_rev / TWO_PI

    def position_of_inc(self, increments: int) -> int:
        """Encoder increments -> position units, truncated towards −∞ (exact)."""
        ppi = self.position_per_inc
        if ppi == 1:
            return increments
        return increments * ppi.numerator // ppi.denominator

    def m_of_position(self, position: float) -> float:
        """Position units (/s, /s²) -> m (m/s, m/s²) of load travel."""
        return position * self.m_per_position_unit

    def position_of_m(self, metres: float) -> float:
        """m (m/s, m/s²) of load travel -> position units (/s, /s²), not rounded."""
        return metres / self.m_per_position_unit

    def per_mille_of_Nm(self, torque_Nm: float) -> float:
        """N m -> ‰ of the rated torque, not rounded."""
        return torque_Nm / self.rated_torque_Nm * 1000.0

    def Nm_of_per_mille(self, per_mille: float) -> float:
        """‰ of the rated torque -> N m."""
        return per_mille * 1e-3 * self.rated_torque_Nm

    def position_per_s_of_rpm(self, rpm: float) -> float:
        """Motor speed in rpm (0x6080) -> position units/s."""
        return rpm / 60.0 * float(self.position_units_per_rev)

    # ------------------------------------------------------------------ the rules

    @classmethod
    def from_values(
        cls,
        values: Mapping[tuple[int, int], Value],
        fallback: DriveUnits | None = None,
        *,
        own_objects: bool = False,
    ) -> DriveUnits:
        """The units of a drive from the values of its scaling objects (the module docstring
        gives the rules).

        Parameters
        ----------
        values : mapping
            ``(index, sub-index) -> value`` of the objects of :data:`SCALING_OBJECTS` (and,
            with ``own_objects``, :data:`OWN_SCALING_OBJECTS`) that the drive has; an
            absent key is an object the drive lacks.
        fallback : DriveUnits, optional
            The machine file's units, for what the drive lacks.
        own_objects : bool
            The drive is ours: 0x2200.1 / 0x2200.2 hold the scale resolution and the feed
            (nm). False for a vendor drive, whose 0x2200 (if any) means something else.

        Returns
        -------
        DriveUnits

        Raises
        ------
        drivers.od.ValueRangeError
            If an object's value gives no valid unit (0x608F not a whole number of
            increments per revolution, a zero denominator or feed); the message names it.
        UnitsError
            If the drive lacks an object and there is no fallback.
        """

        def need(what: str, keys: str) -> DriveUnits:
            if fallback is None:
                raise UnitsError(f"the drive has no {keys} and no fallback gives the {what}")
            return fallback

        def integer(key: tuple[int, int]) -> int:
            value = values[key]
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ValueRangeError(
                    f"0x{key[0]:04X}:{key[1]:02X} = {value!r} must be a whole number >= 1"
                )
            return value

        if (0x608F, 1) in values and (0x608F, 2) in values:
            increments, revolutions = integer((0x608F, 1)), integer((0x608F, 2))
            if increments % revolutions:
                raise ValueRangeError(
                    f"0x608F: {increments} increments per {revolutions} revolutions is not a "
                    "whole number of increments per revolution"
                )
            counts = increments // revolutions
        else:
            counts = need("encoder increments per revolution", "0x608F").counts_per_rev
        if (0x6092, 1) in values and (0x6092, 2) in values:
            feed = Fraction(integer((0x6092, 1)), integer((0x6092, 2)))
            gear = Fraction(1)
            if (0x6091, 1) in values and (0x6091, 2) in values:
                gear = Fraction(integer((0x6091, 1)), integer((0x6091, 2)))
            position_per_rev: Fraction | None = feed / gear
            if position_per_rev == counts:
                position_per_rev = None  # the position unit is one increment
        else:
            position_per_rev = None if fallback is None else fallback.position_per_rev
        rated = values.get((0x6076, 0))
        if isinstance(rated, int) and not isinstance(rated, bool) and rated > 0:
            rated_Nm = rated * 1e-3  # 0x6076 is in mN m
        else:
            rated_Nm = need("rated torque", "0x6076").rated_torque_Nm
        if own_objects and all(key in values for key in OWN_SCALING_OBJECTS):
            scale_res_m = integer((0x2200, 1)) * 1e-9
            feed_m = integer((0x2200, 2)) * 1e-9
        else:
            base = need("feed and the linear-scale resolution", "own scaling objects")
            scale_res_m, feed_m = base.scale_resolution_m, base.feed_m_per_rev
        return cls(counts, feed_m, scale_res_m, rated_Nm, position_per_rev)

    @classmethod
    def from_od(
        cls,
        od: ObjectDictionary,
        fallback: DriveUnits | None = None,
        *,
        own_objects: bool = False,
        override: tuple[int, int, Value] | None = None,
    ) -> DriveUnits:
        """:meth:`from_values` on the current values of ``od``.

        Parameters
        ----------
        od : ObjectDictionary
            The drive's objects (the virtual drive's own, or a CNC's copy holding the values
            it read back).
        fallback, own_objects
            As :meth:`from_values`.
        override : (index, sub-index, value), optional
            A pending write to take instead of the current value (to validate it).

        Raises
        ------
        drivers.od.ValueRangeError, UnitsError
            As :meth:`from_values`.
        """
        keys = SCALING_OBJECTS + (OWN_SCALING_OBJECTS if own_objects else ())
        values = {key: od.get(*key) for key in keys if key in od}
        if override is not None and override[:2] in values:
            values[override[0], override[1]] = override[2]
        return cls.from_values(values, fallback, own_objects=own_objects)


@functools.cache
def shipped_gains() -> FirmwareGains:
    """The firmware gains of our shipped drive's EDS defaults (0x2000, 0x6072 × 0x6076,
    0x608F, 0x2200.2): the base a machine file's ``[drive.gains]`` overrides."""
    return UnitScaling(ObjectDictionary.from_eds()).gains()


@dataclass(frozen=True)
class DriveTwin:
    """What the machine file says about a drive that its EDS cannot: the drive a virtual
    drive is the twin of.

    A real drive knows its motor, its encoder and its mechanics from its commissioning; a
    virtual drive takes them from here. :class:`drivers.virtual_drive.VirtualServoDrive`
    uses it twice: what a vendor EDS lacks (our own manufacturer objects, 0x608F, 0x6076)
    comes from it, and the scaling objects the EDS has start at its values.

    Parameters
    ----------
    units : DriveUnits
        The machine file's units: encoder increments per revolution (``encoder_counts``),
        the feed (m per motor revolution), the linear-scale resolution
        (``drive.scale_resolution_m``), the rated torque (``drive.rated_torque_Nm``); its
        ``position_per_rev`` is the position unit of a drive without 0x6092.
    gains : FirmwareGains, optional
        The firmware gains (default: :func:`shipped_gains`). Its ``feedback_scale`` and
        ``encoder_counts`` are not used: they follow the drive's units. Its
        ``torque_limit_Nm`` is used when the drive has no 0x6072 (else 0x6072 ‰ of the
        rated torque is the limit).
    quick_stop_decel_m_s2 : float
        The stop ramp's deceleration when the drive has no 0x6085 or it reads 0, m/s²;
        0: none (then such a drive stops at once, without a ramp).
    position_feedforward : float
        In CSP and interpolated position: the fraction (0..1) of the position target's slope
        the drive adds to its velocity set-point, the velocity feed-forward a drive's position
        loop derives from its own command (a manufacturer parameter on real drives; 0: none,
        the axis then lags by v / Kv_pos).

    Raises
    ------
    UnitsError
        If ``quick_stop_decel_m_s2`` is negative or not finite, or ``position_feedforward``
        is outside 0..1.
    """

    units: DriveUnits
    gains: FirmwareGains | None = None
    quick_stop_decel_m_s2: float = 0.0
    position_feedforward: float = 0.0

    def __post_init__(self) -> None:
        decel = self.quick_stop_decel_m_s2
        if not (math.isfinite(decel) and decel >= 0.0):
            raise UnitsError(f"quick_stop_decel_m_s2 = {decel!r} must be finite and >= 0")
        ff = self.position_feedforward
        if not (math.isfinite(ff) and 0.0 <= ff <= 1.0):
            raise UnitsError(f"position_feedforward = {ff!r} must be within 0..1")

    @property
    def firmware_gains(self) -> FirmwareGains:
        """:attr:`gains`, or the shipped defaults, with this twin's feedback scale and
        encoder increments."""
        gains = self.gains if self.gains is not None else shipped_gains()
        return replace(gains, feedback_scale=self.units.feedback_scale,
                       encoder_counts=self.units.counts_per_rev)


class UnitScaling:
    """The conversions of one drive, cached from its object dictionary.

    Parameters
    ----------
    od : ObjectDictionary
        The drive's objects (:data:`SCALING_OBJECTS`, 0x6080, 0x6072, and on our own drive
        0x2000 and 0x2200).
    linear_axis : bool
        The firmware reports a linear axis (position feedback from ``x_scale_m``).
    twin : DriveTwin, optional
        The machine data for what the objects lack (required when ``own_objects`` is False).
    own_objects : bool
        The objects are our drive's (0x2000 gains, 0x2200 scaling); False for a vendor EDS:
        the gains and the feed come from ``twin``.

    Attributes
    ----------
    units : DriveUnits
        The units now.
    counts : int
        Encoder increments per revolution.
    feedback_scale : float
        Firmware velocity unit per motor rad/s, m/rad (feed / 2π).
    m_per_inc : float
        Motor-side linear travel per encoder increment, m.
    m_per_pu : float
        Motor-side linear travel per position unit, m.
    feed_m : float
        Feed, m per motor revolution.
    scale_res_m : float
        Linear-scale resolution, m.
    rated_Nm : float
        Rated torque, N m.
    max_speed_pu_s : float
        Maximum speed 0x6080, position units/s (inf when the drive has no 0x6080).
    position_unit : str
        ``inc`` when the position unit is one increment, else ``pu`` (for messages).

    Raises
    ------
    UnitsError
        If ``own_objects`` is False and there is no ``twin``.

    Notes
    -----
    :meth:`refresh` must run after every write to a scaling object or 0x6080 (the drive
    hooks it on those objects): the cyclic path reads the cached values every SYNC.
    """

    def __init__(
        self,
        od: ObjectDictionary,
        *,
        linear_axis: bool = False,
        twin: DriveTwin | None = None,
        own_objects: bool = True,
    ) -> None:
        if not own_objects and twin is None:
            raise UnitsError("a drive without our own objects needs a DriveTwin for its units")
        self.od = od
        self.linear_axis = linear_axis
        self.twin = twin
        self.own_objects = own_objects
        self._fallback = None if twin is None else twin.units
        self._has_max_speed = (0x6080, 0) in od
        self._has_max_torque = (0x6072, 0) in od
        self.refresh()

    def units_with(self, override: tuple[int, int, Value] | None = None) -> DriveUnits:
        """The units of the objects, with one pending write ``(index, sub, value)``.

        Raises
        ------
        drivers.od.ValueRangeError
            If the values give no valid unit.
        """
        return DriveUnits.from_od(self.od, self._fallback, own_objects=self.own_objects,
                                  override=override)

    def refresh(self, *_: object) -> None:
        """Re-read the scaling objects (usable as an OD ``changed`` hook)."""
        units = self.units_with()
        self.units = units
        self.counts = units.counts_per_rev
        self.feed_m = units.feed_m_per_rev
        self.feedback_scale = units.feedback_scale
        self.m_per_inc = units.m_per_inc
        self.m_per_pu = units.m_per_position_unit
        self.scale_res_m = units.scale_resolution_m
        self.rated_Nm = units.rated_torque_Nm
        ppi = units.position_per_inc
        self._ppi = None if ppi == 1 else (ppi.numerator, ppi.denominator)
        self.position_unit = "inc" if ppi == 1 else "pu"
        self._pu_per_rad = float(units.position_units_per_rev) / TWO_PI
        self.max_speed_pu_s = (units.position_per_s_of_rpm(int(self.od.get(0x6080)))
                               if self._has_max_speed else math.inf)

    # ------------------------------------------------------------------ SI -> drive units

    def position_pu(self, actual: Actuals) -> int:
        """Position feedback, position units (not wrapped; see the module docstring)."""
        if self.linear_axis:
            inc = math.floor(actual.x_scale_m / self.m_per_inc + 0.5)
        else:
            inc = math.floor(actual.theta_m_rad * self.counts / TWO_PI)
        ppi = self._ppi
        return inc if ppi is None else inc * ppi[0] // ppi[1]

    def velocity_pu_s(self, actual: Actuals) -> int:
        """Velocity feedback, position units/s (not wrapped)."""
        if self.linear_axis:
            return _round(actual.v_load_m_s / self.m_per_pu)
        return _round(actual.omega_m_rad_s * self._pu_per_rad)

    def torque_per_mille(self, torque_Nm: float) -> int:
        """Torque in ‰ of the rated torque, saturated to INTEGER16 (0x6077)."""
        return clip_int16(_round(torque_Nm / self.rated_Nm * 1000.0))

    def scale_inc(self, actual: Actuals) -> int:
        """Linear-scale reading in scale increments (not wrapped; 0x60E4.1)."""
        return _round(actual.x_scale_m / self.scale_res_m)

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

    def m_of_pu(self, position: float) -> float:
        """Position units (or units/s, /s²) -> m (m/s, m/s²) of the linear axis."""
        return position * self.m_per_pu

    def torque_of_per_mille(self, per_mille: int) -> float:
        """‰ of the rated torque -> N m."""
        return per_mille * 1e-3 * self.rated_Nm

    def quick_stop_decel(self, value_pu_s2: int | None) -> float:
        """The stop ramp's deceleration in the firmware's velocity unit per s (m/s²).

        Parameters
        ----------
        value_pu_s2 : int or None
            0x6085, position units/s² (None: the drive has no 0x6085).

        Returns
        -------
        float
            0x6085 when > 0, else the twin's ``quick_stop_decel_m_s2`` when > 0, else inf
            (the ramp ends at once).
        """
        if value_pu_s2 is not None and value_pu_s2 > 0:
            return self.m_of_pu(value_pu_s2)
        twin = self.twin
        if twin is not None and twin.quick_stop_decel_m_s2 > 0.0:
            return twin.quick_stop_decel_m_s2
        return math.inf

    def gains(self, override: tuple[int, int, Value] | None = None) -> FirmwareGains:
        """Firmware gains from the objects, with one pending write ``(index, sub, value)``.

        On our own drive: 0x2000 and the torque limit 0x6072 ‰ × the rated torque. On a
        vendor drive: the twin's gains, with the torque limit 0x6072 ‰ × the rated torque
        when the drive has 0x6072. Both with the feedback scale and the encoder increments
        of the units.

        Raises
        ------
        drivers.od.ValueRangeError
            If the scaling objects give no valid unit (0x608F not a whole number of
            increments per revolution, ...).
        """

        def get(index: int, sub: int) -> Value:
            if override is not None and override[:2] == (index, sub):
                return override[2]
            return self.od.get(index, sub)

        units = self.units_with(override)
        rated_Nm = units.rated_torque_Nm
        if self.own_objects:
            sub = GAIN_SUBINDEX
            gains = FirmwareGains(
                Kp=float(get(0x2000, sub["Kp"])),
                Ki=float(get(0x2000, sub["Ki"])),
                Ka=float(get(0x2000, sub["Ka"])),
                Kt=float(get(0x2000, sub["Kt"])),
                torque_limit_Nm=int(get(0x6072, 0)) * 1e-3 * rated_Nm,
                acc_gain_s=float(get(0x2000, sub["acc_gain_s"])),
                current_tau_s=float(get(0x2000, sub["current_tau_s"])),
                Kv_pos=float(get(0x2000, sub["Kv_pos"])),
            )
        else:
            assert self.twin is not None
            gains = self.twin.firmware_gains
            if self._has_max_torque:
                gains = replace(gains, torque_limit_Nm=int(get(0x6072, 0)) * 1e-3 * rated_Nm)
        return replace(gains, feedback_scale=units.feedback_scale,
                       encoder_counts=units.counts_per_rev)


__all__ = [
    "GAIN_SUBINDEX",
    "OWN_SCALING_OBJECTS",
    "SCALING_OBJECTS",
    "TWO_PI",
    "DriveTwin",
    "DriveUnits",
    "UnitScaling",
    "UnitsError",
    "clip_int16",
    "shipped_gains",
    "wrap_int32",
]
