"""Timing of the claim ``stability.map``'s grid path (:mod:`psm.validation.map_grid`):
the CPU of the fast map (:func:`psm.model.stability_map.stability_map` on the claim's
grid) and of its checked sub-grid through the grid sweep (one ``psm sweep --grid
--grid-controller point`` row per point, every metric of ``--metrics all``), in one
process with one BLAS thread (as each task of the graph runs), quick and full; and the
largest relative difference of the delay margins the part reports.

Run: ``python benchmarks/bench_map_grid.py``. Prints a Markdown table. Speed is
reported, never asserted.
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from threadpoolctl import threadpool_limits

from psm.design.reader import reference_design
from psm.validation import claims_map as cmap
from psm.validation import map_grid as mg
from psm.validation.context import Context


def measure(quick: bool, out: Path) -> list[str]:
    ctx = Context(design=reference_design(), out_dir=out, quick=quick, verbose=False)
    try:
        c0 = time.process_time()
        m = cmap.stability_map_result(ctx).grid
        c_map = time.process_time() - c0
        needs = mg.grid_needs(ctx)
        c0 = time.process_time()
        for n in needs:
            ctx.result(n)
        c_grid = time.process_time() - c0
        check = mg.grid_check(ctx, m, cmap._past(ctx))
    finally:
        ctx.close()
    nm, nc = mg.map_shape(ctx)
    return ["quick" if quick else "full", f"{nm} x {nc}", f"{c_map:.2f}", str(len(needs)),
            f"{c_grid:.2f}", f"{c_grid / len(needs):.3f}", f"{check.margin:.1e}",
            f"{check.verdicts:g}"]  # fmt: skip


def main() -> None:
    rows = []
    with threadpool_limits(limits=1), tempfile.TemporaryDirectory() as tmp:
        for quick in (True, False):
            rows.append(measure(quick, Path(tmp) / ("quick" if quick else "full")))
    head = ["run", "map", "map CPU [s]", "grid points", "grid CPU [s]", "per point [s]",
            "margins, largest rel. diff.", "verdicts differing"]  # fmt: skip
    print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(r) + " |")


if __name__ == "__main__":
    main()
