"""The paper's feedforward controller (Eq. 47-55) as the feedforward claims see it: its
three variants per orientation (the paper's gains on Appendix A, exact gains, the ideal
controller without filters), the closed loop in the analytic model and in Pinocchio's
linear model, the H1 identification per support wrench, and the time-domain settings
(the settled window of a record, its RMS) shared by the frequency- and time-domain
claims.

A user's controller (``[control] controller``) takes the paper's place: one that reads
the base motion alone per unit base motion, as the paper's; one that reads the fine legs
closed through the leg sensors by :mod:`psm.validation.controller_loops`, as the shipped
IFF and DVF are (:func:`leg_loops`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.control import feedforward as ff
from psm.control import loop as cl
from psm.engines import pinocchio_dynamics as pd
from psm.model import transmissibility as tr
from psm.model.sensors import sensed_realization
from psm.model.support import body_com_in_base
from psm.signals import jitter
from psm.signals.excitation import at_base_origin
from psm.signals.timedomain import TimeHistory
from psm.validation import controller_loops as cls
from psm.validation import runs
from psm.validation.claims_transmissibility import (
    BAND,
)
from psm.validation.context import Context
from psm.validation.durations import segment_seconds
from psm.validation.dynamics_cases import pose_case, state_space
from psm.validation.identification import H1Estimate, h1
from psm.validation.loop_grids import grid as grid
from psm.validation.loop_grids import in_band as in_band
from psm.validation.loop_grids import parseval_grid as parseval_grid
from psm.validation.work import memoized

Array = NDArray[np.float64]


CArray = NDArray[np.complex128]


ENGINES = ("pinocchio", "pybullet")


Rpy = tuple[float, float, float]


#: The gate whose parameters are the thresholds of every time-domain feedforward claim
#: (``settle_fraction``, ``closure_margin``, ``power_falloff``; their reasons there).
TIME_DOMAIN_GATE = "feedforward.rms_rejection_pct"


def method_param(ctx: Context, name: str) -> float:
    """A threshold of the time-domain feedforward claims, from :data:`TIME_DOMAIN_GATE`."""
    return ctx.gates[TIME_DOMAIN_GATE].param(name)


def settle_fraction(ctx: Context) -> float:
    """The fraction of a record dropped before its RMS is taken (the suspension modes'
    decay; gates.toml)."""
    return method_param(ctx, "settle_fraction")


@dataclass
class Loop:
    """Per orientation: passive and active transmissibility on ``freq`` from each model."""

    rpy_deg: tuple[float, float, float]
    freq: Array
    passive: dict[str, CArray]  # "paper model", "exact"
    active: dict[str, CArray]
    pinocchio_passive: CArray


def controllers(ctx: Context, case: Any) -> dict[str, tuple[ff.Gains, ff.Filters | None]]:
    filters = ff.Filters.from_control(ctx.design.control)
    g_paper = ff.gains(case.analytic.linear, "Appendix A")
    g_exact = ff.gains(case.exact, "exact")
    return {"paper": (g_paper, filters), "exact": (g_exact, filters), "ideal": (g_exact, None)}


def pinocchio_closed_loop(ss: Any, h: CArray, k_acc: CArray) -> CArray:
    """The active transmissibility of Pinocchio's linear model with ``F_f = K a_b``
    closed around its own frequency responses ``h`` (all outputs, all inputs): with the
    measured acceleration ``a = H_aw w + H_au u``, ``u = (E - K H_au)^-1 K H_aw w``, and
    ``G_P = (H_tw + H_tu U)(H_bw + H_bu U)^-1`` (platform, base per wrench). The loop is
    closed in the frequency domain on Pinocchio's responses, not through Eq. 25-50;
    :meth:`psm.signals.statespace.StateSpace.feedback` closes it in state space to the same
    numbers (tests)."""
    w, u = ss.input("wrench"), ss.input("fine_force")
    th, b, a = ss.output("platform"), ss.output("base"), ss.output("base_acc")
    gain = np.linalg.solve(np.eye(3) - k_acc @ h[:, a, u], k_acc @ h[:, a, w])
    theta = h[:, th, w] + h[:, th, u] @ gain
    base = h[:, b, w] + h[:, b, u] @ gain
    return np.asarray(theta @ np.linalg.inv(base))


def controller_response(g: ff.Gains, filters: ff.Filters | None, f: Array) -> CArray:
    return ff.k_wop(g, f) if filters is None else ff.k_we(g, filters, f)


def user_controller(design: Any, case: Any, rpy_deg: Rpy) -> Any:
    """The user's controller of ``design`` (``[control] controller``) built for ``case``
    (:func:`psm.control.user.build`, checked), or ``None`` for the paper's."""
    if design.control.controller is None:
        return None
    from psm.control.user import Setting, build

    lo, hi = design.actuators.fine_stroke
    dt = design.disturbance.time_step
    setting = Setting(
        f"{rpy_deg} deg", case.analytic.linear, case.exact, design.control, dt, min(-lo, hi)
    )
    return build(design.control.controller, setting)


def user_response(design: Any, case: Any, rpy_deg: Rpy, f: Array) -> CArray | cls.Gains | None:
    """The user's controller of ``design`` at ``case`` as the engines run it, or ``None``
    for the paper's: per unit base motion (n, 3, 6) for one that reads only the base
    motion (:func:`psm.control.loop.sampled_response`: held force, averaged acceleration,
    below the Nyquist frequency); for one that reads a fine leg, its ``K_b``, ``K_d`` of
    :func:`psm.validation.controller_loops.sampled_gains`, to be closed through the leg
    sensors (:func:`leg_loops`). A group neither loop closes is a
    :class:`~psm.errors.ControllerError` (:func:`psm.validation.controller_loops.reads_legs`)."""
    ctrl = user_controller(design, case, rpy_deg)
    if ctrl is None:
        return None
    if cls.reads_legs(ctrl):
        return cls.sampled_gains(ctrl, f)
    return cl.sampled_response(ctrl, f)


