"""psm.design.generate: seeded valid designs within the documented ranges."""

from __future__ import annotations

import copy
import re
import tomllib

import numpy as np
import pytest
from scipy.optimize import fsolve

from psm.design import loads_design, shipped_design_text
from psm.design.generate import (
    ALUMINIUM,
    MAX_JOINT_ANGLE_DEG,
    RANGES,
    STROKE_STEP,
    generate,
    joint_angles_deg,
    rejection,
    toml_text,
)
from psm.errors import DesignError
from psm.model.adjustment import NEWTON_EPS, adjust
from psm.model.calibration import MIN_STROKE_MARGIN, rigid_suspension_frequencies, stroke_margins
from psm.model.kinematics import (
    FINE,
    FK_TOLERANCE,
    Geometry,
    displacements,
    forward_kinematics,
    jacobians,
    leg_vectors,
)
from psm.model.rotations import rotation_base_from_platform
from psm.model.workspace import traverse_workspace
from psm.paper import TEST_ORIENTATIONS_DEG

SEEDS = (2, 3)
EPS = float(np.finfo(float).eps)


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
    """The design kept is what its text says, read by tomllib (not by psm's reader): the
    legs' joints in the text's order (coarse first, as the generator writes them), home
    height, strokes, springs and parts."""
    tables = tomllib.loads(generated.text)
    d = generated.design
    legs = tables["legs"]
    assert [leg["name"] for leg in legs] == [leg.name for leg in d.legs]
    assert [leg["kind"] for leg in legs] == ["coarse"] * 3 + ["fine"] * 3
    # the reader converts nothing here (metres in, metres out): the same floats
    np.testing.assert_array_equal(d.base_points, [leg["base_joint"] for leg in legs])
    np.testing.assert_array_equal(d.platform_points, [leg["platform_joint"] for leg in legs])
    assert d.home_height == tables["geometry"]["home_height"]
    act = tables["actuators"]
    assert list(d.actuators.coarse_stroke) == act["coarse_stroke"]
    assert list(d.actuators.fine_stroke) == act["fine_stroke"]
    assert (d.actuators.k_f, d.actuators.c_f) == (act["k_f"], act["c_f"])
    for name, part in tables["parts"].items():
        got = getattr(d.parts, name)
        assert got.mass == part["mass"], name
        np.testing.assert_array_equal(got.com, part["com"])
        i = part["inertia"]
        want = [[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]],
                [i["ixz"], i["iyz"], i["izz"]]]  # fmt: skip
        np.testing.assert_array_equal(got.inertia, want)
    assert d.name == tables["design"]["name"] == f"generated_{generated.seed}"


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


def _within(x: float, key: str, rel: float = 0.0) -> bool:
    lo, hi = RANGES[key]
    return lo * (1 - rel) <= x <= hi * (1 + rel)


def _cylinder(part) -> tuple[float, float, float, float]:
    """Radius, length [m], tilt and its round-off [deg] of a part the generator drew as a
    solid cylinder, read back from its inertia: the eigenvalue whose axis is nearest the
    part's z (turned by at most tilt_deg) is the axial ``m r^2 / 2``, the other two the
    radial ``m (3 r^2 + L^2) / 12``. The text's rounding of the inertia (3 * 5e-7 of its
    largest entry, in norm) turns that axis by up to the rounding over the gap between
    the axial and radial eigenvalues."""
    w, v = np.linalg.eigh(part.inertia)
    k = int(np.argmax(np.abs(v[2])))
    axial, radial = w[k], np.mean(np.delete(w, k))
    r = np.sqrt(2 * axial / part.mass)
    length = np.sqrt(max(12 * radial / part.mass - 3 * r**2, 0.0))
    tilt = np.degrees(np.arccos(min(abs(v[2, k]), 1.0)))
    slack = np.degrees(1.5e-6 * np.max(np.abs(w)) / max(abs(axial - radial), 1e-300))
    return float(r), float(length), float(tilt), float(slack)


#: The text keeps 6 significant digits of each inertia entry: an eigenvalue moves by up
#: to the Frobenius norm of the rounding, 3 * 5e-7 of the largest entry, so the axial one
#: by that times I_max / I_axial (at most (3 r^2 + L^2) / 6 r^2 = 70 over the ranges): r^2
#: by 1e-4 relative, r by 5e-5; 1e-4 relative on every size read back from an inertia.
SIZE_RTOL = 1e-4


