"""The paper's numbers as transcribed in psm.paper, checked against each other where the
paper states a thing twice (Table 2's rejections and its RMS values, its text's 95 %,
Table 1 and the test orientations, Fig. 10 and the LSM verdict): only the printed values
and arithmetic, no psm computation. Copies of a transcription checked against themselves
are not here."""

from __future__ import annotations

import math

import pytest

from psm import paper


def half_unit(x: float, digits: int = 3) -> float:
    """Half a unit in the last printed digit of ``x`` printed with ``digits``
    significant digits: the rounding error of a printed value."""
    return 0.5 * 10.0 ** (math.floor(math.log10(abs(x))) - (digits - 1))


#: The one entry of Table 2 whose printed rejection does not follow from its printed RMS
#: values, as the paper prints it (checked against the extracted text): 100 (1 - 1.51e-7 /
#: 5.62e-6) = 97.31 %, printed 97.4 %, 0.09 % off where the printed digits allow 0.06 %.
#: A slip of the paper, listed in docs/conventions.md; psm compares with the RMS values.
INCONSISTENT = ((8.5, 0.0, 0.0), 2)

TABLE2_ENTRIES = [
    pytest.param(o, c, id=f"{','.join(f'{a:g}' for a in o)}-theta_p{c + 1}")
    for o in paper.TEST_ORIENTATIONS_DEG
    for c in range(3)
    if (o, c) != INCONSISTENT
]


def _rejection_error(orientation, channel) -> tuple[float, float, float]:
    """(computed rejection [%], printed one, allowed difference from the printed digits)."""
    row = paper.TABLE2[orientation]
    passive, active = row.passive[channel], row.active[channel]
    # The RMS values are printed to 3 significant digits (rounding error: half a unit
    # in the last digit), the rejection to 0.1 % (error 0.05). With r = active/passive,
    # the computed rejection 100 (1 - r) carries 100 r (da/a + dp/p) of the RMS rounding.
    r = active / passive
    propagated = 100.0 * r * (half_unit(active) / active + half_unit(passive) / passive)
    return 100.0 * (1.0 - r), row.rejection_pct[channel], 0.05 + propagated


def test_table2_has_one_printed_inconsistency():
    computed, printed, bound = _rejection_error(*INCONSISTENT)
    assert bound < abs(computed - printed) < 0.1


@pytest.mark.parametrize(("orientation", "channel"), TABLE2_ENTRIES)
def test_table2_rejection_is_one_minus_active_over_passive(orientation, channel):
    computed, printed, bound = _rejection_error(orientation, channel)
    assert abs(computed - printed) <= bound, (
        f"{orientation} theta_p{channel + 1}: computed {computed:.3f} %, printed {printed} % "
        f"(allowed +-{bound:.3f})"
    )


def test_half_unit():
    assert half_unit(1.65e-5) == pytest.approx(0.005e-5, rel=1e-12)
    assert half_unit(9.80e-8) == pytest.approx(0.005e-8, rel=1e-12)
    assert half_unit(99.3) == pytest.approx(0.05, rel=1e-12)


def test_table2_meets_the_papers_own_95_percent():
    """Two statements of the paper agree: Table 2's smallest rejection is above the 95 %
    its text claims (Sec. 4.2) and psm judges the engines against."""
    smallest = min(min(row.rejection_pct) for row in paper.TABLE2.values())
    assert smallest > paper.FEEDFORWARD_REJECTION_PCT


@pytest.mark.parametrize("orientation", paper.TEST_ORIENTATIONS_DEG)
def test_test_orientations_are_inside_table1(orientation):
    """The orientations of Sec. 4.2 lie inside the workspace of Table 1."""
    for angle, axis in zip(orientation, ("roll", "pitch", "yaw"), strict=True):
        lo, hi = paper.TABLE1_DEG[axis]
        assert lo < angle < hi, (axis, angle, lo, hi)


def test_table1_covers_the_conclusions_8_5_deg():
    """Sec. 5 says every angle can be adjusted "within the range of +-8.5 deg": Table 1's
    limits all lie beyond it."""
    for lo, hi in paper.TABLE1_DEG.values():
        assert lo < -8.5 and hi > 8.5


def test_lsm_loop_numbers_agree_with_its_verdict():
    """Fig. 10's numbers against the paper's LSM verdict: the gain exceeds 0 dB between
    the two gain crossovers and the phase crosses -180 deg inside that interval, so the
    margins are negative, which says unstable, as the paper's LSM case does."""
    f1, f2 = paper.LSM_GAIN_CROSSOVERS_HZ
    assert f1 < paper.LSM_PHASE_CROSSOVER_HZ < f2
    assert paper.LSM_PHASE_MARGIN_DEG < 0.0
    (lsm,) = [c for c in paper.SUPPORT_CASES if c.name == "LSM"]
    assert not lsm.stable


def test_feedforward_claims_are_in_the_disturbance_band(reference):
    """The paper's 100-700 Hz band lies inside the reference design's disturbance band,
    so the claim about it can be tested at all."""
    lo, hi = paper.FEEDFORWARD_AMPLIFICATION_BAND_HZ
    band_lo, band_hi = reference.disturbance.band
    assert band_lo < lo < hi < band_hi
