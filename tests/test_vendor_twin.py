"""The virtual drive wearing a vendor's EDS: the twin of a real drive.

The vendor files are in ``tests/data/eds`` (``SOURCES.md`` there). A drive that wears one
takes its object dictionary, modes, PDOs and identity from the file, and what the file lacks
(gains, feed, encoder increments without 0x608F, rated torque without 0x6076) from a
:class:`drivers.unit_scaling.DriveTwin`, the machine file's data. Frames are golden bytes,
written out literally (``COB-ID data``, hex) and never recomputed by the code under test.
"""

from __future__ import annotations

import itertools
import math
import re
import struct
import time
import warnings
from collections.abc import Callable
from fractions import Fraction
from pathlib import Path

import can
import numpy as np
import pytest

from cosim.errors import ScenarioError
from drivers.bus import open_bus
from drivers.cia402 import State
from drivers.errors import EdsWarning
from drivers.firmware_api import (
    TRACE_SIGNALS,
    Actuals,
    ExcitationPoint,
    FirmwareChannel,
    FirmwareGains,
    FirmwareMode,
)
from drivers.od import ObjectDictionary, ValueRangeError
from drivers.sdo import download_request, upload_request
from drivers.unit_scaling import DriveTwin, DriveUnits, UnitsError
from drivers.virtual_drive import OwnObjectsError, VirtualServoDrive, own_object_mismatches

pytestmark = pytest.mark.filterwarnings("ignore::drivers.errors.EdsWarning")

DATA = Path(__file__).parent / "data" / "eds"
TECHNOSOFT = DATA / "technosoft_iPOS.eds"
FAULHABER = DATA / "faulhaber_MCDC_605.3150.68-B-EK-2-60.eds"
YIYOU = DATA / "yiyou_EuServo_V1.4.dcfgen.eds"
NODE = 5
CYCLE_NS = 1_000_000
#: The machine file's drive: 2^16 increments per revolution (not the shipped 2^20), the
#: ballscrew's 20 mm pitch, a 100 nm scale, 5 N m rated torque.
COUNTS = 1 << 16
FEED_M = 0.020
UNITS = DriveUnits(counts_per_rev=COUNTS, feed_m_per_rev=FEED_M, scale_resolution_m=1e-7,
                   rated_torque_Nm=5.0)
GAINS = FirmwareGains(Kp=350.0, Ki=250.0, torque_limit_Nm=7.5, Kv_pos=30.0)
TWIN = DriveTwin(UNITS, GAINS, quick_stop_decel_m_s2=5.0)

_channels = itertools.count()


def frame_text(msg: can.Message) -> str:
    return f"{msg.arbitration_id:03X} {bytes(msg.data).hex(' ').upper()}".strip()


class SettableFirmware(FirmwareChannel):
    """A firmware that moves nothing; it keeps the gains it was given."""

    ticks_per_cycle = 8

    def __init__(self) -> None:
        self.values = Actuals()
        self.gains = FirmwareGains()

    def set_gains(self, gains: FirmwareGains) -> None:
        self.gains = gains

    def set_command(self, mode: FirmwareMode, *args: float, **kwargs: float) -> None:
        pass

    def set_excitation(self, point: ExcitationPoint, samples: np.ndarray) -> None:
        pass

    @property
    def actual(self) -> Actuals:
        return self.values

    @property
    def trace(self) -> np.ndarray:
        return np.zeros((len(TRACE_SIGNALS), 8))


