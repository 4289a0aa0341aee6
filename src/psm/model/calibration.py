"""Calibration of the reference geometry to the paper's workspace limits (Table 1).

The paper gives no geometry. The reference design takes a conventional 6-6 layout and
fits five of its numbers so that the workspace traversal (:mod:`psm.model.workspace`) lands on
the six limits of Table 1; those six limits are then a calibration target of our design,
not an independent reproduction.

Layout (angles about the base z axis, k = 0, 1, 2):

- base joints in three pairs on a circle of radius ``base_radius`` centred at
  ``120 k + base_rotation``; the coarse leg k+1 starts at ``+base_pair/2`` of pair k,
  the fine leg k+4 at ``-base_pair/2``;
- platform joints in three pairs on a circle of radius ``platform_radius`` centred at
  ``120 k + 60 + platform_rotation``; the coarse leg k+1 ends at ``-platform_pair/2`` of
  pair k, the fine leg k+4 at ``+platform_pair/2`` of pair k-1 (each base pair opens to
  two platform pairs: the usual triangulated hexapod);
- the platform joint plane is ``home_height`` above the base joint plane at home.

Fixed by sizing, not fitted: the radii (a 0.25 m payload on a 0.28 m platform, a 0.36 m
base) and the coarse stroke, a whole number of the paper's 2 mm steps at each end so that
the traversal hits the stroke ends. Fitted: ``home_height``, both pair angles and both
rotations, by least squares from :data:`REFERENCE_START`, under two constraints (penalty
terms of the residual):

- everything else the paper states about its geometry: the four test orientations of its
  Sec. 4.2 are inside the workspace, with at least :data:`MIN_STROKE_MARGIN` of coarse
  stroke to spare (a fit to Table 1 alone left (8.5, 0, 0) deg 0.19 mm outside);
- room for the actuators: leg axes at least :data:`MIN_LEG_CLEARANCE` apart at home.

The claim ``workspace.test_orientations_reachable`` is therefore a calibration constraint
too, reported as such.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from psm.design import Design
from psm.model.adjustment import adjust
from psm.model.inertia import platform_inertia, twist_transfer
from psm.model.kinematics import Geometry, partition
from psm.model.workspace import AXES, traverse_workspace
from psm.paper import TABLE1_DEG, TEST_ORIENTATIONS_DEG

Array = NDArray[np.float64]


@dataclass(frozen=True)
class LayoutParameters:
    base_radius: float  # [m]
    platform_radius: float  # [m]
    home_height: float  # [m]
    base_pair: float  # [deg]
    platform_pair: float  # [deg]
    base_rotation: float  # [deg]
    platform_rotation: float  # [deg]
    coarse_stroke: tuple[float, float]  # [m]
    fine_stroke: tuple[float, float]  # [m]

    def joint_points(self) -> tuple[Array, Array]:
        """Base (6, 3) and platform (6, 3) joint centres [m], coarse legs first."""
        base, plat = [], []
        for kind in ("coarse", "fine"):
            for k in range(3):
                b_centre = 120.0 * k + self.base_rotation
                if kind == "coarse":
                    b = b_centre + self.base_pair / 2
                    p = 120.0 * k + 60.0 + self.platform_rotation - self.platform_pair / 2
                else:
                    b = b_centre - self.base_pair / 2
                    p = 120.0 * (k - 1) + 60.0 + self.platform_rotation + self.platform_pair / 2
                b, p = np.radians(b), np.radians(p)
                base.append([self.base_radius * np.cos(b), self.base_radius * np.sin(b), 0.0])
                plat.append(
                    [self.platform_radius * np.cos(p), self.platform_radius * np.sin(p), 0.0]
                )
        return np.array(base), np.array(plat)

    def geometry(self) -> Geometry:
        base, plat = self.joint_points()
        t = np.array([0.0, 0.0, self.home_height])
        return Geometry(
            base_points=base,
            platform_points=plat,
            nominal_lengths=np.linalg.norm(t + plat - base, axis=1),
            home_translation=t,
            coarse_stroke=self.coarse_stroke,
            fine_stroke=self.fine_stroke,
        )


#: Coarse stroke to spare at each test orientation [m].
MIN_STROKE_MARGIN = 0.5e-3
#: Smallest distance between two leg axes at home [m]: two 40 mm actuator housings.
MIN_LEG_CLEARANCE = 0.09
#: Weight of a constraint violation in the residual [deg per mm, deg per cm].
PENALTY = 20.0

FITTED = ("home_height", "base_pair", "platform_pair", "base_rotation", "platform_rotation")

#: Start of the reference fit (found by a multi-start search over stroke ends in 2 mm
#: steps under the constraints above); the fit polishes it.
REFERENCE_START = LayoutParameters(
    base_radius=0.18,
    platform_radius=0.14,
    home_height=0.241,
    base_pair=36.709,
    platform_pair=43.954,
    base_rotation=-29.659,
    platform_rotation=-69.546,
    coarse_stroke=(-0.012, 0.016),
    fine_stroke=(-0.0015, 0.0015),
)

#: Rounding of the fitted values before use: 0.1 mm and 0.01 deg, a drawing's precision.
ROUNDING = {
    "home_height": 4,
    "base_pair": 2,
    "platform_pair": 2,
    "base_rotation": 2,
    "platform_rotation": 2,
}


def workspace_limits(params: LayoutParameters) -> Array:
    """(roll min, roll max, pitch min, pitch max, yaw min, yaw max) [deg]."""
    limits = traverse_workspace(params.geometry()).limits_deg()
    return np.array([v for ax in AXES for v in limits[ax]])


def segment_distance(p1: Array, q1: Array, p2: Array, q2: Array) -> float:
    """Smallest distance between the segments p1-q1 and p2-q2 [m] (closest points by
    clamped parameters, Ericson, Real-Time Collision Detection, Sec. 5.1.9)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    c, b = float(d1 @ r), float(d1 @ d2)
    denom = a * e - b * b
    s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 1e-18 else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t, s = 0.0, min(max(-c / a, 0.0), 1.0)
    elif t > 1.0:
        t, s = 1.0, min(max((b - c) / a, 0.0), 1.0)
    return float(np.linalg.norm(p1 + d1 * s - (p2 + d2 * t)))


