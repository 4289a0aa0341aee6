"""Claims ``feedforward.*`` in both engines' time domain: Table 2's RMS rejection per
channel, its Parseval prediction and the model agreement behind it, the jitter radius
(Fig. 9), the exact gains and the engines' floor with the ideal controller (the paper's
feedforward, Eq. 47-55; the loops: :mod:`psm.validation.feedforward_loops`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.control import feedforward as ff
from psm.control import loop as cl
from psm.model import transmissibility as tr
from psm.model.rotations import skew
from psm.model.sensors import sensed_realization
from psm.model.support import body_com_in_base
from psm.paper import (
    FEEDFORWARD_REJECTION_PCT,
    TABLE2,
    TEST_ORIENTATIONS_DEG,
)
from psm.signals import jitter
from psm.signals.excitation import at_base_origin
from psm.validation import controller_loops as cls
from psm.validation import feedforward_mujoco as fmj
from psm.validation import figures_time, runs
from psm.validation.claims_transmissibility import (
    pybullet_orientations,
    sigmas,
)
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case, state_space
from psm.validation.feedforward_loops import (
    ENGINES,
    Rpy,
    closure_term,
    method_param,
    parseval_grid,
    record_rms,
    record_window,
    settle_fraction,
)
from psm.validation.gates import (
    Record,
    agreement_part,
    agreement_record,
    finding_record,
    paper_record,
)
from psm.validation.work import Need, memoized

Array = NDArray[np.float64]


CArray = NDArray[np.complex128]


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
            for e in fmj.engines():
                out += [runs.passive(ctx, e, rpy), runs.controlled(ctx, e, rpy, kind)]
            out += [runs.controlled_small(ctx, rpy, kind), linear_loop_need(ctx, rpy, kind)]
        return out

    needs.__qualname__ = f"table2_needs({kind!r})"
    return needs


def exact_gains_needs(ctx: Context) -> list[Need]:
    """The exact-gain runs and the paper controller's, compared over the same window."""
    return table2_needs("exact")(ctx) + table2_needs("paper")(ctx)


@memoized
def table2(ctx: Context, kind: str = "paper") -> Table2:
    """Table 2 from the engines' runs with the controller ``kind`` (MuJoCo's when
    installed)."""
    passive: dict[str, dict[Rpy, Array]] = {e: {} for e in fmj.engines()}
    active: dict[str, dict[Rpy, Array]] = {e: {} for e in fmj.engines()}
    for rpy in pybullet_orientations(ctx):
        for e in fmj.engines():
            h = runs.controlled_run(ctx, e, rpy, kind)
            passive[e][rpy] = record_rms(ctx, runs.passive_run(ctx, e, rpy), h.samples)
            active[e][rpy] = record_rms(ctx, h)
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
        ctrl = runs.controller(ctx, rpy, kind)
        if isinstance(ctrl, ff.DiscreteFeedforward):
            theta, _ = ff.closed_loop_wrench_response(case.exact, ff.sampled_controller(ctrl, f), f)
        elif cls.reads_legs(ctrl):  # a user's reading the fine legs: the loop as stepped
            plant = sensed_realization(case.exact)
            theta = cl.stepped_response(plant, ctrl, ctx.design.disturbance.time_step, f)
        else:  # a user's controller of the base motion, from its realization
            theta, _ = ff.closed_loop_wrench_response(case.exact, cl.sampled_response(ctrl, f), f)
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
    worst = {e: min(float(tab.rejection(e, o).min()) for o in tab.active[e]) for e in tab.active}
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
                for e in tab.active
            },
        }  # fmt: skip
    agreement = model_agreement(ctx, "paper")
    pred = predictions(ctx)
    path, figure = ctx.figure_path("table2.png")
    figures_time.table2([_table2_row(tab, pred, o) for o in tab.active["pinocchio"]], path)
    o0 = next(iter(tab.active["pinocchio"]))
    per_channel = _per_channel(tab, pred)
    return paper_record(
        gate,
        paper=f"every channel above {limit:g} % (96.9-99.7 %)",
        values={**worst, **({} if "mujoco" in worst else {"mujoco": None})},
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
            "three_way": fmj.three_way_summary(agreement),
        },
    )


def _linear_loop(ctx: Context, rpy: Rpy, kind: str) -> tuple[Array, Array]:
    h = runs.controlled_run(ctx, "pinocchio", rpy, kind)
    ss = state_space(ctx, pose_case(ctx, ctx.design, rpy))
    ctrl = runs.controller(ctx, rpy, kind)
    # the controller's own latency (a user's controller may have one) is part of the loop
    loop_ = cl.discrete_loop(ss, ctrl, h.dt, int(getattr(ctrl, "delay_steps", 0)))
    w = runs.excitation(ctx, rpy).wrench[: h.samples]
    return cl.simulate_discrete_loop(loop_, at_base_origin(w, body_com_in_base(ctx.design)))


