"""What a run measures: the quaternion helpers against psm.model.rotations (exp_so3, log_so3),
the batched and the per-step sensor against each other and against rotation matrices,
the record's derived quantities, and the refusals of its inputs."""

from __future__ import annotations

import re

import numpy as np
import pytest

from psm.errors import ParameterError
from psm.model.rotations import exp_so3, log_so3, rotation_base_from_platform
from psm.signals.timedomain import (
    Measurement,
    StartFrame,
    StepSensor,
    TimeHistory,
    acceleration,
    check_fine_forces,
    check_time_step,
    check_wrench,
    fine_force_values,
    quat_conjugate,
    quat_log,
    quat_matrix,
    quat_product,
    rotate,
    stroke_reached,
)


def quat(w):
    """Unit quaternion (x, y, z, w) of the rotation vector ``w`` [rad], written from its
    definition (sin(a/2) axis, cos(a/2)), stacked over (..., 3)."""
    w = np.asarray(w, dtype=float)
    a = np.linalg.norm(w, axis=-1, keepdims=True)
    axis = w / np.where(a > 0.0, a, 1.0)
    return np.concatenate([np.sin(a / 2.0) * axis, np.cos(a / 2.0)], axis=-1)


def random_rotvecs(rng, n, max_angle):
    """``n`` rotation vectors with uniformly random axes and angles in (0, max_angle)."""
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    return axis * rng.uniform(0.0, max_angle, size=(n, 1))


# ------------------------------------------------------------------------ quaternions


def test_quat_matrix_is_rodrigues():
    rng = np.random.default_rng(1)
    w = random_rotvecs(rng, 50, 3.0)
    # both are closed forms in sin and cos of O(1) angles: round-off ~1e-15
    np.testing.assert_allclose(quat_matrix(quat(w)), exp_so3(w), rtol=0, atol=1e-14)
    # the roll-pitch-yaw matrices of psm, as the composition of three axis rotations
    rpy = np.array([0.3, -0.2, 0.5])
    q = quat_product(
        quat_product(quat([0.0, 0.0, rpy[2]]), quat([0.0, rpy[1], 0.0])), quat([rpy[0], 0, 0])
    )
    np.testing.assert_allclose(quat_matrix(q), rotation_base_from_platform(rpy), atol=1e-15)


def test_quat_product_composes_rotations():
    # Hamilton convention: R(a b) = R(a) R(b)
    rng = np.random.default_rng(2)
    wa, wb = random_rotvecs(rng, 40, 3.0), random_rotvecs(rng, 40, 3.0)
    ab = quat_product(quat(wa), quat(wb))
    np.testing.assert_allclose(quat_matrix(ab), exp_so3(wa) @ exp_so3(wb), rtol=0, atol=1e-14)
    np.testing.assert_allclose(np.linalg.norm(ab, axis=-1), 1.0, rtol=1e-15)
    # a single hand-checked product: i j = k
    np.testing.assert_array_equal(quat_product([1, 0, 0, 0], [0, 1, 0, 0]), [0, 0, 1, 0])
    np.testing.assert_array_equal(quat_product([0, 1, 0, 0], [1, 0, 0, 0]), [0, 0, -1, 0])


def test_quat_conjugate_is_the_inverse_rotation():
    rng = np.random.default_rng(3)
    w = random_rotvecs(rng, 30, 3.0)
    q = quat(w)
    np.testing.assert_allclose(quat_matrix(quat_conjugate(q)), exp_so3(-w), rtol=0, atol=1e-14)
    identity = np.broadcast_to([0.0, 0.0, 0.0, 1.0], q.shape)
    np.testing.assert_allclose(quat_product(q, quat_conjugate(q)), identity, rtol=0, atol=1e-15)


def test_quat_log_inverts_the_definition():
    rng = np.random.default_rng(4)
    w = random_rotvecs(rng, 60, np.pi - 1e-3)
    # atan2 of O(1) values: round-off ~1e-15 of the angle
    np.testing.assert_allclose(quat_log(quat(w)), w, rtol=0, atol=1e-14)
    # q and -q are the same rotation
    np.testing.assert_allclose(quat_log(-quat(w)), w, rtol=0, atol=1e-14)
    # and log_so3 of the matrix, away from pi where log_so3 is defined
    small = random_rotvecs(rng, 30, 2.5)
    np.testing.assert_allclose(quat_log(quat(small)), log_so3(exp_so3(small)), rtol=0, atol=1e-13)


