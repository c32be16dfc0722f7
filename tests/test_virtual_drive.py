"""VirtualServoDrive (drivers.virtual_drive) in lockstep against a fake firmware.

The fake firmware is a rigid inertia (J_m + J_L of docs/physics.md §1) behind the velocity PI of
the drive algorithm, integrated in Python at the 125 µs tick. It is enough to check the
CANopen node: latching, PDOs, state machine, faults, heartbeat and the measuring function.
"""

from __future__ import annotations

import itertools
import math
import struct
import time
from collections.abc import Callable
from pathlib import Path

import can
import numpy as np
import pytest

from drivers.bus import open_bus
from drivers.cia402 import State, controlword_towards, decode_statusword
from drivers.errors import ProtocolError
from drivers.firmware_api import (
    TRACE_SIGNALS,
    Actuals,
    ExcitationPoint,
    FirmwareChannel,
    FirmwareGains,
    FirmwareMode,
)
from drivers.measuring import MeasurementStatus, Sweep, chirp
from drivers.nmt import NmtState
from drivers.sdo import download_request, parse_response, upload_request
from drivers.virtual_drive import VirtualServoDrive

NODE = 3
CYCLE_NS = 1_000_000
TICK_S = 125e-6
INERTIA = 5.0853e-4 + 2.6274e-4  # J_m + J_L, kg m² (docs/physics.md §1), the axis as one mass
COUNTS = 1 << 20  # EDS default 0x608F.1
FEED_M = 0.020  # EDS default 0x2200.2 = 20 000 000 nm
M_PER_INC = FEED_M / COUNTS


class RigidAxisFirmware(FirmwareChannel):
    """Fake firmware: the drive firmware's algorithm on a rigid inertia, in Python."""

    ticks_per_cycle = 8

    def __init__(self) -> None:
        self.gains = FirmwareGains()
        self.gain_history: list[FirmwareGains] = []
        self.mode = FirmwareMode.OFF
        self.targets = (0.0, 0.0, 0.0, 0.0, 0.0)
        self.commands: list[tuple] = []
        self.excitations: list[tuple[ExcitationPoint, np.ndarray]] = []
        self._exc_point = ExcitationPoint.NONE
        self._exc = np.zeros(8)
        self._x_prev: float | None = None
        self.theta = 0.0
        self.omega = 0.0
        self.torque = 0.0
        self.load_torque_Nm = 0.0
        self.limited = False
        self._integ = 0.0
        self._e_prev = 0.0
        self._trace = np.zeros((len(TRACE_SIGNALS), 8))

    def set_gains(self, gains: FirmwareGains) -> None:
        self.gains = gains
        self.gain_history.append(gains)

    def set_command(
        self,
        mode: FirmwareMode,
        position_target: float = 0.0,
        velocity_target: float = 0.0,
        torque_target_Nm: float = 0.0,
        velocity_offset: float = 0.0,
        torque_offset_Nm: float = 0.0,
    ) -> None:
        self.mode = FirmwareMode(mode)
        self.targets = (position_target, velocity_target, torque_target_Nm, velocity_offset,
                        torque_offset_Nm)
        self.commands.append((self.mode, *self.targets))

    def set_excitation(self, point: ExcitationPoint, samples: np.ndarray) -> None:
        assert len(samples) == self.ticks_per_cycle
        self._exc_point, self._exc = point, np.array(samples, dtype=float)
        self.excitations.append((point, self._exc.copy()))

    @property
    def actual(self) -> Actuals:
        s = self.gains.feedback_scale
        return Actuals(
            theta_m_rad=self.theta, omega_m_rad_s=self.omega, x_load_m=self.theta * s,
            v_load_m_s=self.omega * s, a_load_m_s2=0.0,
            x_scale_m=math.floor(self.theta * s / 10e-9) * 10e-9,
            torque_Nm=self.torque, torque_limited=self.limited,
        )

    @property
    def trace(self) -> np.ndarray:
        return self._trace

    def step_cycle(self) -> None:
        g, n, s = self.gains, self.ticks_per_cycle, self.gains.feedback_scale
        xt, vt, tt, vo, to = self.targets
        x_prev = self._x_prev if self._x_prev is not None else xt
        self.limited = False
        for k in range(n):
            exc = self._exc[k]
            d_integ = 0.0
            if self.mode is FirmwareMode.OFF:
                torque, self._integ, self._e_prev = 0.0, 0.0, 0.0
            elif self.mode is FirmwareMode.CST:
                torque, self._integ = tt + to, 0.0
            else:
                if self.mode is FirmwareMode.CSP:
                    v_set = g.Kv_pos * (x_prev + (xt - x_prev) * (k + 1) / n - s * self.theta) + vo
                else:
                    v_set = vt + vo
                if self._exc_point is ExcitationPoint.VELOCITY:
                    v_set += exc
                e = v_set - s * self.omega
                d_integ = g.Ki * TICK_S / 2.0 * (e + self._e_prev)
                self._integ += d_integ
                self._e_prev = e
                torque = g.Kt * g.Ka * (g.Kp * e + self._integ) + to
            if self._exc_point is ExcitationPoint.TORQUE:
                torque += exc
            if abs(torque) > g.torque_limit_Nm:
                torque = math.copysign(g.torque_limit_Nm, torque)
                self.limited = True
                self._integ -= d_integ
            self.torque = torque
            self.omega += (torque - self.load_torque_Nm) / INERTIA * TICK_S
            self.theta += self.omega * TICK_S
            self._trace[:, k] = (torque, self.omega, self.omega * s, 0.0)
        self._x_prev = xt if self.mode is FirmwareMode.CSP else None
        self._exc_point, self._exc = ExcitationPoint.NONE, np.zeros(n)