class Rig:
    """A raw python-can controller and one virtual drive on a private virtual channel."""

    def __init__(self, eds: Path, firmware: FirmwareChannel | None = None,
                 twin: DriveTwin = TWIN) -> None:
        channel = f"twin-{next(_channels)}-{time.monotonic_ns()}"
        self.cnc = open_bus(f"virtual:{channel}", preserve_timestamps=True)
        self.fw = firmware if firmware is not None else SettableFirmware()
        self.drive = VirtualServoDrive(open_bus(f"virtual:{channel}", preserve_timestamps=True),
                                       NODE, self.fw, eds_path=eds, twin=twin)
        self.t_ns = 0

    def close(self) -> None:
        self.cnc.shutdown()
        self.drive.bus.shutdown()

    def send(self, cob_id: int, data: bytes) -> None:
        self.cnc.send(can.Message(arbitration_id=cob_id, is_extended_id=False, data=data))

    def collect(self) -> list[can.Message]:
        got = []
        while (msg := self.cnc.recv(0.0)) is not None:
            got.append(msg)
        return got

    def sdo(self, request: bytes) -> str:
        """One SDO exchange; the answer as golden text."""
        self.send(0x600 + NODE, request)
        assert self.drive.poll(self.t_ns) is False
        (answer,) = [m for m in self.collect() if m.arbitration_id == 0x580 + NODE]
        return frame_text(answer)

    def start(self) -> None:
        self.send(0x000, bytes((0x01, NODE)))
        assert self.drive.poll(self.t_ns) is False

    def cycle(self, *frames: tuple[int, bytes], step: Callable[[], None] | None = None
              ) -> list[can.Message]:
        """Frames, SYNC, drive poll, plant step (``step()``), after_cycle."""
        for cob_id, data in frames:
            self.send(cob_id, data)
        self.send(0x080, b"")
        assert self.drive.poll(self.t_ns) is True
        if step is not None:
            step()
        self.t_ns += CYCLE_NS
        self.drive.after_cycle(self.t_ns)
        return self.collect()


@pytest.fixture
def rig_of():
    rigs: list[Rig] = []

    def make(eds: Path, **kwargs: object) -> Rig:
        rigs.append(Rig(eds, **kwargs))  # type: ignore[arg-type]
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


def edited_copy(src: Path, dst: Path, edit) -> Path:
    """A copy of ``src`` with its text passed through ``edit`` (CRLF line ends kept)."""
    text = src.read_bytes().decode("ascii")
    dst.write_bytes(edit(text).encode("ascii"))
    return dst


# ------------------------------------------------------------------ identity and modes


@pytest.mark.parametrize(("eds", "vendor_answer", "modes_answer"), [
    # 0x1018:01 vendor ID 0x000001A3; 0x6502 = 0x001F0065: PP, PV, HM, IP + vendor bits
    (TECHNOSOFT, "585 43 18 10 01 A3 01 00 00", "585 43 02 65 00 65 00 1F 00"),
    # 0x1018:01 = 327 = 0x147; 0x6502 = 0x25: PP, PV, HM
    (FAULHABER, "585 43 18 10 01 47 01 00 00", "585 43 02 65 00 25 00 00 00"),
    # no vendor ID in the file (unset: 0); 0x6502 = 0x3CD: PP, PV, TQ, IP, CSP, CSV, CST
    (YIYOU, "585 43 18 10 01 00 00 00 00", "585 43 02 65 00 CD 03 00 00"),
])
def test_boots_and_answers_with_the_files_identity_and_modes(
    rig_of, eds: Path, vendor_answer: str, modes_answer: str
) -> None:
    rig = rig_of(eds)
    assert [frame_text(m) for m in rig.collect()] == ["705 00"]  # boot-up
    assert not rig.drive.own_objects
    assert rig.sdo(upload_request(0x1018, 1)) == vendor_answer
    assert rig.sdo(upload_request(0x6502, 0)) == modes_answer
    # the bytes are the file's DefaultValue
    od = ObjectDictionary.from_eds(eds, NODE)
    for answer, key in ((vendor_answer, (0x1018, 1)), (modes_answer, (0x6502, 0))):
        data = bytes.fromhex(answer[4:])[4:]
        assert struct.unpack("<I", data)[0] == od.get(*key)


def test_refuses_what_the_vendor_drive_refuses(rig_of) -> None:
    rig = rig_of(YIYOU)
    # 0x60C2:02 interpolation time index is read-only in the file: write to a read-only
    # object, abort 0x06010002
    assert rig.sdo(download_request(0x60C2, 2, b"\xfd")) == "585 80 C2 60 02 02 00 01 06"
    # 0x6072 max torque HighLimit 1000 ‰: value too high, 0x06090031
    assert rig.sdo(download_request(0x6072, 0, struct.pack("<h", 1001))) == \
        "585 80 72 60 00 31 00 09 06"
    # no 0x6076 and none of our manufacturer objects: object does not exist, 0x06020000
    assert rig.sdo(upload_request(0x6076, 0)) == "585 80 76 60 00 00 00 02 06"
    assert rig.sdo(upload_request(0x2200, 1)) == "585 80 00 22 01 00 00 02 06"
    assert rig.sdo(upload_request(0x2100, 1)) == "585 80 00 21 01 00 00 02 06"
    assert rig.drive.od.get(0x60C2, 2) == -3