def leg_clearance(g: Geometry) -> float:
    """Smallest distance between two leg axes (joint centre to joint centre) at home [m]."""
    top = g.home_translation + g.platform_points
    return min(
        segment_distance(g.base_points[i], top[i], g.base_points[j], top[j])
        for i in range(6)
        for j in range(i + 1, 6)
    )


def stroke_margins(g: Geometry) -> Array:
    """Coarse stroke left at each test orientation [m] (negative: outside)."""
    lo, hi = g.coarse_stroke
    out = []
    for rpy in TEST_ORIENTATIONS_DEG:
        a = adjust(g, np.radians(rpy), check=False)
        out.append(float(np.min(np.minimum(a.coarse - lo, hi - a.coarse))))
    return np.array(out)


def table1_target() -> Array:
    return np.array([v for ax in AXES for v in TABLE1_DEG[ax]])


@dataclass(frozen=True)
class CalibrationResult:
    parameters: LayoutParameters
    limits_deg: Array
    residuals_deg: Array  # ours - paper
    stroke_margins: Array  # [m] at the test orientations
    leg_clearance: float  # [m]


def calibrate(start: LayoutParameters = REFERENCE_START) -> CalibrationResult:
    """Least-squares fit of :data:`FITTED` to Table 1, then rounded (:data:`ROUNDING`)."""
    from scipy.optimize import least_squares

    target = table1_target()

    def params_of(x: Array) -> LayoutParameters:
        values: dict[str, object] = dict(zip(FITTED, map(float, x), strict=True))
        return replace(start, **values)  # type: ignore[arg-type]

    def residual(x: Array) -> Array:
        p = params_of(x)
        g = p.geometry()
        margin_mm = (MIN_STROKE_MARGIN - stroke_margins(g)) * 1e3
        clearance_cm = (MIN_LEG_CLEARANCE - leg_clearance(g)) * 1e2
        return np.concatenate(
            [
                workspace_limits(p) - target,
                PENALTY * np.maximum(margin_mm, 0.0),
                [PENALTY * max(clearance_cm, 0.0)],
            ]
        )

    x0 = np.array([getattr(start, k) for k in FITTED])
    fit = least_squares(residual, x0, diff_step=1e-4, x_scale=[0.01, 1, 1, 1, 1])
    rounded = params_of(
        np.array([round(float(v), ROUNDING[k]) for k, v in zip(FITTED, fit.x, strict=True)])
    )
    limits = workspace_limits(rounded)
    g = rounded.geometry()
    return CalibrationResult(rounded, limits, limits - target, stroke_margins(g), leg_clearance(g))


def rigid_suspension_frequencies(design: Design, k_f: float | None = None) -> Array:
    """The three fine suspension modes [Hz] at home with the coarse legs locked, counting
    only the rigid platform, payload and sockets (Eq. 26 with the leg inertia ``M_a``
    left out): ``det(K_f - w^2 J_pf^T M_p J_pf) = 0`` with ``K_f = k_f E``.

    The reasoning behind the reference ``k_f``: the paper's loop crossovers and its
    "attenuation at about 5 Hz" put the suspension modes near 5 Hz, so ``k_f`` is chosen
    for a geometric mean of 5 Hz here; the legs add a few per cent of mass and lower the
    exact modes a little (the dynamics claims report them).
    """
    g = Geometry.from_design(design)
    p = partition(g, g.home_translation, np.eye(3))
    m_p = (
        twist_transfer(g.home_translation).T
        @ platform_inertia(design)
        @ twist_transfer(g.home_translation)
    )
    m_ef = p.j_pf.T @ m_p @ p.j_pf
    k = design.actuators.k_f if k_f is None else k_f
    w2 = np.linalg.eigvals(np.linalg.solve(m_ef, k * np.eye(3))).real
    return np.sort(np.sqrt(w2) / (2 * np.pi))
