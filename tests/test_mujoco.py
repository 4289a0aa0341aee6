"""The MuJoCo adapter against Pinocchio and the analytic model: tree and closed-loop mass
matrices, closed and settled poses, the linearization's frequency response, a
time-domain run; refusals and MuJoCo's warnings as psm errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco")

from psm.engines import mujoco as mj_engine
from psm.engines import mujoco_dynamics as md
from psm.engines import pinocchio_dynamics as pd
from psm.engines.pinocchio import PinocchioModel
from psm.engines.pinocchio_sim import Simulator
from psm.errors import EngineError, UrdfError
from psm.model.kinematics import forward_kinematics
from psm.model.rotations import rotation_angle_between
from psm.urdf import write_urdf

DT = 1e-4
COARSE = np.array([0.01, -0.005, 0.012])
#: solimp's impedance: the share of the reference acceleration a soft closure realizes.
#: The reduced dynamics then differ from the hard closures' at most by 1 - d, relative.
SOFTNESS = 1.0 - mj_engine.SOLIMP[0]


@pytest.fixture(scope="module")
def urdf(tmp_path_factory, reference) -> Path:
    return write_urdf(reference, tmp_path_factory.mktemp("urdf") / "ref.urdf")


@pytest.fixture(scope="module")
def pin_model(urdf):
    return PinocchioModel(urdf)


@pytest.fixture(scope="module")
def free_model(urdf):
    """MuJoCo with the support module free and the coarse legs locked at COARSE, and its
    closed configuration (fine legs at zero)."""
    mm = mj_engine.MujocoModel(urdf, fixed_support=False, locked_coarse=COARSE, dt=DT)
    return mm, mm.solve_closed_loop(np.zeros(3)).qpos


@pytest.fixture(scope="module")
def pin_case(pin_model):
    return pin_model.solve_closed_loop(np.r_[COARSE, 0.0, 0.0, 0.0]).q


@pytest.fixture(scope="module")
def variant_urdfs(tmp_path_factory) -> dict[str, Path]:
    from psm.design import ideal_design, mirror_design

    out = tmp_path_factory.mktemp("urdf")
    return {"mirror": write_urdf(mirror_design(), out / "mirror.urdf"),
            "ideal": write_urdf(ideal_design(), out / "ideal.urdf")}  # fmt: skip


@pytest.mark.parametrize("which", ["reference", "mirror", "ideal"])
def test_tree_mass_matrix_equals_pinocchio(urdf, variant_urdfs, which):
    """Support fixed, every joint at zero: MuJoCo's platform slides (base axes) and ball
    (local axes) are Pinocchio's free-flyer ``[v; omega]`` where the platform is not
    turned, so the matrices are equal entry by entry, joints mapped by name. The mirror
    variant's two-axis hinge link and the ideal variant's U-joint crosses are massless and
    the ideal variant's thin legs have no inertia about their axes, which MuJoCo does not
    compile: the adapter bounds them by BOUND_MASS and BOUND_INERTIA (1e-14), far below
    the tolerance."""
    import pinocchio as pin

    urdf = urdf if which == "reference" else variant_urdfs[which]
    mm = mj_engine.MujocoModel(urdf, fixed_support=True)
    if which == "mirror":
        hinge = mm.model.body("secondary_mirror_hinge")
        assert hinge.mass[0] == mj_engine.BOUND_MASS
        assert np.all(hinge.inertia == mj_engine.BOUND_INERTIA)
    m_mj = mm.tree_mass_matrix(mm.neutral())
    model = pin.buildModelFromUrdf(str(urdf))
    m_pin = pin.crba(model, model.createData(), pin.neutral(model))
    m_pin = np.triu(m_pin) + np.triu(m_pin, 1).T
    order = []
    for k in range(1, model.njoints):
        name = model.names[k]
        if name == "platform_float":
            order += [mm.v_index(j) for j in mj_engine.PLATFORM_JOINTS[:3]]
            order += list(mm.v_range("platform_ball"))
        else:
            order.append(mm.v_index(name))
    m_mj = m_mj[np.ix_(order, order)]
    # two composite-rigid-body sums of the same inertias: round-off, ~1e-15 of the largest
    np.testing.assert_allclose(m_mj, m_pin, rtol=0, atol=1e-13 * np.abs(m_pin).max())


def test_reduced_mass_matrix_equals_pinocchio(free_model, pin_model, pin_case):
    """``S^T M S`` in ``(d_f, q_b, x_m)`` from MuJoCo's equality Jacobian and ``mj_fullM``
    against Pinocchio's from its closure Jacobian and ``crba``, at the same closed pose."""
    mm, qpos = free_model
    m_mj, labels = mm.reduced_mass_matrix(qpos)
    m_pin, basis = pd.reduced_mass_matrix(pin_model, pin_case, "fine")
    idx = [basis.labels.index(label) for label in labels]
    m_pin = m_pin[np.ix_(idx, idx)]
    # both configurations closed to < 1e-14 m on ~0.3 m legs (1e-13 relative); the rest
    # is round-off of two 31- and 34-coordinate solves and products
    closure = float(np.max(np.abs(mm.closure_residual(qpos))))
    assert closure <= mj_engine.NEWTON_TOL
    np.testing.assert_allclose(m_mj, m_pin, rtol=0, atol=1e-12 * np.abs(m_pin).max())


