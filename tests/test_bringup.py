"""CNC bring-up by SDO (cosim.cnc.bringup, canopen) against a VirtualServoDrive, then the
raw-frame cyclic exchange (cosim.cnc.cyclic) in lockstep."""

from __future__ import annotations

import itertools
import math
import time

import can
import numpy as np
import pytest

from cosim.cnc.bringup import SdoSession, bring_up, bringup_writes, read_sdo, write_sdo
from cosim.cnc.cyclic import CyclicAxis, sync_frame
from cosim.cnc.drive_config import DriveConfig, interpolation_period
from cosim.errors import CommissioningError, ScenarioError
from drivers.bus import open_bus
from drivers.busload import PeriodicFrame, bus_load_percent
from drivers.cia402 import OperationMode, State
from drivers.firmware_api import (
    TRACE_SIGNALS,
    Actuals,
    ExcitationPoint,
    FirmwareChannel,
    FirmwareGains,
    FirmwareMode,
)
from drivers.nmt import NmtState
from drivers.sdo import ResponseKind
from drivers.virtual_drive import VirtualServoDrive

NODE = 5
CYCLE_S = 1e-3


class IdealFollower(FirmwareChannel):
    """A firmware whose axis follows the command ideally, one bus cycle at a time."""

    ticks_per_cycle = 8

    def __init__(self) -> None:
        self.gains = FirmwareGains()
        self.mode = FirmwareMode.OFF
        self.target = (0.0, 0.0, 0.0)
        self.theta = 0.0
        self.omega = 0.0

    def set_gains(self, gains: FirmwareGains) -> None:
        self.gains = gains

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
        self.target = (position_target, velocity_target + velocity_offset, torque_target_Nm)

    def set_excitation(self, point: ExcitationPoint, samples: np.ndarray) -> None:
        pass

    @property
    def actual(self) -> Actuals:
        s = self.gains.feedback_scale
        return Actuals(theta_m_rad=self.theta, omega_m_rad_s=self.omega,
                       x_load_m=self.theta * s, x_scale_m=self.theta * s)

    @property
    def trace(self) -> np.ndarray:
        return np.zeros((len(TRACE_SIGNALS), 8))

    def step_cycle(self) -> None:
        s = self.gains.feedback_scale
        if self.mode is FirmwareMode.CSV:
            self.omega = self.target[1] / s
        elif self.mode is FirmwareMode.CSP:
            self.omega = (self.target[0] / s - self.theta) / CYCLE_S
        else:
            self.omega = 0.0
        self.theta += self.omega * CYCLE_S


_channels = itertools.count()


class Machine:
    """A CNC bus and one drive on a fresh virtual channel."""

    def __init__(self, node: int = NODE) -> None:
        channel = f"bringup-{next(_channels)}-{time.monotonic_ns()}"
        self.cnc = open_bus(f"virtual:{channel}", preserve_timestamps=True)
        self.fw = IdealFollower()
        self.drive = VirtualServoDrive(
            open_bus(f"virtual:{channel}", preserve_timestamps=True), node, self.fw
        )
        self.t_ns = 0

    def close(self) -> None:
        self.cnc.shutdown()
        self.drive.bus.shutdown()

    def cycle(self, axis: CyclicAxis, frames: list[can.Message]) -> None:
        """One lockstep bus cycle: RPDO(s), SYNC, drive, plant, TPDOs back to the CNC."""
        t_s = self.t_ns * 1e-9
        for msg in frames:
            msg.timestamp = t_s
            self.cnc.send(msg)
        self.cnc.send(sync_frame(timestamp_s=t_s))
        assert self.drive.poll(self.t_ns)
        self.fw.step_cycle()
        self.t_ns += 1_000_000
        self.drive.after_cycle(self.t_ns)
        while (msg := self.cnc.recv(0.0)) is not None:
            axis.on_frame(msg)


@pytest.fixture
def machine():
    m = Machine()
    yield m
    m.close()


def _enable(machine: Machine, axis: CyclicAxis, max_cycles: int = 8) -> int:
    for n in range(max_cycles):
        if axis.enabled:
            return n
        machine.cycle(axis, [axis.rpdo_frame(axis.next_controlword(), axis.hold_target())])
    raise AssertionError(f"not enabled after {max_cycles} cycles: {axis.actual.state}")


