"""The shipped controllers of :mod:`psm.control` closed around one plant in the frequency
domain, the same algebra for the analytic model and for Pinocchio's linearization: the
paper's feedforward (Eq. 47-55, Appendix A gains), decentralized IFF
(:mod:`psm.control.iff`), DVF (:mod:`psm.control.dvf`), the feedforward plus IFF, and
the feedforward designed for the IFF-damped strut with the IFF
(:mod:`psm.control.ff_damped`: ``K_b = HP (K_dis + s K_vel) + (1 - H) M s^2 K_acc`` with
exact gains, and the IFF's ``K_d``, ``K_u``).

Every controller is written as ``F_f = K_b q_b + K_d d_f + K_u F_f`` in the plant's own
outputs, the base motion ``q_b`` and the fine-leg displacements ``d_f``, and its own
command: the feedforward is ``K_b = K_we(s)`` (Eq. 55, per unit base motion, as
:func:`psm.control.feedforward.active_transmissibility` applies it), DVF ``K_d = -c s``
(``fine_velocity = s d_f``), IFF ``-g/(s + omega_i)`` on the force sensor ``F_s = F_f -
(K_f + s C_f) d_f`` (:mod:`psm.model.sensors`), so ``K_u = H``, ``K_d = -H (K_f + s C_f)``;
the sum of two controllers adds their ``K``. With the plant's responses per support wrench
``w`` and per fine force (``X_w``, ``X_u``), ``(E - K_b B_u - K_d D_u - K_u) F_f = (K_b B_w +
K_d D_w) w``, and the platform rotation ``theta = T_w w + T_u F_f``. Pinocchio's
linearization has no force-sensor output: its force sensor is formed from its own ``d_f``
with the design's strut ``K_f``, ``C_f``, the matrices the generated URDF's fine joints
carry (the passive paths agree to 1e-9, transmissibility.engines_db).

The controllers are continuous here (no sample, no latency); the engines' discrete ones
are checked against these loops by tests/test_leg_measurements.py and the feedforward
claims.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.control import decentralized as dc
from psm.control import dvf, ff_damped, iff
from psm.control import feedforward as ff
from psm.control.loop import sampled_leg_response
from psm.errors import ControllerError
from psm.model import transmissibility as tr
from psm.model.sensors import sensed_realization
from psm.signals.statespace import StateSpace
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case, state_space
from psm.validation.loop_grids import grid as plot_grid
from psm.validation.loop_grids import in_band, parseval_grid
from psm.validation.work import memoized

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]
Rpy = tuple[float, float, float]

#: The shipped controllers, in report order.
CONTROLLERS = ("feedforward", "iff", "dvf", "feedforward + iff", "feedforward (damped) + iff")
#: The sources closed around: the analytic exact plant and Pinocchio's linearization.
SOURCES = ("analytic", "pinocchio")
#: The measurement groups of a linear controller these loops close: the base motion
#: (``K_b``) and the fine legs (``K_d``), :func:`psm.control.loop.sampled_leg_response`.
BASE_READS = ("base", "base_velocity", "base_acc")
LEG_READS = ("fine", "fine_velocity")


@dataclass(frozen=True)
class Gains:
    """One controller's ``(K_b, K_d, K_u)`` per frequency: (n, 3, 6), (n, 3, 3), (n, 3, 3)."""

    k_b: CArray
    k_d: CArray
    k_u: CArray

    def __add__(self, other: Gains) -> Gains:
        return Gains(self.k_b + other.k_b, self.k_d + other.k_d, self.k_u + other.k_u)


@dataclass(frozen=True)
class Plant:
    """The responses per wrench (``*_w``) and per fine force (``*_u``) of the platform
    rotation ``t``, the base motion ``b`` and the fine displacements ``d``."""

    t_w: CArray
    t_u: CArray
    b_w: CArray
    b_u: CArray
    d_w: CArray
    d_u: CArray


def plant_from(ss: StateSpace, freq_hz: Array) -> Plant:
    """The blocks of :class:`Plant` from a realization with outputs ``platform``, ``base``,
    ``fine`` and inputs ``wrench``, ``fine_force``."""
    h = ss.frequency_response(freq_hz)
    w, u = ss.input("wrench"), ss.input("fine_force")
    t, b, d = ss.output("platform"), ss.output("base"), ss.output("fine")
    return Plant(h[:, t, w], h[:, t, u], h[:, b, w], h[:, b, u], h[:, d, w], h[:, d, u])


