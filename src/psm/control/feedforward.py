"""The feedforward isolation controller (paper Sec. 3.2.1, Eq. 47-55; docs/conventions.md,
section "Feedforward isolation").

The fine dynamics with the coarse legs locked are ``U11 D_f + U12 Q_b = F_f`` (the first
row of Eq. 25) and the platform rotation is ``theta_p = J_theta_f D_f + J_theta_b Q_b``.
Holding ``theta_p = 0`` needs ``D_f = -W Q_b`` with ``W = J_theta_f^-1 J_theta_b``, hence
the ideal controller on the measured base motion (Eq. 50)

    F_f = K_wop(s) Q_b,   K_wop = U12 - U11 W = s^2 K_acc + s K_vel + K_dis          (50-51)
    K_acc = M_efb - M_ef W,   K_vel = -C_f W,   K_dis = -K_f W                      (52-54)

(Eq. 52 in the paper's form, ``J_pf^T ((M_p + M_a)(J_pb - J_pf W) + M_ab)``, is the same
matrix written with the platform and leg blocks; :func:`gains_eq52` computes it that
way). The gains depend on the model they are built from: Appendix A (the paper's
controller) or exact matrices.

The practical controller (Eq. 55) measures only the base acceleration ``A_b = s^2 Q_b``:

    F_f = [H_2,p K_dis + H_1,p K_vel + M K_acc] A_b,   H_1,p = HP / s,  H_2,p = HP / s^2

with ``HP`` a high-pass of the design's order and corner (Butterworth: the paper names
only "2-order filters") in front of each integration, against integrator drift, and
``M`` a Chebyshev type II low-pass of the design's order, stop-band edge and attenuation
on the direct acceleration term only. Per unit base motion, ``K_we = HP (K_dis + s K_vel) +
M s^2 K_acc``; where ``HP = M = 1`` it is ``K_wop``. At high frequency it leaves
``(1 - M) A_ft`` of the feedthrough, which is where the paper's 100-700 Hz amplification
comes from.

With the loop closed through the support module (Eq. 47-49), ``theta_p = G_P Q_b0 + A F_f``
and ``Q_b = Q_b0 + C F_f``; with ``F_f = K Q_b`` the transmissibility from the measured
base motion is ``G_P + (A - G_P C) K`` (:func:`active_transmissibility`), zero for ``K =
K_wop`` on the model the gains were built from.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from psm.control.base import FORCES, Controller, DiscreteStateSpace
from psm.control.loop import step_average
from psm.design import Control
from psm.errors import ParameterError, SingularConfigurationError
from psm.model import transmissibility as tr
from psm.model.dynamics import LinearModel, PoseModel
from psm.model.kinematics import SINGULAR_CONDITION
from psm.signals.statespace import StateSpace

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


@dataclass(frozen=True)
class Gains:
    """The static gains of Eq. 52-54, each (3, 6): fine force [N] per base acceleration
    ``K_acc`` [m/s^2, rad/s^2], velocity ``K_vel`` and displacement ``K_dis``; ``source``
    says which model they come from."""

    acc: Array
    vel: Array
    dis: Array
    source: str = ""


def gains(model: LinearModel, source: str = "") -> Gains:
    """Eq. 52-54 from a linear model: ``K_acc = M_efb - M_ef W``, ``K_vel = -C_f W``,
    ``K_dis = -K_f W``, ``W = J_theta_f^-1 J_theta_b``. A pose where ``J_theta_f`` is
    singular (the fine legs cannot turn the platform) is refused."""
    cond = float(np.linalg.cond(model.j_theta_f))
    if not np.isfinite(cond) or cond > SINGULAR_CONDITION:
        raise SingularConfigurationError("J_theta_f", cond, SINGULAR_CONDITION, "the feedforward")
    w = np.linalg.solve(model.j_theta_f, model.j_theta_b)
    return Gains(
        acc=np.asarray(model.m_efb - model.m_ef @ w),
        vel=np.asarray(-model.c_f @ w),
        dis=np.asarray(-model.k_f @ w),
        source=source,
    )


def gains_eq52(pm: PoseModel) -> Array:
    """``K_acc`` as the paper writes it (Eq. 52): ``J_pf^T ((M_p + M_a)(J_pb - J_pf W) +
    M_ab)`` from the platform and Appendix A leg blocks of a pose model."""
    p = pm.partition
    w = np.linalg.solve(pm.linear.j_theta_f, pm.linear.j_theta_b)
    m_pa = pm.m_p + pm.legs.m_a
    return np.asarray(p.j_pf.T @ (m_pa @ (p.j_pb - p.j_pf @ w) + pm.legs.m_ab))


def k_wop(g: Gains, freq_hz: ArrayLike) -> CArray:
    """``K_wop(j w) = -w^2 K_acc + j w K_vel + K_dis`` (Eq. 50-51), per unit base motion,
    shape (n, 3, 6)."""
    s = tr.laplace(freq_hz)
    return np.asarray(s * s * g.acc + s * g.vel + g.dis)


def k_wop_blocks(model: LinearModel, freq_hz: ArrayLike) -> CArray:
    """``K_wop = U12 - U11 J_theta_f^-1 J_theta_b`` straight from the blocks of Eq. 30."""
    b = tr.blocks(model, freq_hz)
    w = np.linalg.solve(model.j_theta_f, model.j_theta_b)
    return np.asarray(b.u12 - b.u11 @ w)


@dataclass(frozen=True)
class Filters:
    """The practical controller's filters, continuous (zeros, poles, gain in rad/s):
    the high-pass in front of each integration and the low-pass ``M(s)``."""

    highpass: tuple[Array, Array, float]
    lowpass: tuple[Array, Array, float]

    @classmethod
    def from_control(cls, control: Control) -> Filters:
        """Butterworth high-pass of ``highpass_order`` at ``highpass_corner``; Chebyshev
        type II low-pass of ``lowpass_order`` with ``lowpass_attenuation`` dB from
        ``lowpass_stop`` (``scipy.signal``, analog)."""
        hp = signal.butter(
            control.highpass_order,
            2 * np.pi * control.highpass_corner,
            btype="high",
            analog=True,
            output="zpk",
        )
        lp = signal.cheby2(
            control.lowpass_order,
            control.lowpass_attenuation,
            2 * np.pi * control.lowpass_stop,
            btype="low",
            analog=True,
            output="zpk",
        )
        return cls(highpass=_zpk(hp), lowpass=_zpk(lp))

    def hp(self, freq_hz: ArrayLike) -> CArray:
        return _freqs(self.highpass, freq_hz)

    def m(self, freq_hz: ArrayLike) -> CArray:
        return _freqs(self.lowpass, freq_hz)


def _zpk(zpk: tuple[ArrayLike, ArrayLike, float]) -> tuple[Array, Array, float]:
    z, p, k = zpk
    return np.asarray(z), np.asarray(p), float(k)


def _freqs(zpk: tuple[Array, Array, float], freq_hz: ArrayLike) -> CArray:
    f = tr.check_frequencies(freq_hz)
    return np.asarray(signal.freqs_zpk(*zpk, worN=2 * np.pi * f)[1])


def zpk_at(zpk: tuple[Array, Array, float], s: ArrayLike) -> CArray:
    """A continuous filter ``k prod(s - z) / prod(s - p)`` at any complex ``s``."""
    z, p, k = zpk
    x = np.asarray(s, dtype=complex)[..., None]
    return np.asarray(k * np.prod(x - z, axis=-1) / np.prod(x - p, axis=-1))


def k_we(g: Gains, filters: Filters, freq_hz: ArrayLike) -> CArray:
    """The practical controller per unit base motion (Eq. 55 times ``s^2``):
    ``HP (K_dis + s K_vel) + M s^2 K_acc``, shape (n, 3, 6)."""
    s = tr.laplace(freq_hz)
    hp = filters.hp(freq_hz)[:, None, None]
    m = filters.m(freq_hz)[:, None, None]
    return np.asarray(hp * (g.dis + s * g.vel) + m * s * s * g.acc)


def k_we_at(g: Gains, filters: Filters | None, s: CArray) -> CArray:
    """:func:`k_we` (or :func:`k_wop` for ``filters`` None) at any complex ``s`` of shape
    (n, 1, 1)."""
    if filters is None:
        return np.asarray(s * s * g.acc + s * g.vel + g.dis)
    hp = zpk_at(filters.highpass, s)
    m = zpk_at(filters.lowpass, s)
    return np.asarray(hp * (g.dis + s * g.vel) + m * s * s * g.acc)


def active_transmissibility(model: LinearModel, k: CArray, freq_hz: ArrayLike) -> CArray:
    """``G_P + (A - G_P C) K`` (Eq. 47-49): platform rotation per measured base motion with
    ``F_f = K Q_b``, shape (n, 3, 6); ``K`` per unit base motion on the same grid."""
    b = tr.blocks(model, freq_hz)
    g = model.j_theta_b - model.j_theta_f @ np.linalg.solve(b.u11, b.u12)  # Eq. 38
    a, c = tr.plant_from_blocks(model, b)
    return np.asarray(g + (a - g @ c) @ k)


def attenuation_db(active: CArray, passive: CArray) -> Array:
    """``20 log10(sigma_max(active) / sigma_max(passive))`` per frequency [dB]: negative
    is attenuation, positive amplification."""
    sa = tr.singular_values(active)[:, 0]
    sp = tr.singular_values(passive)[:, 0]
    return tr.db(sa / sp)


# --------------------------------------------------------------------------------------
# state-space realizations (acceleration in, fine forces out)

Quad = tuple[Array, Array, Array, Array]
Zpk = tuple[Array, Array, float]


def filter_realization(zpk: tuple[ArrayLike, ArrayLike, float], *, analog: bool) -> Quad:
    """A SISO filter in state space as a cascade of first- and second-order sections
    (continuous for ``analog``, else digital; the same algebra in ``x = s`` or ``z``).

    The zeros and poles are paired as ``scipy.signal.zpk2sos`` pairs them ("nearest":
    each pole pair, the one nearest the stability boundary first, takes the nearest
    zeros), and each section is realized from its roots, not from polynomial
    coefficients: a complex pole pair ``sigma +- j omega`` is the block
    ``[[sigma, omega], [-omega, sigma]]``, a real pole a 1x1 block, so the realized poles
    are the designed ones to the last bit. (A quadratic's coefficients lose the roots of a
    pair close together: the digital 1e-4 Hz high-pass at 1e-4 s has its poles 6e-8 from
    z = 1 and a companion form put them 2.4 % off in the s-plane; a companion form of the
    whole polynomial, as ``scipy.signal.zpk2ss`` builds it, departs from the design by
    round-off growing with the order, 1e-7 of the peak at order 19.) The sections are
    connected in series (block lower-triangular ``A``), the section nearest the boundary
    last; each has unit gain where the filter passes (``s = 0`` or ``z = 1`` for a
    low-pass, ``s = inf`` or ``z = -1`` for a high-pass), the rest of the gain on the
    first, and its two input and output gains balanced."""
    z = np.atleast_1d(np.asarray(zpk[0], dtype=complex))
    p = np.atleast_1d(np.asarray(zpk[1], dtype=complex))
    k = float(zpk[2])
    if not p.size:
        return _WIRE[0], _WIRE[1], _WIRE[2], k * _WIRE[3]
    sections = _sections(z, p, analog)
    where = _pass_point(z, p, analog)
    gains = [1.0 / abs(h) if np.isfinite(h) and h != 0.0 else 1.0 for h in
             (_roots_at(zs, ps, where) for zs, ps in sections)]  # fmt: skip
    gains[0] *= k / float(np.prod(gains))
    quads = [_section(zs, ps) for zs, ps in sections]
    out = _scaled(quads[0], gains[0])
    for q, g in zip(quads[1:], gains[1:], strict=True):
        out = _series(out, _scaled(q, g))
    return out


def _sections(z: CArray, p: CArray, analog: bool) -> list[tuple[CArray, CArray]]:
    """Zeros and poles paired into sections of real coefficients: a complex pole pair
    (the upper root kept, the conjugate implied) or one real pole, each with at most as
    many zeros, the pole nearest the boundary choosing first; ordered far to near."""

    def margin(x: complex) -> float:
        return float(-x.real if analog else 1.0 - abs(x))

    def split(r: CArray) -> tuple[list[complex], list[complex]]:
        tol = 100 * np.finfo(float).eps * np.maximum(np.abs(r), 1.0)
        upper = [complex(x) for x, t in zip(r, tol, strict=True) if x.imag > t]
        real = [complex(x.real) for x, t in zip(r, tol, strict=True) if abs(x.imag) <= t]
        if 2 * len(upper) + len(real) != r.size:
            raise ParameterError("filter roots", r.tolist(), "must come in conjugate pairs")
        return upper, real

    zc, zr = split(z)
    pc, pr = split(p)
    poles = sorted([(x, 2) for x in pc] + [(x, 1) for x in pr], key=lambda e: margin(e[0]))
    out = []
    for pole, degree in poles:
        if degree == 2 and zc:
            pick = min(zc, key=lambda x: abs(x - pole))
            zc.remove(pick)
            zs = [pick, pick.conjugate()]
        else:
            zs = []
            for _ in range(degree):
                if zr:
                    pick = min(zr, key=lambda x: abs(x - pole))
                    zr.remove(pick)
                    zs.append(pick)
        ps = [pole, pole.conjugate()] if degree == 2 else [pole]
        out.append((np.asarray(zs, dtype=complex), np.asarray(ps, dtype=complex)))
    if zc or zr:
        raise ParameterError("filter zeros", z.tolist(), "more zeros than poles (improper)")
    return out[::-1]


def _section(zs: CArray, ps: CArray) -> Quad:
    """``prod(x - zs) / prod(x - ps)`` for one real pole or a complex pair ``ps = (sigma +
    j omega, conj)``: with ``y = x - sigma`` the numerator is ``(y + d_1) (y + d_2)``,
    ``d_i = sigma - z_i`` (differences of nearby roots formed first, so that a zero close
    to its pole keeps its distance), hence ``H = D + (c_1 omega + c_2 y) / (y^2 +
    omega^2)`` on ``A = [[sigma, omega], [-omega, sigma]]``, ``B = (0, 1)``."""
    sigma = ps[0].real
    d = sigma - zs
    if ps.size == 1:
        a, b = np.array([[sigma]]), np.ones((1, 1))
        if zs.size == 1:  # (y + d) / y
            return a, b, np.array([[d[0].real]]), np.ones((1, 1))
        return a, b, np.ones((1, 1)), np.zeros((1, 1))
    omega = ps[0].imag
    if zs.size == 2:  # (y + d_1)(y + d_2) - (y^2 + omega^2) = (d_1 + d_2) y + d_1 d_2 - omega^2
        r1, r0, dd = (d[0] + d[1]).real, (d[0] * d[1]).real - omega**2, 1.0
    elif zs.size == 1:
        r1, r0, dd = 1.0, d[0].real, 0.0
    else:
        r1, r0, dd = 0.0, 1.0, 0.0
    a = np.array([[sigma, omega], [-omega, sigma]])
    return a, np.array([[0.0], [1.0]]), np.array([[r0 / omega, r1]]), np.array([[dd]])


def _pass_point(z: CArray, p: CArray, analog: bool) -> complex:
    """Where the filter passes: whichever of ``s = 0, inf`` (``z = 1, -1``) its gain is
    larger at, compared in logarithms (a product of 40 factors over- or underflows)."""
    if analog:
        at_zero = _log_gain(z, p, 0.0)
        at_inf = 0.0 if z.size == p.size else -np.inf  # relative to |k|, like at_zero
        return complex("inf") if at_inf > at_zero else 0.0
    return -1.0 if _log_gain(z, p, -1.0) > _log_gain(z, p, 1.0) else 1.0


def _log_gain(z: CArray, p: CArray, x: complex) -> float:
    """``log |prod(x - z) / prod(x - p)|`` (``-inf`` at a zero)."""
    with np.errstate(divide="ignore"):
        return float(np.sum(np.log(np.abs(x - z))) - np.sum(np.log(np.abs(x - p))))


def _roots_at(zs: CArray, ps: CArray, x: complex) -> complex:
    """A section's ``prod(x - zs) / prod(x - ps)``; at ``x = inf`` its limit."""
    if np.isinf(x):
        return 1.0 if zs.size == ps.size else 0.0
    return complex(np.prod(x - zs) / np.prod(x - ps))


