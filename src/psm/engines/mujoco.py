"""MuJoCo adapter: the same URDF through ``mujoco.MjSpec``, its closures as soft ``connect``
equalities, closed configurations, settled poses and mass matrices.

The model (docs/engines.md, section "MuJoCo 4.2"):

- ``MjSpec.from_file`` reads the URDF as it is; MuJoCo ignores psm's ``<loop_joint>`` and
  ``<spring>`` elements, which are read here (:func:`psm.urdf.read_closures`,
  :func:`psm.urdf.read_springs`). Each closure becomes an ``mjEQ_CONNECT`` equality between
  two sites, one at the leg tip on ``link1`` and one at the platform point on ``link2``,
  both placed from the ``<loop_joint>``'s ``xyz`` (the anchors are the file's, not
  recomputed by the compiler from the reference configuration).
- MuJoCo allows a free joint only in a body of the world, so the platform's
  ``floating`` joint (a child of the base) becomes three slides along the base axes and a
  ball joint: the platform's pose relative to the base, as Pinocchio's free-flyer has it.
  The support module (the URDF's root) is fixed to the world (``fixed_support``) or gets a
  free joint, carrying the array joints (the solar-array modes).
- Springs: the ``<spring>`` stiffness and reference become the joints' ``stiffness`` and
  ``springref``; the URDF ``<dynamics damping>`` is MuJoCo's joint damping. Fine forces
  are ``motor`` actuators on the fine slides (gear 1, [N]); a support wrench is six
  ``motor`` actuators on a site at the base origin (force then torque, base axes), which
  is what the linearization differentiates.
- Coarse legs are locked (``locked_coarse``): the slide joint is removed and its upper
  body moved along the slide by the coarse length, exact as Pinocchio's
  ``buildReducedModel`` (no soft lock). Legs that are not locked keep their slides.
- Zero gravity, contacts disabled (the URDF's visuals are discarded anyway).

Solver settings (:data:`SOLVER`), chosen for a closed-loop model that must agree with
hard-constraint engines:

- Integrator ``mjINT_EULER`` with ``mjDSBL_EULERDAMP``: semi-implicit Euler with the
  damping explicit, the integrator of PyBullet and of psm's Pinocchio simulator, so the
  three differ only by their constraint handling. The time step is the design's.
- The connect equalities are soft: their reference acceleration is ``-b r' - k r`` with
  ``solref = (timeconst, dampratio) = (2 dt, 1)``: 2 dt is the smallest time constant
  MuJoCo accepts (``mjENBL_REFSAFE`` raises smaller ones to it); with MuJoCo's default
  0.02 s spurious closure modes appear at 0.6-0.8 Hz (docs/engines.md).
  ``solimp = (0.9999, 0.9999, 0.001, 0.5, 2)``: impedance 0.9999 whatever the violation,
  so the constraint force realizes 99.99 % of the reference acceleration (the default
  0.9-0.95 leaves a 5-10 % compliance in the loop).
- Newton solver, tolerance 1e-12, 200 iterations, dense Jacobians.

What they leave is measured (:meth:`MujocoModel.closure_residual` in a run;
tests/test_mujoco.py): at rest the closures stay at the Newton projection's ~1e-16 m;
under the reference disturbance the soft constraints open by 8.6e-13 m, refused above
:data:`RUN_CLOSURE_BOUND`; the reduced dynamics move by at most ``1 - d`` (modes measured
within 2e-5 of Pinocchio's).

MuJoCo's warnings (``mjWARN_*``: bad qacc, instability, solver limits) are counted in
``MjData.warning``; every check reads them and raises :class:`~psm.errors.EngineError`
with MuJoCo's own name for the warning. An import of this module without MuJoCo
installed does not fail; building a model then raises :class:`EngineError` saying
how to install it.

Conventions: MuJoCo quaternions are ``(w, x, y, z)``, psm's ``(x, y, z, w)``; a free
joint's velocity is its origin's linear velocity in world axes and its angular velocity
in local axes. Joints are mapped by name, never by index (MuJoCo orders the array joints
first).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.errors import EngineError, UrdfError
from psm.urdf import read_closures, read_springs

try:
    import mujoco
except ImportError:  # pragma: no cover - exercised where mujoco is absent
    mujoco = None

Array = NDArray[np.float64]
ENGINE = "mujoco"
#: Whether MuJoCo can be imported here.
AVAILABLE = mujoco is not None
NOT_INSTALLED = "MuJoCo is not installed (pip install -e '.[mujoco]')"

#: ``solimp`` of the closures (module docstring).
SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
#: ``solref`` time constant of the closures in time steps (2: MuJoCo's smallest).
TIMECONST_STEPS = 2.0
#: Solver settings: (tolerance, iterations).
SOLVER = (1e-12, 200)
#: Largest closure error [m] of a configuration the static methods report: Newton on
#: MuJoCo's own closure Jacobian reaches ~1e-16 m, 1e-10 m as Pinocchio's bound.
CLOSURE_BOUND = 1e-10
NEWTON_TOL = 1e-14
#: Largest closure error [m] of a time-domain state. A soft closure under load opens by
#: what its reference dynamics (time constant 2 dt) lag behind; measured 8.6e-13 m over a
#: 4 s reference disturbance run and 0.5 s of a 50 N / 20 N*m random wrench; 1e-8 m is
#: PyBullet's bound (tests/test_mujoco.py checks a run stays below it).
RUN_CLOSURE_BOUND = 1e-8
#: Settling: velocities below this [m/s or rad/s] count as rest; at most this long [s].
#: A lightly damped mode (the suspension modes, zeta ~ 0.6 %, decay only ~30 % in 2 s) left
#: with velocity amplitude v moves by v / omega_min: with the lowest mode of a settle
#: (coarse legs locked, support fixed) at 4.35 Hz, 1e-11 m/s leaves 4e-13 m, 250x below
#: :data:`CLOSURE_BOUND` from which the pose gates derive. 1e-12 m/s was too strict: a
#: full run's 'pitch-yaw' adjustment path ended a 2 s settle at 2.6e-12 m/s.
SETTLE_SPEED = 1e-11
SETTLE_MAX_TIME = 2.0
#: Mass [kg] and smallest principal inertia [kg m^2] of a body with a joint (MuJoCo
#: refuses a moving body whose mass or inertia is not above ``mjMINVAL``, 1e-15): a
#: generated URDF may hold massless links between two joints (a payload mode's two-axis
#: hinge, the ideal variant's U-joint crosses) and inertias with a zero eigenvalue (the
#: ideal variant's thin legs about their axes); they get these, every other body is left
#: as the file has it. 1e-14 against the
#: lightest joint's inertia the link rides on (a 0.6 kg mirror, ~2e-3 kg m^2 about its
#: hinge) is 5e-12 of it, and of a mass matrix's largest entry ~1e-17: below every gate.
BOUND_MASS = 1e-14
BOUND_INERTIA = 1e-14
#: MuJoCo's ``mjMINVAL``.
MJ_MINVAL = 1e-15
#: Platform joints that replace the ``floating`` one (module docstring).
PLATFORM_JOINTS = ("platform_x", "platform_y", "platform_z", "platform_ball")


def require() -> Any:
    """The ``mujoco`` module, or :class:`EngineError` if it is not installed."""
    if mujoco is None:
        raise EngineError(ENGINE, NOT_INSTALLED)
    return mujoco


def warnings_of(data: Any) -> list[str]:
    """MuJoCo's warnings raised so far in ``data``: ``mjWARN_*`` name and count."""
    mj = require()
    out = []
    for k in range(int(mj.mjtWarning.mjNWARNING)):
        n = int(data.warning[k].number)
        if n:
            name = mj.mjtWarning(k).name
            out.append(f"{name} x{n} (last info {int(data.warning[k].lastinfo)})")
    return out


