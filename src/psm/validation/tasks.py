"""The tasks of a validation graph, on the worker's side: :func:`need_task` runs a
:class:`~psm.validation.work.Need`, :func:`claim_task` a claim, each on this process's own
:class:`~psm.validation.context.Context` for the run's configuration (built once per
process and content, so a worker keeps its models and linearizations warm across tasks),
with the results of the task's dependencies delivered. A claim's figures are written into
a folder of the worker's and returned as bytes, so a worker on another machine needs
nothing but psm installed.
"""

from __future__ import annotations

import hashlib
import pickle
import tempfile
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from psm.validation.context import Context
from psm.validation.gates import Record, error_record
from psm.validation.work import Need, RunConfig

#: The Context of each configuration this process has worked for (by content), with its
#: memoized results: a worker keeps its models and linearizations warm across tasks.
_CONTEXTS: dict[str, Context] = {}
#: CPU seconds this process spent building its Contexts (timings.json, per worker).
CONTEXT_CPU: list[float] = []


def worker_context(config: RunConfig) -> Context:
    """This process's Context for ``config`` (built once; its files in a folder of its
    own)."""
    ctx = _CONTEXTS.get(config.token)
    if ctx is None:
        c0 = time.process_time()
        out = Path(tempfile.mkdtemp(prefix="psm-worker-"))
        ctx = Context(
            design=config.design,
            out_dir=out,
            quick=config.quick,
            verbose=False,
            gates=config.gates,
            mode="task",
        )
        _CONTEXTS[config.token] = ctx
        CONTEXT_CPU.append(time.process_time() - c0)
    return ctx


def forget_contexts() -> None:
    """Close and drop this process's worker Contexts (the end of an in-process run)."""
    for ctx in _CONTEXTS.values():
        ctx.close()
    _CONTEXTS.clear()
    _SEEDED.clear()


#: The plan's memoized results this process has merged into its Contexts (by digest).
_SEEDED: set[tuple[str, str]] = set()
#: A memoized result larger than this, pickled, is not shipped from the plan [bytes].
SEED_MAX_BYTES = 8_000_000


def plan_seed(ctx: Context) -> bytes:
    """The memoized results the client computed while planning (:func:`~psm.validation.
    work.memoized`, by content; those that pickle, up to :data:`SEED_MAX_BYTES` each),
    pickled: a worker merges them into its Context (:func:`claim_task`) instead of
    computing them again. The same functions of the same content, under the same one
    BLAS thread: the same values."""
    out: dict[Any, bytes] = {}
    for key, value in ctx.memo.items():
        if not (isinstance(key, tuple) and str(key[0]).startswith("psm.")):
            continue  # a model or a file of the client's (Context.urdf_for, ...)
        try:
            data = pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL)
        except Exception:  # noqa: BLE001 - not shippable: the worker computes it
            continue
        if len(data) <= SEED_MAX_BYTES:
            out[key] = data
    return pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)


def _merge_seed(ctx: Context, config: RunConfig, seed: bytes | None) -> None:
    if not seed:
        return
    tag = (config.token, hashlib.sha256(seed).hexdigest())
    if tag in _SEEDED:
        return
    for key, data in pickle.loads(seed).items():
        if key not in ctx.memo:
            ctx.memo[key] = pickle.loads(data)
    _SEEDED.add(tag)


def _deliver(ctx: Context, needs: Iterable[Need], values: Iterable[Any]) -> None:
    ctx.inputs = {n.key(ctx.config): v for n, v in zip(needs, values, strict=True)}


def need_task(config: RunConfig, need: Need, *dep_values: Any) -> Any:
    """The task of a Need: ``need.fn(ctx, *need.args)`` on this process's Context, with
    the results of ``need.deps`` (``dep_values``, in their order) delivered."""
    ctx = worker_context(config)
    _deliver(ctx, need.deps, dep_values)
    try:
        return need.fn(ctx, *need.args)
    finally:
        ctx.inputs = {}


@dataclass
class ClaimOutput:
    """What a claim task returns: its records, the figures it wrote (bytes by file name)
    and the seconds it took."""

    records: list[Record]
    figures: dict[str, bytes] = field(default_factory=dict)
    seconds: float = 0.0
    timings: dict[str, Any] = field(default_factory=dict)


def claim_task(
    config: RunConfig,
    ids: tuple[str, ...],
    fn: Callable[[Context], Record | list[Record]],
    needs: tuple[Need, ...],
    seed: bytes | None,
    *values: Any,
) -> ClaimOutput:
    """The task of a claim: ``fn(ctx)`` with the results of its ``needs`` delivered and
    the plan's memoized results (``seed``, :func:`plan_seed`) merged; a claim that raises
    gives a failed record per id with the error (as psm validate always did). Its
    figures are written into a fresh folder and returned."""
    ctx = worker_context(config)
    _merge_seed(ctx, config, seed)
    _deliver(ctx, needs, values)
    t0 = time.perf_counter()
    ctx.timings = {}
    ctx.figures_dir = Path(tempfile.mkdtemp(prefix="psm-figures-", dir=ctx.out_dir))
    try:
        out = fn(ctx)
        records = out if isinstance(out, list) else [out]
    except Exception as exc:  # noqa: BLE001 - recorded as a failed gate, not hidden
        records = [error_record(ctx.gates[i], exc) for i in ids]
    finally:
        ctx.inputs = {}
    figures = {p.name: p.read_bytes() for p in sorted(ctx.figures_dir.iterdir())}
    return ClaimOutput(records, figures, time.perf_counter() - t0, dict(ctx.timings))
