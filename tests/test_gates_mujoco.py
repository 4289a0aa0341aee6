"""The MuJoCo agreement gates fail when MuJoCo's side is perturbed beyond the gate's
tolerance (and pass unperturbed), as tests/test_gates_foundation.py does for the others;
and the three-way summary names the odd one out only when it stands apart.

Each test perturbs what the claim reads from the MuJoCo adapter only; the docstring
derives the size of the perturbation against the tolerance of ``validation/gates.toml``.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from psm.engines import mujoco as mj_engine
from psm.model.rotations import rotation_base_from_platform, rpy_from_rotation
from psm.validation import claims_harness as ch
from psm.validation import claims_kinematics as ck
from psm.validation import claims_workspace as cw
from psm.validation import three_way
from psm.validation.context import Context


@pytest.fixture(scope="module")
def ctx(tmp_path_factory, reference):
    c = Context(design=reference, out_dir=tmp_path_factory.mktemp("mujoco_gates"), quick=True,
                verbose=False)  # fmt: skip
    yield c
    c.close()


def test_fk_mujoco_fails_on_a_shifted_engine_pose(ctx, monkeypatch):
    """MuJoCo's platform origin read 1e-10 m off along x: the difference is 1e-10 m,
    ten times the 1e-11 tolerance (unperturbed ~1e-14)."""
    before = ck.fk_mujoco(ctx)
    assert before.status == "pass"
    real = mj_engine.MujocoModel.platform_pose

    def shifted(self, qpos):
        t, r = real(self, qpos)
        return t + np.array([1e-10, 0.0, 0.0]), r

    monkeypatch.setattr(mj_engine.MujocoModel, "platform_pose", shifted)
    after = ck.fk_mujoco(ctx)
    assert after.status == "fail" and after.gate_failed()
    assert after.values["mujoco"] == pytest.approx(1e-10, rel=1e-3)
    # the three-way comparison names MuJoCo: Pinocchio and the analytic pose agree to 1e-14
    assert after.extra["three_way"]["odd_one_out"] == "mujoco"


def test_workspace_limits_fail_on_a_tilted_mujoco(ctx, monkeypatch):
    """MuJoCo's settled rotations with roll, pitch and yaw each larger by 1e-8 rad
    (5.7e-7 deg, 14 times the 4.1e-8 deg tolerance): each of the six limits moves by it
    (unperturbed ~1e-13 deg), the MuJoCo part fails, the others are untouched."""
    before = {r.id: r for r in cw.workspace_limits(ctx)}
    assert all(r.agreement["status"] == "pass" for r in before.values())
    real = mj_engine.settled_pose

    def tilted(*args, **kw):
        s = real(*args, **kw)
        r = rotation_base_from_platform(rpy_from_rotation(s.r) + 1e-8)
        return mj_engine.SettledPose(s.t, r, s.fine, s.closure_error, s.steps)

    monkeypatch.setattr(mj_engine, "settled_pose", tilted)
    after = cw.workspace_limits(ctx)
    for rec in after:
        assert rec.agreement["status"] == "fail" and rec.gate_failed(), rec.id
        dev = rec.agreement["deviation"]
        assert dev["mujoco"] == pytest.approx(np.degrees(1e-8), rel=1e-2)
        assert dev["pinocchio"] < 4.1e-8 and dev["pybullet"] < 4.1e-6
        assert rec.extra["three_way"]["odd_one_out"] == "mujoco"


def test_harness_mujoco_fails_on_a_scaled_mass_matrix(ctx, monkeypatch):
    """MuJoCo's mass matrices 1e-10 relative too large: 1e-10 of the largest entry,
    100 times the 1e-12 tolerance (unperturbed up to 9e-15)."""
    assert ch.mass_matrix_mujoco(ctx).status == "pass"
    real = mj_engine.mass_matrix

    def scaled(*args, **kw):
        m, names = real(*args, **kw)
        return m * (1 + 1e-10), names

    monkeypatch.setattr(mj_engine, "mass_matrix", scaled)
    after = ch.mass_matrix_mujoco(ctx)
    assert after.status == "fail" and after.gate_failed()
    assert after.values["mujoco"] == pytest.approx(1e-10, rel=1e-2)


def test_not_installed_is_not_judged(ctx, monkeypatch):
    """Without MuJoCo its claims are ``not judged`` (nothing fails) and say why."""
    monkeypatch.setattr(three_way, "mujoco_installed", lambda: False)
    for record in (ck.fk_mujoco(ctx), ch.mass_matrix_mujoco(ctx)):
        assert record.status == "not judged" and not record.gate_failed()
        assert "not installed" in record.detail
    for rec in cw.workspace_limits(ctx):
        assert rec.values["mujoco"] is None
        assert rec.agreement["status"] == "not judged" and not rec.gate_failed()


def test_odd_one_out():
    # two agree to 1e-9, the third is 1e-6 away: it is the odd one out
    values = {"pinocchio": 1.0, "pybullet": 1.0 + 1e-9, "mujoco": 1.0 + 1e-6}
    assert three_way.summary(values, floor=1e-8)["odd_one_out"] == "mujoco"
    # below the floor (every source within its method) nobody is odd
    assert three_way.summary(values, floor=1e-5)["odd_one_out"] is None
    # evenly spread: nobody stands apart
    spread = {"a": 0.0, "b": 1e-6, "c": 2e-6}
    assert three_way.summary(spread, floor=0.0)["odd_one_out"] is None


def test_time_response_fails_on_a_scaled_mujoco_run(ctx):
    """MuJoCo's run with its base motion 1 % too large: its normalized RMS difference
    from the reference becomes ~1e-2 in the base groups, against a bound D + N + S of
    ~2e-3 (D ~1.5e-3 the integrator, N ~2e-4, S = 1e-4): ratio ~5, the gate (1) fails;
    unperturbed it passes."""
    from dataclasses import replace

    from perturb import overridden
    from psm.validation import claims_time as cti
    from psm.validation import runs

    before = cti.time_response_engines(ctx)
    assert before.status == "pass", before.detail
    rpy = cti.orientations(ctx)[0]
    need = runs.passive(ctx, "mujoco", rpy)
    h = ctx.result(need)
    with overridden(ctx, need, replace(h, base=1.01 * h.base)):
        after = cti.time_response_engines(ctx)
    assert after.status == "fail" and after.gate_failed()
    assert after.values["mujoco"] > 2.0
    assert after.extra["three_way"]["odd_one_out"] == "mujoco"


def test_engines_db_fails_on_a_scaled_mujoco_run(ctx):
    """MuJoCo's platform rotation 20 % too large: every identified singular value of
    G_P rises by 20 log10(1.2) = 1.6 dB, beyond its bound (the H1 random error of a
    0.99-coherent point, ~0.1-0.3 dB, plus the integrator's and the soft closures' biases,
    ~1e-2 dB): the ratio exceeds 1 and the gate fails; unperturbed it passes."""
    from dataclasses import replace

    from perturb import overridden
    from psm.validation import claims_transmissibility as ctr
    from psm.validation import runs

    before = ctr.engines_db(ctx)
    assert before.status == "pass", before.detail
    assert before.extra["mujoco"]["ratio"] <= 1.0
    rpy = ctr.pybullet_orientations(ctx)[0]
    need = runs.passive(ctx, "mujoco", rpy)
    h = ctx.result(need)
    with overridden(ctx, need, replace(h, platform=1.2 * h.platform)):
        after = ctr.engines_db(ctx)
    assert after.status == "fail" and after.gate_failed()
    # the shift adds to the unperturbed difference (the H1 estimate's own, up to 0.32 dB)
    assert abs(after.values["mujoco"] - 20 * np.log10(1.2)) <= before.values["mujoco"] + 1e-9


def test_engines_db_fails_on_a_scaled_mujoco_linearization(ctx, monkeypatch):
    """MuJoCo's own linearization (``mjd_transitionFD``'s ``G_P``, what
    :func:`psm.engines.mujoco_dynamics.transmissibility` gives the claim) 2 % too large:
    each of its singular values rises by 20 log10(1.02) = 0.17 dB against Pinocchio's
    stepped by the same Euler, twice the soft-closure bias it is judged by
    (``soft_db`` = db(1 + (1 - d) / (2 zeta_min)) = 0.086 dB). Unperturbed the difference
    is 0.067 dB (ratio 0.78), so even against it the shift leaves more than 0.105 dB, above
    the bias: the linearization ratio exceeds 1 (measured 2.8) and the gate fails, while
    the identified half (the runs, which never read that function) keeps its ratio."""
    from perturb import restored
    from psm.engines import mujoco_dynamics as md
    from psm.validation import claims_transmissibility as ctr

    before = ctr.engines_db(ctx)
    assert before.status == "pass", before.detail
    mj0 = before.extra["mujoco"]
    assert mj0["linearization_ratio"] <= 1.0
    shift = 20 * np.log10(1.02)
    # the perturbation must clear the bound whatever the sign of the unperturbed difference
    assert shift - mj0["linearization_db"] > mj0["soft_db"]
    real = md.transmissibility

    def scaled(*args, **kw):
        return 1.02 * real(*args, **kw)

    with restored(ctx), monkeypatch.context() as mp:
        mp.setattr(md, "transmissibility", scaled)
        after = ctr.engines_db(ctx)
    assert after.status == "fail" and after.gate_failed()
    mj = after.extra["mujoco"]
    assert mj["linearization_ratio"] > 1.0
    # the shift adds to the unperturbed difference (at most its size, either sign)
    assert abs(mj["linearization_db"] - shift) <= mj0["linearization_db"] + 1e-9
    # the identified half reads only the runs: the same computation again, to round-off
    # of nothing (same inputs, same machine), 1e-12 relative for any summation order
    assert mj["identified_ratio"] == pytest.approx(mj0["identified_ratio"], rel=1e-12)
    assert after.values["mujoco"] == pytest.approx(before.values["mujoco"], rel=1e-12)


def test_adjustment_fails_on_a_tilted_mujoco(ctx, monkeypatch):
    """MuJoCo's settled rotations along the test paths turned by 1e-8 rad in roll, pitch
    and yaw (5.7e-7 deg, 14 times the 4.1e-8 deg tolerance; unperturbed ~3e-13 deg): the
    agreement part fails for MuJoCo alone."""
    from perturb import drop, restored
    from psm.validation import claims_adjustment as ca

    before = ca.error_max(ctx)
    assert before.agreement["status"] == "pass"
    real = mj_engine.settled_pose

    def tilted(*args, **kw):
        s = real(*args, **kw)
        r = rotation_base_from_platform(rpy_from_rotation(s.r) + 1e-8)
        return mj_engine.SettledPose(s.t, r, s.fine, s.closure_error, s.steps)

    with restored(ctx):
        for i in range(len(ctx.trajectories)):
            ctx.inputs.pop(ca.reached(ctx, i, "mujoco").key(ctx.config), None)
        drop(ctx, ca._runs)
        monkeypatch.setattr(mj_engine, "settled_pose", tilted)
        after = ca.error_max(ctx)
    assert after.agreement["status"] == "fail" and after.gate_failed()
    dev = after.agreement["deviation"]
    assert dev["mujoco"] > 4.1e-8 and dev["pinocchio"] < 4.1e-8 and dev["pybullet"] < 4.1e-6


def test_rms_rejection_fails_on_a_scaled_mujoco_controlled_run(ctx):
    """MuJoCo's run with the paper's controller, its platform rotation 5 % too large: its
    normalized RMS difference from Pinocchio's becomes 5e-2 (measured unperturbed 4.7e-5),
    against the bound of feedforward.rms_rejection_pct's mujoco_pinocchio part, the
    resolution a N ~2e-5 plus both closure terms ~1e-3 plus the soft-closure term
    S (2 |y_passive| + |y_active|) / |y_active| ~1.7e-2 (S = 1e-4, the passive RMS 84
    times the active): ratio ~2.7, the agreement (1) fails on MuJoCo's part alone, and
    MuJoCo is the odd one out; unperturbed it passes. Table 2's MuJoCo column moves
    with it (the rejection from 1 - 1.05 r)."""
    from dataclasses import replace

    from perturb import overridden
    from psm.validation import claims_feedforward_time as cft
    from psm.validation import feedforward_mujoco as fmj
    from psm.validation import runs
    from psm.validation.claims_transmissibility import pybullet_orientations

    before = cft.rms_rejection(ctx)
    assert before.agreement["status"] == "pass", before.agreement["detail"]
    assert before.agreement["deviation"][fmj.PART] <= 1.0
    assert before.values["mujoco"] > 95.0
    rpy = pybullet_orientations(ctx)[0]
    need = runs.controlled(ctx, "mujoco", rpy, "paper")
    h = ctx.result(need)
    with overridden(ctx, need, replace(h, platform=1.05 * h.platform), dropping=(cft.table2,)):
        after = cft.rms_rejection(ctx)
    assert after.agreement["status"] == "fail"
    dev = after.agreement["deviation"]
    assert dev[fmj.PART] > 2.0
    assert all(dev[k] <= 1.0 for k in dev if k != fmj.PART)
    assert after.extra["three_way"]["odd_one_out"] == "mujoco"
    assert after.values["mujoco"] < before.values["mujoco"]


@pytest.mark.parametrize(
    ("kind", "scale"),
    [
        # exact gains: the active response is close to the paper's controller's, the
        # bound a few 1e-2 (as rms_rejection_pct's): 5 % is beyond it
        ("exact", 1.05),
        # the ideal controller leaves a response ~1/550 of the passive one, so the
        # soft-closure term S (2 |y_passive| + |y_active|) / |y_active| is ~0.11 and the
        # bound ~0.12 (measured deviation 2.7e-4): 25 % is twice the bound
        ("ideal", 1.25),
    ],
)
def test_variant_agreement_fails_on_a_scaled_mujoco_controlled_run(ctx, kind, scale):
    """feedforward.exact_gains (``exact``) and feedforward.engine_floor (``ideal``):
    MuJoCo's controlled run, its platform rotation scaled by ``scale``, moves its
    normalized RMS difference from Pinocchio's to ``scale - 1``, beyond the
    mujoco_pinocchio part's bound (the resolution a N plus both closure terms plus the
    soft-closure term, S = 1e-4): that part fails, alone; unperturbed it passes."""
    from dataclasses import replace

    from perturb import overridden
    from psm.validation import claims_feedforward_time as cft
    from psm.validation import feedforward_mujoco as fmj
    from psm.validation import runs
    from psm.validation.claims_transmissibility import pybullet_orientations

    claim = cft.exact_gains if kind == "exact" else cft.engine_floor
    before = claim(ctx)
    assert before.agreement["status"] == "pass", before.agreement["detail"]
    assert before.agreement["deviation"][fmj.PART] <= 1.0
    rpy = pybullet_orientations(ctx)[0]
    need = runs.controlled(ctx, "mujoco", rpy, kind)
    h = ctx.result(need)
    with overridden(ctx, need, replace(h, platform=scale * h.platform), dropping=(cft.table2,)):
        after = claim(ctx)
    assert after.agreement["status"] == "fail" and after.gate_failed()
    dev = after.agreement["deviation"]
    assert dev[fmj.PART] > 1.0, dev
    assert all(dev[k] <= 1.0 for k in dev if k != fmj.PART), dev


def test_feedforward_without_mujoco_says_not_installed(ctx, monkeypatch):
    """Without MuJoCo the Table 2 claim has a MuJoCo value of None, no MuJoCo part in its
    agreement and says so."""
    from perturb import restored
    from psm.validation import claims_feedforward_time as cft

    monkeypatch.setattr(three_way, "mujoco_installed", lambda: False)
    with restored(ctx):
        ctx.memo.clear()
        rec = cft.rms_rejection(ctx)
    assert rec.values["mujoco"] is None
    assert "mujoco_pinocchio" not in rec.agreement["deviation"]
    assert rec.agreement["status"] == "pass"
    assert three_way.NOT_INSTALLED in rec.agreement["detail"]
    assert rec.extra["three_way"] is None
    with restored(ctx):
        ctx.memo.clear()
        for claim in (cft.rms_prediction, cft.jitter_radius):
            r = claim(ctx)
            assert r.values["mujoco"] is None and "mujoco" not in r.detail, r.id
            assert not r.gate_failed(), r.id


def test_growth_rate_fails_on_a_faster_growing_mujoco_run(ctx):
    """MuJoCo's run of the growing case (beyond the delay margin) with its fine forces
    times exp(delta t), delta three times its rate bound (1 / window + the
    discretization + (1 - d) |root|, ~0.67 1/s in the quick run): the fitted rate moves by
    delta (a damped sinusoid times an exponential is one, the fit's residual unchanged),
    three bounds from the root it lands on, ratio ~3 against the gate's 1: fails;
    unperturbed it passes (measured 0.02) and the three engines' rates agree to ~1e-5 1/s
    (no odd one out); perturbed, MuJoCo is the odd one out."""
    from dataclasses import replace

    from perturb import overridden
    from psm.validation import claims_growth as cg
    from psm.validation import stability_cases as sc

    before = cg.growth_rate(ctx)
    assert before.status == "pass", before.detail
    assert before.values["mujoco"] <= 1.0
    assert before.extra["three_way"]["odd_one_out"] is None
    name, delay = sc.growth_runs(ctx)[-1]
    row = before.extra["runs"][f"{name} at {delay * 1e3:.0f} ms"]["mujoco"]
    assert row["judged"]
    delta = 3.0 * row["bound"][0]
    need = sc.stability(ctx, "mujoco", name, delay)
    h = ctx.result(need)
    grown = replace(h, fine_force=h.fine_force * np.exp(delta * h.t)[:, None])
    with overridden(ctx, need, grown):
        after = cg.growth_rate(ctx)
    assert after.status == "fail"
    assert after.values["mujoco"] > 2.0
    assert after.values["pinocchio"] <= 1.0 and after.values["pybullet"] <= 1.0
    assert after.extra["three_way"]["odd_one_out"] == "mujoco"


def test_transmissibility_figure_draws_mujoco(tmp_path):
    """The transmissibility panel with MuJoCo's points and linearization draws both, in
    dB of the singular values given (exactly: 20 log10 of the input), and a panel without
    them draws neither."""
    from psm.validation import figures_frequency as ffig

    f = np.array([1.0, 10.0, 100.0])
    sv = np.array([[2.0, 1.0, 0.5], [4.0, 2.0, 1.0], [1.0, 1.0, 1.0]])
    base = (f, sv, sv, sv)
    with_mj = ffig.TransmissibilityPanel(
        "a", *base, pybullet_freq_hz=f, pybullet=sv, mujoco_freq_hz=f[:2], mujoco=sv[:2],
        mujoco_lin_freq_hz=f, mujoco_linearization=10 * sv,
    )  # fmt: skip
    without = ffig.TransmissibilityPanel("b", *base, pybullet_freq_hz=f, pybullet=sv)
    fig = ffig.transmissibility([with_mj, without, without, without], 0.99, tmp_path / "t.png")
    lines = {ax: {ln.get_label(): ln for ln in ax.get_lines()} for ax in fig.axes}
    first, second = (lines[ax] for ax in fig.axes[:2])
    pts = first["MuJoCo H1 (coherence > 0.99)"]
    lin = first["MuJoCo linearization (mjd_transitionFD)"]
    np.testing.assert_allclose(pts.get_ydata(), 20 * np.log10(sv[:2, 0]), rtol=1e-15)
    np.testing.assert_allclose(lin.get_ydata(), 20 * np.log10(10 * sv[:, 0]), rtol=1e-15)
    assert not any("MuJoCo" in label for label in second)
