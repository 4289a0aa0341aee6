"""Kinematics of the 6-UPS: inverse kinematics, Jacobians, partitions, forward kinematics.

Paper Sec. 2.2, Eq. 1-13 (docs/conventions.md, section "Kinematics"). Leg i joins the
U-joint centre ``r_b,i`` (base frame B) to the S-joint centre ``r_p,i`` (platform frame
P). With ``t`` the platform origin in B and ``R`` the rotation from P to B
(:mod:`psm.model.rotations`):

    l_i = t + R r_p,i - r_b,i,     d_i = |l_i| - l_0,i,     n_i = l_i / |l_i|   (Eq. 2, 16)

Small motions are twists in B: ``delta q = (delta t, delta theta)``, the rotation
increment acting as ``R <- exp([delta theta]x) R``. To first order (Eq. 3)

    delta d = J_lp delta q_p - J_lb delta q_b,
    J_lp rows [n_i^T, (rho_i x n_i)^T], rho_i = R r_p,i;  J_lb rows [n_i^T, (r_b,i x n_i)^T].

Here ``delta q_b`` is the base twist about the base origin and ``delta q_p`` the platform
twist about the platform origin, both expressed in B; ``J_pb = J_lp^-1 J_lb`` moves the
platform rigidly with the base when the legs are locked (``J_pb = [[E, -[t]x], [0, E]]``,
so ``J_theta_b = [0, E]``, the frame-free form of Eq. 39). Legs are ordered coarse 1-3, fine
4-6, so ``J_lp = [[N_c, M_pc], [N_f, M_pf]]`` (Eq. 6).

Everything takes stacked poses: ``t`` of shape (..., 3), ``R`` of shape (..., 3, 3).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.design import Design
from psm.errors import ConvergenceError, FineStrokeError, SingularConfigurationError, WorkspaceError
from psm.model.rotations import exp_so3, rotation_base_from_platform, rpy_from_rotation

Array = NDArray[np.float64]

COARSE = slice(0, 3)
FINE = slice(3, 6)

#: Above this condition number (of the homogenized J_lp) a pose counts as singular [-].
SINGULAR_CONDITION = 1e8
#: Default tolerance of forward kinematics on the leg-length residual [m]: a few hundred
#: times the round-off of a 0.3 m length (6e-17 m).
FK_TOLERANCE = 1e-13


@dataclass(frozen=True)
class Geometry:
    """What kinematics needs of a design: joint points [m], nominal lengths [m], strokes [m]."""

    base_points: Array  # (6, 3) r_b,i in B
    platform_points: Array  # (6, 3) r_p,i in P
    nominal_lengths: Array  # (6,) l_0,i
    home_translation: Array  # (3,) t at home
    coarse_stroke: tuple[float, float]
    fine_stroke: tuple[float, float]

    @classmethod
    def from_design(cls, design: Design) -> Geometry:
        return cls(
            base_points=design.base_points,
            platform_points=design.platform_points,
            nominal_lengths=design.nominal_lengths,
            home_translation=design.home_translation,
            coarse_stroke=design.actuators.coarse_stroke,
            fine_stroke=design.actuators.fine_stroke,
        )

    @property
    def characteristic_length(self) -> float:
        """RMS platform joint radius [m]: turns the rotation columns of J_lp into lengths
        so that its condition number does not depend on the unit of length."""
        return float(np.sqrt(np.mean(np.sum(self.platform_points**2, axis=1))))


def _cross(a: Array, b: Array) -> Array:
    """Cross product over the last axis (numpy's ``cross`` is several times slower on the
    small stacks used here)."""
    return np.stack(
        [
            a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
            a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
            a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0],
        ],
        axis=-1,
    )


def leg_vectors(g: Geometry, t: ArrayLike, r: ArrayLike) -> Array:
    """``l_i = t + R r_p,i - r_b,i`` in B [m], shape (..., 6, 3)."""
    t = np.asarray(t, dtype=float)
    r = np.asarray(r, dtype=float)
    rho = np.einsum("...jk,ik->...ij", r, g.platform_points)
    return np.asarray(t[..., None, :] + rho - g.base_points)


def displacements(g: Geometry, t: ArrayLike, r: ArrayLike) -> Array:
    """Actuator displacements ``d_i = |l_i| - l_0,i`` [m] (Eq. 2 / 16), shape (..., 6)."""
    return np.asarray(np.linalg.norm(leg_vectors(g, t, r), axis=-1) - g.nominal_lengths)


def inverse_kinematics(g: Geometry, t: ArrayLike, rpy: ArrayLike) -> Array:
    """Displacements [m] of the six actuators for platform origin ``t`` [m] and
    orientation ``rpy`` [rad] (Eq. 16); no stroke check (see :func:`check_strokes`)."""
    return displacements(g, t, rotation_base_from_platform(rpy))


def jacobians(g: Geometry, t: ArrayLike, r: ArrayLike) -> tuple[Array, Array]:
    """``(J_lp, J_lb)`` [-, m] of Eq. 3, 6 and 7, each of shape (..., 6, 6)."""
    r = np.asarray(r, dtype=float)
    legs = leg_vectors(g, t, r)
    n = legs / np.linalg.norm(legs, axis=-1, keepdims=True)
    rho = np.einsum("...jk,ik->...ij", r, g.platform_points)
    j_lp = np.concatenate([n, _cross(rho, n)], axis=-1)
    j_lb = np.concatenate([n, _cross(np.broadcast_to(g.base_points, n.shape), n)], axis=-1)
    return j_lp, j_lb


@dataclass(frozen=True)
class Partition:
    """The blocks of Eq. 6-13 at one pose (or a stack of poses).

    ``J_lp = [[N_c, M_pc], [N_f, M_pf]]``; ``J_lp^-1 = [[J_tc, J_tf], [J_theta_c,
    J_theta_f]]``; ``J_pf = [J_tf; J_theta_f]``, ``J_pb = J_lp^-1 J_lb = [J_tb; J_theta_b]``;
    ``S_f = M_pf - N_f N_c^-1 M_pc`` and ``S_c = M_pc - N_c N_f^-1 M_pf`` the Schur
    complements of Eq. 12-13.
    """

    j_lp: Array
    j_lb: Array
    j_lp_inv: Array

    @property
    def n_c(self) -> Array:
        return self.j_lp[..., COARSE, :3]

    @property
    def m_pc(self) -> Array:
        return self.j_lp[..., COARSE, 3:]

    @property
    def n_f(self) -> Array:
        return self.j_lp[..., FINE, :3]

    @property
    def m_pf(self) -> Array:
        return self.j_lp[..., FINE, 3:]

    @property
    def j_tc(self) -> Array:
        return self.j_lp_inv[..., :3, COARSE]

    @property
    def j_tf(self) -> Array:
        return self.j_lp_inv[..., :3, FINE]

    @property
    def j_theta_c(self) -> Array:
        """Platform rotation per coarse displacement [rad/m] (Eq. 9, 11)."""
        return self.j_lp_inv[..., 3:, COARSE]

    @property
    def j_theta_f(self) -> Array:
        """Platform rotation per fine displacement [rad/m] (Eq. 9, 11, 13)."""
        return self.j_lp_inv[..., 3:, FINE]

    @property
    def j_pf(self) -> Array:
        """Platform twist per fine displacement, coarse locked: ``[J_tf; J_theta_f]``."""
        return self.j_lp_inv[..., :, FINE]

    @property
    def j_pc(self) -> Array:
        return self.j_lp_inv[..., :, COARSE]

    @property
    def j_pb(self) -> Array:
        """Platform twist per base twist with every leg locked (Eq. 10)."""
        return np.asarray(self.j_lp_inv @ self.j_lb)

    @property
    def schur_fine(self) -> Array:
        """``S_f = M_pf - N_f N_c^-1 M_pc`` (Eq. 12-13): ``J_theta_f = S_f^-1``."""
        return np.asarray(self.m_pf - self.n_f @ np.linalg.solve(self.n_c, self.m_pc))

    @property
    def schur_coarse(self) -> Array:
        """``S_c = M_pc - N_c N_f^-1 M_pf``: ``J_theta_c = S_c^-1`` when N_f is invertible."""
        return np.asarray(self.m_pc - self.n_c @ np.linalg.solve(self.n_f, self.m_pf))


def partition(g: Geometry, t: ArrayLike, r: ArrayLike, *, check: bool = True) -> Partition:
    """Jacobians and their blocks at a pose; refuses a singular pose when ``check``."""
    j_lp, j_lb = jacobians(g, t, r)
    if check:
        cond = homogenized_condition(g, j_lp)
        worst = float(np.max(cond))
        if not np.isfinite(worst) or worst > SINGULAR_CONDITION:
            raise SingularConfigurationError("J_lp", worst, SINGULAR_CONDITION)
    return Partition(j_lp=j_lp, j_lb=j_lb, j_lp_inv=np.asarray(np.linalg.inv(j_lp), dtype=float))


def homogenized_condition(g: Geometry, j_lp: ArrayLike) -> Array:
    """2-norm condition number of ``J_lp diag(E, E / L)``, L the characteristic length."""
    scale = np.array([1.0, 1.0, 1.0, *([1.0 / g.characteristic_length] * 3)])
    return np.asarray(np.linalg.cond(np.asarray(j_lp) * scale))


@dataclass(frozen=True)
class Conditioning:
    """Condition numbers [-] at a stack of poses: homogenized ``J_lp``, ``J_theta_f`` and
    ``J_theta_c`` (both 3x3 in rad/m, so unit-free condition numbers)."""

    j_lp: Array
    j_theta_f: Array
    j_theta_c: Array


def conditioning(g: Geometry, t: ArrayLike, r: ArrayLike) -> Conditioning:
    p = partition(g, t, r, check=False)
    return Conditioning(
        j_lp=homogenized_condition(g, p.j_lp),
        j_theta_f=np.asarray(np.linalg.cond(p.j_theta_f)),
        j_theta_c=np.asarray(np.linalg.cond(p.j_theta_c)),
    )


@dataclass(frozen=True)
class Pose:
    """Platform poses in B: origin ``t`` [m] (..., 3) and rotation ``r`` P->B (..., 3, 3)."""

    t: Array
    r: Array

    @property
    def rpy(self) -> Array:
        """Roll, pitch, yaw [rad] (:mod:`psm.model.rotations` convention)."""
        return rpy_from_rotation(self.r)


@dataclass(frozen=True)
class ForwardResult:
    pose: Pose
    iterations: int
    residual: float  # largest leg-length residual [m]


def forward_kinematics(
    g: Geometry,
    d: ArrayLike,
    guess: Pose | None = None,
    *,
    tol: float = FK_TOLERANCE,
    max_iter: int = 30,
) -> ForwardResult:
    """Platform pose from the six displacements ``d`` [m], shape (..., 6), by Newton.

    Solves ``|l_i(t, R)| = l_0,i + d_i`` with the update ``J_lp delta q = -residual``,
    ``t += delta t``, ``R <- exp([delta theta]x) R``; converges quadratically from the home
    pose anywhere in the workspace of a non-singular design. Raises
    :class:`ConvergenceError` if the residual stays above ``tol`` [m] and
    :class:`SingularConfigurationError` if a Newton step meets a singular ``J_lp``.
    """
    d = np.asarray(d, dtype=float)
    batch = d.shape[:-1]
    if guess is None:
        t = np.broadcast_to(g.home_translation, (*batch, 3)).copy()
        r = np.broadcast_to(np.eye(3), (*batch, 3, 3)).copy()
    else:
        t = np.broadcast_to(guess.t, (*batch, 3)).copy()
        r = np.broadcast_to(guess.r, (*batch, 3, 3)).copy()
    target = g.nominal_lengths + d
    residual = np.inf
    for it in range(max_iter + 1):
        legs = leg_vectors(g, t, r)
        err = np.linalg.norm(legs, axis=-1) - target
        residual = float(np.max(np.abs(err))) if err.size else 0.0
        if residual <= tol:
            return ForwardResult(Pose(t, r), it, residual)
        if it == max_iter:
            break
        j_lp, _ = jacobians(g, t, r)
        cond = homogenized_condition(g, j_lp)
        if not np.all(cond < SINGULAR_CONDITION):
            raise SingularConfigurationError(
                "J_lp (forward kinematics)", float(np.max(cond)), SINGULAR_CONDITION
            )
        step = -np.linalg.solve(j_lp, err[..., None])[..., 0]
        t = t + step[..., :3]
        r = exp_so3(step[..., 3:]) @ r
    raise ConvergenceError("forward kinematics (Newton)", residual, tol, max_iter)


def check_strokes(g: Geometry, d: ArrayLike, target: str = "") -> None:
    """Refuse displacements [m] outside the strokes, naming the leg and the excess.

    Coarse legs out of stroke raise :class:`WorkspaceError` (the target lies outside the
    workspace), fine legs :class:`FineStrokeError`. ``d`` has shape (6,).
    """
    d = np.asarray(d, dtype=float)
    lo_c, hi_c = g.coarse_stroke
    lo_f, hi_f = g.fine_stroke
    worst: tuple[float, int, float] | None = None
    for i in range(3):
        for limit, over in ((lo_c, lo_c - d[i]), (hi_c, d[i] - hi_c)):
            if over > 0 and (worst is None or over > worst[0]):
                worst = (over, i, limit)
    if worst is not None:
        _, i, limit = worst
        raise WorkspaceError("coarse", i + 1, float(d[i]), limit, target)
    for i in range(3, 6):
        if d[i] < lo_f:
            raise FineStrokeError("fine", i + 1, float(d[i]), lo_f, target)
        if d[i] > hi_f:
            raise FineStrokeError("fine", i + 1, float(d[i]), hi_f, target)
