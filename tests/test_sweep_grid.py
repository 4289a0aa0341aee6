"""psm sweep --grid (psm.sweep.grid, psm.validation.sweep_grid): the grid points against
their spacing computed here, the designs they build, the same table in process and on a
local cluster, bad input, a failed point recorded, and the stability map of the claim
``stability.map`` reproduced through the grid (the design rebuilt at each point against
the map's bus-inertia shortcut)."""

from __future__ import annotations

import json
import tomllib

import numpy as np
import pytest

from psm.design.reader import shipped_design_text
from psm.errors import ToleranceError
from psm.sweep import specs
from psm.sweep.grid import grid_from_specs
from psm.validation import sweep_grid

DESIGN = shipped_design_text("reference")
DATA = tomllib.loads(DESIGN)

#: Round-off of one spacing formula against another: a few ulp of the value (linspace
#: ``lo + i step`` against ``lo + (hi - lo) i / (n - 1)``: one rounding each, 2 ulp).
LINEAR_RTOL = 4 * np.finfo(float).eps

#: geomspace goes through log10 and a power: the relative error is the log's round-off
#: times its magnitude (|log x| < 25 for x in 1e-10..1e10), 25 ulp, rounded up.
LOG_RTOL = 32 * np.finfo(float).eps


def test_grid_points_are_the_spacings_row_major():
    """Point k = (i, j), the first axis slowest; linear values lo + (hi - lo) i / (n - 1),
    log values lo (hi / lo)^(j / (n - 1)); the design built at each point has them."""
    grid = grid_from_specs(DATA, ["actuators.k_f=40000:60000:5", "parts.payload.mass=log:14:16:3"])
    assert grid.shape == (5, 3) and grid.size == 15 and grid.names == [
        "actuators.k_f", "parts.payload.mass"]  # fmt: skip
    for k in range(15):
        i, j = divmod(k, 3)
        assert grid.indices(k) == (i, j)
        want_k = 40000.0 + (60000.0 - 40000.0) * i / 4
        want_m = 14.0 * (16.0 / 14.0) ** (j / 2)
        d = grid.draw(k)
        np.testing.assert_allclose(d.fields["actuators.k_f"], want_k, rtol=LINEAR_RTOL)
        np.testing.assert_allclose(d.fields["parts.payload.mass"], want_m, rtol=LOG_RTOL)
        design = grid.design(d)
        assert design.actuators.k_f == d.fields["actuators.k_f"]  # the value set, as read
        assert design.parts.payload.mass == d.fields["parts.payload.mass"]
    # the ends exactly as given (numpy sets them)
    assert grid.draw(0).fields["actuators.k_f"] == 40000.0
    assert grid.draw(14).fields["parts.payload.mass"] == 16.0
    with pytest.raises(ToleranceError, match="must be in"):
        grid.indices(15)


def test_a_body_axis_scales_its_mass_and_inertia():
    """A body table takes factors: the design at factor 2 is the design with its bus
    scaled by psm.model.support.scaled_support (mass and inertia times 2, the rest
    untouched), to round-off of one product each."""
    from psm.design.reader import design_from_dict
    from psm.model.support import scaled_support

    grid = grid_from_specs(DATA, ["support_module.body=0.5:2:4"])
    assert grid.axes[0].factor
    design = grid.design(grid.draw(3))
    want = scaled_support(design_from_dict(DATA).support_module, mass=2.0).body
    got = design.support_module.body
    np.testing.assert_allclose(got.mass, want.mass, rtol=LINEAR_RTOL)
    np.testing.assert_allclose(got.inertia, want.inertia, rtol=LINEAR_RTOL, atol=0.0)
    np.testing.assert_array_equal(got.com, want.com)
    nominal = grid.design(grid.nominal_draw()).support_module.body
    assert nominal.mass == 9014.0  # the design as written: factor 1