def check_warnings(data: Any, what: str) -> None:
    """Raise :class:`EngineError` with MuJoCo's text if ``data`` has warnings."""
    found = warnings_of(data)
    if found:
        raise EngineError(ENGINE, f"{what}: MuJoCo warned " + "; ".join(found))


def _quat_wxyz(r: Array) -> Array:
    mj = require()
    q = np.zeros(4)
    mj.mju_mat2Quat(q, np.ascontiguousarray(r, dtype=float).ravel())
    return q


@dataclass(frozen=True)
class ClosedState:
    """A closed configuration: MuJoCo ``qpos``, the largest closure error [m] and the
    Newton iterations (or settling steps) it took."""

    qpos: Array
    closure_error: float
    iterations: int


def _bound_massless(spec: Any) -> None:
    """Give each body with a joint of its own at least :data:`BOUND_MASS` and principal
    inertias of at least :data:`BOUND_INERTIA` (MuJoCo compiles no moving body without
    mass, nor one whose inertia has an eigenvalue of zero, such as an ideal thin leg's
    about its axis): a full inertia whose smallest eigenvalue is below the bound is
    shifted by it (``I + BOUND_INERTIA E``). Every other body is left as the file has it."""
    for body in spec.bodies:
        if not len(body.joints):
            continue
        if body.mass <= MJ_MINVAL:
            body.explicitinertial = True
            body.mass = BOUND_MASS
        full = np.asarray(body.fullinertia, dtype=float)
        if np.isnan(full[0]):  # principal inertias
            body.inertia = [max(float(x), BOUND_INERTIA) for x in body.inertia]
            continue
        ixx, iyy, izz, ixy, ixz, iyz = full
        tensor = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
        if np.linalg.eigvalsh(tensor)[0] < BOUND_INERTIA:
            full[:3] += BOUND_INERTIA
            body.fullinertia = full


