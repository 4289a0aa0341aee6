"""The stability analysis (Eq. 56-64, psm.model.stability): the state-space realization of Eq.
25 against the frequency-domain formulas, the nominal poles, T two ways, the Nyquist
test, margins, delay margin and roots on loops whose answers are known in closed form,
the stepped loop's pole against a full eigen-decomposition, the mode fit, the delay
buffer."""

from __future__ import annotations

import numpy as np
import pytest

from psm.control import feedforward as ff
from psm.control import loop as cl
from psm.control import wrappers as wr
from psm.errors import ParameterError
from psm.model import stability as st
from psm.model import transmissibility as tr
from psm.model.dynamics import appendix_a_model
from psm.validation import claims_map as cmap
from psm.validation import stability_cases as sc

F = np.logspace(-1, 3, 200)


@pytest.fixture(scope="module")
def lsm(reference):
    return appendix_a_model(reference, np.zeros(3), support=reference.support_module_light).linear


@pytest.fixture(scope="module")
def osm(reference):
    return appendix_a_model(reference, np.zeros(3)).linear


def test_realization_is_eq_25(lsm):
    """The first-order realization's responses (platform and base per wrench, base per
    fine force) equal the direct solves of Eq. 25 and Eq. 43: the same model by a
    matrix inverse and by an eigen-free solve, to round-off (~1e-12 of the response)."""
    ss = st.realization(lsm)
    theta, base = tr.wrench_response(lsm, F)
    a, c = tr.plant(lsm, F)  # Eq. 43-44 from the eliminated blocks, not Eq. 25's matrices
    for got, want in (
        (ss.frequency_response(F, "platform", "fine_force"), a),
        (ss.frequency_response(F, "platform", "wrench"), theta),
        (ss.frequency_response(F, "base", "wrench"), base),
        (ss.frequency_response(F, "base", "fine_force"), c),
        (ss.frequency_response(F, "base_acc", "fine_force"), tr.laplace(F) ** 2 * c),
    ):
        scale = np.max(np.abs(want), axis=(1, 2), keepdims=True)
        assert np.max(np.abs(got - want) / scale) < 1e-9


def test_nominal_poles_are_eq57_and_the_held_support_modes(lsm, osm):
    """The ideal controller's closed loop: Eq. 57 and the support modes with the platform
    held; on the LSM and the OSM, round-off. Held, the support modes that carry the
    manipulator move away from the open-loop ones (the platform's mass no longer rides on
    springs), so the match is not the plant's own poles."""
    for model in (lsm, osm):
        g = ff.gains(model)
        poles = st.physical_poles(st.nominal_closed_loop(st.realization(model), g), 24)
        want = np.r_[st.eq57_roots(model), st.held_support_roots(model)]
        assert st.match_roots(poles, want) < 1e-9
        open_loop = np.linalg.eigvals(st.realization(model).a)
        held = st.held_support_roots(model)
        # held, they move by ~1e-5 (the support module outweighs the manipulator): four
        # orders above the 1e-9 the match is held to
        moved = np.min(np.abs(np.subtract.outer(held, open_loop)), axis=1) / np.abs(held)
        assert moved.max() > 1e-6
        assert np.all(poles.real < 0)


def test_no_support_modes_leaves_eq57_alone(lsm):
    from dataclasses import replace

    rigid = replace(
        lsm,
        support=replace(
            lsm.support,
            m_b12=np.zeros((6, 0)),
            m_b22=np.zeros((0, 0)),
            c_bm=np.zeros((0, 0)),
            k_bm=np.zeros((0, 0)),
            names=(),
        ),
    )
    assert st.held_support_roots(rigid).size == 0
    # without support modes the nominal closed loop's poles are Eq. 57's alone
    g = ff.gains(rigid, "exact")
    poles = st.physical_poles(st.nominal_closed_loop(st.realization(rigid), g), 24)
    assert st.match_roots(st.sort_roots(poles), st.sort_roots(st.eq57_roots(rigid))) < 1e-9