def test_bring_up_then_lockstep_reaches_operation_enabled(machine: Machine) -> None:
    gains = FirmwareGains(Kp=350.0, Ki=250.0, Kv_pos=40.0, torque_limit_Nm=14.0,
                          feedback_scale=0.010 / (2 * math.pi), encoder_counts=1 << 17)
    config = DriveConfig(
        node_id=NODE, mode=OperationMode.CSP, feed_constant_m_per_rev=0.010,
        encoder_counts_per_rev=1 << 17, scale_resolution_m=5e-9, rated_torque_Nm=7.0,
        heartbeat_ms=50, gains=gains, heartbeat_consumer_ms=200,
    )
    with machine.drive.serving():
        report = bring_up(machine.cnc, config, timeout_s=1.0)
    assert report.device_type == 0x00020192 and report.product_code == 0x402
    assert report.supported_modes == (OperationMode.CSP, OperationMode.CSV, OperationMode.CST)
    assert report.mode_display == 8
    assert report.writes == bringup_writes(config)
    assert report.read_back[(0x1600, 2)] == 0x607A0020  # CSP target in RPDO1
    assert machine.drive.nmt_state is NmtState.OPERATIONAL
    od = machine.drive.od
    assert (od.get(0x608F, 1), od.get(0x2200, 1), od.get(0x2200, 2), od.get(0x6076)) == (
        1 << 17, 5, 10_000_000, 7000)
    assert od.get(0x6072) == 2000  # 14 N m of 7 N m
    assert od.get(0x1016, 1) == (0x7F << 16) | 200
    g = machine.fw.gains
    assert (g.Kp, g.Ki, g.Kv_pos, g.encoder_counts) == (350.0, 250.0, 40.0, 1 << 17)
    assert g.torque_limit_Nm == pytest.approx(14.0)
    assert g.feedback_scale == pytest.approx(0.010 / (2 * math.pi))

    axis = CyclicAxis(config)
    cycles = _enable(machine, axis)
    # 1 cycle for the first statusword, then 2 per command (0x06, 0x07, 0x0F): the drive takes
    # a controlword at SYNC n and reports the new state in its TPDO at SYNC n + 1.
    assert cycles == 7
    assert machine.drive.state is State.OPERATION_ENABLED
    assert axis.actual.statusword == 0x1237
    # a 2 mm move in CSP arrives in SI units in the TPDOs
    start = axis.actual.position_m
    for k in range(1, 201):
        machine.cycle(axis, [axis.rpdo_frame(0x0F, start + 0.002 * k / 200)])
    machine.cycle(axis, [axis.rpdo_frame(0x0F, start + 0.002)])
    # within the target rounding and the encoder floor: 2 increments of 76 nm
    assert axis.actual.position_m == pytest.approx(start + 0.002, abs=2 * config.m_per_inc)
    assert axis.actual.scale_position_m == pytest.approx(start + 0.002, abs=2 * config.m_per_inc)
    assert machine.drive.fault_log == []
    assert axis.nmt_state is NmtState.OPERATIONAL  # from the 50 ms heartbeats


def test_bad_object_write_names_index_and_abort_code(machine: Machine) -> None:
    with machine.drive.serving():
        with pytest.raises(CommissioningError) as info:
            write_sdo(machine.cnc, NODE, 0x6041, 0, 0x0F, timeout_s=1.0)
        assert "0x6041:00" in str(info.value) and "0x06010002" in str(info.value)
        assert info.value.abort_code == 0x06010002  # type: ignore[attr-defined]
        with pytest.raises(CommissioningError, match="0x6099:00.*0x06020000"):
            write_sdo(machine.cnc, NODE, 0x6099, 0, 1, data_type=7, timeout_s=1.0)
        with pytest.raises(CommissioningError, match="0x6099.*not in servo_drive.eds"):
            write_sdo(machine.cnc, NODE, 0x6099, 0, 1, timeout_s=1.0)
        with pytest.raises(CommissioningError, match="nan"):
            write_sdo(machine.cnc, NODE, 0x2000, 1, float("nan"), timeout_s=1.0)
        # segmented upload through canopen
        assert read_sdo(machine.cnc, NODE, 0x1008, 0) == "FeedDrive virtual CiA 402 servo drive"


def test_bring_up_refused_cycle_names_object_and_code(machine: Machine) -> None:
    config = DriveConfig(node_id=NODE, cycle_us=2000)  # the drive is stepped at 1 ms
    with machine.drive.serving(), pytest.raises(CommissioningError) as info:
        bring_up(machine.cnc, config, timeout_s=1.0)
    message = str(info.value)
    assert "0x1006:00 = 2000" in message and "0x06090030" in message
    assert machine.drive.nmt_state is NmtState.PRE_OPERATIONAL  # not started


