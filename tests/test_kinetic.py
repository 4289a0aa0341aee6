"""The exact kinetic energy from the design alone (psm.model.kinetic) against Pinocchio reading
the generated URDF: leg blocks of Eq. 21, the linear model's mass blocks, the open tree's
mass matrix; and a perturbed URDF to show the comparison is not vacuous.

Tolerances. Closed loop: Pinocchio's configuration is Newton-projected to a closure
error of 1e-14 m (``NEWTON_TOL``; it reaches ~4e-16 m), a relative 4e-14 of a 0.25 m leg,
and its reduced matrices come from a 34x34 null-space solve followed by ``S^T M S``: a
few 1e-14 relative to the largest entry at worst. The analytic side is round-off
(~1e-15) and is evaluated at Pinocchio's own platform pose (not the adjustment's, which
is 1e-14 m of fine stroke, ~1e-13 rad, away). So 1e-13 of the largest entry of each
block (the adjustment's own pose would add ~1e-13: the claim allows 1e-12 for it, here
the analytic side sits at Pinocchio's pose, so 1e-13); measured at most 9e-15 over the
five variants and seven poses. ``M_eb`` is also compared without the bus's bulk ``M_b`` (a
1e4 kg bus would hide a leg error below 1e-12 of ``M_eb``). Open tree: ``crba`` is a
recursive sum a few bodies deep, no solve: 1e-13 of the Cauchy-Schwarz scale
``sqrt(M_ii M_jj)`` of each entry, measured at most 5e-15. The perturbations at the end
move the comparison to 1e-11 .. 1e-6.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from lxml import etree

from psm.design import Design, SupportModule, ideal_design, mirror_design, reference_design
from psm.engines import pinocchio_dynamics as pd
from psm.engines.pinocchio import PinocchioModel
from psm.errors import ParameterError, WorkspaceError
from psm.model.appendix_a import LegMatrices
from psm.model.dynamics import appendix_a_model, effective, pose_for
from psm.model.kinematics import Geometry, Pose, leg_vectors
from psm.model.kinetic import (
    TreeConfiguration,
    closed_leg_motion,
    exact_leg_matrices,
    exact_model,
    exact_model_at,
    leg_bodies,
    tree_kinetic_energy,
    tree_mass_matrix,
    tree_velocity_labels,
)
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.urdf import build_urdf
from psm.validation import claims_kinetic as ck

CLOSED_RTOL = 1e-13  # of the largest entry of a block (module docstring)
TREE_RTOL = 1e-13  # of sqrt(M_ii M_jj) (module docstring)
VARIANTS = ("reference", "ideal", "light", "tilted", "mirror")
LEG_BLOCKS = ("m_a", "m_b", "m_ab")
MODEL_BLOCKS = ("m_ef", "m_efb", "m_eb")


def _variant(name: str) -> tuple[Design, SupportModule | None]:
    ref = reference_design()
    if name == "reference":
        return ref, None
    if name == "ideal":
        return ideal_design(), None
    if name == "light":
        return ref, ref.support_module_light
    if name == "mirror":
        return mirror_design(), None
    sm = replace(ref.support_module, mount_rpy=np.array([0.1, -0.2, 0.3]), name="tilt")
    return replace(ref, name="tilted", support_module=sm), None


def _random_orientations(design: Design, count: int, seed: int) -> list[tuple[float, ...]]:
    """Seeded orientations [deg] inside the workspace (roll, pitch within 5 deg, yaw 10)."""
    rng = np.random.default_rng(seed)
    out: list[tuple[float, ...]] = []
    while len(out) < count:
        rpy = tuple(float(x) for x in rng.uniform(-1, 1, 3) * [5.0, 5.0, 10.0])
        try:
            pose_for(design, np.radians(rpy))
        except WorkspaceError:
            continue
        out.append(rpy)
    return out


def _pinocchio(text: str, path: Path) -> PinocchioModel:
    path.write_text(text, encoding="utf-8")
    return PinocchioModel(path)


@pytest.fixture(scope="module", params=VARIANTS)
def variant(request, tmp_path_factory):
    design, support = _variant(request.param)
    m = _pinocchio(build_urdf(design, support), tmp_path_factory.mktemp("k") / "v.urdf")
    return request.param, design, support, m


def _closed(m: PinocchioModel, design: Design, support, rpy_deg):
    """Pinocchio's closed configuration for the adjustment of ``rpy_deg`` (fine legs at
    exactly zero), and the exact model at that configuration's own platform pose: the
    adjustment leaves the fine legs up to 1e-14 m from zero, ~1e-13 of a mass block,
    which would otherwise eat most of the tolerance."""
    coarse = pose_for(design, np.radians(rpy_deg))[1]
    q = m.solve_closed_loop(np.r_[coarse, 0.0, 0.0, 0.0]).q
    return exact_model_at(design, Pose(*m.platform_pose(q)), support=support), q


def _leg_errors(legs: LegMatrices, m: PinocchioModel, q: np.ndarray) -> dict[str, float]:
    want = pd.exact_leg_matrices(m, q)
    return {k: ck.rel(getattr(legs, k), getattr(want, k)) for k in LEG_BLOCKS}


def _model_errors(pm, m: PinocchioModel, q: np.ndarray) -> dict[str, float]:
    """Each block of the linear model against Pinocchio's; ``m_eb_arm`` is M_eb less the
    support module's bulk M_b (the 1e4 kg bus would hide a leg error at 1e-12 of M_eb)."""
    ex, an = pd.exact_linear_model(m, q), pm.linear
    out = {k: ck.rel(getattr(an, k), getattr(ex, k)) for k in MODEL_BLOCKS}
    arm = effective(pm.partition, pm.m_p, pm.legs, np.zeros((6, 6))).m_eb
    out["m_eb_arm"] = ck.rel(arm, ck.pinocchio_arm(m, q))
    for k in ("m_b", "m_b12", "m_b22"):
        out[k] = ck.rel(getattr(an.support, k), getattr(ex.support, k))
    return out