class MujocoModel:
    """The manipulator URDF in MuJoCo (module docstring).

    ``fixed_support`` fixes the support module to the world; ``locked_coarse`` (3 lengths
    [m]) removes the coarse slides at those lengths; ``dt`` [s] is the time step (the
    design's for a run; the closures' time constant follows it); ``fine_damping``
    [N*s/m] replaces the fine slides' damping (settling).
    """

    def __init__(
        self,
        urdf_path: str | Path,
        *,
        fixed_support: bool = True,
        locked_coarse: Array | None = None,
        dt: float = 1e-4,
        fine_damping: float | None = None,
    ) -> None:
        mj = require()
        self.urdf_path = Path(urdf_path)
        self.closures = read_closures(self.urdf_path)
        self.springs = {s.joint: s for s in read_springs(self.urdf_path)}
        self.leg_names = [c.link1.removesuffix("_upper") for c in self.closures]
        self.fixed_support = fixed_support
        self.dt = float(dt)
        try:
            spec = mj.MjSpec.from_file(str(self.urdf_path))
        except ValueError as exc:
            raise UrdfError(f"MuJoCo cannot load {self.urdf_path}: {exc}") from None
        _bound_massless(spec)
        self._options(spec)
        self._platform_joints(spec)
        self._sites(spec)
        if not fixed_support:
            spec.body("support_module").add_freejoint(name="root_joint")
        for name, sp in self.springs.items():
            j = spec.joint(name)
            if j is None:
                raise UrdfError(f"<spring joint={name!r}>: MuJoCo model has no such joint")
            j.stiffness[0] = sp.stiffness
            j.springref = sp.reference
        fine = [f"{n}_slide" for n in self.leg_names[3:]]
        if fine_damping is not None:
            for name in fine:
                spec.joint(name).damping[0] = fine_damping
        self.coarse = None if locked_coarse is None else np.asarray(locked_coarse, dtype=float)
        if self.coarse is not None:
            self._lock(spec, [f"{n}_slide" for n in self.leg_names[:3]], self.coarse)
        for name in fine:
            spec.add_actuator(
                name=f"force_{name}",
                target=name,
                trntype=mj.mjtTrn.mjTRN_JOINT,
                gear=[1, 0, 0, 0, 0, 0],
            )
        for k in range(6):
            gear = [0.0] * 6
            gear[k] = 1.0
            spec.add_actuator(
                name=f"wrench_{k}", target="psm_base", trntype=mj.mjtTrn.mjTRN_SITE, gear=gear
            )
        for a in spec.actuators:
            a.ctrllimited = mj.mjtLimited.mjLIMITED_FALSE
        try:
            self.model = spec.compile()
        except ValueError as exc:
            raise EngineError(ENGINE, f"cannot compile {self.urdf_path.name}: {exc}") from None
        self.spec = spec
        self.data = mj.MjData(self.model)
        self._indices()

    # -- building -----------------------------------------------------------------------
    def _options(self, spec: Any) -> None:
        mj = require()
        opt = spec.option
        opt.gravity = [0.0, 0.0, 0.0]
        opt.timestep = self.dt
        opt.integrator = mj.mjtIntegrator.mjINT_EULER
        opt.solver = mj.mjtSolver.mjSOL_NEWTON
        opt.jacobian = mj.mjtJacobian.mjJAC_DENSE
        opt.tolerance, opt.iterations = SOLVER
        opt.disableflags |= int(mj.mjtDisableBit.mjDSBL_CONTACT)
        opt.disableflags |= int(mj.mjtDisableBit.mjDSBL_EULERDAMP)

    def _platform_joints(self, spec: Any) -> None:
        """The platform's ``floating`` joint as three slides (base axes) and a ball."""
        mj = require()
        old = spec.joint("platform_float")
        if old is None or old.parent.name != "platform":
            raise UrdfError(f"{self.urdf_path.name}: no floating joint 'platform_float'")
        body = old.parent
        if body.parent.name != "base":
            raise UrdfError(f"platform_float must hang from 'base', not {body.parent.name!r}")
        spec.delete(old)
        for axis, name in zip(np.eye(3), PLATFORM_JOINTS[:3], strict=True):
            body.add_joint(name=name, type=mj.mjtJoint.mjJNT_SLIDE, axis=axis.tolist())
        body.add_joint(name=PLATFORM_JOINTS[3], type=mj.mjtJoint.mjJNT_BALL)
        for j in PLATFORM_JOINTS:
            spec.joint(j).limited = mj.mjtLimited.mjLIMITED_FALSE

    def _sites(self, spec: Any) -> None:
        """Sites at the base and platform origins and at both ends of each closure, and
        the closures as site-to-site ``connect`` equalities."""
        mj = require()
        for link, name in (("base", "psm_base"), ("platform", "psm_platform")):
            body = spec.body(link)
            if body is None:
                raise UrdfError(f"{self.urdf_path.name}: no link {link!r}")
            body.add_site(name=name, pos=[0.0, 0.0, 0.0])
        solref = [TIMECONST_STEPS * self.dt, 1.0]
        for c in self.closures:
            for end, (link, xyz) in enumerate(((c.link1, c.xyz1), (c.link2, c.xyz2)), start=1):
                body = spec.body(link)
                if body is None:
                    raise UrdfError(f"closure {c.name}: MuJoCo model has no body {link!r}")
                body.add_site(name=f"{c.name}_{end}", pos=np.asarray(xyz, dtype=float).tolist())
            e = spec.add_equality(
                name=c.name,
                type=mj.mjtEq.mjEQ_CONNECT,
                objtype=mj.mjtObj.mjOBJ_SITE,
                name1=f"{c.name}_1",
                name2=f"{c.name}_2",
            )
            e.solref = solref
            e.solimp = list(SOLIMP)

    @staticmethod
    def _lock(spec: Any, joints: list[str], values: Array) -> None:
        """Remove the slides ``joints``, their bodies moved along them by ``values``."""
        for name, value in zip(joints, values, strict=True):
            j = spec.joint(name)
            body = j.parent
            rot = np.zeros(9)
            mujoco.mju_quat2Mat(rot, np.asarray(body.quat, dtype=float))
            axis = rot.reshape(3, 3) @ np.asarray(j.axis, dtype=float)
            body.pos = (np.asarray(body.pos, dtype=float) + float(value) * axis).tolist()
            spec.delete(j)

    def _indices(self) -> None:
        mj, m = require(), self.model
        self.joint_names = [m.joint(k).name for k in range(m.njnt)]
        self.slides = [f"{n}_slide" for n in self.leg_names if f"{n}_slide" in self.joint_names]
        self.fine_slides = [f"{n}_slide" for n in self.leg_names[3:]]
        self.site = {
            name: mj.mj_name2id(m, mj.mjtObj.mjOBJ_SITE, name)
            for name in ("psm_base", "psm_platform")
        }
        self.closure_sites = [
            (
                mj.mj_name2id(m, mj.mjtObj.mjOBJ_SITE, f"{c.name}_1"),
                mj.mj_name2id(m, mj.mjtObj.mjOBJ_SITE, f"{c.name}_2"),
            )
            for c in self.closures
        ]
        passive = [f"{n}_u{k}" for n in self.leg_names for k in (1, 2)] + list(PLATFORM_JOINTS)
        self.passive_v = np.concatenate([self.v_range(j) for j in passive])
        legs = {f"{n}_{j}" for n in self.leg_names for j in ("u1", "u2", "slide")}
        self.array_joints = [
            j for j in self.joint_names if j not in legs | set(PLATFORM_JOINTS) | {"root_joint"}
        ]
        self.fine_actuators = [
            mj.mj_name2id(m, mj.mjtObj.mjOBJ_ACTUATOR, f"force_{j}") for j in self.fine_slides
        ]
        self.wrench_actuators = [
            mj.mj_name2id(m, mj.mjtObj.mjOBJ_ACTUATOR, f"wrench_{k}") for k in range(6)
        ]

    # -- indices ------------------------------------------------------------------------
    def joint_id(self, name: str) -> int:
        if name not in self.joint_names:
            raise UrdfError(f"{self.urdf_path.name}: MuJoCo model has no joint {name!r}")
        return self.joint_names.index(name)

    def q_index(self, name: str) -> int:
        return int(self.model.jnt_qposadr[self.joint_id(name)])

    def v_index(self, name: str) -> int:
        return int(self.model.jnt_dofadr[self.joint_id(name)])

    def v_range(self, name: str) -> Array:
        j = self.joint_id(name)
        n = {0: 6, 1: 3}.get(int(self.model.jnt_type[j]), 1)
        return np.arange(self.model.jnt_dofadr[j], self.model.jnt_dofadr[j] + n)

    # -- kinematics ---------------------------------------------------------------------
    def neutral(self) -> Array:
        """The reference configuration ``qpos0`` (every joint at zero, identities)."""
        return np.array(self.model.qpos0, dtype=float)

    def _kinematics(self, qpos: Array) -> None:
        mj, d = require(), self.data
        d.qpos[:] = qpos
        mj.mj_kinematics(self.model, d)
        mj.mj_comPos(self.model, d)

    def closure_residual(self, qpos: Array) -> Array:
        """Leg tip minus platform point, world axes [m], shape (6, 3)."""
        self._kinematics(qpos)
        x = self.data.site_xpos
        return np.array([x[a] - x[b] for a, b in self.closure_sites])

    def site_jacobian(self, site: int) -> tuple[Array, Array]:
        """World-axes translational and rotational Jacobians of a site (after
        :meth:`_kinematics`), each 3 x nv."""
        mj = require()
        jp, jr = np.zeros((3, self.model.nv)), np.zeros((3, self.model.nv))
        mj.mj_jacSite(self.model, self.data, jp, jr, site)
        return jp, jr

    def closure_jacobian(self, qpos: Array) -> Array:
        """Derivative of :meth:`closure_residual` (18) by the velocity (nv)."""
        self._kinematics(qpos)
        rows = []
        for a, b in self.closure_sites:
            rows.append(self.site_jacobian(a)[0] - self.site_jacobian(b)[0])
        return np.vstack(rows)

    def equality_jacobian(self, qpos: Array) -> Array:
        """MuJoCo's own Jacobian of the connect equalities (``efc_J`` rows of type
        equality, after ``mj_forward``), 18 x nv."""
        mj, d = require(), self.data
        d.qpos[:] = qpos
        d.qvel[:] = 0.0
        mj.mj_forward(self.model, d)
        rows = np.flatnonzero(d.efc_type[: d.nefc] == mj.mjtConstraint.mjCNSTR_EQUALITY)
        return np.array(d.efc_J[: d.nefc * self.model.nv].reshape(d.nefc, -1)[rows])

    def solve_closed_loop(
        self, slides: Array, q_guess: Array | None = None, max_iter: int = 50
    ) -> ClosedState:
        """Closed configuration with the model's slides at ``slides`` [m] (paper order):
        Newton on the 18 closure equations in the 18 passive velocities (U joints, the
        platform's joints), on MuJoCo's kinematics. Refused beyond :data:`CLOSURE_BOUND`."""
        mj = require()
        qpos = self.neutral() if q_guess is None else np.array(q_guess, dtype=float)
        values = np.asarray(slides, dtype=float)
        if values.shape != (len(self.slides),):
            raise EngineError(
                ENGINE, f"{len(self.slides)} slide positions needed, got {values.shape}"
            )
        for name, value in zip(self.slides, values, strict=True):
            qpos[self.q_index(name)] = value
        err, it = np.inf, 0
        for it in range(max_iter + 1):
            res = self.closure_residual(qpos).ravel()
            err = float(np.max(np.abs(res)))
            if err <= NEWTON_TOL or it == max_iter or not np.isfinite(err):
                break
            jac = self.closure_jacobian(qpos)[:, self.passive_v]
            try:
                step = np.linalg.solve(jac, -res)
            except np.linalg.LinAlgError:
                raise EngineError(ENGINE, "closure Jacobian is singular") from None
            dv = np.zeros(self.model.nv)
            dv[self.passive_v] = step
            mj.mj_integratePos(self.model, qpos, dv, 1.0)
        if not err <= CLOSURE_BOUND:
            raise EngineError(ENGINE, f"closure error after {it} Newton steps", err, CLOSURE_BOUND)
        return ClosedState(qpos=qpos, closure_error=err, iterations=it)

    def settle(self, qpos: Array, *, max_time: float = SETTLE_MAX_TIME) -> ClosedState:
        """Let MuJoCo's dynamics (soft closures, springs, dampers, :data:`SOLVER`) run from
        ``qpos`` at rest until every velocity is below :data:`SETTLE_SPEED`; the state it
        rests in. Refused if it does not rest within ``max_time`` [s], if MuJoCo warns, or
        if the closures end open beyond :data:`CLOSURE_BOUND`."""
        mj, m, d = require(), self.model, self.data
        mj.mj_resetData(m, d)
        d.qpos[:] = qpos
        steps = 0
        for steps in range(1, round(max_time / m.opt.timestep) + 1):
            mj.mj_step(m, d)
            if steps % 20 == 0:
                check_warnings(d, "settling")
                if float(np.max(np.abs(d.qvel))) < SETTLE_SPEED:
                    break
        else:
            raise EngineError(
                ENGINE,
                f"did not settle within {max_time} s",
                float(np.max(np.abs(d.qvel))),
                SETTLE_SPEED,
            )
        check_warnings(d, "settling")
        q = np.array(d.qpos)
        err = float(np.max(np.abs(self.closure_residual(q))))
        if err > CLOSURE_BOUND:
            raise EngineError(ENGINE, "closure error after settling", err, CLOSURE_BOUND)
        return ClosedState(qpos=q, closure_error=err, iterations=steps)

    def site_pose(self, qpos: Array, site: str) -> tuple[Array, Array]:
        """World position [m] and rotation of a site."""
        self._kinematics(qpos)
        k = self.site[site]
        return np.array(self.data.site_xpos[k]), np.array(self.data.site_xmat[k]).reshape(3, 3)

    def platform_pose(self, qpos: Array) -> tuple[Array, Array]:
        """Platform origin [m] and rotation P->B, in the manipulator base frame B."""
        bp, br = self.site_pose(qpos, "psm_base")
        pp, pr = self.site_pose(qpos, "psm_platform")
        return br.T @ (pp - bp), br.T @ pr

    def slide_positions(self, qpos: Array) -> Array:
        """Positions of the model's slides [m], paper order."""
        return np.array([qpos[self.q_index(j)] for j in self.slides])

    # -- mass matrices ------------------------------------------------------------------
    def tree_mass_matrix(self, qpos: Array) -> Array:
        """Joint-space mass matrix of the tree, closures ignored (``mj_fullM``) [SI]."""
        mj, d = require(), self.data
        d.qpos[:] = qpos
        mj.mj_forward(self.model, d)
        out = np.zeros((self.model.nv, self.model.nv))
        mj.mj_fullM(self.model, d, out)
        return out

    def velocity_basis(self, qpos: Array) -> tuple[Array, tuple[str, ...]]:
        """Joint velocities per unit rate of the independent coordinates ``(d_f, q_b,
        x_m)`` (psm.engines.pinocchio_dynamics, ``"fine"``): the null space of MuJoCo's
        equality Jacobian with the base twist (base axes), the slide rates (coarse 0) and
        the array joint rates fixed. Needs a free support module."""
        if self.fixed_support:
            raise EngineError(ENGINE, "velocity_basis needs a free support module")
        nv = self.model.nv
        eq = self.equality_jacobian(qpos)
        self._kinematics(qpos)
        jp, jr = self.site_jacobian(self.site["psm_base"])
        rb = np.array(self.data.site_xmat[self.site["psm_base"]]).reshape(3, 3)
        select = np.zeros((len(self.slides) + len(self.array_joints), nv))
        for row, name in enumerate(self.slides + self.array_joints):
            select[row, self.v_index(name)] = 1.0
        e = np.vstack([eq, rb.T @ jp, rb.T @ jr, select])
        if e.shape != (nv, nv):
            raise EngineError(ENGINE, f"velocity basis: {e.shape[0]} equations for {nv} velocities")
        labels = [f"d_{j.removesuffix('_slide')}" for j in self.fine_slides]
        labels += [f"q_b{k}" for k in range(6)] + [f"x_{a}" for a in self.array_joints]
        rhs = np.zeros((nv, len(labels)))
        rhs[18:24, 3:9] = np.eye(6)
        for row, name in enumerate(self.slides):
            if name in self.fine_slides:
                rhs[24 + row, self.fine_slides.index(name)] = 1.0
        rhs[24 + len(self.slides) :, 9:] = np.eye(len(self.array_joints))
        try:
            s = np.linalg.solve(e, rhs)
        except np.linalg.LinAlgError:
            raise EngineError(ENGINE, "velocity basis: singular closed configuration") from None
        return s, tuple(labels)

    def reduced_mass_matrix(self, qpos: Array) -> tuple[Array, tuple[str, ...]]:
        """``S^T M S`` in ``(d_f, q_b, x_m)`` at a closed configuration (tree ``mj_fullM``,
        ``S`` from :meth:`velocity_basis`)."""
        s, labels = self.velocity_basis(qpos)
        return s.T @ self.tree_mass_matrix(qpos) @ s, labels


