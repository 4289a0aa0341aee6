"""Figures of the validation report: paper, analytic, Pinocchio and PyBullet on shared axes.

Every function writes one PNG and returns the figure (never shows it). Colours and
markers are fixed per source across all figures (:data:`STYLE`). This module holds the
style and the kinematics and dynamics figures; the others are in
:mod:`psm.validation.figures_frequency`, :mod:`psm.validation.figures_time` and
:mod:`psm.validation.figures_stability`, each input a frozen dataclass beside the function
that draws it (built by the claims, which these modules never import).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.figure import Figure
from numpy.typing import NDArray

Array = NDArray[np.float64]

STYLE: dict[str, dict[str, Any]] = {
    "paper": {"color": "black", "linestyle": "--", "label": "paper"},
    "analytic": {"color": "#1f77b4", "marker": "o", "label": "analytic (psm)"},
    "pinocchio": {"color": "#ff7f0e", "marker": "s", "label": "Pinocchio"},
    "pybullet": {"color": "#2ca02c", "marker": "^", "label": "PyBullet"},
    "mujoco": {"color": "#d62728", "marker": "x", "label": "MuJoCo"},
}
AXES = ("roll", "pitch", "yaw")
PLANES = ((0, 1), (1, 2), (2, 0))
#: Smallest value drawn on a log axis (an error of exactly zero is drawn here).
LOG_FLOOR = 1e-17


def save(fig: Figure, path: Path) -> Figure:
    """Write ``fig`` to ``path`` as PNG (no software tag: the bytes depend on the figure
    alone), close it and return it."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, metadata={"Software": None})
    plt.close(fig)
    return fig


def workspace(
    rpy_analytic: Array,
    rpy_pinocchio: Array,
    extremes_pybullet: dict[str, Array],
    table1: dict[str, tuple[float, float]],
    path: Path,
    extremes_mujoco: dict[str, Array] | None = None,
) -> Figure:
    """Workspace envelope [deg]: 3-D cloud and its three planar projections, with the
    Table 1 limits as a dashed box, Pinocchio's traversal and PyBullet (and MuJoCo, when
    given) at the extremes (``extremes_pybullet[axis]``: the (min, max) points of that
    angle, shape (2, 3))."""
    fig = plt.figure(figsize=(12, 10))
    ax3 = fig.add_subplot(2, 2, 1, projection="3d")
    a = rpy_analytic
    ax3.scatter(a[:, 0], a[:, 1], a[:, 2], s=3, c=a[:, 2], cmap="viridis", alpha=0.6)
    ax3.set_xlabel("roll [deg]")
    ax3.set_ylabel("pitch [deg]")
    ax3.set_zlabel("yaw [deg]")
    ax3.set_title("workspace envelope (analytic, coarse boundary, 2 mm steps)", fontsize=10)
    lo = np.array([table1[x][0] for x in AXES])
    hi = np.array([table1[x][1] for x in AXES])
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1)):
        for u in (lo[j], hi[j]):
            for v in (lo[k], hi[k]):
                p = np.zeros((2, 3))
                p[:, i] = [lo[i], hi[i]]
                p[:, j] = u
                p[:, k] = v
                ax3.plot(
                    p[:, 0], p[:, 1], p[:, 2], **{**STYLE["paper"], "label": None}, linewidth=0.8
                )
    for n, (i, j) in enumerate(PLANES, start=2):
        ax = fig.add_subplot(2, 2, n)
        ax.scatter(
            a[:, i],
            a[:, j],
            s=3,
            alpha=0.3,
            color=STYLE["analytic"]["color"],
            label=STYLE["analytic"]["label"],
        )
        b = rpy_pinocchio
        ax.scatter(
            b[::5, i],
            b[::5, j],
            s=14,
            facecolors="none",
            edgecolors=STYLE["pinocchio"]["color"],
            linewidths=0.6,
            label=STYLE["pinocchio"]["label"] + " (every 5th point)",
        )
        shown = [extremes_pybullet[AXES[k]] for k in (i, j)]
        pts = np.vstack(shown)
        ax.plot(
            pts[:, i],
            pts[:, j],
            linestyle="none",
            marker="^",
            markersize=9,
            markerfacecolor="none",
            markeredgewidth=1.5,
            color=STYLE["pybullet"]["color"],
            label=STYLE["pybullet"]["label"] + " (at the extremes)",
        )
        if extremes_mujoco is not None:
            pts_m = np.vstack([extremes_mujoco[AXES[k]] for k in (i, j)])
            ax.plot(
                pts_m[:, i],
                pts_m[:, j],
                linestyle="none",
                marker="x",
                markersize=9,
                markeredgewidth=1.2,
                color=STYLE["mujoco"]["color"],
                label=STYLE["mujoco"]["label"] + " (at the extremes)",
            )
        ax.add_patch(
            plt.Rectangle(
                (lo[i], lo[j]),
                hi[i] - lo[i],
                hi[j] - lo[j],
                fill=False,
                **{**STYLE["paper"], "label": "paper Table 1 limits"},
            )
        )
        ax.set_xlabel(f"{AXES[i]} [deg]")
        ax.set_ylabel(f"{AXES[j]} [deg]")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
        if n == 2:
            ax.legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    return save(fig, path)


