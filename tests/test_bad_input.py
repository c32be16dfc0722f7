"""Bad input through the whole stack: a clear error naming the value, no crash, a safe axis,
and the partial recording kept (docs/architecture.md "Errors")."""

from __future__ import annotations

import math
from pathlib import Path

import can
import numpy as np
import pytest

from cosim.cli import EXIT_BUILD, EXIT_USAGE, main
from cosim.commissioning.session import CommissioningSession
from cosim.errors import CommissioningError, ScenarioError
from cosim.rerun_read import read_recording, read_text_log
from cosim.scenario import load_scenario
from drivers.cia402 import OperationMode, State


def _session(tmp_path: Path, *overrides: str) -> CommissioningSession:
    sc = load_scenario("ballscrew", list(overrides))
    return CommissioningSession(sc, tmp_path, entity="/ballscrew/x", blueprint_images=[],
                                total_sim_s=1.0, progress=False)


# ----------------------------------------------------------------------------- scenario


def test_malformed_scenario_file_names_the_line(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text("[drive]\nnode_id = = 3\n")
    assert main(["run", str(bad), "--out", str(tmp_path / "o")]) == EXIT_USAGE
    err = capsys.readouterr().err
    assert "bad.toml" in err and "line 2" in err
    assert not (tmp_path / "o").exists()  # nothing simulated, nothing written


@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("drive.gainz.Kp=1", "drive.gainz"),
        ("drive.gains.Kp=-5", "drive.gains.Kp = -5"),
        ("experiments.move.v_max_m_s=\"fast\"", "experiments.move.v_max_m_s"),
        ("timing.bus_cycle_us=1100", "timing.bus_cycle_us = 1100"),
        ("experiments.mechanics.f_end_Hz=9000", "Nyquist"),
        ("experiments.move.position_feedback=\"laser\"", "laser"),
        ("plant.J_mm=1", "plant.J_mm"),
    ],
)
def test_bad_scenario_value_is_named(tmp_path: Path, capsys, override: str, named: str) -> None:
    rc = main(["run", "ballscrew", "--out", str(tmp_path / "o"), "--no-progress",
               "--set", override])
    assert rc == EXIT_USAGE
    assert named in capsys.readouterr().err


def test_bad_plant_parameter_is_refused_by_the_fmu_and_named(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match=r"J_m = -0.001 must be > 0"):
        _session(tmp_path, "plant.J_m=-1e-3")


def test_nan_in_a_scenario_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="experiments.move.distance_m = nan"):
        load_scenario("ballscrew", ["experiments.move.distance_m=nan"])


# ----------------------------------------------------------------------------- compiler


def test_missing_c_compiler_gives_a_clear_error(tmp_path: Path, monkeypatch, capsys) -> None:
    monkeypatch.setenv("CC", str(tmp_path / "no-such-cc"))
    rc = main(["build-fmus", "--out", str(tmp_path / "fmus")])
    assert rc == EXIT_BUILD
    assert "no-such-cc" in capsys.readouterr().err
    assert not list((tmp_path).glob("fmus/*.fmu"))


# ----------------------------------------------------------------------------- frames


def test_wrong_dlc_and_unknown_cob_id_are_ignored_and_counted(tmp_path: Path) -> None:
    with _session(tmp_path) as s:
        s.configure(OperationMode.CSV)
        s.enable()
        rogue = can.Bus(interface="virtual", channel=s.machine.spec.channel,
                        ignore_config=True, preserve_timestamps=True)
        try:
            counters = s.machine.drive.counters
            short_before, unknown_before = counters.rpdo_too_short, counters.unknown_cob_id
            # 1 byte on the CSV RPDO (RPDO2, 0x301: 6 bytes): too short
            rogue.send(can.Message(arbitration_id=0x301, data=b"\x0f", is_extended_id=False))
            rogue.send(can.Message(arbitration_id=0x17F, data=bytes(8), is_extended_id=False))
            s.run(20)
            assert counters.rpdo_too_short == short_before + 1
            assert counters.unknown_cob_id == unknown_before + 1
            assert s.cnc.axis.enabled  # the drive kept running
        finally:
            rogue.shutdown()
        s.stop()


# ----------------------------------------------------------------------------- NaN target


def test_nan_target_stops_the_axis_and_keeps_the_recording(tmp_path: Path) -> None:
    with _session(tmp_path) as s:
        s.configure(OperationMode.CSV)
        s.enable()

        def program(t_ns: int, actual) -> float:
            # 20 mm/s, then a NaN setpoint 50 ms later (a bug in the user's interpolator).
            return 0.02 if t_ns - t_start < 50_000_000 else math.nan

        t_start = s.master.clock.time_ns
        with pytest.raises(CommissioningError, match="nan"):
            s.run(200, program)
        plant = s.machine.plant
        assert abs(plant.output("v_table")) < 1e-4  # the quick stop brought it to rest
        # Quick stop option 2 (0x605A default): ramp, then Switch on disabled (CiA 402
        # transitions 11 and 12).
        assert s.machine.drive.state is State.SWITCH_ON_DISABLED
        numbers = [n for _, n in s.machine.drive.transitions]
        assert numbers[-2:] == [11, 12]
        t_fault = s.master.clock.time_ns
        s.stop(CommissioningError("nan"))
    data = read_recording(tmp_path / "recording.rrd", "/ballscrew/**")
    t, v = data["/ballscrew/x/velocity"]
    assert t[-1] == t_fault  # everything up to the stop is in the file
    assert np.max(v) > 0.015  # the move before the fault is there
    events = read_text_log(tmp_path / "recording.rrd", "/ballscrew/events")
    assert any("nan" in text for text in events.texts)


# ----------------------------------------------------------------------------- fault


def test_following_error_fault_emcy_axis_stopped_then_reset(tmp_path: Path) -> None:
    # CSP with a 0x6065 window of 20 µm: a step of the position target far beyond it faults.
    with _session(tmp_path, "drive.following_error_window_m=2e-5",
                  "drive.following_error_timeout_ms=2") as s:
        s.configure(OperationMode.CSP)
        s.enable()
        x0 = s.cnc.axis.actual.position_m
        t0 = s.master.clock.time_ns

        def ramp(t_ns: int, actual) -> float:
            # 0.1 m/s: the drive's CSP loop (Kv_pos 30 1/s) lags ~3 mm, far beyond 20 µm.
            return x0 + 0.1 * (t_ns - t0) * 1e-9

        with pytest.raises(CommissioningError, match="faulted"):
            s.run(300, ramp)
        drive = s.machine.drive
        assert drive.state is State.FAULT
        assert any(m.code == 0x8611 for m in s.cnc.axis.emcy)
        assert abs(s.machine.plant.output("v_table")) < 1e-3  # the axis is stopped
        # Fault reset (0x6040 bit 7 edge) and re-enable through the cyclic controlword.
        s.enable(max_cycles=200)
        assert drive.state is State.OPERATION_ENABLED
        s.stop()

