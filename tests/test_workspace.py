"""Workspace traversal and test trajectories."""

from __future__ import annotations

import numpy as np
import pytest

from psm.errors import ParameterError, StrokeError
from psm.model.adjustment import adjust
from psm.model.trajectories import PLANES, paper_trajectories, quadrilateral, random_walk
from psm.model.workspace import coarse_boundary_grid, stroke_samples, traverse_workspace


def test_boundary_grid_covers_the_faces_once():
    stroke = (-0.012, 0.016)
    s = stroke_samples(stroke, 2e-3)
    assert s[0] == stroke[0] and s[-1] == stroke[1]
    assert np.max(np.diff(s)) <= 2e-3 + 1e-15
    grid = coarse_boundary_grid(stroke)
    n = len(s)
    assert len(grid) == n**3 - (n - 2) ** 3
    assert len(np.unique(grid, axis=0)) == len(grid)
    on_face = np.any((grid == stroke[0]) | (grid == stroke[1]), axis=1)
    assert on_face.all()
    with pytest.raises(ValueError, match="step"):
        stroke_samples(stroke, 0.0)


def test_traversal_limits_and_interior(geometry):
    ws = traverse_workspace(geometry)
    assert ws.fk_residual < 1e-13
    limits = ws.limits_deg()
    for ax in ("roll", "pitch", "yaw"):
        lo, hi = limits[ax]
        assert lo < 0.0 < hi
    # the extremes of the whole box lie on its boundary: an interior grid point never
    # exceeds them (local diffeomorphism away from singularities)
    s = stroke_samples(geometry.coarse_stroke, 4e-3)[1:-1]
    inner = np.stack(np.meshgrid(s, s, s, indexing="ij"), -1).reshape(-1, 3)
    from psm.model.kinematics import forward_kinematics

    rpy = np.degrees(
        forward_kinematics(geometry, np.hstack([inner, np.zeros_like(inner)])).pose.rpy
    )
    for k, ax in enumerate(("roll", "pitch", "yaw")):
        assert rpy[:, k].min() > limits[ax][0]
        assert rpy[:, k].max() < limits[ax][1]


def test_quadrilaterals_are_closed_and_planar(geometry):
    for plane, (a, b) in PLANES.items():
        q = quadrilateral(geometry, plane, points_per_edge=4)
        np.testing.assert_array_equal(q.rpy[0], q.rpy[-1])
        third = 3 - a - b
        np.testing.assert_array_equal(q.rpy[:, third], 0.0)
        for p in q.rpy:
            adjust(geometry, p)  # every point reachable


def test_random_walk_is_seeded(geometry):
    w1 = random_walk(geometry, steps=10, seed=7)
    w2 = random_walk(geometry, steps=10, seed=7)
    w3 = random_walk(geometry, steps=10, seed=8)
    np.testing.assert_array_equal(w1.rpy, w2.rpy)
    assert not np.array_equal(w1.rpy, w3.rpy)
    np.testing.assert_allclose(
        np.linalg.norm(np.diff(w1.rpy, axis=0), axis=1), np.radians(1.5), rtol=1e-12
    )


def test_paper_trajectories(geometry):
    """Three quadrilaterals and a walk, each vertex 0.9 of the reachable half-axis: a bit
    further out along that axis the target leaves the workspace."""
    paths = paper_trajectories(geometry, quick=True)
    assert [p.name for p in paths] == [*PLANES, "random walk"]
    for p in paths[:3]:
        corner = p.rpy[0]  # the first vertex: +fraction of the extent on the first axis
        beyond = corner * (1.0 / 0.9) * 1.001
        with pytest.raises(StrokeError):
            adjust(geometry, beyond)
        adjust(geometry, corner)


def test_a_random_walk_with_no_reachable_step_is_refused(geometry):
    """A step wider than the workspace (60 deg, where every limit is under 17 deg): no
    draw is reachable from home, refused with the point and the step, not a traceback."""
    with pytest.raises(ParameterError, match=r"random walk from .*\[0\.0, 0\.0, 0\.0\].*60 deg"):
        random_walk(geometry, steps=1, step=np.radians(60.0))
