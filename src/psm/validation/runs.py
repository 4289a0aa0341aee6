"""Time-domain runs shared by the claims, each a :class:`~psm.validation.work.Need`: made
once per validation run, by whichever worker the scheduler gives it to, and read by every
claim that declares it.

Per test orientation one seeded support-wrench history (:mod:`psm.signals.excitation`, stream
``10 + index`` of the orientation) of the design's duration at its time step, the same in
every source: PyBullet (free-floating support module), the Pinocchio simulator, and
Pinocchio's linearization simulated in time, by its exact zero-order-hold discretization
(the reference) and by the engines' own integrator (semi-implicit Euler, which isolates
the discretization error of the engines from everything else). The passive PyBullet
runs also serve the identification of ``transmissibility.engines_db``.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from psm.errors import ControllerError, PsmError, StrokeEndError
from psm.model.support import body_com_in_base
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.signals.excitation import SupportWrench, at_base_origin, support_wrench
from psm.signals.timedomain import TimeHistory
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case, state_space
from psm.validation.work import Need, memoized

if TYPE_CHECKING:
    from psm.engines.pinocchio_sim import Simulator

Array = NDArray[np.float64]
Rpy = tuple[float, float, float]

#: The time-domain engines.
ENGINES = ("pinocchio", "pybullet")
#: Engines with passive and controlled runs at full amplitude: MuJoCo's (optional,
#: issue 17) serve dynamics.time_response_engines and the feedforward's time domain.
PASSIVE_ENGINES = (*ENGINES, "mujoco")
#: Length of the runs with no input at all (each engine's noise floor) [s]: 10^4 steps.
NOISE_FLOOR_SECONDS = 1.0
#: The gate whose ``small_amplitude`` is the amplitude of the second Pinocchio runs.
SMALL_AMPLITUDE_GATE = "dynamics.time_response_engines"


def small_amplitude(ctx: Context) -> float:
    """Amplitude [-] of the second Pinocchio run that separates the amplitude-dependent
    part of the response (``small_amplitude`` of :data:`SMALL_AMPLITUDE_GATE` in
    gates.toml, with its reason)."""
    return ctx.gates[SMALL_AMPLITUDE_GATE].param("small_amplitude")


@dataclass(frozen=True)
class LinearRun:
    """Pinocchio's linearization driven by the same wrench: platform rotation (N, 3) and
    base motion (N, 6) at the engines' sample times."""

    method: str
    platform: Array
    base: Array

    @property
    def relative_platform(self) -> Array:
        return np.asarray(self.platform - self.base[:, 3:])


@memoized
def excitation(ctx: Context, rpy_deg: Rpy) -> SupportWrench:
    """The orientation's seeded support-wrench history (stream ``10 +`` its index), of the
    run's record length."""
    stream = 10 + TEST_ORIENTATIONS_DEG.index(rpy_deg)
    return support_wrench(ctx.design.disturbance, stream=stream, duration=ctx.record_length)


@dataclass(frozen=True)
class ControllerSpec:
    """What a worker process needs to build a controller of its own: the paper's
    feedforward of ``gains``, or with ``factory`` a user's controller
    (:mod:`psm.control.user`) for ``setting``."""

    gains: Any  # psm.control.feedforward.Gains
    control: Any  # psm.design.Control
    dt: float
    ideal: bool
    delay_steps: int = 0
    kick: tuple[float, float, float] | None = None  # [N] per fine leg
    kick_steps: int = 0
    factory: str | None = None
    setting: Any = None  # psm.control.user.Setting
    #: a shipped leg controller's discrete realization (psm.control.base.DiscreteStateSpace)
    realization: Any = None
    #: the loop's real limits (psm.design.schema.Limits): the controller wrapped in
    #: psm.control.limits.Limited with ``noise`` (densities per read channel) and its
    #: stream ``(noise_seed, noise_stream)``; None: the ideal loop
    limits: Any = None
    noise: tuple[float, ...] = ()
    noise_seed: int = 0
    noise_stream: int = 0

    def build(self) -> Any:
        from psm.control.base import LinearController
        from psm.control.feedforward import DiscreteFeedforward
        from psm.control.wrappers import Delayed, Kicked

        ctrl: Any
        if self.realization is not None:
            ctrl = LinearController(self.realization)
        elif self.factory is not None:
            from psm.control.user import build

            ctrl = build(self.factory, self.setting)
        else:
            ctrl = DiscreteFeedforward(self.gains, self.control, self.dt, ideal=self.ideal)
        if self.delay_steps:
            ctrl = Delayed(ctrl, self.delay_steps)
        if self.kick is not None:
            ctrl = Kicked(ctrl, self.kick, self.kick_steps)
        if self.limits is not None:
            from psm.control.limits import Limited

            ctrl = Limited(ctrl, self.limits, np.asarray(self.noise), self.noise_seed,
                           self.noise_stream)  # fmt: skip
        return ctrl


