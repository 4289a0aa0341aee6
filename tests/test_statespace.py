"""StateSpace against closed forms: the mass-spring-damper's frequency response, poles,
free and step responses; the held-input responses of a double integrator and a first-order
lag; one hand-written semi-implicit Euler step; named groups; refusals."""

from __future__ import annotations

import numpy as np
import pytest

from psm.errors import FrequencyGridError, ParameterError
from psm.signals.statespace import StateSpace

EPS = np.finfo(float).eps

# a lightly damped mass-spring-damper: m x'' + c x' + k x = F
M, C, K = 2.0, 3.0, 800.0  # [kg], [N*s/m], [N/m]
OMEGA = np.sqrt(K / M)  # 20 rad/s
ZETA = C / (2.0 * np.sqrt(K * M))  # 0.0375
SIGMA = ZETA * OMEGA  # decay rate [1/s]
OMEGA_D = OMEGA * np.sqrt(1.0 - ZETA**2)  # damped frequency [rad/s]


def msd() -> StateSpace:
    """States (x, x'), input force [N], outputs position [m] and velocity [m/s]."""
    return StateSpace(
        a=np.array([[0.0, 1.0], [-K / M, -C / M]]),
        b=np.array([[0.0], [1.0 / M]]),
        c=np.eye(2),
        d=np.zeros((2, 1)),
        inputs=(("force", 1),),
        outputs=(("position", 1), ("velocity", 1)),
        states=("x", "v"),
    )


def step_response(t):
    """Closed-form position [m] and velocity [m/s] of the MSD from rest under a unit
    force applied at t = 0."""
    e, cs, sn = np.exp(-SIGMA * t), np.cos(OMEGA_D * t), np.sin(OMEGA_D * t)
    x = (1.0 - e * (cs + SIGMA / OMEGA_D * sn)) / K
    v = e * OMEGA**2 / OMEGA_D * sn / K
    return x, v


def free_response(t):
    """Closed-form state transition of the unforced MSD: columns are the responses
    from x(0) = 1 and from x'(0) = 1, rows position and velocity."""
    e, cs, sn = np.exp(-SIGMA * t), np.cos(OMEGA_D * t), np.sin(OMEGA_D * t)
    return np.array(
        [
            [e * (cs + SIGMA / OMEGA_D * sn), e * sn / OMEGA_D],
            [-e * OMEGA**2 / OMEGA_D * sn, e * (cs - SIGMA / OMEGA_D * sn)],
        ]
    )


# a two-mass chain with two input groups and three output groups
M2 = np.diag([1.5, 0.5])  # [kg]
K2 = np.array([[900.0, -300.0], [-300.0, 300.0]])  # [N/m]
C2 = np.array([[2.0, -0.5], [-0.5, 0.5]])  # [N*s/m]
PAIR = np.array([1.0, -1.0])  # the "pair" input: equal and opposite forces [N]


def chain() -> StateSpace:
    """States (x1, x2, x1', x2'); inputs ``force`` (2) [N] and ``pair`` (1) [N]; outputs
    ``position`` (2) [m], ``velocity`` (2) [m/s] and ``echo`` (1), a feedthrough of
    ``pair``."""
    minv = np.linalg.inv(M2)
    a = np.block([[np.zeros((2, 2)), np.eye(2)], [-minv @ K2, -minv @ C2]])
    b = np.vstack([np.zeros((2, 3)), np.hstack([minv, (minv @ PAIR)[:, None]])])
    c = np.vstack([np.eye(4), np.zeros((1, 4))])
    d = np.zeros((5, 3))
    d[4, 2] = 1.0
    return StateSpace(
        a=a,
        b=b,
        c=c,
        d=d,
        inputs=(("force", 2), ("pair", 1)),
        outputs=(("position", 2), ("velocity", 2), ("echo", 1)),
        states=("x1", "x2", "v1", "v2"),
    )


