"""Bricard's mechanism (IFToMM A04, psm.bricard) and the claim harness.bricard: the
generated URDF against the benchmark's geometry, the mobility from each engine's closure
Jacobian, the closed-loop mass against a hand computation, the energy's convergence with
the step, and each agreement part of the gate failing when one side is perturbed beyond
its tolerance (validation/gates.toml).

The runs here are 2 s long (the claim's are 10 s): the first 2 s hold the first swing,
enough for the integrator's order and for the gates' parts, at a fifth of the cost.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from psm import bricard
from psm.design import reference_design
from psm.engines import pinocchio_loop, pybullet_loop
from psm.urdf import check_urdf, read_closures
from psm.validation import claims_bricard as cb
from psm.validation import three_way
from psm.validation.context import Context
from psm.validation.gates import agreement_part, load_gates

ENGINES = ("pinocchio", "mujoco", "pybullet") if three_way.mujoco_installed() else (
    "pinocchio", "pybullet")  # fmt: skip
DT = 1e-3
SHORT = 2.0


@pytest.fixture(scope="module")
def urdf(tmp_path_factory):
    return bricard.write_urdf(tmp_path_factory.mktemp("bricard") / "bricard_a04.urdf")


@pytest.fixture(scope="module")
def measured(urdf):
    return cb.measure(urdf, DT, ENGINES, duration=SHORT)


@pytest.fixture(scope="module")
def gate():
    return load_gates()["harness.bricard"]


def _status(gate, measured):
    deviation, _ = cb.judge(measured)
    return agreement_part(gate, deviation, "")["status"], deviation


# ------------------------------------------------------------------------ the model


def test_urdf_joints_sit_on_the_cube_corners_with_their_axes(urdf):
    """Pinocchio's joint placements at q = 0 are the benchmark's points and axes (table
    of psm.bricard), and each axis is perpendicular to both bars it joins (the ground
    being the bar from P6 to P1)."""
    m = pinocchio_loop.LoopModel(urdf, bricard.GRAVITY).model
    d = m.createData()
    pin.computeJointJacobians(m, d, pin.neutral(m))
    for k, name in enumerate(bricard.JOINTS):
        jid = m.getJointId(name)
        np.testing.assert_allclose(d.oMi[jid].translation, bricard.POINTS[k], atol=1e-15)
        jac = pin.getJointJacobian(m, d, jid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        axis = jac[3:, m.joints[jid].idx_v]
        np.testing.assert_allclose(np.abs(axis), np.abs(bricard.AXES[k]), atol=1e-15)
    bars = np.roll(bricard.POINTS, -1, axis=0) - bricard.POINTS  # bar k from P_k to P_k+1
    for k in range(6):
        for bar in (bars[k - 1], bars[k]):
            assert abs(bricard.AXES[k] @ bar) == 0.0, (k, bar)
    assert all(np.linalg.norm(b) == bricard.ROD_LENGTH for b in bars)


def test_urdf_loads_in_yourdfpy_and_carries_two_closures(urdf):
    check_urdf(urdf)  # yourdfpy's tree validation, then the closures read back
    closures = read_closures(urdf, require_legs=False)
    assert [c.name for c in closures] == list(bricard.CLOSURES)
    assert {(c.link1, c.link2) for c in closures} == {(bricard.RODS[-1], bricard.GROUND)}


def test_closures_are_two_points_on_the_j6_axis():
    (_, r1, g1), (_, r2, g2) = bricard.closure_points()
    np.testing.assert_array_equal(g1, bricard.POINTS[5])
    np.testing.assert_array_equal(np.cross(g2 - g1, bricard.AXES[5]), np.zeros(3))
    np.testing.assert_array_equal(r1 + bricard.POINTS[4], g1)  # rod5 frame at P5
    np.testing.assert_array_equal(r2 + bricard.POINTS[4], g2)


# ----------------------------------------------------------------- mobility and mass


@pytest.mark.parametrize("engine", ENGINES)
def test_each_engine_finds_one_degree_of_freedom(measured, engine):
    jac, _ = measured.matrices[engine]
    assert jac.shape == (6, 5)
    s = np.linalg.svd(jac, compute_uv=False)
    assert cb.mobility(jac) == 1
    assert s[-2] > 0.4 and s[-1] < 1e-14  # the gap the rank threshold falls in


def test_a_generic_axis_leaves_no_degree_of_freedom(tmp_path):
    """Tilting J3's axis off x (the loop still closes at q = 0: axes do not move the
    start pose) makes a generic 6R loop, rigid: the same rank test finds 0."""
    head, tail = bricard.build_urdf().split('<joint name="J3"', 1)
    assert '<axis xyz="1.0 0.0 0.0"/>' in tail
    tilted = "0.9950371902099893 0.09950371902099893 0.0"  # (1, 0.1, 0) normalized
    tail = tail.replace('<axis xyz="1.0 0.0 0.0"/>', f'<axis xyz="{tilted}"/>', 1)
    path = tmp_path / "generic.urdf"
    path.write_text(head + '<joint name="J3"' + tail, encoding="utf-8")
    jac, _ = pinocchio_loop.LoopModel(path, bricard.GRAVITY).matrices({}, list(bricard.JOINTS))
    assert cb.mobility(jac) == 0
    with pybullet_loop.LoopModel(path, bricard.GRAVITY, DT) as pbm:
        assert cb.mobility(pbm.matrices({}, list(bricard.JOINTS))[0]) == 0


#: The benchmark's start pose, written here from the A04 specification (the two public
#: drivers of docs/engines.md), not read from psm.bricard: joint points [m] and axes.
SPEC_POINTS = np.array([[0, 0, 0], [1, 0, 0], [1, -1, 0], [1, -1, 1], [0, -1, 1], [0, 0, 1]], float)
SPEC_AXES = np.array([[0, 1, 0], [0, 0, 1], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 0, 0]], float)
#: Rods of the specification: 1 kg, 1 m, square section 0.1 m.
SPEC_MASS, SPEC_LENGTH, SPEC_SIDE = 1.0, 1.0, 0.1


def _spec_inertia(e):
    """A square-section bar about its centre: m (l^2 + a^2) / 12 across, m a^2 / 6 along."""
    across = SPEC_MASS * (SPEC_LENGTH**2 + SPEC_SIDE**2) / 12.0
    along = SPEC_MASS * SPEC_SIDE**2 / 6.0
    return across * (np.eye(3) - np.outer(e, e)) + along * np.outer(e, e)


def test_the_model_is_the_specification():
    """psm.bricard's table against the specification written in this test."""
    np.testing.assert_array_equal(bricard.POINTS, SPEC_POINTS)
    np.testing.assert_array_equal(bricard.AXES, SPEC_AXES)
    assert (bricard.ROD_MASS, bricard.ROD_LENGTH, bricard.CROSS_SECTION) == (
        SPEC_MASS, SPEC_LENGTH, SPEC_SIDE,
    )  # fmt: skip
    for k in range(5):
        e = SPEC_POINTS[k + 1] - SPEC_POINTS[k]
        np.testing.assert_allclose(bricard.rod_inertia(e), _spec_inertia(e), rtol=1e-15)


