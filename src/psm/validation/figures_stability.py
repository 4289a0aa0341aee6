"""Figures of the loop's stability: the loci (paper Fig. 10), the kicked time responses,
the stability map, the active transmissibility per case (paper Fig. 11) and the
unmodeled payload mode."""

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

from psm.validation.figures import LOG_FLOOR, STYLE, save

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]


@dataclass(frozen=True)
class LociPanel:
    """One case of Fig. 10 on ``freq_hz``, each source (``analytic``: Appendix A,
    ``exact``: the exact plant, ``pinocchio``: its linearization) a complex response of
    the open loop with the paper's controller and the loop delay [-]."""

    title: str
    #: (n,) frequencies [Hz]
    freq_hz: Array
    #: source -> (n,) the largest characteristic locus of the loop
    loci: Mapping[str, CArray]
    #: source -> (n,) the (1, 1) element of ``e^(-s tau) C K``
    element: Mapping[str, CArray]
    #: the element's gain crossovers (exact plant) [Hz]
    crossovers_hz: Sequence[float]
    #: the paper's crossovers to mark (the LSM's gain and phase crossovers) [Hz]
    paper_hz: Sequence[float] = ()


def stability_loci(panels: Sequence[LociPanel], path: Path) -> Figure:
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
        for responses, dash, suffix in ((p.element, "-", ": (1, 1)"), (p.loci, "--", ": locus")):
            for s, lam in responses.items():
                kw = {**styles[s], "linestyle": dash, "linewidth": widths[s],
                      "label": styles[s]["label"] + suffix}  # fmt: skip
                gain.semilogx(p.freq_hz, 20 * np.log10(np.abs(lam)), **kw)
                phase.semilogx(p.freq_hz, np.degrees(np.angle(lam)), **{**kw, "label": None})
                plane.plot(lam.real, lam.imag, **{**kw, "label": None})
        for fc in p.crossovers_hz:
            gain.axvline(fc, color="0.6", linewidth=0.7)
            phase.axvline(fc, color="0.6", linewidth=0.7)
        for k, fp in enumerate(p.paper_hz):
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
        gain.set_title(p.title, fontsize=8)
        gain.set_ylabel("gain [dB]")
        phase.set_ylabel("phase [deg]")
        phase.set_xlabel("frequency [Hz]")
        plane.set_xlabel("Re")
        plane.set_ylabel("Im")
        for ax in (gain, phase, plane):
            ax.grid(alpha=0.3, which="both")
        if p.paper_hz:
            gain.legend(fontsize=6)
    axes[0, 0].legend(fontsize=6)
    axes[2, 0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    return save(fig, path)


@dataclass(frozen=True)
class StabilityTimePanel:
    """One kicked run of the loop (a case beyond its delay margin) in each engine."""

    title: str
    #: engine -> (sample times [s], modulus of the applied fine forces [N]), each (N,)
    series: Mapping[str, tuple[Array, Array]]
    #: the growth rate of the linearization's rightmost root [1/s]
    rate_per_s: float


def stability_time(panels: Sequence[StabilityTimePanel], path: Path) -> Figure:
    """The engines' time responses of the loop after a kick: modulus of the applied fine
    forces on a log scale, with the rightmost root's growth rate as a line (anchored on
    the last engine's record)."""
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.8), squeeze=False)
    for ax, p in zip(axes[0], panels, strict=True):
        ref = None
        for e, (t, y) in p.series.items():
            kw = {k: v for k, v in STYLE[e].items() if k != "marker"}
            ax.semilogy(t, np.maximum(y, LOG_FLOOR), linewidth=0.6, **kw)
            ref = (t, y)
        if ref is not None:
            t, y = ref
            half = len(t) // 2
            anchor = float(np.max(y[half : half + max(1, len(t) // 20)]))
            ax.semilogy(t, anchor * np.exp(p.rate_per_s * (t - t[half])), "k--", linewidth=1.0,
                        label=f"rightmost root {p.rate_per_s:+.3f} 1/s")  # fmt: skip
            # the empty buffer at the start (zero force) is not drawn
            low = float(np.min(y[half:][y[half:] > 0], initial=LOG_FLOOR))
            ax.set_ylim(bottom=max(LOG_FLOOR, 1e-2 * low))
        ax.set_title(p.title, fontsize=9)
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel("|applied fine forces| [N]")
    fig.tight_layout()
    return save(fig, path)


@dataclass(frozen=True)
class MapCase:
    """One of the paper's four cases, marked on the stability map."""

    name: str
    #: the support module's bus mass [kg]
    bus_mass_kg: float
    #: the fine damping [N*s/m]
    c_f: float


@dataclass(frozen=True)
class MapSpot:
    """One PyBullet spot check on the map: where, and the two verdicts (``stable`` or
    ``unstable``)."""

    #: the support module's bus mass [kg]
    bus_mass_kg: float
    #: the fine damping [N*s/m]
    c_f: float
    #: the map's verdict at the spot's delay
    map_verdict: str
    #: PyBullet's verdict, read from its kicked run
    pybullet_verdict: str


def stability_map(
    mass: Array,
    dampings: Array,
    margin: Array,
    peak: Array,
    mobility: Array,
    delays: Sequence[float],
    cases: Sequence[MapCase],
    spots: Sequence[MapSpot],
    spot_delay: float | None,
    path: Path,
    grid_checked: Sequence[tuple[float, float, float | None]] = (),
) -> Figure:
    """The stability map: the delay margin over support-module bus mass x fine damping
    (every delay slice is a contour of it: stable below the contour's delay), the paper's
    four cases, PyBullet's spot checks (at ``spot_delay`` [s]) and the points checked
    through the grid sweep (``grid_checked``: bus mass [kg], damping [N*s/m], the
    margins' relative difference, None where of different kind or not computed) marked;
    and the largest
    loop gain against the mobile-base factor ``v`` for a few dampings. ``margin`` [s]
    (infinite: stable for any delay) and ``peak`` are (mass, damping) grids over ``mass``
    [kg] and ``dampings`` [N*s/m]; ``delays`` [s] are the slices drawn."""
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
        ax.plot(c.bus_mass_kg, c.c_f, "r*", markersize=12, markeredgecolor="white")
        ax.annotate(c.name, (c.bus_mass_kg, c.c_f), xytext=(6, 4),
                    textcoords="offset points", color="red", fontsize=8)  # fmt: skip
    if grid_checked:
        rel = [r for _, _, r in grid_checked if r is not None]
        worst = (f"margins within {max(rel):.1e} relative" if len(rel) == len(grid_checked)
                 else "some not computed or of another kind")  # fmt: skip
        ax.plot([g[0] for g in grid_checked], [g[1] for g in grid_checked], "s",
                markersize=13, markerfacecolor="none", markeredgecolor="black",
                markeredgewidth=1.2, label=f"through psm sweep --grid: {worst}")  # fmt: skip
        ax.legend(fontsize=7, loc="best", framealpha=0.6)
    for s in spots:
        agree = s.map_verdict == s.pybullet_verdict
        ax.plot(s.bus_mass_kg, s.c_f, "o" if s.map_verdict == "stable" else "X", markersize=8,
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
    return save(fig, path)


@dataclass(frozen=True)
class ActiveCurves:
    """One source's largest singular values of the transmissibility, rotation per base
    motion, (n,) [rad per m or rad], with the paper's controller."""

    passive: Array
    active_no_delay: Array
    #: with the loop delay
    active: Array


@dataclass(frozen=True)
class ActiveTransmissibilityPanel:
    """One case of Fig. 11 with the active curves, on ``freq_hz``."""

    title: str
    #: (n,) frequencies [Hz]
    freq_hz: Array
    #: source (``analytic``: Appendix A, ``exact``, ``pinocchio``) -> its curves
    curves: Mapping[str, ActiveCurves]


def stability_transmissibility(
    panels: Sequence[ActiveTransmissibilityPanel], delay: float, path: Path
) -> Figure:
    """Paper Fig. 11 with the active curves: the largest singular value of the passive
    transmissibility and of the active one (the paper's controller) with and without the
    loop ``delay`` [s], per support-module case, analytic (Appendix A), exact plant and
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
        for src, c in p.curves.items():
            kinds = (("passive", c.passive), ("active, no delay", c.active_no_delay),
                     ("active", c.active))  # fmt: skip
            for kind, sig in kinds:
                ax.loglog(p.freq_hz, np.maximum(sig, LOG_FLOOR), color=colours[src],
                          linestyle=lines[kind], linewidth=1.0,
                          label=f"{labels[src]}, {kind}"
                          + (f" ({delay * 1e3:.0f} ms)" if kind == "active" else ""))  # fmt: skip
        ax.set_title(p.title, fontsize=9)
        ax.set_xlabel("frequency [Hz]")
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("largest singular value, rotation per base motion")
    axes[0, 0].legend(fontsize=6)
    fig.tight_layout()
    return save(fig, path)


@dataclass(frozen=True)
class ModeCurves:
    """Pinocchio's closed loop with one payload, (n,) per frequency: the largest singular
    values of the passive and active transmissibility [rad per m or rad] and the
    attenuation active over passive [dB]."""

    passive: Array
    active: Array
    ratio_db: Array


def unmodeled_mode(
    freq: Array,
    rigid: ModeCurves,
    mode: ModeCurves,
    mode_hz: float,
    limit_db: float,
    path: Path,
) -> Figure:
    """The payload mode the analytic model leaves out, in Pinocchio's closed loop (the
    paper's controller, (0, 0, 0) deg), on ``freq`` [Hz]: largest singular value of the
    passive and active transmissibility, ``rigid`` payload and with the ``mode`` (at
    ``mode_hz`` [Hz]); below, their ratio in dB against the paper's ``limit_db``."""
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(8.0, 6.5), sharex=True)
    colours = {"rigid": STYLE["pinocchio"]["color"], "mode": "#9467bd"}
    for label, c in (("rigid", rigid), ("mode", mode)):
        name = "rigid payload" if label == "rigid" else "with the mirror mode"
        ax.semilogy(freq, c.passive, color=colours[label], label=f"passive, {name}")
        ax.semilogy(freq, c.active, color=colours[label], linestyle="--",
                    label=f"active, {name}")  # fmt: skip
        bx.plot(freq, c.ratio_db, color=colours[label], label=name)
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
    return save(fig, path)
