"""Linear time-invariant models with named inputs and outputs.

``x' = A x + B u``, ``y = C x + D u``. Inputs and outputs are groups of channels with a
name (``"wrench"``: 6, ``"fine_force"``: 3; ``"platform"``: 3, ``"base"``: 6, ...), so
that a caller picks a block by what it means, not by where it sits. Two evaluations:

- the frequency response ``C (s I - A)^-1 B + D`` on a grid, batched over frequency;
- the response to a sampled input held constant over each step (zero-order hold),
  by the exact discretization ``Ad = exp(A dt)``, ``Bd = integral_0^dt exp(A s) ds B``
  (the matrix exponential of the augmented matrix ``[[A, B], [0, 0]] dt``, Van Loan).
  Sample ``k`` of the output is taken at ``(k + 1) dt``, after input sample ``k`` has
  acted over ``[k dt, (k + 1) dt)``: the timing of an engine that records its state
  after each step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm

from psm.errors import ParameterError
from psm.model.transmissibility import check_frequencies, laplace

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]
Channels = tuple[tuple[str, int], ...]


def _check_dt(dt: float) -> float:
    if not (np.isfinite(dt) and dt > 0.0):
        raise ParameterError("dt", dt, "must be positive and finite [s]")
    return float(dt)


def _slices(groups: Channels) -> dict[str, slice]:
    out, start = {}, 0
    for name, size in groups:
        out[name] = slice(start, start + size)
        start += size
    return out


@dataclass(frozen=True)
class StateSpace:
    """A continuous LTI model; ``inputs`` and ``outputs`` name consecutive channel groups,
    ``states`` labels each state."""

    a: Array
    b: Array
    c: Array
    d: Array
    inputs: Channels
    outputs: Channels
    states: tuple[str, ...]

    def __post_init__(self) -> None:
        for key in ("a", "b", "c", "d"):
            object.__setattr__(
                self, key, np.atleast_2d(np.asarray(getattr(self, key), dtype=float))
            )
        n, m, p = self.a.shape[0], sum(s for _, s in self.inputs), sum(s for _, s in self.outputs)
        shapes = {"a": (n, n), "b": (n, m), "c": (p, n), "d": (p, m)}
        for key, shape in shapes.items():
            if getattr(self, key).shape != shape:
                raise ParameterError(
                    f"StateSpace.{key}", getattr(self, key).shape, f"expected shape {shape}"
                )
        if len(self.states) != n:
            raise ParameterError("StateSpace.states", len(self.states), f"expected {n} labels")

    def input(self, name: str) -> slice:
        """Columns of input group ``name``."""
        groups = _slices(self.inputs)
        if name not in groups:
            raise ParameterError("input", name, f"not one of {list(groups)}")
        return groups[name]

    def output(self, name: str) -> slice:
        """Rows of output group ``name``."""
        groups = _slices(self.outputs)
        if name not in groups:
            raise ParameterError("output", name, f"not one of {list(groups)}")
        return groups[name]

    def select(self, outputs: tuple[str, ...], inputs: tuple[str, ...]) -> StateSpace:
        """The model restricted to the named output and input groups, in that order."""
        out_s = [self.output(o) for o in outputs]
        in_s = [self.input(i) for i in inputs]
        rows = [k for s in out_s for k in range(s.start, s.stop)]
        cols = [k for s in in_s for k in range(s.start, s.stop)]
        return StateSpace(
            a=self.a,
            b=self.b[:, cols],
            c=self.c[rows],
            d=self.d[np.ix_(rows, cols)],
            inputs=tuple((i, s.stop - s.start) for i, s in zip(inputs, in_s, strict=True)),
            outputs=tuple((o, s.stop - s.start) for o, s in zip(outputs, out_s, strict=True)),
            states=self.states,
        )

    def frequency_response(
        self, freq_hz: ArrayLike, output: str | None = None, input: str | None = None
    ) -> CArray:
        """``C (j w I - A)^-1 B + D``, shape (n, outputs, inputs); ``output`` and
        ``input`` pick one group each (default: all)."""
        s = laplace(freq_hz)
        rows = slice(None) if output is None else self.output(output)
        cols = slice(None) if input is None else self.input(input)
        b = self.b[:, cols]
        n = self.a.shape[0]
        x = np.linalg.solve(s * np.eye(n) - self.a, np.broadcast_to(b, (s.shape[0], *b.shape)))
        return np.asarray(self.c[rows] @ x + self.d[rows, cols])

    def feedback(self, controller: StateSpace, into: str, measured: str) -> StateSpace:
        """The loop closed through ``controller``: its input is this model's output group
        ``measured``, its output drives this model's input group ``into`` (added, positive
        feedback: ``u = K y``). Direct feedthrough on both sides is solved as the algebraic
        loop ``(E - D_K D_yu) u = ...``. Inputs: this model's other groups; outputs: this
        model's groups and ``into`` (the controller's output). States: this model's, then
        the controller's."""
        (ci,), (co,) = controller.inputs, controller.outputs
        iu, oy = self.input(into), self.output(measured)
        if ci[1] != oy.stop - oy.start or co[1] != iu.stop - iu.start:
            raise ParameterError(
                "controller", (controller.inputs, controller.outputs),
                f"must map {measured} ({oy.stop - oy.start}) to {into} ({iu.stop - iu.start})",
            )  # fmt: skip
        keep = [k for k in range(self.b.shape[1]) if not iu.start <= k < iu.stop]
        a_p, b_w, b_u = self.a, self.b[:, keep], self.b[:, iu]
        c_y, d_yw, d_yu = self.c[oy], self.d[oy][:, keep], self.d[oy, iu]
        a_k, b_k, c_k, d_k = controller.a, controller.b, controller.c, controller.d
        e = np.eye(b_u.shape[1]) - d_k @ d_yu
        if np.linalg.cond(e) > 1e12:
            raise ParameterError("feedback", "E - D_K D_yu", "the algebraic loop is singular")
        # u = U_x x_p + U_k x_k + U_w w
        u_x = np.linalg.solve(e, d_k @ c_y)
        u_k = np.linalg.solve(e, c_k)
        u_w = np.linalg.solve(e, d_k @ d_yw)
        # y = c_y x_p + d_yw w + d_yu u
        y_x, y_k, y_w = c_y + d_yu @ u_x, d_yu @ u_k, d_yw + d_yu @ u_w
        a = np.block([[a_p + b_u @ u_x, b_u @ u_k], [b_k @ y_x, a_k + b_k @ y_k]])
        b = np.vstack([b_w + b_u @ u_w, b_k @ y_w])
        c_all, d_w, d_u = self.c, self.d[:, keep], self.d[:, iu]
        c = np.vstack([np.hstack([c_all + d_u @ u_x, d_u @ u_k]), np.hstack([u_x, u_k])])
        d = np.vstack([d_w + d_u @ u_w, u_w])
        inputs = tuple(g for g in self.inputs if g[0] != into)
        return StateSpace(
            a=a, b=b, c=c, d=d,
            inputs=inputs, outputs=(*self.outputs, (into, iu.stop - iu.start)),
            states=self.states + controller.states,
        )  # fmt: skip

    def sampled_frequency_response(
        self,
        freq_hz: ArrayLike,
        dt: float,
        method: str = "zoh",
        output: str | None = None,
        input: str | None = None,
    ) -> CArray:
        """The response of the model stepped at ``dt`` (:meth:`simulate`'s recursion) to
        a held sinusoid: ``C (z E - Ad)^-1 Bd + D`` at ``z = e^(j w dt)``, (n, outputs,
        inputs). Against :meth:`frequency_response` it shows what the discretization
        does at each frequency."""
        if method not in ("zoh", "semi-implicit euler"):
            raise ParameterError("method", method, "expected 'zoh' or 'semi-implicit euler'")
        ad, bd = self.discretize(dt) if method == "zoh" else self.semi_implicit_euler(dt)
        f = check_frequencies(freq_hz)
        z = np.exp(2j * np.pi * f * dt)[:, None, None]
        rows = slice(None) if output is None else self.output(output)
        cols = slice(None) if input is None else self.input(input)
        b = bd[:, cols]
        x = np.linalg.solve(z * np.eye(ad.shape[0]) - ad, np.broadcast_to(b, (f.size, *b.shape)))
        return np.asarray(self.c[rows] @ x + self.d[rows, cols])

    def poles(self) -> NDArray[np.complex128]:
        return np.asarray(np.linalg.eigvals(self.a))

    def discretize(self, dt: float) -> tuple[Array, Array]:
        """``(Ad, Bd)`` of the zero-order-hold discretization at step ``dt`` [s]."""
        dt = _check_dt(dt)
        n, m = self.b.shape
        aug = np.zeros((n + m, n + m))
        aug[:n, :n] = self.a * dt
        aug[:n, n:] = self.b * dt
        e = expm(aug)
        return np.asarray(e[:n, :n]), np.asarray(e[:n, n:])

    def semi_implicit_euler(self, dt: float) -> tuple[Array, Array]:
        """``(Ad, Bd)`` of one semi-implicit (symplectic) Euler step of a second-order
        model, states ``(xi, xi')`` with ``A = [[0, E], [A_q, A_v]]``, ``B = [[0], [B_u]]``:
        ``xi'_(k+1) = xi'_k + dt (A_q xi_k + A_v xi'_k + B_u u_k)``, ``xi_(k+1) = xi_k + dt
        xi'_(k+1)``, the step of both engines (:mod:`psm.signals.timedomain`)."""
        dt = _check_dt(dt)
        n = self.a.shape[0] // 2
        eye = np.eye(n)
        top, low = self.a[:n], self.a[n:]
        if (
            2 * n != self.a.shape[0]
            or np.any(top[:, :n] != 0.0)
            or np.any(top[:, n:] != eye)
            or np.any(self.b[:n] != 0.0)
        ):
            raise ParameterError(
                "StateSpace", "A, B", "semi-implicit Euler needs the second-order form"
            )
        a_q, a_v, b_u = low[:, :n], low[:, n:], self.b[n:]
        ad = np.block([[eye + dt * dt * a_q, dt * (eye + dt * a_v)], [dt * a_q, eye + dt * a_v]])
        return np.asarray(ad), np.asarray(np.vstack([dt * dt * b_u, dt * b_u]))

    def simulate(self, u: ArrayLike, dt: float, method: str = "zoh") -> Array:
        """Outputs (N, p) at ``(k + 1) dt`` for the held input ``u`` (N, m) from rest:
        ``x_(k+1) = Ad x_k + Bd u_k``, ``y_k = C x_(k+1) + D u_k``, with ``(Ad, Bd)`` the
        exact discretization (``"zoh"``) or one step of ``"semi-implicit euler"``."""
        u = np.asarray(u, dtype=float)
        if u.ndim != 2 or u.shape[1] != self.b.shape[1]:
            raise ParameterError("u", u.shape, f"expected (samples, {self.b.shape[1]})")
        if method not in ("zoh", "semi-implicit euler"):
            raise ParameterError("method", method, "expected 'zoh' or 'semi-implicit euler'")
        ad, bd = self.discretize(dt) if method == "zoh" else self.semi_implicit_euler(dt)
        drive = u @ bd.T
        x = np.zeros((u.shape[0] + 1, ad.shape[0]))
        for k in range(u.shape[0]):
            x[k + 1] = ad @ x[k] + drive[k]
        return np.asarray(x[1:] @ self.c.T + u @ self.d.T)
