"""Shared fixtures. Hypothesis runs derandomized: the same inputs on every run.

With ``PSM_REQUIRE_OPTIONAL=1`` (set by .ci/run) the session refuses to start unless the
optional packages the tests import with ``pytest.importorskip`` (:data:`OPTIONAL`) import:
CI installs them (``.[dev]``), so there a skip of their tests would hide a breakage."""

from __future__ import annotations

import copy
import importlib
import json
import os
import subprocess
import tomllib
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import pytest
from hypothesis import HealthCheck, settings

import cluster
from psm.design import Design, ideal_design, reference_design, shipped_design_text
from psm.model.kinematics import Geometry

settings.register_profile(
    "psm",
    derandomize=True,
    deadline=None,
    max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("psm")

#: What tests skip without (``pytest.importorskip``): tests/test_mujoco.py,
#: tests/test_gates_mujoco.py (mujoco) and tests/test_export.py (control, python-control).
OPTIONAL = ("mujoco", "control")
REQUIRE_OPTIONAL = "PSM_REQUIRE_OPTIONAL"


def missing_optional(names: Sequence[str], environ: Mapping[str, str]) -> str | None:
    """Why the session must not start: with ``environ[REQUIRE_OPTIONAL] == "1"``, each of
    ``names`` that does not import, with its error; None when all import or the variable
    is not set."""
    if environ.get(REQUIRE_OPTIONAL) != "1":
        return None
    errors = []
    for name in names:
        # importorskip skips on ModuleNotFoundError (pytest 9): any ImportError counts here
        try:
            importlib.import_module(name)
        except ImportError as exc:
            errors.append(f"{name}: {type(exc).__name__}: {exc}")
    if not errors:
        return None
    return (
        f"{REQUIRE_OPTIONAL}=1 but optional packages do not import, their tests would be "
        "skipped: " + "; ".join(errors)
    )


def pytest_sessionstart(session: pytest.Session) -> None:
    why = missing_optional(OPTIONAL, os.environ)
    if why is not None:
        raise pytest.UsageError(why)


@pytest.fixture(scope="session")
def reference() -> Design:
    return reference_design()


@pytest.fixture(scope="session")
def ideal() -> Design:
    return ideal_design()


@pytest.fixture(scope="session")
def geometry(reference: Design) -> Geometry:
    return Geometry.from_design(reference)


@pytest.fixture
def reference_tables() -> dict[str, Any]:
    """The parsed reference TOML, a fresh copy per test to mutate."""
    return copy.deepcopy(tomllib.loads(shipped_design_text("reference")))


#: psm.design.generate.generate(0)'s text, committed: a generated design whose numbers
#: are the same on every CPU (tests/data/generated_0.toml says why).
GENERATED_0 = Path(__file__).parent / "data" / "generated_0.toml"


@pytest.fixture
def external_cluster(tmp_path) -> Iterator[tuple[str, list[subprocess.Popen[bytes]]]]:
    """A ``dask scheduler`` and two ``dask worker`` processes (tests/cluster.py), as a
    user starts them; all stopped afterwards."""
    with cluster.external_cluster(tmp_path) as found:
        yield found


@pytest.fixture(scope="session")
def generated_0_text() -> str:
    return GENERATED_0.read_text(encoding="utf-8")


#: Worker processes of the quick validation's local cluster (CI's machine has 2 cores).
QUICK_RUN_WORKERS = 2


@pytest.fixture(scope="session")
def quick_run(tmp_path_factory) -> tuple[Any, dict[str, Any], Path]:
    """The quick validation of the reference design on a real local Dask cluster of
    :data:`QUICK_RUN_WORKERS` processes (the default mode of psm validate): its result,
    its results.json and its folder, shared by the tests that read it."""
    from psm.validation.runner import run

    out = tmp_path_factory.mktemp("validate")
    result = run(reference_design(), out, quick=True, verbose=False, workers=QUICK_RUN_WORKERS)
    payload = json.loads((out / "results.json").read_text(encoding="utf-8"))
    return result, payload, out
