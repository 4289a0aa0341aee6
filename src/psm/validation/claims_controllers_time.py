"""Claim ``controllers.time_domain``: the shipped leg controllers (IFF, DVF, the
feedforward for the IFF-damped strut with IFF; :mod:`psm.validation.controller_loops`)
in every engine's time domain, Table 2's test as ``feedforward.rms_prediction`` runs it
for the paper's feedforward.

Per orientation (one in a quick run, the four in a full one) each engine (the Pinocchio
simulator, PyBullet, MuJoCo when installed) runs the orientation's seeded support-wrench
history over the full record (:func:`psm.validation.runs.record_length`) with the
controller's discrete realization as its callback (:func:`psm.validation.runs.
leg_controller_spec`: the design the frequency-domain claims close continuously, at the
design's step, the force held over the step, no further latency). The RMS of each
platform angle over the record's window and the rejection against the same engine's
passive run (the feedforward claims' runs, the same Needs) are compared with the Parseval
prediction of the same discrete loop: the controller's realization around the exact
plant with the leg sensors, stepped as the engines step it (:func:`psm.control.loop.
discrete_loop`: semi-implicit Euler, the held force, the base acceleration over the
previous step, the fine displacement and rate sampled; its exact z-domain response) and
the wrench spectrum (:func:`psm.signals.jitter.predict_rms`), with the statistical
spread of the finite record. The paper's feedforward (``feedforward.rms_prediction``'s
runs and prediction) is drawn beside in the figure, not judged again.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.control import loop as lp
from psm.model.sensors import sensed_realization
from psm.signals import jitter
from psm.signals.timedomain import TimeHistory
from psm.validation import claims_feedforward_time as fft
from psm.validation import controller_loops as cl
from psm.validation import feedforward_mujoco as fmj
from psm.validation import figures_controllers, runs, three_way
from psm.validation.claims_time import softness
from psm.validation.claims_transmissibility import pybullet_orientations, sigmas
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case
from psm.validation.feedforward_loops import parseval_grid, record_rms, settle_fraction
from psm.validation.gates import Record, agreement_record
from psm.validation.work import Need, memoized

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]
Rpy = tuple[float, float, float]

ID = "controllers.time_domain"
#: The controllers judged here: the kinds of :data:`psm.validation.runs.LEG_CONTROLLERS`.
KINDS = tuple(runs.LEG_CONTROLLERS)


def needs(ctx: Context) -> list[Need]:
    """Per orientation and engine: the passive run and the paper feedforward's (the
    feedforward claims' Needs, the same keys: made once) and each leg controller's."""
    out: list[Need] = []
    for rpy in pybullet_orientations(ctx):
        for e in fmj.engines():
            out += [runs.passive(ctx, e, rpy), runs.controlled(ctx, e, rpy, "paper")]
            out += [runs.controlled(ctx, e, rpy, k) for k in KINDS]
    return out


def discrete_loop(ctx: Context, rpy: Rpy, kind: str, freq_hz: Array | None = None) -> CArray:
    """The platform rotation per support wrench at the base origin (n, 3, 6) of controller
    ``kind``'s loop exactly as the engines step it, linear, on ``freq_hz`` (default the
    Parseval grid, to the Nyquist frequency): :func:`psm.control.loop.discrete_loop` of
    the realization around the exact plant with the leg sensors
    (:func:`psm.model.sensors.sensed_realization`) stepped by semi-implicit Euler (the
    base acceleration of the previous step measured, the force held), its response
    ``C (z E - Phi)^-1 Gamma`` at ``z = e^(j w dt)`` (:func:`psm.control.loop.
    schur_response`; the sample's timing, a factor ``z``, leaves ``|H|`` as it is). Not
    the continuous plant with the sampled controller (:func:`sampled_loop`): for the
    feedforward for the damped strut, which cancels 99.8 % of the response, the plant's
    discretization (~w dt of the passive response) is 6 % of the active RMS."""
    f = parseval_grid() if freq_hz is None else freq_hz
    return stepped_response(ctx, rpy, runs.leg_controller_spec(ctx, rpy, kind).build(), f)


def stepped_response(ctx: Context, rpy: Rpy, ctrl: Any, freq_hz: Array) -> CArray:
    """:func:`discrete_loop` of any controller ``ctrl`` with a realization (e.g. one
    wrapped in :class:`psm.control.limits.Limited`, its coil lag in the realization)."""
    plant = sensed_realization(pose_case(ctx, ctx.design, rpy).exact)
    return lp.stepped_response(plant, ctrl, ctx.design.disturbance.time_step, freq_hz)


def wrench_psd(ctx: Context, rpy: Rpy, response: CArray, freq_hz: Array) -> Array:
    """One-sided spectrum (n, 3) [rad^2/Hz] of the platform rotation under the
    orientation's seeded wrench (its spectrum at the bus's centre of mass) through
    ``response`` (n, 3, 6), per wrench at the base origin."""
    psd = runs.excitation(ctx, rpy).psd(freq_hz)
    return jitter.output_psd(response @ cl.wrench_at_com(ctx.design), psd)


def window_length(ctx: Context, kind: str) -> float:
    """The length [s] of the window the engines' RMS of controller ``kind`` is taken over."""
    return runs.record_length(ctx, kind) * (1.0 - settle_fraction(ctx))


