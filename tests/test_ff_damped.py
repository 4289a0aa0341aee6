"""The feedforward for the IFF-damped strut with the IFF (psm.control.ff_damped): its
derivation (the ideal controller holds the platform still on the model its gains come
from), its continuous state space against the loop algebra of
psm.validation.controller_loops, its discrete realization against an independent
construction and against the continuous gains, the controller claims' agreement gates
with it, and a Pinocchio run with it in the loop against the discrete linear loop."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from discrete_bounds import assert_meets_continuous_gains
from perturb import perturbed, result
from psm.control import feedforward as ff
from psm.control import loop as lp
from psm.model import transmissibility as tr
from psm.model.sensors import sensed_realization
from psm.model.support import body_com_in_base
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.signals.excitation import at_base_origin
from psm.validation import claims_controllers as cc
from psm.validation import controller_loops as cl
from psm.validation import runs
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case, state_space

NAME = "feedforward (damped) + iff"
RPY = TEST_ORIENTATIONS_DEG[0]
DT = 1e-4


@pytest.fixture(scope="module")
def ctx(tmp_path_factory, reference):
    c = Context(design=reference, out_dir=tmp_path_factory.mktemp("ffd"), quick=True,
                verbose=False)  # fmt: skip
    yield c
    c.close()


@pytest.fixture(scope="module")
def designs(ctx):
    return cl.designs(ctx, RPY)


def _sigma(x):
    return tr.singular_values(x)[:, 0]


def test_ideal_controller_holds_the_platform_on_its_model(ctx, designs):
    """(D2) with ``HP = M = 1`` beside the IFF on the exact plant its gains come from: the
    platform still to the round-off of two solves of the 26-state loop (1e-9 of the
    passive peak, as tests/test_gates_controllers.py; measured 6e-14). The paper's
    ``K_wop`` beside the same IFF, without the ``(1 - H)`` of the damped strut, is not:
    its residual is the IFF's ``-H s^2 K_acc`` (above 1e-3 of the passive peak; measured
    1.7e-2)."""
    f = cl.loops(ctx, RPY, "plot").freq
    plant = cl.plants(ctx, RPY, f)["analytic"]
    passive = _sigma(cl.close(plant, None).transmissibility).max()
    k = cl.gains(designs, "iff", f)
    damped = cl.Gains(designs.ff_damped.k_b(None, f), k.k_d, k.k_u)
    got = _sigma(cl.close(plant, damped).transmissibility).max() / passive
    assert got < 1e-9, got
    plain = cl.Gains(ff.k_wop(designs.ff_damped.gains, f), k.k_d, k.k_u)
    assert _sigma(cl.close(plant, plain).transmissibility).max() / passive > 1e-3


def test_damped_impedance_is_the_iff_strut(designs):
    """``Z_d (1 - H) = Z`` (D1) to round-off, and ``Z_d -> K_f omega_i / (omega_i + g)``
    at DC (1e-6 relative at 1e-6 Hz, where ``s`` is 6e-6 rad/s against omega_i = 2.7)."""
    d = designs.ff_damped
    f = np.array([1e-6, 1.0, 100.0])
    s = tr.laplace(f)
    z = d.k_f + s * d.c_f
    np.testing.assert_allclose(d.damped_impedance(f) * (1 - d.h(s)), z, rtol=1e-14, atol=0)
    dc = d.k_f * d.iff.omega_i / (d.iff.omega_i + d.iff.g)
    np.testing.assert_allclose(d.damped_impedance(f)[0].real, dc, rtol=1e-6, atol=1e-9)


def test_state_space_is_the_loop_algebra(ctx, designs):
    """The continuous state space (D3), closed around the sensed exact plant by
    StateSpace.feedback (the stability claim's path), against the ``K_b, K_d, K_u`` loop
    of controller_loops: two algebras of one loop, round-off of a 107-state solve
    (26 plant, 81 controller states; 1e-9 of the passive peak; measured 5e-14)."""
    f = cl.loops(ctx, RPY, "plot").freq
    exact = pose_case(ctx, ctx.design, RPY).exact
    from psm.validation.claims_controllers_stability import _measured

    k = designs.ff_damped.state_space(designs.filters)
    plant = _measured(sensed_realization(exact), ("base_acc", "leg_force"))
    loop = plant.feedback(k, "fine_force", "meas")
    theta = loop.frequency_response(f, "platform", "wrench")
    base = loop.frequency_response(f, "base", "wrench")
    got = theta @ np.linalg.inv(base)
    want = cl.loops(ctx, RPY, "plot").active["analytic"][NAME].transmissibility
    scale = _sigma(cl.loops(ctx, RPY, "plot").passive["analytic"].transmissibility).max()
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * scale)


@pytest.fixture(scope="module")
def discrete(ctx, designs):
    return designs.ff_damped.controller(ctx.design.control, DT)


def test_discrete_realization_is_its_construction(ctx, designs, discrete):
    """The realization's response at ``z = e^(j w dt)`` against the same controller built
    from transfer functions: the paper's digital feedforward (DiscreteFeedforward's
    freqz response), the digital low-pass times ``K_acc`` for the expected force, the
    bilinear ``H`` at ``s' = 2/dt (z - 1)/(z + 1)`` and the previous force ``z^-1 F``:
    ``F (1 - H z^-1) = FF a - H M K_acc a - H (K_f d + C_f v)``. Round-off of an 84-state
    solve and the filters' products: 1e-10 of each block's peak (measured 5e-13)."""
    d = designs.ff_damped
    f = np.geomspace(0.1, 1000.0, 200)
    w = 2 * np.pi * f
    z = np.exp(1j * w * DT)[:, None, None]
    paper = ff.DiscreteFeedforward(d.gains, ctx.design.control, DT)
    hm = signal.freqz_zpk(*paper.filters[1], worN=w * DT)[1][:, None, None]
    h = d.h(2 / DT * (z - 1) / (z + 1))
    den = 1 - h / z
    want = (
        (paper.frequency_response(f) - h * hm * d.gains.acc) / den,
        -h * d.k_f / den,
        -h * d.c_f / den,
    )
    r = discrete.realization().frequency_response(f)
    for got, x in zip((r[:, :, :6], r[:, :, 6:9], r[:, :, 9:]), want, strict=True):
        np.testing.assert_allclose(got, x, rtol=0, atol=1e-10 * np.abs(x).max())


def test_discrete_controller_meets_its_continuous_gains(ctx, designs, discrete):
    """The discrete controller against the continuous one, ``F = (E - K_u)^-1 (K_b q_b +
    K_d d_f)``, per frequency over 0.1-1000 Hz, relative in the 2-norm: the IFF's input
    takes the force of the previous step (one step in a loop of gain ``|H / (1 - H)| =
    g / |s + omega_i + g| < 1``: at most ``w dt``), the digital low-pass departs from
    ``M`` by its phase error (:func:`psm.control.feedforward.lowpass_phase_error`, on the
    base path only), the bilinear maps of ``H`` and the integrations warp by
    ``(w dt)^2 / 12``. Bound: ``w dt + |phase error| + (w dt)^2 / 12`` on the base path,
    ``w dt + (w dt)^2 / 12`` on the strut's (measured at most 0.71 and 0.84 of them)."""
    f = np.geomspace(0.1, 1000.0, 200)
    assert_meets_continuous_gains(
        discrete.realization(), cl.gains(designs, NAME, f), ctx.design.control, DT, f
    )