@dataclass(frozen=True)
class PyBulletJob:
    """One PyBullet time-domain run, self-contained so that a worker process can make it."""

    label: str
    urdf: str
    coarse: Array
    wrench: Array
    dt: float
    settle_damping: float
    point: Array
    controller: ControllerSpec | None = None
    damping: dict[str, float] | None = None

    def spec(self) -> ControllerSpec:
        """The controller of a controlled run (refused on a passive one)."""
        if self.controller is None:
            raise ValueError(f"run {self.label!r} has no controller")
        return self.controller


def run_pybullet_job(job: PyBulletJob, ctrl: Any = None) -> TimeHistory:
    """Make one :class:`PyBulletJob` (in the calling process or in a worker); ``ctrl``: the
    controller built from the job's spec by the caller (None: built here)."""
    from psm.engines.pybullet import PyBulletModel
    from psm.engines.pybullet_dynamics import run

    if ctrl is None and job.controller is not None:
        ctrl = job.controller.build()
    with PyBulletModel(job.urdf, fixed_support=False) as model, _users(job.controller):
        return run(
            model,
            job.coarse,
            job.wrench,
            dt=job.dt,
            settle_damping=job.settle_damping,
            controller=ctrl,
            point=job.point,
            damping=job.damping,
        )


@contextmanager
def _users(spec: ControllerSpec | None) -> Iterator[None]:
    """A run with a user's controller that drives a fine leg to its stroke end: the
    user's error (:class:`~psm.errors.ControllerError` naming the factory, the
    displacement and the stroke), not the engine's."""
    try:
        yield
    except StrokeEndError as exc:
        if spec is None or spec.factory is None:
            raise
        raise ControllerError(
            spec.factory, f"fine displacement in {exc.engine} ({exc.what})", exc.value,
            f"beyond the fine stroke {exc.limit:g} m",
        ) from None  # fmt: skip


def _passive_job(ctx: Context, rpy_deg: tuple[float, float, float]) -> PyBulletJob:
    w = excitation(ctx, rpy_deg)
    return PyBulletJob(
        label=f"{w.duration:g} s of free-floating response at {rpy_deg} deg",
        urdf=str(ctx.urdf_path),
        coarse=pose_case(ctx, ctx.design, rpy_deg).analytic.coarse,
        wrench=w.wrench,
        dt=w.dt,
        settle_damping=ctx.settle_damping,
        point=body_com_in_base(ctx.design),
    )


@memoized
def simulator(ctx: Context, rpy_deg: Rpy) -> Simulator:
    """The Pinocchio simulator at the orientation's closed configuration (kept warm in
    this process)."""
    from psm.engines.pinocchio_sim import Simulator

    case = pose_case(ctx, ctx.design, rpy_deg)
    return Simulator(case.pin, case.q)


