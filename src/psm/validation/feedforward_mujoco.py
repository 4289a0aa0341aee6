"""MuJoCo in the feedforward's time domain (issue 17): its controlled runs beside
Pinocchio's and PyBullet's in Table 2 and in the agreement with the linear loop
(:func:`psm.validation.claims_feedforward_time.model_agreement`), and the three-way
comparison of the three engines' controlled runs.

MuJoCo steps the same semi-implicit Euler at the design's time step with the same one
step of acceleration-to-force latency, so against Pinocchio it has no integrator term;
what it adds is its soft closures: the connect equalities realize a share ``d`` (solimp)
of each reference acceleration, so its reduced dynamics are off by at most ``S = 1 - d``
relative (:func:`psm.validation.claims_time.softness`). The controller cancels the
disturbance path with a model: a relative plant error ``S`` in the disturbance path
``G_P w`` and in the force path ``G_F K w`` leaves up to ``S (|G_P w| + |G_F K w|)``
uncancelled, and ``|G_F K w| <= |y_active| + |y_passive|``: relative to the active
response the bound's soft-closure term is ``S (2 |y_passive| + |y_active|) / |y_active|``
(norms over the record's window; the passive one from Pinocchio's passive run, the
active one the linear loop's).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.validation import runs, three_way
from psm.validation.claims_time import softness
from psm.validation.context import Context
from psm.validation.feedforward_loops import ENGINES, Rpy, closure_term, record_window

Array = NDArray[np.float64]

#: The key of MuJoCo's part in the model agreement (and in the gates' agreement_tolerance).
PART = "mujoco_pinocchio"


def engines() -> tuple[str, ...]:
    """The engines of the Table 2 runs: Pinocchio, PyBullet and MuJoCo when installed."""
    return (*ENGINES, "mujoco") if three_way.mujoco_installed() else ENGINES


def _norm(x: Array) -> float:
    return float(np.sqrt(np.sum(x**2)))


def agreement(
    ctx: Context, rpy: Rpy, kind: str, theta: Array, resolution: float
) -> dict[str, float]:
    """MuJoCo's controlled run of ``kind`` at ``rpy`` against Pinocchio's over the
    record's window, normalized by the linear loop ``theta`` (its platform rotation), with
    its bound: ``resolution`` (``a N``, the linear-part check's, as PyBullet's part) plus
    both runs' closure terms plus the soft-closure term (module docstring). Also the
    difference from PyBullet's run and each one's, for the three-way comparison."""
    hist = {e: runs.controlled_run(ctx, e, rpy, kind) for e in engines()}
    pin = hist["pinocchio"]
    win = record_window(ctx, pin)
    ref = theta[win]
    norm = _norm(ref)
    rms = norm / np.sqrt(len(ref))
    passive = runs.passive_run(ctx, "pinocchio", rpy).platform[win]
    soft = softness() * (2.0 * _norm(passive) + norm) / norm
    closure = closure_term(ctx, [pin, hist["mujoco"]], rms)
    mj = hist["mujoco"].platform[win]
    dev = _norm(mj - pin.platform[win]) / norm
    bound = resolution + closure + soft
    return {
        "deviation": dev,
        "bound": bound,
        "ratio": dev / bound,
        "soft_closures": soft,
        "closure": closure,
        "dev_pybullet_mujoco": _norm(mj - hist["pybullet"].platform[win]) / norm,
        "dev_pybullet_pinocchio": _norm(hist["pybullet"].platform[win] - pin.platform[win]) / norm,
        "full_mujoco": _norm(mj - ref) / norm,
    }


def three_way_summary(agreement_: dict[str, dict[Rpy, dict[str, float]]]) -> dict[str, Any] | None:
    """The three engines' controlled runs pairwise (largest normalized RMS difference over
    the orientations) and the odd one out, above the smallest resolution of the
    PyBullet-Pinocchio check (below it no engine can be told from another); None without
    MuJoCo."""
    if PART not in agreement_:
        return None
    rows = list(agreement_[PART].values())
    pairs = {
        "pinocchio - pybullet": max(r["dev_pybullet_pinocchio"] for r in rows),
        "pinocchio - mujoco": max(r["deviation"] for r in rows),
        "pybullet - mujoco": max(r["dev_pybullet_mujoco"] for r in rows),
    }
    floor = min(v["bound"] for v in agreement_["pybullet_pinocchio"].values())
    return {"pairwise": pairs, "odd_one_out": three_way.odd_of_pairs(pairs, floor),
            "floor": floor}  # fmt: skip


def detail(agreement_: dict[str, dict[Rpy, dict[str, float]]]) -> str:
    """One clause on MuJoCo for an agreement detail."""
    three = three_way_summary(agreement_)
    if three is None:
        return three_way.NOT_INSTALLED
    rows = agreement_[PART].values()
    return (
        f"MuJoCo meets Pinocchio to {max(r['deviation'] for r in rows):.1e}, "
        f"{max(r['ratio'] for r in rows):.2f} of its bound (the check's resolution, both "
        f"closures and S (2 |y_passive| + |y_active|) / |y_active| = "
        f"{max(r['soft_closures'] for r in rows):.1e} for its soft closures, S = "
        f"{softness():.0e}); its whole departure from the loop "
        f"{max(r['full_mujoco'] for r in rows):.1e}; " + three_way.describe(three, "")
    )
