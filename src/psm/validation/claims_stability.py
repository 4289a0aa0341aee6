"""Claims ``stability.*``: the internal positive feedback loop (paper Sec. 3.2.2 and 4.2,
Eq. 56-64; :mod:`psm.stability`).

The four cases of the paper (OSM, LSM and both with the large fine damping) at (0, 0, 0)
deg, with the paper's controller (Appendix A gains of each case, Eq. 55 filters) and the
design's loop delay, in three frequency-domain sources: the paper's model (Appendix A
plant), the exact plant (the analytic loop on the exact matrices from the design,
psm.kinetic) and Pinocchio's
own linearization (its base-acceleration response to the fine forces, closed with the
same controller; no Eq. 25-50 in that path). In the time domain, both engines run each
case with the delay in the loop (a buffer of ``tau / dt`` steps) after a small kick of
the fine legs; the case with the smallest finite delay margin (the LSM on the reference
design) also beyond it, where the loop must grow. Every threshold of these methods is a
parameter of its claim in validation/gates.toml.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm import feedforward as ff
from psm import stability as st
from psm import stability_map as smap
from psm import transmissibility as tr
from psm.dynamics import LinearModel
from psm.errors import ParameterError
from psm.paper import (
    LSM_GAIN_CROSSOVERS_HZ,
    LSM_PHASE_CROSSOVER_HZ,
    LSM_PHASE_MARGIN_DEG,
    SUPPORT_CASES,
    SupportCase,
)
from psm.statespace import StateSpace
from psm.timedomain import TimeHistory
from psm.validation import figures, runs
from psm.validation.context import Context
from psm.validation.dynamics_cases import PoseCase, pose_case, state_space
from psm.validation.gates import (
    Record,
    agreement_part,
    agreement_record,
    finding_record,
    paper_record,
)

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

RPY = (0.0, 0.0, 0.0)
#: The Nyquist test's frequency range [Hz]: below, the loop is its static value (the
#: high-pass corner is 1e-4 Hz); above, the low-pass has taken the loop far below one.
NYQUIST_RANGE_HZ = (1e-6, 1e5)
#: Order of the Pade approximant of the delay in the cross-check of the loop roots: its
#: phase error at the loop's 4.5 Hz and the largest delay here (0.2 s, w tau = 5.7 rad)
#: is below 1e-9 rad.
PADE_ORDER = 10
ENGINES = ("pinocchio", "pybullet")
# The thresholds of these claims' methods live in validation/gates.toml, each with its
# reason, as ``parameters`` of the claim that uses it (read with Gate.param): the kick and
# the time-domain verdict (stability.cases), the Pade cross-check's reach and the fit's
# resolution (stability.growth_rate), the Nyquist check across a margin
# (stability.delay_margin).


def kick(ctx: Context) -> tuple[tuple[float, float, float], int]:
    """The kick of every kicked loop run: force [N] on the first fine leg, for how many
    steps (stability.cases parameters ``kick_n``, ``kick_steps``)."""
    gate = ctx.gates["stability.cases"]
    return (gate.param("kick_n"), 0.0, 0.0), int(gate.param("kick_steps"))


@dataclass(frozen=True)
class Case:
    """One stability case: the pose models, the fine damping override, the gains of the
    paper's controller for it, and its three loops (a function of the delay)."""

    spec: SupportCase
    pose: PoseCase
    tag: str  # "" on the design under validation, else the other design's name
    c_f: float | None
    gains: ff.Gains
    appendix_a: LinearModel
    exact: LinearModel
    ss: StateSpace

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def label(self) -> str:
        """The case's cache key: its design's content and the case's name."""
        return f"{self.pose.design.content_hash}:{self.name}"


def case(ctx: Context, spec: SupportCase, design: Any = None) -> Case:
    """The case ``spec`` on the design under validation, or on ``design`` (a variant)."""
    d = ctx.design if design is None else design
    tag = "" if design is None else d.name
    key = f"stability_case:{d.content_hash}:{spec.name}"
    if key in ctx.cache:
        return ctx.cache[key]
    support = d.support_module_light if spec.light else None
    c_f = d.actuators.c_f_large if spec.large_damping else None
    pc = pose_case(ctx, d, RPY, support=support, tag="" if support is None else support.name)
    appendix_a = pc.analytic.linear if c_f is None else pc.analytic.linear.with_damping(c_f)
    exact = pc.exact if c_f is None else pc.exact.with_damping(c_f)
    out = Case(
        spec=spec,
        pose=pc,
        tag=tag,
        c_f=c_f,
        gains=ff.gains(appendix_a, "Appendix A"),
        appendix_a=appendix_a,
        exact=exact,
        ss=state_space(ctx, pc, c_f=c_f),
    )
    ctx.cache[key] = out
    return out


def cases(ctx: Context) -> list[Case]:
    return [case(ctx, s) for s in SUPPORT_CASES]


def filters(ctx: Context) -> ff.Filters:
    return ff.Filters.from_control(ctx.design.control)


SOURCES = ("analytic", "exact", "pinocchio")


def loop(ctx: Context, c: Case, source: str, delay: float) -> Any:
    """The loop ``e^(-s tau) K C`` of ``source`` on the imaginary axis (``f -> (n, 3, 3)``)."""
    if source == "pinocchio":
        filt = filters(ctx)
        g = c.gains

        def k_c(f: Array) -> CArray:
            h_acc = c.ss.frequency_response(f, "base_acc", "fine_force")
            k_acc = ff.k_we(g, filt, f) / tr.laplace(f) ** 2  # on the acceleration
            return np.asarray(k_acc @ h_acc)

        return st.sampled_loop_fn(k_c, delay)
    plant = c.appendix_a if source == "analytic" else c.exact
    return st.on_axis(st.loop_fn(plant, c.gains, filters(ctx), delay))


def loop_matrix(ctx: Context, c: Case, source: str, delay: float) -> Any:
    """The paper's open-loop transfer function matrix ``e^(-s tau) C K`` (6 x 6, the loop
    broken at the measured base motion, Eq. 56) of ``source`` on the imaginary axis."""
    if source == "pinocchio":
        filt = filters(ctx)
        g = c.gains

        def c_k(f: Array) -> CArray:
            h_acc = c.ss.frequency_response(f, "base_acc", "fine_force")
            k_acc = ff.k_we(g, filt, f) / tr.laplace(f) ** 2  # on the acceleration
            return np.asarray(h_acc @ k_acc)

        return st.sampled_loop_fn(c_k, delay)
    plant = c.appendix_a if source == "analytic" else c.exact
    return st.on_axis(st.loop_matrix_fn(plant, c.gains, filters(ctx), delay))


def loop_poles(ctx: Context, c: Case, source: str) -> CArray:
    """The poles of the loop of ``source``: its plant's (Pinocchio's own linearization for
    ``pinocchio``) and the controller's, where the Nyquist grid must resolve them."""
    if source == "pinocchio":
        ctrl = np.linalg.eigvals(ff.controller_state_space(c.gains, filters(ctx)).a)
        return np.asarray(np.r_[np.linalg.eigvals(c.ss.a), ctrl], dtype=complex)
    plant = c.appendix_a if source == "analytic" else c.exact
    return st.open_loop_poles(plant, c.gains, filters(ctx))


@dataclass(frozen=True)
class Analysis:
    nyquist: st.Nyquist
    nyquist_paper: st.Nyquist
    margins: st.Margins
    #: the loop without delay: its Nyquist test and gain crossovers, whence the margin
    nyquist_0: st.Nyquist
    crossovers_0: tuple[st.Crossover, ...]
    delay_margin: float


def points(ctx: Context) -> int:
    return 2000 if ctx.quick else 4000


