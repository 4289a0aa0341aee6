"""The paper's open-loop transfer function matrix (``e^(-s tau) C K``, 6 x 6) and one of
its elements as a scalar loop (psm.model.stability.loop_matrix_fn, loop_element): against the
3 x 3 loop ``K C`` by Sylvester's determinant identity, its (1, 1) element against a
direct solve of Eq. 25 and the controller's state space, and the scalar tests on a loop whose
answers are known in closed form."""

from __future__ import annotations

import numpy as np
import pytest

from psm.control import feedforward as ff
from psm.model import stability as st
from psm.model import transmissibility as tr
from psm.model.dynamics import appendix_a_model

F = np.logspace(-1, 3, 300)


@pytest.fixture(scope="module")
def lsm_loop(reference):
    model = appendix_a_model(reference, np.zeros(3), support=reference.support_module_light)
    g = ff.gains(model.linear, "Appendix A")
    filt = ff.Filters.from_control(reference.control)
    return model.linear, g, filt, reference.control.loop_delay


def test_det_of_the_6x6_loop_is_that_of_the_3x3(lsm_loop):
    """det(E6 - C K) = det(E3 - K C) (Sylvester): the 6 x 6 loop has the closed-loop poles
    of psm.model.stability.loop_fn. Both sides are a few 3 x 3 and 6 x 6 solves of the same
    blocks; near the 0.6 %-damped suspension the loop gain reaches ~5 and the solves'
    conditioning ~1e2, so round-off stays below ~1e-13 (measured 9e-16); 1e-10 leaves three
    orders."""
    model, g, filt, tau = lsm_loop
    s = tr.laplace(F)
    big = st.loop_matrix_fn(model, g, filt, tau)(s)
    small = st.loop_fn(model, g, filt, tau)(s)
    d6 = np.linalg.det(np.eye(6) - big)
    d3 = np.linalg.det(np.eye(3) - small)
    np.testing.assert_allclose(d6, d3, rtol=1e-10, atol=1e-12)
    # rank 3 (C K is 6x3 times 3x6): the other three eigenvalues vanish to round-off.
    # eig is backward stable, an error of ~eps |big| in the matrix, which moves a zero
    # eigenvalue by at most cond(V) eps |big| (Bauer-Fike), cond(V) of the eigenvectors
    # up to 470 on this grid: 470 * 2.2e-16 = 1e-13 of |big| (measured 2e-16)
    lam = np.sort(np.abs(np.linalg.eigvals(big)), axis=1)
    norm = np.linalg.norm(big, ord=2, axis=(1, 2))
    assert np.all(lam[:, :3] <= 1e-13 * norm[:, None])


def _fine_force_to_base(model, s):
    """``C(s)``, base motion per fine force, by a direct solve of Eq. 25: the dynamic
    stiffness ``s^2 M + s C + K`` in ``(d_f, q_b, x_m)`` assembled here from the model's
    blocks (fine legs, base, support modes; no elimination of the modes, no mobility
    ``Y``, no Eq. 43), the fine force on the ``d_f`` rows, the base twist read off."""
    sm = model.support
    n = 9 + sm.modes
    m, c, k = np.zeros((n, n)), np.zeros((n, n)), np.zeros((n, n))
    m[:3, :3], m[:3, 3:9], m[3:9, :3], m[3:9, 3:9] = (
        model.m_ef, model.m_efb, model.m_efb.T, model.m_eb
    )  # fmt: skip
    m[3:9, 9:], m[9:, 3:9], m[9:, 9:] = sm.m_b12, sm.m_b12.T, sm.m_b22
    c[:3, :3], c[9:, 9:] = model.c_f, sm.c_bm
    k[:3, :3], k[9:, 9:] = model.k_f, sm.k_bm
    force = np.zeros((n, 3))
    force[:3] = np.eye(3)
    x = np.linalg.solve(s * s * m + s * c + k, np.broadcast_to(force, (s.shape[0], n, 3)))
    return x[:, 3:9], np.linalg.cond(s * s * m + s * c + k)


