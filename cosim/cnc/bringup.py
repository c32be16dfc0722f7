"""CiA 402 drive bring-up by SDO, as a CNC does it on a real drive (canopen on the bus).

:func:`bring_up` puts the drive in pre-operational, configures its PDOs exactly as CiA 301
prescribes (disable the PDO by COB-ID bit 31, clear the mapping count, write the entries, set
the count, enable), writes the interpolation period 0x60C2, the SYNC period 0x1006, the mode
0x6060, the scaling, the following error window, the heartbeat and (when given) the gains,
reads every value back, and starts the node. canopen swallows exceptions raised in its
callbacks and its ``op_mode`` setter does not raise, so only its plain SDO client is used and
every answer is checked here.

canopen's :class:`canopen.Network` runs a python-can Notifier thread on the bus. The CNC
keeps the bus for its raw-frame cyclic exchange afterwards, so the session stops the notifier
but never calls ``Network.disconnect()`` (which would shut the bus down).

With a virtual drive in the same process, run the drive's ``serving()`` context around these
calls: the SDO client blocks until the drive answers.
"""

from __future__ import annotations

import struct
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Self

import can
import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from cosim.cnc.drive_config import DriveConfig, interpolation_period
from cosim.errors import CommissioningError
from drivers.cia402 import OperationMode, modes_from_bits
from drivers.nmt import NmtCommand, consumer_entry
from drivers.od import (
    SERVO_DRIVE_EDS,
    DataType,
    ObjectDictionary,
    OdAccessError,
    OdEntry,
    Value,
)
from drivers.pdo import (
    COB_ID_INVALID,
    PDO_COUNT,
    RPDO_COMM_BASE,
    RPDO_MAP_BASE,
    TPDO_COMM_BASE,
    TPDO_MAP_BASE,
    MappingEntry,
    default_rpdo_cob_id,
    default_tpdo_cob_id,
)

#: CiA 402 device profile number in the low word of 0x1000.
PROFILE_402 = 402
#: Transmission type of the cyclic PDOs: synchronous, every SYNC (CiA 301 table 71).
SYNC_EVERY_CYCLE = 1
#: 0x2000 sub-index of each FirmwareGains field (see drivers/eds/servo_drive.eds).
GAIN_SUBINDEX = {
    "Kp": 1,
    "Ki": 2,
    "Ka": 3,
    "Kt": 4,
    "acc_gain_s": 5,
    "current_tau_s": 6,
    "Kv_pos": 7,
}
_NOTIFIER_CYCLE_S = 0.01  # canopen's default 1 s would make every session stop take 1 s


@dataclass(frozen=True)
class SdoWrite:
    """One SDO download of the bring-up.

    Attributes
    ----------
    index, subindex : int
        Object.
    value : int | float
        Value written.
    purpose : str
        What the write does (for the report).
    verify : bool
        Read it back afterwards (transient writes, such as disabling a PDO, are not).
    """

    index: int
    subindex: int
    value: int | float
    purpose: str
    verify: bool = True


@dataclass
class BringUpReport:
    """Outcome of :func:`bring_up`.

    Attributes
    ----------
    node_id : int
    device_type : int
        0x1000.
    vendor_id, product_code, revision : int
        0x1018.1..3.
    supported_modes : tuple[OperationMode, ...]
        From 0x6502.
    mode_display : int
        0x6061 after the mode write.
    writes : list[SdoWrite]
        Every SDO download, in order.
    read_back : dict[tuple[int, int], int | float]
        Values read back after the writes.
    sdo_transfers : int
        SDO uploads + downloads.
    wall_time_s : float
        Wall-clock duration (information only; simulation time does not advance).
    """

    node_id: int
    device_type: int = 0
    vendor_id: int = 0
    product_code: int = 0
    revision: int = 0
    supported_modes: tuple[OperationMode, ...] = ()
    mode_display: int = 0
    writes: list[SdoWrite] = field(default_factory=list)
    read_back: dict[tuple[int, int], Value] = field(default_factory=dict)
    sdo_transfers: int = 0
    wall_time_s: float = 0.0


