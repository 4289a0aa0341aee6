"""Records and gates: the record helpers, the reference marker, thresholds read from
gates.toml, and the new agreement gates shown to fail when one side is perturbed beyond
their tolerance."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from psm.design import content_hash
from psm.errors import PsmError
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.timedomain import TimeHistory
from psm.validation import claims_time, claims_transmissibility, runs
from psm.validation.context import Context
from psm.validation.gates import Gate, Record, agreement_record, load_gates, paper_record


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
    keys = [k for k in ctx.cache if k.startswith(f"pose:{content_hash(ctx.design, None)}:")]
    assert len(keys) == len(TEST_ORIENTATIONS_DEG)
    saved = {k: ctx.cache[k] for k in keys}
    try:
        for k in keys:
            case = ctx.cache[k]
            ctx.cache[k] = replace(
                case, exact=replace(case.exact, m_ef=case.exact.m_ef * (1 + 1e-5))
            )
        record = claims_transmissibility.plant_engines(ctx)
        assert record.status == "fail" and record.gate_failed()
    finally:
        ctx.cache.update(saved)


@pytest.mark.parametrize("engine", ["pinocchio", "pybullet"])
def test_time_response_fails_on_a_perturbed_engine(ctx, engine):
    """The bound on the platform groups is D + N + K ~ 3e-3 of the signal (quick run): an
    engine whose platform rotation is 1 % larger must fail the gate. An engine's error is
    in all its runs: for Pinocchio also in the 1 %-amplitude run that measures N, where a
    scale error cancels (it is linear), so N cannot absorb it."""
    rpy = TEST_ORIENTATIONS_DEG[0]
    assert claims_time.time_response_engines(ctx).status == "pass"
    keys = [f"{engine}_run:{rpy}"] + (
        [f"pinocchio_small_run:{rpy}"] if engine == "pinocchio" else []
    )
    saved: dict[str, TimeHistory] = {k: ctx.cache[k] for k in keys}
    try:
        for k in keys:
            ctx.cache[k] = replace(saved[k], platform=saved[k].platform * 1.01)
        record = claims_time.time_response_engines(ctx)
        assert record.status == "fail" and record.values[engine] > 1.0
    finally:
        ctx.cache.update(saved)


def test_time_response_fails_on_a_slightly_wrong_linear_model(ctx):
    """The reference side: every stiffness of the linearization 0.1 % softer against its
    mass (each suspension and array mode 0.05 % lower) shifts the lightly damped
    resonances by more than the bound allows, and the gate fails for both engines. Both
    linear runs (exact and the engines' integrator) are redone from the changed model, so
    the integrator part D of the bound stays consistent."""
    rpy = TEST_ORIENTATIONS_DEG[0]
    assert claims_time.time_response_engines(ctx).status == "pass"
    keys = [f"linear_run:{rpy}:zoh", f"linear_run:{rpy}:semi-implicit euler"]
    saved = {k: ctx.cache.pop(k) for k in keys}
    ss_key = f"ss:pose:{content_hash(ctx.design, None)}:{rpy}:None"
    ss = ctx.cache[ss_key]
    try:
        n = ss.a.shape[0] // 2
        a = ss.a.copy()
        a[n:, :n] /= 1.001
        ctx.cache[ss_key] = replace(ss, a=a)
        record = claims_time.time_response_engines(ctx)
        assert record.status == "fail"
        assert record.values["pinocchio"] > 1.0 and record.values["pybullet"] > 1.0
    finally:
        ctx.cache[ss_key] = ss
        ctx.cache.update(saved)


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


def _drop(ctx, prefix):
    """Remove cached results whose key starts with ``prefix``; return them."""
    gone = {k: ctx.cache.pop(k) for k in list(ctx.cache) if k.startswith(prefix)}
    return gone


def test_ideal_exact_fails_on_inconsistent_gains(ctx, monkeypatch):
    """K_wop cancels G_P only with the gains of the model it acts on: a mass gain off by
    1e-6 leaves ~1e-6 of the feedthrough, far above the 1e-9 tolerance."""
    from psm import feedforward as ff
    from psm.validation import claims_feedforward as cf

    assert cf.ideal_exact(ctx).status == "pass"
    saved = _drop(ctx, "ff_loop:")
    real = ff.gains

    def off(model, source=""):
        g = real(model, source)
        return ff.Gains(g.acc * (1 + 1e-6), g.vel, g.dis, g.source)

    monkeypatch.setattr(ff, "gains", off)
    try:
        record = cf.ideal_exact(ctx)
        assert record.status == "fail" and record.values["analytic"] > 1e-7
    finally:
        monkeypatch.undo()
        _drop(ctx, "ff_loop:")
        ctx.cache.update(saved)


def test_max_attenuation_agreement_fails_on_a_perturbed_closed_loop(ctx):
    """Pinocchio's closed loop off by 1e-6 of the passive transmissibility fails the
    1e-7 tolerance of the analytic-against-Pinocchio agreement."""
    from dataclasses import replace as dc_replace

    from psm.validation import claims_feedforward as cf

    assert cf.max_attenuation(ctx).agreement["status"] == "pass"
    keys = [k for k in ctx.cache if k.startswith(f"ff_loop:{ctx.design.content_hash}:")]
    saved = {k: ctx.cache[k] for k in keys}
    try:
        for k in keys:
            lp = ctx.cache[k]
            active = dict(lp.active)
            active["pinocchio paper"] = active["pinocchio paper"] + 1e-6 * lp.passive["exact"]
            ctx.cache[k] = dc_replace(lp, active=active)
        _drop(ctx, "ff_attenuation:")
        record = cf.max_attenuation(ctx)
        assert record.agreement["status"] == "fail" and record.gate_failed()
        assert record.agreement["deviation"]["analytic"] > 1e-7
    finally:
        ctx.cache.update(saved)
        _drop(ctx, "ff_attenuation:")


def test_max_attenuation_agreement_fails_when_pybullet_parts_from_pinocchio(ctx):
    """PyBullet's identified active sigma_max 5 % off Pinocchio's exceeds the resolution
    it is held to, the time-domain engines' comparison's a N + closures (~2e-5 here); and
    with no coherent point judged the check fails rather than passes."""
    from psm.validation import claims_feedforward as cf

    assert cf.max_attenuation(ctx).agreement["status"] == "pass"
    key = f"ff_ident:pybullet:{TEST_ORIENTATIONS_DEG[0]}"
    saved = ctx.cache[key]
    try:
        f, sv_a, sv_p = saved
        ctx.cache[key] = (f, 1.05 * sv_a, sv_p)
        _drop(ctx, "ff_attenuation:")
        record = cf.max_attenuation(ctx)
        assert record.agreement["status"] == "fail"
        assert record.agreement["deviation"]["pybullet"] > 1.0
        ctx.cache[key] = (f[:0], sv_a[:0], sv_p[:0])
        _drop(ctx, "ff_attenuation:")
        assert cf.max_attenuation(ctx).agreement["status"] == "fail"
    finally:
        ctx.cache[key] = saved
        _drop(ctx, "ff_attenuation:")


def test_rms_prediction_fails_when_an_engine_is_off(ctx):
    """An engine whose active RMS were ten times what it is lies many standard
    deviations from the Parseval prediction: the spread of a quick run's 3 s window is
    ~70 % (the residual sits on the lightly damped 4.3 Hz modes), so ten times is ~13
    standard deviations, beyond the 3.3 the gate allows."""
    from dataclasses import replace as dc_replace

    from psm.validation import claims_feedforward as cf

    assert cf.rms_prediction(ctx).status == "pass"
    key = f"controlled_run:pinocchio:{TEST_ORIENTATIONS_DEG[0]}:paper"
    saved = ctx.cache[key]
    old = _drop(ctx, "ff_table2:")
    try:
        ctx.cache[key] = dc_replace(saved, platform=10.0 * saved.platform)
        record = cf.rms_prediction(ctx)
        assert record.status == "fail" and record.values["pinocchio"] > 1.0
    finally:
        ctx.cache[key] = saved
        _drop(ctx, "ff_table2:")
        ctx.cache.update(old)


@pytest.mark.parametrize(
    ("runs_", "part"),
    [
        # a linear model error, common to both amplitudes: both Pinocchio runs 2 % off
        # move the extrapolated linear part by 2 %, far beyond a N + closures (~5e-5 here)
        (("controlled_small_run:", "controlled_run:pinocchio:"), "pinocchio"),
        # the small run alone 2 % off: its linear part moves by 2 %
        (("controlled_small_run:",), "pinocchio"),
        # PyBullet 2 % off Pinocchio: far beyond the resolution a N + closures (~2e-5)
        (("controlled_run:pybullet:",), "pybullet_pinocchio"),
        # the full-amplitude Pinocchio run alone 2 % off: the pinocchio part reads it as
        # nonlinearity (its blind spot, stated in the gate); PyBullet's comparison sees it
        (("controlled_run:pinocchio:",), "pybullet_pinocchio"),
    ],
)
def test_rms_rejection_agreement_fails_when_a_run_parts_from_the_model(ctx, runs_, part):
    from dataclasses import replace as dc_replace

    from psm.validation import claims_feedforward as cf

    assert cf.rms_rejection(ctx).agreement["status"] == "pass"
    keys = [f"{r}{TEST_ORIENTATIONS_DEG[0]}:paper" for r in runs_]
    saved = {k: ctx.cache[k] for k in keys}
    old = _drop(ctx, "ff_table2:")
    try:
        for k in keys:
            ctx.cache[k] = dc_replace(saved[k], platform=1.02 * saved[k].platform)
        record = cf.rms_rejection(ctx)
        assert record.agreement["status"] == "fail"
        assert record.agreement["deviation"][part] > 1.0
    finally:
        ctx.cache.update(saved)
        _drop(ctx, "ff_table2:")
        ctx.cache.update(old)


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
    from psm import jitter
    from psm.validation import claims_feedforward as cf

    rpy = TEST_ORIENTATIONS_DEG[0]
    shipped, old = ctx.gates, _drop(ctx, "ff_table2:") | _drop(ctx, "ff_predictions:")
    try:
        ctx.gates = _gates_with(tmp_path, "{ settle_fraction = 0.25", "{ settle_fraction = 0.5")
        record = cf.rms_rejection(ctx)
        assert "over the last 50% of the record" in record.detail
        h = runs.controlled_run(ctx, "pinocchio", rpy, "paper")
        table = record.extra["table"][str(rpy)]["pinocchio"]
        # the same jitter.rms on the same slice of the same record, in one process: the
        # same operations in the same order, bit-identical (no CPU dependence can enter
        # between two evaluations on one machine); another window would differ entirely
        np.testing.assert_array_equal(table["active"], jitter.rms(h.platform[h.samples // 2 :]))
    finally:
        ctx.gates = shipped
        _drop(ctx, "ff_table2:")
        _drop(ctx, "ff_predictions:")
        ctx.cache.update(old)
    assert "over the last 75% of the record" in cf.rms_rejection(ctx).detail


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
    saved = _drop(ctx, "pinocchio_small_run:") | _drop(ctx, "controlled_small_run:")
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
        _drop(ctx, "pinocchio_small_run:")
        _drop(ctx, "controlled_small_run:")
        ctx.cache.update(saved)


def test_the_papers_limits_come_from_psm_paper(ctx, monkeypatch):
    """The 95 % of the time-domain claims is the paper's number in psm.paper, their one
    home (gates.toml keeps no copy): asked for 99.999 % instead, every engine's rejection
    (below 99.9 % on the reference design) falls short."""
    from psm.validation import claims_feedforward as cf

    gates = load_gates()
    assert "reduction_pct" not in gates["feedforward.jitter_radius"].parameters
    for claim in (cf.rms_rejection, cf.jitter_radius):
        assert claim(ctx).status == "reproduced"
    monkeypatch.setattr(cf, "FEEDFORWARD_REJECTION_PCT", 99.999)
    for claim in (cf.rms_rejection, cf.jitter_radius):
        record = claim(ctx)
        assert record.status == "not reproduced", record.id


# --------------------------------------------------------------------------------------
# stability gates


def _with_stiffer_pinocchio(ctx, factor):
    """Every stability case's Pinocchio linearization with its stiffness feedback (the
    lower-left block of A) scaled by ``factor``: the engine's model moved, the analytic
    side untouched. Returns the saved cache entries."""
    from dataclasses import replace as dc_replace

    from psm.paper import SUPPORT_CASES
    from psm.validation import claims_stability as cs

    saved = {}
    for spec in SUPPORT_CASES:
        key = f"stability_case:{ctx.design.content_hash}:{spec.name}"
        c = cs.case(ctx, spec)
        saved[key] = c
        a = c.ss.a.copy()
        n = a.shape[0] // 2
        a[n:, :n] *= factor
        ctx.cache[key] = dc_replace(c, ss=dc_replace(c.ss, a=a))
    saved.update(_drop(ctx, "stability_analysis:"))
    return saved


def test_nominal_poles_fail_on_a_perturbed_linearization(ctx):
    """Pinocchio's stiffness 1e-5 off moves its closed-loop poles by ~5e-6 relative
    (frequencies go as the square root), beyond the 1e-6 tolerance."""
    from psm.validation import claims_stability as cs

    assert cs.nominal_poles(ctx).status == "pass"
    saved = _with_stiffer_pinocchio(ctx, 1.0 + 1e-5)
    try:
        record = cs.nominal_poles(ctx)
        assert record.status == "fail" and record.values["pinocchio"] > 1e-6
    finally:
        ctx.cache.update(saved)
        _drop(ctx, "stability_analysis:")


def test_small_gain_bound_fails_when_eq_63_is_off(ctx, monkeypatch):
    """A closed form of T 1e-6 off its definition fails the 1e-9 tolerance."""
    from psm import stability as st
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
    saved = _with_stiffer_pinocchio(ctx, 1.0 + 1e-5)
    try:
        m = cs.lsm_margins(ctx)
        assert m.agreement["status"] == "fail" and m.agreement["deviation"]["pinocchio_hz"] > 1e-6
        d = cs.delay_margin(ctx)
        assert d.agreement["status"] == "fail" and d.agreement["deviation"]["pinocchio"] > 1e-6
    finally:
        ctx.cache.update(saved)
        _drop(ctx, "stability_analysis:")


def test_delay_margin_fails_when_it_is_not_the_smallest(ctx, monkeypatch):
    """A delay margin reported 20 % long (as if a crossover had been missed): the Nyquist
    test at 1 - e of it already says unstable, and the agreement fails."""
    from psm import stability as st
    from psm.validation import claims_stability as cs

    assert cs.delay_margin(ctx).agreement["deviation"]["nyquist"] == 0.0
    saved = _drop(ctx, "stability_analysis:")
    original = st.delay_margin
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
        _drop(ctx, "stability_analysis:")
        ctx.cache.update(saved)


def test_cases_agreement_fails_when_an_engine_disagrees(ctx):
    """A PyBullet run of the LSM that grows (its forces scaled up along the record) gives
    an unstable time-domain verdict against every other source's stable one."""
    from dataclasses import replace as dc_replace

    from psm.validation import claims_stability as cs

    tau = ctx.design.control.loop_delay
    assert cs.stability_cases(ctx).agreement["status"] == "pass"
    key = f"stability_run:pybullet:LSM:{tau}"
    saved = ctx.cache[key]
    try:
        grow = np.exp(3.0 * saved.t)[:, None]
        ctx.cache[key] = dc_replace(saved, fine_force=saved.fine_force * grow)
        record = cs.stability_cases(ctx)
        assert record.agreement["status"] == "fail" and record.gate_failed()
    finally:
        ctx.cache[key] = saved