def test_parts_drawn_within_the_ranges(generated):
    """Every part's mass, size and centre of mass within RANGES, the sizes read back from
    the inertias the text gives (:func:`_cylinder`), not from the generator."""
    d = generated.design
    ref = tomllib.loads(shipped_design_text("reference"))["parts"]
    com_off = 1e-6  # the text's 6 decimals of a centre of mass [m], both components
    for name in ("coarse_lower", "coarse_upper", "fine_lower", "fine_upper"):
        part = getattr(d.parts, name)
        # mass: 6 significant digits, 5e-7 relative
        assert _within(part.mass / ref[name]["mass"], "leg_part_mass_factor", 1e-6), name
        r, length, tilt, slack = _cylinder(part)
        assert _within(r, "leg_part_radius_m", SIZE_RTOL), (name, r)
        assert _within(length, "leg_part_length_m", SIZE_RTOL), (name, length)
        assert tilt <= RANGES["tilt_deg"][1] + slack, (name, tilt, slack)
        assert np.linalg.norm(part.com[:2]) <= RANGES["leg_part_off_axis_m"][1] + com_off
        # the centre of mass 0.3-0.7 of the length along the part, up for a lower part
        sign = 1.0 if name.endswith("lower") else -1.0
        assert 0.3 * (1 - SIZE_RTOL) <= sign * part.com[2] / length <= 0.7 * (1 + SIZE_RTOL)
    for name in ("u_cross", "s_ball", "s_socket"):
        assert _within(getattr(d.parts, name).mass, "joint_part_mass_kg", 1e-6), name
    # the joint circles: each joint within joint_offset_m (and the 1e-6 m of the text) of
    # its circle, so the circle's radius lies in [max |r| - off, min |r| + off]
    off = RANGES["joint_offset_m"][1] + 1e-6
    circle = {}
    for side, pts in (("base", d.base_points), ("platform", d.platform_points)):
        rad = np.linalg.norm(pts[:, :2], axis=1)
        circle[side] = (float(rad.max() - off), float(rad.min() + off))
        assert circle[side][0] <= circle[side][1], side
    lo, hi = RANGES["platform_over_base"]
    assert circle["platform"][1] / circle["base"][0] >= lo
    assert circle["platform"][0] / circle["base"][1] <= hi
    # plates: aluminium discs 15 mm (platform) and 20 mm (base) beyond the joint circle
    for name, rim in (("platform", 0.015), ("base", 0.02)):
        plate = getattr(d.parts, name)
        r, _, _, _ = _cylinder(plate)  # its length (t^2 under 3 r^2) is lost to rounding
        assert circle[name][0] * (1 - SIZE_RTOL) <= r - rim <= circle[name][1] * (1 + SIZE_RTOL)
        thickness = plate.mass / (ALUMINIUM * np.pi * r**2)
        assert _within(thickness, "plate_thickness_m", 2 * SIZE_RTOL), (name, thickness)
    payload = d.parts.payload
    r, h, _, _ = _cylinder(payload)
    assert _within(h, "payload_height_m", SIZE_RTOL)
    lo, hi = RANGES["payload_radius_over_platform"]
    assert r / circle["platform"][0] >= lo * (1 - SIZE_RTOL)
    assert r / circle["platform"][1] <= hi * (1 + SIZE_RTOL)
    assert np.linalg.norm(payload.com[:2]) <= RANGES["payload_com_offset_m"][1] + com_off
    assert payload.com[2] == pytest.approx(h / 2, rel=SIZE_RTOL)
    # the fine stroke: symmetric, rounded to 0.1 mm inside its range (ends representable)
    lo_f, hi_f = d.actuators.fine_stroke
    assert lo_f == -hi_f and _within(hi_f, "fine_stroke_m")


