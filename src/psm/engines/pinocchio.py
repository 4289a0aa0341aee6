"""Pinocchio adapter: the closed-loop model of the URDF, its configurations and mass matrices.

The URDF tree is loaded with a free-flyer root (the support module); the platform is a
free-flyer child of the base (its ``floating`` joint). The six ``<loop_joint>`` S joints
become ``RigidConstraintModel(CONTACT_3D)`` closures between the leg tip and the platform
point (docs/engines.md). Closed-loop configurations are found by Newton projection on the
closure equations with the actuated (prismatic) joints, the support module and the array
joints frozen; the closure error is computed here (Pinocchio's own ``contact_placement_error``
stays zero) and a configuration whose closure error exceeds :data:`CLOSURE_BOUND` is
refused.

Gravity is zero (the model is in orbit). Conventions: Pinocchio's free-flyer velocity is
``[v; omega]`` of the joint frame in the joint frame (LOCAL); positions here are world
positions of points; a platform pose is returned in the manipulator base frame B, as the
analytic model uses.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import NDArray

from psm.errors import ConvergenceError, EngineError, UrdfError
from psm.urdf import LoopClosure, read_closures, read_springs

Array = NDArray[np.float64]
ENGINE = "pinocchio"

#: Largest closure error [m] of a configuration the adapter will report: Newton reaches
#: ~1e-16 m; 1e-10 m leaves six orders for ill-conditioned poses and is still 1e-8 of a
#: leg length, far below any effect checked.
CLOSURE_BOUND = 1e-10
#: Newton stops at this closure error [m] (round-off of ~0.3 m positions is ~6e-17 m).
NEWTON_TOL = 1e-14


def _point_frame(closure: str, link: str) -> str:
    return f"{closure}_{link}_point"


@dataclass(frozen=True)
class ClosedLoopState:
    q: Array  # Pinocchio configuration (nq,)
    closure_error: float  # largest point mismatch [m]
    iterations: int


class PinocchioModel:
    """The manipulator URDF in Pinocchio, with its loop closures.

    ``leg_names`` are the legs in paper order (coarse 1-3, fine 4-6); each has joints
    ``<leg>_u1``, ``<leg>_u2``, ``<leg>_slide`` and a closure ``<leg>_s``.
    ``payload_joints`` are the joints the platform carries (a payload mode's hinges,
    :class:`~psm.design.PayloadMode`); the closed-loop projection leaves them where they
    are (at zero from :meth:`neutral`): they are not part of any loop.
    """

    def __init__(self, urdf_path: str | Path) -> None:
        self.urdf_path = Path(urdf_path)
        closures = read_closures(self.urdf_path)
        try:
            model = pin.buildModelFromUrdf(str(self.urdf_path), pin.JointModelFreeFlyer())
        except (RuntimeError, ValueError) as exc:
            raise UrdfError(f"Pinocchio cannot load {self.urdf_path}: {exc}") from None
        for c in closures:
            for link, xyz in ((c.link1, c.xyz1), (c.link2, c.xyz2)):
                if not model.existFrame(link):
                    raise UrdfError(f"closure {c.name}: Pinocchio model has no frame {link!r}")
                body = model.frames[model.getFrameId(link)]
                placement = body.placement * pin.SE3(np.eye(3), np.asarray(xyz, dtype=float))
                model.addFrame(
                    pin.Frame(
                        _point_frame(c.name, link),
                        body.parentJoint,
                        body.parentFrame,
                        placement,
                        pin.FrameType.OP_FRAME,
                    )
                )
        model.gravity = pin.Motion.Zero()  # in orbit: no gravity anywhere in psm
        self.springs = {sp.joint: sp for sp in read_springs(self.urdf_path)}
        self._setup(model, closures)

    def _setup(self, model: pin.Model, closures: list[LoopClosure]) -> None:
        """Constraint models from the closure point frames, and the joint indices."""
        self.model = model
        self._closures = closures
        self.leg_names = [c.link1.removesuffix("_upper") for c in closures]
        self.constraint_models = pin.StdVec_RigidConstraintModel()
        self._point_frames: list[tuple[int, int]] = []
        for c in closures:
            ids = tuple(model.getFrameId(_point_frame(c.name, link)) for link in (c.link1, c.link2))
            self._point_frames.append((ids[0], ids[1]))
            f1, f2 = (model.frames[i] for i in ids)
            self.constraint_models.append(
                pin.RigidConstraintModel(
                    pin.ContactType.CONTACT_3D,
                    model,
                    f1.parentJoint,
                    f1.placement,
                    f2.parentJoint,
                    f2.placement,
                    pin.ReferenceFrame.LOCAL,
                )
            )
        self.data = model.createData()
        self.constraint_datas = pin.StdVec_RigidConstraintData()
        for cm in self.constraint_models:
            self.constraint_datas.append(cm.createData())
        pin.initConstraintDynamics(model, self.data, self.constraint_models, self.constraint_datas)
        self.base_frame = model.getFrameId("base")
        self.platform_frame = model.getFrameId("platform")
        slides = [f"{n}_slide" for n in self.leg_names]
        self.slides = [j for j in slides if model.existJointName(j)]  # absent when locked
        self.slide_v = np.array([self.v_index(j) for j in self.slides], dtype=int)
        self.slide_q = np.array([self.q_index(j) for j in self.slides], dtype=int)
        passive = [f"{n}_u{k}" for n in self.leg_names for k in (1, 2)] + ["platform_float"]
        self.passive_v = np.concatenate([self.v_range(j) for j in passive])
        platform = self.joint_id("platform_float")
        #: Joints carried by the platform (a payload mode's hinges), in model order.
        self.payload_joints = [
            model.names[k]
            for k in range(platform + 1, model.njoints)
            if platform in model.supports[k]
        ]

    def locked(self, joints: list[str], q: Array) -> tuple[PinocchioModel, Array]:
        """This model with ``joints`` locked at their positions in ``q``
        (``buildReducedModel``), closures rebuilt from their frames; and the reduced
        configuration."""
        ids = [self.joint_id(j) for j in joints]
        reduced = pin.buildReducedModel(self.model, ids, q)
        keep = [k for k in range(1, self.model.njoints) if k not in ids]
        q_red = np.concatenate(
            [
                q[self.model.joints[k].idx_q : self.model.joints[k].idx_q + self.model.joints[k].nq]
                for k in keep
            ]
        )
        out = object.__new__(PinocchioModel)
        out.urdf_path = self.urdf_path
        out.springs = {j: s for j, s in self.springs.items() if j not in joints}
        out._setup(reduced, self._closures)
        return out, q_red

    # -- indices ------------------------------------------------------------------------
    def joint_id(self, name: str) -> int:
        """Pinocchio's index of the joint ``name``; a missing joint is a UrdfError."""
        if not self.model.existJointName(name):
            raise UrdfError(f"{self.urdf_path.name}: no joint {name!r}")
        return int(self.model.getJointId(name))

    def q_index(self, name: str) -> int:
        """Index of a 1-DOF joint's position in the configuration (first, for a
        multi-DOF joint)."""
        return int(self.model.joints[self.joint_id(name)].idx_q)

    def v_index(self, name: str) -> int:
        """Index of a joint's (first) velocity coordinate."""
        return int(self.model.joints[self.joint_id(name)].idx_v)

    def v_range(self, name: str) -> Array:
        """Indices of every velocity coordinate of a joint."""
        j = self.model.joints[self.joint_id(name)]
        return np.arange(j.idx_v, j.idx_v + j.nv)

    # -- configurations -----------------------------------------------------------------
    def neutral(self) -> Array:
        """Home configuration: every joint at zero, free-flyers at identity [-]."""
        return np.asarray(pin.neutral(self.model), dtype=float)

    def closure_residual(self, q: Array) -> Array:
        """World position of each leg tip minus its platform point [m], shape (6, 3)."""
        pin.framesForwardKinematics(self.model, self.data, q)
        return np.array(
            [
                self.data.oMf[a].translation - self.data.oMf[b].translation
                for a, b in self._point_frames
            ]
        )

    def closure_jacobian(self, q: Array) -> Array:
        """Derivative of :meth:`closure_residual` (flattened, 18) by the velocity (nv)."""
        pin.computeJointJacobians(self.model, self.data, q)
        pin.updateFramePlacements(self.model, self.data)
        rows = []
        frame = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        for a, b in self._point_frames:
            ja = pin.getFrameJacobian(self.model, self.data, a, frame)[:3]
            jb = pin.getFrameJacobian(self.model, self.data, b, frame)[:3]
            rows.append(ja - jb)
        return np.vstack(rows)

    def constraint_jacobian(self, q: Array) -> Array:
        """Jacobian (18 x nv) of the six ``RigidConstraintModel`` closures, from
        Pinocchio's own constraint machinery (LOCAL frames of the contact points)."""
        v = np.zeros(self.model.nv)
        pin.constraintDynamics(
            self.model,
            self.data,
            q,
            v,
            v,
            self.constraint_models,
            self.constraint_datas,
            pin.ProximalSettings(1e-12, 1e-12, 1),
        )
        return np.array(
            pin.getConstraintsJacobian(
                self.model, self.data, self.constraint_models, self.constraint_datas
            )
        )

    def solve_closed_loop(
        self, actuators: Array, q_guess: Array | None = None, max_iter: int = 50
    ) -> ClosedLoopState:
        """Closed-loop configuration with the six prismatic joints at ``actuators`` [m].

        Newton on the 18 closure equations in the 18 passive velocities (12 U joints, the
        platform free-flyer). Refused (:class:`EngineError`) if the closure error stays
        above :data:`CLOSURE_BOUND`.
        """
        if len(self.slides) != 6:
            raise EngineError(ENGINE, "solve_closed_loop needs all six actuators unlocked")
        q = self.neutral() if q_guess is None else np.array(q_guess, dtype=float)
        q[self.slide_q] = np.asarray(actuators, dtype=float)
        err = np.inf
        for it in range(max_iter + 1):
            res = self.closure_residual(q).ravel()
            err = float(np.max(np.abs(res)))
            if err <= NEWTON_TOL:
                break
            if it == max_iter:
                break
            jac = self.closure_jacobian(q)[:, self.passive_v]
            try:
                step = np.linalg.solve(jac, -res)
            except np.linalg.LinAlgError:
                raise EngineError(
                    ENGINE,
                    "closure Jacobian is singular (a singular configuration of the closed loop)",
                ) from None
            dv = np.zeros(self.model.nv)
            dv[self.passive_v] = step
            q = pin.integrate(self.model, q, dv)
        if err > CLOSURE_BOUND:
            raise EngineError(
                ENGINE, f"closure error after {max_iter} Newton steps", err, CLOSURE_BOUND
            )
        if not np.isfinite(err):
            raise ConvergenceError("Pinocchio closed-loop projection", err, CLOSURE_BOUND, it)
        return ClosedLoopState(q=q, closure_error=err, iterations=it)

    def solve_at_rotation(
        self, coarse: Array, rotation: Array, q_guess: Array | None = None, max_iter: int = 50
    ) -> ClosedLoopState:
        """Closed-loop configuration with the three coarse slides at ``coarse`` [m] and the
        platform at ``rotation`` (P->B, relative to the base): the fine slides are free, so
        their positions in the result are the fine displacements that reach ``rotation``
        with those coarse lengths.

        Newton on the 18 closure equations and the three of the orientation error
        ``log(R_target^T R)`` in the 12 U joints, the platform free-flyer and the fine
        slides (21 unknowns); the orientation error's derivative is ``Jlog3`` times the
        platform's angular velocity in its own frame (the base is not moved). Refused
        (:class:`EngineError`) if the closure error stays above :data:`CLOSURE_BOUND` or
        the orientation error above :data:`CLOSURE_BOUND` [rad]."""
        if len(self.slides) != 6:
            raise EngineError(ENGINE, "solve_at_rotation needs all six actuators unlocked")
        target = np.asarray(rotation, dtype=float)
        q = self.neutral() if q_guess is None else np.array(q_guess, dtype=float)
        q[self.slide_q[:3]] = np.asarray(coarse, dtype=float)
        free = np.concatenate([self.passive_v, self.slide_v[3:]])
        platform_v = self.v_range("platform_float")
        # the platform frame in its joint's frame: a joint rotation exp(w) turns the frame
        # by exp(B^T w)
        frame_rot = np.asarray(self.model.frames[self.platform_frame].placement.rotation)
        err = turn = np.inf
        for it in range(max_iter + 1):
            _, r = self.platform_pose(q)
            rel = target.T @ r
            res = np.concatenate([self.closure_residual(q).ravel(), pin.log3(rel)])
            err = float(np.max(np.abs(res[:18])))
            turn = float(np.max(np.abs(res[18:])))
            if (err <= NEWTON_TOL and turn <= NEWTON_TOL) or it == max_iter:
                break
            orient = np.zeros((3, self.model.nv))
            orient[:, platform_v[3:]] = pin.Jlog3(rel) @ frame_rot.T  # LOCAL angular part
            jac = np.vstack([self.closure_jacobian(q), orient])[:, free]
            try:
                step = np.linalg.solve(jac, -res)
            except np.linalg.LinAlgError:
                raise EngineError(
                    ENGINE, "closure Jacobian at a held orientation is singular"
                ) from None
            dv = np.zeros(self.model.nv)
            dv[free] = step
            q = pin.integrate(self.model, q, dv)
        if not (np.isfinite(err) and np.isfinite(turn)):
            raise ConvergenceError(
                "Pinocchio closure at a held orientation", err, CLOSURE_BOUND, it
            )
        if err > CLOSURE_BOUND or turn > CLOSURE_BOUND:
            raise EngineError(
                ENGINE,
                f"closure at a held orientation after {max_iter} Newton steps (orientation "
                f"error {turn:.1e} rad)",
                err,
                CLOSURE_BOUND,
            )
        return ClosedLoopState(q=q, closure_error=err, iterations=it)

    def fine_positions(self, q: Array) -> Array:
        """Positions of the three fine slides in ``q`` [m] (their displacements)."""
        return np.asarray(q[self.slide_q[3:]], dtype=float)

    def solve_path(self, actuators: Array) -> list[Array]:
        """Closed-loop configurations along a sequence of actuator sets (N, 6) [m], each
        Newton solve warm-started from the previous configuration."""
        out: list[Array] = []
        q = None
        for d in np.asarray(actuators, dtype=float):
            q = self.solve_closed_loop(d, q).q
            out.append(q)
        return out

    def platform_pose(self, q: Array) -> tuple[Array, Array]:
        """Platform origin [m] and rotation P->B [-], in the manipulator base frame B."""
        pin.framesForwardKinematics(self.model, self.data, q)
        rel = self.data.oMf[self.base_frame].actInv(self.data.oMf[self.platform_frame])
        return np.array(rel.translation), np.array(rel.rotation)

    # -- mass matrices ------------------------------------------------------------------
    def tree_mass_matrix(self, q: Array) -> Array:
        """Joint-space mass matrix of the tree (closures ignored) [SI], ``crba``."""
        m = pin.crba(self.model, self.data, q)
        return np.asarray(np.triu(m) + np.triu(m, 1).T)


