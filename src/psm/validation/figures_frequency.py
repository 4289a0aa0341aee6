"""Frequency-domain figures of the validation report: the passive transmissibility
(paper Fig. 8 and 11), the control plant and the feedforward's attenuation."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from numpy.typing import NDArray

from psm.validation.figures import STYLE, save

Array = NDArray[np.float64]


@dataclass(frozen=True)
class TransmissibilityPanel:
    """One orientation of Fig. 8: the singular values of the passive transmissibility
    G_P, platform rotation per base motion [rad per m or rad], (n, 3) on ``freq_hz``."""

    title: str
    #: (n,) frequencies [Hz]
    freq_hz: Array
    #: analytic with the Appendix A matrices
    appendix_a: Array
    #: analytic on the exact matrices
    exact: Array
    #: Pinocchio's linearization
    pinocchio: Array
    #: PyBullet's identified points (its own grid [Hz], (m, 3) singular values), where
    #: every output's coherence is high enough; None where PyBullet does not run
    pybullet_freq_hz: Array | None = None
    pybullet: Array | None = None
    #: MuJoCo's identified points (as PyBullet's) and its linearization (mjd_transitionFD)
    #: on its grid [Hz], (k, 3); None where MuJoCo does not run
    mujoco_freq_hz: Array | None = None
    mujoco: Array | None = None
    mujoco_lin_freq_hz: Array | None = None
    mujoco_linearization: Array | None = None


def transmissibility(
    panels: Sequence[TransmissibilityPanel], coherence: float, path: Path
) -> Figure:
    """Paper Fig. 8 (passive): singular values of G_P per test orientation, PyBullet's
    points labelled with the ``coherence`` they exceed."""
    fig, axes = plt.subplots(2, 2, figsize=(13, 9), sharex=True)
    for ax, c in zip(axes.ravel(), panels, strict=True):
        for k in range(3):
            first = k == 0
            ax.semilogx(
                c.freq_hz,
                20 * np.log10(c.appendix_a[:, k]),
                color="#1f77b4",
                linewidth=1.2,
                label="analytic, Appendix A" if first else None,
            )
            ax.semilogx(
                c.freq_hz,
                20 * np.log10(c.exact[:, k]),
                color="#9467bd",
                linestyle="--",
                linewidth=1.0,
                label="analytic, exact matrices" if first else None,
            )
            ax.semilogx(
                c.freq_hz,
                20 * np.log10(c.pinocchio[:, k]),
                color=STYLE["pinocchio"]["color"],
                linestyle=":",
                linewidth=1.6,
                label="Pinocchio linearization" if first else None,
            )
            if c.pybullet is not None and c.pybullet_freq_hz is not None:
                ax.semilogx(
                    c.pybullet_freq_hz,
                    20 * np.log10(c.pybullet[:, k]),
                    linestyle="none",
                    marker="^",
                    markersize=3,
                    color=STYLE["pybullet"]["color"],
                    label=f"PyBullet H1 (coherence > {coherence})" if first else None,
                )
            _mujoco_lines(ax, c, k, coherence)
        ax.axhline(0.0, xmax=0.2, **{**STYLE["paper"], "label": "paper: 0 dB at low frequency"})
        ax.set_title(c.title, fontsize=10)
        ax.set_ylabel("[dB] (rad per m or rad)")
        ax.grid(alpha=0.3, which="both")
        ax.set_ylim(-40, 60)
    for ax in axes[-1]:
        ax.set_xlabel("frequency [Hz]")
    axes[0, 0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return save(fig, path)


def _mujoco_lines(ax: Axes, c: TransmissibilityPanel, k: int, coherence: float) -> None:
    """MuJoCo's singular value ``k`` in a transmissibility panel: its identified points
    and its linearization, where it ran."""
    first, color = k == 0, STYLE["mujoco"]["color"]
    if c.mujoco is not None and c.mujoco_freq_hz is not None:
        ax.semilogx(c.mujoco_freq_hz, 20 * np.log10(c.mujoco[:, k]), linestyle="none",
                    marker="x", markersize=3, color=color,
                    label=f"MuJoCo H1 (coherence > {coherence})" if first else None)  # fmt: skip
    if c.mujoco_linearization is not None and c.mujoco_lin_freq_hz is not None:
        ax.semilogx(c.mujoco_lin_freq_hz, 20 * np.log10(c.mujoco_linearization[:, k]),
                    color=color, linestyle="-.", linewidth=0.9,
                    label="MuJoCo linearization (mjd_transitionFD)" if first else None)  # fmt: skip


@dataclass(frozen=True)
class PlantCurves:
    """Largest singular value of one block of the control plant per frequency, (n,)
    [rad/N for A, m or rad per N for C]."""

    #: analytic block elimination on the exact matrices
    exact: Array
    #: analytic with the Appendix A matrices
    appendix_a: Array
    #: Pinocchio's linear model
    pinocchio: Array
    #: the fixed-base approximation of Eq. 46 (A only)
    fixed_base: Array | None = None


@dataclass(frozen=True)
class PlantPanel:
    """One orientation of the plant figure: ``A(s)`` (platform rotation per fine force)
    and ``C(s)`` (base motion per fine force)."""

    title: str
    a: PlantCurves
    c: PlantCurves


def plant(freq: Array, panels: Sequence[PlantPanel], path: Path) -> Figure:
    """The control plant: largest singular values of ``A(s)`` (platform rotation per
    fine force) and ``C(s)`` (base motion per fine force) per orientation on ``freq``
    [Hz], the analytic block elimination on exact matrices (lines), Pinocchio's linear
    model (markers), Appendix A (dotted) and the fixed-base approximation of Eq. 46
    (dashed, A only)."""
    fig, axes = plt.subplots(2, len(panels), figsize=(4.2 * len(panels), 7.5), sharex=True)
    axes = np.atleast_2d(axes).reshape(2, len(panels))
    for col, panel in enumerate(panels):
        blocks = ((0, "A", panel.a, "rad/N"), (1, "C", panel.c, "m or rad per N"))
        for row, block, sv, unit in blocks:
            ax = axes[row, col]
            ax.loglog(freq, sv.exact, color=STYLE["analytic"]["color"], label="analytic, exact")
            ax.loglog(freq, sv.appendix_a, ":", color="0.3", label="analytic, Appendix A")
            if sv.fixed_base is not None:
                ax.loglog(freq, sv.fixed_base, "--", color="#9467bd", label="Eq. 46 (Y = 0)")
            ax.loglog(
                freq[::20],
                sv.pinocchio[::20],
                linestyle="none",
                marker="s",
                markersize=3,
                markerfacecolor="none",
                color=STYLE["pinocchio"]["color"],
                label="Pinocchio linear model",
            )
            ax.set_title(f"sigma_max({block}), {panel.title}", fontsize=9)
            ax.set_ylabel(f"[{unit}]")
            ax.grid(alpha=0.3, which="both")
        axes[1, col].set_xlabel("frequency [Hz]")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    return save(fig, path)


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
    return save(fig, path)


@dataclass(frozen=True)
class FeedforwardPanel:
    """One orientation of Fig. 8 with the controller, on ``freq_hz``. The sources are
    ``analytic`` (the paper's model, Appendix A), ``exact`` (the exact plant with the
    paper's controller), ``pinocchio`` (its closed loop) and ``exact gains``."""

    title: str
    #: (n,) frequencies [Hz]
    freq_hz: Array
    #: sigma_max of the passive transmissibility, exact plant [rad per m or rad]
    passive: Array
    #: source -> sigma_max of the active transmissibility [rad per m or rad]
    active: Mapping[str, Array]
    #: source -> attenuation, sigma_max(active) / sigma_max(passive) [dB]
    attenuation_db: Mapping[str, Array]
    #: PyBullet's identified attenuation [dB] at its coherent points (its own grid [Hz]);
    #: None where PyBullet does not run
    pybullet_freq_hz: Array | None = None
    pybullet_db: Array | None = None


def feedforward(
    panels: Sequence[FeedforwardPanel],
    attenuation_limit: float,
    amplification_limit: float,
    band: tuple[float, float],
    path: Path,
) -> Figure:
    """Paper Fig. 8 with the controller: per orientation, the largest singular value of
    the passive and active transmissibility (top) and the attenuation active over
    passive (bottom) from the paper's model, the exact plant with the paper's controller,
    Pinocchio's closed loop, PyBullet's identification and the exact-gain controller,
    with the paper's -50 dB (``attenuation_limit``) and +9 dB in 100-700 Hz
    (``amplification_limit`` over ``band``) marks [dB, Hz]."""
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
        top.loglog(p.freq_hz, p.passive, color="k", linewidth=1.2, label="passive (exact)")
        for name, sv in p.active.items():
            top.loglog(p.freq_hz, sv, **styles[name])
        for name, att in p.attenuation_db.items():
            low.semilogx(p.freq_hz, att, **styles[name])
        if p.pybullet_db is not None and p.pybullet_freq_hz is not None:
            low.semilogx(
                p.pybullet_freq_hz, p.pybullet_db, linestyle="none", marker="^", markersize=3,
                color=STYLE["pybullet"]["color"], label="PyBullet H1 (coherent points)",
            )  # fmt: skip
        low.axhline(attenuation_limit, **{**STYLE["paper"], "label": "paper: deeper than -50 dB"})
        low.hlines(amplification_limit, *band, colors="k", linestyles="--",
                   label="paper: at most +9 dB, 100-700 Hz")  # fmt: skip
        top.set_title(f"transmissibility, {p.title}", fontsize=9)
        top.set_ylabel("sigma_max [rad per m or rad]")
        low.set_ylabel("active / passive [dB]")
        low.set_xlabel("frequency [Hz]")
        low.set_ylim(-110, 20)
        for ax in (top, low):
            ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=7)
    axes[1, 0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return save(fig, path)
