"""The loop's real limits (psm.control.limits, psm.control.noise, ``[control.limits]``)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from psm.control import feedforward as ff
from psm.control import iff
from psm.control import limits as lm
from psm.control import noise as nz
from psm.control.base import FORCES, DiscreteStateSpace, LinearController
from psm.design import design_from_dict, reference_design
from psm.design.schema import Limits
from psm.errors import DesignError, ParameterError
from psm.model import sensors
from psm.model.dynamics import appendix_a_model
from psm.signals import jitter
from psm.signals.timedomain import Measurement

DT = 2e-4  # the loops' step [s]: Nyquist 2.5 kHz, above the paper's 1 kHz stop edge

#: The reference design's limits with a force limit no run here reaches.
LIMITS = dataclasses.replace(reference_design().control.limits, force_limit=1e9)


@pytest.fixture(scope="module")
def linear(reference):
    return appendix_a_model(reference, np.radians([8.5, 0.0, 0.0])).linear


def _static(reads, gain) -> LinearController:
    """A memoryless controller ``F = gain u`` on the groups ``reads``."""
    m = sum(s for _, s in reads)
    r = DiscreteStateSpace(
        np.zeros((0, 0)), np.zeros((0, m)), np.zeros((3, 0)), gain, DT, reads, FORCES
    )
    return LinearController(r)


def _measurement(k: int, rng: np.random.Generator) -> Measurement:
    return Measurement(k * DT, *rng.normal(size=(3, 6)), *rng.normal(size=(3, 3)))


# -- noise ---------------------------------------------------------------------------------


def test_noise_sd_and_its_stream():
    """Each sample's standard deviation is ``density sqrt(1/(2 dt))`` (white to Nyquist):
    the sample standard deviation of 20000 draws per channel, whose relative standard
    error is ``1/sqrt(2 N)`` = 0.5 %, within 4 of those (2 %); a sqrt(2) error in the
    formula is 41 %. The same (seed, stream) twice gives the same draws, ``reset``
    restarts them, another stream or seed differs, and so does the disturbance's stream
    of the same seed and stream (``default_rng([seed, stream])``)."""
    reads = (("base_acc", 6), ("fine", 3), ("fine_velocity", 3))
    dens = lm.sensor_noise(LIMITS, reads, np.diag([5e4, 6e4, 7e4]))
    want = np.r_[[LIMITS.accelerometer_noise] * 3, [LIMITS.angular_acceleration_noise] * 3,
                 LIMITS.force_sensor_noise / np.array([5e4, 6e4, 7e4]), np.zeros(3)]  # fmt: skip
    np.testing.assert_allclose(dens, want, rtol=1e-15)
    ctrl = _static(reads, np.zeros((3, 12)))
    w = lm.Limited(ctrl, LIMITS, dens, seed=2188, stream=3)
    np.testing.assert_allclose(w.sd, want / np.sqrt(2.0 * DT), rtol=1e-15)
    draws = np.array([w.draw() for _ in range(20000)])
    live = w.sd > 0
    np.testing.assert_allclose(draws[:, live].std(axis=0), w.sd[live], rtol=0.02)
    assert np.all(draws[:, ~live] == 0.0)
    w.reset()
    again = np.array([w.draw() for _ in range(100)])
    np.testing.assert_array_equal(again, draws[:100])
    twin = lm.Limited(ctrl, LIMITS, dens, seed=2188, stream=3)
    np.testing.assert_array_equal(np.array([twin.draw() for _ in range(100)]), draws[:100])
    disturbance = np.random.default_rng([2188, 3]).standard_normal((100, w.sd.size)) * w.sd
    assert np.abs(disturbance - draws[:100]).max() > 0.1 * w.sd.max()  # not the disturbance's
    for seed, stream in ((2188, 4), (2189, 3)):
        other = lm.Limited(ctrl, LIMITS, dens, seed=seed, stream=stream)
        assert np.abs(np.array([other.draw() for _ in range(100)]) - draws[:100]).max() > 0.1 * (
            w.sd.max()
        )


def test_the_noise_reaches_the_controller_and_only_the_noisy_groups():
    """A static controller ``F = G u`` (through the coil's lag: its feedthrough ``1 -
    beta`` times ``G (u + n)`` plus its state): the stepped wrapper against the
    lag's recursion fed ``G (u + n)`` with the wrapper's own recorded noise ``n``, to
    round-off (1e-12 of the peak force); ``fine_velocity`` has no stated sensor and is
    read as measured."""
    reads = (("base_acc", 6), ("fine", 3), ("fine_velocity", 3))
    rng = np.random.default_rng(5)
    gain = rng.normal(size=(3, 12))
    w = lm.Limited(_static(reads, gain), LIMITS, lm.sensor_noise(LIMITS, reads, [5e4] * 3), 1, 0)
    assert np.all(w.sd[9:] == 0.0) and np.all(w.sd[:9] > 0.0)
    lag = lm.coil_lag(LIMITS.coil_bandwidth, DT)
    x = np.zeros(3)
    got, want = [], []
    for k in range(50):
        m = _measurement(k, rng)
        got.append(w.step(m))
        u = np.concatenate([m.base_acceleration, m.fine, m.fine_velocity]) + w.last_noise
        want.append(lag.c @ x + lag.d @ gain @ u)
        x = lag.a @ x + lag.b @ gain @ u
    got, want = np.array(got), np.array(want)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


# -- the coil -----------------------------------------------------------------------------


def test_lag_step_response_is_the_exact_first_order_one():
    """A held command ``u0`` from rest: the force over step ``k`` is the mean of ``u0 (1 -
    e^(-w t))`` over ``[k dt, (k+1) dt]``, ``u0 (1 - e^(-w k dt) (1 - e^(-w dt)) / (w
    dt))``, to round-off (1e-13 of ``u0``); the delivered force tends to ``u0``."""
    u0 = np.array([1.0, -2.0, 0.5])
    w = lm.Limited(_static((("fine", 3),), np.eye(3)), LIMITS, np.zeros(3), 0, 0)
    om = 2.0 * np.pi * LIMITS.coil_bandwidth
    k = np.arange(40)
    want = u0 * (1.0 - np.exp(-om * k * DT) * (1.0 - np.exp(-om * DT)) / (om * DT))[:, None]
    m = Measurement(0.0, np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(3), u0)
    got = np.array([w.step(m) for _ in k])
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-13)
    # a lag (an instant coil would deliver u0 at once), then settled
    assert got[0, 0] < 0.9 * u0[0] and abs(got[-1, 0] - 1.0) < 1e-10


def test_saturation_clips_at_the_limit_and_counts_the_steps():
    """A command ramp through the limit: the delivered force is the lag's (as
    unlimited) wherever that is within the limit, the limit itself elsewhere, and
    :attr:`saturated_steps` counts the steps where a leg was clipped; the lag state
    runs on unclipped (the saturation is not linearized)."""
    limit = 10.0
    lim = dataclasses.replace(LIMITS, force_limit=limit)
    ramp = np.linspace(0.0, 30.0, 60)
    free = lm.Limited(_static((("fine", 3),), np.eye(3)), LIMITS, np.zeros(3), 0, 0)
    cut = lm.Limited(_static((("fine", 3),), np.eye(3)), lim, np.zeros(3), 0, 0)

    def m(r):
        return Measurement(0.0, np.zeros(6), np.zeros(6), np.zeros(6), np.zeros(3),
                           np.array([r, -r, 0.5 * r]))  # fmt: skip

    f_free = np.array([free.step(m(r)) for r in ramp])
    f_cut = np.array([cut.step(m(r)) for r in ramp])
    np.testing.assert_allclose(f_cut, np.clip(f_free, -limit, limit), rtol=0, atol=1e-12)
    assert np.abs(f_cut).max() == limit
    assert cut.saturated_steps == int(np.sum(np.any(np.abs(f_free) > limit, axis=1))) > 10
    assert cut.steps == ramp.size and free.saturated_steps == 0
    cut.reset()
    assert cut.saturated_steps == 0 and cut.steps == 0


# -- the analytic loop --------------------------------------------------------------------


def _hand_loop(ss, ctrl, w):
    """The engines' loop stepped by hand (tests/test_control.py's, with the fine-leg
    rates measured): semi-implicit Euler on the second-order form, the controller's own
    ``step`` on a :class:`Measurement` of the sampled base, base velocity, the base
    acceleration over the previous step, the fine legs and their rates; its forces held
    over the step. Platform rotation after each step."""
    n = ss.a.shape[0] // 2
    low, b_low = ss.a[n:], ss.b[n:]
    c_th = ss.c[ss.output("platform")]
    q, v, acc = np.zeros(n), np.zeros(n), np.zeros(6)
    out, noise = np.empty((w.shape[0], 3)), []
    for k in range(w.shape[0]):
        m = Measurement(k * DT, q[3:9], v[3:9], acc, c_th[:, :n] @ q, q[:3], v[:3])
        f = np.asarray(ctrl.step(m), dtype=float)
        noise.append(ctrl.last_noise)
        v_new = v + DT * (low @ np.concatenate([q, v]) + b_low @ np.concatenate([w[k], f]))
        acc = (v_new[3:9] - v[3:9]) / DT
        q, v = q + DT * v_new, v_new
        out[k] = c_th[:, :n] @ q
    return out, np.array(noise)


@pytest.mark.parametrize("which", ["paper", "paper, 2 steps late", "iff"])
def test_the_limited_loop_is_its_realization_with_the_noise_input(reference, linear, which):
    """The wrapped controller (noise, coil lag; no saturation) stepped in the hand loop
    against :func:`psm.control.noise.simulate_noise` of its :func:`noise_loop` (the
    realization with the lag in series, the noise through
    :func:`psm.control.loop.discrete_noise_input`) fed the wrapper's recorded noise and
    the same wrench: round-off of the same products in other orders over 400 steps,
    bound 1e-12 of the peak (measured 5e-15 for the paper's, 1e-14 for the IFF). With
    the controller's own delay the wrapper steps the buffer before the lag, the analytic
    loop puts it after (both linear: they commute). Without
    the noise input (noise zeroed in the prediction) the error is order one, without the
    lag 2e-3 (paper) and 8e-3 (IFF) of the peak, both checked above 1e-3."""
    ss = sensors.sensed_realization(linear)
    if which.startswith("paper"):
        inner = ff.DiscreteFeedforward(ff.gains(linear, "Appendix A"), reference.control, DT)
        if which.endswith("late"):  # the buffer before the lag; the loop puts it after
            inner = LinearController(inner.realization(), 2)
    else:
        inner = iff.design(linear).controller(linear, DT)
    dens = lm.sensor_noise(LIMITS, inner.reads, linear.k_f)
    w = lm.Limited(inner, LIMITS, dens, seed=2188, stream=7)
    wrench = np.random.default_rng(9).normal(size=(400, 6)) * 1e-3
    want, noise = _hand_loop(ss, w, wrench)
    assert w.saturated_steps == 0
    loop = nz.noise_loop(ss, w, dens, DT)
    got = nz.simulate_noise(loop, noise, wrench)
    peak = np.abs(want).max(axis=0)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * peak.max())
    quiet = nz.simulate_noise(loop, np.zeros_like(noise), wrench)
    assert np.abs(quiet - want).max() > 0.1 * peak.max()
    unlagged = nz.noise_loop(ss, inner, dens, DT)
    assert np.abs(nz.simulate_noise(unlagged, noise, wrench) - want).max() > 1e-3 * peak.max()


def test_parseval_with_noise_against_a_seeded_record(linear):
    """The platform RMS from the force sensor's noise alone under IFF (the coil lag
    in), predicted by Parseval (:func:`noise_psd` on 2000 log-spaced frequencies from
    1e-5 Hz to Nyquist) against the loop stepped 60 s with the
    wrapper's seeded noise, the first 10 s dropped (the slowest closed-loop mode, the
    IFF's 0.4 Hz corner, has settled to e^-25). Tolerance: 4 standard deviations of the
    RMS of a 50 s record, from the predicted spectrum (:func:`psm.signals.jitter.predict_rms`,
    Bendat and Piersol: 5.7 % here, so 23 %; measured 0.89-1.02 of the prediction); a
    noise sd off by sqrt(2) is 41 %. The
    grid's own error (trapezoid) is below 1e-4, checked against a grid twice as fine
    (measured 5e-6)."""
    ss = sensors.sensed_realization(linear)
    inner = iff.design(linear).controller(linear, DT)
    dens = lm.sensor_noise(LIMITS, inner.reads, linear.k_f)
    w = lm.Limited(inner, LIMITS, dens, seed=2188, stream=11)
    loop = nz.noise_loop(ss, w, dens, DT)

    def grid(n):
        return np.geomspace(1e-5, loop.nyquist, n)

    record, settle = 50.0, 10.0
    f = grid(2000)
    pred = jitter.predict_rms(f, nz.noise_psd(loop, f), record)
    fine = grid(4000)
    finer = jitter.predict_rms(fine, nz.noise_psd(loop, fine), record)
    np.testing.assert_allclose(pred.rms, finer.rms, rtol=1e-4)
    n = round((record + settle) / DT)
    noise = np.array([w.draw() for _ in range(n)])
    y = nz.simulate_noise(loop, noise)[round(settle / DT) :]
    got = jitter.rms(y)
    assert np.all(pred.relative_spread < 0.08), pred.relative_spread
    np.testing.assert_allclose(got, pred.rms, rtol=float(4.0 * pred.relative_spread.max()))


# -- bad input ----------------------------------------------------------------------------


def test_wrapper_refusals():
    c = _static((("fine", 3),), np.eye(3))
    with pytest.raises(ParameterError, match="noise"):
        lm.Limited(c, LIMITS, np.zeros(4), 0, 0)
    with pytest.raises(ParameterError, match="noise"):
        lm.Limited(c, LIMITS, {"base_acc": 1e-5}, 0, 0)  # not read
    with pytest.raises(ParameterError, match="noise density"):
        lm.Limited(c, LIMITS, -np.ones(3), 0, 0)
    with pytest.raises(ParameterError, match="seed"):
        lm.Limited(c, LIMITS, np.zeros(3), -1, 0)
    with pytest.raises(ParameterError, match="coil_bandwidth"):
        lm.Limited(c, dataclasses.replace(LIMITS, coil_bandwidth=0.0), np.zeros(3), 0, 0)
    with pytest.raises(ParameterError, match="force_limit"):
        lm.Limited(c, dataclasses.replace(LIMITS, force_limit=np.nan), np.zeros(3), 0, 0)
    with pytest.raises(ParameterError, match="inner"):
        lm.Limited(lambda t, m: np.zeros(3), LIMITS, np.zeros(3), 0, 0)  # type: ignore[arg-type]
    with pytest.raises(ParameterError, match="k_f"):
        lm.sensor_noise(LIMITS, (("fine", 3),), [1.0, 0.0, 1.0])
    w = lm.Limited(c, LIMITS, np.zeros(3), 0, 0)
    mapped = lm.Limited(c, LIMITS, {"fine": 1e-9}, 0, 0)
    np.testing.assert_allclose(mapped.density, [1e-9] * 3, rtol=0)
    assert w.realization() is not None


# -- the design file ----------------------------------------------------------------------


def test_reference_limits_are_read_in_si(reference):
    lim = reference.control.limits
    assert isinstance(lim, Limits)
    np.testing.assert_allclose(lim.accelerometer_noise, 3.0 * 9.80665e-6, rtol=1e-15)
    assert lim.force_limit == 100.0 and lim.coil_bandwidth == 2000.0
    assert all(getattr(lim, f"{k}_source").strip() for k, _ in LIMIT_KEYS)


LIMIT_KEYS = (
    ("accelerometer_noise", 1e-5),
    ("angular_acceleration_noise", 1e-4),
    ("force_sensor_noise", 1e-5),
    ("force_limit", 50.0),
    ("coil_bandwidth", 1000.0),
)


def test_absent_limits_are_the_ideal_loop_and_keep_the_content_hash(reference_tables):
    """Without ``[control.limits]`` the design has none, and its content hash is that of
    the design before the field existed (``limits`` is left out of the canonical form
    when ``None``); with limits the hash differs, and differs again for another value."""
    bare = reference_tables
    del bare["control"]["limits"]
    design = design_from_dict(bare)
    assert design.control.limits is None
    from psm.design.schema import _canonical_fields

    assert "limits" not in _canonical_fields(design.control)
    assert "limits=" in _canonical_fields(reference_design().control)
    assert design.content_hash != reference_design().content_hash
    other = dataclasses.replace(
        reference_design(),
        control=dataclasses.replace(
            reference_design().control,
            limits=dataclasses.replace(reference_design().control.limits, force_limit=99.0),
        ),
    )
    assert other.content_hash != reference_design().content_hash


@pytest.mark.parametrize(
    ("key", "value", "rule"),
    [
        ("accelerometer_noise", -1e-6, "must be >= 0"),
        ("force_sensor_noise", "2e-5 N/Hz", "unknown unit"),
        ("accelerometer_noise", "3 N/sqrt(Hz)", "is a force_density"),
        ("force_limit", 0.0, "must be positive"),
        ("coil_bandwidth", -5.0, "must be positive"),
        ("force_limit_source", "  ", "state where the value comes from"),
        ("coil_bandwidth_source", 3, "expected a string"),
        ("force_limits", 1.0, "unknown field"),
    ],
)
def test_bad_limits_are_named(reference_tables, key, value, rule):
    tables = reference_tables
    tables["control"]["limits"][key] = value
    with pytest.raises(DesignError, match=rule) as err:
        design_from_dict(tables)
    assert f"control.limits.{key}" in str(err.value)


def test_a_missing_source_is_named(reference_tables):
    tables = reference_tables
    del tables["control"]["limits"]["accelerometer_noise_source"]
    with pytest.raises(DesignError, match=r"control\.limits\.accelerometer_noise_source"):
        design_from_dict(tables)


# -- the record's expectation from rest ---------------------------------------------------


def test_from_rest_tends_to_parseval_where_the_noise_settles(linear):
    """The IFF's force-sensor noise (the coil lag in): the expected mean square from rest
    (psm.control.noise.from_rest_mean_square, the impulse response's energy summed in
    time) over 10-20 s against Parseval's integral of noise_psd (the same loop's response
    in frequency, 2000 log-spaced points from 1e-5 Hz to Nyquist): Parseval's theorem,
    two independent paths. What separates them: the start's transient, the slowest
    closed-loop mode (the IFF's 0.4 Hz corner) settled to e^-25 by 10 s, and the grid's
    trapezoid error, below 1e-4 (test_parseval_with_noise_against_a_seeded_record);
    bound 1e-3 of the mean square (measured 4e-6). The Schur path of noise_psd meets
    the LU path above 0.1 Hz to 1e-8 of its peak (two backward-stable solves of a
    41-state system times its condition; measured 1.6e-9); below, both are
    ill-conditioned near the loop's poles at z = 1 and part by up to 3e-2 of the peak at
    1e-5 Hz, so the claims' grid starts at 1e-3 Hz, where the two integrals agree to
    1e-6 (measured 2e-8)."""
    ss = sensors.sensed_realization(linear)
    inner = iff.design(linear).controller(linear, DT)
    dens = lm.sensor_noise(LIMITS, inner.reads, linear.k_f)
    w = lm.Limited(inner, LIMITS, dens, seed=2188, stream=11)
    loop = nz.noise_loop(ss, w, dens, DT)
    f = np.geomspace(1e-5, loop.nyquist, 2000)
    g = nz.noise_psd(loop, f)
    g_schur = nz.noise_psd(loop, f, schur=True)
    high = f > 0.1
    np.testing.assert_allclose(g_schur[high], g[high], rtol=0, atol=1e-8 * g.max())
    grid = f >= 1e-3
    np.testing.assert_allclose(np.trapezoid(g_schur[grid], f[grid], axis=0),
                               np.trapezoid(g[grid], f[grid], axis=0), rtol=1e-6)  # fmt: skip
    parseval = np.trapezoid(g, f, axis=0)
    got = nz.from_rest_mean_square(loop, round(20.0 / DT), round(10.0 / DT))
    np.testing.assert_allclose(got, parseval, rtol=1e-3)


def test_from_rest_is_the_feedforwards_drift(reference, linear):
    """The paper's feedforward makes the platform follow its estimate of the base's
    attitude, the measured angular acceleration integrated twice: the angular
    accelerometers' noise (one-sided density G, two-sided G/2) becomes the platform's
    error, a double integral of white noise, with ``E[theta^2(t)] = (G/2) t^3 / 3`` from
    rest, so ``(G/2) (T^4 - t0^4) / (12 (T - t0))`` over a window [t0, T]. Against
    from_rest_mean_square of the loop with every sensor's noise, over 1-4 s: what the
    formula leaves out is the 1e-4 Hz high-pass (2 pi 1e-4 Hz * 4 s = 2.5e-3), the
    trapezoidal integrators' step (dt / t, 2e-4), the linear accelerometers' share and
    the suspension's quasi-static lag behind the command (the drift's power sits near
    1/T = 0.25 Hz, against the 4.3 Hz modes: (0.25/4.3)^2 = 3.4e-3); bound 1 % of the
    mean square (measured 0.17-0.19 %). Parseval's stationary
    integral on the claims' grid (1e-3 Hz up) is ~6e4 times larger: the record holds a
    drift, not a sample of that spectrum."""
    ss = sensors.sensed_realization(linear)
    inner = ff.DiscreteFeedforward(ff.gains(linear, "Appendix A"), reference.control, DT)
    dens = lm.sensor_noise(LIMITS, inner.reads, linear.k_f)
    w = lm.Limited(inner, LIMITS, dens, seed=2188, stream=7)
    loop = nz.noise_loop(ss, w, dens, DT)
    t0, t1 = 1.0, 4.0
    got = nz.from_rest_mean_square(loop, round(t1 / DT), round(t0 / DT))
    g = LIMITS.angular_acceleration_noise**2
    want = 0.5 * g * (t1**4 - t0**4) / (12.0 * (t1 - t0))
    np.testing.assert_allclose(got, want, rtol=0.01)
    f = np.geomspace(1e-3, loop.nyquist, 4000)
    stationary = np.trapezoid(nz.noise_psd(loop, f, schur=True), f, axis=0)
    assert np.all(stationary > 1e3 * got)
