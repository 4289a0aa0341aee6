"""Perturbing one side of a gate in a validation Context, and putting it back.

A claim reads engine records, linearizations in time and the stability map as Needs
(:meth:`psm.validation.context.Context.result`, their results kept in ``ctx.inputs`` by
the Need's content key) and the analytic results built on the way through
:func:`psm.validation.work.memoized` functions (kept in ``ctx.memo`` under
:func:`psm.validation.work.memo_key`). A test that perturbs one of them does it inside
:func:`restored`: when the block ends, ``ctx.memo`` and ``ctx.inputs`` hold again exactly
what they held before it, so that neither the perturbed value nor anything computed from
it inside the block reaches another test.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from psm.validation.context import Context
from psm.validation.work import Need, memo_key


def memo_keys(ctx: Context, fn: Callable[..., Any]) -> list[tuple[Any, ...]]:
    """The keys of every result of the memoized ``fn`` in ``ctx.memo``, whatever its
    arguments (a memo key starts with the function's module and qualified name)."""
    name = (fn.__module__, fn.__qualname__)
    return [k for k in ctx.memo if isinstance(k, tuple) and k[:2] == name]


def drop(ctx: Context, *fns: Callable[..., Any]) -> None:
    """Forget every memoized result of ``fns`` (each is recomputed when next read)."""
    for fn in fns:
        for k in memo_keys(ctx, fn):
            del ctx.memo[k]


def forget(ctx: Context, *needs: Need) -> None:
    """Forget the results of ``needs`` (a local Context makes each again when read)."""
    for need in needs:
        ctx.inputs.pop(need.key(ctx.config), None)


@contextmanager
def restored(ctx: Context) -> Iterator[None]:
    """``ctx.memo`` and ``ctx.inputs`` as they were before the block, whatever it put
    there, replaced or took away."""
    memo, inputs = dict(ctx.memo), dict(ctx.inputs)
    try:
        yield
    finally:
        ctx.memo.clear()
        ctx.memo.update(memo)
        ctx.inputs.clear()
        ctx.inputs.update(inputs)


@contextmanager
def perturbed(
    ctx: Context,
    fn: Callable[..., Any],
    args: tuple[Any, ...],
    value: Any,
    *,
    dropping: tuple[Callable[..., Any], ...] = (),
) -> Iterator[None]:
    """Inside the block ``fn(ctx, *args)`` (memoized, already computed) returns ``value``;
    the memoized functions ``dropping`` that read it are recomputed from it. Restored
    after (:func:`restored`)."""
    key = memo_key(fn, args)
    assert key in ctx.memo, f"{fn.__qualname__}{args} not computed yet"
    with restored(ctx):
        ctx.memo[key] = value
        drop(ctx, *dropping)
        yield


@contextmanager
def overridden(
    ctx: Context,
    need: Need,
    value: Any,
    *,
    dropping: tuple[Callable[..., Any], ...] = (),
) -> Iterator[None]:
    """Inside the block ``ctx.result(need)`` is ``value`` (:meth:`Context.override`);
    the memoized functions ``dropping`` that read it are recomputed from it. Restored
    after (:func:`restored`)."""
    with restored(ctx):
        ctx.override(need, value)
        drop(ctx, *dropping)
        yield


def result(ctx: Context, fn: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    """The memoized result of ``fn(ctx, *args)`` as ``ctx.memo`` holds it (it must have
    been computed: a test perturbs what the claim read)."""
    key = memo_key(fn, args)
    assert key in ctx.memo, f"{fn.__qualname__}{args} not computed yet"
    return ctx.memo[key]
