"""Claims ``transmissibility.*``: ``G_P`` from the analytic model (Appendix A and exact
matrices), Pinocchio's linearization and PyBullet's own time response (Fig. 8, 11)."""

from __future__ import annotations

import itertools
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.design import SupportModule
from psm.engines import pinocchio_dynamics as pd
from psm.model import transmissibility as tr
from psm.model.support import scaled_support
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.signals.statespace import StateSpace
from psm.signals.timedomain import TimeHistory
from psm.validation import figures_frequency, runs, three_way
from psm.validation.context import Context
from psm.validation.durations import DIFFERENCES, segment_seconds
from psm.validation.dynamics_cases import pose_case, state_space
from psm.validation.gates import Record, agreement_record, agreement_status, paper_record
from psm.validation.identification import H1Estimate, h1
from psm.validation.work import Need, memoized

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

#: Frequency band of the paper's Fig. 8 [Hz].
BAND = (0.1, 1000.0)


def grid(ctx: Context) -> Array:
    return np.logspace(np.log10(BAND[0]), np.log10(BAND[1]), 400 if ctx.quick else 2000)


@dataclass(frozen=True)
class Curves:
    """Singular values [-] of ``G_P`` per source on ``freq``; PyBullet on its own grid."""

    rpy_deg: tuple[float, float, float]
    freq: Array
    appendix_a: Array  # (n, 3)
    exact: Array
    pinocchio: Array
    pybullet: H1Estimate | None
    pybullet_sv: Array | None  # (m, 3) on pybullet.freq
    pinocchio_on_pybullet: Array | None
    #: |sigma of the linearization stepped by the engines' semi-implicit Euler - sigma of
    #: the continuous one| [dB] on pybullet.freq: the integrator's own bias
    integrator_db: Array | None = None


def _pybullet_h1(ctx: Context, rpy_deg: tuple[float, float, float]) -> tuple[H1Estimate, Array]:
    est = identify(ctx, runs.pybullet_run(ctx, rpy_deg))
    return est, tr.singular_values(est.h)


def identify(ctx: Context, resp: TimeHistory) -> H1Estimate:
    """Multi-input H1 of platform rotation per base motion from a time response, on the
    band of Fig. 8."""
    segment = segment_seconds(ctx.quick)
    # The same filter on input and output leaves H unchanged: second differences
    # (accelerations) flatten the 1/f^2 spectrum of the free-floating motion, so that the
    # large low-frequency content cannot leak through the window into the high bins.
    est = h1(
        np.diff(resp.base, DIFFERENCES, axis=0),
        np.diff(resp.platform, DIFFERENCES, axis=0),
        fs=1.0 / resp.dt,
        nperseg=round(segment / resp.dt),
    )
    return est.within(*BAND)


def curves(ctx: Context, rpy_deg: tuple[float, float, float], *, with_pybullet: bool) -> Curves:
    """``G_P``'s singular values at the orientation from every source (PyBullet's
    identified from its passive run where ``with_pybullet``)."""
    return _curves(ctx, rpy_deg, with_pybullet)


@memoized
def _curves(ctx: Context, rpy_deg: tuple[float, float, float], with_pybullet: bool) -> Curves:
    f = grid(ctx)
    case = pose_case(ctx, ctx.design, rpy_deg)
    ss = state_space(ctx, case)
    sv_a = tr.singular_values(tr.g_p(case.analytic.linear, f))
    sv_e = tr.singular_values(tr.g_p(case.exact, f))
    sv_p = tr.singular_values(pd.transmissibility(ss, f))
    est = sv_b = sv_pb = bias = None
    if with_pybullet:
        est, sv_b = _pybullet_h1(ctx, rpy_deg)
        sv_pb = tr.singular_values(pd.transmissibility(ss, est.freq))
        sv_se = tr.singular_values(
            stepped_transmissibility(ss, est.freq, ctx.design.disturbance.time_step)
        )
        bias = np.abs(tr.db(sv_se) - tr.db(sv_pb))
    return Curves(rpy_deg, f, sv_a, sv_e, sv_p, est, sv_b, sv_pb, bias)


