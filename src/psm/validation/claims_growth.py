"""Claim ``stability.growth_rate``: each engine's measured dominant mode of the kicked
loop against the root of det(E6 - L(s)) = 0 it lands on, at the design's delay and beyond
the smallest delay margin, where the loop must grow (paper Sec. 4.2; the cases and runs:
:mod:`psm.validation.stability_cases`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.model import stability as st
from psm.signals.timedomain import TimeHistory
from psm.validation import figures_stability, three_way
from psm.validation.context import Context
from psm.validation.gates import (
    Record,
    agreement_record,
)
from psm.validation.stability_cases import (
    PADE_ORDER,
    Prediction,
    cases,
    growth_engines,
    growth_runs,
    prediction,
    stability_run,
    unstable_case,
    unstable_delay,
)

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


@dataclass(frozen=True)
class GrowthFit:
    """One engine run's dominant mode against the loop roots it is compared with."""

    fit: st.ModeFit
    nearest: complex  # the root nearest the fitted mode [1/s]
    bound: tuple[float, float]  # what the record resolves, in rate and angular frequency
    ratio: float  # largest of the differences to ``nearest`` over ``bound``
    resolved: bool  # the fit explains the record (residual) over enough periods
    judged: bool  # resolved, and the record can tell the rightmost root's rate from zero
    keeps_pace: bool  # the nearest root grows as fast as the rightmost, within the bound


def growth_fit(ctx: Context, pred: Prediction, h: TimeHistory, soft: float = 0.0) -> GrowthFit:
    """The dominant mode of ``h`` (the applied fine forces over the record's second half)
    against the roots of ``pred`` (:data:`stability.growth_rate`'s parameters); ``soft``:
    the relative shift of the engine's modes its soft closures allow (MuJoCo's ``1 - d``,
    :func:`psm.validation.claims_time.softness`; 0 for hard closures), added to the bound
    as ``soft |root|`` in rate and in angular frequency."""
    gate = ctx.gates["stability.growth_rate"]
    fit = st.fit_mode(h.t, h.fine_force, h.t[-1] / 2)
    r0 = complex(pred.roots[0])
    nearest = complex(pred.roots[int(np.argmin(np.abs(pred.roots - fit.s)))])
    disc = pred.discrete[nearest]
    # the record resolves a mode to about 1 / (its length) in rate and in angular
    # frequency; the engines step a discrete loop whose pole differs from the continuous
    # root by the discretization
    b_sigma = 1.0 / fit.window + abs(disc.real - nearest.real) + soft * abs(nearest)
    b_omega = 1.0 / fit.window + abs(disc.imag - nearest.imag) + soft * abs(nearest)
    ratio = max(
        abs(fit.sigma - nearest.real) / b_sigma,
        abs(2 * np.pi * fit.freq - nearest.imag) / b_omega,
    )
    resolved = (
        fit.residual <= gate.param("max_fit_residual")
        and fit.freq * fit.window >= gate.param("min_periods")
    )  # fmt: skip
    # the record can resolve the rightmost root (its rate and its period), and the fit
    # resolved the record
    enough = (
        abs(r0.real) * fit.window >= gate.param("min_growth")
        and abs(r0.imag) / (2 * np.pi) * fit.window >= gate.param("min_periods")
    )  # fmt: skip
    judged = resolved and enough
    return GrowthFit(
        fit=fit,
        nearest=nearest,
        bound=(b_sigma, b_omega),
        ratio=ratio,
        resolved=resolved,
        judged=judged,
        keeps_pace=nearest.real >= r0.real - b_sigma,
    )