def test_a_vendor_object_at_one_of_our_indices_is_left_alone(rig_of) -> None:
    """Technosoft's 0x2000 is its manufacturer error register (ro): not our gains."""
    rig = rig_of(TECHNOSOFT)
    assert rig.sdo(download_request(0x2000, 0, b"\x01\x00")) == "585 80 00 20 00 02 00 01 06"
    assert rig.sdo(upload_request(0x2000, 0)) == "585 4B 00 20 00 00 00 00 00"
    with pytest.raises(Exception, match="no measuring function"):
        rig.drive.measurement()


def test_csv_refused_where_the_file_lacks_it_and_accepted_where_it_has_it(rig_of) -> None:
    technosoft = rig_of(TECHNOSOFT)
    # 0x6060 = 9 (CSV) is not in Technosoft's 0x6502: value range exceeded, 0x06090030
    assert technosoft.sdo(download_request(0x6060, 0, b"\x09")) == "585 80 60 60 00 30 00 09 06"
    yiyou = rig_of(YIYOU)
    assert yiyou.sdo(download_request(0x6060, 0, b"\x09")) == "585 60 60 60 00 00 00 00 00"
    assert yiyou.sdo(upload_request(0x6061, 0)) == "585 4F 61 60 00 09 00 00 00"
    # a mode the file has but the firmware does not run is accepted (profile position)
    assert yiyou.sdo(download_request(0x6060, 0, b"\x01")) == "585 60 60 60 00 00 00 00 00"


def test_mode_in_the_file_but_not_in_the_firmware_faults_when_enabled(rig_of) -> None:
    rig = rig_of(YIYOU)
    rig.start()
    for cw in (0x06, 0x07, 0x0F):  # default RPDO1: 0x6040, 0x60FF, 0x6060 = 1 (PP)
        rig.cycle((0x205, struct.pack("<Hib", cw, 0, 1)))
    assert rig.drive.state in (State.FAULT_REACTION_ACTIVE, State.FAULT)
    assert re.search(r"mode of operation 1 \(0x6060\): PROFILE_POSITION is in 0x6502",
                     rig.drive.fault_log[0].message)


# ------------------------------------------------------------------ PDOs


def test_default_mapping_is_the_files(rig_of) -> None:
    rig = rig_of(YIYOU)
    rig.collect()
    assert rig.drive.pdos.rpdo_numbers == (1, 2, 3, 4)
    rig.start()
    frames = [frame_text(m) for m in rig.cycle()]
    # TPDO1 0x6041 statusword 0x0250 (switch on disabled), 0x6061 = 1 (the file's mode),
    # 0x6077 torque 0; TPDO2 0x6064, 0x606C: the COB-IDs 0x40000185 / 0x40000285 of the file
    assert frames == ["185 50 02 01 00 00", "285 00 00 00 00 00 00 00 00"]
    # transmission type 0 (synchronous acyclic): nothing changed, nothing sent
    assert rig.cycle() == []
    rig.sdo(download_request(0x6060, 0, b"\x09"))
    assert [frame_text(m) for m in rig.cycle()] == ["185 50 02 09 00 00"]


def test_fixed_mapping_refuses_a_mapping_write(rig_of, tmp_path: Path) -> None:
    """CiA 301: a static mapping's parameter is read-only, so the write is an attempt to
    write a read-only object (abort 0x06010002)."""

    def fix_tpdo1(text: str) -> str:
        return re.sub(r"(\[1A00sub[0-8]\]\r\n(?:[^\[]*?\r\n)*?)AccessType=RW", r"\1AccessType=RO",
                      text, flags=re.IGNORECASE)

    eds = edited_copy(YIYOU, tmp_path / "fixed.eds", fix_tpdo1)
    assert not ObjectDictionary.from_eds(eds).entry(0x1A00, 0).writable
    rig = rig_of(eds)
    rig.collect()
    assert rig.sdo(download_request(0x1800, 1, struct.pack("<I", 0xC0000185))) == \
        "585 60 00 18 01 00 00 00 00"  # the PDO may be switched off
    assert rig.sdo(download_request(0x1A00, 0, b"\x00")) == "585 80 00 1A 00 02 00 01 06"
    assert rig.sdo(download_request(0x1A00, 1, struct.pack("<I", 0x60640020))) == \
        "585 80 00 1A 01 02 00 01 06"
    assert rig.drive.od.get(0x1A00, 0) == 3  # the file's mapping stays


