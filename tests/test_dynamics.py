"""The dynamic model: support module, Appendix A, effective masses, Pinocchio's exact
matrices and linearization, frame conversions."""

from __future__ import annotations

import numpy as np
import pytest

from psm.engines import pinocchio_dynamics as pd
from psm.engines.pinocchio import PinocchioModel
from psm.errors import DesignError
from psm.model.appendix_a import coarse_leg, fine_leg, leg_matrices
from psm.model.dynamics import appendix_a_model, platform_mass
from psm.model.kinematics import Geometry
from psm.model.support import scaled_support, support_matrices
from psm.urdf import write_urdf

RPY = np.radians([5.0, -3.0, 8.0])


@pytest.fixture(scope="module")
def pin_ref(tmp_path_factory, reference) -> PinocchioModel:
    return PinocchioModel(write_urdf(reference, tmp_path_factory.mktemp("u") / "ref.urdf"))


@pytest.fixture(scope="module")
def pin_ideal(tmp_path_factory, ideal) -> PinocchioModel:
    return PinocchioModel(write_urdf(ideal, tmp_path_factory.mktemp("u") / "ideal.urdf"))


def _closed(pin: PinocchioModel, design, rpy=RPY):
    pm = appendix_a_model(design, rpy)
    return pm, pin.solve_closed_loop(np.r_[pm.coarse, 0.0, 0.0, 0.0]).q


def _assert_support_blocks(pin: PinocchioModel, q: np.ndarray, design) -> None:
    """Pinocchio's support-only reduced matrix in (d_f, q_b, x_m) against Eq. 22-23,
    to round-off of the bus's ~1e4 kg entries."""
    m_sup, _ = pd.reduced_mass_matrix(pin, q, "fine", bodies="support")
    sm = support_matrices(design)
    scale = np.abs(sm.m_b).max()
    np.testing.assert_allclose(m_sup[3:9, 3:9], sm.m_b, atol=1e-13 * scale)
    np.testing.assert_allclose(m_sup[3:9, 9:], sm.m_b12, atol=1e-13 * scale)
    np.testing.assert_allclose(m_sup[9:, 9:], sm.m_b22, atol=1e-13 * scale)


def _assert_spd(m: np.ndarray, semi: bool = False) -> None:
    np.testing.assert_allclose(m, m.T, atol=1e-12 * np.abs(m).max())
    lam = np.linalg.eigvalsh(m)
    assert lam[0] >= -1e-12 * lam[-1] if semi else lam[0] > 0.0


def test_mass_matrices_are_symmetric_positive(reference):
    pm = appendix_a_model(reference, RPY)
    sm = pm.linear.support
    _assert_spd(pm.m_p)
    _assert_spd(pm.legs.full(), semi=True)
    _assert_spd(sm.m_b)
    _assert_spd(sm.m_b22)
    _assert_spd(np.block([[sm.m_b, sm.m_b12], [sm.m_b12.T, sm.m_b22]]))
    lin = pm.linear
    _assert_spd(lin.m_ef)
    full = np.block(
        [
            [lin.m_ef, lin.m_efb, np.zeros((3, sm.modes))],
            [lin.m_efb.T, lin.m_eb, sm.m_b12],
            [np.zeros((sm.modes, 3)), sm.m_b12.T, sm.m_b22],
        ]
    )
    _assert_spd(full)
    assert np.all(np.diag(sm.k_bm) > 0.0)


def test_appendix_a_against_a_direct_kinetic_energy(ideal):
    """A17-A25 against the energy summed part by part: for thin legs every part's
    velocity follows from the joint-point velocities (w = P (v_p - v_b) / l), and a spin
    about the axis carries no energy."""
    g = Geometry.from_design(ideal)
    pm = appendix_a_model(ideal, RPY)
    t, r = pm.pose.t, pm.pose.r
    rng = np.random.default_rng(3)
    qd_p, qd_b = rng.normal(size=6), rng.normal(size=6)
    energy = 0.0
    for i in range(6):
        rho = r @ g.platform_points[i]
        rb = g.base_points[i]
        v_p = qd_p[:3] + np.cross(qd_p[3:], rho)
        v_b = qd_b[:3] + np.cross(qd_b[3:], rb)
        leg = t + rho - rb
        length = np.linalg.norm(leg)
        n = leg / length
        w = (np.eye(3) - np.outer(n, n)) @ (v_p - v_b) / length  # omega x n
        if i < 3:
            c = coarse_leg(ideal, length)
            v = v_b + c.rho * w
            energy += 0.5 * c.m * v @ v + 0.5 * c.mu * w @ w
        else:
            f = fine_leg(ideal, length)
            v_u, v_d = v_p - f.rho_u * w, v_b + f.rho_d * w
            energy += 0.5 * (f.m_u * v_u @ v_u + f.m_d * v_d @ v_d + (f.mu_u + f.mu_d) * w @ w)
    x = np.r_[qd_p, qd_b]
    legs = leg_matrices(ideal, g, t, r)
    np.testing.assert_allclose(0.5 * x @ legs.full() @ x, energy, rtol=1e-13)