def growth_rate(ctx: Context) -> Record:
    gate = ctx.gates["stability.growth_rate"]
    rows: dict[str, Any] = {}
    engines = growth_engines()
    ratio = dict.fromkeys(engines, 0.0)
    pade_dev = 0.0
    lagging: list[str] = []
    for name, delay in growth_runs(ctx):
        c = next(x for x in cases(ctx) if x.name == name)
        pred = prediction(ctx, c, delay)
        # how far Newton moved the Pade poles it started from (reported, not judged: no
        # bound is derived for it), where the Pade approximant holds (|s| tau <
        # pade_reach) and the records look (Re s > seen)
        for r in pred.roots:
            if abs(r) * delay < gate.param("pade_reach") and r.real > gate.param("seen"):
                pade_dev = max(pade_dev, float(np.min(np.abs(pred.pade - r)) / abs(r)))
        label = f"{name} at {delay * 1e3:.0f} ms"
        r0 = complex(pred.roots[0])
        rows[label] = {"rightmost_root": [r0.real, r0.imag / (2 * np.pi)]}
        for e in engines:
            g = growth_fit(ctx, pred, stability_run(ctx, e, name, delay), _soft(e))
            if g.judged:
                ratio[e] = max(ratio[e], g.ratio)
                if r0.real > 0 and not g.keeps_pace:
                    lagging.append(f"{e} {label}")
            disc = pred.discrete[g.nearest]
            rows[label][e] = {
                "sigma": g.fit.sigma,
                "freq_hz": g.fit.freq,
                "window_s": g.fit.window,
                "fit_residual": g.fit.residual,
                "root": [g.nearest.real, g.nearest.imag / (2 * np.pi)],
                "discrete": [disc.real, disc.imag / (2 * np.pi)],
                "is_rightmost": bool(g.nearest == r0),
                "keeps_pace": g.keeps_pace,
                "ratio": g.ratio,
                "bound": list(g.bound),
                "resolved": g.resolved,
                "judged": g.judged,
            }
    judged = [k for k, v in rows.items() if all(v[e]["judged"] for e in engines)]
    grows = [k for k in judged if rows[k]["rightmost_root"][0] > 0]
    grower = unstable_case(ctx)
    growing = None if grower is None else f"{grower} at {unstable_delay(ctx, grower) * 1e3:.0f} ms"
    # the growing run judged by one engine and not the other: the engines step the same
    # loop and their records agree far closer than the fit's thresholds, so one resolving
    # the growth and the other not is a difference between them (fails); by neither, the
    # record cannot tell (not judged, below)
    by = [] if growing is None else [e for e in engines if rows[growing][e]["judged"]]
    mixed = 0 < len(by) < len(engines)
    deviation = max(ratio.values()) if grows and not lagging and not mixed else np.inf
    fig = _time_figure_path(ctx)
    detail = (
        "the dominant mode of each engine's run (one damped sinusoid fitted to the "
        "applied fine forces over the record's second half) against the root of "
        "det(E - L(s)) it lands on (Newton from the poles of a Pade realization, order "
        f"{PADE_ORDER}, its starting points, which it moves by up to {pade_dev:.1e} "
        "relative where the approximant holds: reported, not judged); bound: one over the "
        "fitted window in rate and in angular frequency (what a record of that length "
        "resolves with other modes near) plus the discretization (the stepped loop's pole, "
        "latency and delay buffer included, against the continuous root). "
        + "; ".join(
            f"{k}: root {v['rightmost_root'][0]:+.4f} 1/s at {v['rightmost_root'][1]:.3f} Hz"
            " (rightmost), measured "
            + ", ".join(f"{e} {v[e]['sigma']:+.4f} 1/s at {v[e]['freq_hz']:.3f} Hz"
                        + ("" if v[e]["resolved"] else " (not resolved: residual "
                           f"{v[e]['fit_residual']:.2f}, {v[e]['freq_hz'] * v[e]['window_s']:.1f}"
                           " periods)")
                        for e in engines)
            for k, v in rows.items()
        )
        + f". Judged: {', '.join(judged) or 'none'} (where the fit resolves its record, "
        "residual and periods, and the record, 1/window, can tell the rightmost root's "
        f"rate from zero), largest ratio to the bound {max(ratio.values()):.2f}; where the "
        "rightmost root grows the fit must land on a root growing as fast within the bound"
        + (f", and does NOT in {', '.join(lagging)}" if lagging else "")
        + (
            f"; the growing run ({growing}) is judged by {', '.join(by)} only: the engines "
            "differ on it (FAILS)"
            if mixed
            else ""
        )
        + ("" if grows else ", and no judged run grows")
        + ". Runs not judged are reported, not gated (on the reference design the stable "
        "cases' rightmost root is a support mode decaying in about a minute; in a few "
        "seconds the fit lands on the loop mode the kick excites most, or on beating "
        "support modes)"
    )  # fmt: skip
    three = _three_way(rows, engines)
    if three is not None:
        detail += (
            ". MuJoCo (soft closures: its bound adds (1 - d) |root|, "
            f"{_soft('mujoco'):.0e} relative) in the judged runs, fitted rates "
            + three_way.describe(three, "1/s")
        )
    if growing is None:
        return _not_judged(
            gate, detail + ". No case has a finite delay margin (every loop is stable for "
            "any delay): no run grows, nothing to judge", rows, pade_dev, fig,
        )  # fmt: skip
    if not by:
        cap = "max_seconds_quick" if ctx.quick else "max_seconds"
        return _not_judged(
            gate, detail + f". The growing run ({growing}) does not resolve its rightmost "
            f"root (its record is capped at the gate's {cap}, or its fit does not resolve "
            "it): nothing decided", rows, pade_dev, fig,
        )  # fmt: skip
    return agreement_record(
        gate,
        values={"analytic": None, **ratio, **({} if "mujoco" in ratio else {"mujoco": None})},
        reference="analytic",
        deviation=deviation,
        figure=fig,
        detail=detail,
        extra={"runs": rows, "pade_newton": pade_dev, "three_way": three},
    )


