"""Manufacturing tolerances of a design and the loop's sensor and actuator errors: the
tolerance file (TOML, docs/tolerances.md), read and checked like the design file, and the
map from a point of the unit hypercube to one perturbed design and its loop errors.

A tolerance names a numeric field of the design file by its dotted path (``parts.payload.mass``,
``parts.payload.com[2]``, ``parts.payload.inertia.ixx``, ``legs[c1].base_joint[0]``,
``support_module.array_joints[wing_left_flap].frequency``; tables of an array by their
``name``), and a distribution about the nominal value: ``normal`` (``sd``, truncated at
``truncate`` standard deviations, 3 unless stated) or ``uniform`` (``half_width``), absolute
(in the field's SI unit) or ``relative`` (a fraction of the nominal value). A tolerance that
can draw a non-positive value of a field that must be positive (a mass, an inertia, a
stiffness, a damping, a frequency) is refused when the file is read; one whose draws make a
design the reader refuses (a singular geometry) is that sample's outcome, never a crash.

Every parameter is drawn by the inverse of its distribution function from one coordinate
``u`` in ``[0, 1)`` of the sample's point (:mod:`psm.sweep.sampling`), so a sample is a
pure function of its point.
"""

from __future__ import annotations

import copy
import difflib
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from scipy import stats

from psm.design.reader import design_from_dict
from psm.design.schema import Design
from psm.errors import DesignError, ToleranceError
from psm.units import UNITS

DISTRIBUTIONS = ("normal", "uniform")

#: Default truncation of a normal tolerance [standard deviations].
DEFAULT_TRUNCATE = 3.0

#: Last path components whose value must stay positive (the reader refuses zero or less).
POSITIVE = ("mass", "ixx", "iyy", "izz", "k_f", "c_f", "c_f_large", "frequency", "home_height")

#: Last path components that must not go negative.
NON_NEGATIVE = ("loop_delay", "damping_ratio")

#: The loop errors, the number of independent parameters of each and its unit.
LOOP_ERRORS = {
    "accelerometer_gain": (6, "relative gain error per measured base channel [-]"),
    "accelerometer_misalignment": (3, "rotation of the sensor frame about x, y, z [rad]"),
    "force_constant": (3, "relative force-constant error per voice coil [-]"),
}

_INDEX = re.compile(r"^([A-Za-z_][A-Za-z0-9_]*)(?:\[([^\]]+)\])?$")


@dataclass(frozen=True)
class Distribution:
    """A distribution about a nominal value: ``normal`` with standard deviation ``width``
    truncated at ``truncate`` of them, or ``uniform`` of half-width ``width``; ``relative``
    widths are fractions of the nominal value."""

    kind: str
    width: float
    relative: bool
    truncate: float = DEFAULT_TRUNCATE

    def spread(self, nominal: float) -> float:
        """The absolute width about ``nominal`` [the field's SI unit]."""
        return self.width * abs(nominal) if self.relative else self.width

    def reach(self, nominal: float) -> float:
        """The largest deviation a draw can take from ``nominal``."""
        w = self.spread(nominal)
        return w * self.truncate if self.kind == "normal" else w

    def draw(self, nominal: float, u: float) -> float:
        """The value at probability ``u`` in ``[0, 1)`` (inverse distribution function)."""
        w = self.spread(nominal)
        if self.kind == "uniform":
            return nominal + w * (2.0 * u - 1.0)
        z = float(stats.truncnorm.ppf(u, -self.truncate, self.truncate))
        return nominal + w * z


@dataclass(frozen=True)
class FieldTolerance:
    path: str  # dotted path in the design file
    keys: tuple[str | int, ...]  # the path into the parsed TOML tables
    nominal: float  # SI
    distribution: Distribution


@dataclass(frozen=True)
class LoopTolerance:
    name: str  # one of LOOP_ERRORS
    count: int
    distribution: Distribution  # absolute: relative errors are already fractions


