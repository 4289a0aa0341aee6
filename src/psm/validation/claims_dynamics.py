"""Claims ``dynamics.*``: Appendix A and the effective masses against Pinocchio."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from numpy.typing import NDArray

from psm.design import Design, Parts, RigidPart
from psm.engines.pinocchio_dynamics import exact_leg_matrices
from psm.model.appendix_a import LegMatrices, idealize, leg_matrices
from psm.model.kinematics import forward_kinematics
from psm.paper import TEST_ORIENTATIONS_DEG
from psm.validation import figures
from psm.validation.context import Context
from psm.validation.dynamics_cases import PoseCase, pose_case
from psm.validation.gates import Record, agreement_record, finding_record

Array = NDArray[np.float64]

BLOCKS = ("M_a", "M_ab", "M_b'")
EFFECTIVE = ("M_ef", "M_efb", "M_eb")


def rel(a: Array, b: Array) -> float:
    """``max |a - b| / max |b|``."""
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


def leg_errors(analytic: LegMatrices, exact: LegMatrices) -> dict[str, float]:
    return {
        "M_a": rel(analytic.m_a, exact.m_a),
        "M_ab": rel(analytic.m_ab, exact.m_ab),
        "M_b'": rel(analytic.m_b, exact.m_b),
    }


def effective_errors(case: PoseCase) -> dict[str, float]:
    a, e = case.analytic.linear, case.pinocchio_exact
    return {
        "M_ef": rel(a.m_ef, e.m_ef),
        "M_efb": rel(a.m_efb, e.m_efb),
        "M_eb": rel(a.m_eb, e.m_eb),
    }


def _per_orientation(ctx: Context, design: Design) -> dict[str, dict[str, float]]:
    out = {}
    for rpy in TEST_ORIENTATIONS_DEG:
        case = pose_case(ctx, design, rpy)
        errors = leg_errors(case.analytic.legs, exact_leg_matrices(case.pin, case.q))
        errors.update(effective_errors(case))
        out[str(rpy)] = errors
    return out


def appendix_a_ideal(ctx: Context) -> Record:
    gate = ctx.gates["dynamics.appendix_a_ideal"]
    ctx.progress("Appendix A on the ideal variant against Pinocchio (four orientations)")
    per = _per_orientation(ctx, idealize(ctx.design))
    worst = max(per[o][b] for o in per for b in BLOCKS)
    return agreement_record(
        gate,
        values={"analytic": worst, "pinocchio": None},
        reference="pinocchio",
        deviation=worst,
        detail="ideal variant (thin axisymmetric legs on their axes, massless joints): "
        "largest relative difference of the Appendix A leg blocks from Pinocchio's "
        "exact leg-only reduced mass matrix in (q_p, q_b), coarse legs rigid: "
        + ", ".join(f"{b} {max(per[o][b] for o in per):.1e}" for b in BLOCKS),
        extra={"per_orientation": per},
    )


def assumption_variants(reference: Design) -> dict[str, Design]:
    """The ideal variant of ``reference`` (:func:`psm.model.appendix_a.idealize`) with one of
    the design's departures from Appendix A put back at a time."""
    ideal = idealize(reference)
    ip, rp = ideal.parts, reference.parts

    def _variant(name: str, parts: Parts) -> Design:
        return replace(ideal, name=f"{ideal.name}_{name}", parts=parts)

    def legs(fn: object) -> dict[str, RigidPart]:
        return {
            k: fn(getattr(ip, k), getattr(rp, k))  # type: ignore[operator]
            for k in ("coarse_lower", "coarse_upper", "fine_lower", "fine_upper")
        }

    def with_com(i: RigidPart, r: RigidPart) -> RigidPart:
        return replace(i, com=np.array([r.com[0], r.com[1], i.com[2]]))

    def with_inertia(i: RigidPart, r: RigidPart) -> RigidPart:
        return replace(i, inertia=r.inertia.copy(), thin=False)

    return {
        "joint masses (U crosses, S balls)": _variant(
            "joints", replace(ip, u_cross=rp.u_cross, s_ball=rp.s_ball)
        ),
        "centres of mass off the leg axis": _variant("com", replace(ip, **legs(with_com))),
        "leg inertia not mu E (axial spin, anisotropy)": _variant(
            "inertia", replace(ip, **legs(with_inertia))
        ),
    }


