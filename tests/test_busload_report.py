"""Scenario bus load (cosim.busload_report): the budget of the drives as brought up, the
table, the ``cosim busload`` command and the summary/report entry, against hand counts.

Hand counts (worst-case stuffing, drivers.busload docstring), 11-bit IDs:
classic SYNC 0 B 55, heartbeat 1 B 65, RPDO 6 B 115, RPDO 4 B (CST) 95, TPDO 8 B 135 bits;
CAN FD with BRS: nominal 34 bits, data 93 (6 B), 113 (8 B), 193 (16 B) bits.
"""

from __future__ import annotations

import argparse
import json
import warnings
from pathlib import Path

import pytest

from cosim.busload_report import (
    EXIT_DOES_NOT_FIT,
    EXIT_FITS,
    configured_row,
    cycle_budget,
    load_table,
    register,
    report_parts,
    rows_from_entry,
    run_busload,
    run_entry,
    scenario_load_table,
)
from cosim.cnc.drive_config import DriveConfig
from cosim.errors import ScenarioError
from cosim.machines import load_machine
from cosim.scenario import load_scenario
from drivers.busload import (
    LOAD_TABLE_HEADER,
    PACKING_TPDOS_PACKED,
    BusConfiguration,
    BusCycleWarning,
    BusLoadRow,
)
from drivers.cia402 import OperationMode


@pytest.fixture(scope="module")
def two_drives() -> list[DriveConfig]:
    """The rackpinion pair as its session brings them up: nodes 1 and 2 in CSV, 1 ms,
    heartbeat 100 ms, the EDS default PDOs (the CSV RPDO2 6 B, TPDO1 and TPDO2 8 B)."""
    return [DriveConfig(node_id=1), DriveConfig(node_id=2)]


def _row(rows: list[BusLoadRow], label: str, packed: bool = False) -> BusLoadRow:
    return next(r for r in rows if r.configuration == label
                and (r.packing == PACKING_TPDOS_PACKED) == packed)


def test_budget_of_two_drives(two_drives: list[DriveConfig]) -> None:
    b = cycle_budget(two_drives, names=["master", "slave"])
    assert b.cycle_us == pytest.approx(1000.0)
    assert [(f.name, f.n_bytes, f.period_s) for f in b.services] == [
        ("SYNC", 0, 1e-3), ("master.heartbeat", 1, 0.1), ("slave.heartbeat", 1, 0.1)]
    assert [(f.name, f.n_bytes) for f in b.pdos] == [
        ("master.RPDO2", 6), ("master.TPDO1", 8), ("master.TPDO2", 8),
        ("slave.RPDO2", 6), ("slave.TPDO1", 8), ("slave.TPDO2", 8)]
    assert b.pack_groups == (("master.TPDO1", "master.TPDO2"), ("slave.TPDO1", "slave.TPDO2"))
    # the CNC heartbeat only when asked for: one frame for the shared CNC node 0x7F
    with_cnc = cycle_budget(two_drives, cnc_heartbeat_ms=50)
    assert [(f.name, f.period_s) for f in with_cnc.services[-1:]] == [("CNC127.heartbeat", 0.05)]


def test_rackpinion_two_drive_budget_on_classic_1_Mbit(two_drives: list[DriveConfig]) -> None:
    b = cycle_budget(two_drives)
    with pytest.warns(BusCycleWarning) as record:
        rows = load_table(b, BusConfiguration(1_000_000))
    r = configured_row(rows)
    # per cycle SYNC 55 + 2·(115 + 2·135) = 825 bits = 825 µs -> 82.5 %, and two heartbeats
    # of 65 µs per 100 ms -> 0.13 %: 82.63 % > 80 %. Worst case 825 + 130 = 955 µs ≤ 1 ms:
    # it is the load margin, not the cycle, that fails.
    assert r.configuration == "classic 1 Mbit/s"
    assert r.load_percent == pytest.approx(82.63)
    assert r.worst_case_us == pytest.approx(955.0)
    assert r.frames_per_cycle == 9
    assert not r.fits and r.verdict == "no: load 82.63 % > 80 %"
    messages = [str(w.message) for w in record]
    assert ("classic 1 Mbit/s (per PDO): the 1000 µs cycle does not fit: worst case 955.0 µs, "
            "load 82.63 % (limit 80 %)") in messages
    # 125 k, 250 k, 500 k, 800 k, 1 M and FD 500 k / 2 M per PDO do not fit
    assert len(messages) == 6
    assert any(m.startswith("FD 500 kbit/s / 2 Mbit/s (per PDO)") for m in messages)
    assert not any("1 Mbit/s / 5 Mbit/s" in m for m in messages)