@dataclass(frozen=True)
class Tolerances:
    """A checked tolerance file: the design's fields, the loop errors, and the probability
    of one extra sample of latency in the loop."""

    design_data: dict[str, Any]  # the parsed nominal design file
    fields: tuple[FieldTolerance, ...]
    loop: tuple[LoopTolerance, ...]
    extra_latency_probability: float
    source: str | None = None

    @property
    def names(self) -> list[str]:
        """Every drawn parameter, in the order of a point's coordinates."""
        out = [f.path for f in self.fields]
        for lt in self.loop:
            out += [f"loop.{lt.name}[{i}]" for i in range(lt.count)]
        if self.extra_latency_probability > 0.0:
            out.append("loop.extra_latency")
        return out

    @property
    def dimension(self) -> int:
        return len(self.names)

    def draw(self, u: np.ndarray) -> Draw:
        """The parameters at the point ``u`` (shape ``(dimension,)``, in ``[0, 1)``)."""
        u = np.asarray(u, dtype=float)
        if u.shape != (self.dimension,):
            raise ToleranceError("point", u.shape, f"expected ({self.dimension},) coordinates")
        values = {
            f.path: f.distribution.draw(f.nominal, float(x))
            for f, x in zip(self.fields, u[: len(self.fields)], strict=True)
        }
        k = len(self.fields)
        loop: dict[str, np.ndarray] = {}
        for lt in self.loop:
            loop[lt.name] = np.array(
                [lt.distribution.draw(0.0, float(x)) for x in u[k : k + lt.count]]
            )
            k += lt.count
        extra = int(u[k] < self.extra_latency_probability) if self.extra_latency_probability else 0
        return Draw(values, loop, extra)

    def nominal_draw(self) -> Draw:
        """The unperturbed parameters (every field nominal, no loop error)."""
        return Draw(
            {f.path: f.nominal for f in self.fields},
            {lt.name: np.zeros(lt.count) for lt in self.loop},
            0,
        )

    def design(self, draw: Draw) -> Design:
        """The perturbed design, read and checked by the design reader (a
        :class:`~psm.errors.DesignError` if it breaks a rule: a singular geometry)."""
        data = copy.deepcopy(self.design_data)
        for f in self.fields:
            _set(data, f.keys, draw.fields[f.path])
        return design_from_dict(data, source=f"{self.source or 'tolerances'} sample")


@dataclass(frozen=True)
class Draw:
    """One sample's parameters: the design fields (SI, by path), the loop errors and the
    extra latency [samples]."""

    fields: dict[str, float]
    loop: dict[str, np.ndarray]
    extra_latency: int

    def loop_error(self, name: str, count: int) -> np.ndarray:
        return self.loop.get(name, np.zeros(count))

    def row(self) -> dict[str, float]:
        """Every parameter by name, as a table row."""
        out: dict[str, float] = dict(self.fields)
        for name, v in self.loop.items():
            out.update({f"loop.{name}[{i}]": float(x) for i, x in enumerate(v)})
        out["loop.extra_latency"] = float(self.extra_latency)
        return out


# --------------------------------------------------------------------------------------
# reading


def _si(value: Any, path: str) -> float:
    """A design-file number in SI: a number, or ``"<number> <unit>"`` of any known unit."""
    if isinstance(value, bool):
        raise ToleranceError(path, value, "is not a numeric field of the design")
    if isinstance(value, int | float):
        return float(value)
    if isinstance(value, str):
        parts = value.strip().split(None, 1)
        try:
            number = float(parts[0])
        except (ValueError, IndexError):
            raise ToleranceError(path, value, "is not a numeric field of the design") from None
        unit = parts[1].replace(" ", "") if len(parts) > 1 else ""
        for table in UNITS.values():
            if unit in table:
                return number * table[unit]
        raise ToleranceError(path, value, f"unknown unit {unit!r}")
    raise ToleranceError(path, value, "is not a numeric field of the design")


def _numeric_paths(node: Any, prefix: str) -> list[str]:
    """Every numeric field's dotted path under ``node`` (for suggestions)."""
    out: list[str] = []
    if isinstance(node, dict):
        for k, v in node.items():
            out += _numeric_paths(v, f"{prefix}.{k}" if prefix else k)
    elif isinstance(node, list):
        for i, v in enumerate(node):
            tag = v.get("name", i) if isinstance(v, dict) else i
            out += _numeric_paths(v, f"{prefix}[{tag}]")
    elif isinstance(node, int | float | str) and not isinstance(node, bool):
        out.append(prefix)
    return out


def _unknown(data: dict[str, Any], path: str, what: str) -> ToleranceError:
    close = difflib.get_close_matches(path, _numeric_paths(data, ""), n=1, cutoff=0.6)
    hint = f"; did you mean '{close[0]}'?" if close else ""
    return ToleranceError(path, None, f"{what} of the design{hint}")


