"""The verdict of a run: its criteria with their limits, in report.md, summary.json, ``ok``
and the exit code; and one definition of the derived signals (the following error) shared
by the recording and the summary.

The verdict logic is tested on its own; two shortened ``cosim run ballscrew`` runs (short
chirps, one sweep each) check the files: one with the shipped settling band, one with a
band no axis can meet (exit 1).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.busload_report import scenario_load_table, summary_entry
from cosim.commissioning.result import CommissioningResult
from cosim.commissioning.verdict import (
    Verdict,
    at_least,
    at_most,
    bus_fit_of,
    run_passes,
    summary_entries,
    verdict_table,
)
from cosim.scenario import load_scenario

SHORT = [
    "experiments.mechanics.duration_s=0.5", "experiments.mechanics.repeats=1",
    "experiments.velocity_loop.duration_s=0.5", "experiments.velocity_loop.repeats=1",
]


# ----------------------------------------------------------------------------- the logic


def test_relations_and_nan() -> None:
    assert at_most("a", 1.0, 1.0, "m").passed
    assert not at_most("a", 1.0 + 1e-12, 1.0, "m").passed
    assert at_least("a", 2.0, 1.0, "m").passed
    assert not Verdict("a", 0.0, 0.0, "dB", ">").passed
    assert Verdict("a", -1.0, 0.0, "", "<").passed
    # not measured (NaN) never passes; an unsettled axis (inf) fails an upper bound
    assert not at_most("a", math.nan, 1.0, "s").passed
    assert not at_least("a", math.nan, 1.0, "s").passed
    assert not at_most("a", math.inf, 1.0, "s").passed
    with pytest.raises(ValueError, match="relation"):
        Verdict("a", 0.0, 0.0, "", "==")


def test_advisory_failure_does_not_fail_the_run() -> None:
    ok = at_most("depth", 1e-6, 1e-5, "m")
    warn = at_most("bus load", 82.76, 80.0, "%", advisory=True)
    bad = at_most("depth", 2e-5, 1e-5, "m")
    assert run_passes([ok, warn])
    assert not run_passes([ok, warn, bad])
    entries = summary_entries([ok, warn])
    assert entries[1] == {"criterion": "bus load", "limit": 80.0, "value": 82.76, "unit": "%",
                          "passed": False, "relation": "<=", "advisory": True}
    json.dumps(entries)  # plain JSON


def test_table_shows_limit_value_unit_and_result() -> None:
    md = verdict_table([
        at_most("settles within ±5 µm | the dwell", 0.012, 0.3, "s"),
        at_most("cap pressure", 99.4e5, 200e5, "Pa"),
        at_most("bus load", 82.76, 80.0, "%", advisory=True),
    ]).markdown().splitlines()
    assert md[0] == "| criterion | limit | measured | result |"
    assert md[2] == "| settles within ±5 µm \\| the dwell | ≤ 300 ms | 12 ms | pass |"
    assert md[3] == "| cap pressure | ≤ 200 bar | 99.4 bar | pass |"
    assert md[4] == "| bus load (advisory) | ≤ 80 % | 82.76 % | FAIL (advisory) |"


def test_result_ok_and_summary_follow_the_verdicts(tmp_path: Path) -> None:
    r = CommissioningResult(summary={"machine": "m"}, out_dir=tmp_path, verdicts=[
        at_most("depth", 2e-5, 1e-5, "m"), at_most("bus", 90.0, 80.0, "%", advisory=True)])
    assert not r.ok and r.checks == {"depth": False, "bus": False}
    assert "FAILED criteria: depth" in r.text_summary()
    assert "advisory criteria not met (the run still passes): bus" in r.text_summary()
    data = json.loads(r.write_summary().read_text())
    assert data["ok"] is False
    assert [v["criterion"] for v in data["verdicts"]] == ["depth", "bus"]


def test_a_bus_that_does_not_fit_fails_the_run() -> None:
    # the shipped press brake at 500 kbit/s: 111.52 % load, 1500 µs worst case (> 1 ms)
    sc = load_scenario("pressbrake", ["bus.bitrate=500000"])
    budget, rows = scenario_load_table(sc, warn=False)
    verdicts = bus_fit_of({"bus_load_table": summary_entry(budget, rows)})
    assert [v.passed for v in verdicts] == [False, False]
    assert not any(v.advisory for v in verdicts)
    assert verdicts[0].value == pytest.approx(111.52, abs=0.01) and verdicts[0].limit == 80.0
    assert verdicts[1].value == pytest.approx(1.5e-3) and verdicts[1].limit == 1e-3
    assert not run_passes(verdicts)
    # every shipped machine fits its own 1 Mbit/s: one drive, and the two-drive machines
    # whose drives map TPDO1 only where the CNC reads no more
    for machine, load in (("ballscrew", 44.20), ("rackpinion", 69.26), ("pressbrake", 55.76)):
        budget, rows = scenario_load_table(load_scenario(machine), warn=False)
        verdicts = bus_fit_of({"bus_load_table": summary_entry(budget, rows)})
        assert all(v.passed for v in verdicts), machine
        assert verdicts[0].value == pytest.approx(load, abs=0.01), machine


def test_rackpinion_and_pressbrake_criteria_from_their_summaries() -> None:
    from cosim.commissioning.pressbrake import pressbrake_verdicts
    from cosim.commissioning.rackpinion import rackpinion_verdicts

    rp = rackpinion_verdicts({
        "preload": {"M_T_percent": 10.0, "torque_master_Nm": 7.0, "torque_slave_Nm": -7.0},
        "hold": {"max_following_error_m": 3e-6, "following_error_window_m": 2e-3},
        "tool_tip_mode": {"f_Hz": 35.80, "zeta": 0.0272},
        "analytic": {"tool_tip_mode": {"f_Hz": 35.79, "zeta": 0.0268}},
    })
    assert [v.passed for v in rp] == [True, True, True, True]
    assert rp[3].unit == "pp" and rp[3].value == pytest.approx(0.04)
    sc = load_scenario("pressbrake")
    summary = {
        "bend": {"depth_error_m": [1e-7, -2e-5], "max_overshoot_m": 1.9e-5,
                 "parallelism_max_m": 4.7e-4, "cap_pressure_max_Pa": [99e5, 201e5],
                 "cap_pressure_limit_Pa": [200e5, 200e5],
                 "following_error_max_m": [8.2e-4, 1.2e-3], "following_error_window_m": 1e-3},
        "supply_pressure": {"min_Pa": 206e5, "max_Pa": 210e5},
        "hydraulic": {"wn_measured_Hz": 82.5, "wn_formula_Hz": 82.49},
    }
    failed = [v.criterion for v in pressbrake_verdicts(sc, summary) if not v.passed]
    assert failed == ["Y2 depth error after the dwell (absolute)",
                      ("Y2 peak following error within the drive's following error "
                       "window (0x6065)"),
                      "Y2 cap pressure (the axis controller's limit hy2_p_limit)"]


# ----------------------------------------------------------------------------- runs


def _run(out: Path, *extra: str) -> int:
    from cosim.cli import main

    args = ["run", "ballscrew", "--out", str(out), "--no-progress"]
    for s in (*SHORT, *extra):
        args += ["--set", s]
    return main(args)


@pytest.fixture(scope="module")
def short_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[int, Path]:
    out = tmp_path_factory.mktemp("verdicts") / "run"
    return _run(out), out


def test_recording_following_error_is_the_summary_s(short_run: tuple[int, Path]) -> None:
    from cosim.rerun_read import read_recording

    _, out = short_run
    summary = json.loads((out / "summary.json").read_text())
    data = read_recording(out / "recording.rrd", "/ballscrew/x/**")
    _, fe = data["/ballscrew/x/following_error"]
    _, demand = data["/ballscrew/x/position_demand"]
    _, x = data["/ballscrew/x/position"]
    moving = np.isfinite(fe)
    assert moving.sum() > 500  # the move and its dwell
    # one definition: the recording's peak is the summary's (and the report's), to the bit
    assert np.max(np.abs(fe[moving])) == summary["move"]["max_following_error_m"]
    assert summary["move"]["max_following_error_m"] < 20e-6  # µm, not a cycle of travel
    # demand and position of one instant: the recorded error is their difference
    np.testing.assert_array_equal(fe[moving], demand[moving] - x[moving])
    report = (out / "report.md").read_text()
    mv_um = 1e6 * summary["move"]["max_following_error_m"]
    assert f"| {mv_um:.4g} |" in report


def test_report_opens_with_the_verdict_and_summary_carries_it(
        short_run: tuple[int, Path]) -> None:
    rc, out = short_run
    summary = json.loads((out / "summary.json").read_text())
    verdicts = summary["verdicts"]
    assert {"criterion", "limit", "value", "unit", "passed"} <= set(verdicts[0])
    assert summary["ok"] == all(v["passed"] for v in verdicts if not v["advisory"])
    assert rc == (0 if summary["ok"] else 1)
    names = [v["criterion"] for v in verdicts]
    assert any(n.startswith("move settles within ±5 µm") for n in names)
    assert any(n.startswith("bus fit") for n in names)
    assert any("8 kHz model" in n for n in names)
    settle = next(v for v in verdicts if v["criterion"].startswith("move settles"))
    assert settle["passed"] and settle["limit"] == 0.3 and settle["unit"] == "s"
    assert summary["move"]["settle_tolerance_m"] == 5e-6
    report = (out / "report.md").read_text().splitlines()
    assert report[2] == "## Verdict"
    assert "| criterion | limit | measured | result |" in report
    assert any("settling band" in line and "| 5 |" in line for line in report)


def test_a_failed_criterion_fails_the_run_with_exit_1(tmp_path: Path) -> None:
    out = tmp_path / "tight"
    rc = _run(out, "experiments.move.settle_tolerance_m=1e-9", "output.rerun=false",
              "output.bus_log=false")
    summary = json.loads((out / "summary.json").read_text())
    assert rc == 1 and summary["ok"] is False
    settle = next(v for v in summary["verdicts"] if v["criterion"].startswith("move settles"))
    assert settle["passed"] is False and settle["value"] is None  # never settled: inf → null
    assert "FAIL" in (out / "report.md").read_text().split("## Summary")[0]


# ----------------------------------------------------------------------------- the delay


def test_motor_frf_delay_is_causal_once_the_hold_is_aligned() -> None:
    import control as ct

    from cosim.analysis.frf import frf_from_model, zoh_aligned
    from cosim.analysis.modal import fit_rational

    # G_m of docs/physics.md §1, seen through a held torque and a velocity sampled at the
    # end of each 125 µs tick: half a tick of apparent advance
    Jm, JL, k, c = 5.0853e-4, 2.6274e-4, 418.15, 0.0121
    g = ct.tf([JL, c, k], [Jm * JL, c * (Jm + JL), k * (Jm + JL), 0.0])
    T = 125e-6
    f = np.linspace(20.0, 1000.0, 981)
    frf = frf_from_model(g, f)
    jwT = 2j * np.pi * f * T
    sampled = type(frf)(f, np.asarray(frf.H) * (np.exp(jwT) - 1.0) / jwT)
    free = fit_rational(sampled, (50.0, 800.0), 2, 2, integrator=True)
    assert free.delay_s == pytest.approx(-T / 2, rel=0.05)  # what summary.json showed
    fit = fit_rational(zoh_aligned(sampled, T), (50.0, 800.0), 2, 2, integrator=True,
                       min_delay_s=0.0)
    assert 0.0 <= fit.delay_s < 1e-6
    wn = sorted(abs(p) for p in fit.poles if abs(p) > 1.0)
    assert wn[0] == pytest.approx(1553.6, rel=1e-3)
