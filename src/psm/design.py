"""The design file: everything the paper leaves open, read from TOML and checked.

The paper (NOTES.md section 1) states the payload mass, the support-module masses, the
fine damping and the loop delay, and leaves the rest to us: joint positions, strokes,
``k_f``, every leg and joint inertia, the support module's inertia and modes, filters,
disturbance and optics. A design file holds all of it; :func:`load_design` refuses a file
that breaks a rule with a :class:`~psm.errors.DesignError` naming the field, the value and
the rule. The format is documented field by field in ``docs/design-format.md`` and in the
shipped reference design ``psm/designs/reference.toml``.

Frames (all right-handed, SI units):

- base frame ``B``: origin at the centre of the base joint plane, z towards the platform;
- platform frame ``P``: origin at the centre of the platform joint plane, at home it is
  ``B`` shifted by ``home_height`` along z (home = every actuator at zero displacement);
- leg frame of leg i: origin at its U-joint centre, z along the leg at home (base to
  platform), x along the first U-joint axis (fixed in the base), y = z cross x;
- lower leg parts and the U-joint cross use the leg frame; upper leg parts and the S-joint
  ball use the leg frame translated to the S-joint centre; the S-joint socket, the
  platform and the payload use ``P``; the manipulator base uses ``B``; support-module parts
  use the support-module frame ``S``.
"""

from __future__ import annotations

import difflib
import hashlib
import tomllib
from collections.abc import Iterator
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from psm.errors import DesignError
from psm.units import parse_quantity

Array = NDArray[np.float64]

LegKind = Literal["coarse", "fine"]

#: Two joint centres closer than this cannot both be built [m]; a 6-3 arrangement (paired
#: joints merged into one) is outside the model.
MIN_JOINT_SEPARATION = 1e-3
#: Smallest singular value of the 3x3 matrix of unit leg directions (N_c or N_f, Eq. 6)
#: below which the three directions count as linearly dependent [-] (about 0.06 deg).
MIN_DIRECTION_SINGULAR_VALUE = 1e-3
#: A stated nominal length must match the geometry to this [m] (round-off of the file).
NOMINAL_LENGTH_TOLERANCE = 1e-9
#: A stated first U-joint axis must be perpendicular to the leg at home to this [-].
U_AXIS_TOLERANCE = 1e-9
#: Relative round-off allowed in the inertia checks [-].
INERTIA_RTOL = 1e-12


@dataclass(frozen=True)
class RigidPart:
    """One rigid part: mass [kg], centre of mass [m] and inertia about it [kg*m^2],
    both in the part frame. ``thin`` marks a slender rod whose inertia about its own axis
    (part z) is zero, the idealization of Appendix A."""

    name: str
    mass: float
    com: Array
    inertia: Array
    thin: bool = False

    @property
    def is_massless(self) -> bool:
        return self.mass == 0.0

    def inertia_about_origin(self) -> Array:
        """Inertia about the part-frame origin [kg*m^2] (parallel axis theorem)."""
        c = self.com
        return self.inertia + self.mass * (float(c @ c) * np.eye(3) - np.outer(c, c))


@dataclass(frozen=True)
class Leg:
    """One U-P-S leg. ``index`` is the paper's leg number (coarse 1-3, fine 4-6)."""

    index: int
    name: str
    kind: LegKind
    base_joint: Array  # U-joint centre in B [m]
    platform_joint: Array  # S-joint centre in P [m]
    u_axis: Array  # first U-joint axis in B, unit, perpendicular to the leg at home [-]
    nominal_length: float  # joint-centre distance at zero displacement [m]


@dataclass(frozen=True)
class Actuators:
    coarse_stroke: tuple[float, float]  # displacement range [m], contains 0
    fine_stroke: tuple[float, float]  # displacement range [m], contains 0
    k_f: float  # fine-leg spring (diaphragm flexure) [N/m]
    c_f: float  # fine-leg electromagnetic damping [N*s/m]
    c_f_large: float  # raised damping of the paper's LDOSM/LDLSM cases [N*s/m]


@dataclass(frozen=True)
class ArrayJoint:
    """One sprung revolute joint of a solar array (one modal coordinate ``x_m``).

    ``origin`` and ``axis`` are in the frame of the parent (``S`` for the first joint of
    a wing, the previous array part otherwise); ``part`` is the body the joint carries,
    in a frame at the joint with the parent's orientation. ``frequency`` is the mode of
    the joint with its parent held fixed (cantilever mode) [Hz]; the stiffness follows."""

    name: str
    parent: str
    origin: Array
    axis: Array
    part: RigidPart
    frequency: float
    damping_ratio: float

    def stiffness(self, carried_inertia_about_axis: float) -> float:
        """Torsional stiffness [N*m/rad] that puts the cantilever mode at ``frequency``."""
        return (2.0 * np.pi * self.frequency) ** 2 * carried_inertia_about_axis


