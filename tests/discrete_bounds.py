"""A discrete leg controller against its continuous gains, for the tests of the controllers
that feed a feedforward and an IFF (tests/test_ff_damped.py, tests/test_ff_iff.py)."""

from __future__ import annotations

import numpy as np

from psm.control import feedforward as ff
from psm.model import transmissibility as tr


def assert_meets_continuous_gains(realization, gains, control, dt, f):
    """``realization`` (inputs base_acc (6), fine (3), fine_velocity (3)) against the
    continuous ``F = (E - K_u)^-1 (K_b q_b + K_d d_f)`` of ``gains`` (controller_loops.
    Gains on ``f``), per frequency, relative in the 2-norm, within ``w dt + |phase error|
    + (w dt)^2 / 12`` on the base path (the digital low-pass's phase error, psm.control.
    feedforward.lowpass_phase_error) and ``w dt + (w dt)^2 / 12`` on the strut's (the
    callers' docstrings say why)."""
    s = tr.laplace(f)
    r = realization.frequency_response(f)
    inv = np.linalg.inv(np.eye(3) - gains.k_u)
    kb, kd = inv @ gains.k_b, inv @ gains.k_d
    wdt = 2 * np.pi * f * dt
    phase = np.abs(np.radians(ff.lowpass_phase_error(control, dt, f)))

    def rel(a, b):
        return np.linalg.norm(a - b, 2, axis=(1, 2)) / np.linalg.norm(b, 2, axis=(1, 2))

    e_b = rel(r[:, :, :6] * s * s, kb)
    e_d = rel(r[:, :, 6:9] + s * r[:, :, 9:], kd)
    assert np.all(e_b <= wdt + phase + wdt**2 / 12), np.max(e_b / (wdt + phase))
    assert np.all(e_d <= wdt + wdt**2 / 12), np.max(e_d / wdt)
