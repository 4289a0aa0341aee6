"""A user's controller (psm.control.user), plugged in by ``[control] controller`` or
``psm validate --controller``, with controllers that live only in this module: a zero
controller (whose loop must be the passive plant) and the paper's ideal feedforward
re-implemented from Eq. 50-54 (whose loop must be the shipped one's); and the bad ones,
each refused with a named ControllerError."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from psm.cli import main, with_controller
from psm.control import feedforward as ff
from psm.control import loop as cl
from psm.control.base import FORCES, Controller, DiscreteStateSpace, LinearController
from psm.control.user import Checked, Setting, build, load_factory
from psm.errors import ControllerError, DesignError
from psm.signals.timedomain import Measurement
from psm.validation import feedforward_loops as ffl
from psm.validation import runs
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case

HERE = __name__  # this module, importable by its name under pytest's rootdir import
RPY = (8.5, 0.0, 0.0)


# -- controllers that live only here -----------------------------------------------------
def zero(setting: Setting) -> Controller:
    """No force at all, read the base acceleration (one static 3 x 6 zero block)."""
    r = DiscreteStateSpace(np.zeros((0, 0)), np.zeros((0, 6)), np.zeros((3, 0)),
                           np.zeros((3, 6)), setting.dt, (("base_acc", 6),), FORCES)  # fmt: skip
    return LinearController(r)


def ideal_feedforward(setting: Setting) -> Controller:
    """Eq. 50-54 from the Appendix A model of the case, written out: ``W = J_theta_f^-1
    J_theta_b``, ``F = -K_f W q_b - C_f W q_b' + (M_efb - M_ef W) q_b''``."""
    m = setting.model
    w = np.linalg.solve(m.j_theta_f, m.j_theta_b)
    d = np.hstack([-m.k_f @ w, -m.c_f @ w, m.m_efb - m.m_ef @ w])
    reads = (("base", 6), ("base_velocity", 6), ("base_acc", 6))
    r = DiscreteStateSpace(np.zeros((0, 0)), np.zeros((0, 18)), np.zeros((3, 0)), d,
                           setting.dt, reads, FORCES)  # fmt: skip
    return LinearController(r)


class _Bad(Controller):
    reads = (("base_acc", 6),)

    def __init__(self, dt: float, out: object) -> None:
        self.dt, self.out, self.k = dt, out, 0

    def reset(self) -> None:
        self.k = 0

    def step(self, m: object) -> object:
        self.k += 1
        return self.out if self.k > 3 else np.zeros(3)  # bad from the fourth step


def two_forces(setting: Setting) -> Controller:
    return _Bad(setting.dt, np.zeros(2))


def nan_later(setting: Setting) -> Controller:
    return _Bad(setting.dt, np.array([0.0, np.nan, 0.0]))


def shove(setting: Setting) -> Controller:
    """1 kN on a fine leg from the fourth step: far past its stroke within the record."""
    return _Bad(setting.dt, np.array([1e3, 0.0, 0.0]))


def wrong_step(setting: Setting) -> Controller:
    return _Bad(2 * setting.dt, np.zeros(3))


def not_a_controller(setting: Setting) -> object:
    return 42


def raises(setting: Setting) -> Controller:
    raise RuntimeError("no such gain")


# -- fixtures ----------------------------------------------------------------------------
def _ctx(reference, tmp_path, factory: str | None) -> Context:
    design = replace(reference, control=replace(reference.control, controller=factory))
    return Context(design=design, out_dir=tmp_path, quick=True, verbose=False)


def _setting(ctx: Context) -> Setting:
    return runs.controller_spec(ctx, RPY, "paper").setting


# -- tests -------------------------------------------------------------------------------
def test_zero_controller_loop_is_the_passive_plant(reference, tmp_path):
    """With no force, the closed loops of every source are the passive transmissibility:
    the analytic ones exactly (``G_P + (A - G_P C) 0``), Pinocchio's to the round-off of
    the two 9 x 6 inversions it is made of (conditioning ~1e3 of the base-motion block
    times eps, 2e-13 of the peak: 1e-12)."""
    ctx = _ctx(reference, tmp_path, f"{HERE}:zero")
    assert isinstance(runs.controller(ctx, RPY, "paper"), Checked)
    lp = ffl.loop(ctx, RPY)
    np.testing.assert_array_equal(lp.active["paper controller"], lp.passive["exact"])
    np.testing.assert_array_equal(lp.active["paper model"], lp.passive["paper model"])
    want = lp.pinocchio_passive
    np.testing.assert_allclose(
        lp.active["pinocchio paper"], want, rtol=0, atol=1e-12 * np.abs(want).max()
    )


def test_zero_controller_in_the_engine_is_the_passive_run(reference, tmp_path):
    """A Pinocchio run with the zero controller against the passive run of the same
    wrench: no force, the same steps (the measurement is only read)."""
    ctx = _ctx(reference, tmp_path, f"{HERE}:zero")
    wrench = runs.excitation(ctx, RPY).wrench[:300]
    sim = runs.simulator(ctx, RPY)
    active = sim.run(wrench, dt=1e-4, controller=runs.controller(ctx, RPY, "paper"))
    passive = sim.run(wrench, dt=1e-4)
    np.testing.assert_array_equal(active.fine_force, 0.0)
    np.testing.assert_allclose(active.platform, passive.platform, rtol=0, atol=1e-15)