def stepped_transmissibility(ss: StateSpace, freq: Array, dt: float) -> CArray:
    """``G_P`` of the linearization stepped at ``dt`` by the engines' semi-implicit Euler
    (platform rotation per support wrench over base motion per support wrench)."""
    h = ss.sampled_frequency_response(freq, dt, "semi-implicit euler", input="wrench")
    return np.asarray(h[:, ss.output("platform")] @ np.linalg.inv(h[:, ss.output("base")]))


def pybullet_orientations(ctx: Context) -> tuple[tuple[float, float, float], ...]:
    return TEST_ORIENTATIONS_DEG[:1] if ctx.quick else TEST_ORIENTATIONS_DEG


def all_curves(ctx: Context) -> list[Curves]:
    with_b = pybullet_orientations(ctx)
    return [curves(ctx, rpy, with_pybullet=rpy in with_b) for rpy in TEST_ORIENTATIONS_DEG]


def sigmas(comparisons: int, family_alpha: float) -> float:
    """Multiple of the standard error that all ``comparisons`` stay within with
    probability ``1 - family_alpha`` (two-sided, Bonferroni)."""
    from scipy.stats import norm

    return float(norm.isf(family_alpha / (2.0 * max(comparisons, 1))))


def h1_bound_db(
    est: H1Estimate, sv: Array, coherence: float, k_sigma: float = 3.0
) -> tuple[NDArray[np.bool_], Array]:
    """Per frequency of an H1 estimate: the mask of points judged (every output's
    coherence above ``coherence``) and the bound [dB] on each singular value ``sv`` of
    the estimate: Weyl's inequality ``|sigma_i(H) - sigma_i(H_est)| <= ||dH||_2 <=
    ||dH||_F``, with each output row's error ``k_sigma * eps_j * |H_j|`` from the
    estimator's random error."""
    eps = est.random_error()
    row = np.linalg.norm(est.h, axis=2)
    dh = k_sigma * np.sqrt(np.sum((eps * row) ** 2, axis=1))
    judged = np.all(est.coherence > coherence, axis=1) & np.isfinite(dh)
    with np.errstate(divide="ignore"):
        lo = np.maximum(sv - dh[:, None], 1e-300)
        bound = np.maximum(tr.db(sv + dh[:, None]) - tr.db(sv), tr.db(sv) - tr.db(lo))
    return judged, bound


def pybullet_bound_db(
    c: Curves, coherence: float, k_sigma: float = 3.0
) -> tuple[NDArray[np.bool_], Array]:
    """:func:`h1_bound_db` of a curve set's PyBullet identification."""
    if c.pybullet is None or c.pybullet_sv is None:
        raise ValueError(f"{c.rpy_deg} deg: no PyBullet identification to bound")
    return h1_bound_db(c.pybullet, c.pybullet_sv, coherence, k_sigma)


def _ranges(freqs: list[float]) -> str:
    """Frequencies [Hz] as contiguous ranges, e.g. '1-9, 36 Hz'."""
    if not freqs:
        return "none"
    out, start, prev = [], freqs[0], freqs[0]
    step = min((b - a for a, b in itertools.pairwise(freqs)), default=1.0)
    for f in freqs[1:]:
        if f - prev > 1.5 * step:
            out.append(f"{start:g}" if start == prev else f"{start:g}-{prev:g}")
            start = f
        prev = f
    out.append(f"{start:g}" if start == prev else f"{start:g}-{prev:g}")
    return ", ".join(out) + " Hz"


