"""The validation report, in Markdown and in HTML, from the ``results.json`` payload."""

from __future__ import annotations

import html
from pathlib import Path
from typing import Any

from psm.validation import report_controllers
from psm.validation.gates import Gate, Record

SOURCES = ("analytic", "pinocchio", "pybullet", "mujoco")
SECTIONS = (
    ("kinematics", "Kinematics (paper Sec. 2.2, Eq. 1-13)"),
    ("workspace", "Workspace (paper Sec. 4.1, Table 1, Fig. 6)"),
    ("adjustment", "Large-scale adjustment (paper Sec. 2.3 and 4.1, Fig. 7)"),
    ("harness", "Engine harness"),
    (
        "dynamics",
        "Dynamics: Appendix A, the effective masses and the time response (paper Sec. 3.1, App. A)",
    ),
    ("transmissibility", "Disturbance transmissibility (paper Eq. 29-46, Fig. 8, 11)"),
    ("feedforward", "Feedforward isolation (paper Eq. 47-55, Sec. 4.2, Fig. 8, 9, Table 2)"),
    ("stability", "Stability of the internal loop (paper Eq. 56-64, Sec. 4.2, Fig. 10, 11)"),
    (
        "controllers",
        "Controllers side by side: feedforward, IFF, DVF, feedforward + IFF, "
        "feedforward (damped) + IFF (docs/controllers.md)",
    ),
    ("sweep", "Manufacturing tolerances: a quick Monte Carlo sweep (docs/tolerances.md)"),
)
CALIBRATION_NOTE = (
    "The six workspace limits are a calibration target: the reference geometry and coarse "
    "stroke were fitted so that the 2 mm traversal lands on Table 1 (psm.model.calibration). "
    "Their agreement with the paper is therefore not an independent reproduction; what "
    "they check independently is that Pinocchio and PyBullet reach the same limits as the "
    "analytic model on the same design."
)


def _sections(claims: list[dict[str, Any]]) -> list[tuple[str, str, list[dict[str, Any]]]]:
    """The report's sections in order, each with its claims; a claim whose prefix has no
    section of its own goes to a last "Other claims" section, so none is left out."""
    out = []
    for prefix, title in SECTIONS:
        mine = [c for c in claims if c["id"].startswith(prefix + ".")]
        if mine:
            out.append((prefix, title, mine))
    known = tuple(prefix + "." for prefix, _ in SECTIONS)
    rest = [c for c in claims if not c["id"].startswith(known)]
    if rest:
        out.append(("other", "Other claims", rest))
    return out


def _fmt(x: Any) -> str:
    if x is None:
        return ""
    if isinstance(x, float):
        return f"{x:.4g}"
    if isinstance(x, dict):
        return ", ".join(f"{k} {_fmt(v)}" for k, v in x.items())
    return str(x)


def _gate_cell(claim: dict[str, Any]) -> str:
    status = claim["status"]
    agreement = claim.get("agreement")
    if agreement is not None:
        status += f"; agreement {agreement['status']}"
    return ("FAIL: " if Record.from_json(claim).gate_failed() else "") + status


def _rows(claims: list[dict[str, Any]]) -> list[list[str]]:
    rows = []
    for c in claims:
        rows.append(
            [
                c["id"],
                c["kind"],
                _gate_cell(c),
                _fmt(c.get("paper")),
                *(
                    "reference" if c.get("reference") == s else _fmt(c["values"].get(s))
                    for s in SOURCES
                ),
                c["unit"],
                _fmt(c.get("tolerance")),
            ]
        )
    return rows


HEADER = [
    "claim",
    "kind",
    "status",
    "paper",
    "analytic",
    "Pinocchio",
    "PyBullet",
    "MuJoCo",
    "unit",
    "tolerance",
]


