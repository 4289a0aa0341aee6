"""Decentralized integral force feedback (IFF) on the fine legs (Preumont, "Vibration
Control of Active Structures", 3rd ed., 2011, Sec. 7.6 and Ch. 8; Preumont et al., "Force
feedback versus acceleration feedback in active vibration isolation", J. Sound Vib. 257,
2002; the Stewart-platform form in T. Dehaeze's nano-hexapod work).

Each fine leg's voice coil is driven from its own force sensor (:mod:`psm.model.sensors`,
``F_s = F_f - K_f d_f - C_f d_f'``) through a leaky integrator:

    F_f,i = -g / (s + omega_i) F_s,i                                                (IFF)

the integrator ``-g/s`` of Preumont times the high-pass ``s / (s + omega_i)`` that limits
the DC gain to ``g / omega_i`` (a pure integrator would integrate the sensor's offset and
drift). On one leg with mass ``m`` and stiffness ``k`` (``F_s = m s^2 x``) the loop is
``s^2 (s + omega_i + g) + omega_n^2 (s + omega_i) = 0``: for ``omega_i -> 0`` the force
feedback is the damper ``g m``, damping ratio ``g / (2 omega_n)``; the closed loop is the
strut with its impedance ``(K_f + s C_f)`` replaced by ``(K_f + s C_f) (s + omega_i) / (s +
omega_i + g)`` (the test checks the loop against that).

Design (:func:`design`): ``omega_i`` a decade below the lowest passive fine-leg mode
(:func:`psm.control.decentralized.fine_modes`; 0.43 Hz on the reference), and ``g`` the
smallest gain that gives every fine-leg mode of the closed loop the damping ratio
:data:`psm.control.decentralized.DAMPING`
(:func:`psm.control.decentralized.gain_for_damping`, over 1e-2 to 1e2 times the lowest
mode). The price: the leaky integrator softens each strut below ``omega_i + g``, to
``K_f omega_i / (omega_i + g)`` at DC, which lowers the suspension there.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import cont2discrete

from psm.control import decentralized as dc
from psm.control.base import FORCES, DiscreteStateSpace, LinearController
from psm.control.decentralized import DAMPING
from psm.errors import ParameterError
from psm.model.dynamics import LinearModel
from psm.signals.statespace import StateSpace

CArray = NDArray[np.complex128]

#: The high-pass corner below the lowest fine-leg mode [-]: omega_i = omega_1 / CORNER_RATIO.
CORNER_RATIO = 10.0
#: What the controller reads.
MEASURED = "leg_force"


@dataclass(frozen=True)
class Iff:
    """The IFF design: gain ``g`` [rad/s] and high-pass corner ``omega_i`` [rad/s], and
    the smallest damping ratio of the fine-leg modes it gives (``damping``)."""

    g: float
    omega_i: float
    damping: float = float("nan")

    def state_space(self) -> StateSpace:
        """``-g / (s + omega_i)`` on each leg: ``x' = -omega_i x + F_s``, ``F_f = -g x``."""
        return state_space(self.g, self.omega_i)

    def transmissibility(self, model: LinearModel, freq_hz: ArrayLike) -> CArray:
        return dc.transmissibility(model, self.state_space(), MEASURED, freq_hz)

    def controller(self, model: LinearModel, dt: float) -> LinearController:
        """The IFF in the engines' loop at the step ``dt`` [s]: ``-g/(s + omega_i)``
        discretized by the bilinear transform, fed the force sensor as the engines'
        measurement gives it, ``F_s,k = F_(k-1) - K_f d_k - C_f d_k'`` (the force the
        strut carried just before this step's command: the previous output, held, less
        the strut's spring and damper at the sampled ``fine`` and ``fine_velocity``; the
        controller's forces act undelayed). States: the filter's, then ``F_(k-1)``."""
        ad, bd, cd, dd, _ = cont2discrete(
            (-self.omega_i * np.eye(3), np.eye(3), -self.g * np.eye(3), np.zeros((3, 3))),
            dt, method="bilinear",
        )  # fmt: skip
        k, c = model.k_f, model.c_f
        a = np.block([[ad, bd], [cd, dd]])
        b = np.block([[-bd @ k, -bd @ c], [-dd @ k, -dd @ c]])
        r = DiscreteStateSpace(
            a, b, np.hstack([cd, dd]), np.hstack([-dd @ k, -dd @ c]), dt,
            (("fine", 3), ("fine_velocity", 3)), FORCES,
        )  # fmt: skip
        return LinearController(r)


def state_space(g: float, omega_i: float) -> StateSpace:
    for name, x in (("IFF gain", g), ("IFF corner", omega_i)):
        if not (np.isfinite(x) and x >= 0.0):
            raise ParameterError(name, x, "must be finite and >= 0 [rad/s]")
    eye = np.eye(3)
    return StateSpace(
        a=-omega_i * eye, b=eye, c=-g * eye, d=np.zeros((3, 3)),
        inputs=((MEASURED, 3),), outputs=(("fine_force", 3),),
        states=tuple(f"iff_{k}" for k in range(3)),
    )  # fmt: skip


def design(model: LinearModel) -> Iff:
    """The IFF of the module docstring for ``model``."""
    w1 = float(np.abs(dc.fine_modes(model)).min())
    omega_i = w1 / CORNER_RATIO
    g = dc.gain_for_damping(
        model, lambda x: state_space(x, omega_i), MEASURED, (1e-2 * w1, 1e2 * w1), DAMPING
    )
    z = dc.least_damping(model, state_space(g, omega_i), MEASURED)
    return Iff(g=g, omega_i=omega_i, damping=z)
