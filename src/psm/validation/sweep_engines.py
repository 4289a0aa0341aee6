"""``psm sweep --engine-samples K``: the engines' time domain on the worst samples.

After the rows are computed, the worst sample of each metric of :data:`PICKS` (the
frequency-domain isolation specs of :mod:`psm.sweep.specs`, with the controller as flown)
is picked (:func:`pick`; a sample worst in two metrics is checked once, both named), at
most ``K`` samples. Each is rebuilt on the worker from the plan, the seed and its index
(:class:`SampleRef`: the two files' text and the plan, nothing larger), and its
time-domain isolation loop runs in every engine (:func:`psm.validation.
feedforward_mujoco.engines`: the Pinocchio simulator, PyBullet, MuJoCo when installed)
exactly as ``feedforward.rms_prediction``'s runs are made
(:func:`psm.validation.runs.run_with_controller` on a validation Context of the sample's
design: its URDF, its seeded support-wrench history of stream 10 at (0, 0, 0) deg, the
support module free, the record's first ``settle_fraction`` dropped), one task per
engine and run (passive, controlled), so they spread over the workers.

**The controller is the one flown** (:func:`flown_spec`): the Appendix A gains of the
*nominal* design (:func:`psm.sweep.metrics.flown_controller`), with the sample's loop
errors as the sweep's Parseval prediction has them, ``K' = F K S z^(-n)``: the gains
``F K_x S`` (every channel of the discrete controller has the same filters and
integrators, so this is the same linear map), ``n`` the extra samples of latency as
:class:`psm.control.wrappers.Delayed`. The filters are the sample's ``[control]``, which
the tolerances do not perturb (only ``control.loop_delay``, which the time-domain
isolation loop does not run: as ``feedforward.rms_prediction``, one step of latency).

**The prediction** (:func:`prediction`) is the sweep's own Parseval computation of the
row (:func:`psm.sweep.metrics.passive_rms` and :func:`~psm.sweep.metrics.active_rms` on
:func:`psm.sweep.metrics.parseval_grid` of the sample's exact plant), passive and active
RMS per channel with their spread over the RMS window, and the rejection it gives (the
row's ``flown.rejection_pct[i]``, recomputed). :func:`judge` holds it to each engine's
passive and active RMS per channel as ``feedforward.rms_prediction`` does: the largest
difference in standard deviations over the Bonferroni multiple ``k`` for a
``family_alpha`` chance over every comparison of the check (samples x engines x 2 x 3),
within the gate's tolerance (both from gates.toml). Its power is that gate's: the RMS of
a full record's 12 s window scatters by 25-35 % (measured on the reference's worst
sample: 29 % passive, 36 % active), so an RMS must be off by a factor ~2.5 to be caught;
a quick record's 3 s scatter by 60-75 %, and an RMS too low is not caught at all.

A sample whose geometry is refused, whose run raises or ends early, or whose RMS is not
finite gets that as its outcome (psm's own error text), never a crash of the sweep.
"""

from __future__ import annotations

import tempfile
import time
from collections import OrderedDict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from psm.control import feedforward as ff
from psm.design import Design
from psm.design.tolerances import Draw, Tolerances
from psm.errors import PsmError, ToleranceError
from psm.sweep import metrics as sm
from psm.validation import runs, sweep_run
from psm.validation.claims_transmissibility import sigmas
from psm.validation.gates import Gate
from psm.validation.scheduler import Ref, Scheduler, Task, TaskError
from psm.validation.sweep_run import SampleRef

#: The gate whose tolerance and ``family_alpha`` the check uses.
GATE = "feedforward.rms_prediction"

#: The metrics whose worst sample is checked, in this order: (column, "min" or "max":
#: which end is worst, the spec it stands for). The stability spec is not one: the
#: time-domain isolation loop runs without the loop delay (as feedforward.rms_prediction).
PICKS: tuple[tuple[str, str, str], ...] = (
    ("flown.max_attenuation_db", "min", "attenuation_50db"),
    ("flown.amplification_db", "max", "amplification_9db"),
    ("flown.min_rejection_pct", "min", "rejection_95pct"),
)

