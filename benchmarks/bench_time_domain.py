"""Speed of the time-domain runs, each against its engine's bare step in the same process:

- PyBullet: steps per second of ``pybullet_dynamics.run`` passive and with a trivial
  controller callback (zero forces: the measurement is still built every step), against
  bare ``stepSimulation`` calls on the same released model;
- Pinocchio: the simulator's cost per step, passive, with the trivial controller and with
  the paper's controller (:class:`psm.control.feedforward.DiscreteFeedforward`, Appendix A gains,
  Eq. 55 filters; alone as in the disturbance runs, and delayed and kicked as in the
  stability runs), all without load, and passive and with the paper's controller under the
  design's disturbance (:func:`psm.signals.excitation.support_wrench`, stream 0), against one bare
  ``constraintDynamics`` call at the same configuration.

- MuJoCo: bare ``mj_step`` on the released model (support free, coarse legs locked) and
  ``mujoco_dynamics.run`` passive, with the trivial controller and with the paper's
  controller.

A run's cost per step is taken from two record lengths, ``(T(N2) - T(N1)) / (N2 - N1)``,
so that settling and set-up drop out. Reference design at (0, 0, 0) deg, the design's
time step. Run: ``python benchmarks/bench_time_domain.py``; prints a Markdown table
(median of repeats). Speed is reported, never asserted.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from _common import median_time, print_table
from psm.control.feedforward import DiscreteFeedforward, gains
from psm.control.wrappers import Delayed, Kicked
from psm.design import Design, reference_design
from psm.model.dynamics import appendix_a_model
from psm.signals.excitation import support_wrench
from psm.urdf import write_urdf


def zero_controller(t: float, m: object) -> np.ndarray:
    return np.zeros(3)


def per_step(run: object, n1: int, n2: int, repeats: int) -> float:
    """Cost of one step [s] of ``run(n)`` from two lengths."""
    t1 = median_time(lambda: run(n1), repeats)  # type: ignore[operator]
    t2 = median_time(lambda: run(n2), repeats)  # type: ignore[operator]
    return (t2 - t1) / (n2 - n1)


def pybullet_rows(urdf: Path, coarse: np.ndarray, dt: float, repeats: int) -> list[tuple[str, str]]:
    from psm.engines.pybullet import PyBulletModel, pb
    from psm.engines.pybullet_dynamics import run

    def timed(controller: object, n: int) -> None:
        with PyBulletModel(urdf, fixed_support=False) as model:
            run(model, coarse, np.zeros((n, 6)), dt=dt, settle_damping=3000.0,
                controller=controller)  # type: ignore[arg-type]  # fmt: skip

    n1, n2 = 2000, 12000
    passive = per_step(lambda n: timed(None, n), n1, n2, repeats)
    with_ctrl = per_step(lambda n: timed(zero_controller, n), n1, n2, repeats)
    with PyBulletModel(urdf, fixed_support=False) as model:
        run(model, coarse, np.zeros((10, 6)), dt=dt, settle_damping=3000.0)
        c = model.client

        def bare() -> None:
            for _ in range(n2 - n1):
                pb.stepSimulation(physicsClientId=c)

        step = median_time(bare, repeats) / (n2 - n1)
    return [
        ("PyBullet, bare stepSimulation (same released model)", f"{1 / step:,.0f} steps/s"),
        ("PyBullet, run(), passive", f"{1 / passive:,.0f} steps/s ({step / passive:.0%} of bare)"),
        (
            "PyBullet, run(), trivial controller callback",
            f"{1 / with_ctrl:,.0f} steps/s ({step / with_ctrl:.0%} of bare)",
        ),
    ]


def paper_controller(design: Design, delayed: bool) -> Callable[[], object]:
    """A fresh paper's controller per run: Appendix A gains at (0, 0, 0) deg, the digital
    Eq. 55 filters at the design's step; ``delayed``: with the design's loop delay and a
    kick of 10 steps on the first leg, as the stability runs have it."""
    g = gains(appendix_a_model(design, np.zeros(3)).linear, "Appendix A")
    dt = design.disturbance.time_step

    def build() -> object:
        ctrl = DiscreteFeedforward(g, design.control, dt)
        if not delayed:
            return ctrl
        return Kicked(Delayed(ctrl, round(design.control.loop_delay / dt)), (1.0, 0.0, 0.0), 10)

    return build


def pinocchio_rows(
    design: Design, urdf: Path, coarse: np.ndarray, dt: float, repeats: int
) -> list[tuple[str, str]]:
    import pinocchio as pin

    from psm.engines.pinocchio import PinocchioModel
    from psm.engines.pinocchio_dynamics import PROXIMAL
    from psm.engines.pinocchio_sim import Simulator

    m = PinocchioModel(urdf)
    q = m.solve_closed_loop(np.r_[coarse, 0.0, 0.0, 0.0]).q
    sim = Simulator(m, q)
    n1, n2 = 2000, 12000
    noise = support_wrench(design.disturbance, stream=0, duration=n2 * dt, dt=dt).wrench

    def case(loaded: bool, build: Callable[[], object] | None) -> float:
        def one(n: int) -> None:
            w = noise[:n] if loaded else np.zeros((n, 6))
            sim.run(w, dt=dt, controller=None if build is None else build())  # type: ignore[arg-type]

        return per_step(one, n1, n2, repeats)

    passive = case(False, None)
    with_ctrl = case(False, lambda: zero_controller)
    paper = {d: case(False, paper_controller(design, d)) for d in (False, True)}
    loaded = {c: case(True, paper_controller(design, False) if c else None) for c in (False, True)}
    lk = sim.locked
    model, data = lk.model, lk.model.createData()
    cds = pin.StdVec_RigidConstraintData()
    for cm in lk.constraint_models:
        cds.append(cm.createData())
    pin.initConstraintDynamics(model, data, lk.constraint_models, cds)
    settings = pin.ProximalSettings(*PROXIMAL)
    v = np.zeros(model.nv)
    q0 = sim.q0

    def bare() -> None:
        for _ in range(n2 - n1):
            pin.constraintDynamics(model, data, q0, v, v, lk.constraint_models, cds, settings)

    call = median_time(bare, repeats) / (n2 - n1)
    return [
        ("Pinocchio, one bare constraintDynamics call", f"{call * 1e6:.1f} us"),
        (
            "Pinocchio simulator, passive, per step",
            f"{passive * 1e6:.1f} us ({passive / call:.2f}x)",
        ),
        (
            "Pinocchio simulator, trivial controller callback, per step",
            f"{with_ctrl * 1e6:.1f} us ({with_ctrl / call:.2f}x)",
        ),
        (
            "Pinocchio simulator, the paper's controller, per step",
            f"{paper[False] * 1e6:.1f} us ({paper[False] / call:.2f}x)",
        ),
        (
            "Pinocchio simulator, the paper's controller delayed and kicked, per step",
            f"{paper[True] * 1e6:.1f} us ({paper[True] / call:.2f}x)",
        ),
        (
            "Pinocchio simulator, passive under the design's disturbance, per step",
            f"{loaded[False] * 1e6:.1f} us ({loaded[False] / call:.2f}x)",
        ),
        (
            "Pinocchio simulator, the paper's controller under the disturbance, per step",
            f"{loaded[True] * 1e6:.1f} us ({loaded[True] / call:.2f}x)",
        ),
    ]


def mujoco_rows(
    design: Design, urdf: Path, coarse: np.ndarray, dt: float, repeats: int
) -> list[tuple[str, str]]:
    import mujoco

    from psm.engines.mujoco import MujocoModel
    from psm.engines.mujoco_dynamics import run

    mm = MujocoModel(urdf, fixed_support=False, locked_coarse=coarse, dt=dt)
    qpos = mm.solve_closed_loop(np.zeros(3)).qpos
    n1, n2 = 2000, 12000

    def case(build: Callable[[], object] | None) -> float:
        def one(n: int) -> None:
            ctrl = None if build is None else build()
            run(mm, qpos, np.zeros((n, 6)), controller=ctrl)  # type: ignore[arg-type]

        return per_step(one, n1, n2, repeats)

    passive = case(None)
    with_ctrl = case(lambda: zero_controller)
    paper = case(paper_controller(design, False))
    m, d = mm.model, mm.data

    def bare() -> None:
        mujoco.mj_resetData(m, d)
        d.qpos[:] = qpos
        for _ in range(n2 - n1):
            mujoco.mj_step(m, d)

    step = median_time(bare, repeats) / (n2 - n1)
    return [
        ("MuJoCo, bare mj_step (same model)", f"{step * 1e6:.1f} us ({1 / step:,.0f} steps/s)"),
        ("MuJoCo, run(), passive, per step", f"{passive * 1e6:.1f} us ({passive / step:.2f}x)"),
        (
            "MuJoCo, run(), trivial controller callback, per step",
            f"{with_ctrl * 1e6:.1f} us ({with_ctrl / step:.2f}x)",
        ),
        (
            "MuJoCo, run(), the paper's controller, per step",
            f"{paper * 1e6:.1f} us ({paper / step:.2f}x)",
        ),
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--pinocchio-only", action="store_true", help="skip PyBullet's rows")
    parser.add_argument("--mujoco-only", action="store_true", help="MuJoCo's rows alone")
    args = parser.parse_args(argv)
    design = reference_design()
    coarse = appendix_a_model(design, np.zeros(3)).coarse
    dt = design.disturbance.time_step
    with tempfile.TemporaryDirectory() as tmp:
        urdf = write_urdf(design, Path(tmp) / "ref.urdf")
        t0 = time.perf_counter()
        rows = [] if args.mujoco_only else pinocchio_rows(design, urdf, coarse, dt, args.repeats)
        if not (args.pinocchio_only or args.mujoco_only):
            rows += pybullet_rows(urdf, coarse, dt, args.repeats)
        if not args.pinocchio_only and importlib.util.find_spec("mujoco") is not None:
            rows += mujoco_rows(design, urdf, coarse, dt, args.repeats)
    print_table(rows)
    print(f"\n({time.perf_counter() - t0:.0f} s in all, dt = {dt:g} s, median of {args.repeats})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
