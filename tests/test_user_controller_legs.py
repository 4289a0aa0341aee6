"""A user's controller that reads the fine legs (psm.control.user) through the
feedforward claims: a plain relative-velocity damper that lives only in this module, its
loops closed through the leg sensors as psm.validation.controller_loops closes the
shipped leg controllers; the agreement gate of feedforward.max_attenuation_db on it, and
failing on a perturbed side; a controller reading a group neither loop closes (the
platform rotation), refused by name in the claim's record."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from perturb import memo_keys, restored
from psm.control.base import FORCES, Controller, DiscreteStateSpace, LinearController
from psm.control.user import Setting
from psm.errors import ControllerError
from psm.model import transmissibility as tr
from psm.model.sensors import sensed_realization
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.signals import jitter
from psm.validation import claims_feedforward as cf
from psm.validation import claims_feedforward_time as cft
from psm.validation import controller_loops as cls
from psm.validation import feedforward_loops as ffl
from psm.validation import runs
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case
from psm.validation.gates import agreement_part, load_gates
from psm.validation.tasks import claim_task
from psm.validation.work import RunConfig

HERE = __name__
RPY = TEST_ORIENTATIONS_DEG[1]
#: The damper's gain: the strut's own damping times this (696 N*s/m on 23.2: the
#: suspension peak of sigma_max falls ~30x, a loop far from the passive one).
GAIN = 30.0


# -- controllers that live only here -----------------------------------------------------
def _gain(setting: Setting) -> float:
    return GAIN * float(np.mean(np.diag(setting.exact.c_f)))


def damper(setting: Setting) -> Controller:
    """Relative-velocity damping of each fine leg, ``F = -c d_f'`` (no state)."""
    c = _gain(setting)
    r = DiscreteStateSpace(np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((3, 0)),
                           -c * np.eye(3), setting.dt, (("fine_velocity", 3),), FORCES)  # fmt: skip
    return LinearController(r)


def platform_reader(setting: Setting) -> Controller:
    """Reads the platform rotation, which no frequency-domain loop closes."""
    r = DiscreteStateSpace(np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((3, 0)),
                           np.zeros((3, 3)), setting.dt, (("platform", 3),), FORCES)  # fmt: skip
    return LinearController(r)


def _design(reference, factory: str):
    return replace(reference, control=replace(reference.control, controller=factory))


@pytest.fixture(scope="module")
def ctx(tmp_path_factory, reference):
    c = Context(design=_design(reference, f"{HERE}:damper"),
                out_dir=tmp_path_factory.mktemp("legs"), quick=True, verbose=False)  # fmt: skip
    yield c
    c.close()


def _held_damper(ctx: Context, f: np.ndarray) -> cls.Gains:
    """The damper as the engines run it, written out: ``K_d = -c s avg`` with the held
    force ``avg = (1 - e^(-s dt)) / (s dt)`` (the velocity sampled at the step)."""
    case = pose_case(ctx, ctx.design, RPY)
    c = GAIN * float(np.mean(np.diag(case.exact.c_f)))
    dt = ctx.design.disturbance.time_step
    s = 2j * np.pi * f[:, None, None]
    k_d = -c * s * (1.0 - np.exp(-s * dt)) / (s * dt) * np.eye(3)
    return cls.Gains(np.zeros((f.size, 3, 6), complex), k_d, np.zeros((f.size, 3, 3), complex))


