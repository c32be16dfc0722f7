"""The bring-up plan from a drive's EDS (cosim.cnc.bringup_plan), the PDO layout it takes from
the EDS (cosim.cnc.drive_config), the RPDO objects the CNC does not drive (cosim.cnc.cyclic)
and ``cosim drive-check`` (cosim.drive_check).

The drives are variants of our shipped EDS made by text edits in ``tmp_path``: 3 RPDOs and 2
TPDOs, a fixed RPDO1 mapping with 0x6040, 0x60FF and 0x6060, no 0x6076, a read-only 0x60C2:02,
no 0x1018:02/03, 0x6060 in the default RPDO, an enabled but empty TPDO, and one that lacks
needed objects. Where our virtual drive runs the variant, the bring-up goes over the real
bus code against it.
"""

from __future__ import annotations

import itertools
import math
import re
import time
import warnings
from collections.abc import Iterator
from pathlib import Path

import can
import numpy as np
import pytest

from cosim.cli import main
from cosim.cnc.bringup import bring_up, bringup_writes
from cosim.cnc.bringup_plan import BringUpRefusedError, plan_bringup
from cosim.cnc.controller import CncController
from cosim.cnc.cyclic import AxisActuals, CyclicAxis, sync_frame
from cosim.cnc.drive_config import DriveConfig
from cosim.cnc.scenario_drives import drive_config_of
from cosim.errors import CommissioningError, ScenarioError
from cosim.exit_codes import EXIT_OK, EXIT_RUNTIME, EXIT_USAGE
from cosim.scenario import load_scenario
from drivers.bus import open_bus
from drivers.cia402 import OperationMode, State
from drivers.firmware_api import (
    TRACE_SIGNALS,
    Actuals,
    ExcitationPoint,
    FirmwareChannel,
    FirmwareGains,
    FirmwareMode,
)
from drivers.od import SERVO_DRIVE_EDS
from drivers.virtual_drive import VirtualServoDrive

NODE = 3
CYCLE_S = 1e-3
_OBJECT_LISTS = ("MandatoryObjects", "OptionalObjects", "ManufacturerObjects")


# ------------------------------------------------------------------ EDS variants


class EdsText:
    """Our shipped EDS as text, edited section by section (comments and order kept)."""

    def __init__(self) -> None:
        self.blocks: list[list[str]] = [[]]
        for line in SERVO_DRIVE_EDS.read_text(encoding="latin-1").splitlines():
            if line.startswith("["):
                self.blocks.append([line])
            else:
                self.blocks[-1].append(line)

    def _block(self, section: str) -> list[str]:
        for block in self.blocks:
            if block and block[0].strip().lower() == f"[{section.lower()}]":
                return block
        raise KeyError(section)

    def set(self, section: str, **keys: str) -> EdsText:
        """Set ``key=value`` lines of ``section``."""
        block = self._block(section)
        for key, value in keys.items():
            for i, line in enumerate(block):
                if line.split("=", 1)[0].strip() == key:
                    block[i] = f"{key}={value}"
                    break
            else:
                block.insert(1, f"{key}={value}")
        return self

    def drop(self, *sections: str) -> EdsText:
        """Remove sections (an object with its sub-objects) and their object-list lines."""
        names = {s.lower() for s in sections}
        whole = {s.lower() for s in sections if re.fullmatch(r"[0-9A-Fa-f]{4}", s)}
        self.blocks = [b for b in self.blocks if not b or not (
            b[0].strip()[1:-1].lower() in names
            or b[0].strip()[1:5].lower() in whole and "sub" in b[0].lower())]
        for list_name in _OBJECT_LISTS:
            block = self._block(list_name)
            kept = [line.split("=", 1)[1] for line in block[1:]
                    if "=" in line and not line.lower().startswith("supportedobjects")
                    and line.split("=", 1)[1].strip().lower()[2:] not in whole]
            block[1:] = [f"SupportedObjects={len(kept)}",
                         *(f"{n}={v}" for n, v in enumerate(kept, 1)), ""]
        return self

    def add(self, section: str, list_name: str = "OptionalObjects", **keys: str) -> EdsText:
        """Add object ``section`` (e.g. ``"6007"``) with ``key=value`` lines, listed in
        ``list_name``."""
        self.blocks.append([f"[{section}]", *(f"{k}={v}" for k, v in keys.items()), ""])
        block = self._block(list_name)
        entries = [line.split("=", 1)[1] for line in block[1:]
                   if "=" in line and not line.lower().startswith("supportedobjects")]
        entries.append(f"0x{section.upper()}")
        block[1:] = [f"SupportedObjects={len(entries)}",
                     *(f"{n}={v}" for n, v in enumerate(entries, 1)), ""]
        return self

    def write(self, path: Path) -> Path:
        path.write_text("\n".join(line for b in self.blocks for line in b) + "\n",
                        encoding="latin-1")
        return path


