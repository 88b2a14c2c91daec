"""Learning under several conditions (``protocol.conditions``): every candidate is evaluated under
each condition, and the learner is told one cost per candidate, the mean or the max over them
(``protocol.aggregate``).

A condition is an engine (``backend``, with its ``options``) and the perturbations of
``lccfw robustness`` (:mod:`lccfw.analysis.robustness`: mass, friction, joint_noise, delay, sensor_noise,
push), drawn

- ``per_evaluation`` (the default): afresh for every evaluation, keyed by its number in
  history.csv, so the two candidates of a wp iteration meet different robots;
- ``per_iteration``: once per learner iteration, shared by the iteration's candidates (common
  random numbers: the learner compares its candidates on the same robot);
- ``fixed``: once for the whole run.

Every draw comes from ``SeedSequence([seed, TAG], spawn_key=(name key, kind, ...))``: a function
of the run's seed, the condition's name and the evaluation's number (or the stage and iteration),
never of the worker that runs it, the order episodes finish in or where a run was resumed. Naming
the condition (not its position) in the key keeps a condition's draws when others are added. The
baseline and final episodes of a drawn condition share one draw of their own.

A condition without ``options`` on the run's backend uses the run's ``[backend]`` options; on
another backend it uses that engine's defaults. config.toml holds every condition's resolved options.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from lccfw.core.config import BackendSection, ConditionConfig
from lccfw.core.config_load import resolve_plugin_options
from lccfw.core.exceptions import InvalidConfig, LccfwError
from lccfw.core.records import ConditionOutcome, EpisodeSpec, Evaluation
from lccfw.sim.perturbations import Condition, RobustnessOptions, draw_condition
from lccfw.sim.robot import unsupported_perturbation

if TYPE_CHECKING:
    from lccfw.core.records import EpisodeResult
    from lccfw.learning.experiment import Experiment
    from lccfw.sim.perturbations import Condition, RobustnessOptions

__all__ = [
    "ConditionSetting",
    "ConditionSpec",
    "ConditionResult",
    "resolve_conditions",
    "draw",
    "aggregate_cost",
    "aggregate_row",
    "TAG",
]

#: the second entropy word of every condition's seed ("cond"): draws independent of the learners'
TAG = 0x636F6E64
#: the spawn-key kinds: what a draw is keyed by
_PER_EVALUATION, _PER_ITERATION, _FIXED, _FINAL = 0, 1, 2, 3


@dataclass(frozen=True)
class ConditionSetting:
    """One of ``protocol.conditions``, resolved against the registry (small, picklable)."""

    index: int
    name: str
    backend: str
    draw: str
    perturbation: RobustnessOptions
    backend_options: dict[str, Any]  # the engine's options, resolved

    @property
    def engine_key(self) -> tuple[str, str]:
        """Conditions with the same key share a robot in each worker."""
        import json

        return self.backend, json.dumps(self.backend_options, sort_keys=True)

    def document(self) -> dict[str, Any]:
        p = self.perturbation
        return {
            "name": self.name,
            "backend": self.backend,
            "draw": self.draw,
            "perturbations": {
                "mass": p.mass,
                "friction": p.friction,
                "joint_noise": p.joint_noise,
                "delay": p.delay,
                "sensor_noise": p.sensor_noise,
                "push": p.push,
            },
            "options": self.backend_options,
        }


@dataclass(frozen=True)
class ConditionSpec(EpisodeSpec):
    """An episode under condition ``condition_index`` of the run, with its drawn perturbation
    (``perturbation`` None: nothing perturbed)."""

    condition_index: int = 0
    condition: Condition | None = None  # the name lccfw.learning.evaluator.RobustnessEvaluator reads


@dataclass
class ConditionResult:
    """The baseline and final episodes under one condition (result.json's ``conditions``)."""

    setting: ConditionSetting
    drawn: Condition  # the perturbation both episodes ran under
    baseline: EpisodeResult
    final: EpisodeResult
    joint_names: tuple[str, ...] = ()  # the robot's joints (for the joint noise of drawn_document)

    @property
    def drawn_document(self) -> dict[str, Any]:
        return self.drawn.document(self.joint_names)


def resolve_conditions(experiment: Experiment) -> tuple[ConditionSetting, ...]:
    """The run's conditions, each checked: a registered backend that supports its perturbations,
    options that backend accepts, a delay no longer than the episode. () without conditions."""
    config = experiment.config
    given: list[ConditionConfig] | None = config.protocol.conditions
    if given is None:
        return ()
    out = []
    for k, c in enumerate(given):
        where = f"protocol.conditions[{k}] ('{c.name}')"
        backend = c.backend if c.backend is not None else config.backend.name
        try:
            experiment.registry.get("backend", backend)
            cls = experiment.registry.load("backend", backend)
        except LccfwError as exc:
            raise InvalidConfig(f"invalid configuration: {where}.backend: {exc}") from None
        for key in ("mass", "friction", "push"):
            if getattr(c, key) and key not in cls.perturbations:
                raise InvalidConfig(f"invalid configuration: {where}: " + unsupported_perturbation(cls, key, key))
        if c.delay > experiment.task.n_steps:
            raise InvalidConfig(
                f"invalid configuration: {where}.delay must be at most the episode's {experiment.task.n_steps} control steps, got {c.delay}"
            )
        if c.options is not None:
            values = dict(c.options)
        elif backend == config.backend.name:
            values = dict(config.backend.model_extra or {})
        else:
            values = {}
        options = resolve_plugin_options(f"protocol.conditions[{k}].options", cls.Options, values)
        perturbation = RobustnessOptions(
            samples=1,
            seed=0,
            mass=c.mass,
            friction=c.friction,
            joint_noise=c.joint_noise,
            delay=c.delay,
            sensor_noise=c.sensor_noise,
            push=c.push,
        )
        out.append(
            ConditionSetting(
                k, c.name, backend, c.draw, perturbation, options.model_dump(mode="json", exclude_none=True)
            )
        )
    return tuple(out)


def condition_experiment(experiment: Experiment, setting: ConditionSetting) -> Experiment:
    """The experiment of a condition's engine: the run's, with that backend and its options."""
    config = experiment.config
    if setting.backend == config.backend.name and setting.backend_options == experiment.backend_options.model_dump(
        mode="json", exclude_none=True
    ):
        return experiment
    protocol = config.protocol.model_copy(update={"conditions": None})
    variant = config.model_copy(
        update={"backend": BackendSection(name=setting.backend, **setting.backend_options), "protocol": protocol}
    )
    return type(experiment)(variant, registry=experiment.registry, learner=False)


def _name_key(name: str) -> int:
    return int.from_bytes(hashlib.sha256(name.encode()).digest()[:8], "little")


def draw(
    experiment: Experiment,
    setting: ConditionSetting,
    *,
    evaluation: int | None = None,
    stage_index: int = 0,
    iteration: int = 0,
) -> Condition:
    """The perturbation of ``setting`` for history row ``evaluation`` (of learning stage
    ``stage_index``, learner iteration ``iteration``); ``evaluation=None``: the baseline and final
    episodes' draw."""
    if not setting.perturbation.used:
        return Condition(0)
    name = _name_key(setting.name)
    if setting.draw == "fixed":
        key: tuple[int, ...] = (name, _FIXED)
    elif evaluation is None:
        key = (name, _FINAL)
    elif setting.draw == "per_iteration":
        key = (name, _PER_ITERATION, stage_index, iteration)
    else:
        key = (name, _PER_EVALUATION, evaluation)
    seq = np.random.SeedSequence([experiment.config.seed, TAG], spawn_key=key)
    desc = experiment.description
    return draw_condition(
        setting.perturbation, seq, links=desc.links, joints=desc.joint_names, duration=experiment.task.duration
    )


def condition_spec(spec: EpisodeSpec, setting: ConditionSetting, drawn: Condition) -> ConditionSpec:
    return ConditionSpec(
        spec.stage,
        spec.joints,
        spec.fixed_base,
        spec.pid_gains,
        spec.coordination,
        condition_index=setting.index,
        condition=None if drawn.nominal else drawn,
    )


def outcome(name: str, r: EpisodeResult) -> ConditionOutcome:
    return ConditionOutcome(
        name,
        r.cost,
        r.fell,
        r.time_on_ground_s,
        r.one_leg_stand and not r.fell,
        r.goal_reached,
        r.one_leg_time_s,
        r.diverged is not None,
    )


def aggregate_cost(costs: Sequence[float], how: str) -> float:
    """The learner's cost of a candidate: the mean (summed in condition order) or the max."""
    if how == "max":
        return float(max(costs))
    return float(sum(costs) / len(costs))


def aggregate_row(
    evaluation: int,
    stage: str,
    joint: str,
    iteration: int,
    role: str,
    x: np.ndarray,
    outcomes: Sequence[ConditionOutcome],
    how: str,
) -> Evaluation:
    """The history row the learner sees: cost by ``how``; fell and diverged under any condition;
    one_leg and goal under every one; the times their means."""
    n = len(outcomes)
    return Evaluation(
        evaluation,
        stage,
        joint,
        iteration,
        role,
        aggregate_cost([o.cost for o in outcomes], how),
        any(o.fell for o in outcomes),
        float(sum(o.time_on_ground_s for o in outcomes) / n),
        all(o.one_leg for o in outcomes),
        tuple(x.tolist()),
        all(o.goal for o in outcomes),
        float(sum(o.one_leg_time_s for o in outcomes) / n),
        diverged=any(o.diverged for o in outcomes),
        conditions=tuple(outcomes),
    )
