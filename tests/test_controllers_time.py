"""controllers.time_domain: the shipped leg controllers (IFF, DVF, the paper's feedforward
plus IFF, the feedforward for the damped strut) in every engine's time domain against
Parseval on the same discrete loop. The prediction's loop against psm.control.loop's
stepped loop of the same realization, the Schur response against the realization's own,
the gate shown to fail when an engine or the prediction is off, and an engine's error as
the record's failure."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from perturb import overridden, perturbed, result
from psm.control import ff_damped
from psm.control import loop as lp
from psm.signals import jitter
from psm.validation import claims_controllers_time as ctt
from psm.validation import controller_loops as cl
from psm.validation import feedforward_mujoco as fmj
from psm.validation import runs
from psm.validation.claims_transmissibility import pybullet_orientations
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case
from psm.validation.feedforward_loops import parseval_grid


@pytest.fixture(scope="module")
def ctx(reference, tmp_path_factory):
    c = Context(design=reference, out_dir=tmp_path_factory.mktemp("ctt"), quick=True,
                verbose=False)  # fmt: skip
    yield c
    c.close()


@pytest.fixture(scope="module")
def rpy(ctx):
    return pybullet_orientations(ctx)[0]


def test_the_engines_run_the_controllers_the_frequency_claims_close(ctx, rpy):
    """runs.leg_controller_spec builds its realizations from the designs of
    controller_loops.designs (the same functions on the same exact plant): equal
    matrices, the same floating-point operations."""
    d = cl.designs(ctx, rpy)
    exact = pose_case(ctx, ctx.design, rpy).exact
    dt = ctx.design.disturbance.time_step
    want = {
        "iff": d.iff.controller(exact, dt).realization(),
        "dvf": d.dvf.controller(dt).realization(),
        "ff_damped": d.ff_damped.realization(ctx.design.control, dt),
        "ff_iff": ff_damped.plain_sum(d.ff_gains, d.iff, exact).realization(ctx.design.control, dt),
    }
    for kind, r in want.items():
        got = runs.leg_controller_spec(ctx, rpy, kind).build().realization()
        for m in ("a", "b", "c", "d"):
            np.testing.assert_array_equal(getattr(got, m), getattr(r, m))
        assert got.inputs == r.inputs and got.dt == r.dt


@pytest.mark.parametrize("kind", ctt.KINDS)
def test_schur_response_is_the_realizations(ctx, rpy, kind):
    """psm.control.loop.schur_response against DiscreteStateSpace.frequency_response (a
    batched LU per frequency) over 0.1-5000 Hz: two backward-stable solves of the same
    system, the round-off of an 84-state solve times its condition (the integrators'
    poles at z = 1 are 6e-5 away at 0.1 Hz); 1e-9 of the response's peak over the band
    (as tests/test_ff_damped.py; the IFF's bilinear zero at z = -1 leaves no relative
    measure at the Nyquist frequency). Below 0.1 Hz, where the wrench has no power, the
    two part by up to 1e-7 at 1e-3 Hz (both ill-conditioned there). The loop whose
    response the claim takes is psm.control.loop.discrete_loop, whose recursion the
    engines meet sample by sample (tests/test_leg_measurements.py, tests/test_ff_damped.py);
    the claim itself then holds every engine's record to it."""
    r = runs.leg_controller_spec(ctx, rpy, kind).build().realization()
    f = np.geomspace(0.1, 5000.0, 300)
    want = r.frequency_response(f)
    got = lp.schur_response(r, f)
    peak = float(np.abs(want).max())
    err = float(np.abs(got - want).max())
    assert err <= 1e-9 * peak, err / peak


def _rms(ctx, rpy, h):
    f = parseval_grid()
    psd = runs.excitation(ctx, rpy).psd(f)
    g = jitter.output_psd(h @ cl.wrench_at_com(ctx.design), psd)
    return jitter.predict_rms(f, g, 1.0).rms


@pytest.mark.parametrize("kind", ["iff", "dvf"])
def test_the_sampled_approximation_meets_it_where_nothing_cancels(ctx, rpy, kind):
    """The feedforward claims' way (the continuous plant, the controller's sampled
    response) against the claim's stepped loop, each channel's Parseval RMS: for the
    damping controllers, which leave ~90 % of the response, they differ by the plant's
    discretization at the frequencies that carry the RMS, ~w dt / 2: with damping alone
    the RMS sits at the 4.3-8 Hz suspension modes, where w dt / 2 is 1.4e-3 to 2.5e-3
    at dt = 1e-4 s; 5e-3 leaves a factor 2 for the higher modes' smaller share. (For the
    feedforward for the damped strut, which cancels 99.8 %, that discretization of the
    passive response is 6 % of the active RMS: the reason the claim steps the loop.)"""
    f = parseval_grid()
    want = _rms(ctx, rpy, ctt.discrete_loop(ctx, rpy, kind))
    got = _rms(ctx, rpy, ctt.sampled_loop(ctx, rpy, kind, f).theta_w)
    rel = np.abs(got - want) / want
    assert np.all(rel < 5e-3), rel


@pytest.fixture(scope="module")
def record(ctx):
    return ctt.time_domain(ctx)


