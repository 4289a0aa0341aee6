"""Shared fixtures. Hypothesis runs derandomized: the same inputs on every run."""

from __future__ import annotations

import copy
import tomllib
from typing import Any

import pytest
from hypothesis import HealthCheck, settings

from psm.design import Design, ideal_design, reference_design, shipped_design_text
from psm.kinematics import Geometry

settings.register_profile(
    "psm",
    derandomize=True,
    deadline=None,
    max_examples=60,
    suppress_health_check=[HealthCheck.too_slow],
)
settings.load_profile("psm")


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
