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
module (:mod:`psm.signals.excitation`). A payload mode's joints (:class:`~psm.design.PayloadMode`)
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

Speed: a step costs one ``constraintDynamics`` call and, around it, what Python cannot
avoid: the state in plain floats (springs, dampers and the support wrench's rotation are
a few dozen float operations, cheaper than the numpy calls that would vectorize them),
the velocity update and ``pin.integrate``. With a controller the measurement computes
every step only the base velocity (its acceleration is the velocity's change); pose and
platform rotation only when the controller reads them
(:class:`~psm.signals.timedomain.Measurement`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike, NDArray

from psm.engines.pinocchio import ENGINE, PinocchioModel
from psm.engines.pinocchio_dynamics import PROXIMAL, array_joints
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

#: Closure and finiteness are checked every this many steps (the stroke every step).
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


class _Loads(NamedTuple):
    """A run's support wrench per step in plain floats: world-axes force [N] and torque
    [N*m], whether the step has any, and the force's point (root frame) [m]."""

    force: list[list[float]]
    torque: list[list[float]]
    loaded: list[bool]
    lever: tuple[float, ...]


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
        #: Per spring: q index, v index, -stiffness, reference, damping (plain floats).
        self._springs = list(
            zip(
                self.spring_q.tolist(),
                self.spring_v.tolist(),
                (-self.stiffness).tolist(),
                self.reference.tolist(),
                self.damping.tolist(),
                strict=True,
            )
        )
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
        p0, qr0, v_start_w, w_start, qp0 = self._world(q, v)
        r0 = quat_matrix(np.asarray(_multiply(qr0, self.q_mount), dtype=float))
        start = StartFrame(np.array(p0), r0, np.array(qr0), np.array(qp0))
        v_start = np.concatenate([r0.T @ v_start_w, r0.T @ w_start])
        sensor = None if controller is None else StepSensor(start, v_start, dt)
        loads = _Loads(
            (w[:, :3] @ r0.T).tolist(),
            (w[:, 3:] @ r0.T).tolist(),
            np.any(w != 0.0, axis=1).tolist(),
            lever,
        )
        qs, vs, forces, worst, ended = self._steps(
            q, v, n, dt, (model, data, cds), loads, controller, sensor, stop_on_stroke
        )
        fine_force = np.array(forces) if forces else np.zeros((len(qs) - 1, 3))
        return np.array(qs), np.array(vs), fine_force, worst, ended, start, v_start

    def _steps(
        self,
        q: Array,
        v: Array,
        n: int,
        dt: float,
        engine: tuple[Any, Any, Any],
        loads: _Loads,
        controller: Controller | None,
        sensor: StepSensor | None,
        stop_on_stroke: bool,
    ) -> tuple[list[Array], list[Array], list[list[float]], float, str | None]:
        """``n`` steps from the state ``(q, v)``: every state (the first included), each
        step's controller forces, the worst closure error and why the run ended early
        (``None``: it did not). The per-step path, in plain floats where numpy's per-call
        overhead would dominate."""
        model, data, cds = engine
        cms, settings = self.locked.constraint_models, self.settings
        force_w, torque_w, loaded, (r0, r1, r2) = loads
        springs, zero, (f0, f1, f2) = self._springs, [0.0] * model.nv, self.fine_v.tolist()
        i0, i1, i2 = self.fine_q.tolist()
        limit = self.fine_limit
        m0, m1, m2 = self.mount
        qs, vs, forces = [q], [v], []
        worst, ended = self.closure_error(q), None
        ql, vl = q.tolist(), v.tolist()
        for k in range(n):
            x, y, z, qw = ql[3:7]
            tau = zero.copy()
            for iq, iv, neg_k, ref, c in springs:  # -k (q - q0) - c qd
                tau[iv] = neg_k * (ql[iq] - ref) - c * vl[iv]
            if sensor is not None and controller is not None:
                # base-origin velocity (LOCAL v + omega x mount) and angular velocity,
                # rotated to world axes, then to the starting base axes
                a0, a1, a2, w0, w1, w2 = vl[:6]
                local = (a0 + w1 * m2 - w2 * m1, a1 + w2 * m0 - w0 * m2, a2 + w0 * m1 - w1 * m0)
                qr = (x, y, z, qw)
                vel = sensor.velocity(rotate(qr, local), rotate(qr, (w0, w1, w2)))
                m = sensor.step(k * dt, vel, self, (q, v))
                fa, fb, fc = ff = fine_force_values(controller(k * dt, m), k * dt)
                forces.append(ff)
                tau[f0] += fa
                tau[f1] += fb
                tau[f2] += fc
            if loaded[k]:  # the support wrench on the root: [R^T F; R^T tau + r x R^T F]
                inv = (-x, -y, -z, qw)
                fx, fy, fz = rotate(inv, force_w[k])
                tx, ty, tz = rotate(inv, torque_w[k])
                tau[0] += fx
                tau[1] += fy
                tau[2] += fz
                tau[3] += tx + r1 * fz - r2 * fy
                tau[4] += ty + r2 * fx - r0 * fz
                tau[5] += tz + r0 * fy - r1 * fx
            try:
                a = pin.constraintDynamics(model, data, q, v, np.array(tau), cms, cds, settings)
            except (RuntimeError, ValueError) as exc:
                raise EngineError(
                    ENGINE, f"constraintDynamics at t = {k * dt:.4f} s: {exc}"
                ) from None
            v = v + dt * a
            q = pin.integrate(model, q, dt * v)
            qs.append(q)
            vs.append(v)
            ql, vl = q.tolist(), v.tolist()
            if (k + 1) % CHECK_EVERY == 0 or k == n - 1:
                worst = max(worst, self._check(q, v, (k + 1) * dt))
            ended = stroke_reached(
                (ql[i0], ql[i1], ql[i2]), limit, (k + 1) * dt, stop=stop_on_stroke, engine=ENGINE
            )
            if ended is not None:
                worst = max(worst, self._check(q, v, (k + 1) * dt))
                break
        return qs, vs, forces, worst, ended

    # -- a step's measurement, computed when the controller reads it (timedomain.Pose) --
    def pose(
        self, state: tuple[Array, Array]
    ) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        """Base-origin position, support orientation and platform orientation of the step's
        state ``(q, v)``."""
        p, qr, _, _, qp = self._world(state[0], np.zeros(6))
        return p, qr, qp

    def fine(self, state: tuple[Array, Array]) -> Array:
        """Fine displacements [m] of the step's state ``(q, v)``."""
        return np.asarray(state[0][self.fine_q])

    def fine_velocity(self, state: tuple[Array, Array]) -> Array:
        """Fine-leg rates [m/s] of the step's state ``(q, v)``."""
        return np.asarray(state[1][self.fine_v])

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
