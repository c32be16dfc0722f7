"""What the CNC configures in one CiA 402 drive at bring-up (:class:`DriveConfig`).

The PDO layout comes from the drive's EDS (the single source of truth, :func:`eds_pdos`):
the number of RPDOs and TPDOs is what the EDS has (0x1400../0x1600.., 0x1800../0x1A00..), and
a mapping whose entries are read-only there (a fixed mapping) is kept and decoded through.

**One RPDO per cyclic mode.** A run may switch its drives between cyclic modes (the
commissioning measures the mechanics in CST, then the velocity loop in CSV). Each mode the
run uses (:attr:`DriveConfig.mode` and :attr:`DriveConfig.modes`) gets an RPDO of its own,
all enabled at bring-up at their own COB-IDs, so that a mode switch writes only 0x6060 and
the CNC then sends the mode's own RPDO; the layout, and with it the DBC of the traffic, stays
the same for the whole run. By default a mode's RPDO is the EDS default RPDO that maps the
controlword and the mode's target (CSP 0x607A, CSV 0x60FF, CST 0x6071, interpolated position
0x60C1.1), at its own number (on our drive RPDO1 CSP, COB-ID 0x200 + node, RPDO2 CSV 0x300 +
node, RPDO3 CST 0x400 + node); a mode that no default RPDO carries gets the controlword and
its target mapped into the first writable RPDO that no other mode of the run takes. A drive
with too few RPDOs for every mode of the run gives the modes it can (``mode`` first) and lists
the others in :attr:`DriveConfig.unmapped_modes`: switching to one of those re-maps the
RPDOs (a full bring-up).

A machine file's own mapping (``rpdo``) numbers its RPDOs 1.. in its order; the CNC sends,
in each mode, the first of them that maps the controlword and the mode's target. The TPDOs
are the EDS default TPDOs that are enabled and not empty, or the machine file's
(``tpdo``), the same in every mode. With ``keep_mapping`` the drive's own default mapping
is used as it is, at its own PDO numbers; with ``dcf`` the layout a device configuration
file gives (:mod:`cosim.cnc.dcf`). What the EDS lacks for the mode is not raised here:
:func:`cosim.cnc.bringup_plan.plan_bringup` lists every missing object in one refusal.

Scaling follows the drive's units: position in motor encoder increments (0x608F), the
feed constant (0x2200.2, nm/rev) converts increments to metres of table travel, the linear
scale reads in increments of 0x2200.1 nm, torque in ‰ of the rated torque 0x6076 (mN m).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping as AbcMapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from cosim.errors import DcfError, ScenarioError
from drivers.busload import PeriodicFrame
from drivers.cia402 import MODE_TARGET, OperationMode
from drivers.firmware_api import FirmwareGains
from drivers.od import (
    SERVO_DRIVE_EDS,
    DataType,
    ObjectDictionary,
    OdAccessError,
    Value,
    type_bits,
)
from drivers.pdo import (
    COB_ID_MASK_11,
    MAX_ENTRIES,
    MAX_PDO_BITS,
    RPDO_COMM_BASE,
    RPDO_FUNCTION_CODES,
    RPDO_MAP_BASE,
    TPDO_COMM_BASE,
    TPDO_FUNCTION_CODES,
    TPDO_MAP_BASE,
    cob_id_valid,
)
from drivers.unit_scaling import SCALING_OBJECTS, DriveUnits

#: (index, sub-index, bits) of one mapped object.
MappingTuple = tuple[int, int, int]
#: One PDO mapping.
Mapping = tuple[MappingTuple, ...]

CONTROLWORD = (0x6040, 0, 16)
STATUSWORD = (0x6041, 0, 16)
POSITION_ACTUAL = (0x6064, 0, 32)
_DRIVE_TICK_US = 125  # the bus cycle is a whole number of drive ticks (docs/architecture.md "Time")


def interpolation_period(cycle_us: int) -> tuple[int, int]:
    """0x60C2 (value, index) with value · 10^index s = ``cycle_us`` µs, value ≤ 255.

    Raises
    ------
    cosim.errors.ScenarioError
        If the period cannot be coded with an index in −6..−3.
    """
    for index in (-3, -4, -5, -6):
        scale = 10 ** (index + 6)  # µs per unit of the value
        if cycle_us % scale == 0 and cycle_us // scale <= 255:
            return cycle_us // scale, index
    raise ScenarioError(f"cycle_us={cycle_us} cannot be coded in 0x60C2 (value ≤ 255)")


#: PDOs per direction CiA 301 allows (0x1400..0x15FF, 0x1800..0x19FF).
_MAX_PDOS = 512


@dataclass(frozen=True)
class EdsPdo:
    """One PDO as the drive's EDS defines it.

    Attributes
    ----------
    kind : {"RPDO", "TPDO"}
        Direction (RPDO: CNC to drive).
    number : int
        PDO number, 1-based (0x1400 + number − 1 is its communication parameter).
    comm_index, map_index : int
        Communication and mapping parameter objects.
    can_id : int
        11-bit CAN-ID of the default COB-ID (``$NODEID`` resolved); 0 when the EDS gives none.
    cob_flags : int
        Bits 29 and 30 of the default COB-ID (extended frame, no RTR), kept when the CNC
        writes the COB-ID.
    enabled : bool
        The default COB-ID is valid (bit 31 clear).
    mapping : tuple of (index, sub-index, bits)
        The default mapping (sub-index 0 entries of the mapping parameter).
    fixed : bool
        The mapping cannot be written: sub-index 0 or an entry is not writable in the EDS.
    capacity : int
        Entry sub-indices of the mapping parameter in the EDS (at most 8).
    transmission_type : int or None
        Default transmission type (sub-index 2), None when the EDS has none.
    cob_writable, transmission_writable : bool
        Sub-index 1 / 2 of the communication parameter is writable.
    """

    kind: Literal["RPDO", "TPDO"]
    number: int
    comm_index: int
    map_index: int
    can_id: int
    cob_flags: int
    enabled: bool
    mapping: Mapping
    fixed: bool
    capacity: int
    transmission_type: int | None
    cob_writable: bool
    transmission_writable: bool

    @property
    def name(self) -> str:
        """``RPDO1``, ``TPDO2``, ..."""
        return f"{self.kind}{self.number}"


def pdo_can_id(kind: Literal["RPDO", "TPDO"], number: int, node_id: int, eds_can_id: int = 0
               ) -> int:
    """CAN-ID of PDO ``number`` of ``node_id``: the predefined connection set for PDOs 1..4
    (CiA 301 §7.3.5), else the CAN-ID of the EDS default COB-ID."""
    codes = RPDO_FUNCTION_CODES if kind == "RPDO" else TPDO_FUNCTION_CODES
    if 1 <= number <= len(codes):
        return codes[number - 1] + node_id
    return eds_can_id


def eds_pdos(od: ObjectDictionary, *, rx: bool) -> tuple[EdsPdo, ...]:
    """The RPDOs (``rx``) or TPDOs of an EDS: every number whose communication and mapping
    parameters both exist, in number order, with their defaults and access rights."""
    comm_base, map_base = (RPDO_COMM_BASE, RPDO_MAP_BASE) if rx else (TPDO_COMM_BASE,
                                                                     TPDO_MAP_BASE)
    kind: Literal["RPDO", "TPDO"] = "RPDO" if rx else "TPDO"
    result: list[EdsPdo] = []
    for n in range(_MAX_PDOS):
        comm, mapping = comm_base + n, map_base + n
        if comm not in od.objects or mapping not in od.objects:
            continue
        subs = od.objects[mapping].subs
        entry_subs = sorted(s for s in subs if 1 <= s <= MAX_ENTRIES)
        count = int(subs[0].default) if 0 in subs and isinstance(subs[0].default, int) else 0
        entries: list[MappingTuple] = []
        for s in range(1, count + 1):
            if s not in subs or not isinstance(subs[s].default, int):
                break
            raw = int(subs[s].default)
            entries.append(((raw >> 16) & 0xFFFF, (raw >> 8) & 0xFF, raw & 0xFF))
        fixed = 0 not in subs or not subs[0].writable or any(
            not subs[s].writable for s in entry_subs)
        comm_subs = od.objects[comm].subs
        cob = comm_subs.get(1)
        cob_default = int(cob.default) if cob is not None and isinstance(cob.default, int) else 0
        kind_of = comm_subs.get(2)
        transmission = (int(kind_of.default) if kind_of is not None
                        and isinstance(kind_of.default, int) else None)
        result.append(EdsPdo(
            kind=kind, number=n + 1, comm_index=comm, map_index=mapping,
            can_id=cob_default & COB_ID_MASK_11, cob_flags=cob_default & (3 << 29),
            enabled=cob is not None and cob_id_valid(cob_default), mapping=tuple(entries),
            fixed=fixed, capacity=len(entry_subs), transmission_type=transmission,
            cob_writable=cob is not None and cob.writable,
            transmission_writable=kind_of is not None and kind_of.writable,
        ))
    return tuple(result)


def object_bits(od: ObjectDictionary, index: int, subindex: int = 0) -> int | None:
    """Bits of ``index:subindex`` in the EDS (a dummy entry 0x0001..0x0007 has the size of
    its data type); None when the object is absent or not of a fixed size."""
    if index < 0x20 and (index, subindex) not in od:
        try:
            return type_bits(DataType(index))
        except ValueError:
            return None
    if (index, subindex) not in od:
        return None
    return od.entry(index, subindex).bits


def initial_rpdo_value(od: ObjectDictionary, mode: OperationMode, index: int, subindex: int
                       ) -> int | float:
    """What the CNC sends for an RPDO object it does not drive until the bring-up has read the
    drive's value: 0x6060 the chosen mode, another object its EDS default (0 for a dummy
    entry or an object of no numeric default)."""
    if (index, subindex) == (0x6060, 0):
        return int(mode)
    if (index, subindex) in od:
        value = od.get(index, subindex)
        if isinstance(value, (int, float)):
            return value
    return 0


def has_own_objects(od: ObjectDictionary) -> bool:
    """Whether ``od`` has our own drive's manufacturer objects with our layout
    (:func:`drivers.virtual_drive.own_object_mismatches` finds nothing): then 0x2200 is our
    scaling (see :meth:`drivers.unit_scaling.DriveUnits.from_values`)."""
    from drivers.virtual_drive import own_object_mismatches

    return own_object_mismatches(od) == []


def _carries(mapping: Mapping, *objects: tuple[int, int]) -> bool:
    mapped = {(e[0], e[1]) for e in mapping}
    return all(o in mapped for o in objects)


def _carries_mode(mapping: Mapping, mode: OperationMode) -> bool:
    """The mapping carries the controlword and ``mode``'s target."""
    return _carries(mapping, (0x6040, 0), MODE_TARGET[mode])


