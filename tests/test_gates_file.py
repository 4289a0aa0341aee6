"""The gates file is checked as it is read: every refusal of :func:`load_gates` names the
claim and the field; no ``assert`` (which ``python -O`` removes) checks anything in psm."""

from __future__ import annotations

import ast
import copy
import json
import math
import tomllib
from pathlib import Path
from typing import Any

import pytest

import psm
from psm.errors import PsmError
from psm.validation.gates import PARAMETERS, REQUIRED_FIELDS, gates_path, load_gates


def _value(x: Any) -> str:
    if isinstance(x, bool):
        return "true" if x else "false"
    if isinstance(x, str):
        return json.dumps(x)  # a TOML basic string
    if isinstance(x, int):
        return str(x)
    if isinstance(x, float):
        return "nan" if math.isnan(x) else ("inf" if x == math.inf else repr(x))
    if isinstance(x, dict):
        return "{ " + ", ".join(f"{json.dumps(k)} = {_value(v)}" for k, v in x.items()) + " }"
    raise TypeError(x)


def _write(data: dict[str, Any], path: Path) -> Path:
    """A minimal TOML writer for the gates file's shape (tables of scalars and inline
    tables)."""
    lines = [f"{k} = {_value(v)}" for k, v in data.items() if k != "claims"]
    claims = data.get("claims", {})
    lines.append("[claims]")
    lines += [f'"{cid}" = {_value(g)}' for cid, g in claims.items() if not isinstance(g, dict)]
    for cid, g in claims.items():
        if isinstance(g, dict):
            lines.append(f'[claims."{cid}"]')
            lines += [f"{k} = {_value(v)}" for k, v in g.items()]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def data() -> dict[str, Any]:
    return copy.deepcopy(tomllib.loads(gates_path().read_text(encoding="utf-8")))


def test_the_shipped_file_loads_and_the_writer_round_trips(data, tmp_path):
    shipped = load_gates()
    again = load_gates(_write(data, tmp_path / "g.toml"))
    assert again == shipped
    for cid, names in PARAMETERS.items():
        assert set(shipped[cid].parameters) == set(names), cid
    for cid, names in REQUIRED_FIELDS.items():
        assert all(getattr(shipped[cid], n) is not None for n in names), cid


def _set(path: str, value: Any):
    def edit(d: dict[str, Any]) -> None:
        *keys, last = path.split("|")
        for k in keys:
            d = d.setdefault(k, {})
        d[last] = value

    return edit


def _drop(path: str):
    def edit(d: dict[str, Any]) -> None:
        *keys, last = path.split("|")
        for k in keys:
            d = d[k]
        del d[last]

    return edit


