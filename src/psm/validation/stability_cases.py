"""The four stability cases of the paper (Sec. 3.2.2 and 4.2; :mod:`psm.model.stability`) as
the stability claims see them: each case's plant in three frequency-domain sources, its
loop with the paper's controller and a delay, the Nyquist/margin analysis, the loop roots
and the runs of both engines with the delay in the loop.

The four cases (OSM, LSM and both with the large fine damping) at (0, 0, 0) deg, with the
paper's controller (Appendix A gains of each case, Eq. 55 filters) and the design's loop
delay, in three frequency-domain sources: the paper's model (Appendix A plant), the exact
plant (the analytic loop on the exact matrices from the design, psm.model.kinetic) and
Pinocchio's own linearization (its base-acceleration response to the fine forces, closed
with the same controller; no Eq. 25-50 in that path). In the time domain, both engines run
each case with the delay in the loop (a buffer of ``tau / dt`` steps) after a small kick
of the fine legs (:func:`stability`, a :class:`~psm.validation.work.Need`); the case with
the smallest finite delay margin (the LSM on the reference design) also beyond it, where
the loop must grow. Every threshold of these methods is a parameter of its claim in
validation/gates.toml (read with Gate.param): the kick and the time-domain verdict
(stability.cases), the Pade cross-check's reach and the fit's resolution
(stability.growth_rate), the Nyquist check across a margin (stability.delay_margin).
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.control import feedforward as ff
from psm.control import loop as cl
from psm.errors import ParameterError
from psm.model import stability as st
from psm.model import transmissibility as tr
from psm.model.dynamics import LinearModel
from psm.paper import (
    SUPPORT_CASES,
    SupportCase,
)
from psm.signals.statespace import StateSpace
from psm.signals.timedomain import TimeHistory
from psm.validation.context import Context
from psm.validation.durations import (
    STABILITY_SECONDS,
    UNSTABLE_SECONDS,
    stability_dt,
)
from psm.validation.dynamics_cases import PoseCase, pose_case, state_space
from psm.validation.runs import ControllerSpec, PyBulletJob, run_pybullet_job
from psm.validation.work import Need, memoized

Array = NDArray[np.float64]


CArray = NDArray[np.complex128]


RPY = (0.0, 0.0, 0.0)


#: The Nyquist test's frequency range [Hz]: below, the loop is its static value (the
#: high-pass corner is 1e-4 Hz); above, the low-pass has taken the loop far below one.
NYQUIST_RANGE_HZ = (1e-6, 1e5)


#: Order of the Pade approximant of the delay in the cross-check of the loop roots: its
#: phase error at the loop's 4.5 Hz and the largest delay here (0.2 s, w tau = 5.7 rad)
#: is below 1e-9 rad.
PADE_ORDER = 10


ENGINES = ("pinocchio", "pybullet")


def growth_engines() -> tuple[str, ...]:
    """The engines of the kicked growth-rate runs: :data:`ENGINES` and MuJoCo when it is
    installed (issue 17)."""
    from psm.validation import three_way

    return (*ENGINES, "mujoco") if three_way.mujoco_installed() else ENGINES


def kick(ctx: Context) -> tuple[tuple[float, float, float], int]:
    """The kick of every kicked loop run: force [N] on the first fine leg, for how many
    steps (stability.cases parameters ``kick_n``, ``kick_steps``)."""
    gate = ctx.gates["stability.cases"]
    return (gate.param("kick_n"), 0.0, 0.0), int(gate.param("kick_steps"))


@dataclass(frozen=True)
class Case:
    """One stability case: the pose models, the fine damping override, the gains of the
    paper's controller for it, and its three loops (a function of the delay)."""

    spec: SupportCase
    pose: PoseCase
    tag: str  # "" on the design under validation, else the other design's name
    c_f: float | None
    gains: ff.Gains
    appendix_a: LinearModel
    exact: LinearModel
    ss: StateSpace

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def label(self) -> str:
        """The case's key: its design's content and the case's name."""
        return f"{self.pose.design.content_hash}:{self.name}"

    @property
    def memo_key(self) -> str:
        return self.label


def case(ctx: Context, spec: SupportCase, design: Any = None) -> Case:
    """The case ``spec`` on the design under validation, or on ``design`` (a variant)."""
    return _case(ctx, spec, design)