def sampled_loop(ctx: Context, rpy: Rpy, kind: str, freq_hz: Array) -> cl.Closed:
    """The continuous plant closed with the sampled controller
    (:func:`psm.control.loop.sampled_leg_response`, the held force, the fine displacement
    and rate sampled) in the algebra of :func:`psm.validation.controller_loops.close`
    (``K_u = 0``: the realization forms its force sensor from its own previous force):
    the feedforward claims' way (:func:`psm.control.loop.sampled_response`), which
    :func:`discrete_loop` replaces here (tests compare the two)."""
    ctrl = runs.leg_controller_spec(ctx, rpy, kind).build()
    p = cl.plant_from(sensed_realization(pose_case(ctx, ctx.design, rpy).exact), freq_hz)
    return cl.close(p, cl.sampled_gains(ctrl, freq_hz))


@memoized
def predictions(ctx: Context, rpy: Rpy) -> dict[str, jitter.RmsPrediction]:
    """Per controller kind the Parseval prediction of the RMS per channel over the
    engines' record window, and the passive one (``feedforward.rms_prediction``'s)."""
    f = parseval_grid()
    out = {"passive": fft.predictions(ctx)["passive"][rpy]}
    for kind in KINDS:
        g = wrench_psd(ctx, rpy, discrete_loop(ctx, rpy, kind, f), f)
        out[kind] = jitter.predict_rms(f, g, window_length(ctx, kind))
    return out


def measured(ctx: Context, rpy: Rpy, engine: str, kind: str) -> Array | str:
    """The RMS per channel [rad] of ``engine``'s run with controller ``kind`` over the
    record's window, or the engine's text when it stopped the run."""
    h = ctx.result(runs.controlled(ctx, engine, rpy, kind))
    if isinstance(h, runs.FailedRun):
        return f"{h.engine}, {h.label}: {h.error}"
    if not isinstance(h, TimeHistory):  # a run task returns one or the other
        raise TypeError(f"{engine} run {kind!r}: {type(h).__name__}, not a TimeHistory")
    return record_rms(ctx, h)


def _rejection(active: Array, passive: Array) -> Array:
    return np.asarray(100.0 * (1.0 - active / passive))


def time_domain(ctx: Context) -> Record:
    gate = ctx.gates[ID]
    alpha = gate.param("family_alpha")
    engines = fmj.engines()
    orients = pybullet_orientations(ctx)
    n = len(engines) * len(KINDS) * 3 * len(orients)
    k = sigmas(n, alpha)
    z = dict.fromkeys(engines, 0.0)
    failures: list[str] = []
    table: dict[str, Any] = {}
    measured_all: dict[str, dict[Rpy, dict[str, Array]]] = {kind: {} for kind in KINDS}
    for rpy in orients:
        pred = predictions(ctx, rpy)
        passive = {e: record_rms(ctx, runs.passive_run(ctx, e, rpy)) for e in engines}
        row: dict[str, Any] = {}
        for kind in KINDS:
            p = pred[kind]
            entry: dict[str, Any] = {
                "predicted": {
                    "rms": p.rms.tolist(),
                    "spread": p.relative_spread.tolist(),
                    "rejection": _rejection(p.rms, pred["passive"].rms).tolist(),
                }
            }
            measured_all[kind][rpy] = {}
            for e in engines:
                m = measured(ctx, rpy, e, kind)
                if isinstance(m, str):
                    failures.append(m)
                    z[e] = float("inf")
                    entry[e] = {"error": m}
                    continue
                measured_all[kind][rpy][e] = m
                ze = np.abs(m - p.rms) / p.spread()
                z[e] = max(z[e], float(ze.max()))
                entry[e] = {
                    "rms": m.tolist(),
                    "rejection": _rejection(m, passive[e]).tolist(),
                    "z": ze.tolist(),
                }
            row[runs.LEG_CONTROLLERS[kind]] = entry
        table[str(rpy)] = row
    three = _three_way(ctx, measured_all, engines)
    path, figure = ctx.figure_path("controllers_time_domain.png")
    _figure(ctx, orients, engines, path)
    worst = max(z.values())
    return agreement_record(
        gate,
        values={"analytic": None, **{e: z[e] / k for e in engines},
                **({} if "mujoco" in engines else {"mujoco": None})},
        reference="analytic",
        deviation=worst / k,
        figure=figure,
        detail=_detail(ctx, table, z, k, n, orients, failures, three),
        extra={"k_sigma": k, "z": z, "orientations": [str(o) for o in orients],
               "record_s": runs.record_length(ctx, KINDS[0]),
               "dt_s": ctx.design.disturbance.time_step, "integrator": "semi-implicit Euler",
               "per_orientation": table, "failures": failures, "three_way": three},
    )  # fmt: skip


