"""Two URDF texts compared by structure and by number, not by bytes.

A generated URDF (:mod:`psm.urdf`) writes every number as the shortest text that reads
back as the same double, so the file carries the design exactly. Those doubles come out of
libm (``sin``, ``cos``, ``atan2``) and a few dozen products and sums; a libm or a numpy
build on another CPU may return a result one unit in the last place (ulp) away, and the
text then differs in its last digit although nothing in the design changed. Rounding in
the writer would not cure it: a value one ulp either side of a rounding boundary still
flips a written digit, and rounding would put an error of the rounding's size into every
number both engines read (the round-off-level gates, e.g. ``dynamics.exact_kinetic_energy``
at ~1e-14, compare the URDF path with the design path). So the writer keeps full
precision, and staleness is decided here:

- the structure must be identical: element tags in document order, attribute names, every
  non-numeric attribute value and text (names, joint types, links of each loop joint);
- every numeric token agrees within ``rtol`` of the magnitude of the quantity it belongs
  to: a vector or tensor's component is compared relative to the largest component of the
  same attribute or the same ``<inertia>`` element, since round-off in a rotated vector is
  relative to its norm, not to the component (a zero component may come out as 1e-17);
  positions and angles at least relative to 1 m and 1 rad (:data:`FLOOR`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from lxml import etree

#: Default relative tolerance of :func:`urdf_differences` [-]. Each written number is the
#: result of at most ~50 correctly rounded operations and libm calls (1 ulp each between
#: implementations) on the design's numbers, with condition numbers of order 10 (rotation
#: of a vector, atan2 of rotation-matrix entries, a leg frame from a normalized
#: difference): ~50 * 10 * 1.1e-16 ~ 6e-14. 1e-12 leaves a factor of ~20 and is six orders
#: below the smallest design change the kinetic-energy gate detects (1e-6 of a part).
RTOL = 1e-12


@dataclass(frozen=True)
class Difference:
    """One place where two URDF texts differ: an XPath-like location and what differs."""

    where: str
    what: str

    def __str__(self) -> str:
        return f"{self.where}: {self.what}"


def _root(text_or_path: str | Path) -> etree._Element:
    if isinstance(text_or_path, Path):
        return etree.parse(str(text_or_path)).getroot()
    return etree.fromstring(text_or_path.encode())


def _numbers(value: str) -> list[float] | None:
    """The whitespace-separated tokens of ``value`` as floats, or None if any is not one."""
    try:
        return [float(t) for t in value.split()]
    except ValueError:
        return None


def _where(el: etree._Element) -> str:
    parts = []
    node: etree._Element | None = el
    while node is not None:
        name = node.get("name") or node.get("link") or node.get("joint")
        parts.append(f"{node.tag}[{name}]" if name else str(node.tag))
        node = node.getparent()
    return "/".join(reversed(parts))


#: Least magnitude a position or angle is compared against: ``xyz`` 1 m (positions are
#: sums of lengths of the mechanism's size, ~0.1-10 m, so their round-off is relative to
#: that, not to a component that should be zero), ``rpy`` 1 rad (angles from atan2 of
#: unit-vector entries).
FLOOR = {"xyz": 1.0, "rpy": 1.0}


def _scale(el: etree._Element, attr: str, numbers: list[float]) -> float:
    """Magnitude a component is compared against: the largest component of its attribute,
    or of all six entries of an ``<inertia>`` element, at least :data:`FLOOR`."""
    if el.tag == "inertia":
        return max(abs(float(v)) for v in el.attrib.values())
    return max([FLOOR.get(attr, 0.0), *(abs(x) for x in numbers)])


def _compare_attr(
    a: etree._Element, b: etree._Element, attr: str, rtol: float, out: list[Difference]
) -> None:
    va, vb = str(a.get(attr)), str(b.get(attr))  # both present: checked by the caller
    na, nb = _numbers(va), _numbers(vb)
    if na is None or nb is None:
        if va != vb:
            out.append(Difference(f"{_where(a)}@{attr}", f"{va!r} != {vb!r}"))
        return
    if len(na) != len(nb):
        out.append(Difference(f"{_where(a)}@{attr}", f"{len(na)} numbers != {len(nb)}"))
        return
    scale = max(_scale(a, attr, na), _scale(b, attr, nb))
    for k, (x, y) in enumerate(zip(na, nb, strict=True)):
        if abs(x - y) > rtol * scale:
            out.append(
                Difference(
                    f"{_where(a)}@{attr}[{k}]",
                    f"{x!r} != {y!r} (|diff| {abs(x - y):.3g} > {rtol:g} of {scale:.3g})",
                )
            )


def urdf_differences(a: str | Path, b: str | Path, *, rtol: float = RTOL) -> list[Difference]:
    """Where URDF ``a`` and ``b`` differ in structure, or in a number beyond ``rtol`` of
    the magnitude of its quantity (module docstring). An empty list: the same design.

    ``a`` and ``b`` are texts or paths.
    """
    out: list[Difference] = []
    ea, eb = list(_root(a).iter()), list(_root(b).iter())
    for x, y in zip(ea, eb, strict=False):
        if x.tag != y.tag:
            out.append(Difference(_where(x), f"element <{x.tag}> != <{y.tag}>"))
            return out  # the documents are out of step from here on
        if set(x.attrib) != set(y.attrib):
            out.append(
                Difference(_where(x), f"attributes {sorted(x.attrib)} != {sorted(y.attrib)}")
            )
            continue
        if (x.text or "").strip() != (y.text or "").strip():
            out.append(Difference(_where(x), f"text {x.text!r} != {y.text!r}"))
        for attr in x.attrib:
            _compare_attr(x, y, str(attr), rtol, out)
    if len(ea) != len(eb):
        out.append(Difference("robot", f"{len(ea)} elements != {len(eb)}"))
    return out