def test_transmissibility_gate_fails_when_pinocchio_moves(ctx):
    """The agreement of controllers.transmissibility covers this controller: it passes,
    and fails when Pinocchio's loop with it moves by 1e-6 (10x the bound 1e-7)."""
    rec = cc.transmissibility(ctx)
    assert rec.agreement["status"] == "pass", rec.agreement
    assert NAME in rec.values["analytic"] and NAME in rec.values["pinocchio"]
    loops = result(ctx, cl.loops, (RPY, "plot"))
    pin = dict(loops.active["pinocchio"])
    c = pin[NAME]
    pin[NAME] = replace(c, theta_w=c.theta_w * (1 + 1e-6))
    moved = replace(loops, active={**loops.active, "pinocchio": pin})
    with perturbed(ctx, cl.loops, (RPY, "plot"), moved):
        bad = cc.transmissibility(ctx)
    assert bad.agreement["status"] == "fail" and bad.gate_failed()


def test_rms_rejection_gate_fails_when_pinocchio_moves(ctx):
    """controllers.rms_rejection_pct with this controller: passes, and fails when
    Pinocchio's RMS with it grows by 1e-2 relative: at a rejection of 100 (1 - a/p) with
    ``a/p`` ~1.8e-3 that moves it by 100 * 1.8e-3 * 1e-2 = 1.8e-3 pp, 18x the bound 1e-4 pp."""
    rec = cc.rms_rejection(ctx)
    assert rec.agreement["status"] == "pass", rec.agreement
    p = result(ctx, cc.parseval, (RPY,))
    pin = dict(p["pinocchio"])
    pin[NAME] = pin[NAME] * (1 + 1e-2)
    with perturbed(ctx, cc.parseval, (RPY,), {**p, "pinocchio": pin}):
        bad = cc.rms_rejection(ctx)
    assert bad.agreement["status"] == "fail" and bad.gate_failed()


