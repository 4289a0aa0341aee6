"""Test trajectories of the adjustment algorithm (paper Sec. 4.1, Fig. 7).

Closed quadrilaterals in the roll-pitch, pitch-yaw and yaw-roll planes (the third angle
zero), "to enclose as many areas as possible", and a seeded random walk. The paper gives
no numbers; here each quadrilateral has its four vertices on the two axes of its plane, at
a fixed fraction of the reachable extent along each half-axis (found by bisection on the
adjustment's stroke check), and every point of the path is checked to be reachable.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from psm.errors import ParameterError, StrokeError
from psm.model.adjustment import adjust
from psm.model.kinematics import Geometry

Array = NDArray[np.float64]

PLANES = {"roll-pitch": (0, 1), "pitch-yaw": (1, 2), "yaw-roll": (2, 0)}
#: Vertices at this fraction of the reachable half-axis extent [-].
VERTEX_FRACTION = 0.9


@dataclass(frozen=True)
class Trajectory:
    name: str
    rpy: Array  # (N, 3) [rad]


def reachable(g: Geometry, rpy: Array) -> bool:
    """True if the adjustment of ``rpy`` [rad] keeps every coarse leg inside its stroke."""
    try:
        adjust(g, rpy)
    except StrokeError:
        return False
    return True


def reachable_extent(
    g: Geometry, direction: Array, *, upper: float = np.radians(45.0), tol: float = np.radians(1e-4)
) -> float:
    """Largest ``s`` [rad] with ``s * direction`` reachable, by bisection."""
    lo, hi = 0.0, upper
    if reachable(g, hi * direction):
        return hi
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if reachable(g, mid * direction):
            lo = mid
        else:
            hi = mid
    return lo


def quadrilateral(
    g: Geometry, plane: str, points_per_edge: int = 10, fraction: float = VERTEX_FRACTION
) -> Trajectory:
    """Closed quadrilateral in ``plane`` through four vertices on its axes [rad]."""
    a, b = PLANES[plane]
    vertices = []
    for axis, sign in ((a, 1.0), (b, 1.0), (a, -1.0), (b, -1.0)):
        e = np.zeros(3)
        e[axis] = sign
        vertices.append(fraction * reachable_extent(g, e) * e)
    vertices.append(vertices[0])
    s = np.linspace(0.0, 1.0, points_per_edge, endpoint=False)
    path = np.concatenate([v0 + s[:, None] * (v1 - v0) for v0, v1 in itertools.pairwise(vertices)])
    path = np.vstack([path, vertices[0]])
    for p in path:  # a non-convex workspace could cut an edge: refuse, naming the leg
        adjust(g, p)
    return Trajectory(plane, path)


def random_walk(
    g: Geometry, steps: int = 60, step: float = np.radians(1.5), seed: int = 20230208
) -> Trajectory:
    """Seeded random walk from home: each step ``step`` [rad] in a uniformly random
    direction of (roll, pitch, yaw), redrawn until the new point is reachable."""
    rng = np.random.default_rng(seed)
    path = [np.zeros(3)]
    for _ in range(steps):
        for _attempt in range(1000):
            direction = rng.normal(size=3)
            candidate = path[-1] + step * direction / np.linalg.norm(direction)
            if reachable(g, candidate):
                path.append(candidate)
                break
        else:
            raise ParameterError(
                "random walk from (roll, pitch, yaw) [deg]",
                np.round(np.degrees(path[-1]), 4).tolist(),
                f"no reachable point {np.degrees(step):g} deg away in 1000 draws: the "
                "workspace there is narrower than the walk's step",
            )
    return Trajectory("random walk", np.array(path))


def paper_trajectories(
    g: Geometry, *, quick: bool = False, seed: int = 20230208
) -> list[Trajectory]:
    """The paper's four test paths: three quadrilaterals and a random walk."""
    per_edge = 3 if quick else 10
    steps = 12 if quick else 60
    paths = [quadrilateral(g, plane, per_edge) for plane in PLANES]
    paths.append(random_walk(g, steps=steps, seed=seed))
    return paths
