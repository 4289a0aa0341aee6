"""An external Dask cluster for the tests: ``dask scheduler`` and ``dask worker``
processes started as a user starts them (the ``external_cluster`` fixture of conftest.py).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

#: How long a cluster process may take to start or to go away [s] (process start-up and
#: Dask's own close timeouts are a few seconds; this is an upper bound, not a measurement).
PROCESS_SECONDS = 60.0


@contextmanager
def external_cluster(
    folder: Path, workers: int = 2
) -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """A ``dask scheduler`` (its file in ``folder``) and ``workers`` ``dask worker``
    processes (one thread, no nanny: a killed worker stays dead): the scheduler's address
    and the worker processes; all stopped (killed and reaped) afterwards."""
    file = folder / "scheduler.json"
    dask = [sys.executable, "-m", "dask"]
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen(
        [*dask, "scheduler", "--scheduler-file", str(file), "--port", "0",
         "--dashboard-address", ":0"], **quiet,
    )  # fmt: skip
    procs = [scheduler]
    try:
        deadline = time.monotonic() + PROCESS_SECONDS
        while not file.exists() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(file.read_text())["address"]
        worker = [*dask, "worker", "--scheduler-file", str(file), "--nthreads", "1",
                  "--no-nanny", "--memory-limit", "0"]  # fmt: skip
        procs += [subprocess.Popen(worker, **quiet) for _ in range(workers)]
        from distributed import Client

        with Client(address, timeout=PROCESS_SECONDS) as client:
            client.wait_for_workers(workers, timeout=PROCESS_SECONDS)
        yield address, procs[1:]
    finally:
        for p in reversed(procs):
            p.kill()
            p.wait()
