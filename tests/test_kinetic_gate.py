"""``dynamics.exact_kinetic_energy`` fails on a wrong URDF: every part of the design (each
``[parts.*]`` entry, the support-module body, each array part) changed in the URDF only,
by 1e-6 of its mass, 1e-6 of one inertia entry, or a 1 um shift of its centre of mass;
and the U crosses written 50 % heavier by the generator fail the claim itself.

Each change lies above the gate's bounds (1e-12 of a block's largest entry, 1e-13 of
``sqrt(M_ii M_jj)`` in the tree): a part's mass, inertia or centre of mass enters its own
blocks linearly, so a 1e-6 change is ~1e-6 of that part's share of a block; the least
visible, the 3.5 kg base plate's ixx against the bus's 4e4 kg*m^2 in ``M_eb`` and the
tree's scale, still lands ~20 times above the bound. The analytic side reads the design,
which is untouched.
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


def test_the_design_passes(ctx):
    v = ck.variants(ctx)[0]
    assert ck.ratio(ctx, ck.compare(ctx, v, poses=0)) < 1.0


@pytest.mark.parametrize("change", CHANGES)
@pytest.mark.parametrize("link", list(LINKS))
def test_a_part_changed_in_the_urdf_only_fails(ctx, tmp_path, link, change):
    path = tmp_path / "p.urdf"
    path.write_text(_perturbed(build_urdf(ctx.design), link, change), encoding="utf-8")
    v = ck.variants(ctx)[0]
    assert ck.ratio(ctx, ck.compare(ctx, v, PinocchioModel(path), poses=0)) > 1.0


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
