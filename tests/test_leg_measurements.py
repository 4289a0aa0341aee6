"""The fine legs' relative velocity measured in both engines (Measurement.fine_velocity)
and a controller reading it in the loop: the reading against the engines' own positions,
the runs against Pinocchio's linearization closed with the same discrete controller, and
PyBullet against Pinocchio."""

from __future__ import annotations

import numpy as np
import pytest

from psm.control import loop as cl
from psm.control.base import FORCES, Controller, DiscreteStateSpace, LinearController
from psm.engines.pybullet import PyBulletModel
from psm.engines.pybullet_dynamics import run
from psm.errors import ParameterError
from psm.model.support import body_com_in_base
from psm.signals.excitation import at_base_origin
from psm.signals.timedomain import Measurement
from psm.validation import runs
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case, state_space

RPY = (8.5, 0.0, 0.0)
DT = 1e-4
N = 2000  # 0.2 s
C_DVF = 700.0  # [N*s/m], about psm.control.dvf's design on the reference
AMPLITUDE = 0.01


class Recorder(Controller):
    """Reads fine and fine_velocity every step, applies ``inner``'s forces."""

    reads = (("fine_velocity", 3),)

    def __init__(self, inner: Controller) -> None:
        self.inner, self.dt = inner, inner.dt
        self.fine: list[np.ndarray] = []
        self.rate: list[np.ndarray] = []

    def reset(self) -> None:
        self.inner.reset()

    def step(self, m: object) -> np.ndarray:
        self.fine.append(np.array(m.fine))  # type: ignore[attr-defined]
        self.rate.append(np.array(m.fine_velocity))  # type: ignore[attr-defined]
        return np.asarray(self.inner.step(m))


def _dvf() -> LinearController:
    r = DiscreteStateSpace(np.zeros((0, 0)), np.zeros((0, 3)), np.zeros((3, 0)),
                           -C_DVF * np.eye(3), DT, (("fine_velocity", 3),), FORCES)  # fmt: skip
    return LinearController(r)


@pytest.fixture(scope="module")
def ctx(reference, tmp_path_factory):
    return Context(design=reference, out_dir=tmp_path_factory.mktemp("o"), quick=True,
                   verbose=False)  # fmt: skip


@pytest.fixture(scope="module")
def wrench(ctx):
    return AMPLITUDE * runs.excitation(ctx, RPY).wrench[:N]


@pytest.fixture(scope="module")
def pinocchio_run(ctx, wrench):
    rec = Recorder(_dvf())
    point = body_com_in_base(ctx.design)
    h = runs.simulator(ctx, RPY).run(wrench, dt=DT, controller=rec, point=point)
    return h, rec


def _rel(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)))


def test_fine_velocity_is_the_rate_of_the_fine_displacement(pinocchio_run):
    """Semi-implicit Euler: ``d_(k+1) = d_k + dt v_(k+1)`` for a slide, so the measured
    rate at step k+1 is the displacement's difference over step k (``pin.integrate`` adds
    ``dt v`` to a slide's position: one rounding), to the round-off of a difference of
    displacements, ``eps |d| / dt``: 5e-14 of the rate's peak here, as PyBullet's
    (:func:`test_pybullet_with_dvf_meets_pinocchio`); 1e-12."""
    _, rec = pinocchio_run
    fine, rate = np.array(rec.fine), np.array(rec.rate)
    diff = np.diff(fine, axis=0) / DT
    np.testing.assert_allclose(rate[1:], diff, rtol=0, atol=1e-12 * np.abs(rate).max())


def test_pinocchio_with_dvf_meets_its_linearization(ctx, wrench, pinocchio_run):
    """The Pinocchio run with F = -c d_f' against Pinocchio's linearization closed with the
    same discrete controller and stepped by the same integrator (psm.control.loop), at 1 %
    of the design's wrench: what remains is the amplitude-dependent part, 2e-3 of the
    response at full amplitude for the feedforward runs and proportional to the amplitude
    (results: feedforward.exact_gains), so 2e-5 here; 5e-5 bounds it (measured 4e-7)."""
    h, _ = pinocchio_run
    ss = state_space(ctx, pose_case(ctx, ctx.design, RPY))
    u = at_base_origin(wrench, body_com_in_base(ctx.design))
    theta, _ = cl.simulate_discrete_loop(cl.discrete_loop(ss, _dvf(), DT), u)
    assert np.abs(h.fine_force).max() > 0.0
    assert _rel(h.platform, theta) < 5e-5, _rel(h.platform, theta)


