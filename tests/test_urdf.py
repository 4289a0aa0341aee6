"""The generated URDF: committed files up to date, loadable, closures read and checked."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import yourdfpy
from lxml import etree

from psm.cli import SHIPPED_URDFS
from psm.design import loads_design, shipped_design_text
from psm.errors import UrdfError
from psm.model.support import array_stiffness
from psm.urdf import build_urdf, read_closures, read_springs, split_floating
from psm.urdf_compare import urdf_differences

URDF_DIR = Path(__file__).resolve().parents[1] / "urdf"


@pytest.mark.parametrize(("name", "support", "filename"), SHIPPED_URDFS)
def test_committed_urdf_is_up_to_date(name, support, filename):
    """The committed file is what the generator writes today: the same structure (every
    element, attribute, name, joint type and loop joint) and every number within
    psm.urdf_compare.RTOL (1e-12) of its quantity's magnitude. Not byte for byte: the
    numbers are written at full precision and come out of libm and a few dozen products,
    which may differ by an ulp between CPUs (issue 13); 1e-12 bounds that round-off with
    a factor of ~20 (the derivation is at RTOL)."""
    design = loads_design(shipped_design_text(name))
    sm = design.support_module_light if support == "light" else None
    diffs = urdf_differences(URDF_DIR / filename, build_urdf(design, sm))
    assert not diffs, f"urdf/{filename} is stale: run `psm urdf` and commit it. " + "; ".join(
        map(str, diffs[:5])
    )


def _retext(text: str, old: str, new: str) -> str:
    assert old in text
    return text.replace(old, new, 1)


def test_an_ulp_is_not_staleness_but_a_design_change_is(reference):
    """The staleness check tolerates what another CPU changes (a last-digit flip, a zero
    written as a tiny residual) and catches what a design change does: a number 1e-9 off
    (1000x its tolerance), a renamed link, a changed joint type, a dropped loop joint."""
    text = build_urdf(reference)
    mass = next(iter(etree.fromstring(text.encode()).iter("mass"))).get("value")
    x = float(mass)
    ulp = float(np.nextafter(x, np.inf))
    assert not urdf_differences(text, _retext(text, f'value="{mass}"', f'value="{ulp!r}"'))
    assert not urdf_differences(text, text.replace('rpy="0 0 0"', 'rpy="0 1e-17 0"', 1))
    moved = _retext(text, f'value="{mass}"', f'value="{x * (1 + 1e-9)!r}"')
    where = [d.where for d in urdf_differences(text, moved)]
    assert where == ["robot[psm_reference]/link[support_module]/inertial/mass@value[0]"]
    renamed = text.replace('"platform"', '"platform2"')
    assert any("!=" in d.what for d in urdf_differences(text, renamed))
    retyped = _retext(text, 'name="c1_slide" type="prismatic"', 'name="c1_slide" type="revolute"')
    assert any("'prismatic' != 'revolute'" in d.what for d in urdf_differences(text, retyped))
    dropped = _drop(text, "//loop_joint[@name='f5_s']")
    assert urdf_differences(text, dropped)


@pytest.mark.parametrize("filename", [f for _, _, f in SHIPPED_URDFS])
def test_yourdfpy_loads_and_validates(filename):
    robot = yourdfpy.URDF.load(str(URDF_DIR / filename), build_scene_graph=False, load_meshes=False)
    assert robot.validate()
    names = set(robot.joint_map)
    for leg in ("c1", "c2", "c3", "f4", "f5", "f6"):
        assert {f"{leg}_u1", f"{leg}_u2", f"{leg}_slide"} <= names
    assert robot.joint_map["platform_float"].type == "floating"


def test_closures_and_springs(reference):
    text = build_urdf(reference)
    closures = read_closures(text)
    assert [c.name for c in closures] == [f"{leg.name}_s" for leg in reference.legs]
    for c, leg in zip(closures, reference.legs, strict=True):
        assert c.kind == "spherical"
        assert c.link1 == f"{leg.name}_upper" and c.link2 == "platform"
        np.testing.assert_array_equal(c.xyz2, leg.platform_joint)
    springs = {s.joint: s.stiffness for s in read_springs(text)}
    for leg in reference.legs[3:]:
        assert springs[f"{leg.name}_slide"] == reference.actuators.k_f
    sm = reference.support_module
    for joint, k in zip(sm.array_joints, array_stiffness(sm), strict=True):
        assert springs[joint.name] == k


def test_array_stiffness_gives_the_cantilever_frequency(reference):
    """A single joint carrying one body: k = (2 pi f)^2 (I_axis + m r^2)."""
    sm = reference.support_module
    twist = next(j for j in sm.array_joints if j.name == "wing_left_twist")
    r = twist.part.com
    arm = np.cross(r, twist.axis)
    inertia = twist.axis @ twist.part.inertia @ twist.axis + twist.part.mass * arm @ arm
    k = array_stiffness(sm)[[j.name for j in sm.array_joints].index("wing_left_twist")]
    np.testing.assert_allclose(np.sqrt(k / inertia) / (2 * np.pi), twist.frequency, rtol=1e-14)


def _drop(text: str, xpath: str) -> str:
    root = etree.fromstring(text.encode())
    for el in root.xpath(xpath):
        el.getparent().remove(el)
    return etree.tostring(root).decode()


def test_missing_closure_is_an_error(reference):
    text = _drop(build_urdf(reference), "//loop_joint[@name='f5_s']")
    with pytest.raises(UrdfError, match="'f5_upper' has no <loop_joint>"):
        read_closures(text)


def test_closure_naming_a_missing_link_is_an_error(reference):
    text = build_urdf(reference).replace('link2 link="platform"', 'link2 link="platfrom"', 1)
    with pytest.raises(UrdfError, match="names link 'platfrom'"):
        read_closures(text)


def test_spring_naming_a_missing_joint_is_an_error(reference):
    text = build_urdf(reference).replace('spring joint="f4_slide"', 'spring joint="f4_slid"')
    with pytest.raises(UrdfError, match="f4_slid"):
        read_springs(text)


def test_split_at_the_floating_joint(reference):
    tree, platform, xyz, _rpy, parent = split_floating(build_urdf(reference))
    assert parent == "base"
    np.testing.assert_array_equal(xyz, reference.home_translation)
    tree_links = {el.get("name") for el in etree.fromstring(tree.encode()).findall("link")}
    plat_links = {el.get("name") for el in etree.fromstring(platform.encode()).findall("link")}
    assert "platform" in plat_links and "payload" in plat_links and "c1_socket" in plat_links
    assert "platform" not in tree_links and "c1_upper" in tree_links
    assert not tree_links & plat_links
    with pytest.raises(UrdfError, match="no floating joint"):
        split_floating(tree)


def test_the_payload_mode_in_the_urdf(reference, tmp_path):
    """The mirror variant's URDF: the payload link is the rest of the payload, the part
    hangs on the two hinges (springs k = I_hinge (2 pi f)^2 as written by the design), the
    hinge link is massless; the reference has none of it; yourdfpy validates the file."""
    from psm.design import mirror_design
    from psm.urdf import check_urdf, write_urdf

    mirror = mirror_design()
    mode = mirror.payload_mode
    # the file generated here, so that its numbers and the design's come from one machine
    # (the committed file is checked against it within round-off above)
    generated = write_urdf(mirror, tmp_path / "psm_mirror.urdf")
    check_urdf(generated)
    robot = yourdfpy.URDF.load(str(generated), build_scene_graph=False, load_meshes=False)
    rest = mode.remainder(mirror.parts.payload)
    payload = robot.link_map["payload"].inertial
    assert payload.mass == rest.mass
    np.testing.assert_array_equal(payload.origin[:3, 3], rest.com)
    np.testing.assert_array_equal(payload.inertia, rest.inertia)
    assert robot.link_map[f"{mode.name}_hinge"].inertial.mass == 0.0
    part = robot.link_map[mode.name].inertial
    np.testing.assert_array_equal(part.origin[:3, 3], mode.part.com - mode.root)
    joint_x, joint_y = (robot.joint_map[j] for j in mode.joint_names)
    assert (joint_x.parent, joint_x.child) == ("payload", f"{mode.name}_hinge")
    assert (joint_y.parent, joint_y.child) == (f"{mode.name}_hinge", mode.name)
    np.testing.assert_array_equal(joint_x.origin[:3, 3], mode.root)
    np.testing.assert_array_equal(joint_x.axis, [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(joint_y.axis, [0.0, 1.0, 0.0])
    springs = {s.joint: s.stiffness for s in read_springs(generated)}
    for joint, k in zip(mode.joint_names, mode.stiffness(), strict=True):
        assert springs[joint] == k
    assert not set(mode.joint_names) & {s.joint for s in read_springs(build_urdf(reference))}


def test_a_clashing_link_name_is_an_error(reference):
    """A mode named like an existing link (the reader refuses it; a design built in code
    reaches the URDF writer, which refuses two links of one name)."""
    from dataclasses import replace

    from psm.design import mirror_design

    mode = replace(mirror_design().payload_mode, name="c1_socket")
    with pytest.raises(UrdfError, match="two links named 'c1_socket'"):
        build_urdf(replace(reference, payload_mode=mode))
