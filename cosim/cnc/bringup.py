"""CiA 402 drive bring-up by SDO, as a CNC does it on a real drive (canopen on the bus).

:func:`bring_up` follows the drive's bring-up plan (:mod:`cosim.cnc.bringup_plan`, made from
its EDS; a drive the CNC cannot bring up is refused before a frame is sent). It puts the drive
in pre-operational, reads its identity 0x1018:01..04 (where the EDS has it), its supported
modes 0x6502 and, on a real drive, its rated torque 0x6076; configures its PDOs exactly as
CiA 301 prescribes (disable the PDO by COB-ID bit 31, clear the mapping count, write the
entries, set the count, enable; a fixed or kept mapping is read and compared instead); writes
the interpolation period 0x60C2, the SYNC period 0x1006, the mode 0x6060, the scaling, the
following error window, the heartbeat and (when given) the gains, as far as the EDS has them;
reads every value back, reads the RPDO objects the CNC does not drive (sent with the drive's
own value) and the factor group its EDS has (0x608F encoder increments, 0x6091 gear ratio,
0x6092 feed constant, 0x6076 rated torque: the drive's units,
:attr:`BringUpReport.units`), and starts the node. A drive given a DCF gets exactly the
DCF's values instead of the planned writes (same procedure, same reads).

:func:`switch_mode` takes a drive brought up with the RPDO of every mode of its run to
another of those modes: it writes only 0x6060 (and whatever else differs from the last
configuration), reads it back and reads the mode display; no NMT command, no PDO parameter.

canopen swallows exceptions raised in its callbacks and its ``op_mode`` setter does not
raise, so only its plain SDO client is used and every answer is checked here.

canopen's :class:`canopen.Network` runs a python-can Notifier thread on the bus. The CNC
keeps the bus for its raw-frame cyclic exchange afterwards, so the session stops the notifier
but never calls ``Network.disconnect()`` (which would shut the bus down).

With a virtual drive in the same process, run the drive's ``serving()`` context around these
calls: the SDO client blocks until the drive answers.
"""

from __future__ import annotations

import dataclasses
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Self

import can
import canopen
from canopen.sdo.exceptions import SdoAbortedError, SdoCommunicationError

from cosim.cnc.bringup_plan import (
    GAIN_SUBINDEX,
    SYNC_EVERY_CYCLE,
    BringUpPlan,
    SdoRead,
    SdoWrite,
    mode_name,
    plan_bringup,
    where,
)
from cosim.cnc.drive_config import DriveConfig
from cosim.errors import CommissioningError
from drivers.cia402 import OperationMode, modes_from_bits
from drivers.errors import DriversError
from drivers.nmt import NmtCommand
from drivers.od import (
    SERVO_DRIVE_EDS,
    DataType,
    ObjectDictionary,
    OdAccessError,
    OdEntry,
    Value,
)
from drivers.unit_scaling import SCALING_OBJECTS, DriveUnits

#: CiA 402 device profile number in the low word of 0x1000.
PROFILE_402 = 402
_NOTIFIER_CYCLE_S = 0.01  # canopen's default 1 s would make every session stop take 1 s