def test_pybullet_with_dvf_meets_pinocchio(ctx):
    """PyBullet's run of the same loop at the design's full wrench against Pinocchio's,
    each controller reading the fine velocity from its own engine's state: the engines'
    agreement of the feedforward runs in results (1.6e-7 to 8.5e-7 relative, PyBullet's
    closure solver and its held joints); 5e-6 (measured 5.6e-8). PyBullet's reading of
    the fine velocity against its own displacements, as Pinocchio's
    (:func:`test_fine_velocity_is_the_rate_of_the_fine_displacement`): its step is
    semi-implicit Euler too, so the rate at step k+1 is the displacement difference over
    step k, to the round-off of differences of displacements (``eps |d| / dt``, 5e-14 of
    the rate's peak here); 1e-12 (measured 2.1e-14; the rate of the step before, 5e-2)."""
    w = runs.excitation(ctx, RPY).wrench[:N]
    point = body_com_in_base(ctx.design)
    h = runs.simulator(ctx, RPY).run(w, dt=DT, controller=_dvf(), point=point)
    job = runs._passive_job(ctx, RPY)
    rec = Recorder(_dvf())
    with PyBulletModel(job.urdf, fixed_support=False) as model:
        hb = run(model, job.coarse, w, dt=DT, settle_damping=job.settle_damping,
                 controller=rec, point=job.point)  # fmt: skip
    assert _rel(hb.platform, h.platform) < 5e-6, _rel(hb.platform, h.platform)
    fine, rate = np.array(rec.fine), np.array(rec.rate)
    assert fine.shape == (N, 3) and np.abs(rate).max() > 0.0
    diff = np.diff(fine, axis=0) / DT
    np.testing.assert_allclose(rate[1:], diff, rtol=0, atol=1e-12 * np.abs(rate).max())


def test_a_measurement_without_the_fine_velocity_says_so():
    z6, z3 = np.zeros(6), np.zeros(3)
    with pytest.raises(ParameterError, match="fine_velocity"):
        _ = Measurement(0.0, z6, z6, z6, z3, z3).fine_velocity


@pytest.fixture(scope="module")
def iff_design(ctx):
    from psm.control import iff

    return iff.design(pose_case(ctx, ctx.design, RPY).exact)


def test_discrete_iff_damps_as_designed(ctx, iff_design):
    """The engines' IFF (bilinear, the force sensor from the previous force and the
    sampled strut) in the analytic model's stepped loop: the fine-leg modes' least
    damping is the continuous design's (0.2) to the discretization at 4-6 Hz and 1e-4 s
    (w dt < 4e-3: the bilinear map and the step's hold and latency move the poles by
    ~w dt relative; 1e-2 of the damping; measured 0.2003)."""
    from psm.control import decentralized as dc
    from psm.model.sensors import sensed_realization

    model = pose_case(ctx, ctx.design, RPY).exact
    ss = sensed_realization(model)
    phi, *_ = cl.discrete_loop(ss, iff_design.controller(model, DT), DT)
    z = np.linalg.eigvals(phi).astype(complex)
    s = np.log(z[np.abs(z) > 0.0]) / DT  # the acceleration's and buffer's states sit at 0
    w = np.abs(dc.fine_modes(model))
    near = s[(s.imag > 0) & (np.abs(s) > 0.5 * w.min()) & (np.abs(s) < 2 * w.max())]
    zeta = float(np.min(-near.real / np.abs(near)))
    assert zeta == pytest.approx(dc.DAMPING, rel=1e-2), zeta


def test_engines_with_iff_meet_the_linear_loop(ctx, wrench, iff_design):
    """Pinocchio with the IFF at 1 % of the wrench against its linearization closed with
    the same controller (bound as for DVF: 5e-5), and PyBullet against Pinocchio at 1 %:
    PyBullet's absolute floor (its closure solver and held joints, 1.6e-7 to 8.5e-7 of
    the response in the feedforward runs at full amplitude) weighs 100 times more at 1 %,
    up to 8.5e-5: 1e-4. Measured 2.7e-7 and 5.1e-6."""
    model = pose_case(ctx, ctx.design, RPY).exact
    point = body_com_in_base(ctx.design)
    h = runs.simulator(ctx, RPY).run(wrench, dt=DT, controller=iff_design.controller(model, DT),
                                     point=point)  # fmt: skip
    ss = state_space(ctx, pose_case(ctx, ctx.design, RPY))
    u = at_base_origin(wrench, point)
    theta, _ = cl.simulate_discrete_loop(
        cl.discrete_loop(ss, iff_design.controller(model, DT), DT), u
    )
    assert np.abs(h.fine_force).max() > 0.0
    assert _rel(h.platform, theta) < 5e-5, _rel(h.platform, theta)
    job = runs._passive_job(ctx, RPY)
    with PyBulletModel(job.urdf, fixed_support=False) as pb_model:
        hb = run(pb_model, job.coarse, wrench, dt=DT, settle_damping=job.settle_damping,
                 controller=iff_design.controller(model, DT), point=job.point)  # fmt: skip
    assert _rel(hb.platform, h.platform) < 1e-4, _rel(hb.platform, h.platform)