def _orientations(design: Design) -> list[tuple[float, ...]]:
    return list(TEST_ORIENTATIONS_DEG) + _random_orientations(design, 3, seed=9)


def test_exact_leg_matrices_are_pinocchios(variant):
    """Eq. 21's leg blocks in (q_p, q_b), coarse legs rigid, at the paper's four
    orientations and three seeded random ones, on every design variant."""
    name, design, support, m = variant
    g = Geometry.from_design(design)
    for rpy in _orientations(design):
        pm, q = _closed(m, design, support, rpy)
        legs = exact_leg_matrices(design, g, pm.pose.t, pm.pose.r)
        for block, err in _leg_errors(legs, m, q).items():
            assert err < CLOSED_RTOL, f"{name} {rpy} {block}: {err:.2e}"


def test_exact_model_is_pinocchios(variant):
    """M_ef, M_efb, M_eb, M_b12, M_b22 in (d_f, q_b, x_m), coarse legs locked."""
    name, design, support, m = variant
    for rpy in _orientations(design):
        pm, q = _closed(m, design, support, rpy)
        for block, err in _model_errors(pm, m, q).items():
            assert err < CLOSED_RTOL, f"{name} {rpy} {block}: {err:.2e}"


def test_exact_model_is_at_the_adjustment_pose(variant):
    """:func:`exact_model` sits at the adjustment's pose, which Pinocchio reaches with the
    fine legs at exactly zero to within the adjustment's 1e-14 m (~1e-13 rad)."""
    _, design, support, m = variant
    for rpy in TEST_ORIENTATIONS_DEG:
        pm = exact_model(design, np.radians(rpy), support=support)
        t, r = m.platform_pose(m.solve_closed_loop(np.r_[pm.coarse, 0.0, 0.0, 0.0]).q)
        np.testing.assert_allclose(t, pm.pose.t, rtol=0, atol=1e-12)
        np.testing.assert_allclose(r, pm.pose.r, rtol=0, atol=1e-12)


def test_exact_model_on_the_ideal_variant_is_appendix_a():
    """Where Appendix A's assumptions hold (thin axisymmetric rods on the axis, massless
    joint parts) it is exact: the two analytic paths agree without any engine."""
    ideal = ideal_design()
    for rpy in TEST_ORIENTATIONS_DEG:
        ex, an = exact_model(ideal, np.radians(rpy)), appendix_a_model(ideal, np.radians(rpy))
        for block in LEG_BLOCKS:
            a, e = getattr(an.legs, block), getattr(ex.legs, block)
            np.testing.assert_allclose(e, a, rtol=0, atol=1e-13 * np.abs(a).max(), err_msg=block)


def test_closed_leg_motion_closes_the_loop(reference):
    """The joint rates solved for a closed leg move its S centre with the platform point
    and turn the leg with ``n' = P l' / |l|``: the leg kinematics to round-off."""
    g = Geometry.from_design(reference)
    pm = appendix_a_model(reference, np.radians([4.0, -3.0, 9.0]))
    legs = leg_vectors(g, pm.pose.t, pm.pose.r)
    rng = np.random.default_rng(3)
    cols = rng.normal(size=(12, 5))
    for i, leg in enumerate(reference.legs):
        rho = pm.pose.r @ leg.platform_joint
        at_s = np.vstack([cols[:3] - np.cross(rho, cols[3:6], axis=0), cols[3:6]])
        motion = closed_leg_motion(reference, leg, legs[i], at_s, cols[6:])
        upper = leg_bodies(reference, leg, motion)[2]
        np.testing.assert_allclose(upper.twist[:3], at_s[:3], rtol=0, atol=1e-14)
        n = legs[i] / np.linalg.norm(legs[i])
        np.testing.assert_allclose(upper.rotation[:, 2], n, rtol=0, atol=1e-15)
        v_u = cols[6:9] - np.cross(leg.base_joint, cols[9:], axis=0)
        l_dot = at_s[:3] - v_u
        n_dot = (l_dot - np.outer(n, n @ l_dot)) / np.linalg.norm(legs[i])
        w = upper.twist[3:]
        np.testing.assert_allclose(np.cross(w, n, axis=0), n_dot, rtol=0, atol=1e-14)


