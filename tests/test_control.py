"""The controller interface (psm.control.base), the loop around a linear controller
(psm.control.loop) and the wrappers (psm.control.wrappers)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from psm.control import feedforward as ff
from psm.control import loop as cl
from psm.control import wrappers as wr
from psm.control.base import FORCES, Controller, DiscreteStateSpace, LinearController
from psm.errors import ParameterError
from psm.model import stability as st
from psm.model.dynamics import appendix_a_model
from psm.signals.timedomain import Measurement

DT = 1e-4


@pytest.fixture(scope="module")
def linear(reference):
    return appendix_a_model(reference, np.radians([8.5, 0.0, 0.0])).linear


@pytest.fixture(scope="module")
def gains(linear):
    return ff.gains(linear, "Appendix A")


def _random_realization(rng: np.random.Generator, n: int, reads) -> DiscreteStateSpace:
    m = sum(s for _, s in reads)
    a = rng.normal(size=(n, n))
    a *= 0.9 / max(abs(np.linalg.eigvals(a)))  # stable
    return DiscreteStateSpace(
        a, rng.normal(size=(n, m)), rng.normal(size=(3, n)), rng.normal(size=(3, m)), DT,
        reads, FORCES,
    )  # fmt: skip


def _measurements(rng: np.random.Generator, n: int) -> list[Measurement]:
    return [
        Measurement(k * DT, *rng.normal(size=(3, 6)), rng.normal(size=3), rng.normal(size=3))
        for k in range(n)
    ]


def test_frequency_response_of_a_first_order_section():
    """``x+ = a x + b u``, ``y = c x + d u``: ``H(z) = c b / (z - a) + d`` in closed form."""
    a, b, c, d = 0.7, 2.0, -1.5, 0.25
    r = DiscreteStateSpace([[a]], [[b]], [[c]], [[d]], DT, (("u", 1),), (("y", 1),))
    f = np.array([1.0, 100.0, 2000.0])
    z = np.exp(2j * np.pi * f * DT)
    np.testing.assert_allclose(r.frequency_response(f)[:, 0, 0], c * b / (z - a) + d, rtol=1e-14)


def test_linear_controller_steps_its_realization_as_dlsim():
    """The per-step update against scipy.signal.dlsim of the same (A, B, C, D) from rest:
    two implementations of one recursion, round-off of 6-state products (1e-12)."""
    rng = np.random.default_rng(3)
    reads = (("base", 6), ("base_acc", 6))
    r = _random_realization(rng, 6, reads)
    ctrl = LinearController(r)
    ms = _measurements(rng, 50)
    got = np.array([ctrl(m.t, m) for m in ms])
    u = np.array([np.concatenate([m.base, m.base_acceleration]) for m in ms])
    _, want, _ = signal.dlsim((r.a, r.b, r.c, r.d, DT), u)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    ctrl.reset()
    np.testing.assert_allclose(ctrl.step(ms[0]), want[0], rtol=0, atol=1e-12 * np.abs(want).max())


def test_linear_controller_delays_its_forces():
    """``LinearController(r, 3)`` returns zeros for 3 steps, then the undelayed
    controller's forces 3 steps late (the buffer passes them unchanged: exact), and its
    loop is the undelayed loop with the buffer (:func:`cl.discrete_loop` with 3)."""
    rng = np.random.default_rng(4)
    r = _random_realization(rng, 4, (("base_acc", 6),))
    ms = _measurements(rng, 20)
    plain = LinearController(r)
    p = np.array([plain.step(m) for m in ms])
    late = LinearController(r, 3)
    want = np.vstack([np.zeros((3, 3)), p[:-3]])
    np.testing.assert_array_equal(np.array([late.step(m) for m in ms]), want)
    late.reset()
    np.testing.assert_array_equal(np.array([late.step(m) for m in ms]), want)
    with pytest.raises(ParameterError, match="delay_steps"):
        LinearController(r, -1)


@pytest.mark.parametrize("ideal", [False, True])
def test_feedforward_is_its_realization(reference, gains, ideal):
    """The paper's controller stepped as itself and as a LinearController of its
    realization: what this checks is LinearController's stepping, the read groups
    concatenated in :attr:`LinearController.measured`'s order (``base``, ``base_velocity``,
    ``base_acc`` for the ideal one) against the paper's own step, which forms the same
    products. It is nearly a self-check (the realization is the paper's own matrices);
    the independent check of the realization is
    :func:`test_sampled_response_from_the_realization` (against the scalar zpk form)."""
    rng = np.random.default_rng(5)
    paper = ff.DiscreteFeedforward(gains, reference.control, DT, ideal=ideal)
    generic = LinearController(paper.realization())
    assert isinstance(paper, Controller) and generic.reads == paper.reads
    for m in _measurements(rng, 30):
        np.testing.assert_allclose(generic.step(m), paper.step(m), rtol=1e-14, atol=0)


@pytest.mark.parametrize("ideal", [False, True])
def test_sampled_response_from_the_realization(reference, gains, ideal):
    """The engine-sampled controller from the generic realization (a 78-state solve at
    ``z``) against the paper's scalar form (zpk filters, :func:`ff.sampled_controller`):
    round-off of the solve, ~78 eps of the peak; 1e-12."""
    paper = ff.DiscreteFeedforward(gains, reference.control, DT, ideal=ideal)
    f = np.array([0.1, 3.0, 40.0, 400.0, 3000.0])
    want = ff.sampled_controller(paper, f)
    got = cl.sampled_response(LinearController(paper.realization()), f)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


def _hand_loop(ss, ctrl, w, delay):
    """The engines' loop stepped by hand: semi-implicit Euler written out on the second-order
    form (``v+ = v + dt (A_q q + A_v v + B_u u)``, ``q+ = q + dt v+``), the controller's own
    :meth:`step` on a :class:`Measurement` of the sampled base, base velocity and the base
    acceleration as the velocity difference over the previous step, its forces through a
    queue of ``delay`` steps and held over the step. Platform rotation and base motion
    after each step, and the largest velocity seen (for the round-off bound)."""
    n = ss.a.shape[0] // 2
    low, b_low = ss.a[n:], ss.b[n:]
    c_th = ss.c[ss.output("platform")]
    q, v, acc = np.zeros(n), np.zeros(n), np.zeros(6)
    queue = [np.zeros(3)] * delay
    out, v_max = np.empty((w.shape[0], 9)), 0.0
    for k in range(w.shape[0]):
        base = q[3:9]  # ss's base rows pick q_b (psm.model.stability.realization)
        m = Measurement(k * DT, base, v[3:9], acc, c_th[:, :n] @ q, q[:3])
        queue.append(np.asarray(ctrl.step(m), dtype=float))
        f = queue.pop(0)
        v_new = v + DT * (low @ np.concatenate([q, v]) + b_low @ np.concatenate([w[k], f]))
        acc = (v_new[3:9] - v[3:9]) / DT
        q, v = q + DT * v_new, v_new
        v_max = max(v_max, float(np.abs(v).max()))
        out[k, :3], out[k, 3:] = c_th[:, :n] @ q, q[3:9]
    return out, v_max


@pytest.mark.parametrize("ideal", [False, True])
@pytest.mark.parametrize("delay", [0, 2])
def test_discrete_loop_against_the_loop_stepped_by_hand(reference, gains, linear, ideal, delay):
    """:func:`cl.discrete_loop` (the controller's realization assembled into one matrix)
    against the loop stepped by hand (:func:`_hand_loop`: the plant's recursion written
    out, the paper's controller stepping itself, a queue for the delay). They differ by
    round-off: the same products summed in other orders over 400 steps of a ~90-state
    loop, plus the hand loop's acceleration as a velocity difference (``eps |v| / dt``,
    checked below 1e-14 of the acceleration's peak). Bound 1e-11 of each output's peak
    (measured 2.3e-13 for the ideal controller, 5e-14 for the paper's; one step of delay
    too many or too few gives 0.16 to 1)."""
    ss = st.realization(linear)
    w = np.random.default_rng(7).normal(size=(400, 6))
    paper = ff.DiscreteFeedforward(gains, reference.control, DT, ideal=ideal)
    want, v_max = _hand_loop(ss, paper, w, delay)
    got = np.hstack(cl.simulate_discrete_loop(cl.discrete_loop(ss, paper, DT, delay), w))
    acc_peak = np.abs(np.diff(want[:, 3:], axis=0)).max() / DT**2
    assert np.finfo(float).eps * v_max / DT < 1e-14 * acc_peak
    err = np.abs(got - want).max(axis=0) / np.abs(want).max(axis=0)
    assert np.all(err <= 1e-11), err


def test_discrete_loop_applies_the_controller_s_own_delay(reference, linear, gains):
    """A LinearController with ``delay_steps`` = 3, its loop assembled with no delay
    argument: the loop the engines step, with the controller's three steps (the hand
    loop of the undelayed controller with a queue of 3), to the round-off bound of
    :func:`test_discrete_loop_against_the_loop_stepped_by_hand` (1e-11 of each output's peak); the
    loop without the delay is 0.16 to 1 off."""
    ss = st.realization(linear)
    w = np.random.default_rng(8).normal(size=(400, 6))
    paper = ff.DiscreteFeedforward(gains, reference.control, DT)
    want, _ = _hand_loop(ss, paper, w, 3)
    late = LinearController(paper.realization(), 3)
    got = np.hstack(cl.simulate_discrete_loop(cl.discrete_loop(ss, late, DT), w))
    err = np.abs(got - want).max(axis=0) / np.abs(want).max(axis=0)
    assert np.all(err <= 1e-11), err
    none = np.hstack(cl.simulate_discrete_loop(cl.discrete_loop(ss, late, DT, 0), w))
    assert np.abs(none - want).max() > 1e-3 * np.abs(want).max()


def test_loop_of_a_damper_reading_the_velocity(linear):
    """A static controller on the sampled base velocity: its forces are the gain on the
    plant's velocity states, so the loop's first step from a given state applies
    ``K v_base`` (the rows ``C_base`` of the position block moved to the velocity)."""
    ss = st.realization(linear)
    rng = np.random.default_rng(11)
    k = rng.normal(size=(3, 6))
    r = DiscreteStateSpace(np.zeros((0, 0)), np.zeros((0, 6)), np.zeros((3, 0)), k, DT,
                           (("base_velocity", 6),), FORCES)  # fmt: skip
    phi, *_ = cl.discrete_loop(ss, LinearController(r), DT, 1)
    n = ss.a.shape[0]
    x = rng.normal(size=n)
    half = n // 2
    v_base = ss.c[ss.output("base"), :half] @ x[half:]
    z = np.zeros(phi.shape[0])
    z[:n] = x
    np.testing.assert_allclose((phi @ z)[-3:], k @ v_base, rtol=1e-12, atol=0)


def test_refusals():
    with pytest.raises(ParameterError, match=r"realization\.b"):
        DiscreteStateSpace(np.eye(2), np.zeros((2, 5)), np.zeros((3, 2)), np.zeros((3, 6)), DT,
                           (("base", 6),), FORCES)  # fmt: skip
    bad = DiscreteStateSpace(np.zeros((0, 0)), np.zeros((0, 2)), np.zeros((3, 0)),
                             np.zeros((3, 2)), DT, (("thermometer", 2),), FORCES)  # fmt: skip
    with pytest.raises(ParameterError, match="thermometer"):
        LinearController(bad)
    with pytest.raises(ParameterError, match=r"realization\.dt"):
        DiscreteStateSpace(np.zeros((0, 0)), np.zeros((0, 6)), np.zeros((3, 0)),
                           np.zeros((3, 6)), 0.0, (("base", 6),), FORCES)  # fmt: skip


def test_wrappers_carry_the_interface(reference, gains):
    """Kicked(Delayed(paper, 4), kick, 2) against the paper's forces ``p`` of a fresh
    controller on the same measurements: zero for the 4 delay steps then ``p`` shifted by
    4, plus the kick on the first 2 steps. The buffer passes the forces through unchanged
    and the kick lands on exact zeros, so the comparison is exact; a reset restarts the
    state, the buffer and the kick."""
    kick = np.array([1.0, -0.5, 0.25])
    paper = ff.DiscreteFeedforward(gains, reference.control, DT)
    ctrl = wr.Kicked(wr.Delayed(paper, 4), kick, 2)
    assert ctrl.dt == DT and ctrl.reads == paper.reads and ctrl.delay_steps == 4
    assert ctrl.latency == pytest.approx(4 * DT, rel=1e-15)
    assert ctrl.realization() is not None
    rng = np.random.default_rng(2)
    ms = _measurements(rng, 12)
    fresh = ff.DiscreteFeedforward(gains, reference.control, DT)
    p = np.array([fresh.step(m) for m in ms])
    assert np.all(np.abs(p[: len(ms) - 4]).max(axis=1) > 0.0)  # a shift would show
    want = np.vstack([np.zeros((4, 3)), p[:-4]])
    want[:2] += kick
    first = np.array([ctrl.step(m) for m in ms])
    np.testing.assert_array_equal(first, want)
    ctrl.reset()
    again = np.array([ctrl.step(m) for m in ms])
    np.testing.assert_array_equal(again, want)
