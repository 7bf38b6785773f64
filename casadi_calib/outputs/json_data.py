"""The one JSON encoder of the package: ``result.json``, ``--json`` and the simulator's truth.

Results are built from numpy as much as from Python: a fit's ``saturated`` flag is a
``numpy.bool_``, a count a ``numpy.int64``, a matrix an ``ndarray``, and a noise-free recording
gives infinite or undefined ratios. :func:`plain` turns any of these into what JSON holds
(numpy scalars into ``bool``/``int``/``float``, arrays into nested lists, tuples into lists,
paths into text, every non-finite float into ``None``), and :func:`dumps` writes the result
(``indent=1``, ``allow_nan=False``: a NaN never reaches the file as the non-standard ``NaN``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import PurePath
from typing import Any

import numpy as np


def plain(value: Any) -> Any:
    """``value`` as plain JSON data (module docstring); a type JSON cannot hold otherwise is a
    ``TypeError`` naming it and where it is (``key.key[index]``)."""
    return _plain(value, "")


def _plain(value: Any, where: str) -> Any:
    if value is None or isinstance(value, (bool, str)):
        return value
    if isinstance(value, np.bool_):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        f = float(value)
        return f if math.isfinite(f) else None
    if isinstance(value, np.ndarray):
        return _plain(value.tolist(), where)
    if isinstance(value, PurePath):
        return str(value)
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{where}.{k}" if where else str(k)) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(value)]
    raise TypeError(f"{where or 'the document'}: a {type(value).__name__} is not JSON data")


def dumps(value: Any) -> str:
    """``value`` (:func:`plain`) as JSON text, one space of indent, without a final newline."""
    return json.dumps(plain(value), indent=1, allow_nan=False)
