"""The tolerance and expected-outcome file ``validation/gates.toml``, and claim records.

A :class:`Record` is one row of ``results.json`` in the format of docs/claims.md. Its status
comes from the gate of its claim: ``pass``/``fail`` for agreement gates, ``reproduced``/
``not reproduced`` for paper gates, ``finding`` for a finding (a measurement with no
paper outcome behind it: reported, never judged). A claim that is both paper (or finding)
and agreement carries its agreement part in ``agreement``. :meth:`Record.gate_failed` says
whether the CI gate fails on it: an agreement that fails, or a paper outcome other than the
expected one (a finding fails only through its agreement part).
"""

from __future__ import annotations

import math
import os
import tomllib
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

from psm.errors import PsmError

GATES_ENV = "PSM_GATES"


def gates_path() -> Path:
    """Where the gates file is: ``$PSM_GATES``, the checkout's ``validation/gates.toml``,
    or the copy packaged in the wheel."""
    env = os.environ.get(GATES_ENV)
    if env:
        return Path(env)
    checkout = Path(__file__).resolve().parents[3] / "validation" / "gates.toml"
    if checkout.is_file():
        return checkout
    packaged = resources.files("psm") / "_data" / "gates.toml"
    return Path(str(packaged))


#: The kinds of gate (docs/claims.md): an agreement, a paper claim with its expected outcome,
#: a finding (no paper outcome: measured and reported), and either of the last two with an
#: agreement part.
KINDS = ("agreement", "paper", "paper+agreement", "finding", "finding+agreement")


@dataclass(frozen=True)
class Gate:
    id: str
    kind: str  # one of KINDS
    why: str
    unit: str = "-"
    tolerance: float | None = None  # agreement
    agreement_tolerance: dict[str, float] = field(default_factory=dict)
    expected: str | None = None  # paper
    paper_tolerance: float | None = None
    paper_bound: float | None = None
    calibration_target: bool = False
    parameters: dict[str, float] = field(default_factory=dict)  # thresholds of the method

    def param(self, name: str) -> float:
        """A threshold of this claim's method (coherence limit, family-wise alpha, ...)."""
        if name not in self.parameters:
            raise PsmError(f"gate {self.id}: gates.toml has no parameters.{name}")
        return float(self.parameters[name])

    def agreement_tol(self, source: str) -> float:
        if self.tolerance is not None:
            return self.tolerance
        if source not in self.agreement_tolerance:
            raise PsmError(f"gate {self.id}: no agreement tolerance for {source!r}")
        return self.agreement_tolerance[source]


def load_gates(path: Path | None = None) -> dict[str, Gate]:
    path = gates_path() if path is None else path
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise PsmError(f"cannot read the gates file {path}: {exc}") from None
    gates = {}
    for cid, g in data.get("claims", {}).items():
        try:
            gates[cid] = Gate(id=cid, **g)
        except TypeError as exc:
            raise PsmError(f"gates file {path}: claim {cid!r}: {exc}") from None
        if gates[cid].kind not in KINDS:
            raise PsmError(f"gates file {path}: claim {cid!r} has kind {gates[cid].kind!r}")
    return gates


def _clean(x: Any) -> Any:
    """JSON-safe numbers: floats rounded to 12 significant digits (the last digits of an
    engine's round-off are not a result), non-finite as None."""
    if isinstance(x, bool) or x is None or isinstance(x, str | int):
        return x
    if isinstance(x, float):
        if not math.isfinite(x):
            return None
        return float(f"{x:.12g}")
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_clean(v) for v in x]
    try:
        return _clean(float(x))
    except (TypeError, ValueError):
        return str(x)


