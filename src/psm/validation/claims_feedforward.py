"""Claims ``feedforward.*`` in the frequency domain: the paper's isolation controller
(Eq. 47-55) in the analytic model, Pinocchio's linear model and identified from PyBullet:
the largest attenuation, the 100-700 Hz amplification, the ideal controller on the exact
plant (Fig. 8). The time domain (Table 2, Fig. 9, exact gains, the engines' floor):
:mod:`psm.validation.claims_feedforward_time`.

Sources of the frequency-domain claims: ``analytic`` is the paper's own prediction (its
Appendix A model with the controller built on it); ``pinocchio`` is Pinocchio's linear
model closed with that same controller (its own state space); ``pybullet`` is identified
from PyBullet's closed-loop time response, with the controller discretized at the step
and fed the measured acceleration (one step of latency). The analytic model on exact
matrices with the paper's controller is the reference both engines are compared with:
continuous for Pinocchio, as the engine runs it for PyBullet (:func:`sampled_controller`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.control import feedforward as ff
from psm.model import transmissibility as tr
from psm.model.appendix_a import idealize
from psm.paper import (
    FEEDFORWARD_AMPLIFICATION_BAND_HZ,
    FEEDFORWARD_AMPLIFICATION_DB,
    FEEDFORWARD_MAX_ATTENUATION_DB,
    TEST_ORIENTATIONS_DEG,
)
from psm.validation import figures_frequency, runs
from psm.validation.claims_feedforward_time import (
    model_agreement,
    table2_needs,
)
from psm.validation.claims_transmissibility import (
    BAND,
    pybullet_orientations,
)
from psm.validation.context import Context
from psm.validation.feedforward_loops import (
    Rpy,
    identify_per_wrench,
    in_band,
    loop,
)
from psm.validation.gates import (
    Record,
    agreement_part,
    agreement_record,
    paper_record,
)
from psm.validation.work import Need, memoized

Array = NDArray[np.float64]


CArray = NDArray[np.complex128]


@dataclass(frozen=True)
class Attenuation:
    """Attenuation per frequency [dB] of each source at one orientation (PyBullet on
    its own grid, judged points only)."""

    freq: Array
    curves: dict[str, Array]
    pybullet_freq: Array | None = None
    pybullet: Array | None = None


@memoized
def attenuation(ctx: Context, rpy_deg: tuple[float, float, float]) -> Attenuation:
    """Attenuation [dB] of every source at the orientation (PyBullet's identified where it
    runs)."""
    with_b = rpy_deg in pybullet_orientations(ctx)
    lp = loop(ctx, rpy_deg)
    a = {
        "analytic": ff.attenuation_db(lp.active["paper model"], lp.passive["paper model"]),
        "exact": ff.attenuation_db(lp.active["paper controller"], lp.passive["exact"]),
        "pinocchio": ff.attenuation_db(lp.active["pinocchio paper"], lp.pinocchio_passive),
        "exact gains": ff.attenuation_db(lp.active["exact gains"], lp.passive["exact"]),
    }
    out = Attenuation(lp.freq, a)
    if with_b:
        fb, sv_b = _judged_ratio(ctx, rpy_deg)
        out = Attenuation(lp.freq, a, fb, sv_b)
    return out


def _judged_ratio(ctx: Context, rpy: Rpy) -> tuple[Array, Array]:
    """PyBullet's attenuation [dB] where both identifications are judged."""
    f, sv_a, sv_p = _engine_identification(ctx, "pybullet", rpy)
    return f, tr.db(sv_a / sv_p)


def _extremes(att: Attenuation) -> dict[str, dict[str, float]]:
    """Deepest attenuation and largest value in the 100-700 Hz band, per source [dB]."""
    out = {}
    band = in_band(att.freq)
    for name, c in att.curves.items():
        out[name] = {"max_attenuation": float(c.min()), "amplification": float(c[band].max())}
    if att.pybullet is not None and att.pybullet_freq is not None and att.pybullet.size:
        b = in_band(att.pybullet_freq)
        out["pybullet"] = {
            "max_attenuation": float(att.pybullet.min()),
            "amplification": float(att.pybullet[b].max()) if b.any() else float("nan"),
        }
    return out


