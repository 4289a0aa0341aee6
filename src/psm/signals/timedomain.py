"""What a time-domain run measures and records, the same for every engine.

A run starts at rest at a pose (coarse legs locked, fine legs on their springs, support
module free) and applies a support-module wrench history (:mod:`psm.signals.excitation`) and,
step by step, the fine-actuator forces of a controller. The controller sees what a sensor
on the manipulator base would give, in the paper's ``q_b`` coordinates:

- ``base`` (6): displacement of the base origin [m] and rotation vector of the base [rad],
  both relative to the start and along the starting base axes (the axes of the linear
  model, to first order the moving base axes too);
- ``base_velocity`` (6): velocity of the base origin [m/s] and angular velocity [rad/s],
  same axes;
- ``base_acceleration`` (6): the difference of ``base_velocity`` over the last step,
  divided by the step [m/s^2, rad/s^2]. With the semi-implicit (symplectic) Euler step of
  both engines, ``v_(k+1) = v_k + dt a_k``, this is exactly the acceleration the engine
  applied during the last step: the mean acceleration over ``[t_(k-1), t_k]``;

and, for the record, ``platform`` (3), the rotation vector of the platform relative to
the start along the starting base axes [rad], ``fine`` (3), the fine displacements [m],
and, for a design with a payload mode (:class:`~psm.design.PayloadMode`),
``payload_mode`` (2), its joint angles about x and y of P [rad].

Timing and latency: the measurement at ``t_k = k dt`` is the state at the start of step
``k``; the controller's forces act over ``[t_k, t_(k+1))``. Position and velocity feed
through without delay; the acceleration is that of the previous step, centred at
``t_k - dt/2``, and the force is centred at ``t_k + dt/2``: one time step of latency from
measured acceleration to applied force (:data:`ACCELERATION_LATENCY_STEPS`), a phase lag
of ``360 f dt`` degrees (36 deg at 1 kHz for ``dt = 1e-4 s``).

A record stores the state after each step: sample ``k`` at ``(k + 1) dt``, the timing of
:meth:`psm.signals.statespace.StateSpace.simulate`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.errors import ParameterError, StrokeEndError

Array = NDArray[np.float64]

#: Steps of latency from a measured base acceleration to the force it commands.
ACCELERATION_LATENCY_STEPS = 1
#: A fine leg within this of its stroke end has reached it [m]: PyBullet holds a joint at
#: its URDF limit, so a leg driven beyond its stroke shows there as a leg at its end.
STROKE_TOLERANCE = 1e-9


class Measurement:
    """What the controller sees at time ``t`` [s] (module docstring), read-only.

    A run builds one every step (:meth:`StepSensor.step`), which computes a quantity only
    when the controller reads it: the paper's controller reads the base acceleration
    alone, so a step's pose and platform rotation are then never computed."""

    __slots__ = (
        "_acceleration", "_base", "_fine", "_fine_velocity", "_platform", "_source", "_t",
        "_velocity",
    )  # fmt: skip

    def __init__(
        self,
        t: float,
        base: ArrayLike,  # (6,) [m, rad]
        base_velocity: ArrayLike,  # (6,) [m/s, rad/s]
        base_acceleration: ArrayLike,  # (6,) [m/s^2, rad/s^2]
        platform: ArrayLike,  # (3,) [rad]
        fine: ArrayLike,  # (3,) [m]
        fine_velocity: ArrayLike | None = None,  # (3,) [m/s], if measured
    ) -> None:
        self._t = t
        self._base: Array | None = np.asarray(base, dtype=float)
        self._velocity: Array | list[float] = np.asarray(base_velocity, dtype=float)
        self._acceleration: Array | list[float] = np.asarray(base_acceleration, dtype=float)
        self._platform: Array | None = np.asarray(platform, dtype=float)
        self._fine: Array | None = np.asarray(fine, dtype=float)
        self._fine_velocity: Array | None = (
            None if fine_velocity is None else np.asarray(fine_velocity, dtype=float)
        )
        self._source: tuple[StepSensor, Pose, Any] | None = None

    @classmethod
    def of_step(
        cls,
        t: float,
        velocity: list[float],
        acceleration: list[float],
        source: tuple[StepSensor, Pose, Any],
    ) -> Measurement:
        """A step's measurement from its velocity and acceleration (plain floats); the pose,
        platform rotation and fine displacements come from ``source`` (the sensor, a
        :class:`Pose` and the engine's state of the step) when read."""
        m = cls.__new__(cls)
        m._t, m._velocity, m._acceleration, m._source = t, velocity, acceleration, source
        m._base = m._platform = m._fine = m._fine_velocity = None
        return m

    @property
    def t(self) -> float:
        return self._t

    @property
    def base(self) -> Array:
        """Base displacement and rotation vector (6,) [m, rad]."""
        if self._base is None:
            self._base, self._platform = self._relative()
        return self._base

    @property
    def base_velocity(self) -> Array:
        """Base velocity and angular velocity (6,) [m/s, rad/s]."""
        if isinstance(self._velocity, list):
            self._velocity = np.array(self._velocity)
        return self._velocity

    @property
    def base_acceleration(self) -> Array:
        """Base acceleration, the velocity change over the last step (6,) [m/s^2, rad/s^2]."""
        if isinstance(self._acceleration, list):
            self._acceleration = np.array(self._acceleration)
        return self._acceleration

    @property
    def platform(self) -> Array:
        """Platform rotation vector (3,) [rad]."""
        if self._platform is None:
            self._base, self._platform = self._relative()
        return self._platform

    @property
    def fine(self) -> Array:
        """Fine displacements (3,) [m]."""
        if self._fine is None:
            _, pose, state = self._step_source()
            self._fine = pose.fine(state)
        return self._fine

    @property
    def fine_velocity(self) -> Array:
        """Fine-leg relative velocities (3,) [m/s]."""
        if self._fine_velocity is None:
            if self._source is None:
                raise ParameterError("measurement", "fine_velocity", "not measured here")
            _, pose, state = self._source
            self._fine_velocity = np.asarray(pose.fine_velocity(state), dtype=float)
        return self._fine_velocity

    def _step_source(self) -> tuple[StepSensor, Pose, Any]:
        if self._source is None:  # only of_step leaves a quantity to compute
            raise RuntimeError("a measurement without its quantities has no source")
        return self._source

    def _relative(self) -> tuple[Array, Array]:
        sensor, pose, state = self._step_source()
        base, plat = sensor.relative(*pose.pose(state))
        return np.array(base), np.array(plat)

    def __repr__(self) -> str:
        return (
            f"Measurement(t={self.t!r}, base={self.base!r}, base_velocity="
            f"{self.base_velocity!r}, base_acceleration={self.base_acceleration!r}, "
            f"platform={self.platform!r}, fine={self.fine!r})"
        )


