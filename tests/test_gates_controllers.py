"""The controller claims (psm.validation.claims_controllers): the loops of
psm.validation.controller_loops against the controllers' own closed loops built another
way, and each agreement gate shown to fail when one side is perturbed beyond its
tolerance."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from perturb import perturbed, result
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.validation import claims_controllers as cc
from psm.validation import controller_loops as cl
from psm.validation import feedforward_loops as ffl
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case

RPY = TEST_ORIENTATIONS_DEG[0]


@pytest.fixture(scope="module")
def ctx(tmp_path_factory, reference):
    c = Context(design=reference, out_dir=tmp_path_factory.mktemp("ctl"), quick=True,
                verbose=False)  # fmt: skip
    yield c
    c.close()


def _close(got, want, rel):
    np.testing.assert_allclose(got, want, rtol=0, atol=rel * np.abs(want).max())


def test_the_loops_meet_each_controllers_own(ctx):
    """The feedforward's loop against Eq. 47-49 (ff.active_transmissibility, the
    feedforward claims' path) and the IFF's and DVF's against the state-space feedback of
    the sensed realization (psm.control.decentralized): two solves of a 26-state model,
    round-off ~cond * eps (1e-9 of the peak, as tests/test_decentralized.py)."""
    lp = cl.loops(ctx, RPY, "plot")
    old = ffl.loop(ctx, RPY)
    _close(lp.active["analytic"]["feedforward"].transmissibility,
           old.active["paper controller"], 1e-9)  # fmt: skip
    exact = pose_case(ctx, ctx.design, RPY).exact
    d = cl.designs(ctx, RPY)
    _close(lp.active["analytic"]["iff"].transmissibility, d.iff.transmissibility(exact, lp.freq),
           1e-9)  # fmt: skip
    _close(lp.active["analytic"]["dvf"].transmissibility, d.dvf.transmissibility(exact, lp.freq),
           1e-9)  # fmt: skip


def test_transmissibility_gate_fails_when_pinocchio_moves(ctx):
    rec = cc.transmissibility(ctx)
    assert rec.agreement["status"] == "pass", rec.agreement
    lp = result(ctx, cl.loops, (RPY, "plot"))
    pin = dict(lp.active["pinocchio"])
    c = pin["iff"]
    pin["iff"] = replace(c, theta_w=c.theta_w * (1 + 1e-6))  # 10x the bound
    moved = replace(lp, active={**lp.active, "pinocchio": pin})
    with perturbed(ctx, cl.loops, (RPY, "plot"), moved):
        bad = cc.transmissibility(ctx)
    assert bad.agreement["status"] == "fail" and bad.gate_failed()


def test_rms_rejection_gate_fails_when_pinocchio_moves(ctx):
    rec = cc.rms_rejection(ctx)
    assert rec.agreement["status"] == "pass", rec.agreement
    p = result(ctx, cc.parseval, (RPY,))
    pin = dict(p["pinocchio"])
    # an RMS 1e-5 relative larger moves an ~10 % rejection by ~9e-4 pp, 9x the tolerance
    pin["dvf"] = pin["dvf"] * (1 + 1e-5)
    with perturbed(ctx, cc.parseval, (RPY,), {**p, "pinocchio": pin}):
        bad = cc.rms_rejection(ctx)
    assert bad.agreement["status"] == "fail" and bad.gate_failed()


def test_passive_compliance_is_the_struts_at_low_frequency(ctx):
    """Far below the fine-leg modes the payload's relative rotation per torque is the
    struts' static compliance ``J_theta_f Z^-1 J_theta_f^T`` with each strut's impedance
    ``Z = K_f + s C_f``, passive, and ``Z (s + w_i)/(s + w_i + g)`` with IFF: the inertia
    the torque also accelerates adds ``(f / f_mode)^2`` relative, 5e-4 at 0.1 Hz against
    4.35 Hz; 2e-3 bounds it."""
    lp = cl.loops(ctx, RPY, "payload")
    exact = pose_case(ctx, ctx.design, RPY).exact
    d = cl.designs(ctx, RPY)
    s = 2j * np.pi * lp.freq[0]
    z = exact.k_f + s * exact.c_f
    jf = exact.j_theta_f
    for got, zz in (
        (lp.passive["analytic"].relative_theta[0], z),
        (lp.active["analytic"]["iff"].relative_theta[0],
         z * (s + d.iff.omega_i) / (s + d.iff.omega_i + d.iff.g)),
    ):  # fmt: skip
        _close(got, jf @ np.linalg.solve(zz, jf.T), 2e-3)


def test_compliance_gate_fails_when_pinocchio_moves(ctx):
    rec = cc.compliance(ctx)
    assert rec.agreement["status"] == "pass", rec.agreement
    lp = result(ctx, cl.loops, (RPY, "payload"))
    pin = dict(lp.active["pinocchio"])
    c = pin["dvf"]
    pin["dvf"] = replace(c, theta_w=c.theta_w * (1 + 1e-6))  # ~10x the bound
    moved = replace(lp, active={**lp.active, "pinocchio": pin})
    with perturbed(ctx, cl.loops, (RPY, "payload"), moved):
        bad = cc.compliance(ctx)
    assert bad.agreement["status"] == "fail" and bad.gate_failed()


def test_the_report_sets_the_controllers_side_by_side(ctx):
    """The report's table has one row per shipped controller, from the records' JSON."""
    from psm.validation import report_controllers as rc

    recs = [cc.transmissibility(ctx), cc.rms_rejection(ctx), cc.compliance(ctx)]
    claims = [r.to_json() for r in recs]
    rows = rc.rows(claims)
    assert [r[0] for r in rows] == list(cl.CONTROLLERS)
    want = recs[1].values["analytic"]["iff"]
    assert rows[1][5] == f"{want:.2f}"
    # the IFF's residual cut against the feedforward's, from the two mode residuals
    v = recs[0].values["analytic"]
    assert rows[1][4] == f"{v['feedforward']['mode_residual'] / v['iff']['mode_residual']:.2f}x"
    assert (
        len(rc.markdown(claims)) == 4 + len(cl.CONTROLLERS) + 1
    )  # title, blank, head, rule, blank
    assert rc.rows(claims[1:]) == []


def test_the_delay_margin_path_meets_stability_delay_margin(ctx):
    """The paper's feedforward through the Pade path against stability.delay_margin's
    crossover method (exact plant, LSM): 110.7 ms there. The Pade phase error at the
    5.4 Hz crossover and 0.11 s (w tau = 3.7) is ~4e-18 rad for order 12, the bisection's
    step 5 ms / 2^20 = 5 ns, the crossover method's own bisection ~1e-9 s: 1e-4 relative
    bounds them with room (the eigenvalues' round-off moves the crossing by less)."""
    from psm.validation import claims_controllers_stability as cs
    from psm.validation import stability_cases as sc

    c = next(x for x in sc.cases(ctx) if x.name == "LSM")
    want = sc.analysis(ctx, c, "exact").delay_margin
    got = cs.margin(ctx, "LSM", "feedforward")["delay_margin"]
    assert np.isfinite(want) and got == pytest.approx(want, rel=1e-4)


@pytest.mark.parametrize("name", ["feedforward + iff", "iff", "dvf"])
def test_a_controllers_loop_algebra_is_its_state_space_loop(ctx, name):
    """The ``K_b, K_d, K_u`` algebra of controller_loops (the sum of two controllers' K
    for "feedforward + iff") against the controller's continuous state space (the
    feedforward's and the IFF's realizations in parallel for the sum) closed around the
    sensed exact plant by StateSpace.feedback, the stability claim's path: two algebras of
    one loop, on the OSM case at (0, 0, 0) deg, whose plant and Appendix A gains are the
    loops'. Round-off of a ~110-state solve: 1e-9 of the passive peak."""
    from psm.model.sensors import sensed_realization
    from psm.model.transmissibility import singular_values
    from psm.validation import claims_controllers_stability as cs
    from psm.validation import stability_cases as sc

    c = sc.cases(ctx)[0]
    assert c.name == "OSM"
    loops = cl.loops(ctx, RPY, "plot")
    k = cs.controller(ctx, c, name)
    plant = cs._measured(sensed_realization(c.exact), cs.READS[name])
    loop = plant.feedback(k, "fine_force", "meas")
    theta = loop.frequency_response(loops.freq, "platform", "wrench")
    base = loop.frequency_response(loops.freq, "base", "wrench")
    got = theta @ np.linalg.inv(base)
    want = loops.active["analytic"][name].transmissibility
    scale = singular_values(loops.passive["analytic"].transmissibility)[:, 0].max()
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * scale)


