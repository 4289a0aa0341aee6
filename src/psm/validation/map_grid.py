"""The stability map of the claim ``stability.map`` through the grid sweep: an independent
path of the record on a sub-grid of the map's points.

The claim's map (:mod:`psm.validation.claims_map`) is made by the fast path
:func:`psm.model.stability_map.stability_map`: the nominal plant with the bus's spatial
inertia scaled inside ``M_eb`` and the fine damping varied, Appendix A gains per damping.
Here the same axes are a grid of ``psm sweep --grid`` (:mod:`psm.sweep.grid`):
``support_module.body=log:LO:HI:NM`` (a factor on the bus's mass and inertia) x
``actuators.c_f=log:LO:HI:NC``, LO, HI and N the map's own (``numpy.geomspace`` of the
same numbers on both sides, so the same values to the bit), with ``--grid-controller
point``: at each point the design file is rebuilt with that bus and damping, read and
checked by the design reader, the paper's controller built from that design, and the
sweep's metrics computed (:func:`psm.validation.sweep_grid.grid_chunk`, the function
``psm sweep --grid`` runs). Only a sub-grid is evaluated (:func:`checked_indices`:
:data:`QUICK_POINTS` or :data:`FULL_POINTS` per axis, evenly spread over the map's
indices, its corners among them), each point one :class:`~psm.validation.work.Need`
of the graph (pure: its key is the run's configuration and the point's index).

What is compared (:func:`grid_check`): at each checked point the delay margin of the
sweep's OSM case (``flown.OSM.delay_margin_s``: Nyquist without delay, the loci's gain
crossovers refined by brentq, :func:`psm.sweep.metrics.stability_metrics`) against the
map's, relative; and the sweep's Nyquist verdict at the design's loop delay
(``flown.OSM.stable``, a winding count at that delay, not read from the margin) against
the map's (margin above the delay).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.design import content_hash
from psm.design.reader import loads_design
from psm.model import stability_map as smap
from psm.validation import sweep_grid
from psm.validation.context import Context
from psm.validation.work import Need, memoized

Array = NDArray[np.float64]

#: Points per axis of the checked sub-grid, quick and full run. Measured
#: (benchmarks/bench_map_grid.py, one BLAS thread, the reference design): ~0.28 s CPU per
#: point for the sweep's metrics (four support cases' Nyquist tests and margins, the
#: frequency-domain metrics and the workspace: ``--metrics all``), so 3 x 3 points cost
#: 2.5 s CPU beside the quick 8 x 6 map's 1.8 s, and 6 x 6 points 10.1 s beside the full
#: 24 x 16 map's 10.5 s.
QUICK_POINTS = 3
FULL_POINTS = 6

#: The source name the grid's designs are read under (in a refused point's message).
SOURCE = "stability.map grid"

#: The grid sweep's keys of what is compared (the OSM case: the design's own support
#: module and damping, which the grid's axes set).
MARGIN_KEY = "flown.OSM.delay_margin_s"
STABLE_KEY = "flown.OSM.stable"


def map_shape(ctx: Context) -> tuple[int, int]:
    """Bus masses x fine dampings of the claim's map, quick or full."""
    return (8, 6) if ctx.quick else (24, 16)


def map_axes(ctx: Context) -> tuple[Array, Array]:
    """The map's bus-mass factors (0.8 of the lighter module's to twice the design's) and
    fine dampings (the design's to the large), both log-spaced."""
    d = ctx.design
    light = d.support_module_light.body.mass / d.support_module.body.mass
    nm, nc = map_shape(ctx)
    return np.geomspace(light / 1.25, 2.0, nm), np.geomspace(d.actuators.c_f,
                                                             d.actuators.c_f_large, nc)  # fmt: skip


def grid_specs(ctx: Context) -> tuple[str, str]:
    """The map's axes as ``psm sweep --grid`` takes them (the same LO, HI and N, written
    with ``repr``: read back to the same floats)."""
    fac, damp = map_axes(ctx)
    return (
        f"support_module.body=log:{float(fac[0])!r}:{float(fac[-1])!r}:{fac.size}",
        f"actuators.c_f=log:{float(damp[0])!r}:{float(damp[-1])!r}:{damp.size}",
    )


def checked_indices(ctx: Context) -> list[tuple[int, int]]:
    """The map's points (mass index, damping index) evaluated through the grid:
    :data:`QUICK_POINTS` (:data:`FULL_POINTS`) per axis at evenly spread indices, the
    first and last among them."""
    p = QUICK_POINTS if ctx.quick else FULL_POINTS

    def pick(n: int) -> list[int]:
        return [int(i) for i in np.unique(np.round(np.linspace(0, n - 1, min(p, n))))]

    nm, nc = map_shape(ctx)
    return [(i, j) for i in pick(nm) for j in pick(nc)]