@pytest.mark.parametrize(
    ("specs_", "match"),
    [
        (["parts.payload.mas=1:2:3"], "did you mean 'parts.payload.mass'"),
        (["actuators.k_f=40000:60000:1"], "at least 2 points"),
        (["actuators.k_f=60000:40000:3"], "LO must be below HI"),
        (["actuators.k_f=50000:50000:3"], "LO must be below HI"),
        (["actuators.k_f=40000:60000:2.5"], "whole number"),
        (["actuators.c_f=0:50:3"], "LO must be positive"),
        (["parts.payload.com[2]=log:-0.1:0.2:3"], "LO must be positive .a log axis"),
        (["actuators.k_f"], "expected FIELD=LO:HI:N"),
        (["actuators=1:2:3"], "a table; a grid sets a number, or scales a body"),
        (
            ["actuators.k_f=1:2:3", "actuators.c_f=1:2:3", "parts.payload.mass=1:2:3"],
            "at most 2 axes",
        ),
        (["actuators.k_f=1:2:3", "actuators.k_f=3:4:3"], "the same field on two axes"),
        (
            ["support_module.body=1:2:3", "support_module.body.mass=1:2:3"],
            "two axes set the same field",
        ),
        ([], "one or two --grid axes"),
    ],
)
def test_bad_grids_are_refused(specs_, match):
    with pytest.raises(ToleranceError, match=match):
        grid_from_specs(DATA, specs_)


