"""The design file: the shipped designs load, and every broken rule is refused clearly."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from psm.design import MIN_JOINT_SEPARATION, design_from_dict, load_design, loads_design
from psm.errors import DesignError
from psm.units import parse_quantity


def test_reference_keeps_the_paper_values(reference):
    assert reference.parts.payload.mass == 14.89
    # the paper's support-module masses are totals: bus and solar wings together
    for module, total in (
        (reference.support_module, 9.13e3),
        (reference.support_module_light, 9.33e2),
    ):
        wings = sum(j.part.mass for j in module.array_joints)
        assert wings > 0.0
        assert module.body.mass + wings == pytest.approx(total, rel=1e-15)
    assert reference.actuators.c_f == 23.2
    assert reference.actuators.c_f_large == 1160.0
    assert reference.control.loop_delay == 0.02
    assert reference.control.lowpass_order == 9
    assert [leg.kind for leg in reference.legs] == ["coarse"] * 3 + ["fine"] * 3
    assert [leg.index for leg in reference.legs] == [1, 2, 3, 4, 5, 6]


def test_reference_parts_are_real_looking(reference):
    p = reference.parts
    for part in (p.u_cross, p.s_ball, p.s_socket):
        assert part.mass > 0.0
    assert not p.coarse_lower.thin
    assert np.hypot(*p.coarse_lower.com[:2]) > 0.0  # off the leg axis
    assert p.coarse_lower.inertia[2, 2] > 0.0  # axial inertia


def test_ideal_meets_appendix_a(ideal, reference):
    p = ideal.parts
    for part in (p.u_cross, p.s_ball, p.s_socket):
        assert part.mass == 0.0
    for part in (p.coarse_lower, p.coarse_upper, p.fine_lower, p.fine_upper):
        assert part.thin
        np.testing.assert_array_equal(part.com[:2], 0.0)
        assert part.inertia[2, 2] == 0.0
        assert part.inertia[0, 0] == part.inertia[1, 1]
    np.testing.assert_array_equal(ideal.base_points, reference.base_points)
    np.testing.assert_array_equal(ideal.platform_points, reference.platform_points)


def test_units_convert_and_refuse():
    assert parse_quantity("30 mm", "length", "x") == pytest.approx(0.03, rel=1e-15)
    assert parse_quantity("8.5 deg", "angle", "x") == pytest.approx(np.radians(8.5), rel=1e-15)
    assert parse_quantity(2.5, "mass", "x") == 2.5
    with pytest.raises(DesignError, match=r"x = '14.89 m': unit 'm' is a length, expected a mass"):
        parse_quantity("14.89 m", "mass", "x")
    with pytest.raises(DesignError, match="unknown unit 'furlong'"):
        parse_quantity("3 furlong", "length", "x")
    with pytest.raises(DesignError, match="expected a mass"):
        parse_quantity(True, "mass", "x")


def _expect(tables: dict[str, Any], field: str, rule: str) -> DesignError:
    with pytest.raises(DesignError) as info:
        design_from_dict(tables)
    assert info.value.field == field, str(info.value)
    assert rule in info.value.rule, str(info.value)
    return info.value


def test_missing_field(reference_tables):
    del reference_tables["parts"]["payload"]["mass"]
    _expect(reference_tables, "parts.payload.mass", "required field is missing")


def test_unknown_field_suggests_the_name(reference_tables):
    reference_tables["actuators"]["k_ff"] = reference_tables["actuators"].pop("k_f")
    err = _expect(reference_tables, "actuators.k_f", "required field is missing")
    assert "k_f" in str(err)
    reference_tables["actuators"]["k_f"] = 1.0
    _expect(reference_tables, "actuators.k_ff", "did you mean 'k_f'")


def test_wrong_unit(reference_tables):
    reference_tables["parts"]["payload"]["mass"] = "14.89 m"
    _expect(reference_tables, "parts.payload.mass", "is a length, expected a mass")


def test_negative_mass(reference_tables):
    reference_tables["parts"]["fine_upper"]["mass"] = -0.25
    _expect(reference_tables, "parts.fine_upper.mass", "must not be negative")


def test_massless_structural_part(reference_tables):
    reference_tables["parts"]["platform"]["mass"] = 0.0
    _expect(reference_tables, "parts.platform.mass", "must have a positive mass")


def test_inertia_not_positive_definite(reference_tables):
    reference_tables["parts"]["payload"]["inertia"]["ixy"] = 0.5
    _expect(reference_tables, "parts.payload.inertia", "positive definite")


def test_inertia_triangle_inequality(reference_tables):
    reference_tables["parts"]["payload"]["inertia"] = {"ixx": 0.1, "iyy": 0.1, "izz": 0.3}
    _expect(reference_tables, "parts.payload.inertia", "triangle inequality")


def test_thin_part_needs_zero_axial_inertia_only(reference_tables):
    reference_tables["parts"]["coarse_upper"]["thin"] = True
    _expect(reference_tables, "parts.coarse_upper.inertia", "zero inertia about its own axis")


def test_coincident_joints(reference_tables):
    legs = reference_tables["legs"]
    legs[1]["base_joint"] = [
        legs[0]["base_joint"][0] + 0.5 * MIN_JOINT_SEPARATION,
        *legs[0]["base_joint"][1:],
    ]
    _expect(reference_tables, "legs[c2].base_joint", "coincides with leg c1")


def test_dependent_coarse_directions(reference_tables):
    # three parallel vertical coarse legs
    for leg in reference_tables["legs"][:3]:
        leg["platform_joint"] = [leg["base_joint"][0], leg["base_joint"][1], 0.0]
    _expect(reference_tables, "legs (coarse)", "linearly dependent")


def test_dependent_fine_directions(reference_tables):
    for leg in reference_tables["legs"][3:]:
        leg["platform_joint"] = [leg["base_joint"][0], leg["base_joint"][1], 0.0]
    _expect(reference_tables, "legs (fine)", "linearly dependent")


def test_stated_nominal_length_must_match(reference_tables):
    reference_tables["legs"][0]["nominal_length"] = 0.3
    _expect(reference_tables, "legs[0].nominal_length", "disagrees with the geometry")


def test_stroke_must_contain_home(reference_tables):
    reference_tables["actuators"]["coarse_stroke"] = ["2 mm", "16 mm"]
    _expect(reference_tables, "actuators.coarse_stroke", "min < 0 < max")


def test_leg_count(reference_tables):
    reference_tables["legs"][3]["kind"] = "coarse"
    _expect(reference_tables, "legs", "exactly 3 coarse and 3 fine")


def test_u_axis_must_be_perpendicular(reference_tables):
    reference_tables["legs"][0]["u_axis"] = [0.0, 0.0, 1.0]
    _expect(reference_tables, "legs[0].u_axis", "perpendicular to the leg")


def test_array_mode_frequency_positive(reference_tables):
    reference_tables["support_module"]["array_joints"][0]["frequency"] = 0.0
    _expect(reference_tables, "support_module.array_joints[0].frequency", "must be positive")


def test_time_step_must_resolve_the_band(reference_tables):
    reference_tables["disturbance"]["time_step"] = 1e-3
    _expect(reference_tables, "disturbance.time_step", "must resolve the band")


def test_not_toml_and_missing_file(tmp_path):
    with pytest.raises(DesignError, match="is not valid TOML"):
        loads_design("[design\nname = 1")
    with pytest.raises(DesignError, match="cannot be read"):
        load_design(tmp_path / "nope.toml")


def test_unit_strings_in_a_file_give_the_same_design(reference_tables, reference):
    reference_tables["parts"]["payload"]["mass"] = "14890 g"
    reference_tables["geometry"]["home_height"] = "241.1 mm"
    d = design_from_dict(reference_tables)
    assert d.parts.payload.mass == pytest.approx(14.89, rel=1e-15)
    np.testing.assert_allclose(d.nominal_lengths, reference.nominal_lengths, rtol=1e-15)


@pytest.mark.parametrize(
    ("key", "value", "rule"),
    [
        ("lowpass_order", 0, "must be at least 1"),
        ("highpass_order", 0, "must be at least 1"),
        ("highpass_corner", 0.0, "must be positive"),
        ("lowpass_stop", -1000.0, "must be positive"),
    ],
)
def test_control_fields_that_make_no_filter(reference_tables, key, value, rule):
    reference_tables["control"][key] = value
    _expect(reference_tables, f"control.{key}", rule)