@dataclass(frozen=True)
class SupportModule:
    name: str
    body: RigidPart  # bulk rigid body in S
    mount_position: Array  # manipulator base origin in S [m]
    mount_rpy: Array  # orientation of B in S, roll-pitch-yaw [rad]
    array_joints: tuple[ArrayJoint, ...]


@dataclass(frozen=True)
class Parts:
    coarse_lower: RigidPart
    coarse_upper: RigidPart
    fine_lower: RigidPart
    fine_upper: RigidPart
    u_cross: RigidPart
    s_ball: RigidPart
    s_socket: RigidPart
    platform: RigidPart
    payload: RigidPart
    base: RigidPart

    def __iter__(self) -> Iterator[RigidPart]:
        return iter(getattr(self, f) for f in self.__dataclass_fields__)


@dataclass(frozen=True)
class Control:
    loop_delay: float  # [s]
    lowpass_order: int  # Chebyshev type II order M(s) [-]
    lowpass_stop: float  # stop-band edge [Hz]
    lowpass_attenuation: float  # stop-band attenuation [dB]
    highpass_order: int  # [-]
    highpass_corner: float  # [Hz]


@dataclass(frozen=True)
class Disturbance:
    band: tuple[float, float]  # white-noise band [Hz]
    force_rms: float  # per axis, on the support module [N]
    torque_rms: float  # per axis [N*m]
    duration: float  # [s]
    time_step: float  # [s]
    seed: int


@dataclass(frozen=True)
class Optics:
    focal_length: float  # image-point jitter = focal_length * angle [m]


@dataclass(frozen=True)
class Design:
    """A complete design. Legs are stored coarse first (paper legs 1-3), then fine (4-6)."""

    name: str
    description: str
    home_height: float  # [m]
    legs: tuple[Leg, ...]
    actuators: Actuators
    parts: Parts
    support_module: SupportModule
    support_module_light: SupportModule
    control: Control
    disturbance: Disturbance
    optics: Optics
    source: str | None = field(default=None, compare=False)
    digest: str | None = field(default=None, compare=False)  # sha256 of the TOML text

    @property
    def base_points(self) -> Array:
        """U-joint centres r_b,i in B [m], shape (6, 3)."""
        return np.array([leg.base_joint for leg in self.legs])

    @property
    def platform_points(self) -> Array:
        """S-joint centres r_p,i in P [m], shape (6, 3)."""
        return np.array([leg.platform_joint for leg in self.legs])

    @property
    def nominal_lengths(self) -> Array:
        """Leg lengths at zero displacement l_0,i [m], shape (6,)."""
        return np.array([leg.nominal_length for leg in self.legs])

    @property
    def home_translation(self) -> Array:
        """Platform origin in B at home [m]."""
        return np.array([0.0, 0.0, self.home_height])


# --------------------------------------------------------------------------------------
# reading


class _Missing:
    pass


_REQUIRED = _Missing()


