"""Disturbance transmissibility and the plant (paper Eq. 29-46).

Conventions and the paper's slips: docs/conventions.md, section "Transmissibility".

Laplace domain, ``s = 2 pi j f``; every function is evaluated for a whole frequency grid
at once (stacked matrices, no Python loop over frequencies):

    U11 = s^2 M_ef + s C_f + K_f,     U12 = s^2 M_efb,     U21 = s^2 M_efb^T          (30)
    U22 = s^2 (M_eb - M_b12 (s^2 M_b22 + s C_bm + K_bm)^-1 s^2 M_b21)

(the support modes eliminated, Eq. 29; the extracted Eq. 30 prints a plus sign, the
elimination gives a minus). With no fine force the base-motion-to-platform-rotation
transmissibility is

    G_P(s) = J_theta_b - J_theta_f U11^-1 U12                                          (38)

independent of the support module; ``G_P(0) = J_theta_b = [0, E]`` (0 dB, Eq. 39) and
``G_P(inf) = A_ft = J_theta_b - J_theta_f M_ef^-1 M_efb`` (Eq. 40). The mobility
``Y = U22^-1 U21`` gives the mobile-base factor ``v = sup sigma_max(Y)`` (Eq. 41),
estimated by ``sigma_max(M_eb^-1 M_ebf)`` (Eq. 42), and the plant and base response

    A(s) = (J_theta_f - J_theta_b Y) (U11 - U12 Y)^-1                                 (44)
    C(s) = -Y (U11 - U12 Y)^-1                                                         (43)

(the extracted Eq. 43-44 print ``Y U21`` where the dimensions need ``U12 Y``), and for
``Y -> 0``: ``A ~ J_theta_f (s^2 M_ef + s C_f + K_f)^-1`` (Eq. 46), ``C ~ 0`` (Eq. 45).
Vectors: fine displacements and forces [m, N], base twist and wrench (base origin, base
axes), platform rotation [rad] in base axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.errors import FrequencyGridError
from psm.model.dynamics import LinearModel

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


def check_frequencies(freq_hz: ArrayLike) -> Array:
    """A 1-D grid of positive, finite frequencies [Hz], else :class:`FrequencyGridError`."""
    f = np.atleast_1d(np.asarray(freq_hz, dtype=float))
    if f.ndim != 1 or f.size == 0:
        raise FrequencyGridError(f"frequency grid of shape {f.shape}: expected a 1-D grid")
    bad = np.flatnonzero(~np.isfinite(f) | (f <= 0.0))
    if bad.size:
        i = int(bad[0])
        raise FrequencyGridError(
            f"frequency grid entry {i} = {f[i]!r} Hz: frequencies must be positive and finite"
        )
    return f


def laplace(freq_hz: ArrayLike) -> CArray:
    """``s = 2 pi j f`` for a checked grid, shape (n, 1, 1) for stacking."""
    return np.asarray((2j * np.pi * check_frequencies(freq_hz))[:, None, None], dtype=complex)


@dataclass(frozen=True)
class Blocks:
    u11: CArray  # (n, 3, 3)
    u12: CArray  # (n, 3, 6)
    u21: CArray  # (n, 6, 3)
    u22: CArray  # (n, 6, 6)


def _u11_u12(model: LinearModel, s: CArray) -> tuple[CArray, CArray]:
    s2 = s * s
    return s2 * model.m_ef + s * model.c_f + model.k_f, s2 * model.m_efb


def fine_blocks_at(model: LinearModel, s: CArray) -> tuple[CArray, CArray]:
    """``U11`` and ``U12`` of Eq. 30 at any complex ``s`` (n, 1, 1): the manipulator's
    rows, which do not see the support module."""
    return _u11_u12(model, s)


def blocks(model: LinearModel, freq_hz: ArrayLike) -> Blocks:
    """``U11, U12, U21, U22`` of Eq. 30 on the grid."""
    return blocks_at(model, laplace(freq_hz))


def blocks_at(model: LinearModel, s: CArray) -> Blocks:
    """:func:`blocks` at any complex ``s`` of shape (n, 1, 1) (the stability analysis
    evaluates them off the imaginary axis)."""
    s2 = s * s
    sm = model.support
    u11, u12 = _u11_u12(model, s)
    u21 = s2 * model.m_efb.T
    if sm.modes:
        z = s2 * sm.m_b22 + s * sm.c_bm + sm.k_bm
        u22 = s2 * (model.m_eb - sm.m_b12 @ np.linalg.solve(z, s2 * sm.m_b12.T))
    else:
        u22 = s2 * model.m_eb
    return Blocks(u11=u11, u12=u12, u21=u21, u22=u22)


def g_p(model: LinearModel, freq_hz: ArrayLike) -> CArray:
    """``G_P(j w)`` (Eq. 38), shape (n, 3, 6): platform rotation per base motion. Needs
    only ``U11`` and ``U12``: the support module does not enter."""
    u11, u12 = _u11_u12(model, laplace(freq_hz))
    return np.asarray(model.j_theta_b - model.j_theta_f @ np.linalg.solve(u11, u12))


def mass_damping_stiffness(model: LinearModel) -> tuple[Array, Array, Array]:
    """The full matrices of Eq. 25 in ``(d_f, q_b, x_m)``: ``M``, ``C`` and ``K``."""
    sm = model.support
    nm = sm.modes
    n = 9 + nm
    m = np.zeros((n, n))
    m[:3, :3], m[:3, 3:9], m[3:9, :3] = model.m_ef, model.m_efb, model.m_efb.T
    m[3:9, 3:9], m[3:9, 9:], m[9:, 3:9], m[9:, 9:] = model.m_eb, sm.m_b12, sm.m_b12.T, sm.m_b22
    c = np.zeros((n, n))
    k = np.zeros((n, n))
    c[:3, :3], c[9:, 9:] = model.c_f, sm.c_bm
    k[:3, :3], k[9:, 9:] = model.k_f, sm.k_bm
    return m, c, k


def wrench_response(model: LinearModel, freq_hz: ArrayLike) -> tuple[CArray, CArray]:
    """Platform rotation (n, 3, 6) and base motion (n, 6, 6) per support wrench ``f_b``
    (Eq. 25 with ``f_f = 0``), from the full dynamic stiffness ``s^2 M + s C + K`` in
    ``(d_f, q_b, x_m)``: the array modes and ``U22`` are in it, not eliminated."""
    s = laplace(freq_hz)
    m, c, k = mass_damping_stiffness(model)
    rhs = np.zeros((m.shape[0], 6))
    rhs[3:9] = np.eye(6)
    x = np.linalg.solve(s * s * m + s * c + k, np.broadcast_to(rhs, (s.shape[0], *rhs.shape)))
    theta = model.j_theta_f @ x[:, :3] + model.j_theta_b @ x[:, 3:9]
    return np.asarray(theta), np.asarray(x[:, 3:9])


def g_p_from_wrench(model: LinearModel, freq_hz: ArrayLike) -> CArray:
    """``G_P`` by a path that carries the support module: platform rotation per support
    wrench times the inverse of base motion per support wrench (:func:`wrench_response`).
    Eq. 38 says the support module cancels; this computes it without assuming so."""
    theta, base = wrench_response(model, freq_hz)
    return np.asarray(theta @ np.linalg.inv(base))


def dc_gain(model: LinearModel) -> Array:
    """``G_P(0) = J_theta_b`` (Eq. 39)."""
    return model.j_theta_b


def feedthrough(model: LinearModel) -> Array:
    """``A_ft = lim G_P = J_theta_b - J_theta_f M_ef^-1 M_efb`` (Eq. 40)."""
    return np.asarray(model.j_theta_b - model.j_theta_f @ np.linalg.solve(model.m_ef, model.m_efb))


def mobility(model: LinearModel, freq_hz: ArrayLike) -> CArray:
    """``Y = U22^-1 U21`` (Eq. 41), shape (n, 6, 3): base motion per fine displacement."""
    b = blocks(model, freq_hz)
    return np.asarray(np.linalg.solve(b.u22, b.u21))


def mobile_base_factor(model: LinearModel, freq_hz: ArrayLike) -> float:
    """``v = sup_w sigma_max(Y(j w))`` over the grid (Eq. 41)."""
    return float(np.max(np.linalg.svd(mobility(model, freq_hz), compute_uv=False)))


def mobile_base_estimate(model: LinearModel) -> float:
    """``v ~ sigma_max(M_eb^-1 M_ebf)`` (Eq. 42), the high-frequency limit of ``Y``."""
    return float(np.linalg.svd(np.linalg.solve(model.m_eb, model.m_efb.T), compute_uv=False)[0])


def plant(model: LinearModel, freq_hz: ArrayLike) -> tuple[CArray, CArray]:
    """``A(j w)`` (Eq. 44, platform rotation per fine force) and ``C(j w)`` (Eq. 43, base
    motion per fine force), shapes (n, 3, 3) and (n, 6, 3)."""
    return plant_from_blocks(model, blocks(model, freq_hz))


def plant_from_blocks(model: LinearModel, b: Blocks) -> tuple[CArray, CArray]:
    """:func:`plant` from the blocks of Eq. 30 already on the grid."""
    y = np.linalg.solve(b.u22, b.u21)
    g11 = np.linalg.inv(b.u11 - b.u12 @ y)
    return (np.asarray((model.j_theta_f - model.j_theta_b @ y) @ g11), np.asarray(-y @ g11))


def plant_fixed_base(model: LinearModel, freq_hz: ArrayLike) -> CArray:
    """``A(j w) ~ J_theta_f (s^2 M_ef + s C_f + K_f)^-1`` for ``Y -> 0`` (Eq. 46)."""
    b = blocks(model, freq_hz)
    return np.asarray(model.j_theta_f @ np.linalg.inv(b.u11))


def singular_values(h: ArrayLike) -> Array:
    """Singular values of a stack of responses, largest first, shape (n, k)."""
    return np.asarray(np.linalg.svd(np.asarray(h), compute_uv=False))


def db(x: ArrayLike) -> Array:
    return np.asarray(20.0 * np.log10(np.asarray(x, dtype=float)))