def analysis(ctx: Context, c: Case, source: str, delay: float | None = None) -> Analysis:
    tau = ctx.design.control.loop_delay if delay is None else delay
    key = f"stability_analysis:{c.label}:{source}:{tau}"
    if key in ctx.cache:
        return ctx.cache[key]
    fn = loop(ctx, c, source, tau)
    lo, hi = NYQUIST_RANGE_HZ
    poles = loop_poles(ctx, c, source)
    ny = st.nyquist(fn, lo, hi, points=points(ctx), poles=poles)
    ny_paper = st.nyquist(fn, lo, hi, critical=-1.0, points=points(ctx), poles=poles)
    # the loci on the Nyquist test's range and log grid with the resonance points of the
    # loop's poles: every gain crossover of a locus (a sign change, or a peak or dip
    # between samples) is found and bisected (psm.stability.unit_crossings)
    grid = np.logspace(np.log10(lo), np.log10(hi), points(ctx))
    fn0 = loop(ctx, c, source, 0.0)
    ny0 = st.nyquist(fn0, lo, hi, points=points(ctx), poles=poles)
    m0 = st.margins(fn0, grid, stable=ny0.stable, stable_paper=True, poles=poles)
    dm = st.delay_margin(m0.gain_crossovers, stable_at_zero=ny0.stable)
    # the delay turns the loci without changing their modulus: the same crossovers
    m = st.margins(
        fn, grid, stable=ny.stable, stable_paper=ny_paper.stable, poles=poles,
        gain_crossovers=st.delayed(m0.gain_crossovers, tau),
    )  # fmt: skip
    out = Analysis(ny, ny_paper, m, ny0, m0.gain_crossovers, dm)
    ctx.cache[key] = out
    return out


@dataclass(frozen=True)
class ElementAnalysis:
    """The (1, 1) element of the paper's open-loop matrix as a scalar loop: the quantity
    the paper plots in Fig. 10 and reads against -1."""

    nyquist: st.Nyquist  # against +1
    nyquist_paper: st.Nyquist  # against -1
    margins: st.Margins


def element_analysis(ctx: Context, c: Case, source: str) -> ElementAnalysis:
    tau = ctx.design.control.loop_delay
    key = f"stability_analysis:element:{c.label}:{source}:{tau}"  # dropped with the loci
    if key in ctx.cache:
        return ctx.cache[key]
    fn = st.loop_element(loop_matrix(ctx, c, source, tau))
    lo, hi = NYQUIST_RANGE_HZ
    poles = loop_poles(ctx, c, source)
    ny = st.nyquist(fn, lo, hi, points=points(ctx), poles=poles)
    ny_paper = st.nyquist(fn, lo, hi, critical=-1.0, points=points(ctx), poles=poles)
    grid = np.logspace(-2, 4, points(ctx))  # as analysis(): brackets every crossover
    m = st.margins(fn, grid, stable=ny.stable, stable_paper=ny_paper.stable)
    out = ElementAnalysis(ny, ny_paper, m)
    ctx.cache[key] = out
    return out


def verdict(stable: bool) -> str:
    return "stable" if stable else "unstable"


# --------------------------------------------------------------------------------------
# the nominal loop


def nominal_poles(ctx: Context) -> Record:
    gate = ctx.gates["stability.nominal_poles"]
    dev = {"analytic": 0.0, "pinocchio": 0.0}
    rows: dict[str, Any] = {}
    shift = 0.0
    for c in cases(ctx):
        g = ff.gains(c.exact, "exact")
        want = st.sort_roots(np.r_[st.eq57_roots(c.exact), st.held_support_roots(c.exact)])
        zeros = 24  # rigid-body motions (6 x 2) and the ideal controller's integrators (12)
        got = {
            "analytic": st.physical_poles(
                st.nominal_closed_loop(st.realization(c.exact), g), zeros
            ),
            "pinocchio": st.physical_poles(st.nominal_closed_loop(c.ss, g), zeros),
        }
        for s, poles in got.items():
            dev[s] = max(dev[s], st.match_roots(poles, want))
        eq57 = st.sort_roots(st.eq57_roots(c.exact))
        shift = max(shift, st.match_roots(st.sort_roots(st.eq57_roots(c.appendix_a)), eq57))
        held = st.sort_roots(st.held_support_roots(c.exact))
        rows[c.name] = {
            "eq57": [[r.real, r.imag] for r in eq57],
            "support_held": [[r.real, r.imag] for r in held],
            "largest_real_part": float(max(want.real)),
        }
    worst = max(dev.values())
    return agreement_record(
        gate,
        values={"analytic": dev["analytic"], "pinocchio": dev["pinocchio"]},
        deviation=worst,
        detail="the ideal controller K_wop (exact gains, no filter, no delay) closing the "
        "loop through the support module, four cases: every nonzero pole of the closed loop "
        "(a state-space realization of Eq. 25, and Pinocchio's own linearization) against the "
        "roots of det(s^2 M_ef + s C_f + K_f) (Eq. 57) together with the support-module modes "
        "with the platform held still, which Eq. 56 leaves out (its U22 has no support "
        f"modes): largest relative distance analytic {dev['analytic']:.1e}, Pinocchio "
        f"{dev['pinocchio']:.1e}. All in the left half-plane (largest real part "
        f"{max(r['largest_real_part'] for r in rows.values()):.4f} 1/s, a support mode); "
        f"Appendix A moves the Eq. 57 roots by up to {shift:.1e} relative",
        extra={"per_case": rows, "appendix_a_shift": shift},
    )


def small_gain_bound(ctx: Context) -> Record:
    gate = ctx.gates["stability.small_gain_bound"]
    f = np.logspace(-1, 3, points(ctx))
    dev, ratio = 0.0, 0.0
    rows = {}
    for c in cases(ctx):
        g = ff.gains(c.exact, "exact")
        t_def = np.eye(6) - st.sensitivity(c.exact, g, f)
        t_63 = st.complementary(c.exact, f)
        scale = np.linalg.norm(t_def, 2, axis=(1, 2))
        dev = max(dev, float(np.max(np.linalg.norm(t_def - t_63, 2, axis=(1, 2)) / scale)))
        bound = st.small_gain_bound(c.exact, f)
        ratio = max(ratio, float(np.max(scale / bound)))
        j = int(np.argmax(scale))
        rows[c.name] = {
            "sigma_t_max": float(scale[j]),
            "at_hz": float(f[j]),
            "allowed_uncertainty": float(1.0 / scale[j]),
        }
    return agreement_record(
        gate,
        values={"analytic": dev},
        deviation=dev,
        detail=f"T = E6 - S (Eq. 61, S from Eq. 56 with C and K_wop) against its closed form "
        f"(Eq. 63) over 0.1-1000 Hz, four cases: largest 2-norm difference {dev:.1e} of "
        f"sigma(T); sigma(T) reaches at most {ratio:.4f} of the bound of Eq. 64. Largest "
        "sigma(T), and so the smallest uncertainty sigma(Delta) of Eq. 62 that could "
        "destabilize: "
        + ", ".join(f"{n} {r['sigma_t_max']:.3g} at {r['at_hz']:.2f} Hz" for n, r in rows.items()),
        extra={"per_case": rows, "largest_ratio_to_bound": ratio},
    )


# --------------------------------------------------------------------------------------
# the practical loop with the delay


def _time_verdicts(ctx: Context) -> dict[str, dict[str, dict[str, Any]]]:
    out: dict[str, dict[str, dict[str, Any]]] = {e: {} for e in ENGINES}
    tau = ctx.design.control.loop_delay
    for c in cases(ctx):
        for e in ENGINES:
            h = runs.stability_run(ctx, e, c.name, tau)
            out[e][c.name] = _time_verdict(ctx, h)
    return out


def _time_verdict(ctx: Context, h: TimeHistory) -> dict[str, Any]:
    """Grows or decays: the largest applied fine force in the record's last
    ``verdict_window`` (a fraction, stability.cases parameters) against its first, after
    the kick."""
    gate = ctx.gates["stability.cases"]
    f = np.abs(h.fine_force[int(gate.param("kick_steps")) :])
    q = max(1, round(len(f) * gate.param("verdict_window")))
    ratio = float(f[-q:].max() / f[:q].max())
    return {"end_over_start": ratio, "verdict": "stable" if ratio < 1.0 else "unstable"}


