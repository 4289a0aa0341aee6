"""The rules a design must obey beyond its file format: part inertias and the geometry.

Each check raises a :class:`~psm.errors.DesignError` naming the field, the value and the
rule; the limits are module constants so a test or a reader can cite them.
"""

from __future__ import annotations

import re
import warnings
from dataclasses import replace

import numpy as np

from psm.design.schema import Control, Design, PayloadMode, RigidPart
from psm.errors import DesignError

#: Two joint centres closer than this cannot both be built [m]; a 6-3 arrangement (paired
#: joints merged into one) is outside the model.
MIN_JOINT_SEPARATION = 1e-3
#: Smallest singular value of the 3x3 matrix of unit leg directions (N_c or N_f, Eq. 6)
#: below which the three directions count as linearly dependent [-] (about 0.06 deg).
MIN_DIRECTION_SINGULAR_VALUE = 1e-3
#: A stated nominal length must match the geometry to this [m] (round-off of the file).
NOMINAL_LENGTH_TOLERANCE = 1e-9
#: A stated first U-joint axis must be perpendicular to the leg at home to this [-].
U_AXIS_TOLERANCE = 1e-9
#: Relative round-off allowed in the inertia checks [-].
INERTIA_RTOL = 1e-12
#: A payload mode's part must leave at least this fraction of the payload's mass [-]: the
#: rest carries the hinge, and a rest of round-off mass has no meaningful inertia.
MIN_PAYLOAD_REST_FRACTION = 1e-6
#: A name (of the design, a leg, an array joint, a payload mode) is an identifier: it
#: becomes part of file names (``psm_<name>_<hash>.urdf``) and of URDF link and joint
#: names, so no path separator, dot, space or markup can get in.
NAME_PATTERN = re.compile(r"[A-Za-z][A-Za-z0-9_]*")
#: Longest name [characters]: ``psm_<name>_<tag>_<12 hex>.urdf`` stays far below the
#: 255-byte file-name limit of common file systems.
MAX_NAME_LENGTH = 64
#: Highest filter order [-] the checks design at all (each lower order is then checked by
#: its realization, below): at order 40 every Chebyshev II stop band measured (10, 1000
#: and 3500 Hz; continuous and digital at 1e-4 s) realizes unstable or non-finite, and
#: from about 80 the companion matrix overflows (scipy designs any order, with a NaN gain
#: from ~1e3 on: a silent NaN filter).
MAX_FILTER_ORDER = 40
#: A filter as realized in state space (psm.feedforward: a balanced companion form of its
#: polynomial, continuous and at the time step) must reproduce its designed zeros and
#: poles over the disturbance band to this fraction of its peak response [-]: a tenth of
#: the 1e-6 relative the stability gates allow between loop roots, so that the
#: realization cannot use up an agreement tolerance. The companion form loses accuracy
#: as the order grows and as the band edge falls relative to the sampling rate (its
#: poles crowd towards z = 1); the shipped filters realize to 1e-8 (high-pass) and 5e-12
#: (low-pass) at 1e-4 s.
REALIZATION_RTOL = 1e-7
#: Points per filter in the realization check, log-spaced over the disturbance band.
REALIZATION_POINTS = 200


def check_name(value: str, path: str) -> None:
    """``value`` is an identifier of at most :data:`MAX_NAME_LENGTH` characters."""
    if not NAME_PATTERN.fullmatch(value) or len(value) > MAX_NAME_LENGTH:
        raise DesignError(
            path,
            value,
            f"must be an identifier: a letter then letters, digits or '_', at most "
            f"{MAX_NAME_LENGTH} characters (it names files, URDF links and joints)",
        )


def check_part(part: RigidPart, path: str, *, may_be_massless: bool) -> None:
    """Mass non-negative (positive unless the part may be massless), inertia symmetric,
    positive definite (semi-definite about the axis of a thin part), principal moments
    obeying the triangle inequality."""
    if part.mass < 0.0:
        raise DesignError(f"{path}.mass", part.mass, "mass must not be negative")
    inertia = part.inertia
    scale = max(float(np.max(np.abs(inertia))), 1e-300)
    if part.mass == 0.0:
        if not may_be_massless:
            raise DesignError(f"{path}.mass", 0.0, "this part must have a positive mass")
        if np.any(inertia != 0.0):
            raise DesignError(
                f"{path}.inertia", inertia.tolist(), "a massless part must have zero inertia"
            )
        return
    moments, axes = np.linalg.eigh(inertia)
    tol = INERTIA_RTOL * scale
    if part.thin:
        if moments[0] < -tol or moments[1] <= tol:
            raise DesignError(
                f"{path}.inertia",
                inertia.tolist(),
                "a thin part needs two positive moments and a zero one",
            )
        if moments[0] > tol or abs(abs(axes[2, 0]) - 1.0) > 1e-9:
            raise DesignError(
                f"{path}.inertia",
                inertia.tolist(),
                "a thin part has zero inertia about its own axis (part z) only",
            )
    elif moments[0] <= tol:
        raise DesignError(
            f"{path}.inertia",
            inertia.tolist(),
            f"inertia must be positive definite (smallest principal moment "
            f"{moments[0]:.3e} kg*m^2)",
        )
    if moments[2] > moments[0] + moments[1] + tol:
        raise DesignError(
            f"{path}.inertia",
            inertia.tolist(),
            f"principal moments {moments.tolist()} violate the triangle inequality I3 <= I1 + I2",
        )


