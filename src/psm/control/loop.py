"""A linear controller's loop around a plant as the engines step it (linear, discrete).

The plant is a continuous :class:`~psm.signals.statespace.StateSpace` in second-order form
(inputs ``wrench`` and ``fine_force``; outputs ``platform``, ``base``, ``base_acc`` and any
other measured group) stepped by semi-implicit Euler, the engines' integrator; the
controller is any :class:`~psm.control.base.Controller` with a realization
(:meth:`~psm.control.base.Controller.realization`). What the controller reads at step
``k`` is what the engines measure (:mod:`psm.signals.timedomain`): ``base_acc`` the base
acceleration of the previous step (the velocity difference over it), ``base_velocity``
the sampled base velocity, any other group the sampled plant output; its force is held
over the step.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.control.base import Controller, DiscreteStateSpace
from psm.errors import ParameterError
from psm.model import transmissibility as tr
from psm.signals.statespace import StateSpace

Array = NDArray[np.float64]
CArray = NDArray[np.complex128]
Quad = tuple[Array, Array, Array, Array]


def linear_realization(ctrl: Controller) -> DiscreteStateSpace:
    """The controller's realization, refused for a controller that has none."""
    r = ctrl.realization()
    if r is None:
        raise ParameterError(
            "controller", type(ctrl).__name__, "has no linear realization for the analytic loop"
        )
    return r


def _sampled_rows(plant: StateSpace, r: DiscreteStateSpace) -> Quad:
    """Rows of the plant state that make the sampled (non-acceleration) measurements:
    the force's and the controller state's gains on the plant state, ``(3, n)`` and
    ``(m, n)``, and the ``D`` and ``B`` columns on the previous step's acceleration."""
    n = plant.a.shape[0]
    half = n // 2
    f_x = np.zeros((3, n))
    b_x = np.zeros((r.states, n))
    parts_f, parts_b = [], []
    d_acc, b_acc = np.zeros((3, 6)), np.zeros((r.states, 6))
    for name, _ in r.inputs:
        cols = r.input(name)
        if name == "base_acc":
            d_acc, b_acc = np.ascontiguousarray(r.d[:, cols]), np.ascontiguousarray(r.b[:, cols])
            continue
        if name.endswith("_velocity"):  # the rate of a sampled position group
            c_pos = plant.c[plant.output(name[: -len("_velocity")])]
            if np.any(c_pos[:, half:] != 0.0):
                raise ParameterError("plant output", name, "its position must not read rates")
            rows = np.hstack([np.zeros((c_pos.shape[0], half)), c_pos[:, :half]])
        else:
            out = plant.output(name)
            if np.any(plant.d[out] != 0.0):
                raise ParameterError(
                    "plant output", name, "a sampled measurement must have no feedthrough"
                )
            rows = plant.c[out]
        # contiguous copies: a strided block can take another BLAS path (other last bits)
        parts_f.append(np.ascontiguousarray(r.d[:, cols]) @ rows)
        parts_b.append(np.ascontiguousarray(r.b[:, cols]) @ rows)
    if parts_f:
        f_x = parts_f[0] if len(parts_f) == 1 else parts_f[0] + parts_f[1]
        for extra in parts_f[2:]:
            f_x = f_x + extra
        b_x = parts_b[0]
        for extra in parts_b[1:]:
            b_x = b_x + extra
    return np.asarray(f_x), np.asarray(b_x), np.asarray(d_acc), np.asarray(b_acc)