def _pdo_writes(
    node_id: int,
    comm_base: int,
    map_base: int,
    pdos: Sequence[Sequence[tuple[int, int, int]]],
    cob_of: Callable[[int, int], int],
    kind: str,
) -> list[SdoWrite]:
    writes: list[SdoWrite] = []
    for n in range(1, PDO_COUNT + 1):
        comm, mapping = comm_base + n - 1, map_base + n - 1
        cob_id = cob_of(n, node_id)
        # CiA 301 §7.2.2.3: disable, clear the count, write the entries, set the count, enable.
        unused = n > len(pdos)
        writes.append(SdoWrite(comm, 1, cob_id | COB_ID_INVALID, f"{kind}{n} disable", unused))
        if n > len(pdos):
            continue
        entries = [MappingEntry(*e) for e in pdos[n - 1]]
        writes.append(SdoWrite(comm, 2, SYNC_EVERY_CYCLE, f"{kind}{n} transmission type"))
        writes.append(SdoWrite(mapping, 0, 0, f"{kind}{n} clear mapping", verify=False))
        for sub, entry in enumerate(entries, 1):
            writes.append(
                SdoWrite(
                    mapping,
                    sub,
                    entry.raw,
                    f"{kind}{n} entry {sub}: 0x{entry.index:04X}:{entry.subindex:02X}/{entry.bits}",
                )
            )
        writes.append(SdoWrite(mapping, 0, len(entries), f"{kind}{n} mapping count"))
        writes.append(SdoWrite(comm, 1, cob_id, f"{kind}{n} enable"))
    return writes


def bringup_writes(config: DriveConfig) -> list[SdoWrite]:
    """The SDO downloads of :func:`bring_up`, in order (pure; no bus traffic)."""
    node = config.node_id
    writes = _pdo_writes(
        node, RPDO_COMM_BASE, RPDO_MAP_BASE, config.rpdos, default_rpdo_cob_id, "RPDO"
    )
    writes += _pdo_writes(
        node, TPDO_COMM_BASE, TPDO_MAP_BASE, config.tpdos, default_tpdo_cob_id, "TPDO"
    )
    value, index = interpolation_period(config.cycle_us)
    writes += [
        SdoWrite(0x60C2, 1, value, "interpolation time period value"),
        SdoWrite(0x60C2, 2, index, "interpolation time index"),
        SdoWrite(0x1006, 0, config.cycle_us, "communication cycle period, µs"),
        SdoWrite(0x6060, 0, int(config.mode), f"modes of operation: {config.mode.name}"),
        SdoWrite(0x608F, 1, config.encoder_counts_per_rev, "encoder increments per revolution"),
    ]
    if config.manufacturer_objects:  # the virtual drive's scaling objects (its EDS)
        writes += [
            SdoWrite(0x2200, 1, config.scale_resolution_nm, "linear scale resolution, nm"),
            SdoWrite(0x2200, 2, config.feed_constant_nm, "feed constant, nm/rev"),
        ]
    writes += [
        SdoWrite(0x6076, 0, config.rated_torque_mNm, "motor rated torque, mN m"),
        SdoWrite(0x6065, 0, config.following_error_window_inc, "following error window, inc"),
        SdoWrite(0x6066, 0, config.following_error_timeout_ms, "following error time out, ms"),
        SdoWrite(0x1017, 0, config.heartbeat_ms, "producer heartbeat time, ms"),
    ]
    if config.heartbeat_consumer_ms:
        writes.append(
            SdoWrite(
                0x1016,
                1,
                consumer_entry(config.cnc_node_id, config.heartbeat_consumer_ms),
                f"consume CNC heartbeat (node {config.cnc_node_id})",
            )
        )
    if config.gains is not None:
        if config.manufacturer_objects:
            for name, sub in GAIN_SUBINDEX.items():
                writes.append(
                    SdoWrite(0x2000, sub, float(getattr(config.gains, name)), f"gain {name}"))
        writes.append(SdoWrite(0x6072, 0, config.max_torque_permille, "max torque, ‰"))
    return writes


