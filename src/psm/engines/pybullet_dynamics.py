"""Time-domain runs in PyBullet: the free-floating support module under a wrench history,
with the fine forces of a controller computed step by step.

The model is settled at a pose first (support module held, coarse legs at their
commanded lengths, fine legs at rest on their springs, a payload mode's joints held at
zero), then released: the coarse legs stay locked by their position motors, the fine
legs, the array joints and the payload joints carry their springs and dampers (``f = -k
q - c qd``, explicit, evaluated from the state at the start of each step) plus the
controller's forces on the fine legs, and the wrench history acts on the support module
along the starting base axes, its force at a given point fixed to the support module
(:mod:`psm.signals.excitation`). PyBullet integrates by semi-implicit Euler:
its constraint solver finds the velocities at the end of the step (closures and coarse motors as
velocity-level constraints, the Dantzig LCP solver, drift corrected with ``erp``), then
the positions move with those velocities.

Each step reads the support module's and the platform's exact centre-of-mass entries and
the sprung joints; the measurement of :mod:`psm.signals.timedomain` follows in numpy (PyBullet's
own transform helpers are single precision). The closure error, finiteness and the fine
stroke are checked every :data:`CHECK_EVERY` steps: a run whose closures open beyond the
adapter's bound or whose state stops being finite is refused; a fine leg leaving its
stroke (PyBullet holds it at the URDF's joint limit) ends the run, with an error or, with
``stop_on_stroke``, with a record that says so; the stroke is checked every step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.engines.pybullet import (
    CLOSURE_BOUND,
    ENGINE,
    PyBulletModel,
    engine_errors,
    pb,
    spring_torques,
)
from psm.errors import EngineError
from psm.model.rotations import exp_so3, log_so3
from psm.signals.timedomain import (
    Controller,
    StartFrame,
    StepSensor,
    TimeHistory,
    acceleration,
    check_fine_forces,
    check_time_step,
    check_wrench,
    quat_matrix,
    rotate,
    stroke_reached,
)

Array = NDArray[np.float64]

#: Closure, finiteness and stroke are checked every this many steps.
CHECK_EVERY = 500
INTEGRATOR = (
    "semi-implicit Euler (PyBullet 3 multibody, velocity-level constraints, Dantzig LCP, "
    "erp 0.8, explicit springs and dampers)"
)


@dataclass
class _Reading:
    """Raw per-step state, world frame: support-module centre of mass (position,
    orientation, linear and angular velocity), platform orientation, sprung joints."""

    pos: Array  # (N, 3)
    orn: Array  # (N, 4)
    lin: Array  # (N, 3)
    ang: Array  # (N, 3)
    plat: Array  # (N, 4)
    joints: Array  # (N, n_springs) positions
    payload: Array  # (N, n_payload) payload-joint positions

    @classmethod
    def of(cls, rows: list[tuple[Any, ...]], springs: int, payload: int) -> _Reading:
        """The readings of :func:`_read`, one row each (the values as PyBullet gave them)."""

        def column(i: int, width: int) -> Array:
            return np.array([row[i] for row in rows], dtype=float).reshape(len(rows), width)

        return cls(column(0, 3), column(1, 4), column(2, 3), column(3, 3), column(4, 4),
                   column(5, springs), column(7, payload))  # fmt: skip


class _Sensor:
    """The measurement of :mod:`psm.signals.timedomain` from PyBullet's raw state; the start is
    reading 0 of ``r``."""

    def __init__(self, model: PyBulletModel, r: _Reading, fine_columns: list[int]) -> None:
        b_pos, b_rot = model.link_frame(model.tree, model.link_index["base"])
        s_pos, s_rot = model.com_frame(model.tree, -1)
        self.offset = s_rot.T @ (b_pos - s_pos)  # base origin in the support COM frame
        self.com = (s_pos, s_rot)
        self.fine_columns = fine_columns
        self.start = StartFrame(
            p0=b_pos, r0=b_rot, q_support0=r.orn[0].copy(), q_platform0=r.plat[0].copy()
        )
        self.v_start = self.motion(r, slice(0, 1))[1][0]

    def point_offset(self, point: Array) -> Array:
        """A point given in the base frame B, in the support module's COM frame."""
        s_pos, s_rot = self.com
        return np.asarray(s_rot.T @ (self.start.p0 + self.start.r0 @ point - s_pos))

    def motion(self, r: _Reading, rows: slice) -> tuple[Array, Array, Array, Array]:
        """``(base, base_velocity, platform, fine)`` of the readings ``rows``."""
        orn = r.orn[rows]
        p = r.pos[rows] + np.einsum("nij,j->ni", quat_matrix(orn), self.offset)
        arm = p - r.pos[rows]
        v = r.lin[rows] + np.cross(r.ang[rows], arm)
        base, vel, plat = self.start.base_and_platform(p, orn, v, r.ang[rows], r.plat[rows])
        return base, vel, plat, r.joints[rows][:, self.fine_columns]