@memoized
def design_text(ctx: Context) -> str | None:
    """The run's design as TOML text, the grid's input: the text it was read from if it
    still describes this design, else None (a design derived in code: no grid path)."""
    text = ctx.design.text
    if text is None or content_hash(loads_design(text)) != content_hash(ctx.design):
        return None
    return text


def _grid_point(ctx: Context, k: int) -> dict[str, Any]:
    text = design_text(ctx)
    if text is None:
        raise ValueError("the design was derived in code: no TOML text for the grid")
    (row,) = sweep_grid.grid_chunk(text, grid_specs(ctx), SOURCE, "point", (k,))
    return row


def grid_point_need(ctx: Context, i: int, j: int) -> Need:
    """The grid sweep's row of the map's point (mass ``i``, damping ``j``): grid point
    ``k = i NC + j`` (row-major, the mass axis first)."""
    nc = map_shape(ctx)[1]
    return Need("analytic", _grid_point, (i * nc + j,),
                f"stability map through the grid: point ({i}, {j})")  # fmt: skip


def grid_needs(ctx: Context) -> list[Need]:
    """The checked points' Needs (none without the design's text)."""
    if design_text(ctx) is None:
        return []
    return [grid_point_need(ctx, i, j) for i, j in checked_indices(ctx)]


@dataclass(frozen=True)
class GridCheck:
    """The grid path against the map: the deviations of the agreement part (None: not
    judged, ``reason`` says why), its detail and the points (``extra``)."""

    margin: float | None  # largest relative difference of the delay margins
    verdicts: float | None  # points whose verdicts at the loop delay differ
    detail: str
    points: list[dict[str, Any]]
    reason: str = ""


def _relative(a: float, b: float) -> float:
    """``|b - a| / a`` of two margins; 0 if equal (both infinite, or both zero), inf if
    of different kind (one finite, the other not; or one zero)."""
    if a == b:
        return 0.0
    if np.isfinite(a) and np.isfinite(b) and a > 0.0:
        return abs(b - a) / a
    return float("inf")


def grid_check(
    ctx: Context, m: smap.StabilityMap, past: Callable[[int, int, float], bool]
) -> GridCheck:
    """Compare the grid sweep's rows with the map ``m`` at :func:`checked_indices`
    (module docstring). ``past(i, j, tau)``: whether the point's loop, unstable from its
    margin on, is stable again at ``tau`` (past its first unstable interval: the map's
    margin does not say its side there, the point is left out of the verdicts)."""
    if design_text(ctx) is None:
        why = "the design was derived in code: no TOML text to rebuild at each point"
        return GridCheck(None, None, f"grid path not judged ({why})", [], why)
    tau = float(ctx.design.control.loop_delay)
    want = m.stable(tau)
    points: list[dict[str, Any]] = []
    worst, differ, left_out = 0.0, 0, 0
    for i, j in checked_indices(ctx):
        row = ctx.result(grid_point_need(ctx, i, j))
        ok = row.get("status") == "ok"
        a = float(m.delay_margin[i, j])
        b = float(row[MARGIN_KEY]) if ok else float("nan")
        rel = _relative(a, b) if ok else float("inf")
        stable = bool(row[STABLE_KEY]) if ok else None
        judged = not (a <= tau and past(i, j, tau))
        agree = stable is not None and stable == bool(want[i, j])
        worst = max(worst, rel)
        differ += judged and not agree
        left_out += not judged
        points.append({
            "i": i, "j": j, "factor": float(m.factors[i]), "c_f": float(m.dampings[j]),
            "map_margin_s": a if np.isfinite(a) else -1.0,
            "grid_margin_s": (b if np.isfinite(b) else -1.0) if ok else None,
            "relative": rel if np.isfinite(rel) else None,
            "map_stable": bool(want[i, j]), "grid_stable": stable, "verdict_judged": judged,
            "status": row.get("status"), "error": row.get("error", ""),
        })  # fmt: skip
    finite = [p for p in points if p["map_margin_s"] > 0.0]
    failed = [p for p in points if p["status"] != "ok"]
    detail = (
        f"the map through the grid sweep (psm sweep --grid {' --grid '.join(grid_specs(ctx))} "
        f"--grid-controller point: the design rebuilt at each point) on {len(points)} of "
        f"its points: delay margins within {worst:.1e} relative ({len(finite)} finite), "
        f"the Nyquist verdict at the design's {tau:g} s delay "
        + ("the same at every point" if not differ else f"different at {differ} points")
        + (f" ({left_out} past their first unstable interval left out)" if left_out else "")
        + (f"; {len(failed)} points not computed: {failed[0]['status']}" if failed else "")
    )
    return GridCheck(worst, float(differ), detail, points)
