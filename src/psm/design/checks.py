"""The rules a design must obey beyond its file format: part inertias and the geometry.

Each check raises a :class:`~psm.errors.DesignError` naming the field, the value and the
rule; the limits are module constants so a test or a reader can cite them.
"""

from __future__ import annotations

import re
import warnings
from typing import Any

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
#: Highest filter order [-]: the orders over which psm.control.feedforward.filter_realization was
#: measured to reproduce its design (second-order sections: within 6e-13 of the peak
#: response for orders 1-40, Chebyshev II stop bands 10 Hz to Nyquist and Butterworth
#: corners 1e-4 to 10 Hz, continuous and digital at 1e-4 and 2e-4 s, on four OpenBLAS
#: kernels; tests/test_bad_input.py). Beyond about 80 the designs themselves leave double
#: precision: an analog design's response is a product of 80 root distances of up to
#: 3e4 rad/s (1e356, a NaN), and from about 1e3 scipy's gain is NaN. The paper uses 9
#: (low-pass) and 2 (high-pass).
MAX_FILTER_ORDER = 40
#: Deepest low-pass stop-band attenuation [dB]: the stop-band gain ``10^(-A/20)`` must stay
#: above double-precision round-off of the pass band's unit gain, ``20 log10(1/eps)`` =
#: 313 dB (deeper, scipy's design overflows from about 3e3 dB, a traceback).
MAX_ATTENUATION_DB = float(-20.0 * np.log10(np.finfo(float).eps))
#: Shallowest low-pass stop-band attenuation [dB]: the stop-band gain must differ from the
#: pass band's by more than round-off, ``20 log10(1/(1 - eps))`` = 1.9e-15 dB (below
#: about 1e-16 dB scipy's design divides by zero).
MIN_ATTENUATION_DB = float(-20.0 * np.log10(1.0 - np.finfo(float).eps))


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


def check_filters(
    control: Control, dt: float, band: tuple[float, float], path: str = "control"
) -> None:
    """The controller's filters are sound designs: each order at most
    :data:`MAX_FILTER_ORDER`, the low-pass attenuation between :data:`MIN_ATTENUATION_DB`
    and :data:`MAX_ATTENUATION_DB`, the high-pass corner below the low-pass stop band, the
    stop band below Nyquist at ``dt``, and each filter, designed continuous and digitally
    at ``dt`` (psm.control.feedforward's ``Filters`` and ``discrete_filters``), finite with its
    poles strictly stable (``Re s < 0``, ``|z| < 1``). Their state-space realization
    (second-order sections from the designed roots) reproduces any such design to
    round-off (measured: :data:`MAX_FILTER_ORDER`), so it is no condition on the design.
    ``band`` (the disturbance band [Hz]) served a realization check that is gone; it stays
    so that callers need no change."""
    del band
    for key in ("lowpass_order", "highpass_order"):
        order = getattr(control, key)
        if order > MAX_FILTER_ORDER:
            raise DesignError(
                f"{path}.{key}",
                order,
                f"at most {MAX_FILTER_ORDER}: the orders whose state-space realization is "
                f"verified against the design (beyond ~80 the designs leave double precision)",
            )
    att = control.lowpass_attenuation
    if not MIN_ATTENUATION_DB <= att <= MAX_ATTENUATION_DB:
        raise DesignError(
            f"{path}.lowpass_attenuation",
            att,
            f"must lie in [{MIN_ATTENUATION_DB:.2g}, {MAX_ATTENUATION_DB:.4g}] dB: a stop-band "
            f"gain that double precision tells from the pass band's and from zero",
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
    for which, step, (z, p, k) in _designs(control, dt):
        field = "highpass_corner" if which == "high-pass" else "lowpass_stop"
        where = "continuous" if step is None else f"digitally at the {step:g} s step"
        finite = bool(np.all(np.isfinite(z)) and np.all(np.isfinite(p)) and np.isfinite(k))
        margin = -p.real if step is None else 1.0 - np.abs(p)
        if finite and k != 0.0 and np.all(margin > 0.0):
            continue
        if not (finite and k != 0.0):
            how = "is not finite (gain or roots)"
        elif step is None:
            how = f"has a pole at Re s = {float(np.max(p.real)):.3g} rad/s, not stable"
        else:
            spec = (
                f"corner {control.highpass_corner:g} Hz, order {control.highpass_order}"
                if which == "high-pass"
                else f"stop edge {control.lowpass_stop:g} Hz, order {control.lowpass_order}, "
                f"attenuation {control.lowpass_attenuation:g} dB"
            )
            how = (
                f"has a pole at |z| = {float(np.max(np.abs(p))):.17g}, not strictly inside "
                f"|z| < 1: its poles ({spec}) lie within round-off of z = 1"
            )
        raise DesignError(
            f"{path}.{field}",
            getattr(control, field),
            f"the {which} filter designed {where} {how}",
        )


def _designs(control: Control, dt: float) -> list[tuple[str, float | None, tuple[Any, Any, float]]]:
    """The four designed filters: (high-pass or low-pass, ``None`` or the step, zpk)."""
    from psm.control import feedforward as ff

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # a NaN gain is refused, not warned
        analog = ff.Filters.from_control(control)
        hp, lp = ff.discrete_filters(control, dt)
    return [
        ("high-pass", None, analog.highpass),
        ("low-pass", None, analog.lowpass),
        ("high-pass", dt, hp),
        ("low-pass", dt, lp),
    ]
