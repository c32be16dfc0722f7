"""CiA 301/402 reactions of the virtual drive (drivers.virtual_drive) at frame level.

The rig of ``tests/test_virtual_drive.py`` (CNC bus, drive, rigid-axis fake firmware) moves
the axis at 0.1 m/s in CSV; then NMT reset communication / reset node (abort connection
option code 0x6007; the shipped EDS has none, so the CiA 402 default 1 = fault applies) and
the halt bit (controlword bit 8; no 0x605D, so the 0x6085 ramp) are checked with golden
frames and the stop ramp's time; restricted CAN-IDs (CiA 301 §7.3.5), SYNC lengths and the
segmented download buffer limit with golden SDO abort frames.
"""

from __future__ import annotations

import struct
from pathlib import Path

import can
import pytest
from test_virtual_drive import CYCLE_NS, M_PER_INC, NODE, Rig, emcy_frames

from drivers.cia402 import State
from drivers.nmt import NmtState
from drivers.sdo import upload_request

V0_M_S = 0.1  # axis speed before the reaction, m/s
V0_INC_S = round(V0_M_S / M_PER_INC)  # 0x60FF, inc/s (5 rev/s of the 20 mm/rev screw)
QS_DECEL_INC_S2 = 524_288_000  # EDS default 0x6085, inc/s² (10 m/s²)
RAMP_CYCLES = round(V0_M_S / (QS_DECEL_INC_S2 * M_PER_INC) / (CYCLE_NS * 1e-9))  # 10 cycles
SLACK_CYCLES = 15  # a few cycles for the PI to follow and the standstill detection (10 ms)
#: EMCY 0x8100 (communication, generic) of node 3: code, error register 0x11, no manufacturer
#: data (CiA 301 §7.2.7.3).
EMCY_8100 = bytes.fromhex("0081110000000000")
BOOTUP = (0x700 + NODE, b"\x00")


def moving_rig(eds_path: Path | None = None, writes: dict[int, int] | None = None) -> Rig:
    """A rig whose axis is in Operation enabled, CSV, at 0.1 m/s (the PI settled);
    ``writes`` (index -> value of sub-index 0) go to the drive's objects first."""
    rig = Rig(eds_path=eds_path)
    for index, value in (writes or {}).items():
        rig.drive.od.write(index, 0, value)
    rig.drive.od.write(0x6060, 0, 9)  # CSV
    rig.drive.od.write(0x60FF, 0, V0_INC_S)
    rig.collect()
    rig.start()
    rig.enable()
    for _ in range(100):
        rig.cycle(rig.rpdo1(0x0F, 0))
    assert rig.fw.omega * rig.fw.gains.feedback_scale == pytest.approx(V0_M_S, rel=1e-2)
    rig.frames.clear()
    return rig


@pytest.fixture
def moving() -> Rig:
    """The axis in Operation enabled, CSV, at 0.1 m/s (the PI settled)."""
    rig = moving_rig()
    yield rig
    rig.close()


def speed_m_s(rig: Rig) -> float:
    return abs(rig.fw.omega * rig.fw.gains.feedback_scale)


def frames_of(got: list[can.Message]) -> list[tuple[int, bytes]]:
    return [(m.arbitration_id, bytes(m.data)) for m in got]


def run_to_standstill(rig: Rig, limit_cycles: int, *frames: tuple[int, bytes]) -> int:
    """Cycles until the axis is below 1 mm/s (at most ``limit_cycles``)."""
    for n in range(1, limit_cycles + 1):
        rig.cycle(*frames)
        if speed_m_s(rig) < 1e-3:
            return n
    raise AssertionError(f"still {speed_m_s(rig):.4f} m/s after {limit_cycles} cycles")


# ------------------------------------------------------------------ NMT reset, 0x6007


def test_reset_communication_stops_on_the_ramp_with_emcy_then_bootup(moving: Rig) -> None:
    rig = moving
    rig.send(0x000, bytes((0x82, NODE)))
    assert rig.drive.poll(rig.t_ns) is False
    got = frames_of(rig.collect())
    assert got == [(0x080 + NODE, EMCY_8100), BOOTUP]  # EMCY first, then the boot-up
    assert rig.drive.nmt_state is NmtState.PRE_OPERATIONAL
    assert rig.drive.state is State.FAULT_REACTION_ACTIVE
    n = run_to_standstill(rig, RAMP_CYCLES + SLACK_CYCLES, rig.rpdo1(0x0F, 0))
    assert n <= RAMP_CYCLES + SLACK_CYCLES
    for _ in range(SLACK_CYCLES):
        rig.cycle(rig.rpdo1(0x0F, 0))  # RPDOs are ignored in pre-operational
    assert rig.drive.state is State.FAULT
    assert speed_m_s(rig) < 1e-3


