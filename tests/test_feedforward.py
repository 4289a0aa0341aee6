"""The feedforward controller (Eq. 47-55): gains by two paths, perfect cancellation of the
ideal controller, the loop algebra against a direct solve of Eq. 25, realizations of the
practical controller, its discretization, and the closed loop of a state-space model."""

from __future__ import annotations

import numpy as np
import pytest

from psm.control import feedforward as ff
from psm.control import loop as cl
from psm.errors import ParameterError, SingularConfigurationError
from psm.model import transmissibility as tr
from psm.model.dynamics import appendix_a_model
from psm.model.kinematics import COARSE, FINE
from psm.model.rotations import exp_so3
from psm.signals.statespace import StateSpace
from psm.signals.timedomain import Measurement

F = np.logspace(-1, 3, 300)


@pytest.fixture(scope="module")
def pm(reference):
    return appendix_a_model(reference, np.radians([8.5, 0.0, 0.0]))


@pytest.fixture(scope="module")
def gains(pm):
    return ff.gains(pm.linear, "Appendix A")


def test_gains_match_eq_52_written_with_the_leg_blocks(pm, gains):
    """``M_efb - M_ef W`` (effective masses) against Eq. 52 as printed (platform and
    Appendix A leg blocks with the Jacobians): two expressions of one matrix, round-off."""
    np.testing.assert_allclose(
        gains.acc, ff.gains_eq52(pm), rtol=0, atol=1e-13 * np.abs(gains.acc).max()
    )


def _fine_to_hold(geometry, pose, twist):
    """The fine displacements [m] that keep the platform's orientation when the base
    moves by ``twist`` (dt, dw) about its origin, the coarse legs locked: Newton on the
    coarse lengths for the platform origin, then the fine lengths (the nonlinear
    kinematics; no Jacobian of psm)."""
    moved = geometry.base_points @ exp_so3(twist[3:]).T + twist[:3]
    tips = pose.r @ geometry.platform_points.T

    def lengths(t, base):
        return np.linalg.norm(t + tips.T - base, axis=1)

    rest = lengths(pose.t, geometry.base_points)
    t = pose.t.copy()
    for _ in range(20):
        legs = t + tips.T - moved
        res = lengths(t, moved)[COARSE] - rest[COARSE]
        n = legs[COARSE] / np.linalg.norm(legs[COARSE], axis=1)[:, None]
        t = t - np.linalg.solve(n, res)
    return (lengths(t, moved) - rest)[FINE]


