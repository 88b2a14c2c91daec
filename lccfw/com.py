"""``lccfw.com``: a stable import path. Its names now live in :mod:`lccfw.sim.falls`,
:mod:`lccfw.sim.kinematics`, :mod:`lccfw.sim.support` (docs/layout.md); they are re-exported here
unchanged, so code written against this path keeps working. Nothing inside lccfw imports this
module."""

from lccfw.sim.falls import EpisodeFallCheck, FallChecker, FallStatus
from lccfw.sim.kinematics import (
    CONTACT_DISTANCE,
    SOLE_ON_FLOOR_TOL,
    CenterOfMassModel,
    pinocchio_model_info,
    pose_problems,
)
from lccfw.sim.support import (
    SURELY_INSIDE,
    SURELY_OUTSIDE_M,
    convex_hull,
    signed_distance_to_polygon,
    support_margin,
    support_margins,
)

__all__ = [
    "pinocchio_model_info",
    "CenterOfMassModel",
    "FallStatus",
    "FallChecker",
    "EpisodeFallCheck",
    "convex_hull",
    "signed_distance_to_polygon",
    "support_margin",
    "support_margins",
    "CONTACT_DISTANCE",
    "SOLE_ON_FLOOR_TOL",
    "SURELY_INSIDE",
    "SURELY_OUTSIDE_M",
    "pose_problems",
]