def workspace_errors(ctx: Context) -> tuple[Array, Array]:
    """Roll-pitch-yaw [deg] and the three leg-block errors at workspace boundary poses."""
    g = ctx.geometry
    ws = ctx.workspace
    step = 12 if ctx.quick else 3
    idx = np.arange(0, len(ws.coarse), step)
    pin = ctx.pinocchio
    rpy, errs = [], []
    d_all = np.hstack([ws.coarse[idx], np.zeros((len(idx), 3))])
    for d, q in zip(d_all, pin.solve_path(d_all), strict=True):
        pose = forward_kinematics(g, d).pose
        analytic = leg_matrices(ctx.design, g, pose.t, pose.r)
        e = leg_errors(analytic, exact_leg_matrices(pin, q))
        rpy.append(np.degrees(pose.rpy))
        errs.append([e[b] for b in BLOCKS])
    return np.array(rpy), np.array(errs)


#: What Appendix A says of the parts it leaves out (paper, Appendix A).
APPENDIX_A_SAYS = (
    "Appendix A: 'the tiny movable parts such as joint balls would be neglected' (no error stated)"
)


def appendix_a_error(ctx: Context) -> Record:
    """A finding about the reference design's parts: how far Appendix A's leg inertia is
    from the exact one when the parts are those of ``reference.toml`` (joint masses, off-
    axis centres of mass, leg inertias), and which departure from Appendix A causes it.
    The paper states no error for Appendix A; the size comes from our part masses."""
    gate = ctx.gates["dynamics.appendix_a_error"]
    ctx.progress("Appendix A on the reference design: orientations, workspace, causes")
    per = _per_orientation(ctx, ctx.design)
    rpy, ws_err = workspace_errors(ctx)
    causes = {}
    for cause, variant in assumption_variants(ctx.design).items():
        errs = []
        for rpy_o in TEST_ORIENTATIONS_DEG:
            case = pose_case(ctx, variant, rpy_o)
            e = leg_errors(case.analytic.legs, exact_leg_matrices(case.pin, case.q))
            errs.append(max(e.values()))
        causes[cause] = max(errs)
    ranking = sorted(causes, key=lambda k: -causes[k])
    worst_blocks = {b: max(per[o][b] for o in per) for b in BLOCKS}
    worst_ws = {b: float(ws_err[:, k].max()) for k, b in enumerate(BLOCKS)}
    worst_eff = {b: max(per[o][b] for o in per) for b in ("M_ef", "M_efb")}
    path, figure = ctx.figure_path("appendix_a_error.png")
    figures.appendix_a_error(rpy, ws_err, BLOCKS, per, causes, path)
    return finding_record(
        gate,
        paper=APPENDIX_A_SAYS,
        values={"analytic": max(worst_blocks.values()), "pinocchio": None},
        reference="pinocchio",
        detail="a property of the reference design's parts (reference.toml: U crosses, S "
        "balls and sockets with mass, leg parts with off-axis centres of mass and full "
        "inertia), not a paper outcome. Appendix A against Pinocchio's exact leg inertia: "
        "leg blocks at the four orientations "
        + ", ".join(f"{b} {v:.1%}" for b, v in worst_blocks.items())
        + f"; over {len(rpy)} workspace poses up to "
        + ", ".join(f"{b} {v:.1%}" for b, v in worst_ws.items())
        + f"; effective M_ef {worst_eff['M_ef']:.2%}, M_efb {worst_eff['M_efb']:.2%}. "
        "Causes, each departure from Appendix A put back alone into the ideal variant "
        "(largest block error), ranked: "
        + ", ".join(f"{k} {causes[k]:.1e}" for k in ranking)
        + ". What it costs the feedforward is measured, not inferred from 1/error: "
        "feedforward.max_attenuation_db (the paper's controller on the exact plant against "
        "its own model) and feedforward.exact_gains",
        figure=figure,
        extra={
            "per_orientation": per,
            "workspace_worst": worst_ws,
            "causes": causes,
            "cause_ranking": ranking,
            "effective_worst": worst_eff,
        },
    )


def effective_mass(ctx: Context) -> Record:
    gate = ctx.gates["dynamics.effective_mass"]
    ideal = _per_orientation(ctx, idealize(ctx.design))
    ref = _per_orientation(ctx, ctx.design)
    worst_ideal = max(ideal[o][b] for o in ideal for b in EFFECTIVE)
    worst_ref = {b: max(ref[o][b] for o in ref) for b in EFFECTIVE}
    return agreement_record(
        gate,
        values={"analytic": worst_ideal, "pinocchio": None},
        reference="pinocchio",
        deviation=worst_ideal,
        detail=f"Eq. 26-28 with Appendix A against Pinocchio's exact reduced mass matrix in "
        f"(d_f, q_b, x_m), four orientations: ideal variant {worst_ideal:.1e} "
        f"(agreement); reference design (finding) "
        + ", ".join(f"{b} {v:.2%}" for b, v in worst_ref.items()),
        extra={
            "reference": worst_ref,
            "ideal_per_orientation": ideal,
            "reference_per_orientation": ref,
        },
    )
