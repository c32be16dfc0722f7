"""The DBC generated from the effective PDO mapping decodes a trace of a real run.

A short ballscrew session (CSV bring-up over SDO, enable, 300 cycles of a ±50 mm/s velocity
program) writes its bus trace; every TPDO frame read back with ``can.LogReader`` is decoded
with the DBC and compared with what the CNC decoded from the same frame. A second run with a
remapped TPDO set checks that the DBC follows the mapping.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections import defaultdict
from pathlib import Path

import can
import cantools
import pytest

from cosim.cli import EXIT_OK, EXIT_USAGE, main
from cosim.cnc.dbc import build_database, identifier, write_dbc
from cosim.cnc.drive_config import DriveConfig
from cosim.commissioning.session import CommissioningSession
from cosim.errors import ScenarioError
from cosim.scenario import load_scenario
from drivers.cia402 import OperationMode

QUIET = ["output.rerun=false", "output.report=false"]
V_CMD_M_S = 0.05  # velocity program amplitude
PITCH_M = 0.020  # ballscrew.toml plant.h_p (docs/physics.md §1)
COUNTS = 1 << 20  # ballscrew.toml drive.encoder_counts
RATED_NM = 5.0  # ballscrew.toml drive.rated_torque_Nm
SCALE_RES_M = 1e-7  # ballscrew.toml drive.scale_resolution_m
#: A remapped TPDO set: the CNC's defaults rearranged, plus mode display, error code,
#: following error and a third TPDO.
REMAPPED_TPDO = (
    ((0x6041, 0, 16), (0x6064, 0, 32), (0x6061, 0, 8)),
    ((0x606C, 0, 32), (0x6077, 0, 16), (0x603F, 0, 16)),
    ((0x60E4, 1, 32), (0x60F4, 0, 32)),
)
#: DBC signal -> AxisActuals field (raw drive units) and the SI field it scales to.
RAW_FIELD = {
    "Statusword": ("statusword", None),
    "Position_actual_value": ("position_inc", "position_m"),
    "Velocity_actual_value": ("velocity_inc_s", "velocity_m_s"),
    "Torque_actual_value": ("torque_permille", "torque_Nm"),
    "Additional_position_actual_value_1": ("scale_inc", "scale_position_m"),
    "Following_error_actual_value": ("following_error_inc", None),
    "Error_code": ("error_code", None),
    "Modes_of_operation_display": ("mode_display", None),
}
_ACTUAL_FIELDS = sorted({f for pair in RAW_FIELD.values() for f in pair if f} | {"time_s"})


@dataclasses.dataclass
class Run:
    trace: Path
    configs: list[DriveConfig]
    actuals: dict[float, dict[str, float | int | None]]  # by TPDO time, s
    targets_m_s: dict[float, float]  # program target by RPDO time, s


def _program(t_ns: int) -> float:
    # +50 mm/s for 100 ms, then −50 mm/s: a velocity program that moves and reverses
    return V_CMD_M_S if (t_ns // 100_000_000) % 2 == 0 else -V_CMD_M_S


def _run(out: Path, tpdo: tuple | None = None) -> Run:
    sc = load_scenario("ballscrew", QUIET)

    class Session(CommissioningSession):
        def drive_config(self, mode, acc_gain_s=0.0, axis=0):  # type: ignore[override]
            config = super().drive_config(mode, acc_gain_s, axis)
            return config if tpdo is None else dataclasses.replace(config, tpdo=tpdo)

    session = Session(sc, out, entity="/ballscrew/x", blueprint_images=[], total_sim_s=1.0,
                      progress=False)
    actuals: dict[float, dict[str, float | int | None]] = {}
    targets: dict[float, float] = {}

    def program(t_ns: int, a) -> float:
        # keyed by time in whole µs: the candump .log keeps 6 decimals
        actuals[round(a.time_s, 6)] = {f: getattr(a, f) for f in _ACTUAL_FIELDS}
        targets[round(t_ns * 1e-9, 6)] = target = _program(t_ns)
        return target

    with session:
        session.configure(OperationMode.CSV)
        session.enable()
        session.run(300, program)
        configs = [ax.config for ax in session.cnc.axes]
    return Run(out / "bus.log", configs, actuals, targets)


@pytest.fixture(scope="module")
def default_run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    return _run(tmp_path_factory.mktemp("dbc_default"))


@pytest.fixture(scope="module")
def remapped_run(tmp_path_factory: pytest.TempPathFactory) -> Run:
    return _run(tmp_path_factory.mktemp("dbc_remapped"), REMAPPED_TPDO)


def _reload(db: cantools.database.can.Database, tmp: Path) -> cantools.database.can.Database:
    """Through the DBC text and back, so the file itself is what is tested."""
    path = tmp / "bus.dbc"
    path.write_text(db.as_dbc_string(), encoding="cp1252")
    return cantools.database.load_file(str(path))


def _decoded_tpdos(run: Run, db) -> dict[float, dict[str, tuple[int | float, float]]]:
    """(raw, scaled) of every TPDO signal in the trace, merged per timestamp."""
    tpdo_ids = {m.frame_id for m in db.messages if m.name.startswith("TPDO")}
    out: dict[float, dict[str, tuple[int | float, float]]] = defaultdict(dict)
    for frame in can.LogReader(str(run.trace)):
        if frame.arbitration_id in tpdo_ids:
            raw = db.decode_message(frame.arbitration_id, frame.data, scaling=False)
            scaled = db.decode_message(frame.arbitration_id, frame.data)
            for name in raw:
                out[round(frame.timestamp, 6)][name] = (raw[name], scaled[name])
    return out


def _check_against_cnc(run: Run, db) -> int:
    decoded = _decoded_tpdos(run, db)
    matched = 0
    for t, actual in run.actuals.items():
        if math.isnan(t):
            continue
        signals = decoded[t]
        assert signals, f"no TPDO in the trace at t = {t} s"
        for name, (raw, scaled) in signals.items():
            raw_field, si_field = RAW_FIELD[name]
            assert raw == actual[raw_field], (t, name)
            if si_field is not None:
                # the DBC factor is the CNC's scaling; rel 1e-12 allows one ulp of difference
                # between x*(1/k) and x/k forms
                assert scaled == pytest.approx(actual[si_field], rel=1e-12, abs=1e-15), (t, name)
        matched += 1
    return matched


# ----------------------------------------------------------------------------- structure


def test_default_mapping_messages(tmp_path: Path) -> None:
    config = DriveConfig(1, mode=OperationMode.CSV, feed_constant_m_per_rev=PITCH_M,
                         encoder_counts_per_rev=COUNTS, rated_torque_Nm=RATED_NM,
                         scale_resolution_m=SCALE_RES_M)
    db = _reload(build_database([config]), tmp_path)
    m_per_inc = PITCH_M / COUNTS  # 1.9073e-8 m per increment
    tpdo1 = db.get_message_by_frame_id(0x181)
    assert [(s.name, s.start, s.length, s.is_signed) for s in tpdo1.signals] == [
        ("Statusword", 0, 16, False),
        ("Position_actual_value", 16, 32, True),
        ("Torque_actual_value", 48, 16, True),
    ]
    assert tpdo1.length == 8 and tpdo1.cycle_time == 1
    pos = tpdo1.get_signal_by_name("Position_actual_value")
    assert pos.scale == m_per_inc and pos.unit == "m"
    torque = tpdo1.get_signal_by_name("Torque_actual_value")
    assert torque.scale == pytest.approx(RATED_NM / 1000) and torque.unit == "N m"
    scale = db.get_message_by_frame_id(0x281).get_signal_by_name(
        "Additional_position_actual_value_1")
    assert scale.scale == SCALE_RES_M and scale.unit == "m" and scale.start == 32
    rpdo = db.get_message_by_frame_id(0x301)  # CSV: the EDS's own RPDO2
    assert rpdo.name == "RPDO2_node1"
    assert [(s.name, s.start, s.length) for s in rpdo.signals] == [
        ("Controlword", 0, 16), ("Target_velocity", 16, 32)]
    assert rpdo.get_signal_by_name("Target_velocity").unit == "m/s"
    for frame_id, name in ((0x000, "NMT"), (0x080, "SYNC"), (0x081, "EMCY_node1"),
                           (0x701, "Heartbeat_node1"), (0x77F, "Heartbeat_CNC_node127"),
                           (0x601, "SDO_request_node1"), (0x581, "SDO_response_node1")):
        assert db.get_message_by_frame_id(frame_id).name == name
    # an EMCY of CiA 402 "following error" (0x8611) with error register 0x20 (profile)
    emcy = db.decode_message(0x081, bytes([0x11, 0x86, 0x20, 0, 0, 0, 0, 0]))
    assert emcy == {"Error_code": 0x8611, "Error_register": 0x20, "Manufacturer_error": 0}
    assert str(db.decode_message(0x701, b"\x05")["NMT_state"]) == "operational"


@pytest.mark.parametrize(("mode", "cob_id", "name", "bits", "unit"), [
    (OperationMode.CSP, 0x203, "Target_position", 32, "m"),  # RPDO1
    (OperationMode.CST, 0x403, "Target_torque", 16, "N m"),  # RPDO3
])
def test_rpdo_follows_the_mode(mode: OperationMode, cob_id: int, name: str, bits: int,
                               unit: str) -> None:
    db = build_database([DriveConfig(3, mode=mode)])
    target = db.get_message_by_frame_id(cob_id).get_signal_by_name(name)
    assert (target.start, target.length, target.is_signed, target.unit) == (16, bits, True, unit)
    # −1 N m at 10 N m rated is −100 ‰ (DriveConfig default rated torque)
    if mode is OperationMode.CST:
        data = db.encode_message(cob_id, {"Controlword": 0x0F, "Target_torque": -1.0})
        assert data == bytes([0x0F, 0x00]) + (-100).to_bytes(2, "little", signed=True)


def test_two_drives_and_bad_node_ids() -> None:
    db = build_database([DriveConfig(1), DriveConfig(2)])
    ids = {m.frame_id for m in db.messages}
    assert {0x181, 0x182, 0x281, 0x282, 0x301, 0x302, 0x701, 0x702, 0x77F} <= ids
    assert sum(m.name.startswith("Heartbeat_CNC") for m in db.messages) == 1
    with pytest.raises(ScenarioError, match="node_id=1 is given 2 times"):
        build_database([DriveConfig(1), DriveConfig(1)])
    with pytest.raises(ScenarioError, match="0x701 of Heartbeat_CNC_node1 is already used by "
                       "Heartbeat_node1"):
        build_database([DriveConfig(2, cnc_node_id=1), DriveConfig(1)])
    with pytest.raises(ScenarioError, match="at least one"):
        build_database([])
    assert identifier("Additional position actual value 1") == "Additional_position_actual_value_1"
    with pytest.raises(ScenarioError, match="'§'"):
        identifier("§")


# ----------------------------------------------------------------------------- decoding


def test_dbc_decodes_the_trace_like_the_cnc(default_run: Run, tmp_path: Path) -> None:
    path = write_dbc(tmp_path / "ballscrew.dbc", default_run.configs)
    db = cantools.database.load_file(str(path))
    # every frame of the run (NMT, SDO bring-up, SYNC, PDOs, heartbeats) is in the DBC
    frames = list(can.LogReader(str(default_run.trace)))
    for frame in frames:
        db.decode_message(frame.arbitration_id, frame.data)
    assert _check_against_cnc(default_run, db) >= 290  # one record per cycle of the program

    # Physics, independent of the CNC's decoder: at the end of each 100 ms segment the
    # velocity loop holds the commanded ±50 mm/s (within 2 %), and the position moves by
    # the integral of the decoded velocity (within 2 % of the 5 mm travel of a segment).
    tpdos = _decoded_tpdos(default_run, db)
    times = sorted(tpdos)
    vel = {t: tpdos[t]["Velocity_actual_value"][1] for t in times}
    pos = {t: tpdos[t]["Position_actual_value"][1] for t in times}
    start = min(default_run.targets_m_s)  # the program's first cycle, s

    def settled(sign: int) -> list[float]:
        # TPDO times 90..100 ms into a whole segment of the program with that sign
        return [t for t in times if t - start > 0.1 and (t + 1e-9) % 0.1 > 0.09
                and _program(round(t * 1e9)) * sign > 0]

    for sign in (1, -1):
        ends = settled(sign)
        assert ends and vel[ends[-1]] == pytest.approx(sign * V_CMD_M_S, rel=0.02)
    integral = sum(vel[a] * (b - a) for a, b in itertools.pairwise(times))
    assert pos[times[-1]] - pos[times[0]] == pytest.approx(integral, abs=0.02 * 5e-3)

    # the RPDOs carry the program's targets (to one increment per second)
    rpdo = db.get_message_by_frame_id(0x301)
    seen = 0
    for frame in frames:
        t = round(frame.timestamp, 6)
        if frame.arbitration_id == 0x301 and t in default_run.targets_m_s:
            value = rpdo.decode(frame.data)["Target_velocity"]
            expected = default_run.targets_m_s[t]
            assert value == pytest.approx(expected, abs=PITCH_M / COUNTS)
            seen += 1
    assert seen >= 290
    heartbeats = [db.decode_message(f.arbitration_id, f.data)["NMT_state"]
                  for f in frames if f.arbitration_id == 0x701]
    assert str(heartbeats[-1]) == "operational"


def test_remapped_tpdo_is_in_the_dbc_and_decodes_its_trace(
    remapped_run: Run, default_run: Run, tmp_path: Path
) -> None:
    db = _reload(build_database(remapped_run.configs), tmp_path)
    default_db = build_database(default_run.configs)
    tpdo1 = db.get_message_by_frame_id(0x181)
    assert tpdo1.length == 7 != default_db.get_message_by_frame_id(0x181).length
    assert [(s.name, s.start, s.length, s.is_signed) for s in tpdo1.signals] == [
        ("Statusword", 0, 16, False),
        ("Position_actual_value", 16, 32, True),
        ("Modes_of_operation_display", 48, 8, True),
    ]
    tpdo2 = db.get_message_by_frame_id(0x281)
    assert [(s.name, s.start, s.length) for s in tpdo2.signals] == [
        ("Velocity_actual_value", 0, 32), ("Torque_actual_value", 32, 16),
        ("Error_code", 48, 16)]
    tpdo3 = db.get_message_by_frame_id(0x381)
    assert tpdo3.get_signal_by_name("Following_error_actual_value").unit == "m"
    with pytest.raises(KeyError):
        default_db.get_message_by_frame_id(0x381)

    assert _check_against_cnc(remapped_run, db) >= 290
    decoded = _decoded_tpdos(remapped_run, db)
    last = decoded[max(decoded)]
    assert last["Modes_of_operation_display"][0] == int(OperationMode.CSV)  # 9
    assert last["Error_code"][0] == 0
    # the following error of the velocity-controlled axis stays far inside the 2 mm window
    assert all(abs(v["Following_error_actual_value"][1]) < 2e-3 for v in decoded.values())
    # the default DBC does not fit the remapped TPDO1 (7 bytes, not 8)
    frame = next(f for f in can.LogReader(str(remapped_run.trace)) if f.arbitration_id == 0x181)
    with pytest.raises(cantools.database.DecodeError):
        default_db.decode_message(0x181, frame.data)


# ----------------------------------------------------------------------------- CLI


def test_cli_dbc_writes_the_scenario_mapping(tmp_path: Path, capsys) -> None:
    out = tmp_path / "b.dbc"
    assert main(["dbc", "ballscrew", "--out", str(out), "--mode", "CST"]) == EXIT_OK
    assert str(out) in capsys.readouterr().out
    db = cantools.database.load_file(str(out))
    torque = db.get_message_by_frame_id(0x401).get_signal_by_name("Target_torque")
    assert torque.scale == pytest.approx(RATED_NM / 1000)  # 5 N m rated: 1 ‰ = 5 mN m
    pos = db.get_message_by_frame_id(0x181).get_signal_by_name("Position_actual_value")
    assert pos.scale == pytest.approx(PITCH_M / COUNTS, rel=1e-12)
    # a scenario override reaches the DBC (the drive node-ID moves every COB-ID)
    assert main(["dbc", "ballscrew", "--out", str(out), "--set", "axes.0.node_id=5"]) == EXIT_OK
    assert cantools.database.load_file(str(out)).get_message_by_frame_id(0x185)
    with pytest.raises(SystemExit):  # argparse refuses a non-cyclic mode
        main(["dbc", "ballscrew", "--mode", "PP"])
    assert main(["dbc", "ballscrew", "--set", "axes.0.node_id=300"]) == EXIT_USAGE