def stability_cases(ctx: Context) -> Record:
    gate = ctx.gates["stability.cases"]
    tau = ctx.design.control.loop_delay
    verdicts: dict[str, dict[str, str]] = {s: {} for s in (*SOURCES, "paper reading")}
    rows: dict[str, Any] = {}
    for c in cases(ctx):
        for s in SOURCES:
            a = analysis(ctx, c, s)
            verdicts[s][c.name] = verdict(a.nyquist.stable)
            if s == "exact":
                verdicts["paper reading"][c.name] = verdict(a.nyquist_paper.stable)
        a = analysis(ctx, c, "exact")
        rows[c.name] = {
            "encirclements": a.nyquist.encirclements,
            "encirclements_paper_reading": a.nyquist_paper.encirclements,
            "closest_det": a.nyquist.closest,
            "grid_points": int(a.nyquist.freq.size),
            "peak_gain": a.margins.peak_gain,
            "peak_hz": a.margins.peak_freq,
        }
    timed = _time_verdicts(ctx)
    for e in ENGINES:
        verdicts[f"{e} time domain"] = {n: v["verdict"] for n, v in timed[e].items()}
    paper = {s.name: verdict(s.stable) for s in SUPPORT_CASES}
    ours = [verdicts[s] for s in (*SOURCES, "pinocchio time domain", "pybullet time domain")]
    agree = all(v == ours[0] for v in ours)
    return paper_record(
        gate,
        paper=_compact(paper),
        values={
            "analytic": _compact(verdicts["analytic"]),
            "pinocchio": _compact(verdicts["pinocchio"]),
            "pybullet": _compact(verdicts["pybullet time domain"]),
        },
        reproduced=all(v == paper for v in ours),
        figure=_time_figure_path(ctx),
        detail=f"delay {tau:g} s, the paper's controller. Generalized Nyquist (critical point "
        "+1: Q_b = (E6 - L)^-1 Q_b0 is a positive feedback, Eq. 56): "
        + "; ".join(f"{s}: " + ", ".join(f"{n} {v}" for n, v in verdicts[s].items())
                    for s in SOURCES)
        + ". Both engines' time domain (a 1 mN kick of one fine leg, the delay as a buffer): "
        + "; ".join(
            f"{e}: " + ", ".join(f"{n} {v['verdict']} (end/start {v['end_over_start']:.2g})"
                                 for n, v in timed[e].items())
            for e in ENGINES
        )
        + ". Read against -1 instead, as the paper reads its Fig. 10 (phase crossover at "
        "-180 deg), the same loci give "
        + ", ".join(f"{n} {v}" for n, v in verdicts["paper reading"].items())
        + ": the paper's verdicts",
        agreement=agreement_part(
            gate,
            {"sources": 0.0 if agree else 1.0},
            "every frequency-domain source and both engines' time domain give the same "
            "verdict in every case" if agree else f"the verdicts differ: {verdicts}",
        ),
        extra={"verdicts": verdicts, "per_case": rows, "time_domain": timed},
    )  # fmt: skip


def _compact(v: dict[str, str]) -> str:
    """``S/U/S/S (OSM/LSM/LDOSM/LDLSM)``: stable or unstable per case."""
    return "/".join("S" if x == "stable" else "U" for x in v.values()) + f" ({'/'.join(v)})"


#: What the paper's text says of its Fig. 10 (the (1, 1) element of the open-loop matrix at
#: (0, 0, 0) deg, the figure itself is not in the text), per case: its gain below 0 dB
#: everywhere (True), crossing it (False), or nothing said (None).
FIG10_BELOW_0DB: dict[str, bool | None] = {
    "OSM": True,  # "is totally below the 0 dB line"
    "LSM": False,  # "cross over the 0 dB line at the frequency of 5.16 Hz and 5.57 Hz"
    "LDOSM": None,  # only "stable"
    "LDLSM": True,  # "comes back below the 0 dB line ... at about 5 Hz"
}


def _margin_summary(m: st.Margins) -> dict[str, Any]:
    return {
        "gain_crossovers_hz": [x.freq for x in m.gain_crossovers],
        "gain_crossover_phases_deg": [x.phase_deg for x in m.gain_crossovers],
        "phase_crossovers_180_hz": list(m.phase_crossovers_180),
        "phase_crossovers_0_hz": list(m.phase_crossovers_0),
        "phase_margin_paper_reading_deg": m.phase_margin_paper_deg,
        "phase_margin_deg": m.phase_margin_deg,
        "peak_gain_db": 20.0 * np.log10(m.peak_gain),
        "peak_hz": m.peak_freq,
    }


def _pattern(r: dict[str, Any]) -> bool:
    """The paper's LSM picture: gain crossovers bracketing the -180 deg crossings, and a
    negative margin to -1 (its reading)."""
    gc, pc = r["gain_crossovers_hz"], r["phase_crossovers_180_hz"]
    return bool(
        gc and pc and min(gc) < min(pc) <= max(pc) < max(gc)
        and r["phase_margin_paper_reading_deg"] < 0
    )  # fmt: skip


def _margin_text(r: dict[str, Any]) -> str:
    gc = sorted(r["gain_crossovers_hz"])
    if not gc:
        return f"no gain crossover (peak {r['peak_gain_db']:+.1f} dB)"
    return (
        f"0 dB at {', '.join(f'{x:.2f}' for x in gc)} Hz, "
        f"-180 deg at {', '.join(f'{x:.2f}' for x in r['phase_crossovers_180_hz'])} Hz, "
        f"margin to -1 {r['phase_margin_paper_reading_deg']:.1f} deg, to +1 "
        f"{r['phase_margin_deg']:.1f} deg"
    )


def _crossover_deviation(p: dict[str, Any], e: dict[str, Any]) -> tuple[float, float]:
    """Pinocchio against the exact plant: relative crossover frequencies, margin [deg]."""
    gp, ge = p["gain_crossovers_hz"], e["gain_crossovers_hz"]
    dev_f = (
        max((abs(a - b) / b for a, b in zip(gp, ge, strict=True)), default=0.0)
        if len(gp) == len(ge)
        else np.inf
    )
    a, b = p["phase_margin_paper_reading_deg"], e["phase_margin_paper_reading_deg"]
    dev_pm = 0.0 if a == b else abs(a - b)  # equal infinities (no crossover) agree
    return dev_f, dev_pm


def _below(x: bool | None) -> str:
    return "not stated" if x is None else ("below" if x else "crosses")


def lsm_margins(ctx: Context) -> Record:
    gate = ctx.gates["stability.lsm_margins"]
    element: dict[str, dict[str, dict[str, Any]]] = {s: {} for s in SOURCES}
    loci: dict[str, dict[str, dict[str, Any]]] = {s: {} for s in SOURCES}
    for c in cases(ctx):
        for s in SOURCES:
            ea = element_analysis(ctx, c, s)
            element[s][c.name] = {
                **_margin_summary(ea.margins),
                "verdict": verdict(ea.nyquist.stable),
                "verdict_paper_reading": verdict(ea.nyquist_paper.stable),
            }
            a = analysis(ctx, c, s)
            loci[s][c.name] = {
                **_margin_summary(a.margins),
                "verdict": verdict(a.nyquist.stable),
                "verdict_paper_reading": verdict(a.nyquist_paper.stable),
            }
    el = {s: element[s]["LSM"] for s in SOURCES}
    lo = {s: loci[s]["LSM"] for s in SOURCES}
    dev_f_el, dev_pm_el = _crossover_deviation(el["pinocchio"], el["exact"])
    dev_f_lo, dev_pm_lo = _crossover_deviation(lo["pinocchio"], lo["exact"])
    dev_f, dev_pm = max(dev_f_el, dev_f_lo), max(dev_pm_el, dev_pm_lo)
    # Fig. 10 as the text describes it: which cases stay below 0 dB
    fig10: dict[str, dict[str, Any]] = {
        n: {
            "paper_below_0db": below,
            "element_below_0db": {s: not element[s][n]["gain_crossovers_hz"] for s in SOURCES},
            "loci_below_0db": {s: not loci[s][n]["gain_crossovers_hz"] for s in SOURCES},
        }
        for n, below in FIG10_BELOW_0DB.items()
    }
    fig10_match = all(
        v["paper_below_0db"] is None
        or all(x == v["paper_below_0db"] for x in (*v["element_below_0db"].values(),
                                                    *v["loci_below_0db"].values()))
        for v in fig10.values()
    )  # fmt: skip
    path, fig = ctx.figure_path("stability_loci.png")
    _loci_figure(ctx, path)
    paper_hz = (*LSM_GAIN_CROSSOVERS_HZ, LSM_PHASE_CROSSOVER_HZ)
    ours_hz = [*el["exact"]["gain_crossovers_hz"], *el["exact"]["phase_crossovers_180_hz"]]
    return paper_record(
        gate,
        figure=fig,
        paper=f"(1, 1) element of the open-loop matrix, LSM: {LSM_PHASE_MARGIN_DEG} deg "
        f"(0 dB at {LSM_GAIN_CROSSOVERS_HZ[0]} and {LSM_GAIN_CROSSOVERS_HZ[1]} Hz, -180 deg "
        f"at {LSM_PHASE_CROSSOVER_HZ} Hz); OSM and LDLSM below 0 dB",
        values={s: el[s]["phase_margin_paper_reading_deg"] for s in ("analytic", "pinocchio")},
        reproduced=all(_pattern(el[s]) for s in SOURCES),
        detail="the LSM's loop with the design's delay and the paper's controller. The "
        "paper's quantity, the (1, 1) element of the open-loop matrix e^(-s tau) C K "
        "(base x per base x, Sec. 4.2 and Fig. 10): "
        + "; ".join(f"{s}: {_margin_text(el[s])}" for s in SOURCES)
        + ". Beside it, the largest characteristic locus (the generalized Nyquist test's): "
        + "; ".join(f"{s}: {_margin_text(lo[s])}" for s in SOURCES)
        + f". The paper: 0 dB at {LSM_GAIN_CROSSOVERS_HZ[0]} and {LSM_GAIN_CROSSOVERS_HZ[1]} "
        f"Hz, -180 deg at {LSM_PHASE_CROSSOVER_HZ} Hz, {LSM_PHASE_MARGIN_DEG} deg. The "
        "frequencies are a calibration, not evidence: k_f was chosen to put the "
        "suspension modes near 5 Hz, where these crossovers lie (docs/reference-design.md), "
        "and the delay's share of the phase there (360 f tau) follows from them; the pattern "
        "(crossovers bracketing one -180 deg crossing, negative margin to -1) is the "
        "judged part. Fig. 10 as the text describes it, the gain below 0 dB or crossing it "
        "(exact plant): "
        + ", ".join(
            f"{n} {_below(v['element_below_0db']['exact'])} (element), "
            f"{_below(v['loci_below_0db']['exact'])} (loci), paper "
            f"{_below(v['paper_below_0db'])}"
            for n, v in fig10.items()
        )
        + (" (every source alike)" if fig10_match else " (NOT as the text says)")
        + "; against +1, the loop's critical point, the LSM's margin is positive",
        agreement=agreement_part(
            gate,
            {"pinocchio_hz": dev_f, "pinocchio_deg": dev_pm},
            f"Pinocchio against the exact plant, the (1, 1) element and the loci: gain "
            f"crossovers to {dev_f:.1e} relative, margin to -1 to {dev_pm:.1e} deg",
        ),
        extra={
            "element_11": element,
            "loci": loci,
            "fig10": fig10,
            "fig10_as_described": fig10_match,
            "calibrated": {
                "what": "the crossover frequencies (k_f puts the suspension modes near 5 Hz, "
                "docs/reference-design.md)",
                "paper_hz": list(paper_hz),
                "exact_element_hz": ours_hz,
            },
        },
    )