_channels = itertools.count()


class Rig:
    """CNC bus + drive + fake firmware, stepped in lockstep by hand."""

    def __init__(self, node_id: int = NODE, eds_path: Path | None = None) -> None:
        channel = f"vd-{next(_channels)}-{time.monotonic_ns()}"
        self.cnc = open_bus(f"virtual:{channel}", preserve_timestamps=True)
        self.fw = RigidAxisFirmware()
        self.drive = VirtualServoDrive(
            open_bus(f"virtual:{channel}", preserve_timestamps=True), node_id, self.fw,
            eds_path=eds_path,
        )
        self.node = node_id
        self.t_ns = 0
        self.frames: list[can.Message] = []
        self.last_cw = 0

    def close(self) -> None:
        self.cnc.shutdown()
        self.drive.bus.shutdown()

    def send(self, cob_id: int, data: bytes) -> None:
        self.cnc.send(can.Message(arbitration_id=cob_id, is_extended_id=False, data=data,
                                  timestamp=self.t_ns * 1e-9))

    def collect(self) -> list[can.Message]:
        got = []
        while (msg := self.cnc.recv(0.0)) is not None:
            got.append(msg)
        self.frames += got
        return got

    def cycle(self, *frames: tuple[int, bytes]) -> list[can.Message]:
        """One bus cycle: the given frames, SYNC, drive poll, plant step, after_cycle."""
        for cob_id, data in frames:
            self.send(cob_id, data)
        self.send(0x080, b"")
        assert self.drive.poll(self.t_ns) is True
        self.fw.step_cycle()
        self.t_ns += CYCLE_NS
        self.drive.after_cycle(self.t_ns)
        return self.collect()

    def sdo(self, request: bytes) -> bytes:
        """An SDO exchange handled in a poll without SYNC (the drive answers at once)."""
        self.send(0x600 + self.node, request)
        assert self.drive.poll(self.t_ns) is False
        answers = [m for m in self.collect() if m.arbitration_id == 0x580 + self.node]
        assert len(answers) == 1
        return bytes(answers[0].data)

    def sdo_write(self, index: int, sub: int, data: bytes) -> bytes:
        return self.sdo(download_request(index, sub, data))

    def start(self) -> None:
        self.send(0x000, bytes((0x01, self.node)))
        assert self.drive.poll(self.t_ns) is False
        assert self.drive.nmt_state is NmtState.OPERATIONAL

    def rpdo1(self, controlword: int, value: int) -> tuple[int, bytes]:
        """Default RPDO1: 0x6040 (U16) + 0x607A (I32)."""
        self.last_cw = controlword
        return (0x200 + self.node, struct.pack("<Hi", controlword, value))

    def tpdo1(self, frames: list[can.Message]) -> tuple[int, int, int]:
        """(statusword, position inc, torque ‰) of the TPDO1 among ``frames``."""
        (msg,) = [m for m in frames if m.arbitration_id == 0x180 + self.node]
        return struct.unpack("<Hih", msg.data)

    def enable(
        self, target_of: Callable[[int], int] | None = None, max_cycles: int = 10
    ) -> list[can.Message]:
        """Walk to Operation enabled with cyclic controlwords (target = hold position)."""
        frames = self.cycle(self.rpdo1(0, 0))
        for _ in range(max_cycles):
            status, position, _ = self.tpdo1(frames)
            state = decode_statusword(status)
            if state is State.OPERATION_ENABLED:
                return frames
            cw = controlword_towards(state, last_controlword=self.last_cw)
            target = position if target_of is None else target_of(position)
            frames = self.cycle(self.rpdo1(cw, target))
        raise AssertionError(f"not enabled: {self.drive.state}")