@dataclass(frozen=True)
class SettledPose:
    """Platform pose in the base frame B where MuJoCo's dynamics came to rest."""

    t: Array  # [m]
    r: Array  # P->B
    fine: Array  # fine slide positions [m]
    closure_error: float  # [m]
    steps: int


def settled_pose(
    urdf_path: str | Path, coarse: Array, *, dt: float, fine_damping: float
) -> SettledPose:
    """The pose the platform rests in with the support module fixed, the coarse legs
    locked at ``coarse`` [m] and the fine legs on their springs (damped by
    ``fine_damping`` [N*s/m] while settling): Newton on MuJoCo's kinematics (fine legs at
    their springs' rest) gives the start, :meth:`MujocoModel.settle` lets the soft
    closures, springs and dampers come to rest from there."""
    mm = MujocoModel(
        urdf_path, fixed_support=True, locked_coarse=coarse, dt=dt, fine_damping=fine_damping
    )
    rest = np.array([mm.springs[j].reference for j in mm.fine_slides])
    state = mm.settle(mm.solve_closed_loop(rest).qpos)
    t, r = mm.platform_pose(state.qpos)
    return SettledPose(t, r, mm.slide_positions(state.qpos), state.closure_error, state.iterations)


def mass_matrix(
    urdf_path: str | Path,
    joint_positions: dict[str, float],
    *,
    free_base: bool,
    base_position: Array | None = None,
    base_rotation: Array | None = None,
    order: list[str] | None = None,
) -> tuple[Array, list[str]]:
    """``mj_fullM`` of any URDF in psm's convention (as :func:`psm.engines.pinocchio.
    mass_matrix`): for a free base the root's ``[v; omega]`` in its own frame (MuJoCo's
    free joint has the linear velocity in world axes, ``v_world = R v``, the angular one
    in local axes), then the joints in ``order`` (default MuJoCo's), each at
    ``joint_positions[name]`` (default 0). Geometry is dropped before compiling: the
    inertias are the file's ``<inertial>`` elements, and meshes need not resolve."""
    mj = require()
    try:
        spec = mj.MjSpec.from_file(str(urdf_path))
    except ValueError as exc:
        raise UrdfError(f"MuJoCo cannot load {urdf_path}: {exc}") from None
    _bound_massless(spec)
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.compiler.inertiafromgeom = mj.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    for geom in list(spec.geoms):
        spec.delete(geom)
    for mesh in list(spec.meshes):
        spec.delete(mesh)
    rot = np.eye(3) if base_rotation is None else np.asarray(base_rotation, dtype=float)
    if free_base:
        root = spec.worldbody.first_body()
        root.add_freejoint(name="psm_root")
    try:
        m = spec.compile()
    except ValueError as exc:
        raise EngineError(ENGINE, f"cannot compile {Path(urdf_path).name}: {exc}") from None
    d = mj.MjData(m)
    names = [m.joint(k).name for k in range(m.njnt) if m.joint(k).name != "psm_root"]
    for k in range(m.njnt):
        name = m.joint(k).name
        if name == "psm_root":
            pos = np.zeros(3) if base_position is None else np.asarray(base_position, dtype=float)
            adr = m.jnt_qposadr[k]
            d.qpos[adr : adr + 3] = pos
            d.qpos[adr + 3 : adr + 7] = _quat_wxyz(rot)
            continue
        if int(m.jnt_type[k]) not in (int(mj.mjtJoint.mjJNT_HINGE), int(mj.mjtJoint.mjJNT_SLIDE)):
            raise UrdfError(f"{Path(urdf_path).name}: joint {name!r} is not 1-DOF")
        d.qpos[m.jnt_qposadr[k]] = joint_positions.get(name, 0.0)
    mj.mj_forward(m, d)
    full = np.zeros((m.nv, m.nv))
    mj.mj_fullM(m, d, full)
    order = names if order is None else order
    missing = sorted(set(order) - set(names))
    if missing:
        raise EngineError(ENGINE, f"{Path(urdf_path).name} has no 1-DOF joints {missing}")
    nb = 6 if free_base else 0
    t = np.zeros((m.nv, nb + len(order)))
    if free_base:
        t[:3, :3] = rot  # world-axes linear velocity from the local one
        t[3:6, 3:6] = np.eye(3)
    for col, name in enumerate(order):
        t[int(m.jnt_dofadr[names_index(m, name)]), nb + col] = 1.0
    return t.T @ full @ t, list(order)


def names_index(m: Any, name: str) -> int:
    """Index of the joint ``name`` in a compiled model."""
    mj = require()
    return int(mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, name))
