"""Claim ``dynamics.time_response_engines``: one seeded support-wrench history in PyBullet,
the Pinocchio simulator and Pinocchio's linearization, compared as time histories.

The frequency-domain identification of ``transmissibility.engines_db`` can judge PyBullet
only where its coherence is high (from ~10 Hz); this comparison covers every frequency,
the suspension resonances included. The reference is the linearization driven by the
same wrench and discretized exactly (zero-order hold). For each engine and each group of
outputs (platform rotation, platform rotation relative to the base, base translation,
base rotation) the normalized RMS difference ``||y_engine - y_ref|| / ||y_ref||`` over the
record must stay within a bound made of three parts, each computed, none fitted:

- ``D``, the integrator: the same linear model stepped by the engines' semi-implicit
  Euler against its exact solution (a half-step shift of positions, ``~ w dt / 2``);
- ``N``, the amplitude-dependent part of the response, which a linearization drops:
  measured with the Pinocchio simulator as ``y(A) - y(a A) / a`` over ``1 - a``, from a
  second run at ``a`` = 1 % of the amplitude (quadratic terms fall by ``a`` there;
  ``small_amplitude`` in gates.toml);
- ``K``, the engine's closure bound (the largest closure error the adapter accepts)
  turned into a rotation over the smallest platform joint radius, relative to the RMS of
  the platform groups (closures do not move the base).

By the triangle inequality ``||y_e - y_ref|| <= D + N + K`` (relative). ``N`` comes from
the Pinocchio simulator, so an error of that simulator which grew with the amplitude
would pass as nonlinearity within its own bound; what rules this out is PyBullet: the
engines differ by a fraction of ``N`` (reported as ``shared_nonlinear_fraction``), so
PyBullet has the same amplitude-dependent part. The two engines
against each other carry no ``D`` (the same integrator): their difference is bounded by
their closure terms and, where one of them treats a second-order term (gyroscopic,
the moving direction of the force) differently, by ``N``. Every bound is reported
with the deviation; the gate is on the largest ratio of deviation to bound.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import signal

from psm.paper import TEST_ORIENTATIONS_DEG
from psm.signals.timedomain import TimeHistory
from psm.validation import figures, figures_time, runs, three_way
from psm.validation.context import Context
from psm.validation.gates import Record, agreement_record
from psm.validation.work import Need

Array = NDArray[np.float64]

#: Output groups: (from an engine's history, from the linear run, a platform group).
GROUPS: dict[str, tuple[Callable[[Any], Array], bool]] = {
    "platform": (lambda h: h.platform, True),
    "relative platform": (lambda h: h.relative_platform, True),
    "base translation": (lambda h: h.base[:, :3], False),
    "base rotation": (lambda h: h.base[:, 3:], False),
}
ENGINES = ("pinocchio", "pybullet")


def engines() -> tuple[str, ...]:
    """The engines compared: Pinocchio, PyBullet and MuJoCo when it is installed."""
    return (*ENGINES, "mujoco") if three_way.mujoco_installed() else ENGINES


def nrms(a: Array, b: Array) -> float:
    """``||a - b|| / ||b||`` over every sample and channel."""
    return float(np.sqrt(np.sum((a - b) ** 2) / np.sum(b**2)))


def closure_bounds() -> dict[str, float]:
    """The largest closure error [m] each engine's time-domain run accepts."""
    from psm.engines.pinocchio_sim import CLOSURE_BOUND as PINOCCHIO
    from psm.engines.pybullet import CLOSURE_BOUND as PYBULLET

    out = {"pinocchio": PINOCCHIO, "pybullet": PYBULLET}
    if three_way.mujoco_installed():
        from psm.engines.mujoco import RUN_CLOSURE_BOUND

        out["mujoco"] = RUN_CLOSURE_BOUND
    return out


def softness() -> float:
    """MuJoCo's soft closures realize a share ``d`` (solimp) of each reference
    acceleration: its reduced dynamics are off by at most ``1 - d`` relative (a mode
    shift measured at 2e-5 of the frequency, tests/test_mujoco.py)."""
    from psm.engines.mujoco import SOLIMP

    return 1.0 - SOLIMP[0]