def mass_matrix(
    urdf_path: str | Path,
    joint_positions: dict[str, float],
    *,
    free_base: bool,
    base_position: Array | None = None,
    base_rotation: Array | None = None,
    order: list[str] | None = None,
) -> tuple[Array, list[str]]:
    """``crba`` of a URDF in psm's convention: for a free base the free-flyer velocity
    ``[v; omega]`` of the root link in its own frame, then the joints in ``order``
    (default: Pinocchio's order), each at ``joint_positions[name]`` (default 0)."""
    try:
        model = (
            pin.buildModelFromUrdf(str(urdf_path), pin.JointModelFreeFlyer())
            if free_base
            else pin.buildModelFromUrdf(str(urdf_path))
        )
    except (RuntimeError, ValueError) as exc:
        raise UrdfError(f"Pinocchio cannot load {urdf_path}: {exc}") from None
    data = model.createData()
    q = pin.neutral(model)
    first = 2 if free_base else 1
    names = [model.names[j] for j in range(first, model.njoints)]
    for j in range(first, model.njoints):
        joint = model.joints[j]
        if joint.nq != 1:
            raise UrdfError(f"{Path(urdf_path).name}: joint {model.names[j]!r} is not 1-DOF")
        q[joint.idx_q] = joint_positions.get(model.names[j], 0.0)
    if free_base:
        pos = np.zeros(3) if base_position is None else np.asarray(base_position)
        rot = np.eye(3) if base_rotation is None else np.asarray(base_rotation)
        q[:7] = pin.SE3ToXYZQUAT(pin.SE3(rot, pos))
    m = pin.crba(model, data, q)
    m = np.triu(m) + np.triu(m, 1).T
    order = names if order is None else order
    missing = sorted(set(order) - set(names))
    if missing:
        raise UrdfError(f"{Path(urdf_path).name} has no 1-DOF joints {missing}")
    nb = 6 if free_base else 0
    idx = list(range(nb)) + [model.joints[model.getJointId(nm)].idx_v for nm in order]
    return np.asarray(m[np.ix_(idx, idx)]), list(order)
