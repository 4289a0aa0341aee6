"""The support-module disturbance: the filter against the closed-form Butterworth
magnitude, the noise gain against the impulse response's energy (Parseval), the
realization's RMS and Welch spectrum against the design within their statistical spread,
determinism, the wrench moved to the base origin, refusals."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from scipy import signal, stats
from scipy.integrate import simpson

from psm.errors import ParameterError
from psm.signals.excitation import (
    BAND_ORDER,
    at_base_origin,
    band_filter,
    check_positive,
    noise_gain,
    support_wrench,
)

EPS = np.finfo(float).eps


def butterworth_gain2(f, band, dt, order=BAND_ORDER):
    """|H(f)|^2 of the digital Butterworth band-pass, in closed form: the analog
    prototype 1 / (1 + ((W^2 - W0^2) / (W B))^(2 N)) at the bilinear-warped frequency
    W = 2 fs tan(pi f / fs), with the warped edges giving W0^2 = W_lo W_hi, B = W_hi - W_lo."""
    fs = 1.0 / dt
    w = 2.0 * fs * np.tan(np.pi * np.asarray(f) / fs)
    w_lo, w_hi = 2.0 * fs * np.tan(np.pi * np.asarray(band) / fs)
    return 1.0 / (1.0 + ((w**2 - w_lo * w_hi) / (w * (w_hi - w_lo))) ** (2 * order))


def section_roundoff(f, dt):
    """Relative round-off bound of |H(f)|^2 evaluated from the sections: their zeros sit
    at z = 1 and z = -1, and evaluating a factor at distance d = 2 pi f dt (or
    2 pi (fs/2 - f) dt) from one cancels to ~eps / d^2 relative; 2 N such factors, with
    a margin of 10."""
    d_lo, d_hi = 2 * np.pi * np.asarray(f) * dt, 2 * np.pi * (0.5 / dt - np.asarray(f)) * dt
    return 20 * BAND_ORDER * EPS * (1.0 / d_lo**2 + 1.0 / d_hi**2)


def impulse_energy(sos, seconds, dt):
    """sum h[k]^2 of the filter's impulse response = 2 dt integral_0^{fs/2} |H|^2 df
    (Parseval), computed in the time domain."""
    impulse = np.zeros(round(seconds / dt))
    impulse[0] = 1.0
    return float(np.sum(signal.sosfilt(sos, impulse) ** 2))


@pytest.fixture(scope="module")
def disturbance(reference):
    return reference.disturbance


@pytest.fixture(scope="module")
def record(disturbance):
    """The design's 16 s record at 1e-4 s, stream 0."""
    return support_wrench(disturbance, stream=0)


# ---------------------------------------------------------------- filter and noise gain


def test_reference_disturbance_is_the_papers_band(disturbance):
    assert disturbance.band == (0.1, 1000.0)
    assert disturbance.duration == 16.0
    assert disturbance.time_step == 1e-4


def test_band_filter_is_the_butterworth_band_pass(disturbance):
    dt = disturbance.time_step
    sos = band_filter(disturbance.band, dt)
    assert sos.shape == (BAND_ORDER, 6)  # 2 N poles in N second-order sections
    f = np.concatenate([np.geomspace(0.01, 4990.0, 300), disturbance.band])
    _, h = signal.sosfreqz(sos, worN=f, fs=1.0 / dt)
    err = np.abs(np.abs(h) ** 2 / butterworth_gain2(f, disturbance.band, dt) - 1.0)
    np.testing.assert_array_less(err, section_roundoff(f, dt))
    # -3 dB at both band edges (the last two points), exact under prewarping
    np.testing.assert_array_less(
        np.abs(np.abs(h[-2:]) ** 2 / 0.5 - 1.0), section_roundoff(f[-2:], dt)
    )


def test_noise_gain_is_the_impulse_response_energy(disturbance):
    # The slowest pole decays as exp(-2 pi f_lo sin(pi / 2N) t) = exp(-0.24 t): after
    # 60 s h^2 is below e^-29 ~ 3e-13 of its start, so the truncated sum is exact to
    # ~1e-13; noise_gain's quadrature of integral |H|^2 claims 1e-6 relative
    dt = disturbance.time_step
    sos = band_filter(disturbance.band, dt)
    np.testing.assert_allclose(noise_gain(sos, dt) ** 2, impulse_energy(sos, 60.0, dt), rtol=1e-6)


