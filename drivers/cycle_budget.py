"""Cycle budget over bus configurations (classic CAN and CAN FD), for planning reports.

The cyclic traffic of one bus cycle is queued at the SYNC: the SYNC itself, each drive's
synchronous TPDOs (transmission type 1: sent on every SYNC) and the CNC's RPDOs for the
next cycle. Heartbeats (producer time 0x1017) run at their own, slower period. Two
figures per configuration:

* load, % = Σ wire time / period × 100, so a heartbeat of period 100 ms counts 1/100 of
  its frame per 1 ms cycle (averaged over its period);
* worst-case cycle time = the wire time of everything that can fall into one cycle: each
  frame of period ≤ the cycle ceil(cycle / period) times, and each slower frame once (all
  heartbeats can coincide in one cycle). The bus is never idle while frames are pending,
  so this is the time from the SYNC until the last frame of the cycle has been sent.

A configuration fits when the worst case is ≤ the cycle and the load is ≤
:data:`FIT_LOAD_LIMIT_PERCENT` (the reason is at the constant).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable
from dataclasses import dataclass

from drivers.can_frame_bits import fd_length
from drivers.errors import BusConfigError
from drivers.periodic_load import (
    LOAD_WARNING_PERCENT,
    BusLoadWarning,
    PeriodicFrame,
    bus_load_percent,
)

#: Highest cyclic load, %, at which a configuration still fits its cycle. The remaining 20 %
#: is room for traffic the budget does not hold, so that a cycle carrying it still ends
#: before the next SYNC: run-time SDO transfers (gains, the tension torque), EMCY and NMT
#: frames, and error recovery. At 1 Mbit/s and 1 ms that is 200 bit times, enough for one
#: error frame (ISO 11898-1: error flag ≤ 12 bits with superposition, delimiter 8,
#: interframe space 3) plus the retransmission of a 135-bit 8-byte frame (158 bits), or
#: one expedited SDO frame (135 bits). It equals :data:`LOAD_WARNING_PERCENT`.
FIT_LOAD_LIMIT_PERCENT = LOAD_WARNING_PERCENT

#: Classic CAN bit rates of the load table, bit/s (125 k to 1 Mbit/s, the usual CANopen
#: rates).
CLASSIC_BITRATES: tuple[int, ...] = (125_000, 250_000, 500_000, 800_000, 1_000_000)
#: CAN FD (nominal, data) bit rates of the load table, bit/s; BRS on.
FD_BITRATES: tuple[tuple[int, int], ...] = tuple(
    (nominal, data) for nominal in (500_000, 1_000_000) for data in (2_000_000, 5_000_000,
                                                                     8_000_000)
)

#: :attr:`BusLoadRow.packing` of rows that send every PDO as its own frame.
PACKING_PER_PDO = "per PDO"
#: :attr:`BusLoadRow.packing` of FD rows that send all TPDOs of one drive in one frame.
PACKING_TPDOS_PACKED = "TPDOs packed"


class BusCycleWarning(BusLoadWarning):
    """The cyclic traffic of a bus configuration does not fit its cycle (worst-case cycle
    time over the cycle, or load over :data:`FIT_LOAD_LIMIT_PERCENT`)."""


def format_bitrate(bitrate: int) -> str:
    """``125 kbit/s``, ``1 Mbit/s``, ``2.5 Mbit/s``: a bit rate for tables and messages."""
    if bitrate >= 1_000_000:
        return f"{bitrate / 1e6:g} Mbit/s"
    if bitrate >= 1_000:
        return f"{bitrate / 1e3:g} kbit/s"
    return f"{bitrate} bit/s"


@dataclass(frozen=True)
class BusConfiguration:
    """A bus bit timing: classic CAN, or CAN FD with bit rate switch.

    Attributes
    ----------
    bitrate : int
        Nominal (arbitration) bit rate, bit/s.
    data_bitrate : int, optional
        CAN FD data-phase bit rate, bit/s; None for classic CAN.

    Raises
    ------
    drivers.errors.BusConfigError
        If a bit rate is not a positive int, or the data rate is below the nominal rate.
    """

    bitrate: int
    data_bitrate: int | None = None

    def __post_init__(self) -> None:
        for name in ("bitrate", "data_bitrate"):
            value = getattr(self, name)
            if value is None and name == "data_bitrate":
                continue
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise BusConfigError(f"{name}={value!r} must be a positive int, bit/s")
        if self.data_bitrate is not None and self.data_bitrate < self.bitrate:
            raise BusConfigError(
                f"data_bitrate={self.data_bitrate} is below the nominal bitrate={self.bitrate}"
            )

    @property
    def fd(self) -> bool:
        """True for CAN FD."""
        return self.data_bitrate is not None

    @property
    def label(self) -> str:
        """``classic 125 kbit/s`` or ``FD 1 Mbit/s / 5 Mbit/s``."""
        if self.data_bitrate is None:
            return f"classic {format_bitrate(self.bitrate)}"
        return f"FD {format_bitrate(self.bitrate)} / {format_bitrate(self.data_bitrate)}"


#: The configurations of the load table: classic 125 k..1 M, then FD 500 k and 1 M
#: arbitration with 2, 5 and 8 Mbit/s data phases.
STANDARD_CONFIGURATIONS: tuple[BusConfiguration, ...] = tuple(
    BusConfiguration(b) for b in CLASSIC_BITRATES
) + tuple(BusConfiguration(b, d) for b, d in FD_BITRATES)


@dataclass(frozen=True)
class CycleBudget:
    """The cyclic traffic of one bus cycle, described as classic CAN frames.

    Attributes
    ----------
    cycle_s : float
        Bus cycle (SYNC period), s.
    pdos : tuple of PeriodicFrame
        Process data (RPDOs, TPDOs): on a CAN FD bus they become FD frames with BRS, the
        same bytes at the FD length (:func:`fd_length`).
    services : tuple of PeriodicFrame
        SYNC, heartbeats: always classic frames at the nominal rate, also on an FD bus. A
        CAN FD controller sends classic frames on the same bus, classic CANopen consumers
        keep reading them, and it is the conservative count (a classic 0-byte SYNC is 55
        bits at the nominal rate, an FD one 34 nominal + 33 data bits).
    pack_groups : tuple of tuple of str
        Names of PDOs that the packed FD variant sends as one frame (one group per drive:
        its TPDOs). Packing needs PDOs longer than 8 bytes, i.e. CANopen FD drives.

    Raises
    ------
    drivers.errors.BusConfigError
        If the cycle is not positive, a PDO is already an FD frame, or a pack group names
        an unknown PDO or one PDO twice.
    """

    cycle_s: float
    pdos: tuple[PeriodicFrame, ...]
    services: tuple[PeriodicFrame, ...] = ()
    pack_groups: tuple[tuple[str, ...], ...] = ()

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cycle_s) and self.cycle_s > 0.0):
            raise BusConfigError(f"cycle_s={self.cycle_s!r} must be finite and > 0")
        object.__setattr__(self, "pdos", tuple(self.pdos))
        object.__setattr__(self, "services", tuple(self.services))
        object.__setattr__(self, "pack_groups", tuple(tuple(g) for g in self.pack_groups))
        for frame in (*self.pdos, *self.services):
            if frame.fd:
                raise BusConfigError(
                    f"{frame.name}: the budget holds classic frames; FD is derived from them"
                )
        names = {f.name for f in self.pdos}
        seen: set[str] = set()
        for group in self.pack_groups:
            for name in group:
                if name not in names:
                    raise BusConfigError(f"pack group {group}: {name!r} is not a PDO of the budget")
                if name in seen:
                    raise BusConfigError(f"pack group {group}: {name!r} is in two groups")
                seen.add(name)

    @property
    def cycle_us(self) -> float:
        """Bus cycle, µs."""
        return self.cycle_s * 1e6

    def frames(self, config: BusConfiguration, *, packed: bool = False) -> list[PeriodicFrame]:
        """The frames as sent on ``config``.

        Parameters
        ----------
        config : BusConfiguration
            Classic: the budget as it is. FD: PDOs as FD frames with BRS.
        packed : bool
            FD only: each pack group as one FD frame of the summed length (padded to an FD
            length), at the shortest period of the group.

        Raises
        ------
        drivers.errors.BusConfigError
            If ``packed`` is asked for classic CAN, or a group exceeds 64 bytes.
        """
        if not config.fd:
            if packed:
                raise BusConfigError(f"{config.label}: packing needs CAN FD (frames > 8 bytes)")
            return [*self.pdos, *self.services]
        groups = {name: group for group in self.pack_groups for name in group} if packed else {}
        by_name = {f.name: f for f in self.pdos}
        out: list[PeriodicFrame] = []
        for frame in self.pdos:
            group = groups.get(frame.name)
            if group is None:
                out.append(PeriodicFrame(frame.name, fd_length(frame.n_bytes), frame.period_s,
                                         extended=frame.extended, fd=True, brs=True))
            elif frame.name == group[0]:
                members = [by_name[n] for n in group]
                total = sum(m.n_bytes for m in members)
                if total > 64:
                    raise BusConfigError(f"pack group {group}: {total} bytes exceed 64")
                out.append(PeriodicFrame(
                    "+".join(group), fd_length(total), min(m.period_s for m in members),
                    extended=any(m.extended for m in members), fd=True, brs=True,
                ))
        return out + list(self.services)


@dataclass(frozen=True)
class BusLoadRow:
    """The cycle budget on one bus configuration.

    Attributes
    ----------
    configuration : str
        :attr:`BusConfiguration.label`, e.g. ``classic 125 kbit/s``.
    bitrate : int
        Nominal bit rate, bit/s.
    data_bitrate : int or None
        CAN FD data bit rate, bit/s; None for classic CAN.
    packing : str
        :data:`PACKING_PER_PDO` or :data:`PACKING_TPDOS_PACKED`.
    frames_per_cycle : int
        Frames of the worst-case cycle (heartbeats included).
    load_percent : float
        Cyclic load, % (heartbeats averaged over their period).
    worst_case_us : float
        Wire time of the worst-case cycle's frames, µs, worst-case stuffing.
    cycle_us : float
        Bus cycle, µs.
    load_limit_percent : float
        Load up to which the configuration fits, %.
    fits : bool
        ``worst_case_us <= cycle_us and load_percent <= load_limit_percent``.
    configured : bool
        The scenario's own bus configuration.
    """

    configuration: str
    bitrate: int
    data_bitrate: int | None
    packing: str
    frames_per_cycle: int
    load_percent: float
    worst_case_us: float
    cycle_us: float
    load_limit_percent: float
    fits: bool
    configured: bool = False

    @property
    def verdict(self) -> str:
        """``yes``, or ``no:`` with the criteria that failed and their numbers."""
        if self.fits:
            return "yes"
        why = []
        if self.worst_case_us > self.cycle_us:
            why.append(f"worst case {self.worst_case_us:.1f} µs > {self.cycle_us:.0f} µs cycle")
        if self.load_percent > self.load_limit_percent:
            why.append(f"load {self.load_percent:.2f} % > {self.load_limit_percent:.0f} %")
        return "no: " + ", ".join(why)


def _per_cycle(frame: PeriodicFrame, cycle_s: float) -> int:
    """How many times ``frame`` can be sent in one cycle: ceil(cycle/period) for fast
    frames, once for frames slower than the cycle."""
    # 1e-9 relative: a 1e-3 s period in a 1e-3 s cycle is once, not twice by rounding.
    return max(1, math.ceil(cycle_s / frame.period_s * (1.0 - 1e-9)))


def cycle_load(
    budget: CycleBudget,
    config: BusConfiguration,
    *,
    packed: bool = False,
    configured: bool = False,
    load_limit_percent: float = FIT_LOAD_LIMIT_PERCENT,
) -> BusLoadRow:
    """The load row of ``budget`` on ``config`` (no warning; see :func:`bus_load_table`).

    Parameters
    ----------
    budget : CycleBudget
        The cyclic traffic.
    config : BusConfiguration
        Bit timing.
    packed : bool
        FD only: send each pack group as one frame.
    configured : bool
        Mark the row as the scenario's own configuration.
    load_limit_percent : float
        Fit threshold for the load, %.

    Returns
    -------
    BusLoadRow

    Raises
    ------
    drivers.errors.BusConfigError
        As :meth:`CycleBudget.frames`.
    """
    frames = budget.frames(config, packed=packed)
    load = bus_load_percent(frames, config.bitrate, config.data_bitrate, warn=False)
    counts = [_per_cycle(f, budget.cycle_s) for f in frames]
    worst_s = sum(n * f.duration_s(config.bitrate, config.data_bitrate)
                  for n, f in zip(counts, frames))
    worst_us = worst_s * 1e6
    return BusLoadRow(
        configuration=config.label,
        bitrate=config.bitrate,
        data_bitrate=config.data_bitrate,
        packing=PACKING_TPDOS_PACKED if packed else PACKING_PER_PDO,
        frames_per_cycle=sum(counts),
        load_percent=load,
        worst_case_us=worst_us,
        cycle_us=budget.cycle_us,
        load_limit_percent=load_limit_percent,
        # 1e-9 µs: a worst case equal to the cycle fits despite float rounding.
        fits=worst_us <= budget.cycle_us + 1e-9 and load <= load_limit_percent,
        configured=configured,
    )


def bus_load_table(
    budget: CycleBudget,
    configurations: Iterable[BusConfiguration] = STANDARD_CONFIGURATIONS,
    *,
    configured: BusConfiguration | None = None,
    pack: bool = True,
    warn: bool = True,
    load_limit_percent: float = FIT_LOAD_LIMIT_PERCENT,
) -> list[BusLoadRow]:
    """The load table of ``budget`` over bus configurations.

    Parameters
    ----------
    budget : CycleBudget
        The cyclic traffic of one cycle.
    configurations : iterable of BusConfiguration
        Rows, in order (default :data:`STANDARD_CONFIGURATIONS`).
    configured : BusConfiguration, optional
        The scenario's own configuration: its row is marked, and added (first) when it is
        not among ``configurations``.
    pack : bool
        Also give, after each FD row, the row with every pack group in one frame (when the
        budget has pack groups).
    warn : bool
        Issue a :class:`BusCycleWarning` for each row that does not fit, naming the bit
        rates and the numbers.
    load_limit_percent : float
        Fit threshold for the load, % (default :data:`FIT_LOAD_LIMIT_PERCENT`).

    Returns
    -------
    list of BusLoadRow
    """
    configs = list(configurations)
    if configured is not None and configured not in configs:
        configs.insert(0, configured)
    rows: list[BusLoadRow] = []
    for config in configs:
        mine = config == configured
        rows.append(cycle_load(budget, config, configured=mine,
                               load_limit_percent=load_limit_percent))
        if pack and config.fd and budget.pack_groups:
            rows.append(cycle_load(budget, config, packed=True, configured=False,
                                   load_limit_percent=load_limit_percent))
    if warn:
        for row in rows:
            if not row.fits:
                warnings.warn(cycle_warning(row), stacklevel=2)
    return rows


def cycle_warning(row: BusLoadRow) -> BusCycleWarning:
    """The warning for a row that does not fit, naming its bit rates and numbers, e.g.
    ``classic 125 kbit/s (per PDO): the 1000 µs cycle does not fit: worst case 4040.0 µs,
    load 352.52 % (limit 80 %)``."""
    return BusCycleWarning(
        f"{row.configuration} ({row.packing}): the {row.cycle_us:.0f} µs cycle does not fit: "
        f"worst case {row.worst_case_us:.1f} µs, load {row.load_percent:.2f} % "
        f"(limit {row.load_limit_percent:.0f} %)"
    )


#: Column titles of :func:`load_table_cells`.
LOAD_TABLE_HEADER: tuple[str, ...] = (
    "bus", "PDO frames", "frames / cycle (worst)", "load [%]", "worst-case cycle [µs]",
    "cycle [µs]", "fits",
)


def load_table_cells(rows: Iterable[BusLoadRow]) -> list[list[str]]:
    """Formatted cells of the load table, one list per row (:data:`LOAD_TABLE_HEADER`).

    The scenario's own configuration is marked ``(configured)``.
    """
    return [
        [
            row.configuration + (" (configured)" if row.configured else ""),
            row.packing,
            str(row.frames_per_cycle),
            f"{row.load_percent:.2f}",
            f"{row.worst_case_us:.1f}",
            f"{row.cycle_us:.0f}",
            row.verdict,
        ]
        for row in rows
    ]


def format_load_table(rows: Iterable[BusLoadRow]) -> str:
    """The load table as Markdown (:data:`LOAD_TABLE_HEADER`, :func:`load_table_cells`)."""
    lines = ["| " + " | ".join(LOAD_TABLE_HEADER) + " |", "|" + "---|" * len(LOAD_TABLE_HEADER)]
    lines += ["| " + " | ".join(cells) + " |" for cells in load_table_cells(rows)]
    return "\n".join(lines)
