"""Exact kinetic energy of every part of the 6-UPS, from the design alone (issue 9).

A second, independent path to the exact mass matrices that Pinocchio computes from the
URDF (:mod:`psm.engines.pinocchio_dynamics`): rigid-body kinematics of each part in the
frames that ``docs/design-format.md`` documents, with nothing read from the URDF and
none of :mod:`psm.urdf`'s frame code reused. A URDF-generator error then shows up as a
disagreement instead of being read the same way by every engine.

Frames and joints (``docs/design-format.md``, section "Frames"; :mod:`psm.design`):

- the leg frame of leg i at home has origin ``r_b,i``, z the home direction ``n_0``, x
  the first U axis ``u`` (fixed in B), y = z x x (:func:`leg_frame_at_home`, ``R_0``);
- the U cross turns about ``u`` by ``theta_1``: ``R_cross = R_0 Rx(theta_1)``; the
  lower part turns on about the cross's y axis by ``theta_2``: ``R_leg = R_cross
  Ry(theta_2)``, so the leg points along ``n = R_leg e_z`` and its frame moves with the
  U joint (there is no separate spin about the leg);
- the upper part (with the S ball, fixed on it) has the lower part's axes and its origin
  at ``r_b,i + (l_0,i + d_i) n``, the S-joint centre when the loop is closed;
- lower parts and the cross are in the leg frame at the U centre, upper parts and the S
  ball in the leg frame moved to the S centre, the S sockets at ``r_p,i`` in platform
  axes, platform and payload in P, the base plate in B, support-module parts in S (array
  frames: translations of their parent's, turned by their joint angle about ``axis``).

Angular velocities follow the joints: ``w_cross = w_b + theta_1' a_1``, ``w_leg = w_cross
+ theta_2' a_2`` with ``a_1 = u`` and ``a_2 = R_cross e_y`` (perpendicular to ``a_1`` and
to the leg), so the spin about the leg that this implies (``theta_1' a_1 . n``, which
Appendix A's A8 drops) is kept. Each part's twist (velocity of its frame origin, angular
velocity) is linear in the generalized velocities; the kinetic energy is ``1/2 V^T M V``
with ``M`` the part's spatial inertia about its frame origin
(:func:`psm.model.inertia.part_inertia`: full inertia tensor, off-axis centre of mass). Every
function below evaluates the twists for a stack of velocity columns at once, so a mass
matrix is ``sum J^T M J`` over the parts with ``J`` the twists of the unit columns.

Three uses: :func:`exact_leg_matrices` (Eq. 21's leg blocks in ``(q_p, q_b)``, the
loop closed), :func:`exact_model_at` / :func:`exact_model` (Eq. 25's mass blocks in
``(d_f, q_b, x_m)``) and :func:`tree_mass_matrix` / :func:`tree_kinetic_energy` (the open
tree of the URDF, every joint free and the S closures not enforced, for any joint state).

Helpers reused, none shared with :mod:`psm.urdf`'s inertial or frame output (which
builds its frames in its own ``leg_frame`` and reads the same design fields):
:func:`psm.model.kinematics.leg_vectors` and :func:`psm.model.kinematics.partition` (closed-loop
geometry and Jacobians from the joint points), :func:`psm.model.dynamics.pose_for` (the
adjustment), :func:`psm.model.inertia.part_inertia` (a part's 6x6 inertia),
:func:`psm.model.dynamics.platform_mass` (platform, payload and sockets as one rigid body, from
the parts), :func:`psm.model.support.support_matrices` (bus, base plate and arrays at ``x_m =
0``, from the parts and :func:`psm.model.support.joint_positions`). :mod:`psm.urdf` imports
from :mod:`psm.model.support` only the array stiffness and damping, no inertia; those, and
``k_f``, ``c_f``, are the design's numbers in both paths, so this module checks inertia
only.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.design import PAYLOAD_MODE_AXES, Design, Leg, RigidPart, SupportModule
from psm.errors import ParameterError, SingularConfigurationError
from psm.model.appendix_a import LegMatrices
from psm.model.dynamics import PoseModel, pose_for, pose_model
from psm.model.inertia import part_inertia
from psm.model.kinematics import (
    COARSE,
    SINGULAR_CONDITION,
    Geometry,
    Pose,
    displacements,
    leg_vectors,
)
from psm.model.rotations import exp_so3, rotation_base_from_platform, skew

Array = NDArray[np.float64]

E_X, E_Y, E_Z = np.eye(3)


# --------------------------------------------------------------------------------------
# parts and their twists


@dataclass(frozen=True)
class Body:
    """One rigid part in motion: the part, the rotation of its frame (part axes to the
    reference axes) and its twists, shape (6, k): velocity of the part-frame origin and
    angular velocity, reference axes, one column per generalized velocity column."""

    name: str
    part: RigidPart
    rotation: Array
    twist: Array

    def energy_matrix(self) -> Array:
        """``J^T M J`` (k, k): twice the kinetic energy as a quadratic form of the columns."""
        m = part_inertia(self.part, np.zeros(3), self.rotation)
        return np.asarray(self.twist.T @ m @ self.twist)


def energy_matrix(bodies: list[Body]) -> Array:
    """``sum J^T M J`` over ``bodies`` (k, k)."""
    return np.asarray(sum(b.energy_matrix() for b in bodies))


def _moved(twist: Array, offset: Array) -> Array:
    """Twists (6, k) transferred to the point ``offset`` from their reference point:
    ``v + w x offset``."""
    return np.vstack([twist[:3] - skew(offset) @ twist[3:], twist[3:]])


# --------------------------------------------------------------------------------------
# a leg


def leg_frame_at_home(design: Design, leg: Leg) -> Array:
    """``R_0``: the leg frame's axes in B at home [-], columns ``(u, n_0 x u, n_0)``."""
    vec = design.home_translation + leg.platform_joint - leg.base_joint
    n0 = vec / np.linalg.norm(vec)
    return np.column_stack([leg.u_axis, np.cross(n0, leg.u_axis), n0])