def test_bring_up_without_a_drive_times_out() -> None:
    bus = open_bus(f"virtual:lonely-{time.monotonic_ns()}")
    try:
        t0 = time.perf_counter()
        with pytest.raises(CommissioningError, match="no valid SDO answer within 0.05 s"):
            bring_up(bus, DriveConfig(node_id=NODE), timeout_s=0.05)
        assert time.perf_counter() - t0 < 1.0
        # the bus stays usable after the session
        bus.send(can.Message(arbitration_id=0x080, is_extended_id=False))
    finally:
        bus.shutdown()


def test_nan_target_is_refused_and_the_axis_stops(machine: Machine) -> None:
    config = DriveConfig(node_id=NODE, mode=OperationMode.CSV)
    with machine.drive.serving():
        bring_up(machine.cnc, config, timeout_s=1.0)
    axis = CyclicAxis(config)
    _enable(machine, axis)
    for _ in range(50):
        machine.cycle(axis, [axis.rpdo_frame(0x0F, 0.05)])  # 50 mm/s
    assert axis.actual.velocity_m_s == pytest.approx(0.05, rel=1e-3)
    with pytest.raises(CommissioningError, match=r"CSV target nan is not a finite number"):
        axis.rpdo_frame(0x0F, float("nan"))
    assert axis.quick_stop_latched is not None
    machine.cycle(axis, [axis.quick_stop_frame()])
    states = []
    for _ in range(15):
        frame = axis.rpdo_frame(0x0F, 0.05)  # the CNC keeps asking; the latch wins
        assert frame.data[:2] == b"\x02\x00"
        machine.cycle(axis, [frame])
        states.append(axis.actual.state)
    assert State.QUICK_STOP_ACTIVE in states
    assert states[-1] is State.SWITCH_ON_DISABLED  # 0x605A = 2: ramp, then disabled
    assert axis.actual.velocity_m_s == pytest.approx(0.0, abs=1e-9)
    with pytest.raises(CommissioningError, match="inf"):
        CyclicAxis(config).rpdo_frame(0x0F, float("inf"))


def test_lockstep_sdo_changes_a_gain_mid_run(machine: Machine) -> None:
    config = DriveConfig(node_id=NODE)
    with machine.drive.serving():
        bring_up(machine.cnc, config, timeout_s=1.0)
    axis = CyclicAxis(config)
    _enable(machine, axis)
    frames = [axis.rpdo_frame(0x0F, 0.0), axis.sdo_write_frame(0x2000, 1, 123.5)]
    machine.cycle(axis, frames)
    assert machine.fw.gains.Kp == 123.5
    (answer,) = axis.sdo_responses
    assert answer.kind is ResponseKind.DOWNLOAD and (answer.index, answer.subindex) == (0x2000, 1)
    machine.cycle(axis, [axis.rpdo_frame(0x0F, 0.0), axis.sdo_write_frame(0x6041, 0, 1)])
    assert axis.sdo_responses[-1].abort_code == 0x06010002
    with pytest.raises(CommissioningError, match="0x1008"):
        axis.sdo_write_frame(0x1008, 0, "long name")


def test_sdo_session_reuses_one_notifier(machine: Machine) -> None:
    with machine.drive.serving(), SdoSession(machine.cnc, NODE, timeout_s=1.0) as sdo:
        sdo.write(0x6065, 0, 1000)
        assert sdo.read(0x6065, 0) == 1000
        assert sdo.read(0x2000, 3) == pytest.approx(0.887, rel=1e-7)
        assert sdo.transfers == 3


# ------------------------------------------------------------------ DriveConfig


def test_drive_config_defaults_come_from_the_eds() -> None:
    csv = DriveConfig(node_id=NODE)
    assert csv.rpdos == (((0x6040, 0, 16), (0x60FF, 0, 32)),)
    assert (csv.rpdo_numbers, csv.rpdo_cob_ids) == ((2,), (0x300 + NODE,))  # its own RPDO
    assert csv.tpdos == (
        ((0x6041, 0, 16), (0x6064, 0, 32), (0x6077, 0, 16)),
        ((0x606C, 0, 32), (0x60E4, 1, 32)),
    )
    csp = DriveConfig(node_id=NODE, mode=OperationMode.CSP)
    assert csp.rpdos[0][1] == (0x607A, 0, 32) and csp.rpdo_numbers == (1,)
    cst = DriveConfig(node_id=NODE, mode=OperationMode.CST)
    assert cst.rpdos[0][1] == (0x6071, 0, 16) and cst.rpdo_numbers == (3,)
    assert csv.following_error_window_inc == 65_536  # 1.25 mm at 20 mm / 2^20 inc
    assert interpolation_period(1000) == (1, -3)
    assert interpolation_period(500) == (5, -4)
    assert interpolation_period(125) == (125, -6)


