"""Drive-side CANopen object dictionary, built from a CiA 306 EDS file.

The EDS (e.g. ``drivers/eds/servo_drive.eds``) is the single source of truth: every object,
its data type, access right, limits and default value come from it. This module parses the
EDS itself (with :mod:`configparser`, so REAL32 limits are kept, which canopen's importer
drops) and keeps the values with typed codecs, access checks, range checks and write hooks.
The SDO server (:mod:`drivers.sdo`) and the PDO code (:mod:`drivers.pdo`) work on it.

Vendor EDS files load as well: the parser is tolerant where CiA 306 allows (a missing
DefaultValue, a file in Windows-1252, hex limits, objects of types this stack does not model)
and warns with an :class:`~drivers.errors.EdsWarning` subclass naming the file, the section
and what it assumed. It raises :class:`EdsError` only for a broken file structure and for PDO
parameter objects whose definition contradicts itself. :func:`parse_eds` gives the rules.

Every refused access raises an :class:`OdAccessError` subclass that carries the CiA 301
SDO abort code (CiA 301 §7.2.4.3.17, table 22), so the SDO server can answer with it.
"""

from __future__ import annotations

import configparser
import enum
import math
import re
import struct
import warnings
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from drivers.errors import EdsWarning

# The errors live in drivers.od_errors (mypyc compiles this module, not them); re-exported.
from drivers.od_errors import AbortCode as AbortCode  # noqa: PLC0414 - re-exported
from drivers.od_errors import DeviceStateError as DeviceStateError  # noqa: PLC0414 - re-exported
from drivers.od_errors import EdsEncodingWarning as EdsEncodingWarning  # noqa: PLC0414 - re-exported
from drivers.od_errors import EdsError as EdsError  # noqa: PLC0414 - re-exported
from drivers.od_errors import EdsObjectWarning as EdsObjectWarning  # noqa: PLC0414 - re-exported
from drivers.od_errors import EdsUnsetWarning as EdsUnsetWarning  # noqa: PLC0414 - re-exported
from drivers.od_errors import EdsValueWarning as EdsValueWarning  # noqa: PLC0414 - re-exported
from drivers.od_errors import LengthMismatchError as LengthMismatchError  # noqa: PLC0414 - re-exported
from drivers.od_errors import ObjectNotFoundError as ObjectNotFoundError  # noqa: PLC0414 - re-exported
from drivers.od_errors import OdAccessError as OdAccessError  # noqa: PLC0414 - re-exported
from drivers.od_errors import PdoMappingError as PdoMappingError  # noqa: PLC0414 - re-exported
from drivers.od_errors import ReadOnlyError as ReadOnlyError  # noqa: PLC0414 - re-exported
from drivers.od_errors import SubindexNotFoundError as SubindexNotFoundError  # noqa: PLC0414 - re-exported
from drivers.od_errors import ValueRangeError as ValueRangeError  # noqa: PLC0414 - re-exported
from drivers.od_errors import WriteOnlyError as WriteOnlyError  # noqa: PLC0414 - re-exported

#: The drive's EDS shipped with the package.
# (found through the package, not this module's file: compiled, it lives in a cache folder)
SERVO_DRIVE_EDS = Path(str(resources.files("drivers") / "eds" / "servo_drive.eds"))

Value = int | float | str | bytes


class DataType(enum.IntEnum):
    """CiA 301 static data types (object index = code)."""

    BOOLEAN = 0x01
    INTEGER8 = 0x02
    INTEGER16 = 0x03
    INTEGER32 = 0x04
    UNSIGNED8 = 0x05
    UNSIGNED16 = 0x06
    UNSIGNED32 = 0x07
    REAL32 = 0x08
    VISIBLE_STRING = 0x09
    OCTET_STRING = 0x0A
    UNICODE_STRING = 0x0B
    DOMAIN = 0x0F
    REAL64 = 0x11
    INTEGER64 = 0x15
    UNSIGNED64 = 0x1B


#: struct format character (little endian) of each fixed-size type.
STRUCT_CHAR: dict[DataType, str] = {
    DataType.BOOLEAN: "?",
    DataType.INTEGER8: "b",
    DataType.INTEGER16: "h",
    DataType.INTEGER32: "i",
    DataType.INTEGER64: "q",
    DataType.UNSIGNED8: "B",
    DataType.UNSIGNED16: "H",
    DataType.UNSIGNED32: "I",
    DataType.UNSIGNED64: "Q",
    DataType.REAL32: "f",
    DataType.REAL64: "d",
}
_INT_BOUNDS: dict[DataType, tuple[int, int]] = {
    DataType.BOOLEAN: (0, 1),
    DataType.INTEGER8: (-(1 << 7), (1 << 7) - 1),
    DataType.INTEGER16: (-(1 << 15), (1 << 15) - 1),
    DataType.INTEGER32: (-(1 << 31), (1 << 31) - 1),
    DataType.INTEGER64: (-(1 << 63), (1 << 63) - 1),
    DataType.UNSIGNED8: (0, (1 << 8) - 1),
    DataType.UNSIGNED16: (0, (1 << 16) - 1),
    DataType.UNSIGNED32: (0, (1 << 32) - 1),
    DataType.UNSIGNED64: (0, (1 << 64) - 1),
}
_FLOATS = frozenset({DataType.REAL32, DataType.REAL64})
_STRINGS = frozenset({DataType.VISIBLE_STRING, DataType.UNICODE_STRING})
_READABLE = frozenset({"ro", "rw", "rwr", "rww", "const"})
_WRITABLE = frozenset({"rw", "wo", "rwr", "rww"})


def type_bits(data_type: DataType) -> int | None:
    """Size of a fixed-size type in bits, None for strings and domains."""
    char = STRUCT_CHAR.get(data_type)
    return None if char is None else 8 * struct.calcsize("<" + char)


