"""Timing of the transmissibility sweep: ``G_P`` (Eq. 38) on 2000 frequencies at the four
test orientations, against in the same run

- the practical floor: one batched ``numpy.linalg.solve`` of the same sizes (2000 systems
  3x3 with 6 right-hand sides), with the matrices already built;
- the active transmissibility with the paper's controller (Eq. 47-49 and 55: ``G_P``,
  ``A``, ``C``, ``K_we``) on the same grid, against its floor: the batched solves it
  needs (``U11`` against ``U12``, ``U22`` against ``U21``, one 3x3 inverse) with the
  matrices already built;
- the frequency response of the equivalent state-space model in python-control
  (``pip install -e ".[bench]"``; skipped if it is not installed), checked first to agree
  with Eq. 38 to round-off.

Run: ``python benchmarks/bench_transmissibility.py``. Prints a Markdown table (median of
repeated runs). Speed is reported, never asserted.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from _common import median_time, print_table
from psm.control import feedforward as ff
from psm.design import reference_design
from psm.model import transmissibility as tr
from psm.model.dynamics import LinearModel, appendix_a_model
from psm.paper import TEST_ORIENTATIONS_DEG


def state_space(m: LinearModel) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A realization of Eq. 38 with input q_b and output theta_p: with
    ``W = M_ef^-1 M_efb`` and ``z = d_f + W q_b``, ``x = (z, z' - M^-1 C W q_b)``:
    ``A = [[0, E], [-M^-1 K, -M^-1 C]]``, ``B = [M^-1 C W; M^-1 (K W - C M^-1 C W)]``,
    ``C = [J_theta_f, 0]``, ``D = A_ft``."""
    mass, damp, stiff = m.m_ef, m.c_f, m.k_f
    w = np.linalg.solve(mass, m.m_efb)
    mi = np.linalg.inv(mass)
    a = np.block([[np.zeros((3, 3)), np.eye(3)], [-mi @ stiff, -mi @ damp]])
    b = np.vstack([mi @ damp @ w, mi @ (stiff @ w - damp @ mi @ damp @ w)])
    c = np.hstack([m.j_theta_f, np.zeros((3, 3))])
    return a, b, c, tr.feedthrough(m)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args(argv)
    design = reference_design()
    models = [appendix_a_model(design, np.radians(o)).linear for o in TEST_ORIENTATIONS_DEG]
    f = np.logspace(-1, 3, 2000)

    t_ours = median_time(lambda: [tr.g_p(m, f) for m in models], args.repeats)
    blocks = [tr.blocks(m, f) for m in models]
    t_floor = median_time(lambda: [np.linalg.solve(b.u11, b.u12) for b in blocks], args.repeats)
    rows = [
        ("G_P, Eq. 38, 4 orientations x 2000 frequencies", f"{t_ours * 1e3:.2f} ms"),
        ("floor: batched numpy.linalg.solve, same sizes", f"{t_floor * 1e3:.2f} ms"),
        ("ratio to the floor", f"{t_ours / t_floor:.2f}"),
    ]
    g = [ff.gains(m, "Appendix A") for m in models]
    filters = ff.Filters.from_control(design.control)

    def active() -> list[np.ndarray]:
        return [
            ff.active_transmissibility(m, ff.k_we(gm, filters, f), f)
            for m, gm in zip(models, g, strict=True)
        ]

    def active_floor() -> None:
        for b in blocks:
            np.linalg.solve(b.u11, b.u12)
            y = np.linalg.solve(b.u22, b.u21)
            np.linalg.inv(b.u11 - b.u12 @ y)

    t_active = median_time(active, args.repeats)
    t_active_floor = median_time(active_floor, args.repeats)
    rows += [
        ("active transmissibility, paper's controller, same grid", f"{t_active * 1e3:.2f} ms"),
        ("floor: its batched solves and inverse, same sizes", f"{t_active_floor * 1e3:.2f} ms"),
        ("ratio to the floor", f"{t_active / t_active_floor:.2f}"),
    ]
    try:
        import control
    except ImportError:
        rows.append(("python-control state-space response", "not installed"))
    else:
        systems = [control.ss(*state_space(m)) for m in models]
        for m, sys_ in zip(models, systems, strict=True):  # same answer first
            resp = np.moveaxis(sys_(2j * np.pi * f), -1, 0)
            ref = tr.g_p(m, f)
            err = np.max(np.abs(resp - ref)) / np.max(np.abs(ref))
            if err > 1e-9:
                raise SystemExit(f"state-space realization disagrees with Eq. 38: {err:.1e}")
        t_ctl = median_time(lambda: [s(2j * np.pi * f) for s in systems], max(3, args.repeats // 4))
        rows.append(
            (
                f"python-control {control.__version__} state-space response, same grid",
                f"{t_ctl * 1e3:.2f} ms ({t_ctl / t_ours:.1f}x ours)",
            )
        )
    print_table(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