def test_growth_rate_fails_on_a_stretched_record(ctx):
    """PyBullet's unstable run read on a time axis 10 % too long: its mode at 4.5 Hz
    looks 0.40 Hz lower, far beyond the bound (1/window ~ 0.7 rad/s = 0.1 Hz here)."""
    from dataclasses import replace as dc_replace

    from psm.validation import claims_stability as cs

    assert cs.growth_rate(ctx).status == "pass"
    key = f"stability_run:pybullet:LSM:{cs.unstable_delay(ctx)}"
    saved = ctx.cache[key]
    try:
        ctx.cache[key] = dc_replace(saved, t=1.1 * saved.t)
        record = cs.growth_rate(ctx)
        assert record.status == "fail" and record.values["pybullet"] > 1.0
    finally:
        ctx.cache[key] = saved


def test_growth_rate_fails_when_the_fit_lags_the_rightmost_root(ctx):
    """PyBullet's growing run replaced by a clean decaying mode of the same loop (a root
    of the prediction well left of the rightmost, resolved by the record): the fit lands
    on that root within its bound, but it does not grow as fast as the rightmost one,
    and the gate fails."""
    from dataclasses import replace as dc_replace

    from psm.validation import claims_stability as cs

    name = cs.unstable_case(ctx)
    delay = cs.unstable_delay(ctx, name)
    pred = cs.prediction(ctx, next(c for c in cs.cases(ctx) if c.name == name), delay)
    key = f"stability_run:pybullet:{name}:{delay}"
    saved = ctx.cache[key]
    window = saved.t[-1] / 2
    slow = [
        r for r in pred.roots
        if r.real < pred.roots[0].real - 3.0 / window and r.imag / (2 * np.pi) * window > 4
    ]  # fmt: skip
    assert slow, pred.roots
    mode = np.real(np.exp(slow[0] * saved.t))[:, None] * np.array([[1.0, 0.5, -0.3]])
    try:
        ctx.cache[key] = dc_replace(saved, fine_force=1e-3 * mode)
        record = cs.growth_rate(ctx)
        run = record.extra["runs"][f"{name} at {delay * 1e3:.0f} ms"]["pybullet"]
        assert run["judged"] and not run["keeps_pace"]
        assert record.status == "fail" and record.gate_failed()
    finally:
        ctx.cache[key] = saved