def test_t_from_its_definition_is_eq_63(lsm):
    g = ff.gains(lsm)
    t_def = np.eye(6) - st.sensitivity(lsm, g, F)
    t_63 = st.complementary(lsm, F)
    scale = np.linalg.norm(t_def, 2, axis=(1, 2))
    assert np.max(np.linalg.norm(t_def - t_63, 2, axis=(1, 2)) / scale) < 1e-10
    assert np.all(scale <= st.small_gain_bound(lsm, F) * (1 + 1e-12))


def _diag_loop(k: float):
    """``k / (s + 1)^3`` on three equal channels."""

    def fn(f):
        s = 2j * np.pi * np.asarray(f)
        return (k / (s + 1.0) ** 3)[:, None, None] * np.eye(3)

    return fn


@pytest.mark.parametrize(
    ("k", "critical", "rhp"),
    [
        # positive feedback, (s + 1)^3 = k: one real root in the right half-plane per
        # channel once k > 1
        (0.5, 1.0, 0),
        (2.0, 1.0, 3),
        # negative feedback, (s + 1)^3 = -k: a complex pair once k > 8
        (7.0, -1.0, 0),
        (10.0, -1.0, 6),
    ],
)
def test_nyquist_counts_the_right_half_plane_poles(k, critical, rhp):
    ny = st.nyquist(_diag_loop(k), 1e-4, 1e4, critical=critical)
    assert -ny.encirclements == rhp
    assert ny.stable == (rhp == 0)


def test_margins_and_delay_margin_of_a_first_order_loop():
    """``L = -2 e^(-s tau) / (s + 1)`` in positive feedback is the classic negative
    feedback of ``2 / (s + 1)``: gain crossover at w = sqrt(3), phase margin 120 deg,
    delay margin (2 pi / 3) / sqrt(3) = 1.2092 s; the Nyquist test flips across it and
    the root there sits on the imaginary axis at w = sqrt(3)."""

    def scalar(tau):
        def fn_s(s):
            out = np.zeros((s.shape[0], 3, 3), dtype=complex)
            out[:, 0, 0] = (np.exp(-s * tau) * (-2.0 / (s + 1.0)))[:, 0, 0]
            return out

        return fn_s

    f = np.logspace(-2, 2, 4000)
    m0 = st.margins(st.on_axis(scalar(0.0)), f, stable=True, stable_paper=True)
    (c,) = m0.gain_crossovers
    assert c.freq == pytest.approx(np.sqrt(3) / (2 * np.pi), rel=1e-9)
    assert m0.phase_margin_deg == pytest.approx(120.0, abs=1e-6)
    tau_m = st.delay_margin(m0.gain_crossovers, stable_at_zero=True)
    assert tau_m == pytest.approx(2 * np.pi / 3 / np.sqrt(3), rel=1e-9)
    # every branch: the root comes back to the axis every 2 pi / w later
    delays = st.crossing_delays(m0.gain_crossovers, 3 * tau_m + 2 * 2 * np.pi / np.sqrt(3))
    np.testing.assert_allclose(np.diff(delays), 2 * np.pi / np.sqrt(3), rtol=1e-9)
    assert st.nyquist(st.on_axis(scalar(0.99 * tau_m)), 1e-4, 1e3).stable
    assert not st.nyquist(st.on_axis(scalar(1.01 * tau_m)), 1e-4, 1e3).stable
    root = st.rightmost_root(scalar(tau_m), -0.01 + 1.7j)
    assert root.real == pytest.approx(0.0, abs=1e-9)
    assert root.imag == pytest.approx(np.sqrt(3), rel=1e-9)


