"""``cosim machine ballscrew --bus socketcan:vcan0`` in its own process, driven by a controller
written with python-can alone, and its trace captured.

The controller below is a user's minimal CiA 402 master on raw frames: NMT (CiA 301 §7.2.8.3),
expedited SDO (CiA 301 §7.2.4.3), RPDO2 = controlword 0x6040 + target velocity 0x60FF, SYNC,
and the TPDOs the drive answers each SYNC with (TPDO1 = statusword 0x6041, position actual
0x6064, torque actual 0x6077; TPDO2 = velocity actual 0x606C, scale position 0x60E4.1), all
as the drive's EDS (drivers/eds/servo_drive.eds) declares them. Nothing of this project runs
in the test's process except the fixtures; the machine is a subprocess on the kernel's vcan0.

No timing is asserted: under the CI's software-emulated VM a frame takes milliseconds.
"""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass
from pathlib import Path

import can
import pytest

from .conftest import cosim_processes, drain_vcan0

NODE = 1
SYNC_ID = 0x080
NMT_ID = 0x000
RPDO2_ID = 0x300 + NODE
TPDO1_ID = 0x180 + NODE
TPDO2_ID = 0x280 + NODE
TSDO_ID = 0x580 + NODE
RSDO_ID = 0x600 + NODE
BOOTUP_ID = 0x700 + NODE
#: CiA 301 NMT command specifiers.
NMT_START, NMT_PRE_OPERATIONAL = 0x01, 0x80
#: 0x1000 device type of the EDS: CiA 402 (device profile 402 = 0x0192 in the low word),
#: servo drive (0x0002 in the additional-information word).
DEVICE_TYPE = 0x00020192
#: 0x608F in the scenario (2^20 increments per motor revolution) and the 20 mm screw pitch:
#: velocity and position in bus units, inc/s and inc.
INC_PER_M = (1 << 20) / 0.020
#: Every wait for an answer ends after this long (the emulated VM is slow, not silent).
ANSWER_TIMEOUT_S = 10.0
#: The commanded move: 200 cycles at 50 mm/s, then 100 at rest (1 ms bus cycle).
MOVE_CYCLES, REST_CYCLES, MOVE_VELOCITY_M_S = 200, 100, 0.05
#: Shutdown, switch on, enable operation (CiA 402 transitions 2, 3, 4), then enabled.
ENABLE_SEQUENCE = (0x06, 0x07, 0x0F, 0x0F, 0x0F)


class SdoAbort(RuntimeError):
    """The drive aborted an SDO transfer (CiA 301 abort code in the message)."""