def test_bringup_writes_follow_the_cia301_pdo_procedure() -> None:
    writes = bringup_writes(DriveConfig(node_id=NODE))
    assert (writes[0].index, writes[0].value) == (0x1400, 0x80000205)  # CSP's RPDO1: off
    rpdo2 = [(w.index, w.subindex, w.value) for w in writes[1:8]]
    assert rpdo2 == [
        (0x1401, 1, 0x80000305),  # disable
        (0x1401, 2, 1),  # synchronous, every SYNC
        (0x1601, 0, 0),  # clear the count
        (0x1601, 1, 0x60400010),
        (0x1601, 2, 0x60FF0020),
        (0x1601, 0, 2),  # set the count
        (0x1401, 1, 0x305),  # enable
    ]
    assert [(w.index, w.value) for w in writes[8:10]] == [
        (0x1402, 0x80000405), (0x1403, 0x80000505),
    ]


def test_every_mode_of_the_run_gets_its_own_rpdo() -> None:
    """CST with CSV to come: RPDO2 (CSV) and RPDO3 (CST) both configured and enabled at
    their own COB-IDs; the switch to CSV keeps the layout and writes only 0x6060."""
    cst = DriveConfig(node_id=NODE, mode=OperationMode.CST, modes=(OperationMode.CSV,))
    assert (cst.rpdo_numbers, cst.rpdo_cob_ids) == ((2, 3), (0x305, 0x405))
    assert cst.rpdos == (((0x6040, 0, 16), (0x60FF, 0, 32)), ((0x6040, 0, 16), (0x6071, 0, 16)))
    assert cst.rpdo_modes == ((OperationMode.CSV,), (OperationMode.CST,))
    assert cst.run_modes == (OperationMode.CSV, OperationMode.CST) and not cst.unmapped_modes
    writes = [(w.index, w.subindex, w.value) for w in bringup_writes(cst)]
    assert writes[:15] == [
        (0x1400, 1, 0x80000205),
        (0x1401, 1, 0x80000305), (0x1401, 2, 1), (0x1601, 0, 0), (0x1601, 1, 0x60400010),
        (0x1601, 2, 0x60FF0020), (0x1601, 0, 2), (0x1401, 1, 0x305),
        (0x1402, 1, 0x80000405), (0x1402, 2, 1), (0x1602, 0, 0), (0x1602, 1, 0x60400010),
        (0x1602, 2, 0x60710010), (0x1602, 0, 2), (0x1402, 1, 0x405),
    ]
    csv = cst.for_mode(OperationMode.CSV)
    assert csv.mode is OperationMode.CSV and csv.pdo_layout == cst.pdo_layout
    assert [w for w in bringup_writes(csv) if w.index != 0x6060] == [
        w for w in bringup_writes(cst) if w.index != 0x6060]
    # the bus budget counts the RPDO the CNC sends: CST's 4 bytes, then CSV's 6
    def rpdos(config: DriveConfig) -> list[tuple[str, int]]:
        return [(f.name, f.n_bytes) for f in config.periodic_frames("x") if ".RPDO" in f.name]

    assert rpdos(cst) == [("x.RPDO3", 4)] and rpdos(csv) == [("x.RPDO2", 6)]


@pytest.mark.parametrize(
    ("kwargs", "named"),
    [
        ({"node_id": 0}, "node_id=0"),
        ({"mode": OperationMode.PROFILE_VELOCITY}, "PROFILE_VELOCITY"),
        ({"cycle_us": 1100}, "cycle_us=1100"),
        ({"cycle_us": 300_000}, "cycle_us=300000"),
        ({"heartbeat_ms": 70_000}, "heartbeat_ms=70000"),
        ({"rpdo": (((0x60FF, 0, 32),),)}, "0x6040"),
        ({"tpdo": (((0x6064, 0, 32),),)}, "0x6041"),
        ({"tpdo": (((0x6041, 0, 16), (0x6064, 0, 32), (0x6065, 0, 32)),)}, "0x6065:00"),
        ({"rpdo": (((0x6040, 0, 32), (0x60FF, 0, 32)),)}, "0x6040:00"),
        ({"rpdo": (((0x6040, 0, 16), (0x60FF, 0, 32), (0x607A, 0, 32)),)}, "80 bits exceed 64"),
        ({"feed_constant_m_per_rev": 1e-10}, "feed_constant_m_per_rev"),
        ({"scale_resolution_m": float("nan")}, "scale_resolution_m=nan"),
        ({"gains": FirmwareGains(feedback_scale=1.0)}, "gains.feedback_scale=1.0"),
        ({"gains": FirmwareGains(Kp=float("inf"))}, "gains.Kp=inf"),
        ({"cnc_node_id": NODE}, "cnc_node_id"),
    ],
)
def test_drive_config_validation_names_the_field(kwargs: dict, named: str) -> None:
    args = {"node_id": NODE, **kwargs}
    with pytest.raises(ScenarioError) as info:
        DriveConfig(**args)
    assert named in str(info.value)