def _read(model: PyBulletModel, joints: list[int]) -> tuple[Any, ...]:
    """One reading, as PyBullet gives it (plain floats: the per-step path): the support
    module's position, orientation, linear and angular velocity, the platform's
    orientation (tuples), the sprung joints' positions and rates, and the payload joints'
    positions and rates (lists)."""
    c = model.client
    pos, orn = pb.getBasePositionAndOrientation(model.tree, physicsClientId=c)
    lin, ang = pb.getBaseVelocity(model.tree, physicsClientId=c)
    plat = pb.getBasePositionAndOrientation(model.platform, physicsClientId=c)[1]
    states = pb.getJointStates(model.tree, joints, physicsClientId=c)
    q, qd = [s[0] for s in states], [s[1] for s in states]
    qp: list[float] = []
    qdp: list[float] = []
    if model.payload_joints:
        pstates = pb.getJointStates(model.platform, model.payload_joints, physicsClientId=c)
        qp, qdp = [s[0] for s in pstates], [s[1] for s in pstates]
    return pos, orn, lin, ang, plat, q, qd, qp, qdp


def run(
    model: PyBulletModel,
    coarse: ArrayLike,
    wrench: ArrayLike,
    *,
    dt: float,
    settle_damping: float,
    controller: Controller | None = None,
    damping: dict[str, float] | None = None,
    point: ArrayLike | None = None,
    stop_on_stroke: bool = False,
    kick: dict[str, float] | None = None,
) -> TimeHistory:
    """Settle at ``coarse`` [m], release the support module, and step ``len(wrench)``
    times by ``dt`` [s] under ``wrench`` (N, 6) (force [N] acting at ``point``, a point of
    the support module given in the base frame [m], default the base origin; torque
    [N*m]; starting base axes) and the fine forces of ``controller`` (None: passive).
    ``damping`` overrides the URDF damping of named joints (e.g. the fine slides for the
    large-damping cases); ``settle_damping`` [N*s/m] is the fine damping while settling.
    ``kick`` sets the rates of named joints outside the loops at the release [rad/s]
    (``model.kickable``: array joints, a payload mode's hinges, to ring them), everything
    else at rest.
    """
    at = np.zeros(3) if point is None else np.asarray(point, dtype=float)
    w = check_wrench(wrench)
    dt = check_time_step(dt)
    if model.fixed_support:
        raise EngineError(
            ENGINE, "a time-domain run needs a free support module (fixed_support=False)"
        )
    model.settle(np.asarray(coarse, dtype=float), damping=settle_damping)
    model.set_time_step(dt)
    model.hold_support(False)
    model.hold_payload(False)
    with engine_errors("time-domain run"):
        _kick(model, kick or {})
        return _run(model, w, dt, controller, damping or {}, at, stop_on_stroke)


