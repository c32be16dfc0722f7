"""CiA 301 SDO protocol (§7.2.4.3): a server on an object dictionary, and client frames.

The server answers expedited and segmented upload and download; block transfer is not
offered and is answered with abort 0x05040001 (unknown command), which makes a client fall
back to segmented transfer. Refusals carry the abort code of the :class:`drivers.od.OdAccessError`
the object dictionary raised.

Frames are 8 bytes; byte 0 is the command specifier, bytes 1..3 the multiplexer (index LE16,
sub-index), bytes 4..7 data or abort code.
"""

from __future__ import annotations

import enum
import struct
from dataclasses import dataclass
from typing import Final

from drivers.errors import ProtocolError
from drivers.od import (
    AbortCode,
    LengthMismatchError,
    ObjectDictionary,
    OdAccessError,
    ReadOnlyError,
)

__all__ = [
    "SDO_RX_BASE",
    "SDO_TX_BASE",
    "AbortCode",
    "SdoResponse",
    "SdoServer",
    "abort_frame",
    "download_request",
    "parse_response",
    "segment_download_request",
    "segment_upload_request",
    "upload_request",
]

#: Client -> server COB-ID base (0x600 + node) and server -> client (0x580 + node).
SDO_RX_BASE: Final = 0x600
SDO_TX_BASE: Final = 0x580

_MUX: Final = struct.Struct("<BHB")
_MUX_U32: Final = struct.Struct("<BHBI")

# Command specifiers in bits 7..5 of byte 0 (CiA 301 §7.2.4.3.3..).
_CCS_DOWNLOAD_SEGMENT: Final = 0
_CCS_INITIATE_DOWNLOAD: Final = 1
_CCS_INITIATE_UPLOAD: Final = 2
_CCS_UPLOAD_SEGMENT: Final = 3
_CS_ABORT: Final = 4
_SCS_UPLOAD_SEGMENT: Final = 0
_SCS_DOWNLOAD_SEGMENT: Final = 1
_SCS_INITIATE_UPLOAD: Final = 2
_SCS_INITIATE_DOWNLOAD: Final = 3
_EXPEDITED: Final = 0x02
_SIZE_SET: Final = 0x01
_TOGGLE: Final = 0x10
_LAST_SEGMENT: Final = 0x01


def abort_frame(index: int, subindex: int, code: int) -> bytes:
    """Abort transfer frame (either direction): ``80 ii ii ss cc cc cc cc``."""
    return _MUX_U32.pack(_CS_ABORT << 5, index, subindex, code)


def download_request(index: int, subindex: int, data: bytes) -> bytes:
    """Client initiate-download frame: expedited for 1..4 bytes, else segmented (size set)."""
    if 1 <= len(data) <= 4:
        command = (_CCS_INITIATE_DOWNLOAD << 5) | ((4 - len(data)) << 2) | _EXPEDITED | _SIZE_SET
        return _MUX.pack(command, index, subindex) + data.ljust(4, b"\x00")
    return _MUX_U32.pack((_CCS_INITIATE_DOWNLOAD << 5) | _SIZE_SET, index, subindex, len(data))


def segment_download_request(chunk: bytes, toggle: int, last: bool) -> bytes:
    """Client download-segment frame with up to 7 bytes."""
    if len(chunk) > 7:
        raise ProtocolError(f"SDO segment of {len(chunk)} bytes (max 7)")
    command = (
        (_CCS_DOWNLOAD_SEGMENT << 5)
        | (_TOGGLE if toggle else 0)
        | ((7 - len(chunk)) << 1)
        | (_LAST_SEGMENT if last else 0)
    )
    return bytes((command,)) + chunk.ljust(7, b"\x00")


def upload_request(index: int, subindex: int) -> bytes:
    """Client initiate-upload frame ``40 ii ii ss 00 00 00 00``."""
    return _MUX_U32.pack(_CCS_INITIATE_UPLOAD << 5, index, subindex, 0)


def segment_upload_request(toggle: int) -> bytes:
    """Client upload-segment frame ``60``/``70`` + 7 zero bytes."""
    return bytes(((_CCS_UPLOAD_SEGMENT << 5) | (_TOGGLE if toggle else 0),)) + bytes(7)


class ResponseKind(enum.Enum):
    """What a server frame answers."""

    DOWNLOAD = "download"  # initiate download confirmed
    DOWNLOAD_SEGMENT = "download segment"
    UPLOAD = "upload"  # initiate upload (expedited data or segmented size)
    UPLOAD_SEGMENT = "upload segment"
    ABORT = "abort"


