"""Claims ``workspace.*``: Table 1 limits from the analytic model, Pinocchio and PyBullet."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from psm.errors import StrokeError
from psm.model.adjustment import adjust
from psm.model.rotations import rpy_from_rotation
from psm.model.workspace import AXES, coarse_boundary_grid
from psm.paper import TABLE1_DEG, TEST_ORIENTATIONS_DEG
from psm.validation import figures, three_way
from psm.validation.context import Context
from psm.validation.gates import Record, agreement_part, paper_record

Array = NDArray[np.float64]


def pinocchio_traversal(ctx: Context) -> Array:
    """Roll, pitch, yaw [rad] of Pinocchio's closed loop over the whole boundary grid,
    each configuration warm-started from the previous grid point."""
    coarse = coarse_boundary_grid(ctx.geometry.coarse_stroke)
    model = ctx.pinocchio
    ctx.progress(f"Pinocchio workspace traversal ({len(coarse)} boundary points)")
    qs = model.solve_path(np.hstack([coarse, np.zeros_like(coarse)]))
    return np.array([rpy_from_rotation(model.platform_pose(q)[1]) for q in qs])


def pybullet_extremes(ctx: Context) -> dict[str, Array]:
    """PyBullet's roll, pitch, yaw [rad] at the analytic traversal's two extreme points of
    each angle: ``{axis: array (2, 3)}`` (min point, max point)."""
    ws = ctx.workspace
    out = {}
    with ctx.fixed_pybullet() as model:
        for ax, (imin, imax) in ws.extreme_indices().items():
            out[ax] = np.array(
                [
                    rpy_from_rotation(model.settle(ws.coarse[i], damping=ctx.settle_damping).r)
                    for i in (imin, imax)
                ]
            )
    return out


def mujoco_extremes(ctx: Context) -> dict[str, Array] | None:
    """MuJoCo's roll, pitch, yaw [rad] where it settles at the analytic traversal's two
    extreme points of each angle (support fixed, coarse legs locked, fine legs on their
    springs: :func:`psm.engines.mujoco.settled_pose`), as :func:`pybullet_extremes`; None
    when MuJoCo is not installed."""
    if not three_way.mujoco_installed():
        return None
    from psm.engines.mujoco import settled_pose

    ws, dt = ctx.workspace, ctx.design.disturbance.time_step
    out = {}
    for ax, (imin, imax) in ws.extreme_indices().items():
        out[ax] = np.array(
            [
                rpy_from_rotation(
                    settled_pose(
                        ctx.urdf_path, ws.coarse[i], dt=dt, fine_damping=ctx.settle_damping
                    ).r
                )
                for i in (imin, imax)
            ]
        )
    return out


def workspace_limits(ctx: Context) -> list[Record]:
    ws = ctx.workspace
    limits_a = ws.limits_deg()
    rpy_p = pinocchio_traversal(ctx)
    deg_p = np.degrees(rpy_p)
    limits_p = {
        ax: (float(deg_p[:, k].min()), float(deg_p[:, k].max())) for k, ax in enumerate(AXES)
    }
    extremes_b = {ax: np.degrees(v) for ax, v in pybullet_extremes(ctx).items()}
    limits_b = {
        ax: (float(v[0, k]), float(v[1, k])) for k, (ax, v) in enumerate(extremes_b.items())
    }
    rad_m = mujoco_extremes(ctx)
    extremes_m = None if rad_m is None else {ax: np.degrees(v) for ax, v in rad_m.items()}
    limits_m = (
        None
        if extremes_m is None
        else {ax: (float(v[0, k]), float(v[1, k])) for k, (ax, v) in enumerate(extremes_m.items())}
    )
    path, rel = ctx.figure_path("workspace.png")
    figures.workspace(np.degrees(ws.rpy), deg_p, extremes_b, TABLE1_DEG, path, extremes_m)
    records = []
    for ax in AXES:
        for j, side in enumerate(("min", "max")):
            gate = ctx.gates[f"workspace.{ax}_{side}_deg"]
            paper = TABLE1_DEG[ax][j]
            a, p, b = limits_a[ax][j], limits_p[ax][j], limits_b[ax][j]
            m = None if limits_m is None else limits_m[ax][j]
            dev = {
                "pinocchio": abs(p - a),
                "pybullet": abs(b - a),
                "mujoco": None if m is None else abs(m - a),
            }
            engines = {"pinocchio": p, "pybullet": b} | ({} if m is None else {"mujoco": m})
            three = three_way.summary(engines, min(gate.agreement_tolerance.values()))
            residual = a - paper
            tol = gate.paper_tol()
            reproduced = abs(residual) <= tol
            records.append(
                paper_record(
                    gate,
                    paper=paper,
                    values={"analytic": a, "pinocchio": p, "pybullet": b, "mujoco": m},
                    tolerance=tol,
                    reproduced=reproduced,
                    detail=f"{ax} {side} {a:.4f} deg against Table 1 {paper} deg (residual "
                    f"{residual:+.4f} deg): a calibration target of the reference geometry, "
                    f"not an independent reproduction; Pinocchio traversed the boundary "
                    f"itself, PyBullet and MuJoCo settled at the analytic extreme point",
                    figure=rel,
                    agreement=agreement_part(
                        gate,
                        dev,
                        f"|pinocchio - analytic| {dev['pinocchio']:.1e} deg, "
                        f"|pybullet - analytic| {dev['pybullet']:.1e} deg, "
                        + (
                            three_way.NOT_INSTALLED
                            if m is None
                            else f"|mujoco - analytic| {abs(m - a):.1e} deg; "
                            + three_way.describe(three, "deg")
                        ),
                    ),
                    extra={
                        "residual_deg": residual,
                        "grid_points": len(ws.coarse),
                        "three_way": three,
                    },
                )
            )
    return records


def orientations_reachable(ctx: Context) -> Record:
    gate = ctx.gates["workspace.test_orientations_reachable"]
    g = ctx.geometry
    lo, hi = g.coarse_stroke
    margins, notes, reachable = [], [], True
    for rpy_deg in TEST_ORIENTATIONS_DEG:
        try:
            a = adjust(g, np.radians(rpy_deg))
        except StrokeError as exc:
            reachable = False
            margins.append(-exc.excess * 1e3)
            notes.append(f"{rpy_deg}: {exc}")
            continue
        margin = float(np.min(np.minimum(a.coarse - lo, hi - a.coarse))) * 1e3
        margins.append(margin)
        notes.append(f"{rpy_deg} deg: margin {margin:.2f} mm")
    return paper_record(
        gate,
        paper="reachable",
        values={"analytic": min(margins)},
        reproduced=reachable,
        detail="smallest coarse stroke margin left at each test orientation: " + "; ".join(notes),
        extra={"margins_mm": margins},
    )