def _rx(angle: float) -> Array:
    return np.asarray(exp_so3(angle * E_X))


def _ry(angle: float) -> Array:
    return np.asarray(exp_so3(angle * E_Y))


def u_joint_angles(design: Design, leg: Leg, direction: ArrayLike) -> tuple[float, float]:
    """``(theta_1, theta_2)`` [rad] that point the leg along the unit ``direction`` (B):
    ``R_0 Rx(theta_1) Ry(theta_2) e_z = direction``, the branch through home (both
    angles zero there, within +-90 deg)."""
    local = leg_frame_at_home(design, leg).T @ np.asarray(direction, dtype=float)
    # Rx(t1) Ry(t2) e_z = (sin t2, -sin t1 cos t2, cos t1 cos t2)
    theta_2 = float(np.arctan2(local[0], np.hypot(local[1], local[2])))
    theta_1 = float(np.arctan2(-local[1], local[2]))
    return theta_1, theta_2


@dataclass(frozen=True)
class LegMotion:
    """A leg's joint positions and rates, and the motion of its U centre (B axes).

    ``theta_1``, ``theta_2`` [rad] the U angles, ``d`` [m] the slide (actuator
    displacement, zero at the home length); ``rates`` (3, k) their rates per velocity
    column; ``base_twist`` (6, k) the base twist about the base origin, B axes."""

    theta_1: float
    theta_2: float
    d: float
    rates: Array
    base_twist: Array


