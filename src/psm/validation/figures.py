"""Figures of the validation report: paper, analytic, Pinocchio and PyBullet on shared axes.

Every function writes one PNG and returns the figure (never shows it). Colours and
markers are fixed per source across all figures (:data:`STYLE`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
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
}
AXES = ("roll", "pitch", "yaw")
PLANES = ((0, 1), (1, 2), (2, 0))
#: Smallest value drawn on a log axis (an error of exactly zero is drawn here).
LOG_FLOOR = 1e-17


def _save(fig: Figure, path: Path) -> Figure:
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
) -> Figure:
    """Workspace envelope [deg]: 3-D cloud and its three planar projections, with the
    Table 1 limits as a dashed box, Pinocchio's traversal and PyBullet at the extremes
    (``extremes_pybullet[axis]``: the (min, max) points of that angle, shape (2, 3))."""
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
    return _save(fig, path)


def adjustment(paths: Sequence[Mapping[str, Any]], bound: float, path: Path) -> Figure:
    """Paper Fig. 7: each test path in its plane (targets and what each source reached),
    and the angle error per target on a log scale per source. Each of ``paths`` holds
    ``name``, ``target_deg`` (N, 3), ``reached_deg`` and ``error_deg`` (source -> (N, 3)
    and (N,)) [deg]."""
    fig, axes = plt.subplots(
        len(paths), 2, figsize=(12, 3.4 * len(paths)), gridspec_kw={"width_ratios": [1, 1.6]}
    )
    planes = {"roll-pitch": (0, 1), "pitch-yaw": (1, 2), "yaw-roll": (2, 0), "random walk": (0, 1)}
    for row, run in zip(np.atleast_2d(axes), paths, strict=True):
        i, j = planes.get(run["name"], (0, 1))
        target = run["target_deg"]
        ax = row[0]
        ax.plot(target[:, i], target[:, j], "-", color="0.6", linewidth=3, label="target", zorder=1)
        for source in ("analytic", "pinocchio", "pybullet"):
            reached = run["reached_deg"][source]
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
        ax.set_title(run["name"])
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
        ax = row[1]
        k = np.arange(len(target))
        for source in ("analytic", "pinocchio", "pybullet"):
            st = STYLE[source]
            err = np.maximum(run["error_deg"][source], LOG_FLOOR)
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
    return _save(fig, path)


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
    return _save(fig, path)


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
    return _save(fig, path)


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
    return _save(fig, path)


def transmissibility(panels: Sequence[Mapping[str, Any]], coherence: float, path: Path) -> Figure:
    """Paper Fig. 8 (passive): singular values of G_P per test orientation. Each panel
    holds ``title``, ``freq`` [Hz] and (n, 3) singular values ``appendix_a``, ``exact``
    (analytic on exact matrices) and ``pinocchio`` (its linearization), and optionally
    PyBullet's identified points ``pybullet_freq``, ``pybullet`` where every output's
    coherence exceeds ``coherence``."""
    fig, axes = plt.subplots(2, 2, figsize=(13, 9), sharex=True)
    for ax, c in zip(axes.ravel(), panels, strict=True):
        for k in range(3):
            first = k == 0
            ax.semilogx(
                c["freq"],
                20 * np.log10(c["appendix_a"][:, k]),
                color="#1f77b4",
                linewidth=1.2,
                label="analytic, Appendix A" if first else None,
            )
            ax.semilogx(
                c["freq"],
                20 * np.log10(c["exact"][:, k]),
                color="#9467bd",
                linestyle="--",
                linewidth=1.0,
                label="analytic, exact matrices" if first else None,
            )
            ax.semilogx(
                c["freq"],
                20 * np.log10(c["pinocchio"][:, k]),
                color=STYLE["pinocchio"]["color"],
                linestyle=":",
                linewidth=1.6,
                label="Pinocchio linearization" if first else None,
            )
            if "pybullet" in c:
                ax.semilogx(
                    c["pybullet_freq"],
                    20 * np.log10(c["pybullet"][:, k]),
                    linestyle="none",
                    marker="^",
                    markersize=3,
                    color=STYLE["pybullet"]["color"],
                    label=f"PyBullet H1 (coherence > {coherence})" if first else None,
                )
        ax.axhline(0.0, xmax=0.2, **{**STYLE["paper"], "label": "paper: 0 dB at low frequency"})
        ax.set_title(c["title"], fontsize=10)
        ax.set_ylabel("[dB] (rad per m or rad)")
        ax.grid(alpha=0.3, which="both")
        ax.set_ylim(-40, 60)
    for ax in axes[-1]:
        ax.set_xlabel("frequency [Hz]")
    axes[0, 0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return _save(fig, path)


def plant(freq: Array, panels: Sequence[Mapping[str, Any]], path: Path) -> Figure:
    """The control plant: largest singular values of ``A(s)`` (platform rotation per
    fine force) and ``C(s)`` (base motion per fine force) per orientation, the analytic
    block elimination on exact matrices (lines), Pinocchio's linear model (markers),
    Appendix A (dotted) and the fixed-base approximation of Eq. 46 (dashed, A only)."""
    fig, axes = plt.subplots(2, len(panels), figsize=(4.2 * len(panels), 7.5), sharex=True)
    axes = np.atleast_2d(axes).reshape(2, len(panels))
    for col, panel in enumerate(panels):
        for row, block, unit in ((0, "A", "rad/N"), (1, "C", "m or rad per N")):
            ax, sv = axes[row, col], panel[block]
            ax.loglog(freq, sv["exact"], color=STYLE["analytic"]["color"], label="analytic, exact")
            ax.loglog(freq, sv["appendix_a"], ":", color="0.3", label="analytic, Appendix A")
            if "fixed_base" in sv:
                ax.loglog(freq, sv["fixed_base"], "--", color="#9467bd", label="Eq. 46 (Y = 0)")
            ax.loglog(
                freq[::20],
                sv["pinocchio"][::20],
                linestyle="none",
                marker="s",
                markersize=3,
                markerfacecolor="none",
                color=STYLE["pinocchio"]["color"],
                label="Pinocchio linear model",
            )
            ax.set_title(f"sigma_max({block}), {panel['title']}", fontsize=9)
            ax.set_ylabel(f"[{unit}]")
            ax.grid(alpha=0.3, which="both")
        axes[1, col].set_xlabel("frequency [Hz]")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def time_response(rows: Sequence[Mapping[str, Any]], path: Path) -> Figure:
    """Time histories of one seeded support-wrench run in each source, and the spectrum
    of their differences. Each row (one orientation) holds ``title``, ``t`` [s],
    ``window`` (a slice of samples to zoom on), ``relative`` and ``base`` (source -> (N,)
    histories of the first relative platform angle [rad] and the base x displacement
    [m]), and ``asd`` with ``freq`` [Hz] and amplitude spectral densities of the
    reference and of each difference [rad/sqrt(Hz)]."""
    colors = {"analytic": "0.2", **{k: STYLE[k]["color"] for k in ("pinocchio", "pybullet")}}
    labels = {
        "analytic": "linearization, exact discretization (reference)",
        "pinocchio": "Pinocchio simulator",
        "pybullet": "PyBullet",
    }
    fig, axes = plt.subplots(len(rows), 3, figsize=(16, 3.3 * len(rows)), squeeze=False)
    for ax_row, row in zip(axes, rows, strict=True):
        t, win = row["t"], row["window"]
        for source, y in row["relative"].items():
            ax_row[0].plot(t[win], y[win], color=colors[source], label=labels[source],
                           linewidth=2.4 if source == "analytic" else 1.0,
                           linestyle="-" if source != "pybullet" else "--")  # fmt: skip
        for source, y in row["base"].items():
            ax_row[1].plot(t, y, color=colors[source], label=labels[source],
                           linewidth=2.4 if source == "analytic" else 1.0,
                           linestyle="-" if source != "pybullet" else "--")  # fmt: skip
        ax_row[0].set_title(f"{row['title']}: platform angle 1 relative to the base", fontsize=9)
        ax_row[0].set_ylabel("[rad]")
        ax_row[1].set_title(f"{row['title']}: base displacement x", fontsize=9)
        ax_row[1].set_ylabel("[m]")
        asd = row["asd"]
        for name, (values, style) in asd["series"].items():
            ax_row[2].loglog(asd["freq"], values, label=name, **style)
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
    return _save(fig, path)


def transmissibility_cases(
    freq: Array, series: dict[str, tuple[Array, Array]], path: Path
) -> Figure:
    """Paper Fig. 11: largest singular value of the passive G_P for the support modules
    and damping cases, analytic on exact matrices (lines) and Pinocchio (markers)."""
    fig, ax = plt.subplots(figsize=(9, 5))
    colors = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd")
    for (name, (a, p)), color in zip(series.items(), colors, strict=False):
        ax.semilogx(
            freq,
            20 * np.log10(a),
            color=color,
            label=f"{name} (analytic, exact)",
            linestyle="--" if "LSM" in name else "-",
        )
        ax.semilogx(
            freq[::25],
            20 * np.log10(p[::25]),
            linestyle="none",
            marker="o",
            markersize=3,
            markerfacecolor="none",
            color=color,
            label=f"{name} (Pinocchio)",
        )
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("largest singular value of G_P [dB]")
    ax.set_title("passive transmissibility: OSM, LSM and the large-damping cases (0, 0, 0) deg")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def feedforward(
    panels: Sequence[Mapping[str, Any]],
    attenuation_limit: float,
    amplification_limit: float,
    band: tuple[float, float],
    path: Path,
) -> Figure:
    """Paper Fig. 8 with the controller: per orientation, the largest singular value of
    the passive and active transmissibility (top) and the attenuation active over
    passive (bottom) from the paper's model, the exact plant with the paper's controller,
    Pinocchio's closed loop, PyBullet's identification and the exact-gain controller,
    with the paper's -50 dB and +9 dB (100-700 Hz) marks."""
    fig, axes = plt.subplots(2, len(panels), figsize=(4.4 * len(panels), 8), sharex=True)
    axes = np.asarray(axes).reshape(2, len(panels))
    styles = {
        "analytic": {"color": STYLE["analytic"]["color"], "label": "analytic, Appendix A (paper)"},
        "exact": {"color": "#9467bd", "linestyle": "--", "label": "analytic, exact plant"},
        "pinocchio": {"color": STYLE["pinocchio"]["color"], "linestyle": ":", "linewidth": 2,
                      "label": "Pinocchio closed loop"},
        "exact gains": {"color": "0.4", "linewidth": 0.8, "label": "exact plant, exact gains"},
    }  # fmt: skip
    for col, p in enumerate(panels):
        top, low = axes[0, col], axes[1, col]
        top.loglog(p["freq"], p["passive"], color="k", linewidth=1.2, label="passive (exact)")
        for name, sv in p["active"].items():
            top.loglog(p["freq"], sv, **styles[name])
        for name, att in p["attenuation"].items():
            low.semilogx(p["freq"], att, **styles[name])
        if p.get("pybullet") is not None:
            low.semilogx(
                p["pybullet_freq"], p["pybullet"], linestyle="none", marker="^", markersize=3,
                color=STYLE["pybullet"]["color"], label="PyBullet H1 (coherent points)",
            )  # fmt: skip
        low.axhline(attenuation_limit, **{**STYLE["paper"], "label": "paper: deeper than -50 dB"})
        low.hlines(amplification_limit, *band, colors="k", linestyles="--",
                   label="paper: at most +9 dB, 100-700 Hz")  # fmt: skip
        top.set_title(f"transmissibility, {p['title']}", fontsize=9)
        top.set_ylabel("sigma_max [rad per m or rad]")
        low.set_ylabel("active / passive [dB]")
        low.set_xlabel("frequency [Hz]")
        low.set_ylim(-110, 20)
        for ax in (top, low):
            ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return _save(fig, path)


