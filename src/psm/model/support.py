"""The support module: bulk rigid body and flexible solar arrays (paper Eq. 19, 22-23).

The support module with the manipulator base bolted to it moves with the base twist
``q_b`` (velocity of the base origin and angular velocity, both in base axes B, the
coordinates of the kinematics). Each solar-array mode is a sprung revolute joint with
modal coordinate ``x_m,j`` [rad] (the joint angle), linearized about ``x_m = 0``. The
kinetic energy is (Eq. 22)

    T_b = 1/2 [qd_b; xd_m]^T [[M_b, M_b12], [M_b21, M_b22]] [qd_b; xd_m],

with ``M_b`` the bulk inertia of everything attached to the base at ``x_m = 0`` (Eq. 23:
bus, base plate and arrays), ``M_b12`` the coupling and ``M_b22`` the modal mass. A part
carried by the array joints in its chain moves with the twist ``qd_b + sum_j S_j xd_m,j``,
``S_j = [p_j x a_j; a_j]`` the unit twist about the base origin of joint j (axis ``a_j``
through ``p_j``, both in B). The potential energy is ``1/2 x_m^T K_bm x_m`` (Eq. 19); the
arrays' own damping ``C_bm`` (not in the paper, which has none) is kept so that the
analytic model is the URDF's, and is zero for a zero damping ratio.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from psm.design import ArrayJoint, Design, SupportModule
from psm.errors import DesignError
from psm.model.inertia import part_inertia
from psm.model.rotations import rotation_base_from_platform

Array = NDArray[np.float64]


def joint_positions(support: SupportModule) -> dict[str, Array]:
    """Position of every array joint in the support-module frame S [m] (array frames are
    translations of S)."""
    pos: dict[str, Array] = {"support_module": np.zeros(3)}
    for j in support.array_joints:
        pos[j.name] = pos[j.parent] + j.origin
    return pos


def chain(support: SupportModule, joint: ArrayJoint) -> list[str]:
    """Names of the array joints from the bus out to ``joint``, ``joint`` included."""
    by_name = {j.name: j for j in support.array_joints}
    names = []
    name = joint.name
    while name != "support_module":
        names.append(name)
        name = by_name[name].parent
    return names[::-1]


def carried_inertia(support: SupportModule, joint: ArrayJoint) -> float:
    """Inertia [kg*m^2] about ``joint``'s axis of every part it carries (its own part and
    every part further out, the other array joints locked)."""
    pos = joint_positions(support)
    total = 0.0
    for k in support.array_joints:
        if joint.name not in chain(support, k):
            continue
        c = pos[k.name] + k.part.com - pos[joint.name]
        arm = np.cross(c, joint.axis)
        total += float(joint.axis @ k.part.inertia @ joint.axis) + k.part.mass * float(arm @ arm)
    return total


def array_stiffness(support: SupportModule) -> Array:
    """``K_bm`` diagonal [N*m/rad]: each joint's cantilever mode at its ``frequency``."""
    return np.array([j.stiffness(carried_inertia(support, j)) for j in support.array_joints])


def array_damping(support: SupportModule) -> Array:
    """``C_bm`` diagonal [N*m*s/rad]: ``2 zeta sqrt(k J) = 2 zeta k / (2 pi f)``."""
    k = array_stiffness(support)
    return np.array(
        [
            2.0 * j.damping_ratio * kj / (2.0 * np.pi * j.frequency)
            for j, kj in zip(support.array_joints, k, strict=True)
        ]
    )


def body_com_in_base(design: Design, support: SupportModule | None = None) -> Array:
    """Centre of mass of the support module's bulk body (the bus) in the base frame B [m]:
    where the disturbance force acts (:mod:`psm.signals.excitation`)."""
    sm = design.support_module if support is None else support
    r_m = rotation_base_from_platform(sm.mount_rpy)  # B -> S
    return np.asarray(r_m.T @ (sm.body.com - sm.mount_position))


@dataclass(frozen=True)
class SupportMatrices:
    """Support-module matrices about the base origin in base axes (Eq. 19, 22-23)."""

    m_b: Array  # (6, 6) bulk [kg, kg*m, kg*m^2]
    m_b12: Array  # (6, n_m)
    m_b22: Array  # (n_m, n_m)
    k_bm: Array  # (n_m, n_m) [N*m/rad]
    c_bm: Array  # (n_m, n_m) [N*m*s/rad]
    names: tuple[str, ...]  # modal coordinates, the array joint names

    @property
    def modes(self) -> int:
        return len(self.names)


def support_matrices(design: Design, support: SupportModule | None = None) -> SupportMatrices:
    """``M_b``, ``M_b12``, ``M_b22``, ``K_bm``, ``C_bm`` of a support module (default: the
    design's) with the manipulator base plate, about the base origin in base axes."""
    sm = design.support_module if support is None else support
    r_m = rotation_base_from_platform(sm.mount_rpy)  # B -> S
    to_b = r_m.T
    pos = joint_positions(sm)

    def in_b(p_s: Array) -> Array:
        return np.asarray(to_b @ (p_s - sm.mount_position))

    m_b = part_inertia(sm.body, in_b(np.zeros(3)), to_b) + part_inertia(
        design.parts.base, np.zeros(3), np.eye(3)
    )
    n = len(sm.array_joints)
    twists = {
        j.name: np.concatenate([np.cross(in_b(pos[j.name]), to_b @ j.axis), to_b @ j.axis])
        for j in sm.array_joints
    }
    index = {j.name: i for i, j in enumerate(sm.array_joints)}
    m_b12 = np.zeros((6, n))
    m_b22 = np.zeros((n, n))
    for k in sm.array_joints:
        m_k = part_inertia(k.part, in_b(pos[k.name]), to_b)
        m_b = m_b + m_k
        cols = [index[name] for name in chain(sm, k)]
        s = np.column_stack([twists[sm.array_joints[c].name] for c in cols])
        m_b12[:, cols] += m_k @ s
        m_b22[np.ix_(cols, cols)] += s.T @ m_k @ s
    return SupportMatrices(
        m_b=m_b,
        m_b12=m_b12,
        m_b22=m_b22,
        k_bm=np.diag(array_stiffness(sm)),
        c_bm=np.diag(array_damping(sm)),
        names=tuple(j.name for j in sm.array_joints),
    )


def scaled_support(
    support: SupportModule, *, mass: float = 1.0, frequency: float = 1.0, name: str | None = None
) -> SupportModule:
    """A support-module variant: bus mass and inertia times ``mass``, every array mode
    frequency times ``frequency``. Both factors must be positive and finite (a mode must
    stay a positive frequency): otherwise :class:`DesignError`."""
    for label, value in (("mass", mass), ("frequency", frequency)):
        if not (np.isfinite(value) and value > 0.0):
            raise DesignError(
                f"support variant {label} scale",
                value,
                "must be positive and finite (modes and masses stay positive)",
            )
    body = replace(support.body, mass=support.body.mass * mass, inertia=support.body.inertia * mass)
    joints = tuple(replace(j, frequency=j.frequency * frequency) for j in support.array_joints)
    return replace(
        support,
        name=name or f"{support.name}_m{mass:g}_f{frequency:g}",
        body=body,
        array_joints=joints,
    )