def _scaled(q: Quad, g: float) -> Quad:
    """``g`` times a section, its state scaled so that ``|B| = |C|``."""
    a, b, c, d = q
    nb, nc = float(np.linalg.norm(b)), float(np.linalg.norm(c * g))
    t = np.sqrt(nc / nb) if nb > 0.0 and nc > 0.0 else 1.0
    return a, b * t, c * g / t, d * g


def _series(first: Quad, second: Quad) -> Quad:
    """``second`` after ``first`` (SISO quadruples on one time base); the states are
    ``first``'s, then ``second``'s."""
    a1, b1, c1, d1 = first
    a2, b2, c2, d2 = second
    n1, n2 = a1.shape[0], a2.shape[0]
    a = np.block([[a1, np.zeros((n1, n2))], [b2 @ c1, a2]])
    return a, np.vstack([b1, b2 @ d1]), np.hstack([d2 @ c1, c2]), d2 @ d1


def _pad(c: Array, before: int, after: int) -> Array:
    return np.hstack([np.zeros((c.shape[0], before)), c, np.zeros((c.shape[0], after))])


def _channel(hp: Quad, integrator: Quad, lowpass: Quad) -> tuple[Array, Array, Array, Array]:
    """One acceleration channel: states (high-pass, first integral, second integral,
    low-pass); outputs the displacement, velocity and filtered acceleration branches."""
    vel = _series(hp, integrator)
    dis = _series(vel, integrator)
    n_dis, n_vel, n_lp = dis[0].shape[0], vel[0].shape[0], lowpass[0].shape[0]
    a = np.block([[dis[0], np.zeros((n_dis, n_lp))], [np.zeros((n_lp, n_dis)), lowpass[0]]])
    b = np.vstack([dis[1], lowpass[1]])
    c = np.vstack(
        [
            _pad(dis[2], 0, n_lp),
            _pad(vel[2], 0, n_dis - n_vel + n_lp),
            _pad(lowpass[2], n_dis, 0),
        ]
    )
    d = np.vstack([dis[3], vel[3], lowpass[3]])
    return a, b, c, d


