"""Controllers made of another: the loop delay and an internal kick.

Each wraps an ``inner`` controller, a :class:`~psm.control.base.Controller` or any
engines' callback ``inner(t, measurement) -> forces`` (:data:`psm.signals.timedomain.Controller`),
and is itself a :class:`~psm.control.base.Controller` (its sample time, reads and
realization those of ``inner`` when it has them).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.control.base import Controller, DiscreteStateSpace
from psm.errors import ParameterError

Array = NDArray[np.float64]
Inner = Controller | Callable[[float, object], ArrayLike]


class _Wrapper(Controller):
    def __init__(self, inner: Inner) -> None:
        self.inner = inner
        self.dt = float(getattr(inner, "dt", np.nan))
        self.reads = getattr(inner, "reads", ())
        self.delay_steps = int(getattr(inner, "delay_steps", 0))

    def step(self, m: object) -> Array:
        return np.asarray(self(float(getattr(m, "t", 0.0)), m), dtype=float)

    def realization(self) -> DiscreteStateSpace | None:
        return self.inner.realization() if isinstance(self.inner, Controller) else None

    def _reset_inner(self) -> None:
        if isinstance(self.inner, Controller):
            self.inner.reset()


class Delayed(_Wrapper):
    """A controller whose forces reach the legs ``steps`` steps late (the loop delay
    ``tau = steps dt`` of Sec. 4.2, on top of the measurement's own step): a first-in
    first-out buffer of forces, zero until it fills."""

    def __init__(self, inner: Inner, steps: int) -> None:
        if int(steps) != steps or steps < 0:
            raise ParameterError("delay steps", steps, "must be a whole number >= 0")
        super().__init__(inner)
        self.steps = int(steps)
        self.delay_steps += self.steps
        self.buffer: deque[Array] = deque([np.zeros(3)] * self.steps)

    def reset(self) -> None:
        self._reset_inner()
        self.buffer = deque([np.zeros(3)] * self.steps)

    def __call__(self, t: float, m: object) -> Array:
        f = np.asarray(self.inner(t, m), dtype=float)
        if not self.steps:
            return f
        self.buffer.append(f)
        return self.buffer.popleft()


class Kicked(_Wrapper):
    """``inner`` plus a force pulse on the fine legs (``force`` [N] per leg for the first
    ``steps`` steps): an internal kick that excites the loop without moving the whole
    spacecraft's centre of mass."""

    def __init__(self, inner: Inner, force: ArrayLike, steps: int) -> None:
        super().__init__(inner)
        self.force = np.asarray(force, dtype=float)
        if self.force.shape != (3,) or not np.all(np.isfinite(self.force)):
            raise ParameterError("kick force", self.force, "expected three finite forces [N]")
        self.steps = int(steps)
        self.k = 0

    def reset(self) -> None:
        self._reset_inner()
        self.k = 0

    def __call__(self, t: float, m: object) -> Array:
        f = np.asarray(self.inner(t, m), dtype=float)
        if self.k < self.steps:
            f = f + self.force
        self.k += 1
        return f
