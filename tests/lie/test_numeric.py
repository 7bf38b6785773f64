"""Input checks of lie's numeric entry points: every defect of a rotation or transform is
refused with the caller's name for it (mutmut survivors of lie.py)."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib import lie
from casadi_calib.errors import InputError


def skewed(k: int) -> np.ndarray:
    """Unit columns with det > 0 but one pair 80 deg apart (k: which pair), or one column
    of length 1.1 (k = 3, 4)."""
    C = np.eye(3)
    t = np.radians(80.0)
    if k == 0:
        C[:, 1] = [np.cos(t), np.sin(t), 0.0]  # a . b = cos 80
    elif k == 1:
        C[:, 2] = [np.cos(t), 0.0, np.sin(t)]  # a . c
    elif k == 2:
        C[:, 2] = [0.0, np.cos(t), np.sin(t)]  # b . c
    else:
        C[:, k - 2] *= 1.1  # |b| or |c|
    return C


@pytest.mark.parametrize("k", range(5))
def test_every_orthonormality_defect_is_refused(k: int) -> None:
    C = skewed(k)
    assert np.linalg.det(C) > 0
    with pytest.raises(InputError, match=r"matrix at index 0 is not a rotation"):
        lie.rotation_to_quat_xyzw(C)
    T = lie.transform(np.eye(3), np.zeros(3))
    T[:3, :3] = C
    with pytest.raises(InputError, match=r"^T_ba: matrix at index 0 is not a rotation"):
        lie.as_transforms(T, "T_ba", batch=False)
    with pytest.raises(InputError, match=r"^se3_inverse: matrix at index 0 is not a rotation"):
        lie.se3_inverse(T)


def test_as_transforms_names_non_finite_and_non_rigid_input() -> None:
    T = np.eye(4)
    T[0, 3] = np.nan
    with pytest.raises(InputError, match=r"^T_et: ") as info:
        lie.as_transforms(T, "T_et", batch=False)
    assert "finite" in str(info.value)
    bottom = np.eye(4)
    bottom[3, 0] = 0.5
    with pytest.raises(InputError, match=r"^T_et: "):
        lie.as_transforms(bottom[None], "T_et")
    np.testing.assert_array_equal(lie.as_transforms(np.eye(4)[None], "T"), np.eye(4)[None])


def test_transform_takes_integer_rotations() -> None:
    T = lie.transform(np.eye(3, dtype=int), [1, 2, 3])
    assert T.dtype == float
    np.testing.assert_array_equal(T, [[1, 0, 0, 1], [0, 1, 0, 2], [0, 0, 1, 3], [0, 0, 0, 1]])


def test_a_symbolic_input_of_the_wrong_shape_is_named() -> None:
    import casadi as ca

    with pytest.raises(InputError, match=r"^so3_exp: expected a 3x1 input, got 2x1$"):
        lie.so3_exp(ca.SX.sym("w", 2))
    with pytest.raises(InputError, match=r"^se3_log: expected a 4x4 input, got 3x3$"):
        lie.se3_log(ca.MX.sym("T", 3, 3))


def test_as_transforms_names_the_expected_shape() -> None:
    """The shape in the message reads as a shape, not a tuple's repr ('N', 4, 4)."""
    import numpy as np
    import pytest

    from casadi_calib import lie
    from casadi_calib.errors import InputError

    with pytest.raises(InputError, match=r"^T_wt must have shape \(N, 4, 4\), got \(3, 4\)$"):
        lie.as_transforms(np.zeros((3, 4)), "T_wt")
    with pytest.raises(InputError, match=r"must have shape \(5, 4, 4\)"):
        lie.as_transforms(np.zeros((2, 4, 4)), "T_wt", 5)


def test_one_matrix_takes_the_single_path_with_the_batch_numbers_and_checks() -> None:
    """A single input is evaluated through a kept FunctionBuffer and checked by its own small
    formulas: the same numbers as in a batch, the same errors."""
    from casadi_calib.lie import numeric

    rng = np.random.default_rng(11)
    T, U = lie.se3_exp(rng.normal(size=6)), lie.se3_exp(rng.normal(size=6))
    cases = (("rotation_to_rpy", (T[:3, :3],)), ("rotation_to_quat_xyzw", (T[:3, :3],)),
             ("se3_inverse", (T,)), ("pose_error", (T, U)), ("se3_exp", (rng.normal(size=6),)))
    for name, args in cases:
        one = numeric._call_numpy(name, args)
        two = numeric._call_numpy(name, [np.stack([a, a]) for a in args])
        assert np.array_equal(one, two[0]) and np.array_equal(one, two[1]), name
        assert np.array_equal(numeric._call_numpy(name, [a[None] for a in args]), two[:1]), name
    for C in (T[:3, :3] * (1 + 2e-6), T[:3, :3] @ np.diag([1.0, 1.0, -1.0])):
        X = np.ascontiguousarray(C.reshape(-1, 9).T)
        for a, b in zip(numeric._rotation_error(C), numeric._rotation_errors(X, 3), strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15)
        with pytest.raises(InputError, match="matrix at index 0 is not a rotation"):
            lie.rotation_to_rpy(C)
    bad = T.copy()
    bad[3, 0] = 1e-3
    with pytest.raises(InputError, match=r"matrix at index 0 is not homogeneous \(bottom row"):
        lie.se3_inverse(bad)


def _stack(a: np.ndarray) -> np.ndarray:
    """(N, r, c) -> (r, N c) as horzcat, (N, r) -> (r, N): a mapped Function's input."""
    if a.ndim == 2:
        return a.T
    n, r, c = a.shape
    return a.transpose(1, 0, 2).reshape(r, n * c)