@pytest.fixture
def rig():
    r = Rig()
    yield r
    r.close()


def emcy_frames(frames: list[can.Message], node: int = NODE) -> list[bytes]:
    return [bytes(m.data) for m in frames if m.arbitration_id == 0x80 + node]


# ------------------------------------------------------------------ NMT, PDO timing


def test_bootup_then_tpdos_only_on_sync_when_operational(rig: Rig) -> None:
    # The rig's CNC bus existed before the drive: the boot-up frame 0x703 [00] is queued.
    boot = rig.collect()
    assert [(m.arbitration_id, bytes(m.data)) for m in boot] == [(0x703, b"\x00")]
    assert rig.drive.nmt_state is NmtState.PRE_OPERATIONAL
    assert rig.cycle() == []  # pre-operational: SYNC steps the plant, no TPDO
    rig.start()
    rig.t_ns = 5 * CYCLE_NS
    frames = rig.cycle()
    assert [m.arbitration_id for m in frames] == [0x183, 0x283]
    assert all(m.timestamp == pytest.approx(5e-3) for m in frames)
    assert rig.tpdo1(frames)[0] == 0x0250  # Switch on disabled
    # A poll without SYNC sends nothing and asks for no step.
    assert rig.drive.poll(rig.t_ns) is False and rig.collect() == []
    assert rig.drive.counters.tpdos == 2 and rig.drive.counters.syncs == 2


def test_rpdo_latched_at_sync_not_before(rig: Rig) -> None:
    rig.drive.od.write(0x6060, 0, 8)  # CSP
    rig.start()
    rig.enable()
    position = rig.tpdo1(rig.cycle(rig.rpdo1(0x0F, 0)))[1]
    target = position + 5000
    rig.send(*rig.rpdo1(0x0F, target))
    assert rig.drive.poll(rig.t_ns) is False  # RPDO without SYNC: not taken yet
    assert rig.drive.od.get(0x607A) != target
    n_commands = len(rig.fw.commands)
    # SYNC, and an RPDO of the *next* cycle queued behind it
    rig.send(0x080, b"")
    rig.send(*rig.rpdo1(0x0F, target + 777))
    assert rig.drive.poll(rig.t_ns) is True
    assert rig.drive.od.get(0x607A) == target
    assert len(rig.fw.commands) == n_commands + 1
    mode, position_target = rig.fw.commands[-1][:2]
    assert mode is FirmwareMode.CSP
    assert position_target == pytest.approx(target * M_PER_INC, rel=1e-12)
    rig.fw.step_cycle()
    rig.t_ns += CYCLE_NS
    rig.drive.after_cycle(rig.t_ns)
    rig.collect()
    rig.cycle()  # the queued RPDO takes effect at this SYNC
    assert rig.drive.od.get(0x607A) == target + 777


def test_poll_without_after_cycle_is_an_error(rig: Rig) -> None:
    rig.send(0x080, b"")
    assert rig.drive.poll(0) is True
    with pytest.raises(ProtocolError, match="after_cycle"):
        rig.drive.poll(CYCLE_NS)


# ------------------------------------------------------------------ SDO and remapping


