"""psm sweep: determinism of the draws and the table, the unperturbed sample against the
validation's own claim path, a failing sample recorded as such, the yields' intervals
against the binomial formula, bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import stats

from psm.design.reader import shipped_design_text
from psm.design.tolerances import loads_tolerances, shipped_tolerances_text
from psm.errors import ToleranceError
from psm.paper import SUPPORT_CASES
from psm.sweep import metrics as sm
from psm.sweep import sampling
from psm.validation import sweep_run, sweep_stats

DESIGN = shipped_design_text("reference")
TOLERANCES = shipped_tolerances_text("reference")


@pytest.mark.parametrize("method", sampling.METHODS)
def test_points_depend_only_on_seed_and_index(method):
    """Any chunking of the indices gives the same points, bit for bit (the same integer
    arithmetic of the generator, whatever came before)."""
    whole = sampling.points(method, 7, 13, range(40))
    parts = np.vstack([sampling.points(method, 7, 13, range(a, min(40, a + 6)))
                       for a in range(0, 40, 6)])  # fmt: skip
    scattered = sampling.points(method, 7, 13, [39, 3, 17])
    np.testing.assert_array_equal(whole, parts)
    np.testing.assert_array_equal(scattered, whole[[39, 3, 17]])
    assert not np.array_equal(whole, sampling.points(method, 8, 13, range(40)))
    assert whole.min() >= 0.0 and whole.max() < 1.0


def test_sobol_points_are_scipys_sequence():
    """Fast-forwarded chunks are the scrambled sequence scipy draws in one go."""
    from scipy.stats import qmc

    ref = qmc.Sobol(5, scramble=True, seed=3).random(32)
    np.testing.assert_array_equal(sampling.points("sobol", 3, 5, range(8, 32)), ref[8:])


def test_bad_sample_counts_are_refused():
    for n in (0, -3):
        with pytest.raises(ToleranceError, match="at least one sample"):
            sampling.check_samples(n)
    with pytest.raises(ToleranceError, match="must be one of"):
        sampling.points("latin", 0, 3, [0])


def test_cli_refuses_zero_samples(tmp_path, capsys):
    from psm.cli import main

    assert main(["sweep", "--samples", "0", "--out", str(tmp_path)]) == 2
    assert "--samples = 0: a sweep needs at least one sample" in capsys.readouterr().err


@pytest.fixture(scope="module")
def prepared():
    return sweep_run.prepared(DESIGN, TOLERANCES, "test")


KW = {"samples": 2, "method": "sobol", "seed": 5, "sensitivity_budget": 0}


@pytest.fixture(scope="module")
def in_process_rows():
    """Two samples in this process, one chunk."""
    return sweep_run.run_sweep(DESIGN, TOLERANCES, chunk=2, workers=0, **KW).rows


def _same_rows(a, b, names):
    """The draws exactly, every metric to round-off: one BLAS thread in every mode, the
    same code on the same machine (rtol 1e-12 leaves room for a library's own threads)."""
    assert [r["sample"] for r in a] == [r["sample"] for r in b] == [0, 1]
    for ra, rb in zip(a, b, strict=True):
        assert ra.keys() == rb.keys() and ra["status"] == rb["status"] == "ok"
        for name in names:
            assert ra[name] == rb[name], name
        num = [k for k, v in ra.items() if isinstance(v, float)]
        np.testing.assert_allclose([rb[k] for k in num], [ra[k] for k in num], rtol=1e-12)


def test_the_table_is_the_same_for_any_chunking(prepared, in_process_rows):
    """In process, chunks of one against one chunk of both."""
    b = sweep_run.run_sweep(DESIGN, TOLERANCES, chunk=1, workers=0, **KW).rows
    _same_rows(in_process_rows, b, prepared[0].names)


def test_the_table_is_the_same_on_a_local_cluster(prepared, in_process_rows):
    """A local cluster of one worker process, chunks of one: the same rows."""
    b = sweep_run.run_sweep(DESIGN, TOLERANCES, chunk=1, workers=1, **KW).rows
    _same_rows(in_process_rows, b, prepared[0].names)


def test_the_table_is_the_same_through_an_external_scheduler(
    external_cluster, prepared, in_process_rows
):
    """``dask scheduler`` + two ``dask worker`` processes (tests/cluster.py), started as a
    user starts them, chunks of one (one sample per task; Dask places them, on one worker
    or both): the same rows as in process (sample i's draw depends on the seed and i
    alone)."""
    address, _ = external_cluster
    result = sweep_run.run_sweep(DESIGN, TOLERANCES, chunk=1, address=address, **KW)
    assert result.cost["workers"] == 2  # ran on the cluster, not in this process
    assert "in-process" not in result.cost["workers_detail"]
    _same_rows(in_process_rows, result.rows, prepared[0].names)


def test_a_failing_sample_is_recorded_not_raised():
    """A draw that puts c1's base joint onto f6's (test_tolerances): the row says so, and
    the summary counts it against every yield with no NaN anywhere."""
    text = (
        '[[field]]\npath = "legs[c1].base_joint[0]"\ndistribution = "uniform"\n'
        'half_width = 0.352537\n[[field]]\npath = "legs[c1].base_joint[1]"\n'
        'distribution = "uniform"\nhalf_width = 0.001231\n'
    )
    tol, flown = sweep_run.prepared(DESIGN, text, "bad")
    row = sweep_run.evaluate(tol, flown, tol.draw(np.array([0.0, 0.0])))
    assert row["status"] == "DesignError" and "coincides with leg" in row["error"]
    result = sweep_run.SweepResult(
        rows=[{"plan": "main", "sample": 0, **row}],
        sensitivity_rows=[], nominal=sweep_run.nominal_row(DESIGN, text, "bad"),
        plan=sweep_run.Plan("main", "mc", 0, 1), sensitivity=None, tolerances=tol, cost={},
    )  # fmt: skip
    summary = sweep_stats.summary(result)
    assert summary["failures"] == {"DesignError": 1}
    assert all(y["passes"] == 0 for y in summary["yields"].values())
    json.dumps(summary, allow_nan=False)  # raises on a NaN or an infinity


@pytest.mark.parametrize(("k", "n"), [(7, 20), (0, 10), (10, 10), (493, 1000)])
def test_yield_interval_is_the_exact_binomial_one(k, n):
    """Clopper-Pearson from the beta quantiles (the formula, not scipy's binomtest)."""
    y = sweep_stats.yield_ci(k, n)
    lo = 0.0 if k == 0 else stats.beta.ppf(0.025, k, n - k + 1)
    hi = 1.0 if k == n else stats.beta.ppf(0.975, k + 1, n - k)
    assert y["yield"] == k / n
    assert y["low"] == pytest.approx(lo, abs=1e-12)
    assert y["high"] == pytest.approx(hi, abs=1e-12)


def test_sensitivity_plan_follows_the_budget():
    assert sweep_run.sensitivity_plan(0, 10, 0) is None
    assert sweep_run.sensitivity_plan(100, 10, 0) == sweep_run.Plan("morris", "morris", 0, 9)
    p = sweep_run.sensitivity_plan(64 * 12 + 100, 10, 0)
    assert p is not None and p.kind == "saltelli" and p.size == 64


# --------------------------------------------------------------------------------------
# the sensitivity analysis on made-up rows whose drivers are known

TWO = (
    '[[field]]\npath = "actuators.k_f"\ndistribution = "normal"\nsd = 0.05\nrelative = true\n'
    '[[field]]\npath = "parts.payload.mass"\ndistribution = "uniform"\nhalf_width = 0.02\n'
    "relative = true\n"
)

#: Each ranked metric of the made-up rows: (coordinate it depends on, offset, slope). Two
#: depend on coordinate 0 only and two on coordinate 1 only, so a metric read from the
#: wrong column is ranked wrong.
SLOPES = {
    "flown.max_attenuation_db": (0, 40.0, 10.0),
    "flown.min_rejection_pct": (0, 90.0, 8.0),
    "flown.amplification_db": (1, 5.0, 3.0),
    "flown.min_delay_margin_s": (1, 0.1, 0.5),  # below MARGIN_CAP x 1 s: never capped
}


def _sensitivity(kind: str, size: int) -> dict:
    """sweep_stats.sensitivity of a plan of ``kind`` on :data:`TWO`, each row's metrics
    linear in one coordinate of its point (the plan's own points, as sweep_chunk draws
    them)."""
    tol = loads_tolerances(TWO, DESIGN)
    plan = sweep_run.Plan(kind, "morris" if kind == "morris" else "sobol", 3, size)
    x = sweep_run.plan_points(plan, tol.dimension, list(range(plan.row_count(tol.dimension))))
    rows = [{"status": "ok", "loop_delay_s": 1.0,
             **{m: a + b * float(u[j]) for m, (j, a, b) in SLOPES.items()}}
            for u in x]  # fmt: skip
    result = sweep_run.SweepResult(
        rows=[], sensitivity_rows=rows, nominal={}, plan=sweep_run.Plan("main", "mc", 0, 1),
        sensitivity=plan, tolerances=tol, cost={},
    )  # fmt: skip
    out = sweep_stats.sensitivity(result)
    assert out["evaluations"] == len(rows) == plan.row_count(2)
    for metric in sweep_stats.SENSITIVITY_METRICS:
        assert out["metrics"][metric]["filled_failures"] == 0
    return out


def test_morris_ranks_the_only_driver_first():
    """Morris on outputs ``a + b u_j``: every elementary effect of ``u_j`` is the slope
    ``b`` (a step of the 4-level grid, 2/3, divided by itself; the top level kept below
    1.0 by one ulp), so mu* is ``b`` to round-off; every effect of the other coordinate is
    the difference of two outputs computed from the same ``u_j``, so its mu* is zero (1e-12
    leaves room for round-off only)."""
    out = _sensitivity("morris", 6)
    assert out["method"] == "morris" and out["evaluations"] == 6 * 3
    names = loads_tolerances(TWO, DESIGN).names
    for metric, (j, _, b) in SLOPES.items():
        first, other = out["metrics"][metric]["ranking"]
        assert out["metrics"][metric]["score"] == "mu_star"
        assert first["parameter"] == names[j] and other["parameter"] == names[1 - j], metric
        assert first["score"] == pytest.approx(b, rel=1e-12), metric
        assert other["score"] == pytest.approx(0.0, abs=1e-12), metric


def test_sobol_ranks_the_only_driver_first():
    """Saltelli's design and SALib's Sobol' estimators (Jansen's total order) on outputs
    ``a + b u_j``: the total index of the other coordinate is a mean of squared differences
    of outputs computed from the same ``u_j`` (its column swapped only), zero to round-off
    (1e-12); that of ``u_j`` is 1 analytically (the output is a function of it alone), here
    estimated from 64 base points: the estimator's standard error with independent points
    is 0.15 (``sd((a - b)^2) / (2 var) / sqrt(64)`` for uniform ``a, b``), a scrambled
    Sobol' sequence's is smaller (3e-3 measured); 0.3 is two of the former. And both
    indices of ``u_j`` are the estimators' formulas on the design's rows (per base point:
    A, AB_0, AB_1, B; outputs centred as SALib does): Jansen's ``mean((f_A - f_AB)^2) /
    (2 var)`` and Saltelli's ``mean(f_B (f_AB - f_A)) / var``, to the round-off of means of
    64 terms (rel 1e-9)."""
    out = _sensitivity("saltelli", 64)
    assert out["method"] == "sobol" and out["evaluations"] == 64 * 4
    names = loads_tolerances(TWO, DESIGN).names
    plan = sweep_run.Plan("saltelli", "sobol", 3, 64)
    x = sweep_run.plan_points(plan, 2, list(range(64 * 4)))
    for metric, (j, a, b) in SLOPES.items():
        first, other = out["metrics"][metric]["ranking"]
        assert out["metrics"][metric]["score"] == "ST"
        assert first["parameter"] == names[j] and other["parameter"] == names[1 - j], metric
        assert first["score"] == pytest.approx(1.0, abs=0.3), metric
        assert first["S1"] == pytest.approx(1.0, abs=0.3), metric
        y = a + b * x[:, j]
        f = (y - y.mean()).reshape(64, 4)
        fa, fab, fb = f[:, 0], f[:, 1 + j], f[:, 3]
        var = np.var(np.r_[fa, fb])
        assert first["score"] == pytest.approx(0.5 * np.mean((fa - fab) ** 2) / var, rel=1e-9)
        assert first["S1"] == pytest.approx(np.mean(fb * (fab - fa)) / var, rel=1e-9)
        assert other["score"] == pytest.approx(0.0, abs=1e-12), metric
        assert other["S1"] == pytest.approx(0.0, abs=1e-12), metric


# --------------------------------------------------------------------------------------
# the unperturbed sample against the validation's claim path


@pytest.fixture(scope="module")
def ctx(tmp_path_factory, reference):
    from psm.validation.context import Context

    c = Context(design=reference, out_dir=tmp_path_factory.mktemp("sweep"), quick=True,
                verbose=False)  # fmt: skip
    yield c
    c.close()


@pytest.fixture(scope="module")
def nominal(prepared):
    tol, flown = prepared
    return tol.design(tol.nominal_draw()), flown


def test_unperturbed_attenuation_is_the_claims(ctx, nominal):
    """feedforward.max_attenuation and .amplification's ``exact`` source (the paper's
    controller on the exact plant, through psm.validation's loop with Pinocchio's pose
    case) against the sweep's metric of the unperturbed sample: round-off."""
    from psm.validation import claims_feedforward as cf
    from psm.validation.feedforward_loops import in_band

    design, flown = nominal
    att = cf.attenuation(ctx, (0.0, 0.0, 0.0))
    curve = att.curves["exact"]
    rpy = (0.0, 0.0, 0.0)
    plant = sm.exact_plant(design, rpy)
    row = sm.attenuation_metrics(plant, flown.gains[rpy], flown.filters, sm.NO_ERRORS)
    np.testing.assert_allclose(att.freq, sm.ATTENUATION_GRID, rtol=1e-15)
    # attenuation is a ratio of singular values of matrices solved from the same blocks
    # (the sweep batches them differently): round-off, a few ulps of values ~1e-3 apart
    # that cancel at the deepest point, ~1e-12 relative (measured here: equal)
    np.testing.assert_allclose(row["max_attenuation_db"], -curve.min(), rtol=1e-11)
    np.testing.assert_allclose(row["amplification_db"], curve[in_band(att.freq)].max(), rtol=1e-11)


def test_unperturbed_rejection_is_the_parseval_prediction(ctx, nominal):
    """feedforward.rms_prediction's Parseval RMS (claims_feedforward_time.predictions, on
    its 40 000-point grid) against the sweep's on the same grid (round-off) and on its own
    refined grid (sm.GRID_AGREEMENT_PCT)."""
    from psm.validation.claims_feedforward_time import predictions

    design, flown = nominal
    pred = predictions(ctx)
    rpy = (0.0, 0.0, 0.0)
    claimed = 100.0 * (1.0 - pred["active"][rpy].rms / pred["passive"][rpy].rms)
    plant = sm.exact_plant(design, rpy)
    g = flown.gains[rpy]
    fine = sm.rejection_pct(
        design, g, sm.NO_ERRORS, sm.passive_rms(plant, design, sm.PARSEVAL_GRID)
    )
    ours = sm.rejection_pct(design, g, sm.NO_ERRORS, sm.passive_rms(plant, design))
    fine_v = [fine[f"rejection_pct[{i}]"] for i in (1, 2, 3)]
    ours_v = [ours[f"rejection_pct[{i}]"] for i in (1, 2, 3)]
    np.testing.assert_allclose(fine_v, claimed, rtol=1e-10)
    np.testing.assert_allclose(ours_v, claimed, atol=sm.GRID_AGREEMENT_PCT)


@pytest.mark.parametrize("index", [0, 1, 2])
def test_sampled_rejection_on_the_sweep_grid(prepared, index):
    """Three Monte Carlo draws of the shipped tolerances (seed 0, the first three points):
    the rejection of the flown and of the redesigned controller, with the draw's loop
    errors, on the sweep's refined grid against the fine PARSEVAL_GRID, within
    sm.GRID_AGREEMENT_PCT (its comment says how it was measured)."""
    from psm.control import feedforward as ff

    tol, flown = prepared
    draw = tol.draw(sampling.points("mc", 0, tol.dimension, [index])[0])
    design = tol.design(draw)
    assert design.parts.payload.mass != flown.design.parts.payload.mass  # a perturbed build
    errors = sm.LoopErrors.of(draw, design.disturbance.time_step)
    rpy = (0.0, 0.0, 0.0)
    plant = sm.exact_plant(design, rpy)
    fine_passive = sm.passive_rms(plant, design, sm.PARSEVAL_GRID)
    ours_passive = sm.passive_rms(plant, design)
    assert ours_passive.freq.size * 10 < sm.PARSEVAL_GRID.size  # a coarser grid indeed
    for g in (flown.gains[rpy], ff.gains(plant, "exact")):
        fine = sm.rejection_pct(design, g, errors, fine_passive)
        ours = sm.rejection_pct(design, g, errors, ours_passive)
        keys = [f"rejection_pct[{i}]" for i in (1, 2, 3)]
        np.testing.assert_allclose([ours[k] for k in keys], [fine[k] for k in keys],
                                   atol=sm.GRID_AGREEMENT_PCT)  # fmt: skip


def test_shared_responses_are_the_feedforward_path(prepared):
    """A perturbed draw (Monte Carlo seed 0, point 1) with its loop errors: the sweep's
    shared solves (one full solve with nine right-hand sides, the push-through 3x3 loop,
    the controller's scalar terms, the attenuation's shared open loop) against
    psm.control.feedforward's own path (sampled_controller, closed_loop_wrench_response,
    active_transmissibility, g_p) on the sweep's grids. Both are exact for the same
    loop; they differ by the elimination order of well-posed solves: measured 5e-15
    relative on the rejection and bit-identical attenuation; rtol 1e-11 bounds round-off
    amplified by the ~1 % of the passive RMS the active one keeps."""
    from psm.control import feedforward as ff
    from psm.model import transmissibility as tr
    from psm.signals import jitter

    tol, flown = prepared
    draw = tol.draw(sampling.points("mc", 0, tol.dimension, [1])[0])
    design = tol.design(draw)
    errors = sm.LoopErrors.of(draw, design.disturbance.time_step)
    assert errors.extra_delay > 0.0 or not np.allclose(errors.sensor, np.eye(6))
    rpy = (0.0, 0.0, 0.0)
    plant = sm.exact_plant(design, rpy)
    passive = sm.passive_rms(plant, design)
    f = passive.freq
    t = sm.wrench_at_com(design)
    theta0, _ = tr.wrench_response(plant, f)
    ref_passive = jitter.predict_rms(f, jitter.output_psd(theta0 @ t, passive.psd), 1.0).rms
    np.testing.assert_allclose(passive.rms, ref_passive, rtol=1e-12)
    shared = sm.open_loop(plant)
    for g in (flown.gains[rpy], ff.gains(plant, "exact")):
        ctrl = ff.DiscreteFeedforward(g, design.control, design.disturbance.time_step)
        k = errors.apply(ff.sampled_controller(ctrl, f), f)
        theta, _ = ff.closed_loop_wrench_response(plant, k, f)
        active = jitter.predict_rms(f, jitter.output_psd(theta @ t, passive.psd), 1.0).rms
        ours = sm.rejection_pct(design, g, errors, passive)
        ref = 100.0 * (1.0 - active / ref_passive)
        np.testing.assert_allclose([ours[f"rejection_pct[{i}]"] for i in (1, 2, 3)], ref,
                                   rtol=1e-11)  # fmt: skip
        fa = sm.ATTENUATION_GRID
        ka = errors.apply(ff.k_we(g, flown.filters, fa), fa)
        ref_att = ff.attenuation_db(ff.active_transmissibility(plant, ka, fa), tr.g_p(plant, fa))
        _, att = sm.attenuation_curve(plant, g, flown.filters, errors, shared)
        np.testing.assert_allclose(att, ref_att, rtol=1e-12, atol=1e-12)


def test_unperturbed_stability_is_the_claims(ctx, nominal):
    """stability.cases and stability.delay_margin's ``exact`` source (the paper's loop on
    the exact plant of each case, psm.validation.stability_cases) against the sweep's:
    the same verdict, the same delay margin to the crossover search's refinement."""
    from psm.validation import stability_cases as sc

    design, flown = nominal
    for spec in SUPPORT_CASES:
        a = sc.analysis(ctx, sc.case(ctx, spec), "exact")
        plant = sm.exact_plant(design, (0.0, 0.0, 0.0), spec)
        stable, margin = sm.stability_metrics(plant, flown.case_gains[spec.name], flown.filters,
                                              sm.NO_ERRORS, design.control.loop_delay)  # fmt: skip
        assert stable == a.nyquist.stable, spec.name
        # brentq's xtol 1e-10 in log frequency on each crossover
        np.testing.assert_allclose(margin, a.delay_margin, rtol=1e-8)


def test_loop_errors_move_the_metrics(nominal):
    """A 1 % accelerometer gain error on every channel scales the feedforward's force by
    1.01, so 1 % of the disturbance is left where the nominal loop cancels it (66 dB, a
    residual of 5e-4): the largest attenuation is -20 log10(0.01 +- 5e-4), 39.6-40.4 dB.
    The metric reads the loop errors."""
    design, flown = nominal
    tol = loads_tolerances('[loop]\naccelerometer_gain = { distribution = "uniform", '
                           "half_width = 0.01 }\n", DESIGN)  # fmt: skip
    draw = tol.draw(np.ones(6) - 1e-12)
    plant = sm.exact_plant(design, (0.0, 0.0, 0.0))
    err = sm.LoopErrors.of(draw, design.disturbance.time_step)
    row = sm.attenuation_metrics(plant, flown.gains[(0.0, 0.0, 0.0)], flown.filters, err)
    assert row["max_attenuation_db"] == pytest.approx(40.0, abs=0.45)


def test_specs_read_the_rows_limits():
    """Each spec at its limit passes and just beyond fails; the delay margin is judged
    against the sample's own loop delay (a row needs no tolerance on it), and a case that
    is unstable fails whatever its margin."""
    from psm.sweep import specs

    row = {"status": "ok", "flown.max_attenuation_db": 50.0, "flown.amplification_db": 9.0,
           "loop_delay_s": 0.02}  # fmt: skip
    row.update({f"flown.rejection_pct[{i}]": 95.0 for i in (1, 2, 3)})
    for c in SUPPORT_CASES:
        row[f"flown.{c.name}.stable"] = 1.0
        row[f"flown.{c.name}.delay_margin_s"] = 0.04
    assert all(specs.verdicts(row).values())
    worse = {"flown.max_attenuation_db": 49.99, "flown.amplification_db": 9.01,
             "flown.rejection_pct[2]": 94.99, "flown.LSM.delay_margin_s": 0.0399}  # fmt: skip
    names = ["attenuation_50db", "amplification_9db", "rejection_95pct", "stable_with_margin"]
    for (key, value), name in zip(worse.items(), names, strict=True):
        v = specs.verdicts({**row, key: value})
        assert not v[name] and sum(v.values()) == 3, key
    assert not any(specs.verdicts({**row, "status": "DesignError"}).values())

    def margin_ok(r):
        return specs.verdicts(r)["stable_with_margin"]

    # the same 0.04 s margins against a loop delay just above half of them: too short
    assert not margin_ok({**row, "loop_delay_s": 0.02001})
    # a shorter loop delay passes shorter margins (twice 5 ms is 10 ms, exactly in binary)
    # and just above half of them fails: the limit moves with the row's own delay
    short = {**row, "loop_delay_s": 0.005}
    short.update({f"flown.{c.name}.delay_margin_s": 0.01 for c in SUPPORT_CASES})
    assert margin_ok(short) and not margin_ok({**short, "loop_delay_s": 0.00501})
    for c in SUPPORT_CASES:
        # an unstable case fails with a margin ten times the limit, or none (no crossover)
        for margin in (0.4, float("inf")):
            r = {**row, f"flown.{c.name}.delay_margin_s": margin}
            assert margin_ok(r), c.name
            assert not margin_ok({**r, f"flown.{c.name}.stable": 0.0}), c.name
        assert not margin_ok({**row, f"flown.{c.name}.delay_margin_s": 0.0399}), c.name


def test_psm_sweep_writes_its_outputs(tmp_path):
    """End to end in process on a two-tolerance file: the table (Parquet and CSV, one row
    per sample), sweep.json without NaN, a Morris ranking, the figures and the report."""
    import pyarrow.parquet as pq

    from psm.cli import main

    tol = tmp_path / "t.toml"
    tol.write_text(
        '[[field]]\npath = "actuators.k_f"\ndistribution = "normal"\nsd = 0.05\n'
        'relative = true\n[[field]]\npath = "parts.payload.mass"\ndistribution = "uniform"\n'
        "half_width = 0.02\nrelative = true\n"
    )
    out = tmp_path / "out"
    argv = ["sweep", "--tolerances", str(tol), "--samples", "2", "--method", "mc",
            "--sensitivity-samples", "6", "--engine-samples", "0", "--workers", "0",
            "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    table = pq.read_table(out / "samples.parquet").to_pylist()
    assert [r["sample"] for r in table] == [0, 1] and {r["status"] for r in table} == {"ok"}
    assert (out / "samples.csv").read_text().count("\n") == 3  # header and two rows
    summary = json.loads((out / "sweep.json").read_text())
    assert summary["sensitivity"]["method"] == "morris"
    assert summary["sensitivity"]["evaluations"] == 6  # 2 trajectories of D + 1 = 3
    ranked = summary["sensitivity"]["metrics"]["flown.max_attenuation_db"]["ranking"]
    # each parameter ranked once (which one leads is the ranks_the_only_driver tests')
    assert sorted(r["parameter"] for r in ranked) == ["actuators.k_f", "parts.payload.mass"]
    for name in ("metrics.png", "yield_convergence.png", "drivers.png",
                 "worst_transmissibility.png", "report.md"):  # fmt: skip
        assert (out / name).stat().st_size > 0, name
    assert "| largest attenuation at least 50 dB |" in (out / "report.md").read_text()
