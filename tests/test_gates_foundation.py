"""The agreement gates of the kinematics, workspace, adjustment, harness, dynamics,
transmissibility and feedforward-variant claims fail when one side of the comparison is
perturbed beyond the gate's tolerance (and pass unperturbed).

Each test perturbs one source only: an engine adapter the claim calls (Pinocchio's
platform pose, PyBullet's settled pose or mass matrix), an engine result the claim reads
(a run or the orientations reached: a Need's result, put in place by
``Context.override``), a memoized result (a linearization, Pinocchio's exact matrices:
``ctx.memo``) or the analytic side's own function; the docstring derives the size of the
perturbation against the tolerance of ``validation/gates.toml``, and the test checks the
deviation of the perturbed source, not only the status. One quick context serves the
module; every result is restored (``perturb.restored``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from perturb import drop, memo_keys, overridden, perturbed, restored, result
from psm.engines.pybullet import PyBulletModel
from psm.model.appendix_a import idealize
from psm.model.rotations import exp_so3, rotation_base_from_platform, rpy_from_rotation
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.validation import claims_adjustment as ca
from psm.validation import claims_dynamics as cd
from psm.validation import claims_feedforward as cf
from psm.validation import claims_feedforward_time as cft
from psm.validation import claims_harness as ch
from psm.validation import claims_kinematics as ck
from psm.validation import claims_transmissibility as ct
from psm.validation import claims_workspace as cw
from psm.validation import runs
from psm.validation.context import Context
from psm.validation.dynamics_cases import _pose_case, _state_space, pose_case
from psm.validation.work import memo_key


@pytest.fixture(scope="module")
def ctx(tmp_path_factory, reference):
    c = Context(design=reference, out_dir=tmp_path_factory.mktemp("foundation"), quick=True,
                verbose=False)  # fmt: skip
    yield c
    c.close()


def _tilted(r, offset):
    """Rotations ``r`` whose roll, pitch and yaw are each ``offset`` [rad] larger."""
    return rotation_base_from_platform(rpy_from_rotation(r) + offset)


# --------------------------------------------------------------------------------------
# kinematics


def test_jacobian_fd_fails_on_a_perturbed_analytic_jacobian(ctx, monkeypatch):
    """The analytic J_lp 1e-7 relative too large (central differences untouched): the
    difference is 1e-7 of its largest entry, against the 1e-8 tolerance (unperturbed
    7e-11)."""
    assert ck.jacobian_fd(ctx).status == "pass"
    real = ck.jacobians

    def off(g, t, r):
        j_lp, j_lb = real(g, t, r)
        return j_lp * (1 + 1e-7), j_lb

    monkeypatch.setattr(ck, "jacobians", off)
    record = ck.jacobian_fd(ctx)
    assert record.status == "fail" and record.gate_failed()
    assert record.extra["J_lp"] == pytest.approx(1e-7, rel=1e-2)
    assert record.extra["J_lb"] < 1e-9  # the other Jacobian untouched


def test_schur_identity_fails_on_a_perturbed_inverse(ctx, monkeypatch):
    """J_lp^-1 (the side J_theta_f and J_theta_c are read from) 1e-9 relative too large,
    the Schur complements (built from J_lp) untouched: J_theta = S^-1 is off by 1e-9,
    against the 1e-11 tolerance (unperturbed ~1e-15); the determinant identities, which
    do not use the inverse, stay at round-off."""
    from psm.model.kinematics import Partition

    assert ck.schur_identity(ctx).status == "pass"
    real = ck.partition

    def off(g, t, r, **kw):
        p = real(g, t, r, **kw)
        return Partition(j_lp=p.j_lp, j_lb=p.j_lb, j_lp_inv=p.j_lp_inv * (1 + 1e-9))

    monkeypatch.setattr(ck, "partition", off)
    record = ck.schur_identity(ctx)
    assert record.status == "fail"
    assert record.extra["J_theta_f = S_f^-1"] == pytest.approx(1e-9, rel=1e-3)
    assert record.extra["J_theta_c = S_c^-1"] == pytest.approx(1e-9, rel=1e-3)
    assert record.extra["det J_lp = det N_c det S_f"] < 1e-13


def test_fk_pinocchio_fails_on_a_shifted_engine_pose(ctx, monkeypatch):
    """Pinocchio's platform origin read 1e-10 m off along x (its configurations
    untouched): the position difference is 1e-10 m, ten times the 1e-11 tolerance
    (unperturbed ~1e-15 m); the rotation difference stays at round-off."""
    assert ck.fk_pinocchio(ctx).status == "pass"
    real = ctx.pinocchio.platform_pose

    def shifted(q):
        t, r = real(q)
        return t + np.array([1e-10, 0.0, 0.0]), r

    monkeypatch.setattr(ctx.pinocchio, "platform_pose", shifted)
    record = ck.fk_pinocchio(ctx)
    assert record.status == "fail" and record.gate_failed()
    assert record.extra["position_m"] == pytest.approx(1e-10, rel=1e-3)
    assert record.extra["rotation_rad"] < 1e-12


# --------------------------------------------------------------------------------------
# workspace and adjustment


#: Per engine: the rotation offset [rad] of the perturbation, 14 times the gate's
#: tolerance (Pinocchio 4.1e-8 deg = 7.2e-10 rad, PyBullet 4.1e-6 deg = 7.2e-8 rad).
OFFSET_RAD = {"pinocchio": 1e-8, "pybullet": 1e-6}


@pytest.mark.parametrize("engine", ["pinocchio", "pybullet"])
def test_workspace_limits_agreement_fails_on_a_tilted_engine(ctx, monkeypatch, engine):
    """One engine's platform rotation read with roll, pitch and yaw each larger by
    OFFSET_RAD (Pinocchio 1e-8 rad, PyBullet 1e-6 rad: 5.7e-7 and 5.7e-5 deg, 14 times
    their tolerances of 4.1e-8 and 4.1e-6 deg). A constant offset moves every angle of
    the traversal (Pinocchio) or of the extreme points (PyBullet) by itself, so each of
    the six limits moves by exactly it (unperturbed 1e-13..3e-12 deg): all six agreement
    parts fail for that engine; the other engine and the analytic limits (the paper
    part) are untouched."""
    before = {r.id: r for r in cw.workspace_limits(ctx)}
    assert len(before) == 6
    assert all(r.agreement["status"] == "pass" and not r.gate_failed() for r in before.values())
    offset = OFFSET_RAD[engine]
    if engine == "pinocchio":
        real = ctx.pinocchio.platform_pose

        def tilted(q):
            t, r = real(q)
            return t, _tilted(r, offset)

        monkeypatch.setattr(ctx.pinocchio, "platform_pose", tilted)
    else:
        # every PyBullet model the claim opens (ctx.fixed_pybullet: a fresh one per use)
        real_settle = PyBulletModel.settle

        def tilted_settle(model, coarse, **kw):
            s = real_settle(model, coarse, **kw)
            return replace(s, r=_tilted(s.r, offset))

        monkeypatch.setattr(PyBulletModel, "settle", tilted_settle)
    after = cw.workspace_limits(ctx)
    other = "pybullet" if engine == "pinocchio" else "pinocchio"
    assert len(after) == 6
    for r in after:
        assert r.agreement["status"] == "fail" and r.gate_failed(), r.id
        assert r.agreement["deviation"][engine] == pytest.approx(np.degrees(offset), rel=1e-4)
        assert r.agreement["deviation"][other] < 1e-10
        assert r.status == before[r.id].status == "reproduced"
        assert r.values["analytic"] == before[r.id].values["analytic"]


@pytest.mark.parametrize("engine", ["pinocchio", "pybullet"])
def test_adjustment_error_max_agreement_fails_on_a_rotated_engine(ctx, engine):
    """Every orientation one engine reached, rotated by OFFSET_RAD about the platform x
    axis (Pinocchio 1e-8 rad, PyBullet 1e-6 rad): its angle to the analytic one becomes
    the offset, 5.7e-7 or 5.7e-5 deg, 14 times the tolerance (4.1e-8, 4.1e-6 deg;
    unperturbed 5e-13 and 4e-12 deg). The engine's records (the rotations it reached
    along each path, a Need per path) are perturbed, the paths' runs and angle errors
    rebuilt from them, and all restored."""
    record = ca.error_max(ctx)
    assert record.agreement["status"] == "pass" and not record.gate_failed()
    offset = OFFSET_RAD[engine]
    tilt = exp_so3(np.array([offset, 0.0, 0.0]))
    with restored(ctx):
        for i in range(len(ctx.trajectories)):
            need = ca.reached(ctx, i, engine)
            ctx.override(need, ctx.result(need) @ tilt)
        drop(ctx, ca._runs)
        record = ca.error_max(ctx)
        other = "pybullet" if engine == "pinocchio" else "pinocchio"
        assert record.agreement["status"] == "fail" and record.gate_failed()
        assert record.agreement["deviation"][engine] == pytest.approx(np.degrees(offset), rel=1e-4)
        assert record.agreement["deviation"][other] < 1e-10


def test_gradient_vs_newton_fails_when_the_gradient_solution_moves(ctx, monkeypatch):
    """The gradient method's platform origin reported 10 um off along x, its fine
    residual (hence the bound) as it was. The bound is at most 4.4e-6 m over the
    targets ((|d_f(t_g)| + |d_f(t_n)|) / sigma_min(N_f), residuals up to sqrt(3) 1e-6 m,
    sigma_min >= 0.53) and the solutions differ by at most 2.0e-6 m, so every ratio
    becomes at least (1e-5 - 2.0e-6) / 4.4e-6 = 1.8 (a target where both residuals are
    zero: infinite), beyond the 1.0001 tolerance (unperturbed 0.995)."""
    assert ca.gradient_vs_newton(ctx).status == "pass"
    real = ca.adjust

    def moved(g, rpy, **kw):
        a = real(g, rpy, **kw)
        if kw.get("method") == "gradient":
            return replace(a, t=a.t + np.array([1e-5, 0.0, 0.0]))
        return a

    monkeypatch.setattr(ca, "adjust", moved)
    record = ca.gradient_vs_newton(ctx)
    assert record.status == "fail" and record.gate_failed()
    assert record.values["analytic"] > 1.8
    # without the home orientation (both solvers exact there: bound zero, ratio infinite)
    # the worst ratio is finite and meets the estimate above
    targets = ca._all_targets(ctx)
    monkeypatch.setattr(ca, "_all_targets", lambda c: targets[np.any(targets != 0.0, axis=1)])
    record = ca.gradient_vs_newton(ctx)
    assert record.status == "fail"
    assert 1.8 < record.values["analytic"] < np.inf


def test_fine_residual_fails_when_pinocchio_parts_from_the_analytic_residual(ctx, monkeypatch):
    """Pinocchio's fine displacements read 1e-11 m larger (its configurations untouched):
    they differ from the analytic ones by 1e-11 m, ten times the 1e-12 m tolerance
    (unperturbed 4e-15 m); the paper part still holds (1e-11 m is far below eps). Read
    2e-6 m larger, the mechanism would need more than eps = 1e-6 m: not reproduced."""
    record = ca.fine_residual(ctx)
    assert record.status == "reproduced" and record.agreement["status"] == "pass"
    assert record.agreement["deviation"]["pinocchio"] < 1e-13
    assert record.values["pinocchio"] < 1e-6
    real = ctx.pinocchio.fine_positions
    with restored(ctx):
        for shift, status in ((1e-11, "reproduced"), (2e-6, "not reproduced")):
            monkeypatch.setattr(ctx.pinocchio, "fine_positions", lambda q, s=shift: real(q) + s)
            drop(ctx, ca.engine_fine_displacements)
            record = ca.fine_residual(ctx)
            assert record.agreement["status"] == "fail" and record.gate_failed()
            assert record.agreement["deviation"]["pinocchio"] == pytest.approx(shift, rel=1e-3)
            assert record.status == status


def test_fine_residual_is_the_mechanisms_not_the_stopping_test(ctx, monkeypatch):
    """The analytic inverse kinematics 1e-9 m off on every fine leg: the gradient method
    then stops on a residual the mechanism does not have. Pinocchio, which solves the
    URDF's closure, differs from it by 1e-9 m, beyond the 1e-12 m tolerance."""
    import psm.model.adjustment as adjustment

    real = adjustment.displacements

    def off(g, t, r):
        return real(g, t, r) + np.r_[0.0, 0.0, 0.0, 1e-9, 1e-9, 1e-9]

    with restored(ctx):
        # every adjustment this module memoizes, made again with the analytic side moved
        drop(ctx, ca._lengths, ca._runs, ca._gradient, ca.engine_fine_displacements)
        monkeypatch.setattr(adjustment, "displacements", off)
        try:
            record = ca.fine_residual(ctx)
            assert record.agreement["status"] == "fail"
            assert record.agreement["deviation"]["pinocchio"] == pytest.approx(1e-9, rel=1e-2)
        finally:
            monkeypatch.undo()


