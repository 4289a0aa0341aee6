"""Speed of ``psm validate`` on the task graph: wall time, CPU time, critical path and
Dask's cost per task, with 1 and 2 local workers and on an external scheduler with two
``dask worker`` processes; optionally beside another commit of psm (``--against REV``),
in the same benchmark run, so both see the same machine load.

Per mode the run's own ``timings.json`` gives the wall time, the worker processes' CPU
(``cpu_seconds``), the client's (``client_cpu_seconds``: planning, the figures it writes),
the critical path (the longest chain of dependent tasks) and the floor
``max(critical path, CPU / workers)``; the overhead per task is the workers' time not
spent in a task, ``(workers * wall - sum of task seconds) / tasks`` (idle time included:
an upper bound on Dask's scheduling cost), beside the round trip of one empty task on the
same cluster. Every mode's results.json is compared byte for byte with the first's.

``--against REV`` runs REV's ``psm validate`` (its own default scheduling) from a
temporary copy of its tree (``git archive``) with this environment's packages
(PYTHONPATH to its ``src/``), first, before this tree's modes, and measures its CPU as that of the
process and all its descendants (os.wait4); each mode's CPU is then given as a ratio to
it. The machine's load average is printed before and after: compare CPU, not wall, on a
shared machine.

Run: ``python benchmarks/bench_validate.py [--quick] [--modes 0,1,2,external]
[--against REV] [--json FILE]``. Speed is reported, never asserted.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: The console script of this environment.
PSM = str(Path(sys.executable).with_name("psm"))
#: Empty tasks timed on a cluster for Dask's own round trip.
EMPTY_TASKS = 200
ROOT = Path(__file__).resolve().parents[1]


def _timed(cmd: list[str], env: dict[str, str] | None = None) -> tuple[float, float, int]:
    """Wall seconds, CPU seconds of the process and all its descendants (reaped by
    wait4), and the exit status of ``cmd``."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(proc.pid, 0)
    proc.returncode = os.waitstatus_to_exitcode(status)
    return time.perf_counter() - t0, usage.ru_utime + usage.ru_stime, proc.returncode


def _empty() -> None:
    return None


def _round_trip(address: str | None, workers: int) -> float:
    """Seconds per empty task on a cluster like the run's (Dask's scheduling cost)."""
    from distributed import Client, LocalCluster

    cluster = None
    if address is None:
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, dashboard_address=":0")
        address = cluster.scheduler_address
    with Client(address) as client:
        client.gather(client.map(lambda i: i, range(10)))  # warm
        t0 = time.perf_counter()
        client.gather([client.submit(_empty, pure=False) for _ in range(EMPTY_TASKS)])
        seconds = (time.perf_counter() - t0) / EMPTY_TASKS
    if cluster is not None:
        cluster.close()
    return seconds


class External:
    """``dask scheduler`` and two ``dask worker`` processes (one thread each)."""

    def __enter__(self) -> str:
        self.dir = Path(tempfile.mkdtemp(prefix="psm-bench-"))
        file = self.dir / "scheduler.json"
        dask = [sys.executable, "-m", "dask"]
        quiet: dict[str, Any] = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
        self.procs = [
            subprocess.Popen(
                [*dask, "scheduler", "--scheduler-file", str(file), "--port", "0",
                 "--dashboard-address", ":0"], **quiet)
        ]  # fmt: skip
        while not file.exists():
            time.sleep(0.2)
        worker = [*dask, "worker", "--scheduler-file", str(file), "--nthreads", "1"]
        self.procs += [subprocess.Popen(worker, **quiet) for _ in range(2)]
        address = str(json.loads(file.read_text())["address"])
        from distributed import Client

        with Client(address) as c:
            c.wait_for_workers(2)
        return address

    def __exit__(self, *exc: object) -> None:
        for p in reversed(self.procs):
            p.terminate()
            p.wait()
        shutil.rmtree(self.dir, ignore_errors=True)