def test_element_11_against_a_direct_solve(lsm_loop):
    """The (1, 1) element of ``e^(-s tau) C K`` (psm.model.stability.loop_matrix_fn: C from the
    blocks of Eq. 30 by Eq. 43, K from the filters' zeros and poles) against C by a direct
    solve of Eq. 25 for the fine-force input (:func:`_fine_force_to_base`) and K from the
    controller's state-space realization (psm.control.feedforward.controller_state_space:
    second-order sections and integrators, per unit acceleration, times s^2). Round-off:
    the direct solve loses eps cond(s^2 M + s C + K), cond at most 4.5e4 (checked below;
    measured 3.7e4 near the 0.6 %-damped suspension), so 2.2e-16 * 4.5e4 = 1e-11; the
    eliminated path likewise, the 78-state controller ~1e-15: rtol 1e-11 per frequency
    (measured 4e-15)."""
    model, g, filt, tau = lsm_loop
    h = st.loop_element(st.on_axis(st.loop_matrix_fn(model, g, filt, tau)))(F)
    assert np.all(h[:, 1:, :] == 0) and np.all(h[:, :, 1:] == 0)
    s = tr.laplace(F)
    c, cond = _fine_force_to_base(model, s)
    assert np.max(cond) < 4.5e4
    k = ff.controller_state_space(g, filt).frequency_response(F) * s * s
    ref = np.exp(-2j * np.pi * F * tau) * np.einsum("nj,nj->n", c[:, 0, :], k[:, :, 0])
    np.testing.assert_allclose(h[:, 0, 0], ref, rtol=1e-11, atol=0)


def _first_order(tau: float):
    """``-2 e^(-s tau) / (s + 1)`` at (1, 1) of a 6 x 6 matrix, other elements large (they
    must not enter); in positive feedback it is the classic negative feedback of
    ``2 / (s + 1)``: crossover at w = sqrt(3), 120 deg to +1 with no delay."""

    def fn(f):
        s = 2j * np.pi * f
        out = np.full((f.size, 6, 6), 7.0, dtype=complex)
        out[:, 0, 0] = np.exp(-s * tau) * (-2.0 / (s + 1.0))
        return out

    return fn


def test_scalar_tests_of_a_known_element():
    f = np.logspace(-3, 2, 4000)
    h = st.loop_element(_first_order(0.0))
    m = st.margins(h, f, stable=True, stable_paper=True)
    (c,) = m.gain_crossovers
    assert c.freq == pytest.approx(np.sqrt(3) / (2 * np.pi), rel=1e-9)
    assert m.phase_margin_deg == pytest.approx(120.0, abs=1e-6)
    assert m.phase_margin_paper_deg == pytest.approx(60.0, abs=1e-6)  # 180 - 120
    assert st.nyquist(h, 1e-4, 1e3).stable
    # read against -1, -2 / (s + 1) is the positive feedback of 2 / (s + 1): 1 - 2 / (s + 1)
    # has its zero at s = +1, one clockwise encirclement of -1
    ny = st.nyquist(h, 1e-4, 1e3, critical=-1.0)
    assert ny.encirclements == -1
    # with the delay margin (2 pi / 3) / sqrt(3) passed, +1 is encircled (two zeros: a pair)
    tau_m = 2 * np.pi / 3 / np.sqrt(3)
    assert st.nyquist(st.loop_element(_first_order(0.99 * tau_m)), 1e-4, 1e3).stable
    assert st.nyquist(st.loop_element(_first_order(1.01 * tau_m)), 1e-4, 1e3).encirclements == -2
    # another element is read where asked
    other = st.loop_element(_first_order(0.0), 1, 2)
    np.testing.assert_allclose(other(f[:3])[:, 0, 0], 7.0, rtol=0, atol=0)