def margin_check(ctx: Context, c: Case) -> dict[str, Any] | None:
    """The Nyquist test of the exact plant's loop at delays around its finite delay
    margin ``tau``: half of it and ``(1 - e) tau`` must be stable, ``(1 + e) tau``
    unstable, ``e`` the gate's ``check_step`` or half the relative gap to the next delay
    at which a root reaches the imaginary axis, whichever is smaller (so that no other
    crossing lies between). None where the margin is infinite or zero."""
    a = analysis(ctx, c, "exact")
    tau = a.delay_margin
    if not np.isfinite(tau) or tau <= 0.0:
        return None
    later = st.crossing_delays(a.crossovers_0, 3.0 * tau)
    later = later[later > tau * (1.0 + 1e-9)]
    step = ctx.gates["stability.delay_margin"].param("check_step")
    e = min(step, 0.5 * (float(later[0]) / tau - 1.0)) if later.size else step
    lo, hi = NYQUIST_RANGE_HZ
    poles = loop_poles(ctx, c, "exact")
    out: dict[str, Any] = {"step": e}
    for label, factor in (("half", 0.5), ("inside", 1.0 - e), ("outside", 1.0 + e)):
        ny = st.nyquist(loop(ctx, c, "exact", factor * tau), lo, hi, points=points(ctx),
                        poles=poles)  # fmt: skip
        out[label] = ny.stable
    out["consistent"] = out["half"] and out["inside"] and not out["outside"]
    return out


def _margin_dev(margins: dict[str, dict[str, float]]) -> float:
    """Pinocchio's margins against the exact plant's: relative difference of the finite
    ones; a margin finite in one and not the other (or zero in one) counts as infinite."""
    dev = 0.0
    for name, v in margins["exact"].items():
        p = margins["pinocchio"][name]
        if np.isfinite(v) and np.isfinite(p) and v > 0.0 and p > 0.0:
            dev = max(dev, abs(p - v) / v)
        elif v != p:
            dev = np.inf
    return dev


def delay_margin(ctx: Context) -> Record:
    gate = ctx.gates["stability.delay_margin"]
    margins: dict[str, dict[str, float]] = {s: {} for s in SOURCES}
    check: dict[str, Any] = {}
    zero: dict[str, dict[str, bool]] = {s: {} for s in SOURCES}
    for c in cases(ctx):
        for s in SOURCES:
            a = analysis(ctx, c, s)
            margins[s][c.name] = a.delay_margin
            zero[s][c.name] = a.nyquist_0.stable
        mc = margin_check(ctx, c)
        if mc is not None:
            check[c.name] = mc
    dev = _margin_dev(margins)
    consistent = all(v["consistent"] for v in check.values())
    smallest = {s: min(margins[s].values()) for s in ("analytic", "pinocchio")}
    path, fig = ctx.figure_path("stability_transmissibility.png")
    _transmissibility_figure(ctx, path)
    unstable0 = [f"{s} {n}" for s in SOURCES for n, ok in zero[s].items() if not ok]
    return finding_record(
        gate,
        figure=fig,
        paper="not studied (the paper tests one delay, 0.02 s)",
        values=smallest,
        detail="the smallest loop delay that destabilizes each case: the loop without "
        "delay checked stable (Nyquist; a margin of 0 where it is not"
        + (f": {', '.join(unstable0)}" if unstable0 else ", and it is in every case")
        + "), then the first delay at which a root reaches the imaginary axis, over every "
        "gain crossover of the loci without delay (a sign change, or a peak or dip between "
        "samples, bisected) and every branch of w tau = arg lambda + 2 pi k: "
        + "; ".join(
            f"{s}: " + ", ".join(f"{n} {_fmt_delay(v)}" for n, v in margins[s].items())
            for s in SOURCES
        )
        + " (infinite: the loop gain stays below one, stable for any delay). Checked by the "
        "Nyquist test at half, 1 - e and 1 + e of each finite margin (exact plant): "
        + (", ".join(f"{n} {verdict(v['half'])} / {verdict(v['inside'])} / "
                     f"{verdict(v['outside'])} (e {v['step']:.3g})" for n, v in check.items())
           or "no finite margin"),
        agreement=agreement_part(
            gate,
            {"pinocchio": dev, "nyquist": 0.0 if consistent else 1.0},
            f"Pinocchio's delay margins against the exact plant's: {dev:.1e} relative; the "
            "Nyquist test changes its verdict across each margin and not before"
            + ("" if consistent else " NOT everywhere"),
        ),
        extra={"margins": margins, "stable_without_delay": zero, "nyquist_check": check},
    )  # fmt: skip


def _fmt_delay(v: float) -> str:
    return "infinite" if not np.isfinite(v) else f"{v * 1e3:.1f} ms"


# --------------------------------------------------------------------------------------
# growth rates in the engines


def unstable_delay(ctx: Context, name: str = "LSM", design: Any = None) -> float:
    """The delay of the run of case ``name`` (on the design under validation, or on
    ``design``) that must grow: the growth-rate gate's ``unstable_delay_factor`` times its
    delay margin ``tau`` (exact plant), or, where the loop is stable again before that, the
    geometric middle of its first unstable interval (from ``tau`` to the first crossing
    delay after which the Nyquist test says stable: a delay only turns the loci, so a
    loop can come back); rounded to 10 ms where that stays inside, else to 1 ms."""
    c = case(ctx, next(s for s in SUPPORT_CASES if s.name == name), design)
    key = f"unstable_delay:{c.label}"
    if key in ctx.cache:
        return float(ctx.cache[key])
    a = analysis(ctx, c, "exact")
    dm = a.delay_margin
    if not np.isfinite(dm) or dm <= 0.0:
        raise ParameterError(
            f"{c.label} delay margin", dm, "no finite positive margin: no unstable run to make"
        )
    far = ctx.gates["stability.growth_rate"].param("unstable_delay_factor") * dm
    back = unstable_until(
        ctx, partial(loop, ctx, c, "exact"), a.crossovers_0, dm, far, loop_poles(ctx, c, "exact")
    )
    out = inside(dm, back, min(far, float(np.sqrt(dm * back))))
    ctx.cache[key] = out
    return out


