"""The paper's learning protocol (section 4.3), independent of any particular backend or learner.

Stage 1 learns each task joint's PID alone: the other joints are held at their standing angles.
Joints in ``protocol.suspended_joints`` (hip and knee by default) learn with the base held in the
air, so that they cannot fall (the paper trained them lying down for the same reason); the others
(the back) learn standing, with the fall penalty. Stage 2 learns the coordination layer with all
learned PIDs active, starting from its initial parameters (``W0 = I``).

Everything is built from a :class:`~lccfw.config.Config`. Seeds derive from ``config.seed``
through one ``numpy.random.SeedSequence``: one child per learning stage, in a fixed order.

The candidates of each learner iteration are evaluated by an executor (:mod:`lccfw.executors`:
serial, process pool or Ray), which changes the speed and never the numbers. With a checkpoint
(:mod:`lccfw.checkpoint`) the learning state is saved after every iteration, and a resumed run
ends with exactly the result of an uninterrupted one.

With ``protocol.conditions`` (:mod:`lccfw.conditions`) every evaluation, in both stages and for
the baseline and final episodes, is one episode per condition; the learner is told their
aggregate (``protocol.aggregate``).
"""

from __future__ import annotations

import hashlib
import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from lccfw.com import FallChecker
from lccfw.config import Config, check_data, config_document, resolve_plugin_options
from lccfw.controller import ROLES, Controller, Layer, LayerContext
from lccfw.checkpoint import Checkpoint, RunState, SavedLearner
from lccfw.episode import EpisodeResult, run_episode
from lccfw.exceptions import CheckpointError, InvalidConfig, LccfwError, PluginImportError, did_you_mean
from lccfw.executors import Executor, SerialExecutor
from lccfw.learner import Candidate, Learner
from lccfw.plugins import get_registry
from lccfw.records import EpisodeSpec, Evaluation, Job, StageResult
from lccfw.registry import Registry
from lccfw.robot import InitialState, Robot, load_description, robot_files_hash
from lccfw.task import Task

if TYPE_CHECKING:
    from lccfw.conditions import ConditionResult, ConditionSetting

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
]

IDENTITY_QUAT = np.array([0.0, 0.0, 0.0, 1.0])


class StageProgress(NamedTuple):
    """What a learning stage has done so far, after each learner iteration (for progress displays)."""

    label: str  # "stage 1 back_roll (standing)", "stage 2 coordination"
    stage_index: int  # position in the plan (stage-1 joints first, then stage 2)
    stages: int  # learning stages in the plan
    iteration: int  # learner iterations done in this stage
    iterations: int  # the stage's iteration budget
    evaluations: int  # evaluations done in this stage
    budget: int  # the stage's evaluation budget (iterations x evaluations per iteration, or max_evaluations)
    total_evaluations: int  # evaluations of the whole run so far
    best_cost: float  # the lowest cost evaluated in this stage
    best_one_leg_s: float  # time on one leg of that evaluation [s]
    goal: bool  # an evaluation of this stage reached the goal
    elapsed_s: float  # wall time of the run so far [s]
    stage_elapsed_s: float  # wall time of this stage so far (since the run started or resumed) [s]


@dataclass
class ProtocolResult:
    config: Config
    stage1: list[StageResult]
    stage2: StageResult | None
    baseline: EpisodeResult  # learned PIDs, initial coordination (W = I)
    final: EpisodeResult  # learned PIDs, learned coordination
    history: list[Evaluation]
    pid_gains: dict[str, list[float]]  # layer-1 parameters per joint (PID gains for pid)
    layer2_params: np.ndarray
    layer2_views: dict[str, Any]
    wall_time_s: float
    versions: dict[str, str] = field(default_factory=dict)
    execution: str = "serial"  # how the episodes were run (never changes the numbers)
    #: under ``protocol.conditions``: the baseline and final episodes under each condition
    #: (``baseline`` and ``final`` above are then the first condition's); [] : one nominal condition
    conditions: list[ConditionResult] = field(default_factory=list)

    @property
    def evaluations(self) -> int:
        return len(self.history)

    @property
    def success(self) -> bool:
        """The learned controller reaches the goal configuration on one leg (never fell, only the
        stance foot down, CoM over it, every task joint within the goal tolerance at the end),
        under every condition of ``protocol.conditions``."""
        if self.conditions:
            return all(bool(c.final.goal_reached) for c in self.conditions)
        return bool(self.final.goal_reached)

    @property
    def first_goal_evaluation(self) -> int | None:
        """The first learning evaluation that reached the goal (its number in history.csv)."""
        return next((e.evaluation for e in self.history if e.goal), None)