def test_the_finite_difference_step_is_read_from_gates_toml(ctx, tmp_path):
    """fd_step = 1e-3 instead of 1e-6: the truncation error h^2/6 |d'''| ~ h^2 / L^2 grows
    to ~1e-5 of the largest entry, beyond the 1e-8 tolerance, and the record names the
    step it used."""
    from psm.validation.gates import gates_path, load_gates

    text = gates_path().read_text(encoding="utf-8")
    assert "parameters = { fd_step = 1e-6 }" in text
    path = tmp_path / "gates.toml"
    path.write_text(text.replace("fd_step = 1e-6", "fd_step = 1e-3"), encoding="utf-8")
    shipped = ctx.gates
    assert ck.jacobian_fd(ctx).status == "pass"
    try:
        ctx.gates = load_gates(path)
        record = ck.jacobian_fd(ctx)
        assert record.status == "fail" and "(h = 0.001)" in record.detail
        assert record.values["analytic"] > 1e-7
    finally:
        ctx.gates = shipped


# --------------------------------------------------------------------------------------
# harness and dynamics


def test_mass_matrix_engines_fails_on_a_scaled_pybullet_matrix(ctx, monkeypatch):
    """PyBullet's mass matrices 1e-5 relative too large (Pinocchio's crba untouched):
    the largest difference is 1e-5 of the largest entry in every case, ten times the
    1e-6 tolerance (unperturbed 7e-11)."""
    assert ch.mass_matrix_engines(ctx).status == "pass"
    real = ch.pb_engine.mass_matrix

    def heavier(*args, **kw):
        m, names = real(*args, **kw)
        return m * (1 + 1e-5), names

    monkeypatch.setattr(ch.pb_engine, "mass_matrix", heavier)
    record = ch.mass_matrix_engines(ctx)
    assert record.status == "fail" and record.gate_failed()
    assert record.values["pybullet"] == pytest.approx(1e-5, rel=1e-3)
    assert all(v == pytest.approx(1e-5, rel=1e-3) for v in record.extra["cases"].values())