#: Default of ``--engine-samples``.
DEFAULT_SAMPLES = 3

#: The orientation [deg] of the runs (the sweep's metrics are at (0, 0, 0) deg).
RPY = (0.0, 0.0, 0.0)

RUNS = ("passive", "controlled")


@dataclass(frozen=True)
class Pick:
    """A sample to check, the metrics it was picked for (``metric`` -> its value) and its
    rank in each (1: the worst)."""

    index: int
    metrics: dict[str, float]
    ranks: dict[str, int]

    def why(self) -> str:
        """``"worst flown.x, 2nd worst flown.y"``."""
        return ", ".join(f"{_ordinal(self.ranks[m])}worst {m}" for m in self.metrics)


def _ordinal(rank: int) -> str:
    if rank == 1:
        return ""
    suffix = {2: "nd", 3: "rd"}.get(rank if rank < 20 else rank % 10, "th")
    return f"{rank}{suffix} "


def pick(rows: list[dict[str, Any]], k: int) -> list[Pick]:
    """At most ``k`` computed samples: the worst of each metric of :data:`PICKS` (in that
    order; ties: the lowest index), then while fewer than ``k`` distinct samples are
    picked the second worst of each, and so on. A sample picked for two metrics is
    checked once and named for both."""
    ok = [r for r in rows if r.get("status") == "ok"]
    ranked: dict[str, list[tuple[float, int]]] = {}
    for metric, end, _spec in PICKS:
        sign = 1.0 if end == "min" else -1.0
        vals = [(float(r[metric]), int(r["sample"])) for r in ok if np.isfinite(float(r[metric]))]
        ranked[metric] = sorted(vals, key=lambda v: (sign * v[0], v[1]))
    metrics: dict[int, dict[str, float]] = {}
    ranks: dict[int, dict[str, int]] = {}
    depth = max((len(v) for v in ranked.values()), default=0)
    for rank in range(depth):
        if rank > 0 and len(metrics) >= k:
            break
        for metric, order in ranked.items():
            if rank >= len(order):
                continue
            value, index = order[rank]
            if index not in metrics and len(metrics) >= k:
                continue
            if metric not in metrics.setdefault(index, {}):
                metrics[index][metric] = value
                ranks.setdefault(index, {})[metric] = rank + 1
    return [Pick(i, m, ranks[i]) for i, m in metrics.items()]


def sample_design(ref: SampleRef) -> tuple[Tolerances, Draw, Design]:
    """The sample's tolerances, draw and design, from the plan, seed and index."""
    tol, _ = sweep_run.prepared(ref.design_text, ref.tolerances_text, ref.source)
    u = sweep_run.plan_points(ref.plan, tol.dimension, [ref.index])[0]
    draw = tol.draw(u)
    return tol, draw, tol.design(draw)


def flown_spec(design: Design, draw: Draw, flown: sm.Flown) -> runs.ControllerSpec:
    """The flown controller of the sample (module docstring): the nominal design's
    Appendix A gains at :data:`RPY` with the sample's loop errors."""
    dt = design.disturbance.time_step
    errors = sm.LoopErrors.of(draw, dt)
    g = flown.gains[RPY]
    f, s = errors.force, errors.sensor
    source = f"{g.source} of the nominal design, the sample's loop errors"
    gains = ff.Gains(acc=f @ g.acc @ s, vel=f @ g.vel @ s, dis=f @ g.dis @ s, source=source)
    return runs.ControllerSpec(gains, design.control, dt, False, delay_steps=draw.extra_latency)


#: This process's Contexts of checked samples, by the sample and the run's settings (a
#: worker keeps its URDF and Pinocchio models across a sample's tasks), the last few.
_CONTEXTS: OrderedDict[str, Any] = OrderedDict()
_KEEP = 4


