"""Claims ``feedforward.*``: the paper's isolation controller (Eq. 47-55) in the frequency
domain (analytic, Pinocchio's linear model, PyBullet identified) and in both engines'
time domain (Table 2, Fig. 8, Fig. 9), with exact gains and with the ideal controller.

Sources of the frequency-domain claims: ``analytic`` is the paper's own prediction (its
Appendix A model with the controller built on it); ``pinocchio`` is Pinocchio's linear
model closed with that same controller (its own state space); ``pybullet`` is identified
from PyBullet's closed-loop time response, with the controller discretized at the step
and fed the measured acceleration (one step of latency). The analytic model on exact
matrices with the paper's controller is the reference both engines are compared with:
continuous for Pinocchio, as the engine runs it for PyBullet (:func:`sampled_controller`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm import feedforward as ff
from psm import jitter
from psm import transmissibility as tr
from psm.appendix_a import idealize
from psm.engines import pinocchio_dynamics as pd
from psm.excitation import at_base_origin
from psm.paper import (
    FEEDFORWARD_AMPLIFICATION_BAND_HZ,
    FEEDFORWARD_AMPLIFICATION_DB,
    FEEDFORWARD_MAX_ATTENUATION_DB,
    FEEDFORWARD_REJECTION_PCT,
    TABLE2,
    TEST_ORIENTATIONS_DEG,
)
from psm.rotations import skew
from psm.support import body_com_in_base
from psm.timedomain import TimeHistory
from psm.validation import figures, runs
from psm.validation.claims_transmissibility import (
    BAND,
    pybullet_orientations,
    sigmas,
)
from psm.validation.context import Context
from psm.validation.durations import segment_seconds
from psm.validation.dynamics_cases import pose_case, state_space
from psm.validation.gates import (
    Record,
    agreement_part,
    agreement_record,
    finding_record,
    paper_record,
)
from psm.validation.identification import H1Estimate, h1
from psm.validation.work import Need, memoized

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

ENGINES = ("pinocchio", "pybullet")
Rpy = tuple[float, float, float]
#: The gate whose parameters are the thresholds of every time-domain feedforward claim
#: (``settle_fraction``, ``closure_margin``, ``power_falloff``; their reasons there).
TIME_DOMAIN_GATE = "feedforward.rms_rejection_pct"


def method_param(ctx: Context, name: str) -> float:
    """A threshold of the time-domain feedforward claims, from :data:`TIME_DOMAIN_GATE`."""
    return ctx.gates[TIME_DOMAIN_GATE].param(name)


def settle_fraction(ctx: Context) -> float:
    """The fraction of a record dropped before its RMS is taken (the suspension modes'
    decay; gates.toml)."""
    return method_param(ctx, "settle_fraction")


def grid(ctx: Context) -> Array:
    return np.logspace(np.log10(BAND[0]), np.log10(BAND[1]), 400 if ctx.quick else 2000)


def parseval_grid() -> Array:
    """Frequencies of the RMS predictions [Hz]: 1e-3 Hz to Nyquist at 1e-4 s, dense
    enough (4e-4 relative spacing, 25 points per half-power bandwidth) for the 0.5 %-
    damped array modes and the ~0.7 %-damped suspension modes, whose half-power
    bandwidths are 2 zeta f ~ 1e-2 f."""
    return np.geomspace(1e-3, 5000.0, 40_000)


@dataclass
class Loop:
    """Per orientation: passive and active transmissibility on ``freq`` from each model."""

    rpy_deg: tuple[float, float, float]
    freq: Array
    passive: dict[str, CArray]  # "paper model", "exact"
    active: dict[str, CArray]
    pinocchio_passive: CArray


def _controllers(ctx: Context, case: Any) -> dict[str, tuple[ff.Gains, ff.Filters | None]]:
    filters = ff.Filters.from_control(ctx.design.control)
    g_paper = ff.gains(case.analytic.linear, "Appendix A")
    g_exact = ff.gains(case.exact, "exact")
    return {"paper": (g_paper, filters), "exact": (g_exact, filters), "ideal": (g_exact, None)}


def pinocchio_closed_loop(ss: Any, h: CArray, k_acc: CArray) -> CArray:
    """The active transmissibility of Pinocchio's linear model with ``F_f = K a_b``
    closed around its own frequency responses ``h`` (all outputs, all inputs): with the
    measured acceleration ``a = H_aw w + H_au u``, ``u = (E - K H_au)^-1 K H_aw w``, and
    ``G_P = (H_tw + H_tu U)(H_bw + H_bu U)^-1`` (platform, base per wrench). The loop is
    closed in the frequency domain on Pinocchio's responses, not through Eq. 25-50;
    :meth:`psm.statespace.StateSpace.feedback` closes it in state space to the same
    numbers (tests)."""
    w, u = ss.input("wrench"), ss.input("fine_force")
    th, b, a = ss.output("platform"), ss.output("base"), ss.output("base_acc")
    gain = np.linalg.solve(np.eye(3) - k_acc @ h[:, a, u], k_acc @ h[:, a, w])
    theta = h[:, th, w] + h[:, th, u] @ gain
    base = h[:, b, w] + h[:, b, u] @ gain
    return np.asarray(theta @ np.linalg.inv(base))


def _k(g: ff.Gains, filters: ff.Filters | None, f: Array) -> CArray:
    return ff.k_wop(g, f) if filters is None else ff.k_we(g, filters, f)


def loop(ctx: Context, rpy_deg: tuple[float, float, float], design: Any = None) -> Loop:
    """The passive and active transmissibilities at the orientation from every source
    (on ``design``, default the run's)."""
    return _loop(ctx, rpy_deg, ctx.design if design is None else design)


@memoized
def _loop(ctx: Context, rpy_deg: tuple[float, float, float], design: Any) -> Loop:
    f = grid(ctx)
    case = pose_case(ctx, design, rpy_deg)
    ss = state_space(ctx, case)
    ctrl = _controllers(ctx, case)
    g_paper, filters = ctrl["paper"]
    active = {
        "paper model": ff.active_transmissibility(case.analytic.linear, _k(g_paper, filters, f), f),
        "paper controller": ff.active_transmissibility(case.exact, _k(g_paper, filters, f), f),
        "exact gains": ff.active_transmissibility(case.exact, _k(*ctrl["exact"], f), f),
        "ideal, Appendix A": ff.active_transmissibility(
            case.analytic.linear, ff.k_wop(g_paper, f), f
        ),
        "ideal, exact": ff.active_transmissibility(case.exact, _k(*ctrl["ideal"], f), f),
    }
    h = ss.frequency_response(f)
    s2 = tr.laplace(f) ** 2
    for name, (g, filt) in ctrl.items():
        k_acc = _k(g, filt, f) / s2  # the controller acts on the measured acceleration
        active[f"pinocchio {name}"] = pinocchio_closed_loop(ss, h, k_acc)
    return Loop(
        rpy_deg=rpy_deg,
        freq=f,
        passive={"paper model": tr.g_p(case.analytic.linear, f), "exact": tr.g_p(case.exact, f)},
        active=active,
        pinocchio_passive=pd.transmissibility(ss, f),
    )


def identify_per_wrench(
    ctx: Context, h: TimeHistory, rpy_deg: tuple[float, float, float]
) -> H1Estimate:
    """Multi-input H1 of platform rotation (3) and base motion (6) per support wrench
    (moved to the base origin), on the band of Fig. 8. The wrench is known exactly, so
    the coherence stays high down to the lowest bins, unlike an estimate from the
    measured base motion; ``G_P`` is then ``H_theta H_base^-1`` (as
    :func:`psm.engines.pinocchio_dynamics.transmissibility`)."""
    w = runs.excitation(ctx, rpy_deg).wrench[: h.samples]
    u = at_base_origin(w, body_com_in_base(ctx.design))
    nperseg = round(segment_seconds(ctx.quick) / h.dt)
    est = h1(u, np.hstack([h.platform, h.base]), fs=1.0 / h.dt, nperseg=nperseg)
    return est.within(*BAND)


def _band(f: Array) -> NDArray[np.bool_]:
    lo, hi = FEEDFORWARD_AMPLIFICATION_BAND_HZ
    return (f >= lo) & (f <= hi)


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
    band = _band(att.freq)
    for name, c in att.curves.items():
        out[name] = {"max_attenuation": float(c.min()), "amplification": float(c[band].max())}
    if att.pybullet is not None and att.pybullet_freq is not None and att.pybullet.size:
        b = _band(att.pybullet_freq)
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
            "analytic_amplification": float(a[_band(f)].max()),
            "pinocchio_amplification": float(p[_band(f)].max()),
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


def _agreement(ctx: Context) -> tuple[dict[str, float], dict[str, Any]]:
    """Analytic (exact plant, paper's controller) against Pinocchio's closed loop, as a
    2-norm difference over ``sigma_max(G_P)``; and PyBullet's identified active
    transmissibility against the Pinocchio simulator's, identified the same way from the
    same realization, as a ratio to the resolution of the time-domain check
    (``pybullet_pinocchio`` of :func:`model_agreement`): a resolution, not an error bound;
    a relative difference per frequency held to a broadband one."""
    dev_p = 0.0
    for rpy in TEST_ORIENTATIONS_DEG:
        lp = loop(ctx, rpy)
        diff = np.linalg.norm(
            lp.active["paper controller"] - lp.active["pinocchio paper"], 2, axis=(1, 2)
        )
        scale = tr.singular_values(lp.passive["exact"])[:, 0]
        dev_p = max(dev_p, float(np.max(diff / scale)))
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


# --------------------------------------------------------------------------------------
# time domain


def _window(ctx: Context, h: TimeHistory, samples: int | None = None) -> slice:
    n = h.samples if samples is None else samples
    return slice(round(settle_fraction(ctx) * n), n)


def _rms(ctx: Context, h: TimeHistory, samples: int | None = None) -> Array:
    return jitter.rms(h.platform[_window(ctx, h, samples)])


@dataclass(frozen=True)
class Table2:
    """Per engine and orientation: passive and active RMS per channel [rad] and the
    rejection [%]."""

    passive: dict[str, dict[Rpy, Array]]
    active: dict[str, dict[Rpy, Array]]

    def rejection(self, engine: str, rpy: Rpy) -> Array:
        return np.asarray(100.0 * (1.0 - self.active[engine][rpy] / self.passive[engine][rpy]))


def table2_needs(kind: str) -> Callable[[Context], list[Need]]:
    """The Needs of the time-domain claims of controller ``kind``: per orientation both
    engines' passive and controlled runs, Pinocchio's small-amplitude controlled run and
    the linear loop they are checked against."""

    def needs(ctx: Context) -> list[Need]:
        out: list[Need] = []
        for rpy in pybullet_orientations(ctx):
            for e in ENGINES:
                out += [runs.passive(ctx, e, rpy), runs.controlled(ctx, e, rpy, kind)]
            out += [runs.controlled_small(ctx, rpy, kind), linear_loop_need(ctx, rpy, kind)]
        return out

    needs.__qualname__ = f"table2_needs({kind!r})"
    return needs


def exact_gains_needs(ctx: Context) -> list[Need]:
    """The exact-gain runs and the paper controller's, compared over the same window."""
    return table2_needs("exact")(ctx) + table2_needs("paper")(ctx)


def max_attenuation_needs(ctx: Context) -> list[Need]:
    """The paper controller's runs (identified per wrench, and checked as in Table 2)."""
    return table2_needs("paper")(ctx)


amplification_needs = max_attenuation_needs


@memoized
def table2(ctx: Context, kind: str = "paper") -> Table2:
    """Table 2 from both engines' runs with the controller ``kind``."""
    passive: dict[str, dict[Rpy, Array]] = {e: {} for e in ENGINES}
    active: dict[str, dict[Rpy, Array]] = {e: {} for e in ENGINES}
    for rpy in pybullet_orientations(ctx):
        for e in ENGINES:
            h = runs.controlled_run(ctx, e, rpy, kind)
            passive[e][rpy] = _rms(ctx, runs.passive_run(ctx, e, rpy), h.samples)
            active[e][rpy] = _rms(ctx, h)
    return Table2(passive, active)


def _wrench_at_com(design: Any) -> Array:
    """The map from the wrench at the bus's centre of mass to the base-origin wrench."""
    t = np.eye(6)
    t[3:, :3] = skew(body_com_in_base(design))
    return t


@memoized
def predictions(ctx: Context, kind: str = "paper") -> dict[str, dict[Rpy, jitter.RmsPrediction]]:
    """Parseval predictions of the passive and active RMS per orientation, for the
    window the engines' RMS is taken over."""
    f = parseval_grid()
    t = _wrench_at_com(ctx.design)
    out: dict[str, dict[Rpy, jitter.RmsPrediction]] = {"passive": {}, "active": {}}
    for rpy in pybullet_orientations(ctx):
        case = pose_case(ctx, ctx.design, rpy)
        w = runs.excitation(ctx, rpy)
        psd = w.psd(f)
        length = runs.record_length(ctx, kind) * (1.0 - settle_fraction(ctx))
        theta0, _ = tr.wrench_response(case.exact, f)
        out["passive"][rpy] = jitter.predict_rms(f, jitter.output_psd(theta0 @ t, psd), length)
        k = ff.sampled_controller(runs.controller(ctx, rpy, kind), f)
        theta, _ = ff.closed_loop_wrench_response(case.exact, k, f)
        out["active"][rpy] = jitter.predict_rms(f, jitter.output_psd(theta @ t, psd), length)
    return out


def _per_channel(tab: Table2, pred: dict[str, dict[Rpy, jitter.RmsPrediction]]) -> dict[str, Any]:
    """Table 2 channel by channel, which the claim does not judge: the passive theta_p2 and
    theta_p3 relative to theta_p1 in the paper, the Parseval prediction and each engine
    (the paper's are about a third; the rejections per channel in the record)."""

    def ratios(rms: Array) -> list[float]:
        return [float(rms[1] / rms[0]), float(rms[2] / rms[0])]

    paper = {str(o): ratios(np.asarray(TABLE2[o].passive)) for o in tab.passive["pinocchio"]}
    ours = {str(o): ratios(p.rms) for o, p in pred["passive"].items()}
    engines = {e: {str(o): ratios(v) for o, v in tab.passive[e].items()} for e in tab.passive}
    flat = [x for v in paper.values() for x in v]
    flat_ours = [x for v in ours.values() for x in v]
    return {
        "reproduced": False,
        "why": "the paper's passive theta_p2, theta_p3 are about a third of theta_p1; ours "
        "are alike; the passive levels follow the unstated support module",
        "paper_passive_ratio": paper,
        "predicted_passive_ratio": ours,
        "engines_passive_ratio": engines,
        "paper_passive_ratio_range": [min(flat), max(flat)],
        "predicted_passive_ratio_range": [min(flat_ours), max(flat_ours)],
    }


def rms_rejection(ctx: Context) -> Record:
    gate = ctx.gates["feedforward.rms_rejection_pct"]
    tab = table2(ctx)
    worst = {e: min(float(tab.rejection(e, o).min()) for o in tab.active[e]) for e in ENGINES}
    limit = FEEDFORWARD_REJECTION_PCT
    rows = {}
    for o in tab.active["pinocchio"]:
        paper = TABLE2[o]
        rows[str(o)] = {
            "paper": {"passive": paper.passive, "active": paper.active,
                      "rejection": paper.rejection_pct},
            **{
                e: {
                    "passive": tab.passive[e][o].tolist(),
                    "active": tab.active[e][o].tolist(),
                    "rejection": tab.rejection(e, o).tolist(),
                }
                for e in ENGINES
            },
        }  # fmt: skip
    agreement = model_agreement(ctx, "paper")
    pred = predictions(ctx)
    path, figure = ctx.figure_path("table2.png")
    figures.table2(
        rows,
        {kind: {str(o): (p.rms, p.spread()) for o, p in pk.items()} for kind, pk in pred.items()},
        path,
    )
    o0 = next(iter(tab.active["pinocchio"]))
    per_channel = _per_channel(tab, pred)
    return paper_record(
        gate,
        paper=f"every channel above {limit:g} % (96.9-99.7 %)",
        values=worst,
        tolerance=limit,
        reproduced=all(v > limit for v in worst.values()),
        figure=figure,
        detail=f"0.1-1000 Hz support-wrench noise, the paper's controller, RMS of each "
        f"platform angle over the last {1 - settle_fraction(ctx):.0%} of the record: smallest "
        "rejection "
        + ", ".join(f"{e} {v:.2f} %" for e, v in worst.items())
        + f". At {o0} deg, Pinocchio passive "
        + ", ".join(f"{x:.2e}" for x in tab.passive["pinocchio"][o0])
        + " rad, active "
        + ", ".join(f"{x:.2e}" for x in tab.active["pinocchio"][o0])
        + " rad (paper "
        + ", ".join(f"{x:.2e}" for x in TABLE2[TEST_ORIENTATIONS_DEG[0]].passive)
        + " / "
        + ", ".join(f"{x:.2e}" for x in TABLE2[TEST_ORIENTATIONS_DEG[0]].active)
        + "); the passive level is a calibration of the disturbance (theta_p1 at (0, 0, 0)"
        f" deg predicted at {pred['passive'][o0].rms[0]:.3g} rad against the paper's "
        f"{TABLE2[TEST_ORIENTATIONS_DEG[0]].passive[0]:.3g}). Table 2 per channel is NOT "
        "reproduced (not judged here; the claim is the paper's > 95 % in every channel): "
        "the paper's passive theta_p2 and theta_p3 are "
        f"{per_channel['paper_passive_ratio_range'][0]:.2f}-"
        f"{per_channel['paper_passive_ratio_range'][1]:.2f} of its theta_p1, ours "
        f"{per_channel['predicted_passive_ratio_range'][0]:.2f}-"
        f"{per_channel['predicted_passive_ratio_range'][1]:.2f} (Parseval; the passive "
        "levels follow the support module's response, which the paper does not state)",
        agreement=agreement_part(
            gate, _worst(agreement), _agreement_detail(ctx, agreement, "paper's")
        ),
        extra={
            "table": rows,
            "per_channel": per_channel,
            "model_agreement": {
                e: {str(o): v for o, v in per.items()} for e, per in agreement.items()
            },
        },
    )


def _closure_term(ctx: Context, runs_: list[TimeHistory], rms: float) -> float:
    """The largest closure error measured in ``runs_`` (times ``closure_margin``: the runs
    sample it every few hundred steps, gates.toml) turned into a rotation over the
    smallest platform joint radius, relative to ``rms``."""
    radius = float(np.min(np.linalg.norm(ctx.design.platform_points, axis=1)))
    margin = method_param(ctx, "closure_margin")
    return margin * max(h.closure_error for h in runs_) / radius / rms


def _linear_loop(ctx: Context, rpy: Rpy, kind: str) -> tuple[Array, Array]:
    h = runs.controlled_run(ctx, "pinocchio", rpy, kind)
    ss = state_space(ctx, pose_case(ctx, ctx.design, rpy))
    loop_ = ff.discrete_loop(ss, runs.controller(ctx, rpy, kind), h.dt)
    w = runs.excitation(ctx, rpy).wrench[: h.samples]
    return ff.simulate_discrete_loop(loop_, at_base_origin(w, body_com_in_base(ctx.design)))


def linear_loop_need(ctx: Context, rpy: Rpy, kind: str) -> Need:
    """Pinocchio's linearization closed with the discrete controller ``kind`` as the
    engines step it (:func:`psm.feedforward.discrete_loop`), driven by the same wrench,
    over the Pinocchio run's length: platform rotation and base motion after each step."""
    return Need(
        "analytic", _linear_loop, (rpy, kind), f"linear loop at {rpy} deg, {kind} feedforward",
        deps=(runs.controlled(ctx, "pinocchio", rpy, kind),),
    )  # fmt: skip


def linear_loop(ctx: Context, rpy: Rpy, kind: str) -> tuple[Array, Array]:
    """The result of :func:`linear_loop_need`."""
    return ctx.result(linear_loop_need(ctx, rpy, kind))


def _norm(x: Array) -> float:
    return float(np.sqrt(np.sum(x**2)))


def model_agreement(ctx: Context, kind: str) -> dict[str, dict[Rpy, dict[str, float]]]:
    """The controlled runs of ``kind`` against the linear discrete loop of the same
    realization (:func:`linear_loop`), as normalized RMS differences of the platform
    rotation with their bounds.

    ``pinocchio``: the linear part of the Pinocchio runs against the loop. The runs at full
    amplitude ``y(1)`` and at ``a`` = :func:`runs.small_amplitude` ``y(a)`` (over the small
    run's window) separate the response's powers of the amplitude: ``N = |y(1) - y(a)/a|
    / (1 - a)`` is its amplitude-dependent part, and ``(y(a)/a - a y(1)) / (1 - a)`` its
    linear part up to ``a`` times the cubic part, which is bounded by ``a N`` (the powers
    fall off: the small run's departure from the loop is ``a`` of the full one's, which
    ``power_falloff`` checks: its ``|scaling - 1|`` within the gate's ``power_falloff``,
    gates.toml). The bound adds both runs' closure
    terms (:func:`_closure_term`; the small run's divided by ``a (1 - a)``, its weight).
    An error confined to the full-amplitude run moves ``N`` with it and is not seen here;
    ``pybullet_pinocchio`` sees it.

    ``pybullet_pinocchio``: PyBullet's run against Pinocchio's at full amplitude, over the
    full window; both engines carry the same nonlinearity (the passive runs agree
    to 4e-4 of it, dynamics.time_response_engines), so the tolerance is the resolution of
    the linear-part check, ``a N`` plus both closure terms: below it PyBullet cannot be
    told from Pinocchio at the level Pinocchio meets the model. Also reported, not gated:
    each engine's full-amplitude deviation from the loop, which is ``N``."""
    a = runs.small_amplitude(ctx)
    falloff = method_param(ctx, "power_falloff")
    out: dict[str, dict[Rpy, dict[str, float]]] = {
        "pinocchio": {},
        "power_falloff": {},
        "pybullet_pinocchio": {},
    }
    for rpy in pybullet_orientations(ctx):
        hist = {e: runs.controlled_run(ctx, e, rpy, kind) for e in ENGINES}
        small = runs.controlled_small_run(ctx, rpy, kind)
        theta, _ = linear_loop(ctx, rpy, kind)
        ws = _window(ctx, small)
        ref = theta[ws]
        norm = _norm(ref)
        rms = norm / np.sqrt(len(ref))
        full = hist["pinocchio"].platform[ws]
        nonlinear = _norm(full - small.platform[ws] / a) / (1.0 - a) / norm
        linear = (small.platform[ws] / a - a * full) / (1.0 - a)
        closure = _closure_term(ctx, [hist["pinocchio"]], rms) + _closure_term(
            ctx, [small], a * (1.0 - a) * rms
        )
        bound = a * nonlinear + closure
        dev = _norm(linear - ref) / norm
        scaling = _norm(small.platform[ws] / a - ref) / (a * _norm(full - ref))
        out["pinocchio"][rpy] = {
            "deviation": dev,
            "bound": bound,
            "ratio": dev / bound,
            "nonlinear": nonlinear,
            "quadratic_scaling": scaling,
        }
        out["power_falloff"][rpy] = {
            "deviation": abs(scaling - 1.0),
            "bound": falloff,
            "ratio": abs(scaling - 1.0) / falloff,
        }
        win = _window(ctx, hist["pinocchio"])
        ref = theta[win]
        norm = _norm(ref)
        rms = norm / np.sqrt(len(ref))
        diff = hist["pybullet"].platform[win] - hist["pinocchio"].platform[win]
        dev = _norm(diff) / norm
        bound = a * nonlinear + _closure_term(ctx, list(hist.values()), rms)
        out["pybullet_pinocchio"][rpy] = {
            "deviation": dev,
            "bound": bound,
            "ratio": dev / bound,
            **{f"full_{e}": _norm(hist[e].platform[win] - ref) / norm for e in ENGINES},
        }
    return out


def _worst(agreement: dict[str, dict[Rpy, dict[str, float]]]) -> dict[str, float]:
    return {e: max(v["ratio"] for v in per.values()) for e, per in agreement.items()}


def _agreement_detail(
    ctx: Context, agreement: dict[str, dict[Rpy, dict[str, float]]], kind: str
) -> str:
    worst = _worst(agreement)
    pin, pyb = agreement["pinocchio"], agreement["pybullet_pinocchio"]
    dev = {e: max(v["deviation"] for v in per.values()) for e, per in agreement.items()}
    nonlinear = max(v["nonlinear"] for v in pin.values())
    full = {e: max(v[f"full_{e}"] for v in pyb.values()) for e in ENGINES}
    return (
        f"the runs with the {kind} controller against Pinocchio's linearization closed with "
        "the same discrete controller, stepped as the engines step, same realization "
        "(normalized RMS differences of the platform rotation): the linear part of the "
        f"Pinocchio runs (from {runs.small_amplitude(ctx):g} and full amplitude) meets it to "
        f"{dev['pinocchio']:.1e}, {worst['pinocchio']:.2f} of its bound (the cubic part "
        "and the closures; the small run departs from the loop by "
        + ", ".join(f"{v['quadratic_scaling']:.3f}" for v in pin.values())
        + " times a of the full one's: the powers fall off); PyBullet meets Pinocchio to "
        f"{dev['pybullet_pinocchio']:.1e}, {worst['pybullet_pinocchio']:.2f} of that "
        "check's resolution. Not gated: the amplitude-dependent part of the active "
        f"response, which the linear controller does not cancel, is up to {nonlinear:.1e}, "
        "and it is each engine's whole departure from the loop at full amplitude "
        "(Pinocchio " + f"{full['pinocchio']:.1e}, PyBullet {full['pybullet']:.1e})"
    )


def rms_prediction(ctx: Context) -> Record:
    gate = ctx.gates["feedforward.rms_prediction"]
    tab = table2(ctx)
    pred = predictions(ctx)
    alpha = gate.param("family_alpha")
    n = 2 * len(ENGINES) * 3 * len(tab.active["pinocchio"])
    k = sigmas(n, alpha)
    z = dict.fromkeys(ENGINES, 0.0)
    for e in ENGINES:
        for o in tab.active[e]:
            for kind, measured in (("passive", tab.passive[e][o]), ("active", tab.active[e][o])):
                p = pred[kind][o]
                z[e] = max(z[e], float(np.max(np.abs(measured - p.rms) / p.spread())))
    o0 = TEST_ORIENTATIONS_DEG[0]
    return agreement_record(
        gate,
        values={"analytic": None, **{e: z[e] / k for e in ENGINES}},
        reference="analytic",
        deviation=max(z.values()) / k,
        detail="every RMS of the Table 2 test (passive and with the paper's controller, "
        "each channel) predicted by Parseval from the exact frequency response, the "
        "controller as the engines run it and the excitation's spectrum, against both "
        "engines: largest difference "
        + ", ".join(f"{e} {z[e]:.2f}" for e in ENGINES)
        + f" standard deviations of a {pred['active'][o0].duration:g} s record (bound "
        f"{k:.2f}: a {alpha:g} chance over {n} comparisons). Predicted at {o0} deg: passive "
        + ", ".join(f"{x:.3e}" for x in pred["passive"][o0].rms)
        + " rad (+-"
        + ", ".join(f"{x:.0%}" for x in pred["passive"][o0].relative_spread)
        + "), active "
        + ", ".join(f"{x:.3e}" for x in pred["active"][o0].rms)
        + " rad (+-"
        + ", ".join(f"{x:.0%}" for x in pred["active"][o0].relative_spread)
        + ")",
        extra={
            "k_sigma": k,
            "z": z,
            "predicted": {
                kind: {
                    str(o): {"rms": p.rms.tolist(), "spread": p.relative_spread.tolist()}
                    for o, p in pk.items()
                }
                for kind, pk in pred.items()
            },
        },
    )  # fmt: skip


def jitter_radius(ctx: Context) -> Record:
    gate = ctx.gates["feedforward.jitter_radius"]
    focal = ctx.design.optics.focal_length
    clouds: dict[str, dict[str, Any]] = {}
    stats: dict[str, dict[str, dict[str, float]]] = {e: {} for e in ENGINES}
    for rpy in pybullet_orientations(ctx):
        o = str(rpy)
        clouds[o] = {}
        for e in ENGINES:
            active = runs.controlled_run(ctx, e, rpy, "paper")
            passive = runs.passive_run(ctx, e, rpy)
            pts = {
                "passive": jitter.image_points(passive.platform[_window(ctx, passive)], focal),
                "active": jitter.image_points(active.platform[_window(ctx, active)], focal),
            }
            sc = {k: jitter.scatter(v) for k, v in pts.items()}
            stats[e][o] = {f"{k}_radius_std_m": s.radius_std for k, s in sc.items()}
            stats[e][o].update({f"{k}_hull_area_m2": s.area for k, s in sc.items()})
            clouds[o][e] = {"points": pts, "hulls": {k: s.hull for k, s in sc.items()}}
    reduction = {
        e: min(
            100.0 * (1.0 - s["active_radius_std_m"] / s["passive_radius_std_m"])
            for s in stats[e].values()
        )
        for e in ENGINES
    }
    limit = FEEDFORWARD_REJECTION_PCT
    path, figure = ctx.figure_path("jitter.png")
    figures.jitter(clouds, path)
    o0 = next(iter(clouds))
    s0 = stats["pinocchio"][o0]
    return paper_record(
        gate,
        paper="radius standard deviation from ~1e-5 m to ~1e-7 m",
        values={e: reduction[e] for e in ENGINES},
        tolerance=limit,
        reproduced=all(v > limit for v in reduction.values()),
        figure=figure,
        detail=f"image point of a line of sight along the platform z axis, focal length "
        f"{focal:g} m, over the last {1 - settle_fraction(ctx):.0%} of each record: standard "
        f"deviation of its radius from the centroid, smallest reduction "
        + ", ".join(f"{e} {v:.1f} %" for e, v in reduction.items())
        + f"; at {o0} deg Pinocchio {s0['passive_radius_std_m']:.1e} m passive, "
        f"{s0['active_radius_std_m']:.1e} m active",
        extra={"per_orientation": stats},
    )


def exact_gains(ctx: Context) -> Record:
    gate = ctx.gates["feedforward.exact_gains"]
    paper, exact = _short_table(ctx, "paper"), table2(ctx, "exact")
    better = {
        e: min(float(np.min(1.0 - exact.active[e][o] / paper[e][o])) for o in exact.active[e])
        for e in ENGINES
    }
    rejection = {
        e: min(float(exact.rejection(e, o).min()) for o in exact.active[e]) for e in ENGINES
    }
    pred = predictions(ctx, "exact")
    agreement = model_agreement(ctx, "exact")
    return finding_record(
        gate,
        paper="not studied (the paper's gains are Appendix A's)",
        agreement=agreement_part(
            gate, _worst(agreement), _agreement_detail(ctx, agreement, "exact-gain")
        ),
        values=rejection,
        detail=f"the Table 2 test with gains from the exact matrices (the first "
        f"{runs.VARIANT_FRACTION:.0%} of each record): smallest rejection "
        + ", ".join(f"{e} {v:.2f} %" for e, v in rejection.items())
        + "; active RMS against the paper's gains over the same window: at least "
        + ", ".join(f"{e} {100 * v:+.1f} %" for e, v in better.items())
        + " lower. Predicted (Parseval) at "
        f"{TEST_ORIENTATIONS_DEG[0]} deg: "
        + ", ".join(f"{x:.2e}" for x in pred["active"][TEST_ORIENTATIONS_DEG[0]].rms)
        + " rad",
        extra={"improvement": better},
    )


def _short_table(ctx: Context, kind: str) -> dict[str, dict[Rpy, Array]]:
    """The paper controller's active RMS over the variant runs' window."""
    out: dict[str, dict[Rpy, Array]] = {e: {} for e in ENGINES}
    for rpy in pybullet_orientations(ctx):
        for e in ENGINES:
            short = runs.controlled_run(ctx, e, rpy, "exact").samples
            out[e][rpy] = _rms(ctx, runs.controlled_run(ctx, e, rpy, kind), short)
    return out


def engine_floor(ctx: Context) -> Record:
    gate = ctx.gates["feedforward.engine_floor"]
    floor = table2(ctx, "ideal")
    pred = predictions(ctx, "ideal")
    rejection = {
        e: min(float(floor.rejection(e, o).min()) for o in floor.active[e]) for e in ENGINES
    }
    o0 = TEST_ORIENTATIONS_DEG[0]
    agreement = model_agreement(ctx, "ideal")
    return finding_record(
        gate,
        paper="not studied",
        agreement=agreement_part(
            gate, _worst(agreement), _agreement_detail(ctx, agreement, "ideal")
        ),
        values=rejection,
        detail="the ideal controller (exact gains, no filters, the measured base "
        "displacement, velocity and acceleration straight into K_dis, K_vel, K_acc): "
        "what each engine can show at best, limited by its one step of latency and the "
        "held force (the linear loop with both agrees with each engine, below); smallest "
        "rejection "
        + ", ".join(f"{e} {v:.2f} %" for e, v in rejection.items())
        + f"; active RMS at {o0} deg Pinocchio "
        + ", ".join(f"{x:.2e}" for x in floor.active["pinocchio"][o0])
        + " rad, predicted with the latency "
        + ", ".join(f"{x:.2e}" for x in pred["active"][o0].rms)
        + " rad",
        extra={
            "active_rms": {
                e: {str(o): v.tolist() for o, v in floor.active[e].items()} for e in ENGINES
            }
        },
    )


def _figure(ctx: Context, path: Any) -> None:
    panels = []
    for rpy in TEST_ORIENTATIONS_DEG:
        att = attenuation(ctx, rpy)
        lp = loop(ctx, rpy)
        panels.append(
            {
                "title": f"{rpy} deg",
                "freq": att.freq,
                "passive": tr.singular_values(lp.passive["exact"])[:, 0],
                "active": {
                    "analytic": tr.singular_values(lp.active["paper model"])[:, 0],
                    "exact": tr.singular_values(lp.active["paper controller"])[:, 0],
                    "pinocchio": tr.singular_values(lp.active["pinocchio paper"])[:, 0],
                    "exact gains": tr.singular_values(lp.active["exact gains"])[:, 0],
                },
                "attenuation": att.curves,
                "pybullet_freq": att.pybullet_freq,
                "pybullet": att.pybullet,
            }
        )
    figures.feedforward(
        panels,
        -FEEDFORWARD_MAX_ATTENUATION_DB,
        FEEDFORWARD_AMPLIFICATION_DB,
        FEEDFORWARD_AMPLIFICATION_BAND_HZ,
        path,
    )