class Pose(Protocol):
    """Where a step's measurement gets what it computes only when read: ``pose(state)``
    gives the world quantities of :meth:`StepSensor.relative` (base-origin position,
    support-module orientation, platform orientation) and ``fine(state)`` the fine
    displacements [m], of the engine's ``state`` of that step."""

    def pose(self, state: Any) -> tuple[Sequence[float], Sequence[float], Sequence[float]]: ...

    def fine(self, state: Any) -> Array: ...

    def fine_velocity(self, state: Any) -> Array: ...


#: ``controller(t, measurement) -> fine forces`` (3 values [N]) acting over the next step.
Controller = Callable[[float, Measurement], ArrayLike]


@dataclass(frozen=True)
class TimeHistory:
    """A time-domain run: every quantity of :class:`Measurement` after each step, the
    fine forces applied during each step, and how the run was made."""

    engine: str
    integrator: str
    dt: float  # [s]
    t: Array  # (N,) [s], sample k at (k + 1) dt
    base: Array  # (N, 6)
    base_velocity: Array  # (N, 6)
    base_acceleration: Array  # (N, 6)
    platform: Array  # (N, 3)
    fine: Array  # (N, 3)
    fine_force: Array  # (N, 3) [N], applied over step k
    closure_error: float  # worst closure error seen [m]
    ended: str | None = None  # why the run stopped early, if it did
    payload_mode: Array | None = None  # (N, 2) payload-mode joint angles [rad], if any

    @property
    def samples(self) -> int:
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Record length [s]."""
        return self.samples * self.dt

    @property
    def latency(self) -> float:
        """Latency from measured base acceleration to applied force [s]."""
        return ACCELERATION_LATENCY_STEPS * self.dt

    @property
    def relative_platform(self) -> Array:
        """Platform rotation relative to the base [rad], (N, 3): to first order
        ``theta_p - theta_b``, what the payload's line of sight sees of the suspension."""
        return np.asarray(self.platform - self.base[:, 3:])

    def describe(self) -> str:
        """One line: engine, integrator, step, latency and record length."""
        return (
            f"{self.engine}: {self.integrator}, dt = {self.dt:g} s, acceleration-to-force "
            f"latency {self.latency:g} s, {self.duration:g} s ({self.samples} steps)"
            + (f", ended early: {self.ended}" if self.ended else "")
        )