def _mujoco_passive(
    ctx: Context, rpy_deg: Rpy, n: int | None = None, controller: Any = None
) -> TimeHistory:
    """MuJoCo's run of the orientation's wrench (its first ``n`` samples; all: None) with
    ``controller``'s fine forces (None: passive): support free, coarse legs locked at the
    analytic lengths, fine legs at rest on their springs (Newton on MuJoCo's kinematics),
    the design's time step."""
    from psm.engines import mujoco_dynamics as md
    from psm.engines.mujoco import MujocoModel

    w = excitation(ctx, rpy_deg)
    coarse = pose_case(ctx, ctx.design, rpy_deg).analytic.coarse
    mm = MujocoModel(ctx.urdf_path, fixed_support=False, locked_coarse=coarse, dt=w.dt)
    qpos = mm.solve_closed_loop(np.zeros(3)).qpos
    wrench = w.wrench if n is None else w.wrench[:n]
    return md.run(mm, qpos, wrench, controller=controller, point=body_com_in_base(ctx.design))


def _passive(ctx: Context, engine: str, rpy_deg: Rpy, amplitude: float) -> TimeHistory:
    if engine == "pybullet":
        return run_pybullet_job(_passive_job(ctx, rpy_deg))
    if engine == "mujoco":
        return _mujoco_passive(ctx, rpy_deg)
    w = excitation(ctx, rpy_deg)
    wrench = w.wrench if amplitude == 1.0 else amplitude * w.wrench
    return simulator(ctx, rpy_deg).run(wrench, dt=w.dt, point=body_com_in_base(ctx.design))


def passive(ctx: Context, engine: str, rpy_deg: Rpy, amplitude: float = 1.0) -> Need:
    """The orientation's support-wrench history in ``engine`` (``pybullet``,
    ``pinocchio`` or ``mujoco``), times ``amplitude`` (Pinocchio only)."""
    if engine not in PASSIVE_ENGINES or (engine != "pinocchio" and amplitude != 1.0):
        raise ValueError(f"no passive run of {engine!r} at amplitude {amplitude:g}")
    scale = "" if amplitude == 1.0 else f", {amplitude:g} of the amplitude"
    return Need(
        engine, _passive, (engine, rpy_deg, amplitude),
        f"{engine}: {ctx.record_length:g} s of free-floating response at {rpy_deg} deg{scale}",
    )  # fmt: skip


def passive_run(ctx: Context, engine: str, rpy_deg: Rpy) -> TimeHistory:
    return ctx.result(passive(ctx, engine, rpy_deg))


def pybullet_run(ctx: Context, rpy_deg: Rpy) -> TimeHistory:
    return passive_run(ctx, "pybullet", rpy_deg)


def pinocchio_run(ctx: Context, rpy_deg: Rpy) -> TimeHistory:
    return passive_run(ctx, "pinocchio", rpy_deg)


def pinocchio_small(ctx: Context, rpy_deg: Rpy) -> Need:
    """The Pinocchio run of the same wrench times :func:`small_amplitude`."""
    return passive(ctx, "pinocchio", rpy_deg, small_amplitude(ctx))


def pinocchio_small_run(ctx: Context, rpy_deg: Rpy) -> TimeHistory:
    return ctx.result(pinocchio_small(ctx, rpy_deg))


def _linear(ctx: Context, rpy_deg: Rpy, method: str) -> LinearRun:
    w = excitation(ctx, rpy_deg)
    ss = state_space(ctx, pose_case(ctx, ctx.design, rpy_deg)).select(
        ("platform", "base"), ("wrench",)
    )
    u = at_base_origin(w.wrench, body_com_in_base(ctx.design))
    y = ss.simulate(u, w.dt, method=method)
    return LinearRun(method, y[:, ss.output("platform")], y[:, ss.output("base")])


def linear(ctx: Context, rpy_deg: Rpy, method: str) -> Need:
    """Pinocchio's linearization driven by the same wrench, simulated by ``method``."""
    return Need(
        "analytic", _linear, (rpy_deg, method),
        f"linearization: {ctx.record_length:g} s at {rpy_deg} deg ({method})",
    )  # fmt: skip