def _own_tpdos(od: ObjectDictionary) -> tuple[Mapping, Mapping]:
    """The CNC's own TPDO layout from the objects the EDS has: TPDO1 statusword, position
    actual value (and torque actual value), TPDO2 velocity actual value."""

    def mappable(index: int) -> MappingTuple | None:
        bits = object_bits(od, index)
        if bits is None or not od.entry(index, 0).pdo_mappable:
            return None
        return (index, 0, bits)

    first = [m for m in (mappable(0x6041), mappable(0x6064), mappable(0x6077)) if m]
    second = [m for m in (mappable(0x606C),) if m]
    return tuple(first), tuple(second)


#: The PDO parameter objects (communication and mapping, CiA 301 0x1400..0x1BFF).
PDO_PARAMETERS = range(0x1400, 0x1C00)


def overlay_values(od: ObjectDictionary, values: AbcMapping[tuple[int, int], Value]) -> None:
    """Make ``values`` (e.g. a DCF's ParameterValues) the defaults and values of their
    objects in ``od``, so that :func:`eds_pdos` and the EDS defaults read what a device
    configuration holds. Objects ``od`` lacks are left out (the DCF check names them)."""
    for (index, subindex), value in values.items():
        if (index, subindex) in od:
            entry = od.entry(index, subindex)
            entry.default = value
            entry.value = value


