"""Evaluators: what turns (episode spec, parameters) into an episode result, in every executor.

:class:`Evaluator` runs the experiment's nominal episodes; :class:`RobustnessEvaluator` runs an
episode under a perturbed condition (``lccfw robustness``); :class:`ConditionsEvaluator` runs a
run's ``protocol.conditions``, one robustness evaluator per engine setting. An evaluator gets its
experiment from its caller (:meth:`lccfw.learning.experiment.Experiment.make_evaluator`, or the
factories beside it), so this module needs the experiment's type only.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from lccfw.core.exceptions import InvalidConfig
from lccfw.core.records import EpisodeResult, EpisodeSpec
from lccfw.learning.conditions import ConditionSetting, ConditionSpec, condition_experiment
from lccfw.sim.robot import InitialState
from lccfw.task.episode import run_episode
from lccfw.task.perturbed import PerturbedController

if TYPE_CHECKING:
    from lccfw.learning.experiment import Experiment

__all__ = ["Evaluator", "RobustnessEvaluator", "ConditionsEvaluator"]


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


class RobustnessEvaluator(Evaluator):
    """An :class:`~lccfw.learning.evaluator.Evaluator` that runs a :class:`~lccfw.task.perturbed.PerturbedSpec` under its condition
    (plain specs run as usual; a fixed-base spec, as stage 1's suspended joints under
    ``protocol.conditions``, runs under it without a fall check). Each episode sets its own condition and the robot and the fall
    model are nominal again after it, so jobs may run in any order on any worker."""

    def __init__(self, experiment: Experiment) -> None:
        super().__init__(experiment)
        import pinocchio as pin  # the fall checker imports it already

        self._pin = pin
        com_model = self.fall_checker.com_model
        model = com_model.model
        self._nominal_inertias = [pin.Inertia(model.inertias[j]) for j in range(model.njoints)]
        joint_of: dict[str, int] = {}
        for frame in model.frames:
            if frame.type == pin.FrameType.BODY:
                if frame.parentJoint in joint_of.values():  # two links on one joint: their inertias are merged
                    raise InvalidConfig(
                        f"robot '{experiment.description.name}' has links fixed to each other ('{frame.name}'); "
                        "--mass needs one link per joint in Pinocchio's model"
                    )
                joint_of[frame.name] = frame.parentJoint
        self._joint_of = joint_of
        self._nominal_height = (
            self.fall_checker.standing_com_height,
            self.fall_checker.min_com_height,
            com_model.total_mass,
        )
        self._lower = np.array([j.lower for j in experiment.description.joints])
        self._upper = np.array([j.upper for j in experiment.description.joints])

    def _scale_fall_model(self, scale: dict[str, float]) -> None:
        pin, checker = self._pin, self.fall_checker
        com_model = checker.com_model
        model = com_model.model
        for j, inertia in enumerate(self._nominal_inertias):
            model.inertias[j] = pin.Inertia(inertia)
        if not scale:
            checker.standing_com_height, checker.min_com_height, com_model.total_mass = self._nominal_height
            return
        for link, s in scale.items():
            j = self._joint_of[link]
            nominal = self._nominal_inertias[j]
            model.inertias[j] = pin.Inertia(nominal.mass * s, nominal.lever, nominal.inertia * s)
        desc = self.experiment.description
        standing = com_model.com(desc.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0]), desc.standing_q())
        checker.standing_com_height = float(standing[2])
        checker.min_com_height = checker.com_height_ratio * checker.standing_com_height
        com_model.total_mass = float(pin.computeTotalMass(model))

    def __call__(self, spec: EpisodeSpec, x: np.ndarray, *, record: bool = False) -> EpisodeResult:
        c = getattr(spec, "condition", None)
        if c is None:
            return super().__call__(spec, x, record=record)
        exp, robot = self.experiment, self.robot
        mass = dict(c.mass_scale)
        asked = {
            "mass_scale": mass or None,
            "friction_scale": c.friction_scale if c.friction_scale != 1.0 else None,
            "push": c.push,
        }
        start = self._starts[spec.fixed_base]
        if c.joint_noise:
            q = np.clip(start.q + np.asarray(c.joint_noise), self._lower, self._upper)
            start = InitialState(start.base_position.copy(), start.base_quat_xyzw.copy(), q, fixed_base=spec.fixed_base)
        controller = exp.build_controller(spec, x)
        if c.delay_steps or c.sensor_noise_rad:
            controller = PerturbedController(
                controller, delay=c.delay_steps, noise_std=c.sensor_noise_rad, seed=c.sensor_seed
            )
        perturbed = any(v is not None for v in asked.values())
        try:
            if perturbed:
                robot.perturb(**{k: v for k, v in asked.items() if v is not None})
            self._scale_fall_model(mass)
            return run_episode(
                robot,
                exp.task.subset(spec.joints),
                controller,
                start,
                fall_checker=None if spec.fixed_base else self.fall_checker,
                record=record,
            )
        finally:
            if perturbed:
                robot.perturb()
            if mass:
                self._scale_fall_model({})


class ConditionsEvaluator:
    """What each executor worker builds for a run with conditions: one
    :class:`~lccfw.learning.evaluator.RobustnessEvaluator` per engine setting, built at its first episode;
    a :class:`ConditionSpec` runs on its condition's engine under its drawn perturbation (the
    robot is nominal again after each episode), any other spec on the run's own engine."""

    def __init__(self, experiment: Experiment) -> None:
        self.experiment = experiment
        self.settings = experiment.conditions
        self._evaluators: dict[tuple[str, str], Any] = {}

    def _evaluator(self, setting: ConditionSetting | None) -> Any:
        key = setting.engine_key if setting is not None else ("", "")
        if key not in self._evaluators:
            exp = self.experiment if setting is None else condition_experiment(self.experiment, setting)
            self._evaluators[key] = RobustnessEvaluator(exp)
        return self._evaluators[key]

    def __call__(self, spec: EpisodeSpec, x: np.ndarray, *, record: bool = False) -> EpisodeResult:
        setting = self.settings[spec.condition_index] if isinstance(spec, ConditionSpec) else None
        return self._evaluator(setting)(spec, x, record=record)

    def close(self) -> None:
        for evaluator in self._evaluators.values():
            evaluator.close()
        self._evaluators.clear()