def _assemble(g: Gains, channel: tuple[Array, Array, Array, Array]) -> Quad:
    """Six copies of ``channel``, one per base-acceleration component, combined into the
    fine forces ``K_dis dis + K_vel vel + K_acc acc``."""
    a1, b1, c1, d1 = channel
    n1 = a1.shape[0]
    branch_gains = (g.dis, g.vel, g.acc)
    c = np.zeros((3, 6 * n1))
    d = np.zeros((3, 6))
    for j in range(6):
        for row, k in enumerate(branch_gains):
            c[:, j * n1 : (j + 1) * n1] += np.outer(k[:, j], c1[row])
            d[:, j] += k[:, j] * d1[row, 0]
    return np.asarray(np.kron(np.eye(6), a1)), np.asarray(np.kron(np.eye(6), b1)), c, d


_WIRE: Quad = (np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.ones((1, 1)))
_INTEGRATOR: Quad = (np.zeros((1, 1)), np.ones((1, 1)), np.ones((1, 1)), np.zeros((1, 1)))


def controller_state_space(g: Gains, filters: Filters | None) -> StateSpace:
    """The controller as a continuous model from the base acceleration (6) to the fine
    forces (3): Eq. 55 with ``filters``, or the ideal controller with ``None`` (plain
    integrations and the acceleration itself: ``K_wop`` acting on the acceleration)."""
    if filters is None:
        channel = _channel(_WIRE, _INTEGRATOR, _WIRE)
    else:
        channel = _channel(
            filter_realization(filters.highpass, analog=True),
            _INTEGRATOR,
            filter_realization(filters.lowpass, analog=True),
        )
    a, b, c, d = _assemble(g, channel)
    return StateSpace(
        a=a, b=b, c=c, d=d,
        inputs=(("base_acc", 6),), outputs=(("fine_force", 3),),
        states=tuple(f"controller_{k}" for k in range(a.shape[0])),
    )  # fmt: skip


