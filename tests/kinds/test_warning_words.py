"""Issue 30: the warnings a problem file's user reads name the file's keys, not the Python API
(``Prior(..., intended=True)``, ``calibrate_force_tilt``): each warning of the kinds that
offers a remedy through a key, read through the problem file as ``casadi-calib`` does."""

from __future__ import annotations

from pathlib import Path

from casadi_calib.errors import collecting
from casadi_calib.kinds.arm import arm_calibrator
from casadi_calib.pipeline import load_problem, solve_problem

ROOT = Path(__file__).resolve().parents[2]
PROBLEMS = ROOT / "problems"


def test_an_arm_prior_is_marked_by_its_problem_file_key() -> None:
    """The bundled arm's [parameters.T_et] prior_sigma: the engine's warning of a direction
    only that prior determines tells to set [parameters.T_et] prior_intended (the engine's
    tests check that a prior's ``mark`` is what the warning says)."""
    spec = load_problem(PROBLEMS / "arm.toml")
    calibrator = arm_calibrator(spec)
    priors = {b.name: b.prior for b in calibrator.blocks if b.prior is not None}
    assert priors["T_et"].mark == "set [parameters.T_et] prior_intended = true"
    assert "T_ba" not in priors  # the file gives T_ba no prior


def test_one_orientation_in_orientation_mode_names_the_mode_key(tmp_path: Path) -> None:
    """The bundled force recording holds one orientation: ``mode = "orientation"`` cannot
    determine the yaw, and the warning's remedy is the file's ``[options] mode = "tilt"``."""
    text = (PROBLEMS / "force.toml").read_text()
    text = text.replace('mode = "tilt"', 'mode = "orientation"')
    text = text.replace('"recordings/', f'"{PROBLEMS}/recordings/')
    path = tmp_path / "force.toml"
    path.write_text(text)
    with collecting():  # the host's warnings untouched: the result carries them
        solved = solve_problem(load_problem(path))
    (message,) = [w for w in solved.warnings if "one orientation" in w]
    assert message.endswith('are not determined; set [options] mode = "tilt" (the tilt alone) '
                            "or record at several arm configurations"), message
    assert "calibrate_force" not in " ".join(solved.warnings)


def test_a_centre_turned_about_one_axis_names_the_planar_key(tmp_path: Path) -> None:
    """``planar = false`` on the bundled rotation recording (turns about the vertical only):
    r_v_bv.z is not determined, and the warning's remedy is the file's ``planar`` key."""
    text = (PROBLEMS / "base_centre.toml").read_text()
    text = text.replace("height = -0.32", "height = -0.32\nplanar = false")
    text = text.replace('"recordings/', f'"{PROBLEMS}/recordings/')
    text = text.replace('"base_yaw.toml"', f'"{PROBLEMS / "base_yaw.toml"}"')
    path = tmp_path / "base_centre.toml"
    path.write_text(text)
    with collecting():
        solved = solve_problem(load_problem(path))
    (message,) = [w for w in solved.warnings if "all about one axis" in w]
    assert message.endswith("; set [options] planar = true with the known height"), message
    assert "planar=True" not in " ".join(solved.warnings)