def dc_gain(ctx: Context) -> Record:
    from psm.engines.pybullet import PyBulletModel
    from psm.engines.pybullet_dynamics import static_transmissibility

    gate = ctx.gates["transmissibility.dc_gain_db"]
    f0 = np.array([BAND[0]])
    vals_a, vals_p, vals_b = [], [], []
    model = PyBulletModel(ctx.urdf_path, fixed_support=False)
    try:
        for rpy in TEST_ORIENTATIONS_DEG:
            case = pose_case(ctx, ctx.design, rpy)
            vals_a.append(float(tr.db(tr.singular_values(tr.g_p(case.exact, f0))[0, 0])))
            vals_p.append(
                float(
                    tr.db(tr.singular_values(pd.transmissibility(state_space(ctx, case), f0))[0, 0])
                )
            )
            g0 = static_transmissibility(
                model, case.analytic.coarse, settle_damping=ctx.settle_damping
            )
            vals_b.append(float(tr.db(np.linalg.svd(g0, compute_uv=False)[0])))
    finally:
        model.close()
    values = {
        "analytic": max(vals_a, key=abs),
        "pinocchio": max(vals_p, key=abs),
        "pybullet": max(vals_b, key=abs),
    }
    tol = gate.paper_tol()
    ok = all(abs(v) <= tol for v in values.values())
    return paper_record(
        gate,
        paper=0.0,
        values=values,
        tolerance=tol,
        reproduced=ok,
        detail=f"largest singular value of G_P at {BAND[0]} Hz (analytic on exact matrices, "
        f"Pinocchio's linearization) and at DC (PyBullet: platform rotation after a "
        f"static 1e-6 move of the held support module along each base axis), worst "
        f"of the four orientations: " + ", ".join(f"{k} {v:+.4f} dB" for k, v in values.items()),
        extra={"analytic": vals_a, "pinocchio": vals_p, "pybullet": vals_b},
    )


def engines_db_needs(ctx: Context) -> list[Need]:
    """PyBullet's (and MuJoCo's, when installed) passive runs, identified here."""
    engines = ("pybullet", "mujoco") if three_way.mujoco_installed() else ("pybullet",)
    return [runs.passive(ctx, e, rpy) for rpy in pybullet_orientations(ctx) for e in engines]


