"""Device configuration files (CiA 306 DCF, CiA 302-3 concise DCF) of the drives.

A DCF is the drive's EDS with a ``ParameterValue`` on every object the configuration sets
and a ``[DeviceComissioning]`` section (node ID, bit rate). Both ways go through here:

* out: :func:`write_dcf` writes one through canopen's exporter (the EDS as canopen reads
  it, with the values given), :func:`concise_dcf` the same writes as a concise DCF (the
  entry count, then per entry index, sub-index, size and data, little-endian), as a CANopen
  master's configuration manager downloads them. The bring-up
  (:mod:`cosim.cnc.bringup_outputs`) and the tuner (:mod:`cosim.commissioning.tuning_files`)
  write theirs with these.
* in: :func:`read_dcf` reads one with canopen's importer, and :func:`check_dcf` checks it
  against the drive's EDS before the CNC takes it (:attr:`DriveConfig.dcf
  <cosim.cnc.drive_config.DriveConfig.dcf>`): its node ID, its device, and every value (the
  object exists, has the EDS's type, is writable, and the value is within its type and
  LowLimit/HighLimit). Whatever does not fit is refused with a
  :class:`~cosim.errors.DcfError` that names the file, the object and the value.
"""

from __future__ import annotations

import configparser
import io
import os
import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from cosim.errors import DcfError, OutputWriteError
from drivers.od import DataType, ObjectDictionary, OdAccessError, Value

#: [DeviceInfo] keys a DCF must share with its drive's EDS (when both give them).
IDENTITY_KEYS = ("VendorNumber", "ProductNumber", "RevisionNumber")

_PACK = {DataType.REAL32: "<f", DataType.REAL64: "<d", DataType.UNSIGNED8: "<B",
         DataType.UNSIGNED16: "<H", DataType.UNSIGNED32: "<I", DataType.INTEGER8: "<b",
         DataType.INTEGER16: "<h", DataType.INTEGER32: "<i", DataType.BOOLEAN: "<?"}

#: One configured object: (index, sub-index, value).
DcfValue = tuple[int, int, Value]


@dataclass(frozen=True)
class DcfFile:
    """What a DCF holds (:func:`read_dcf`).

    Attributes
    ----------
    path : Path
        The file.
    node_id : int or None
        ``[DeviceComissioning] NodeID``.
    bitrate : int or None
        ``[DeviceComissioning] Baudrate``, bit/s.
    values : tuple of (index, sub-index, data type code, value)
        Every ``ParameterValue``, in index order (the data type as the DCF declares it).
    device_info : dict of str to str
        The ``[DeviceInfo]`` keys of :data:`IDENTITY_KEYS` the file gives.
    """

    path: Path
    node_id: int | None
    bitrate: int | None
    values: tuple[tuple[int, int, int, Value], ...]
    device_info: dict[str, str] = field(default_factory=dict)


def concise_dcf(entries: Sequence[tuple[int, int, DataType, float | int]]) -> bytes:
    """A concise DCF (CiA 302-3) of ``(index, subindex, data type, value)`` writes, in order.

    Raises
    ------
    ValueError
        For a data type it cannot encode, or a value that does not fit it.
    """
    out = [struct.pack("<I", len(entries))]
    for index, sub, dtype, value in entries:
        fmt = _PACK.get(dtype)
        if fmt is None:
            raise ValueError(f"0x{index:04X}:{sub:02X}: data type {dtype!r} is not encoded "
                             "in a concise DCF here")
        data = struct.pack(fmt, value)
        out.append(struct.pack("<HBI", index, sub, len(data)) + data)
    return b"".join(out)


def read_concise_dcf(data: bytes) -> list[tuple[int, int, bytes]]:
    """The ``(index, sub-index, data)`` entries of a concise DCF, in order.

    Raises
    ------
    ValueError
        If ``data`` is not a whole concise DCF.
    """
    if len(data) < 4:
        raise ValueError("a concise DCF starts with its 4-byte entry count")
    (count,), pos, out = struct.unpack_from("<I", data), 4, []
    for _ in range(count):
        if pos + 7 > len(data):
            raise ValueError(f"concise DCF cut short at byte {pos}")
        index, sub, size = struct.unpack_from("<HBI", data, pos)
        pos += 7
        out.append((index, sub, bytes(data[pos:pos + size])))
        pos += size
    if pos != len(data):
        raise ValueError(f"{len(data) - pos} bytes after the last entry of the concise DCF")
    return out


