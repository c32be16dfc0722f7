"""Step one plant FMU bus cycle by bus cycle, with its drives' firmware on either path.

:class:`PlantStepper` owns the :class:`cosim.fmu.FmuSlave` of one plant (docs/architecture.md
"Plants shared by several drives": the plant is stepped by the master, not owned by a drive) and
hands each drive a :class:`drivers.firmware_api.FirmwareChannel`:

* **fast path** (default): the firmware runs in C inside the FMU (``<prefix>enable`` set
  true). A cycle is the channels writing their ``<prefix>*`` inputs, one
  ``doStep(cycle)``, and the channels reading outputs and per-tick traces: one crossing
  into C per bus cycle (docs/architecture.md "Speed"). The channels are
  :class:`cosim.firmware_channels.FmuFirmwareChannel` unless a ``channel_factory`` builds
  others (the hook below).
* **Python path** (``python_path=True``): any torque-in plant FMU. Per drive tick each
  :class:`drivers.firmware.PythonFirmware` computes its torque from the latest outputs,
  the stepper writes the torque inputs, ``doStep(tick)``, reads the sensor outputs and
  fills the trace slot. :class:`TorquePlantPorts` maps the FMU's own variable names.

Per cycle, in lockstep (docs/architecture.md "One bus cycle"): drives read ``channel.actual``, call
``set_command``/``set_excitation``; the master sets disturbances (:meth:`set_input`) and
calls :meth:`step_cycle`; drives read ``actual`` and ``trace``.

The hot path does no name lookups and allocates no arrays: ports and index tables are
resolved at construction.

**Hook for other in-FMU firmware**: ``PlantStepper(..., channel_factory=f)`` builds each
drive's fast-path channel with ``f(slave, prefix, ports, clock)``. The channel is a
:class:`drivers.firmware_api.FirmwareChannel` for the drive and a :class:`FastChannel` for
the stepper (``write_inputs()`` before the cycle's ``doStep``, ``read_outputs()`` after).
The press brake's hydraulic axis controllers plug in this way
(:func:`cosim.hydraulic_plant.hydraulic_channel`); no subclass of the stepper is needed.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Protocol, Self, runtime_checkable

import numpy as np

from cosim.clock import BUS_CYCLE_NS, DRIVE_TICK_NS, TickClock
from cosim.errors import ScenarioError
from cosim.firmware_channels import FmuFirmwareChannel
from cosim.fmu import FmuSlave, RealPort
from drivers.actuals import Actuals
from drivers.errors import FirmwareError
from drivers.firmware import PlantSignalNames, PythonFirmwareChannel
from drivers.firmware_api import FirmwareChannel, FirmwareGains

_TRACE_NAME = re.compile(r"^tr_.*_\d+$")
#: Sensor slots per drive in the Python path's sensor port.
_SLOTS = 6  # theta_m, omega_m, x_load, v_load, a_load, x_scale


@dataclass(frozen=True)
class TorquePlantPorts(PlantSignalNames):
    """Variable names of a torque-in plant FMU for one drive (Python path).

    Attributes
    ----------
    torque_in : str
        Real input taking the motor torque, N m.
    theta_m, omega_m, x_load, v_load, a_load, x_scale : str
        Sensor outputs, as in :class:`drivers.firmware.PlantSignalNames` (``a_load`` and
        ``x_scale`` may be None). The defaults are the ballscrew FMU's names.
    torque_output : str
        Real output with the torque the firmware applied (fast path; also the name inside
        the per-tick trace ``tr_<torque_output>_k``), e.g. ``torque1`` for the first of two
        motors.
    """

    torque_in: str = "T_m"
    torque_output: str = "torque"


@runtime_checkable
class FastChannel(Protocol):
    """What the stepper needs of a fast-path channel (the firmware runs inside the FMU).

    Once per bus cycle, :meth:`PlantStepper.step_cycle` calls :meth:`write_inputs` of every
    channel, sets the disturbances, steps the FMU by the whole cycle, then calls
    :meth:`read_outputs` of every channel (in the order of ``drives``).
    """

    def write_inputs(self) -> None:
        """Write the command latched by the drive (and its excitation) to the FMU."""

    def read_outputs(self) -> None:
        """Read the actual values and traces of the cycle just stepped from the FMU."""


class ChannelFactory(Protocol):
    """Builds one drive's fast-path channel: the hook of :class:`PlantStepper`.

    Called once per drive, after the FMU is initialized, with the FMU, the drive's
    firmware prefix (a key of ``drives``), its :class:`TorquePlantPorts` and the stepper's
    clock (``clock.ticks_per_cycle``, ``clock.cycle_ns``). Returns an object that is both a
    :class:`drivers.firmware_api.FirmwareChannel` and a :class:`FastChannel`; it may raise
    :class:`drivers.errors.FirmwareError` (the stepper then closes the FMU).
    """

    def __call__(
        self, slave: FmuSlave, prefix: str, ports: TorquePlantPorts, clock: TickClock
    ) -> FirmwareChannel:
        """The channel of drive ``prefix``."""
        ...


def fmu_firmware_channel(
    slave: FmuSlave, prefix: str, ports: TorquePlantPorts, clock: TickClock
) -> FmuFirmwareChannel:
    """The default :class:`ChannelFactory`: the C drive firmware of ``fmus/common`` in the
    FMU, variables ``<prefix>*`` (:class:`cosim.firmware_channels.FmuFirmwareChannel`)."""
    return FmuFirmwareChannel(
        slave, prefix, ticks_per_cycle=clock.ticks_per_cycle, signals=ports,
        torque_output=ports.torque_output,
    )  # fmt: skip


class PlantStepper:
    """Owns one plant FMU and steps it one bus cycle at a time.

    Parameters
    ----------
    fmu : cosim.fmu.FmuSlave or path
        The plant, instantiated but not yet initialized (a path is opened here). The
        stepper sets its parameters, initializes it and closes it in :meth:`close`.
    python_path : bool
        False: firmware in C inside the FMU (fast path); True: firmware in Python per tick.
    drives : mapping of str to TorquePlantPorts, optional
        One entry per drive: key = the firmware variable prefix (``"fw_"``), value = the
        FMU's names for that drive (torque input used by the Python path only). Default
        ``{"fw_": TorquePlantPorts()}`` (the ballscrew).
    gains : mapping of str to FirmwareGains, optional
        Initial gains per drive prefix (default :class:`FirmwareGains()`).
    parameters : mapping, optional
        FMU parameters to set before initialization.
    disturbances : sequence of str, optional
        Real inputs the scenario sets each cycle (default ``F_load`` when the FMU has it).
    outputs : sequence of str, optional
        Real outputs read after each cycle for :meth:`output` (default: every Real output
        but the ``tr_*_k`` traces).
    cycle_ns, tick_ns : int
        Bus cycle and drive tick, ns; the FMU's ``tick`` parameter is set to ``tick_ns``.
    start_ns : int
        Simulation start time, ns (a whole number of ticks).
    channel_factory : ChannelFactory, optional
        Fast path only: builds each drive's channel (default :func:`fmu_firmware_channel`,
        the C drive firmware). See :class:`ChannelFactory` and :class:`FastChannel`.

    Raises
    ------
    cosim.errors.FmuCallError
        If the FMU refuses a parameter or initialization.
    cosim.errors.ScenarioError
        If the cycle is not a whole number of ticks or start_ns is not on a tick.
    drivers.errors.FirmwareError
        If a drive's variables are missing or its gains invalid, if ``channel_factory`` is
        given with ``python_path``, or if it returns no FirmwareChannel and FastChannel.
    KeyError
        If a named disturbance or output does not exist.
    """

    def __init__(
        self,
        fmu: FmuSlave | str | Path,
        *,
        python_path: bool = False,
        drives: Mapping[str, TorquePlantPorts] | None = None,
        gains: Mapping[str, FirmwareGains] | None = None,
        parameters: Mapping[str, float | int | bool] | None = None,
        disturbances: Sequence[str] | None = None,
        outputs: Sequence[str] | None = None,
        cycle_ns: int = BUS_CYCLE_NS,
        tick_ns: int = DRIVE_TICK_NS,
        start_ns: int = 0,
        channel_factory: ChannelFactory | None = None,
    ) -> None:
        if python_path and channel_factory is not None:
            raise FirmwareError("channel_factory builds fast-path channels: not with python_path")
        factory: ChannelFactory = channel_factory or fmu_firmware_channel
        self.clock = TickClock(tick_ns=tick_ns, cycle_ns=cycle_ns)
        if start_ns % tick_ns:
            raise ScenarioError(
                f"start_ns = {start_ns} is not a whole number of {tick_ns} ns ticks"
            )
        self.clock.ticks = start_ns // tick_ns
        self.python_path = python_path
        drives = dict(drives) if drives is not None else {"fw_": TorquePlantPorts()}
        gains = dict(gains or {})
        unknown = set(gains) - set(drives)
        if unknown:
            raise FirmwareError(f"gains given for unknown drive prefixes {sorted(unknown)}")
        self.slave = fmu if isinstance(fmu, FmuSlave) else FmuSlave(fmu)
        self._drive_ports = drives
        try:
            self._initialize(drives, parameters or {}, start_ns)
            self._setup_ports(drives, disturbances, outputs)
            self._channels: dict[str, FirmwareChannel] = {}
            self._py_channels: list[PythonFirmwareChannel] = []
            self._fast_channels: list[FastChannel] = []
            n = self.clock.ticks_per_cycle
            tick_s = tick_ns / 1e9
            for prefix, ports in drives.items():
                if python_path:
                    py = PythonFirmwareChannel(
                        gains.get(prefix),
                        ticks_per_cycle=n,
                        tick_s=tick_s,
                        has_acceleration=ports.a_load is not None,
                    )
                    self._py_channels.append(py)
                    self._channels[prefix] = py
                    continue
                channel = factory(self.slave, prefix, ports, self.clock)
                if not (isinstance(channel, FirmwareChannel) and isinstance(channel, FastChannel)):
                    raise FirmwareError(
                        f"channel_factory returned {type(channel).__name__} for {prefix!r}: "
                        "not a FirmwareChannel with write_inputs() and read_outputs()"
                    )
                if prefix in gains:
                    channel.set_gains(gains[prefix])
                self._fast_channels.append(channel)
                self._channels[prefix] = channel
            if python_path:
                self._latch_python_actuals()
        except BaseException:
            self.slave.close()
            raise

    # ------------------------------------------------------------------ set-up

    def _initialize(
        self,
        drives: Mapping[str, TorquePlantPorts],
        parameters: Mapping[str, float | int | bool],
        start_ns: int,
    ) -> None:
        slave = self.slave
        if slave.has_variable("tick"):
            slave.set("tick", self.clock.tick_ns / 1e9)
        for prefix in drives:
            enable = prefix + "enable"
            if slave.has_variable(enable):
                slave.set(enable, not self.python_path)
            elif not self.python_path:
                raise FirmwareError(
                    f"{slave.path.name} has no {enable}: it carries no firmware for the fast "
                    "path; use python_path=True"
                )
        slave.initialize(parameters, start_ns=start_ns)

    def _setup_ports(
        self,
        drives: Mapping[str, TorquePlantPorts],
        disturbances: Sequence[str] | None,
        outputs: Sequence[str] | None,
    ) -> None:
        slave = self.slave
        if disturbances is None:
            disturbances = [n for n in ("F_load",) if slave.has_variable(n)]
        self._dist_port: RealPort = slave.real_port(disturbances)
        self._dist_index = {name: i for i, name in enumerate(disturbances)}
        slave.get_port(self._dist_port)
        if outputs is None:
            outputs = [
                v.name
                for v in slave.model_description.modelVariables
                if v.causality == "output" and v.type == "Real" and not _TRACE_NAME.match(v.name)
            ]
        self._out_port: RealPort = slave.real_port(outputs)
        self._out_index = {name: i for i, name in enumerate(outputs)}
        self._out_stale = True
        if self.python_path:
            sensors: list[str] = []
            self._acc_scale: list[float] = []
            for ports in drives.values():
                sensors += [
                    ports.theta_m,
                    ports.omega_m,
                    ports.x_load,
                    ports.v_load,
                    ports.a_load or ports.theta_m,  # placeholder, scaled by 0 below
                    ports.x_scale or ports.x_load,
                ]
                self._acc_scale.append(1.0 if ports.a_load else 0.0)
            self._sensor_port = slave.real_port(sensors)
            self._torque_port = slave.real_port([p.torque_in for p in drives.values()])
            slave.get_port(self._sensor_port)

    def _latch_python_actuals(self) -> None:
        s = self._sensor_port.buffer
        tq = self._torque_port.buffer
        for i, ch in enumerate(self._py_channels):
            b = _SLOTS * i
            ch.end_cycle(s[b], s[b + 1], s[b + 2], s[b + 3], s[b + 4] * self._acc_scale[i],
                         s[b + 5], tq[i])  # fmt: skip

    # ------------------------------------------------------------------ access

    def channel(self, prefix: str = "fw_") -> FirmwareChannel:
        """The firmware channel of the drive with variable prefix ``prefix``.

        Raises
        ------
        KeyError
            If no drive has that prefix.
        """
        try:
            return self._channels[prefix]
        except KeyError:
            raise KeyError(f"no drive {prefix!r}; drives: {list(self._channels)}") from None

    @property
    def channels(self) -> dict[str, FirmwareChannel]:
        """All drives' channels by prefix."""
        return dict(self._channels)

    @property
    def time_ns(self) -> int:
        """Simulation time, ns."""
        return self.clock.time_ns

    @property
    def inputs(self) -> np.ndarray:
        """Disturbance input values, written to the FMU at the next :meth:`step_cycle`
        (index with :meth:`input_index`)."""
        return self._dist_port.values

    def input_index(self, name: str) -> int:
        """Index of disturbance ``name`` in :attr:`inputs`."""
        try:
            return self._dist_index[name]
        except KeyError:
            raise KeyError(
                f"{name!r} is not a disturbance input; have {list(self._dist_index)}"
            ) from None

    def set_input(self, name: str, value: float) -> None:
        """Set disturbance ``name`` (e.g. ``F_load`` in N) for the next cycle."""
        self._dist_port.values[self.input_index(name)] = value

    @property
    def outputs(self) -> np.ndarray:
        """Output values after the last cycle (index with :meth:`output_index`); read from
        the FMU on first access after a step, so cycles that never look cost nothing."""
        if self._out_stale:
            self.slave.get_port(self._out_port)
            self._out_stale = False
        return self._out_port.values

    def actual_source(self, name: str) -> tuple[Actuals, str] | None:
        """Where a drive's firmware channel holds FMU output ``name`` after every cycle: its
        :class:`~drivers.actuals.Actuals` and the attribute (``x_load_m``, ``v_load_m_s`` or
        ``omega_m_rad_s``), or None.

        Only the project's own channel (:class:`~cosim.firmware_channels.FmuFirmwareChannel`)
        is asked: it reads exactly these outputs of its drive's ports right after the step, so
        the value equals :attr:`outputs`'s without another FMU call.
        """
        for prefix, ports in self._drive_ports.items():
            channel = self._channels.get(prefix)
            if not isinstance(channel, FmuFirmwareChannel):
                continue
            for attribute, output in (("x_load_m", ports.x_load), ("v_load_m_s", ports.v_load),
                                      ("omega_m_rad_s", ports.omega_m)):
                if output == name:
                    return channel.actual, attribute
        return None

    def output_index(self, name: str) -> int:
        """Index of output ``name`` in :attr:`outputs`."""
        try:
            return self._out_index[name]
        except KeyError:
            raise KeyError(f"{name!r} is not a read output; have {list(self._out_index)}") from None

    def output(self, name: str) -> float:
        """Latest value of output ``name``."""
        return float(self.outputs[self.output_index(name)])

    # ------------------------------------------------------------------ stepping

    def step_cycle(self) -> None:
        """Advance the plant (and its drives' firmware) by one bus cycle.

        Raises
        ------
        cosim.errors.FmuCallError
            If the FMU fails the step (e.g. a NaN disturbance, the nut off the screw).
        """
        if self.python_path:
            self._step_python()
        else:
            self._step_fast()
        self.clock.ticks += self.clock.ticks_per_cycle

    def _step_fast(self) -> None:
        slave = self.slave
        for ch in self._fast_channels:
            ch.write_inputs()
        if len(self._dist_port):
            slave.set_port(self._dist_port)
        slave.do_step(self.clock.cycle_ns)
        for ch in self._fast_channels:
            ch.read_outputs()
        self._out_stale = True

    def _step_python(self) -> None:
        slave = self.slave
        n = self.clock.ticks_per_cycle
        tick_ns = self.clock.tick_ns
        chans = self._py_channels
        acc = self._acc_scale
        sensor_port = self._sensor_port
        torque_port = self._torque_port
        s = sensor_port.buffer
        tq = torque_port.buffer
        traces = [ch.trace_buffer for ch in chans]
        if len(self._dist_port):
            slave.set_port(self._dist_port)
        for ch in chans:
            ch.begin_cycle()
        for k in range(n):
            for i, ch in enumerate(chans):
                b = _SLOTS * i
                tq[i] = ch.tick(k, s[b], s[b + 4] * acc[i])
            slave.set_port(torque_port)
            slave.do_step(tick_ns)
            slave.get_port(sensor_port)
            for i, tr in enumerate(traces):
                b = _SLOTS * i
                tr[0, k] = tq[i]
                tr[1, k] = s[b + 1]
                tr[2, k] = s[b + 3]
                tr[3, k] = s[b + 4] * acc[i]
        self._latch_python_actuals()
        self._out_stale = True

    # ------------------------------------------------------------------ lifecycle

    def close(self) -> None:
        """Terminate and free the FMU (idempotent)."""
        self.slave.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


__all__ = [
    "ChannelFactory",
    "FastChannel",
    "PlantStepper",
    "TorquePlantPorts",
    "fmu_firmware_channel",
]
