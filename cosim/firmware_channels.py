"""The fast path's firmware channel: the drive firmware in C inside the plant FMU.

:class:`FmuFirmwareChannel` is the :class:`drivers.firmware_api.FirmwareChannel` of a drive
whose firmware (``fmus/common/drive_firmware.c``) is compiled into the plant FMU and
enabled (``<prefix>enable`` true). It writes the ``<prefix>*`` command inputs and tunable
gain parameters of the :class:`cosim.fmu.FmuSlave`, and after the master's ``doStep`` of one
bus cycle reads the sensor outputs and the per-tick ``tr_*`` traces: one crossing into C per
bus cycle. It is a :class:`cosim.plant.FastChannel`, stepped by
:class:`cosim.plant.PlantStepper`.

The checks are the drive's (:func:`drivers.firmware.check_gains`,
:func:`~drivers.firmware.check_command`, :func:`~drivers.firmware.check_excitation`), so
the fast path refuses exactly what the Python path (:mod:`drivers.firmware`) refuses.
"""

from __future__ import annotations

import numpy as np

from cosim.fmu import FmuSlave
from drivers.errors import FirmwareError
from drivers.firmware import (
    ExcitationLatch,
    PlantSignalNames,
    check_excitation,
    check_gains,
)
from drivers.firmware_api import (
    TRACE_SIGNALS,
    Actuals,
    ExcitationPoint,
    FirmwareChannel,
    FirmwareGains,
    FirmwareMode,
)
from drivers.firmware_command import check_command

#: Trace slots the C firmware provides per doStep (fw_exc_1..16, tr_*_1..16); also the
#: most drive ticks per bus cycle a fast-path channel takes.
FMU_TRACE_SLOTS = 16