def orientations(ctx: Context) -> tuple[tuple[float, float, float], ...]:
    return TEST_ORIENTATIONS_DEG[:1] if ctx.quick else TEST_ORIENTATIONS_DEG


def needs(ctx: Context) -> list[Need]:
    """Per orientation both engines' passive runs, Pinocchio's at the small amplitude, the
    linearization by both methods; each engine's noise floor."""
    out: list[Need] = []
    for rpy in orientations(ctx):
        out += [runs.passive(ctx, e, rpy) for e in engines()]
        out += [runs.pinocchio_small(ctx, rpy)]
        out += [runs.linear(ctx, rpy, m) for m in ("zoh", "semi-implicit euler")]
    return out + [runs.noise_floor(ctx, e) for e in runs.ENGINES]


def compare(ctx: Context, rpy_deg: tuple[float, float, float]) -> dict[str, dict[str, float]]:
    """Per output group: deviations, bounds and their parts (module docstring)."""
    ref = runs.linear_run(ctx, rpy_deg, "zoh")
    euler = runs.linear_run(ctx, rpy_deg, "semi-implicit euler")
    hist: dict[str, TimeHistory] = {e: runs.passive_run(ctx, e, rpy_deg) for e in engines()}
    small = runs.pinocchio_small_run(ctx, rpy_deg)
    a = runs.small_amplitude(ctx)
    radius = float(np.min(np.linalg.norm(ctx.design.platform_points, axis=1)))
    closure = closure_bounds()
    out = {}
    for group, (get, is_platform) in GROUPS.items():
        y_ref = get(ref)
        rms = float(np.sqrt(np.mean(np.sum(y_ref**2, axis=1))))
        nonlinear = get(hist["pinocchio"]) - get(small) / a
        row = {
            "rms": rms,
            "D": nrms(get(euler), y_ref),
            "N": float(np.sqrt(np.sum(nonlinear**2) / np.sum(y_ref**2))) / (1.0 - a),
        }
        for e in hist:
            row[f"K_{e}"] = closure[e] / radius / rms if is_platform else 0.0
            if e == "mujoco":
                row["S_mujoco"] = softness()
            row[f"dev_{e}"] = nrms(get(hist[e]), y_ref)
            row[f"bound_{e}"] = row["D"] + row["N"] + row[f"K_{e}"] + row.get(f"S_{e}", 0.0)
            row[f"ratio_{e}"] = row[f"dev_{e}"] / row[f"bound_{e}"]
        if "mujoco" in hist:  # MuJoCo against Pinocchio: the same integrator
            row["dev_mujoco_pinocchio"] = nrms(get(hist["mujoco"]), get(hist["pinocchio"]))
            row["bound_mujoco_pinocchio"] = (
                row["N"] + row["K_mujoco"] + row["K_pinocchio"] + row["S_mujoco"]
            )
            row["ratio_mujoco_pinocchio"] = (
                row["dev_mujoco_pinocchio"] / row["bound_mujoco_pinocchio"]
            )
            row["dev_mujoco_pybullet"] = nrms(get(hist["mujoco"]), get(hist["pybullet"]))
        row["dev_pybullet_pinocchio"] = nrms(get(hist["pybullet"]), get(hist["pinocchio"]))
        row["bound_pybullet_pinocchio"] = row["N"] + row["K_pybullet"] + row["K_pinocchio"]
        row["ratio_pybullet_pinocchio"] = (
            row["dev_pybullet_pinocchio"] / row["bound_pybullet_pinocchio"]
        )
        out[group] = row
    return out