def check_geometry(design: Design) -> None:
    """Joint separations and leg-direction independence (docs/conventions.md, section
    "Kinematics").

    Raises :class:`DesignError` for coincident joints, for three coarse (or fine) leg
    directions that are linearly dependent at home, and for a singular home pose.
    """
    for label, pts in (
        ("base_joint", design.base_points),
        ("platform_joint", design.platform_points),
    ):
        for i in range(6):
            for j in range(i + 1, 6):
                dist = float(np.linalg.norm(pts[i] - pts[j]))
                if dist < MIN_JOINT_SEPARATION:
                    raise DesignError(
                        f"legs[{design.legs[j].name}].{label}",
                        pts[j].tolist(),
                        f"coincides with leg {design.legs[i].name}: {dist:.3e} m apart, "
                        f"below the minimum separation {MIN_JOINT_SEPARATION:g} m",
                    )
    vec = design.home_translation + design.platform_points - design.base_points
    n = vec / np.linalg.norm(vec, axis=1, keepdims=True)
    for kind, rows in (("coarse", n[:3]), ("fine", n[3:])):
        smin = float(np.linalg.svd(rows, compute_uv=False)[-1])
        if smin < MIN_DIRECTION_SINGULAR_VALUE:
            raise DesignError(
                f"legs ({kind})",
                np.round(rows, 6).tolist(),
                f"the three {kind} leg directions are linearly dependent at home "
                f"(smallest singular value {smin:.3e} < {MIN_DIRECTION_SINGULAR_VALUE:g})",
            )
    rho = design.platform_points  # R = I at home
    j_lp = np.hstack([n, np.cross(rho, n)])
    smin = float(np.linalg.svd(j_lp, compute_uv=False)[-1])
    if smin < MIN_DIRECTION_SINGULAR_VALUE * 1e-2:
        raise DesignError(
            "legs", "home pose", f"J_lp is singular at home (smallest singular value {smin:.3e})"
        )


def check_payload_mode(payload: RigidPart, mode: PayloadMode, path: str = "payload_mode") -> None:
    """A payload mode is physical: a positive frequency, a damping ratio in ``[0, 1)``
    (an underdamped mode), and a part that is a portion of the whole payload
    ``parts.payload``: lighter than it, and leaving a rest whose inertia about its own
    centre of mass is positive definite and obeys the triangle inequality (the rules of
    :func:`check_part`)."""
    if not (np.isfinite(mode.frequency) and mode.frequency > 0.0):
        raise DesignError(f"{path}.frequency", mode.frequency, "a mode frequency must be positive")
    if not (np.isfinite(mode.damping_ratio) and 0.0 <= mode.damping_ratio < 1.0):
        raise DesignError(
            f"{path}.damping_ratio",
            mode.damping_ratio,
            "must lie in [0, 1) (an underdamped mode)",
        )
    limit = payload.mass * (1.0 - MIN_PAYLOAD_REST_FRACTION)
    if mode.part.mass >= limit:
        raise DesignError(
            f"{path}.part.mass",
            mode.part.mass,
            f"the part is a portion of the payload: it must be lighter than "
            f"parts.payload.mass = {payload.mass:g} kg (at most {limit:.9g} kg)",
        )
    rest = mode.remainder(payload)
    try:
        check_part(rest, "rest", may_be_massless=False)
    except DesignError as exc:
        moments = np.linalg.eigvalsh(rest.inertia)
        raise DesignError(
            f"{path}.part.inertia",
            mode.part.inertia.tolist(),
            f"leaves the rest of the payload (parts.payload minus this part) with an "
            f"unphysical inertia about its centre of mass, principal moments "
            f"{np.round(moments, 12).tolist()} kg*m^2: {exc.rule}",
        ) from None