def test_remap_by_sdo_is_reflected_in_pdos(rig: Rig) -> None:
    w = rig.sdo_write
    ok = b"\x60"
    # RPDO1 -> controlword + target velocity; TPDO1 -> statusword + velocity actual.
    assert w(0x1400, 1, struct.pack("<I", 0x80000203))[:1] == ok
    assert w(0x1600, 0, b"\x00")[:1] == ok
    assert w(0x1600, 2, struct.pack("<I", 0x60FF0020))[:1] == ok
    assert w(0x1600, 0, b"\x02")[:1] == ok
    assert w(0x1400, 1, struct.pack("<I", 0x00000203))[:1] == ok
    assert w(0x1800, 1, struct.pack("<I", 0x80000183))[:1] == ok
    assert w(0x1A00, 0, b"\x00")[:1] == ok
    assert w(0x1A00, 2, struct.pack("<I", 0x606C0020))[:1] == ok
    assert w(0x1A00, 0, b"\x02")[:1] == ok
    assert w(0x1800, 1, struct.pack("<I", 0x00000183))[:1] == ok
    assert w(0x6060, 0, b"\x09")[:1] == ok  # CSV
    rig.start()
    frames = rig.cycle((0x203, struct.pack("<Hi", 0x06, 0)))
    assert len(next(m for m in frames if m.arbitration_id == 0x183).data) == 6
    for cw in (0x07, 0x0F):
        rig.cycle((0x203, struct.pack("<Hi", cw, 0)))
    assert rig.drive.state is State.OPERATION_ENABLED
    v_inc_s = 262144  # 0.25 rev/s = 5 mm/s
    for _ in range(60):
        frames = rig.cycle((0x203, struct.pack("<Hi", 0x0F, v_inc_s)))
    assert rig.fw.commands[-1][0] is FirmwareMode.CSV
    assert rig.fw.commands[-1][2] == pytest.approx(v_inc_s * M_PER_INC)
    (tpdo1,) = [m for m in frames if m.arbitration_id == 0x183]
    status, velocity = struct.unpack("<Hi", tpdo1.data)
    assert decode_statusword(status) is State.OPERATION_ENABLED
    assert velocity == pytest.approx(v_inc_s, rel=1e-3)  # the PI has settled after 60 ms


@pytest.mark.parametrize(
    ("request_", "abort"),
    [
        # mapping while the PDO is valid: device state
        (download_request(0x1600, 1, struct.pack("<I", 0x60FF0020)), 0x08000022),
        # 0x6065 is not PDO-mappable
        (None, 0x06040041),
        # 3 × 32 bits > 64
        (None, 0x06040042),
    ],
)
def test_pdo_mapping_rules(rig: Rig, request_: bytes | None, abort: int) -> None:
    if request_ is None:
        rig.sdo_write(0x1400, 1, struct.pack("<I", 0x80000203))
        rig.sdo_write(0x1600, 0, b"\x00")
        if abort == 0x06040041:
            request_ = download_request(0x1600, 1, struct.pack("<I", 0x60650020))
        else:
            for sub in (1, 2, 3):
                rig.sdo_write(0x1600, sub, struct.pack("<I", 0x607A0020))
            request_ = download_request(0x1600, 0, b"\x03")
    response = parse_response(rig.sdo(request_))
    assert response.abort_code == abort


def test_pdo_configuration_refused_when_operational(rig: Rig) -> None:
    rig.start()
    response = parse_response(rig.sdo_write(0x1400, 1, struct.pack("<I", 0x80000203)))
    assert response.abort_code == 0x08000022


def test_sdo_controlword_and_mode_checks(rig: Rig) -> None:
    assert rig.sdo_write(0x6040, 0, struct.pack("<H", 0x06))[:1] == b"\x60"
    assert rig.drive.state is State.READY_TO_SWITCH_ON  # processed at once, no SYNC needed
    status = parse_response(rig.sdo(upload_request(0x6041, 0)))
    assert struct.unpack("<H", status.data)[0] == 0x0231
    bad_mode = parse_response(rig.sdo_write(0x6060, 0, b"\x07"))  # interpolated position
    assert bad_mode.abort_code == 0x06090030
    assert rig.drive.od.get(0x6060) == 9


