"""Timing of ``psm sweep`` (issue 15): the per-sample cost of each metric of
:func:`psm.sweep.metrics.sample_metrics` on the shipped reference tolerances, against its
floor (the batched solve the Parseval rejection needs: the dynamic stiffness of Eq. 25
solved on the refined grid for the fine forces and the support wrench, with the matrices
already built), and the sweep's throughput
in this process and on a local cluster of 1 and 2 workers (``psm.validation.sweep_run``,
chunks of samples as Dask tasks). From the measured costs: what 10^4 samples take here and
on a 64-core cluster (per-sample CPU over the cores, plus Dask's overhead per task, taken
as the measured wall of a cluster run beyond its compute).

Run: ``python benchmarks/bench_sweep.py [--samples 8] [--repeats 3]``. Prints Markdown
tables. Speed is reported, never asserted.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _common import median_time, print_table
from psm.design.reader import shipped_design_text
from psm.design.tolerances import shipped_tolerances_text
from psm.model import transmissibility as tr
from psm.paper import SUPPORT_CASES
from psm.sweep import metrics as sm
from psm.sweep.sampling import points
from psm.validation import sweep_run

DESIGN = shipped_design_text("reference")
TOLERANCES = shipped_tolerances_text("reference")
RPY = (0.0, 0.0, 0.0)


def parts(repeats: int) -> list[tuple[str, float]]:
    """Median seconds of each part of one sample's metrics (a drawn sample)."""
    from psm.model.kinematics import Geometry
    from psm.model.workspace import traverse_workspace

    tol, flown = sweep_run.prepared(DESIGN, TOLERANCES, "bench")
    draw = tol.draw(points("sobol", 0, tol.dimension, [1])[0])
    design = tol.design(draw)
    err = sm.LoopErrors.of(draw, design.disturbance.time_step)
    plant = sm.exact_plant(design, RPY)
    g = flown.gains[RPY]
    passive = sm.passive_rms(plant, design)
    shared = sm.open_loop(plant)
    f = passive.freq
    m, c, k = tr.mass_damping_stiffness(plant)
    s = tr.laplace(f)
    dyn = s * s * m + s * c + k
    rhs = np.zeros((m.shape[0], 9))
    rhs[:9] = np.eye(9)
    rhs_b = np.broadcast_to(rhs, (f.size, *rhs.shape))
    case = SUPPORT_CASES[1]
    plant_c = sm.exact_plant(design, RPY, case)
    rows = [
        ("read the perturbed design", median_time(lambda: tol.design(draw), repeats)),
        ("exact plant at (0, 0, 0)", median_time(lambda: sm.exact_plant(design, RPY), repeats)),
        ("attenuation: shared open loop, 400 points", median_time(
            lambda: sm.open_loop(plant), repeats)),
        ("attenuation, one controller", median_time(
            lambda: sm.attenuation_metrics(plant, g, flown.filters, err, shared), repeats)),
        (f"Parseval passive, {f.size} points", median_time(
            lambda: sm.passive_rms(plant, design), repeats)),
        ("Parseval rejection, one controller", median_time(
            lambda: sm.rejection_pct(design, g, err, passive), repeats)),
        (f"floor: one batched solve ({f.size} x {m.shape[0]}^2, 9 rhs)", median_time(
            lambda: np.linalg.solve(dyn, rhs_b), repeats)),
        ("stability of one case (Nyquist x2, margins)", median_time(
            lambda: sm.stability_metrics(plant_c, flown.case_gains[case.name], flown.filters,
                                         err, design.control.loop_delay), repeats)),
        ("workspace traversal", median_time(
            lambda: traverse_workspace(Geometry.from_design(design)), repeats)),
        ("frequency-domain metrics, both controllers (frequency_metrics)", median_time(
            lambda: sm.frequency_metrics(tol.design(draw), err, flown), repeats)),
        ("whole sample (sample_metrics)", median_time(
            lambda: sm.sample_metrics(design, draw, flown), max(1, repeats // 2))),
    ]  # fmt: skip
    return rows


def throughput(samples: int, workers: int, chunk: int) -> dict[str, float]:
    """One sweep of ``samples`` (no sensitivity design): wall and compute seconds."""
    t0 = time.perf_counter()
    r = sweep_run.run_sweep(DESIGN, TOLERANCES, samples=samples, sensitivity_budget=0,
                            workers=workers, chunk=chunk, source="bench")  # fmt: skip
    wall = time.perf_counter() - t0
    sweep = r.cost["per_kind"].get("sweep", {"tasks": 0, "seconds": 0.0})
    return {"wall": wall, "tasks": sweep["tasks"], "compute": sweep["seconds"],
            "graph_wall": r.cost["wall_seconds"]}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=8)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--chunk", type=int, default=4)
    args = ap.parse_args()
    rows = parts(args.repeats)
    print_table([(what, f"{t * 1e3:.1f} ms") for what, t in rows])
    per_sample = dict(rows)["whole sample (sample_metrics)"]
    # read the design, then flown and redesigned on one plant's shared solves
    freq_only = dict(rows)["frequency-domain metrics, both controllers (frequency_metrics)"]
    print()
    runs = {}
    for workers in (0, 1, 2):
        runs[workers] = throughput(args.samples, workers, args.chunk)
    print(
        "| mode | samples | tasks | wall [s] | samples/s | compute [s] |\n|---|---|---|---|---|---|"
    )
    for workers, r in runs.items():
        mode = "in process" if workers == 0 else f"local cluster, {workers} worker(s)"
        print(f"| {mode} | {args.samples} | {r['tasks']} | {r['graph_wall']:.1f} | "
              f"{args.samples / r['graph_wall']:.3f} | {r['compute']:.1f} |")  # fmt: skip
    # Dask's overhead per task: the 1-worker run's wall beyond its compute, per task
    one = runs[1]
    overhead = max(0.0, one["graph_wall"] - one["compute"]) / max(one["tasks"], 1)
    n = 10_000
    tasks = n / args.chunk
    print()
    print_table([
        ("per sample, every metric (measured above)", f"{per_sample:.2f} s"),
        ("per sample, frequency-domain metrics only", f"{freq_only:.2f} s"),
        ("Dask overhead per task (1-worker run: wall - compute, incl. start-up)",
         f"{overhead:.2f} s"),
        ("10^4 samples, every metric, 2 cores here", f"{n * per_sample / 2 / 60:.0f} min"),
        ("10^4 samples, frequency domain only, 2 cores here", f"{n * freq_only / 2 / 60:.0f} min"),
        ("10^4 samples, every metric, 64 cores",
         f"{(n * per_sample + tasks * overhead) / 64 / 60:.1f} min"),
    ])  # fmt: skip


if __name__ == "__main__":
    main()