def test_reset_node_ramps_then_boots_with_the_power_stage_off(moving: Rig) -> None:
    rig = moving
    rig.send(0x000, bytes((0x81, NODE)))
    assert rig.drive.poll(rig.t_ns) is False
    assert frames_of(rig.collect()) == [(0x080 + NODE, EMCY_8100)]
    frames: list[tuple[int, bytes]] = []
    for n in range(1, RAMP_CYCLES + 2 * SLACK_CYCLES):
        frames += frames_of(rig.cycle())
        if BOOTUP in frames:
            break
    assert frames == [BOOTUP]  # pre-operational: no TPDO; the boot-up ends the ramp
    assert n <= RAMP_CYCLES + 2 * SLACK_CYCLES
    assert speed_m_s(rig) < 1e-3
    assert rig.drive.state is State.SWITCH_ON_DISABLED
    assert rig.drive.nmt_state is NmtState.PRE_OPERATIONAL
    assert rig.fw.commands[-1][0].name == "OFF"


@pytest.mark.parametrize("command", [0x81, 0x82])
def test_reset_while_not_powered_only_boots(command: int) -> None:
    rig = Rig()
    try:
        rig.collect()
        rig.send(0x000, bytes((command, NODE)))
        assert rig.drive.poll(rig.t_ns) is False
        assert frames_of(rig.collect()) == [BOOTUP]
    finally:
        rig.close()


def test_nmt_stop_takes_the_default_abort_reaction(moving: Rig) -> None:
    rig = moving
    # The shipped EDS has no 0x6007: the drive reacts as with the CiA 402 default 1.
    assert (0x6007, 0) not in rig.drive.od
    rig.send(0x000, bytes((0x02, NODE)))  # NMT stop takes the same reaction
    assert rig.drive.poll(rig.t_ns) is False
    assert emcy_frames(rig.collect()) == []  # EMCY is silent in stopped (CiA 301)
    assert rig.drive.state is State.FAULT_REACTION_ACTIVE


# ------------------------------------------------------------------ halt (controlword bit 8)


def test_halt_bit_stops_on_the_ramp_and_resumes(moving: Rig) -> None:
    rig = moving
    # The shipped EDS has no 0x605D / 0x6084: the halt ramps with the quick-stop 0x6085.
    assert (0x605D, 0) not in rig.drive.od
    n = run_to_standstill(rig, RAMP_CYCLES + SLACK_CYCLES, rig.rpdo1(0x010F, 0))
    assert RAMP_CYCLES - 2 <= n <= RAMP_CYCLES + SLACK_CYCLES  # a ramp, not a coast or a jump
    for _ in range(SLACK_CYCLES):
        frames = rig.cycle(rig.rpdo1(0x010F, 0))
    status = rig.tpdo1(frames)[0]
    assert rig.drive.state is State.OPERATION_ENABLED
    assert status & 0x046F == 0x0427  # Operation enabled + bit 10 target reached
    assert speed_m_s(rig) < 1e-3
    mode, _, velocity_target = rig.fw.commands[-1][:3]
    assert mode.name == "CSV" and velocity_target == 0.0  # holds standstill, powered
    # Halt cleared: the 0.1 m/s target of 0x60FF is tracked again.
    for _ in range(100):
        frames = rig.cycle(rig.rpdo1(0x000F, 0))
    assert speed_m_s(rig) == pytest.approx(V0_M_S, rel=1e-2)
    assert not rig.tpdo1(frames)[0] & 0x0400
    assert emcy_frames(rig.frames) == []  # halt is no error


# ------------------------------------------------------------------ restricted COB-IDs