@dataclass(eq=False)
class OdEntry:
    """One object (VAR) or sub-object, with its current value.

    Attributes
    ----------
    index, subindex : int
        Address.
    name : str
        ParameterName from the EDS.
    data_type : DataType
        CiA 301 type.
    access : str
        ``ro``, ``wo``, ``rw``, ``rwr``, ``rww`` or ``const``.
    default : int | float | str | bytes
        DefaultValue from the EDS ($NODEID resolved).
    low, high : int | float | None
        LowLimit / HighLimit from the EDS.
    pdo_mappable : bool
        PDOMapping=1 in the EDS.
    value : int | float | str | bytes
        Current value.
    unset : bool
        True when the EDS gives no usable DefaultValue: the drive's own value is unknown.
        :attr:`default` then holds the stand-in of :func:`parse_eds` (the type's zero, or the
        limit nearest to it).
    """

    index: int
    subindex: int
    name: str
    data_type: DataType
    access: str
    default: Value
    low: int | float | None = None
    high: int | float | None = None
    pdo_mappable: bool = False
    value: Value = 0
    unset: bool = False
    codec: struct.Struct | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        char = STRUCT_CHAR.get(self.data_type)
        self.codec = None if char is None else struct.Struct("<" + char)

    @property
    def bits(self) -> int | None:
        """Size in bits for fixed-size types."""
        return None if self.codec is None else 8 * self.codec.size

    @property
    def readable(self) -> bool:
        """Readable by SDO."""
        return self.access in _READABLE

    @property
    def writable(self) -> bool:
        """Writable by SDO."""
        return self.access in _WRITABLE

    def where(self) -> str:
        """``0xIIII:SS (name)`` for messages."""
        return f"0x{self.index:04X}:{self.subindex:02X} ({self.name})"

    def check(self, value: Value) -> Value:
        """Validate ``value`` against type and limits; return it normalised (REAL32 rounded
        to single precision).

        Raises
        ------
        ValueRangeError
            If the value is of the wrong kind, not finite, or outside the type or EDS limits.
        """
        dt = self.data_type
        if dt in _INT_BOUNDS:
            if isinstance(value, bool):
                value = int(value)
            if not isinstance(value, int):
                raise ValueRangeError(f"{self.where()}: {value!r} is not an integer")
            lo, hi = _INT_BOUNDS[dt]
            if not lo <= value <= hi:
                raise ValueRangeError(
                    f"{self.where()}: {value} is outside the {dt.name} range {lo}..{hi}"
                )
        elif dt in _FLOATS:
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueRangeError(f"{self.where()}: {value!r} is not a number")
            value = float(value)
            if not math.isfinite(value):
                raise ValueRangeError(f"{self.where()}: {value!r} is not finite")
            if dt is DataType.REAL32:
                try:
                    value = struct.unpack("<f", struct.pack("<f", value))[0]
                except OverflowError as err:
                    raise ValueRangeError(
                        f"{self.where()}: {value!r} is outside the REAL32 range"
                    ) from err
        elif dt in _STRINGS:
            if not isinstance(value, str):
                raise ValueRangeError(f"{self.where()}: {value!r} is not a string")
            return value
        else:
            if not isinstance(value, (bytes, bytearray)):
                raise ValueRangeError(f"{self.where()}: {value!r} is not bytes")
            return bytes(value)
        assert isinstance(value, (int, float))
        if self.low is not None and value < self.low:
            raise ValueRangeError(
                f"{self.where()}: {value} is below the low limit {self.low}",
                AbortCode.VALUE_TOO_LOW,
            )
        if self.high is not None and value > self.high:
            raise ValueRangeError(
                f"{self.where()}: {value} is above the high limit {self.high}",
                AbortCode.VALUE_TOO_HIGH,
            )
        return value

    def encode(self, value: Value) -> bytes:
        """Bytes of ``value`` as sent by SDO (little endian)."""
        if self.codec is not None:
            return self.codec.pack(value)
        if isinstance(value, str):
            return value.encode("utf-16-le" if self.data_type is DataType.UNICODE_STRING else
                                "latin-1")
        return bytes(value)  # type: ignore[arg-type]

    def decode(self, data: bytes) -> Value:
        """Value of SDO bytes.

        Raises
        ------
        LengthMismatchError
            If ``data`` does not have the type's size.
        """
        if self.codec is not None:
            if len(data) != self.codec.size:
                raise LengthMismatchError(
                    f"{self.where()}: {len(data)} bytes given, {self.data_type.name} has "
                    f"{self.codec.size}"
                )
            return self.codec.unpack(data)[0]
        if self.data_type is DataType.VISIBLE_STRING:
            return data.decode("latin-1")
        if self.data_type is DataType.UNICODE_STRING:
            return data.decode("utf-16-le")
        return bytes(data)


@dataclass
class OdObject:
    """One index: a VAR (only sub-index 0) or an ARRAY/RECORD of sub-objects."""

    index: int
    name: str
    object_type: int  # 7 VAR (2 DOMAIN), 8 ARRAY, 9 RECORD (CiA 306)
    subs: dict[int, OdEntry] = field(default_factory=dict)


Validator = Callable[[OdEntry, Value], None]
Listener = Callable[[OdEntry, Value], None]

# ------------------------------------------------------------------------------ EDS reading

#: CiA 301 object codes (the ObjectType key of CiA 306).
_NULL, _DOMAIN, _DEFTYPE, _DEFSTRUCT, _VAR, _ARRAY, _RECORD = 0x0, 0x2, 0x5, 0x6, 0x7, 0x8, 0x9
#: PDO communication and mapping parameters (CiA 301): read strictly.
_PDO_FIRST, _PDO_LAST = 0x1400, 0x1BFF
_MAPPING_RANGES = ((0x1600, 0x17FF), (0x1A00, 0x1BFF))
#: A mapping parameter maps at most 64 objects (CiA 301); a classic CAN frame has 64 bits.
_MAX_MAPPED = 64
_FRAME_BITS = 64
#: Indices a mapping may use as dummy entries (CiA 301: the static data types 0x0001..0x0007).
_DUMMY_INDICES = range(0x0001, 0x0008)
#: CiA 301 static data types this object dictionary has no codec for.
_UNMODELLED_TYPES = {
    0x0C: "TIME_OF_DAY", 0x0D: "TIME_DIFFERENCE", 0x10: "INTEGER24", 0x12: "INTEGER40",
    0x13: "INTEGER48", 0x14: "INTEGER56", 0x16: "UNSIGNED24", 0x18: "UNSIGNED40",
    0x19: "UNSIGNED48", 0x1A: "UNSIGNED56",
}
_BYTES = frozenset({DataType.OCTET_STRING, DataType.DOMAIN})
#: AccessType spellings of some tools that are not CiA 306, and what they are taken as.
_SHORT_ACCESS = {"r": "ro", "w": "wo"}
#: A REAL in hex is its IEEE 754 bit pattern, as lely's DCF tools read REAL values.
_REAL_BITS = {DataType.REAL32: ("<I", "<f", 8), DataType.REAL64: ("<Q", "<d", 16)}
_HEX = re.compile(r"0X[0-9A-F]+", re.IGNORECASE)
_OBJECT_LISTS = ("MandatoryObjects", "OptionalObjects", "ManufacturerObjects")
_SECTION = re.compile(r"([0-9A-F]{4})(?:SUB([0-9A-F]+))?", re.IGNORECASE)
#: The CiA 306 sections besides the object sections (lower case).
_EDS_SECTIONS = frozenset({"fileinfo", "deviceinfo", "dummyusage", "comments",
                           "mandatoryobjects", "optionalobjects", "manufacturerobjects",
                           "devicecomissioning", "devicecommissioning"})
