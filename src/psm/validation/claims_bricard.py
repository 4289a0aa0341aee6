"""Claim ``harness.bricard``: Bricard's mechanism (IFToMM benchmark A04, :mod:`psm.bricard`)
in Pinocchio, MuJoCo and PyBullet, a closed loop with a redundant closure.

The parts, each an entry of the record's agreement part (gates.toml says why each
tolerance is what it is):

- ``dof``: the mobility from each engine's closure Jacobian at the start pose, ``nv -
  rank``, the rank counting singular values above ``sigma_max max(rows, cols) eps``
  (numpy's ``matrix_rank`` default: round-off of the Jacobian's entries); the deviation
  is the largest ``|DOF - 1|``.
- ``mass_matrix``: the 1x1 closed-loop mass matrix on J1's angle, ``s^T M s`` with ``s``
  the null vector of the closure Jacobian scaled to ``s_J1 = 1``, MuJoCo's and
  PyBullet's against Pinocchio's (relative).
- ``energy_<engine>`` and ``p3``: 10 s from rest under gravity at the gate's
  ``time_step`` ``dt`` and at ``dt / 2``. The theoretical energy variation is zero; an
  integrator of order ``p`` leaves ``dE(t; dt) = C(t) dt^p + O(dt^(p+1))``. With ``p =
  1`` (semi-implicit Euler) the Richardson extrapolation ``2 dE(t; dt/2) - dE(t; dt)``
  is the variation the step does not explain; the deviation is its largest magnitude
  over the run over the largest ``|dE(t; dt)|`` (below 1: the variation is the
  integrator's and vanishes with the step). The P3 trajectories are compared pairwise at
  ``dt``, each pair's largest distance over the run against the sum of the two engines'
  own step errors, estimated as ``2 max |P3(t; dt) - P3(t; dt/2)|`` (first order).
- ``reference``: the benchmark's reference P3, published as a plot and digitized
  (:func:`psm.bricard.reference_p3`): each engine's P3 at ``dt / 2`` against the
  digitized points, as the distance in the plot's pixels from each point to the engine's
  curve (drawn at the plot's scale, ``t`` and the coordinate both in pixels, so that a
  steep stretch is not judged by its vertical offset alone). If the reference is the
  true motion to within a point's reading resolution ``r_i``
  (:func:`reading_allowance`), the point lies within ``r_i`` plus the engine's own step
  error of its curve (triangle inequality); that error, to first order the distance of
  the ``dt / 2`` curve to the ``dt`` curve, is measured in the same pixels at each point
  (:func:`reference_excess`). The deviation is the largest over the points and the
  first-order engines (:data:`FIRST_ORDER`: the step-error estimate is first order;
  PyBullet's is reported) of the point's distance less that error, over ``r_i``.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from psm import bricard
from psm.bricard import Run
from psm.engines import pinocchio_loop, pybullet_loop
from psm.validation import figures_bricard, three_way
from psm.validation.context import Context
from psm.validation.gates import Gate, Record, agreement_part, finding_record

Array = NDArray[np.float64]
ENGINES = ("pinocchio", "mujoco", "pybullet")
#: Samples of a run every this long [s].
SAMPLE_EVERY = 0.01
#: Engines whose time step is plain semi-implicit Euler (order 1): their energy part is
#: gated. PyBullet's step also corrects positions by the constraint rows' ``erp``
#: feedback, which dissipates energy against the integrator's gain: its variation has no
#: order in the step (measured 4.8e-2, 5.3e-3, 7.9e-3 J at dt = 1e-3, 5e-4, 2.5e-4 s), so
#: it is reported, not gated.
FIRST_ORDER = ("pinocchio", "mujoco")


def rank_tolerance(jac: Array) -> float:
    """The rank threshold (module docstring): ``sigma_max max(rows, cols) eps``."""
    s = np.linalg.svd(jac, compute_uv=False)
    return float(s[0] * max(jac.shape) * np.finfo(float).eps)


def mobility(jac: Array) -> int:
    """``nv - rank`` of a closure Jacobian (rank at :func:`rank_tolerance`)."""
    s = np.linalg.svd(jac, compute_uv=False)
    return int(jac.shape[1] - np.sum(s > rank_tolerance(jac)))


def reduced_mass(jac: Array, mass: Array) -> float:
    """``s^T M s`` on the first coordinate, ``s`` the closure Jacobian's null vector with
    ``s_0 = 1`` [kg*m^2]."""
    s = np.linalg.svd(jac)[2][-1]
    s = s / s[0]
    return float(s @ mass @ s)


def energy_deviation(run: Run, half: Run) -> float:
    """The energy part's deviation (module docstring) of one engine's runs at ``dt`` and
    ``dt / 2`` (samples at the same times)."""
    d1 = run.energy - run.energy[0]
    d2 = half.energy - half.energy[0]
    return float(np.max(np.abs(2.0 * d2 - d1)) / np.max(np.abs(d1)))


def step_error(run: Run, half: Run) -> float:
    """First-order estimate of a run's P3 error from its step [m] (module docstring)."""
    return float(2.0 * np.max(np.linalg.norm(run.point - half.point, axis=1)))


