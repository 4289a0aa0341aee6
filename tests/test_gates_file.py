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
JFD, COND, ENG = "kinematics.jacobian_fd", "kinematics.conditioning", "transmissibility.engines_db"
RMS, TIME = "feedforward.rms_rejection_pct", "dynamics.time_response_engines"
KNOWN = (
    "['agreement_tolerance', 'calibration_target', 'expected', 'kind', 'paper_tolerance', "
    "'parameters', 'tolerance', 'unit', 'why']"
)
READ = "(the claim's method reads it)"
PAPER_OUTCOMES = "('reproduced', 'not reproduced')"
#: (edit, claim named, what the message says after ``claim '<claim>': ``: the field, the
#: value found and the rule or limit it breaks; claim None: the whole message after the
#: file's name)
REFUSALS = [
    (
        _set(C + JFD + "|kind", "agreemnt"),
        JFD,
        "kind = 'agreemnt', expected one of "
        "('agreement', 'paper', 'paper+agreement', 'finding', 'finding+agreement')",
    ),
    (
        _set(C + JFD + "|tolerence", 1e-8),
        JFD,
        f"unknown field(s) tolerence (known: {KNOWN})",
    ),
    (_set(C + JFD + "|why", "  "), JFD, "why is missing or empty (every gate states its reason)"),
    (_drop(C + JFD + "|why"), JFD, "why is missing or empty (every gate states its reason)"),
    (
        _drop(C + JFD + "|tolerance"),
        JFD,
        "an agreement gate needs exactly one of tolerance (scalar) or agreement_tolerance "
        "(per source), has neither",
    ),
    (
        _set(C + JFD + "|tolerance", -1e-8),
        JFD,
        "tolerance = -1e-08 is a bound and must not be negative",
    ),
    (_set(C + JFD + "|tolerance", math.nan), JFD, "tolerance = nan is not finite"),
    (_set(C + JFD + "|tolerance", math.inf), JFD, "tolerance = inf is not finite"),
    (_set(C + JFD + "|tolerance", "1e-8"), JFD, "tolerance = '1e-8' is not a number"),
    (_set(C + JFD + "|tolerance", True), JFD, "tolerance = True is not a number"),
    (
        _set(C + JFD + "|agreement_tolerance", {"a": 1.0}),
        JFD,
        "an agreement gate needs exactly one of tolerance (scalar) or agreement_tolerance "
        "(per source), has ['agreement_tolerance', 'tolerance']",
    ),
    (
        _set(C + "workspace.roll_min_deg|agreement_tolerance|pybullet", -4e-6),
        "workspace.roll_min_deg",
        "agreement_tolerance.pybullet = -4e-06 is a bound and must not be negative",
    ),
    (
        _set(C + "workspace.roll_min_deg|agreement_tolerance", {}),
        "workspace.roll_min_deg",
        "agreement_tolerance = {} is not a table of sources",
    ),
    (
        _set(C + JFD + "|expected", "reproduced"),
        JFD,
        "an agreement gate has no expected outcome (expected = 'reproduced')",
    ),
    (
        _drop(C + COND + "|expected"),
        COND,
        f"expected = None, a paper gate needs one of {PAPER_OUTCOMES}",
    ),
    (
        _set(C + COND + "|expected", "maybe"),
        COND,
        f"expected = 'maybe', a paper gate needs one of {PAPER_OUTCOMES}",
    ),
    (
        _set(C + COND + "|tolerance", 1.0),
        COND,
        "tolerance on a paper gate, which has no agreement part",
    ),
    (
        _set(C + COND + "|kind", "finding"),
        COND,
        "a finding gate has no expected outcome (expected = 'reproduced')",
    ),
    (
        _set(C + COND + "|calibration_target", "yes"),
        COND,
        "calibration_target = 'yes', not true/false",
    ),
    (
        _set(C + JFD + "|paper_tolerance", 0.1),
        JFD,
        "paper_tolerance on an agreement gate, which judges no paper value",
    ),
    (
        _drop(C + "transmissibility.dc_gain_db|paper_tolerance"),
        "transmissibility.dc_gain_db",
        f"paper_tolerance is missing {READ}",
    ),
    (
        _set(C + "transmissibility.dc_gain_db|paper_tolerance", -0.01),
        "transmissibility.dc_gain_db",
        "paper_tolerance = -0.01 is a bound and must not be negative",
    ),
    (_drop(C + ENG + "|parameters|coherence"), ENG, f"parameters.coherence is missing {READ}"),
    (
        _set(C + ENG + "|parameters|coherance", 0.99),
        ENG,
        "parameters.coherance read by no method "
        "(this claim reads ['bound_ratio', 'coherence', 'family_alpha', 'quick_dof'])",
    ),
    (
        _set(C + ENG + "|parameters|coherence", 1.5),
        ENG,
        "parameters.coherence = 1.5 must be a probability in (0, 1)",
    ),
    (
        _set(C + ENG + "|parameters|coherence", math.nan),
        ENG,
        "parameters.coherence = nan is not finite",
    ),
    (
        _drop(C + RMS + "|parameters|settle_fraction"),
        RMS,
        f"parameters.settle_fraction is missing {READ}",
    ),
    (
        _set(C + RMS + "|parameters|settle_fraction", 1.0),
        RMS,
        "parameters.settle_fraction = 1.0 must be a fraction in [0, 1)",
    ),
    (
        _set(C + RMS + "|parameters|closure_margin", 0.5),
        RMS,
        "parameters.closure_margin = 0.5 must be a number of at least 1",
    ),
    (
        _set(C + TIME + "|parameters|small_amplitude", 0.0),
        TIME,
        "parameters.small_amplitude = 0.0 must be an amplitude fraction in (0, 1) of the full one",
    ),
    (
        _set(C + TIME + "|parameters|small_amplitude", 1.0),
        TIME,
        "parameters.small_amplitude = 1.0 must be an amplitude fraction in (0, 1) of the full one",
    ),
    (
        _set(C + "dynamics.exact_kinetic_energy|parameters|samples", 2.5),
        "dynamics.exact_kinetic_energy",
        "parameters.samples = 2.5 must be a whole number >= 0",
    ),
    (_set(C + JFD + "|parameters", 3.0), JFD, "parameters = 3.0 is not a table"),
    (
        _drop(C + TIME),
        None,
        f"claim '{TIME}' is missing (its method reads it)",
    ),
    (_set(C + "x.y", 1.0), "x.y", "claims.'x.y' is not a table"),
    (
        _set("thresholds", {"a": 1.0}),
        None,
        "unknown table(s) thresholds (only [claims], [compare])",
    ),
]


@pytest.mark.parametrize(("edit", "claim", "says"), REFUSALS)
def test_a_bad_gates_file_is_refused_naming_claim_and_field(data, tmp_path, edit, claim, says):
    """Each refusal names the file, the claim, the field, the value found and the rule."""
    edit(data)
    path = _write(data, tmp_path / "g.toml")
    with pytest.raises(PsmError) as info:
        load_gates(path)
    message = str(info.value)
    where = f"gates file {path}: " + ("" if claim is None else f"claim {claim!r}: ")
    assert message == where + says, message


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