def assert_close_per_frequency(actual, desired, rtol):
    """``actual`` within ``rtol`` of ``desired`` relative to the largest entry of each
    frequency's matrix: round-off is relative to the matrix, not to each entry (the
    off-diagonal coupling falls as 1/f^4 and cancels)."""
    scale = np.abs(desired).max(axis=(1, 2), keepdims=True)
    np.testing.assert_array_less(np.abs(actual - desired) / scale, rtol)


def chain_receptance(f):
    """(M s^2 + C s + K)^-1, the second-order form solved directly, shape (n, 2, 2)."""
    s = 2j * np.pi * np.asarray(f)[:, None, None]
    return np.linalg.inv(s**2 * M2 + s * C2 + K2)


# ------------------------------------------------------------------- frequency domain


def test_frequency_response_is_the_mass_spring_damper():
    f = np.logspace(-1, 3, 60)
    s = 2j * np.pi * f
    h = msd().frequency_response(f)
    assert h.shape == (60, 2, 1)
    # one 2x2 solve per frequency: round-off ~1e-15 of the scale, amplified at most by
    # the condition of (s I - A), below 1e3 on this grid
    np.testing.assert_allclose(h[:, 0, 0], 1.0 / (M * s**2 + C * s + K), rtol=1e-12)
    np.testing.assert_allclose(h[:, 1, 0], s / (M * s**2 + C * s + K), rtol=1e-12)


def test_frequency_response_picks_named_groups():
    f = np.logspace(0, 2.5, 40)
    s = 2j * np.pi * f
    ss = chain()
    g = chain_receptance(f)
    # a 4x4 solve against a 2x2 inverse, condition below 1e4 on this grid: round-off
    # below 1e-11 of each matrix
    assert_close_per_frequency(ss.frequency_response(f, output="position", input="force"), g, 1e-10)
    assert_close_per_frequency(
        ss.frequency_response(f, output="velocity", input="pair"),
        s[:, None, None] * (g @ PAIR)[:, :, None],
        1e-10,
    )
    # the echo channel is pure feedthrough of the pair and sees nothing of the forces
    np.testing.assert_array_equal(ss.frequency_response(f, output="echo", input="pair"), 1.0)
    np.testing.assert_array_equal(ss.frequency_response(f, output="echo", input="force"), 0.0)
    assert ss.frequency_response(f).shape == (40, 5, 3)


def test_poles_are_the_characteristic_roots():
    # m s^2 + c s + k = 0: s = -zeta omega +- j omega sqrt(1 - zeta^2)
    poles = np.sort_complex(msd().poles())
    np.testing.assert_allclose(poles, [-SIGMA - 1j * OMEGA_D, -SIGMA + 1j * OMEGA_D], rtol=1e-13)


def test_select_keeps_the_named_rows_and_columns_in_order():
    ss = chain()
    sel = ss.select(("echo", "position"), ("pair", "force"))
    # rows: echo (4), then position (0, 1); columns: pair (2), then force (0, 1)
    rows, cols = [4, 0, 1], [2, 0, 1]
    np.testing.assert_array_equal(sel.a, ss.a)
    np.testing.assert_array_equal(sel.b, ss.b[:, cols])
    np.testing.assert_array_equal(sel.c, ss.c[rows])
    np.testing.assert_array_equal(sel.d, ss.d[rows][:, cols])
    assert sel.inputs == (("pair", 1), ("force", 2))
    assert sel.outputs == (("echo", 1), ("position", 2))
    assert sel.states == ss.states
    assert sel.input("force") == slice(1, 3)
    assert sel.output("position") == slice(1, 3)
    f = np.array([3.0, 17.0, 120.0])
    # the position block of the selection is the receptance (cond. < 1e4: 1e-10)
    assert_close_per_frequency(
        sel.frequency_response(f, output="position", input="force"), chain_receptance(f), 1e-10
    )


