"""``psm compare A.json B.json``: do two validation runs agree, within what each claim allows?

Byte-identical ``results.json`` is a promise for two runs on one machine. Across machines
(another CPU, another libm or BLAS build, other package versions) the floats differ in
their last bits, and a long time-domain run, a fit or a deep notch carries the difference
forward, so the promise there is agreement within each claim's gate:

- the **verdicts** must be the same: the set of claims, each claim's status and its
  agreement part's status, and every string of a record (labels, per-case verdicts);
- the **gates** must be the same (``tolerance``, ``paper``, ``unit``, ``kind``,
  ``expected``, ``reference``): a different gates file is a different check, not a machine;
- every **measured number** (a record's ``values`` and its agreement ``deviation``) may
  move by the stated round-off of a recomputation, ``rtol`` relative or ``atol``
  absolute, from the ``[compare]`` table of validation/gates.toml (a claim may state its
  own there, with the reason). A deviation an agreement gate bounds (a value of an
  agreement record, an agreement part's deviation of its source) is a difference of two
  computations, whose digits below the gate are no result: two runs agree on it when it
  is within the gate on both sides;
- the leaves of ``extra`` are the diagnostics behind a record (per-case details, a fit's
  internals, a residual of each sample): they are listed when they move beyond the
  stated round-off or change, and carry no gate of their own.

A run of another design or mode is not comparable, and says so.
"""

from __future__ import annotations

import json
import math
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from psm.errors import PsmError
from psm.validation.allowances import Allowances, RoundOff, allowances_from_table, is_number


def load_allowances(path: Path | None = None) -> Allowances:
    """The ``[compare]`` table of validation/gates.toml (psm.validation.gates.gates_path)."""
    from psm.validation.gates import gates_path

    path = gates_path() if path is None else path
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8")).get("compare")
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise PsmError(f"cannot read the gates file {path}: {exc}") from None
    if not isinstance(table, dict):
        raise PsmError(f"gates file {path} has no [compare] table")
    return allowances_from_table(table)


#: Fields of a record that are the gate, not the measurement: compared for equality.
GATE_FIELDS = ("kind", "unit", "paper", "tolerance", "expected", "reference")


@dataclass(frozen=True)
class Move:
    """One difference between the two runs: where, the two sides, what was allowed."""

    claim: str
    where: str
    a: Any
    b: Any
    allowed: str
    beyond: bool  # beyond what the claim allows: the comparison fails
    moved: bool = False  # a diagnostic of 'extra' beyond the round-off: listed, not failed

    def row(self) -> tuple[str, ...]:
        verdict = "DIFFERS" if self.beyond else "moved" if self.moved else "within"
        return (self.claim, self.where, _show(self.a), _show(self.b), self.allowed, verdict)


@dataclass
class Comparison:
    moves: list[Move] = field(default_factory=list)
    versions: dict[str, tuple[str, str]] = field(default_factory=dict)
    claims: int = 0

    @property
    def differs(self) -> list[Move]:
        return [m for m in self.moves if m.beyond]


def table(moves: list[Move]) -> str:
    """The moves as an aligned text table."""
    rows = [("claim", "where", "A", "B", "allowed", "")] + [m.row() for m in moves]
    widths = [max(len(r[k]) for r in rows) for k in range(6)]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


#: Longest text of a value shown in the table [characters] (a detail or a paper quote).
SHOWN = 48


def _show(x: Any) -> str:
    if isinstance(x, float):
        return f"{x:.12g}"
    text = "(missing)" if x is _MISSING else str(x)
    return text if len(text) <= SHOWN else text[: SHOWN - 3] + "..."


_MISSING = object()


def _leaves(x: Any, path: str = "") -> Iterator[tuple[str, Any]]:
    """Every leaf of a JSON value with its path (``a.b[2].c``)."""
    if isinstance(x, dict):
        for k in sorted(x):
            yield from _leaves(x[k], f"{path}.{k}" if path else str(k))
    elif isinstance(x, list):
        for i, v in enumerate(x):
            yield from _leaves(v, f"{path}[{i}]")
    else:
        yield path, x


def _agreement_tolerance(record: dict[str, Any], where: str) -> float | None:
    """The claim's own tolerance for the number at ``where``, if its agreement gate may
    bound it: a value of an agreement record (its tolerance, which bounds the deviations
    among its values), or a deviation of the agreement part of a paper or finding record
    (the tolerance of that source)."""
    tol: Any = None
    if where.startswith("values.") and record.get("kind") == "agreement":
        tol = record.get("tolerance")
    elif where.startswith("agreement.deviation."):
        source = where.removeprefix("agreement.deviation.").split(".")[0].split("[")[0]
        tol = (record.get("agreement") or {}).get("tolerance")
        if isinstance(tol, dict):
            tol = tol.get(source)
    return float(tol) if is_number(tol) else None