def test_frames_platform_and_support_blocks(pin_ref, reference):
    """Pinocchio's reduced matrices of the platform body alone and of the support module
    alone, in psm's twist coordinates, are Eq. 20 (M_p) and Eq. 22-23 (M_b, M_b12, M_b22)."""
    pm, q = _closed(pin_ref, reference)
    m_plat, basis = pd.reduced_mass_matrix(pin_ref, q, "platform", bodies="platform")
    assert basis.labels[:6] == tuple(f"q_p{k}" for k in range(6))
    np.testing.assert_allclose(
        m_plat[:6, :6], platform_mass(reference, pm.pose.r), atol=1e-12 * np.abs(m_plat).max()
    )
    _assert_support_blocks(pin_ref, q, reference)


def test_ideal_variant_matches_pinocchio(pin_ideal, ideal):
    pm, q = _closed(pin_ideal, ideal)
    exact, _ = pd.reduced_mass_matrix(pin_ideal, q, "platform", bodies="legs", coarse="rigid")
    np.testing.assert_allclose(pm.legs.full(), exact[:12, :12], atol=1e-13 * np.abs(exact).max())
    reduced, _ = pd.reduced_mass_matrix(pin_ideal, q, "fine")
    np.testing.assert_allclose(reduced[:3, :3], pm.linear.m_ef, rtol=1e-12)
    np.testing.assert_allclose(
        reduced[:3, 3:9], pm.linear.m_efb, atol=1e-12 * np.abs(pm.linear.m_efb).max()
    )


def test_linearization_has_the_modes_of_the_exact_matrices(pin_ref, reference):
    """Pinocchio's constrained linearization and the quadratic eigenproblem of the exact
    reduced matrices (M, C, K in (d_f, q_b, x_m)) have the same poles."""
    pm, q = _closed(pin_ref, reference)
    locked, ql = pin_ref.locked([f"{n}_slide" for n in pin_ref.leg_names[:3]], q)
    ss = pd.linearize(locked, ql)
    m, _ = pd.reduced_mass_matrix(pin_ref, q, "fine")
    sm = pm.linear.support
    k = np.zeros_like(m)
    c = np.zeros_like(m)
    k[:3, :3] = pm.linear.k_f
    c[:3, :3] = pm.linear.c_f
    k[9:, 9:] = sm.k_bm
    c[9:, 9:] = sm.c_bm
    n = m.shape[0]
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(m, k), -np.linalg.solve(m, c)]])
    poles = np.sort_complex(np.linalg.eigvals(a))
    lin = np.sort_complex(np.linalg.eigvals(ss.a))
    moving = np.abs(poles) > 1e-6  # the six rigid-body modes sit at 0 in both
    np.testing.assert_allclose(lin[np.abs(lin) > 1e-6], poles[moving], rtol=1e-8)


def test_scaled_support_refuses_non_positive_modes(reference):
    sm = reference.support_module
    with pytest.raises(DesignError, match="frequency scale"):
        scaled_support(sm, frequency=0.0)
    with pytest.raises(DesignError, match="mass scale"):
        scaled_support(sm, mass=-1.0)
    double = scaled_support(sm, frequency=2.0)
    k0 = np.diag(support_matrices(reference).k_bm)
    k2 = np.diag(support_matrices(reference, double).k_bm)
    np.testing.assert_allclose(k2, 4.0 * k0, rtol=1e-14)


def test_idealize_gives_the_shipped_ideal_variant(reference, ideal):
    from psm.model.appendix_a import idealize

    made = idealize(reference).parts
    for field in made.__dataclass_fields__:
        a, b = getattr(made, field), getattr(ideal.parts, field)
        assert a.mass == b.mass and a.thin == b.thin, field
        np.testing.assert_array_equal(a.com, b.com)
        np.testing.assert_allclose(a.inertia, b.inertia, rtol=1e-15, atol=0)


def test_a_tilted_mount_keeps_the_frames_straight(tmp_path, reference):
    """With the base mounted rotated on the support module, the analytic support matrices
    (base axes) and Pinocchio's reduced ones still agree to round-off."""
    from dataclasses import replace

    sm = replace(reference.support_module, mount_rpy=np.array([0.1, 0.2, 0.3]), name="tilt")
    tilted = replace(reference, name="tilted", support_module=sm)
    pin = PinocchioModel(write_urdf(tilted, tmp_path / "tilted.urdf"))
    _, q = _closed(pin, tilted)
    _assert_support_blocks(pin, q, tilted)


