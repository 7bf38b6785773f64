"""Numbers as the report prints them: a value with its 1-sigma to the digits the sigma
justifies, "fixed" where a component is held, never "nan".

An estimate ``v +- s`` is written with ``s`` to two significant digits and ``v`` rounded to the
same decimal place (the rounding step ``10^(floor(log10 s) - 1)``): 305.93841 +- 0.0351 reads
``305.938 ± 0.035``, -1254.6 +- 3074 reads ``-1300 ± 3100``. A held component (``s = 0``, or
marked fixed) is written to three decimals with "(fixed)"; a sigma the data do not determine
(infinite or NaN) says so in words, as does a value that is not a number.
"""

from __future__ import annotations

import math

FIXED_DECIMALS = 3
"""Decimals of a held component's value (mm and deg: um and millidegrees)."""


def _step(sigma: float) -> float:
    return float(10.0 ** (math.floor(math.log10(sigma)) - 1))


def _decimals(step: float) -> int:
    return max(0, -round(math.log10(step)))


def _plain(value: float, decimals: int) -> str:
    text = f"{value:.{decimals}f}"
    return text[1:] if text.startswith("-") and float(text) == 0.0 else text


def with_sigma(value: float, sigma: float | None, unit: str = "", fixed: bool = False) -> str:
    """``value ± sigma unit`` to the digits of the sigma (module docstring); ``fixed`` (or a
    sigma of 0) gives ``value unit (fixed)``."""
    suffix = f" {unit}" if unit else ""
    if not math.isfinite(value):
        return "not determined"
    if fixed or sigma == 0.0:
        return held(value, "fixed", unit)
    if sigma is None or not math.isfinite(sigma) or sigma < 0:
        return f"{_plain(value, FIXED_DECIMALS)}{suffix} (sigma not determined)"
    step = _step(sigma)
    d = _decimals(step)
    v = round(value / step) * step
    s = round(sigma / step) * step
    return f"{_plain(v, d)} ± {_plain(s, d)}{suffix}"


def held(value: float, why: str, unit: str = "") -> str:
    """A value no data determine, ``value unit (why)``, to :data:`FIXED_DECIMALS` decimals
    (``why``: ``fixed``, ``constraint``)."""
    suffix = f" {unit}" if unit else ""
    return f"{_plain(value, FIXED_DECIMALS)}{suffix} ({why})"


def significant(value: float, digits: int = 3) -> str:
    """``value`` to ``digits`` significant digits without an exponent between 1e-4 and 1e6
    (``0.000123``, ``1234``), with one outside; "not determined" for NaN, "inf" spelled out."""
    if math.isnan(value):
        return "not determined"
    if math.isinf(value):
        return "infinite" if value > 0 else "-infinite"
    if value == 0.0:
        return "0"
    magnitude = math.floor(math.log10(abs(value)))
    if -4 <= magnitude < 6:
        return _plain(round(value, digits - 1 - magnitude), max(0, digits - 1 - magnitude))
    return f"{value:.{digits - 1}e}"
