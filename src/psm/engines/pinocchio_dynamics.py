"""Exact mass matrices and the constrained linearization, from Pinocchio.

Independent coordinates of the closed loop, in psm's conventions (:mod:`psm.dynamics`):

- ``"platform"``: ``(q_p, q_b, x_m)``, every actuator free: platform twist (platform
  origin velocity and angular velocity, base axes), base twist (base origin, base axes),
  array joint rates;
- ``"fine"``: ``(d_f, q_b, x_m)``, the coarse legs locked: fine actuator rates, base
  twist, array joint rates.

A basis ``S`` (nv x k) of the closure Jacobian's null space in those coordinates solves,
for each coordinate direction, the 18 closure equations together with the equations that
fix the coordinates: the base frame's twist (Pinocchio LOCAL Jacobian of frame ``base``,
which is the base twist in base axes), the platform frame's twist (LOCAL_WORLD_ALIGNED
Jacobian of frame ``platform``, rotated into base axes) or the slide rates, and the array
joint rates. Then ``S^T M S`` with ``M`` from ``crba`` is the reduced mass matrix in those
coordinates: no approximation.

``bodies="legs"`` keeps only the leg inertias (U crosses, leg parts, S balls) to give the
exact leg blocks of Eq. 21; ``"platform"`` only platform, payload and sockets; ``"support"``
only the support module (bus, base plate, arrays). With every actuator free,
``coarse="rigid"`` moves each coarse leg's upper part onto its lower part at the current
length, so that a coarse leg is one
rigid body, as when it is locked; this is the exact counterpart of Appendix A's convention
for the locked coarse legs (their energy depends only on the joint-point velocity
perpendicular to the leg).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from psm.engines.pinocchio import ENGINE, PinocchioModel
from psm.errors import EngineError

Array = NDArray[np.float64]
Coordinates = Literal["platform", "fine"]

#: Proximal settings of Pinocchio's constrained dynamics (ENGINES.md: 1e-12).
PROXIMAL = (1e-12, 1e-12, 1)


def array_joints(m: PinocchioModel) -> list[str]:
    """The sprung joints that are not legs (solar-array modes), in model order."""
    legs = {f"{n}_{j}" for n in m.leg_names for j in ("u1", "u2", "slide")}
    return [
        m.model.names[k]
        for k in range(1, m.model.njoints)
        if m.model.names[k] not in legs | {"root_joint", "platform_float"}
    ]


def _frame_jacobian(m: PinocchioModel, q: Array, frame: int, ref: pin.ReferenceFrame) -> Array:
    pin.computeJointJacobians(m.model, m.data, q)
    pin.updateFramePlacements(m.model, m.data)
    return np.array(pin.getFrameJacobian(m.model, m.data, frame, ref))


def base_rotation(m: PinocchioModel, q: Array) -> Array:
    """World orientation of the base frame B [-]."""
    pin.framesForwardKinematics(m.model, m.data, q)
    return np.array(m.data.oMf[m.base_frame].rotation)


def platform_jacobian(m: PinocchioModel, q: Array) -> Array:
    """Platform twist (platform origin velocity, angular velocity; base axes) per
    joint velocity, 6 x nv."""
    j = _frame_jacobian(m, q, m.platform_frame, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    r = base_rotation(m, q)
    return np.vstack([r.T @ j[:3], r.T @ j[3:]])


def base_jacobian(m: PinocchioModel, q: Array) -> Array:
    """Base twist (base origin velocity, angular velocity; base axes) per joint velocity."""
    return _frame_jacobian(m, q, m.base_frame, pin.ReferenceFrame.LOCAL)


@dataclass(frozen=True)
class Basis:
    s: Array  # (nv, k)
    labels: tuple[str, ...]


def velocity_basis(m: PinocchioModel, q: Array, coordinates: Coordinates) -> Basis:
    """Joint velocities per unit rate of each independent coordinate (module docstring).

    Columns: ``q_p`` (6) or the fine rates ``d_f`` (3), then ``q_b`` (6), then the array
    joints. With ``"fine"`` the coarse slides (if the model still has them) get rate 0.
    """
    nv = model_nv = m.model.nv
    arrays = array_joints(m)
    coarse = {f"{n}_slide" for n in m.leg_names[:3]}
    if coordinates == "platform":
        own = [platform_jacobian(m, q)]
        labels = [f"q_p{k}" for k in range(6)]
        own_rhs = np.eye(6)
    else:
        rows, rhs_rows, labels = [], [], []
        for name in m.slides:
            sel = np.zeros(nv)
            sel[m._v(name)] = 1.0
            rows.append(sel)
            rhs_rows.append(name not in coarse)
            if name not in coarse:
                labels.append(f"d_{name.removesuffix('_slide')}")
        own = [np.array(rows)]
        own_rhs = np.zeros((len(rows), len(labels)))
        own_rhs[np.flatnonzero(rhs_rows), np.arange(len(labels))] = 1.0
    select_arrays = np.zeros((len(arrays), nv))
    for a, name in enumerate(arrays):
        select_arrays[a, m._v(name)] = 1.0
    e = np.vstack([m.closure_jacobian(q), base_jacobian(m, q), *own, select_arrays])
    if e.shape != (model_nv, model_nv):
        raise EngineError(ENGINE, f"velocity basis: {e.shape[0]} equations for {nv} velocities")
    k_own, k_arr = own_rhs.shape[1], len(arrays)
    rhs = np.zeros((nv, k_own + 6 + k_arr))
    row = 18
    rhs[row : row + 6, k_own : k_own + 6] = np.eye(6)  # base rows -> q_b
    row += 6
    rhs[row : row + own_rhs.shape[0], :k_own] = own_rhs
    row += own_rhs.shape[0]
    rhs[row:, k_own + 6 :] = np.eye(k_arr)
    try:
        s = np.linalg.solve(e, rhs)
    except np.linalg.LinAlgError:
        raise EngineError(ENGINE, "velocity basis: singular closed-loop configuration") from None
    labels += [f"q_b{k}" for k in range(6)] + [f"x_{a}" for a in arrays]
    return Basis(s=s, labels=tuple(labels))


def _inertia_variant(m: PinocchioModel, q: Array, bodies: str, coarse: str) -> pin.Model:
    model = m.model.copy()
    legs = {f"{n}_{j}" for n in m.leg_names for j in ("u1", "u2", "slide")}
    keep = {
        "all": None,
        "legs": legs,
        "platform": {"platform_float"},
        "support": {"root_joint", *array_joints(m)},
    }[bodies]
    if coarse == "rigid":
        data = model.createData()
        pin.forwardKinematics(model, data, q)
        for n in m.leg_names[:3]:
            slide, lower = m._joint(f"{n}_slide"), m._joint(f"{n}_u2")
            model.inertias[lower] = model.inertias[lower] + data.liMi[slide].act(
                model.inertias[slide]
            )
            model.inertias[slide] = pin.Inertia.Zero()
    if keep is not None:
        for k in range(1, model.njoints):
            if model.names[k] not in keep:
                model.inertias[k] = pin.Inertia.Zero()
    return model


def reduced_mass_matrix(
    m: PinocchioModel,
    q: Array,
    coordinates: Coordinates,
    *,
    bodies: Literal["all", "legs"] = "all",
    coarse: Literal["tree", "rigid"] = "tree",
) -> tuple[Array, Basis]:
    """``S^T M S`` in the independent ``coordinates`` at a closed configuration ``q``."""
    basis = velocity_basis(m, q, coordinates)
    model = _inertia_variant(m, q, bodies, coarse)
    full = pin.crba(model, model.createData(), q)
    full = np.triu(full) + np.triu(full, 1).T
    return basis.s.T @ full @ basis.s, basis


@dataclass(frozen=True)
class StateSpace:
    """``x' = A x + B u``, ``y = C x``: states the independent coordinates ``xi`` and
    their rates; inputs the wrench on the support module at the base origin in base
    axes (6) then the three fine-actuator forces; outputs the platform rotation (3, base
    axes), the base motion (6) and the fine displacements (3)."""

    a: Array
    b: Array
    c: Array
    labels: tuple[str, ...]

    def frequency_response(self, freq_hz: Array) -> NDArray[np.complex128]:
        """``C (j w I - A)^-1 B``, shape (n, outputs, inputs), batched over frequency."""
        s = (2j * np.pi * np.asarray(freq_hz, dtype=float))[:, None, None]
        n = self.a.shape[0]
        x = np.linalg.solve(
            s * np.eye(n) - self.a, np.broadcast_to(self.b, (len(freq_hz), *self.b.shape))
        )
        return np.asarray(self.c @ x)


def linearize(
    m: PinocchioModel, q: Array, *, damping: dict[str, float] | None = None
) -> StateSpace:
    """Linear model of the constrained system about the rest configuration ``q`` of a
    model whose coarse slides are locked (:meth:`PinocchioModel.locked`).

    From Pinocchio's constrained forward dynamics: ``computeConstraintDynamicsDerivatives``
    at rest gives ``dqdd/dq``, ``dqdd/dv`` and ``dqdd/dtau``; springs ``-k (q - q0)`` and
    dampers ``-c qd`` (the URDF's ``<spring>`` and ``<dynamics damping>``, or ``damping``
    per joint) act as joint torques; the input wrench maps to joint torques through the
    base frame's LOCAL Jacobian. The linear model is then restricted to the constraint-
    consistent motions ``dq = S xi``, ``v = S xi'`` (``S`` from :func:`velocity_basis`).
    """
    model, data = m.model, m.data
    nv = model.nv
    v0 = np.zeros(nv)
    settings = pin.ProximalSettings(*PROXIMAL)
    pin.constraintDynamics(
        model, data, q, v0, v0, m.constraint_models, m.constraint_datas, settings
    )
    da_dq, da_dv, da_dtau = (
        np.array(x)
        for x in pin.computeConstraintDynamicsDerivatives(
            model, data, m.constraint_models, m.constraint_datas, settings
        )[:3]
    )
    stiff = np.zeros((nv, nv))
    damp = np.zeros((nv, nv))
    for name, spring in m.springs.items():
        i = m._v(name)
        stiff[i, i] = spring.stiffness
        damp[i, i] = float(model.damping[i])
    for name, value in (damping or {}).items():
        damp[m._v(name), m._v(name)] = value
    b_tau = np.zeros((nv, 9))
    b_tau[:, :6] = base_jacobian(m, q).T  # generalized force per base wrench
    fine = [j for j in m.slides if j not in {f"{n}_slide" for n in m.leg_names[:3]}]
    for col, name in enumerate(fine):
        b_tau[m._v(name), 6 + col] = 1.0  # an actuator force acts on its slide
    basis = velocity_basis(m, q, "fine")
    s = basis.s
    s_pinv = np.linalg.pinv(s)
    acc_q = s_pinv @ (da_dq - da_dtau @ stiff) @ s
    acc_v = s_pinv @ (da_dv - da_dtau @ damp) @ s
    acc_u = s_pinv @ da_dtau @ b_tau
    n = s.shape[1]
    a = np.block([[np.zeros((n, n)), np.eye(n)], [acc_q, acc_v]])
    b = np.vstack([np.zeros((n, 9)), acc_u])
    theta = platform_jacobian(m, q)[3:] @ s
    base = base_jacobian(m, q) @ s
    select = np.zeros((len(fine), nv))
    for row, name in enumerate(fine):
        select[row, m._v(name)] = 1.0
    out = np.hstack([np.vstack([theta, base, select @ s]), np.zeros((9 + len(fine), n))])
    return StateSpace(a=a, b=b, c=out, labels=basis.labels)


def transmissibility(ss: StateSpace, freq_hz: Array) -> NDArray[np.complex128]:
    """``G_P`` from the state-space model alone: (platform rotation per support wrench)
    times the inverse of (base motion per support wrench), shape (n, 3, 6)."""
    h = ss.frequency_response(freq_hz)
    return np.asarray(h[:, :3, :6] @ np.linalg.inv(h[:, 3:9, :6]))


def mobility(ss: StateSpace, freq_hz: Array) -> NDArray[np.complex128]:
    """``Y`` of Eq. 41 from the state-space model: base motion per fine displacement
    under fine forces, ``-H_bf H_df^-1`` (the sign of ``Y = U22^-1 U21``), (n, 6, 3)."""
    h = ss.frequency_response(freq_hz)
    return np.asarray(-h[:, 3:9, 6:] @ np.linalg.inv(h[:, 9:, 6:]))
