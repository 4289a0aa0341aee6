"""Figure of ``harness.bricard``: Bricard's mechanism (IFToMM A04) in the three engines,
P3's coordinates and the mechanical energy's variation against time."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
from matplotlib.figure import Figure

from psm.bricard import Reference, Run
from psm.validation.figures import STYLE, save

_LINES = ("-", "--", ":")


def bricard(
    runs: Mapping[str, Run], half: Mapping[str, Run], path: Path, reference: Reference
) -> Figure:
    """Left: P3's x, y, z [m] against time for each engine at the claim's step, with the
    benchmark's reference digitized from its published plot (dots). Right: energy
    variation ``E(t) - E(0)`` [J] at the step (solid) and at half of it (dashed)."""
    fig, (ax_p, ax_e) = plt.subplots(1, 2, figsize=(11, 4.2))
    for k, pts in enumerate(reference.points.values()):
        ax_p.plot(pts[:, 0], pts[:, 1], "o", color="black", markersize=2.2,
                  label="benchmark reference (digitized plot)" if k == 0 else None)  # fmt: skip
    for i, ((engine, run), ls) in enumerate(zip(runs.items(), _LINES, strict=False)):
        color = STYLE[engine]["color"]
        for k, axis in enumerate("xyz"):
            ax_p.plot(run.times, run.point[:, k], color=color, linestyle=ls, linewidth=1.2,
                      label=f"{STYLE[engine]['label']} {axis}" if k == 0 else None)  # fmt: skip
        ax_e.plot(run.times, run.energy - run.energy[0], color=color, linewidth=2.6 - 0.7 * i,
                  label=f"{STYLE[engine]['label']}, dt")  # fmt: skip
        h = half[engine]
        ax_e.plot(h.times, h.energy - h.energy[0], color=color, linestyle="--",
                  label=f"{STYLE[engine]['label']}, dt/2")  # fmt: skip
    ax_e.axhline(0.0, color="black", linewidth=0.8, label="theory (0)")
    ax_p.set(xlabel="time [s]", ylabel="P3 coordinates x, y, z [m]",
             title="P3 of Bricard's mechanism (A04)")  # fmt: skip
    ax_e.set(xlabel="time [s]", ylabel="E(t) - E(0) [J]", title="mechanical energy variation")
    for ax in (ax_p, ax_e):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    return save(fig, path)
