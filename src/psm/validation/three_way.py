"""Three sources of one quantity side by side: the pairwise differences and the odd one out.

Two engines that agree can share a mistake of one kind; a third, built differently
(MuJoCo's soft convex constraints beside Pinocchio's and PyBullet's hard ones), shows
which one stands apart when one does. A source is the odd one out when the two others
agree with each other :data:`ODD_RATIO` times closer than either agrees with it, and its
difference is above ``floor`` (the smallest of the engines' tolerances: below it every
source agrees within its method, and who is closest is round-off); then its disagreement
is a finding to report, not something a wider tolerance hides.

Also the MuJoCo column's "not installed" state: MuJoCo is an optional dependency
(``pip install -e ".[mujoco]"``); without it a claim's MuJoCo value is ``None`` with
:data:`NOT_INSTALLED` in its detail, and nothing fails.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable, Mapping
from itertools import combinations
from typing import Any

import numpy as np

#: The odd one out is this many times farther from each of the two others than they are
#: from each other.
ODD_RATIO = 2.0
NOT_INSTALLED = "MuJoCo not installed (pip install -e '.[mujoco]')"


def mujoco_installed() -> bool:
    """Whether the optional ``mujoco`` package can be imported."""
    return importlib.util.find_spec("mujoco") is not None


def _max_abs(a: Any, b: Any) -> float:
    return float(np.max(np.abs(np.asarray(a, dtype=float) - np.asarray(b, dtype=float))))


def pairwise(
    values: Mapping[str, Any], distance: Callable[[Any, Any], float] = _max_abs
) -> dict[str, float]:
    """``{"a - b": distance(a, b)}`` for every pair of sources (in the given order);
    the default distance is the largest absolute difference."""
    return {f"{a} - {b}": distance(values[a], values[b]) for a, b in combinations(values, 2)}


def odd_of_pairs(pairs: Mapping[str, float], floor: float) -> str | None:
    """The odd one out (module docstring) of three sources from their pairwise
    differences ``{"a - b": value}`` (:func:`pairwise`), or None."""
    table = {frozenset(k.split(" - ")): v for k, v in pairs.items()}
    names = sorted({n for k in pairs for n in k.split(" - ")})
    if len(names) != 3:
        return None
    for odd in names:
        a, b = (n for n in names if n != odd)
        outer = min(table[frozenset((odd, a))], table[frozenset((odd, b))])
        if outer > floor and outer > ODD_RATIO * table[frozenset((a, b))]:
            return odd
    return None


def summary(
    values: Mapping[str, Any], floor: float, distance: Callable[[Any, Any], float] = _max_abs
) -> dict[str, Any]:
    """The pairwise differences and the odd one out (differences above ``floor``), for a
    record's ``extra``."""
    pairs = pairwise(values, distance)
    return {"pairwise": pairs, "odd_one_out": odd_of_pairs(pairs, floor)}


def describe(three: Mapping[str, Any], unit: str) -> str:
    """One clause for a record's detail."""
    pairs = ", ".join(f"{k} {v:.1e} {unit}" for k, v in three["pairwise"].items())
    odd = three["odd_one_out"]
    return f"pairwise: {pairs}; " + (f"odd one out: {odd}" if odd else "no odd one out")