def test_a_loop_unstable_without_delay_has_no_delay_margin():
    """``L = +2 / (s + 1)`` in positive feedback: 1 - L = 0 at s = +1, unstable with no
    delay. The Nyquist test says so (one encirclement of +1: |L(0)| = 2 > 1 on the
    positive real axis), the delay margin from its verdict is 0 although the loop has a
    gain crossover (|L| = 1 at w = sqrt(3)), and Newton finds the root at +1: it stops
    once its step is below 1e-12 |s|, and converging quadratically it is closer than
    that step by then (measured 6e-24): 1e-12."""

    def fn_s(s):
        out = np.zeros((s.shape[0], 3, 3), dtype=complex)
        out[:, 0, 0] = (2.0 / (s + 1.0))[:, 0, 0]
        return out

    ny = st.nyquist(st.on_axis(fn_s), 1e-4, 1e3)
    assert not ny.stable and ny.encirclements == -1
    f = np.logspace(-2, 2, 4000)
    m = st.margins(st.on_axis(fn_s), f, stable=ny.stable, stable_paper=True)
    (c,) = m.gain_crossovers
    assert c.freq == pytest.approx(np.sqrt(3) / (2 * np.pi), rel=1e-9)  # bisected to 1e-10
    assert st.delay_margin(m.gain_crossovers, stable_at_zero=ny.stable) == 0.0
    root = st.rightmost_root(fn_s, 0.5 + 0.1j)
    assert root == pytest.approx(1.0, abs=1e-12)


def test_the_minus_180_deg_crossing_of_a_third_order_loop():
    """``k / (s + 1)^3`` has phase -3 atan(w): -180 deg at w = tan(60 deg) = sqrt(3),
    where its gain is k / 8 (above one for k = 10, so it counts as the paper's phase
    crossover); no 0 deg crossing with gain above one (the phase leaves 0 at w = 0 and
    reaches -360 deg only as w -> inf); the gain crosses one at 1 + w^2 = k^(2/3). The
    crossings are bisected to 1e-10 relative: 1e-9."""
    f = np.logspace(-2, 2, 400)
    m = st.margins(_diag_loop(10.0), f, stable=False, stable_paper=True)
    np.testing.assert_allclose(m.phase_crossovers_180, [np.sqrt(3) / (2 * np.pi)], rtol=1e-9)
    assert m.phase_crossovers_0 == ()
    w = np.sqrt(10.0 ** (2 / 3) - 1.0)
    np.testing.assert_allclose([c.freq for c in m.gain_crossovers], [w / (2 * np.pi)] * 3,
                               rtol=1e-9)  # fmt: skip


def _resonance(a: float, zeta: float, w0: float):
    """``a w0^2 / (s^2 + 2 zeta w0 s + w0^2)`` on the first channel, and its poles."""

    def fn(f):
        s = 2j * np.pi * np.asarray(f)
        out = np.zeros((s.size, 3, 3), dtype=complex)
        out[:, 0, 0] = a * w0**2 / (s**2 + 2 * zeta * w0 * s + w0**2)
        return out

    poles = np.roots([1.0, 2 * zeta * w0, w0**2])
    return fn, poles