@dataclass(frozen=True)
class SdoResponse:
    """A decoded server frame.

    Attributes
    ----------
    kind : ResponseKind
    index, subindex : int
        Multiplexer (0 for segment frames, which carry none).
    data : bytes
        Expedited upload data or segment data.
    size : int | None
        Segmented upload: announced size.
    abort_code : int | None
        Abort code for ``ABORT``.
    last : bool
        Upload segment: no more segments follow.
    toggle : int
        Segment toggle bit (0/1).
    """

    kind: ResponseKind
    index: int = 0
    subindex: int = 0
    data: bytes = b""
    size: int | None = None
    abort_code: int | None = None
    last: bool = False
    toggle: int = 0


def parse_response(frame: bytes | bytearray) -> SdoResponse:
    """Decode a server -> client SDO frame.

    Raises
    ------
    drivers.errors.ProtocolError
        If the frame is not 8 bytes or its command specifier is not a server response.
    """
    if len(frame) != 8:
        raise ProtocolError(f"SDO response of {len(frame)} bytes: {bytes(frame).hex()}")
    command = frame[0]
    scs = command >> 5
    index, subindex = struct.unpack_from("<HB", frame, 1)
    if scs == _CS_ABORT:
        (code,) = struct.unpack_from("<I", frame, 4)
        return SdoResponse(ResponseKind.ABORT, index, subindex, abort_code=code)
    if scs == _SCS_INITIATE_DOWNLOAD:
        return SdoResponse(ResponseKind.DOWNLOAD, index, subindex)
    if scs == _SCS_DOWNLOAD_SEGMENT:
        return SdoResponse(ResponseKind.DOWNLOAD_SEGMENT, toggle=(command >> 4) & 1)
    if scs == _SCS_INITIATE_UPLOAD:
        if command & _EXPEDITED:
            n = 4 - ((command >> 2) & 3) if command & _SIZE_SET else 4
            return SdoResponse(ResponseKind.UPLOAD, index, subindex, data=bytes(frame[4 : 4 + n]))
        (size,) = struct.unpack_from("<I", frame, 4)
        return SdoResponse(
            ResponseKind.UPLOAD, index, subindex, size=size if command & _SIZE_SET else None
        )
    if scs == _SCS_UPLOAD_SEGMENT:
        n = 7 - ((command >> 1) & 7)
        return SdoResponse(
            ResponseKind.UPLOAD_SEGMENT,
            data=bytes(frame[1 : 1 + n]),
            last=bool(command & _LAST_SEGMENT),
            toggle=(command >> 4) & 1,
        )
    raise ProtocolError(f"SDO frame with server command specifier {scs}: {bytes(frame).hex()}")


#: Longest segmented download buffered for an object without a fixed size, bytes.
MAX_DOWNLOAD_BYTES: Final = 64 * 1024


@dataclass
class _Download:
    index: int
    subindex: int
    size: int | None
    buffer: bytearray
    toggle: int = 0


@dataclass
class _Upload:
    index: int
    subindex: int
    data: bytes
    offset: int = 0
    toggle: int = 0