@memoized
def _case(ctx: Context, spec: SupportCase, design: Any) -> Case:
    d = ctx.design if design is None else design
    tag = "" if design is None else d.name
    support = d.support_module_light if spec.light else None
    c_f = d.actuators.c_f_large if spec.large_damping else None
    pc = pose_case(ctx, d, RPY, support=support, tag="" if support is None else support.name)
    appendix_a = pc.analytic.linear if c_f is None else pc.analytic.linear.with_damping(c_f)
    exact = pc.exact if c_f is None else pc.exact.with_damping(c_f)
    out = Case(
        spec=spec,
        pose=pc,
        tag=tag,
        c_f=c_f,
        gains=ff.gains(appendix_a, "Appendix A"),
        appendix_a=appendix_a,
        exact=exact,
        ss=state_space(ctx, pc, c_f=c_f),
    )
    return out


def cases(ctx: Context) -> list[Case]:
    return [case(ctx, s) for s in SUPPORT_CASES]


def filters(ctx: Context) -> ff.Filters:
    return ff.Filters.from_control(ctx.design.control)


SOURCES = ("analytic", "exact", "pinocchio")


def loop(ctx: Context, c: Case, source: str, delay: float) -> Any:
    """The loop ``e^(-s tau) K C`` of ``source`` on the imaginary axis (``f -> (n, 3, 3)``)."""
    if source == "pinocchio":
        filt = filters(ctx)
        g = c.gains

        def k_c(f: Array) -> CArray:
            h_acc = c.ss.frequency_response(f, "base_acc", "fine_force")
            k_acc = ff.k_we(g, filt, f) / tr.laplace(f) ** 2  # on the acceleration
            return np.asarray(k_acc @ h_acc)

        return st.sampled_loop_fn(k_c, delay)
    plant = c.appendix_a if source == "analytic" else c.exact
    return st.on_axis(st.loop_fn(plant, c.gains, filters(ctx), delay))


def loop_matrix(ctx: Context, c: Case, source: str, delay: float) -> Any:
    """The paper's open-loop transfer function matrix ``e^(-s tau) C K`` (6 x 6, the loop
    broken at the measured base motion, Eq. 56) of ``source`` on the imaginary axis."""
    if source == "pinocchio":
        filt = filters(ctx)
        g = c.gains

        def c_k(f: Array) -> CArray:
            h_acc = c.ss.frequency_response(f, "base_acc", "fine_force")
            k_acc = ff.k_we(g, filt, f) / tr.laplace(f) ** 2  # on the acceleration
            return np.asarray(h_acc @ k_acc)

        return st.sampled_loop_fn(c_k, delay)
    plant = c.appendix_a if source == "analytic" else c.exact
    return st.on_axis(st.loop_matrix_fn(plant, c.gains, filters(ctx), delay))


def loop_poles(ctx: Context, c: Case, source: str) -> CArray:
    """The poles of the loop of ``source``: its plant's (Pinocchio's own linearization for
    ``pinocchio``) and the controller's, where the Nyquist grid must resolve them."""
    if source == "pinocchio":
        ctrl = np.linalg.eigvals(ff.controller_state_space(c.gains, filters(ctx)).a)
        return np.asarray(np.r_[np.linalg.eigvals(c.ss.a), ctrl], dtype=complex)
    plant = c.appendix_a if source == "analytic" else c.exact
    return st.open_loop_poles(plant, c.gains, filters(ctx))


@dataclass(frozen=True)
class Analysis:
    nyquist: st.Nyquist
    nyquist_paper: st.Nyquist
    margins: st.Margins
    #: the loop without delay: its Nyquist test and gain crossovers, whence the margin
    nyquist_0: st.Nyquist
    crossovers_0: tuple[st.Crossover, ...]
    delay_margin: float


def points(ctx: Context) -> int:
    return 2000 if ctx.quick else 4000


def analysis(ctx: Context, c: Case, source: str, delay: float | None = None) -> Analysis:
    """The loop of ``source`` at ``delay`` (default the design's): its Nyquist tests,
    margins and delay margin."""
    return _analysis(ctx, c, source, ctx.design.control.loop_delay if delay is None else delay)


