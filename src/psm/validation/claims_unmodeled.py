"""Claim ``stability.unmodeled_mode``: the loop with a payload mode the model leaves out
(the mirror variant of the design), its transmissibility and its stability against the
rigid payload's, analytic and in PyBullet.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.control import feedforward as ff
from psm.control import loop as cl
from psm.model import stability as st
from psm.model import transmissibility as tr
from psm.paper import (
    SUPPORT_CASES,
)
from psm.validation import figures_stability
from psm.validation.context import Context
from psm.validation.durations import stability_dt
from psm.validation.feedforward_loops import pinocchio_closed_loop
from psm.validation.gates import (
    Record,
    agreement_part,
    finding_record,
)
from psm.validation.stability_cases import (
    PADE_ORDER,
    Case,
    analysis,
    case,
    filters,
    growth_needs,
    prediction,
    stability,
    stability_run,
    unstable_delay,
    verdict,
)
from psm.validation.work import Need, memoized

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


@memoized
def mirror(ctx: Context) -> Any:
    """The shipped variant with a secondary-mirror mode (designs/mirror.toml)."""
    from psm.design import mirror_design

    return mirror_design()


def mirror_runs(ctx: Context) -> list[tuple[str, float, Any]]:
    """The variant's engine run: the LSM beyond its own delay margin (as
    stability.growth_rate), whose growth rate the mode could change."""
    return [("LSM", unstable_delay(ctx, "LSM", mirror(ctx)), mirror(ctx))]


@dataclass(frozen=True)
class MirrorPrediction:
    root: complex  # rightmost loop root of Pinocchio's linearization with the mode [1/s]
    discrete: complex  # the stepped loop's pole near it


@memoized
def mirror_prediction(ctx: Context, c: Case, delay: float) -> MirrorPrediction:
    """The rightmost root of the variant's loop from Pinocchio's own linearization (the
    mode in it): the poles of the linearization closed through the paper's controller and
    a Pade realization of the delay, where the approximant holds (stability.growth_rate's
    ``pade_reach``)."""
    filt = filters(ctx)
    ctrl = st.series(ff.controller_state_space(c.gains, filt), st.pade_delay(delay, PADE_ORDER, 3))
    poles = st.closed_loop_poles(c.ss, ctrl)
    reach = ctx.gates["stability.growth_rate"].param("pade_reach")
    near = poles[(np.abs(poles) * delay < reach) & (poles.imag > 0) & (np.abs(poles) > 0.5)]
    root = complex(near[np.argmax(near.real)])
    dt = stability_dt(mirror(ctx))
    dctrl = ff.DiscreteFeedforward(c.gains, mirror(ctx).control, dt)
    phi, *_ = cl.discrete_loop(c.ss, dctrl, dt, 1)
    ns = phi.shape[0] - 3
    disc = st.discrete_root(
        phi[:ns, :ns], phi[:ns, ns:], phi[ns:, :ns], round(delay / dt), root, dt
    )
    return MirrorPrediction(root=root, discrete=disc)


def unmodeled_needs(ctx: Context) -> list[Need]:
    """The payload-mode variant's run in PyBullet, and the design's own stability runs
    the variant is compared with."""
    return [stability(ctx, "pybullet", n, t, d) for n, t, d in mirror_runs(ctx)] + (
        growth_needs(ctx)
    )


def unmodeled_mode(ctx: Context) -> Record:
    from psm.engines import pinocchio_dynamics as pd
    from psm.paper import FEEDFORWARD_AMPLIFICATION_BAND_HZ, FEEDFORWARD_AMPLIFICATION_DB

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
    curves: dict[str, figures_stability.ModeCurves] = {}
    at = int(np.argmin(np.abs(f - mode.imag / (2 * np.pi))))
    for label, c in (("rigid", case(ctx, SUPPORT_CASES[0])), ("mode", osm)):
        hf = c.ss.frequency_response(f)
        active = pinocchio_closed_loop(c.ss, hf, ff.k_we(c.gains, filters(ctx), f) / s2)
        passive = pd.transmissibility(c.ss, f)
        att = ff.attenuation_db(active, passive)
        curves[label] = figures_stability.ModeCurves(
            passive=tr.singular_values(passive)[:, 0],
            active=tr.singular_values(active)[:, 0],
            ratio_db=att,
        )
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
    run = stability_run(ctx, "pybullet", name, delay, var_design)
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
    figures_stability.unmodeled_mode(
        f,
        curves["rigid"],
        curves["mode"],
        float(mode.imag / (2 * np.pi)),
        FEEDFORWARD_AMPLIFICATION_DB,
        path,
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
