"""Claims ``controllers.*``: every shipped controller (the paper's feedforward, IFF, DVF,
the feedforward plus IFF, the feedforward for the IFF-damped strut with IFF;
:mod:`psm.validation.controller_loops`) through the same checks,
the analytic exact plant against Pinocchio's linearization closed with the same continuous
controller: the transmissibility's deepest attenuation, its 100-700 Hz amplification and
the fine-leg modes' residual (``controllers.transmissibility``), Table 2's RMS rejection
per channel as Parseval predicts it from each loop (``controllers.rms_rejection_pct``), and
the payload's compliance, passive and active (``controllers.compliance``), and the
issue-16 goal measured on them (in the records' ``goal`` entry; reported, never gated).

The engines' time domain with these controllers (IFF, DVF and the feedforward for the
damped strut in Pinocchio's simulator, PyBullet and MuJoCo) is the claim
``controllers.time_domain`` (:mod:`psm.validation.claims_controllers_time`: each active RMS
against Parseval on the same discrete loop); tests/test_leg_measurements.py and
tests/test_ff_damped.py check the runs against the stepped linear loops sample by sample.
The paper's feedforward has its own (``feedforward.*``); the feedforward plus IFF has no
time-domain run.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.model import transmissibility as tr
from psm.paper import FEEDFORWARD_AMPLIFICATION_BAND_HZ, TEST_ORIENTATIONS_DEG
from psm.signals import jitter
from psm.validation import controller_loops as cl
from psm.validation import figures_controllers, runs
from psm.validation.claims_transmissibility import pybullet_orientations
from psm.validation.context import Context
from psm.validation.feedforward_loops import settle_fraction
from psm.validation.gates import Record, agreement_part, finding_record
from psm.validation.work import memoized

Array = NDArray[np.float64]
Rpy = tuple[float, float, float]

#: The issue-16 goal, reported beside the numbers (not a gate): RMS rejection [%] in every
#: channel above, 100-700 Hz amplification [dB] at most, the fine-leg modes' residual cut
#: by this factor against the paper's feedforward.
GOAL_REJECTION_PCT = 99.0
GOAL_AMPLIFICATION_DB = 3.0
GOAL_RESIDUAL_FACTOR = 10.0
#: The issue's roll-off: above the paper's low-pass stop-band edge (the design's
#: ``lowpass_stop``, 1 kHz) every controller's gain must fall at least as far below its
#: gain over the decade below the edge (the top of the isolation band) as the paper's
#: low-pass ``M`` falls below its own there (reported, not a gate: :func:`rolloff`).
ROLLOFF_BANDS_HZ = ((100.0, 1000.0), (1000.0, None))  # the decade below; above (to Nyquist)
ROLLOFF_POINTS = 800
#: How close to ``M``'s own fall a controller counts as falling as far: the paper's
#: feedforward, built on ``M``, falls 0.008 dB less than ``M`` alone (its velocity and
#: displacement branches pass beside ``M``, falling at 20 and 40 dB per decade from their
#: small share at 100 Hz); 0.01 dB counts the paper's controller as steep as its own
#: low-pass, and a first-order fall (20 dB over the decade) far from it.
ROLLOFF_ROUNDING_DB = 0.01


def _peak_db(response: Any, mask: NDArray[np.bool_]) -> float:
    """``20 log10`` of the largest singular value of ``response`` (n, r, c) on ``mask``."""
    return float(20.0 * np.log10(np.max(np.linalg.svd(response[mask], compute_uv=False))))


def _rolloff_blocks(
    realization: Any, f: Array, inband: NDArray[np.bool_], above: NDArray[np.bool_]
) -> dict[str, float]:
    """Per measurement group a discrete realization reads: its largest gain above the
    edge less its largest gain in band [dB]."""
    out = {}
    for name, _ in realization.inputs:
        h = realization.frequency_response(f, input=name)
        out[name] = _peak_db(h, above) - _peak_db(h, inband)
    return out


def rolloff(ctx: Context) -> dict[str, Any]:
    """Per controller, per measurement it reads, the largest gain of its discrete
    realization (the one the engines step, at the design's step, (0, 0, 0) deg) from
    that measurement to the fine forces above the low-pass edge up to the step's Nyquist
    frequency ``1/(2 dt)``, in dB below its largest gain over the decade below the edge
    (100-1000 Hz); beside it the same measure of the paper's low-pass ``M`` alone
    (continuous: its stop band is equiripple at the design's attenuation, its pass band
    flat), the issue's reference. A controller meets the roll-off when every
    measurement's gain falls at least as far as ``M``'s: a gain that falls only as a
    first-order low-pass does (20 dB over the decade), stays flat (a rate feedback, a
    controller with its filters removed) or rises above 1 kHz passes the sensors' noise
    and excites the unmodeled high-frequency modes with that gain. The grid holds both
    band edges exactly."""
    (lo, edge), _ = ROLLOFF_BANDS_HZ
    nyquist = 0.5 / ctx.design.disturbance.time_step
    f = np.union1d(np.geomspace(lo, nyquist, ROLLOFF_POINTS)[:-1], [edge])  # z = -1 out
    inband, above = f < edge, f >= edge
    rpy = TEST_ORIENTATIONS_DEG[0]
    m = np.asarray(cl.designs(ctx, rpy).filters.m(f)).reshape(-1, 1, 1)
    reference = _peak_db(m, above) - _peak_db(m, inband)
    kinds = {"feedforward": "paper", **{v: k for k, v in runs.LEG_CONTROLLERS.items()}}
    blocks = {
        name: _rolloff_blocks(
            runs.controller_spec(ctx, rpy, kind).build().realization(), f, inband, above
        )
        for name, kind in kinds.items()
    }
    out: dict[str, Any] = {"lowpass_db": reference, "nyquist_hz": nyquist, "controllers": {}}
    for name in cl.CONTROLLERS:
        worst = max(blocks[name].values())
        out["controllers"][name] = {
            "blocks_db": blocks[name], "worst_db": worst,
            "ok": worst <= reference + ROLLOFF_ROUNDING_DB,
        }  # fmt: skip
    return out


def _transmissibility_deviation(ctx: Context) -> float:
    """Largest 2-norm difference of the active transmissibilities, analytic against
    Pinocchio, over ``sigma_max`` of the passive one, every controller and orientation."""
    dev = 0.0
    for rpy in TEST_ORIENTATIONS_DEG:
        lp = cl.loops(ctx, rpy, "plot")
        scale = tr.singular_values(lp.passive["analytic"].transmissibility)[:, 0]
        for name in cl.CONTROLLERS:
            a = lp.active["analytic"][name].transmissibility
            p = lp.active["pinocchio"][name].transmissibility
            dev = max(dev, float(np.max(np.linalg.norm(a - p, 2, axis=(1, 2)) / scale)))
    return dev


def _per_orientation(ctx: Context) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    return {
        str(rpy): {
            name: {src: cl.metrics(ctx, rpy, src, name) for src in cl.SOURCES}
            for name in cl.CONTROLLERS
        }
        for rpy in TEST_ORIENTATIONS_DEG
    }


def _worst(per: dict[str, Any], name: str, src: str, key: str) -> float:
    """The worst orientation's value: the least deep attenuation, the largest
    amplification and residual (all three: the largest)."""
    return max(per[o][name][src][key] for o in per)


def transmissibility(ctx: Context) -> Record:
    gate = ctx.gates["controllers.transmissibility"]
    per = _per_orientation(ctx)
    keys = ("max_attenuation", "amplification", "mode_residual")
    values = {
        src: {name: {k: _worst(per, name, src, k) for k in keys} for name in cl.CONTROLLERS}
        for src in cl.SOURCES
    }
    dev = _transmissibility_deviation(ctx)
    path, figure = ctx.figure_path("controllers_transmissibility.png")
    _figure(ctx, path)
    lo, hi = FEEDFORWARD_AMPLIFICATION_BAND_HZ
    an = values["analytic"]
    ff_res = an["feedforward"]["mode_residual"]
    rows = "; ".join(
        f"{name}: deepest {v['max_attenuation']:.1f} dB, {lo:g}-{hi:g} Hz "
        f"{v['amplification']:+.2f} dB, modes' residual {v['mode_residual']:.3g} of passive "
        f"(the feedforward's cut {ff_res / v['mode_residual']:.2f} times)"
        for name, v in an.items()
    )
    roll = rolloff(ctx)
    roll_text = "; ".join(
        f"{name} {v['worst_db']:.1f} dB{'' if v['ok'] else ' (short of it)'}"
        for name, v in roll["controllers"].items()
    )
    return finding_record(
        gate,
        values=values,
        figure=figure,
        detail="sigma_max(active) / sigma_max(passive) of the transmissibility "
        "(platform rotation per base motion), 0.1-1000 Hz, continuous controllers on the "
        "exact plant, worst of the four orientations (analytic): " + rows + ". The modes' "
        "residual is the largest sigma_max of the active transmissibility within (1/2, 2) "
        "times the passive fine-leg modes' band over the passive one's largest there. "
        f"Roll-off: each controller's largest gain from a measurement it reads to the "
        f"fine forces in 1-{roll['nyquist_hz'] / 1000:g} kHz below its largest in "
        f"100-1000 Hz (the discrete realization the engines step), against the paper's "
        f"low-pass's {roll['lowpass_db']:.1f} dB: " + roll_text,
        agreement=agreement_part(
            gate,
            {"pinocchio": dev},
            f"every controller's active transmissibility, analytic (Eq. 25 with the leg "
            f"sensors) against Pinocchio's linear model closed with the same controller: "
            f"largest 2-norm difference {dev:.1e} of sigma_max(G_P)",
        ),
        extra={"per_orientation": per, "goal": _transmissibility_goal(an, roll)},
    )


def _transmissibility_goal(an: dict[str, Any], roll: dict[str, Any]) -> dict[str, Any]:
    """Per controller, the goal's frequency-domain parts on the analytic values, and the
    roll-off above 1 kHz (:func:`rolloff`) against the paper's low-pass."""
    ff_res = an["feedforward"]["mode_residual"]
    return {
        name: {
            "amplification_ok": v["amplification"] <= GOAL_AMPLIFICATION_DB,
            "residual_cut_vs_feedforward": ff_res / v["mode_residual"],
            "residual_ok": ff_res / v["mode_residual"] >= GOAL_RESIDUAL_FACTOR,
            "rolloff_db": roll["controllers"][name]["blocks_db"],
            "rolloff_lowpass_db": roll["lowpass_db"],
            "rolloff_ok": roll["controllers"][name]["ok"],
        }
        for name, v in an.items()
    }


@memoized
def parseval(ctx: Context, rpy: Rpy) -> dict[str, dict[str, Array]]:
    """Per source, the predicted RMS per channel [rad] of the platform rotation over the
    engines' record window (:func:`psm.signals.jitter.predict_rms`), passive and with each
    controller, from the orientation's wrench spectrum moved from the bus's centre of mass
    to the base origin (as feedforward.rms_prediction)."""
    lp = cl.loops(ctx, rpy, "parseval")
    psd = runs.excitation(ctx, rpy).psd(lp.freq)
    t = cl.wrench_at_com(ctx.design)
    length = runs.record_length(ctx, "paper") * (1.0 - settle_fraction(ctx))

    def rms(c: cl.Closed) -> Array:
        g = jitter.output_psd(c.theta_w @ t, psd)
        return jitter.predict_rms(lp.freq, g, length).rms

    out: dict[str, dict[str, Array]] = {}
    for src in cl.SOURCES:
        out[src] = {"passive": rms(lp.passive[src])}
        for name in cl.CONTROLLERS:
            out[src][name] = rms(lp.active[src][name])
    return out


def rejection(ctx: Context, rpy: Rpy) -> dict[str, dict[str, Array]]:
    """Per source and controller, the RMS rejection per channel [%]."""
    p = parseval(ctx, rpy)
    return {
        src: {n: 100.0 * (1.0 - p[src][n] / p[src]["passive"]) for n in cl.CONTROLLERS}
        for src in cl.SOURCES
    }


def rms_rejection(ctx: Context) -> Record:
    gate = ctx.gates["controllers.rms_rejection_pct"]
    orients = pybullet_orientations(ctx)
    rej = {rpy: rejection(ctx, rpy) for rpy in orients}
    values = {
        src: {name: min(float(rej[o][src][name].min()) for o in orients) for name in cl.CONTROLLERS}
        for src in cl.SOURCES
    }
    dev = max(
        float(np.max(np.abs(rej[o]["analytic"][n] - rej[o]["pinocchio"][n])))
        for o in orients
        for n in cl.CONTROLLERS
    )
    per = {
        str(o): {n: {s: rej[o][s][n].tolist() for s in cl.SOURCES} for n in cl.CONTROLLERS}
        for o in orients
    }
    goal = {n: values["analytic"][n] > GOAL_REJECTION_PCT for n in cl.CONTROLLERS}
    return finding_record(
        gate,
        values=values,
        detail="Table 2's RMS rejection 100 (1 - RMS_active / RMS_passive) of the platform "
        "rotation per channel, predicted by Parseval from each continuous loop (grid 1e-3 "
        f"to 5000 Hz) and the seeded wrench spectrum, over the engines' record window, "
        f"{len(orients)} orientation(s); the smallest channel (analytic): "
        + ", ".join(f"{n} {v:.2f} %" for n, v in values["analytic"].items())
        + f". Goal > {GOAL_REJECTION_PCT:g} % in every channel: "
        + ", ".join(f"{n} {'met' if ok else 'not met'}" for n, ok in goal.items()),
        agreement=agreement_part(
            gate,
            {"pinocchio": dev},
            f"the same prediction on Pinocchio's linear model closed with the same "
            f"controllers: largest difference {dev:.1e} percentage points",
        ),
        extra={"per_orientation": per, "goal": goal},
    )


def _compliance_sv(c: cl.Closed) -> Array:
    """``sigma_max`` of the payload's rotation relative to the base per payload torque."""
    return np.asarray(tr.singular_values(c.relative_theta)[:, 0])


def compliance(ctx: Context) -> Record:
    gate = ctx.gates["controllers.compliance"]
    per: dict[str, Any] = {}
    dev = 0.0
    for rpy in TEST_ORIENTATIONS_DEG:
        lp = cl.loops(ctx, rpy, "payload")
        lo, hi = cl.mode_band(ctx, rpy)
        m = (lp.freq >= lo) & (lp.freq <= hi)
        scale = _compliance_sv(lp.passive["analytic"])
        row: dict[str, Any] = {}
        for src in cl.SOURCES:
            loops = {"passive": lp.passive[src], **lp.active[src]}
            row[src] = {
                n: {
                    "lowest_hz": float(_compliance_sv(c)[0]),
                    "peak": float(_compliance_sv(c).max()),
                    "modes_peak": float(_compliance_sv(c)[m].max()),
                }
                for n, c in loops.items()
            }
        for n in cl.CONTROLLERS:
            a = lp.active["analytic"][n].relative_theta
            p = lp.active["pinocchio"][n].relative_theta
            dev = max(dev, float(np.max(np.linalg.norm(a - p, 2, axis=(1, 2)) / scale)))
        per[str(rpy)] = row
    keys = ("lowest_hz", "peak", "modes_peak")
    names = ("passive", *cl.CONTROLLERS)
    values = {
        src: {n: {k: max(per[o][src][n][k] for o in per) for k in keys} for n in names}
        for src in cl.SOURCES
    }
    f0 = float(cl.loops(ctx, TEST_ORIENTATIONS_DEG[0], "payload").freq[0])
    path, figure = ctx.figure_path("controllers_compliance.png")
    _compliance_figure(ctx, path)
    return finding_record(
        gate,
        values=values,
        figure=figure,
        detail="compliance of the payload: its rotation relative to the base per torque on "
        "it [rad/(N*m)], sigma_max, passive and with each continuous controller, largest "
        f"of the four orientations (analytic): at {f0:g} Hz, overall peak and peak in the "
        "fine-leg modes' band: "
        + "; ".join(
            f"{n} {v['lowest_hz']:.3g}, {v['peak']:.3g}, {v['modes_peak']:.3g}"
            for n, v in values["analytic"].items()
        )
        + ". Force feedback (IFF) trades static stiffness for damping: the leaky integrator "
        "softens each strut below omega_i + g, which raises the low-frequency compliance",
        agreement=agreement_part(
            gate,
            {"pinocchio": dev},
            f"the same loops on Pinocchio's linear model, the payload torque mapped to its "
            f"inputs by the analytic J_theta_f, J_theta_b: largest 2-norm difference {dev:.1e} "
            f"of the passive compliance's sigma_max",
        ),
        extra={"per_orientation": per},
    )


def _compliance_figure(ctx: Context, path: Any) -> None:
    panels = []
    for rpy in TEST_ORIENTATIONS_DEG[:2]:
        lp = cl.loops(ctx, rpy, "payload")
        panels.append(
            figures_controllers.Curves(
                title=f"payload compliance at {rpy} deg (rotation relative to the base)",
                ylabel="sigma_max [rad/(N*m)]",
                freq_hz=lp.freq,
                passive={s: _compliance_sv(lp.passive[s]) for s in cl.SOURCES},
                active={
                    n: {s: _compliance_sv(lp.active[s][n]) for s in cl.SOURCES}
                    for n in cl.CONTROLLERS
                },
            )
        )
    figures_controllers.curves(panels, path)


def _figure(ctx: Context, path: Any) -> None:
    rpy = TEST_ORIENTATIONS_DEG[0]
    lp = cl.loops(ctx, rpy, "plot")

    def sv(c: cl.Closed) -> Array:
        return np.asarray(tr.singular_values(c.transmissibility)[:, 0])

    panel = figures_controllers.Curves(
        title=f"sigma_max of the transmissibility at {rpy} deg, each controller",
        ylabel="sigma_max(G) [rad per m or rad]",
        freq_hz=lp.freq,
        passive={s: sv(lp.passive[s]) for s in cl.SOURCES},
        active={n: {s: sv(lp.active[s][n]) for s in cl.SOURCES} for n in cl.CONTROLLERS},
    )
    figures_controllers.curves([panel], path)