def table2(
    rows: Mapping[str, Mapping[str, Any]],
    predictions: Mapping[str, Mapping[str, tuple[Array, Array]]],
    path: Path,
) -> Figure:
    """Table 2: RMS of each platform angle, passive and active, per orientation: the
    paper, both engines and the Parseval prediction with its spread over the record."""
    fig, axes = plt.subplots(1, len(rows), figsize=(4.4 * len(rows), 4.2), squeeze=False)
    sources = (("paper", "black"), ("pinocchio", STYLE["pinocchio"]["color"]),
               ("pybullet", STYLE["pybullet"]["color"]))  # fmt: skip
    for ax, (orientation, row) in zip(axes[0], rows.items(), strict=True):
        x = np.arange(3)
        for k, (name, color) in enumerate(sources):
            for kind, marker in (("passive", "o"), ("active", "s")):
                ax.semilogy(x + 0.12 * (k - 1), row[name][kind], linestyle="none",
                            marker=marker, color=color, markerfacecolor="none" if
                            kind == "active" else color,
                            label=f"{name} {kind}")  # fmt: skip
        for kind in ("passive", "active"):
            rms, spread = predictions[kind][orientation]
            ax.errorbar(x + 0.3, rms, yerr=spread, fmt="_", color=STYLE["analytic"]["color"],
                        capsize=3, label=f"Parseval {kind} (+-1 sd)")  # fmt: skip
        ax.set_xticks(x, ["theta_p1", "theta_p2", "theta_p3"])
        ax.set_title(f"{orientation} deg", fontsize=9)
        ax.set_ylabel("RMS [rad]")
        ax.grid(alpha=0.3, which="both", axis="y")
    axes[0, 0].legend(fontsize=6, ncol=2)
    fig.tight_layout()
    return _save(fig, path)