def _compare_number(
    claim: str, where: str, a: float, b: float, tol: float | None, round_off: RoundOff
) -> Move | None:
    if a == b or (math.isnan(a) and math.isnan(b)):
        return None
    gated = not where.startswith("extra.")
    if tol is not None and max(abs(a), abs(b)) <= tol:
        # a deviation of the gate on both sides: a difference of two computations whose
        # digits below the gate are no result (round-off-dominated ones move by 10-30 %
        # between BLAS kernels); both within the gate is the agreement
        return Move(claim, where, a, b, f"both within its tolerance {tol:g}", False)
    if round_off.allows(a, b):
        return Move(claim, where, a, b, str(round_off), False)
    # an extra's number carries no gate of its own: listed, never failed
    return Move(claim, where, a, b, str(round_off), gated, moved=not gated)


def _measured(record: dict[str, Any]) -> dict[str, Any]:
    return dict(
        _leaves(
            {
                "values": record.get("values", {}),
                "agreement": {"deviation": (record.get("agreement") or {}).get("deviation", {})},
                "extra": record.get("extra", {}),
            }
        )
    )


def _compare_record(
    a: dict[str, Any], b: dict[str, Any], round_off: RoundOff, out: list[Move]
) -> None:
    cid = str(a["id"])
    for key in ("status", *GATE_FIELDS):
        if a.get(key) != b.get(key):
            out.append(Move(cid, key, a.get(key), b.get(key), "equal", True))
    sa, sb = (a.get("agreement") or {}).get("status"), (b.get("agreement") or {}).get("status")
    if sa != sb:
        out.append(Move(cid, "agreement.status", sa, sb, "equal", True))
    ma, mb = _measured(a), _measured(b)
    for where in sorted(set(ma) | set(mb)):
        x, y = ma.get(where, _MISSING), mb.get(where, _MISSING)
        if is_number(x) and is_number(y):
            tol = _agreement_tolerance(a, where)
            move = _compare_number(cid, where, float(x), float(y), tol, round_off)
            if move is not None:
                out.append(move)
        elif x != y:
            gated = not where.startswith("extra.")
            out.append(Move(cid, where, x, y, "equal", gated, moved=not gated))


def load_results(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise PsmError(f"cannot read results file {path}: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("claims"), list):
        raise PsmError(f"{path} is not a psm results.json (no 'claims' list)")
    return data


def compare_results(
    a: dict[str, Any], b: dict[str, Any], allowances: Allowances | None = None
) -> Comparison:
    """Every difference between two results.json payloads, each marked within or beyond
    what its claim allows (module docstring); ``allowances`` default to the gates file's."""
    allowances = load_allowances() if allowances is None else allowances
    out = Comparison()
    ea, eb = a.get("environment", {}), b.get("environment", {})
    out.versions = {
        k: (str(ea.get(k, "(none)")), str(eb.get(k, "(none)")))
        for k in sorted(set(ea) | set(eb))
        if ea.get(k) != eb.get(k)
    }
    da, db = a.get("design", {}), b.get("design", {})
    if da.get("sha256") != db.get("sha256"):
        out.moves.append(
            Move("(run)", "design.sha256", da.get("sha256"), db.get("sha256"), "equal", True)
        )
    if a.get("mode") != b.get("mode"):
        out.moves.append(Move("(run)", "mode", a.get("mode"), b.get("mode"), "equal", True))
    ca = {c["id"]: c for c in a["claims"]}
    cb = {c["id"]: c for c in b["claims"]}
    for cid in sorted(set(ca) | set(cb), key=lambda c: (c not in ca, c)):
        if cid not in ca or cid not in cb:
            here = ("present" if cid in ca else _MISSING, "present" if cid in cb else _MISSING)
            out.moves.append(Move(cid, "claim", *here, "in both", True))
            continue
        _compare_record(ca[cid], cb[cid], allowances.of(cid), out.moves)
    out.claims = len(set(ca) & set(cb))
    return out


def main_compare(path_a: Path, path_b: Path, *, show_all: bool = False) -> int:
    """The ``psm compare`` command: the versions where they differ, a table of what moved
    (beyond what its claim allows; every move with ``show_all``), exit 1 on a difference."""
    cmp = compare_results(load_results(path_a), load_results(path_b))
    if cmp.versions:
        print("environments differ:")
        for k, (x, y) in cmp.versions.items():
            print(f"  {k}: {x} (A) vs {y} (B)")
    shown = cmp.moves if show_all else [m for m in cmp.moves if m.beyond or m.moved]
    if shown:
        print(table(shown))
    print(
        f"{cmp.claims} claims compared: {len(cmp.differs)} difference(s) beyond what the "
        f"claims allow; {sum(m.moved for m in cmp.moves)} diagnostic number(s) of 'extra' "
        f"moved beyond the round-off (no gate); "
        f"{sum(not m.beyond and not m.moved for m in cmp.moves)} number(s) moved within it"
    )
    return 1 if cmp.differs else 0
