"""Claim ``controllers.limits``: the controllers of ``controllers.time_domain`` and the
paper's feedforward in every engine's time domain with the loop's real limits (the
design's ``[control.limits]``: sensor noise, the coils' lag and force limit;
:mod:`psm.control.limits`), against the Parseval prediction that includes the noise.

Per orientation (:func:`psm.validation.limited_runs.orientations`: (0, 0, 0) deg in a
quick run and in a full one, whose four orientations would cost ~4x the ~150 s CPU of
one: 15 limited runs, 121 s, and the predictions, 30 s; README) each engine runs Table
2's seeded wrench over
:func:`psm.validation.limited_runs.record_length` with the controller wrapped in
:class:`~psm.control.limits.Limited` (:func:`psm.validation.limited_runs.limited`, the
noise seeded from the design's seed and the orientation's stream). The prediction per
channel: the wrench's spectrum through the discrete loop the engines step with the
coils' lag in the realization (:func:`psm.validation.claims_controllers_time.
stepped_response`, the time-domain claim's), plus the noise's spectrum through the same
loop (:func:`psm.control.noise.noise_psd`); the RMS over the record's window and its
spread from the summed spectrum (:func:`psm.signals.jitter.predict_rms`), the same
Bonferroni multiple of standard deviations as ``controllers.time_domain``.

Outside what the prediction covers, reported and not judged:

- a controller with no linear prediction (a user's controller without a realization, or
  one that refuses to be wrapped): its runs carry the error;
- a run with a saturated step (a clipped fine force: the loop is not linear there);
- a controller whose noise response is not stationary over the record: more than the
  gate's ``unresolved_share`` of the predicted mean square lies below ``1/T`` of the
  window ``T``, where a record of length ``T`` holds a trend, not a sample of the
  spectrum (the feedforward's double integration of the accelerometers' noise, flat
  down to its 1e-4 Hz high-pass: Parseval's stationary RMS would be its value after
  hours). For those the record gives the expected mean square of the record from rest
  (:func:`psm.control.noise.from_rest_mean_square`) and each engine's ratio to it.

The noise's share of the predicted mean square per channel (what the sensors cost each
controller) uses the stationary noise where it is resolved, its from-rest expectation
where not.

What the gate can see, on the reference design: the judged runs (IFF, DVF) hold almost no
noise (IFF's share ~1e-6, DVF's 0: no relative-velocity sensor is stated), so the
comparison there repeats ``controllers.time_domain``'s with the coils' lag; where the
noise matters (every controller with a feedforward, and the IFF with a force sensor 1e4
times noisier, whose noise then lies a third below ``1/T``) it drifts over a 4 s record
and is reported, not judged. The noise's path through each engine is checked
deterministically instead (tests/test_limits_claim.py: the same draws through the
linear noise loop). The engines' RMS of the judged runs is ~0.55 of the stationary
prediction (the records start from rest), inside the record's 73-77 % spread.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.control import noise as nz
from psm.errors import PsmError
from psm.model.sensors import sensed_realization
from psm.signals import jitter
from psm.signals.timedomain import TimeHistory
from psm.validation import claims_controllers_time as ctt
from psm.validation import feedforward_mujoco as fmj
from psm.validation import figures_controllers, runs
from psm.validation import limited_runs as lr
from psm.validation.claims_transmissibility import sigmas
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case
from psm.validation.feedforward_loops import parseval_grid, record_rms, settle_fraction
from psm.validation.gates import Record, agreement_record, not_judged_record
from psm.validation.work import Need, memoized

Array = NDArray[np.float64]
Rpy = tuple[float, float, float]

ID = "controllers.limits"
#: The controllers' names in the record.
NAMES = {"paper": "the paper's feedforward", **runs.LEG_CONTROLLERS}


def needs(ctx: Context) -> list[Need]:
    """Per orientation, engine and controller: the limited run and the run without the
    limits (the time-domain claims' Needs, the same keys: made once)."""
    out: list[Need] = []
    for rpy in lr.orientations(ctx):
        for e in fmj.engines():
            for kind in lr.KINDS:
                out += [lr.limited(ctx, e, rpy, kind), runs.controlled(ctx, e, rpy, kind)]
    return out


@dataclass(frozen=True)
class Prediction:
    """One controller's prediction over the limited runs' window, per channel: without
    the limits (the wrench through the ideal loop), and with them: the wrench through the
    lagged loop (``disturbance`` [rad^2]), the noise's stationary mean square
    (``noise_parseval``) and its expectation from rest (``noise_from_rest``) [rad^2],
    ``total`` (wrench plus stationary noise, with its spread) and the share of that mean
    square below ``1/T`` from the noise (``unresolved``)."""

    without: jitter.RmsPrediction
    total: jitter.RmsPrediction
    disturbance: Array
    noise_parseval: Array
    noise_from_rest: Array
    unresolved: Array
    unresolved_limit: float

    @property
    def resolved(self) -> bool:
        """Whether the window resolves the noise's spectrum (module docstring)."""
        return bool(np.all(self.unresolved <= self.unresolved_limit))

    @property
    def noise(self) -> Array:
        """The noise's mean square the record is expected to hold [rad^2]."""
        return self.noise_parseval if self.resolved else self.noise_from_rest

    @property
    def rms(self) -> Array:
        """The RMS with the limits expected [rad]: the judged prediction where resolved."""
        return np.asarray(np.sqrt(self.disturbance + self.noise))

    @property
    def noise_share(self) -> Array:
        """The noise's share of the expected mean square per channel [-]."""
        ms = self.disturbance + self.noise
        return np.asarray(np.divide(self.noise, ms, out=np.zeros(3), where=ms > 0))


def window(ctx: Context) -> tuple[int, int]:
    """The limited runs' samples and the first sample of the RMS window."""
    n = round(lr.record_length(ctx) / ctx.design.disturbance.time_step)
    return n, round(settle_fraction(ctx) * n)


@memoized
def predictions(ctx: Context, rpy: Rpy) -> dict[str, Prediction | str]:
    """Per controller kind its :class:`Prediction`, or why there is none (a user's
    controller without a realization)."""
    f = parseval_grid()
    n, k0 = window(ctx)
    length = (n - k0) * ctx.design.disturbance.time_step
    plant = sensed_realization(pose_case(ctx, ctx.design, rpy).exact)
    limit = ctx.gates[ID].param("unresolved_share")
    out: dict[str, Prediction | str] = {}
    for kind in lr.KINDS:
        try:  # a user's controller may have no realization, or refuse to be wrapped
            ideal = lr.spec(ctx, rpy, kind, with_limits=False).build()
            ctrl = lr.spec(ctx, rpy, kind).build()
            g0 = ctt.wrench_psd(ctx, rpy, ctt.stepped_response(ctx, rpy, ideal, f), f)
            g_w = ctt.wrench_psd(ctx, rpy, ctt.stepped_response(ctx, rpy, ctrl, f), f)
        except PsmError as exc:
            out[kind] = f"no linear prediction: {exc}"
            continue
        nl = nz.noise_loop(plant, ctrl, ctrl.density, ctrl.dt)
        g_n = nz.noise_psd(nl, f, schur=True)
        total = jitter.predict_rms(f, g_w + g_n, length)
        low = f < 1.0 / length
        ms = total.rms**2
        below = np.trapezoid(g_n[low], f[low], axis=0)
        out[kind] = Prediction(
            without=jitter.predict_rms(f, g0, length),
            total=total,
            disturbance=np.asarray(np.trapezoid(g_w, f, axis=0)),
            noise_parseval=np.asarray(np.trapezoid(g_n, f, axis=0)),
            noise_from_rest=nz.from_rest_mean_square(nl, n, k0),
            unresolved=np.asarray(np.divide(below, ms, out=np.zeros(3), where=ms > 0)),
            unresolved_limit=limit,
        )
    return out


@dataclass(frozen=True)
class Measured:
    """One engine's limited run of one controller: the RMS per channel with and without
    the limits over the same window [rad], the steps and the saturated ones; or the
    engine's text when it stopped the run (``error``)."""

    rms: Array | None
    without: Array | None
    steps: int = 0
    saturated_steps: int = 0
    error: str | None = None


def measured(ctx: Context, rpy: Rpy, engine: str, kind: str) -> Measured:
    r = lr.limited_run(ctx, engine, rpy, kind)
    if isinstance(r, runs.FailedRun):
        return Measured(None, None, error=f"{r.engine}, {r.label}: {r.error}")
    plain = ctx.result(runs.controlled(ctx, engine, rpy, kind))
    without = record_rms(ctx, plain, r.history.samples) if isinstance(plain, TimeHistory) else None
    return Measured(record_rms(ctx, r.history), without, r.steps, r.saturated_steps)


def _entry(p: Prediction | str) -> dict[str, Any]:
    if isinstance(p, str):
        return {"predicted": {"error": p}}
    return {
        "predicted": {
            "rms_without": p.without.rms.tolist(),
            "rms": p.rms.tolist(),
            "spread": p.total.relative_spread.tolist(),
            "noise_rms": np.sqrt(p.noise).tolist(),
            "noise_share": p.noise_share.tolist(),
            "noise_parseval_rms": np.sqrt(p.noise_parseval).tolist(),
            "noise_from_rest_rms": np.sqrt(p.noise_from_rest).tolist(),
            "unresolved_share": p.unresolved.tolist(),
            "resolved": p.resolved,
        }
    }


def limits_claim(ctx: Context) -> Record:
    gate = ctx.gates[ID]
    engines = fmj.engines()
    orients = lr.orientations(ctx)
    judged: list[tuple[str, Array, Prediction]] = []
    outside: list[str] = []
    failures: list[str] = []
    failed: set[str] = set()
    table: dict[str, Any] = {}
    for rpy in orients:
        pred = predictions(ctx, rpy)
        row: dict[str, Any] = {}
        for kind in lr.KINDS:
            p = pred[kind]
            entry = _entry(p)
            for e in engines:
                m = measured(ctx, rpy, e, kind)
                if m.error is not None or m.rms is None:
                    failures.append(m.error or f"{e} {kind}: no record")
                    failed.add(e)
                    entry[e] = {"error": m.error}
                    continue
                v: dict[str, Any] = {
                    "rms": m.rms.tolist(),
                    "rms_without": None if m.without is None else m.without.tolist(),
                    "steps": m.steps,
                    "saturated_steps": m.saturated_steps,
                }
                where = f"{e}, {NAMES[kind]} at {rpy} deg"
                if isinstance(p, str):
                    v["judged"] = f"not judged: {p}"
                    outside.append(f"{where}: {p}")
                elif m.saturated_steps:
                    v["judged"] = (
                        f"not judged: {m.saturated_steps} of {m.steps} steps saturated, "
                        "outside the linear prediction"
                    )
                    outside.append(f"{where}: {m.saturated_steps} saturated steps")
                elif not p.resolved:
                    v["judged"] = "not judged: the noise drifts over the record"
                    v["ratio_to_from_rest"] = (m.rms / p.rms).tolist()
                    outside.append(f"{where}: the noise drifts")
                else:
                    judged.append((e, m.rms, p))
                    v["z"] = (np.abs(m.rms - p.total.rms) / p.total.spread()).tolist()
                    v["judged"] = "judged"
                entry[e] = v
            row[NAMES[kind]] = entry
        table[str(rpy)] = row
    path, figure = ctx.figure_path("controllers_limits.png")
    _figure(ctx, orients, engines, path)
    n = 3 * len(judged)
    k = sigmas(n, gate.param("family_alpha"))
    z: dict[str, float | None] = dict.fromkeys(engines)
    for e, rms, pr in judged:
        dev = float(np.max(np.abs(rms - pr.total.rms) / pr.total.spread()))
        prev = z[e]
        z[e] = dev if prev is None else max(dev, prev)
    for e in failed:
        z[e] = float("inf")
    extra = {"k_sigma": k, "z": z, "orientations": [str(o) for o in orients],
             "record_s": lr.record_length(ctx), "dt_s": ctx.design.disturbance.time_step,
             "integrator": "semi-implicit Euler", "comparisons": n,
             "per_orientation": table, "outside": outside, "failures": failures}  # fmt: skip
    detail = _detail(ctx, table, z, k, n, orients, outside, failures)
    values = {"analytic": None, **{e: None if (ze := z[e]) is None else ze / k for e in engines},
              **({} if "mujoco" in engines else {"mujoco": None})}  # fmt: skip
    if not judged and not failures:
        return not_judged_record(gate, values=values, detail=detail, figure=figure,
                                 extra=extra)  # fmt: skip
    return agreement_record(gate, values=values, reference="analytic",
                            deviation=max(x for x in z.values() if x is not None) / k,
                            figure=figure, detail=detail,
                            extra=extra)  # fmt: skip


def _fmt(x: Any, f: str = ".2e") -> str:
    return ", ".join(format(v, f) for v in x)


def _detail(
    ctx: Context,
    table: dict[str, Any],
    z: dict[str, float | None],
    k: float,
    n: int,
    orients: tuple[Rpy, ...],
    outside: list[str],
    failures: list[str],
) -> str:
    o0 = str(orients[0])
    lim = lr.limits(ctx)
    parts = []
    for name, entry in table[o0].items():
        p = entry["predicted"]
        if "error" in p:
            parts.append(f"{name}: {p['error']}")
            continue
        eng = "; ".join(f"{e} {_fmt(v['rms'])} ({v['saturated_steps']} saturated)"
                        for e, v in entry.items() if e != "predicted" and "rms" in v)  # fmt: skip
        parts.append(
            f"{name}: noise share {_fmt(100 * np.asarray(p['noise_share']), '.3g')} %, "
            f"predicted {_fmt(p['rms_without'])} rad without the limits, {_fmt(p['rms'])} "
            f"with{'' if p['resolved'] else ' (the noise from rest: it drifts)'}; {eng}"
        )
    text = (
        f"each controller wrapped in the design's limits (accelerometers "
        f"{lim.accelerometer_noise:.3g} m/s^2/sqrt(Hz), {lim.angular_acceleration_noise:.3g}"
        f" rad/s^2/sqrt(Hz), force sensor {lim.force_sensor_noise:.3g} N/sqrt(Hz), coils "
        f"{lim.coil_bandwidth:g} Hz, {lim.force_limit:g} N), the noise seeded from the "
        "design's seed and the orientation's stream, as each engine's callback "
        f"(semi-implicit Euler at {ctx.design.disturbance.time_step:g} s), "
        f"{lr.record_length(ctx):g} s records from rest, the RMS of each platform angle "
        f"over the last {1 - settle_fraction(ctx):.0%}, {len(orients)} orientation(s), "
        "against Parseval on the lagged discrete loop with the noise's spectrum: largest "
        "difference "
        + ", ".join(f"{e} {'none judged' if v is None else f'{v:.2f}'}" for e, v in z.items())
        + f" standard deviations of the record over {n} judged comparisons (bound "
        f"{k:.2f}). At {o0} deg: " + " | ".join(parts)
    )
    if outside:
        text += ". Not judged (outside the linear, stationary prediction): " + "; ".join(outside)
    if failures:
        text += ". Runs the engines stopped: " + " | ".join(failures)
    return text


def _figure(ctx: Context, orients: tuple[Rpy, ...], engines: tuple[str, ...], path: Any) -> None:
    """Per controller the measured RMS per channel per engine without and with the limits
    and the predictions (+-1 sd; the noise's from-rest expectation, no spread, where it
    drifts)."""
    panels: list[figures_controllers.RmsPanel] = []
    for rpy in orients:
        pred = predictions(ctx, rpy)
        for kind in lr.KINDS:
            p = pred[kind]
            ms = {e: measured(ctx, rpy, e, kind) for e in engines}
            with_ = {e: m.rms for e, m in ms.items() if m.rms is not None}
            without = {e: m.without for e, m in ms.items() if m.without is not None}
            sat = sum(m.saturated_steps for m in ms.values())
            nan = np.full(3, np.nan)
            if isinstance(p, str):
                pw, pl = (nan, nan), (nan, nan)
            else:
                pw = (p.without.rms, p.without.spread())
                pl = (p.rms, p.total.spread() if p.resolved else np.zeros(3))
            note = "" if isinstance(p, str) or p.resolved else " (noise drifts: from rest)"
            panels.append(
                figures_controllers.RmsPanel(
                    title=f"{NAMES[kind]} at {rpy} deg{note}"
                    + (f", {sat} saturated steps" if sat else ""),
                    passive=without,
                    active=with_,
                    predicted_passive=pw,
                    predicted_active=pl,
                    labels=("without limits", "with limits"),
                )
            )
    figures_controllers.rms_panels(panels, path)
