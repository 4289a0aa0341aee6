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


@dataclass(frozen=True)
class RmsPanel:
    """One controller at one orientation: each engine's RMS per channel [rad], passive
    and active, and the Parseval predictions ``(rms, spread)`` (3,) each [rad]."""

    title: str
    passive: Mapping[str, Array]  # engine -> (3,)
    active: Mapping[str, Array]  # engine -> (3,)
    predicted_passive: tuple[Array, Array]
    predicted_active: tuple[Array, Array]
    #: what the two sets are (controllers.limits: without and with the loop's limits)
    labels: tuple[str, str] = ("passive", "active")


def rms_panels(panels: list[RmsPanel], path: Path) -> Figure:
    """A row of panels per orientation (one per controller), the same axes: RMS of each
    platform angle, the engines' markers beside the Parseval prediction (+-1 sd), the
    analytic one's legend "Parseval"."""
    ncol = 4
    nrow = (len(panels) + ncol - 1) // ncol
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.2 * ncol, 3.8 * nrow), squeeze=False,
                             sharey=True)  # fmt: skip
    x = np.arange(3)
    for ax, p in zip(axes.flat, panels, strict=False):
        for i, (engine, rms) in enumerate(p.passive.items()):
            style = STYLE.get(engine, {"color": "black"})
            ax.semilogy(x + 0.1 * (i - 1), rms, "o", color=style["color"], ms=4,
                        label=f"{engine} {p.labels[0]}")  # fmt: skip
        for i, (engine, rms) in enumerate(p.active.items()):
            style = STYLE.get(engine, {"color": "black"})
            ax.semilogy(x + 0.1 * (i - 1), rms, "s", color=style["color"], mfc="none", ms=5,
                        label=f"{engine} {p.labels[1]}")  # fmt: skip
        preds = ((p.labels[0], p.predicted_passive, 0.28, "gray"),
                 (p.labels[1], p.predicted_active, 0.4, STYLE["analytic"]["color"]))  # fmt: skip
        for kind, (rms, sd), dx, color in preds:
            ax.errorbar(x + dx, rms, yerr=sd, fmt="_", color=color, capsize=3,
                        label=f"Parseval {kind} (+-1 sd)")  # fmt: skip
        ax.set_xticks(x, ["theta_p1", "theta_p2", "theta_p3"])
        ax.set_title(p.title, fontsize=8)
        ax.grid(alpha=0.3, which="both", axis="y")
    for ax in axes[:, 0]:
        ax.set_ylabel("RMS [rad]")
    for ax in list(axes.flat)[len(panels) :]:
        ax.set_visible(False)
    axes[0, 0].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return save(fig, path)
