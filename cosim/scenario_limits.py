"""What a machine file's values must fit before anything runs.

:func:`cosim.machines.load_machine` checks these on the machine file as the machine runs it
(after its type's settings are applied), and the run commands check the simulated time, all
before a bus, a trace or the output folder is opened:

* :func:`check_drive_values`: every value the CNC writes to a drive (by SDO at bring-up or
  during the commissioning, or as a cyclic target) fits the drive object's CiA 301 type: a
  REAL32 is finite and at most :data:`~drivers.od.REAL32_MAX` in magnitude (the gains
  0x2000, the acceleration feedback 1/ω0), an UNSIGNED16/32 or INTEGER32 holds the value as
  a whole number of the object's unit (rated torque in mN m, torque limit in ‰, scale
  resolution and feed in nm, following error window and move in encoder increments), and
  the drive firmware's gain rules hold (:func:`drivers.firmware.check_gains`, the limits of
  ``fmus/firmware_blocks.toml``);
* :func:`check_simulated_time`: a run's planned simulated time is at most
  ``limits.max_simulated_time_s``.

The keys whose ranges a single value's type and bounds already fix (heartbeats in
UNSIGNED16 ms, encoder increments in 1..2^31-1, node IDs, measuring-function chirps) are
checked when the machine file is built (:mod:`cosim.scenario_build`). Every message names
the machine-file key and its value, and for a value that the machine type derives from its
own settings (:attr:`cosim.machines.MachineType.derived`), where it comes from.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from cosim.errors import ScenarioError
from cosim.scenario import Scenario
from drivers.od import REAL32_MAX

#: Largest UNSIGNED16, UNSIGNED32 and INTEGER32.
U16_MAX = 0xFFFF
U32_MAX = 0xFFFF_FFFF
I32_MAX = 0x7FFF_FFFF


def _real32(subject: str, value: float) -> None:
    if not (math.isfinite(value) and abs(value) <= REAL32_MAX):
        raise ScenarioError(f"{subject}: the drive holds it in a REAL32 object, which holds "
                            f"|x| <= {REAL32_MAX:g}")


def check_units(subject: str, exact: float, unit: str, what: str, *, hi: int = U32_MAX,
           whole: bool = True) -> None:
    """Refuse a value that the drive's integer object ``what`` cannot hold: ``exact`` (the
    value in the object's ``unit``) rounded must lie in 1..hi, and with ``whole`` be a whole
    number (within 1e-6 relative). ``subject`` names the key and its value.

    Raises
    ------
    ScenarioError
        Naming ``subject``, the value in the object's unit and what the object holds.
    """
    n = round(exact) if math.isfinite(exact) else None
    if n is None or not 1 <= n <= hi:
        raise ScenarioError(f"{subject} is {exact:g} {unit}; the drive's {what} holds "
                            f"1..{hi} {unit}")
    if whole and abs(exact - n) > 1e-6 * max(1.0, exact):
        raise ScenarioError(f"{subject} is {exact:g} {unit}; the drive's {what} takes a whole "
                            f"number of {unit}")


def check_drive_values(
    sc: Scenario,
    feeds_m: Sequence[float] | None = None,
    *,
    derived: Mapping[str, str] | None = None,
    experiments: Sequence[str] = ("active_damping", "move"),
) -> None:
    """Refuse a machine file with a value the drives cannot hold (see the module docstring).

    Parameters
    ----------
    sc : Scenario
        The machine file as the machine runs it (its type's settings applied).
    feeds_m : sequence of float, optional
        Load travel per motor revolution of each drive, m; without it the values that
        depend on it (feed, following error window, the move in increments) are left to the
        bring-up.
    derived : mapping, optional
        Keys the machine type sets from its own settings -> where from (named in messages).
    experiments : sequence of str
        The ``[experiments.*]`` the machine runs (``active_damping``: its 1/ω0 is written to
        the drives; ``move``: its distance is a position target).

    Raises
    ------
    ScenarioError
        Naming the key and its value.
    """
    from drivers.errors import FirmwareError
    from drivers.firmware import check_gains
    from drivers.firmware_api import FirmwareGains

    derived = derived or {}

    def subject(key: str, value: float, unit: str = "") -> str:
        where = f" ({derived[key]})" if key in derived else ""
        return f"{key} = {value:g}{unit and ' ' + unit}{where}"

    d, g = sc.drive, sc.drive.gains
    for name in ("Kp", "Ki", "Ka", "Kt", "current_tau_s", "Kv_pos"):
        _real32(subject(f"drive.gains.{name}", getattr(g, name)), getattr(g, name))
    omega0 = sc.experiments.active_damping.omega0_rad_s
    acc_gain = 1.0 / omega0 if "active_damping" in experiments else 0.0
    _real32(subject("experiments.active_damping.omega0_rad_s", omega0, "rad/s")
            + f" gives the acceleration feedback gain 1/ω0 = {acc_gain:g} s", acc_gain)
    check_units(subject("drive.rated_torque_Nm", d.rated_torque_Nm, "N m"),
           d.rated_torque_Nm * 1e3, "mN m", "motor rated torque (UNSIGNED32)")
    check_units(subject("drive.gains.torque_limit_Nm", g.torque_limit_Nm, "N m")
           + f" of drive.rated_torque_Nm = {d.rated_torque_Nm:g} N m",
           g.torque_limit_Nm / d.rated_torque_Nm * 1e3, "‰", "max torque (UNSIGNED16)",
           hi=U16_MAX, whole=False)
    check_units(subject("drive.scale_resolution_m", d.scale_resolution_m, "m"),
           d.scale_resolution_m * 1e9, "nm", "linear scale resolution (UNSIGNED32)")
    for i, ax in enumerate(sc.axes):
        counts_key = f"axes[{i}].encoder_counts" if ax.encoder_counts else "drive.encoder_counts"
        counts = ax.encoder_counts or d.encoder_counts
        feed = feeds_m[i] if feeds_m is not None else None
        try:
            check_gains(FirmwareGains(
                Kp=g.Kp, Ki=g.Ki, Ka=g.Ka, Kt=g.Kt, torque_limit_Nm=g.torque_limit_Nm,
                acc_gain_s=acc_gain, current_tau_s=g.current_tau_s,
                Kv_pos=g.Kv_pos, encoder_counts=counts,
                **({"feedback_scale": feed / (2.0 * math.pi)} if feed else {})))
        except FirmwareError as err:
            raise ScenarioError(f"drive.gains of axes[{i}] ({ax.name}): the drive firmware "
                                f"refuses them: {err}") from None
        if feed is None:
            continue
        feed_key = (f"axes[{i}].feed_constant_m = {feed:g} m" if ax.feed_constant_m > 0 else
                    f"the feed of axes[{i}] ({ax.name}) from its feed_parameter "
                    f"{ax.feed_parameter!r}, {feed:g} m per motor revolution,")
        check_units(feed_key, feed * 1e9, "nm", "feed constant (UNSIGNED32)")
        m_per_inc = feed / counts
        window = d.following_error_window_m
        check_units(subject("drive.following_error_window_m", window, "m")
               + f" over {feed:g} m / {counts} increments of axes[{i}] ({ax.name}) "
               f"({counts_key})", window / m_per_inc, "increments",
               "following error window (UNSIGNED32)", hi=U32_MAX - 1, whole=False)
        decel = d.quick_stop_decel_m_s2
        check_units(subject("drive.quick_stop_decel_m_s2", decel, "m/s²")
                    + f" over {feed:g} m / {counts} increments of axes[{i}] ({ax.name})",
                    decel / m_per_inc, "increments/s²",
                    "quick stop deceleration 0x6085 (UNSIGNED32)", whole=False)
        if "move" in experiments:
            _check_move(sc, i, m_per_inc)


def _check_move(sc: Scenario, i: int, m_per_inc: float) -> None:
    """The move's length and peak speed in encoder increments (and per s) of axis ``i``
    within the drive's INTEGER32 position and velocity (0x607A/0x6064, 0x60FF)."""
    from cosim.cnc.profile import JerkLimitedProfile

    mv, ax = sc.experiments.move, sc.axes[i]
    if abs(mv.distance_m) / m_per_inc > I32_MAX:
        raise ScenarioError(
            f"experiments.move.distance_m = {mv.distance_m:g} m is "
            f"{abs(mv.distance_m) / m_per_inc:g} encoder increments of axes[{i}] ({ax.name}): "
            f"beyond the drive's INTEGER32 position (at most {I32_MAX}, "
            f"{I32_MAX * m_per_inc:g} m)")
    v_peak = JerkLimitedProfile(0.0, mv.distance_m, mv.v_max_m_s, mv.a_max_m_s2,
                                mv.j_max_m_s3).v_peak_m_s
    if v_peak / m_per_inc > I32_MAX:
        raise ScenarioError(
            f"experiments.move.v_max_m_s = {mv.v_max_m_s:g} m/s: the move reaches "
            f"{v_peak:g} m/s, {v_peak / m_per_inc:g} encoder increments/s of axes[{i}] "
            f"({ax.name}): beyond the drive's INTEGER32 velocity (at most {I32_MAX} "
            f"increments/s, {I32_MAX * m_per_inc:g} m/s)")


def check_simulated_time(sc: Scenario, planned_s: float, what: str) -> None:
    """Refuse a run that would simulate more than ``limits.max_simulated_time_s``.

    Parameters
    ----------
    sc : Scenario
        The machine file (its ``[limits]``).
    planned_s : float
        The run's planned simulated time, s.
    what : str
        What the run is and what its time is made of, for the message.

    Raises
    ------
    ScenarioError
        Naming the planned time and the key that raises the limit.
    """
    limit = sc.limits.max_simulated_time_s
    if not planned_s <= limit:
        raise ScenarioError(
            f"{what} would simulate {planned_s:g} s, more than limits.max_simulated_time_s = "
            f"{limit:g} s; shorten it, or raise the limit (e.g. --set "
            f"limits.max_simulated_time_s={_above(planned_s)})")


def _above(planned_s: float) -> str:
    """A round limit above ``planned_s`` for the message (a TOML literal)."""
    return f"{planned_s * 1.01:.3g}"


__all__ = ["I32_MAX", "U16_MAX", "U32_MAX", "check_drive_values", "check_simulated_time",
           "check_units"]