def three_rpdos_two_tpdos(tmp_path: Path) -> Path:
    eds = EdsText().drop("1403", "1603", "1802", "1803", "1A02", "1A03")
    eds.set("DeviceInfo", NrOfRXPDO="3", NrOfTXPDO="2")
    return eds.write(tmp_path / "three_two.eds")


def fixed_rpdo1(tmp_path: Path) -> Path:
    """RPDO1's mapping read-only: 0x6040, 0x60FF, 0x6060 (CSV only)."""
    eds = EdsText().set("1600sub0", AccessType="ro", DefaultValue="3")
    eds.set("1600sub2", DefaultValue="0x60FF0020").set("1600sub3", DefaultValue="0x60600008")
    for sub in range(1, 9):
        eds.set(f"1600sub{sub}", AccessType="ro")
    return eds.write(tmp_path / "fixed_rpdo1.eds")


def mode_in_default_rpdo(tmp_path: Path) -> Path:
    """The CSV default RPDO (0x1601) carries 0x6060 after the target, as vendors' do."""
    eds = EdsText().set("1601sub0", DefaultValue="3").set("1601sub3", DefaultValue="0x60600008")
    return eds.write(tmp_path / "mode_in_rpdo.eds")


def lacking_needed(tmp_path: Path) -> Path:
    """No 0x60FF target velocity and no 0x6041 statusword (the defaults map neither)."""
    eds = EdsText().drop("60FF", "6041")
    eds.set("1601sub2", DefaultValue="0x60B10020")
    eds.set("1A00sub0", DefaultValue="2").set("1A00sub1", DefaultValue="0x60640020")
    eds.set("1A00sub2", DefaultValue="0x60770010").set("1A00sub3", DefaultValue="0x00000000")
    return eds.write(tmp_path / "lacking.eds")


# ------------------------------------------------------------------ a drive to bring up


class Follower(FirmwareChannel):
    """A firmware whose axis follows a CSV command ideally, one bus cycle at a time."""

    ticks_per_cycle = 8

    def __init__(self) -> None:
        self.gains = FirmwareGains()
        self.mode = FirmwareMode.OFF
        self.velocity = 0.0
        self.theta = 0.0

    def set_gains(self, gains: FirmwareGains) -> None:
        self.gains = gains

    def set_command(self, mode: FirmwareMode, position_target: float = 0.0,
                    velocity_target: float = 0.0, torque_target_Nm: float = 0.0,
                    velocity_offset: float = 0.0, torque_offset_Nm: float = 0.0) -> None:
        self.mode = FirmwareMode(mode)
        self.velocity = velocity_target + velocity_offset

    def set_excitation(self, point: ExcitationPoint, samples: np.ndarray) -> None:
        pass

    @property
    def actual(self) -> Actuals:
        s = self.gains.feedback_scale
        omega = self.velocity / s if self.mode is FirmwareMode.CSV else 0.0
        return Actuals(theta_m_rad=self.theta, omega_m_rad_s=omega,
                       x_load_m=self.theta * s, x_scale_m=self.theta * s)

    @property
    def trace(self) -> np.ndarray:
        return np.zeros((len(TRACE_SIGNALS), 8))

    def step_cycle(self) -> None:
        if self.mode is FirmwareMode.CSV:
            self.theta += self.velocity / self.gains.feedback_scale * CYCLE_S


_channels = itertools.count()


class Bench:
    """The CNC's bus, a sniffer and one virtual drive running ``eds`` on a fresh channel."""

    def __init__(self, eds: Path = SERVO_DRIVE_EDS, *, drive: bool = True) -> None:
        self.channel = f"plan-{next(_channels)}-{time.monotonic_ns()}"
        self.sniffer = open_bus(f"virtual:{self.channel}")
        self.cnc = open_bus(f"virtual:{self.channel}", preserve_timestamps=True)
        self.fw = Follower()
        self.drive = (VirtualServoDrive(open_bus(f"virtual:{self.channel}",
                                                 preserve_timestamps=True),
                                        NODE, self.fw, eds_path=eds) if drive else None)
        self.t_ns = 0

    def close(self) -> None:
        self.cnc.shutdown()
        self.sniffer.shutdown()
        if self.drive is not None:
            self.drive.bus.shutdown()

    def frames(self) -> list[can.Message]:
        """Everything sent on the bus since the last call (the trace)."""
        seen = []
        while (msg := self.sniffer.recv(0.0)) is not None:
            seen.append(msg)
        return seen

    def cycle(self, axis: CyclicAxis, frame: can.Message) -> None:
        assert self.drive is not None
        t_s = self.t_ns * 1e-9
        frame.timestamp = t_s
        self.cnc.send(frame)
        self.cnc.send(sync_frame(timestamp_s=t_s))
        assert self.drive.poll(self.t_ns)
        self.fw.step_cycle()
        self.t_ns += 1_000_000
        self.drive.after_cycle(self.t_ns)
        while (msg := self.cnc.recv(0.0)) is not None:
            axis.on_frame(msg)

    def enable_and_move(self, axis: CyclicAxis, velocity_m_s: float, cycles: int
                        ) -> list[can.Message]:
        """Walk to Operation enabled, then run at ``velocity_m_s``; the RPDOs sent."""
        sent = []
        for _ in range(10):
            if axis.enabled:
                break
            sent.append(axis.rpdo_frame(axis.next_controlword(), 0.0))
            self.cycle(axis, sent[-1])
        assert axis.enabled, axis.actual.state
        for _ in range(cycles):
            sent.append(axis.rpdo_frame(0x0F, velocity_m_s))
            self.cycle(axis, sent[-1])
        return sent