def linear_run(ctx: Context, rpy_deg: Rpy, method: str) -> LinearRun:
    return ctx.result(linear(ctx, rpy_deg, method))


def _noise_floor(ctx: Context, engine: str) -> TimeHistory:
    rpy = TEST_ORIENTATIONS_DEG[0]
    dt = ctx.design.disturbance.time_step
    zero = np.zeros((round(NOISE_FLOOR_SECONDS / dt), 6))
    if engine == "pybullet":
        job = replace(_passive_job(ctx, rpy), label="the noise floor, no input", wrench=zero)
        return run_pybullet_job(job)
    return simulator(ctx, rpy).run(zero, dt=dt)


def noise_floor(ctx: Context, engine: str) -> Need:
    """``engine`` at (0, 0, 0) deg for :data:`NOISE_FLOOR_SECONDS` with no input."""
    return Need(
        engine, _noise_floor, (engine,), f"{engine}: {NOISE_FLOOR_SECONDS:g} s with no input"
    )


def noise_floors(ctx: Context) -> dict[str, TimeHistory]:
    """Each engine's :func:`noise_floor`."""
    return {e: ctx.result(noise_floor(ctx, e)) for e in ENGINES}


#: Controllers of the feedforward runs: the paper's (Appendix A gains, Eq. 55 filters),
#: the same with exact gains, and the ideal one (exact gains, no filters).
CONTROLLERS = ("paper", "exact", "ideal")
#: The shipped controllers that read the fine legs (psm.validation.controller_loops), run
#: in the engines over the full record by controllers.time_domain: kind -> the name of
#: the controller in :data:`psm.validation.controller_loops.CONTROLLERS`.
LEG_CONTROLLERS = {
    "iff": "iff", "dvf": "dvf", "ff_iff": "feedforward + iff",
    "ff_damped": "feedforward (damped) + iff",
}  # fmt: skip
#: The exact-gain and ideal-controller runs are this fraction of the record length (they
#: are findings; the paper's controller gets the full record).
VARIANT_FRACTION = 0.25


def record_length(ctx: Context, controller: str) -> float:
    """Length [s] of a controlled run: the full record for the paper's controller, a
    :data:`VARIANT_FRACTION` of it for the others."""
    full = ctx.record_length
    return (
        full
        if controller == "paper" or controller in LEG_CONTROLLERS
        else (full * VARIANT_FRACTION)
    )


def controller_spec(ctx: Context, rpy_deg: tuple[float, float, float], kind: str) -> ControllerSpec:
    """The feedforward controller ``kind`` (one of :data:`CONTROLLERS`) of the case at
    ``rpy_deg``: gains from Appendix A (the paper's) or from the exact matrices."""
    from psm.control.feedforward import gains

    if kind in LEG_CONTROLLERS:
        return leg_controller_spec(ctx, rpy_deg, kind)
    if kind not in CONTROLLERS:
        raise ValueError(f"controller {kind!r}: expected one of {CONTROLLERS}")
    case = pose_case(ctx, ctx.design, rpy_deg)
    model = case.analytic.linear if kind == "paper" else case.exact
    g = gains(model, "Appendix A" if kind == "paper" else "exact")
    dt = ctx.design.disturbance.time_step
    factory = user_controller(ctx)
    if kind == "paper" and factory is not None:
        from psm.control.user import Setting

        lo, hi = ctx.design.actuators.fine_stroke
        setting = Setting(
            f"{rpy_deg} deg", case.analytic.linear, case.exact, ctx.design.control, dt,
            min(-lo, hi),
        )  # fmt: skip
        return ControllerSpec(g, ctx.design.control, dt, False, factory=factory, setting=setting)
    return ControllerSpec(g, ctx.design.control, dt, kind == "ideal")