def test_compliance_gate_fails_when_pinocchio_moves(ctx):
    """controllers.compliance with this controller: passes, and fails when Pinocchio's
    payload loop with it moves its platform rotation by 1e-6 relative (the deviation
    becomes 6e-6 of the passive compliance's sigma_max, 60x the bound 1e-7: at 0.1 Hz the
    payload's rotation is several times the passive compliance there)."""
    rec = cc.compliance(ctx)
    assert rec.agreement["status"] == "pass", rec.agreement
    loops = result(ctx, cl.loops, (RPY, "payload"))
    pin = dict(loops.active["pinocchio"])
    c = pin[NAME]
    pin[NAME] = replace(c, theta_w=c.theta_w * (1 + 1e-6))
    moved = replace(loops, active={**loops.active, "pinocchio": pin})
    with perturbed(ctx, cl.loops, (RPY, "payload"), moved):
        bad = cc.compliance(ctx)
    assert bad.agreement["status"] == "fail" and bad.gate_failed()


def test_pinocchio_with_it_meets_the_discrete_linear_loop(ctx, designs, discrete):
    """Pinocchio's simulator with the discrete controller in the loop (0.2 s at 1e-4 s,
    semi-implicit Euler, the acceleration measured over the previous step, the force held,
    no further latency) at 1 % of the design's wrench, against Pinocchio's linearization
    closed with the same realization and stepped the same way (psm.control.loop): what
    remains is the amplitude-dependent part, 2e-3 of the response at full amplitude for
    the feedforward runs and proportional to the amplitude, so 2e-5 here; 5e-5 bounds it
    (as tests/test_leg_measurements.py; measured 7.3e-6)."""
    wrench = 0.01 * runs.excitation(ctx, RPY).wrench[:2000]
    point = body_com_in_base(ctx.design)
    discrete.reset()
    h = runs.simulator(ctx, RPY).run(wrench, dt=DT, controller=discrete, point=point)
    ss = state_space(ctx, pose_case(ctx, ctx.design, RPY))
    fresh = designs.ff_damped.controller(ctx.design.control, DT)
    theta, _ = lp.simulate_discrete_loop(
        lp.discrete_loop(ss, fresh, DT), at_base_origin(wrench, point)
    )
    assert np.abs(h.fine_force).max() > 0.0
    rel = float(np.sqrt(np.mean((h.platform - theta) ** 2)) / np.sqrt(np.mean(theta**2)))
    assert rel < 5e-5, rel


