"""URDF of the support module, the manipulator and the payload, generated from a design.

The file is a tree plus closures (docs/engines.md, section "URDF and loop closures"):

- ``support_module`` is the root link (free-floating in an engine); each solar-array mode
  is a revolute joint with a torsional spring (``<spring>`` element, below);
- ``base`` (the manipulator base) is fixed to it at the mount pose;
- each leg is ``base -[U1: revolute about the first U axis]-> <leg>_cross -[U2: revolute
  about the leg-frame y axis]-> <leg>_lower -[prismatic along the leg]-> <leg>_upper``,
  with a fixed ``<leg>_ball`` (S-joint ball) on the upper part; the prismatic joint's zero
  is the home length, so its position is the actuator displacement ``d_i``;
- ``platform`` hangs from ``base`` by a ``floating`` joint (a free-flyer in Pinocchio;
  PyBullet loads it as a second body), with the ``payload`` and the six S-joint sockets
  fixed to it;
- a design with a payload mode (``[payload_mode]``, :class:`~psm.design.PayloadMode`)
  writes ``payload`` as the rest of the payload (the whole payload minus the mode's part)
  and the part as link ``<mode>`` on two sprung revolute joints at the truss root:
  ``payload -[<mode>_x: about x of P]-> <mode>_hinge -[<mode>_y: about y]-> <mode>``;
  ``<mode>_hinge`` is massless (a declared zero inertia, as the ideal design's U-joint
  crosses: both engines accept it, the mass matrix stays positive definite because the
  part's inertia is carried by both joints);
- the six S joints close the loops as ``<loop_joint type="spherical">`` elements
  (``link1`` the leg's upper part at the S centre, ``link2`` the platform at ``r_p,i``),
  the format read by Drake's legacy parser and RBDL; every engine here ignores them, and
  :func:`read_closures` reads them back;
- ``<spring joint=".." stiffness=".." reference=".."/>`` gives the stiffness of the fine
  legs (``k_f`` [N/m]), of the array joints and of a payload mode's joints [N*m/rad];
  damping is the standard ``<dynamics damping>`` of the joint (``c_f`` [N*s/m] for the
  fine legs).

Numbers are written as the shortest text that reads back as the same double, so the file
carries the design's doubles exactly and, on one machine, regenerating it reproduces the
committed file byte for byte. On another CPU a libm result may come out one ulp away and a
last digit flip: whether a file is stale is decided by :mod:`psm.urdf_compare` (structure
exactly, numbers within round-off), not by bytes.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from lxml import etree

from psm.design import (
    PAYLOAD_MODE_AXES,
    ArrayJoint,
    Design,
    Leg,
    PayloadMode,
    RigidPart,
    SupportModule,
)
from psm.errors import ParameterError, UrdfError
from psm.model.rotations import rpy_from_rotation
from psm.model.support import array_damping, array_stiffness

#: Range written for the passive U joints [rad]; far beyond any pose of the workspace.
U_JOINT_LIMIT = np.pi / 2
#: Range written for the array joints [rad].
ARRAY_JOINT_LIMIT = np.pi / 4
#: Range written for a payload mode's joints [rad]: an elastic truss bends by micro-
#: radians; 0.1 rad (kN*m on the shipped mirror truss) is never reached, and PyBullet
#: enforces URDF limits.
PAYLOAD_MODE_LIMIT = 0.1


def _f(x: float) -> str:
    """Shortest text that reads back as the same double (Python's repr)."""
    x = float(x)
    if x == 0.0:
        return "0"
    text = repr(x)
    return text[:-2] if text.endswith(".0") else text


def _v(v: np.ndarray) -> str:
    return " ".join(_f(x) for x in v)


def leg_frame(leg: Leg, design: Design) -> np.ndarray:
    """Rotation from the leg frame to B [-]: columns (u, n x u, n) at home."""
    vec = design.home_translation + leg.platform_joint - leg.base_joint
    n = vec / np.linalg.norm(vec)
    u = leg.u_axis
    return np.column_stack([u, np.cross(n, u), n])


def _inertial(parent: etree._Element, part: RigidPart) -> None:
    inertial = etree.SubElement(parent, "inertial")
    etree.SubElement(inertial, "origin", xyz=_v(part.com), rpy="0 0 0")
    etree.SubElement(inertial, "mass", value=_f(part.mass))
    i = part.inertia
    etree.SubElement(
        inertial,
        "inertia",
        ixx=_f(i[0, 0]),
        ixy=_f(i[0, 1]),
        ixz=_f(i[0, 2]),
        iyy=_f(i[1, 1]),
        iyz=_f(i[1, 2]),
        izz=_f(i[2, 2]),
    )


def _visual(link: etree._Element, shape: str, origin_xyz: np.ndarray, **size: float) -> None:
    visual = etree.SubElement(link, "visual")
    etree.SubElement(visual, "origin", xyz=_v(origin_xyz), rpy="0 0 0")
    geometry = etree.SubElement(visual, "geometry")
    etree.SubElement(geometry, shape, **{k: _f(v) for k, v in size.items()})


def _link(robot: etree._Element, name: str, part: RigidPart | None) -> etree._Element:
    link = etree.SubElement(robot, "link", name=name)
    if part is not None:
        _inertial(link, part)
    return link


def _joint(
    robot: etree._Element,
    name: str,
    kind: str,
    parent: str,
    child: str,
    xyz: np.ndarray,
    rpy: np.ndarray,
    axis: np.ndarray | None = None,
    limit: tuple[float, float] | None = None,
    damping: float | None = None,
) -> etree._Element:
    joint = etree.SubElement(robot, "joint", name=name, type=kind)
    etree.SubElement(joint, "parent", link=parent)
    etree.SubElement(joint, "child", link=child)
    etree.SubElement(joint, "origin", xyz=_v(xyz), rpy=_v(rpy))
    if axis is not None:
        etree.SubElement(joint, "axis", xyz=_v(axis))
    if limit is not None:
        etree.SubElement(
            joint, "limit", lower=_f(limit[0]), upper=_f(limit[1]), effort="1e6", velocity="1e3"
        )
    if damping is not None:
        etree.SubElement(joint, "dynamics", damping=_f(damping), friction="0")
    return joint


def array_link_name(joint: ArrayJoint) -> str:
    return f"{joint.name}_body"


def _add_support_module(robot: etree._Element, support: SupportModule) -> dict[str, float]:
    """The root link ``support_module`` and one sprung revolute joint per array mode.

    Returns the torsional stiffness of each array joint [N*m/rad], by joint name, for the
    ``<spring>`` elements written last.
    """
    _link(robot, "support_module", support.body)
    stiffness = dict(
        zip((j.name for j in support.array_joints), array_stiffness(support), strict=True)
    )
    damping = dict(zip((j.name for j in support.array_joints), array_damping(support), strict=True))
    for j in support.array_joints:
        parent = (
            "support_module"
            if j.parent == "support_module"
            else array_link_name(next(a for a in support.array_joints if a.name == j.parent))
        )
        _link(robot, array_link_name(j), j.part)
        _joint(
            robot,
            j.name,
            "revolute",
            parent,
            array_link_name(j),
            j.origin,
            np.zeros(3),
            j.axis,
            (-ARRAY_JOINT_LIMIT, ARRAY_JOINT_LIMIT),
            damping[j.name],
        )
    return stiffness


def _add_base(robot: etree._Element, design: Design, support: SupportModule) -> None:
    """The manipulator ``base`` link, fixed to the support module at the mount pose."""
    base = _link(robot, "base", design.parts.base)
    _visual(
        base,
        "cylinder",
        np.array([0.0, 0.0, -0.005]),
        radius=float(np.max(np.linalg.norm(design.base_points[:, :2], axis=1))) + 0.02,
        length=0.01,
    )
    _joint(
        robot, "mount", "fixed", "support_module", "base", support.mount_position, support.mount_rpy
    )


def _add_leg(robot: etree._Element, design: Design, leg: Leg) -> None:
    """One leg: links cross, lower, upper, ball; joints u1, u2, slide, ball_mount."""
    p = design.parts
    lower, upper = (
        (p.coarse_lower, p.coarse_upper) if leg.kind == "coarse" else (p.fine_lower, p.fine_upper)
    )
    frame = leg_frame(leg, design)
    n = leg.name
    _link(robot, f"{n}_cross", p.u_cross)
    lower_link = _link(robot, f"{n}_lower", lower)
    _visual(
        lower_link,
        "cylinder",
        np.array([0.0, 0.0, 0.3 * leg.nominal_length]),
        radius=0.02 if leg.kind == "coarse" else 0.025,
        length=0.6 * leg.nominal_length,
    )
    upper_link = _link(robot, f"{n}_upper", upper)
    _visual(
        upper_link,
        "cylinder",
        np.array([0.0, 0.0, -0.25 * leg.nominal_length]),
        radius=0.008,
        length=0.5 * leg.nominal_length,
    )
    _link(robot, f"{n}_ball", p.s_ball)
    _joint(
        robot,
        f"{n}_u1",
        "revolute",
        "base",
        f"{n}_cross",
        leg.base_joint,
        rpy_from_rotation(frame),
        np.array([1.0, 0.0, 0.0]),
        (-U_JOINT_LIMIT, U_JOINT_LIMIT),
    )
    _joint(
        robot,
        f"{n}_u2",
        "revolute",
        f"{n}_cross",
        f"{n}_lower",
        np.zeros(3),
        np.zeros(3),
        np.array([0.0, 1.0, 0.0]),
        (-U_JOINT_LIMIT, U_JOINT_LIMIT),
    )
    stroke = (
        design.actuators.coarse_stroke if leg.kind == "coarse" else design.actuators.fine_stroke
    )
    _joint(
        robot,
        f"{n}_slide",
        "prismatic",
        f"{n}_lower",
        f"{n}_upper",
        np.array([0.0, 0.0, leg.nominal_length]),
        np.zeros(3),
        np.array([0.0, 0.0, 1.0]),
        stroke,
        design.actuators.c_f if leg.kind == "fine" else None,
    )
    _joint(robot, f"{n}_ball_mount", "fixed", f"{n}_upper", f"{n}_ball", np.zeros(3), np.zeros(3))


def _add_platform(robot: etree._Element, design: Design) -> None:
    """The ``platform`` on its floating joint, the ``payload`` and the six S-joint sockets."""
    p = design.parts
    platform = _link(robot, "platform", p.platform)
    _visual(
        platform,
        "cylinder",
        np.array([0.0, 0.0, 0.0]),
        radius=float(np.max(np.linalg.norm(design.platform_points[:, :2], axis=1))) + 0.015,
        length=0.01,
    )
    _joint(
        robot,
        "platform_float",
        "floating",
        "base",
        "platform",
        design.home_translation,
        np.zeros(3),
    )
    mode = design.payload_mode
    payload = _link(robot, "payload", p.payload if mode is None else mode.remainder(p.payload))
    _visual(payload, "cylinder", p.payload.com, radius=0.12, length=2 * p.payload.com[2])
    _joint(robot, "payload_mount", "fixed", "platform", "payload", np.zeros(3), np.zeros(3))
    if mode is not None:
        _add_payload_mode(robot, mode)
    for leg in design.legs:
        _link(robot, f"{leg.name}_socket", p.s_socket)
        _joint(
            robot,
            f"{leg.name}_socket_mount",
            "fixed",
            "platform",
            f"{leg.name}_socket",
            leg.platform_joint,
            np.zeros(3),
        )


def _add_payload_mode(robot: etree._Element, mode: PayloadMode) -> None:
    """The mode's part on its two hinges at ``root`` (module docstring): link frames at
    the root with P axes at rest, the part's centre of mass relative to the root."""
    hinge = f"{mode.name}_hinge"
    massless = RigidPart(name=hinge, mass=0.0, com=np.zeros(3), inertia=np.zeros((3, 3)))
    _link(robot, hinge, massless)
    _link(robot, mode.name, replace(mode.part, com=mode.part.com - mode.root))
    limit = (-PAYLOAD_MODE_LIMIT, PAYLOAD_MODE_LIMIT)
    links = (("payload", hinge, mode.root), (hinge, mode.name, np.zeros(3)))
    for joint, (_, axis), (parent, child, origin), damping in zip(
        mode.joint_names, PAYLOAD_MODE_AXES, links, mode.damping(), strict=True
    ):
        _joint(robot, joint, "revolute", parent, child, origin, np.zeros(3), axis, limit, damping)


def _add_closures_and_springs(
    robot: etree._Element,
    design: Design,
    support: SupportModule,
    array_stiffness_by_joint: dict[str, float],
) -> None:
    """The six ``<loop_joint>`` S joints, then the ``<spring>`` of each fine leg [N/m], of
    each array joint and of each payload-mode joint [N*m/rad]."""
    for leg in design.legs:
        loop = etree.SubElement(robot, "loop_joint", name=f"{leg.name}_s", type="spherical")
        etree.SubElement(loop, "link1", link=f"{leg.name}_upper", xyz="0 0 0", rpy="0 0 0")
        etree.SubElement(loop, "link2", link="platform", xyz=_v(leg.platform_joint), rpy="0 0 0")
    for leg in design.legs[3:]:
        etree.SubElement(
            robot,
            "spring",
            joint=f"{leg.name}_slide",
            stiffness=_f(design.actuators.k_f),
            reference="0",
        )
    for j in support.array_joints:
        etree.SubElement(
            robot,
            "spring",
            joint=j.name,
            stiffness=_f(array_stiffness_by_joint[j.name]),
            reference="0",
        )
    if design.payload_mode is not None:
        for joint, k in zip(
            design.payload_mode.joint_names, design.payload_mode.stiffness(), strict=True
        ):
            etree.SubElement(robot, "spring", joint=joint, stiffness=_f(k), reference="0")


def _check_unique_names(robot: etree._Element) -> None:
    """Every link and every joint named once (a second link of one name would silently
    replace the first in some parsers)."""
    for tag in ("link", "joint"):
        names = [el.get("name") for el in robot.findall(tag)]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise UrdfError(f"two {tag}s named {dup[0]!r}")


def build_urdf(design: Design, support: SupportModule | None = None) -> str:
    """URDF text of ``design`` on ``support`` (default: the design's support module)."""
    support = design.support_module if support is None else support
    robot = etree.Element("robot", name=f"psm_{design.name}")
    robot.append(
        etree.Comment(f" generated by psm from design '{design.name}'; regenerate with `psm urdf` ")
    )
    stiffness = _add_support_module(robot, support)
    _add_base(robot, design, support)
    for leg in design.legs:
        _add_leg(robot, design, leg)
    _add_platform(robot, design)
    _add_closures_and_springs(robot, design, support, stiffness)
    _check_unique_names(robot)
    etree.indent(robot, space="  ")
    text: str = etree.tostring(
        robot, pretty_print=True, xml_declaration=True, encoding="utf-8"
    ).decode("utf-8")
    return text


def write_urdf(design: Design, path: str | Path, support: SupportModule | None = None) -> Path:
    """Write the URDF of ``design`` on ``support`` to ``path`` (its folder created);
    a path that cannot be written is refused with a :class:`ParameterError`."""
    path = Path(path)
    text = build_urdf(design, support)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ParameterError(
            "URDF path", str(path), f"cannot be written ({exc.strerror or exc})"
        ) from None
    return path


# --------------------------------------------------------------------------------------
# reading back what engines ignore


@dataclass(frozen=True)
class LoopClosure:
    """One ``<loop_joint>``: a point of ``link1`` that coincides with a point of ``link2``
    (positions [m] in each link frame)."""

    name: str
    kind: str
    link1: str
    xyz1: np.ndarray
    link2: str
    xyz2: np.ndarray


@dataclass(frozen=True)
class Spring:
    joint: str
    stiffness: float  # [N/m] or [N*m/rad]
    reference: float  # joint position of zero force [m] or [rad]


def _parse(path_or_text: str | Path) -> etree._Element:
    try:
        if isinstance(path_or_text, Path) or not str(path_or_text).lstrip().startswith("<"):
            return etree.parse(str(path_or_text)).getroot()
        return etree.fromstring(str(path_or_text).encode("utf-8"))
    except (OSError, etree.XMLSyntaxError) as exc:
        raise UrdfError(f"URDF {str(path_or_text)[:80]!r} does not parse: {exc}") from None


def _xyz(el: etree._Element | None, what: str) -> np.ndarray:
    if el is None:
        raise UrdfError(f"{what} is missing")
    try:
        v = np.array([float(x) for x in el.get("xyz", "0 0 0").split()])
    except ValueError:
        raise UrdfError(f"{what} xyz={el.get('xyz')!r} is not three numbers") from None
    if v.shape != (3,):
        raise UrdfError(f"{what} xyz={el.get('xyz')!r} is not three numbers")
    return v


def read_closures(path_or_text: str | Path, *, require_legs: bool = True) -> list[LoopClosure]:
    """The ``<loop_joint>`` closures of a URDF, checked.

    A closure naming a link that does not exist, and (with ``require_legs``) a leg
    (``<leg>_upper`` link) without a closure to the platform, raise :class:`UrdfError`.
    """
    root = _parse(path_or_text)
    links = {el.get("name") for el in root.findall("link")}
    closures = []
    for el in root.findall("loop_joint"):
        name = el.get("name", "?")
        parts = []
        for tag in ("link1", "link2"):
            sub = el.find(tag)
            if sub is None or not sub.get("link"):
                raise UrdfError(f"loop_joint '{name}' has no <{tag} link=...>")
            if sub.get("link") not in links:
                raise UrdfError(
                    f"loop_joint '{name}' names link '{sub.get('link')}', "
                    f"which the URDF does not have"
                )
            parts.append((sub.get("link"), _xyz(sub, f"loop_joint '{name}' <{tag}>")))
        closures.append(
            LoopClosure(
                name, el.get("type", ""), parts[0][0], parts[0][1], parts[1][0], parts[1][1]
            )
        )
    if require_legs:
        closed = {c.link1 for c in closures} | {c.link2 for c in closures}
        for link in sorted(x for x in links if x and x.endswith("_upper")):
            if link not in closed:
                raise UrdfError(
                    f"leg link '{link}' has no <loop_joint> closing it to the "
                    f"platform: the mechanism would be open"
                )
    return closures


def read_springs(path_or_text: str | Path) -> list[Spring]:
    """The ``<spring>`` elements (joint stiffness), each naming an existing joint."""
    root = _parse(path_or_text)
    joints = {el.get("name") for el in root.findall("joint")}
    out = []
    for el in root.findall("spring"):
        joint = el.get("joint")
        if joint not in joints:
            raise UrdfError(f"<spring> names joint {joint!r}, which the URDF does not have")
        try:
            out.append(
                Spring(joint, float(el.get("stiffness", "nan")), float(el.get("reference", "0")))
            )
        except ValueError:
            raise UrdfError(f"<spring joint={joint!r}> has a non-numeric attribute") from None
        if not np.isfinite(out[-1].stiffness) or out[-1].stiffness < 0.0:
            raise UrdfError(f"<spring joint={joint!r}> stiffness must be a non-negative number")
    return out


def check_urdf(path: str | Path) -> None:
    """Load with yourdfpy and validate (names, joints, tree), then read the closures.

    Raises :class:`UrdfError` if yourdfpy cannot load or validate the file, or if a
    closure is missing or names a missing link.
    """
    import yourdfpy

    try:
        robot = yourdfpy.URDF.load(str(path), load_meshes=False)  # the scene graph checks
        valid = robot.validate()  # that every joint's links exist and form a tree
    except Exception as exc:  # noqa: BLE001 - yourdfpy raises many types
        raise UrdfError(f"yourdfpy cannot load {path}: {exc}") from None
    if not valid:
        raise UrdfError(f"yourdfpy does not validate {path}: {robot.errors}")
    read_closures(path)


def split_floating(
    path_or_text: str | Path, joint: str = "platform_float"
) -> tuple[str, str, np.ndarray, np.ndarray, str]:
    """Cut a URDF at a ``floating`` joint, for engines without floating child joints.

    Returns ``(tree_urdf, subtree_urdf, xyz, rpy, parent)``: the URDF without the subtree,
    the subtree as a URDF of its own (rooted at the joint's child), the joint origin
    [m, rad] and its parent link. Custom elements are dropped from both.
    """
    root = _parse(path_or_text)
    joints = {el.get("name"): el for el in root.findall("joint")}
    if joint not in joints or joints[joint].get("type") != "floating":
        raise UrdfError(f"URDF has no floating joint named {joint!r}")
    fj = joints[joint]
    child = fj.find("child").get("link")
    parent = fj.find("parent").get("link")
    origin = fj.find("origin")
    xyz = _xyz(origin, f"joint {joint!r} origin")
    rpy = np.array([float(x) for x in origin.get("rpy", "0 0 0").split()])
    children: dict[str, list[etree._Element]] = {}
    for el in root.findall("joint"):
        children.setdefault(el.find("parent").get("link"), []).append(el)
    sub_links, sub_joints, stack = {child}, [], [child]
    while stack:
        for el in children.get(stack.pop(), []):
            sub_joints.append(el)
            c = el.find("child").get("link")
            sub_links.add(c)
            stack.append(c)
    tree = etree.Element("robot", name=root.get("name", "robot"))
    sub = etree.Element("robot", name=f"{root.get('name', 'robot')}_{child}")
    for el in root:
        if el.tag == "link":
            (sub if el.get("name") in sub_links else tree).append(copy.deepcopy(el))
        elif el.tag == "joint" and el is not fj:
            (sub if any(el is s for s in sub_joints) else tree).append(copy.deepcopy(el))
    as_text = [
        etree.tostring(x, pretty_print=True, xml_declaration=True, encoding="utf-8").decode("utf-8")
        for x in (tree, sub)
    ]
    return as_text[0], as_text[1], xyz, rpy, parent