def test_gains_from_eds_and_by_sdo(rig: Rig) -> None:
    g = rig.fw.gains
    assert (g.Kp, g.Ki, g.Kv_pos, g.acc_gain_s, g.current_tau_s) == (700.0, 500.0, 30.0, 0, 0)
    assert g.Ka == pytest.approx(0.887, rel=1e-7) and g.Kt == pytest.approx(0.72, rel=1e-7)
    assert g.torque_limit_Nm == pytest.approx(20.0)  # 0x6072 2000 ‰ × 0x6076 10 N m
    assert g.feedback_scale == pytest.approx(FEED_M / (2 * math.pi), rel=1e-12)
    assert g.encoder_counts == COUNTS
    assert rig.sdo_write(0x2000, 1, struct.pack("<f", 350.0))[:1] == b"\x60"
    assert rig.fw.gains.Kp == 350.0
    negative = parse_response(rig.sdo_write(0x2000, 2, struct.pack("<f", -1.0)))
    assert negative.abort_code == 0x06090032  # value too low (EDS LowLimit 0.0)
    nan = parse_response(rig.sdo_write(0x2000, 2, struct.pack("<f", float("nan"))))
    assert nan.abort_code == 0x06090030
    assert rig.fw.gains.Ki == 500.0


# ------------------------------------------------------------------ bad frames


def test_wrong_dlc_and_unknown_frames_are_ignored_and_counted(rig: Rig) -> None:
    rig.drive.od.write(0x6060, 0, 8)
    rig.start()
    rig.enable()
    target = rig.drive.od.get(0x607A)
    c = rig.drive.counters
    frames = rig.cycle((0x203, b"\x0f\x00\x10"))  # 3 bytes < 6 mapped
    assert c.rpdo_too_short == 1
    assert rig.drive.od.get(0x607A) == target
    # EMCY 0x8210, register 0x11 (generic + communication), RPDO number 1, 3 bytes received
    assert emcy_frames(frames) == [bytes.fromhex("1082110103000000")]
    rig.cycle((0x203, b"\x0f\x00"), (0x123, b"\x01"), (0x205, bytes(6)))
    assert (c.rpdo_too_short, c.unknown_cob_id) == (2, 2)
    rig.send(0x203, b"")  # empty RPDO
    rig.cnc.send(can.Message(arbitration_id=0x203, is_extended_id=False, is_remote_frame=True))
    rig.send(0x000, b"\x01")  # NMT frame of 1 byte
    rig.cnc.send(can.Message(arbitration_id=0x203, is_extended_id=True, data=bytes(6)))
    frames = rig.cycle(rig.rpdo1(0x0F, target))
    assert c.malformed == 3 and c.rpdo_too_short == 3
    # the good RPDO clears the PDO length error: EMCY "error reset", register 0
    assert emcy_frames(frames) == [bytes(8)]
    assert rig.drive.state is State.OPERATION_ENABLED


# ------------------------------------------------------------------ faults


def _velocity_of(frames: list[can.Message]) -> int:
    (tpdo2,) = [m for m in frames if m.arbitration_id == 0x283]
    return struct.unpack("<ii", tpdo2.data)[0]