def test_displacement_and_velocity_gains_cancel_the_fine_legs_stretch(pm, gains, geometry):
    """K_dis and K_vel (Eq. 53-54) against the mechanism: a base motion with the coarse
    legs locked and the platform's orientation held stretches the fine legs by d_f, whose
    spring and damper forces the gains must cancel, so K_dis = K_f dd_f/dq_b and K_vel =
    C_f dd_f/dq_b. The derivative by central differences (h = 1e-6 m, rad) of the
    nonlinear kinematics: truncation h^2 / L^2 ~ 1e-11 and round-off 1e-16 m / h ~ 1e-10
    of the O(1) entries (measured 3e-10); 1e-8 of the largest gain leaves a factor of 30."""
    h = 1e-6
    dd = np.zeros((3, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        dd[:, k] = (_fine_to_hold(geometry, pm.pose, e) - _fine_to_hold(geometry, pm.pose, -e)) / (
            2 * h
        )
    for gain, coefficient in ((gains.dis, pm.linear.k_f), (gains.vel, pm.linear.c_f)):
        np.testing.assert_allclose(gain, coefficient @ dd, rtol=0, atol=1e-8 * np.abs(gain).max())


def test_k_wop_is_u12_minus_u11_w(pm, gains):
    """Eq. 50 from the blocks U11, U12 against the expansion in static gains (Eq. 51)."""
    a, b = ff.k_wop(gains, F), ff.k_wop_blocks(pm.linear, F)
    np.testing.assert_allclose(a, b, rtol=0, atol=1e-12 * np.abs(b).max())


def test_the_ideal_controller_cancels_g_p_on_its_own_model(pm, gains):
    """G_P + (A - G_P C) K_wop = 0: round-off of 3x3 solves at the resonances (~1e-13 of
    sigma(G_P)); a 1 % error in the mass gain leaves a residual of that order."""
    g = tr.g_p(pm.linear, F)
    active = ff.active_transmissibility(pm.linear, ff.k_wop(gains, F), F)
    ratio = tr.singular_values(active)[:, 0] / tr.singular_values(g)[:, 0]
    assert ratio.max() < 1e-10
    off = ff.Gains(gains.acc * 1.01, gains.vel, gains.dis)
    worse = ff.active_transmissibility(pm.linear, ff.k_wop(off, F), F)
    assert (tr.singular_values(worse)[:, 0] / tr.singular_values(g)[:, 0]).max() > 1e-3


def test_loop_algebra_against_a_direct_solve_of_eq_25(pm, gains, reference):
    """The closed loop through the U blocks (Eq. 47-49) against the full Eq. 25 with the
    fine forces F_f = K q_b moved to the left: (s^2 M + s C + K - E_f K E_b^T) x = E_b f_b,
    no block elimination at all; round-off of the 13x13 solve."""
    model = pm.linear
    k = ff.k_we(gains, ff.Filters.from_control(reference.control), F)
    theta, base = ff.closed_loop_wrench_response(model, k, F)
    s = tr.laplace(F)
    m, c, kk = tr.mass_damping_stiffness(model)
    z = s * s * m + s * c + kk
    z[:, :3, 3:9] -= k
    rhs = np.zeros((m.shape[0], 6))
    rhs[3:9] = np.eye(6)
    x = np.linalg.solve(z, np.broadcast_to(rhs, (len(F), *rhs.shape)))
    theta_direct = model.j_theta_f @ x[:, :3] + model.j_theta_b @ x[:, 3:9]
    np.testing.assert_allclose(base, x[:, 3:9], rtol=0, atol=1e-9 * np.abs(base).max())
    np.testing.assert_allclose(theta, theta_direct, rtol=0, atol=1e-9 * np.abs(theta).max())
    # and without a controller it is the passive wrench response
    theta0, _ = ff.closed_loop_wrench_response(model, np.zeros_like(k), F)
    w_theta, _ = tr.wrench_response(model, F)
    # G_P times the base motion against the full solve's platform rows: round-off of the
    # resonant 3x3 solves (quality factor ~80), 1e-10 of the largest entry
    np.testing.assert_allclose(theta0, w_theta, rtol=0, atol=1e-10 * np.abs(w_theta).max())


def test_active_transmissibility_is_g_p_plus_j_theta_f_u11_inv_k(pm, gains, reference):
    """The literal Eq. 47-49 form G_P + (A - G_P C) K reduces to G_P + J_theta_f U11^-1 K
    (the base motion is measured, so its own response to F_f drops out): an identity of
    the block algebra, checked numerically."""
    k = ff.k_we(gains, ff.Filters.from_control(reference.control), F)
    lhs = ff.active_transmissibility(pm.linear, k, F)
    b = tr.blocks(pm.linear, F)
    rhs = tr.g_p(pm.linear, F) + pm.linear.j_theta_f @ np.linalg.solve(b.u11, k)
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-10 * np.abs(rhs).max())


def _butterworth_high_db(f, corner, order):
    """|H|^2 = 1 / (1 + (f_c / f)^(2 n)) of a Butterworth high-pass, in dB."""
    return -10 * np.log10(1 + (corner / np.asarray(f)) ** (2 * order))


def test_filters_are_the_designed_ones(reference):
    """The analog filters against their definitions: the high-pass is the Butterworth
    magnitude of its order (-3 dB at the corner, -20 n dB a decade below); the low-pass
    has its order's number of poles, is flat at low frequency and at least its
    stop-band attenuation from its edge on (equiripple, checked on a dense grid)."""
    c = reference.control
    filt = ff.Filters.from_control(c)
    f = c.highpass_corner * np.array([0.1, 1.0, 1e3])
    got = 20 * np.log10(np.abs(filt.hp(f)))
    np.testing.assert_allclose(
        got, _butterworth_high_db(f, c.highpass_corner, c.highpass_order), atol=1e-9
    )
    assert len(filt.lowpass[1]) == c.lowpass_order
    np.testing.assert_allclose(np.abs(filt.m([1.0])), 1.0, atol=1e-9)
    stop = np.abs(filt.m(np.linspace(c.lowpass_stop, 20 * c.lowpass_stop, 5000)))
    assert 20 * np.log10(stop.max()) <= -c.lowpass_attenuation + 1e-6


def test_digital_filters_keep_the_design_where_it_is_set(reference):
    """The filters the engines run, designed at 1e-4 s: the high-pass is Butterworth of
    its order about its corner (the bilinear warp is ~(pi f dt)^2 ~ 1e-16 there); the
    low-pass reaches its stop-band attenuation exactly at the prewarped edge, has its
    order's poles and is flat at low frequency."""
    from scipy import signal

    c, dt = reference.control, 1e-4
    hp, lp = ff.discrete_filters(c, dt)
    f = c.highpass_corner * np.array([0.1, 1.0, 1e3])
    got = 20 * np.log10(np.abs(signal.freqz_zpk(*hp, worN=2 * np.pi * f * dt)[1]))
    np.testing.assert_allclose(
        got, _butterworth_high_db(f, c.highpass_corner, c.highpass_order), atol=1e-6
    )
    assert len(lp[1]) == c.lowpass_order
    edge = signal.freqz_zpk(*lp, worN=[2 * np.pi * c.lowpass_stop * dt])[1]
    np.testing.assert_allclose(20 * np.log10(np.abs(edge)), -c.lowpass_attenuation, atol=1e-6)
    low = signal.freqz_zpk(*lp, worN=[2 * np.pi * 1.0 * dt])[1]
    np.testing.assert_allclose(np.abs(low), 1.0, atol=1e-9)


@pytest.mark.parametrize("with_filters", [True, False])
def test_controller_realization_is_its_transfer_function(reference, gains, with_filters):
    """The state-space controller (acceleration in) times s^2 against K_we (Eq. 55) or
    K_wop: the realization (filters as second-order sections, two integrators, six
    channels) against the scalar filter responses from their zeros and poles. Round-off
    of a 78-state solve, ~78 eps = 2e-14 of the peak (measured 1e-15; 9e-14 with the
    companion-form filters before): 1e-13."""
    filters = ff.Filters.from_control(reference.control) if with_filters else None
    ss = ff.controller_state_space(gains, filters)
    s = tr.laplace(F)
    got = ss.frequency_response(F) * s * s
    want = ff.k_we(gains, filters, F) if filters is not None else ff.k_wop(gains, F)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13 * np.abs(want).max())


