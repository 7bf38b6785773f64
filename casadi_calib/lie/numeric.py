"""Numeric inputs of :mod:`casadi_calib.lie`: shape and value checks (finite, unit quaternions,
orthonormal rotations, homogeneous transforms), and evaluation through cached SX Functions,
mapped over a leading batch dimension for numpy arrays."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from functools import cache
from typing import Any

import casadi as ca
import numpy as np

from casadi_calib.errors import CalibError, InputError
from casadi_calib.lie import expressions as ex

UNIT_TOLERANCE = 1e-6
"""Accepted deviation of a numeric quaternion's norm from 1, and of ``C^T C`` from ``I``.

Inputs within it are normalised (quaternions) or used as they are (rotations); beyond it the
conversion raises :class:`~casadi_calib.errors.InputError`."""

_Symbolic = (ca.SX, ca.MX)


def is_symbolic(*args: Any) -> bool:
    return any(isinstance(a, _Symbolic) for a in args)


def is_dm(*args: Any) -> bool:
    return any(isinstance(a, ca.DM) for a in args)



@cache
def _numeric_function(name: str) -> ca.Function:
    """An SX Function of one of the private implementations, built once on first use."""
    impl, shapes, _ = _SIGNATURES[name]
    args = [ca.SX.sym(f"x{i}", *shape) for i, shape in enumerate(shapes)]
    return ca.Function(name, args, [impl(*args)])


def _as_shape(name: str, value: Any, shape: tuple[int, int]) -> Any:
    rows, cols = value.shape if hasattr(value, "shape") and len(value.shape) == 2 else (-1, -1)
    if (rows, cols) != shape and not (cols == shape[0] and rows == 1 and shape[1] == 1):
        raise InputError(f"{name}: expected a {shape[0]}x{shape[1]} input, got {rows}x{cols}")
    return value.T if (rows, cols) != shape else value


def dispatch(name: str, *args: Any) -> Any:
    """Symbolic inputs go through the implementation, numeric ones through a cached Function."""
    impl, shapes, check = _SIGNATURES[name]
    if is_symbolic(*args):
        return impl(*(_as_shape(name, a, s) for a, s in zip(args, shapes, strict=True)))
    if is_dm(*args):
        dms = [_as_shape(name, ca.DM(a), s) for a, s in zip(args, shapes, strict=True)]
        numeric = [np.asarray(d, dtype=float) for d in dms]
        check_finite(name, numeric)
        if check is not None:
            check(name, *numeric)
        return _numeric_function(name)(*dms)
    return _call_numpy(name, args)


def _numpy_core_shape(shape: tuple[int, int]) -> tuple[int, ...]:
    return (shape[0],) if shape[1] == 1 else shape


def _call_numpy(name: str, args: Sequence[Any]) -> np.ndarray:
    """Evaluate on numpy arrays; a leading batch dimension is mapped in one Function call."""
    _, shapes, check = _SIGNATURES[name]
    arrays = [np.asarray(a, dtype=float) for a in args]
    batch: tuple[int, ...] | None = None
    flat: list[np.ndarray] = []
    for a, shape in zip(arrays, shapes, strict=True):
        core = _numpy_core_shape(shape)
        if a.shape == (shape[0], 1) and shape[1] == 1:
            a = a[:, 0]
        if a.ndim < len(core) or a.shape[a.ndim - len(core) :] != core or a.ndim > len(core) + 1:
            raise InputError(
                f"{name}: expected an array of shape {core} or (N, *{core}), got {a.shape}"
            )
        this_batch = a.shape[: a.ndim - len(core)]
        if batch is not None and this_batch != batch:
            raise InputError(f"{name}: inputs have different batch shapes {batch} and {this_batch}")
        batch = this_batch
        flat.append(a.reshape((-1, *core)))
    check_finite(name, flat)
    if check is not None:
        check(name, *flat)
    n = int(flat[0].shape[0])
    if n == 0:  # an empty batch: CasADi would evaluate once, on empty inputs
        return np.zeros((0, *_numpy_core_shape(_numeric_function(name).size_out(0))))
    result = _evaluate(name, flat, n)
    return result if batch else result[0]


_buffers = threading.local()


MAPPED_KEPT = 64
"""Functions with their buffers kept per thread (:func:`_evaluate`), one per function and
batch size; beyond this many the kept ones are dropped and made again as needed."""


def _evaluate(name: str, args: Sequence[np.ndarray], n: int) -> np.ndarray:
    """The cached Function of ``name`` on ``n >= 1`` inputs (each ``(n, *core)``): the Function
    itself for one, ``function.map(n)`` for more, through a ``casadi.FunctionBuffer`` kept per
    thread: the same evaluation as calling the Function with numpy arguments (the same numbers)
    without its conversions to and from ``DM`` (one pose: about 2 us a call instead of
    50-80 us; 150 poses' ``se3_log``: 0.19 instead of 0.6 ms). The inputs are written in the
    mapped Function's column-major ``(r, n c)`` layout (the samples side by side, as
    ``horzcat``) and its output read back from it (the path of a call with numpy arguments is
    the tests' reference, tests/lie/test_numeric.py); the result is ``(n, *core_out)``. Raises
    :class:`CalibError` if CasADi reports the evaluation failed (an internal error)."""
    held: dict[tuple[str, int], Any] = _buffers.__dict__.setdefault("kept", {})
    function = _numeric_function(name)
    if (name, n) not in held:
        if len(held) >= MAPPED_KEPT:
            held.clear()
        held[name, n] = (function if n == 1 else function.map(n)).buffer()
    buffer, run = held[name, n]
    # (r, n c) column-major is (n, c, r) row-major: each sample's columns one after another
    columns = [np.ascontiguousarray(a.transpose(0, 2, 1) if a.ndim == 3 else a).reshape(-1)
               for a in args]
    for i, x in enumerate(columns):
        buffer.set_arg(i, memoryview(x))  # type: ignore[arg-type]
    rows, cols = function.size_out(0)
    out = np.empty(rows * n * cols)
    buffer.set_res(0, memoryview(out))  # type: ignore[arg-type]
    run()
    if buffer.ret():
        raise CalibError(f"{name}: CasADi's evaluation of {n} input{'s' if n > 1 else ''} failed "
                         "(an internal error: please report it with the inputs)")
    if cols == 1:
        return out.reshape(n, rows)
    return out.reshape(n, cols, rows).transpose(0, 2, 1).copy()


def all_finite(a: Any) -> bool:
    """Whether every number of ``a`` is finite, from its sum when that is finite (a NaN or an
    infinity makes the sum NaN or infinite; finite numbers make an infinite sum only by
    overflowing, and are then checked one by one): one pass, no mask as large as ``a``."""
    with np.errstate(over="ignore", invalid="ignore"):
        if np.isfinite(np.sum(a)):
            return True
    return bool(np.all(np.isfinite(a)))


def check_finite(name: str, arrays: Sequence[np.ndarray]) -> None:
    for a in arrays:
        if not all_finite(a):
            raise InputError(f"{name}: input contains non-finite values (nan or inf)")


def check_quaternions(name: str, q: np.ndarray) -> None:
    norms = np.linalg.norm(q.reshape(-1, 4), axis=1)
    bad = np.flatnonzero(np.abs(norms - 1) > UNIT_TOLERANCE)
    if bad.size:
        i = int(bad[0])
        what = "zero" if norms[i] == 0 else "non-unit"
        raise InputError(
            f"{name}: {what} quaternion (x, y, z, w) at index {i}: norm {norms[i]:.9g} differs "
            f"from 1 by more than {UNIT_TOLERANCE:g}"
        )


def _rotation_errors(X: np.ndarray, row: int) -> tuple[np.ndarray, np.ndarray]:
    """``max |C^T C - I|`` and ``det C`` per matrix, from ``X[row * r + c]``, the (N,)
    contiguous array of every matrix's ``C[r, c]``: with columns a, b, c, from their six dot
    products and ``det = a . (b x c)``, each an operation on whole contiguous arrays (products
    of strided (N, 3) columns, a batched Gram matrix or ``np.linalg.det`` are slower)."""
    a, b, c = ([X[row * r + k] for r in range(3)] for k in range(3))

    def dot(u: list[np.ndarray], v: list[np.ndarray]) -> np.ndarray:
        return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]

    err = np.abs(dot(a, a) - 1)
    for e in (dot(b, b) - 1, dot(c, c) - 1, dot(a, b), dot(a, c), dot(b, c)):
        np.maximum(err, np.abs(e), out=err)
    cross = [b[1] * c[2] - b[2] * c[1], b[2] * c[0] - b[0] * c[2], b[0] * c[1] - b[1] * c[0]]
    return err, dot(a, cross)


def _raise_unless_rotations(name: str, err: np.ndarray, det: np.ndarray) -> None:
    bad = np.flatnonzero((err > UNIT_TOLERANCE) | (det <= 0))
    if bad.size:
        i = int(bad[0])
        raise InputError(
            f"{name}: matrix at index {i} is not a rotation (max |C^T C - I| = {err[i]:.3g}, "
            f"det = {det[i]:.6g}; tolerance {UNIT_TOLERANCE:g})"
        )


def _rotation_error(C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_rotation_errors` of one matrix C (3 x 3), from ``C^T C`` and its determinant
    (a handful of small numpy calls instead of some thirty on arrays of one number)."""
    err = np.abs(C.T @ C - np.eye(3)).max()
    det = (C[0, 0] * (C[1, 1] * C[2, 2] - C[1, 2] * C[2, 1])
           - C[0, 1] * (C[1, 0] * C[2, 2] - C[1, 2] * C[2, 0])
           + C[0, 2] * (C[1, 0] * C[2, 1] - C[1, 1] * C[2, 0]))
    return np.array([err]), np.array([det])


def check_rotations(name: str, C: np.ndarray) -> None:
    if C.size == 9:
        _raise_unless_rotations(name, *_rotation_error(C.reshape(3, 3)))
        return
    X = np.ascontiguousarray(C.reshape(-1, 9).T)  # X[3 r + c]: every matrix's C[r, c]
    _raise_unless_rotations(name, *_rotation_errors(X, 3))


def check_transforms(name: str, *Ts: np.ndarray) -> None:
    for T in Ts:
        if T.size == 16:
            one = T.reshape(4, 4)
            if np.abs(one[3] - (0.0, 0.0, 0.0, 1.0)).max() > UNIT_TOLERANCE:
                raise InputError(
                    f"{name}: matrix at index 0 is not homogeneous "
                    f"(bottom row {one[3].tolist()} instead of [0, 0, 0, 1])"
                )
            _raise_unless_rotations(name, *_rotation_error(one[:3, :3]))
            continue
        X = np.ascontiguousarray(T.reshape(-1, 16).T)  # X[4 r + c]: every matrix's T[r, c]
        bottom = np.abs(X[12])
        np.maximum(bottom, np.abs(X[13]), out=bottom)
        np.maximum(bottom, np.abs(X[14]), out=bottom)
        np.maximum(bottom, np.abs(X[15] - 1.0), out=bottom)
        bad = np.flatnonzero(bottom > UNIT_TOLERANCE)
        if bad.size:
            i = int(bad[0])
            raise InputError(
                f"{name}: matrix at index {i} is not homogeneous "
                f"(bottom row {T.reshape(-1, 4, 4)[i, 3, :].tolist()} instead of [0, 0, 0, 1])"
            )
        _raise_unless_rotations(name, *_rotation_errors(X, 4))


_Check = Callable[..., None] | None
_SIGNATURES: dict[str, tuple[Callable[..., Any], tuple[tuple[int, int], ...], _Check]] = {
    "so3_hat": (ex.so3_hat, ((3, 1),), None),
    "so3_vee": (ex.so3_vee, ((3, 3),), None),
    "so3_exp": (ex.so3_exp, ((3, 1),), None),
    "so3_log": (ex.so3_log, ((3, 3),), check_rotations),
    "se3_exp": (ex.se3_exp, ((6, 1),), None),
    "se3_log": (ex.se3_log, ((4, 4),), check_transforms),
    "se3_inverse": (ex.se3_inverse, ((4, 4),), check_transforms),
    "pose_error": (ex.pose_error, ((4, 4), (4, 4)), check_transforms),
    "se3_left_jacobian_inverse": (ex.se3_left_jacobian_inverse, ((6, 1),), None),
    "se3_adjoint": (ex.se3_adjoint, ((4, 4),), check_transforms),
    "quat_xyzw_to_rotation": (ex.quat_xyzw_to_rotation, ((4, 1),), check_quaternions),
    "rotation_to_quat_xyzw": (ex.rotation_to_quat_xyzw, ((3, 3),), check_rotations),
    "rpy_to_rotation": (ex.rpy_to_rotation, ((3, 1),), None),
    "rotation_to_rpy": (ex.rotation_to_rpy, ((3, 3),), check_rotations),
}