def test_following_error_fault_ramps_to_standstill_and_resets(rig: Rig) -> None:
    rig.drive.od.write(0x6060, 0, 8)  # CSP, drive Kv_pos = 30 1/s (EDS)
    rig.start()
    frames = rig.enable()
    position = rig.tpdo1(frames)[1]
    # 0.1 m/s ramp: the lag v/Kv = 3.3 mm = 175 000 inc exceeds 0x6065 = 65 536 inc
    step = round(0.1 * 1e-3 / M_PER_INC)
    states, velocities, emcy = [], [], []
    for k in range(1, 200):
        frames = rig.cycle(rig.rpdo1(0x0F, position + k * step))
        status = rig.tpdo1(frames)[0]
        states.append(decode_statusword(status))
        velocities.append(_velocity_of(frames))
        emcy += emcy_frames(frames)
        if states[-1] is State.FAULT:
            break
    fault_at = states.index(State.FAULT_REACTION_ACTIVE)
    assert State.FAULT in states
    # EMCY: 0x8611 LE, register 0x21 (generic + profile), following error (I32) in bytes 3..6
    (frame,) = emcy
    assert frame[:3] == b"\x11\x86\x21" and frame[7] == 0
    following_error = struct.unpack("<i", frame[3:7])[0]
    assert 65_536 < following_error < 200_000
    assert "following error" in rig.drive.fault_log[0].message
    # The axis was accelerating towards 0.1 m/s (5 242 880 inc/s) behind the P lag when the
    # window had been exceeded for 10 ms.
    v_fault = velocities[fault_at]
    assert 0.3 * 5_242_880 < v_fault < 5_242_880
    # Fault reaction: the quick-stop ramp 0x6085 = 10 m/s² brings it down monotonically in
    # v/a (+ the one-cycle transport delay and the standstill check).
    ramp = velocities[fault_at:]
    assert all(b <= a + 2_000 for a, b in itertools.pairwise(ramp))
    expected_cycles = v_fault * M_PER_INC / 10.0 / 1e-3
    ramp_cycles = states.index(State.FAULT) - fault_at
    # + 10 cycles: standstill must persist for standstill_ms = 10 ms before Fault.
    assert expected_cycles - 1 + 10 <= ramp_cycles <= expected_cycles + 4 + 10
    assert velocities[-1] == pytest.approx(0, abs=COUNTS / 60)  # < 1 rpm
    assert rig.fw.commands[-1][0] is FirmwareMode.OFF
    # fault reset (0 -> 1 edge of bit 7) -> Switch on disabled, EMCY error reset
    frames = rig.cycle(rig.rpdo1(0x80, 0))
    frames = rig.cycle(rig.rpdo1(0x80, 0))
    assert rig.tpdo1(frames)[0] == 0x0250
    assert bytes(8) in emcy_frames(rig.frames)
    assert rig.drive.od.get(0x603F) == 0 and rig.drive.od.get(0x1001) == 0
    # re-enable with the target at the actual position, then a slow move without fault
    frames = rig.enable()
    position = rig.tpdo1(frames)[1]
    for k in range(1, 101):
        frames = rig.cycle(rig.rpdo1(0x0F, position + k * 50))  # 50 inc/ms = 50 000 inc/s
    assert rig.drive.state is State.OPERATION_ENABLED
    # The TPDO of cycle 100 carries the actual after cycle 99 (target +4950 inc), behind the
    # P loop (Kv = 30 1/s) by v/Kv·(1 − e^(−t·Kv)) = 1667·(1 − e^(−2.97)) = 1581 inc.
    lag = 50_000 / 30.0 * (1.0 - math.exp(-0.099 * 30.0))
    assert rig.tpdo1(frames)[1] == pytest.approx(position + 4950 - lag, abs=40)


def test_quick_stop_ramps_down_then_switch_on_disabled(rig: Rig) -> None:
    rig.start()  # CSV (EDS default 0x6060 = 9), RPDO1 remapped below
    rig.send(0x000, bytes((0x80, NODE)))
    rig.drive.poll(rig.t_ns)
    rig.drive.od.write(0x1400, 1, 0x80000203)
    rig.drive.od.write(0x1600, 0, 0)
    rig.drive.od.write(0x1600, 2, 0x60FF0020)
    rig.drive.od.write(0x1600, 0, 2)
    rig.drive.od.write(0x1400, 1, 0x203)
    rig.start()
    v = 5_242_880  # 0.1 m/s
    for cw in (0x06, 0x07, 0x0F):
        rig.cycle((0x203, struct.pack("<Hi", cw, 0)))
    for _ in range(80):
        rig.cycle((0x203, struct.pack("<Hi", 0x0F, v)))
    states = []
    for _ in range(40):
        frames = rig.cycle((0x203, struct.pack("<Hi", 0x02, v)))
        states.append(decode_statusword(rig.tpdo1(frames)[0]))
    assert states[1] is State.QUICK_STOP_ACTIVE
    stopped = states.index(State.SWITCH_ON_DISABLED)
    # 0.1 m/s at 10 m/s² = 10 ms of ramp, then 10 ms of persistent standstill.
    assert 19 <= stopped <= 24
    assert abs(rig.fw.omega) < 2 * math.pi / 60  # < 1 rpm
    assert rig.drive.fault_log == []


