"""The bring-up plan of one drive, from its EDS: what the CNC writes, reads, maps, skips and
refuses (:func:`plan_bringup`), before a frame is sent.

Every object the CNC would write at bring-up is classified and checked against the drive's
EDS: is it there, is it writable (AccessType rw, wo, rwr or rww), is the value within its
LowLimit/HighLimit and its type?

*Needed* — the cyclic exchange fails without it:

* the PDO parameters the CNC configures: the communication parameter (COB-ID, transmission
  type) and the mapping of the RPDO of each mode of the run (every one enabled at its own
  COB-ID, :mod:`cosim.cnc.drive_config`) and of every TPDO it decodes; with a fixed mapping
  (entries read-only in the EDS) or ``keep_mapping``, the mapping it decodes through, which
  must carry what the CNC needs;
* 0x6060 modes of operation (written by SDO, and sent cyclically where an RPDO maps it);
* 0x6040 controlword and the mode's target (CSP 0x607A, CSV 0x60FF, CST 0x6071) in the
  RPDO; 0x6041 statusword and 0x6064 position actual value in a TPDO;
* 0x1000 device type (read: a CiA 402 device).

*Optional* — the CNC runs without it, and says what that means (:attr:`BringUpPlan.skipped`):

* 0x6076 motor rated torque (written only to our virtual drive, ``manufacturer_objects``;
  a real drive's is read, never written: it is the base of its ‰ torques), 0x6072 max
  torque, 0x608F:01 encoder increments, 0x60C2:01/02 interpolation period, 0x1006 SYNC
  period, 0x6065/0x6066 following error window and time-out, 0x1017 producer heartbeat,
  0x1016:01 consumer heartbeat, 0x6085 quick-stop deceleration, the manufacturer objects
  (0x2000..0x5FFF), disabling the PDOs the CNC does not use, and the reads of the identity
  0x1018:01..03, 0x6502 supported modes and 0x6061 mode display.

What is needed and present is written; what is optional and absent, read-only or out of
range is skipped with a line in :attr:`BringUpPlan.skipped`; what is needed and cannot be
done is refused: :meth:`BringUpPlan.raise_if_refused` raises one
:class:`BringUpRefusedError` that lists every such object and names the EDS file. The
command line maps it to exit code 2, as nothing was sent.

A drive given a DCF (:attr:`DriveConfig.dcf <cosim.cnc.drive_config.DriveConfig.dcf>`) is not
planned: the writes are exactly the DCF's ``ParameterValue`` entries (checked against the EDS
before, :func:`cosim.cnc.dcf.check_dcf`), the PDO parameters PDO by PDO in the order CiA 301
asks (COB-ID invalid while the mapping changes, the count cleared before the entries and
set after them), then the other values in :data:`PARAMETER_ORDER`, which is the order of the
planned writes: the DCF a bring-up writes brings the drive up again with the same SDO
downloads. The reads are the planned ones.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from cosim.cnc.drive_config import (
    PDO_PARAMETERS,
    DriveConfig,
    EdsPdo,
    Mapping,
    eds_pdos,
    has_own_objects,
    initial_rpdo_value,
    interpolation_period,
    pdo_can_id,
)
from cosim.errors import CommissioningError, ScenarioError
from drivers.cia402 import MODE_TARGET, OperationMode, modes_from_bits
from drivers.errors import DriversError
from drivers.nmt import consumer_entry
from drivers.od import DataType, ObjectDictionary, OdAccessError, Value
from drivers.pdo import (
    COB_ID_INVALID,
    MAX_ENTRIES,
    MAX_PDO_BITS,
    TRANSMISSION_SYNC_MAX,
    MappingEntry,
    cob_id_valid,
)
from drivers.unit_scaling import SCALING_OBJECTS, DriveUnits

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
#: Objects whose absence stops the bring-up (see the module docstring), and why.
NEEDED_OBJECTS: dict[tuple[int, int], str] = {
    (0x1000, 0): "a CiA 402 device",
    (0x6040, 0): "the CNC drives the CiA 402 state machine with it in its RPDO",
    (0x6041, 0): "the CNC reads the drive state from it in a TPDO",
    (0x6060, 0): "selects the cyclic synchronous mode",
    (0x6064, 0): "the CNC's position loop reads it in a TPDO",
    (0x607A, 0): "the CSP target in the RPDO",
    (0x60FF, 0): "the CSV target in the RPDO",
    (0x6071, 0): "the CST target in the RPDO",
    (0x60C1, 1): "the interpolated position data record in the RPDO",
}
#: Objects the CNC writes (or reads) when they are there, and what it means when not.
OPTIONAL_OBJECTS: dict[tuple[int, int], str] = {
    (0x6076, 0): "the CNC reads torques in ‰ of the drive's own rated torque",
    (0x6072, 0): "the drive keeps its own torque limit",
    (0x608F, 1): "the CNC scales positions with its own encoder increments per revolution",
    (0x60C0, 0): "the drive keeps its own interpolation sub-mode (linear by default)",
    (0x60C2, 1): "the drive keeps its own interpolation period",
    (0x60C2, 2): "the drive keeps its own interpolation period",
    (0x1006, 0): "the drive is not told the SYNC period",
    (0x6065, 0): "the drive keeps its own following error window",
    (0x6066, 0): "the drive keeps its own following error time-out",
    (0x1017, 0): "the drive keeps its own heartbeat producer time",
    (0x1016, 1): "the drive does not watch the CNC's heartbeat",
    (0x6085, 0): "the drive keeps its own quick-stop deceleration",
    (0x1018, 1): "not read",
    (0x1018, 2): "not read",
    (0x1018, 3): "not read",
    (0x1018, 4): "not read",
    (0x6502, 0): "the mode is checked through 0x6061 after the write",
    (0x6061, 0): "the drive's mode is not confirmed after the write",
}
#: Our names of the objects in the messages (the EDS may not have them).
OBJECT_NAMES: dict[tuple[int, int], str] = {
    (0x1000, 0): "device type",
    (0x1006, 0): "communication cycle period",
    (0x1016, 1): "consumer heartbeat time",
    (0x1017, 0): "producer heartbeat time",
    (0x1018, 1): "vendor-ID",
    (0x1018, 2): "product code",
    (0x1018, 3): "revision number",
    (0x1018, 4): "serial number",
    (0x6040, 0): "controlword",
    (0x6041, 0): "statusword",
    (0x6060, 0): "modes of operation",
    (0x6061, 0): "modes of operation display",
    (0x6064, 0): "position actual value",
    (0x6065, 0): "following error window",
    (0x6066, 0): "following error time out",
    (0x6071, 0): "target torque",
    (0x6072, 0): "max torque",
    (0x6076, 0): "motor rated torque",
    (0x607A, 0): "target position",
    (0x6085, 0): "quick stop deceleration",
    (0x608F, 1): "encoder increments",
    (0x608F, 2): "motor revolutions",
    (0x6091, 1): "gear ratio: motor revolutions",
    (0x6091, 2): "gear ratio: shaft revolutions",
    (0x6092, 1): "feed constant: feed",
    (0x6092, 2): "feed constant: shaft revolutions",
    (0x60C0, 0): "interpolation sub mode select",
    (0x60C1, 1): "interpolation data record: position",
    (0x60C2, 1): "interpolation time period value",
    (0x60C2, 2): "interpolation time index",
    (0x60FF, 0): "target velocity",
    (0x6502, 0): "supported drive modes",
    (0x2000, 0): "firmware gains",
    (0x2200, 1): "linear scale resolution",
    (0x2200, 2): "feed constant",
}
#: The identity sub-indices read (0x1018): vendor-ID, product code, revision number and the
#: serial number, which says which unit was commissioned (the summary records it).
IDENTITY_SUBINDICES = (1, 2, 3, 4)
#: The manufacturer-specific profile area (CiA 301 §7.4.1).
MANUFACTURER_AREA = range(0x2000, 0x6000)
#: The order the plan writes the drive's parameters in, after its PDOs; a DCF's values are
#: written in the same order (the others after them, by index), so that the DCF of a
#: bring-up brings the drive up with the same SDO downloads.
PARAMETER_ORDER: tuple[tuple[int, int], ...] = (
    (0x60C0, 0), (0x60C2, 1), (0x60C2, 2), (0x1006, 0), (0x6060, 0), (0x608F, 1),
    (0x2200, 1), (0x2200, 2), (0x6076, 0), (0x6065, 0), (0x6066, 0), (0x6085, 0),
    (0x1017, 0), (0x1016, 1), *((0x2000, sub) for sub in GAIN_SUBINDEX.values()),
    (0x6072, 0),
)


class BringUpRefusedError(CommissioningError, ScenarioError):
    """The CNC cannot bring a drive up from its EDS: needed objects are missing or refused.

    A :class:`~cosim.errors.CommissioningError` that is also a
    :class:`~cosim.errors.ScenarioError`: it is raised before anything is sent, so the command
    line answers it with exit code 2.

    Attributes
    ----------
    refused : list of str
        One line per missing or refused object.
    eds_path : Path
        The EDS the plan was made from.
    """

    def __init__(self, message: str, refused: list[str], eds_path: Path) -> None:
        super().__init__(message)
        self.refused = refused
        self.eds_path = eds_path


@dataclass(frozen=True)
class SdoWrite:
    """One SDO download of the bring-up.

    Attributes
    ----------
    index, subindex : int
        Object.
    value : int | float | str | bytes
        Value written (a number, except a DCF's string or byte object).
    purpose : str
        What the write does (for the report).
    verify : bool
        Read it back afterwards (transient writes, such as disabling a PDO, are not).
    needed : bool
        The cyclic exchange fails without it (see the module docstring).
    """

    index: int
    subindex: int
    value: Value
    purpose: str
    verify: bool = True
    needed: bool = False


@dataclass(frozen=True)
class SdoRead:
    """One SDO upload of the bring-up.

    Attributes
    ----------
    index, subindex : int
        Object.
    purpose : str
        What the value is for.
    needed : bool
        A failed read stops the bring-up; otherwise it is reported and the bring-up goes on.
    expected : int or None
        The value the CNC relies on (a fixed or kept mapping); a different one stops it.
    after_writes : bool
        Read after the writes (the mode display, the RPDO objects the CNC does not drive).
    data_type : DataType or None
        Type to decode with when the EDS lacks the object (0x1000 is mandatory in CiA 301).
    """

    index: int
    subindex: int
    purpose: str
    needed: bool = False
    expected: int | None = None
    after_writes: bool = False
    data_type: DataType | None = None


@dataclass(frozen=True)
class PdoLayout:
    """One PDO of the drive as the CNC leaves it.

    Attributes
    ----------
    kind : str
        ``RPDO`` or ``TPDO``.
    number : int
        PDO number.
    comm_index, map_index : int
        Its communication and mapping parameters.
    cob_id : int or None
        CAN-ID when the CNC uses it, None when disabled or left alone.
    entries : tuple of (index, sub-index, bits)
        The mapping the CNC sends or decodes (empty when not used).
    action : str
        ``configured`` (mapping written), ``fixed`` (read-only mapping, decoded through),
        ``kept`` (the drive's own mapping, ``keep_mapping``), ``disabled`` or ``left``
        (COB-ID not writable; left as the EDS has it).
    note : str
        Why, where it is not obvious.
    """

    kind: str
    number: int
    comm_index: int
    map_index: int
    cob_id: int | None
    entries: Mapping
    action: str
    note: str = ""

    @property
    def name(self) -> str:
        """``RPDO1``, ``TPDO2``, ..."""
        return f"{self.kind}{self.number}"


@dataclass
class BringUpPlan:
    """What the CNC does to one drive at bring-up (:func:`plan_bringup`).

    Attributes
    ----------
    config : DriveConfig
        The configuration planned for.
    eds_path : Path
        The drive's EDS.
    writes : list of SdoWrite
        The SDO downloads, in order.
    reads : list of SdoRead
        The SDO uploads (before the writes unless ``after_writes``).
    rpdos, tpdos : list of PdoLayout
        Every PDO of the EDS, as the CNC leaves it.
    skipped : list of str
        Optional objects not written or read, each with what it means.
    refused : list of str
        Needed objects that are missing or cannot be written; any makes the drive unusable.
    rated_torque_Nm : float
        The rated torque the CNC converts ‰ torques with (0x6072 included), N m.
    rpdo_values : dict
        ``(index, subindex) -> value`` sent for the RPDO objects the CNC does not drive until
        the bring-up has read the drive's own.
    units : DriveUnits or None
        The drive's units as far as the EDS tells (its defaults of the factor group
        :data:`~drivers.unit_scaling.SCALING_OBJECTS`, with the values the plan writes; the
        machine file's for what it lacks): the best offline knowledge. The bring-up reads
        the drive's own (:attr:`cosim.cnc.bringup.BringUpReport.units`).
    own_objects : bool
        The EDS has our own drive's manufacturer objects (0x2200 is our scaling).
    """

    config: DriveConfig
    eds_path: Path
    writes: list[SdoWrite] = field(default_factory=list)
    reads: list[SdoRead] = field(default_factory=list)
    rpdos: list[PdoLayout] = field(default_factory=list)
    tpdos: list[PdoLayout] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    refused: list[str] = field(default_factory=list)
    rated_torque_Nm: float = 0.0
    rpdo_values: dict[tuple[int, int], Value] = field(default_factory=dict)
    units: DriveUnits | None = None
    own_objects: bool = False

    @property
    def ok(self) -> bool:
        """True when nothing needed is refused."""
        return not self.refused

    def refusal(self) -> BringUpRefusedError | None:
        """The error listing every refused object, or None."""
        if not self.refused:
            return None
        c = self.config
        lines = "\n".join(f"  - {text}" for text in self.refused)
        return BringUpRefusedError(
            f"node {c.node_id}: the CNC cannot bring up the drive of {self.eds_path} in "
            f"{c.mode.name}: {len(self.refused)} needed object(s) missing or refused in "
            f"{self.eds_path.name}:\n{lines}",
            list(self.refused), self.eds_path,
        )

    def raise_if_refused(self) -> None:
        """Raise :class:`BringUpRefusedError` when anything needed is refused.

        Raises
        ------
        BringUpRefusedError
            Listing every refused object and naming the EDS file.
        """
        error = self.refusal()
        if error is not None:
            raise error


def where(index: int, subindex: int) -> str:
    """``0x6076`` for sub-index 0 (``0x1600:00`` of a PDO parameter), ``0x60C2:02``
    otherwise."""
    if subindex == 0 and not 0x1400 <= index < 0x1C00:
        return f"0x{index:04X}"
    return f"0x{index:04X}:{subindex:02X}"


def mapping_text(entries: Mapping) -> str:
    """``0x6040:00/16, 0x60FF:00/32`` (``empty`` for none)."""
    return ", ".join(f"0x{i:04X}:{s:02X}/{b}" for i, s, b in entries) or "empty"


class _Planner:
    """Builds one :class:`BringUpPlan` (see :func:`plan_bringup`)."""

    def __init__(self, config: DriveConfig, rated_torque_mNm: int | None) -> None:
        self.c = config
        self.od = ObjectDictionary.from_eds(config.eds_path, config.node_id)
        self.eds = config.eds_path.name
        self.plan = BringUpPlan(config=config, eds_path=config.eds_path)
        self._drive_rated_mNm = rated_torque_mNm

    # -- helpers

    def name(self, index: int, subindex: int) -> str:
        known = OBJECT_NAMES.get((index, subindex))
        if known is not None:
            return known
        if (index, subindex) in self.od:
            return self.od.entry(index, subindex).name
        return "object"

    def label(self, index: int, subindex: int) -> str:
        return f"{where(index, subindex)} {self.name(index, subindex)}"

    def write(self, index: int, subindex: int, value: Value, purpose: str, *,
              needed: bool, verify: bool = True, consequence: str = "") -> bool:
        """Plan a write after checking it against the EDS; False when it is not planned."""
        label = self.label(index, subindex)
        in_eds = self.eds if needed else "the drive's EDS"
        tail = "" if needed else ", not written"
        problem = None
        if (index, subindex) not in self.od:
            problem = f"not in {in_eds}"
        else:
            entry = self.od.entry(index, subindex)
            if not entry.writable:
                problem = f"{entry.access} in {in_eds}{tail}"
            else:
                try:
                    entry.check(value)
                except OdAccessError as err:
                    reason = err.message.removeprefix(f"{entry.where()}: ")
                    problem = f"{value!r} is not accepted by {in_eds} ({reason}){tail}"
        if problem is not None:
            if needed:
                self.plan.refused.append(f"{label}: {problem} (needed: {purpose})")
            else:
                self.plan.skipped.append(
                    f"{label}: {problem}" + (f"; {consequence}" if consequence else ""))
            return False
        self.plan.writes.append(SdoWrite(index, subindex, value, purpose, verify, needed))
        return True

    def read(self, index: int, subindex: int, purpose: str, *, needed: bool = False,
             expected: int | None = None, after_writes: bool = False,
             consequence: str = "") -> bool:
        """Plan a read after checking the EDS has the object; False when it is not planned."""
        label = self.label(index, subindex)
        in_eds = self.eds if needed else "the drive's EDS"
        if (index, subindex) not in self.od:
            problem = f"not in {in_eds}"
        elif not self.od.entry(index, subindex).readable:
            problem = f"{self.od.entry(index, subindex).access} in {in_eds}"
        else:
            self.plan.reads.append(SdoRead(index, subindex, purpose, needed, expected,
                                           after_writes))
            return True
        if needed:
            self.plan.refused.append(f"{label}: {problem} (needed: {purpose})")
        else:
            self.plan.skipped.append(f"{label}: {problem}; {consequence or 'not read'}")
        return False

    # -- the plan

    def build(self) -> BringUpPlan:
        c, od, plan = self.c, self.od, self.plan
        plan.rated_torque_Nm = self._rated_torque_Nm()
        plan.own_objects = has_own_objects(od)
        self.identity()
        if c.dcf is not None:
            self.dcf_pdos()
        else:
            self.pdos(eds_pdos(od, rx=True), c.rpdos, c.rpdo_numbers, c.rpdo_cob_ids,
                      from_eds=c.rpdo_from_eds)
            self.pdos(eds_pdos(od, rx=False), c.tpdos, c.tpdo_numbers, c.tpdo_cob_ids,
                      from_eds=c.tpdo_from_eds)
        self.needed_mapped()
        for mode in c.unmapped_modes:
            plan.skipped.append(
                f"{mode.name}: the drive has no RPDO left for it beside "
                f"{', '.join(m.name for m in c.run_modes)}; switching to it re-maps the RPDOs "
                "(a full bring-up, and a new phase of the bus trace)")
        if c.dcf is not None:
            self.dcf_parameters()
        else:
            self.parameters()
        self.undriven_rpdo_objects()
        self.scaling_reads()
        plan.units = self.units()
        self.read(0x6061, 0, "mode display after the mode write", after_writes=True,
                  consequence=OPTIONAL_OBJECTS[(0x6061, 0)])
        return plan

    def units(self, *, note: bool = True) -> DriveUnits:
        """The drive's units from the EDS defaults of the scaling objects and the writes
        planned so far (the machine file's where the EDS gives no valid unit: then a line in
        :attr:`BringUpPlan.skipped`)."""
        c, od = self.c, self.od
        values: dict[tuple[int, int], Value] = {
            key: od.get(*key) for key in SCALING_OBJECTS if key in od}
        values.update({(w.index, w.subindex): w.value for w in self.plan.writes
                       if (w.index, w.subindex) in SCALING_OBJECTS})
        try:
            return c.units_of(values, own_objects=self.plan.own_objects)
        except (DriversError, ValueError) as err:
            if not note:
                return c.units
            self.plan.skipped.append(
                f"scaling objects: the defaults in the drive's EDS give no valid unit ({err}); "
                "until the drive's values are read the CNC assumes the machine file's")
            return c.units

    def scaling_reads(self) -> None:
        """Read the factor group the EDS has after the writes (what the CNC wrote is read
        back anyway): the units of the cyclic exchange."""
        planned = {(r.index, r.subindex) for r in self.plan.reads}
        planned |= {(w.index, w.subindex) for w in self.plan.writes if w.verify}
        for key in SCALING_OBJECTS:
            if key in planned or key not in self.od or not self.od.entry(*key).readable:
                continue
            self.plan.reads.append(SdoRead(
                *key, f"scaling: {self.name(*key)} (the drive's units)", after_writes=True))

    def _rated_torque_Nm(self) -> float:
        c = self.c
        if c.manufacturer_objects:
            return c.rated_torque_Nm
        if self._drive_rated_mNm is not None and self._drive_rated_mNm > 0:
            return self._drive_rated_mNm * 1e-3
        if (0x6076, 0) in self.od:
            default = self.od.get(0x6076, 0)
            if isinstance(default, int) and default > 0:
                return default * 1e-3  # the EDS default until the drive's value is read
        return c.rated_torque_Nm

    def identity(self) -> None:
        c, od, plan = self.c, self.od, self.plan
        if (0x1000, 0) in od:
            self.read(0x1000, 0, "device type: a CiA 402 device", needed=True)
        else:  # mandatory in CiA 301: read it all the same
            plan.reads.append(SdoRead(0x1000, 0, "device type: a CiA 402 device", True,
                                      data_type=DataType.UNSIGNED32))
        for sub in IDENTITY_SUBINDICES:
            self.read(0x1018, sub, f"identity: {self.name(0x1018, sub)}")
        if self.read(0x6502, 0, f"supported drive modes: {c.mode.name} among them",
                     consequence=OPTIONAL_OBJECTS[(0x6502, 0)]):
            bits = od.get(0x6502, 0)
            for mode in dict.fromkeys((c.mode, *c.run_modes, *c.unmapped_modes)):
                if isinstance(bits, int) and bits and mode not in modes_from_bits(bits):
                    names = ", ".join(m.name for m in modes_from_bits(bits)) or "none"
                    which = "" if mode is c.mode else " (a mode the run switches to)"
                    plan.refused.append(
                        f"0x6502 supported drive modes: {mode.name}{which} is not among the "
                        f"drive's modes in {self.eds} (0x{bits:08X}: {names})"
                    )
        if not c.manufacturer_objects and self.read(
                0x6076, 0, "motor rated torque, mN m: the base of the drive's ‰ torques",
                consequence=self._no_rated_torque()):
            plan.skipped.append(
                "0x6076 motor rated torque: read, never written to a real drive "
                "(manufacturer_objects = false): it is the base of the drive's ‰ torques")

    def _no_rated_torque(self) -> str:
        return (f"{OPTIONAL_OBJECTS[(0x6076, 0)]}, taken as rated_torque_Nm = "
                f"{self.c.rated_torque_Nm:g} N m")

    # -- PDOs

    def pdos(self, pdos: tuple[EdsPdo, ...], mappings: tuple[Mapping, ...],
             numbers: tuple[int, ...], cob_ids: tuple[int, ...], *, from_eds: bool) -> None:
        used = {n: (m, cob) for n, m, cob in zip(numbers, mappings, cob_ids, strict=True)}
        for pdo in pdos:
            if pdo.number in used:
                self.used_pdo(pdo, *used[pdo.number], from_eds=from_eds)
            else:
                self.unused_pdo(pdo)

    def used_pdo(self, pdo: EdsPdo, entries: Mapping, can_id: int, *, from_eds: bool) -> None:
        c, plan = self.c, self.plan
        layouts = plan.rpdos if pdo.kind == "RPDO" else plan.tpdos
        kept = c.keep_mapping
        if pdo.fixed and not kept and tuple(entries) != pdo.mapping:
            source = "the machine file's" if not from_eds else "the CNC's"
            plan.refused.append(
                f"{pdo.name}: its mapping 0x{pdo.map_index:04X} is read-only in {self.eds} "
                f"(fixed: {mapping_text(pdo.mapping)}); {source} mapping "
                f"{mapping_text(entries)} cannot be configured"
            )
        action = "kept" if kept else "fixed" if pdo.fixed else "configured"
        self.check_entries(pdo, entries, configured=action == "configured")
        cob_id = can_id | pdo.cob_flags
        name = pdo.name
        if pdo.cob_writable:
            self.write(pdo.comm_index, 1, cob_id | COB_ID_INVALID, f"{name} disable",
                       needed=True, verify=False)
        elif not (pdo.enabled and pdo.can_id == can_id):
            plan.refused.append(
                f"{name}: its COB-ID 0x{pdo.comm_index:04X}:01 is read-only in {self.eds} "
                f"and not 0x{can_id:03X} (valid), which the CNC uses"
            )
        self.transmission(pdo)
        if action == "configured":
            self.write(pdo.map_index, 0, 0, f"{name} clear mapping", needed=True, verify=False)
            for sub, (index, subindex, bits) in enumerate(entries, 1):
                raw = (index << 16) | (subindex << 8) | bits
                self.write(pdo.map_index, sub, raw,
                           f"{name} entry {sub}: 0x{index:04X}:{subindex:02X}/{bits}",
                           needed=True)
            self.write(pdo.map_index, 0, len(entries), f"{name} mapping count", needed=True)
        else:
            what = "fixed mapping" if action == "fixed" else "the drive's own mapping"
            self.read(pdo.map_index, 0, f"{name} {what}: count", needed=True,
                      expected=len(entries))
            for sub, (index, subindex, bits) in enumerate(entries, 1):
                self.read(pdo.map_index, sub, f"{name} {what}: entry {sub}", needed=True,
                          expected=(index << 16) | (subindex << 8) | bits)
        if pdo.cob_writable:
            self.write(pdo.comm_index, 1, cob_id, f"{name} enable", needed=True)
        note = {"fixed": f"mapping read-only in {self.eds}: decoded through",
                "kept": "keep_mapping: the drive's own mapping"}.get(action, "")
        layouts.append(PdoLayout(pdo.kind, pdo.number, pdo.comm_index, pdo.map_index,
                                 can_id, tuple(entries), action, note))

    def transmission(self, pdo: EdsPdo) -> None:
        name, plan = pdo.name, self.plan
        if pdo.transmission_writable:
            self.write(pdo.comm_index, 2, SYNC_EVERY_CYCLE, f"{name} transmission type",
                       needed=True)
            return
        current = pdo.transmission_type
        if pdo.kind == "TPDO" and current != SYNC_EVERY_CYCLE:
            plan.refused.append(
                f"{name}: its transmission type 0x{pdo.comm_index:04X}:02 is not writable in "
                f"{self.eds} and is {current}, not {SYNC_EVERY_CYCLE} (every SYNC)"
            )
        elif pdo.kind == "RPDO" and (current is None or current > TRANSMISSION_SYNC_MAX):
            plan.skipped.append(
                f"0x{pdo.comm_index:04X}:02 {name} transmission type: not writable in the "
                f"drive's EDS ({current}); the drive applies the targets on reception, not "
                "at SYNC"
            )

    # -- a DCF's configuration

    def dcf_pdos(self) -> None:
        """The PDO parameters of the DCF, PDO by PDO as CiA 301 has them written (the COB-ID
        invalid while the mapping changes, the count cleared before the entries); the
        layout the CNC takes from it is the configuration's."""
        c = self.c
        values = {(i, s): v for i, s, v in c.dcf_values}
        for rx in (True, False):
            numbers, mappings = ((c.rpdo_numbers, c.rpdos) if rx
                                 else (c.tpdo_numbers, c.tpdos))
            cob_ids = c.rpdo_cob_ids if rx else c.tpdo_cob_ids
            used = {n: (m, cob) for n, m, cob in zip(numbers, mappings, cob_ids, strict=True)}
            for pdo in eds_pdos(self.od, rx=rx):
                self.dcf_pdo(pdo, values, used.get(pdo.number))

    def dcf_pdo(self, pdo: EdsPdo, values: dict[tuple[int, int], Value],
                used: tuple[Mapping, int] | None) -> None:
        """The writes of one PDO's DCF values, and its layout."""
        c, plan, name = self.c, self.plan, pdo.name
        source = c.dcf.name if c.dcf is not None else "the DCF"
        comm, mapping = pdo.comm_index, pdo.map_index
        cob = values.get((comm, 1))
        kind = values.get((comm, 2))
        entries = sorted((sub, v) for (index, sub), v in values.items()
                         if index == mapping and sub >= 1)
        count = values.get((mapping, 0))
        remap = bool(entries) or count is not None
        current = pdo.can_id | pdo.cob_flags | (0 if pdo.enabled else COB_ID_INVALID)
        final = int(cob) if isinstance(cob, int) else current
        if remap or kind is not None:
            if cob_id_valid(final):
                self.write(comm, 1, final | COB_ID_INVALID, f"{name} disable", needed=True,
                           verify=False)
            else:
                self.write(comm, 1, final, f"{name} COB-ID (disabled)", needed=True)
            if kind is not None:
                self.write(comm, 2, kind, f"{name} transmission type", needed=True)
            if remap:
                self.write(mapping, 0, 0, f"{name} clear mapping", needed=True, verify=False)
                for sub, raw in entries:
                    self.write(mapping, sub, raw, f"{name} entry {sub}: {_entry_text(raw)}",
                               needed=True)
                self.write(mapping, 0, len(pdo.mapping) if count is None else count,
                           f"{name} mapping count", needed=True)
            if cob_id_valid(final):
                self.write(comm, 1, final, f"{name} enable", needed=True)
        elif cob is not None:
            self.write(comm, 1, final, f"{name} COB-ID", needed=True)
        layouts = plan.rpdos if pdo.kind == "RPDO" else plan.tpdos
        if used is None:
            action = "left" if cob_id_valid(final) else "disabled"
            note = f"enabled but empty in {source}" if action == "left" else ""
            layouts.append(PdoLayout(pdo.kind, pdo.number, comm, mapping, None, (), action,
                                     note))
            return
        mapped, can_id = used
        self.check_entries(pdo, mapped, configured=remap)
        transmission = kind if kind is not None else pdo.transmission_type
        if pdo.kind == "TPDO" and transmission != SYNC_EVERY_CYCLE:
            plan.refused.append(
                f"{name}: transmission type {transmission!r} in {source}; the CNC decodes "
                f"TPDOs sent at every SYNC ({SYNC_EVERY_CYCLE})")
        layouts.append(PdoLayout(pdo.kind, pdo.number, comm, mapping, can_id, mapped,
                                 "configured" if remap else "kept", f"from {source}"))

    def dcf_parameters(self) -> None:
        """The DCF's other values in :data:`PARAMETER_ORDER` (then by index); 0x6060 once
        more when the CNC runs another mode than the DCF brings the drive up in (an RPDO
        of the DCF carries it, or the plan refuses the mode)."""
        c, od = self.c, self.od
        source = c.dcf.name if c.dcf is not None else "the DCF"
        rank = {key: n for n, key in enumerate(PARAMETER_ORDER)}
        rest = sorted(((i, s, v) for i, s, v in c.dcf_values if i not in PDO_PARAMETERS),
                      key=lambda e: (rank.get((e[0], e[1]), len(rank)), e[0], e[1]))
        for index, subindex, value in rest:
            self.write(index, subindex, value, f"{self.name(index, subindex)} ({source})",
                       needed=True)
        mode = next((v for i, s, v in rest if (i, s) == (0x6060, 0)),
                    od.get(0x6060) if (0x6060, 0) in od else None)
        bits = od.get(0x6502) if (0x6502, 0) in od else 0
        if (isinstance(mode, int) and isinstance(bits, int) and bits
                and mode not in [int(m) for m in modes_from_bits(bits)]):
            names = ", ".join(m.name for m in modes_from_bits(bits)) or "none"
            self.plan.refused.append(
                f"0x6060 modes of operation = {mode} in {source}: not among the drive's modes "
                f"in {self.eds} (0x6502 = 0x{bits:08X}: {names})")
        if mode != int(c.mode):
            had = mode_name(mode) if isinstance(mode, int) else repr(mode)
            self.write(0x6060, 0, int(c.mode),
                       f"modes of operation: {c.mode.name} (the CNC's; {source} has {had})",
                       needed=True)

    def check_entries(self, pdo: EdsPdo, entries: Mapping, *, configured: bool) -> None:
        """Refuse a used PDO the CNC cannot code or configure (each problem one line)."""
        od, plan, name = self.od, self.plan, pdo.name
        rx = pdo.kind == "RPDO"
        limit = min(pdo.capacity, MAX_ENTRIES) if configured else MAX_ENTRIES
        if len(entries) > limit:
            plan.refused.append(
                f"{name}: {len(entries)} mapping entries, its mapping 0x{pdo.map_index:04X} "
                f"has {limit} entry sub-indices in {self.eds}"
            )
        total = 0
        for index, subindex, bits in entries:
            total += bits
            obj = f"0x{index:04X}:{subindex:02X}"
            try:
                MappingEntry(index, subindex, bits)
            except OdAccessError as err:
                plan.refused.append(f"{name}: {err.message}: the CNC codes whole bytes only")
                continue
            if index < 0x20 and (index, subindex) not in od:  # a dummy entry (CiA 301)
                try:
                    DataType(index)
                except ValueError:
                    plan.refused.append(f"{name}: {obj} is neither an object of {self.eds} "
                                        "nor a data type (dummy entry)")
                continue
            if (index, subindex) not in od:
                plan.refused.append(f"{name}: mapped object {obj} is not in {self.eds}; "
                                    "the CNC cannot code it")
                continue
            entry = od.entry(index, subindex)
            if entry.bits != bits:
                plan.refused.append(f"{name}: {entry.where()} is mapped with {bits} bits, "
                                    f"{entry.data_type.name} has {entry.bits} in {self.eds}")
            if configured and not entry.pdo_mappable:
                plan.refused.append(f"{name}: {entry.where()} is not PDO-mappable "
                                    f"(PDOMapping=0 in {self.eds})")
            if configured and not (entry.writable if rx else entry.readable):
                plan.refused.append(f"{name}: {entry.where()} is {entry.access} in "
                                    f"{self.eds}; an {pdo.kind} cannot carry it")
        if total > MAX_PDO_BITS:
            plan.refused.append(f"{name}: {total} bits exceed the {MAX_PDO_BITS} of a CAN "
                                "frame")

    def unused_pdo(self, pdo: EdsPdo) -> None:
        plan = self.plan
        layouts = plan.rpdos if pdo.kind == "RPDO" else plan.tpdos
        note = "enabled but empty in the EDS" if pdo.enabled and not pdo.mapping else ""
        if pdo.cob_writable:
            cob_id = pdo_can_id_of(pdo, self.c.node_id) | pdo.cob_flags | COB_ID_INVALID
            self.write(pdo.comm_index, 1, cob_id, f"{pdo.name} disable", needed=False)
            action = "disabled"
        elif pdo.enabled:
            what = ("the drive keeps sending it; the CNC ignores it" if pdo.kind == "TPDO"
                    else "the CNC never sends it")
            plan.skipped.append(
                f"0x{pdo.comm_index:04X}:01 {pdo.name} COB-ID: not writable in the drive's "
                f"EDS, {pdo.name} stays enabled; {what}"
            )
            action = "left"
        else:
            action = "disabled"
        layouts.append(PdoLayout(pdo.kind, pdo.number, pdo.comm_index, pdo.map_index, None,
                                 (), action, note))

    def needed_mapped(self) -> None:
        """The controlword and the target in the CNC's RPDO, the statusword and the position
        in a TPDO (each missing one a line of the refusal); the targets of the other modes
        of the run in the EDS (their RPDOs are checked like this one's when the switch
        needs a bring-up)."""
        c, od, plan = self.c, self.od, self.plan
        for mode in dict.fromkeys((*c.run_modes, *c.unmapped_modes)):
            target = MODE_TARGET[mode]
            if mode is not c.mode and target not in od:
                plan.refused.append(
                    f"{self.label(*target)}: not in {self.eds} (needed: the {mode.name} target "
                    "in the RPDO, a mode the run switches to)")
        target = MODE_TARGET[c.mode]
        active = c.rpdo_index()
        rpdo = c.rpdos[active] if active is not None else ()
        rx_layout = next((p for p in plan.rpdos if active is not None
                          and p.number == c.rpdo_numbers[active]), None)
        tx_objects = {e[:2] for pdo in c.tpdos for e in pdo}
        checks = [((0x6040, 0), {e[:2] for e in rpdo}, "RPDO"),
                  (target, {e[:2] for e in rpdo}, "RPDO"),
                  ((0x6041, 0), tx_objects, "TPDO"),
                  ((0x6064, 0), tx_objects, "TPDO")]
        for obj, mapped, kind in checks:
            label = self.label(*obj)
            why = NEEDED_OBJECTS[obj]
            if obj == target:
                why = f"the {c.mode.name} target in the RPDO"
            if obj not in od:
                plan.refused.append(f"{label}: not in {self.eds} (needed: {why})")
            elif obj in mapped:
                continue
            elif kind == "RPDO" and rx_layout is not None and rx_layout.action != "configured":
                what = "fixed" if rx_layout.action == "fixed" else "the drive's own"
                plan.refused.append(
                    f"{label}: not in the {what} mapping of {rx_layout.name} "
                    f"(0x{rx_layout.map_index:04X} in {self.eds}: "
                    f"{mapping_text(rx_layout.entries)}) (needed: {why})"
                )
            elif kind == "RPDO" and rx_layout is None:
                plan.refused.append(f"{label}: no RPDO of {self.eds} can carry it "
                                    f"(needed: {why})")
            elif not od.entry(*obj).pdo_mappable:
                plan.refused.append(f"{label}: not PDO-mappable in {self.eds} (needed: {why})")
            else:
                fixed = [p.name for p in plan.tpdos if p.action in ("fixed", "kept")]
                how = f" ({', '.join(fixed)}: fixed or kept mappings)" if fixed else ""
                plan.refused.append(f"{label}: in no TPDO the CNC decodes{how} "
                                    f"(needed: {why})")

    # -- parameters

    def parameters(self) -> None:
        c, od, plan = self.c, self.od, self.plan
        self.interpolation()
        self.write(0x1006, 0, c.cycle_us, "communication cycle period, µs", needed=False,
                   consequence=f"{OPTIONAL_OBJECTS[(0x1006, 0)]} ({c.cycle_us} µs)")
        self.write(0x6060, 0, int(c.mode), f"modes of operation: {c.mode.name}", needed=True)
        counts = c.encoder_counts_per_rev
        scaling = (f"the drive keeps its own encoder increments (the machine file has {counts} "
                   "inc/rev); the CNC reads the drive's units at bring-up")
        if (0x608F, 1) in od and not od.entry(0x608F, 1).writable:
            default = od.get(0x608F, 1)
            plan.skipped.append(f"0x608F:01 encoder increments: {od.entry(0x608F, 1).access} "
                                f"in the drive's EDS (default {default!r}), not written; "
                                f"{scaling}")
            self.read(0x608F, 1, "encoder increments (the drive's units)")
        else:
            self.write(0x608F, 1, counts, "encoder increments per revolution", needed=False,
                       consequence=scaling)
        if c.manufacturer_objects:  # the virtual drive's scaling objects (its EDS)
            self.write(0x2200, 1, c.scale_resolution_nm, "linear scale resolution, nm",
                       needed=False, consequence="the drive keeps its own scaling")
            self.write(0x2200, 2, c.feed_constant_nm, "feed constant, nm/rev", needed=False,
                       consequence="the drive keeps its own scaling")
            self.write(0x6076, 0, c.rated_torque_mNm, "motor rated torque, mN m",
                       needed=False, consequence=self._no_rated_torque())
        else:
            plan.skipped.append(
                "0x2000 gains, 0x2200 scaling, 0x2300 tension torque: manufacturer objects of "
                "the virtual drive, not written (manufacturer_objects = false); the drive "
                "keeps its own tuning")
        units = self.units(note=False)
        window = round(c.following_error_window_m / units.m_per_position_unit)
        self.write(0x6065, 0, window, "following error window, position units",
                   needed=False, consequence=OPTIONAL_OBJECTS[(0x6065, 0)])
        self.write(0x6066, 0, c.following_error_timeout_ms, "following error time out, ms",
                   needed=False, consequence=OPTIONAL_OBJECTS[(0x6066, 0)])
        if c.quick_stop_decel_m_s2 > 0:
            decel = round(c.quick_stop_decel_m_s2 / units.m_per_position_unit)
            self.write(0x6085, 0, decel, f"quick stop deceleration, position units/s² "
                       f"({c.quick_stop_decel_m_s2:g} m/s²)", needed=False,
                       consequence=OPTIONAL_OBJECTS[(0x6085, 0)])
        self.write(0x1017, 0, c.heartbeat_ms, "producer heartbeat time, ms", needed=False,
                   consequence=f"{OPTIONAL_OBJECTS[(0x1017, 0)]}; without one, the CNC "
                   "does not watch the drive's heartbeat")
        if c.heartbeat_consumer_ms:
            self.write(0x1016, 1, consumer_entry(c.cnc_node_id, c.heartbeat_consumer_ms),
                       f"consume CNC heartbeat (node {c.cnc_node_id})", needed=False,
                       consequence=OPTIONAL_OBJECTS[(0x1016, 1)])
        if c.gains is not None:
            if c.manufacturer_objects:
                for name, sub in GAIN_SUBINDEX.items():
                    self.write(0x2000, sub, float(getattr(c.gains, name)), f"gain {name}",
                               needed=False, consequence="the drive keeps its own gains")
            permille = round(c.gains.torque_limit_Nm / plan.rated_torque_Nm * 1000.0)
            self.write(0x6072, 0, permille, "max torque, ‰", needed=False,
                       consequence=f"{OPTIONAL_OBJECTS[(0x6072, 0)]} (the CNC's limit is "
                       f"{c.gains.torque_limit_Nm:g} N m)")

    def interpolation(self) -> None:
        """0x60C2: both sub-indices, or sub-index 1 alone for the index the EDS fixes; in
        interpolated position also 0x60C0 = 0, linear interpolation."""
        c, od, plan = self.c, self.od, self.plan
        if c.mode is OperationMode.INTERPOLATED_POSITION:
            self.write(0x60C0, 0, 0, "interpolation sub mode: linear", needed=False,
                       consequence=OPTIONAL_OBJECTS[(0x60C0, 0)])
        value, index = interpolation_period(c.cycle_us)
        consequence = f"{OPTIONAL_OBJECTS[(0x60C2, 1)]}: check it is {c.cycle_us} µs"
        sub2 = (0x60C2, 2)
        if sub2 in od and not od.entry(*sub2).writable:
            value_of = od.get(*sub2)
            fixed = int(value_of) if isinstance(value_of, int) else index
            coded = _coded(c.cycle_us, fixed)
            then = (f"0x60C2:01 = {coded} codes the {c.cycle_us} µs cycle" if coded is not None
                    else f"the {c.cycle_us} µs cycle cannot be coded with it; {consequence}")
            plan.skipped.append(f"0x60C2:02 interpolation time index: "
                                f"{od.entry(*sub2).access} in the drive's EDS (10^{fixed} s), "
                                f"not written; {then}")
            if coded is not None:
                self.write(0x60C2, 1, coded, "interpolation time period value", needed=False,
                           consequence=consequence)
            return
        self.write(0x60C2, 1, value, "interpolation time period value", needed=False,
                   consequence=consequence)
        self.write(0x60C2, 2, index, "interpolation time index", needed=False,
                   consequence=consequence)

    def undriven_rpdo_objects(self) -> None:
        """The objects of the modes' RPDOs the CNC does not drive (neither the controlword
        nor the target of a mode the RPDO is sent in): sent with the drive's value, read
        after the writes (0x6060 then reads the chosen mode)."""
        c, od, plan = self.c, self.od, self.plan
        for mapping, served in zip(c.rpdos, c.rpdo_modes, strict=True):
            if not served:
                continue  # never sent
            driven = {(0x6040, 0), *(MODE_TARGET[m] for m in served)}
            for index, subindex, _ in mapping:
                key = (index, subindex)
                if key in driven or key in plan.rpdo_values:
                    continue
                plan.rpdo_values[key] = initial_rpdo_value(od, c.mode, index, subindex)
                if key in od and od.entry(index, subindex).readable:
                    plan.reads.append(SdoRead(
                        index, subindex,
                        "RPDO object the CNC does not drive: sent with this value",
                        needed=True, after_writes=True))


def _entry_text(raw: Value) -> str:
    """``0x6040:00/16`` of a raw mapping entry."""
    if not isinstance(raw, int):
        return repr(raw)
    return f"0x{raw >> 16 & 0xFFFF:04X}:{raw >> 8 & 0xFF:02X}/{raw & 0xFF}"


def _coded(cycle_us: int, index: int) -> int | None:
    """The 0x60C2:01 value that codes ``cycle_us`` with a fixed index, or None."""
    if index >= -6:
        scale = 10 ** (index + 6)  # µs per unit of the value
        return cycle_us // scale if cycle_us % scale == 0 else None
    return cycle_us * 10 ** (-6 - index)


def pdo_can_id_of(pdo: EdsPdo, node_id: int) -> int:
    """The CAN-ID the CNC gives ``pdo`` (the predefined connection set for PDOs 1..4)."""
    return pdo_can_id(pdo.kind, pdo.number, node_id, pdo.can_id)


def plan_bringup(config: DriveConfig, *, rated_torque_mNm: int | None = None) -> BringUpPlan:
    """The bring-up plan of ``config``'s drive from its EDS (pure: no bus traffic).

    Parameters
    ----------
    config : DriveConfig
        The drive as configured (node, mode, mapping, scaling, EDS).
    rated_torque_mNm : int, optional
        0x6076 as read from the drive (a real drive, ``manufacturer_objects`` false): the
        base of the 0x6072 value; default: the EDS default of 0x6076, else
        ``config.rated_torque_Nm``.

    Returns
    -------
    BringUpPlan
        Check :attr:`BringUpPlan.refused` (or call :meth:`BringUpPlan.raise_if_refused`)
        before sending anything.
    """
    return _Planner(config, rated_torque_mNm).build()


def mode_name(value: int) -> str:
    """A mode of operation by name (``CSV``), or its number when CiA 402 has no such mode."""
    try:
        return OperationMode(value).name
    except ValueError:
        return f"{value} (no CiA 402 mode)"


__all__ = [
    "GAIN_SUBINDEX",
    "NEEDED_OBJECTS",
    "OPTIONAL_OBJECTS",
    "PARAMETER_ORDER",
    "SYNC_EVERY_CYCLE",
    "BringUpPlan",
    "BringUpRefusedError",
    "PdoLayout",
    "SdoRead",
    "SdoWrite",
    "mapping_text",
    "mode_name",
    "plan_bringup",
    "where",
]