def markdown(payload: dict[str, Any], gates: dict[str, Gate]) -> str:
    d = payload["design"]
    out = [f"# psm validation report: design '{d['name']}' ({payload['mode']} run)", ""]
    out.append(
        f"Design file: `{d['source']}` (sha256 `{(d['sha256'] or '')[:16]}`). "
        "Environment: " + ", ".join(f"{k} {v}" for k, v in payload["environment"].items()) + "."
    )
    out.append(f"Expected outcomes: {payload.get('expected_outcomes', '')}.")
    out += ["", "## Summary", "", "| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    out += ["| " + " | ".join(r) + " |" for r in _rows(payload["claims"])]
    for prefix, title, claims in _sections(payload["claims"]):
        out += ["", f"## {title}", ""]
        if prefix == "workspace":
            out += [f"> {CALIBRATION_NOTE}", ""]
        if prefix == "controllers":
            out += report_controllers.markdown(claims)
        shown: set[str] = set()
        for c in claims:
            out += [f"### `{c['id']}`: {_gate_cell(c)}", "", c["detail"], ""]
            if c.get("agreement"):
                out += [
                    f"Agreement: {c['agreement']['detail']} (tolerance "
                    f"{_fmt(c['agreement']['tolerance'])}).",
                    "",
                ]
            gate = gates.get(c["id"])
            if gate is not None:
                out += [f"*Gate:* {gate.why}", ""]
            if c.get("figure") and c["figure"] not in shown:
                shown.add(c["figure"])
                out += [f"![{c['id']}]({c['figure']})", ""]
    return "\n".join(out) + "\n"


def html_report(payload: dict[str, Any], gates: dict[str, Gate]) -> str:
    d = payload["design"]
    e = html.escape
    parts = [
        "<!DOCTYPE html><html><head><meta charset='utf-8'>",
        f"<title>psm validation: {e(d['name'])}</title>",
        "<style>body{font-family:sans-serif;max-width:1200px;margin:auto;padding:1em}"
        "table{border-collapse:collapse;font-size:0.85em}td,th{border:1px solid #ccc;"
        "padding:3px 6px}th{background:#eee}.fail{background:#fdd}.ok{background:#efe}"
        ".note{background:#ffd;padding:0.5em;border-left:4px solid #cc0}"
        "img{max-width:100%}code{background:#f4f4f4}</style></head><body>",
        f"<h1>psm validation report: design '{e(d['name'])}' ({e(payload['mode'])} run)</h1>",
        f"<p>Design file <code>{e(str(d['source']))}</code>, sha256 "
        f"<code>{e((d['sha256'] or '')[:16])}</code>. Environment: "
        + e(", ".join(f"{k} {v}" for k, v in payload["environment"].items()))
        + ".</p>",
        f"<p>Expected outcomes: {e(str(payload.get('expected_outcomes', '')))}.</p>",
        "<h2>Summary</h2><table><tr>" + "".join(f"<th>{h}</th>" for h in HEADER) + "</tr>",
    ]
    for row in _rows(payload["claims"]):
        cls = "fail" if row[2].startswith("FAIL") else "ok"
        parts.append(f"<tr class='{cls}'>" + "".join(f"<td>{e(x)}</td>" for x in row) + "</tr>")
    parts.append("</table>")
    for prefix, title, claims in _sections(payload["claims"]):
        parts.append(f"<h2>{e(title)}</h2>")
        if prefix == "workspace":
            parts.append(f"<p class='note'>{e(CALIBRATION_NOTE)}</p>")
        if prefix == "controllers":
            parts.append(report_controllers.html(claims))
        shown: set[str] = set()
        for c in claims:
            parts.append(
                f"<h3><code>{e(c['id'])}</code>: {e(_gate_cell(c))}</h3><p>{e(c['detail'])}</p>"
            )
            if c.get("agreement"):
                parts.append(
                    f"<p>Agreement: {e(c['agreement']['detail'])} (tolerance "
                    f"{e(_fmt(c['agreement']['tolerance']))}).</p>"
                )
            gate = gates.get(c["id"])
            if gate is not None:
                parts.append(f"<p><i>Gate:</i> {e(gate.why)}</p>")
            if c.get("figure") and c["figure"] not in shown:
                shown.add(c["figure"])
                parts.append(f"<p><img src='{e(c['figure'])}' alt='{e(c['id'])}'></p>")
    parts.append("</body></html>")
    return "\n".join(parts) + "\n"


def write_reports(payload: dict[str, Any], gates: dict[str, Gate], out_dir: Path) -> None:
    (out_dir / "report.md").write_text(markdown(payload, gates), encoding="utf-8")
    (out_dir / "report.html").write_text(html_report(payload, gates), encoding="utf-8")
