"""Claims ``kinematics.*``: Jacobians, Schur identities, conditioning, forward kinematics."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from psm.model.kinematics import (
    Pose,
    displacements,
    forward_kinematics,
    homogenized_condition,
    jacobians,
    partition,
)
from psm.model.rotations import exp_so3, rotation_angle_between
from psm.model.workspace import stroke_samples
from psm.validation import figures, three_way
from psm.validation.context import Context
from psm.validation.gates import Record, agreement_record, not_judged_record, paper_record

Array = NDArray[np.float64]


def workspace_grid_poses(ctx: Context) -> tuple[Array, Pose]:
    """The whole coarse joint-space grid (2 mm, boundary and interior), fine legs at zero,
    and its platform poses."""
    s = stroke_samples(ctx.geometry.coarse_stroke, 2e-3)
    coarse = np.stack(np.meshgrid(s, s, s, indexing="ij"), axis=-1).reshape(-1, 3)
    d = np.concatenate([coarse, np.zeros_like(coarse)], axis=1)
    return coarse, forward_kinematics(ctx.geometry, d).pose


def _moved(ctx: Context, pose: Pose, twist: Array) -> tuple[Array, Array]:
    """Leg displacements [m] with the platform moved by the twist (dt, dw) about its
    origin, and with the base moved by it about its origin (the platform fixed)."""
    g = ctx.geometry
    dt, dw = twist[:3], twist[3:]
    d_p = displacements(g, pose.t + dt, exp_so3(dw) @ pose.r)
    moved = g.base_points @ exp_so3(dw).T + dt
    legs = pose.t[:, None, :] + np.einsum("nij,kj->nki", pose.r, g.platform_points) - moved
    return d_p, np.linalg.norm(legs, axis=-1) - g.nominal_lengths


def _fd_jacobians(ctx: Context, pose: Pose, h: float) -> tuple[Array, Array]:
    """``J_lp``, ``J_lb`` by central differences of step ``h`` (m, rad)."""
    n = pose.t.shape[0]
    j_lp = np.zeros((n, 6, 6))
    j_lb = np.zeros((n, 6, 6))
    for k in range(6):
        e = np.zeros(6)
        e[k] = h
        (p_plus, b_plus), (p_minus, b_minus) = _moved(ctx, pose, e), _moved(ctx, pose, -e)
        j_lp[:, :, k] = (p_plus - p_minus) / (2 * h)
        j_lb[:, :, k] = -(b_plus - b_minus) / (2 * h)  # delta d = -J_lb delta q_b
    return j_lp, j_lb


def jacobian_fd(ctx: Context) -> Record:
    gate = ctx.gates["kinematics.jacobian_fd"]
    _, pose = workspace_grid_poses(ctx)
    j_lp, j_lb = jacobians(ctx.geometry, pose.t, pose.r)
    h = gate.param("fd_step")
    fd_lp, fd_lb = _fd_jacobians(ctx, pose, h)
    err_lp = float(np.max(np.abs(j_lp - fd_lp)) / np.max(np.abs(j_lp)))
    err_lb = float(np.max(np.abs(j_lb - fd_lb)) / np.max(np.abs(j_lb)))
    worst = max(err_lp, err_lb)
    return agreement_record(
        gate,
        values={"analytic": worst},
        deviation=worst,
        detail=f"J_lp {err_lp:.2e}, J_lb {err_lb:.2e} against central differences "
        f"(h = {h:g}) at {len(pose.t)} poses of the 2 mm coarse grid",
        extra={"J_lp": err_lp, "J_lb": err_lb, "poses": len(pose.t)},
    )


def schur_identity(ctx: Context) -> Record:
    gate = ctx.gates["kinematics.schur_identity"]
    _, pose = workspace_grid_poses(ctx)
    p = partition(ctx.geometry, pose.t, pose.r)
    det = np.linalg.det(p.j_lp)
    det_err = np.abs(det - np.linalg.det(p.n_c) * np.linalg.det(p.schur_fine)) / np.abs(det)
    # rows reordered [fine; coarse] by three transpositions: det J_lp = -det N_f det S_c
    det_err_c = np.abs(det + np.linalg.det(p.n_f) * np.linalg.det(p.schur_coarse)) / np.abs(det)
    jf = p.j_theta_f
    jf_err = np.linalg.norm(jf - np.linalg.inv(p.schur_fine), axis=(1, 2)) / np.linalg.norm(
        jf, axis=(1, 2)
    )
    jc = p.j_theta_c
    jc_err = np.linalg.norm(jc - np.linalg.inv(p.schur_coarse), axis=(1, 2)) / np.linalg.norm(
        jc, axis=(1, 2)
    )
    parts = {
        "det J_lp = det N_c det S_f": float(det_err.max()),
        "det J_lp = -det N_f det S_c": float(det_err_c.max()),
        "J_theta_f = S_f^-1": float(jf_err.max()),
        "J_theta_c = S_c^-1": float(jc_err.max()),
    }
    worst = max(parts.values())
    return agreement_record(
        gate,
        values={"analytic": worst},
        deviation=worst,
        detail="worst relative residual of Eq. 12-13 (and the coarse counterparts) over "
        f"{len(pose.t)} poses: " + ", ".join(f"{k}: {v:.1e}" for k, v in parts.items()),
        extra=parts,
    )


def conditioning(ctx: Context) -> Record:
    gate = ctx.gates["kinematics.conditioning"]
    coarse, pose = workspace_grid_poses(ctx)
    p = partition(ctx.geometry, pose.t, pose.r, check=False)
    cond = {
        "J_lp": homogenized_condition(ctx.geometry, p.j_lp),
        "J_theta_f": np.linalg.cond(p.j_theta_f),
        "J_theta_c": np.linalg.cond(p.j_theta_c),
    }
    worst = {k: float(np.max(v)) for k, v in cond.items()}
    signs = np.unique(np.sign(np.linalg.det(p.j_lp)))
    limit = gate.param("max_condition")
    ok = all(np.isfinite(v) and v < limit for v in worst.values()) and len(signs) == 1
    path, rel = ctx.figure_path("conditioning.png")
    figures.conditioning(pose.rpy, cond, path)
    return paper_record(
        gate,
        paper="non-singular over the workspace",
        values={"analytic": worst["J_lp"]},
        reproduced=ok,
        detail=f"worst condition numbers over {len(coarse)} grid poses: J_lp (homogenized by "
        f"{ctx.geometry.characteristic_length:.3f} m) {worst['J_lp']:.2f}, J_theta_f "
        f"{worst['J_theta_f']:.2f}, J_theta_c {worst['J_theta_c']:.2f}; det J_lp "
        f"{'keeps one sign' if len(signs) == 1 else 'changes sign'}",
        figure=rel,
        extra={"worst": worst, "det_sign": [float(s) for s in signs]},
    )


def fk_samples(ctx: Context) -> Array:
    """Actuator sets for the forward-kinematics check: home, the six workspace extremes
    and seeded random sets (coarse and fine anywhere in their strokes)."""
    g = ctx.geometry
    ws = ctx.workspace
    extremes = [ws.coarse[i] for pair in ws.extreme_indices().values() for i in pair]
    rng = ctx.rng(1)
    n = 12 if ctx.quick else 60
    coarse = rng.uniform(*g.coarse_stroke, size=(n, 3))
    fine = rng.uniform(*g.fine_stroke, size=(n, 3))
    rows = [np.zeros(6)] + [np.r_[c, 0.0, 0.0, 0.0] for c in extremes]
    return np.vstack([np.array(rows), np.hstack([coarse, fine])])


def fk_pinocchio(ctx: Context) -> Record:
    gate = ctx.gates["kinematics.fk_pinocchio"]
    d = fk_samples(ctx)
    fk = forward_kinematics(ctx.geometry, d)
    model = ctx.pinocchio
    ctx.progress(f"Pinocchio closed-loop configurations of {len(d)} actuator sets")
    dt, dr, closure = [], [], []
    for i, di in enumerate(d):
        state = model.solve_closed_loop(di)
        t, r = model.platform_pose(state.q)
        dt.append(float(np.linalg.norm(t - fk.pose.t[i])))
        dr.append(float(rotation_angle_between(r, fk.pose.r[i])))
        closure.append(state.closure_error)
    worst = max(max(dt), max(dr))
    return agreement_record(
        gate,
        values={"analytic": None, "pinocchio": worst},
        reference="analytic",
        deviation=worst,
        source="pinocchio",
        detail=f"{len(d)} actuator sets (home, the 6 workspace extremes, random coarse and "
        f"fine): Pinocchio's platform pose against the analytic one, position differs by "
        f"at most {max(dt):.1e} m, orientation by {max(dr):.1e} rad (the value, the larger); "
        f"solver residuals: analytic leg lengths {fk.residual:.1e} m, Pinocchio closure "
        f"{max(closure):.1e} m",
        extra={
            "position_m": max(dt),
            "rotation_rad": max(dr),
            "samples": len(d),
            "residual_m": {"analytic": fk.residual, "pinocchio": max(closure)},
        },
    )


def _pose_distance(a: tuple[Array, Array], b: tuple[Array, Array]) -> float:
    """Largest of the position [m] and rotation [rad] differences of two poses."""
    return max(float(np.linalg.norm(a[0] - b[0])), float(rotation_angle_between(a[1], b[1])))


def fk_mujoco(ctx: Context) -> Record:
    """MuJoCo's closed-loop configurations (Newton on MuJoCo's own kinematics and
    closure Jacobian, :mod:`psm.engines.mujoco`) against the analytic poses, and the
    three-way comparison with Pinocchio's."""
    gate = ctx.gates["kinematics.fk_mujoco"]
    if not three_way.mujoco_installed():
        return not_judged_record(gate, values={"analytic": None, "mujoco": None},
                                 detail=three_way.NOT_INSTALLED)  # fmt: skip
    from psm.engines.mujoco import MujocoModel

    d = fk_samples(ctx)
    fk = forward_kinematics(ctx.geometry, d)
    mm = MujocoModel(ctx.urdf_path, fixed_support=True)
    pin = ctx.pinocchio
    ctx.progress(f"MuJoCo closed-loop configurations of {len(d)} actuator sets")
    worst: dict[str, float] = {}
    closure = []
    for i, di in enumerate(d):
        state = mm.solve_closed_loop(di)
        closure.append(state.closure_error)
        poses = {
            "analytic": (fk.pose.t[i], fk.pose.r[i]),
            "pinocchio": pin.platform_pose(pin.solve_closed_loop(di).q),
            "mujoco": mm.platform_pose(state.qpos),
        }
        for pair, value in three_way.pairwise(poses, _pose_distance).items():
            worst[pair] = max(worst.get(pair, 0.0), value)
    dev = worst["analytic - mujoco"]
    three = {"pairwise": worst, "odd_one_out": three_way.odd_of_pairs(worst, gate.tolerance or 0.0)}
    return agreement_record(
        gate,
        values={"analytic": None, "mujoco": dev},
        reference="analytic",
        deviation=dev,
        source="mujoco",
        detail=f"{len(d)} actuator sets (those of kinematics.fk_pinocchio): MuJoCo's platform "
        f"pose against the analytic one differs by at most {dev:.1e} (m or rad, the larger); "
        f"MuJoCo closure {max(closure):.1e} m; " + three_way.describe(three, "m or rad"),
        extra={"samples": len(d), "closure_m": max(closure), "three_way": three},
    )
