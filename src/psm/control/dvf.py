"""Decentralized relative-velocity feedback (DVF, "direct velocity feedback") on the fine
legs (Preumont, "Vibration Control of Active Structures", 3rd ed., 2011, Sec. 7.5): each
voice coil driven from its own leg's relative velocity (:mod:`psm.model.sensors`,
``fine_velocity``):

    F_f,i = -c d_f,i'                                                                (DVF)

An active damper across each leg: the loop is the passive plant with ``C_f + c E``
(:meth:`psm.model.dynamics.LinearModel.with_damping`, which the test checks it against).
It damps the fine-leg modes at the cost of isolation above them: a damper across the
isolator transmits ``c s`` where the spring alone falls off (the transmissibility's slope
above the modes goes from -40 to -20 dB per decade), the trade IFF avoids.

Design (:func:`design`): ``c`` [N*s/m] the smallest gain that gives every fine-leg mode of
the closed loop the damping ratio :data:`psm.control.decentralized.DAMPING`
(:func:`psm.control.decentralized.gain_for_damping`, over 1 to 1e5 N*s/m).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.control import decentralized as dc
from psm.control.base import FORCES, DiscreteStateSpace, LinearController
from psm.control.decentralized import DAMPING
from psm.errors import ParameterError
from psm.model.dynamics import LinearModel
from psm.signals.statespace import StateSpace

CArray = NDArray[np.complex128]

#: What the controller reads.
MEASURED = "fine_velocity"
#: The search range of the gain [N*s/m].
GAIN_BOUNDS = (1.0, 1e5)


@dataclass(frozen=True)
class Dvf:
    """The DVF design: gain ``c`` [N*s/m] and the smallest damping ratio of the fine-leg
    modes it gives (``damping``)."""

    c: float
    damping: float = float("nan")

    def state_space(self) -> StateSpace:
        return state_space(self.c)

    def transmissibility(self, model: LinearModel, freq_hz: ArrayLike) -> CArray:
        return dc.transmissibility(model, self.state_space(), MEASURED, freq_hz)

    def controller(self, dt: float) -> LinearController:
        """The DVF in the engines' loop at the step ``dt`` [s]: ``F_k = -c d_k'`` on the
        sampled fine velocity (static: no discretization)."""
        r = DiscreteStateSpace(
            np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((3, 0)), -self.c * np.eye(3), dt,
            ((MEASURED, 3),), FORCES,
        )  # fmt: skip
        return LinearController(r)


def state_space(c: float) -> StateSpace:
    """``F_f = -c d_f'`` (no state)."""
    if not (np.isfinite(c) and c >= 0.0):
        raise ParameterError("DVF gain", c, "must be finite and >= 0 [N*s/m]")
    return StateSpace(
        a=np.zeros((0, 0)), b=np.zeros((0, 3)), c=np.zeros((3, 0)), d=-c * np.eye(3),
        inputs=((MEASURED, 3),), outputs=(("fine_force", 3),), states=(),
    )  # fmt: skip


def design(model: LinearModel) -> Dvf:
    """The DVF of the module docstring for ``model``."""
    c = dc.gain_for_damping(model, state_space, MEASURED, GAIN_BOUNDS, DAMPING)
    return Dvf(c=c, damping=dc.least_damping(model, state_space(c), MEASURED))
