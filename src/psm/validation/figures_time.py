"""Time-domain figures of the validation report: the engines' time responses against
the linearization, Table 2 and the jitter clouds (paper Fig. 9)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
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
class Spectrum:
    """One amplitude spectral density of the time-response figure [rad/sqrt(Hz)], with
    its legend label and line (None: matplotlib's default)."""

    label: str
    asd: Array
    color: str
    linestyle: str | None = None
    linewidth: float | None = None


@dataclass(frozen=True)
class TimeResponseRow:
    """One orientation of the time-response figure: the histories of each source
    (``analytic``, the reference; ``pinocchio``; ``pybullet``) and the spectra."""

    title: str
    #: (N,) sample times [s]
    t_s: Array
    #: the samples to zoom on in the angle's panel
    window: slice
    #: source -> (N,) first platform angle relative to the base [rad]
    relative_rad: Mapping[str, Array]
    #: source -> (N,) base x displacement [m]
    base_m: Mapping[str, Array]
    #: frequencies of the spectra [Hz]
    asd_freq_hz: Array
    #: the reference signal's spectrum and those of the differences
    spectra: Sequence[Spectrum]


def time_response(rows: Sequence[TimeResponseRow], path: Path) -> Figure:
    """Time histories of one seeded support-wrench run in each source, and the spectrum
    of their differences, one row per orientation."""
    colors = {
        "analytic": "0.2",
        **{k: STYLE[k]["color"] for k in ("pinocchio", "pybullet", "mujoco")},
    }
    labels = {
        "analytic": "linearization, exact discretization (reference)",
        "pinocchio": "Pinocchio simulator",
        "pybullet": "PyBullet",
        "mujoco": "MuJoCo",
    }
    fig, axes = plt.subplots(len(rows), 3, figsize=(16, 3.3 * len(rows)), squeeze=False)
    for ax_row, row in zip(axes, rows, strict=True):
        t, win = row.t_s, row.window
        for source, y in row.relative_rad.items():
            ax_row[0].plot(t[win], y[win], color=colors[source], label=labels[source],
                           linewidth=2.4 if source == "analytic" else 1.0,
                           linestyle="-" if source != "pybullet" else "--")  # fmt: skip
        for source, y in row.base_m.items():
            ax_row[1].plot(t, y, color=colors[source], label=labels[source],
                           linewidth=2.4 if source == "analytic" else 1.0,
                           linestyle="-" if source != "pybullet" else "--")  # fmt: skip
        ax_row[0].set_title(f"{row.title}: platform angle 1 relative to the base", fontsize=9)
        ax_row[0].set_ylabel("[rad]")
        ax_row[1].set_title(f"{row.title}: base displacement x", fontsize=9)
        ax_row[1].set_ylabel("[m]")
        for sp in row.spectra:
            ax_row[2].loglog(row.asd_freq_hz, sp.asd, label=sp.label, color=sp.color,
                             linestyle=sp.linestyle, linewidth=sp.linewidth)  # fmt: skip
        ax_row[2].set_title("amplitude spectra: signal and differences (angle 1)", fontsize=9)
        ax_row[2].set_ylabel("[rad/sqrt(Hz)]")
        for ax in ax_row:
            ax.grid(alpha=0.3, which="both")
        ax_row[0].set_xlabel("time [s]")
        ax_row[1].set_xlabel("time [s]")
        ax_row[2].set_xlabel("frequency [Hz]")
    axes[0, 0].legend(fontsize=7)
    axes[0, 2].legend(fontsize=7)
    fig.tight_layout()
    return save(fig, path)


@dataclass(frozen=True)
class ChannelRms:
    """RMS of the three platform angles theta_p1..3, (3,) [rad], passive and active."""

    passive_rad: Array
    active_rad: Array


@dataclass(frozen=True)
class Parseval:
    """The Parseval prediction of the three angles' RMS, (3,) [rad], and its spread over
    the record (one standard deviation, (3,) [rad])."""

    rms_rad: Array
    spread_rad: Array


@dataclass(frozen=True)
class Table2Row:
    """One orientation of Table 2: the paper's RMS, each engine's and the prediction."""

    #: the orientation as written in the panel's title, e.g. ``(0, 0, 0)`` [deg]
    orientation: str
    paper: ChannelRms
    pinocchio: ChannelRms
    pybullet: ChannelRms
    parseval_passive: Parseval
    parseval_active: Parseval
    #: MuJoCo's RMS, when it is installed
    mujoco: ChannelRms | None = None


def table2(rows: Sequence[Table2Row], path: Path) -> Figure:
    """Table 2: RMS of each platform angle, passive and active, per orientation: the
    paper, the engines (MuJoCo when installed) and the Parseval prediction with its spread
    over the record."""
    fig, axes = plt.subplots(1, len(rows), figsize=(4.4 * len(rows), 4.2), squeeze=False)
    for ax, row in zip(axes[0], rows, strict=True):
        x = np.arange(3)
        sources: tuple[tuple[str, str, ChannelRms], ...] = (("paper", "black", row.paper),
                   ("pinocchio", STYLE["pinocchio"]["color"], row.pinocchio),
                   ("pybullet", STYLE["pybullet"]["color"], row.pybullet))  # fmt: skip
        if row.mujoco is not None:
            sources += (("mujoco", STYLE["mujoco"]["color"], row.mujoco),)
        for k, (name, color, rms) in enumerate(sources):
            for kind, marker, values in (("passive", "o", rms.passive_rad),
                                         ("active", "s", rms.active_rad)):  # fmt: skip
                ax.semilogy(x + 0.12 * (k - 1), values, linestyle="none",
                            marker=marker, color=color, markerfacecolor="none" if
                            kind == "active" else color,
                            label=f"{name} {kind}")  # fmt: skip
        for kind, pred in (("passive", row.parseval_passive), ("active", row.parseval_active)):
            ax.errorbar(x + 0.3, pred.rms_rad, yerr=pred.spread_rad, fmt="_",
                        color=STYLE["analytic"]["color"], capsize=3,
                        label=f"Parseval {kind} (+-1 sd)")  # fmt: skip
        ax.set_xticks(x, ["theta_p1", "theta_p2", "theta_p3"])
        ax.set_title(f"{row.orientation} deg", fontsize=9)
        ax.set_ylabel("RMS [rad]")
        ax.grid(alpha=0.3, which="both", axis="y")
    axes[0, 0].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return save(fig, path)


@dataclass(frozen=True)
class ImageCloud:
    """Image points of the line of sight, (N, 2) [m], and their convex hull's vertices,
    (H, 2) [m]."""

    points_m: Array
    hull_m: Array


@dataclass(frozen=True)
class JitterCloud:
    """One engine's image points at one orientation, passive and active."""

    #: the orientation as written in the panel's title, e.g. ``(0, 0, 0)`` [deg]
    orientation: str
    #: ``pinocchio`` or ``pybullet`` (its colour and label in :data:`STYLE`)
    engine: str
    passive: ImageCloud
    active: ImageCloud


def jitter(clouds: Sequence[JitterCloud], path: Path) -> Figure:
    """Paper Fig. 9: image-point scatter, passive (left of each pair) and active (right),
    each engine's cloud with its convex hull, one row per orientation (in the order of
    their first cloud) [m]."""
    orientations = list(dict.fromkeys(c.orientation for c in clouds))
    n = len(orientations)
    fig, axes = plt.subplots(n, 2, figsize=(9, 4.2 * n), squeeze=False)
    for row, orientation in zip(axes, orientations, strict=True):
        for ax, kind in zip(row, ("passive", "active"), strict=True):
            for c in (c for c in clouds if c.orientation == orientation):
                cloud = c.passive if kind == "passive" else c.active
                pts = cloud.points_m[::20]
                hull = cloud.hull_m
                color = STYLE[c.engine]["color"]
                ax.plot(pts[:, 0], pts[:, 1], ",", color=color, alpha=0.5)
                closed = np.vstack([hull, hull[:1]])
                ax.plot(closed[:, 0], closed[:, 1], color=color, linewidth=1,
                        linestyle="-" if c.engine == "pinocchio" else "--",
                        label=f"{STYLE[c.engine]['label']} hull")  # fmt: skip
            ax.set_title(f"{orientation} deg, {kind}", fontsize=9)
            ax.set_xlabel("image x [m]")
            ax.set_ylabel("image y [m]")
            ax.set_aspect("equal", adjustable="datalim")
            ax.ticklabel_format(style="sci", scilimits=(0, 0))
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return save(fig, path)