def _figure_row(ctx: Context, rpy_deg: tuple[float, float, float]) -> figures_time.TimeResponseRow:
    ref = runs.linear_run(ctx, rpy_deg, "zoh")
    euler = runs.linear_run(ctx, rpy_deg, "semi-implicit euler")
    p, b = runs.pinocchio_run(ctx, rpy_deg), runs.pybullet_run(ctx, rpy_deg)
    small = runs.pinocchio_small_run(ctx, rpy_deg)
    sources: list[tuple[str, Any]] = [("analytic", ref), ("pinocchio", p), ("pybullet", b)]
    if "mujoco" in engines():
        sources.append(("mujoco", runs.passive_run(ctx, "mujoco", rpy_deg)))
    rel = {s: h.relative_platform[:, 0] for s, h in sources}
    base = {s: h.base[:, 0] for s, h in sources}
    n = p.samples
    fs = 1.0 / p.dt
    nperseg = min(n, round(fs))

    def asd(x: Array) -> Array:
        _, s = signal.welch(x, fs=fs, nperseg=nperseg)
        return np.asarray(np.sqrt(s[1:]))

    freq = signal.welch(rel["analytic"], fs=fs, nperseg=nperseg)[0][1:]
    nonlinear = p.relative_platform[:, 0] - small.relative_platform[:, 0] / runs.small_amplitude(
        ctx
    )
    pin_c, pyb_c = figures.STYLE["pinocchio"]["color"], figures.STYLE["pybullet"]["color"]
    euler_rel = euler.relative_platform[:, 0]
    spectrum = figures_time.Spectrum
    spectra = (
        spectrum("reference signal", asd(rel["analytic"]), "0.2", linewidth=2.0),
        spectrum("Pinocchio - reference", asd(rel["pinocchio"] - rel["analytic"]), pin_c),
        spectrum("PyBullet - reference", asd(rel["pybullet"] - rel["analytic"]), pyb_c, "--"),
        spectrum(
            "D: integrator (semi-implicit Euler - exact)",
            asd(euler_rel - rel["analytic"]),
            "#9467bd",
            ":",
        ),
        spectrum("N: amplitude-dependent part", asd(nonlinear), "#8c564b", "-."),
        spectrum(
            "PyBullet - Pinocchio",
            asd(rel["pybullet"] - rel["pinocchio"]),
            "#d62728",
            linewidth=0.8,
        ),
    ) + (
        (
            spectrum(
                "MuJoCo - Pinocchio",
                asd(rel["mujoco"] - rel["pinocchio"]),
                figures.STYLE["mujoco"]["color"],
                "--",
                linewidth=0.8,
            ),
        )
        if "mujoco" in rel
        else ()
    )
    mid = n // 2
    return figures_time.TimeResponseRow(
        title=f"{rpy_deg} deg",
        t_s=p.t,
        window=slice(mid, min(n, mid + round(0.5 * fs))),
        relative_rad=rel,
        base_m=base,
        asd_freq_hz=freq,
        spectra=spectra,
    )


def _floors(ctx: Context) -> dict[str, dict[str, float]]:
    out = {}
    for engine, h in runs.noise_floors(ctx).items():
        out[engine] = {
            "platform_rms_rad": float(np.sqrt(np.mean(h.platform**2))),
            "platform_max_rad": float(np.max(np.abs(h.platform))),
            "relative_rms_rad": float(np.sqrt(np.mean(h.relative_platform**2))),
            "seconds": h.duration,
        }
    return out


def _mujoco_part(
    ctx: Context, per: dict[str, dict[str, dict[str, float]]], worst: dict[str, float]
) -> dict[str, Any]:
    """MuJoCo's share of the record: its detail, closure, integrator and the three-way
    comparison of the engines (worst normalized RMS difference of each pair over every
    orientation and group; odd one out above the smallest N)."""
    if "mujoco" not in engines():
        return {"detail": three_way.NOT_INSTALLED, "three_way": None, "closure": {},
                "integrator": {}}  # fmt: skip
    rows = [row for groups in per.values() for row in groups.values()]
    pairs = {
        "pinocchio - pybullet": max(r["dev_pybullet_pinocchio"] for r in rows),
        "pinocchio - mujoco": max(r["dev_mujoco_pinocchio"] for r in rows),
        "pybullet - mujoco": max(r["dev_mujoco_pybullet"] for r in rows),
    }
    floor = min(r["N"] for r in rows)
    three = {"pairwise": pairs, "odd_one_out": three_way.odd_of_pairs(pairs, floor)}
    runs_m = [runs.passive_run(ctx, "mujoco", r) for r in orientations(ctx)]
    return {
        "detail": f"{runs_m[0].describe()}: largest ratio to its bound (D + N + K + S, S = "
        f"1 - d = {softness():.0e} for the soft closures) {worst['mujoco']:.2f}, against "
        f"Pinocchio {worst['mujoco_pinocchio']:.1e}; " + three_way.describe(three, ""),
        "three_way": three,
        "closure": {"mujoco": max(h.closure_error for h in runs_m)},
        "integrator": {"mujoco": runs_m[0].integrator},
    }


