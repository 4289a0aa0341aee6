"""Claims ``harness.mass_matrix_engines`` and ``harness.mass_matrix_mujoco``: Pinocchio
``crba`` against PyBullet ``calculateMassMatrix`` and MuJoCo ``mj_fullM`` on the
manipulator URDF and on robots of example-robot-data.

Both engines get the same joint positions (matched by joint name) and, for a free base,
the same base pose; PyBullet's free-base coordinates are converted to Pinocchio's
(:func:`psm.engines.pybullet.free_base_map`). The manipulator URDF is compared as PyBullet
loads it: the tree without the floating platform, and the platform body on its own.
"""

from __future__ import annotations

import functools
import importlib.metadata
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from psm.engines import pinocchio as pin_engine
from psm.engines import pybullet as pb_engine
from psm.errors import PsmError
from psm.model.rotations import exp_so3
from psm.urdf import split_floating
from psm.validation import figures, three_way
from psm.validation.context import Context
from psm.validation.gates import Record, agreement_record, not_judged_record

#: Robots of example-robot-data: (name, path below robots/, free base).
ROBOTS = (
    ("UR5 (fixed base)", "ur_description/urdf/ur5_robot.urdf", False),
    ("Panda (fixed base)", "panda_description/urdf/panda.urdf", False),
    ("Solo-12 (free base)", "solo_description/robots/solo12.urdf", True),
)


def example_robot_data_dir() -> Path:
    """The ``robots`` folder of the installed example-robot-data distribution."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        raise PsmError("example-robot-data is not installed") from None
    for f in dist.files or []:
        text = str(f)
        if text.endswith(".urdf") and "/robots/" in text:
            return Path(str(f.locate())).resolve().parents[2]
    raise PsmError("example-robot-data has no robots folder")


@dataclass(frozen=True)
class Case:
    name: str
    urdf: Path
    free_base: bool
    search_path: str | None


def _cases(ctx: Context) -> list[Case]:
    tree, platform, *_ = split_floating(ctx.urdf_path)
    tree_path = ctx.out_dir / "urdf" / "harness_tree.urdf"
    platform_path = ctx.out_dir / "urdf" / "harness_platform.urdf"
    tree_path.write_text(tree, encoding="utf-8")
    platform_path.write_text(platform, encoding="utf-8")
    cases = [
        Case("psm tree (free support module)", tree_path, True, None),
        Case("psm platform with payload (free)", platform_path, True, None),
    ]
    robots = example_robot_data_dir()
    for name, rel, free in ROBOTS:
        path = robots / rel
        cases.append(Case(name, path, free, str(robots)))
    return cases


def mass_matrix_engines(ctx: Context) -> Record:
    gate = ctx.gates["harness.mass_matrix_engines"]
    rng = ctx.rng(3)
    errors: dict[str, float] = {}
    for case in _cases(ctx):
        ctx.progress(f"mass matrices: {case.name}")
        _, names = pin_engine.mass_matrix(case.urdf, {}, free_base=case.free_base)
        q = {
            n: float(rng.uniform(-0.01, 0.01) if "slide" in n else rng.uniform(-0.5, 0.5))
            for n in names
        }
        pos = rng.normal(size=3)
        rot = exp_so3(rng.normal(size=3))
        m_p, _ = pin_engine.mass_matrix(
            case.urdf, q, free_base=case.free_base, base_position=pos, base_rotation=rot
        )
        m_b, _ = pb_engine.mass_matrix(
            case.urdf,
            q,
            free_base=case.free_base,
            base_position=pos,
            base_rotation=rot,
            search_path=case.search_path,
            order=names,
        )
        errors[case.name] = float(np.max(np.abs(m_p - m_b)) / np.max(np.abs(m_p)))
    worst = max(errors.values())
    path, rel = ctx.figure_path("harness.png")
    figures.harness(errors, gate.tolerance or 0.0, path)
    return agreement_record(
        gate,
        values={"pinocchio": None, "pybullet": worst},
        reference="pinocchio",
        deviation=worst,
        source="pybullet",
        detail="Pinocchio is the reference; largest |M_pinocchio - M_pybullet| / "
        "max |M_pinocchio| at a seeded random configuration: "
        + ", ".join(f"{k} {v:.1e}" for k, v in errors.items()),
        figure=rel,
        extra={"cases": errors},
    )


def _relative(a: Any, b: Any, scale: float) -> float:
    return float(np.max(np.abs(a - b))) / scale


def mass_matrix_mujoco(ctx: Context) -> Record:
    """MuJoCo's ``mj_fullM`` against Pinocchio's ``crba`` on the cases and at the
    configurations of :func:`mass_matrix_engines` (the same seeded stream), with
    PyBullet's beside them for the three-way comparison."""
    gate = ctx.gates["harness.mass_matrix_mujoco"]
    if not three_way.mujoco_installed():
        return not_judged_record(gate, values={"pinocchio": None, "mujoco": None},
                                 detail=three_way.NOT_INSTALLED)  # fmt: skip
    from psm.engines import mujoco as mj_engine

    rng = ctx.rng(3)
    errors: dict[str, float] = {}
    pairs: dict[str, dict[str, float]] = {}
    for case in _cases(ctx):
        ctx.progress(f"mass matrices (MuJoCo): {case.name}")
        _, names = pin_engine.mass_matrix(case.urdf, {}, free_base=case.free_base)
        q = {
            n: float(rng.uniform(-0.01, 0.01) if "slide" in n else rng.uniform(-0.5, 0.5))
            for n in names
        }
        pose: dict[str, Any] = {
            "base_position": rng.normal(size=3),
            "base_rotation": exp_so3(rng.normal(size=3)),
        }
        m = {
            "pinocchio": pin_engine.mass_matrix(case.urdf, q, free_base=case.free_base, **pose)[0],
            "pybullet": pb_engine.mass_matrix(case.urdf, q, free_base=case.free_base, **pose,
                                              search_path=case.search_path, order=names)[0],
            "mujoco": mj_engine.mass_matrix(case.urdf, q, free_base=case.free_base, **pose,
                                            order=names)[0],
        }  # fmt: skip
        scale = float(np.max(np.abs(m["pinocchio"])))
        pairs[case.name] = three_way.pairwise(m, functools.partial(_relative, scale=scale))
        errors[case.name] = pairs[case.name]["pinocchio - mujoco"]
    worst = max(errors.values())
    worst_pairs = {k: max(p[k] for p in pairs.values()) for k in next(iter(pairs.values()))}
    three = {
        "pairwise": worst_pairs,
        "odd_one_out": three_way.odd_of_pairs(worst_pairs, gate.tolerance or 0.0),
    }
    path, rel = ctx.figure_path("harness_mujoco.png")
    figures.harness(errors, gate.tolerance or 0.0, path)
    return agreement_record(
        gate,
        values={"pinocchio": None, "mujoco": worst},
        reference="pinocchio",
        deviation=worst,
        source="mujoco",
        detail="Pinocchio is the reference; largest |M_pinocchio - M_mujoco| / "
        "max |M_pinocchio| at the configurations of harness.mass_matrix_engines: "
        + ", ".join(f"{k} {v:.1e}" for k, v in errors.items())
        + "; "
        + three_way.describe(three, "relative"),
        figure=rel,
        extra={"cases": errors, "three_way": three, "pairwise_per_case": pairs},
    )
