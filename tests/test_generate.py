"""psm.design.generate: seeded valid designs within the documented ranges."""

from __future__ import annotations

import tomllib

import numpy as np
import pytest

from psm.adjustment import adjust
from psm.calibration import MIN_STROKE_MARGIN
from psm.design import loads_design, shipped_design_text
from psm.design.generate import MAX_JOINT_ANGLE_DEG, RANGES, STROKE_STEP, generate, toml_text
from psm.errors import DesignError
from psm.kinematics import Geometry, forward_kinematics
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.rotations import rpy_from_rotation

SEEDS = (2, 3)


@pytest.fixture(scope="module", params=SEEDS)
def generated(request):
    return generate(request.param)


def test_the_writer_round_trips_the_reference_tables():
    """toml_text against the TOML reader itself: the reference design's tables, written
    and read back by tomllib, are the same tables."""
    tables = tomllib.loads(shipped_design_text("reference"))
    assert tomllib.loads(toml_text(tables, "a comment\nof two lines")) == tables


def test_same_seed_same_text_other_seed_other_design(generated):
    again = generate(generated.seed)
    assert again.text == generated.text
    other = generate(generated.seed + 100)
    assert other.design.base_points.tolist() != generated.design.base_points.tolist()


def test_the_text_is_the_design(generated):
    """What is written passes psm's design checks and reads back as the design kept."""
    design = loads_design(generated.text)
    assert design.digest == generated.design.digest  # sha256 of the same text
    assert design.name == f"generated_{generated.seed}"
    np.testing.assert_array_equal(design.base_points, generated.design.base_points)


def test_drawn_within_the_ranges(generated):
    d = generated.design
    base_r = np.linalg.norm(d.base_points[:, :2], axis=1)
    lo, hi = RANGES["base_radius_m"]
    off = RANGES["joint_offset_m"][1]
    assert np.all((base_r >= lo - off) & (base_r <= hi + off))
    lo, hi = RANGES["home_height_m"]
    assert lo <= d.home_height <= hi
    for end in d.actuators.coarse_stroke:
        steps = abs(end) / STROKE_STEP
        assert steps == pytest.approx(round(steps), abs=1e-9)  # whole 2 mm steps
        assert RANGES["coarse_stroke_steps"][0] <= round(steps) <= RANGES["coarse_stroke_steps"][1]
    lo, hi = RANGES["payload_mass_kg"]
    assert lo <= d.parts.payload.mass <= hi
    # the support modules, control, disturbance and optics are the reference's
    ref = tomllib.loads(shipped_design_text("reference"))
    mine = tomllib.loads(generated.text)
    for key in ("support_module", "support_module_light", "control", "disturbance", "optics"):
        assert mine[key] == ref[key], key


def test_the_test_orientations_are_reached_by_forward_kinematics(generated):
    """An independent path to the reachability the generator asks of its designs: the
    adjustment's coarse displacements (fine legs at zero) put back through the forward
    kinematics (Newton on the leg lengths) land on each test orientation, with every
    coarse leg at least MIN_STROKE_MARGIN inside its stroke."""
    g = Geometry.from_design(generated.design)
    lo, hi = g.coarse_stroke
    for rpy in TEST_ORIENTATIONS_DEG:
        a = adjust(g, np.radians(rpy))
        assert np.min(np.minimum(a.coarse - lo, hi - a.coarse)) >= MIN_STROKE_MARGIN
        fk = forward_kinematics(g, np.r_[a.coarse, np.zeros(3)])
        # Newton to the FK tolerance (~1e-12 m on 0.1 m lever arms): 1e-9 rad
        np.testing.assert_allclose(rpy_from_rotation(fk.pose.r), np.radians(rpy), atol=1e-9)


def test_joint_angles_stay_in_the_cone(generated):
    from psm.design.generate import joint_angles_deg
    from psm.workspace import traverse_workspace

    g = Geometry.from_design(generated.design)
    angles = joint_angles_deg(g, traverse_workspace(g))
    assert np.all(angles <= MAX_JOINT_ANGLE_DEG)
    assert np.all(angles > 0.0)


def test_a_bad_seed_is_refused():
    for seed in (-1, 1.5, True):
        with pytest.raises(DesignError, match="seed"):
            generate(seed)  # type: ignore[arg-type]
