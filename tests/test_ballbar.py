"""The ISO 230-4 circular test through the whole stack, against the theory of its loops.

Each test runs ``cosim ballbar``'s job on the shipped X–Y table: a part program, the CNC's
path interpolation and per-axis P loops, CiA 402 drives over the in-process bus, the plant
FMU with its C firmware, and the drives' position feedback as the measuring system. The
figures are compared with the first-order theory of the same loops
(:mod:`cosim.analysis.ballbar`), with the tolerances stated at each assertion. Coulomb
friction is switched off (``plant.F_c_x = F_c_y = 0``) except where the reversal spikes are
the subject.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from cosim.analysis.ballbar import ellipse_first_order, radius_loss_approx, radius_loss_delayed
from cosim.ballbar import LOOP_DELAY_CYCLES, BallbarOutcome, BallbarSpec, run_ballbar
from cosim.cli import main
from cosim.cnc.part_program import parse_program
from cosim.machines import load_machine
from cosim.rerun_read import list_entities, read_eye_controls_3d

R = 0.025  # m
FEED = 2000 / 60e3  # m/s (2000 mm/min)
CYCLE_S = 1e-3
QUIET = ["output.rerun=false", "output.bus_log=false", "output.report=false"]
NO_FRICTION = ["plant.F_c_x=0", "plant.F_c_y=0"]

_cache: dict[tuple, BallbarOutcome] = {}


def _run(tmp: Path, *, kv: tuple[float, float] = (30.0, 30.0), ff: float = 0.0,
         feed: float = FEED, ccw: tuple[bool, ...] = (True,),
         friction: bool = False) -> BallbarOutcome:
    key = (kv, ff, feed, ccw, friction)
    if key not in _cache:
        sc = load_machine("xy_table", QUIET + ([] if friction else NO_FRICTION))
        out = tmp / f"run{len(_cache)}"
        _cache[key] = run_ballbar(sc, out, BallbarSpec(R, feed, ccw, kv, ff), progress=False)
    return _cache[key]


@pytest.fixture(scope="module")
def tmp(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("ballbar")


def test_radius_loss_without_feedforward_follows_the_loop_theory(tmp: Path) -> None:
    r = _run(tmp).runs[0].result
    loss = -r.radius_change_m
    delayed = radius_loss_delayed(R, FEED, 30.0, LOOP_DELAY_CYCLES * CYCLE_S)
    book = radius_loss_approx(R, FEED, 30.0)  # v²/(2 R Kv²) = 24.7 µm
    # The loop with its 1.5-cycle bus delay: within 3 % (the drive's velocity loop is not
    # ideal). The textbook formula, which has no delay, is 10 % above (1 − 2·Kv·τ = 0.91).
    assert loss == pytest.approx(delayed, rel=0.03)
    assert loss == pytest.approx(book, rel=0.12) and loss < book
    # a round, centred path: what is left of G and of the centre is the velocity loop
    assert r.circular_deviation_G_m < 1e-6
    assert math.hypot(*r.centre_offset_m) < 1e-6
    assert r.radial_deviation_F_m == pytest.approx(loss, rel=0.1)


def test_radius_loss_grows_with_the_square_of_the_feed(tmp: Path) -> None:
    slow = -_run(tmp).runs[0].result.radius_change_m
    fast = -_run(tmp, feed=2 * FEED).runs[0].result.radius_change_m
    assert fast / slow == pytest.approx(4.0, rel=0.03)


def test_kv_mismatch_draws_the_ellipse_of_the_theory(tmp: Path) -> None:
    """Kv_x = 30, Kv_y = 33 1/s counter-clockwise: the X axis lags more, the ellipse lies
    near +45°, its axes differ by about R·(atan(ω/Kv_x) − atan(ω/Kv_y))."""
    out = _run(tmp, kv=(30.0, 33.0))
    r = out.runs[0].result
    th = ellipse_first_order(R, FEED, 30.0, 33.0, ccw=True)
    assert r.ellipse_orientation_deg == pytest.approx(th.orientation_deg, abs=1.0)
    assert 40.0 < r.ellipse_orientation_deg < 50.0
    assert r.ellipse_axes_difference_m == pytest.approx(th.axes_difference_m, rel=0.03)
    assert r.circular_deviation_G_m == pytest.approx(th.axes_difference_m, rel=0.05)
    # the same mismatch clockwise mirrors the ellipse to −45°
    cw = _run(tmp, kv=(30.0, 33.0), ccw=(False,)).runs[0].result
    assert cw.ellipse_orientation_deg == pytest.approx(-r.ellipse_orientation_deg, abs=1.0)


def test_velocity_feedforward_removes_most_of_the_radius_loss(tmp: Path) -> None:
    p_loop = -_run(tmp).runs[0].result.radius_change_m
    with_ff = _run(tmp, ff=1.0).runs[0].result
    assert abs(with_ff.radius_change_m) < 0.1 * p_loop
    assert with_ff.circular_deviation_G_m < 1e-6


def test_coulomb_friction_makes_the_quadrant_spikes(tmp: Path) -> None:
    smooth = _run(tmp, ccw=(True, False))
    rough = _run(tmp, ccw=(True, False), friction=True)
    for run in smooth.runs:
        assert max(abs(h) for h in run.result.reversal_spikes_m.values()) < 0.5e-6
    for run in rough.runs:
        spikes = run.result.reversal_spikes_m
        assert set(spikes) == {0.0, 90.0, 180.0, 270.0}
        assert min(abs(h) for h in spikes.values()) > 3e-6  # every axis reversal
        assert run.result.circular_deviation_G_m > 5 * max(
            r.result.circular_deviation_G_m for r in smooth.runs)
    # X reverses at 0° and 180° (x = R·cos θ), Y at 90° and 270°. With the same drive
    # gains on both, the spike scales with the table's friction, Y's 60 N against X's 40 N:
    # the ratio within 15 % (measured 1.54).
    ccw = rough.runs[0].result.reversal_spikes_m
    x_rev = abs(ccw[0.0]) + abs(ccw[180.0])
    y_rev = abs(ccw[90.0]) + abs(ccw[270.0])
    assert y_rev / x_rev == pytest.approx(60.0 / 40.0, rel=0.15)
    assert rough.hysteresis_m is not None and rough.hysteresis_m > 3e-6
    assert smooth.hysteresis_m is not None and smooth.hysteresis_m < 1e-6


def test_cli_writes_the_report_plot_and_programs(tmp_path: Path,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "bb"
    code = main(["ballbar", "xy_table", "--radius", "25", "--feed", "2000", "--kv", "30,33",
                 "--feedforward", "0", "--direction", "ccw", "--out", str(out),
                 "--no-progress", "--set", NO_FRICTION[0], "--set", NO_FRICTION[1]])
    assert code == 0
    text = capsys.readouterr().out
    assert "circular deviation G [µm]" in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "complete"
    bb = summary["ballbar"]
    assert bb["Kv_1_s"] == [30.0, 33.0] and bb["radius_m"] == pytest.approx(R)
    run = bb["runs"]["ccw"]
    assert run["ellipse_orientation_deg"] == pytest.approx(
        bb["theory"]["ellipse_orientation_deg"], abs=1.0)
    assert (out / "ballbar_ccw.png").stat().st_size > 10_000
    report = (out / "report.md").read_text()
    assert "](ballbar_ccw.png)" in report and "1.5 ms" in report
    # the program written is the one that ran, and it parses back
    segs = parse_program((out / "ballbar_ccw.nc").read_text(), rapid_feed_m_s=0.25)
    assert sum(1 for s in segs if type(s).__name__ == "Arc") == 3
    # the recording has the path in 3D: the nominal circle and the measured points
    entities = set(list_entities(out / "recording.rrd"))
    assert {"/xy_table/ballbar/ccw/measured", "/xy_table/ballbar/ccw/nominal",
            "/xy_table/x/position", "/xy_table/y/position"} <= entities
    # ... in a 3D view of the saved blueprint, with a fixed camera
    cams = [c for c in read_eye_controls_3d(out / "recording.rrd")
            if c.view.origin == "/xy_table/ballbar"]
    assert len(cams) == 1 and cams[0].position is not None
    assert cams[0].position[2] == pytest.approx(5 * R)  # above the circle, looking down


@pytest.mark.parametrize("args, words", [
    (["xy_table", "--radius", "0", "--feed", "2000"], "--radius = 0.0"),
    (["xy_table", "--radius", "25", "--feed", "nan"], "--feed = nan"),
    (["xy_table", "--radius", "25", "--feed", "2000", "--kv", "30,x"], "--kv '30,x'"),
    (["xy_table", "--radius", "25", "--feed", "2000", "--feedforward", "2"],
     "--feedforward = 2.0"),
    (["ballscrew", "--radius", "25", "--feed", "2000"], "has 1 axis"),
])
def test_bad_input_is_refused_before_anything_runs(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], words: str) -> None:
    out = tmp_path / "o"
    assert main(["ballbar", *args, "--out", str(out), "--no-progress"]) == 2
    assert words in capsys.readouterr().err
    assert not out.exists()


def test_sweep_tabulates_g_and_f_over_kv_mismatch_and_feed(tmp_path: Path) -> None:
    """``cosim sweep --ballbar``: one circular test per point; G follows the mismatch (the
    ellipse of the theory within 3 %), and with equal gains the radius loss grows with the
    feed squared."""
    out = tmp_path / "sw"
    code = main(["sweep", "xy_table", "--ballbar", "--param", "kv_x=30", "--param",
                 "kv_y=30,33", "--param", "feed=2000,4000", "--param", "feedforward=0",
                 "--param", "radius=25", "--out", str(out), "--jobs", "2",
                 "--set", NO_FRICTION[0], "--set", NO_FRICTION[1]])
    assert code == 0
    rows = json.loads((out / "summary.json").read_text())["rows"]
    assert [(r["kv_y"], r["feed"]) for r in rows] == [(30, 2000), (30, 4000), (33, 2000),
                                                      (33, 4000)]
    by = {(r["kv_y"], r["feed"]): r for r in rows}
    for r in rows:
        if r["kv_y"] == 33:
            assert r["G_m"] == pytest.approx(r["theory_ellipse_m"], rel=0.05)
    assert by[(30, 4000)]["radius_change_m"] / by[(30, 2000)]["radius_change_m"] == \
        pytest.approx(4.0, rel=0.03)
    # the same point as the single run above, the same figures
    assert -by[(30, 2000)]["radius_change_m"] == pytest.approx(
        radius_loss_delayed(R, FEED, 30.0, LOOP_DELAY_CYCLES * CYCLE_S), rel=0.03)
    header = (out / "table.csv").read_text().splitlines()[0].split(",")
    assert header[:4] == ["kv_x", "kv_y", "feed", "feedforward"] and "G_m" in header
    assert "| G [µm] | F [µm] |" in (out / "table.md").read_text()


def test_sweep_refuses_a_parameter_it_does_not_know(tmp_path: Path,
                                                    capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sw"
    assert main(["sweep", "xy_table", "--ballbar", "--param", "Kq=1,2", "--out",
                 str(out)]) == 2
    assert "--param Kq" in capsys.readouterr().err
    assert not out.exists()
