"""``psm validate``: compute every claim, write ``results.json``, the report and figures.

Each claim is computed by the analytic model and the engines docs/claims.md names; its record
carries the values side by side, the gate from ``validation/gates.toml`` and its status.
A claim whose computation raises is recorded as failed with the error; the run goes on.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from psm.design import Design
from psm.errors import ParameterError
from psm.validation import claims_adjustment as adj
from psm.validation import claims_dynamics as dyn
from psm.validation import claims_feedforward as ffw
from psm.validation import claims_harness as har
from psm.validation import claims_kinematics as kin
from psm.validation import claims_kinetic as kin_e
from psm.validation import claims_stability as stb
from psm.validation import claims_time as tim
from psm.validation import claims_transmissibility as trn
from psm.validation import claims_workspace as ws
from psm.validation import runs
from psm.validation.context import Context
from psm.validation.gates import Record, error_record
from psm.validation.report import write_reports
from psm.workspace import AXES

ClaimFunction = Callable[[Context], Record | list[Record]]

WORKSPACE_IDS = tuple(f"workspace.{ax}_{side}_deg" for ax in AXES for side in ("min", "max"))

#: (claim ids a function produces, the function), in report order.
CLAIMS: tuple[tuple[tuple[str, ...], ClaimFunction], ...] = (
    (("kinematics.jacobian_fd",), kin.jacobian_fd),
    (("kinematics.schur_identity",), kin.schur_identity),
    (("kinematics.conditioning",), kin.conditioning),
    (("kinematics.fk_pinocchio",), kin.fk_pinocchio),
    (WORKSPACE_IDS, ws.workspace_limits),
    (("workspace.test_orientations_reachable",), ws.orientations_reachable),
    (("adjustment.error_max_deg",), adj.error_max),
    (("adjustment.fine_residual_m",), adj.fine_residual),
    (("adjustment.gradient_vs_newton",), adj.gradient_vs_newton),
    (("harness.mass_matrix_engines",), har.mass_matrix_engines),
    (("dynamics.appendix_a_ideal",), dyn.appendix_a_ideal),
    (("dynamics.appendix_a_error",), dyn.appendix_a_error),
    (("dynamics.effective_mass",), dyn.effective_mass),
    (("dynamics.exact_kinetic_energy",), kin_e.exact_kinetic_energy),
    (("transmissibility.dc_gain_db",), trn.dc_gain),
    (("transmissibility.engines_db",), trn.engines_db),
    (("transmissibility.support_mode_invariance",), trn.support_mode_invariance),
    (("transmissibility.feedthrough",), trn.feedthrough),
    (("transmissibility.mobile_base_factor",), trn.mobile_base_factor),
    (("transmissibility.plant_engines",), trn.plant_engines),
    (("dynamics.time_response_engines",), tim.time_response_engines),
    (("feedforward.ideal_exact",), ffw.ideal_exact),
    (("feedforward.max_attenuation_db",), ffw.max_attenuation),
    (("feedforward.amplification_100_700hz_db",), ffw.amplification),
    (("feedforward.rms_rejection_pct",), ffw.rms_rejection),
    (("feedforward.rms_prediction",), ffw.rms_prediction),
    (("feedforward.jitter_radius",), ffw.jitter_radius),
    (("feedforward.exact_gains",), ffw.exact_gains),
    (("feedforward.engine_floor",), ffw.engine_floor),
    (("stability.nominal_poles",), stb.nominal_poles),
    (("stability.small_gain_bound",), stb.small_gain_bound),
    (("stability.cases",), stb.stability_cases),
    (("stability.lsm_margins",), stb.lsm_margins),
    (("stability.delay_margin",), stb.delay_margin),
    (("stability.growth_rate",), stb.growth_rate),
    (("stability.map",), stb.stability_map),
    (("stability.unmodeled_mode",), stb.unmodeled_mode),
)

ENV_PACKAGES = (
    "numpy",
    "scipy",
    "matplotlib",
    "pin",
    "pybullet",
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
    return {
        "name": design.name,
        "source": design.source,
        "sha256": design.digest,
        "home_height_m": design.home_height,
        "nominal_lengths_m": [float(x) for x in design.nominal_lengths],
        "coarse_stroke_m": list(a.coarse_stroke),
        "fine_stroke_m": list(a.fine_stroke),
        "k_f_N_per_m": a.k_f,
        "c_f_N_s_per_m": a.c_f,
        "payload_kg": p.payload.mass,
        "support_module_kg": design.support_module.body.mass,
        "support_module_light_kg": design.support_module_light.body.mass,
    }


def is_reference(design: Design) -> bool:
    """True for the shipped reference design (same TOML text)."""
    from psm.design import reference_design

    return design.digest is not None and design.digest == reference_design().digest


@dataclass
class RunResult:
    records: list[Record]
    out_dir: Path
    seconds: float

    @property
    def failed(self) -> list[Record]:
        return [r for r in self.records if r.gate_failed()]


def selected(only: str | None) -> list[tuple[tuple[str, ...], ClaimFunction]]:
    if not only:
        return list(CLAIMS)
    chosen = [(ids, fn) for ids, fn in CLAIMS if any(i.startswith(only) for i in ids)]
    if not chosen:
        known = ", ".join(i for ids, _ in CLAIMS for i in ids)
        raise ParameterError("--only", only, f"matches no claim id (known: {known})")
    return chosen


def run(
    design: Design,
    out_dir: Path,
    *,
    quick: bool = False,
    only: str | None = None,
    verbose: bool = True,
) -> RunResult:
    start = time.perf_counter()
    ctx = Context(design=design, out_dir=out_dir, quick=quick, verbose=verbose)
    records: list[Record] = []
    chosen = selected(only)
    try:
        runs.prefetch(ctx, [i for ids, _ in chosen for i in ids if not only or i.startswith(only)])
        for ids, fn in chosen:
            ctx.progress(f"claim {ids[0]}" + (f" (+{len(ids) - 1} more)" if len(ids) > 1 else ""))
            t0 = time.perf_counter()
            try:
                out = fn(ctx)
                produced = out if isinstance(out, list) else [out]
            except Exception as exc:  # noqa: BLE001 - recorded as a failed gate, not hidden
                produced = [error_record(ctx.gates[i], exc) for i in ids]
            ctx.timings.setdefault("claim_seconds", {})[ids[0]] = time.perf_counter() - t0
            if only:
                produced = [r for r in produced if r.id.startswith(only)]
            records.extend(produced)
    finally:
        ctx.close()
    seconds = time.perf_counter() - start
    reference = is_reference(design)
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
        else "not checked: they are written for the reference design; paper outcomes "
        "here are findings on this design",
        "claims": [r.to_json() for r in records],
    }
    (out_dir / "results.json").write_text(json.dumps(payload, indent=2) + "\n", encoding="utf-8")
    ctx.timings["total_seconds"] = seconds
    (out_dir / "timings.json").write_text(
        json.dumps(ctx.timings, indent=2) + "\n", encoding="utf-8"
    )
    write_reports(payload, ctx.gates, out_dir)
    return result


def summary_table(result: RunResult) -> str:
    rows: list[tuple[str, ...]] = [
        ("claim", "kind", "status", "gate", "analytic", "pinocchio", "pybullet", "paper")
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
                    for s in ("analytic", "pinocchio", "pybullet")
                ),
                fmt(r.paper),
            )
        )
    widths = [max(len(row[k]) for row in rows) for k in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(row, widths, strict=True)) for row in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def main_validate(design: Design, out_dir: Path, *, quick: bool, only: str | None) -> int:
    result = run(design, out_dir, quick=quick, only=only)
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
