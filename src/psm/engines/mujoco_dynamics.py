"""MuJoCo's linearization (``mjd_transitionFD``) and time-domain runs (``mj_step``).

Both work on a :class:`~psm.engines.mujoco.MujocoModel` with a free support module and
the coarse legs locked (``locked_coarse``), at a closed configuration at rest.

The linearization is MuJoCo's own: ``mjd_transitionFD`` differentiates one ``mj_step``
(centred differences, ``eps`` :data:`FD_EPS`) about the rest state, so the model it gives
is discrete, ``x_(k+1) = A x_k + B u_k``, in MuJoCo's tangent coordinates ``x = (dq, v)``
(``2 nv``), inputs the support wrench at the base origin in base axes (six site actuators)
and the fine forces. It is compared with Pinocchio's continuous linearization stepped by
the same integrator (semi-implicit Euler, ``StateSpace.semi_implicit_euler``) by frequency
response at ``z = exp(j w dt)``: what is left between the two is the closures' softness
and the finite differences. Outputs are position outputs, ``y = C dq`` with ``C`` from
MuJoCo's site Jacobians: platform rotation (base axes), base motion (base axes), fine
displacements, the outputs of :func:`psm.engines.pinocchio_dynamics.linearize`.

A run (:func:`run`) steps ``mj_step`` (semi-implicit Euler, explicit springs and dampers,
soft closures; :mod:`psm.engines.mujoco`): each step the support wrench is applied at its
point fixed to the support module (``mj_applyFT`` into ``qfrc_applied``, force and torque
along the starting base axes) and the controller's forces are the fine actuators'
controls; the measurement is that of :mod:`psm.signals.timedomain`, from the state in
plain floats. MuJoCo's warnings, finiteness and the closure error are checked every
:data:`CHECK_EVERY` steps (the fine stroke every step).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.engines.mujoco import (
    ENGINE,
    RUN_CLOSURE_BOUND,
    MujocoModel,
    check_warnings,
    require,
)
from psm.errors import EngineError
from psm.signals.timedomain import (
    Controller,
    StartFrame,
    StepSensor,
    TimeHistory,
    acceleration,
    check_time_step,
    check_wrench,
    fine_force_values,
    quat_matrix,
    quat_product,
    rotate,
    stroke_reached,
)

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

#: Step of ``mjd_transitionFD``'s centred differences: its truncation error is ~eps^2
#: of the (smooth) step map, its round-off ~1e-16 / eps = 1e-10 relative.
FD_EPS = 1e-6
CHECK_EVERY = 500
INTEGRATOR = (
    "semi-implicit Euler (MuJoCo mjINT_EULER, explicit damping, soft connect closures "
    "solref (2 dt, 1), solimp 0.9999, Newton solver)"
)
INPUTS = (("wrench", 6), ("fine_force", 3))
OUTPUTS = (("platform", 3), ("base", 6), ("fine", 3))


def _slices(groups: tuple[tuple[str, int], ...]) -> dict[str, slice]:
    out, start = {}, 0
    for name, size in groups:
        out[name] = slice(start, start + size)
        start += size
    return out


@dataclass(frozen=True)
class DiscreteModel:
    """``x_(k+1) = a x_k + b u_k``, ``y_k = c x_k`` at step ``dt`` [s], named channels
    (:data:`INPUTS`, :data:`OUTPUTS`)."""

    a: Array
    b: Array
    c: Array
    dt: float

    def frequency_response(self, freq_hz: ArrayLike, output: str, input: str) -> CArray:
        """``C (z I - A)^-1 B`` at ``z = exp(j 2 pi f dt)``, (n, outputs, inputs)."""
        f = np.asarray(freq_hz, dtype=float)
        rows, cols = _slices(OUTPUTS)[output], _slices(INPUTS)[input]
        z = np.exp(2j * np.pi * f * self.dt)[:, None, None]
        b = self.b[:, cols]
        x = np.linalg.solve(
            z * np.eye(self.a.shape[0]) - self.a, np.broadcast_to(b, (f.size, *b.shape))
        )
        return np.asarray(self.c[rows] @ x)

    def modes(self) -> CArray:
        """Continuous poles ``log(lambda) / dt`` [1/s] of the step map."""
        lam = np.linalg.eigvals(self.a).astype(complex)
        return np.asarray(np.log(lam) / self.dt)


def _check_model(mm: MujocoModel) -> None:
    if mm.fixed_support or mm.coarse is None:
        raise EngineError(ENGINE, "needs a free support module and locked coarse legs")


def output_matrix(mm: MujocoModel, qpos: Array) -> Array:
    """Position outputs per tangent displacement: platform rotation, base motion (base
    axes), fine displacements, shape (12, nv)."""
    mm._kinematics(qpos)
    rb = np.array(mm.data.site_xmat[mm.site["psm_base"]]).reshape(3, 3)
    _, jr_p = mm.site_jacobian(mm.site["psm_platform"])
    jp_b, jr_b = mm.site_jacobian(mm.site["psm_base"])
    select = np.zeros((3, mm.model.nv))
    for row, name in enumerate(mm.fine_slides):
        select[row, mm.v_index(name)] = 1.0
    return np.vstack([rb.T @ jr_p, rb.T @ jp_b, rb.T @ jr_b, select])


def linearize(mm: MujocoModel, qpos: Array, *, eps: float = FD_EPS) -> DiscreteModel:
    """MuJoCo's discrete linearization about the rest state at ``qpos`` (module
    docstring)."""
    mj = require()
    _check_model(mm)
    m, d = mm.model, mm.data
    mj.mj_resetData(m, d)
    d.qpos[:] = qpos
    mj.mj_forward(m, d)
    nv = m.nv
    a = np.zeros((2 * nv, 2 * nv))
    b = np.zeros((2 * nv, m.nu))
    mj.mjd_transitionFD(m, d, eps, True, a, b, None, None)
    check_warnings(d, "linearization")
    # Euler's position update q_(k+1) = q_k (+) dt v_(k+1) makes B's position rows dt times
    # its velocity rows. MuJoCo's differences of them are lost: a control perturbation of
    # eps moves the massive support module's orientation by ~1e-18 rad in one step, below
    # mju_quat2Vel's mjMINVAL (1e-15), where it returns the angle about a default axis.
    b[:nv] = m.opt.timestep * b[nv:]
    cols = list(mm.wrench_actuators) + list(mm.fine_actuators)
    c = np.hstack([output_matrix(mm, qpos), np.zeros((12, nv))])
    return DiscreteModel(a=a, b=b[:, cols], c=c, dt=float(m.opt.timestep))


def transmissibility(dm: DiscreteModel, freq_hz: ArrayLike) -> CArray:
    """``G_P``: platform rotation per support wrench times the inverse of base motion per
    support wrench, (n, 3, 6)."""
    h_theta = dm.frequency_response(freq_hz, "platform", "wrench")
    h_base = dm.frequency_response(freq_hz, "base", "wrench")
    return np.asarray(h_theta @ np.linalg.inv(h_base))


# -- time-domain runs -------------------------------------------------------------------
def _wxyz_to_xyzw(q: Sequence[float]) -> tuple[float, float, float, float]:
    return float(q[1]), float(q[2]), float(q[3]), float(q[0])


class _Frames:
    """Where the base origin and the platform sit in MuJoCo's ``qpos`` (plain floats)."""

    def __init__(self, mm: MujocoModel) -> None:
        m = mm.model
        sb = mm.site["psm_base"]
        if m.site_bodyid[sb] != m.jnt_bodyid[mm.joint_id("root_joint")]:
            raise EngineError(ENGINE, "the base must be fixed to the support module's body")
        self.mount = tuple(float(x) for x in m.site_pos[sb])
        self.q_mount = _wxyz_to_xyzw(m.site_quat[sb])
        plat = int(m.jnt_bodyid[mm.joint_id("platform_ball")])
        if m.body_parentid[plat] != m.site_bodyid[sb]:
            raise EngineError(ENGINE, "the platform must hang from the support module's body")
        self.q_place = _wxyz_to_xyzw(m.body_quat[plat])
        self.ball = mm.q_index("platform_ball")
        self.fine_q = [mm.q_index(j) for j in mm.fine_slides]
        self.fine_v = [mm.v_index(j) for j in mm.fine_slides]

    def world(self, q: Sequence[float], v: Sequence[float]) -> tuple[Sequence[float], ...]:
        """Base-origin position, support orientation, base-origin velocity and angular
        velocity (world), platform orientation of one state (quaternions x, y, z, w)."""
        qr = _wxyz_to_xyzw(q[3:7])
        arm = rotate(qr, self.mount)
        p = (q[0] + arm[0], q[1] + arm[1], q[2] + arm[2])
        w0, w1, w2 = v[3], v[4], v[5]
        m0, m1, m2 = self.mount
        local = (w1 * m2 - w2 * m1, w2 * m0 - w0 * m2, w0 * m1 - w1 * m0)
        spin = rotate(qr, local)
        vel = (v[0] + spin[0], v[1] + spin[1], v[2] + spin[2])
        b = self.ball
        q_p = _quat_mul(_quat_mul(qr, self.q_place), _wxyz_to_xyzw(q[b : b + 4]))
        return p, qr, vel, rotate(qr, (w0, w1, w2)), q_p

    # the Pose protocol of psm.signals.timedomain; a step's state is ``(qpos, qvel)``
    def pose(
        self, state: tuple[Array, Array]
    ) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        p, qr, _, _, qp = self.world(state[0].tolist(), [0.0] * 6)
        return p, qr, qp

    def fine(self, state: tuple[Array, Array]) -> Array:
        """Fine displacements [m] of the step's state."""
        return np.asarray(state[0][self.fine_q])

    def fine_velocity(self, state: tuple[Array, Array]) -> Array:
        """Fine-leg rates [m/s] of the step's state."""
        return np.asarray(state[1][self.fine_v])