def realization_error(
    control: Control, which: str, dt: float | None, band: tuple[float, float]
) -> float:
    """How far the state-space realization of one of the controller's filters (``which``
    is ``"lowpass"`` or ``"highpass"``; continuous for ``dt`` None, else digital at the
    step ``dt`` [s]) departs from its designed zeros and poles over ``band`` [Hz] (up to
    0.45 of the sampling rate), relative to the peak of the designed response [-];
    infinite for an unstable realization. The filters and their realization are
    psm.feedforward's own (``Filters``, ``discrete_filters``, ``_siso``)."""
    from psm import feedforward as ff

    if dt is None:
        filters = ff.Filters.from_control(control)
        zpk = filters.lowpass if which == "lowpass" else filters.highpass
        hi = band[1]
    else:
        hp, lp = ff.discrete_filters(control, dt)
        zpk = lp if which == "lowpass" else hp
        hi = min(band[1], 0.45 / dt)
    z, p, k = zpk
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # overflow of a high order's poly
        try:
            a, b, c, d = ff._siso(zpk)
        except ValueError:  # the companion matrix overflowed
            return float("inf")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(c))):
        return float("inf")
    eig = np.linalg.eigvals(a)
    if np.any(eig.real >= 0.0) if dt is None else np.any(np.abs(eig) >= 1.0):
        return float("inf")
    w = 2.0 * np.pi * np.logspace(np.log10(band[0]), np.log10(hi), REALIZATION_POINTS)
    x = 1j * w if dt is None else np.exp(1j * w * dt)
    eye = np.eye(a.shape[0])
    realized = np.array([(c @ np.linalg.solve(xi * eye - a, b) + d)[0, 0] for xi in x])
    designed = k * np.prod(x[:, None] - z, axis=1) / np.prod(x[:, None] - p, axis=1)
    return float(np.max(np.abs(realized - designed)) / np.max(np.abs(designed)))


def check_filters(
    control: Control, dt: float, band: tuple[float, float], path: str = "control"
) -> None:
    """Each filter order at most :data:`MAX_FILTER_ORDER`, the high-pass corner below the
    low-pass stop band, the stop band below Nyquist at ``dt``, and every filter realized,
    continuous and at ``dt``, within :data:`REALIZATION_RTOL` over ``band``
    (:func:`realization_error`). A refusal of an order states the highest order that
    realizes at this band edge and step."""
    for key in ("lowpass_order", "highpass_order"):
        order = getattr(control, key)
        if order > MAX_FILTER_ORDER:
            raise DesignError(
                f"{path}.{key}",
                order,
                f"at most {MAX_FILTER_ORDER}: from there on the filter's state-space "
                f"realization is unstable or overflows in double precision",
            )
    if control.highpass_corner >= control.lowpass_stop:
        raise DesignError(
            f"{path}.highpass_corner",
            control.highpass_corner,
            f"must lie below the low-pass stop band, {path}.lowpass_stop = "
            f"{control.lowpass_stop:g} Hz (the controller would pass no band)",
        )
    nyquist = 0.5 / dt
    if not control.lowpass_stop < nyquist:
        raise DesignError(
            f"{path}.lowpass_stop",
            control.lowpass_stop,
            f"must lie below the Nyquist frequency of the {dt:g} s time step, {nyquist:g} Hz",
        )
    for which, key in (("lowpass", "lowpass_order"), ("highpass", "highpass_order")):
        err, step = _worst_realization(control, which, dt, band)
        if err <= REALIZATION_RTOL:
            continue
        order = getattr(control, key)
        best = next(
            (
                n
                for n in range(order - 1, 0, -1)
                if _worst_realization(replace(control, **{key: n}), which, dt, band)[0]
                <= REALIZATION_RTOL
            ),
            None,
        )
        where = "continuous" if step is None else f"digital at the {step:g} s step"
        how = (
            "is unstable"
            if np.isinf(err)
            else f"departs from the designed filter by {err:.1e} of its peak"
        )
        raise DesignError(
            f"{path}.{key}",
            order,
            f"its realization ({where}, psm.feedforward) {how} over "
            f"{band[0]:g}-{band[1]:g} Hz (limit {REALIZATION_RTOL:g}); the highest order "
            f"that realizes at this band edge and step is {best or 'none'}",
        )


def _worst_realization(
    control: Control, which: str, dt: float, band: tuple[float, float]
) -> tuple[float, float | None]:
    """The larger :func:`realization_error` of the continuous filter and the digital one
    at ``dt``, and which (``None``: continuous, else ``dt``)."""
    errors = [(realization_error(control, which, step, band), step) for step in (None, dt)]
    return max(errors, key=lambda e: e[0])
