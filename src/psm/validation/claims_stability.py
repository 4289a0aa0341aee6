"""Claims ``stability.*`` of the loop in the frequency domain and the time-domain
verdicts: the nominal poles, the small-gain bound, the four cases' stability, the LSM's
margins (paper Fig. 10) and the delay margin (paper Sec. 3.2.2 and 4.2, Eq. 56-64;
:mod:`psm.model.stability`). The cases, their loops and runs: :mod:`psm.validation.
stability_cases`; the growth rate beyond the margin: :mod:`psm.validation.claims_growth`;
the map: :mod:`psm.validation.claims_map`; the payload mode: :mod:`psm.validation.
claims_unmodeled`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.control import feedforward as ff
from psm.model import stability as st
from psm.model import transmissibility as tr
from psm.paper import (
    LSM_GAIN_CROSSOVERS_HZ,
    LSM_PHASE_CROSSOVER_HZ,
    LSM_PHASE_MARGIN_DEG,
    SUPPORT_CASES,
)
from psm.validation import figures_stability
from psm.validation.claims_growth import _time_figure_path
from psm.validation.context import Context
from psm.validation.feedforward_loops import pinocchio_closed_loop
from psm.validation.gates import (
    Record,
    agreement_part,
    agreement_record,
    finding_record,
    paper_record,
)
from psm.validation.stability_cases import (
    ENGINES,
    NYQUIST_RANGE_HZ,
    SOURCES,
    Case,
    analysis,
    cases,
    element_analysis,
    filters,
    fmt_delay,
    growth_needs,
    loop,
    loop_matrix,
    loop_poles,
    points,
    stability_run,
    time_verdict,
    verdict,
)

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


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


def _time_verdicts(ctx: Context) -> dict[str, dict[str, dict[str, Any]]]:
    out: dict[str, dict[str, dict[str, Any]]] = {e: {} for e in ENGINES}
    tau = ctx.design.control.loop_delay
    for c in cases(ctx):
        for e in ENGINES:
            h = stability_run(ctx, e, c.name, tau)
            out[e][c.name] = time_verdict(ctx, h)
    return out


#: stability.cases reads the four cases at the design's delay and shows the time figure
#: of every growth run
cases_needs = growth_needs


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
    # not judged (None) where no case has a finite margin to check across
    consistent = all(v["consistent"] for v in check.values()) if check else None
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
            f"{s}: " + ", ".join(f"{n} {fmt_delay(v)}" for n, v in margins[s].items())
            for s in SOURCES
        )
        + " (infinite: the loop gain stays below one, stable for any delay). Checked by the "
        "Nyquist test at half, 1 - e and 1 + e of each finite margin (exact plant): "
        + (", ".join(f"{n} {verdict(v['half'])} / {verdict(v['inside'])} / "
                     f"{verdict(v['outside'])} (e {v['step']:.3g})" for n, v in check.items())
           or "no finite margin"),
        agreement=agreement_part(
            gate,
            {"pinocchio": dev, "nyquist": None if consistent is None else float(not consistent)},
            f"Pinocchio's delay margins against the exact plant's: {dev:.1e} relative; "
            + (
                "the Nyquist check not judged: no case has a finite margin to check across"
                if consistent is None
                else "the Nyquist test changes its verdict across each margin and not before"
                + ("" if consistent else " NOT everywhere")
            ),
        ),
        extra={"margins": margins, "stable_without_delay": zero, "nyquist_check": check},
    )  # fmt: skip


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
            figures_stability.LociPanel(
                title=f"{c.name}\n(1, 1) element: {verdict(ea.nyquist_paper.stable)} read "
                f"against -1,\n{verdict(ea.nyquist.stable)} against +1; loci: "
                f"{verdict(a.nyquist.stable)} against +1",
                freq_hz=grid,
                loci=curves,
                element=elements,
                crossovers_hz=[x.freq for x in ea.margins.gain_crossovers],
                paper_hz=(
                    (*LSM_GAIN_CROSSOVERS_HZ, LSM_PHASE_CROSSOVER_HZ) if c.name == "LSM" else ()
                ),
            )
        )
    figures_stability.stability_loci(panels, path)


def _transmissibility_figure(ctx: Context, path: Any) -> None:
    """Paper Fig. 11 with the active curves: sigma_max of the passive transmissibility
    ``G_P`` and of the active one (the paper's controller, ``G_P + (A - G_P C) K``) with
    and without the loop delay, per case, in the three frequency-domain sources."""
    from psm.engines import pinocchio_dynamics as pd

    f = np.logspace(-1, 3, 1200)
    s = tr.laplace(f)
    tau = ctx.design.control.loop_delay
    filt = filters(ctx)
    panels = []
    for c in cases(ctx):
        k = ff.k_we(c.gains, filt, f)
        h = c.ss.frequency_response(f)
        curves: dict[str, figures_stability.ActiveCurves] = {}
        for name, plant in (("analytic", c.appendix_a), ("exact", c.exact)):
            curves[name] = figures_stability.ActiveCurves(
                passive=tr.singular_values(tr.g_p(plant, f))[:, 0],
                active_no_delay=tr.singular_values(ff.active_transmissibility(plant, k, f))[:, 0],
                active=tr.singular_values(
                    ff.active_transmissibility(plant, np.exp(-s * tau) * k, f)
                )[:, 0],
            )
        curves["pinocchio"] = figures_stability.ActiveCurves(
            passive=tr.singular_values(pd.transmissibility(c.ss, f))[:, 0],
            active_no_delay=tr.singular_values(pinocchio_closed_loop(c.ss, h, k / s**2))[:, 0],
            active=tr.singular_values(pinocchio_closed_loop(c.ss, h, np.exp(-s * tau) * k / s**2))[
                :, 0
            ],
        )
        panels.append(figures_stability.ActiveTransmissibilityPanel(c.name, f, curves))
    figures_stability.stability_transmissibility(panels, tau, path)