def test_rackpinion_two_drive_budget_on_fd_1M_5M(two_drives: list[DriveConfig]) -> None:
    rows = load_table(cycle_budget(two_drives), BusConfiguration(1_000_000), warn=False)
    per_pdo = _row(rows, "FD 1 Mbit/s / 5 Mbit/s")
    # RPDO 34 + 93/5 = 52.6 µs, TPDO 34 + 113/5 = 56.6 µs, SYNC 55 µs (classic):
    # 55 + 2·(52.6 + 2·56.6) = 386.6 µs -> 38.66 % + 0.13 %; worst 386.6 + 130 = 516.6 µs
    assert per_pdo.load_percent == pytest.approx(38.79)
    assert per_pdo.worst_case_us == pytest.approx(516.6)
    assert per_pdo.fits
    packed = _row(rows, "FD 1 Mbit/s / 5 Mbit/s", packed=True)
    # each drive's TPDOs in one 16-byte frame: 34 + 193/5 = 72.6 µs;
    # 55 + 2·(52.6 + 72.6) = 305.4 µs -> 30.54 % + 0.13 %; worst 435.4 µs, 7 frames
    assert packed.load_percent == pytest.approx(30.67)
    assert packed.worst_case_us == pytest.approx(435.4)
    assert packed.frames_per_cycle == 7
    # FD 500 k / 2 M per PDO: SYNC 110 + 2·(114.5 + 2·124.5) = 837 µs, + 260 µs heartbeats
    slow = _row(rows, "FD 500 kbit/s / 2 Mbit/s")
    assert slow.worst_case_us == pytest.approx(1097.0) and not slow.fits
    assert _row(rows, "FD 500 kbit/s / 2 Mbit/s", packed=True).fits


def test_budget_refuses_mixed_cycles_and_bad_names(two_drives: list[DriveConfig]) -> None:
    with pytest.raises(ScenarioError, match=r"different bus cycles \[1000, 2000\]"):
        cycle_budget([two_drives[0], DriveConfig(node_id=3, cycle_us=2000)])
    with pytest.raises(ScenarioError, match="1 names for 2 drives"):
        cycle_budget(two_drives, names=["x"])
    with pytest.raises(ScenarioError, match="at least one"):
        cycle_budget([])


def test_shipped_ballscrew_table() -> None:
    _, rows = scenario_load_table(load_scenario("ballscrew"), OperationMode.CSV,
                                  warn=False)
    mine = configured_row(rows)
    # SYNC 55 + RPDO 115 + 2·TPDO 135 = 440 µs at 1 Mbit/s, + 65 µs drive heartbeat per
    # 100 ms and 65 µs CNC heartbeat (cnc.heartbeat_ms) per 50 ms: 44.065 + 0.13 %; worst
    # case with both heartbeats in the cycle 440 + 2·65 = 570 µs
    assert (mine.configuration, mine.load_percent, mine.worst_case_us) == (
        "classic 1 Mbit/s", pytest.approx(44.195), pytest.approx(570.0))
    assert mine.fits
    slow = _row(rows, "classic 125 kbit/s")
    assert (slow.load_percent, slow.worst_case_us, slow.fits) == (
        pytest.approx(353.56), pytest.approx(4560.0), False)
    assert len(rows) == 5 + 2 * 6


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="cosim")
    register(parser.add_subparsers(dest="command", required=True), load_machine)
    return parser.parse_args(["busload", *argv])


def test_command_ballscrew_fits_and_prints_the_table(capsys: pytest.CaptureFixture[str]) -> None:
    args = _args("ballscrew")
    assert args.func is run_busload and args.mode == "CSV"
    with pytest.warns(BusCycleWarning, match="classic 125 kbit/s"):
        assert run_busload(args) == EXIT_FITS
    out = capsys.readouterr().out
    assert "| " + " | ".join(LOAD_TABLE_HEADER) + " |" in out
    assert ("| classic 1 Mbit/s (configured) | per PDO | 6 | 44.20 | 570.0 | 1000 | yes |"
            in out)
    assert out.strip().endswith("configured classic 1 Mbit/s: fits")


