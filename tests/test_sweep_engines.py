"""psm sweep's engine check (psm.validation.sweep_engines): a tiny sweep runs it end to end
in this process; its verdict fails when one engine's RMS is moved beyond the gate; the
picked sample is the worst of its metric; the flown controller is the nominal design's;
a failed run is the sample's outcome."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from psm.design.reader import shipped_design_text
from psm.design.tolerances import shipped_tolerances_text
from psm.errors import ToleranceError
from psm.validation import sweep_engines as se
from psm.validation import sweep_run
from psm.validation.gates import load_gates

DESIGN = shipped_design_text("reference")
TOLERANCES = shipped_tolerances_text("reference")
SAMPLES = 4
#: The quick validation's record (4 s at 1e-4 s) and its RMS window after settle_fraction.
QUICK_STEPS = 40_000


@pytest.fixture(scope="module")
def swept() -> sweep_run.SweepResult:
    """Four Sobol' samples of the reference tolerances, the engine check on the worst one
    (K = 1), quick records, in this process (about 30 CPU seconds)."""
    return sweep_run.run_sweep(
        DESIGN, TOLERANCES, samples=SAMPLES, sensitivity_budget=0, workers=0,
        checks=se.EngineCheck(1, quick=True),
    )  # fmt: skip


def test_engine_check_end_to_end(swept, tmp_path):
    """One sample checked in every engine, each run as long as a quick record, its
    prediction the row's own Parseval rejection, held to the engines within the gate,
    written into sweep.json, the table's checks column, the report and its figure."""
    from psm.validation.feedforward_mujoco import engines
    from psm.validation.sweep_report import write_outputs

    check = swept.engine_check
    assert check is not None and len(check["samples"]) == 1
    gates = load_gates()
    assert check["tolerance"] == gates[se.GATE].tolerance
    assert check["family_alpha"] == gates[se.GATE].param("family_alpha")
    assert check["comparisons"] == len(engines()) * 2 * 3
    s = check["samples"][0]
    assert s["engines"] == list(engines())
    for e in engines():
        for run in se.RUNS:
            m = s["measured"][e][run]
            assert m["status"] == "ok", m["error"]
            assert m["samples"] == QUICK_STEPS and m["dt"] == 1e-4
            assert m["window_s"] == pytest.approx(3.0, abs=1e-9)
            assert m["latency_s"] == 1e-4 and m["integrator"]
    row = next(r for r in swept.rows if r["sample"] == s["sample"])
    # the same function on the same plant and grid as the row: equal to round-off
    np.testing.assert_allclose(
        s["prediction"]["rejection_pct"],
        [row[f"flown.rejection_pct[{i}]"] for i in (1, 2, 3)],
        rtol=0.0, atol=1e-9,
    )  # fmt: skip
    assert s["passed"] and 0.0 < s["value"] <= 1.0
    # the engines ran the flown controller: their rejection is the flown prediction's, not
    # the redesigned one's (sample 1: 91-93 % flown against 99 % redesigned)
    flown = np.array([row[f"flown.rejection_pct[{i}]"] for i in (1, 2, 3)])
    redesigned = np.array([row[f"redesigned.rejection_pct[{i}]"] for i in (1, 2, 3)])
    for e, measured in s["measured_rejection_pct"].items():
        assert np.all(
            np.abs(np.array(measured) - flown) < np.abs(np.array(measured) - redesigned)
        ), e
    assert check["passed"]
    checked = [r["sample"] for r in swept.rows if r["checks"]]
    assert checked == [s["sample"]] and "pass" in row["checks"]
    summary = write_outputs(swept, tmp_path)
    on_disk = json.loads((tmp_path / "sweep.json").read_text())
    assert on_disk["engine_check"]["samples"][0]["sample"] == s["sample"]
    assert summary["engine_check"]["passed"] is True
    assert (tmp_path / "engine_check.png").stat().st_size > 10_000
    assert "### The engines on the worst samples" in (tmp_path / "report.md").read_text()
    import pyarrow.parquet as pq

    column = pq.read_table(tmp_path / "samples.parquet").column("checks").to_pylist()
    assert column == [r["checks"] for r in swept.rows]


def test_verdict_fails_beyond_the_gate(swept):
    """One engine's active RMS of one channel moved to just inside and just beyond the
    gate's k standard deviations from the prediction: the first passes, the second fails
    (the other values unchanged, all inside)."""
    check = swept.engine_check
    s = check["samples"][0]
    k, tol = check["k_sigma"], check["tolerance"]
    pred = s["prediction"]
    p, sd = pred["active"]["rms"][0], pred["active"]["spread"][0]
    assert s["value"] < 0.99  # every other comparison inside what is moved below
    for factor, passes in ((0.99, True), (1.01, False)):
        measured = copy.deepcopy(s["measured"])
        measured["pybullet"]["controlled"]["rms"][0] = p + factor * tol * k * sd
        verdict = se.judge(pred, measured, k, tol)
        assert verdict["passed"] is passes, (factor, verdict["value"])
        assert verdict["value"] == pytest.approx(factor * tol, rel=1e-9)
    unchanged = se.judge(pred, s["measured"], k, tol)
    assert unchanged["passed"] and unchanged["value"] == pytest.approx(s["value"], rel=1e-15)