class _Table:
    """A TOML table being read: knows its dotted path and which keys were used."""

    def __init__(self, data: Any, path: str) -> None:
        if not isinstance(data, dict):
            raise DesignError(path, data, "expected a table")
        self.data = data
        self.path = path
        self.used: set[str] = set()

    def _get(self, key: str, default: Any) -> Any:
        self.used.add(key)
        if key in self.data:
            return self.data[key]
        if isinstance(default, _Missing):
            raise DesignError(self._p(key), None, "required field is missing")
        return default

    def _p(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self.data

    def quantity(self, key: str, dim: str, default: Any = _REQUIRED) -> float:
        value = self._get(key, default)
        return parse_quantity(value, dim, self._p(key))

    def vector(self, key: str, dim: str, n: int, default: Any = _REQUIRED) -> Array:
        value = self._get(key, default)
        if not isinstance(value, list) or len(value) != n:
            raise DesignError(self._p(key), value, f"expected a list of {n} values")
        return np.array(
            [parse_quantity(v, dim, f"{self._p(key)}[{i}]") for i, v in enumerate(value)]
        )

    def integer(self, key: str, default: Any = _REQUIRED) -> int:
        value = self._get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise DesignError(self._p(key), value, "expected an integer")
        return value

    def string(self, key: str, default: Any = _REQUIRED) -> str:
        value = self._get(key, default)
        if not isinstance(value, str):
            raise DesignError(self._p(key), value, "expected a string")
        return value

    def boolean(self, key: str, default: Any = _REQUIRED) -> bool:
        value = self._get(key, default)
        if not isinstance(value, bool):
            raise DesignError(self._p(key), value, "expected true or false")
        return value

    def table(self, key: str) -> _Table:
        return _Table(self._get(key, _REQUIRED), self._p(key))

    def tables(self, key: str) -> list[_Table]:
        value = self._get(key, _REQUIRED)
        if not isinstance(value, list):
            raise DesignError(self._p(key), value, "expected an array of tables")
        return [_Table(v, f"{self._p(key)}[{i}]") for i, v in enumerate(value)]

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            key = unknown[0]
            close = difflib.get_close_matches(key, sorted(self.used), n=1)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise DesignError(self._p(key), self.data[key], f"unknown field{hint}")


def _read_part(t: _Table, name: str, *, may_be_massless: bool) -> RigidPart:
    mass = t.quantity("mass", "mass")
    com = t.vector("com", "length", 3, default=[0.0, 0.0, 0.0])
    it = t.table("inertia")
    ixx = it.quantity("ixx", "inertia")
    iyy = it.quantity("iyy", "inertia")
    izz = it.quantity("izz", "inertia")
    ixy = it.quantity("ixy", "inertia", default=0.0)
    ixz = it.quantity("ixz", "inertia", default=0.0)
    iyz = it.quantity("iyz", "inertia", default=0.0)
    it.finish()
    thin = t.boolean("thin", default=False)
    t.finish()
    inertia = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    part = RigidPart(name=name, mass=mass, com=com, inertia=inertia, thin=thin)
    check_part(part, t.path, may_be_massless=may_be_massless)
    return part


def check_part(part: RigidPart, path: str, *, may_be_massless: bool) -> None:
    """Mass non-negative (positive unless the part may be massless), inertia symmetric,
    positive definite (semi-definite about the axis of a thin part), principal moments
    obeying the triangle inequality."""
    if part.mass < 0.0:
        raise DesignError(f"{path}.mass", part.mass, "mass must not be negative")
    inertia = part.inertia
    scale = max(float(np.max(np.abs(inertia))), 1e-300)
    if part.mass == 0.0:
        if not may_be_massless:
            raise DesignError(f"{path}.mass", 0.0, "this part must have a positive mass")
        if np.any(inertia != 0.0):
            raise DesignError(
                f"{path}.inertia", inertia.tolist(), "a massless part must have zero inertia"
            )
        return
    moments, axes = np.linalg.eigh(inertia)
    tol = INERTIA_RTOL * scale
    if part.thin:
        if moments[0] < -tol or moments[1] <= tol:
            raise DesignError(
                f"{path}.inertia",
                inertia.tolist(),
                "a thin part needs two positive moments and a zero one",
            )
        if moments[0] > tol or abs(abs(axes[2, 0]) - 1.0) > 1e-9:
            raise DesignError(
                f"{path}.inertia",
                inertia.tolist(),
                "a thin part has zero inertia about its own axis (part z) only",
            )
    elif moments[0] <= tol:
        raise DesignError(
            f"{path}.inertia",
            inertia.tolist(),
            f"inertia must be positive definite (smallest principal moment "
            f"{moments[0]:.3e} kg*m^2)",
        )
    if moments[2] > moments[0] + moments[1] + tol:
        raise DesignError(
            f"{path}.inertia",
            inertia.tolist(),
            f"principal moments {moments.tolist()} violate the triangle inequality I3 <= I1 + I2",
        )


def _unit(v: Array, path: str) -> Array:
    n = float(np.linalg.norm(v))
    if n < 1e-12:
        raise DesignError(path, v.tolist(), "axis must be a non-zero vector")
    return v / n


def _read_array_joint(t: _Table) -> ArrayJoint:
    name = t.string("name")
    parent = t.string("parent", default="support_module")
    origin = t.vector("origin", "length", 3)
    axis = _unit(t.vector("axis", "ratio", 3), f"{t.path}.axis")
    frequency = t.quantity("frequency", "frequency")
    damping_ratio = t.quantity("damping_ratio", "ratio", default=0.0)
    part = _read_part(t.table("part"), name, may_be_massless=False)
    t.finish()
    if frequency <= 0.0:
        raise DesignError(f"{t.path}.frequency", frequency, "a mode frequency must be positive")
    if damping_ratio < 0.0:
        raise DesignError(f"{t.path}.damping_ratio", damping_ratio, "must not be negative")
    return ArrayJoint(
        name=name,
        parent=parent,
        origin=origin,
        axis=axis,
        part=part,
        frequency=frequency,
        damping_ratio=damping_ratio,
    )


def _read_support(t: _Table, name: str) -> SupportModule:
    body = _read_part(t.table("body"), name, may_be_massless=False)
    mount_position = t.vector("mount_position", "length", 3)
    mount_rpy = t.vector("mount_rpy", "angle", 3, default=[0.0, 0.0, 0.0])
    joints = (
        tuple(_read_array_joint(j) for j in t.tables("array_joints"))
        if t.has("array_joints")
        else ()
    )
    t.finish()
    names = {"support_module"}
    for i, j in enumerate(joints):
        if j.parent not in names:
            raise DesignError(
                f"{t.path}.array_joints[{i}].parent",
                j.parent,
                f"parent must be 'support_module' or an earlier array joint ({sorted(names)})",
            )
        if j.name in names:
            raise DesignError(f"{t.path}.array_joints[{i}].name", j.name, "duplicate name")
        names.add(j.name)
    return SupportModule(
        name=name,
        body=body,
        mount_position=mount_position,
        mount_rpy=mount_rpy,
        array_joints=joints,
    )


def _read_stroke(t: _Table, key: str) -> tuple[float, float]:
    lo, hi = t.vector(key, "length", 2)
    if not lo < 0.0 < hi:
        raise DesignError(
            f"{t.path}.{key}",
            [lo, hi],
            "stroke must be [min, max] with min < 0 < max (home inside)",
        )
    return float(lo), float(hi)


def _default_u_axis(n: Array) -> Array:
    """Horizontal axis perpendicular to the leg: z x n normalized (x if the leg is vertical)."""
    u = np.cross([0.0, 0.0, 1.0], n)
    if np.linalg.norm(u) < 1e-9:
        return np.array([1.0, 0.0, 0.0])
    return u / np.linalg.norm(u)


def _read_legs(tables: list[_Table], home_height: float) -> tuple[Leg, ...]:
    raw = []
    for t in tables:
        name = t.string("name")
        kind = t.string("kind")
        if kind not in ("coarse", "fine"):
            raise DesignError(f"{t.path}.kind", kind, "must be 'coarse' or 'fine'")
        rb = t.vector("base_joint", "length", 3)
        rp = t.vector("platform_joint", "length", 3)
        stated = (
            t.quantity("nominal_length", "length", default=None)
            if t.has("nominal_length")
            else None
        )
        u_axis = t.vector("u_axis", "ratio", 3) if t.has("u_axis") else None
        t.finish()
        raw.append((t.path, name, kind, rb, rp, stated, u_axis))
    n_coarse = sum(r[2] == "coarse" for r in raw)
    n_fine = sum(r[2] == "fine" for r in raw)
    if len(raw) != 6 or n_coarse != 3 or n_fine != 3:
        raise DesignError(
            "legs",
            f"{n_coarse} coarse, {n_fine} fine",
            "a 6-UPS needs exactly 3 coarse and 3 fine legs",
        )
    names = [r[1] for r in raw]
    dup = {n for n in names if names.count(n) > 1}
    if dup:
        raise DesignError("legs.name", sorted(dup)[0], "leg names must be unique")
    ordered = [r for r in raw if r[2] == "coarse"] + [r for r in raw if r[2] == "fine"]
    t_home = np.array([0.0, 0.0, home_height])
    legs = []
    for index, (path, name, kind, rb, rp, stated, u_axis) in enumerate(ordered, start=1):
        vec = t_home + rp - rb
        length = float(np.linalg.norm(vec))
        if vec[2] <= 0.0:
            raise DesignError(
                f"{path}.platform_joint",
                rp.tolist(),
                "the S joint must lie above its U joint at home",
            )
        if stated is not None and abs(stated - length) > NOMINAL_LENGTH_TOLERANCE:
            raise DesignError(
                f"{path}.nominal_length",
                stated,
                f"disagrees with the geometry |t_home + r_p - r_b| = "
                f"{length:.12g} m by {abs(stated - length):.3e} m "
                f"(> {NOMINAL_LENGTH_TOLERANCE:g} m)",
            )
        n = vec / length
        if u_axis is None:
            u = _default_u_axis(n)
        else:
            u = _unit(u_axis, f"{path}.u_axis")
            if abs(float(u @ n)) > U_AXIS_TOLERANCE:
                raise DesignError(
                    f"{path}.u_axis",
                    u_axis.tolist(),
                    f"the first U-joint axis must be perpendicular to the leg at "
                    f"home (|u.n| = {abs(float(u @ n)):.3e})",
                )
        legs.append(
            Leg(
                index=index,
                name=name,
                kind=kind,  # type: ignore[arg-type]
                base_joint=rb,
                platform_joint=rp,
                u_axis=u,
                nominal_length=length,
            )
        )
    return tuple(legs)


def check_geometry(design: Design) -> None:
    """Joint separations and leg-direction independence (NOTES.md section 2).

    Raises :class:`DesignError` for coincident joints, for three coarse (or fine) leg
    directions that are linearly dependent at home, and for a singular home pose.
    """
    for label, pts in (
        ("base_joint", design.base_points),
        ("platform_joint", design.platform_points),
    ):
        for i in range(6):
            for j in range(i + 1, 6):
                dist = float(np.linalg.norm(pts[i] - pts[j]))
                if dist < MIN_JOINT_SEPARATION:
                    raise DesignError(
                        f"legs[{design.legs[j].name}].{label}",
                        pts[j].tolist(),
                        f"coincides with leg {design.legs[i].name}: {dist:.3e} m apart, "
                        f"below the minimum separation {MIN_JOINT_SEPARATION:g} m",
                    )
    vec = design.home_translation + design.platform_points - design.base_points
    n = vec / np.linalg.norm(vec, axis=1, keepdims=True)
    for kind, rows in (("coarse", n[:3]), ("fine", n[3:])):
        smin = float(np.linalg.svd(rows, compute_uv=False)[-1])
        if smin < MIN_DIRECTION_SINGULAR_VALUE:
            raise DesignError(
                f"legs ({kind})",
                np.round(rows, 6).tolist(),
                f"the three {kind} leg directions are linearly dependent at home "
                f"(smallest singular value {smin:.3e} < {MIN_DIRECTION_SINGULAR_VALUE:g})",
            )
    rho = design.platform_points  # R = I at home
    j_lp = np.hstack([n, np.cross(rho, n)])
    smin = float(np.linalg.svd(j_lp, compute_uv=False)[-1])
    if smin < MIN_DIRECTION_SINGULAR_VALUE * 1e-2:
        raise DesignError(
            "legs", "home pose", f"J_lp is singular at home (smallest singular value {smin:.3e})"
        )


def _read_design(data: dict[str, Any], source: str | None, digest: str | None) -> Design:
    root = _Table(data, "")
    meta = root.table("design")
    name = meta.string("name")
    description = meta.string("description", default="")
    meta.finish()

    geo = root.table("geometry")
    home_height = geo.quantity("home_height", "length")
    geo.finish()
    if home_height <= 0.0:
        raise DesignError("geometry.home_height", home_height, "must be positive")
    legs = _read_legs(root.tables("legs"), home_height)

    act = root.table("actuators")
    coarse_stroke = _read_stroke(act, "coarse_stroke")
    fine_stroke = _read_stroke(act, "fine_stroke")
    k_f = act.quantity("k_f", "stiffness")
    c_f = act.quantity("c_f", "damping")
    c_f_large = act.quantity("c_f_large", "damping")
    act.finish()
    if k_f <= 0.0:
        raise DesignError("actuators.k_f", k_f, "the fine-leg spring must be positive")
    for key, value in (("c_f", c_f), ("c_f_large", c_f_large)):
        if value < 0.0:
            raise DesignError(f"actuators.{key}", value, "damping must not be negative")
    actuators = Actuators(coarse_stroke, fine_stroke, k_f, c_f, c_f_large)

    pt = root.table("parts")
    massless_ok = {"u_cross", "s_ball", "s_socket"}
    parts = Parts(
        **{
            key: _read_part(pt.table(key), key, may_be_massless=key in massless_ok)
            for key in Parts.__dataclass_fields__
        }
    )
    pt.finish()
    for key in ("coarse_lower", "coarse_upper", "fine_lower", "fine_upper"):
        part = getattr(parts, key)
        if part.thin and abs(part.com[0]) + abs(part.com[1]) > 0.0:
            raise DesignError(
                f"parts.{key}.com",
                part.com.tolist(),
                "a thin leg part has its centre of mass on the leg axis",
            )

    support = _read_support(root.table("support_module"), "support_module")
    support_light = _read_support(root.table("support_module_light"), "support_module_light")

    ctl = root.table("control")
    control = Control(
        loop_delay=ctl.quantity("loop_delay", "time"),
        lowpass_order=ctl.integer("lowpass_order"),
        lowpass_stop=ctl.quantity("lowpass_stop", "frequency"),
        lowpass_attenuation=ctl.quantity("lowpass_attenuation", "decibel"),
        highpass_order=ctl.integer("highpass_order"),
        highpass_corner=ctl.quantity("highpass_corner", "frequency"),
    )
    ctl.finish()
    for key in ("loop_delay", "lowpass_stop", "lowpass_attenuation", "highpass_corner"):
        if getattr(control, key) < 0.0 or (key != "loop_delay" and getattr(control, key) == 0):
            raise DesignError(f"control.{key}", getattr(control, key), "must be positive")
    for key in ("lowpass_order", "highpass_order"):
        if getattr(control, key) < 1:
            raise DesignError(f"control.{key}", getattr(control, key), "must be at least 1")

    dst = root.table("disturbance")
    band = dst.vector("band", "frequency", 2)
    disturbance = Disturbance(
        band=(float(band[0]), float(band[1])),
        force_rms=dst.quantity("force_rms", "force"),
        torque_rms=dst.quantity("torque_rms", "torque"),
        duration=dst.quantity("duration", "time"),
        time_step=dst.quantity("time_step", "time"),
        seed=dst.integer("seed"),
    )
    dst.finish()
    if not 0.0 < band[0] < band[1]:
        raise DesignError("disturbance.band", band.tolist(), "need 0 < low < high")
    for key in ("force_rms", "torque_rms"):
        if getattr(disturbance, key) < 0.0:
            raise DesignError(
                f"disturbance.{key}", getattr(disturbance, key), "must not be negative"
            )
    for key in ("duration", "time_step"):
        if getattr(disturbance, key) <= 0.0:
            raise DesignError(f"disturbance.{key}", getattr(disturbance, key), "must be positive")
    if disturbance.time_step > 0.5 / band[1]:
        raise DesignError(
            "disturbance.time_step",
            disturbance.time_step,
            f"must resolve the band: at most 1/(2 * {band[1]:g} Hz)",
        )

    opt = root.table("optics")
    optics = Optics(focal_length=opt.quantity("focal_length", "length"))
    opt.finish()
    if optics.focal_length <= 0.0:
        raise DesignError("optics.focal_length", optics.focal_length, "must be positive")
    root.finish()

    design = Design(
        name=name,
        description=description,
        home_height=home_height,
        legs=legs,
        actuators=actuators,
        parts=parts,
        support_module=support,
        support_module_light=support_light,
        control=control,
        disturbance=disturbance,
        optics=optics,
        source=source,
        digest=digest,
    )
    check_geometry(design)
    return design


def design_from_dict(data: dict[str, Any], source: str | None = None) -> Design:
    """Check and build a design from the parsed TOML tables (what ``tomllib`` returns)."""
    return _read_design(data, source, None)


def load_design(path: str | Path) -> Design:
    """Read and check a design file; raises :class:`DesignError` on any broken rule."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise DesignError("design file", str(path), f"cannot be read: {exc.strerror}") from None
    return loads_design(text, source=str(path))


def loads_design(text: str, source: str | None = None) -> Design:
    """Read and check a design from TOML text."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise DesignError("design file", source or "<text>", f"is not valid TOML: {exc}") from None
    return _read_design(data, source, hashlib.sha256(text.encode("utf-8")).hexdigest())


SHIPPED_DESIGNS = ("reference", "ideal")


def shipped_design_text(name: str) -> str:
    """TOML text of a design shipped with psm (``reference`` or ``ideal``)."""
    if name not in SHIPPED_DESIGNS:
        raise DesignError("design", name, f"no shipped design of that name ({SHIPPED_DESIGNS})")
    return (resources.files("psm") / "designs" / f"{name}.toml").read_text(encoding="utf-8")


def reference_design() -> Design:
    """The calibrated reference design (``psm/designs/reference.toml``)."""
    return loads_design(shipped_design_text("reference"), source="psm:designs/reference.toml")


def ideal_design() -> Design:
    """The variant meeting every Appendix A assumption (``psm/designs/ideal.toml``)."""
    return loads_design(shipped_design_text("ideal"), source="psm:designs/ideal.toml")