def time_response_engines(ctx: Context) -> Record:
    gate = ctx.gates["dynamics.time_response_engines"]
    per = {str(rpy): compare(ctx, rpy) for rpy in orientations(ctx)}
    worst = {
        key: max(row[f"ratio_{key}"] for groups in per.values() for row in groups.values())
        for key in (*engines(), "pybullet_pinocchio")
        + (("mujoco_pinocchio",) if "mujoco" in engines() else ())
    }
    shared = max(
        row["dev_pybullet_pinocchio"] / row["N"]
        for groups in per.values()
        for row in groups.values()
    )
    floors = _floors(ctx)
    path, figure = ctx.figure_path("time_response.png")
    figures_time.time_response([_figure_row(ctx, rpy) for rpy in orientations(ctx)], path)
    h = runs.pybullet_run(ctx, orientations(ctx)[0])
    p = runs.pinocchio_run(ctx, orientations(ctx)[0])
    g = per[str(orientations(ctx)[0])]

    def dev(e: str) -> str:
        return ", ".join(
            f"{k} {row[f'dev_{e}']:.1e} (D {row['D']:.1e} + N {row['N']:.1e} + K "
            f"{row[f'K_{e}']:.1e})"
            for k, row in g.items()
        )

    mj = _mujoco_part(ctx, per, worst)
    return agreement_record(
        gate,
        values={
            "analytic": None,
            "pinocchio": worst["pinocchio"],
            "pybullet": worst["pybullet"],
            "mujoco": worst.get("mujoco"),
        },
        reference="analytic",
        deviation=max(worst.values()),
        figure=figure,
        detail=f"{len(per)} orientation(s), one seeded {h.duration:g} s support-wrench history "
        f"(the design's 0.1-1000 Hz disturbance) in each source; reference: Pinocchio's "
        f"linearization (the model transmissibility.plant_engines ties to the analytic "
        f"Eq. 25-44) discretized exactly by zero-order hold. {p.describe()}; "
        f"{h.describe()}. Largest ratio of normalized RMS difference to its bound: "
        f"Pinocchio {worst['pinocchio']:.2f}, PyBullet {worst['pybullet']:.2f}, PyBullet "
        f"against Pinocchio {worst['pybullet_pinocchio']:.1e}. At {orientations(ctx)[0]} "
        f"deg, Pinocchio: {dev('pinocchio')}; PyBullet: {dev('pybullet')}; the two engines "
        f"differ by {max(r['dev_pybullet_pinocchio'] for r in g.values()):.1e}, at most "
        f"{shared:.1e} of the amplitude-dependent part N (measured in Pinocchio): both "
        f"engines have the same nonlinearity. Noise "
        f"floor with no input ({floors['pybullet']['seconds']:g} s): platform rotation RMS "
        f"Pinocchio {floors['pinocchio']['platform_rms_rad']:.1e} rad, PyBullet "
        f"{floors['pybullet']['platform_rms_rad']:.1e} rad; " + mj["detail"],
        extra={
            "three_way": mj["three_way"],
            "per_orientation": per,
            "worst_ratio": worst,
            "shared_nonlinear_fraction": shared,
            "noise_floor": floors,
            "closure_error_m": {
                "pinocchio": max(
                    runs.pinocchio_run(ctx, r).closure_error for r in orientations(ctx)
                ),
                "pybullet": max(runs.pybullet_run(ctx, r).closure_error for r in orientations(ctx)),
                **mj["closure"],
            },
            "record": {
                "integrators": {
                    "pinocchio": p.integrator,
                    "pybullet": h.integrator,
                    **mj["integrator"],
                },
                "dt_s": h.dt,
                "latency_s": h.latency,
                "duration_s": h.duration,
                "small_amplitude": runs.small_amplitude(ctx),
            },
        },
    )