@pytest.fixture
def bench_of() -> Iterator:
    benches: list[Bench] = []

    def make(eds: Path = SERVO_DRIVE_EDS, *, drive: bool = True) -> Bench:
        benches.append(Bench(eds, drive=drive))
        return benches[-1]

    yield make
    for b in benches:
        b.close()


def _objects(plan_writes: list) -> set[tuple[int, int]]:
    return {(w.index, w.subindex) for w in plan_writes}


def _real(eds: Path, mode: OperationMode = OperationMode.CSV, **kw: object) -> DriveConfig:
    gains = FirmwareGains(feedback_scale=0.020 / (2 * math.pi), encoder_counts=1 << 20,
                          torque_limit_Nm=10.0)
    args: dict = {"node_id": NODE, "mode": mode, "eds_path": eds, "gains": gains,
                  "rated_torque_Nm": 5.0, **kw}
    return DriveConfig(**args)


# ------------------------------------------------------------------ the shipped EDS


def test_shipped_eds_virtual_drive_plan_writes_everything() -> None:
    plan = plan_bringup(_real(SERVO_DRIVE_EDS))
    assert plan.ok and plan.skipped == []
    written = _objects(plan.writes)
    for obj in [(0x6076, 0), (0x6072, 0), (0x608F, 1), (0x60C2, 1), (0x60C2, 2), (0x1006, 0),
                (0x6065, 0), (0x6066, 0), (0x1017, 0), (0x2200, 1), (0x2000, 1), (0x6060, 0)]:
        assert obj in written, obj
    needed = {(w.index, w.subindex) for w in plan.writes if w.needed}
    assert (0x6060, 0) in needed and (0x1601, 1) in needed and (0x1A00, 2) in needed
    assert (0x6076, 0) not in needed and (0x1400, 1) not in needed  # unused PDO: optional
    assert [(p.name, p.action) for p in plan.rpdos] == [  # CSV in its own RPDO2
        ("RPDO1", "disabled"), ("RPDO2", "configured"), ("RPDO3", "disabled"),
        ("RPDO4", "disabled")]
    assert [(r.index, r.subindex) for r in plan.reads if not r.after_writes] == [
        (0x1000, 0), (0x1018, 1), (0x1018, 2), (0x1018, 3), (0x1018, 4), (0x6502, 0)]
    assert plan.rpdo_values == {}


def test_quick_stop_deceleration_is_written_in_the_drives_units() -> None:
    """0x6085 = 5 m/s² of table travel in the drive's position units/s²: 2^20 inc per 20 mm
    of the shipped EDS, so 262 144 000 inc/s²; not written when the config gives none."""
    plan = plan_bringup(_real(SERVO_DRIVE_EDS, quick_stop_decel_m_s2=5.0))
    assert {(w.index, w.subindex): w.value for w in plan.writes}[(0x6085, 0)] == 262_144_000
    plan = plan_bringup(_real(SERVO_DRIVE_EDS))
    assert (0x6085, 0) not in _objects(plan.writes)


def test_real_drive_never_gets_0x6076_and_is_read_instead() -> None:
    plan = plan_bringup(_real(SERVO_DRIVE_EDS, manufacturer_objects=False))
    written = _objects(plan.writes)
    assert (0x6076, 0) not in written and (0x2000, 1) not in written
    assert (0x2200, 2) not in written
    assert (0x6076, 0) in {(r.index, r.subindex) for r in plan.reads}
    assert any(s.startswith("0x6076 motor rated torque: read, never written") for s in
               plan.skipped)
    # 0x6072 in ‰ of the drive's own rated torque: the EDS default 10 N m until read
    assert plan.rated_torque_Nm == 10.0
    assert {w.index: w.value for w in plan.writes}[0x6072] == 1000
    plan = plan_bringup(_real(SERVO_DRIVE_EDS, manufacturer_objects=False),
                        rated_torque_mNm=2500)
    assert {w.index: w.value for w in plan.writes}[0x6072] == 4000


