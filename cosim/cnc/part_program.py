"""Part programs for the two-axis X–Y commissioning tests: a checked G-code subset.

The parser turns the text of a part program into typed, absolute segments in SI units
(:class:`Line`, :class:`Arc`, :class:`Dwell`), each carrying the number of the source line
it came from. The whole program is checked before anything moves: a program with an error
gives a :class:`PartProgramError` naming the line number and the offending text, and no
segments.

Why an own tokenizer
--------------------
The subset is small and every word must be checked against the machine (units, feeds,
radii, axis limits) with the line number at hand. ``pygcode`` (0.2.1) is unmaintained
since 2017; ``gcodeparser`` (0.3.0) splits words but validates nothing (unknown codes,
repeated words, non-finite numbers pass), so the checks would have to be written anyway.
A tokenizer of a few lines adds no dependency.

Accepted language
-----------------
* Words are a letter and a decimal number (``X-12.5``, ``G01``, ``F.5``), case-insensitive,
  spaces allowed between and inside words' letter and number. Exponents, ``NaN`` and
  ``inf`` are refused; a number that overflows to infinity is refused.
* Comments: ``( … )`` (not nested, closed on the same line) and ``;`` to the end of the
  line. A line holding only ``%`` (tape start/end marker) is ignored.
* ``N`` line numbers (at most one per block, ignored apart from that).
* Motion, modal: ``G0`` rapid (at the ``rapid_feed_m_s`` given to the parser), ``G1``
  line, ``G2``/``G3`` clockwise/counter-clockwise arc seen from +Z, in the XY plane.
  A block with X or Y words and no motion mode ever programmed is an error.
* Arc centre by ``I``/``J``: offsets from the arc's start point, always incremental
  (whatever G90/G91 say, as on most controls). ``I``/``J`` omitted count as 0. Start
  equal to end (within 1 nm) is a full 360° circle.
* Arc by ``R``: ``R > 0`` the shorter arc (≤ 180°), ``R < 0`` the longer one (> 180°).
  A full circle cannot be given by R; a chord longer than ``2·|R|`` by more than the radius
  tolerance below is an error (a chord within tolerance is a half circle).
* Radius tolerance of I/J arcs: the start radius ``r_s`` and the end radius ``r_e`` about
  the programmed centre must agree within ``0.5 µm + 1e-4·r_s``. The centre is kept as
  programmed; the interpolator blends the radius linearly from ``r_s`` to ``r_e`` along
  the arc (a spiral), so the end point is reached exactly.
* ``F`` feed in units per minute (G94 is the only feed mode): mm/min under G21, in/min
  under G20. The feed is modal. The unit of an ``F`` word is the one in force after the
  block's own ``G20``/``G21``; a later change of units clears the feed, so that a number
  programmed in mm/min is never read as in/min: the next G1/G2/G3 needs a new ``F``.
  ``F`` must be finite and > 0; G1/G2/G3 without a feed is an error.
* ``G4 P<seconds>``: dwell, P in seconds (>= 0), in a block without axis words. ``G4``
  with ``X`` as the time (accepted by some controls) is refused, to keep one meaning.
* ``G17`` (XY plane, the only one); ``G18``/``G19`` are refused.
* ``G20``/``G21`` inch/mm, ``G90``/``G91`` absolute/incremental, ``G94`` feed per minute;
  ``G40``, ``G49``, ``G80`` (cancel cutter compensation, length offset, canned cycle) are
  accepted as confirming the state this parser assumes, and do nothing.
* ``M2``/``M30`` end the program; the lines after them are not read.
* Anything else (other letters such as ``Z``, other G or M codes, a word twice in a block,
  two G codes of the same modal group in a block) is an error.

Zero-length moves give no segment. With ``limits_m``, every end point and every point an
arc passes (its axis extremes included) must lie within the limits.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from cosim.errors import ScenarioError

__all__ = [
    "INCH_M",
    "Arc",
    "Dwell",
    "Line",
    "PartProgramError",
    "Segment",
    "arc_radius_tolerance_m",
    "parse_program",
    "parse_program_file",
]

#: One inch, m.
INCH_M = 0.0254
#: Start and end closer than this (m) make an I/J arc a full circle.
FULL_CIRCLE_EPS_M = 1e-9

_GROUP_MOTION = {0.0: "G0", 1.0: "G1", 2.0: "G2", 3.0: "G3"}
_GROUP_UNITS = {20.0: "G20", 21.0: "G21"}
_GROUP_DISTANCE = {90.0: "G90", 91.0: "G91"}
_NO_OPS = {17.0, 40.0, 49.0, 80.0, 94.0}
_WORD_LETTERS = set("GMNXYIJRFP")
_NUMBER = re.compile(r"\s*([+-]?(?:\d+(?:\.\d*)?|\.\d+))")
_NONFINITE = re.compile(r"\s*[+-]?(nan|inf)", re.IGNORECASE)


class PartProgramError(ScenarioError):
    """A part program is malformed or does not fit the machine.

    Attributes
    ----------
    line_no : int or None
        Source line number (1-based) of the offending block, None for an error that
        belongs to no line (e.g. a start position outside the limits).
    text : str
        The offending source line (stripped), or ``""``.
    """

    def __init__(
        self, message: str, line_no: int | None = None, text: str = "",
        source: str | None = None,
    ) -> None:
        self.message = message
        self.line_no = line_no
        self.text = text
        where = f"line {line_no}: {text!r}: " if line_no is not None else ""
        prefix = f"{source}: " if source else ""
        super().__init__(prefix + where + message)


@dataclass(frozen=True)
class Line:
    """A straight move.

    Attributes
    ----------
    start, end : tuple of float
        Absolute (x, y) positions, m.
    feed_m_s : float
        Programmed path feed, m/s (the rapid feed for G0).
    rapid : bool
        True for G0.
    line_no : int
        Source line number (1-based).
    """

    start: tuple[float, float]
    end: tuple[float, float]
    feed_m_s: float
    rapid: bool
    line_no: int

    @property
    def length_m(self) -> float:
        """Path length, m."""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])


@dataclass(frozen=True)
class Arc:
    """A circular arc in the XY plane (a slight spiral when the end radius differs within
    the tolerance of :func:`arc_radius_tolerance_m`).

    Attributes
    ----------
    start, end, centre : tuple of float
        Absolute (x, y) positions, m. ``start == end`` is a full circle.
    ccw : bool
        True for G3 (counter-clockwise seen from +Z), False for G2.
    feed_m_s : float
        Programmed path feed, m/s.
    line_no : int
        Source line number (1-based).
    """

    start: tuple[float, float]
    end: tuple[float, float]
    centre: tuple[float, float]
    ccw: bool
    feed_m_s: float
    line_no: int

    @property
    def radius_m(self) -> float:
        """Start radius, m."""
        return math.hypot(self.start[0] - self.centre[0], self.start[1] - self.centre[1])

    @property
    def end_radius_m(self) -> float:
        """End radius, m (equal to :attr:`radius_m` within the tolerance)."""
        return math.hypot(self.end[0] - self.centre[0], self.end[1] - self.centre[1])

    @property
    def start_angle_rad(self) -> float:
        """Polar angle of the start point about the centre, rad."""
        return math.atan2(self.start[1] - self.centre[1], self.start[0] - self.centre[0])

    @property
    def sweep_rad(self) -> float:
        """Signed swept angle, rad: > 0 counter-clockwise, in (0, 2π] in magnitude."""
        if self.start == self.end:
            return 2.0 * math.pi if self.ccw else -2.0 * math.pi
        a0 = self.start_angle_rad
        a1 = math.atan2(self.end[1] - self.centre[1], self.end[0] - self.centre[0])
        d = (a1 - a0) % (2.0 * math.pi)
        if self.ccw:
            return d if d > 0.0 else 2.0 * math.pi
        return -(2.0 * math.pi - d) if d > 0.0 else -2.0 * math.pi

    @property
    def length_m(self) -> float:
        """Path length, m (mean radius times the swept angle)."""
        return 0.5 * (self.radius_m + self.end_radius_m) * abs(self.sweep_rad)


@dataclass(frozen=True)
class Dwell:
    """A pause at rest.

    Attributes
    ----------
    duration_s : float
        Dwell time, s (>= 0).
    line_no : int
        Source line number (1-based).
    """

    duration_s: float
    line_no: int


Segment = Line | Arc | Dwell


def arc_radius_tolerance_m(radius_m: float) -> float:
    """Allowed difference of start and end radius of an arc, m: ``0.5 µm + 1e-4·R``.

    Parameters
    ----------
    radius_m : float
        Start radius, m.
    """
    return 0.5e-6 + 1e-4 * abs(radius_m)


def _strip_comments(raw: str, line_no: int) -> str:
    out: list[str] = []
    i = 0
    while i < len(raw):
        c = raw[i]
        if c == ";":
            break
        if c == "(":
            close = raw.find(")", i + 1)
            if close < 0:
                raise PartProgramError("comment '(' is not closed on this line",
                                       line_no, raw.strip())
            if "(" in raw[i + 1:close]:
                raise PartProgramError("nested comments are not supported",
                                       line_no, raw.strip())
            out.append(" ")
            i = close + 1
            continue
        if c == ")":
            raise PartProgramError("')' without '('", line_no, raw.strip())
        out.append(c)
        i += 1
    return "".join(out)


def _tokenize(code: str, line_no: int, text: str) -> list[tuple[str, float, str]]:
    """Words of one block as (letter, value, source text of the word)."""
    words: list[tuple[str, float, str]] = []
    i = 0
    while i < len(code):
        c = code[i]
        if c.isspace():
            i += 1
            continue
        if not c.isalpha():
            raise PartProgramError(f"unexpected character {c!r}", line_no, text)
        letter = c.upper()
        if _NONFINITE.match(code, i + 1):
            raise PartProgramError(f"word {letter} has a non-finite number", line_no, text)
        m = _NUMBER.match(code, i + 1)
        if m is None:
            raise PartProgramError(f"letter {letter} is not followed by a number",
                                   line_no, text)
        value = float(m.group(1))
        if not math.isfinite(value):
            raise PartProgramError(f"word {letter}{m.group(1)} is not a finite number",
                                   line_no, text)
        if letter not in _WORD_LETTERS:
            raise PartProgramError(f"unknown word {letter}{m.group(1)} (supported: "
                                   f"{', '.join(sorted(_WORD_LETTERS))})", line_no, text)
        words.append((letter, value, f"{letter}{m.group(1)}"))
        i = m.end()
        if i < len(code) and (code[i] in ".eE" or code[i].isdigit()):
            raise PartProgramError(f"malformed number after {letter}{m.group(1)} "
                                   "(exponents are not allowed)",
                                   line_no, text)
    return words


def _arc_extremes_inside(
    centre: tuple[float, float], r: float, a0: float, sweep: float,
) -> list[tuple[float, float]]:
    """Axis-extreme points (0°, 90°, 180°, 270°) the arc passes."""
    pts = []
    for k in range(4):
        ang = k * math.pi / 2.0
        rel = (ang - a0) % (2.0 * math.pi) if sweep > 0 else (a0 - ang) % (2.0 * math.pi)
        if rel <= abs(sweep):
            pts.append((centre[0] + r * math.cos(ang), centre[1] + r * math.sin(ang)))
    return pts


def parse_program(
    text: str,
    *,
    rapid_feed_m_s: float,
    limits_m: Mapping[str, tuple[float, float]] | None = None,
    start_m: tuple[float, float] = (0.0, 0.0),
) -> list[Segment]:
    """Parse and check a part program.

    Parameters
    ----------
    text : str
        The program text (lines separated by newlines).
    rapid_feed_m_s : float
        Path feed of G0 moves, m/s (> 0).
    limits_m : mapping of str to (float, float), optional
        Travel limits per axis name ``'X'``, ``'Y'``: ``(min, max)``, m. An axis left out
        is not limited.
    start_m : (float, float)
        Absolute (x, y) position of the machine when the program starts, m.

    Returns
    -------
    list of Line, Arc, Dwell
        Absolute segments in SI units, in program order; zero-length moves are left out.

    Raises
    ------
    PartProgramError
        For the first error in the program, naming its line number and text; also for a
        bad rapid feed, bad limits or a start position outside them (no line number).
    """
    if not (math.isfinite(rapid_feed_m_s) and rapid_feed_m_s > 0.0):
        raise PartProgramError(f"rapid_feed_m_s = {rapid_feed_m_s!r} must be > 0 and finite")
    limits: dict[str, tuple[float, float]] = {}
    for axis, lim in (limits_m or {}).items():
        if axis not in ("X", "Y"):
            raise PartProgramError(f"limits_m has axis {axis!r}; only 'X' and 'Y' exist")
        lo, hi = float(lim[0]), float(lim[1])
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise PartProgramError(f"limits_m[{axis!r}] = {lim!r} must be finite, min < max")
        limits[axis] = (lo, hi)
    pos = (float(start_m[0]), float(start_m[1]))
    if not all(math.isfinite(p) for p in pos):
        raise PartProgramError(f"start_m = {start_m!r} must be finite")

    def check_point(p: tuple[float, float], line_no: int | None, src: str, what: str) -> None:
        for axis, value in zip(("X", "Y"), p, strict=True):
            if axis in limits:
                lo, hi = limits[axis]
                if not lo <= value <= hi:
                    raise PartProgramError(
                        f"{what} {axis} = {value * 1e3:.6g} mm is outside the limits "
                        f"[{lo * 1e3:.6g}, {hi * 1e3:.6g}] mm", line_no, src)

    check_point(pos, None, "", "start position")

    motion: str | None = None
    inch = False
    incremental = False
    feed: float | None = None
    segments: list[Segment] = []

    for line_no, raw in enumerate(text.splitlines(), start=1):
        src = raw.strip()
        if src == "%":
            continue
        code = _strip_comments(raw, line_no)
        words = _tokenize(code, line_no, src)
        if not words:
            continue
        seen: dict[str, tuple[float, str]] = {}
        gcodes: list[tuple[float, str]] = []
        mcodes: list[tuple[float, str]] = []
        for letter, value, wtext in words:
            if letter == "G":
                gcodes.append((round(value, 3), wtext))
                continue
            if letter == "M":
                mcodes.append((round(value, 3), wtext))
                continue
            if letter in seen:
                raise PartProgramError(f"word {letter} appears twice ({seen[letter][1]}, "
                                       f"{wtext})", line_no, src)
            seen[letter] = (value, wtext)

        block_motion: str | None = None
        block_units: bool | None = None
        block_distance: bool | None = None
        dwell = False
        for g, wtext in gcodes:
            if g in _GROUP_MOTION:
                if block_motion is not None:
                    raise PartProgramError(f"two motion codes in one block ({wtext})",
                                           line_no, src)
                block_motion = _GROUP_MOTION[g]
            elif g in _GROUP_UNITS:
                if block_units is not None:
                    raise PartProgramError(f"two unit codes in one block ({wtext})",
                                           line_no, src)
                block_units = g == 20.0
            elif g in _GROUP_DISTANCE:
                if block_distance is not None:
                    raise PartProgramError(f"two distance-mode codes in one block ({wtext})",
                                           line_no, src)
                block_distance = g == 91.0
            elif g == 4.0:
                if dwell:
                    raise PartProgramError("G4 twice in one block", line_no, src)
                dwell = True
            elif g in (18.0, 19.0):
                raise PartProgramError(f"{wtext}: only the XY plane (G17) is supported",
                                       line_no, src)
            elif g in _NO_OPS:
                continue
            else:
                raise PartProgramError(f"unknown or unsupported G code {wtext}", line_no, src)
        end = False
        for m, wtext in mcodes:
            if m in (2.0, 30.0):
                end = True
            else:
                raise PartProgramError(f"unknown or unsupported M code {wtext} (only M2, "
                                       f"M30)", line_no, src)
        if len(mcodes) > 1:
            raise PartProgramError("more than one M code in one block", line_no, src)

        # Modal state changes of this block (units before F, as in RS274/NGC).
        if block_units is not None and block_units != inch:
            inch = block_units
            feed = None
        if block_distance is not None:
            incremental = block_distance
        unit = INCH_M if inch else 1e-3
        if "F" in seen:
            f_value, f_text = seen["F"]
            if f_value <= 0.0:
                raise PartProgramError(f"feed {f_text} must be > 0", line_no, src)
            feed = f_value * unit / 60.0
        if "N" in seen and seen["N"][0] < 0:
            raise PartProgramError("negative line number", line_no, src)

        axis_words = [k for k in ("X", "Y") if k in seen]
        arc_words = [k for k in ("I", "J", "R") if k in seen]
        if dwell:
            if block_motion is not None or axis_words or arc_words:
                raise PartProgramError("G4 dwell must stand in a block without motion "
                                       "or axis words (P gives the time in seconds)",
                                       line_no, src)
            if "P" not in seen:
                raise PartProgramError("G4 needs P<seconds>", line_no, src)
            p_value, p_text = seen["P"]
            if p_value < 0.0:
                raise PartProgramError(f"dwell {p_text} must be >= 0 s", line_no, src)
            segments.append(Dwell(float(p_value), line_no))
            if end:
                break
            continue
        if "P" in seen:
            raise PartProgramError(f"word {seen['P'][1]} is only allowed with G4",
                                   line_no, src)
        if block_motion is not None:
            motion = block_motion
        if not axis_words and not arc_words:
            if end:
                break
            continue
        if motion is None:
            raise PartProgramError("axis words without a motion mode (G0/G1/G2/G3)",
                                   line_no, src)
        if arc_words and motion not in ("G2", "G3"):
            raise PartProgramError(f"{', '.join(arc_words)} only allowed with G2/G3",
                                   line_no, src)
        if motion == "G0":
            seg_feed = rapid_feed_m_s
        else:
            if feed is None:
                raise PartProgramError(f"{motion} without a feed F (programmed in this "
                                       f"unit system)", line_no, src)
            seg_feed = feed

        target = list(pos)
        for k, axis in enumerate(("X", "Y")):
            if axis in seen:
                v = seen[axis][0] * unit
                target[k] = pos[k] + v if incremental else v
        new = (target[0], target[1])
        if not all(math.isfinite(c) for c in new):
            raise PartProgramError("target position is not finite", line_no, src)

        if motion in ("G0", "G1"):
            check_point(new, line_no, src, "end point")
            if new != pos:
                segments.append(Line(pos, new, seg_feed, motion == "G0", line_no))
            pos = new
        else:
            ccw = motion == "G3"
            arc = _make_arc(pos, new, seen, unit, ccw, seg_feed, line_no, src)
            check_point(new, line_no, src, "end point")
            for p in _arc_extremes_inside(arc.centre, max(arc.radius_m, arc.end_radius_m),
                                          arc.start_angle_rad, arc.sweep_rad):
                check_point(p, line_no, src, "arc passes")
            segments.append(arc)
            pos = arc.end
        if end:
            break
    return segments


def _make_arc(
    pos: tuple[float, float],
    new: tuple[float, float],
    seen: Mapping[str, tuple[float, str]],
    unit: float,
    ccw: bool,
    feed: float,
    line_no: int,
    src: str,
) -> Arc:
    """An arc from ``pos`` to ``new`` by I/J or by R, checked."""
    has_ij = "I" in seen or "J" in seen
    if has_ij and "R" in seen:
        raise PartProgramError("give the arc centre by I/J or by R, not both", line_no, src)
    if not has_ij and "R" not in seen:
        raise PartProgramError("arc needs I/J (centre offset) or R (radius)", line_no, src)
    dx, dy = new[0] - pos[0], new[1] - pos[1]
    chord = math.hypot(dx, dy)
    if has_ij:
        centre = (pos[0] + seen.get("I", (0.0, ""))[0] * unit,
                  pos[1] + seen.get("J", (0.0, ""))[0] * unit)
        r_s = math.hypot(pos[0] - centre[0], pos[1] - centre[1])
        if r_s == 0.0:
            raise PartProgramError("arc centre equals the start point (radius 0)",
                                   line_no, src)
        if chord < FULL_CIRCLE_EPS_M:
            new = pos
        r_e = math.hypot(new[0] - centre[0], new[1] - centre[1])
        tol = arc_radius_tolerance_m(r_s)
        if abs(r_s - r_e) > tol:
            raise PartProgramError(
                f"start radius {r_s * 1e3:.6f} mm and end radius {r_e * 1e3:.6f} mm differ "
                f"by {abs(r_s - r_e) * 1e6:.3f} µm > tolerance {tol * 1e6:.3f} µm",
                line_no, src)
        return Arc(pos, new, centre, ccw, feed, line_no)
    r_value, r_text = seen["R"]
    r = r_value * unit
    if r == 0.0:
        raise PartProgramError(f"{r_text}: radius must not be 0", line_no, src)
    if chord < FULL_CIRCLE_EPS_M:
        raise PartProgramError("a full circle cannot be given by R; use I/J", line_no, src)
    half = chord / 2.0
    tol = arc_radius_tolerance_m(abs(r))
    if half > abs(r) + tol:
        raise PartProgramError(
            f"{r_text}: radius {abs(r) * 1e3:.6g} mm is smaller than half the chord "
            f"{half * 1e3:.6g} mm (arc impossible)", line_no, src)
    h = math.sqrt(max(r * r - half * half, 0.0))
    mx, my = pos[0] + dx / 2.0, pos[1] + dy / 2.0
    ux, uy = -dy / chord, dx / chord  # left normal of the chord
    # Centre left of the chord for a short CCW arc or a long CW arc.
    side = 1.0 if (r > 0) == ccw else -1.0
    centre = (mx + side * h * ux, my + side * h * uy)
    return Arc(pos, new, centre, ccw, feed, line_no)


def parse_program_file(
    path: str | Path,
    *,
    rapid_feed_m_s: float,
    limits_m: Mapping[str, tuple[float, float]] | None = None,
    start_m: tuple[float, float] = (0.0, 0.0),
) -> list[Segment]:
    """Read a part program from a file and parse it with :func:`parse_program`.

    Parameters
    ----------
    path : str or Path
        The program file (UTF-8 text).
    rapid_feed_m_s, limits_m, start_m
        As for :func:`parse_program`.

    Raises
    ------
    PartProgramError
        As :func:`parse_program`, the message starting with the file name; also when the
        file cannot be read.
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PartProgramError(f"cannot read part program {p}: {exc}") from exc
    try:
        return parse_program(text, rapid_feed_m_s=rapid_feed_m_s, limits_m=limits_m,
                             start_m=start_m)
    except PartProgramError as exc:
        raise PartProgramError(exc.message, exc.line_no, exc.text, source=str(p)) from None