#: How finely an engine's curve is drawn for the pixel distance [s], and how far on each
#: side of a point it is searched [s] (a point farther than this from every sample is at
#: least 0.5 s * 62 px/s = 31 px away: the window's edge distance is kept).
CURVE_STEP = 5e-4
SEARCH = 0.5
#: Points this close to a run's end [s] are left out: the curve beyond it, which the
#: nearest distance may need, is not there (0.1 s is 6 px, four times the gate).
END_MARGIN = 0.1


def _nearest(
    points: Array,
    times: Array,
    values: Array,
    px_per_s: float,
    px_per_m: float,
    margin: float = END_MARGIN,
) -> tuple[Array, Array]:
    """Each point ``(t, v)``'s distance in pixels to the curve ``values(times)``, drawn
    every :data:`CURVE_STEP`, and the curve's point ``(t, v)`` nearest to it (n, 2);
    points after the curve's end less ``margin`` are left out."""
    fine = np.arange(times[0], times[-1] + 0.5 * CURVE_STEP, CURVE_STEP)
    curve = np.interp(fine, times, values)
    dist, near_pts = [], []
    for t, v in points:
        if t > times[-1] - margin:
            continue
        near = np.flatnonzero(np.abs(fine - t) <= SEARCH)
        gap = np.hypot((fine[near] - t) * px_per_s, (curve[near] - v) * px_per_m)
        j = near[int(np.argmin(gap))]
        dist.append(float(np.min(gap)))
        near_pts.append((fine[j], curve[j]))
    return np.array(dist), np.array(near_pts).reshape(-1, 2)


def reference_distances(run: Run, ref: bricard.Reference) -> dict[str, Array]:
    """Per component, each digitized reference point's distance to ``run``'s P3 curve in
    the plot's pixels (module docstring; the tests' runs are shorter than 10 s: points
    past a run's end are left out)."""
    return {
        k: _nearest(ref.points[k], run.times, run.point[:, i], ref.px_per_s, ref.px_per_m)[0]
        for i, k in enumerate("xyz")
    }


def gate_allowance(gate: Gate) -> tuple[float, float, float]:
    """The gate's reading resolution parameters, as :func:`reading_allowance` takes them."""
    return (gate.param("reading_centre_px"), gate.param("value_scale_px_per_m"),
            gate.param("time_scale_px_per_s"))  # fmt: skip


def reading_allowance(points: Array, allowance: tuple[float, float, float]) -> Array:
    """Each digitized point's reading resolution [px] (gates.toml's reason): ``centre +
    value_scale |v| + time_scale t`` for ``allowance = (centre [px], value_scale [px/m],
    time_scale [px/s])``, the points ``(t [s], v [m])`` (n, 2)."""
    centre, value_scale, time_scale = allowance
    return np.asarray(centre + value_scale * np.abs(points[:, 1]) + time_scale * points[:, 0])


def reference_excess(run: Run, half: Run, ref: bricard.Reference) -> dict[str, Array]:
    """Per component and point, the point's pixel distance to the ``half``-step curve
    less that curve's own step error there: the distance, in the same pixels, from the
    ``half`` curve's point nearest to the reference point to the ``dt`` curve (the error
    of P3(dt/2) is P3(dt) - P3(dt/2) to first order) (module docstring)."""
    out: dict[str, Array] = {}
    for i, k in enumerate("xyz"):
        d, near = _nearest(ref.points[k], half.times, half.point[:, i], ref.px_per_s,
                           ref.px_per_m)  # fmt: skip
        # every nearest point is kept (margin 0): it lies on the half-step curve itself
        e, _ = _nearest(near, run.times, run.point[:, i], ref.px_per_s, ref.px_per_m, 0.0)
        out[k] = d - e
    return out


def p3_distance(a: Run, b: Run) -> float:
    """Largest distance between two runs' P3 at the same times [m]."""
    return float(np.max(np.linalg.norm(a.point - b.point, axis=1)))


@dataclass(frozen=True)
class Measured:
    """What each engine gave: closure Jacobian and tree mass matrix at the start pose,
    runs at ``dt`` and ``dt / 2``."""

    matrices: dict[str, tuple[Array, Array]]
    runs: dict[str, Run]
    half: dict[str, Run]


