"""The fine legs' sensors in the analytic model (psm.model.sensors) and the decentralized
controllers on them (psm.control.decentralized, iff, dvf), each against an expectation
built another way from Eq. 25."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from psm.control import decentralized as dc
from psm.control import dvf, iff
from psm.errors import ParameterError
from psm.model import stability as st
from psm.model import transmissibility as tr
from psm.model.dynamics import appendix_a_model
from psm.model.kinetic import exact_model_at
from psm.model.sensors import sensed_realization

F = np.array([0.3, 2.0, 4.35, 6.07, 30.0, 300.0])


@pytest.fixture(scope="module")
def model(reference):
    pm = appendix_a_model(reference, np.radians([8.5, 0.0, 0.0]))
    return exact_model_at(reference, pm.pose).linear


def _close(got, want, rel):
    np.testing.assert_allclose(got, want, rtol=0, atol=rel * np.abs(want).max())


def test_leg_sensors_against_the_dynamic_stiffness(model):
    """Per support wrench: ``fine`` is ``D_f`` of the direct solve of ``s^2 M + s C + K``
    (:func:`tr.wrench_response`'s path), ``fine_velocity`` is ``s D_f``, and the force
    sensor is the inertial force of the fine rows, ``s^2 (M_ef D_f + M_efb Q_b)``: two
    solves of a 26-state model, round-off ~cond * eps (1e-9 of the peak)."""
    ss = sensed_realization(model)
    s = tr.laplace(F)
    m, c, k = tr.mass_damping_stiffness(model)
    rhs = np.zeros((m.shape[0], 6))
    rhs[3:9] = np.eye(6)
    x = np.linalg.solve(s * s * m + s * c + k, np.broadcast_to(rhs, (F.size, *rhs.shape)))
    d_f, q_b = x[:, :3], x[:, 3:9]
    _close(ss.frequency_response(F, "fine", "wrench"), d_f, 1e-9)
    _close(ss.frequency_response(F, "fine_velocity", "wrench"), s * d_f, 1e-9)
    inertial = s * s * (model.m_ef @ d_f + model.m_efb @ q_b)
    _close(ss.frequency_response(F, "leg_force", "wrench"), inertial, 1e-9)
    # per fine force the sensor reads the force itself less the strut's spring and damper
    h = ss.frequency_response(F, None, "fine_force")
    fs, df = h[:, ss.output("leg_force")], h[:, ss.output("fine")]
    _close(fs, np.eye(3) - (model.k_f + s * model.c_f) @ df, 1e-9)


def test_dvf_is_added_damping(model):
    """Relative-velocity feedback ``-c d_f'`` is the passive plant with ``C_f + c E``:
    the state-space loop against Eq. 38 on :meth:`with_damping` (1e-9 of the peak)."""
    c = 350.0
    got = dc.transmissibility(model, dvf.state_space(c), dvf.MEASURED, F)
    want = tr.g_p(model.with_damping(model.c_f[0, 0] + c), F)
    assert np.allclose(model.c_f, model.c_f[0, 0] * np.eye(3), rtol=0, atol=0)
    _close(got, want, 1e-9)


def test_iff_is_the_strut_with_its_filtered_impedance(model):
    """IFF ``-g/(s + w_i)`` on ``F_s = F_f - (K_f + s C_f) d_f``: ``F_f = g/(s + w_i + g)
    (K_f + s C_f) d_f``, the strut's impedance times ``(s + w_i)/(s + w_i + g)``; Eq. 38
    with that ``U11`` against the state-space loop (1e-9 of the peak)."""
    g, w_i = 40.0, 3.0
    got = iff.Iff(g, w_i).transmissibility(model, F)
    s = tr.laplace(F)
    z = (model.k_f + s * model.c_f) * (s + w_i) / (s + w_i + g)
    u11 = s * s * model.m_ef + z
    want = model.j_theta_b - model.j_theta_f @ np.linalg.solve(u11, s * s * model.m_efb)
    _close(got, want, 1e-9)
    # no gain: the passive plant
    _close(iff.Iff(0.0, w_i).transmissibility(model, F), tr.g_p(model, F), 1e-9)


def _dvf_poles(model, d):
    """DVF closed: the passive plant with ``C_f + c E`` (Eq. 25 by
    :func:`st.realization`, not the feedback path of :func:`dc.closed_loop`)."""
    return np.linalg.eigvals(st.realization(model.with_damping(model.c_f[0, 0] + d.c)).a)


def _iff_poles(model, d):
    """IFF closed, assembled by hand from Eq. 25's ``M, C, K``: ``F_f = -g xi`` with
    ``xi' = -w_i xi + F_s`` and the sensor ``F_s = F_f - K_f d_f - C_f d_f'``, so
    ``xi' = -(w_i + g) xi - K_f d_f - C_f d_f'`` and ``M q'' + C q' + K q = -g E_f xi``
    (the fine forces act on the first three coordinates, the support module free)."""
    m, c, k = tr.mass_damping_stiffness(model)
    n = m.shape[0]
    mi = np.linalg.inv(m)
    e_f = np.zeros((n, 3))
    e_f[:3] = np.eye(3)
    a = np.zeros((2 * n + 3, 2 * n + 3))
    a[:n, n : 2 * n] = np.eye(n)
    a[n : 2 * n, :n], a[n : 2 * n, n : 2 * n] = -mi @ k, -mi @ c
    a[n : 2 * n, 2 * n :] = -d.g * mi @ e_f
    a[2 * n :, :3], a[2 * n :, n : n + 3] = -model.k_f, -model.c_f
    a[2 * n :, 2 * n :] = -(d.omega_i + d.g) * np.eye(3)
    return np.linalg.eigvals(a)


def _least_damping(model, poles):
    """The smallest damping ratio of the oscillatory poles within (1/2, 2) times the band
    of the passive fine-leg modes (the band of :func:`dc.least_damping`)."""
    w = np.abs(dc.fine_modes(model))
    p = poles[(poles.imag > 0) & (np.abs(poles) > 0.5 * w.min()) & (np.abs(poles) < 2 * w.max())]
    return float(np.min(-p.real / np.abs(p)))


@pytest.mark.parametrize(
    ("make", "poles"), [(iff.design, _iff_poles), (dvf.design, _dvf_poles)], ids=["iff", "dvf"]
)
def test_designs_damp_the_fine_leg_modes(model, make, poles):
    """Each design gives its least damped fine-leg mode the target damping, read from the
    poles of the closed loop built another way (:func:`_dvf_poles`, :func:`_iff_poles`).
    Brent's root is within 1e-6 relative in the gain (``rtol``; ``xtol`` 2e-12 absolute is
    negligible at these gains), so the damping is within ``1e-6 |d ln zeta / d ln g|``
    (the slope measured here by a 1 % step) of the target, plus eigenvalue round-off
    (1e-12); the bound is twice that (slope 0.97 for both: 1.9e-6; measured 7.8e-8 IFF,
    3.3e-10 DVF; a gain 1e-5 off gives 9.6e-6). The resonant peak of the passive 4.3 Hz modes falls
    accordingly: by at least 20 log10(0.2 / 0.0063) - 6 dB (the peak scales as 1/zeta for
    a mode alone; 6 dB for the neighbouring modes and the zeros' shift)."""
    d = make(model)
    zeta = _least_damping(model, poles(model, d))
    gain = "c" if make is dvf.design else "g"
    up = _least_damping(model, poles(model, replace(d, **{gain: 1.01 * getattr(d, gain)})))
    slope = abs(np.log(up / zeta) / np.log(1.01))
    assert 0.0 < slope < 10.0, slope
    assert zeta == pytest.approx(dc.DAMPING, rel=2 * (1e-6 * slope + 1e-12)), (zeta, slope)
    modes = dc.fine_modes(model)
    zeta0 = float(np.min(-modes.real / np.abs(modes)))
    f = np.abs(modes[np.argmin(np.abs(modes))]) / (2 * np.pi)
    drop = tr.db(
        tr.singular_values(d.transmissibility(model, [f]))[:, 0]
        / tr.singular_values(tr.g_p(model, [f]))[:, 0]
    )[0]
    assert drop < -(20 * np.log10(dc.DAMPING / zeta0) - 6.0), drop


def test_refusals(model):
    with pytest.raises(ParameterError, match="DVF gain"):
        dvf.state_space(-1.0)
    with pytest.raises(ParameterError, match="IFF corner"):
        iff.state_space(1.0, np.nan)
    with pytest.raises(ParameterError, match="damping target"):
        dc.gain_for_damping(model, dvf.state_space, dvf.MEASURED, (1.0, 2.0), 0.5)