def test_command_ballscrew_at_125_kbit_exits_1(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.warns(BusCycleWarning) as record:
        code = run_busload(_args("ballscrew", "--set", "bus.bitrate=125000"))
    assert code == EXIT_DOES_NOT_FIT
    assert any("classic 125 kbit/s" in str(w.message) and "4560.0 µs" in str(w.message)
               for w in record)
    out = capsys.readouterr().out
    assert "| classic 125 kbit/s (configured) | per PDO | 6 | 353.56 | 4560.0 |" in out


def test_command_cst_counts_the_4_byte_rpdo(capsys: pytest.CaptureFixture[str]) -> None:
    # CST RPDO: controlword + target torque, 4 bytes = 95 bits; a non-standard 400 kbit/s
    # configured rate gets its own first row: (55 + 95 + 270) bits / 400 kbit/s = 1050 µs
    # (105 % + 0.1625 % drive heartbeat + 0.325 % CNC heartbeat), worst (420 + 2·65) / 0.4 =
    # 1375 µs; at 1 Mbit/s 42.195 % and 550 µs.
    with pytest.warns(BusCycleWarning, match="classic 400 kbit/s"):
        code = run_busload(_args("ballscrew", "--mode", "CST", "--set", "bus.bitrate=400000"))
    assert code == EXIT_DOES_NOT_FIT
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("| classic")]
    assert lines[0].startswith("| classic 400 kbit/s (configured) | per PDO | 6 | 105.49 | 1375.0 |")
    assert lines[5].startswith("| classic 1 Mbit/s | per PDO | 6 | 42.20 | 550.0 |")


def test_command_pressbrake_fits_its_1_Mbit_not_500_k(capsys: pytest.CaptureFixture[str]) -> None:
    """Both cylinders map TPDO1 only (``axes[i].tpdo``): SYNC 55 + 2 · (RPDO1 115 + TPDO1
    135) bits = 555 µs, plus three heartbeats of 65 µs in the worst cycle = 750 µs."""
    assert run_busload(_args("pressbrake")) == 0
    out = capsys.readouterr().out
    assert "drive node(s) 1, 2 in CSV, 1000 µs cycle, 4 PDOs" in out
    assert "| classic 1 Mbit/s (configured) | per PDO | 8 | 55.76 | 750.0 | 1000 | yes |" \
        in out.splitlines()
    assert out.strip().endswith("configured classic 1 Mbit/s: fits")
    with pytest.warns(BusCycleWarning, match="classic 500 kbit/s"):
        assert run_busload(_args("pressbrake", "--set", "bus.bitrate=500000")) \
            == EXIT_DOES_NOT_FIT
    assert capsys.readouterr().out.strip().endswith(
        "configured classic 500 kbit/s: no: worst case 1500.0 µs > 1000 µs cycle, "
        "load 111.52 % > 80 %")


def test_command_rackpinion_fits_its_1_Mbit(capsys: pytest.CaptureFixture[str]) -> None:
    """The slave drive maps TPDO1 only (``axes[1].tpdo``): 9 frames in the worst cycle."""
    assert run_busload(_args("rackpinion")) == 0
    out = capsys.readouterr().out
    assert "drive node(s) 1, 2 in CSV, 1000 µs cycle, 5 PDOs" in out
    assert "| classic 1 Mbit/s (configured) | per PDO | 9 | 69.26 | 885.0 | 1000 | yes |" \
        in out.splitlines()
    assert out.strip().endswith("configured classic 1 Mbit/s: fits")


def test_command_refuses_an_unknown_scenario() -> None:
    with pytest.raises(ScenarioError, match="nosuch"):
        run_busload(_args("nosuch"))


def test_run_entry_round_trips_through_json(two_drives: list[DriveConfig]) -> None:
    # the run warns only on its own bus: here 1 Mbit/s, 82.63 %
    with pytest.warns(BusCycleWarning) as record:
        entry = run_entry(two_drives, 1_000_000)
    assert [str(w.message).split(" (")[0] for w in record] == ["classic 1 Mbit/s"]
    back = json.loads(json.dumps(entry))
    assert back["cycle_us"] == 1000.0 and back["load_limit_percent"] == 80.0
    assert [f["name"] for f in back["frames"][:3]] == ["SYNC", "node1.heartbeat",
                                                       "node2.heartbeat"]
    rows = rows_from_entry(back)
    assert rows == load_table(cycle_budget(two_drives), BusConfiguration(1_000_000), warn=False)
    text, table = report_parts(back)
    assert "6 PDOs, SYNC, 2 heartbeat(s)" in text and "80 %" in text
    md = table.markdown().splitlines()
    assert len(md) == 2 + len(rows)
    assert md[6] == ("| classic 1 Mbit/s (configured) | per PDO | 9 | 82.63 | 955.0 | 1000 | "
                     "no: load 82.63 % > 80 % |")
    with pytest.raises(ScenarioError, match="malformed"):
        rows_from_entry({"rows": [{"configuration": "x"}]})


