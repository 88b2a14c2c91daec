"""An experiment: a validated config turned into its robot, task, plugin classes and options,
ready to build controllers and evaluate episodes (:class:`Evaluator`)."""

from __future__ import annotations

import hashlib
import json
from typing import TYPE_CHECKING, Any

import numpy as np

from lccfw.controllers.base import ROLES, Controller, Layer, LayerContext
from lccfw.core.config import Config
from lccfw.core.config_load import check_data, config_document, resolve_plugin_options
from lccfw.core.description import load_description, robot_files_hash
from lccfw.core.exceptions import InvalidConfig, LccfwError, PluginImportError, did_you_mean
from lccfw.core.plugins import get_registry
from lccfw.core.records import EpisodeSpec
from lccfw.core.registry import Registry
from lccfw.learners.base import Learner
from lccfw.learning.conditions import condition_experiment, resolve_conditions
from lccfw.learning.evaluator import ConditionsEvaluator, Evaluator, RobustnessEvaluator
from lccfw.sim.falls import FallChecker
from lccfw.sim.robot import InitialState, Robot
from lccfw.task.definition import Task

if TYPE_CHECKING:
    from lccfw.learning.conditions import ConditionSetting

__all__ = [
    "Experiment",
    "evaluator_from_config",
    "families_by_role",
    "layer_role",
    "FACTORY",
    "robustness_evaluator_from_config",
]

IDENTITY_QUAT = np.array([0.0, 0.0, 0.0, 1.0])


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
        for slot, name, cls in (
            ("layer1", config.controller.layer1, self.layer1_cls),
            ("layer2", config.controller.layer2, self.layer2_cls),
        ):
            role = layer_role(reg, name, cls)
            if role != slot:
                families = families_by_role(reg)
                raise InvalidConfig(
                    f"controller.{slot} is '{name}', a {_ROLE_WORDS[role]} family, not a {_ROLE_WORDS[slot]} one "
                    f"(layer-1 families: {', '.join(families['layer1']) or 'none'}; "
                    f"layer-2 families: {', '.join(families['layer2']) or 'none'})"
                )
        if self.learner_cls is not None:
            self.learner_options = resolve_plugin_options(
                "learner", self.learner_cls.Options, dict(config.learner.model_extra or {})
            )
        else:
            self.learner_options = None
        self.layer1_options = resolve_plugin_options(
            "controller.layer1_options", self.layer1_cls.Options, config.controller.layer1_options
        )
        self.layer2_options = resolve_plugin_options(
            "controller.layer2_options", self.layer2_cls.Options, config.controller.layer2_options
        )
        self.backend_cls: type[Robot] = reg.load("backend", config.backend.name)
        self.backend_options = resolve_plugin_options(
            "backend", self.backend_cls.Options, dict(config.backend.model_extra or {})
        )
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
            setpoint_ramp_s=t.setpoint_ramp_s,
            ramp_from=tuple(self.description.standing_joints.get(j, 0.0) for j in t.joints),
        )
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
                    self.learner_cls(
                        x0, options=self.learner_options, rng=np.random.default_rng(0), bounds=(lower, upper)
                    )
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
        parts += [
            ("layer1", "controller", self.config.controller.layer1),
            ("layer2", "controller", self.config.controller.layer2),
        ]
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
        with ``protocol.conditions`` a :class:`~lccfw.learning.evaluator.ConditionsEvaluator`."""
        if self.conditions:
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
        layer = (
            self.layer2_cls(n, self.layer2_options) if spec.coordination else self.layer1_cls(n, self.layer1_options)
        )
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


def evaluator_from_config(config: Config) -> Evaluator:
    """What each executor worker builds once, from the run's config (the default evaluator factory)."""
    return Experiment(config).make_evaluator()


#: the evaluator of ``lccfw robustness`` that each executor worker builds (``module:callable``)
FACTORY = "lccfw.learning.experiment:robustness_evaluator_from_config"


def robustness_evaluator_from_config(config: Config) -> RobustnessEvaluator:
    """What each executor worker builds once (:data:`FACTORY`)."""
    return RobustnessEvaluator(Experiment(config))
