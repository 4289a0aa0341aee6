"""PyBullet adapter: the same URDF, its closures as point constraints, time-domain settling.

PyBullet turns a ``floating`` joint into a fixed one (docs/engines.md), so the URDF is cut at
``platform_float``: the tree (support module, arrays, base, legs) is one multibody, the
platform with its payload and sockets a second body, and each ``<loop_joint>`` becomes a
``JOINT_POINT2POINT`` constraint between the leg's upper part and the platform. A payload
mode (:class:`~psm.design.PayloadMode`) puts movable joints into that second body: the
"payload joints", sprung and damped like those of the tree.

Settings that would otherwise spoil a comparison (docs/engines.md, each applied here): the
default linear and angular damping of 0.04 removed from every link, URDF joint damping
removed (the adapter applies every spring and damper itself, ``f = -k (q - q0) - c qd``,
explicitly each step), the default velocity motors switched off, constraints strengthened
from the default 500 N to :data:`CLOSURE_MAX_FORCE`, the Dantzig LCP solver with a 1e-12
residual threshold, zero gravity, inertias taken from the file. Poses are read from the
exact centre-of-mass entries and converted to link frames in numpy (PyBullet's transform
helpers are single precision).

The coarse legs follow commanded positions through PyBullet's position motors (a
velocity-level constraint of the solver, not an explicit spring); the fine legs are held
by their springs ``k_f`` only. Kinematic settling uses a caller-given fine-leg damping
(statics do not depend on it) so that transients die in a fraction of a second instead
of the tens of seconds the light ``c_f`` would take. While settling, the payload joints
are held at their springs' zero by position motors: in zero gravity a platform at rest
loads them with nothing, so that is their static position, and an explicit spring of a
few hundred Hz would be near the stability limit of the settling step
(:data:`SETTLE_TIME_STEP`); :meth:`PyBulletModel.hold_payload` releases them for a run.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import sys
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from psm.errors import EngineError, UrdfError
from psm.model.rotations import rotation_base_from_platform, skew
from psm.urdf import read_closures, read_springs, split_floating


def _flush_c_stdio() -> None:
    """Flush C's stdout buffer, so that what C++ printed goes where fd 1 points now."""
    with contextlib.suppress(OSError, AttributeError):  # no libc symbol table
        ctypes.CDLL(None).fflush(None)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Silence what the C++ side of PyBullet prints on stdout (build time, solver name)."""
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):  # stdout replaced (pytest capture)
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    with open(os.devnull, "w") as devnull:
        os.dup2(devnull.fileno(), fd)
        try:
            yield
        finally:
            _flush_c_stdio()
            os.dup2(saved, fd)
            os.close(saved)


with _quiet():
    import pybullet as pb


@contextlib.contextmanager
def engine_errors(what: str) -> Iterator[None]:
    """Re-raise PyBullet's own error as :class:`EngineError`, naming what was being done."""
    try:
        yield
    except pb.error as exc:
        raise EngineError(ENGINE, f"{what}: {exc}") from None


Array = NDArray[np.float64]
ENGINE = "pybullet"

#: Constraint force limit [N]: the default 500 N lets a closure open by decimetres.
CLOSURE_MAX_FORCE = 1e7
#: Coarse position-motor force limit [N].
COARSE_MAX_FORCE = 1e6
#: Solver residual threshold (default 1e-7 leaves 1e-7 m closure errors).
SOLVER_RESIDUAL = 1e-12
#: Time step of kinematic settling [s]. Statics do not depend on it; the stiffest
#: explicit element, a fine spring of the reference design (k_f = 50 kN/m) on its 0.25 kg
#: upper part alone (447 rad/s), gives omega * dt = 0.45, a factor 4 inside the
#: stability limit 2 of the integrator.
SETTLE_TIME_STEP = 1e-3
#: Largest closure error [m] of a state the adapter will report. At rest, with the
#: solver settings above, closures close to ~1e-12 m; 1e-8 m bounds what a 1e-12
#: solver residual can leave under the loads of a settling transient (docs/engines.md:
#: 5.6e-9 m under a 1400 N base force).
CLOSURE_BOUND = 1e-8
#: Settling stops when the platform rotation changes by less than this over a check
#: interval [rad], and fails after :data:`SETTLE_MAX_TIME` of simulated time.
SETTLE_TOL = 1e-13
SETTLE_MAX_TIME = 20.0


