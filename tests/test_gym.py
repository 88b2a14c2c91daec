import json
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from typer.testing import CliRunner

import lccfw.gym
from lccfw.cli import app
from lccfw.exceptions import LccfwError, ShapeError
from lccfw.gym import LCCPolicy, OneLegEquilibriumEnv
from lccfw.plugins import get_registry

BACKENDS = get_registry().names("backend")
ENV_ID = "lccfw/OneLegEquilibrium-v0"
SHORT = ["task.duration=0.32"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A finished MuJoCo run with 2.5 s episodes (its W = I episode falls in them)."""
    out = tmp_path_factory.mktemp("gym") / "run"
    res = CliRunner().invoke(app, ["run", "--backend", "mujoco", "--iterations", "1", "--set", "task.duration=2.5", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    return out


def test_importing_lccfw_gym_registers_the_environment():
    assert lccfw.gym.ENV_IDS == (ENV_ID,)
    assert ENV_ID in gym.registry
    assert gym.registry[ENV_ID].entry_point == "lccfw.gym.env:OneLegEquilibriumEnv"


@pytest.mark.parametrize("backend", BACKENDS)
def test_environment_passes_gymnasiums_env_checker(backend):
    env = gym.make(ENV_ID, backend=backend, overrides=SHORT, render_mode="rgb_array", width=64, height=48)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # only the advisory warnings about unbounded velocities/positions and a physical action space
    messages = {str(w.message) for w in caught}
    assert all("infinity" in m or "symmetric and normalized" in m for m in messages), messages
    env.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_spaces_describe_the_joints_and_observations_stay_inside(backend):
    # the whole episode is simulated: terminate_on_fall=False, and no end at the fall (task.end_on_fall)
    env = OneLegEquilibriumEnv(backend=backend, overrides=["task.duration=2.5", "task.end_on_fall=false"], terminate_on_fall=False)
    n = len(env.joint_names)
    assert env.action_space.shape == (3,) and np.all(env.action_space.high == 6.0)
    assert env.observation_space.shape == (2 * n + 10,) and env.observation_space.dtype == np.float64
    assert env.observation_index["com"] == slice(2 * n + 7, 2 * n + 10)
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space and info["contacts"] == ["left_foot", "right_foot"]
    np.testing.assert_allclose(obs[env.observation_index["q"]], env.experiment.description.standing_q())
    # full speed on every task joint throws the robot over: every observation stays in the space
    rng = np.random.default_rng(0)
    while True:
        obs, reward, terminated, truncated, info = env.step(rng.choice([-6.0, 6.0], size=3))
        assert obs in env.observation_space, obs
        assert reward <= 0
        if terminated or truncated:
            break
    assert truncated and info["fell"]
    env.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_identical_seeds_give_identical_episodes(backend):
    def episode(seed):
        env = OneLegEquilibriumEnv(backend=backend, overrides=SHORT, initial_noise=0.05)
        env.action_space.seed(seed)
        rows = [env.reset(seed=seed)[0]]
        done = False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            rows.append(np.r_[obs, reward])
            done = terminated or truncated
        env.close()
        return rows

    a, b, c = episode(7), episode(7), episode(8)
    assert len(a) == len(b) == 11
    for x, y in zip(a, b):
        np.testing.assert_array_equal(x, y)
    assert not np.array_equal(a[0], c[0])  # the seed draws the initial joint noise


@pytest.mark.parametrize("backend", BACKENDS)
def test_lcc_controller_as_a_policy_reproduces_lccfw_evaluate(run_dir, backend):
    from lccfw.evaluate import evaluate_run

    if backend == "mujoco":  # the training engine: the run's own final episode
        expected = json.loads((run_dir / "result.json").read_text())["final"]
    else:
        expected = evaluate_run(run_dir, backend=backend).document["final"]
    env = gym.make(ENV_ID, backend=backend, config=run_dir / "config.toml", terminate_on_fall=False)
    policy = LCCPolicy.from_run(run_dir)
    obs, _ = env.reset(seed=0)
    policy.reset()
    total, steps = 0.0, 0
    while True:
        obs, reward, terminated, truncated, info = env.step(policy(obs))
        total += reward
        steps += 1
        if terminated or truncated:
            break
    # the policy falls: the episode ends at the fall as run_episode's does (task.end_on_fall, the default)
    assert expected["fell"] and terminated and not truncated and steps < 78
    assert steps * 0.032 == pytest.approx(expected["ended_at_fall_s"], abs=1e-12)
    assert info["episode_cost"] == expected["cost"]  # computed as run_episode computes it: bit for bit
    assert info["time_on_ground_s"] == expected["time_on_ground_s"]
    assert -total == pytest.approx(expected["cost"], rel=1e-12)  # the return, summed step by step
    env.close()


def test_the_episode_terminates_on_the_fall(run_dir):
    env = OneLegEquilibriumEnv(backend="mujoco", config=run_dir / "config.toml")
    policy = LCCPolicy.from_run(run_dir, coordination="baseline")  # W = I falls
    obs, _ = env.reset()
    policy.reset()
    steps, terminated = 0, False
    while not terminated:
        obs, _, terminated, truncated, info = env.step(policy(obs))
        steps += 1
        assert not truncated
    assert info["fell"] and steps < env.task.n_steps
    assert info["on_ground"] or not info["support_margin"] > 0
    with pytest.raises(LccfwError, match=r"the episode is over .* call reset\(\) first"):
        env.step(np.zeros(3))
    env.close()


def test_rgb_array_render_shows_the_robot():
    env = gym.make(ENV_ID, overrides=SHORT, render_mode="rgb_array", width=96, height=72)
    env.reset()
    image = env.render()
    assert image.shape == (72, 96, 3) and image.dtype == np.uint8
    r, g, b = (image[..., k].astype(int) for k in range(3))
    assert ((b > r + 60) & (b > g + 30) & (r < 90)).sum() > 20  # the blue limbs are in the picture
    env.close()


def test_a_configurable_joint_set_and_bad_actions():
    env = OneLegEquilibriumEnv(overrides=SHORT, joints=["back_roll", "right_hip_roll"])
    assert env.action_space.shape == (2,)
    env.reset()
    with pytest.raises(ShapeError, match=r"the action must have shape \(2,\) \(velocities of back_roll, right_hip_roll\), got \(3,\)"):
        env.step(np.zeros(3))
    env.close()
    with pytest.raises(LccfwError, match="'back_rol' is not a joint of robot 'humanoid25'"):
        OneLegEquilibriumEnv(overrides=SHORT, joints=["back_rol"])


def test_the_policy_passes_the_robot_state_to_layers_that_read_it():
    """A state-aware layer (a gravity term needs every joint and the base) gets an Observation
    rebuilt from the env's observation vector: q, dq, base position and orientation."""
    from lccfw.controller import Controller
    from lccfw.controllers.linear import LinearLayer
    from lccfw.controllers.pid import PIDLayer

    class ReadsState(LinearLayer):
        family = "reads-state"

        def observe(self, obs):
            self.seen = obs

    layer = ReadsState(1)
    policy = LCCPolicy(Controller([PIDLayer(1), layer]), targets=np.array([1.0]), joint_index=np.array([3]), n_joints=25)
    observation = np.arange(2 * 25 + 10, dtype=float)
    policy.reset()
    assert policy(observation)[0] == pytest.approx(0.5 * (1.0 - 3.0))
    np.testing.assert_array_equal(layer.seen.q, observation[:25])
    np.testing.assert_array_equal(layer.seen.dq, observation[25:50])
    np.testing.assert_array_equal(layer.seen.base_position, observation[50:53])
    np.testing.assert_array_equal(layer.seen.base_quat_xyzw, observation[53:57])
    with pytest.raises(LccfwError, match="give LCCPolicy n_joints"):
        LCCPolicy(Controller([PIDLayer(1), ReadsState(1)]), targets=np.array([1.0]), joint_index=np.array([3]))(observation)