def _atomic_write(dest: Path, data: bytes) -> None:
    tmp = dest.with_name(f".{dest.name}.tmp")
    try:
        tmp.write_bytes(data)
        os.replace(tmp, dest)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise OutputWriteError(f"{dest}: {err.strerror or err}", err.errno,
                               str(dest)) from err


def write_dcf(eds: Path, node_id: int, bitrate: int,
              values: Mapping[tuple[int, int], Value], dest: Path) -> Path:
    """Write the DCF of ``eds`` for ``node_id`` at ``bitrate`` bit/s with ``values`` as the
    ``ParameterValue`` of their objects (canopen's exporter; written whole or not at all).

    Parameters
    ----------
    eds : Path
        The drive's EDS.
    node_id : int
        ``[DeviceComissioning] NodeID`` (and ``$NODEID`` of the defaults).
    bitrate : int
        ``[DeviceComissioning] Baudrate``, bit/s (written in kbit/s).
    values : mapping
        ``(index, sub-index) -> value`` of the configured objects.
    dest : Path
        The DCF to write.

    Returns
    -------
    Path
        ``dest``.

    Raises
    ------
    cosim.errors.DcfError
        If canopen's reading of ``eds`` lacks an object of ``values``.
    cosim.errors.OutputWriteError
        When the file cannot be written.
    """
    import canopen
    from canopen.objectdictionary import ODArray, ODRecord, ODVariable, export_od

    try:
        od = canopen.import_od(str(eds), node_id)
    except Exception as err:  # canopen raises what its parsers raise
        raise DcfError(f"{dest.name}: canopen cannot read the EDS {eds.name} "
                       f"({type(err).__name__}: {err})") from err
    od.node_id = node_id
    od.bitrate = bitrate
    for (index, sub), value in values.items():
        obj = od.get(index)
        var = obj if isinstance(obj, ODVariable) and sub == 0 else (
            obj.get(sub) if isinstance(obj, (ODRecord, ODArray)) else None)
        if not isinstance(var, ODVariable):
            raise DcfError(f"{dest.name}: 0x{index:04X}:{sub:02X} is not an object of "
                           f"{eds.name} as canopen reads it; the DCF cannot carry its value")
        # canopen would write a negative integer as "0x-3", which no reader takes back
        var.value_raw = _parameter_text(value)  # type: ignore[attr-defined]
    text = io.StringIO()
    try:
        export_od(od, text, doc_type="dcf")
    except Exception as err:  # as above, for its writer
        raise DcfError(f"{dest.name}: canopen cannot write the DCF of {eds.name} "
                       f"({type(err).__name__}: {err})") from err
    _atomic_write(dest, text.getvalue().encode("utf-8"))
    return dest


def _parameter_text(value: Value) -> str:
    """A ``ParameterValue`` as CiA 306 writes it: an integer in hex (negative ones in
    decimal), a real as the shortest text that reads back to the same value, a string as
    it is, bytes in hex."""
    if isinstance(value, bool):
        return str(int(value))
    if isinstance(value, int):
        return f"0x{value:X}" if value >= 0 else str(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, bytes):
        return value.hex().upper()
    return str(value)


def write_concise_dcf(entries: Sequence[tuple[int, int, DataType, float | int]], dest: Path
                      ) -> Path:
    """Write :func:`concise_dcf` of ``entries`` to ``dest`` (whole or not at all).

    Raises
    ------
    cosim.errors.OutputWriteError
        When the file cannot be written.
    """
    _atomic_write(dest, concise_dcf(entries))
    return dest


def _device_info(path: Path) -> dict[str, str]:
    parser = configparser.RawConfigParser(strict=False)
    parser.optionxform = str  # type: ignore[assignment,method-assign]
    try:
        parser.read_string(path.read_bytes().decode("latin-1"), source=str(path))
    except (OSError, configparser.Error):
        return {}
    if not parser.has_section("DeviceInfo"):
        return {}
    return {k: parser.get("DeviceInfo", k).strip() for k in IDENTITY_KEYS
            if parser.has_option("DeviceInfo", k)}