def resolve(data: dict[str, Any], path: str) -> tuple[tuple[str | int, ...], Any]:
    """The keys into the parsed design tables of ``path`` and the value there; an unknown
    path raises :class:`~psm.errors.ToleranceError` with the closest existing one."""
    node: Any = data
    keys: list[str | int] = []
    for part in path.split("."):
        m = _INDEX.match(part)
        if m is None or not isinstance(node, dict) or m.group(1) not in node:
            raise _unknown(data, path, "no such field")
        node = node[m.group(1)]
        keys.append(m.group(1))
        if m.group(2) is None:
            continue
        idx = m.group(2)
        if not isinstance(node, list):
            raise _unknown(data, path, "not an array")
        if idx.isdigit():
            i = int(idx)
        else:
            names = [v.get("name") if isinstance(v, dict) else None for v in node]
            if idx not in names:
                raise _unknown(data, path, f"no entry named {idx!r}")
            i = names.index(idx)
        if i >= len(node):
            raise _unknown(data, path, f"index {i} beyond the {len(node)} entries")
        node = node[i]
        keys.append(i)
    if isinstance(node, dict | list):
        raise _unknown(data, path, "a table, not a number")
    return tuple(keys), node


def _set(data: Any, keys: tuple[str | int, ...], value: float) -> None:
    node = data
    for k in keys[:-1]:
        node = node[k]
    node[keys[-1]] = value