def test_k_f_puts_the_suspension_at_the_stated_frequency(generated):
    """The rigid fine suspension modes' geometric mean against the target the header
    states (3 decimals) and RANGES' 3-8 Hz. ``k_f`` is written to 3 significant digits,
    off the exact spring by up to 0.5 % (a mantissa of 1.00), and the modes go as
    sqrt(k_f): 0.25 % relative; the header's 3 decimals add 5e-4 Hz."""
    f = rigid_suspension_frequencies(generated.design)
    mean = float(np.exp(np.mean(np.log(f))))
    stated = re.search(r"geometric mean at ([0-9.]+) Hz", generated.text.replace("#", ""))
    assert stated is not None
    target = float(stated.group(1))
    assert abs(mean - target) <= 2.5e-3 * target + 5e-4
    assert _within(mean, "suspension_hz", 2.5e-3)
    assert _within(target, "suspension_hz", 2e-4)  # 5e-4 Hz of 3 Hz


def _fine_legs_at_zero(g: Geometry, rpy: np.ndarray) -> np.ndarray:
    """The platform origin [m] at orientation ``rpy`` with the fine legs at their home
    lengths, by scipy's fsolve (MINPACK's hybrid method, not psm's Newton)."""
    r = rotation_base_from_platform(rpy)
    t, _, ok, msg = fsolve(
        lambda t: displacements(g, t, r)[FINE], g.home_translation, xtol=1e-13, full_output=True
    )
    assert ok == 1, msg
    return np.asarray(t)


def test_the_test_orientations_are_reached_by_forward_kinematics(generated):
    """Independent paths to the reachability the generator asks of its designs: (1) the
    adjustment's coarse displacements (fine legs at zero) put back through the forward
    kinematics (Newton on the six leg lengths) reach each test orientation; (2) the
    coarse legs' margins to their stroke ends, with the platform origin solved by
    MINPACK instead of psm's Newton, are psm.model.calibration.stroke_margins' and at least
    MIN_STROKE_MARGIN."""
    g = Geometry.from_design(generated.design)
    lo, hi = g.coarse_stroke
    fsolved = []
    for rpy in np.radians(TEST_ORIENTATIONS_DEG):
        a = adjust(g, rpy)
        fk = forward_kinematics(g, np.r_[a.coarse, np.zeros(3)])
        target = rotation_base_from_platform(rpy)
        # both poses meet the six leg lengths, FK to FK_TOLERANCE and the adjustment to
        # NEWTON_EPS (the coarse exactly, by definition of its displacements): they differ
        # by J_lp^-1 of at most sqrt(6) (FK_TOLERANCE + NEWTON_EPS) in the lengths, in
        # rotation by the norm of J_lp^-1's rotation rows (11-17 1/m at the targets here)
        # times that, plus ~4 eps of forming R_fk R^T: 3e-12 to 5e-12 rad (measured 5e-15)
        j_inv = np.linalg.inv(jacobians(g, a.t, target)[0])[3:]
        tol = np.sqrt(6) * (FK_TOLERANCE + NEWTON_EPS) * np.linalg.norm(j_inv, 2) + 4 * EPS
        d = fk.pose.r @ target.T
        turn = 0.5 * np.array([d[2, 1] - d[1, 2], d[0, 2] - d[2, 0], d[1, 0] - d[0, 1]])
        assert np.linalg.norm(turn) <= tol, (rpy, np.linalg.norm(turn), tol)
        dc = displacements(g, _fine_legs_at_zero(g, rpy), target)[:3]
        fsolved.append(float(np.min(np.minimum(dc - lo, hi - dc))))
    # the two solves leave the fine lengths within ~1e-14 m (Newton's eps; fsolve's xtol
    # of 1e-13 relative on |t| ~ 0.3 m, 3e-14 m), which moves t, and a coarse length with
    # it, by ||N_f^-1|| (below 10) times that: 1e-12 m
    np.testing.assert_allclose(fsolved, stroke_margins(g), rtol=0, atol=1e-12)
    assert min(fsolved) >= MIN_STROKE_MARGIN


