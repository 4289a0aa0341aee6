"""Bricard's mechanism, problem A04 of the IFToMM multibody benchmark library, as a URDF.

The benchmark (M. Gonzalez, D. Dopico, U. Lugris, J. Cuadrado, "A benchmarking system for
MBS simulation software", Multibody System Dynamics 16, 2006; specification
``lim.ii.udc.es/mbsbenchmark/dist/A04/A04_specification.xml``): five rods of 1 kg and 1 m
with a square cross-section of 0.1 m, six revolute joints in one loop, gravity 9.81 m/s^2
along -y, 10 s of motion from the initial position at rest. Grubler's count gives 0
degrees of freedom; the arrangement of the axes leaves 1.

Geometry (the specification's own text could not be read here; the public drivers that
follow it agree on it: the OpenSim implementation of RehabEngGroup/MBSbenchmarksInOpenSim,
``src/A04-BricardsMechanism/createModel.cpp``, and the simEngine3D driver that cites the
specification; the start at rest is the OpenSim driver's, whose speeds are left at their
zero default, and agrees with the published P3 plot, which starts at a turning point of
x): the joints
sit on the corners of a unit cube, the rods on five of its edges, the ground on the sixth
(from ``P6`` to ``P1``, along z):

====  ===============  =====  =========================
joint point [m]         axis   joins
====  ===============  =====  =========================
J1    P1 = (0, 0, 0)    y      ground and rod 1 (along x)
J2    P2 = (1, 0, 0)    z      rod 1 and rod 2 (along y)
J3    P3 = (1, -1, 0)   x      rod 2 and rod 3 (along z)
J4    P4 = (1, -1, 1)   y      rod 3 and rod 4 (along x)
J5    P5 = (0, -1, 1)   z      rod 4 and rod 5 (along y)
J6    P6 = (0, 0, 1)    x      rod 5 and the ground
====  ===============  =====  =========================

Each axis is perpendicular to the two rods it joins. The signs of the axes are a choice
(the OpenSim driver's J1 axis is -y): they flip a joint coordinate, nothing physical.
The point whose trajectory the benchmark reports, ``P3``, is the end of rod 2 (the
OpenSim driver's ``Link_2`` point ``(0, -0.5, 0)`` from its centre), at (1, -1, 0) at
the start. Inertia: a uniform bar of square section ``a = 0.1 m`` (the specification's
cross-section, as the OpenSim driver's ``Inertia::brick``), ``m (l^2 + a^2) / 12`` about
the transverse axes through the centre and ``m a^2 / 6`` about the rod's own axis (a
slender rod would have 0 there).

The URDF is the tree ground -J1-> rod1 -J2-> rod2 -> ... -J5-> rod5; the sixth revolute,
which closes the loop, is written as two ``<loop_joint type="spherical">`` point
closures on its axis, ``P6`` and ``P6 + d x`` with :data:`CLOSURE_SPACING` ``d``: a
revolute pair leaves one relative rotation free, two coincident points on its axis do the
same, and the six equations they make are one more than the five of a revolute (the
distance between the two points is kept by each body's rigidity): a redundant closure,
which the engines' solvers must cope with. Each link frame sits at the joint that carries
it, axes parallel to the world's at the start (all joint angles zero).
"""

from __future__ import annotations

import re
from importlib import resources
from pathlib import Path
from typing import NamedTuple

import numpy as np
from lxml import etree

#: Rod length [m], mass [kg] and side of the square cross-section [m] (specification).
ROD_LENGTH = 1.0
ROD_MASS = 1.0
CROSS_SECTION = 0.1
#: Gravity [m/s^2] (along -y).
GRAVITY = np.array([0.0, -9.81, 0.0])
#: Simulated time of the benchmark [s].
DURATION = 10.0
#: Joint points at the start [m] and axes (module docstring); J6 closes the loop.
POINTS = np.array(
    [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, -1.0, 0.0], [1.0, -1.0, 1.0], [0.0, -1.0, 1.0],
     [0.0, 0.0, 1.0]]
)  # fmt: skip
AXES = np.array(
    [[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0],
     [1.0, 0.0, 0.0]]
)  # fmt: skip
GROUND = "ground"
RODS = tuple(f"rod{k}" for k in range(1, 6))
JOINTS = tuple(f"J{k}" for k in range(1, 6))
#: The closure J6: two point closures on its axis this far apart [m].
CLOSURE_SPACING = 0.5
CLOSURES = ("J6a", "J6b")
#: Joint range written to the URDF [rad]: never reached (the motion stays within a
#: turn), and PyBullet enforces URDF limits.
JOINT_LIMIT = 4.0 * np.pi
#: The point the benchmark reports: rod 2's end, in rod 2's frame [m].
P3_LINK = "rod2"
P3_OFFSET = POINTS[2] - POINTS[1]
#: The benchmark's reference P3 trajectory, digitized from its published plot (see
#: :func:`reference_p3`), a file of the package.
REFERENCE_FILE = "bricard_a04_p3.csv"


def rod_inertia(direction: np.ndarray) -> np.ndarray:
    """Inertia [kg*m^2] about its centre of a rod along the unit ``direction``, in the
    frame of ``direction`` (module docstring)."""
    e = np.asarray(direction, dtype=float)
    transverse = ROD_MASS * (ROD_LENGTH**2 + CROSS_SECTION**2) / 12.0
    axial = ROD_MASS * CROSS_SECTION**2 / 6.0
    return transverse * (np.eye(3) - np.outer(e, e)) + axial * np.outer(e, e)


def rod_centre(k: int) -> np.ndarray:
    """Centre of rod ``k`` (0-based) in its own link frame [m] (the frame at joint k)."""
    return 0.5 * (POINTS[k + 1] - POINTS[k])


