"""A time-domain simulator on Pinocchio's constrained dynamics (``constraintDynamics``).

The model is the closed-loop URDF model of :class:`~psm.engines.pinocchio.PinocchioModel`
with its coarse slides locked at a closed configuration (``buildReducedModel``): the
support module is a free-flyer carrying the array joints, the legs keep their U joints
and fine slides, the platform is a free-flyer closed to the six leg tips by
``RigidConstraintModel`` point constraints. Springs and dampers (``f = -k (q - q0) - c
qd``, the URDF's ``<spring>`` and ``<dynamics damping>``, or a damping given per joint)
act as joint torques evaluated from the state at the start of each step, the
controller's forces act on the fine slides, and the support wrench acts on the support
module along the starting base axes, its force at a given point fixed to the support
module (:mod:`psm.excitation`). A payload mode's joints (:class:`~psm.design.PayloadMode`)
are free joints of the tree carried by the platform, sprung like the others; a run
records their angles (``TimeHistory.payload_mode``).

Integrator: semi-implicit (symplectic) Euler at the given step, ``v_(k+1) = v_k + dt
a(q_k, v_k)``, ``q_(k+1) = q_k (+) dt v_(k+1)`` (``pin.integrate``, exact on the
free-flyers' SE(3)). Why this one: it is the integrator of PyBullet, so both engines
carry the same discretization error (a half-step shift of positions against a
zero-order-hold solution) and differ only by their constraint handling; it is
symplectic, so the lightly damped modes (0.5 % arrays, under 1 % suspension) lose no
energy to the integrator, where explicit Runge-Kutta would damp them; and it costs one
``constraintDynamics`` call per step, a quarter of RK4's.

The closures are enforced at the acceleration level, which lets position errors drift;
Baumgarte stabilization feeds them back, ``a_c = -Kp e - Kd e'``, with the deadbeat gains
of the semi-implicit step, ``Kp = 1/dt^2``, ``Kd = 1/dt``: the discrete error dynamics
``e'_(k+1) = e'_k - dt (Kp e_k + Kd e'_k)``, ``e_(k+1) = e_k + dt e'_(k+1)`` then have both
eigenvalues at zero, so an error is gone two steps after it arose and what is left is
the step's own drift, about ``dt^2 v^2 / l`` for joint-point speeds ``v`` on legs of length
``l``. The correction acts only on the constraint-violating directions, not on the
mechanism's own motions. The closure error is checked every :data:`CHECK_EVERY` steps
against :data:`CLOSURE_BOUND`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from psm.engines.pinocchio import ENGINE, PinocchioModel
from psm.engines.pinocchio_dynamics import PROXIMAL, array_joints
from psm.errors import EngineError
from psm.timedomain import (
    Controller,
    StartFrame,
    StepSensor,
    TimeHistory,
    acceleration,
    check_fine_forces,
    check_time_step,
    check_wrench,
    quat_matrix,
    quat_product,
    rotate,
    stroke_reached,
)

Array = NDArray[np.float64]

#: Closure, finiteness and stroke are checked every this many steps.
CHECK_EVERY = 500
#: Baumgarte gains in units of the step: ``Kp = BAUMGARTE_KP / dt^2``, ``Kd = BAUMGARTE_KD
#: / dt`` (deadbeat, module docstring).
BAUMGARTE_KP = 1.0
BAUMGARTE_KD = 1.0
#: Largest closure error [m] of a simulated state the simulator reports. With the
#: deadbeat corrector the error is one step's drift, ``dt^2 v^2 / l``: at the fastest a
#: fine leg can move inside its stroke (1.5 mm at the ~8 Hz top suspension mode, 0.075
#: m/s) on a 0.25 m leg, 2.3e-10 m at dt = 1e-4 s; 1e-9 m leaves a factor 4 (a disturbance
#: run at 3e-4 m/s leaves ~1e-12 m). The static adapter's 1e-10 m is for Newton-solved
#: configurations.
CLOSURE_BOUND = 1e-9
INTEGRATOR = (
    "semi-implicit Euler on pinocchio.constraintDynamics (acceleration-level closures, "
    "Baumgarte-stabilized, explicit springs and dampers)"
)


def _quat(x: Array) -> tuple[float, float, float, float]:
    return float(x[0]), float(x[1]), float(x[2]), float(x[3])


def _multiply(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


class Simulator:
    """Time-domain runs from the closed configuration ``q`` of the unlocked model ``m``
    (coarse slides locked there, everything at rest). ``damping`` overrides the URDF
    damping of named joints [N*s/m or N*m*s/rad]."""

    def __init__(
        self, m: PinocchioModel, q: Array, *, damping: dict[str, float] | None = None
    ) -> None:
        self.locked, self.q0 = m.locked([f"{n}_slide" for n in m.leg_names[:3]], q)
        lk = self.locked
        model = lk.model
        names = list(lk.springs)
        self.spring_v = np.array([lk.v_index(j) for j in names], dtype=int)
        self.spring_q = np.array([lk.q_index(j) for j in names], dtype=int)
        self.stiffness = np.array([lk.springs[j].stiffness for j in names])
        self.reference = np.array([lk.springs[j].reference for j in names])
        c = {j: float(model.damping[lk.v_index(j)]) for j in names}
        c.update(damping or {})
        self.damping = np.array([c[j] for j in names])
        fine = [f"{n}_slide" for n in lk.leg_names[3:]]
        self.fine_v = np.array([lk.v_index(j) for j in fine], dtype=int)
        self.fine_q = np.array([lk.q_index(j) for j in fine], dtype=int)
        self.fine_limit = float(
            min(min(-model.lowerPositionLimit[i], model.upperPositionLimit[i]) for i in self.fine_q)
        )
        root = model.joints[lk.joint_id("root_joint")]
        if root.nq != 7 or root.idx_q != 0 or root.idx_v != 0:
            raise EngineError(ENGINE, "the simulator needs the support module as the root")
        mount = model.frames[lk.base_frame].placement  # base frame in the root frame
        self.mount = tuple(float(x) for x in mount.translation)
        self.mount_rotation = np.array(mount.rotation)
        self.q_mount = _quat(pin.SE3ToXYZQUAT(mount)[3:])
        pf = model.joints[lk.joint_id("platform_float")]
        self.platform_q = pf.idx_q
        place = model.jointPlacements[lk.joint_id("platform_float")]
        if model.parents[lk.joint_id("platform_float")] != 1:
            raise EngineError(ENGINE, "platform_float must hang from the support module's body")
        self.q_place = _quat(pin.SE3ToXYZQUAT(place)[3:])
        self.settings = pin.ProximalSettings(*PROXIMAL)
        self.payload_q = np.array([lk.q_index(j) for j in lk.payload_joints], dtype=int)
        #: Joints a run may start with a rate (:meth:`run`'s ``kick``): outside the loops.
        self.kickable = tuple(array_joints(lk) + list(lk.payload_joints))

    # -- state -> world quantities ------------------------------------------------------
    def _world(self, q: Array, v: Array) -> tuple[Sequence[float], ...]:
        """Base-origin position, support orientation, base-origin velocity, angular
        velocity (world) and platform orientation of one state."""
        qr = _quat(q[3:7])
        arm = rotate(qr, self.mount)
        p = [float(q[0]) + arm[0], float(q[1]) + arm[1], float(q[2]) + arm[2]]
        lin, ang = v[0:3], v[3:6]
        local = (
            lin[0] + ang[1] * self.mount[2] - ang[2] * self.mount[1],
            lin[1] + ang[2] * self.mount[0] - ang[0] * self.mount[2],
            lin[2] + ang[0] * self.mount[1] - ang[1] * self.mount[0],
        )
        q_pf = _quat(q[self.platform_q + 3 : self.platform_q + 7])
        q_p = _multiply(_multiply(qr, self.q_place), q_pf)
        return p, qr, rotate(qr, local), rotate(qr, (ang[0], ang[1], ang[2])), q_p

    def _platform_world(self, q: Array) -> Array:
        """Platform orientations (N, 4) from the root and platform quaternions (N rows)."""
        place = np.broadcast_to(np.array(self.q_place), (len(q), 4))
        pq = q[:, self.platform_q + 3 : self.platform_q + 7]
        return quat_product(quat_product(q[:, 3:7], place), pq)

    def energy(self, q: Array, v: Array) -> float:
        """Kinetic energy ``v^T M v / 2`` (``crba``) plus the springs' potential [J]."""
        model = self.locked.model
        m = pin.crba(model, model.createData(), q)
        m = np.triu(m) + np.triu(m, 1).T
        stretch = q[self.spring_q] - self.reference
        return float(0.5 * v @ m @ v + 0.5 * np.sum(self.stiffness * stretch**2))

    def closure_error(self, q: Array) -> float:
        return float(np.max(np.linalg.norm(self.locked.closure_residual(q), axis=1)))

    # -- running ------------------------------------------------------------------------
    def run(
        self,
        wrench: ArrayLike,
        *,
        dt: float,
        controller: Controller | None = None,
        point: ArrayLike | None = None,
        stop_on_stroke: bool = False,
        kick: dict[str, float] | None = None,
    ) -> TimeHistory:
        """``len(wrench)`` steps of ``dt`` [s] from rest under ``wrench`` (N, 6) (force
        [N] acting at ``point``, a point of the support module given in the base frame
        [m], default the base origin; torque [N*m]; starting base axes) and the fine
        forces of ``controller`` (None: passive). ``kick`` starts named joints outside
        the loops (:attr:`kickable`: array joints, payload-mode joints) with a rate
        [rad/s], everything else at rest."""
        qs, vs, forces, worst, ended, start, v_start = self._integrate(
            wrench, dt, controller, stop_on_stroke, self._kick(kick or {}), point
        )
        return TimeHistory(
            engine=ENGINE,
            integrator=INTEGRATOR,
            dt=dt,
            t=dt * np.arange(1, len(forces) + 1, dtype=float),
            fine_force=forces,
            closure_error=worst,
            ended=ended,
            payload_mode=qs[1:, self.payload_q].copy() if len(self.payload_q) else None,
            **self._history(qs, vs, start, v_start, dt),
        )

    def _kick(self, rates: dict[str, float]) -> Array | None:
        """The starting velocity of a kick (``None``: at rest)."""
        if not rates:
            return None
        v = np.zeros(self.locked.model.nv)
        for name, rate in rates.items():
            if name not in self.kickable:
                raise EngineError(
                    ENGINE, f"kick: {name!r} is not a joint outside the loops {self.kickable}"
                )
            v[self.locked.v_index(name)] = float(rate)
        return v

    def trajectory(self, wrench: ArrayLike, *, dt: float, v0: Array) -> tuple[Array, Array]:
        """Every state ``(q (N+1, nq), v (N+1, nv))`` of a passive run from the velocity
        ``v0`` (a kick): what the energy and closure-drift checks read."""
        qs, vs, *_ = self._integrate(wrench, dt, None, False, v0, None)
        return qs, vs

    def _integrate(
        self,
        wrench: ArrayLike,
        dt: float,
        controller: Controller | None,
        stop_on_stroke: bool,
        v0: Array | None,
        point: ArrayLike | None,
    ) -> tuple[Array, Array, Array, float, str | None, StartFrame, Array]:
        w = check_wrench(wrench)
        at = np.zeros(3) if point is None else np.asarray(point, dtype=float)
        lever = tuple(float(x) for x in self.mount_rotation @ at + np.array(self.mount))
        dt = check_time_step(dt)
        lk = self.locked
        model, data = lk.model, lk.model.createData()
        kp = BAUMGARTE_KP / dt**2
        kd = BAUMGARTE_KD / dt
        for cm in lk.constraint_models:
            cm.setBaumgarteCorrectorParameters(pin.BaumgarteCorrectorParameters(kp, kd))
        cds = pin.StdVec_RigidConstraintData()
        for cm in lk.constraint_models:
            cds.append(cm.createData())
        pin.initConstraintDynamics(model, data, lk.constraint_models, cds)
        q = self.q0.copy()
        v = np.zeros(model.nv) if v0 is None else np.asarray(v0, dtype=float).copy()
        n = len(w)
        qs = np.empty((n + 1, model.nq))
        vs = np.empty((n + 1, model.nv))
        qs[0], vs[0] = q, v
        p0, qr0, v_start_w, w_start, qp0 = self._world(q, v)
        r0 = quat_matrix(np.asarray(_multiply(qr0, self.q_mount), dtype=float))
        start = StartFrame(np.array(p0), r0, np.array(qr0), np.array(qp0))
        v_start = np.concatenate([r0.T @ v_start_w, r0.T @ w_start])
        step = StepSensor(start, v_start, dt)
        force_w = w[:, :3] @ r0.T
        torque_w = w[:, 3:] @ r0.T
        fine_force = np.zeros((n, 3))
        tau = np.zeros(model.nv)
        worst, ended, done = self.closure_error(q), None, n
        for k in range(n):
            if controller is not None:
                p, qr, vo, om, qp = self._world(q, v)
                m = step.measure(k * dt, p, qr, vo, om, qp, q[self.fine_q])
                fine_force[k] = check_fine_forces(controller(k * dt, m), k * dt)
            tau[:] = 0.0
            stretch = q[self.spring_q] - self.reference
            tau[self.spring_v] = -self.stiffness * stretch - self.damping * v[self.spring_v]
            tau[self.fine_v] += fine_force[k]
            tau[:6] += self._root_force(q, force_w[k], torque_w[k], lever)
            try:
                a = pin.constraintDynamics(
                    model, data, q, v, tau, lk.constraint_models, cds, self.settings
                )
            except (RuntimeError, ValueError) as exc:
                raise EngineError(
                    ENGINE, f"constraintDynamics at t = {k * dt:.4f} s: {exc}"
                ) from None
            v = v + dt * a
            q = pin.integrate(model, q, dt * v)
            qs[k + 1], vs[k + 1] = q, v
            if (k + 1) % CHECK_EVERY == 0 or k == n - 1:
                worst = max(worst, self._check(q, v, (k + 1) * dt))
            ended = stroke_reached(
                q[self.fine_q], self.fine_limit, (k + 1) * dt, stop=stop_on_stroke, engine=ENGINE
            )
            if ended is not None:
                worst = max(worst, self._check(q, v, (k + 1) * dt))
                done = k + 1
                break
        return qs[: done + 1], vs[: done + 1], fine_force[:done], worst, ended, start, v_start

    def _root_force(self, q: Array, force: Array, torque: Array, lever: Sequence[float]) -> Array:
        """Generalized force on the root free-flyer (LOCAL ``[v; omega]`` at the support
        module's origin) of a world-axes force at the point ``lever`` (root frame) and a
        torque: ``[R^T F; R^T tau + r x R^T F]``."""
        inv = (-float(q[3]), -float(q[4]), -float(q[5]), float(q[6]))
        f = rotate(inv, (force[0], force[1], force[2]))
        t = rotate(inv, (torque[0], torque[1], torque[2]))
        r = lever
        return np.array(
            [
                f[0],
                f[1],
                f[2],
                t[0] + r[1] * f[2] - r[2] * f[1],
                t[1] + r[2] * f[0] - r[0] * f[2],
                t[2] + r[0] * f[1] - r[1] * f[0],
            ]
        )

    def _check(self, q: Array, v: Array, t: float) -> float:
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(v))):
            raise EngineError(ENGINE, f"simulation diverged at t = {t:.4f} s")
        err = self.closure_error(q)
        if err > CLOSURE_BOUND:
            raise EngineError(ENGINE, f"closure opened at t = {t:.4f} s", err, CLOSURE_BOUND)
        return err

    def _history(
        self, qs: Array, vs: Array, start: StartFrame, v_start: Array, dt: float
    ) -> dict[str, Array]:
        """The measurement of every state after the first (vectorized)."""
        q, v = qs[1:], vs[1:]
        rot = quat_matrix(q[:, 3:7])
        mount = np.array(self.mount)
        p = q[:, :3] + rot @ mount
        local = v[:, :3] + np.cross(v[:, 3:6], mount)
        vo = np.einsum("nij,nj->ni", rot, local)
        om = np.einsum("nij,nj->ni", rot, v[:, 3:6])
        base, vel, plat = start.base_and_platform(p, q[:, 3:7], vo, om, self._platform_world(q))
        return {
            "base": base,
            "base_velocity": vel,
            "base_acceleration": acceleration(vel, v_start, dt),
            "platform": plat,
            "fine": q[:, self.fine_q],
        }
