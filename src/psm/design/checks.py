"""The rules a design must obey beyond its file format: part inertias and the geometry.

Each check raises a :class:`~psm.errors.DesignError` naming the field, the value and the
rule; the limits are module constants so a test or a reader can cite them.
"""

from __future__ import annotations

import numpy as np

from psm.design.schema import Design, PayloadMode, RigidPart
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
