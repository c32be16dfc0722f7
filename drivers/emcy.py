"""CiA 301 emergency (EMCY) telegrams and the error codes this drive uses.

An EMCY frame (CiA 301 §7.2.7.3.1) has COB-ID 0x80 + node (object 0x1014) and 8 bytes:
emergency error code (UNSIGNED16, little endian), the error register 0x1001, and 5
manufacturer-specific bytes. Code 0x0000 ("error reset or no error") tells that an error
has gone.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass
from typing import Final

import can

from drivers.errors import ProtocolError

#: Function code of EMCY, COB-ID = 0x80 + node (predefined connection set).
EMCY_BASE: Final = 0x080
_EMCY: Final = struct.Struct("<HB5s")


class EmcyCode(enum.IntEnum):
    """Emergency error codes (CiA 301 table 21, CiA 402-2 annex "error codes")."""

    NO_ERROR = 0x0000  # CiA 301: error reset or no error
    GENERIC = 0x1000  # CiA 301: generic error
    PARAMETER_ERROR = 0x6320  # CiA 402: software, parameter error (target out of range)
    COMMUNICATION = 0x8100  # CiA 301: communication, generic
    HEARTBEAT = 0x8130  # CiA 301: life guard error or heartbeat error
    PDO_LENGTH = 0x8210  # CiA 301: PDO not processed due to length error
    PDO_LENGTH_EXCEEDED = 0x8220  # CiA 301: PDO length exceeded
    EXCESS_TORQUE = 0x8311  # CiA 402: torque control, excess torque
    FOLLOWING_ERROR = 0x8611  # CiA 402: position control, following error


class ErrorRegister(enum.IntFlag):
    """Bits of the error register 0x1001 (CiA 301 table 48)."""

    NONE = 0x00
    GENERIC = 0x01
    CURRENT = 0x02
    VOLTAGE = 0x04
    TEMPERATURE = 0x08
    COMMUNICATION = 0x10
    DEVICE_PROFILE = 0x20
    MANUFACTURER = 0x80


#: Error register bits an error sets (bit 0 "generic" is set with any error, CiA 301).
REGISTER_BITS: dict[EmcyCode, ErrorRegister] = {
    EmcyCode.GENERIC: ErrorRegister.GENERIC,
    EmcyCode.PARAMETER_ERROR: ErrorRegister.GENERIC | ErrorRegister.DEVICE_PROFILE,
    EmcyCode.COMMUNICATION: ErrorRegister.GENERIC | ErrorRegister.COMMUNICATION,
    EmcyCode.HEARTBEAT: ErrorRegister.GENERIC | ErrorRegister.COMMUNICATION,
    EmcyCode.PDO_LENGTH: ErrorRegister.GENERIC | ErrorRegister.COMMUNICATION,
    EmcyCode.PDO_LENGTH_EXCEEDED: ErrorRegister.GENERIC | ErrorRegister.COMMUNICATION,
    EmcyCode.EXCESS_TORQUE: ErrorRegister.GENERIC | ErrorRegister.CURRENT,
    EmcyCode.FOLLOWING_ERROR: ErrorRegister.GENERIC | ErrorRegister.DEVICE_PROFILE,
}


@dataclass(frozen=True)
class EmcyMessage:
    """A decoded emergency telegram.

    Attributes
    ----------
    node_id : int
        Producer node.
    code : int
        Emergency error code (an :class:`EmcyCode` value when known).
    register : int
        Error register 0x1001 at the time of the error.
    manufacturer : bytes
        The 5 manufacturer-specific bytes.
    timestamp_s : float
        Frame timestamp (simulation time in lockstep), s.
    """

    node_id: int
    code: int
    register: int
    manufacturer: bytes = bytes(5)
    timestamp_s: float = 0.0

    @property
    def is_reset(self) -> bool:
        """True for the "error reset / no error" telegram (code 0x0000)."""
        return self.code == EmcyCode.NO_ERROR

    def describe(self) -> str:
        """Human-readable one-liner, e.g. ``node 3 EMCY 0x8611 FOLLOWING_ERROR reg 0x21``."""
        try:
            name = EmcyCode(self.code).name
        except ValueError:
            name = "manufacturer/unknown"
        return (
            f"node {self.node_id} EMCY 0x{self.code:04X} {name} reg 0x{self.register:02X} "
            f"data {self.manufacturer.hex(' ')}"
        )


def emcy_frame(
    node_id: int,
    code: int,
    register: int,
    manufacturer: bytes = b"",
    *,
    cob_id: int | None = None,
    timestamp_s: float = 0.0,
) -> can.Message:
    """Build an EMCY frame.

    Parameters
    ----------
    node_id : int
        Producer node (default COB-ID 0x80 + node).
    code : int
        Emergency error code.
    register : int
        Error register 0x1001.
    manufacturer : bytes
        Up to 5 manufacturer-specific bytes (zero padded).
    cob_id : int, optional
        CAN-ID from 0x1014 when it is not the default.
    timestamp_s : float
        Frame timestamp, s.

    Raises
    ------
    drivers.errors.ProtocolError
        If the manufacturer field is longer than 5 bytes or a field is out of range.
    """
    if len(manufacturer) > 5:
        raise ProtocolError(f"EMCY manufacturer field of {len(manufacturer)} bytes (max 5)")
    if not (0 <= code <= 0xFFFF and 0 <= register <= 0xFF and 1 <= node_id <= 127):
        raise ProtocolError(f"EMCY code 0x{code:X} / register 0x{register:X} / node {node_id}")
    return can.Message(
        arbitration_id=EMCY_BASE + node_id if cob_id is None else cob_id,
        is_extended_id=False,
        data=_EMCY.pack(code, register, manufacturer.ljust(5, b"\x00")),
        timestamp=timestamp_s,
    )


def parse_emcy(msg: can.Message, node_id: int | None = None) -> EmcyMessage:
    """Decode an EMCY frame.

    Parameters
    ----------
    msg : can.Message
        The frame.
    node_id : int, optional
        Producer, when the COB-ID is not the default 0x80 + node.

    Raises
    ------
    drivers.errors.ProtocolError
        If the frame does not have 8 data bytes.
    """
    return parse_emcy_data(msg.arbitration_id, msg.data, msg.timestamp, node_id)


def parse_emcy_data(can_id: int, data: bytes | bytearray, timestamp_s: float,
                    node_id: int | None = None) -> EmcyMessage:
    """:func:`parse_emcy` of a frame given by its CAN-ID, payload and time (s).

    Raises
    ------
    drivers.errors.ProtocolError
        If ``data`` is not 8 bytes long.
    """
    if len(data) != 8:
        raise ProtocolError(f"EMCY frame 0x{can_id:03X} has {len(data)} bytes, needs 8")
    code, register, manufacturer = _EMCY.unpack(bytes(data))
    node = can_id - EMCY_BASE if node_id is None else node_id
    return EmcyMessage(node, code, register, manufacturer, timestamp_s)
