"""A run's learned LCC controller (PIDs + coordination layer) as a policy for the Gymnasium env."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lccfw.config import load_config
from lccfw.controller import Controller
from lccfw.evaluate import load_run
from lccfw.exceptions import InvalidConfig
from lccfw.protocol import EpisodeSpec, Experiment

__all__ = ["LCCPolicy"]


class LCCPolicy:
    """``action = policy(observation)``: the LCC controller on the task joints' position errors.

    Call order: ``policy.reset()`` at every ``env.reset()`` (it clears the PID integrators), then
    one call per step. It reads the task joint angles from the observation of
    :class:`~lccfw.gym.env.OneLegEquilibriumEnv` and returns their velocity commands [rad/s],
    the same numbers ``lccfw.episode.run_episode`` applies, so an episode driven by it reproduces
    ``lccfw evaluate`` (the env must act on the task joints, its default).
    """

    def __init__(self, controller: Controller, *, targets: np.ndarray, joint_index: np.ndarray) -> None:
        self.controller = controller
        self.targets = np.asarray(targets, dtype=float)
        self.joint_index = np.asarray(joint_index, dtype=int)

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
        pid = tuple(float(doc["pid_gains"][j][k]) for j in joints for k in ("kp", "kd", "ki"))
        w = np.asarray(doc["layer2_params"], dtype=float) if coordination == "final" else exp.initial_layer2_params()
        controller = exp.build_controller(EpisodeSpec(coordination, joints, False, pid, True), w)
        index = np.array([exp.description.joint_names.index(j) for j in joints])
        return cls(controller, targets=exp.task.targets, joint_index=index)

    def reset(self) -> None:
        self.controller.reset()

    def __call__(self, observation: np.ndarray) -> np.ndarray:
        theta = np.asarray(observation)[self.joint_index]  # q comes first in the observation
        return self.controller(self.targets - theta)
