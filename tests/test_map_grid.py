"""The stability map through the grid sweep (psm.validation.map_grid): the sub-grid it
checks, its agreement with the claim's fast map on the reference design, and the part
failing when one side is moved beyond its tolerance (a margin, a verdict, a point not
computed), or not judged on a design without TOML text."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from perturb import overridden
from psm.validation import claims_map as cmap
from psm.validation import map_grid as mg
from psm.validation.context import Context
from psm.validation.gates import agreement_part


@pytest.fixture(scope="module")
def ctx(tmp_path_factory, reference):
    c = Context(design=reference, out_dir=tmp_path_factory.mktemp("map_grid"), quick=True,
                verbose=False)  # fmt: skip
    yield c
    c.close()


def _check(ctx):
    return mg.grid_check(ctx, cmap.stability_map_result(ctx).grid, cmap._past(ctx))


def _part(ctx, check):
    gate = ctx.gates["stability.map"]
    dev = {"grid_margin": check.margin, "grid_verdicts": check.verdicts}
    return agreement_part(gate, dev, check.detail)


def test_the_sub_grid_spans_the_map_and_its_values_are_the_maps(ctx):
    """3 x 3 of the quick 8 x 6 map, its corners among them; the grid's axes read back
    to the map's own factors and dampings, bit for bit (the same geomspace of the same
    floats)."""
    from psm.sweep.grid import grid_from_specs

    assert mg.checked_indices(ctx) == [(i, j) for i in (0, 4, 7) for j in (0, 2, 5)]
    fac, damp = mg.map_axes(ctx)
    m = cmap.stability_map_result(ctx).grid
    np.testing.assert_array_equal(fac, m.factors)
    np.testing.assert_array_equal(damp, m.dampings)
    import tomllib

    grid = grid_from_specs(tomllib.loads(mg.design_text(ctx)), list(mg.grid_specs(ctx)))
    np.testing.assert_array_equal(grid.axes[0].values, m.factors)
    np.testing.assert_array_equal(grid.axes[1].values, m.dampings)


def test_the_grid_path_agrees_with_the_map(ctx):
    """Every checked point computed; margins within the gate's 1e-7 (finite ones among
    them, so the part compares numbers, not only infinities), the same verdicts."""
    check = _check(ctx)
    assert all(p["status"] == "ok" for p in check.points) and len(check.points) == 9
    assert sum(p["map_margin_s"] > 0.0 for p in check.points) >= 2
    assert check.margin is not None and check.margin < 1e-7
    assert check.verdicts == 0.0
    assert _part(ctx, check)["status"] == "pass"


def _moved(ctx, i, j, **changes):
    need = mg.grid_point_need(ctx, i, j)
    row = dict(ctx.result(need))
    row.update(changes)
    return need, row


def test_the_part_fails_on_a_margin_off_by_more_than_its_tolerance(ctx):
    """The grid's margin at the lightest, least damped point (finite) times 1 + 1e-6:
    ten times the tolerance, the part fails; its deviation is that 1e-6."""
    need, row = _moved(ctx, 0, 0)
    row[mg.MARGIN_KEY] *= 1.0 + 1e-6
    with overridden(ctx, need, row):
        check = _check(ctx)
        assert check.margin == pytest.approx(1e-6, rel=1e-3)
        assert _part(ctx, check)["status"] == "fail"


def test_the_part_fails_on_a_margin_of_another_kind(ctx):
    """A finite margin where the map says stable for any delay: infinite deviation."""
    need, row = _moved(ctx, 7, 5)
    assert row[mg.MARGIN_KEY] == np.inf
    row[mg.MARGIN_KEY] = 0.5
    with overridden(ctx, need, row):
        check = _check(ctx)
        assert check.margin == np.inf and _part(ctx, check)["status"] == "fail"


def test_the_part_fails_on_a_flipped_verdict(ctx):
    """The grid's Nyquist verdict at the loop delay turned to unstable at one point."""
    need, row = _moved(ctx, 4, 2)
    assert row[mg.STABLE_KEY] == 1.0
    row[mg.STABLE_KEY] = 0.0
    with overridden(ctx, need, row):
        check = _check(ctx)
        assert check.verdicts == 1.0 and check.margin < 1e-7
        assert _part(ctx, check)["status"] == "fail"
        assert "different at 1 points" in check.detail


def test_a_point_not_computed_fails_the_part(ctx):
    """A grid row whose design was refused (its status a DesignError): both deviations
    count it, the detail names it."""
    need = mg.grid_point_need(ctx, 0, 2)
    row = {"plan": "grid", "sample": 2, "status": "DesignError", "error": "refused"}
    with overridden(ctx, need, row):
        check = _check(ctx)
        assert check.margin == np.inf and check.verdicts == 1.0
        assert "1 points not computed: DesignError" in check.detail
        assert _part(ctx, check)["status"] == "fail"


def test_a_design_derived_in_code_is_not_judged(ctx, reference, tmp_path):
    """A design changed in code keeps its origin's text, which no longer describes it:
    no grid Needs, the part's deviations None (not judged), the reason said."""
    derived = dataclasses.replace(reference, description="changed in code")
    other = Context(design=derived, out_dir=tmp_path, quick=True, verbose=False)
    try:
        assert mg.design_text(other) is None and mg.grid_needs(other) == []
        m = cmap.stability_map_result(ctx).grid
        check = mg.grid_check(other, m, lambda i, j, tau: False)
        assert check.margin is None and check.verdicts is None and "derived in code" in check.reason
        assert _part(other, check)["status"] == "not judged"
    finally:
        other.close()