def linear_loop_need(ctx: Context, rpy: Rpy, kind: str) -> Need:
    """Pinocchio's linearization closed with the discrete controller ``kind`` as the
    engines step it (:func:`psm.control.loop.discrete_loop`), driven by the same wrench,
    over the Pinocchio run's length: platform rotation and base motion after each step."""
    label = f"linear loop at {rpy} deg, {runs.controller_label(ctx, kind)}"
    return Need(
        "analytic", _linear_loop, (rpy, kind), label,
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
    gates.toml). The bound adds both runs' closure terms
    (:func:`~psm.validation.feedforward_loops.closure_term`; the small run's divided by
    ``a (1 - a)``, its weight).
    An error confined to the full-amplitude run moves ``N`` with it and is not seen here;
    ``pybullet_pinocchio`` sees it.

    ``pybullet_pinocchio``: PyBullet's run against Pinocchio's at full amplitude, over the
    full window; both engines carry the same nonlinearity (the passive runs agree
    to 4e-4 of it, dynamics.time_response_engines), so the tolerance is the resolution of
    the linear-part check, ``a N`` plus both closure terms: below it PyBullet cannot be
    told from Pinocchio at the level Pinocchio meets the model.

    ``mujoco_pinocchio`` (when MuJoCo is installed): MuJoCo's run against Pinocchio's, as
    PyBullet's plus its soft closures' term (:mod:`psm.validation.feedforward_mujoco`).
    Also reported, not gated:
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
        ws = record_window(ctx, small)
        ref = theta[ws]
        norm = _norm(ref)
        rms = norm / np.sqrt(len(ref))
        full = hist["pinocchio"].platform[ws]
        nonlinear = _norm(full - small.platform[ws] / a) / (1.0 - a) / norm
        linear = (small.platform[ws] / a - a * full) / (1.0 - a)
        closure = closure_term(ctx, [hist["pinocchio"]], rms) + closure_term(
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
        win = record_window(ctx, hist["pinocchio"])
        ref = theta[win]
        norm = _norm(ref)
        rms = norm / np.sqrt(len(ref))
        diff = hist["pybullet"].platform[win] - hist["pinocchio"].platform[win]
        dev = _norm(diff) / norm
        bound = a * nonlinear + closure_term(ctx, list(hist.values()), rms)
        out["pybullet_pinocchio"][rpy] = {
            "deviation": dev,
            "bound": bound,
            "ratio": dev / bound,
            **{f"full_{e}": _norm(hist[e].platform[win] - ref) / norm for e in ENGINES},
        }
        if "mujoco" in fmj.engines():
            out.setdefault(fmj.PART, {})[rpy] = fmj.agreement(ctx, rpy, kind, theta, a * nonlinear)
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
        "(Pinocchio "
        + f"{full['pinocchio']:.1e}, PyBullet {full['pybullet']:.1e}). "
        + fmj.detail(agreement)
    )