# ------------------------------------------------------------------ the variants


def test_three_rpdos_two_tpdos_are_all_the_plan_touches(tmp_path: Path) -> None:
    eds = three_rpdos_two_tpdos(tmp_path)
    config = _real(eds)
    plan = plan_bringup(config)
    assert plan.ok, plan.refused
    assert [p.name for p in plan.rpdos] == ["RPDO1", "RPDO2", "RPDO3"]
    assert [p.name for p in plan.tpdos] == ["TPDO1", "TPDO2"]
    indices = {w.index for w in plan.writes}
    assert not indices & {0x1403, 0x1603, 0x1802, 0x1803, 0x1A02, 0x1A03}
    assert {0x1400, 0x1401, 0x1601, 0x1402, 0x1800, 0x1A00, 0x1801, 0x1A01} <= indices
    assert config.tpdo_numbers == (1, 2) and config.tpdo_cob_ids == (0x183, 0x283)
    with pytest.raises(ScenarioError, match=r"rpdo: 4 PDOs, must be 1\.\.3 .*three_two\.eds"):
        _real(eds, rpdo=tuple(((0x6040, 0, 16), (0x60FF, 0, 32)) for _ in range(4)))


def test_fixed_rpdo1_is_kept_and_decoded_through(tmp_path: Path) -> None:
    eds = fixed_rpdo1(tmp_path)
    config = _real(eds)
    assert config.rpdos == (((0x6040, 0, 16), (0x60FF, 0, 32), (0x6060, 0, 8)),)
    plan = plan_bringup(config)
    assert plan.ok, plan.refused
    assert plan.rpdos[0].action == "fixed"
    assert not {w.index for w in plan.writes} & {0x1600}  # no mapping write
    assert (0x1400, 1) in _objects(plan.writes)  # the COB-ID is enabled as usual
    checks = {(r.subindex, r.expected) for r in plan.reads if r.index == 0x1600}
    assert checks == {(0, 3), (1, 0x60400010), (2, 0x60FF0020), (3, 0x60600008)}
    assert plan.rpdo_values == {(0x6060, 0): 9}
    # golden: controlword 0x000F, 0.01 m/s = 524 288 inc/s, then 0x6060 = 9 (CSV), never 0
    frame = CyclicAxis(config).rpdo_frame(0x0F, 0.01)
    assert (frame.arbitration_id, bytes(frame.data).hex(" ")) == (
        0x203, "0f 00 00 00 08 00 09")


def test_fixed_rpdo1_without_the_target_moves_the_rpdo_or_refuses(tmp_path: Path) -> None:
    eds = fixed_rpdo1(tmp_path)
    config = _real(eds, OperationMode.CSP)  # RPDO1 cannot carry 0x607A: RPDO2 is configured
    assert (config.rpdos, config.rpdo_numbers) == ((((0x6040, 0, 16), (0x607A, 0, 32)),), (2,))
    plan = plan_bringup(config)
    assert plan.ok and [(p.name, p.action) for p in plan.rpdos[:2]] == [
        ("RPDO1", "disabled"), ("RPDO2", "configured")]
    assert CyclicAxis(config).rpdo_frame(0x0F, 0.0).arbitration_id == 0x303
    eds = EdsText()  # every RPDO mapping read-only
    eds.set("1600sub0", DefaultValue="3").set("1600sub2", DefaultValue="0x60FF0020")
    eds.set("1600sub3", DefaultValue="0x60600008")
    for n in range(4):
        for sub in range(9):
            eds.set(f"160{n}sub{sub}", AccessType="ro")
    path = eds.write(tmp_path / "all_fixed.eds")
    plan = plan_bringup(_real(path, OperationMode.CSP))
    assert plan.refused == [
        ("0x607A target position: not in the fixed mapping of RPDO1 (0x1600 in "
         "all_fixed.eds: 0x6040:00/16, 0x60FF:00/32, 0x6060:00/8) "
         "(needed: the CSP target in the RPDO)")]
    with pytest.raises(BringUpRefusedError) as info:
        bringup_writes(_real(path, OperationMode.CSP))
    assert "all_fixed.eds" in str(info.value) and "RPDO1" in str(info.value)
    mine = _real(path, rpdo=(((0x6040, 0, 16), (0x60FF, 0, 32)),))
    refused = plan_bringup(mine).refused
    assert len(refused) == 1 and refused[0].startswith(
        "RPDO1: its mapping 0x1600 is read-only in all_fixed.eds")