def test_input_and_output_slices():
    ss = chain()
    assert ss.input("force") == slice(0, 2)
    assert ss.input("pair") == slice(2, 3)
    assert ss.output("position") == slice(0, 2)
    assert ss.output("velocity") == slice(2, 4)
    assert ss.output("echo") == slice(4, 5)


# --------------------------------------------------------------------- discretization


@pytest.mark.parametrize("dt", [1e-4, 1e-3, 0.05])
def test_zoh_discretization_is_the_free_and_step_response(dt):
    # Ad maps the state over one step of the free motion; Bd is the state after one
    # step of a unit force from rest: both closed-form. expm is accurate to ~1e-15 of
    # ||exp(A dt)|| ~ 1. The displacement entry of Bd ~ dt^2 / m, whose closed form
    # loses ~eps / (omega dt)^2 relative in 1 - exp(...) cos(...) (5.6e-11 at 1e-4 s; a
    # factor 1000 allowed); the velocity entry has no such cancellation: round-off.
    ad, bd = msd().discretize(dt)
    np.testing.assert_allclose(ad, free_response(dt), rtol=0, atol=1e-13)
    x, v = step_response(dt)
    np.testing.assert_allclose(bd[0, 0], x, rtol=1e3 * EPS / (OMEGA * dt) ** 2)
    np.testing.assert_allclose(bd[1, 0], v, rtol=1e-13)


def test_held_constant_force_on_a_mass_is_exact():
    # m x'' = F from rest: x = F t^2 / (2 m), v = F t / m, exact under a zero-order hold;
    # output sample k is taken at (k + 1) dt. Round-off grows as ~N eps over N steps.
    m, force, dt, n = 3.0, 12.0, 1e-3, 1000
    ss = StateSpace(
        a=np.array([[0.0, 1.0], [0.0, 0.0]]),
        b=np.array([[0.0], [1.0 / m]]),
        c=np.eye(2),
        d=np.zeros((2, 1)),
        inputs=(("force", 1),),
        outputs=(("position", 1), ("velocity", 1)),
        states=("x", "v"),
    )
    ad, bd = ss.discretize(dt)
    np.testing.assert_allclose(ad, [[1.0, dt], [0.0, 1.0]], rtol=0, atol=1e-16)
    np.testing.assert_allclose(bd[:, 0], [dt**2 / (2 * m), dt / m], rtol=1e-15)
    y = ss.simulate(np.full((n, 1), force), dt)
    t = dt * np.arange(1, n + 1)
    np.testing.assert_allclose(y[:, 0], force * t**2 / (2 * m), rtol=10 * n * EPS)
    np.testing.assert_allclose(y[:, 1], force * t / m, rtol=10 * n * EPS)


def test_first_order_lag_under_a_held_input():
    # tau x' = -x + u: x = u (1 - exp(-t / tau)) exactly under a held u; ~N eps round-off
    tau, u, dt, n = 0.02, 2.5, 1e-3, 200
    ss = StateSpace(
        a=np.array([[-1.0 / tau]]),
        b=np.array([[1.0 / tau]]),
        c=np.array([[1.0]]),
        d=np.array([[0.0]]),
        inputs=(("u", 1),),
        outputs=(("x", 1),),
        states=("x",),
    )
    ad, bd = ss.discretize(dt)
    np.testing.assert_allclose(ad, [[np.exp(-dt / tau)]], rtol=1e-15)
    np.testing.assert_allclose(bd, [[-np.expm1(-dt / tau)]], rtol=1e-14)
    t = dt * np.arange(1, n + 1)
    y = ss.simulate(np.full((n, 1), u), dt)
    np.testing.assert_allclose(y[:, 0], -u * np.expm1(-t / tau), rtol=10 * n * EPS)