def _mujoco_db(
    ctx: Context, coherence: float, alpha: float
) -> tuple[dict[str, Any], dict[tuple[float, float, float], tuple[Array, Array, Array, Array]]]:
    """MuJoCo's share of ``engines_db``: ``G_P`` identified from its passive runs as
    PyBullet's is (its own family of comparisons for the standard-error multiple), against
    Pinocchio's linearization within the H1 bound plus the integrator's bias plus the soft
    closures' ``(1 - d) / (2 zeta_min)`` (a mode shift of ``1 - d`` relative on the least
    damped mode, in dB); and MuJoCo's own linearization (``mjd_transitionFD``) against
    Pinocchio's stepped by the same semi-implicit Euler, within that soft-closure bias.
    Also, per orientation for the figure: the judged points' frequencies [Hz] and
    singular values, the grid [Hz] and the linearization's singular values."""
    from psm.engines import mujoco_dynamics as md
    from psm.engines.mujoco import SOLIMP, MujocoModel

    dt = ctx.design.disturbance.time_step
    rows, lins = [], {}
    for rpy in pybullet_orientations(ctx):
        case = pose_case(ctx, ctx.design, rpy)
        ss = state_space(ctx, case)
        poles = ss.poles()
        poles = poles[np.abs(poles) > 1e-6]
        zeta = float(np.min(-poles.real / np.abs(poles)))
        soft_db = float(tr.db(np.array(1.0 + (1.0 - SOLIMP[0]) / (2.0 * zeta))))
        est = identify(ctx, runs.passive_run(ctx, "mujoco", rpy))
        sv_m = tr.singular_values(est.h)
        sv_pin = tr.singular_values(pd.transmissibility(ss, est.freq))
        sv_se = tr.singular_values(stepped_transmissibility(ss, est.freq, dt))
        mm = MujocoModel(ctx.urdf_path, fixed_support=False, locked_coarse=case.analytic.coarse,
                         dt=dt)  # fmt: skip
        lin = md.linearize(mm, mm.solve_closed_loop(np.zeros(3)).qpos)
        f = grid(ctx)
        sv_lin = tr.singular_values(md.transmissibility(lin, f))
        lins[rpy] = sv_lin
        sv_lin_pin = tr.singular_values(stepped_transmissibility(ss, f, dt))
        rows.append((est, sv_m, sv_pin, np.abs(tr.db(sv_se) - tr.db(sv_pin)), soft_db,
                     float(np.max(np.abs(tr.db(sv_lin) - tr.db(sv_lin_pin))))))  # fmt: skip
    n_compared = 3 * sum(int(h1_bound_db(r[0], r[1], coherence)[0].sum()) for r in rows)
    k_sigma = sigmas(n_compared, alpha)
    ratio, dev, judged_n, lin_ratio = 0.0, 0.0, 0, 0.0
    curves = {}
    for rpy, (est, sv_m, sv_pin, integ, soft_db, lin_db) in zip(
        pybullet_orientations(ctx), rows, strict=True
    ):
        judged, bound = h1_bound_db(est, sv_m, coherence, k_sigma)
        curves[rpy] = (est.freq[judged], sv_m[judged], grid(ctx), lins[rpy])
        bound = bound + integ + soft_db
        diff = np.abs(tr.db(sv_m) - tr.db(sv_pin))
        judged_n += int(judged.sum())
        if judged.any():
            ratio = max(ratio, float(np.max(diff[judged] / bound[judged])))
            dev = max(dev, float(np.max(diff[judged])))
        lin_ratio = max(lin_ratio, lin_db / soft_db)
    return {
        "dev_db": dev if judged_n else None,
        "ratio": max(ratio, lin_ratio),
        "identified_ratio": ratio,
        "linearization_db": max(r[5] for r in rows),
        "linearization_ratio": lin_ratio,
        "soft_db": max(r[4] for r in rows),
        "judged": judged_n,
    }, curves


