"""The virtual machine of one scenario: plant FMU plus virtual CiA 402 drive, as a CAN node.

This is the left box of the picture in docs/architecture.md: everything a real machine has
behind its fieldbus connector. The CNC (:mod:`cosim.cnc`) only sees it through CAN frames.
"""

from __future__ import annotations

import uuid
from dataclasses import replace
from pathlib import Path
from types import TracebackType
from typing import Self

import can

from cosim.clock import TickClock
from cosim.errors import FmuCallError, ScenarioError
from cosim.fmu import FmuSlave
from cosim.hydraulic_plant import hydraulic_channel
from cosim.plant import PlantStepper, TorquePlantPorts
from cosim.plant_check import check_plant, feed_constant_m, plant_fmu_path, read_plant_fmu
from cosim.scenario import Scenario
from drivers.bus import BusSpec, open_bus
from drivers.errors import BusConfigError
from drivers.fault_bus import FaultInjector
from drivers.unit_scaling import DriveTwin, DriveUnits, shipped_gains
from drivers.virtual_drive import DriveSetupError, OwnObjectsError, VirtualServoDrive


def bus_spec_of(scenario: Scenario) -> BusSpec:
    """The scenario's bus; an unnamed ``virtual`` bus gets a channel of its own per run.

    Raises
    ------
    ScenarioError
        If ``bus.spec`` cannot be parsed (the message names it).
    """
    try:
        spec = BusSpec.parse(scenario.bus.spec, bitrate=scenario.bus.bitrate)
    except BusConfigError as err:
        raise ScenarioError(f"bus.spec = {scenario.bus.spec!r}: {err}") from err
    if spec.is_virtual and spec.channel is None:
        spec = replace(spec, channel=f"cosim-{scenario.machine.name}-{uuid.uuid4().hex[:8]}")
    return spec


def scenario_clock(scenario: Scenario) -> TickClock:
    """A :class:`TickClock` with the scenario's drive tick and bus cycle."""
    return TickClock(
        tick_ns=scenario.timing.drive_tick_us * 1000, cycle_ns=scenario.timing.bus_cycle_us * 1000
    )


def drive_ports(scenario: Scenario) -> dict[str, TorquePlantPorts]:
    """The FMU ports of each drive of the machine file, keyed by the drive's channel key (its
    firmware prefix, or the axis name and node ID on the Python path).

    The plant stepper reads the sensor outputs by these names; a role the file leaves empty
    (``a_load``, ``x_scale``) is absent, and the torque input is used on the Python path only.
    """
    out: dict[str, TorquePlantPorts] = {}
    for ax in scenario.axes:
        p = ax.ports
        key = ax.firmware_prefix or f"{ax.name}@{ax.node_id}"
        out[key] = TorquePlantPorts(
            theta_m=p.theta_m, omega_m=p.omega_m, x_load=p.x_load, v_load=p.v_load,
            a_load=p.a_load or None, x_scale=p.x_scale or None, torque_in=p.torque_in,
            torque_output=p.torque_output,
        )
    return out


#: Manufacturer object of the master drive for the tension torque M_T, % of 0x6076
#: (drivers/eds/servo_drive.eds); the drive hands it to the torque equalisation in the plant.
OBJ_TENSION_TORQUE = 0x2300