def test_equality_jacobian_is_the_closure_jacobian(free_model):
    """MuJoCo's connect rows (``mj_jacDifPair``, common ancestors not skipped: ``mj_jac``
    at the first site minus at the second, at their world positions) against ours
    (``mj_jacSite`` at each site, subtracted): the same point Jacobians of the same
    kinematics, so they differ only if MuJoCo sums or subtracts in another order (e.g. a
    sparse path), a few ulp of the largest entry; measured equal bit for bit (MuJoCo 4.2)."""
    mm, qpos = free_model
    j_eq, j_closure = mm.equality_jacobian(qpos), mm.closure_jacobian(qpos)
    # entries are unit axes and lever arms below 1 m (largest 1.0): 4 ulp of it
    atol = 4 * np.finfo(float).eps * np.abs(j_closure).max()
    np.testing.assert_allclose(j_eq, j_closure, rtol=0, atol=atol)


def test_closed_and_settled_poses_match_forward_kinematics(urdf, geometry):
    mm = mj_engine.MujocoModel(urdf, fixed_support=True)
    rng = np.random.default_rng(17)
    for _ in range(3):
        d = np.r_[rng.uniform(*geometry.coarse_stroke, 3), rng.uniform(*geometry.fine_stroke, 3)]
        state = mm.solve_closed_loop(d)
        t, r = mm.platform_pose(state.qpos)
        fk = forward_kinematics(geometry, d)
        # both Newton to ~1e-15 m; round-off amplified by cond(J_lp) < 20 (gates.toml)
        np.testing.assert_allclose(t, fk.pose.t, atol=1e-11)
        assert rotation_angle_between(r, fk.pose.r) < 1e-11
    settled = mj_engine.settled_pose(urdf, COARSE, dt=DT, fine_damping=3000.0)
    fk = forward_kinematics(geometry, np.r_[COARSE, 0.0, 0.0, 0.0])
    # at rest a soft closure carries no force and holds at Newton's ~1e-16 m
    assert settled.closure_error < 1e-12
    np.testing.assert_allclose(settled.t, fk.pose.t, atol=1e-11)
    assert rotation_angle_between(settled.r, fk.pose.r) < 1e-11
    np.testing.assert_allclose(settled.fine, 0.0, atol=1e-12)


def _pinocchio_response(pin_model, pin_case, f, out, inp):
    ss = pd.locked_linearization(pin_model, pin_case)
    return ss, ss.sampled_frequency_response(f, DT, "semi-implicit euler", out, inp)


def _smallest_damping_ratio(ss) -> float:
    p = ss.poles()
    p = p[np.abs(p) > 1e-6]
    return float(np.min(-p.real / np.abs(p)))


def test_linearization_matches_pinocchio_by_frequency_response(free_model, pin_model, pin_case):
    """MuJoCo's ``mjd_transitionFD`` against Pinocchio's linearization stepped by the same
    semi-implicit Euler: the closures' softness shifts each mode by at most ``1 - d``
    relative, which a mode of damping ratio ``zeta`` turns into at most ``(1 - d) /
    (2 zeta)`` of the response at its resonance."""
    mm, qpos = free_model
    dm = md.linearize(mm, qpos)
    f = np.logspace(-1, 2, 60)
    for out, inp in (("platform", "wrench"), ("base", "wrench"), ("fine", "fine_force")):
        ss, h_pin = _pinocchio_response(pin_model, pin_case, f, out, inp)
        h_mj = dm.frequency_response(f, out, inp)
        bound = SOFTNESS / (2 * _smallest_damping_ratio(ss))
        err = np.linalg.norm(h_mj - h_pin, axis=(1, 2)) / np.linalg.norm(h_pin, axis=(1, 2))
        assert err.max() < bound, (out, inp, err.max(), bound)
    # the modes themselves, within 1 - d
    ss = pd.locked_linearization(pin_model, pin_case)
    p_pin = ss.poles()
    s_mj = dm.modes()
    for p in p_pin[np.abs(p_pin) > 1.0]:  # the suspension and array modes
        nearest = s_mj[np.argmin(np.abs(s_mj - p))]
        assert abs(nearest - p) / abs(p) < SOFTNESS


def test_run_matches_the_pinocchio_simulator(free_model, pin_model, pin_case):
    """0.3 s of a seeded wrench at a point of the support module in both simulators (the
    same semi-implicit Euler): what differs is the soft closures' mode shift, ``1 - d``
    of each mode's frequency, a phase drift of at most ``(1 - d) 2 pi f T`` over the run
    for the fastest mode f."""
    mm, qpos = free_model
    rng = np.random.default_rng(5)
    n = 3000
    w = np.hstack([rng.normal(0, 50, (n, 3)), rng.normal(0, 20, (n, 3))])
    point = np.array([0.1, 0.2, -1.0])
    h_mj = md.run(mm, qpos, w, point=point)
    h_pin = Simulator(pin_model, pin_case).run(w, dt=DT, point=point)
    f_top = np.max(np.abs(pd.locked_linearization(pin_model, pin_case).poles())) / (2 * np.pi)
    bound = SOFTNESS * 2 * np.pi * f_top * n * DT
    a, b = h_mj.relative_platform, h_pin.relative_platform
    assert np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)) < bound
    np.testing.assert_allclose(h_mj.base, h_pin.base, rtol=0, atol=bound * np.abs(h_pin.base).max())
    assert h_mj.closure_error < mj_engine.RUN_CLOSURE_BOUND