def payload_plant(p: Plant, j_theta_f: Array, j_theta_b: Array) -> Plant:
    """The plant driven by a torque ``tau`` on the payload [N*m] instead of the support
    wrench: by virtual work on ``theta = J_theta_b q_b + J_theta_f d_f`` (Eq. 11), ``tau``
    is the generalized force ``J_theta_f^T tau`` on the fine legs (the fine force's own
    input) and ``J_theta_b^T tau`` on the base (the support wrench's, at the base origin
    in base axes): ``X_tau = X_u J_theta_f^T + X_w J_theta_b^T``."""
    jf, jb = j_theta_f.T, j_theta_b.T

    def tau(x_w: CArray, x_u: CArray) -> CArray:
        return np.asarray(x_u @ jf + x_w @ jb)

    return Plant(tau(p.t_w, p.t_u), p.t_u, tau(p.b_w, p.b_u), p.b_u, tau(p.d_w, p.d_u), p.d_u)


@dataclass(frozen=True)
class Closed:
    """A closed loop: the platform rotation (n, 3, k), the base motion (n, 6, k) and the
    fine force (n, 3, k) per input (the support wrench, k = 6, or a payload torque)."""

    theta_w: CArray
    base_w: CArray
    force_w: CArray

    @property
    def transmissibility(self) -> CArray:
        """``theta q_b^-1`` (n, 3, 6), of a loop driven by the support wrench."""
        return np.asarray(self.theta_w @ np.linalg.inv(self.base_w))

    @property
    def relative_theta(self) -> CArray:
        """The platform rotation relative to the base's, ``theta - q_b,rot`` (n, 3, k)."""
        return np.asarray(self.theta_w - self.base_w[:, 3:])


def close(p: Plant, k: Gains | None) -> Closed:
    """The loop of the module docstring (``k`` None: passive)."""
    if k is None:
        u = np.zeros_like(p.d_w)
    else:
        eye = np.eye(3)
        a = eye - k.k_b @ p.b_u - k.k_d @ p.d_u - k.k_u
        u = np.asarray(np.linalg.solve(a, k.k_b @ p.b_w + k.k_d @ p.d_w), dtype=complex)
    theta = p.t_w + p.t_u @ u
    base = p.b_w + p.b_u @ u
    return Closed(np.asarray(theta), np.asarray(base), np.asarray(u))


@dataclass(frozen=True)
class Designs:
    """The designs of one orientation: the paper's gains and filters, the IFF, the DVF,
    the feedforward for the damped strut."""

    ff_gains: ff.Gains
    filters: ff.Filters
    iff: iff.Iff
    dvf: dvf.Dvf
    k_f: Array
    c_f: Array
    ff_damped: ff_damped.FfDamped


@memoized
def designs(ctx: Context, rpy: Rpy) -> Designs:
    """Each shipped controller designed as its module says, for the orientation: the
    feedforward on Appendix A (the paper's), the IFF, DVF and the feedforward for the
    damped strut on the exact plant."""
    case = pose_case(ctx, ctx.design, rpy)
    k_iff = iff.design(case.exact)
    return Designs(
        ff.gains(case.analytic.linear, "Appendix A"),
        ff.Filters.from_control(ctx.design.control),
        k_iff,
        dvf.design(case.exact),
        np.asarray(case.exact.k_f),
        np.asarray(case.exact.c_f),
        ff_damped.design(case.exact, k_iff),
    )


def gains(d: Designs, name: str, freq_hz: Array) -> Gains:
    """The ``K`` of controller ``name`` (one of :data:`CONTROLLERS`) per frequency."""
    n = len(freq_hz)
    s = tr.laplace(freq_hz)  # (n, 1, 1)
    z3 = np.zeros((n, 3, 3), dtype=complex)
    eye = np.eye(3)
    if name == "feedforward":
        return Gains(np.asarray(ff.k_we(d.ff_gains, d.filters, freq_hz)), z3, z3)
    if name == "iff":
        h = -d.iff.g / (s + d.iff.omega_i) * eye
        return Gains(np.zeros((n, 3, 6), dtype=complex), -h @ (d.k_f + s * d.c_f), h)
    if name == "dvf":
        return Gains(np.zeros((n, 3, 6), dtype=complex), -d.dvf.c * s * eye, z3)
    if name == "feedforward + iff":
        return gains(d, "feedforward", freq_hz) + gains(d, "iff", freq_hz)
    if name == "feedforward (damped) + iff":
        k = gains(d, "iff", freq_hz)
        return Gains(d.ff_damped.k_b(d.filters, freq_hz), k.k_d, k.k_u)
    raise ValueError(f"unknown controller {name!r}")


def reads_legs(ctrl: Any) -> bool:
    """Whether the controller ``ctrl`` reads a fine leg (:data:`LEG_READS`), so that its
    loop closes through the leg sensors (:func:`close`) rather than on the base motion
    alone. A group of :attr:`~psm.control.base.Controller.reads` outside
    :data:`BASE_READS` and :data:`LEG_READS` (the platform rotation) is a
    :class:`~psm.errors.ControllerError` naming the controller, the group and what the
    loops close."""
    known = BASE_READS + LEG_READS
    names = tuple(str(name) for name, _ in ctrl.reads)
    for name in names:
        if name not in known:
            raise ControllerError(
                str(getattr(ctrl, "spec", type(ctrl).__name__)), "reads", name,
                f"the frequency-domain loops close a controller reading {', '.join(known)}"
                " (the base motion and the fine legs) only",
            )  # fmt: skip
    return any(name in LEG_READS for name in names)


