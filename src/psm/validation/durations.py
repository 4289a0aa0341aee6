"""How long the validation's records are and at what step they run: the H1
identification's segments and the stability runs' lengths and step.

Plain numbers of the design and the run (no engine, no claim): the Context refuses a
design whose records are too short for them before any work, and the runs and claims
read them from here.
"""

from __future__ import annotations

from typing import Any

#: Welch segment of the H1 identification [s]: 1 Hz resolution and, over the design's
#: 16 s, 16 non-overlapping segments (10 degrees of freedom beyond the 6 inputs); a quick
#: run's quarter-length record gets half-length segments.
SEGMENT = 1.0


#: Order of the differences an identification takes of its record (accelerations from
#: positions, :func:`identify`): each drops one sample.
DIFFERENCES = 2


def segment_seconds(quick: bool) -> float:
    """The H1's Welch segment [s]: :data:`SEGMENT`, half of it in a quick run (whose
    records are shorter)."""
    return SEGMENT / 2 if quick else SEGMENT


def h1_record_seconds(dof: float, *, quick: bool) -> float:
    """The shortest record [s] whose H1 leaves ``dof`` degrees of freedom (non-overlapping
    segments) beyond its 6 inputs (the support wrench's six components)."""
    return (6 + dof) * segment_seconds(quick)


#: Length of the stability runs [s]: the four cases at the design's delay (their verdict:
#: the loop modes decay at 0.24 1/s or faster, so the last quarter's largest force falls
#: below the first's within 2 s), and the LSM beyond its delay margin, which must grow
#: (half in a quick run: its fitted half, 3 s or 1.5 s, still resolves its 0.74 1/s).
STABILITY_SECONDS = 2.0


UNSTABLE_SECONDS = 6.0


#: Length of a spot check of the stability map [s], quick or not: its fitted half (2 s)
#: must resolve the loop mode's rate of the points near the boundary (|Re s| T / 2 >= 1).
MAP_SECONDS = 4.0


#: The stability runs step at this multiple of the design's time step: they carry no
#: disturbance, only the loop (4.5 Hz) and the controller's filters (stop band from
#: 1 kHz); at 2e-4 s (5 kHz) the digital low-pass's stop edge sits at 0.4 of Nyquist
#: (prewarped, as at 1e-4 s) and the stiffest explicit spring, a 300 Hz payload mode, at
#: w dt = 0.38 (semi-implicit Euler is stable below 2). Every bound on these runs takes
#: its discretization at this step (the stepped loop's pole).
STABILITY_STEP_FACTOR = 2


def stability_dt(design: Any) -> float:
    """The step of the stability runs [s] (:data:`STABILITY_STEP_FACTOR`)."""
    return float(STABILITY_STEP_FACTOR * design.disturbance.time_step)