def _hand_reduced_mass(rates):
    """Kinetic energy x 2 of the rods at joint rates ``rates`` at the start pose, by hand
    from the specification: rod k turns at the sum of the joint rates up to k about their
    axes; its centre moves at sum_j (w_j a_j) x (c - P_j)."""
    total = 0.0
    for k in range(5):
        centre = 0.5 * (SPEC_POINTS[k] + SPEC_POINTS[k + 1])
        omega = sum(rates[j] * SPEC_AXES[j] for j in range(k + 1))
        v = sum(np.cross(rates[j] * SPEC_AXES[j], centre - SPEC_POINTS[j])
                for j in range(k + 1))  # fmt: skip
        e = (SPEC_POINTS[k + 1] - SPEC_POINTS[k]) / SPEC_LENGTH
        total += SPEC_MASS * v @ v + omega @ _spec_inertia(e) @ omega
    return total


def test_reduced_mass_matches_a_hand_computation(measured):
    """The null vector (1, -1, 1, -1, 1) keeps P6 of rod 5 still (the loop closes), and
    the engines' s^T M s equals twice the kinetic energy computed by hand at these rates
    (round-off of the engines' CRBA and of the null-space projection, a sum of ~30
    products of order one: 1e-14 relative, ~45 eps)."""
    rates = np.array([1.0, -1.0, 1.0, -1.0, 1.0])
    tip = sum(np.cross(rates[j] * bricard.AXES[j], bricard.POINTS[5] - bricard.POINTS[j])
              for j in range(5))  # fmt: skip
    np.testing.assert_array_equal(tip, np.zeros(3))
    ref = _hand_reduced_mass(rates)
    for engine, (jac, mass) in measured.matrices.items():
        s = np.linalg.svd(jac)[2][-1]
        np.testing.assert_allclose(s / s[0], rates, atol=1e-14, err_msg=engine)
        np.testing.assert_allclose(cb.reduced_mass(jac, mass), ref, rtol=1e-14, err_msg=engine)


