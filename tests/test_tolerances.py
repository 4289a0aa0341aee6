"""The tolerance file (psm.design.tolerances): the shipped ones read, every bad input is
refused with a named error, and a draw maps the unit hypercube onto the stated
distributions."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest
from scipy import stats

from psm.design.reader import shipped_design_text
from psm.design.tolerances import (
    SHIPPED_TOLERANCES,
    loads_tolerances,
    resolve,
    shipped_tolerances_text,
)
from psm.errors import DesignError, ToleranceError

REFERENCE = shipped_design_text("reference")


def _tol(body: str):
    return loads_tolerances(body, REFERENCE, source="test")


def _field(path: str, rest: str) -> str:
    return f'[[field]]\npath = "{path}"\n{rest}\n'


@pytest.mark.parametrize("name", SHIPPED_TOLERANCES)
def test_shipped_tolerances_read(name):
    """The centre of the hypercube is the nominal design (every distribution is symmetric):
    a uniform draw is ``nominal + w (2 u - 1)``, exactly the nominal at u = 0.5; a normal
    one ``nominal + w z`` with scipy's truncated-normal median ``z``, zero to the round-off
    of its inversion (measured 0 at 3 sd, 2.8e-16 at 2 sd; bound 1e-14 of the width). No
    loop error, no extra latency (drawn below its probability of 0.1)."""
    tol = loads_tolerances(shipped_tolerances_text(name), shipped_design_text(name))
    assert tol.dimension == len(set(tol.names)) > 40
    drawn = tol.draw(np.full(tol.dimension, 0.5))
    assert drawn.fields.keys() == {f.path for f in tol.fields}
    for f in tol.fields:
        bound = 1e-14 * f.distribution.spread(f.nominal)
        assert drawn.fields[f.path] == pytest.approx(f.nominal, abs=bound), f.path
    assert tol.loop and drawn.loop.keys() == {lt.name for lt in tol.loop}
    for lt in tol.loop:
        bound = 1e-14 * lt.distribution.width
        np.testing.assert_allclose(drawn.loop[lt.name], 0.0, atol=bound, err_msg=lt.name)
    assert drawn.extra_latency == 0
    tol.design(drawn)  # and it reads


def _unreasoned(text: str) -> list[str]:
    """The tolerance lines of a tolerance file without a reason: a [[field]]'s width line
    (``sd`` or ``half_width``) with no comment on it, a [loop] entry with none on it or on
    the line above. A width or a loop entry the lines do not show (another TOML layout)
    is reported too, so the check cannot skip one."""
    data = tomllib.loads(text)
    lines = text.splitlines()
    out: list[str] = []
    widths = [ln for ln in lines if ln.startswith(("sd =", "half_width ="))]
    out += [ln for ln in widths if "#" not in ln]
    if len(widths) != len(data.get("field", [])):
        out.append(f"{len(data.get('field', []))} [[field]] but {len(widths)} width lines")
    seen: list[str] = []
    section = None
    for prev, ln in zip(["", *lines], lines, strict=False):
        if ln.startswith("["):
            section = ln.strip()
        elif section == "[loop]" and ln.strip() and not ln.lstrip().startswith("#"):
            seen.append(ln.split("=")[0].strip())
            if "#" not in ln and not prev.lstrip().startswith("#"):
                out.append(ln)
    if sorted(seen) != sorted(data.get("loop", {})):
        out.append(f"[loop] entries {sorted(data.get('loop', {}))}, lines of {sorted(seen)}")
    return out


def test_every_shipped_tolerance_has_a_reason():
    """Each [[field]] of the shipped files carries a comment on its width line, each [loop]
    entry one on the line above (or its own)."""
    for name in SHIPPED_TOLERANCES:
        text = shipped_tolerances_text(name)
        assert "[loop]" in text and _unreasoned(text) == [], name
        lines = text.splitlines()
        # the check fails when a reason goes: each [loop] entry's, and a width line's
        start = lines.index("[loop]")
        reasons = [i for i in range(start, len(lines)) if lines[i].startswith("#")]
        assert len(reasons) == len(tomllib.loads(text)["loop"]), name
        for i in reasons:
            entry = lines[i + 1]
            assert _unreasoned("\n".join(lines[:i] + lines[i + 1 :])) == [entry], entry
        w = next(i for i, ln in enumerate(lines) if ln.startswith(("sd =", "half_width =")))
        cut = [*lines[:w], lines[w].split("#")[0].rstrip(), *lines[w + 1 :]]
        assert _unreasoned("\n".join(cut)) == [cut[w]], name


def test_unknown_field_is_refused_with_a_suggestion():
    with pytest.raises(ToleranceError, match=r"did you mean 'parts.payload.mass'"):
        _tol(_field("parts.payload.mas", 'distribution = "normal"\nsd = 0.01'))
    with pytest.raises(ToleranceError, match=r"no entry named 'c9'"):
        _tol(_field("legs[c9].base_joint[0]", 'distribution = "uniform"\nhalf_width = 1e-5'))
    with pytest.raises(ToleranceError, match="a table, not a number"):
        _tol(_field("parts.payload", 'distribution = "normal"\nsd = 0.01'))


def test_bad_distributions_are_refused():
    with pytest.raises(ToleranceError, match="must be one of"):
        _tol(_field("actuators.k_f", 'distribution = "lognormal"\nsd = 0.1'))
    with pytest.raises(ToleranceError, match="takes 'sd'"):
        _tol(_field("actuators.k_f", 'distribution = "normal"\nhalf_width = 0.1'))
    with pytest.raises(ToleranceError, match="must be positive"):
        _tol(_field("actuators.k_f", 'distribution = "normal"\nsd = -1.0'))
    with pytest.raises(ToleranceError, match="did you mean 'relative'"):
        _tol(_field("actuators.k_f", 'distribution = "normal"\nsd = 0.1\nrelativ = true'))
    with pytest.raises(ToleranceError, match="did you mean 'force_constant'"):
        _tol('[loop]\nforce_constan = { distribution = "normal", sd = 0.01 }\n')
    with pytest.raises(ToleranceError, match="must be in"):
        _tol("[loop]\nextra_latency_probability = 1.5\n")


def test_a_distribution_that_can_draw_an_impossible_design_is_refused():
    # 0.9 kg with a relative sd of 40 % truncated at 3 sd reaches -0.18 kg
    with pytest.raises(ToleranceError, match="mass must stay positive"):
        _tol(
            _field("parts.coarse_lower.mass", 'distribution = "normal"\nsd = 0.4\nrelative = true')
        )
    # truncated at 2 sd it stays above 0.18 kg: accepted
    _tol(_field("parts.coarse_lower.mass",
                'distribution = "normal"\nsd = 0.4\nrelative = true\ntruncate = 2.0'))  # fmt: skip
    with pytest.raises(ToleranceError, match="loop_delay must be >= 0"):
        _tol(_field("control.loop_delay", 'distribution = "uniform"\nhalf_width = 0.03'))
    with pytest.raises(ToleranceError, match="gain of zero"):
        _tol('[loop]\nforce_constant = { distribution = "uniform", half_width = 1.0 }\n')


def test_a_draw_that_breaks_the_geometry_is_the_readers_error():
    """At u = 0 both tolerances put c1's base joint onto f6's (reference.toml: c1 at
    (0.176396, -0.035840), f6 at (-0.176141, -0.037071)): the design reader refuses the
    sample; the centre of the hypercube is the nominal design and reads."""
    tol = _tol(
        _field("legs[c1].base_joint[0]", 'distribution = "uniform"\nhalf_width = 0.352537')
        + _field("legs[c1].base_joint[1]", 'distribution = "uniform"\nhalf_width = 0.001231')
    )
    tol.design(tol.draw(np.array([0.5, 0.5])))
    with pytest.raises(DesignError, match="coincides with leg"):
        tol.design(tol.draw(np.array([0.0, 0.0])))


def test_unit_strings_and_named_entries_resolve():
    keys, raw = resolve(_data(), "actuators.coarse_stroke[0]")
    assert keys == ("actuators", "coarse_stroke", 0) and raw == "-12 mm"
    tol = _tol(_field("actuators.coarse_stroke[0]", 'distribution = "uniform"\nhalf_width = 1e-3'))
    assert tol.fields[0].nominal == pytest.approx(-12e-3, rel=1e-15)
    d = tol.design(tol.draw(np.array([1.0])))
    assert d.actuators.coarse_stroke[0] == pytest.approx(-11e-3, rel=1e-12)
    keys, _ = resolve(_data(), "support_module.array_joints[wing_right_twist].frequency")
    assert keys == ("support_module", "array_joints", 3, "frequency")


def _data():
    return tomllib.loads(REFERENCE)


def test_draws_follow_the_stated_distributions():
    """The inverse distribution function: the draw at u is the stated quantile (an
    independent formula: the normal's ppf rescaled to the truncation)."""
    tol = _tol(
        _field("parts.payload.mass", 'distribution = "normal"\nsd = 0.01\nrelative = true')
        + _field("actuators.k_f", 'distribution = "uniform"\nhalf_width = 0.05\nrelative = true')
    )
    m0 = 14.89
    for u in (0.01, 0.3, 0.5, 0.97):
        d = tol.draw(np.array([u, u]))
        a = stats.norm.cdf(-3.0)
        z = stats.norm.ppf(a + u * (1.0 - 2.0 * a))
        assert d.fields["parts.payload.mass"] == pytest.approx(m0 * (1 + 0.01 * z), rel=1e-12)
        assert d.fields["actuators.k_f"] == pytest.approx(5e4 * (1 + 0.05 * (2 * u - 1)), rel=1e-12)


def test_loop_errors_and_latency_are_drawn():
    tol = _tol(
        '[loop]\naccelerometer_gain = { distribution = "normal", sd = 0.01 }\n'
        "extra_latency_probability = 0.25\n"
    )
    assert tol.dimension == 7
    assert tol.draw(np.r_[np.full(6, 0.5), 0.2]).extra_latency == 1
    assert tol.draw(np.r_[np.full(6, 0.5), 0.3]).extra_latency == 0
    with pytest.raises(ToleranceError, match="coordinates"):
        tol.draw(np.zeros(3))


def test_an_empty_file_and_unknown_tables_are_refused():
    with pytest.raises(ToleranceError, match="states no tolerance"):
        _tol("")
    with pytest.raises(ToleranceError, match="did you mean 'field'"):
        _tol('[[fields]]\npath = "actuators.k_f"\n')