def discrete_filters(control: Control, dt: float) -> tuple[Zpk, Zpk]:
    """The practical controller's filters designed digitally at the step ``dt`` [s]:
    ``scipy.signal`` maps the analog prototypes by the bilinear transform with the band
    edges prewarped, so the high-pass corner and the low-pass stop-band edge fall exactly
    where the design puts them; zeros, poles and gain of the high-pass and the low-pass."""
    fs = 1.0 / dt
    if not control.lowpass_stop < fs / 2.0:
        raise ParameterError(
            "control.lowpass_stop", control.lowpass_stop, f"must be below Nyquist, {fs / 2:g} Hz"
        )
    hp = signal.butter(
        control.highpass_order, control.highpass_corner, btype="high", fs=fs, output="zpk"
    )
    lp = signal.cheby2(
        control.lowpass_order,
        control.lowpass_attenuation,
        control.lowpass_stop,
        btype="low",
        fs=fs,
        output="zpk",
    )
    return _zpk(hp), _zpk(lp)


def trapezoidal_integrator(dt: float) -> Quad:
    """``T/2 (z + 1)/(z - 1)``: ``s_(k+1) = s_k + T u_k``, ``y_k = s_k + T/2 u_k``."""
    return np.ones((1, 1)), dt * np.ones((1, 1)), np.ones((1, 1)), 0.5 * dt * np.ones((1, 1))


