"""Angular workspace: the coarse joint-space boundary traversed with the fine legs at zero.

Paper Sec. 4.1 and Table 1: the coarse actuators traverse the boundary of their joint
space (the box ``[d_min, d_max]^3``) in 2 mm steps, the fine legs held at zero, and the
platform orientations reached span the workspace. Each orientation comes from forward
kinematics of the six lengths (:func:`psm.model.kinematics.forward_kinematics`), solved for all
boundary points at once. Away from singularities the forward map is a local
diffeomorphism, so the extreme roll, pitch and yaw over the whole box lie on the image of
its boundary: traversing the boundary is enough.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from psm.errors import ParameterError
from psm.model.kinematics import Geometry, Pose, forward_kinematics
from psm.paper import WORKSPACE_STEP

Array = NDArray[np.float64]

AXES = ("roll", "pitch", "yaw")

#: Most boundary points a traversal takes [-]: forward kinematics of the whole boundary at
#: once holds about 2.4 kB per point at its peak and takes about 0.1 ms per point
#: (measured on the reference: 114 MB resident at 1,178 points, 394 MB and 16 s at
#: 117,602), so this bounds a traversal near 1.2 GB and a minute (497,666 points: 1.25 GB,
#: 57 s). The paper's 2 mm step on the reference stroke takes 1,178.
MAX_BOUNDARY_POINTS = 500_000


def _samples_count(stroke: tuple[float, float], step: float) -> int:
    """Samples from end to end at spacing <= ``step`` (the ends at least)."""
    lo, hi = stroke
    return max(int(np.ceil((hi - lo) / step - 1e-9)), 1) + 1


def boundary_point_count(samples: int) -> int:
    """Points on the boundary of a cube grid of ``samples`` per edge: ``n^3 - (n - 2)^3``."""
    return samples**3 - max(samples - 2, 0) ** 3


def check_step(stroke: tuple[float, float], step: float) -> None:
    """``step`` [m] is a positive, finite length that gives at most
    :data:`MAX_BOUNDARY_POINTS` boundary points on ``stroke``; the refusal states the
    finest step allowed [mm]."""
    if not (np.isfinite(step) and step > 0.0):
        raise ParameterError("step", step, "must be a positive, finite length")
    count = boundary_point_count(_samples_count(stroke, step))
    if count > MAX_BOUNDARY_POINTS:
        length = stroke[1] - stroke[0]
        n = 2
        while boundary_point_count(n + 1) <= MAX_BOUNDARY_POINTS:
            n += 1
        finest_mm = length / (n - 1) * 1e3
        shown = float(f"{finest_mm * (1 + 1e-6):.6g}")  # rounded up: it still fits
        raise ParameterError(
            "step",
            step,
            f"gives {count:,} boundary points over the {length * 1e3:g} mm coarse stroke, "
            f"more than the {MAX_BOUNDARY_POINTS:,} a traversal may take (memory and time "
            f"of the forward kinematics); the finest step is {shown:g} mm",
        )


def stroke_samples(stroke: tuple[float, float], step: float) -> Array:
    """Points from one stroke end to the other, both ends included, spacing <= ``step``."""
    lo, hi = stroke
    if not (np.isfinite(step) and step > 0.0):
        raise ParameterError("step", step, "must be a positive, finite length")
    return np.linspace(lo, hi, _samples_count(stroke, step))


def coarse_boundary_grid(stroke: tuple[float, float], step: float = WORKSPACE_STEP) -> Array:
    """Coarse displacements [m] on the boundary of ``[lo, hi]^3``, shape (N, 3).

    The six faces of the box sampled on the same grid, each point once, in the order of
    the full grid (first coordinate slowest); built slice by slice, never the whole cube.
    """
    check_step(stroke, step)
    s = stroke_samples(stroke, step)
    plane = np.stack(np.meshgrid(s, s, indexing="ij"), axis=-1).reshape(-1, 2)
    ring = plane[np.any((plane == s[0]) | (plane == s[-1]), axis=1)]
    slices = [
        np.column_stack([np.full(len(sel), x), sel])
        for i, x in enumerate(s)
        for sel in [plane if i in (0, len(s) - 1) else ring]
    ]
    return np.concatenate(slices)


@dataclass(frozen=True)
class WorkspaceResult:
    coarse: Array  # (N, 3) coarse displacements [m]
    pose: Pose  # (N,) platform poses
    rpy: Array  # (N, 3) [rad]
    fk_iterations: int
    fk_residual: float  # [m]

    def limits_deg(self) -> dict[str, tuple[float, float]]:
        """(min, max) of roll, pitch and yaw [deg]."""
        deg = np.degrees(self.rpy)
        return {ax: (float(deg[:, k].min()), float(deg[:, k].max())) for k, ax in enumerate(AXES)}

    def extreme_indices(self) -> dict[str, tuple[int, int]]:
        """Index of the boundary point reaching the (min, max) of each angle."""
        return {
            ax: (int(np.argmin(self.rpy[:, k])), int(np.argmax(self.rpy[:, k])))
            for k, ax in enumerate(AXES)
        }


def traverse_workspace(g: Geometry, step: float = WORKSPACE_STEP) -> WorkspaceResult:
    """Forward kinematics over the coarse joint-space boundary, fine legs at zero."""
    coarse = coarse_boundary_grid(g.coarse_stroke, step)
    d = np.concatenate([coarse, np.zeros_like(coarse)], axis=1)
    fk = forward_kinematics(g, d)
    return WorkspaceResult(
        coarse=coarse,
        pose=fk.pose,
        rpy=fk.pose.rpy,
        fk_iterations=fk.iterations,
        fk_residual=fk.residual,
    )
