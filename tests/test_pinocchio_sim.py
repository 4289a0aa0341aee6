"""The Pinocchio time-domain simulator: energy and closure drift, its linear part against
the independent linearization, the controller path, the force application point, and
refusals."""

from __future__ import annotations

import numpy as np
import pytest

from psm.engines import pinocchio_dynamics as pd
from psm.engines import pinocchio_sim
from psm.engines.pinocchio import PinocchioModel
from psm.engines.pinocchio_sim import Simulator
from psm.errors import EngineError, ParameterError
from psm.model.dynamics import appendix_a_model
from psm.signals.excitation import at_base_origin, support_wrench
from psm.urdf import write_urdf

DT = 1e-4


@pytest.fixture(scope="module")
def setup(tmp_path_factory, reference):
    m = PinocchioModel(write_urdf(reference, tmp_path_factory.mktemp("sim") / "ref.urdf"))
    coarse = appendix_a_model(reference, np.zeros(3)).coarse
    q = m.solve_closed_loop(np.r_[coarse, 0.0, 0.0, 0.0]).q
    return m, q


def _undamped(m: PinocchioModel, q: np.ndarray) -> Simulator:
    names = [f"{n}_slide" for n in m.leg_names[3:]] + pd.array_joints(m)
    return Simulator(m, q, damping=dict.fromkeys(names, 0.0))


def _suspension_kick(sim: Simulator, m: PinocchioModel, q: np.ndarray) -> np.ndarray:
    """A joint velocity that moves the fine legs only (1 mm/s each), base at rest: its
    energy is in the suspension modes, not in the 9 t support module's drift."""
    basis = pd.velocity_basis(sim.locked, sim.q0, "fine")
    rates = np.zeros(basis.s.shape[1])
    rates[pd.Blocks.of(basis).fine] = 1e-3
    return basis.s @ rates


def test_energy_has_no_drift(setup):
    """Undamped free vibration of the suspension for 1 s: semi-implicit Euler conserves a
    shadow energy, so the energy error oscillates without a trend. Its amplitude is about
    w dt / 2 relative for a mode of frequency w; the fastest suspension mode is below
    8 Hz (w dt < 5e-3), so it stays below 2.5e-3. A drift shows in the mean of the signed
    error: over a quarter of the run (two periods of the slowest energy oscillation, at
    twice 4.3 Hz) the oscillation averages to ~1/(4 pi) of its amplitude, 1.5e-4, so the
    means of the first and the last quarter may differ by no more than 2e-4 (a velocity
    loss of 1e-7 per step would move them by 1.5e-3)."""
    m, q = setup
    sim = _undamped(m, q)
    n = 10000
    qs, vs = sim.trajectory(np.zeros((n, 6)), dt=DT, v0=_suspension_kick(sim, m, q))
    e = np.array([sim.energy(qs[k], vs[k]) for k in range(0, n + 1, 10)])
    rel = (e - e[0]) / e[0]
    assert np.abs(rel).max() < 2.5e-3
    quarter = len(rel) // 4
    assert abs(rel[-quarter:].mean() - rel[:quarter].mean()) < 2e-4


def test_baumgarte_keeps_the_closures_shut(setup, monkeypatch):
    """With the deadbeat Baumgarte corrector the closure error is one step's drift,
    ~dt^2 v^2 / l: over 0.5 s of free vibration at 30 mm/s per fine leg (joint points
    near 0.1 m/s, l = 0.25 m) ~4e-10 m, inside the simulator's 1e-9 m. Without it (gains
    0) the acceleration-level closures drift past that bound within the run, which is
    refused: the corrector is needed and the check catches its absence."""
    m, q = setup
    sim = _undamped(m, q)
    v0 = 30.0 * _suspension_kick(sim, m, q)
    qs, _ = sim.trajectory(np.zeros((5000, 6)), dt=DT, v0=v0)
    worst = max(sim.closure_error(qs[k]) for k in range(0, 5001, 100))
    assert worst < pinocchio_sim.CLOSURE_BOUND
    monkeypatch.setattr(pinocchio_sim, "BAUMGARTE_KP", 0.0)
    monkeypatch.setattr(pinocchio_sim, "BAUMGARTE_KD", 0.0)
    with pytest.raises(EngineError, match="closure opened"):
        sim.trajectory(np.zeros((5000, 6)), dt=DT, v0=v0)


