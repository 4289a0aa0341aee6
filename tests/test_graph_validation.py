"""psm validate as a Dask graph (issue 14): the same results.json byte for byte in this
process, on a local cluster and on an external one; a worker killed mid-run costs its
tasks a retry, not the run; Ctrl-C closes the cluster and leaves no process behind.

The local-cluster run is the session's quick validation (``quick_run`` in conftest.py,
two worker processes); the others run here, on the same machine, so their bytes must be
the same (across machines only agreement within each gate is promised: psm compare).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest

from cluster import PROCESS_SECONDS
from psm.design import reference_design
from psm.validation.runner import run

#: The console script of this environment (the tests drive psm as a user does).
PSM = str(Path(sys.executable).with_name("psm"))
#: How long the Ctrl-C test lets the cluster work before the interrupt [s]: far inside a
#: quick run (over 40 s on two cores).
CLUSTER_UP_SECONDS = 3.0


def _records(payload: dict[str, Any], prefix: str) -> str:
    """The records of the claims ``prefix`` selects, as results.json writes them."""
    chosen = [r for r in payload["claims"] if r["id"].startswith(prefix)]
    assert chosen, prefix
    return json.dumps(chosen, indent=2)


def _differences(a: dict[str, Any], b: dict[str, Any], prefix: str) -> str:
    """Where two payloads' records of ``prefix`` differ (field paths and both values), so
    a failure says which claim and which number moved."""
    out: list[str] = []

    def walk(x: Any, y: Any, path: str) -> None:
        if isinstance(x, dict) and isinstance(y, dict):
            for k in sorted(set(x) | set(y)):
                walk(x.get(k), y.get(k), f"{path}.{k}")
        elif isinstance(x, list) and isinstance(y, list) and len(x) == len(y):
            for i, (u, v) in enumerate(zip(x, y, strict=True)):
                walk(u, v, f"{path}[{i}]")
        elif x != y:
            out.append(f"{path}: {x!r:.80} (in process) != {y!r:.80} (cluster)")

    ra = {r["id"]: r for r in a["claims"] if r["id"].startswith(prefix)}
    rb = {r["id"]: r for r in b["claims"] if r["id"].startswith(prefix)}
    walk(ra, rb, "")
    return "\n".join(out[:40])


#: The claims run in this process against the local cluster: the feedforward claims, whose
#: tasks share the most warm state in one process (the Pinocchio simulator and the pose
#: linearizations kept per process, the memoized loops, both engines' controlled runs),
#: where on the cluster they are spread over two processes in whatever order.
IN_PROCESS = "feedforward."


def test_in_process_gives_the_local_cluster_s_bytes(quick_run, tmp_path):
    """``--workers 0`` (Dask's in-process mode, every task in one process after the other)
    against the local cluster: the same records, byte for byte."""
    _, payload, _ = quick_run
    run(reference_design(), tmp_path, quick=True, only=IN_PROCESS, verbose=False, workers=0)
    here = json.loads((tmp_path / "results.json").read_text(encoding="utf-8"))
    assert _records(here, IN_PROCESS) == _records(payload, IN_PROCESS), _differences(
        here, payload, IN_PROCESS
    )


def _descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (children, their children, ...), from /proc."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    found: set[int] = set()
    frontier = {pid}
    while frontier:
        frontier = {c for c, p in parents.items() if p in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    """``pid`` exists and is not a zombie (an exited process not yet reaped)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def _wait_gone(pids: set[int]) -> set[int]:
    deadline = time.monotonic() + PROCESS_SECONDS
    while time.monotonic() < deadline and any(_alive(p) for p in pids):
        time.sleep(0.2)
    return {p for p in pids if _alive(p)}


def _busy_worker(
    address: str, workers: list[subprocess.Popen[bytes]]
) -> subprocess.Popen[bytes] | None:
    """One of ``workers`` that is computing a task now (the scheduler's own account),
    or None if neither is."""
    from distributed import Client

    with Client(address, timeout=PROCESS_SECONDS) as client:
        busy = [w for w, keys in client.processing().items() if keys]
        pids = client.run(os.getpid, workers=busy) if busy else {}
    by_pid = {p.pid: p for p in workers}
    return next((by_pid[pid] for pid in pids.values() if pid in by_pid), None)


def test_an_external_cluster_with_a_worker_killed_mid_run_gives_the_same_bytes(
    quick_run, external_cluster, tmp_path
):
    """The quick validation on ``dask scheduler`` + two ``dask worker`` processes, one
    of them killed (SIGKILL) while it computes a task (the scheduler's own account),
    :data:`CLUSTER_UP_SECONDS` into the run: the run finishes on the other, its
    results.json byte-identical to the local cluster's."""
    _, _, out = quick_run
    address, workers = external_cluster
    cmd = [PSM, "validate", "--quick", "--scheduler", address, "--out", str(tmp_path / "v")]
    log = tmp_path / "psm.log"
    with log.open("w") as err:  # a file, not a pipe: nothing has to read it meanwhile
        proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err)
        time.sleep(CLUSTER_UP_SECONDS)
        victim = None
        deadline = time.monotonic() + PROCESS_SECONDS
        while victim is None and proc.poll() is None and time.monotonic() < deadline:
            victim = _busy_worker(address, workers)
            time.sleep(0.2)
        running = proc.poll() is None  # the run was not over when the worker died
        if victim is not None:
            victim.send_signal(signal.SIGKILL)
            victim.wait()
        assert proc.wait() == 0, log.read_text()[-3000:]
    assert victim is not None and running, "no worker was busy while the run went on"
    assert victim.returncode == -signal.SIGKILL
    mine = (tmp_path / "v" / "results.json").read_bytes()
    assert mine == (out / "results.json").read_bytes()


@pytest.mark.parametrize("to", ["group", "psm"])
def test_ctrl_c_stops_the_run_and_leaves_no_process(tmp_path, to):
    """Ctrl-C during a run on a local cluster: SIGINT to the terminal's process group (a
    real Ctrl-C, which the workers get too) or to psm alone (then only psm's closing of
    its cluster can stop the workers): psm says it was interrupted, exits 130, and every
    process it started is gone."""
    cmd = [PSM, "validate", "--quick", "--workers", "2", "--out", str(tmp_path)]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    assert proc.stderr is not None
    # the cluster is up when its two worker processes exist (their nannies run inside
    # psm; multiprocessing's resource tracker is a third child); the progress lines are
    # not the clock here: a client busy planning may print them in bursts
    deadline = time.monotonic() + PROCESS_SECONDS
    started: set[int] = set()
    while len(started) < 3 and time.monotonic() < deadline:
        time.sleep(0.2)
        started = _descendants(proc.pid)
    assert len(started) >= 3, started
    time.sleep(CLUSTER_UP_SECONDS)  # the workers started on their first tasks
    assert proc.poll() is None, "the run ended before the interrupt"
    if to == "group":
        os.killpg(proc.pid, signal.SIGINT)
    else:
        os.kill(proc.pid, signal.SIGINT)
    try:  # a psm that does not stop fails here, with what it printed, not a hung test
        _, err = proc.communicate(timeout=PROCESS_SECONDS)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate()
        pytest.fail(f"psm still running {PROCESS_SECONDS:.0f} s after SIGINT:\n{err[-3000:]}")
    rest = err.splitlines()
    assert proc.returncode == 130, rest[-20:]
    assert any("interrupted" in line for line in rest), rest[-20:]
    assert not _wait_gone(started), "processes left behind"