def read_dcf(path: Path | str) -> DcfFile:
    """Read a DCF with canopen's importer: its node ID, bit rate and every ParameterValue.

    Raises
    ------
    cosim.errors.DcfError
        If the file is missing or canopen cannot read it.
    """
    import canopen
    from canopen.objectdictionary import ODArray, ODRecord, ODVariable

    path = Path(path)
    if not path.is_file():
        raise DcfError(f"DCF {path}: no such file")
    try:
        od = canopen.import_od(str(path))
    except Exception as err:  # canopen raises what its parsers raise
        raise DcfError(f"DCF {path}: canopen cannot read it ({type(err).__name__}: "
                       f"{err})") from err
    values: list[tuple[int, int, int, Value]] = []
    for index in sorted(od.indices):
        obj = od[index]
        variables = ([obj] if isinstance(obj, ODVariable) else
                     [obj[s] for s in sorted(obj.subindices)]
                     if isinstance(obj, (ODRecord, ODArray)) else [])
        for var in variables:
            value = getattr(var, "value", None)
            if value is not None:
                values.append((index, var.subindex, int(var.data_type or 0), value))
    node_id = od.node_id if isinstance(od.node_id, int) else None
    bitrate = int(od.bitrate) if od.bitrate else None
    return DcfFile(path, node_id, bitrate, tuple(values), _device_info(path))


def check_dcf(dcf: DcfFile, od: ObjectDictionary, *, node_id: int, eds_path: Path
              ) -> tuple[DcfValue, ...]:
    """The values of ``dcf`` the bring-up writes, after checking the DCF against the drive.

    Parameters
    ----------
    dcf : DcfFile
        The DCF (:func:`read_dcf`).
    od : ObjectDictionary
        The drive's objects, from its EDS.
    node_id : int
        The drive's node ID.
    eds_path : Path
        The drive's EDS (its name in the messages, its ``[DeviceInfo]``).

    Returns
    -------
    tuple of (index, sub-index, value)
        Every ParameterValue of a writable object, checked (a REAL32 rounded to single
        precision, as the drive stores it), in index order. A ParameterValue of a read-only
        object equal to the drive's own value is nothing to write and left out.

    Raises
    ------
    cosim.errors.DcfError
        For a DCF without a node ID or of another node, of another device (a
        :data:`IDENTITY_KEYS` value differs), or with a value of an object the EDS lacks,
        of another data type, read-only and different, or outside the object's range; the
        message names the file, the object and the value.
    """
    name, eds = dcf.path.name, eds_path.name
    if dcf.node_id is None:
        raise DcfError(f"{name}: no [DeviceComissioning] NodeID; a DCF names the node it "
                       "configures")
    if dcf.node_id != node_id:
        raise DcfError(f"{name}: [DeviceComissioning] NodeID = {dcf.node_id}, not the node "
                       f"of this drive ({node_id})")
    own = _device_info(eds_path)
    for key in IDENTITY_KEYS:
        mine, theirs = own.get(key), dcf.device_info.get(key)
        if mine is not None and theirs is not None and _number(mine) != _number(theirs):
            raise DcfError(f"{name}: [DeviceInfo] {key} = {theirs}, the drive's EDS {eds} "
                           f"has {mine}: the DCF is of another device")
    out: list[DcfValue] = []
    for index, sub, dtype, value in dcf.values:
        where = f"0x{index:04X}:{sub:02X}"
        if (index, sub) not in od:
            raise DcfError(f"{name}: {where} = {value!r}: {eds} has no such object")
        entry = od.entry(index, sub)
        if dtype and dtype != int(entry.data_type):
            raise DcfError(f"{name}: {where} ({entry.name}) has DataType 0x{dtype:04X} in the "
                           f"DCF, {entry.data_type.name} (0x{int(entry.data_type):04X}) in "
                           f"{eds}")
        try:
            checked = entry.check(value)
        except OdAccessError as err:
            reason = err.message.removeprefix(f"{entry.where()}: ")
            raise DcfError(f"{name}: {where} ({entry.name}) = {value!r} is refused by "
                           f"{eds}: {reason}") from err
        if not entry.writable:
            if checked == entry.default:
                continue  # the drive has it already: nothing to write
            raise DcfError(f"{name}: {where} ({entry.name}) = {value!r}, but it is "
                           f"{entry.access} in {eds} (the drive's value is "
                           f"{entry.default!r})")
        out.append((index, sub, checked))
    return tuple(out)


def _number(text: str) -> int | str:
    try:
        return int(text, 0)
    except ValueError:
        return text.strip()


__all__ = ["DcfFile", "DcfValue", "check_dcf", "concise_dcf", "read_concise_dcf", "read_dcf",
           "write_concise_dcf", "write_dcf"]
