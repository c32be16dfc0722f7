"""The actual values a drive's firmware reports each bus cycle: :class:`Actuals`.

Its own module so that :mod:`drivers.compiled` compiles it with the hot path: the drive,
the firmware channels and the unit scaling read and write these fields every cycle, and a
compiled class gives them direct attribute access. :mod:`drivers.firmware_api` exports it.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class Actuals:
    """Plant and firmware values at the end of the last step (SI units).

    Attributes
    ----------
    theta_m_rad : float
        Motor angle (continuous, not quantised), rad; NaN on a linear axis
        (:attr:`FirmwareChannel.linear_axis`).
    omega_m_rad_s : float
        Motor angular velocity, rad/s; NaN on a linear axis.
    x_load_m : float
        Load (table) position, m.
    v_load_m_s : float
        Load velocity, m/s; on a linear axis the drive's velocity feedback.
    a_load_m_s2 : float
        Load acceleration, m/s².
    x_scale_m : float
        Linear-scale reading, quantised to the scale resolution, m; on a linear axis the
        drive's position feedback.
    torque_Nm : float
        Motor torque applied during the last drive tick, N m (a cylinder's force in N on a
        linear hydraulic axis).
    torque_limited : bool
        True when the torque limit clipped the command during the last cycle.
    """

    theta_m_rad: float = 0.0
    omega_m_rad_s: float = 0.0
    x_load_m: float = 0.0
    v_load_m_s: float = 0.0
    a_load_m_s2: float = 0.0
    x_scale_m: float = 0.0
    torque_Nm: float = 0.0
    torque_limited: bool = False


__all__ = ["Actuals"]
