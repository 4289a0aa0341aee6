"""What every claim of a validation run shares: the design, the gates, the engines, and the
results the claims ask for.

A claim reads an engine record, a linearization or the stability map through
:meth:`Context.result` of a :class:`~psm.validation.work.Need`, which the Context finds by
the Need's content (:mod:`psm.validation.work`): delivered by the task graph
(``mode="task"``, on a worker: a Need that was not delivered is refused), asked of the
scheduler (``mode="plan"``, on the client, where claims plan what they need), or made
here on first use (``mode="local"``: a Context used directly, e.g. by a test or a
notebook). Models and analytic results built on the way are :func:`~psm.validation.work.
memoized` in :attr:`Context.memo`, by content.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from psm.design import Design, SupportModule, content_hash
from psm.design.checks import check_filters
from psm.errors import DesignError, PsmError
from psm.model.kinematics import Geometry
from psm.model.trajectories import Trajectory, paper_trajectories
from psm.model.workspace import WorkspaceResult, traverse_workspace
from psm.urdf import check_urdf, write_urdf
from psm.validation.durations import (
    DIFFERENCES,
    h1_record_seconds,
    segment_seconds,
    stability_dt,
)
from psm.validation.gates import Gate, load_gates
from psm.validation.work import Need, RunConfig, UndeclaredNeed

#: Seed of every random sample of the suite (the paper's article number).
SEED = 2188
#: A quick run's time-domain records are this fraction of the design's duration.
QUICK_RECORD_FRACTION = 0.25
#: Inputs of the suite's H1 identifications: the six components of the support wrench (or
#: of the base motion). An estimate needs more Welch segments than inputs.
H1_INPUTS = 6
#: Hex digits of the content hash in a generated file's name.
HASH_DIGITS = 12
#: How a Context finds a Need's result (module docstring).
MODES = ("local", "plan", "task")


@dataclass
class Context:
    design: Design
    out_dir: Path
    quick: bool = False
    verbose: bool = True
    gates: dict[str, Gate] = field(default_factory=load_gates)
    mode: str = "local"
    #: results of Needs, by key: delivered by the graph (task mode) or made here (local)
    inputs: dict[str, Any] = field(default_factory=dict)
    #: memoized analytic results and models, by :func:`~psm.validation.work.memo_key`
    memo: dict[Any, Any] = field(default_factory=dict)
    #: plan mode: the scheduler's answer to a Need (submitted, then waited for)
    planner: Callable[[Need], Any] | None = None
    #: what a claim measured about its own speed (timings.json)
    timings: dict[str, Any] = field(default_factory=dict)
    figures_dir: Path = field(init=False)
    _cleanup: list[Callable[[], None]] = field(default_factory=list)
    _config: RunConfig | None = field(default=None, init=False, repr=False)
    _config_gates: dict[str, Gate] = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise PsmError(f"context mode {self.mode!r}: expected one of {MODES}")
        self.check_design()
        self.out_dir.mkdir(parents=True, exist_ok=True)
        self.figures_dir = self.out_dir / "figures"
        self.figures_dir.mkdir(parents=True, exist_ok=True)
        self._t0 = time.perf_counter()

    @property
    def config(self) -> RunConfig:
        """What a worker needs to rebuild this Context (its content names every Need):
        made again whenever the gates changed since (a test that edits a threshold gets
        new keys, never a result made under the old one)."""
        if self._config is None or self._config_gates != self.gates:
            self._config = RunConfig(self.design, self.quick, self.gates)
            self._config_gates = dict(self.gates)
        return self._config

    def result(self, need: Need) -> Any:
        """The result of ``need``: delivered, asked of the scheduler, or made here (module
        docstring)."""
        key = need.key(self.config)
        if key in self.inputs:
            return self.inputs[key]
        if self.mode == "task":
            raise UndeclaredNeed(need)
        if self.mode == "plan":
            if self.planner is None:
                raise PsmError("a planning context needs a planner")
            value = self.planner(need)
        else:
            value = need.fn(self, *need.args)
        self.inputs[key] = value
        return value

    def override(self, need: Need, value: Any) -> Any:
        """Put ``value`` in place of ``need``'s result (a test that perturbs one side of a
        gate); returns what was there (or None)."""
        key = need.key(self.config)
        old = self.inputs.get(key)
        self.inputs[key] = value
        return old

    def figure_path(self, name: str) -> tuple[Path, str]:
        """Absolute path and the path relative to the output directory of a figure."""
        return self.figures_dir / name, f"figures/{name}"

    def progress(self, message: str) -> None:
        if self.verbose:
            print(
                f"[{time.perf_counter() - self._t0:6.1f} s] {message}", file=sys.stderr, flush=True
            )

    def rng(self, stream: int) -> np.random.Generator:
        """A seeded generator per use, so that results do not depend on claim order."""
        return np.random.default_rng([SEED, stream])

    @property
    def record_length(self) -> float:
        """Length of every time-domain record [s]: the design's disturbance duration;
        a quick run: :data:`QUICK_RECORD_FRACTION` of it, but no shorter than the quick
        H1 identification needs to count its random error (``quick_dof`` degrees of
        freedom, transmissibility.engines_db's parameter;
        :func:`psm.validation.durations.h1_record_seconds`) and no longer
        than the duration."""
        d = self.design.disturbance.duration
        if not self.quick:
            return d
        dof = self.gates["transmissibility.engines_db"].param("quick_dof")
        return min(d, max(d * QUICK_RECORD_FRACTION, h1_record_seconds(dof, quick=True)))

    def check_design(self) -> None:
        """What this run asks of the design beyond its own checks, refused before any
        work: records long enough for the H1 identifications (more segments of
        :func:`psm.validation.durations.segment_seconds` than :data:`H1_INPUTS`, after the
        samples its differences drop), and the controller's filters realizable at the
        stability runs' step (:func:`psm.design.checks.check_filters`)."""
        d = self.design.disturbance
        segment = segment_seconds(self.quick)
        need_samples = (H1_INPUTS + 1) * round(segment / d.time_step) + DIFFERENCES
        if round(self.record_length / d.time_step) < need_samples:
            need = need_samples * d.time_step
            least = need
            if self.quick:  # record_length = min(d, max(fraction d, the H1's own length))
                dof = self.gates["transmissibility.engines_db"].param("quick_dof")
                if h1_record_seconds(dof, quick=True) < need:
                    least = need / QUICK_RECORD_FRACTION
            run = "a quick run's" if self.quick else "a run's"
            raise DesignError(
                "disturbance.duration",
                d.duration,
                f"too short for the H1 identifications of {run} records ({self.record_length:g} "
                f"s; each needs more than {H1_INPUTS} segments of {segment:g} s, plus "
                f"{DIFFERENCES} samples): at least {least:.6g} s",
            )
        check_filters(self.design.control, stability_dt(self.design), d.band)

    @cached_property
    def geometry(self) -> Geometry:
        return Geometry.from_design(self.design)

    @cached_property
    def urdf_path(self) -> Path:
        """The design's URDF, generated into the output folder and checked (yourdfpy
        loads and validates it, every leg has its closure)."""
        return self.urdf_for(self.design)

    @cached_property
    def workspace(self) -> WorkspaceResult:
        self.progress("analytic workspace traversal (2 mm steps)")
        return traverse_workspace(self.geometry)

    @cached_property
    def trajectories(self) -> list[Trajectory]:
        """The paper's four test paths for this design (quick: fewer points)."""
        return paper_trajectories(self.geometry, quick=self.quick)

    @cached_property
    def pinocchio(self) -> Any:
        from psm.engines.pinocchio import PinocchioModel

        self.progress("loading the closed-loop model in Pinocchio")
        return PinocchioModel(self.urdf_path)

    def urdf_for(self, design: Design, support: SupportModule | None = None, tag: str = "") -> Path:
        """URDF of a design on a support module (None: its own), written once per content
        (:func:`psm.design.content_hash` of both: never shared by two designs that differ,
        whatever their names) and checked; the file is named after the design, the tag and
        that hash."""
        key = ("urdf", content_hash(design, support))
        if key not in self.memo:
            digest = key[1][:HASH_DIGITS]
            name = f"psm_{design.name}{'_' + tag if tag else ''}_{digest}.urdf"
            path = write_urdf(design, self.out_dir / "urdf" / name, support)
            check_urdf(path)
            self.memo[key] = path
        return Path(self.memo[key])

    def pinocchio_for(
        self, design: Design, support: SupportModule | None = None, tag: str = ""
    ) -> Any:
        """The Pinocchio model of a design on a support module (cached per content, as
        :meth:`urdf_for`)."""
        from psm.engines.pinocchio import PinocchioModel

        key = ("pinocchio", content_hash(design, support))
        if key not in self.memo:
            self.memo[key] = PinocchioModel(self.urdf_for(design, support, tag))
        return self.memo[key]

    def fixed_pybullet(self) -> Any:
        """A fresh PyBullet model of the design, support module fixed, as a context
        manager: each use starts from the model's rest, whatever ran before it in this
        process (a settled state carries over from one settle to the next)."""
        from psm.engines.pybullet import PyBulletModel

        return PyBulletModel(self.urdf_path, fixed_support=True)

    @cached_property
    def settle_damping(self) -> float:
        """Fine-leg damping for kinematic settling in PyBullet [N*s/m]: twice critical for
        the payload and platform mass on one fine spring, so every suspension mode
        (effective masses of the order of that mass) is near or above critical. Statics
        do not depend on it; only the settling time does."""
        p = self.design.parts
        mass = p.payload.mass + p.platform.mass + 6 * p.s_socket.mass
        return float(2.0 * 2.0 * np.sqrt(self.design.actuators.k_f * mass))

    def close(self) -> None:
        for fn in self._cleanup:
            fn()
        self._cleanup.clear()