def unstable_until(
    ctx: Context, loop_at: Any, crossovers_0: tuple[st.Crossover, ...], margin: float,
    far: float, poles: CArray,
) -> float:  # fmt: skip
    """Where the first unstable interval of a loop ends [s]: the first delay after its
    ``margin`` at which a root reaches the imaginary axis and after which the Nyquist test
    (of ``loop_at(delay)``, between that crossing and the next: a decided verdict) says
    stable; infinite if none does before ``far``."""
    crossings = st.crossing_delays(crossovers_0, 2.0 * far)
    later = crossings[crossings > margin * (1.0 + 1e-9)]
    lo, hi = NYQUIST_RANGE_HZ
    for t, nxt in itertools.pairwise(np.r_[later, 2.0 * far]):
        if t >= far:
            break
        probe = float(np.sqrt(t * nxt))
        if st.nyquist(loop_at(probe), lo, hi, points=points(ctx), poles=poles).stable:
            return float(t)
    return np.inf


def inside(lo: float, hi: float, d: float) -> float:
    """``d`` [s] rounded to 10 ms where that stays inside ``(lo, hi)``, else to 1 ms, else
    as it is."""
    for digits in (2, 3):
        if lo < round(d, digits) < hi:
            return float(round(d, digits))
    return d


def unstable_case(ctx: Context) -> str | None:
    """The case whose run beyond its delay margin must grow: the one with the smallest
    finite positive delay margin (exact plant; the LSM on the reference design), None if
    every case is stable for any delay (or unstable without one)."""
    margins = {s.name: analysis(ctx, case(ctx, s), "exact").delay_margin for s in SUPPORT_CASES}
    finite = {n: v for n, v in margins.items() if np.isfinite(v) and v > 0.0}
    return min(finite, key=lambda n: finite[n]) if finite else None


def growth_runs(ctx: Context) -> list[tuple[str, float]]:
    """(case, delay) of the runs whose growth rates are measured: the four cases at the
    design's delay and :func:`unstable_case` beyond its delay margin."""
    tau = ctx.design.control.loop_delay
    out = [(s.name, tau) for s in SUPPORT_CASES]
    name = unstable_case(ctx)
    return out if name is None else [*out, (name, unstable_delay(ctx, name))]


def unstable_seconds(ctx: Context, name: str, delay: float, design: Any = None) -> float:
    """The shortest record [s] whose fitted second half resolves the rightmost root of
    the case ``name`` at ``delay`` (on ``design``, default the design under validation):
    at least ``min_growth`` e-folds of its rate and ``min_periods`` periods of its
    frequency, at most ``max_seconds`` (``max_seconds_quick``): the growth-rate gate's
    parameters."""
    gate = ctx.gates["stability.growth_rate"]
    c = case(ctx, next(s for s in SUPPORT_CASES if s.name == name), design)
    r0 = prediction(ctx, c, delay).roots[0]
    window = max(
        gate.param("min_growth") / max(abs(r0.real), 1e-300),
        gate.param("min_periods") * 2 * np.pi / abs(r0.imag),
    )
    cap = gate.param("max_seconds_quick" if ctx.quick else "max_seconds")
    return float(min(2.0 * window, cap))


@dataclass(frozen=True)
class Prediction:
    roots: CArray  # roots of det(E - L) (Newton from the Pade poles), rightmost first
    pade: CArray  # the Pade realization's poles they came from
    discrete: dict[complex, complex]  # root -> the stepped loop's pole near it


def prediction(ctx: Context, c: Case, delay: float) -> Prediction:
    key = f"stability_prediction:{c.label}:{delay}"
    if key in ctx.cache:
        return ctx.cache[key]
    filt = filters(ctx)
    fn = st.loop_fn(c.exact, c.gains, filt, delay)
    ctrl = st.series(ff.controller_state_space(c.gains, filt), st.pade_delay(delay, PADE_ORDER, 3))
    poles = st.closed_loop_poles(st.realization(c.exact), ctrl)
    poles = poles[(poles.real > ctx.gates["stability.growth_rate"].param("leftmost"))
                  & (np.abs(poles) > 0.5)]  # fmt: skip
    roots = st.loop_roots(fn, poles)
    dt = runs.stability_dt(ctx.design)
    dctrl = ff.DiscreteFeedforward(c.gains, ctx.design.control, dt)
    phi, *_ = ff.discrete_loop(c.ss, dctrl, dt, 1)
    ns = phi.shape[0] - 3
    steps = round(delay / dt)
    discrete = {
        complex(r): st.discrete_root(phi[:ns, :ns], phi[:ns, ns:], phi[ns:, :ns], steps, r, dt)
        for r in roots
    }
    out = Prediction(roots=roots, pade=poles, discrete=discrete)
    ctx.cache[key] = out
    return out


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


def growth_fit(ctx: Context, pred: Prediction, h: TimeHistory) -> GrowthFit:
    """The dominant mode of ``h`` (the applied fine forces over the record's second half)
    against the roots of ``pred`` (:data:`stability.growth_rate`'s parameters)."""
    gate = ctx.gates["stability.growth_rate"]
    fit = st.fit_mode(h.t, h.fine_force, h.t[-1] / 2)
    r0 = complex(pred.roots[0])
    nearest = complex(pred.roots[int(np.argmin(np.abs(pred.roots - fit.s)))])
    disc = pred.discrete[nearest]
    # the record resolves a mode to about 1 / (its length) in rate and in angular
    # frequency; the engines step a discrete loop whose pole differs from the continuous
    # root by the discretization
    b_sigma = 1.0 / fit.window + abs(disc.real - nearest.real)
    b_omega = 1.0 / fit.window + abs(disc.imag - nearest.imag)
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
    ratio = dict.fromkeys(ENGINES, 0.0)
    pade_dev = 0.0
    lagging: list[str] = []
    for name, delay in growth_runs(ctx):
        c = next(x for x in cases(ctx) if x.name == name)
        pred = prediction(ctx, c, delay)
        # the Newton roots against the Pade poles they started from, where the Pade
        # approximant holds (|s| tau < pade_reach) and the records look (Re s > seen)
        for r in pred.roots:
            if abs(r) * delay < gate.param("pade_reach") and r.real > gate.param("seen"):
                pade_dev = max(pade_dev, float(np.min(np.abs(pred.pade - r)) / abs(r)))
        label = f"{name} at {delay * 1e3:.0f} ms"
        r0 = complex(pred.roots[0])
        rows[label] = {"rightmost_root": [r0.real, r0.imag / (2 * np.pi)]}
        for e in ENGINES:
            g = growth_fit(ctx, pred, runs.stability_run(ctx, e, name, delay))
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
                "resolved": g.resolved,
                "judged": g.judged,
            }
    judged = [k for k, v in rows.items() if all(v[e]["judged"] for e in ENGINES)]
    grows = [k for k in judged if rows[k]["rightmost_root"][0] > 0]
    deviation = max(ratio.values()) if grows and not lagging else np.inf
    grower = unstable_case(ctx)
    growing = None if grower is None else f"{grower} at {unstable_delay(ctx, grower) * 1e3:.0f} ms"
    fig = _time_figure_path(ctx)
    detail = (
        "the dominant mode of each engine's run (one damped sinusoid fitted to the "
        "applied fine forces over the record's second half) against the root of "
        "det(E - L(s)) it lands on (Newton from the poles of a Pade realization, order "
        f"{PADE_ORDER}, which it meets to {pade_dev:.1e}); bound: one over the fitted "
        "window in rate and in angular frequency (what a record of that length resolves "
        "with other modes near) plus the discretization (the stepped loop's pole, latency "
        "and delay buffer included, against the continuous root). "
        + "; ".join(
            f"{k}: root {v['rightmost_root'][0]:+.4f} 1/s at {v['rightmost_root'][1]:.3f} Hz"
            " (rightmost), measured "
            + ", ".join(f"{e} {v[e]['sigma']:+.4f} 1/s at {v[e]['freq_hz']:.3f} Hz"
                        + ("" if v[e]["resolved"] else " (not resolved: residual "
                           f"{v[e]['fit_residual']:.2f}, {v[e]['freq_hz'] * v[e]['window_s']:.1f}"
                           " periods)")
                        for e in ENGINES)
            for k, v in rows.items()
        )
        + f". Judged: {', '.join(judged) or 'none'} (where the fit resolves its record, "
        "residual and periods, and the record, 1/window, can tell the rightmost root's "
        f"rate from zero), largest ratio to the bound {max(ratio.values()):.2f}; where the "
        "rightmost root grows the fit must land on a root growing as fast within the bound"
        + (f", and does NOT in {', '.join(lagging)}" if lagging else "")
        + ("" if grows else ", and no judged run grows")
        + ". Runs not judged are reported, not gated (on the reference design the stable "
        "cases' rightmost root is a support mode decaying in about a minute; in a few "
        "seconds the fit lands on the loop mode the kick excites most, or on beating "
        "support modes)"
    )  # fmt: skip
    if growing is None:
        return _not_judged(
            gate, detail + ". No case has a finite delay margin (every loop is stable for "
            "any delay): no run grows, nothing to judge", rows, pade_dev, fig,
        )  # fmt: skip
    if not any(rows[growing][e]["judged"] for e in ENGINES):
        cap = "max_seconds_quick" if ctx.quick else "max_seconds"
        return _not_judged(
            gate, detail + f". The growing run ({growing}) does not resolve its rightmost "
            f"root (its record is capped at the gate's {cap}, or its fit does not resolve "
            "it): nothing decided", rows, pade_dev, fig,
        )  # fmt: skip
    return agreement_record(
        gate,
        values={"analytic": None, **ratio},
        reference="analytic",
        deviation=deviation,
        figure=fig,
        detail=detail,
        extra={"runs": rows, "pade_newton": pade_dev},
    )


