"""The layering of the project: the analytic core never imports an engine; each engine
adapter imports only its own engine and the core; only the validation layer puts the
sources side by side."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[1] / "src" / "psm"
ENGINES = {"pinocchio", "pybullet", "pybullet_data", "mujoco"}
#: The folders that are not the analytic core: the engines, the validation, data.
NOT_CORE = {"engines", "validation", "designs", "_data", "__pycache__"}
#: The folders of the analytic core (with the top-level modules): no engine, no validation
#: (every folder of src/psm but those; the layers this test expects are among them).
CORE = tuple(sorted(p.name for p in SRC.iterdir() if p.is_dir() and p.name not in NOT_CORE))


def _core_modules() -> list[Path]:
    found = [p for p in SRC.glob("*.py") if p.name != "cli.py"]
    for folder in CORE:
        found += sorted((SRC / folder).glob("*.py"))
    return found


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            names.add(node.module)
    return names


def test_core_modules_import_no_engine():
    assert {"design", "model", "control", "signals"} <= set(CORE), CORE
    modules = _core_modules()
    # every layer folder is read (a folder renamed away would leave nothing to check)
    assert {p.parent.name for p in modules} >= set(CORE), sorted({p.parent.name for p in modules})
    for path in modules:
        found = {n.split(".")[0] for n in _imports(path)} & ENGINES
        assert not found, f"{path} imports {found}"
        assert not any(n.startswith(("psm.engines", "psm.validation")) for n in _imports(path)), (
            path
        )


def test_each_adapter_imports_only_its_engine():
    for path in (SRC / "engines").glob("*.py"):
        if path.name == "__init__.py":
            continue
        own = next(e for e in ("pinocchio", "pybullet", "mujoco") if path.name.startswith(e))
        imports = _imports(path)
        others = {n.split(".")[0] for n in imports} & (ENGINES - {own, "pybullet_data"})
        assert not others, f"{path.name} imports {others}"
        assert not any(n.startswith("psm.validation") for n in imports), path.name
        assert not any(n.startswith("psm.engines.") and own not in n for n in imports), path.name


def test_importing_the_package_loads_no_engine():
    code = (
        "import sys, psm, psm.model.dynamics, psm.model.transmissibility, psm.model.calibration; "
        "print(sorted(m for m in ('pinocchio', 'pybullet', 'mujoco') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def _validation_imports(path: Path) -> set[str]:
    """The psm.validation modules ``path`` imports, at the top or inside a function (a
    lazy import is still a dependency), but not under ``if TYPE_CHECKING:`` (names for
    the type checker only, never imported at run time)."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    skipped: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            skipped.update(id(n) for stmt in node.body for n in ast.walk(stmt))
    found = set()
    for node in ast.walk(tree):
        if id(node) in skipped:
            continue
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            if node.module == "psm.validation":  # from psm.validation import runs
                found.update(f"psm.validation.{a.name}" for a in node.names)
            else:
                found.add(node.module)
    own = path.stem
    return {
        n.split(".")[2] for n in found if n.startswith("psm.validation.") and n.split(".")[2] != own
    }


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One import cycle of ``graph`` (module -> modules it imports) as a path that ends
    where it starts, or None (depth-first search, three colours)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(m: str) -> list[str] | None:
        state[m] = 1
        stack.append(m)
        for n in sorted(graph.get(m, ())):
            if state.get(n) == 1:
                return [*stack[stack.index(n) :], n]
            if n not in state and (found := visit(n)):
                return found
        stack.pop()
        state[m] = 2
        return None

    for m in sorted(graph):
        if m not in state and (found := visit(m)):
            return found
    return None


def test_the_cycle_search_finds_a_cycle():
    """The search below can fail: a three-module cycle beside an acyclic branch."""
    graph = {"a": {"b"}, "b": {"c", "d"}, "c": {"a"}, "d": set()}
    assert _cycle(graph) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_no_import_cycle_inside_psm_validation():
    """psm.validation's modules form a layered graph: no module imports (even lazily,
    inside a function) one that imports it back, directly or through others."""
    graph = {p.stem: _validation_imports(p) for p in (SRC / "validation").glob("*.py")}
    assert graph["runner"], "the import graph was not read"  # the runner imports claims
    assert "gates" in graph["compare"]  # a lazy import (inside a function) is read
    assert "context" not in graph["work"]  # a TYPE_CHECKING import is not
    assert _cycle(graph) is None, " -> ".join(_cycle(graph) or [])