def _distribution(t: dict[str, Any], path: str, *, relative_default: bool) -> Distribution:
    allowed = {"distribution", "sd", "half_width", "relative", "truncate", "path", "reason"}
    extra = sorted(set(t) - allowed)
    if extra:
        close = difflib.get_close_matches(extra[0], sorted(allowed), n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ToleranceError(f"{path}.{extra[0]}", t[extra[0]], f"unknown key{hint}")
    kind = t.get("distribution")
    if kind not in DISTRIBUTIONS:
        raise ToleranceError(f"{path}.distribution", kind, f"must be one of {DISTRIBUTIONS}")
    key = "sd" if kind == "normal" else "half_width"
    other = "half_width" if kind == "normal" else "sd"
    if other in t:
        raise ToleranceError(f"{path}.{other}", t[other], f"a {kind} tolerance takes '{key}'")
    if key not in t:
        raise ToleranceError(f"{path}.{key}", None, f"a {kind} tolerance needs '{key}'")
    width = _si(t[key], f"{path}.{key}")
    if not (np.isfinite(width) and width > 0.0):
        raise ToleranceError(f"{path}.{key}", t[key], "must be positive and finite")
    relative = t.get("relative", relative_default)
    if not isinstance(relative, bool):
        raise ToleranceError(f"{path}.relative", relative, "expected true or false")
    truncate = t.get("truncate", DEFAULT_TRUNCATE)
    if kind == "uniform" and "truncate" in t:
        raise ToleranceError(f"{path}.truncate", truncate, "a uniform tolerance is bounded")
    if isinstance(truncate, bool) or not isinstance(truncate, int | float) or not truncate > 0:
        raise ToleranceError(f"{path}.truncate", truncate, "must be a positive number of sd")
    return Distribution(kind, width, relative, float(truncate))


def _field(data: dict[str, Any], t: Any, i: int) -> FieldTolerance:
    where = f"field[{i}]"
    if not isinstance(t, dict) or not isinstance(t.get("path"), str):
        raise ToleranceError(f"{where}.path", None, "every [[field]] needs a path (a string)")
    path = t["path"]
    keys, raw = resolve(data, path)
    nominal = _si(raw, path)
    dist = _distribution(t, path, relative_default=False)
    last = str(keys[-1] if isinstance(keys[-1], str) else keys[-2])
    lo = nominal - dist.reach(nominal)
    if last in POSITIVE and lo <= 0.0:
        raise ToleranceError(
            path,
            nominal,
            f"the {dist.kind} tolerance can draw {lo:.4g}: {last} must stay positive "
            "(narrow it, or truncate the normal at fewer sd)",
        )
    if last in NON_NEGATIVE and lo < 0.0:
        raise ToleranceError(
            path, nominal, f"the {dist.kind} tolerance can draw {lo:.4g}: {last} must be >= 0"
        )
    return FieldTolerance(path, keys, nominal, dist)


def _loop(t: Any) -> tuple[tuple[LoopTolerance, ...], float]:
    if t is None:
        return (), 0.0
    if not isinstance(t, dict):
        raise ToleranceError("loop", t, "expected a table")
    out = []
    p = t.get("extra_latency_probability", 0.0)
    for name, v in t.items():
        if name == "extra_latency_probability":
            continue
        if name not in LOOP_ERRORS:
            known = [*LOOP_ERRORS, "extra_latency_probability"]
            close = difflib.get_close_matches(name, known, n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise ToleranceError(f"loop.{name}", v, f"unknown loop error{hint}")
        if not isinstance(v, dict):
            raise ToleranceError(f"loop.{name}", v, "expected a table with a distribution")
        if v.get("relative"):
            raise ToleranceError(
                f"loop.{name}.relative", True, "loop errors are absolute (already fractions)"
            )
        out.append(
            LoopTolerance(
                name, LOOP_ERRORS[name][0], _distribution(v, f"loop.{name}", relative_default=False)
            )
        )
    if isinstance(p, bool) or not isinstance(p, int | float) or not 0.0 <= p <= 1.0:
        raise ToleranceError("loop.extra_latency_probability", p, "must be in [0, 1]")
    gain = [lt for lt in out if lt.name != "accelerometer_misalignment"]
    for lt in gain:
        if lt.distribution.reach(0.0) >= 1.0:
            raise ToleranceError(
                f"loop.{lt.name}", lt.distribution.width, "can draw a gain of zero or less"
            )
    return tuple(out), float(p)


def tolerances_from_dict(
    data: dict[str, Any], design_data: dict[str, Any], source: str | None = None
) -> Tolerances:
    """Check and build the tolerances of ``data`` (a parsed tolerance file) on the parsed
    design file ``design_data`` (which must itself be a valid design)."""
    design_from_dict(design_data)
    unknown = sorted(set(data) - {"tolerances", "field", "loop"})
    if unknown:
        close = difflib.get_close_matches(unknown[0], ["tolerances", "field", "loop"], n=1)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ToleranceError(unknown[0], data[unknown[0]], f"unknown table{hint}")
    rows = data.get("field", [])
    if not isinstance(rows, list):
        raise ToleranceError("field", rows, "expected an array of tables [[field]]")
    fields = tuple(_field(design_data, t, i) for i, t in enumerate(rows))
    paths = [f.path for f in fields]
    dup = sorted({p for p in paths if paths.count(p) > 1})
    if dup:
        raise ToleranceError(dup[0], None, "a field has at most one tolerance")
    loop, p = _loop(data.get("loop"))
    tol = Tolerances(design_data, fields, loop, p, source)
    if tol.dimension == 0:
        raise ToleranceError("tolerance file", source, "states no tolerance")
    return tol


def load_tolerances(path: str | Path, design_path: str | Path) -> Tolerances:
    """Read and check a tolerance file for the design file ``design_path``."""
    return loads_tolerances(
        _read(path, "tolerance file"), _read(design_path, "design file"), source=str(path)
    )


def loads_tolerances(text: str, design_text: str, source: str | None = None) -> Tolerances:
    """Read and check tolerances from TOML text, for the design of ``design_text``."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ToleranceError(
            "tolerance file", source or "<text>", f"not valid TOML: {exc}"
        ) from None
    try:
        design_data = tomllib.loads(design_text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError("design file", "<text>", f"is not valid TOML: {exc}") from None
    return tolerances_from_dict(data, design_data, source)


def _read(path: str | Path, what: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise ToleranceError(what, str(path), f"cannot be read: {exc.strerror}") from None


SHIPPED_TOLERANCES = ("reference", "mirror")


def shipped_tolerances_text(name: str) -> str:
    """TOML text of a tolerance file shipped with psm (``psm/designs/<name>-tolerances.toml``)."""
    from importlib import resources

    if name not in SHIPPED_TOLERANCES:
        raise ToleranceError(
            "tolerances", name, f"none shipped by that name ({SHIPPED_TOLERANCES})"
        )
    return (resources.files("psm") / "designs" / f"{name}-tolerances.toml").read_text(
        encoding="utf-8"
    )
