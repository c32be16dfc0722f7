"""Part-program parser: golden segments of small programs and every refused program."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from cosim.cnc.part_program import (
    INCH_M,
    Arc,
    Dwell,
    Line,
    PartProgramError,
    arc_radius_tolerance_m,
    parse_program,
    parse_program_file,
)
from cosim.errors import ScenarioError

RAPID = 0.25  # m/s

GOLDEN = """%
(ballbar-like commissioning program)
N10 G17 G21 G90 G94
N20 G0 X10 Y0            ; rapid to the start
N30 G1 X20 F600
N40 G3 X10 Y10 I-10 J0   (quarter circle by centre offset)
N50 G2 X0 Y0 R-10        ; three-quarter circle by radius
N60 G4 P0.5
N70 G3 X0 Y0 I10         ; full circle
N80 G20 G91 G1 X1 Y-0.5 F10
N90 G21 G0 X-5
N100 M30
G1 X999 (after the end: not read)
%
"""


def approx_pt(p: tuple[float, float], q: tuple[float, float], tol: float = 1e-12) -> bool:
    return math.hypot(p[0] - q[0], p[1] - q[1]) <= tol


def test_golden_program() -> None:
    segs = parse_program(GOLDEN, rapid_feed_m_s=RAPID)
    assert [type(s) for s in segs] == [Line, Line, Arc, Arc, Dwell, Arc, Line, Line]
    assert [s.line_no for s in segs] == [4, 5, 6, 7, 8, 9, 10, 11]

    g0, g1, ij, r, dwell, full, inch, back = segs
    assert isinstance(g0, Line) and g0.rapid and g0.feed_m_s == RAPID
    assert g0.start == (0.0, 0.0) and approx_pt(g0.end, (0.010, 0.0))

    assert isinstance(g1, Line) and not g1.rapid
    assert g1.feed_m_s == pytest.approx(0.010)  # 600 mm/min
    assert approx_pt(g1.end, (0.020, 0.0))

    assert isinstance(ij, Arc) and ij.ccw
    assert approx_pt(ij.centre, (0.010, 0.0)) and approx_pt(ij.end, (0.010, 0.010))
    assert ij.radius_m == pytest.approx(0.010)
    assert ij.sweep_rad == pytest.approx(math.pi / 2)
    assert ij.length_m == pytest.approx(0.010 * math.pi / 2)

    # R < 0: the longer arc (270°), clockwise, from (10, 10) to (0, 0): centre (10, 0)
    assert isinstance(r, Arc) and not r.ccw
    assert approx_pt(r.centre, (0.010, 0.0))
    assert r.sweep_rad == pytest.approx(-1.5 * math.pi)

    assert isinstance(dwell, Dwell) and dwell.duration_s == 0.5

    assert isinstance(full, Arc) and full.start == full.end == (0.0, 0.0)
    assert full.sweep_rad == pytest.approx(2 * math.pi)
    assert approx_pt(full.centre, (0.010, 0.0))

    # inch, incremental: +1 in, −0.5 in at 10 in/min
    assert isinstance(inch, Line)
    assert approx_pt(inch.end, (INCH_M, -0.5 * INCH_M))
    assert inch.feed_m_s == pytest.approx(10 * INCH_M / 60)

    # back in mm, still incremental
    assert isinstance(back, Line) and back.rapid
    assert approx_pt(back.end, (INCH_M - 0.005, -0.5 * INCH_M))


def test_short_r_arc_and_modal_motion_and_case() -> None:
    segs = parse_program("g1 f1200 x10\nx10 y10\ng2 x20 y0 r10\n", rapid_feed_m_s=RAPID)
    assert len(segs) == 3
    line2 = segs[1]
    assert isinstance(line2, Line) and approx_pt(line2.end, (0.010, 0.010))
    arc = segs[2]
    # R > 0: the shorter arc; CW from (10, 10) to (20, 0): centre (10, 0), 90°
    assert isinstance(arc, Arc) and approx_pt(arc.centre, (0.010, 0.0))
    assert arc.sweep_rad == pytest.approx(-math.pi / 2)
    assert arc.feed_m_s == pytest.approx(0.020)


def test_half_circle_by_r_within_tolerance() -> None:
    # chord 20 mm, R 0.4 µm short of 10 mm (tolerance 1.5 µm): taken as a half circle
    segs = parse_program("G1 F100 X0\nG3 X20 R9.9996\n", rapid_feed_m_s=RAPID)
    arc = segs[0]
    assert isinstance(arc, Arc) and approx_pt(arc.centre, (0.010, 0.0))
    assert arc.sweep_rad == pytest.approx(math.pi)
    # 2 µm short (beyond the tolerance): impossible
    with pytest.raises(PartProgramError, match="arc impossible"):
        parse_program("G1 F100 X0\nG3 X20 R9.998\n", rapid_feed_m_s=RAPID)


def test_start_position_and_zero_moves() -> None:
    segs = parse_program("G90 G1 X5 Y5 F100\nG1 X5 Y5\nG0 X5\n", rapid_feed_m_s=RAPID,
                         start_m=(0.005, 0.0))
    assert len(segs) == 1
    assert segs[0] == Line((0.005, 0.0), (0.005, 0.005), 100e-3 / 60, False, 1)


def test_arc_radius_tolerance_definition() -> None:
    assert arc_radius_tolerance_m(0.0) == 0.5e-6
    assert arc_radius_tolerance_m(0.05) == pytest.approx(0.5e-6 + 5e-6)


def test_ij_arc_radius_difference_accepted_just_inside() -> None:
    # R = 10 mm: tolerance 1.5 µm; the end is 1.4 µm further out
    segs = parse_program("G1 F100 X10\nG3 X0 Y10.0014 I-10\n", rapid_feed_m_s=RAPID)
    arc = segs[1]
    assert isinstance(arc, Arc)
    assert arc.end_radius_m - arc.radius_m == pytest.approx(1.4e-6, rel=1e-6)


BAD = [
    # (program, line number, phrase in the message)
    ("G1 X10 F100\nG1 Z5\n", 2, "unknown word Z5"),
    ("G1 X10 F100\nG5 X1\n", 2, "unknown or unsupported G code G5"),
    ("G1 X10 F100\nG17.1\n", 2, "G17.1"),
    ("G18\n", 1, "only the XY plane"),
    ("G19 G1 X1 F1\n", 1, "only the XY plane"),
    ("M3\n", 1, "unknown or unsupported M code M3"),
    ("G1 X10\n", 1, "without a feed"),
    ("G0 X1\nG2 X2 Y1 I1\n", 2, "without a feed"),
    ("G1 X10 F0\n", 1, "feed F0 must be > 0"),
    ("G1 X10 F-5\n", 1, "feed F-5 must be > 0"),
    ("G1 X10 F100\nG20\nG1 X1\n", 3, "without a feed"),  # unit change clears F
    ("G1 XNaN F100\n", 1, "non-finite"),
    ("G1 X inf F100\n", 1, "non-finite"),
    ("G1 X1" + "0" * 400 + " F100\n", 1, "not a finite number"),
    ("G1 X1e3 F100\n", 1, "malformed number after X1 (exponents"),
    ("G1 X F100\n", 1, "letter X is not followed by a number"),
    ("G1 X1.2.3 F100\n", 1, "malformed number"),
    ("G1 X1 X2 F100\n", 1, "word X appears twice"),
    ("G0 G1 X1 F100\n", 1, "two motion codes"),
    ("G20 G21\n", 1, "two unit codes"),
    ("G1 F100 X1 (open comment\n", 1, "not closed"),
    ("G1 F100 X1 )\n", 1, "')' without '('"),
    ("X10\n", 1, "without a motion mode"),
    ("G1 X10 I5 F100\n", 1, "only allowed with G2/G3"),
    ("G1 X10 F100\nG3 X0 Y10\n", 2, "needs I/J"),
    ("G1 X10 F100\nG3 X0 Y10 I-10 R10\n", 2, "not both"),
    ("G1 X10 F100\nG3 X0 Y10 I-10 J1\n", 2, "differ by"),
    ("G1 X10 F100\nG3 X0 Y10 I0 J0\n", 2, "radius 0"),
    ("G1 X10 F100\nG3 X30 R5\n", 2, "arc impossible"),
    ("G1 X10 F100\nG3 X10 R5\n", 2, "full circle cannot be given by R"),
    ("G1 X10 F100\nG3 X0 R0\n", 2, "must not be 0"),
    ("G4\n", 1, "G4 needs P"),
    ("G4 P-1\n", 1, "dwell P-1 must be >= 0"),
    ("G4 X1\n", 1, "G4 dwell must stand in a block without"),
    ("G1 X1 F100 P2\n", 1, "only allowed with G4"),
    ("G1 X1 F100 M2 M30\n", 1, "more than one M code"),
    ("G1 X1 F100 # 5\n", 1, "unexpected character '#'"),
]


@pytest.mark.parametrize(("program", "line_no", "phrase"), BAD,
                         ids=[b[2] for b in BAD])
def test_bad_programs_name_line_and_text(program: str, line_no: int, phrase: str) -> None:
    with pytest.raises(PartProgramError) as info:
        parse_program(program, rapid_feed_m_s=RAPID)
    err = info.value
    assert isinstance(err, ScenarioError)
    assert err.line_no == line_no
    bad_line = program.splitlines()[line_no - 1].strip()
    assert err.text == bad_line
    msg = str(err)
    assert msg.startswith(f"line {line_no}: {bad_line!r}: "), msg
    assert phrase in msg, msg


LIMITS = {"X": (-0.1, 0.1), "Y": (-0.05, 0.05)}


def test_limits_end_point() -> None:
    with pytest.raises(PartProgramError, match=r"^line 2: .*end point X = 150 mm is outside "
                                               r"the limits \[-100, 100\] mm"):
        parse_program("G1 X50 F100\nG1 X150\n", rapid_feed_m_s=RAPID, limits_m=LIMITS)


def test_limits_arc_extreme_between_end_points() -> None:
    # both end points at y = 0 inside; the half circle bulges to y = +60 mm > 50 mm
    prog = "G1 X-60 F100\nG2 X60 I60\n"
    with pytest.raises(PartProgramError, match=r"^line 2: .*arc passes Y = 60 mm"):
        parse_program(prog, rapid_feed_m_s=RAPID, limits_m=LIMITS)
    # the other way round (G3) it bulges to y = −60 mm
    with pytest.raises(PartProgramError, match=r"arc passes Y = -60 mm"):
        parse_program("G1 X-60 F100\nG3 X60 I60\n", rapid_feed_m_s=RAPID, limits_m=LIMITS)
    # a radius-40 half circle fits
    segs = parse_program("G1 X-40 F100\nG2 X40 I40\n", rapid_feed_m_s=RAPID,
                         limits_m=LIMITS)
    assert len(segs) == 2


def test_bad_arguments() -> None:
    with pytest.raises(PartProgramError, match="rapid_feed_m_s"):
        parse_program("", rapid_feed_m_s=0.0)
    with pytest.raises(PartProgramError, match="only 'X' and 'Y'"):
        parse_program("", rapid_feed_m_s=RAPID, limits_m={"Z": (0.0, 1.0)})
    with pytest.raises(PartProgramError, match="min < max"):
        parse_program("", rapid_feed_m_s=RAPID, limits_m={"X": (1.0, 0.0)})
    with pytest.raises(PartProgramError, match="start position X = 200 mm"):
        parse_program("", rapid_feed_m_s=RAPID, limits_m=LIMITS, start_m=(0.2, 0.0))


def test_nothing_is_returned_before_the_error() -> None:
    """The first error aborts the whole parse (nothing moves): no partial result."""
    prog = "G1 X10 F100\nG1 X20\nG1 X30 Q1\n"
    with pytest.raises(PartProgramError) as info:
        parse_program(prog, rapid_feed_m_s=RAPID)
    assert info.value.line_no == 3


def test_parse_file(tmp_path: Path) -> None:
    f = tmp_path / "part.nc"
    f.write_text("G1 X10 F600\nG4 P1\n", encoding="utf-8")
    segs = parse_program_file(f, rapid_feed_m_s=RAPID)
    assert segs == [Line((0.0, 0.0), (0.01, 0.0), 600e-3 / 60, False, 1), Dwell(1.0, 2)]
    f.write_text("G1 X10 F600\nG7\n", encoding="utf-8")
    with pytest.raises(PartProgramError, match=rf"^{f}: line 2: 'G7': unknown") as info:
        parse_program_file(f, rapid_feed_m_s=RAPID)
    assert info.value.line_no == 2
    with pytest.raises(PartProgramError, match="cannot read"):
        parse_program_file(tmp_path / "missing.nc", rapid_feed_m_s=RAPID)