def test_margins_find_a_peak_between_two_samples():
    """A resonance whose peak (a / 2 zeta = 1.05) rises above one over 3e-4 of its
    frequency, between two points of a grid of 2.3 % steps: the crossings have no sign
    change on the grid; the resonance points of its poles find both, and so does the
    search between two samples just below one either side of the peak. Against the
    closed form: |L(jw)| = 1 where (w0^2 - w^2)^2 + (2 zeta
    w0 w)^2 = a^2 w0^4, a quadratic in w^2; and the delay margin is the first branch of
    w tau = arg L (arg L in [0, 2 pi))."""
    a, zeta, w0 = 0.0021, 0.001, 2 * np.pi * 4.5
    fn, poles = _resonance(a, zeta, w0)
    f = np.logspace(-1, 3, 400)
    assert not np.any(np.abs(fn(f)[:, 0, 0]) > 1.0)  # the grid alone sees no crossing
    # w^4 + (4 zeta^2 - 2) w0^2 w^2 + (1 - a^2) w0^4 = 0
    w2 = np.roots([1.0, (4 * zeta**2 - 2) * w0**2, (1 - a**2) * w0**4]).real
    want = np.sort(np.sqrt(w2)) / (2 * np.pi)
    # the grid's samples near the peak are below 1 / EXTREMUM_REACH: only the resonance
    # points of the loop's poles show it
    assert st.margins(fn, f, stable=True, stable_paper=True).gain_crossovers == ()
    m = st.margins(fn, f, stable=True, stable_paper=True, poles=poles)
    got = [c.freq for c in m.gain_crossovers if c.locus == 0]
    np.testing.assert_allclose(got, want, rtol=1e-9)  # brentq to 1e-10 in log f
    # a peak sampled just below one on either side (no sign change) is searched
    f2 = np.r_[f, want[0] * (1 - 1e-4), want[1] * (1 + 1e-4)]
    assert np.all(np.abs(fn(np.sort(f2))[:, 0, 0]) < 1.0)
    m2 = st.margins(fn, np.sort(f2), stable=True, stable_paper=True)
    np.testing.assert_allclose([c.freq for c in m2.gain_crossovers], want, rtol=1e-9)
    phase = np.angle(fn(want)[:, 0, 0]) % (2 * np.pi)
    tau = st.delay_margin(m.gain_crossovers, stable_at_zero=True)
    assert tau == pytest.approx(float(np.min(phase / (2 * np.pi * want))), rel=1e-8)


def _delayed_resonance(a: float, zeta: float, w0: float):
    """:func:`_resonance` with a delay: ``tau -> (f -> loop)``, and its poles."""
    fn, poles = _resonance(a, zeta, w0)

    def at(tau: float):
        return lambda f: np.exp(-2j * np.pi * np.asarray(f) * tau)[:, None, None] * fn(f)

    return at, poles


#: A resonance of static gain 0.3 and 5 % damping at 1 Hz in positive feedback: stable
#: without delay (1 - L(0) = 0.7), its peak 3 above one between two gain crossovers.
RES = (0.3, 0.05, 2 * np.pi)


def _res_crossovers() -> tuple[np.ndarray, np.ndarray]:
    """Its gain crossovers [rad/s] and the phase of L there [rad] in closed form: |L| = 1
    where (w0^2 - w^2)^2 + (2 zeta w0 w)^2 = a^2 w0^4, arg L = -atan2(2 zeta w0 w, w0^2 -
    w^2)."""
    a, zeta, w0 = RES
    w = np.sort(np.sqrt(np.roots([1.0, (4 * zeta**2 - 2) * w0**2, (1 - a**2) * w0**4]).real))
    return w, -np.arctan2(2 * zeta * w0 * w, w0**2 - w**2)


def test_delayed_turns_the_crossovers_as_the_delayed_loop_shows():
    """psm.model.stability.delayed (the crossovers of a loop without delay, turned by -w tau)
    against margins run on the delayed loop itself: the same frequencies (the delay
    leaves the modulus) and phases. Each side's crossing is bisected to 1e-10 relative,
    which moves the phase there by 1e-10 w |d arg L / dw| <= 1e-10 (w tau + 1 / zeta)
    rad, 2.2e-9 rad = 1.3e-7 deg at tau = 0.3 s: 2e-7 deg (measured 5e-9 against the
    closed form, 6e-14 between the two paths)."""
    at, poles = _delayed_resonance(*RES)
    f = np.logspace(-2, 2, 2000)
    m0 = st.margins(at(0.0), f, stable=True, stable_paper=True, poles=poles)
    for tau in (0.1, 0.3):
        want = st.delayed(m0.gain_crossovers, tau)
        got = st.margins(at(tau), f, stable=True, stable_paper=True, poles=poles).gain_crossovers
        np.testing.assert_allclose([c.freq for c in got], [c.freq for c in want], rtol=1e-9)
        turn = np.array([c.phase_deg for c in got]) - [c.phase_deg for c in want]
        np.testing.assert_allclose((turn + 180.0) % 360.0 - 180.0, 0.0, atol=2e-7)
        # and the turn is -360 f tau (mod 360) of the loop without delay, closed form
        w, phase = _res_crossovers()
        closed = np.degrees(phase - w * tau)
        diff = np.array([c.phase_deg for c in want]) - closed
        np.testing.assert_allclose((diff + 180.0) % 360.0 - 180.0, 0.0, atol=2e-7)


