"""The linear dynamic model of Sec. 3.1 (Eq. 18-28).

Conventions: docs/conventions.md, section "Dynamics".

Generalized coordinates ``(d_f, q_b, x_m)``: the three fine displacements [m], the base
twist displacement (base-origin translation and small rotation, base axes) and the array
modal coordinates. With the coarse legs locked, the platform twist is
``qd_p = J_pf dd_f + J_pb qd_b`` (Eq. 9-11), and the kinetic energy of platform, legs and
support module gives (Eq. 25-28)

    M_ef  = J_pf^T (M_p + M_a) J_pf                                          (26)
    M_efb = J_pf^T (M_p + M_a) J_pb + J_pf^T M_ab                            (27)
    M_eb  = M_b + M_b' + J_pb^T (M_p + M_a) J_pb + J_pb^T M_ab + M_ab^T J_pb (28)

    [[M_ef, M_efb, 0], [M_efb^T, M_eb, M_b12], [0, M_b21, M_b22]] qdd
        + diag(C_f, 0, C_bm) qd + diag(K_f, 0, K_bm) q = [f_f; f_b; 0]      (25)

Coriolis and centrifugal terms vanish about a pose at rest. The platform, payload and
sockets are one rigid body, ``M_p`` (Eq. 20), about the platform origin in base axes.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.design import Design, SupportModule
from psm.model.adjustment import adjust
from psm.model.appendix_a import LegMatrices, leg_matrices
from psm.model.inertia import platform_inertia
from psm.model.kinematics import Geometry, Partition, Pose, partition
from psm.model.rotations import rotation_base_from_platform
from psm.model.support import SupportMatrices, support_matrices

Array = NDArray[np.float64]


def rotate_twist_inertia(m: Array, r: Array) -> Array:
    """A 6x6 twist mass matrix re-expressed in axes rotated by ``r`` (same point)."""
    big = np.zeros((6, 6))
    big[:3, :3] = r
    big[3:, 3:] = r
    return np.asarray(big @ m @ big.T)


def platform_mass(design: Design, r: ArrayLike) -> Array:
    """``M_p`` (Eq. 20) at orientation ``R`` (P -> B): about the platform origin, B axes."""
    return rotate_twist_inertia(platform_inertia(design), np.asarray(r, dtype=float))


@dataclass(frozen=True)
class Effective:
    """The effective mass blocks of Eq. 26-28."""

    m_ef: Array  # (3, 3) [kg]
    m_efb: Array  # (3, 6)
    m_eb: Array  # (6, 6)


def effective(p: Partition, m_p: Array, legs: LegMatrices, m_b: Array) -> Effective:
    """Eq. 26-28 from the platform mass ``M_p``, the leg blocks and the bulk ``M_b``:

        M_ef  = J_pf^T (M_p + M_a) J_pf                                        (26)
        M_efb = J_pf^T (M_p + M_a) J_pb + J_pf^T M_ab                          (27)
        M_eb  = M_b + M_b' + J_pb^T (M_p + M_a) J_pb + J_pb^T M_ab + M_ab^T J_pb (28)

    (the kinetic energy of ``[[M_p + M_a, M_ab], [M_ab^T, M_b' + M_b]]`` with
    ``qd_p = J_pf dd_f + J_pb qd_b``)."""
    m_pa = m_p + legs.m_a
    j_pf, j_pb = p.j_pf, p.j_pb
    return Effective(
        m_ef=j_pf.T @ m_pa @ j_pf,
        m_efb=j_pf.T @ m_pa @ j_pb + j_pf.T @ legs.m_ab,
        m_eb=m_b + legs.m_b + j_pb.T @ m_pa @ j_pb + j_pb.T @ legs.m_ab + legs.m_ab.T @ j_pb,
    )


@dataclass(frozen=True)
class LinearModel:
    """Everything the transmissibility needs at one pose (SI, base axes)."""

    m_ef: Array  # (3, 3)
    m_efb: Array  # (3, 6)
    m_eb: Array  # (6, 6)
    k_f: Array  # (3, 3) [N/m]
    c_f: Array  # (3, 3) [N*s/m]
    j_theta_f: Array  # (3, 3) [rad/m]
    j_theta_b: Array  # (3, 6) [-]
    support: SupportMatrices

    def with_damping(self, c_f: float) -> LinearModel:
        return replace(self, c_f=c_f * np.eye(3))


@dataclass(frozen=True)
class PoseModel:
    """The analytic model at one orientation: pose, Jacobians and every mass block."""

    rpy: Array
    pose: Pose
    coarse: Array  # coarse displacements of the adjustment [m]
    partition: Partition
    m_p: Array
    legs: LegMatrices
    linear: LinearModel


def pose_for(design: Design, rpy: ArrayLike) -> tuple[Pose, Array]:
    """The platform pose of the adjustment for ``rpy`` [rad] (fine legs at zero) and its
    coarse displacements; a target outside the workspace raises WorkspaceError."""
    g = Geometry.from_design(design)
    a = adjust(g, np.asarray(rpy, dtype=float))
    return Pose(a.t, rotation_base_from_platform(a.rpy)), a.coarse


def pose_model(
    design: Design,
    rpy: ArrayLike,
    pose: Pose,
    coarse: Array,
    legs: LegMatrices,
    *,
    support: SupportModule | None = None,
    c_f: float | None = None,
) -> PoseModel:
    """The model of Eq. 25-28 at ``pose`` (orientation ``rpy`` [rad], coarse
    displacements ``coarse``) from the leg blocks ``legs``: Appendix A's or the exact ones
    (:mod:`psm.model.kinetic`); platform, support module, springs and Jacobians alike."""
    g = Geometry.from_design(design)
    p = partition(g, pose.t, pose.r)
    m_p = platform_mass(design, pose.r)
    sm = support_matrices(design, support)
    eff = effective(p, m_p, legs, sm.m_b)
    a = design.actuators
    linear = LinearModel(
        m_ef=eff.m_ef,
        m_efb=eff.m_efb,
        m_eb=eff.m_eb,
        k_f=a.k_f * np.eye(3),
        c_f=(a.c_f if c_f is None else c_f) * np.eye(3),
        j_theta_f=p.j_theta_f,
        j_theta_b=p.j_pb[3:],
        support=sm,
    )
    return PoseModel(
        rpy=np.asarray(rpy, dtype=float),
        pose=pose,
        coarse=np.asarray(coarse, dtype=float),
        partition=p,
        m_p=m_p,
        legs=legs,
        linear=linear,
    )


def appendix_a_model(
    design: Design,
    rpy: ArrayLike,
    *,
    support: SupportModule | None = None,
    c_f: float | None = None,
) -> PoseModel:
    """The paper's model (Appendix A legs) at orientation ``rpy`` [rad]."""
    pose, coarse = pose_for(design, rpy)
    legs = leg_matrices(design, Geometry.from_design(design), pose.t, pose.r)
    return pose_model(design, rpy, pose, coarse, legs, support=support, c_f=c_f)