@dataclass
class Record:
    """One claim's row of ``results.json`` (the record format of docs/claims.md, plus context)."""

    id: str
    kind: str
    unit: str
    paper: Any
    values: dict[str, Any]
    tolerance: float | None
    status: str
    detail: str
    figure: str | None = None
    expected: str | None = None
    agreement: dict[str, Any] | None = None
    calibration_target: bool = False
    reference: str | None = None  # the source the others are measured against (value null)
    extra: dict[str, Any] = field(default_factory=dict)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> Record:
        """A record back from its ``results.json`` form (optional fields defaulted)."""
        return cls(**{k: v for k, v in data.items() if k in cls.__dataclass_fields__})

    def gate_failed(self) -> bool:
        if self.status == "fail":
            return True
        if (
            self.status in ("reproduced", "not reproduced")
            and self.expected is not None
            and self.status != self.expected
        ):
            return True
        return bool(self.agreement is not None and self.agreement.get("status") == "fail")

    def gate_reason(self) -> str:
        if self.status == "fail":
            return f"agreement failed: {self.detail}"
        if self.agreement is not None and self.agreement.get("status") == "fail":
            return f"agreement failed: {self.agreement.get('detail', '')}"
        return f"outcome '{self.status}' differs from the expected '{self.expected}'"

    def to_json(self) -> dict[str, Any]:
        out = asdict(self)
        if not out["calibration_target"]:
            del out["calibration_target"]
        if not out["extra"]:
            del out["extra"]
        for key in ("agreement", "expected", "reference"):
            if out[key] is None:
                del out[key]
        return dict(_clean(out))


def agreement_status(deviation: float, tolerance: float) -> str:
    return "pass" if math.isfinite(deviation) and deviation <= tolerance else "fail"


def agreement_record(
    gate: Gate,
    *,
    values: dict[str, Any],
    deviation: float,
    detail: str,
    source: str = "analytic",
    **fields: Any,
) -> Record:
    """The record of an agreement claim: ``deviation`` against the gate's tolerance for
    ``source``."""
    tol = gate.agreement_tol(source)
    return Record(
        id=gate.id,
        kind="agreement",
        unit=gate.unit,
        paper=None,
        values=values,
        tolerance=tol,
        status=agreement_status(deviation, tol),
        detail=detail,
        **fields,
    )


def paper_record(
    gate: Gate,
    *,
    paper: Any,
    values: dict[str, Any],
    reproduced: bool,
    detail: str,
    tolerance: float | None = None,
    **fields: Any,
) -> Record:
    """The record of a paper claim: ``reproduced`` or ``not reproduced`` against the
    outcome the gate expects on the reference design."""
    return Record(
        id=gate.id,
        kind="paper",
        unit=gate.unit,
        paper=paper,
        values=values,
        tolerance=tolerance,
        status="reproduced" if reproduced else "not reproduced",
        expected=gate.expected,
        calibration_target=gate.calibration_target,
        detail=detail,
        **fields,
    )


def finding_record(
    gate: Gate,
    *,
    values: dict[str, Any],
    detail: str,
    paper: Any = None,
    tolerance: float | None = None,
    **fields: Any,
) -> Record:
    """The record of a finding: a measurement with no paper outcome behind it (status
    ``finding``); only its agreement part, if any, can fail."""
    if not gate.kind.startswith("finding"):
        raise PsmError(f"gate {gate.id}: a finding record needs kind 'finding', not {gate.kind!r}")
    return Record(
        id=gate.id,
        kind="finding",
        unit=gate.unit,
        paper=paper,
        values=values,
        tolerance=tolerance,
        status="finding",
        detail=detail,
        **fields,
    )


def agreement_part(gate: Gate, deviation: dict[str, float], detail: str) -> dict[str, Any]:
    """The ``agreement`` entry of a claim that is both paper and agreement: each source's
    deviation against its tolerance."""
    ok = all(agreement_status(v, gate.agreement_tol(s)) == "pass" for s, v in deviation.items())
    return {
        "status": "pass" if ok else "fail",
        "tolerance": gate.agreement_tolerance,
        "deviation": deviation,
        "detail": detail,
    }


def error_record(gate: Gate, exc: Exception) -> Record:
    """The record of a claim whose computation raised: a failed gate, with the error."""
    return Record(
        id=gate.id,
        kind=gate.kind.split("+")[0],
        unit=gate.unit,
        paper=None,
        values={},
        tolerance=gate.tolerance,
        status="fail",
        detail=f"not computed: {type(exc).__name__}: {exc}",
        expected=gate.expected,
    )
