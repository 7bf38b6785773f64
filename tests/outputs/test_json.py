"""The one JSON encoder (json_output.py): numpy scalars and arrays, non-finite floats, and
result.json written by ``casadi-calib solve`` for every simulated layout and every
``casadi-calib simulate KIND`` example, the noise-free TF layout among them."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from casadi_calib.batch import SOLVED
from casadi_calib.cli import _simulated_kinds, main
from casadi_calib.outputs.json_data import dumps, plain
from casadi_calib.simulate.layouts import LAYOUTS


def _strict(text: str) -> Any:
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
    back = _strict(text)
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
    with pytest.raises(TypeError, match=r"sampling\.arm\[1\]: a complex is not JSON data"):
        plain({"sampling": {"arm": [1.0, 2j]}})


CASES = [("layout", name) for name in LAYOUTS] + [("kind", k) for k in _simulated_kinds()]


@pytest.mark.parametrize(("how", "name"), CASES, ids=[f"{h}-{n}" for h, n in CASES])
def test_every_simulated_recording_writes_standard_result_json(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], how: str, name: str) -> None:
    """``simulate --layout NAME`` / ``simulate KIND`` then ``solve``: exit 0 (3 where the fit
    is doubtful), solved (ok, weak or suspect), result.json for every problem, standard JSON
    (no NaN), and ``--json`` too.
    The ``tf`` layout is noise-free (its TF is the joints' own FK): its residuals stay
    correlated to the end of the lag window (``saturated``), as the real Franka bag's do."""
    args = ["--layout", name] if how == "layout" else [name]
    assert main(["simulate", *args, "--out", str(tmp_path / "sim")]) == 0
    problem = Path(capsys.readouterr().out.split("solve with: casadi-calib solve ")[1].strip())
    code = main(["solve", str(problem), "--out", str(tmp_path / "out"), "--json"])
    out = capsys.readouterr()
    assert code in (0, 3), out.err
    outcomes = _strict(out.out)["problems"]
    assert outcomes and all(o["status"] in SOLVED for o in outcomes)
    for outcome in outcomes:
        doc = _strict((Path(outcome["folder"]) / "result.json").read_text())
        assert doc["status"] == outcome["status"] and doc["outputs"]
        assert doc["outputs_not_written"] == {} and outcome["not_written"] == {}
        for file in doc["outputs"]:
            assert (Path(outcome["folder"]) / file).is_file()
        if doc["kind"] == "arm":
            assert all(math.isfinite(v) for v in doc["estimates"]["T_ba"]["xyz"])
    if name == "tf":
        (doc_tf,) = [_strict((Path(o["folder"]) / "result.json").read_text()) for o in outcomes]
        assert doc_tf["sampling"]["arm"]["correlation"]["saturated"] is True
        assert "robot_calibrated.urdf" in doc_tf["outputs"]
