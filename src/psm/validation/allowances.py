"""The round-off ``psm compare`` allows a recomputed number: the ``[compare]`` table of
validation/gates.toml, read and checked (by :mod:`psm.validation.gates` when it loads the
file, and by :mod:`psm.validation.compare`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from psm.errors import PsmError


@dataclass(frozen=True)
class RoundOff:
    """What a recomputation may move a number by: ``atol`` absolute, or ``rtol`` of the
    larger magnitude, whichever is more."""

    rtol: float
    atol: float

    def allows(self, a: float, b: float) -> bool:
        return abs(a - b) <= max(self.atol, self.rtol * max(abs(a), abs(b)))

    def __str__(self) -> str:
        return f"{self.rtol:g} rel. or {self.atol:g}"


@dataclass(frozen=True)
class Allowances:
    """The ``[compare]`` table of the gates file: the default round-off and the claims'
    own."""

    default: RoundOff
    claims: dict[str, RoundOff] = field(default_factory=dict)

    def of(self, claim: str) -> RoundOff:
        return self.claims.get(claim, self.default)


def _round_off(table: dict[str, Any], where: str) -> RoundOff:
    for key in ("rtol", "atol", "why"):
        if key not in table:
            raise PsmError(f"gates file [{where}] has no {key!r}")
    rtol, atol = table["rtol"], table["atol"]
    for key, x in (("rtol", rtol), ("atol", atol)):
        if not is_number(x) or not math.isfinite(x) or x < 0:
            raise PsmError(f"gates file [{where}] {key} = {x!r}: must be a finite number >= 0")
    if not str(table["why"]).strip():
        raise PsmError(f"gates file [{where}] has an empty 'why'")
    return RoundOff(float(rtol), float(atol))


def allowances_from_table(table: dict[str, Any]) -> Allowances:
    """The ``[compare]`` table checked: ``rtol``, ``atol`` (finite, >= 0) and ``why`` for
    the default and for every claim under ``claims``, and nothing else."""
    unknown = sorted(set(table) - {"rtol", "atol", "why", "claims"})
    if unknown:
        raise PsmError(f"gates file [compare]: unknown field(s) {', '.join(unknown)}")
    claims: dict[str, RoundOff] = {}
    for cid, t in table.get("claims", {}).items():
        where = f"compare.claims.{cid!r}"
        extra = sorted(set(t) - {"rtol", "atol", "why"})
        if extra:
            raise PsmError(f"gates file [{where}]: unknown field(s) {', '.join(extra)}")
        claims[cid] = _round_off(t, where)
    return Allowances(_round_off(table, "compare"), claims)


def isis_number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def is_number(x: Any) -> bool:
    """A number of a TOML table (a bool is not one)."""
    return isinstance(x, int | float) and not isinstance(x, bool)
