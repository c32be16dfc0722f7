"""Bits on the wire of one CAN frame, classic and FD, with worst-case bit stuffing.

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

from dataclasses import dataclass

import can

from drivers.errors import BusConfigError

# CAN FD data length codes 9..15 (ISO 11898-1:2015 table 5).
_FD_LENGTHS = (0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64)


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