def test_a_loop_that_comes_back_against_a_nyquist_sweep():
    """The resonance's root pairs cross the imaginary axis at w tau = arg L + 2 pi k: out
    at the upper crossover w2 (destabilizing), in at the lower w1 (stabilizing). Its first
    unstable interval, in closed form, runs from (2 pi + arg L(w2)) / w2 = 0.497 s to (2
    pi + arg L(w1)) / w1 = 1.131 s, where the loop is stable again until w2's second
    branch at 1.381 s. claims_stability.unstable_until finds that end (the Nyquist test
    between two crossing delays), delay_margin the start, each to the bisection (1e-10
    relative in w, so ~1e-10 in tau: 1e-9); a sweep of the Nyquist test over delays says
    stable before the margin, unstable inside, stable after its end, unstable again after
    the next branch. A farther end than the gate's factor finds no end (infinite)."""
    from types import SimpleNamespace

    at, poles = _delayed_resonance(*RES)
    w, phase = _res_crossovers()
    start = (2 * np.pi + phase[1]) / w[1]
    end = (2 * np.pi + phase[0]) / w[0]
    again = (4 * np.pi + phase[1]) / w[1]
    assert start < end < again  # the resonance comes back: the test's premise
    f = np.logspace(-2, 2, 2000)
    ny0 = st.nyquist(at(0.0), 1e-4, 1e4, poles=poles)
    m0 = st.margins(at(0.0), f, stable=ny0.stable, stable_paper=True, poles=poles)
    margin = st.delay_margin(m0.gain_crossovers, stable_at_zero=ny0.stable)
    assert margin == pytest.approx(start, rel=1e-9)
    ctx = SimpleNamespace(quick=True)
    back = sc.unstable_until(ctx, at, m0.gain_crossovers, margin, 3.0 * margin, poles)
    assert back == pytest.approx(end, rel=1e-9)
    assert sc.unstable_until(ctx, at, m0.gain_crossovers, margin, 0.9 * end, poles) == np.inf
    for lo, hi, stable in ((0.0, start, True), (start, end, False), (end, again, True),
                           (again, 1.2 * again, False)):  # fmt: skip
        for tau in np.linspace(lo, hi, 7)[1:-1]:
            assert st.nyquist(at(float(tau)), 1e-4, 1e4, poles=poles).stable == stable, tau
    # the growth run's delay inside the interval: 1.5 margins (0.745 s) rounded to 10 ms
    assert sc.inside(margin, back, min(1.5 * margin, np.sqrt(margin * back))) in (0.74, 0.75)


def test_inside_rounds_where_it_stays_inside():

    assert sc.inside(0.1, 0.2, 0.1234) == 0.12  # 10 ms
    assert sc.inside(0.121, 0.125, 0.1234) == 0.123  # 0.12 is outside: 1 ms
    assert sc.inside(0.12341, 0.12342, 0.123415) == 0.123415  # both outside: as it is