def engines_db(ctx: Context) -> Record:
    gate = ctx.gates["transmissibility.engines_db"]
    cs = all_curves(ctx)
    dev_e = max(float(np.max(np.abs(tr.db(c.exact) - tr.db(c.pinocchio)))) for c in cs)
    dev_a = max(float(np.max(np.abs(tr.db(c.appendix_a) - tr.db(c.pinocchio)))) for c in cs)
    with_b = [c for c in cs if c.pybullet is not None]
    coherence, alpha = gate.param("coherence"), gate.param("family_alpha")
    n_compared = 3 * sum(int(pybullet_bound_db(c, coherence)[0].sum()) for c in with_b)
    k_sigma = sigmas(n_compared, alpha)
    ratios, dev_b, judged_n, total_n, lowest = [], 0.0, 0, 0, np.inf
    unjudged: set[float] = set()
    for c in with_b:
        judged, bound = pybullet_bound_db(c, coherence, k_sigma)
        if (
            c.pybullet is None
            or c.pybullet_sv is None
            or c.pinocchio_on_pybullet is None
            or c.integrator_db is None
        ):
            raise ValueError(f"{c.rpy_deg} deg: the PyBullet comparison is incomplete")
        bound = bound + c.integrator_db
        diff = np.abs(tr.db(c.pybullet_sv) - tr.db(c.pinocchio_on_pybullet))
        judged_n += int(judged.sum())
        total_n += len(judged)
        unjudged.update(float(x) for x in c.pybullet.freq[~judged])
        if judged.any():
            ratios.append(float(np.max(diff[judged] / bound[judged])))
            dev_b = max(dev_b, float(np.max(diff[judged])))
            lowest = min(lowest, float(c.pybullet.freq[judged].min()))
    ratio = max(ratios) if ratios else np.inf
    max_bias = max(float(np.max(c.integrator_db)) for c in with_b if c.integrator_db is not None)
    tol_e = gate.agreement_tol("analytic")
    # nothing to judge PyBullet on (no point coherent enough): the record says so
    nothing = judged_n == 0
    ok = agreement_status(dev_e, tol_e) == "pass" and (
        nothing or agreement_status(ratio, gate.param("bound_ratio")) == "pass"
    )
    mj, mj_curves = (
        _mujoco_db(ctx, coherence, alpha) if three_way.mujoco_installed() else (None, {})
    )
    if mj is not None:
        ok = ok and agreement_status(mj["ratio"], gate.param("bound_ratio")) == "pass"
    status = ("not judged" if nothing else "pass") if ok else "fail"
    segments = min(c.pybullet.averages for c in with_b if c.pybullet is not None)
    path, figure = ctx.figure_path("transmissibility.png")
    panels = [_panel(c, coherence, mj_curves.get(c.rpy_deg)) for c in cs]
    figures_frequency.transmissibility(panels, coherence, path)
    return Record(
        id=gate.id,
        kind="agreement",
        unit="dB",
        paper=None,
        values={
            "analytic": dev_e,
            "pinocchio": None,
            "pybullet": dev_b,
            "mujoco": None if mj is None else mj["dev_db"],
        },
        reference="pinocchio",
        tolerance=tol_e,
        status=status,
        detail=(
            f"PyBullet NOT JUDGED: no point of its H1 has every output's coherence above "
            f"{coherence} ({total_n} points, {segments} non-overlapping segments for 6 "
            "inputs); "
            if nothing
            else ""
        )
        + f"singular values of G_P, {BAND[0]:g}-{BAND[1]:g} Hz, four orientations, "
        f"against Pinocchio's linearization: analytic on exact matrices {dev_e:.1e} dB "
        f"(tolerance {tol_e:g} dB); PyBullet identified from its own time response "
        f"(multi-input H1 from base motion to platform rotation) at {judged_n} of "
        f"{total_n} points with coherence > {coherence} (from {lowest:.1f} Hz; too low to "
        f"judge at {len(unjudged)} frequencies: {_ranges(sorted(unjudged))}): up to "
        f"{dev_b:.3f} dB, {ratio:.2f} of its bound: the estimator's random error "
        f"({k_sigma:.2f} standard errors, a {alpha:g} chance over all {n_compared} "
        f"comparisons) plus the bias of the engines' semi-implicit Euler, computed on the "
        f"linear model (up to {max_bias:.1e} dB); "
        f"Appendix A (finding) differs by up to {dev_a:.2f} dB, at the suspension "
        f"resonances; "
        + (
            three_way.NOT_INSTALLED
            if mj is None
            else f"MuJoCo identified the same way at {mj['judged']} points: up to "
            f"{mj['dev_db'] or 0.0:.3f} dB, {mj['identified_ratio']:.2f} of its bound (the "
            f"same parts plus the soft closures' {mj['soft_db']:.1e} dB); MuJoCo's own "
            f"linearization (mjd_transitionFD) against Pinocchio's stepped by the same Euler: "
            f"{mj['linearization_db']:.1e} dB, {mj['linearization_ratio']:.2f} of that soft-"
            f"closure bias"
        ),
        figure=figure,
        extra={
            "mujoco": mj,
            "pybullet_bound_ratio": ratio,
            "appendix_a_db": dev_a,
            "pybullet_points_judged": judged_n,
            "pybullet_points": total_n,
        },
    )