@dataclass(frozen=True)
class AdjustmentPath:
    """One test path of Fig. 7: its targets and what each source (``analytic``,
    ``pinocchio``, ``pybullet``) reached, as roll, pitch, yaw [deg]."""

    #: the path's name; ``roll-pitch``, ``pitch-yaw`` and ``yaw-roll`` are drawn in
    #: that plane, any other in roll-pitch
    name: str
    #: (N, 3) target orientations [deg]
    target_deg: Array
    #: source -> (N, 3) orientations reached [deg]
    reached_deg: Mapping[str, Array]
    #: source -> (N,) largest angle error per target [deg]
    error_deg: Mapping[str, Array]


def adjustment(paths: Sequence[AdjustmentPath], bound: float, path: Path) -> Figure:
    """Paper Fig. 7: each test path in its plane (targets and what each source reached),
    and the angle error per target on a log scale per source, against the paper's
    ``bound`` [deg]."""
    fig, axes = plt.subplots(
        len(paths), 2, figsize=(12, 3.4 * len(paths)), gridspec_kw={"width_ratios": [1, 1.6]}
    )
    planes = {"roll-pitch": (0, 1), "pitch-yaw": (1, 2), "yaw-roll": (2, 0), "random walk": (0, 1)}
    for row, run in zip(np.atleast_2d(axes), paths, strict=True):
        i, j = planes.get(run.name, (0, 1))
        target = run.target_deg
        ax = row[0]
        ax.plot(target[:, i], target[:, j], "-", color="0.6", linewidth=3, label="target", zorder=1)
        for source in [s for s in STYLE if s in run.reached_deg]:
            reached = run.reached_deg[source]
            st = STYLE[source]
            ax.plot(
                reached[:, i],
                reached[:, j],
                linestyle="none",
                marker=st["marker"],
                markersize=4,
                markerfacecolor="none",
                color=st["color"],
                label=st["label"],
            )
        ax.set_xlabel(f"{AXES[i]} [deg]")
        ax.set_ylabel(f"{AXES[j]} [deg]")
        ax.set_title(run.name)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        ax = row[1]
        k = np.arange(len(target))
        for source in [s for s in STYLE if s in run.error_deg]:
            st = STYLE[source]
            err = np.maximum(run.error_deg[source], LOG_FLOOR)
            ax.semilogy(
                k,
                err,
                marker=st["marker"],
                markersize=3,
                color=st["color"],
                label=st["label"],
                linewidth=0.8,
            )
        ax.axhline(bound, **{**STYLE["paper"], "label": f"paper: below {bound:g} deg"})
        ax.set_xlabel("target index")
        ax.set_ylabel("largest angle error [deg]")
        ax.set_ylim(LOG_FLOOR / 2, bound * 100)
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="upper right")
    fig.tight_layout()
    return save(fig, path)


