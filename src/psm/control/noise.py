"""The platform jitter from the sensors' noise alone, through the closed loop (Parseval).

The noise (:mod:`psm.control.limits`) enters the discrete loop the engines step
(:func:`psm.control.loop.discrete_loop`, ``z_(k+1) = Phi z_k + Gamma w_k + Gamma_n n_k``,
``y_k = C z_(k+1)``) as a second input, independent of the disturbance ``w``
(:func:`psm.control.loop.discrete_noise_input`). White noise of one-sided density
``G_n,j`` per channel, sampled at ``dt`` (variance ``G_n,j / (2 dt)`` per sample), gives
the platform the one-sided spectrum ``G_y,i(f) = sum_j |H_ij(f)|^2 G_n,j`` on ``[0, 1/(2
dt)]``, ``H(f) = C (z E - Phi)^-1 Gamma_n`` at ``z = e^(j 2 pi f dt)`` (the factor ``z``
of ``y_k = C z_(k+1)`` has modulus one). Being independent of the disturbance, it adds to
the disturbance's spectrum (:func:`psm.signals.jitter.output_psd` of each, summed): total
variance = disturbance + noise.

There is no stationary-covariance shortcut (a discrete Lyapunov equation): the loop
keeps the free-floating spacecraft's rigid-body modes (eigenvalues on ``|z| = 1``), which
the internal noise forces do not excite but which leave ``Phi`` without a stationary
covariance. A controller that integrates a noisy acceleration twice (the paper's
feedforward) gives a spectrum rising as ``f^-4`` down to its high-pass corner: the
integral then rests on the grid's low end, and a finite record is far from stationary.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.control import loop as cl
from psm.control.base import Controller, DiscreteStateSpace
from psm.control.limits import noise_sd
from psm.errors import ParameterError
from psm.model.transmissibility import check_frequencies
from psm.signals import jitter
from psm.signals.statespace import StateSpace

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


@dataclass(frozen=True)
class NoiseLoop:
    """The discrete loop with the noise input: ``z_(k+1) = Phi z_k + Gamma w_k +
    Gamma_n n_k``, platform ``C z_(k+1)``; ``density`` the noise density per column of
    ``Gamma_n`` [unit/sqrt(Hz)], ``dt`` [s]."""

    phi: Array
    gamma: Array  # (size, 6), the wrench [N, N*m]
    gamma_n: Array  # (size, channels), the measurement noise
    c: Array  # (3, size), the platform rotation [rad]
    density: Array  # (channels,)
    dt: float

    @property
    def nyquist(self) -> float:
        return 0.5 / self.dt


def noise_loop(plant: StateSpace, ctrl: Controller, density: ArrayLike, dt: float) -> NoiseLoop:
    """The :func:`psm.control.loop.discrete_loop` of ``ctrl`` around ``plant`` with its
    controller's own delay, and the noise input of ``density`` per read channel."""
    phi, gam, c, _ = cl.discrete_loop(plant, ctrl, dt)
    gn = cl.discrete_noise_input(plant, ctrl, dt)
    d = np.asarray(density, dtype=float)
    if d.shape != (gn.shape[1],):
        raise ParameterError("density", d.shape, f"expected ({gn.shape[1]},), one per channel")
    noise_sd(d, dt)  # checks the densities
    return NoiseLoop(phi, gam, gn, np.ascontiguousarray(c[:3]), d, float(dt))


def noise_response(nl: NoiseLoop, freq_hz: ArrayLike, schur: bool = False) -> CArray:
    """``H(f) = C (z E - Phi)^-1 Gamma_n`` at ``z = e^(j 2 pi f dt)``, (n, 3, channels):
    the platform rotation [rad] per unit noise sample, below the Nyquist frequency.
    ``schur``: by :func:`psm.control.loop.schur_response` (``O(states^2)`` per frequency:
    a 113-state loop on a 40 000-point grid in ~1 s instead of ~2 min), else one LU per
    frequency."""
    f = check_frequencies(freq_hz)
    if np.any(f > nl.nyquist * (1.0 + 1e-12)):
        raise ParameterError("freq_hz", float(f.max()), f"at most the Nyquist {nl.nyquist:g} Hz")
    if schur:
        ch = nl.gamma_n.shape[1]
        ss = DiscreteStateSpace(nl.phi, nl.gamma_n, nl.c, np.zeros((3, ch)), nl.dt,
                                (("noise", ch),), (("platform", 3),))  # fmt: skip
        return cl.schur_response(ss, f)
    z = np.exp(2j * np.pi * f * nl.dt)[:, None, None]
    size = nl.phi.shape[0]
    rhs = np.broadcast_to(nl.gamma_n, (f.size, *nl.gamma_n.shape))
    x = np.linalg.solve(z * np.eye(size) - nl.phi, rhs)
    return np.asarray(nl.c @ x)


def noise_psd(nl: NoiseLoop, freq_hz: ArrayLike, schur: bool = False) -> Array:
    """One-sided spectrum of the platform rotation from the noise alone, (n, 3)
    [rad^2/Hz]: ``sum_j |H_ij|^2 G_n,j`` (module docstring); add it to the disturbance's.
    ``schur``: the response by :func:`noise_response`'s Schur path."""
    return jitter.output_psd(noise_response(nl, freq_hz, schur), np.broadcast_to(
        nl.density**2, (np.size(freq_hz), nl.density.size)))  # fmt: skip


def from_rest_mean_square(nl: NoiseLoop, samples: int, start: int) -> Array:
    """The expected mean square per platform channel (3,) [rad^2] over steps ``start`` to
    ``samples - 1`` of a record from rest driven by the noise alone: with ``h_i = C Phi^i
    Gamma_n`` (the loop's impulse response, ``y_k = sum_(j<=k) h_(k-j) n_j``) and the
    independent samples' variances ``s_j^2 = G_n,j / (2 dt)``, ``E[y_k^2] = sum_(i<=k)
    sum_j h_ij^2 s_j^2``. Stationary or not: a noise response whose power sits below the
    record's reach (the feedforward's double integral, module docstring) grows over the
    record, and this is its expectation; for one that settles within the record it tends
    to the Parseval integral of :func:`noise_psd` (Parseval's theorem, ``sum_i |h_i|^2 =
    integral |H|^2``)."""
    n, k0 = int(samples), int(start)
    if not 0 <= k0 < n:
        raise ParameterError("start", start, f"must be in [0, {n})")
    var = noise_sd(nl.density, nl.dt) ** 2
    rows = np.ascontiguousarray(nl.c)
    e = np.empty((n, 3))
    for i in range(n):
        h = rows @ nl.gamma_n
        e[i] = (h * h) @ var
        rows = rows @ nl.phi
    expected = np.cumsum(e, axis=0)
    return np.asarray(expected[k0:].mean(axis=0))


def simulate_noise(nl: NoiseLoop, noise: ArrayLike, wrench: ArrayLike | None = None) -> Array:
    """Platform rotation (N, 3) after each step of the loop from rest, driven by the
    noise samples ``noise`` (N, channels) and, if given, ``wrench`` (N, 6)."""
    n = np.asarray(noise, dtype=float)
    drive = n @ nl.gamma_n.T
    if wrench is not None:
        drive = drive + np.asarray(wrench, dtype=float) @ nl.gamma.T
    z = np.zeros(nl.phi.shape[0])
    y = np.empty((drive.shape[0], 3))
    for k in range(drive.shape[0]):
        z = nl.phi @ z + drive[k]
        y[k] = nl.c @ z
    return y
