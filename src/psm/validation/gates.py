"""The tolerance and expected-outcome file ``validation/gates.toml``, and claim records.

A :class:`Record` is one row of ``results.json`` in the format of docs/claims.md. Its status
comes from the gate of its claim: ``pass``/``fail`` for agreement gates, ``reproduced``/
``not reproduced`` for paper gates, ``finding`` for a finding (a measurement with no
paper outcome behind it: reported, never judged), ``not judged`` for an agreement with
nothing to judge on the design (it does not fail). A claim that is both paper (or finding)
and agreement carries its agreement part in ``agreement``, whose status is one of
``pass``, ``fail`` and ``not judged``. :meth:`Record.gate_failed` says
whether the CI gate fails on it: an agreement that fails, or a paper outcome other than the
expected one (a finding fails only through its agreement part).
"""

from __future__ import annotations

import math
import os
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from psm.errors import PsmError
from psm.validation.allowances import allowances_from_table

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
#: The outcomes a paper gate may expect.
OUTCOMES = ("reproduced", "not reproduced")

#: What a parameter must be, by name of the check: (test, what the error says it must be).
_CHECKS: dict[str, tuple[Callable[[float], bool], str]] = {
    "positive": (lambda x: x > 0.0, "a positive number"),
    "fraction": (lambda x: 0.0 <= x < 1.0, "a fraction in [0, 1)"),
    "probability": (lambda x: 0.0 < x < 1.0, "a probability in (0, 1)"),
    "amplitude": (lambda x: 0.0 < x < 1.0, "an amplitude fraction in (0, 1) of the full one"),
    "at least one": (lambda x: x >= 1.0, "a number of at least 1"),
    "count": (lambda x: x >= 0.0 and float(x).is_integer(), "a whole number >= 0"),
    "negative": (lambda x: x < 0.0, "a negative number"),
}

#: The parameters each claim's method reads (``gate.param``), with the check each must
#: pass. :func:`load_gates` refuses a file where one is missing or fails its check, and
#: a parameter that no method reads (a misspelt name would otherwise go unread). A
#: threshold shared by several claims has one home, the claim named here, and the others
#: read it from there.
PARAMETERS: dict[str, dict[str, str]] = {
    "harness.bricard": {
        "time_step": "positive",
        "reading_centre_px": "positive",
        "value_scale_px_per_m": "positive",
        "time_scale_px_per_s": "positive",
    },
    "kinematics.jacobian_fd": {"fd_step": "positive"},
    "kinematics.conditioning": {"max_condition": "at least one"},
    "dynamics.exact_kinetic_energy": {
        "closed_rtol": "positive",
        "tree_rtol": "positive",
        "samples": "count",
        "samples_quick": "count",
        "tree_states": "count",
        "seed": "count",
    },
    "transmissibility.engines_db": {
        "coherence": "probability",
        "family_alpha": "probability",
        "bound_ratio": "positive",
        "quick_dof": "count",  # also read by the quick run's record length (Context)
    },
    "transmissibility.feedthrough": {"far_hz": "positive"},
    # also read by the feedforward agreement parts (psm.validation.runs)
    "dynamics.time_response_engines": {"small_amplitude": "amplitude"},
    # also read by feedforward.rms_prediction, jitter_radius, exact_gains, engine_floor
    # and the PyBullet part of max_attenuation_db
    "feedforward.rms_rejection_pct": {
        "settle_fraction": "fraction",
        "closure_margin": "at least one",
        "power_falloff": "positive",
    },
    "feedforward.rms_prediction": {"family_alpha": "probability"},
    "controllers.time_domain": {"family_alpha": "probability"},
    "controllers.limits": {"family_alpha": "probability", "unresolved_share": "fraction"},
    # the kick and the verdict's window of every stability run (also the map's spots)
    "stability.cases": {"kick_n": "positive", "kick_steps": "count", "verdict_window": "fraction"},
    "stability.delay_margin": {"check_step": "fraction"},
    # also read by the map's spot checks and the payload-mode variant's run
    "stability.growth_rate": {
        "unstable_delay_factor": "at least one",
        "leftmost": "negative",
        "seen": "negative",
        "pade_reach": "positive",
        "min_growth": "positive",
        "min_periods": "positive",
        "max_fit_residual": "positive",
        "max_seconds": "positive",
        "max_seconds_quick": "positive",
    },
    "stability.map": {"spot_count": "count", "spot_count_quick": "count"},
}

