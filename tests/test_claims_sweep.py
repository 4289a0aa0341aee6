"""sweep.yield_quick: its yields are the rows' verdicts, its samples are psm sweep's, its
agreement part passes on the worst sample and fails when Pinocchio's side is moved beyond
the gate; a user's design is swept with its own tolerance file or the reference's, and
a design with nothing to sweep is not judged, with the reason."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import stats

from perturb import overridden
from psm.design.reader import shipped_design_text
from psm.design.tolerances import shipped_tolerances_text
from psm.model import transmissibility as tr
from psm.sweep import specs
from psm.validation import claims_sweep as csw
from psm.validation import sweep_run

#: A smaller sweep than the quick run's 32 (the claim's code is the same): four samples
#: in two chunks keep the test to seconds per sample.
SMALL = 4


@pytest.fixture(scope="module")
def ctx(tmp_path_factory, reference):
    from psm.validation.context import Context

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(csw, "QUICK_SAMPLES", SMALL)
        mp.setattr(csw, "CHUNK", 2)
        c = Context(design=reference, out_dir=tmp_path_factory.mktemp("sweepclaim"),
                    quick=True, verbose=False)  # fmt: skip
        c.figures_dir.mkdir(parents=True, exist_ok=True)
        yield c
        c.close()


@pytest.fixture(scope="module")
def record(ctx):
    return csw.yield_quick(ctx)


def test_needs_are_the_chunks_the_nominal_and_the_worst_sample(ctx):
    needs = csw.needs(ctx)
    assert [n.args for n in needs[:2]] == [((0, 1),), ((2, 3),)]
    assert needs[2] == csw.nominal_need()
    rows = csw.rows(ctx)
    worst = min(rows, key=lambda r: r[csw.METRIC])["sample"]
    assert needs[3] == csw.pinocchio_need(worst)


def test_rows_are_psm_sweeps(ctx):
    """The claim's chunks are psm sweep's rows of the same plan (one chunk in process)."""
    ours = csw.rows(ctx)
    theirs = sweep_run.run_sweep(shipped_design_text("reference"),
                                 shipped_tolerances_text("reference"), samples=SMALL,
                                 seed=csw.SEED, sensitivity_budget=0, chunk=SMALL,
                                 workers=0, source="reference tolerances").rows  # fmt: skip
    assert [r["sample"] for r in ours] == [r["sample"] for r in theirs] == list(range(SMALL))
    for a, b in zip(ours, theirs, strict=True):
        num = [k for k, v in a.items() if isinstance(v, float)]
        # the same code on the same machine, one BLAS thread: round-off at most
        np.testing.assert_allclose([b[k] for k in num], [a[k] for k in num], rtol=1e-12)


def test_yields_are_the_rows_verdicts(ctx, record):
    """Each yield counts the rows meeting its spec; the interval is Clopper-Pearson's."""
    rows = csw.rows(ctx)
    ys = record.extra["yields"]
    for s in specs.SPECS:
        k = sum(s.passes(r) for r in rows)
        assert ys[s.name]["passes"] == k and ys[s.name]["samples"] == SMALL, s.name
        lo = 0.0 if k == 0 else stats.beta.ppf(0.025, k, SMALL - k + 1)
        assert ys[s.name]["low"] == pytest.approx(lo, abs=1e-12)
    att = np.array([r[csw.METRIC] for r in rows])
    assert record.extra["worst_attenuation_db"] == att.min()
    assert record.values == {"analytic": ys["all"]["yield"]}
    assert ys["all"]["passes"] == sum(all(specs.verdicts(r).values()) for r in rows)
    assert record.status == "finding" and record.kind == "finding"
    assert record.figure == "figures/sweep_yield_quick.png"
    assert (ctx.figures_dir / "sweep_yield_quick.png").stat().st_size > 0