def test_a_three_pdo_drive_has_no_fourth(rig_of, tmp_path: Path) -> None:
    def drop_fourth(text: str) -> str:
        return re.sub(r"\[(1403|1603|1803|1A03)(sub[0-9A-F]+)?\]\r\n(?:[^\[]*)", "", text,
                      flags=re.IGNORECASE)

    eds = edited_copy(YIYOU, tmp_path / "three.eds", drop_fourth)
    rig = rig_of(eds)
    assert rig.drive.pdos.rpdo_numbers == (1, 2, 3) == rig.drive.pdos.tpdo_numbers
    assert rig.sdo(upload_request(0x1403, 1)) == "585 80 03 14 01 00 00 02 06"
    assert rig.sdo(download_request(0x1A03, 0, b"\x00")) == "585 80 03 1A 00 00 00 02 06"


# ------------------------------------------------------------------ units and gains


def test_the_firmware_gets_the_twins_gains_and_units(rig_of) -> None:
    yiyou = rig_of(YIYOU)
    g = yiyou.fw.gains
    assert (g.Kp, g.Ki, g.Kv_pos, g.encoder_counts) == (350.0, 250.0, 30.0, COUNTS)
    assert g.feedback_scale == pytest.approx(FEED_M / (2 * math.pi), rel=1e-15)
    assert g.torque_limit_Nm == pytest.approx(5.0)  # the file's 0x6072 1000 ‰ × 5 N m
    assert yiyou.drive.units.units == UNITS
    technosoft = rig_of(TECHNOSOFT)
    assert technosoft.fw.gains.torque_limit_Nm == 7.5  # no 0x6072: the twin's limit


def test_read_only_encoder_resolution_reports_the_twins_encoder(rig_of) -> None:
    """Faulhaber's 0x608F is read-only: the twin's encoder is the machine file's, and its
    default factor group (feed 2048 per shaft revolution, gear 1:1) makes the position unit
    1/2048 revolution."""
    rig = rig_of(FAULHABER)
    assert rig.sdo(upload_request(0x608F, 1)) == "585 43 8F 60 01 00 00 01 00"  # 65 536
    units = rig.drive.units.units
    assert units.counts_per_rev == COUNTS and units.position_per_rev == 2048
    assert units.position_of_inc(COUNTS // 2) == 1024
    assert units.m_per_position_unit == pytest.approx(FEED_M / 2048)


def test_unit_rules() -> None:
    """DriveUnits.from_values: the pure arithmetic the drive and the CNC share."""
    fallback = UNITS
    assert DriveUnits.from_values({}, fallback) == fallback
    units = DriveUnits.from_values(
        {(0x608F, 1): 4096, (0x608F, 2): 1, (0x6091, 1): 5, (0x6091, 2): 1,
         (0x6092, 1): 10_000, (0x6092, 2): 1, (0x6076, 0): 2500}, fallback)
    # 5 motor revolutions per shaft revolution, 10 000 µm per shaft revolution
    assert units.counts_per_rev == 4096 and units.position_per_rev == Fraction(2000)
    assert units.rated_torque_Nm == 2.5 and units.feed_m_per_rev == FEED_M
    assert units.position_of_inc(4096) == 2000 and units.position_of_inc(-1) == -1
    assert units.position_per_s_of_rpm(60) == 2000.0
    # our own drive: 0x2200 holds the feed and the scale in nm
    own = DriveUnits.from_values({(0x2200, 1): 10, (0x2200, 2): 5_000_000}, fallback,
                                 own_objects=True)
    assert (own.scale_resolution_m, own.feed_m_per_rev) == (pytest.approx(1e-8),
                                                           pytest.approx(5e-3))
    # a factor group that gives one increment is the increment
    assert DriveUnits.from_values({(0x6092, 1): COUNTS, (0x6092, 2): 1},
                                  fallback).position_per_rev is None
    with pytest.raises(ValueRangeError, match="0x608F: 1000 increments per 3 revolutions"):
        DriveUnits.from_values({(0x608F, 1): 1000, (0x608F, 2): 3}, fallback)
    with pytest.raises(ValueRangeError, match=r"0x6092:02 = 0"):
        DriveUnits.from_values({(0x6092, 1): 1, (0x6092, 2): 0}, fallback)
    with pytest.raises(UnitsError, match="no 0x608F"):
        DriveUnits.from_values({})


def test_a_vendor_eds_needs_a_twin() -> None:
    bus = open_bus(f"virtual:twin-none-{time.monotonic_ns()}")
    try:
        with pytest.raises(OwnObjectsError, match=r"needs a DriveTwin.*0x2200 \(Scaling\)"):
            VirtualServoDrive(bus, NODE, SettableFirmware(), eds_path=YIYOU)
    finally:
        bus.shutdown()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EdsWarning)
        assert own_object_mismatches(ObjectDictionary.from_eds()) == []
        assert "0x2000:00 (Manufacturer Error Register) is UNSIGNED16 ro, ours UNSIGNED8 ro" \
            in own_object_mismatches(ObjectDictionary.from_eds(TECHNOSOFT))