def _context(ref: SampleRef, design: Design, quick: bool, gates: dict[str, Gate]) -> Any:
    from dask.base import tokenize

    from psm.validation.context import Context

    key = str(tokenize(ref, quick, gates))
    if key not in _CONTEXTS:
        out = Path(tempfile.mkdtemp(prefix="psm-sweep-engines-"))
        _CONTEXTS[key] = Context(design, out, quick=quick, verbose=False, gates=gates)
        while len(_CONTEXTS) > _KEEP:
            _CONTEXTS.popitem(last=False)[1].close()
    return _CONTEXTS[key]


def _failure(exc: BaseException) -> dict[str, Any]:
    return {"status": type(exc).__name__, "error": str(exc) or type(exc).__name__}


def engine_run(
    ref: SampleRef, engine: str, run: str, quick: bool, gates: dict[str, Gate]
) -> dict[str, Any]:
    """The task of one engine run of a checked sample: ``run`` ``passive`` or
    ``controlled`` (the flown controller) in ``engine``, its RMS per platform angle [rad]
    over the window and how it was made; a failure is its outcome (``status``, ``error``)."""
    c0 = time.process_time()
    out: dict[str, Any] = {"engine": engine, "run": run}
    try:
        from psm.validation.feedforward_loops import record_rms, record_window

        _tol, draw, design = sample_design(ref)
        ctx = _context(ref, design, quick, gates)
        if run == "passive":
            h = ctx.result(runs.passive(ctx, engine, RPY))
        else:
            _, flown = sweep_run.prepared(ref.design_text, ref.tolerances_text, ref.source)
            n = round(ctx.record_length / design.disturbance.time_step)
            h = runs.run_with_controller(ctx, engine, RPY, flown_spec(design, draw, flown), n,
                                         f"sweep sample {ref.index}, flown controller")  # fmt: skip
        rms = record_rms(ctx, h)
        win = record_window(ctx, h)
        out.update(
            integrator=h.integrator, dt=h.dt, latency_s=h.latency, samples=h.samples,
            record_s=h.duration, window_s=(win.stop - win.start) * h.dt,
            closure_error_m=h.closure_error, rms=[float(x) for x in rms],
        )  # fmt: skip
        if h.ended is not None:
            out.update(status="ended", error=f"{engine} run ended early: {h.ended}")
        elif not np.all(np.isfinite(rms)):
            out.update(status="diverged", error=f"{engine} run's RMS is not finite: {rms}")
        else:
            out.update(status="ok", error="")
    except Exception as exc:  # noqa: BLE001 - the sample's outcome, never a crash of the sweep
        out.update(_failure(exc))
    out["cpu_seconds"] = time.process_time() - c0
    return out


def prediction(ref: SampleRef, quick: bool, gates: dict[str, Gate]) -> dict[str, Any]:
    """The task of a checked sample's Parseval prediction (module docstring): passive and
    active RMS per platform angle [rad] and their spread [rad] over the RMS window of the
    engine runs, and the rejection [%]."""
    c0 = time.process_time()
    try:
        from psm.signals import jitter
        from psm.validation.feedforward_loops import settle_fraction

        _tol, draw, design = sample_design(ref)
        _, flown = sweep_run.prepared(ref.design_text, ref.tolerances_text, ref.source)
        ctx = _context(ref, design, quick, gates)
        duration = ctx.record_length * (1.0 - settle_fraction(ctx))
        plant = sm.exact_plant(design, RPY)
        passive = sm.passive_rms(plant, design)
        errors = sm.LoopErrors.of(draw, design.disturbance.time_step)
        p = jitter.predict_rms(passive.freq, jitter.output_psd(passive.theta0, passive.psd),
                               duration)  # fmt: skip
        a = sm.active_rms(flown.gains[RPY], errors, passive, duration)
        out: dict[str, Any] = {
            "status": "ok", "error": "", "window_s": duration, "grid_points": passive.freq.size,
            "passive": {"rms": p.rms.tolist(), "spread": p.spread().tolist()},
            "active": {"rms": a.rms.tolist(), "spread": a.spread().tolist()},
            "rejection_pct": (100.0 * (1.0 - a.rms / passive.rms)).tolist(),
        }  # fmt: skip
    except Exception as exc:  # noqa: BLE001 - the sample's outcome
        out = _failure(exc)
    out["cpu_seconds"] = time.process_time() - c0
    return out


