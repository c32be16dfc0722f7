"""The drives of a scenario as our CNC configures them: node IDs, scaling, mapping, heartbeats.

One place builds the :class:`~cosim.cnc.drive_config.DriveConfig` of each drive from the
scenario's ``[drive]`` and ``[cnc]`` sections, for every user of it: the in-process
commissioning session, ``cosim cnc`` against drives in another process or real drives, and
the DBC writer. The feed constant (load travel per motor revolution) is the scenario's
``drive.feed_constant_m``, or else the plant's, read from the plant FMU's parameters and the
scenario's ``[plant]`` overrides without instantiating it (a CNC has no plant).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.cnc.drive_config import DriveConfig
from cosim.errors import ScenarioError
from cosim.scenario import Scenario, parse_pdo_mappings
from drivers.cia402 import OperationMode
from drivers.firmware_api import FirmwareGains
from drivers.od import SERVO_DRIVE_EDS

if TYPE_CHECKING:
    import can

    from cosim.cnc.axis_node import CncAxisNode

#: Plant parameters that give the feed constant: name -> metres of load travel per unit.
_FEED_PARAMETERS: tuple[tuple[str, float], ...] = (
    ("h_p", 1.0),  # screw pitch
    ("r_pinion", 2.0 * math.pi),  # pinion radius
    ("encoder_resolution", 1.0),  # hydraulic axis: one count per "revolution" (0x608F = 1)
)


def drive_node_ids(scenario: Scenario) -> list[int]:
    """Node IDs of the scenario's drives: ``drive.node_id`` and the following ones, one per
    drive of the plant (:data:`cosim.machine.PLANT_DRIVES`).

    Raises
    ------
    ScenarioError
        If the plant is unknown or a node ID would pass 127 or hit ``cnc.node_id``.
    """
    from cosim.machine import PLANT_DRIVES

    layout = PLANT_DRIVES.get(scenario.machine.fmu)
    if layout is None:
        raise ScenarioError(f"machine.fmu = {scenario.machine.fmu!r} has no drive layout")
    ids = [scenario.drive.node_id + i for i in range(len(layout))]
    if ids[-1] > 127 or scenario.cnc.node_id in ids:
        raise ScenarioError(
            f"drive.node_id = {scenario.drive.node_id} gives node IDs {ids}: they must stay "
            f"within 1..127 and differ from cnc.node_id = {scenario.cnc.node_id}"
        )
    return ids


def feed_constant_of(scenario: Scenario) -> float:
    """Load travel per motor revolution, m: ``drive.feed_constant_m`` when set, else the
    plant FMU's ``h_p``, ``2π r_pinion`` or ``encoder_resolution`` (scenario value first,
    then the FMU's start value).

    Raises
    ------
    ScenarioError
        If none is found or the value is not a positive number.
    """
    if scenario.drive.feed_constant_m > 0:
        return scenario.drive.feed_constant_m
    import fmpy

    from fmus.build import ensure_fmu

    md = fmpy.read_model_description(str(ensure_fmu(scenario.machine.fmu)))
    starts = {v.name: v.start for v in md.modelVariables}
    for name, factor in _FEED_PARAMETERS:
        if name in starts:
            raw = scenario.plant.get(name, starts[name])
            try:
                value = float(raw) * factor
            except (TypeError, ValueError):
                value = math.nan
            if not (math.isfinite(value) and value > 0):
                raise ScenarioError(f"plant.{name} = {raw!r} gives a feed of {value!r} m/rev")
            return value
    raise ScenarioError(
        f"machine.fmu = {scenario.machine.fmu!r} has no feed parameter "
        f"({', '.join(n for n, _ in _FEED_PARAMETERS)}); set drive.feed_constant_m"
    )


def drive_config_of(
    scenario: Scenario,
    mode: OperationMode,
    *,
    feed_m_per_rev: float,
    node_id: int | None = None,
    acc_gain_s: float = 0.0,
) -> DriveConfig:
    """The bring-up configuration of one drive of ``scenario``.

    Parameters
    ----------
    scenario : Scenario
        The scenario (``[drive]``, ``[cnc]``, ``[timing]``).
    mode : OperationMode
        CSP, CSV or CST.
    feed_m_per_rev : float
        Load travel per motor revolution, m (:func:`feed_constant_of`, or the machine's).
    node_id : int, optional
        The drive's node ID (default ``drive.node_id``).
    acc_gain_s : float
        Acceleration-feedback gain written to 0x2000.5, s (active damping; 0 off).

    Raises
    ------
    ScenarioError
        On an invalid combination (the message names the field and value).
    """
    d = scenario.drive
    g = d.gains
    gains = FirmwareGains(
        Kp=g.Kp, Ki=g.Ki, Ka=g.Ka, Kt=g.Kt, torque_limit_Nm=g.torque_limit_Nm,
        acc_gain_s=acc_gain_s, current_tau_s=g.current_tau_s,
        feedback_scale=feed_m_per_rev / (2.0 * math.pi),
        encoder_counts=d.encoder_counts,
    )
    rpdo = parse_pdo_mappings(d.rpdo, "drive.rpdo") or None
    tpdo = parse_pdo_mappings(d.tpdo, "drive.tpdo") or None
    return DriveConfig(
        node_id=d.node_id if node_id is None else node_id,
        mode=mode,
        rpdo=rpdo,
        tpdo=tpdo,
        cycle_us=scenario.timing.bus_cycle_us,
        heartbeat_ms=d.heartbeat_ms,
        following_error_window_m=d.following_error_window_m,
        following_error_timeout_ms=d.following_error_timeout_ms,
        encoder_counts_per_rev=d.encoder_counts,
        feed_constant_m_per_rev=feed_m_per_rev,
        scale_resolution_m=d.scale_resolution_m,
        rated_torque_Nm=d.rated_torque_Nm,
        gains=gains,
        cnc_node_id=scenario.cnc.node_id,
        heartbeat_consumer_ms=d.heartbeat_consumer_ms,
        eds_path=Path(d.eds) if d.eds else SERVO_DRIVE_EDS,
        manufacturer_objects=d.manufacturer_objects,
    )


def cnc_node_for(scenario: Scenario, bus: can.BusABC, configs: list[DriveConfig]
                 ) -> CncAxisNode:
    """Our CNC node for ``configs`` on ``bus``, with the scenario's ``[cnc]`` heartbeats."""
    from cosim.cnc.axis_node import CncAxisNode
    from cosim.cnc.cyclic import CyclicAxis

    c = scenario.cnc
    return CncAxisNode(
        bus, [CyclicAxis(cfg) for cfg in configs], node_id=c.node_id,
        heartbeat_ms=c.heartbeat_ms, heartbeat_timeout_ms=c.drive_heartbeat_timeout_ms,
    )


def effective_scenario(scenario: Scenario) -> Scenario:
    """The scenario as the machine runs it: the rack-and-pinion's paper settings turned into
    drive gains and the preload controller's plant parameters, the press brake's hydraulic
    drive scaling (idempotent; other machines unchanged).

    Both sides must use it: the machine that serves the drives and the CNC that configures
    them (``cosim machine``, ``cosim cnc``, the pytest plugin, the commissioning runs).
    """
    if scenario.machine.fmu == "rackpinion":
        from cosim.commissioning.rackpinion import drive_scenario

        return drive_scenario(scenario)
    if scenario.machine.fmu == "pressbrake":
        from cosim.commissioning.pressbrake import drive_scenario as hydraulic_scenario

        return hydraulic_scenario(scenario)
    return scenario