def test_appendix_a_ideal_fails_on_perturbed_pinocchio_leg_blocks(ctx, monkeypatch):
    """Pinocchio's exact leg blocks (M_a, M_ab, M_b') 1e-10 relative too large, the
    Appendix A side untouched: each block differs by 1e-10 of its largest entry, 100
    times the 1e-12 tolerance (unperturbed 3e-15)."""
    assert cd.appendix_a_ideal(ctx).status == "pass"
    real = cd.exact_leg_matrices

    def off(m, q):
        e = real(m, q)
        return replace(e, m_a=e.m_a * (1 + 1e-10), m_b=e.m_b * (1 + 1e-10),
                       m_ab=e.m_ab * (1 + 1e-10))  # fmt: skip

    monkeypatch.setattr(cd, "exact_leg_matrices", off)
    record = cd.appendix_a_ideal(ctx)
    assert record.status == "fail" and record.gate_failed()
    assert record.values["analytic"] == pytest.approx(1e-10, rel=1e-3)
    per = record.extra["per_orientation"]
    assert all(per[o][b] == pytest.approx(1e-10, rel=1e-3) for o in per for b in cd.BLOCKS)


def test_effective_mass_fails_on_a_perturbed_pinocchio_m_ef(ctx):
    """Pinocchio's exact reduced M_ef of the ideal variant 1e-10 relative too large at
    every orientation (memoized pose cases), Eq. 26 untouched: M_ef differs by 1e-10,
    100 times the 1e-12 tolerance (unperturbed 4e-15); M_efb and M_eb stay at
    round-off."""
    assert cd.effective_mass(ctx).status == "pass"
    variant = ("design", idealize(ctx.design).content_hash)
    keys = [k for k in memo_keys(ctx, _pose_case) if k[2] == variant and k[4] is None]
    assert len(keys) == len(TEST_ORIENTATIONS_DEG)
    with restored(ctx):
        for k in keys:
            case = ctx.memo[k]
            pe = case.pinocchio_exact
            ctx.memo[k] = replace(case, pinocchio_exact=replace(pe, m_ef=pe.m_ef * (1 + 1e-10)))
        record = cd.effective_mass(ctx)
        assert record.status == "fail" and record.gate_failed()
        assert record.values["analytic"] == pytest.approx(1e-10, rel=1e-3)
        per = record.extra["ideal_per_orientation"]
        assert all(per[o]["M_ef"] == pytest.approx(1e-10, rel=1e-3) for o in per)
        assert all(per[o][b] < 1e-13 for o in per for b in ("M_efb", "M_eb"))