def _ideal_variant(ctx: Context) -> dict[str, dict[str, float]]:
    """The ideal variant, where Appendix A is exact: the paper's controller on its plant,
    analytic and Pinocchio, at every orientation (frequency domain)."""
    variant = idealize(ctx.design)
    out = {}
    for rpy in TEST_ORIENTATIONS_DEG:
        lp = loop(ctx, rpy, variant)
        f = lp.freq
        a = ff.attenuation_db(lp.active["paper controller"], lp.passive["exact"])
        p = ff.attenuation_db(lp.active["pinocchio paper"], lp.pinocchio_passive)
        out[str(rpy)] = {
            "analytic_max_attenuation": float(a.min()),
            "pinocchio_max_attenuation": float(p.min()),
            "analytic_amplification": float(a[in_band(f)].max()),
            "pinocchio_amplification": float(p[in_band(f)].max()),
        }
    return out


@memoized
def _engine_identification(ctx: Context, engine: str, rpy: Rpy) -> tuple[Array, Array, Array]:
    """Frequencies judged (every output's coherence above the gate's limit in the passive
    and the active run) and the identified ``sigma_max`` of the active transmissibility
    ``H_theta H_base^-1`` and of the passive one, from one engine's runs."""
    coherence = ctx.gates["transmissibility.engines_db"].param("coherence")
    p = identify_per_wrench(ctx, runs.passive_run(ctx, engine, rpy), rpy)
    a = identify_per_wrench(ctx, runs.controlled_run(ctx, engine, rpy, "paper"), rpy)
    ok = np.all(p.coherence > coherence, axis=1) & np.all(a.coherence > coherence, axis=1)
    sv_a = tr.singular_values(a.h[:, :3] @ np.linalg.inv(a.h[:, 3:]))[:, 0]
    sv_p = tr.singular_values(p.h[:, :3] @ np.linalg.inv(p.h[:, 3:]))[:, 0]
    return p.freq[ok], sv_a[ok], sv_p[ok]


def analytic_agreement(ctx: Context) -> float:
    """The analytic part of :func:`_agreement`: the active transmissibility on the exact
    plant (the paper's controller, or the user's) against Pinocchio's closed loop, the
    largest 2-norm difference over ``sigma_max`` of the passive one, four orientations."""
    dev_p = 0.0
    for rpy in TEST_ORIENTATIONS_DEG:
        lp = loop(ctx, rpy)
        diff = np.linalg.norm(
            lp.active["paper controller"] - lp.active["pinocchio paper"], 2, axis=(1, 2)
        )
        scale = tr.singular_values(lp.passive["exact"])[:, 0]
        dev_p = max(dev_p, float(np.max(diff / scale)))
    return dev_p


def _agreement(ctx: Context) -> tuple[dict[str, float], dict[str, Any]]:
    """Analytic (exact plant, paper's controller) against Pinocchio's closed loop, as a
    2-norm difference over ``sigma_max(G_P)``; and PyBullet's identified active
    transmissibility against the Pinocchio simulator's, identified the same way from the
    same realization, as a ratio to the resolution of the time-domain check
    (``pybullet_pinocchio`` of :func:`model_agreement`): a resolution, not an error bound;
    a relative difference per frequency held to a broadband one."""
    dev_p = analytic_agreement(ctx)
    bounds = {o: v["bound"] for o, v in model_agreement(ctx, "paper")["pybullet_pinocchio"].items()}
    ratio, judged, lowest = 0.0, 0, np.inf
    for rpy in pybullet_orientations(ctx):
        fb, sb, _ = _engine_identification(ctx, "pybullet", rpy)
        fp, sp, _ = _engine_identification(ctx, "pinocchio", rpy)
        both = np.intersect1d(fb, fp)
        ib, ip = np.searchsorted(fb, both), np.searchsorted(fp, both)
        rel = np.abs(sb[ib] - sp[ip]) / sp[ip]
        if rel.size:
            ratio = max(ratio, float(rel.max()) / bounds[rpy])
            judged += int(rel.size)
            lowest = min(lowest, float(both.min()))
    extra = {"pybullet_points_judged": judged, "pybullet_lowest_hz": lowest}
    # no point coherent enough to judge: the check has nothing, which is not a pass
    return {"analytic": dev_p, "pybullet": ratio if judged else np.inf}, extra


