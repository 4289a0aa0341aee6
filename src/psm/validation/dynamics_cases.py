"""Per-orientation computations shared by the dynamics and transmissibility claims:
the analytic model (Appendix A), Pinocchio's exact matrices at the same closed
configuration, the analytic model rebuilt on those exact matrices, and Pinocchio's own
linearization. Everything is cached in the run's context."""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.appendix_a import LegMatrices
from psm.calibration import TEST_ORIENTATIONS_DEG
from psm.design import Design, SupportModule
from psm.dynamics import LinearModel, PoseModel, appendix_a_model
from psm.engines import pinocchio_dynamics as pd
from psm.support import support_matrices
from psm.validation.context import Context

Array = NDArray[np.float64]

__all__ = ["TEST_ORIENTATIONS_DEG", "PoseCase", "exact_legs", "pose_case", "state_space"]


@dataclass(frozen=True)
class PoseCase:
    key: str
    design: Design
    rpy_deg: tuple[float, float, float]
    analytic: PoseModel  # Appendix A
    pin: Any  # PinocchioModel of the design (and support module)
    q: Array  # Pinocchio closed configuration, every actuator in place
    reduced: Array  # exact mass matrix in (d_f, q_b, x_m), coarse locked
    exact: LinearModel  # the analytic model on the exact matrices


def exact_legs(pin: Any, q: Array) -> LegMatrices:
    """Exact leg blocks of Eq. 21 from Pinocchio: the leg-only reduced mass matrix in
    ``(q_p, q_b)`` with the coarse legs rigid (Appendix A's convention for locked legs)."""
    m, _ = pd.reduced_mass_matrix(pin, q, "platform", bodies="legs", coarse="rigid")
    return LegMatrices(m_a=m[:6, :6], m_b=m[6:12, 6:12], m_ab=m[:6, 6:12])


def _support_key(support: SupportModule | None) -> str:
    return "osm" if support is None else support.name


def pose_case(
    ctx: Context,
    design: Design,
    rpy_deg: tuple[float, float, float],
    *,
    support: SupportModule | None = None,
    tag: str = "",
) -> PoseCase:
    key = f"pose:{design.name}:{tag or _support_key(support)}:{rpy_deg}"
    if key in ctx.cache:
        return ctx.cache[key]
    analytic = appendix_a_model(design, np.radians(rpy_deg), support=support)
    pin = ctx.pinocchio_for(design, support, tag)
    state = pin.solve_closed_loop(np.r_[analytic.coarse, 0.0, 0.0, 0.0])
    reduced, _ = pd.reduced_mass_matrix(pin, state.q, "fine")
    sm = support_matrices(design, support)
    exact_support = replace(sm, m_b12=reduced[3:9, 9:], m_b22=reduced[9:, 9:])
    exact = replace(
        analytic.linear,
        m_ef=reduced[:3, :3],
        m_efb=reduced[:3, 3:9],
        m_eb=reduced[3:9, 3:9],
        support=exact_support,
    )
    case = PoseCase(
        key=key,
        design=design,
        rpy_deg=rpy_deg,
        analytic=analytic,
        pin=pin,
        q=state.q,
        reduced=reduced,
        exact=exact,
    )
    ctx.cache[key] = case
    return case


def state_space(ctx: Context, case: PoseCase, *, c_f: float | None = None) -> pd.StateSpace:
    """Pinocchio's linearization at the case's pose, coarse legs locked; ``c_f``
    overrides the fine-leg damping [N*s/m]."""
    key = f"ss:{case.key}:{c_f}"
    if key not in ctx.cache:
        coarse = [f"{n}_slide" for n in case.pin.leg_names[:3]]
        locked, q = case.pin.locked(coarse, case.q)
        damping = None if c_f is None else {f"{n}_slide": c_f for n in case.pin.leg_names[3:]}
        ctx.cache[key] = pd.linearize(locked, q, damping=damping)
    return ctx.cache[key]
