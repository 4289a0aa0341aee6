"""Calibration of the reference geometry to the paper's workspace limits (Table 1).

The paper gives no geometry. The reference design takes a conventional 6-6 layout and
fits five of its numbers so that the workspace traversal (:mod:`psm.workspace`) lands on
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
rotations, by least squares from :data:`REFERENCE_START`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from psm.kinematics import Geometry
from psm.workspace import AXES, PAPER_TABLE1_DEG, traverse_workspace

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
                plat.append([self.platform_radius * np.cos(p),
                             self.platform_radius * np.sin(p), 0.0])
        return np.array(base), np.array(plat)

    def geometry(self) -> Geometry:
        base, plat = self.joint_points()
        t = np.array([0.0, 0.0, self.home_height])
        return Geometry(base_points=base, platform_points=plat,
                        nominal_lengths=np.linalg.norm(t + plat - base, axis=1),
                        home_translation=t, coarse_stroke=self.coarse_stroke,
                        fine_stroke=self.fine_stroke)


FITTED = ("home_height", "base_pair", "platform_pair", "base_rotation", "platform_rotation")

#: Start of the reference fit (found by a multi-start search over stroke ends in 2 mm
#: steps, keeping 0.1 m clearance between leg axes); the fit polishes it.
REFERENCE_START = LayoutParameters(
    base_radius=0.18, platform_radius=0.14, home_height=0.242, base_pair=36.27,
    platform_pair=45.21, base_rotation=-26.39, platform_rotation=-64.78,
    coarse_stroke=(-0.012, 0.016), fine_stroke=(-0.0015, 0.0015))

#: Rounding of the fitted values before use: 0.1 mm and 0.01 deg, a drawing's precision.
ROUNDING = {"home_height": 4, "base_pair": 2, "platform_pair": 2, "base_rotation": 2,
            "platform_rotation": 2}


def workspace_limits(params: LayoutParameters) -> Array:
    """(roll min, roll max, pitch min, pitch max, yaw min, yaw max) [deg]."""
    limits = traverse_workspace(params.geometry()).limits_deg()
    return np.array([v for ax in AXES for v in limits[ax]])


def table1_target() -> Array:
    return np.array([v for ax in AXES for v in PAPER_TABLE1_DEG[ax]])


@dataclass(frozen=True)
class CalibrationResult:
    parameters: LayoutParameters
    limits_deg: Array
    residuals_deg: Array  # ours - paper


def calibrate(start: LayoutParameters = REFERENCE_START) -> CalibrationResult:
    """Least-squares fit of :data:`FITTED` to Table 1, then rounded (:data:`ROUNDING`)."""
    from scipy.optimize import least_squares

    target = table1_target()

    def params_of(x: Array) -> LayoutParameters:
        return replace(start, **dict(zip(FITTED, map(float, x), strict=True)))

    def residual(x: Array) -> Array:
        return workspace_limits(params_of(x)) - target

    x0 = np.array([getattr(start, k) for k in FITTED])
    fit = least_squares(residual, x0, diff_step=1e-4, x_scale=[0.01, 1, 1, 1, 1])
    rounded = params_of(np.array([round(float(v), ROUNDING[k])
                                  for k, v in zip(FITTED, fit.x, strict=True)]))
    limits = workspace_limits(rounded)
    return CalibrationResult(rounded, limits, limits - target)