def test_reimplemented_feedforward_is_the_shipped_one(reference, tmp_path):
    """Eq. 50-54 written out in this module against the shipped ideal feedforward on the
    Appendix A gains: the same forces per step (the same solve: 1e-12 relative) and, in
    the feedforward loop that the validation builds with it, the shipped controller's
    sampled response closed on the exact plant (1e-9 of the peak, the conditioning of
    ``E - C K`` times the forces' round-off)."""
    ctx = _ctx(reference, tmp_path, f"{HERE}:ideal_feedforward")
    mine = runs.controller(ctx, RPY, "paper")
    case = pose_case(ctx, ctx.design, RPY)
    shipped = ff.DiscreteFeedforward(
        ff.gains(case.analytic.linear), reference.control, 1e-4, ideal=True
    )
    rng = np.random.default_rng(16)
    for k in range(5):
        m = Measurement(k * 1e-4, *rng.normal(size=(3, 6)), np.zeros(3), np.zeros(3))
        want = shipped.step(m)
        np.testing.assert_allclose(mine.step(m), want, rtol=0, atol=1e-12 * np.abs(want).max())
    lp = ffl.loop(ctx, RPY)
    want = ff.active_transmissibility(case.exact, ff.sampled_controller(shipped, lp.freq), lp.freq)
    np.testing.assert_allclose(
        lp.active["paper controller"], want, rtol=0, atol=1e-9 * np.abs(want).max()
    )
    assert np.abs(cl.sampled_response(mine, lp.freq)).max() > 0.0


def test_design_file_and_command_line_name_the_controller(reference, tmp_path):
    spec = f"{HERE}:zero"
    design = with_controller(reference, spec)
    assert design.control.controller == spec
    assert design.content_hash == reference.content_hash  # the plant is the same
    from psm.validation.gates import load_gates
    from psm.validation.work import RunConfig

    gates = load_gates()  # but no Need of a run with it shares a key with one without
    assert RunConfig(design, True, gates).token != RunConfig(reference, True, gates).token
    assert with_controller(reference, None) is reference
    from psm.design import loads_design, shipped_design_text

    text = shipped_design_text("reference").replace(
        "[control]\n", f'[control]\ncontroller = "{spec}"\n', 1
    )
    assert loads_design(text).control.controller == spec
    with pytest.raises(DesignError, match=r"control\.controller"):
        loads_design(text.replace(spec, "not a factory"))


@pytest.mark.parametrize(
    ("factory", "words"),
    [
        ("no_such_module_for_psm:make", "does not import"),
        (f"{HERE}:no_such_factory", "not found"),
        ("no colon", "package.module:factory"),
        (f"{HERE}:not_a_controller", "Controller"),
        (f"{HERE}:raises", "no such gain"),
        (f"{HERE}:wrong_step", "engines' step"),
    ],
)
def test_bad_factories_are_named(reference, tmp_path, factory, words):
    ctx = _ctx(reference, tmp_path, f"{HERE}:zero")
    setting = _setting(ctx)
    with pytest.raises(ControllerError, match=words) as info:
        build(factory, setting)
    assert info.value.factory == factory


def test_cli_refuses_a_factory_that_does_not_import(tmp_path, capsys):
    code = main(["validate", "--controller", "no_such_module_for_psm:make", "--out",
                 str(tmp_path / "o"), "--quick"])  # fmt: skip
    assert code != 0
    err = capsys.readouterr().err
    assert "no_such_module_for_psm:make" in err and "does not import" in err
    assert "Traceback" not in err


@pytest.mark.parametrize(
    ("factory", "what", "words"),
    [
        ("two_forces", "output at t = 0.0003", r"shape \(3,\)"),
        ("nan_later", "output at t = 0.0003", "finite"),
        ("shove", "fine displacement in pinocchio", r"fine stroke 0\.0015 m"),
    ],
)
def test_bad_outputs_in_a_run_are_named(reference, tmp_path, factory, what, words):
    """Outputs the engine must not see: a named ControllerError from inside the run (the
    factory, the value and the rule), not a traceback from the engine."""
    spec = f"{HERE}:{factory}"
    ctx = _ctx(reference, tmp_path, spec)
    with pytest.raises(ControllerError, match=words) as info:
        runs._controlled(ctx, "pinocchio", RPY, "paper", 0.01)
    assert info.value.factory == spec and what in info.value.what


def test_a_leg_past_its_stroke_in_pybullet_is_named(reference, tmp_path):
    """The same in PyBullet's run (a fine leg held at its URDF limit reads as at its
    stroke end): the factory, the displacement and the stroke, not the engine's error."""
    spec = f"{HERE}:shove"
    ctx = _ctx(reference, tmp_path, spec)
    with pytest.raises(ControllerError, match=r"fine stroke 0\.0015 m") as info:
        runs._controlled(ctx, "pybullet", RPY, "paper", 1.0)
    assert info.value.factory == spec and "fine displacement in pybullet" in info.value.what


def test_factory_loads_by_name():
    assert load_factory(f"{HERE}:zero") is zero