_INT_LITERAL = re.compile(r"([+-]?)(?:0X([0-9A-F]+)|(0[0-7]+)|([0-9]+))", re.IGNORECASE)
_NODEID = re.compile(r"\+?\$NODEID\+?", re.IGNORECASE)
_REAL32_MAX = struct.unpack("<f", b"\xff\xff\x7f\x7f")[0]
#: The largest finite REAL32 (about 3.4028235e38): what a REAL32 object holds.
REAL32_MAX: float = _REAL32_MAX
_REAL32_TINY = struct.unpack("<f", b"\x01\x00\x00\x00")[0]


def _eds_like_section(name: str) -> bool:
    """``name`` is an object section (``1018sub1``) or a CiA 306 section (``FileInfo``)."""
    return _SECTION.fullmatch(name) is not None or name.lower() in _EDS_SECTIONS


def _parse_int(text: str, data_type: DataType, node_id: int) -> tuple[int, int | None, bool]:
    """Read a CiA 306 integer of ``data_type``.

    ``0x`` is hex, a leading ``0`` octal, anything else decimal; ``$NODEID`` adds ``node_id``.
    A hex literal of a signed type is its two's-complement bit pattern (INTEGER8 ``0xFF`` is
    -1).

    Returns
    -------
    value : int
        The number.
    plain : int or None
        The hex literal read as a plain number, when that differs from ``value``.
    octal : bool
        True when a leading 0 made the literal octal and the decimal reading differs.

    Raises
    ------
    ValueError
        If ``text`` is not an integer.
    """
    compact = re.sub(r"\s+", "", text)
    offset = 0
    if "$NODEID" in compact.upper():
        compact = _NODEID.sub("", compact)
        offset = node_id
    if data_type is DataType.BOOLEAN and compact.upper() in ("TRUE", "FALSE"):
        return int(compact.upper() == "TRUE"), None, False
    if not compact and offset:
        return offset, None, False
    match = _INT_LITERAL.fullmatch(compact)
    if match is None:
        raise ValueError(f"{text.strip()!r} is not an integer")
    sign, hex_digits, octal_digits, decimal_digits = match.groups()
    octal = False
    if hex_digits is not None:
        number = int(hex_digits, 16)
    elif octal_digits is not None:
        number = int(octal_digits, 8)
        octal = number != int(octal_digits, 10)
    else:
        number = int(decimal_digits)
    number = (-number if sign == "-" else number) + offset
    bits = type_bits(data_type)
    lowest, _ = _INT_BOUNDS[data_type]
    if (hex_digits is not None and not sign and lowest < 0 and bits is not None
            and 1 << (bits - 1) <= number < 1 << bits):
        return number - (1 << bits), number, octal
    return number, None, octal


def _real32_within(limit: float, up: bool) -> float:
    """The REAL32 value nearest to ``limit`` on its inner side (``>= limit`` when ``up``)."""
    value: float = struct.unpack("<f", struct.pack("<f", limit))[0]
    if value == limit or (value > limit) == up:
        return value
    if value == 0.0:
        return math.copysign(_REAL32_TINY, limit)
    (bits,) = struct.unpack("<I", struct.pack("<f", value))
    bits += 1 if (value > 0) == up else -1
    result: float = struct.unpack("<f", struct.pack("<I", bits))[0]
    return result


def _stand_in(entry: OdEntry) -> tuple[Value, str]:
    """The value an unset entry holds, and why: the type's zero when the limits allow it,
    else the limit nearest to zero."""
    dt = entry.data_type
    if dt in _STRINGS:
        return "", "the empty string"
    if dt in _BYTES:
        return b"", "no bytes"
    low, high = entry.low, entry.high
    if low is not None and low > 0:
        return (_real32_within(low, True) if dt is DataType.REAL32 else low), "its LowLimit"
    if high is not None and high < 0:
        return (_real32_within(high, False) if dt is DataType.REAL32 else high), "its HighLimit"
    return (0.0 if dt in _FLOATS else 0), "the type's zero"