# ------------------------------------------------------------------------- energy


@pytest.mark.parametrize("engine", [e for e in ENGINES if e in cb.FIRST_ORDER])
def test_energy_variation_halves_with_the_step(measured, engine):
    """Semi-implicit Euler is first order: halving the step halves the energy variation
    (observed order within 0.1 of 1; the O(dt^2) term moves it by ~1e-2 here), and the
    variation stays below 1 % of the energy exchanged (gravity's potential swings by
    ~4.6 J): a first-order method errs by about dt omega of it per swing, omega ~ 2.5
    rad/s (P3's z period 2.5 s), 2.5e-3 at dt = 1e-3 s; 1 % leaves a factor 4."""
    d1 = np.max(np.abs(measured.runs[engine].energy - measured.runs[engine].energy[0]))
    d2 = np.max(np.abs(measured.half[engine].energy - measured.half[engine].energy[0]))
    swing = np.ptp(measured.runs[engine].potential)
    assert abs(np.log2(d1 / d2) - 1.0) < 0.1, (d1, d2)
    assert d1 < 0.01 * swing, (d1, swing)


def test_energy_is_exchanged_not_constant(measured):
    """The run moves (a start at an equilibrium would make the energy test empty): the
    potential swings by more than 1 J in 2 s."""
    for engine, run in measured.runs.items():
        assert np.ptp(run.potential) > 1.0, engine
        assert np.ptp(run.point[:, 0]) > 1.0, engine  # P3's x swings from 1 to near -1


# -------------------------------------------------------------- the gate, perturbed


def test_unperturbed_parts_pass(gate, measured):
    status, deviation = _status(gate, measured)
    assert status == ("pass" if "mujoco" in ENGINES else "not judged"), deviation


def test_dof_part_fails_with_a_rigid_loop(gate, measured):
    """Pinocchio's Jacobian replaced by one of full column rank (a generic loop): DOF 0,
    deviation 1 against the tolerance 0."""
    jac, mass = measured.matrices["pinocchio"]
    rigid = jac + np.outer(np.eye(6)[0], np.eye(5)[0]) * 1e-3  # breaks the null vector
    assert cb.mobility(rigid) == 0
    bad = replace(measured, matrices={**measured.matrices, "pinocchio": (rigid, mass)})
    status, deviation = _status(gate, bad)
    assert deviation["dof"] == 1.0 and status == "fail"


