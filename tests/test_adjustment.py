"""The large-scale adjustment of Sec. 2.3: gradient and Newton, refusals."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from psm.errors import ConvergenceError, FineStrokeError, WorkspaceError
from psm.model.adjustment import adjust, adjust_path, default_step
from psm.model.kinematics import FINE, Geometry, displacements, forward_kinematics, jacobians
from psm.model.rotations import rotation_base_from_platform
from psm.paper import ADJUSTMENT_EPS

# +-0.1 rad (5.7 deg) per angle: the solver's range, past the stroke in some corners, so
# the stroke check is off where the solver alone is tested
targets = st.lists(st.floats(-0.1, 0.1), min_size=3, max_size=3)


@given(targets)
def test_newton_puts_the_fine_legs_at_zero(geometry, rpy):
    rpy = np.array(rpy)
    a = adjust(geometry, rpy, check=False)
    assert a.fine_residual < 1e-14
    # the coarse lengths with the fine legs at zero point the platform at the target
    fk = forward_kinematics(geometry, np.r_[a.coarse, 0.0, 0.0, 0.0])
    np.testing.assert_allclose(fk.pose.rpy, rpy, atol=1e-12)
    np.testing.assert_allclose(fk.pose.t, a.t, atol=1e-12)


@given(targets)
def test_gradient_and_newton_agree_within_the_eps_bound(geometry, rpy):
    rpy = np.array(rpy)
    g = adjust(geometry, rpy, method="gradient", eps=ADJUSTMENT_EPS, check=False)
    n = adjust(geometry, rpy, check=False)
    assert g.fine_residual < ADJUSTMENT_EPS
    # at the same eps Newton never needs more steps than steepest descent
    assert adjust(geometry, rpy, eps=ADJUSTMENT_EPS, check=False).iterations <= g.iterations
    n_f = jacobians(geometry, n.t, rotation_base_from_platform(rpy))[0][FINE, :3]
    bound = np.linalg.norm(g.displacements[FINE]) / np.linalg.svd(n_f, compute_uv=False)[-1]
    # first-order bound, second order O(eps^2 / L) ~ 4e-12 m
    assert np.linalg.norm(g.t - n.t) <= bound * (1 + 1e-4) + 1e-11


def test_gradient_to_tight_eps_reaches_the_newton_solution(geometry):
    rpy = np.radians([5.0, -3.0, 8.0])
    g = adjust(geometry, rpy, method="gradient", eps=1e-13)
    n = adjust(geometry, rpy)
    np.testing.assert_allclose(g.coarse, n.coarse, atol=1e-12)


def test_default_step_contracts_as_steepest_descent_at_its_best(geometry):
    """mu = 2 / (lambda_min + lambda_max) of N_f^T N_f contracts the linearized error by
    rho = (kappa - 1) / (kappa + 1) per step, kappa = lambda_max / lambda_min: from a
    residual d_0, max |d_f| <= sqrt(kappa) rho^k |d_0| (the error in t maps to d_f by
    N_f, whose condition is sqrt(kappa)), so the gradient method needs at most
    log(eps / (sqrt(kappa) |d_0|)) / log(rho) steps, one more for the nonlinearity at a
    target 0.6-1.1 deg from home (measured 19 of a bound of 20.0); a step of 1 /
    lambda_max instead, also stable, takes 30."""
    rpy = np.array([0.01, -0.01, 0.02])
    r = rotation_base_from_platform(rpy)
    n_f = jacobians(geometry, geometry.home_translation, r)[0][FINE, :3]
    lam = np.linalg.eigvalsh(n_f.T @ n_f)
    rho = (lam[-1] - lam[0]) / (lam[-1] + lam[0])
    d0 = float(np.linalg.norm(displacements(geometry, geometry.home_translation, r)[FINE]))
    steps = np.log(1e-6 / (np.sqrt(lam[-1] / lam[0]) * d0)) / np.log(rho)
    a = adjust(geometry, rpy, method="gradient", eps=1e-6)
    assert a.iterations <= np.ceil(steps) + 1
    slow = adjust(geometry, rpy, method="gradient", eps=1e-6, mu=1.0 / lam[-1])
    assert slow.iterations > np.ceil(steps) + 1


def test_the_gradient_step_is_taken_at_the_target(generated_0_text):
    """On a generated design (psm.design.generate, seed 0; its text committed as
    tests/data/generated_0.toml, the same numbers on every CPU) the yaw vertex (16.2
    deg) of the test paths turns the fine legs so far that N_f^T N_f's largest
    eigenvalue there exceeds 2 / mu of the step taken at home (by 0.24 %): steepest
    descent with the home step does not converge there in 1000 steps, while the step
    taken at the target does (the paper's gradient method, 141 steps)."""
    from psm.design import loads_design
    from psm.model.trajectories import paper_trajectories

    g = Geometry.from_design(loads_design(generated_0_text))
    home = default_step(g)
    worst = None
    for path in paper_trajectories(g, quick=True):
        for rpy in path.rpy:
            r = rotation_base_from_platform(rpy)
            n_f = jacobians(g, g.home_translation, r)[0][FINE, :3]
            top = float(np.linalg.eigvalsh(n_f.T @ n_f)[-1])
            if worst is None or top > worst[0]:
                worst = (top, rpy, r)
    assert worst is not None
    top, rpy, r = worst
    assert home > 2.0 / top  # the home step is beyond the limit at this target
    with pytest.raises(ConvergenceError, match="gradient"):
        adjust(g, rpy, method="gradient", eps=1e-6, mu=home, max_iter=1000)
    a = adjust(g, rpy, method="gradient", eps=1e-6)
    assert a.fine_residual < 1e-6


def test_target_outside_the_workspace_names_the_leg(geometry):
    with pytest.raises(WorkspaceError) as info:
        adjust(geometry, np.radians([0.0, 0.0, 25.0]))
    err = info.value
    assert 1 <= err.leg <= 3
    assert err.excess > 0.0
    assert f"coarse leg {err.leg}" in str(err) and "beyond its stroke end" in str(err)


def test_eps_beyond_the_fine_stroke_is_refused(geometry):
    with pytest.raises(FineStrokeError, match="adjustment tolerance eps"):
        adjust(geometry, np.zeros(3), method="gradient", eps=2e-3)


def test_bad_arguments(geometry):
    with pytest.raises(ValueError, match="rpy"):
        adjust(geometry, np.zeros(2))
    with pytest.raises(ValueError, match="method"):
        adjust(geometry, np.zeros(3), method="simplex")  # type: ignore[arg-type]
    with pytest.raises(ConvergenceError, match="gradient"):
        adjust(geometry, np.radians([5.0, 0.0, 0.0]), method="gradient", max_iter=2)


def test_path_is_warm_started(geometry):
    path = np.radians([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    out = adjust_path(geometry, path)
    assert out[0].iterations == 0
    d = displacements(geometry, out[-1].t, rotation_base_from_platform(path[-1]))
    np.testing.assert_allclose(d[FINE], 0.0, atol=1e-14)


@pytest.mark.parametrize(
    ("rpy", "match"),
    [
        ([np.nan, 0.0, 0.0], "roll = nan: an angle must be a finite number"),
        ([0.0, np.inf, 0.0], "pitch = inf"),
        ([0.0, 0.0, np.radians(1e308)], r"yaw = '1e\+308 deg': beyond the limit"),
        ([np.radians(181.0), 0.0, 0.0], r"181 deg.*beyond the limit \+-180 deg"),
        ([0.0, 0.0], "three angles"),
    ],
)
def test_a_bad_target_is_refused(geometry, rpy, match):
    from psm.errors import ParameterError

    with pytest.raises(ParameterError, match=match):
        adjust(geometry, rpy)