class DiscreteFeedforward(Controller):
    """The practical controller (Eq. 55) in discrete time, a
    :class:`~psm.control.base.Controller`: the measured base acceleration through the
    digital filters of :func:`discrete_filters` and trapezoidal integrations (bilinear,
    like the filters). With ``ideal`` the measured base displacement, velocity and
    acceleration go straight into ``K_dis``, ``K_vel``, ``K_acc``: no filter, the engine's
    floor. :func:`lowpass_phase_error` says what the discretization does to ``M``.

    Its realization (:meth:`realization`) reads ``base_acc`` (6) through the
    ``6 x (filter and integrator states)`` of :func:`_assemble`; the ideal one reads
    ``base``, ``base_velocity`` and ``base_acc`` through the static ``[K_dis K_vel K_acc]``
    (its states inert)."""

    def __init__(self, g: Gains, control: Control, dt: float, *, ideal: bool = False) -> None:
        check_gains(g)
        self.gains = g
        self.ideal = ideal
        self.dt = dt
        self.control = control
        self.reads = (
            (("base", 6), ("base_velocity", 6), ("base_acc", 6)) if ideal else (("base_acc", 6),)
        )
        self.filters = discrete_filters(control, dt)
        hp, lp = self.filters
        self.ad, self.bd, self.cd, self.dd = _assemble(
            g,
            _channel(
                filter_realization(hp, analog=False),
                trapezoidal_integrator(dt),
                filter_realization(lp, analog=False),
            ),
        )
        self.x = np.zeros(self.ad.shape[0])
        self.k = np.hstack([g.dis, g.vel, g.acc])

    def reset(self) -> None:
        self.x[:] = 0.0

    def realization(self) -> DiscreteStateSpace:
        """``x_(k+1) = Ad x_k + Bd a_k``, ``F_k = Cd x_k + Dd a_k`` on the measured base
        acceleration; for ``ideal`` the static gains on ``(base, base_velocity,
        base_acc)``."""
        if self.ideal:
            # non-minimal: the filter bank's states, inert (A = B = C = 0), as the loop of
            # the ideal controller has always carried them; a minimal realization (no state)
            # moves the linear loop's results in the last bits (a 32- instead of a 110-
            # state recursion at the reference's pose)
            m = self.ad.shape[0]
            return DiscreteStateSpace(
                np.zeros((m, m)), np.zeros((m, 18)), np.zeros((3, m)), self.k, self.dt,
                self.reads, FORCES,
            )  # fmt: skip
        return DiscreteStateSpace(self.ad, self.bd, self.cd, self.dd, self.dt, self.reads, FORCES)

    def continuous(self) -> StateSpace:
        """The continuous prototype (:func:`controller_state_space`): analog filters of the
        same design, or none for ``ideal``."""
        return controller_state_space(
            self.gains, None if self.ideal else Filters.from_control(self.control)
        )

    def step(self, m: object) -> Array:
        if self.ideal:
            meas = np.concatenate([m.base, m.base_velocity, m.base_acceleration])  # type: ignore[attr-defined]
            return np.asarray(self.k.dot(meas))
        a = m.base_acceleration  # type: ignore[attr-defined]
        # ndarray.dot: the products of ``@`` (the same BLAS calls) at half its call cost
        f = self.cd.dot(self.x) + self.dd.dot(a)
        self.x = self.ad.dot(self.x) + self.bd.dot(a)
        return np.asarray(f)

    def frequency_response(self, freq_hz: ArrayLike) -> CArray:
        """``K_d(e^(j w dt))`` per unit base acceleration, (n, 3, 6): ``K_dis HP I^2 +
        K_vel HP I + K_acc M`` with the digital filters and ``I = dt/2 (z + 1)/(z - 1)``
        (every channel alike, so scalar responses suffice)."""
        w = 2 * np.pi * tr.check_frequencies(freq_hz) * self.dt
        z = np.exp(1j * w)
        hp, lp = self.filters
        h_hp = signal.freqz_zpk(*hp, worN=w)[1]
        h_m = signal.freqz_zpk(*lp, worN=w)[1]
        integ = 0.5 * self.dt * (z + 1.0) / (z - 1.0)
        g = self.gains
        return np.asarray(
            (h_hp * integ * integ)[:, None, None] * g.dis
            + (h_hp * integ)[:, None, None] * g.vel
            + h_m[:, None, None] * g.acc
        )