def jitter(clouds: Mapping[str, Mapping[str, Any]], path: Path) -> Figure:
    """Paper Fig. 9: image-point scatter, passive (left of each pair) and active (right),
    each engine's cloud with its convex hull, per orientation [m]."""
    fig, axes = plt.subplots(len(clouds), 2, figsize=(9, 4.2 * len(clouds)), squeeze=False)
    for row, (orientation, engines) in zip(axes, clouds.items(), strict=True):
        for ax, kind in zip(row, ("passive", "active"), strict=True):
            for engine, data in engines.items():
                pts = data["points"][kind][::20]
                hull = data["hulls"][kind]
                color = STYLE[engine]["color"]
                ax.plot(pts[:, 0], pts[:, 1], ",", color=color, alpha=0.5)
                closed = np.vstack([hull, hull[:1]])
                ax.plot(closed[:, 0], closed[:, 1], color=color, linewidth=1,
                        linestyle="-" if engine == "pinocchio" else "--",
                        label=f"{STYLE[engine]['label']} hull")  # fmt: skip
            ax.set_title(f"{orientation} deg, {kind}", fontsize=9)
            ax.set_xlabel("image x [m]")
            ax.set_ylabel("image y [m]")
            ax.set_aspect("equal", adjustable="datalim")
            ax.ticklabel_format(style="sci", scilimits=(0, 0))
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def stability_loci(panels: Sequence[Mapping[str, Any]], path: Path) -> Figure:
    """Paper Fig. 10 two ways, per case: the (1, 1) element of the open-loop matrix
    ``e^(-s tau) C K`` (solid; what the paper plots) and the largest characteristic locus
    of the loop (dashed; what the generalized Nyquist test reads), with the paper's
    controller: gain [dB] and phase [deg] over frequency (analytic with Appendix A, exact
    plant, Pinocchio's linearization; the element's gain crossovers marked grey, the
    paper's LSM crossovers and phase crossover red) and the Nyquist plane near the two
    candidate critical points, +1 (the loop's) and -1 (the paper's reading)."""
    fig, axes = plt.subplots(3, len(panels), figsize=(4.2 * len(panels), 10), squeeze=False)
    styles = {
        "analytic": {"color": STYLE["analytic"]["color"], "label": "analytic (Appendix A)"},
        "exact": {"color": "#9467bd", "label": "analytic, exact plant"},
        "pinocchio": {"color": STYLE["pinocchio"]["color"], "label": "Pinocchio"},
    }  # fmt: skip
    widths = {"analytic": 2.2, "exact": 1.4, "pinocchio": 0.8}
    for j, p in enumerate(panels):
        gain, phase, plane = axes[0, j], axes[1, j], axes[2, j]
        for quantity, dash, suffix in (("element", "-", ": (1, 1)"), ("loci", "--", ": locus")):
            for s, lam in p.get(quantity, {}).items():
                kw = {**styles[s], "linestyle": dash, "linewidth": widths[s],
                      "label": styles[s]["label"] + suffix}  # fmt: skip
                gain.semilogx(p["freq"], 20 * np.log10(np.abs(lam)), **kw)
                phase.semilogx(p["freq"], np.degrees(np.angle(lam)), **{**kw, "label": None})
                plane.plot(lam.real, lam.imag, **{**kw, "label": None})
        for fc in p["crossovers"]:
            gain.axvline(fc, color="0.6", linewidth=0.7)
            phase.axvline(fc, color="0.6", linewidth=0.7)
        for k, fp in enumerate(p.get("paper_hz", ())):
            label = "paper: 0 dB, -180 deg" if k == 0 else None
            for ax in (gain, phase):
                ax.axvline(fp, color="tab:red", linewidth=0.8, linestyle=":", label=label)
                label = None
        gain.axhline(0.0, color="black", linewidth=0.8)
        for level in (0.0, 180.0, -180.0):
            phase.axhline(level, color="black", linewidth=0.6, linestyle=":")
        plane.plot([1.0], [0.0], "kx", markersize=9, label="+1 (the loop's critical point)")
        plane.plot([-1.0], [0.0], "k+", markersize=11, label="-1 (the paper's reading)")
        plane.add_patch(plt.Circle((0, 0), 1.0, fill=False, color="0.6", linewidth=0.7))
        plane.set_aspect("equal", adjustable="datalim")
        gain.set_title(p["title"], fontsize=8)
        gain.set_ylabel("gain [dB]")
        phase.set_ylabel("phase [deg]")
        phase.set_xlabel("frequency [Hz]")
        plane.set_xlabel("Re")
        plane.set_ylabel("Im")
        for ax in (gain, phase, plane):
            ax.grid(alpha=0.3, which="both")
        if p.get("paper_hz"):
            gain.legend(fontsize=6)
    axes[0, 0].legend(fontsize=6)
    axes[2, 0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return _save(fig, path)


def stability_time(panels: Sequence[Mapping[str, Any]], path: Path) -> Figure:
    """The engines' time responses of the loop after a kick: modulus of the applied fine
    forces on a log scale, with the rightmost root's growth rate as a line."""
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.8), squeeze=False)
    for ax, p in zip(axes[0], panels, strict=True):
        ref = None
        for e, (t, y) in p["series"].items():
            kw = {k: v for k, v in STYLE[e].items() if k != "marker"}
            ax.semilogy(t, np.maximum(y, LOG_FLOOR), linewidth=0.6, **kw)
            ref = (t, y)
        if ref is not None:
            t, y = ref
            half = len(t) // 2
            anchor = float(np.max(y[half : half + max(1, len(t) // 20)]))
            ax.semilogy(t, anchor * np.exp(p["rate"] * (t - t[half])), "k--", linewidth=1.0,
                        label=f"rightmost root {p['rate']:+.3f} 1/s")  # fmt: skip
            # the empty buffer at the start (zero force) is not drawn
            low = float(np.min(y[half:][y[half:] > 0], initial=LOG_FLOOR))
            ax.set_ylim(bottom=max(LOG_FLOOR, 1e-2 * low))
        ax.set_title(p["title"], fontsize=9)
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel("|applied fine forces| [N]")
    fig.tight_layout()
    return _save(fig, path)


def stability_map(
    mass: Array,
    dampings: Array,
    margin: Array,
    peak: Array,
    mobility: Array,
    delays: Sequence[float],
    cases: Sequence[Mapping[str, Any]],
    spots: Sequence[Mapping[str, Any]],
    spot_delay: float | None,
    path: Path,
) -> Figure:
    """The stability map: the delay margin over support-module bus mass x fine damping
    (every delay slice is a contour of it: stable below the contour's delay), the paper's
    four cases and PyBullet's spot checks marked; and the largest loop gain against the
    mobile-base factor ``v`` for a few dampings."""
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12.5, 5.0))
    finite = np.isfinite(margin)
    shown = np.where(finite, margin * 1e3, np.nan).T
    mesh = ax.pcolormesh(mass, dampings, shown, shading="nearest", cmap="viridis")
    ax.pcolormesh(mass, dampings, np.where(finite, np.nan, 1.0).T, shading="nearest",
                  cmap="Greys", vmin=0.0, vmax=5.0)  # fmt: skip
    fig.colorbar(mesh, ax=ax, label="delay margin [ms] (grey: stable for any delay)")
    lo = float(np.nanmin(shown)) if finite.any() else np.inf
    levels = [t * 1e3 for t in delays if lo < t * 1e3]
    if levels:
        # an infinite margin drawn as 1 s: each slice's contour closes against it
        field = np.where(finite, np.minimum(margin, 1.0), 1.0).T * 1e3
        cs = ax.contour(mass, dampings, field, levels=levels, linewidths=1.6, cmap="autumn")
        ax.clabel(cs, fmt=lambda v: f"{v:.0f} ms", fontsize=8)
        for level, colour in zip(cs.levels, cs.get_edgecolor(), strict=False):
            ax.plot([], [], color=colour, linewidth=1.6, label=f"boundary at {level:.0f} ms")
        ax.legend(fontsize=7, loc="center right")
    missing = [f"{t * 1e3:.0f}" for t in delays if t * 1e3 <= lo]
    for c in cases:
        ax.plot(c["mass"], c["c_f"], "r*", markersize=12, markeredgecolor="white")
        ax.annotate(c["name"], (c["mass"], c["c_f"]), xytext=(6, 4),
                    textcoords="offset points", color="red", fontsize=8)  # fmt: skip
    for s in spots:
        agree = s["map"] == s["pybullet"]
        ax.plot(s["mass"], s["c_f"], "o" if s["map"] == "stable" else "X", markersize=8,
                markerfacecolor=STYLE["pybullet"]["color"] if agree else "red",
                markeredgecolor="white")  # fmt: skip
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("support-module bus mass [kg]")
    ax.set_ylabel("fine damping c_f [N*s/m]")
    title = "delay margin of the loop (the paper's controller); contours: delay slices"
    if missing:
        title += f"\nstable everywhere at {', '.join(missing)} ms (no contour)"
    if spot_delay is not None:
        title += (f"\nPyBullet at {spot_delay * 1e3:.0f} ms: o stable, X unstable by the "
                  "map; green: PyBullet agrees, red: not")  # fmt: skip
    ax.set_title(title, fontsize=9)
    for j in np.unique(np.linspace(0, dampings.size - 1, 5).round().astype(int)):
        bx.loglog(mobility, peak[:, j], marker=".", label=f"c_f = {dampings[j]:.0f} N*s/m")
    bx.axhline(1.0, color="black", linewidth=0.8)
    bx.axvline(1.0, color="black", linewidth=0.8, linestyle=":")
    bx.set_xlabel("mobile-base factor v = sup sigma(U22^-1 U21) (Eq. 41)")
    bx.set_ylabel("largest loop gain (no delay)")
    bx.set_title("loop gain above one: a finite delay margin", fontsize=9)
    bx.grid(alpha=0.3, which="both")
    bx.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def stability_transmissibility(
    panels: Sequence[Mapping[str, Any]], delay: float, path: Path
) -> Figure:
    """Paper Fig. 11 with the active curves: the largest singular value of the passive
    transmissibility and of the active one (the paper's controller) with and without the
    loop delay, per support-module case, analytic (Appendix A), exact plant and
    Pinocchio on the same axes."""
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 4.2), squeeze=False,
                             sharey=True)  # fmt: skip
    colours = {
        "analytic": STYLE["analytic"]["color"],
        "exact": "#9467bd",
        "pinocchio": STYLE["pinocchio"]["color"],
    }
    labels = {"analytic": "Appendix A", "exact": "exact plant", "pinocchio": "Pinocchio"}
    lines = {"passive": "-", "active, no delay": ":", "active": "--"}
    for ax, p in zip(axes[0], panels, strict=True):
        for src, curves in p["curves"].items():
            for kind, sig in curves.items():
                ax.loglog(p["freq"], np.maximum(sig, LOG_FLOOR), color=colours[src],
                          linestyle=lines[kind], linewidth=1.0,
                          label=f"{labels[src]}, {kind}"
                          + (f" ({delay * 1e3:.0f} ms)" if kind == "active" else ""))  # fmt: skip
        ax.set_title(p["title"], fontsize=9)
        ax.set_xlabel("frequency [Hz]")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("largest singular value, rotation per base motion")
    axes[0, 0].legend(fontsize=6)
    fig.tight_layout()
    return _save(fig, path)