# --------------------------------------------------------------------------------------
# transmissibility


def _scaled_outputs(ss, group, factor):
    """The state space with the rows of output ``group`` scaled by ``factor``."""
    rows = ss.output(group)
    c, d = ss.c.copy(), ss.d.copy()
    c[rows] *= factor
    d[rows] *= factor
    return replace(ss, c=c, d=d)


def test_engines_db_fails_on_a_perturbed_analytic_side(ctx):
    """The analytic singular values (exact matrices) 1e-6 relative too large at every
    orientation: 20 log10(1 + 1e-6) = 8.7e-6 dB against Pinocchio's, beyond the 1e-6 dB
    tolerance (unperturbed 9e-9 dB); PyBullet's part is untouched."""
    before = ct.engines_db(ctx)
    assert before.status == "pass"
    keys = memo_keys(ctx, ct._curves)
    assert len(keys) == len(TEST_ORIENTATIONS_DEG)
    with restored(ctx):
        for k in keys:
            c = ctx.memo[k]
            ctx.memo[k] = replace(c, exact=c.exact * (1 + 1e-6))
        record = ct.engines_db(ctx)
        assert record.status == "fail" and record.gate_failed()
        assert record.values["analytic"] == pytest.approx(20 * np.log10(1 + 1e-6), rel=1e-2)
        assert record.extra["pybullet_bound_ratio"] == before.extra["pybullet_bound_ratio"]


