"""Eq. 29-46 on the analytic model: limits, invariance, refusals; the H1 estimator."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import signal

from psm.errors import FrequencyGridError
from psm.model import transmissibility as tr
from psm.model.dynamics import appendix_a_model
from psm.validation.identification import h1


@pytest.fixture(scope="module")
def model(reference):
    return appendix_a_model(reference, np.radians([8.5, 0.0, 0.0])).linear


def test_low_frequency_limit_is_j_theta_b(model):
    # the remainder is (f / f_n)^2 ~ (1e-6 / 4)^2: round-off only
    g = tr.g_p(model, [1e-6])[0]
    np.testing.assert_allclose(g, model.j_theta_b, atol=1e-12)
    np.testing.assert_allclose(
        model.j_theta_b, np.hstack([np.zeros((3, 3)), np.eye(3)]), atol=1e-13
    )
    np.testing.assert_allclose(tr.db(tr.singular_values(g[None])), 0.0, atol=1e-10)


def test_high_frequency_limit_is_the_feedthrough(model):
    # remainder c_f / (2 pi f m) ~ 4e-10 at 1e9 Hz (gates.toml)
    g = tr.g_p(model, [1e9])[0]
    a_ft = tr.feedthrough(model)
    np.testing.assert_allclose(g, a_ft, atol=1e-8 * np.abs(a_ft).max())


def test_plant_and_base_response_reduce_to_eq_46(model):
    f = np.logspace(0, 3, 20)
    a, c = tr.plant(model, f)
    a_hat = tr.plant_fixed_base(model, f)
    # the heavy support module: the mobile-base terms are a few per cent at most
    assert np.max(np.abs(a - a_hat) / np.abs(a_hat).max()) < 0.2
    assert c.shape == (20, 6, 3)


def test_mobility_high_frequency_and_estimate(reference):
    m = appendix_a_model(reference, np.zeros(3)).linear
    rigid = replace(m, support=replace(m.support, m_b12=np.zeros_like(m.support.m_b12)))
    # without array coupling Y is M_eb^-1 M_ebf at every frequency: Eq. 42 is exact
    np.testing.assert_allclose(
        tr.mobile_base_factor(rigid, np.logspace(-1, 3, 30)),
        tr.mobile_base_estimate(rigid),
        rtol=1e-12,
    )


@pytest.mark.parametrize("bad", [[0.0, 1.0], [-1.0], [np.nan], [np.inf], []])
def test_bad_frequency_grid_is_refused(model, bad):
    with pytest.raises(FrequencyGridError, match="frequenc"):
        tr.g_p(model, bad)


def test_h1_recovers_a_known_multi_input_system():
    """Two inputs, one output through known filters: H1 returns the filters where the
    coherence is one, and a random error that shrinks with the noise."""
    rng = np.random.default_rng(0)
    fs, n = 1000.0, 400_000
    x = rng.normal(size=(n, 2))
    b1, a1 = signal.butter(2, 50, fs=fs)
    b2, a2 = signal.butter(1, 120, fs=fs)
    y = (signal.lfilter(b1, a1, x[:, 0]) + 0.5 * signal.lfilter(b2, a2, x[:, 1]))[:, None]
    est = h1(x, y, fs=fs, nperseg=4000)
    _, h_true1 = signal.freqz(b1, a1, worN=est.freq, fs=fs)
    _, h_true2 = signal.freqz(b2, a2, worN=est.freq, fs=fs)
    band = est.freq < 200
    # the filters' memory (~5 ms) spills across 4 s segments: a bias of ~tau / T ~ 1e-3
    np.testing.assert_allclose(est.h[band, 0, 0], h_true1[band], rtol=0, atol=5e-3)
    np.testing.assert_allclose(est.h[band, 0, 1], 0.5 * h_true2[band], rtol=0, atol=5e-3)
    assert np.all(est.coherence[band] > 0.99)
    noisy = h1(x, y + 0.3 * rng.normal(size=y.shape), fs=fs, nperseg=4000)
    assert np.median(noisy.random_error()[band]) > np.median(est.random_error()[band])


def test_g_p_through_the_support_wrench_path(reference, model):
    """Platform rotation per support wrench times the inverse of base motion per support
    wrench, from the full Eq. 25 matrices with the array modes, equals Eq. 38: the support
    module cancels (round-off amplified by the resonances' quality factor ~80). The two
    wrench responses themselves do depend on the support module."""
    f = np.logspace(-1, 3, 300)
    g = tr.g_p(model, f)
    np.testing.assert_allclose(tr.g_p_from_wrench(model, f), g, rtol=0, atol=1e-9)
    rpy = np.radians([8.5, 0.0, 0.0])
    light = appendix_a_model(reference, rpy, support=reference.support_module_light).linear
    np.testing.assert_allclose(tr.g_p_from_wrench(light, f), g, rtol=0, atol=1e-9)
    heavy_base = tr.wrench_response(model, f)[1]
    light_base = tr.wrench_response(light, f)[1]
    assert np.max(np.abs(light_base - heavy_base) / np.abs(heavy_base).max()) > 0.1


def test_mass_damping_stiffness_are_eq_25(model):
    """Every block of Eq. 25 where it belongs, the zero blocks zero."""
    m, c, k = tr.mass_damping_stiffness(model)
    sm = model.support
    f, b, x = slice(0, 3), slice(3, 9), slice(9, 9 + sm.modes)
    assert m.shape == c.shape == k.shape == (9 + sm.modes, 9 + sm.modes)
    expect_m = [
        (f, f, model.m_ef), (f, b, model.m_efb), (b, f, model.m_efb.T), (b, b, model.m_eb),
        (b, x, sm.m_b12), (x, b, sm.m_b12.T), (x, x, sm.m_b22),
        (f, x, np.zeros((3, sm.modes))), (x, f, np.zeros((sm.modes, 3))),
    ]  # fmt: skip
    for r, s, block in expect_m:
        np.testing.assert_array_equal(m[r, s], block)
    for mat, fine, modes in ((c, model.c_f, sm.c_bm), (k, model.k_f, sm.k_bm)):
        expect = np.zeros_like(mat)
        expect[f, f], expect[x, x] = fine, modes
        np.testing.assert_array_equal(mat, expect)  # the base is free: no C, K on q_b
