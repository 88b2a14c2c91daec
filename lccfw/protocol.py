"""The paper's learning protocol (section 4.3), independent of any particular backend or learner.

Stage 1 learns each task joint's PID alone: the other joints are held at their standing angles.
Joints in ``protocol.suspended_joints`` (hip and knee by default) learn with the base held in the
air, so that they cannot fall (the paper trained them lying down for the same reason); the others
(the back) learn standing, with the fall penalty. Stage 2 learns the coordination layer with all
learned PIDs active, starting from its initial parameters (``W0 = I``).

Everything is built from a :class:`~lccfw.config.Config`. Seeds derive from ``config.seed``
through one ``numpy.random.SeedSequence``: one child per learning stage, in a fixed order.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from lccfw.com import FallChecker
from lccfw.config import Config, resolve_plugin_options
from lccfw.controller import ROLES, Controller, Layer, LayerContext
from lccfw.episode import EpisodeResult, run_episode
from lccfw.exceptions import InvalidConfig, PluginImportError, did_you_mean
from lccfw.learner import Learner
from lccfw.plugins import get_registry
from lccfw.registry import Registry
from lccfw.robot import InitialState, Robot, load_description
from lccfw.task import Task

__all__ = [
    "Experiment",
    "EpisodeSpec",
    "Evaluation",
    "Evaluator",
    "StageResult",
    "ProtocolResult",
    "families_by_role",
    "layer_role",
    "learn_stage",
    "run_protocol",
]

IDENTITY_QUAT = np.array([0.0, 0.0, 0.0, 1.0])


@dataclass(frozen=True)
class EpisodeSpec:
    """What one evaluation runs: which joints the controller drives and with which fixed parts.

    Picklable and small, so that an executor can send it to a worker with the parameters.
    """

    stage: str  # "stage1", "stage2", "baseline", "final"
    joints: tuple[str, ...]
    fixed_base: bool
    pid_gains: tuple[float, ...] | None = None  # fixed layer-1 parameters; None: x is layer 1
    coordination: bool = False  # True: x (or layer2_params) feeds layer 2


@dataclass(frozen=True)
class Evaluation:
    """One row of history.csv."""

    evaluation: int
    stage: str
    joint: str
    iteration: int
    role: str
    cost: float
    fell: bool
    time_on_ground_s: float
    params: tuple[float, ...]


@dataclass(frozen=True)
class StageResult:
    stage: str
    joint: str
    initial_params: np.ndarray
    params: np.ndarray  # the selected (best or last) parameters
    initial_cost: float  # cost of the initial parameters (first evaluation)
    cost: float  # cost of the selected parameters, evaluated again
    episode: EpisodeResult  # the selected parameters' episode (recorded)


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
    layer1_views: dict[str, dict[str, Any]] = field(default_factory=dict)  # per joint, by view name

    @property
    def evaluations(self) -> int:
        return len(self.history)

    @property
    def success(self) -> bool:
        """The learned controller ends the episode standing on one leg, and never fell."""
        return bool(self.final.one_leg_stand and not self.final.fell)


class Experiment:
    """A validated experiment: robot, task, plugin classes and options, ready to evaluate episodes."""

    def __init__(self, config: Config, *, registry: Registry | None = None) -> None:
        self.config = config
        reg = registry if registry is not None else get_registry()
        for kind, name in (
            ("backend", config.backend.name),
            ("learner", config.learner.name),
            ("controller", config.controller.layer1),
            ("controller", config.controller.layer2),
        ):
            reg.get(kind, name)  # every name is checked before anything heavy is imported
        self.learner_cls: type[Learner] = reg.load("learner", config.learner.name)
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
        self.learner_options = resolve_plugin_options("learner", self.learner_cls.Options, dict(config.learner.model_extra or {}))
        self.layer1_options = resolve_plugin_options("controller.layer1_options", self.layer1_cls.Options, config.controller.layer1_options)
        self.layer2_options = resolve_plugin_options("controller.layer2_options", self.layer2_cls.Options, config.controller.layer2_options)
        self.backend_cls: type[Robot] = reg.load("backend", config.backend.name)
        self.backend_options = resolve_plugin_options("backend", self.backend_cls.Options, dict(config.backend.model_extra or {}))
        self.description = load_description(config.robot)
        t = config.task
        for name in t.joints:
            self.description.joint(name)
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
        )

    def resolved_plugin_options(self) -> dict[str, dict[str, Any]]:
        """Every plugin's options, for config.toml (TOML has no null: options left None are left out)."""
        return {
            "backend": self.backend_options.model_dump(mode="json", exclude_none=True),
            "learner": self.learner_options.model_dump(mode="json", exclude_none=True),
            "controller.layer1_options": self.layer1_options.model_dump(mode="json", exclude_none=True),
            "controller.layer2_options": self.layer2_options.model_dump(mode="json", exclude_none=True),
        }

    # -- building blocks --------------------------------------------------------------------------
    def make_robot(self) -> Robot:
        return self.backend_cls(
            self.description,
            physics_dt=self.config.task.physics_dt,
            control_dt=self.config.task.control_dt,
            options=self.backend_options,
        )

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

    def layer1_views(self, params: np.ndarray) -> dict[str, Any]:
        """One joint's layer-1 parameters by view name (``{"kp": [0.5], ...}`` for pid)."""
        layer = self.layer1_cls(1, self.layer1_options)
        layer.set_params(params)
        return layer.describe()

    def layer1_scalars(self, params: np.ndarray) -> dict[str, float]:
        """One joint's layer-1 parameters as named numbers: its views of one value (kp, kd, ki for
        pid), or ``p0, p1, ...`` for a family without such views."""
        layer = self.layer1_cls(1, self.layer1_options)
        layer.set_params(params)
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


