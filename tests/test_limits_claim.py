"""controllers.limits: the controllers in every engine with the design's [control.limits]
against Parseval with the noise. The gate shown to fail when an engine or the prediction
is off; the noise shown to reach the engine's run as the linear noise loop predicts it;
the noise's stream named by the run's identity; a saturating force limit reported, not
judged."""

from __future__ import annotations

import dataclasses
from dataclasses import replace

import numpy as np
import pytest

from perturb import overridden, perturbed, result
from psm.control import noise as nz
from psm.design import reference_design
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.validation import claims_limits as clm
from psm.validation import feedforward_mujoco as fmj
from psm.validation import limited_runs as lr
from psm.validation import runs
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case, state_space


@pytest.fixture(scope="module")
def ctx(reference, tmp_path_factory):
    c = Context(design=reference, out_dir=tmp_path_factory.mktemp("clm"), quick=True,
                verbose=False)  # fmt: skip
    yield c
    c.close()


@pytest.fixture(scope="module")
def rpy(ctx):
    return lr.orientations(ctx)[0]


@pytest.fixture(scope="module")
def record(ctx):
    return clm.limits_claim(ctx)


def _entry(record, kind):
    row = next(iter(record.extra["per_orientation"].values()))
    return row[clm.NAMES[kind]]


def test_the_claim_judges_what_the_prediction_covers(record):
    """Pass with every engine; IFF and DVF judged in every engine, the three controllers
    with a feedforward not (their accelerometers' noise drifts over the record: all of
    its predicted power below 1/T), each with its noise share and no saturated step; DVF
    reads no noisy sensor (no relative-velocity sensor is stated), its noise share is
    zero."""
    assert record.status == "pass", record.detail
    assert record.values["analytic"] is None
    for e in fmj.engines():
        assert record.values[e] is not None and 0.0 < record.values[e] <= 1.0
    for kind in lr.KINDS:
        entry = _entry(record, kind)
        drifts = kind in ("paper", "ff_iff", "ff_damped")  # they read the accelerometers
        assert entry["predicted"]["resolved"] is (not drifts)
        for e in fmj.engines():
            assert entry[e]["saturated_steps"] == 0
            assert entry[e]["judged"].startswith("not judged" if drifts else "judged")
    assert _entry(record, "dvf")["predicted"]["noise_share"] == [0.0, 0.0, 0.0]
    assert min(_entry(record, "paper")["predicted"]["noise_share"]) > 0.99
    assert record.extra["comparisons"] == 3 * 2 * len(fmj.engines())


@pytest.mark.parametrize("engine", ["pinocchio", "pybullet", "mujoco"])
def test_the_gate_fails_when_an_engine_is_off(ctx, rpy, record, engine):
    """An engine whose RMS with the IFF and the limits were ten times what it is: the
    quick window's spread with the IFF is ~75 % (the support's lightly damped modes carry
    what IFF leaves) and the engines measure ~0.55 of the prediction, so ten times is
    (5.5 - 1) / 0.75 = 6 standard deviations (checked from the record: above 1.5 k),
    beyond the record's bound k (3.45 for 18 comparisons at family_alpha 0.01); that
    engine's value alone exceeds 1."""
    if engine not in fmj.engines():
        pytest.importorskip(engine)
    entry = _entry(record, "iff")
    p, sp = np.array(entry["predicted"]["rms"]), np.array(entry["predicted"]["spread"])
    k = record.extra["k_sigma"]
    assert np.max((10.0 * np.array(entry[engine]["rms"]) - p) / (sp * p)) > 1.5 * k
    need = lr.limited(ctx, engine, rpy, "iff")
    run = ctx.result(need)
    scaled = replace(run, history=replace(run.history, platform=10.0 * run.history.platform))
    with overridden(ctx, need, scaled):
        bad = clm.limits_claim(ctx)
    assert bad.status == "fail" and bad.gate_failed() and bad.values[engine] > 1.0
    assert all(bad.values[e] <= 1.0 for e in fmj.engines() if e != engine)


