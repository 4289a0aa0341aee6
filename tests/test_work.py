"""Needs by content (psm.validation.work) and how a Context finds them: delivered on a
worker, refused there when undeclared, made here in local mode, asked of the planner in
plan mode; keys that follow the gates."""

from __future__ import annotations

import dataclasses

import pytest

from psm.design import reference_design
from psm.errors import PsmError
from psm.validation.context import Context
from psm.validation.work import Need, UndeclaredNeed, memo_key, memoized

CALLS: list[tuple[str, float]] = []


def double(ctx: Context, x: float) -> float:
    CALLS.append(("double", x))
    return 2.0 * x


@memoized
def square(ctx: Context, x: float) -> float:
    CALLS.append(("square", x))
    return x * x


@pytest.fixture
def make(tmp_path):
    def build(mode: str) -> Context:
        return Context(reference_design(), tmp_path / mode, quick=True, verbose=False, mode=mode)

    return build


def test_a_key_names_the_content_not_the_label(make):
    ctx = make("local")
    one = Need("analytic", double, (3.0,), "a label")
    assert one.key(ctx.config) == Need("analytic", double, (3.0,), "another").key(ctx.config)
    assert one.key(ctx.config) != Need("analytic", double, (4.0,), "a label").key(ctx.config)
    assert one.key(ctx.config) != Need("analytic", square, (3.0,)).key(ctx.config)
    quick_off = dataclasses.replace(ctx.config, quick=False)
    assert one.key(ctx.config) != one.key(quick_off)  # the run's configuration is in it


def test_a_worker_refuses_a_need_it_was_not_given(make):
    """In task mode (a worker) a Need that was not delivered is an error naming it, never
    computed there (a claim must declare what it reads)."""
    ctx = make("task")
    need = Need("pybullet", double, (5.0,), "pybullet: the undeclared run")
    CALLS.clear()
    with pytest.raises(UndeclaredNeed, match=r"pybullet: the undeclared run \(pybullet\) was read"):
        ctx.result(need)
    assert CALLS == []
    ctx.inputs[need.key(ctx.config)] = 10.0  # delivered: read, not computed
    assert ctx.result(need) == 10.0 and CALLS == []


def test_local_mode_makes_a_need_once_and_plan_mode_asks_the_planner(make):
    local = make("local")
    need = Need("analytic", double, (7.0,))
    CALLS.clear()
    assert local.result(need) == local.result(need) == 14.0
    assert CALLS == [("double", 7.0)]
    plan = make("plan")
    with pytest.raises(PsmError, match="needs a planner"):
        plan.result(need)
    asked = []
    plan.planner = lambda n: asked.append(n) or -1.0
    assert plan.result(need) == -1.0 and asked == [need]


def test_memoized_by_content_per_context(make):
    ctx, other = make("local"), make("task")
    CALLS.clear()
    assert square(ctx, 3.0) == square(ctx, 3.0) == 9.0
    assert square(other, 3.0) == 9.0  # another Context: its own memo
    assert CALLS == [("square", 3.0), ("square", 3.0)]
    assert memo_key(square, (3.0,)) in ctx.memo
    with pytest.raises(TypeError):
        square(ctx, [3.0])  # a list names no result: refused, never keyed by identity


def test_keys_follow_the_gates(make):
    """A threshold edited on a Context gives new keys (no result made under the old
    gates is read under the new)."""
    ctx = make("local")
    need = Need("analytic", double, (1.0,))
    before = need.key(ctx.config)
    gid = "stability.cases"
    gate = ctx.gates[gid]
    ctx.gates[gid] = dataclasses.replace(gate, parameters={**gate.parameters, "kick_n": 2e-3})
    assert need.key(ctx.config) != before
    ctx.gates[gid] = gate
    assert need.key(ctx.config) == before
