"""A virtual CiA 402 servo drive: the CANopen node in front of a drive firmware.

:class:`VirtualServoDrive` is an NMT slave with boot-up and heartbeat, an SDO server on the
object dictionary of its EDS, synchronous PDOs (RPDOs latched at SYNC, TPDOs sent on SYNC)
with a mapping writable by SDO in pre-operational, the CiA 402 state machine, the cyclic
synchronous modes CSP/CSV/CST, unit scaling, fault monitoring with EMCY and fault reaction,
and a measuring function (chirp injection and a drive-rate trace buffer).

It never steps the plant. The co-simulation master drives it, once per bus cycle::

    drive.poll(t_ns)         # frames received since the last cycle; True on SYNC
    <master steps the plant one bus cycle>
    drive.after_cycle(t_ns + cycle_ns)   # fault checks, trace capture

On SYNC (``poll``) the drive (a) sends its TPDOs with the actual values latched at SYNC
(``firmware.actual``: the end of the last cycle), (b) takes the targets of the RPDOs received
before that SYNC, (c) hands them to the firmware (``set_command``, mode from 0x6060, OFF unless
Operation enabled; the quick-stop ramp in Quick stop / Fault reaction) and, while the measuring
function runs, the excitation samples of the coming cycle (``set_excitation``). Frames after
the SYNC stay queued for the next poll.

During bring-up the CNC's SDO client blocks on answers, so :meth:`VirtualServoDrive.serving`
answers frames from a thread; afterwards the lockstep loop polls from the main thread.

Measuring function (manufacturer object 0x2100, written by SDO, e.g. with the lockstep
``CyclicAxis.sdo_write_frame``): :mod:`drivers.measuring` holds its state machine, the chirp
and the trace buffer; from the SYNC after .1 = 1 the drive hands the chirp of each cycle to
``firmware.set_excitation`` and copies ``firmware.trace`` after every cycle.
:meth:`VirtualServoDrive.measurement` returns the excitation and the traces as arrays.

Faults (transition 13, EMCY with the code, fault reaction = the 0x6085 quick-stop ramp as a
CSV ramp to zero speed, then Fault with the firmware OFF): following error (CSP, 0x6065 /
0x6066, EMCY 0x8611), torque limit for longer than 0x2001.1 (0x8311), a target outside
0x607D / 0x6080 / 0x6072 (0x6320), a silent heartbeat producer of 0x1016 (0x8130), and NMT
leaving operational while powered (0x8100). :attr:`VirtualServoDrive.fault_log` keeps a
message naming the offending value.

NMT stop, enter pre-operational (when leaving operational), reset communication and reset
node while the power stage is on first run the abort connection reaction 0x6007 (without
the object: the CiA 402 default 1 = fault, EMCY 0x8100 and the 0x6085 ramp; 2 disable
voltage; 3 quick stop; 0 none). Reset communication then resets 0x1000..0x1FFF and sends
the boot-up at once while the ramp goes on; reset node waits for the ramp's standstill,
then resets every object and boots (power stage off, boot-up 0x700 + id ``00``). The halt
bit (controlword bit 8) in Operation enabled ramps to standstill on the 0x605D ramp (1:
0x6084, 2 or no 0x605D: 0x6085), holds there with statusword bit 10 set and follows the
targets again once it clears. A SYNC has no data, or one counter byte when 0x1019 > 1; other
lengths are counted (``sync_bad_length``) and ignored. Restricted CAN-IDs (CiA 301 §7.3.5)
written to 0x1005, 0x1014 or a PDO COB-ID are refused with abort 0x06090030.

Units on the bus (CiA 402 "user units" of this drive, :mod:`drivers.unit_scaling`): position
in position units (motor encoder increments, 0x608F increments per revolution, unless the
EDS has the factor group 0x6091/0x6092), velocity in position units/s, torque in ‰ of the
rated torque 0x6076 (mN m), 0x6080 in rpm, 0x6085 in position units/s², 0x60E4.1 in
linear-scale increments (0x2200.1 nm). The firmware works in its velocity unit,
``feedback_scale`` × rad/s with feedback_scale = feed / 2π, i.e. m/s of the motor-side
linear axis.

A vendor's EDS (the twin of a real drive)
-----------------------------------------
The drive runs on any CiA 402 EDS. From the EDS it takes its object dictionary (access
rights, limits and defaults: it refuses by SDO abort what the vendor drive would refuse), its
supported modes (0x6502: writing 0x6060 with a mode the EDS lacks is refused with abort
0x06090030; a mode the EDS has but the firmware does not run, e.g. profile position, is
accepted and faults when the drive is enabled in it: the firmware runs CSP, CSV, CST and,
where the EDS has the data record 0x60C1.1, interpolated position),
its PDOs (how many, their default mappings, fixed mappings; :mod:`drivers.pdo_engine`), its
identity 0x1018 and the rest of its objects as the file gives them.

*Our own objects* are the manufacturer objects of the shipped EDS: 0x2000 firmware gains,
0x2001 torque-limit time, 0x2100 measuring function, 0x2200 scaling (linear-scale resolution
and feed constant), 0x2300 tension torque (:data:`OWN_OBJECTS`). The drive uses them only
when the EDS has every one of them with our layout (:func:`own_object_mismatches`, as our
EDS and its DCF copies do); a vendor uses those indices for its own objects, which the drive
leaves alone. Without them, what the firmware needs comes from the machine file, passed in as
a :class:`drivers.unit_scaling.DriveTwin`: the gains, the feed and the linear-scale
resolution, the encoder increments when the EDS has no 0x608F and the rated torque when it has
no 0x6076. The measuring function is then unavailable (a commissioning FRF needs our drive; a
CNC's moves need none), and so is the torque-limit-time check.

The twin is the machine file's drive, so the scaling objects the EDS has start at the
machine file's values (they become their defaults, which NMT reset node restores):
0x608F.1 = ``counts_per_rev`` × 0x608F.2 (read-only or not: the encoder the twin has) and
0x6076 = ``rated_torque_Nm``; on our own drive also 0x2200 (scale resolution, feed), 0x2000
(gains) and 0x6072 (the gains' torque limit). A CNC that writes no manufacturer object
(``drive.manufacturer_objects = false``) then agrees with the drive on the units. A 0x60C2
interpolation period the EDS leaves unset starts at the bus cycle. Objects a vendor EDS lacks
are device-internal stand-ins, unreachable by SDO or PDO: no 0x6072 / 0x607D / 0x6080 means
no such range check, no 0x6085 (or 0) ramps at the twin's ``quick_stop_decel_m_s2``, no
0x60B1 / 0x60B2 offsets are zero. A drive without 0x6040 or 0x6041 is refused.

*Interpolated position* (mode 7, CiA 402-2 §12) runs with linear interpolation (0x60C0 = 0,
the only sub-mode accepted) and a one-record buffer: while controlword bit 4 (enable ip
mode) is set in Operation enabled, the position of each SYNC's data record 0x60C1.1 is
reached one interpolation period later, interpolated linearly across it (as CSP targets
are); statusword bit 12 (ip mode active) says so. With bit 4 clear the axis holds the
position it has. In CSP and interpolated position, the twin's ``position_feedforward`` adds
the slope of the interpolated target to the velocity set-point (the velocity feed-forward a
drive's position loop derives from its own command; 0 by default).

A change of 0x6060 while the power stage is on is refused (abort 0x08000022) when the new
mode's target is mapped in no RPDO: the axis would otherwise follow a target that nothing
sends. 0x607D position limits whose minimum would exceed their maximum are refused
(0x06040043).

The drive is assembled from parts, each in its own module:

* :mod:`drivers.pdo_engine`: the PDOs (mappings, RPDO latch at SYNC, TPDO send);
* :mod:`drivers.monitoring`: supervision (following error, torque limit, heartbeat
  consumer), errors and EMCY, the fault log and the stop ramp of the fault reaction;
* :mod:`drivers.unit_scaling`: SI <-> drive units (and the firmware gains from 0x2000 or
  the twin);
* :mod:`drivers.measuring`: the measuring function (0x2100, our own drive only);
* :mod:`drivers.cia402`, :mod:`drivers.nmt`, :mod:`drivers.sdo`: state machine, NMT
  slave and heartbeat producer, SDO server.

This module holds the node itself: frame dispatch, SYNC handling, the CiA 402 state machine
glue, the cyclic command path (CSP/CSV/CST with their range checks) and the OD hooks that
tie the parts to the objects.
"""

