"""The roll-pitch-yaw convention, skew matrices, exp and log on SO(3)."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from psm.model.rotations import (
    exp_so3,
    log_so3,
    rotation_angle_between,
    rotation_base_from_platform,
    rpy_from_rotation,
    skew,
)

angles = st.floats(-1.4, 1.4)


def test_convention_is_rz_ry_rx_mapping_platform_to_base():
    # roll alone turns the platform y axis towards base z (right hand about base x)
    r = rotation_base_from_platform([np.pi / 2, 0.0, 0.0])
    np.testing.assert_allclose(r @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-15)
    # pitch alone turns platform z towards base x; yaw alone platform x towards base y
    r = rotation_base_from_platform([0.0, np.pi / 2, 0.0])
    np.testing.assert_allclose(r @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], atol=1e-15)
    r = rotation_base_from_platform([0.0, 0.0, np.pi / 2])
    np.testing.assert_allclose(r @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-15)
    # composition order: yaw (fixed z) applied last
    rpy = np.array([0.3, -0.2, 0.5])
    composed = exp_so3([0, 0, rpy[2]]) @ exp_so3([0, rpy[1], 0]) @ exp_so3([rpy[0], 0, 0])
    np.testing.assert_allclose(rotation_base_from_platform(rpy), composed, atol=1e-15)


def test_paper_eq14_is_the_transpose():
    # Eq. 14 as printed, first row: (c2 c3, c2 s3, -s2): the base-to-platform matrix
    rpy = np.array([0.1, 0.2, 0.3])
    c2, s2, c3, s3 = np.cos(0.2), np.sin(0.2), np.cos(0.3), np.sin(0.3)
    r = rotation_base_from_platform(rpy)
    np.testing.assert_allclose(r.T[0], [c2 * c3, c2 * s3, -s2], atol=1e-15)


@given(angles, angles, angles)
def test_rpy_round_trip(a, b, c):
    rpy = np.array([a, b, c])
    np.testing.assert_allclose(rpy_from_rotation(rotation_base_from_platform(rpy)), rpy, atol=1e-12)


@given(st.lists(st.floats(-1.7, 1.7), min_size=3, max_size=3))  # |w| < pi
def test_exp_log_round_trip(w):
    w = np.array(w)
    r = exp_so3(w)
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-14)
    np.testing.assert_allclose(log_so3(r), w, atol=1e-9)


def test_skew_is_cross_product():
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(2, 3))
    np.testing.assert_allclose(skew(a) @ b, np.cross(a, b), atol=1e-15)


def test_tiny_angles_are_resolved_to_round_off():
    r = rotation_base_from_platform([0.3, 0.1, -0.2])
    tiny = exp_so3([1e-13, 0.0, 0.0]) @ r
    np.testing.assert_allclose(rotation_angle_between(r, tiny), 1e-13, rtol=1e-2)
