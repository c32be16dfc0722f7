"""CAN bus load: bits per frame, load of a periodic frame set, and a measuring listener.

vcan and the virtual bus have no bit timing, so the load is computed (DESIGN.md "Telegrams").

Classic CAN (ISO 11898-1), worst-case bit stuffing (Davis, Burns, Bril, Lukkien 2007,
"Controller Area Network (CAN) schedulability analysis: refuted, revisited and revised",
eq. (3))::

    bits = g + 8·n + 13 + floor((g + 8·n − 1) / 4)

with n data bytes, g = 34 control bits exposed to stuffing for an 11-bit identifier
(SOF 1, ID 11, RTR 1, IDE 1, r0 1, DLC 4, CRC 15) and g = 54 for a 29-bit identifier
(SOF, base ID 11, SRR, IDE, ID extension 18, RTR, r1, r0, DLC 4, CRC 15), and 13 bits not
stuffed: CRC delimiter 1, ACK slot and delimiter 2, EOF 7 and the 3-bit interframe space.
Without stuffing the same frame has ``g + 8·n + 13`` bits (111 for 8 bytes, 11-bit ID).

CAN FD (ISO 11898-1:2015, with the ISO stuff-bit count): the arbitration phase runs from SOF
to the bit-rate-switch bit and from the CRC delimiter to the end of the interframe space at
the nominal rate; the data phase (ESI, DLC, data, stuff count, CRC) at the data rate when
BRS is set. Dynamic stuffing (one bit per 4 after the first, worst case) covers SOF to the
end of the data field; the CRC field (4-bit stuff count + 17- or 21-bit CRC) carries fixed
stuff bits: one before it and one after every 4 bits, i.e. ``1 + (4 + crc_len − 1) // 4``.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Iterable
from dataclasses import dataclass

import can

from drivers.errors import BusConfigError, DriversError

#: Bus load above which :class:`BusLoadWarning` is issued, %.
LOAD_WARNING_PERCENT = 80.0

# CAN FD data length codes 9..15 (ISO 11898-1:2015 table 5).
_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


class BusLoadWarning(DriversError, UserWarning):
    """The computed bus load exceeds :data:`LOAD_WARNING_PERCENT`."""


def _check_length(n_bytes: int, fd: bool) -> None:
    if fd:
        if n_bytes not in _FD_LENGTHS:
            raise ValueError(f"CAN FD payload of {n_bytes} bytes is not one of {_FD_LENGTHS}")
    elif not 0 <= n_bytes <= 8:
        raise ValueError(f"classic CAN payload of {n_bytes} bytes is outside 0..8")


def classic_frame_bits(n_bytes: int, *, extended: bool = False, stuffing: bool = True) -> int:
    """Bits on the wire of one classic CAN data frame, interframe space included.

    Parameters
    ----------
    n_bytes : int
        Data bytes, 0..8.
    extended : bool
        29-bit identifier instead of 11-bit.
    stuffing : bool
        Include the worst-case number of stuff bits (see the module docstring).

    Returns
    -------
    int
        Bits, e.g. 135 for 8 bytes with an 11-bit ID (111 without stuffing).

    Raises
    ------
    ValueError
        If ``n_bytes`` is outside 0..8.
    """
    _check_length(n_bytes, fd=False)
    g = 54 if extended else 34
    stuffed = (g + 8 * n_bytes - 1) // 4 if stuffing else 0
    return g + 8 * n_bytes + 13 + stuffed


@dataclass(frozen=True)
class FdFrameBits:
    """Bits of one CAN FD frame split by phase.

    Attributes
    ----------
    nominal_bits : int
        Bits sent at the nominal (arbitration) bit rate.
    data_bits : int
        Bits sent at the data bit rate (at the nominal rate when BRS is off).
    """

    nominal_bits: int
    data_bits: int

    def duration_s(self, bitrate: int, data_bitrate: int | None = None) -> float:
        """Frame time, s, at ``bitrate`` (nominal) and ``data_bitrate`` (data phase)."""
        return self.nominal_bits / bitrate + self.data_bits / (data_bitrate or bitrate)


def fd_frame_bits(
    n_bytes: int, *, extended: bool = False, brs: bool = True, stuffing: bool = True
) -> FdFrameBits:
    """Bits of one CAN FD data frame per phase, worst-case stuffing, interframe space included.

    Parameters
    ----------
    n_bytes : int
        Payload, one of 0..8, 12, 16, 20, 24, 32, 48, 64.
    extended : bool
        29-bit identifier.
    brs : bool
        Bit rate switch: the data phase runs at the data bit rate.
    stuffing : bool
        Include dynamic (worst case) and fixed stuff bits.

    Returns
    -------
    FdFrameBits

    Raises
    ------
    ValueError
        If ``n_bytes`` is not a valid CAN FD length.
    """
    _check_length(n_bytes, fd=True)
    # SOF, ID 11, RRS, IDE, FDF, res, BRS (29-bit: SOF, ID 11, SRR, IDE, ID ext 18, RRS,
    # FDF, res, BRS).
    arbitration = 32 if extended else 17
    control = 1 + 4  # ESI, DLC
    crc_len = 17 if n_bytes <= 16 else 21
    crc_field = 4 + crc_len  # stuff count (3 Gray bits + parity) and CRC
    tail = 1 + 2 + 7 + 3  # CRC delimiter, ACK slot + delimiter, EOF, interframe space
    dynamic_region = arbitration + control + 8 * n_bytes
    dynamic = (dynamic_region - 1) // 4 if stuffing else 0
    fixed = 1 + (crc_field - 1) // 4 if stuffing else 0
    # Split the dynamic stuff bits in proportion: those in the arbitration field run at the
    # nominal rate.
    dyn_arbitration = (arbitration - 1) // 4 if stuffing else 0
    nominal = arbitration + dyn_arbitration + tail
    data = control + 8 * n_bytes + (dynamic - dyn_arbitration) + crc_field + fixed
    if not brs:
        return FdFrameBits(nominal_bits=nominal + data, data_bits=0)
    return FdFrameBits(nominal_bits=nominal, data_bits=data)


def message_bits(msg: can.Message) -> FdFrameBits:
    """Worst-case bits of a python-can frame (classic or FD, per its flags).

    Remote frames count with no data bytes; error frames count as 0 bits.
    """
    if msg.is_error_frame:
        return FdFrameBits(0, 0)
    n = 0 if msg.is_remote_frame else len(msg.data)
    if msg.is_fd:
        return fd_frame_bits(n, extended=msg.is_extended_id, brs=msg.bitrate_switch)
    return FdFrameBits(classic_frame_bits(n, extended=msg.is_extended_id), 0)


@dataclass(frozen=True)
class PeriodicFrame:
    """A frame sent periodically, for load planning.

    Attributes
    ----------
    name : str
        Label for reports (e.g. ``"X.RPDO1"``).
    n_bytes : int
        Payload length.
    period_s : float
        Transmission period, s.
    extended : bool
        29-bit identifier.
    fd : bool
        CAN FD frame.
    brs : bool
        CAN FD bit-rate switch.
    """

    name: str
    n_bytes: int
    period_s: float
    extended: bool = False
    fd: bool = False
    brs: bool = True

    def __post_init__(self) -> None:
        _check_length(self.n_bytes, self.fd)
        if not (math.isfinite(self.period_s) and self.period_s > 0.0):
            raise ValueError(f"{self.name}: period_s={self.period_s!r} must be finite and > 0")

    def duration_s(self, bitrate: int, data_bitrate: int | None = None) -> float:
        """Wire time of one frame, s."""
        if self.fd:
            return fd_frame_bits(self.n_bytes, extended=self.extended, brs=self.brs).duration_s(
                bitrate, data_bitrate
            )
        return classic_frame_bits(self.n_bytes, extended=self.extended) / bitrate


def bus_load_percent(
    frames: Iterable[PeriodicFrame],
    bitrate: int,
    data_bitrate: int | None = None,
    *,
    warn: bool = True,
) -> float:
    """Worst-case load of a set of periodic frames, % of the bus time.

    Parameters
    ----------
    frames : iterable of PeriodicFrame
        The periodic traffic.
    bitrate : int
        Nominal bit rate, bit/s.
    data_bitrate : int, optional
        CAN FD data bit rate, bit/s.
    warn : bool
        Issue a :class:`BusLoadWarning` above :data:`LOAD_WARNING_PERCENT`.

    Returns
    -------
    float
        Σ frame time / period × 100.

    Raises
    ------
    ValueError
        If ``bitrate`` is not positive.
    """
    if bitrate <= 0 or (data_bitrate is not None and data_bitrate <= 0):
        raise ValueError(f"bit rates must be > 0, got {bitrate} / {data_bitrate}")
    frames = list(frames)
    load = 100.0 * sum(f.duration_s(bitrate, data_bitrate) / f.period_s for f in frames)
    if warn and load > LOAD_WARNING_PERCENT:
        warnings.warn(
            BusLoadWarning(
                f"bus load {load:.1f} % at {bitrate} bit/s exceeds {LOAD_WARNING_PERCENT:.0f} % "
                f"({len(frames)} periodic frames)"
            ),
            stacklevel=2,
        )
    return load


@dataclass
class LoadWindow:
    """Load measured over one window of simulation time.

    Attributes
    ----------
    start_s, end_s : float
        Window bounds, s of simulation time.
    frames : int
        Frames seen in the window.
    bits : float
        Worst-case bits of those frames (nominal-rate equivalent at the meter's rates).
    load_percent : float
        Bus time used, %.
    """

    start_s: float
    end_s: float
    frames: int
    bits: float
    load_percent: float


class BusLoadMeter(can.Listener):
    """A python-can listener that measures bus load over simulation time.

    Frames are binned by their timestamp (simulation time in lockstep) into windows of
    ``window_s``; a window whose load exceeds :data:`LOAD_WARNING_PERCENT` issues a
    :class:`BusLoadWarning` when it closes.

    Parameters
    ----------
    bitrate : int
        Nominal bit rate, bit/s.
    data_bitrate : int, optional
        CAN FD data bit rate, bit/s.
    window_s : float
        Window length, s of simulation time.
    """

    def __init__(
        self, bitrate: int, data_bitrate: int | None = None, *, window_s: float = 0.1
    ) -> None:
        if bitrate <= 0 or (data_bitrate is not None and data_bitrate <= 0):
            raise ValueError(f"bit rates must be > 0, got {bitrate} / {data_bitrate}")
        if not (math.isfinite(window_s) and window_s > 0.0):
            raise ValueError(f"window_s={window_s!r} must be finite and > 0")
        self.bitrate = bitrate
        self.data_bitrate = data_bitrate
        self.window_s = window_s
        self.windows: list[LoadWindow] = []
        self.total_frames = 0
        self.total_time_s = 0.0  # wire time of all frames, s
        self._first_s: float | None = None
        self._last_s = 0.0
        self._win_index = 0
        self._win_frames = 0
        self._win_time_s = 0.0
        self._wire_s: dict[tuple[int, bool, bool, bool, bool], float] = {}
        self.windows_over_limit = 0

    def on_message_received(self, msg: can.Message) -> None:
        """Count one frame (called by a :class:`can.Notifier` or directly)."""
        t = msg.timestamp
        if self._first_s is None:
            self._first_s = t
        index = int((t - self._first_s) // self.window_s)
        while index > self._win_index:
            self._close_window()
        # Worst-case stuffing depends on the frame format and length only: cache the wire time.
        key = (msg.dlc, msg.is_extended_id, msg.is_fd, msg.bitrate_switch, msg.is_remote_frame)
        wire_s = self._wire_s.get(key)
        if wire_s is None:
            wire_s = message_bits(msg).duration_s(self.bitrate, self.data_bitrate)
            self._wire_s[key] = wire_s
        self.total_frames += 1
        self.total_time_s += wire_s
        self._win_frames += 1
        self._win_time_s += wire_s
        self._last_s = max(self._last_s, t)

    def _close_window(self) -> None:
        assert self._first_s is not None
        start = self._first_s + self._win_index * self.window_s
        load = 100.0 * self._win_time_s / self.window_s
        window = LoadWindow(
            start_s=start,
            end_s=start + self.window_s,
            frames=self._win_frames,
            bits=self._win_time_s * self.bitrate,
            load_percent=load,
        )
        self.windows.append(window)
        if load > LOAD_WARNING_PERCENT:
            self.windows_over_limit += 1
        if load > LOAD_WARNING_PERCENT and self.windows_over_limit == 1:
            # Once per meter: every later window over the limit is counted, not repeated.
            warnings.warn(
                BusLoadWarning(
                    f"bus load {load:.1f} % at {self.bitrate} bit/s in sim time "
                    f"{start:.3f}..{start + self.window_s:.3f} s exceeds "
                    f"{LOAD_WARNING_PERCENT:.0f} %"
                ),
                stacklevel=3,
            )
        self._win_index += 1
        self._win_frames = 0
        self._win_time_s = 0.0

    def stop(self) -> None:
        """Close the current window (python-can Listener protocol)."""
        if self._first_s is not None and self._win_frames:
            self._close_window()

    @property
    def peak_percent(self) -> float:
        """Highest closed-window load, % (0 before the first window closes)."""
        return max((w.load_percent for w in self.windows), default=0.0)

    def mean_percent(self, duration_s: float | None = None) -> float:
        """Mean load over ``duration_s`` of simulation time (default: first to last frame
        timestamp), %."""
        if self._first_s is None:
            return 0.0
        span = duration_s if duration_s is not None else self._last_s - self._first_s
        if span <= 0.0:
            span = self.window_s
        return 100.0 * self.total_time_s / span


# ---------------------------------------------------------------------------------------
# Cycle budget over bus configurations (classic CAN and CAN FD), for planning reports.
#
# The cyclic traffic of one bus cycle is queued at the SYNC: the SYNC itself, each drive's
# synchronous TPDOs (transmission type 1: sent on every SYNC) and the CNC's RPDOs for the
# next cycle. Heartbeats (producer time 0x1017) run at their own, slower period. Two
# figures per configuration:
#
# * load, % = Σ wire time / period × 100, so a heartbeat of period 100 ms counts 1/100 of
#   its frame per 1 ms cycle (averaged over its period);
# * worst-case cycle time = the wire time of everything that can fall into one cycle: each
#   frame of period ≤ the cycle ceil(cycle / period) times, and each slower frame once (all
#   heartbeats can coincide in one cycle). The bus is never idle while frames are pending,
#   so this is the time from the SYNC until the last frame of the cycle has been sent.
#
# A configuration fits when the worst case is ≤ the cycle and the load is ≤
# FIT_LOAD_LIMIT_PERCENT (reason at the constant).

#: Highest cyclic load, %, at which a configuration still fits its cycle. The remaining 20 %
#: is room for traffic the budget does not hold, so that a cycle carrying it still ends
#: before the next SYNC: run-time SDO transfers (gains, the tension torque), EMCY and NMT
#: frames, and error recovery. At 1 Mbit/s and 1 ms that is 200 bit times, enough for one
#: error frame (ISO 11898-1: error flag ≤ 12 bits with superposition, delimiter 8,
#: interframe space 3) plus the retransmission of a 135-bit 8-byte frame (158 bits), or
#: one expedited SDO frame (135 bits). It equals :data:`LOAD_WARNING_PERCENT`.
FIT_LOAD_LIMIT_PERCENT = LOAD_WARNING_PERCENT

#: Classic CAN bit rates of the load table, bit/s (the issue's 125 k to 1 Mbit/s, the usual
#: CANopen rates).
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


def fd_length(n_bytes: int) -> int:
    """Smallest CAN FD payload length that holds ``n_bytes`` (ISO 11898-1:2015 table 5).

    A PDO of 0..8 bytes keeps its length; 9..64 bytes are padded to 12, 16, 20, 24, 32, 48
    or 64.

    Raises
    ------
    drivers.errors.BusConfigError
        If ``n_bytes`` is outside 0..64.
    """
    if 0 <= n_bytes <= 64:
        return next(length for length in _FD_LENGTHS if n_bytes <= length)
    raise BusConfigError(f"a CAN FD frame holds 0..64 bytes, not {n_bytes}")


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
