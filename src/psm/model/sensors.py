"""What sensors on the fine legs measure, in the analytic model (Eq. 25).

Besides the base motion the feedforward reads, each fine leg can carry

- its relative displacement ``d_f`` [m] and velocity ``d_f'`` [m/s] (a sensor across the
  leg, between its lower and upper parts): ``fine`` and ``fine_velocity``;
- a force sensor in series with the strut (the voice coil, the spring ``K_f`` and the
  damper ``C_f`` in parallel, the sensor between them and the upper joint): the axial force
  the strut passes on, ``F_s = F_f - K_f d_f - C_f d_f'`` [N], ``leg_force``. By the fine
  rows of Eq. 25 (``U11 D_f + U12 Q_b = F_f``) this is the inertial force ``s^2 (M_ef D_f +
  M_efb Q_b)`` of what the strut carries; the inertia of the leg's own upper part between
  the sensor and the joint, which a real sensor would not see, is in ``M_ef`` and is not
  taken out (the upper part is 0.25 kg of a 14.9 kg payload on the reference design).

The outputs are added to :func:`psm.model.stability.realization` (its states, inputs and
outputs unchanged, these after them), so every loop built on that realization can read them.
"""

from __future__ import annotations

import numpy as np

from psm.model import stability as st
from psm.model.dynamics import LinearModel
from psm.signals.statespace import StateSpace

#: The fine legs' measurement groups: name -> channels.
LEG_SENSORS = (("fine", 3), ("fine_velocity", 3), ("leg_force", 3))


def sensed_realization(model: LinearModel) -> StateSpace:
    """:func:`psm.model.stability.realization` of ``model`` with the outputs of
    :data:`LEG_SENSORS` after its own: states ``(q, q')``, ``q = (d_f, q_b, x_m)``."""
    ss = st.realization(model)
    n = ss.a.shape[0] // 2
    fine = np.zeros((3, 2 * n))
    fine[:, :3] = np.eye(3)
    rate = np.zeros((3, 2 * n))
    rate[:, n : n + 3] = np.eye(3)
    force = -model.k_f @ fine - model.c_f @ rate
    m_in = ss.d.shape[1]
    d_force = np.zeros((3, m_in))
    d_force[:, ss.input("fine_force")] = np.eye(3)
    return StateSpace(
        a=ss.a, b=ss.b,
        c=np.vstack([ss.c, fine, rate, force]),
        d=np.vstack([ss.d, np.zeros((6, m_in)), d_force]),
        inputs=ss.inputs, outputs=(*ss.outputs, *LEG_SENSORS), states=ss.states,
    )  # fmt: skip