def test_mass_part_fails_on_a_perturbed_mass_matrix(gate, measured):
    """PyBullet's tree mass matrix 1e-11 relative too large: the reduced mass moves by
    1e-11 relative, ten times the 1e-12 tolerance."""
    jac, mass = measured.matrices["pybullet"]
    bad = replace(measured, matrices={**measured.matrices, "pybullet": (jac, mass * (1 + 1e-11))})
    status, deviation = _status(gate, bad)
    assert deviation["mass_matrix"] == pytest.approx(1e-11, rel=1e-3)
    assert status == "fail"


@pytest.mark.parametrize("engine", sorted(cb.FIRST_ORDER))
def test_energy_part_fails_on_a_drift_the_step_does_not_explain(gate, measured, engine):
    """A loss of 0.02 J/s added to an engine's energy at both steps (a dissipation that
    does not shrink with the step): it survives the first-order extrapolation whole
    (0.04 J after 2 s), against a first-order variation of ~1e-2 J: the ratio goes far
    above 0.1."""
    if engine not in measured.runs:
        pytest.skip(f"{engine} not installed")
    runs, half = dict(measured.runs), dict(measured.half)
    for out in (runs, half):
        r = out[engine]
        out[engine] = r._replace(energy=r.energy - 0.02 * r.times)
    bad = replace(measured, runs=runs, half=half)
    status, deviation = _status(gate, bad)
    assert deviation[f"energy_{engine}"] > 0.3 and status == "fail"


def test_p3_part_fails_on_a_shifted_trajectory(gate, measured):
    """PyBullet's P3 shifted by twice the sum of its and Pinocchio's step errors (at
    both steps, so its own step error stays): the ratio to the step errors exceeds 1."""
    errors = {e: cb.step_error(measured.runs[e], measured.half[e]) for e in measured.runs}
    shift = np.array([2.0 * (errors["pybullet"] + max(errors.values())), 0.0, 0.0])
    runs, half = dict(measured.runs), dict(measured.half)
    for out in (runs, half):
        out["pybullet"] = out["pybullet"]._replace(point=out["pybullet"].point + shift)
    bad = replace(measured, runs=runs, half=half)
    status, deviation = _status(gate, bad)
    assert deviation["p3"] > 1.0 and status == "fail"


def test_without_mujoco_nothing_fails(gate, measured):
    """MuJoCo absent: its parts are not judged, the others still are."""
    keep = [e for e in measured.runs if e != "mujoco"]
    bad = replace(
        measured,
        matrices={e: measured.matrices[e] for e in keep},
        runs={e: measured.runs[e] for e in keep},
        half={e: measured.half[e] for e in keep},
    )
    status, deviation = _status(gate, bad)
    assert deviation["energy_mujoco"] is None
    assert status == "not judged"


def test_claim_without_mujoco_is_not_judged_but_computed(tmp_path, monkeypatch):
    """The claim as the runner calls it, MuJoCo made absent: Pinocchio's and PyBullet's
    values are there, MuJoCo's is None with the reason, and the record is a finding whose
    agreement part is not judged (not failed)."""
    monkeypatch.setattr(three_way, "mujoco_installed", lambda: False)
    ctx = Context(design=reference_design(), out_dir=tmp_path, quick=True, verbose=False)
    try:
        record = cb.bricard_a04(ctx)
    finally:
        ctx.close()
    assert record.values["mujoco"] is None and three_way.NOT_INSTALLED in record.detail
    assert record.values["pinocchio"] > 0.0 and record.values["pybullet"] > 0.0
    assert record.status == "finding" and record.agreement["status"] == "not judged"
    assert not record.gate_failed()
    assert (tmp_path / record.figure).is_file()


# --------------------------------------------------- the benchmark's reference plot