def test_zoh_simulation_of_a_random_held_force_is_the_sum_of_steps():
    # a held input is a sum of steps (u_j - u_(j-1)) at j dt: the sampled exact response
    # is sum_j (u_j - u_(j-1)) s((k + 1 - j) dt) with s the closed-form step response.
    # Both sides carry ~N eps of the response scale max|u| / k.
    rng = np.random.default_rng(7)
    dt, n = 2e-3, 300
    u = rng.normal(size=(n, 1))
    y = msd().simulate(u, dt)
    du = np.diff(np.concatenate([[0.0], u[:, 0]]))
    k, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    lag = np.where(j <= k, (k + 1 - j) * dt, 0.0)  # s(0) = 0 covers the j > k terms
    xs, vs = step_response(lag)
    scale = np.abs(u).max() / K
    np.testing.assert_allclose(y[:, 0], xs @ du, rtol=0, atol=100 * n * EPS * scale)
    np.testing.assert_allclose(y[:, 1], vs @ du, rtol=0, atol=100 * n * EPS * scale * OMEGA)


def test_simulate_feeds_the_input_through_d_without_delay():
    # y_k = C x_(k+1) + D u_k: the echo row is D alone, so it returns the pair input
    # sample for sample while the forces move the states it does not see
    rng = np.random.default_rng(3)
    u = rng.normal(size=(20, 3))
    y = chain().select(("echo", "position"), ("pair", "force")).simulate(u, 1e-3)
    np.testing.assert_array_equal(y[:, 0], u[:, 0])
    assert np.all(np.abs(y[1:, 1:]) > 0.0)


def test_semi_implicit_euler_is_one_hand_written_step():
    rng = np.random.default_rng(11)
    n, m, dt = 3, 2, 1e-3
    a_q, a_v, b_u = rng.normal(size=(n, n)), rng.normal(size=(n, n)), rng.normal(size=(n, m))
    ss = StateSpace(
        a=np.block([[np.zeros((n, n)), np.eye(n)], [a_q, a_v]]),
        b=np.vstack([np.zeros((n, m)), b_u]),
        c=np.eye(2 * n),
        d=np.zeros((2 * n, m)),
        inputs=(("u", m),),
        outputs=(("xi", n), ("xi_dot", n)),
        states=tuple(f"s{i}" for i in range(2 * n)),
    )
    ad, bd = ss.semi_implicit_euler(dt)
    x, v, u = rng.normal(size=n), rng.normal(size=n), rng.normal(size=m)
    v1 = v + dt * (a_q @ x + a_v @ v + b_u @ u)  # velocity first
    x1 = x + dt * v1  # then position with the new velocity
    # a handful of products of O(1) numbers: round-off ~1e-15
    np.testing.assert_allclose(
        ad @ np.concatenate([x, v]) + bd @ u, np.concatenate([x1, v1]), rtol=0, atol=1e-14
    )


def test_semi_implicit_euler_constant_force_on_a_mass():
    # v_k = k dt F / m and x_k = dt sum_(i<=k) v_i = F dt^2 k (k + 1) / (2 m); output
    # sample k is after k + 1 steps. Integer-valued sums: ~N eps round-off.
    m, force, dt, n = 2.0, 5.0, 1e-3, 500
    ss = StateSpace(
        a=np.array([[0.0, 1.0], [0.0, 0.0]]),
        b=np.array([[0.0], [1.0 / m]]),
        c=np.eye(2),
        d=np.zeros((2, 1)),
        inputs=(("force", 1),),
        outputs=(("position", 1), ("velocity", 1)),
        states=("x", "v"),
    )
    y = ss.simulate(np.full((n, 1), force), dt, method="semi-implicit euler")
    k = np.arange(1, n + 1)
    np.testing.assert_allclose(y[:, 0], force * dt**2 * k * (k + 1) / (2 * m), rtol=10 * n * EPS)
    np.testing.assert_allclose(y[:, 1], force * dt * k / m, rtol=10 * n * EPS)
    # and it is not the exact (ZOH) answer F t^2 / (2 m): the difference is F dt t / (2 m)
    t = dt * k
    np.testing.assert_allclose(
        y[:, 0] - force * t**2 / (2 * m), force * dt * t / (2 * m), rtol=1e-9
    )


