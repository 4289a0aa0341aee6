"""The plant and a closed loop as named state-space models, for other tools.

Two models of one design at one orientation (coarse legs locked, the pose of the paper's
adjustment, :func:`psm.model.dynamics.appendix_a_model`):

- ``plant``: Eq. 25 of the chosen linear model (``exact`` matrices, or ``appendix-a``) as
  a continuous model (:func:`psm.model.stability.realization`): inputs ``wrench`` (6, the
  support wrench at the base origin, base axes [N, N*m]) and ``fine_force`` (3 [N]);
  outputs ``platform`` (3 [rad]), ``base`` (6 [m, rad]), ``base_acc`` (6 [m/s^2,
  rad/s^2]);
- ``closed_loop``: that plant with a controller in the loop as the engines step it
  (:func:`psm.control.loop.discrete_loop`: semi-implicit Euler at the engines' step, the
  acceleration measured over the previous step, the force held), the paper's feedforward
  or a user's controller (:mod:`psm.control.user`), with the controller's own latency
  (``delay_steps``: a buffer of that many forces, states ``force_delay_j``, the oldest
  last): discrete at ``dt``, input ``wrench``,
  outputs ``platform`` and ``base`` after each step, in the standard form ``z+ = A z + B
  w``, ``y = C z + D w`` (``C = C_post A``, ``D = C_post B`` of the loop's post-step
  output ``y_k = C_post z_(k+1)``).

Each is written as ``NAME.npz`` (numpy: ``a b c d dt``, ``inputs``/``outputs``/``states``
the channel labels ``group[i]``, ``input_groups``/``output_groups`` the group names with
``input_sizes``/``output_sizes``), ``NAME.mat`` (MATLAB, :func:`scipy.io.savemat`: ``A B C D
Ts`` and ``InputName``/``OutputName``/``StateName`` cell arrays, ``Ts = 0`` continuous,
so that ``ss(A, B, C, D, Ts, 'InputName', InputName, 'OutputName', OutputName)`` rebuilds
it). With python-control installed (the ``control`` extra), :func:`read_python_control`
reloads a ``.npz`` as a ``control.StateSpace`` with the same signal names (its systems do
not pickle).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.control import feedforward as ff
from psm.control import loop as cl
from psm.design import Design
from psm.errors import ParameterError
from psm.model import stability as st
from psm.model.dynamics import LinearModel, appendix_a_model
from psm.model.kinetic import exact_model_at
from psm.model.sensors import sensed_realization
from psm.model.transmissibility import check_frequencies, laplace

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]
Channels = tuple[tuple[str, int], ...]

MODELS = ("exact", "appendix-a")


@dataclass(frozen=True)
class NamedModel:
    """A state-space model with named channel groups; ``dt`` 0 for a continuous one."""

    name: str
    a: Array
    b: Array
    c: Array
    d: Array
    dt: float
    inputs: Channels
    outputs: Channels
    states: tuple[str, ...]
    description: str = ""

    @property
    def input_labels(self) -> list[str]:
        return _labels(self.inputs)

    @property
    def output_labels(self) -> list[str]:
        return _labels(self.outputs)

    def frequency_response(self, freq_hz: ArrayLike) -> CArray:
        """``C (x E - A)^-1 B + D`` at ``x = j w`` (continuous) or ``e^(j w dt)``
        (discrete), shape (n, outputs, inputs)."""
        f = check_frequencies(freq_hz)
        x = laplace(f) if self.dt == 0.0 else np.exp(2j * np.pi * f * self.dt)[:, None, None]
        rhs = np.broadcast_to(self.b, (f.size, *self.b.shape))
        sol = np.linalg.solve(x * np.eye(self.a.shape[0]) - self.a, rhs)
        return np.asarray(self.c @ sol + self.d)


def _labels(groups: Channels) -> list[str]:
    return [f"{name}[{k}]" for name, size in groups for k in range(size)]


def linear_model(design: Design, rpy_deg: Sequence[float], model: str = "exact") -> LinearModel:
    """The linear model (``exact`` or ``appendix-a``) at the orientation ``rpy_deg``."""
    if model not in MODELS:
        raise ParameterError("model", model, f"expected one of {MODELS}")
    pm = appendix_a_model(design, np.radians(np.asarray(rpy_deg, dtype=float)))
    return pm.linear if model == "appendix-a" else exact_model_at(design, pm.pose).linear


def plant(design: Design, rpy_deg: Sequence[float], model: str = "exact") -> NamedModel:
    """The continuous plant (module docstring)."""
    ss = st.realization(linear_model(design, rpy_deg, model))
    return NamedModel(
        "plant", ss.a, ss.b, ss.c, ss.d, 0.0, ss.inputs, ss.outputs, ss.states,
        f"{design.name} at {tuple(float(x) for x in rpy_deg)} deg, {model} model, continuous",
    )  # fmt: skip


def controller_for(design: Design, rpy_deg: Sequence[float], factory: str | None) -> Any:
    """The paper's feedforward (Appendix A gains, Eq. 55 filters, digital at the design's
    step) or the user's controller ``factory`` at the orientation."""
    rpy = tuple(float(x) for x in rpy_deg)
    dt = design.disturbance.time_step
    pm = appendix_a_model(design, np.radians(rpy))
    if factory is None:
        return ff.DiscreteFeedforward(ff.gains(pm.linear, "Appendix A"), design.control, dt)
    from psm.control.user import Setting, build

    lo, hi = design.actuators.fine_stroke
    exact = exact_model_at(design, pm.pose).linear
    return build(factory, Setting(f"{rpy} deg", pm.linear, exact, design.control, dt, min(-lo, hi)))