def test_extra_rpdo_objects_are_sent_in_drive_units() -> None:
    rpdo = (((0x6040, 0, 16), (0x607A, 0, 32), (0x60B2, 0, 16)),)  # + torque offset, ‰
    axis = CyclicAxis(DriveConfig(node_id=NODE, mode=OperationMode.CSP, rpdo=rpdo))
    axis.set_rpdo_object(0x60B2, 0, -2)
    assert axis.rpdo_frame(0x0F, 0.0).data == bytes.fromhex("0f00 00000000 feff")
    with pytest.raises(CommissioningError, match="0x60B1:00 is not in the RPDO"):
        axis.set_rpdo_object(0x60B1, 0, 1)
    with pytest.raises(CommissioningError, match="0x6040"):
        axis.set_rpdo_object(0x6040, 0, 1)
    with pytest.raises(CommissioningError, match="40000"):
        axis.set_rpdo_object(0x60B2, 0, 40_000)


def test_bus_load_of_configured_axes() -> None:
    sync = PeriodicFrame("SYNC", 0, 1e-3)
    x = DriveConfig(node_id=1).periodic_frames("X")
    assert [f.n_bytes for f in x] == [6, 8, 8]
    assert bus_load_percent([sync, *x], 1_000_000) == pytest.approx(44.0)


# ------------------------------------------------------------------ the EDS


def test_eds_parses_with_canopen_and_agrees_with_the_drive_parser() -> None:
    import canopen

    from drivers.od import SERVO_DRIVE_EDS, ObjectDictionary

    theirs = canopen.objectdictionary.import_od(str(SERVO_DRIVE_EDS), NODE)
    ours = ObjectDictionary.from_eds(SERVO_DRIVE_EDS, NODE)
    required = [
        0x1000, 0x1001, 0x1005, 0x1006, 0x1014, 0x1016, 0x1017, 0x1018,
        *range(0x1400, 0x1404), *range(0x1600, 0x1604), *range(0x1800, 0x1804),
        *range(0x1A00, 0x1A04), 0x603F, 0x6040, 0x6041, 0x605A, 0x6060, 0x6061, 0x6064,
        0x6065, 0x6066, 0x606C, 0x6071, 0x6072, 0x6076, 0x6077, 0x607A, 0x607D, 0x6080,
        0x6085, 0x608F, 0x60B1, 0x60B2, 0x60C2, 0x60E4, 0x60F4, 0x60FF, 0x6502,
        0x2000, 0x2001, 0x2100, 0x2200,
    ]
    for index in required:
        assert index in theirs, f"0x{index:04X} missing"
    compared = 0
    for entry in ours:
        var = theirs.get_variable(entry.index, entry.subindex)
        assert var is not None, entry.where()
        assert var.data_type == entry.data_type, entry.where()
        assert var.access_type == entry.access, entry.where()
        assert var.pdo_mappable == entry.pdo_mappable, entry.where()
        if isinstance(entry.default, float):
            assert var.default == pytest.approx(entry.default, rel=1e-7), entry.where()
        else:
            assert var.default == entry.default, entry.where()
        compared += 1
    assert compared > 150
    # PDO mapping is writable (CiA 301), the RPDO1/TPDO1 COB-IDs follow the node-ID
    assert theirs[0x1600][1].access_type == "rw" and theirs[0x1A00][0].access_type == "rw"
    assert theirs[0x1400][1].default == 0x200 + NODE and theirs[0x1800][1].default == 0x180 + NODE
    assert theirs[0x6502].default == 0x380  # CSP, CSV, CST
    assert theirs[0x60C2][2].default == -3 and theirs[0x60E4][1].pdo_mappable