from __future__ import annotations

import contextlib
import functools
import math
import struct
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import can

from drivers.cia402 import (
    CW_DISABLE_VOLTAGE,
    CW_ENABLE_IP_BIT,
    CW_HALT_BIT,
    CW_QUICK_STOP,
    MODE_TARGET,
    SW_DRIVE_FOLLOWS_COMMAND,
    SW_FOLLOWING_ERROR,
    SW_INTERNAL_LIMIT_ACTIVE,
    SW_IP_MODE_ACTIVE,
    SW_TARGET_REACHED,
    Cia402StateMachine,
    Event,
    OperationMode,
    State,
    modes_from_bits,
)
from drivers.emcy import EmcyCode
from drivers.errors import DriversError, FirmwareError, ProtocolError
from drivers.firmware_api import Actuals, FirmwareChannel, FirmwareMode
from drivers.frame_log import FLAG_ERROR, FLAG_EXTENDED, FLAG_REMOTE
from drivers.frame_records import FrameRecord
from drivers.measuring import Measurement, MeasuringFunction
from drivers.monitoring import DriveMonitor, FaultRecord, StopRamp
from drivers.nmt import (
    HEARTBEAT_BASE,
    NMT_COB_ID,
    HeartbeatProducer,
    NmtCommand,
    NmtSlave,
    NmtState,
    heartbeat_frame,
)
from drivers.od import (
    SERVO_DRIVE_EDS,
    AbortCode,
    DataType,
    DeviceStateError,
    EdsError,
    ObjectDictionary,
    OdAccessError,
    OdEntry,
    Value,
    ValueRangeError,
)
from drivers.pdo import COB_ID_EXTENDED, can_id_of, check_cob_id
from drivers.pdo_engine import PdoEngine, RxPdo
from drivers.sdo import SDO_RX_BASE, SDO_TX_BASE, SdoServer
from drivers.timebase import BUS_CYCLE_NS, DRIVE_TICK_NS
from drivers.unit_scaling import GAIN_SUBINDEX, DriveTwin, UnitScaling, UnitsError, wrap_int32
from drivers.virtual_bus import FastVirtualBus, RecordPort

#: Flags of a frame that is not a classic data frame with an 11-bit ID (the drive counts it
#: malformed).
_NOT_A_DATA_FRAME: Final = FLAG_EXTENDED | FLAG_REMOTE | FLAG_ERROR
#: The EMCY an RPDO of the wrong length raises (checked at every RPDO).
_EMCY_PDO_LENGTH: Final = EmcyCode.PDO_LENGTH
#: The firmware modes the per-SYNC path commands (module constants: no lookup per cycle).
_FW_OFF: Final = FirmwareMode.OFF
_FW_CSP: Final = FirmwareMode.CSP
_FW_CSV: Final = FirmwareMode.CSV
_FW_CST: Final = FirmwareMode.CST
#: 0x6060 values of the cyclic modes, as integer constants for the per-SYNC checks.
_MODE_IP: Final = 7
_MODE_CSP: Final = 8
_MODE_CSV: Final = 9
_MODE_CST: Final = 10
if (_MODE_IP, _MODE_CSP, _MODE_CSV, _MODE_CST) != (  # pragma: no cover - a guard
        OperationMode.INTERPOLATED_POSITION, OperationMode.CSP, OperationMode.CSV,
        OperationMode.CST):
    raise DriversError("the integer mode constants do not match drivers.cia402.OperationMode")

_NS_PER_MS: Final = 1_000_000
#: Our manufacturer objects (drivers/eds/servo_drive.eds): 0x2000 firmware gains, 0x2001
#: torque-limit time, 0x2100 measuring function, 0x2200 scaling, 0x2300 tension torque.
OWN_OBJECTS: tuple[int, ...] = (0x2000, 0x2001, 0x2100, 0x2200, 0x2300)
#: The modes the firmware runs (:class:`drivers.firmware_api.FirmwareMode`).
CYCLIC_MODES: tuple[OperationMode, ...] = (OperationMode.CSP, OperationMode.CSV,
                                           OperationMode.CST)
#: Objects without which a node is no CiA 402 drive.
_REQUIRED: Final = ((0x6040, 0, "controlword"), (0x6041, 0, "statusword"))
#: Scaling objects written while the power stage is on are refused.
_SCALING_INDICES: Final = (0x608F, 0x6091, 0x6092, 0x2200)


@functools.cache
def _shipped_objects() -> ObjectDictionary:
    return ObjectDictionary.from_eds(SERVO_DRIVE_EDS)


def own_object_mismatches(od: ObjectDictionary) -> list[str]:
    """How ``od``'s objects at :data:`OWN_OBJECTS` differ from ours.

    Parameters
    ----------
    od : ObjectDictionary
        A drive's objects (from its EDS).

    Returns
    -------
    list of str
        One line per difference: an object or sub-object absent or extra, or of another data
        type or access; empty when ``od`` has our manufacturer objects (the drive then uses
        them, see the module docstring).
    """
    ours = _shipped_objects().objects
    found: list[str] = []
    for index in OWN_OBJECTS:
        ref = ours[index]
        obj = od.objects.get(index)
        if obj is None:
            found.append(f"0x{index:04X} ({ref.name}) is absent")
            continue
        for sub in sorted(set(ref.subs) | set(obj.subs)):
            mine, theirs = ref.subs.get(sub), obj.subs.get(sub)
            where = f"0x{index:04X}:{sub:02X}"
            if mine is None:
                found.append(f"{where} ({theirs.name if theirs else ''}) is not ours")
            elif theirs is None:
                found.append(f"{where} ({mine.name}) is absent")
            elif (theirs.data_type, theirs.readable, theirs.writable) != (
                    mine.data_type, mine.readable, mine.writable):
                found.append(f"{where} ({theirs.name}) is {theirs.data_type.name} "
                             f"{theirs.access}, ours {mine.data_type.name} {mine.access}")
    return found


class DriveSetupError(DriversError, ValueError):
    """A :class:`VirtualServoDrive` constructor argument is invalid."""


class OwnObjectsError(DriveSetupError):
    """The EDS lacks our manufacturer objects (or has others at their indices) and the
    caller requires them, or gave no :class:`~drivers.unit_scaling.DriveTwin` to do without
    them; the message lists every difference."""


@dataclass
class DriveCounters:
    """Frame counters of one drive (ignored frames never raise; they are counted here)."""

    frames: int = 0
    syncs: int = 0
    syncs_while_serving: int = 0  # SYNC while serving(): no plant step possible, ignored
    sync_bad_length: int = 0  # SYNC of a length CiA 301 does not allow here: ignored
    rpdos: int = 0
    rpdo_too_short: int = 0  # shorter than the mapping: ignored, EMCY 0x8210
    rpdo_too_long: int = 0  # longer than the mapping: first bytes used
    rpdo_not_operational: int = 0  # RPDO outside NMT operational: ignored
    tpdos: int = 0
    unknown_cob_id: int = 0  # not addressed to this node
    malformed: int = 0  # remote/error/extended frames, malformed NMT
    sdo_requests: int = 0
    nmt_commands: int = 0
    heartbeats_sent: int = 0
    emcy_sent: int = 0
    local_cycles: int = 0  # cycles run on the drive's own clock, no SYNC (real-time serving)


