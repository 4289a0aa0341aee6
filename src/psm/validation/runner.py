"""``psm validate``: compute every claim, write ``results.json``, the report and figures.

Each claim is computed by the analytic model and the engines docs/claims.md names; its record
carries the values side by side, the gate from ``validation/gates.toml`` and its status.
A claim whose computation raises is recorded as failed with the error; the run goes on.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from psm.design import Design
from psm.errors import DesignError, ParameterError
from psm.model.workspace import AXES
from psm.validation import claims_adjustment as adj
from psm.validation import claims_bricard as bri
from psm.validation import claims_controllers as ctl
from psm.validation import claims_controllers_stability as cts
from psm.validation import claims_controllers_time as ctt
from psm.validation import claims_dynamics as dyn
from psm.validation import claims_feedforward as ffw
from psm.validation import claims_feedforward_time as fft
from psm.validation import claims_growth as stg
from psm.validation import claims_harness as har
from psm.validation import claims_kinematics as kin
from psm.validation import claims_kinetic as kin_e
from psm.validation import claims_limits as clm
from psm.validation import claims_map as stm
from psm.validation import claims_stability as stb
from psm.validation import claims_sweep as csw
from psm.validation import claims_time as tim
from psm.validation import claims_transmissibility as trn
from psm.validation import claims_unmodeled as stu
from psm.validation import claims_workspace as ws
from psm.validation import stability_cases as stc
from psm.validation.context import Context
from psm.validation.gates import Record, error_record
from psm.validation.report import write_reports
from psm.validation.scheduler import Ref, Scheduler, Task
from psm.validation.tasks import claim_task, forget_contexts, need_task, plan_seed
from psm.validation.work import Claim, Need

WORKSPACE_IDS = tuple(f"workspace.{ax}_{side}_deg" for ax in AXES for side in ("min", "max"))

#: Every claim, in report order, with the Needs it declares.
CLAIMS: tuple[Claim, ...] = (
    Claim(("kinematics.jacobian_fd",), kin.jacobian_fd),
    Claim(("kinematics.schur_identity",), kin.schur_identity),
    Claim(("kinematics.conditioning",), kin.conditioning),
    Claim(("kinematics.fk_pinocchio",), kin.fk_pinocchio),
    Claim(("kinematics.fk_mujoco",), kin.fk_mujoco),
    Claim(WORKSPACE_IDS, ws.workspace_limits),
    Claim(("workspace.test_orientations_reachable",), ws.orientations_reachable),
    Claim(("adjustment.error_max_deg",), adj.error_max, adj.needs),
    Claim(("adjustment.fine_residual_m",), adj.fine_residual),
    Claim(("adjustment.gradient_vs_newton",), adj.gradient_vs_newton),
    Claim(("harness.mass_matrix_engines",), har.mass_matrix_engines),
    Claim(("harness.mass_matrix_mujoco",), har.mass_matrix_mujoco),
    Claim(("harness.bricard",), bri.bricard_a04),
    Claim(("dynamics.appendix_a_ideal",), dyn.appendix_a_ideal),
    Claim(("dynamics.appendix_a_error",), dyn.appendix_a_error),
    Claim(("dynamics.effective_mass",), dyn.effective_mass),
    Claim(("dynamics.exact_kinetic_energy",), kin_e.exact_kinetic_energy),
    Claim(("transmissibility.dc_gain_db",), trn.dc_gain),
    Claim(("transmissibility.engines_db",), trn.engines_db, trn.engines_db_needs),
    Claim(("transmissibility.support_mode_invariance",), trn.support_mode_invariance),
    Claim(("transmissibility.feedthrough",), trn.feedthrough),
    Claim(("transmissibility.mobile_base_factor",), trn.mobile_base_factor),
    Claim(("transmissibility.plant_engines",), trn.plant_engines),
    Claim(("dynamics.time_response_engines",), tim.time_response_engines, tim.needs),
    Claim(("feedforward.ideal_exact",), ffw.ideal_exact),
    Claim(("feedforward.max_attenuation_db",), ffw.max_attenuation, ffw.max_attenuation_needs),
    Claim(("feedforward.amplification_100_700hz_db",), ffw.amplification, ffw.amplification_needs),
    Claim(("feedforward.rms_rejection_pct",), fft.rms_rejection, fft.table2_needs("paper")),
    Claim(("feedforward.rms_prediction",), fft.rms_prediction, fft.table2_needs("paper")),
    Claim(("feedforward.jitter_radius",), fft.jitter_radius, fft.table2_needs("paper")),
    Claim(("feedforward.exact_gains",), fft.exact_gains, fft.exact_gains_needs),
    Claim(("feedforward.engine_floor",), fft.engine_floor, fft.table2_needs("ideal")),
    Claim(("stability.nominal_poles",), stb.nominal_poles),
    Claim(("stability.small_gain_bound",), stb.small_gain_bound),
    Claim(("stability.cases",), stb.stability_cases, stb.cases_needs),
    Claim(("stability.lsm_margins",), stb.lsm_margins),
    Claim(("stability.delay_margin",), stb.delay_margin),
    Claim(("stability.growth_rate",), stg.growth_rate, stc.growth_needs),
    Claim(("stability.map",), stm.stability_map, stm.map_needs),
    Claim(("stability.unmodeled_mode",), stu.unmodeled_mode, stu.unmodeled_needs),
    Claim((csw.ID,), csw.yield_quick, csw.needs),
    Claim(("controllers.transmissibility",), ctl.transmissibility),
    Claim(("controllers.rms_rejection_pct",), ctl.rms_rejection),
    Claim(("controllers.compliance",), ctl.compliance),
    Claim(("controllers.stability",), cts.stability),
    Claim((ctt.ID,), ctt.time_domain, ctt.needs),
    Claim((clm.ID,), clm.limits_claim, clm.needs),
)

ENV_PACKAGES = (
    "numpy",
    "scipy",
    "matplotlib",
    "pin",
    "pybullet",
    "mujoco",
    "yourdfpy",
    "example-robot-data",
    "lxml",
    "psm",
)


def environment() -> dict[str, str]:
    env = {"python": platform.python_version()}
    for name in ENV_PACKAGES:
        try:
            env[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            env[name] = "not installed"
    return env


def design_summary(design: Design) -> dict[str, Any]:
    a = design.actuators
    p = design.parts
    # a user's controller (psm.control.user) in place of the paper's: said in the record
    user = {} if design.control.controller is None else {"controller": design.control.controller}
    return {
        "name": design.name,
        "source": design.source,
        "sha256": own_digest(design),
        "home_height_m": design.home_height,
        "nominal_lengths_m": [float(x) for x in design.nominal_lengths],
        "coarse_stroke_m": list(a.coarse_stroke),
        "fine_stroke_m": list(a.fine_stroke),
        "k_f_N_per_m": a.k_f,
        "c_f_N_s_per_m": a.c_f,
        "payload_kg": p.payload.mass,
        "support_module_kg": design.support_module.body.mass,
        "support_module_light_kg": design.support_module_light.body.mass,
        **user,
    }


def own_digest(design: Design) -> str | None:
    """sha256 of the TOML text ``design`` was read from, if that text still describes it;
    None for a design built in code or derived with ``dataclasses.replace`` (which keeps
    its origin's digest and text: reporting them would name the wrong file)."""
    from psm.design import loads_design

    if design.digest is None or design.text is None:
        return None
    return design.digest if loads_design(design.text).content_hash == design.content_hash else None


def is_reference(design: Design) -> bool:
    """True for the shipped reference design: the same content (every number, name and
    text), not merely the same origin (a design derived from it in code is not it)."""
    from psm.design import reference_design

    return design.content_hash == reference_design().content_hash


@dataclass
class RunResult:
    records: list[Record]
    out_dir: Path
    seconds: float

    @property
    def failed(self) -> list[Record]:
        return [r for r in self.records if r.gate_failed()]


def selected(only: str | None) -> list[Claim]:
    if not only:
        return list(CLAIMS)
    chosen = [c for c in CLAIMS if any(i.startswith(only) for i in c.ids)]
    if not chosen:
        known = ", ".join(i for c in CLAIMS for i in c.ids)
        raise ParameterError("--only", only, f"matches no claim id (known: {known})")
    return chosen


def check_validatable(design: Design) -> None:
    """Refuse a design psm validate cannot judge: one with a ``[payload_mode]``. The
    analytic model reads ``parts.payload`` as one rigid body (the mode's stiff limit) while
    the URDF and the engines carry the mode, so every analytic-against-engine gate would
    measure the mode (4.9 dB of G_P on the shipped mirror variant), not our code."""
    if design.payload_mode is not None:
        raise DesignError(
            "payload_mode",
            design.payload_mode.name,
            "psm validate compares the analytic model, which has no payload mode (it reads "
            "parts.payload as one rigid body), with the engines, which carry it: validate "
            "the design without its [payload_mode] table (stability.unmodeled_mode studies "
            "the shipped mirror variant's mode; psm sweep and psm export take the design "
            "as it is)",
        )


def _seed_value(seed: bytes) -> bytes:
    """The plan's memoized results (:func:`psm.validation.tasks.plan_seed`), a task's
    result so that each worker fetches them once."""
    return seed


def _run_graph(
    plan: Context, s: Scheduler, chosen: list[Claim], start: float
) -> tuple[list[Any], dict[str, Any]]:
    """Submit every claim with its Needs (each Need once, by its key) and wait for them:
    a claim's output, or the error that stopped it (its own, a Need's, or its plan's)."""

    def submit(need: Need, urgent: bool = False) -> Ref:
        deps = tuple(submit(d, urgent) for d in need.deps)
        task = Task(need.kind, need_task, (plan.config, need, *deps), need.label)
        return s.submit(task, urgent=urgent)

    # a plan that reads a result waits for it: it goes before what is queued
    plan.planner = lambda need: s.value(submit(need, urgent=True))
    pending: list[Ref | Exception] = []
    plan_cpu = time.thread_time()
    planned: list[tuple[Claim, tuple[Need, ...], list[Ref]] | Exception] = []
    for claim in chosen:
        try:
            needs = tuple(claim.needs(plan)) if claim.needs is not None else ()
        except Exception as exc:  # noqa: BLE001 - the claim's failure, recorded
            planned.append(exc)
            continue
        planned.append((claim, needs, [submit(n) for n in needs]))
    # the analytic results the plan computed (cases, predictions, margins), shipped once
    # to each worker instead of computed again there; the claims go after the plan
    seed = s.submit(Task("plan", _seed_value, (plan_seed(plan),), "the plan's results"))
    for item in planned:
        if isinstance(item, Exception):
            pending.append(item)
            continue
        claim, needs, refs = item
        args = (plan.config, claim.ids, claim.compute, needs, seed, *refs)
        pending.append(s.submit(Task("claim", claim_task, args, claim.ids[0])))
    plan_cpu = time.thread_time() - plan_cpu  # this thread's: planning (and waits)
    wait_cpu = time.thread_time()
    done = iter(s.values([p for p in pending if isinstance(p, Ref)]))
    outputs = [p if isinstance(p, Exception) else next(done) for p in pending]
    report = s.report(time.perf_counter() - start)
    report["client_plan_thread_cpu_seconds"] = plan_cpu
    report["client_wait_thread_cpu_seconds"] = time.thread_time() - wait_cpu
    return outputs, report


def run(
    design: Design,
    out_dir: Path,
    *,
    quick: bool = False,
    only: str | None = None,
    verbose: bool = True,
    workers: int | None = None,
    address: str | None = None,
) -> RunResult:
    """Every selected claim as a task of one graph with the Needs it declares, run by
    :class:`~psm.validation.scheduler.Scheduler` (``workers=0``: in this process;
    ``workers=N``: a local cluster of N processes, default one per core; ``address``: an
    existing Dask cluster). Writes results.json, timings.json, the reports and figures."""
    from threadpoolctl import threadpool_limits

    check_validatable(design)
    start = time.perf_counter()
    cpu0 = os.times()
    main0 = time.thread_time()
    plan = Context(design=design, out_dir=out_dir, quick=quick, verbose=verbose, mode="plan")
    chosen = selected(only)
    with threadpool_limits(limits=1), Scheduler(workers, address, verbose) as s:
        try:
            outputs, timings = _run_graph(plan, s, chosen, start)
        finally:
            forget_contexts()
    records: list[Record] = []
    for claim, out in zip(chosen, outputs, strict=True):
        if isinstance(out, Exception):
            produced = [error_record(plan.gates[i], out) for i in claim.ids]
        else:
            for name, data in out.figures.items():
                (plan.figures_dir / name).write_bytes(data)
            produced = out.records
            timings.setdefault("claim_seconds", {})[claim.ids[0]] = out.seconds
            timings.update(out.timings)
        if only:
            produced = [r for r in produced if r.id.startswith(only)]
        records.extend(produced)
    seconds = time.perf_counter() - start
    # expected outcomes are the paper's controller's: a user's controller is a finding
    reference = is_reference(design) and design.control.controller is None
    if not reference:  # expected outcomes and calibration targets are the reference's
        for r in records:
            r.expected = None
            r.calibration_target = False
    result = RunResult(records=records, out_dir=out_dir, seconds=seconds)
    payload = {
        "design": design_summary(design),
        "environment": environment(),
        "mode": "quick" if quick else "full",
        "expected_outcomes": "checked (reference design)"
        if reference
        else "not checked: they are written for the reference design and the paper's "
        "controller; paper outcomes here are findings on this design and controller",
        "claims": [r.to_json() for r in records],
    }
    (out_dir / "results.json").write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    timings["total_seconds"] = seconds
    # this process's own CPU (planning, the client, in-process tasks) beside the workers'
    cpu1 = os.times()
    timings["client_cpu_seconds"] = (cpu1.user - cpu0.user) + (cpu1.system - cpu0.system)
    # of it, this (main) thread's; the rest is the other threads' (the local cluster's
    # scheduler and the client's communication)
    timings["client_main_thread_cpu_seconds"] = time.thread_time() - main0
    if workers != 0 or address is not None:  # the plan's own memoized results, here
        from psm.validation import work

        timings["client_memo_misses"] = dict(work.MEMO_MISSES)
        timings["client_memo_cpu"] = dict(work.MEMO_CPU)
    (out_dir / "timings.json").write_text(json.dumps(timings, indent=2) + "\n", encoding="utf-8")
    write_reports(payload, plan.gates, out_dir)
    return result


def summary_table(result: RunResult) -> str:
    rows: list[tuple[str, ...]] = [
        ("claim", "kind", "status", "gate", "analytic", "pinocchio", "pybullet", "mujoco", "paper")
    ]
    for r in result.records:

        def fmt(x: Any) -> str:
            if isinstance(x, float):
                return f"{x:.4g}"
            return "" if x is None else str(x)[:24]

        status = r.status
        if r.agreement is not None:
            status += f" / agreement {r.agreement.get('status')}"
        rows.append(
            (
                r.id,
                r.kind,
                status,
                "FAIL" if r.gate_failed() else "ok",
                *(
                    "reference" if r.reference == s else fmt(r.values.get(s))
                    for s in ("analytic", "pinocchio", "pybullet", "mujoco")
                ),
                fmt(r.paper),
            )
        )
    widths = [max(len(row[k]) for row in rows) for k in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def main_validate(
    design: Design,
    out_dir: Path,
    *,
    quick: bool,
    only: str | None,
    workers: int | None = None,
    address: str | None = None,
) -> int:
    result = run(design, out_dir, quick=quick, only=only, workers=workers, address=address)
    print(summary_table(result))
    failed = result.failed
    print(
        f"\n{len(result.records)} claims in {result.seconds:.1f} s; results in "
        f"{out_dir / 'results.json'}, report in {out_dir / 'report.html'}"
    )
    if failed:
        print(f"{len(failed)} gate(s) failed:", file=sys.stderr)
        for r in failed:
            print(f"  {r.id}: {r.gate_reason()}", file=sys.stderr)
        return 1
    return 0
