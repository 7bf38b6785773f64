"""How samples are laid out for the mapped functions (engine/chunks.py): the padded counts and
chunk sizes worked out by hand from the rule in ``padded_count``'s docstring, the padding rows,
and the shape of a term's checked samples."""

from __future__ import annotations

import numpy as np
import pytest

from casadi_calib.engine.chunks import CHUNK, STEP, Sampled, chunk_of, pad_rows, padded_count
from casadi_calib.engine.residuals import Observations


def test_the_chunk_and_its_step_are_512_and_64() -> None:
    assert (CHUNK, STEP) == (512, 64)


@pytest.mark.parametrize(("n", "padded"), [
    # one step up to 64
    (1, 64), (2, 64), (3, 64), (5, 64), (33, 64), (63, 64), (64, 64),
    # multiples of 64 up to 512
    (65, 128), (128, 128), (129, 192), (300, 320), (511, 512), (512, 512),
    # multiples of 512 beyond
    (513, 1024), (1024, 1024), (1025, 1536), (10_000, 10_240),
])
def test_padded_counts_by_hand(n: int, padded: int) -> None:
    assert padded_count(n) == padded


@pytest.mark.parametrize(("padded", "chunk"), [(1, 1), (64, 64), (320, 320), (512, 512),
                                                (1024, 512), (10_240, 512)])
def test_a_chunk_is_the_padded_count_up_to_512(padded: int, chunk: int) -> None:
    assert chunk_of(padded) == chunk


def test_padding_repeats_the_first_row() -> None:
    rows = np.arange(6.0).reshape(3, 2)
    padded = pad_rows(rows, 2)
    np.testing.assert_array_equal(padded, [[0, 1], [2, 3], [4, 5], [0, 1], [0, 1]])
    assert pad_rows(rows, 0) is rows  # nothing to pad: the rows themselves, not a copy


def test_the_shape_of_checked_samples_per_term() -> None:
    """Per term, in the order given: (padded count, shared whitening, diagonal whitening)."""
    obs = {"a": Observations(np.zeros((3, 2))), "b": Observations(np.zeros((70, 1)))}
    sampled = Sampled(obs, {"a": np.eye(2)[None], "b": np.ones((70, 1, 1))},
                      {"a": np.ones(3, bool), "b": np.ones(70, bool)},
                      {"a": True, "b": False}, {"a": False, "b": True})
    assert sampled.counts == (3, 70)
    assert sampled.shape == ((64, True, False), (128, False, True))
