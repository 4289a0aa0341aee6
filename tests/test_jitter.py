"""Parseval RMS and its spread, image points and their scatter."""

from __future__ import annotations

import numpy as np
import pytest

from psm.errors import ParameterError
from psm.model.rotations import exp_so3
from psm.signals import jitter


def test_flat_band_rms_and_spread_are_the_closed_forms():
    """A flat one-sided spectrum G over a band B: RMS sqrt(G B), and the RMS of a T-long
    record scatters by 1/(2 sqrt(B T)) relative (mean square variance G^2 B / T)."""
    f = np.linspace(10.0, 110.0, 10001)
    g = np.full((f.size, 2), 4e-6)
    g[:, 1] *= 9.0
    pred = jitter.predict_rms(f, g, duration=8.0)
    np.testing.assert_allclose(pred.rms, np.sqrt([4e-4, 36e-4]), rtol=1e-12)
    np.testing.assert_allclose(pred.relative_spread, 0.5 / np.sqrt(100.0 * 8.0), rtol=1e-12)


def test_spread_against_many_records():
    """The spread formula against the scatter of the RMS over 400 seeded white-noise
    records (band-limited by the sample rate): the sample standard deviation of 400
    draws is within 4/sqrt(2 * 399) ~ 14 % of the true one."""
    rng = np.random.default_rng(12)
    fs, t = 1000.0, 2.0
    n = int(fs * t)
    x = rng.normal(size=(400, n))
    f = np.linspace(0.0, fs / 2, 2001)
    pred = jitter.predict_rms(f, np.full((f.size, 1), 2.0 / fs), t)  # unit variance
    rms = np.sqrt(np.mean(x**2, axis=1))
    np.testing.assert_allclose(pred.rms, 1.0, rtol=1e-12)
    assert abs(rms.std() / pred.relative_spread[0] - 1.0) < 0.14


def test_output_psd_sums_independent_inputs():
    h = np.array([[[1.0, 2.0j], [0.0, 3.0]]])
    g = np.array([[5.0, 7.0]])
    np.testing.assert_allclose(jitter.output_psd(h, g), [[5.0 + 4 * 7.0, 9 * 7.0]], rtol=1e-15)


def test_image_points_are_the_line_of_sight_tilts():
    """The line of sight along the platform z axis, turned by a small rotation vector,
    meets a focal plane f away at f (R e_z)_xy / (R e_z)_z: (f theta_2, -f theta_1) to
    first order (the rotation about the line itself moves nothing); the second-order
    terms (theta_1 theta_3, ...) are below f |theta|^2."""
    rng = np.random.default_rng(3)
    th = rng.normal(size=(50, 3)) * 1e-6
    focal = 2.5
    los = exp_so3(th) @ np.array([0.0, 0.0, 1.0])
    exact = focal * los[:, :2] / los[:, 2:]
    second = focal * float(np.max(np.sum(th**2, axis=1)))
    np.testing.assert_allclose(jitter.image_points(th, focal), exact, rtol=0, atol=second)
    assert np.abs(exact).max() > 1e3 * second  # the first order is what is checked


def test_scatter_hull_area_and_radius():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0], [1.0, 1.0], [0.5, 1.5]])
    sc = jitter.scatter(square)
    assert sc.area == pytest.approx(4.0, rel=1e-14)
    assert len(sc.hull) == 4
    angle = np.linspace(0, 2 * np.pi, 100, endpoint=False)
    circle = 3.0 * np.column_stack([np.cos(angle), np.sin(angle)]) + 7.0
    assert jitter.scatter(circle).radius_std == pytest.approx(0.0, abs=1e-12)


def test_rms_is_about_zero_not_the_mean():
    np.testing.assert_allclose(jitter.rms(np.full((10, 2), 3.0)), [3.0, 3.0], rtol=1e-15)


def test_refusals():
    f = np.linspace(1, 2, 5)
    with pytest.raises(ParameterError, match="duration"):
        jitter.predict_rms(f, np.ones((5, 1)), 0.0)
    with pytest.raises(ParameterError, match="freq_hz"):
        jitter.predict_rms(f[::-1], np.ones((5, 1)), 1.0)
    with pytest.raises(ParameterError, match="freq_hz"):
        jitter.predict_rms(f, np.ones((4, 1)), 1.0)