def test_engines_db_fails_on_a_perturbed_pybullet_run(ctx):
    """PyBullet's platform rotation 1 % larger over its whole run (base motion as it
    was): its identified G_P is 1 % (0.086 dB) larger, while the bound at the coherent
    points is 9e-4 dB and more (median 1.7e-3 dB: 4.5 standard errors of the H1 estimate
    plus the integrator's bias), so the ratio goes from 0.47 to ~0.086 / 9e-4 ~ 100,
    beyond the bound_ratio of 1; the analytic part is untouched."""
    before = ct.engines_db(ctx)
    assert before.status == "pass"
    rpy = ct.pybullet_orientations(ctx)[0]
    need = runs.passive(ctx, "pybullet", rpy)
    run = ctx.result(need)
    with overridden(ctx, need, replace(run, platform=1.01 * run.platform), dropping=(ct._curves,)):
        record = ct.engines_db(ctx)
        assert record.status == "fail" and record.gate_failed()
        assert record.extra["pybullet_bound_ratio"] > 10.0
        # a scale leaves the coherence as it was: the same points are judged, so the
        # ratio grew from the difference, not from points lost
        judged = "pybullet_points_judged"
        assert record.extra[judged] == before.extra[judged] > 0
        assert record.values["analytic"] == before.values["analytic"]


@pytest.mark.parametrize("side", ["pinocchio", "analytic"])
def test_feedthrough_fails_when_one_path_of_g_p_is_off(ctx, monkeypatch, side):
    """G_P at 1e9 Hz 1e-7 relative too large on one side only, Eq. 40's A_ft untouched:
    Pinocchio's linearization with its platform-rotation output rows scaled (memoized
    state spaces), or the analytic G_P per support wrench scaled. At 1e9 Hz G_P equals
    A_ft to 1.4e-10, so the entry of largest magnitude moves by 1e-7 of max |A_ft|: ten
    times the 1e-8 tolerance; the other path stays at 1.4e-10."""
    before = ct.feedthrough(ctx)
    assert before.status == "pass"
    with restored(ctx):
        if side == "pinocchio":
            for rpy in TEST_ORIENTATIONS_DEG:
                key = memo_key(_state_space, (pose_case(ctx, ctx.design, rpy), None))
                ctx.memo[key] = _scaled_outputs(ctx.memo[key], "platform", 1 + 1e-7)
        else:
            real = ct.tr.g_p_from_wrench
            monkeypatch.setattr(ct.tr, "g_p_from_wrench", lambda m, f: (1 + 1e-7) * real(m, f))
        try:
            record = ct.feedthrough(ctx)
        finally:
            monkeypatch.undo()
        other = "analytic" if side == "pinocchio" else "pinocchio"
        assert record.status == "fail" and record.gate_failed()
        assert record.values[side] == pytest.approx(1e-7, rel=1e-2)
        assert record.values[other] == before.values[other]