def max_attenuation(ctx: Context) -> Record:
    gate = ctx.gates["feedforward.max_attenuation_db"]
    per = {str(rpy): _extremes(attenuation(ctx, rpy)) for rpy in TEST_ORIENTATIONS_DEG}
    sources = ("analytic", "pinocchio", "pybullet")
    # PyBullet with no coherent point has no value (its agreement part then fails)
    worst = {
        s: max((per[o][s]["max_attenuation"] for o in per if s in per[o]), default=np.nan)
        for s in sources
    }
    limit = -FEEDFORWARD_MAX_ATTENUATION_DB
    dev, extra = _agreement(ctx)
    path, figure = ctx.figure_path("feedforward.png")
    _figure(ctx, path)
    return paper_record(
        gate,
        paper=f"more than {FEEDFORWARD_MAX_ATTENUATION_DB:g} dB at every orientation",
        values=worst,
        tolerance=limit,
        reproduced=worst["analytic"] <= limit and worst["pinocchio"] <= limit,
        figure=figure,
        detail="deepest attenuation sigma_max(active) / sigma_max(passive), 0.1-1000 Hz, "
        "with the paper's controller (Appendix A gains, Eq. 55 filters), the least deep of "
        "the four orientations: "
        + ", ".join(f"{s} {v:.1f} dB" for s, v in worst.items())
        + f"; on exact matrices the same controller reaches "
        f"{max(per[o]['exact']['max_attenuation'] for o in per):.1f} dB, exact gains "
        f"{max(per[o]['exact gains']['max_attenuation'] for o in per):.1f} dB. PyBullet's "
        f"value is its deepest judged point ({extra['pybullet_points_judged']} coherent "
        f"points from {extra['pybullet_lowest_hz']:g} Hz): the deepest attenuation lies "
        f"below the record's resolution, where the engine cannot judge",
        agreement=agreement_part(
            gate,
            dev,
            f"active transmissibility of the paper's controller on the exact plant, "
            f"analytic against Pinocchio's closed loop: largest 2-norm difference "
            f"{dev['analytic']:.1e} of sigma_max(G_P); PyBullet's identified sigma_max "
            f"against the Pinocchio simulator's (same realization, same discrete "
            f"controller, same identification): largest relative difference "
            f"{dev['pybullet']:.2f} of the resolution it is held to (that of the time-domain "
            f"check, feedforward.rms_rejection_pct)",
        ),
        extra={"per_orientation": per, "ideal_variant": _ideal_variant(ctx), **extra},
    )