#: Optional fields a claim's method reads: the file must give them for that claim.
REQUIRED_FIELDS: dict[str, tuple[str, ...]] = {
    "transmissibility.dc_gain_db": ("paper_tolerance",),
    "transmissibility.support_mode_invariance": ("paper_tolerance",),
    **{
        f"workspace.{axis}_{side}_deg": ("paper_tolerance",)
        for axis in ("roll", "pitch", "yaw")
        for side in ("min", "max")
    },
}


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
    calibration_target: bool = False
    parameters: dict[str, float] = field(default_factory=dict)  # thresholds of the method

    def param(self, name: str) -> float:
        """A threshold of this claim's method (coherence limit, family-wise alpha, ...)."""
        if name not in self.parameters:
            raise PsmError(f"gate {self.id}: gates.toml has no parameters.{name}")
        return float(self.parameters[name])

    def paper_tol(self) -> float:
        """The allowance of a paper gate around the paper's value (``paper_tolerance``)."""
        if self.paper_tolerance is None:
            raise PsmError(f"gate {self.id}: gates.toml has no paper_tolerance")
        return self.paper_tolerance

    def agreement_tol(self, source: str) -> float:
        if self.tolerance is not None:
            return self.tolerance
        if source not in self.agreement_tolerance:
            raise PsmError(f"gate {self.id}: no agreement tolerance for {source!r}")
        return self.agreement_tolerance[source]


_FIELDS = {f.name for f in fields(Gate)} - {"id"}


def _a(word: str) -> str:
    """``word`` with its indefinite article."""
    return f"{'an' if word[0] in 'aeiou' else 'a'} {word}"


def _number(where: str, name: str, x: Any, *, bound: bool) -> float:
    """``x`` as a finite float (a bound also non-negative), else a PsmError naming
    ``where`` and ``name``."""
    if isinstance(x, bool) or not isinstance(x, int | float):
        raise PsmError(f"{where}: {name} = {x!r} is not a number")
    if not math.isfinite(x):
        raise PsmError(f"{where}: {name} = {x!r} is not finite")
    if bound and x < 0:
        raise PsmError(f"{where}: {name} = {x!r} is a bound and must not be negative")
    return float(x)


def _gate(where: str, cid: str, g: Any) -> Gate:
    """One claim's table checked field by field (module docs: what each kind needs)."""
    if not isinstance(g, dict):
        raise PsmError(f"{where}: claims.{cid!r} is not a table")
    unknown = sorted(set(g) - _FIELDS)
    if unknown:
        raise PsmError(f"{where}: unknown field(s) {', '.join(unknown)} (known: {sorted(_FIELDS)})")
    kind = g.get("kind")
    if kind not in KINDS:
        raise PsmError(f"{where}: kind = {kind!r}, expected one of {KINDS}")
    for name in ("why", "unit"):
        if name in g and not isinstance(g[name], str):
            raise PsmError(f"{where}: {name} = {g[name]!r} is not a string")
    if not str(g.get("why", "")).strip():
        raise PsmError(f"{where}: why is missing or empty (every gate states its reason)")
    if not isinstance(g.get("calibration_target", False), bool):
        raise PsmError(f"{where}: calibration_target = {g['calibration_target']!r}, not true/false")
    paper, agreement = kind.startswith("paper"), kind.endswith("agreement")
    if paper and g.get("expected") not in OUTCOMES:
        raise PsmError(
            f"{where}: expected = {g.get('expected')!r}, a paper gate needs one of {OUTCOMES}"
        )
    if not paper and "expected" in g:
        raise PsmError(
            f"{where}: {_a(kind)} gate has no expected outcome (expected = {g['expected']!r})"
        )
    if not paper and "paper_tolerance" in g:
        raise PsmError(f"{where}: paper_tolerance on {_a(kind)} gate, which judges no paper value")
    tol = {k: g[k] for k in ("tolerance", "agreement_tolerance") if k in g}
    if agreement and len(tol) != 1:
        raise PsmError(
            f"{where}: an agreement gate needs exactly one of tolerance (scalar) or "
            f"agreement_tolerance (per source), has {sorted(tol) or 'neither'}"
        )
    if not agreement and tol:
        raise PsmError(
            f"{where}: {', '.join(sorted(tol))} on {_a(kind)} gate, which has no agreement part"
        )
    out = dict(g)
    if "tolerance" in g:
        out["tolerance"] = _number(where, "tolerance", g["tolerance"], bound=True)
    if "agreement_tolerance" in g:
        per = g["agreement_tolerance"]
        if not isinstance(per, dict) or not per:
            raise PsmError(f"{where}: agreement_tolerance = {per!r} is not a table of sources")
        out["agreement_tolerance"] = {
            s: _number(where, f"agreement_tolerance.{s}", v, bound=True) for s, v in per.items()
        }
    if "paper_tolerance" in g:
        out["paper_tolerance"] = _number(where, "paper_tolerance", g["paper_tolerance"], bound=True)
    for name in REQUIRED_FIELDS.get(cid, ()):
        if name not in g:
            raise PsmError(f"{where}: {name} is missing (the claim's method reads it)")
    out["parameters"] = _parameters(where, cid, g.get("parameters", {}))
    return Gate(id=cid, **out)