class VirtualMachine:
    """Plant stepper and virtual drive of a scenario, on the scenario's bus.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario.
    spec : BusSpec, optional
        The bus (default :func:`bus_spec_of`); the CNC must open the same one.
    fmu_path : Path, optional
        The plant FMU (default: the machine file's, a shipped plant built on demand).

    Raises
    ------
    cosim.plant_check.PlantFmuError
        If the FMU is missing or no FMI 2.0 co-simulation FMU for this platform.
    cosim.plant_check.PlantShapeError
        If its variables do not fit the machine file (every problem listed at once).
    ScenarioError
        If the FMU refuses a ``[plant]`` parameter at initialization; if a drive's EDS
        (``axes[i].eds`` or ``drive.eds``) lacks our manufacturer objects while
        ``drive.manufacturer_objects`` is true, or does not take the machine file's scaling.

    Notes
    -----
    Each drive wears its axis's EDS (``axes[i].eds``, else ``drive.eds``, else the shipped
    one) and is the twin of the machine file's drive
    (:class:`drivers.unit_scaling.DriveTwin`): encoder increments ``axes[i].encoder_counts``
    (else ``drive.encoder_counts``), the axis's feed, ``drive.scale_resolution_m``,
    ``drive.rated_torque_Nm``, the shipped firmware gains overridden by ``[drive.gains]``,
    and ``drive.quick_stop_decel_m_s2`` for a drive without a usable 0x6085. A vendor EDS
    without our manufacturer objects (0x2000 gains, 0x2200 scaling, 0x2100 measuring
    function, ...) needs ``drive.manufacturer_objects = false``: a CNC would otherwise write
    our objects into the vendor's indices. An EDS that has our objects exactly (a DCF of
    ours) is our drive either way.

    Attributes
    ----------
    plant : PlantStepper
        The plant FMU with the drive firmware (fast or Python path).
    drives : list of VirtualServoDrive
        The drive nodes, in the order of the machine file's ``[[axes]]``.
    drive : VirtualServoDrive
        The first drive (the master of a master–slave axis).
    buses : list of can.BusABC
        The drives' bus handles.
    faults : FaultInjector or None
        The seeded fault injector of ``[bus.faults]`` around the drives' sends (None when the
        scenario configures no fault rule).
    """

    def __init__(
        self, scenario: Scenario, spec: BusSpec | None = None, fmu_path: Path | None = None
    ) -> None:
        self.scenario = scenario
        self.spec = spec or bus_spec_of(scenario)
        self.clock = scenario_clock(scenario)
        self.fmu_path = fmu_path or plant_fmu_path(scenario)
        md = read_plant_fmu(self.fmu_path)
        check_plant(md, scenario, drive_kind=scenario.machine.drive_type)
        #: Load travel per motor revolution of each drive, m (the machine file's feed).
        self.feeds_m = [feed_constant_m(md, scenario, i) for i in range(len(scenario.axes))]
        slave = FmuSlave(self.fmu_path)
        layout = drive_ports(scenario)
        params = dict(scenario.plant)
        try:
            self.plant = PlantStepper(
                slave,
                python_path=scenario.machine.firmware_path == "python",
                drives=layout,
                parameters=params,
                disturbances=scenario.machine.disturbances,
                cycle_ns=self.clock.cycle_ns,
                tick_ns=self.clock.tick_ns,
                # a hydraulic axis controller in the FMU is the firmware of its drive
                channel_factory=(hydraulic_channel if scenario.machine.drive_type == "hydraulic"
                                 else None),
            )
        except FmuCallError as err:
            # The FMU checks its parameters at initialization and names the bad one.
            raise ScenarioError(f"the plant FMU refused the [plant] parameters: {err}") from err
        self.buses: list[can.BusABC] = []
        self.drives: list[VirtualServoDrive] = []
        faults = scenario.bus.faults
        #: Fault injection of ``[bus.faults]`` (None without rules); the CNC wraps its bus too.
        self.faults: FaultInjector | None = (
            FaultInjector([r.to_rule() for r in faults.rules], seed=faults.seed)
            if faults.rules else None
        )
        d, g = scenario.drive, scenario.drive.gains
        gains = replace(shipped_gains(), Kp=g.Kp, Ki=g.Ki, Ka=g.Ka, Kt=g.Kt,
                        torque_limit_Nm=g.torque_limit_Nm, current_tau_s=g.current_tau_s,
                        Kv_pos=g.Kv_pos)
        try:
            for i, (key, ax) in enumerate(zip(layout, scenario.axes, strict=True)):
                eds = ax.eds or d.eds
                eds_key = f"axes[{i}].eds" if ax.eds else "drive.eds"
                twin = DriveTwin(
                    DriveUnits(counts_per_rev=ax.encoder_counts or d.encoder_counts,
                               feed_m_per_rev=self.feeds_m[i],
                               scale_resolution_m=d.scale_resolution_m,
                               rated_torque_Nm=d.rated_torque_Nm),
                    gains=gains, quick_stop_decel_m_s2=d.quick_stop_decel_m_s2,
                    position_feedforward=d.position_feedforward,
                )
                bus = open_bus(self.spec, preserve_timestamps=True)
                if self.faults is not None:
                    bus = self.faults.wrap(bus, f"drive {ax.node_id}")
                self.buses.append(bus)
                try:
                    drive = VirtualServoDrive(
                        bus,
                        ax.node_id,
                        self.plant.channel(key),
                        eds_path=Path(eds) if eds else None,
                        twin=twin,
                        require_own_objects=d.manufacturer_objects,
                        cycle_ns=self.clock.cycle_ns,
                        tick_ns=self.clock.tick_ns,
                    )
                except OwnObjectsError as err:
                    raise ScenarioError(
                        f"{eds_key} = {eds!r} (axis {ax.name!r}, node {ax.node_id}): with "
                        "drive.manufacturer_objects = true the CNC writes our manufacturer "
                        f"objects, but {err}; for a vendor's EDS set "
                        "drive.manufacturer_objects = false"
                    ) from err
                except DriveSetupError as err:
                    raise ScenarioError(
                        f"{eds_key} = {eds or 'the shipped EDS'!r} (axis {ax.name!r}, node "
                        f"{ax.node_id}): the virtual drive refuses the machine file's drive: "
                        f"{err}"
                    ) from err
                self.drives.append(drive)
        except BaseException:
            self.close()
            raise
        self.drive = self.drives[0]
        if self.plant.slave.has_variable("pl_M_T") and self.drive.own_objects:
            self._connect_tension_torque()

    def _connect_tension_torque(self) -> None:
        """M_T set by SDO on the master drive (0x2300.1, % of its rated torque 0x6076) goes
        to the torque-equalisation controller's input pl_M_T (N m) at the next cycle."""
        drive, plant = self.drive, self.plant

        def changed(entry: object, value: object) -> None:
            rated_Nm = float(drive.od.get(0x6076)) * 1e-3  # 0x6076 is in mN m
            plant.set_input("pl_M_T", float(value) / 100.0 * rated_Nm)  # type: ignore[arg-type]

        drive.od.add_hooks(OBJ_TENSION_TORQUE, changed=changed)

    def close(self) -> None:
        """Shut the buses and free the FMU (idempotent)."""
        while self.buses:
            self.buses.pop().shutdown()
        self.plant.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