def sampled_gains(ctrl: Any, freq_hz: Array) -> Gains:
    """A linear controller as the engines run it (:func:`psm.control.loop.
    sampled_leg_response`: the force held, the base acceleration over the last step, the
    fine displacement and rate sampled) as the ``K`` of :func:`close`, ``K_u = 0``: a
    realization forms any force sensor it reads from its own previous force."""
    k_b, k_d = sampled_leg_response(ctrl, freq_hz)
    return Gains(k_b, k_d, np.zeros_like(k_d))


def case_plants(ctx: Context, case: Any, freq_hz: Array) -> dict[str, Plant]:
    """The analytic exact plant of the pose case ``case`` (with its leg sensors) and
    Pinocchio's linearization of it."""
    return {
        "analytic": plant_from(sensed_realization(case.exact), freq_hz),
        "pinocchio": plant_from(state_space(ctx, case), freq_hz),
    }


def plants(ctx: Context, rpy: Rpy, freq_hz: Array) -> dict[str, Plant]:
    """The analytic exact plant (with its leg sensors) and Pinocchio's linearization."""
    return case_plants(ctx, pose_case(ctx, ctx.design, rpy), freq_hz)


@dataclass(frozen=True)
class Loops:
    """Per source: the passive loop and each controller's, on ``freq``."""

    freq: Array
    passive: dict[str, Closed]
    active: dict[str, dict[str, Closed]]  # source -> controller -> loop


def _loops(ctx: Context, rpy: Rpy, f: Array, payload: bool = False) -> Loops:
    d = designs(ctx, rpy)
    k = {name: gains(d, name, f) for name in CONTROLLERS}
    exact = pose_case(ctx, ctx.design, rpy).exact
    passive, active = {}, {}
    for src, p in plants(ctx, rpy, f).items():
        if payload:
            p = payload_plant(p, np.asarray(exact.j_theta_f), np.asarray(exact.j_theta_b))
        passive[src] = close(p, None)
        active[src] = {name: close(p, k[name]) for name in CONTROLLERS}
    return Loops(f, passive, active)


@memoized
def loops(ctx: Context, rpy: Rpy, grid: str) -> Loops:
    """The loops on the transmissibility grid (``grid="plot"``, 0.1-1000 Hz), on the
    Parseval grid (``"parseval"``, 1e-3 Hz to Nyquist at 1e-4 s), or driven by a payload
    torque on the transmissibility grid (``"payload"``, :func:`payload_plant`)."""
    f = parseval_grid() if grid == "parseval" else plot_grid(ctx)
    return _loops(ctx, rpy, f, payload=grid == "payload")


def sigma_ratio_db(active: Closed, passive: Closed) -> Array:
    """``sigma_max(active) / sigma_max(passive)`` of the transmissibility [dB]."""
    return np.asarray(
        tr.db(
            tr.singular_values(active.transmissibility)[:, 0]
            / tr.singular_values(passive.transmissibility)[:, 0]
        )
    )


def mode_band(ctx: Context, rpy: Rpy) -> tuple[float, float]:
    """The band of the fine-leg suspension modes [Hz]: (1/2, 2) times the passive ones',
    the band :func:`psm.control.decentralized.least_damping` judges."""
    w = np.abs(dc.fine_modes(pose_case(ctx, ctx.design, rpy).exact)) / (2 * np.pi)
    return 0.5 * float(w.min()), 2.0 * float(w.max())


def metrics(ctx: Context, rpy: Rpy, src: str, name: str) -> dict[str, Any]:
    """Deepest attenuation, 100-700 Hz amplification [dB] and the fine-leg modes'
    residual: the largest sigma_max of the active transmissibility in :func:`mode_band`
    over the passive one's largest there [-]."""
    lp = loops(ctx, rpy, "plot")
    act, pas = lp.active[src][name], lp.passive[src]
    r = sigma_ratio_db(act, pas)
    lo, hi = mode_band(ctx, rpy)
    m = (lp.freq >= lo) & (lp.freq <= hi)
    sa = tr.singular_values(act.transmissibility[m])[:, 0]
    sp = tr.singular_values(pas.transmissibility[m])[:, 0]
    return {
        "max_attenuation": float(r.min()),
        "amplification": float(r[in_band(lp.freq)].max()),
        "mode_residual": float(sa.max() / sp.max()),
    }


def wrench_at_com(design: Any) -> Array:
    """The map from the wrench at the bus's centre of mass to the base-origin wrench."""
    from psm.model.rotations import skew
    from psm.model.support import body_com_in_base

    t = np.eye(6)
    t[3:, :3] = skew(body_com_in_base(design))
    return t