class Experiment:
    """A validated experiment: robot, task, plugin classes and options, ready to evaluate episodes."""

    def __init__(self, config: Config, *, registry: Registry | None = None, learner: bool = True) -> None:
        """``learner=False``: an experiment that only evaluates episodes (``lccfw evaluate``), so
        the config's learner need not be installed; :attr:`learner_cls` is then None and the
        learner's options are kept as the config gives them."""
        self.config = config
        reg = registry if registry is not None else get_registry()
        self.registry = reg
        self.learns = bool(learner)
        for kind, name in (
            ("backend", config.backend.name),
            *((("learner", config.learner.name),) if learner else ()),
            ("controller", config.controller.layer1),
            ("controller", config.controller.layer2),
        ):
            reg.get(kind, name)  # every name is checked before anything heavy is imported
        self.learner_cls: type[Learner] | None = reg.load("learner", config.learner.name) if learner else None
        self.layer1_cls: type[Layer] = reg.load("controller", config.controller.layer1)
        self.layer2_cls: type[Layer] = reg.load("controller", config.controller.layer2)
        for slot, name, cls in (("layer1", config.controller.layer1, self.layer1_cls), ("layer2", config.controller.layer2, self.layer2_cls)):
            role = layer_role(reg, name, cls)
            if role != slot:
                families = families_by_role(reg)
                raise InvalidConfig(
                    f"controller.{slot} is '{name}', a {_ROLE_WORDS[role]} family, not a {_ROLE_WORDS[slot]} one "
                    f"(layer-1 families: {', '.join(families['layer1']) or 'none'}; "
                    f"layer-2 families: {', '.join(families['layer2']) or 'none'})"
                )
        if self.learner_cls is not None:
            self.learner_options = resolve_plugin_options("learner", self.learner_cls.Options, dict(config.learner.model_extra or {}))
        else:
            self.learner_options = None
        self.layer1_options = resolve_plugin_options("controller.layer1_options", self.layer1_cls.Options, config.controller.layer1_options)
        self.layer2_options = resolve_plugin_options("controller.layer2_options", self.layer2_cls.Options, config.controller.layer2_options)
        self.backend_cls: type[Robot] = reg.load("backend", config.backend.name)
        self.backend_options = resolve_plugin_options("backend", self.backend_cls.Options, dict(config.backend.model_extra or {}))
        self.description = load_description(config.robot)
        t = config.task
        for k, (name, setpoint) in enumerate(zip(t.joints, t.setpoints)):
            joint = self.description.joint(name)
            if joint.lower < joint.upper and not joint.lower <= setpoint <= joint.upper:
                raise InvalidConfig(
                    f"invalid configuration: task.setpoints[{k}] is {setpoint} rad for joint '{name}', outside its limits "
                    f"[{joint.lower}, {joint.upper}] rad (robot '{self.description.name}')"
                )
        for name in config.protocol.suspended_joints:
            if name not in t.joints:
                raise InvalidConfig(
                    f"protocol.suspended_joints lists '{name}', which is not a task joint "
                    f"(task.joints: {', '.join(t.joints)}).{did_you_mean(name, t.joints)}"
                )
        if t.lifted_foot not in self.description.feet:
            raise InvalidConfig(
                f"task.lifted_foot '{t.lifted_foot}' is not a foot of robot '{self.description.name}' "
                f"(feet: {', '.join(self.description.feet)})"
            )
        self.task = Task(
            joints=tuple(t.joints),
            setpoints=tuple(t.setpoints),
            duration=t.duration,
            control_dt=t.control_dt,
            error_weight=t.error_weight,
            velocity_weight=t.velocity_weight,
            fall_penalty_per_s=t.fall_penalty_per_s,
            lifted_foot=t.lifted_foot,
            goal_tolerance_rad=t.goal_tolerance_rad,
            end_on_fall=t.end_on_fall,
            hold_s=t.hold_s,
            goal_margin_m=t.goal_margin_m,
            rest_joint_speed_rad_s=t.rest_joint_speed_rad_s,
            rest_com_speed_m_s=t.rest_com_speed_m_s,
        )
        from lccfw.conditions import resolve_conditions

        #: the run's ``protocol.conditions``, resolved; () : the paper's single nominal condition
        self.conditions: tuple[ConditionSetting, ...] = resolve_conditions(self)
        self._check_options()

    def _check_options(self) -> None:
        """Every option finite and TOML-sized, and the layers and the learner constructed once for
        the parameters of each learning stage, so that an option that does not fit them (a step per
        parameter of the wrong length, initial gains outside the bounds) is an error now, before
        a run directory exists, not in the middle of a run."""
        for section, options in self.resolved_plugin_options().items():
            check_data(options, section)
        n = len(self.task.joints)
        stages = (("stage 1 (one joint's layer 1)", "layer1", 1), ("stage 2 (layer 2)", "layer2", n))
        for where, slot, size in stages:
            cls, options, name = (
                (self.layer1_cls, self.layer1_options, self.config.controller.layer1)
                if slot == "layer1"
                else (self.layer2_cls, self.layer2_options, self.config.controller.layer2)
            )
            x0 = None
            try:
                layer = cls(size, options)
                lower, upper = layer.bounds()
                x0 = layer.params.copy()
                if not np.all(np.isfinite(x0)) or np.any(x0 < lower) or np.any(x0 > upper):
                    raise InvalidConfig(
                        f"its initial parameters {x0.tolist()} are not inside its bounds "
                        f"[{np.asarray(lower).tolist()}, {np.asarray(upper).tolist()}]"
                    )
                if self.learner_cls is not None:
                    self.learner_cls(x0, options=self.learner_options, rng=np.random.default_rng(0), bounds=(lower, upper))
            except LccfwError as exc:
                count = f"the {x0.size} parameters of " if x0 is not None else ""
                raise InvalidConfig(
                    f"invalid configuration: learner '{self.config.learner.name}' cannot learn {count}{where} "
                    f"with controller.{slot} '{name}': {exc}"
                ) from None

    def plugin_packages(self) -> dict[str, dict[str, str]]:
        """Which plugin and package provide each part of this experiment (for result.json, as
        pytest's header names its plugins): ``{"backend": {"name", "plugin", "package"}, "learner":
        ..., "layer1": ..., "layer2": ...}`` (no learner entry when it was not loaded)."""
        parts = [("backend", "backend", self.config.backend.name)]
        if self.learner_cls is not None:
            parts.append(("learner", "learner", self.config.learner.name))
        parts += [("layer1", "controller", self.config.controller.layer1), ("layer2", "controller", self.config.controller.layer2)]
        out = {}
        for key, kind, name in parts:
            reg = self.registry.get(kind, name)
            out[key] = {"name": name, "plugin": reg.plugin, "package": reg.package}
        return out

    def check_engine(self) -> None:
        """Load the robot into the backend's engine once (and close it): a robot the engine
        cannot load is an error before anything is written."""
        try:
            robot = self.make_robot()
        except LccfwError:
            raise
        except Exception as exc:  # the engine's own error, at the backend boundary
            raise InvalidConfig(
                f"backend '{self.config.backend.name}' cannot load robot '{self.description.name}' "
                f"({self.description.urdf}): {type(exc).__name__}: {exc}"
            ) from None
        robot.close()
        from lccfw.conditions import condition_experiment

        checked = {(self.config.backend.name, json.dumps(self.resolved_plugin_options()["backend"], sort_keys=True))}
        for setting in self.conditions:
            if setting.engine_key not in checked:
                checked.add(setting.engine_key)
                condition_experiment(self, setting).check_engine()

    def config_hash(self) -> str:
        """SHA-256 of everything that determines the results: the config with every plugin option
        resolved, without ``[execution]`` (how episodes are run never changes them)."""
        data = config_document(self.config, self.resolved_plugin_options(), exclude={"execution"})
        return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()

    def robot_hash(self) -> str:
        """SHA-256 of the robot's files (a resumed run checks that they did not change)."""
        return robot_files_hash(self.description.folder)

    def resolved_plugin_options(self) -> dict[str, dict[str, Any]]:
        """Every plugin's options, for config.toml (TOML has no null: options left None are left out)."""
        learner = (
            self.learner_options.model_dump(mode="json", exclude_none=True)
            if self.learner_options is not None
            else dict(self.config.learner.model_extra or {})  # not loaded (evaluation only): as given
        )
        out: dict[str, Any] = {
            "backend": self.backend_options.model_dump(mode="json", exclude_none=True),
            "learner": learner,
            "controller.layer1_options": self.layer1_options.model_dump(mode="json", exclude_none=True),
            "controller.layer2_options": self.layer2_options.model_dump(mode="json", exclude_none=True),
        }
        if self.conditions:  # each condition's engine options (a list: one per condition)
            out["protocol.conditions"] = [dict(c.backend_options) for c in self.conditions]
        return out

    # -- building blocks --------------------------------------------------------------------------
    def make_robot(self) -> Robot:
        return self.backend_cls(
            self.description,
            physics_dt=self.config.task.physics_dt,
            control_dt=self.config.task.control_dt,
            options=self.backend_options,
        )

    def make_evaluator(self) -> Evaluator:
        """An :class:`Evaluator` of this experiment (what the serial executor runs episodes with);
        with ``protocol.conditions`` a :class:`~lccfw.conditions.ConditionsEvaluator`."""
        if self.conditions:
            from lccfw.conditions import ConditionsEvaluator

            return ConditionsEvaluator(self)  # type: ignore[return-value]
        return Evaluator(self)

    def make_fall_checker(self, robot: Robot) -> FallChecker:
        return FallChecker(
            self.description,
            robot.joint_names,
            com_height_ratio=self.config.fall.com_height_ratio,
            max_unsupported_s=self.config.fall.max_unsupported_s,
        )

    def start_state(self, *, fixed_base: bool) -> InitialState:
        position = self.description.standing_base_position.copy()
        if fixed_base:
            position[2] += self.config.protocol.suspension_height
        return InitialState(position, IDENTITY_QUAT.copy(), self.description.standing_q(), fixed_base=fixed_base)

    def initial_pid_params(self, n: int) -> np.ndarray:
        return self.layer1_cls(n, self.layer1_options).params.copy()

    def _one_joint_layer1(self, params: np.ndarray) -> Layer:
        layer = self.layer1_cls(1, self.layer1_options)
        layer.set_params(params)
        return layer

    def layer1_views(self, params: np.ndarray) -> dict[str, Any]:
        """One joint's layer-1 parameters by view name (``{"kp": [0.5], ...}`` for pid)."""
        return self._one_joint_layer1(params).describe()

    def layer1_scalars(self, params: np.ndarray) -> dict[str, float]:
        """One joint's layer-1 parameters as named numbers: its views of one value (kp, kd, ki for
        pid), or ``p0, p1, ...`` for a family without such views."""
        layer = self._one_joint_layer1(params)
        scalars = {k: float(v[0]) for k, v in layer.views().items() if v.shape == (1,)}
        return scalars or {f"p{i}": float(v) for i, v in enumerate(layer.params)}

    def initial_layer2_params(self) -> np.ndarray:
        return self.layer2_cls(len(self.task.joints), self.layer2_options).params.copy()

    def bounds(self, spec: EpisodeSpec) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the parameters a spec learns (layer 1 alone in stage 1, layer 2 in stage 2)."""
        n = len(spec.joints)
        layer = self.layer2_cls(n, self.layer2_options) if spec.coordination else self.layer1_cls(n, self.layer1_options)
        return layer.bounds()

    def build_controller(self, spec: EpisodeSpec, x: np.ndarray) -> Controller:
        """Layer 1 with ``x`` (stage 1), or layer 1 with the spec's fixed parameters and layer 2
        with ``x``; bound to the robot and the spec's joints."""
        n = len(spec.joints)
        layer1 = self.layer1_cls(n, self.layer1_options)
        if not spec.coordination:
            layer1.set_params(x)
            controller = Controller([layer1])
        else:
            layer1.set_params(np.asarray(spec.pid_gains))
            layer2 = self.layer2_cls(n, self.layer2_options)
            layer2.set_params(x)
            controller = Controller([layer1, layer2])
        controller.bind(LayerContext(self.description, tuple(spec.joints)))
        return controller


