"""The errors and warnings of the object dictionary (:mod:`drivers.od`), each refused access
with its CiA 301 SDO abort code (CiA 301 §7.2.4.3.17, table 22).

They live apart from :mod:`drivers.od` because several derive from a built-in exception as
well (``KeyError``, ``ValueError``, ...), which mypyc cannot compile, and :mod:`drivers.od` is
one of the compiled modules (:mod:`drivers.compiled`); :mod:`drivers.od` re-exports them.
"""

from __future__ import annotations

import enum

from drivers.errors import DriversError, EdsWarning


class AbortCode(enum.IntEnum):
    """SDO abort codes, CiA 301 table 22 (the subset this stack uses)."""

    TOGGLE_BIT_NOT_ALTERNATED = 0x0503_0000
    SDO_TIMEOUT = 0x0504_0000
    UNKNOWN_COMMAND = 0x0504_0001
    OUT_OF_MEMORY = 0x0504_0005
    UNSUPPORTED_ACCESS = 0x0601_0000
    READ_WRITE_ONLY = 0x0601_0001
    WRITE_READ_ONLY = 0x0601_0002
    OBJECT_DOES_NOT_EXIST = 0x0602_0000
    CANNOT_MAP_TO_PDO = 0x0604_0041
    PDO_LENGTH_EXCEEDED = 0x0604_0042
    PARAMETER_INCOMPATIBLE = 0x0604_0043
    LENGTH_MISMATCH = 0x0607_0010
    LENGTH_TOO_HIGH = 0x0607_0012
    LENGTH_TOO_LOW = 0x0607_0013
    SUBINDEX_DOES_NOT_EXIST = 0x0609_0011
    VALUE_RANGE_EXCEEDED = 0x0609_0030
    VALUE_TOO_HIGH = 0x0609_0031
    VALUE_TOO_LOW = 0x0609_0032
    GENERAL_ERROR = 0x0800_0000
    DEVICE_STATE = 0x0800_0022


class OdAccessError(DriversError):
    """An object dictionary access was refused; :attr:`abort_code` is the SDO abort code."""

    ABORT_CODE: AbortCode = AbortCode.GENERAL_ERROR

    def __init__(self, message: str, abort_code: AbortCode | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.abort_code = AbortCode(abort_code if abort_code is not None else self.ABORT_CODE)

    def __str__(self) -> str:  # KeyError would quote the message otherwise
        return f"{self.message} (SDO abort 0x{self.abort_code:08X})"


class ObjectNotFoundError(OdAccessError, KeyError):
    """The index does not exist (abort 0x06020000)."""

    ABORT_CODE = AbortCode.OBJECT_DOES_NOT_EXIST


class SubindexNotFoundError(OdAccessError, KeyError):
    """The sub-index does not exist (abort 0x06090011)."""

    ABORT_CODE = AbortCode.SUBINDEX_DOES_NOT_EXIST


class ReadOnlyError(OdAccessError, PermissionError):
    """Write to a read-only or constant object (abort 0x06010002)."""

    ABORT_CODE = AbortCode.WRITE_READ_ONLY


class WriteOnlyError(OdAccessError, PermissionError):
    """Read of a write-only object (abort 0x06010001)."""

    ABORT_CODE = AbortCode.READ_WRITE_ONLY


class LengthMismatchError(OdAccessError, ValueError):
    """Data length does not match the object's type (abort 0x06070010)."""

    ABORT_CODE = AbortCode.LENGTH_MISMATCH


class ValueRangeError(OdAccessError, ValueError):
    """Value outside the object's range (abort 0x06090030, or ...31 high / ...32 low)."""

    ABORT_CODE = AbortCode.VALUE_RANGE_EXCEEDED


class DeviceStateError(OdAccessError, RuntimeError):
    """The object cannot be written in the present device state (abort 0x08000022)."""

    ABORT_CODE = AbortCode.DEVICE_STATE


class PdoMappingError(OdAccessError, ValueError):
    """A PDO mapping is refused (abort 0x06040041 / 0x06040042 / 0x06040043)."""

    ABORT_CODE = AbortCode.CANNOT_MAP_TO_PDO


class EdsError(DriversError, ValueError):
    """The EDS file is malformed; the message names the file, section and key."""


class EdsUnsetWarning(EdsWarning):
    """An object has no DefaultValue (CiA 306 allows it): it is taken as unset.

    Vendor files leave out the default of most actual values; filter this category to
    silence them.
    """


class EdsValueWarning(EdsWarning):
    """A DefaultValue, LowLimit, HighLimit or PDOMapping was read with an assumption, or
    dropped because it is invalid or contradicts the object's other values."""


class EdsObjectWarning(EdsWarning):
    """An object or sub-object is left out (its definition is unusable) or has no name, or a
    listed object has no section."""


class EdsEncodingWarning(EdsWarning):
    """The file is not UTF-8 and is read as Windows-1252 (Latin-1 when a byte is not
    Windows-1252)."""