def test_the_gate_fails_when_the_prediction_is_off(ctx, rpy, record):
    """The DVF's prediction with the limits ten times too small (its stationary RMS and
    spread scaled, the relative spread kept ~75 %): every engine's measured RMS, ~0.55 of
    the true prediction, is then (0.55 - 0.1) / (0.1 * 0.75) = 6 standard deviations
    off, beyond k = 3.45."""
    pred = result(ctx, clm.predictions, (rpy,))
    p = pred["dvf"]
    moved = {**pred, "dvf": replace(p, total=replace(p.total, rms=0.1 * p.total.rms))}
    with perturbed(ctx, clm.predictions, (rpy,), moved):
        bad = clm.limits_claim(ctx)
    assert bad.status == "fail" and all(bad.values[e] > 1.0 for e in fmj.engines())


def test_the_noise_reaches_the_engine_as_the_noise_loop_predicts(ctx, rpy, record):
    """The paper's feedforward in Pinocchio's simulator, 0.5 s with the limits, and the
    same run with the noise's densities zeroed (the same lag and limit): their
    difference is the noise's response, which the linear noise loop of Pinocchio's
    linearization (psm.control.noise.noise_loop, whose spectrum the claim's prediction
    integrates) gives from the same draws of the run's stream. Bound: 2 % of the
    difference's RMS, the engine's departure from its linearization at this amplitude
    (the amplitude-dependent part, 1.6e-3 of the paper feedforward's active response,
    feedforward.rms_rejection_pct's N, here on a drift ~100x the wrench's response) with
    a margin of ten; a noise that did not reach the run, or reached it scaled by
    sqrt(2), is off by 100 % and 41 %. It does not tell a noise applied one step early
    or late (5e-4 to 8e-4 of the RMS, measured in review) from the right one: the
    bound is the engine's nonlinearity, not the timing. The difference is also about the
    predicted noise RMS from rest (psm.control.noise.from_rest_mean_square): within a factor 3, the
    scatter of one realization of a drift (measured 0.5-0.8 on the 4 s records)."""
    dt = ctx.design.disturbance.time_step
    n = round(0.5 / dt)
    spec = lr.spec(ctx, rpy, "paper")
    quiet = replace(spec, noise=(0.0,) * len(spec.noise))
    noisy, silent = spec.build(), quiet.build()
    h1 = runs.run_with_controller(ctx, "pinocchio", rpy, spec, n, "noisy", noisy)
    h0 = runs.run_with_controller(ctx, "pinocchio", rpy, quiet, n, "quiet", silent)
    assert noisy.saturated_steps == silent.saturated_steps == 0
    diff = h1.platform - h0.platform
    noisy.reset()
    draws = np.array([noisy.draw() for _ in range(n)])
    ss = state_space(ctx, pose_case(ctx, ctx.design, rpy))
    nl = nz.noise_loop(ss, noisy, noisy.density, dt)
    want = nz.simulate_noise(nl, draws)
    rms = np.sqrt(np.mean(diff**2, axis=0))
    err = np.sqrt(np.mean((diff - want) ** 2, axis=0))
    assert np.all(err <= 0.02 * rms), err / rms
    expected = np.sqrt(nz.from_rest_mean_square(nl, n, 0))
    assert np.all((rms / expected > 1 / 3) & (rms / expected < 3)), rms / expected