def leg_bodies(design: Design, leg: Leg, motion: LegMotion, *, rigid: bool = False) -> list[Body]:
    """The cross, the lower and upper parts and the S ball of ``leg`` in motion, B axes.

    With ``rigid`` the upper part and the ball move with the lower part at the current
    length (the slide rate ignored): a locked leg as one rigid body."""
    p = design.parts
    lower, upper = (
        (p.coarse_lower, p.coarse_upper) if leg.kind == "coarse" else (p.fine_lower, p.fine_upper)
    )
    r_cross = leg_frame_at_home(design, leg) @ _rx(motion.theta_1)
    r_leg = r_cross @ _ry(motion.theta_2)
    a1, a2, n = leg.u_axis, r_cross @ E_Y, r_leg @ E_Z
    th1, th2, dd = motion.rates
    at_u = _moved(motion.base_twist, leg.base_joint)
    w_cross = at_u[3:] + np.outer(a1, th1)
    w_leg = w_cross + np.outer(a2, th2)
    s = (leg.nominal_length + motion.d) * n  # U centre to S centre (upper-part origin)
    v_s = at_u[:3] - skew(s) @ w_leg + (0.0 if rigid else np.outer(n, dd))
    upper_twist = np.vstack([v_s, w_leg])
    return [
        Body(f"{leg.name}_cross", p.u_cross, r_cross, np.vstack([at_u[:3], w_cross])),
        Body(f"{leg.name}_lower", lower, r_leg, np.vstack([at_u[:3], w_leg])),
        Body(f"{leg.name}_upper", upper, r_leg, upper_twist),
        Body(f"{leg.name}_ball", p.s_ball, r_leg, upper_twist),
    ]


def closed_leg_motion(
    design: Design, leg: Leg, leg_vector: Array, platform_twist: Array, base_twist: Array
) -> LegMotion:
    """The leg's joints when its S centre sits on the platform's joint point (the loop
    closed): positions from the leg vector ``l = t + R r_p - r_b`` [m] (B), rates from the
    velocities of the two joint points.

    ``platform_twist`` (6, k) is the platform twist moved to the S centre (its velocity
    ``v_s`` and ``w_p``), ``base_twist`` (6, k) the base twist about the base origin, both
    B axes; ``v_u = v_b + w_b x r_b`` is the U centre's velocity. The slide rate is
    ``n . (v_s - v_u)``; the U rates solve ``(theta_1' a_1 + theta_2' a_2) x n = P (v_s -
    v_u) / |l| - w_b x n``, the time derivative of ``n`` (exact, two equations in the
    plane normal to ``n``)."""
    length = float(np.linalg.norm(leg_vector))
    n = leg_vector / length
    theta_1, theta_2 = u_joint_angles(design, leg, n)
    a1 = leg.u_axis
    a2 = leg_frame_at_home(design, leg) @ _rx(theta_1) @ E_Y
    l_dot = platform_twist[:3] - _moved(base_twist, leg.base_joint)[:3]
    n_dot = (l_dot - np.outer(n, n @ l_dot)) / length
    rhs = n_dot + skew(n) @ base_twist[3:]  # n' - w_b x n
    a = np.column_stack([np.cross(a1, n), np.cross(a2, n)])
    cond = float(np.linalg.cond(a))
    if not cond < SINGULAR_CONDITION:  # the leg along the first U axis: gimbal lock
        raise SingularConfigurationError(f"U joint of leg {leg.name}", cond, SINGULAR_CONDITION)
    u_rates = np.linalg.solve(a.T @ a, a.T @ rhs)
    rates = np.vstack([u_rates, n @ l_dot])
    return LegMotion(theta_1, theta_2, length - leg.nominal_length, rates, base_twist)