def leg_loops(ctx: Context, case: Any, k: cls.Gains, f: Array) -> dict[str, CArray]:
    """The active transmissibility of a controller reading the fine legs (``k`` of
    :func:`user_response`), by :func:`psm.validation.controller_loops.close` around the
    Appendix A model and the exact one with their leg sensors
    (:func:`psm.model.sensors.sensed_realization`) and around Pinocchio's linearization
    (:func:`psm.validation.controller_loops.case_plants`): the entries ``paper model``,
    ``paper controller`` and ``pinocchio paper`` of :attr:`Loop.active`."""
    model = cls.plant_from(sensed_realization(case.analytic.linear), f)
    plants = cls.case_plants(ctx, case, f)
    return {
        "paper model": cls.close(model, k).transmissibility,
        "paper controller": cls.close(plants["analytic"], k).transmissibility,
        "pinocchio paper": cls.close(plants["pinocchio"], k).transmissibility,
    }


def loop(ctx: Context, rpy_deg: tuple[float, float, float], design: Any = None) -> Loop:
    """The passive and active transmissibilities at the orientation from every source
    (on ``design``, default the run's)."""
    return _loop(ctx, rpy_deg, ctx.design if design is None else design)


@memoized
def _loop(ctx: Context, rpy_deg: tuple[float, float, float], design: Any) -> Loop:
    f = grid(ctx)
    case = pose_case(ctx, design, rpy_deg)
    ss = state_space(ctx, case)
    ctrl = controllers(ctx, case)
    g_paper, filters = ctrl["paper"]
    k_user = user_response(design, case, rpy_deg, f)
    h = ss.frequency_response(f)
    s2 = tr.laplace(f) ** 2
    if isinstance(k_user, cls.Gains):  # a user's controller reading the fine legs
        own = leg_loops(ctx, case, k_user, f)
    else:
        k_paper = controller_response(g_paper, filters, f) if k_user is None else k_user
        own = {
            "paper model": ff.active_transmissibility(case.analytic.linear, k_paper, f),
            "paper controller": ff.active_transmissibility(case.exact, k_paper, f),
            # the controller acts on the measured acceleration
            "pinocchio paper": pinocchio_closed_loop(ss, h, k_paper / s2),
        }
    active = {
        "paper model": own["paper model"],
        "paper controller": own["paper controller"],
        "exact gains": ff.active_transmissibility(
            case.exact, controller_response(*ctrl["exact"], f), f
        ),
        "ideal, Appendix A": ff.active_transmissibility(
            case.analytic.linear, ff.k_wop(g_paper, f), f
        ),
        "ideal, exact": ff.active_transmissibility(
            case.exact, controller_response(*ctrl["ideal"], f), f
        ),
    }
    for name, (g, filt) in ctrl.items():
        if name == "paper":
            active["pinocchio paper"] = own["pinocchio paper"]
        else:
            k_acc = controller_response(g, filt, f) / s2
            active[f"pinocchio {name}"] = pinocchio_closed_loop(ss, h, k_acc)
    return Loop(
        rpy_deg=rpy_deg,
        freq=f,
        passive={"paper model": tr.g_p(case.analytic.linear, f), "exact": tr.g_p(case.exact, f)},
        active=active,
        pinocchio_passive=pd.transmissibility(ss, f),
    )


def identify_per_wrench(
    ctx: Context, h: TimeHistory, rpy_deg: tuple[float, float, float]
) -> H1Estimate:
    """Multi-input H1 of platform rotation (3) and base motion (6) per support wrench
    (moved to the base origin), on the band of Fig. 8. The wrench is known exactly, so
    the coherence stays high down to the lowest bins, unlike an estimate from the
    measured base motion; ``G_P`` is then ``H_theta H_base^-1`` (as
    :func:`psm.engines.pinocchio_dynamics.transmissibility`)."""
    w = runs.excitation(ctx, rpy_deg).wrench[: h.samples]
    u = at_base_origin(w, body_com_in_base(ctx.design))
    nperseg = round(segment_seconds(ctx.quick) / h.dt)
    est = h1(u, np.hstack([h.platform, h.base]), fs=1.0 / h.dt, nperseg=nperseg)
    return est.within(*BAND)


def record_window(ctx: Context, h: TimeHistory, samples: int | None = None) -> slice:
    n = h.samples if samples is None else samples
    return slice(round(settle_fraction(ctx) * n), n)


def record_rms(ctx: Context, h: TimeHistory, samples: int | None = None) -> Array:
    return jitter.rms(h.platform[record_window(ctx, h, samples)])


def closure_term(ctx: Context, runs_: list[TimeHistory], rms: float) -> float:
    """The largest closure error measured in ``runs_`` (times ``closure_margin``: the runs
    sample it every few hundred steps, gates.toml) turned into a rotation over the
    smallest platform joint radius, relative to ``rms``."""
    radius = float(np.min(np.linalg.norm(ctx.design.platform_points, axis=1)))
    margin = method_param(ctx, "closure_margin")
    return margin * max(h.closure_error for h in runs_) / radius / rms
