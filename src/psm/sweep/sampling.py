"""Points of a sample plan in the unit hypercube ``[0, 1)^d``, one per sample index.

Sample ``i``'s point depends only on the method, the seed, the dimension and ``i``, never
on which other samples are drawn with it, so any chunking of the indices over any number
of workers gives the same table:

- ``mc``: plain Monte Carlo, ``numpy.random.default_rng([seed, i]).random(d)`` (one
  independent stream per sample, keyed by the seed and the index);
- ``sobol``: scrambled Sobol' (``scipy.stats.qmc.Sobol``, Owen scrambling seeded by
  ``seed``); the point ``i`` of the sequence is reached with ``fast_forward(i)``, so a
  chunk of consecutive indices is drawn from its first index.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray
from scipy.stats import qmc

from psm.errors import ToleranceError

METHODS = ("sobol", "mc")

Array = NDArray[np.float64]


def check_samples(samples: int) -> int:
    """The number of samples of a sweep: a whole number, at least one."""
    if isinstance(samples, bool) or not isinstance(samples, int | np.integer) or samples < 1:
        raise ToleranceError("--samples", samples, "a sweep needs at least one sample")
    return int(samples)


def _runs(indices: Sequence[int]) -> list[tuple[int, int]]:
    """Consecutive runs ``(start, length)`` of sorted unique indices."""
    out: list[tuple[int, int]] = []
    for i in indices:
        if out and out[-1][0] + out[-1][1] == i:
            out[-1] = (out[-1][0], out[-1][1] + 1)
        else:
            out.append((i, 1))
    return out


def points(method: str, seed: int, dimension: int, indices: Sequence[int]) -> Array:
    """The points of samples ``indices`` (shape ``(len(indices), dimension)``)."""
    if method not in METHODS:
        raise ToleranceError("--method", method, f"must be one of {METHODS}")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ToleranceError("--seed", seed, "must be a non-negative integer")
    idx = [int(i) for i in indices]
    if any(i < 0 for i in idx):
        raise ToleranceError("sample index", min(idx), "must not be negative")
    if method == "mc":
        return np.array([np.random.default_rng([seed, i]).random(dimension) for i in idx])
    by_index: dict[int, Array] = {}
    for start, n in _runs(sorted(set(idx))):
        engine = qmc.Sobol(dimension, scramble=True, seed=seed)
        if start:
            engine.fast_forward(start)
        with warnings.catch_warnings():  # balance needs 2^m points from 0; a chunk is a part
            warnings.simplefilter("ignore", UserWarning)
            block = engine.random(n)
        by_index.update({start + k: block[k] for k in range(n)})
    return np.array([by_index[i] for i in idx]).reshape(len(idx), dimension)
