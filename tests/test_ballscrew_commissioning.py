"""The ballscrew commissioning through the whole stack, against docs/physics.md §1.

One run of ``cosim run ballscrew`` (default scenario, embedded virtual bus, fast path) is
shared by the tests of this module. Every figure is measured as a user measures it: a chirp
from the drive's measuring function, H1 FRF, rational fit. Tolerances: see docs/physics.md §1.
"""

from __future__ import annotations

import json
from pathlib import Path

import can
import numpy as np
import pytest

from cosim.commissioning import CommissioningResult
from cosim.rerun_read import list_entities, read_recording, read_text_log

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def run(shipped_run) -> CommissioningResult:
    return shipped_run("ballscrew")  # shared with the other tests of the session


def _rel(measured: float, target: float) -> float:
    return abs(measured - target) / target


# ----------------------------------------------------------------------------- physics


def test_open_loop_motor_mode(run: CommissioningResult) -> None:
    m = run.summary["open_loop"]["motor_mode"]
    assert _rel(m["wn_rad_s"], 1553.6) < 0.01, m
    assert _rel(m["zeta"], 0.0225) < 0.10, m


def test_table_antiresonance(run: CommissioningResult) -> None:
    m = run.summary["open_loop"]["table_antiresonance"]
    assert _rel(m["wn_rad_s"], 1261.5) < 0.01, m
    # The zero pair of G_m is the same physics seen from the motor: it must agree.
    z = run.summary["open_loop"]["motor_frf_antiresonance"]
    assert _rel(z["wn_rad_s"], m["wn_rad_s"]) < 0.005


def test_velocity_loop_dominant_mode(run: CommissioningResult) -> None:
    m = run.summary["velocity_loop"]
    assert _rel(m["wn_rad_s"], 1320.0) < 0.03, m
    assert 0.10 <= m["zeta"] <= 0.15, m
    # The 8 kHz discretization shifts ζ from the continuous 11.86 %; the measurement must
    # agree with the discrete model of the same loop much more closely than with 1320/11.86.
    disc = run.summary["analytic"]["discrete"]["velocity_loop"]
    assert abs(disc["deviation_wn_rad_s_percent"]) < 0.5
    assert abs(disc["deviation_zeta_percent"]) < 3.0


def test_active_damping(run: CommissioningResult) -> None:
    ad = run.summary["velocity_loop_active_damping"]
    assert ad["zeta"] >= 0.35, ad
    assert ad["peak_attenuation_dB"] >= 9.0, ad
    disc = run.summary["analytic"]["discrete"]["velocity_loop_active_damping"]
    assert abs(disc["deviation_zeta_percent"]) < 5.0


def test_move_follows_and_settles(run: CommissioningResult) -> None:
    mv = run.summary["move"]
    assert 0 < mv["max_following_error_m"] < 50e-6
    assert 0 <= mv["settling_time_s"] < 0.2
    x = run.artifacts["move"]["x_m"]
    target = run.artifacts["move"]["start_m"] + mv["distance_m"]
    assert abs(x[-1] - target) < 5e-6


# ----------------------------------------------------------------------------- outputs


def test_summary_json_has_the_documented_keys(run: CommissioningResult) -> None:
    data = json.loads((run.out_dir / "summary.json").read_text())
    for path in (
        ("open_loop", "motor_mode", "wn_rad_s"), ("open_loop", "motor_mode", "zeta"),
        ("open_loop", "table_antiresonance", "wn_rad_s"),
        ("open_loop", "table_antiresonance", "zeta"),
        ("velocity_loop", "wn_rad_s"), ("velocity_loop", "zeta"),
        ("velocity_loop_active_damping", "wn_rad_s"), ("velocity_loop_active_damping", "zeta"),
        ("velocity_loop_active_damping", "peak_attenuation_dB"),
        ("move", "max_following_error_m"), ("move", "settling_time_s"),
        ("bus", "bitrate"), ("bus", "load_percent"), ("bus", "frames"),
        ("realtime_factor",),
        ("analytic", "continuous", "open_loop", "motor_mode", "wn_rad_s"),
        ("analytic", "continuous", "velocity_loop", "deviation_zeta_percent"),
    ):
        node = data
        for key in path:
            assert key in node, path
            node = node[key]
        assert isinstance(node, (int, float)), path
    # The analytic continuous model is docs/physics.md's: the measurement stands beside it.
    cont = data["analytic"]["continuous"]
    assert cont["open_loop"]["motor_mode"]["wn_rad_s"] == pytest.approx(1553.6, abs=0.1)
    assert cont["velocity_loop"]["zeta"] == pytest.approx(0.1186, abs=5e-4)
    measured = data["velocity_loop"]["zeta"]
    assert cont["velocity_loop"]["deviation_zeta_percent"] == pytest.approx(
        100 * (measured - cont["velocity_loop"]["zeta"]) / cont["velocity_loop"]["zeta"]
    )