def test_joint_angles_stay_in_the_cone(generated):
    """The U and S joint angles over the workspace traversal by another formula than the
    generator's (atan2 of the cross and dot products of the leg with its home direction,
    the leg taken from kinematics.leg_vectors at the forward-kinematics poses): the
    generator's maxima, and inside MAX_JOINT_ANGLE_DEG. The generator's cosine carries
    about five roundings (two normalizations, a three-term dot product), which arccos
    turns into 5 eps / sin(angle) rad, 3.7e-13 deg at the maxima (all above 10 deg,
    checked; measured 4e-14 deg); atan2 is good to a few eps of the angle: 5e-13 deg."""
    g = Geometry.from_design(generated.design)
    ws = traverse_workspace(g)
    fk = forward_kinematics(g, np.c_[ws.coarse, np.zeros_like(ws.coarse)])
    legs = leg_vectors(g, fk.pose.t, fk.pose.r)  # (N, 6, 3) in B, U joint to S joint
    home = leg_vectors(g, g.home_translation, np.eye(3))  # (6, 3)
    in_platform = np.einsum("nji,nkj->nki", fk.pose.r, legs)  # the leg in P

    def angle(v: np.ndarray) -> np.ndarray:
        cross = np.linalg.norm(np.cross(v, home[None]), axis=-1)
        return np.degrees(np.arctan2(cross, np.einsum("nki,ki->nk", v, home)))

    mine = np.stack([angle(legs).max(axis=0), angle(in_platform).max(axis=0)])
    assert np.all(mine >= 10.0)  # the derivation's premise (measured 17-29 deg)
    np.testing.assert_allclose(joint_angles_deg(g, ws), mine, rtol=0, atol=5e-13)
    assert np.all(mine <= MAX_JOINT_ANGLE_DEG)


def _variant(text: str, change) -> object:
    tables = copy.deepcopy(tomllib.loads(text))
    change(tables)
    return loads_design(toml_text(tables))


def _move_f4_base_near_c1(t):
    """Fine leg 4's U joint 30 mm from coarse leg 1's: the two axes pass within 30 mm
    of each other at home (their segments' ends are that close), MIN_LEG_CLEARANCE is
    90 mm."""
    c1, f4 = t["legs"][0], t["legs"][3]
    f4["base_joint"] = [c1["base_joint"][0] + 0.03, c1["base_joint"][1], 0.0]


def _set(**kw):
    def change(t):
        if "home_height" in kw:
            t["geometry"]["home_height"] = kw["home_height"]
        if "stroke" in kw:
            t["actuators"]["coarse_stroke"] = [-kw["stroke"], kw["stroke"]]

    return change


@pytest.mark.parametrize(
    ("change", "reason"),
    [
        (_move_f4_base_near_c1, "leg clearance"),
        # 10 mm high: the fine legs lie nearly flat, and at the roll and pitch test
        # orientations no platform origin gives them their home lengths (Newton stalls
        # with 1.4 and 4.7 mm left)
        (_set(home_height=0.01), "adjustment"),
        # +-4 mm of coarse stroke: the tilted test orientations need 12 to 18 mm more
        (_set(stroke=0.004), "test orientations"),
        # +-300 mm: the traversal's 2 mm grid would have 540 000 boundary points
        (_set(stroke=0.3), "workspace"),
        # +-60 mm: the forward kinematics meets a singular pose at the stroke's corners
        (_set(stroke=0.06), "workspace"),
        # +-40 mm on 0.25 m legs: the legs turn by up to 36 deg, beyond the 30 deg cone
        (_set(home_height=0.25, stroke=0.04), "joint angles"),
        # +-30 mm at 0.3 m: the workspace reaches the test orientations and the cone
        # holds, but the pitch-yaw quadrilateral's edge leaves it (0.2 to 0.3 mm beyond
        # coarse leg 1's stroke end)
        (_set(home_height=0.3, stroke=0.03), "test paths"),
    ],
)
def test_rejection_names_what_a_bad_design_fails(generated_0_text, change, reason):
    """Each reason of psm.design.generate.rejection on a design built by hand from the
    committed generated design (tests/data/generated_0.toml, kept as it is), one thing
    changed; every one of them passes psm's own design checks."""
    assert rejection(loads_design(generated_0_text)) is None
    assert rejection(_variant(generated_0_text, change)) == reason


def test_a_bad_seed_is_refused():
    for seed in (-1, 1.5, True):
        with pytest.raises(DesignError, match="seed"):
            generate(seed)  # type: ignore[arg-type]
