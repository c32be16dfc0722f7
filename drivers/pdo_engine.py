"""The virtual drive's PDO engine: mappings from the object dictionary, RPDOs latched at
SYNC, TPDOs sent on SYNC (CiA 301 §7.2.2, §7.5.2.35-38).

:class:`PdoEngine` owns the PDOs the drive's EDS has: every PDO number whose communication
(0x1400.. / 0x1800..) and mapping (0x1600.. / 0x1A00..) parameters both exist, up to the 512
per direction of CiA 301 (four and four on our drive; a vendor drive may have fewer or more).
It compiles each PDO into a :class:`drivers.pdo.PdoCodec`, and recompiles it whenever an SDO
changes its parameters; the OD hooks it installs refuse a change outside NMT
pre-operational, a CAN-ID change of a valid PDO, a mapping change of a valid PDO, unmappable
objects and mappings over 64 bits. A *fixed* mapping (its entries read-only or constant in
the EDS) is refused by the object dictionary itself, with SDO abort 0x06010002 (CiA 301: a
static mapping is read-only); a PDO number the EDS lacks answers 0x06020000.

Per bus cycle the drive hands it:

* each RPDO frame of the right length (:meth:`PdoEngine.receive`): a synchronous RPDO
  (transmission type 0..240) is kept until the next SYNC, an event-driven one (254, 255)
  is written to its objects at once;
* the SYNC: :meth:`PdoEngine.send_tpdos` sends the TPDOs that are due with the values the
  drive latched (type n = 1..240: every n-th SYNC; type 0, synchronous acyclic, and the
  event-driven types 254 and 255: at the SYNC after their data changed, and at the first
  SYNC in operational: the drive's events are evaluated once per bus cycle; the event
  timer and inhibit time are not modelled), then :meth:`PdoEngine.apply_pending` writes the
  RPDOs received before that SYNC.

Length checks, counters and EMCY stay with the drive (:mod:`drivers.virtual_drive`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

from drivers.nmt import NmtState
from drivers.od import (
    AbortCode,
    DeviceStateError,
    EdsError,
    ObjectDictionary,
    OdAccessError,
    OdEntry,
    PdoMappingError,
    Value,
    ValueRangeError,
)
from drivers.pdo import (
    COB_ID_EXTENDED,
    MAX_PDO_BITS,
    RPDO_COMM_BASE,
    RPDO_MAP_BASE,
    TPDO_COMM_BASE,
    TPDO_MAP_BASE,
    TRANSMISSION_EVENT_MANUFACTURER,
    TRANSMISSION_EVENT_PROFILE,
    TRANSMISSION_SYNC_ACYCLIC,
    TRANSMISSION_SYNC_MAX,
    MappingEntry,
    PdoCodec,
    can_id_of,
    check_cob_id,
    cob_id_valid,
)

#: PDOs per direction CiA 301 allows (0x1400..0x15FF, 0x1800..0x19FF).
MAX_PDOS: Final = 512


@dataclass
class RxPdo:
    """One receive PDO as compiled from its parameters.

    Attributes
    ----------
    number : int
        PDO number, 1..512.
    can_id : int
        11-bit CAN-ID.
    valid : bool
        COB-ID bit 31 clear: the PDO exists.
    transmission : int
        Transmission type (0..240 synchronous, 254/255 event-driven).
    entries : list of OdEntry
        The mapped objects, in frame order.
    codec : PdoCodec or None
        Packer of the mapping (None for an empty mapping).
    pending : bytes or None
        Payload of a synchronous RPDO received since the last SYNC.
    """

    number: int
    can_id: int
    valid: bool
    transmission: int
    entries: list[OdEntry]
    codec: PdoCodec | None
    pending: bytes | None = None

    @property
    def synchronous(self) -> bool:
        """Transmission type 0..240: the data take effect at the next SYNC."""
        return self.transmission <= TRANSMISSION_SYNC_MAX

    @property
    def size(self) -> int:
        """Mapped length, bytes (0 for an empty mapping)."""
        return 0 if self.codec is None else self.codec.size


@dataclass
class TxPdo:
    """One transmit PDO as compiled from its parameters (fields as in :class:`RxPdo`).

    Attributes
    ----------
    sync_count : int
        SYNCs since the last transmission (type n sends on every n-th SYNC).
    last_sent : bytes or None
        Payload of the last transmission (types 0, 254 and 255 send when it changes).
    """

    number: int
    can_id: int
    valid: bool
    transmission: int
    entries: list[OdEntry]
    codec: PdoCodec | None
    sync_count: int = 0
    last_sent: bytes | None = None


class PdoEngine:
    """The PDOs of one drive (see the module docstring).

    Parameters
    ----------
    od : ObjectDictionary
        The drive's objects; :meth:`install_hooks` attaches the PDO parameter hooks.
    send : callable
        ``send(can_id, data)`` puts one frame on the bus.
    nmt_state : callable
        Returns the drive's NMT state (PDO parameters are writable in pre-operational only).
    changed : callable
        Called after a PDO was recompiled (the drive rebuilds its CAN-ID dispatch).

    Attributes
    ----------
    rpdo_numbers, tpdo_numbers : tuple of int
        The PDO numbers the object dictionary has, ascending.
    rpdos, tpdos : list
        :class:`RxPdo` / :class:`TxPdo` in the order of those numbers (after
        :meth:`build_all`).
    """

    def __init__(
        self,
        od: ObjectDictionary,
        *,
        send: Callable[[int, bytes], None],
        nmt_state: Callable[[], NmtState],
        changed: Callable[[], None],
    ) -> None:
        self.od = od
        self._send = send
        self._nmt_state = nmt_state
        self._changed = changed
        self.rpdo_numbers = self._numbers(RPDO_COMM_BASE, RPDO_MAP_BASE)
        self.tpdo_numbers = self._numbers(TPDO_COMM_BASE, TPDO_MAP_BASE)
        self.rpdos: list[RxPdo] = []
        self.tpdos: list[TxPdo] = []

    def _numbers(self, comm_base: int, map_base: int) -> tuple[int, ...]:
        objects = self.od.objects
        return tuple(n + 1 for n in range(MAX_PDOS)
                     if comm_base + n in objects and map_base + n in objects)

    # ------------------------------------------------------------------ set-up

    def install_hooks(self) -> None:
        """Attach the validation and recompile hooks to the PDO parameters the drive has."""
        add = self.od.add_hooks
        for numbers, comm_base, map_base, is_rx in (
            (self.rpdo_numbers, RPDO_COMM_BASE, RPDO_MAP_BASE, True),
            (self.tpdo_numbers, TPDO_COMM_BASE, TPDO_MAP_BASE, False),
        ):
            for number in numbers:
                add(comm_base + number - 1, validate=self._validate_comm,
                    changed=self._pdo_changed)
                add(map_base + number - 1, validate=self._validate_map(is_rx),
                    changed=self._pdo_changed)

    def build_all(self) -> None:
        """Compile every PDO from the objects (after boot or reset).

        Raises
        ------
        drivers.od.EdsError
            If a mapping in the objects is invalid.
        """
        self.rpdos, self.tpdos = [], []
        for n in self.rpdo_numbers:
            self.build(n, rx=True)
        for n in self.tpdo_numbers:
            self.build(n, rx=False)

    def build(self, number: int, *, rx: bool) -> None:
        """Compile RPDO (``rx``) or TPDO ``number`` (one of :attr:`rpdo_numbers` /
        :attr:`tpdo_numbers`) from its parameters.

        Raises
        ------
        drivers.od.EdsError
            If its mapping is invalid.
        """
        comm = (RPDO_COMM_BASE if rx else TPDO_COMM_BASE) + number - 1
        mapping = (RPDO_MAP_BASE if rx else TPDO_MAP_BASE) + number - 1
        cob_id = int(self.od.get(comm, 1))
        transmission = int(self.od.get(comm, 2))
        count = int(self.od.get(mapping, 0))
        entries: list[OdEntry] = []
        maps: list[MappingEntry] = []
        try:
            for sub in range(1, count + 1):
                m = MappingEntry.from_raw(int(self.od.get(mapping, sub)))
                entries.append(self._mappable(m, rx))
                maps.append(m)
            codec = PdoCodec(maps, [e.data_type for e in entries]) if maps else None
        except PdoMappingError as err:
            raise EdsError(f"0x{mapping:04X}: invalid PDO mapping: {err}") from err
        valid = cob_id_valid(cob_id)
        if rx:
            pdo = RxPdo(number, can_id_of(cob_id), valid, transmission, entries, codec)
            _put(self.rpdos, self.rpdo_numbers, pdo)
        else:
            tpdo = TxPdo(number, can_id_of(cob_id), valid, transmission, entries, codec)
            _put(self.tpdos, self.tpdo_numbers, tpdo)

    def rx_mapped(self, index: int, subindex: int) -> bool:
        """True when object ``index``.``subindex`` is mapped in a valid RPDO."""
        return any(pdo.valid and any(e.index == index and e.subindex == subindex
                                     for e in pdo.entries) for pdo in self.rpdos)

    # ------------------------------------------------------------------ cyclic

    def receive(self, pdo: RxPdo, data: bytes | bytearray) -> bool:
        """Take the payload of an RPDO (at least :attr:`RxPdo.size` bytes, checked by the
        drive; extra bytes are ignored).

        Returns
        -------
        bool
            True when the objects were written now (an event-driven RPDO); False when the
            payload waits for the next SYNC, or the mapping is empty.
        """
        codec = pdo.codec
        if codec is None:
            return False
        if pdo.synchronous:
            pdo.pending = bytes(data[: codec.size])
            return False
        self._apply(pdo, bytes(data[: codec.size]))
        return True

    def apply_pending(self) -> None:
        """At SYNC: write the synchronous RPDOs received since the last SYNC."""
        for pdo in self.rpdos:
            if pdo.pending is not None:
                self._apply(pdo, pdo.pending)
                pdo.pending = None

    def send_tpdos(self) -> int:
        """At SYNC: send the TPDOs due now with their objects' current values.

        Returns
        -------
        int
            Frames sent.
        """
        sent = 0
        for pdo in self.tpdos:
            if not pdo.valid or pdo.codec is None:
                continue
            transmission = pdo.transmission
            if 1 <= transmission <= TRANSMISSION_SYNC_MAX:
                pdo.sync_count += 1
                if pdo.sync_count < transmission:
                    continue
                pdo.sync_count = 0
                data = pdo.codec.pack(*[entry.value for entry in pdo.entries])
            elif transmission in _ON_CHANGE:
                data = pdo.codec.pack(*[entry.value for entry in pdo.entries])
                if data == pdo.last_sent:
                    continue
            else:
                continue  # 241..253: reserved or RTR-only, which this drive does not serve
            pdo.last_sent = data
            self._send(pdo.can_id, data)
            sent += 1
        return sent

    def restart_events(self) -> None:
        """Forget the last payloads: the next SYNC sends every change-driven TPDO (entering
        NMT operational)."""
        for pdo in self.tpdos:
            pdo.last_sent = None

    @staticmethod
    def _apply(pdo: RxPdo, data: bytes) -> None:
        assert pdo.codec is not None
        entries = pdo.entries
        values = pdo.codec.unpack(data)
        if len(values) != len(entries):  # pragma: no cover - the codec is the mapping's
            raise PdoMappingError(f"RPDO {pdo.number}: {len(values)} values for "
                                  f"{len(entries)} mapped objects")
        for k in range(len(entries)):
            entries[k].value = values[k]

    # ------------------------------------------------------------------ OD hooks

    def _require_pre_operational(self, entry: OdEntry) -> None:
        state = self._nmt_state()
        if state is not NmtState.PRE_OPERATIONAL:
            raise DeviceStateError(
                f"{entry.where()}: PDO configuration is writable in pre-operational only "
                f"(NMT state {state.name})"
            )

    def _validate_comm(self, entry: OdEntry, value: Value) -> None:
        self._require_pre_operational(entry)
        value = int(value)
        if entry.subindex == 1:
            if value & COB_ID_EXTENDED:
                raise ValueRangeError(
                    f"{entry.where()} = 0x{value:08X}: 29-bit CAN-IDs are not supported"
                )
            can_id = can_id_of(value)
            if can_id == 0 or value & 0x1FFFF800:
                raise ValueRangeError(f"{entry.where()} = 0x{value:08X}: invalid CAN-ID")
            check_cob_id(entry.where(), value)
            old = int(entry.value)
            if cob_id_valid(old) and cob_id_valid(value) and can_id_of(old) != can_id:
                # CiA 301 §7.5.2.35: the CAN-ID may change only while the PDO is invalid.
                raise ValueRangeError(
                    f"{entry.where()}: CAN-ID change 0x{can_id_of(old):03X} -> "
                    f"0x{can_id:03X} while the PDO is valid"
                )
        elif entry.subindex == 2 and not (value <= TRANSMISSION_SYNC_MAX
                                          or value in _ON_CHANGE):
            raise ValueRangeError(
                f"{entry.where()} = {value}: supported transmission types are 0..240, "
                "254, 255"
            )

    def _validate_map(self, is_rx: bool) -> Callable[[OdEntry, Value], None]:
        def validate(entry: OdEntry, value: Value) -> None:
            self._require_pre_operational(entry)
            comm = (RPDO_COMM_BASE if is_rx else TPDO_COMM_BASE) + _offset(entry.index)
            if cob_id_valid(int(self.od.get(comm, 1))):
                raise DeviceStateError(
                    f"{entry.where()}: mapping writable only while the PDO is invalid "
                    f"(0x{comm:04X}:01 bit 31 set)"
                )
            if entry.subindex == 0:
                raws = [int(self.od.get(entry.index, s)) for s in range(1, int(value) + 1)]
                entries = [self._mappable(MappingEntry.from_raw(r), is_rx) for r in raws]
                total = sum(e.bits or 0 for e in entries)
                if total > MAX_PDO_BITS:
                    raise PdoMappingError(
                        f"{entry.where()} = {value!r}: {total} mapped bits exceed {MAX_PDO_BITS}",
                        AbortCode.PDO_LENGTH_EXCEEDED,
                    )
            else:
                if int(self.od.get(entry.index, 0)) != 0:
                    raise DeviceStateError(
                        f"{entry.where()}: set sub-index 0 to 0 before changing the mapping"
                    )
                if int(value) != 0:
                    self._mappable(MappingEntry.from_raw(int(value)), is_rx)

        return validate

    def _mappable(self, mapping: MappingEntry, is_rx: bool) -> OdEntry:
        try:
            target = self.od.entry(mapping.index, mapping.subindex)
        except OdAccessError as err:
            raise PdoMappingError(f"cannot map 0x{mapping.raw:08X}: {err.message}") from err
        direction_ok = target.writable if is_rx else target.readable
        if not target.pdo_mappable or not direction_ok or target.bits != mapping.bits:
            raise PdoMappingError(
                f"cannot map {target.where()} with {mapping.bits} bits into an "
                f"{'RPDO' if is_rx else 'TPDO'} (PDOMapping={int(target.pdo_mappable)}, "
                f"access {target.access}, {target.bits} bits)"
            )
        return target

    def _pdo_changed(self, entry: OdEntry, value: Value) -> None:
        index = entry.index
        self.build(_offset(index) + 1, rx=index < TPDO_COMM_BASE)
        self._changed()


#: TPDO transmission types sent when their data change (CiA 301 table 71: 0 synchronous
#: acyclic, 254/255 event-driven).
_ON_CHANGE: Final = frozenset({TRANSMISSION_SYNC_ACYCLIC, TRANSMISSION_EVENT_MANUFACTURER,
                        TRANSMISSION_EVENT_PROFILE})


def _offset(index: int) -> int:
    """PDO number − 1 of a PDO parameter index (0x1400.., 0x1600.., 0x1800.., 0x1A00..)."""
    return (index - RPDO_COMM_BASE) % MAX_PDOS


def _put(pdos: list, numbers: tuple[int, ...], pdo: RxPdo | TxPdo) -> None:
    """Store ``pdo`` at its number's place in ``pdos`` (appended during build_all)."""
    position = numbers.index(pdo.number)
    if position < len(pdos):
        pdos[position] = pdo
    else:
        pdos.append(pdo)


__all__ = ["MAX_PDOS", "PdoEngine", "RxPdo", "TxPdo"]