def test_quat_log_returns_the_short_way_round():
    # a rotation by 1.5 pi about u is one by 0.5 pi about -u (angle in [0, pi])
    u = np.array([2.0, -1.0, 2.0]) / 3.0
    np.testing.assert_allclose(quat_log(quat(1.5 * np.pi * u)), -0.5 * np.pi * u, atol=1e-15)
    # exactly pi: w = cos(pi / 2) ~ 6e-17, the angle is pi to round-off
    np.testing.assert_allclose(np.linalg.norm(quat_log(quat(np.pi * u))), np.pi, rtol=1e-15)


def test_quat_log_resolves_tiny_rotations_to_round_off():
    # |v| = sin(a / 2) is exact to round-off for a = 1e-12: so is the log, relatively
    u = np.array([0.6, 0.0, -0.8])
    np.testing.assert_allclose(quat_log(quat(1e-12 * u)), 1e-12 * u, rtol=1e-15)
    # far below where |v|^2 underflows, v = (a / 2) u written directly
    a = 1e-200
    np.testing.assert_allclose(quat_log([*(0.5 * a * u), 1.0]), a * u, rtol=1e-15)
    np.testing.assert_array_equal(quat_log([0.0, 0.0, 0.0, 1.0]), [0.0, 0.0, 0.0])


def test_quaternion_helpers_stack():
    rng = np.random.default_rng(5)
    w = random_rotvecs(rng, 12, 2.0).reshape(3, 4, 3)
    q = quat(w)
    assert quat_matrix(q).shape == (3, 4, 3, 3)
    assert quat_product(q, q).shape == (3, 4, 4)
    np.testing.assert_allclose(quat_log(q), w, rtol=0, atol=1e-14)


def test_rotate_is_the_rotation_matrix_in_plain_floats():
    rng = np.random.default_rng(6)
    for w, v in zip(random_rotvecs(rng, 20, 3.0), rng.normal(size=(20, 3)), strict=True):
        out = rotate(quat(w).tolist(), v.tolist())
        assert isinstance(out, tuple)
        assert all(type(x) is float for x in out)
        # a dozen products of O(1) floats: round-off ~1e-15 of |v|
        np.testing.assert_allclose(out, exp_so3(w) @ v, rtol=0, atol=1e-14 * np.linalg.norm(v))


# ------------------------------------------------------------------------- the sensor


def random_world(rng, n):
    """A start frame and ``n`` random world-frame states (base origin position [m],
    support and platform orientations, velocity [m/s], angular velocity [rad/s]), with
    the generating rotation vectors. Every relative rotation stays below 2.4 rad, where
    log_so3 is accurate."""
    r0 = exp_so3(random_rotvecs(rng, 1, 3.0)[0])
    ws0, wp0 = random_rotvecs(rng, 2, 1.2)
    ws, wp = random_rotvecs(rng, n, 1.2), random_rotvecs(rng, n, 1.2)
    start = StartFrame(p0=rng.normal(size=3), r0=r0, q_support0=quat(ws0), q_platform0=quat(wp0))
    state = {
        "p": rng.normal(size=(n, 3)),
        "q_support": quat(ws),
        "v": rng.normal(size=(n, 3)),
        "w": rng.normal(size=(n, 3)),
        "q_platform": quat(wp),
    }
    return start, state, (ws0, wp0, ws, wp)


def test_base_and_platform_against_rotation_matrices():
    rng = np.random.default_rng(7)
    start, s, (ws0, wp0, ws, wp) = random_world(rng, 40)
    base, vel, plat = start.base_and_platform(**s)
    r0t = start.r0.T  # world to starting base axes
    # rotation vectors of R R0^T (world axes) re-expressed along the starting base axes
    rel_s = log_so3(exp_so3(ws) @ exp_so3(ws0).T) @ start.r0
    rel_p = log_so3(exp_so3(wp) @ exp_so3(wp0).T) @ start.r0
    # positions and velocities: one 3x3 product, round-off ~1e-15 of O(1) values;
    # log_so3 divides by sin(theta) > 0.67: ~1e-14
    np.testing.assert_allclose(base[:, :3], (s["p"] - start.p0) @ r0t.T, rtol=0, atol=1e-14)
    np.testing.assert_allclose(base[:, 3:], rel_s, rtol=0, atol=1e-13)
    np.testing.assert_allclose(vel[:, :3], s["v"] @ r0t.T, rtol=0, atol=1e-14)
    np.testing.assert_allclose(vel[:, 3:], s["w"] @ r0t.T, rtol=0, atol=1e-14)
    np.testing.assert_allclose(plat, rel_p, rtol=0, atol=1e-13)