def test_exact_linear_model_on_the_ideal_variant_is_appendix_a(pin_ideal, ideal):
    """Where Appendix A is exact, the linear model built from Pinocchio alone (reduced
    mass matrix, platform Jacobian on the basis, URDF springs and damping) is the analytic
    one built from the design: masses to round-off (1e-12 of the entries, the 34x34
    null-space solve), kinematic Jacobians to round-off, springs and damping exactly as
    written (the URDF's numbers read back)."""
    from psm.model.support import array_damping, array_stiffness

    pm, q = _closed(pin_ideal, ideal)
    ex, an = pd.exact_linear_model(pin_ideal, q), pm.linear
    for name in ("m_ef", "m_efb", "m_eb"):
        a, e = getattr(an, name), getattr(ex, name)
        np.testing.assert_allclose(e, a, rtol=0, atol=1e-12 * np.abs(a).max(), err_msg=name)
    np.testing.assert_allclose(ex.j_theta_f, an.j_theta_f, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ex.j_theta_b, an.j_theta_b, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(ex.k_f, an.k_f)
    np.testing.assert_array_equal(ex.c_f, an.c_f)
    sm = ideal.support_module
    np.testing.assert_allclose(np.diag(ex.support.k_bm), array_stiffness(sm), rtol=1e-15)
    np.testing.assert_allclose(np.diag(ex.support.c_bm), array_damping(sm), rtol=1e-15)
    assert ex.support.names == tuple(j.name for j in sm.array_joints)
    scale = np.abs(an.support.m_b).max()
    np.testing.assert_allclose(ex.support.m_b, an.support.m_b, rtol=0, atol=1e-13 * scale)


def test_linearization_names_and_acceleration_output(pin_ref, reference):
    """The base-acceleration output (with its feedthrough) is s^2 times the base-motion
    output at every frequency: its C and D rows are built from the acceleration, the
    base rows from the positions, two different constructions of one identity."""
    _, q = _closed(pin_ref, reference)
    ss = pd.locked_linearization(pin_ref, q)
    assert ss.inputs == (("wrench", 6), ("fine_force", 3))
    assert [name for name, _ in ss.outputs] == ["platform", "base", "fine", "base_acc"]
    assert np.abs(ss.d[ss.output("base_acc")]).max() > 0.0
    f = np.array([0.3, 4.4, 37.0, 800.0])
    s2 = (2j * np.pi * f)[:, None, None] ** 2
    acc = ss.frequency_response(f, "base_acc")
    base = ss.frequency_response(f, "base")
    np.testing.assert_allclose(acc, s2 * base, rtol=0, atol=1e-8 * np.abs(acc).max())
    # The feedthrough itself, by another path: the instantaneous acceleration per force
    # is the inverse of the reduced mass matrix (crba on the closure's null space, not the
    # constrained-dynamics derivatives); the wrench is the generalized force of q_b, the
    # actuator force that of d_f. Round-off of a 13x13 inverse (cond ~1e6): 1e-8.
    mass, basis = pd.reduced_mass_matrix(pin_ref, q, "fine")
    blocks = pd.Blocks.of(basis)
    inv = np.linalg.inv(mass)
    want = np.hstack([inv[np.ix_(blocks.base, blocks.base)], inv[np.ix_(blocks.base, blocks.fine)]])
    got = ss.d[ss.output("base_acc")]
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-8 * np.abs(want).max())


def test_plant_from_the_state_space_is_eq_43_44(pin_ref, reference):
    """A(s), C(s) from Pinocchio's state space against the analytic block elimination on
    Pinocchio's exact matrices (the two paths of transmissibility.plant_engines; ~1e-9,
    round-off amplified by the resonances)."""
    from psm.model import transmissibility as tr

    _, q = _closed(pin_ref, reference)
    f = np.logspace(-1, 3, 60)
    a_p, c_p = pd.plant(pd.locked_linearization(pin_ref, q), f)
    a_e, c_e = tr.plant(pd.exact_linear_model(pin_ref, q), f)
    for got, want in ((a_e, a_p), (c_e, c_p)):
        rel = np.linalg.norm(got - want, 2, axis=(1, 2)) / np.linalg.norm(want, 2, axis=(1, 2))
        assert rel.max() < 1e-7


def test_blocks_refuse_a_basis_without_the_fine_coordinates(pin_ref, reference):
    from psm.errors import EngineError

    _, q = _closed(pin_ref, reference)
    basis = pd.velocity_basis(pin_ref, q, "platform")  # (q_p, q_b, x_m): no d_f
    with pytest.raises(EngineError, match="lacks"):
        pd.Blocks.of(basis)