def _three_way(
    ctx: Context, m: dict[str, dict[Rpy, dict[str, Array]]], engines: tuple[str, ...]
) -> dict[str, Any] | None:
    """The three engines' RMS per controller pairwise (largest relative difference over
    channels and orientations) and the odd one out above the floor: MuJoCo's soft
    closures leave ``S = 1 - d`` of its reduced dynamics unrealized, which the
    controller's cancellation turns into up to ``S (2 RMS_passive + RMS_active) /
    RMS_active`` of the active RMS (:mod:`psm.validation.feedforward_mujoco`); None
    without MuJoCo."""
    if "mujoco" not in engines:
        return None
    out: dict[str, Any] = {}
    for kind, per in m.items():
        rows = [v for v in per.values() if set(v) == set(engines)]
        if not rows:
            continue
        floor = 0.0
        for rpy, v in per.items():
            ratio = record_rms(ctx, runs.passive_run(ctx, "pinocchio", rpy)) / v["pinocchio"]
            floor = max(floor, softness() * float(np.max(2.0 * ratio + 1.0)))

        def dist(a: Any, b: Any) -> float:
            return max(float(np.max(np.abs(x - y) / np.abs(y))) for x, y in zip(a, b, strict=True))

        values = {e: [r[e] for r in rows] for e in engines}
        out[runs.LEG_CONTROLLERS[kind]] = {**three_way.summary(values, floor, dist),
                                           "floor": floor}  # fmt: skip
    return out


def _detail(
    ctx: Context,
    table: dict[str, Any],
    z: dict[str, float],
    k: float,
    n: int,
    orients: tuple[Rpy, ...],
    failures: list[str],
    three: dict[str, Any] | None,
) -> str:
    o0 = str(orients[0])
    parts = []
    for name, entry in table[o0].items():
        pred = ", ".join(f"{x:.2f}" for x in entry["predicted"]["rejection"])
        eng = "; ".join(
            f"{e} " + ", ".join(f"{x:.2f}" for x in v["rejection"])
            for e, v in entry.items()
            if e != "predicted" and "rejection" in v
        )
        parts.append(f"{name}: predicted {pred} %, {eng} %")
    dt = ctx.design.disturbance.time_step
    record = runs.record_length(ctx, KINDS[0])
    text = (
        "each shipped leg controller's discrete realization as the engines' callback "
        f"(semi-implicit Euler at {dt:g} s, the force held over the step, the base "
        f"acceleration over the previous step, no further latency), {record:g} s records "
        f"from rest, the RMS of each platform angle over the last "
        f"{1 - settle_fraction(ctx):.0%}, {len(orients)} orientation(s)"
        + (" (a quick run: the first only)" if ctx.quick else "")
        + ", against Parseval on the same discrete loop (the exact plant with the leg "
        "sensors) and the wrench spectrum: largest difference "
        + ", ".join(f"{e} {v:.2f}" for e, v in z.items())
        + f" standard deviations of the record (bound {k:.2f}: a "
        f"{ctx.gates[ID].param('family_alpha'):g} chance over {n} comparisons). Table 2's "
        f"rejection per channel at {o0} deg: " + "; ".join(parts)
    )
    if failures:
        text += ". Runs the engines stopped: " + " | ".join(failures)
    if three is None:
        text += ". " + three_way.NOT_INSTALLED
    else:
        text += ". " + "; ".join(
            f"{name}: " + three_way.describe(v, "relative") for name, v in three.items()
        )
    return text


def _figure(ctx: Context, orients: tuple[Rpy, ...], engines: tuple[str, ...], path: Any) -> None:
    """Per controller (the paper's feedforward beside) the measured RMS per channel per
    engine and the Parseval prediction with its spread, passive and active."""
    panels: list[figures_controllers.RmsPanel] = []
    ff_pred = fft.predictions(ctx)
    for rpy in orients:
        pred = predictions(ctx, rpy)
        passive = {e: record_rms(ctx, runs.passive_run(ctx, e, rpy)) for e in engines}
        kinds = (("paper", "the paper's feedforward"),
                 *((kk, runs.LEG_CONTROLLERS[kk]) for kk in KINDS))  # fmt: skip
        for kind, name in kinds:
            p = ff_pred["active"][rpy] if kind == "paper" else pred[kind]
            act = {}
            for e in engines:
                m = (
                    record_rms(ctx, runs.controlled_run(ctx, e, rpy, "paper"))
                    if kind == "paper"
                    else measured(ctx, rpy, e, kind)
                )
                if not isinstance(m, str):
                    act[e] = m
            panels.append(
                figures_controllers.RmsPanel(
                    title=f"{name} at {rpy} deg",
                    passive=passive,
                    active=act,
                    predicted_passive=(pred["passive"].rms, pred["passive"].spread()),
                    predicted_active=(p.rms, p.spread()),
                )
            )
    figures_controllers.rms_panels(panels, path)