def exact_leg_matrices(design: Design, g: Geometry, t: ArrayLike, r: ArrayLike) -> LegMatrices:
    """Exact leg blocks of Eq. 21 at the platform pose ``(t, R)`` (P -> B), from the
    design's parts: ``T_legs = 1/2 [qd_p; qd_b]^T [[M_a, M_ab], [M_ab^T, M_b']] [qd_p;
    qd_b]``, ``qd_p`` the platform twist about the platform origin, ``qd_b`` the base twist
    about the base origin, both B axes (:class:`~psm.model.appendix_a.LegMatrices`).

    Every leg part with its full inertia and centre of mass, the U cross turning with the
    first U axis only, the S ball with the upper part; the coarse legs rigid (upper part
    and ball carried by the lower part at the current length, Appendix A's convention for
    the locked legs), the fine legs with their slide. The S sockets are the platform's
    (:func:`psm.model.dynamics.platform_mass`)."""
    r = np.asarray(r, dtype=float)
    legs = leg_vectors(g, t, r)
    rho = g.platform_points @ r.T
    cols = np.eye(12)
    bodies: list[Body] = []
    for i, leg in enumerate(design.legs):
        at_s = _moved(cols[:6], rho[i])
        motion = closed_leg_motion(design, leg, legs[i], at_s, cols[6:])
        bodies += leg_bodies(design, leg, motion, rigid=leg.kind == "coarse")
    full = energy_matrix(bodies)
    full = 0.5 * (full + full.T)
    return LegMatrices(m_a=full[:6, :6], m_b=full[6:, 6:], m_ab=full[:6, 6:])


def exact_model_at(
    design: Design,
    pose: Pose,
    *,
    support: SupportModule | None = None,
    c_f: float | None = None,
) -> PoseModel:
    """The linear model of Eq. 25 with exact leg inertia at the platform pose ``pose``
    (in B; the coarse displacements are those of the pose, the fine ones whatever the
    pose makes them, the coarse legs then locked): :func:`psm.model.dynamics.appendix_a_model`'s
    construction with :func:`exact_leg_matrices` for the leg blocks.

    Everything else of that model is already exact rigid-body kinematics from the design:
    the Jacobians ``J_pf``, ``J_pb`` (closed-loop kinematics, :mod:`psm.model.kinematics`),
    ``M_p`` (platform, payload and the six sockets, each in its documented frame,
    :func:`psm.model.dynamics.platform_mass`) and the support matrices ``M_b``, ``M_b12``,
    ``M_b22`` (bus, base plate and array parts at ``x_m = 0``,
    :func:`psm.model.support.support_matrices`). With the coarse legs locked their rigid
    convention is the physics, so ``M_ef``, ``M_efb``, ``M_eb`` in ``(d_f, q_b, x_m)`` are
    exact; a payload mode is at rest (``parts.payload`` is the whole payload)."""
    g = Geometry.from_design(design)
    legs = exact_leg_matrices(design, g, pose.t, pose.r)
    coarse = displacements(g, pose.t, pose.r)[COARSE]
    return pose_model(design, pose.rpy, pose, coarse, legs, support=support, c_f=c_f)


def exact_model(
    design: Design,
    rpy: ArrayLike,
    *,
    support: SupportModule | None = None,
    c_f: float | None = None,
) -> PoseModel:
    """:func:`exact_model_at` the pose of the adjustment for orientation ``rpy`` [rad]
    (fine legs at zero; :func:`psm.model.dynamics.pose_for`): the exact counterpart of
    :func:`psm.model.dynamics.appendix_a_model`. The adjustment leaves the fine legs within
    1e-14 m of zero (:data:`psm.model.adjustment.NEWTON_EPS`), which turns the platform by up to
    ~1e-13 rad from a pose with them exactly at zero."""
    pose, coarse = pose_for(design, rpy)
    pm = exact_model_at(design, pose, support=support, c_f=c_f)
    return replace(pm, rpy=np.asarray(rpy, dtype=float), coarse=coarse)


# --------------------------------------------------------------------------------------
# the open tree


LEG_JOINTS = ("u1", "u2", "slide")


def tree_joint_names(design: Design, support: SupportModule | None = None) -> tuple[str, ...]:
    """The 1-DOF joints of the tree: array joints (design order), then ``<leg>_u1``,
    ``<leg>_u2``, ``<leg>_slide`` of each leg (paper order), then a payload mode's
    ``<mode>_x``, ``<mode>_y``."""
    sm = design.support_module if support is None else support
    names = [j.name for j in sm.array_joints]
    names += [f"{leg.name}_{j}" for leg in design.legs for j in LEG_JOINTS]
    if design.payload_mode is not None:
        names += list(design.payload_mode.joint_names)
    return tuple(names)