def test_the_spot_delay_leaves_out_a_point_that_came_back(tmp_path, reference):
    """claims_stability.spot_delay on a map row built by hand: point 0 has the
    resonance's first unstable interval (0.497-1.131 s, :func:`test_a_loop_that_comes_
    back_against_a_nyquist_sweep`), point 1 a margin of 1.0 s and no end, points 2-3 are
    stable for any delay. The candidates are each point's own unstable delay: 0.74 or
    0.75 s for point 0 (1.5 margins, inside its interval), 1.5 s for point 1. At 0.745 s
    one point is unstable and three stable; at 1.5 s point 0 has come back and counts on
    neither side, so again one against two: a tie, and the shorter delay is taken. Were
    point 0 counted unstable at 1.5 s (its margin is below), the split would be two
    against two and 1.5 s would win. The map and the intervals are put in a Context in
    place of the design's (the map is a Need, the intervals are memoized)."""
    from types import SimpleNamespace

    from psm.validation.context import Context
    from psm.validation.work import memo_key

    at, poles = _delayed_resonance(*RES)
    f = np.logspace(-2, 2, 2000)
    ny0 = st.nyquist(at(0.0), 1e-4, 1e4, poles=poles)
    m0 = st.margins(at(0.0), f, stable=ny0.stable, stable_paper=True, poles=poles)
    margin = st.delay_margin(m0.gain_crossovers, stable_at_zero=ny0.stable)
    ctx = Context(design=reference, out_dir=tmp_path, quick=True, verbose=False)
    back = sc.unstable_until(ctx, at, m0.gain_crossovers, margin, 3.0 * margin, poles)
    row = [margin, 1.0, np.inf, np.inf]
    grid = SimpleNamespace(
        factors=np.array([0.5, 1.0]),
        dampings=np.arange(1.0, 5.0),
        delay_margin=np.array([[np.inf] * 4, row]),
    )
    ctx.override(cmap.map_need(ctx), cmap.MapResult(grid=grid, body=np.eye(6), light=1.0))
    ctx.memo[memo_key(cmap.point_interval, (1, 0))] = (margin, back)
    ctx.memo[memo_key(cmap.point_interval, (1, 1))] = (1.0, np.inf)
    assert cmap.spot_row(ctx) == 1
    factor = ctx.gates["stability.growth_rate"].param("unstable_delay_factor")
    assert factor == 1.5  # the numbers above
    assert cmap.spot_delay(ctx) == sc.inside(
        margin, back, min(factor * margin, np.sqrt(margin * back))
    )
    # without its end (a loop that never comes back), point 0 counts at 1.5 s
    ctx.memo[memo_key(cmap.point_interval, (1, 0))] = (margin, np.inf)
    del ctx.memo[memo_key(cmap.spot_delay, ())]  # memoized: made again from the new interval
    assert cmap.spot_delay(ctx) == 1.5


def test_nyquist_refuses_a_grid_that_ends_too_early():
    """Above the grid the loop must have decayed below TAIL_GAIN; below it, it must be
    small or static (no pole within STATIC_DECADE of the grid's start)."""
    with pytest.raises(ParameterError, match="upper end"):
        st.nyquist(_diag_loop(20.0), 1e-4, 0.5)  # |k / (s + 1)^3| = 0.558 at 0.5 Hz
    st.nyquist(_diag_loop(20.0), 1e-4, 5.0)  # 20 / (2 pi 5)^3 = 6e-4 at 5 Hz
    # a resonance at 1e-3 Hz of static gain 0.8: the grid from 2e-4 Hz is not below it
    fn, poles = _resonance(0.8, 0.1, 2 * np.pi * 1e-3)
    with pytest.raises(ParameterError, match="lower end"):
        st.nyquist(fn, 2e-4, 1.0, poles=poles)
    assert st.nyquist(fn, 1e-5, 1.0, poles=poles).stable  # static below 1e-4 Hz


def test_pade_delay_is_the_delay_where_it_holds():
    """Order 10 at w tau up to 4 rad: the approximant's error is ~4e-13 there (it matches
    2n = 20 terms of the series); order 9 would leave ~4e-11, so 1e-11 tells them apart."""
    tau = 0.1
    pd_ = st.pade_delay(tau, 10, 1)
    f = np.linspace(0.1, 4 / (2 * np.pi * tau), 50)
    h = pd_.frequency_response(f)[:, 0, 0]
    np.testing.assert_allclose(h, np.exp(-2j * np.pi * f * tau), atol=1e-11)


