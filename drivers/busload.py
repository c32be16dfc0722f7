"""CAN bus load: bits per frame, load of a periodic frame set, a measuring listener, and the
cycle budget over bus configurations.

vcan and the virtual bus have no bit timing, so the load is computed (docs/architecture.md
"Telegrams"). This module re-exports the names of the modules that hold the parts:

* :mod:`drivers.can_frame_bits`: bits on the wire of one frame, classic CAN and CAN FD,
  worst-case stuffing (:func:`classic_frame_bits`, :func:`fd_frame_bits`,
  :func:`message_bits`, :func:`fd_length`);
* :mod:`drivers.periodic_load`: :class:`PeriodicFrame`, :func:`bus_load_percent` and the
  :class:`BusLoadWarning` above :data:`LOAD_WARNING_PERCENT`;
* :mod:`drivers.bus_load_meter`: :class:`BusLoadMeter`, the live meter over simulation
  time;
* :mod:`drivers.cycle_budget`: the cyclic traffic of one bus cycle
  (:class:`CycleBudget`) on classic CAN and CAN FD configurations, the load table and its
  fit verdicts.
"""

from __future__ import annotations

from drivers.bus_load_meter import BusLoadMeter, LoadWindow
from drivers.can_frame_bits import (
    FdFrameBits,
    classic_frame_bits,
    fd_frame_bits,
    fd_length,
    message_bits,
)
from drivers.cycle_budget import (
    CLASSIC_BITRATES,
    FD_BITRATES,
    FIT_LOAD_LIMIT_PERCENT,
    LOAD_TABLE_HEADER,
    PACKING_PER_PDO,
    PACKING_TPDOS_PACKED,
    STANDARD_CONFIGURATIONS,
    BusConfiguration,
    BusCycleWarning,
    BusLoadRow,
    CycleBudget,
    bus_load_table,
    cycle_load,
    cycle_warning,
    format_bitrate,
    format_load_table,
    load_table_cells,
)
from drivers.periodic_load import (
    LOAD_WARNING_PERCENT,
    BusLoadWarning,
    PeriodicFrame,
    bus_load_percent,
)

__all__ = [
    "CLASSIC_BITRATES",
    "FD_BITRATES",
    "FIT_LOAD_LIMIT_PERCENT",
    "LOAD_TABLE_HEADER",
    "LOAD_WARNING_PERCENT",
    "PACKING_PER_PDO",
    "PACKING_TPDOS_PACKED",
    "STANDARD_CONFIGURATIONS",
    "BusConfiguration",
    "BusCycleWarning",
    "BusLoadMeter",
    "BusLoadRow",
    "BusLoadWarning",
    "CycleBudget",
    "FdFrameBits",
    "LoadWindow",
    "PeriodicFrame",
    "bus_load_percent",
    "bus_load_table",
    "classic_frame_bits",
    "cycle_load",
    "cycle_warning",
    "fd_frame_bits",
    "fd_length",
    "format_bitrate",
    "format_load_table",
    "load_table_cells",
    "message_bits",
]