class SdoSession:
    """A canopen SDO client on an existing bus, for one node (a context manager).

    Parameters
    ----------
    bus : can.BusABC
        The CNC's bus; it stays open after the session.
    node_id : int
        The drive.
    eds_path : Path
        EDS of the drive (types of the objects written and read).
    timeout_s : float
        SDO response timeout, s (wall clock: the peer answers from its own thread/process).

    Raises
    ------
    cosim.errors.CommissioningError
        From :meth:`write`, :meth:`read`, :meth:`nmt` on an abort, a timeout or a bus error;
        the message names the node, the object and the SDO abort code.
    """

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int,
        *,
        eds_path: Path | str = SERVO_DRIVE_EDS,
        timeout_s: float = 1.0,
    ) -> None:
        if not timeout_s > 0:
            raise CommissioningError(f"timeout_s={timeout_s!r} must be > 0")
        self.bus = bus
        self.node_id = node_id
        self.timeout_s = timeout_s
        self.types = ObjectDictionary.from_eds(eds_path, node_id)
        self.transfers = 0
        self._network: canopen.Network | None = None
        self._node: canopen.RemoteNode | None = None
        self._eds_path = Path(eds_path)

    def __enter__(self) -> Self:
        od = canopen.objectdictionary.import_od(str(self._eds_path), self.node_id)
        network = canopen.Network(self.bus)
        network.NOTIFIER_CYCLE = _NOTIFIER_CYCLE_S
        try:
            network.connect()
        except (can.CanError, ValueError) as err:  # e.g. the bus already has a Notifier
            raise CommissioningError(
                f"node {self.node_id}: cannot listen on bus {self.bus.channel_info}: {err}"
            ) from err
        node = canopen.RemoteNode(self.node_id, od)
        network.add_node(node)
        node.sdo.RESPONSE_TIMEOUT = self.timeout_s
        node.sdo.MAX_RETRIES = 1
        self._network, self._node = network, node
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        network = self._network
        self._network = self._node = None
        if network is not None and network.notifier is not None:
            network.notifier.stop(timeout=5.0)
            notifier_error = network.notifier.exception
            if notifier_error is not None and exc is None:
                raise CommissioningError(
                    f"node {self.node_id}: CAN receive thread failed: {notifier_error}"
                ) from notifier_error

    def _sdo(self) -> canopen.sdo.SdoClient:
        if self._node is None:
            raise CommissioningError(f"node {self.node_id}: SDO session used outside `with`")
        return self._node.sdo

    def _data_type(self, index: int, subindex: int, data_type: DataType | None) -> DataType:
        if data_type is not None:
            return DataType(data_type)
        try:
            return self.types.entry(index, subindex).data_type
        except OdAccessError as err:
            raise CommissioningError(
                f"node {self.node_id}: 0x{index:04X}:{subindex:02X} is not in "
                f"{self._eds_path.name}; pass data_type"
            ) from err

    def _codec(self, index: int, subindex: int, data_type: DataType | None) -> OdEntry:
        dt = self._data_type(index, subindex, data_type)
        return OdEntry(index, subindex, f"0x{index:04X}:{subindex:02X}", dt, "rw", 0)

    def write(
        self, index: int, subindex: int, value: Value, *, data_type: DataType | None = None
    ) -> None:
        """SDO download of ``value`` (encoded per the EDS type or ``data_type``)."""
        codec = self._codec(index, subindex, data_type)
        try:
            data = codec.encode(codec.check(value))
        except OdAccessError as err:
            raise CommissioningError(
                f"node {self.node_id}: refusing to write 0x{index:04X}:{subindex:02X} = "
                f"{value!r}: {err.message}"
            ) from err
        self._transfer(
            "write", index, subindex, value, lambda: self._sdo().download(index, subindex, data)
        )

    def read(self, index: int, subindex: int, *, data_type: DataType | None = None) -> Value:
        """SDO upload, decoded per the EDS type or ``data_type``."""
        codec = self._codec(index, subindex, data_type)
        data = self._transfer(
            "read", index, subindex, None, lambda: self._sdo().upload(index, subindex)
        )
        try:
            return codec.decode(bytes(data))
        except OdAccessError as err:
            raise CommissioningError(
                f"node {self.node_id}: read of 0x{index:04X}:{subindex:02X} returned "
                f"{bytes(data).hex()}: {err.message}"
            ) from err

    def _transfer(
        self,
        what: str,
        index: int,
        subindex: int,
        value: Value | None,
        call: Callable[[], bytes | None],
    ) -> bytes:
        where = f"0x{index:04X}:{subindex:02X}"
        action = f"SDO {what} {where}" + (f" = {value!r}" if value is not None else "")
        self.transfers += 1
        try:
            return call() or b""
        except SdoAbortedError as err:
            error = CommissioningError(
                f"node {self.node_id}: {action} aborted with SDO abort code 0x{err.code:08X} "
                f"({SdoAbortedError.CODES.get(err.code, 'unknown')})"
            )
            error.abort_code = err.code  # type: ignore[attr-defined]
            error.index = index  # type: ignore[attr-defined]
            error.subindex = subindex  # type: ignore[attr-defined]
            raise error from err
        except SdoCommunicationError as err:
            raise CommissioningError(
                f"node {self.node_id}: {action}: no valid SDO answer within {self.timeout_s} s "
                f"({err})"
            ) from err
        except can.CanError as err:
            raise CommissioningError(f"node {self.node_id}: {action}: CAN error {err}") from err

    def nmt(self, command: NmtCommand) -> None:
        """Send an NMT command to this node."""
        if self._node is None:
            raise CommissioningError(f"node {self.node_id}: SDO session used outside `with`")
        try:
            self._node.nmt.send_command(int(command))
        except can.CanError as err:
            raise CommissioningError(f"node {self.node_id}: NMT {command.name}: {err}") from err


