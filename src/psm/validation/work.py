"""What a claim asks for, named by its content, and how a worker computes it.

A :class:`Need` is a pure computation on a validation run's :class:`~psm.validation.
context.Context`: ``fn(ctx, *args)`` with ``fn`` a module-level function. Its key is a hash
of the run's configuration (the design's content, quick or full, the gates) and of ``fn``
and ``args`` (the engine, the orientation, the controller, the record length, the seed
stream they name), never a name given by hand. An engine record, a linearization, a sweep
point, the stability map: each is a Need; a claim declares the Needs it reads
(``needs(ctx)`` beside the claim in :data:`psm.validation.runner.CLAIMS`) and reads them
with :meth:`Context.result`.

:mod:`psm.validation.tasks` runs a Need or a claim as a task of the graph
(:mod:`psm.validation.scheduler`) on a worker.

Results that are cheap enough to compute where they are read (a pose's linearization,
the loci of one case) are :func:`memoized` on the Context: computed once per process and
content of their arguments.
"""

from __future__ import annotations

import dataclasses
import functools
import time
from collections import Counter
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, TypeVar

from psm.design import Design, content_hash
from psm.errors import PsmError
from psm.validation.gates import Gate, Record

if TYPE_CHECKING:
    from psm.validation.context import Context

F = TypeVar("F", bound=Callable[..., Any])

#: This process's :func:`memoized` misses: how often each function was computed and the
#: CPU seconds it took (a nested memoized call's counted in its caller's too), reported
#: per worker in timings.json (``workers_detail``).
MEMO_MISSES: Counter[str] = Counter()
MEMO_CPU: dict[str, float] = {}


@dataclass(frozen=True)
class RunConfig:
    """Everything a worker needs to rebuild a run's Context: the design (its content, not
    a path), quick or full, and the gates the client read (so that a remote worker judges
    with the client's gates file, not its own)."""

    design: Design
    quick: bool
    gates: dict[str, Gate]

    @functools.cached_property
    def token(self) -> str:
        from dask.base import tokenize

        # a user's controller is not part of the design's content (Control.controller):
        # named here, so that a run with one never shares a Need's key with a run without
        user = self.design.control.controller
        extra = () if user is None else (("controller", user),)
        return str(tokenize(self.design, self.quick, self.gates, *extra))

    def __dask_tokenize__(self) -> str:
        return self.token


@dataclass(frozen=True)
class Need:
    """``fn(ctx, *args)``: a pure computation on a run's Context (module docstring).

    ``kind`` groups Needs for the progress display (``pybullet``, ``pinocchio``,
    ``analytic``); ``deps`` are the Needs ``fn`` reads through :meth:`Context.result`,
    handed to it first.
    """

    kind: str
    fn: Callable[..., Any]
    args: tuple[Any, ...] = ()
    label: str = ""
    deps: tuple[Need, ...] = ()

    def key(self, config: RunConfig) -> str:
        from dask.base import tokenize

        what = tokenize(config.token, self.fn.__module__, self.fn.__qualname__, self.args)
        return f"{self.kind}-{what}"


@dataclass(frozen=True)
class Claim:
    """One entry of psm validate: the claim ids ``compute(ctx)`` records (in report
    order) and ``needs(ctx)``, the Needs it reads (planned on the client; it may read a
    Need's result to know what else it needs, e.g. the map's spot checks)."""

    ids: tuple[str, ...]
    compute: Callable[[Context], Record | list[Record]]
    needs: Callable[[Context], Iterable[Need]] | None = None


class UndeclaredNeed(PsmError):
    """A claim or a Need read a result it did not declare: the graph would not have made
    it (a new claim that needs a run must say so in its ``needs``)."""

    def __init__(self, need: Need) -> None:
        self.need = need
        super().__init__(
            f"{need.label or need.fn.__qualname__} ({need.kind}) was read but not declared: "
            "add it to the needs of the claim (or the deps of the Need) that reads it"
        )


def memo_key(fn: Callable[..., Any], args: tuple[Any, ...]) -> tuple[Any, ...]:
    """The key of a :func:`memoized` result: the function and its arguments, a design by
    its content hash, an object with a ``memo_key`` by that (e.g. a pose case), another
    dataclass by :func:`psm.design.content_hash` of its content, a plain value as itself."""
    parts: list[Any] = [fn.__module__, fn.__qualname__]
    for a in args:
        if isinstance(a, Design):
            parts.append(("design", a.content_hash))
        elif hasattr(a, "memo_key"):
            parts.append(("key", a.memo_key))
        elif dataclasses.is_dataclass(a):
            parts.append(("content", content_hash(a)))
        else:
            hash(a)  # a plain value: refused early if it cannot name a result
            parts.append(a)
    return tuple(parts)


def memoized(fn: F) -> F:
    """``fn(ctx, *args)`` computed once per Context and content of ``args``
    (:func:`memo_key`), kept in ``ctx.memo``."""

    @functools.wraps(fn)
    def wrapper(ctx: Context, *args: Any) -> Any:
        key = memo_key(fn, args)
        if key not in ctx.memo:
            c0 = time.process_time()
            ctx.memo[key] = fn(ctx, *args)
            MEMO_MISSES[fn.__qualname__] += 1
            cpu = time.process_time() - c0
            MEMO_CPU[fn.__qualname__] = MEMO_CPU.get(fn.__qualname__, 0.0) + cpu
        return ctx.memo[key]

    return wrapper  # type: ignore[return-value]
