"""Figures of the controller claims (``controllers.*``): each shipped controller's
transmissibility (analytic curves, Pinocchio points on the same axes) and the payload's
compliance."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

from psm.validation.figures import STYLE, save

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Curves:
    """One panel: a passive curve and one curve per controller, per source, (n,) on
    ``freq_hz``; ``pinocchio`` drawn as points every ``stride`` frequencies."""

    title: str
    ylabel: str
    freq_hz: Array
    passive: Mapping[str, Array]  # source -> curve
    active: Mapping[str, Mapping[str, Array]]  # controller -> source -> curve
    stride: int = 8


def curves(panels: list[Curves], path: Path) -> Figure:
    """One column of panels, log-log, analytic lines and Pinocchio markers."""
    fig, axes = plt.subplots(len(panels), 1, figsize=(8, 3.6 * len(panels)), squeeze=False)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for ax, p in zip(axes[:, 0], panels, strict=True):
        sl = slice(None, None, p.stride)
        ax.loglog(p.freq_hz, p.passive["analytic"], color="gray", label="passive (analytic)")
        ax.loglog(p.freq_hz[sl], p.passive["pinocchio"][sl], "s", color="gray", ms=3,
                  mfc="none", label="passive (Pinocchio)")  # fmt: skip
        for i, (name, by_src) in enumerate(p.active.items()):
            c = colors[i % len(colors)]
            ax.loglog(p.freq_hz, by_src["analytic"], color=c, label=f"{name} (analytic)")
            ax.loglog(p.freq_hz[sl], by_src["pinocchio"][sl], STYLE["pinocchio"]["marker"],
                      color=c, ms=3, mfc="none", label=f"{name} (Pinocchio)")  # fmt: skip
        ax.set_title(p.title)
        ax.set_xlabel("frequency [Hz]")
        ax.set_ylabel(p.ylabel)
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return save(fig, path)
