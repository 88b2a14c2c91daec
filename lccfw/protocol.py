"""``lccfw.protocol``: a stable import path. Its names now live in :mod:`lccfw.core.records`,
:mod:`lccfw.learning.evaluator`, :mod:`lccfw.learning.experiment`, :mod:`lccfw.learning.runner`
(docs/layout.md); they are re-exported here unchanged, so code written against this path keeps
working. Nothing inside lccfw imports this module."""

from lccfw.core.records import EpisodeSpec, Evaluation, StageResult
from lccfw.learning.evaluator import Evaluator
from lccfw.learning.experiment import IDENTITY_QUAT, Experiment, evaluator_from_config, families_by_role, layer_role
from lccfw.learning.runner import ProgressFn, ProtocolResult, ProtocolRunner, StagePlan, StageProgress, run_protocol

__all__ = [
    "Experiment",
    "EpisodeSpec",
    "Evaluation",
    "Evaluator",
    "evaluator_from_config",
    "families_by_role",
    "layer_role",
    "StagePlan",
    "StageResult",
    "ProtocolResult",
    "ProtocolRunner",
    "StageProgress",
    "run_protocol",
    "IDENTITY_QUAT",
    "ProgressFn",
]
