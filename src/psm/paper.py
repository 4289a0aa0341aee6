"""What the paper states: test conditions and reported results, in one place.

H. Zhang, Z. Xu, A. Xu, E. Zhang, "Novel Pointing and Stabilizing Manipulator for Optical
Space Payloads", Applied Sciences 13 (2023) 2188, Section 4 (its ADAMS virtual
prototype). Every number the suite compares with the paper, or uses because the paper
used it, is defined here once; the values the paper states about the hardware (payload
mass, support-module masses, damping, delay, filters) are design data and live in the
design file (``psm/designs/reference.toml``).

The numbers the paper states as its results (50 dB, 9 dB in 100-700 Hz, 95 %, 2e-8 deg,
eps = 1e-6 m) are the pass limits of its paper gates, and this is their one home:
``validation/gates.toml`` names them (``psm.paper.X``) and holds no copy. A paper gate
judges the paper's own statement, so its limit has no reason of its own to write beside
it; any other number would be another claim. ``gates.toml`` holds what is ours: the
allowances around a paper value (``paper_tolerance``), the agreement tolerances and the
thresholds of our methods, each with its reason.
"""

from __future__ import annotations

from dataclasses import dataclass

#: The four test orientations (roll, pitch, yaw) [deg] of Sec. 4.2 (Table 2, Fig. 8).
TEST_ORIENTATIONS_DEG: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.0, 0.0),
    (8.5, 0.0, 0.0),
    (0.0, -7.0, 0.0),
    (0.0, 0.0, 14.0),
)

#: Table 1: workspace limits (min, max) of roll, pitch, yaw [deg].
TABLE1_DEG: dict[str, tuple[float, float]] = {
    "roll": (-8.97929, 9.60083),
    "pitch": (-10.6959, 9.7894),
    "yaw": (-14.4935, 16.6285),
}

#: The coarse joint-space boundary is traversed in steps of this [m] (Sec. 4.1).
WORKSPACE_STEP = 2e-3

#: The example tolerance of the adjustment on the fine displacements [m] (Sec. 2.3): the
#: gradient iteration stops at ``max |d_f| < eps``.
ADJUSTMENT_EPS = 1e-6
#: The adjustment's pointing error [deg]: "error below 2 x 10^-8 degrees" (Sec. 5).
ADJUSTMENT_ERROR_DEG = 2e-8


@dataclass(frozen=True)
class Table2Row:
    """One orientation of Table 2: RMS of the platform angles theta_p1..3 [rad] under the
    0.1-1000 Hz white-noise force, passive and active, and the rejection [%]."""

    passive: tuple[float, float, float]
    active: tuple[float, float, float]
    rejection_pct: tuple[float, float, float]


#: Table 2, keyed by test orientation [deg].
TABLE2: dict[tuple[float, float, float], Table2Row] = {
    (0.0, 0.0, 0.0): Table2Row(
        (1.65e-5, 5.02e-6, 5.34e-6), (1.14e-7, 1.89e-8, 1.22e-7), (99.3, 99.6, 97.7)
    ),
    (8.5, 0.0, 0.0): Table2Row(
        (1.65e-5, 5.03e-6, 5.62e-6), (8.22e-8, 3.49e-8, 1.51e-7), (99.5, 99.3, 97.4)
    ),
    (0.0, -7.0, 0.0): Table2Row(
        (1.65e-5, 5.02e-6, 5.68e-6), (5.53e-8, 1.58e-7, 1.25e-7), (99.7, 96.9, 97.8)
    ),
    (0.0, 0.0, 14.0): Table2Row(
        (1.64e-5, 5.63e-6, 5.37e-6), (9.80e-8, 1.77e-7, 5.67e-8), (99.4, 96.9, 98.9)
    ),
}


@dataclass(frozen=True)
class SupportCase:
    """One of the paper's stability cases (Sec. 4.2, Fig. 10-11): which support module
    (the design's ``support_module`` or ``support_module_light``) and which fine damping
    (the design's ``c_f`` or ``c_f_large``)."""

    name: str
    light: bool
    large_damping: bool
    stable: bool  # the paper's verdict with its 0.02 s loop delay


#: OSM, LSM, LDOSM, LDLSM: only the LSM is unstable in the paper.
SUPPORT_CASES: tuple[SupportCase, ...] = (
    SupportCase("OSM", light=False, large_damping=False, stable=True),
    SupportCase("LSM", light=True, large_damping=False, stable=False),
    SupportCase("LDOSM", light=False, large_damping=True, stable=True),
    SupportCase("LDLSM", light=True, large_damping=True, stable=True),
)

#: The LSM loop (Fig. 10): gain crossovers [Hz], phase crossover [Hz], phase margin [deg].
LSM_GAIN_CROSSOVERS_HZ = (5.16, 5.57)
LSM_PHASE_CROSSOVER_HZ = 5.42
LSM_PHASE_MARGIN_DEG = -26.2

#: Feedforward claims (Sec. 4.2, Fig. 8): best attenuation [dB], largest amplification in
#: the band [dB] and the band [Hz], smallest RMS rejection of any channel [%].
FEEDFORWARD_MAX_ATTENUATION_DB = 50.0
FEEDFORWARD_AMPLIFICATION_DB = 9.0
FEEDFORWARD_AMPLIFICATION_BAND_HZ = (100.0, 700.0)
FEEDFORWARD_REJECTION_PCT = 95.0
