"""Records and gates: the record helpers, the reference marker, thresholds read from
gates.toml, and the new agreement gates shown to fail when one side is perturbed beyond
their tolerance."""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import replace

import numpy as np
import pytest

from perturb import drop, forget, memo_keys, overridden, perturbed, restored, result
from psm.errors import PsmError
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.validation import claims_feedforward_time as cft
from psm.validation import claims_growth as cgr
from psm.validation import claims_map as cmap
from psm.validation import claims_time, claims_transmissibility, runs
from psm.validation import claims_unmodeled as cun
from psm.validation import feedforward_loops as ffl
from psm.validation import stability_cases as sc
from psm.validation.context import Context
from psm.validation.dynamics_cases import _pose_case, _state_space, pose_case
from psm.validation.gates import Gate, Record, agreement_record, load_gates, paper_record
from psm.validation.work import memo_key


def _gate(**kw) -> Gate:
    return Gate(id="x.y", kind=kw.pop("kind", "paper"), why="test", **kw)


def test_paper_record_outcome_against_the_expected_one():
    gate = _gate(expected="reproduced", unit="dB")
    ok = paper_record(gate, paper=0.0, values={"analytic": 0.1}, reproduced=True, detail="d")
    bad = paper_record(gate, paper=0.0, values={"analytic": 9.0}, reproduced=False, detail="d")
    assert (ok.status, ok.gate_failed()) == ("reproduced", False)
    assert (bad.status, bad.gate_failed()) == ("not reproduced", True)
    assert ok.unit == "dB" and ok.kind == "paper"


def test_the_reference_source_is_marked_not_numbered():
    gate = _gate(kind="agreement", tolerance=1e-6)
    rec = agreement_record(
        gate, values={"analytic": 1e-9, "pinocchio": None}, reference="pinocchio",
        deviation=1e-9, detail="d",
    )  # fmt: skip
    data = rec.to_json()
    assert data["reference"] == "pinocchio" and data["values"]["pinocchio"] is None
    back = Record.from_json(data)
    assert back.reference == "pinocchio" and back.status == "pass" and not back.gate_failed()
    unmarked = agreement_record(gate, values={"analytic": 2e-6}, deviation=2e-6, detail="d")
    assert "reference" not in unmarked.to_json()
    assert Record.from_json(unmarked.to_json()).gate_failed()


def test_thresholds_live_in_gates_toml():
    gates = load_gates()
    engines = gates["transmissibility.engines_db"]
    assert engines.param("coherence") == 0.99
    assert engines.param("family_alpha") == 0.01
    assert engines.param("bound_ratio") == 1.0
    assert gates["transmissibility.feedthrough"].param("far_hz") == 1e9
    with pytest.raises(PsmError, match=r"no parameters\.nope"):
        engines.param("nope")


def test_claims_read_their_thresholds_from_the_file(tmp_path, reference):
    """Changing a threshold in gates.toml changes the claim's outcome: the code holds
    none of its own. The worst cond(J_lp), 8.6, fails a limit of 5."""
    from psm.validation import claims_kinematics
    from psm.validation.gates import gates_path

    text = gates_path().read_text(encoding="utf-8")
    assert "parameters = { max_condition = 1e8 }" in text
    changed = text.replace("max_condition = 1e8", "max_condition = 5.0")
    path = tmp_path / "gates.toml"
    path.write_text(changed, encoding="utf-8")
    for gates, conditioning in ((load_gates(), "reproduced"), (load_gates(path), "not reproduced")):
        c = Context(design=reference, out_dir=tmp_path / "out", quick=True, verbose=False,
                    gates=gates)  # fmt: skip
        try:
            assert claims_kinematics.conditioning(c).status == conditioning
        finally:
            c.close()


# --------------------------------------------------------------------------------------
# the new agreement gates fail when one side is perturbed


@pytest.fixture(scope="module")
def ctx(tmp_path_factory, reference):
    c = Context(design=reference, out_dir=tmp_path_factory.mktemp("gates"), quick=True,
                verbose=False)  # fmt: skip
    yield c
    c.close()


def test_plant_engines_fails_on_a_perturbed_mass(ctx):
    """A 1e-5 relative change of M_ef on the analytic side moves the lightly damped
    suspension resonances by 5e-6, which their quality factor (~80) turns into ~1e-3 of
    the plant near them: far beyond the 1e-6 tolerance."""
    assert claims_transmissibility.plant_engines(ctx).status == "pass"
    # the design's own pose cases (its support module), one per orientation
    own = ("design", ctx.design.content_hash)
    keys = [k for k in memo_keys(ctx, _pose_case) if k[2] == own and k[4] is None]
    assert len(keys) == len(TEST_ORIENTATIONS_DEG)
    with restored(ctx):
        for k in keys:
            case = ctx.memo[k]
            ctx.memo[k] = replace(
                case, exact=replace(case.exact, m_ef=case.exact.m_ef * (1 + 1e-5))
            )
        record = claims_transmissibility.plant_engines(ctx)
        assert record.status == "fail" and record.gate_failed()


@pytest.mark.parametrize("engine", ["pinocchio", "pybullet"])
def test_time_response_fails_on_a_perturbed_engine(ctx, engine):
    """The bound on the platform groups is D + N + K ~ 3e-3 of the signal (quick run): an
    engine whose platform rotation is 1 % larger must fail the gate. An engine's error is
    in all its runs: for Pinocchio also in the 1 %-amplitude run that measures N, where a
    scale error cancels (it is linear), so N cannot absorb it."""
    rpy = TEST_ORIENTATIONS_DEG[0]
    assert claims_time.time_response_engines(ctx).status == "pass"
    needs = [runs.passive(ctx, engine, rpy)] + (
        [runs.pinocchio_small(ctx, rpy)] if engine == "pinocchio" else []
    )
    with restored(ctx):
        for n in needs:
            h = ctx.result(n)
            ctx.override(n, replace(h, platform=h.platform * 1.01))
        record = claims_time.time_response_engines(ctx)
        assert record.status == "fail" and record.values[engine] > 1.0


