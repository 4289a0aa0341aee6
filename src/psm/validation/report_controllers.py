"""The side-by-side table of the shipped controllers in the report, from the records of
``controllers.transmissibility``, ``controllers.rms_rejection_pct`` and
``controllers.compliance`` (analytic values; Pinocchio's agree to the records' agreement
parts), and the smallest RMS rejection each engine measured in its time domain
(``controllers.time_domain``; the paper's feedforward from ``feedforward.rms_rejection_pct``)."""

from __future__ import annotations

from typing import Any

HEADER = [
    "controller",
    "deepest attenuation [dB]",
    "100-700 Hz amplification [dB]",
    "modes' residual (of passive)",
    "residual cut vs feedforward",
    "smallest RMS rejection [%]",
    "compliance at the modes [rad/(N*m)]",
    "gain above 1 kHz, below its in-band peak [dB] (paper's low-pass: -40)",
    "smallest RMS rejection in the engines [%]",
]


def _engines(by_id: dict[str, Any]) -> dict[str, str]:
    """Per controller the engines' smallest measured rejection over channels and
    orientations, ``"pinocchio 99.74, pybullet 99.74, ..."`` (an engine that stopped the
    run: its name with "failed")."""
    out: dict[str, str] = {}
    ff = by_id.get("feedforward.rms_rejection_pct", {}).get("values", {})
    if ff:
        out["feedforward"] = ", ".join(
            f"{e} {v:.2f}" for e, v in ff.items() if isinstance(v, int | float)
        )
    td = by_id.get("controllers.time_domain", {}).get("extra", {}).get("per_orientation", {})
    worst: dict[str, dict[str, float | None]] = {}
    for row in td.values():
        for name, entry in row.items():
            for e, v in entry.items():
                if e == "predicted":
                    continue
                w = worst.setdefault(name, {})
                if "rejection" not in v or w.get(e, 0.0) is None:
                    w[e] = None
                    continue
                lo = min(v["rejection"])
                w[e] = lo if e not in w else min(lo, w[e])
    for name, w in worst.items():
        out[name] = ", ".join(f"{e} failed" if v is None else f"{e} {v:.2f}" for e, v in w.items())
    return out


def rows(claims: list[dict[str, Any]]) -> list[list[str]]:
    """One row per controller (empty when the transmissibility record is absent)."""
    by_id = {c["id"]: c for c in claims}
    tr = by_id.get("controllers.transmissibility")
    if tr is None or "analytic" not in tr.get("values", {}):
        return []
    rej = by_id.get("controllers.rms_rejection_pct", {}).get("values", {}).get("analytic", {})
    comp = by_id.get("controllers.compliance", {}).get("values", {}).get("analytic", {})
    goal = tr.get("extra", {}).get("goal", {})
    engines = _engines(by_id)
    out = []
    for name, v in tr["values"]["analytic"].items():
        cut = goal.get(name, {}).get("residual_cut_vs_feedforward")
        out.append(
            [
                name,
                f"{v['max_attenuation']:.1f}",
                f"{v['amplification']:+.2f}",
                f"{v['mode_residual']:.3g}",
                "" if cut is None else f"{cut:.2f}x",
                "" if name not in rej else f"{rej[name]:.2f}",
                "" if name not in comp else f"{comp[name]['modes_peak']:.3g}",
                _rolloff(goal.get(name, {})),
                engines.get(name, ""),
            ]
        )
    return out


def _rolloff(goal: dict[str, Any]) -> str:
    """The worst measurement's roll-off and whether it meets the low-pass's."""
    db = goal.get("rolloff_db")
    if not db:
        return ""
    worst = max(db, key=db.get)
    return f"{db[worst]:.1f} ({worst}){'' if goal.get('rolloff_ok') else ', short of it'}"


def markdown(claims: list[dict[str, Any]]) -> list[str]:
    """The table as Markdown lines (none without the records)."""
    r = rows(claims)
    if not r:
        return []
    out = ["Controllers side by side (analytic, worst orientation):", ""]
    out += ["| " + " | ".join(HEADER) + " |", "|" + "---|" * len(HEADER)]
    return out + ["| " + " | ".join(x) + " |" for x in r] + [""]


def html(claims: list[dict[str, Any]]) -> str:
    """The table as HTML (empty without the records)."""
    from html import escape as e

    r = rows(claims)
    if not r:
        return ""
    head = "".join(f"<th>{e(h)}</th>" for h in HEADER)
    body = "".join("<tr>" + "".join(f"<td>{e(x)}</td>" for x in row) + "</tr>" for row in r)
    return f"<table><tr>{head}</tr>{body}</table>"