def stroke_reached(
    fine: Array | Sequence[float], limit: float, t: float, *, stop: bool, engine: str
) -> str | None:
    """``None`` while every fine displacement [m] (three, an array or plain floats) is
    inside the stroke ``limit`` [m] less :data:`STROKE_TOLERANCE`; otherwise why the run
    ends, raised as an :class:`~psm.errors.EngineError` unless ``stop`` (the caller then
    ends the record)."""
    # plain floats: this runs every step
    a, b, c = fine.tolist() if isinstance(fine, np.ndarray) else fine
    excess = max(abs(a), abs(b), abs(c))
    if excess < limit - STROKE_TOLERANCE:
        return None
    why = f"a fine leg reached its stroke end at t = {t:.4f} s"
    if not stop:
        raise StrokeEndError(
            engine,
            f"{why}: the motion grows without bound or beyond the linear range",
            excess,
            limit,
        )
    return why


def check_time_step(dt: float) -> float:
    x = float(dt)
    if not (np.isfinite(x) and x > 0.0):
        raise ParameterError("time step", dt, "must be positive and finite [s]")
    return x


def check_wrench(wrench: ArrayLike) -> Array:
    """A wrench history (N, 6) of finite values [N, N*m], N >= 1."""
    w = np.asarray(wrench, dtype=float)
    if w.ndim != 2 or w.shape[1] != 6 or w.shape[0] < 1:
        raise ParameterError(
            "wrench", w.shape, "expected (samples, 6): force [N] then torque [N*m] per step"
        )
    bad = np.flatnonzero(~np.all(np.isfinite(w), axis=1))
    if bad.size:
        raise ParameterError(f"wrench[{bad[0]}]", w[bad[0]].tolist(), "must be finite")
    return w


def check_fine_forces(forces: ArrayLike, t: float) -> Array:
    """A controller's output as three finite forces [N], else a ParameterError."""
    f = _forces_array(forces, t)
    _finite_forces(f.tolist(), t)
    return f


def fine_force_values(forces: ArrayLike, t: float) -> list[float]:
    """:func:`check_fine_forces` as three plain floats [N] (the per-step path)."""
    values: list[float] = _forces_array(forces, t).tolist()
    return _finite_forces(values, t)


def _finite_forces(values: list[float], t: float) -> list[float]:
    if not all(map(math.isfinite, values)):
        raise ParameterError(
            f"controller output at t = {t:.6g} s", values, "fine forces must be finite [N]"
        )
    return values


def _forces_array(forces: ArrayLike, t: float) -> Array:
    try:
        f = np.asarray(forces, dtype=float)
    except (TypeError, ValueError):
        raise ParameterError(
            f"controller output at t = {t:.6g} s", forces, "expected three numbers [N]"
        ) from None
    if f.shape != (3,):
        raise ParameterError(
            f"controller output at t = {t:.6g} s",
            np.shape(forces),
            "expected shape (3,): one force per fine actuator [N]",
        )
    return f


# --------------------------------------------------------------------------------------
# quaternions (x, y, z, w), as both engines store them


