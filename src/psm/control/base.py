"""The controller interface: what a discrete-time controller of the fine legs is to the
engines' time-domain loop and to the analytic closed loop.

A controller runs at a sample time ``dt`` [s] equal to the engines' step: at ``t_k = k dt``
it reads a :class:`~psm.signals.timedomain.Measurement` (the named groups of
:attr:`Controller.reads`, :data:`MEASUREMENTS`) and returns the fine-leg forces
(:attr:`Controller.writes`, three [N]) that act over ``[t_k, t_(k+1))``. Its own latency
(:attr:`Controller.delay_steps`) is the whole steps its forces wait on top of that; the
measurement's (the base acceleration is that of the previous step,
:data:`psm.signals.timedomain.ACCELERATION_LATENCY_STEPS`) belongs to the engines.

A linear controller also gives its realization (:meth:`Controller.realization`): the
discrete ``x_(k+1) = A x_k + B u_k``, ``F_k = C x_k + D u_k`` with ``u`` the read groups
in order (:class:`DiscreteStateSpace`), which :mod:`psm.control.loop` closes around a
plant to the loop the engines step, and whose response at ``z = e^(s dt)`` is the
controller of the analytic closed loop. :class:`LinearController` steps a realization.

A controller is also the engines' callback (:data:`psm.signals.timedomain.Controller`):
``controller(t, measurement)`` is :meth:`Controller.step`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import deque
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.errors import ParameterError
from psm.model.transmissibility import check_frequencies

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]
Channels = tuple[tuple[str, int], ...]

#: What a controller may read: group name -> (size, attribute of
#: :class:`~psm.signals.timedomain.Measurement`). The names are the plant's output groups
#: (:mod:`psm.engines.pinocchio_dynamics`), ``base_velocity`` the time derivative of
#: ``base``.
MEASUREMENTS: dict[str, tuple[int, str]] = {
    "base": (6, "base"),  # [m, rad]
    "base_velocity": (6, "base_velocity"),  # [m/s, rad/s]
    "base_acc": (6, "base_acceleration"),  # [m/s^2, rad/s^2], over the previous step
    "platform": (3, "platform"),  # [rad]
    "fine": (3, "fine"),  # [m]
    "fine_velocity": (3, "fine_velocity"),  # [m/s]
}
#: What a controller writes: the three fine-leg forces [N].
FORCES: Channels = (("fine_force", 3),)


def _slices(groups: Channels) -> dict[str, slice]:
    out, start = {}, 0
    for name, size in groups:
        out[name] = slice(start, start + size)
        start += size
    return out


def check_reads(reads: Channels, who: str) -> Channels:
    """``reads`` as known measurement groups of their sizes, each once."""
    seen = set()
    for name, size in reads:
        if name not in MEASUREMENTS:
            raise ParameterError(f"{who}.reads", name, f"not one of {list(MEASUREMENTS)}")
        if size != MEASUREMENTS[name][0] or name in seen:
            raise ParameterError(
                f"{who}.reads", (name, size), f"{name} has {MEASUREMENTS[name][0]} channels, once"
            )
        seen.add(name)
    return tuple((str(n), int(s)) for n, s in reads)


@dataclass(frozen=True)
class DiscreteStateSpace:
    """``x_(k+1) = A x_k + B u_k``, ``y_k = C x_k + D u_k`` at the step ``dt`` [s];
    ``inputs`` and ``outputs`` name consecutive channel groups."""

    a: Array
    b: Array
    c: Array
    d: Array
    dt: float
    inputs: Channels
    outputs: Channels

    def __post_init__(self) -> None:
        p = sum(s for _, s in self.outputs)
        m = sum(s for _, s in self.inputs)
        a = np.asarray(self.a, dtype=float)
        n = a.shape[0] if a.size else 0
        shapes = {"a": (n, n), "b": (n, m), "c": (p, n), "d": (p, m)}
        for key, shape in shapes.items():
            x = np.asarray(getattr(self, key), dtype=float)
            if x.size == 0:
                x = x.reshape(shape)
            if x.shape != shape:
                raise ParameterError(f"realization.{key}", x.shape, f"expected shape {shape}")
            object.__setattr__(self, key, x)
        if not (np.isfinite(self.dt) and self.dt > 0.0):
            raise ParameterError("realization.dt", self.dt, "must be positive and finite [s]")

    @property
    def states(self) -> int:
        return int(self.a.shape[0])

    def input(self, name: str) -> slice:
        groups = _slices(self.inputs)
        if name not in groups:
            raise ParameterError("input", name, f"not one of {list(groups)}")
        return groups[name]

    def output(self, name: str) -> slice:
        groups = _slices(self.outputs)
        if name not in groups:
            raise ParameterError("output", name, f"not one of {list(groups)}")
        return groups[name]

    def frequency_response(self, freq_hz: ArrayLike, input: str | None = None) -> CArray:
        """``C (z E - A)^-1 B + D`` at ``z = e^(j w dt)``, shape (n, outputs, inputs);
        ``input`` picks one group (default: all)."""
        f = check_frequencies(freq_hz)
        cols = slice(None) if input is None else self.input(input)
        b, d = self.b[:, cols], self.d[:, cols]
        if not self.states:
            return np.asarray(np.broadcast_to(d.astype(complex), (f.size, *d.shape)).copy())
        z = np.exp(2j * np.pi * f * self.dt)[:, None, None]
        rhs = np.broadcast_to(b, (f.size, *b.shape))
        x = np.linalg.solve(z * np.eye(self.states) - self.a, rhs)
        return np.asarray(self.c @ x + d)


class Controller(ABC):
    """A discrete-time controller of the fine legs (module docstring).

    Subclasses set :attr:`dt`, :attr:`reads` (and :attr:`delay_steps`, :attr:`writes` if
    not the defaults) and implement :meth:`reset` and :meth:`step`; a linear one also
    :meth:`realization`."""

    #: sample time [s], the engines' step
    dt: float
    #: the measurement groups read, in the order of the realization's inputs
    reads: Channels
    #: the forces written
    writes: Channels = FORCES
    #: whole steps the forces wait before they act (on top of the measurement's own)
    delay_steps: int = 0

    @property
    def latency(self) -> float:
        """The controller's own latency [s]: :attr:`delay_steps` times :attr:`dt`."""
        return self.delay_steps * self.dt

    @abstractmethod
    def reset(self) -> None:
        """Back to rest (zero state), as before a run."""

    @abstractmethod
    def step(self, m: object) -> ArrayLike:
        """The fine-leg forces [N] (3) for the measurement ``m`` of this step; advances the
        state by one step."""

    def realization(self) -> DiscreteStateSpace | None:
        """The controller's discrete state-space model from :attr:`reads` to
        :attr:`writes` (without :attr:`delay_steps`), or ``None`` if it is not linear."""
        return None

    def __call__(self, t: float, m: object) -> ArrayLike:
        """The engines' callback (:data:`psm.signals.timedomain.Controller`)."""
        return self.step(m)


