"""``psm compare``: same verdicts, numbers within each claim's tolerance or the round-off."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest

from psm.cli import main
from psm.errors import PsmError
from psm.validation.compare import (
    Allowances,
    RoundOff,
    compare_results,
    load_allowances,
    load_results,
)

#: Allowances of these tests, not the gates file's, so that the tests do not move with it.
RTOL, ATOL = 1e-6, 1e-9
ALLOW = Allowances(RoundOff(RTOL, ATOL))


def _payload() -> dict[str, Any]:
    """Three records of the shapes results.json holds: an agreement (tolerance 1e-8 on
    its value), a paper claim with an agreement part (per-source tolerance on its
    deviation) and a finding with an extra table."""
    return {
        "design": {"name": "d", "sha256": "abc"},
        "environment": {"numpy": "2.4.6", "pin": "4.1.0"},
        "mode": "quick",
        "claims": [
            {
                "id": "x.agree", "kind": "agreement", "unit": "relative", "paper": None,
                "values": {"analytic": 7.0e-11}, "tolerance": 1e-8, "status": "pass",
                "detail": "d", "figure": None, "extra": {"worst_at": [0.1, 0.2]},
            },
            {
                "id": "x.paper", "kind": "paper", "unit": "deg", "paper": 9.6,
                "values": {"analytic": -9.33928123447, "pybullet": -9.33928123447},
                "tolerance": 0.5, "status": "reproduced", "expected": "reproduced",
                "detail": "d", "figure": "figures/w.png",
                "agreement": {"status": "pass", "tolerance": {"pybullet": 4.1e-6},
                              "deviation": {"pybullet": 1e-12}, "detail": "d"},
            },
            {
                "id": "x.finding", "kind": "finding", "unit": "s", "paper": None,
                "values": {"analytic": 0.111769970148}, "tolerance": None,
                "status": "finding", "detail": "d", "figure": None,
                "extra": {"margins": {"OSM": None, "LSM": 0.1117}, "count": 3},
            },
        ],
    }  # fmt: skip


def _moved(path: list[Any], value: Any) -> dict[str, Any]:
    b = copy.deepcopy(_payload())
    node: Any = b["claims"]
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value
    return b


def _differs(b: dict[str, Any]) -> list[str]:
    return [f"{m.claim}:{m.where}" for m in compare_results(_payload(), b, ALLOW).differs]


def test_the_same_payload_has_no_move():
    cmp = compare_results(_payload(), _payload(), ALLOW)
    assert cmp.moves == [] and cmp.claims == 3


def test_an_agreement_value_moves_within_its_tolerance_not_beyond():
    # a round-off-level error may change by anything below the gate's 1e-8
    assert _differs(_moved([0, "values", "analytic"], 3.0e-9)) == []
    assert _differs(_moved([0, "values", "analytic"], 2.0e-8)) == ["x.agree:values.analytic"]


def test_an_agreement_deviation_uses_its_sources_tolerance():
    path = [1, "agreement", "deviation", "pybullet"]
    assert _differs(_moved(path, 4.0e-6)) == []
    assert _differs(_moved(path, 4.2e-6 + 1e-12)) == ["x.paper:agreement.deviation.pybullet"]


def test_an_agreement_value_above_its_tolerance_is_held_to_the_round_off():
    """A value of an agreement record that is not the deviation its tolerance bounds (an
    engine's own number, larger than the tolerance on both sides) moves by the round-off
    only."""
    a = _moved([0, "values", "pybullet"], 0.318)
    within = copy.deepcopy(a)
    within["claims"][0]["values"]["pybullet"] = 0.318 * (1 + 0.5 * RTOL)
    beyond = copy.deepcopy(a)
    beyond["claims"][0]["values"]["pybullet"] = 0.318 * (1 + 2 * RTOL)
    assert compare_results(a, within, ALLOW).differs == []
    assert [m.where for m in compare_results(a, beyond, ALLOW).differs] == ["values.pybullet"]


def test_a_paper_value_moves_within_round_off_not_beyond():
    x = -9.33928123447
    assert _differs(_moved([1, "values", "analytic"], x * (1 + 0.5 * RTOL))) == []
    assert _differs(_moved([1, "values", "analytic"], x * (1 + 2 * RTOL))) == [
        "x.paper:values.analytic"
    ]


def test_residuals_agree_whatever_their_ratio():
    a = copy.deepcopy(_payload())
    a["claims"][2]["values"]["analytic"] = 0.9 * ATOL
    tiny = _moved([2, "values", "analytic"], 0.3 * ATOL)
    assert compare_results(a, tiny, ALLOW).differs == []
    assert compare_results(a, _moved([2, "values", "analytic"], 3 * ATOL), ALLOW).differs


def test_an_extra_number_is_listed_when_it_moves_but_never_fails():
    b = _moved([0, "extra", "worst_at"], [0.1, 0.2 * (1 + 2 * RTOL)])
    cmp = compare_results(_payload(), b, ALLOW)
    assert cmp.differs == []
    assert [(m.where, m.moved) for m in cmp.moves] == [("extra.worst_at[1]", True)]
    within = compare_results(_payload(), _moved([2, "extra", "count"], 3 + 1e-12), ALLOW)
    assert [(m.where, m.moved, m.beyond) for m in within.moves] == [("extra.count", False, False)]
    label = compare_results(_payload(), _moved([2, "extra", "margins", "OSM"], "infinite"), ALLOW)
    assert [(m.where, m.moved, m.beyond) for m in label.moves] == [
        ("extra.margins.OSM", True, False)
    ]


def test_a_claims_own_round_off_is_used():
    b = _moved([1, "values", "analytic"], -9.3393)
    assert compare_results(_payload(), b, ALLOW).differs
    own = Allowances(RoundOff(RTOL, ATOL), {"x.paper": RoundOff(0.0, 1e-3)})
    assert compare_results(_payload(), b, own).differs == []


def test_the_gates_files_compare_table_is_read_and_checked(tmp_path):
    allow = load_allowances()
    assert allow.default.rtol > 0 and "transmissibility.dc_gain_db" in allow.claims
    bad = tmp_path / "gates.toml"
    bad.write_text('[compare]\nrtol = -1.0\natol = 0.0\nwhy = "x"\n')
    with pytest.raises(PsmError, match=r"\[compare\] rtol = -1.0: must be a finite number >= 0"):
        load_allowances(bad)
    bad.write_text('[compare]\nrtol = 1e-6\nwhy = "x"\n')
    with pytest.raises(PsmError, match="has no 'atol'"):
        load_allowances(bad)
    bad.write_text("[claims]\n")
    with pytest.raises(PsmError, match=r"no \[compare\] table"):
        load_allowances(bad)
    bad.write_text('[compare]\nrtol = 1e-6\natol = 0.0\nwhy = "x"\nrtl = 1.0\n')
    with pytest.raises(PsmError, match=r"\[compare\]: unknown field\(s\) rtl"):
        load_allowances(bad)


def test_a_verdict_a_gate_or_a_claim_that_changed_differs():
    assert _differs(_moved([1, "status"], "not reproduced")) == ["x.paper:status"]
    assert _differs(_moved([1, "agreement", "status"], "fail")) == ["x.paper:agreement.status"]
    assert _differs(_moved([1, "tolerance"], 0.6)) == ["x.paper:tolerance"]
    b = _payload()
    del b["claims"][2]
    assert _differs(b) == ["x.finding:claim"]
    b = _payload()
    b["design"]["sha256"] = "def"
    assert _differs(b) == ["(run):design.sha256"]


def test_the_command_prints_versions_and_what_moved(tmp_path, capsys):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps(_payload()))
    moved = _moved([1, "values", "analytic"], -9.3)
    moved["environment"]["numpy"] = "2.3.5"
    b.write_text(json.dumps(moved))
    assert main(["compare", str(a), str(a)]) == 0
    assert main(["compare", str(a), str(b)]) == 1
    out = capsys.readouterr().out
    assert "numpy: 2.4.6 (A) vs 2.3.5 (B)" in out
    assert "x.paper" in out and "values.analytic" in out and "DIFFERS" in out


def test_a_file_that_is_no_results_is_refused(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text('{"claims": 3}')
    with pytest.raises(PsmError, match="no 'claims' list"):
        load_results(bad)
    assert main(["compare", str(bad), str(bad)]) == 2


EXPECTED = Path(__file__).resolve().parents[1] / "validation" / "expected" / "results-quick.json"


def test_the_expected_file_is_the_reference_designs_and_its_gates_can_fail():
    """The committed quick run is of today's reference design (else every machine's
    comparison fails), and comparing a run with it fails when an agreement deviation
    leaves its gate or a paper value moves beyond the round-off."""
    from psm.design import reference_design

    expected = load_results(EXPECTED)
    assert expected["design"]["sha256"] == reference_design().digest
    allow = load_allowances()
    assert compare_results(expected, expected, allow).moves == []
    moved = copy.deepcopy(expected)
    record = next(c for c in moved["claims"] if c.get("agreement") and c["kind"] == "paper")
    source, tol = next(iter(record["agreement"]["tolerance"].items()))
    record["agreement"]["deviation"][source] = 2.0 * tol
    paper = next(
        c for c in moved["claims"]
        if c["kind"] == "paper" and isinstance(c["values"].get("analytic"), float)
        and c["id"] not in allow.claims
    )  # fmt: skip
    paper["values"]["analytic"] *= 1.0 + 2.0 * allow.default.rtol
    where = {(m.claim, m.where) for m in compare_results(expected, moved, allow).differs}
    assert (record["id"], f"agreement.deviation.{source}") in where
    assert (paper["id"], "values.analytic") in where