# ------------------------------------------------------------------ with a plant


def test_csv_on_a_drive_without_0x608F_and_0x6076_moves_in_the_machine_files_units(
    rig_of,
) -> None:
    """Yiyou's EDS has no 0x608F and no 0x6076: the position actual value in the TPDO is
    the plant's motor angle in the machine file's 2^16 increments per revolution."""
    from cosim.plant import PlantStepper
    from fmus.build import ensure_fmu

    plant = PlantStepper(ensure_fmu("ballscrew"))
    try:
        rig = rig_of(YIYOU, firmware=plant.channel("fw_"))
        rig.collect()
        rig.start()
        step = plant.step_cycle
        for cw in (0x06, 0x07, 0x0F):  # RPDO1: 0x6040, 0x60FF, 0x6060 = 9 (CSV)
            rig.cycle((0x205, struct.pack("<Hib", cw, 0, 9)), step=step)
        assert rig.drive.state is State.OPERATION_ENABLED
        target = round(0.01 / (FEED_M / COUNTS))  # 0.01 m/s = 32 768 inc/s
        assert target == 32768
        x0 = plant.output("x_table")
        expected = math.floor(plant.output("theta_m") * COUNTS / (2 * math.pi))
        compared = 0
        for _ in range(200):  # 0.2 s
            frames = rig.cycle((0x205, struct.pack("<Hib", 0x0F, target, 9)), step=step)
            tpdo2 = [m for m in frames if m.arbitration_id == 0x285]
            if tpdo2:
                position, velocity = struct.unpack("<ii", tpdo2[0].data)
                assert abs(position - expected) <= 1, (position, expected)
                compared += 1
            expected = math.floor(plant.output("theta_m") * COUNTS / (2 * math.pi))
        assert compared >= 195
        assert velocity == pytest.approx(target, rel=0.02)
        travel = plant.output("x_table") - x0
        assert 0.0019 < travel < 0.00201  # 0.01 m/s for 0.2 s behind the velocity loop
        assert rig.drive.fault_log == []
    finally:
        plant.close()


# ------------------------------------------------------------------ the virtual machine


def test_machine_refuses_our_objects_on_a_vendor_eds_and_runs_it_without() -> None:
    from cosim.machine import VirtualMachine
    from cosim.machines import load_machine

    def scenario(*extra: str):
        channel = f"twin-vm-{next(_channels)}-{time.monotonic_ns()}"
        return load_machine("ballscrew", [f'bus.spec="virtual:{channel}"', *extra])

    with pytest.raises(ScenarioError, match=r"drive.eds = '.*yiyou.*'.*manufacturer_objects = "
                                            r"false"):
        VirtualMachine(scenario(f'drive.eds="{YIYOU}"'))
    with VirtualMachine(scenario(f'drive.eds="{YIYOU}"', "drive.manufacturer_objects=false",
                                 "drive.encoder_counts=65536")) as vm:
        assert not vm.drive.own_objects
        assert vm.drive.units.units == DriveUnits(65536, 0.020, 1e-7, 5.0)
    # Our own EDS with manufacturer_objects = false: the drive starts at the machine file's
    # scaling, which the CNC assumes without writing it.
    with VirtualMachine(scenario("drive.manufacturer_objects=false")) as vm:
        od = vm.drive.od
        assert vm.drive.own_objects
        assert [od.get(0x2200, 1), od.get(0x2200, 2), od.get(0x608F, 1), od.get(0x6076)] == \
            [100, 20_000_000, 1 << 20, 5000]
