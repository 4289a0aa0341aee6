"""Claims ``adjustment.*``: the Sec. 2.3 algorithm checked on the engines (Fig. 7)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from psm.model.adjustment import Adjustment, adjust, adjust_path
from psm.model.kinematics import FINE, forward_kinematics, jacobians
from psm.model.rotations import (
    rotation_angle_between,
    rotation_base_from_platform,
    rpy_from_rotation,
)
from psm.model.trajectories import Trajectory
from psm.paper import ADJUSTMENT_EPS, ADJUSTMENT_ERROR_DEG
from psm.validation import figures, three_way
from psm.validation.context import Context
from psm.validation.gates import Record, agreement_part, agreement_record, paper_record
from psm.validation.work import Need, memoized

Array = NDArray[np.float64]


@dataclass(frozen=True)
class PathRun:
    """One test path: targets, Newton adjustments and what each source reached."""

    trajectory: Trajectory
    adjustments: list[Adjustment]
    reached: dict[str, Array]  # source -> (N, 3, 3) platform rotations reached
    errors_deg: dict[str, Array]  # source -> (N, 3) |reached - target| per angle [deg]


def _angle_errors(target_rpy: Array, rotations: Array) -> Array:
    diff = rpy_from_rotation(rotations) - target_rpy
    return np.asarray(np.degrees(np.abs((diff + np.pi) % (2 * np.pi) - np.pi)))


#: The engines that reach each path's targets.
ENGINES = ("pinocchio", "pybullet")


def engines() -> tuple[str, ...]:
    """:data:`ENGINES`, and MuJoCo when it is installed."""
    return (*ENGINES, "mujoco") if three_way.mujoco_installed() else ENGINES


@memoized
def _lengths(ctx: Context, index: int) -> tuple[list[Adjustment], Array]:
    """Newton's adjustments along test path ``index`` and the six lengths they command
    (fine legs at zero)."""
    adj = adjust_path(ctx.geometry, ctx.trajectories[index].rpy)
    return adj, np.array([np.r_[a.coarse, 0.0, 0.0, 0.0] for a in adj])


def _reached(ctx: Context, index: int, engine: str) -> Array:
    """The platform rotations (N, 3, 3) ``engine`` reaches along path ``index`` with the
    adjusted coarse lengths: Pinocchio's closed loop solved target after target, PyBullet
    settled target after target from a model loaded for this path alone (so that a path's
    record does not depend on what ran before it)."""
    d = _lengths(ctx, index)[1]
    if engine == "pinocchio":
        return np.array([ctx.pinocchio.platform_pose(q)[1] for q in ctx.pinocchio.solve_path(d)])
    if engine == "mujoco":  # settled target after target, as PyBullet (support fixed)
        from psm.engines.mujoco import settled_pose

        dt = ctx.design.disturbance.time_step
        return np.array(
            [
                settled_pose(ctx.urdf_path, di[:3], dt=dt, fine_damping=ctx.settle_damping).r
                for di in d
            ]
        )
    with ctx.fixed_pybullet() as model:
        return np.array([model.settle(di[:3], damping=ctx.settle_damping).r for di in d])


def reached(ctx: Context, index: int, engine: str) -> Need:
    """The Need of :func:`_reached`."""
    traj = ctx.trajectories[index]
    return Need(
        engine, _reached, (index, engine),
        f"{engine}: adjustment path '{traj.name}' ({len(traj.rpy)} targets)",
    )  # fmt: skip


def needs(ctx: Context) -> list[Need]:
    """Every test path in every engine."""
    return [reached(ctx, i, e) for i in range(len(ctx.trajectories)) for e in engines()]


@memoized
def _runs(ctx: Context) -> list[PathRun]:
    g = ctx.geometry
    runs = []
    for i, traj in enumerate(ctx.trajectories):
        adj, d = _lengths(ctx, i)
        rotations = {"analytic": forward_kinematics(g, d).pose.r}
        rotations.update({e: ctx.result(reached(ctx, i, e)) for e in engines()})
        errors = {s: _angle_errors(traj.rpy, r) for s, r in rotations.items()}
        runs.append(PathRun(traj, adj, rotations, errors))
    return runs


def error_max(ctx: Context) -> Record:
    gate = ctx.gates["adjustment.error_max_deg"]
    runs = _runs(ctx)
    worst = {s: float(max(r.errors_deg[s].max() for r in runs)) for s in ("analytic", *engines())}
    dev: dict[str, float | None] = {
        s: float(
            np.degrees(
                max(rotation_angle_between(r.reached[s], r.reached["analytic"]).max() for r in runs)
            )
        )
        for s in engines()
    }
    if "mujoco" not in dev:
        dev["mujoco"] = None
    three = _three_way(runs, min(gate.agreement_tolerance.values()))
    bound = ADJUSTMENT_ERROR_DEG
    failing = [s for s, v in worst.items() if not v < bound]
    # The paper's own stopping rule: gradient descent to eps = 1e-6 m; its coarse lengths
    # with the fine legs then at zero reach (analytic forward kinematics):
    g = ctx.geometry
    grad_err = 0.0
    for rpy, a in zip(_all_targets(ctx), _gradient(ctx), strict=True):
        fk = forward_kinematics(g, np.r_[a.coarse, 0.0, 0.0, 0.0])
        grad_err = max(grad_err, float(_angle_errors(rpy, fk.pose.r).max()))
    path, rel = ctx.figure_path("adjustment.png")
    figures.adjustment(
        [
            figures.AdjustmentPath(
                name=r.trajectory.name,
                target_deg=np.degrees(r.trajectory.rpy),
                reached_deg={s: np.degrees(rpy_from_rotation(m)) for s, m in r.reached.items()},
                error_deg={s: e.max(axis=1) for s, e in r.errors_deg.items()},
            )
            for r in runs
        ],
        bound,
        path,
    )
    n = sum(len(r.trajectory.rpy) for r in runs)
    return paper_record(
        gate,
        paper=bound,
        values={**worst, "mujoco": worst.get("mujoco")},
        tolerance=bound,
        reproduced=not failing,
        detail=f"{n} targets on 3 quadrilaterals and a random walk, Newton to 1e-14 m: worst "
        f"angle error analytic {worst['analytic']:.1e}, Pinocchio "
        f"{worst['pinocchio']:.1e}, PyBullet {worst['pybullet']:.1e} deg"
        + (f" (above the bound: {', '.join(failing)})" if failing else "")
        + f". With the paper's gradient method stopped at eps = 1e-6 m the error is "
        f"{grad_err:.1e} deg: the paper's 1e-9..1e-8 deg needs a tighter stop",
        figure=rel,
        agreement=agreement_part(
            gate,
            dev,
            f"reached orientation: |pinocchio - analytic| {dev['pinocchio']:.1e} deg, "
            f"|pybullet - analytic| {dev['pybullet']:.1e} deg, "
            + (
                three_way.NOT_INSTALLED
                if three is None
                else f"|mujoco - analytic| {dev['mujoco']:.1e} deg; "
                + three_way.describe(three, "deg")
            ),
        ),
        extra={
            "three_way": three,
            "targets": n,
            "gradient_eps_1e-6_error_deg": grad_err,
            "paths": {
                r.trajectory.name: {s: float(e.max()) for s, e in r.errors_deg.items()}
                for r in runs
            },
        },
    )


def _three_way(runs: list[PathRun], floor: float) -> dict[str, object] | None:
    """The engines' pairwise differences of the reached orientations [deg] (worst over
    every target) and the odd one out; None without MuJoCo."""
    names = engines()
    if "mujoco" not in names:
        return None
    pairs = {
        f"{a} - {b}": float(
            np.degrees(max(rotation_angle_between(r.reached[a], r.reached[b]).max() for r in runs))
        )
        for i, a in enumerate(names)
        for b in names[i + 1 :]
    }
    return {"pairwise": pairs, "odd_one_out": three_way.odd_of_pairs(pairs, floor)}


def _all_targets(ctx: Context) -> Array:
    return np.vstack([r.rpy for r in ctx.trajectories])


@memoized
def _gradient(ctx: Context) -> list[Adjustment]:
    """The paper's gradient method at its eps on every test target."""
    g = ctx.geometry
    return [adjust(g, rpy, method="gradient", eps=ADJUSTMENT_EPS) for rpy in _all_targets(ctx)]


