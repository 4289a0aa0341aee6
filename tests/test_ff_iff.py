"""The paper's feedforward plus IFF as one discrete controller
(psm.control.ff_damped.plain_sum, the time domain's ``ff_iff``): its discrete realization
against the frequency-domain ``feedforward + iff`` of psm.validation.controller_loops
(the sum of the paper's K_we and the IFF's gains, closed through the total force)."""

from __future__ import annotations

import numpy as np
import pytest

from discrete_bounds import assert_meets_continuous_gains
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.validation import controller_loops as cl
from psm.validation import runs
from psm.validation.context import Context

RPY = TEST_ORIENTATIONS_DEG[0]


@pytest.fixture(scope="module")
def ctx(tmp_path_factory, reference):
    c = Context(design=reference, out_dir=tmp_path_factory.mktemp("ffiff"), quick=True,
                verbose=False)  # fmt: skip
    yield c
    c.close()


def test_it_is_a_leg_controller_of_the_time_domain():
    assert runs.LEG_CONTROLLERS["ff_iff"] == "feedforward + iff" in cl.CONTROLLERS


def test_discrete_controller_meets_the_frequency_domain_sum(ctx):
    """The discrete realization the engines step against the continuous ``F = (E -
    K_u)^-1 (K_b q_b + K_d d_f)`` of ``feedforward + iff`` (the paper's Appendix A K_we
    on the base motion, the IFF's on the strut and on the total force), per frequency
    over 0.1-1000 Hz, relative in the 2-norm; the same bound as the damped-strut
    feedforward's (tests/test_ff_damped.py), for the same reasons: the IFF's input takes
    the previous step's total force (one step in a loop of gain |H / (1 - H)| = g / |s +
    omega_i + g| < 1: at most ``w dt``),
    the digital low-pass departs from ``M`` by its phase error (base path only), the
    bilinear maps warp by ``(w dt)^2 / 12``."""
    f = np.geomspace(0.1, 1000.0, 200)
    assert_meets_continuous_gains(
        runs._leg_realization(ctx, RPY, "ff_iff"),
        cl.gains(cl.designs(ctx, RPY), "feedforward + iff", f),
        ctx.design.control,
        ctx.design.disturbance.time_step,
        f,
    )


def test_the_sum_differs_from_the_damped_strut_feedforward(ctx):
    """Not the damped-strut controller under another name: the base path differs by the
    inertial correction H M K_acc (and the gains, Appendix A against exact), far above
    the discretization bound above (> 10 % at 10 Hz, where the two bounds are ~1 %)."""
    f = np.array([10.0])
    a = runs._leg_realization(ctx, RPY, "ff_iff").frequency_response(f)[:, :, :6]
    b = runs._leg_realization(ctx, RPY, "ff_damped").frequency_response(f)[:, :, :6]
    assert np.linalg.norm(a[0] - b[0], 2) > 0.1 * np.linalg.norm(b[0], 2)