def _soft(engine: str) -> float:
    """The relative mode shift an engine's closures allow: MuJoCo's soft ones ``1 - d``,
    none for the hard closures of Pinocchio and PyBullet."""
    if engine != "mujoco":
        return 0.0
    from psm.validation.claims_time import softness

    return softness()


def _three_way(rows: dict[str, Any], engines: tuple[str, ...]) -> dict[str, Any] | None:
    """The fitted rates of the judged runs pairwise (largest difference [1/s] over them)
    and the odd one out, above the smallest rate bound (1 / window: below it the records
    cannot tell the engines apart); None without MuJoCo or without a judged run."""
    judged = [v for v in rows.values() if all(v[e]["judged"] for e in engines)]
    if "mujoco" not in engines or not judged:
        return None
    pairs = {
        f"{a} - {b}": max(abs(v[a]["sigma"] - v[b]["sigma"]) for v in judged)
        for a, b in (("pinocchio", "pybullet"), ("pinocchio", "mujoco"), ("pybullet", "mujoco"))
    }
    floor = min(v[e]["bound"][0] for v in judged for e in engines)
    return {"pairwise": pairs, "odd_one_out": three_way.odd_of_pairs(pairs, floor)}


def _not_judged(gate: Any, detail: str, rows: dict[str, Any], pade: float, fig: str) -> Record:
    """An agreement record with nothing to judge: status ``not judged``, the reason in
    its detail (the CI gate does not fail on it)."""
    return Record(
        id=gate.id, kind="agreement", unit=gate.unit, paper=None,
        values={"analytic": None, **dict.fromkeys(("pinocchio", "pybullet", "mujoco"))},
        reference="analytic",
        tolerance=gate.agreement_tol("analytic"), status="not judged", detail=detail,
        figure=fig, extra={"runs": rows, "pade_newton": pade},
    )  # fmt: skip


def _time_figure_path(ctx: Context) -> str:
    """The engines' time responses (drawn once, shown with stability.cases and
    stability.growth_rate)."""
    path, fig = ctx.figure_path("stability_time.png")
    if not path.exists():  # each claim's figures are its own (a task's folder)
        _time_figure(ctx, path)
    return fig


def _time_figure(ctx: Context, path: Any) -> None:
    panels = []
    for name, delay in growth_runs(ctx):
        c = next(x for x in cases(ctx) if x.name == name)
        pred = prediction(ctx, c, delay)
        series = {}
        for e in growth_engines():
            h = stability_run(ctx, e, name, delay)
            series[e] = (h.t, np.linalg.norm(h.fine_force, axis=1))
        panels.append(
            figures_stability.StabilityTimePanel(
                title=f"{name}, delay {delay * 1e3:.0f} ms",
                series=series,
                rate_per_s=float(pred.roots[0].real),
            )
        )
    figures_stability.stability_time(panels, path)