@memoized
def _analysis(ctx: Context, c: Case, source: str, tau: float) -> Analysis:
    fn = loop(ctx, c, source, tau)
    lo, hi = NYQUIST_RANGE_HZ
    poles = loop_poles(ctx, c, source)
    ny = st.nyquist(fn, lo, hi, points=points(ctx), poles=poles)
    ny_paper = st.nyquist(fn, lo, hi, critical=-1.0, points=points(ctx), poles=poles)
    # the loci on the Nyquist test's range and log grid with the resonance points of the
    # loop's poles: every gain crossover of a locus (a sign change, or a peak or dip
    # between samples) is found and bisected (psm.model.stability.unit_crossings)
    grid = np.logspace(np.log10(lo), np.log10(hi), points(ctx))
    fn0 = loop(ctx, c, source, 0.0)
    ny0 = st.nyquist(fn0, lo, hi, points=points(ctx), poles=poles)
    m0 = st.margins(fn0, grid, stable=ny0.stable, stable_paper=True, poles=poles)
    dm = st.delay_margin(m0.gain_crossovers, stable_at_zero=ny0.stable)
    # the delay turns the loci without changing their modulus: the same crossovers
    m = st.margins(
        fn, grid, stable=ny.stable, stable_paper=ny_paper.stable, poles=poles,
        gain_crossovers=st.delayed(m0.gain_crossovers, tau),
    )  # fmt: skip
    return Analysis(ny, ny_paper, m, ny0, m0.gain_crossovers, dm)


@dataclass(frozen=True)
class ElementAnalysis:
    """The (1, 1) element of the paper's open-loop matrix as a scalar loop: the quantity
    the paper plots in Fig. 10 and reads against -1."""

    nyquist: st.Nyquist  # against +1
    nyquist_paper: st.Nyquist  # against -1
    margins: st.Margins


@memoized
def element_analysis(ctx: Context, c: Case, source: str) -> ElementAnalysis:
    tau = ctx.design.control.loop_delay
    fn = st.loop_element(loop_matrix(ctx, c, source, tau))
    lo, hi = NYQUIST_RANGE_HZ
    poles = loop_poles(ctx, c, source)
    ny = st.nyquist(fn, lo, hi, points=points(ctx), poles=poles)
    ny_paper = st.nyquist(fn, lo, hi, critical=-1.0, points=points(ctx), poles=poles)
    grid = np.logspace(-2, 4, points(ctx))  # as analysis(): brackets every crossover
    m = st.margins(fn, grid, stable=ny.stable, stable_paper=ny_paper.stable)
    return ElementAnalysis(ny, ny_paper, m)


def verdict(stable: bool) -> str:
    return "stable" if stable else "unstable"


def unstable_delay(ctx: Context, name: str = "LSM", design: Any = None) -> float:
    """The delay of the run of case ``name`` (on the design under validation, or on
    ``design``) that must grow: the growth-rate gate's ``unstable_delay_factor`` times its
    delay margin ``tau`` (exact plant), or, where the loop is stable again before that, the
    geometric middle of its first unstable interval (from ``tau`` to the first crossing
    delay after which the Nyquist test says stable: a delay only turns the loci, so a
    loop can come back); rounded to 10 ms where that stays inside, else to 1 ms."""
    return _unstable_delay(ctx, case(ctx, next(s for s in SUPPORT_CASES if s.name == name), design))


@memoized
def _unstable_delay(ctx: Context, c: Case) -> float:
    a = analysis(ctx, c, "exact")
    dm = a.delay_margin
    if not np.isfinite(dm) or dm <= 0.0:
        raise ParameterError(
            f"{c.label} delay margin", dm, "no finite positive margin: no unstable run to make"
        )
    far = ctx.gates["stability.growth_rate"].param("unstable_delay_factor") * dm
    back = unstable_until(
        ctx, partial(loop, ctx, c, "exact"), a.crossovers_0, dm, far, loop_poles(ctx, c, "exact")
    )
    return float(inside(dm, back, min(far, float(np.sqrt(dm * back)))))


def unstable_until(
    ctx: Context, loop_at: Any, crossovers_0: tuple[st.Crossover, ...], margin: float,
    far: float, poles: CArray,
) -> float:  # fmt: skip
    """Where the first unstable interval of a loop ends [s]: the first delay after its
    ``margin`` at which a root reaches the imaginary axis and after which the Nyquist test
    (of ``loop_at(delay)``, between that crossing and the next: a decided verdict) says
    stable; infinite if none does before ``far``."""
    crossings = st.crossing_delays(crossovers_0, 2.0 * far)
    later = crossings[crossings > margin * (1.0 + 1e-9)]
    lo, hi = NYQUIST_RANGE_HZ
    for t, nxt in itertools.pairwise(np.r_[later, 2.0 * far]):
        if t >= far:
            break
        probe = float(np.sqrt(t * nxt))
        if st.nyquist(loop_at(probe), lo, hi, points=points(ctx), poles=poles).stable:
            return float(t)
    return np.inf


def inside(lo: float, hi: float, d: float) -> float:
    """``d`` [s] rounded to 10 ms where that stays inside ``(lo, hi)``, else to 1 ms, else
    as it is."""
    for digits in (2, 3):
        if lo < round(d, digits) < hi:
            return float(round(d, digits))
    return d


