"""Exact mass matrices and the constrained linearization, from Pinocchio.

Independent coordinates of the closed loop, in psm's conventions (:mod:`psm.model.dynamics`):

- ``"platform"``: ``(q_p, q_b, x_m)``, every actuator free: platform twist (platform
  origin velocity and angular velocity, base axes), base twist (base origin, base axes),
  array joint rates;
- ``"fine"``: ``(d_f, q_b, x_m)``, the coarse legs locked: fine actuator rates, base
  twist, array joint rates.

A design with a payload mode (:class:`~psm.design.PayloadMode`) adds its joint rates
``pm_<joint>`` after the array modes in both: :func:`linearize` carries them as states, so
its responses include the mode; :func:`exact_linear_model`, which fills the analytic
model's slots (no slot for a payload mode), locks them at zero, a rigid payload.

A basis ``S`` (nv x k) of the closure Jacobian's null space in those coordinates solves,
for each coordinate direction, the 18 closure equations together with the equations that
fix the coordinates: the base frame's twist (Pinocchio LOCAL Jacobian of frame ``base``,
which is the base twist in base axes), the platform frame's twist (LOCAL_WORLD_ALIGNED
Jacobian of frame ``platform``, rotated into base axes) or the slide rates, and the array
joint rates. Then ``S^T M S`` with ``M`` from ``crba`` is the reduced mass matrix in those
coordinates: no approximation.

``bodies="legs"`` keeps only the leg inertias (U crosses, leg parts, S balls) to give the
exact leg blocks of Eq. 21; ``"platform"`` only platform, payload (with a payload mode's
part) and sockets; ``"support"`` only the support module (bus, base plate, arrays). With
every actuator free, ``coarse="rigid"`` moves each coarse leg's upper part onto its lower
part at the current length, so that a coarse leg is one rigid body, as when it is locked;
this is the exact counterpart of Appendix A's convention for the locked coarse legs
(their energy depends only on the joint-point velocity perpendicular to the leg).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from psm.engines.pinocchio import ENGINE, PinocchioModel
from psm.errors import EngineError
from psm.model.appendix_a import LegMatrices
from psm.model.dynamics import LinearModel
from psm.model.support import SupportMatrices
from psm.signals.statespace import StateSpace

Array = NDArray[np.float64]
Coordinates = Literal["platform", "fine"]

#: Proximal settings of Pinocchio's constrained dynamics (docs/engines.md: 1e-12).
PROXIMAL = (1e-12, 1e-12, 1)


def array_joints(m: PinocchioModel) -> list[str]:
    """The sprung joints that are not legs nor carried by the platform (solar-array
    modes), in model order."""
    legs = {f"{n}_{j}" for n in m.leg_names for j in ("u1", "u2", "slide")}
    other = legs | {"root_joint", "platform_float"} | set(m.payload_joints)
    return [m.model.names[k] for k in range(1, m.model.njoints) if m.model.names[k] not in other]


def payload_joints(m: PinocchioModel) -> list[str]:
    """The joints carried by the platform (a payload mode's hinges), in model order."""
    return list(m.payload_joints)


def rigid_payload(m: PinocchioModel, q: Array) -> tuple[PinocchioModel, Array]:
    """``m`` with its payload joints locked at zero (the payload one rigid body, as the
    analytic model has it) and the configuration ``q`` reduced to match; ``m`` and ``q``
    themselves if there are none."""
    if not m.payload_joints:
        return m, q
    q = np.array(q, dtype=float)
    for name in m.payload_joints:
        q[m.q_index(name)] = 0.0
    return m.locked(list(m.payload_joints), q)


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
    joints ``x_*``, then the payload joints ``pm_*``. With ``"fine"`` the coarse slides (if
    the model still has them) get rate 0.
    """
    nv = model_nv = m.model.nv
    arrays = array_joints(m) + payload_joints(m)
    coarse = {f"{n}_slide" for n in m.leg_names[:3]}
    if coordinates == "platform":
        own = [platform_jacobian(m, q)]
        labels = [f"q_p{k}" for k in range(6)]
        own_rhs = np.eye(6)
    else:
        rows, rhs_rows, labels = [], [], []
        for name in m.slides:
            sel = np.zeros(nv)
            sel[m.v_index(name)] = 1.0
            rows.append(sel)
            rhs_rows.append(name not in coarse)
            if name not in coarse:
                labels.append(f"d_{name.removesuffix('_slide')}")
        own = [np.array(rows)]
        own_rhs = np.zeros((len(rows), len(labels)))
        own_rhs[np.flatnonzero(rhs_rows), np.arange(len(labels))] = 1.0
    select_arrays = np.zeros((len(arrays), nv))
    for a, name in enumerate(arrays):
        select_arrays[a, m.v_index(name)] = 1.0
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
    labels += [f"q_b{k}" for k in range(6)]
    labels += [f"pm_{a}" if a in m.payload_joints else f"x_{a}" for a in arrays]
    return Basis(s=s, labels=tuple(labels))


def _inertia_variant(m: PinocchioModel, q: Array, bodies: str, coarse: str) -> pin.Model:
    model = m.model.copy()
    legs = {f"{n}_{j}" for n in m.leg_names for j in ("u1", "u2", "slide")}
    keep = {
        "all": None,
        "legs": legs,
        "platform": {"platform_float", *payload_joints(m)},
        "support": {"root_joint", *array_joints(m)},
    }[bodies]
    if coarse == "rigid":
        data = model.createData()
        pin.forwardKinematics(model, data, q)
        for n in m.leg_names[:3]:
            slide, lower = m.joint_id(f"{n}_slide"), m.joint_id(f"{n}_u2")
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
    bodies: Literal["all", "legs", "platform", "support"] = "all",
    coarse: Literal["tree", "rigid"] = "tree",
) -> tuple[Array, Basis]:
    """``S^T M S`` in the independent ``coordinates`` at a closed configuration ``q``."""
    basis = velocity_basis(m, q, coordinates)
    model = _inertia_variant(m, q, bodies, coarse)
    full = pin.crba(model, model.createData(), q)
    full = np.triu(full) + np.triu(full, 1).T
    return basis.s.T @ full @ basis.s, basis


def _columns(labels: tuple[str, ...], prefix: str) -> list[int]:
    return [k for k, name in enumerate(labels) if name.startswith(prefix)]


@dataclass(frozen=True)
class Blocks:
    """Index lists of the ``"fine"`` coordinates of a basis, picked by label: fine
    displacements ``d_*``, base twist ``q_b*``, array modes ``x_*``, payload-mode joints
    ``pm_*`` (none without a payload mode)."""

    fine: list[int]
    base: list[int]
    modes: list[int]
    payload: list[int] = field(default_factory=list)

    @classmethod
    def of(cls, basis: Basis) -> Blocks:
        out = cls(
            _columns(basis.labels, "d_"),
            _columns(basis.labels, "q_b"),
            _columns(basis.labels, "x_"),
            _columns(basis.labels, "pm_"),
        )
        if len(out.fine) != 3 or len(out.base) != 6:
            raise EngineError(ENGINE, f"basis {basis.labels} lacks the (d_f, q_b) coordinates")
        return out


def _fine_slides(m: PinocchioModel) -> list[str]:
    return [f"{n}_slide" for n in m.leg_names[3:]]


def _spring_and_damper(m: PinocchioModel, joints: list[str]) -> tuple[Array, Array]:
    """Diagonal stiffness and damping of ``joints`` from the URDF (``<spring>`` and
    ``<dynamics damping>``)."""
    k = np.array([m.springs[j].stiffness for j in joints])
    c = np.array([float(m.model.damping[m.v_index(j)]) for j in joints])
    return np.diag(k), np.diag(c)


def exact_linear_model(m: PinocchioModel, q: Array) -> LinearModel:
    """The linear model of Eq. 25 with every matrix from Pinocchio at the closed
    configuration ``q`` (all actuators unlocked in ``m``): ``M_ef``, ``M_efb``, ``M_eb``,
    ``M_b12``, ``M_b22`` from the reduced mass matrix in ``(d_f, q_b, x_m)`` (coarse
    rates zero), the bulk ``M_b`` from the support module's bodies alone,
    ``J_theta_f``, ``J_theta_b`` from the platform's angular velocity on the same basis,
    and ``K_f``, ``C_f``, ``K_bm``, ``C_bm`` from the URDF's springs and damping.

    The linear model has no slot for a payload mode: its joints are locked at zero
    (:func:`rigid_payload`), so the payload is one rigid body, the analytic model's (and
    the mode's stiff limit); :func:`linearize` is where the mode is carried."""
    m, q = rigid_payload(m, q)
    full, basis = reduced_mass_matrix(m, q, "fine")
    sup, _ = reduced_mass_matrix(m, q, "fine", bodies="support")
    ix = Blocks.of(basis)
    f, b, x = ix.fine, ix.base, ix.modes
    theta = platform_jacobian(m, q)[3:] @ basis.s
    arrays = [basis.labels[i].removeprefix("x_") for i in x]
    k_f, c_f = _spring_and_damper(m, _fine_slides(m))
    k_bm, c_bm = _spring_and_damper(m, arrays)
    support = SupportMatrices(
        m_b=sup[np.ix_(b, b)],
        m_b12=full[np.ix_(b, x)],
        m_b22=full[np.ix_(x, x)],
        k_bm=k_bm,
        c_bm=c_bm,
        names=tuple(arrays),
    )
    return LinearModel(
        m_ef=full[np.ix_(f, f)],
        m_efb=full[np.ix_(f, b)],
        m_eb=full[np.ix_(b, b)],
        k_f=k_f,
        c_f=c_f,
        j_theta_f=theta[:, f],
        j_theta_b=theta[:, b],
        support=support,
    )


def exact_leg_matrices(m: PinocchioModel, q: Array) -> LegMatrices:
    """Exact leg blocks of Eq. 21: the leg-only reduced mass matrix in ``(q_p, q_b)``
    with the coarse legs rigid (Appendix A's convention for locked legs)."""
    mm, basis = reduced_mass_matrix(m, q, "platform", bodies="legs", coarse="rigid")
    p, b = _columns(basis.labels, "q_p"), _columns(basis.labels, "q_b")
    return LegMatrices(m_a=mm[np.ix_(p, p)], m_b=mm[np.ix_(b, b)], m_ab=mm[np.ix_(p, b)])


#: Inputs and outputs of :func:`linearize`: the support wrench at the base origin in base
#: axes and the fine-actuator forces; platform rotation, base motion, fine displacements
#: and the base acceleration (with its direct feedthrough) a feedforward would measure.
INPUTS = (("wrench", 6), ("fine_force", 3))
OUTPUTS = (("platform", 3), ("base", 6), ("fine", 3), ("base_acc", 6))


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
    consistent motions ``dq = S xi``, ``v = S xi'`` (``S`` from :func:`velocity_basis`);
    states ``(xi, xi')``, inputs :data:`INPUTS`, outputs :data:`OUTPUTS`. A payload mode's
    joints are states ``pm_*`` like the array modes ``x_*``, sprung and damped from the
    URDF, so every response includes the mode.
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
        i = m.v_index(name)
        stiff[i, i] = spring.stiffness
        damp[i, i] = float(model.damping[i])
    for name, value in (damping or {}).items():
        damp[m.v_index(name), m.v_index(name)] = value
    fine = [j for j in m.slides if j in _fine_slides(m)]
    b_tau = np.zeros((nv, 9))
    b_tau[:, :6] = base_jacobian(m, q).T  # generalized force per base wrench
    for col, name in enumerate(fine):
        b_tau[m.v_index(name), 6 + col] = 1.0  # an actuator force acts on its slide
    basis = velocity_basis(m, q, "fine")
    s = basis.s
    s_pinv = np.linalg.pinv(s)
    acc_q = s_pinv @ (da_dq - da_dtau @ stiff) @ s
    acc_v = s_pinv @ (da_dv - da_dtau @ damp) @ s
    acc_u = s_pinv @ da_dtau @ b_tau
    n = s.shape[1]
    zeros = np.zeros((n, n))
    a = np.block([[zeros, np.eye(n)], [acc_q, acc_v]])
    b = np.vstack([np.zeros((n, 9)), acc_u])
    theta = platform_jacobian(m, q)[3:] @ s
    base = base_jacobian(m, q) @ s
    select = np.zeros((len(fine), nv))
    for row, name in enumerate(fine):
        select[row, m.v_index(name)] = 1.0
    positions = np.vstack([theta, base, select @ s])
    c = np.vstack(
        [
            np.hstack([positions, np.zeros((positions.shape[0], n))]),
            base @ np.hstack([acc_q, acc_v]),
        ]
    )
    d = np.vstack([np.zeros((positions.shape[0], 9)), base @ acc_u])
    states = basis.labels + tuple(f"rate_{x}" for x in basis.labels)
    return StateSpace(a=a, b=b, c=c, d=d, inputs=INPUTS, outputs=OUTPUTS, states=states)


def locked_linearization(m: PinocchioModel, q: Array, *, c_f: float | None = None) -> StateSpace:
    """:func:`linearize` at the closed configuration ``q`` of the unlocked model ``m``
    with its coarse slides locked there; ``c_f`` overrides the fine damping [N*s/m]."""
    locked, q_locked = m.locked([f"{n}_slide" for n in m.leg_names[:3]], q)
    damping = None if c_f is None else dict.fromkeys(_fine_slides(m), c_f)
    return linearize(locked, q_locked, damping=damping)


def transmissibility(ss: StateSpace, freq_hz: Array) -> NDArray[np.complex128]:
    """``G_P`` from the state-space model alone: (platform rotation per support wrench)
    times the inverse of (base motion per support wrench), shape (n, 3, 6)."""
    h_theta = ss.frequency_response(freq_hz, "platform", "wrench")
    h_base = ss.frequency_response(freq_hz, "base", "wrench")
    return np.asarray(h_theta @ np.linalg.inv(h_base))


def plant(ss: StateSpace, freq_hz: Array) -> tuple[NDArray[np.complex128], NDArray[np.complex128]]:
    """``A(j w)`` (platform rotation per fine force) and ``C(j w)`` (base motion per fine
    force) straight from the state-space model, shapes (n, 3, 3) and (n, 6, 3)."""
    return (
        ss.frequency_response(freq_hz, "platform", "fine_force"),
        ss.frequency_response(freq_hz, "base", "fine_force"),
    )


def mobility(ss: StateSpace, freq_hz: Array) -> NDArray[np.complex128]:
    """``Y`` of Eq. 41 from the state-space model: base motion per fine displacement
    under fine forces, ``-H_bf H_df^-1`` (the sign of ``Y = U22^-1 U21``), (n, 6, 3)."""
    h_base = ss.frequency_response(freq_hz, "base", "fine_force")
    h_fine = ss.frequency_response(freq_hz, "fine", "fine_force")
    return np.asarray(-h_base @ np.linalg.inv(h_fine))