# ------------------------------------------------------------------------- refusals


def _parts(**over):
    parts = {
        "a": np.zeros((2, 2)),
        "b": np.zeros((2, 1)),
        "c": np.zeros((3, 2)),
        "d": np.zeros((3, 1)),
        "inputs": (("u", 1),),
        "outputs": (("y", 2), ("z", 1)),
        "states": ("x", "v"),
    }
    parts.update(over)
    return parts


@pytest.mark.parametrize(
    ("over", "parameter", "value"),
    [
        ({"a": np.zeros((2, 3))}, "StateSpace.a", (2, 3)),
        ({"b": np.zeros((2, 2))}, "StateSpace.b", (2, 2)),
        ({"b": np.zeros((3, 1))}, "StateSpace.b", (3, 1)),
        ({"c": np.zeros((2, 2))}, "StateSpace.c", (2, 2)),
        ({"d": np.zeros((3, 2))}, "StateSpace.d", (3, 2)),
        ({"inputs": (("u", 2),)}, "StateSpace.b", (2, 1)),
        ({"states": ("x",)}, "StateSpace.states", 1),
    ],
)
def test_shape_errors_name_the_matrix(over, parameter, value):
    with pytest.raises(ParameterError, match="expected") as info:
        StateSpace(**_parts(**over))
    assert info.value.parameter == parameter
    assert info.value.value == value


def test_unknown_group_names_are_refused():
    ss = chain()
    with pytest.raises(ParameterError, match=r"not one of \['force', 'pair'\]") as info:
        ss.input("torque")
    assert (info.value.parameter, info.value.value) == ("input", "torque")
    with pytest.raises(ParameterError, match="not one of") as info:
        ss.output("base")
    assert (info.value.parameter, info.value.value) == ("output", "base")
    with pytest.raises(ParameterError, match="not one of") as info:
        ss.frequency_response([1.0], output="position", input="torque")
    assert info.value.parameter == "input"
    with pytest.raises(ParameterError, match="not one of") as info:
        ss.select(("base",), ("force",))
    assert info.value.parameter == "output"


def test_frequency_response_refuses_a_bad_grid():
    with pytest.raises(FrequencyGridError, match="positive and finite"):
        msd().frequency_response([1.0, 0.0])


@pytest.mark.parametrize("shape", [(10,), (10, 2), (10, 1, 1)])
def test_simulate_refuses_a_wrong_input_shape(shape):
    with pytest.raises(ParameterError, match=r"expected \(samples, 1\)") as info:
        msd().simulate(np.zeros(shape), 1e-3)
    assert info.value.parameter == "u"
    assert info.value.value == shape


@pytest.mark.parametrize("dt", [0.0, -1e-3, np.nan, np.inf])
def test_simulate_refuses_a_bad_step(dt):
    with pytest.raises(ParameterError, match="positive and finite") as info:
        msd().simulate(np.zeros((5, 1)), dt)
    assert info.value.parameter == "dt"


def test_simulate_refuses_an_unknown_method():
    with pytest.raises(ParameterError, match="expected 'zoh' or 'semi-implicit euler'") as info:
        msd().simulate(np.zeros((5, 1)), 1e-3, method="rk4")
    assert (info.value.parameter, info.value.value) == ("method", "rk4")


def _second_order(**over):
    parts = {
        "a": np.array([[0.0, 1.0], [-4.0, -0.1]]),
        "b": np.array([[0.0], [1.0]]),
        "c": np.eye(2),
        "d": np.zeros((2, 1)),
        "inputs": (("u", 1),),
        "outputs": (("x", 1), ("v", 1)),
        "states": ("x", "v"),
    }
    parts.update(over)
    return StateSpace(**parts)


