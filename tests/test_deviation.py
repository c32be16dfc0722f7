"""Deviations of measured from model values (cosim.analysis.deviation): relative where that
is defined, absolute against a model value of 0 or a non-finite value, and their report
text."""

from __future__ import annotations

import math

import pytest

from cosim.analysis.ballscrew_model import BallscrewParameters, analytic_summary
from cosim.analysis.deviation import (
    TINY_REFERENCE,
    deviation,
    deviation_fields,
    format_deviation,
    format_deviation_of,
)


def test_relative_where_the_reference_is_not_zero() -> None:
    assert deviation(1.01, 1.0)["deviation_percent"] == pytest.approx(1.0, rel=1e-12)
    assert deviation(-2.0, -4.0) == {"deviation_percent": -50.0}
    assert deviation(1.0, 1e-9) == {"deviation_percent": pytest.approx(1e11)}  # 1e-9 is not 0


@pytest.mark.parametrize("reference", [0.0, -0.0, 1e-17, -TINY_REFERENCE])
def test_absolute_where_the_reference_is_zero(reference: float) -> None:
    assert deviation(0.031, reference) == {"deviation_abs": 0.031 - reference}


def test_absolute_where_a_value_is_not_finite() -> None:
    assert math.isnan(deviation(math.nan, 2.0)["deviation_abs"])
    assert math.isnan(deviation(2.0, math.nan)["deviation_abs"])
    assert deviation(math.inf, 2.0) == {"deviation_abs": math.inf}
    assert "deviation_abs" in deviation(1.0, math.inf)


def test_summary_keys() -> None:
    assert deviation_fields("zeta", 0.0310, 0.0300) == {
        "deviation_zeta_percent": pytest.approx(3.3333333, rel=1e-6)}
    assert deviation_fields("zeta", 0.031, 0.0) == {"deviation_zeta_abs": 0.031}
    assert deviation_fields("wn_rad_s", 1.0, 2.0, tiny=5.0) == {"deviation_wn_rad_s_abs": -1.0}


def test_report_text() -> None:
    assert format_deviation(deviation(1.0012, 1.0)) == "+0.12 %"
    assert format_deviation(deviation(0.99, 1.0)) == "-1.00 %"
    assert format_deviation(deviation(0.0031, 0.0)) == "Δ = +0.0031"
    assert format_deviation(deviation(0.031, 0.0), "pp", 100.0) == "Δ = +3.1 pp"
    assert format_deviation(deviation(-12.5, 0.0), "rad/s") == "Δ = -12.5 rad/s"
    assert format_deviation(deviation(math.nan, 1.0)) == "n/a"
    assert format_deviation({"deviation_percent": math.nan}) == "n/a"
    assert format_deviation({}) == "n/a"
    block = {"wn_rad_s": 1.0, **deviation_fields("zeta", 0.02, 0.0)}
    assert format_deviation_of(block, "zeta", "pp", 100.0) == "Δ = +2 pp"
    assert format_deviation_of(block, "wn_rad_s") == "n/a"


def test_a_model_damping_of_zero_gives_no_percentage() -> None:
    """Without damping between the inertias the model's motor mode has ζ = 0 up to
    rounding (about 1e-17): the deviation of a measured 2 % is absolute, never the
    −3.9e14 % a percentage of it gives."""
    zeta = analytic_summary(BallscrewParameters(c=0.0))["continuous"]["open_loop"][
        "motor_mode"]["zeta"]
    assert abs(zeta) <= TINY_REFERENCE
    d = deviation(0.02, zeta)
    assert set(d) == {"deviation_abs"} and d["deviation_abs"] == pytest.approx(0.02)
    assert format_deviation(d, "pp", 100.0) == "Δ = +2 pp"