def _quat_to_matrix(q: tuple[float, ...]) -> Array:
    x, y, z, w = q
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def _matrix_to_quat(r: Array) -> list[float]:
    w = np.sqrt(max(0.0, 1.0 + r[0, 0] + r[1, 1] + r[2, 2])) / 2.0
    if w > 1e-6:
        return [
            (r[2, 1] - r[1, 2]) / (4 * w),
            (r[0, 2] - r[2, 0]) / (4 * w),
            (r[1, 0] - r[0, 1]) / (4 * w),
            w,
        ]
    i = int(np.argmax(np.diag(r)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = np.sqrt(max(0.0, 1.0 + r[i, i] - r[j, j] - r[k, k])) * 2.0
    q = [0.0, 0.0, 0.0, 0.0]
    q[i] = s / 4.0
    q[j] = (r[j, i] + r[i, j]) / s
    q[k] = (r[k, i] + r[i, k]) / s
    q[3] = (r[k, j] - r[j, k]) / s
    return q


def spring_torques(
    terms: list[tuple[float, float, float]], q: list[float], qd: list[float]
) -> list[float]:
    """Spring and damper torques ``-k (q - q0) - c qd`` of joints with ``terms`` ``(k, q0,
    c)`` at positions ``q`` and rates ``qd``, in plain floats: the per-step path, the same
    operations (so the same bits) as on numpy arrays, without numpy's per-call cost."""
    return [-k * (x - x0) - c * xd for (k, x0, c), x, xd in zip(terms, q, qd, strict=True)]


@dataclass(frozen=True)
class SettledState:
    """Platform pose in the base frame B after settling, and how it was reached."""

    t: Array  # [m]
    r: Array  # P->B
    closure_error: float  # [m]
    steps: int
    coarse: Array  # coarse joint positions reached [m]
    fine: Array  # fine joint positions reached [m]


class PyBulletModel:
    """The manipulator URDF in a private PyBullet server (DIRECT), zero gravity.

    ``fixed_support`` clamps the support module (kinematic checks); otherwise it floats.
    """

    def __init__(
        self,
        urdf_path: str | Path,
        *,
        time_step: float = SETTLE_TIME_STEP,
        fixed_support: bool = True,
    ) -> None:
        self.urdf_path = Path(urdf_path)
        self.time_step = time_step
        closures = read_closures(self.urdf_path)
        self.springs = {s.joint: s for s in read_springs(self.urdf_path)}
        tree_text, plat_text, xyz, rpy, parent = split_floating(self.urdf_path)
        if parent != "base":
            raise UrdfError(f"platform_float must hang from 'base', not {parent!r}")
        self._tmp = tempfile.TemporaryDirectory(prefix="psm_pybullet_")
        tree_path = Path(self._tmp.name) / "tree.urdf"
        plat_path = Path(self._tmp.name) / "platform.urdf"
        tree_path.write_text(tree_text, encoding="utf-8")
        plat_path.write_text(plat_text, encoding="utf-8")
        with _quiet():
            self.client = pb.connect(pb.DIRECT)
        c = self.client
        try:
            pb.setGravity(0, 0, 0, physicsClientId=c)
            with _quiet():
                pb.setPhysicsEngineParameter(
                    fixedTimeStep=time_step,
                    numSubSteps=0,
                    constraintSolverType=pb.CONSTRAINT_SOLVER_LCP_DANTZIG,
                    solverResidualThreshold=SOLVER_RESIDUAL,
                    erp=0.8,
                    physicsClientId=c,
                )
            flags = pb.URDF_USE_INERTIA_FROM_FILE
            self.tree = pb.loadURDF(
                str(tree_path),
                [0, 0, 0],
                [0, 0, 0, 1],
                useFixedBase=fixed_support,
                flags=flags,
                physicsClientId=c,
            )
            self.joint_index = {
                pb.getJointInfo(self.tree, j, physicsClientId=c)[1].decode(): j
                for j in range(pb.getNumJoints(self.tree, physicsClientId=c))
            }
            self.link_index = {
                pb.getJointInfo(self.tree, j, physicsClientId=c)[12].decode(): j
                for j in range(pb.getNumJoints(self.tree, physicsClientId=c))
            }
            self.link_index[pb.getBodyInfo(self.tree, physicsClientId=c)[0].decode()] = -1
            base_pos, base_rot = self.link_frame(self.tree, self.link_index["base"])
            r0 = rotation_base_from_platform(rpy)
            p_pos = base_pos + base_rot @ xyz
            p_rot = base_rot @ r0
            self.platform = pb.loadURDF(
                str(plat_path),
                p_pos.tolist(),
                _matrix_to_quat(p_rot),
                useFixedBase=False,
                flags=flags,
                physicsClientId=c,
            )
            # the loaded position is of the link frame; PyBullet puts the COM there: fix it
            self._set_body_link_pose(self.platform, p_pos, p_rot)
            # the URDF's joint damping, applied by psm itself from here on
            self.urdf_damping = {
                j: float(pb.getJointInfo(self.tree, j, physicsClientId=c)[6])
                for j in range(pb.getNumJoints(self.tree, physicsClientId=c))
            }
            self._payload_joints_from_platform()
            for body in (self.tree, self.platform):
                for link in range(-1, pb.getNumJoints(body, physicsClientId=c)):
                    pb.changeDynamics(
                        body,
                        link,
                        linearDamping=0.0,
                        angularDamping=0.0,
                        jointDamping=0.0,
                        physicsClientId=c,
                    )
            n = pb.getNumJoints(self.tree, physicsClientId=c)
            pb.setJointMotorControlArray(
                self.tree, list(range(n)), pb.VELOCITY_CONTROL, forces=[0.0] * n, physicsClientId=c
            )
            self._payload_held = True  # the default motors hold them: switch those off
            self.hold_payload(False)
            self.leg_names = [cl.link1.removesuffix("_upper") for cl in closures]
            self.constraints = []
            for cl in closures:
                if cl.link2 != "platform":
                    raise UrdfError(f"closure {cl.name} must end on 'platform'")
                parent_link = self.link_index[cl.link1]
                pivot_parent = self._pivot_in_com(self.tree, parent_link, cl.xyz1)
                pivot_child = self._pivot_in_com(self.platform, -1, cl.xyz2)
                cid = pb.createConstraint(
                    self.tree,
                    parent_link,
                    self.platform,
                    -1,
                    pb.JOINT_POINT2POINT,
                    [0, 0, 0],
                    pivot_parent.tolist(),
                    pivot_child.tolist(),
                    physicsClientId=c,
                )
                pb.changeConstraint(cid, maxForce=CLOSURE_MAX_FORCE, physicsClientId=c)
                self.constraints.append((cid, parent_link, cl.xyz1, cl.xyz2))
        except pb.error as exc:
            self.close()
            raise EngineError(ENGINE, f"cannot set up {self.urdf_path.name}: {exc}") from None
        self.slide = [self.joint_index[f"{n}_slide"] for n in self.leg_names]
        self.coarse_joints = self.slide[:3]
        self.fine_joints = self.slide[3:]
        # sprung joints of the tree; those of the platform body are payload joints
        self.spring_joints = [
            (self.joint_index[j], s.stiffness, s.reference)
            for j, s in self.springs.items()
            if j in self.joint_index
        ]
        slides = {f"{n}_slide" for n in self.leg_names}
        #: Joints a run may start with a rate (a kick): outside the loops, the sprung joints
        #: of the tree that are not legs (array joints) and the payload joints.
        self.kickable = tuple(
            [j for j in self.springs if j in self.joint_index and j not in slides]
            + list(self.payload_joint_names)
        )
        self.steps = 0
        self.fixed_support = fixed_support
        self._hold: int | None = None

    def _payload_joints_from_platform(self) -> None:
        """The movable joints of the platform body (a payload mode's hinges), in body
        order: names, indices, springs ``(index, k, q0)`` (k = 0 if unsprung) and URDF
        damping by index. A sprung joint in neither body is an error."""
        c = self.client
        info = [
            pb.getJointInfo(self.platform, j, physicsClientId=c)
            for j in range(pb.getNumJoints(self.platform, physicsClientId=c))
        ]
        movable = [i for i in info if i[2] != pb.JOINT_FIXED]
        self.payload_joint_names = tuple(i[1].decode() for i in movable)
        self.payload_joints = [int(i[0]) for i in movable]
        self.payload_damping = {int(i[0]): float(i[6]) for i in movable}
        self.payload_spring_joints = []
        for i in movable:
            spring = self.springs.get(i[1].decode())
            k, q0 = (0.0, 0.0) if spring is None else (spring.stiffness, spring.reference)
            self.payload_spring_joints.append((int(i[0]), k, q0))
        for name in self.springs:
            if name not in self.joint_index and name not in self.payload_joint_names:
                raise UrdfError(f"<spring joint={name!r}> names no movable joint of either body")

    def hold_payload(self, hold: bool) -> None:
        """Hold the payload joints at their springs' zero by position motors (settling),
        or release them (motors off: a run applies their springs and dampers itself)."""
        joints, c = self.payload_joints, self.client
        if not joints or hold == self._payload_held:
            return
        with engine_errors("hold or release the payload joints"):
            if hold:
                pb.setJointMotorControlArray(
                    self.platform,
                    joints,
                    pb.POSITION_CONTROL,
                    targetPositions=[q0 for _, _, q0 in self.payload_spring_joints],
                    targetVelocities=[0.0] * len(joints),
                    forces=[COARSE_MAX_FORCE] * len(joints),
                    positionGains=[0.05] * len(joints),
                    velocityGains=[1.0] * len(joints),
                    physicsClientId=c,
                )
            else:
                pb.setJointMotorControlArray(
                    self.platform,
                    joints,
                    pb.VELOCITY_CONTROL,
                    forces=[0.0] * len(joints),
                    physicsClientId=c,
                )
        self._payload_held = hold

    def set_time_step(self, dt: float) -> None:
        self.time_step = dt
        with engine_errors("set the time step"):
            pb.setPhysicsEngineParameter(fixedTimeStep=dt, physicsClientId=self.client)

    @property
    def held(self) -> bool:
        """Whether a free support module is clamped to the world (:meth:`hold_support`)."""
        return self._hold is not None

    def hold_support(self, hold: bool) -> None:
        """Clamp a free support module to the world (a fixed constraint) or release it."""
        if self.fixed_support:
            return
        with engine_errors("hold or release the support module"):
            if hold and self._hold is None:
                pos, orn = pb.getBasePositionAndOrientation(self.tree, physicsClientId=self.client)
                self._hold = pb.createConstraint(
                    self.tree,
                    -1,
                    -1,
                    -1,
                    pb.JOINT_FIXED,
                    [0, 0, 0],
                    [0, 0, 0],
                    pos,
                    childFrameOrientation=orn,
                    physicsClientId=self.client,
                )
                pb.changeConstraint(
                    self._hold, maxForce=CLOSURE_MAX_FORCE, physicsClientId=self.client
                )
            elif not hold and self._hold is not None:
                pb.removeConstraint(self._hold, physicsClientId=self.client)
                self._hold = None

    def move_hold(self, com_position: Array, com_rotation: Array) -> None:
        """Move the clamp of a held support module: its centre-of-mass frame to
        ``com_position`` [m] with principal axes ``com_rotation`` (world)."""
        if self._hold is None:
            raise EngineError(ENGINE, "move_hold needs a free support module that is held")
        with engine_errors("move the held support module"):
            pb.changeConstraint(
                self._hold,
                jointChildPivot=np.asarray(com_position).tolist(),
                jointChildFrameOrientation=_matrix_to_quat(np.asarray(com_rotation)),
                maxForce=CLOSURE_MAX_FORCE,
                physicsClientId=self.client,
            )

    # -- frames -------------------------------------------------------------------------
    def inertial_frame(self, body: int, link: int) -> tuple[Array, Array]:
        info = pb.getDynamicsInfo(body, link, physicsClientId=self.client)
        return np.array(info[3]), _quat_to_matrix(info[4])

    def _pivot_in_com(self, body: int, link: int, xyz: Array) -> Array:
        pos, rot = self.inertial_frame(body, link)
        return np.asarray(rot.T @ (np.asarray(xyz) - pos))

    def com_frame(self, body: int, link: int) -> tuple[Array, Array]:
        c = self.client
        if link == -1:
            p, q = pb.getBasePositionAndOrientation(body, physicsClientId=c)
        else:
            s = pb.getLinkState(body, link, computeForwardKinematics=True, physicsClientId=c)
            p, q = s[0], s[1]
        return np.array(p), _quat_to_matrix(q)

    def link_frame(self, body: int, link: int) -> tuple[Array, Array]:
        """World pose of a link's URDF frame, from the exact centre-of-mass entries."""
        cp, cr = self.com_frame(body, link)
        ip, ir = self.inertial_frame(body, link)
        rot = cr @ ir.T
        return cp - rot @ ip, rot

    def _set_body_link_pose(self, body: int, pos: Array, rot: Array) -> None:
        ip, ir = self.inertial_frame(body, -1)
        com_rot = rot @ ir
        com_pos = pos + rot @ ip
        pb.resetBasePositionAndOrientation(
            body, com_pos.tolist(), _matrix_to_quat(com_rot), physicsClientId=self.client
        )

    def platform_pose(self) -> tuple[Array, Array]:
        """Platform origin [m] and rotation P->B in the manipulator base frame B."""
        bp, br = self.link_frame(self.tree, self.link_index["base"])
        pp, pr = self.link_frame(self.platform, -1)
        return br.T @ (pp - bp), br.T @ pr

    def closure_error(self) -> float:
        """Largest distance between a leg tip and its platform point [m]."""
        worst = 0.0
        pp, pr = self.link_frame(self.platform, -1)
        for _cid, link, xyz1, xyz2 in self.constraints:
            lp, lr = self.link_frame(self.tree, link)
            gap = (lp + lr @ xyz1) - (pp + pr @ xyz2)
            worst = max(worst, float(np.linalg.norm(gap)))
        return worst

    def fine_stroke_limit(self) -> float:
        """Smallest distance from zero to an end of the fine joints' URDF limits [m]."""
        with engine_errors("read the fine joint limits"):
            ends = [
                pb.getJointInfo(self.tree, j, physicsClientId=self.client)[8:10]
                for j in self.fine_joints
            ]
        return float(min(min(abs(lo), abs(hi)) for lo, hi in ends))

    def joint_positions(self, joints: list[int]) -> tuple[Array, Array]:
        states = pb.getJointStates(self.tree, joints, physicsClientId=self.client)
        return np.array([s[0] for s in states]), np.array([s[1] for s in states])

    # -- stepping -----------------------------------------------------------------------
    def apply_springs(self, damping: dict[int, float]) -> None:
        """Spring and damper torques ``-k (q - q0) - c qd`` on every sprung joint for the
        next step, ``c`` from ``damping`` (joint index -> N*s/m or N*m*s/rad, default 0)."""
        self._springs_step(self._spring_terms(damping))

    def _spring_terms(
        self, damping: dict[int, float]
    ) -> tuple[list[int], list[tuple[float, float, float]]]:
        """The sprung joints and their ``(k, q0, c)`` for :meth:`_springs_step`."""
        joints = [j for j, _, _ in self.spring_joints]
        terms = [(k, q0, damping.get(j, 0.0)) for j, k, q0 in self.spring_joints]
        return joints, terms

    def _springs_step(self, springs: tuple[list[int], list[tuple[float, float, float]]]) -> None:
        """:meth:`apply_springs` on terms made once (the per-step path: plain floats, the
        same operations as ``-k (q - q0) - c qd`` on numpy scalars, so the same bits)."""
        joints, terms = springs
        states = pb.getJointStates(self.tree, joints, physicsClientId=self.client)
        forces = spring_torques(terms, [s[0] for s in states], [s[1] for s in states])
        pb.setJointMotorControlArray(
            self.tree, joints, pb.TORQUE_CONTROL, forces=forces, physicsClientId=self.client
        )

    def command_coarse(self, positions: Array) -> None:
        """Drive the coarse slides to ``positions`` [m] with PyBullet's position motors."""
        pb.setJointMotorControlArray(
            self.tree,
            self.coarse_joints,
            pb.POSITION_CONTROL,
            targetPositions=[float(x) for x in positions],
            targetVelocities=[0.0] * 3,
            forces=[COARSE_MAX_FORCE] * 3,
            positionGains=[0.05] * 3,
            velocityGains=[1.0] * 3,
            physicsClientId=self.client,
        )

    def settle(self, coarse: Array, *, damping: float, check_every: float = 0.05) -> SettledState:
        """Command the coarse legs, let the platform come to rest, read its pose.

        ``damping`` [N*s/m] is the fine-leg damping used while settling; the payload
        joints stay held at their springs' zero (module docstring). Raises
        :class:`EngineError` if it does not settle within :data:`SETTLE_MAX_TIME` or if the
        closure error exceeds :data:`CLOSURE_BOUND`.
        """
        self.hold_support(True)
        self.hold_payload(True)
        self.set_time_step(SETTLE_TIME_STEP)
        with engine_errors("settle"):
            return self._settle(np.asarray(coarse, dtype=float), damping, check_every)

    def _settle(self, coarse: Array, damping: float, check_every: float) -> SettledState:
        self.command_coarse(coarse)
        springs = self._spring_terms(dict.fromkeys(self.fine_joints, damping))
        client = self.client
        per_check = max(1, round(check_every / self.time_step))
        max_checks = int(SETTLE_MAX_TIME / check_every)
        _, previous = self.platform_pose()
        change = np.inf
        for _check in range(max_checks):
            for _ in range(per_check):
                self._springs_step(springs)
                pb.stepSimulation(physicsClientId=client)
            self.steps += per_check
            t, r = self.platform_pose()
            if not np.all(np.isfinite(r)):
                raise EngineError(ENGINE, "simulation diverged (non-finite platform pose)")
            change = float(np.linalg.norm(r - previous))
            previous = r
            qc, _ = self.joint_positions(self.coarse_joints)
            if change < SETTLE_TOL and np.max(np.abs(qc - coarse)) < 1e-12:
                break
        else:
            raise EngineError(
                ENGINE,
                f"platform did not settle within {SETTLE_MAX_TIME} s "
                f"(last change {change:.3e} rad)",
                change,
                SETTLE_TOL,
            )
        err = self.closure_error()
        if err > CLOSURE_BOUND:
            raise EngineError(ENGINE, "closure error after settling", err, CLOSURE_BOUND)
        qc, _ = self.joint_positions(self.coarse_joints)
        qf, _ = self.joint_positions(self.fine_joints)
        return SettledState(t=t, r=r, closure_error=err, steps=self.steps, coarse=qc, fine=qf)

    def close(self) -> None:
        try:
            if pb.isConnected(physicsClientId=self.client):
                pb.disconnect(physicsClientId=self.client)
        except (AttributeError, pb.error):
            pass
        self._tmp.cleanup()

    def __enter__(self) -> PyBulletModel:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# --------------------------------------------------------------------------------------
# mass matrices of any URDF


def free_base_map(inertial_pos: Array, inertial_rot: Array) -> Array:
    """Map from link-frame base velocity ``[v_L; omega_L]`` (Pinocchio's free-flyer, both
    in the root link frame) to PyBullet's base velocity ``[omega_I; v_I]`` (the angular
    velocity first, both in the principal inertial frame I at the centre of mass, with
    position ``c`` and rotation ``R_i`` in the link frame):

        omega_I = R_i^T omega_L,   v_I = R_i^T (v_L + omega_L x c).
    """
    rt = inertial_rot.T
    b = np.zeros((6, 6))
    b[:3, 3:] = rt
    b[3:, :3] = rt
    b[3:, 3:] = -rt @ skew(inertial_pos)
    return b


def mass_matrix(
    urdf_path: str | Path,
    joint_positions: dict[str, float],
    *,
    free_base: bool,
    base_position: Array | None = None,
    base_rotation: Array | None = None,
    search_path: str | None = None,
    order: list[str] | None = None,
) -> tuple[Array, list[str]]:
    """``calculateMassMatrix`` of a URDF in psm's convention.

    Coordinates: for a free base ``[v; omega]`` of the root link frame expressed in that
    frame (PyBullet's ``[omega; v]`` at the principal inertial frame converted with
    :func:`free_base_map`), then the movable joints in ``order`` (default: PyBullet's
    order), each at ``joint_positions[name]`` (default 0). Returns ``(M, joint names)``.
    """
    with _quiet():
        client = pb.connect(pb.DIRECT)
    try:
        if search_path is not None:
            pb.setAdditionalSearchPath(search_path, physicsClientId=client)
        with _quiet():
            body = pb.loadURDF(
                str(urdf_path),
                [0, 0, 0],
                [0, 0, 0, 1],
                useFixedBase=not free_base,
                flags=pb.URDF_USE_INERTIA_FROM_FILE,
                physicsClientId=client,
            )
        n = pb.getNumJoints(body, physicsClientId=client)
        info = [pb.getJointInfo(body, j, physicsClientId=client) for j in range(n)]
        movable = [j for j in range(n) if info[j][2] != pb.JOINT_FIXED]
        names = [info[j][1].decode() for j in movable]
        q = [float(joint_positions.get(nm, 0.0)) for nm in names]
        for j, qj in zip(movable, q, strict=True):
            pb.resetJointState(body, j, qj, physicsClientId=client)
        ip_, iq_ = pb.getDynamicsInfo(body, -1, physicsClientId=client)[3:5]
        ip, ir = np.array(ip_), _quat_to_matrix(iq_)
        if free_base:
            pos = np.zeros(3) if base_position is None else np.asarray(base_position)
            rot = np.eye(3) if base_rotation is None else np.asarray(base_rotation)
            pb.resetBasePositionAndOrientation(
                body, (pos + rot @ ip).tolist(), _matrix_to_quat(rot @ ir), physicsClientId=client
            )
        m = np.array(pb.calculateMassMatrix(body, q, physicsClientId=client))
    except pb.error as exc:
        raise EngineError(ENGINE, f"mass matrix of {urdf_path}: {exc}") from None
    finally:
        pb.disconnect(physicsClientId=client)
    order = names if order is None else order
    missing = sorted(set(order) - set(names))
    if missing:
        raise EngineError(ENGINE, f"{Path(urdf_path).name} has no movable joints {missing}")
    nb = 6 if free_base else 0
    idx = [names.index(nm) + nb for nm in order]
    t = np.zeros((m.shape[0], nb + len(order)))
    if free_base:
        t[:6, :6] = free_base_map(ip, ir)
    for k, i in enumerate(idx):
        t[i, nb + k] = 1.0
    return t.T @ m @ t, list(order)
