"""Rotations: the roll-pitch-yaw convention of psm, skew matrices, exp and log on SO(3).

Convention (paper Eq. 14; docs/conventions.md, section "Roll-pitch-yaw"). The rotation
of the platform relative to the base is written with roll ``phi1``, pitch ``phi2``, yaw
``phi3`` as

    R_base_from_platform(phi) = Rz(phi3) @ Ry(phi2) @ Rx(phi1)

so that a vector with platform coordinates ``r_p`` has base coordinates ``R @ r_p``. This
is a rotation about the fixed base x axis by roll, then the fixed y by pitch, then the
fixed z by yaw. The matrix printed as Eq. 14 in the paper is the transpose of this one
(it maps base coordinates to platform coordinates).

Every function accepts stacked inputs: ``rpy`` of shape (..., 3), rotations (..., 3, 3).
Angles are in radians.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


def skew(v: ArrayLike) -> Array:
    """Skew matrix ``[v]x`` with ``skew(a) @ b == cross(a, b)``; ``v`` of shape (..., 3)."""
    v = np.asarray(v, dtype=float)
    out = np.zeros((*v.shape[:-1], 3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def rotation_base_from_platform(rpy: ArrayLike) -> Array:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` [-], mapping platform to base coordinates.

    ``rpy`` [rad] of shape (..., 3) as (roll, pitch, yaw).
    """
    rpy = np.asarray(rpy, dtype=float)
    c1, c2, c3 = np.cos(rpy[..., 0]), np.cos(rpy[..., 1]), np.cos(rpy[..., 2])
    s1, s2, s3 = np.sin(rpy[..., 0]), np.sin(rpy[..., 1]), np.sin(rpy[..., 2])
    r = np.empty((*rpy.shape[:-1], 3, 3))
    r[..., 0, 0] = c3 * c2
    r[..., 0, 1] = c3 * s2 * s1 - s3 * c1
    r[..., 0, 2] = c3 * s2 * c1 + s3 * s1
    r[..., 1, 0] = s3 * c2
    r[..., 1, 1] = s3 * s2 * s1 + c3 * c1
    r[..., 1, 2] = s3 * s2 * c1 - c3 * s1
    r[..., 2, 0] = -s2
    r[..., 2, 1] = c2 * s1
    r[..., 2, 2] = c2 * c1
    return r


def rpy_from_rotation(r: ArrayLike) -> Array:
    """Inverse of :func:`rotation_base_from_platform`: (roll, pitch, yaw) [rad].

    Pitch is returned in [-pi/2, pi/2]; the result is unique away from pitch = +-90 deg,
    which is far outside any workspace of this manipulator.
    """
    r = np.asarray(r, dtype=float)
    roll = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    pitch = np.arctan2(-r[..., 2, 0], np.hypot(r[..., 2, 1], r[..., 2, 2]))
    yaw = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return np.stack([roll, pitch, yaw], axis=-1)


def exp_so3(w: ArrayLike) -> Array:
    """Rotation matrix of the rotation vector ``w`` [rad] (Rodrigues), shape (..., 3)."""
    w = np.asarray(w, dtype=float)
    theta = np.linalg.norm(w, axis=-1)[..., None, None]
    k = skew(w)
    small = theta < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - theta**2 / 24.0, (1.0 - np.cos(safe)) / safe**2)
    return np.eye(3) + a * k + b * (k @ k)


def log_so3(r: ArrayLike) -> Array:
    """Rotation vector [rad] of the rotation matrix ``r``; angle below pi - 1e-6."""
    r = np.asarray(r, dtype=float)
    cos = np.clip((np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0)
    theta = np.arccos(cos)
    vee = np.stack(
        [r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0], r[..., 1, 0] - r[..., 0, 1]],
        axis=-1,
    )
    small = theta < 1e-6
    safe = np.where(small, 1.0, np.sin(theta))
    scale = np.where(small, 0.5 + theta**2 / 12.0, theta / (2.0 * safe))
    return scale[..., None] * vee


def rotation_angle_between(r1: ArrayLike, r2: ArrayLike) -> Array:
    """Angle [rad] of the relative rotation ``r1^T r2``, accurate to round-off for tiny angles.

    ``arccos`` of the trace loses half the digits near zero; the norm of ``log`` of the
    skew part does not.
    """
    rel = np.swapaxes(np.asarray(r1, dtype=float), -1, -2) @ np.asarray(r2, dtype=float)
    return np.asarray(np.linalg.norm(log_so3(rel), axis=-1))
