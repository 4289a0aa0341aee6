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
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm import feedforward as ff
from psm import transmissibility as tr
from psm.dynamics import LinearModel
from psm.errors import ParameterError
from psm.statespace import StateSpace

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
    :func:`psm.feedforward.controller_state_space` without filters)."""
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
    tail_gain: float  # largest locus modulus at the grid's upper end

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
    controller's (:func:`psm.feedforward.controller_state_space`)."""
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
    refined until no phase step exceeds :data:`MAX_PHASE_STEP`. Below ``f_lo`` and above
    ``f_hi`` the loop must be small (its modulus below one there: no encirclement), which
    :attr:`Nyquist.tail_gain` reports; the negative frequencies mirror the positive ones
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
    assert count is not None
    tail = float(np.max(np.abs(np.linalg.eigvals(fn(f[-1:])))))
    return Nyquist(
        freq=f,
        det=det,
        encirclements=count,
        critical=critical,
        closest=float(np.min(np.abs(det))),
        tail_gain=tail,
    )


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
    (-180 deg, the paper's phase crossover) with modulus above one, the phase margin to
    ``+1`` (the smallest angle between a locus at a gain crossover and ``+1``, negative
    if the loop is unstable) and, for the paper's reading, to ``-1`` (negative if that
    reading's Nyquist test fails); the largest locus modulus and where."""

    gain_crossovers: tuple[Crossover, ...]
    phase_crossovers_0: tuple[float, ...]
    phase_crossovers_180: tuple[float, ...]
    phase_margin_deg: float
    phase_margin_paper_deg: float
    peak_gain: float
    peak_freq: float


def _bisect(g: Callable[[float], float], a: float, b: float, tol: float = 1e-10) -> float:
    ga = g(a)
    for _ in range(200):
        m = np.sqrt(a * b)
        gm = g(m)
        if (gm > 0) == (ga > 0):
            a, ga = m, gm
        else:
            b = m
        if b / a - 1.0 < tol:
            break
    return float(np.sqrt(a * b))


def margins(
    fn: Callable[[Array], CArray], f: Array, *, stable: bool, stable_paper: bool
) -> Margins:
    """:class:`Margins` of the loop ``fn`` (on the imaginary axis) from the grid ``f``
    (fine enough to separate the crossovers; each is then refined by bisection).
    ``stable`` and ``stable_paper`` are the Nyquist verdicts against ``+1`` and ``-1``
    (:func:`nyquist`): a margin is negative where its verdict is unstable."""
    lam = loci(fn, f)
    mod = np.abs(lam)

    def modulus(x: float, k: int) -> float:
        return float(np.abs(loci(fn, np.array([x])))[0, k] - 1.0)

    gains: list[Crossover] = []
    for k in range(lam.shape[1]):
        for i in np.flatnonzero(np.diff(np.sign(mod[:, k] - 1.0)) != 0):
            fx = _bisect(partial(modulus, k=k), float(f[i]), float(f[i + 1]))
            lx = loci(fn, np.array([fx]))[0, k]
            gains.append(Crossover(fx, float(np.degrees(np.angle(lx))), k))
    gains.sort(key=lambda c: c.freq)
    top = lam[:, 0]
    big = mod[:, 0] > 1.0
    cross = np.flatnonzero((np.diff(np.sign(top.imag)) != 0) & big[:-1] & big[1:])
    zero = tuple(float(np.sqrt(f[i] * f[i + 1])) for i in cross if top[i].real > 0)
    half = tuple(float(np.sqrt(f[i] * f[i + 1])) for i in cross if top[i].real < 0)
    pm = min((abs(c.phase_deg) for c in gains), default=np.inf)
    pm_paper = min((180.0 - abs(c.phase_deg) for c in gains), default=np.inf)
    j = int(np.argmax(mod[:, 0]))
    return Margins(
        gain_crossovers=tuple(gains),
        phase_crossovers_0=zero,
        phase_crossovers_180=half,
        phase_margin_deg=pm if stable else -pm,
        phase_margin_paper_deg=pm_paper if stable_paper else -pm_paper,
        peak_gain=float(mod[j, 0]),
        peak_freq=float(f[j]),
    )


def delay_margin(crossovers: tuple[Crossover, ...]) -> float:
    """The smallest delay [s] that turns a locus of the loop *without* delay onto ``+1``
    at one of its gain crossovers: ``e^(-j w tau) lambda = 1`` needs ``w tau = arg
    lambda (mod 2 pi)``; infinite with no crossover (the loop gain stays below one: stable
    for any delay)."""
    out = np.inf
    for c in crossovers:
        w = 2 * np.pi * c.freq
        out = min(out, float(np.radians(c.phase_deg) % (2 * np.pi)) / w)
    return out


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
    (``N`` = ``delay_steps``: :func:`psm.feedforward.discrete_loop` with its buffer taken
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


# --------------------------------------------------------------------------------------
# the stability map


@dataclass(frozen=True)
class StabilityMap:
    """The loop over support-module bus masses x fine dampings: the delay margin [s] of
    each point (``inf``: the loop gain stays below one, stable for any delay; ``0``:
    unstable without delay), the largest locus modulus and the mobile-base factor ``v``
    (Eq. 41, a function of the mass only) on the grid. Stable at delay ``tau`` where
    ``tau`` is below the margin (the first destabilizing delay)."""

    factors: Array  # (nm,) bus mass over the design's
    dampings: Array  # (nc,) fine damping [N*s/m]
    delay_margin: Array  # (nm, nc) [s]
    peak_gain: Array  # (nm, nc) largest locus modulus on the grid
    peak_freq: Array  # (nm, nc) [Hz] where
    mobility: Array  # (nm,) sup sigma(U22^-1 U21), the grid's peaks refined
    refined: int  # points whose winding the grid could not count (adaptive Nyquist test)

    def stable(self, delay: float) -> NDArray[np.bool_]:
        return np.asarray(self.delay_margin > check_delay(delay))


def with_bus_mass(model: LinearModel, body: Array, factor: float) -> LinearModel:
    """``model`` on a support module whose bus (spatial inertia ``body`` about the base
    origin, base axes, inside ``model.m_eb``) is ``factor`` times as heavy."""
    sm = replace(model.support, m_b=model.support.m_b + (factor - 1.0) * body)
    return replace(model, m_eb=model.m_eb + (factor - 1.0) * body, support=sm)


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


def _regula_falsi(g: Callable[[Array], Array], a: Array, b: Array, iterations: int = 30) -> Array:
    """Roots of ``g`` (vectorized) bracketed by ``a < b`` (log frequency), by the Illinois
    variant of regula falsi: superlinear, stays inside the bracket."""
    ga, gb = g(a), g(b)
    side = np.zeros(a.shape, dtype=int)
    x = a
    for _ in range(iterations):
        x = (a * gb - b * ga) / (gb - ga)
        gx = g(x)
        left = np.sign(gx) == np.sign(ga)
        # the Illinois step: halve the stale end's value when the same end is kept twice
        gb = np.where(left & (side == 1), gb / 2, gb)
        ga = np.where(~left & (side == -1), ga / 2, ga)
        a, ga = np.where(left, x, a), np.where(left, gx, ga)
        b, gb = np.where(left, b, x), np.where(left, gb, gx)
        side = np.where(left, 1, -1)
        if np.all(np.abs(b - a) < 1e-12) or np.all(gx == 0):
            break
    return np.asarray(x)


#: Log-spaced points of the map's own Nyquist test where its grid cannot count a winding,
#: beside the resonance points of the point's poles (:func:`resonance_grid`); the test
#: refines further wherever a phase step exceeds :data:`MAX_PHASE_STEP`.
FALLBACK_POINTS = 400


def _resolves(f: Array, poles: CArray) -> bool:
    """Whether the grid ``f`` steps by less than each lightly damped pole's half-power
    width (``zeta f_p``) where it lies: else a winding counted on it may miss a turn."""
    p = poles[(poles.imag > 0) & (np.abs(poles) > 0)]
    fp = np.abs(p) / (2 * np.pi)
    inside = (fp > f[0]) & (fp < f[-1])
    if not inside.any():
        return True
    width = -p.real[inside] / (2 * np.pi)
    step = np.interp(fp[inside], f[1:], np.diff(f))
    return bool(np.all(width > step))


def _by_modulus(lam: NDArray[np.complexfloating]) -> CArray:
    """Eigenvalues along the last axis sorted by decreasing modulus."""
    return np.asarray(np.take_along_axis(lam, np.argsort(-np.abs(lam), axis=-1), axis=-1))


@dataclass(frozen=True)
class _MapLoop:
    """The loop of :func:`stability_map` at any ``s`` for any of its bus masses."""

    model: LinearModel
    body: Array
    factors: Array
    filters: ff.Filters

    def y(self, s: CArray, idx: NDArray[np.intp]) -> CArray:
        """``Y = U22^-1 U21`` at ``s`` (k, 1, 1) for the masses ``factors[idx]`` (k,)."""
        b = tr.blocks_at(self.model, s)
        u22 = b.u22 + (self.factors[idx] - 1.0)[:, None, None] * (s * s * self.body)
        return np.asarray(np.linalg.solve(u22, b.u21))

    def sigma_y(self, x: float, i: int) -> float:
        """Largest singular value of ``Y`` of mass ``i`` at log frequency ``x``."""
        s = np.array([[[2j * np.pi * np.exp(x)]]])
        return float(np.linalg.norm(self.y(s, np.array([i]))[0], 2))

    def loop(self, m_j: LinearModel, g: ff.Gains, s: CArray, y: CArray) -> CArray:
        """``K C = -K Y G11`` with ``G11 = (U11 - U12 Y)^-1`` (Eq. 43-46)."""
        u11, u12 = tr.fine_blocks_at(m_j, s)
        k = ff.k_we_at(g, self.filters, s)
        return np.asarray(-k @ y @ np.linalg.inv(u11 - u12 @ y))

    def loci(self, m_j: LinearModel, g: ff.Gains, idx: NDArray[np.intp], x: Array) -> CArray:
        """The loci by modulus at log frequencies ``x`` (k,), of the masses ``idx`` (k,)."""
        s = 2j * np.pi * np.exp(x)[:, None, None]
        return _by_modulus(np.linalg.eigvals(self.loop(m_j, g, s, self.y(s, idx))))

    def modulus(
        self, m_j: LinearModel, g: ff.Gains, idx: NDArray[np.intp], locus: NDArray[np.intp],
        x: Array,
    ) -> Array:  # fmt: skip
        lam = self.loci(m_j, g, idx, x)
        return np.asarray(np.abs(lam[np.arange(x.size), locus]) - 1.0)

    def loop_of(self, m_j: LinearModel, g: ff.Gains, i: int, freq: Array) -> CArray:
        """The loop of mass ``i`` on a frequency grid, for :func:`nyquist`."""
        s = tr.laplace(freq)
        return self.loop(m_j, g, s, self.y(s, np.full(freq.size, i)))


def _refined_peak(f: Array, values: Array, fn: Callable[[float], float], peaks: int = 3) -> float:
    """The largest of ``fn`` (of log frequency) near the ``peaks`` highest local maxima of
    its samples ``values`` on ``f``, each refined by a bounded scalar search between its
    grid neighbours: lightly damped peaks (the 0.5 % array modes) fall between points."""
    from scipy.optimize import minimize_scalar

    inner = np.flatnonzero((values[1:-1] >= values[:-2]) & (values[1:-1] >= values[2:])) + 1
    best = float(values.max())
    for k in inner[np.argsort(-values[inner])][:peaks]:
        r = minimize_scalar(
            lambda x: -fn(x), bounds=(np.log(f[k - 1]), np.log(f[k + 1])), method="bounded",
            options={"xatol": 1e-10},
        )  # fmt: skip
        best = max(best, -float(r.fun))
    return best


def stability_map(
    model: LinearModel,
    body: Array,
    factors: ArrayLike,
    dampings: ArrayLike,
    gains: Callable[[float], ff.Gains],
    filters: ff.Filters,
    freq_hz: ArrayLike,
) -> StabilityMap:
    """The loop ``K C`` of ``model`` with its bus ``factors`` times as heavy and each fine
    damping, the controller's gains from ``gains(c_f)`` (the paper's controller is built
    for the damping it meets), batched over masses and frequencies.

    ``U22`` is linear in the bus inertia and ``U21``, ``U22`` do not see the fine
    damping, so ``Y = U22^-1 U21`` (Eq. 41) is solved once per mass; per damping only the
    3 x 3 ``G11 = (U11 - U12 Y)^-1`` and the loop ``K C = -K Y G11`` remain. A point is
    stable without delay if ``det(E3 - K C)`` does not wind (:func:`winding`; where the
    grid is too coarse to count, the adaptive :func:`nyquist` decides). Its delay margin
    follows from its loci's gain crossovers (as :func:`delay_margin`): each crossing of
    modulus one bracketed on the grid by the loci sorted by modulus is refined by regula
    falsi on the exact loop, so the margin does not depend on the grid's spacing."""
    f = tr.check_frequencies(freq_hz)
    fac = np.asarray(factors, dtype=float)
    cs = np.asarray(dampings, dtype=float)
    if fac.ndim != 1 or cs.ndim != 1 or fac.size == 0 or cs.size == 0:
        raise ParameterError("map grid", (fac.shape, cs.shape), "needs 1-d, nonempty axes")
    if np.any(~np.isfinite(fac) | (fac <= 0)) or np.any(~np.isfinite(cs) | (cs <= 0)):
        raise ParameterError(
            "map grid", (fac.min(), cs.min()), "mass factors and dampings must be positive"
        )
    nm, nc = fac.size, cs.size
    grid = _MapLoop(model, np.asarray(body, dtype=float), fac, filters)
    s_f = tr.laplace(f)
    base = tr.blocks_at(model, s_f)
    u22 = base.u22[None] + (fac - 1.0)[:, None, None, None] * (s_f**2 * grid.body)[None]
    y = np.asarray(np.linalg.solve(u22, np.broadcast_to(base.u21, (nm, *base.u21.shape))), complex)
    top = np.linalg.svd(y, compute_uv=False)[..., 0]
    mobility = np.array([_refined_peak(f, top[i], partial(grid.sigma_y, i=i)) for i in range(nm)])
    margin = np.empty((nm, nc))
    peak = np.empty((nm, nc))
    peak_f = np.empty((nm, nc))
    refined = 0
    for j, c_f in enumerate(cs):
        m_j = replace(model, c_f=c_f * np.eye(3))
        g = gains(float(c_f))
        loop = grid.loop(m_j, g, s_f[None], y)  # (nm, nf, 3, 3)
        mod = np.abs(_by_modulus(np.linalg.eigvals(loop)))
        peak[:, j] = mod[..., 0].max(axis=1)
        peak_f[:, j] = f[np.argmax(mod[..., 0], axis=1)]
        tail = max(float(mod[:, 0].max()), float(mod[:, -1].max()))
        if tail >= 1.0:
            raise ParameterError(
                "map frequency grid", (float(f[0]), float(f[-1])),
                f"the loop gain at its ends is {tail:.3g}: it must end where the loop is "
                "below one (no encirclement outside)",
            )  # fmt: skip
        det = np.linalg.det(np.eye(3) - loop)
        # every gain crossover of every mass, bracketed on the grid, refined together
        rows, cols, locus = np.nonzero(np.diff(np.sign(mod - 1.0), axis=1) != 0)
        tau = np.empty(0)
        if rows.size:
            modulus = partial(grid.modulus, m_j, g, rows, locus)
            x = _regula_falsi(modulus, np.log(f[cols]), np.log(f[cols + 1]))
            lc = grid.loci(m_j, g, rows, x)[np.arange(x.size), locus]
            tau = (np.angle(lc) % (2 * np.pi)) / (2 * np.pi * np.exp(x))
        ctrl = ff.controller_state_space(g, filters)
        ctrl_poles = np.linalg.eigvals(ctrl.a)
        for i in range(nm):
            plant = realization(with_bus_mass(m_j, grid.body, float(fac[i])))
            poles = np.r_[np.linalg.eigvals(plant.a), ctrl_poles]
            n = winding(det[i]) if _resolves(f, poles) else None
            if n is None:
                # the det's zeros too: the closed loop's poles without delay
                poles = np.r_[poles, closed_loop_poles(plant, ctrl)]
                refined += 1
                fn = partial(grid.loop_of, m_j, g, i)
                stable0 = nyquist(
                    fn, float(f[0]), float(f[-1]), points=FALLBACK_POINTS, poles=poles
                ).stable
            else:
                stable0 = n == 0
            mine = tau[rows == i]
            margin[i, j] = (float(mine.min()) if mine.size else np.inf) if stable0 else 0.0
    return StabilityMap(
        factors=fac,
        dampings=cs,
        delay_margin=margin,
        peak_gain=peak,
        peak_freq=peak_f,
        mobility=mobility,
        refined=refined,
    )