def test_time_response_fails_on_a_slightly_wrong_linear_model(ctx):
    """The reference side: every stiffness of the linearization 0.1 % softer against its
    mass (each suspension and array mode 0.05 % lower) shifts the lightly damped
    resonances by more than the bound allows, and the gate fails for both engines. Both
    linear runs (exact and the engines' integrator) are redone from the changed model, so
    the integrator part D of the bound stays consistent."""
    rpy = TEST_ORIENTATIONS_DEG[0]
    assert claims_time.time_response_engines(ctx).status == "pass"
    args = (pose_case(ctx, ctx.design, rpy), None)
    ss = result(ctx, _state_space, args)
    n = ss.a.shape[0] // 2
    a = ss.a.copy()
    a[n:, :n] /= 1.001
    with perturbed(ctx, _state_space, args, replace(ss, a=a)):
        forget(ctx, runs.linear(ctx, rpy, "zoh"), runs.linear(ctx, rpy, "semi-implicit euler"))
        record = claims_time.time_response_engines(ctx)
        assert record.status == "fail"
        assert record.values["pinocchio"] > 1.0 and record.values["pybullet"] > 1.0


def test_time_response_record_states_how_it_was_made(ctx):
    record = claims_time.time_response_engines(ctx)
    made = record.extra["record"]
    assert made["dt_s"] == ctx.design.disturbance.time_step
    assert made["latency_s"] == made["dt_s"]
    assert made["duration_s"] == pytest.approx(ctx.record_length)
    assert "semi-implicit Euler" in made["integrators"]["pinocchio"]
    assert "semi-implicit Euler" in made["integrators"]["pybullet"]
    assert record.reference == "analytic" and record.values["analytic"] is None
    floors = record.extra["noise_floor"]
    assert set(floors) == {"pinocchio", "pybullet"}
    assert all(np.isfinite(f["platform_rms_rad"]) for f in floors.values())


# --------------------------------------------------------------------------------------
# the feedforward agreement gates fail when one side is perturbed


def test_ideal_exact_fails_on_inconsistent_gains(ctx, monkeypatch):
    """K_wop cancels G_P only with the gains of the model it acts on: a mass gain off by
    1e-6 leaves ~1e-6 of the feedthrough, far above the 1e-9 tolerance."""
    from psm.control import feedforward as ff
    from psm.validation import claims_feedforward as cf

    assert cf.ideal_exact(ctx).status == "pass"
    real = ff.gains

    def off(model, source=""):
        g = real(model, source)
        return ff.Gains(g.acc * (1 + 1e-6), g.vel, g.dis, g.source)

    with restored(ctx):
        drop(ctx, ffl._loop)
        monkeypatch.setattr(ff, "gains", off)
        try:
            record = cf.ideal_exact(ctx)
            assert record.status == "fail" and record.values["analytic"] > 1e-7
        finally:
            monkeypatch.undo()


def test_max_attenuation_agreement_fails_on_a_perturbed_closed_loop(ctx):
    """Pinocchio's closed loop off by 1e-6 of the passive transmissibility fails the
    1e-7 tolerance of the analytic-against-Pinocchio agreement."""
    from dataclasses import replace as dc_replace

    from psm.validation import claims_feedforward as cf

    assert cf.max_attenuation(ctx).agreement["status"] == "pass"
    # the loops of the design under validation (not of its ideal variant)
    own = ("design", ctx.design.content_hash)
    keys = [k for k in memo_keys(ctx, ffl._loop) if k[3] == own]
    assert len(keys) == len(TEST_ORIENTATIONS_DEG)
    with restored(ctx):
        for k in keys:
            lp = ctx.memo[k]
            active = dict(lp.active)
            active["pinocchio paper"] = active["pinocchio paper"] + 1e-6 * lp.passive["exact"]
            ctx.memo[k] = dc_replace(lp, active=active)
        drop(ctx, cf.attenuation)
        record = cf.max_attenuation(ctx)
        assert record.agreement["status"] == "fail" and record.gate_failed()
        assert record.agreement["deviation"]["analytic"] > 1e-7


def test_max_attenuation_agreement_fails_when_pybullet_parts_from_pinocchio(ctx):
    """PyBullet's identified active sigma_max 5 % off Pinocchio's exceeds the resolution
    it is held to, the time-domain engines' comparison's a N + closures (~2e-5 here); and
    with no coherent point judged the check fails rather than passes."""
    from psm.validation import claims_feedforward as cf

    assert cf.max_attenuation(ctx).agreement["status"] == "pass"
    args = ("pybullet", TEST_ORIENTATIONS_DEG[0])
    f, sv_a, sv_p = result(ctx, cf._engine_identification, args)
    with perturbed(ctx, cf._engine_identification, args, (f, 1.05 * sv_a, sv_p),
                   dropping=(cf.attenuation,)):  # fmt: skip
        record = cf.max_attenuation(ctx)
        assert record.agreement["status"] == "fail"
        assert record.agreement["deviation"]["pybullet"] > 1.0
    with perturbed(ctx, cf._engine_identification, args, (f[:0], sv_a[:0], sv_p[:0]),
                   dropping=(cf.attenuation,)):  # fmt: skip
        assert cf.max_attenuation(ctx).agreement["status"] == "fail"


@pytest.mark.parametrize("engine", ["pinocchio", "pybullet", "mujoco"])
def test_rms_prediction_fails_when_an_engine_is_off(ctx, engine):
    """An engine whose active RMS were ten times what it is lies many standard
    deviations from the Parseval prediction: the spread of a quick run's 3 s window is
    ~70 % (the residual sits on the lightly damped 4.3 Hz modes), so ten times is ~13
    standard deviations, beyond the 3.3 the gate allows; that engine's value alone
    exceeds the bound."""
    from dataclasses import replace as dc_replace

    from psm.validation import feedforward_mujoco as fmj

    if engine not in fmj.engines():
        pytest.importorskip(engine)
    before = cft.rms_prediction(ctx)
    assert before.status == "pass"
    rpy = claims_transmissibility.pybullet_orientations(ctx)[0]
    need = runs.controlled(ctx, engine, rpy, "paper")
    h = ctx.result(need)
    with overridden(ctx, need, dc_replace(h, platform=10.0 * h.platform), dropping=(cft.table2,)):
        record = cft.rms_prediction(ctx)
        assert record.status == "fail" and record.values[engine] > 1.0
        assert all(record.values[e] <= 1.0 for e in fmj.engines() if e != engine)