C = "claims|"
REFUSALS = [
    # (edit, claim named, what the message says)
    (_set(C + "kinematics.jacobian_fd|kind", "agreemnt"), "kinematics.jacobian_fd", "kind"),
    (_set(C + "kinematics.jacobian_fd|tolerence", 1e-8), "kinematics.jacobian_fd", "tolerence"),
    (_set(C + "kinematics.jacobian_fd|why", "  "), "kinematics.jacobian_fd", "why"),
    (_drop(C + "kinematics.jacobian_fd|why"), "kinematics.jacobian_fd", "why"),
    (_drop(C + "kinematics.jacobian_fd|tolerance"), "kinematics.jacobian_fd", "tolerance"),
    (_set(C + "kinematics.jacobian_fd|tolerance", -1e-8), "kinematics.jacobian_fd", "negative"),
    (_set(C + "kinematics.jacobian_fd|tolerance", math.nan), "kinematics.jacobian_fd", "finite"),
    (_set(C + "kinematics.jacobian_fd|tolerance", math.inf), "kinematics.jacobian_fd", "finite"),
    (_set(C + "kinematics.jacobian_fd|tolerance", "1e-8"), "kinematics.jacobian_fd", "number"),
    (_set(C + "kinematics.jacobian_fd|tolerance", True), "kinematics.jacobian_fd", "number"),
    (
        _set(C + "kinematics.jacobian_fd|agreement_tolerance", {"a": 1.0}),
        "kinematics.jacobian_fd",
        "exactly one",
    ),
    (
        _set(C + "workspace.roll_min_deg|agreement_tolerance|pybullet", -4e-6),
        "workspace.roll_min_deg",
        "agreement_tolerance.pybullet",
    ),
    (
        _set(C + "workspace.roll_min_deg|agreement_tolerance", {}),
        "workspace.roll_min_deg",
        "agreement_tolerance",
    ),
    (
        _set(C + "kinematics.jacobian_fd|expected", "reproduced"),
        "kinematics.jacobian_fd",
        "expected",
    ),
    (_drop(C + "kinematics.conditioning|expected"), "kinematics.conditioning", "expected"),
    (_set(C + "kinematics.conditioning|expected", "maybe"), "kinematics.conditioning", "expected"),
    (_set(C + "kinematics.conditioning|tolerance", 1.0), "kinematics.conditioning", "tolerance"),
    (_set(C + "kinematics.conditioning|kind", "finding"), "kinematics.conditioning", "expected"),
    (
        _set(C + "kinematics.conditioning|calibration_target", "yes"),
        "kinematics.conditioning",
        "calibration_target",
    ),
    (
        _set(C + "kinematics.jacobian_fd|paper_tolerance", 0.1),
        "kinematics.jacobian_fd",
        "paper_tolerance",
    ),
    (
        _drop(C + "transmissibility.dc_gain_db|paper_tolerance"),
        "transmissibility.dc_gain_db",
        "paper_tolerance",
    ),
    (
        _set(C + "transmissibility.dc_gain_db|paper_tolerance", -0.01),
        "transmissibility.dc_gain_db",
        "paper_tolerance",
    ),
    (
        _drop(C + "transmissibility.engines_db|parameters|coherence"),
        "transmissibility.engines_db",
        "parameters.coherence",
    ),
    (
        _set(C + "transmissibility.engines_db|parameters|coherance", 0.99),
        "transmissibility.engines_db",
        "parameters.coherance",
    ),
    (
        _set(C + "transmissibility.engines_db|parameters|coherence", 1.5),
        "transmissibility.engines_db",
        "parameters.coherence",
    ),
    (
        _set(C + "transmissibility.engines_db|parameters|coherence", math.nan),
        "transmissibility.engines_db",
        "parameters.coherence",
    ),
    (
        _drop(C + "feedforward.rms_rejection_pct|parameters|settle_fraction"),
        "feedforward.rms_rejection_pct",
        "parameters.settle_fraction",
    ),
    (
        _set(C + "feedforward.rms_rejection_pct|parameters|settle_fraction", 1.0),
        "feedforward.rms_rejection_pct",
        "parameters.settle_fraction",
    ),
    (
        _set(C + "feedforward.rms_rejection_pct|parameters|closure_margin", 0.5),
        "feedforward.rms_rejection_pct",
        "parameters.closure_margin",
    ),
    (
        _set(C + "dynamics.time_response_engines|parameters|small_amplitude", 0.0),
        "dynamics.time_response_engines",
        "parameters.small_amplitude",
    ),
    (
        _set(C + "dynamics.exact_kinetic_energy|parameters|samples", 2.5),
        "dynamics.exact_kinetic_energy",
        "parameters.samples",
    ),
    (
        _set(C + "kinematics.jacobian_fd|parameters", 3.0),
        "kinematics.jacobian_fd",
        "parameters",
    ),
    (_drop(C + "dynamics.time_response_engines"), "dynamics.time_response_engines", "missing"),
    (_set(C + "x.y", 1.0), "x.y", "not a table"),
    (_set("thresholds", {"a": 1.0}), "thresholds", "unknown table"),
]


@pytest.mark.parametrize(("edit", "claim", "says"), REFUSALS)
def test_a_bad_gates_file_is_refused_naming_claim_and_field(data, tmp_path, edit, claim, says):
    edit(data)
    with pytest.raises(PsmError) as info:
        load_gates(_write(data, tmp_path / "g.toml"))
    message = str(info.value)
    assert claim in message and says in message, message


def test_psm_gates_points_at_another_file(data, tmp_path, monkeypatch):
    data["claims"]["transmissibility.engines_db"]["parameters"]["coherence"] = 0.9
    monkeypatch.setenv("PSM_GATES", str(_write(data, tmp_path / "g.toml")))
    assert load_gates()["transmissibility.engines_db"].param("coherence") == 0.9


#: The one assert left in src/psm: an invariant of the winding count in the stability
#: module (not a check of input), in the stability change's file.
ALLOWED_ASSERTS = {("stability.py", "count is not None")}


def test_no_assert_checks_anything_in_psm():
    """``python -O`` strips asserts: a check of input must raise."""
    root = Path(psm.__file__).parent
    found = set()
    for path in sorted(root.rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Assert):
                found.add((path.name, ast.unparse(node.test)))
    assert found <= ALLOWED_ASSERTS, sorted(found - ALLOWED_ASSERTS)