_ROLE_WORDS = {"layer1": "layer-1 (per-joint feedback)", "layer2": "layer-2 (coordination)"}


def layer_role(registry: Registry, name: str, cls: type[Layer] | None = None) -> str:
    """The slot ("layer1" or "layer2") that controller family ``name`` declares (:attr:`Layer.role`)."""
    cls = cls if cls is not None else registry.load("controller", name)
    role = getattr(cls, "role", "")
    if role not in ROLES:
        package = registry.get("controller", name).package
        raise InvalidConfig(
            f"controller family '{name}' ({package}) declares role {role!r}; "
            f"a layer family must set role = 'layer1' or 'layer2' on its class"
        )
    return role


def families_by_role(registry: Registry) -> dict[str, list[str]]:
    """Registered controller families by role (families that fail to import are left out)."""
    out: dict[str, list[str]] = {role: [] for role in ROLES}
    for name in registry.names("controller"):
        try:
            role = layer_role(registry, name)
        except (PluginImportError, InvalidConfig):
            continue
        out[role].append(name)
    return out


class Evaluator:
    """Owns one robot and its fall checker; evaluates (spec, parameters) -> episode result."""

    def __init__(self, experiment: Experiment) -> None:
        self.experiment = experiment
        self.robot = experiment.make_robot()
        self.fall_checker = experiment.make_fall_checker(self.robot)
        self._starts = {fixed: experiment.start_state(fixed_base=fixed) for fixed in (False, True)}

    def __call__(self, spec: EpisodeSpec, x: np.ndarray, *, record: bool = False) -> EpisodeResult:
        exp = self.experiment
        return run_episode(
            self.robot,
            exp.task.subset(spec.joints),
            exp.build_controller(spec, x),
            self._starts[spec.fixed_base],
            fall_checker=None if spec.fixed_base else self.fall_checker,
            record=record,
        )

    def close(self) -> None:
        self.robot.close()