def leg_controller_spec(ctx: Context, rpy_deg: Rpy, kind: str) -> ControllerSpec:
    """The shipped leg controller ``kind`` (one of :data:`LEG_CONTROLLERS`) of the case at
    ``rpy_deg`` as the engines step it: the discrete realization of the design
    :func:`psm.validation.controller_loops.designs` makes from the same functions (the
    one its claims close continuously; the IFF, DVF and the feedforward for the damped
    strut on the case's exact plant), at the design's step, no further latency."""
    if kind not in LEG_CONTROLLERS:
        raise ValueError(f"leg controller {kind!r}: expected one of {list(LEG_CONTROLLERS)}")
    return ControllerSpec(None, ctx.design.control, ctx.design.disturbance.time_step, False,
                          realization=_leg_realization(ctx, rpy_deg, kind))  # fmt: skip


@memoized
def _leg_realization(ctx: Context, rpy_deg: Rpy, kind: str) -> Any:
    from psm.control import dvf, ff_damped, iff

    exact = pose_case(ctx, ctx.design, rpy_deg).exact
    dt = ctx.design.disturbance.time_step
    k_iff = iff.design(exact)
    if kind == "iff":
        return k_iff.controller(exact, dt).realization()
    if kind == "dvf":
        return dvf.design(exact).controller(dt).realization()
    if kind == "ff_iff":
        from psm.control import feedforward as ff

        paper = ff.gains(pose_case(ctx, ctx.design, rpy_deg).analytic.linear, "Appendix A")
        return ff_damped.plain_sum(paper, k_iff, exact).realization(ctx.design.control, dt)
    return ff_damped.design(exact, k_iff).realization(ctx.design.control, dt)


def controller_label(ctx: Context, kind: str) -> str:
    """``"<kind> feedforward"``, or for ``"paper"`` with a user's controller its name."""
    if kind in LEG_CONTROLLERS:
        return f"controller {LEG_CONTROLLERS[kind]}"
    factory = user_controller(ctx)
    return f"{kind} feedforward" if kind != "paper" or factory is None else f"controller {factory}"


def user_controller(ctx: Context) -> str | None:
    """The user's controller of the run (``[control] controller`` of the design, or
    ``psm validate --controller``), in place of the paper's (kind ``"paper"``), or
    ``None``."""
    return ctx.design.control.controller


def controller(ctx: Context, rpy_deg: tuple[float, float, float], kind: str) -> Any:
    """A fresh discrete feedforward controller
    (:class:`psm.control.feedforward.DiscreteFeedforward`) for the case at ``rpy_deg``:
    ``kind`` one of :data:`CONTROLLERS`."""
    return controller_spec(ctx, rpy_deg, kind).build()


def _controlled_job(ctx: Context, rpy_deg: tuple[float, float, float], kind: str) -> PyBulletJob:
    w = excitation(ctx, rpy_deg)
    n = round(record_length(ctx, kind) / w.dt)
    passive = _passive_job(ctx, rpy_deg)
    return PyBulletJob(
        label=f"{n * w.dt:g} s at {rpy_deg} deg, {controller_label(ctx, kind)}",
        urdf=passive.urdf,
        coarse=passive.coarse,
        wrench=w.wrench[:n],
        dt=w.dt,
        settle_damping=passive.settle_damping,
        point=passive.point,
        controller=controller_spec(ctx, rpy_deg, kind),
    )


@dataclass(frozen=True)
class FailedRun:
    """A controlled run of a shipped leg controller that an engine stopped (a fine leg at
    its stroke end, a divergence, a solver's error): the engine and its own text, for the
    claim's record instead of a crash."""

    engine: str
    label: str
    error: str


def _controlled(ctx: Context, engine: str, rpy_deg: Rpy, kind: str, amplitude: float) -> Any:
    job = _controlled_job(ctx, rpy_deg, kind)
    if kind not in LEG_CONTROLLERS:
        return _run_controlled(ctx, engine, rpy_deg, job, amplitude)
    try:
        return _run_controlled(ctx, engine, rpy_deg, job, amplitude)
    except PsmError as exc:
        return FailedRun(engine, job.label, f"{type(exc).__name__}: {exc}")


