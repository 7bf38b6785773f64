"""How samples are laid out for the mapped functions: chunks of at most :data:`CHUNK`
samples, padded (:func:`padded_count`) with masked-out samples, and the checked
samples of every term (:class:`Sampled`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from casadi_calib.engine.residuals import Observations

Shape = tuple[tuple[int, bool, bool], ...]
"""Per term: the padded number of samples, whether all share one whitening matrix, and whether
the whitening matrices are diagonal (then given as their diagonals: m numbers, not m * m)."""

CHUNK = 512
"""Largest number of samples one mapped (compiled) function takes; more are evaluated in
chunks of this size, so the generated code, and the cache entry, do not depend on N."""


STEP = 64
"""Up to :data:`CHUNK` samples are padded to a multiple of this (at least one step)."""


def padded_count(n: int) -> int:
    """Samples after padding: :data:`STEP` up to it, the next multiple of it up to
    :data:`CHUNK`, then multiples of that. Padding samples are masked out (mask 0).

    Up to :data:`CHUNK` samples are one chunk whose sums run sample by sample, so the padding
    only adds masked zeros at the end: the sums are the same to the bit at any padded size,
    and the finer step saves evaluating up to half a chunk of padding (300 samples: 320
    evaluated, not 512), for at most 8 mapped sizes up to :data:`CHUNK`. Fewer samples than a
    step are padded to one step, not to a power of two: a mapped size is a compiled library
    (about 0.5 s of the compiler's time each), and the 56 masked samples an 8-sample problem
    then evaluates cost microseconds a pass (a problem file's arm with 8, 16 or 30 windows
    compiles one library instead of three)."""
    if n <= STEP:
        return STEP
    if n <= CHUNK:
        return STEP * -(-n // STEP)
    return CHUNK * -(-n // CHUNK)


def chunk_of(n_padded: int) -> int:
    return min(CHUNK, n_padded)


@dataclass(frozen=True)
class Sampled:
    """Checked samples of every term, with their whitening matrices and masks."""

    observations: dict[str, Observations]
    whitening: dict[str, np.ndarray]
    masks: dict[str, np.ndarray]
    shared: dict[str, bool]
    diagonal: dict[str, bool]
    # The Evaluator of these samples per problem (id), so preparing them happens once.
    evaluators: dict[int, Any] = field(default_factory=dict, compare=False, repr=False)

    @property
    def counts(self) -> tuple[int, ...]:
        return tuple(o.data.shape[0] for o in self.observations.values())

    @property
    def shape(self) -> Shape:
        return tuple(
            (padded_count(o.data.shape[0]), self.shared[k], self.diagonal[k])
            for k, o in self.observations.items()
        )


def pad_rows(rows: np.ndarray, pad: int) -> np.ndarray:
    """``rows`` followed by ``pad`` copies of its first row (padding samples are masked out)."""
    return np.concatenate([rows, np.repeat(rows[:1], pad, axis=0)]) if pad else rows