def judge(
    measured: Measured,
    reference: bricard.Reference | None = None,
    allowance: tuple[float, float, float] | None = None,
) -> tuple[dict[str, float | None], dict[str, Any]]:
    """The agreement part's deviations (module docstring) and the numbers the detail
    reports; ``reference`` defaults to the digitized benchmark reference, ``allowance``
    (:func:`reading_allowance`) to the gate's parameters."""
    m = measured
    ref = bricard.reference_p3() if reference is None else reference
    if allowance is None:
        from psm.validation.gates import load_gates

        allowance = gate_allowance(load_gates()["harness.bricard"])
    ref_dist = {e: reference_distances(r, ref) for e, r in m.half.items()}
    ref_max = {e: float(max(np.max(d) for d in v.values())) for e, v in ref_dist.items()}
    excess = {e: reference_excess(m.runs[e], m.half[e], ref) for e in m.half}
    ref_excess = {e: float(max(np.max(d) for d in v.values())) for e, v in excess.items()}
    ref_ratio = {}
    for e, per in excess.items():
        end = m.half[e].times[-1] - END_MARGIN  # the points reference_excess kept
        ref_ratio[e] = float(max(
            np.max(d / reading_allowance(ref.points[k][ref.points[k][:, 0] <= end], allowance))
            for k, d in per.items()
        ))  # fmt: skip
    ref_mean = {e: {k: float(np.mean(d)) for k, d in v.items()} for e, v in ref_dist.items()}
    dof = {e: mobility(j) for e, (j, _) in m.matrices.items()}
    mass = {e: reduced_mass(j, mm) for e, (j, mm) in m.matrices.items()}
    base = mass["pinocchio"]
    rel = {e: abs(v - base) / base for e, v in mass.items() if e != "pinocchio"}
    energy = {e: energy_deviation(m.runs[e], m.half[e]) for e in m.runs}
    drift = {e: float(np.max(np.abs(r.energy - r.energy[0]))) for e, r in m.runs.items()}
    drift_half = {e: float(np.max(np.abs(r.energy - r.energy[0]))) for e, r in m.half.items()}
    order = {e: float(np.log2(drift[e] / drift_half[e])) for e in drift}
    errors = {e: step_error(m.runs[e], m.half[e]) for e in m.runs}
    pairs = three_way.pairwise(m.runs, p3_distance)
    ratios = {k: v / sum(errors[n] for n in k.split(" - ")) for k, v in pairs.items()}
    deviation: dict[str, float | None] = {
        "dof": float(max(abs(d - 1) for d in dof.values())),
        "mass_matrix": max(rel.values()) if rel else None,
        **{f"energy_{e}": energy.get(e) for e in FIRST_ORDER},
        "p3": max(ratios.values()) if len(ratios) else None,
        "reference": max(ref_ratio[e] for e in FIRST_ORDER if e in ref_ratio),
    }
    numbers: dict[str, Any] = {
        "dof": dof, "reduced_mass": mass, "mass_relative": rel, "energy_ratio": energy,
        "energy_variation_dt": drift, "energy_variation_half_dt": drift_half,
        "energy_order": order, "p3_step_error": errors, "p3_pairwise": pairs,
        "p3_ratio": ratios, "reference_px_max": ref_max, "reference_px_mean": ref_mean,
        "reference_excess_px": ref_excess, "reference_ratio": ref_ratio,
        "reference_points": {k: len(v) for k, v in ref.points.items()},
        "odd_one_out": three_way.odd_of_pairs(pairs, min(errors.values()))
        if len(pairs) == 3 else None,
    }  # fmt: skip
    return deviation, numbers


def measure(
    urdf_path: Path,
    dt: float,
    engines: tuple[str, ...],
    *,
    duration: float = bricard.DURATION,
    progress: Callable[[str], None] | None = None,
) -> Measured:
    """Each engine's matrices at the start pose and its runs at ``dt`` and ``dt / 2``."""
    say = progress or (lambda _: None)
    order = list(bricard.JOINTS)
    point = (bricard.P3_LINK, bricard.P3_OFFSET)
    matrices: dict[str, tuple[Array, Array]] = {}
    runs: dict[str, Run] = {}
    half: dict[str, Run] = {}
    for step, out in ((dt, runs), (dt / 2, half)):
        every = round(SAMPLE_EVERY / step)
        say(f"Bricard A04: Pinocchio, dt = {step:g} s")
        pin = pinocchio_loop.LoopModel(urdf_path, bricard.GRAVITY)
        if out is runs:  # the start pose's matrices do not depend on the step
            matrices["pinocchio"] = pin.matrices({}, order)
        out["pinocchio"] = pin.run(dt=step, duration=duration, every=every, point=point)
        if "mujoco" in engines:
            from psm.engines import mujoco_loop

            say(f"Bricard A04: MuJoCo, dt = {step:g} s")
            mjm = mujoco_loop.LoopModel(urdf_path, bricard.GRAVITY, step)
            if out is runs:
                matrices["mujoco"] = mjm.matrices({}, order)
            out["mujoco"] = mjm.run(duration=duration, every=every, point=point)
        say(f"Bricard A04: PyBullet, dt = {step:g} s")
        with pybullet_loop.LoopModel(urdf_path, bricard.GRAVITY, step) as pbm:
            if out is runs:
                matrices["pybullet"] = pbm.matrices({}, order)
            out["pybullet"] = pbm.run(dt=step, duration=duration, every=every, point=point)
    return Measured(matrices, runs, half)


