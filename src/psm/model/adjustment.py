"""Large-scale pointing adjustment (paper Sec. 2.3, Algorithm 1).

Conventions: docs/conventions.md, section "Large-scale adjustment".

Only the target orientation ``phi`` is given. The fine legs are treated as immobile:
the platform origin ``t`` solves the three equations ``d_f,i(t, phi) = 0`` (Eq. 17), and
the coarse displacements then follow from Eq. 16. The Jacobian of ``d_f`` with respect to
``t`` is ``N_f`` (the fine rows of the direction block of Eq. 6), so two solvers are
offered:

- ``"gradient"``, the paper's method: descent on ``1/2 |d_f|^2``,
  ``t <- t - mu N_f^T d_f``, until ``max |d_f,i| < eps``;
- ``"newton"``: ``t <- t - N_f^-1 d_f``, quadratic, a few steps.

With ``eps`` the paper's 1e-6 m, the fine legs are left up to 1 um from zero; an engine
that holds them at exactly zero then reaches an orientation off the target by about
``|J_theta_f| eps``. Newton run to round-off leaves nothing.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.errors import ConvergenceError, FineStrokeError, ParameterError
from psm.model.kinematics import COARSE, FINE, Geometry, check_strokes, displacements, jacobians
from psm.model.rotations import rotation_base_from_platform
from psm.paper import ADJUSTMENT_EPS

Array = NDArray[np.float64]
Method = Literal["newton", "gradient"]

#: Newton's default: the residual of a 0.3 m leg length can go no lower than ~1e-16 m.
NEWTON_EPS = 1e-14
DEFAULT_MAX_ITER = {"newton": 50, "gradient": 100_000}
#: Largest admissible target angle [rad]: half a turn.
MAX_ANGLE = np.pi


@dataclass(frozen=True)
class Adjustment:
    """The result of one adjustment: platform origin ``t`` [m] in B, the six actuator
    displacements [m] (fine ones are the residual left by the solver), iterations and
    wall time [s] of the solve."""

    rpy: Array  # target [rad]
    t: Array  # [m]
    displacements: Array  # (6,) [m]
    iterations: int
    method: Method
    eps: float
    seconds: float

    @property
    def coarse(self) -> Array:
        """Coarse displacements d_c [m] to command."""
        return self.displacements[COARSE]

    @property
    def fine_residual(self) -> float:
        """Largest fine displacement left [m]."""
        return float(np.max(np.abs(self.displacements[FINE])))


def default_step(g: Geometry, r: Array | None = None, t: Array | None = None) -> float:
    """Gradient step ``mu = 2 / (lambda_min + lambda_max)`` of ``N_f^T N_f`` where the
    descent starts: platform rotation ``r`` (default home) at origin ``t`` (default
    home) [-].

    ``N_f^T N_f`` is the Hessian of ``1/2 |d_f|^2`` in ``t``; this step minimizes the
    contraction factor ``(kappa - 1) / (kappa + 1)`` of steepest descent on it. Any fixed
    step below ``2 / lambda_max`` converges; the paper states none. The Hessian turns with
    the target orientation (the fine legs' directions do): a step taken at home can exceed
    ``2 / lambda_max`` at a target far from it and diverge (a generated design's yaw of
    16 deg raised lambda_max by 10 %), so :func:`adjust` takes it at the target.
    """
    r = np.eye(3) if r is None else r
    t = g.home_translation if t is None else t
    n_f = jacobians(g, t, r)[0][FINE, :3]
    lam = np.linalg.eigvalsh(n_f.T @ n_f)
    return float(2.0 / (lam[0] + lam[-1]))


def _fine_residual(g: Geometry, t: Array, r: Array) -> Array:
    return displacements(g, t, r)[FINE]


def check_orientation(rpy: ArrayLike) -> Array:
    """``rpy`` as a float array (roll, pitch, yaw) [rad], refused with a
    :class:`~psm.errors.ParameterError` unless it has three finite angles within
    +-:data:`MAX_ANGLE` (an angle beyond half a turn names the same orientation twice)."""
    a = np.asarray(rpy, dtype=float)
    if a.shape != (3,):
        raise ParameterError("rpy", a.tolist(), "expected three angles (roll, pitch, yaw) [rad]")
    for name, x in zip(("roll", "pitch", "yaw"), a, strict=True):
        if not np.isfinite(x):
            raise ParameterError(name, float(x), "an angle must be a finite number")
        if abs(x) > MAX_ANGLE:
            raise ParameterError(
                name,
                f"{np.degrees(x):.6g} deg",
                f"beyond the limit +-{np.degrees(MAX_ANGLE):g} deg",
            )
    return a


def adjust(
    g: Geometry,
    rpy: ArrayLike,
    *,
    method: Method = "newton",
    eps: float | None = None,
    mu: float | None = None,
    max_iter: int | None = None,
    t0: ArrayLike | None = None,
    check: bool = True,
) -> Adjustment:
    """Coarse displacements that point the platform at ``rpy`` [rad], fine legs at zero.

    ``eps`` [m] is the stopping bound on ``max |d_f,i|`` (default 1e-14 m for Newton, the
    paper's 1e-6 m for the gradient method); ``mu`` the fixed gradient step [-] (default
    :func:`default_step`). With ``check`` the result is refused when a coarse leg leaves its stroke
    (:class:`~psm.errors.WorkspaceError`, naming the leg and the excess) and ``eps`` must
    be inside the fine stroke (:class:`~psm.errors.FineStrokeError`).
    """
    rpy = check_orientation(rpy)
    if method not in ("newton", "gradient"):
        raise ParameterError("method", method, "expected 'newton' or 'gradient'")
    if eps is None:
        eps = NEWTON_EPS if method == "newton" else ADJUSTMENT_EPS
    if not (np.isfinite(eps) and eps > 0.0):
        raise ParameterError("eps", eps, "the stopping bound must be positive and finite [m]")
    fine_limit = min(-g.fine_stroke[0], g.fine_stroke[1])
    if check and eps >= fine_limit:
        raise FineStrokeError(
            "fine",
            4,
            eps,
            fine_limit,
            "the adjustment tolerance eps (fine legs may be left this far from zero)",
        )
    if max_iter is None:
        max_iter = DEFAULT_MAX_ITER[method]
    r = rotation_base_from_platform(rpy)
    t = np.array(g.home_translation if t0 is None else t0, dtype=float)
    step = 0.0 if method == "newton" else default_step(g, r, t) if mu is None else mu
    start = time.perf_counter()
    err = _fine_residual(g, t, r)
    it = 0
    while np.max(np.abs(err)) >= eps:
        if it >= max_iter:
            raise ConvergenceError(f"adjustment ({method})", float(np.max(np.abs(err))), eps, it)
        n_f = jacobians(g, t, r)[0][FINE, :3]
        if method == "newton":
            t = t - np.linalg.solve(n_f, err)
        else:
            t = t - step * (n_f.T @ err)
        err = _fine_residual(g, t, r)
        it += 1
    seconds = time.perf_counter() - start
    d = displacements(g, t, r)
    target = "rpy = (" + ", ".join(f"{np.degrees(a):.4f}" for a in rpy) + ") deg"
    if check:
        check_strokes(g, d, target)
    return Adjustment(
        rpy=rpy, t=t, displacements=d, iterations=it, method=method, eps=eps, seconds=seconds
    )


def adjust_path(g: Geometry, rpy_path: ArrayLike, **kwargs: object) -> list[Adjustment]:
    """Adjust every orientation of a path [rad], shape (N, 3), each solve warm-started
    from the previous one (the way a pointing command sequence is executed)."""
    out: list[Adjustment] = []
    t0: Array | None = None
    for rpy in np.asarray(rpy_path, dtype=float):
        a = adjust(g, rpy, t0=t0, **kwargs)  # type: ignore[arg-type]
        out.append(a)
        t0 = a.t
    return out