def _panel(
    c: Curves, coherence: float, mj: tuple[Array, Array, Array, Array] | None = None
) -> figures_frequency.TransmissibilityPanel:
    """One orientation's panel of the transmissibility figure (with MuJoCo's judged
    points and linearization ``mj``, :func:`_mujoco_db`, where it ran)."""
    title = f"G_P singular values, orientation {c.rpy_deg} deg"
    if c.pybullet is None:
        return figures_frequency.TransmissibilityPanel(
            title, c.freq, c.appendix_a, c.exact, c.pinocchio
        )
    more = {} if mj is None else dict(zip(("mujoco_freq_hz", "mujoco", "mujoco_lin_freq_hz",
                                           "mujoco_linearization"), mj, strict=True))  # fmt: skip
    judged, _ = pybullet_bound_db(c, coherence)
    if c.pybullet_sv is None:
        raise ValueError(f"{c.rpy_deg} deg: no PyBullet singular values")
    return figures_frequency.TransmissibilityPanel(
        title, c.freq, c.appendix_a, c.exact, c.pinocchio,
        pybullet_freq_hz=c.pybullet.freq[judged], pybullet=c.pybullet_sv[judged], **more,
    )  # fmt: skip


def support_variants(ctx: Context) -> dict[str, SupportModule | None]:
    d = ctx.design
    return {
        "OSM": None,
        "LSM": d.support_module_light,
        "OSM, array modes x2": scaled_support(d.support_module, frequency=2.0, name="osm_f2"),
        "OSM, array modes x0.5": scaled_support(d.support_module, frequency=0.5, name="osm_f05"),
        "OSM, bus mass x0.1": scaled_support(d.support_module, mass=0.1, name="osm_m01"),
        "OSM without arrays": replace(d.support_module, name="osm_rigid", array_joints=()),
    }


def support_mode_invariance(ctx: Context) -> Record:
    gate = ctx.gates["transmissibility.support_mode_invariance"]
    f = grid(ctx)
    rpy = TEST_ORIENTATIONS_DEG[0]
    sv_a, sv_p = [], []
    for support in support_variants(ctx).values():
        tag = "" if support is None else support.name
        case = pose_case(ctx, ctx.design, rpy, support=support, tag=tag)
        sv_a.append(tr.db(tr.singular_values(tr.g_p_from_wrench(case.exact, f))))
        sv_p.append(tr.db(tr.singular_values(pd.transmissibility(state_space(ctx, case), f))))
    dev = {
        "analytic": max(float(np.max(np.abs(s - sv_a[0]))) for s in sv_a),
        "pinocchio": max(float(np.max(np.abs(s - sv_p[0]))) for s in sv_p),
    }
    tol = gate.paper_tol()
    ok = all(v <= tol for v in dev.values())
    return paper_record(
        gate,
        paper="independent of the support module",
        values=dev,
        tolerance=tol,
        reproduced=ok,
        figure=cases_figure(ctx),
        detail="largest change of the singular values of G_P (0.1-1000 Hz, at (0, 0, 0) deg) "
        "over six support modules (OSM, LSM, array modes x2 and x0.5, bus mass x0.1, "
        "no arrays), each its own URDF and exact matrices; both sides computed as platform "
        "rotation per support wrench times the inverse of base motion per support wrench, "
        "so that the support module is in the computation: analytic (Eq. 25 with its array "
        f"modes) {dev['analytic']:.1e} dB, Pinocchio's linearization {dev['pinocchio']:.1e} dB",
        extra={"variants": list(support_variants(ctx))},
    )