@memoized
def engine_fine_displacements(ctx: Context) -> Array:
    """Per test target (N, 3) [m]: the fine displacements Pinocchio needs to hold the
    platform at the target with the coarse legs at the gradient method's lengths
    (:meth:`~psm.engines.pinocchio.PinocchioModel.solve_at_rotation`, each solve started
    from the previous target's configuration)."""
    model = ctx.pinocchio
    out, q = [], None
    for rpy, a in zip(_all_targets(ctx), _gradient(ctx), strict=True):
        q = model.solve_at_rotation(a.coarse, rotation_base_from_platform(rpy), q).q
        out.append(model.fine_positions(q))
    return np.array(out)


def fine_residual(ctx: Context) -> Record:
    gate = ctx.gates["adjustment.fine_residual_m"]
    g = ctx.geometry
    targets = _all_targets(ctx)
    grad = _gradient(ctx)
    own = np.array([a.displacements[FINE] for a in grad])
    engine = engine_fine_displacements(ctx)
    values = {
        "analytic": float(np.max(np.abs(own))),
        "pinocchio": float(np.max(np.abs(engine))),
    }
    dev = float(np.max(np.abs(engine - own)))
    newton = max(adjust(g, rpy).fine_residual for rpy in targets)
    eps = ADJUSTMENT_EPS
    return paper_record(
        gate,
        paper=eps,
        values=values,
        tolerance=eps,
        reproduced=values["pinocchio"] < eps,
        detail=f"largest fine displacement left over {len(targets)} targets by the paper's "
        f"gradient method at eps = {eps:g} m: Pinocchio, the fine displacements that hold "
        f"the platform at the target with the coarse legs as adjusted, "
        f"{values['pinocchio']:.2e} m; analytic {values['analytic']:.2e} m, below eps by "
        f"construction (the method's stopping test); Newton to 1e-14 m leaves "
        f"{newton:.1e} m",
        agreement=agreement_part(
            gate,
            {"pinocchio": dev},
            f"Pinocchio's fine displacements against the analytic ones at each target: "
            f"largest difference {dev:.1e} m",
        ),
        extra={"gradient": values["analytic"], "newton": newton},
    )