def test_run_entry_is_quiet_when_the_configured_bus_fits() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        entry = run_entry([DriveConfig(node_id=1)], 1_000_000)
    assert configured_row(rows_from_entry(entry)).fits


def test_pressbrake_run_writes_the_table_into_summary_and_report(tmp_path: Path) -> None:
    # The shortest of the three runs (about 5 s); the ballscrew and rackpinion runs call the
    # same run_entry / report_section (see their commissioning tests for the run itself).
    from cosim.machines import run_commissioning

    sc = load_scenario("pressbrake", ["output.rerun=false", "output.bus_log=false"])
    with warnings.catch_warnings():
        warnings.simplefilter("error", BusCycleWarning)  # its own bus fits: no warning
        result = run_commissioning(sc, tmp_path, progress=False)
    data = json.loads((tmp_path / "summary.json").read_text())
    # the existing bus keys are unchanged beside the new entry
    assert set(data["bus"]) == {"bitrate", "load_percent", "frames", "axes"}
    rows = rows_from_entry(data["bus_load_table"])
    # two CSP axes at 1 ms, TPDO1 only: SYNC 55 + 2·(115 + 135) bits, 2 drive heartbeats
    # and the CNC's
    mine = configured_row(rows)
    assert (mine.load_percent, mine.worst_case_us, mine.fits) == (
        pytest.approx(55.76), pytest.approx(750.0), True)
    assert rows == scenario_load_table(sc, OperationMode.CSP, warn=False)[1]
    report = (tmp_path / "report.md").read_text()
    bus = report[report.index("## Bus"):report.index("## Commissioning log")]
    assert ("| classic 1 Mbit/s (configured) | per PDO | 8 | 55.76 | 750.0 | 1000 | yes |"
            in bus)
    assert "| FD 1 Mbit/s / 5 Mbit/s | per PDO | 8 | 27.60 | 468.4 | 1000 | yes |" in bus
    assert result.summary["bus_load_table"]["cycle_us"] == 1000.0


def test_validate_refuses_a_machine_whose_traffic_does_not_fit_its_bus(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from cosim.cli import main
    from cosim.exit_codes import EXIT_CHECK_FAILED, EXIT_OK
    from cosim.scenario import scenario_path

    text = scenario_path("pressbrake").read_text()
    slow = tmp_path / "slow_bus.toml"
    slow.write_text(text.replace("bitrate = 1000000", "bitrate = 500000"))
    assert main(["validate", str(slow)]) == EXIT_CHECK_FAILED
    line = next(ln for ln in capsys.readouterr().out.splitlines() if ln.startswith("machine"))
    assert line == (
        f"machine file {slow}: its cyclic traffic does not fit its bus (bus classic 500 kbit/s:"
        " 111.52 % load (limit 80 %), worst-case cycle 1500 µs of 1000 µs; no: worst case "
        "1500.0 µs > 1000 µs cycle, load 111.52 % > 80 %); `cosim busload "
        f"{slow}` shows the configurations that fit")
    assert main(["validate", "pressbrake"]) == EXIT_OK
    assert ("machine file pressbrake: ok (bus classic 1 Mbit/s: 55.76 % load (limit 80 %), "
            "worst-case cycle 750 µs of 1000 µs)") in capsys.readouterr().out


def test_a_run_on_a_bus_that_does_not_fit_fails_its_verdict(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The press brake at 500 kbit/s runs (the bus-load meter warns) and exits 1: the bus fit
    is one of its criteria, with every other one met."""
    from cosim.cli import main
    from cosim.exit_codes import EXIT_CHECK_FAILED

    out = tmp_path / "slow"
    args = ["run", "pressbrake", "--out", str(out), "--no-progress", "--set",
            "bus.bitrate=500000", "--set", "output.rerun=false", "--set", "output.bus_log=false"]
    assert main(args) == EXIT_CHECK_FAILED
    summary = json.loads((out / "summary.json").read_text())
    failed = [v["criterion"] for v in summary["verdicts"] if not v["passed"]]
    assert failed == ["bus fit on classic 500 kbit/s: cyclic load",
                      "bus fit on classic 500 kbit/s: worst-case cycle time"]
    assert summary["ok"] is False
    assert "FAILED criteria: bus fit on classic 500 kbit/s" in capsys.readouterr().out
