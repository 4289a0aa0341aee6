"""The stability map (psm.model.stability_map): its bus-mass shortcut against the support
module rebuilt, every point's verdict and delay margin against the per-point loop
analysis of psm.model.stability, its ``v`` (Eq. 41) against a dense grid, and refusals."""

from __future__ import annotations

import numpy as np
import pytest

from psm.control import feedforward as ff
from psm.errors import ParameterError
from psm.model import stability as st
from psm.model import stability_map as smap
from psm.model import transmissibility as tr
from psm.model.dynamics import appendix_a_model

F = np.logspace(-1, 3, 200)


@pytest.fixture(scope="module")
def osm(reference):
    return appendix_a_model(reference, np.zeros(3)).linear


def _bus(design):
    from psm.model.inertia import part_inertia
    from psm.model.rotations import rotation_base_from_platform

    sm = design.support_module
    to_b = rotation_base_from_platform(sm.mount_rpy).T
    return part_inertia(sm.body, to_b @ (np.zeros(3) - sm.mount_position), to_b)


def test_with_bus_mass_is_the_scaled_support_module(reference, osm):
    """The map's shortcut (the bus inertia added into M_eb) against the support module
    rebuilt with the bus scaled (psm.model.support.scaled_support through support_matrices):
    the same sums, to round-off of ~1e4 kg entries."""
    from psm.model.support import scaled_support

    for factor in (0.1, 2.0):
        sm = scaled_support(reference.support_module, mass=factor)
        want = appendix_a_model(reference, np.zeros(3), support=sm).linear
        got = smap.with_bus_mass(osm, _bus(reference), factor)
        scale = np.abs(want.m_eb).max()
        assert np.abs(got.m_eb - want.m_eb).max() <= 1e-13 * scale
        assert np.abs(got.support.m_b - want.support.m_b).max() <= 1e-13 * scale
        # everything else is the bus's mass alone: unchanged
        for name in ("m_ef", "m_efb", "k_f", "c_f", "j_theta_f", "j_theta_b"):
            np.testing.assert_array_equal(getattr(got, name), getattr(want, name))
        for name in ("m_b12", "m_b22", "k_bm", "c_bm"):
            np.testing.assert_array_equal(getattr(got.support, name), getattr(want.support, name))


def test_stability_map_against_the_per_point_loci(reference, osm):
    """Every point of a small map against the analysis of that one plant: the Nyquist
    verdict without delay and the delay margin from the refined crossovers on its own
    grid with the resonance points of its poles (margins + delay_margin). Both refine
    the crossings (regula falsi to 1e-12 in log frequency, brentq to 1e-10 in log
    frequency), so the margins agree to ~1e-9: 1e-7 leaves
    room for the phase slope near the lightly damped suspension (~50 rad per unit log f)."""
    filt = ff.Filters.from_control(reference.control)
    la = appendix_a_model(reference, np.zeros(3)).linear

    def gains(c):
        return ff.gains(la.with_damping(c), "Appendix A")

    body = _bus(reference)
    factors, dampings = [0.1, 0.3, 1.0], [reference.actuators.c_f, 150.0]
    m = smap.stability_map(osm, body, factors, dampings, gains, filt, np.geomspace(1e-2, 1e4, 800))
    grid = np.logspace(-2, 4, 4000)
    finite = 0
    for i, k in enumerate(factors):
        for j, c in enumerate(dampings):
            plant = smap.with_bus_mass(osm.with_damping(c), body, k)
            fn = st.on_axis(st.loop_fn(plant, gains(c), filt, 0.0))
            poles = st.open_loop_poles(plant, gains(c), filt)
            stable = st.nyquist(fn, 1e-2, 1e4, poles=poles).stable
            assert stable == (m.delay_margin[i, j] > 0)
            crossovers = st.margins(
                fn, grid, stable=True, stable_paper=True, poles=poles
            ).gain_crossovers
            want = st.delay_margin(crossovers, stable_at_zero=stable)
            if np.isfinite(want):
                finite += 1
                assert m.delay_margin[i, j] == pytest.approx(want, rel=1e-7)
            else:
                assert np.isinf(m.delay_margin[i, j])
                assert m.peak_gain[i, j] < 1.0
    # both kinds of point are in the test: finite margins and stable for any delay
    assert 0 < finite < len(factors) * len(dampings)


@pytest.mark.parametrize("scale", [1.0, 3.0, -3.0])
def test_stability_map_verdict_without_delay(reference, osm, scale):
    """The map's verdict without delay (margin 0: unstable) against the Nyquist test on a
    20000-point grid seeded at the loop's poles, at light dampings (0.5-2 N*s/m: the
    suspension resonances narrower than the map's grid) and with the paper's gains scaled
    or reversed, so that both verdicts occur."""
    filt = ff.Filters.from_control(reference.control)
    body = _bus(reference)

    def gains(c):
        g = ff.gains(osm.with_damping(c), "exact")
        return ff.Gains(acc=scale * g.acc, vel=scale * g.vel, dis=scale * g.dis, source="")

    factors, dampings = [0.02, 0.1, 0.3], [0.5, 2.0, reference.actuators.c_f]
    m = smap.stability_map(osm, body, factors, dampings, gains, filt, np.geomspace(1e-2, 1e4, 800))
    verdicts = set()
    for i, k in enumerate(factors):
        for j, c in enumerate(dampings):
            plant = smap.with_bus_mass(osm.with_damping(c), body, k)
            fn = st.on_axis(st.loop_fn(plant, gains(c), filt, 0.0))
            poles = st.open_loop_poles(plant, gains(c), filt)
            truth = st.nyquist(fn, 1e-2, 1e4, points=20000, poles=poles).stable
            assert (m.delay_margin[i, j] > 0) == truth, (k, c)
            verdicts.add(truth)
    if scale != 1.0:
        assert verdicts == {True, False}


def test_stability_map_mobility_is_eq_41_on_a_dense_grid(reference, osm):
    """v refined at the grid's peaks against ``transmissibility.mobile_base_factor`` on a
    grid of 0.005 % steps around the array modes: a peak of damping ratio 0.005 sampled
    that finely is low by at most (step / 2 zeta)^2 / 2 ~ 1e-5 relative."""
    filt = ff.Filters.from_control(reference.control)
    body = _bus(reference)
    m = smap.stability_map(
        osm, body, [0.2], [reference.actuators.c_f],
        lambda c: ff.gains(osm.with_damping(c), "exact"), filt, np.geomspace(1e-2, 1e4, 800),
    )  # fmt: skip
    dense = np.geomspace(0.2, 3.0, 60000)
    want = tr.mobile_base_factor(smap.with_bus_mass(osm, body, 0.2), dense)
    assert m.mobility[0] == pytest.approx(want, rel=2e-5)
    assert m.mobility[0] >= want * (1 - 1e-12)  # the refined peak is the true sup


def test_stability_map_refusals(reference, osm):
    filt = ff.Filters.from_control(reference.control)
    body = _bus(reference)

    def gains(c):
        return ff.gains(osm.with_damping(c), "exact")

    with pytest.raises(ParameterError, match="map grid"):
        smap.stability_map(osm, body, [], [23.2], gains, filt, F)
    with pytest.raises(ParameterError, match="map grid"):
        smap.stability_map(osm, body, [1.0], [-1.0], gains, filt, F)
    # a grid ending inside the light module's loop resonance (the gain above one there)
    with pytest.raises(ParameterError, match="map frequency grid"):
        smap.stability_map(osm, body, [0.1], [23.2], gains, filt, np.geomspace(1e-2, 4.5, 200))
