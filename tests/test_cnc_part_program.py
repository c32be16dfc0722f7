"""``cosim cnc --program``: our CNC runs a part program on the X–Y table, over the bus.

The program is read and checked before anything moves (a bad one exits 2 naming its line,
with no output folder); a good one is interpolated at the bus cycle and followed by each
axis's position loop. What the CNC recorded is compared with the program's geometry."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from cosim.cli import main
from cosim.signals import read_signals

SQUARE = """( a 20 mm square with a quarter-circle corner, then back )
G21 G90 G17
G1 X20 Y0 F3000
G1 X20 Y10
G3 X10 Y20 I-10 J0
G1 X0 Y20
G4 P0.1
G91 G1 X0 Y-20
M30
"""


def test_a_part_program_is_followed_over_the_bus(tmp_path: Path) -> None:
    prog = tmp_path / "square.nc"
    prog.write_text(SQUARE)
    out = tmp_path / "out"
    assert main(["cnc", "xy_table", "--in-process", "--program", str(prog), "--out", str(out),
                 "--no-progress", "--set", "output.rerun=false"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "complete" and summary["moves_done"] == 1
    rec = read_signals(out / "signals.arrow")
    x, y = rec.signals["position"], rec.signals["position_node2"]  # m, the X scale and Y
    # The corners and the end, within the loop's following error (Kv 50 1/s with full
    # feed-forward: under 10 µm at 50 mm/s)
    assert np.max(x) == pytest.approx(0.020, abs=10e-6)
    assert np.max(y) == pytest.approx(0.020, abs=10e-6)
    assert (x[-1], y[-1]) == pytest.approx((0.0, 0.0), abs=5e-6)
    assert summary["max_following_error_m"] < 10e-6
    # the corner arc: the points on it lie on its circle about (10, 10) mm, R = 10 mm
    on_arc = (x > 0.0101) & (y > 0.0101)
    assert on_arc.sum() > 100  # 15.7 mm at 50 mm/s: over 300 cycles
    r = np.hypot(x[on_arc] - 0.010, y[on_arc] - 0.010)
    assert np.max(np.abs(r - 0.010)) < 20e-6
    # the straight edges: X = 20 mm while Y runs 0..10, Y = 20 mm while X runs 10..0
    edge = (y > 0.001) & (y < 0.009) & (x > 0.015)
    assert np.max(np.abs(x[edge] - 0.020)) < 10e-6
    assert math.isfinite(summary["realtime_factor"])


@pytest.mark.parametrize("text, words", [
    ("G21 G90\nG1 X10 F1000\nG2 X20 Y0 I3 J0\n", "line 3: 'G2 X20 Y0 I3 J0': start radius"),
    ("G21 G90\nG1 X300 F1000\n", ("line 2: 'G1 X300 F1000': end point X = 300 mm is outside "
                                  "the limits [-250, 250] mm")),
    ("G21\nG1 X10 F0\n", "line 2"),
    ("G21\nG1 X10 Q4 F100\n", "line 2"),
])
def test_a_bad_program_is_refused_before_anything_moves(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str, words: str) -> None:
    prog = tmp_path / "bad.nc"
    prog.write_text(text)
    out = tmp_path / "out"
    assert main(["cnc", "xy_table", "--in-process", "--program", str(prog), "--out", str(out),
                 "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "--program bad.nc" in err and words in err
    assert not out.exists()


def test_a_one_axis_machine_or_a_missing_file_is_refused(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    prog = tmp_path / "p.nc"
    prog.write_text(SQUARE)
    assert main(["cnc", "ballscrew", "--in-process", "--program", str(prog), "--out",
                 str(tmp_path / "a")]) == 2
    assert "has 1 axis" in capsys.readouterr().err
    assert main(["cnc", "xy_table", "--in-process", "--program", str(tmp_path / "no.nc"),
                 "--out", str(tmp_path / "b")]) == 2
    assert "cannot be read" in capsys.readouterr().err
