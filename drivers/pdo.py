"""PDO mapping model shared by the drive and the CNC (CiA 301 §7.2.2).

A PDO is a list of mapping entries (index, sub-index, length in bits) packed back to back,
little endian. This module turns a mapping into a precompiled :class:`struct.Struct`, so the
cyclic path packs and unpacks a telegram in one call, and holds the COB-ID and transmission
type rules of the PDO communication parameters (0x1400.., 0x1800..).
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Final

from drivers.od import (
    STRUCT_CHAR,
    AbortCode,
    DataType,
    PdoMappingError,
    ValueRangeError,
    type_bits,
)

#: Communication / mapping parameter base indices (CiA 301 §7.4.8).
RPDO_COMM_BASE: Final = 0x1400
RPDO_MAP_BASE: Final = 0x1600
TPDO_COMM_BASE: Final = 0x1800
TPDO_MAP_BASE: Final = 0x1A00
#: PDOs per direction this stack handles (the CiA 301 predefined connection set).
PDO_COUNT: Final = 4
#: Mapping entries per PDO (sub-indices 1..8 of the mapping parameter).
MAX_ENTRIES: Final = 8
#: Payload of a classic CAN frame, bits.
MAX_PDO_BITS: Final = 64

#: COB-ID bit 31: 1 = the PDO does not exist / is not valid (CiA 301 table 70).
COB_ID_INVALID: Final = 1 << 31
#: COB-ID bit 30: 1 = no RTR allowed on this PDO.
COB_ID_NO_RTR: Final = 1 << 30
#: COB-ID bit 29: 1 = 29-bit CAN-ID (CAN extended frame).
COB_ID_EXTENDED: Final = 1 << 29
#: CAN-ID part of an 11-bit COB-ID.
COB_ID_MASK_11: Final = 0x7FF

#: Transmission types (CiA 301 table 71).
TRANSMISSION_SYNC_ACYCLIC: Final = 0
TRANSMISSION_SYNC_MAX: Final = 240  # 1..240: every n-th SYNC
TRANSMISSION_EVENT_MANUFACTURER: Final = 254
TRANSMISSION_EVENT_PROFILE: Final = 255

#: Predefined connection set (CiA 301 §7.3.5): function codes of RPDO1..4 / TPDO1..4.
RPDO_FUNCTION_CODES: Final = (0x200, 0x300, 0x400, 0x500)
TPDO_FUNCTION_CODES: Final = (0x180, 0x280, 0x380, 0x480)


def default_rpdo_cob_id(number: int, node_id: int) -> int:
    """CAN-ID of RPDO ``number`` (1..4) in the predefined connection set."""
    return RPDO_FUNCTION_CODES[number - 1] + node_id


def default_tpdo_cob_id(number: int, node_id: int) -> int:
    """CAN-ID of TPDO ``number`` (1..4) in the predefined connection set."""
    return TPDO_FUNCTION_CODES[number - 1] + node_id


@dataclass(frozen=True)
class MappingEntry:
    """One mapped object: CiA 301 mapping value ``index << 16 | subindex << 8 | bits``."""

    index: int
    subindex: int
    bits: int

    def __post_init__(self) -> None:
        if not (0 <= self.index <= 0xFFFF and 0 <= self.subindex <= 0xFF):
            raise PdoMappingError(f"mapping 0x{self.index:X}:{self.subindex:X} out of range")
        if self.bits not in (8, 16, 32, 64):
            # Only byte-aligned objects are mapped by this stack (no bit-wise mapping).
            raise PdoMappingError(
                f"mapping 0x{self.index:04X}:{self.subindex:02X} length {self.bits} bits is "
                "not 8, 16, 32 or 64"
            )

    @property
    def raw(self) -> int:
        """The UNSIGNED32 written to a mapping sub-index."""
        return (self.index << 16) | (self.subindex << 8) | self.bits

    @classmethod
    def from_raw(cls, raw: int) -> MappingEntry:
        """Entry of a mapping UNSIGNED32."""
        return cls((raw >> 16) & 0xFFFF, (raw >> 8) & 0xFF, raw & 0xFF)

    @classmethod
    def of(cls, item: MappingEntry | tuple[int, int, int]) -> MappingEntry:
        """Accept an entry or an ``(index, subindex, bits)`` tuple."""
        return item if isinstance(item, MappingEntry) else cls(*item)


class PdoCodec:
    """A precompiled little-endian codec of one PDO mapping.

    Parameters
    ----------
    entries : sequence of MappingEntry
        The mapping, in telegram order.
    data_types : sequence of DataType
        The type of each mapped object (decides signedness and REAL32).

    Raises
    ------
    PdoMappingError
        If an entry's length does not match its type, or the PDO exceeds 64 bits.
    """

    def __init__(self, entries: Sequence[MappingEntry], data_types: Sequence[DataType]) -> None:
        if len(entries) != len(data_types):
            raise PdoMappingError(f"{len(entries)} entries but {len(data_types)} data types")
        if len(entries) > MAX_ENTRIES:
            raise PdoMappingError(f"{len(entries)} entries exceed {MAX_ENTRIES} per PDO")
        chars = []
        for entry, data_type in zip(entries, data_types, strict=True):
            bits = type_bits(data_type)
            if bits is None or bits != entry.bits:
                raise PdoMappingError(
                    f"0x{entry.index:04X}:{entry.subindex:02X} is {data_type.name} "
                    f"({bits} bits), mapped with {entry.bits} bits",
                )
            chars.append(STRUCT_CHAR[data_type])
        total = sum(e.bits for e in entries)
        if total > MAX_PDO_BITS:
            raise PdoMappingError(
                f"mapping of {total} bits exceeds {MAX_PDO_BITS}",
                AbortCode.PDO_LENGTH_EXCEEDED,
            )
        self.entries = tuple(entries)
        self.data_types = tuple(data_types)
        self.struct = struct.Struct("<" + "".join(chars))
        self.size = self.struct.size
        self.pack = self.struct.pack
        self.unpack_from = self.struct.unpack_from

    def unpack(self, data: bytes | bytearray) -> tuple[int | float, ...]:
        """Values of the first :attr:`size` bytes of ``data``.

        Raises
        ------
        struct.error
            If ``data`` is shorter than :attr:`size`.
        """
        return self.struct.unpack_from(data)

    def __repr__(self) -> str:
        items = ", ".join(f"0x{e.index:04X}:{e.subindex:02X}/{e.bits}" for e in self.entries)
        return f"PdoCodec([{items}], {self.size} bytes)"


def build_codec(
    entries: Sequence[MappingEntry | tuple[int, int, int]],
    data_type_of: Callable[[int, int], DataType],
) -> PdoCodec:
    """Codec of a mapping whose object types are looked up by ``data_type_of(index, sub)``."""
    mapped = [MappingEntry.of(e) for e in entries]
    return PdoCodec(mapped, [data_type_of(e.index, e.subindex) for e in mapped])


def cob_id_valid(cob_id: int) -> bool:
    """True when bit 31 of a PDO COB-ID is clear (the PDO exists)."""
    return not cob_id & COB_ID_INVALID


#: CAN-IDs no configurable COB-ID may use (CiA 301 §7.3.5), as inclusive ranges: NMT,
#: the NMT error control / LSS / SDO and heartbeat ranges of the predefined connection set.
RESTRICTED_CAN_IDS: tuple[tuple[int, int], ...] = (
    (0x000, 0x000), (0x001, 0x07F), (0x101, 0x180), (0x581, 0x5FF), (0x601, 0x67F),
    (0x6E0, 0x6FF), (0x701, 0x77F), (0x780, 0x7FF),
)


def restricted_can_id(can_id: int) -> bool:
    """True if the 11-bit ``can_id`` is one of the restricted CAN-IDs of CiA 301 §7.3.5."""
    return any(low <= can_id <= high for low, high in RESTRICTED_CAN_IDS)


def check_cob_id(where: str, cob_id: int) -> None:
    """Refuse a COB-ID whose CAN-ID is restricted (CiA 301 §7.3.5).

    Parameters
    ----------
    where : str
        The object written, e.g. ``"0x1005"``, for the message.
    cob_id : int
        The value written (bits 29..31 are flags).

    Raises
    ------
    drivers.od.ValueRangeError
        If the CAN-ID is restricted (SDO abort 0x06090030).
    """
    can_id = can_id_of(cob_id)
    if restricted_can_id(can_id):
        raise ValueRangeError(
            f"{where} = 0x{cob_id:08X}: CAN-ID 0x{can_id:03X} is restricted (CiA 301 §7.3.5)"
        )


def can_id_of(cob_id: int) -> int:
    """The 11-bit CAN-ID of a COB-ID (bits 29..31 stripped)."""
    return cob_id & COB_ID_MASK_11
