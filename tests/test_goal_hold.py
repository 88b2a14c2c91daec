"""The held goal on the real engines: a scripted lift to the goal posture, judged by run_episode's
hold check and by the Gymnasium env's hold phase, which must agree; and the hold's re-simulation
repeats the episode's own samples."""

from dataclasses import replace

import numpy as np
import pytest

from lccfw.controllers.base import Controller, Layer
from lccfw.core.config_load import load_config
from lccfw.learning.experiment import Experiment
from lccfw.task.episode import run_episode

ENGINES = ("pybullet", "mujoco")


class Lift(Layer):
    """The goal posture reached slowly: a reference that rolls the back to its set point over 3 s,
    then lifts the hip and knee together over 8 s (smoothstep), tracked with a feed-forward of its
    rate and a gain of 2 /s on the error. Reads the errors e = theta* - theta only (so the same
    commands come from an env's observations); one call per control step of 32 ms."""

    family = "lift"
    role = "layer1"
    setpoints = np.array([0.4, 1.5, 1.5])

    def initial_params(self):
        return np.zeros(0)

    def views(self):
        return {}

    def reset(self):
        self.t = 0.0

    @staticmethod
    def reference(t, goal):
        s = min(1.0, max(0.0, (t - 3.5) / 8.0))
        s = s * s * (3.0 - 2.0 * s)
        return np.array([goal[0] * min(1.0, t / 3.0), goal[1] * s, goal[2] * s])

    def __call__(self, e):
        theta = self.setpoints - e
        now, next_ = self.reference(self.t, self.setpoints), self.reference(self.t + 0.032, self.setpoints)
        self.t += 0.032
        return (next_ - now) / 0.032 + 2.0 * (next_ - theta)


def _experiment(backend, *sets):
    return Experiment(
        load_config(None, [f"backend.name={backend}", "task.duration=12.8", "task.hold_s=3.2", *sets]), learner=False
    )


def _lift(exp):
    return Controller([Lift(3)])


@pytest.mark.parametrize("backend", ENGINES)
def test_a_slow_lift_to_the_goal_posture_is_a_held_goal_on_both_engines(backend):
    exp = _experiment(backend)
    robot = exp.make_robot()
    try:
        result = run_episode(
            robot, exp.task, _lift(exp), exp.start_state(fixed_base=False), fall_checker=exp.make_fall_checker(robot)
        )
    finally:
        robot.close()
    assert result.goal_at_end and result.at_rest and result.goal_reached
    assert result.hold.held and result.hold.held_s == pytest.approx(3.2, abs=0.032) and result.hold.ended_by is None
    # the posture's own margin on each engine (the robot README's table): 2.95 mm rigid, 1.61 at MuJoCo's step
    assert result.hold.min_margin_m == pytest.approx({"pybullet": 0.00295, "mujoco": 0.00161}[backend], abs=2e-4)
    assert result.final_joint_speed_rad_s < 0.05 and result.final_com_speed_m_s < 0.005


@pytest.mark.parametrize("backend", ENGINES)
def test_the_hold_simulates_the_episodes_own_samples_again_then_goes_on(backend):
    """What the hold relies on: an episode of T + hold repeats the episode of T sample for sample."""
    exp = _experiment(backend, "task.hold_s=0")
    robot = exp.make_robot()
    checker = exp.make_fall_checker(robot)
    start = exp.start_state(fixed_base=False)
    try:
        short = run_episode(
            robot, replace(exp.task, duration=3.2), _lift(exp), start, fall_checker=checker, record=True
        )
        longer = run_episode(
            robot, replace(exp.task, duration=4.8), _lift(exp), start, fall_checker=checker, record=True
        )
    finally:
        robot.close()
    n = short.trajectory.time.size
    for name in ("theta", "dtheta", "com", "base_position", "q", "support_margin"):
        np.testing.assert_array_equal(
            getattr(longer.trajectory, name)[:n], getattr(short.trajectory, name), err_msg=name
        )


@pytest.mark.parametrize(
    ("backend", "margin", "held"), [("pybullet", "0.001", True), ("mujoco", "0.001", True), ("mujoco", "0.002", False)]
)
def test_the_gymnasium_env_judges_the_held_goal_as_run_episode_does(backend, margin, held):
    pytest.importorskip("gymnasium")
    from lccfw.gym import OneLegEquilibriumEnv

    sets = [f"task.goal_margin_m={margin}"]
    exp = _experiment(backend, *sets)
    robot = exp.make_robot()
    try:
        expected = run_episode(
            robot, exp.task, _lift(exp), exp.start_state(fixed_base=False), fall_checker=exp.make_fall_checker(robot)
        )
    finally:
        robot.close()
    env = OneLegEquilibriumEnv(
        backend=backend, overrides=["task.duration=12.8", "task.hold_s=3.2", *sets], dtype=np.float64
    )
    lift = Lift(3)
    obs, _ = env.reset()
    lift.reset()
    index = env.observation_index["q"].start + env.robot.joint_indices(env.task.joints)
    rewards, phases = [], []
    while True:
        obs, reward, terminated, truncated, info = env.step(lift(env.task.targets - obs[index]))
        rewards.append(reward)
        phases.append(info.get("phase"))
        if terminated or truncated:
            break
    env.close()
    assert expected.goal_reached is held and info["goal_reached"] is held
    assert (info["goal_at_end"], info["at_rest"]) == (True, True)
    hold = info["hold"]
    assert (hold["held"], hold["ended_by"]) == (expected.hold.held, expected.hold.ended_by)
    assert hold["held_s"] == pytest.approx(expected.hold.held_s, abs=1e-12)
    assert hold["min_margin_m"] == pytest.approx(expected.hold.min_margin_m, abs=1e-12)
    assert hold["max_error_rad"] == pytest.approx(expected.hold.max_error_rad, abs=1e-12)
    # the hold's steps pay nothing: the return is still minus the cost over T
    steps = env.task.n_steps
    assert phases[:steps] == [None] * steps and set(phases[steps:]) <= {"hold"}
    assert len(rewards) == steps + (env.hold_steps if held else 0) and truncated and not terminated
    assert -sum(rewards) == pytest.approx(expected.cost, rel=1e-12) and info["episode_cost"] == pytest.approx(
        expected.cost, rel=1e-12
    )


def test_without_the_hold_the_env_ends_at_t_and_judges_the_goal_at_rest_there():
    pytest.importorskip("gymnasium")
    from lccfw.gym import OneLegEquilibriumEnv

    env = OneLegEquilibriumEnv(
        backend="mujoco", overrides=["task.duration=12.8", "task.hold_s=3.2"], hold=False, dtype=np.float64
    )
    lift = Lift(3)
    obs, _ = env.reset()
    lift.reset()
    index = env.observation_index["q"].start + env.robot.joint_indices(env.task.joints)
    steps = 0
    while True:
        obs, _, terminated, truncated, info = env.step(lift(env.task.targets - obs[index]))
        steps += 1
        if terminated or truncated:
            break
    env.close()
    assert env.hold_steps == 0 and steps == env.task.n_steps and truncated and "phase" not in info
    assert info["goal_reached"] and info["goal_at_end"] and info["at_rest"] and info["hold"] is None