@pytest.mark.parametrize("pole", [0.5, 0.9, 0.999])
def test_noise_gain_of_one_pole(pole):
    # y_k = b0 x_k + a y_(k-1): sum h^2 = b0^2 / (1 - a^2) in closed form
    b0, dt = 0.3, 1e-4
    sos = np.array([[b0, 0.0, 0.0, 1.0, -pole, 0.0]])
    np.testing.assert_allclose(noise_gain(sos, dt), b0 / np.sqrt(1.0 - pole**2), rtol=1e-6)


def test_noise_gain_of_a_pass_through_is_one():
    # |H| = 1: 2 dt * (fs / 2) = 1; trapezoid of a constant is exact to round-off
    assert noise_gain(np.array([[1.0, 0.0, 0.0, 1.0, 0.0, 0.0]]), 1e-3) == pytest.approx(
        1.0, rel=1e-12
    )


def test_psd_is_the_closed_form_spectrum(record, disturbance):
    # psd = levels^2 2 dt |H|^2 / (sum h^2): every factor independent of noise_gain's
    # quadrature; tolerance: the gain's 1e-6 (the test above) plus the sections'
    # round-off near z = +-1 (section_roundoff)
    dt = record.dt
    sos = band_filter(disturbance.band, dt)
    f = np.geomspace(0.05, 4000.0, 200)
    expected = (
        2.0
        * dt
        * butterworth_gain2(f, disturbance.band, dt)[:, None]
        / impulse_energy(sos, 60.0, dt)
        * np.array([disturbance.force_rms] * 3 + [disturbance.torque_rms] * 3)[None, :] ** 2
    )
    got = record.psd(f)
    assert got.shape == (200, 6)
    tol = 1e-6 + section_roundoff(f, dt)[:, None]
    np.testing.assert_array_less(np.abs(got / expected - 1.0), np.broadcast_to(tol, got.shape))
    assert record.psd(10.0).shape == (1, 6)


def test_psd_integrates_to_the_levels_squared(record):
    # an independent quadrature: Simpson in u = ln f of f S(f), 0.5 mHz to fs/2;
    # below 0.5 mHz S ~ (f / f_lo)^8 holds < 1e-20 of the power; Simpson with 2e5
    # points across 7 decades is converged (a quarter of the points agrees to 1e-12);
    # what remains is noise_gain's quadrature, claimed below 1e-6
    fs = 1.0 / record.dt
    u = np.linspace(np.log(5e-4), np.log(fs / 2.0), 200001)
    f = np.exp(u)
    power = simpson(record.psd(f) * f[:, None], x=u, axis=0)
    np.testing.assert_allclose(power, record.levels**2, rtol=1e-6)
    np.testing.assert_array_equal(record.levels, [28.0] * 3 + [14.0] * 3)  # the design


# -------------------------------------------------------------- statistics of a record


def equivalent_bandwidth(band, dt):
    """B_e = (integral S)^2 / integral S^2 [Hz] of the closed-form spectrum: a record of
    T seconds estimates the variance with relative variance 1 / (B_e T)."""
    f = np.geomspace(1e-3, 0.49999 / dt, 200001)
    g = butterworth_gain2(f, band, dt)
    return np.trapezoid(g, f) ** 2 / np.trapezoid(g**2, f)


def test_realized_rms_is_the_design_level(record, disturbance):
    # B_e ~ 1150 Hz over T = 16 s: the mean square scatters by 1 / sqrt(B_e T) ~ 0.74 %,
    # the RMS by half, 0.37 %; 5 sigma for each of six independent axes. The start-up
    # transient from rest (milliseconds in band, seconds only for the 0.1 Hz edge that
    # holds 1e-4 of the power) is far inside that.
    assert record.samples == 160000
    np.testing.assert_allclose(record.duration, 16.0, rtol=1e-15)
    b_e = equivalent_bandwidth(disturbance.band, record.dt)
    assert 1000.0 < b_e < 1300.0
    sigma = 0.5 / np.sqrt(b_e * record.duration)
    rms = np.sqrt(np.mean(record.wrench**2, axis=0))
    np.testing.assert_allclose(rms, record.levels, rtol=5 * sigma)
    # the band-pass leaves no mean: the sample mean of a zero-mean process scatters by
    # sqrt(integral G(f) sinc^2(f T) df), 0.14 % of the level here; 5 sigma
    f = np.geomspace(1e-5, 0.49999 / record.dt, 400001)
    g = butterworth_gain2(f, disturbance.band, record.dt)
    sigma_mean = np.sqrt(
        np.trapezoid(g * np.sinc(f * record.duration) ** 2, f) / np.trapezoid(g, f)
    )
    assert 1e-3 < sigma_mean < 2e-3
    np.testing.assert_array_less(np.abs(record.wrench.mean(axis=0)), 5 * sigma_mean * record.levels)