@pytest.mark.parametrize(
    ("mode", "mapping", "value", "index"),
    [
        (8, 0x607A0020, 26_214_401, 0x607A),  # beyond 0x607D.2 = 26 214 400 inc
        (9, 0x60FF0020, 60_000_000, 0x60FF),  # 57.2 rev/s > 0x6080 = 3000 rpm
        (10, 0x60710010, 2001, 0x6071),  # > 0x6072 = 2000 ‰
    ],
)
def test_out_of_range_target_faults(rig: Rig, mode: int, mapping: int, value: int,
                                    index: int) -> None:
    od = rig.drive.od
    od.write(0x6060, 0, mode)
    od.write(0x1400, 1, 0x80000203)
    od.write(0x1600, 0, 0)
    od.write(0x1600, 2, mapping)
    od.write(0x1600, 0, 2)
    od.write(0x1400, 1, 0x203)
    fmt = "<Hh" if mapping & 0xFF == 16 else "<Hi"
    rig.start()
    for cw in (0x06, 0x07, 0x0F):
        rig.cycle((0x203, struct.pack(fmt, cw, 0)))
    assert rig.drive.state is State.OPERATION_ENABLED
    frames = rig.cycle((0x203, struct.pack(fmt, 0x0F, value)))
    frames += rig.cycle((0x203, struct.pack(fmt, 0x0F, value)))
    # EMCY 0x6320 (parameter error), register 0x21, the offending object's index and sub 0
    assert emcy_frames(frames) == [b"\x20\x63\x21" + struct.pack("<HB", index, 0) + b"\x00\x00"]
    assert str(value) in rig.drive.fault_log[0].message
    assert rig.drive.state in (State.FAULT_REACTION_ACTIVE, State.FAULT)
    assert rig.fw.commands[-1][0] is not FirmwareMode.CST or value == 0


def test_torque_limit_for_too_long_faults(rig: Rig) -> None:
    rig.start()  # CSV; RPDO1 still maps 0x607A, so the velocity target stays 0
    rig.fw.load_torque_Nm = 25.0  # more than the 20 N m limit: the loop saturates
    rig.enable()
    states = []
    for _ in range(130):
        frames = rig.cycle(rig.rpdo1(0x0F, 0))
        states.append(decode_statusword(rig.tpdo1(frames)[0]))
    first = states.index(State.FAULT_REACTION_ACTIVE)
    assert 99 <= first <= 103  # 0x2001.1 = 100 ms
    assert emcy_frames(rig.frames)[0][:3] == b"\x11\x83\x03"  # 0x8311, generic + current


# ------------------------------------------------------------------ heartbeat


def test_heartbeat_frames_at_the_0x1017_period_in_sim_time(rig: Rig) -> None:
    rig.drive.od.write(0x1017, 0, 100)  # at sim time 0
    for _ in range(150):
        rig.cycle()
    rig.start()
    for _ in range(850):
        rig.cycle()
    beats = [m for m in rig.frames if m.arbitration_id == 0x703 and m.timestamp > 0]
    assert [round(m.timestamp * 1e9) for m in beats] == [k * 100_000_000 for k in range(1, 10)]
    assert [m.data[0] for m in beats] == [0x7F] + [0x05] * 8  # pre-operational, operational
    assert rig.drive.counters.heartbeats_sent == 9


def test_heartbeat_consumer_timeout_faults(rig: Rig) -> None:
    rig.drive.od.write(0x1016, 1, (0x7F << 16) | 50)  # consume node 127, 50 ms
    rig.start()
    rig.enable()
    for k in range(100):  # CNC heartbeat every 20 ms for 100 ms
        beat = [(0x77F, b"\x05")] if k % 20 == 0 else []
        rig.cycle(*beat, rig.rpdo1(0x0F, rig.drive.od.get(0x6064)))
    last_beat_ns = 80 * CYCLE_NS + (rig.t_ns - 100 * CYCLE_NS)
    assert rig.drive.state is State.OPERATION_ENABLED
    for _ in range(60):  # the CNC falls silent
        rig.cycle(rig.rpdo1(0x0F, rig.drive.od.get(0x6064)))
    (record,) = rig.drive.fault_log
    assert record.code == 0x8130 and "node 127" in record.message
    assert 50 * CYCLE_NS < record.time_ns - last_beat_ns <= 52 * CYCLE_NS
    assert emcy_frames(rig.frames) == [bytes.fromhex("3081117f00000000")]
    assert rig.drive.state is State.FAULT


# ------------------------------------------------------------------ measuring function


