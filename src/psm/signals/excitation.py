"""The disturbance: seeded band-limited white noise on the support module (paper Sec. 4.2).

The paper drives its ADAMS model with a 0.1-1000 Hz white-noise force on the support
module and states neither its level nor its duration; the design's ``[disturbance]``
table gives them (``band``, ``force_rms``, ``torque_rms``, ``duration``, ``time_step``,
``seed``). Every time-domain test of psm takes its input from :func:`support_wrench`, so
that the identification, the time-response comparison and the isolation tests see one
documented process.

The process: independent unit-variance Gaussian samples at the time step ``dt``, one
stream per axis, filtered by a Butterworth band-pass of order :data:`BAND_ORDER` on the
band (``scipy.signal.butter``, second-order sections, run causally from rest), and scaled
so that the *process* (not the realization) has the design's RMS per axis: the scale
divides by the filter's noise gain ``sqrt(2/fs * integral |H|^2 df)``. The realized RMS
of a finite record then scatters about the design level by its statistical spread, and
:meth:`SupportWrench.psd` is the exact one-sided spectrum of the process, which a
prediction by Parseval's theorem needs.

The wrench acts on the support module, force [N] then torque [N*m], along axes fixed in
space that are the base axes at the start of the run; the force acts at a point fixed to
the support module (psm applies it at the bus's centre of mass,
:func:`psm.model.support.body_com_in_base`: a force on a body, as the paper states it, with no
torque of its own); sample ``k`` acts over ``[k dt, (k + 1) dt)`` (zero-order hold). The
linear model's input is the same wrench moved to the base origin
(:func:`at_base_origin`), to first order in the motion.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from psm.design import Disturbance
from psm.errors import ParameterError

Array = NDArray[np.float64]

#: Order of the Butterworth band-pass that shapes the white noise [-]: -24 dB per octave
#: outside the band, flat inside it (the paper's "white noise" within 0.1-1000 Hz).
BAND_ORDER = 4


def check_positive(name: str, value: float, unit: str) -> float:
    """``value`` as a float, refused unless positive and finite."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ParameterError(name, value, f"must be a number [{unit}]") from None
    if not (np.isfinite(x) and x > 0.0):
        raise ParameterError(name, value, f"must be positive and finite [{unit}]")
    return x


def band_filter(band: tuple[float, float], dt: float) -> Array:
    """Second-order sections of the band-pass on ``band`` [Hz] at time step ``dt`` [s]."""
    fs = 1.0 / dt
    lo, hi = band
    if not 0.0 < lo < hi < fs / 2.0:
        raise ParameterError(
            "disturbance band", [lo, hi], f"need 0 < low < high < {fs / 2.0:g} Hz (Nyquist)"
        )
    return np.asarray(signal.butter(BAND_ORDER, band, btype="bandpass", fs=fs, output="sos"))


def _gain2(sos: Array, freq: Array, dt: float) -> Array:
    _, h = signal.sosfreqz(sos, worN=freq, fs=1.0 / dt)
    return np.asarray(np.abs(h) ** 2)


def noise_gain(sos: Array, dt: float) -> float:
    """RMS of the filter's output for unit-variance white input [-]:
    ``sqrt(2 dt integral_0^{fs/2} |H(f)|^2 df)``, integrated on a log grid that resolves
    the band edges (relative quadrature error below 1e-6)."""
    fs = 1.0 / dt
    f = np.concatenate([[0.0], np.geomspace(1e-6 * fs, fs / 2.0, 40001)])
    return float(np.sqrt(2.0 * dt * np.trapezoid(_gain2(sos, f, dt), f)))


@dataclass(frozen=True)
class SupportWrench:
    """A sampled support-module wrench (module docstring): ``wrench`` (N, 6), force [N]
    then torque [N*m], at the manipulator base origin along the starting base axes; sample
    ``k`` acts over ``[k dt, (k + 1) dt)``."""

    wrench: Array
    dt: float  # [s]
    band: tuple[float, float]  # [Hz]
    levels: Array  # (6,) RMS of the process per axis [N, N*m]
    seed: int
    stream: int

    @property
    def samples(self) -> int:
        return int(self.wrench.shape[0])

    @property
    def duration(self) -> float:
        """Record length [s]."""
        return self.samples * self.dt

    def psd(self, freq_hz: ArrayLike) -> Array:
        """One-sided power spectral density of the process per axis, shape (n, 6)
        [N^2/Hz, (N*m)^2/Hz]; its integral over 0..fs/2 is ``levels**2``."""
        f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
        sos, gain = self._filter
        shape = 2.0 * self.dt * _gain2(sos, f, self.dt) / gain**2
        return np.asarray(shape[:, None] * self.levels[None, :] ** 2)

    @cached_property
    def _filter(self) -> tuple[Array, float]:
        sos = band_filter(self.band, self.dt)
        return sos, noise_gain(sos, self.dt)


def at_base_origin(wrench: ArrayLike, point: ArrayLike) -> Array:
    """A wrench history (N, 6) whose force acts at ``point`` (base frame B [m]) moved to
    the base origin: the same force, the torque plus ``point x force``."""
    w = np.asarray(wrench, dtype=float)
    p = np.asarray(point, dtype=float)
    if w.ndim != 2 or w.shape[1] != 6:
        raise ParameterError("wrench", w.shape, "expected (samples, 6): force then torque")
    if p.shape != (3,):
        raise ParameterError("point", p.tolist(), "expected three coordinates [m]")
    return np.hstack([w[:, :3], w[:, 3:] + np.cross(p, w[:, :3])])


def support_wrench(
    disturbance: Disturbance,
    *,
    stream: int,
    duration: float | None = None,
    dt: float | None = None,
) -> SupportWrench:
    """The design's disturbance as a sampled wrench: ``duration`` [s] (default the
    design's) at ``dt`` [s] (default the design's time step), from the random stream
    ``(seed, stream)`` so that each test gets its own reproducible realization."""
    dt = check_positive("time step", disturbance.time_step if dt is None else dt, "s")
    duration = check_positive(
        "duration", disturbance.duration if duration is None else duration, "s"
    )
    n = round(duration / dt)
    if n < 2:
        raise ParameterError("duration", duration, f"shorter than two time steps of {dt:g} s")
    sos = band_filter(disturbance.band, dt)
    rng = np.random.default_rng([disturbance.seed, stream])
    levels = np.array([disturbance.force_rms] * 3 + [disturbance.torque_rms] * 3)
    noise = signal.sosfilt(sos, rng.normal(size=(n, 6)), axis=0) / noise_gain(sos, dt)
    return SupportWrench(
        wrench=np.asarray(noise * levels),
        dt=dt,
        band=disturbance.band,
        levels=levels,
        seed=disturbance.seed,
        stream=stream,
    )