def feedthrough(ctx: Context) -> Record:
    gate = ctx.gates["transmissibility.feedthrough"]
    far_hz = gate.param("far_hz")
    far = np.array([far_hz])
    dev_a = dev_p = 0.0
    sv_ft, sv_ft_a = [], []
    for rpy in TEST_ORIENTATIONS_DEG:
        case = pose_case(ctx, ctx.design, rpy)
        a_ft = tr.feedthrough(case.exact)
        scale = np.max(np.abs(a_ft))
        g_far = tr.g_p_from_wrench(case.exact, far)[0]
        dev_a = max(dev_a, float(np.max(np.abs(g_far - a_ft)) / scale))
        g_pin = pd.transmissibility(state_space(ctx, case), far)[0]
        dev_p = max(dev_p, float(np.max(np.abs(g_pin - a_ft)) / scale))
        sv_ft.append(tr.db(np.linalg.svd(a_ft, compute_uv=False)))
        sv_ft_a.append(tr.db(np.linalg.svd(tr.feedthrough(case.analytic.linear), compute_uv=False)))
    worst = max(dev_a, dev_p)
    top = max(float(s[0]) for s in sv_ft)
    return agreement_record(
        gate,
        values={"analytic": dev_a, "pinocchio": dev_p},
        deviation=worst,
        detail=f"G_P at {far_hz:g} Hz against A_ft of Eq. 40 (exact matrices), relative: "
        f"analytic {dev_a:.1e} (G_P from the full Eq. 25 blocks per support wrench, not "
        f"Eq. 38), Pinocchio's linearization {dev_p:.1e}. The feedthrough itself is large: "
        f"its largest singular value is {top:.1f} dB (Appendix A "
        f"{max(float(s[0]) for s in sv_ft_a):.1f} dB), above the 0 dB of low "
        f"frequencies: passive isolation is poor, as the paper infers",
        extra={"a_ft_db": [s.tolist() for s in sv_ft]},
    )


def mobile_base_factor(ctx: Context) -> Record:
    gate = ctx.gates["transmissibility.mobile_base_factor"]
    # dense enough to resolve the lightly damped array modes (0.5 % damping at ~0.5 Hz)
    f = np.logspace(-2, 3, 5000 if ctx.quick else 20000)
    rpy = TEST_ORIENTATIONS_DEG[0]
    out: dict[str, dict[str, float]] = {}
    dev = 0.0
    for name, support in (("OSM", None), ("LSM", ctx.design.support_module_light)):
        tag = "" if support is None else support.name
        case = pose_case(ctx, ctx.design, rpy, support=support, tag=tag)
        v_a = tr.mobile_base_factor(case.exact, f)
        y_p = pd.mobility(state_space(ctx, case), f)
        v_p = float(np.max(np.linalg.svd(y_p, compute_uv=False)))
        out[name] = {
            "v_analytic": v_a,
            "v_pinocchio": v_p,
            "estimate_exact": tr.mobile_base_estimate(case.exact),
            "estimate_appendix_a": tr.mobile_base_estimate(case.analytic.linear),
            "v_appendix_a": tr.mobile_base_factor(case.analytic.linear, f),
        }
        dev = max(dev, abs(v_a - v_p) / v_p)
    return agreement_record(
        gate,
        values={"analytic": out["OSM"]["v_analytic"], "pinocchio": out["OSM"]["v_pinocchio"]},
        deviation=dev,
        detail="v = sup sigma(U22^-1 U21) (Eq. 41) on exact matrices against Pinocchio's "
        f"linearization (relative {dev:.1e}): OSM {out['OSM']['v_analytic']:.4f}, "
        f"LSM {out['LSM']['v_analytic']:.4f}. The paper gives no value of v (it argues v ~ 0 "
        "for a large spacecraft); our evaluation of its estimate, Eq. 42, on our design gives "
        f"{out['OSM']['estimate_exact']:.4f} (OSM) and {out['LSM']['estimate_exact']:.4f}"
        f" (LSM): it is the value below the array modes; the supremum sits at the "
        f"lightly damped array mode near 0.5 Hz, "
        f"{out['OSM']['v_analytic'] / out['OSM']['estimate_exact']:.0f}x (OSM) and "
        f"{out['LSM']['v_analytic'] / out['LSM']['estimate_exact']:.0f}x (LSM) higher",
        extra=out,
    )


