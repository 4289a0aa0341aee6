"""``dynamics.exact_kinetic_energy`` fails on a wrong URDF: every part of the design (each
``[parts.*]`` entry, the support-module body, each array part) changed in the URDF only,
by 1e-6 of its mass, 1e-6 of one inertia entry, or a 1 um shift of its centre of mass;
and the U crosses written 50 % heavier by the generator fail the claim itself.

Each change lies above the gate's bounds (1e-12 of a block's largest entry, 1e-13 of
``sqrt(M_ii M_jj)`` in the tree): a part's mass, inertia or centre of mass enters its own
blocks linearly, so a 1e-6 change is ~1e-6 of that part's share of a block. The least
visible are the small inertias beside the bus: the base plate's ixx (3.4e-2 kg*m^2)
moves ``M_eb`` (4.5e4 kg*m^2 about the base origin) by only 7.5e-13, under the closed
loop's bound, and is caught by the open tree, where each entry is weighed against its
own diagonal. The analytic side reads the design, which is untouched; each test also
checks that the same comparison passes without the change.
"""

from __future__ import annotations

import numpy as np
import pytest
from lxml import etree

from psm.design import reference_design
from psm.engines.pinocchio import PinocchioModel
from psm.urdf import build_urdf
from psm.validation import claims_kinetic as ck
from psm.validation.context import Context

#: One URDF link per part of the design: the part it carries.
LINKS = {
    "support_module": "support_module.body",
    "wing_left_flap_body": "array part wing_left_flap",
    "wing_left_twist_body": "array part wing_left_twist",
    "wing_right_flap_body": "array part wing_right_flap",
    "wing_right_twist_body": "array part wing_right_twist",
    "base": "parts.base",
    "c1_cross": "parts.u_cross",
    "c1_lower": "parts.coarse_lower",
    "c1_upper": "parts.coarse_upper",
    "f4_lower": "parts.fine_lower",
    "f4_upper": "parts.fine_upper",
    "c2_ball": "parts.s_ball",
    "f5_socket": "parts.s_socket",
    "platform": "parts.platform",
    "payload": "parts.payload",
}
CHANGES = ("mass", "inertia", "com")


def _perturbed(text: str, link: str, change: str) -> str:
    root = etree.fromstring(text.encode("utf-8"))
    inertial = root.find(f"link[@name='{link}']/inertial")
    assert inertial is not None, link
    if change == "mass":
        mass = inertial.find("mass")
        mass.set("value", repr(float(mass.get("value")) * (1.0 + 1e-6)))
    elif change == "inertia":
        inertia = inertial.find("inertia")
        inertia.set("ixx", repr(float(inertia.get("ixx")) * (1.0 + 1e-6)))
    else:
        origin = inertial.find("origin")
        xyz = np.array([float(x) for x in origin.get("xyz").split()]) + np.array([1e-6, 0.0, 0.0])
        origin.set("xyz", " ".join(repr(float(x)) for x in xyz))
    return etree.tostring(root, xml_declaration=True, encoding="utf-8").decode("utf-8")


@pytest.fixture(scope="module")
def baseline(ctx):
    """The unperturbed comparison on the design (the four test orientations)."""
    return ck.ratio(ctx, ck.compare(ctx, ck.variants(ctx)[0], poses=0))


@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    c = Context(design=reference_design(), out_dir=tmp_path_factory.mktemp("ke"), quick=True,
                verbose=False)  # fmt: skip
    yield c
    c.close()


def test_every_link_carries_a_part(reference):
    """The table covers every part kind of the design and the links exist."""
    kinds = {v for v in LINKS.values() if v.startswith("parts.")}
    assert kinds == {f"parts.{k}" for k in reference.parts.__dataclass_fields__}
    arrays = {v.removeprefix("array part ") for v in LINKS.values() if v.startswith("array")}
    assert arrays == {j.name for j in reference.support_module.array_joints}


