"""The seam between a virtual drive's CANopen node and its firmware.

A virtual CiA 402 drive (:mod:`drivers.virtual_drive`) talks to its firmware only
through :class:`FirmwareChannel`. Two implementations of the drive firmware exist (the
Python one in :mod:`drivers.firmware`, the in-FMU one in the plant layer):

* the **fast path**: the firmware runs in C inside the plant FMU, so Python crosses into C
  once per bus cycle (one ``fmi2DoStep`` of a whole cycle);
* the **Python path**: the same algorithm in Python, stepping a user's torque-in plant
  FMU once per drive tick.

Lifecycle, once per bus cycle (driven by the co-simulation master, never by the drive):

1. the drive reads :attr:`FirmwareChannel.actual` (values latched at SYNC) for its TPDO;
2. the drive calls :meth:`FirmwareChannel.set_command` with the targets latched at SYNC,
   and :meth:`FirmwareChannel.set_excitation` when its measuring function runs;
3. the master steps the plant for one bus cycle (``ticks_per_cycle`` drive ticks);
4. the drive reads :attr:`FirmwareChannel.actual` and :attr:`FirmwareChannel.trace` for
   its fault checks and its trace buffer.

Units: the firmware's *velocity unit* is ``feedback_scale`` times motor rad/s, so m/s for a
ballscrew (feedback_scale = h_p/2π in m/rad) and rad/s when feedback_scale is 1.

Linear axes: a channel whose axis has no motor angle (a hydraulic cylinder read by a linear
encoder) sets :attr:`FirmwareChannel.linear_axis`; its :class:`Actuals` carry the position
and velocity in m and m/s (``x_scale_m``, ``v_load_m_s``) and NaN motor angle and speed, and
the drive's unit scaling (:mod:`drivers.unit_scaling`) takes its position feedback from the
linear values.
"""

from __future__ import annotations

import enum
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from drivers.actuals import Actuals


class FirmwareMode(enum.IntEnum):
    """Firmware operating mode; the active modes carry their CiA 402 0x6060 values."""

    OFF = 0  # power stage disabled: zero torque, integrators reset
    CSP = 8  # CiA 402 0x6060 = 8, cyclic synchronous position
    CSV = 9  # CiA 402 0x6060 = 9, cyclic synchronous velocity
    CST = 10  # CiA 402 0x6060 = 10, cyclic synchronous torque


class ExcitationPoint(enum.IntEnum):
    """Where the measuring function adds its excitation samples."""

    NONE = 0
    TORQUE = 1  # added to the torque command (N m), after the velocity loop
    VELOCITY = 2  # added to the velocity setpoint (velocity unit), before the velocity loop


@dataclass(frozen=True)
class FirmwareGains:
    """Drive firmware gains; the defaults are the textbook ballscrew example (docs/physics.md §1).

    Attributes
    ----------
    Kp : float
        Velocity PI proportional gain, V per velocity unit (700 V/(m/s) in the example).
    Ki : float
        Velocity PI integral gain, V per (velocity unit · s) (500 in the example).
    Ka : float
        Current amplifier gain, A/V (the current loop is this gain).
    Kt : float
        Motor torque constant, N m/A.
    torque_limit_Nm : float
        Symmetric torque limit, N m.
    acc_gain_s : float
        Acceleration feedback gain in s: ``1/ω0`` for active damping, 0 to switch it off.
        The table acceleration (velocity unit/s) times this gain is added to the feedback.
    current_tau_s : float
        Time constant of an optional first-order current loop, s; 0 means a pure gain.
    Kv_pos : float
        Drive-side position loop gain used in CSP mode, 1/s.
    feedback_scale : float
        Velocity unit per motor rad/s (m/rad for a ballscrew: h_p/2π).
    encoder_counts : int
        Motor encoder increments per revolution; the firmware differentiates the quantised
        encoder angle (backward difference) to get its velocity feedback.
    """

    Kp: float = 700.0
    Ki: float = 500.0
    Ka: float = 0.887
    Kt: float = 0.72
    torque_limit_Nm: float = 20.0
    acc_gain_s: float = 0.0
    current_tau_s: float = 0.0
    Kv_pos: float = 0.0
    feedback_scale: float = 0.02 / (2.0 * np.pi)
    encoder_counts: int = 1 << 20


#: Row order of :attr:`FirmwareChannel.trace`.
TRACE_SIGNALS: tuple[str, ...] = ("torque_Nm", "omega_m_rad_s", "v_load_m_s", "a_load_m_s2")


class FirmwareChannel(ABC):
    """One drive's firmware, as its CANopen node sees it. See the module docstring."""

    #: Drive ticks per bus cycle (8 for 125 µs ticks and a 1 ms cycle).
    ticks_per_cycle: int

    #: The axis is measured in m only, with no motor angle (a hydraulic cylinder with its
    #: linear encoder). The drive then takes its position (0x6064) from
    #: :attr:`Actuals.x_scale_m` and its velocity (0x606C) from :attr:`Actuals.v_load_m_s`,
    #: in increments of feed constant / increments per revolution (0x2200.2 / 0x608F); the
    #: channel reports NaN for the motor angle and speed.
    linear_axis: bool = False

    @abstractmethod
    def set_gains(self, gains: FirmwareGains) -> None:
        """Apply new gains; they take effect at the next drive tick.

        Raises
        ------
        drivers.errors.FirmwareError
            If a gain is not finite or out of its range; the message names it.
        """

    @abstractmethod
    def set_command(
        self,
        mode: FirmwareMode,
        position_target: float = 0.0,
        velocity_target: float = 0.0,
        torque_target_Nm: float = 0.0,
        velocity_offset: float = 0.0,
        torque_offset_Nm: float = 0.0,
    ) -> None:
        """Latch the targets for the next cycle (position in m·(velocity unit/m), i.e. the
        velocity unit times s; velocity in the velocity unit; torque in N m)."""

    @abstractmethod
    def set_excitation(self, point: ExcitationPoint, samples: np.ndarray) -> None:
        """Add ``samples`` (length ``ticks_per_cycle``, one per drive tick) at ``point``
        during the next cycle only."""

    @property
    @abstractmethod
    def actual(self) -> Actuals:
        """Values at the end of the last cycle."""

    @property
    @abstractmethod
    def trace(self) -> np.ndarray:
        """Per-tick samples of the last cycle, shape ``(len(TRACE_SIGNALS), ticks_per_cycle)``,
        each taken at the end of its tick (torque: the value applied during the tick)."""