def test_failed_run_is_the_samples_outcome(swept):
    """A run that raises is recorded with psm's error text and fails the sample's verdict;
    the check goes on."""
    s = swept.engine_check["samples"][0]
    ref = sweep_run.SampleRef(DESIGN, TOLERANCES, "tolerances", swept.plan, s["sample"])
    out = se.engine_run(ref, "no-such-engine", "passive", True, load_gates())
    assert out["status"] == "ValueError" and "no-such-engine" in out["error"]
    measured = copy.deepcopy(s["measured"])
    measured["pinocchio"]["passive"] = out
    verdict = se.judge(s["prediction"], measured, 3.0, 1.0)
    assert not verdict["passed"] and "no-such-engine" in verdict["error"]
    assert verdict["per_engine"]["pinocchio"]["value"] is None
    # the engines that ran are still judged, with the values of the whole check
    assert verdict["per_engine"]["pybullet"] == se.judge(
        s["prediction"], s["measured"], 3.0, 1.0)["per_engine"]["pybullet"]  # fmt: skip
    assert verdict["per_engine"]["pybullet"]["value"] is not None


def test_picked_sample_is_the_worst_of_its_metric(swept):
    """pick(), against numpy's ordering of the rows: with K = 1 the sample of the smallest
    flown attenuation (the first metric); with K = 3 every metric's worst among the
    picks, three distinct samples, and each named with its rank in that metric."""
    rows = swept.rows
    ok = [r for r in rows if r["status"] == "ok"]
    assert len(ok) == SAMPLES
    index = np.array([r["sample"] for r in ok])
    order = {}
    for metric, end, _spec in se.PICKS:
        v = np.array([r[metric] for r in ok], dtype=float)
        order[metric] = list(index[np.argsort(v if end == "min" else -v, kind="stable")])
    assert swept.engine_check["samples"][0]["sample"] == order["flown.max_attenuation_db"][0]
    assert [p.index for p in se.pick(rows, 1)] == [order["flown.max_attenuation_db"][0]]
    picks = se.pick(rows, 3)
    assert len({p.index for p in picks}) == len(picks) == 3
    assert {o[0] for o in order.values()} <= {p.index for p in picks}
    for p in picks:
        for metric, value in p.metrics.items():
            assert order[metric][p.ranks[metric] - 1] == p.index
            assert value == next(r[metric] for r in ok if r["sample"] == p.index)
    assert se.pick(rows, 0) == []
    failed = [{**r, "status": "DesignError"} for r in rows]
    assert se.pick(failed, 3) == []  # no computed sample, nothing picked


def test_nothing_checked_is_not_a_pass():
    """A sweep none of whose samples was computed checks nothing, and says so."""
    record = se.collect(None, [], load_gates(), True)  # type: ignore[arg-type]
    assert record["samples"] == [] and record["passed"] is False and record["note"]


def test_the_engines_run_the_flown_controller(swept):
    """The controller of the controlled runs is the nominal design's Appendix A gains with
    the sample's loop errors, not the gains Appendix A gives on the sample."""
    from psm.control import feedforward as ff
    from psm.model.dynamics import appendix_a_model
    from psm.sweep import metrics as sm

    s = swept.engine_check["samples"][0]
    ref = sweep_run.SampleRef(DESIGN, TOLERANCES, "tolerances", swept.plan, s["sample"])
    _tol, draw, design = se.sample_design(ref)
    _, flown = sweep_run.prepared(DESIGN, TOLERANCES, "tolerances")
    spec = se.flown_spec(design, draw, flown)
    errors = sm.LoopErrors.of(draw, design.disturbance.time_step)
    g = flown.gains[se.RPY]
    np.testing.assert_allclose(spec.gains.acc, errors.force @ g.acc @ errors.sensor, rtol=1e-15)
    assert spec.delay_steps == draw.extra_latency
    own = ff.gains(appendix_a_model(design, np.zeros(3)).linear)
    assert np.max(np.abs(own.acc - g.acc)) > 1e-6 * np.max(np.abs(g.acc))


def test_bad_engine_sample_counts_are_refused(tmp_path, capsys):
    from psm.cli import main

    for k in (-1, 1.5):
        with pytest.raises(ToleranceError, match="--engine-samples"):
            se.EngineCheck(k).check()  # type: ignore[arg-type]
    argv = ["sweep", "--samples", "2", "--engine-samples", "-2", "--out", str(tmp_path)]
    assert main(argv) == 2
    assert "--engine-samples = -2: must be a whole number >= 0" in capsys.readouterr().err


def test_the_check_is_the_same_on_a_local_cluster(swept):
    """A local cluster of one worker process: the tasks travel (the sample rebuilt on the
    worker from its plan and index) and give the same check (one BLAS thread in both
    modes; equal to round-off)."""
    other = sweep_run.run_sweep(
        DESIGN, TOLERANCES, samples=SAMPLES, sensitivity_budget=0, workers=1,
        checks=se.EngineCheck(1, quick=True),
    ).engine_check  # fmt: skip
    a, b = swept.engine_check["samples"][0], other["samples"][0]
    assert (a["sample"], a["engines"], a["why"]) == (b["sample"], b["engines"], b["why"])
    for e in a["engines"]:
        for run in se.RUNS:
            np.testing.assert_allclose(b["measured"][e][run]["rms"], a["measured"][e][run]["rms"],
                                       rtol=1e-12)  # fmt: skip
    for kind in ("passive", "active"):
        np.testing.assert_allclose(b["prediction"][kind]["rms"], a["prediction"][kind]["rms"],
                                   rtol=1e-12)  # fmt: skip
    assert b["value"] == pytest.approx(a["value"], rel=1e-9) and b["passed"] == a["passed"]
