"""``sweep.yield_quick``: a small tolerance sweep of the run's design inside ``psm validate``.

The design's tolerances (:func:`inputs`: the shipped ones of ``reference`` and ``mirror``,
a ``<stem>-tolerances.toml`` beside a user's design file, or else the reference's
manufacturing tolerances applied to the design) are swept with :data:`SAMPLES`
scrambled Sobol' points (seed :data:`SEED`; :data:`QUICK_SAMPLES` in a quick run), cut into
chunks of :data:`CHUNK` samples, each chunk one Need of the graph
(:func:`psm.validation.sweep_run.sweep_chunk`: the worker draws its own points from the seed
and the index). The finding: the yield of every spec at once (the value), each spec's
yield with its exact 95 % interval
(:func:`psm.validation.sweep_stats.yields`) and the tolerance that drives the flown
controller's largest attenuation most (the largest ``|Spearman rho|`` of a tolerance's
coordinate with that metric over the samples, ``scipy.stats.spearmanr``; a ranking of
this few samples, its p-value beside it; ``psm sweep`` ranks with Sobol' indices).

The agreement part: the sample with the smallest attenuation of the flown controller is
built as its own URDF and linearized by Pinocchio at the adjustment's pose for (0, 0, 0)
deg; its ``G_P`` singular values on the transmissibility claims' grid are compared with
the sweep's exact model of that sample (:func:`psm.sweep.metrics.exact_plant`, no URDF),
in dB, with the gate of ``transmissibility.engines_db``'s analytic-vs-Pinocchio part (the
same two paths, on a drawn design instead of the nominal one).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import stats

from psm.design import content_hash
from psm.design.reader import loads_design, shipped_design_text
from psm.design.tolerances import (
    SHIPPED_TOLERANCES,
    loads_tolerances,
    shipped_tolerances_text,
)
from psm.engines import pinocchio_dynamics as pd
from psm.errors import PsmError
from psm.model import transmissibility as tr
from psm.paper import FEEDFORWARD_MAX_ATTENUATION_DB
from psm.sweep import metrics as sm
from psm.validation import sweep_run, sweep_stats
from psm.validation.claims_transmissibility import grid
from psm.validation.context import Context
from psm.validation.dynamics_cases import pose_case, state_space
from psm.validation.gates import Record, agreement_part, finding_record
from psm.validation.work import Need, memoized

Array = NDArray[np.float64]

ID = "sweep.yield_quick"

#: Sobol' samples of the full and of the quick run (a power of two keeps the sequence's
#: balance); seed of the scrambling; samples per chunk (one Need each).
SAMPLES = 256
QUICK_SAMPLES = 32
SEED = 0
CHUNK = 8

#: The orientation [deg] of the agreement part.
RPY = (0.0, 0.0, 0.0)

#: The metric whose worst sample gets the agreement part, and whose driver is reported.
METRIC = "flown.max_attenuation_db"


@dataclass(frozen=True)
class Inputs:
    """What the claim sweeps: the design's TOML text, the tolerance file's text and where
    that came from (``label``, in the record); or, when there is nothing to sweep,
    ``reason`` (and empty texts)."""

    label: str
    design_text: str = ""
    tolerances_text: str = ""
    reason: str = ""


def _design_text(ctx: Context) -> str | None:
    """The run's design as TOML text: the text it was read from (a file, a generated or a
    shipped design) if it still describes this design, else None (a design derived in
    code, whose text is its origin's)."""
    text = ctx.design.text
    if text is None or content_hash(loads_design(text)) != content_hash(ctx.design):
        return None
    return text


def _beside(ctx: Context) -> Path | None:
    """``<stem>-tolerances.toml`` beside the design file, when the design came from one."""
    source = ctx.design.source
    if not source or source.startswith("psm"):
        return None
    path = Path(source)
    near = path.with_name(f"{path.stem}-tolerances.toml")
    return near if near.is_file() else None


@memoized
def inputs(ctx: Context) -> Inputs:
    """The tolerances this run sweeps, in this order: the shipped ones of a shipped design
    (``reference``, ``mirror``) whose content is the run's; a tolerance file beside the
    design file (``<stem>-tolerances.toml``); otherwise the reference's manufacturing
    tolerances applied to this design (every one names a field by its dotted path, as a
    fraction of the nominal value or in SI units, so they apply to any design with the
    reference's leg and array-joint names). Nothing is swept when the design has no text
    (derived in code) or the reference's tolerances name a field it lacks: ``reason``
    says which."""
    want = content_hash(ctx.design)
    for name in SHIPPED_TOLERANCES:
        text = shipped_design_text(name)
        if content_hash(loads_design(text)) == want:
            return Inputs(f"the {name} tolerances", text, shipped_tolerances_text(name))
    design_text = _design_text(ctx)
    if design_text is None:
        return Inputs("none", reason="the design was derived in code: no TOML text to sweep")
    near = _beside(ctx)
    if near is not None:
        return Inputs(str(near), design_text, near.read_text(encoding="utf-8"))
    label = "the reference's tolerances applied to this design"
    tol_text = shipped_tolerances_text("reference")
    try:
        loads_tolerances(tol_text, design_text, source=label)
    except PsmError as exc:
        return Inputs("none", reason=f"the reference's tolerances do not apply: {exc}")
    return Inputs(label, design_text, tol_text)


def files(ctx: Context) -> tuple[str, str, str] | None:
    """(label, design text, tolerance text) of what the claim sweeps (:func:`inputs`),
    None when there is nothing to sweep."""
    found = inputs(ctx)
    if found.reason:
        return None
    return found.label, found.design_text, found.tolerances_text


def plan(ctx: Context) -> sweep_run.Plan:
    return sweep_run.Plan("main", "sobol", SEED, QUICK_SAMPLES if ctx.quick else SAMPLES)


def _chunk(ctx: Context, indices: tuple[int, ...]) -> list[dict[str, Any]]:
    found = files(ctx)
    if found is None:
        raise ValueError(f"nothing to sweep: {inputs(ctx).reason}")
    name, design_text, tol_text = found
    return sweep_run.sweep_chunk(design_text, tol_text, name, plan(ctx), indices)


def _nominal(ctx: Context) -> dict[str, Any]:
    found = files(ctx)
    if found is None:
        raise ValueError(f"nothing to sweep: {inputs(ctx).reason}")
    name, design_text, tol_text = found
    return sweep_run.nominal_row(design_text, tol_text, name)


def chunk_needs(ctx: Context) -> list[Need]:
    return [Need("analytic", _chunk, (idx,), f"sweep samples {idx[0]}-{idx[-1]}")
            for idx in sweep_run.chunks(plan(ctx).size, CHUNK)]  # fmt: skip


def nominal_need() -> Need:
    return Need("analytic", _nominal, (), "sweep nominal sample")


def _sample_pinocchio(ctx: Context, index: int) -> dict[str, Array]:
    """``G_P``'s singular values of sample ``index`` from the sweep's exact model and
    from Pinocchio's linearization of its generated URDF, on :func:`grid`."""
    found = files(ctx)
    if found is None:
        raise ValueError(f"nothing to sweep: {inputs(ctx).reason}")
    name, design_text, tol_text = found
    tol, _ = sweep_run.prepared(design_text, tol_text, name)
    u = sweep_run.plan_points(plan(ctx), tol.dimension, [index])[0]
    design = tol.design(tol.draw(u))
    f = grid(ctx)
    case = pose_case(ctx, design, RPY, tag=f"sweep{index}")
    sv_pin = tr.singular_values(pd.transmissibility(state_space(ctx, case), f))
    sv_sweep = tr.singular_values(tr.g_p(sm.exact_plant(design, RPY), f))
    return {"freq": f, "sweep": sv_sweep, "pinocchio": sv_pin}


def pinocchio_need(index: int) -> Need:
    return Need("pinocchio", _sample_pinocchio, (index,), f"sweep sample {index} in Pinocchio")


def rows(ctx: Context) -> list[dict[str, Any]]:
    return [r for n in chunk_needs(ctx) for r in ctx.result(n)]


def worst(rows_: list[dict[str, Any]]) -> int:
    """The sample with the smallest :data:`METRIC` among those computed."""
    ok = [r for r in rows_ if r.get("status") == "ok"]
    if not ok:
        raise ValueError("no sample of the sweep was computed")
    return int(min(ok, key=lambda r: float(r[METRIC]))["sample"])


def needs(ctx: Context) -> list[Need]:
    """The chunks, the nominal sample, and Pinocchio on the worst sample (chosen from the
    chunks' rows, so planned once they are made); nothing for a design without tolerances."""
    if files(ctx) is None:
        return []
    first = [*chunk_needs(ctx), nominal_need()]
    return [*first, pinocchio_need(worst(rows(ctx)))]


def driver(rows_: list[dict[str, Any]], names: list[str]) -> dict[str, Any]:
    """The tolerance whose drawn value has the largest ``|Spearman rho|`` with
    :data:`METRIC` over the computed samples."""
    ok = [r for r in rows_ if r.get("status") == "ok"]
    y = np.array([float(r[METRIC]) for r in ok])
    best: dict[str, Any] = {"parameter": None, "spearman_rho": 0.0, "p_value": 1.0}
    for name in names:
        x = np.array([float(r[name]) for r in ok])
        if np.ptp(x) == 0.0:
            continue
        res = stats.spearmanr(x, y)
        rho = float(res.statistic)
        if np.isfinite(rho) and abs(rho) > abs(best["spearman_rho"]):
            best = {"parameter": name, "spearman_rho": rho, "p_value": float(res.pvalue)}
    return best


def figure(values: Array, redesigned: Array, nominal: float, worst_db: float, path: Any) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for v, label in ((values, "flown (nominal Appendix A gains)"),
                     (redesigned, "redesigned (each sample's exact gains)")):  # fmt: skip
        s = np.sort(v[np.isfinite(v)])
        ax.step(s, np.arange(1, s.size + 1) / s.size, where="post", label=f"analytic, {label}")
    ax.axvline(FEEDFORWARD_MAX_ATTENUATION_DB, color="k", ls="--",
               label=f"paper's spec, {FEEDFORWARD_MAX_ATTENUATION_DB:g} dB")  # fmt: skip
    ax.axvline(nominal, color="C2", ls=":", label=f"nominal design, {nominal:.1f} dB")
    ax.plot([worst_db], [1.0 / max(values.size, 1)], "o", color="C3",
            label="worst sample (its URDF checked in Pinocchio)")  # fmt: skip
    ax.set_xlabel("largest attenuation at (0, 0, 0) deg [dB]")
    ax.set_ylabel("fraction of samples at or below")
    ax.set_title(f"Sobol' sweep of the design's tolerances, {values.size} samples")
    ax.legend(fontsize=7, loc="lower right")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def yield_quick(ctx: Context) -> Record:
    gate = ctx.gates[ID]
    found = files(ctx)
    if found is None:
        return finding_record(
            gate, values={}, detail=f"nothing swept: {inputs(ctx).reason}",
            agreement=agreement_part(gate, {"pinocchio": None}, "nothing swept"),
        )  # fmt: skip
    name, design_text, tol_text = found
    tol, _ = sweep_run.prepared(design_text, tol_text, name)
    rs = rows(ctx)
    nominal = ctx.result(nominal_need())
    index = worst(rs)
    pin = ctx.result(pinocchio_need(index))
    deviation = float(np.max(np.abs(tr.db(pin["sweep"]) - tr.db(pin["pinocchio"]))))
    ys = sweep_stats.yields(rs)
    top = driver(rs, tol.names)
    flown = sweep_stats.ok_values(rs, METRIC)
    redesigned = sweep_stats.ok_values(rs, "redesigned.max_attenuation_db")
    worst_row = next(r for r in rs if r["sample"] == index)
    path, rel = ctx.figure_path("sweep_yield_quick.png")
    figure(flown, redesigned, float(nominal[METRIC]), float(worst_row[METRIC]), path)
    failures = len(rs) - flown.size
    att = ys["attenuation_50db"]
    detail = (
        f"{len(rs)} Sobol' samples of {name} (seed {SEED}): "
        f"{FEEDFORWARD_MAX_ATTENUATION_DB:g} dB yield {att['yield']:.2f} "
        f"[{att['low']:.2f}, {att['high']:.2f}], every spec {ys['all']['yield']:.2f}; "
        f"top driver of the attenuation {top['parameter']} (rho {top['spearman_rho']:.2f}); "
        f"worst sample {index} ({float(worst_row[METRIC]):.1f} dB) in Pinocchio "
        f"within {deviation:.1e} dB"
    )
    return finding_record(
        gate,
        values={"analytic": ys["all"]["yield"]},
        detail=detail,
        figure=rel,
        agreement=agreement_part(
            gate,
            {"pinocchio": deviation},
            f"G_P singular values of sample {index}: the sweep's exact model against "
            f"Pinocchio's linearization of its URDF, largest |difference| {deviation:.2e} dB "
            f"over {pin['freq'].size} points",
        ),
        extra={
            "yields": ys,
            "top_driver": top,
            "samples": len(rs),
            "failed_samples": failures,
            "nominal_attenuation_db": float(nominal[METRIC]),
            "median_attenuation_db": float(np.median(flown)) if flown.size else None,
            "median_redesigned_attenuation_db": (
                float(np.median(redesigned)) if redesigned.size else None
            ),
            "worst_sample": index,
            "worst_attenuation_db": float(worst_row[METRIC]),
            "tolerances": name,
            "method": "sobol",
            "seed": SEED,
            "chunk": CHUNK,
        },
    )
