"""Stability of the internal positive feedback loop (paper Sec. 3.2.2 and 4.2, Eq. 56-64;
docs/conventions.md, section "Stability").

The fine forces move the support module and the controller measures that motion (Eq.
47-49): ``Q_b = Q_b0 + C F_f`` and ``F_f = e^(-s tau) K Q_b``, so

    Q_b = (E6 - L)^-1 Q_b0,     L(s) = e^(-s tau) C(s) K(s)                           (56)

with ``K = K_wop`` (Eq. 50, the ideal controller), ``K_we`` (Eq. 55, the paper's) and
``tau`` the loop delay of the design. This is a *positive* feedback: the closed-loop poles
are the zeros of ``det(E6 - L(s))``, and on the characteristic loci (the eigenvalues of
``L(j w)``) the critical point is ``+1``. ``L = C K`` has rank 3; its nonzero eigenvalues
are those of ``K C`` (3 x 3), which is what is computed.

Nominal loop (Eq. 56-57). With ``K_wop`` and no delay, ``z = d_f + W q_b`` (``W =
J_theta_f^-1 J_theta_b``) obeys ``U11 z = 0`` whatever the base does, so the closed loop
is block triangular: its poles are the roots of ``det(s^2 M_ef + s C_f + K_f)`` (Eq. 57)
together with those of the support module moving with the platform held still,
``det(s^2 (M_b22 - M_b21 (M_eb - M_ebf W)^-1 M_b12) + s C_bm + K_bm)`` and the rigid-body
zeros (:func:`held_support_roots`; the paper's Eq. 56 has ``U22 = s^2 M_eb``, no support
modes, and so only Eq. 57). ``S = (E6 - C K_wop)^-1`` and ``T = E6 - S`` (Eq. 61), which
Eq. 63 writes as ``(I - Y W)^-1 (-Y J_theta_f^-1) G_P`` (``Y = U22^-1 U21``) and Eq. 64
bounds by the product of the two factors' largest singular values.

Practical loop (Eq. 55 with the delay). The open loop is stable (damped suspension and
support modes, stable filters; ``s^2 C(s)`` and ``K_we(s) / s^2`` are finite at ``s =
0``), so by the generalized Nyquist criterion the loop is stable if and only if
``det(E6 - L(j w))`` does not encircle the origin as ``w`` runs over the real axis
(:func:`nyquist`). Margins are read on the characteristic loci: gain crossovers where a
locus has modulus 1, its phase there, and the delay margin, the smallest extra delay
that turns a locus at a gain crossover onto ``+1`` (:func:`delay_margin`). The paper reads
its Fig. 10 against ``-1`` (phase crossover at -180 deg); :func:`margins` gives both
readings.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.control import feedforward as ff
from psm.errors import ParameterError
from psm.model import transmissibility as tr
from psm.model.dynamics import LinearModel
from psm.signals.statespace import StateSpace

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]
#: A loop: ``K C e^(-s tau)`` (n, 3, 3) at complex ``s`` of shape (n, 1, 1).
LoopFn = Callable[[CArray], CArray]

#: Largest phase step of ``det(E6 - L)`` between neighbouring grid points [rad]: below
#: pi the unwrapped phase, and so the winding number, is unambiguous; pi/8 leaves room for
#: the curvature of a lightly damped resonance between two points.
MAX_PHASE_STEP = np.pi / 8
#: Grid refinements (each halves the log spacing where the step is too large).
MAX_REFINEMENTS = 40
#: Largest locus modulus allowed at the upper end of a Nyquist grid [-] (and at the lower
#: end unless the loop is static there, :func:`nyquist`). Beyond the grid every factor
#: ``1 - lambda_i`` of ``det(E3 - L)`` then stays in the right half-plane, its phase
#: within ``arcsin |lambda_i|`` of zero: three factors turn the phase of ``det`` by less
#: than ``3 arcsin(1/2) = pi/2`` between the grid's last point and ``f = inf`` (and
#: between ``f = 0``, where ``det`` is real, and its first point), which is what the
#: winding count needs (:func:`winding`: the start read against the real axis, the end
#: rounded to whole turns).
TAIL_GAIN = 0.5
#: The lower end of a Nyquist grid counts as static when no pole of the loop (but those
#: at the origin) lies below this multiple of it [-]: a decade below every pole the loop
#: has reached its value at ``f = 0`` up to terms of order ``f / f_pole``.
STATIC_DECADE = 10.0
#: Poles below this fraction of the largest one count as at the origin [-]: the
#: eigenvalues of a realization are exact to ~1e-16 of its norm (the rigid-body zeros of
#: the engines' linearizations compute as 1e-18 to 2e-13 1/s); 1e-9 of the largest pole
#: (1e-5 1/s or less here) keeps them apart from every pole of the loop's physics, the
#: lowest of which is the high-pass at 1e-4 Hz.
ORIGIN = 1e-9


# --------------------------------------------------------------------------------------
# the nominal loop


def realization(model: LinearModel) -> StateSpace:
    """Eq. 25 as a first-order model: states ``(q, q')`` in ``(d_f, q_b, x_m)``; inputs
    the support wrench (generalized force on ``q_b``, base origin and axes) and the fine
    forces; outputs the platform rotation, the base motion and the base acceleration."""
    m, c, k = tr.mass_damping_stiffness(model)
    n = m.shape[0]
    b_q = np.zeros((n, 9))
    b_q[3:9, :6] = np.eye(6)
    b_q[:3, 6:] = np.eye(3)
    mi = np.linalg.inv(m)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-mi @ k, -mi @ c]])
    b = np.vstack([np.zeros((n, 9)), mi @ b_q])
    theta = np.zeros((3, n))
    theta[:, :3], theta[:, 3:9] = model.j_theta_f, model.j_theta_b
    base = np.zeros((6, n))
    base[:, 3:9] = np.eye(6)
    zeros = np.zeros((9, n))
    cc = np.vstack([np.hstack([theta, zeros[:3]]), np.hstack([base, zeros[:6]]), a[n + 3 : n + 9]])
    d = np.vstack([np.zeros((9, 9)), b[n + 3 : n + 9]])
    states = tuple(f"q{i}" for i in range(n)) + tuple(f"rate_q{i}" for i in range(n))
    return StateSpace(
        a=a, b=b, c=cc, d=d,
        inputs=(("wrench", 6), ("fine_force", 3)),
        outputs=(("platform", 3), ("base", 6), ("base_acc", 6)),
        states=states,
    )  # fmt: skip


def eq57_roots(model: LinearModel) -> CArray:
    """The roots of ``det(s^2 M_ef + s C_f + K_f) = 0`` (Eq. 57), six."""
    mi = np.linalg.inv(model.m_ef)
    a = np.block([[np.zeros((3, 3)), np.eye(3)], [-mi @ model.k_f, -mi @ model.c_f]])
    return np.asarray(np.linalg.eigvals(a))


def held_support_roots(model: LinearModel) -> CArray:
    """The other nonzero poles of the nominal closed loop: the support-module modes with
    the platform held still by the ideal controller, the roots of ``det(s^2 (M_b22 -
    M_b21 (M_eb - M_ebf W)^-1 M_b12) + s C_bm + K_bm)``, two per array mode (none on a
    rigid support module)."""
    sm = model.support
    if not sm.modes:
        return np.zeros(0, dtype=complex)
    w = np.linalg.solve(model.j_theta_f, model.j_theta_b)
    held = model.m_eb - model.m_efb.T @ w
    mass = sm.m_b22 - sm.m_b12.T @ np.linalg.solve(held, sm.m_b12)
    mi = np.linalg.inv(mass)
    nm = sm.modes
    a = np.block([[np.zeros((nm, nm)), np.eye(nm)], [-mi @ sm.k_bm, -mi @ sm.c_bm]])
    return np.asarray(np.linalg.eigvals(a))


def nominal_closed_loop(plant: StateSpace, g: ff.Gains) -> StateSpace:
    """``plant`` (inputs ``fine_force``, outputs ``base_acc``) closed with the ideal
    controller ``K_wop`` acting on the measured base acceleration (plain integrations,
    :func:`psm.control.feedforward.controller_state_space` without filters)."""
    return plant.feedback(ff.controller_state_space(g, None), "fine_force", "base_acc")


def physical_poles(closed: StateSpace, zeros: int) -> CArray:
    """The poles of ``closed`` without its ``zeros`` eigenvalues at the origin (rigid-body
    motions and the ideal controller's integrators), sorted by imaginary then real part."""
    ev = np.linalg.eigvals(closed.a)
    keep = np.sort(np.argsort(np.abs(ev))[zeros:])
    return sort_roots(ev[keep])


def sort_roots(r: ArrayLike) -> CArray:
    x = np.asarray(r, dtype=complex)
    return x[np.lexsort((x.real, np.round(x.imag, 6)))]


def match_roots(a: ArrayLike, b: ArrayLike) -> float:
    """Largest distance between two root sets of the same size, each root of ``a`` paired
    with its nearest unused one of ``b`` (greedy, nearest first), relative to its size."""
    x, y = list(np.asarray(a, dtype=complex)), list(np.asarray(b, dtype=complex))
    if len(x) != len(y):
        raise ParameterError("roots", (len(x), len(y)), "the two sets must be equally large")
    worst = 0.0
    while x:
        d = np.abs(np.subtract.outer(np.asarray(x), np.asarray(y)))
        i, j = np.unravel_index(int(np.argmin(d)), d.shape)
        worst = max(worst, float(d[i, j]) / max(abs(x[i]), 1e-300))
        x.pop(int(i))
        y.pop(int(j))
    return worst


def sensitivity(model: LinearModel, g: ff.Gains, freq_hz: ArrayLike) -> CArray:
    """``S = (E6 - C K_wop)^-1`` (Eq. 56), shape (n, 6, 6)."""
    _, c = tr.plant(model, freq_hz)
    return np.asarray(np.linalg.inv(np.eye(6) - c @ ff.k_wop(g, freq_hz)))


def complementary(model: LinearModel, freq_hz: ArrayLike) -> CArray:
    """``T`` in the closed form of Eq. 63, ``(I - Y W)^-1 (-Y J_theta_f^-1) G_P``, with
    the gains of ``model`` itself (nominal)."""
    y = tr.mobility(model, freq_hz)
    w = np.linalg.solve(model.j_theta_f, model.j_theta_b)
    left = np.linalg.solve(np.eye(6) - y @ w, -y @ np.linalg.inv(model.j_theta_f))
    return np.asarray(left @ tr.g_p(model, freq_hz))


def small_gain_bound(model: LinearModel, freq_hz: ArrayLike) -> Array:
    """The right-hand side of Eq. 64: ``sigma((I - Y W)^-1 (-Y J_theta_f^-1))
    sigma(G_P)`` per frequency."""
    y = tr.mobility(model, freq_hz)
    w = np.linalg.solve(model.j_theta_f, model.j_theta_b)
    left = np.linalg.solve(np.eye(6) - y @ w, -y @ np.linalg.inv(model.j_theta_f))
    return np.asarray(
        tr.singular_values(left)[:, 0] * tr.singular_values(tr.g_p(model, freq_hz))[:, 0]
    )


# --------------------------------------------------------------------------------------
# the practical loop


def check_delay(delay: float) -> float:
    d = float(delay)
    if not np.isfinite(d) or d < 0.0:
        raise ParameterError("delay", delay, "must be finite and not negative [s]")
    return d


def loop_fn(model: LinearModel, g: ff.Gains, filters: ff.Filters | None, delay: float) -> LoopFn:
    """``s -> e^(-s tau) K(s) C(s)`` (3 x 3): the loop of the plant ``model`` with the
    controller of gains ``g`` and ``filters`` (None: the ideal ``K_wop``) and the delay."""
    tau = check_delay(delay)

    def fn(s: CArray) -> CArray:
        _, c = tr.plant_from_blocks(model, tr.blocks_at(model, s))
        return np.asarray(np.exp(-s * tau) * (ff.k_we_at(g, filters, s) @ c))

    return fn


def sampled_loop_fn(k_c: Callable[[Array], CArray], delay: float) -> Callable[[Array], CArray]:
    """A loop known on the imaginary axis only (``f -> K C`` at ``s = 2 pi j f``, e.g. from
    an engine's linear model) with the delay: for :func:`nyquist` and :func:`margins`."""
    tau = check_delay(delay)

    def fn(f: Array) -> CArray:
        return np.asarray(np.exp(-2j * np.pi * f * tau)[:, None, None] * k_c(f))

    return fn


def on_axis(fn: LoopFn) -> Callable[[Array], CArray]:
    return lambda f: fn(tr.laplace(f))


@dataclass(frozen=True)
class Nyquist:
    """The generalized Nyquist test on a refined grid: ``det(E - sign L)`` and the number
    of times it encircles the origin (counter-clockwise positive) as ``w`` runs from
    ``-inf`` to ``inf``; with a stable open loop the closed loop has ``-encirclements``
    poles in the right half-plane (clockwise encirclements)."""

    freq: Array
    det: CArray
    encirclements: int
    critical: float  # +1 (this loop) or -1 (the paper's reading)
    closest: float  # smallest |det| on the grid: how near the loop comes to the boundary
    tail_gain: float  # largest locus modulus at the grid's two ends (TAIL_GAIN)

    @property
    def stable(self) -> bool:
        return self.encirclements == 0


def resonance_grid(poles: ArrayLike, f_lo: float, f_hi: float) -> Array:
    """Frequencies [Hz] that resolve each lightly damped pole ``p`` in ``f_lo``-``f_hi``:
    41 points across ten half-power widths either side (steps of half a half-width,
    ``zeta |p| / 2``), where a loop's phase turns fastest. A grid alone can step over a
    resonance narrower than its spacing, and with it a whole turn of ``det(E - L)``."""
    p = np.asarray(poles, dtype=complex)
    p = p[(p.imag > 0) & (np.abs(p) > 0)]
    fp = np.abs(p) / (2 * np.pi)
    zeta = np.maximum(-p.real / np.abs(p), 1e-9)
    keep = (fp > f_lo) & (fp < f_hi) & (zeta < 0.3)
    out = (fp[keep, None] * (1.0 + zeta[keep, None] * np.linspace(-10.0, 10.0, 41))).ravel()
    return np.asarray(out[(out > f_lo) & (out < f_hi)])


def open_loop_poles(model: LinearModel, g: ff.Gains, filters: ff.Filters | None) -> CArray:
    """The poles of the loop ``K C``: the plant's (Eq. 25, :func:`realization`) and the
    controller's (:func:`psm.control.feedforward.controller_state_space`)."""
    plant = np.linalg.eigvals(realization(model).a)
    ctrl = np.linalg.eigvals(ff.controller_state_space(g, filters).a)
    return np.asarray(np.r_[plant, ctrl], dtype=complex)


def nyquist(
    fn: Callable[[Array], CArray],
    f_lo: float,
    f_hi: float,
    *,
    critical: float = 1.0,
    points: int = 4000,
    poles: ArrayLike | None = None,
) -> Nyquist:
    """Winding number of ``det(E3 - L / critical)`` (critical point ``+1``: the loop's;
    ``-1``: the negative-feedback reading) over ``f_lo``-``f_hi`` [Hz], on a log grid
    refined until no phase step exceeds :data:`MAX_PHASE_STEP`. Above ``f_hi`` the loop
    must be small: its largest locus modulus at the grid's end below :data:`TAIL_GAIN`;
    below ``f_lo`` small too, or static (:data:`STATIC_DECADE`); else this raises
    :class:`~psm.errors.ParameterError` (:attr:`Nyquist.tail_gain` reports the ends); the
    negative frequencies mirror the positive ones
    (a real system), so the winding is twice that of the half line. The phase of ``det``
    at ``f = 0`` is 0 or pi (a real matrix), so the half line starts from the real axis.
    ``poles`` (the loop's own, :func:`open_loop_poles`) add :func:`resonance_grid`: the
    refinement only sees steps between samples, and a resonance narrower than the grid
    can turn the phase by a whole turn between two of them."""
    if not 0.0 < f_lo < f_hi or not np.isfinite(f_hi):
        raise ParameterError("frequency range", (f_lo, f_hi), "need 0 < f_lo < f_hi < inf")
    if critical not in (1.0, -1.0):
        raise ParameterError("critical", critical, "must be +1 or -1")
    f = np.logspace(np.log10(f_lo), np.log10(f_hi), points)
    if poles is not None:
        f = np.unique(np.r_[f, resonance_grid(poles, f_lo, f_hi)])
    det = np.linalg.det(np.eye(3) - fn(f) / critical)
    for _ in range(MAX_REFINEMENTS):
        step = np.abs(np.angle(det[1:] / det[:-1]))
        bad = np.flatnonzero(step > MAX_PHASE_STEP)
        if not bad.size:
            break
        mid = np.sqrt(f[bad] * f[bad + 1])
        f = np.insert(f, bad + 1, mid)
        det = np.insert(det, bad + 1, np.linalg.det(np.eye(3) - fn(mid) / critical))
    else:
        raise ParameterError(
            "frequency grid", f.size, "the phase of det(E - L) does not settle: a loop pole "
            "or zero on the imaginary axis?",
        )  # fmt: skip
    # every phase step is now below MAX_PHASE_STEP: the samples count the winding
    count = winding(det)
    if count is None:  # pragma: no cover - the loop above leaves no step that large
        raise ParameterError("frequency grid", f.size, "a phase step above MAX_PHASE_STEP")
    ends = np.max(np.abs(np.linalg.eigvals(fn(f[[0, -1]]))), axis=1)
    if ends[1] >= TAIL_GAIN:
        raise ParameterError(
            "frequency range", (f_lo, f_hi),
            f"the loop's largest locus modulus at the grid's upper end is {ends[1]:.3g}: it "
            f"must be below {TAIL_GAIN:g} there (TAIL_GAIN), else a turn beyond is missed",
        )  # fmt: skip
    if ends[0] >= TAIL_GAIN and not _static_below(det[0], f_lo, poles):
        raise ParameterError(
            "frequency range", (f_lo, f_hi),
            f"the loop's largest locus modulus at the grid's lower end is {ends[0]:.3g} and "
            "the loop is not static there: start the grid where it is below "
            f"{TAIL_GAIN:g} (TAIL_GAIN) or a decade below its poles (STATIC_DECADE)",
        )  # fmt: skip
    tail = float(ends.max())
    return Nyquist(
        freq=f,
        det=det,
        encirclements=count,
        critical=critical,
        closest=float(np.min(np.abs(det))),
        tail_gain=tail,
    )


def winding(det: CArray) -> int | None:
    """Encirclements of the origin by ``det(E - L)`` over the whole imaginary axis from its
    samples on a positive-frequency grid (the start taken against the real axis, on which
    ``det`` lies at ``f = 0``; :func:`nyquist` counts with it); ``None`` where a phase step
    exceeds :data:`MAX_PHASE_STEP` (the grid is too coarse to count)."""
    steps = np.angle(det[1:] / det[:-1])
    if np.max(np.abs(steps)) > MAX_PHASE_STEP:
        return None
    start = np.angle(det[0] * np.sign(det[0].real or 1.0))
    return round(2 * (start + float(np.sum(steps))) / (2 * np.pi))


def _static_below(det0: complex, f_lo: float, poles: ArrayLike | None) -> bool:
    """Whether a loop is at its static value below ``f_lo`` [Hz]: ``det`` there still on
    the real axis (within :data:`MAX_PHASE_STEP`, where it lies at ``f = 0``) and, given
    the loop's ``poles``, none but those at the origin (:data:`ORIGIN`) below
    ``STATIC_DECADE * f_lo``."""
    off_axis = abs(float(np.angle(det0 * np.sign(det0.real or 1.0))))
    if off_axis > MAX_PHASE_STEP:
        return False
    if poles is None:
        return True
    p = np.abs(np.asarray(poles, dtype=complex)) / (2 * np.pi)
    at_origin = p <= ORIGIN * float(p.max(initial=0.0))
    return bool(np.all(at_origin | (p > STATIC_DECADE * f_lo)))


def loci(fn: Callable[[Array], CArray], f: Array) -> CArray:
    """The characteristic loci: eigenvalues of the loop on ``f``, by decreasing modulus,
    shape (n, 3)."""
    lam = np.linalg.eigvals(fn(f))
    order = np.argsort(-np.abs(lam), axis=1)
    return np.asarray(np.take_along_axis(lam, order, axis=1))


def loop_matrix_fn(
    model: LinearModel, g: ff.Gains, filters: ff.Filters | None, delay: float
) -> LoopFn:
    """``s -> e^(-s tau) C(s) K(s)`` (6 x 6): the loop broken at the measured base motion,
    as the paper writes it (``S = (E6 - C K)^-1``, Eq. 56; its "open-loop transfer
    function matrix", Sec. 4.2). Its nonzero eigenvalues are those of :func:`loop_fn`'s
    ``K C``; its elements are what the paper plots (Fig. 10 shows the (1, 1) element)."""
    tau = check_delay(delay)

    def fn(s: CArray) -> CArray:
        _, c = tr.plant_from_blocks(model, tr.blocks_at(model, s))
        return np.asarray(np.exp(-s * tau) * (c @ ff.k_we_at(g, filters, s)))

    return fn


def loop_element(
    fn: Callable[[Array], CArray], row: int = 0, column: int = 0
) -> Callable[[Array], CArray]:
    """One element ``h`` of a loop matrix (on the imaginary axis, ``f -> (n, m, m)``) as the
    3 x 3 loop ``diag(h, 0, 0)``, so that :func:`nyquist` counts the encirclements of the
    critical point by ``h`` alone (``det(E3 - diag(h, 0, 0) / c) = 1 - h / c``) and
    :func:`margins` reads its crossovers (its loci are ``h``, 0, 0). The paper's reading of
    Fig. 10 is this scalar test on the (1, 1) element against ``-1``."""

    def element(f: Array) -> CArray:
        h = fn(f)[:, row, column]
        out = np.zeros((h.shape[0], 3, 3), dtype=complex)
        out[:, 0, 0] = h
        return out

    return element


@dataclass(frozen=True)
class Crossover:
    freq: float  # [Hz]
    phase_deg: float  # phase of the locus there, wrapped to (-180, 180]
    locus: int  # which locus by modulus (0 the largest)


@dataclass(frozen=True)
class Margins:
    """What the characteristic loci show: gain crossovers, the frequencies where the
    largest locus crosses the real axis on the side of ``+1`` (0 deg) and of ``-1``
    (-180 deg, the paper's phase crossover) with modulus above one (refined by
    :func:`_zeros`), the phase margin to ``+1`` (the smallest angle between a locus at a
    gain crossover and ``+1``, negative if the loop is unstable) and, for the paper's
    reading, to ``-1`` (negative if that reading's Nyquist test fails); the largest locus
    modulus and where."""

    gain_crossovers: tuple[Crossover, ...]
    phase_crossovers_0: tuple[float, ...]
    phase_crossovers_180: tuple[float, ...]
    phase_margin_deg: float
    phase_margin_paper_deg: float
    peak_gain: float
    peak_freq: float


#: The search for a peak or dip of a locus modulus between two samples looks at sampled
#: extrema within this factor of one [-]: on a grid with the resonance points of the
#: loop's poles (steps of a quarter of a resonance's half-power width there, where the
#: modulus between two samples rises at most a few per cent above the larger) and of
#: 0.6 % elsewhere (where the loci vary over octaves), no extremum sampled further from
#: one can cross it.
EXTREMUM_REACH = 2.0


#: A bracketed zero is refined to this width in log frequency [-] (``xtol`` of
#: ``scipy.optimize.brentq``; about the relative width in frequency).
ZERO_XTOL = 1e-10


def _zeros(g: Callable[[Array], Array], a: ArrayLike, b: ArrayLike) -> Array:
    """Zeros of ``g`` (vectorized, called here one frequency at a time) bracketed by the
    frequencies ``a < b`` [Hz]: ``scipy.optimize.brentq`` on log frequency, to
    :data:`ZERO_XTOL`. The brackets are sign changes of ``g``'s samples; should a fresh
    evaluation at an end not see the change (a sample at a zero, within round-off), the
    zero is that end."""
    from scipy.optimize import brentq

    def h(x: float) -> float:
        return float(g(np.exp(np.array([x])))[0])

    out = []
    for lo, hi in zip(np.log(np.asarray(a, dtype=float)).tolist(),
                      np.log(np.asarray(b, dtype=float)).tolist(), strict=True):  # fmt: skip
        h_lo, h_hi = h(lo), h(hi)
        if h_lo * h_hi > 0.0:
            out.append(lo if abs(h_lo) <= abs(h_hi) else hi)
        else:
            out.append(float(brentq(h, lo, hi, xtol=ZERO_XTOL)))
    return np.exp(np.array(out, dtype=float))


def extremum(g: Callable[[Array], Array], a: Array, b: Array, sign: Array) -> Array:
    """The frequency in each ``a``-``b`` [Hz] where ``sign * g`` is largest: a golden
    section search in log frequency (vectorized), to 1e-10 of the log width."""
    lo, hi = np.log(a), np.log(b)
    r = (np.sqrt(5.0) - 1.0) / 2.0
    x1, x2 = hi - r * (hi - lo), lo + r * (hi - lo)
    g1, g2 = sign * g(np.exp(x1)), sign * g(np.exp(x2))
    for _ in range(60):
        keep_left = g1 >= g2  # the maximum lies in [lo, x2]
        hi = np.where(keep_left, x2, hi)
        lo = np.where(keep_left, lo, x1)
        x2n = np.where(keep_left, x1, lo + r * (hi - lo))
        x1n = np.where(keep_left, hi - r * (hi - lo), x2)
        gn = sign * g(np.exp(np.where(keep_left, x1n, x2n)))
        g1, g2 = np.where(keep_left, gn, g2), np.where(keep_left, g1, gn)
        x1, x2 = x1n, x2n
        if np.all(hi - lo < 1e-10 * np.maximum(np.abs(np.log(b) - np.log(a)), 1e-300)):
            break
    return np.asarray(np.exp(0.5 * (lo + hi)))


def unit_crossings(g: Callable[[Array], Array], f: Array, values: Array) -> Array:
    """The frequencies [Hz] where ``g`` (vectorized: a locus modulus minus one, sampled
    as ``values`` on ``f``) is zero: each sign change of the samples refined
    (:func:`_zeros`); and each local extremum of the samples on the far side from zero (a
    maximum below it, a minimum above it, within :data:`EXTREMUM_REACH` of one) searched
    between its neighbours, and where the search crosses zero, the two crossings either
    side refined: a peak or dip between two samples crosses one twice and shows no sign
    change."""
    i = np.flatnonzero(np.diff(np.sign(values)) != 0)
    out = [_zeros(g, f[i], f[i + 1])]
    v = values[1:-1]
    near = (v + 1.0 > 1.0 / EXTREMUM_REACH) & (v + 1.0 < EXTREMUM_REACH)
    peak = (v >= values[:-2]) & (v >= values[2:]) & (v < 0) & near
    dip = (v <= values[:-2]) & (v <= values[2:]) & (v > 0) & near
    k = np.flatnonzero(peak | dip) + 1
    if k.size:
        sign = np.where(peak[k - 1], 1.0, -1.0)
        x = extremum(g, f[k - 1], f[k + 1], sign)
        hit = sign * g(x) > 0
        out += [_zeros(g, f[k - 1][hit], x[hit]), _zeros(g, x[hit], f[k + 1][hit])]
    return np.sort(np.concatenate(out))


def margins(
    fn: Callable[[Array], CArray],
    f: Array,
    *,
    stable: bool,
    stable_paper: bool,
    poles: ArrayLike | None = None,
    gain_crossovers: tuple[Crossover, ...] | None = None,
) -> Margins:
    """:class:`Margins` of the loop ``fn`` (on the imaginary axis) from the grid ``f``
    and, with ``poles`` (the loop's own, :func:`open_loop_poles`), the points of
    :func:`resonance_grid` inside it: every crossing of modulus one of each locus (sorted
    by modulus), found and refined by :func:`unit_crossings`; or ``gain_crossovers``
    given (the same loop's with another delay, :func:`delayed`: a delay turns the loci
    without changing their modulus). ``stable`` and ``stable_paper`` are the Nyquist
    verdicts against ``+1`` and ``-1`` (:func:`nyquist`): a margin is negative where its
    verdict is unstable."""
    if poles is not None:
        f = np.unique(np.r_[f, resonance_grid(poles, float(f[0]), float(f[-1]))])
    lam = loci(fn, f)
    mod = np.abs(lam)
    if gain_crossovers is None:
        found: list[Crossover] = []
        for k in range(lam.shape[1]):

            def modulus(x: Array, k: int = k) -> Array:
                return np.asarray(np.abs(loci(fn, x)[:, k]) - 1.0)

            fx = unit_crossings(modulus, f, mod[:, k] - 1.0)
            if fx.size:
                lx = loci(fn, fx)[:, k]
                found += [Crossover(float(x), float(np.degrees(np.angle(v))), k)
                          for x, v in zip(fx, lx, strict=True)]  # fmt: skip
        gain_crossovers = tuple(sorted(found, key=lambda c: c.freq))
    gains = gain_crossovers
    top = lam[:, 0]
    big = mod[:, 0] > 1.0
    cross = np.flatnonzero((np.diff(np.sign(top.imag)) != 0) & big[:-1] & big[1:])

    def imag(x: Array) -> Array:
        return np.asarray(loci(fn, x)[:, 0].imag)

    at = _zeros(imag, f[cross], f[cross + 1])
    zero = tuple(float(x) for x, i in zip(at, cross, strict=True) if top[i].real > 0)
    half = tuple(float(x) for x, i in zip(at, cross, strict=True) if top[i].real < 0)
    pm = min((abs(c.phase_deg) for c in gains), default=np.inf)
    pm_paper = min((180.0 - abs(c.phase_deg) for c in gains), default=np.inf)
    j = int(np.argmax(mod[:, 0]))
    return Margins(
        gain_crossovers=gains,
        phase_crossovers_0=zero,
        phase_crossovers_180=half,
        phase_margin_deg=pm if stable else -pm,
        phase_margin_paper_deg=pm_paper if stable_paper else -pm_paper,
        peak_gain=float(mod[j, 0]),
        peak_freq=float(f[j]),
    )


def delayed(crossovers: tuple[Crossover, ...], delay: float) -> tuple[Crossover, ...]:
    """The gain crossovers of a loop with ``delay`` [s] more: the same frequencies and
    loci, each turned by ``-w tau`` (phase wrapped to (-180, 180] deg)."""
    tau = check_delay(delay)
    out = []
    for c in crossovers:
        deg = c.phase_deg - 360.0 * c.freq * tau
        out.append(Crossover(c.freq, float(180.0 - (180.0 - deg) % 360.0), c.locus))
    return tuple(out)


def crossing_delays(crossovers: tuple[Crossover, ...], up_to: float) -> Array:
    """Every delay [s] up to ``up_to`` at which a closed-loop root lies on the imaginary
    axis, sorted: at a gain crossover ``w`` of the loop *without* delay, ``e^(-j w tau)
    lambda = 1`` where ``w tau = arg lambda + 2 pi k``, every branch ``k`` with ``tau >=
    0`` (the delay turns a locus without changing its modulus, so these are all)."""
    if not np.isfinite(up_to):
        raise ParameterError("up_to", up_to, "must be finite [s]")
    out: list[float] = []
    for c in crossovers:
        w = 2 * np.pi * c.freq
        first = float(np.radians(c.phase_deg) % (2 * np.pi)) / w
        out += list(np.arange(first, up_to, 2 * np.pi / w))
    return np.sort(np.asarray(out, dtype=float))


def delay_margin(crossovers: tuple[Crossover, ...], *, stable_at_zero: bool) -> float:
    """The smallest delay [s] that destabilizes the loop: ``0`` if it is unstable without
    delay (``stable_at_zero``, the Nyquist test of the loop without delay); else the
    first of :func:`crossing_delays` over every gain crossover and branch (the first root
    to reach the imaginary axis as the delay grows from a stable loop crosses into the
    right half-plane; each crossover's first branch, ``arg lambda`` taken in ``[0, 2
    pi)``, is its smallest); infinite with no crossover (the loop gain stays below one:
    stable for any delay)."""
    if not stable_at_zero:
        return 0.0
    first = [
        float(np.radians(c.phase_deg) % (2 * np.pi)) / (2 * np.pi * c.freq) for c in crossovers
    ]
    return min(first, default=np.inf)


def rightmost_root(fn: LoopFn, s0: complex, *, tol: float = 1e-12, iterations: int = 60) -> complex:
    """A root of ``det(E3 - L(s)) = 0`` by Newton from ``s0`` (the derivative by a central
    difference of step ``1e-7 |s|``, the function being analytic): a closed-loop pole.
    A step is cut to a quarter of ``|s|``, so that Newton does not leap far left, where
    ``e^(-s tau)`` overflows."""
    s = complex(s0)

    def g(x: complex) -> complex:
        return complex(np.linalg.det(np.eye(3) - fn(np.array([[[x]]]))[0]))

    for _ in range(iterations):
        h = 1e-7 * max(abs(s), 1.0)
        gs = g(s)
        dg = (g(s + h) - g(s - h)) / (2 * h)
        if dg == 0 or not np.isfinite(dg) or not np.isfinite(gs):
            raise ParameterError("Newton", s0, "det(E - L) is flat or not finite on the way")
        step = gs / dg
        if abs(step) > 0.25 * max(abs(s), 1.0):
            step *= 0.25 * max(abs(s), 1.0) / abs(step)
        s -= step
        if abs(step) < tol * max(abs(s), 1.0):
            return s
    raise ParameterError("Newton", s0, f"no root of det(E - L) within {iterations} steps")


def pade_delay(delay: float, order: int, channels: int) -> StateSpace:
    """The ``order``-th diagonal Pade approximant of ``e^(-s tau)`` on ``channels``
    parallel channels, as a state-space model (input and output ``fine_force``)."""
    from math import factorial

    from scipy import signal

    tau = check_delay(delay)
    if order < 1:
        raise ParameterError("order", order, "must be at least 1")
    n = order
    coef = [
        factorial(2 * n - k) * factorial(n) / (factorial(2 * n) * factorial(k) * factorial(n - k))
        for k in range(n + 1)
    ]
    num = [coef[k] * (-tau) ** k for k in range(n + 1)][::-1]
    den = [coef[k] * tau**k for k in range(n + 1)][::-1]
    a, b, c, d = signal.tf2ss(num, den)
    eye = np.eye(channels)
    return StateSpace(
        a=np.kron(eye, a), b=np.kron(eye, b), c=np.kron(eye, c), d=np.kron(eye, d),
        inputs=(("fine_force", channels),), outputs=(("fine_force", channels),),
        states=tuple(f"pade_{i}" for i in range(channels * n)),
    )  # fmt: skip


def series(first: StateSpace, second: StateSpace) -> StateSpace:
    """``second`` after ``first`` (single input and output groups)."""
    a = np.block(
        [
            [first.a, np.zeros((first.a.shape[0], second.a.shape[0]))],
            [second.b @ first.c, second.a],
        ]
    )
    b = np.vstack([first.b, second.b @ first.d])
    c = np.hstack([second.d @ first.c, second.c])
    return StateSpace(
        a=a, b=b, c=c, d=second.d @ first.d,
        inputs=first.inputs, outputs=second.outputs, states=first.states + second.states,
    )  # fmt: skip


# --------------------------------------------------------------------------------------
# a mode in a time record


@dataclass(frozen=True)
class ModeFit:
    """One damped sinusoid ``Re(c e^(s t))``, ``s = sigma + 2 pi j f``, fitted by least
    squares to a record (every channel its own amplitude and phase, one ``s``)."""

    sigma: float  # growth rate [1/s], negative: decay
    freq: float  # [Hz]
    window: float  # length of the record fitted [s]
    residual: float  # normalized RMS of what one mode does not explain

    @property
    def s(self) -> complex:
        return complex(self.sigma, 2 * np.pi * self.freq)


def fit_mode(t: ArrayLike, y: ArrayLike, start: float, *, decimate: int = 10) -> ModeFit:
    """The dominant mode of ``y`` (N, k) sampled at ``t`` after ``start`` [s]: variable
    projection (the amplitudes solved linearly for each ``s``), started from the largest
    spectral peak and the slope of the log RMS per period, refined by
    ``scipy.optimize.least_squares``."""
    from scipy.optimize import least_squares

    tt = np.asarray(t, dtype=float)
    yy = np.asarray(y, dtype=float).reshape(len(tt), -1)
    sel = tt >= start
    tt, yy = tt[sel][::decimate], yy[sel][::decimate]
    if tt.size < 16:
        raise ParameterError("record", tt.size, "too few samples after the start to fit a mode")
    tt = tt - tt[0]
    scale = float(np.max(np.abs(yy)))
    if not np.isfinite(scale) or scale == 0.0:
        raise ParameterError("record", scale, "a finite, nonzero signal is needed")
    yy = yy / scale
    dt = float(tt[1] - tt[0])
    x = yy[:, int(np.argmax(np.sum(yy**2, axis=0)))]
    f = np.fft.rfftfreq(len(x), dt)
    spec = np.abs(np.fft.rfft(x * np.hanning(len(x))))
    f0 = float(f[1 + int(np.argmax(spec[1:]))])
    per = max(2, round(1.0 / f0 / dt))
    nseg = len(x) // per
    rms = np.sqrt(np.mean(x[: nseg * per].reshape(nseg, per) ** 2, axis=1))
    centres = (np.arange(nseg) + 0.5) * per * dt
    s0 = float(np.polyfit(centres, np.log(rms), 1)[0]) if nseg > 1 else 0.0

    def basis(p: Array) -> Array:
        e = np.exp(p[0] * tt)
        return np.column_stack([e * np.cos(p[1] * tt), e * np.sin(p[1] * tt)])

    def residual(p: Array) -> Array:
        b = basis(p)
        coef, *_ = np.linalg.lstsq(b, yy, rcond=None)
        return np.asarray((b @ coef - yy).ravel())

    res = least_squares(residual, [s0, 2 * np.pi * f0], x_scale=[1.0, 2 * np.pi * f0])
    return ModeFit(
        sigma=float(res.x[0]),
        freq=float(res.x[1] / (2 * np.pi)),
        window=float(tt[-1]),
        residual=float(np.linalg.norm(res.fun) / np.linalg.norm(yy)),
    )


def closed_loop_poles(plant: StateSpace, controller: StateSpace) -> CArray:
    """Every pole of ``plant`` closed through ``controller`` (fine forces from the base
    acceleration), e.g. the paper's controller in series with :func:`pade_delay`."""
    return np.asarray(
        np.linalg.eigvals(plant.feedback(controller, "fine_force", "base_acc").a), dtype=complex
    )


def loop_roots(fn: LoopFn, starts: ArrayLike, *, radius: float = 0.05) -> CArray:
    """The roots of ``det(E3 - L(s))`` that Newton reaches from ``starts`` (e.g. the poles
    of a Pade realization of the loop) within ``radius`` of the start, relative: starts
    that are open-loop poles the loop leaves in place (a pole of ``L`` as well as of the
    closed loop) lead elsewhere or nowhere and are dropped. Upper half-plane, sorted
    rightmost first."""
    out: list[complex] = []
    for s0 in np.asarray(starts, dtype=complex):
        if s0.imag <= 0:
            continue
        try:
            # Newton may stray far left, where e^(-s tau) overflows: that start fails
            with np.errstate(all="ignore"):
                r = rightmost_root(fn, complex(s0))
        except (ParameterError, FloatingPointError, np.linalg.LinAlgError):
            continue
        if abs(r - s0) <= radius * abs(s0) and all(abs(r - o) > 1e-9 * abs(r) for o in out):
            out.append(r)
    return np.asarray(sorted(out, key=lambda z: -z.real), dtype=complex)


def discrete_root(
    a0: Array, bu: Array, fsel: Array, delay_steps: int, s0: complex, dt: float
) -> complex:
    """The pole of a stepped loop ``x_(k+1) = a0 x_k + bu F_(k-N)``, ``F_k = fsel x_k``
    (``N`` = ``delay_steps``: :func:`psm.control.loop.discrete_loop` with its buffer taken
    out) near ``s0`` [1/s]: Newton on ``log det(z E - a0 - z^-N bu fsel)`` from ``z =
    e^(s0 dt)``, returned as ``ln(z) / dt``. The buffer's ``3 N`` states never enter."""
    n = int(delay_steps)
    bf = bu @ fsel
    eye = np.eye(a0.shape[0])
    z = complex(np.exp(s0 * dt))
    for _ in range(60):
        m = z * eye - a0 - z ** (-n) * bf
        dm = eye + n * z ** (-n - 1) * bf
        step = 1.0 / complex(np.trace(np.linalg.solve(m, dm)))
        z -= step
        if abs(step) < 1e-15 * abs(z):
            return complex(np.log(z) / dt)
    raise ParameterError("Newton", s0, "no discrete pole near the continuous one")