def _quat_mul(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def run(
    mm: MujocoModel,
    qpos: Array,
    wrench: ArrayLike,
    *,
    controller: Controller | None = None,
    point: ArrayLike | None = None,
    damping: dict[str, float] | None = None,
    stop_on_stroke: bool = False,
) -> TimeHistory:
    """``len(wrench)`` steps of the model's ``dt`` from rest at ``qpos`` under ``wrench``
    (N, 6) (force [N] at ``point``, a point of the support module in the base frame [m],
    default the base origin; torque [N*m]; starting base axes) and the fine forces of
    ``controller`` (None: passive). ``damping`` overrides joint damping by name."""
    _check_model(mm)
    w = check_wrench(wrench)
    m = mm.model
    dt = check_time_step(float(m.opt.timestep))
    saved = np.array(m.dof_damping)
    try:
        for name, value in (damping or {}).items():
            m.dof_damping[mm.v_index(name)] = float(value)
        return _run(mm, qpos, w, dt, controller, point, stop_on_stroke)
    finally:
        m.dof_damping[:] = saved


def _run(
    mm: MujocoModel,
    qpos: Array,
    w: Array,
    dt: float,
    controller: Controller | None,
    point: ArrayLike | None,
    stop_on_stroke: bool,
) -> TimeHistory:
    m, d = mm.model, mm.data
    frames = _Frames(mm)
    mujoco = require()
    mujoco.mj_resetData(m, d)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    body = int(m.jnt_bodyid[mm.joint_id("root_joint")])
    at = np.zeros(3) if point is None else np.asarray(point, dtype=float)
    q0l = d.qpos.tolist()
    p0, qr0, _, _, qp0 = frames.world(q0l, [0.0] * 6)
    r0 = quat_matrix(np.asarray(_quat_mul(qr0, frames.q_mount)))
    start = StartFrame(np.array(p0), r0, np.array(qr0), np.array(qp0))
    v_start = np.zeros(6)
    sensor = None if controller is None else StepSensor(start, v_start, dt)
    lever = tuple(
        float(x) for x in quat_matrix(np.asarray(frames.q_mount)) @ at + np.array(frames.mount)
    )
    force_w, torque_w = w[:, :3] @ r0.T, w[:, 3:] @ r0.T
    loaded = np.any(w != 0.0, axis=1).tolist()
    fine_act = list(mm.fine_actuators)
    limit = float(
        min(min(-lo, hi) for lo, hi in (m.jnt_range[mm.joint_id(j)] for j in mm.fine_slides))
    )
    n = len(w)
    qs = np.empty((n + 1, m.nq))
    vs = np.empty((n + 1, m.nv))
    qs[0], vs[0] = d.qpos, d.qvel
    forces: list[list[float]] = []
    worst, ended, done = float(np.max(np.abs(mm.closure_residual(qpos)))), None, n
    ql, vl = q0l, [0.0] * m.nv
    fq = frames.fine_q
    for k in range(n):
        if sensor is not None and controller is not None:
            _, _, vel_w, om_w, _ = frames.world(ql, vl)
            meas = sensor.step(k * dt, sensor.velocity(vel_w, om_w), frames, (qs[k], vs[k]))
            ff = fine_force_values(controller(k * dt, meas), k * dt)
            forces.append(ff)
            d.ctrl[fine_act] = ff
        d.qfrc_applied[:] = 0.0
        if loaded[k]:
            qr = _wxyz_to_xyzw(ql[3:7])
            arm = rotate(qr, lever)
            mujoco.mj_applyFT(
                m, d, force_w[k], torque_w[k],
                np.array([ql[0] + arm[0], ql[1] + arm[1], ql[2] + arm[2]]), body, d.qfrc_applied,
            )  # fmt: skip
        mujoco.mj_step(m, d)
        qs[k + 1], vs[k + 1] = d.qpos, d.qvel
        ql, vl = qs[k + 1].tolist(), vs[k + 1].tolist()
        if (k + 1) % CHECK_EVERY == 0 or k == n - 1:
            worst = max(worst, _check(mm, qs[k + 1], (k + 1) * dt))
        fine = (ql[fq[0]], ql[fq[1]], ql[fq[2]])
        if max(abs(fine[0]), abs(fine[1]), abs(fine[2])) > limit:  # MuJoCo's cause first
            check_warnings(d, f"run at t = {(k + 1) * dt:.4f} s")
        ended = stroke_reached(
            fine,
            limit,
            (k + 1) * dt,
            stop=stop_on_stroke,
            engine=ENGINE,
        )
        if ended is not None:
            worst = max(worst, _check(mm, qs[k + 1], (k + 1) * dt))
            done = k + 1
            break
    fine_force = np.array(forces) if forces else np.zeros((done, 3))
    return TimeHistory(
        engine=ENGINE,
        integrator=INTEGRATOR,
        dt=dt,
        t=dt * np.arange(1, done + 1, dtype=float),
        fine_force=fine_force[:done],
        closure_error=worst,
        ended=ended,
        **_history(frames, qs[1 : done + 1], vs[1 : done + 1], start, v_start, dt),
    )


def _check(mm: MujocoModel, q: Array, t: float) -> float:
    check_warnings(mm.data, f"run at t = {t:.4f} s")
    if not np.all(np.isfinite(q)):
        raise EngineError(ENGINE, f"simulation diverged at t = {t:.4f} s")
    err = float(np.max(np.linalg.norm(mm.closure_residual(q), axis=1)))
    if err > RUN_CLOSURE_BOUND:
        raise EngineError(ENGINE, f"closure opened at t = {t:.4f} s", err, RUN_CLOSURE_BOUND)
    return err


def _history(
    frames: _Frames, q: Array, v: Array, start: StartFrame, v_start: Array, dt: float
) -> dict[str, Array]:
    """The measurement of every recorded state (vectorized)."""
    qs = np.concatenate([q[:, 4:7], q[:, 3:4]], axis=1)  # support quaternion x, y, z, w
    rot = quat_matrix(qs)
    mount = np.array(frames.mount)
    p = q[:, :3] + rot @ mount
    vo = v[:, :3] + np.einsum("nij,nj->ni", rot, np.cross(v[:, 3:6], mount))
    om = np.einsum("nij,nj->ni", rot, v[:, 3:6])
    b = frames.ball
    ball = np.concatenate([q[:, b + 1 : b + 4], q[:, b : b + 1]], axis=1)
    place = np.broadcast_to(np.array(frames.q_place), (len(q), 4))
    qp = quat_product(quat_product(qs, place), ball)
    base, vel, plat = start.base_and_platform(p, qs, vo, om, qp)
    return {
        "base": base,
        "base_velocity": vel,
        "base_acceleration": acceleration(vel, v_start, dt),
        "platform": plat,
        "fine": q[:, frames.fine_q],
    }
