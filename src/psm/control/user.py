"""A user's controller: ``package.module:factory`` (the design file's ``[control]
controller``, or ``psm validate --controller``) plugged into the control claims in place
of the paper's feedforward.

The factory is called once per case the validation runs a controller for, with a
:class:`Setting` (the case's linear models, the design's ``[control]``, the engines' step
and the fine stroke), and returns a :class:`~psm.control.base.Controller` (or an object
with its attributes ``dt``, ``reads``, ``step`` and ``reset``). :func:`build` checks it
and wraps it in :class:`Checked`, so that whatever it does is a :class:`ControllerError`
naming the factory, the value and the limit, never a traceback from an engine.
"""

from __future__ import annotations

import importlib
import math
import re
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.control.base import FORCES, Controller, DiscreteStateSpace, check_reads
from psm.design import Control
from psm.design.schema import FACTORY_PATTERN
from psm.errors import ControllerError, PsmError
from psm.model.dynamics import LinearModel
from psm.signals.timedomain import Measurement

Array = NDArray[np.float64]

#: ``package.module:attribute``: dotted identifiers, one colon.
FACTORY = re.compile(FACTORY_PATTERN)
#: A controller's sample time must be the engines' step to this relative error.
DT_RTOL = 1e-12


@dataclass(frozen=True)
class Setting:
    """What a factory builds a controller for: the case ``case`` (an orientation or a
    support case), its linear models (``model`` the paper's, from Appendix A; ``exact``
    from the exact matrices), the design's ``control``, the engines' step ``dt`` [s] and
    the fine legs' stroke ``fine_stroke`` [m] (the smaller end, from zero)."""

    case: str
    model: LinearModel
    exact: LinearModel
    control: Control
    dt: float
    fine_stroke: float


def check_factory_name(spec: str) -> str:
    if not isinstance(spec, str) or not FACTORY.match(spec):
        raise ControllerError(str(spec), "factory", spec, "expected 'package.module:factory'")
    return spec


def load_factory(spec: str) -> Callable[[Setting], Any]:
    """The callable ``spec`` names, imported."""
    check_factory_name(spec)
    module, attr = spec.split(":")
    try:
        obj: Any = importlib.import_module(module)
    except Exception as exc:  # noqa: BLE001 (whatever the user's module raises is its error)
        raise ControllerError(spec, "import", module, f"does not import: {exc}") from None
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ControllerError(spec, "factory", attr, f"not found in {module}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise ControllerError(spec, "factory", type(obj).__name__, "must be callable")
    return obj


def build(spec: str, setting: Setting) -> Checked:
    """The controller of ``spec`` for ``setting``, checked (:class:`Checked`)."""
    factory = load_factory(spec)
    try:
        ctrl = factory(setting)
    except PsmError:
        raise
    except Exception as exc:  # noqa: BLE001 (the user's code: named, not a traceback)
        raise ControllerError(spec, "factory call", setting.case, f"raised {exc!r}") from None
    return Checked(spec, ctrl, setting)


class Checked(Controller):
    """A user's controller with every promise of the interface checked: its sample time
    is the engines' step, it reads known measurements and writes the three fine forces,
    its realization (if any) has those shapes, and every output is three finite forces."""

    def __init__(self, spec: str, inner: Any, setting: Setting) -> None:
        self.spec = spec
        self.inner = inner
        for name in ("dt", "reads", "step", "reset"):
            if not hasattr(inner, name):
                raise ControllerError(
                    spec, "controller", type(inner).__name__,
                    f"has no {name!r}: expected a psm.control.base.Controller",
                )  # fmt: skip
        dt = _number(spec, "dt", inner.dt)
        if not abs(dt - setting.dt) <= DT_RTOL * setting.dt:
            raise ControllerError(spec, "dt", dt, f"must be the engines' step {setting.dt:g} s")
        self.dt = setting.dt
        try:
            self.reads = check_reads(tuple(inner.reads), "controller")
        except PsmError as exc:
            raise ControllerError(spec, "reads", inner.reads, str(exc)) from None
        writes = tuple(getattr(inner, "writes", FORCES))
        if writes != FORCES:
            raise ControllerError(spec, "writes", writes, f"expected {FORCES}")
        self.delay_steps = int(getattr(inner, "delay_steps", 0))
        self._realization = self._check_realization()
        self.fine_stroke = setting.fine_stroke
        # a first step on a measurement at rest: the shapes before any engine runs
        self.step(_at_rest())
        inner.reset()

    def _check_realization(self) -> DiscreteStateSpace | None:
        get = getattr(self.inner, "realization", None)
        r = None if get is None else get()
        if r is None:
            return None
        if not isinstance(r, DiscreteStateSpace):
            raise ControllerError(
                self.spec, "realization", type(r).__name__, "expected a DiscreteStateSpace"
            )
        if r.inputs != self.reads or r.outputs != FORCES:
            raise ControllerError(
                self.spec, "realization", (r.inputs, r.outputs),
                f"must map the reads {self.reads} to {FORCES}",
            )  # fmt: skip
        if abs(r.dt - self.dt) > DT_RTOL * self.dt:
            raise ControllerError(self.spec, "realization.dt", r.dt, f"must be {self.dt:g} s")
        if not all(np.all(np.isfinite(x)) for x in (r.a, r.b, r.c, r.d)):
            raise ControllerError(self.spec, "realization", "A, B, C, D", "must be finite")
        return r

    def _forces(self, out: ArrayLike, t: float) -> Array:
        try:
            f = np.asarray(out, dtype=float)
        except (TypeError, ValueError):
            raise ControllerError(
                self.spec, f"output at t = {t:.6g} s", out, "expected three numbers [N]"
            ) from None
        if f.shape != (3,):
            raise ControllerError(
                self.spec, f"output at t = {t:.6g} s", f.shape, "expected shape (3,) [N]"
            )
        if not all(map(math.isfinite, f.tolist())):
            raise ControllerError(
                self.spec, f"output at t = {t:.6g} s", f.tolist(), "fine forces must be finite"
            )
        return f

    def reset(self) -> None:
        self.inner.reset()

    def step(self, m: object) -> Array:
        t = float(getattr(m, "t", 0.0))
        try:
            out = self.inner.step(m)
        except PsmError:
            raise
        except Exception as exc:  # noqa: BLE001 (the user's code: named, not a traceback)
            what = f"step at t = {t:.6g} s"
            raise ControllerError(self.spec, what, repr(exc), "raised") from None
        return self._forces(out, t)

    def realization(self) -> DiscreteStateSpace | None:
        return self._realization


def _number(spec: str, what: str, value: Any) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise ControllerError(spec, what, value, "expected a number") from None
    if not (math.isfinite(x) and x > 0.0):
        raise ControllerError(spec, what, value, "must be positive and finite [s]")
    return x


def _at_rest() -> Measurement:
    """A measurement at rest with every group of :data:`psm.control.base.MEASUREMENTS`
    (``fine_velocity`` too: a controller reading it is checked like any other)."""
    z6, z3 = np.zeros(6), np.zeros(3)
    return Measurement(0.0, z6, z6, z6, z3, z3, z3)