def discrete_loop(
    plant: StateSpace, ctrl: Controller, dt: float, delay_steps: int | None = None
) -> Quad:
    """The closed loop as the engines step it, linear: ``plant`` (inputs ``wrench`` and
    ``fine_force``, outputs ``platform``, ``base`` and ``base_acc``) stepped by
    semi-implicit Euler, the controller fed what the engines measure (module docstring),
    its force held over the step. State ``(x_plant, x_controller, a_previous)``; returns
    ``(Phi, Gamma, C, D)`` of ``z_(k+1) = Phi z_k + Gamma w_k`` and the platform rotation
    and base motion after the step, ``y_k = C z_(k+1)``, ``D = 0``. With ``delay_steps``
    the forces pass a buffer of that many steps first
    (:class:`~psm.control.wrappers.Delayed`): ``3 delay_steps`` more states, the oldest
    force last; ``None`` (the default): the controller's own
    (:attr:`~psm.control.base.Controller.delay_steps`), as the engines apply it."""
    if delay_steps is None:
        delay_steps = int(getattr(ctrl, "delay_steps", 0))
    r = linear_realization(ctrl)
    ad, bd = plant.semi_implicit_euler(dt)
    w, u = plant.input("wrench"), plant.input("fine_force")
    th, b, acc = plant.output("platform"), plant.output("base"), plant.output("base_acc")
    n, m = ad.shape[0], r.a.shape[0]
    c_acc, d_acc = plant.c[acc], plant.d[acc]
    # the force at step k: F = Fx x_plant + Fc x_controller + Fa a_previous
    f_x, b_x, f_a, b_a = _sampled_rows(plant, r)
    f_c = r.c
    nb = 3 * int(delay_steps)
    size = n + m + 6 + nb
    phi = np.zeros((size, size))
    gam = np.zeros((size, 6))
    p, c, a = slice(0, n), slice(n, n + m), slice(n + m, n + m + 6)
    # the applied force: the computed one now, or the oldest in the buffer
    applied = np.zeros((3, size))
    if nb:
        applied[:, size - 3 :] = np.eye(3)
        # the buffer shifts by one force each step; the new force enters first
        phi[n + m + 9 : size, n + m + 6 : size - 3] = np.eye(nb - 3)
        phi[n + m + 6 : n + m + 9, p] = f_x
        phi[n + m + 6 : n + m + 9, c] = f_c
        phi[n + m + 6 : n + m + 9, a] = f_a
    else:
        applied[:, p], applied[:, c], applied[:, a] = f_x, f_c, f_a
    bu = bd[:, u]
    phi[p] += bu @ applied
    phi[p, p] += ad
    gam[p] = bd[:, w]
    if m:
        phi[c, c] = r.a
        phi[c, a] = b_a
        if np.any(b_x != 0.0):
            phi[c, p] += b_x
    du = d_acc[:, u]
    phi[a] += du @ applied
    phi[a, p] += c_acc
    gam[a] = d_acc[:, w]
    out = np.zeros((9, size))
    out[:3, p] = plant.c[th]
    out[3:, p] = plant.c[b]
    return phi, gam, out, np.zeros((9, 6))


def discrete_force_input(plant: StateSpace, ctrl: Controller, dt: float) -> Array:
    """The input matrix of :func:`discrete_loop` (any delay: the buffer rows come last)
    for a force added to the applied fine forces (a :class:`~psm.control.wrappers.Kicked`
    pulse): it moves the plant and the base acceleration measured over the step,
    (n + m + 6, 3); pad with zero rows for the buffer."""
    _, bd = plant.semi_implicit_euler(dt)
    u, acc = plant.input("fine_force"), plant.output("base_acc")
    n, m = bd.shape[0], linear_realization(ctrl).a.shape[0]
    gam = np.zeros((n + m + 6, 3))
    gam[:n] = bd[:, u]
    gam[n + m :] = plant.d[acc, u]
    return gam


def discrete_noise_input(
    plant: StateSpace, ctrl: Controller, dt: float, delay_steps: int | None = None
) -> Array:
    """The input matrix of :func:`discrete_loop` (same ``delay_steps``) for noise added
    to what the controller reads at the step (:class:`~psm.control.limits.Limited`), one
    column per channel of its realization's inputs, in order: ``n_k`` moves the controller
    state by ``B n_k`` and the computed force by ``D n_k``, which acts on the plant and the
    base acceleration measured over the step (or enters the delay buffer first)."""
    if delay_steps is None:
        delay_steps = int(getattr(ctrl, "delay_steps", 0))
    r = linear_realization(ctrl)
    _, bd = plant.semi_implicit_euler(dt)
    u, acc = plant.input("fine_force"), plant.output("base_acc")
    n, m = bd.shape[0], r.states
    nb = 3 * int(delay_steps)
    gam = np.zeros((n + m + 6 + nb, r.b.shape[1]))
    gam[n : n + m] = r.b
    if nb:
        gam[n + m + 6 : n + m + 9] = r.d
    else:
        gam[:n] = bd[:, u] @ r.d
        gam[n + m : n + m + 6] = plant.d[acc, u] @ r.d
    return gam