class VirtualServoDrive:
    """A virtual CiA 402 servo drive on a CAN bus (see the module docstring).

    Parameters
    ----------
    bus : can.BusABC
        The drive's own bus handle (a virtual bus: its own queue on the shared channel).
    node_id : int
        CANopen node-ID, 1..127.
    firmware : FirmwareChannel
        The drive firmware; the drive only calls its ABC methods.
    eds_path : Path, optional
        EDS of the drive (default :data:`drivers.od.SERVO_DRIVE_EDS`): ours, or a vendor's
        (see the module docstring).
    twin : DriveTwin, optional
        The machine file's data of the drive: its scaling objects start at these values, and
        what the EDS lacks comes from it. Required when the EDS lacks our manufacturer
        objects; None with our EDS: its defaults.
    require_own_objects : bool
        Refuse an EDS without our manufacturer objects (a CNC will write them).
    cycle_ns : int
        Bus cycle the master steps per SYNC; must equal ``ticks_per_cycle × tick_ns``.
    tick_ns : int
        Drive tick, ns.
    standstill_ms : int
        How long the speed must stay below ``standstill_rpm`` before the ramp counts as
        stopped, ms.
    standstill_rpm : float
        Motor speed below which a quick-stop or fault-reaction ramp counts as stopped.
    stop_hold_ms : int
        Longest wait for standstill after the ramp reached zero, ms.
    boot_time_ns : int
        Simulation time of the boot-up frame.

    Attributes
    ----------
    own_objects : bool
        The EDS has our manufacturer objects (gains, scaling, measuring function).
    units : UnitScaling
        SI <-> drive units.

    Raises
    ------
    DriveSetupError
        If node_id, cycle or tick are inconsistent; if the EDS lacks 0x6040 or 0x6041, or
        our manufacturer objects with ``require_own_objects`` (the message lists what
        differs) or without a ``twin``; if a twin value does not fit its object's type or
        limits, or the firmware refuses the gains at boot.
    drivers.od.EdsError
        If the EDS or its default PDO mapping is invalid.
    """

    def __init__(
        self,
        bus: can.BusABC,
        node_id: int,
        firmware: FirmwareChannel,
        *,
        eds_path: Path | str | None = None,
        twin: DriveTwin | None = None,
        require_own_objects: bool = False,
        cycle_ns: int = BUS_CYCLE_NS,
        tick_ns: int = DRIVE_TICK_NS,
        standstill_rpm: float = 0.2,
        standstill_ms: int = 10,
        stop_hold_ms: int = 50,
        boot_time_ns: int = 0,
    ) -> None:
        if not 1 <= node_id <= 127:
            raise DriveSetupError(f"node_id={node_id} is outside 1..127")
        if tick_ns <= 0 or cycle_ns <= 0 or cycle_ns % tick_ns:
            raise DriveSetupError(f"cycle_ns={cycle_ns} is not a whole number of tick_ns={tick_ns}")
        if firmware.ticks_per_cycle * tick_ns != cycle_ns:
            raise DriveSetupError(
                f"firmware.ticks_per_cycle={firmware.ticks_per_cycle} × tick_ns={tick_ns} "
                f"!= cycle_ns={cycle_ns}"
            )
        if not (math.isfinite(standstill_rpm) and standstill_rpm > 0.0):
            raise DriveSetupError(f"standstill_rpm={standstill_rpm!r} must be > 0")
        self.bus = bus
        self.node_id = node_id
        self.firmware = firmware
        self.cycle_ns = cycle_ns
        self.tick_ns = tick_ns
        self._cycle_s = cycle_ns * 1e-9
        self._tick_s = tick_ns * 1e-9
        self._standstill_rpm = standstill_rpm
        self._stop_hold_cycles = max(1, stop_hold_ms * _NS_PER_MS // cycle_ns)
        self._standstill_cycles = max(1, standstill_ms * _NS_PER_MS // cycle_ns)
        self.od = ObjectDictionary.from_eds(eds_path, node_id)
        eds_name = Path(eds_path or SERVO_DRIVE_EDS).name
        for index, sub, what in _REQUIRED:
            if (index, sub) not in self.od:
                raise DriveSetupError(f"{eds_name}: no 0x{index:04X} {what}: not a CiA 402 drive")
        mismatches = own_object_mismatches(self.od)
        #: The EDS has our manufacturer objects (0x2000, 0x2001, 0x2100, 0x2200, 0x2300).
        self.own_objects = not mismatches
        if mismatches and (require_own_objects or twin is None):
            need = ("our manufacturer objects are required" if require_own_objects else
                    "a drive without our manufacturer objects needs a DriveTwin (twin=...)")
            raise OwnObjectsError(f"{eds_name}: {need}; " + "; ".join(mismatches))
        self.twin = twin
        self._position_feedforward = twin.position_feedforward if twin is not None else 0.0
        if twin is not None:
            self._take_twin(twin)
        self._fill_interpolation_period()
        self.sdo = SdoServer(self.od)
        self.nmt = NmtSlave(node_id)
        self.state_machine = Cia402StateMachine()
        self.counters = DriveCounters()
        self.transitions: list[tuple[int, int]] = []  # (time_ns, CiA 402 transition number)
        self._now_ns = boot_time_ns
        self._serving = False
        self._cycle_pending = False
        self._producer = HeartbeatProducer()
        try:
            #: SI <-> drive units, cached from the objects.
            self.units = UnitScaling(self.od, linear_axis=firmware.linear_axis, twin=twin,
                                     own_objects=self.own_objects)
        except (ValueRangeError, UnitsError) as err:
            raise DriveSetupError(f"{eds_name}: the scaling objects give no unit: {err}") from err
        #: The PDOs.
        self.pdos = PdoEngine(
            self.od, send=self._send, nmt_state=lambda: self.nmt.state,
            changed=self._rebuild_dispatch,
        )  # fmt: skip
        #: Supervision, errors, EMCY and the fault log.
        self.monitor = DriveMonitor(
            self.od, self.nmt, self.units, cycle_ns=cycle_ns, send_frame=self._send_emcy,
            own_objects=self.own_objects,
        )
        self._ramp: StopRamp | None = None
        self._reset_node_pending = False  # NMT reset node waits for a stop ramp's end
        self._halt_ramp: StopRamp | None = None  # controlword bit 8: the halt ramp
        self._halted = False  # halted at standstill: statusword bit 10
        self._prev_position_target: int | None = None
        self._mf = MeasuringFunction(tick_ns, firmware.ticks_per_cycle)
        self._dispatch: dict[int, Callable[[bytes | bytearray], bool]] = {}
        self._sync_id = -1  # the SYNC's CAN-ID, handled before the table (-1: by the table)
        self._rpdo_of: dict[int, RxPdo] = {}  # the RPDOs' CAN-IDs, handled before the table
        self._tx = can.Message(arbitration_id=0, is_extended_id=False, data=b"")
        # On the in-process bus the frames go as records (drivers.frame_records).
        self._fast_bus = bus if isinstance(bus, FastVirtualBus) else None
        self._port: RecordPort | None = (bus.record_port if isinstance(bus, FastVirtualBus)
                                         else None)
        self._cache_entries()
        self._install_hooks()
        self._apply_configuration()
        self._boot()

    # ------------------------------------------------------------------ set-up

    def _take_twin(self, twin: DriveTwin) -> None:
        """The scaling objects the EDS has start at the twin's values (see the module
        docstring): value and default, so that NMT reset node restores them."""
        od, units = self.od, twin.units
        values: list[tuple[int, int, Value, str]] = []
        if (0x608F, 1) in od:
            revolutions = 1
            if (0x608F, 2) in od:
                revolutions = int(od.get(0x608F, 2)) or 1
                values.append((0x608F, 2, revolutions, "motor revolutions"))
            values.append((0x608F, 1, units.counts_per_rev * revolutions,
                           f"encoder_counts = {units.counts_per_rev} × 0x608F:02"))
        values.append((0x6076, 0, round(units.rated_torque_Nm * 1e3),
                       f"rated_torque_Nm = {units.rated_torque_Nm:g}"))
        if self.own_objects:
            gains = twin.firmware_gains
            values += [
                (0x2200, 1, round(units.scale_resolution_m * 1e9),
                 f"scale_resolution_m = {units.scale_resolution_m:g}"),
                (0x2200, 2, round(units.feed_m_per_rev * 1e9),
                 f"feed = {units.feed_m_per_rev:g} m/rev"),
                (0x6072, 0, round(gains.torque_limit_Nm / units.rated_torque_Nm * 1000.0),
                 (f"torque_limit_Nm = {gains.torque_limit_Nm:g} N m (0x6072 in ‰ of the "
                  f"rated torque {units.rated_torque_Nm:g} N m)")),
            ]
            values += [(0x2000, sub, float(getattr(gains, name)), f"gain {name}")
                       for name, sub in GAIN_SUBINDEX.items()]
        for index, sub, value, what in values:
            if (index, sub) not in od:
                continue
            entry = od.entry(index, sub)
            try:
                value = entry.check(value)
            except OdAccessError as err:
                raise DriveSetupError(
                    f"{entry.where()}: the machine file's {what} gives {value!r}, which the "
                    f"EDS refuses: {err.message}"
                ) from err
            entry.value = entry.default = value
            entry.unset = False

    def _fill_interpolation_period(self) -> None:
        """A 0x60C2 the EDS leaves unset starts at the bus cycle (value · 10^index s)."""
        od = self.od
        if (0x60C2, 1) not in od or (0x60C2, 2) not in od:
            return
        value_entry, index_entry = od.entry(0x60C2, 1), od.entry(0x60C2, 2)
        if not (value_entry.unset or index_entry.unset):
            return
        indices = (int(index_entry.value),) if not index_entry.unset else (-3, -4, -5, -6)
        for index in indices:
            unit_ns = 10 ** (index + 9)
            if unit_ns >= 1 and self.cycle_ns % unit_ns == 0 and self.cycle_ns // unit_ns <= 255:
                for entry, number in ((value_entry, self.cycle_ns // unit_ns),
                                      (index_entry, index)):
                    with contextlib.suppress(OdAccessError):
                        entry.value = entry.default = entry.check(number)
                return

    def _cache_entries(self) -> None:
        od, e = self.od, self.od.entry_or_internal
        self._e_controlword = od.entry(0x6040)
        self._e_statusword = od.entry(0x6041)
        self._e_mode = e(0x6060, 0, DataType.INTEGER8, 0)
        self._e_mode_display = e(0x6061, 0, DataType.INTEGER8, 0)
        self._e_position = e(0x6064, 0, DataType.INTEGER32, 0)
        self._e_velocity = e(0x606C, 0, DataType.INTEGER32, 0)
        self._e_torque = e(0x6077, 0, DataType.INTEGER16, 0)
        self._e_scale = e(0x60E4, 1, DataType.INTEGER32, 0)
        self._e_fe_actual = e(0x60F4, 0, DataType.INTEGER32, 0)
        self._e_target_position = e(0x607A, 0, DataType.INTEGER32, 0)
        self._e_target_velocity = e(0x60FF, 0, DataType.INTEGER32, 0)
        self._e_target_torque = e(0x6071, 0, DataType.INTEGER16, 0)
        self._e_ip_record = e(0x60C1, 1, DataType.INTEGER32, 0)
        self._has_ip = (0x60C1, 1) in od
        self._e_velocity_offset = e(0x60B1, 0, DataType.INTEGER32, 0)
        self._e_torque_offset = e(0x60B2, 0, DataType.INTEGER16, 0)
        self._e_max_torque = e(0x6072, 0, DataType.UNSIGNED16, 0)
        self._e_pos_min = e(0x607D, 1, DataType.INTEGER32, 0)
        self._e_pos_max = e(0x607D, 2, DataType.INTEGER32, 0)
        self._e_max_speed = e(0x6080, 0, DataType.UNSIGNED32, 0)
        self._e_qs_decel = e(0x6085, 0, DataType.UNSIGNED32, 0)
        self._has_max_torque = (0x6072, 0) in od
        self._has_qs_decel = (0x6085, 0) in od
        self._supported_modes = (modes_from_bits(int(od.get(0x6502))) if (0x6502, 0) in od
                                 else CYCLIC_MODES)

    def _install_hooks(self) -> None:
        self.pdos.install_hooks()
        add = self.od.add_hooks
        add(0x1005, validate=self._validate_sync_cob, changed=lambda e, v: self._rebuild_dispatch())
        add(0x1006, validate=self._validate_cycle_period)
        add(0x1014, validate=self._validate_emcy_cob)
        add(0x1016, changed=lambda e, v: self._configure_consumer())
        add(0x1017, changed=lambda e, v: self._producer.configure(int(v), self._now_ns))
        add(0x6040, changed=lambda e, v: self._process_controlword(int(v)))
        add(0x6007, validate=self._validate_abort_option)
        add(0x605A, validate=self._validate_quick_stop_option,
            changed=lambda e, v: setattr(self.state_machine, "quick_stop_option_code", int(v)))
        add(0x6060, validate=self._validate_mode, changed=self._mode_changed)
        add(0x607D, validate=self._validate_position_limits)
        add(0x60C0, validate=self._validate_ip_submode)
        scaling = [0x6072, 0x6076, 0x608F, 0x6091, 0x6092]
        if self.own_objects:
            scaling += [0x2000, 0x2200]
            add(0x2100, validate=self._validate_measuring)
        for index in scaling:
            add(index, validate=self._validate_gains, changed=self.units.refresh)
        add(0x6080, changed=self.units.refresh)

    def _apply_configuration(self) -> None:
        """Derive all run-time state from the object dictionary (after boot or reset)."""
        od = self.od
        self.units.refresh()
        if (0x605A, 0) in od:
            self.state_machine.quick_stop_option_code = int(od.get(0x605A))
        self._e_mode_display.value = self._e_mode.value
        try:
            self.firmware.set_gains(self.units.gains())
        except FirmwareError as err:
            if self.twin is not None:
                raise DriveSetupError(f"the firmware refuses the drive's gains: {err}") from err
            raise EdsError(f"EDS default gains are refused by the firmware: {err}") from err
        self.pdos.build_all()
        self._producer.configure(int(od.get(0x1017)) if (0x1017, 0) in od else 0, self._now_ns)
        self._configure_consumer()
        self._rebuild_dispatch()

    def _boot(self) -> None:
        self.transitions.extend((self._now_ns, n) for n in self.state_machine.power_on())
        self._statusword_update()
        self._send_frame(self.nmt.boot())

    # ------------------------------------------------------------------ public API

    @property
    def state(self) -> State:
        """CiA 402 state."""
        return self.state_machine.state

    @property
    def nmt_state(self) -> NmtState:
        """NMT state."""
        return self.nmt.state

    @property
    def statusword(self) -> int:
        """Last statusword (0x6041)."""
        return int(self._e_statusword.value)

    @property
    def fault_log(self) -> list[FaultRecord]:
        """Every error detected, in order, with a message naming the offending value."""
        return self.monitor.fault_log

    def poll(self, time_ns: int, wait_s: float = 0.0) -> bool:
        """Process the frames received since the last call, up to and including one SYNC.

        Parameters
        ----------
        time_ns : int
            Simulation time of this bus cycle (the SYNC), ns; frames the drive sends carry it.
        wait_s : float
            How long to block for the first frame (0: the lockstep poll; > 0 when the drive
            serves a controller in another thread or process that paces the run by its SYNC).

        Returns
        -------
        bool
            True when a SYNC was processed: the master steps the plant one bus cycle and then
            calls :meth:`after_cycle`.

        Raises
        ------
        drivers.errors.ProtocolError
            If called while :meth:`serving` runs, or before :meth:`after_cycle` of the last
            SYNC.
        """
        if self._serving:
            raise ProtocolError(f"node {self.node_id}: poll() while serving() runs")
        if self._cycle_pending:
            raise ProtocolError(
                f"node {self.node_id}: poll({time_ns}) before after_cycle() of the last SYNC"
            )
        self._now_ns = time_ns
        self._produce_heartbeat(time_ns)
        timeout = wait_s
        port = self._port
        if port is not None and self._fast_bus is self.bus:
            while True:
                record = port.recv(timeout)
                timeout = 0.0
                if record is None:
                    return False
                if self._handle_record(record):
                    return True
        recv = self.bus.recv
        while True:
            msg = recv(timeout)
            timeout = 0.0
            if msg is None:
                return False
            if self._handle(msg):
                return True

    def after_cycle(self, time_ns: int) -> None:
        """Fault checks and trace capture after the master stepped the plant.

        Parameters
        ----------
        time_ns : int
            Simulation time at the end of the stepped cycle, ns.

        Notes
        -----
        Does nothing when the last :meth:`poll` saw no SYNC. Checks, in Operation enabled:
        following error (CSP: |0x607A − 0x6064| > 0x6065 for longer than 0x6066 ms), torque
        limit (clipped for longer than 0x2001.1 ms); in every state: heartbeat consumer
        timeouts (0x1016).
        """
        if not self._cycle_pending:
            return
        self._cycle_pending = False
        self._now_ns = time_ns
        actual = self.firmware.actual
        self._capture_trace()
        mode = int(self._e_mode.value)
        faults = self.monitor.supervise(
            actual, time_ns,
            operation_enabled=self.state_machine.state is State.OPERATION_ENABLED,
            csp=mode == _MODE_CSP or mode == _MODE_IP,
            position_target=self._prev_position_target if mode == _MODE_IP else None,
        )  # fmt: skip
        for fault in faults:
            self._fault(fault.code, fault.message, fault.manufacturer)

    def _produce_heartbeat(self, time_ns: int) -> None:
        """Send the heartbeat (0x1017) when it is due at ``time_ns``."""
        scheduled = self._producer.due(time_ns)
        if scheduled is not None and self.nmt.state is not NmtState.INITIALISING:
            self._send_frame(heartbeat_frame(self.node_id, self.nmt.state))
            self.counters.heartbeats_sent += 1

    def local_cycle(self, time_ns: int) -> None:
        """Run one bus cycle on the drive's own clock, without a SYNC.

        A real drive's interpolation cycle goes on when the controller falls silent. In
        real-time serving the machine calls this when no SYNC came by the cycle's deadline:
        no TPDOs are sent and no new targets taken; the firmware holds the last setpoint
        (CiA 402), a running quick-stop or fault-reaction ramp goes on, and the following
        :meth:`after_cycle` checks the heartbeat consumer, so a lost controller becomes a
        fault reaction (EMCY 0x8130) within the consumer time.

        Parameters
        ----------
        time_ns : int
            Time of this cycle on the drive's clock, ns.

        Raises
        ------
        drivers.errors.ProtocolError
            If called while :meth:`serving` runs, or before :meth:`after_cycle`.
        """
        if self._serving or self._cycle_pending:
            raise ProtocolError(
                f"node {self.node_id}: local_cycle({time_ns}) while serving or before "
                "after_cycle()"
            )
        self._now_ns = time_ns
        self._produce_heartbeat(time_ns)
        actual = self.firmware.actual
        self._latch_actuals(actual)
        self._command_firmware(actual)
        self.counters.local_cycles += 1
        self._cycle_pending = True

    @contextlib.contextmanager
    def serving(self, poll_interval_s: float = 0.005) -> Iterator[VirtualServoDrive]:
        """Answer frames from a background thread (for a blocking SDO client at bring-up).

        SYNC frames are counted and ignored meanwhile: no plant step can happen. The thread
        stops and is joined on exit; an error it raised is re-raised there.

        Raises
        ------
        drivers.errors.ProtocolError
            If already serving, or the thread failed (chained to its error).
        """
        if self._serving:
            raise ProtocolError(f"node {self.node_id}: serving() is already running")
        stop = threading.Event()
        errors: list[Exception] = []

        def run() -> None:
            try:
                while not stop.is_set():
                    msg = self.bus.recv(poll_interval_s)
                    if msg is not None:
                        self._handle(msg)
            except Exception as err:  # noqa: BLE001 - handed to the caller's thread below
                errors.append(err)

        self._serving = True
        thread = threading.Thread(target=run, name=f"drive-{self.node_id}-serving", daemon=True)
        thread.start()
        try:
            yield self
        finally:
            stop.set()
            thread.join(timeout=5.0)
            self._serving = False
            if thread.is_alive():
                raise ProtocolError(f"node {self.node_id}: serving thread did not stop")
            if errors:
                raise ProtocolError(
                    f"node {self.node_id}: serving thread failed: {errors[0]!r}"
                ) from errors[0]

    def measurement(self) -> Measurement:
        """Data of the last (or running) measuring function, trimmed to the captured ticks.

        Raises
        ------
        drivers.errors.ProtocolError
            If the measuring function never ran, or the drive has none (a vendor EDS).
        """
        if not self.own_objects:
            raise ProtocolError(
                f"node {self.node_id}: no measuring function: the drive's EDS lacks our "
                "manufacturer objects (0x2100); a commissioning FRF needs our drive's EDS"
            )
        m = self._mf.measurement()
        if m is None:
            raise ProtocolError(f"node {self.node_id}: the measuring function (0x2100) never ran")
        return m

    # ------------------------------------------------------------------ frames

    def _send_frame(self, msg: can.Message) -> None:
        msg.timestamp = self._now_ns * 1e-9
        self.bus.send(msg)

    def _send_emcy(self, msg: can.Message) -> None:
        self._send_frame(msg)
        self.counters.emcy_sent += 1

    def _send(self, can_id: int, data: bytes) -> None:
        port = self._port
        if port is not None and self._fast_bus is self.bus:
            port.send(can_id, bytes(data), self._now_ns * 1e-9)
            return
        # One reusable frame: every python-can backend copies or serialises the frame inside
        # send(), so refilling it saves building a Message (validation included) per TPDO.
        msg = self._tx
        msg.arbitration_id = can_id
        msg.data = bytearray(data)  # as can.Message declares it (compiled code checks it)
        msg.dlc = len(data)
        msg.timestamp = self._now_ns * 1e-9
        self.bus.send(msg)

    def _handle(self, msg: can.Message) -> bool:
        """Dispatch one frame; True when it was a SYNC that asks for a plant step."""
        self.counters.frames += 1
        if msg.is_error_frame or msg.is_remote_frame or msg.is_extended_id:
            self.counters.malformed += 1
            return False
        return self._dispatch_data(msg.arbitration_id, msg.data)

    def _handle_record(self, record: FrameRecord) -> bool:
        """:meth:`_handle` of a frame that came as a record."""
        can_id, data, _, flags = record
        self.counters.frames += 1
        if flags & _NOT_A_DATA_FRAME:
            self.counters.malformed += 1
            return False
        return self._dispatch_data(can_id, data)

    def _dispatch_data(self, can_id: int, data: bytes | bytearray) -> bool:
        # The frames of every cycle first, called directly; the others by the table.
        if can_id == self._sync_id:
            return self._on_sync(data)
        pdo = self._rpdo_of.get(can_id)
        if pdo is not None:
            return self._on_rpdo(pdo, data)
        handler = self._dispatch.get(can_id)
        if handler is None:
            self.counters.unknown_cob_id += 1
            return False
        return handler(data)

    def _rebuild_dispatch(self) -> None:
        sync_id = can_id_of(int(self.od.get(0x1005)) if (0x1005, 0) in self.od else 0x80)
        table: dict[int, Callable[[bytes | bytearray], bool]] = {
            NMT_COB_ID: self._on_nmt,
            SDO_RX_BASE + self.node_id: self._on_sdo,
            sync_id: self._on_sync,
        }
        rpdo_of: dict[int, RxPdo] = {}
        for pdo in self.pdos.rpdos:
            if pdo.valid:
                table[pdo.can_id] = functools.partial(self._on_rpdo, pdo)
                rpdo_of[pdo.can_id] = pdo
        heartbeats = {HEARTBEAT_BASE + node for node in self.monitor.consumer.monitored}
        for cob_id in heartbeats:
            table[cob_id] = functools.partial(self._on_heartbeat, cob_id - HEARTBEAT_BASE)
            rpdo_of.pop(cob_id, None)
        self._dispatch = table
        # The frames of every cycle skip the table, each with the handler the table has for
        # it (a later entry of the table wins: heartbeats over RPDOs over the SYNC).
        self._rpdo_of = rpdo_of
        self._sync_id = -1 if sync_id in rpdo_of or sync_id in heartbeats else sync_id

    def _on_nmt(self, data: bytes | bytearray) -> bool:
        self.counters.nmt_commands += 1
        before = self.nmt.state
        try:
            command = self.nmt.on_command(data)
        except ProtocolError:
            self.counters.malformed += 1
            return False
        if command is None:
            return False
        powered = self.state_machine.power_enabled
        if command in (NmtCommand.RESET_NODE, NmtCommand.RESET_COMMUNICATION):
            if powered:
                self._abort_connection(command)
            if command is NmtCommand.RESET_COMMUNICATION:
                self._reset(application=False)
            elif self.state_machine.state is State.FAULT_REACTION_ACTIVE:
                self._reset_node_pending = True  # after the fault reaction's ramp
            elif self.state_machine.state is State.QUICK_STOP_ACTIVE and self._ramp is not None:
                self._reset_node_pending = True  # after the quick stop's ramp
            else:
                self._reset(application=True)
        elif command is NmtCommand.START:
            self._start_operational(before)
        elif (
            before is NmtState.OPERATIONAL
            and self.nmt.state is not NmtState.OPERATIONAL
            and self.state_machine.state in (State.OPERATION_ENABLED, State.QUICK_STOP_ACTIVE)
        ):
            self._abort_connection(command)
        return False

    def _abort_connection(self, command: NmtCommand) -> None:
        """The abort connection reaction (0x6007) to an NMT command while powered.

        CiA 402 0x6007: 0 no action, 1 fault signal (here: EMCY 0x8100 and the fault
        reaction, the 0x6085 ramp to standstill), 2 disable voltage command (transition 9
        or 12: the power stage goes off, the axis coasts), 3 quick stop command (transition
        11, the 0x605A reaction). A drive without 0x6007 reacts as with 1 (the CiA 402
        default).

        Parameters
        ----------
        command : drivers.nmt.NmtCommand
            The NMT command that ended (or reset) the connection.
        """
        option = int(self.od.get(0x6007)) if (0x6007, 0) in self.od else 1
        message = f"NMT {command.name} while the power stage was enabled (0x6007 = {option})"
        if option == 1 or option < 0:  # manufacturer-specific codes: a fault, to be safe
            self._fault(EmcyCode.COMMUNICATION, message)
        elif option in (2, 3):
            self.monitor.record(self._now_ns, EmcyCode.COMMUNICATION, message)
            controlword = CW_DISABLE_VOLTAGE if option == 2 else CW_QUICK_STOP
            self._e_controlword.value = controlword  # as if the controller had sent it
            self._process_controlword(controlword)
            if self.state_machine.state is State.SWITCH_ON_DISABLED:
                self._ramp = None
                self.firmware.set_command(FirmwareMode.OFF)

    def _start_operational(self, before: NmtState) -> None:
        """NMT start: refused (EMCY) when 0x60C2 does not match the bus cycle; else the
        change-driven TPDOs send at the next SYNC."""
        if self._interpolation_period_ok():
            if before is not NmtState.OPERATIONAL:
                self.pdos.restart_events()
        else:
            self.nmt.state = before
            value, index = int(self.od.get(0x60C2, 1)), int(self.od.get(0x60C2, 2))
            self.monitor.record(
                self._now_ns,
                EmcyCode.PARAMETER_ERROR,
                f"NMT start refused: 0x60C2 interpolation period {value}e{index} s does not "
                f"match the bus cycle {self.cycle_ns} ns",
            )
            self.monitor.emcy(EmcyCode.PARAMETER_ERROR, struct.pack("<HB", 0x60C2, 1))

    def _interpolation_period_ok(self) -> bool:
        if (0x60C2, 1) not in self.od or (0x60C2, 2) not in self.od:
            return True  # no interpolation period object: the drive follows the SYNC
        value, index = int(self.od.get(0x60C2, 1)), int(self.od.get(0x60C2, 2))
        # period = value · 10^index s (CiA 402 0x60C2); compare in integer ns.
        exponent = index + 9
        period_ns = value * 10**exponent if exponent >= 0 else None
        return period_ns == self.cycle_ns

    def _on_sdo(self, data: bytes | bytearray) -> bool:
        self.counters.sdo_requests += 1
        response = self.sdo.handle(data)
        if response is not None:
            self._send(SDO_TX_BASE + self.node_id, response)
        return False

    def _on_heartbeat(self, node: int, data: bytes | bytearray) -> bool:
        if len(data) != 1:  # CiA 301 heartbeat: exactly the NMT state byte
            self.counters.malformed += 1
            return False
        self.monitor.consumer.on_heartbeat(node, self._now_ns)
        return False

    def _on_rpdo(self, pdo: RxPdo, data: bytes | bytearray) -> bool:
        if self.nmt.state is not NmtState.OPERATIONAL:
            self.counters.rpdo_not_operational += 1
            return False
        monitor = self.monitor
        size = pdo.size
        n = len(data)
        if n < size:
            self.counters.rpdo_too_short += 1
            if not monitor.has_error(_EMCY_PDO_LENGTH):
                monitor.set_error(_EMCY_PDO_LENGTH, struct.pack("<BB", pdo.number, n))
            return False
        if n > size:
            self.counters.rpdo_too_long += 1
        self.counters.rpdos += 1
        if monitor.has_error(_EMCY_PDO_LENGTH):
            monitor.clear_error(_EMCY_PDO_LENGTH)
        if self.pdos.receive(pdo, data) and self._e_controlword in pdo.entries:
            self._process_controlword(int(self._e_controlword.value))
        return False

    def _on_sync(self, data: bytes | bytearray) -> bool:
        """One SYNC: TPDOs, targets, firmware command; True asks the master for a step.

        CiA 301 §7.2.5: a SYNC has no data, or one byte (the SYNC counter) when the
        synchronous counter overflow value 0x1019 is > 1. Any other length (2..8 bytes, or
        1 byte on a drive without 0x1019 or with 0x1019 <= 1) is not a SYNC of this network:
        it is counted in ``counters.sync_bad_length`` and ignored (no plant step).
        """
        n = len(data)
        if n and not (n == 1 and self._sync_counter_enabled()):
            self.counters.sync_bad_length += 1
            return False
        self.counters.syncs += 1
        if self._serving:
            self.counters.syncs_while_serving += 1
            return False
        actual = self.firmware.actual
        operational = self.nmt.state is NmtState.OPERATIONAL
        # (a) TPDOs with the values latched at SYNC.
        self._latch_actuals(actual)
        if operational:
            self.counters.tpdos += self.pdos.send_tpdos()
        # (b) targets received before this SYNC.
        if operational:
            self.pdos.apply_pending()
        self._process_controlword(int(self._e_controlword.value))
        # (c) hand them to the firmware.
        self._command_firmware(actual)
        self._excite()
        self._cycle_pending = True
        return True

    # ------------------------------------------------------------------ actual values

    def _sync_counter_enabled(self) -> bool:
        """The SYNC carries a counter byte: 0x1019 exists and is > 1 (CiA 301)."""
        return (0x1019, 0) in self.od and int(self.od.get(0x1019)) > 1

    def _latch_actuals(self, actual: Actuals) -> None:
        """The actual values into their objects (0x6064, 0x606C, 0x6077, 0x60E4.1, 0x60F4)
        and the statusword, for the TPDOs of this SYNC."""
        units = self.units
        self._e_position.value = wrap_int32(units.position_pu(actual))
        self._e_velocity.value = wrap_int32(units.velocity_pu_s(actual))
        self._e_torque.value = units.torque_per_mille(actual.torque_Nm)
        self._e_scale.value = wrap_int32(units.scale_inc(actual))
        self._e_fe_actual.value = wrap_int32(self.monitor.following_error_inc)
        self._statusword_update(actual)

    def _statusword_update(self, actual: Actuals | None = None) -> None:
        if actual is None:
            actual = self.firmware.actual
        state = self.state_machine.state
        extra = 0
        if state is State.OPERATION_ENABLED and self._halted:
            extra |= SW_TARGET_REACHED  # halted at standstill (bit 8 of the controlword)
        elif state is State.OPERATION_ENABLED:
            if int(self._e_mode.value) != _MODE_IP:
                extra |= SW_DRIVE_FOLLOWS_COMMAND
            elif int(self._e_controlword.value) & CW_ENABLE_IP_BIT:
                extra |= SW_IP_MODE_ACTIVE
            exceeded = self.monitor.following_error_exceeded
            if exceeded and int(self._e_mode.value) == _MODE_CSP:
                extra |= SW_FOLLOWING_ERROR
        if actual.torque_limited and self.state_machine.power_enabled:
            extra |= SW_INTERNAL_LIMIT_ACTIVE
        self._e_statusword.value = self.state_machine.statusword(extra)

    # ------------------------------------------------------------------ state machine

    def _process_controlword(self, controlword: int) -> None:
        before = self.state_machine.state
        taken = self.state_machine.on_controlword(controlword)
        if not taken:
            return
        self.transitions.extend((self._now_ns, n) for n in taken)
        after = self.state_machine.state
        if 15 in taken:  # fault reset
            self._fault_reset()
        if after is State.QUICK_STOP_ACTIVE and before is State.OPERATION_ENABLED:
            self._start_ramp()
        if after is State.OPERATION_ENABLED and before is not State.OPERATION_ENABLED:
            self._ramp = None  # transition 16 leaves a quick stop's ramp behind
            self._prev_position_target = None
            self.monitor.restart_timers()
        self._statusword_update()

    def _event(self, event: Event) -> None:
        taken = self.state_machine.on_event(event)
        self.transitions.extend((self._now_ns, n) for n in taken)
        self._statusword_update()

    def _start_ramp(self) -> None:
        if self._ramp is not None:
            return  # a fault during a quick stop continues the running ramp
        self._ramp = self._new_ramp(
            self.firmware.actual, int(self._e_qs_decel.value) if self._has_qs_decel else None)

    def _new_ramp(self, actual: Actuals, deceleration: int | None) -> StopRamp:
        """A ramp from the axis's speed now to standstill at ``deceleration`` (an object's
        value in position units/s²; None: the machine file's quick-stop deceleration)."""
        units = self.units
        return StopRamp(
            velocity=units.speed(actual),
            deceleration=units.quick_stop_decel(deceleration),
            cycle_s=self._cycle_s,
            hold_cycles=self._stop_hold_cycles,
            standstill_cycles=self._standstill_cycles,
        )

    def _command_firmware(self, actual: Actuals) -> None:
        sm = self.state_machine
        fw = self.firmware
        if sm.state is State.OPERATION_ENABLED:
            if int(self._e_controlword.value) & CW_HALT_BIT:
                self._halt_step(actual)
                return
            self._halt_ramp, self._halted = None, False
            if self._command_targets(actual):
                return
        self._halt_ramp, self._halted = None, False
        state = sm.state  # a target fault may have moved it to Fault reaction active
        if state in (State.QUICK_STOP_ACTIVE, State.FAULT_REACTION_ACTIVE):
            # Quick stop option 0 disables the drive function at once (CiA 402 0x605A); the
            # fault reaction always ramps with 0x6085.
            immediate = self._ramp is None or (
                state is State.QUICK_STOP_ACTIVE and sm.quick_stop_option_code == 0
            )
            if not immediate and not self._ramp_step(actual):
                return  # ramp running: _ramp_step commanded CSV
            self._ramp = None
            self._event(
                Event.FAULT_REACTION_DONE
                if state is State.FAULT_REACTION_ACTIVE
                else Event.QUICK_STOP_DONE
            )
            if self._reset_node_pending:  # NMT reset node waited for the standstill
                fw.set_command(_FW_OFF)
                self._reset(application=True)
                return
            if sm.state is State.QUICK_STOP_ACTIVE:  # option codes 5..8: hold at zero speed
                fw.set_command(_FW_CSV, velocity_target=0.0)
                return
        self._ramp = None
        fw.set_command(_FW_OFF)

    def _halt_step(self, actual: Actuals) -> None:
        """Controlword bit 8 (halt) in Operation enabled: ramp to standstill and hold there.

        The ramp is that of the halt option code 0x605D: 1 the slow-down ramp 0x6084
        (profile deceleration, position units/s²), 2 the quick-stop ramp 0x6085. A drive
        without 0x605D or 0x6084 ramps with 0x6085. The targets are ignored meanwhile and
        followed again once the bit clears; the statusword sets bit 10 (target reached) once
        the axis stands still.
        """
        if self._halted:
            self.firmware.set_command(_FW_CSV, velocity_target=0.0)
            return
        if self._halt_ramp is None:
            od = self.od
            option = int(od.get(0x605D)) if (0x605D, 0) in od else 2
            index = 0x6084 if option == 1 and (0x6084, 0) in od else 0x6085
            self._halt_ramp = self._new_ramp(
                actual, int(od.get(index)) if (index, 0) in od else None)
        self._prev_position_target = None  # CSP goes on from the actual position
        ramp = self._halt_ramp
        if ramp.advance(self.units.at_standstill(actual, self._standstill_rpm)):
            self._halted = True
            self._statusword_update(actual)
        self.firmware.set_command(_FW_CSV, velocity_target=ramp.velocity)

    def _ramp_step(self, actual: Actuals) -> bool:
        """Command the next ramp velocity; True when the ramp has ended at standstill."""
        ramp = self._ramp
        assert ramp is not None
        if ramp.advance(self.units.at_standstill(actual, self._standstill_rpm)):
            return True
        self.firmware.set_command(_FW_CSV, velocity_target=ramp.velocity)
        return False

    def _command_targets(self, actual: Actuals) -> bool:
        """Range-check the targets and command them; False if a check faulted the drive."""
        mode = int(self._e_mode.value)
        self._e_mode_display.value = mode
        units = self.units
        max_speed = units.max_speed_pu_s
        unit = units.position_unit
        velocity_offset = int(self._e_velocity_offset.value)
        torque_offset = int(self._e_torque_offset.value)
        if mode == _MODE_CSP or (mode == _MODE_IP and self._has_ip):
            ip = mode == _MODE_IP
            previous = self._prev_position_target
            if ip and not int(self._e_controlword.value) & CW_ENABLE_IP_BIT:
                # ip mode inactive: hold where the axis is (or where the records left it)
                target = units.position_pu(actual) if previous is None else previous
            else:
                target = int((self._e_ip_record if ip else self._e_target_position).value)
            index = 0x60C1 if ip else 0x607A
            what = "interpolation data record" if ip else "target position"
            low, high = int(self._e_pos_min.value), int(self._e_pos_max.value)
            if low < high and not low <= target <= high:
                return self._target_fault(
                    index, f"{what} {target} {unit} outside 0x607D limits {low}..{high}")
            feedforward = 0.0
            if previous is None:
                previous = units.position_pu(actual)
            else:
                feedforward = self._position_feedforward * (target - previous) / self._cycle_s
            speed = abs(target - previous) / self._cycle_s
            if speed > max_speed:
                return self._target_fault(
                    index,
                    f"{what} step {target - previous} {unit} in one cycle is "
                    f"{speed:.0f} {unit}/s, above {self._max_speed_text()}",
                )
            self._prev_position_target = target
            # The firmware's reference at tick k is the interpolated target of tick k+1;
            # with feed-forward that would run the axis one tick ahead of the demand.
            # (set_command's arguments by position: mode, position, velocity, torque,
            # velocity offset, torque offset; one call per cycle, no keyword parsing.)
            self.firmware.set_command(
                _FW_CSP, units.m_of_pu(target - feedforward * self._tick_s), 0.0, 0.0,
                units.m_of_pu(velocity_offset + feedforward),
                units.torque_of_per_mille(torque_offset))
        elif mode == _MODE_CSV:
            target = int(self._e_target_velocity.value)
            if abs(target + velocity_offset) > max_speed:
                return self._target_fault(
                    0x60FF,
                    f"target velocity {target} + offset {velocity_offset} {unit}/s above "
                    f"{self._max_speed_text()}",
                )
            self._prev_position_target = None
            self.firmware.set_command(_FW_CSV, 0.0, units.m_of_pu(target), 0.0,
                                      units.m_of_pu(velocity_offset),
                                      units.torque_of_per_mille(torque_offset))
        elif mode == _MODE_CST:
            target = int(self._e_target_torque.value)
            limit = int(self._e_max_torque.value)
            if self._has_max_torque and abs(target + torque_offset) > limit:
                return self._target_fault(
                    0x6071,
                    f"target torque {target} + offset {torque_offset} ‰ above 0x6072 = {limit} ‰",
                )
            self._prev_position_target = None
            self.firmware.set_command(_FW_CST, 0.0, 0.0,
                                      units.torque_of_per_mille(target), 0.0,
                                      units.torque_of_per_mille(torque_offset))
        else:
            # An SDO write of 0x6060 is range-checked; an RPDO that maps 0x6060 is not.
            if mode in [int(m) for m in self._supported_modes]:
                why = (f"{OperationMode(mode).name} is in 0x6502 of the EDS, but the virtual "
                       "drive's firmware runs CSP, CSV, CST and (with 0x60C1.1) interpolated "
                       "position only")
            else:
                why = "not supported in this drive"
            return self._target_fault(0x6060, f"mode of operation {mode} (0x6060): {why}")
        return True

    def _max_speed_text(self) -> str:
        """0x6080 for a message: in its own unit (rpm of the drive's revolution, in position
        units) and as a speed in position units and in m/s."""
        units = self.units
        pu_s = units.max_speed_pu_s
        return (f"0x6080 max motor speed = {int(self._e_max_speed.value)} rpm of "
                f"{units.units.position_units_per_rev} {units.position_unit}/rev "
                f"({pu_s:.0f} {units.position_unit}/s, {pu_s * units.m_per_pu:.4g} m/s)")

    def _target_fault(self, index: int, message: str) -> bool:
        self._fault(EmcyCode.PARAMETER_ERROR, message, struct.pack("<HB", index, 0))
        return False

    # ------------------------------------------------------------------ fault reaction

    def _fault(self, code: EmcyCode, message: str, manufacturer: bytes = b"") -> None:
        """Transition 13: record, EMCY, fault reaction (stop ramp when powered)."""
        self.monitor.record(self._now_ns, code, message)
        state = self.state_machine.state
        if state in (State.FAULT_REACTION_ACTIVE, State.FAULT):
            return  # one fault reaction at a time; the error is logged
        powered = self.state_machine.power_enabled
        self.monitor.enter_fault(code, manufacturer)
        self._event(Event.FAULT)
        if powered:
            self._start_ramp()
        else:
            self._event(Event.FAULT_REACTION_DONE)

    def _fault_reset(self) -> None:
        """After transition 15: clear the drive errors, restart the monitors."""
        self.monitor.reset_faults()
        self._ramp = None

    # ------------------------------------------------------------------ measuring function

    def _excite(self) -> None:
        mf = self._mf
        if not mf.running:
            return
        if self.state_machine.state is not State.OPERATION_ENABLED:
            mf.abort()
            self._measuring_status_update()
            return
        self.firmware.set_excitation(mf.point, mf.excite(self._now_ns))

    def _capture_trace(self) -> None:
        mf = self._mf
        if mf.n_traced >= mf.n_excited:
            return
        if mf.capture(self.firmware.trace):
            self.od.set(0x2100, 1, 0)  # finished: the start object falls back
        self._measuring_status_update()

    def _measuring_status_update(self) -> None:
        self.od.set(0x2100, 2, int(self._mf.status))
        self.od.set(0x2100, 9, int(self._mf.n_traced))

    # ------------------------------------------------------------------ OD hooks

    def _validate_measuring(self, entry: OdEntry, value: Value) -> None:
        mf = self._mf
        running = mf.running
        if entry.subindex == 1:
            if value == 1 and not running:
                state = self.state_machine.state
                mf.start(lambda sub: value if sub == 1 else self.od.get(0x2100, sub),
                         state is State.OPERATION_ENABLED, state.name)
            elif value == 0 and running:
                mf.abort()
                self._measuring_status_update()
            elif value == 1 and running:
                raise DeviceStateError("measuring function is already running")
        elif running:
            raise DeviceStateError(f"{entry.where()} cannot change while the measurement runs")

    def _validate_gains(self, entry: OdEntry, value: Value) -> None:
        if entry.index in _SCALING_INDICES and self.state_machine.power_enabled:
            raise DeviceStateError(f"{entry.where()}: scaling cannot change while powered")
        try:
            gains = self.units.gains((entry.index, entry.subindex, value))
        except UnitsError as err:
            raise ValueRangeError(f"{entry.where()} = {value!r}: {err}") from err
        try:
            self.firmware.set_gains(gains)
        except FirmwareError as err:
            raise ValueRangeError(
                f"{entry.where()} = {value!r} refused by the firmware: {err}"
            ) from err

    def _validate_mode(self, entry: OdEntry, value: Value) -> None:
        supported = self._supported_modes
        if value not in [int(m) for m in supported]:
            names = ", ".join(f"{m.name}={int(m)}" for m in supported)
            raise ValueRangeError(f"0x6060 = {value!r}: supported modes (0x6502) are {names}")
        self._validate_mode_target_mapped(value)

    def _validate_mode_target_mapped(self, value: Value) -> None:
        """While the power stage is on, the new mode's target must come by RPDO."""
        if not self.state_machine.power_enabled or value == int(self._e_mode.value):
            return
        target = MODE_TARGET.get(OperationMode(int(value)))  # a supported mode: checked first
        if target is None or self.pdos.rx_mapped(*target):
            return
        raise DeviceStateError(
            f"0x6060 = {int(value)} ({OperationMode(int(value)).name}) with the power stage on: "
            f"its target 0x{target[0]:04X}.{target[1]} is mapped in no RPDO"
        )

    def _validate_position_limits(self, entry: OdEntry, value: Value) -> None:
        if entry.subindex not in (1, 2) or (0x607D, 1) not in self.od \
                or (0x607D, 2) not in self.od:
            return
        low = int(value) if entry.subindex == 1 else int(self._e_pos_min.value)
        high = int(value) if entry.subindex == 2 else int(self._e_pos_max.value)
        if low > high:
            raise ValueRangeError(
                f"0x607D position limits: minimum {low} above maximum {high} (write the "
                "maximum first when raising both)", AbortCode.PARAMETER_INCOMPATIBLE,
            )

    def _validate_ip_submode(self, entry: OdEntry, value: Value) -> None:
        if int(value) != 0:
            raise ValueRangeError(
                f"0x60C0 = {int(value)}: only linear interpolation (0) is supported"
            )

    def _mode_changed(self, entry: OdEntry, value: Value) -> None:
        self._e_mode_display.value = value
        self._prev_position_target = None  # CSP restarts from the actual position

    def _validate_quick_stop_option(self, entry: OdEntry, value: Value) -> None:
        if value in (3, 4):
            raise ValueRangeError(
                f"0x605A = {value}: current/voltage-limit quick stops are not supported"
            )

    def _validate_abort_option(self, entry: OdEntry, value: Value) -> None:
        if not -32768 <= int(value) <= 3:
            raise ValueRangeError(
                f"0x6007 = {int(value)}: abort connection option codes are 0..3 (CiA 402) or "
                "manufacturer-specific < 0"
            )

    def _validate_sync_cob(self, entry: OdEntry, value: Value) -> None:
        if int(value) & (1 << 30):
            raise ValueRangeError(f"0x1005 = 0x{int(value):08X}: this node cannot produce SYNC")
        if int(value) & COB_ID_EXTENDED:
            raise ValueRangeError(f"0x1005 = 0x{int(value):08X}: 29-bit CAN-IDs not supported")
        check_cob_id(entry.where(), int(value))

    def _validate_emcy_cob(self, entry: OdEntry, value: Value) -> None:
        check_cob_id(entry.where(), int(value))

    def _validate_cycle_period(self, entry: OdEntry, value: Value) -> None:
        if value not in (0, self.cycle_ns // 1000):
            raise ValueRangeError(
                f"0x1006 = {value!r} µs: the virtual drive runs at the master's bus cycle "
                f"{self.cycle_ns // 1000} µs"
            )

    def _configure_consumer(self) -> None:
        od = self.od
        count = int(od.get(0x1016, 0)) if (0x1016, 0) in od else 0
        entries = [int(od.get(0x1016, s)) for s in range(1, count + 1) if (0x1016, s) in od]
        self.monitor.consumer.configure(entries)
        self._rebuild_dispatch()

    def _reset(self, *, application: bool) -> None:
        """NMT reset node (application=True) or reset communication, then boot-up."""
        if application:
            self._reset_node_pending = False
            self.od.reset()
            self.state_machine = Cia402StateMachine()
            self.monitor.reset()
            self._ramp = None
            self._mf = MeasuringFunction(self.tick_ns, self.firmware.ticks_per_cycle)
            self._prev_position_target = None
        else:
            self.od.reset(0x1000, 0x1FFF)
        self.monitor.update_error_register()
        self._apply_configuration()
        if application:
            self._boot()
        else:
            self._send_frame(self.nmt.boot())


__all__ = [
    "CYCLIC_MODES",
    "OWN_OBJECTS",
    "DriveCounters",
    "DriveSetupError",
    "FaultRecord",
    "OwnObjectsError",
    "VirtualServoDrive",
    "own_object_mismatches",
]