def _parameters(where: str, cid: str, given: Any) -> dict[str, float]:
    if not isinstance(given, dict):
        raise PsmError(f"{where}: parameters = {given!r} is not a table")
    wanted = PARAMETERS.get(cid, {})
    unread = sorted(set(given) - set(wanted))
    if unread:
        raise PsmError(
            f"{where}: parameters.{', parameters.'.join(unread)} read by no method "
            f"(this claim reads {sorted(wanted) or 'none'})"
        )
    out = {}
    for name, check in wanted.items():
        if name not in given:
            raise PsmError(f"{where}: parameters.{name} is missing (the claim's method reads it)")
        x = _number(where, f"parameters.{name}", given[name], bound=False)
        test, what = _CHECKS[check]
        if not test(x):
            raise PsmError(f"{where}: parameters.{name} = {given[name]!r} must be {what}")
        out[name] = x
    return out


def load_gates(path: Path | None = None) -> dict[str, Gate]:
    """The gates file, every field checked: a kind of :data:`KINDS`; a paper gate's
    ``expected`` one of :data:`OUTCOMES`; an agreement gate's tolerance, scalar or per
    source; bounds finite and non-negative; ``why`` given; every parameter a method
    reads (:data:`PARAMETERS`) present and valid and none other; the fields of
    :data:`REQUIRED_FIELDS`; no unknown field. A file that fails any is refused with a
    :class:`~psm.errors.PsmError` naming the claim and the field."""
    path = gates_path() if path is None else path
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, tomllib.TOMLDecodeError) as exc:
        raise PsmError(f"cannot read the gates file {path}: {exc}") from None
    extra = sorted(set(data) - {"claims", "compare"})
    if extra:
        raise PsmError(
            f"gates file {path}: unknown table(s) {', '.join(extra)} (only [claims], [compare])"
        )
    if "compare" in data:  # psm compare's round-off (psm.validation.compare), checked here too
        allowances_from_table(data["compare"])
    claims = data.get("claims", {})
    if not isinstance(claims, dict):
        raise PsmError(f"gates file {path}: claims is not a table")
    gates = {cid: _gate(f"gates file {path}: claim {cid!r}", cid, g) for cid, g in claims.items()}
    for cid in sorted((set(PARAMETERS) | set(REQUIRED_FIELDS)) - set(gates)):
        raise PsmError(f"gates file {path}: claim {cid!r} is missing (its method reads it)")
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


def not_judged_record(gate: Gate, *, values: dict[str, Any], detail: str, **fields: Any) -> Record:
    """An agreement record with nothing to judge (e.g. an optional engine not installed):
    status ``not judged``, the reason in its detail; the CI gate does not fail on it."""
    return Record(
        id=gate.id,
        kind="agreement",
        unit=gate.unit,
        paper=None,
        values=values,
        tolerance=gate.tolerance,
        status="not judged",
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


def agreement_part(
    gate: Gate, deviation: Mapping[str, float | None], detail: str
) -> dict[str, Any]:
    """The ``agreement`` entry of a claim that is both paper (or finding) and agreement:
    each source's deviation against its tolerance. A deviation of None is a part with
    nothing to judge on this design: the entry is ``not judged`` unless a judged part
    fails (``fail`` wins; every part judged and within its tolerance is ``pass``)."""
    judged = {s: v for s, v in deviation.items() if v is not None}
    ok = all(agreement_status(v, gate.agreement_tol(s)) == "pass" for s, v in judged.items())
    status = "fail" if not ok else ("pass" if len(judged) == len(deviation) else "not judged")
    return {
        "status": status,
        "tolerance": gate.agreement_tolerance,
        "deviation": dict(deviation),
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
