"""Valid designs at random: layouts, parts and springs drawn within documented ranges.

The agreement gates check psm's code, so they must hold on every valid design, not only
on the shipped ones. :func:`generate_design_text` draws one from a seed: a triangulated
6-6 layout (:class:`psm.model.calibration.LayoutParameters`, each joint then moved a little
off its circle so that no symmetry is left), coarse and fine strokes, the fine spring
``k_f`` (from a suspension frequency), and every part (cylinders of drawn size and mass,
their centres of mass off axis, their principal axes turned a little). The support
modules, control, disturbance and optics are the reference design's: the paper states
them (masses, damping, delay, filters), or they are calibrations of the reference.

A candidate is kept when it passes psm's own design checks (:func:`psm.design.loads_design`)
and these, else the next one is drawn from the same generator:

- every test orientation of the paper (Sec. 4.2) is reachable by the adjustment
  (:func:`psm.model.calibration.stroke_margins`) with :data:`MIN_STROKE_MARGIN` to spare;
- leg axes at least :data:`MIN_LEG_CLEARANCE` apart at home (room for the actuators);
- the workspace traversal (:func:`psm.model.workspace.traverse_workspace`) converges, and over
  it no leg turns more than :data:`MAX_JOINT_ANGLE_DEG` from its home direction, in the
  base (the U joint) or in the platform (the S joint): the cone a Cardan or ball joint
  allows;
- the paper's test paths (:func:`psm.model.trajectories.paper_trajectories`, quick and full)
  can be drawn in its workspace (their edges are checked reachable point by point).

The text written is what is checked (numbers rounded to a drawing's precision first), so
the same seed gives the same file on every machine. Ranges: :data:`RANGES`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from psm.design.reader import loads_design, shipped_design_text
from psm.design.schema import Design
from psm.errors import DesignError, PsmError
from psm.model.calibration import (
    MIN_LEG_CLEARANCE,
    MIN_STROKE_MARGIN,
    LayoutParameters,
    leg_clearance,
    rigid_suspension_frequencies,
    stroke_margins,
)
from psm.model.kinematics import Geometry
from psm.model.trajectories import paper_trajectories
from psm.model.workspace import WorkspaceResult, traverse_workspace

#: The ranges every generated design is drawn from (uniformly; units in the names).
#: Geometry spans a hexapod a little smaller than the reference to about twice its size;
#: strokes are whole numbers of the paper's 2 mm traversal steps.
RANGES: dict[str, tuple[float, float]] = {
    "base_radius_m": (0.15, 0.28),
    "platform_over_base": (0.55, 0.95),  # platform joint circle over base joint circle
    "home_height_m": (0.18, 0.42),
    "base_pair_deg": (30.0, 60.0),
    "platform_pair_deg": (30.0, 60.0),
    "base_rotation_deg": (-60.0, 60.0),
    "twist_deg": (-60.0, -20.0),  # platform rotation minus base rotation
    "joint_offset_m": (0.0, 0.004),  # each joint moved this far off its circle position
    "coarse_stroke_steps": (6, 15),  # each end, in 2 mm steps: 12 to 30 mm
    "fine_stroke_m": (1.0e-3, 3.0e-3),  # +- this
    "suspension_hz": (3.0, 8.0),  # geometric mean of the rigid fine suspension modes
    "leg_part_mass_factor": (0.5, 2.0),  # times the reference part's mass
    "leg_part_radius_m": (0.008, 0.035),
    "leg_part_length_m": (0.06, 0.16),
    "leg_part_off_axis_m": (0.0, 0.015),
    "joint_part_mass_kg": (0.01, 0.1),  # U cross, S ball, S socket
    "payload_mass_kg": (5.0, 30.0),
    "payload_height_m": (0.15, 0.5),
    "payload_radius_over_platform": (0.6, 1.0),
    "payload_com_offset_m": (0.0, 0.01),  # laterally
    "plate_thickness_m": (0.006, 0.02),  # platform and base plates, aluminium
    "tilt_deg": (0.0, 5.0),  # principal axes of a part turned by up to this
}
#: Aluminium [kg/m^3], for the platform and base plates.
ALUMINIUM = 2700.0
#: The paper's workspace traversal step [m]: strokes are whole numbers of it.
STROKE_STEP = 2e-3
#: Largest angle [deg] between a leg and its home direction over the workspace, seen from
#: the base (U joint) and from the platform (S joint): precision ball joints and Cardan
#: joints allow cones of 25-35 deg; the reference design needs 14 and 17 deg.
MAX_JOINT_ANGLE_DEG = 30.0
#: Candidates drawn before giving up on a seed.
MAX_DRAWS = 200

_LEG_PARTS = ("coarse_lower", "coarse_upper", "fine_lower", "fine_upper")


@dataclass(frozen=True)
class Generated:
    """A generated design: its TOML text, the checked design and how many draws it took."""

    seed: int
    text: str
    design: Design
    draws: int


def _u(rng: np.random.Generator, key: str) -> float:
    lo, hi = RANGES[key]
    return float(rng.uniform(lo, hi))


def _sig(x: float, digits: int = 6) -> float:
    """``x`` rounded to ``digits`` significant digits (a drawing's precision)."""
    return float(f"{x:.{digits}g}")


def _rotation(rng: np.random.Generator, max_deg: float) -> Any:
    """A rotation by up to ``max_deg`` about a random axis (Rodrigues)."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.radians(rng.uniform(0.0, max_deg))
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _cylinder(
    rng: np.random.Generator, mass: float, radius: float, length: float, com: Any
) -> dict[str, Any]:
    """A part table: a solid cylinder about its own z axis, its axes turned a little."""
    radial = mass * (3 * radius**2 + length**2) / 12
    axial = mass * radius**2 / 2
    r = _rotation(rng, RANGES["tilt_deg"][1])
    inertia = r @ np.diag([radial, radial, axial]) @ r.T
    names = (
        ("ixx", 0, 0),
        ("iyy", 1, 1),
        ("izz", 2, 2),
        ("ixy", 0, 1),
        ("ixz", 0, 2),
        ("iyz", 1, 2),
    )
    return {
        "mass": _sig(mass),
        "com": [round(float(c), 6) for c in com],
        "inertia": {k: _sig(float(inertia[i, j])) for k, i, j in names},
    }


def _off_axis(rng: np.random.Generator, key: str) -> Any:
    """A lateral offset of up to the range of ``key``, in a random direction."""
    a = rng.uniform(0.0, 2 * np.pi)
    return _u(rng, key) * np.array([np.cos(a), np.sin(a)])


def _layout(rng: np.random.Generator) -> tuple[LayoutParameters, Any, Any]:
    base_r = _u(rng, "base_radius_m")
    rot = _u(rng, "base_rotation_deg")
    lo, hi = (int(x) for x in RANGES["coarse_stroke_steps"])
    stroke = tuple(STROKE_STEP * s * float(rng.integers(lo, hi + 1)) for s in (-1, 1))
    fine = round(_u(rng, "fine_stroke_m"), 4)
    p = LayoutParameters(
        base_radius=base_r,
        platform_radius=base_r * _u(rng, "platform_over_base"),
        home_height=round(_u(rng, "home_height_m"), 4),
        base_pair=_u(rng, "base_pair_deg"),
        platform_pair=_u(rng, "platform_pair_deg"),
        base_rotation=rot,
        platform_rotation=rot + _u(rng, "twist_deg"),
        coarse_stroke=(round(stroke[0], 4), round(stroke[1], 4)),
        fine_stroke=(-fine, fine),
    )
    base, plat = p.joint_points()
    for pts in (base, plat):
        for row in pts:
            row[:2] += _off_axis(rng, "joint_offset_m")
    return p, np.round(base, 6), np.round(plat, 6)


def _parts(rng: np.random.Generator, reference: dict[str, Any], p: LayoutParameters) -> Any:
    parts: dict[str, Any] = {}
    for key in _LEG_PARTS:
        mass = reference[key]["mass"] * _u(rng, "leg_part_mass_factor")
        length = _u(rng, "leg_part_length_m")
        axial = (1.0 if key.endswith("lower") else -1.0) * rng.uniform(0.3, 0.7) * length
        com = np.r_[_off_axis(rng, "leg_part_off_axis_m"), axial]
        parts[key] = _cylinder(rng, mass, _u(rng, "leg_part_radius_m"), length, com)
    for key, size in (("u_cross", 0.015), ("s_ball", 0.01), ("s_socket", 0.012)):
        com = [0.0, 0.0, 0.008] if key == "s_socket" else [0.0, 0.0, 0.0]
        parts[key] = _cylinder(rng, _u(rng, "joint_part_mass_kg"), size, size, com)
    for key, radius in (("platform", p.platform_radius + 0.015), ("base", p.base_radius + 0.02)):
        t = _u(rng, "plate_thickness_m")
        mass = ALUMINIUM * np.pi * radius**2 * t
        parts[key] = _cylinder(
            rng, mass, radius, t, [0.0, 0.0, (0.5 if key == "platform" else -0.5) * t]
        )
    h = _u(rng, "payload_height_m")
    radius = p.platform_radius * _u(rng, "payload_radius_over_platform")
    com = np.r_[_off_axis(rng, "payload_com_offset_m"), 0.5 * h]
    parts["payload"] = _cylinder(rng, _u(rng, "payload_mass_kg"), radius, h, com)
    return parts


# --------------------------------------------------------------------------------------
# TOML text


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        if isinstance(v, float) and not np.isfinite(v):
            raise PsmError(f"generated design: a non-finite number {v!r}")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_value(x)}" for k, x in v.items()) + " }"
    raise PsmError(f"generated design: cannot write {type(v).__name__} to TOML")


#: Tables written inline (``{ ... }``) where they occur; every other table gets a header.
_INLINE = ("inertia", "part")


def _table_lines(path: str, table: dict[str, Any], header: str) -> list[str]:
    lines = [header]
    subs: list[tuple[str, Any]] = []
    for k, v in table.items():
        arrays = isinstance(v, list) and v and all(isinstance(x, dict) for x in v)
        if arrays or (isinstance(v, dict) and k not in _INLINE):
            subs.append((k, v))
        else:
            lines.append(f"{k} = {_value(v)}")
    if len(lines) == 1 and not header.startswith("[["):
        lines = []  # a table of tables only: its sub-tables' headers say it
    for k, v in subs:
        if isinstance(v, list):
            for item in v:
                lines += ["", *_table_lines(f"{path}.{k}", item, f"[[{path}.{k}]]")]
        else:
            lines += ["", *_table_lines(f"{path}.{k}", v, f"[{path}.{k}]")]
    return lines


def toml_text(data: dict[str, Any], comment: str = "") -> str:
    """TOML text of a design's tables (what :func:`tomllib.loads` returns), top-level
    tables in order; arrays of tables as ``[[...]]``; inertias inline."""
    lines = [f"# {c}" if c else "#" for c in comment.splitlines()]
    for key, value in data.items():
        if isinstance(value, list):
            for item in value:
                lines += ["", *_table_lines(key, item, f"[[{key}]]")]
        else:
            lines += ["", *_table_lines(key, value, f"[{key}]")]
    return "\n".join(lines).replace("\n\n\n", "\n\n").lstrip("\n") + "\n"


# --------------------------------------------------------------------------------------
# drawing and checking


def _tables(rng: np.random.Generator, seed: int, reference: dict[str, Any]) -> dict[str, Any]:
    """The tables of one candidate (``k_f`` still to be set)."""
    p, base, plat = _layout(rng)
    legs = [
        {
            "name": f"{'c' if i < 3 else 'f'}{i + 1}",
            "kind": "coarse" if i < 3 else "fine",
            "base_joint": [float(x) for x in base[i]],
            "platform_joint": [float(x) for x in plat[i]],
        }
        for i in range(6)
    ]
    actuators = dict(reference["actuators"])
    actuators["coarse_stroke"] = [float(x) for x in p.coarse_stroke]
    actuators["fine_stroke"] = [float(x) for x in p.fine_stroke]
    return {
        "design": {
            "name": f"generated_{seed}",
            "description": f"psm.design.generate, seed {seed}: layout, strokes, k_f and parts "
            "drawn within psm.design.generate.RANGES; support modules, control, disturbance "
            "and optics of the reference design",
        },
        "geometry": {"home_height": p.home_height},
        "legs": legs,
        "actuators": actuators,
        "parts": _parts(rng, reference["parts"], p),
        **{k: reference[k] for k in ("support_module", "support_module_light")},
        **{k: reference[k] for k in ("control", "disturbance", "optics")},
    }


def _k_f(tables: dict[str, Any], target_hz: float) -> float:
    """The fine spring [N/m] that puts the geometric mean of the rigid fine suspension
    modes (:func:`psm.model.calibration.rigid_suspension_frequencies`) at ``target_hz``: the
    modes go as ``sqrt(k_f)``."""
    design = loads_design(toml_text(tables))
    unit = rigid_suspension_frequencies(design, 1.0)
    return _sig(float((target_hz / np.exp(np.mean(np.log(unit)))) ** 2), 3)


def rejection(design: Design) -> str | None:
    """Why a checked design is not kept (None: kept): a test orientation out of reach
    with less than :data:`MIN_STROKE_MARGIN` to spare, legs closer than
    :data:`MIN_LEG_CLEARANCE`, or a workspace traversal that does not converge."""
    g = Geometry.from_design(design)
    if leg_clearance(g) < MIN_LEG_CLEARANCE:
        return "leg clearance"
    try:
        margins = stroke_margins(g)
    except PsmError:
        return "adjustment"
    if not np.all(np.isfinite(margins)) or np.min(margins) < MIN_STROKE_MARGIN:
        return "test orientations"
    try:
        ws = traverse_workspace(g)
    except PsmError:
        return "workspace"
    if np.max(joint_angles_deg(g, ws)) > MAX_JOINT_ANGLE_DEG:
        return "joint angles"
    try:
        for quick in (True, False):
            paper_trajectories(g, quick=quick)
    except PsmError:
        return "test paths"
    return None


def joint_angles_deg(g: Geometry, ws: WorkspaceResult) -> Any:
    """Largest angle [deg] between each leg and its home direction over the workspace
    traversal ``ws``, in the base (U joint) and in the platform (S joint): shape (2, 6)."""
    r, t = ws.pose.r, ws.pose.t
    b, p = g.base_points, g.platform_points
    leg = t[:, None, :] + np.einsum("nij,kj->nki", r, p) - b[None]
    n = leg / np.linalg.norm(leg, axis=2, keepdims=True)
    home = g.home_translation + p - b
    home /= np.linalg.norm(home, axis=1, keepdims=True)
    in_platform = np.einsum("nji,nkj->nki", r, n)
    cos = np.stack([np.einsum("nki,ki->nk", v, home) for v in (n, in_platform)])
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))).max(axis=1)


def generate(seed: int) -> Generated:
    """A valid design drawn from ``seed`` (a non-negative integer); the same seed gives
    the same text everywhere."""
    import tomllib

    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise DesignError("seed", seed, "must be a non-negative integer")
    reference = tomllib.loads(shipped_design_text("reference"))
    rng = np.random.default_rng([seed, 2188])
    for draw in range(1, MAX_DRAWS + 1):
        tables = _tables(rng, seed, reference)
        target = _u(rng, "suspension_hz")
        try:
            tables["actuators"]["k_f"] = _k_f(tables, target)
            text = toml_text(tables, _header(seed, target))
            design = loads_design(text, source=f"psm.design.generate({seed})")
        except DesignError:
            continue
        if rejection(design) is None:
            return Generated(seed=seed, text=text, design=design, draws=draw)
    raise DesignError("seed", seed, f"no valid design in {MAX_DRAWS} draws")


def _header(seed: int, target_hz: float) -> str:
    return (
        f"psm generated design, seed {seed} (psm.design.generate.generate({seed})).\n"
        "Layout, strokes and parts drawn within psm.design.generate.RANGES; k_f puts the\n"
        f"rigid fine suspension modes' geometric mean at {target_hz:.3f} Hz; support modules,\n"
        "control, disturbance and optics are the reference design's. It passes psm's design\n"
        "checks and reaches the paper's four test orientations with 0.5 mm of stroke to spare."
    )


def generate_design_text(seed: int) -> str:
    """The TOML text of :func:`generate` (for ``psm validate --design``)."""
    return generate(seed).text