def test_fixed_tpdo1_is_decoded_through(tmp_path: Path) -> None:
    eds = EdsText().set("1A00sub0", DefaultValue="2")
    for sub in range(9):
        eds.set(f"1A00sub{sub}", AccessType="ro")
    path = eds.write(tmp_path / "fixed_tpdo1.eds")
    config = _real(path)
    assert config.tpdos[0] == ((0x6041, 0, 16), (0x6064, 0, 32))
    assert (config.tpdo_numbers, config.tpdo_cob_ids) == ((1, 2), (0x183, 0x283))
    plan = plan_bringup(config)
    assert plan.ok and [(p.name, p.action) for p in plan.tpdos[:2]] == [
        ("TPDO1", "fixed"), ("TPDO2", "configured")]
    assert not [w for w in plan.writes if w.index == 0x1A00]
    axis = CyclicAxis(config)
    assert axis.on_frame(can.Message(arbitration_id=0x183, is_extended_id=False,
                                     data=bytes.fromhex("3712 00001800")))
    assert axis.actual.state is State.OPERATION_ENABLED
    assert axis.actual.position_m == pytest.approx(1.5 * 0.020)  # 1.5 rev of 20 mm


def test_missing_6076_is_skipped_and_named(tmp_path: Path) -> None:
    eds = EdsText().drop("6076").write(tmp_path / "no6076.eds")
    for manufacturer in (True, False):
        plan = plan_bringup(_real(eds, manufacturer_objects=manufacturer))
        assert plan.ok
        assert (0x6076, 0) not in _objects(plan.writes)
        assert (0x6076, 0) not in {(r.index, r.subindex) for r in plan.reads}
        assert ("0x6076 motor rated torque: not in the drive's EDS; the CNC reads torques in "
                "‰ of the drive's own rated torque, taken as rated_torque_Nm = 5 N m"
                ) in plan.skipped
        assert plan.rated_torque_Nm == 5.0


def test_read_only_interpolation_index_writes_the_value_alone(tmp_path: Path) -> None:
    eds = EdsText().set("60C2sub2", AccessType="ro").write(tmp_path / "ro60c2.eds")
    plan = plan_bringup(_real(eds))
    assert [(w.subindex, w.value) for w in plan.writes if w.index == 0x60C2] == [(1, 1)]
    assert ("0x60C2:02 interpolation time index: ro in the drive's EDS (10^-3 s), not "
            "written; 0x60C2:01 = 1 codes the 1000 µs cycle") in plan.skipped
    plan = plan_bringup(_real(eds, cycle_us=500))  # 0.5 × 10^-3 s cannot be coded
    assert not [w for w in plan.writes if w.index == 0x60C2]
    assert any("the 500 µs cycle cannot be coded with it" in s for s in plan.skipped)


def test_identity_objects_the_eds_lacks_are_reported_not_fatal(tmp_path: Path, bench_of
                                                               ) -> None:
    eds = EdsText().drop("1018sub2", "1018sub3").set("1018", SubNumber="3")
    path = eds.write(tmp_path / "no1018_23.eds")
    plan = plan_bringup(_real(path))
    assert plan.ok
    assert [(r.index, r.subindex) for r in plan.reads if r.index == 0x1018] == [
        (0x1018, 1), (0x1018, 4)]
    assert "0x1018:02 product code: not in the drive's EDS; not read" in plan.skipped
    assert "0x1018:03 revision number: not in the drive's EDS; not read" in plan.skipped
    bench = bench_of(path)
    assert bench.drive is not None
    with bench.drive.serving():
        report = bring_up(bench.cnc, _real(path), timeout_s=1.0)
    assert (report.vendor_id, report.product_code, report.revision,
            report.serial_number) == (0, None, None, 1)
    assert report.identity == {"vendor_id": "0x00000000", "product_code": None,
                               "revision": None, "serial_number": "0x00000001"}
    assert "0x1018:02 product code: not in the drive's EDS; not read" in report.skipped


def test_mode_in_the_default_rpdo_is_sent_as_the_mode(tmp_path: Path, bench_of) -> None:
    """A vendor default RPDO with 0x6060: the CNC sends the mode (9) every cycle, not 0, and
    the drive stays enabled."""
    eds = mode_in_default_rpdo(tmp_path)
    config = _real(eds)
    assert config.rpdos == (((0x6040, 0, 16), (0x60FF, 0, 32), (0x6060, 0, 8)),)
    assert config.rpdo_numbers == (2,)
    plan = plan_bringup(config)
    assert plan.ok and plan.rpdos[1].action == "configured"
    assert (0x1601, 3, 0x60600008) in {(w.index, w.subindex, w.value) for w in plan.writes}
    bench = bench_of(eds)
    assert bench.drive is not None
    with bench.drive.serving():
        report = bring_up(bench.cnc, config, timeout_s=1.0)
    assert report.rpdo_values == {(0x6060, 0): 9}
    assert report.mode_display == 9
    axis = CyclicAxis(config, rpdo_values=report.rpdo_values)
    sent = bench.enable_and_move(axis, 0.01, 50)
    assert {bytes(m.data)[6] for m in sent} == {9}
    assert bytes(sent[-1].data).hex(" ") == "0f 00 00 00 08 00 09"
    assert axis.actual.velocity_m_s == pytest.approx(0.01, rel=1e-3)
    assert bench.drive.fault_log == [] and bench.drive.state is State.OPERATION_ENABLED
    assert int(bench.drive.od.get(0x6061)) == 9


