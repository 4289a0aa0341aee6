"""The feedforward designed for the IFF-damped strut, with the IFF: our controller meant to
beat the paper's on the exact plant (issue 16; docs/controllers.md, "Feedforward for the
damped strut").

Why the paper's feedforward and IFF do not add up. The fine rows of Eq. 25 with the coarse
legs locked are ``(s^2 M_ef + Z) D_f + s^2 M_efb Q_b = F_f``, ``Z = K_f + s C_f`` the
strut's impedance (diagonal). The IFF of :mod:`psm.control.iff` drives each voice coil
from its force sensor ``F_s = F_f - Z D_f`` (:mod:`psm.model.sensors`) through ``H(s) =
-g / (s + omega_i)`` (the same on every leg); with a feedforward command ``F_c`` beside it,
``F_f = H F_s + F_c``, hence ``F_f = (1 - H)^-1 (F_c - H Z D_f)`` and

    (s^2 M_ef + Z_d) D_f + s^2 M_efb Q_b = (1 - H)^-1 F_c,
    Z_d = (1 - H)^-1 Z = (K_f + s C_f) (s + omega_i) / (s + omega_i + g)             (D1)

the damped strut's impedance (``Z_d -> Z`` above ``omega_i + g``; at DC the strut
softened to ``K_f omega_i / (omega_i + g)``). Holding the platform still, ``D_f = -W Q_b``
with ``W = J_theta_f^-1 J_theta_b`` (Eq. 47-50), needs

    F_c = (1 - H) [s^2 (M_efb - M_ef W) - Z_d W] Q_b = (1 - H) s^2 K_acc Q_b + (s K_vel + K_dis) Q_b
                                                                                   (D2)

with ``K_acc``, ``K_vel``, ``K_dis`` of Eq. 52-54: where the paper's ``K_wop`` has ``Z``
the damped strut has ``Z_d``, and since ``(1 - H) Z_d = Z`` the velocity and displacement
terms stay the paper's; only the inertial term is multiplied by ``1 - H = (s + omega_i +
g) / (s + omega_i)``. The paper's feedforward beside the IFF lacks ``-H s^2 K_acc Q_b``:
the IFF integrates the force sensor, which reads the inertial force ``s^2 K_acc Q_b`` the
feedforward makes the strut carry, and fights it (the 1.5x of "feedforward + iff").
Written another way, (D2) is the paper's feedforward plus the IFF acting on the force
sensor's deviation from that inertial force:

    F_f = [HP (K_dis + s K_vel) + M s^2 K_acc] Q_b + H (F_s - M s^2 K_acc Q_b)        (D3)

With the practical filters of Eq. 55 (the paper's high-pass ``HP`` before each
integration, its low-pass ``M`` on the acceleration term, :class:`psm.control.feedforward.Filters`)
in (D3) the acceleration term enters the IFF through the same ``M``: causal, and no state
beyond the paper's filter bank and the IFF's three (the expected force ``M K_acc A_b`` is
another output of the feedforward's low-pass states). In the loop of
:mod:`psm.validation.controller_loops` (``F_f = K_b q_b + K_d d_f + K_u F_f``) it is the
IFF's ``K_d = -H Z``, ``K_u = H`` and ``K_b = HP (K_dis + s K_vel) + (1 - H) M s^2 K_acc``.
With ``HP = M = 1`` the loop on the model the gains come from holds the platform still to
round-off (tests/test_ff_damped.py); what is left with the filters is the paper's own
``(1 - M) s^2 K_acc`` lag, now acting on modes damped to 0.2 instead of 0.0063.

Design (:func:`design`): the gains of Eq. 52-54 from the nominal exact plant of the
orientation (:func:`psm.control.feedforward.gains` of the exact matrices, not Appendix
A), the paper's filters unchanged (the same roll-off above 1 kHz), the shipped IFF
(:func:`psm.control.iff.design`). Order per acceleration channel: the paper's (high-pass
2, two integrations, low-pass 9); plus 3 IFF states.

The discrete controller (:meth:`FfDamped.controller`) is the paper's digital feedforward
(:class:`psm.control.feedforward.DiscreteFeedforward`: bilinear filters, trapezoidal
integrations) and the IFF's (:meth:`psm.control.iff.Iff.controller`: bilinear ``H``, the
force sensor formed from the previous output held and the sampled strut) with the IFF's
input the force sensor less the expected force ``M K_acc a_k`` of this step. It reads
``base_acc``, ``fine``, ``fine_velocity``; its forces act undelayed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.signal import cont2discrete

from psm.control import feedforward as ff
from psm.control import iff as iff_mod
from psm.control.base import FORCES, DiscreteStateSpace, LinearController
from psm.control.user import Setting
from psm.design import Control
from psm.errors import ParameterError
from psm.model import transmissibility as tr
from psm.model.dynamics import LinearModel
from psm.signals.statespace import StateSpace

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]
Quad = tuple[Array, Array, Array, Array]

#: What the continuous controller reads (the analytic loop's output groups), in order.
READS = ("base_acc", "leg_force")
#: What the discrete controller reads (the engines' measurement groups), in order.
DISCRETE_READS = (("base_acc", 6), ("fine", 3), ("fine_velocity", 3))


@dataclass(frozen=True)
class FfDamped:
    """The design: the feedforward gains (``gains``, Eq. 52-54 of the exact plant), the
    IFF (``iff``) and the strut it acts on (``k_f``, ``c_f`` (3, 3) [N/m], [N*s/m])."""

    gains: ff.Gains
    iff: iff_mod.Iff
    k_f: Array
    c_f: Array
    #: False for the plain sum of the feedforward and the IFF (:func:`plain_sum`): the
    #: force sensor's expected inertial force is not taken out of the IFF's input.
    correction: bool = True

    def h(self, s: CArray) -> CArray:
        """The IFF ``H(s) = -g / (s + omega_i)`` at ``s`` (any shape)."""
        return np.asarray(-self.iff.g / (s + self.iff.omega_i))

    def damped_impedance(self, freq_hz: ArrayLike) -> CArray:
        """``Z_d = (K_f + s C_f) (s + omega_i) / (s + omega_i + g)`` (D1), (n, 3, 3)."""
        s = tr.laplace(freq_hz)
        return np.asarray((self.k_f + s * self.c_f) / (1.0 - self.h(s)))

    def k_b(self, filters: ff.Filters | None, freq_hz: ArrayLike) -> CArray:
        """The controller's gain on the base motion, (n, 3, 6): ``HP (K_dis + s K_vel) +
        (1 - H) M s^2 K_acc`` (module docstring); ``filters`` None for ``HP = M = 1``."""
        s = tr.laplace(freq_hz)
        m = 1.0 if filters is None else filters.m(freq_hz)[:, None, None]
        paper = ff.k_we_at(self.gains, filters, s)
        if not self.correction:
            return np.asarray(paper)
        return np.asarray(paper - self.h(s) * m * s * s * self.gains.acc)

    def state_space(self, filters: ff.Filters) -> StateSpace:
        """The continuous controller (D3) from ``meas = (base_acc (6), leg_force (3))`` to
        the fine forces: states the paper's filter bank's, then the IFF's three."""
        channel = _analog_channel(filters)
        a1, b1, c1, d1 = ff._assemble(self.gains, channel)
        _, _, ce, de = ff._assemble(self._inertial(), channel)
        n1 = a1.shape[0]
        g, wi = self.iff.g, self.iff.omega_i
        eye, z = np.eye(3), np.zeros
        # x_i' = -w_i x_i + F_s - (Ce x1 + De a),  F = C1 x1 + D1 a - g x_i
        a = np.block([[a1, z((n1, 3))], [-ce, -wi * eye]])
        b = np.block([[b1, z((n1, 3))], [-de, eye]])
        return StateSpace(
            a=a, b=b, c=np.hstack([c1, -g * eye]), d=np.hstack([d1, z((3, 3))]),
            inputs=(("meas", 9),), outputs=FORCES,
            states=tuple(f"controller_{k}" for k in range(n1 + 3)),
        )  # fmt: skip

    def realization(self, control: Control, dt: float) -> DiscreteStateSpace:
        """The discrete controller at the step ``dt`` [s] (module docstring) from
        :data:`DISCRETE_READS` to the fine forces: states the digital feedforward's, the
        IFF filter's three, the previous force's three. With ``e`` the IFF's input, ``e =
        F_(k-1) - K_f d_k - C_f d_k' - (Ce x_k + De a_k)`` and ``F_k = C1 x_k + D1 a_k +
        ci x_i + di e``."""
        ff.check_gains(self.gains)
        if not (np.isfinite(dt) and dt > 0.0):
            raise ParameterError("dt", dt, "must be positive and finite [s]")
        channel = _digital_channel(control, dt)
        a1, b1, c1, d1 = ff._assemble(self.gains, channel)
        _, _, ce, de = ff._assemble(self._inertial(), channel)
        ai, bi, ci, di, _ = cont2discrete(
            (-self.iff.omega_i * np.eye(3), np.eye(3), -self.iff.g * np.eye(3), np.zeros((3, 3))),
            dt, method="bilinear",
        )  # fmt: skip
        n1, z, eye = a1.shape[0], np.zeros, np.eye(3)
        # e = [-Ce, 0, E] x + [-De, -K_f, -C_f] u
        e_x = np.hstack([-ce, z((3, 3)), eye])
        e_u = np.hstack([-de, -self.k_f, -self.c_f])
        f_x = np.hstack([c1, ci, z((3, 3))]) + di @ e_x
        f_u = np.hstack([d1, z((3, 6))]) + di @ e_u
        a = np.vstack([np.hstack([a1, z((n1, 6))]), bi @ e_x + np.hstack([z((3, n1)), ai,
                       z((3, 3))]), f_x])  # fmt: skip
        b = np.vstack([np.hstack([b1, z((n1, 6))]), bi @ e_u, f_u])
        return DiscreteStateSpace(a, b, f_x, f_u, dt, DISCRETE_READS, FORCES)

    def _inertial(self) -> ff.Gains:
        """The gains of the force the IFF's input is corrected by: the expected inertial
        strut force, or none for the plain sum."""
        g = _inertial(self.gains)
        if self.correction:
            return g
        zero = np.zeros_like(g.acc)
        return ff.Gains(acc=zero, vel=zero, dis=zero, source=g.source)

    def controller(self, control: Control, dt: float) -> LinearController:
        """:meth:`realization` stepped (:class:`psm.control.base.LinearController`)."""
        return LinearController(self.realization(control, dt))


