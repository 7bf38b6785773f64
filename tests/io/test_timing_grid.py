"""The clock offset's grid routines against independent computations: the interpolant's
table (scipy's Hermite spline), the prefix sums (cumsum, fsum), the pieces (a loop over the
points) and the whole standard error (the plain array formulas of time_offset's docstring)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.interpolate import CubicHermiteSpline

from casadi_calib.io.streams import JointStream
from casadi_calib.io.timing import (
    BLOCK_S,
    CUBIC_CHUNK,
    STILL_FRACTION,
    _gradient,
    _grid_offset,
    _Hermite,
    _piece_labels,
    _prefix_sums,
    grid_speed,
    lag_correlation,
)

T0 = 1_700_000_000_000_000_000


def _stamps(rng: np.random.Generator, count: int) -> np.ndarray:
    """Stamps at about 100 Hz with a jitter of +-3 ms (ns)."""
    return T0 + np.cumsum(rng.integers(7_000_000, 13_000_000, count))


def _scipy_spline(t_ns: np.ndarray, values: np.ndarray) -> tuple[CubicHermiteSpline, float]:
    """scipy's Hermite spline with the neighbours' differences as tangents (one-sided at the
    ends), in s from the first stamp, and the last stamp (s)."""
    t = (t_ns - t_ns[0]) / 1e9
    slope = np.empty_like(values)
    slope[1:-1] = (values[2:] - values[:-2]) / (t[2:] - t[:-2])[:, None]
    slope[0] = (values[1] - values[0]) / (t[1] - t[0])
    slope[-1] = (values[-1] - values[-2]) / (t[-1] - t[-2])
    return CubicHermiteSpline(t, values, slope), float(t[-1])


@pytest.mark.parametrize("queries", ["grid", "sparse", "on the stamps"])
def test_hermite_table_is_scipys_spline_sorted_or_not(queries: str) -> None:
    rng = np.random.default_rng(21)
    t_ns = _stamps(rng, 300)
    values = rng.normal(size=(300, 7))
    if queries == "grid":  # 0.5 ms steps, from before the first stamp to after the last
        query = np.arange(t_ns[0] - 20_000_000, t_ns[-1] + 20_000_000, 500_000)
    elif queries == "sparse":  # most intervals without a query: runs of length 0
        query = np.sort(rng.integers(t_ns[0], t_ns[-1], 40))
    else:
        query = t_ns.copy()
    spline, last = _scipy_spline(t_ns, values)
    expected = spline(np.clip((query - t_ns[0]) / 1e9, 0.0, last)).T
    table = _Hermite.of(t_ns, values)
    got = table.at(query)
    # values of a few units; either evaluation rounds by ~1e-15: 1e-12 is 1000 times that
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    # the unsorted path (a gather per query) computes each query's value the same way
    order = rng.permutation(query.size)
    assert np.array_equal(table.at(query[order]), got[:, order])


def test_hermite_table_of_two_stamps_is_linear() -> None:
    t_ns = T0 + np.array([0, 1_000_000_000])
    table = _Hermite.of(t_ns, np.array([[1.0, -2.0], [3.0, 2.0]]))
    got = table.at(T0 + np.array([-5, 250_000_000, 2_000_000_000]))
    np.testing.assert_allclose(got, [[1.0, 1.5, 3.0], [-2.0, -1.0, 2.0]], rtol=0, atol=1e-15)


@pytest.mark.parametrize("step_ns", [500_000, 499_999])
def test_grid_speed_of_joints_is_the_splines_difference_over_the_span(step_ns: int) -> None:
    # a 0.5 ms grid (its steps divide the span: values shared) and one that does not, each
    # over several chunks
    rng = np.random.default_rng(25)
    t_ns = _stamps(rng, 2000)
    position = np.cumsum(rng.normal(0.0, 0.01, (2000, 6)), axis=0)
    grid = t_ns[0] + 100_000_000 + step_ns * np.arange(2 * CUBIC_CHUNK + 77)
    spline, last = _scipy_spline(t_ns, position)

    def at(query: np.ndarray) -> np.ndarray:
        return np.asarray(spline(np.clip((query - t_ns[0]) / 1e9, 0.0, last)))

    expected = np.linalg.norm(at(grid + 50_000_000) - at(grid - 50_000_000), axis=1) / 0.1
    got = grid_speed(JointStream(t_ns, tuple("abcdef"), position), grid, 0.1)
    # positions of ~0.1 rad, each spline rounding by ~1e-16 of it: 1e-12 rad / 0.1 s margin
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-11)


def test_prefix_sums_are_the_cumulative_sums_across_chunks() -> None:
    rng = np.random.default_rng(22)
    x = rng.normal(size=3 * CUBIC_CHUNK + 5) + 3.0
    at = [np.array([0, 1, CUBIC_CHUNK, CUBIC_CHUNK + 1, x.size]),
          np.sort(rng.integers(0, x.size + 1, 50))]
    (c1, c1b), (c2, c2b) = _prefix_sums(x, at)
    for i, got1, got2 in ((0, c1, c2), (1, c1b, c2b)):
        # the same sequential additions as one cumsum: the same numbers
        assert np.array_equal(got1, np.r_[0.0, np.cumsum(x)][at[i]])
        assert np.array_equal(got2, np.r_[0.0, np.cumsum(x * x)][at[i]])
        # and the exact sums within a sequential sum's bound, n eps sum |x|
        for j, got in zip(at[i], got1, strict=True):
            exact = math.fsum(x[:j])
            assert abs(got - exact) <= j * 2.3e-16 * float(np.abs(x[:j]).sum()) + 1e-300


@pytest.mark.parametrize("size", [2, 3, 1000])
def test_gradient_is_numpys(size: int) -> None:
    f = np.random.default_rng(size).normal(size=size)
    assert np.array_equal(_gradient(f, 5e-4, np.empty(size)), np.gradient(f, 5e-4))


def _pieces_by_loop(moving: np.ndarray, grid_s: float) -> list[int]:
    """Each moving point's piece, point by point: a new piece at each move's first point
    and wherever ``since grid_s // BLOCK_S`` steps up (``since`` counted from the move's
    first point)."""
    labels, piece, start, block = [], -1, 0, 0.0
    for i, now in enumerate(moving):
        if not now:
            continue
        if i == 0 or not moving[i - 1]:
            start, block, piece = i, 0.0, piece + 1
        elif (i - start) * grid_s // BLOCK_S != block:
            block, piece = (i - start) * grid_s // BLOCK_S, piece + 1
        labels.append(piece)
    return labels


@pytest.mark.parametrize("grid_s", [5e-4, 1e-3])
def test_piece_labels_cut_each_move_into_blocks(grid_s: float) -> None:
    rng = np.random.default_rng(23)
    per_block = round(BLOCK_S / grid_s)
    runs = rng.integers(1, 3 * per_block, 40)  # moves from one point to three blocks
    gaps = rng.integers(1, 50, 40)
    moving = np.concatenate([np.r_[np.ones(r, bool), np.zeros(g, bool)]
                             for r, g in zip(runs, gaps, strict=True)])
    moving[0] = moving[-1] = True  # a move at each end of the grid
    moving[per_block + 10: per_block + 12] = True
    assert _piece_labels(moving, grid_s).tolist() == _pieces_by_loop(moving, grid_s)
    assert _piece_labels(np.zeros(10, bool), grid_s).size == 0


def _grid_offset_plain(grid: np.ndarray, a: np.ndarray, b: np.ndarray, max_offset_s: float,
                       grid_s: float, leverage: bool) -> tuple[int, float | None]:
    """time_offset's standard error in plain array formulas, a new array per step."""
    max_lag = round(max_offset_s / grid_s)
    core = slice(max_lag, grid.size - max_lag)
    m = grid.size - 2 * max_lag
    values = lag_correlation(a, b, max_lag)
    lags = np.arange(-max_lag, max_lag + 1)
    i = int(np.argmax(values))
    y0, y1, y2 = values[i - 1], values[i], values[i + 1]
    tau = (lags[i] + 0.5 * (y0 - y2) / (y0 - 2 * y1 + y2)) * grid_s
    a_core = a[core]
    b_tau = np.interp(grid[core] + tau, grid, b)
    b_dev = b_tau - b_tau.mean()
    beta_1 = float(np.sum(b_dev * (a_core - a_core.mean()))) / float(np.sum(b_dev * b_dev))
    beta_0 = a_core.mean() - beta_1 * b_tau.mean()
    n = b_tau - (a_core - beta_0) / beta_1
    d = np.gradient(a_core, grid_s) / beta_1
    moving = a_core > STILL_FRACTION * float(a_core.max())
    starts = np.r_[moving[0], moving[1:] & ~moving[:-1]]
    move = np.cumsum(starts) - 1
    since = np.arange(m) - np.flatnonzero(starts)[np.maximum(move, 0)]
    block = move * (int(since.max() * grid_s / BLOCK_S) + 1) + (since * grid_s // BLOCK_S)
    _, piece = np.unique(block[moving], return_inverse=True)
    G = np.bincount(piece, weights=(d * n)[moving])
    information = float(np.sum(d * d))
    if leverage:
        remaining = 1.0 - np.bincount(piece, weights=(d * d)[moving]) / information
        return round(tau * 1e9), float(np.sqrt(np.sum((G / remaining) ** 2)) / information)
    return round(tau * 1e9), float(np.sqrt(G.size / (G.size - 1) * np.sum(G**2)) / information)


@pytest.mark.parametrize("leverage", [False, True])
def test_grid_offset_is_the_plain_formulas(leverage: bool) -> None:
    # moves of 0.3-5 s (some cut into 2 s blocks) between stills, seen 12.3 ms later by b
    rng = np.random.default_rng(24)
    grid_s = 5e-4
    grid = np.arange(0.0, 60.0, grid_s)
    speed = np.zeros(grid.size)
    t = 1.0
    while t < 55.0:
        length = rng.uniform(0.3, 5.0)
        inside = (grid > t) & (grid < t + length)
        speed[inside] = np.sin(np.pi * (grid[inside] - t) / length) ** 2
        t += length + rng.uniform(0.5, 2.0)
    a = speed
    b = np.interp(grid - 0.0123, grid, speed) + rng.normal(0.0, 0.01, grid.size)
    got = _grid_offset(grid, a, b, 0.5, grid_s, leverage)
    offset, std = _grid_offset_plain(grid, a, b, 0.5, grid_s, leverage)
    assert got[0] == offset
    assert abs(got[0] - 12_300_000) < 1_000_000  # the correlation found the delay
    assert got[1] is not None and std is not None
    # the same operations on the same numbers, summed in the same order
    assert got[1] == pytest.approx(std, rel=1e-15)