def test_measuring_function_chirp_and_trace(rig: Rig) -> None:
    od = rig.drive.od
    od.write(0x6060, 0, 10)  # CST, torque target mapped below is 0
    od.write(0x1400, 1, 0x80000203)
    od.write(0x1600, 0, 0)
    od.write(0x1600, 2, 0x60710010)
    od.write(0x1600, 0, 2)
    od.write(0x1400, 1, 0x203)
    rig.start()
    # starting outside Operation enabled is refused
    assert parse_response(rig.sdo_write(0x2100, 1, b"\x01")).abort_code == 0x08000022
    for cw in (0x06, 0x07, 0x0F):
        rig.cycle((0x203, struct.pack("<Hh", cw, 0)))
    for sub, fmt, value in ((3, "<B", 1), (4, "<B", 1), (5, "<f", 0.5), (6, "<f", 20.0),
                            (7, "<f", 200.0), (8, "<f", 0.05)):
        assert rig.sdo_write(0x2100, sub, struct.pack(fmt, value))[:1] == b"\x60"
    # beyond the 4 kHz Nyquist frequency of the drive tick
    assert rig.sdo_write(0x2100, 7, struct.pack("<f", 5000.0))[:1] == b"\x60"
    assert parse_response(rig.sdo_write(0x2100, 1, b"\x01")).abort_code == 0x06090030
    assert rig.sdo_write(0x2100, 7, struct.pack("<f", 200.0))[:1] == b"\x60"
    assert rig.sdo_write(0x2100, 1, b"\x01")[:1] == b"\x60"
    for _ in range(60):
        rig.cycle((0x203, struct.pack("<Hh", 0x0F, 0)))
    m = rig.drive.measurement()
    assert m.status is MeasurementStatus.FINISHED and m.n_samples == 400  # 0.05 s at 8 kHz
    assert (od.get(0x2100, 2), od.get(0x2100, 9), od.get(0x2100, 1)) == (2, 400, 0)
    assert m.point is ExcitationPoint.TORQUE and m.sweep is Sweep.LINEAR_CHIRP
    t = np.arange(400) * TICK_S
    duration = float(np.float32(0.05))  # the drive uses the REAL32 value of 0x2100.8
    expected = 0.5 * np.sin(2 * np.pi * (20.0 * t + 0.5 * (200.0 - 20.0) / duration * t**2))
    np.testing.assert_allclose(m.excitation, expected, atol=1e-12)
    np.testing.assert_allclose(chirp(t, 0.5, 20.0, 200.0, duration), expected, atol=1e-12)
    # CST target 0: the applied torque is the excitation, tick by tick
    np.testing.assert_allclose(m.signals["torque_Nm"], m.excitation, atol=1e-12)
    # the speed trace belongs to the same ticks: ω_i = ω_start + Σ_{j≤i} T_j·dt/J
    omega = m.signals["omega_m_rad_s"]
    integrated = omega[0] - m.excitation[0] * TICK_S / INERTIA
    integrated = integrated + np.cumsum(m.excitation) * TICK_S / INERTIA
    np.testing.assert_allclose(omega, integrated, rtol=0, atol=1e-9)
    assert len(rig.fw.excitations) == 50  # only during the measurement


def test_nmt_reset_node_restores_the_eds(rig: Rig) -> None:
    od = rig.drive.od
    od.write(0x1400, 1, 0x80000203)
    od.write(0x1600, 0, 0)
    assert od.get(0x1600, 0) == 0
    rig.collect()
    rig.send(0x000, bytes((0x81, NODE)))
    assert rig.drive.poll(rig.t_ns) is False
    assert [(m.arbitration_id, bytes(m.data)) for m in rig.collect()] == [(0x703, b"\x00")]
    assert od.get(0x1600, 0) == 2 and od.get(0x1400, 1) == 0x203
    assert rig.drive.nmt_state is NmtState.PRE_OPERATIONAL
    assert rig.drive.state is State.SWITCH_ON_DISABLED


def test_unsupported_mode_through_an_rpdo_faults(rig: Rig) -> None:
    # An SDO write of 0x6060 is range-checked; a mode mapped into an RPDO is checked at SYNC.
    od = rig.drive.od
    od.write(0x1400, 1, 0x80000203)
    od.write(0x1600, 0, 0)
    od.write(0x1600, 3, 0x60600008)
    od.write(0x1600, 0, 3)
    od.write(0x1400, 1, 0x203)
    rig.start()
    for cw in (0x06, 0x07, 0x0F):
        rig.cycle((0x203, struct.pack("<Hib", cw, 0, 9)))
    assert rig.drive.state is State.OPERATION_ENABLED
    frames = rig.cycle((0x203, struct.pack("<Hib", 0x0F, 0, 3)))  # profile velocity
    assert emcy_frames(frames) == [bytes.fromhex("2063216060000000")]
    assert "mode of operation 3" in rig.drive.fault_log[0].message