def test_fixed_rpdo1_brings_up_and_runs_the_virtual_drive(tmp_path: Path, bench_of) -> None:
    eds = fixed_rpdo1(tmp_path)
    config = _real(eds)
    bench = bench_of(eds)
    assert bench.drive is not None
    with bench.drive.serving():
        report = bring_up(bench.cnc, config, timeout_s=1.0)
    assert not [w for w in report.writes if w.index == 0x1600]
    assert report.rpdo_values == {(0x6060, 0): 9}
    axis = CyclicAxis(config, rpdo_values=report.rpdo_values)
    bench.enable_and_move(axis, -0.01, 20)
    assert axis.actual.velocity_m_s == pytest.approx(-0.01, rel=1e-3)
    assert bench.drive.fault_log == []


def test_enabled_but_empty_default_tpdo_is_disabled(tmp_path: Path) -> None:
    eds = EdsText().set("1802sub1", DefaultValue="$NODEID+0x380")
    path = eds.set("1A02sub0", DefaultValue="0").write(tmp_path / "empty_tpdo.eds")
    config = _real(path)
    assert config.tpdo_numbers == (1, 2)
    plan = plan_bringup(config)
    tpdo3 = plan.tpdos[2]
    assert (tpdo3.action, tpdo3.note) == ("disabled", "enabled but empty in the EDS")
    assert (0x1802, 1, 0x80000383) in {(w.index, w.subindex, w.value) for w in plan.writes}


def test_needed_objects_missing_are_one_refusal_before_the_bus(tmp_path: Path, bench_of
                                                               ) -> None:
    eds = lacking_needed(tmp_path)
    config = _real(eds)
    plan = plan_bringup(config)
    assert plan.refused == [
        "0x60FF target velocity: not in lacking.eds (needed: the CSV target in the RPDO)",
        ("0x6041 statusword: not in lacking.eds (needed: the CNC reads the drive state from "
         "it in a TPDO)"),
    ]
    bench = bench_of(drive=False)
    with pytest.raises(BringUpRefusedError) as info:
        bring_up(bench.cnc, config, timeout_s=0.05)
    err = info.value
    assert isinstance(err, CommissioningError) and isinstance(err, ScenarioError)
    assert str(eds) in str(err) and "2 needed object(s)" in str(err)
    assert err.refused == plan.refused and err.eds_path == eds
    assert bench.frames() == []  # nothing was sent
    with pytest.raises(CommissioningError, match="lacks 0x60FF"):
        CyclicAxis(config)


def test_the_machine_file_refusal_exits_2_before_the_bus(tmp_path: Path, capsys) -> None:
    eds = lacking_needed(tmp_path)
    scenario = load_scenario("ballscrew", [f'drive.eds="{eds}"'])
    with pytest.raises(BringUpRefusedError, match="0x6041 statusword"):
        drive_config_of(scenario, OperationMode.CSV, 0, feed_m_per_rev=0.01)
    config = drive_config_of(scenario, OperationMode.CSV, 0, feed_m_per_rev=0.01,
                             check_plan=False)
    assert not plan_bringup(config).ok
    out = tmp_path / "b.dbc"
    assert main(["dbc", "ballscrew", "--set", f'drive.eds="{eds}"', "--out", str(out)]
                ) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "0x60FF target velocity: not in lacking.eds" in err and "lacking.eds" in err
    assert not out.exists()


def test_keep_mapping_uses_the_drives_own_pdos(bench_of) -> None:
    scenario = load_scenario("ballscrew", ["drive.keep_mapping=true"])
    config = drive_config_of(scenario, OperationMode.CSV, 0, feed_m_per_rev=0.02)
    assert config.keep_mapping and config.rpdo_numbers == (2,)
    assert config.rpdo_cob_ids == (0x300 + config.node_id,)
    plan = plan_bringup(config)
    assert [(p.name, p.action) for p in plan.rpdos] == [
        ("RPDO1", "disabled"), ("RPDO2", "kept"), ("RPDO3", "disabled"), ("RPDO4", "disabled")]
    assert not {w.index for w in plan.writes} & {0x1600, 0x1601, 0x1602, 0x1603, 0x1A00,
                                                 0x1A01, 0x1A02, 0x1A03}
    assert {(r.index, r.subindex) for r in plan.reads if r.expected is not None} >= {
        (0x1601, 0), (0x1601, 1), (0x1601, 2), (0x1A00, 0), (0x1A01, 2)}
    with pytest.raises(ScenarioError, match="keep_mapping"):
        DriveConfig(node_id=NODE, keep_mapping=True, rpdo=(((0x6040, 0, 16), (0x60FF, 0, 32)),))
    config = DriveConfig(node_id=NODE, keep_mapping=True)
    bench = bench_of()
    assert bench.drive is not None
    with bench.drive.serving():
        bring_up(bench.cnc, config, timeout_s=1.0)
    axis = CyclicAxis(config)
    sent = bench.enable_and_move(axis, 0.01, 20)
    assert {m.arbitration_id for m in sent} == {0x303}
    assert axis.actual.velocity_m_s == pytest.approx(0.01, rel=1e-3)


