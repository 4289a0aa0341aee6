"""Claim ``stability.map``: the loop's stability over the support module's bus mass and
the fine damping with the delay (paper Eq. 64's robustness argument, which the paper
leaves untested beyond its four points), by the exact plant on a grid, with PyBullet spot
checks on both sides of the boundary (:func:`map_spot`, a :class:`~psm.validation.work.
Need` per spot), and a sub-grid of it through the grid sweep (:mod:`psm.validation.
map_grid`, a Need per point).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.control import feedforward as ff
from psm.errors import ParameterError
from psm.model import stability as st
from psm.model import stability_map as smap
from psm.signals.timedomain import TimeHistory
from psm.validation import figures_stability, map_grid
from psm.validation.context import Context
from psm.validation.durations import (
    MAP_SECONDS,
    stability_dt,
)
from psm.validation.gates import (
    Record,
    agreement_part,
    finding_record,
)
from psm.validation.runs import PyBulletJob, run_pybullet_job
from psm.validation.stability_cases import (
    NYQUIST_RANGE_HZ,
    _kicked_loop_job,
    cases,
    filters,
    fmt_delay,
    inside,
    points,
    time_verdict,
    unstable_until,
    verdict,
)
from psm.validation.work import Need, memoized

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


#: Delays [s] whose slices of the map are drawn and reported (the issue's 0-0.05 s, and
#: beyond, where the boundary lies on this design).
MAP_DELAYS = (0.0, 0.02, 0.05, 0.10, 0.12, 0.15)


#: The map's frequency grid [Hz]: its ends must lie where the loop gain is below one
#: (:func:`psm.model.stability_map.stability_map` refuses it otherwise); crossings are refined on
#: the exact loop, windings the grid cannot count go to the adaptive Nyquist test.
MAP_FREQ_HZ = (1e-2, 1e4, 1000)


@dataclass(frozen=True)
class MapResult:
    grid: smap.StabilityMap
    body: Array  # the design's bus, spatial inertia about the base origin
    light: float  # the lighter module's bus mass over the design's


def bus_inertia(ctx: Context) -> Array:
    """The design's bus (support-module body) as a spatial inertia about the base origin
    in base axes: the part of ``M_eb`` a bus mass factor scales."""
    from psm.model.inertia import part_inertia
    from psm.model.rotations import rotation_base_from_platform

    sm = ctx.design.support_module
    to_b = rotation_base_from_platform(sm.mount_rpy).T
    return np.asarray(part_inertia(sm.body, to_b @ (np.zeros(3) - sm.mount_position), to_b))


def map_gains(ctx: Context) -> Any:
    """The paper's controller for a fine damping: Appendix A gains of the design's pose."""
    osm = cases(ctx)[0]
    return lambda c_f: ff.gains(osm.appendix_a.with_damping(c_f), "Appendix A")


def stability_map_result(ctx: Context) -> MapResult:
    """The stability map of the design (:func:`map_need`)."""
    return ctx.result(map_need(ctx))


def map_need(ctx: Context) -> Need:
    """The stability map: a Need of its own, made once, read by the map's claim and by
    the plan of its spot checks."""
    nm, nc = map_grid.map_shape(ctx)
    label = f"stability map: {nm} bus masses x {nc} fine dampings"
    return Need("analytic", _stability_map, (), label)


def _stability_map(ctx: Context) -> MapResult:
    d = ctx.design
    light = d.support_module_light.body.mass / d.support_module.body.mass
    nm, nc = map_grid.map_shape(ctx)
    fac, dampings = map_grid.map_axes(ctx)
    osm = cases(ctx)[0]
    body = bus_inertia(ctx)
    ctx.progress(f"stability map: {nm} bus masses x {nc} fine dampings")
    grid = smap.stability_map(
        osm.exact, body, fac, dampings, map_gains(ctx), filters(ctx), np.geomspace(*MAP_FREQ_HZ)
    )
    return MapResult(grid=grid, body=body, light=light)


@dataclass(frozen=True)
class Spot:
    """A grid point checked in PyBullet's time domain at the map's spot delay."""

    factor: float
    c_f: float
    delay: float
    margin: float  # the map's delay margin there [s]
    root: complex  # the loop mode at that delay (Newton from the peak of the loci) [1/s]
    seconds: float  # the record's length [s] (map_seconds)

    @property
    def stable(self) -> bool:
        return self.margin > self.delay

    @property
    def key(self) -> str:
        return f"{self.factor:.6g}:{self.c_f:.6g}:{self.delay:g}"


def spot_row(ctx: Context) -> int:
    """The map's row of the spot checks: the grid mass nearest the lighter module's (the
    line of the paper's LSM -> LDLSM fix)."""
    res = stability_map_result(ctx)
    return int(np.argmin(np.abs(np.log(res.grid.factors / res.light))))


@memoized
def point_interval(ctx: Context, i: int, j: int) -> tuple[float, float]:
    """The first unstable interval [s] of the map's point (mass ``i``, damping ``j``) by
    the path of the stability cases (:func:`point_margin`, :func:`unstable_until`):
    (margin, where the loop is stable again); (inf, inf) where it is stable for any
    delay."""
    res = stability_map_result(ctx)
    m = res.grid
    c_f = float(m.dampings[j])
    plant = smap.with_bus_mass(cases(ctx)[0].exact.with_damping(c_f), res.body, float(m.factors[i]))
    g = map_gains(ctx)(c_f)
    filt = filters(ctx)
    fn0 = st.on_axis(st.loop_fn(plant, g, filt, 0.0))
    poles = st.open_loop_poles(plant, g, filt)
    lo, hi = NYQUIST_RANGE_HZ
    ny0 = st.nyquist(fn0, lo, hi, points=points(ctx), poles=poles)
    grid = np.logspace(np.log10(lo), np.log10(hi), points(ctx))
    m0 = st.margins(fn0, grid, stable=ny0.stable, stable_paper=True, poles=poles)
    margin = st.delay_margin(m0.gain_crossovers, stable_at_zero=ny0.stable)
    back = np.inf
    if np.isfinite(margin) and margin > 0.0:
        far = ctx.gates["stability.growth_rate"].param("unstable_delay_factor") * margin

        def loop_at(delay: float) -> Any:
            return st.on_axis(st.loop_fn(plant, g, filt, delay))

        back = unstable_until(ctx, loop_at, m0.gain_crossovers, margin, far, poles)
    return float(margin), float(back)


def point_margin(ctx: Context, i: int, j: int) -> float:
    """The delay margin [s] of the map's point (mass ``i``, damping ``j``) by the path of
    the stability cases (an independent check of the batched map): the exact plant with
    that bus and damping, the Nyquist test without delay, the per-point loci on the
    Nyquist range with the resonance points of the loop's poles, every crossover
    bisected (:func:`psm.model.stability.delay_margin`)."""
    return point_interval(ctx, i, j)[0]


@memoized
def spot_delay(ctx: Context) -> float | None:
    """The delay [s] of the spot checks, from the map itself: along :func:`spot_row`,
    for each point of finite positive margin its own unstable delay (the growth-rate
    gate's ``unstable_delay_factor`` times the margin, or the middle of its first
    unstable interval if the loop is stable again before, :func:`point_interval`), the
    one that leaves as many points on the smaller side of the boundary as can be (ties:
    the shorter delay); points past the end of their first unstable interval count on
    neither side. None where no point of the row has a finite positive margin."""
    i = spot_row(ctx)
    m = stability_map_result(ctx).grid
    row = [m.delay_margin[i, j] for j in range(m.dampings.size)]
    finite = [j for j, v in enumerate(row) if np.isfinite(v) and v > 0.0]
    if not finite:
        return None
    factor = ctx.gates["stability.growth_rate"].param("unstable_delay_factor")
    intervals = {j: point_interval(ctx, i, j) for j in finite}
    candidates = [
        inside(a, b, min(factor * a, float(np.sqrt(a * b)))) for a, b in intervals.values()
    ]

    def balance(t: float) -> tuple[int, float]:
        unstable = sum(
            1 for j, v in enumerate(row) if v <= t and intervals.get(j, (v, np.inf))[1] > t
        )
        stable = sum(1 for v in row if v > t)
        return min(unstable, stable), -t

    best: float = max(candidates, key=balance)
    return best


@memoized
def spots(ctx: Context) -> list[Spot]:
    """The spot checks at :func:`spot_delay` along :func:`spot_row`: the points nearest
    the boundary on each side (``spot_count`` per side) whose loop mode (Newton from the
    peak of the loci) grows or decays by at least ``min_growth`` e-folds over the fitted
    half of its record (``|Re s| T / 2``, the record as long as :func:`map_seconds` lets
    it: what a record of that length can tell from zero, stability.growth_rate's
    parameter); points past the end of their first unstable interval are left out (the
    map's margin does not say their side)."""
    tau = spot_delay(ctx)
    if tau is None:
        return []
    per_side = spot_count(ctx)
    res = stability_map_result(ctx)
    m = res.grid
    i = spot_row(ctx)
    fac = float(m.factors[i])
    min_growth = ctx.gates["stability.growth_rate"].param("min_growth")
    osm = cases(ctx)[0]
    filt = filters(ctx)
    found: dict[bool, list[Spot]] = {True: [], False: []}
    for j in np.argsort(np.abs(np.log(m.delay_margin[i] / tau))):
        margin = float(m.delay_margin[i, j])
        past = 0.0 < margin <= tau and point_interval(ctx, i, int(j))[1] <= tau
        if past:
            continue
        c_f = float(m.dampings[j])
        plant = smap.with_bus_mass(osm.exact.with_damping(c_f), res.body, fac)
        fn = st.loop_fn(plant, map_gains(ctx)(c_f), filt, tau)
        try:
            root = st.rightmost_root(fn, 2j * np.pi * float(m.peak_freq[i, j]))
        except ParameterError:
            continue
        seconds = map_seconds(ctx, root)
        spot = Spot(fac, c_f, tau, margin, root, seconds)
        side = found[spot.stable]
        # decisive, and the mode Newton found on the side the map says
        decisive = abs(root.real) * seconds / 2 >= min_growth and (root.real < 0) == spot.stable
        if decisive and len(side) < per_side:
            side.append(spot)
        if all(len(v) == per_side for v in found.values()):
            break
    return sorted(found[False] + found[True], key=lambda x: x.c_f)


def spot_count(ctx: Context) -> int:
    """Spot checks per side of the boundary (the gate's, fewer in a quick run)."""
    gate = ctx.gates["stability.map"]
    return int(gate.param("spot_count_quick" if ctx.quick else "spot_count"))


def map_seconds(ctx: Context, root: complex | None = None) -> float:
    """Length of a spot-check record [s], quick or not: :data:`MAP_SECONDS`, or
    longer where the point's loop mode ``root`` needs it for its fitted half to resolve
    ``min_growth`` e-folds and ``min_periods`` periods, at most the growth-rate gate's
    ``max_seconds`` (``max_seconds_quick``)."""
    if root is None:
        return MAP_SECONDS
    gate = ctx.gates["stability.growth_rate"]
    window = max(
        gate.param("min_growth") / max(abs(root.real), 1e-300),
        gate.param("min_periods") * 2 * np.pi / max(abs(root.imag), 1e-300),
    )
    cap = gate.param("max_seconds_quick" if ctx.quick else "max_seconds")
    return float(max(MAP_SECONDS, min(2.0 * window, cap)))


def map_needs(ctx: Context) -> list[Need]:
    """The map, its sub-grid through the grid sweep (:mod:`psm.validation.map_grid`) and
    its spot checks in PyBullet (chosen from the map, so planned once the map is made)."""
    return [map_need(ctx), *map_grid.grid_needs(ctx)] + [map_spot(ctx, sp) for sp in spots(ctx)]


def _past(ctx: Context) -> Any:
    """Whether the map's point (``i``, ``j``) is stable again at ``tau``, past the end of
    its first unstable interval (:func:`point_interval`)."""
    return lambda i, j, tau: point_interval(ctx, i, j)[1] <= tau


def map_spot_job(ctx: Context, spot: Any) -> PyBulletJob:
    """A spot check of the stability map (:class:`Spot`): the design with
    its bus ``spot.factor`` times as heavy, the paper's controller for ``spot.c_f`` and
    ``spot.delay`` in the loop, from rest after the kick of :func:`stability_job`."""
    from psm.model.support import scaled_support

    d = ctx.design
    dt = stability_dt(d)
    n = round(spot.seconds / dt)
    osm = cases(ctx)[0]
    tag = f"map_{spot.factor:.6g}"
    support = scaled_support(d.support_module, mass=spot.factor, name=tag)
    fine = [f"{leg}_slide" for leg in osm.pose.pin.leg_names[3:]]
    return _kicked_loop_job(
        ctx, f"{n * dt:g} s of the map point {spot.factor * d.support_module.body.mass:.0f} "
        f"kg, {spot.c_f:.1f} N*s/m, delay {spot.delay * 1e3:.0f} ms",
        ctx.urdf_for(d, support, tag), osm.pose.analytic.coarse, n, dt,
        map_gains(ctx)(spot.c_f), d.control, spot.delay, dict.fromkeys(fine, spot.c_f),
    )  # fmt: skip


def _map_spot(ctx: Context, spot: Any) -> TimeHistory:
    return run_pybullet_job(map_spot_job(ctx, spot))


def map_spot(ctx: Context, spot: Any) -> Need:
    """A spot check of the stability map in PyBullet (:func:`map_spot_job`)."""
    return Need(
        "pybullet", _map_spot, (spot,),
        f"pybullet: map point x{spot.factor:.3g} bus mass, {spot.c_f:.1f} N*s/m, delay "
        f"{spot.delay * 1e3:.0f} ms",
    )  # fmt: skip


def map_spot_run(ctx: Context, spot: Any) -> TimeHistory:
    return ctx.result(map_spot(ctx, spot))


def stability_map(ctx: Context) -> Record:
    gate = ctx.gates["stability.map"]
    res = stability_map_result(ctx)
    m = res.grid
    d = ctx.design
    per_point = point_margin(ctx, 0, 0)
    batched = float(m.delay_margin[0, 0])
    if np.isfinite(per_point) and per_point > 0.0:
        exactness = abs(batched - per_point) / per_point
    else:  # infinite or zero by both paths, or a difference of kind
        exactness = 0.0 if batched == per_point else np.inf
    checks = spots(ctx)
    via_grid = map_grid.grid_check(ctx, m, _past(ctx))
    rows = []
    wrong = 0
    for sp in checks:
        h = map_spot_run(ctx, sp)
        v = time_verdict(ctx, h)
        # the side the record shows: the sign of its dominant mode's rate over the second
        # half (a slow growth can hide under the kick's transient in end/start)
        fit = st.fit_mode(h.t, h.fine_force, h.t[-1] / 2)
        seen = verdict(fit.sigma < 0)
        ok = (seen == "stable") == sp.stable
        wrong += not ok
        rows.append({
            "bus_mass_kg": sp.factor * d.support_module.body.mass,
            "c_f": sp.c_f,
            "delay_s": sp.delay,
            "map_margin_s": sp.margin,
            "map": verdict(sp.stable),
            "loop_mode": [sp.root.real, sp.root.imag / (2 * np.pi)],
            "pybullet": seen,
            "end_over_start": v["end_over_start"],
            "record_s": sp.seconds,
            "fit_window_s": fit.window,
            "pybullet_mode": [fit.sigma, fit.freq],
        })  # fmt: skip
    slices = {f"{t:g}": float(np.mean(m.stable(t))) for t in MAP_DELAYS}
    finite = np.isfinite(m.delay_margin)
    smallest = float(np.min(m.delay_margin))
    i0, j0 = np.unravel_index(int(np.argmin(m.delay_margin)), m.delay_margin.shape)
    # the boundary of "stable for any delay" (the loop gain below one) against v
    v_any = []
    for j, c in enumerate(m.dampings):
        above = np.flatnonzero(finite[:, j])
        first = int(above.max()) + 1 if above.size else 0
        v_any.append({
            "c_f": float(c),
            "bus_mass_kg": float(m.factors[first] * d.support_module.body.mass)
            if first < m.factors.size else None,
            "v": float(m.mobility[first]) if first < m.factors.size else None,
        })  # fmt: skip
    v_finite = m.mobility[:, None] * np.ones_like(m.delay_margin)
    v_lo = float(v_finite[finite].min()) if finite.any() else None
    v_hi_any = float(v_finite[~finite].max()) if (~finite).any() else None
    path, fig = ctx.figure_path("stability_map.png")
    _map_figure(ctx, res, checks, rows, via_grid.points, path)
    n_side = {s: sum(1 for r in rows if r["map"] == s) for s in ("stable", "unstable")}
    lengths = ", ".join(f"{r['record_s']:g}" for r in rows) or "no"
    detail = (
        f"the paper's controller (Appendix A gains for each damping) on the exact plant at "
        f"(0, 0, 0) deg, the design's bus scaled from {m.factors[0]:.3g} to "
        f"{m.factors[-1]:.3g} times ({m.factors[0] * d.support_module.body.mass:.0f} kg to "
        f"{m.factors[-1] * d.support_module.body.mass:.0f} kg; the lighter module is "
        f"{res.light:.3f}) x fine damping {m.dampings[0]:g}-{m.dampings[-1]:g} N*s/m, "
        f"{m.factors.size} x {m.dampings.size} points, {MAP_FREQ_HZ[2]} frequencies "
        f"({m.refined} windings decided by the adaptive Nyquist test). The delay margin of "
        f"each point gives every delay slice at once: smallest {smallest * 1e3:.1f} ms "
        f"(at {m.factors[i0] * d.support_module.body.mass:.0f} kg, {m.dampings[j0]:.1f} "
        "N*s/m), "
        + (
            "so the whole grid is stable at every delay up to 0.05 s (the paper's 0.02 s "
            "among them): no boundary lies in 0-0.05 s"
            if smallest > 0.05
            else "so the boundary crosses 0-0.05 s"
        )
        + "; fraction stable at every delay up to "
        + ", ".join(f"{k} s {v:.2f}" for k, v in slices.items())
        + ". Stable for any delay (loop gain below one) from "
        + ", ".join(
            f"{r['bus_mass_kg']:.0f} kg (v {r['v']:.2f})" if r["v"] is not None else "beyond"
            for r in v_any[:: max(1, len(v_any) // 4)]
        )
        + " at fine dampings "
        + ", ".join(f"{r['c_f']:.0f}" for r in v_any[:: max(1, len(v_any) // 4)])
        + " N*s/m"
        + (f"; finite margins occur with v down to {v_lo:.2f}" if v_lo is not None else "")
        + (f", and v up to {v_hi_any:.2f} is stable for any delay" if v_hi_any else "")
        + ". The paper does not claim that v < 1 makes the loop stable; it argues (Eq. "
        "64, under v < 1) that more damping of G_P or a smaller ratio of payload to "
        "support-module mass makes the loop more robust: "
        + (
            "on the map the delay margin grows with the fine damping and with the bus mass "
            "at every point, as that argument says"
            if _margin_grows(m)
            else "on the map the delay margin does NOT grow everywhere with the fine "
            "damping and the bus mass"
        )
        + ", and v alone does not draw the boundary, the fine damping decides with it. "
        "PyBullet at "
        + (
            f"{checks[0].delay:g} s (the map's own: between neighbouring margins of the row, "
            "splitting it most evenly)"
            if checks
            else "no delay (no boundary crosses the row)"
        )
        + " along the damping at the lighter module's mass, "
        f"{n_side['unstable']} points the map calls unstable and {n_side['stable']} it "
        f"calls stable (kicked, records of {lengths} s, the side read from the "
        "sign of the dominant mode's fitted rate): "
        + "; ".join(
            f"{r['bus_mass_kg']:.0f} kg, {r['c_f']:.0f} N*s/m: map {r['map']} (margin "
            f"{fmt_delay(r['map_margin_s'])}, loop mode {r['loop_mode'][0]:+.3f} 1/s) -> "
            f"{r['pybullet']} (fitted {r['pybullet_mode'][0]:+.3f} 1/s at "
            f"{r['pybullet_mode'][1]:.3f} Hz, end/start {r['end_over_start']:.2g})"
            for r in rows
        )
    )
    # judged where both sides have a decisive spot (a row no boundary crosses, or whose
    # points near it change too slowly for a record within the budget, has none)
    crossed = spot_delay(ctx) is not None and all(n_side.values())
    # not judged (None) where a side has no decisive spot: the part's status says so
    deviation = {"exactness": exactness, "pybullet": float(wrong) if crossed else None,
                 "grid_margin": via_grid.margin, "grid_verdicts": via_grid.verdicts}  # fmt: skip
    return finding_record(
        gate,
        paper="not studied (the paper tests four points at 0.02 s)",
        values={"analytic": smallest},
        figure=fig,
        detail=detail,
        agreement=agreement_part(
            gate,
            deviation,
            (
                f"{len(rows) - wrong} of {len(rows)} PyBullet spot checks on the side the map "
                f"predicts (of {2 * spot_count(ctx)} asked for)"
                if crossed
                else "PyBullet not judged: no decisive spot on "
                + ("either side" if not rows else "one side")
                + " of the boundary (no point of the row has a finite margin, or none near "
                "the boundary grows or decays by min_growth e-folds in a record within "
                "the budget)"
            )
            + f"; the map's margin at its lightest, least damped point against the "
            f"per-point loci: {exactness:.1e} relative; {via_grid.detail}",
        ),
        extra={
            "factors": m.factors.tolist(),
            "bus_mass_kg": (m.factors * d.support_module.body.mass).tolist(),
            "dampings": m.dampings.tolist(),
            "delay_margin_s": np.where(finite, m.delay_margin, -1.0).tolist(),
            "delay_margin_note": "-1: infinite (stable for any delay)",
            "peak_gain": m.peak_gain.tolist(),
            "mobility_v": m.mobility.tolist(),
            "stable_fraction": slices,
            "any_delay_boundary": v_any,
            "spots": rows,
            "spot_delay_s": spot_delay(ctx),
            "spots_on_the_predicted_side": len(rows) - wrong,
            "refined_windings": m.refined,
            "grid_check": {
                "axes": list(map_grid.grid_specs(ctx)),
                "controller": "point",
                "loop_delay_s": ctx.design.control.loop_delay,
                "points": via_grid.points,
                "reason": via_grid.reason,
            },
        },
    )


def _margin_grows(m: smap.StabilityMap) -> bool:
    """Whether the delay margin never falls as the bus mass or the fine damping grows
    (infinite margins compare as the largest)."""
    dm = np.where(np.isfinite(m.delay_margin), m.delay_margin, np.finfo(float).max)
    return bool(np.all(np.diff(dm, axis=0) >= 0.0) and np.all(np.diff(dm, axis=1) >= 0.0))


def _map_figure(
    ctx: Context, res: MapResult, checks: list[Spot], rows: list[dict[str, Any]],
    grid_points: list[dict[str, Any]], path: Any,
) -> None:  # fmt: skip
    from psm.paper import SUPPORT_CASES

    d = ctx.design
    m = res.grid
    mass = m.factors * d.support_module.body.mass
    cases_ = [
        figures_stability.MapCase(
            name=s.name,
            bus_mass_kg=(d.support_module_light if s.light else d.support_module).body.mass,
            c_f=d.actuators.c_f_large if s.large_damping else d.actuators.c_f,
        )
        for s in SUPPORT_CASES
    ]
    spots_ = [
        figures_stability.MapSpot(r["bus_mass_kg"], r["c_f"], r["map"], r["pybullet"]) for r in rows
    ]
    figures_stability.stability_map(
        mass, m.dampings, m.delay_margin, m.peak_gain, m.mobility, MAP_DELAYS, cases_, spots_,
        checks[0].delay if checks else None, path,
        grid_checked=[(p["factor"] * d.support_module.body.mass, p["c_f"], p["relative"])
                      for p in grid_points],
    )  # fmt: skip