def amplification(ctx: Context) -> Record:
    gate = ctx.gates["feedforward.amplification_100_700hz_db"]
    per = {str(rpy): _extremes(attenuation(ctx, rpy)) for rpy in TEST_ORIENTATIONS_DEG}
    sources = ("analytic", "pinocchio", "pybullet")
    worst = {s: max(per[o][s]["amplification"] for o in per if s in per[o]) for s in sources}
    limit = FEEDFORWARD_AMPLIFICATION_DB
    lo, hi = FEEDFORWARD_AMPLIFICATION_BAND_HZ
    dt = ctx.design.disturbance.time_step
    edge = ctx.design.control.lowpass_stop
    band = np.linspace(BAND[0], BAND[1], 2000)
    phase = ff.lowpass_phase_error(ctx.design.control, dt, band)
    at_edge = float(ff.lowpass_phase_error(ctx.design.control, dt, [edge])[0])
    return paper_record(
        gate,
        paper=f"at most {limit:g} dB in {lo:g}-{hi:g} Hz",
        values=worst,
        tolerance=limit,
        reproduced=all(np.isfinite(v) and v <= limit for v in worst.values()),
        figure="figures/feedforward.png",
        detail=f"largest sigma_max(active) / sigma_max(passive) in {lo:g}-{hi:g} Hz with the "
        "paper's controller, worst orientation: "
        + ", ".join(f"{s} {v:+.2f} dB" for s, v in worst.items())
        + "; it is the low-pass M(s) lagging the acceleration term, (1 - M) of the "
        f"feedthrough; exact gains "
        f"{max(per[o]['exact gains']['amplification'] for o in per):+.2f} dB. In the "
        f"engines the controller is discrete at {dt:g} s: bilinear filters with the "
        f"{edge:g} Hz stop edge prewarped, phase error against M(s) {at_edge:+.2f} deg at "
        f"{edge:g} Hz and at most {float(np.max(np.abs(phase))):.1f} deg below it; the "
        f"measured acceleration adds one step of latency ({360 * edge * dt:.0f} deg at "
        f"{edge:g} Hz)",
        extra={
            "per_orientation": per,
            "lowpass_phase_error_deg": {"at_edge": at_edge, "max": float(np.max(np.abs(phase)))},
        },
    )


def ideal_exact(ctx: Context) -> Record:
    gate = ctx.gates["feedforward.ideal_exact"]
    worst, pin = 0.0, 0.0
    for rpy in TEST_ORIENTATIONS_DEG:
        lp = loop(ctx, rpy)
        for active, passive in (
            (lp.active["ideal, Appendix A"], lp.passive["paper model"]),
            (lp.active["ideal, exact"], lp.passive["exact"]),
        ):
            ratio = tr.singular_values(active)[:, 0] / tr.singular_values(passive)[:, 0]
            worst = max(worst, float(ratio.max()))
        r = (
            tr.singular_values(lp.active["pinocchio ideal"])[:, 0]
            / tr.singular_values(lp.pinocchio_passive)[:, 0]
        )
        pin = max(pin, float(r.max()))
    return agreement_record(
        gate,
        values={"analytic": worst, "pinocchio": pin},
        deviation=max(worst, pin),
        detail="K_wop without filters (Eq. 50) on the model its gains come from, four "
        "orientations, largest sigma_max(active) / sigma_max(passive) over 0.1-1000 Hz: "
        f"analytic (Appendix A and exact) {worst:.1e}, an identity of the algebra up to "
        f"round-off; Pinocchio's own linear model closed with K_wop of the exact "
        f"matrices {pin:.1e}, the independent check",
    )


def max_attenuation_needs(ctx: Context) -> list[Need]:
    """The paper controller's runs (identified per wrench, and checked as in Table 2)."""
    return table2_needs("paper")(ctx)


amplification_needs = max_attenuation_needs


def _figure(ctx: Context, path: Any) -> None:
    panels = []
    for rpy in TEST_ORIENTATIONS_DEG:
        att = attenuation(ctx, rpy)
        lp = loop(ctx, rpy)
        panels.append(
            figures_frequency.FeedforwardPanel(
                title=f"{rpy} deg",
                freq_hz=att.freq,
                passive=tr.singular_values(lp.passive["exact"])[:, 0],
                active={
                    "analytic": tr.singular_values(lp.active["paper model"])[:, 0],
                    "exact": tr.singular_values(lp.active["paper controller"])[:, 0],
                    "pinocchio": tr.singular_values(lp.active["pinocchio paper"])[:, 0],
                    "exact gains": tr.singular_values(lp.active["exact gains"])[:, 0],
                },
                attenuation_db=att.curves,
                pybullet_freq_hz=att.pybullet_freq,
                pybullet_db=att.pybullet,
            )
        )
    figures_frequency.feedforward(
        panels,
        -FEEDFORWARD_MAX_ATTENUATION_DB,
        FEEDFORWARD_AMPLIFICATION_DB,
        FEEDFORWARD_AMPLIFICATION_BAND_HZ,
        path,
    )
