"""outputs/json_data.py, the one JSON encoder: numpy scalars and arrays, non-finite floats,
paths, and what JSON cannot hold named with where it is."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from casadi_calib.outputs.json_data import dumps, plain


def strict_json(text: str) -> Any:
    """JSON as the standard has it: NaN and Infinity are refused."""
    def refuse(name: str) -> None:
        raise ValueError(f"non-standard JSON constant {name}")

    return json.loads(text, parse_constant=refuse)


def test_numpy_scalars_arrays_and_non_finite_numbers_become_json() -> None:
    value = {
        "saturated": np.bool_(True), "count": np.int64(7), "small": np.int32(-3),
        "ratio": np.float64(0.25), "single": np.float32(0.5), "undetermined": np.inf,
        "empty": float("nan"), "matrix": np.arange(6, dtype=float).reshape(2, 3),
        "flags": np.array([True, False]), "pair": (np.float64(-np.inf), 1),
        "path": Path("/a/b.bag"), "none": None,
    }
    text = dumps(value)
    back = strict_json(text)
    assert back == {
        "saturated": True, "count": 7, "small": -3, "ratio": 0.25, "single": 0.5,
        "undetermined": None, "empty": None, "matrix": [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]],
        "flags": [True, False], "pair": [None, 1], "path": "/a/b.bag", "none": None,
    }
    assert type(back["saturated"]) is bool and type(back["count"]) is int
    # the same bytes json.dumps gives the equal plain Python data (indent 1)
    assert text == json.dumps(back, indent=1)
    assert type(plain(np.bool_(False))) is bool and plain(np.float64(1e-300)) == 1e-300


def test_what_json_cannot_hold_is_named_with_where_it_is() -> None:
    """The path from the document's root (keys joined by dots, list indices in brackets, an
    array's elements as a list's), or "the document" for the root itself."""
    with pytest.raises(TypeError, match=r"^sampling\.arm\[1\]: a complex is not JSON data$"):
        plain({"sampling": {"arm": [1.0, 2j]}})
    with pytest.raises(TypeError, match=r"^ratio: a complex is not JSON data$"):
        plain({"ratio": 2j})
    with pytest.raises(TypeError, match=r"^fit\.m\[0\]: a complex is not JSON data$"):
        plain({"fit": {"m": np.array([2j, 1.0])}})  # a complex array: its first element
    with pytest.raises(TypeError, match=r"^the document: a complex is not JSON data$"):
        plain(2j)
    with pytest.raises(TypeError, match=r"^the document: a complex is not JSON data$"):
        dumps(2j)