def _not_judged(gate: Any, detail: str, rows: dict[str, Any], pade: float, fig: str) -> Record:
    """An agreement record with nothing to judge: status ``not judged``, the reason in
    its detail (the CI gate does not fail on it)."""
    return Record(
        id=gate.id, kind="agreement", unit=gate.unit, paper=None,
        values={"analytic": None, **dict.fromkeys(ENGINES)}, reference="analytic",
        tolerance=gate.agreement_tol("analytic"), status="not judged", detail=detail,
        figure=fig, extra={"runs": rows, "pade_newton": pade},
    )  # fmt: skip


# --------------------------------------------------------------------------------------
# figures


def _loci_figure(ctx: Context, path: Any) -> None:
    """Fig. 10 two ways: the (1, 1) element of the open-loop matrix (the paper's quantity)
    and the largest characteristic locus, per case and source; the paper's LSM numbers
    marked."""
    tau = ctx.design.control.loop_delay
    panels = []
    for c in cases(ctx):
        # seeded at the loop's lightly damped poles, so the Nyquist plane is drawn smooth
        seeds = [st.resonance_grid(loop_poles(ctx, c, s), 1.0, 20.0) for s in SOURCES[:2]]
        grid = np.unique(np.r_[np.logspace(0, 1.3, 1500), *seeds])
        curves, elements = {}, {}
        for s in SOURCES:
            curves[s] = st.loci(loop(ctx, c, s, tau), grid)[:, 0]
            elements[s] = loop_matrix(ctx, c, s, tau)(grid)[:, 0, 0]
        ea = element_analysis(ctx, c, "exact")
        a = analysis(ctx, c, "exact")
        panels.append(
            {
                "title": f"{c.name}\n(1, 1) element: {verdict(ea.nyquist_paper.stable)} read "
                f"against -1,\n{verdict(ea.nyquist.stable)} against +1; loci: "
                f"{verdict(a.nyquist.stable)} against +1",
                "freq": grid,
                "loci": curves,
                "element": elements,
                "crossovers": [x.freq for x in ea.margins.gain_crossovers],
                "paper_hz": (
                    (*LSM_GAIN_CROSSOVERS_HZ, LSM_PHASE_CROSSOVER_HZ) if c.name == "LSM" else ()
                ),
            }
        )
    figures.stability_loci(panels, path)


def _time_figure_path(ctx: Context) -> str:
    """The engines' time responses (drawn once, shown with stability.cases and
    stability.growth_rate)."""
    path, fig = ctx.figure_path("stability_time.png")
    if "stability_time_figure" not in ctx.cache:
        _time_figure(ctx, path)
        ctx.cache["stability_time_figure"] = fig
    return fig


def _transmissibility_figure(ctx: Context, path: Any) -> None:
    """Paper Fig. 11 with the active curves: sigma_max of the passive transmissibility
    ``G_P`` and of the active one (the paper's controller, ``G_P + (A - G_P C) K``) with
    and without the loop delay, per case, in the three frequency-domain sources."""
    from psm.engines import pinocchio_dynamics as pd
    from psm.validation.claims_feedforward import pinocchio_closed_loop

    f = np.logspace(-1, 3, 1200)
    s = tr.laplace(f)
    tau = ctx.design.control.loop_delay
    filt = filters(ctx)
    panels = []
    for c in cases(ctx):
        k = ff.k_we(c.gains, filt, f)
        h = c.ss.frequency_response(f)
        curves: dict[str, dict[str, Array]] = {}
        for name, plant in (("analytic", c.appendix_a), ("exact", c.exact)):
            curves[name] = {
                "passive": tr.singular_values(tr.g_p(plant, f))[:, 0],
                "active, no delay": tr.singular_values(ff.active_transmissibility(plant, k, f))[
                    :, 0
                ],
                "active": tr.singular_values(
                    ff.active_transmissibility(plant, np.exp(-s * tau) * k, f)
                )[:, 0],
            }
        curves["pinocchio"] = {
            "passive": tr.singular_values(pd.transmissibility(c.ss, f))[:, 0],
            "active, no delay": tr.singular_values(pinocchio_closed_loop(c.ss, h, k / s**2))[:, 0],
            "active": tr.singular_values(
                pinocchio_closed_loop(c.ss, h, np.exp(-s * tau) * k / s**2)
            )[:, 0],
        }
        panels.append({"title": c.name, "freq": f, "curves": curves})
    figures.stability_transmissibility(panels, tau, path)


def _time_figure(ctx: Context, path: Any) -> None:
    panels = []
    for name, delay in growth_runs(ctx):
        c = next(x for x in cases(ctx) if x.name == name)
        pred = prediction(ctx, c, delay)
        series = {}
        for e in ENGINES:
            h = runs.stability_run(ctx, e, name, delay)
            series[e] = (h.t, np.linalg.norm(h.fine_force, axis=1))
        panels.append(
            {
                "title": f"{name}, delay {delay * 1e3:.0f} ms",
                "series": series,
                "rate": float(pred.roots[0].real),
            }
        )
    figures.stability_time(panels, path)


# --------------------------------------------------------------------------------------
# the stability map

#: Delays [s] whose slices of the map are drawn and reported (the issue's 0-0.05 s, and
#: beyond, where the boundary lies on this design).
MAP_DELAYS = (0.0, 0.02, 0.05, 0.10, 0.12, 0.15)
#: The map's frequency grid [Hz]: its ends must lie where the loop gain is below one
#: (:func:`psm.stability_map.stability_map` refuses it otherwise); crossings are refined on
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
    from psm.inertia import part_inertia
    from psm.rotations import rotation_base_from_platform

    sm = ctx.design.support_module
    to_b = rotation_base_from_platform(sm.mount_rpy).T
    return np.asarray(part_inertia(sm.body, to_b @ (np.zeros(3) - sm.mount_position), to_b))


def map_gains(ctx: Context) -> Any:
    """The paper's controller for a fine damping: Appendix A gains of the design's pose."""
    osm = cases(ctx)[0]
    return lambda c_f: ff.gains(osm.appendix_a.with_damping(c_f), "Appendix A")


def stability_map_result(ctx: Context) -> MapResult:
    key = "stability_map"
    if key in ctx.cache:
        return ctx.cache[key]
    d = ctx.design
    light = d.support_module_light.body.mass / d.support_module.body.mass
    nm, nc = (8, 6) if ctx.quick else (24, 16)
    fac = np.geomspace(light / 1.25, 2.0, nm)
    dampings = np.geomspace(d.actuators.c_f, d.actuators.c_f_large, nc)
    osm = cases(ctx)[0]
    body = bus_inertia(ctx)
    ctx.progress(f"stability map: {nm} bus masses x {nc} fine dampings")
    grid = smap.stability_map(
        osm.exact, body, fac, dampings, map_gains(ctx), filters(ctx), np.geomspace(*MAP_FREQ_HZ)
    )
    out = MapResult(grid=grid, body=body, light=light)
    ctx.cache[key] = out
    return out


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