# -- tests -------------------------------------------------------------------------------
def test_a_leg_damper_is_closed_through_the_leg_sensors(ctx):
    """The feedforward loop of the damper equals controller_loops' ``close`` of the same
    held damper, written out here, around each plant: the Appendix A model and the exact
    one with their leg sensors and Pinocchio's linearization. The controller's side is
    computed differently (its realization's response through sampled_leg_response
    against the closed form), the loop the same: round-off, 1e-12 of the peak (the
    conditioning of ``E - K_d D_u``, ~1e2, times a few eps; measured 7e-14). And it
    damps: the suspension peak falls by more than 10x against the passive plant
    (measured 30x)."""
    lp = ffl.loop(ctx, RPY)
    f = lp.freq
    k = _held_damper(ctx, f)
    case = pose_case(ctx, ctx.design, RPY)
    plants = cls.plants(ctx, RPY, f)
    want = {
        "paper controller": cls.close(plants["analytic"], k).transmissibility,
        "pinocchio paper": cls.close(plants["pinocchio"], k).transmissibility,
        "paper model": cls.close(
            cls.plant_from(sensed_realization(case.analytic.linear), f), k
        ).transmissibility,
    }
    for name, w in want.items():
        np.testing.assert_allclose(
            lp.active[name], w, rtol=0, atol=1e-12 * np.abs(w).max(), err_msg=name
        )
    peak_active = tr.singular_values(lp.active["paper controller"])[:, 0].max()
    peak_passive = tr.singular_values(lp.passive["exact"])[:, 0].max()
    assert peak_active < 0.1 * peak_passive
    # the paper's other variants are not the user's: exact gains still cancel the plant
    assert tr.singular_values(lp.active["exact gains"])[:, 0].min() < 1e-3 * peak_passive


def test_close_on_the_leg_sensors_is_an_added_strut_damping(ctx):
    """The loop algebra the user's damper goes through, checked independently: a
    continuous ``F = -c d_f'`` around the exact plant with its leg sensors is the passive
    transmissibility (Eq. 25-46, psm.model.transmissibility.g_p) of the exact model with
    ``C_f + c E``. Two routes to one number: round-off, 1e-10 of the peak (the inverse
    of the 6 x 6 base block, conditioning ~1e3, and the 3 x 3 loop solve, each a few
    eps; measured 1.3e-12)."""
    lp = ffl.loop(ctx, RPY)
    f = lp.freq
    exact = pose_case(ctx, ctx.design, RPY).exact
    c = GAIN * float(np.mean(np.diag(exact.c_f)))
    s = 2j * np.pi * f[:, None, None]
    k = cls.Gains(
        np.zeros((f.size, 3, 6), complex), -c * s * np.eye(3), np.zeros((f.size, 3, 3), complex)
    )
    got = cls.close(cls.plants(ctx, RPY, f)["analytic"], k).transmissibility
    want = tr.g_p(replace(exact, c_f=exact.c_f + c * np.eye(3)), f)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * np.abs(want).max())


def test_the_analytic_agreement_passes_on_the_damper_and_fails_perturbed(ctx):
    """feedforward.max_attenuation_db's analytic-against-Pinocchio part on the user's
    damper: within its tolerance (the analytic and Pinocchio's loops of the same held
    damper, measured 6e-11), and Pinocchio's closed loop moved by 1e-6 of the passive
    transmissibility fails it (tolerance 1e-7 in gates.toml)."""
    gate = ctx.gates["feedforward.max_attenuation_db"]
    dev = cf.analytic_agreement(ctx)
    tol = gate.agreement_tol("analytic")
    assert dev < tol
    assert agreement_part(gate, {"analytic": dev}, "")["status"] == "pass"
    own = ("design", ctx.design.content_hash)
    keys = [k for k in memo_keys(ctx, ffl._loop) if k[3] == own]
    assert len(keys) == len(TEST_ORIENTATIONS_DEG)
    with restored(ctx):
        for key in keys:
            lp = ctx.memo[key]
            active = dict(lp.active)
            active["pinocchio paper"] = active["pinocchio paper"] + 1e-6 * lp.passive["exact"]
            ctx.memo[key] = replace(lp, active=active)
        bad = cf.analytic_agreement(ctx)
        assert bad > tol
        assert agreement_part(gate, {"analytic": bad}, "")["status"] == "fail"


