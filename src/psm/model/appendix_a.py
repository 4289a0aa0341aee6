"""The paper's approximate leg inertia (Appendix A, Eq. A1-A25).

Conventions: docs/conventions.md, section "Appendix A: leg inertia".

Each leg's kinetic energy is written in the velocities of its two joint points. With
``n_i`` the leg direction, ``l_i`` its length and ``P_i = E - n_i n_i^T``, the leg's
angular velocity perpendicular to its axis is ``w_i = P_i (v_p,i - v_b,i) / l_i`` exactly
(the time derivative of ``l_i n_i``). Appendix A then assumes

- tiny parts (U-joint crosses, S-joint balls) massless;
- every leg part axisymmetric with its centre of mass on the leg axis (A12);
- no spin of the leg about its axis (the U-joint normal taken as the leg axis, A8), so a
  part's inertia acts as ``mu E`` with ``mu`` its radial inertia (A13-A15);
- the coarse legs locked: each is one rigid body, its centre of mass at ``rho_c`` from the
  base joint (A3); its energy then depends on ``P_c (v_p - v_b)`` only (the convention
  that extends it off the locked subspace);
- each fine leg two rigid parts joined by the actuator: the upper part (centre of mass at
  ``rho_fu`` from the platform joint) moves with the platform joint point, the lower one
  (``rho_fd`` from the base joint) with the base joint point (A1-A2).

Collected over the legs (A16-A25), with the joint-point Jacobians ``J_p,i = [E,
-[rho_i]x]`` (platform twist about the platform origin, ``rho_i = R r_p,i``) and ``J_b,i =
[E, -[r_b,i]x]`` (base twist about the base origin):

    M_a   = sum_c J_pc^T (m_ac P_c) J_pc + sum_f J_pf^T (m_fu E + m_af P_f) J_pf      (A17)
    M_b'  = sum_c J_bc^T (m_c E + m_bc P_c) J_bc + sum_f J_bf^T (m_fd E + m_bf P_f) J_bf (A20)
    M_ab  = -sum_c m_abc J_pc^T P_c J_bc - sum_f m_abf J_pf^T P_f J_bf               (A23)

The leg parameters are read from the design's parts: the coarse leg merges its lower and
upper parts at the current length; a part's radial inertia ``mu`` is the mean of its two
moments about the axis-normal directions (a non-axisymmetric part is an Appendix A error);
off-axis centre-of-mass offsets and inertia about the axis are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from psm.design import Design, RigidPart
from psm.model.kinematics import Geometry, leg_vectors
from psm.model.rotations import skew

Array = NDArray[np.float64]


def _axial(part: RigidPart) -> tuple[float, float, float]:
    """(mass [kg], centre of mass along the leg axis [m], radial inertia mu [kg*m^2])."""
    mu = 0.5 * float(part.inertia[0, 0] + part.inertia[1, 1])
    return part.mass, float(part.com[2]), mu


@dataclass(frozen=True)
class CoarseLeg:
    """A locked coarse leg as one body (A3): mass, centre of mass from the base joint
    along the axis, radial inertia about that centre of mass, length."""

    m: float  # m_c [kg]
    rho: float  # rho_c [m]
    mu: float  # mu_c [kg*m^2]
    length: float  # l_c [m]

    @property
    def m_a(self) -> float:  # A18
        return (self.mu + self.m * self.rho**2) / self.length**2

    @property
    def m_b(self) -> float:  # A21
        return self.m_a - 2.0 * self.m * self.rho / self.length

    @property
    def m_ab(self) -> float:  # A24
        return self.m_a - self.m * self.rho / self.length


@dataclass(frozen=True)
class FineLeg:
    """A fine leg's two parts (A1-A2): upper (platform side) and lower (base side)."""

    m_u: float  # m_fu [kg]
    rho_u: float  # rho_fu, from the platform joint towards the base [m]
    mu_u: float  # mu_fu [kg*m^2]
    m_d: float  # m_fd [kg]
    rho_d: float  # rho_fd, from the base joint towards the platform [m]
    mu_d: float  # mu_fd [kg*m^2]
    length: float  # l_f [m]

    @property
    def _numerator(self) -> float:
        return self.mu_u + self.m_u * self.rho_u**2 + self.mu_d + self.m_d * self.rho_d**2

    @property
    def m_a(self) -> float:  # A19
        return self._numerator / self.length**2 - 2.0 * self.m_u * self.rho_u / self.length

    @property
    def m_b(self) -> float:  # A22
        return self._numerator / self.length**2 - 2.0 * self.m_d * self.rho_d / self.length

    @property
    def m_ab(self) -> float:  # A25
        return (
            self._numerator / self.length**2
            - (self.m_u * self.rho_u + self.m_d * self.rho_d) / self.length
        )


