"""``psm compare A.json B.json``: do two validation runs agree, within what each claim allows?

Byte-identical ``results.json`` is a promise for two runs on one machine. Across machines
(another CPU, another libm or BLAS build, other package versions) the floats differ in
their last bits, and a long time-domain run or a deep notch carries the difference
forward, so the promise there is agreement within each claim's gate:

- the **verdicts** must be the same: each claim's status, its agreement part's status, and
  the set of claims;
- every **number** of a record (its values, its agreement deviations, and the numbers in
  its ``extra``) may move by what the claim allows: the claim's own tolerance where the
  number is the quantity its agreement gate bounds (a value or deviation of an agreement
  gate, in the claim's unit), and otherwise the stated round-off of a recomputation,
  :data:`RTOL` relative (numbers that are themselves round-off residuals, below
  :data:`ATOL_RESIDUAL`, agree if both are);
- the gates themselves (``tolerance``, ``paper``, ``unit``, ``kind``, ``expected``) and every
  string must be equal: a different gates file is a different check, not a machine.

A run of another design or mode is not comparable, and says so.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from psm.errors import PsmError

#: Relative change allowed for a number with no tolerance of its own [-]. What a
#: recomputation on another machine moves: results.json keeps 12 significant digits
#: (gates._clean), an ulp-level change of the input propagates through the linear
#: algebra with the condition numbers of the problem (below 1e4 for the matrices psm
#: solves: homogenized cond(J_lp) < 20, the mass matrices' ~1e3) and through the engines'
#: 4-16 s records of stable, damped dynamics, which do not amplify it without bound. The
#: largest move measured between two builds (numpy 2.3 / scipy 1.16 against numpy 2.4 /
#: scipy 1.17, and one against two BLAS threads) is stated in the README; 1e-6 covers it
#: with room and is still far below any physical effect a claim reports (its digits are
#: three to six).
RTOL = 1e-6
#: A number below this magnitude is a round-off residual (an identity checked to ~1e-15,
#: a pole's real part of ~1e-7 1/s on a rigid-body mode): two residuals agree whatever
#: their ratio [in the number's unit].
ATOL_RESIDUAL = 1e-9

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
    beyond: bool

    def row(self) -> tuple[str, ...]:
        return (
            self.claim,
            self.where,
            _show(self.a),
            _show(self.b),
            self.allowed,
            "DIFFERS" if self.beyond else "within",
        )


@dataclass
class Comparison:
    moves: list[Move] = field(default_factory=list)
    versions: dict[str, tuple[str, str]] = field(default_factory=dict)
    claims: int = 0

    @property
    def differs(self) -> list[Move]:
        return [m for m in self.moves if m.beyond]

    def table(self, *, all_moves: bool = False) -> str:
        shown = self.moves if all_moves else self.differs
        rows = [("claim", "where", "A", "B", "allowed", "")] + [m.row() for m in shown]
        widths = [max(len(r[k]) for r in rows) for k in range(6)]
        lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)) for r in rows]
        lines.insert(1, "  ".join("-" * w for w in widths))
        return "\n".join(lines)


def _show(x: Any) -> str:
    if isinstance(x, float):
        return f"{x:.12g}"
    return "(missing)" if x is _MISSING else str(x)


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


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _agreement_tolerance(record: dict[str, Any], where: str) -> float | None:
    """The claim's own tolerance for the number at ``where``, if its agreement gate bounds
    it: a value of an agreement record (tolerance per source or one for all), or a
    deviation of the agreement part of a paper or finding record."""
    tol: Any = None
    if where.startswith("values.") and record.get("kind") == "agreement":
        tol = record.get("tolerance")
    elif where.startswith("agreement.deviation."):
        source = where.removeprefix("agreement.deviation.").split(".")[0].split("[")[0]
        tol = (record.get("agreement") or {}).get("tolerance")
        if isinstance(tol, dict):
            tol = tol.get(source)
    return float(tol) if _number(tol) else None


def _compare_number(
    claim: str, where: str, a: float, b: float, tol: float | None, rtol: float
) -> Move | None:
    if a == b or (math.isnan(a) and math.isnan(b)):
        return None
    diff = abs(a - b)
    if tol is not None:
        return Move(claim, where, a, b, f"{tol:g} (its tolerance)", not diff <= tol)
    if abs(a) < ATOL_RESIDUAL and abs(b) < ATOL_RESIDUAL:
        return Move(claim, where, a, b, f"both below {ATOL_RESIDUAL:g}", False)
    allowed = rtol * max(abs(a), abs(b))
    return Move(claim, where, a, b, f"{rtol:g} relative", not diff <= allowed)


def _compare_record(a: dict[str, Any], b: dict[str, Any], rtol: float, out: list[Move]) -> None:
    cid = str(a["id"])
    for key in ("status", *GATE_FIELDS):
        if a.get(key) != b.get(key):
            out.append(Move(cid, key, a.get(key), b.get(key), "equal", True))
    sa, sb = (a.get("agreement") or {}).get("status"), (b.get("agreement") or {}).get("status")
    if sa != sb:
        out.append(Move(cid, "agreement.status", sa, sb, "equal", True))
    measured: dict[str, dict[str, Any]] = {}
    for side, rec in (("a", a), ("b", b)):
        parts = {
            "values": rec.get("values", {}),
            "agreement": {"deviation": (rec.get("agreement") or {}).get("deviation", {})},
            "extra": rec.get("extra", {}),
        }
        measured[side] = dict(_leaves(parts))
    for where in sorted(set(measured["a"]) | set(measured["b"])):
        x = measured["a"].get(where, _MISSING)
        y = measured["b"].get(where, _MISSING)
        if _number(x) and _number(y):
            move = _compare_number(
                cid, where, float(x), float(y), _agreement_tolerance(a, where), rtol
            )
            if move is not None:
                out.append(move)
        elif x != y:
            out.append(Move(cid, where, x, y, "equal", True))


def load_results(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise PsmError(f"cannot read results file {path}: {exc}") from None
    if not isinstance(data, dict) or not isinstance(data.get("claims"), list):
        raise PsmError(f"{path} is not a psm results.json (no 'claims' list)")
    return data


def compare_results(a: dict[str, Any], b: dict[str, Any], *, rtol: float = RTOL) -> Comparison:
    """Every difference between two results.json payloads, each marked within or beyond
    what its claim allows (module docstring)."""
    if not (rtol >= 0.0 and math.isfinite(rtol)):
        raise PsmError(f"rtol = {rtol!r}: must be a finite number >= 0")
    out = Comparison()
    ea, eb = a.get("environment", {}), b.get("environment", {})
    out.versions = {
        k: (str(ea.get(k, "(none)")), str(eb.get(k, "(none)")))
        for k in sorted(set(ea) | set(eb))
        if ea.get(k) != eb.get(k)
    }
    da, db = a.get("design", {}), b.get("design", {})
    for key in ("sha256",):
        if da.get(key) != db.get(key):
            out.moves.append(
                Move("(run)", f"design.{key}", da.get(key), db.get(key), "equal", True)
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
        _compare_record(ca[cid], cb[cid], rtol, out.moves)
    out.claims = len(set(ca) & set(cb))
    return out


def main_compare(path_a: Path, path_b: Path, *, rtol: float = RTOL, show_all: bool = False) -> int:
    """The ``psm compare`` command: a table of what moved, exit 1 if anything moved beyond
    what its claim allows."""
    cmp = compare_results(load_results(path_a), load_results(path_b), rtol=rtol)
    if cmp.versions:
        print("environments differ:")
        for k, (x, y) in cmp.versions.items():
            print(f"  {k}: {x} (A) vs {y} (B)")
    if cmp.moves and (show_all or cmp.differs):
        print(cmp.table(all_moves=show_all))
    n_within = len(cmp.moves) - len(cmp.differs)
    print(
        f"{cmp.claims} claims compared: {len(cmp.differs)} difference(s) beyond what the "
        f"claims allow, {n_within} number(s) moved within it"
    )
    return 1 if cmp.differs else 0