def rms_prediction(ctx: Context) -> Record:
    gate = ctx.gates["feedforward.rms_prediction"]
    tab = table2(ctx)
    pred = predictions(ctx)
    alpha = gate.param("family_alpha")
    engines = fmj.engines()  # MuJoCo's runs too, when it is installed
    n = 2 * len(engines) * 3 * len(tab.active["pinocchio"])
    k = sigmas(n, alpha)
    z = dict.fromkeys(engines, 0.0)
    for e in engines:
        for o in tab.active[e]:
            for kind, measured in (("passive", tab.passive[e][o]), ("active", tab.active[e][o])):
                p = pred[kind][o]
                z[e] = max(z[e], float(np.max(np.abs(measured - p.rms) / p.spread())))
    o0 = TEST_ORIENTATIONS_DEG[0]
    return agreement_record(
        gate,
        values={"analytic": None, **{e: z[e] / k for e in engines},
                **({} if "mujoco" in engines else {"mujoco": None})},
        reference="analytic",
        deviation=max(z.values()) / k,
        detail="every RMS of the Table 2 test (passive and with the paper's controller, "
        "each channel) predicted by Parseval from the exact frequency response, the "
        "controller as the engines run it and the excitation's spectrum, against the "
        "engines: largest difference "
        + ", ".join(f"{e} {z[e]:.2f}" for e in engines)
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


def _table2_row(
    tab: Table2, pred: dict[str, dict[Rpy, jitter.RmsPrediction]], o: Rpy
) -> figures_time.Table2Row:
    """One orientation of the Table 2 figure: the paper's RMS, each engine's and the
    Parseval prediction [rad]."""

    def measured(e: str) -> figures_time.ChannelRms:
        return figures_time.ChannelRms(tab.passive[e][o], tab.active[e][o])

    def parseval(kind: str) -> figures_time.Parseval:
        return figures_time.Parseval(pred[kind][o].rms, pred[kind][o].spread())

    paper = TABLE2[o]
    return figures_time.Table2Row(
        orientation=str(o),
        paper=figures_time.ChannelRms(np.asarray(paper.passive), np.asarray(paper.active)),
        pinocchio=measured("pinocchio"),
        pybullet=measured("pybullet"),
        parseval_passive=parseval("passive"),
        parseval_active=parseval("active"),
        mujoco=measured("mujoco") if "mujoco" in tab.active else None,
    )


def jitter_radius(ctx: Context) -> Record:
    gate = ctx.gates["feedforward.jitter_radius"]
    focal = ctx.design.optics.focal_length
    engines = fmj.engines()  # MuJoCo's runs too, when it is installed
    clouds: list[figures_time.JitterCloud] = []
    stats: dict[str, dict[str, dict[str, float]]] = {e: {} for e in engines}
    for rpy in pybullet_orientations(ctx):
        o = str(rpy)
        for e in engines:
            active = runs.controlled_run(ctx, e, rpy, "paper")
            passive = runs.passive_run(ctx, e, rpy)
            pts = {
                "passive": jitter.image_points(
                    passive.platform[record_window(ctx, passive)], focal
                ),
                "active": jitter.image_points(active.platform[record_window(ctx, active)], focal),
            }
            sc = {k: jitter.scatter(v) for k, v in pts.items()}
            stats[e][o] = {f"{k}_radius_std_m": s.radius_std for k, s in sc.items()}
            stats[e][o].update({f"{k}_hull_area_m2": s.area for k, s in sc.items()})
            image = {k: figures_time.ImageCloud(pts[k], sc[k].hull) for k in pts}
            clouds.append(figures_time.JitterCloud(o, e, image["passive"], image["active"]))
    reduction = {
        e: min(
            100.0 * (1.0 - s["active_radius_std_m"] / s["passive_radius_std_m"])
            for s in stats[e].values()
        )
        for e in engines
    }
    limit = FEEDFORWARD_REJECTION_PCT
    path, figure = ctx.figure_path("jitter.png")
    figures_time.jitter(clouds, path)
    o0 = clouds[0].orientation
    s0 = stats["pinocchio"][o0]
    return paper_record(
        gate,
        paper="radius standard deviation from ~1e-5 m to ~1e-7 m",
        values={
            **{e: reduction[e] for e in engines},
            **({} if "mujoco" in engines else {"mujoco": None}),
        },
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
        for e in exact.active
    }
    rejection = {
        e: min(float(exact.rejection(e, o).min()) for o in exact.active[e]) for e in exact.active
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
        + f"; active RMS reduction against the {runs.controller_label(ctx, 'paper')} over "
        "the same window, the smallest over channels and orientations (negative: higher): "
        + ", ".join(f"{e} {100 * v:+.1f} %" for e, v in better.items())
        + ". Predicted (Parseval) at "
        f"{TEST_ORIENTATIONS_DEG[0]} deg: "
        + ", ".join(f"{x:.2e}" for x in pred["active"][TEST_ORIENTATIONS_DEG[0]].rms)
        + " rad",
        extra={"improvement": better},
    )


def _short_table(ctx: Context, kind: str) -> dict[str, dict[Rpy, Array]]:
    """The paper controller's active RMS over the variant runs' window."""
    out: dict[str, dict[Rpy, Array]] = {e: {} for e in fmj.engines()}
    for rpy in pybullet_orientations(ctx):
        for e in fmj.engines():
            short = runs.controlled_run(ctx, e, rpy, "exact").samples
            out[e][rpy] = record_rms(ctx, runs.controlled_run(ctx, e, rpy, kind), short)
    return out


def engine_floor(ctx: Context) -> Record:
    gate = ctx.gates["feedforward.engine_floor"]
    floor = table2(ctx, "ideal")
    pred = predictions(ctx, "ideal")
    rejection = {
        e: min(float(floor.rejection(e, o).min()) for o in floor.active[e]) for e in floor.active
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
                e: {str(o): v.tolist() for o, v in floor.active[e].items()} for e in floor.active
            }
        },
    )