def point_interval(ctx: Context, i: int, j: int) -> tuple[float, float]:
    """The first unstable interval [s] of the map's point (mass ``i``, damping ``j``) by
    the path of the stability cases (:func:`point_margin`, :func:`unstable_until`):
    (margin, where the loop is stable again); (inf, inf) where it is stable for any
    delay."""
    key = f"stability_map_interval:{i}:{j}"
    if key in ctx.cache:
        return ctx.cache[key]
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
    out = (float(margin), float(back))
    ctx.cache[key] = out
    return out


def point_margin(ctx: Context, i: int, j: int) -> float:
    """The delay margin [s] of the map's point (mass ``i``, damping ``j``) by the path of
    the stability cases (an independent check of the batched map): the exact plant with
    that bus and damping, the Nyquist test without delay, the per-point loci on the
    Nyquist range with the resonance points of the loop's poles, every crossover
    bisected (:func:`psm.stability.delay_margin`)."""
    return point_interval(ctx, i, j)[0]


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


def spots(ctx: Context) -> list[Spot]:
    """The spot checks at :func:`spot_delay` along :func:`spot_row`: the points nearest
    the boundary on each side (``spot_count`` per side) whose loop mode (Newton from the
    peak of the loci) grows or decays by at least ``min_growth`` e-folds over the fitted
    half of its record (``|Re s| T / 2``, the record as long as :func:`map_seconds` lets
    it: what a record of that length can tell from zero, stability.growth_rate's
    parameter); points past the end of their first unstable interval are left out (the
    map's margin does not say their side)."""
    key = "stability_map_spots"
    if key in ctx.cache:
        return ctx.cache[key]
    tau = spot_delay(ctx)
    if tau is None:
        ctx.cache[key] = []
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
    out = sorted(found[False] + found[True], key=lambda x: x.c_f)
    ctx.cache[key] = out
    return out


def spot_count(ctx: Context) -> int:
    """Spot checks per side of the boundary (the gate's, fewer in a quick run)."""
    gate = ctx.gates["stability.map"]
    return int(gate.param("spot_count_quick" if ctx.quick else "spot_count"))


def map_seconds(ctx: Context, root: complex | None = None) -> float:
    """Length of a spot-check record [s], quick or not: :data:`runs.MAP_SECONDS`, or
    longer where the point's loop mode ``root`` needs it for its fitted half to resolve
    ``min_growth`` e-folds and ``min_periods`` periods, at most the growth-rate gate's
    ``max_seconds`` (``max_seconds_quick``)."""
    if root is None:
        return runs.MAP_SECONDS
    gate = ctx.gates["stability.growth_rate"]
    window = max(
        gate.param("min_growth") / max(abs(root.real), 1e-300),
        gate.param("min_periods") * 2 * np.pi / max(abs(root.imag), 1e-300),
    )
    cap = gate.param("max_seconds_quick" if ctx.quick else "max_seconds")
    return float(max(runs.MAP_SECONDS, min(2.0 * window, cap)))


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
    rows = []
    wrong = 0
    for sp in checks:
        h = runs.map_spot_run(ctx, sp)
        v = _time_verdict(ctx, h)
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
    _map_figure(ctx, res, checks, rows, path)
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
            f"{_fmt_delay(r['map_margin_s'])}, loop mode {r['loop_mode'][0]:+.3f} 1/s) -> "
            f"{r['pybullet']} (fitted {r['pybullet_mode'][0]:+.3f} 1/s at "
            f"{r['pybullet_mode'][1]:.3f} Hz, end/start {r['end_over_start']:.2g})"
            for r in rows
        )
    )
    # judged where both sides have a decisive spot (a row no boundary crosses, or whose
    # points near it change too slowly for a record within the budget, has none)
    crossed = spot_delay(ctx) is not None and all(n_side.values())
    deviation = {"exactness": exactness}
    if crossed:
        deviation["pybullet"] = float(wrong)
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
            f"per-point loci: {exactness:.1e} relative",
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
        },
    )


def _margin_grows(m: smap.StabilityMap) -> bool:
    """Whether the delay margin never falls as the bus mass or the fine damping grows
    (infinite margins compare as the largest)."""
    dm = np.where(np.isfinite(m.delay_margin), m.delay_margin, np.finfo(float).max)
    return bool(np.all(np.diff(dm, axis=0) >= 0.0) and np.all(np.diff(dm, axis=1) >= 0.0))


def _map_figure(
    ctx: Context, res: MapResult, checks: list[Spot], rows: list[dict[str, Any]], path: Any
) -> None:
    from psm.paper import SUPPORT_CASES

    d = ctx.design
    m = res.grid
    mass = m.factors * d.support_module.body.mass
    cases_ = [
        {
            "name": s.name,
            "mass": (d.support_module_light if s.light else d.support_module).body.mass,
            "c_f": d.actuators.c_f_large if s.large_damping else d.actuators.c_f,
        }
        for s in SUPPORT_CASES
    ]
    spots_ = [
        {"mass": r["bus_mass_kg"], "c_f": r["c_f"], "map": r["map"], "pybullet": r["pybullet"]}
        for r in rows
    ]
    figures.stability_map(
        mass, m.dampings, m.delay_margin, m.peak_gain, m.mobility, MAP_DELAYS, cases_, spots_,
        checks[0].delay if checks else None, path,
    )  # fmt: skip


# --------------------------------------------------------------------------------------
# the payload mode the analytic model leaves out


def mirror(ctx: Context) -> Any:
    """The shipped variant with a secondary-mirror mode (designs/mirror.toml)."""
    if "mirror_design" not in ctx.cache:
        from psm.design import mirror_design

        ctx.cache["mirror_design"] = mirror_design()
    return ctx.cache["mirror_design"]


def mirror_runs(ctx: Context) -> list[tuple[str, float, Any]]:
    """The variant's engine run: the LSM beyond its own delay margin (as
    stability.growth_rate), whose growth rate the mode could change."""
    return [("LSM", unstable_delay(ctx, "LSM", mirror(ctx)), mirror(ctx))]


@dataclass(frozen=True)
class MirrorPrediction:
    root: complex  # rightmost loop root of Pinocchio's linearization with the mode [1/s]
    discrete: complex  # the stepped loop's pole near it


def mirror_prediction(ctx: Context, c: Case, delay: float) -> MirrorPrediction:
    """The rightmost root of the variant's loop from Pinocchio's own linearization (the
    mode in it): the poles of the linearization closed through the paper's controller and
    a Pade realization of the delay, where the approximant holds (stability.growth_rate's
    ``pade_reach``)."""
    key = f"mirror_prediction:{c.label}:{delay}"
    if key in ctx.cache:
        return ctx.cache[key]
    filt = filters(ctx)
    ctrl = st.series(ff.controller_state_space(c.gains, filt), st.pade_delay(delay, PADE_ORDER, 3))
    poles = st.closed_loop_poles(c.ss, ctrl)
    reach = ctx.gates["stability.growth_rate"].param("pade_reach")
    near = poles[(np.abs(poles) * delay < reach) & (poles.imag > 0) & (np.abs(poles) > 0.5)]
    root = complex(near[np.argmax(near.real)])
    dt = runs.stability_dt(mirror(ctx))
    dctrl = ff.DiscreteFeedforward(c.gains, mirror(ctx).control, dt)
    phi, *_ = ff.discrete_loop(c.ss, dctrl, dt, 1)
    ns = phi.shape[0] - 3
    disc = st.discrete_root(
        phi[:ns, :ns], phi[:ns, ns:], phi[ns:, :ns], round(delay / dt), root, dt
    )
    out = MirrorPrediction(root=root, discrete=disc)
    ctx.cache[key] = out
    return out