def test_the_claim_passes_with_every_engine(record):
    assert record.status == "pass", record.detail
    for e in fmj.engines():
        assert record.values[e] is not None and 0.0 < record.values[e] <= 1.0
    assert record.values["analytic"] is None
    names = set(next(iter(record.extra["per_orientation"].values())))
    assert names == {runs.LEG_CONTROLLERS[k] for k in ctt.KINDS}


@pytest.mark.parametrize("engine", ["pinocchio", "pybullet", "mujoco"])
def test_the_gate_fails_when_an_engine_is_off(ctx, rpy, record, engine):
    """An engine whose active RMS with the IFF were ten times what it is: the quick run's
    spread is ~75 % with the IFF (the support's lightly damped modes carry the response
    IFF leaves), so ten times (the measured RMS sits 0.6 standard deviations under the
    prediction) is ~6 standard deviations, beyond the 3.56 the gate allows; that engine's
    value alone exceeds the bound. (Five times would be 2.5: the gate sees a factor ~6
    here, as feedforward.rms_prediction's a factor ~2.5 on its 60-70 % spreads.)"""
    if engine not in fmj.engines():
        pytest.importorskip(engine)
    need = runs.controlled(ctx, engine, rpy, "iff")
    h = ctx.result(need)
    with overridden(ctx, need, replace(h, platform=10.0 * h.platform)):
        bad = ctt.time_domain(ctx)
    assert bad.status == "fail" and bad.gate_failed() and bad.values[engine] > 1.0
    assert all(bad.values[e] <= 1.0 for e in fmj.engines() if e != engine)


def test_the_gate_fails_when_the_prediction_is_off(ctx, rpy, record):
    """The prediction of the feedforward for the damped strut ten times too small: its
    spread (relative to it) is ~40 %, so every engine lies ~17 standard deviations off.
    (A prediction too large is seen only up to 1 / spread = 2.5 standard deviations,
    below the bound: the gate cannot see an engine's RMS far too low, as
    feedforward.rms_prediction cannot.)"""
    pred = result(ctx, ctt.predictions, (rpy,))
    p = pred["ff_damped"]
    moved = {**pred, "ff_damped": replace(p, rms=0.1 * p.rms)}
    with perturbed(ctx, ctt.predictions, (rpy,), moved):
        bad = ctt.time_domain(ctx)
    assert bad.status == "fail" and all(bad.values[e] > 1.0 for e in fmj.engines())


def test_an_engine_error_is_the_records_failure(ctx, rpy, record):
    """A run an engine stopped (runs.FailedRun, here PyBullet's fine leg at its stroke
    end): the record fails with the engine's text and that engine's value is null; the
    other engines keep theirs."""
    need = runs.controlled(ctx, "pybullet", rpy, "dvf")
    text = "StrokeEndError: pybullet: fine displacement 0.0021 m beyond the stroke 0.002 m"
    failed = runs.FailedRun("pybullet", "a test", text)
    with overridden(ctx, need, failed):
        bad = ctt.time_domain(ctx)
    data = bad.to_json()
    assert bad.status == "fail" and bad.gate_failed()
    assert text in bad.detail and data["values"]["pybullet"] is None
    assert data["values"]["pinocchio"] is not None


def test_the_report_shows_each_engines_rejection(ctx, record):
    """The report's controllers table gets each engine's smallest measured rejection
    from this record's JSON, for every leg controller it runs."""
    from psm.validation import claims_controllers as cc
    from psm.validation import report_controllers as rc

    rows = rc.rows([cc.transmissibility(ctx).to_json(), record.to_json()])
    last = {r[0]: r[-1] for r in rows}
    per = record.to_json()["extra"]["per_orientation"]
    for kind, name in runs.LEG_CONTROLLERS.items():
        for e in fmj.engines():
            want = min(min(row[name][e]["rejection"]) for row in per.values())
            assert f"{e} {want:.2f}" in last[name], (kind, last[name])
    assert set(runs.LEG_CONTROLLERS.values()) <= set(last)


@pytest.mark.parametrize("engine", ["pinocchio", "pybullet"])
def test_an_engine_stopping_a_run_gives_its_text(ctx, rpy, engine):
    """A DVF with its gain's sign turned (F = +c d_f': negative damping, the fine-leg
    modes grow at ~c / (2 m) per second) makes the run diverge: the engine stops it
    (PyBullet at a fine leg's stroke end, Pinocchio's simulator first at its closure
    bound as the legs race) and the run is a runs.FailedRun with the engine's own
    EngineError text (StrokeEndError is one), not a raised error."""
    runs.leg_controller_spec(ctx, rpy, "dvf")
    r = result(ctx, runs._leg_realization, (rpy, "dvf"))
    with perturbed(ctx, runs._leg_realization, (rpy, "dvf"), replace(r, d=-r.d)):
        out = runs._controlled(ctx, engine, rpy, "dvf", 1.0)
    assert isinstance(out, runs.FailedRun), type(out)
    assert out.engine == engine and out.error.startswith(("EngineError", "StrokeEndError"))
    assert f"{engine}:" in out.error, out.error