class _EdsReader:
    """One reading of one EDS file; :func:`parse_eds` gives the rules."""

    def __init__(self, path: Path, node_id: int) -> None:
        self.path = path
        self.name = path.name
        self.node_id = node_id
        self.eds = configparser.RawConfigParser(inline_comment_prefixes=(";",), strict=True)
        self.sections: dict[int, str] = {}
        self.left_out: set[tuple[int, int]] = set()
        self.type_definitions: set[int] = set()

    @staticmethod
    def warn(category: type[EdsWarning], message: str) -> None:
        warnings.warn(message, category, stacklevel=3)

    # ------------------------------------------------------------------ file and sections

    def load(self) -> None:
        raw = self.path.read_bytes()
        try:
            text = raw.decode("utf-8-sig")
        except UnicodeDecodeError as err:
            line = raw.count(b"\n", 0, err.start) + 1
            try:
                text, codec = raw.decode("cp1252"), "Windows-1252 (cp1252)"
            except UnicodeDecodeError:  # 0x81, 0x8D, 0x8F, 0x90, 0x9D are not cp1252
                text, codec = raw.decode("latin-1"), "ISO 8859-1 (Latin-1)"
            self.warn(
                EdsEncodingWarning,
                f"{self.name}: not UTF-8 (byte 0x{raw[err.start]:02X} on line {line}); "
                f"read as {codec}",
            )
        # The messages name lines, never their text: a file that is no EDS (a wrong path)
        # may hold anything, and its contents are not echoed.
        problem = self._parse_problem(text)
        if problem is not None:  # raised here, outside the handler: no chained parser error
            raise EdsError(problem)

    def _parse_problem(self, text: str) -> str | None:
        """Parse ``text`` into :attr:`eds`; what is wrong with it, or None."""
        try:
            self.eds.read_string(text, source=self.name)
        except configparser.DuplicateSectionError as err:
            if not _eds_like_section(err.section):
                return f"{self.name}: not an EDS file: a section appears twice (line {err.lineno})"
            return f"{self.name}: section [{err.section}] appears twice (line {err.lineno})"
        except configparser.DuplicateOptionError as err:
            if not _eds_like_section(err.section):
                return (f"{self.name}: not an EDS file: a key appears twice in one section "
                        f"(line {err.lineno})")
            return (f"{self.name} [{err.section}]: key {err.option} appears twice "
                    f"(line {err.lineno})")
        except configparser.MissingSectionHeaderError as err:
            return (f"{self.name}: not an EDS file: line {err.lineno} comes before any "
                    "[section] header (an EDS begins with [FileInfo], [DeviceInfo] or "
                    "[MandatoryObjects])")
        except configparser.ParsingError as err:
            lines = [n for n, _ in err.errors]
            more = f" (and {len(lines) - 1} more)" if len(lines) > 1 else ""
            return (f"{self.name}: not an EDS file: line {lines[0]} is neither a [section] "
                    f"header nor a key=value line{more}")
        except configparser.Error as err:
            return f"{self.name}: not an EDS file ({type(err).__name__})"
        return None

    def read(self) -> dict[int, OdObject]:
        self.load()
        subs: dict[tuple[int, int], str] = {}
        for section in self.eds.sections():
            match = _SECTION.fullmatch(section)
            if match is None:
                continue
            index = int(match.group(1), 16)
            if match.group(2) is None:
                if index in self.sections:
                    raise EdsError(
                        f"{self.name}: [{self.sections[index]}] and [{section}] both define "
                        f"0x{index:04X}"
                    )
                self.sections[index] = section
                continue
            sub = int(match.group(2), 16)
            if sub > 0xFF:
                raise EdsError(f"{self.name} [{section}]: sub-index 0x{sub:X} is above 0xFF")
            if (index, sub) in subs:
                raise EdsError(
                    f"{self.name}: [{subs[index, sub]}] and [{section}] both define "
                    f"0x{index:04X}:{sub:02X}"
                )
            subs[index, sub] = section
        if not self.sections and not subs:
            raise EdsError(f"{self.name}: no object sections ([1000], [1018sub1], ...)")
        objects: dict[int, OdObject] = {}
        for index, section in self.sections.items():
            obj = self.object(index, section)
            if obj is not None:
                objects[index] = obj
        for (index, sub), section in subs.items():
            if index in self.type_definitions or (index, 0) in self.left_out:
                continue
            where = f"{self.name} [{section}]"
            obj = objects.get(index)
            if obj is None:
                if _PDO_FIRST <= index <= _PDO_LAST:
                    raise EdsError(f"{where}: there is no [{index:04X}] section")
                self.warn(
                    EdsObjectWarning,
                    f"{where}: there is no [{index:04X}] section; sub-object left out",
                )
                self.left_out.add((index, sub))
            elif obj.object_type not in (_ARRAY, _RECORD):
                self.warn(
                    EdsObjectWarning,
                    f"{where}: 0x{index:04X} is a VAR, which has no sub-objects; section ignored",
                )
            else:
                entry = self.entry(self.eds[section], section, where, index, sub, "sub-object")
                if entry is not None:
                    obj.subs[sub] = entry
        self.check_lists()
        self.check_pdos(objects)
        return objects

    def section_named(self, name: str) -> str | None:
        lowered = name.lower()
        return next((s for s in self.eds.sections() if s.lower() == lowered), None)

    # ------------------------------------------------------------------ objects

    def object(self, index: int, section: str) -> OdObject | None:
        where = f"{self.name} [{section}]"
        sec = self.eds[section]
        text = sec.get("ObjectType")
        code = _VAR
        if text is not None and text.strip():
            try:
                code = self.code(text, where, "ObjectType")
            except ValueError as err:
                raise EdsError(f"{where}: ObjectType {text.strip()!r} is not a number") from err
        if code in (_NULL, _DEFTYPE, _DEFSTRUCT):  # type definitions, not values
            self.type_definitions.add(index)
            return None
        if code not in (_DOMAIN, _VAR, _ARRAY, _RECORD):
            raise EdsError(f"{where}: ObjectType 0x{code:X} is not a CiA 301 object code")
        if code in (_ARRAY, _RECORD):
            obj = OdObject(index, self.name_of(sec, where, section), code)
            self.compact(obj, sec, section, where)
            return obj
        implied = DataType.DOMAIN if code == _DOMAIN else None
        entry = self.entry(sec, section, where, index, 0, "object", implied=implied)
        if entry is None:
            return None
        return OdObject(index, entry.name, code, {0: entry})

    def compact(self, obj: OdObject, sec: Mapping[str, str], section: str, where: str) -> None:
        """Sub-objects of a ``CompactSubObj`` array: all defined by the array's section."""
        text = sec.get("CompactSubObj")
        if text is None or not text.strip():
            return
        try:
            count = self.code(text, where, "CompactSubObj")
        except ValueError as err:
            raise EdsError(f"{where}: CompactSubObj {text.strip()!r} is not a number") from err
        if count == 0:
            return
        if not 1 <= count <= 0xFE:
            raise EdsError(f"{where}: CompactSubObj {count} is not 1..254")
        names_section = self.section_named(f"{section}Name")
        names = self.eds[names_section] if names_section is not None else {}
        obj.subs[0] = OdEntry(
            obj.index, 0, "Number of entries", DataType.UNSIGNED8, "ro", count, value=count
        )
        for sub in range(1, count + 1):
            name = names.get(str(sub)) or f"{obj.name}{sub}"
            entry = self.entry(
                sec, section, f"{where} (sub-index {sub})", obj.index, sub, "sub-object", name=name
            )
            if entry is not None:
                obj.subs[sub] = entry

    def name_of(self, sec: Mapping[str, str], where: str, fallback: str) -> str:
        name = sec.get("ParameterName")
        if name is None or not name.strip():
            self.warn(EdsObjectWarning, f"{where}: no ParameterName; named {fallback!r}")
            return fallback
        return name

    def entry(
        self,
        sec: Mapping[str, str],
        section: str,
        where: str,
        index: int,
        sub: int,
        kind: str,
        *,
        name: str | None = None,
        implied: DataType | None = None,
    ) -> OdEntry | None:
        """One VAR or sub-object; None (warned) when its definition is unusable."""
        strict = _PDO_FIRST <= index <= _PDO_LAST
        data_type = self.data_type(sec, where, implied)
        access = (sec.get("AccessType") or "").strip().lower()
        if access in _SHORT_ACCESS:
            self.warn(EdsValueWarning, f"{where}: AccessType {access!r} is not CiA 306; taken "
                      f"as {_SHORT_ACCESS[access]!r}")
            access = _SHORT_ACCESS[access]
        if isinstance(data_type, str) or access not in _READABLE | _WRITABLE:
            reason = (data_type if isinstance(data_type, str) else
                      f"unknown AccessType {access!r}" if access else "no AccessType")
            if strict:
                raise EdsError(f"{where}: {reason}")
            self.warn(EdsObjectWarning, f"{where}: {reason}; {kind} left out")
            self.left_out.add((index, sub))
            return None
        if name is None:
            name = self.name_of(sec, where, section)
        pdo = self.pdo_mapping(sec, where)
        default, problem, category = self.default(sec, where, data_type)
        low, high = self.limits(sec, where, data_type, default)
        entry = OdEntry(index, sub, name, data_type, access, 0, low, high, pdo)
        if default is not None:
            try:
                # Normalises REAL32 defaults to single precision, as an SDO read-back returns.
                entry.default = entry.check(default)
            except ValueRangeError as err:
                if strict:
                    raise EdsError(f"{where}: DefaultValue {default!r} is invalid: {err}") from err
                text = (sec.get("DefaultValue") or "").strip()
                reason = err.message.removeprefix(f"{entry.where()}: ")
                problem = f"DefaultValue {text} is invalid ({reason})"
                category = EdsValueWarning
        if problem is not None:
            if strict and category is EdsValueWarning:
                raise EdsError(f"{where}: {problem}")
            entry.unset = True
            entry.default, held = _stand_in(entry)
            self.warn(
                category,
                f"{where}: {problem}; taken as unset (the drive's own value), held as "
                f"{entry.default!r} ({held})",
            )
        if data_type is DataType.VISIBLE_STRING and isinstance(entry.default, str):
            carried = entry.default.encode("latin-1", "replace").decode("latin-1")
            if carried != entry.default:
                self.warn(
                    EdsValueWarning,
                    f"{where}: DefaultValue {entry.default!r} has characters a VISIBLE_STRING "
                    f"cannot carry; held as {carried!r}",
                )
                entry.default = carried
        entry.value = entry.default
        return entry

    # ------------------------------------------------------------------ keys

    def code(self, text: str, where: str, key: str) -> int:
        """A DataType, ObjectType or other plain unsigned number."""
        value, _, octal = _parse_int(text, DataType.UNSIGNED32, 0)
        if octal:
            self.warn(EdsValueWarning, f"{where}: {key} {text.strip()!r} has a leading 0 and "
                      f"is read as octal {value}, as in C")
        return value

    def data_type(
        self, sec: Mapping[str, str], where: str, implied: DataType | None
    ) -> DataType | str:
        """The DataType, or why there is none usable."""
        text = sec.get("DataType")
        if text is None or not text.strip():
            return implied if implied is not None else "no DataType"
        try:
            code = self.code(text, where, "DataType")
        except ValueError:
            return f"DataType {text.strip()!r} is not a number"
        try:
            return DataType(code)
        except ValueError:
            known = _UNMODELLED_TYPES.get(code)
            if known is not None:
                return f"DataType 0x{code:04X} ({known}) has no codec in this object dictionary"
            return f"DataType 0x{code:04X} is not a CiA 301 static data type"

    def pdo_mapping(self, sec: Mapping[str, str], where: str) -> bool:
        text = sec.get("PDOMapping")
        if text is None or not text.strip():
            return False
        try:
            value = self.code(text, where, "PDOMapping")
        except ValueError:
            value = -1
        if value in (0, 1):
            return bool(value)
        self.warn(EdsValueWarning,
                  f"{where}: PDOMapping {text.strip()!r} is not 0 or 1; taken as 0 (not mappable)")
        return False

    def value(
        self, text: str, data_type: DataType, where: str, key: str
    ) -> tuple[Value, int | None]:
        """A DefaultValue or limit of ``data_type``, and the plain reading of a signed hex
        literal (see :func:`_parse_int`).

        Raises
        ------
        ValueError
            If ``text`` does not parse; the message quotes it.
        """
        if data_type in _STRINGS:
            return text, None
        if data_type in _BYTES:
            digits = text[2:] if text[:2].lower() == "0x" else text
            try:
                return bytes.fromhex(digits), None
            except ValueError as err:
                raise ValueError(f"{text!r} is not a hex byte string") from err
        if data_type in _FLOATS:
            if _HEX.fullmatch(text) and len(text) - 2 <= _REAL_BITS[data_type][2]:
                int_format, real_format, _ = _REAL_BITS[data_type]
                raw = struct.pack(int_format, int(text, 16))
                number = struct.unpack(real_format, raw)[0]
                self.warn(EdsValueWarning, f"{where}: {key} {text} is read as the IEEE 754 bit "
                          f"pattern of the {data_type.name} {number!r}")
                if not math.isfinite(number):
                    raise ValueError(f"{text!r} is not finite")
                return number, None
            try:
                number = float(text)
            except ValueError as err:
                raise ValueError(f"{text!r} is not a number") from err
            if not math.isfinite(number):
                raise ValueError(f"{text!r} is not finite")
            return number, None
        integer, plain, octal = _parse_int(text, data_type, self.node_id)
        if octal:
            self.warn(EdsValueWarning, f"{where}: {key} {text!r} has a leading 0 and is read "
                      f"as octal {integer}, as in C")
        return integer, plain

    def default(
        self, sec: Mapping[str, str], where: str, data_type: DataType
    ) -> tuple[Value | None, str | None, type[EdsWarning]]:
        """The DefaultValue, or None with the problem and the category of its warning."""
        text = sec.get("DefaultValue")
        if text is None:
            return None, "no DefaultValue", EdsUnsetWarning
        text = text.strip()
        if not text:
            if data_type in _STRINGS:
                return "", None, EdsUnsetWarning
            if data_type in _BYTES:
                return b"", None, EdsUnsetWarning
            return None, "empty DefaultValue", EdsUnsetWarning
        try:
            return self.value(text, data_type, where, "DefaultValue")[0], None, EdsUnsetWarning
        except ValueError as err:
            return None, f"DefaultValue {err}", EdsValueWarning

    def limits(
        self, sec: Mapping[str, str], where: str, data_type: DataType, default: Value | None
    ) -> tuple[int | float | None, int | float | None]:
        """LowLimit and HighLimit, resolved against each other and the default."""
        texts: dict[str, str] = {}
        canonical: dict[str, int | float] = {}
        plain: dict[str, int] = {}
        for key in ("LowLimit", "HighLimit"):
            text = sec.get(key)
            if text is None or not text.strip():
                continue
            text = text.strip()
            if data_type not in _INT_BOUNDS and data_type not in _FLOATS:
                self.warn(EdsValueWarning, f"{where}: {key} on a {data_type.name} object; ignored")
                continue
            try:
                value, alternative = self.value(text, data_type, where, key)
            except ValueError as err:
                self.warn(EdsValueWarning, f"{where}: {key} {err}; ignored")
                continue
            assert isinstance(value, (int, float))
            texts[key], canonical[key] = text, value
            if alternative is not None:
                plain[key] = alternative
        if not canonical:
            return None, None
        lowest: int | float
        highest: int | float
        if data_type in _INT_BOUNDS:
            lowest, highest = _INT_BOUNDS[data_type]
        elif data_type is DataType.REAL32:
            lowest, highest = -_REAL32_MAX, _REAL32_MAX
        else:
            lowest, highest = -math.inf, math.inf
        number = (default if isinstance(default, (int, float)) and not isinstance(default, bool)
                  and lowest <= default <= highest else None)

        def contradiction(limits: dict[str, int | float]) -> str | None:
            low, high = limits.get("LowLimit"), limits.get("HighLimit")
            if low is not None and high is not None and low > high:
                return f"the LowLimit {low} is above the HighLimit {high}"
            if number is not None and low is not None and number < low:
                return f"the DefaultValue {number} is below the LowLimit {low}"
            if number is not None and high is not None and number > high:
                return f"the DefaultValue {number} is above the HighLimit {high}"
            return None

        limits = dict(canonical)
        explained: set[str] = set()
        why = contradiction(limits)
        if why is not None and plain:
            as_plain = {**canonical, **plain}
            if contradiction(as_plain) is None:
                for key, value in plain.items():
                    capped = min(max(value, lowest), highest)
                    cap = "" if capped == value else (
                        f", capped at {capped} (the {data_type.name} "
                        f"{'maximum' if capped == highest else 'minimum'})")
                    self.warn(
                        EdsValueWarning,
                        f"{where}: {key} {texts[key]} read as the plain number {value}{cap}: as "
                        f"a two's-complement bit pattern it is {canonical[key]}, and then {why}",
                    )
                    explained.add(key)
                limits = as_plain
        for key, limit in limits.items():
            capped = min(max(limit, lowest), highest)
            if capped != limit:
                if key not in explained:
                    self.warn(
                        EdsValueWarning,
                        f"{where}: {key} {texts[key]} is outside the {data_type.name} range "
                        f"{lowest}..{highest}; capped at {capped}",
                    )
                limits[key] = capped
        low, high = limits.get("LowLimit"), limits.get("HighLimit")
        if low is not None and high is not None and low > high:
            self.warn(
                EdsValueWarning,
                f"{where}: LowLimit {texts['LowLimit']} is above HighLimit {texts['HighLimit']}; "
                f"both ignored (the {data_type.name} range applies)",
            )
            return None, None
        return low, high

    # ------------------------------------------------------------------ file-wide checks

    def check_lists(self) -> None:
        """Every object listed in [MandatoryObjects], [OptionalObjects] and
        [ManufacturerObjects] has a section."""
        for list_name in _OBJECT_LISTS:
            section = self.section_named(list_name)
            if section is None:
                continue
            for key, text in self.eds.items(section):
                if key == "supportedobjects":
                    continue
                where = f"{self.name} [{section}]"
                try:
                    index = self.code(text, where, key)
                except ValueError:
                    self.warn(EdsObjectWarning,
                              f"{where}: {key}={text!r} is not an object index; ignored")
                    continue
                if index not in self.sections:
                    self.warn(
                        EdsObjectWarning,
                        f"{where}: 0x{index:04X} is listed but there is no [{index:04X}] "
                        "section; it is not in the object dictionary",
                    )

    def check_pdos(self, objects: dict[int, OdObject]) -> None:
        """The PDO parameter objects are complete and their default mappings well-formed."""
        for index, obj in objects.items():
            if not _PDO_FIRST <= index <= _PDO_LAST:
                continue
            where = f"{self.name} [{self.sections[index]}]"
            is_mapping = any(first <= index <= last for first, last in _MAPPING_RANGES)
            kind = "mapping" if is_mapping else "communication"
            if obj.object_type not in (_ARRAY, _RECORD):
                raise EdsError(
                    f"{where}: a PDO {kind} parameter must be an ARRAY or a RECORD, not "
                    f"ObjectType 0x{obj.object_type:X}"
                )
            needed = ({0: ("number of mapped objects", DataType.UNSIGNED8)} if is_mapping else {
                0: ("highest sub-index", DataType.UNSIGNED8),
                1: ("COB-ID", DataType.UNSIGNED32),
                2: ("transmission type", DataType.UNSIGNED8),
            })
            for sub, (role, data_type) in needed.items():
                entry = obj.subs.get(sub)
                if entry is None:
                    raise EdsError(f"{where}: no sub-index {sub} ({role})")
                if entry.data_type is not data_type:
                    raise EdsError(
                        f"{where}: sub-index {sub} ({role}) is {entry.data_type.name}, "
                        f"not {data_type.name}"
                    )
            if is_mapping:
                self.check_mapping(obj, where, objects)

    def check_mapping(self, obj: OdObject, where: str, objects: dict[int, OdObject]) -> None:
        for sub, entry in obj.subs.items():
            if sub and entry.data_type is not DataType.UNSIGNED32:
                raise EdsError(
                    f"{where}: mapping entry {sub} is {entry.data_type.name}, not UNSIGNED32"
                )
        count = int(obj.subs[0].default)
        if count > _MAX_MAPPED:
            raise EdsError(f"{where}: sub-index 0 maps {count} objects by default; CiA 301 "
                           f"allows {_MAX_MAPPED}")
        total = 0
        for sub in range(1, count + 1):
            mapped = obj.subs.get(sub)
            if mapped is None or mapped.unset:
                raise EdsError(
                    f"{where}: sub-index 0 maps {count} objects by default, but mapping entry "
                    f"{sub} {'is missing' if mapped is None else 'has no DefaultValue'}"
                )
            raw = int(mapped.default)
            index, subindex, bits = raw >> 16, (raw >> 8) & 0xFF, raw & 0xFF
            label = f"mapping entry {sub} (0x{raw:08X})"
            if not 1 <= bits <= _FRAME_BITS:
                raise EdsError(f"{where}: {label}: a length of {bits} bits is not 1..64")
            total += bits
            if index in _DUMMY_INDICES:
                data_type = DataType(index)
                size = type_bits(data_type)
            elif index in objects and subindex in objects[index].subs:
                target = objects[index].subs[subindex]
                data_type, size = target.data_type, target.bits
            elif (index, subindex) in self.left_out or (index, 0) in self.left_out:
                self.warn(EdsObjectWarning, f"{where}: {label} maps 0x{index:04X}:{subindex:02X}, "
                          "which is left out")
                continue
            else:
                raise EdsError(f"{where}: {label} maps 0x{index:04X}:{subindex:02X}, which is "
                               "not in the file")
            if size is not None and bits != size and not (
                    data_type is DataType.BOOLEAN and bits == 1):
                raise EdsError(f"{where}: {label} maps 0x{index:04X}:{subindex:02X} with {bits} "
                               f"bits; it is a {data_type.name} of {size} bits")
        if total > _FRAME_BITS:
            raise EdsError(f"{where}: the default mapping has {total} bits; a CAN frame carries "
                           f"{_FRAME_BITS}")


