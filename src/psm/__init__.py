"""psm: the pointing and stabilizing manipulator of Zhang et al. (2023), checked.

The analytic model (no engine imported here)::

    import numpy as np
    import psm

    design = psm.reference_design()          # or psm.load_design("my_design.toml")
    g = psm.Geometry.from_design(design)
    a = psm.adjust(g, np.radians([8.5, 0.0, 0.0]))   # coarse displacements a.coarse [m]
    ws = psm.traverse_workspace(g)                   # ws.limits_deg()

Engines live in :mod:`psm.engines.pinocchio` and :mod:`psm.engines.pybullet`; the
validation suite in :mod:`psm.validation` (``psm validate``).
"""

from psm.design import Design, design_from_dict, ideal_design, load_design, reference_design
from psm.errors import (
    ConvergenceError,
    DesignError,
    EngineError,
    FineStrokeError,
    FrequencyGridError,
    ParameterError,
    PsmError,
    SingularConfigurationError,
    StrokeError,
    UrdfError,
    WorkspaceError,
)
from psm.model.adjustment import Adjustment, adjust, adjust_path
from psm.model.appendix_a import idealize, leg_matrices
from psm.model.dynamics import LinearModel, appendix_a_model
from psm.model.kinematics import (
    Geometry,
    Partition,
    Pose,
    check_strokes,
    conditioning,
    displacements,
    forward_kinematics,
    inverse_kinematics,
    jacobians,
    partition,
)
from psm.model.rotations import rotation_base_from_platform, rpy_from_rotation
from psm.model.trajectories import paper_trajectories
from psm.model.workspace import traverse_workspace
from psm.signals.excitation import SupportWrench, support_wrench
from psm.signals.statespace import StateSpace
from psm.signals.timedomain import Measurement, TimeHistory
from psm.urdf import build_urdf, read_closures, write_urdf

__version__ = "0.1.0"

__all__ = [
    "Adjustment",
    "ConvergenceError",
    "Design",
    "DesignError",
    "EngineError",
    "FineStrokeError",
    "FrequencyGridError",
    "Geometry",
    "LinearModel",
    "Measurement",
    "ParameterError",
    "Partition",
    "Pose",
    "PsmError",
    "SingularConfigurationError",
    "StateSpace",
    "StrokeError",
    "SupportWrench",
    "TimeHistory",
    "UrdfError",
    "WorkspaceError",
    "adjust",
    "adjust_path",
    "appendix_a_model",
    "build_urdf",
    "check_strokes",
    "conditioning",
    "design_from_dict",
    "displacements",
    "forward_kinematics",
    "ideal_design",
    "idealize",
    "inverse_kinematics",
    "jacobians",
    "leg_matrices",
    "load_design",
    "paper_trajectories",
    "partition",
    "read_closures",
    "reference_design",
    "rotation_base_from_platform",
    "rpy_from_rotation",
    "support_wrench",
    "traverse_workspace",
    "write_urdf",
]
