"""Inverse and forward kinematics, Jacobians against finite differences, Eq. 12-13."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from psm.errors import ConvergenceError, FineStrokeError, SingularConfigurationError, WorkspaceError
from psm.model.kinematics import (
    FINE,
    Geometry,
    Pose,
    check_strokes,
    displacements,
    forward_kinematics,
    inverse_kinematics,
    jacobians,
    partition,
)
from psm.model.rotations import exp_so3, rotation_base_from_platform

# poses of the working range: +-15 mm about home, +-12 deg in each angle
offsets = st.lists(st.floats(-0.015, 0.015), min_size=3, max_size=3)
tilts = st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3)


def _pose(geometry: Geometry, dt, rpy) -> tuple[np.ndarray, np.ndarray]:
    return geometry.home_translation + np.array(dt), rotation_base_from_platform(rpy)


def test_home_is_zero_displacement(geometry):
    d = displacements(geometry, geometry.home_translation, np.eye(3))
    np.testing.assert_allclose(d, 0.0, atol=1e-16)


@given(offsets, tilts)
def test_forward_inverts_inverse(geometry, dt, rpy):
    t, r = _pose(geometry, dt, rpy)
    d = displacements(geometry, t, r)
    fk = forward_kinematics(geometry, d)
    # Newton to 1e-13 m on lengths; the pose error is that over cond(J_lp) < 20
    np.testing.assert_allclose(fk.pose.t, t, atol=2e-12)
    np.testing.assert_allclose(fk.pose.r, r, atol=2e-11)
    np.testing.assert_allclose(inverse_kinematics(geometry, fk.pose.t, fk.pose.rpy), d, atol=2e-13)


@given(offsets, tilts)
def test_jacobians_match_central_differences(geometry, dt, rpy):
    t, r = _pose(geometry, dt, rpy)
    j_lp, j_lb = jacobians(geometry, t, r)
    h = 1e-6
    fd_lp = np.zeros((6, 6))
    fd_lb = np.zeros((6, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        fd_lp[:, k] = (
            displacements(geometry, t + e[:3], exp_so3(e[3:]) @ r)
            - displacements(geometry, t - e[:3], exp_so3(-e[3:]) @ r)
        ) / (2 * h)
        # base moved by the twist e about its origin: equivalent to the platform moved by
        # the inverse motion relative to a fixed base
        plus = Geometry(
            geometry.base_points @ exp_so3(e[3:]).T + e[:3],
            geometry.platform_points,
            geometry.nominal_lengths,
            geometry.home_translation,
            geometry.coarse_stroke,
            geometry.fine_stroke,
        )
        minus = Geometry(
            geometry.base_points @ exp_so3(-e[3:]).T - e[:3],
            geometry.platform_points,
            geometry.nominal_lengths,
            geometry.home_translation,
            geometry.coarse_stroke,
            geometry.fine_stroke,
        )
        fd_lb[:, k] = -(displacements(plus, t, r) - displacements(minus, t, r)) / (2 * h)
    # truncation h^2/L^2 ~ 2e-11 and round-off eps L / h ~ 3e-11 (gates.toml)
    np.testing.assert_allclose(j_lp, fd_lp, atol=1e-8)
    np.testing.assert_allclose(j_lb, fd_lb, atol=1e-8)


@given(offsets, tilts)
def test_schur_identities(geometry, dt, rpy):
    p = partition(geometry, *_pose(geometry, dt, rpy))
    det = np.linalg.det(p.j_lp)
    np.testing.assert_allclose(np.linalg.det(p.n_c) * np.linalg.det(p.schur_fine), det, rtol=1e-12)
    np.testing.assert_allclose(
        np.linalg.inv(p.schur_fine), p.j_theta_f, rtol=1e-11, atol=1e-11 * np.abs(p.j_theta_f).max()
    )
    np.testing.assert_allclose(
        np.linalg.inv(p.schur_coarse),
        p.j_theta_c,
        rtol=1e-11,
        atol=1e-11 * np.abs(p.j_theta_c).max(),
    )


def test_locked_legs_move_the_platform_with_the_base(geometry):
    """J_pb: with every leg locked the platform follows a base twist rigidly, so
    J_theta_b = [0, E] (Eq. 39 in frame-free form) and J_tb = [E, -[t]x]."""
    t, r = _pose(geometry, [0.003, -0.002, 0.004], [0.05, -0.08, 0.1])
    p = partition(geometry, t, r)
    np.testing.assert_allclose(p.j_pb[3:], np.hstack([np.zeros((3, 3)), np.eye(3)]), atol=1e-13)
    skew_t = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    np.testing.assert_allclose(p.j_pb[:3], np.hstack([np.eye(3), -skew_t]), atol=1e-13)


def test_fine_legs_alone_rotate_the_platform(geometry):
    """J_theta_f maps fine displacements to rotations with the coarse legs locked."""
    t, r = _pose(geometry, [0.0, 0.0, 0.0], [0.1, 0.0, 0.0])
    p = partition(geometry, t, r)
    dd = np.array([0.0, 0.0, 0.0, 1e-7, -2e-7, 0.5e-7])
    d0 = displacements(geometry, t, r)
    fk = forward_kinematics(geometry, d0 + dd, Pose(t, r))
    dtheta = fk.pose.r @ r.T
    w = (
        np.array(
            [dtheta[2, 1] - dtheta[1, 2], dtheta[0, 2] - dtheta[2, 0], dtheta[1, 0] - dtheta[0, 1]]
        )
        / 2
    )
    # first order: the second-order remainder is ~|delta q|^2 / L = (4e-7)^2 / 0.1 m,
    # about 2e-12 (m or rad)
    np.testing.assert_allclose(w, p.j_theta_f @ dd[FINE], rtol=0, atol=2e-12)
    # and the translation follows J_tf; the coarse columns of J_lp^-1 play no part
    np.testing.assert_allclose(fk.pose.t - t, p.j_tf @ dd[FINE], rtol=0, atol=2e-12)
    # J_pf (Eq. 52's platform twist per fine displacement) against the same motion
    np.testing.assert_allclose(np.r_[fk.pose.t - t, w], p.j_pf @ dd[FINE], rtol=0, atol=2e-12)


def test_check_strokes_names_leg_and_excess(geometry):
    d = np.zeros(6)
    d[2] = geometry.coarse_stroke[0] - 0.5e-3
    with pytest.raises(WorkspaceError) as info:
        check_strokes(geometry, d, "target X")
    assert info.value.leg == 3
    assert info.value.excess == pytest.approx(0.5e-3, rel=1e-12)
    assert "coarse leg 3 for target X" in str(info.value)
    assert "by 0.5000 mm" in str(info.value)
    d = np.zeros(6)
    d[4] = geometry.fine_stroke[1] + 1e-4
    with pytest.raises(FineStrokeError, match="fine leg 5"):
        check_strokes(geometry, d)


def test_singular_pose_is_refused(geometry):
    # all six legs flattened into the base plane: J_lp has no z rows
    flat = Geometry(
        geometry.base_points,
        geometry.platform_points,
        geometry.nominal_lengths,
        geometry.home_translation,
        geometry.coarse_stroke,
        geometry.fine_stroke,
    )
    with pytest.raises(SingularConfigurationError, match="J_lp"):
        partition(flat, np.zeros(3), np.eye(3))


def test_unreachable_lengths_do_not_converge(geometry):
    # leg 1 half a metre longer than the others: no rigid platform can close the loops
    d = np.array([0.5, 0.0, 0.0, 0.0, 0.0, 0.0])
    with pytest.raises((ConvergenceError, SingularConfigurationError)):
        forward_kinematics(geometry, d)