def test_report_and_plots(run: CommissioningResult) -> None:
    report = (run.out_dir / "report.md").read_text()
    for png in ("frf_mechanics.png", "frf_velocity_loop.png", "move_following_error.png",
                "bus_load.png"):
        assert f"]({png})" in report
        assert (run.out_dir / png).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "1553" in report  # the measured motor mode is in the table


def test_bus_log_is_a_python_can_trace_of_the_run(run: CommissioningResult) -> None:
    frames = list(can.LogReader(str(run.out_dir / "bus.log")))
    assert len(frames) == run.summary["bus"]["frames"]
    ids = {f.arbitration_id for f in frames}
    # the CST RPDO3 of the mechanics FRF and the CSV RPDO2 of the rest, both enabled at
    # bring-up; the CSP RPDO1 never sent
    assert {0x000, 0x080, 0x401, 0x301, 0x181, 0x281, 0x601, 0x581, 0x701} <= ids
    assert 0x201 not in ids
    syncs = [f for f in frames if f.arbitration_id == 0x080]
    # One SYNC per bus cycle of simulated time, timestamps in simulation seconds.
    sim_s = run.summary["simulated_time_s"]
    assert abs(len(syncs) - sim_s * 1000) <= 2
    t = np.array([f.timestamp for f in syncs])
    assert np.allclose(np.diff(t), 1e-3, atol=1e-9)


def test_recording_reads_back_equal_to_the_run(run: CommissioningResult) -> None:
    path = run.out_dir / "recording.rrd"
    data = read_recording(path, "/ballscrew/**")
    t_ns, signals = run.artifacts["signals"]
    for entity in ("/ballscrew/x/position", "/ballscrew/x/velocity", "/ballscrew/x/torque"):
        t_back, v_back = data[entity]
        np.testing.assert_array_equal(t_back, t_ns)
        np.testing.assert_array_equal(v_back, signals[entity])
    # The plant's own table position agrees with the scale the CNC received (one bus cycle
    # of transport delay apart, at standstill at the end of the run).
    _, plant_x = data["/ballscrew/x/plant/table_position"]
    _, scale_x = data["/ballscrew/x/position"]
    assert abs(plant_x[-1] - scale_x[-1]) < 1e-6
    assert np.ptp(plant_x) > 0.04  # the 50 mm move is in it
    # The 8 kHz drive trace of the three FRF experiments is in the recording too.
    t_tr, _torque = data["/ballscrew/x/trace/torque"]
    # 3 experiments x 2 sweeps x 4 s at 8 kHz, one sample per 125 µs tick within each sweep
    assert len(t_tr) == 3 * 2 * 4 * 8000
    steps = np.diff(t_tr)
    assert np.all(steps >= 125_000) and np.count_nonzero(steps != 125_000) <= 5
    entities = list_entities(path)
    assert any(e.startswith("/ballscrew/x/plots/") for e in entities)
    frames = read_text_log(path, "/bus/frames")
    assert len(frames.texts) == run.summary["bus"]["frames"]
    assert frames.texts[0].startswith("000#")  # NMT first: the bring-up is recorded


def test_realtime_factor_is_measured(run: CommissioningResult) -> None:
    rtf = run.summary["realtime_factor"]
    assert np.isfinite(rtf) and rtf > 0
    assert run.summary["simulated_time_s"] > 20


def test_cli_run_writes_the_files(tmp_path: Path) -> None:
    from cosim.cli import main

    out = tmp_path / "cli"
    rc = main(["run", "ballscrew", "--out", str(out), "--no-progress",
               "--set", "experiments.mechanics.duration_s=1.0",
               "--set", "experiments.velocity_loop.duration_s=1.0",
               "--set", "output.report=false"])
    assert rc in (0, 1)
    for name in ("summary.json", "recording.rrd", "bus.log"):
        assert (out / name).stat().st_size > 0
    assert not (out / "report.md").exists()