def test_the_noise_is_named_by_the_runs_identity(ctx, rpy, record):
    """The same limited run made again gives the same record, sample for sample (the
    stream restarts from the run's seed, whatever ran before); another orientation has
    its own stream (10 + its index), whose draws differ, and so does another design seed;
    the Need's key holds the limits (a design with another force limit names another
    run)."""
    again = lr._limited(ctx, "pinocchio", rpy, "iff")
    stored = ctx.result(lr.limited(ctx, "pinocchio", rpy, "iff"))
    np.testing.assert_array_equal(again.history.platform, stored.history.platform)
    assert (again.seed, again.stream) == (stored.seed, stored.stream) == lr.noise_stream(ctx, rpy)
    # the design's disturbance seed names the stream too: another seed, other draws
    reseeded = replace(ctx.design, disturbance=replace(ctx.design.disturbance, seed=7))
    c3 = Context(design=reseeded, out_dir=ctx.out_dir / "seed", quick=True, verbose=False)
    try:
        assert lr.noise_stream(c3, rpy)[0] != lr.noise_stream(ctx, rpy)[0]
        x, y = lr.spec(ctx, rpy, "iff").build(), lr.spec(c3, rpy, "iff").build()
        dx = np.array([x.draw() for _ in range(50)])
        dy = np.array([y.draw() for _ in range(50)])
        assert np.abs(dx - dy).max() > 0.1 * x.sd.max()
    finally:
        c3.close()
    other = TEST_ORIENTATIONS_DEG[1]
    a, b = lr.spec(ctx, rpy, "iff").build(), lr.spec(ctx, other, "iff").build()
    assert lr.noise_stream(ctx, other)[1] != lr.noise_stream(ctx, rpy)[1]
    da = np.array([a.draw() for _ in range(50)])
    db = np.array([b.draw() for _ in range(50)])
    assert np.abs(da - db).max() > 0.1 * a.sd.max()
    lim = ctx.design.control.limits
    control = replace(ctx.design.control, limits=replace(lim, force_limit=99.0))
    design = replace(ctx.design, control=control)
    c2 = Context(design=design, out_dir=ctx.out_dir / "other", quick=True, verbose=False)
    need = lr.limited(ctx, "pinocchio", rpy, "iff")
    assert need.key(c2.config) != need.key(ctx.config)


def test_a_saturating_limit_is_reported_not_judged(ctx, rpy, record, tmp_path):
    """A test design whose coils deliver at most 1 mN (the IFF's forces reach ~0.05 N
    on the reference's record): its limited run counts saturated steps, and that run in
    the record is reported as outside the linear prediction and left out of the judged
    comparisons (here: put in place of PyBullet's IFF run; the rest judged as before)."""
    lim = ctx.design.control.limits
    design = dataclasses.replace(reference_design(), control=dataclasses.replace(
        ctx.design.control, limits=dataclasses.replace(lim, force_limit=1e-3)))  # fmt: skip
    c2 = Context(design=design, out_dir=tmp_path, quick=True, verbose=False)
    run = lr._limited(c2, "pinocchio", rpy, "iff")
    c2.close()
    assert isinstance(run, lr.LimitedRun) and run.saturated and run.steps == 40000
    assert np.abs(run.history.fine_force).max() <= 1e-3 * (1 + 1e-12)
    need = lr.limited(ctx, "pybullet", rpy, "iff")
    with overridden(ctx, need, run):
        out = clm.limits_claim(ctx)
    v = _entry(out, "iff")["pybullet"]
    assert v["saturated_steps"] == run.saturated_steps and "z" not in v
    assert v["judged"].startswith("not judged") and "saturated" in v["judged"]
    assert out.extra["comparisons"] == record.extra["comparisons"] - 3
    assert "saturated steps" in out.detail and out.status == "pass"


def test_all_saturated_is_not_judged(ctx, rpy, record):
    """Every run saturated: nothing judged, the record says so (status not judged)."""
    with pytest.MonkeyPatch.context() as mp:
        real = lr.limited_run

        def saturated(c, e, o, k):
            r = real(c, e, o, k)
            return replace(r, saturated_steps=max(r.saturated_steps, 1))

        mp.setattr(lr, "limited_run", saturated)
        out = clm.limits_claim(ctx)
    assert out.status == "not judged" and not out.gate_failed()
    assert out.extra["comparisons"] == 0