def closed_loop(
    design: Design, rpy_deg: Sequence[float], factory: str | None = None, model: str = "exact"
) -> NamedModel:
    """The discrete closed loop (module docstring) with the paper's feedforward or the
    user's ``factory``."""
    ctrl = controller_for(design, rpy_deg, factory)
    # with the leg sensors' outputs (fine, fine_velocity, leg_force) for a controller that
    # reads them; the states, inputs and the other outputs are st.realization's
    ss = sensed_realization(linear_model(design, rpy_deg, model))
    dt = design.disturbance.time_step
    # the controller's own latency: its forces pass a buffer of delay_steps steps
    delay = int(getattr(ctrl, "delay_steps", 0))
    phi, gam, post, _ = cl.discrete_loop(ss, ctrl, dt, delay)
    m = phi.shape[0] - ss.a.shape[0] - 6 - 3 * delay
    ctrl_states = tuple(f"controller_{k}" for k in range(m))
    buffer = tuple(f"force_delay_{j}[{k}]" for j in range(1, delay + 1) for k in range(3))
    states = (*ss.states, *ctrl_states, *(f"acc_prev[{k}]" for k in range(6)), *buffer)
    who = "the paper's feedforward" if factory is None else factory
    return NamedModel(
        "closed_loop", phi, gam, post @ phi, post @ gam, dt,
        (("wrench", 6),), (("platform", 3), ("base", 6)), states,
        f"{design.name} at {tuple(float(x) for x in rpy_deg)} deg, {model} model, {who}, "
        f"stepped at {dt:g} s",
    )  # fmt: skip


def to_python_control(m: NamedModel) -> Any:
    """``m`` as a ``control.StateSpace`` with its signal names (python-control, the
    ``control`` extra)."""
    import control

    return control.ss(
        m.a, m.b, m.c, m.d, m.dt, inputs=m.input_labels, outputs=m.output_labels,
        states=list(m.states), name=m.name,
    )  # fmt: skip


def write(m: NamedModel, out_dir: Path) -> list[Path]:
    """``m`` as ``.npz``, ``.mat`` and (with python-control) ``.pkl`` in ``out_dir``."""
    from scipy.io import savemat

    out_dir.mkdir(parents=True, exist_ok=True)
    paths = [out_dir / f"{m.name}.npz", out_dir / f"{m.name}.mat"]
    np.savez(
        paths[0], a=m.a, b=m.b, c=m.c, d=m.d, dt=m.dt,
        inputs=np.array(m.input_labels), outputs=np.array(m.output_labels),
        states=np.array(m.states), description=np.array(m.description),
        input_groups=np.array([g for g, _ in m.inputs]),
        input_sizes=np.array([s for _, s in m.inputs]),
        output_groups=np.array([g for g, _ in m.outputs]),
        output_sizes=np.array([s for _, s in m.outputs]),
    )  # fmt: skip
    savemat(
        paths[1],
        {
            "A": m.a, "B": m.b, "C": m.c, "D": m.d, "Ts": m.dt,
            "InputName": np.array(m.input_labels, dtype=object),
            "OutputName": np.array(m.output_labels, dtype=object),
            "StateName": np.array(m.states, dtype=object),
            "Description": m.description,
        },
    )  # fmt: skip
    return paths


def read_npz(path: Path) -> NamedModel:
    """A model written by :func:`write` back from its ``.npz``."""
    with np.load(path) as z:
        arrays = {k: np.asarray(z[k]) for k in z.files}

    def groups(kind: str) -> Channels:
        names = [str(x) for x in arrays[f"{kind}_groups"]]
        sizes = [int(x) for x in arrays[f"{kind}_sizes"]]
        return tuple(zip(names, sizes, strict=True))

    return NamedModel(
        path.stem, arrays["a"], arrays["b"], arrays["c"], arrays["d"], float(arrays["dt"]),
        groups("input"), groups("output"), tuple(str(x) for x in arrays["states"]),
        str(arrays["description"]),
    )  # fmt: skip


def read_python_control(path: Path) -> Any:
    """The ``control.StateSpace`` of a model written by :func:`write`, with its signal
    names, from its ``.npz`` (python-control's systems do not pickle: they hold lambdas)."""
    return to_python_control(read_npz(path))