def unmodeled_mode(ctx: Context) -> Record:
    from psm.engines import pinocchio_dynamics as pd
    from psm.paper import FEEDFORWARD_AMPLIFICATION_BAND_HZ, FEEDFORWARD_AMPLIFICATION_DB
    from psm.validation.claims_feedforward import pinocchio_closed_loop

    gate = ctx.gates["stability.unmodeled_mode"]
    var_design = mirror(ctx)
    pm = var_design.payload_mode
    rows: dict[str, Any] = {}
    same_verdicts = True
    for spec in SUPPORT_CASES:
        ref, var = case(ctx, spec), case(ctx, spec, var_design)
        a_ref, a_var = analysis(ctx, ref, "pinocchio"), analysis(ctx, var, "pinocchio")
        same_verdicts &= a_ref.nyquist.stable == a_var.nyquist.stable
        rows[spec.name] = {
            "verdict": {
                "rigid": verdict(a_ref.nyquist.stable),
                "mode": verdict(a_var.nyquist.stable),
            },
            "delay_margin_s": {"rigid": a_ref.delay_margin, "mode": a_var.delay_margin},
            "phase_margin_paper_reading_deg": {
                "rigid": a_ref.margins.phase_margin_paper_deg,
                "mode": a_var.margins.phase_margin_paper_deg,
            },
        }
    # the mode in Pinocchio's linearization (OSM): the lightly damped pair near it
    osm = case(ctx, SUPPORT_CASES[0], var_design)
    ev = np.linalg.eigvals(osm.ss.a)
    ev = ev[ev.imag > 0]
    mode = complex(ev[np.argmin(np.abs(ev.imag / (2 * np.pi) - pm.frequency))])
    # the feedforward's 100-700 Hz amplification with the paper's controller at (0, 0, 0)
    lo, hi = FEEDFORWARD_AMPLIFICATION_BAND_HZ
    f = np.linspace(lo, hi, 6001)  # 0.1 Hz: a tenth of the 1 % mode's half-power width
    s2 = tr.laplace(f) ** 2
    amp: dict[str, dict[str, Any]] = {}
    curves: dict[str, dict[str, Array]] = {}
    at = int(np.argmin(np.abs(f - mode.imag / (2 * np.pi))))
    for label, c in (("rigid", case(ctx, SUPPORT_CASES[0])), ("mode", osm)):
        hf = c.ss.frequency_response(f)
        active = pinocchio_closed_loop(c.ss, hf, ff.k_we(c.gains, filters(ctx), f) / s2)
        passive = pd.transmissibility(c.ss, f)
        att = ff.attenuation_db(active, passive)
        curves[label] = {
            "passive": tr.singular_values(passive)[:, 0],
            "active": tr.singular_values(active)[:, 0],
            "ratio_db": att,
        }
        j = int(np.argmax(att))
        amp[label] = {
            "db": float(att[j]),
            "at_hz": float(f[j]),
            "at_mode": {
                "attenuation_db": float(att[at]),
                "passive_sigma": float(tr.singular_values(passive[at : at + 1])[0, 0]),
                "active_sigma": float(tr.singular_values(active[at : at + 1])[0, 0]),
            },
        }
    # PyBullet: the LSM beyond its margin on the variant against the linearization's root
    ((name, delay, _),) = mirror_runs(ctx)
    lsm = case(ctx, next(sp for sp in SUPPORT_CASES if sp.name == name), var_design)
    pred = mirror_prediction(ctx, lsm, delay)
    run = runs.stability_run(ctx, "pybullet", name, delay, var_design)
    fit = st.fit_mode(run.t, run.fine_force, run.t[-1] / 2)
    b_sigma = 1.0 / fit.window + abs(pred.discrete.real - pred.root.real)
    b_omega = 1.0 / fit.window + abs(pred.discrete.imag - pred.root.imag)
    ratio = max(
        abs(fit.sigma - pred.root.real) / b_sigma,
        abs(2 * np.pi * fit.freq - pred.root.imag) / b_omega,
    )
    rigid_root = prediction(
        ctx, case(ctx, next(sp for sp in SUPPORT_CASES if sp.name == name)), delay
    ).roots[0]
    path, fig = ctx.figure_path("stability_unmodeled_mode.png")
    figures.unmodeled_mode(
        f, curves, float(mode.imag / (2 * np.pi)), FEEDFORWARD_AMPLIFICATION_DB, path
    )
    am, ar = amp["mode"]["at_mode"], amp["rigid"]["at_mode"]
    dm = rows["LSM"]["delay_margin_s"]
    return finding_record(
        gate,
        paper="no outcome stated: its ADAMS payload had a flexible secondary-mirror truss "
        f"(and its prototype at most {FEEDFORWARD_AMPLIFICATION_DB:g} dB in {lo:g}-{hi:g} Hz)",
        values={"pinocchio": amp["mode"]["db"]},
        figure=fig,
        detail="a finding (the paper says nothing of what its mirror mode did): the variant "
        "designs/mirror.toml, the reference design with a "
        f"{pm.part.mass:g} kg secondary mirror on two sprung hinges, {pm.frequency:g} Hz and "
        f"{pm.damping_ratio:g} of critical with the rest of the payload held, in the URDF and "
        "both engines only (the analytic models, Appendix A and exact, and Pinocchio's exact "
        "reduced matrices keep "
        "the payload rigid; the controller is the paper's, built from them). Pinocchio's "
        f"linearization carries it at {mode.imag / (2 * np.pi):.2f} Hz (the rest of the "
        "payload recoils). Stability (Pinocchio's loci, the design's delay): "
        + ", ".join(
            f"{n} {r['verdict']['mode']} (rigid {r['verdict']['rigid']})" for n, r in rows.items()
        )
        + f"; the LSM's delay margin {dm['mode'] * 1e3:.2f} ms with the mode, "
        f"{dm['rigid'] * 1e3:.2f} ms rigid; its margin to -1 "
        f"{rows['LSM']['phase_margin_paper_reading_deg']['mode']:.2f} deg "
        f"({rows['LSM']['phase_margin_paper_reading_deg']['rigid']:.2f} rigid): the loop "
        "lives at the 4.5 Hz suspension, two decades below the mode. The feedforward's "
        f"largest amplification in {lo:g}-{hi:g} Hz (paper's controller, (0, 0, 0) deg, "
        f"Pinocchio's closed loop): {amp['mode']['db']:+.2f} dB at {amp['mode']['at_hz']:.1f} "
        f"Hz with the mode, {amp['rigid']['db']:+.2f} dB at {amp['rigid']['at_hz']:.1f} Hz "
        f"rigid (the paper: at most {FEEDFORWARD_AMPLIFICATION_DB:g} dB). At the mode "
        f"({f[at]:.1f} Hz) sigma_max of G_P is {am['passive_sigma']:.3g} with it, "
        f"{ar['passive_sigma']:.3g} rigid, and of the active response {am['active_sigma']:.3g} "
        f"and {ar['active_sigma']:.3g}: the mode raises the passive response by "
        f"{am['passive_sigma'] / ar['passive_sigma'] - 1:+.0%} and the active by "
        f"{am['active_sigma'] / ar['active_sigma'] - 1:+.0%} there (the controller feeds "
        "forward the base motion; the mirror's reaction on the platform is not in it), the "
        f"ratio by {am['attenuation_db'] - ar['attenuation_db']:+.2f} dB. PyBullet, the "
        f"{name} at {delay * 1e3:.0f} ms on the variant: dominant mode {fit.sigma:+.4f} 1/s "
        f"at {fit.freq:.3f} Hz against the linearization's root {pred.root.real:+.4f} 1/s "
        f"at {pred.root.imag / (2 * np.pi):.3f} Hz (rigid plant {rigid_root.real:+.4f} 1/s "
        f"at {rigid_root.imag / (2 * np.pi):.3f} Hz)",
        agreement=agreement_part(
            gate,
            {"pybullet": ratio},
            f"PyBullet's growth rate and frequency on the variant against the root of "
            f"Pinocchio's linearization with the mode (Pade order {PADE_ORDER}): "
            f"{ratio:.2f} of the bound (1/window plus the discretization, as "
            "stability.growth_rate)",
        ),
        extra={
            "cases": rows,
            "same_verdicts": bool(same_verdicts),
            "mode_pole": [mode.real, mode.imag / (2 * np.pi)],
            "amplification_100_700hz": amp,
            "pybullet_lsm": {
                "delay_s": delay,
                "sigma": fit.sigma,
                "freq_hz": fit.freq,
                "root": [pred.root.real, pred.root.imag / (2 * np.pi)],
                "discrete": [pred.discrete.real, pred.discrete.imag / (2 * np.pi)],
                "rigid_root": [rigid_root.real, rigid_root.imag / (2 * np.pi)],
                "ratio": ratio,
            },
        },
    )