@dataclass
class BringUpReport:
    """Outcome of :func:`bring_up`.

    Attributes
    ----------
    node_id : int
    device_type : int
        0x1000.
    vendor_id, product_code, revision, serial_number : int or None
        0x1018.1..4; None where the EDS lacks the object or the drive aborted its read
        (then :attr:`skipped` says so).
    supported_modes : tuple[OperationMode, ...]
        From 0x6502 (empty when the EDS lacks it).
    mode_display : int or None
        0x6061 after the mode write (None when the EDS lacks it).
    writes : list[SdoWrite]
        Every SDO download, in order.
    read_back : dict[tuple[int, int], int | float]
        Values read back after the writes.
    skipped : list[str]
        What the bring-up left out and why (optional objects the EDS lacks or has read-only,
        identity objects the drive does not answer, ...), one line each.
    rated_torque_mNm : int or None
        0x6076 as read from a real drive (``manufacturer_objects`` false), the base of its ‰
        torques; None when written (our virtual drive) or not in its EDS.
    rpdo_values : dict[tuple[int, int], int | float]
        The drive's values of the RPDO objects the CNC does not drive (read after the
        writes; e.g. 0x6060 = the chosen mode); the cyclic exchange sends them.
    scaling_values : dict[tuple[int, int], int | float]
        The drive's values of the :data:`~drivers.unit_scaling.SCALING_OBJECTS` its EDS has
        (read, or read back after the CNC wrote them).
    units : DriveUnits or None
        The drive's units from :attr:`scaling_values`
        (:meth:`~cosim.cnc.drive_config.DriveConfig.units_of`, the machine file's for what the
        drive lacks): what :class:`~cosim.cnc.cyclic.CyclicAxis` scales with. None until the
        bring-up has read them.
    plan : BringUpPlan or None
        The plan the bring-up followed (after a mode switch: the plan of the new mode,
        whose writes are what the drive holds).
    switched : bool
        This is a mode switch (:func:`switch_mode`), not a bring-up: :attr:`writes` are
        the switch's only.
    sdo_transfers : int
        SDO uploads + downloads.
    wall_time_s : float
        Wall-clock duration (information only; simulation time does not advance).
    """

    node_id: int
    device_type: int = 0
    vendor_id: int | None = None
    product_code: int | None = None
    revision: int | None = None
    serial_number: int | None = None
    supported_modes: tuple[OperationMode, ...] = ()
    mode_display: int | None = None
    writes: list[SdoWrite] = field(default_factory=list)
    read_back: dict[tuple[int, int], Value] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    rated_torque_mNm: int | None = None
    rpdo_values: dict[tuple[int, int], Value] = field(default_factory=dict)
    scaling_values: dict[tuple[int, int], Value] = field(default_factory=dict)
    units: DriveUnits | None = None
    plan: BringUpPlan | None = None
    switched: bool = False
    sdo_transfers: int = 0
    wall_time_s: float = 0.0

    @property
    def identity(self) -> dict[str, str | None]:
        """0x1018 as read, in hex (``"0x0000009A"``; None where not read), for a summary."""
        return {name: None if value is None else f"0x{value:08X}" for name, value in (
            ("vendor_id", self.vendor_id), ("product_code", self.product_code),
            ("revision", self.revision), ("serial_number", self.serial_number))}


