"""result.json written by ``casadi-calib solve`` for every simulated layout and every
``casadi-calib simulate KIND`` example, the noise-free TF layout among them: standard JSON
(no NaN), every listed output on disk."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from casadi_calib.batch import SOLVED
from casadi_calib.cli import _simulated_kinds, main
from casadi_calib.simulate.layouts import LAYOUTS
from tests.outputs.test_json_data import strict_json

# the layouts' cases run on the worker that has the run's layouts (conftest's GROUPS)
CASES = [pytest.param("layout", name, id=f"layout-{name}",
                      marks=pytest.mark.xdist_group("layouts")) for name in LAYOUTS] + [
    pytest.param("kind", k, id=f"kind-{k}") for k in _simulated_kinds()]


@pytest.mark.parametrize(("how", "name"), CASES)
def test_every_simulated_recording_writes_standard_result_json(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], request: pytest.FixtureRequest,
        how: str, name: str) -> None:
    """``simulate --layout NAME`` / ``simulate KIND`` then ``solve``: exit 0 (3 where the fit
    is doubtful), solved (ok, weak or suspect), result.json for every problem, standard JSON
    (no NaN), and ``--json`` too.
    The ``tf`` layout is noise-free (its TF is the joints' own FK): its residuals stay
    correlated to the end of the lag window (``saturated``), as the real Franka bag's do."""
    if how == "layout":  # the run's layouts (conftest), as `simulate --layout NAME` writes
        problem = request.getfixturevalue("simulated_layouts") / f"{name}.toml"
    else:
        assert main(["simulate", name, "--out", str(tmp_path / "sim")]) == 0
        problem = Path(capsys.readouterr().out.split("solve with: casadi-calib solve ")[1]
                       .strip())
    code = main(["solve", str(problem), "--out", str(tmp_path / "out"), "--json"])
    out = capsys.readouterr()
    assert code in (0, 3), out.err
    outcomes = strict_json(out.out)["problems"]
    assert outcomes and all(o["status"] in SOLVED for o in outcomes)
    for outcome in outcomes:
        doc = strict_json((Path(outcome["folder"]) / "result.json").read_text())
        assert doc["status"] == outcome["status"] and doc["outputs"]
        assert doc["outputs_not_written"] == {} and outcome["not_written"] == {}
        for file in doc["outputs"]:
            assert (Path(outcome["folder"]) / file).is_file()
        if doc["kind"] == "arm":
            assert all(math.isfinite(v) for v in doc["estimates"]["T_ba"]["xyz"])
    if name == "tf":
        (doc_tf,) = [strict_json((Path(o["folder"]) / "result.json").read_text()) for o in outcomes]
        assert doc_tf["sampling"]["arm"]["correlation"]["saturated"] is True
        assert "robot_calibrated.urdf" in doc_tf["outputs"]