def test_map_fails_when_a_spot_lands_on_the_other_side(ctx):
    """A PyBullet spot record of a point the map calls stable, its forces made to grow
    (times e^(3 t)): the fitted dominant mode grows, the side differs from the map's."""
    from dataclasses import replace as dc_replace

    from psm.validation import claims_stability as cs

    assert cs.stability_map(ctx).agreement["status"] == "pass"
    spot = next(s for s in cs.spots(ctx) if s.stable)
    key = f"map_spot:pybullet:{spot.key}"
    saved = ctx.cache[key]
    try:
        ctx.cache[key] = dc_replace(
            saved, fine_force=saved.fine_force * np.exp(3.0 * saved.t)[:, None]
        )
        record = cs.stability_map(ctx)
        assert record.agreement["status"] == "fail"
        assert record.agreement["deviation"]["pybullet"] == 1.0
    finally:
        ctx.cache[key] = saved


def test_map_fails_when_its_margins_are_off(ctx, monkeypatch):
    """The map's own crossings left unrefined (regula falsi given no step: each crossing
    at its bracket's lower end, a grid or resonance point) move its margins by the
    bracket's width times the loci's phase slope, ~1e-3: beyond the 1e-7 tolerance
    against the per-point loci. The spot checks stay the ones chosen."""
    from psm import stability_map as smap
    from psm.validation import claims_stability as cs

    assert cs.stability_map(ctx).agreement["deviation"]["exactness"] < 1e-7
    saved = ctx.cache.pop("stability_map")
    original = smap._regula_falsi
    monkeypatch.setattr(smap, "_regula_falsi", lambda g, a, b: original(g, a, b, iterations=0))
    try:
        record = cs.stability_map(ctx)
        assert record.agreement["status"] == "fail"
        assert record.agreement["deviation"]["exactness"] > 1e-7
    finally:
        ctx.cache["stability_map"] = saved


def test_unmodeled_mode_fails_on_a_stretched_record(ctx):
    """PyBullet's run of the variant read on a time axis 10 % too long: its 4.47 Hz mode
    looks 0.40 Hz lower, far beyond the bound (1/window ~ 0.7 rad/s = 0.1 Hz)."""
    from dataclasses import replace as dc_replace

    from psm.validation import claims_stability as cs

    assert cs.unmodeled_mode(ctx).agreement["status"] == "pass"
    ((name, delay, design),) = cs.mirror_runs(ctx)
    key = f"stability_run:pybullet:{design.content_hash}:{name}:{delay}"
    saved = ctx.cache[key]
    try:
        ctx.cache[key] = dc_replace(saved, t=saved.t * 1.1)
        record = cs.unmodeled_mode(ctx)
        assert record.agreement["status"] == "fail"
        assert record.agreement["deviation"]["pybullet"] > 1.0
    finally:
        ctx.cache[key] = saved