def unstable_case(ctx: Context) -> str | None:
    """The case whose run beyond its delay margin must grow: the one with the smallest
    finite positive delay margin (exact plant; the LSM on the reference design), None if
    every case is stable for any delay (or unstable without one)."""
    margins = {s.name: analysis(ctx, case(ctx, s), "exact").delay_margin for s in SUPPORT_CASES}
    finite = {n: v for n, v in margins.items() if np.isfinite(v) and v > 0.0}
    return min(finite, key=lambda n: finite[n]) if finite else None


def growth_runs(ctx: Context) -> list[tuple[str, float]]:
    """(case, delay) of the runs whose growth rates are measured: the four cases at the
    design's delay and :func:`unstable_case` beyond its delay margin."""
    tau = ctx.design.control.loop_delay
    out = [(s.name, tau) for s in SUPPORT_CASES]
    name = unstable_case(ctx)
    return out if name is None else [*out, (name, unstable_delay(ctx, name))]


def unstable_seconds(ctx: Context, name: str, delay: float, design: Any = None) -> float:
    """The shortest record [s] whose fitted second half resolves the rightmost root of
    the case ``name`` at ``delay`` (on ``design``, default the design under validation):
    at least ``min_growth`` e-folds of its rate and ``min_periods`` periods of its
    frequency, at most ``max_seconds`` (``max_seconds_quick``): the growth-rate gate's
    parameters."""
    gate = ctx.gates["stability.growth_rate"]
    c = case(ctx, next(s for s in SUPPORT_CASES if s.name == name), design)
    r0 = prediction(ctx, c, delay).roots[0]
    window = max(
        gate.param("min_growth") / max(abs(r0.real), 1e-300),
        gate.param("min_periods") * 2 * np.pi / abs(r0.imag),
    )
    cap = gate.param("max_seconds_quick" if ctx.quick else "max_seconds")
    return float(min(2.0 * window, cap))


@dataclass(frozen=True)
class Prediction:
    roots: CArray  # roots of det(E - L) (Newton from the Pade poles), rightmost first
    pade: CArray  # the Pade realization's poles they came from
    discrete: dict[complex, complex]  # root -> the stepped loop's pole near it


@memoized
def prediction(ctx: Context, c: Case, delay: float) -> Prediction:
    filt = filters(ctx)
    fn = st.loop_fn(c.exact, c.gains, filt, delay)
    ctrl = st.series(ff.controller_state_space(c.gains, filt), st.pade_delay(delay, PADE_ORDER, 3))
    poles = st.closed_loop_poles(st.realization(c.exact), ctrl)
    poles = poles[(poles.real > ctx.gates["stability.growth_rate"].param("leftmost"))
                  & (np.abs(poles) > 0.5)]  # fmt: skip
    roots = st.loop_roots(fn, poles)
    dt = stability_dt(ctx.design)
    dctrl = ff.DiscreteFeedforward(c.gains, ctx.design.control, dt)
    phi, *_ = cl.discrete_loop(c.ss, dctrl, dt, 1)
    ns = phi.shape[0] - 3
    steps = round(delay / dt)
    discrete = {
        complex(r): st.discrete_root(phi[:ns, :ns], phi[:ns, ns:], phi[ns:, :ns], steps, r, dt)
        for r in roots
    }
    return Prediction(roots=roots, pade=poles, discrete=discrete)


def stability_seconds(ctx: Context, name: str, delay: float, design: Any = None) -> float:
    """A stability run's length [s]: :data:`STABILITY_SECONDS` at the design's delay;
    beyond the margin :data:`UNSTABLE_SECONDS` (half in a quick run), or longer where the
    design's rightmost root needs it (:func:`unstable_seconds`)."""
    if delay == ctx.design.control.loop_delay:
        return STABILITY_SECONDS

    least = UNSTABLE_SECONDS / 2 if ctx.quick else UNSTABLE_SECONDS
    return max(least, unstable_seconds(ctx, name, delay, design))


def stability_job(ctx: Context, name: str, delay: float, design: Any = None) -> PyBulletJob:
    """The stability case ``name`` (OSM, LSM, LDOSM, LDLSM) with the paper's controller
    and ``delay`` [s] in the loop, from rest after a kick of the first fine leg; on the
    design under validation or on ``design`` (a variant)."""
    from psm.paper import SUPPORT_CASES

    c = case(ctx, next(s for s in SUPPORT_CASES if s.name == name), design)
    d = ctx.design if design is None else design
    dt = stability_dt(d)
    n = round(stability_seconds(ctx, name, delay, design) / dt)
    fine = [f"{leg}_slide" for leg in c.pose.pin.leg_names[3:]]
    support = d.support_module_light if c.spec.light else None
    if design is None and support is None:
        urdf = ctx.urdf_path
    else:
        urdf = ctx.urdf_for(d, support, "" if support is None else support.name)
    return _kicked_loop_job(
        ctx, f"{n * dt:g} s of the {name} loop{' of ' + c.tag if c.tag else ''}, delay "
        f"{delay * 1e3:.0f} ms", urdf, c.pose.analytic.coarse, n, dt, c.gains, d.control,
        delay, None if c.c_f is None else dict.fromkeys(fine, c.c_f),
    )  # fmt: skip