def simulate_discrete_loop(loop: Quad, wrench: ArrayLike) -> tuple[Array, Array]:
    """Platform rotation (N, 3) and base motion (N, 6) after each step of
    :func:`discrete_loop` driven by ``wrench`` (N, 6, base origin) from rest."""
    phi, gam, c, _ = loop
    drive = np.asarray(wrench, dtype=float) @ gam.T
    z = np.zeros(phi.shape[0])
    y = np.empty((drive.shape[0], c.shape[0]))
    for k in range(drive.shape[0]):
        z = phi @ z + drive[k]
        y[k] = c @ z
    return y[:, :3], y[:, 3:]


def simulate_delayed_loop(
    plant: StateSpace,
    ctrl: Controller,
    dt: float,
    delay_steps: int,
    force: ArrayLike,
) -> tuple[Array, Array]:
    """:func:`discrete_loop` with ``delay_steps`` of delay, stepped from rest with
    ``force`` (N, 3) added to the applied fine forces (a :class:`~psm.control.wrappers.Kicked`
    pulse) and no wrench; the buffer kept as a queue rather than as ``3 delay_steps``
    states. Returns the platform rotation (N, 3) and the applied fine forces (N, 3) of
    each step."""
    phi, _, c, _ = discrete_loop(plant, ctrl, dt, 1)
    ns = phi.shape[0] - 3
    a0, bu, fsel = phi[:ns, :ns], phi[:ns, ns:], phi[ns:, :ns]
    gk = discrete_force_input(plant, ctrl, dt)
    kick = np.asarray(force, dtype=float)
    buffer: deque[Array] = deque([np.zeros(3)] * int(delay_steps))
    s = np.zeros(ns)
    theta = np.empty((kick.shape[0], 3))
    applied = np.empty((kick.shape[0], 3))
    for k in range(kick.shape[0]):
        f = fsel @ s
        if buffer:
            buffer.append(f)
            f = buffer.popleft()
        applied[k] = f + kick[k]
        s = a0 @ s + bu @ f + gk @ kick[k]
        theta[k] = c[:3, :ns] @ s
    return theta, applied


def stepped_response(plant: StateSpace, ctrl: Controller, dt: float, freq_hz: ArrayLike) -> CArray:
    """The platform rotation per support wrench (n, 3, 6) of :func:`discrete_loop` (the
    loop exactly as the engines step it, linear, with the controller's own delay) on
    ``freq_hz``: ``C (z E - Phi)^-1 Gamma`` at ``z = e^(j w dt)`` (:func:`schur_response`;
    the sample's timing, a factor ``z``, leaves ``|H|`` as it is)."""
    phi, gam, c, _ = discrete_loop(plant, ctrl, dt)
    stepped = DiscreteStateSpace(phi, gam, c[:3], np.zeros((3, 6)), dt, (("wrench", 6),),
                                 (("platform", 3),))  # fmt: skip
    return schur_response(stepped, freq_hz)


def step_average(freq_hz: ArrayLike, dt: float) -> CArray:
    """``(1 - e^(-s dt)) / (s dt)``: the mean of a signal over the step that ends now,
    and the zero-order hold of a force over the step that starts now (n, 1, 1)."""
    s = tr.laplace(freq_hz)
    return np.asarray((1.0 - np.exp(-s * dt)) / (s * dt))


