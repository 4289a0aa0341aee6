"""Time-domain runs in PyBullet: the free-floating support module under a given wrench.

The model is settled at a pose first (support module held, coarse legs at their
commanded lengths, fine legs at rest on their springs), then released: the coarse legs
stay locked by their position motors, the fine legs and the array joints carry their
springs and dampers (``f = -k q - c qd``, explicit, each step), and a wrench history acts
on the support module at its centre of mass (world axes, which are the base axes at the
start). A run whose fine legs leave their stroke (the URDF's joint limits) is refused as
growing without bound. Every step records the pose of the base frame B and of the
platform frame from PyBullet's exact centre-of-mass entries; the closure error and
finiteness are checked along the way and a run whose closures open beyond the adapter's
bound, or whose state stops being finite, is refused.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from psm.engines.pybullet import CLOSURE_BOUND, ENGINE, PyBulletModel, pb
from psm.engines.pybullet import _matrix_to_quat as _quat
from psm.errors import EngineError
from psm.rotations import exp_so3, log_so3

Array = NDArray[np.float64]

#: Closure and finiteness are checked every this many steps.
CHECK_EVERY = 500


@dataclass(frozen=True)
class TimeResponse:
    """Base motion and platform rotation after release, both relative to the start and in
    the starting base axes: ``base`` (N, 6) = (B-origin displacement [m], small rotation
    [rad]), ``platform`` (N, 3) [rad]; ``dt`` [s]; worst closure error seen [m]."""

    dt: float
    base: Array
    platform: Array
    closure_error: float


def _rotations(quats: Array) -> Array:
    x, y, z, w = quats.T
    r = np.empty((len(quats), 3, 3))
    r[:, 0, 0] = 1 - 2 * (y * y + z * z)
    r[:, 0, 1] = 2 * (x * y - z * w)
    r[:, 0, 2] = 2 * (x * z + y * w)
    r[:, 1, 0] = 2 * (x * y + z * w)
    r[:, 1, 1] = 1 - 2 * (x * x + z * z)
    r[:, 1, 2] = 2 * (y * z - x * w)
    r[:, 2, 0] = 2 * (x * z - y * w)
    r[:, 2, 1] = 2 * (y * z + x * w)
    r[:, 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def run_free(
    model: PyBulletModel,
    coarse: Array,
    wrench: Array,
    *,
    dt: float,
    settle_damping: float,
    damping: dict[str, float] | None = None,
) -> TimeResponse:
    """Settle at ``coarse`` [m], release the support module and apply ``wrench`` (N, 6)
    = (force [N], torque [N*m]) per step of ``dt`` [s]. ``damping`` overrides the URDF
    damping of named joints (e.g. the fine slides for the large-damping cases)."""
    if model.fixed_support:
        raise EngineError(ENGINE, "run_free needs a model loaded with fixed_support=False")
    c = model.client
    model.settle(coarse, damping=settle_damping)
    model.set_time_step(dt)
    model.hold_support(False)
    by_index = {j: model.urdf_damping[j] for j, _, _ in model.spring_joints}
    for name, value in (damping or {}).items():
        by_index[model.joint_index[name]] = value
    base_link = model.link_index["base"]
    _, ir_p = model._inertial(model.platform, -1)
    fine_limit = min(
        min(abs(lo), abs(hi))
        for lo, hi in (
            pb.getJointInfo(model.tree, j, physicsClientId=c)[8:10] for j in model.fine_joints
        )
    )
    n = len(wrench)
    sup_pos = np.empty((n, 3))
    sup_quat = np.empty((n, 4))
    plat_quat = np.empty((n, 4))
    # the base frame is fixed to the support module: its pose follows from the support's
    b_pos0, b_rot0 = model._link_frame(model.tree, base_link)
    s_pos0, s_rot0 = model._com_frame(model.tree, -1)
    base_in_com = (s_rot0.T @ (b_pos0 - s_pos0), s_rot0.T @ b_rot0)
    _, p_rot0 = model._link_frame(model.platform, -1)
    worst = 0.0
    pos, orn = pb.getBasePositionAndOrientation(model.tree, physicsClientId=c)
    for k in range(n):
        # the force acts at the support module's centre of mass (read after the last step)
        pb.applyExternalForce(
            model.tree, -1, wrench[k, :3].tolist(), pos, pb.WORLD_FRAME, physicsClientId=c
        )
        pb.applyExternalTorque(
            model.tree, -1, wrench[k, 3:].tolist(), pb.WORLD_FRAME, physicsClientId=c
        )
        model._apply_springs(by_index)
        pb.stepSimulation(physicsClientId=c)
        pos, orn = pb.getBasePositionAndOrientation(model.tree, physicsClientId=c)
        sup_pos[k] = pos
        sup_quat[k] = orn
        plat_quat[k] = pb.getBasePositionAndOrientation(model.platform, physicsClientId=c)[1]
        if (k + 1) % CHECK_EVERY == 0 or k == n - 1:
            if not (np.all(np.isfinite(sup_pos[k])) and np.all(np.isfinite(plat_quat[k]))):
                raise EngineError(ENGINE, f"simulation diverged at t = {(k + 1) * dt:.4f} s")
            err = model.closure_error()
            worst = max(worst, err)
            if err > CLOSURE_BOUND:
                raise EngineError(
                    ENGINE, f"closure opened at t = {(k + 1) * dt:.4f} s", err, CLOSURE_BOUND
                )
            fine, _ = model.joint_positions(model.fine_joints)
            if np.max(np.abs(fine)) > fine_limit:
                raise EngineError(
                    ENGINE,
                    f"a fine leg left its stroke at t = {(k + 1) * dt:.4f} s: the motion grows "
                    "without bound or beyond the linear range",
                    float(np.max(np.abs(fine))),
                    fine_limit,
                )
    r_com = _rotations(sup_quat)
    r_b = r_com @ base_in_com[1]
    p_b = sup_pos + np.einsum("nij,j->ni", r_com, base_in_com[0])
    r_p = _rotations(plat_quat) @ ir_p.T
    base = np.hstack([(p_b - b_pos0) @ b_rot0, log_so3(r_b @ b_rot0.T) @ b_rot0])
    platform = log_so3(r_p @ p_rot0.T) @ b_rot0
    return TimeResponse(dt=dt, base=base, platform=platform, closure_error=worst)


def static_transmissibility(
    model: PyBulletModel, coarse: Array, *, settle_damping: float, delta: float = 1e-6
) -> Array:
    """``G_P(0)`` measured statically [rad per m or rad]: the support module, held by a
    fixed constraint, is moved by ``delta`` along each base degree of freedom (B-origin
    translation, rotation about B axes) and the platform let settle; column k is the
    platform rotation (base axes) per unit of base motion k."""
    c = model.client
    model.settle(coarse, damping=settle_damping)
    if model._hold is None:  # a fixed support module cannot be moved
        raise EngineError(ENGINE, "static_transmissibility needs fixed_support=False")
    base_link = model.link_index["base"]
    b_pos0, b_rot0 = model._link_frame(model.tree, base_link)
    s_pos0, s_rot0 = model._com_frame(model.tree, -1)
    _, p_rot0 = model._link_frame(model.platform, -1)

    def move_hold(pos: Array, orn: Array) -> None:
        pb.changeConstraint(
            model._hold,
            jointChildPivot=pos.tolist(),
            jointChildFrameOrientation=_quat(orn),
            maxForce=1e7,
            physicsClientId=c,
        )

    out = np.zeros((3, 6))
    for k in range(6):
        twist = np.zeros(6)
        twist[k] = delta
        dt_w, dw_w = b_rot0 @ twist[:3], b_rot0 @ twist[3:]  # base axes -> world
        rot = exp_so3(dw_w)
        pos = b_pos0 + dt_w + rot @ (s_pos0 - b_pos0)
        move_hold(pos, rot @ s_rot0)
        model.settle(coarse, damping=settle_damping)
        _, p_rot = model._link_frame(model.platform, -1)
        out[:, k] = (b_rot0.T @ log_so3(p_rot @ p_rot0.T)) / delta
    move_hold(s_pos0, s_rot0)
    return out