class RawCanopenMaster:
    """A minimal CANopen master on one python-can bus: NMT, expedited SDO, RPDO2 + SYNC.

    Parameters
    ----------
    bus : can.BusABC
        The bus to the drive (the caller owns and closes it).
    node_id : int
        The drive's CANopen node ID.
    """

    def __init__(self, bus: can.BusABC, node_id: int = NODE) -> None:
        self.bus = bus
        self.node_id = node_id
        #: Every frame sent, in order (for the trace comparison).
        self.sent: list[can.Message] = []
        #: Every TPDO received, in order.
        self.tpdos: list[can.Message] = []
        self.statusword = 0
        self.position_inc = 0
        self.velocity_inc_s = 0

    def _send(self, arbitration_id: int, data: bytes) -> None:
        msg = can.Message(arbitration_id=arbitration_id, is_extended_id=False, data=data)
        self.bus.send(msg)
        self.sent.append(msg)

    def _wait_for(self, arbitration_id: int, what: str) -> can.Message:
        deadline = time.monotonic() + ANSWER_TIMEOUT_S
        while (left := deadline - time.monotonic()) > 0:
            msg = self.bus.recv(left)
            if msg is not None and msg.arbitration_id == arbitration_id:
                return msg
        raise TimeoutError(f"no {what} (COB-ID {arbitration_id:#x}) within {ANSWER_TIMEOUT_S} s")

    def nmt(self, command: int) -> None:
        """Send an NMT command (CiA 301: COB-ID 0, [command, node])."""
        self._send(NMT_ID, bytes((command, self.node_id)))

    def sdo_upload(self, index: int, sub: int) -> int:
        """Expedited SDO upload of an object of up to 4 bytes; its unsigned value."""
        self._send(RSDO_ID, struct.pack("<BHB4x", 0x40, index, sub))
        answer = self._wait_for(TSDO_ID, f"SDO answer for {index:#06x}.{sub}")
        command, a_index, a_sub, value = struct.unpack("<BHBI", answer.data)
        if command == 0x80:
            raise SdoAbort(f"upload {index:#06x}.{sub} aborted with {value:#010x}")
        assert (a_index, a_sub) == (index, sub), answer
        # ccs 2 (upload response), expedited (e=1) and size indicated (s=1): 0x43 | (4-n) << 2.
        assert command & 0xE3 == 0x43, f"not an expedited upload answer: {answer}"
        size = 4 - ((command >> 2) & 0x3)
        return value & ((1 << (8 * size)) - 1)

    def sdo_download_u32(self, index: int, sub: int, value: int) -> None:
        """Expedited SDO download of a 4-byte value (command 0x23)."""
        self._send(RSDO_ID, struct.pack("<BHBI", 0x23, index, sub, value))
        answer = self._wait_for(TSDO_ID, f"SDO answer for {index:#06x}.{sub}")
        command, a_index, a_sub, code = struct.unpack("<BHBI", answer.data)
        if command == 0x80:
            raise SdoAbort(f"download {index:#06x}.{sub} = {value:#x} aborted with {code:#010x}")
        assert (command, a_index, a_sub) == (0x60, index, sub), answer

    def cycle(self, controlword: int, velocity_m_s: float) -> None:
        """One bus cycle: RPDO2 (0x6040, 0x60FF in inc/s), SYNC, then both TPDOs of that SYNC.

        Raises
        ------
        TimeoutError
            If TPDO1 or TPDO2 does not answer the SYNC.
        AssertionError
            If a TPDO arrives twice for one SYNC.
        """
        target = round(velocity_m_s * INC_PER_M)
        self._send(RPDO2_ID, struct.pack("<Hi", controlword, target))
        self._send(SYNC_ID, b"")
        got: dict[int, can.Message] = {}
        deadline = time.monotonic() + ANSWER_TIMEOUT_S
        while len(got) < 2:
            left = deadline - time.monotonic()
            msg = self.bus.recv(left) if left > 0 else None
            if msg is None:
                missing = sorted({TPDO1_ID, TPDO2_ID} - set(got))
                raise TimeoutError(f"SYNC {self.syncs} not answered by {[hex(m) for m in missing]}")
            if msg.arbitration_id in (TPDO1_ID, TPDO2_ID):
                assert msg.arbitration_id not in got, f"two {msg.arbitration_id:#x} for one SYNC"
                got[msg.arbitration_id] = msg
                self.tpdos.append(msg)
        self.statusword, self.position_inc, _torque = struct.unpack("<Hih", got[TPDO1_ID].data)
        self.velocity_inc_s, _scale = struct.unpack("<ii", got[TPDO2_ID].data)

    @property
    def syncs(self) -> int:
        """SYNC frames sent so far."""
        return sum(1 for m in self.sent if m.arbitration_id == SYNC_ID)


def _key(msg: can.Message) -> tuple[int, bytes]:
    return msg.arbitration_id, bytes(msg.data)


@dataclass
class ServedRun:
    """What one run of the machine process with :class:`RawCanopenMaster` left behind."""

    ready_line: str
    ctl: RawCanopenMaster
    device_type: int
    rpdo2_cob_id: int
    mode_of_operation: int
    enabled_statusword: int
    x0_inc: int
    moving_velocity_inc_s: int
    exit_code: int
    stdout_lines: list[str]
    stderr: str
    out: Path


@pytest.fixture(scope="module")
def served_run(vcan0: str, tmp_path_factory: pytest.TempPathFactory) -> ServedRun:
    """Serve ``cosim machine ballscrew --bus socketcan:vcan0`` in a subprocess, bring the
    drive up and move it with :class:`RawCanopenMaster`, then SIGTERM the machine.

    Module-scoped: one served run (about 20 s in the CI VM) is checked by the tests below.
    """
    out = tmp_path_factory.mktemp("machine")
    drain_vcan0(vcan0)
    with cosim_processes() as start:
        machine = start("machine", "ballscrew", "--bus", f"socketcan:{vcan0}", "--out", str(out))
        # Imports, FMU load and drive boot take seconds natively, tens of seconds in the VM.
        ready = machine.wait_for_line(lambda line: line.startswith("serving "), timeout_s=180.0)
        bus = can.Bus(interface="socketcan", channel=vcan0, ignore_config=True)
        ctl = RawCanopenMaster(bus)
        try:
            ctl.nmt(NMT_PRE_OPERATIONAL)
            device_type = ctl.sdo_upload(0x1000, 0)
            # RPDO2 (controlword + target velocity) is disabled in the EDS (COB-ID bit 31
            # set): enable it on 0x301 while pre-operational (CiA 301 §7.5.2.35), read back.
            ctl.sdo_download_u32(0x1401, 1, RPDO2_ID)
            rpdo2_cob_id = ctl.sdo_upload(0x1401, 1)
            mode = ctl.sdo_upload(0x6060, 0)
            ctl.nmt(NMT_START)
            for controlword in ENABLE_SEQUENCE:
                ctl.cycle(controlword, 0.0)
            enabled_statusword = ctl.statusword
            x0_inc = ctl.position_inc
            for _ in range(MOVE_CYCLES):
                ctl.cycle(0x0F, MOVE_VELOCITY_M_S)
            moving_velocity_inc_s = ctl.velocity_inc_s
            for _ in range(REST_CYCLES):
                ctl.cycle(0x0F, 0.0)
        finally:
            bus.shutdown()
        exit_code = machine.stop(timeout_s=60.0)
    drain_vcan0(vcan0)
    return ServedRun(
        ready_line=ready, ctl=ctl, device_type=device_type, rpdo2_cob_id=rpdo2_cob_id,
        mode_of_operation=mode, enabled_statusword=enabled_statusword, x0_inc=x0_inc,
        moving_velocity_inc_s=moving_velocity_inc_s, exit_code=exit_code,
        stdout_lines=machine.stdout_lines, stderr=machine.stderr_text(), out=out,
    )