def test_linear_part_is_the_linearization(setup, reference):
    """At 1 % of the design's disturbance the amplitude-dependent part of the response
    scales down a hundredfold: from 1.6e-3 of the platform rotation at full amplitude (the
    lightly damped yaw mode) and 5.6e-4 of any group, to 1.6e-5 and 5.6e-6. So the
    simulator must equal Pinocchio's independent linearization stepped by the same
    semi-implicit Euler to 2e-5 (platform) and 6e-6 (base)."""
    m, q = setup
    sim = Simulator(m, q)
    w = support_wrench(reference.disturbance, stream=1, duration=0.5)
    point = np.array([0.1, -0.2, -1.0])
    h = sim.run(0.01 * w.wrench, dt=w.dt, point=point)
    ss = pd.locked_linearization(m, q).select(("platform", "base"), ("wrench",))
    y = ss.simulate(at_base_origin(0.01 * w.wrench, point), w.dt, method="semi-implicit euler")
    for got, want, tol in ((h.platform, y[:, :3], 2e-5), (h.base, y[:, 3:], 6e-6)):
        err = np.sqrt(np.sum((got - want) ** 2) / np.sum(want**2))
        assert err < tol


def test_force_at_a_point_is_force_and_torque_at_the_origin(setup, reference):
    """A force at a point of the support module equals the same force at the base origin
    plus the torque point x force, to first order: the lever of a body-fixed point turns
    with the support module, the space-fixed torque does not, so the runs differ by the
    support module's rotation since the start (relative), ~2e-6 rad here."""
    m, q = setup
    sim = Simulator(m, q)
    w = support_wrench(reference.disturbance, stream=2, duration=0.05).wrench
    point = np.array([0.3, 0.5, -1.2])
    a = sim.run(w, dt=DT, point=point)
    b = sim.run(at_base_origin(w, point), dt=DT)
    turned = float(np.max(np.linalg.norm(a.base[:, 3:], axis=1)))
    for x, y in ((a.platform, b.platform), (a.base, b.base)):
        np.testing.assert_allclose(x, y, rtol=0, atol=3 * turned * np.abs(x).max())
    # and the point matters: at the origin without the torque the response differs
    c = sim.run(w, dt=DT)
    assert np.abs(c.base - a.base).max() > 0.1 * np.abs(a.base).max()


def test_force_at_a_point_on_a_tilted_mount(tmp_path, reference):
    """The same equivalence with the base mounted turned on the support module, so that
    the point, given in base axes, must be carried into the support module's frame."""
    from dataclasses import replace

    sm = replace(reference.support_module, mount_rpy=np.array([0.1, 0.2, 0.3]), name="tilt")
    tilted = replace(reference, name="tilted", support_module=sm)
    m = PinocchioModel(write_urdf(tilted, tmp_path / "tilted.urdf"))
    coarse = appendix_a_model(tilted, np.zeros(3)).coarse
    sim = Simulator(m, m.solve_closed_loop(np.r_[coarse, 0.0, 0.0, 0.0]).q)
    w = support_wrench(reference.disturbance, stream=2, duration=0.05).wrench
    point = np.array([0.3, 0.5, -1.2])
    a = sim.run(w, dt=DT, point=point)
    b = sim.run(at_base_origin(w, point), dt=DT)
    turned = float(np.max(np.linalg.norm(a.base[:, 3:], axis=1)))
    for x, y in ((a.platform, b.platform), (a.base, b.base)):
        np.testing.assert_allclose(x, y, rtol=0, atol=3 * turned * np.abs(x).max())


def test_controller_sees_what_is_recorded(setup, reference):
    """The per-step measurement handed to the controller (plain floats) is the record's
    previous sample (vectorized), and its acceleration is the velocity difference."""
    m, q = setup
    sim = Simulator(m, q)
    w = support_wrench(reference.disturbance, stream=3, duration=0.02).wrench
    seen = []

    def controller(t, meas):
        seen.append(meas)
        return np.zeros(3)

    h = sim.run(w, dt=DT, controller=controller)
    assert len(seen) == h.samples
    for k in (1, 57, h.samples - 1):
        meas = seen[k]
        assert meas.t == pytest.approx(k * DT, rel=1e-12)
        # two paths to the same numbers: round-off of metre-scale world positions and
        # unit quaternions (~1e-15), and of velocity differences over dt for accelerations
        np.testing.assert_allclose(meas.base, h.base[k - 1], rtol=0, atol=2e-15)
        np.testing.assert_allclose(meas.platform, h.platform[k - 1], rtol=0, atol=2e-15)
        np.testing.assert_array_equal(meas.fine, h.fine[k - 1])
        np.testing.assert_allclose(meas.base_velocity, h.base_velocity[k - 1], rtol=0, atol=1e-15)
        np.testing.assert_allclose(
            meas.base_acceleration, h.base_acceleration[k - 1], rtol=0, atol=2e-11
        )


