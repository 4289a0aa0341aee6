"""Multi-input H1 frequency-response estimation from time series (scipy.signal).

For outputs ``y = H x`` driven by several inputs, Welch cross-spectral matrices give
``S_xx`` (q x q) and ``S_xy`` (q x p) per frequency, with scipy's convention
``S_ab = E[conj(A) B]``; then ``S_xy = S_xx H^T`` and the H1 estimate is
``H = (S_xx^-1 S_xy)^T``. The multiple coherence of output j is
``gamma_j^2 = S_xy[:, j]^H S_xx^-1 S_xy[:, j] / S_yy[j]``.

The random error of the estimate (Bendat and Piersol, Random Data, 4th ed., Sec. 9.3.3,
multiple-input systems) is, normalized, ``eps_j = sqrt((1 - gamma_j^2) /
(2 (n_d - q) gamma_j^2))`` for ``n_d`` averages and ``q`` inputs: with a Hann window and
50 % overlap, ``n_d`` is taken as the number of non-overlapping segments, the
conservative count.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy import signal

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


@dataclass(frozen=True)
class H1Estimate:
    freq: Array  # (n,) [Hz]
    h: CArray  # (n, p, q)
    coherence: Array  # (n, p) multiple coherence of each output
    averages: int  # n_d, non-overlapping segments
    inputs: int  # q

    def within(self, lo: float, hi: float) -> H1Estimate:
        """The estimate on the frequencies from ``lo`` to ``hi`` [Hz] (both included)."""
        band = (self.freq >= lo) & (self.freq <= hi)
        return replace(self, freq=self.freq[band], h=self.h[band], coherence=self.coherence[band])

    def random_error(self) -> Array:
        """Normalized random error ``eps`` of each output row, (n, p) (module docstring);
        infinite where ``n_d <= q``."""
        dof = self.averages - self.inputs
        g2 = np.clip(self.coherence, 1e-300, 1.0)
        if dof <= 0:
            return np.full_like(g2, np.inf)
        return np.asarray(np.sqrt((1.0 - g2) / (2.0 * dof * g2)))


def _segments(a: Array, nperseg: int) -> CArray:
    """Welch's segments of every column (Hann window, half overlap, linear trend removed
    per segment, as ``scipy.signal.csd``), Fourier-transformed: (segments, freq, cols)."""
    step = nperseg // 2
    starts = np.arange(0, a.shape[0] - nperseg + 1, step)
    seg = np.stack([a[s : s + nperseg] for s in starts])  # (k, nperseg, cols)
    seg = signal.detrend(seg, type="linear", axis=1)
    window = signal.get_window("hann", nperseg)
    return np.asarray(np.fft.rfft(seg * window[None, :, None], axis=1))


def h1(x: Array, y: Array, fs: float, nperseg: int) -> H1Estimate:
    """H1 estimate of ``y = H x`` from ``x`` (N, q) and ``y`` (N, p) sampled at ``fs``.

    Every column is transformed once (:func:`_segments`) and the cross-spectral
    matrices averaged over the segments; their common scale (window power, one-sided
    factor) cancels in ``H`` and in the coherence."""
    q = x.shape[1]
    fx, fy = _segments(x, nperseg), _segments(y, nperseg)
    s_xx = np.einsum("kfi,kfj->fij", fx.conj(), fx) / fx.shape[0]
    s_xy = np.einsum("kfi,kfj->fij", fx.conj(), fy) / fx.shape[0]
    s_yy = np.einsum("kfj,kfj->fj", fy.conj(), fy).real / fx.shape[0]
    freq = np.asarray(np.fft.rfftfreq(nperseg, d=1.0 / fs), dtype=float)
    keep = freq > 0
    freq, s_xx, s_xy, s_yy = freq[keep], s_xx[keep], s_xy[keep], s_yy[keep]
    ht = np.linalg.solve(s_xx, s_xy)
    coherence = np.einsum("fij,fij->fj", s_xy.conj(), ht).real / s_yy
    return H1Estimate(
        freq=freq,
        h=np.swapaxes(ht, 1, 2),
        coherence=coherence,
        averages=len(x) // nperseg,
        inputs=q,
    )