@dataclass(frozen=True)
class TreeConfiguration:
    """Positions of the open tree (the S closures not enforced).

    ``joints``: 1-DOF joint positions by name (:func:`tree_joint_names`), [rad] for the
    revolute joints (array joints, U joints, payload-mode hinges), [m] for the slides
    (actuator displacement, zero at the home length); a missing joint is at zero.
    ``platform_t`` [m] the platform origin in B, ``platform_r`` the rotation P -> B.
    The support module's own pose is not needed: the kinetic energy does not depend on it.
    """

    joints: Mapping[str, float]
    platform_t: Array
    platform_r: Array = field(default_factory=lambda: np.eye(3))


def tree_velocity_labels(design: Design, support: SupportModule | None = None) -> tuple[str, ...]:
    """The generalized velocities of the tree, in the order of :func:`tree_mass_matrix`:
    the support-module twist ``sm_v{x,y,z}``, ``sm_w{x,y,z}`` (velocity of the S origin and
    angular velocity, S axes), the 1-DOF joint rates (:func:`tree_joint_names`), then the
    platform twist relative to the base ``pl_v*``, ``pl_w*`` (velocity of the platform
    origin relative to B and angular velocity relative to B, both in P axes). Both twists
    are the free-flyer convention of a body's own (LOCAL) frame."""
    six = [f"{k}{a}" for k in ("v", "w") for a in "xyz"]
    joints = tree_joint_names(design, support)
    return (*[f"sm_{s}" for s in six], *joints, *[f"pl_{s}" for s in six])


def _support_bodies(
    design: Design, sm: SupportModule, joints: Mapping[str, float], cols: Array
) -> list[Body]:
    """Bus and array parts, S axes; ``cols`` (n, k) the generalized velocity columns."""
    index = {name: k for k, name in enumerate(tree_velocity_labels(design, sm))}
    frames: dict[str, tuple[Array, Array, Array]] = {
        "support_module": (np.zeros(3), np.eye(3), cols[:6])
    }  # name -> (origin in S, axes -> S, twist)
    bodies = [Body("support_module", sm.body, np.eye(3), cols[:6])]
    for j in sm.array_joints:
        p_parent, r_parent, twist_parent = frames[j.parent]
        offset = r_parent @ j.origin
        axis = r_parent @ j.axis
        r = r_parent @ exp_so3(joints.get(j.name, 0.0) * j.axis)
        twist = _moved(twist_parent, offset)
        twist[3:] += np.outer(axis, cols[index[j.name]])
        frames[j.name] = (p_parent + offset, r, twist)
        bodies.append(Body(f"{j.name}_body", j.part, r, twist))
    return bodies


def _base_twist(sm: SupportModule, cols: Array) -> Array:
    """The base twist (6, k) about the base origin in B axes from the support twist
    columns (S axes): B sits at ``mount_position`` in S, its axes turned by ``mount_rpy``."""
    r_sb = rotation_base_from_platform(sm.mount_rpy)  # B -> S
    at_b = _moved(cols[:6], sm.mount_position)
    return np.vstack([r_sb.T @ at_b[:3], r_sb.T @ at_b[3:]])