class LinearController(Controller):
    """A controller that steps its :class:`DiscreteStateSpace` (inputs: measurement
    groups of :data:`MEASUREMENTS`, outputs ``fine_force``), from rest; with
    ``delay_steps`` its forces leave through a first-in first-out buffer of that many
    steps, zero until it fills (as :class:`psm.control.wrappers.Delayed`: the engines
    apply what :meth:`step` returns, the analytic loop adds the buffer to the
    realization)."""

    def __init__(self, realization: DiscreteStateSpace, delay_steps: int = 0) -> None:
        self.reads = check_reads(realization.inputs, "controller")
        if realization.outputs != FORCES:
            raise ParameterError("controller.outputs", realization.outputs, f"expected {FORCES}")
        self._realization = realization
        self.dt = realization.dt
        if int(delay_steps) != delay_steps or delay_steps < 0:
            raise ParameterError("delay_steps", delay_steps, "must be a whole number >= 0")
        self.delay_steps = int(delay_steps)
        self.a, self.b = realization.a, realization.b
        self.c, self.d = realization.c, realization.d
        self._attrs = tuple(MEASUREMENTS[name][1] for name, _ in self.reads)
        self.x = np.zeros(self.a.shape[0])
        self._buffer: deque[Array] = deque([np.zeros(3)] * self.delay_steps)

    def reset(self) -> None:
        self.x[:] = 0.0
        self._buffer = deque([np.zeros(3)] * self.delay_steps)

    def measured(self, m: object) -> Array:
        """The read groups of ``m``, concatenated in :attr:`reads` order."""
        if len(self._attrs) == 1:
            return np.asarray(getattr(m, self._attrs[0]))
        return np.concatenate([getattr(m, a) for a in self._attrs])

    def step(self, m: object) -> Array:
        u = self.measured(m)
        f = self.c.dot(self.x) + self.d.dot(u)
        self.x = self.a.dot(self.x) + self.b.dot(u)
        if self.delay_steps:
            self._buffer.append(np.asarray(f))
            return self._buffer.popleft()
        return np.asarray(f)

    def realization(self) -> DiscreteStateSpace:
        return self._realization