def parse_eds(path: Path | str, node_id: int) -> dict[int, OdObject]:
    """Parse a CiA 306 EDS (or DCF) into object definitions whose values are the defaults.

    Parameters
    ----------
    path : Path or str
        EDS file.
    node_id : int
        Node-ID that ``$NODEID`` stands for.

    Returns
    -------
    dict
        Index -> :class:`OdObject`, in the order of the file.

    Raises
    ------
    EdsError
        If the file's structure is broken (not an INI file, a section or key twice, an
        ObjectType that is no CiA 301 object code, a sub-index above 0xFF, a CompactSubObj
        that is no count), or a PDO parameter object is malformed (see Notes).
    FileNotFoundError
        If the file does not exist.

    Warns
    -----
    EdsUnsetWarning
        An object without a DefaultValue.
    EdsValueWarning
        A value read with an assumption, or dropped.
    EdsObjectWarning
        An object left out or unnamed, or a listed object without a section.
    EdsEncodingWarning
        The file is not UTF-8.

    Notes
    -----
    Tolerant where CiA 306 allows, strict where the CNC depends on it. Every assumption is
    warned, with the file, the section and what was assumed.

    - **Text.** UTF-8 (a BOM is skipped); a file that is not UTF-8 is read as Windows-1252
      (cp1252, the superset of Latin-1 that Windows tools write). Keys are case-insensitive,
      and sections come in any order (a sub-section may precede its object).
    - **Numbers.** ``0x`` is hex, a leading ``0`` octal as in C (warned when that differs
      from decimal), anything else decimal; ``$NODEID`` adds the node-ID (``$NODEID+0x180``,
      ``0x180+$NODEID``). A hex literal of a signed type is the two's-complement bit pattern
      of the type's width, as canopen's importer reads it: INTEGER8 ``0x7F`` is 127, ``0x80``
      is -128, ``0xFF`` is -1. Decimal literals are plain numbers. A REAL32 or REAL64 in hex
      is its IEEE 754 bit pattern (``0x3F800000`` is 1.0, warned), as lely's DCF tools read
      REAL values.
    - **Limits.** When the bit-pattern reading of a hex limit contradicts the object (the
      LowLimit above the HighLimit, or the DefaultValue outside the limits) and the plain
      number does not, the plain number is taken, capped at the type's range: INTEGER8
      ``LowLimit=0``, ``HighLimit=0xFF``, ``DefaultValue=8`` gives 0..127. A limit outside the
      type's range is capped at it. Limits that still contradict each other are both dropped
      (the type's range applies); a limit that does not parse, or on a string or domain, is
      ignored.
    - **Unset objects.** An object whose DefaultValue is missing, empty (for a number type),
      does not parse, or lies outside its type or limits is *unset* (:attr:`OdEntry.unset`):
      the drive's own value is unknown. It holds one stand-in, by one rule: the type's zero
      (0, 0.0, the empty string, no bytes) when the limits allow it, else the limit nearest to
      zero (LowLimit 1 gives 1). An empty DefaultValue of a string, octet string or domain is
      the empty value, not unset.
    - **Objects left out.** An object is left out, with a warning, when it has no DataType or
      AccessType, an unknown AccessType (``r`` and ``w`` are taken as ``ro`` and ``wo``,
      warned), a DataType that is no static data type or has no codec here (INTEGER24,
      TIME_OF_DAY, ...), or a sub-section without its object. A missing ObjectType is a VAR;
      ObjectType DOMAIN is a VAR whose DataType defaults to DOMAIN; type definitions (NULL,
      DEFTYPE, DEFSTRUCT) hold no values and are skipped. A ``CompactSubObj`` array takes its
      sub-objects from its own section and their names from ``[<index>Name]``. A missing
      ParameterName becomes the section's name.
    - **PDO parameters (0x1400-0x1BFF).** They define the default telegrams the CNC and the
      virtual drive use, so they are strict: an unusable definition or an invalid DefaultValue
      is an :class:`EdsError`, and so is an object that is not an ARRAY or RECORD, a missing
      or mistyped sub-index (communication: 0 UNSIGNED8, 1 the UNSIGNED32 COB-ID, 2 the
      UNSIGNED8 transmission type; mapping: 0 the UNSIGNED8 count, the entries UNSIGNED32),
      and a malformed default mapping: a count above 64, an active entry missing or unset, a
      length outside 1..64 bits, an object not in the file, a length other than the object's
      size, more than 64 bits in all. A missing DefaultValue is unset here as elsewhere (the
      CNC writes the COB-IDs and mappings it uses at bring-up). Whether a mapped object may
      be mapped, and in which direction, is checked by the users of a mapping (the PDO engine
      of the virtual drive, the CNC's drive configuration).
    """
    return _EdsReader(Path(path), node_id).read()