def _unstack(out: np.ndarray, n: int, shape: tuple[int, int]) -> np.ndarray:
    """A mapped Function's (r, N c) output -> (N, r, c), or (N, r) for c = 1."""
    r, c = shape
    if c == 1:
        return out.reshape(r, n).T.copy()
    return out.reshape(r, n, c).transpose(1, 0, 2).copy()


@pytest.mark.parametrize("n", [1, 2, 7])
def test_a_batch_through_the_kept_buffer_is_the_mapped_call(n: int) -> None:
    """A batch (one input: the Function itself) is evaluated through a kept FunctionBuffer of
    the mapped Function: every
    numeric function's numbers are those of the mapped Function called with its numpy
    arguments (``_stack``, ``DM`` conversions, ``_unstack``), to the bit, for each input
    shape; and a second call with other inputs of the same size (the buffer reused) too."""
    from casadi_calib.lie import numeric

    rng = np.random.default_rng(5)

    def inputs(shape: tuple[int, int]) -> np.ndarray:
        if shape == (3, 3):
            return np.asarray(lie.so3_exp(rng.normal(size=3)))[None].repeat(n, 0) @ np.asarray(
                lie.so3_exp(rng.normal(size=(n, 3))))
        if shape == (4, 4):
            return np.asarray(lie.se3_exp(rng.normal(size=(n, 6))))
        if shape == (4, 1):
            q = rng.normal(size=(n, 4))
            return q / np.linalg.norm(q, axis=1, keepdims=True)
        return rng.normal(size=(n, shape[0]))

    for name, (_, shapes, _) in numeric._SIGNATURES.items():
        for _ in range(2):
            args = [inputs(shape) for shape in shapes]
            function = numeric._numeric_function(name)
            stacked = [_stack(a) for a in args]
            expected = _unstack(np.asarray(function.map(n)(*stacked)), n, function.size_out(0))
            got = numeric._call_numpy(name, args)
            assert got.shape == expected.shape and np.array_equal(got, expected), name


def test_a_failed_evaluation_is_the_package_s_error(monkeypatch: pytest.MonkeyPatch) -> None:
    """CasADi's buffer reporting a failed evaluation (a non-zero ``ret()``, an internal error)
    is a CalibError naming the function and the batch's size, not a bare RuntimeError."""
    from casadi_calib.errors import CalibError
    from casadi_calib.lie import numeric

    class Failing:
        def set_arg(self, i: int, x: memoryview) -> None:
            pass

        def set_res(self, i: int, x: memoryview) -> None:
            pass

        def ret(self) -> int:
            return 1

    kept = numeric._buffers.__dict__.setdefault("kept", {})
    for n in (1, 3):
        monkeypatch.setitem(kept, ("se3_exp", n), (Failing(), lambda: None))
    with pytest.raises(CalibError, match=r"^se3_exp: CasADi's evaluation of 1 input failed"):
        lie.se3_exp(np.zeros(6))
    with pytest.raises(CalibError, match=r"^se3_exp: CasADi's evaluation of 3 inputs failed"):
        lie.se3_exp(np.zeros((3, 6)))


def test_all_finite_from_the_sum_and_one_by_one_when_it_overflows() -> None:
    from casadi_calib.lie.numeric import all_finite

    a = np.ones((100, 3))
    assert all_finite(a)
    for bad in (np.nan, np.inf, -np.inf):
        b = a.copy()
        b[57, 2] = bad
        assert not all_finite(b)
    huge = np.full(10, 1e308)  # finite numbers whose sum overflows
    assert all_finite(huge)
    huge[3] = -np.inf
    assert not all_finite(huge)
    assert not all_finite(np.array([np.inf, -np.inf]))  # a NaN sum


def test_an_empty_batch_gives_an_empty_batch() -> None:
    """(0, 4) quaternions are (0, 3, 3) rotations (CasADi evaluated once on empty inputs and
    the reshape failed: "cannot reshape array of size 9 into shape (3,0,3)")."""
    assert lie.quat_xyzw_to_rotation(np.zeros((0, 4))).shape == (0, 3, 3)
    assert np.asarray(lie.rotation_to_quat_xyzw(np.zeros((0, 3, 3)))).shape == (0, 4)
    assert np.asarray(lie.se3_inverse(np.zeros((0, 4, 4)))).shape == (0, 4, 4)


def test_a_row_stands_for_the_column_of_its_length_only() -> None:
    """A 1x3 row is taken for so3_exp's 3x1 column (transposed: the same rotation); a 1x4
    row is refused with both shapes named."""
    import casadi as ca
    import numpy as np

    w = ca.SX.sym("w", 1, 3)
    C = ca.Function("f", [w], [lie.so3_exp(w)])(np.array([[0.1, -0.2, 0.3]]))
    np.testing.assert_allclose(np.asarray(C), lie.so3_exp(np.array([0.1, -0.2, 0.3])),
                               atol=1e-15)
    with pytest.raises(InputError, match=r"^so3_exp: expected a 3x1 input, got 1x4$"):
        lie.so3_exp(ca.SX.sym("w", 1, 4))


def test_a_number_that_is_not_finite_is_refused_by_the_function_s_name() -> None:
    import casadi as ca
    import numpy as np

    for value in (np.array([np.nan, 0.0, 0.0]), ca.DM([np.inf, 0.0, 0.0])):
        with pytest.raises(InputError, match=r"^so3_exp: input contains non-finite values"):
            lie.so3_exp(value)
