"""Rigid-body inertia in the twist coordinates of the analytic model.

A twist ``(v, omega)`` is the velocity ``v`` of a reference point and the angular
velocity ``omega``, both in one frame. The kinetic energy of a rigid body is
``1/2 twist^T M twist`` with (paper Eq. 20 and 23)

    M = [[m E, -m [rho]x], [m [rho]x, I_o]],   I_o = I_c + m [rho]x^T [rho]x,

``rho`` the centre of mass relative to the reference point and ``I_c`` the inertia about
the centre of mass, all in the frame of the twist.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.design import Design, RigidPart
from psm.model.rotations import skew

Array = NDArray[np.float64]


def spatial_inertia(mass: float, com: ArrayLike, inertia_com: ArrayLike) -> Array:
    """6x6 mass matrix [kg, kg*m, kg*m^2] of a body about the reference point (Eq. 20)."""
    c = skew(np.asarray(com, dtype=float))
    out = np.zeros((6, 6))
    out[:3, :3] = mass * np.eye(3)
    out[:3, 3:] = -mass * c
    out[3:, :3] = mass * c
    out[3:, 3:] = np.asarray(inertia_com, dtype=float) + mass * c.T @ c
    return out


def part_inertia(part: RigidPart, position: ArrayLike, rotation: ArrayLike) -> Array:
    """Spatial inertia of ``part`` whose frame sits at ``position`` with ``rotation``
    (part axes to the reference axes), about the reference point."""
    r = np.asarray(rotation, dtype=float)
    com = np.asarray(position, dtype=float) + r @ part.com
    return spatial_inertia(part.mass, com, r @ part.inertia @ r.T)


def twist_transfer(offset: ArrayLike) -> Array:
    """``T`` with ``twist_at_p = T twist_at_o`` for a point ``p = o + offset``:
    ``v_p = v_o + omega x offset``. A mass matrix about ``p`` is ``T^T M_p T`` about ``o``."""
    out = np.eye(6)
    out[:3, 3:] = -skew(np.asarray(offset, dtype=float))
    return out


def platform_inertia(design: Design) -> Array:
    """``M_p`` (Eq. 20): platform, payload and S-joint sockets, rigid, about the platform
    origin, in platform axes."""
    p = design.parts
    m = part_inertia(p.platform, np.zeros(3), np.eye(3)) + part_inertia(
        p.payload, np.zeros(3), np.eye(3)
    )
    for leg in design.legs:
        m = m + part_inertia(p.s_socket, leg.platform_joint, np.eye(3))
    return m