@pytest.mark.parametrize(
    "over",
    [
        {"a": np.array([[0.1, 1.0], [-4.0, -0.1]])},  # x' depends on x
        {"a": np.array([[0.0, 2.0], [-4.0, -0.1]])},  # x' = 2 v, not v
        {"b": np.array([[1.0], [1.0]])},  # the input drives the position
        {  # an odd number of states, otherwise shaped like the second-order form
            "a": np.array([[0.0, 1.0, 1.0], [1.0, 2.0, 3.0], [4.0, 5.0, 6.0]]),
            "b": np.array([[0.0], [1.0], [1.0]]),
            "c": np.eye(3)[:2],
            "states": ("x", "v", "w"),
        },
    ],
)
def test_semi_implicit_euler_needs_the_second_order_form(over):
    ss = _second_order(**over)
    with pytest.raises(ParameterError, match="second-order form") as info:
        ss.semi_implicit_euler(1e-3)
    assert info.value.parameter == "StateSpace"
    with pytest.raises(ParameterError, match="second-order form"):
        ss.simulate(np.zeros((3, 1)), 1e-3, method="semi-implicit euler")
    # the model in second-order form is accepted
    _second_order().semi_implicit_euler(1e-3)


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), float("inf")])
def test_discretizations_refuse_a_bad_step(dt):
    model = msd()
    for method in (model.discretize, model.semi_implicit_euler):
        with pytest.raises(ParameterError, match="must be positive and finite") as info:
            method(dt)
        assert info.value.parameter == "dt"


def test_plain_lists_are_taken_as_matrices():
    """A model written with nested lists behaves as the same model with arrays."""
    m = msd()
    listed = StateSpace(
        a=m.a.tolist(), b=m.b.tolist(), c=m.c.tolist(), d=m.d.tolist(),
        inputs=m.inputs, outputs=m.outputs, states=m.states,
    )  # fmt: skip
    f = np.array([0.5, 3.0])
    np.testing.assert_array_equal(listed.frequency_response(f), m.frequency_response(f))


def test_sampled_frequency_response_is_what_a_stepped_run_does():
    """A held sinusoid through the model stepped by semi-implicit Euler (simulate): the
    steady output's Fourier coefficient at the input frequency is the sampled frequency
    response, and it differs from the continuous one by the integrator's shift."""
    model = msd()
    dt, f0 = 1e-3, 40.0
    n = 20000
    t = dt * np.arange(n)
    y = model.simulate(np.cos(2 * np.pi * f0 * t)[:, None], dt, method="semi-implicit euler")
    per = 1000  # 40 whole periods of 25 samples
    tail = slice(n - per, n)
    tk = dt * np.arange(1, n + 1)  # output k at (k + 1) dt
    coef = 2 * np.mean(y[tail] * np.exp(-2j * np.pi * f0 * tk[tail])[:, None], axis=0)
    want = model.sampled_frequency_response([f0], dt, "semi-implicit euler")[0, :, 0]
    np.testing.assert_allclose(coef, want, rtol=1e-6, atol=1e-9 * np.abs(want).max())
    cont = model.frequency_response([f0])[0, :, 0]
    assert np.abs(want - cont).max() > 1e-3 * np.abs(cont).max()


def test_feedback_refuses_a_singular_algebraic_loop():
    """u = K y with D_K D_yu = E has no solution for the loop's direct terms."""
    plant = StateSpace(np.zeros((1, 1)), np.zeros((1, 1)), np.zeros((1, 1)), np.ones((1, 1)),
                       (("u", 1),), (("y", 1),), ("x",))  # fmt: skip
    ctrl = StateSpace(np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1)),
                      (("y", 1),), (("u", 1),), ())  # fmt: skip
    with pytest.raises(ParameterError, match="singular"):
        plant.feedback(ctrl, "u", "y")