def judge(
    pred: dict[str, Any],
    measured: dict[str, dict[str, dict[str, Any]]],
    k_sigma: float,
    tolerance: float,
) -> dict[str, Any]:
    """The verdict of one sample: for each engine (``measured[engine][run]``, the
    :func:`engine_run` results) and each of passive and active, each channel's
    ``|measured - predicted| / spread``; the largest over ``k_sigma`` must not exceed
    ``tolerance``. Each engine is judged on its own (``per_engine``: its value, or the
    error of a run that failed); the sample passes when every engine does, so a failed
    run or prediction fails it with its error, and the engines that ran still show
    their values."""
    if pred.get("status") != "ok":
        return {"passed": False, "value": None, "error": f"prediction: {pred.get('error')}",
                "per_engine": {}}  # fmt: skip
    z: dict[str, list[float]] = {}
    rejection: dict[str, list[float]] = {}
    per_engine: dict[str, dict[str, Any]] = {}
    errors = []
    for e, per in measured.items():
        failed = [f"{e} {r}: {m.get('error')}" for r, m in per.items() if m.get("status") != "ok"]
        if failed:
            errors += failed
            per_engine[e] = {"passed": False, "value": None, "error": "; ".join(failed)}
            continue
        zs = []
        for run, kind in (("passive", "passive"), ("controlled", "active")):
            m = np.asarray(per[run]["rms"], dtype=float)
            p = np.asarray(pred[kind]["rms"], dtype=float)
            sd = np.asarray(pred[kind]["spread"], dtype=float)
            zs.append(np.abs(m - p) / sd)
        z[e] = np.max(zs, axis=0).tolist()
        value_e = max(z[e]) / k_sigma
        per_engine[e] = {"passed": bool(value_e <= tolerance), "value": value_e, "error": ""}
        passive, active = (np.asarray(per[r]["rms"], dtype=float) for r in RUNS)
        rejection[e] = (100.0 * (1.0 - active / passive)).tolist()
    values = [v["value"] for v in per_engine.values() if v["value"] is not None]
    return {
        "passed": bool(per_engine) and all(v["passed"] for v in per_engine.values()),
        "value": max(values) if values else None,
        "error": "; ".join(errors),
        "per_engine": per_engine,
        "z_per_channel": z,
        "measured_rejection_pct": rejection,
    }


@dataclass
class Planned:
    """The tasks of one checked sample."""

    pick: Pick
    ref: SampleRef
    prediction: Ref
    runs: dict[str, dict[str, Ref]]


def submit(
    sched: Scheduler,
    picks: list[Pick],
    ref_of: Any,
    engines: tuple[str, ...],
    quick: bool,
    gates: dict[str, Gate],
) -> list[Planned]:
    """Submit the tasks of every picked sample (``ref_of(index)``: its
    :class:`SampleRef`): its prediction and each engine's two runs."""
    out = []
    for p in picks:
        ref = ref_of(p.index)
        pred = sched.submit(Task("analytic", prediction, (ref, quick, gates),
                                 label=f"sweep sample {p.index}: Parseval prediction"))  # fmt: skip
        rs = {e: {r: sched.submit(Task(e, engine_run, (ref, e, r, quick, gates),
                                       label=f"sweep sample {p.index}: {e} {r} run"))
                  for r in RUNS} for e in engines}  # fmt: skip
        out.append(Planned(p, ref, pred, rs))
    return out