class SdoServer:
    """SDO server of one node on its object dictionary.

    Parameters
    ----------
    od : ObjectDictionary
        The node's objects; writes go through :meth:`ObjectDictionary.write_bytes` so access
        rights, ranges and hooks apply.

    Attributes
    ----------
    aborts : int
        Abort frames sent.
    last_abort : tuple[int, int, int] | None
        (index, sub-index, code) of the last abort sent.
    max_download_bytes : int
        Longest segmented download the server buffers, bytes: the largest object of ``od``
        when all have a fixed size, else (strings, domains) :data:`MAX_DOWNLOAD_BYTES`. A
        download without size indication that goes beyond is aborted with 0x05040005 (out
        of memory).
    """

    def __init__(self, od: ObjectDictionary) -> None:
        self.od = od
        sizes = [entry.bits for entry in od]
        self.max_download_bytes = (
            MAX_DOWNLOAD_BYTES if not sizes or None in sizes
            else max(bits // 8 for bits in sizes if bits is not None)
        )
        self._transfer: _Download | _Upload | None = None
        self.aborts = 0
        self.last_abort: tuple[int, int, int] | None = None

    def _abort(self, index: int, subindex: int, code: int) -> bytes:
        self._transfer = None
        self.aborts += 1
        self.last_abort = (index, subindex, code)
        return abort_frame(index, subindex, code)

    def handle(self, request: bytes | bytearray) -> bytes | None:
        """Answer one client frame; returns the 8-byte response, or None for a client abort
        (which has no answer)."""
        if len(request) != 8:
            # CiA 301 SDO frames are always 8 bytes; a shorter one cannot be parsed.
            return self._abort(0, 0, AbortCode.UNKNOWN_COMMAND)
        command = request[0]
        ccs = command >> 5
        index, subindex = struct.unpack_from("<HB", request, 1)
        try:
            if ccs == _CCS_INITIATE_DOWNLOAD:
                return self._initiate_download(command, index, subindex, request)
            if ccs == _CCS_DOWNLOAD_SEGMENT:
                return self._download_segment(command, request)
            if ccs == _CCS_INITIATE_UPLOAD:
                return self._initiate_upload(index, subindex)
            if ccs == _CCS_UPLOAD_SEGMENT:
                return self._upload_segment(command)
            if ccs == _CS_ABORT:
                self._transfer = None
                return None
        except OdAccessError as err:
            transfer = self._transfer
            if transfer is not None:
                index, subindex = transfer.index, transfer.subindex
            return self._abort(index, subindex, err.abort_code)
        # Block upload/download (5, 6) and 7 are not offered.
        return self._abort(index, subindex, AbortCode.UNKNOWN_COMMAND)

    def _initiate_download(
        self, command: int, index: int, subindex: int, request: bytes | bytearray
    ) -> bytes:
        self._transfer = None
        entry = self.od.entry(index, subindex)
        if command & _EXPEDITED:
            if command & _SIZE_SET:
                data = bytes(request[4 : 8 - ((command >> 2) & 3)])
            else:
                # Size not indicated: the object's own size (CiA 301 allows e=1, s=0).
                object_size = (entry.bits or 32) // 8
                data = bytes(request[4 : 4 + min(object_size, 4)])
            self.od.write_bytes(index, subindex, data)
            return _MUX_U32.pack(_SCS_INITIATE_DOWNLOAD << 5, index, subindex, 0)
        size = struct.unpack_from("<I", request, 4)[0] if command & _SIZE_SET else None
        if not entry.writable:
            # Refuse at once rather than after all segments.
            raise ReadOnlyError(f"{entry.where()} is {entry.access}")
        if size is not None and entry.bits is not None and size * 8 != entry.bits:
            raise LengthMismatchError(
                f"{entry.where()}: segmented download of {size} bytes, the object has "
                f"{entry.bits // 8}"
            )
        self._transfer = _Download(index, subindex, size, bytearray())
        return _MUX_U32.pack(_SCS_INITIATE_DOWNLOAD << 5, index, subindex, 0)

    def _download_segment(self, command: int, request: bytes | bytearray) -> bytes:
        transfer = self._transfer
        if not isinstance(transfer, _Download):
            return self._abort(0, 0, AbortCode.UNKNOWN_COMMAND)
        toggle = (command >> 4) & 1
        if toggle != transfer.toggle:
            return self._abort(
                transfer.index, transfer.subindex, AbortCode.TOGGLE_BIT_NOT_ALTERNATED
            )
        n = 7 - ((command >> 1) & 7)
        if len(transfer.buffer) + n > self.max_download_bytes:
            return self._abort(transfer.index, transfer.subindex, AbortCode.OUT_OF_MEMORY)
        transfer.buffer += request[1 : 1 + n]
        response = bytes(((_SCS_DOWNLOAD_SEGMENT << 5) | (toggle << 4),)) + bytes(7)
        transfer.toggle ^= 1
        if command & _LAST_SEGMENT:
            if transfer.size is not None and len(transfer.buffer) != transfer.size:
                return self._abort(transfer.index, transfer.subindex, AbortCode.LENGTH_MISMATCH)
            self.od.write_bytes(transfer.index, transfer.subindex, bytes(transfer.buffer))
            self._transfer = None
        return response

    def _initiate_upload(self, index: int, subindex: int) -> bytes:
        self._transfer = None
        data = self.od.read_bytes(index, subindex)
        if 1 <= len(data) <= 4:
            command = (_SCS_INITIATE_UPLOAD << 5) | ((4 - len(data)) << 2) | _EXPEDITED | _SIZE_SET
            return _MUX.pack(command, index, subindex) + data.ljust(4, b"\x00")
        self._transfer = _Upload(index, subindex, data)
        return _MUX_U32.pack((_SCS_INITIATE_UPLOAD << 5) | _SIZE_SET, index, subindex, len(data))

    def _upload_segment(self, command: int) -> bytes:
        transfer = self._transfer
        if not isinstance(transfer, _Upload):
            return self._abort(0, 0, AbortCode.UNKNOWN_COMMAND)
        toggle = (command >> 4) & 1
        if toggle != transfer.toggle:
            return self._abort(
                transfer.index, transfer.subindex, AbortCode.TOGGLE_BIT_NOT_ALTERNATED
            )
        chunk = transfer.data[transfer.offset : transfer.offset + 7]
        transfer.offset += len(chunk)
        last = transfer.offset >= len(transfer.data)
        response = bytes(
            (
                (_SCS_UPLOAD_SEGMENT << 5)
                | (toggle << 4)
                | ((7 - len(chunk)) << 1)
                | (_LAST_SEGMENT if last else 0),
            )
        ) + chunk.ljust(7, b"\x00")
        transfer.toggle ^= 1
        if last:
            self._transfer = None
        return response
