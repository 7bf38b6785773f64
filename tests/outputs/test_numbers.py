"""The report's numbers (outputs/numbers.py) against hand-rounded text."""

from __future__ import annotations

import math

import pytest

from casadi_calib.outputs.numbers import significant, with_sigma


@pytest.mark.parametrize(("value", "sigma", "text"), [
    (305.93841, 0.0351, "305.938 ± 0.035 mm"),      # two digits of sigma, value to match
    (-42.00158, 0.0447, "-42.002 ± 0.045 mm"),
    (0.230779, 0.00199, "0.2308 ± 0.0020 mm"),       # 0.00199 rounds up to 0.0020
    (-1254.6, 3074.0, "-1300 ± 3100 mm"),            # a metre-level sigma: no false digits
    (1.4442, 0.0148, "1.444 ± 0.015 mm"),
    (12.0, 1.0, "12.0 ± 1.0 mm"),
    (-0.0004, 0.1, "0.00 ± 0.10 mm"),                # no "-0.00"
])
def test_a_value_carries_the_digits_of_its_sigma(value: float, sigma: float, text: str) -> None:
    assert with_sigma(value, sigma, "mm") == text


def test_fixed_undetermined_and_not_a_number_are_said_in_words() -> None:
    assert with_sigma(-2.77443e-05, 0.0, "mm") == "0.000 mm (fixed)"
    assert with_sigma(554.0, 0.3, "mm", fixed=True) == "554.000 mm (fixed)"
    assert with_sigma(3.0, math.nan, "deg") == "3.000 deg (sigma not determined)"
    assert with_sigma(3.0, math.inf, "deg") == "3.000 deg (sigma not determined)"
    assert with_sigma(math.nan, 0.1, "deg") == "not determined"
    for text in (with_sigma(1.0, math.nan), with_sigma(math.nan, math.nan)):
        assert "nan" not in text


@pytest.mark.parametrize(("value", "text"), [
    (0.000123456, "0.000123"), (1234.56, "1230"), (2.0, "2.00"), (-0.05, "-0.0500"),
    (1.5e7, "1.50e+07"), (0.0, "0"), (math.nan, "not determined"), (math.inf, "infinite"),
    (-math.inf, "-infinite"),
    # the exponent's bounds: 1e-4 <= |v| < 1e6 without one
    (0.0001, "0.000100"), (1.23456e-5, "1.23e-05"), (999000.0, "999000"),
    (1234567.0, "1.23e+06"),
])
def test_significant_digits(value: float, text: str) -> None:
    assert significant(value) == text
