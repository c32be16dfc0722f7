"""Deviation of a measured value from a model (reference) value, for summaries and reports.

A deviation is relative, ``100·(measured − reference)/reference`` in %, whenever that is
defined. It is absolute, ``measured − reference`` in the unit of the two values, when the
reference is 0 (``|reference| <= tiny``, :data:`TINY_REFERENCE` by default) or either
value is not finite: a percentage of 0 is never formed (it would read ``+nan`` or
``−3.9e14 %`` for a damping ratio that is 0 in the model, e.g. with c = 0).

Summaries store one of two keys per quantity ``q``: ``deviation_<q>_percent`` or
``deviation_<q>_abs`` (:func:`deviation_fields`); reports format either with
:func:`format_deviation` / :func:`format_deviation_of`. A deviation from a model that
does not represent every parameter of the plant is reported with the list of those
parameters (:func:`unmodelled_statement`), never silently.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

__all__ = [
    "TINY_REFERENCE",
    "deviation",
    "deviation_fields",
    "format_deviation",
    "format_deviation_of",
    "unmodelled_statement",
]

#: References with ``|reference| <= TINY_REFERENCE`` count as 0 (absolute deviation). In
#: the unit of the compared values; every quantity compared in the commissioning
#: summaries (rad/s, Hz, a damping ratio, dB, N/m, kg) is 1e-4 or more when it is not 0,
#: and numerically-zero model values (a damping ratio from eigenvalues with c = 0) are
#: 1e-15 or less.
TINY_REFERENCE = 1e-12


def deviation(
    measured: float, reference: float, *, tiny: float = TINY_REFERENCE
) -> dict[str, float]:
    """Deviation of ``measured`` from ``reference``, relative when that is defined.

    Parameters
    ----------
    measured : float
        The measured value.
    reference : float
        The model (reference) value, in the unit of ``measured``.
    tiny : float
        References with ``|reference| <= tiny`` count as 0 (unit of the values).

    Returns
    -------
    dict
        ``{"deviation_percent": 100·(measured − reference)/reference}``, or
        ``{"deviation_abs": measured − reference}`` (unit of the values, NaN when either
        is NaN) when the reference counts as 0 or either value is not finite.

    Examples
    --------
    >>> deviation(1.01, 1.0)
    {'deviation_percent': 1.0000000000000009}
    >>> deviation(0.031, 0.0)
    {'deviation_abs': 0.031}
    """
    m, r = float(measured), float(reference)
    if not (math.isfinite(m) and math.isfinite(r)) or abs(r) <= tiny:
        return {"deviation_abs": m - r}
    return {"deviation_percent": 100.0 * (m - r) / r}


def deviation_fields(
    name: str, measured: float, reference: float, *, tiny: float = TINY_REFERENCE
) -> dict[str, float]:
    """The :func:`deviation` as one summary key: ``deviation_<name>_percent`` or ``_abs``.

    Parameters
    ----------
    name : str
        Quantity key in the summary, e.g. ``"zeta"`` or ``"wn_rad_s"``.
    measured, reference : float
        As :func:`deviation`.
    tiny : float
        As :func:`deviation`.

    Returns
    -------
    dict
        ``{"deviation_<name>_percent": value}`` or ``{"deviation_<name>_abs": value}``.
    """
    d = deviation(measured, reference, tiny=tiny)
    if "deviation_percent" in d:
        return {f"deviation_{name}_percent": d["deviation_percent"]}
    return {f"deviation_{name}_abs": d["deviation_abs"]}


def format_deviation(d: Mapping[str, float], unit: str = "", scale: float = 1.0) -> str:
    """A :func:`deviation` for a report.

    Parameters
    ----------
    d : mapping
        ``{"deviation_percent": p}`` or ``{"deviation_abs": a}`` (as :func:`deviation`
        returns it).
    unit : str
        Unit of the absolute difference after ``scale`` (appended after a space).
    scale : float
        Factor for the absolute difference (e.g. 100 for a damping ratio shown in
        percentage points); a percentage is never scaled.

    Returns
    -------
    str
        ``"+0.12 %"``, ``"Δ = +0.0031"`` (``"Δ = +0.31 pp"`` with a unit), or ``"n/a"``
        when the value is NaN or ``d`` holds neither key.
    """
    if "deviation_percent" in d:
        p = float(d["deviation_percent"])
        return "n/a" if math.isnan(p) else f"{p:+.2f} %"
    if "deviation_abs" in d:
        a = float(d["deviation_abs"]) * scale
        if math.isnan(a):
            return "n/a"
        return f"Δ = {a:+.3g}" + (f" {unit}" if unit else "")
    return "n/a"


def format_deviation_of(
    block: Mapping[str, object], name: str, unit: str = "", scale: float = 1.0
) -> str:
    """:func:`format_deviation` of the summary key of ``name`` in ``block``.

    Parameters
    ----------
    block : mapping
        A summary block holding ``deviation_<name>_percent`` or ``deviation_<name>_abs``
        (:func:`deviation_fields`).
    name : str
        Quantity key, e.g. ``"zeta"``.
    unit, scale
        As :func:`format_deviation`.

    Returns
    -------
    str
        The formatted deviation, ``"n/a"`` when ``block`` holds neither key.
    """
    d: dict[str, float] = {}
    for suffix, key in (("percent", "deviation_percent"), ("abs", "deviation_abs")):
        value = block.get(f"deviation_{name}_{suffix}")
        if value is not None:
            d[key] = float(value)  # type: ignore[arg-type]
            break
    return format_deviation(d, unit, scale)


def unmodelled_statement(unmodelled: Sequence[str]) -> str | None:
    """A report's statement of the plant parameters the model does not represent.

    Parameters
    ----------
    unmodelled : sequence of str
        One description per parameter (``analytic.unmodelled_parameters`` of a summary,
        e.g. from :func:`cosim.analysis.ballscrew_model.ballscrew_parameters_from_plant`).

    Returns
    -------
    str or None
        A Markdown paragraph naming them, or None when there are none.
    """
    if not unmodelled:
        return None
    return ("**The model does not represent every plant parameter at its current value**, "
            "so the deviations below include their effect: " + "; ".join(unmodelled) + ".")
