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


@pytest.mark.parametrize("ideal", [False, True])
def test_feedforward_is_its_realization(reference, gains, ideal):
    """The paper's controller stepped as itself and as a LinearController of its
    realization: the same products in the same order."""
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


@pytest.mark.parametrize("ideal", [False, True])
def test_discrete_loop_of_any_linear_controller(reference, gains, linear, ideal):
    """The stepped loop of the paper's controller and of a generic controller with its
    realization: the loop is built from the realization alone."""
    ss = st.realization(linear)
    paper = ff.DiscreteFeedforward(gains, reference.control, DT, ideal=ideal)
    want = cl.discrete_loop(ss, paper, DT, 2)
    got = cl.discrete_loop(ss, LinearController(paper.realization()), DT, 2)
    for g, w in zip(got, want, strict=True):
        np.testing.assert_array_equal(g, w)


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
    paper = ff.DiscreteFeedforward(gains, reference.control, DT)
    ctrl = wr.Kicked(wr.Delayed(paper, 4), [1.0, 0.0, 0.0], 2)
    assert ctrl.dt == DT and ctrl.reads == paper.reads and ctrl.delay_steps == 4
    assert ctrl.latency == pytest.approx(4 * DT, rel=1e-15)
    assert ctrl.realization() is not None
    rng = np.random.default_rng(2)
    ms = _measurements(rng, 12)
    first = np.array([ctrl.step(m) for m in ms])
    ctrl.reset()
    again = np.array([ctrl.step(m) for m in ms])
    np.testing.assert_array_equal(first, again)  # reset: the controller state, buffer, kick