def test_discrete_controller_frequency_response_two_ways(reference, gains):
    """The scalar form K_dis HP I^2 + K_vel HP I + K_acc M against the stepped
    state-space realization evaluated at z. Round-off of a 78-state solve, ~78 eps = 2e-14
    of the peak (measured 4e-16; 1.3e-10 with the companion-form filters before, whose
    high-pass poles near z = 1 were off): 1e-13."""
    ctrl = ff.DiscreteFeedforward(gains, reference.control, 1e-4)
    f = np.array([1.0, 10.0, 100.0, 1000.0, 3000.0])
    z = np.exp(2j * np.pi * f * 1e-4)[:, None, None]
    n = ctrl.ad.shape[0]
    x = np.linalg.solve(z * np.eye(n) - ctrl.ad, np.broadcast_to(ctrl.bd, (len(f), *ctrl.bd.shape)))
    via_states = ctrl.cd @ x + ctrl.dd
    np.testing.assert_allclose(
        ctrl.frequency_response(f), via_states, rtol=0, atol=1e-13 * np.abs(via_states).max()
    )


def test_discrete_controller_steps_a_sinusoid_as_its_frequency_response(reference, gains):
    """Stepping the controller on a 37 Hz sinusoidal acceleration of one axis: after
    the transient the force matches Re(K_d(e^(j w dt)) e^(j w t)), an independent check
    of the per-step update against the frequency response (the 1e-4 Hz high-pass is far
    below, its transient slow: compared in amplitude on the acceleration path only, the
    velocity and displacement gains set to zero)."""
    g = ff.Gains(gains.acc, np.zeros_like(gains.vel), np.zeros_like(gains.dis))
    dt, f0 = 1e-4, 37.0
    ctrl = ff.DiscreteFeedforward(g, reference.control, dt)
    n = 4000
    t = dt * np.arange(n)
    out = np.empty((n, 3))
    for k in range(n):
        acc = np.zeros(6)
        acc[2] = np.cos(2 * np.pi * f0 * t[k])
        meas = Measurement(t[k], np.zeros(6), np.zeros(6), acc, np.zeros(3), np.zeros(3))
        out[k] = ctrl(t[k], meas)
    h = ctrl.frequency_response([f0])[0, :, 2]
    want = np.real(h[None, :] * np.exp(2j * np.pi * f0 * t)[:, None])
    tail = slice(n // 2, n)  # the low-pass settles within ~30 ms
    np.testing.assert_allclose(out[tail], want[tail], rtol=0, atol=1e-9 * np.abs(want).max())


def test_ideal_discrete_controller_is_the_static_gains(reference, gains):
    ctrl = ff.DiscreteFeedforward(gains, reference.control, 1e-4, ideal=True)
    rng = np.random.default_rng(4)
    x, v, a = rng.normal(size=(3, 6))
    meas = Measurement(0.0, x, v, a, np.zeros(3), np.zeros(3))
    want = gains.dis @ x + gains.vel @ v + gains.acc @ a
    np.testing.assert_allclose(ctrl(0.0, meas), want, rtol=1e-14, atol=0)


@pytest.mark.parametrize("ideal", [False, True])
@pytest.mark.parametrize("f0", [300.0, 1000.0])
def test_sampled_controller_is_what_a_stepped_run_does(reference, gains, ideal, f0):
    """A sinusoidal base motion q = cos(w t) on one axis, measured as the engines measure
    it (the acceleration as the velocity difference over the last step; position and
    velocity sampled), through the stepped controller, its force held over each step:
    the Fourier coefficient of that held force at w, integrated over whole periods, is
    K_eff(j w) of :func:`sampled_controller` (w dt = 0.19 and 0.63: the mean, the hold
    and the latency are all large here)."""
    dt, axis = 1e-4, 4
    w0 = 2 * np.pi * f0
    ctrl = ff.DiscreteFeedforward(gains, reference.control, dt, ideal=ideal)
    n = 20000
    t = dt * np.arange(n + 1)
    pos, vel = np.cos(w0 * t), -w0 * np.sin(w0 * t)
    forces = np.empty((n, 3))
    for k in range(n):
        x, v, a = np.zeros(6), np.zeros(6), np.zeros(6)
        x[axis], v[axis] = pos[k], vel[k]
        a[axis] = (vel[k] - vel[k - 1]) / dt if k else 0.0
        forces[k] = ctrl(t[k], Measurement(t[k], x, v, a, np.zeros(3), np.zeros(3)))
    # Fourier coefficient of the held force over the second half (whole periods)
    per = round(1.0 / (f0 * dt))
    k0 = n // 2 - (n // 2) % per
    ks = np.arange(k0, k0 + per * ((n - k0) // per))
    hold = (np.exp(-1j * w0 * t[ks + 1]) - np.exp(-1j * w0 * t[ks])) / (-1j * w0)
    coef = 2 * np.sum(forces[ks] * hold[:, None], axis=0) / (len(ks) * dt)
    want = ff.sampled_controller(ctrl, [f0])[0, :, axis]
    np.testing.assert_allclose(coef, want, rtol=0, atol=1e-3 * np.abs(want).max())


def test_step_average_is_the_mean_over_a_step():
    avg = cl.step_average([1000.0], 1e-4)[0, 0, 0]
    np.testing.assert_allclose(np.angle(avg), -np.pi * 1000.0 * 1e-4, rtol=1e-12)
    np.testing.assert_allclose(abs(avg), np.sinc(1000.0 * 1e-4), rtol=1e-12)


def test_state_space_feedback_against_the_loop_formula(pm, gains):
    """A plant with a wrench input, a force input and a measured output closed through
    a dynamic controller: the closed loop's response equals the frequency-domain loop
    formula H_yw + H_yu K (E - H_mu K)^-1 H_mw built from the open-loop responses."""
    rng = np.random.default_rng(8)
    n, nk = 6, 3
    a = rng.normal(size=(n, n)) - 4 * np.eye(n)
    b = rng.normal(size=(n, 3))
    c = rng.normal(size=(4, n))
    d = rng.normal(size=(4, 3)) * 0.1
    plant = StateSpace(a, b, c, d, (("w", 2), ("u", 1)), (("y", 2), ("m", 2)), tuple("abcdef"))
    ctrl = StateSpace(
        rng.normal(size=(nk, nk)) - 3 * np.eye(nk), rng.normal(size=(nk, 2)),
        rng.normal(size=(1, nk)), rng.normal(size=(1, 2)) * 0.2,
        (("m", 2),), (("u", 1),), ("k1", "k2", "k3"),
    )  # fmt: skip
    closed = plant.feedback(ctrl, "u", "m")
    f = np.array([0.05, 0.3, 2.0])
    hp = plant.frequency_response(f)
    hk = ctrl.frequency_response(f)
    h_yw, h_yu, h_mw, h_mu = hp[:, :2, :2], hp[:, :2, 2:], hp[:, 2:, :2], hp[:, 2:, 2:]
    loop = np.linalg.solve(np.eye(1) - hk @ h_mu, hk @ h_mw)
    want = h_yw + h_yu @ loop
    got = closed.frequency_response(f, "y", "w")
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(closed.frequency_response(f, "u", "w"), loop, rtol=1e-10, atol=1e-12)


def test_refusals(reference, pm, gains):
    from dataclasses import replace

    # a rank-2 J_theta_f: the fine legs cannot turn the platform about one axis
    j = pm.linear.j_theta_f.copy()
    j[2] = j[0] + j[1]
    with pytest.raises(SingularConfigurationError, match="J_theta_f"):
        ff.gains(replace(pm.linear, j_theta_f=j))
    with pytest.raises(ParameterError, match=r"gains\.acc"):
        ff.DiscreteFeedforward(
            ff.Gains(np.zeros((3, 5)), gains.vel, gains.dis), reference.control, 1e-4
        )
    with pytest.raises(ParameterError, match="lowpass_stop"):
        ff.discrete_filters(reference.control, 1e-3)  # Nyquist 500 Hz below the 1000 Hz edge
    bad = StateSpace(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)),
                     (("u", 1),), (("y", 1),), ("x",))  # fmt: skip
    ctrl = StateSpace(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((1, 0)), np.zeros((1, 2)),
                      (("m", 2),), (("u", 1),), ())  # fmt: skip
    with pytest.raises(ParameterError, match="controller"):
        bad.feedback(ctrl, "u", "y")


def test_pinocchio_closed_loop_two_ways(tmp_path, reference):
    """Pinocchio's linear model closed with the paper's controller: in state space
    (:meth:`StateSpace.feedback` with the 78-state realization) and by the loop formula
    on its open-loop responses (what the validation uses): the same transmissibility to
    round-off of the 104-state solve near the suspension resonances (measured 2.4e-9 of
    sigma_max(G_P) at worst; 1e-8)."""
    from psm.engines import pinocchio_dynamics as pd
    from psm.engines.pinocchio import PinocchioModel
    from psm.urdf import write_urdf
    from psm.validation.feedforward_loops import pinocchio_closed_loop

    pm = appendix_a_model(reference, np.zeros(3))
    m = PinocchioModel(write_urdf(reference, tmp_path / "ref.urdf"))
    q = m.solve_closed_loop(np.r_[pm.coarse, 0.0, 0.0, 0.0]).q
    ss = pd.locked_linearization(m, q)
    g = ff.gains(pm.linear)
    filt = ff.Filters.from_control(reference.control)
    f = np.logspace(-1, 3, 40)
    closed = ss.feedback(ff.controller_state_space(g, filt), "fine_force", "base_acc")
    a = pd.transmissibility(closed, f)
    b = pinocchio_closed_loop(
        ss, ss.frequency_response(f), ff.k_we(g, filt, f) / tr.laplace(f) ** 2
    )
    scale = tr.singular_values(pd.transmissibility(ss, f))[:, 0]
    np.testing.assert_array_less(np.linalg.norm(a - b, 2, axis=(1, 2)) / scale, 1e-8)


def test_controller_off_the_axis_is_its_frequency_response_on_it(reference, gains):
    """k_we_at on s = 2 pi j f is k_we (scipy's freqs_zpk): the same filters by two
    evaluations, to round-off; and off the axis it is the analytic continuation (the
    value at s + h against a first-order expansion with the derivative from the axis)."""
    filters = ff.Filters.from_control(reference.control)
    s = tr.laplace(F)
    np.testing.assert_allclose(ff.k_we_at(gains, filters, s), ff.k_we(gains, filters, F),
                               rtol=1e-10, atol=1e-12 * np.abs(gains.dis).max())  # fmt: skip
    np.testing.assert_allclose(ff.k_we_at(gains, None, s), ff.k_wop(gains, F), rtol=1e-14)
    # Cauchy-Riemann: d/ds along the real and the imaginary direction agree
    s0 = np.array([[[-3.0 + 2j * np.pi * 4.5]]])
    h = 1e-4
    d_re = (ff.k_we_at(gains, filters, s0 + h) - ff.k_we_at(gains, filters, s0 - h)) / (2 * h)
    d_im = (ff.k_we_at(gains, filters, s0 + 1j * h) - ff.k_we_at(gains, filters, s0 - 1j * h)) / (
        2j * h
    )
    # central differences: error ~ h^2 |f'''| ~ 1e-8 of the derivative here
    np.testing.assert_allclose(d_re, d_im, rtol=1e-6)