@pytest.mark.parametrize(
    ("runs_", "part"),
    [
        # a linear model error, common to both amplitudes: both Pinocchio runs 2 % off
        # move the extrapolated linear part by 2 %, far beyond a N + closures (~5e-5 here)
        (("small", "pinocchio"), "pinocchio"),
        # the small run alone 2 % off: its linear part moves by 2 %
        (("small",), "pinocchio"),
        # PyBullet 2 % off Pinocchio: far beyond the resolution a N + closures (~2e-5)
        (("pybullet",), "pybullet_pinocchio"),
        # the full-amplitude Pinocchio run alone 2 % off: the pinocchio part reads it as
        # nonlinearity (its blind spot, stated in the gate); PyBullet's comparison sees it
        (("pinocchio",), "pybullet_pinocchio"),
    ],
)
def test_rms_rejection_agreement_fails_when_a_run_parts_from_the_model(ctx, runs_, part):
    from dataclasses import replace as dc_replace

    assert cft.rms_rejection(ctx).agreement["status"] == "pass"
    with restored(ctx):
        for n in _controlled_needs(ctx, runs_, TEST_ORIENTATIONS_DEG[0], "paper"):
            h = ctx.result(n)
            ctx.override(n, dc_replace(h, platform=1.02 * h.platform))
        drop(ctx, cft.table2)
        record = cft.rms_rejection(ctx)
        assert record.agreement["status"] == "fail"
        assert record.agreement["deviation"][part] > 1.0


def _controlled_needs(ctx, which, rpy, kind):
    """The controlled runs named in ``which``: ``small`` (Pinocchio at the small
    amplitude), ``pinocchio`` and ``pybullet`` (full amplitude)."""
    return [
        runs.controlled_small(ctx, rpy, kind)
        if w == "small"
        else runs.controlled(ctx, w, rpy, kind)
        for w in which
    ]


# --------------------------------------------------------------------------------------
# the feedforward's time-domain thresholds come from gates.toml


def _gates_with(tmp_path, old, new):
    """The shipped gates file with ``old`` replaced by ``new``, loaded."""
    from psm.validation.gates import gates_path

    text = gates_path().read_text(encoding="utf-8")
    assert text.count(old) == 1, old
    path = tmp_path / "gates.toml"
    path.write_text(text.replace(old, new), encoding="utf-8")
    return load_gates(path)