def test_base_and_platform_at_the_start_is_zero():
    rng = np.random.default_rng(8)
    start, _, _ = random_world(rng, 1)
    base, vel, plat = start.base_and_platform(
        start.p0[None],
        start.q_support0[None],
        np.zeros((1, 3)),
        np.zeros((1, 3)),
        start.q_platform0[None],
    )
    # q q^-1 = 1 to round-off: angles ~1e-16
    np.testing.assert_allclose(base, 0.0, atol=1e-15)
    np.testing.assert_array_equal(vel, 0.0)
    np.testing.assert_allclose(plat, 0.0, atol=1e-15)


def test_step_sensor_agrees_with_the_batched_path():
    # two implementations, plain floats per step and numpy over the run: the same
    # formulas in a different order, round-off ~1e-15 of O(1) values
    rng = np.random.default_rng(9)
    n, dt = 30, 1e-3
    start, s, _ = random_world(rng, n)
    base, vel, plat = start.base_and_platform(**s)
    v_start = rng.normal(size=6)  # the starting velocity, in the measurement's axes
    sensor = StepSensor(start, v_start, dt)
    fine = rng.normal(size=(n, 3))
    got = [
        sensor.measure(
            k * dt,
            s["p"][k].tolist(),
            s["q_support"][k].tolist(),
            s["v"][k].tolist(),
            s["w"][k].tolist(),
            s["q_platform"][k].tolist(),
            fine[k],
        )
        for k in range(n)
    ]
    assert all(isinstance(m, Measurement) for m in got)
    np.testing.assert_allclose([m.base for m in got], base, rtol=0, atol=1e-14)
    np.testing.assert_allclose([m.base_velocity for m in got], vel, rtol=0, atol=1e-14)
    np.testing.assert_allclose([m.platform for m in got], plat, rtol=0, atol=1e-14)
    np.testing.assert_array_equal([m.t for m in got], dt * np.arange(n))
    np.testing.assert_array_equal([m.fine for m in got], fine)
    # the acceleration: the velocity change since the previous call over dt, the first
    # from v_start; velocities O(1) agree to 1e-14, so differences over 1e-3 s to 1e-11
    previous = np.vstack([v_start, vel[:-1]])
    np.testing.assert_allclose(
        [m.base_acceleration for m in got], (vel - previous) / dt, rtol=0, atol=1e-10
    )


class CountingPose:
    """A :class:`psm.signals.timedomain.Pose` over the world quantities of ``random_world``, which
    counts how often the measurement asks for them."""

    def __init__(self, state):
        self.s, self.poses, self.fines = state, 0, 0

    def pose(self, k):
        self.poses += 1
        return (
            self.s["p"][k].tolist(),
            self.s["q_support"][k].tolist(),
            self.s["q_platform"][k].tolist(),
        )

    def fine(self, k):
        self.fines += 1
        return np.array([k, 0.0, 0.0])


def test_a_step_measurement_computes_the_pose_only_when_read():
    # the lazy path (step) and the eager one (measure) take the same plain-float
    # formulas in the same order: equal to the bit
    rng = np.random.default_rng(10)
    n, dt = 6, 1e-3
    start, s, _ = random_world(rng, n)
    v_start = rng.normal(size=6)
    lazy, eager = StepSensor(start, v_start, dt), StepSensor(start, v_start, dt)
    source = CountingPose(s)
    for k in range(n):
        vel = lazy.velocity(s["v"][k].tolist(), s["w"][k].tolist())
        m = lazy.step(k * dt, vel, source, k)
        e = eager.measure(k * dt, s["p"][k].tolist(), s["q_support"][k].tolist(),
                          s["v"][k].tolist(), s["w"][k].tolist(), s["q_platform"][k].tolist(),
                          np.array([k, 0.0, 0.0]))  # fmt: skip
        np.testing.assert_array_equal(m.base_acceleration, e.base_acceleration)
        np.testing.assert_array_equal(m.base_velocity, e.base_velocity)
        before = (k + 1) // 2  # the even steps before this one were read
        assert (source.poses, source.fines) == (before, before)
        if k % 2 == 0:  # read the pose on every other step only, twice
            for _ in range(2):
                np.testing.assert_array_equal(m.platform, e.platform)
                np.testing.assert_array_equal(m.base, e.base)
                np.testing.assert_array_equal(m.fine, e.fine)
            assert (source.poses, source.fines) == (before + 1, before + 1)
    assert m.t == (n - 1) * dt