def _kick(model: PyBulletModel, rates: dict[str, float]) -> None:
    """Give named joints outside the loops (``model.kickable``) a rate, keeping their
    positions."""
    c = model.client
    for name, rate in rates.items():
        if name not in model.kickable:
            raise EngineError(
                ENGINE, f"kick: {name!r} is not a joint outside the loops {model.kickable}"
            )
        if name in model.payload_joint_names:
            body = model.platform
            j = model.payload_joints[model.payload_joint_names.index(name)]
        else:
            body, j = model.tree, model.joint_index[name]
        q = pb.getJointState(body, j, physicsClientId=c)[0]
        pb.resetJointState(body, j, q, targetVelocity=float(rate), physicsClientId=c)


def _dampers(model: PyBulletModel, damping: dict[str, float]) -> tuple[Array, Array]:
    """Damping of the tree's sprung joints and of the payload joints [N*s/m or N*m*s/rad],
    in the models' orders: the URDF's, or ``damping`` by joint name."""
    tree = {j: model.urdf_damping[j] for j, _, _ in model.spring_joints}
    payload = dict(model.payload_damping)
    by_name = dict(zip(model.payload_joint_names, model.payload_joints, strict=True))
    for name, value in damping.items():
        if name in by_name:
            payload[by_name[name]] = value
        else:
            tree[model.joint_index[name]] = value
    return (
        np.array([tree[j] for j, _, _ in model.spring_joints]),
        np.array([payload[j] for j in model.payload_joints]),
    )


def _run(
    model: PyBulletModel,
    w: Array,
    dt: float,
    controller: Controller | None,
    damping: dict[str, float],
    point: Array,
    stop_on_stroke: bool,
) -> TimeHistory:
    c, tree = model.client, model.tree
    joints = [j for j, _, _ in model.spring_joints]
    payload = model.payload_joints
    damp, p_damp = _dampers(model, damping)
    # per joint (k, q0, c) of its spring_torques, plain floats
    springs = [(k, q0, cc) for (_, k, q0), cc in zip(model.spring_joints, damp.tolist(),
                                                      strict=True)]  # fmt: skip
    p_springs = [(k, q0, cc) for (_, k, q0), cc in zip(model.payload_spring_joints,
                                                        p_damp.tolist(), strict=True)]  # fmt: skip
    fine_cols = [joints.index(j) for j in model.fine_joints]
    i, j, l = fine_cols  # noqa: E741 - the three fine columns
    limit = model.fine_stroke_limit()
    n = len(w)
    rows = [_read(model, joints)]
    pos, orn, lin, ang, plat, q, qd, qp, qdp = rows[0]
    sensor = _Sensor(model, _Reading.of(rows, len(joints), len(payload)), fine_cols)
    force_w = (w[:, :3] @ sensor.start.r0.T).tolist()
    torque_w = (w[:, 3:] @ sensor.start.r0.T).tolist()
    fine_force = np.zeros((n, 3))
    zero = [0.0, 0.0, 0.0]
    step = StepSensor(sensor.start, sensor.v_start, dt)
    offset = tuple(float(x) for x in sensor.offset)
    lever = tuple(float(x) for x in sensor.point_offset(point))
    worst, ended, done = 0.0, None, n
    for k in range(n):
        arm = rotate(orn, offset)
        at = rotate(orn, lever)
        ff = zero
        if controller is not None:
            origin = [pos[0] + arm[0], pos[1] + arm[1], pos[2] + arm[2]]
            v = (lin[0] + ang[1] * arm[2] - ang[2] * arm[1],
                 lin[1] + ang[2] * arm[0] - ang[0] * arm[2],
                 lin[2] + ang[0] * arm[1] - ang[1] * arm[0])  # fmt: skip
            m = step.measure(
                k * dt, origin, orn, v, ang, plat, [q[i], q[j], q[l]], [qd[i], qd[j], qd[l]]
            )
            forces = check_fine_forces(controller(k * dt, m), k * dt)
            fine_force[k] = forces
            ff = forces.tolist()
        tau = spring_torques(springs, q, qd)
        tau[i] += ff[0]
        tau[j] += ff[1]
        tau[l] += ff[2]
        pb.applyExternalForce(tree, -1, force_w[k],
                              [pos[0] + at[0], pos[1] + at[1], pos[2] + at[2]],
                              pb.WORLD_FRAME, physicsClientId=c)  # fmt: skip
        pb.applyExternalTorque(tree, -1, torque_w[k], pb.WORLD_FRAME, physicsClientId=c)
        pb.setJointMotorControlArray(tree, joints, pb.TORQUE_CONTROL, forces=tau,
                                     physicsClientId=c)  # fmt: skip
        if payload:
            tau_p = spring_torques(p_springs, qp, qdp)
            pb.setJointMotorControlArray(model.platform, payload, pb.TORQUE_CONTROL,
                                         forces=tau_p, physicsClientId=c)  # fmt: skip
        pb.stepSimulation(physicsClientId=c)
        reading = _read(model, joints)
        rows.append(reading)
        pos, orn, lin, ang, plat, q, qd, qp, qdp = reading
        if (k + 1) % CHECK_EVERY == 0 or k == n - 1:
            worst = max(worst, _check(model, pos, plat, k + 1, dt))
        ended = stroke_reached(
            (q[i], q[j], q[l]), limit, (k + 1) * dt, stop=stop_on_stroke, engine=ENGINE
        )
        if ended is not None:
            worst = max(worst, _check(model, pos, plat, k + 1, dt))
            done = k + 1
            break
    r = _Reading.of(rows, len(joints), len(payload))
    base, vel, plat, fine = sensor.motion(r, slice(1, done + 1))
    return TimeHistory(
        engine=ENGINE,
        integrator=INTEGRATOR,
        dt=dt,
        t=dt * np.arange(1, done + 1, dtype=float),
        base=base,
        base_velocity=vel,
        base_acceleration=acceleration(vel, sensor.v_start, dt),
        platform=plat,
        fine=fine,
        fine_force=fine_force[:done],
        closure_error=worst,
        ended=ended,
        payload_mode=r.payload[1 : done + 1].copy() if payload else None,
    )


