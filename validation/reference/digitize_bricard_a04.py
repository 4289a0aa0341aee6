"""Digitize the published reference P3 trajectory of IFToMM benchmark A04 (Bricard's
mechanism) from a plot, into ``src/psm/bricard_a04_p3.csv``.

The benchmark's reference solution (M. Gonzalez et al., Multibody System Dynamics 16,
2006; ``lim.ii.udc.es/mbsbenchmark``) is not in any library psm can reach as numbers. It is
published as the black "Reference" curves of ``help/images/A04_kinematics.png`` in
RehabEngGroup/MBSbenchmarksInOpenSim (commit c76fa61, file dated 2015-07-15; GPL, so the
image, blob 8467c346a28d1effbd784fa35fe2d91a08f8270d, is not shipped with psm, which is
BSD-3-Clause: only the values measured on it are). Fetch that repository and run::

    python validation/reference/digitize_bricard_a04.py help/images/A04_kinematics.png [OUT.csv]

(``OUT.csv`` defaults to the shipped ``src/psm/bricard_a04_p3.csv``).

How the numbers are read (nothing of psm's own results is used):

- the axes from the image's tick marks, one pixel wide: ``t = 0, 2, ..., 10 s`` at
  columns 100, 224, ..., 720 (62 px/s; 0 and 10 s on the frame) and ``0.5, -0.5 m`` at
  rows 181 and 419 (238 px/m; the plot's limits are a little wider than +-1 m, so the
  frame's rows 60 and 540 are not +-1 m, and the ticks at 0 and +-1 m sit under curves);
- the half-pixel convention: matplotlib snaps the one-pixel tick marks to whole pixels,
  but draws the anti-aliased curves where they are, so a curve's pixel index ``k`` is at
  ``k + 0.5`` in the ticks' pixel coordinate. Measured on features of the plot that do not
  depend on psm: the motion starts at rest at z = 0, a turning point it returns to every
  half period, and the fitted apexes of the black z curve near 2.5, 5 and 7.5 s are at
  rows 299.54-299.55 (not 300); the z extrema repeat every 154.74 px, which puts t = 0
  at column 99.52 (not 100). Without the shift every value would read 0.0021 m high and
  every time 0.008 s early;
- "black" pixels: all three channels below 80 of 255 (the coloured curves under the
  reference are lighter in at least one channel); the plot frame (3 px on each side) and
  the legend box are left out;
- in every 4th column (0.065 s apart), each vertical run of black pixels gives one
  point at its centre row;
- the component of a run is named by the colour of the thick OpenSim curve drawn under
  it (the legend's colours, within 30 of 255 per channel, looked for 4 px above and
  below the run); a run bordered by no colour or by two (curves crossing) is left out.

The rows are ``t [s], component (x, y or z), value [m]``; the CSV's header states the
plot's scale (one pixel in s and m); the reading resolution in pixels is derived in
``validation/gates.toml`` (``harness.bricard``'s ``reference`` part).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from matplotlib import image

X_TICKS = (np.array([100, 224, 348, 472, 596, 720]), np.array([0.0, 2, 4, 6, 8, 10]))
Y_TICKS = (np.array([181, 419]), np.array([0.5, -0.5]))
FRAME = (100, 720, 60, 540)  # left, right, top, bottom pixel of the axes' frame
MARGIN = 3  # pixels next to the frame left out (a curve there merges with it)
LEGEND = (474, 712, 68, 194)  # left, right, top, bottom of the legend box
DARK = 80
#: The colours of the OpenSim curves drawn under the reference (the legend's), which
#: name the component a black run belongs to.
COLOURS = {"x": (102, 204, 255), "y": (255, 153, 102), "z": (51, 255, 153)}
COLOUR_TOLERANCE = 30
#: How far above and below a black run its colour is looked for [px].
REACH = 4
KEEP_EVERY = 4
OUT = Path(__file__).resolve().parents[2] / "src" / "psm" / "bricard_a04_p3.csv"


def axis(ticks: tuple[np.ndarray, np.ndarray]) -> tuple[float, float]:
    """``value = a + b * pixel`` fitted to the tick marks."""
    b, a = np.polyfit(ticks[0].astype(float), ticks[1], 1)
    return float(a), float(b)


def runs(on: np.ndarray) -> list[tuple[int, int]]:
    """``(first, last)`` rows of each run of True in a column."""
    edges = np.flatnonzero(np.diff(np.concatenate(([0], on.astype(int), [0]))))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def label(rgb: np.ndarray, col: int, first: int, last: int) -> str | None:
    """The one component whose colour borders the run, or None (none or several)."""
    near = np.concatenate((rgb[first - REACH : first, col], rgb[last + 1 : last + 1 + REACH, col]))
    found = [
        k for k, c in COLOURS.items()
        if np.any(np.all(np.abs(near - np.array(c)) <= COLOUR_TOLERANCE, axis=1))
    ]  # fmt: skip
    return found[0] if len(found) == 1 else None


def trace(path: Path) -> list[tuple[float, str, float]]:
    """The labelled points (module docstring): ``(t [s], component, value [m])``."""
    rgb = (image.imread(path)[..., :3] * 255).astype(int)
    dark = rgb.max(axis=2) < DARK
    ta, tb = axis(X_TICKS)
    va, vb = axis(Y_TICKS)
    left, right, top, bottom = FRAME
    out: list[tuple[float, str, float]] = []
    for col in range(left + MARGIN + 1, right - MARGIN, KEEP_EVERY):
        in_legend = LEGEND[0] <= col <= LEGEND[1]
        for first, last in runs(dark[:, col]):
            if first <= top + MARGIN or last >= bottom - MARGIN:
                continue
            if in_legend and LEGEND[2] - REACH <= last and first <= LEGEND[3] + REACH:
                continue
            k = label(rgb, col, first, last)
            if k is not None:
                # the half-pixel convention (module docstring)
                out.append((ta + tb * (col + 0.5), k, va + vb * (0.5 * (first + last) + 0.5)))
    return out


def main(argv: list[str]) -> None:
    rows = trace(Path(argv[1]))
    out = Path(argv[2]) if len(argv) > 2 else OUT
    tb = axis(X_TICKS)[1]
    vb = axis(Y_TICKS)[1]
    lines = [
        "# IFToMM A04 (Bricard's mechanism): reference P3 trajectory, digitized",
        "# reference solution of the IFToMM benchmark (M. Gonzalez, D. Dopico, U. Lugris,",
        "# J. Cuadrado, Multibody System Dynamics 16(2) 179-190, 2006), as drawn in",
        "# RehabEngGroup/MBSbenchmarksInOpenSim c76fa61, help/images/A04_kinematics.png",
        "# (blob 8467c346; GPL-3.0: the image is not redistributed, only values measured on",
        "# it); the black 'Reference' curves; method: validation/reference/digitize_bricard_a04.py",
        f"# scale: {abs(1 / tb):.4f} px/s, {abs(1 / vb):.4f} px/m (one pixel: "
        f"{abs(tb):.5f} s, {abs(vb):.5f} m)",
        "t_s,component,value_m",
    ]
    lines += [f"{t:.4f},{k},{v:.5f}" for t, k, v in sorted(rows, key=lambda r: (r[1], r[0]))]
    out.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"{len(rows)} points -> {out}")


if __name__ == "__main__":
    main(sys.argv)
