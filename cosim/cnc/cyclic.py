"""The CNC's cyclic exchange with one CiA 402 drive, in raw frames (no canopen).

:class:`CyclicAxis` holds precompiled :class:`struct.Struct` codecs of the axis's PDO mapping
(from its :class:`~cosim.cnc.drive_config.DriveConfig`), builds the RPDO of each cycle from a
controlword and an SI target, decodes the drive's TPDOs into SI actual values, tracks the
drive's EMCY and heartbeat frames, and walks the CiA 402 state machine with cyclic
controlwords. One cycle of the lockstep loop (docs/architecture.md "One bus cycle")::

    bus.send(axis.rpdo_frame(axis.next_controlword(), target_m, timestamp_s=t))
    bus.send(sync_frame(timestamp_s=t))
    ... drives poll, plant steps ...
    while (msg := bus.recv(0)) is not None:
        axis.on_frame(msg)

The RPDO is the one the configuration gives its mode (its number and CAN-ID from the EDS
layout: on our drive RPDO1 in CSP, RPDO2 in CSV, RPDO3 in CST; the other modes' RPDOs of the
run stay enabled and unsent). Objects mapped in it that the CNC does not drive (0x6060 in
many vendors' default RPDO, a velocity offset) are sent with the drive's own value, read at
bring-up (:attr:`cosim.cnc.bringup.BringUpReport.rpdo_values`), or before that with the
chosen mode for 0x6060 and the EDS default for the others: never a 0 the drive did not ask
for.

A NaN or infinite target is refused with :class:`~cosim.errors.CommissioningError` naming
the value; the axis then latches a quick stop: the caller sends
:meth:`CyclicAxis.quick_stop_frame` for the cycle at hand, and every following
:meth:`CyclicAxis.rpdo_frame` sends the quick-stop controlword and the last valid target, so
the drive ramps the axis to a stop (CiA 402 transition 11) while the run and its recording
continue.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Final

import can

from cosim.cnc.drive_config import DriveConfig, initial_rpdo_value
from cosim.errors import CommissioningError
from drivers.cia402 import (
    CW_ENABLE_IP_BIT,
    CW_QUICK_STOP,
    MODE_TARGET,
    POSITION_MODES,
    OperationMode,
    State,
    controlword_towards,
    decode_statusword,
)
from drivers.emcy import EMCY_BASE, EmcyMessage, parse_emcy_data
from drivers.errors import ProtocolError
from drivers.frames import data_frame
from drivers.nmt import HEARTBEAT_BASE, NmtState
from drivers.od import DataType, ObjectDictionary, OdAccessError, Value
from drivers.pdo import PdoCodec, build_codec
from drivers.sdo import SDO_RX_BASE, SDO_TX_BASE, SdoResponse, download_request, parse_response
from drivers.unit_scaling import DriveUnits

#: Builtins called every cycle, bound once (the compiled module looks a name up per call).
_isfinite: Final = math.isfinite
_round: Final = round
#: COB-ID of SYNC (CiA 301 0x1005 default).
SYNC_COB_ID: Final = 0x080
_INT32: Final = (-(1 << 31), (1 << 31) - 1)
_INT16: Final = (-(1 << 15), (1 << 15) - 1)


def sync_frame(*, timestamp_s: float = 0.0) -> can.Message:
    """The SYNC frame: COB-ID 0x080, no data (no SYNC counter, 0x1019 absent)."""
    return can.Message(
        arbitration_id=SYNC_COB_ID, is_extended_id=False, data=b"", timestamp=timestamp_s
    )


@dataclass
class AxisActuals:
    """Actual values of one axis from its last TPDOs, in SI units.

    ``position_inc`` (0x6064) and ``velocity_inc_s`` (0x606C) are in the drive's position
    units (encoder increments unless its factor group says otherwise, see
    :class:`drivers.unit_scaling.DriveUnits`) and position units/s; ``position_m`` is 0x6064
    expressed as table travel (× :attr:`~drivers.unit_scaling.DriveUnits.m_per_position_unit`);
    ``scale_position_m`` the linear scale (0x60E4.1 × resolution). Values not mapped in any
    TPDO stay NaN / None.
    """

    time_s: float = math.nan
    statusword: int | None = None
    state: State | None = None
    position_inc: int | None = None
    position_m: float = math.nan
    velocity_inc_s: int | None = None
    velocity_m_s: float = math.nan
    torque_permille: int | None = None
    torque_Nm: float = math.nan
    scale_inc: int | None = None
    scale_position_m: float = math.nan
    following_error_inc: int | None = None
    error_code: int | None = None
    mode_display: int | None = None
    tpdos_received: int = 0

    @property
    def feedback_position_m(self) -> float:
        """The axis position the CNC records and checks: the linear scale (0x60E4.1) when
        the drive sends it, else 0x6064 (on a linear axis such as a hydraulic cylinder, its
        linear encoder), m."""
        x = self.scale_position_m
        return self.position_m if math.isnan(x) else x


@dataclass
class _TpdoDecoder:
    codec: PdoCodec
    fields: tuple[int, ...]  # the _FIELD_OF code of each mapped object (0: not decoded)
    size: int  # bytes the mapping needs


#: The :class:`AxisActuals` field a TPDO object goes to, as a code (0: not decoded).
_STATUSWORD: Final = 1  # statusword (and the state decoded from it)
_POSITION: Final = 2  # position_inc, position_m
_VELOCITY: Final = 3  # velocity_inc_s, velocity_m_s
_TORQUE: Final = 4  # torque_permille, torque_Nm
_SCALE: Final = 5  # scale_inc, scale_position_m
_FOLLOWING_ERROR: Final = 6  # following_error_inc
_ERROR_CODE: Final = 7  # error_code
_MODE: Final = 8  # mode_display
#: The field code of each TPDO-mappable object the CNC understands.
_FIELD_OF: Final = {
    (0x6041, 0): _STATUSWORD,
    (0x6064, 0): _POSITION,
    (0x606C, 0): _VELOCITY,
    (0x6077, 0): _TORQUE,
    (0x60E4, 1): _SCALE,
    (0x60F4, 0): _FOLLOWING_ERROR,
    (0x603F, 0): _ERROR_CODE,
    (0x6061, 0): _MODE,
}


class CyclicAxis:
    """Raw-frame cyclic exchange with one drive (see the module docstring).

    Parameters
    ----------
    config : DriveConfig
        The axis as configured at bring-up (node, mode, mappings, scaling).
    rpdo_values : dict, optional
        ``(index, subindex) -> value`` of the RPDO objects the CNC does not drive, as read
        from the drive at bring-up; default: 0x6060 the chosen mode, others the EDS default.
    units : DriveUnits, optional
        The drive's units as read at bring-up (:attr:`cosim.cnc.bringup.BringUpReport.units`):
        positions in m per position unit, velocities in m/s per position unit/s, torques in
        ‰ of its rated torque, the scale in its resolution; default ``config.units`` (the
        machine file's: encoder increments, ``config.rated_torque_Nm``).

    Raises
    ------
    cosim.errors.CommissioningError
        If the RPDO lacks the controlword or the mode's target (the bring-up plan refuses
        such a drive first, naming the objects).

    Attributes
    ----------
    units : DriveUnits
        The units the codecs scale with.
    actual : AxisActuals
        Latest decoded actual values.
    emcy : list[EmcyMessage]
        EMCY telegrams received from the drive.
    nmt_state : NmtState | None
        From the drive's last heartbeat.
    sdo_responses : list[SdoResponse]
        Answers to :meth:`sdo_write_frame` requests, in arrival order.
    """

    def __init__(
        self,
        config: DriveConfig,
        *,
        rpdo_values: Mapping[tuple[int, int], Value] | None = None,
        units: DriveUnits | None = None,
    ) -> None:
        self.config = config
        node = config.node_id
        self._types = ObjectDictionary.from_eds(config.eds_path, node)
        type_of = self._type_of
        target_index = MODE_TARGET[config.mode]
        active = config.rpdo_index()
        rpdo = config.rpdos[active] if active is not None else ()
        objects = [e[:2] for e in rpdo]
        for needed in ((0x6040, 0), target_index):
            if needed not in objects:
                raise CommissioningError(
                    f"axis node {node}: the RPDO ({config.eds_path.name}) lacks "
                    f"0x{needed[0]:04X}.{needed[1]}, needed for {config.mode.name}"
                )
        assert active is not None  # the RPDO carries the controlword and the target
        self._rpdo_index = active
        self._rpdo_cob_id = config.rpdo_cob_ids[active]
        self._rpdo_codec = build_codec(rpdo, type_of)
        self._cw_slot = objects.index((0x6040, 0))
        self._target_slot = objects.index(target_index)
        given = rpdo_values or {}
        self._rpdo_values: list[int | float] = []
        for slot, (index, subindex) in enumerate(objects):
            value: Value = 0
            if slot not in (self._cw_slot, self._target_slot):
                value = given.get((index, subindex),
                                  initial_rpdo_value(self._types, config.mode, index, subindex))
            self._rpdo_values.append(value if isinstance(value, (int, float)) else 0)
        self._tpdo: dict[int, _TpdoDecoder] = {}
        for cob_id, mapping in zip(config.tpdo_cob_ids, config.tpdos, strict=True):
            codec = build_codec(mapping, type_of)
            fields = tuple(_FIELD_OF.get((e[0], e[1]), 0) for e in mapping)
            self._tpdo[cob_id] = _TpdoDecoder(codec, fields, codec.size)
        self._emcy_cob_id = EMCY_BASE + node
        self._heartbeat_cob_id = HEARTBEAT_BASE + node
        self._sdo_tx_cob_id = SDO_TX_BASE + node
        units = config.units if units is None else units
        self.units = units
        self._m_per_pu = units.m_per_position_unit
        self._scale_m = units.scale_resolution_m
        self._permille_per_Nm = 1000.0 / units.rated_torque_Nm
        self._mode = config.mode
        self._torque_target = config.mode is OperationMode.CST  # else a position/velocity
        self._target_range = _INT16 if self._torque_target else _INT32
        self._produces_heartbeat = self._has_heartbeat_producer()
        self.actual = AxisActuals()
        self.emcy: list[EmcyMessage] = []
        self.nmt_state: NmtState | None = None
        self.sdo_responses: list[SdoResponse] = []
        self.unknown_frames = 0
        self.last_controlword = 0
        self._last_target: float = 0.0
        self._quick_stop_reason: str | None = None
        #: When set, the SYNC time (s) that TPDOs are stamped with instead of their frame
        #: timestamp: over a real bus the timestamp is the receive time, not the latch time.
        self.sync_time_s: float | None = None

    @property
    def produces_heartbeat(self) -> bool:
        """The drive can produce a heartbeat: its EDS has 0x1017, writable (the bring-up sets
        it) or with a producer time. A drive without one is not watched by the CNC."""
        return self._produces_heartbeat

    def _has_heartbeat_producer(self) -> bool:
        if (0x1017, 0) not in self._types:
            return False
        entry = self._types.entry(0x1017, 0)
        return entry.writable or (isinstance(entry.value, int) and entry.value > 0)

    def _type_of(self, index: int, subindex: int) -> DataType:
        if index < 0x20 and (index, subindex) not in self._types:
            return DataType(index)  # a dummy entry of a fixed mapping (CiA 301)
        return self._types.entry(index, subindex).data_type

    # -- outgoing

    @property
    def node_id(self) -> int:
        """Drive node-ID."""
        return self.config.node_id

    @property
    def mode(self) -> OperationMode:
        """The cyclic mode of the axis (its configuration's)."""
        return self._mode

    @property
    def quick_stop_latched(self) -> str | None:
        """Why the axis latched a quick stop (the refused target), or None."""
        return self._quick_stop_reason

    def reset_quick_stop(self) -> None:
        """Release a latched quick stop (the caller has dealt with the bad target)."""
        self._quick_stop_reason = None

    def target_units(self, target: float) -> int:
        """Drive units of an SI target: CSP and interpolated position m -> position units, CSV
        m/s -> position units/s, CST N m -> ‰ of the rated torque (see :attr:`units`).

        Raises
        ------
        cosim.errors.CommissioningError
            If ``target`` is not finite or does not fit the target object's type.
        """
        if not isinstance(target, (int, float)) or not _isfinite(target):
            raise CommissioningError(
                f"axis node {self.node_id}: {self._mode.name} target {target!r} is not a finite "
                "number; quick stop commanded"
            )
        if self._torque_target:
            value = _round(target * self._permille_per_Nm)
        else:
            value = _round(target / self._m_per_pu)
        low, high = self._target_range
        if not low <= value <= high:
            raise CommissioningError(
                f"axis node {self.node_id}: {self._mode.name} target {target!r} is {value} in "
                f"drive units, outside {low}..{high}; quick stop commanded"
            )
        return value

    def rpdo_frame(
        self, controlword: int, target: float, *, timestamp_s: float = 0.0
    ) -> can.Message:
        """The RPDO of this cycle.

        Parameters
        ----------
        controlword : int
            0x6040 to send (see :meth:`next_controlword`).
        target : float
            CSP and interpolated position: position, m of table travel; CSV: velocity,
            m/s; CST: torque, N m.
        timestamp_s : float
            Simulation time of the cycle, s.

        Returns
        -------
        can.Message
            A new frame (the caller may keep it).

        Raises
        ------
        cosim.errors.CommissioningError
            If ``target`` is NaN/Inf or out of range; the axis then latches a quick stop.
        """
        return data_frame(self._rpdo_cob_id, self.rpdo_data(controlword, target), timestamp_s)

    @property
    def tpdo_cob_ids(self) -> tuple[int, ...]:
        """The CAN-IDs of the drive's TPDOs this axis decodes."""
        return tuple(self._tpdo)

    @property
    def own_cob_ids(self) -> frozenset[int]:
        """Every CAN-ID :meth:`on_data` takes: TPDOs, EMCY, heartbeat, SDO answers."""
        return frozenset((*self._tpdo, self._emcy_cob_id, self._heartbeat_cob_id,
                          self._sdo_tx_cob_id))

    @property
    def rpdo_cob_id(self) -> int:
        """The CAN-ID of the RPDO :meth:`rpdo_frame` builds."""
        return self._rpdo_cob_id

    def rpdo_data(self, controlword: int, target: float) -> bytes:
        """The payload of :meth:`rpdo_frame` (same checks, same quick-stop latch), for a
        bus that takes frames as records (:meth:`~drivers.virtual_bus.FastVirtualBus.send_record`
        at :attr:`rpdo_cob_id`)."""
        if self._quick_stop_reason is not None:
            controlword, target = CW_QUICK_STOP, self._last_target
        try:
            value = self.target_units(target)
        except CommissioningError as err:
            self._quick_stop_reason = str(err)
            raise
        if not 0 <= controlword <= 0xFFFF:
            raise CommissioningError(f"axis node {self.node_id}: controlword {controlword!r}")
        self._last_target = target
        self.last_controlword = controlword
        values = self._rpdo_values
        values[self._cw_slot] = controlword
        values[self._target_slot] = value
        return self._rpdo_codec.pack(*values)

    def set_rpdo_object(self, index: int, subindex: int, value: int) -> None:
        """Set another object mapped in the RPDO (e.g. 0x60B1 velocity offset), in drive
        units; it is sent with every following :meth:`rpdo_frame`.

        Raises
        ------
        cosim.errors.CommissioningError
            If the object is not mapped, is the controlword/target, or the value does not fit.
        """
        objects = [e[:2] for e in self.config.rpdos[self._rpdo_index]]
        if (index, subindex) not in objects:
            raise CommissioningError(
                f"axis node {self.node_id}: 0x{index:04X}:{subindex:02X} is not in the RPDO"
            )
        slot = objects.index((index, subindex))
        if slot in (self._cw_slot, self._target_slot):
            raise CommissioningError(
                f"axis node {self.node_id}: 0x{index:04X} is set by rpdo_frame()"
            )
        try:
            self._types.entry(index, subindex).check(value)
        except OdAccessError as err:
            raise CommissioningError(f"axis node {self.node_id}: {err.message}") from err
        self._rpdo_values[slot] = value

    def quick_stop_frame(self, *, timestamp_s: float = 0.0) -> can.Message:
        """An RPDO with the quick-stop controlword and the last valid target."""
        values = self._rpdo_values
        values[self._cw_slot] = CW_QUICK_STOP
        values[self._target_slot] = self.target_units(self._last_target)
        self.last_controlword = CW_QUICK_STOP
        return data_frame(self._rpdo_cob_id, self._rpdo_codec.pack(*values), timestamp_s)

    def next_controlword(self, goal: State = State.OPERATION_ENABLED) -> int:
        """Controlword that walks the drive towards ``goal`` from its last reported state
        (shutdown 0x06 -> switch on 0x07 -> enable 0x0F; fault reset on a 0->1 edge of bit
        7); 0x0000 while no statusword has arrived. In interpolated position, a drive in
        Operation enabled also gets bit 4 (enable ip mode): 0x1F."""
        state = self.actual.state
        if state is None:
            return 0x0000
        controlword = controlword_towards(state, goal, last_controlword=self.last_controlword)
        if (self._mode is OperationMode.INTERPOLATED_POSITION
                and goal is State.OPERATION_ENABLED and state is State.OPERATION_ENABLED):
            controlword |= CW_ENABLE_IP_BIT  # follow the data records from now on
        return controlword

    def hold_target(self) -> float:
        """A target that holds the axis where it is: CSP and interpolated position the actual
        position (m), CSV 0 m/s, CST 0 N m. Send it while enabling so the first position
        target does not jump."""
        if self._mode in POSITION_MODES:
            if self.actual.position_inc is None:
                return 0.0
            return self.actual.position_inc * self._m_per_pu
        return 0.0

    def sdo_write_frame(
        self, index: int, subindex: int, value: Value, *, timestamp_s: float = 0.0
    ) -> can.Message:
        """An expedited SDO download request for the lockstep loop (the drive answers in its
        next poll; the answer lands in :attr:`sdo_responses`).

        Raises
        ------
        cosim.errors.CommissioningError
            If the object is not in the EDS, the value does not fit, or it needs more than
            4 bytes (segmented transfer needs :func:`cosim.cnc.bringup.write_sdo`).
        """
        try:
            entry = self._types.entry(index, subindex)
            data = entry.encode(entry.check(value))
        except OdAccessError as err:
            raise CommissioningError(
                f"axis node {self.node_id}: SDO write 0x{index:04X}:{subindex:02X} = {value!r}: "
                f"{err.message}"
            ) from err
        if not 1 <= len(data) <= 4:
            raise CommissioningError(
                f"axis node {self.node_id}: 0x{index:04X}:{subindex:02X} needs {len(data)} "
                "bytes; only expedited writes are sent cyclically"
            )
        return can.Message(
            arbitration_id=SDO_RX_BASE + self.node_id,
            is_extended_id=False,
            data=download_request(index, subindex, data),
            timestamp=timestamp_s,
        )

    # -- incoming

    def on_frame(self, msg: can.Message) -> bool:
        """Consume a frame of this drive (TPDO, EMCY, heartbeat, SDO answer).

        Returns
        -------
        bool
            True when the frame belonged to this axis.
        """
        return self.on_data(msg.arbitration_id, msg.data, msg.timestamp)

    def on_data(self, cob_id: int, data: bytes | bytearray, timestamp_s: float) -> bool:
        """:meth:`on_frame` of a frame given by its CAN-ID, payload and time (s)."""
        decoder = self._tpdo.get(cob_id)
        if decoder is not None:
            return self._on_tpdo(decoder, data, timestamp_s)
        if cob_id == self._emcy_cob_id:
            try:
                self.emcy.append(parse_emcy_data(cob_id, data, timestamp_s, self.node_id))
            except ProtocolError:
                self.unknown_frames += 1
            return True
        if cob_id == self._heartbeat_cob_id and len(data) == 1:
            try:
                self.nmt_state = NmtState(data[0])
            except ValueError:
                self.unknown_frames += 1
            return True
        if cob_id == self._sdo_tx_cob_id:
            try:
                self.sdo_responses.append(parse_response(data))
            except ProtocolError:
                self.unknown_frames += 1
            return True
        return False

    def _on_tpdo(self, decoder: _TpdoDecoder, data: bytes | bytearray,
                 timestamp_s: float) -> bool:
        if len(data) < decoder.size:
            self.unknown_frames += 1  # a short TPDO is ignored, as the drive does (CiA 301)
            return True
        actual = self.actual
        values = decoder.codec.unpack(data)
        fields = decoder.fields
        # Each mapped object into its field, and the SI value derived from it: the same
        # values as deriving every field after each TPDO, as the fields not in this TPDO
        # and their SI values are unchanged.
        for k in range(len(fields)):
            code = fields[k]
            if code == 0:
                continue
            value = int(values[k])
            if code == _STATUSWORD:
                if value != actual.statusword:  # else the state decoded from it stands
                    try:
                        actual.state = decode_statusword(value)
                    except ProtocolError:
                        actual.state = None
                actual.statusword = value
            elif code == _POSITION:
                actual.position_inc = value
                actual.position_m = value * self._m_per_pu
            elif code == _VELOCITY:
                actual.velocity_inc_s = value
                actual.velocity_m_s = value * self._m_per_pu
            elif code == _TORQUE:
                actual.torque_permille = value
                actual.torque_Nm = value / self._permille_per_Nm
            elif code == _SCALE:
                actual.scale_inc = value
                actual.scale_position_m = value * self._scale_m
            elif code == _FOLLOWING_ERROR:
                actual.following_error_inc = value
            elif code == _ERROR_CODE:
                actual.error_code = value
            else:
                actual.mode_display = value
        actual.time_s = timestamp_s if self.sync_time_s is None else self.sync_time_s
        actual.tpdos_received += 1
        return True

    @property
    def position_unit_m(self) -> float:
        """One position unit of the drive (0x6064's increment) as travel, m."""
        return self._m_per_pu

    @property
    def enabled(self) -> bool:
        """True when the drive last reported Operation enabled."""
        return self.actual.state is State.OPERATION_ENABLED

    @property
    def faulted(self) -> bool:
        """True when the drive last reported Fault or Fault reaction active."""
        return self.actual.state in (State.FAULT, State.FAULT_REACTION_ACTIVE)