def _value(sched: Scheduler, ref: Ref) -> dict[str, Any]:
    (v,) = sched.values([ref])
    if isinstance(v, TaskError):  # a lost task (a worker that died): still the outcome
        return {"status": type(v.error).__name__, "error": str(v.error), "cpu_seconds": None}
    return dict(v)


def collect(
    sched: Scheduler, planned: list[Planned], gates: dict[str, Gate], quick: bool
) -> dict[str, Any]:
    """The check's record (sweep.json's ``engine_check``): per sample which metrics picked
    it, the engines, how the runs were made, predicted and measured per channel, the
    verdict; and the gate it was held to."""
    gate = gates[GATE]
    alpha = gate.param("family_alpha")
    if gate.tolerance is None:
        raise PsmError(f"gate {GATE}: gates.toml has no tolerance")
    tolerance = float(gate.tolerance)
    engines = sorted({e for p in planned for e in p.runs})
    n = max(1, len(planned) * len(engines) * 2 * 3)
    k = sigmas(n, alpha)
    samples = []
    for p in planned:
        pred = _value(sched, p.prediction)
        measured = {e: {r: _value(sched, ref) for r, ref in per.items()}
                    for e, per in p.runs.items()}  # fmt: skip
        verdict = judge(pred, measured, k, tolerance)
        cpu = [pred.get("cpu_seconds")] + [m.get("cpu_seconds") for per in measured.values()
                                           for m in per.values()]  # fmt: skip
        samples.append({
            "sample": p.pick.index,
            "picked_by": p.pick.metrics,
            "rank": p.pick.ranks,
            "why": p.pick.why(),
            "engines": list(p.runs),
            "prediction": pred,
            "measured": measured,
            **verdict,
            "checks": f"engines {'+'.join(p.runs)} ({p.pick.why()}): "
            f"{'pass' if verdict['passed'] else 'FAIL'}",
            "cpu_seconds": float(sum(c for c in cpu if c is not None)),
        })  # fmt: skip
    return {
        "gate": GATE,
        "tolerance": gate.tolerance,
        "family_alpha": alpha,
        "comparisons": n,
        "k_sigma": k,
        "record": "quick" if quick else "full",
        "orientation_deg": list(RPY),
        "controller": "as flown: the nominal design's Appendix A gains with the sample's loop "
        "errors (F K S, extra latency), the sample's discrete filters",
        "picks": [m for m, _e, _s in PICKS],
        "samples": samples,
        # nothing checked (no sample of the sweep was computed) is not a pass
        "passed": bool(samples) and all(s["passed"] for s in samples),
        "note": "" if samples else "no sample of the sweep was computed: nothing to check",
    }


@dataclass(frozen=True)
class EngineCheck:
    """The check as :func:`psm.validation.sweep_run.run_sweep` runs it on its own graph,
    after the rows: ``samples`` (``--engine-samples``) at most, the quick record length
    or the full one, the gates read on the client."""

    samples: int = DEFAULT_SAMPLES
    quick: bool = False
    gates: dict[str, Gate] | None = None

    def check(self) -> None:
        """Refuse a negative or fractional ``--engine-samples``."""
        if isinstance(self.samples, bool) or self.samples < 0 or self.samples != int(self.samples):
            raise ToleranceError("--engine-samples", self.samples, "must be a whole number >= 0")

    def __call__(
        self, sched: Scheduler, rows: list[dict[str, Any]], ref_of: Any
    ) -> dict[str, Any] | None:
        self.check()
        if self.samples == 0:
            return None
        from psm.validation.feedforward_mujoco import engines
        from psm.validation.gates import load_gates

        gates = load_gates() if self.gates is None else self.gates
        planned = submit(sched, pick(rows, self.samples), ref_of, engines(), self.quick, gates)
        return collect(sched, planned, gates, self.quick)
