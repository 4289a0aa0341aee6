"""Engine adapters: Pinocchio's closed loop and PyBullet's settling against the analytic
model, free-base conventions, refusals."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from psm.engines import pinocchio as pin_engine
from psm.engines import pybullet as pb_engine
from psm.errors import EngineError
from psm.model.kinematics import forward_kinematics
from psm.model.rotations import exp_so3, rotation_angle_between
from psm.urdf import split_floating, write_urdf


@pytest.fixture(scope="module")
def urdf(tmp_path_factory, reference) -> Path:
    return write_urdf(reference, tmp_path_factory.mktemp("urdf") / "ref.urdf")


@pytest.fixture(scope="module")
def pin_model(urdf):
    return pin_engine.PinocchioModel(urdf)


def test_pinocchio_closed_loop_matches_forward_kinematics(pin_model, geometry):
    rng = np.random.default_rng(11)
    for _ in range(5):
        d = np.r_[rng.uniform(*geometry.coarse_stroke, 3), rng.uniform(*geometry.fine_stroke, 3)]
        state = pin_model.solve_closed_loop(d)
        assert state.closure_error <= pin_engine.NEWTON_TOL
        t, r = pin_model.platform_pose(state.q)
        fk = forward_kinematics(geometry, d)
        # both Newton to ~1e-15 m; round-off amplified by cond(J_lp) < 20 (gates.toml)
        np.testing.assert_allclose(t, fk.pose.t, atol=1e-11)
        assert rotation_angle_between(r, fk.pose.r) < 1e-11


def test_pinocchio_refuses_an_open_loop(pin_model):
    with pytest.raises(EngineError, match="closure"):
        pin_model.solve_closed_loop(np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0]))


def test_pinocchio_home_closes(pin_model):
    np.testing.assert_allclose(pin_model.closure_residual(pin_model.neutral()), 0.0, atol=1e-15)


def test_pybullet_settles_on_the_analytic_pose(urdf, geometry):
    with pb_engine.PyBulletModel(urdf) as model:
        assert model.closure_error() < 1e-15
        coarse = np.array([0.01, -0.008, 0.012])
        state = model.settle(coarse, damping=3000.0)
        fk = forward_kinematics(geometry, np.r_[coarse, 0.0, 0.0, 0.0])
        # at rest the closures hold to ~1e-15 m; the settling test stops at 1e-13 rad
        assert state.closure_error < 1e-12
        assert rotation_angle_between(state.r, fk.pose.r) < 1e-12
        np.testing.assert_allclose(state.t, fk.pose.t, atol=1e-12)
        np.testing.assert_allclose(state.fine, 0.0, atol=1e-12)


def test_free_base_map_preserves_kinetic_energy():
    """A single body: Pinocchio's [v_L; omega_L] at the link origin and PyBullet's
    [omega_I; v_I] at the principal centre-of-mass frame give one kinetic energy."""
    rng = np.random.default_rng(5)
    c = rng.normal(size=3) * 0.1
    r_i = exp_so3(rng.normal(size=3))
    m, inertia_diag = 2.0, np.array([0.1, 0.2, 0.25])
    v_l, w_l = rng.normal(size=3), rng.normal(size=3)
    # energy from the link-frame twist, inertia about the COM in link axes
    i_link = r_i @ np.diag(inertia_diag) @ r_i.T
    v_com = v_l + np.cross(w_l, c)
    energy = 0.5 * m * v_com @ v_com + 0.5 * w_l @ i_link @ w_l
    u = pb_engine.free_base_map(c, r_i) @ np.r_[v_l, w_l]
    m_pyb = np.zeros((6, 6))
    m_pyb[:3, :3] = np.diag(inertia_diag)
    m_pyb[3:, 3:] = m * np.eye(3)
    np.testing.assert_allclose(0.5 * u @ m_pyb @ u, energy, rtol=1e-14)


def test_mass_matrices_agree_on_the_platform_body(urdf):
    _, platform, *_ = split_floating(urdf)
    path = urdf.parent / "platform_only.urdf"
    path.write_text(platform, encoding="utf-8")
    pos, rot = np.array([0.3, -0.1, 0.2]), exp_so3([0.2, -0.4, 0.1])
    m_p, names = pin_engine.mass_matrix(
        path, {}, free_base=True, base_position=pos, base_rotation=rot
    )
    m_b, _ = pb_engine.mass_matrix(
        path, {}, free_base=True, base_position=pos, base_rotation=rot, order=names
    )
    # the platform's inertias are diagonal, so Bullet's re-diagonalization is exact
    np.testing.assert_allclose(m_b, m_p, atol=1e-13 * np.abs(m_p).max())


def test_engine_load_errors_are_psm_errors(tmp_path):
    bad = tmp_path / "bad.urdf"
    bad.write_text("<robot name='x'><link name='a'/></robot>", encoding="utf-8")
    from psm.errors import PsmError

    with pytest.raises(PsmError):
        pin_engine.PinocchioModel(bad)


def test_pybullet_refuses_a_diverging_simulation(urdf):
    """Negative fine-leg damping pumps energy in: the run must end in an EngineError
    (diverged, unsettled or closures torn open), never in a number."""
    with pb_engine.PyBulletModel(urdf) as model, pytest.raises(EngineError):
        model.settle(np.array([0.01, -0.008, 0.012]), damping=-5e3)


def test_check_urdf_refuses_a_broken_file(tmp_path, urdf):
    from psm.errors import UrdfError
    from psm.urdf import check_urdf

    text = urdf.read_text(encoding="utf-8").replace(
        '<child link="c2_cross"/>', '<child link="c2_crosss"/>'
    )
    bad = tmp_path / "bad.urdf"
    bad.write_text(text, encoding="utf-8")
    with pytest.raises(UrdfError):
        check_urdf(bad)
    check_urdf(urdf)


def test_pinocchio_constraint_models_match_the_closure_jacobian(pin_model):
    """The RigidConstraintModel closures (used by Pinocchio's constrained dynamics) and
    psm's own point-closure Jacobian admit the same motions."""
    from scipy.linalg import null_space

    state = pin_model.solve_closed_loop(np.array([0.01, -0.008, 0.012, 1e-3, -5e-4, 3e-4]))
    j_pin = pin_model.constraint_jacobian(state.q)
    j_own = pin_model.closure_jacobian(state.q)
    assert j_pin.shape == j_own.shape == (18, pin_model.model.nv)
    # same null space (16 = 34 - 18 motions), to round-off of unit-scale Jacobians
    np.testing.assert_allclose(j_pin @ null_space(j_own), 0.0, atol=1e-12)
    np.testing.assert_allclose(j_own @ null_space(j_pin), 0.0, atol=1e-12)


def test_pybullet_free_run_refuses_a_torn_closure(urdf, geometry, monkeypatch):
    """A wrench far beyond anything the joints can carry tears the closures open: the
    run ends in an EngineError, not in a response (the stroke check, which would stop it
    first, is out of the way so that the closure check is what fires)."""
    from psm.engines import pybullet_dynamics
    from psm.engines.pybullet_dynamics import run
    from psm.model.adjustment import adjust

    coarse = adjust(geometry, np.zeros(3)).coarse
    wrench = np.zeros((600, 6))
    wrench[:, 3] = 1e10  # N*m about x, on a 9 t bus
    monkeypatch.setattr(pybullet_dynamics, "stroke_reached", lambda *a, **k: None)
    with (
        pb_engine.PyBulletModel(urdf, fixed_support=False) as model,
        pytest.raises(EngineError, match="closure opened"),
    ):
        run(model, coarse, wrench, dt=1e-4, settle_damping=3000.0)
    with pb_engine.PyBulletModel(urdf) as model, pytest.raises(EngineError, match="free"):
        run(model, coarse, wrench, dt=1e-4, settle_damping=3000.0)


# --------------------------------------------------------------------------------------
# time-domain runs in PyBullet


@pytest.fixture(scope="module")
def coarse_home(geometry):
    from psm.model.adjustment import adjust

    return adjust(geometry, np.zeros(3)).coarse


def _run(urdf, coarse, wrench, **kwargs):
    from psm.engines.pybullet_dynamics import run

    with pb_engine.PyBulletModel(urdf, fixed_support=False) as model:
        return run(model, coarse, wrench, dt=1e-4, settle_damping=3000.0, **kwargs)


def test_pybullet_controller_sees_what_is_recorded(urdf, coarse_home, reference):
    """The per-step measurement given to the controller (plain floats) is the record's
    previous sample (computed afterwards in numpy), its acceleration the velocity
    difference over the step; a zero controller changes nothing."""
    from psm.signals.excitation import support_wrench

    w = support_wrench(reference.disturbance, stream=4, duration=0.02).wrench
    seen = []

    def controller(t, meas):
        seen.append(meas)
        return (0.0, 0.0, 0.0)

    h = _run(urdf, coarse_home, w, controller=controller)
    passive = _run(urdf, coarse_home, w)
    np.testing.assert_array_equal(h.platform, passive.platform)
    assert len(seen) == h.samples
    for k in (1, 33, h.samples - 1):
        meas = seen[k]
        # two paths to the same numbers: round-off of metre-scale world positions and
        # unit quaternions (~1e-15), and of velocity differences over dt for accelerations
        np.testing.assert_allclose(meas.base, h.base[k - 1], rtol=0, atol=2e-15)
        np.testing.assert_allclose(meas.platform, h.platform[k - 1], rtol=0, atol=2e-15)
        np.testing.assert_array_equal(meas.fine, h.fine[k - 1])
        np.testing.assert_allclose(meas.base_velocity, h.base_velocity[k - 1], rtol=0, atol=1e-15)
        np.testing.assert_allclose(
            meas.base_acceleration, h.base_acceleration[k - 1], rtol=0, atol=2e-11
        )


def test_spring_torques_are_the_array_formula_bit_for_bit():
    """The per-step springs and dampers in plain floats (settling and a run's loop) are
    the same operations as ``-k (q - q0) - c qd`` on numpy arrays, element by element,
    so the same bits (signed zeros included): a run's record does not move."""
    rng = np.random.default_rng(3)
    n = 200
    k = rng.uniform(0.0, 5e4, n)
    q0 = rng.normal(0.0, 1e-3, n)
    c = np.where(rng.random(n) < 0.3, 0.0, rng.uniform(0.0, 300.0, n))
    q = q0 + rng.normal(0.0, 1e-6, n)
    q[:5] = q0[:5]  # springs at rest: zeros whose signs must agree
    qd = rng.normal(0.0, 1e-3, n) * (rng.random(n) < 0.8)
    qd[5:10] = -0.0
    terms = list(zip(k.tolist(), q0.tolist(), c.tolist(), strict=True))
    got = np.array(pb_engine.spring_torques(terms, q.tolist(), qd.tolist()))
    want = -k * (q - q0) - c * qd
    assert got.tobytes() == want.tobytes()


def test_pybullet_force_at_a_point_is_force_and_torque_at_the_origin(urdf, coarse_home, reference):
    """A force at a point of the support module equals the same force at the base origin
    plus the torque point x force, to first order: the body-fixed lever turns with the
    support module, so the runs differ by its rotation since the start (relative)."""
    from psm.signals.excitation import at_base_origin, support_wrench

    w = support_wrench(reference.disturbance, stream=5, duration=0.05).wrench
    point = np.array([0.3, 0.5, -1.2])
    a = _run(urdf, coarse_home, w, point=point)
    b = _run(urdf, coarse_home, at_base_origin(w, point))
    turned = float(np.max(np.linalg.norm(a.base[:, 3:], axis=1)))
    for x, y in ((a.platform, b.platform), (a.base, b.base)):
        np.testing.assert_allclose(x, y, rtol=0, atol=3 * turned * np.abs(x).max())
    c = _run(urdf, coarse_home, w)
    assert np.abs(c.base - a.base).max() > 0.1 * np.abs(a.base).max()


def test_pybullet_and_pinocchio_run_the_same_history(urdf, coarse_home, reference):
    """Both engines step by semi-implicit Euler, so over 0.2 s of the design's disturbance
    they may differ only by their closure errors (each engine's bound over the smallest
    platform joint radius, relative to the platform signal; nothing for the base) and by
    second-order terms one may treat differently, at most the amplitude-dependent part N
    of the response (measured from a Pinocchio run at 1 % of the amplitude): the bound
    of dynamics.time_response_engines for the engines against each other."""
    from psm.engines.pinocchio_sim import CLOSURE_BOUND as PINOCCHIO_CLOSURE
    from psm.engines.pinocchio_sim import Simulator
    from psm.signals.excitation import support_wrench

    w = support_wrench(reference.disturbance, stream=6, duration=0.2).wrench
    b = _run(urdf, coarse_home, w)
    m = pin_engine.PinocchioModel(urdf)
    sim = Simulator(m, m.solve_closed_loop(np.r_[coarse_home, 0.0, 0.0, 0.0]).q)
    p, small = sim.run(w, dt=1e-4), sim.run(0.01 * w, dt=1e-4)
    radius = float(np.min(np.linalg.norm(reference.platform_points, axis=1)))
    for get, closures in (
        (lambda h: h.relative_platform, pb_engine.CLOSURE_BOUND + PINOCCHIO_CLOSURE),
        (lambda h: h.base, 0.0),
    ):
        ref = get(p)
        norm = np.sqrt(np.sum(ref**2))
        rms = norm / np.sqrt(len(ref))
        n_part = np.sqrt(np.sum((ref - get(small) / 0.01) ** 2)) / 0.99 / norm
        bound = n_part + closures / radius / rms
        assert np.sqrt(np.sum((get(b) - ref) ** 2)) / norm < bound


@pytest.mark.parametrize(
    ("output", "match"),
    [(np.zeros(4), "shape"), (np.array([np.inf, 0.0, 0.0]), "finite"), ("abc", "three numbers")],
)
def test_pybullet_refuses_a_bad_controller_output(urdf, coarse_home, output, match):
    from psm.errors import ParameterError

    with pytest.raises(ParameterError, match=match):
        _run(urdf, coarse_home, np.zeros((5, 6)), controller=lambda t, meas: output)


def test_pybullet_refuses_bad_run_inputs(urdf, coarse_home):
    from psm.errors import ParameterError

    with pytest.raises(ParameterError, match="time step"):
        from psm.engines.pybullet_dynamics import run

        with pb_engine.PyBulletModel(urdf, fixed_support=False) as model:
            run(model, coarse_home, np.zeros((5, 6)), dt=0.0, settle_damping=3000.0)
    with pytest.raises(ParameterError, match="wrench"):
        _run(urdf, coarse_home, np.zeros((5, 3)))


def test_pybullet_stroke_ends_or_stops_the_run(urdf, coarse_home):
    """100 N on a 50 kN/m fine leg asks for 2 mm, beyond its 1.5 mm stroke."""
    push = lambda t, meas: np.array([100.0, 0.0, 0.0])  # noqa: E731
    with pytest.raises(EngineError, match="stroke"):
        _run(urdf, coarse_home, np.zeros((3000, 6)), controller=push)
    h = _run(urdf, coarse_home, np.zeros((3000, 6)), controller=push, stop_on_stroke=True)
    assert h.ended is not None and "stroke" in h.ended and h.samples < 3000


def test_pybullet_errors_are_engine_errors(urdf, coarse_home):
    """PyBullet's own error (here: the server is gone) reaches the caller as EngineError."""
    model = pb_engine.PyBulletModel(urdf, fixed_support=False)
    model.close()
    with pytest.raises(EngineError, match=r"hold or release the support module: .*onnected"):
        model.settle(coarse_home, damping=3000.0)
