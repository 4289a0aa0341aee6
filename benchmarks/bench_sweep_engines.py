"""Timing of ``psm sweep``'s engine check (:mod:`psm.validation.sweep_engines`): the CPU
seconds of each task of one checked sample (its Parseval prediction, each engine's
passive and controlled run with the flown controller), with the quick record (4 s) and
the design's full record (16 s), in this process; the first task of a sample also builds
its URDF and the engines' models. The sample is the reference tolerances' Sobol' sample
``--index`` (seed 0): the cost does not depend on which sample.

Run: ``python benchmarks/bench_sweep_engines.py [--index 1] [--quick-only]``. Prints a
Markdown table. Speed is reported, never asserted.
"""

from __future__ import annotations

import argparse

from _common import print_table
from psm.design.reader import shipped_design_text
from psm.design.tolerances import shipped_tolerances_text
from psm.validation import sweep_engines as se
from psm.validation import sweep_run
from psm.validation.feedforward_mujoco import engines
from psm.validation.gates import load_gates

DESIGN = shipped_design_text("reference")
TOLERANCES = shipped_tolerances_text("reference")


def one_sample(index: int, quick: bool) -> list[tuple[str, float]]:
    """CPU seconds of each task of sample ``index`` (each run's own count)."""
    gates = load_gates()
    plan = sweep_run.Plan("main", "sobol", 0, index + 1)
    ref = sweep_run.SampleRef(DESIGN, TOLERANCES, "bench", plan, index)
    pred = se.prediction(ref, quick, gates)
    out = [("Parseval prediction", float(pred["cpu_seconds"]))]
    for e in engines():
        for run in se.RUNS:
            r = se.engine_run(ref, e, run, quick, gates)
            if r["status"] != "ok":
                raise SystemExit(f"{e} {run}: {r['error']}")
            out.append((f"{e} {run} ({r['record_s']:g} s, {r['samples']} steps)",
                        float(r["cpu_seconds"])))  # fmt: skip
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--index", type=int, default=1)
    ap.add_argument("--quick-only", action="store_true")
    args = ap.parse_args()
    for quick in (True,) if args.quick_only else (True, False):
        rows = one_sample(args.index, quick)
        total = sum(t for _, t in rows)
        print(f"\n{'quick' if quick else 'full'} record, sample {args.index}:\n")
        print_table([(what, f"{t:.1f} s CPU") for what, t in rows]
                    + [("one checked sample, every task", f"{total:.1f} s CPU")])  # fmt: skip


if __name__ == "__main__":
    main()
