"""Per-orientation models shared by the dynamics, transmissibility and time-domain claims:
the analytic model (Appendix A), the exact analytic model (:mod:`psm.model.kinetic`, from the
design alone: no URDF read), Pinocchio's closed configuration at the same pose, the
analytic model on Pinocchio's exact reduced matrices (``pinocchio_exact``), and Pinocchio's
own linearization.
Pinocchio's models are built by the engine adapter (:mod:`psm.engines.pinocchio_dynamics`);
this module only memoizes them on the run's context (by content)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.design import Design, SupportModule, content_hash
from psm.engines import pinocchio_dynamics as pd
from psm.model.dynamics import LinearModel, PoseModel, appendix_a_model
from psm.model.kinetic import exact_model_at
from psm.signals.statespace import StateSpace
from psm.validation.context import Context
from psm.validation.work import memoized

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PoseCase:
    key: str  # the design's and support module's content and the orientation
    design: Design
    rpy_deg: tuple[float, float, float]
    analytic: PoseModel  # Appendix A
    pin: Any  # PinocchioModel of the design (and support module)
    q: Array  # Pinocchio closed configuration, every actuator in place
    exact: LinearModel  # Eq. 25 with the exact matrices from the design (psm.model.kinetic)
    pinocchio_exact: LinearModel  # Eq. 25 with every matrix from Pinocchio (coarse locked)

    @property
    def memo_key(self) -> str:
        return self.key


def pose_case(
    ctx: Context,
    design: Design,
    rpy_deg: tuple[float, float, float],
    *,
    support: SupportModule | None = None,
    tag: str = "",
) -> PoseCase:
    """The models of ``design`` (on ``support``, None: its own) at ``rpy_deg``."""
    return _pose_case(ctx, design, rpy_deg, support, tag)


@memoized
def _pose_case(
    ctx: Context,
    design: Design,
    rpy_deg: tuple[float, float, float],
    support: SupportModule | None,
    tag: str,
) -> PoseCase:
    analytic = appendix_a_model(design, np.radians(rpy_deg), support=support)
    pin = ctx.pinocchio_for(design, support, tag)
    state = pin.solve_closed_loop(np.r_[analytic.coarse, 0.0, 0.0, 0.0])
    return PoseCase(
        key=f"pose:{content_hash(design, support)}:{rpy_deg}",
        design=design,
        rpy_deg=rpy_deg,
        analytic=analytic,
        pin=pin,
        q=state.q,
        exact=exact_model_at(design, analytic.pose, support=support).linear,
        pinocchio_exact=pd.exact_linear_model(pin, state.q),
    )


@memoized
def _state_space(ctx: Context, case: PoseCase, c_f: float | None) -> StateSpace:
    return pd.locked_linearization(case.pin, case.q, c_f=c_f)


def state_space(ctx: Context, case: PoseCase, *, c_f: float | None = None) -> StateSpace:
    """Pinocchio's linearization at the case's pose, coarse legs locked; ``c_f``
    overrides the fine-leg damping [N*s/m]."""
    return _state_space(ctx, case, c_f)