def test_machine_process_answers_sdo_with_the_eds_values(served_run: ServedRun) -> None:
    assert f"serving ballscrew (CiA 402 nodes {NODE}) on socketcan:vcan0" in served_run.ready_line
    assert served_run.device_type == DEVICE_TYPE
    assert served_run.device_type & 0xFFFF == 402
    assert served_run.rpdo2_cob_id == RPDO2_ID
    assert served_run.mode_of_operation == 9  # cyclic synchronous velocity, the EDS default


def test_drive_enables_and_follows_the_velocity_setpoint(served_run: ServedRun) -> None:
    ctl = served_run.ctl
    syncs = ctl.syncs
    assert syncs == len(ENABLE_SEQUENCE) + MOVE_CYCLES + REST_CYCLES
    # Both TPDOs answered every SYNC (RawCanopenMaster.cycle raises otherwise).
    assert len(ctl.tpdos) == 2 * syncs
    assert served_run.enabled_statusword & 0x6F == 0x27  # CiA 402 statusword: Operation enabled
    # 50 mm/s for 200 ms is 10 mm; 5 % covers the velocity loop's rise and settling (the
    # bound of the in-process example, tests/test_user_controller_example.py).
    moved_m = (ctl.position_inc - served_run.x0_inc) / INC_PER_M
    assert moved_m == pytest.approx(MOVE_VELOCITY_M_S * MOVE_CYCLES * 1e-3, rel=0.05)
    assert served_run.moving_velocity_inc_s / INC_PER_M == pytest.approx(
        MOVE_VELOCITY_M_S, rel=0.05)
    assert abs(ctl.velocity_inc_s / INC_PER_M) < 1e-3
    assert ctl.statusword & 0x6F == 0x27


def test_machine_stops_on_sigterm_and_counts_every_sync(served_run: ServedRun) -> None:
    syncs = served_run.ctl.syncs
    assert served_run.exit_code == 0, served_run.stderr
    assert any(line.startswith(f"stopped after {syncs} cycles")
               for line in served_run.stdout_lines), served_run.stdout_lines
    summary = json.loads((served_run.out / "summary.json").read_text())
    assert summary["machine"] == "ballscrew"
    assert summary["cycles"] == syncs
    assert summary["simulated_time_s"] == pytest.approx(syncs * 1e-3)
    assert summary["drives"] == [{"node_id": NODE, "state": "OPERATION_ENABLED", "faults": []}]


def test_trace_is_readable_and_starts_with_the_boot_up(served_run: ServedRun) -> None:
    summary = json.loads((served_run.out / "summary.json").read_text())
    trace = list(can.LogReader(str(served_run.out / "bus.log")))
    assert summary["frames"] == len(trace) > 0
    assert _key(trace[0]) == (BOOTUP_ID, b"\x00")
    assert all(m.channel in (None, "vcan0") for m in trace)


def test_trace_holds_every_frame_in_bus_order(served_run: ServedRun) -> None:
    """Trace capture: bus.log holds every frame of the controller and every TPDO of the
    drive, in the order they were on vcan0."""
    trace = list(can.LogReader(str(served_run.out / "bus.log")))
    traced_ours = [_key(m) for m in trace if m.arbitration_id in (
        NMT_ID, SYNC_ID, RPDO2_ID, RSDO_ID)]
    assert traced_ours == [_key(m) for m in served_run.ctl.sent]
    traced_tpdos = [_key(m) for m in trace if m.arbitration_id in (TPDO1_ID, TPDO2_ID)]
    assert traced_tpdos == [_key(m) for m in served_run.ctl.tpdos]