def test_controller_sees_what_is_recorded(free_model):
    """The controller's view of step k is the record of step k - 1; its fine-leg rates
    are the slides' ``qvel``, which MuJoCo's semi-implicit Euler integrates into the
    positions: ``q_k = q_(k-1) + dt v_k``."""
    mm, qpos = free_model
    seen = []

    def controller(t, m):
        seen.append((m.base.copy(), m.platform.copy(), m.fine.copy(), m.fine_velocity.copy()))
        return [1.0, -2.0, 0.5]  # [N] on the fine legs: their rates are not zero

    w = np.zeros((50, 6))
    w[:, 0] = 100.0
    h = md.run(mm, qpos, w, controller=controller)
    # the measurement of step k is the record of step k - 1 (state before the step)
    for k in range(1, 50):
        np.testing.assert_allclose(seen[k][0], h.base[k - 1], atol=1e-15)
        np.testing.assert_allclose(seen[k][1], h.platform[k - 1], atol=1e-15)
        np.testing.assert_allclose(seen[k][2], h.fine[k - 1], atol=1e-15)
    np.testing.assert_allclose(h.fine_force, np.tile([1.0, -2.0, 0.5], (50, 1)))
    # fine_velocity: step k sees the state (q_k, v_k) with q_k = q_(k-1) + dt v_k (mj_Euler:
    # mj_integratePos adds dt qvel to a slide's qpos after the velocity update), q_k being
    # h.fine[k - 1] and q_0 what step 0 saw. At rest at the start: exactly zero.
    rate = np.array([s[3] for s in seen])
    fine = np.vstack([seen[0][2], h.fine])  # q_0 .. q_50
    np.testing.assert_array_equal(rate[0], 0.0)
    diff = (fine[1:50] - fine[:49]) / h.dt  # (q_k - q_(k-1)) / dt for k = 1 .. 49
    # round-off: the sum q_(k-1) + dt v_k rounds to eps/2 |q_k| (as does its fused form),
    # dt v_k, the difference and the division each to eps/2 relative
    eps = np.finfo(float).eps
    atol = eps * np.abs(fine).max() / h.dt
    np.testing.assert_allclose(rate[1:], diff, rtol=4 * eps, atol=atol)
    assert np.abs(rate[1:]).max() > 1e6 * atol  # rates well above the round-off bound


def test_bad_inputs_are_named_errors(urdf, free_model, tmp_path):
    mm, _ = free_model
    with pytest.raises(EngineError, match="3 slide positions"):
        mm.solve_closed_loop(np.zeros(6))
    with pytest.raises(EngineError, match="closure"):
        mm.solve_closed_loop(np.array([0.5, 0.0, 0.0]))
    fixed = mj_engine.MujocoModel(urdf, fixed_support=True)
    with pytest.raises(EngineError, match="free support"):
        md.run(fixed, fixed.neutral(), np.zeros((2, 6)))
    with pytest.raises(EngineError, match="free support"):
        fixed.velocity_basis(fixed.neutral())
    with pytest.raises(UrdfError, match="does not parse"):
        mj_engine.MujocoModel(tmp_path / "missing.urdf")
    broken = tmp_path / "broken.urdf"
    broken.write_text(urdf.read_text().replace('link1 link="f6_upper"', 'link1 link="f6_nowhere"'))
    with pytest.raises(UrdfError, match="f6_nowhere"):
        mj_engine.MujocoModel(broken)
    with pytest.raises(UrdfError, match="no joint"):
        mm.joint_id("nope")


def test_mujoco_warnings_are_engine_errors(free_model, tmp_path, monkeypatch):
    """A wrench far beyond anything physical makes MuJoCo's accelerations non-finite or
    huge; MuJoCo warns (mjWARN_BADQACC) and resets; psm refuses the run, naming it."""
    # MuJoCo appends each warning to MUJOCO_LOG.TXT in the working directory: not the repo's
    monkeypatch.chdir(tmp_path)
    mm, qpos = free_model
    w = np.zeros((600, 6))
    w[:, 0] = 1e15  # [N]: 1e11 m/s^2 on the 9 t support module, beyond mjMAXVAL (1e10)
    with pytest.raises(EngineError, match="mjWARN_BADQACC"):
        md.run(mm, qpos, w)


def test_without_mujoco_the_adapter_says_not_installed(monkeypatch, urdf):
    monkeypatch.setattr(mj_engine, "mujoco", None)
    with pytest.raises(EngineError, match="not installed"):
        mj_engine.MujocoModel(urdf)
