"""Every error psm raises, under one base class, each carrying its context.

A user who passes a bad design, an unreachable target or a geometry that an engine
cannot close gets one of these, naming the parameter, the value and the limit, never a
traceback from deep inside numpy, Pinocchio or PyBullet (the engine adapters re-raise
engine failures as :class:`EngineError`).
"""

from __future__ import annotations

from typing import Any


class PsmError(Exception):
    """Base class of every psm error. An error crosses process boundaries (a validation
    run's engine worker) with the arguments it was made with."""

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), getattr(self, "_arguments", self.args))


class DesignError(PsmError, ValueError):
    """A design file or design object that breaks a rule.

    ``field`` is the dotted path of the offending entry (``parts.payload.mass``),
    ``value`` what was found and ``rule`` the rule it breaks.
    """

    def __init__(self, field: str, value: Any, rule: str) -> None:
        self._arguments = (field, value, rule)
        self.field = field
        self.value = value
        self.rule = rule
        super().__init__(f"{field} = {value!r}: {rule}")


class ParameterError(PsmError, ValueError):
    """A function argument outside its admissible range: a non-finite or out-of-range
    angle, a non-positive time step or duration, a controller output of the wrong shape.

    ``parameter`` names it, ``value`` is what was given, ``limit`` the rule it breaks.
    """

    def __init__(self, parameter: str, value: Any, limit: str) -> None:
        self._arguments = (parameter, value, limit)
        self.parameter = parameter
        self.value = value
        self.limit = limit
        super().__init__(f"{parameter} = {value!r}: {limit}")


class SingularConfigurationError(PsmError, ValueError):
    """A pose at which the 6-UPS Jacobian (or one of its blocks) is singular."""

    def __init__(self, what: str, measure: float, limit: float, where: str = "") -> None:
        self._arguments = (what, measure, limit, where)
        self.what = what
        self.measure = measure
        self.limit = limit
        self.where = where
        at = f" at {where}" if where else ""
        super().__init__(f"{what} is singular{at}: measure {measure:.3e} beyond limit {limit:.3e}")


class StrokeError(PsmError, ValueError):
    """An actuator displacement outside its stroke.

    ``leg`` is the 1-based leg number of the paper (coarse 1-3, fine 4-6), ``value`` the
    displacement asked for [m], ``limit`` the stroke end it crosses [m], ``excess`` by how
    much [m].
    """

    def __init__(self, kind: str, leg: int, value: float, limit: float, target: str = "") -> None:
        self._arguments = (kind, leg, value, limit, target)
        self.kind = kind
        self.leg = leg
        self.value = value
        self.limit = limit
        self.excess = abs(value - limit)
        self.target = target
        tgt = f" for {target}" if target else ""
        super().__init__(
            f"{kind} leg {leg}{tgt}: displacement {value * 1e3:+.4f} mm is beyond its stroke "
            f"end {limit * 1e3:+.4f} mm by {self.excess * 1e3:.4f} mm"
        )


class WorkspaceError(StrokeError):
    """A target orientation outside the workspace: a coarse leg runs out of stroke."""


class FineStrokeError(StrokeError):
    """A fine actuator displacement (or tolerance) beyond the fine stroke."""


class ConvergenceError(PsmError, RuntimeError):
    """An iterative solver that did not reach its tolerance."""

    def __init__(self, solver: str, residual: float, tolerance: float, iterations: int) -> None:
        self._arguments = (solver, residual, tolerance, iterations)
        self.solver = solver
        self.residual = residual
        self.tolerance = tolerance
        self.iterations = iterations
        super().__init__(
            f"{solver} did not converge: residual {residual:.3e} above tolerance "
            f"{tolerance:.3e} after {iterations} iterations"
        )


class FrequencyGridError(PsmError, ValueError):
    """A frequency grid with a non-positive or non-finite value."""


class UrdfError(PsmError, ValueError):
    """A URDF file that psm cannot use: a missing loop closure, a closure naming a missing
    link, an element that does not parse."""


class EngineError(PsmError, RuntimeError):
    """An engine result that psm refuses to report: a closure error above its bound, a
    simulation that diverges, an engine call that failed."""

    def __init__(
        self, engine: str, what: str, value: float | None = None, limit: float | None = None
    ) -> None:
        self._arguments = (engine, what, value, limit)
        self.engine = engine
        self.what = what
        self.value = value
        self.limit = limit
        msg = f"{engine}: {what}"
        if value is not None and limit is not None:
            msg += f" ({value:.3e} > bound {limit:.3e})"
        super().__init__(msg)


class ToleranceError(PsmError, ValueError):
    """A tolerance file, or a sweep's option, that breaks a rule: a field the design does
    not have (with the closest one), a distribution that can draw an impossible design,
    a number of samples below one.

    ``field`` is the dotted path of the offending entry, ``value`` what was found and
    ``rule`` the rule it breaks.
    """

    def __init__(self, field: str, value: Any, rule: str) -> None:
        self._arguments = (field, value, rule)
        self.field = field
        self.value = value
        self.rule = rule
        super().__init__(f"{field} = {value!r}: {rule}")


class ControllerError(PsmError, ValueError):
    """A user's controller that cannot be used: a factory that does not import or fails,
    a controller of the wrong kind or shapes, an output that is not finite, a fine leg
    driven past its stroke.

    ``factory`` is the ``package.module:factory`` it came from, ``what`` what was wrong,
    ``value`` what was found and ``limit`` the rule it breaks.
    """

    def __init__(self, factory: str, what: str, value: Any, limit: str) -> None:
        self._arguments = (factory, what, value, limit)
        self.factory = factory
        self.what = what
        self.value = value
        self.limit = limit
        super().__init__(f"controller {factory!r}: {what} = {value!r}: {limit}")


class StrokeEndError(EngineError):
    """A fine leg that reached its stroke end in a time-domain run (``value`` the
    displacement [m], ``limit`` the stroke [m])."""