def closure_points() -> list[tuple[str, np.ndarray, np.ndarray]]:
    """The closures ``(name, point in rod5's frame, point in the ground frame)`` [m]."""
    out = []
    for name, shift in zip(CLOSURES, (0.0, CLOSURE_SPACING), strict=True):
        world = POINTS[5] + shift * AXES[5]
        out.append((name, world - POINTS[4], world))
    return out


def _f(x: float) -> str:
    return repr(float(x))


def _v(x: np.ndarray) -> str:
    return " ".join(_f(v) for v in x)


def build_urdf() -> str:
    """The URDF text of the mechanism (module docstring)."""
    robot = etree.Element("robot", name="bricard_a04")
    etree.SubElement(robot, "link", name=GROUND)
    parent, origin = GROUND, np.zeros(3)
    for k, (rod, joint) in enumerate(zip(RODS, JOINTS, strict=True)):
        link = etree.SubElement(robot, "link", name=rod)
        inertial = etree.SubElement(link, "inertial")
        etree.SubElement(inertial, "origin", xyz=_v(rod_centre(k)), rpy="0 0 0")
        etree.SubElement(inertial, "mass", value=_f(ROD_MASS))
        i = rod_inertia((POINTS[k + 1] - POINTS[k]) / ROD_LENGTH)
        etree.SubElement(
            inertial, "inertia", ixx=_f(i[0, 0]), ixy="0", ixz="0", iyy=_f(i[1, 1]),
            iyz="0", izz=_f(i[2, 2]),
        )  # fmt: skip
        j = etree.SubElement(robot, "joint", name=joint, type="revolute")
        etree.SubElement(j, "parent", link=parent)
        etree.SubElement(j, "child", link=rod)
        etree.SubElement(j, "origin", xyz=_v(POINTS[k] - origin), rpy="0 0 0")
        etree.SubElement(j, "axis", xyz=_v(AXES[k]))
        etree.SubElement(j, "limit", lower=_f(-JOINT_LIMIT), upper=_f(JOINT_LIMIT),
                         effort="1e6", velocity="1e3")  # fmt: skip
        etree.SubElement(j, "dynamics", damping="0", friction="0")
        parent, origin = rod, POINTS[k]
    for name, on_rod, on_ground in closure_points():
        loop = etree.SubElement(robot, "loop_joint", name=name, type="spherical")
        etree.SubElement(loop, "link1", link=RODS[-1], xyz=_v(on_rod), rpy="0 0 0")
        etree.SubElement(loop, "link2", link=GROUND, xyz=_v(on_ground), rpy="0 0 0")
    text: str = etree.tostring(robot, pretty_print=True, encoding="unicode")
    return '<?xml version="1.0"?>\n' + text


def write_urdf(path: str | Path) -> Path:
    """Write :func:`build_urdf` to ``path`` (folders created) and return it."""
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(build_urdf(), encoding="utf-8")
    return out


def potential_energy(centres: np.ndarray) -> float:
    """Gravity's potential energy [J] of the rods with centres of mass ``centres`` (5, 3)
    [m] (zero at y = 0)."""
    return float(-ROD_MASS * np.sum(np.asarray(centres) @ GRAVITY))


class Run(NamedTuple):
    """A time-domain run of a closed-loop mechanism from rest, as every engine returns it:
    sample times [s], a point's world position (N, 3) [m], the total mechanical energy
    (kinetic plus gravity's potential) and gravity's potential energy (N,) [J], and the
    largest closure error over the samples [m], with the number of steps taken."""

    times: np.ndarray
    point: np.ndarray
    energy: np.ndarray
    potential: np.ndarray
    closure_error: float
    steps: int


class Reference(NamedTuple):
    """The benchmark's reference P3 trajectory as digitized from its published plot:
    per component ``x``, ``y``, ``z`` the points ``(t [s], value [m])`` (n, 2), and the
    plot's scale, pixels per second and per metre (the reading resolution is a pixel)."""

    points: dict[str, np.ndarray]
    px_per_s: float
    px_per_m: float


def reference_p3() -> Reference:
    """Read :data:`REFERENCE_FILE`: the benchmark's reference solution (Gonzalez, Dopico,
    Lugris, Cuadrado, Multibody System Dynamics 16(2) 179-190, 2006) as the black
    "Reference" curves of the A04 plot of RehabEngGroup/MBSbenchmarksInOpenSim
    (``help/images/A04_kinematics.png``, commit c76fa61), read pixel by pixel by
    ``validation/reference/digitize_bricard_a04.py`` (its docstring says how). That
    repository is GPL-3.0: psm (BSD-3-Clause) ships only the values measured on its
    image, not the image. The benchmark publishes no table of its solution that psm could
    reach; the plot's numbers are the reference, to within its pixels."""
    from psm.errors import DesignError

    name = f"psm/{REFERENCE_FILE}"
    text = (resources.files("psm") / REFERENCE_FILE).read_text(encoding="utf-8")
    scale = re.search(r"scale: ([0-9.]+) px/s, ([0-9.]+) px/m", text)
    if scale is None:
        raise DesignError(name, "no scale line", "needs '# scale: <px/s> px/s, <px/m> px/m'")
    rows: dict[str, list[tuple[float, float]]] = {"x": [], "y": [], "z": []}
    for n, line in enumerate(text.splitlines(), start=1):
        if line.startswith(("#", "t_s")) or not line.strip():
            continue
        fields = line.split(",")
        if len(fields) != 3 or fields[1] not in rows:
            raise DesignError(
                f"{name}:{n}", line, "expected 't_s,component,value_m' with x, y or z"
            )
        rows[fields[1]].append((float(fields[0]), float(fields[2])))
    return Reference({k: np.array(v) for k, v in rows.items()}, float(scale[1]), float(scale[2]))