def run_with_controller(
    ctx: Context,
    engine: str,
    rpy_deg: Rpy,
    spec: ControllerSpec,
    samples: int,
    label: str,
    ctrl: Any = None,
) -> TimeHistory:
    """The orientation's support-wrench history (its first ``samples``) in ``engine``
    (``pinocchio``, ``pybullet`` or ``mujoco``) with the controller of ``spec`` in the loop:
    the controlled run of :func:`controlled` with a controller given by the caller (e.g.
    a tolerance sweep's flown controller on a drawn design), made here, not a Need;
    ``ctrl``: ``spec.build()`` made by the caller, who reads its state after the run (a
    :class:`~psm.control.limits.Limited`'s saturated steps)."""
    if engine not in PASSIVE_ENGINES:
        raise ValueError(f"no controlled run of {engine!r}")
    w = excitation(ctx, rpy_deg)
    job = replace(_passive_job(ctx, rpy_deg), label=label, wrench=w.wrench[:samples],
                  controller=spec)  # fmt: skip
    return _run_controlled(ctx, engine, rpy_deg, job, 1.0, ctrl)


def _run_controlled(
    ctx: Context, engine: str, rpy_deg: Rpy, job: PyBulletJob, amplitude: float, ctrl: Any = None
) -> Any:
    """``job`` in ``engine``; ``ctrl``: the controller built from its spec by the caller,
    who reads its state after the run (None: built here)."""
    if ctrl is None:
        ctrl = job.spec().build()
    if engine == "pybullet":
        return run_pybullet_job(job, ctrl)
    if engine == "mujoco":
        with _users(job.spec()):
            return _mujoco_passive(ctx, rpy_deg, len(job.wrench), ctrl)
    n = len(job.wrench)
    if amplitude != 1.0:  # the start of the record: a causal run from rest
        n = round(ctx.record_length * VARIANT_FRACTION / job.dt)
    wrench = job.wrench[:n] if amplitude == 1.0 else amplitude * job.wrench[:n]
    with _users(job.spec()):
        return simulator(ctx, rpy_deg).run(wrench, dt=job.dt, controller=ctrl, point=job.point)


def controlled(ctx: Context, engine: str, rpy_deg: Rpy, kind: str, amplitude: float = 1.0) -> Need:
    """The orientation's support-wrench history (the start of it, for the variants and a
    small-amplitude run) in ``engine`` with the feedforward controller ``kind`` in the
    loop (``pinocchio``, ``pybullet`` or ``mujoco``); ``amplitude`` (Pinocchio only): the
    wrench scaled, over the first :data:`VARIANT_FRACTION` of the record."""
    if engine not in PASSIVE_ENGINES or (engine != "pinocchio" and amplitude != 1.0):
        raise ValueError(f"no controlled run of {engine!r} at amplitude {amplitude:g}")
    length = record_length(ctx, kind) if amplitude == 1.0 else ctx.record_length * VARIANT_FRACTION
    scale = "" if amplitude == 1.0 else f", {amplitude:g} of the amplitude"
    return Need(
        engine, _controlled, (engine, rpy_deg, kind, amplitude),
        f"{engine}: {length:g} s at {rpy_deg} deg, {controller_label(ctx, kind)}{scale}",
    )  # fmt: skip


def controlled_run(ctx: Context, engine: str, rpy_deg: Rpy, kind: str) -> TimeHistory:
    return ctx.result(controlled(ctx, engine, rpy_deg, kind))


def controlled_small(ctx: Context, rpy_deg: Rpy, kind: str) -> Need:
    """The Pinocchio run with the controller ``kind`` under the same wrench times
    :func:`small_amplitude`, over the first :data:`VARIANT_FRACTION` of the record (a
    causal run from rest: the full-amplitude run's first samples are the same run at full
    amplitude)."""
    return controlled(ctx, "pinocchio", rpy_deg, kind, small_amplitude(ctx))


def controlled_small_run(ctx: Context, rpy_deg: Rpy, kind: str) -> TimeHistory:
    return ctx.result(controlled_small(ctx, rpy_deg, kind))
