"""Per-orientation models shared by the dynamics, transmissibility and time-domain claims:
the analytic model (Appendix A), the exact analytic model (:mod:`psm.kinetic`, from the
design alone: no URDF read), Pinocchio's closed configuration at the same pose, the
analytic model on Pinocchio's exact reduced matrices (``pinocchio_exact``), and Pinocchio's
own linearization.
Pinocchio's models are built by the engine adapter (:mod:`psm.engines.pinocchio_dynamics`);
this module only caches them in the run's context."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.design import Design, SupportModule, content_hash
from psm.dynamics import LinearModel, PoseModel, appendix_a_model
from psm.engines import pinocchio_dynamics as pd
from psm.kinetic import exact_model_at
from psm.statespace import StateSpace
from psm.validation.context import Context

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PoseCase:
    key: str
    design: Design
    rpy_deg: tuple[float, float, float]
    analytic: PoseModel  # Appendix A
    pin: Any  # PinocchioModel of the design (and support module)
    q: Array  # Pinocchio closed configuration, every actuator in place
    exact: LinearModel  # Eq. 25 with the exact matrices from the design (psm.kinetic)
    pinocchio_exact: LinearModel  # Eq. 25 with every matrix from Pinocchio (coarse locked)


def pose_case(
    ctx: Context,
    design: Design,
    rpy_deg: tuple[float, float, float],
    *,
    support: SupportModule | None = None,
    tag: str = "",
) -> PoseCase:
    key = f"pose:{content_hash(design, support)}:{rpy_deg}"
    if key in ctx.cache:
        return ctx.cache[key]
    analytic = appendix_a_model(design, np.radians(rpy_deg), support=support)
    pin = ctx.pinocchio_for(design, support, tag)
    state = pin.solve_closed_loop(np.r_[analytic.coarse, 0.0, 0.0, 0.0])
    case = PoseCase(
        key=key,
        design=design,
        rpy_deg=rpy_deg,
        analytic=analytic,
        pin=pin,
        q=state.q,
        exact=exact_model_at(design, analytic.pose, support=support).linear,
        pinocchio_exact=pd.exact_linear_model(pin, state.q),
    )
    ctx.cache[key] = case
    return case


def state_space(ctx: Context, case: PoseCase, *, c_f: float | None = None) -> StateSpace:
    """Pinocchio's linearization at the case's pose, coarse legs locked; ``c_f``
    overrides the fine-leg damping [N*s/m]."""
    key = f"ss:{case.key}:{c_f}"
    if key not in ctx.cache:
        ctx.cache[key] = pd.locked_linearization(case.pin, case.q, c_f=c_f)
    return ctx.cache[key]