def bringup_writes(config: DriveConfig, *, rated_torque_mNm: int | None = None
                   ) -> list[SdoWrite]:
    """The SDO downloads of :func:`bring_up`, in order (pure; no bus traffic).

    Parameters
    ----------
    config : DriveConfig
        The drive.
    rated_torque_mNm : int, optional
        0x6076 as read from a real drive (see :func:`~cosim.cnc.bringup_plan.plan_bringup`).

    Raises
    ------
    cosim.cnc.bringup_plan.BringUpRefusedError
        If the CNC cannot bring the drive up from its EDS (every missing object named).
    """
    plan = plan_bringup(config, rated_torque_mNm=rated_torque_mNm)
    plan.raise_if_refused()
    return plan.writes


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

    @property
    def types_path(self) -> Path:
        """The EDS the object types come from."""
        return self._eds_path

    def __enter__(self) -> Self:
        # The SDO client transfers raw bytes; the types come from our own EDS parser, so a
        # vendor EDS that canopen's importer cannot read still works.
        od = canopen.ObjectDictionary()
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
                f"{self._eds_path.name}, the drive's EDS: the CNC does not know its type"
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
    cosim.cnc.bringup_plan.BringUpRefusedError
        Before any frame is sent, if the CNC cannot bring the drive up from its EDS (every
        missing or refused object named).
    cosim.errors.CommissioningError
        If the node is not a CiA 402 drive, does not support the mode, aborts a write (the
        message names the object and the abort code), a read-back differs, or a fixed or kept
        PDO mapping on the drive is not the one its EDS gives.
    """
    t0 = time.perf_counter()
    plan = plan_bringup(config)
    plan.raise_if_refused()
    report = BringUpReport(node_id=config.node_id, plan=plan)
    node = config.node_id
    with SdoSession(bus, node, eds_path=config.eds_path, timeout_s=timeout_s) as sdo:
        sdo.nmt(NmtCommand.ENTER_PRE_OPERATIONAL)
        report.skipped = list(plan.skipped)
        for r in plan.reads:
            if not r.after_writes:
                _take(report, r, _read(sdo, r, report), config)
        if report.rated_torque_mNm is not None:  # 0x6072 in ‰ of the drive's own
            plan = plan_bringup(config, rated_torque_mNm=report.rated_torque_mNm)
            plan.raise_if_refused()
            report.plan = plan
        writes = plan.writes
        for w in writes:
            sdo.write(w.index, w.subindex, w.value)
            report.writes.append(w)
        last = {(w.index, w.subindex): n for n, w in enumerate(writes)}
        for n, w in enumerate(writes):
            if not w.verify or last[(w.index, w.subindex)] != n:
                continue  # a transient write, or one a later write replaced
            value = sdo.read(w.index, w.subindex)
            report.read_back[(w.index, w.subindex)] = value
            data_type = sdo.types.entry(w.index, w.subindex).data_type
            if not _same(w.value, value, data_type):
                raise CommissioningError(
                    f"node {node}: read-back of 0x{w.index:04X}:{w.subindex:02X} "
                    f"({w.purpose}) is {value!r}, wrote {w.value!r}"
                )
        for r in plan.reads:
            if r.after_writes:
                _take(report, r, _read(sdo, r, report), config)
        report.scaling_values.update({key: value for key, value in report.read_back.items()
                                      if key in SCALING_OBJECTS})
        try:
            report.units = config.units_of(report.scaling_values,
                                           own_objects=plan.own_objects)
        except (DriversError, ValueError) as err:
            raise CommissioningError(
                f"node {node}: the drive's scaling objects give no valid unit: {err}"
            ) from err
        sdo.nmt(NmtCommand.START)
        report.sdo_transfers = sdo.transfers
    report.wall_time_s = time.perf_counter() - t0
    return report


def final_values(writes: list[SdoWrite], read_back: dict[tuple[int, int], Value] | None = None
                 ) -> dict[tuple[int, int], Value]:
    """What each object written holds after ``writes``: the last value written (a transient
    write, such as disabling a PDO before its mapping changes, is overwritten by the later
    one), or its read-back where ``read_back`` has it (a REAL32 as the drive stores it)."""
    out: dict[tuple[int, int], Value] = {}
    for w in writes:
        out[(w.index, w.subindex)] = w.value
    if read_back:
        out.update({key: value for key, value in read_back.items() if key in out})
    return out


def switch_mode(bus: can.BusABC, previous: BringUpReport, config: DriveConfig, *,
                timeout_s: float = 1.0) -> BringUpReport:
    """Switch a drive that :func:`bring_up` configured to ``config`` (the same PDO layout,
    another mode of its run): write only what differs from the last configuration (0x6060,
    and any parameter that changed), read it back, read the mode display 0x6061 and the
    RPDO objects the CNC does not drive. No NMT command: the drive stays operational.

    Parameters
    ----------
    bus : can.BusABC
        The CNC's bus.
    previous : BringUpReport
        The report of the drive's last bring-up or switch (its plan is what the drive has).
    config : DriveConfig
        The drive in its new mode; ``config.pdo_layout`` must be the previous one's.
    timeout_s : float
        SDO response timeout, s.

    Returns
    -------
    BringUpReport
        The previous report with this switch's writes, read-backs, mode display and RPDO
        values (``switched`` set).

    Raises
    ------
    cosim.cnc.bringup_plan.BringUpRefusedError
        If the plan of ``config`` is refused (nothing is sent).
    cosim.errors.CommissioningError
        If the layouts differ, on an SDO abort, or when a read-back or the mode display
        differs from what was written.
    """
    t0 = time.perf_counter()
    old_plan = previous.plan
    if old_plan is None or old_plan.config.pdo_layout != config.pdo_layout:
        raise CommissioningError(f"node {config.node_id}: a mode switch keeps the PDO layout; "
                                 "this one needs a bring-up")
    plan = plan_bringup(config, rated_torque_mNm=previous.rated_torque_mNm)
    plan.raise_if_refused()
    had = final_values(old_plan.writes)
    last = {(w.index, w.subindex): w for w in plan.writes if w.verify
            and not 0x1400 <= w.index < 0x1C00}  # no PDO parameter: the layout is the same
    changed = [w for key, w in last.items() if key not in had or had[key] != w.value]
    report = dataclasses.replace(
        previous, plan=plan, writes=[], read_back={}, skipped=[], switched=True,
        rpdo_values=dict(previous.rpdo_values), sdo_transfers=0)
    node = config.node_id
    with SdoSession(bus, node, eds_path=config.eds_path, timeout_s=timeout_s) as sdo:
        for w in changed:
            sdo.write(w.index, w.subindex, w.value)
            report.writes.append(w)
        for w in changed:
            value = sdo.read(w.index, w.subindex)
            report.read_back[(w.index, w.subindex)] = value
            if not _same(w.value, value, sdo.types.entry(w.index, w.subindex).data_type):
                raise CommissioningError(
                    f"node {node}: read-back of 0x{w.index:04X}:{w.subindex:02X} "
                    f"({w.purpose}) is {value!r}, wrote {w.value!r}")
        for r in plan.reads:
            if r.after_writes and ((r.index, r.subindex) == (0x6061, 0)
                                   or (r.index, r.subindex) in plan.rpdo_values):
                _take(report, r, _read(sdo, r, report), config)
        report.sdo_transfers = sdo.transfers
    report.wall_time_s = time.perf_counter() - t0
    return report


def _read(sdo: SdoSession, r: SdoRead, report: BringUpReport) -> Value | None:
    """One planned read; an optional one the drive aborts is reported, not fatal."""
    try:
        value = sdo.read(r.index, r.subindex, data_type=r.data_type)
    except CommissioningError as err:
        code = getattr(err, "abort_code", None)
        if r.needed or code is None:  # a needed object, or no answer at all
            raise
        report.skipped.append(
            f"{where(r.index, r.subindex)} {r.purpose}: the drive aborted the read with SDO "
            f"abort code 0x{code:08X}; not read"
        )
        return None
    if r.expected is not None and value != r.expected:
        shown = f"0x{value:08X}" if isinstance(value, int) else repr(value)
        raise CommissioningError(
            f"node {sdo.node_id}: 0x{r.index:04X}:{r.subindex:02X} ({r.purpose}) reads "
            f"{shown} on the drive, its EDS ({sdo.types_path.name}) gives "
            f"0x{r.expected:08X}: the CNC would decode the PDO wrongly"
        )
    return value


def _take(report: BringUpReport, r: SdoRead, value: Value | None, config: DriveConfig
          ) -> None:
    """Put a read value where it belongs in ``report``, and check what must hold."""
    node = config.node_id
    if value is None:
        return
    key = (r.index, r.subindex)
    if key in SCALING_OBJECTS:
        report.scaling_values[key] = value
    if key == (0x1000, 0):
        report.device_type = int(value)
        if report.device_type & 0xFFFF != PROFILE_402:
            # Some CiA 402 drives report another profile number; the objects the CNC needs
            # were checked in the drive's EDS by the bring-up plan, so say it and go on.
            report.skipped.append(
                f"0x1000 device type: node {node} reports 0x{report.device_type:08X}, profile "
                f"{report.device_type & 0xFFFF} and not {PROFILE_402} (CiA 402); the CNC goes "
                "on with the CiA 402 objects its EDS has"
            )
    elif r.index == 0x1018:
        field_name = {1: "vendor_id", 2: "product_code", 3: "revision",
                      4: "serial_number"}.get(r.subindex)
        if field_name is not None:
            setattr(report, field_name, int(value))
    elif key == (0x6502, 0):
        report.supported_modes = modes_from_bits(int(value))
        if config.mode not in report.supported_modes:
            raise CommissioningError(
                f"node {node}: mode {config.mode.name} is not in 0x6502 "
                f"({', '.join(m.name for m in report.supported_modes) or 'no mode'})"
            )
    elif key == (0x6076, 0):
        report.rated_torque_mNm = int(value)
        if report.rated_torque_mNm <= 0:
            report.skipped.append(
                f"0x6076 motor rated torque reads {value!r} on the drive; the CNC takes "
                f"rated_torque_Nm = {config.rated_torque_Nm:g} N m")
            report.rated_torque_mNm = None
    elif key == (0x608F, 1):
        if int(value) != config.encoder_counts_per_rev:
            report.skipped.append(
                f"0x608F:01 encoder increments reads {value!r} on the drive, the machine file "
                f"has encoder_counts_per_rev = {config.encoder_counts_per_rev}; the CNC takes "
                "the drive's units")
    elif key in SCALING_OBJECTS:
        pass  # the units, decided after the reads
    elif key == (0x6061, 0):
        report.mode_display = int(value)
        if report.mode_display != int(config.mode):
            raise CommissioningError(
                f"node {node}: 0x6061 shows mode {mode_name(report.mode_display)} after "
                f"writing 0x6060 = {int(config.mode)} ({config.mode.name})"
            )
    elif r.after_writes:  # an RPDO object the CNC does not drive
        report.rpdo_values[key] = value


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


__all__ = [
    "GAIN_SUBINDEX",  # re-exported from cosim.cnc.bringup_plan
    "PROFILE_402",
    "SYNC_EVERY_CYCLE",
    "BringUpReport",
    "SdoSession",
    "SdoWrite",
    "bring_up",
    "bringup_writes",
    "final_values",
    "read_sdo",
    "switch_mode",
    "write_sdo",
]