def test_drive_state_is_named_in_the_enable_error() -> None:
    class Axis:
        node_id = 1

        def __init__(self, state: State | None) -> None:
            self.actual = AxisActuals(state=state)

    class Cnc:
        goal = State.OPERATION_ENABLED
        enabled = False

        def __init__(self) -> None:
            self.axes = [Axis(State.QUICK_STOP_ACTIVE), Axis(None)]
            self.axes[1].node_id = 2

        def acknowledge_fault(self) -> None:
            pass

    class Master:
        clock = None

        def run_cycles(self, n: int, until: object = None) -> int:
            return n

    controller = CncController(Cnc(), Master(), bus=None)  # type: ignore[arg-type]
    with pytest.raises(CommissioningError) as info:
        controller.enable(100)
    assert str(info.value) == ("drives not Operation enabled after 100 cycles (node 1: "
                               "QUICK_STOP_ACTIVE, node 2: no statusword yet)")


# ------------------------------------------------------------------ cosim drive-check


def test_drive_check_offline_prints_the_plan(capsys) -> None:
    assert main(["drive-check", "--eds", str(SERVO_DRIVE_EDS), "--node", "5"]) == EXIT_OK
    out = capsys.readouterr().out
    for line in ("  0x6060    = 9           modes of operation: CSV (needed)",
                 "  0x1601:01 = 0x60400010  RPDO2 entry 1: 0x6040:00/16 (needed)",
                 ("  RPDO2  0x305  configured: 0x6040:00/16 Controlword, 0x60FF:00/32 Target "
                  "velocity"),
                 "  RPDO1  -      disabled",
                 "  TPDO3  -      disabled",
                 ("  0x6076    motor rated torque, mN m: the base of the drive's ‰ torques "
                  "(optional)"),
                 "result: the CNC can bring this drive up in CSV"):
        assert line in out.splitlines(), line
    assert "0x6076    =" not in out


def test_drive_check_takes_a_machine_files_drive(capsys) -> None:
    """``--machine``: the axis's node-ID, EDS and settings, as ``cosim cnc`` brings it up."""
    assert main(["drive-check", "--machine", "rackpinion", "--axis", "1",
                 "--set", "axes.1.node_id=9"]) == EXIT_OK
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"drive-check of {SERVO_DRIVE_EDS} for node 9, CSV"
    assert out[1].startswith("configuration: drive 1 of rackpinion, manufacturer_objects = true")
    assert "  RPDO2  0x309  configured: 0x6040:00/16 Controlword, 0x60FF:00/32 Target " \
        "velocity" in out
    # our manufacturer objects are written to our own drive (the machine file says so)
    assert any(line.startswith("  0x2200:02 = ") for line in out)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_drive_check_interpolated_position_of_a_vendor_drive(capsys) -> None:
    technosoft = Path(__file__).parent / "data" / "eds" / "technosoft_iPOS.eds"
    assert main(["drive-check", "--eds", str(technosoft), "--mode", "IP"]) == EXIT_OK
    out = capsys.readouterr().out.splitlines()
    assert "  0x1600:02 = 0x60C10120  RPDO1 entry 2: 0x60C1:01/32 (needed)" in out
    assert any(line.startswith("  0x60C0    = 0") and "linear" in line for line in out)
    assert "result: the CNC can bring this drive up in INTERPOLATED_POSITION" in out
    assert main(["drive-check", "--machine", "ballscrew", "--axis", "2"]) == EXIT_USAGE
    assert "--axis 2: the machine has drives 0..0" in capsys.readouterr().err