def _inertial(g: ff.Gains) -> ff.Gains:
    """The gains of the expected strut force ``M K_acc A_b`` alone."""
    zero = np.zeros_like(g.acc)
    return ff.Gains(acc=g.acc, vel=zero, dis=zero, source=g.source)


def _analog_channel(filters: ff.Filters) -> Quad:
    """One acceleration channel of the paper's continuous feedforward
    (:func:`psm.control.feedforward.controller_state_space`)."""
    hp = ff.filter_realization(filters.highpass, analog=True)
    lp = ff.filter_realization(filters.lowpass, analog=True)
    return ff._channel(hp, ff._INTEGRATOR, lp)


def _digital_channel(control: Control, dt: float) -> Quad:
    """One acceleration channel of the paper's digital feedforward
    (:class:`psm.control.feedforward.DiscreteFeedforward`)."""
    hp, lp = ff.discrete_filters(control, dt)
    return ff._channel(
        ff.filter_realization(hp, analog=False),
        ff.trapezoidal_integrator(dt),
        ff.filter_realization(lp, analog=False),
    )


def design(model: LinearModel, iff: iff_mod.Iff | None = None) -> FfDamped:
    """The design of the module docstring on ``model`` (the nominal exact plant of an
    orientation): Eq. 52-54 gains of ``model`` and the IFF ``iff`` (default
    :func:`psm.control.iff.design` of ``model``)."""
    return FfDamped(
        gains=ff.gains(model, "exact"),
        iff=iff_mod.design(model) if iff is None else iff,
        k_f=np.asarray(model.k_f, dtype=float),
        c_f=np.asarray(model.c_f, dtype=float),
    )


def plain_sum(gains: ff.Gains, iff: iff_mod.Iff, model: LinearModel) -> FfDamped:
    """The paper's feedforward of ``gains`` and the IFF ``iff`` side by side on the
    strut of ``model``, with nothing taken out of the force sensor: ``F = K_we q_b + H
    (F - K_f d_f - C_f d_f')``, the frequency-domain ``feedforward + iff`` of
    :mod:`psm.validation.controller_loops`. Its discrete realization (:meth:`FfDamped.
    realization`, :attr:`FfDamped.correction` False) feeds the IFF the previous total
    force, as the force sensor sees it."""
    return FfDamped(
        gains=gains, iff=iff, k_f=np.asarray(model.k_f, dtype=float),
        c_f=np.asarray(model.c_f, dtype=float), correction=False,
    )  # fmt: skip


def factory(setting: Setting) -> LinearController:
    """The discrete controller as a user's controller (:mod:`psm.control.user`):
    ``psm validate --controller psm.control.ff_damped:factory`` runs it through the
    control claims in the paper's controller's place; designed on the case's exact model
    at the engines' step."""
    return design(setting.exact).controller(setting.control, setting.dt)