def test_the_parseval_prediction_of_a_leg_controller_closes_the_legs(ctx):
    """feedforward.rms_prediction's active prediction for the damper closes its loop
    through the leg sensors: the held damper closed around the continuous plant
    (controller_loops.close) written in this test gives the same RMS, to the plant's
    discretization, which the prediction's stepped loop (psm.control.loop.
    stepped_response) adds: semi-implicit Euler's frequency error, at most (w dt)^2 / 24
    ~ 3e-7 at the 4.3 Hz suspension modes that carry the RMS, so 1e-6 (measured 2-4e-9).
    This tells a loop left open at the legs (the damper's 30x cut of the peak) from a
    closed one; it does not tell the stepped loop from the continuous one at this
    damper (a controller that cancels 99.8 % of the response, the damped-strut
    feedforward, sees their difference at 6 %)."""
    rpy = TEST_ORIENTATIONS_DEG[0]
    pred = cft.predictions(ctx)["active"][rpy]
    passive = cft.predictions(ctx)["passive"][rpy]
    assert np.all(pred.rms < passive.rms)
    f = ffl.parseval_grid()
    k = _held_damper(ctx, f)
    theta = cls.close(cls.plants(ctx, rpy, f)["analytic"], k).theta_w
    psd = runs.excitation(ctx, rpy).psd(f)
    g = jitter.output_psd(theta @ cls.wrench_at_com(ctx.design), psd)
    sampled = jitter.predict_rms(f, g, pred.duration)
    np.testing.assert_allclose(pred.rms, sampled.rms, rtol=1e-6)


def test_the_time_domain_gates_pass_on_the_damper_and_fail_with_an_engine_off(ctx):
    """The engines' runs with the damper (Pinocchio, PyBullet, MuJoCo when installed)
    against its stepped loop: feedforward.rms_prediction (each RMS within the family
    bound of standard deviations) and feedforward.rms_rejection_pct's agreement (the
    runs against the linear discrete loop of the same realization) pass; an engine's
    active RMS ten times what it is lies beyond the bound (the damped residual's spread
    is ~75 % and the engines read ~0.55 of the stationary prediction from rest, so ten
    times is ~6 standard deviations, measured 1.8 times the bound of 3.45) and fails it."""
    from dataclasses import replace as dc_replace

    from perturb import overridden
    from psm.validation import claims_transmissibility

    record = cft.rms_prediction(ctx)
    assert record.status == "pass", record.detail
    assert cft.rms_rejection(ctx).agreement["status"] == "pass"
    rpy = claims_transmissibility.pybullet_orientations(ctx)[0]
    need = runs.controlled(ctx, "pinocchio", rpy, "paper")
    h = ctx.result(need)
    with overridden(ctx, need, dc_replace(h, platform=10.0 * h.platform), dropping=(cft.table2,)):
        bad = cft.rms_prediction(ctx)
        assert bad.status == "fail" and bad.values["pinocchio"] > 1.0


def test_a_controller_reading_the_platform_is_refused_in_the_record(reference, tmp_path):
    """A group neither loop closes: the claim's record fails with a ControllerError
    naming the factory, the group and what the loops close, no traceback."""
    spec = f"{HERE}:platform_reader"
    design = _design(reference, spec)
    config = RunConfig(design, True, load_gates())
    out = claim_task(config, ("feedforward.ideal_exact",), cf.ideal_exact, (), None)
    (record,) = out.records
    assert record.status == "fail"
    assert "ControllerError" in record.detail and spec in record.detail
    assert "'platform'" in record.detail and "fine_velocity" in record.detail
    assert "Traceback" not in record.detail
    ctx = Context(design=design, out_dir=tmp_path, quick=True, verbose=False)
    try:
        with pytest.raises(ControllerError, match="platform") as info:
            ffl.loop(ctx, RPY)
        assert info.value.factory == spec and info.value.value == "platform"
    finally:
        ctx.close()