ProgressFn = Callable[[str], None]


def learn_stage(
    experiment: Experiment,
    evaluate: Evaluator,
    spec: EpisodeSpec,
    x0: np.ndarray,
    seed: np.random.SeedSequence,
    history: list[Evaluation],
    progress: ProgressFn,
    label: str,
) -> StageResult:
    """Run one learning stage: ``protocol.iterations`` ask/evaluate/tell rounds from ``x0``, rows
    appended to ``history``; then the selected parameters are evaluated once more (recorded)."""
    config = experiment.config
    learner = experiment.learner_cls(
        x0, options=experiment.learner_options, rng=np.random.default_rng(seed), bounds=experiment.bounds(spec)
    )
    joint = spec.joints[0] if spec.stage == "stage1" else "all"
    initial_cost = None
    per_stage = config.protocol.stage1_iterations if spec.stage == "stage1" else config.protocol.stage2_iterations
    iterations = config.protocol.iterations if per_stage is None else per_stage
    every = max(1, iterations // 10)
    for it in range(iterations):
        candidates = learner.ask()
        costs = []
        for cand in candidates:
            res = evaluate(spec, cand.x)
            costs.append(res.cost)
            if initial_cost is None:
                initial_cost = res.cost
            history.append(
                Evaluation(len(history), spec.stage, joint, it, cand.role, res.cost, res.fell, res.time_on_ground_s, tuple(cand.x.tolist()))
            )
        learner.tell(candidates, costs)
        if (it + 1) % every == 0 or it + 1 == iterations:
            progress(f"{label}: iteration {it + 1}/{iterations}  J = {costs[0]:.2f}  best = {learner.best_cost:.2f}")
    chosen = learner.best_x if config.protocol.select == "best" and np.isfinite(learner.best_cost) else learner.x
    episode = evaluate(spec, chosen, record=True)
    history.append(
        Evaluation(len(history), spec.stage, joint, iterations, "selected", episode.cost, episode.fell, episode.time_on_ground_s, tuple(chosen.tolist()))
    )
    if initial_cost is None:  # zero iterations: the initial parameters are the selected ones
        initial_cost = episode.cost
    return StageResult(spec.stage, joint, x0, chosen.copy(), float(initial_cost), episode.cost, episode)


def run_protocol(experiment: Experiment, *, progress: ProgressFn = lambda msg: None) -> ProtocolResult:
    """Run stage 1, stage 2 and the baseline/final comparison; return everything measured."""
    config = experiment.config
    task = experiment.task
    started = time.perf_counter()
    history: list[Evaluation] = []
    seeds = np.random.SeedSequence(config.seed).spawn(len(task.joints) + 1)
    evaluate = Evaluator(experiment)
    try:
        gains: dict[str, np.ndarray] = {}
        stage1: list[StageResult] = []
        for k, joint in enumerate(task.joints):
            x0 = experiment.initial_pid_params(1)
            if config.protocol.stage1:
                fixed = joint in config.protocol.suspended_joints
                spec = EpisodeSpec("stage1", (joint,), fixed_base=fixed)
                where = "suspended" if fixed else "standing"
                result = learn_stage(experiment, evaluate, spec, x0, seeds[k], history, progress, f"stage 1 {joint} ({where})")
                stage1.append(result)
                gains[joint] = result.params
            else:
                gains[joint] = x0
        pid = np.concatenate([gains[j] for j in task.joints])
        w0 = experiment.initial_layer2_params()
        coord = EpisodeSpec("stage2", task.joints, fixed_base=False, pid_gains=tuple(pid.tolist()), coordination=True)
        stage2 = None
        if config.protocol.stage2:
            stage2 = learn_stage(experiment, evaluate, coord, w0, seeds[-1], history, progress, "stage 2 coordination")
            w = stage2.params
        else:
            w = w0
        progress("evaluating the initial coordination (baseline) and the learned one (final)")
        baseline = evaluate(replace(coord, stage="baseline"), w0, record=True)
        final = evaluate(replace(coord, stage="final"), w, record=True)
        layer2 = experiment.layer2_cls(len(task.joints), experiment.layer2_options)
        layer2.set_params(w)
        return ProtocolResult(
            layer1_views={j: experiment.layer1_views(gains[j]) for j in task.joints},
            config=config,
            stage1=stage1,
            stage2=stage2,
            baseline=baseline,
            final=final,
            history=history,
            pid_gains={j: gains[j].tolist() for j in task.joints},
            layer2_params=w.copy(),
            layer2_views=layer2.describe(),
            wall_time_s=time.perf_counter() - started,
            versions=experiment.backend_cls.versions(),
        )
    finally:
        evaluate.close()