@dataclass
class _Assignment:
    """The RPDO one or more modes of the run are sent in (see :func:`_allocate`)."""

    mapping: Mapping
    modes: list[OperationMode]


@dataclass(frozen=True)
class DriveConfig:
    """Bring-up configuration of one drive.

    Parameters
    ----------
    node_id : int
        CANopen node-ID, 1..127.
    mode : OperationMode
        CSP, CSV, CST or interpolated position (0x6060): the mode the drive is brought up
        and runs in.
    rpdo : tuple of mappings, optional
        RPDO1.. mappings (tuples of (index, sub, bits)), as the machine file gives them; None:
        from the EDS, one RPDO per mode of the run (module docstring). The resolved layout is
        :attr:`rpdos`.
    tpdo : tuple of mappings, optional
        TPDO1.. mappings; None: the EDS's enabled TPDOs (resolved: :attr:`tpdos`).
    cycle_us : int
        Bus cycle, µs (0x1006, 0x60C2); a multiple of the 125 µs drive tick.
    heartbeat_ms : int
        Drive heartbeat producer time 0x1017, ms (0 off).
    following_error_window_m : float
        0x6065 in metres of table travel (converted to increments).
    following_error_timeout_ms : int
        0x6066, ms.
    encoder_counts_per_rev : int
        Motor encoder increments per revolution (0x608F.1).
    feed_constant_m_per_rev : float
        Table travel per motor revolution, m (0x2200.2 in nm).
    scale_resolution_m : float
        Linear scale resolution, m (0x2200.1 in nm).
    rated_torque_Nm : float
        Motor rated torque 0x6076 (in mN m), the base of all torque values in ‰.
    gains : FirmwareGains, optional
        Written to 0x2000 and 0x6072 when given.
    cnc_node_id : int
        Node-ID of the CNC's own heartbeat.
    heartbeat_consumer_ms : int
        Drive's consumer time for the CNC heartbeat (0x1016.1), ms; 0 off.
    eds_path : Path
        The drive's EDS.
    manufacturer_objects : bool
        Write the virtual drive's manufacturer objects at bring-up (0x2200 scale resolution
        and feed constant, 0x2000 gains) and its rated torque 0x6076. False for a real drive,
        whose manufacturer objects differ: the CNC then keeps the scaling to itself, the
        drive keeps its own tuning, and 0x6076 is read, never written (it is the base of the
        drive's ‰ torques).
    keep_mapping : bool
        Keep the drive's own PDO mapping (the EDS defaults, at their own PDO numbers): the
        CNC writes no mapping parameter, only enables the PDOs it uses (synchronous) and
        disables the others. ``rpdo`` and ``tpdo`` must then be None.
    quick_stop_decel_m_s2 : float
        Quick-stop deceleration written to 0x6085 (in the drive's position units/s²), m/s²
        of table travel; 0: not written (the drive keeps its own).
    modes : tuple of OperationMode
        The other cyclic modes the run switches the drive to: each gets an RPDO of its own
        at bring-up (module docstring), so that a switch writes only 0x6060
        (:meth:`for_mode`). Empty: ``mode`` only.
    dcf : Path, optional
        A device configuration file (CiA 306) of this drive: the bring-up writes exactly
        its ``ParameterValue`` entries instead of planning its own writes, and the PDO
        layout is the one it gives (its enabled PDOs at their numbers and CAN-IDs). It is
        checked against ``eds_path`` (:func:`cosim.cnc.dcf.check_dcf`). ``rpdo``, ``tpdo``
        and ``keep_mapping`` must then be unset.

    Attributes
    ----------
    rpdos, tpdos : tuple of mappings
        The resolved PDO mappings the CNC sends and decodes.
    rpdo_numbers, tpdo_numbers : tuple of int
        The PDO number of each resolved mapping.
    rpdo_cob_ids, tpdo_cob_ids : tuple of int
        Their CAN-IDs.
    rpdo_modes : tuple of tuple of OperationMode
        For each of :attr:`rpdos`, the modes it is sent in (empty: an RPDO of the machine
        file's or of the DCF that carries no mode's target; the CNC never sends it).
    run_modes : tuple of OperationMode
        The modes with an RPDO in this layout, in ascending 0x6060 value.
    unmapped_modes : tuple of OperationMode
        The modes of :attr:`modes` the drive has no RPDO left for: a switch to one re-maps.
    dcf_values : tuple of (index, sub-index, value)
        The DCF's checked ``ParameterValue`` entries (with ``dcf``), in index order.
    rpdo_from_eds, tpdo_from_eds : bool
        The mappings come from the EDS (not from ``rpdo`` / ``tpdo``).

    Raises
    ------
    cosim.errors.ScenarioError
        On any invalid field; the message names it and its value
        (:class:`cosim.errors.DcfError` for a DCF that does not fit the drive).
    """

    node_id: int
    mode: OperationMode = OperationMode.CSV
    rpdo: tuple[Mapping, ...] | None = None
    tpdo: tuple[Mapping, ...] | None = None
    cycle_us: int = 1000
    heartbeat_ms: int = 100
    following_error_window_m: float = 1.25e-3
    following_error_timeout_ms: int = 10
    encoder_counts_per_rev: int = 1 << 20
    feed_constant_m_per_rev: float = 0.020
    scale_resolution_m: float = 10e-9
    rated_torque_Nm: float = 10.0
    gains: FirmwareGains | None = None
    cnc_node_id: int = 0x7F
    heartbeat_consumer_ms: int = 0
    eds_path: Path = field(default=SERVO_DRIVE_EDS)
    manufacturer_objects: bool = True
    keep_mapping: bool = False
    quick_stop_decel_m_s2: float = 0.0
    modes: tuple[OperationMode, ...] = ()
    dcf: Path | None = None
    rpdos: tuple[Mapping, ...] = field(init=False, default=())
    tpdos: tuple[Mapping, ...] = field(init=False, default=())
    rpdo_numbers: tuple[int, ...] = field(init=False, default=())
    tpdo_numbers: tuple[int, ...] = field(init=False, default=())
    rpdo_cob_ids: tuple[int, ...] = field(init=False, default=())
    tpdo_cob_ids: tuple[int, ...] = field(init=False, default=())
    rpdo_modes: tuple[tuple[OperationMode, ...], ...] = field(init=False, default=())
    run_modes: tuple[OperationMode, ...] = field(init=False, default=())
    unmapped_modes: tuple[OperationMode, ...] = field(init=False, default=())
    dcf_values: tuple[tuple[int, int, Value], ...] = field(init=False, default=(),
                                                         repr=False)
    rpdo_from_eds: bool = field(init=False, default=True)
    tpdo_from_eds: bool = field(init=False, default=True)

    def __post_init__(self) -> None:
        if not isinstance(self.node_id, int) or not 1 <= self.node_id <= 127:
            raise ScenarioError(f"node_id={self.node_id!r} must be an int in 1..127")
        if not 1 <= self.cnc_node_id <= 127 or self.cnc_node_id == self.node_id:
            raise ScenarioError(
                f"cnc_node_id={self.cnc_node_id!r} must be in 1..127 and differ from node_id"
            )
        mode = _cyclic_mode(self.mode, "mode")
        object.__setattr__(self, "mode", mode)
        modes = tuple(_cyclic_mode(m, "modes") for m in self.modes)
        object.__setattr__(self, "modes", modes)
        object.__setattr__(self, "eds_path", Path(self.eds_path))
        if not self.eds_path.is_file():
            raise ScenarioError(f"eds_path={str(self.eds_path)!r} does not exist")
        od = ObjectDictionary.from_eds(self.eds_path, self.node_id)
        self._check_timing()
        self._check_scaling()
        decel = self.quick_stop_decel_m_s2
        if not (isinstance(decel, (int, float)) and math.isfinite(decel) and decel >= 0):
            raise ScenarioError(f"quick_stop_decel_m_s2={decel!r} must be finite and >= 0")
        if self.keep_mapping and (self.rpdo is not None or self.tpdo is not None):
            raise ScenarioError(
                "keep_mapping=True keeps the drive's own PDO mapping: rpdo and tpdo must be "
                f"empty (rpdo={self.rpdo}, tpdo={self.tpdo})"
            )
        if self.dcf is not None:
            self._take_dcf(od)
        rx_pdos, tx_pdos = eds_pdos(od, rx=True), eds_pdos(od, rx=False)
        wanted = sorted({mode, *modes})
        if self.rpdo is not None:
            rpdo = self._normalise("rpdo", self.rpdo, od, rx=True, limit=len(rx_pdos))
            numbers = [p.number for p in rx_pdos[:len(rpdo)]]
            assigned = self._modes_of(dict(zip(numbers, rpdo, strict=True)), wanted)
            if mode not in {m for a in assigned.values() for m in a.modes}:
                missing = next((o for o in ((0x6040, 0), MODE_TARGET[mode])
                                if not any(_carries(m, o) for m in rpdo)), MODE_TARGET[mode])
                raise ScenarioError(
                    f"rpdo mapping {self.rpdo} lacks 0x{missing[0]:04X} needed for {mode.name}"
                )
        elif self.dcf is not None:  # every mode its RPDOs carry: switches stay within them
            assigned = self._own_rpdos(rx_pdos, sorted(MODE_TARGET))
        elif self.keep_mapping:
            assigned = self._own_rpdos(rx_pdos, wanted)
        else:
            assigned = self._default_rpdos(od, rx_pdos, wanted, mode)
        if self.tpdo is not None:
            tpdo = self._normalise("tpdo", self.tpdo, od, rx=False, limit=len(tx_pdos))
            tx_numbers = tuple(p.number for p in tx_pdos[:len(tpdo)])
        else:
            tpdo, tx_numbers = self._default_tpdo(od, tx_pdos)
        rx_numbers = tuple(sorted(assigned))
        rpdo_modes = tuple(tuple(sorted(assigned[n].modes)) for n in rx_numbers)
        set_ = object.__setattr__
        set_(self, "rpdos", tuple(assigned[n].mapping for n in rx_numbers))
        set_(self, "tpdos", tpdo)
        set_(self, "rpdo_numbers", rx_numbers)
        set_(self, "tpdo_numbers", tx_numbers)
        set_(self, "rpdo_modes", rpdo_modes)
        run_modes = tuple(sorted({m for ms in rpdo_modes for m in ms}))
        set_(self, "run_modes", run_modes)
        set_(self, "unmapped_modes", tuple(m for m in wanted if m not in run_modes))
        own_ids = self.dcf is not None  # a DCF's COB-IDs are what the drive is given
        rx_ids = {p.number: p.can_id for p in rx_pdos}
        tx_ids = {p.number: p.can_id for p in tx_pdos}
        set_(self, "rpdo_cob_ids", tuple(
            rx_ids[n] if own_ids else pdo_can_id("RPDO", n, self.node_id, rx_ids[n])
            for n in rx_numbers))
        set_(self, "tpdo_cob_ids", tuple(
            tx_ids[n] if own_ids else pdo_can_id("TPDO", n, self.node_id, tx_ids[n])
            for n in tx_numbers))
        set_(self, "rpdo_from_eds", self.rpdo is None)
        set_(self, "tpdo_from_eds", self.tpdo is None)
        # A machine file's own TPDOs must carry what the CNC reads; what the EDS defaults
        # lack is refused by the bring-up plan (every object in one message).
        if not self.tpdo_from_eds:
            tx_objects = {e[:2] for pdo in self.tpdos for e in pdo}
            for needed in (STATUSWORD, POSITION_ACTUAL):
                if needed[:2] not in tx_objects:
                    raise ScenarioError(f"tpdo mapping {self.tpdo} lacks 0x{needed[0]:04X}")
        if self.gains is not None:
            self._check_gains(self.gains)

    def _take_dcf(self, od: ObjectDictionary) -> None:
        """Check the DCF against the drive's EDS and overlay its values onto ``od``."""
        from cosim.cnc.dcf import check_dcf, read_dcf

        if self.rpdo is not None or self.tpdo is not None or self.keep_mapping:
            raise DcfError(
                f"dcf={str(self.dcf)!r}: the DCF gives the PDO layout; rpdo, tpdo and "
                "keep_mapping must be unset")
        path = Path(str(self.dcf))
        object.__setattr__(self, "dcf", path)
        values = check_dcf(read_dcf(path), od, node_id=self.node_id, eds_path=self.eds_path)
        object.__setattr__(self, "dcf_values", values)
        overlay_values(od, {(i, s): v for i, s, v in values if i in PDO_PARAMETERS})

    # -- the RPDO of each mode

    @staticmethod
    def _modes_of(mappings: dict[int, Mapping], wanted: list[OperationMode]
                  ) -> dict[int, _Assignment]:
        """Every RPDO of ``mappings`` (number -> mapping), each with the modes of ``wanted``
        it is the first to carry."""
        assigned = {n: _Assignment(m, []) for n, m in mappings.items()}
        for mode in wanted:
            first = next((n for n in sorted(assigned)
                          if _carries_mode(assigned[n].mapping, mode)), None)
            if first is not None:
                assigned[first].modes.append(mode)
        return assigned

    def _own_rpdos(self, pdos: tuple[EdsPdo, ...], wanted: list[OperationMode]
                   ) -> dict[int, _Assignment]:
        """``keep_mapping``: the first default RPDO that carries each mode, at its own
        number. With a DCF: every RPDO the DCF enables (non-empty), with the modes each is
        the first to carry. A mode none carries gets no RPDO (the plan refuses it)."""
        if self.dcf is not None:
            return self._modes_of({p.number: p.mapping for p in pdos
                                   if p.enabled and p.mapping}, wanted)
        assigned: dict[int, _Assignment] = {}
        for mode in wanted:
            first = next((p for p in pdos if _carries_mode(p.mapping, mode)), None)
            if first is not None:
                assigned.setdefault(first.number, _Assignment(first.mapping, [])
                                    ).modes.append(mode)
        return assigned

    def _default_rpdos(self, od: ObjectDictionary, pdos: tuple[EdsPdo, ...],
                       wanted: list[OperationMode], mode: OperationMode
                       ) -> dict[int, _Assignment]:
        """Each mode of ``wanted`` in its own RPDO from the EDS (module docstring); when the
        drive has too few, ``mode`` first. Empty when the EDS has no RPDO."""
        assigned, left = _allocate(od, pdos, wanted)
        if mode in left:
            assigned, left = _allocate(od, pdos, [mode, *(m for m in wanted if m != mode)])
        if mode in left and pdos:
            # No RPDO can carry it (every mapping fixed without its target): the first RPDO,
            # so that the plan names what its fixed mapping lacks.
            first = pdos[0]
            assigned.setdefault(first.number, _Assignment(first.mapping, [])).modes.append(mode)
        return assigned

    def rpdo_index(self, mode: OperationMode | None = None) -> int | None:
        """Index in :attr:`rpdos` of the RPDO sent in ``mode`` (default :attr:`mode`);
        None when the layout has none for it."""
        wanted = self.mode if mode is None else OperationMode(mode)
        return next((i for i, ms in enumerate(self.rpdo_modes) if wanted in ms), None)

    @property
    def pdo_layout(self) -> tuple[object, ...]:
        """What the drive's PDO configuration is: every resolved mapping, number, CAN-ID and
        the modes each RPDO serves. Two configurations with the same layout differ at most
        in parameters a running drive takes by SDO (0x6060, gains, limits)."""
        return (self.rpdos, self.rpdo_numbers, self.rpdo_cob_ids, self.rpdo_modes,
                self.tpdos, self.tpdo_numbers, self.tpdo_cob_ids)

    def for_mode(self, mode: OperationMode) -> DriveConfig:
        """This drive in ``mode`` with the same modes of the run: when ``mode`` has an RPDO
        in this layout the layout is the same (:attr:`pdo_layout`), and switching to it
        writes only 0x6060.

        Raises
        ------
        cosim.errors.ScenarioError
            If ``mode`` is not a mode the CNC runs.
        """
        new = _cyclic_mode(mode, "mode")
        others = tuple(m for m in (self.mode, *self.modes) if m != new)
        return dataclasses.replace(self, mode=new, modes=tuple(dict.fromkeys(others)))

    # -- validation helpers

    def _check_timing(self) -> None:
        if not isinstance(self.cycle_us, int) or self.cycle_us <= 0:
            raise ScenarioError(f"cycle_us={self.cycle_us!r} must be a positive int")
        if self.cycle_us % _DRIVE_TICK_US:
            raise ScenarioError(
                f"cycle_us={self.cycle_us} is not a whole number of {_DRIVE_TICK_US} µs ticks"
            )
        interpolation_period(self.cycle_us)
        for name in ("heartbeat_ms", "heartbeat_consumer_ms", "following_error_timeout_ms"):
            value = getattr(self, name)
            if not isinstance(value, int) or not 0 <= value <= 0xFFFF:
                raise ScenarioError(f"{name}={value!r} must be an int in 0..65535")

    def _check_scaling(self) -> None:
        for name in (
            "feed_constant_m_per_rev",
            "scale_resolution_m",
            "rated_torque_Nm",
            "following_error_window_m",
        ):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ScenarioError(f"{name}={value!r} must be finite and > 0")
        counts = self.encoder_counts_per_rev
        if not isinstance(counts, int) or not 1 <= counts <= 0xFFFFFFFF:
            raise ScenarioError(f"encoder_counts_per_rev={counts!r} must be an int in 1..2^32-1")
        for name, value, unit in (
            ("feed_constant_m_per_rev", self.feed_constant_nm, 1e-9),
            ("scale_resolution_m", self.scale_resolution_nm, 1e-9),
            ("rated_torque_Nm", self.rated_torque_mNm, 1e-3),
        ):
            exact = getattr(self, name) / unit
            if not 1 <= value <= 0xFFFFFFFF or abs(exact - value) > 1e-6 * max(1.0, exact):
                raise ScenarioError(
                    f"{name}={getattr(self, name)!r} is not a whole number of {unit:g} units "
                    "in UNSIGNED32"
                )
        if not 0 < self.following_error_window_inc < 0xFFFFFFFF:
            raise ScenarioError(
                f"following_error_window_m={self.following_error_window_m!r} gives "
                f"{self.following_error_window_inc} inc, outside 1..2^32-2"
            )

    def _check_gains(self, gains: FirmwareGains) -> None:
        scale = self.feed_constant_m_per_rev / (2.0 * math.pi)
        if not math.isclose(gains.feedback_scale, scale, rel_tol=1e-9):
            raise ScenarioError(
                f"gains.feedback_scale={gains.feedback_scale!r} disagrees with "
                f"feed_constant_m_per_rev/2π = {scale!r}"
            )
        if gains.encoder_counts != self.encoder_counts_per_rev:
            raise ScenarioError(
                f"gains.encoder_counts={gains.encoder_counts} disagrees with "
                f"encoder_counts_per_rev={self.encoder_counts_per_rev}"
            )
        for name in ("Kp", "Ki", "Ka", "Kt", "acc_gain_s", "current_tau_s", "Kv_pos"):
            value = getattr(gains, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ScenarioError(f"gains.{name}={value!r} must be finite and >= 0")
        permille = self.max_torque_permille
        if not 1 <= permille <= 0xFFFF:
            raise ScenarioError(
                f"gains.torque_limit_Nm={gains.torque_limit_Nm!r} is {permille} ‰ of "
                f"rated_torque_Nm={self.rated_torque_Nm}, outside 1..65535 ‰"
            )

    def _default_tpdo(
        self, od: ObjectDictionary, pdos: tuple[EdsPdo, ...]
    ) -> tuple[tuple[Mapping, ...], tuple[int, ...]]:
        """The TPDOs from the EDS: its enabled, non-empty default TPDOs, renumbered into the
        first writable TPDOs unless one is fixed or the mapping is kept (or a DCF's). When
        they lack the statusword or the position and the TPDOs are writable: the CNC's own
        layout, TPDO1 statusword, position (and torque), TPDO2 velocity."""
        enabled = [p for p in pdos if p.enabled and p.mapping]
        if self.keep_mapping or self.dcf is not None or any(p.fixed for p in enabled):
            return tuple(p.mapping for p in enabled), tuple(p.number for p in enabled)
        writable = [p for p in pdos if not p.fixed]
        carried = {e[:2] for p in enabled for e in p.mapping}
        chosen = [p.mapping for p in enabled]
        if not {STATUSWORD[:2], POSITION_ACTUAL[:2]} <= carried and writable:
            chosen = [m for m in _own_tpdos(od) if m]
        chosen = chosen[:len(writable)]
        return tuple(chosen), tuple(p.number for p in writable[:len(chosen)])

    def _normalise(
        self, name: str, pdos: tuple[Mapping, ...], od: ObjectDictionary, *, rx: bool,
        limit: int,
    ) -> tuple[Mapping, ...]:
        if not 1 <= len(pdos) <= limit:
            kind = "RPDOs" if rx else "TPDOs"
            raise ScenarioError(
                f"{name}: {len(pdos)} PDOs, must be 1..{limit} (the {kind} of "
                f"{self.eds_path.name})"
            )
        result: list[Mapping] = []
        for number, pdo in enumerate(pdos, 1):
            for item in pdo:
                if len(item) != 3:
                    raise ScenarioError(f"{name}{number}: entry {item} is not (index, sub, bits)")
            entries: Mapping = tuple((int(e[0]), int(e[1]), int(e[2])) for e in pdo)
            if not 1 <= len(entries) <= MAX_ENTRIES:
                raise ScenarioError(f"{name}{number}: {len(entries)} entries, must be 1..8")
            total = 0
            for index, sub, bits in entries:
                try:
                    obj = od.entry(index, sub)
                except OdAccessError as err:
                    raise ScenarioError(f"{name}{number}: {err.message}") from err
                direction_ok = obj.writable if rx else obj.readable
                if not obj.pdo_mappable or not direction_ok or obj.bits != bits:
                    raise ScenarioError(
                        f"{name}{number}: {obj.where()} cannot be mapped with {bits} bits "
                        f"(PDOMapping={int(obj.pdo_mappable)}, {obj.access}, {obj.bits} bits)"
                    )
                total += bits
            if total > MAX_PDO_BITS:
                raise ScenarioError(f"{name}{number}: {total} bits exceed {MAX_PDO_BITS}")
            result.append(entries)
        return tuple(result)

    # -- derived values

    @property
    def m_per_inc(self) -> float:
        """Table travel per motor encoder increment, m."""
        return self.feed_constant_m_per_rev / self.encoder_counts_per_rev

    @property
    def units(self) -> DriveUnits:
        """The machine file's units (encoder increments per revolution, feed in m/rev, scale
        resolution in m, rated torque in N m; the position unit one increment): the fallback
        of :meth:`units_of` for what the drive lacks."""
        return DriveUnits(
            counts_per_rev=self.encoder_counts_per_rev,
            feed_m_per_rev=self.feed_constant_m_per_rev,
            scale_resolution_m=self.scale_resolution_m,
            rated_torque_Nm=self.rated_torque_Nm,
        )

    def units_of(self, values: AbcMapping[tuple[int, int], Value], *, own_objects: bool
                 ) -> DriveUnits:
        """The drive's units from the values of its scaling objects
        (:meth:`drivers.unit_scaling.DriveUnits.from_values`, fallback :attr:`units`).

        Parameters
        ----------
        values : mapping
            ``(index, sub-index) -> value`` of the :data:`~drivers.unit_scaling.SCALING_OBJECTS`
            the drive has (read back at bring-up, or the EDS defaults offline).
        own_objects : bool
            The drive has our own manufacturer objects.

        Returns
        -------
        DriveUnits

        Raises
        ------
        drivers.od.ValueRangeError
            If a value gives no valid unit (the message names the object).

        Notes
        -----
        A 0x6076 the CNC wrote itself from the machine file (``manufacturer_objects``) is the
        machine file's ``rated_torque_Nm``, taken as that float (the same torque, bit for bit).
        """
        taken = {key: value for key, value in values.items() if key in SCALING_OBJECTS}
        if self.manufacturer_objects and taken.get((0x6076, 0)) == self.rated_torque_mNm:
            del taken[(0x6076, 0)]
        return DriveUnits.from_values(taken, self.units, own_objects=own_objects)

    @property
    def feed_constant_nm(self) -> int:
        """0x2200.2 value, nm/rev."""
        return round(self.feed_constant_m_per_rev * 1e9)

    @property
    def scale_resolution_nm(self) -> int:
        """0x2200.1 value, nm."""
        return round(self.scale_resolution_m * 1e9)

    @property
    def rated_torque_mNm(self) -> int:
        """0x6076 value, mN m."""
        return round(self.rated_torque_Nm * 1e3)

    @property
    def following_error_window_inc(self) -> int:
        """0x6065 value, inc."""
        return round(self.following_error_window_m / self.m_per_inc)

    @property
    def max_torque_permille(self) -> int:
        """0x6072 value for ``gains.torque_limit_Nm``, ‰ of the rated torque."""
        limit = (self.gains or FirmwareGains()).torque_limit_Nm
        return round(limit / self.rated_torque_Nm * 1000.0)

    @property
    def cycle_s(self) -> float:
        """Bus cycle, s."""
        return self.cycle_us * 1e-6

    def periodic_frames(self, name: str | None = None) -> list[PeriodicFrame]:
        """The cyclic frames of this axis (RPDOs and TPDOs), for the bus-load budget: the
        RPDO of :attr:`mode` (the other modes' RPDOs are enabled but not sent), any RPDO
        that serves no mode, and the TPDOs. The SYNC is shared by all axes and not
        included."""
        label = name or f"node{self.node_id}"
        active = self.rpdo_index()
        frames = [
            PeriodicFrame(f"{label}.RPDO{n}", sum(e[2] for e in pdo) // 8, self.cycle_s)
            for i, (n, pdo, served) in enumerate(zip(self.rpdo_numbers, self.rpdos,
                                                      self.rpdo_modes, strict=True))
            if i == active or not served
        ]
        frames += [
            PeriodicFrame(f"{label}.TPDO{n}", sum(e[2] for e in pdo) // 8, self.cycle_s)
            for n, pdo in zip(self.tpdo_numbers, self.tpdos, strict=True)
        ]
        return frames


def _cyclic_mode(value: object, name: str) -> OperationMode:
    """``value`` as a mode the CNC runs cyclically (a key of :data:`MODE_TARGET`).

    Raises
    ------
    cosim.errors.ScenarioError
        Naming ``name`` and the value.
    """
    try:
        mode = value if isinstance(value, OperationMode) else OperationMode(
            value if isinstance(value, int) else int(str(value)))
    except (ValueError, TypeError) as err:
        raise ScenarioError(f"{name}={value!r} is not a CiA 402 mode") from err
    if mode not in MODE_TARGET:
        raise ScenarioError(
            f"{name}={mode.name} is not a mode the CNC runs (CSP, CSV, CST, "
            "INTERPOLATED_POSITION)")
    return mode


def _allocate(od: ObjectDictionary, pdos: tuple[EdsPdo, ...], order: list[OperationMode]
              ) -> tuple[dict[int, _Assignment], list[OperationMode]]:
    """Each mode of ``order`` in an RPDO of ``pdos``: one already given to a mode of the run
    that carries it too, else the first default RPDO that carries it, else the controlword
    and its target mapped into the first writable RPDO left. Returns the RPDOs by number and
    the modes left without one (the drive has too few)."""
    assigned: dict[int, _Assignment] = {}
    pending: list[OperationMode] = []
    for mode in order:
        shared = next((n for n, a in assigned.items() if _carries_mode(a.mapping, mode)), None)
        if shared is not None:
            assigned[shared].modes.append(mode)
            continue
        own = next((p for p in pdos if p.number not in assigned
                    and _carries_mode(p.mapping, mode)), None)
        if own is not None:
            assigned[own.number] = _Assignment(own.mapping, [mode])
        else:
            pending.append(mode)
    left: list[OperationMode] = []
    for mode in pending:
        free = next((p for p in pdos if not p.fixed and p.number not in assigned), None)
        if free is None:
            left.append(mode)
            continue
        synthesised = tuple((index, sub, bits) for index, sub in ((0x6040, 0), MODE_TARGET[mode])
                            if (bits := object_bits(od, index, sub)) is not None)
        assigned[free.number] = _Assignment(synthesised, [mode])
    return assigned, left
