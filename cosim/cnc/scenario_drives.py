"""The drives of a scenario as our CNC configures them: node IDs, scaling, mapping, heartbeats.

One place builds the :class:`~cosim.cnc.drive_config.DriveConfig` of each drive from the
machine file's ``[[axes]]`` (node ID, EDS, encoder, feed) and its common ``[drive]`` and
``[cnc]`` sections, for every user of it: the in-process commissioning session, ``cosim cnc``
against drives in another process or real drives, and the DBC writer. The feed constant
(load travel per motor revolution) is ``axes[i].feed_constant_m``, or else the plant
parameter ``axes[i].feed_parameter``, read from the plant FMU's model description and the
``[plant]`` overrides without instantiating it (a CNC has no plant).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING

from cosim.cnc.bringup_plan import plan_bringup
from cosim.cnc.drive_config import DriveConfig
from cosim.plant_check import feed_constant_m, plant_fmu_path, read_plant_fmu
from cosim.scenario import Scenario, parse_pdo_mappings
from drivers.cia402 import OperationMode
from drivers.firmware_api import FirmwareGains
from drivers.od import SERVO_DRIVE_EDS

if TYPE_CHECKING:
    import can

    from cosim.cnc.axis_node import CncAxisNode


def drive_node_ids(scenario: Scenario) -> list[int]:
    """Node IDs of the machine's drives, in the order of its ``[[axes]]`` (master first)."""
    return [ax.node_id for ax in scenario.axes]


def feed_constants_of(scenario: Scenario) -> list[float]:
    """Load travel per motor revolution of each drive, m, as the machine file gives it
    (``axes[i].feed_constant_m``, or its ``feed_parameter`` read from the plant FMU's model
    description and the ``[plant]`` overrides, without instantiating the FMU: a CNC has no
    plant).

    Raises
    ------
    ScenarioError
        If a feed cannot be found or is not a positive number (the message names the key).
    """
    if all(ax.feed_constant_m > 0 for ax in scenario.axes):
        return [ax.feed_constant_m for ax in scenario.axes]
    md = read_plant_fmu(plant_fmu_path(scenario))
    return [feed_constant_m(md, scenario, i) for i in range(len(scenario.axes))]


def eds_path_of(scenario: Scenario, index: int) -> Path:
    """The EDS of drive number ``index``: ``axes[index].eds``, else ``drive.eds``, else the
    shipped ``drivers/eds/servo_drive.eds``."""
    eds = scenario.axes[index].eds or scenario.drive.eds
    return Path(eds) if eds else SERVO_DRIVE_EDS


def drive_config_of(
    scenario: Scenario,
    mode: OperationMode,
    axis: int = 0,
    *,
    feed_m_per_rev: float,
    acc_gain_s: float = 0.0,
    check_plan: bool = True,
    modes: tuple[OperationMode, ...] = (),
) -> DriveConfig:
    """The bring-up configuration of drive number ``axis`` of ``scenario``, checked against
    the drive's EDS (:func:`cosim.cnc.bringup_plan.plan_bringup`) before any bus is opened.

    Parameters
    ----------
    scenario : Scenario
        The machine (``[[axes]]``, ``[drive]``, ``[cnc]``, ``[timing]``).
    mode : OperationMode
        CSP, CSV, CST or interpolated position.
    axis : int
        Index of the drive in ``[[axes]]`` (0: the first, the master of a master–slave axis).
    feed_m_per_rev : float
        Load travel per motor revolution, m (:func:`feed_constants_of`, or the machine's).
    acc_gain_s : float
        Acceleration-feedback gain written to 0x2000.5, s (active damping; 0 off).
    check_plan : bool
        Refuse a drive the CNC cannot bring up from its EDS (False: leave that to the
        caller, e.g. ``cosim drive-check``, which prints the whole plan).
    modes : tuple of OperationMode
        The other cyclic modes the run switches the drive to (each gets its own RPDO).

    Notes
    -----
    ``axes[axis].dcf`` (``cosim cnc --dcf``) brings the drive up from that device
    configuration file: its values are written instead of the planned ones
    (:attr:`DriveConfig.dcf`), after checking that its bit rate is the bus's.

    Raises
    ------
    ScenarioError
        On an invalid combination (the message names the field and value).
    cosim.errors.DcfError
        For a DCF that does not fit the drive or the bus (a ScenarioError too).
    cosim.cnc.bringup_plan.BringUpRefusedError
        With ``check_plan``, if needed objects are missing from the drive's EDS (a
        ScenarioError too: every missing object and the EDS file named).
    """
    d = scenario.drive
    ax = scenario.axes[axis]
    counts = ax.encoder_counts or d.encoder_counts
    g = d.gains
    gains = FirmwareGains(
        Kp=g.Kp, Ki=g.Ki, Ka=g.Ka, Kt=g.Kt, torque_limit_Nm=g.torque_limit_Nm,
        acc_gain_s=acc_gain_s, current_tau_s=g.current_tau_s, Kv_pos=g.Kv_pos,
        feedback_scale=feed_m_per_rev / (2.0 * math.pi),
        encoder_counts=counts,
    )
    rpdo = (parse_pdo_mappings(ax.rpdo, f"axes[{axis}].rpdo") if ax.rpdo
            else parse_pdo_mappings(d.rpdo, "drive.rpdo")) or None
    tpdo = (parse_pdo_mappings(ax.tpdo, f"axes[{axis}].tpdo") if ax.tpdo
            else parse_pdo_mappings(d.tpdo, "drive.tpdo")) or None
    dcf = Path(ax.dcf) if ax.dcf else None
    keep = d.keep_mapping
    if dcf is not None:  # the DCF gives the layout: the machine file's mapping rules yield
        rpdo = tpdo = None
        keep = False
        _check_dcf_bitrate(dcf, scenario.bus.bitrate, axis)
    config = DriveConfig(
        node_id=ax.node_id,
        mode=mode,
        rpdo=rpdo,
        tpdo=tpdo,
        cycle_us=scenario.timing.bus_cycle_us,
        heartbeat_ms=d.heartbeat_ms,
        following_error_window_m=d.following_error_window_m,
        following_error_timeout_ms=d.following_error_timeout_ms,
        encoder_counts_per_rev=counts,
        feed_constant_m_per_rev=feed_m_per_rev,
        scale_resolution_m=d.scale_resolution_m,
        rated_torque_Nm=d.rated_torque_Nm,
        gains=gains,
        cnc_node_id=scenario.cnc.node_id,
        heartbeat_consumer_ms=d.heartbeat_consumer_ms,
        eds_path=eds_path_of(scenario, axis),
        manufacturer_objects=d.manufacturer_objects,
        keep_mapping=keep,
        quick_stop_decel_m_s2=d.quick_stop_decel_m_s2,
        modes=modes,
        dcf=dcf,
    )
    if check_plan:
        plan_bringup(config).raise_if_refused()
    return config


def _check_dcf_bitrate(dcf: Path, bitrate: int, axis: int) -> None:
    """Refuse a DCF made for another bit rate than the bus's.

    Raises
    ------
    cosim.errors.DcfError
        Naming both bit rates.
    """
    from cosim.cnc.dcf import read_dcf
    from cosim.errors import DcfError

    given = read_dcf(dcf).bitrate
    if given is not None and given != int(bitrate):
        raise DcfError(f"axes[{axis}].dcf = {str(dcf)!r}: [DeviceComissioning] Baudrate = "
                       f"{given // 1000} kbit/s, the bus runs at {int(bitrate) // 1000} kbit/s "
                       "(bus.bitrate)")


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