def _detail(n: Mapping[str, Any], dt: float, mujoco: bool) -> str:
    f = ", ".join
    return (
        "IFToMM A04 (5 rods of 1 kg, 1 m, square section 0.1 m; 6 revolutes, J6 as two "
        "point closures on its axis; gravity -9.81 m/s^2 along y; 10 s from rest). "
        "DOF = nv - rank of the closure Jacobian (6 x 5, rank threshold sigma_max 6 eps): "
        + f(f"{e} {v}" for e, v in n["dof"].items())
        + "; closed-loop mass on J1's angle: "
        + f(f"{e} {v:.15g} kg m^2" for e, v in n["reduced_mass"].items())
        + f"; semi-implicit Euler at dt = {dt:g} s and {dt / 2:g} s: max |dE| "
        + f(
            f"{e} {n['energy_variation_dt'][e]:.2e} / {n['energy_variation_half_dt'][e]:.2e} J"
            for e in n["energy_variation_dt"]
        )
        + " (observed order "
        + f(f"{e} {v:.2f}" for e, v in n["energy_order"].items())
        + "; PyBullet's energy not gated: its erp position feedback dissipates against "
        "the integrator's gain, with no order in the step); "
        + "energy left after removing the first-order term, over max |dE|: "
        + f(f"{e} {v:.1e}" for e, v in n["energy_ratio"].items())
        + "; P3 step errors "
        + f(f"{e} {v:.1e} m" for e, v in n["p3_step_error"].items())
        + "; "
        + three_way.describe({"pairwise": n["p3_pairwise"], "odd_one_out": n["odd_one_out"]}, "m")
        + ("" if mujoco else f"; MuJoCo: {three_way.NOT_INSTALLED}")
        + ". Reference: the benchmark's P3, published as a plot, digitized ("
        + f(f"{v} {k}" for k, v in n["reference_points"].items())
        + " points of the black reference curves of RehabEngGroup/MBSbenchmarksInOpenSim's "
        "A04_kinematics.png, 62 px/s, 238 px/m); largest distance of a point to each "
        f"engine's curve at dt = {dt / 2:g} s "
        + f(f"{e} {v:.2f} px" for e, v in n["reference_px_max"].items())
        + "; less each curve's own step error at the point, in the same pixels: "
        + f(f"{e} {v:.2f} px" for e, v in n["reference_excess_px"].items())
        + " (gated for the first-order engines, PyBullet's reported)"
        + " (mean per component "
        + f(
            f"{e} " + "/".join(f"{d:.2f}" for d in v.values())
            for e, v in n["reference_px_mean"].items()
        )
        + " px for x/y/z)."
    )


def bricard_a04(ctx: Context) -> Record:
    gate = ctx.gates["harness.bricard"]
    dt = gate.param("time_step")
    mujoco = three_way.mujoco_installed()
    engines = ENGINES if mujoco else ("pinocchio", "pybullet")
    path = bricard.write_urdf(ctx.out_dir / "urdf" / "bricard_a04.urdf")
    measured = measure(path, dt, engines, progress=ctx.progress)
    reference = bricard.reference_p3()
    deviation, numbers = judge(measured, reference, gate_allowance(gate))
    path, rel = ctx.figure_path("harness_bricard.png")
    figures_bricard.bricard(measured.runs, measured.half, path, reference)
    detail = _detail(numbers, dt, mujoco)
    drift = numbers["energy_variation_dt"]
    values: dict[str, Any] = {e: drift.get(e) for e in ENGINES}
    return finding_record(
        gate,
        values=values,
        detail=detail,
        figure=rel,
        agreement=agreement_part(
            gate,
            deviation,
            "deviations: "
            + ", ".join(f"{k} {'-' if v is None else f'{v:.2g}'}" for k, v in deviation.items()),
        ),
        extra={
            **numbers,
            "p3_final": {e: r.point[-1].tolist() for e, r in measured.runs.items()},
            "closure_error": {e: r.closure_error for e, r in measured.runs.items()},
        },
    )
