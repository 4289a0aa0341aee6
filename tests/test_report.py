"""The validation report leaves no claim out, whatever its prefix."""

from __future__ import annotations

from psm.validation import report
from psm.validation.gates import Record

ENV = {"numpy": "x"}


def _claim(cid: str) -> dict:
    rec = Record(
        id=cid,
        kind="agreement",
        unit="-",
        paper=None,
        values={"analytic": 1.0, "pinocchio": 1.0},
        tolerance=1e-9,
        status="pass",
        detail=f"detail of {cid}",
    )
    return rec.to_json()


def _payload(ids: list[str]) -> dict:
    return {
        "design": {"name": "d", "source": "d.toml", "sha256": "0" * 64},
        "mode": "quick",
        "environment": ENV,
        "expected_outcomes": "none",
        "claims": [_claim(i) for i in ids],
    }


def test_every_claim_has_a_section_in_both_reports():
    # one claim of a known section, one of a section the report has never heard of
    payload = _payload(["kinematics.a", "brandnew.b"])
    md = report.markdown(payload, {})
    html = report.html_report(payload, {})
    for cid in ("kinematics.a", "brandnew.b"):
        assert f"### `{cid}`" in md, cid
        assert f"<code>{cid}</code>" in html, cid
    assert "## Other claims" in md
    # a known prefix is not put among the others
    assert md.index("### `kinematics.a`") < md.index("## Other claims") < md.index("brandnew.b`")


def test_no_shipped_claim_falls_to_other():
    """Every prefix of the runner's claims has its own titled section."""
    from psm.validation.runner import CLAIMS

    prefixes = {cid.split(".")[0] for c in CLAIMS for cid in c.ids}
    assert prefixes <= {p for p, _ in report.SECTIONS}, prefixes - {p for p, _ in report.SECTIONS}