def quat_product(a: ArrayLike, b: ArrayLike) -> Array:
    """Hamilton product ``a b`` of quaternions (..., 4) in (x, y, z, w) order."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    ax, ay, az, aw = np.moveaxis(a, -1, 0)
    bx, by, bz, bw = np.moveaxis(b, -1, 0)
    return np.stack(
        [
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz,
        ],
        axis=-1,
    )


def quat_conjugate(q: ArrayLike) -> Array:
    q = np.asarray(q, dtype=float)
    return np.concatenate([-q[..., :3], q[..., 3:]], axis=-1)


def quat_matrix(q: ArrayLike) -> Array:
    """Rotation matrix (..., 3, 3) of unit quaternions (..., 4)."""
    x, y, z, w = np.moveaxis(np.asarray(q, dtype=float), -1, 0)
    r = np.empty((*x.shape, 3, 3))
    r[..., 0, 0] = 1 - 2 * (y * y + z * z)
    r[..., 0, 1] = 2 * (x * y - z * w)
    r[..., 0, 2] = 2 * (x * z + y * w)
    r[..., 1, 0] = 2 * (x * y + z * w)
    r[..., 1, 1] = 1 - 2 * (x * x + z * z)
    r[..., 1, 2] = 2 * (y * z - x * w)
    r[..., 2, 0] = 2 * (x * z - y * w)
    r[..., 2, 1] = 2 * (y * z + x * w)
    r[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return r


def quat_log(q: ArrayLike) -> Array:
    """Rotation vector [rad] (..., 3) of unit quaternions, angle in [0, pi]; accurate to
    round-off for tiny rotations (``2 atan2(|v|, w) v / |v|``)."""
    q = np.asarray(q, dtype=float)
    q = np.where(q[..., 3:] < 0.0, -q, q)
    v, w = q[..., :3], q[..., 3]
    n = np.linalg.norm(v, axis=-1)
    tiny = n < 1e-300
    scale = np.where(tiny, 2.0, 2.0 * np.arctan2(n, w) / np.where(tiny, 1.0, n))
    return np.asarray(scale[..., None] * v)


@dataclass(frozen=True)
class StartFrame:
    """The state a run starts from, in world coordinates: the base origin ``p0`` [m], the
    base axes ``r0`` (columns: base axes in world), and the orientations (quaternions) of a
    frame fixed to the support module and of one fixed to the platform. Any frame rigidly
    attached to the support module (the platform) gives the same relative rotations."""

    p0: Array
    r0: Array
    q_support0: Array
    q_platform0: Array

    def base_and_platform(
        self, p: Array, q_support: Array, v: Array, w: Array, q_platform: Array
    ) -> tuple[Array, Array, Array]:
        """``(base (N, 6), base_velocity (N, 6), platform (N, 3))`` of the measurement from
        world quantities (N rows): base-origin position ``p``, support-module orientation,
        base-origin velocity ``v``, angular velocity ``w``, platform orientation."""
        rot = quat_log(quat_product(q_support, quat_conjugate(self.q_support0)))
        base = np.hstack([p - self.p0, rot]) @ np.kron(np.eye(2), self.r0)
        velocity = np.hstack([v, w]) @ np.kron(np.eye(2), self.r0)
        plat = quat_log(quat_product(q_platform, quat_conjugate(self.q_platform0))) @ self.r0
        return np.asarray(base), np.asarray(velocity), np.asarray(plat)


def rotate(q: Sequence[float], v: Sequence[float]) -> tuple[float, float, float]:
    """One vector ``v`` rotated by one unit quaternion ``q`` (x, y, z, w), in plain floats
    (the per-step path of a run; :func:`quat_matrix` is the batched one)."""
    x, y, z, w = q
    a, b, c = v
    # t = 2 q_v x v;  v' = v + w t + q_v x t
    tx, ty, tz = 2.0 * (y * c - z * b), 2.0 * (z * a - x * c), 2.0 * (x * b - y * a)
    return (
        a + w * tx + (y * tz - z * ty),
        b + w * ty + (z * tx - x * tz),
        c + w * tz + (x * ty - y * tx),
    )


def _log_relative(q: Sequence[float], q0: Sequence[float]) -> tuple[float, float, float]:
    """Rotation vector of ``q q0^-1`` in plain floats (as :func:`quat_log`)."""
    ax, ay, az, aw = q
    bx, by, bz, bw = -q0[0], -q0[1], -q0[2], q0[3]
    x = aw * bx + ax * bw + ay * bz - az * by
    y = aw * by - ax * bz + ay * bw + az * bx
    z = aw * bz + ax * by - ay * bx + az * bw
    w = aw * bw - ax * bx - ay * by - az * bz
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    n = math.sqrt(x * x + y * y + z * z)
    s = 2.0 if n < 1e-300 else 2.0 * math.atan2(n, w) / n
    return s * x, s * y, s * z


class StepSensor:
    """The measurement of one step in plain floats, from the same world quantities as
    :meth:`StartFrame.base_and_platform` (which it equals to round-off): the path a
    controlled run takes every step, where numpy's per-call overhead would dominate.

    Every step needs the velocity (the acceleration is its change); the pose and the
    platform rotation are computed only when the controller reads them (:meth:`step`)."""

    def __init__(self, start: StartFrame, v_start: Array, dt: float) -> None:
        self.start = start
        self.p0 = tuple(float(x) for x in start.p0)
        self.rt = tuple(tuple(float(x) for x in col) for col in start.r0.T)
        self.qs0 = tuple(float(x) for x in start.q_support0)
        self.qp0 = tuple(float(x) for x in start.q_platform0)
        self.v_prev = [float(x) for x in v_start]
        self.dt = dt

    def _axes(self, v: Sequence[float]) -> list[float]:
        (a, b, c), (d, e, f), (g, h, i) = self.rt
        return [a * v[0] + b * v[1] + c * v[2], d * v[0] + e * v[1] + f * v[2],
                g * v[0] + h * v[1] + i * v[2]]  # fmt: skip

    def velocity(self, v: Sequence[float], w: Sequence[float]) -> list[float]:
        """``base_velocity`` (6) from the world base-origin velocity ``v`` [m/s] and angular
        velocity ``w`` [rad/s]."""
        return self._axes(v) + self._axes(w)

    def relative(
        self, p: Sequence[float], q_support: Sequence[float], q_platform: Sequence[float]
    ) -> tuple[list[float], list[float]]:
        """``(base (6), platform (3))`` from the world base-origin position ``p`` [m] and the
        support-module and platform orientations."""
        dp = (p[0] - self.p0[0], p[1] - self.p0[1], p[2] - self.p0[2])
        base = self._axes(dp) + self._axes(_log_relative(q_support, self.qs0))
        return base, self._axes(_log_relative(q_platform, self.qp0))

    def step(self, t: float, velocity: list[float], source: Pose, state: Any) -> Measurement:
        """The measurement at ``t`` from its :meth:`velocity`; the acceleration is the
        velocity change since the previous call over ``dt``; the rest comes from
        ``source`` and the engine's ``state`` when read."""
        dt = self.dt
        acc = [(x - y) / dt for x, y in zip(velocity, self.v_prev, strict=True)]
        self.v_prev = velocity
        return Measurement.of_step(t, velocity, acc, (self, source, state))

    def measure(
        self,
        t: float,
        p: Sequence[float],
        q_support: Sequence[float],
        v: Sequence[float],
        w: Sequence[float],
        q_platform: Sequence[float],
        fine: Array | Sequence[float],
        fine_velocity: Array | Sequence[float] | None = None,
    ) -> Measurement:
        """The measurement at ``t`` from world quantities as in
        :meth:`StartFrame.base_and_platform` (:meth:`step` with them as its state)."""
        state = (p, q_support, q_platform, fine, fine_velocity)
        return self.step(t, self.velocity(v, w), _GIVEN, state)


class _Given:
    """The :class:`Pose` of a state that is the world quantities themselves."""

    def pose(self, state: Any) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        return state[0], state[1], state[2]

    def fine(self, state: Any) -> Array:
        return np.asarray(state[3], dtype=float)

    def fine_velocity(self, state: Any) -> Array:
        if state[4] is None:
            raise ParameterError("measurement", "fine_velocity", "not measured here")
        return np.asarray(state[4], dtype=float)


_GIVEN = _Given()


def acceleration(velocity: Array, v_start: Array, dt: float) -> Array:
    """Velocity differences over each step divided by ``dt`` (N, 6), the first from the
    starting velocity ``v_start``."""
    return np.asarray(np.diff(np.vstack([v_start[None, :], velocity]), axis=0) / dt)
