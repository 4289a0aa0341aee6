"""Timing of the stability map (``psm.model.stability_map.stability_map``): the paper's controller
on the exact-structure loop over bus masses x fine dampings, against in the same run

- its floor: the batched linear algebra the map cannot avoid for the same grid, with the
  blocks already built: ``Y = U22^-1 U21`` once per mass, and per damping the 3 x 3
  inverse of ``U11 - U12 Y`` and the eigenvalues of the loop (the crossings' refinement,
  the windings and ``v``'s peaks are what the map adds);
- the per-point path: the loci of one point on the same frequency grid through
  ``loop_fn`` (what the map would cost point by point).

Run: ``python benchmarks/bench_stability.py [--masses 40 --dampings 40]``. Prints a
Markdown table (median of repeated runs). Speed is reported, never asserted.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

import numpy as np

from _common import median_time, print_table
from psm.control import feedforward as ff
from psm.design import reference_design
from psm.model import stability as st
from psm.model import stability_map as smap
from psm.model import transmissibility as tr
from psm.model.dynamics import appendix_a_model
from psm.model.inertia import part_inertia
from psm.model.rotations import rotation_base_from_platform


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--masses", type=int, default=40)
    parser.add_argument("--dampings", type=int, default=40)
    parser.add_argument("--frequencies", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args(argv)
    d = reference_design()
    model = appendix_a_model(d, np.zeros(3)).linear
    sm = d.support_module
    to_b = rotation_base_from_platform(sm.mount_rpy).T
    body = part_inertia(sm.body, to_b @ (np.zeros(3) - sm.mount_position), to_b)
    filt = ff.Filters.from_control(d.control)
    light = d.support_module_light.body.mass / sm.body.mass
    fac = np.geomspace(light / 1.25, 2.0, args.masses)
    cs = np.geomspace(d.actuators.c_f, d.actuators.c_f_large, args.dampings)
    f = np.geomspace(1e-2, 1e4, args.frequencies)

    def gains(c: float) -> ff.Gains:
        return ff.gains(model.with_damping(c), "Appendix A")

    g_all = {float(c): gains(float(c)) for c in cs}

    def run_map() -> smap.StabilityMap:
        return smap.stability_map(model, body, fac, cs, g_all.__getitem__, filt, f)

    s = tr.laplace(f)
    base = tr.blocks_at(model, s)
    u22 = base.u22[None] + (fac - 1.0)[:, None, None, None] * (s**2 * body)[None]
    u21 = np.broadcast_to(base.u21, (fac.size, *base.u21.shape))
    k = {c: ff.k_we_at(g, filt, s) for c, g in g_all.items()}
    fine = {c: tr.fine_blocks_at(replace(model, c_f=c * np.eye(3)), s) for c in g_all}

    def floor() -> None:
        y = np.linalg.solve(u22, u21)
        for c in g_all:
            u11, u12 = fine[c]
            loop = -k[c] @ y @ np.linalg.inv(u11 - u12 @ y)
            np.linalg.eigvals(loop)

    m = run_map()
    t_map = median_time(run_map, args.repeats)
    t_floor = median_time(floor, args.repeats)
    one = st.on_axis(st.loop_fn(model, gains(float(cs[0])), filt, 0.0))
    t_point = median_time(lambda: st.loci(one, f), 5 * args.repeats)
    n = fac.size * cs.size
    print(f"{n} points, {m.refined} windings by the adaptive Nyquist test", file=sys.stderr)
    print_table([
        (f"stability map, {fac.size} masses x {cs.size} dampings x {f.size} frequencies",
         f"{t_map:.2f} s ({t_map / n * 1e3:.1f} ms per point)"),
        ("floor: Y per mass, per damping the 3x3 inverse and the loop's eigenvalues",
         f"{t_floor:.2f} s (the map: {t_map / t_floor:.1f}x)"),
        ("per point: the loci of one point through loop_fn, same grid",
         f"{t_point * 1e3:.1f} ms ({t_point * n:.1f} s for the grid)"),
    ])  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
