"""The verdict of a commissioning run: its pass/fail criteria, each with its limit.

Every machine type states what it checks as a list of :class:`Verdict`: the criterion, its
limit, the measured value with its unit (SI, as ``summary.json`` holds every value), and
whether it passed. The same list

* opens ``report.md`` as the verdict table (:func:`verdict_table`);
* is ``summary.json``'s ``verdicts`` (:func:`summary_entries`: a list of
  ``{criterion, limit, value, unit, passed, relation, advisory}``);
* decides the run's ``ok`` and so the exit code of ``cosim run`` (1 when a criterion
  fails, :func:`run_passes`).

An **advisory** criterion is reported, and warned on when it fails, but does not fail the
run. The **bus fit** is a criterion like the others: the cyclic traffic of the drives as
brought up must fit the machine file's ``[bus]`` (classic CAN at ``bus.bitrate``): at most
80 % load and a worst-case cycle within the bus cycle (:class:`drivers.busload.BusLoadRow`).
A machine whose traffic does not fit would lose or delay frames on a real bus; ``cosim
validate`` refuses it before a run and ``cosim busload`` shows the configurations that fit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from cosim.report import Table

#: How a value is compared with its limit.
RELATIONS = ("<=", ">=", "<", ">")
#: Display unit of an SI unit in the report: (factor, unit).
_DISPLAY = {"m": (1e6, "µm"), "s": (1e3, "ms"), "Pa": (1e-5, "bar"), "N": (1e-3, "kN")}
_SYMBOL = {"<=": "≤", ">=": "≥", "<": "<", ">": ">"}


@dataclass(frozen=True)
class Verdict:
    """One criterion of a run.

    Attributes
    ----------
    criterion : str
        What is checked, e.g. ``"x: following error during the move"``.
    value : float
        The measured value, in ``unit`` (NaN: not measured, which fails).
    limit : float
        The limit, in ``unit``.
    unit : str
        SI unit of ``value`` and ``limit`` (``""`` for a ratio).
    relation : str
        ``value <relation> limit`` must hold: one of :data:`RELATIONS`.
    advisory : bool
        A failure is reported as a warning and does not fail the run.
    """

    criterion: str
    value: float
    limit: float
    unit: str
    relation: str = "<="
    advisory: bool = False

    def __post_init__(self) -> None:
        if self.relation not in RELATIONS:
            raise ValueError(f"relation = {self.relation!r} must be one of {RELATIONS}")

    @property
    def passed(self) -> bool:
        """The value meets the limit (a NaN value never does)."""
        v, lim = float(self.value), float(self.limit)
        if math.isnan(v):
            return False
        return {"<=": v <= lim, ">=": v >= lim, "<": v < lim, ">": v > lim}[self.relation]

    def as_dict(self) -> dict[str, Any]:
        """The entry of ``summary.json``'s ``verdicts``."""
        return {"criterion": self.criterion, "limit": float(self.limit),
                "value": float(self.value), "unit": self.unit, "passed": self.passed,
                "relation": self.relation, "advisory": self.advisory}


def at_most(criterion: str, value: float, limit: float, unit: str, *,
            advisory: bool = False) -> Verdict:
    """``value <= limit``."""
    return Verdict(criterion, float(value), float(limit), unit, "<=", advisory)


def at_least(criterion: str, value: float, limit: float, unit: str, *,
             advisory: bool = False) -> Verdict:
    """``value >= limit``."""
    return Verdict(criterion, float(value), float(limit), unit, ">=", advisory)


def bus_fit(configured_row: dict[str, Any]) -> list[Verdict]:
    """The bus-fit criteria of the configured row of a ``bus_load_table`` entry
    (:func:`cosim.busload_report.summary_entry`): the cyclic load against the row's load
    limit, and the worst-case cycle time against the bus cycle (a row fits when both hold,
    :class:`drivers.busload.BusLoadRow`)."""
    name = configured_row["configuration"]
    return [
        at_most(f"bus fit on {name}: cyclic load", configured_row["load_percent"],
                configured_row["load_limit_percent"], "%"),
        at_most(f"bus fit on {name}: worst-case cycle time",
                1e-6 * float(configured_row["worst_case_us"]),
                1e-6 * float(configured_row["cycle_us"]), "s"),
    ]


def bus_fit_of(summary: dict[str, Any]) -> list[Verdict]:
    """The bus-fit criteria of a run's summary (none without a ``bus_load_table``)."""
    entry = summary.get("bus_load_table")
    if not entry:
        return []
    rows = [r for r in entry["rows"] if r.get("configured")]
    return bus_fit(rows[0]) if rows else []


def run_passes(verdicts: Sequence[Verdict]) -> bool:
    """True when every criterion that is not advisory passed."""
    return all(v.passed for v in verdicts if not v.advisory)


def summary_entries(verdicts: Sequence[Verdict]) -> list[dict[str, Any]]:
    """``summary.json``'s ``verdicts``."""
    return [v.as_dict() for v in verdicts]


def _shown(value: float, unit: str) -> tuple[str, str]:
    factor, shown_unit = _DISPLAY.get(unit, (1.0, unit))
    if not math.isfinite(value):
        return ("not measured" if math.isnan(value) else str(value)), shown_unit
    x = value * factor
    text = f"{x:.4g}" if abs(x) >= 1e-3 or x == 0 else f"{x:.3e}"
    return text, shown_unit


def result_text(v: Verdict) -> str:
    """``pass``, ``FAIL`` or ``FAIL (advisory)``."""
    if v.passed:
        return "pass"
    return "FAIL (advisory)" if v.advisory else "FAIL"


def verdict_table(verdicts: Sequence[Verdict]) -> Table:
    """The verdict table that opens ``report.md``: criterion, limit, measured, result."""
    from cosim.report import Table

    rows: list[Sequence[object]] = []
    for v in verdicts:
        limit, unit = _shown(v.limit, v.unit)
        value, _ = _shown(v.value, v.unit)
        suffix = f" {unit}" if unit else ""
        rows.append([_cell(v.criterion + (" (advisory)" if v.advisory else "")),
                     f"{_SYMBOL[v.relation]} {limit}{suffix}", f"{value}{suffix}",
                     result_text(v)])
    return Table(["criterion", "limit", "measured", "result"], rows)


def verdict_text(verdicts: Sequence[Verdict]) -> list[str]:
    """The paragraphs under the verdict table: the run's outcome and what advisory means."""
    failed = [v.criterion for v in verdicts if not v.passed and not v.advisory]
    warned = [v.criterion for v in verdicts if not v.passed and v.advisory]
    lines = [("**Verdict: PASS**: every criterion below is met." if not failed else
              "**Verdict: FAIL**: " + "; ".join(failed) + ".")]
    if warned:
        lines.append("**Warning (advisory, does not fail the run):** " + "; ".join(warned)
                     + ".")
    if any(v.advisory for v in verdicts):
        lines.append("An advisory criterion is reported, and warned on when it fails, but "
                     "does not decide the run.")
    return lines


def _cell(text: str) -> str:
    """A table cell: a ``|`` would end it."""
    return text.replace("|", "\\|")


def verdict_section(verdicts: Sequence[Verdict]) -> Any:
    """The report's opening section (:class:`cosim.report.Section`) with the table."""
    from cosim.report import Section

    return Section("Verdict", verdict_text(verdicts), [verdict_table(verdicts)])