def _platform_bodies(
    design: Design, config: TreeConfiguration, base_twist: Array, rel: Array, mode_rates: Array
) -> list[Body]:
    """Platform, payload (less a payload mode's part at rest), sockets and the mode's part,
    B axes; ``rel`` (6, k) the platform twist relative to B in P axes, ``mode_rates``
    (2, k) the mode's joint rates."""
    p, t, r = design.parts, config.platform_t, config.platform_r
    at_t = _moved(base_twist, t)
    twist = np.vstack([at_t[:3] + r @ rel[:3], at_t[3:] + r @ rel[3:]])
    mode = design.payload_mode
    bodies = [Body("platform", p.platform, r, twist), Body("payload", p.payload, r, twist)]
    if mode is not None:
        # the rest of the payload as the whole less the mode's part at rest, both fixed in
        # P (spatial inertia is linear in mass and inertia at a given centre of mass): no
        # use of PayloadMode.remainder, which the URDF generator uses to write the rest
        at_rest = replace(mode.part, mass=-mode.part.mass, inertia=-mode.part.inertia)
        bodies.append(Body(f"{mode.name}_at_rest", at_rest, r, twist))
    for leg in design.legs:
        at_socket = _moved(twist, r @ leg.platform_joint)
        bodies.append(Body(f"{leg.name}_socket", p.s_socket, r, at_socket))
    if mode is not None:
        rot, w = r, _moved(twist, r @ mode.root)
        for (_, axis), angle, rate in zip(
            PAYLOAD_MODE_AXES,
            (config.joints.get(n, 0.0) for n in mode.joint_names),
            mode_rates,
            strict=True,
        ):
            w = np.vstack([w[:3], w[3:] + np.outer(rot @ axis, rate)])
            rot = rot @ exp_so3(angle * axis)
        part = replace(mode.part, com=mode.part.com - mode.root)
        bodies.append(Body(mode.name, part, rot, w))
    return bodies


def tree_bodies(
    design: Design,
    config: TreeConfiguration,
    cols: Array,
    support: SupportModule | None = None,
) -> list[Body]:
    """Every part of the open tree in motion, for velocity columns ``cols`` (n, k) in the
    order of :func:`tree_velocity_labels`. Support-module parts carry S axes, the others
    B axes (each body's energy is frame-free)."""
    sm = design.support_module if support is None else support
    labels = tree_velocity_labels(design, sm)
    index = {name: k for k, name in enumerate(labels)}
    unknown = sorted(set(config.joints) - set(tree_joint_names(design, sm)))
    if unknown:
        raise ParameterError("joints", unknown, f"not joints of the tree {labels[6:-6]}")
    cols = np.asarray(cols, dtype=float)
    if cols.shape[0] != len(labels):
        raise ParameterError("cols", cols.shape, f"expected {len(labels)} rows ({labels})")
    bodies = _support_bodies(design, sm, config.joints, cols)
    base_twist = _base_twist(sm, cols)
    bodies.append(Body("base", design.parts.base, np.eye(3), base_twist))
    for leg in design.legs:
        names = [f"{leg.name}_{j}" for j in LEG_JOINTS]
        q = [config.joints.get(n, 0.0) for n in names]
        rates = cols[[index[n] for n in names]]
        bodies += leg_bodies(design, leg, LegMotion(q[0], q[1], q[2], rates, base_twist))
    mode_names = [] if design.payload_mode is None else list(design.payload_mode.joint_names)
    mode_rates = cols[[index[n] for n in mode_names]] if mode_names else np.zeros((0, 0))
    bodies += _platform_bodies(design, config, base_twist, cols[-6:], mode_rates)
    return bodies


def tree_mass_matrix(
    design: Design, config: TreeConfiguration, support: SupportModule | None = None
) -> tuple[Array, tuple[str, ...]]:
    """The joint-space mass matrix of the open tree [SI] and its velocity labels
    (:func:`tree_velocity_labels`): kinetic energy ``1/2 v^T M v``."""
    labels = tree_velocity_labels(design, support)
    m = energy_matrix(tree_bodies(design, config, np.eye(len(labels)), support))
    return 0.5 * (m + m.T), labels


def tree_kinetic_energy(
    design: Design,
    config: TreeConfiguration,
    velocity: Mapping[str, float],
    support: SupportModule | None = None,
) -> float:
    """Kinetic energy [J] of every part of the open tree at ``config`` with the
    generalized velocities ``velocity`` by label (:func:`tree_velocity_labels`; a missing
    one is zero; [m/s], [rad/s])."""
    labels = tree_velocity_labels(design, support)
    unknown = sorted(set(velocity) - set(labels))
    if unknown:
        raise ParameterError("velocity", unknown, f"not velocities of the tree {labels}")
    v = np.array([[velocity.get(name, 0.0)] for name in labels])
    return 0.5 * float(energy_matrix(tree_bodies(design, config, v, support))[0, 0])