def run_mode(mode: str, quick: bool, out: Path) -> dict[str, Any]:
    flags = ["--quick"] if quick else []
    if mode == "external":
        with External() as address:
            wall, cpu, rc = _timed([PSM, "validate", *flags, "--scheduler", address,
                                    "--out", str(out)])  # fmt: skip
            trip = _round_trip(address, 2)
        workers = 2
    else:
        workers = int(mode)
        wall, cpu, rc = _timed([PSM, "validate", *flags, "--workers", mode, "--out", str(out)])
        trip = _round_trip(None, workers) if workers > 0 else float("nan")
    t = json.loads((out / "timings.json").read_text())
    task_seconds = sum(x["seconds"] for x in t["tasks"])
    n_tasks = len(t["tasks"])
    return {
        "mode": mode,
        "exit": rc,
        "wall": wall,
        # the client's CPU and its local cluster's (wait4 reaps them); an external
        # cluster's workers are not our children: their own count from timings.json
        "cpu": cpu + (t["cpu_seconds"] if mode == "external" else 0.0),
        "critical": t["critical_path_seconds"],
        "floor": t["floor_seconds"],
        "client": t["client_cpu_seconds"],
        "tasks": n_tasks,
        "overhead": (workers * t["wall_seconds"] - task_seconds) / n_tasks if workers else 0.0,
        "round_trip": trip,
        "longest": max(t["tasks"], key=lambda x: x["seconds"]),
        "results": (out / "results.json").read_bytes(),
    }


def run_against(rev: str, quick: bool, out: Path) -> dict[str, Any]:
    tree = Path(tempfile.mkdtemp(prefix="psm-against-"))
    try:
        # the whole tree: a checkout reads its own validation/gates.toml, designs, ...
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev],
                                 check=True, capture_output=True).stdout  # fmt: skip
        subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
        env = dict(os.environ, PYTHONPATH=str(tree / "src"))
        code = "import sys; from psm.cli import main; sys.exit(main())"
        flags = ["--quick"] if quick else []
        wall, cpu, rc = _timed([sys.executable, "-c", code, "validate", *flags,
                                "--out", str(out)], env)  # fmt: skip
    finally:
        shutil.rmtree(tree, ignore_errors=True)
    return {"mode": f"{rev} (its default)", "exit": rc, "wall": wall, "cpu": cpu}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--modes", default="1,2,external")
    ap.add_argument("--against", default=None, help="another commit, run in the same benchmark")
    ap.add_argument("--json", default=None, help="also write the numbers to this file")
    args = ap.parse_args()
    base = Path(tempfile.mkdtemp(prefix="psm-bench-validate-"))
    load = [os.getloadavg()]
    against = None
    if args.against:
        print(f"running {args.against} ...", file=sys.stderr, flush=True)
        against = run_against(args.against, args.quick, base / "against")
    rows = []
    for mode in args.modes.split(","):
        print(f"running {mode} ...", file=sys.stderr, flush=True)
        rows.append(run_mode(mode, args.quick, base / mode))
    load.append(os.getloadavg())
    first = rows[0]["results"]
    print(f"`psm validate{' --quick' if args.quick else ''}`, {os.cpu_count()} cores, load "
          f"average (1, 5, 15 min) {', '.join(f'{x:.1f}' for x in load[0])} before, "
          f"{', '.join(f'{x:.1f}' for x in load[1])} after\n")  # fmt: skip
    header = (
        "| mode | wall [s] | CPU [s] | of it client [s] | CPU / against | critical path [s] "
        "| floor [s] | wall / floor | tasks | idle+overhead per task [s] "
        "| empty-task round trip [ms] | results.json |"
    )
    print(header)
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    if against is not None:
        print(f"| {against['mode']} | {against['wall']:.0f} | {against['cpu']:.0f} | | 1 "
              "| | | | | | | |")  # fmt: skip
    for r in rows:
        same = "same bytes" if r["results"] == first else "DIFFERS"
        ratio = f"{r['cpu'] / against['cpu']:.2f}" if against is not None else ""
        print(f"| {r['mode']} | {r['wall']:.0f} | {r['cpu']:.0f} | {r['client']:.0f} | {ratio} "
              f"| {r['critical']:.1f} | {r['floor']:.0f} | {r['wall'] / r['floor']:.2f} "
              f"| {r['tasks']} | {r['overhead']:.2f} | {r['round_trip'] * 1e3:.1f} "
              f"| {same} |")  # fmt: skip
    longest = max(rows, key=lambda r: r["critical"])["longest"]
    print(f"\nlongest task: {longest['label']} ({longest['seconds']:.1f} s)")
    for r in [*rows, *([against] if against else [])]:
        if r["exit"]:
            print(f"mode {r['mode']}: exit {r['exit']}", file=sys.stderr)
    if args.json:
        keep = [{k: v for k, v in r.items() if k != "results"} for r in rows]
        out = {"load": load, "against": against, "modes": keep, "quick": args.quick}
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n", encoding="utf-8")


if __name__ == "__main__":
    main()