def test_a_measurement_is_read_only():
    m = Measurement(0.5, np.zeros(6), np.ones(6), np.zeros(6), np.zeros(3), np.zeros(3))
    np.testing.assert_array_equal(m.base_velocity, 1.0)
    with pytest.raises(AttributeError):
        m.base = np.ones(6)  # type: ignore[misc]


@pytest.mark.parametrize(
    ("fine", "out"),
    [
        ((1.0e-3, -1.2e-3, 0.0), False),
        ((0.0, -1.5e-3, 0.0), True),
        ((0.0, 0.0, 1.5e-3 - 0.5e-9), True),  # within STROKE_TOLERANCE (1e-9 m) of the end
        ((0.0, 0.0, 1.5e-3 - 2e-9), False),
    ],
)
def test_stroke_reached_takes_an_array_or_plain_floats(fine, out):
    limit = 1.5e-3
    got = [stroke_reached(f, limit, 0.25, stop=True, engine="x") for f in (fine, np.array(fine))]
    assert got[0] == got[1]
    assert (got[0] is not None) == out
    if out:
        assert "stroke end at t = 0.2500 s" in got[0]


def test_acceleration_is_the_velocity_difference():
    # a velocity linear in time, v = v0 + a t: each step difference over dt is a;
    # differences of O(1) values over dt = 1e-3 carry ~1e-16 / 1e-3 round-off
    dt = 1e-3
    v0, a = np.array([0.1, -0.2, 0.3, 1.0, 0.0, -1.0]), np.array([2.0, 0.5, -3.0, 0, 1.0, 4.0])
    t = dt * np.arange(1, 101)
    velocity = v0 + t[:, None] * a
    np.testing.assert_allclose(
        acceleration(velocity, v0, dt), np.broadcast_to(a, (100, 6)), rtol=0, atol=1e-11
    )


# ------------------------------------------------------------------------- the record


def history(n=50, dt=1e-4, ended=None):
    rng = np.random.default_rng(10)
    base = rng.normal(size=(n, 6))
    platform = rng.normal(size=(n, 3))
    return TimeHistory(
        engine="pinocchio",
        integrator="semi-implicit Euler",
        dt=dt,
        t=dt * np.arange(1, n + 1),
        base=base,
        base_velocity=np.zeros((n, 6)),
        base_acceleration=np.zeros((n, 6)),
        platform=platform,
        fine=np.zeros((n, 3)),
        fine_force=np.zeros((n, 3)),
        closure_error=1e-12,
        ended=ended,
    )


def test_time_history_timing_and_latency_against_a_simulated_run(reference, tmp_path):
    """What a record states about its timing, against what the Pinocchio simulator did:
    its duration is the time of its last sample (sample k at (k + 1) dt), and its latency
    is the lag from a measured base acceleration to the force it produces: a controller
    returning a fixed multiple of the measured acceleration shows up in the recorded
    force that many steps later (one, as the module docstring says)."""
    from psm.engines.pinocchio import PinocchioModel
    from psm.engines.pinocchio_sim import Simulator
    from psm.model.dynamics import appendix_a_model
    from psm.signals.excitation import support_wrench
    from psm.urdf import write_urdf

    m = PinocchioModel(write_urdf(reference, tmp_path / "ref.urdf"))
    coarse = appendix_a_model(reference, np.zeros(3)).coarse
    sim = Simulator(m, m.solve_closed_loop(np.r_[coarse, 0.0, 0.0, 0.0]).q)
    w = support_wrench(reference.disturbance, stream=3, duration=0.01).wrench
    gain = 1e3  # [N per m/s^2]
    h = sim.run(w, dt=1e-4, controller=lambda t, meas: gain * meas.base_acceleration[:3])
    np.testing.assert_allclose(h.duration, h.t[-1], rtol=1e-12)
    steps = round(h.latency / h.dt)
    # the controller's acceleration and the record's are two evaluations of one velocity
    # difference (v_k - v_(k-1)) / dt (test_pinocchio_sim): if they differ, by roundings of
    # v, a few eps |v| / dt, which relative to the signal is eps max|v| / (dt max|a|) =
    # 2.4e-15 on this record (measured 2.9e-15); 1e-13 leaves a factor 40, and the lag
    # test separates signals that change by far more than that from one step to the next
    atol = 1e-13 * np.abs(h.fine_force).max()
    lag = [
        k
        for k in range(4)
        if np.allclose(h.fine_force[k:], gain * h.base_acceleration[: h.samples - k, :3],
                       rtol=0, atol=atol)
    ]  # fmt: skip
    assert lag == [steps] == [1]
    # the record's describe() says it
    assert f"latency {h.latency:g} s" in h.describe()