def conditioning(rpy: Array, cond: dict[str, Array], path: Path) -> Figure:
    """Condition numbers over the coarse joint-space grid, on the roll-pitch projection."""
    fig, axes = plt.subplots(1, len(cond), figsize=(5 * len(cond), 4.2))
    deg = np.degrees(rpy)
    for ax, (name, values) in zip(axes, cond.items(), strict=True):
        order = np.argsort(values)
        sc = ax.scatter(deg[order, 0], deg[order, 1], c=values[order], s=6, cmap="viridis")
        fig.colorbar(sc, ax=ax, label=f"cond({name}) [-]")
        ax.set_title(f"{name}: worst {np.max(values):.2f} (analytic)")
        ax.set_xlabel("roll [deg]")
        ax.set_ylabel("pitch [deg]")
        ax.grid(alpha=0.3)
    fig.tight_layout()
    return save(fig, path)


def harness(errors: dict[str, float], tolerance: float, path: Path) -> Figure:
    """Relative mass-matrix disagreement per robot, log scale, with the tolerance."""
    fig, ax = plt.subplots(figsize=(8, 3.5))
    names = list(errors)
    values = [max(errors[n], LOG_FLOOR) for n in names]
    ax.barh(names, values, color=STYLE["pybullet"]["color"])
    ax.set_xscale("log")
    ax.axvline(tolerance, color="red", linestyle=":", label=f"tolerance {tolerance:g}")
    ax.set_xlabel("max |M_pinocchio - M_pybullet| / max |M_pinocchio|")
    ax.set_xlim(LOG_FLOOR, 1.0)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, which="both", axis="x")
    fig.tight_layout()
    return save(fig, path)


def appendix_a_error(
    rpy_deg: Array,
    errors: Array,
    blocks: tuple[str, ...],
    per_orientation: dict[str, dict[str, float]],
    causes: dict[str, float],
    path: Path,
) -> Figure:
    """Appendix A against Pinocchio on the reference design: the relative error of each
    leg block over the workspace (roll-pitch map), at the four test orientations, and
    the error each Appendix A assumption causes on its own (log scale)."""
    fig = plt.figure(figsize=(16, 9))
    grid = fig.add_gridspec(2, 6)
    for k, block in enumerate(blocks):
        ax = fig.add_subplot(grid[0, 2 * k : 2 * k + 2])
        sc = ax.scatter(rpy_deg[:, 0], rpy_deg[:, 1], c=100 * errors[:, k], s=12, cmap="magma")
        fig.colorbar(sc, ax=ax, label="relative error [%]")
        ax.set_title(f"{block}: Appendix A vs Pinocchio (workspace)")
        ax.set_xlabel("roll [deg]")
        ax.set_ylabel("pitch [deg]")
        ax.grid(alpha=0.3)
    ax = fig.add_subplot(grid[1, :3])
    names = list(per_orientation)
    x = np.arange(len(names))
    width = 0.8 / len(blocks)
    for k, block in enumerate(blocks):
        ax.bar(x + k * width, [100 * per_orientation[o][block] for o in names], width, label=block)
    ax.set_xticks(x + 0.4 - width / 2, names)
    ax.set_xlabel("test orientation (roll, pitch, yaw) [deg]")
    ax.set_ylabel("relative error [%]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3, axis="y")
    ax = fig.add_subplot(grid[1, 3:])
    ax.barh(list(causes), [max(v, LOG_FLOOR) for v in causes.values()], color="0.4")
    ax.set_xscale("log")
    ax.set_xlabel("largest relative block error with only this departure from Appendix A")
    ax.tick_params(axis="y", labelsize=8)
    ax.grid(alpha=0.3, axis="x", which="both")
    fig.tight_layout()
    return save(fig, path)