def _same(written: Value, read: Value, data_type: DataType) -> bool:
    if data_type is DataType.REAL32:
        return struct.pack("<f", float(written)) == struct.pack("<f", float(read))
    return written == read


def bring_up(bus: can.BusABC, config: DriveConfig, *, timeout_s: float = 1.0) -> BringUpReport:
    """Configure one CiA 402 drive by SDO and start it (NMT operational).

    Parameters
    ----------
    bus : can.BusABC
        The CNC's bus (kept open for the cyclic exchange).
    config : DriveConfig
        What to configure.
    timeout_s : float
        SDO response timeout, s.

    Returns
    -------
    BringUpReport

    Raises
    ------
    cosim.errors.CommissioningError
        If the node is not a CiA 402 drive, does not support the mode, aborts a write (the
        message names the object and the abort code), or a read-back differs.
    """
    t0 = time.perf_counter()
    report = BringUpReport(node_id=config.node_id)
    node = config.node_id
    with SdoSession(bus, node, eds_path=config.eds_path, timeout_s=timeout_s) as sdo:
        sdo.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
        report.device_type = int(sdo.read(0x1000, 0))
        if report.device_type & 0xFFFF != PROFILE_402:
            raise CommissioningError(
                f"node {node}: device type 0x{report.device_type:08X} is not a CiA 402 device"
            )
        report.vendor_id = int(sdo.read(0x1018, 1))
        report.product_code = int(sdo.read(0x1018, 2))
        report.revision = int(sdo.read(0x1018, 3))
        report.supported_modes = modes_from_bits(int(sdo.read(0x6502, 0)))
        if config.mode not in report.supported_modes:
            raise CommissioningError(
                f"node {node}: mode {config.mode.name} is not in 0x6502 "
                f"({', '.join(m.name for m in report.supported_modes)})"
            )
        writes = bringup_writes(config)
        for w in writes:
            sdo.write(w.index, w.subindex, w.value)
            report.writes.append(w)
        for w in writes:
            if not w.verify:
                continue
            value = sdo.read(w.index, w.subindex)
            report.read_back[(w.index, w.subindex)] = value
            data_type = sdo.types.entry(w.index, w.subindex).data_type
            if not _same(w.value, value, data_type):
                raise CommissioningError(
                    f"node {node}: read-back of 0x{w.index:04X}:{w.subindex:02X} "
                    f"({w.purpose}) is {value!r}, wrote {w.value!r}"
                )
        report.mode_display = int(sdo.read(0x6061, 0))
        if report.mode_display != int(config.mode):
            raise CommissioningError(
                f"node {node}: 0x6061 shows mode {report.mode_display} after writing "
                f"0x6060 = {int(config.mode)}"
            )
        sdo.nmt(NmtCommand.START)
        report.sdo_transfers = sdo.transfers
    report.wall_time_s = time.perf_counter() - t0
    return report


def write_sdo(
    bus: can.BusABC,
    node_id: int,
    index: int,
    subindex: int,
    value: Value,
    *,
    data_type: DataType | None = None,
    eds_path: Path | str = SERVO_DRIVE_EDS,
    timeout_s: float = 1.0,
) -> None:
    """One SDO download (e.g. a gain change or starting the measuring function 0x2100.1).

    Raises
    ------
    cosim.errors.CommissioningError
        On an abort (naming object and abort code), a timeout or a value the EDS type cannot
        hold.
    """
    with SdoSession(bus, node_id, eds_path=eds_path, timeout_s=timeout_s) as sdo:
        sdo.write(index, subindex, value, data_type=data_type)


def read_sdo(
    bus: can.BusABC,
    node_id: int,
    index: int,
    subindex: int,
    *,
    data_type: DataType | None = None,
    eds_path: Path | str = SERVO_DRIVE_EDS,
    timeout_s: float = 1.0,
) -> Value:
    """One SDO upload, decoded per the EDS type (or ``data_type``).

    Raises
    ------
    cosim.errors.CommissioningError
        On an abort or a timeout.
    """
    with SdoSession(bus, node_id, eds_path=eds_path, timeout_s=timeout_s) as sdo:
        return sdo.read(index, subindex, data_type=data_type)