def coarse_leg(design: Design, length: float) -> CoarseLeg:
    """The merged coarse leg at ``length`` [m]: lower part in the leg frame at the U joint,
    upper part in the leg frame at the S joint, ``length`` further along the axis."""
    m_l, z_l, mu_l = _axial(design.parts.coarse_lower)
    m_u, z_u, mu_u = _axial(design.parts.coarse_upper)
    m = m_l + m_u
    z_u_from_base = length + z_u
    rho = (m_l * z_l + m_u * z_u_from_base) / m
    mu = mu_l + m_l * (z_l - rho) ** 2 + mu_u + m_u * (z_u_from_base - rho) ** 2
    return CoarseLeg(m=m, rho=rho, mu=mu, length=length)


def fine_leg(design: Design, length: float) -> FineLeg:
    m_d, z_d, mu_d = _axial(design.parts.fine_lower)
    m_u, z_u, mu_u = _axial(design.parts.fine_upper)
    return FineLeg(m_u=m_u, rho_u=-z_u, mu_u=mu_u, m_d=m_d, rho_d=z_d, mu_d=mu_d, length=length)


@dataclass(frozen=True)
class LegMatrices:
    """The leg blocks of Eq. 21 [kg, kg*m, kg*m^2]: ``T_legs = 1/2 [qd_p; qd_b]^T [[M_a,
    M_ab], [M_ab^T, M_b']] [qd_p; qd_b]``, platform twist about the platform origin and
    base twist about the base origin, both in base axes."""

    m_a: Array
    m_b: Array  # M_b' (the paper's M_beta)
    m_ab: Array

    def full(self) -> Array:
        """The 12x12 form ``[[M_a, M_ab], [M_ab^T, M_b']]``."""
        return np.block([[self.m_a, self.m_ab], [self.m_ab.T, self.m_b]])


def leg_matrices(design: Design, g: Geometry, t: ArrayLike, r: ArrayLike) -> LegMatrices:
    """Appendix A leg matrices (A17, A20, A23) at the platform pose ``(t, R)``."""
    r = np.asarray(r, dtype=float)
    legs = leg_vectors(g, t, r)
    lengths = np.linalg.norm(legs, axis=-1)
    n = legs / lengths[:, None]
    rho = g.platform_points @ r.T
    m_a = np.zeros((6, 6))
    m_b = np.zeros((6, 6))
    m_ab = np.zeros((6, 6))
    eye = np.eye(3)
    for i in range(6):
        p = eye - np.outer(n[i], n[i])
        j_p = np.hstack([eye, -skew(rho[i])])
        j_b = np.hstack([eye, -skew(g.base_points[i])])
        if i < 3:
            c = coarse_leg(design, float(lengths[i]))
            m_a += j_p.T @ (c.m_a * p) @ j_p
            m_b += j_b.T @ (c.m * eye + c.m_b * p) @ j_b
            m_ab -= c.m_ab * (j_p.T @ p @ j_b)
        else:
            f = fine_leg(design, float(lengths[i]))
            m_a += j_p.T @ (f.m_u * eye + f.m_a * p) @ j_p
            m_b += j_b.T @ (f.m_d * eye + f.m_b * p) @ j_b
            m_ab -= f.m_ab * (j_p.T @ p @ j_b)
    return LegMatrices(m_a=m_a, m_b=m_b, m_ab=m_ab)


def idealize(design: Design, name: str | None = None) -> Design:
    """The design reduced to every Appendix A assumption: each leg part a thin
    axisymmetric rod on the leg axis (its mass, its axial centre of mass, radial inertia
    the mean of its two radial moments, zero inertia about the axis), and the U-joint
    crosses, S-joint balls and sockets massless. Geometry, strokes, springs, platform,
    payload and support modules are kept."""
    p = design.parts
    massless = RigidPart(name="", mass=0.0, com=np.zeros(3), inertia=np.zeros((3, 3)))

    def rod(part: RigidPart) -> RigidPart:
        mu = 0.5 * float(part.inertia[0, 0] + part.inertia[1, 1])
        return replace(
            part, com=np.array([0.0, 0.0, part.com[2]]), inertia=np.diag([mu, mu, 0.0]), thin=True
        )

    parts = replace(
        p,
        coarse_lower=rod(p.coarse_lower),
        coarse_upper=rod(p.coarse_upper),
        fine_lower=rod(p.fine_lower),
        fine_upper=rod(p.fine_upper),
        u_cross=replace(massless, name="u_cross"),
        s_ball=replace(massless, name="s_ball"),
        s_socket=replace(massless, name="s_socket"),
    )
    return replace(design, name=name or f"{design.name}_ideal", parts=parts)
