"""Monitoring and faults of the virtual drive: supervision, EMCY, the fault log, the stop ramp.

:class:`DriveMonitor` watches one drive after every bus cycle and names what it finds:

============================================  =========  ===================================
check                                         EMCY code  objects
============================================  =========  ===================================
following error (CSP): ``|0x607A − 0x6064|``  0x8611     window 0x6065 (0xFFFFFFFF = off),
above the window for longer than the timeout             time-out 0x6066 ms
torque limited for longer than 0x2001.1 ms    0x8311     0x2001.1 (0 = off), our own drive
a heartbeat producer of 0x1016 fell silent    0x8130     0x1016 consumer entries
============================================  =========  ===================================

On a drive whose EDS lacks one of these objects (a vendor EDS) the check works on a
device-internal stand-in (:meth:`drivers.od.ObjectDictionary.entry_or_internal`): no 0x6065
switches the following-error check off, no 0x1016 watches no producer, and the torque-limit
time 0x2001.1 is our manufacturer object, so a vendor drive has no torque-limit check (its
0x2001, if any, means something else). Without 0x603F / 0x1014 the error code is kept
internally and the EMCY goes to 0x80 + node-ID.

It owns the drive's active errors, the error register 0x1001 and the EMCY producer (COB-ID
0x1014; none in NMT stopped, CiA 301), and the :attr:`DriveMonitor.fault_log`. Detected
errors come back as :class:`Fault` values; the drive runs the fault reaction (CiA 402
transition 13): :meth:`DriveMonitor.enter_fault` sets 0x603F and sends the EMCY, and the
drive stops the axis along a :class:`StopRamp` (the quick-stop deceleration 0x6085, as a
CSV ramp to zero speed) before the power stage goes off. The same ramp serves the quick
stop. Target range checks (0x607D, 0x6080, 0x6072) run in the drive's command path and
fault through the same reaction (0x6320).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Final

import can

from drivers.emcy import REGISTER_BITS, EmcyCode, ErrorRegister, emcy_frame
from drivers.firmware_api import Actuals
from drivers.nmt import HeartbeatConsumer, NmtSlave, NmtState
from drivers.od import DataType, ObjectDictionary, OdEntry
from drivers.pdo import can_id_of, cob_id_valid
from drivers.unit_scaling import UnitScaling, clip_int16, wrap_int32

_NS_PER_MS: Final = 1_000_000
#: CiA 402 0x6065 value that switches following-error monitoring off.
FOLLOWING_ERROR_OFF: Final = 0xFFFFFFFF


@dataclass(frozen=True)
class FaultRecord:
    """One detected error, with a message naming the offending value.

    Attributes
    ----------
    time_ns : int
        Simulation time of the detection, ns.
    code : int
        EMCY error code.
    message : str
        ``"node <id>: <what>"``.
    """

    time_ns: int
    code: int
    message: str


@dataclass(frozen=True)
class Fault:
    """An error that calls for the fault reaction.

    Attributes
    ----------
    code : EmcyCode
        EMCY error code (also 0x603F).
    message : str
        What was found, with the offending value.
    manufacturer : bytes
        Manufacturer-specific bytes of the EMCY frame (up to 5).
    """

    code: EmcyCode
    message: str
    manufacturer: bytes = b""


@dataclass
class StopRamp:
    """Quick-stop / fault-reaction ramp (0x6085) in the firmware's velocity unit.

    Each cycle :meth:`advance` lowers the speed by ``deceleration × cycle_s`` until zero, then
    waits for the axis to stand still for ``standstill_cycles`` consecutive cycles (the
    structure rings after the ramp and passes through zero speed twice a period), at most
    ``hold_cycles`` cycles.

    Attributes
    ----------
    velocity : float
        Ramp velocity commanded this cycle (velocity unit, m/s).
    deceleration : float
        Velocity unit / s.
    cycle_s : float
        Bus cycle, s.
    hold_cycles : int
        Longest wait for standstill after the ramp reached zero, cycles.
    standstill_cycles : int
        Cycles at standstill that end the ramp.
    """

    velocity: float
    deceleration: float
    cycle_s: float
    hold_cycles: int
    standstill_cycles: int
    zero_cycles: int = 0
    still_cycles: int = 0

    def advance(self, at_standstill: bool) -> bool:
        """One cycle of the ramp; True when it has ended (then the power stage may go off).

        Parameters
        ----------
        at_standstill : bool
            The axis moves slower than the standstill speed now (read once the ramp
            velocity is zero).
        """
        if self.velocity == 0.0:
            self.zero_cycles += 1
            if at_standstill:
                self.still_cycles += 1
            else:
                self.still_cycles = 0
            held = self.zero_cycles >= self.hold_cycles
            return self.still_cycles >= self.standstill_cycles or held
        step = self.deceleration * self.cycle_s
        magnitude = max(abs(self.velocity) - step, 0.0)
        self.velocity = math.copysign(magnitude, self.velocity) if magnitude else 0.0
        return False


class DriveMonitor:
    """Supervision, errors and EMCY of one drive (see the module docstring).

    Parameters
    ----------
    od : ObjectDictionary
        The drive's objects.
    nmt : drivers.nmt.NmtSlave
        The drive's NMT state (EMCY is silent in stopped).
    units : UnitScaling
        The drive's unit scaling (position feedback, rated torque).
    cycle_ns : int
        Bus cycle, ns.
    send_frame : callable
        Puts one EMCY frame on the bus with the drive's current time (and counts it).
    own_objects : bool
        The object dictionary is our drive's (the torque-limit time 0x2001.1 exists); False
        for a vendor EDS: no torque-limit check.

    Attributes
    ----------
    fault_log : list of FaultRecord
        Every detected error, in order.
    consumer : drivers.nmt.HeartbeatConsumer
        The heartbeat consumer of 0x1016.
    following_error_inc : int
        Last following error, position units (0x60F4; increments without a factor group).
    following_error_exceeded : bool
        The following error is beyond the window now (statusword bit 13 in CSP).
    """

    def __init__(
        self,
        od: ObjectDictionary,
        nmt: NmtSlave,
        units: UnitScaling,
        *,
        cycle_ns: int,
        send_frame: Callable[[can.Message], None],
        own_objects: bool = True,
    ) -> None:
        self.od = od
        self.nmt = nmt
        self.units = units
        self.cycle_ns = cycle_ns
        self._send_frame = send_frame
        self.node_id = nmt.node_id
        self.fault_log: list[FaultRecord] = []
        self.consumer = HeartbeatConsumer()
        self._errors: dict[int, ErrorRegister] = {}  # active EMCY codes -> register bits
        e = od.entry_or_internal
        self._e_error_code = e(0x603F, 0, DataType.UNSIGNED16, 0)
        self._e_error_register = e(0x1001, 0, DataType.UNSIGNED8, 0)
        self._e_emcy_cob = e(0x1014, 0, DataType.UNSIGNED32, 0x80 + self.node_id)
        self._e_target_position = e(0x607A, 0, DataType.INTEGER32, 0)
        self._e_fe_window = e(0x6065, 0, DataType.UNSIGNED32, FOLLOWING_ERROR_OFF)
        self._e_fe_timeout = e(0x6066, 0, DataType.UNSIGNED16, 0)
        self._e_torque_limit_time = (
            od.entry(0x2001, 1) if own_objects else
            OdEntry(0x2001, 1, "internal torque limit time (off)", DataType.UNSIGNED16, "ro", 0)
        )  # fmt: skip
        self._fe_ns = 0
        self._torque_limited_ns = 0
        self.following_error_inc = 0
        self.following_error_exceeded = False

    # ------------------------------------------------------------------ supervision

    def supervise(
        self, actual: Actuals, time_ns: int, *, operation_enabled: bool, csp: bool,
        position_target: int | None = None,
    ) -> list[Fault]:
        """The checks after one bus cycle.

        Parameters
        ----------
        actual : Actuals
            The firmware's values at the end of the cycle.
        time_ns : int
            Simulation time at the end of the cycle, ns.
        operation_enabled : bool
            CiA 402 Operation enabled: the following-error and torque-limit checks run
            (otherwise their timers restart).
        csp : bool
            The mode of operation is a position mode, CSP or interpolated position (the
            following error is watched in those only).
        position_target : int, optional
            The position the drive follows, position units (interpolated position: the last
            data record); default 0x607A.

        Returns
        -------
        list of Fault
            The errors found, in the order of the module docstring's table.
        """
        faults: list[Fault] = []
        if operation_enabled:
            self._check_following_error(actual, csp, faults, position_target)
            self._check_torque_limit(actual, faults)
        else:
            self.restart_timers()
            self.following_error_exceeded = False
        for node in self.consumer.check(time_ns):
            faults.append(Fault(
                EmcyCode.HEARTBEAT,
                f"heartbeat of node {node} missing for longer than its consumer time",
                bytes((node,)),
            ))  # fmt: skip
        return faults

    def restart_timers(self) -> None:
        """Restart the following-error and torque-limit timers (entering Operation
        enabled)."""
        self._fe_ns = 0
        self._torque_limited_ns = 0

    def _check_following_error(self, actual: Actuals, csp: bool, faults: list[Fault],
                               position_target: int | None = None) -> None:
        if not csp:
            self.following_error_inc = 0
            self._fe_ns = 0
            self.following_error_exceeded = False
            return
        position = self.units.position_pu(actual)
        target = (int(self._e_target_position.value) if position_target is None
                  else position_target)
        fe = target - position
        self.following_error_inc = fe
        window = int(self._e_fe_window.value)
        exceeded = window != FOLLOWING_ERROR_OFF and abs(fe) > window
        self.following_error_exceeded = exceeded
        if not exceeded:
            self._fe_ns = 0
            return
        self._fe_ns += self.cycle_ns
        unit = self.units.position_unit
        timeout_ns = int(self._e_fe_timeout.value) * _NS_PER_MS
        if self._fe_ns > timeout_ns:
            faults.append(Fault(
                EmcyCode.FOLLOWING_ERROR,
                f"following error {fe} {unit} exceeds 0x6065 = {window} {unit} for "
                f"{self._fe_ns / _NS_PER_MS:.0f} ms (0x6066 = {timeout_ns // _NS_PER_MS} ms)",
                struct.pack("<i", wrap_int32(fe)),
            ))  # fmt: skip

    def _check_torque_limit(self, actual: Actuals, faults: list[Fault]) -> None:
        limit_ms = int(self._e_torque_limit_time.value)
        if not actual.torque_limited or limit_ms == 0:
            self._torque_limited_ns = 0
            return
        self._torque_limited_ns += self.cycle_ns
        if self._torque_limited_ns > limit_ms * _NS_PER_MS:
            per_mille = 1000.0 / self.units.rated_Nm
            faults.append(Fault(
                EmcyCode.EXCESS_TORQUE,
                f"torque limited at {actual.torque_Nm:.3f} N m for "
                f"{self._torque_limited_ns / _NS_PER_MS:.0f} ms (0x2001.1 = {limit_ms} ms)",
                struct.pack("<h", clip_int16(round(actual.torque_Nm * per_mille))),
            ))  # fmt: skip

    # ------------------------------------------------------------------ errors and EMCY

    def record(self, time_ns: int, code: int, message: str) -> None:
        """Append ``message`` (prefixed with the node) to :attr:`fault_log`."""
        self.fault_log.append(FaultRecord(time_ns, int(code), f"node {self.node_id}: {message}"))

    def enter_fault(self, code: EmcyCode, manufacturer: bytes = b"") -> None:
        """The EMCY side of transition 13: 0x603F = ``code``, the error active, EMCY sent."""
        self._e_error_code.value = int(code)
        self.set_error(code, manufacturer)

    def reset_faults(self) -> None:
        """After a fault reset (transition 15): clear 0x603F and the drive's errors (not the
        RPDO length error, which the next good RPDO clears), restart the monitors."""
        self._e_error_code.value = 0
        for code in list(self._errors):
            if code != EmcyCode.PDO_LENGTH:
                self.clear_error(code)
        self.following_error_inc = 0
        self.following_error_exceeded = False
        self.restart_timers()
        self.consumer.restart()

    def reset(self) -> None:
        """NMT reset node: no active error, timers cleared (the register is rewritten by
        :meth:`update_error_register`)."""
        self._errors.clear()
        self.following_error_inc = 0
        self.following_error_exceeded = False
        self.restart_timers()

    def has_error(self, code: int) -> bool:
        """Whether error ``code`` is active."""
        return int(code) in self._errors

    def set_error(self, code: EmcyCode, manufacturer: bytes = b"") -> None:
        """Make ``code`` active: its register bits set, its EMCY sent."""
        self._errors[int(code)] = REGISTER_BITS.get(code, ErrorRegister.GENERIC)
        self.update_error_register()
        self.emcy(code, manufacturer)

    def clear_error(self, code: int) -> None:
        """Clear ``code`` if active: register updated, EMCY 0x0000 sent."""
        if self._errors.pop(int(code), None) is not None:
            self.update_error_register()
            self.emcy(EmcyCode.NO_ERROR)

    def update_error_register(self) -> None:
        """Rewrite 0x1001 from the active errors."""
        register = ErrorRegister.NONE
        for bits in self._errors.values():
            register |= bits
        self._e_error_register.value = int(register)

    def emcy(self, code: int, manufacturer: bytes = b"") -> bool:
        """Send an EMCY frame with ``code`` and the error register.

        Returns
        -------
        bool
            False when none was sent: EMCY disabled (0x1014 bit 31) or NMT stopped.
        """
        cob_id = int(self._e_emcy_cob.value)
        if not cob_id_valid(cob_id) or self.nmt.state is NmtState.STOPPED:
            return False
        self._send_frame(
            emcy_frame(
                self.node_id,
                int(code),
                int(self._e_error_register.value),
                manufacturer,
                cob_id=can_id_of(cob_id),
            )
        )
        return True


__all__ = ["FOLLOWING_ERROR_OFF", "DriveMonitor", "Fault", "FaultRecord", "StopRamp"]
