"""The option codes a drive's EDS may add, and the virtual drive's reaction to each.

The shipped EDS has none of 0x6007 (abort connection option code), 0x605D (halt option
code), 0x6084 (profile deceleration) or 0x1019 (synchronous counter overflow value), so
``tests/test_drive_reactions.py`` covers the CiA 402 defaults. Here the shipped EDS gets
them (``EdsText.add``), and the rig of ``tests/test_virtual_drive.py`` moves the axis at
0.1 m/s in CSV before each reaction:

* 0x6007 = 3 (quick stop): NMT reset communication ramps the axis down on 0x6085 (10 m/s²:
  10 cycles) and leaves the drive in Quick stop active, without EMCY (no fault);
* 0x6007 = 2 (disable voltage): the power stage goes off at once (Switch on disabled) and
  the axis coasts;
* 0x605D = 1: the halt bit ramps on 0x6084 (1 m/s²: 100 cycles), not on 0x6085;
* 0x1019 = 10: a SYNC with its counter byte is a SYNC; two bytes are not.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from test_bringup_plan import EdsText
from test_drive_reactions import (
    BOOTUP,
    RAMP_CYCLES,
    SLACK_CYCLES,
    V0_M_S,
    frames_of,
    moving_rig,
    run_to_standstill,
    speed_m_s,
)
from test_virtual_drive import CYCLE_NS, M_PER_INC, NODE

from drivers.cia402 import State

PROFILE_DECEL_M_S2 = 1.0
PROFILE_DECEL_INC_S2 = round(PROFILE_DECEL_M_S2 / M_PER_INC)  # 52 428 800 inc/s²
HALT_CYCLES = round(V0_M_S / PROFILE_DECEL_M_S2 / (CYCLE_NS * 1e-9))  # 100 cycles


def _var(name: str, data_type: str, default: str) -> dict[str, str]:
    return {"ParameterName": name, "ObjectType": "0x7", "DataType": data_type,
            "AccessType": "rw", "DefaultValue": default, "PDOMapping": "0"}


@pytest.fixture(scope="module")
def options_eds(tmp_path_factory: pytest.TempPathFactory) -> Path:
    eds = (EdsText()
           .add("6007", **_var("Abort connection option code", "0x0003", "1"))
           .add("605D", **_var("Halt option code", "0x0003", "1"))
           .add("6084", **_var("Profile deceleration", "0x0007", str(PROFILE_DECEL_INC_S2)))
           .add("1019", **_var("Synchronous counter overflow value", "0x0005", "10")))
    return eds.write(tmp_path_factory.mktemp("eds") / "options.eds")


def test_abort_option_3_quick_stops_without_a_fault(options_eds: Path) -> None:
    rig = moving_rig(options_eds, {0x6007: 3})
    try:
        rig.send(0x000, bytes((0x82, NODE)))  # NMT reset communication
        assert rig.drive.poll(rig.t_ns) is False
        assert frames_of(rig.collect()) == [BOOTUP]  # no EMCY: no fault
        assert rig.drive.state is State.QUICK_STOP_ACTIVE
        n = run_to_standstill(rig, RAMP_CYCLES + SLACK_CYCLES, rig.rpdo1(0x0F, 0))
        assert n >= RAMP_CYCLES - 1  # on the 0x6085 ramp, not at once
        assert rig.drive.state is State.QUICK_STOP_ACTIVE
    finally:
        rig.close()


def test_abort_option_2_disables_the_voltage_and_the_axis_coasts(options_eds: Path) -> None:
    rig = moving_rig(options_eds, {0x6007: 2})
    try:
        rig.send(0x000, bytes((0x82, NODE)))
        assert rig.drive.poll(rig.t_ns) is False
        assert frames_of(rig.collect()) == [BOOTUP]
        assert rig.drive.state is State.SWITCH_ON_DISABLED
        for _ in range(50):
            rig.cycle(rig.rpdo1(0x0F, 0))
        # power stage off: no torque, the frictionless rigid axis keeps its speed
        assert rig.fw.torque == 0.0
        assert speed_m_s(rig) == pytest.approx(V0_M_S, rel=1e-3)
    finally:
        rig.close()


def test_halt_option_1_ramps_on_the_profile_deceleration(options_eds: Path) -> None:
    rig = moving_rig(options_eds)
    try:
        n = run_to_standstill(rig, HALT_CYCLES + SLACK_CYCLES, rig.rpdo1(0x010F, 0))
        assert n >= HALT_CYCLES - 1, n  # 0x6084 (1 m/s²), ten times slower than 0x6085
        assert rig.drive.state is State.OPERATION_ENABLED
    finally:
        rig.close()


def test_sync_with_a_counter_byte_is_a_sync_when_0x1019_enables_it(options_eds: Path) -> None:
    rig = moving_rig(options_eds)
    try:
        rig.send(0x080, b"\x01")  # SYNC, counter 1
        assert rig.drive.poll(rig.t_ns) is True
        rig.fw.step_cycle()
        rig.t_ns += CYCLE_NS
        rig.drive.after_cycle(rig.t_ns)
        before = rig.drive.counters.sync_bad_length
        rig.send(0x080, b"\x02\x00")  # two bytes: not a SYNC of this network
        assert rig.drive.poll(rig.t_ns) is False
        assert rig.drive.counters.sync_bad_length == before + 1
    finally:
        rig.close()