def _kicked_loop_job(
    ctx: Context,
    label: str,
    urdf: Any,
    coarse: Array,
    steps: int,
    dt: float,
    gains: Any,
    control: Any,
    delay: float,
    damping: dict[str, float] | None,
) -> PyBulletJob:
    """A run of the loop with the paper's controller (``gains``) and ``delay`` [s] in
    it, no disturbance, from rest after the kick of
    :func:`kick` on the first fine leg."""

    return PyBulletJob(
        label=label,
        urdf=str(urdf),
        coarse=coarse,
        wrench=np.zeros((steps, 6)),
        dt=dt,
        settle_damping=ctx.settle_damping,
        point=np.zeros(3),
        controller=ControllerSpec(
            gains, control, dt, False,
            delay_steps=round(delay / dt), kick=kick(ctx)[0], kick_steps=kick(ctx)[1],
        ),
        damping=damping,
    )  # fmt: skip


def _stability(ctx: Context, engine: str, name: str, delay: float, design: Any) -> TimeHistory:
    job = stability_job(ctx, name, delay, design)
    if engine == "pybullet":
        return run_pybullet_job(job)
    from psm.engines.pinocchio_sim import Simulator
    from psm.paper import SUPPORT_CASES

    c = case(ctx, next(s for s in SUPPORT_CASES if s.name == name))
    if engine == "mujoco":  # the job's URDF, coarse lengths, damping, step and kick
        from psm.engines import mujoco_dynamics as md
        from psm.engines.mujoco import MujocoModel

        mm = MujocoModel(job.urdf, fixed_support=False, locked_coarse=job.coarse, dt=job.dt)
        qpos = mm.solve_closed_loop(np.zeros(3)).qpos
        return md.run(mm, qpos, job.wrench, controller=job.spec().build(), damping=job.damping)
    sim = Simulator(c.pose.pin, c.pose.q, damping=job.damping)
    return sim.run(job.wrench, dt=job.dt, controller=job.spec().build())


def stability(ctx: Context, engine: str, name: str, delay: float, design: Any = None) -> Need:
    """The stability case ``name`` with ``delay`` [s] in the loop (:func:`stability_job`)
    in ``engine`` (``pinocchio``, ``pybullet``, ``mujoco``); on a variant ``design`` in
    PyBullet only."""
    if engine not in (*ENGINES, "mujoco") or (engine != "pybullet" and design is not None):
        raise ValueError(f"{engine!r}: only PyBullet runs a variant design")
    of = "" if design is None else f" of {design.name}"
    return Need(
        engine, _stability, (engine, name, delay, design),
        f"{engine}: the {name} loop{of}, delay {delay * 1e3:.0f} ms",
    )  # fmt: skip


def stability_run(
    ctx: Context, engine: str, name: str, delay: float, design: Any = None
) -> TimeHistory:
    return ctx.result(stability(ctx, engine, name, delay, design))


def growth_needs(ctx: Context) -> list[Need]:
    """Every run of :func:`growth_runs` in every engine of :func:`growth_engines` (the
    unstable one's delay from the loop's delay margin: planned from the analytic
    model)."""
    return [stability(ctx, e, n, d) for n, d in growth_runs(ctx) for e in growth_engines()]


def time_verdict(ctx: Context, h: TimeHistory) -> dict[str, Any]:
    """Grows or decays: the largest applied fine force in the record's last
    ``verdict_window`` (a fraction, stability.cases parameters) against its first, after
    the kick."""
    gate = ctx.gates["stability.cases"]
    f = np.abs(h.fine_force[int(gate.param("kick_steps")) :])
    q = max(1, round(len(f) * gate.param("verdict_window")))
    ratio = float(f[-q:].max() / f[:q].max())
    return {"end_over_start": ratio, "verdict": "stable" if ratio < 1.0 else "unstable"}


def fmt_delay(v: float) -> str:
    return "infinite" if not np.isfinite(v) else f"{v * 1e3:.1f} ms"