def evaluator_from_config(config: Config) -> Evaluator:
    """What each executor worker builds once, from the run's config (the default evaluator factory)."""
    return Experiment(config).make_evaluator()


ProgressFn = Callable[[str], None]


@dataclass(frozen=True)
class StagePlan:
    """One learning stage of the protocol: what it learns, from where, with which seed."""

    spec: EpisodeSpec
    label: str
    seed: np.random.SeedSequence

    @property
    def joint(self) -> str:
        return self.spec.joints[0] if self.spec.stage == "stage1" else "all"


class _Interrupted(Exception):
    """Internal: carries the results finished in an iteration cut short, to save them."""


def _job_label(spec: EpisodeSpec, joint: str, iteration: int, k: int, role: str) -> str:
    where = f"stage 1 {joint}" if spec.stage == "stage1" else spec.stage.replace("stage2", "stage 2")
    return f"episode '{where}, iteration {iteration}, candidate {k} ({role})'"


class ProtocolRunner:
    """Runs the protocol's learning stages through an executor, checkpointing every iteration.

    ``executor`` defaults to a serial one owned by the runner. With ``checkpoint``, the state is
    saved after every learner iteration and :meth:`run` continues from it when ``resume`` is true.
    """

    def __init__(
        self,
        experiment: Experiment,
        *,
        executor: Executor | None = None,
        checkpoint: Checkpoint | None = None,
        resume: bool = False,
        progress: ProgressFn = lambda msg: None,
        on_iteration: Callable[[StageProgress], None] | None = None,
    ) -> None:
        self.experiment = experiment
        self.on_iteration = on_iteration
        self.config = experiment.config
        self.progress = progress
        self._own_executor = executor is None
        self.executor = executor if executor is not None else SerialExecutor(experiment, notify=progress)
        self.checkpoint = checkpoint
        self.resume = resume
        self.history: list[Evaluation] = []
        self.stages: list[StageResult] = []  # finished learning stages, in plan order
        # one seed child per learning stage, in a fixed order: stage-1 joints, then stage 2
        self._seeds = np.random.SeedSequence(self.config.seed).spawn(len(experiment.task.joints) + 1)
        self._t0 = time.perf_counter()  # wall_time_s counts from here (moved back on resume)

    @property
    def saved_evaluations(self) -> int:
        """History rows in the last saved checkpoint (all rows without a checkpoint)."""
        return len(self.history) if self.checkpoint is None else self.checkpoint.saved_rows

    def _wall_time(self) -> float:
        return time.perf_counter() - self._t0

    # -- the plan -------------------------------------------------------------------------------
    def stage1_plans(self) -> list[StagePlan]:
        config, task = self.config, self.experiment.task
        plans = []
        if config.protocol.stage1:
            for k, joint in enumerate(task.joints):
                fixed = joint in config.protocol.suspended_joints
                where = "suspended" if fixed else "standing"
                plans.append(StagePlan(EpisodeSpec("stage1", (joint,), fixed_base=fixed), f"stage 1 {joint} ({where})", self._seeds[k]))
        return plans

    def pid_gains(self) -> dict[str, np.ndarray]:
        learned = {s.joint: s.params for s in self.stages if s.stage == "stage1"}
        return {j: learned.get(j, self.experiment.initial_pid_params(1)) for j in self.experiment.task.joints}

    def coordination_spec(self) -> EpisodeSpec:
        gains = self.pid_gains()
        pid = np.concatenate([gains[j] for j in self.experiment.task.joints])
        return EpisodeSpec("stage2", self.experiment.task.joints, fixed_base=False, pid_gains=tuple(pid.tolist()), coordination=True)

    def plan(self, index: int) -> StagePlan | None:
        """The learning stage at ``index`` (stage 2 depends on the stage-1 results before it)."""
        stage1 = self.stage1_plans()
        if index < len(stage1):
            return stage1[index]
        if index == len(stage1) and self.config.protocol.stage2:
            return StagePlan(self.coordination_spec(), "stage 2 coordination", self._seeds[-1])
        return None

    # -- running --------------------------------------------------------------------------------
    def run(self) -> ProtocolResult:
        self._t0 = time.perf_counter()
        state = self._start_state()
        self._t0 -= state.wall_time_s  # a resumed run counts the time spent before it stopped
        try:
            while (plan := self.plan(state.stage_index)) is not None:
                self._learn(plan, state)
                state = RunState(
                    config_hash=state.config_hash,
                    stage_index=state.stage_index + 1,
                    history_rows=len(self.history),
                    history_bytes=state.history_bytes,
                    history_sha256=state.history_sha256,
                    robot_hash=state.robot_hash,
                    wall_time_s=self._wall_time(),
                )
                if self.checkpoint is not None:
                    self.checkpoint.save_state(state)
            self.progress("evaluating the initial coordination (baseline) and the learned one (final)")
            coord = self.coordination_spec()
            w0 = self.experiment.initial_layer2_params()
            stage2 = next((s for s in self.stages if s.stage == "stage2"), None)
            w = stage2.params if stage2 is not None else w0
            pair = [
                (replace(coord, stage="baseline"), w0, "the baseline episode (initial coordination)"),
                (replace(coord, stage="final"), w, "the final episode (learned coordination)"),
            ]
            jobs = [job for spec, x, label in pair for job in self._condition_jobs(spec, x, label, record=True, evaluation=None)]
            episodes = self.executor.run(jobs)
            m = max(1, len(self.experiment.conditions))
            baseline, final = episodes[0], episodes[m]
            conditions = []
            if self.experiment.conditions:
                from lccfw.conditions import ConditionResult, draw

                conditions = [
                    ConditionResult(
                        setting, draw(self.experiment, setting, evaluation=None), episodes[j], episodes[m + j],
                        tuple(self.experiment.description.joint_names),
                    )
                    for j, setting in enumerate(self.experiment.conditions)
                ]
            layer2 = self.experiment.layer2_cls(len(self.experiment.task.joints), self.experiment.layer2_options)
            layer2.set_params(w)
            return ProtocolResult(
                config=self.config,
                stage1=[s for s in self.stages if s.stage == "stage1"],
                stage2=stage2,
                baseline=baseline,
                final=final,
                history=self.history,
                pid_gains={j: g.tolist() for j, g in self.pid_gains().items()},
                layer2_params=w.copy(),
                layer2_views=layer2.describe(),
                wall_time_s=self._wall_time(),
                versions=self.experiment.backend_cls.versions(),
                execution=self.executor.describe(),
                conditions=conditions,
            )
        finally:
            if self.checkpoint is not None:
                self.checkpoint.close()
            if self._own_executor:
                self.executor.close()

    def learn_stage(self, plan: StagePlan) -> StageResult:
        """Run one learning stage on its own (no checkpoint), e.g. stage 2 from given PIDs; its
        rows are appended to :attr:`history`."""
        state = RunState(config_hash=self.experiment.config_hash(), stage_index=len(self.stages))
        self._t0 = time.perf_counter()
        self._learn(plan, state)
        return self.stages[-1]

    def _start_state(self) -> RunState:
        config_hash = self.experiment.config_hash()
        if self.checkpoint is None:
            return RunState(config_hash=config_hash)
        robot_hash = self.experiment.robot_hash()
        if not self.resume:
            self.checkpoint.create()
            state = RunState(config_hash=config_hash, robot_hash=robot_hash)
            self.checkpoint.save_state(state)
            return state
        state, self.history, self.stages = self.checkpoint.load(config_hash, robot_hash)
        plan = self.plan(state.stage_index)
        where = "the baseline and final episodes" if plan is None else f"{plan.label}, iteration {state.iteration}"
        self.progress(f"resuming after {len(self.history)} evaluations: {where}")
        return state

    def _learn(self, plan: StagePlan, state: RunState) -> None:
        """Run (or continue) one learning stage; append its finished result to :attr:`stages`."""
        exp, config, spec = self.experiment, self.config, plan.spec
        p = config.protocol
        iterations = p.stage_iterations("stage1" if spec.stage == "stage1" else "stage2")
        target = p.stage1_target_cost if spec.stage == "stage1" else p.stage2_target_cost
        x0 = exp.initial_pid_params(1) if spec.stage == "stage1" else exp.initial_layer2_params()
        if not isinstance(state.learner, Learner):
            saved = state.learner
            state.learner = exp.learner_cls(x0, options=exp.learner_options, rng=np.random.default_rng(plan.seed), bounds=exp.bounds(spec))
            if isinstance(saved, SavedLearner):  # resumed: the learner goes on from its saved state
                try:
                    state.learner.load_state_dict(saved.state)
                except (KeyError, TypeError, ValueError, IndexError) as exc:
                    raise CheckpointError(
                        f"the learner state in the checkpoint of '{self.checkpoint.run_dir if self.checkpoint else '?'}' cannot be "
                        f"loaded into learner '{exp.config.learner.name}': {type(exc).__name__}: {exc}"
                    ) from None
        learner = state.learner
        every = max(1, iterations // 10)
        started = self._wall_time()
        # the stage's best evaluation so far (a resumed stage has rows already), for progress displays
        done = [e for e in self.history if e.stage == spec.stage and e.joint == plan.joint and e.role != "selected"]
        best_row = min(done, key=lambda e: e.cost, default=None)
        goal = any(e.goal for e in done)
        while state.stop_reason is None:
            if state.iteration >= iterations:
                state.stop_reason = "iterations"
                break
            if target is not None and state.best_cost <= target:
                state.stop_reason = "target cost"
                break
            if p.patience is not None and state.stalled >= p.patience:
                state.stop_reason = "no improvement"
                break
            candidates = learner.ask()
            told = len(candidates)
            if state.iteration == 0 and not any(np.array_equal(c.x, x0) for c in candidates):
                # a learner that never evaluates its iterate (antithetic sampling): J(x0) is
                # evaluated once, for the stage's initial cost; the learner is not told it
                candidates = [*candidates, Candidate(x0.copy(), "initial")]
            if p.max_evaluations is not None and state.stage_evaluations + len(candidates) > p.max_evaluations:
                state.stop_reason = "evaluations"
                break
            results = self._evaluate(plan, state, candidates)
            it = state.iteration
            rows = [
                self._row(len(self.history) + k, spec.stage, plan.joint, it, c.role, c.x, r)
                for k, (c, r) in enumerate(zip(candidates, results))
            ]
            costs = [row.cost for row in rows]
            learner.tell(candidates[:told], costs[:told])
            reported = _reported_cost(learner)
            rows = [replace(row, reported_cost=reported) for row in rows]
            if state.initial_cost is None:
                state.initial_cost = next(cost for c, cost in zip(candidates, costs) if np.array_equal(c.x, x0))
            improved = min(costs) < state.best_cost
            state.best_cost = min(state.best_cost, min(costs))
            state.stalled = 0 if improved else state.stalled + 1
            state.iteration += 1
            state.stage_evaluations += len(rows)
            if p.stop_on_goal and spec.stage == "stage2" and any(row.goal for row in rows):
                state.stop_reason = "goal"
            elif p.stop_on_one_leg and spec.stage == "stage2" and any(row.one_leg for row in rows):
                state.stop_reason = "one-leg stand"
            self._commit(state, rows)
            if self.on_iteration is not None:
                best_row = min([*rows, *([best_row] if best_row is not None else [])], key=lambda e: e.cost)
                goal = goal or any(e.goal for e in rows)
                self.on_iteration(self._stage_progress(plan, state, iterations, len(rows), started, best_row, goal))
            elif state.iteration % every == 0 or state.iteration == iterations:
                self.progress(f"{plan.label}: iteration {state.iteration}/{iterations}  J = {reported:.2f}  best = {learner.best_cost:.2f}")
        reason = state.stop_reason
        if self.checkpoint is not None:
            self.checkpoint.save_state(state)
        chosen = learner.best_x if p.select == "best" and np.isfinite(learner.best_cost) else learner.x
        if reason in ("goal", "one-leg stand"):  # keep what the stage stopped for: the first such evaluation
            hit = (lambda e: e.goal) if reason == "goal" else (lambda e: e.one_leg)
            stand = next(e for e in self.history if e.stage == spec.stage and e.iteration == state.iteration - 1 and hit(e))
            chosen = np.array(stand.params)
        label = f"the selected parameters of {plan.label}"
        jobs = self._condition_jobs(
            spec, chosen, f"episode '{label}'", record=True, evaluation=len(self.history), stage_index=state.stage_index, iteration=state.iteration
        )
        episodes = self.executor.run(jobs)
        episode = episodes[0]
        row = self._row(len(self.history), spec.stage, plan.joint, state.iteration, "selected", chosen, episodes)
        if reason != "iterations":
            self.progress(f"{plan.label}: stopped after {state.iteration} iterations ({reason})")
        initial_cost = row.cost if state.initial_cost is None else state.initial_cost  # zero iterations
        result = StageResult(
            spec.stage, plan.joint, x0, chosen.copy(), float(initial_cost), row.cost, episode, reason, state.iteration, conditions=row.conditions
        )
        self.stages.append(result)
        if self.checkpoint is not None:
            self.checkpoint.save_stage(state.stage_index, result)
        self._commit(state, [row], save_state=False)

    def _stage_progress(
        self, plan: StagePlan, state: RunState, iterations: int, per_iteration: int, started: float, best: Evaluation, goal: bool
    ) -> StageProgress:
        budget = iterations * per_iteration
        if self.config.protocol.max_evaluations is not None:
            budget = min(budget, self.config.protocol.max_evaluations)
        now = self._wall_time()
        return StageProgress(
            plan.label, state.stage_index, len(self.stage1_plans()) + int(self.config.protocol.stage2), state.iteration, iterations,
            state.stage_evaluations, budget, len(self.history), best.cost, best.one_leg_time_s, goal, now, now - started,
        )

    def _evaluate(self, plan: StagePlan, state: RunState, candidates: list[Candidate]) -> list[EpisodeResult]:
        spec = plan.spec
        done: dict[int, EpisodeResult] = {}
        if state.partial and len(state.partial_candidates) == len(candidates) and all(
            np.array_equal(a, c.x) for a, c in zip(state.partial_candidates, candidates)
        ):
            done.update(state.partial)  # finished before the run was stopped
        state.partial, state.partial_candidates = {}, []
        first = len(self.history)
        jobs = [
            job
            for k, c in enumerate(candidates)
            for job in self._condition_jobs(
                spec, c.x, _job_label(spec, plan.joint, state.iteration, k, c.role), evaluation=first + k,
                stage_index=state.stage_index, iteration=state.iteration,
            )
        ]
        todo = [k for k in range(len(jobs)) if k not in done]
        try:
            for i, result in self.executor.imap([jobs[k] for k in todo]):
                done[todo[i]] = result
        except BaseException:
            if self.checkpoint is not None and done:
                # keep what finished: a resumed run asks for the same candidates and reuses it.
                # The saved state is the one before this iteration's ask() (the live learner has
                # drawn its perturbations already), with the finished results added.
                saved = self.checkpoint.read_state()
                saved.partial = dict(done)
                saved.partial_candidates = [c.x.copy() for c in candidates]
                self.checkpoint.save_state(saved)
            raise
        m = max(1, len(self.experiment.conditions))  # episodes per candidate
        return [[done[k * m + j] for j in range(m)] for k in range(len(candidates))]

    def _condition_jobs(
        self, spec: EpisodeSpec, x: np.ndarray, label: str, *, record: bool = False, evaluation: int | None, stage_index: int = 0, iteration: int = 0
    ) -> list[Job]:
        """The jobs of one evaluation: one per condition (its perturbation drawn for this
        evaluation), or the one nominal job without conditions."""
        if not self.experiment.conditions:
            return [Job(spec, x, record=record, label=label)]
        from lccfw.conditions import condition_spec, draw

        exp = self.experiment
        return [
            Job(
                condition_spec(spec, setting, draw(exp, setting, evaluation=evaluation, stage_index=stage_index, iteration=iteration)),
                x, record=record, label=f"{label[:-1]}, condition {setting.name}'" if label.endswith("'") else f"{label} (condition {setting.name})",
            )
            for setting in exp.conditions
        ]

    def _row(self, evaluation: int, stage: str, joint: str, iteration: int, role: str, x: np.ndarray, results: list[EpisodeResult]) -> Evaluation:
        """The history row of one evaluation: its episode's, or the aggregate over the conditions."""
        if not self.experiment.conditions:
            (r,) = results
            return Evaluation(
                evaluation, stage, joint, iteration, role, r.cost, r.fell, r.time_on_ground_s, r.one_leg_stand and not r.fell,
                tuple(x.tolist()), r.goal_reached, r.one_leg_time_s, diverged=r.diverged is not None,
            )
        from lccfw.conditions import aggregate_row, outcome

        outcomes = [outcome(s.name, r) for s, r in zip(self.experiment.conditions, results)]
        return aggregate_row(evaluation, stage, joint, iteration, role, x, outcomes, self.config.protocol.aggregate)

    def _commit(self, state: RunState, rows: list[Evaluation], *, save_state: bool = True) -> None:
        self.history.extend(rows)
        state.history_rows = len(self.history)
        state.wall_time_s = self._wall_time()
        if self.checkpoint is not None:
            state.history_bytes = self.checkpoint.append_history(rows)
            state.history_sha256 = self.checkpoint.history_sha256
            if save_state:
                self.checkpoint.save_state(state)


def _reported_cost(learner: Learner) -> float:
    """The cost of the learner's :meth:`~lccfw.learner.Learner.recommend` (checked to be a number)."""
    name = learner.name or type(learner).__name__
    try:
        _, cost = learner.recommend()
        cost = float(cost)
    except (TypeError, ValueError) as exc:
        raise InvalidConfig(f"learner '{name}': recommend() must return (x, cost) with a numeric cost: {exc}") from None
    if not np.isfinite(cost):
        raise InvalidConfig(f"learner '{name}': recommend() must report a finite cost (one it was told), got {cost}")
    return cost


def run_protocol(
    experiment: Experiment,
    *,
    executor: Executor | None = None,
    checkpoint: Checkpoint | None = None,
    resume: bool = False,
    progress: ProgressFn = lambda msg: None,
) -> ProtocolResult:
    """Run stage 1, stage 2 and the baseline/final comparison; return everything measured.

    See :class:`ProtocolRunner` for ``executor``, ``checkpoint`` and ``resume``.
    """
    return ProtocolRunner(experiment, executor=executor, checkpoint=checkpoint, resume=resume, progress=progress).run()