# --------------------------------------------------------------------------------------
# the open tree against crba


def _tree_error(m: PinocchioModel, design: Design, support, q: np.ndarray) -> float:
    config, index = ck.tree_state(m, design, support, q)
    want = m.tree_mass_matrix(q)[np.ix_(index, index)]
    got, _ = tree_mass_matrix(design, config, support)
    d = np.sqrt(np.diag(want))
    return float(np.max(np.abs(got - want) / np.outer(d, d)))


def test_tree_mass_matrix_is_crbas(variant):
    """The open tree (closures not enforced) at seeded random joint states: every entry
    of the mass matrix, and the kinetic energy of random velocities."""
    name, design, support, m = variant
    rng = np.random.default_rng(2188)
    for _ in range(4):
        q = ck.random_joint_state(m, rng)[0]
        assert _tree_error(m, design, support, q) < TREE_RTOL, name
        config, index = ck.tree_state(m, design, support, q)
        v = rng.normal(size=m.model.nv)
        want = 0.5 * v @ m.tree_mass_matrix(q) @ v
        labels = tree_velocity_labels(design, support)
        got = tree_kinetic_energy(design, config, dict(zip(labels, v[index], strict=True)), support)
        np.testing.assert_allclose(got, want, rtol=TREE_RTOL)


def test_tree_refuses_unknown_names(reference):
    config = TreeConfiguration(joints={"c7_u1": 0.1}, platform_t=reference.home_translation)
    with pytest.raises(ParameterError):
        tree_mass_matrix(reference, config)
    config = TreeConfiguration(joints={}, platform_t=reference.home_translation)
    with pytest.raises(ParameterError):
        tree_kinetic_energy(reference, config, {"c1_u3": 1.0})


# --------------------------------------------------------------------------------------
# the comparison is not vacuous


def _perturbed(text: str, link: str, mass_factor: float = 1.0, com_shift=(0.0, 0.0, 0.0)) -> str:
    """The URDF ``text`` with one link's mass scaled or its centre of mass moved [m]."""
    root = etree.fromstring(text.encode("utf-8"))
    inertial = root.find(f"link[@name='{link}']/inertial")
    mass = inertial.find("mass")
    mass.set("value", repr(float(mass.get("value")) * mass_factor))
    origin = inertial.find("origin")
    xyz = np.array([float(x) for x in origin.get("xyz").split()]) + np.asarray(com_shift)
    origin.set("xyz", " ".join(repr(float(x)) for x in xyz))
    return etree.tostring(root, xml_declaration=True, encoding="utf-8").decode("utf-8")


PERTURBATIONS = {
    "c1_cross mass 1e-6 heavier": ("c1_cross", 1.0 + 1e-6, (0.0, 0.0, 0.0)),
    "f4_upper com 1 um along x": ("f4_upper", 1.0, (1e-6, 0.0, 0.0)),
}


@pytest.mark.parametrize("what", list(PERTURBATIONS))
def test_a_perturbed_urdf_is_caught(what, tmp_path, reference):
    """One part changed in the URDF only: the analytic-vs-Pinocchio difference rises far
    above the tolerance in the leg blocks and the linear model (measured: cross 7e-9 in
    M_b', 1.7e-9 in M_eb less the bus; upper part 8e-7 in M_ab, 5e-8 in M_efb) and in the
    open tree (cross 1e-11: a mass at the U centre shows only in the base's translation,
    weighed against the 9014 kg bus; upper part 4e-6)."""
    link, factor, shift = PERTURBATIONS[what]
    m = _pinocchio(_perturbed(build_urdf(reference), link, factor, shift), tmp_path / "p.urdf")
    pm, q = _closed(m, reference, None, (0.0, 0.0, 0.0))
    assert max(_leg_errors(pm.legs, m, q).values()) > 1e3 * CLOSED_RTOL
    assert max(_model_errors(pm, m, q).values()) > 1e3 * CLOSED_RTOL
    q_tree = ck.random_joint_state(m, np.random.default_rng(5))[0]
    assert _tree_error(m, reference, None, q_tree) > 30 * TREE_RTOL