def gradient_vs_newton(ctx: Context) -> Record:
    gate = ctx.gates["adjustment.gradient_vs_newton"]
    g = ctx.geometry
    targets = _all_targets(ctx)
    ratios, it_g, it_n, sec_g, sec_n, dc = [], [], [], [], [], []
    for rpy in targets:
        # made here, not taken from _gradient: each solve is timed
        a = adjust(g, rpy, method="gradient", eps=ADJUSTMENT_EPS)
        b = adjust(g, rpy, method="newton", eps=ADJUSTMENT_EPS)
        n_f = jacobians(g, b.t, rotation_base_from_platform(rpy))[0][FINE, :3]
        smin = float(np.linalg.svd(n_f, compute_uv=False)[-1])
        bound = (
            np.linalg.norm(a.displacements[FINE]) + np.linalg.norm(b.displacements[FINE])
        ) / smin
        diff = float(np.linalg.norm(a.t - b.t))
        ratios.append(diff / bound if bound > 0 else (0.0 if diff == 0 else np.inf))
        it_g.append(a.iterations)
        it_n.append(b.iterations)
        sec_g.append(a.seconds)
        sec_n.append(b.seconds)
        dc.append(float(np.max(np.abs(a.coarse - b.coarse))))
    worst = float(max(ratios))
    ctx.timings["adjustment.gradient_vs_newton"] = {
        "targets": len(targets),
        "gradient_total_s": sum(sec_g),
        "newton_total_s": sum(sec_n),
        "speedup": sum(sec_g) / sum(sec_n),
    }
    return agreement_record(
        gate,
        values={"analytic": worst},
        deviation=worst,
        detail=f"{len(targets)} targets, both to eps = 1e-6 m: solutions differ by at most "
        f"{max(dc):.1e} m in the coarse lengths, {worst:.2f} of the first-order bound; "
        f"iterations gradient {np.mean(it_g):.1f} (max {max(it_g)}), Newton "
        f"{np.mean(it_n):.1f} (max {max(it_n)}); times in timings.json",
        extra={
            "iterations": {
                "gradient_mean": float(np.mean(it_g)),
                "gradient_max": max(it_g),
                "newton_mean": float(np.mean(it_n)),
                "newton_max": max(it_n),
            },
            "coarse_difference_m": max(dc),
        },
    )