def test_loop_roots_against_a_pade_realization(lsm, reference):
    """The rightmost roots of det(E - L) by Newton from a Pade realization's poles: on the
    LSM at 0.17 s of delay (beyond its margin) one pair grows; Newton and Pade agree to
    the approximant's error."""
    g = ff.gains(lsm)
    filt = ff.Filters.from_control(reference.control)
    tau = 0.17
    fn = st.loop_fn(lsm, g, filt, tau)
    k = st.series(ff.controller_state_space(g, filt), st.pade_delay(tau, 10, 3))
    poles = st.closed_loop_poles(st.realization(lsm), k)
    poles = poles[(poles.real > -5) & (np.abs(poles) > 0.5)]
    roots = st.loop_roots(fn, poles)
    assert roots[0].real > 0
    assert np.min(np.abs(poles - roots[0])) < 1e-8 * abs(roots[0])
    # the root is a zero of det(E - L) indeed
    assert abs(np.linalg.det(np.eye(3) - fn(np.array([[[roots[0]]]]))[0])) < 1e-8


def test_discrete_root_is_an_eigenvalue_of_the_loop_with_its_buffer(lsm, reference):
    """The stepped loop's pole by Newton on its characteristic equation (buffer taken
    out) against the eigenvalues of the full matrix with the buffer as states."""
    dt = 1e-4
    g = ff.gains(lsm)
    ss = st.realization(lsm)
    ctrl = ff.DiscreteFeedforward(g, reference.control, dt)
    steps = 30
    phi_n, *_ = cl.discrete_loop(ss, ctrl, dt, steps)
    ev = np.log(np.linalg.eigvals(phi_n).astype(complex)) / dt
    phi, *_ = cl.discrete_loop(ss, ctrl, dt, 1)
    ns = phi.shape[0] - 3
    fn = st.loop_fn(lsm, g, ff.Filters.from_control(reference.control), steps * dt)
    start = st.rightmost_root(fn, -0.7 + 2j * np.pi * 4.35)
    got = st.discrete_root(phi[:ns, :ns], phi[:ns, ns:], phi[ns:, :ns], steps, start, dt)
    # eigenvalues of a 200-state matrix: ~1e-12 relative in z, 1e-8 in s = ln(z)/dt
    assert np.min(np.abs(ev - got)) < 1e-6 * abs(got)
    assert abs(got - start) < 0.05 * abs(start)  # the discretization is small


def test_delayed_loop_two_ways(lsm, reference):
    """The delay as a queue (simulate_delayed_loop) against the delay as 3 N states of
    discrete_loop, stepped with the same kick: the same linear recursion."""
    dt = 1e-4
    g = ff.gains(lsm)
    ss = st.realization(lsm)
    steps, n = 7, 400
    kick = np.zeros((n, 3))
    kick[:3] = [1.0, 0.0, -0.5]
    theta, applied = cl.simulate_delayed_loop(
        ss, ff.DiscreteFeedforward(g, reference.control, dt), dt, steps, kick
    )
    ctrl = ff.DiscreteFeedforward(g, reference.control, dt)
    phi, _, c, _ = cl.discrete_loop(ss, ctrl, dt, steps)
    gk = np.vstack([cl.discrete_force_input(ss, ctrl, dt), np.zeros((3 * steps, 3))])
    z = np.zeros(phi.shape[0])
    want = np.empty((n, 3))
    for k in range(n):
        z = phi @ z + gk @ kick[k]
        want[k] = (c @ z)[:3]
    np.testing.assert_allclose(theta, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())
    assert np.all(applied[:steps, 1] == 0.0)  # nothing but the kick before the buffer fills


def test_delayed_and_kicked_controllers():
    calls = iter(np.arange(20, dtype=float))

    def inner(t, m):
        return np.full(3, next(calls))

    # the kick lasts beyond the buffer's fill: it adds to the delayed force, not replaces it
    ctrl = wr.Kicked(wr.Delayed(inner, 3), [1.0, 2.0, 3.0], 5)
    out = np.array([ctrl(0.0, None) for _ in range(7)])
    np.testing.assert_array_equal(out[:, 0], [1.0, 1.0, 1.0, 1.0 + 0.0, 1.0 + 1.0, 2.0, 3.0])
    np.testing.assert_array_equal(out[:5, 2], [3.0, 3.0, 3.0, 3.0, 4.0])
    with pytest.raises(ParameterError, match="delay steps"):
        wr.Delayed(inner, -1)
    with pytest.raises(ParameterError, match="kick force"):
        wr.Kicked(inner, [1.0, np.nan, 0.0], 1)