class ObjectDictionary:
    """The values of one node's objects, with access rights, range checks and hooks.

    Parameters
    ----------
    objects : dict
        Definitions from :func:`parse_eds`.
    node_id : int
        Node-ID the defaults were resolved for.

    Notes
    -----
    Hooks: ``validate(entry, value)`` runs before a write is committed and vetoes it by raising
    an :class:`OdAccessError`; ``changed(entry, value)`` runs after the commit. Device-internal
    updates (:meth:`set`) run neither.
    """

    def __init__(self, objects: dict[int, OdObject], node_id: int) -> None:
        self.objects = objects
        self.node_id = node_id
        self._validators: dict[int, list[Validator]] = {}
        self._listeners: dict[int, list[Listener]] = {}

    @classmethod
    def from_eds(cls, path: Path | str | None = None, node_id: int = 1) -> ObjectDictionary:
        """Build from an EDS file (default: the shipped servo drive EDS).

        Raises
        ------
        EdsError, FileNotFoundError
            As :func:`parse_eds`, which gives the rules for vendor files.

        Warns
        -----
        drivers.errors.EdsWarning
            A subclass per assumption, as :func:`parse_eds`.
        """
        return cls(parse_eds(path or SERVO_DRIVE_EDS, node_id), node_id)

    def __iter__(self) -> Iterator[OdEntry]:
        for index in sorted(self.objects):
            obj = self.objects[index]
            for sub in sorted(obj.subs):
                yield obj.subs[sub]

    def __contains__(self, key: tuple[int, int]) -> bool:
        index, sub = key
        return index in self.objects and sub in self.objects[index].subs

    def entry(self, index: int, subindex: int = 0) -> OdEntry:
        """The entry at ``index:subindex``.

        Raises
        ------
        ObjectNotFoundError, SubindexNotFoundError
        """
        obj = self.objects.get(index)
        if obj is None:
            raise ObjectNotFoundError(f"object 0x{index:04X} does not exist")
        entry = obj.subs.get(subindex)
        if entry is None:
            raise SubindexNotFoundError(
                f"sub-index 0x{index:04X}:{subindex:02X} of {obj.name!r} does not exist"
            )
        return entry

    def entry_or_internal(
        self, index: int, subindex: int, data_type: DataType, value: Value
    ) -> OdEntry:
        """The entry at ``index:subindex``, or, when the EDS lacks it, a device-internal
        stand-in holding ``value``: outside the dictionary, so no SDO or PDO reaches it (a
        drive keeps working on a vendor EDS without the object).

        Parameters
        ----------
        index, subindex : int
            Address.
        data_type : DataType
            Type of the stand-in.
        value : int | float | str | bytes
            Value (and default) of the stand-in.
        """
        if (index, subindex) in self:
            return self.entry(index, subindex)
        return OdEntry(index, subindex, f"internal 0x{index:04X}:{subindex:02X}", data_type,
                       "ro", value, value=value)

    def get(self, index: int, subindex: int = 0) -> Value:
        """Current value (no access check)."""
        return self.entry(index, subindex).value

    def set(self, index: int, subindex: int, value: Value) -> None:
        """Device-internal update (actual values, statusword): no access check, no hooks."""
        self.entry(index, subindex).value = value

    def add_hooks(
        self,
        index: int,
        *,
        validate: Validator | None = None,
        changed: Listener | None = None,
    ) -> None:
        """Attach hooks to every sub-index of ``index``."""
        if validate is not None:
            self._validators.setdefault(index, []).append(validate)
        if changed is not None:
            self._listeners.setdefault(index, []).append(changed)

    def write(
        self, index: int, subindex: int, value: Value, *, check_access: bool = True
    ) -> Value:
        """Typed write with range check and hooks; returns the committed value.

        Raises
        ------
        OdAccessError
            Subclass with the SDO abort code of the refusal.
        """
        entry = self.entry(index, subindex)
        if check_access and not entry.writable:
            raise ReadOnlyError(f"{entry.where()} is {entry.access}")
        value = entry.check(value)
        for validate in self._validators.get(index, ()):
            validate(entry, value)
        entry.value = value
        for changed in self._listeners.get(index, ()):
            changed(entry, value)
        return value

    def read_bytes(self, index: int, subindex: int = 0) -> bytes:
        """SDO upload: the encoded value.

        Raises
        ------
        ObjectNotFoundError, SubindexNotFoundError, WriteOnlyError
        """
        entry = self.entry(index, subindex)
        if not entry.readable:
            raise WriteOnlyError(f"{entry.where()} is write-only")
        return entry.encode(entry.value)

    def write_bytes(self, index: int, subindex: int, data: bytes) -> Value:
        """SDO download: decode (length check) and :meth:`write`.

        Raises
        ------
        OdAccessError
            Subclass with the SDO abort code of the refusal.
        """
        entry = self.entry(index, subindex)
        if not entry.writable:
            raise ReadOnlyError(f"{entry.where()} is {entry.access}")
        return self.write(index, subindex, entry.decode(bytes(data)))

    def reset(self, first: int = 0x0000, last: int = 0xFFFF) -> None:
        """Restore EDS defaults of indices ``first..last`` (no hooks run)."""
        for entry in self:
            if first <= entry.index <= last:
                entry.value = entry.default