def _check(model: PyBulletModel, pos: Any, plat: Any, k: int, dt: float) -> float:
    """The largest closure error [m] at step ``k``, the support module's position and the
    platform's orientation ``pos``, ``plat`` checked finite."""
    if not (all(map(math.isfinite, pos)) and all(map(math.isfinite, plat))):
        raise EngineError(ENGINE, f"simulation diverged at t = {k * dt:.4f} s")
    err = model.closure_error()
    if err > CLOSURE_BOUND:
        raise EngineError(ENGINE, f"closure opened at t = {k * dt:.4f} s", err, CLOSURE_BOUND)
    return err


def static_transmissibility(
    model: PyBulletModel, coarse: Array, *, settle_damping: float, delta: float = 1e-6
) -> Array:
    """``G_P(0)`` measured statically [rad per m or rad]: the support module, held by a
    fixed constraint, is moved by ``delta`` along each base degree of freedom (B-origin
    translation, rotation about B axes) and the platform let settle; column k is the
    platform rotation (base axes) per unit of base motion k."""
    model.settle(coarse, damping=settle_damping)
    if not model.held:  # a fixed support module cannot be moved
        raise EngineError(ENGINE, "static_transmissibility needs fixed_support=False")
    b_pos0, b_rot0 = model.link_frame(model.tree, model.link_index["base"])
    s_pos0, s_rot0 = model.com_frame(model.tree, -1)
    _, p_rot0 = model.link_frame(model.platform, -1)
    out = np.zeros((3, 6))
    for k in range(6):
        twist = np.zeros(6)
        twist[k] = delta
        dt_w, dw_w = b_rot0 @ twist[:3], b_rot0 @ twist[3:]  # base axes -> world
        rot = exp_so3(dw_w)
        model.move_hold(b_pos0 + dt_w + rot @ (s_pos0 - b_pos0), rot @ s_rot0)
        model.settle(coarse, damping=settle_damping)
        _, p_rot = model.link_frame(model.platform, -1)
        out[:, k] = (b_rot0.T @ log_so3(p_rot @ p_rot0.T)) / delta
    model.move_hold(s_pos0, s_rot0)
    return out