@pytest.mark.parametrize(
    ("index", "sub", "cob_id", "abort"),
    [
        # SDO abort (0x80), object 0x1005:00, code 0x06090030 (value range exceeded).
        (0x1005, 0, 0x0000_0601, "8005100030000906"),
        (0x1014, 0, 0x0000_0701, "8014100030000906"),
        (0x1014, 0, 0x8000_0000, "8014100030000906"),  # CAN-ID 0x000 (NMT)
        (0x1400, 1, 0x8000_0581, "8000140130000906"),
        (0x1800, 1, 0x8000_0110, "8000180130000906"),
        (0x1800, 1, 0x8000_07E5, "8000180130000906"),
    ],
)
def test_restricted_can_id_is_refused_with_abort(index: int, sub: int, cob_id: int,
                                                  abort: str) -> None:
    rig = Rig()
    try:
        rig.collect()
        before = rig.drive.od.get(index, sub)
        assert rig.sdo_write(index, sub, struct.pack("<I", cob_id)) == bytes.fromhex(abort)
        assert rig.drive.od.get(index, sub) == before
        # The SDO channel still answers (SYNC 0x601 took it over before).
        assert rig.sdo(upload_request(0x1005, 0))[:1] == b"\x43"
        assert rig.drive.poll(rig.t_ns) is False
    finally:
        rig.close()


def test_unrestricted_sync_cob_id_is_taken() -> None:
    rig = Rig()
    try:
        rig.collect()
        assert rig.sdo_write(0x1005, 0, struct.pack("<I", 0x81))[:1] == b"\x60"
        rig.send(0x081, b"")
        assert rig.drive.poll(rig.t_ns) is True
    finally:
        rig.close()


# ------------------------------------------------------------------ SYNC length


@pytest.mark.parametrize("data", [b"\x01", b"\x01\x02", bytes(8)])
def test_sync_with_data_is_ignored_and_counted(data: bytes) -> None:
    # The shipped EDS has no 0x1019: only the 0-byte SYNC is a SYNC (CiA 301 §7.2.5).
    rig = Rig()
    try:
        rig.collect()
        assert (0x1019, 0) not in rig.drive.od
        rig.send(0x080, data)
        assert rig.drive.poll(rig.t_ns) is False
        assert rig.drive.counters.sync_bad_length == 1
        assert rig.drive.counters.syncs == 0
        rig.send(0x080, b"")
        assert rig.drive.poll(rig.t_ns) is True
        assert rig.drive.counters.syncs == 1
    finally:
        rig.close()


# ------------------------------------------------------------------ SDO download buffer


def test_endless_segmented_download_aborts_out_of_memory() -> None:
    rig = Rig()
    try:
        rig.collect()
        server = rig.drive.sdo
        # The shipped EDS has strings (0x1008): the limit is 64 KiB.
        assert server.max_download_bytes == 65536
        # Segmented download of 0x6040 without size indication (command 0x20).
        assert rig.sdo(bytes.fromhex("2040600000000000"))[:1] == b"\x60"
        toggle, answer = 0, b""
        for _ in range(65536 // 7 + 1):
            answer = server.handle(bytes(((toggle << 4),)) + bytes(7)) or b""
            if answer[:1] == b"\x80":
                break
            toggle ^= 1
        # SDO abort of 0x6040:00 with 0x05040005 (out of memory), buffer never past 64 KiB.
        assert answer == bytes.fromhex("8040600005000405")
        assert server.last_abort == (0x6040, 0, 0x05040005)
        assert rig.sdo(upload_request(0x6040, 0))[:1] == b"\x4b"  # the channel still works
    finally:
        rig.close()


# ------------------------------------------------------------------ mode switch, 0x6060


def test_a_mode_whose_target_no_rpdo_carries_is_refused_while_powered(moving: Rig) -> None:
    rig = moving
    # CST (10): its target 0x6071 is in no valid RPDO (RPDO1 carries 0x6040 + 0x607A).
    # SDO abort, 0x6060:00, 0x08000022 (not in the present device state)
    assert rig.sdo_write(0x6060, 0, bytes((10,))) == bytes.fromhex("8060600022000008")
    assert rig.drive.od.get(0x6060) == 9
    for _ in range(20):  # the axis goes on at its speed in CSV
        rig.cycle(rig.rpdo1(0x0F, 0))
    assert speed_m_s(rig) == pytest.approx(V0_M_S, rel=1e-2)
    # CSP (8): 0x607A is in RPDO1, so the switch is taken
    assert rig.sdo_write(0x6060, 0, bytes((8,))) == bytes.fromhex("6060600000000000")


def test_a_mode_switch_with_the_power_stage_off_is_accepted() -> None:
    rig = Rig()
    try:
        assert rig.sdo_write(0x6060, 0, bytes((10,))) == bytes.fromhex("6060600000000000")
        assert rig.drive.od.get(0x6060) == 10
    finally:
        rig.close()
