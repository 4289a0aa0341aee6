"""Decentralized feedback on the fine legs in the analytic model: the loop of a continuous
controller from one fine-leg measurement (:mod:`psm.model.sensors`) to the fine forces,
its transmissibility, and the gain design shared by :mod:`psm.control.iff` and
:mod:`psm.control.dvf`.

The closed loop is :meth:`psm.signals.statespace.StateSpace.feedback` of the sensed
realization (Eq. 25 with the leg sensors), the support module free; its transmissibility
is the platform rotation per base motion, ``H_theta,w H_base,w^-1`` (as
:func:`psm.model.transmissibility.g_p_from_wrench` for the passive plant). The fine-leg
suspension modes are the plant's poles in :data:`MODE_BAND` times the band of the passive
ones (the array and support modes lie below it).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from psm.errors import ParameterError
from psm.model import stability as st
from psm.model.dynamics import LinearModel
from psm.model.sensors import sensed_realization
from psm.signals.statespace import StateSpace

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]

#: The fine-leg modes: the passive poles between these frequencies [Hz] (the reference's
#: three at 4.35, 4.35, 6.07 Hz; its array modes at 0.45-1.2 Hz), and the closed loop's
#: within (1/2, 2) times the passive band.
MODE_BAND = (2.0, 50.0)
#: The damping ratio the shipped designs give the least damped fine-leg mode [-]: the
#: passive 0.63 % of the reference's 4.3 Hz modes raised 32 times, so that their resonant
#: peak (``1 / (2 zeta)``) falls by 30 dB, a factor beyond the 10 the issue asks of the
#: residual there, while the gain stays the smallest that does it.
DAMPING = 0.2


def closed_loop(model: LinearModel, controller: StateSpace, measured: str) -> StateSpace:
    """The sensed plant of ``model`` with ``controller`` from ``measured`` to the fine forces."""
    return sensed_realization(model).feedback(controller, "fine_force", measured)


def transmissibility(
    model: LinearModel, controller: StateSpace, measured: str, freq_hz: ArrayLike
) -> CArray:
    """Platform rotation per base motion with the loop closed, (n, 3, 6)."""
    loop = closed_loop(model, controller, measured)
    theta = loop.frequency_response(freq_hz, "platform", "wrench")
    base = loop.frequency_response(freq_hz, "base", "wrench")
    return np.asarray(theta @ np.linalg.inv(base))


def fine_modes(model: LinearModel) -> CArray:
    """The passive fine-leg suspension modes (poles, upper half plane) [rad/s]."""
    p = np.linalg.eigvals(st.realization(model).a)
    f = np.abs(p) / (2 * np.pi)
    return np.asarray(p[(p.imag > 0) & (f > MODE_BAND[0]) & (f < MODE_BAND[1])])


def least_damping(model: LinearModel, controller: StateSpace, measured: str) -> float:
    """The smallest damping ratio of the closed loop's oscillatory poles within (1/2, 2)
    times the band of the passive fine-leg modes (1.0 if none is left oscillatory there)."""
    passive = np.abs(fine_modes(model))
    lo, hi = 0.5 * passive.min(), 2.0 * passive.max()
    p = np.linalg.eigvals(closed_loop(model, controller, measured).a)
    p = p[(p.imag > 1e-9 * np.abs(p)) & (np.abs(p) > lo) & (np.abs(p) < hi)]
    return float(np.min(-p.real / np.abs(p))) if p.size else 1.0


def gain_for_damping(
    model: LinearModel,
    make: Callable[[float], StateSpace],
    measured: str,
    bounds: tuple[float, float],
    target: float,
) -> float:
    """The smallest gain in ``bounds`` at which :func:`least_damping` of ``make(gain)``
    reaches ``target``: the first of 61 logarithmic grid points that does, then Brent's
    root between it and the point before (``xtol`` 1e-6 relative in the gain)."""
    grid = np.geomspace(*bounds, 61)
    score = np.array([least_damping(model, make(float(g)), measured) for g in grid])
    above = np.flatnonzero(score >= target)
    if not above.size or above[0] == 0:
        raise ParameterError(
            "damping target", target,
            f"not crossed for gains in {bounds} (least damping {score.min():.3g} to "
            f"{score.max():.3g})",
        )  # fmt: skip
    k = int(above[0])
    return float(
        brentq(
            lambda x: least_damping(model, make(float(x)), measured) - target,
            float(grid[k - 1]), float(grid[k]), rtol=1e-6,
        )
    )  # fmt: skip
