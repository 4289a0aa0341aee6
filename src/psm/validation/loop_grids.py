"""The frequency grids of the closed loops of the feedforward and controller claims
(:mod:`psm.validation.feedforward_loops`, :mod:`psm.validation.controller_loops`): the
transmissibility grid, the Parseval grid and the 100-700 Hz amplification band. Apart,
so that both loop modules read them without importing each other."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from psm.paper import FEEDFORWARD_AMPLIFICATION_BAND_HZ
from psm.validation.claims_transmissibility import BAND
from psm.validation.context import Context

Array = NDArray[np.float64]


def grid(ctx: Context) -> Array:
    """The transmissibility grid [Hz]: Fig. 8's band, 400 points (quick) or 2000."""
    return np.logspace(np.log10(BAND[0]), np.log10(BAND[1]), 400 if ctx.quick else 2000)


def parseval_grid() -> Array:
    """Frequencies of the RMS predictions [Hz]: 1e-3 Hz to Nyquist at 1e-4 s, dense
    enough (4e-4 relative spacing, 25 points per half-power bandwidth) for the 0.5 %-
    damped array modes and the ~0.7 %-damped suspension modes, whose half-power
    bandwidths are 2 zeta f ~ 1e-2 f."""
    return np.geomspace(1e-3, 5000.0, 40_000)


def in_band(f: Array) -> NDArray[np.bool_]:
    """The frequencies of ``f`` in the paper's 100-700 Hz amplification band."""
    lo, hi = FEEDFORWARD_AMPLIFICATION_BAND_HZ
    return (f >= lo) & (f <= hi)