def test_reference_file_reads_as_the_published_start_and_ranges():
    """The digitized reference (psm.bricard.reference_p3) against facts that do not come
    from psm's engines: the motion starts at rest at (1, -1, 0), so z = 0 is a turning
    point it returns to every half period: z's largest reading lies within 1 px (4.2e-3
    m: the run centre's 0.5 px and the rendering's 0.5 px of gates.toml) of 0, and no
    reading is above it by more; x stays within (-1, 1) and passes +-0.9 (points within 3
    px of the frame, 0.0126 m of +-1, and where the y curve borders x's at x = -1 are not
    read); z stays within (-0.5, 0) and y within (-1, -0.85) to the same pixel; every
    point lies inside the 10 s, in time order per component."""
    ref = bricard.reference_p3()
    px = 1.0 / ref.px_per_m
    assert (ref.px_per_s, ref.px_per_m) == (62.0, 238.0)
    for k in "xyz":
        pts = ref.points[k]
        assert len(pts) > 50, k
        assert np.all(np.diff(pts[:, 0]) > 0) and pts[0, 0] > 0 and pts[-1, 0] < 10.0
    x, y, z = (ref.points[k][:, 1] for k in "xyz")
    assert abs(z.max()) <= px
    assert -1.0 < x.min() < -0.9 and 0.9 < x.max() < 1.0
    assert z.min() > -0.5 - px and y.min() > -1.0 - px and y.max() < -0.85


#: The points a quadratic through each point's neighbours is fitted to, in steps of the
#: digitizer's 4 columns (0.0645 s): both sides inside a run of points, and for the
#: second and the last-but-one point of a run one side with one point, so each point
#: but a run's first and last is checked. At the ends of a run (where the digitizer
#: dropped the columns of a crossing) a mislabelled point lies where the two curves meet,
#: within their separation one step away: not what this test can see.
NEIGHBOURS = ((-2, -1, 1, 2), (-1, 1, 2), (-2, -1, 1))


def _lagrange_sum(offsets):
    """Sum of |weights| of the quadratic through ``offsets`` evaluated at 0."""
    w = np.linalg.solve(
        np.vander(np.array(offsets, float), 3).T @ np.vander(np.array(offsets, float), 3),
        np.vander(np.array(offsets, float), 3).T,
    )[-1]
    return float(np.abs(w).sum())


def _smooth_worst(ref):
    """Per component, each checked point's worst distance [px] to the least-squares
    quadratic through its neighbours, over the bound (below): at most 1 when smooth."""
    step = 4.0 / ref.px_per_s
    out = {}
    for k, pts in ref.points.items():
        t, v = pts.T
        idx = np.round((t - t[0]) / step).astype(int)
        at = {int(j): i for i, j in enumerate(idx)}
        worst = 0.0
        for i, j in enumerate(idx):
            for offsets in NEIGHBOURS:
                if all(j + o in at for o in offsets):
                    nb = [at[j + o] for o in offsets]
                    fit = np.polyfit(t[nb] - t[i], v[nb], 2)
                    err = abs(np.polyval(fit, 0.0) - v[i]) * ref.px_per_m
                    bound = 0.5 * (1.0 + _lagrange_sum(offsets)) + 0.03
                    worst = max(worst, err / bound)
                    break
        out[k] = worst
    return out


