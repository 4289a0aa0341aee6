"""The engines' controlled runs with the loop's real limits (``[control.limits]`` of the
design, :class:`psm.design.schema.Limits`), each a :class:`~psm.validation.work.Need` of
the validation's graph, for the claim ``controllers.limits``.

A limited run is the controlled run of :func:`psm.validation.runs.controlled` (the
orientation's seeded support wrench over the full record, the same engines) with the
controller wrapped in :class:`psm.control.limits.Limited`: seeded sensor noise on what it
reads (:func:`psm.control.limits.sensor_noise` of the case's fine-leg stiffness), the
coils' first-order lag and their force limit, the saturated steps counted. The noise's
stream is ``default_rng([seed, 10 + i, NOISE_TAG])``: the design's disturbance seed and
the orientation's stream (``i`` its index in the paper's test orientations, the stream of
its wrench, :func:`psm.validation.runs.excitation`), so the run's identity (design,
orientation) names it, never the order of the runs; every controller and every engine at
one orientation reads the same noise stream (as they read the same wrench), drawn per
channel it reads. The Need's key holds the design's content (its limits among it,
:class:`psm.validation.work.RunConfig`) and the controller's kind.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

from psm.control.limits import sensor_noise
from psm.errors import PsmError
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.signals.timedomain import TimeHistory
from psm.validation import runs
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case
from psm.validation.work import Need

Rpy = tuple[float, float, float]

#: The controllers run with the limits: the paper's feedforward and the shipped leg
#: controllers of controllers.time_domain (:data:`psm.validation.runs.LEG_CONTROLLERS`).
KINDS = ("paper", *runs.LEG_CONTROLLERS)
#: Orientations of a full run (the first of the paper's four; a quick run has the first
#: too): one costs ~150 s CPU (15 limited runs, 121 s, and the claim's predictions, 30 s;
#: README); the four would be ~600 s.
FULL_ORIENTATIONS = 1


def orientations(ctx: Context) -> tuple[Rpy, ...]:
    """The orientations of the limited runs: the first in a quick run, the first
    :data:`FULL_ORIENTATIONS` in a full one."""
    return TEST_ORIENTATIONS_DEG[: 1 if ctx.quick else FULL_ORIENTATIONS]


def record_length(ctx: Context) -> float:
    """Length [s] of a limited run: the quick run's record (its whole record in a quick
    run, :data:`psm.validation.runs.VARIANT_FRACTION` of it in a full one), the cost's
    bound (README)."""
    return ctx.record_length if ctx.quick else ctx.record_length * runs.VARIANT_FRACTION


@dataclass(frozen=True)
class LimitedRun:
    """An engine's run with the limits: its record, the steps it ran and the steps with a
    clipped fine force (:attr:`psm.control.limits.Limited.saturated_steps`), and the noise
    stream's ``(seed, stream)``."""

    history: TimeHistory
    steps: int
    saturated_steps: int
    seed: int
    stream: int

    @property
    def saturated(self) -> bool:
        """Whether any step was clipped: the run is outside the linear prediction."""
        return self.saturated_steps > 0


def noise_stream(ctx: Context, rpy: Rpy) -> tuple[int, int]:
    """The noise's ``(seed, stream)`` of the orientation (module docstring)."""
    return int(ctx.design.disturbance.seed), 10 + TEST_ORIENTATIONS_DEG.index(rpy)


def limits(ctx: Context) -> Any:
    """The design's ``[control.limits]``, refused when it has none."""
    lim = ctx.design.control.limits
    if lim is None:
        raise PsmError(
            f"design {ctx.design.name!r} has no [control.limits]: controllers.limits has "
            "nothing to put in the loop"
        )
    return lim


def spec(ctx: Context, rpy: Rpy, kind: str, with_limits: bool = True) -> runs.ControllerSpec:
    """The controller ``kind`` (one of :data:`KINDS`) of the case as the controlled runs
    build it (:func:`psm.validation.runs.controller_spec`), with the design's limits and
    the noise of what it reads; ``with_limits=False``: as it is."""
    if kind not in KINDS:
        raise ValueError(f"controller {kind!r}: expected one of {KINDS}")
    base = runs.controller_spec(ctx, rpy, kind)
    if not with_limits:
        return base
    lim = limits(ctx)
    reads = base.build().reads
    dens = sensor_noise(lim, reads, pose_case(ctx, ctx.design, rpy).exact.k_f)
    seed, stream = noise_stream(ctx, rpy)
    return replace(base, limits=lim, noise=tuple(float(x) for x in dens), noise_seed=seed,
                   noise_stream=stream)  # fmt: skip


def _limited(ctx: Context, engine: str, rpy: Rpy, kind: str) -> LimitedRun | runs.FailedRun:
    w = runs.excitation(ctx, rpy)
    n = round(record_length(ctx) / w.dt)
    label = f"{n * w.dt:g} s at {rpy} deg, {runs.controller_label(ctx, kind)}, limited"
    try:  # a user's controller may refuse to be wrapped (not a Controller): its error
        s = spec(ctx, rpy, kind)
        ctrl = s.build()
        h = runs.run_with_controller(ctx, engine, rpy, s, n, label, ctrl)
    except PsmError as exc:
        return runs.FailedRun(engine, label, f"{type(exc).__name__}: {exc}")
    return LimitedRun(h, int(ctrl.steps), int(ctrl.saturated_steps), s.noise_seed,
                      s.noise_stream)  # fmt: skip


def limited(ctx: Context, engine: str, rpy: Rpy, kind: str) -> Need:
    """``engine``'s run of the orientation's wrench with controller ``kind`` (one of
    :data:`KINDS`) and the design's limits (module docstring)."""
    if engine not in runs.PASSIVE_ENGINES:
        raise ValueError(f"no limited run of {engine!r}")
    if kind not in KINDS:
        raise ValueError(f"controller {kind!r}: expected one of {KINDS}")
    return Need(
        engine, _limited, (engine, rpy, kind),
        f"{engine}: {record_length(ctx):g} s at {rpy} deg, "
        f"{runs.controller_label(ctx, kind)}, with the limits",
    )  # fmt: skip


def limited_run(ctx: Context, engine: str, rpy: Rpy, kind: str) -> LimitedRun | runs.FailedRun:
    """The result of :func:`limited`."""
    out = ctx.result(limited(ctx, engine, rpy, kind))
    if not isinstance(out, LimitedRun | runs.FailedRun):
        raise TypeError(f"{engine} limited run {kind!r}: {type(out).__name__}")
    return out
