"""``lccfw.robot``: a stable import path. Its names now live in :mod:`lccfw.core.description`,
:mod:`lccfw.core.robot_toml`, :mod:`lccfw.sim.robot` (docs/layout.md); they are re-exported here
unchanged, so code written against this path keeps working. Nothing inside lccfw imports this
module."""

from lccfw.core.description import (
    PLACEHOLDER_LIMIT,
    JointInfo,
    RobotDescription,
    available_robots,
    load_description,
    robot_files_hash,
    urdf_problems,
)
from lccfw.core.robot_toml import LIMIT_KEYS, ROBOT_TOML_KEYS, SERVO_DEFAULTS, SERVO_REFERENCE_EFFORT, Servo
from lccfw.sim.robot import (
    DIVERGENCE_BOX_XY,
    DIVERGENCE_BOX_Z,
    DIVERGENCE_COM_BELOW_FLOOR,
    DIVERGENCE_MAX_SPEED,
    DIVERGENCE_SPEED_FACTOR,
    PERTURBATIONS,
    BackendOptions,
    BlockLoop,
    InitialState,
    ModelInfo,
    Observation,
    Push,
    Robot,
    Samples,
    check_state,
    clip,
    divergence_speeds,
    unsupported_perturbation,
)

__all__ = ["BackendOptions", "BlockLoop", "Samples", "ModelInfo", "JointInfo", "Servo", "SERVO_DEFAULTS", "RobotDescription", "InitialState", "Observation", "Push", "Robot", "PERTURBATIONS", "available_robots", "load_description", "DIVERGENCE_BOX_XY", "DIVERGENCE_BOX_Z", "DIVERGENCE_COM_BELOW_FLOOR", "DIVERGENCE_MAX_SPEED", "DIVERGENCE_SPEED_FACTOR", "LIMIT_KEYS", "PLACEHOLDER_LIMIT", "ROBOT_TOML_KEYS", "SERVO_REFERENCE_EFFORT", "check_state", "clip", "divergence_speeds", "robot_files_hash", "unsupported_perturbation", "urdf_problems"]
