"""The stability map: the internal positive feedback loop (Eq. 56, ``L = e^(-s tau) C
K``) of the paper's controller over support-module bus mass x fine damping, the delay
margin of every point (docs/conventions.md, "The stability map"; docs/claims.md,
``stability.map``).

The paper checks four points of this plane (Sec. 4.2: OSM, LSM, LDOSM, LDLSM, with a
0.02 s delay); the map puts them on the whole plane. ``U22`` is linear in the bus inertia
and neither ``U21`` nor ``U22`` sees the fine damping, so the mobile-base coupling ``Y =
U22^-1 U21`` (Eq. 41) is solved once per mass and only the 3 x 3 ``G11 = (U11 - U12
Y)^-1`` and the loop ``K C = -K Y G11`` (Eq. 43-46, ``K = K_we`` of Eq. 55) remain per
damping. The delay only rotates the characteristic loci, so each delay slice of the
stability boundary is a contour of the delay margin. The loop analysis a point is read
with (Nyquist, windings, crossovers, margins) is :mod:`psm.model.stability`'s.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from functools import partial

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.control import feedforward as ff
from psm.errors import ParameterError
from psm.model import transmissibility as tr
from psm.model.dynamics import LinearModel
from psm.model.stability import (
    EXTREMUM_REACH,
    TAIL_GAIN,
    check_delay,
    closed_loop_poles,
    extremum,
    nyquist,
    realization,
    resonance_grid,
    winding,
)

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


@dataclass(frozen=True)
class StabilityMap:
    """The loop over support-module bus masses x fine dampings: the delay margin [s] of
    each point (``inf``: the loop gain stays below one, stable for any delay; ``0``:
    unstable without delay), the largest locus modulus and the mobile-base factor ``v``
    (Eq. 41, a function of the mass only) on the grid. Stable at every delay up to
    ``tau`` where ``tau`` is below the margin (the first destabilizing delay); beyond it
    the loop is unstable at first, and may come back
    (:func:`~psm.model.stability.crossing_delays`)."""

    factors: Array  # (nm,) bus mass over the design's
    dampings: Array  # (nc,) fine damping [N*s/m]
    delay_margin: Array  # (nm, nc) [s]
    peak_gain: Array  # (nm, nc) largest locus modulus on the grid
    peak_freq: Array  # (nm, nc) [Hz] where
    mobility: Array  # (nm,) sup sigma(U22^-1 U21), the grid's peaks refined
    refined: int  # points whose winding the grid could not count (adaptive Nyquist test)

    def stable(self, delay: float) -> NDArray[np.bool_]:
        """Where the loop is stable at every delay from 0 to ``delay`` [s]."""
        return np.asarray(self.delay_margin > check_delay(delay))


def with_bus_mass(model: LinearModel, body: Array, factor: float) -> LinearModel:
    """``model`` on a support module whose bus (spatial inertia ``body`` about the base
    origin, base axes, inside ``model.m_eb``) is ``factor`` times as heavy."""
    sm = replace(model.support, m_b=model.support.m_b + (factor - 1.0) * body)
    return replace(model, m_eb=model.m_eb + (factor - 1.0) * body, support=sm)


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
#: beside the resonance points of the point's poles
#: (:func:`~psm.model.stability.resonance_grid`); the test refines further wherever a phase
#: step exceeds :data:`~psm.model.stability.MAX_PHASE_STEP`.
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
        """The loop of mass ``i`` on a frequency grid, for :func:`~psm.model.stability.nyquist`."""
        s = tr.laplace(freq)
        return self.loop(m_j, g, s, self.y(s, np.full(freq.size, i)))


def _map_crossings(
    grid: _MapLoop,
    m_j: LinearModel,
    g: ff.Gains,
    f: Array,
    mod: Array,
    poles: list[CArray],
) -> tuple[NDArray[np.intp], NDArray[np.intp], Array]:
    """Every gain crossover of every mass of one damping (as
    :func:`~psm.model.stability.unit_crossings` does for one loop): the shared grid ``f`` with
    ``mod`` (nm, nf, 3) on it, and each mass's :func:`~psm.model.stability.resonance_grid`
    points of its ``poles``; sign changes, and peaks or dips within
    :data:`~psm.model.stability.EXTREMUM_REACH` of one searched between samples; every bracket
    refined by regula falsi on the exact loop, all masses together. Returns (mass, locus,
    log frequency) of each crossing."""  # fmt: skip
    brackets: list[tuple[int, int, float, float]] = []
    extrema: list[tuple[int, int, float, float, float]] = []
    for i, p in enumerate(poles):
        r = resonance_grid(p, float(f[0]), float(f[-1]))
        fi, mi = f, mod[i]
        if r.size:
            lam_r = np.abs(grid.loci(m_j, g, np.full(r.size, i), np.log(r)))
            fi, idx = np.unique(np.r_[f, r], return_index=True)
            mi = np.vstack([mod[i], lam_r])[idx]
        for k in range(mod.shape[2]):
            v = mi[:, k] - 1.0
            for a in np.flatnonzero(np.diff(np.sign(v)) != 0):
                brackets.append((i, k, float(fi[a]), float(fi[a + 1])))
            w = v[1:-1]
            near = (w + 1.0 > 1.0 / EXTREMUM_REACH) & (w + 1.0 < EXTREMUM_REACH)
            peak = (w >= v[:-2]) & (w >= v[2:]) & (w < 0) & near
            dip = (w <= v[:-2]) & (w <= v[2:]) & (w > 0) & near
            for c in np.flatnonzero(peak | dip) + 1:
                extrema.append(
                    (i, k, float(fi[c - 1]), float(fi[c + 1]), 1.0 if w[c - 1] < 0 else -1.0)
                )
    if extrema:
        e = np.array(extrema)
        er, ek = e[:, 0].astype(np.intp), e[:, 1].astype(np.intp)

        def at_extrema(fr: Array) -> Array:
            return grid.modulus(m_j, g, er, ek, np.log(fr))

        xm = extremum(at_extrema, e[:, 2], e[:, 3], e[:, 4])
        hit = e[:, 4] * at_extrema(xm) > 0
        for (i, k, a, b, _), xx in zip(e[hit], xm[hit], strict=True):
            brackets += [(int(i), int(k), a, float(xx)), (int(i), int(k), float(xx), b)]
    if not brackets:
        empty = np.zeros(0, dtype=np.intp)
        return empty, empty, np.zeros(0)
    bk = np.array(brackets)
    rows, locus = bk[:, 0].astype(np.intp), bk[:, 1].astype(np.intp)
    modulus = partial(grid.modulus, m_j, g, rows, locus)
    return rows, locus, _regula_falsi(modulus, np.log(bk[:, 2]), np.log(bk[:, 3]))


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
    stable without delay if ``det(E3 - K C)`` does not wind
    (:func:`~psm.model.stability.winding`; where the grid is too coarse to count, the adaptive
    :func:`~psm.model.stability.nyquist` decides). Its delay margin follows from its loci's gain
    crossovers (as :func:`~psm.model.stability.delay_margin`): each crossing of modulus one
    bracketed on the grid by the loci sorted by modulus is refined by regula falsi on the
    exact loop, so the margin does not depend on the grid's spacing."""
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
        if tail >= TAIL_GAIN:
            raise ParameterError(
                "map frequency grid", (float(f[0]), float(f[-1])),
                f"the loop gain at its ends is {tail:.3g}: it must end where the loop is "
                f"below {TAIL_GAIN:g} (TAIL_GAIN: no encirclement outside)",
            )  # fmt: skip
        det = np.linalg.det(np.eye(3) - loop)
        ctrl = ff.controller_state_space(g, filters)
        ctrl_poles = np.linalg.eigvals(ctrl.a)
        plants = [realization(with_bus_mass(m_j, grid.body, float(fc))) for fc in fac]
        poles = [np.r_[np.linalg.eigvals(p.a), ctrl_poles] for p in plants]
        rows, locus, x = _map_crossings(grid, m_j, g, f, mod, poles)
        tau = np.empty(0)
        if rows.size:
            lc = grid.loci(m_j, g, rows, x)[np.arange(x.size), locus]
            tau = (np.angle(lc) % (2 * np.pi)) / (2 * np.pi * np.exp(x))
        for i in range(nm):
            n = winding(det[i]) if _resolves(f, poles[i]) else None
            if n is None:
                # the det's zeros too: the closed loop's poles without delay
                pi = np.r_[poles[i], closed_loop_poles(plants[i], ctrl)]
                refined += 1
                fn = partial(grid.loop_of, m_j, g, i)
                stable0 = nyquist(
                    fn, float(f[0]), float(f[-1]), points=FALLBACK_POINTS, poles=pi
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