def test_welch_spectrum_agrees_with_psd(record):
    # Welch, Hann, 2000-sample (0.2 s, 5 Hz) segments with 50 % overlap: K = 159
    # averages. Welch (1967): the variance of a bin is (1 + 2 rho^2) / K with rho =
    # 0.167 for Hann at 50 %, so each bin is ~chi^2 with nu = 2 K / 1.056 degrees of
    # freedom. Compared on 20 Hz - 3 kHz (the 0.1 Hz edge is not resolved by 5 Hz bins).
    nperseg = 2000
    f, p = signal.welch(record.wrench, fs=1.0 / record.dt, nperseg=nperseg, axis=0)
    k = (record.samples - nperseg) // (nperseg // 2) + 1
    nu = 2 * k / 1.056
    band = (f >= 20.0) & (f <= 3000.0)
    ratio = p[band] / record.psd(f[band])
    # every bin within the chi^2 quantiles at a total tail probability of 1e-6
    tail = 1e-6 / ratio.size
    lo, hi = stats.chi2.ppf([tail / 2, 1 - tail / 2], nu) / nu
    assert lo < ratio.min() and ratio.max() < hi, (ratio.min(), ratio.max(), lo, hi)
    # the band mean of the ratio per axis: M bins, adjacent Hann bins correlated
    # (|rho|^2 = 4/9 at one bin, 1/36 at two) raise the variance by 1 + 2 (4/9 + 1/36)
    m = ratio.shape[0]
    sigma = np.sqrt(1.056 / k * (1 + 2 * (4 / 9 + 1 / 36)) / m)
    np.testing.assert_allclose(ratio.mean(axis=0), 1.0, rtol=0, atol=5 * sigma)
    # and the stop band is there: from three times the upper edge on, the prototype
    # gives |H|^2 < 1 / (1 + 3^8) ~ 1.5e-4 of the band (warping only lowers it)
    assert np.all(p[f >= 3000.0].mean(axis=0) < 1e-3 * p[band & (f < 500.0)].mean(axis=0))


def test_axes_and_streams_are_independent(record, disturbance):
    # the sample correlation of two independent processes with spectrum S scatters by
    # 1 / sqrt(2 B_e T) ~ 0.5 %: 5 sigma
    b_e = equivalent_bandwidth(disturbance.band, record.dt)
    bound = 5.0 / np.sqrt(2 * b_e * record.duration)
    other = support_wrench(disturbance, stream=1)
    corr = np.corrcoef(np.hstack([record.wrench, other.wrench]), rowvar=False)
    off = corr[~np.eye(12, dtype=bool)]
    assert np.max(np.abs(off)) < bound, np.max(np.abs(off))


def test_same_stream_same_wrench_other_stream_other_wrench(disturbance):
    a = support_wrench(disturbance, stream=3, duration=0.5)
    b = support_wrench(disturbance, stream=3, duration=0.5)
    c = support_wrench(disturbance, stream=4, duration=0.5)
    np.testing.assert_array_equal(a.wrench, b.wrench)
    assert not np.any(a.wrench == c.wrench)
    assert (a.seed, a.stream, c.stream) == (2188, 3, 4)
    # another seed in the design is another process realization too
    d = support_wrench(replace(disturbance, seed=1), stream=3, duration=0.5)
    assert not np.any(a.wrench == d.wrench)
    # a shorter record at the same step is the start of the longer one (causal filter)
    e = support_wrench(disturbance, stream=3, duration=0.25)
    np.testing.assert_array_equal(e.wrench, a.wrench[: e.samples])


def test_duration_and_step_override_the_design(disturbance):
    w = support_wrench(disturbance, stream=0, duration=0.01234, dt=2e-4)
    assert w.dt == 2e-4
    assert w.samples == 62  # round(0.01234 / 2e-4) = round(61.7)
    np.testing.assert_allclose(w.duration, 62 * 2e-4, rtol=1e-15)
    assert w.wrench.shape == (62, 6)
    assert w.band == disturbance.band


# --------------------------------------------------------------- moved to the origin