def cases_figure(ctx: Context) -> str:
    """Fig. 11: passive transmissibility for OSM, LSM, LDOSM, LDLSM at (0, 0, 0) deg."""
    f = grid(ctx)
    rpy = TEST_ORIENTATIONS_DEG[0]
    big = ctx.design.actuators.c_f_large
    series = {}
    for name, support, c_f in (
        ("OSM", None, None),
        ("LSM", ctx.design.support_module_light, None),
        ("LDOSM", None, big),
        ("LDLSM", ctx.design.support_module_light, big),
    ):
        tag = "" if support is None else support.name
        case = pose_case(ctx, ctx.design, rpy, support=support, tag=tag)
        exact = case.exact if c_f is None else case.exact.with_damping(c_f)
        series[name] = (
            tr.singular_values(tr.g_p(exact, f))[:, 0],
            tr.singular_values(pd.transmissibility(state_space(ctx, case, c_f=c_f), f))[:, 0],
        )
    path, rel = ctx.figure_path("transmissibility_cases.png")
    figures_frequency.transmissibility_cases(f, series, path)
    return rel


def _relative_2norm(a: CArray, b: CArray) -> float:
    """``max_f ||a - b||_2 / ||b||_2`` over a stack of matrices."""
    num = np.linalg.norm(a - b, ord=2, axis=(1, 2))
    return float(np.max(num / np.linalg.norm(b, ord=2, axis=(1, 2))))


def plant_engines(ctx: Context) -> Record:
    gate = ctx.gates["transmissibility.plant_engines"]
    f = grid(ctx)
    dev = {"A": 0.0, "C": 0.0}
    appendix = {"A": 0.0, "C": 0.0}
    panels = []
    for rpy in TEST_ORIENTATIONS_DEG:
        case = pose_case(ctx, ctx.design, rpy)
        a_e, c_e = tr.plant(case.exact, f)
        a_p, c_p = pd.plant(state_space(ctx, case), f)
        a_a, c_a = tr.plant(case.analytic.linear, f)
        dev["A"] = max(dev["A"], _relative_2norm(a_e, a_p))
        dev["C"] = max(dev["C"], _relative_2norm(c_e, c_p))
        appendix["A"] = max(appendix["A"], _relative_2norm(a_a, a_p))
        appendix["C"] = max(appendix["C"], _relative_2norm(c_a, c_p))
        panels.append(
            figures_frequency.PlantPanel(
                title=f"{rpy} deg",
                a=figures_frequency.PlantCurves(
                    exact=tr.singular_values(a_e)[:, 0],
                    appendix_a=tr.singular_values(a_a)[:, 0],
                    pinocchio=tr.singular_values(a_p)[:, 0],
                    fixed_base=tr.singular_values(tr.plant_fixed_base(case.exact, f))[:, 0],
                ),
                c=figures_frequency.PlantCurves(
                    exact=tr.singular_values(c_e)[:, 0],
                    appendix_a=tr.singular_values(c_a)[:, 0],
                    pinocchio=tr.singular_values(c_p)[:, 0],
                ),
            )
        )
    path, figure = ctx.figure_path("plant.png")
    figures_frequency.plant(f, panels, path)
    worst = max(dev.values())
    return agreement_record(
        gate,
        values={"analytic": worst, "pinocchio": None},
        reference="pinocchio",
        deviation=worst,
        figure=figure,
        detail=f"A(s) (Eq. 44, platform rotation per fine force) and C(s) (Eq. 43, base motion "
        f"per fine force), {BAND[0]:g}-{BAND[1]:g} Hz, four orientations: the analytic block "
        f"elimination on the exact matrices against the same blocks of Pinocchio's "
        f"constrained linearization, largest relative 2-norm difference A {dev['A']:.1e}, "
        f"C {dev['C']:.1e}; Appendix A (finding) A {appendix['A']:.1e}, C {appendix['C']:.1e}",
        extra={"exact": dev, "appendix_a": appendix},
    )