def test_every_variant_passes(ctx):
    """The claim's variants, each against its own URDF, and the tilt reaches Pinocchio
    (its base turned at the mount as the design says)."""
    from psm.model.rotations import rotation_base_from_platform

    names = []
    for v in ck.variants(ctx):
        assert ck.ratio(ctx, ck.compare(ctx, v, poses=0)) < 1.0, v.name
        names.append(v.name)
    assert names == [
        "design", "lighter support module", "tilted mount", "ideal variant",
        "payload-mode variant",
    ]  # fmt: skip
    tilted = next(v for v in ck.variants(ctx) if v.name == "tilted mount")
    m = ctx.pinocchio_for(tilted.design, tilted.support, tilted.tag)
    m.platform_pose(m.solve_closed_loop(np.zeros(6)).q)  # runs the frame kinematics
    # B's axes in S (psm.model.support: rotation_base_from_platform(mount_rpy) maps B -> S)
    got = m.data.oMi[1].rotation.T @ m.data.oMf[m.base_frame].rotation
    want = rotation_base_from_platform(ck.TILT_RPY)
    np.testing.assert_allclose(got, want, atol=1e-12)
    assert not np.allclose(want, np.eye(3), atol=1e-3)


@pytest.mark.parametrize("change", CHANGES)
@pytest.mark.parametrize("link", list(LINKS))
def test_a_part_changed_in_the_urdf_only_fails(ctx, baseline, tmp_path, link, change):
    assert baseline < 1.0
    path = tmp_path / "p.urdf"
    path.write_text(_perturbed(build_urdf(ctx.design), link, change), encoding="utf-8")
    v = ck.variants(ctx)[0]
    assert ck.ratio(ctx, ck.compare(ctx, v, PinocchioModel(path), poses=0)) > 1.0


@pytest.mark.parametrize("change", CHANGES)
def test_the_payload_modes_part_changed_in_the_urdf_only_fails(ctx, tmp_path, change):
    v = next(v for v in ck.variants(ctx) if v.name == "payload-mode variant")
    assert ck.ratio(ctx, ck.compare(ctx, v, poses=0)) < 1.0
    path = tmp_path / "p.urdf"
    text = build_urdf(v.design)
    path.write_text(_perturbed(text, v.design.payload_mode.name, change), encoding="utf-8")
    assert ck.ratio(ctx, ck.compare(ctx, v, PinocchioModel(path), poses=0)) > 1.0


def test_offset_joint_parts_are_handled(ctx, tmp_path):
    """The shipped designs give the U cross and the S ball no centre-of-mass offset and
    the ball an isotropic inertia: a variant with both offset and the cross's inertia
    full (products of inertia) must still agree to the bounds."""
    from dataclasses import replace

    d = ctx.design
    cross = replace(
        d.parts.u_cross,
        com=np.array([0.002, -0.001, 0.003]),
        inertia=d.parts.u_cross.inertia + np.array(
            [[0.0, 2e-6, -1e-6], [2e-6, 0.0, 1.5e-6], [-1e-6, 1.5e-6, 0.0]]
        ),
    )  # fmt: skip
    ball = replace(d.parts.s_ball, com=np.array([0.0, 0.001, -0.002]))
    odd = replace(d, name="offset_joints", parts=replace(d.parts, u_cross=cross, s_ball=ball))
    path = tmp_path / "o.urdf"
    path.write_text(build_urdf(odd), encoding="utf-8")
    v = ck.Variant("offset joints", odd, None, "")
    assert ck.ratio(ctx, ck.compare(ctx, v, PinocchioModel(path), poses=0)) < 1.0
    # and the offsets matter: the design's own URDF against the variant's analytic side
    assert ck.ratio(ctx, ck.compare(ctx, v, ctx.pinocchio_for(d), poses=0)) > 1.0


def test_u_crosses_written_heavier_fail_the_claim(tmp_path, monkeypatch):
    """The generator writing every U cross 50 % heavier (the design untouched): the
    validation's own URDF is wrong, and the claim fails."""
    import psm.validation.context as context

    original = context.write_urdf

    def heavy(design, path, support=None):
        out = original(design, path, support)
        root = etree.fromstring(out.read_bytes())
        for link in root.iter("link"):
            if link.get("name", "").endswith("_cross"):
                mass = link.find("inertial/mass")
                mass.set("value", repr(1.5 * float(mass.get("value"))))
        out.write_bytes(etree.tostring(root, xml_declaration=True, encoding="utf-8"))
        return out

    monkeypatch.setattr(context, "write_urdf", heavy)
    c = Context(design=reference_design(), out_dir=tmp_path, quick=True, verbose=False)
    try:
        record = ck.exact_kinetic_energy(c)
        assert record.status == "fail" and record.gate_failed()
    finally:
        c.close()