def test_a_partial_yield_has_clopper_pearsons_interval(ctx):
    """The quick design's yields are 0, where only the upper end is informative: rows
    copied with the attenuation of the first half set above the 50 dB spec give k = n/2,
    whose interval is the beta quantiles ``B(0.025; k, n-k+1)`` and
    ``B(0.975; k+1, n-k)`` (Clopper-Pearson), to scipy's round-off."""
    from psm.validation import sweep_stats

    rows = [dict(r) for r in csw.rows(ctx)]
    for r in rows[: SMALL // 2]:
        r[csw.METRIC] = 60.0
    k, n = SMALL // 2, SMALL
    y = sweep_stats.yields(rows)["attenuation_50db"]
    assert y["passes"] == k and y["yield"] == pytest.approx(k / n, abs=1e-15)
    assert y["low"] == pytest.approx(stats.beta.ppf(0.025, k, n - k + 1), abs=1e-12)
    assert y["high"] == pytest.approx(stats.beta.ppf(0.975, k + 1, n - k), abs=1e-12)
    assert 0.0 < y["low"] < k / n < y["high"] < 1.0


def test_top_driver_is_the_largest_rank_correlation(ctx, record):
    rows = csw.rows(ctx)
    top = record.extra["top_driver"]
    y = [r[csw.METRIC] for r in rows]
    rho = stats.spearmanr([r[top["parameter"]] for r in rows], y).statistic
    assert top["spearman_rho"] == pytest.approx(rho, abs=1e-12)
    tol, _ = sweep_run.prepared(shipped_design_text("reference"),
                                shipped_tolerances_text("reference"), "t")  # fmt: skip
    for name in tol.names:
        x = [r[name] for r in rows]
        if np.ptp(x) > 0:
            assert abs(stats.spearmanr(x, y).statistic) <= abs(rho) + 1e-12, name


def test_agreement_passes_on_the_worst_sample(record):
    assert record.agreement is not None
    assert record.agreement["status"] == "pass"
    assert record.agreement["deviation"]["pinocchio"] < 1e-6


def test_gate_is_the_transmissibility_gate(ctx):
    """The agreement tolerance is transmissibility.engines_db's analytic one."""
    ours = ctx.gates[csw.ID].agreement_tol("pinocchio")
    assert ours == ctx.gates["transmissibility.engines_db"].agreement_tol("analytic")


def test_agreement_fails_when_pinocchio_is_moved(ctx):
    """Pinocchio's singular values 2e-6 dB higher (twice the gate): the part fails."""
    rows = csw.rows(ctx)
    need = csw.pinocchio_need(csw.worst(rows))
    pin = ctx.result(need)
    moved = {**pin, "pinocchio": pin["pinocchio"] * 10 ** (2e-6 / 20)}
    with overridden(ctx, need, moved):
        r = csw.yield_quick(ctx)
    assert r.agreement is not None and r.agreement["status"] == "fail"
    assert r.gate_failed()
    dev = float(np.max(np.abs(tr.db(moved["sweep"]) - tr.db(moved["pinocchio"]))))
    assert r.agreement["deviation"]["pinocchio"] == pytest.approx(dev, rel=1e-12)


def test_a_design_derived_in_code_is_not_judged(tmp_path, reference):
    """A design changed with dataclasses.replace keeps its origin's text, which no longer
    describes it: nothing is swept, and the record says why."""
    from psm.validation.context import Context

    act = dataclasses.replace(reference.actuators, k_f=1.01 * reference.actuators.k_f)
    other = dataclasses.replace(reference, name="other", actuators=act)
    assert other.text == reference.text  # the stale text the claim must not trust
    c = Context(design=other, out_dir=tmp_path, quick=True, verbose=False)
    try:
        assert csw.files(c) is None and csw.needs(c) == []
        r = csw.yield_quick(c)
        assert r.status == "finding" and r.agreement is not None
        assert r.agreement["status"] == "not judged" and not r.gate_failed()
        assert "derived in code" in r.detail
    finally:
        c.close()


def _context(tmp_path, text: str, name: str = "mine.toml"):
    from psm.design.reader import load_design
    from psm.validation.context import Context

    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return Context(design=load_design(path), out_dir=tmp_path / "out", quick=True,
                   verbose=False)  # fmt: skip


def _renamed(text: str) -> str:
    """The reference design under another name and with k_f 1 % stiffer: its content is
    no shipped design's."""
    import re

    text = text.replace('name = "reference"', 'name = "mine"', 1)
    k = re.search(r"^k_f = ([0-9.e+-]+)", text, flags=re.M)
    assert k is not None
    return text.replace(k.group(0), f"k_f = {1.01 * float(k.group(1))!r}", 1)


def test_a_user_design_gets_the_reference_tolerances(tmp_path):
    """A design file with no tolerance file beside it: the reference's tolerances are
    applied to it (they name fields every design with the reference's leg and array names
    has), and the record says so."""
    c = _context(tmp_path, _renamed(shipped_design_text("reference")))
    try:
        label, design_text, tol_text = csw.files(c)
        assert label == "the reference's tolerances applied to this design"
        assert design_text == c.design.text and tol_text == shipped_tolerances_text("reference")
    finally:
        c.close()


def test_a_tolerance_file_beside_the_design_is_used(tmp_path):
    mine = shipped_tolerances_text("reference").replace('design = "reference"', 'design = "mine"')
    (tmp_path / "mine-tolerances.toml").write_text(mine, encoding="utf-8")
    c = _context(tmp_path, _renamed(shipped_design_text("reference")))
    try:
        label, _, tol_text = csw.files(c)
        assert label == str(tmp_path / "mine-tolerances.toml") and tol_text == mine
    finally:
        c.close()


def test_tolerances_that_do_not_apply_are_named(tmp_path):
    """A design whose legs have other names than the reference's: the reference's
    tolerances name legs it lacks, so nothing is swept and the record carries the
    tolerance reader's error."""
    text = _renamed(shipped_design_text("reference")).replace('"c1"', '"k1"')
    c = _context(tmp_path, text)
    try:
        assert csw.files(c) is None
        r = csw.yield_quick(c)
        assert r.agreement is not None and r.agreement["status"] == "not judged"
        assert "do not apply" in r.detail and "c1" in r.detail
    finally:
        c.close()
