"""Timings of the kinematics: adjustment (gradient against Newton), one forward
kinematics solve, the full workspace traversal, and optionally ``psm validate --quick``.

Run: ``python benchmarks/bench_kinematics.py [--validate]``. Prints a Markdown table
(median of repeated runs, wall time on this machine). Speed is reported, never asserted.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time

import numpy as np

from _common import median_time, print_table
from psm.design import reference_design
from psm.model.adjustment import adjust
from psm.model.kinematics import Geometry, forward_kinematics
from psm.model.trajectories import paper_trajectories
from psm.model.workspace import traverse_workspace
from psm.paper import ADJUSTMENT_EPS


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--validate", action="store_true", help="also time psm validate --quick")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)

    g = Geometry.from_design(reference_design())
    targets = np.vstack([p.rpy for p in paper_trajectories(g)])
    rows: list[tuple[str, str]] = []

    def solve_all(method: str, mu: float | None = None) -> tuple[float, float]:
        its = []
        for rpy in targets:
            its.append(adjust(g, rpy, method=method, eps=ADJUSTMENT_EPS, mu=mu).iterations)  # type: ignore[arg-type]
        return float(np.mean(its)), float(np.max(its))

    t_newton = median_time(lambda: solve_all("newton"), args.repeats)
    t_grad = median_time(lambda: solve_all("gradient"), args.repeats)
    t_grad_small = median_time(lambda: solve_all("gradient", 0.1), args.repeats)
    it_n, it_g, it_gs = solve_all("newton"), solve_all("gradient"), solve_all("gradient", 0.1)
    n = len(targets)
    rows.append(
        (
            f"adjustment, Newton, eps = 1e-6 m ({n} targets)",
            f"{t_newton / n * 1e6:.0f} us/target, {it_n[0]:.1f} iterations (max {it_n[1]:.0f})",
        )
    )
    rows.append(
        (
            "adjustment, gradient, optimal fixed mu, eps = 1e-6 m",
            f"{t_grad / n * 1e6:.0f} us/target, {it_g[0]:.1f} iterations (max {it_g[1]:.0f}); "
            f"Newton {t_grad / t_newton:.1f}x faster",
        )
    )
    rows.append(
        (
            "adjustment, gradient, mu = 0.1, eps = 1e-6 m",
            f"{t_grad_small / n * 1e6:.0f} us/target, {it_gs[0]:.1f} iterations "
            f"(max {it_gs[1]:.0f}); Newton {t_grad_small / t_newton:.1f}x faster",
        )
    )

    d = np.array([0.01, -0.008, 0.012, 0.0005, -0.0003, 0.0002])
    t_fk = median_time(lambda: [forward_kinematics(g, d) for _ in range(100)], args.repeats)
    rows.append(("forward kinematics, one pose (Newton from home)", f"{t_fk / 100 * 1e6:.0f} us"))

    ws = traverse_workspace(g)
    t_ws = median_time(lambda: traverse_workspace(g), args.repeats)
    rows.append(
        (f"workspace traversal, {len(ws.coarse)} boundary points, 2 mm", f"{t_ws * 1e3:.0f} ms")
    )

    if args.validate:
        with tempfile.TemporaryDirectory() as out:
            t0 = time.perf_counter()
            subprocess.run(
                [sys.executable, "-m", "psm.cli", "validate", "--quick", "--out", out],
                check=False,
                capture_output=True,
            )
            rows.append(
                ("psm validate --quick (reference design)", f"{time.perf_counter() - t0:.1f} s")
            )

    print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