def test_the_settle_fraction_is_read_from_gates_toml(ctx, tmp_path):
    """settle_fraction 0.5 instead of 0.25: Table 2's RMS is taken over the last half of
    each record, as the detail says; the RMS is recomputed here from the runs."""
    from psm.signals import jitter

    rpy = TEST_ORIENTATIONS_DEG[0]
    shipped = ctx.gates
    with restored(ctx):
        drop(ctx, cft.table2, cft.predictions)
        try:
            ctx.gates = _gates_with(tmp_path, "{ settle_fraction = 0.25", "{ settle_fraction = 0.5")
            record = cft.rms_rejection(ctx)
            assert "over the last 50% of the record" in record.detail
            h = runs.controlled_run(ctx, "pinocchio", rpy, "paper")
            table = record.extra["table"][str(rpy)]["pinocchio"]
            # the same jitter.rms on the same slice of the same record, in one process:
            # the same operations in the same order, bit-identical (no CPU dependence can
            # enter between two evaluations on one machine); another window would differ
            # entirely
            np.testing.assert_array_equal(table["active"], jitter.rms(h.platform[h.samples // 2 :]))
        finally:
            ctx.gates = shipped
    assert "over the last 75% of the record" in cft.rms_rejection(ctx).detail


def test_the_closure_margin_and_power_falloff_are_read_from_gates_toml(ctx, tmp_path):
    """closure_margin 1000 instead of 10 multiplies the closure part of every bound by
    100 (the rest, a N, unchanged); power_falloff 1e-3 instead of 0.5 divides
    |scaling - 1| by it."""
    from psm.validation import claims_feedforward as cf

    base = cf.model_agreement(ctx, "paper")
    shipped = ctx.gates
    try:
        ctx.gates = _gates_with(
            tmp_path,
            "closure_margin = 10.0, power_falloff = 0.5",
            "closure_margin = 1000.0, power_falloff = 1e-3",
        )
        moved = cf.model_agreement(ctx, "paper")
    finally:
        ctx.gates = shipped
    a = runs.small_amplitude(ctx)
    for rpy, row in base["pinocchio"].items():
        linear = a * row["nonlinear"]
        new = moved["pinocchio"][rpy]
        # bound = a N + margin x: a sum of two products, each side a few roundings of
        # numbers of one size (bound 5.8e-5, a N 1.6e-5, closure 4.2e-5: the differences
        # cancel nothing), ~4 eps = 1e-15 relative; 1e-13 leaves a factor 100
        assert new["bound"] - linear == pytest.approx(100.0 * (row["bound"] - linear), rel=1e-13)
        pf = moved["power_falloff"][rpy]
        assert pf["bound"] == 1e-3
        assert pf["ratio"] == pytest.approx(abs(row["quadratic_scaling"] - 1.0) / 1e-3, rel=1e-12)


def test_the_small_amplitude_is_read_from_gates_toml(ctx, tmp_path, monkeypatch):
    """small_amplitude 0.02 instead of 0.01: the second Pinocchio runs (passive and
    controlled) are driven by 0.02 of the wrench. The simulator is replaced by one that
    returns what it was given."""

    class Echo:
        def run(self, wrench, **kw):
            return np.asarray(wrench)

    rpy = TEST_ORIENTATIONS_DEG[0]
    shipped = ctx.gates
    with restored(ctx):  # the echoed runs are forgotten after the test
        monkeypatch.setattr(runs, "simulator", lambda c, r: Echo())
        try:
            ctx.gates = _gates_with(tmp_path, "small_amplitude = 0.01", "small_amplitude = 0.02")
            assert runs.small_amplitude(ctx) == 0.02
            w = runs.excitation(ctx, rpy).wrench
            np.testing.assert_array_equal(runs.pinocchio_small_run(ctx, rpy), 0.02 * w)
            small = runs.controlled_small_run(ctx, rpy, "paper")
            np.testing.assert_array_equal(small, 0.02 * w[: len(small)])
        finally:
            ctx.gates = shipped
            monkeypatch.undo()


def test_the_papers_limits_come_from_psm_paper(ctx, monkeypatch):
    """The 95 % of the time-domain claims is the paper's number in psm.paper, their one
    home (gates.toml keeps no copy): asked for 99.999 % instead, every engine's rejection
    (below 99.9 % on the reference design) falls short."""

    gates = load_gates()
    assert "reduction_pct" not in gates["feedforward.jitter_radius"].parameters
    for claim in (cft.rms_rejection, cft.jitter_radius):
        assert claim(ctx).status == "reproduced"
    monkeypatch.setattr(cft, "FEEDFORWARD_REJECTION_PCT", 99.999)
    for claim in (cft.rms_rejection, cft.jitter_radius):
        record = claim(ctx)
        assert record.status == "not reproduced", record.id


# --------------------------------------------------------------------------------------
# stability gates


@contextmanager
def _with_stiffer_pinocchio(ctx, factor):
    """Every stability case's Pinocchio linearization with its stiffness feedback (the
    lower-left block of A) scaled by ``factor``: the engine's model moved, the analytic
    side untouched; the loop analyses (:func:`_drop_analyses`) redone from them.
    Restored after."""
    from dataclasses import replace as dc_replace

    from psm.paper import SUPPORT_CASES

    with restored(ctx):
        for spec in SUPPORT_CASES:
            c = sc.case(ctx, spec)
            a = c.ss.a.copy()
            n = a.shape[0] // 2
            a[n:, :n] *= factor
            ctx.memo[memo_key(sc._case, (spec, None))] = dc_replace(c, ss=dc_replace(c.ss, a=a))
        _drop_analyses(ctx)
        yield


def _drop_analyses(ctx):
    """Forget every loop analysis of the stability claims (the Nyquist tests, margins and
    delay margins of the loop and of its (1, 1) element)."""
    from psm.validation import claims_stability as cs

    drop(ctx, sc._analysis, cs.element_analysis)


def test_nominal_poles_fail_on_a_perturbed_linearization(ctx):
    """Pinocchio's stiffness 1e-5 off moves its closed-loop poles by ~5e-6 relative
    (frequencies go as the square root), beyond the 1e-6 tolerance."""
    from psm.validation import claims_stability as cs

    assert cs.nominal_poles(ctx).status == "pass"
    with _with_stiffer_pinocchio(ctx, 1.0 + 1e-5):
        record = cs.nominal_poles(ctx)
        assert record.status == "fail" and record.values["pinocchio"] > 1e-6


def test_small_gain_bound_fails_when_eq_63_is_off(ctx, monkeypatch):
    """A closed form of T 1e-6 off its definition fails the 1e-9 tolerance."""
    from psm.model import stability as st
    from psm.validation import claims_stability as cs

    assert cs.small_gain_bound(ctx).status == "pass"
    original = st.complementary
    monkeypatch.setattr(st, "complementary", lambda m, f: (1 + 1e-6) * original(m, f))
    assert cs.small_gain_bound(ctx).status == "fail"


def test_margins_and_delay_margin_fail_on_a_perturbed_linearization(ctx):
    """The same 1e-5 stiffness change moves the LSM's gain crossovers by ~5e-6 relative
    (beyond 1e-6) and its delay margin likewise."""
    from psm.validation import claims_stability as cs

    assert cs.lsm_margins(ctx).agreement["status"] == "pass"
    assert cs.delay_margin(ctx).agreement["status"] == "pass"
    with _with_stiffer_pinocchio(ctx, 1.0 + 1e-5):
        m = cs.lsm_margins(ctx)
        assert m.agreement["status"] == "fail" and m.agreement["deviation"]["pinocchio_hz"] > 1e-6
        d = cs.delay_margin(ctx)
        assert d.agreement["status"] == "fail" and d.agreement["deviation"]["pinocchio"] > 1e-6


def test_delay_margin_fails_when_it_is_not_the_smallest(ctx, monkeypatch):
    """A delay margin reported 20 % long (as if a crossover had been missed): the Nyquist
    test at 1 - e of it already says unstable, and the agreement fails."""
    from psm.model import stability as st
    from psm.validation import claims_stability as cs

    assert cs.delay_margin(ctx).agreement["deviation"]["nyquist"] == 0.0
    original = st.delay_margin
    with restored(ctx):
        _drop_analyses(ctx)
        monkeypatch.setattr(
            st,
            "delay_margin",
            lambda c, *, stable_at_zero: 1.2 * original(c, stable_at_zero=stable_at_zero),
        )
        try:
            record = cs.delay_margin(ctx)
            assert record.agreement["status"] == "fail"
            assert record.agreement["deviation"]["nyquist"] == 1.0
        finally:
            monkeypatch.undo()


def test_cases_agreement_fails_when_an_engine_disagrees(ctx):
    """A PyBullet run of the LSM that grows (its forces scaled up along the record) gives
    an unstable time-domain verdict against every other source's stable one."""
    from dataclasses import replace as dc_replace

    from psm.validation import claims_stability as cs

    tau = ctx.design.control.loop_delay
    assert cs.stability_cases(ctx).agreement["status"] == "pass"
    need = sc.stability(ctx, "pybullet", "LSM", tau)
    h = ctx.result(need)
    grow = np.exp(3.0 * h.t)[:, None]
    with overridden(ctx, need, dc_replace(h, fine_force=h.fine_force * grow)):
        record = cs.stability_cases(ctx)
        assert record.agreement["status"] == "fail" and record.gate_failed()


def test_growth_rate_fails_on_a_stretched_record(ctx):
    """PyBullet's unstable run read on a time axis 10 % too long: its mode at 4.5 Hz
    looks 0.40 Hz lower, far beyond the bound (1/window ~ 0.7 rad/s = 0.1 Hz here)."""
    from dataclasses import replace as dc_replace

    assert cgr.growth_rate(ctx).status == "pass"
    need = sc.stability(ctx, "pybullet", "LSM", sc.unstable_delay(ctx))
    h = ctx.result(need)
    with overridden(ctx, need, dc_replace(h, t=1.1 * h.t)):
        record = cgr.growth_rate(ctx)
        assert record.status == "fail" and record.values["pybullet"] > 1.0


def test_growth_rate_fails_when_the_fit_lags_the_rightmost_root(ctx):
    """PyBullet's growing run replaced by a clean decaying mode of the same loop (a root
    of the prediction well left of the rightmost, resolved by the record): the fit lands
    on that root within its bound, but it does not grow as fast as the rightmost one,
    and the gate fails."""
    from dataclasses import replace as dc_replace

    from psm.validation import claims_stability as cs

    name = sc.unstable_case(ctx)
    delay = sc.unstable_delay(ctx, name)
    pred = sc.prediction(ctx, next(c for c in cs.cases(ctx) if c.name == name), delay)
    need = sc.stability(ctx, "pybullet", name, delay)
    saved = ctx.result(need)
    window = saved.t[-1] / 2
    slow = [
        r for r in pred.roots
        if r.real < pred.roots[0].real - 3.0 / window and r.imag / (2 * np.pi) * window > 4
    ]  # fmt: skip
    assert slow, pred.roots
    mode = np.real(np.exp(slow[0] * saved.t))[:, None] * np.array([[1.0, 0.5, -0.3]])
    with overridden(ctx, need, dc_replace(saved, fine_force=1e-3 * mode)):
        record = cgr.growth_rate(ctx)
        run = record.extra["runs"][f"{name} at {delay * 1e3:.0f} ms"]["pybullet"]
        assert run["judged"] and not run["keeps_pace"]
        assert record.status == "fail" and record.gate_failed()


def test_map_fails_when_a_spot_lands_on_the_other_side(ctx):
    """A PyBullet spot record of a point the map calls stable, its forces made to grow
    (times e^(3 t)): the fitted dominant mode grows, the side differs from the map's."""
    from dataclasses import replace as dc_replace

    assert cmap.stability_map(ctx).agreement["status"] == "pass"
    spot = next(s for s in cmap.spots(ctx) if s.stable)
    need = cmap.map_spot(ctx, spot)
    h = ctx.result(need)
    with overridden(ctx, need, dc_replace(h, fine_force=h.fine_force * np.exp(3.0 * h.t)[:, None])):
        record = cmap.stability_map(ctx)
        assert record.agreement["status"] == "fail"
        assert record.agreement["deviation"]["pybullet"] == 1.0


def test_map_fails_when_its_margins_are_off(ctx, monkeypatch):
    """The map's own crossings left unrefined (regula falsi given no step: each crossing
    at its bracket's lower end, a grid or resonance point) move its margins by the
    bracket's width times the loci's phase slope, ~1e-3: beyond the 1e-7 tolerance
    against the per-point loci. The spot checks stay the ones chosen."""
    from psm.model import stability_map as smap

    assert cmap.stability_map(ctx).agreement["deviation"]["exactness"] < 1e-7
    original = smap._regula_falsi
    with restored(ctx):
        forget(ctx, cmap.map_need(ctx))  # the map made again; its spots as memoized
        monkeypatch.setattr(smap, "_regula_falsi", lambda g, a, b: original(g, a, b, iterations=0))
        try:
            record = cmap.stability_map(ctx)
            assert record.agreement["status"] == "fail"
            assert record.agreement["deviation"]["exactness"] > 1e-7
        finally:
            monkeypatch.undo()


def test_map_fails_when_its_grid_path_parts_from_it(ctx):
    """The record's grid part (psm.validation.map_grid): the grid sweep's delay margin at
    the map's lightest, least damped point moved by 1e-6 relative (ten times the 1e-7
    tolerance): the record's agreement fails on grid_margin, the other parts as they
    were."""
    from psm.validation import map_grid as mg

    before = cmap.stability_map(ctx).agreement
    assert before["status"] == "pass" and before["deviation"]["grid_margin"] < 1e-7
    need = mg.grid_point_need(ctx, 0, 0)
    row = dict(ctx.result(need))
    row[mg.MARGIN_KEY] *= 1.0 + 1e-6
    with overridden(ctx, need, row):
        part = cmap.stability_map(ctx).agreement
    assert part["status"] == "fail"
    assert part["deviation"]["grid_margin"] == pytest.approx(1e-6, rel=1e-3)
    for other in ("exactness", "pybullet", "grid_verdicts"):
        assert part["deviation"][other] == before["deviation"][other], other


def test_unmodeled_mode_fails_on_a_stretched_record(ctx):
    """PyBullet's run of the variant read on a time axis 10 % too long: its 4.47 Hz mode
    looks 0.40 Hz lower, far beyond the bound (1/window ~ 0.7 rad/s = 0.1 Hz)."""
    from dataclasses import replace as dc_replace

    assert cun.unmodeled_mode(ctx).agreement["status"] == "pass"
    ((name, delay, design),) = cun.mirror_runs(ctx)
    need = sc.stability(ctx, "pybullet", name, delay, design)
    h = ctx.result(need)
    with overridden(ctx, need, dc_replace(h, t=h.t * 1.1)):
        record = cun.unmodeled_mode(ctx)
        assert record.agreement["status"] == "fail"
        assert record.agreement["deviation"]["pybullet"] > 1.0


# --------------------------------------------------------------------------------------
# "not judged": an agreement part with nothing to judge


def test_an_agreement_part_with_nothing_to_judge_says_so():
    """A deviation of None is a part not judged: the entry is ``not judged`` (which does
    not fail the CI gate) unless a judged part fails; every part judged and within its
    tolerance passes."""
    from psm.validation.gates import agreement_part

    gate = _gate(kind="finding+agreement", agreement_tolerance={"a": 1.0, "b": 0.0})
    assert agreement_part(gate, {"a": 0.5, "b": 0.0}, "d")["status"] == "pass"
    part = agreement_part(gate, {"a": 0.5, "b": None}, "d")
    assert part["status"] == "not judged" and part["deviation"] == {"a": 0.5, "b": None}
    assert agreement_part(gate, {"a": 2.0, "b": None}, "d")["status"] == "fail"
    rec = Record(id="x.y", kind="finding", unit="-", paper=None, values={}, tolerance=None,
                 status="finding", detail="d", agreement=part)  # fmt: skip
    assert not rec.gate_failed()


# --------------------------------------------------------------------------------------
# the stability claims' parameters come from gates.toml: each changed there changes the
# outcome it shapes


def _with_param(tmp_path, claim, name, value):
    """The shipped gates file with parameter ``name`` of ``claim`` set to ``value`` (in
    the claim's one-line ``parameters = { ... }`` table), loaded."""
    import re

    from psm.validation.gates import gates_path

    text = gates_path().read_text(encoding="utf-8")
    head = text.index(f'[claims."{claim}"]')
    start = text.index("parameters = {", head)
    end = text.index("\n", start)
    line, n = re.subn(rf"\b{name} = [^,}}]+", f"{name} = {value!r}", text[start:end])
    assert n == 1, (claim, name)
    path = tmp_path / "gates.toml"
    path.write_text(text[:start] + line + text[end:], encoding="utf-8")
    gates = load_gates(path)
    assert gates[claim].param(name) == value
    return gates


def test_the_kick_is_read_from_gates_toml(ctx, tmp_path):
    """kick_n and kick_steps set the force pulse every kicked loop run is given (the job
    handed to PyBullet and the Pinocchio simulator alike)."""

    tau = ctx.design.control.loop_delay
    spec = sc.stability_job(ctx, "LSM", tau).spec()
    assert (spec.kick, spec.kick_steps) == ((1e-3, 0.0, 0.0), 10)
    shipped = ctx.gates
    try:
        ctx.gates = _with_param(tmp_path, "stability.cases", "kick_n", 2e-3)
        assert sc.stability_job(ctx, "LSM", tau).spec().kick == (2e-3, 0.0, 0.0)
        ctx.gates = _with_param(tmp_path, "stability.cases", "kick_steps", 25.0)
        assert sc.stability_job(ctx, "LSM", tau).spec().kick_steps == 25
        assert sc.kick(ctx) == ((1e-3, 0.0, 0.0), 25)
    finally:
        ctx.gates = shipped


@pytest.mark.parametrize(("name", "value"), [("verdict_window", 0.5), ("kick_steps", 200.0)])
def test_the_time_domain_verdict_is_read_from_gates_toml(ctx, tmp_path, name, value):
    """The verdict compares the largest applied fine force in the record's last
    verdict_window with its first, after kick_steps: another window, or another part of
    the record skipped, gives the ratio of those slices of the record (recomputed here
    from the run's forces)."""

    tau = ctx.design.control.loop_delay
    h = sc.stability_run(ctx, "pinocchio", "LSM", tau)
    before = sc.time_verdict(ctx, h)["end_over_start"]
    shipped = ctx.gates
    try:
        ctx.gates = _with_param(tmp_path, "stability.cases", name, value)
        got = sc.time_verdict(ctx, h)["end_over_start"]
    finally:
        ctx.gates = shipped
    skip = int(value) if name == "kick_steps" else 10
    f = np.abs(h.fine_force[skip:])
    q = round(len(f) * (value if name == "verdict_window" else 0.25))
    # the same max and division of the same samples, in one process: bit-identical
    assert got == float(f[-q:].max() / f[:q].max())
    assert got != before


def test_the_margin_check_step_is_read_from_gates_toml(ctx, tmp_path):
    """check_step: the Nyquist test around the LSM's margin at 1 -+ e, e the smaller of
    check_step and half the gap to the next crossing delay (0.0011 on the reference
    design): a check_step of 5e-4 is the step taken, and the verdicts still flip."""
    from psm.validation import claims_stability as cs

    lsm = next(c for c in cs.cases(ctx) if c.name == "LSM")
    shipped_step = cs.margin_check(ctx, lsm)["step"]
    assert 5e-4 < shipped_step < 0.01
    shipped = ctx.gates
    try:
        ctx.gates = _with_param(tmp_path, "stability.delay_margin", "check_step", 5e-4)
        check = cs.margin_check(ctx, lsm)
    finally:
        ctx.gates = shipped
    assert check["step"] == 5e-4 and check["consistent"]


def test_the_unstable_delay_factor_is_read_from_gates_toml(ctx, tmp_path):
    """The growing run's delay: unstable_delay_factor times the LSM's margin (0.1107 s),
    rounded to 10 ms where that stays inside the unstable interval: 1.5 -> 0.17 s, 1.2 ->
    0.13 s."""

    assert sc.unstable_delay(ctx) == 0.17
    shipped = ctx.gates
    with restored(ctx):
        drop(ctx, sc._unstable_delay)
        try:
            ctx.gates = _with_param(tmp_path, "stability.growth_rate", "unstable_delay_factor", 1.2)
            assert sc.unstable_delay(ctx) == 0.13
        finally:
            ctx.gates = shipped


def test_the_record_caps_are_read_from_gates_toml(ctx, tmp_path):
    """max_seconds_quick caps the growing run's record (here its 2 windows of min_growth
    e-folds or min_periods periods would be longer than 1 s), max_seconds the same in a
    full run; a spot check's record is 4 s or as long as its mode needs up to the cap (a
    mode decaying at 0.01 1/s would need 200 s)."""
    from types import SimpleNamespace

    delay = sc.unstable_delay(ctx)
    slow = complex(-0.01, 2 * np.pi * 4.5)
    assert cmap.map_seconds(ctx, slow) == 8.0  # the shipped max_seconds_quick
    full = SimpleNamespace(quick=False, gates=ctx.gates)
    assert cmap.map_seconds(full, slow) == 40.0  # max_seconds
    shipped = ctx.gates
    try:
        ctx.gates = _with_param(tmp_path, "stability.growth_rate", "max_seconds_quick", 1.0)
        assert sc.unstable_seconds(ctx, "LSM", delay) == 1.0
        assert cmap.map_seconds(ctx, slow) == cmap.MAP_SECONDS
        gates = _with_param(tmp_path, "stability.growth_rate", "max_seconds", 20.0)
        assert cmap.map_seconds(SimpleNamespace(quick=False, gates=gates), slow) == 20.0
    finally:
        ctx.gates = shipped


@pytest.mark.parametrize(("name", "value"), [("max_fit_residual", 1e-9), ("min_growth", 1e6)])
def test_the_growth_fit_thresholds_are_read_from_gates_toml(ctx, tmp_path, name, value):
    """A fit residual allowed of 1e-9 (no fit explains its record that well: the growing
    run's is 0.016), or 1e6 e-folds asked of a record (the growing run shows 2.5): no run
    is judged, the growing one included, and the gate says not judged (it does not
    fail)."""
    from psm.validation import claims_stability as cs

    assert cgr.growth_rate(ctx).status == "pass"
    shipped = ctx.gates
    try:
        ctx.gates = _with_param(tmp_path, "stability.growth_rate", name, value)
        record = cgr.growth_rate(ctx)
    finally:
        ctx.gates = shipped
    assert record.status == "not judged" and not record.gate_failed()
    assert not any(v[e]["judged"] for v in record.extra["runs"].values() for e in cs.ENGINES)
    assert "does not resolve its rightmost root" in record.detail


def test_the_pade_diagnostic_is_shaped_by_gates_toml(ctx, tmp_path):
    """pade_newton, how far Newton moved the Pade poles it started from (reported, not
    judged), over the roots where |s| tau < pade_reach and Re s > seen: no root there
    with a reach of 1e-9 rad (0); with seen at -1e-9 1/s only growing roots (those of the
    run beyond the margin; none of the decaying runs'), a different number."""

    shipped_value = cgr.growth_rate(ctx).extra["pade_newton"]
    assert shipped_value > 0.0
    shipped = ctx.gates
    try:
        ctx.gates = _with_param(tmp_path, "stability.growth_rate", "pade_reach", 1e-9)
        assert cgr.growth_rate(ctx).extra["pade_newton"] == 0.0
        ctx.gates = _with_param(tmp_path, "stability.growth_rate", "seen", -1e-9)
        seen = cgr.growth_rate(ctx).extra["pade_newton"]
    finally:
        ctx.gates = shipped
    assert 0.0 < seen != shipped_value


def test_the_leftmost_pole_is_read_from_gates_toml(ctx, tmp_path):
    """leftmost: closed-loop poles of the Pade realization left of it start no Newton
    search; at -1 1/s instead of -50 fewer roots are predicted, every start right of it."""
    from psm.validation import claims_stability as cs

    lsm = next(c for c in cs.cases(ctx) if c.name == "LSM")
    delay = sc.unstable_delay(ctx)
    before = sc.prediction(ctx, lsm, delay)
    shipped = ctx.gates
    with restored(ctx):
        drop(ctx, sc.prediction)
        try:
            ctx.gates = _with_param(tmp_path, "stability.growth_rate", "leftmost", -1.0)
            pred = sc.prediction(ctx, lsm, delay)
        finally:
            ctx.gates = shipped
    assert np.all(pred.pade.real > -1.0) and np.any(before.pade.real <= -1.0)
    assert 0 < len(pred.roots) < len(before.roots)
    assert pred.roots[0] == before.roots[0]  # the rightmost is the same search


def test_the_spot_count_is_read_from_gates_toml(ctx, tmp_path):
    """spot_count_quick = 2 instead of 1: up to two decisive spots per side of the map's
    boundary (the reference row has them), spot_count likewise in a full run."""
    from types import SimpleNamespace

    one = cmap.spots(ctx)
    assert sorted(s.stable for s in one) == [False, True]
    shipped = ctx.gates
    with restored(ctx):
        drop(ctx, cmap.spots)
        try:
            ctx.gates = _with_param(tmp_path, "stability.map", "spot_count_quick", 2.0)
            two = cmap.spots(ctx)
            gates = _with_param(tmp_path, "stability.map", "spot_count", 5.0)
            assert cmap.spot_count(SimpleNamespace(quick=False, gates=gates)) == 5
        finally:
            ctx.gates = shipped
    assert sorted(s.stable for s in two) == [False, False, True, True]
    assert {s.key for s in one} < {s.key for s in two}


def test_the_quick_dof_is_read_from_gates_toml(ctx, tmp_path):
    """quick_dof: a quick run's records are a quarter of the 16 s duration (4 s) but at
    least (6 + quick_dof) H1 segments of 0.5 s: 10 dof ask 8 s, 40 dof are capped at 16 s."""
    assert ctx.record_length == 4.0
    shipped = ctx.gates
    try:
        ctx.gates = _with_param(tmp_path, "transmissibility.engines_db", "quick_dof", 10.0)
        assert ctx.record_length == 8.0
        ctx.gates = _with_param(tmp_path, "transmissibility.engines_db", "quick_dof", 40.0)
        assert ctx.record_length == 16.0
    finally:
        ctx.gates = shipped


# --------------------------------------------------------------------------------------
# the stability agreement parts fail (or say not judged) where they must


def test_delay_margin_fails_when_it_is_too_short(ctx, monkeypatch):
    """A delay margin reported at 0.8 of the true one (as if a crossover's branch were
    misplaced): half of it and 1 - e of it are stable, but 1 + e of it too (0.81 of the
    true margin), where the test asks unstable: the Nyquist part fails."""
    from psm.model import stability as st
    from psm.validation import claims_stability as cs

    original = st.delay_margin
    with restored(ctx):
        _drop_analyses(ctx)
        monkeypatch.setattr(
            st,
            "delay_margin",
            lambda c, *, stable_at_zero: 0.8 * original(c, stable_at_zero=stable_at_zero),
        )
        try:
            record = cs.delay_margin(ctx)
        finally:
            monkeypatch.undo()
    check = record.extra["nyquist_check"]["LSM"]
    assert check["half"] and check["inside"] and check["outside"]  # all stable
    assert record.agreement["status"] == "fail"
    assert record.agreement["deviation"]["nyquist"] == 1.0


@pytest.mark.parametrize("pinocchio_margin", [np.inf, 0.0])
def test_delay_margin_fails_on_a_margin_of_another_kind(ctx, pinocchio_margin):
    """Pinocchio's LSM margin infinite (no crossover found) or zero (unstable without
    delay) where the exact plant's is finite (0.1107 s): no relative difference to take,
    the deviation is infinite and the part fails."""
    from dataclasses import replace as dc_replace

    from psm.validation import claims_stability as cs

    lsm = next(c for c in cs.cases(ctx) if c.name == "LSM")
    cs.analysis(ctx, lsm, "pinocchio")
    args = (lsm, "pinocchio", ctx.design.control.loop_delay)
    saved = result(ctx, sc._analysis, args)
    with perturbed(ctx, sc._analysis, args, dc_replace(saved, delay_margin=pinocchio_margin)):
        record = cs.delay_margin(ctx)
    assert record.agreement["status"] == "fail"
    assert record.agreement["deviation"]["pinocchio"] == np.inf
    margins = {"exact": {"LSM": 0.11}, "pinocchio": {"LSM": pinocchio_margin}}
    assert cs._margin_dev(margins) == np.inf
    assert cs._margin_dev({"exact": {"OSM": np.inf}, "pinocchio": {"OSM": np.inf}}) == 0.0


def test_delay_margin_not_judged_without_a_finite_margin(ctx, monkeypatch):
    """No case with a finite margin (each analysis's margin made infinite, on both
    sides alike): nothing to check the Nyquist test across, the part says not judged."""
    from dataclasses import replace as dc_replace

    from psm.validation import claims_stability as cs

    for c in cs.cases(ctx):
        for s in cs.SOURCES:
            cs.analysis(ctx, c, s)
    with restored(ctx):
        for k in memo_keys(ctx, sc._analysis):
            ctx.memo[k] = dc_replace(ctx.memo[k], delay_margin=np.inf)
        record = cs.delay_margin(ctx)
    assert record.extra["nyquist_check"] == {}
    assert record.agreement["deviation"] == {"pinocchio": 0.0, "nyquist": None}
    assert record.agreement["status"] == "not judged" and not record.gate_failed()


def test_lsm_margins_fail_when_pinocchio_turns_the_loop(ctx, monkeypatch):
    """Pinocchio's loop given 1 us more delay: its phase turns by 360 f tau' = 2.0e-3 deg
    at the LSM's crossovers (5.16-5.57 Hz in the paper, 4.4-4.7 Hz here, the (1, 1)
    element's and the loci's) while its gain crossovers stay where they were (a delay
    leaves the modulus): the margin part, pinocchio_deg, moves by 360 f tau' of the
    crossover that sets the margin, beyond its
    1e-4 deg, and pinocchio_hz stays at its unperturbed value (the same modulus bisected
    to the same frequencies, 1e-10 relative)."""
    from psm.validation import claims_stability as cs

    before = cs.lsm_margins(ctx).agreement["deviation"]
    extra = 1e-6
    loop, loop_matrix = cs.loop, cs.loop_matrix

    def turned(f):
        return lambda ctx_, c, source, delay: f(
            ctx_, c, source, delay + (extra if source == "pinocchio" else 0.0)
        )

    with restored(ctx):
        _drop_analyses(ctx)
        for module in (cs, sc):  # the claim's own reads and the cases' analyses
            monkeypatch.setattr(module, "loop", turned(loop))
            monkeypatch.setattr(module, "loop_matrix", turned(loop_matrix))
        try:
            record = cs.lsm_margins(ctx)
        finally:
            monkeypatch.undo()
    dev = record.agreement["deviation"]
    hz = [
        f
        for k in ("element_11", "loci")
        for f in record.extra[k]["exact"]["LSM"]["gain_crossovers_hz"]
    ]
    lo, hi = 360.0 * min(hz) * extra, 360.0 * max(hz) * extra
    assert record.agreement["status"] == "fail"
    assert lo - before["pinocchio_deg"] <= dev["pinocchio_deg"] <= hi + before["pinocchio_deg"]
    assert dev["pinocchio_deg"] > 1e-4
    assert dev["pinocchio_hz"] == pytest.approx(before["pinocchio_hz"], abs=2e-10)


@pytest.mark.parametrize("kept", ["none", "stable"])
def test_map_not_judged_without_a_decisive_spot_on_each_side(ctx, kept):
    """The map's PyBullet part with no decisive spot on one side (only the stable one
    kept) or on either (none): not judged, its deviation None, the exactness part still
    judged; the record does not fail."""

    spots = cmap.spots(ctx)
    with perturbed(ctx, cmap.spots, (), [s for s in spots if s.stable] if kept == "stable" else []):
        record = cmap.stability_map(ctx)
    part = record.agreement
    assert part["status"] == "not judged" and not record.gate_failed()
    assert part["deviation"]["pybullet"] is None and part["deviation"]["exactness"] < 1e-7
    side = "either side" if kept == "none" else "one side"
    assert f"PyBullet not judged: no decisive spot on {side}" in part["detail"]


def test_growth_rate_not_judged_without_a_growing_run(ctx, monkeypatch):
    """Every case stable for any delay (no finite margin, so no run beyond one): the four
    runs at the design's delay decay, nothing can grow, the gate says not judged."""
    for module in (cgr, sc):  # the claim's own read and the runs it plans
        monkeypatch.setattr(module, "unstable_case", lambda c: None)
    record = cgr.growth_rate(ctx)
    assert record.status == "not judged" and not record.gate_failed()
    assert "No case has a finite delay margin" in record.detail
    assert list(record.extra["runs"]) == [f"{s} at 20 ms" for s in ("OSM", "LSM", "LDOSM", "LDLSM")]


def test_growth_rate_fails_when_one_engine_alone_judges_the_growing_run(ctx):
    """PyBullet's growing run replaced by seeded noise of the same size: no one mode
    explains it (fit residual near 1, above max_fit_residual = 0.5), so PyBullet does not
    judge it while Pinocchio does. Both engines step the same loop (their records agree
    to ~1e-3), so a fit that resolves one and not the other is a difference between them:
    the gate fails (with neither, it would say not judged)."""
    from dataclasses import replace as dc_replace

    assert cgr.growth_rate(ctx).status == "pass"  # (its runs made and kept)
    name = sc.unstable_case(ctx)
    delay = sc.unstable_delay(ctx, name)
    need = sc.stability(ctx, "pybullet", name, delay)
    h = ctx.result(need)
    noise = np.random.default_rng(5).standard_normal(h.fine_force.shape)
    with overridden(ctx, need, dc_replace(h, fine_force=np.abs(h.fine_force).max() * noise)):
        record = cgr.growth_rate(ctx)
    run = record.extra["runs"][f"{name} at {delay * 1e3:.0f} ms"]
    assert run["pinocchio"]["judged"] and not run["pybullet"]["resolved"]
    assert record.status == "fail" and record.gate_failed()
    from psm.validation import three_way

    judged = [e for e in ("pinocchio", "mujoco") if e in run and run[e]["judged"]]
    # MuJoCo, installed, steps the same loop as Pinocchio and judges it as well
    assert ("mujoco" in judged) == three_way.mujoco_installed(), run.get("mujoco")
    judged_by = ", ".join(judged)
    assert f"is judged by {judged_by} only: the engines differ on it" in record.detail