def test_drive_check_exits_2_and_names_what_is_missing(tmp_path: Path, capsys) -> None:
    eds = lacking_needed(tmp_path)
    assert main(["drive-check", "--eds", str(eds)]) == EXIT_USAGE
    out = capsys.readouterr().out
    assert "  0x60FF target velocity: not in lacking.eds (needed: the CSV target in the RPDO)" \
        in out.splitlines()
    assert "result: the CNC cannot bring this drive up in CSV: 2 needed object(s) missing " \
        "or refused (exit code 2)" in out
    eds = fixed_rpdo1(tmp_path)
    assert main(["drive-check", "--eds", str(eds)]) == EXIT_OK
    out = capsys.readouterr().out
    assert "  RPDO1  0x201  fixed (mapping read-only in fixed_rpdo1.eds: decoded through): " \
        "0x6040:00/16 Controlword, 0x60FF:00/32 Target velocity, 0x6060:00/8 Modes of " \
        "operation" in out.splitlines()
    assert "read at bring-up (before: 0x6060 = CSV)" in out
    assert main(["drive-check", "--eds", str(tmp_path / "none.eds")]) == EXIT_USAGE
    assert "none.eds" in capsys.readouterr().err


def test_drive_check_on_the_bus_reads_and_writes_nothing(bench_of, capsys) -> None:
    bench = bench_of()
    assert bench.drive is not None
    with bench.drive.serving():
        code = main(["drive-check", "--eds", str(SERVO_DRIVE_EDS), "--node", str(NODE),
                     "--bus", f"virtual:{bench.channel}"])
    out = capsys.readouterr().out
    assert code == EXIT_OK, out
    lines = out.splitlines()
    assert "  0x1000    device type = 0x00020192 (profile 402)" in lines
    assert "  0x6502    supported drive modes = 0x00000380: CSP, CSV, CST" in lines
    assert "  0x6060    modes of operation = 9 (CSV)" in lines
    assert any(re.fullmatch(r"  0x6041    statusword = 0x[0-9A-F]{4}: SWITCH_ON_DISABLED", x)
               for x in lines), out
    assert ("  RPDO2  0x303 disabled, transmission type 1: 0x6040:00/16 Controlword, "
            "0x60FF:00/32 Target velocity") in lines
    assert "live check: the drive agrees with its EDS where the CNC relies on it" in lines
    trace = bench.frames()
    requests = [bytes(m.data) for m in trace if m.arbitration_id == 0x600 + NODE]
    assert requests and all(d[0] >> 5 in (2, 3) for d in requests)  # uploads only
    assert not [m for m in trace if m.arbitration_id == 0x000]  # no NMT command
    assert bench.drive.od.get(0x1400, 1) == 0x200 + NODE  # untouched


def test_drive_check_without_a_drive_exits_4(bench_of, capsys) -> None:
    bench = bench_of(drive=False)
    code = main(["drive-check", "--eds", str(SERVO_DRIVE_EDS), "--node", str(NODE),
                 "--bus", f"virtual:{bench.channel}", "--timeout", "0.05"])
    assert code == EXIT_RUNTIME
    assert "no valid SDO answer within 0.05 s" in capsys.readouterr().err


def test_drive_check_of_a_vendor_eds_with_the_usual_gaps(capsys) -> None:
    """A real vendor file: no 0x6076, read-only 0x60C2:02, 0x6060 in the default RPDO1."""
    eds = Path(__file__).parent / "data" / "eds" / "yiyou_EuServo_V1.4.dcfgen.eds"
    if not eds.is_file():
        pytest.skip(f"{eds.name} is not in tests/data/eds")
    with warnings.catch_warnings():  # the parser may warn of the file's unset defaults
        warnings.simplefilter("ignore")
        code = main(["drive-check", "--eds", str(eds)])
    out = capsys.readouterr().out
    assert code == EXIT_OK, out
    assert "0x6076 motor rated torque: not in the drive's EDS" in out
    assert "0x60C2:02 interpolation time index: ro in the drive's EDS (10^-3 s)" in out
    assert "RPDO1  0x201  configured: 0x6040:00/16" in out and "0x6060:00/8" in out


def test_a_drive_without_a_heartbeat_producer_is_not_watched(tmp_path: Path) -> None:
    """No 0x1017 in the EDS: the drive sends no heartbeat, so the CNC's heartbeat watch
    (cnc.drive_heartbeat_timeout_ms = 300) leaves it alone instead of quick-stopping the
    axis after 300 ms; the bring-up events say why."""
    import json

    from cosim.cli import main

    eds = EdsText().drop("1017").write(tmp_path / "no_1017.eds")
    out = tmp_path / "out"
    rc = main(["cnc", "ballscrew", "--in-process", "--moves", "2", "--no-progress",
               "--out", str(out), "--set", f'axes.0.eds="{eds}"',
               "--set", "output.rerun=false", "--set", 'bus.spec="virtual:no-1017"'])
    summary = json.loads((out / "summary.json").read_text())
    assert rc == 0, summary["error"]
    assert summary["simulated_time_s"] > 0.3  # longer than the 300 ms heartbeat watch
    assert summary["heartbeats_lost"] == []
    events = [e["text"] for e in summary["events"]]
    assert any("0x1017" in t and "does not watch the drive's heartbeat" in t for t in events)