@pytest.mark.parametrize(
    "extra",
    [["--samples", "4"], ["--tolerances", "t.toml"], ["--seed", "3"], ["--engine-samples", "1"]],
)
def test_cli_refuses_a_grid_with_random_sampling(tmp_path, capsys, extra):
    from psm.cli import main

    argv = ["sweep", "--grid", "actuators.k_f=40000:60000:3", *extra, "--out", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert f"{extra[0]} = " in err and "a grid sweep (--grid) sets its points itself" in err


def test_cli_refuses_neither_samples_nor_grid(tmp_path, capsys):
    from psm.cli import main

    assert main(["sweep", "--out", str(tmp_path)]) == 2
    assert "needs --samples N (random builds) or --grid" in capsys.readouterr().err


AXES = ("actuators.k_f=45000:55000:3",)


def _same_rows(a, b):
    """Indices and values exactly (the same integer and linspace arithmetic), every
    metric to round-off: one BLAS thread in every mode, the same code on the same machine
    (rtol 1e-12 leaves room for a library's own threads; tests/test_sweep.py)."""
    assert [r["sample"] for r in a] == [r["sample"] for r in b] == [0, 1, 2]
    for ra, rb in zip(a, b, strict=True):
        assert list(ra) == list(rb) and ra["status"] == rb["status"] == "ok"
        for name in ("grid[0]", "actuators.k_f", "status", "error", "plan"):
            assert ra[name] == rb[name], name
        num = [k for k, v in ra.items() if isinstance(v, float)]
        np.testing.assert_allclose([rb[k] for k in num], [ra[k] for k in num], rtol=1e-12)


def test_the_grid_table_is_the_same_on_a_two_worker_cluster():
    """Three points in process (one chunk) against a local cluster of two worker
    processes (chunks of one): the same rows, and the values the grid's spacing gives."""
    a = sweep_grid.run_grid_sweep(DESIGN, AXES, workers=0, chunk=3).rows
    b = sweep_grid.run_grid_sweep(DESIGN, AXES, workers=2, chunk=1).rows
    _same_rows(a, b)
    np.testing.assert_allclose([r["actuators.k_f"] for r in a], [45000.0, 50000.0, 55000.0],
                               rtol=LINEAR_RTOL)  # fmt: skip
    # k_f moves the metrics (the rows are the points', not one design's three times)
    assert len({round(r["flown.max_attenuation_db"], 6) for r in a}) == 3


def test_a_refused_point_is_recorded_and_written(tmp_path):
    """Payload ixx beyond iyy + izz (0.228 + 0.118 kg m^2) breaks the triangle inequality:
    that point's row says so, the other is computed, the summary counts it against every
    spec with no NaN, and every output is written."""
    import pyarrow.parquet as pq

    result = sweep_grid.run_grid_sweep(DESIGN, ["parts.payload.inertia.ixx=0.2:0.5:2"])
    ok, bad = result.rows
    assert ok["status"] == "ok" and ok["error"] == ""
    assert bad["status"] == "DesignError" and "triangle inequality" in bad["error"]
    summary = sweep_grid.write_grid_outputs(result, tmp_path)
    assert summary["failures"] == {"DesignError": 1}
    assert all(m["of"] == 2 and m["points"] <= 1 for m in summary["meeting"].values())
    assert summary["meeting"]["attenuation_50db"]["points"] == specs.verdicts(ok)[
        "attenuation_50db"]  # fmt: skip
    json.dumps(summary, allow_nan=False)  # raises on a NaN or an infinity
    table = pq.read_table(tmp_path / "samples.parquet").to_pylist()
    assert [r["status"] for r in table] == ["ok", "DesignError"]
    assert (tmp_path / "samples.csv").read_text().count("\n") == 3
    for name in ("grid_metrics.png", "report.md", "sweep.json"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert "failed points: 1" in (tmp_path / "report.md").read_text()


def test_a_failing_metric_is_the_points_outcome(monkeypatch):
    """A metric that raises on one point (here made to, on the middle k_f) is that
    point's status; the others are computed."""
    from psm.sweep import metrics as sm

    real = sm.sample_metrics

    def failing(design, draw, flown, **kw):
        if draw.fields["actuators.k_f"] == 50000.0:
            raise FloatingPointError("diverged")
        return real(design, draw, flown, **kw)

    monkeypatch.setattr(sm, "sample_metrics", failing)
    rows = sweep_grid.run_grid_sweep(DESIGN, AXES, workers=0).rows
    assert [r["status"] for r in rows] == ["ok", "FloatingPointError", "ok"]
    assert rows[1]["error"] == "diverged" and "flown.max_attenuation_db" not in rows[1]


def test_two_field_figures_are_written(tmp_path):
    """A 2 x 2 grid writes the heat maps and the stability map."""
    axes = ["actuators.k_f=45000:55000:2", "actuators.c_f=20:30:2"]
    result = sweep_grid.run_grid_sweep(DESIGN, axes)
    sweep_grid.write_grid_outputs(result, tmp_path)
    for name in ("grid_metrics.png", "grid_stability.png"):
        assert (tmp_path / name).stat().st_size > 0, name
    assert [(r["grid[0]"], r["grid[1]"]) for r in result.rows] == [(0, 0), (0, 1), (1, 0),
                                                                   (1, 1)]  # fmt: skip


# --------------------------------------------------------------------------------------
# the stability map as a grid

#: Loop delay [s] of the map check: the claim's quick map puts its boundary between 0.107
#: and 0.16 s on the lighter buses and low dampings, so at 0.13 s points fall on both
#: sides (the test asserts they do), none within 2 % of it: far beyond what the margins'
#: round-off (MARGIN_RTOL) could move across it.
MAP_DELAY = 0.13

#: Delay margins of the two paths: both refine every gain crossover on the exact loop
#: (the map by regula falsi to 1e-12 in log frequency, the sweep's margins by brentq to
#: 1e-10). A crossover off by 1e-10 in log frequency moves the phase there by the slope
#: times it, ~50 rad per unit near the lightly damped suspension
#: (tests/test_stability_map.py): 5e-9 rad, and the margin ``phase / w`` by that over
#: the phase margin plus 1e-10. 1e-7 (the stability.map gate's exactness tolerance)
#: holds for phase margins down to 0.05 rad; measured 3.0e-10.
MARGIN_RTOL = 1e-7


def test_the_stability_map_is_a_grid_sweep():
    """The claim stability.map's loop (the OSM case: the exact plant at (0, 0, 0) deg, its
    bus scaled by a factor, the fine damping, the paper's Appendix A gains for that
    damping) by psm.model.stability_map on the nominal plant with the bus's spatial
    inertia added into M_eb, against `psm sweep --grid support_module.body=... --grid
    actuators.c_f=... --grid-controller point`, which rebuilds the design at each point
    (its support module's bus, its damping, its controller) and runs sample_metrics: per
    point the Nyquist verdict at the loop delay, and the delay margin."""
    from psm.control import feedforward as ff
    from psm.design.reader import design_from_dict
    from psm.model import stability_map as smap
    from psm.model.dynamics import appendix_a_model
    from psm.model.inertia import part_inertia
    from psm.model.kinetic import exact_model_at
    from psm.model.rotations import rotation_base_from_platform
    from psm.validation.claims_map import MAP_FREQ_HZ

    text = DESIGN.replace("loop_delay = 0.02 ", f"loop_delay = {MAP_DELAY} ")
    assert text != DESIGN
    axes = ["support_module.body=log:0.0725:0.48:3", "actuators.c_f=log:23.2:111:3"]
    result = sweep_grid.run_grid_sweep(text, axes, controller="point")
    assert all(r["status"] == "ok" for r in result.rows)
    fac, damp = (np.array(a.values) for a in result.grid.axes)

    # the claim's map (psm.validation.claims_map._stability_map) on these points
    d = design_from_dict(tomllib.loads(text))
    aa = appendix_a_model(d, np.zeros(3))
    plant = exact_model_at(d, aa.pose).linear
    sm_ = d.support_module
    to_b = rotation_base_from_platform(sm_.mount_rpy).T
    body = part_inertia(sm_.body, to_b @ (np.zeros(3) - sm_.mount_position), to_b)

    def gains(c_f):
        return ff.gains(aa.linear.with_damping(c_f), "Appendix A")

    filt = ff.Filters.from_control(d.control)
    m = smap.stability_map(plant, body, fac, damp, gains, filt, np.geomspace(*MAP_FREQ_HZ))
    got_margin = np.array([r["flown.OSM.delay_margin_s"] for r in result.rows]).reshape(3, 3)
    got_stable = np.array([r["flown.OSM.stable"] for r in result.rows]).reshape(3, 3)
    want_stable = m.stable(MAP_DELAY)
    assert want_stable.any() and (~want_stable).any()  # the delay splits the grid
    np.testing.assert_array_equal(got_stable == 1.0, want_stable)
    finite = np.isfinite(m.delay_margin)
    np.testing.assert_array_equal(np.isfinite(got_margin), finite)
    np.testing.assert_allclose(got_margin[finite], m.delay_margin[finite], rtol=MARGIN_RTOL)
    assert np.all(np.abs(m.delay_margin[finite] / MAP_DELAY - 1.0) > 0.02)


# --------------------------------------------------------------------------------------
# an external scheduler

#: A 2 x 2 grid for the external cluster: four points, each its own task (--chunk 1).
CLUSTER_AXES = ("actuators.k_f=45000:55000:2", "actuators.c_f=20:30:2")


def _parquet_rows(folder):
    import pyarrow.parquet as pq

    return pq.read_table(folder / "samples.parquet").to_pylist()


def test_the_grid_through_an_external_scheduler_gives_the_in_process_rows(
    external_cluster, tmp_path, capsys
):
    """``psm sweep --grid ... --scheduler ADDRESS`` against ``dask scheduler`` + two ``dask
    worker`` processes (tests/cluster.py), chunks of one point, against ``--workers 0``:
    the same table (samples.parquet: exact floats), each row's index, grid indices, field
    values and status exactly, every metric to the round-off of _same_rows (a row
    depends on its index alone, one BLAS thread in every mode: psm.validation.sweep_grid,
    psm.validation.scheduler); the CSV has the same header and number of rows; sweep.json
    counts two workers and their own accounts (not the in-process one)."""
    from psm.cli import main

    address, _ = external_cluster
    grid = [a for spec in CLUSTER_AXES for a in ("--grid", spec)]
    here, there = tmp_path / "here", tmp_path / "there"
    base = ["sweep", *grid, "--grid-controller", "point", "--chunk", "1"]
    assert main([*base, "--workers", "0", "--out", str(here)]) == 0
    assert main([*base, "--scheduler", address, "--out", str(there)]) == 0
    capsys.readouterr()
    a, b = _parquet_rows(here), _parquet_rows(there)
    assert [r["sample"] for r in a] == [r["sample"] for r in b] == [0, 1, 2, 3]
    assert [(r["grid[0]"], r["grid[1]"]) for r in b] == [(0, 0), (0, 1), (1, 0), (1, 1)]
    for ra, rb in zip(a, b, strict=True):
        assert list(ra) == list(rb) and ra["status"] == rb["status"] == "ok"
        exact = [k for k, v in ra.items() if not isinstance(v, float)]
        assert {k: ra[k] for k in exact} == {k: rb[k] for k in exact}
        for name in CLUSTER_AXES:  # the grid's own values: the same linspace, exactly
            field = name.split("=")[0]
            assert ra[field] == rb[field], field
        num = [k for k, v in ra.items() if isinstance(v, float)]
        np.testing.assert_allclose([rb[k] for k in num], [ra[k] for k in num], rtol=1e-12)
    assert len({round(r["flown.max_attenuation_db"], 6) for r in a}) == 4  # four designs
    lines = [(f / "samples.csv").read_text().splitlines() for f in (here, there)]
    assert len(lines[0]) == len(lines[1]) == 5 and lines[0][0] == lines[1][0]
    cost = json.loads((there / "sweep.json").read_text())["cost"]
    assert cost["workers"] == 2  # ran on the cluster, not in this process:
    assert "in-process" not in cost["workers_detail"]
