"""The quick validation on generated designs (psm.design.generate, seeds fixed): the
agreement gates check our code, so every one of them holds on any valid design, not only
on the shipped ones; paper gates may have any outcome there (issue 13, section 5). One
run per design serves every assertion."""

from __future__ import annotations

from typing import Any

import pytest

from psm.design.generate import generate
from psm.validation.gates import load_gates
from psm.validation.runner import CLAIMS, run

#: Seeds of the designs validated here.
SEEDS = (0, 2)


@pytest.fixture(scope="module", params=SEEDS)
def generated_run(request, tmp_path_factory) -> tuple[Any, Any]:
    g = generate(request.param)
    out = tmp_path_factory.mktemp(f"generated_{request.param}")
    return g, run(g.design, out, quick=True, verbose=False)


def test_every_claim_is_computed(generated_run):
    _, result = generated_run
    produced = {r.id for r in result.records}
    assert produced == {i for c in CLAIMS for i in c.ids}
    raised = {r.id: r.detail for r in result.records if r.detail.startswith("not computed")}
    assert not raised, raised


def test_every_agreement_gate_holds(generated_run):
    """Every agreement record passes, and every agreement part of a paper claim or a
    finding; judged, not merely not failed ("not judged" counts against it here, and a
    part left out of the deviations would too: every part of the gate is there). Every
    gate with an agreement (kind ``*agreement``) has its record or part, and the delay
    margin's Nyquist check had a margin to check across."""
    g, result = generated_run
    gates = load_gates()
    bad = {}
    for r in result.records:
        gate = gates[r.id]
        if gate.kind.endswith("agreement") and not (r.kind == "agreement" or r.agreement):
            bad[r.id] = f"no agreement part ({gate.kind}): {r.detail[:300]}"
        if r.kind == "agreement" and r.status != "pass":
            bad[r.id] = f"{r.status}: {r.detail[:300]}"
        if r.agreement is not None:
            if r.agreement.get("status") != "pass":
                bad[r.id] = f"agreement {r.agreement.get('status')}: {r.agreement.get('detail')}"
            if set(r.agreement["deviation"]) != set(gate.agreement_tolerance):
                parts = sorted(r.agreement["deviation"])
                bad[r.id] = f"parts {parts}, gate {gate.agreement_tolerance}"
    assert not bad, (g.seed, bad)
    margin = next(r for r in result.records if r.id == "stability.delay_margin")
    assert margin.extra["nyquist_check"], (g.seed, margin.detail)