def sampled_response(ctrl: Controller, freq_hz: ArrayLike) -> CArray:
    """A linear controller as an engine runs it, per unit base motion (n, 3, 6), from its
    realization: the force held over the next step (``avg``, :func:`step_average`), the
    base displacement and velocity sampled, the base acceleration the mean over the last
    step: ``K_eff = avg (K_base + s K_vel + avg s^2 K_acc)`` with each ``K`` the
    realization's response at ``z = e^(s dt)``. Valid below the Nyquist frequency
    (aliasing ignored); a controller reading other groups than these is refused."""
    r = linear_realization(ctrl)
    s = tr.laplace(freq_hz)
    avg = step_average(freq_hz, r.dt)
    h = r.frequency_response(freq_hz)
    total = np.zeros((s.shape[0], 3, 6), dtype=complex)
    for name, _ in r.inputs:
        k = h[:, :, r.input(name)]
        if name == "base":
            total = total + k
        elif name == "base_velocity":
            total = total + s * k
        elif name == "base_acc":
            total = total + avg * s * s * k
        else:
            raise ParameterError(
                "controller.reads", name, "the base-motion loop reads base, base_velocity, base_acc"
            )
    return np.asarray(avg * total)


def sampled_leg_response(ctrl: Controller, freq_hz: ArrayLike) -> tuple[CArray, CArray]:
    """A linear controller as an engine runs it, per unit base motion and per unit fine
    displacement: ``(K_b (n, 3, 6), K_d (n, 3, 3))`` with ``F = K_b q_b + K_d d_f``. As
    :func:`sampled_response` (the force held over the next step, ``avg``; the base
    acceleration the mean over the last step), and the fine displacement and its rate
    sampled at the step, so ``K_d = avg (K_fine + s K_fine_velocity)``. Valid below the
    Nyquist frequency (aliasing ignored); a controller reading the platform rotation is
    refused."""
    r = linear_realization(ctrl)
    s = tr.laplace(freq_hz)
    avg = step_average(freq_hz, r.dt)
    h = schur_response(r, freq_hz)
    k_b = np.zeros((s.shape[0], 3, 6), dtype=complex)
    k_d = np.zeros((s.shape[0], 3, 3), dtype=complex)
    for name, _ in r.inputs:
        k = h[:, :, r.input(name)]
        if name == "base":
            k_b = k_b + k
        elif name == "base_velocity":
            k_b = k_b + s * k
        elif name == "base_acc":
            k_b = k_b + avg * s * s * k
        elif name == "fine":
            k_d = k_d + k
        elif name == "fine_velocity":
            k_d = k_d + s * k
        else:
            raise ParameterError(
                "controller.reads", name, "the loop reads base, base_velocity, base_acc, "
                "fine, fine_velocity",
            )  # fmt: skip
    return np.asarray(avg * k_b), np.asarray(avg * k_d)


def schur_response(r: DiscreteStateSpace, freq_hz: ArrayLike) -> CArray:
    """``C (z E - A)^-1 B + D`` at ``z = e^(j w dt)`` (n, outputs, inputs), as
    :meth:`~psm.control.base.DiscreteStateSpace.frequency_response`, in ``O(states^2)`` per
    frequency instead of ``O(states^3)``: the complex Schur form ``A = U T U^H``
    (:func:`scipy.linalg.schur`, unitary ``U``, ``T`` upper triangular), then per
    frequency the row vector ``y = C U (z E - T)^-1`` by forward substitution (every
    frequency at once) and ``y U^H B`` (an 84-state controller on the 40 000 frequencies of
    a Parseval grid: about 1 s instead of 30 s)."""
    from scipy.linalg import schur

    f = np.asarray(freq_hz, dtype=float).ravel()
    n = r.states
    if n == 0:
        return r.frequency_response(f)
    t, u = schur(r.a.astype(complex), output="complex")
    ct = r.c @ u  # (p, n)
    bt = u.conj().T @ r.b  # (n, m)
    z = np.exp(2j * np.pi * f * r.dt)
    # (z E - T)^T y^T = ct^T, lower triangular: y_i = (ct_i + sum_(j<i) T_ji y_j) / (z - T_ii)
    y = np.empty((n, f.size, ct.shape[0]), dtype=complex)
    for i in range(n):
        acc = np.broadcast_to(ct[:, i], (f.size, ct.shape[0])).astype(complex)
        if i:
            acc = acc + np.tensordot(t[:i, i], y[:i], axes=(0, 0))
        y[i] = acc / (z - t[i, i])[:, None]
    return np.asarray(np.einsum("jfo,jc->foc", y, bt) + r.d)
