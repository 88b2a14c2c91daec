"""``lccfw.config``: a stable import path. Its names now live in :mod:`lccfw.core.config`,
:mod:`lccfw.core.config_load`, :mod:`lccfw.core.robot_toml` (docs/layout.md); they are re-exported
here unchanged, so code written against this path keeps working. Nothing inside lccfw imports this
module."""

from lccfw.core.config import (
    AGGREGATE_ROW,
    CONDITION_PERTURBATIONS,
    MAX_CONTROL_STEPS,
    MAX_DEFAULT_WORKERS,
    MAX_DURATION_S,
    MAX_ITERATIONS,
    NOMINAL_CONDITION,
    STAGE1_ITERATIONS,
    STAGE2_ITERATIONS,
    TOML_INT_MAX,
    BackendSection,
    ConditionConfig,
    Config,
    ControllerConfig,
    ExecutionConfig,
    FallConfig,
    LearnerSection,
    PluginSection,
    ProtocolConfig,
    TaskConfig,
)
from lccfw.core.config_load import (
    check_data,
    config_document,
    dump_config,
    load_config,
    parse_set,
    read_toml,
    resolve_plugin_options,
    validate_config,
)
from lccfw.core.robot_toml import ROBOT_TASK_KEYS

__all__ = ["Config", "load_config", "validate_config", "read_toml", "parse_set", "resolve_plugin_options", "dump_config", "config_document", "AGGREGATE_ROW", "BackendSection", "CONDITION_PERTURBATIONS", "ConditionConfig", "ControllerConfig", "ExecutionConfig", "FallConfig", "LearnerSection", "MAX_CONTROL_STEPS", "MAX_DEFAULT_WORKERS", "MAX_DURATION_S", "MAX_ITERATIONS", "NOMINAL_CONDITION", "PluginSection", "ProtocolConfig", "ROBOT_TASK_KEYS", "STAGE1_ITERATIONS", "STAGE2_ITERATIONS", "TOML_INT_MAX", "TaskConfig", "check_data"]