def test_fit_mode_recovers_a_known_mode():
    """One mode: exact to the optimizer's tolerance. A faster-decaying second mode still
    present in the window (from 0.5 s, 5 e^-4 ~ 0.1 of the first there) pulls the
    one-mode fit by ~5e-5 in rate: 1e-4 holds it, a fit that ignored the window's start
    or the second mode's decay would not."""
    t = np.arange(0, 6, 1e-3)
    y = np.column_stack(
        [np.exp(0.3 * t) * np.cos(2 * np.pi * 4.5 * t + 0.4), 0.2 * np.exp(0.3 * t) *
         np.sin(2 * np.pi * 4.5 * t)]
    )  # fmt: skip
    fit = st.fit_mode(t, y, 2.0)
    assert fit.sigma == pytest.approx(0.3, abs=1e-8)
    assert fit.freq == pytest.approx(4.5, rel=1e-9)
    assert fit.residual < 1e-8
    y2 = y + 5.0 * np.exp(-8.0 * t)[:, None] * np.cos(2 * np.pi * 11.0 * t)[:, None]
    fit2 = st.fit_mode(t, y2, 0.5)
    assert fit2.sigma == pytest.approx(0.3, abs=1e-4)
    assert fit2.freq == pytest.approx(4.5, rel=1e-5)


def test_refusals():
    with pytest.raises(ParameterError, match="delay"):
        st.check_delay(-0.01)
    with pytest.raises(ParameterError, match="delay"):
        st.check_delay(float("inf"))
    with pytest.raises(ParameterError, match="order"):
        st.pade_delay(0.02, 0, 3)
    with pytest.raises(ParameterError, match="frequency range"):
        st.nyquist(_diag_loop(1.0), 10.0, 1.0)
    with pytest.raises(ParameterError, match="critical"):
        st.nyquist(_diag_loop(1.0), 1.0, 10.0, critical=2.0)
    with pytest.raises(ParameterError, match="record"):
        st.fit_mode(np.arange(10.0), np.zeros(10), 0.0)


def test_winding_counts_the_closed_form():
    """``k / (s + 1)^3`` on three channels in positive feedback: ``1 - k / (s + 1)^3`` has
    no right-half-plane zero for k < 1 and one real one for k > 1 on each channel (three
    encirclements, counted negative in this orientation, as :func:`nyquist` counts them);
    a grid too coarse to count gives None."""
    f = np.logspace(-3, 3, 3000)
    for k, want in ((0.5, 0), (2.0, -3)):
        det = np.linalg.det(np.eye(3) - _diag_loop(k)(f))
        assert st.winding(det) == want
    assert st.winding(np.exp(1j * np.array([0.0, 1.0, 2.5]))) is None


def test_zeros_refines_each_bracket_to_its_tolerance():
    """Known zeros f0 of ``f^2 - f0^2`` in brackets around them: brentq on log frequency to
    ZERO_XTOL = 1e-10 puts each within 1e-10 relative (a width in log f is a relative
    width in f). A bracket whose ends' fresh evaluation shows no sign change (a sample at
    a zero to round-off) gives its end nearer zero; no bracket, no zero."""
    f0 = np.array([0.37, 5.42, 812.0])

    def g(f):
        return f**2 - f0[np.argmin(np.abs(np.log(f[:, None] / f0[None])), axis=1)] ** 2

    got = st._zeros(g, f0 / 1.3, f0 * 1.1)
    np.testing.assert_allclose(got, f0, rtol=st.ZERO_XTOL, atol=0)
    # both ends above the zero at 5.42 Hz: the lower end, nearer it
    np.testing.assert_array_equal(st._zeros(g, [5.5], [6.0]), [5.5])
    assert st._zeros(g, [], []).shape == (0,)
