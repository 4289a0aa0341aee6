"""Pointing jitter: RMS predicted from spectra (Parseval), its spread over a finite record,
and the line-of-sight image point (paper Sec. 4.2, Table 2, Fig. 9).

A stationary output with one-sided power spectral density ``G(f)`` has mean square
``integral_0^inf G df`` (Parseval). For a linear map ``y = H u`` from independent inputs
with spectra ``G_u,j``, ``G_y,i = sum_j |H_ij|^2 G_u,j``. The mean square of a record of
length ``T`` of a Gaussian process scatters about it with variance ``(1/T) integral G^2
df`` (for ``T`` long against the correlation time; Bendat and Piersol, Random Data, Sec.
8.2), so the relative standard deviation of the RMS is half that of the mean square.

The image point of a line of sight along the payload axis (platform z) moves by the focal
length times the two platform tilts across it: ``(f theta_2, -f theta_1)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import ConvexHull

from psm.errors import ParameterError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RmsPrediction:
    """Predicted RMS per output channel and its relative standard deviation over a
    record of ``duration`` seconds."""

    rms: Array  # (p,)
    relative_spread: Array  # (p,) standard deviation of the RMS estimate over the RMS
    duration: float  # [s]

    def spread(self) -> Array:
        return np.asarray(self.rms * self.relative_spread)


def output_psd(h: ArrayLike, input_psd: ArrayLike) -> Array:
    """``G_y,i(f) = sum_j |H_ij(f)|^2 G_u,j(f)`` for independent inputs: ``h`` (n, p, m),
    ``input_psd`` (n, m) one-sided, result (n, p)."""
    h = np.asarray(h)
    g = np.asarray(input_psd, dtype=float)
    return np.asarray(np.einsum("nij,nj->ni", np.abs(h) ** 2, g))


def predict_rms(freq_hz: ArrayLike, g_y: ArrayLike, duration: float) -> RmsPrediction:
    """RMS per channel from an output spectrum on a grid covering the band (trapezoidal
    rule), and its spread over a record of ``duration`` [s]."""
    f = np.asarray(freq_hz, dtype=float)
    g = np.asarray(g_y, dtype=float)
    if not (np.isfinite(duration) and duration > 0.0):
        raise ParameterError("duration", duration, "must be positive and finite [s]")
    if f.ndim != 1 or g.shape[0] != f.shape[0] or np.any(np.diff(f) <= 0):
        raise ParameterError("freq_hz", f.shape, "expected an increasing grid matching g_y")
    ms = np.trapezoid(g, f, axis=0)
    var_ms = np.trapezoid(g**2, f, axis=0) / duration
    return RmsPrediction(
        rms=np.asarray(np.sqrt(ms)),
        relative_spread=np.asarray(0.5 * np.sqrt(var_ms) / ms),
        duration=float(duration),
    )


def rms(x: ArrayLike) -> Array:
    """Root mean square of each column of a record (about zero, not the mean)."""
    a = np.asarray(x, dtype=float)
    return np.asarray(np.sqrt(np.mean(a**2, axis=0)))


def image_points(platform: ArrayLike, focal_length: float) -> Array:
    """Image-point displacement (N, 2) [m] of a line of sight along the platform z axis
    for platform rotations (N, 3) [rad]: ``(f theta_2, -f theta_1)``."""
    th = np.asarray(platform, dtype=float)
    return np.column_stack([focal_length * th[:, 1], -focal_length * th[:, 0]])


@dataclass(frozen=True)
class Scatter:
    """An image-point cloud: its convex hull (vertices in order, area [m^2]) and the
    standard deviation of the radius from the centroid [m]."""

    hull: Array  # (k, 2)
    area: float
    radius_std: float


def scatter(points: ArrayLike) -> Scatter:
    p = np.asarray(points, dtype=float)
    hull = ConvexHull(p)
    radius = np.linalg.norm(p - p.mean(axis=0), axis=1)
    return Scatter(hull=p[hull.vertices], area=float(hull.volume), radius_std=float(radius.std()))