def test_it_is_a_users_controller_and_exports(ctx):
    """``psm.control.ff_damped:factory`` through the user's path (psm.control.user.build:
    the shapes and a first step on a measurement at rest, which must carry the fine
    velocity it reads), and ``psm export``'s closed loop with it (built on the plant with
    the leg sensors' outputs) stepped from rest against psm.control.loop's simulation of
    the same loop: the same products regrouped, 1e-12 of the peak (as
    tests/test_export.py)."""
    from psm.control import export
    from psm.control import ff_damped as fd
    from psm.control.user import Setting, build

    exact = pose_case(ctx, ctx.design, RPY).exact
    lo, hi = ctx.design.actuators.fine_stroke
    setting = Setting("test", exact, exact, ctx.design.control, DT, min(-lo, hi))
    ctrl = build("psm.control.ff_damped:factory", setting)
    assert ctrl.reads == fd.DISCRETE_READS
    m = export.closed_loop(ctx.design, RPY, "psm.control.ff_damped:factory")
    w = np.random.default_rng(16).normal(size=(200, 6))
    ss = sensed_realization(export.linear_model(ctx.design, RPY))
    want = np.hstack(lp.simulate_discrete_loop(lp.discrete_loop(ss, ctrl, DT), w))
    # the exported matrices stepped by scipy, an independent path from psm's own loop
    _, got, _ = signal.dlsim((m.a, m.b, m.c, m.d, DT), w)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


def test_stepped_controller_meets_its_continuous_gains_on_the_strut(designs, discrete):
    """The controller stepped (LinearController.step, Measurement by Measurement) under
    a sampled 4.3 Hz strut motion ``d = sin(w t)`` (``fine``) with its rate
    (``fine_velocity``), no base motion, against the continuous controller's steady
    state ``Re((E - K_u)^-1 K_d e^(j w t))`` over the last 0.2 s of 1.5 s. The IFF's
    transient decays as ``e^(-(omega_i + g) t)``, 1e-11 after 1.5 s; what is left is the
    discretization of test_discrete_controller_meets_its_continuous_gains, ``w dt +
    (w dt)^2 / 12`` relative to the response's amplitude (measured 0.45 of it)."""
    from psm.signals.timedomain import Measurement

    w = 2 * np.pi * 4.3
    n = round(1.5 / DT)
    t = DT * np.arange(n)
    leg = np.array([1.0, -0.5, 0.25]) * 1e-6  # [m], one amplitude per leg
    z6, z3 = np.zeros(6), np.zeros(3)
    discrete.reset()
    got = np.array([
        discrete.step(Measurement(tk, z6, z6, z6, z3, leg * np.sin(w * tk),
                                  leg * w * np.cos(w * tk)))
        for tk in t
    ])  # fmt: skip
    g = cl.gains(designs, NAME, np.array([w / (2 * np.pi)]))
    k = np.linalg.solve(np.eye(3) - g.k_u[0], g.k_d[0]) @ leg
    want = np.real(np.exp(1j * w * t)[:, None] * (-1j) * k)  # sin = Re(-j e^(j w t))
    tail = t > 1.3
    amp = np.abs(k).max()
    wdt = w * DT
    err = np.abs(got[tail] - want[tail]).max() / amp
    assert err <= wdt + wdt**2 / 12, err / wdt


@pytest.mark.parametrize("dt", [0.0, -1e-4, float("nan"), 1e-3])
def test_a_bad_step_is_refused_by_name(ctx, designs, dt):
    """A step that is not positive and finite, or one whose Nyquist frequency (500 Hz at
    1e-3 s) falls below the low-pass's 1000 Hz stop edge: a ParameterError naming it."""
    from psm.errors import ParameterError

    with pytest.raises(ParameterError, match=r"dt|lowpass_stop"):
        designs.ff_damped.controller(ctx.design.control, dt)
