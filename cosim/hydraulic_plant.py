"""The press brake's hydraulic axis controllers as drive firmware, in the plant layer.

The press-brake FMU runs one hydraulic axis controller per cylinder (``hy1_`` / ``hy2_``,
``fmus/pressbrake/hydraulic_axis.c``, Python twin :mod:`drivers.hydraulic_firmware`). The
virtual CiA 402 drive (:class:`drivers.virtual_drive.VirtualServoDrive`) talks to it through
:class:`HydraulicChannel`, a *CiA 402-like mapping* (no CiA 408 profile):

========================  =====================================================================
CiA 402 object / mode     hydraulic axis
========================  =====================================================================
0x608F = 1 inc / "rev"    one increment per "revolution"; with the feed constant 0x2200.2 =
0x2200.2 = 5000 nm        5000 nm the position unit is one 5 µm linear-encoder count
0x607A (CSP, 0x6060 = 8)  controller mode 2 (position PI with the force limit), position target
                          in m (the drive converts increments with 0x2200.2 / 0x608F)
0x60FF (CSV, 0x6060 = 9)  hold / ramp: the velocity target is integrated into the position
                          target once per cycle (``x += v·T_cycle``), mode 2; the drive's
                          quick-stop and fault-reaction ramps (0x6085) run this way
CST (0x6060 = 10)         not supported: :class:`~drivers.errors.FirmwareError`
OFF (not enabled)         controller mode 0: valve closed, the counterbalance valve holds the ram
0x6077 "torque"           cylinder force ``pA·A_A − pB·A_B`` in N, + down; 0x6076 is then the
                          rated *force* (its mN m are mN), 0x6072 ‰ of it the force limit
0x6064 / 0x606C           the 5 µm encoder count / the cylinder velocity in counts/s
0x2000 gains              validated, not used: the hydraulic loop gains are the FMU parameters
                          ``hy<i>_Kv``, ``hy<i>_Ki``, ... (scenario ``[plant]``)
========================  =====================================================================

The channel is a linear axis (:attr:`drivers.firmware_api.FirmwareChannel.linear_axis`): its
actual values are the encoder position ``x_scale_m`` and the cylinder velocity
``v_load_m_s`` in m and m/s, which the drive's unit scaling turns into increments with
0x2200.2 / 0x608F; there is no motor angle (``theta_m_rad`` and ``omega_m_rad_s`` are NaN).

The controller's position/velocity offsets (0x60B0/0x60B1/0x60B2) are ignored: the
controller computes its own velocity feed-forward from successive targets. The drive
trace rows are the end-of-cycle values held over the cycle's ticks (the FMU traces only
the valve command per tick, :attr:`HydraulicChannel.valve_trace`).

The channel plugs into :class:`cosim.plant.PlantStepper` through its channel-factory hook
(:func:`hydraulic_channel`); :func:`hydraulic_plant_stepper` builds the whole press-brake
plant.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from cosim.clock import BUS_CYCLE_NS, DRIVE_TICK_NS, TickClock
from cosim.firmware_channels import FMU_TRACE_SLOTS
from cosim.fmu import FmuSlave
from cosim.plant import PlantStepper, TorquePlantPorts
from drivers.errors import FirmwareError
from drivers.firmware import check_gains
from drivers.firmware_api import (
    TRACE_SIGNALS,
    Actuals,
    ExcitationPoint,
    FirmwareChannel,
    FirmwareGains,
    FirmwareMode,
)
from drivers.hydraulic_firmware import MODE_OFF, MODE_PRESS

_OFF, _CSP, _CSV, _CST = (int(m) for m in (FirmwareMode.OFF, FirmwareMode.CSP,
                                             FirmwareMode.CSV, FirmwareMode.CST))
#: Controller prefix -> the FMU's outputs of that side: encoder, position, velocity and the
#: cylinder force pA·A_A − pB·A_B (also valid before the first step, unlike hy<i>_force).
SIDE_OUTPUTS: dict[str, tuple[str, str, str, str]] = {
    "hy1_": ("y1_enc", "y1", "v1", "F_hyd1"),
    "hy2_": ("y2_enc", "y2", "v2", "F_hyd2"),
}


class HydraulicChannel(FirmwareChannel):
    """The drive's view of one ``hy<i>_`` controller in the press-brake FMU (fast path).

    Parameters
    ----------
    slave : cosim.fmu.FmuSlave
        The initialized press-brake FMU with ``<prefix>enable`` true.
    prefix : str
        ``"hy1_"`` or ``"hy2_"``.
    ticks_per_cycle : int
        Drive ticks per bus cycle (8).
    cycle_s : float
        Bus cycle, s (the CSV integration step).

    Attributes
    ----------
    force_limit_N : float
        Cylinder force limit of the press mode, N (``torque_limit_Nm`` of the gains).
    mode : FirmwareMode
        Mode of the last command.
    position_target_m : float
        Position target written at the next :meth:`write_inputs`, m.
    valve_trace : numpy.ndarray
        Valve command of each tick of the last cycle (−1..1).

    Raises
    ------
    drivers.errors.FirmwareError
        If the prefix is unknown or the FMU lacks the controller's variables.
    """

    #: The cylinder has no motor: its actual values are in m (see the module docstring).
    linear_axis = True

    def __init__(
        self, slave: FmuSlave, prefix: str, *, ticks_per_cycle: int, cycle_s: float
    ) -> None:
        if prefix not in SIDE_OUTPUTS:
            raise FirmwareError(f"prefix = {prefix!r}: not one of {sorted(SIDE_OUTPUTS)}")
        if not 1 <= ticks_per_cycle <= FMU_TRACE_SLOTS:
            raise FirmwareError(
                f"ticks_per_cycle = {ticks_per_cycle} outside 1..{FMU_TRACE_SLOTS}"
            )
        if not (math.isfinite(cycle_s) and cycle_s > 0.0):
            raise FirmwareError(f"cycle_s = {cycle_s!r} must be finite and > 0")
        missing = [n for n in (prefix + "mode", prefix + "position_target", prefix + "limit_active")
                   if not slave.has_variable(n)]  # fmt: skip
        if missing:
            raise FirmwareError(f"{slave.path.name} has no {', '.join(missing)}")
        self.slave = slave
        self.prefix = prefix
        self.ticks_per_cycle = ticks_per_cycle
        self.cycle_s = float(cycle_s)
        enc, pos, vel, force = SIDE_OUTPUTS[prefix]
        self._in = slave.real_port([prefix + "position_target", prefix + "force_limit"])
        self._mode_port = slave.integer_port([prefix + "mode"])
        trace_names = [f"{prefix}tr_valve_{k}" for k in range(1, ticks_per_cycle + 1)]
        self._out = slave.real_port([enc, pos, vel, force, *trace_names])
        self._flag = slave.boolean_port([prefix + "limit_active"])
        self._actual = Actuals(theta_m_rad=math.nan, omega_m_rad_s=math.nan)
        self._trace = np.zeros((len(TRACE_SIGNALS), ticks_per_cycle))
        self._trace[1, :] = math.nan  # no motor velocity
        # The valve commands as the FMU's outputs hold them: read by each cycle's get.
        self.valve_trace = self._out.values[4:]
        self._out_buf = self._out.buffer  # ctypes indexing yields Python floats
        self._flag_buf = self._flag.buffer
        self._in_buf = self._in.buffer
        self._mode_buf = self._mode_port.buffer
        self._mode_written: int | None = None  # the controller mode the FMU holds
        self.force_limit_N = 1e9
        self.mode = FirmwareMode.OFF
        self.position_target_m = 0.0
        self.read_outputs()

    # ------------------------------------------------------------------ FirmwareChannel

    def set_gains(self, gains: FirmwareGains) -> None:
        """Validate the drive gains and take the force limit from them.

        ``torque_limit_Nm`` (0x6072 × 0x6076) is the cylinder force limit in N of the
        controller's press mode. The velocity-loop gains are not used, nor is the
        increment scaling (the drive converts the linear actual values itself).

        Raises
        ------
        drivers.errors.FirmwareError
            If a gain is invalid (:func:`drivers.firmware.check_gains`).
        """
        check_gains(gains)
        self.force_limit_N = gains.torque_limit_Nm

    def set_command(
        self,
        mode: FirmwareMode,
        position_target: float = 0.0,
        velocity_target: float = 0.0,
        torque_target_Nm: float = 0.0,
        velocity_offset: float = 0.0,
        torque_offset_Nm: float = 0.0,
    ) -> None:
        """Latch the command of the next cycle (position m, velocity m/s; see the module
        docstring for the mapping).

        Raises
        ------
        drivers.errors.FirmwareError
            For CST or an unknown mode, or a non-finite target (named).
        """
        if not (math.isfinite(position_target) and math.isfinite(velocity_target)):
            for name, value in (("position_target", position_target),
                                ("velocity_target", velocity_target)):  # fmt: skip
                if not math.isfinite(value):
                    raise FirmwareError(f"{self.prefix}{name} = {value!r} must be finite")
        if mode == _CSP:
            self.position_target_m = float(position_target)
        elif mode == _CSV:
            if self.mode != _CSP and self.mode != _CSV:
                # entering the hold/ramp from OFF: start from where the ram is
                self.position_target_m = self._actual.x_scale_m
            self.position_target_m += float(velocity_target) * self.cycle_s
        elif mode == _OFF:
            pass
        elif mode == _CST:
            raise FirmwareError(
                f"{self.prefix}: mode CST (0x6060 = 10) is not supported by a hydraulic axis"
            )
        else:
            raise FirmwareError(f"{self.prefix}: mode = {mode!r} is not a FirmwareMode")
        if mode is not self.mode:
            self.mode = FirmwareMode(mode)

    def set_excitation(self, point: ExcitationPoint, samples: np.ndarray) -> None:
        """Only :data:`ExcitationPoint.NONE`: the hydraulic controller has no injection point.

        Raises
        ------
        drivers.errors.FirmwareError
            For any other point.
        """
        if int(point) != int(ExcitationPoint.NONE):
            raise FirmwareError(
                f"{self.prefix}: excitation point {point!r} not available on a hydraulic axis"
            )

    @property
    def actual(self) -> Actuals:
        """Values at the end of the last cycle: position m, velocity m/s, force N."""
        return self._actual

    @property
    def trace(self) -> np.ndarray:
        """``(len(TRACE_SIGNALS), ticks_per_cycle)``: end-of-cycle force (N), NaN (no motor
        velocity), v (m/s), 0 (filled from the last cycle's actual values when read)."""
        tr = self._trace
        tr[0, :] = self._actual.torque_Nm
        tr[2, :] = self._actual.v_load_m_s
        return tr

    # ------------------------------------------------------------------ FastChannel

    def write_inputs(self) -> None:
        """Write mode (when it changed), target and force limit before the plant's
        ``doStep``."""
        controller_mode = MODE_OFF if self.mode == _OFF else MODE_PRESS
        if controller_mode != self._mode_written:  # an FMU input keeps its value
            self._mode_buf[0] = controller_mode
            self.slave.set_port(self._mode_port)
            self._mode_written = controller_mode
        buf = self._in_buf
        buf[0] = self.position_target_m
        buf[1] = self.force_limit_N
        self.slave.set_port(self._in)

    def read_outputs(self) -> None:
        """Read the sensors, force, limit flag and valve trace after the ``doStep``."""
        self.slave.get_port(self._out)
        self.slave.get_port(self._flag)
        o = self._out_buf
        a = self._actual
        a.x_load_m = o[1]
        a.v_load_m_s = o[2]
        a.a_load_m_s2 = 0.0
        a.x_scale_m = o[0]
        a.torque_Nm = o[3]
        a.torque_limited = self._flag_buf[0] != 0


def hydraulic_channel(
    slave: FmuSlave, prefix: str, ports: TorquePlantPorts, clock: TickClock
) -> HydraulicChannel:
    """A :class:`cosim.plant.ChannelFactory` for the press brake's axis controllers.

    The controller's outputs are fixed by the FMU (:data:`SIDE_OUTPUTS`); ``ports`` is not
    read.

    Raises
    ------
    drivers.errors.FirmwareError
        If ``prefix`` is not a controller of the FMU.
    """
    return HydraulicChannel(
        slave, prefix, ticks_per_cycle=clock.ticks_per_cycle, cycle_s=clock.cycle_ns * 1e-9
    )


def hydraulic_ports(prefix: str) -> TorquePlantPorts:
    """The FMU's names for the cylinder of controller ``prefix`` (position, velocity,
    encoder, force), in the shape :class:`cosim.plant.PlantStepper` takes for a drive.

    A cylinder has no motor angle: ``theta_m`` and ``omega_m`` name the encoder and the
    velocity output; ``torque_in`` names the open-loop valve input ``u<i>``.

    Raises
    ------
    drivers.errors.FirmwareError
        If ``prefix`` is not one of :data:`SIDE_OUTPUTS`.
    """
    if prefix not in SIDE_OUTPUTS:
        raise FirmwareError(f"prefix = {prefix!r}: not one of {sorted(SIDE_OUTPUTS)}")
    enc, pos, vel, force = SIDE_OUTPUTS[prefix]
    side = prefix.removeprefix("hy").removesuffix("_")
    return TorquePlantPorts(theta_m=enc, omega_m=vel, x_load=pos, v_load=vel, a_load=None,
                            x_scale=enc, torque_in=f"u{side}", torque_output=force)  # fmt: skip


def hydraulic_plant_stepper(
    fmu: FmuSlave | str | Path,
    *,
    prefixes: Sequence[str],
    parameters: Mapping[str, float | int | bool] | None = None,
    disturbances: Sequence[str] | None = None,
    cycle_ns: int = BUS_CYCLE_NS,
    tick_ns: int = DRIVE_TICK_NS,
) -> PlantStepper:
    """The press-brake FMU with its hydraulic axis controllers as the drives' firmware.

    A plain :class:`cosim.plant.PlantStepper` on the fast path whose channels are
    :class:`HydraulicChannel` (``channel_factory=hydraulic_channel``); the stepper sets
    ``<prefix>enable`` true for each controller.

    Parameters
    ----------
    fmu : cosim.fmu.FmuSlave or path
        The press-brake FMU, not yet initialized.
    prefixes : sequence of str
        Controllers to enable, e.g. ``["hy1_", "hy2_"]``.
    parameters : mapping, optional
        Further FMU parameters.
    disturbances : sequence of str, optional
        Real inputs set per cycle (e.g. ``F_ext1``).
    cycle_ns, tick_ns : int
        Bus cycle and drive tick, ns.

    Returns
    -------
    cosim.plant.PlantStepper
        The stepper; ``stepper.channel("hy1_")`` is the first axis' :class:`HydraulicChannel`.

    Raises
    ------
    cosim.errors.FmuCallError
        If the FMU refuses a parameter (e.g. a negative bulk modulus).
    drivers.errors.FirmwareError
        If a controller prefix is unknown.
    """
    bad = [p for p in prefixes if p not in SIDE_OUTPUTS]
    if bad:
        raise FirmwareError(f"unknown hydraulic controller prefixes {bad}")
    return PlantStepper(
        fmu, drives={p: hydraulic_ports(p) for p in prefixes}, parameters=parameters,
        disturbances=disturbances, cycle_ns=cycle_ns, tick_ns=tick_ns,
        channel_factory=hydraulic_channel,
    )  # fmt: skip


__all__ = [
    "SIDE_OUTPUTS",
    "HydraulicChannel",
    "hydraulic_channel",
    "hydraulic_plant_stepper",
    "hydraulic_ports",
]
