"""Claim ``dynamics.exact_kinetic_energy`` (issue 9): the exact mass matrices from the
design alone (:mod:`psm.model.kinetic`, no URDF) against Pinocchio reading the generated URDF.

Two engines that read the same URDF agree with each other even where the URDF is wrong;
this claim is the path to the truth that does not go through it. Compared, each block
relative to its largest entry: the leg blocks of Eq. 21 (``M_a``, ``M_b'``, ``M_ab``), the
linear model's ``M_ef``, ``M_efb``, ``M_eb`` (and ``M_eb`` less the bus's bulk, which a
1e4 kg bus would otherwise hide), ``M_b``, ``M_b12``, ``M_b22``, at the paper's four test
orientations and seeded workspace samples; and the open tree's joint-space mass matrix
(every joint free, the S closures not enforced) against ``crba`` at seeded random joint
states, each entry relative to ``sqrt(M_ii M_jj)``. On the design under validation, its
lighter support module, a tilted mount, the ideal variant and the payload-mode variant.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm.design import Design, SupportModule, ideal_design, mirror_design
from psm.engines import pinocchio_dynamics as pd
from psm.errors import WorkspaceError
from psm.model import kinetic
from psm.model.dynamics import effective, pose_for
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.validation.context import Context
from psm.validation.gates import Record, agreement_record

Array = NDArray[np.float64]

LEG_BLOCKS = ("m_a", "m_b", "m_ab")
MODEL_BLOCKS = ("m_ef", "m_efb", "m_eb")
SUPPORT_BLOCKS = ("m_b", "m_b12", "m_b22")
#: The tilted mount of the comparison: the design's support module turned by these
#: roll, pitch, yaw [rad] at its mount (every base-axis transformation exercised).
TILT_RPY = (0.1, -0.2, 0.3)


def rel(a: Array, b: Array) -> float:
    """Largest difference relative to the largest entry of ``b``."""
    scale = float(np.abs(b).max())
    return float(np.abs(np.asarray(a) - b).max() / scale) if scale > 0 else float(np.abs(a).max())


def samples(design: Design, count: int, seed: int) -> list[tuple[float, float, float]]:
    """Seeded orientations [deg] inside the workspace (roll, pitch within 5 deg, yaw 10)."""
    rng = np.random.default_rng(seed)
    out: list[tuple[float, float, float]] = []
    while len(out) < count:
        r, p, y = (float(x) for x in rng.uniform(-1, 1, 3) * [5.0, 5.0, 10.0])
        try:
            pose_for(design, np.radians([r, p, y]))
        except WorkspaceError:
            continue
        out.append((r, p, y))
    return out


def pinocchio_arm(m: Any, q: Array) -> Array:
    """Pinocchio's ``M_eb`` less the bulk ``M_b``: the legs' and the platform's own
    reduced matrices summed (no cancellation against the bus)."""
    m, q = pd.rigid_payload(m, q)
    out = np.zeros((6, 6))
    for bodies in ("legs", "platform"):
        full, basis = pd.reduced_mass_matrix(m, q, "fine", bodies=bodies)
        base = pd.Blocks.of(basis).base
        out = out + full[np.ix_(base, base)]
    return out


def closed_deviations(
    design: Design, support: SupportModule | None, m: Any, rpy_deg: tuple[float, float, float]
) -> dict[str, float]:
    """Every closed-loop block of :mod:`psm.model.kinetic` against Pinocchio's at the
    adjustment of ``rpy_deg``. The analytic side is evaluated at the analytic pose (the
    adjustment, Newton to 1e-14 m): nothing of Pinocchio enters it."""
    pose, coarse = pose_for(design, np.radians(rpy_deg))
    q = m.solve_closed_loop(np.r_[coarse, 0.0, 0.0, 0.0]).q
    pm = kinetic.exact_model_at(design, pose, support=support)
    legs = pd.exact_leg_matrices(m, q)
    out = {f"leg_{k}": rel(getattr(pm.legs, k), getattr(legs, k)) for k in LEG_BLOCKS}
    ex = pd.exact_linear_model(m, q)
    out.update({k: rel(getattr(pm.linear, k), getattr(ex, k)) for k in MODEL_BLOCKS})
    out["m_eb_less_bus"] = rel(effective(pm.partition, pm.m_p, pm.legs, np.zeros((6, 6))).m_eb,
                                pinocchio_arm(m, q))  # fmt: skip
    for k in SUPPORT_BLOCKS:
        out[f"support_{k}"] = rel(getattr(pm.linear.support, k), getattr(ex.support, k))
    return out


def random_joint_state(m: Any, rng: np.random.Generator) -> tuple[Array, Array]:
    """A seeded joint state of the open tree: revolute joints within 0.5 rad, slides
    within 50 mm, free-flyers anywhere near (uniform random unit quaternions); velocities
    standard normal."""
    import pinocchio as pin

    q = pin.neutral(m.model)
    for k in range(1, m.model.njoints):
        j, name = m.model.joints[k], m.model.names[k]
        if j.nq == 7:
            quat = rng.normal(size=4)
            q[j.idx_q : j.idx_q + 3] = rng.uniform(-0.05, 0.05, 3)
            q[j.idx_q + 3 : j.idx_q + 7] = quat / np.linalg.norm(quat)
        else:
            q[j.idx_q] = rng.uniform(-1, 1) * (0.05 if name.endswith("_slide") else 0.5)
    return q, rng.normal(size=m.model.nv)


def tree_state(m: Any, design: Design, support: SupportModule | None, q: Array) -> tuple[
    kinetic.TreeConfiguration, NDArray[np.intp]
]:  # fmt: skip
    """:mod:`psm.model.kinetic`'s configuration for Pinocchio's ``q`` and the index in
    Pinocchio's ``v`` of each of its velocity labels: the root free-flyer is the support
    module (LOCAL twist, S axes), ``platform_float`` the platform relative to the base
    (LOCAL twist, P axes; its pose read back with Pinocchio's kinematics), the 1-DOF
    joints by name."""
    model = m.model
    one_dof = {model.names[k]: float(q[model.joints[k].idx_q]) for k in range(1, model.njoints)}
    for free in ("root_joint", "platform_float"):
        one_dof.pop(free)
    t, r = m.platform_pose(q)
    config = kinetic.TreeConfiguration(joints=one_dof, platform_t=t, platform_r=r)
    six = [f"{k}{a}" for k in ("v", "w") for a in "xyz"]
    root, plat = m.v_index("root_joint"), m.v_index("platform_float")
    index = [
        root + six.index(label[3:]) if label.startswith("sm_")
        else plat + six.index(label[3:]) if label.startswith("pl_")
        else m.v_index(label)
        for label in kinetic.tree_velocity_labels(design, support)
    ]  # fmt: skip
    return config, np.array(index)


def tree_deviation(
    design: Design, support: SupportModule | None, m: Any, q: Array, v: Array
) -> tuple[float, float]:
    """The open tree's mass matrix (each entry relative to ``sqrt(M_ii M_jj)``) and its
    kinetic energy ``v^T M v / 2`` at ``v`` (relative), :mod:`psm.model.kinetic` against
    ``crba``."""
    config, index = tree_state(m, design, support, q)
    want = m.tree_mass_matrix(q)[np.ix_(index, index)]
    got, _ = kinetic.tree_mass_matrix(design, config, support)
    d = np.sqrt(np.diag(want))
    matrix = float(np.max(np.abs(got - want) / np.outer(d, d)))
    vv = v[index]
    e_want = 0.5 * vv @ want @ vv
    e_got = kinetic.tree_kinetic_energy(
        design, config, dict(zip(kinetic.tree_velocity_labels(design, support), vv, strict=True)),
        support,
    )  # fmt: skip
    return matrix, abs(e_got - e_want) / e_want


@dataclass(frozen=True)
class Variant:
    name: str
    design: Design
    support: SupportModule | None
    tag: str


def variants(ctx: Context) -> list[Variant]:
    d = ctx.design
    tilt = replace(d.support_module, mount_rpy=np.array(TILT_RPY), name="tilted")
    out = [
        Variant("design", d, None, ""),
        Variant("lighter support module", d, d.support_module_light, d.support_module_light.name),
        Variant("tilted mount", d, tilt, "tilted"),
    ]
    if d.name != "ideal":
        out.append(Variant("ideal variant", ideal_design(), None, ""))
    if d.payload_mode is None and d.name != "ideal":
        # the shipped variant with a payload mode: the rest of the payload and the mode's
        # part, which the URDF writes as separate links
        out.append(Variant("payload-mode variant", mirror_design(), None, ""))
    return out


def compare(
    ctx: Context, v: Variant, m: Any | None = None, *, poses: int | None = None
) -> dict[str, Any]:
    """Every comparison of the claim on one variant (``m``: Pinocchio's model of it,
    default the context's)."""
    gate = ctx.gates["dynamics.exact_kinetic_energy"]
    m = ctx.pinocchio_for(v.design, v.support, v.tag) if m is None else m
    n = int(gate.param("samples_quick" if ctx.quick else "samples")) if poses is None else poses
    closed: dict[str, float] = {}
    for rpy in list(TEST_ORIENTATIONS_DEG) + samples(v.design, n, seed=11):
        for k, x in closed_deviations(v.design, v.support, m, rpy).items():
            closed[k] = max(closed.get(k, 0.0), x)
    rng = np.random.default_rng(int(gate.param("seed")))
    tree = energy = 0.0
    for _ in range(int(gate.param("tree_states"))):
        q, vel = random_joint_state(m, rng)
        a, b = tree_deviation(v.design, v.support, m, q, vel)
        tree, energy = max(tree, a), max(energy, b)
    return {"closed": closed, "tree": tree, "energy": energy}


def ratio(ctx: Context, result: dict[str, Any]) -> float:
    """The largest deviation over its bound (closed-loop blocks, tree, energy)."""
    gate = ctx.gates["dynamics.exact_kinetic_energy"]
    return max(
        max(result["closed"].values()) / float(gate.param("closed_rtol")),
        result["tree"] / float(gate.param("tree_rtol")),
        result["energy"] / float(gate.param("tree_rtol")),
    )


def exact_kinetic_energy(ctx: Context) -> Record:
    gate = ctx.gates["dynamics.exact_kinetic_energy"]
    rows = {}
    for v in variants(ctx):
        ctx.progress(f"exact kinetic energy from the design against Pinocchio: {v.name}")
        rows[v.name] = compare(ctx, v)
    worst = max(ratio(ctx, r) for r in rows.values())
    closed = max(max(r["closed"].values()) for r in rows.values())
    tree = max(max(r["tree"], r["energy"]) for r in rows.values())
    n = int(gate.param("samples_quick" if ctx.quick else "samples"))
    return agreement_record(
        gate,
        values={"analytic": worst, "pinocchio": None},
        reference="pinocchio",
        deviation=worst,
        detail="the kinetic energy of every part from the design file alone (psm.model.kinetic: "
        "rigid-body kinematics of the 6-UPS in the documented frames, full inertia tensors "
        "and off-axis centres of mass, the U cross turning about its first axis, the leg's "
        "spin about itself kept; no URDF read) against Pinocchio reading the generated "
        f"URDF, at the four test orientations and {n} seeded workspace samples: every "
        f"closed-loop block (Eq. 21 leg blocks, M_ef, M_efb, M_eb and M_eb less the bus, "
        f"M_b, M_b12, M_b22) to {closed:.1e} of its largest entry; the open tree's mass "
        f"matrix and kinetic energy at {int(gate.param('tree_states'))} seeded joint states "
        f"against crba to {tree:.1e}; on "
        + ", ".join(rows)
        + f". Largest ratio to the bounds {worst:.3f}. Independent of the URDF: the "
        "inertia; shared with it: the design's spring and damper numbers",
        extra={"per_variant": rows},
    )