def test_mobile_base_factor_fails_on_a_perturbed_pinocchio_mobility(ctx):
    """Pinocchio's linearization (OSM) with its base-motion output rows 1e-5 relative
    too large: Y = -H_bf H_df^-1 and so v scale by 1 + 1e-5, against the analytic
    U22^-1 U21 on exact matrices: 1e-5 relative, ten times the 1e-6 tolerance
    (unperturbed 2.5e-11)."""
    before = ct.mobile_base_factor(ctx)
    assert before.status == "pass"
    rpy = TEST_ORIENTATIONS_DEG[0]
    args = (pose_case(ctx, ctx.design, rpy), None)
    saved = result(ctx, _state_space, args)
    with perturbed(ctx, _state_space, args, _scaled_outputs(saved, "base", 1 + 1e-5)):
        record = ct.mobile_base_factor(ctx)
        assert record.status == "fail" and record.gate_failed()
        assert record.values["pinocchio"] == pytest.approx(
            (1 + 1e-5) * before.values["pinocchio"], rel=1e-9
        )
        assert record.values["analytic"] == before.values["analytic"]
        # the deviation the gate judges: |v_a - v_p| / v_p over OSM and LSM
        assert record.extra["OSM"]["v_analytic"] / record.extra["OSM"]["v_pinocchio"] == (
            pytest.approx(1 - 1e-5, abs=1e-8)
        )


# --------------------------------------------------------------------------------------
# feedforward variants (their agreement parts, as feedforward.rms_rejection_pct's)


@pytest.mark.parametrize("kind", ["exact", "ideal"])
@pytest.mark.parametrize(
    ("runs_", "part"),
    [
        # a model error common to both amplitudes: both Pinocchio runs 1 % off move the
        # extrapolated linear part by 1 %, beyond a N + closures (6e-5 exact, 3e-4 ideal)
        (("small", "pinocchio"), "pinocchio"),
        # the small run alone 1 % off: its departure from the loop no longer scales as a
        # times the full one's (0.01 against a N ~ 2e-5..1.3e-4 of the signal)
        (("small",), "power_falloff"),
        # PyBullet 1 % off Pinocchio: beyond a N + closures (2e-5 exact, 1.4e-4 ideal)
        (("pybullet",), "pybullet_pinocchio"),
    ],
)
def test_variant_agreement_fails_when_a_run_parts_from_the_model(ctx, kind, runs_, part):
    """The exact-gain (feedforward.exact_gains) or ideal-controller
    (feedforward.engine_floor) runs (``small``: Pinocchio's at the small amplitude), with
    the platform rotation of the named runs 1 % larger: the part of the agreement that
    reads them moves by ~1e-2 against a bound of 2e-5..3e-4 (quick run), 30 to 500 times
    its bound, and fails (tolerance 1); unperturbed, every part is below 0.05 of its
    bound."""
    claim = cft.exact_gains if kind == "exact" else cft.engine_floor
    before = claim(ctx)
    assert before.agreement["status"] == "pass" and not before.gate_failed()
    rpy = ct.pybullet_orientations(ctx)[0]
    needs = [
        runs.controlled_small(ctx, rpy, kind)
        if r == "small"
        else runs.controlled(ctx, r, rpy, kind)
        for r in runs_
    ]
    with restored(ctx):
        for n in needs:
            h = ctx.result(n)
            ctx.override(n, replace(h, platform=1.01 * h.platform))
        drop(ctx, cft.table2)
        record = claim(ctx)
        assert record.agreement["status"] == "fail" and record.gate_failed()
        assert record.agreement["deviation"][part] > 10.0
        if part == "pinocchio":
            dev = cf.model_agreement(ctx, kind)["pinocchio"][rpy]["deviation"]
            assert dev == pytest.approx(0.01, rel=1e-2)
        if part == "pybullet_pinocchio":
            dev = cf.model_agreement(ctx, kind)["pybullet_pinocchio"][rpy]["deviation"]
            assert dev == pytest.approx(0.01, rel=5e-2)
            # the Pinocchio parts do not read PyBullet's run
            for p in ("pinocchio", "power_falloff"):
                assert record.agreement["deviation"][p] == before.agreement["deviation"][p]