def check_gains(g: Gains) -> None:
    for name in ("acc", "vel", "dis"):
        k = getattr(g, name)
        if k.shape != (3, 6) or not np.all(np.isfinite(k)):
            raise ParameterError(f"gains.{name}", np.shape(k), "expected a finite (3, 6) matrix")


def lowpass_phase_error(control: Control, dt: float, freq_hz: ArrayLike) -> Array:
    """Phase of the digital low-pass over the analog ``M(j w)`` [deg] (bilinear with the
    stop-band edge prewarped: zero there, growing below it)."""
    f = tr.check_frequencies(freq_hz)
    _, lp = discrete_filters(control, dt)
    digital = signal.freqz_zpk(*lp, worN=2 * np.pi * f * dt)[1]
    analog = Filters.from_control(control).m(f)
    return np.asarray(np.degrees(np.angle(digital / analog)))


def sampled_controller(ctrl: DiscreteFeedforward, freq_hz: ArrayLike) -> CArray:
    """The discrete controller as an engine runs it, per unit base motion (n, 3, 6): the
    measured acceleration is the mean over the last step (the velocity difference,
    :mod:`psm.signals.timedomain`), the force is held over the next one, so
    ``K_eff = avg(s) K_d(e^(s dt)) avg(s) s^2``, ``avg`` of :func:`step_average`; for the
    ideal controller, whose displacement and velocity are sampled, ``avg(s) (K_dis + s
    K_vel + avg(s) s^2 K_acc)``. Valid below the Nyquist frequency (aliasing ignored)."""
    s = tr.laplace(freq_hz)
    avg = step_average(freq_hz, ctrl.dt)
    g = ctrl.gains
    if ctrl.ideal:
        return np.asarray(avg * (g.dis + s * g.vel + avg * s * s * g.acc))
    return np.asarray(avg * ctrl.frequency_response(freq_hz) * avg * s * s)


def closed_loop_wrench_response(
    model: LinearModel, k: CArray, freq_hz: ArrayLike
) -> tuple[CArray, CArray]:
    """Platform rotation (n, 3, 6) and base motion (n, 6, 6) per support wrench (base
    origin, base axes) with the loop closed, ``F_f = K Q_b``: ``Q_b = (E - C K)^-1 Q_b0``,
    ``theta_p = G_P Q_b + (A - G_P C) K Q_b`` (Eq. 47-49), ``Q_b0`` the passive base motion
    (:func:`psm.model.transmissibility.wrench_response`)."""
    _, base0 = tr.wrench_response(model, freq_hz)
    _, c = tr.plant(model, freq_hz)
    base = np.linalg.solve(np.eye(6) - c @ k, base0)
    return np.asarray(active_transmissibility(model, k, freq_hz) @ base), np.asarray(base)