#: FirmwareGains field -> FMU variable suffix (after the prefix, e.g. fw_).
GAIN_VARIABLES: dict[str, str] = {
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


class FmuFirmwareChannel(FirmwareChannel):
    """Fast path: the firmware runs in C inside the plant FMU.

    Parameters
    ----------
    slave : cosim.fmu.FmuSlave
        An initialized FMU with ``<prefix>enable`` = true.
    prefix : str
        Name prefix of this drive's firmware variables (``fw_``; ``fw1_``/``fw2_`` for two
        motors).
    ticks_per_cycle : int
        Drive ticks per bus cycle (at most 16, the FMU's trace slots).
    signals : PlantSignalNames
        Output names of this drive's sensors.
    torque_output : str
        Output holding the torque applied during the last tick.
    trace_prefix : str
        Prefix of the per-tick trace outputs: ``<trace_prefix><signal>_<k>`` for the torque,
        motor velocity, load velocity and load acceleration signals.

    Raises
    ------
    drivers.errors.FirmwareError
        If ``ticks_per_cycle`` is out of range, the load acceleration output is missing,
        ``<prefix>enable`` is false, or the FMU lacks a fast-path variable.

    Notes
    -----
    A :class:`cosim.plant.FastChannel`: the plant stepper calls :meth:`write_inputs` before
    and :meth:`read_outputs` after its ``doStep`` of one bus cycle.
    """

    def __init__(
        self,
        slave: FmuSlave,
        prefix: str = "fw_",
        *,
        ticks_per_cycle: int = 8,
        signals: PlantSignalNames | None = None,
        torque_output: str = "torque",
        trace_prefix: str = "tr_",
    ) -> None:
        if not 0 < ticks_per_cycle <= FMU_TRACE_SLOTS:
            raise FirmwareError(
                f"ticks_per_cycle = {ticks_per_cycle} must be in 1..{FMU_TRACE_SLOTS} for the "
                "FMU's trace and excitation slots"
            )
        signals = PlantSignalNames() if signals is None else signals
        if signals.a_load is None:
            raise FirmwareError("the fast path needs the load acceleration output (a_load)")
        self.ticks_per_cycle = ticks_per_cycle
        self.prefix = prefix
        self._slave = slave
        n = ticks_per_cycle
        try:
            if not slave.get(prefix + "enable"):
                raise FirmwareError(
                    f"{prefix}enable is false in {slave.path.name}: set it before "
                    "initialization to use the fast path"
                )
            self._gain_port = slave.real_port([prefix + v for v in GAIN_VARIABLES.values()])
            self._counts_port = slave.integer_port([prefix + "encoder_counts"])
            self._cmd_port = slave.real_port(
                [prefix + s for s in ("position_target", "velocity_target", "torque_target",
                                      "velocity_offset", "torque_offset")]
                + [f"{prefix}exc_{k + 1}" for k in range(n)]
            )  # fmt: skip
            self._cmd_int_port = slave.integer_port([prefix + "mode", prefix + "exc_point"])
            names = [signals.theta_m, signals.omega_m, signals.x_load, signals.v_load,
                     signals.a_load, signals.x_scale or signals.x_load, torque_output]  # fmt: skip
            trace_signals = (torque_output, signals.omega_m, signals.v_load, signals.a_load)
            for sig in trace_signals:  # rows in TRACE_SIGNALS order
                names += [f"{trace_prefix}{sig}_{k + 1}" for k in range(n)]
            self._out_port = slave.real_port(names)
            self._limited_port = slave.boolean_port([prefix + "torque_limited"])
        except KeyError as err:
            raise FirmwareError(f"{slave.path.name} lacks a fast-path variable: {err}") from err
        self._exc = ExcitationLatch(n)
        self._actual = Actuals()
        self._trace = self._out_port.values[7:].reshape(len(TRACE_SIGNALS), n)
        self._gains = FirmwareGains()
        self._cmd = self._cmd_port.values
        self._cmd_buf = self._cmd_port.buffer
        self._cmd_int_buf = self._cmd_int_port.buffer
        self._out_buf = self._out_port.buffer
        self._limited_buf = self._limited_port.buffer
        self._slave.get_port(self._cmd_port)
        self._slave.get_port(self._cmd_int_port)
        self._mode = self._cmd_int_buf[0]
        self._int_dirty = False
        self._read_gains()
        self.read_outputs()

    def _read_gains(self) -> None:
        self._slave.get_port(self._gain_port)
        self._slave.get_port(self._counts_port)
        values = dict(zip(GAIN_VARIABLES, (float(x) for x in self._gain_port.values)))
        self._gains = FirmwareGains(**values, encoder_counts=int(self._counts_port.values[0]))

    @property
    def gains(self) -> FirmwareGains:
        """The gains in force (as last written)."""
        return self._gains

    def set_gains(self, gains: FirmwareGains) -> None:
        """Write the gains to the FMU's tunable parameters (effective next tick).

        Raises
        ------
        drivers.errors.FirmwareError
            If a gain is invalid (checked before anything is written).
        """
        check_gains(gains)
        vals = self._gain_port.values
        for i, name in enumerate(GAIN_VARIABLES):
            vals[i] = getattr(gains, name)
        self._counts_port.values[0] = gains.encoder_counts
        self._slave.set_port(self._gain_port)
        self._slave.set_port(self._counts_port)
        self._gains = gains

    def set_command(
        self,
        mode: FirmwareMode,
        position_target: float = 0.0,
        velocity_target: float = 0.0,
        torque_target_Nm: float = 0.0,
        velocity_offset: float = 0.0,
        torque_offset_Nm: float = 0.0,
    ) -> None:
        """Latch the targets for the next cycle (written by :meth:`write_inputs`).

        Raises
        ------
        drivers.errors.FirmwareError
            If the mode is unknown or a target is not finite.
        """
        mode_value = check_command(mode, position_target, velocity_target, torque_target_Nm,
                                   velocity_offset, torque_offset_Nm)  # fmt: skip
        cmd = self._cmd_buf
        cmd[0] = position_target
        cmd[1] = velocity_target
        cmd[2] = torque_target_Nm
        cmd[3] = velocity_offset
        cmd[4] = torque_offset_Nm
        if mode_value != self._mode:
            self._mode = mode_value
            self._cmd_int_buf[0] = mode_value
            self._int_dirty = True

    def set_excitation(self, point: ExcitationPoint, samples: np.ndarray) -> None:
        """Add ``samples`` (one per drive tick) at ``point`` during the next cycle only.

        Raises
        ------
        drivers.errors.FirmwareError
            If the point is unknown or the samples have the wrong length or are not finite.
        """
        p, arr = check_excitation(point, samples, self.ticks_per_cycle)
        self._exc.arm(p, arr)

    def write_inputs(self) -> None:
        """Write the latched command (and this cycle's excitation) to the FMU."""
        exc = self._exc
        if exc.armed:
            self._cmd[5:] = exc.samples
            if self._cmd_int_buf[1] != exc.point:
                self._cmd_int_buf[1] = exc.point
                self._int_dirty = True
            exc.armed = False
            exc.active = True
        elif exc.active:
            self._cmd[5:] = 0.0
            self._cmd_int_buf[1] = 0
            self._int_dirty = True
            exc.active = False
        self._slave.set_port(self._cmd_port)
        if self._int_dirty:  # mode and excitation point change rarely
            self._slave.set_port(self._cmd_int_port)
            self._int_dirty = False

    def read_outputs(self) -> None:
        """Read the actual values and traces of the cycle just stepped."""
        self._slave.get_port(self._out_port)
        self._slave.get_port(self._limited_port)
        out = self._out_buf  # ctypes indexing yields Python floats, cheaper than NumPy's
        a = self._actual
        a.theta_m_rad = out[0]
        a.omega_m_rad_s = out[1]
        a.x_load_m = out[2]
        a.v_load_m_s = out[3]
        a.a_load_m_s2 = out[4]
        a.x_scale_m = out[5]
        a.torque_Nm = out[6]
        a.torque_limited = self._limited_buf[0] != 0

    @property
    def actual(self) -> Actuals:
        """Values at the end of the last cycle (one object, updated in place)."""
        return self._actual

    @property
    def trace(self) -> np.ndarray:
        """Per-tick samples of the last cycle, ``(len(TRACE_SIGNALS), ticks_per_cycle)``
        (a view into the FMU read buffer, overwritten each cycle)."""
        return self._trace


__all__ = ["FMU_TRACE_SLOTS", "GAIN_VARIABLES", "FmuFirmwareChannel"]