def test_time_history_describe():
    line = history().describe()
    assert line == (
        "pinocchio: semi-implicit Euler, dt = 0.0001 s, acceleration-to-force latency "
        "0.0001 s, 0.005 s (50 steps)"
    )
    assert "ended early" not in line
    assert history(ended="diverged at 3 ms").describe().endswith(", ended early: diverged at 3 ms")


# --------------------------------------------------------------------------- refusals


@pytest.mark.parametrize("dt", [0.0, -1e-4, np.nan, np.inf, -np.inf])
def test_check_time_step_refuses(dt):
    with pytest.raises(ParameterError, match=r"must be positive and finite \[s\]") as info:
        check_time_step(dt)
    assert info.value.parameter == "time step"


def test_check_time_step_accepts():
    assert check_time_step(np.float32(0.5)) == 0.5
    assert type(check_time_step(1)) is float


@pytest.mark.parametrize("shape", [(6,), (10, 5), (10, 7), (0, 6), (2, 6, 1)])
def test_check_wrench_refuses_a_wrong_shape(shape):
    with pytest.raises(ParameterError, match=r"expected \(samples, 6\)") as info:
        check_wrench(np.zeros(shape))
    assert (info.value.parameter, info.value.value) == ("wrench", shape)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_check_wrench_names_the_first_bad_sample(bad):
    w = np.ones((8, 6))
    w[3, 4] = bad
    w[6, 0] = np.nan
    with pytest.raises(ParameterError, match="must be finite") as info:
        check_wrench(w)
    assert info.value.parameter == "wrench[3]"
    assert info.value.value[:4] == [1.0, 1.0, 1.0, 1.0]


def test_check_wrench_accepts_nested_lists():
    w = check_wrench([[1, 2, 3, 4, 5, 6]])
    assert w.dtype == float
    assert w.shape == (1, 6)


@pytest.mark.parametrize(
    ("forces", "limit"),
    [
        ([1.0, 2.0], "expected shape (3,)"),
        (np.zeros((3, 1)), "expected shape (3,)"),
        (1.0, "expected shape (3,)"),
        ([1.0, np.nan, 0.0], "fine forces must be finite"),
        ([np.inf, 0.0, 0.0], "fine forces must be finite"),
        (["a", "b", "c"], "expected three numbers"),
        ([1.0, [2.0, 3.0], 4.0], "expected three numbers"),
        ({"x": 1.0}, "expected three numbers"),
    ],
)
def test_check_fine_forces_refuses(forces, limit):
    with pytest.raises(ParameterError, match=re.escape(limit)) as info:
        check_fine_forces(forces, 0.0125)
    assert info.value.parameter == "controller output at t = 0.0125 s"


@pytest.mark.parametrize("forces", [[1.0, np.nan, 0.0], [1.0, 2.0], "abc"])
def test_fine_force_values_refuses_as_check_fine_forces(forces):
    with pytest.raises(ParameterError) as expected:
        check_fine_forces(forces, 0.5)
    with pytest.raises(ParameterError) as got:
        fine_force_values(forces, 0.5)
    assert str(got.value) == str(expected.value)


def test_fine_force_values_are_plain_floats():
    f = fine_force_values(np.array([1, 2.5, -3]), 0.0)
    assert f == [1.0, 2.5, -3.0] and all(type(x) is float for x in f)


def test_check_fine_forces_accepts_three_numbers():
    f = check_fine_forces((1, 2.5, -3), 0.0)
    assert f.dtype == float
    np.testing.assert_array_equal(f, [1.0, 2.5, -3.0])
