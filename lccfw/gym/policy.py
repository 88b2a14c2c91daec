"""A run's learned LCC controller (PIDs + coordination layer) as a policy for the Gymnasium env."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lccfw.analysis.evaluate import layer1_params, load_run
from lccfw.controllers.base import Controller
from lccfw.core.config_load import load_config
from lccfw.core.exceptions import InvalidConfig
from lccfw.core.records import EpisodeSpec
from lccfw.learning.experiment import Experiment
from lccfw.sim.robot import Observation

__all__ = ["LCCPolicy"]


class LCCPolicy:
    """``action = policy(observation)``: the LCC controller on the task joints' position errors.

    Call order: ``policy.reset()`` at every ``env.reset()`` (it clears the PID integrators), then
    one call per step. It reads the task joint angles from the observation of
    :class:`~lccfw.gym.env.OneLegEquilibriumEnv` and returns their velocity commands [rad/s],
    the same numbers ``lccfw.task.episode.run_episode`` applies, so an episode driven by it reproduces
    ``lccfw evaluate`` (the env must act on the task joints, its default).
    """

    def __init__(
        self,
        controller: Controller,
        *,
        targets: np.ndarray,
        joint_index: np.ndarray,
        n_joints: int | None = None,
        references: np.ndarray | None = None,
    ) -> None:
        self.controller = controller
        self.targets = np.asarray(targets, dtype=float)
        self.joint_index = np.asarray(joint_index, dtype=int)
        self.n_joints = n_joints  # robot joints in the observation (needed by layers that read the state)
        #: the reference of the first calls after a reset (the task's set-point ramp,
        #: :meth:`lccfw.task.definition.Task.references`), ``targets`` after them; none by default
        self.references = np.empty((0, self.targets.size)) if references is None else np.asarray(references, float)
        self._calls = 0

    @classmethod
    def from_run(cls, run_dir: str | Path, *, coordination: str = "final") -> LCCPolicy:
        """The learned PIDs of a finished run with its learned coordination (``"final"``) or with
        the initial one (``"baseline"``, W = I)."""
        if coordination not in ("final", "baseline"):
            raise InvalidConfig(f"coordination must be 'final' or 'baseline', got {coordination!r}")
        run_dir = Path(run_dir)
        doc = load_run(run_dir)
        exp = Experiment(load_config(run_dir / "config.toml"))
        joints = exp.task.joints
        pid = tuple(layer1_params(doc, joints).tolist())
        w = np.asarray(doc["layer2_params"], dtype=float) if coordination == "final" else exp.initial_layer2_params()
        controller = exp.build_controller(EpisodeSpec(coordination, joints, False, pid, True), w)
        index = np.array([exp.description.joint_names.index(j) for j in joints])
        return cls(
            controller,
            targets=exp.task.targets,
            joint_index=index,
            n_joints=len(exp.description.joint_names),
            references=exp.task.references(),
        )

    def reset(self) -> None:
        self.controller.reset()
        self._calls = 0

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        observation = np.asarray(observation)
        if self.controller.observes:
            # a layer that reads the robot state (e.g. a gravity term) gets it from the env's
            # observation (q, dq, base position, base quaternion, CoM); time and contacts are not
            # in it: 0 and none
            if self.n_joints is None:
                raise InvalidConfig("this controller reads the robot state: give LCCPolicy n_joints (from_run does)")
            n = self.n_joints
            o = observation
            self.controller.observe(
                Observation(0.0, o[:n], o[n : 2 * n], o[2 * n : 2 * n + 3], o[2 * n + 3 : 2 * n + 7], frozenset())
            )
        theta = observation[self.joint_index]  # q comes first in the observation
        t, self._calls = self._calls, self._calls + 1
        return self.controller((self.targets if t >= len(self.references) else self.references[t]) - theta)
