"""tests/conftest.py's PSM_REQUIRE_OPTIONAL check: with the variable set, an optional
package that does not import stops the session instead of skipping its tests."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from conftest import OPTIONAL, REQUIRE_OPTIONAL, missing_optional

ROOT = Path(__file__).resolve().parents[1]


def test_missing_optional_names_what_does_not_import(monkeypatch):
    monkeypatch.setitem(sys.modules, "psm_no_such_package", None)  # import raises
    names = ("json", "psm_no_such_package")
    assert missing_optional(names, {}) is None  # not asked: importorskip may skip
    assert missing_optional(names, {REQUIRE_OPTIONAL: "0"}) is None
    why = missing_optional(names, {REQUIRE_OPTIONAL: "1"})
    assert why is not None and "psm_no_such_package" in why and "json" not in why
    assert missing_optional(("json",), {REQUIRE_OPTIONAL: "1"}) is None


def test_the_session_refuses_to_start_with_a_broken_optional_package(tmp_path):
    """A pytest run with each optional package replaced, ahead of the real one on the
    path, by one that raises ModuleNotFoundError as a missing package does (what
    ``importorskip`` skips on; it also spares the run their imports): a usage error (exit
    code 4) naming each, before anything is collected."""
    for name in OPTIONAL:
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(
            f'raise ModuleNotFoundError("broken {name}", name="{name}")\n'
        )
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(tmp_path), env.get("PYTHONPATH")) if p)
    env[REQUIRE_OPTIONAL] = "1"
    done = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--collect-only",
         "tests/test_require_optional.py"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip
    assert done.returncode == pytest.ExitCode.USAGE_ERROR, done.stdout + done.stderr
    assert REQUIRE_OPTIONAL in done.stderr
    for name in OPTIONAL:
        assert f"broken {name}" in done.stderr, done.stderr