def test_at_base_origin_adds_the_moment_of_the_force():
    rng = np.random.default_rng(12)
    w = rng.normal(size=(25, 6))
    point = np.array([0.2, -0.5, 1.3])  # [m]
    moved = at_base_origin(w, point)
    np.testing.assert_array_equal(moved[:, :3], w[:, :3])
    # r x F written out component by component
    fx, fy, fz = w[:, 0], w[:, 1], w[:, 2]
    rx, ry, rz = point
    moment = np.stack([ry * fz - rz * fy, rz * fx - rx * fz, rx * fy - ry * fx], axis=1)
    np.testing.assert_allclose(moved[:, 3:], w[:, 3:] + moment, rtol=0, atol=1e-15)
    np.testing.assert_allclose(moved[:, 3:], w[:, 3:] + np.cross(point, w[:, :3]), atol=1e-15)
    # the same power on any rigid motion: F . (v_o + omega x r) + tau . omega at the
    # point equals F . v_o + tau_o . omega at the origin (round-off of O(1) sums)
    v_o, omega = rng.normal(size=(2, 3))
    v_point = v_o + np.cross(omega, point)
    power_point = w[:, :3] @ v_point + w[:, 3:] @ omega
    power_origin = moved[:, :3] @ v_o + moved[:, 3:] @ omega
    np.testing.assert_allclose(power_origin, power_point, rtol=0, atol=1e-14)
    # a force at the origin needs no moment
    np.testing.assert_array_equal(at_base_origin(w, np.zeros(3)), w)


# ---------------------------------------------------------------------------- refusals


@pytest.mark.parametrize("value", [0.0, -1.0, np.nan, np.inf, -np.inf])
def test_check_positive_refuses(value):
    with pytest.raises(ParameterError, match=r"must be positive and finite \[s\]") as info:
        check_positive("time step", value, "s")
    assert info.value.parameter == "time step"


def test_check_positive_accepts():
    assert check_positive("x", 3, "m") == 3.0
    assert type(check_positive("x", np.float32(0.25), "m")) is float


@pytest.mark.parametrize(
    ("kwargs", "parameter", "match"),
    [
        ({"dt": 0.0}, "time step", "positive and finite"),
        ({"dt": -1e-4}, "time step", "positive and finite"),
        ({"dt": np.nan}, "time step", "positive and finite"),
        ({"dt": np.inf}, "time step", "positive and finite"),
        ({"duration": 0.0}, "duration", "positive and finite"),
        ({"duration": -16.0}, "duration", "positive and finite"),
        ({"duration": np.nan}, "duration", "positive and finite"),
        ({"duration": np.inf}, "duration", "positive and finite"),
        ({"duration": 1e-4}, "duration", "shorter than two time steps"),
        ({"duration": 1.4e-4}, "duration", "shorter than two time steps"),
        ({"dt": 1e-3}, "disturbance band", "Nyquist"),  # fs / 2 = 500 Hz < 1000 Hz
    ],
)
def test_support_wrench_refuses(disturbance, kwargs, parameter, match):
    with pytest.raises(ParameterError, match=match) as info:
        support_wrench(disturbance, stream=0, **kwargs)
    assert info.value.parameter == parameter


def test_support_wrench_refuses_a_bad_design_step_or_duration(disturbance):
    with pytest.raises(ParameterError, match="positive and finite") as info:
        support_wrench(replace(disturbance, time_step=0.0), stream=0)
    assert info.value.parameter == "time step"
    with pytest.raises(ParameterError, match="positive and finite") as info:
        support_wrench(replace(disturbance, duration=-1.0), stream=0)
    assert info.value.parameter == "duration"


@pytest.mark.parametrize(
    "band", [(0.0, 100.0), (-1.0, 100.0), (100.0, 10.0), (50.0, 50.0), (10.0, 5000.0)]
)
def test_band_filter_refuses(band):
    # dt = 1e-4: Nyquist 5000 Hz, so the upper edge must be below it
    with pytest.raises(ParameterError, match=r"need 0 < low < high < 5000 Hz") as info:
        band_filter(band, 1e-4)
    assert info.value.parameter == "disturbance band"
    assert info.value.value == list(band)


@pytest.mark.parametrize("value", ["abc", None, [1.0, 2.0]])
def test_check_positive_refuses_what_is_not_a_number(value):
    with pytest.raises(ParameterError, match="must be a number"):
        check_positive("duration", value, "s")


def test_at_base_origin_refuses_bad_shapes():
    with pytest.raises(ParameterError, match="wrench"):
        at_base_origin(np.zeros(6), np.zeros(3))
    with pytest.raises(ParameterError, match="point"):
        at_base_origin(np.zeros((4, 6)), np.zeros(2))