def unmodeled_mode(
    freq: Array,
    curves: Mapping[str, Mapping[str, Array]],
    mode_hz: float,
    limit_db: float,
    path: Path,
) -> Figure:
    """The payload mode the analytic model leaves out, in Pinocchio's closed loop (the
    paper's controller, (0, 0, 0) deg): largest singular value of the passive and active
    transmissibility, rigid payload and with the mode; below, their ratio in dB against
    the paper's limit."""
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(8.0, 6.5), sharex=True)
    colours = {"rigid": STYLE["pinocchio"]["color"], "mode": "#9467bd"}
    for label, c in curves.items():
        name = "rigid payload" if label == "rigid" else "with the mirror mode"
        ax.semilogy(freq, c["passive"], color=colours[label], label=f"passive, {name}")
        ax.semilogy(freq, c["active"], color=colours[label], linestyle="--",
                    label=f"active, {name}")  # fmt: skip
        bx.plot(freq, c["ratio_db"], color=colours[label], label=name)
    for a in (ax, bx):
        a.axvline(mode_hz, color="0.5", linewidth=0.8, linestyle=":")
        a.grid(alpha=0.3, which="both")
    bx.axhline(limit_db, color="black", linestyle="--", label=f"paper: at most {limit_db:g} dB")
    ax.set_ylabel("largest singular value (Pinocchio)")
    ax.set_title(f"secondary-mirror mode at {mode_hz:.1f} Hz (dotted), paper's controller",
                 fontsize=9)  # fmt: skip
    bx.set_ylabel("active over passive [dB]")
    bx.set_xlabel("frequency [Hz]")
    ax.legend(fontsize=7)
    bx.legend(fontsize=7)
    fig.tight_layout()
    return _save(fig, path)