def test_a_constant_fine_force_deflects_its_leg_by_f_over_k(setup, reference):
    """Internal forces move no momentum; at rest the generalized stiffness of d_f is K_f,
    so a constant force f on fine leg 4 settles at d = (f/k_f, 0, 0). With the large
    damping the slowest suspension mode (~4 Hz, 30 % damped) decays as exp(-8 t): after
    1.5 s the transient is 1e-5 of the deflection."""
    m, q = setup
    big = reference.actuators.c_f_large
    sim = Simulator(m, q, damping={f"{n}_slide": big for n in m.leg_names[3:]})
    f = 10.0
    h = sim.run(np.zeros((15000, 6)), dt=DT, controller=lambda t, meas: np.array([f, 0.0, 0.0]))
    expect = np.array([f / reference.actuators.k_f, 0.0, 0.0])
    np.testing.assert_allclose(h.fine[-1], expect, rtol=0, atol=1e-4 * expect[0])
    np.testing.assert_allclose(h.fine_force[-1], [f, 0.0, 0.0], rtol=0, atol=0)


def test_a_leg_out_of_stroke_ends_the_run(setup, reference):
    """100 N on one leg of a 50 kN/m spring asks for 2 mm, beyond the 1.5 mm stroke: the
    run raises, or with stop_on_stroke ends early and says so."""
    m, q = setup
    sim = Simulator(m, q)
    push = lambda t, meas: np.array([100.0, 0.0, 0.0])  # noqa: E731
    with pytest.raises(EngineError, match="stroke"):
        sim.run(np.zeros((3000, 6)), dt=DT, controller=push)
    h = sim.run(np.zeros((3000, 6)), dt=DT, controller=push, stop_on_stroke=True)
    assert h.ended is not None and "stroke" in h.ended
    assert h.samples < 3000
    assert np.max(np.abs(h.fine[-1])) >= reference.actuators.fine_stroke[1] - 1e-9


def test_the_record_ends_at_the_first_state_out_of_stroke(setup, reference):
    """The stroke is checked after every step: the record ends at the first state at its
    stroke end (the one before is inside), the controller is called once per step of the
    record and never after it, and the error names that state's time."""
    m, q = setup
    sim = Simulator(m, q)
    limit = reference.actuators.fine_stroke[1] - 1e-9  # less STROKE_TOLERANCE
    calls = []

    def push(t: float, meas: object) -> np.ndarray:
        calls.append(t)
        return np.array([100.0, 0.0, 0.0])

    h = sim.run(np.zeros((3000, 6)), dt=DT, controller=push, stop_on_stroke=True)
    assert h.ended is not None
    assert np.max(np.abs(h.fine[-2])) < limit <= np.max(np.abs(h.fine[-1]))
    assert h.samples % pinocchio_sim.CHECK_EVERY != 0  # between two periodic checks
    assert len(calls) == h.samples == len(h.fine_force)
    with pytest.raises(EngineError, match=rf"stroke end at t = {h.samples * DT:.4f} s"):
        sim.run(np.zeros((3000, 6)), dt=DT, controller=push)


@pytest.mark.parametrize(
    ("output", "match"),
    [(np.zeros(2), "shape"), (np.array([0.0, np.nan, 0.0]), "finite"), ("abc", "three numbers")],
)
def test_a_bad_controller_output_is_refused(setup, output, match):
    m, q = setup
    sim = Simulator(m, q)
    with pytest.raises(ParameterError, match=match):
        sim.run(np.zeros((10, 6)), dt=DT, controller=lambda t, meas: output)


def test_bad_run_inputs_are_refused(setup):
    m, q = setup
    sim = Simulator(m, q)
    with pytest.raises(ParameterError, match="time step"):
        sim.run(np.zeros((10, 6)), dt=0.0)
    with pytest.raises(ParameterError, match="time step"):
        sim.run(np.zeros((10, 6)), dt=-1e-4)
    with pytest.raises(ParameterError, match="wrench"):
        sim.run(np.zeros((10, 5)), dt=DT)
    bad = np.zeros((10, 6))
    bad[3, 2] = np.inf
    with pytest.raises(ParameterError, match=r"wrench\[3\]"):
        sim.run(bad, dt=DT)


def test_a_diverging_run_is_refused(setup, monkeypatch):
    """A state that stops being finite is refused as diverged (here a 1e300 N fine force,
    with the stroke check out of the way so that the finiteness check is what fires)."""
    m, q = setup
    sim = Simulator(m, q)
    monkeypatch.setattr(pinocchio_sim, "stroke_reached", lambda *a, **k: None)
    with pytest.raises(EngineError, match="diverged"):
        sim.run(np.zeros((1000, 6)), dt=DT, controller=lambda t, meas: np.array([1e300, 0, 0]))