def test_rolloff_reads_each_controllers_gain_above_the_lowpass_edge(ctx):
    """The roll-off measure (claims_controllers.rolloff: the largest gain above 1 kHz
    below the largest over 100-1000 Hz) against the controllers' forms, from their
    definitions, not from psm's numbers:

    - the paper's low-pass reference is its Chebyshev II: flat pass band, stop band
      equiripple at the design's lowpass_attenuation from the 1 kHz edge (0.01 dB: the
      grid's sampling of the ripple);
    - the DVF is a constant gain on the fine velocity (F = -c d_f', psm.control.dvf): 0 dB
      to round-off (1e-9 dB: the realization's D alone), short of the low-pass;
    - the ideal feedforward (the paper's gains with its filters removed: static gains on
      the base motion) is flat too, 0 dB on each measurement, short of it: the measure
      does not pass a controller whose filters were taken out;
    - the IFF drives each leg from its force sensor formed from the previous output and
      the sampled strut (F = -h (F_prev - K_f d - C_f d'), h = g / (s + omega_i),
      psm.control.iff): from the strut's motion h / (1 + h) = g / (s + a), a = omega_i +
      g, a first-order low-pass falling 20 log10(|j w1 + a| / |j w0 + a|) from 100 Hz
      (w0) to 1 kHz (w1), both on the grid. The realization departs from it by the
      bilinear warp at each end (20 log10(tan(w dt / 2) / (w dt / 2)), computed here:
      0.29 dB more fall at 1 kHz, 0.003 dB at 100 Hz) and the inner loop's one-step
      delay (|h| ~ 2e-3 at 1 kHz, 2e-2 at 100 Hz: 0.2 dB at most either way), short of
      the low-pass."""
    from psm.validation import runs

    roll = cc.rolloff(ctx)
    assert abs(roll["lowpass_db"] + ctx.design.control.lowpass_attenuation) < 0.01
    dvf = roll["controllers"]["dvf"]
    assert set(dvf["blocks_db"]) == {"fine_velocity"}
    assert abs(dvf["blocks_db"]["fine_velocity"]) < 1e-9 and not dvf["ok"]
    lo, edge = cc.ROLLOFF_BANDS_HZ[0]
    f = np.union1d(np.geomspace(lo, 5000.0, cc.ROLLOFF_POINTS)[:-1], [edge])
    ideal = runs.controller_spec(ctx, RPY, "ideal").build().realization()
    flat = cc._rolloff_blocks(ideal, f, f < edge, f >= edge)
    assert max(abs(v) for v in flat.values()) < 1e-9 and max(flat.values()) > roll["lowpass_db"]
    k = cl.designs(ctx, RPY).iff
    a, dt = k.omega_i + k.g, ctx.design.disturbance.time_step
    w0, w1 = 2 * np.pi * lo, 2 * np.pi * edge
    continuous = -20 * np.log10(np.hypot(w1, a) / np.hypot(w0, a))

    def warp(w):
        return 20 * np.log10(np.tan(w * dt / 2) / (w * dt / 2))

    want = continuous - warp(w1) + warp(w0)
    iff_roll = roll["controllers"]["iff"]
    for v in iff_roll["blocks_db"].values():
        assert abs(v - want) <= 0.2, (v, want)
    assert not iff_roll["ok"]