def test_reference_points_lie_on_smooth_curves():
    """Each digitized point against the quadratic through its neighbours of the same
    component (:data:`NEIGHBOURS`): a point of the wrong component or misread would sit
    off it. The bound: each reading's centre errs by up to 0.5 px (the gate's
    reading_centre_px; the axes' scale errors are smooth, affine in t and v, and the
    quadratic absorbs them exactly), the fit's value at the point by 0.5 px times the sum
    of its |weights| (5/3 for (-2, -1, 1, 2), 5/3 for (-1, 1, 2)), the point itself by
    0.5 px; the curve's third and fourth derivatives over +-2 steps add ~A (w h)^3 / 6
    with A ~ 238 px, w ~ 2.5 rad/s (z's and y's 2.5 s period), h = 0.065 s: 0.03 px. The
    same check fails when one point is moved by 10 px (the second half)."""
    ref = bricard.reference_p3()
    worst = _smooth_worst(ref)
    assert all(w <= 1.0 for w in worst.values()), worst
    for k in "xyz":
        for i in (3, len(ref.points[k]) // 2):
            moved = {c: p.copy() for c, p in ref.points.items()}
            moved[k][i, 1] += 10.0 / ref.px_per_m
            bad = _smooth_worst(bricard.Reference(moved, ref.px_per_s, ref.px_per_m))
            assert bad[k] > 1.0, (k, i, bad[k])


def test_a_malformed_reference_file_is_refused_by_name(tmp_path, monkeypatch):
    """A row with an unknown component, and a file without its scale line: a DesignError
    naming the file (and the line), not a KeyError or a silent skip."""
    from psm.errors import DesignError

    good = bricard.resources.files("psm").joinpath(bricard.REFERENCE_FILE).read_text()
    monkeypatch.setattr(bricard.resources, "files", lambda _: tmp_path)
    (tmp_path / bricard.REFERENCE_FILE).write_text(good + "1.0,w,0.5\n")
    with pytest.raises(DesignError, match=r"bricard_a04_p3\.csv:"):
        bricard.reference_p3()
    (tmp_path / bricard.REFERENCE_FILE).write_text(good.replace("# scale:", "# none:"))
    with pytest.raises(DesignError, match="scale"):
        bricard.reference_p3()


def test_reference_distance_is_the_pixel_distance_to_the_curve():
    """reference_distances on a curve written here: P3 = (t, 0, 0) against points on it
    and 3 px off it, perpendicularly in the plot's pixels (62 px/s, 238 px/m: the line's
    slope in pixels is 238/62; a point offset by d along its normal is at distance d; the
    curve is drawn every 5e-4 s, 0.031 px, so the distance is exact to 0.02 px)."""
    times = np.arange(0.0, 10.0 + 1e-9, 0.01)
    run = bricard.Run(times, np.column_stack([times, 0 * times, 0 * times]), times, times, 0.0, 0)
    normal = np.array([-238.0, 62.0]) / np.hypot(238.0, 62.0)  # (t px, x px)
    on = np.array([[2.0, 2.0], [5.0, 5.0]])
    off = on + 3.0 * normal / np.array([62.0, 238.0])
    pts = {"x": np.vstack([on, off]), "y": np.array([[1.0, 0.0]]), "z": np.array([[1.0, 0.0]])}
    d = cb.reference_distances(run, bricard.Reference(pts, 62.0, 238.0))
    np.testing.assert_allclose(d["x"], [0, 0, 3, 3], atol=0.02)
    late = {**pts, "x": np.array([[9.95, 9.95]])}  # within END_MARGIN of the end: left out
    assert cb.reference_distances(run, bricard.Reference(late, 62.0, 238.0))["x"].size == 0
    np.testing.assert_allclose(d["y"], [0.0], atol=0.02)


def test_reference_part_fails_on_a_slower_period(gate, measured):
    """Every engine's P3 played 1.2 % slow at both steps (t -> 1.012 t; the engines move
    together, so the pairwise p3 part and each engine's own step error stay within their
    gates, and only the reference can see it): the reference part fails, the others pass,
    and the unperturbed runs pass it. 1.2 % is chosen to put the deviation between one
    and one and a half times the tolerance (over these 2 s the lag reaches 0.023 s, 1.4
    px in time, against reading resolutions of 0.7-1.5 px), so that a gate loosened by
    half fails this test."""
    tol = gate.agreement_tol("reference")
    _, deviation = _status(gate, measured)
    assert deviation["reference"] <= tol
    runs, half = dict(measured.runs), dict(measured.half)
    for out in (runs, half):
        for e, r in out.items():
            slow = np.column_stack(
                [np.interp(r.times / 1.012, r.times, r.point[:, k]) for k in range(3)]
            )
            out[e] = r._replace(point=slow)
    status, bad = _status(gate, replace(measured, runs=runs, half=half))
    assert tol < bad["reference"] < 1.5 * tol and status == "fail"
    others = {k: v for k, v in bad.items() if k != "reference"}
    assert agreement_part(gate, {**others, "reference": 0.0}, "")["status"] != "fail"
