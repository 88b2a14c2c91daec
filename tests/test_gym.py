import json
import re
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from typer.testing import CliRunner

import lccfw.gym
from lccfw.cli import app
from lccfw.core.exceptions import InvalidConfig, LccfwError, RenderError, ShapeError
from lccfw.core.plugins import get_registry
from lccfw.gym import LCCPolicy, OneLegEquilibriumEnv

BACKENDS = get_registry().names("backend")
ENV_ID = "lccfw/OneLegEquilibrium-v0"
SHORT = ["task.duration=0.32"]


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A finished MuJoCo run with 2.5 s episodes (its W = I episode falls in them)."""
    out = tmp_path_factory.mktemp("gym") / "run"
    res = CliRunner().invoke(
        app,
        ["run", "--backend", "mujoco", "--iterations", "1", "--set", "task.duration=2.5", "--out", str(out), "--quiet"],
    )
    assert res.exit_code == 0, res.output
    return out


def test_importing_lccfw_gym_registers_the_environment():
    assert lccfw.gym.ENV_IDS == (ENV_ID,)
    assert ENV_ID in gym.registry
    assert gym.registry[ENV_ID].entry_point == "lccfw.gym.env:OneLegEquilibriumEnv"
    assert gym.registry[ENV_ID].max_episode_steps == 375 + 313  # 12 s / 32 ms, the default task, and its 10 s hold


def test_time_aware_observation_works_with_the_registered_time_limit():
    from gymnasium.wrappers import TimeAwareObservation

    env = TimeAwareObservation(gym.make(ENV_ID, overrides=SHORT))  # raised without max_episode_steps
    assert env.spec.max_episode_steps == 375 + 313
    obs, _ = env.reset(seed=0)
    assert obs.shape == (61,) and obs[-1] == 0
    obs, *_ = env.step(np.zeros(3, dtype=np.float32))
    assert obs[-1] == 1
    env.close()
    # a task longer than the default 12 s: pass its step count, or the TimeLimit cuts it short
    env = gym.make(ENV_ID, overrides=["task.duration=12.8"], max_episode_steps=400)
    assert env.spec.max_episode_steps == 400 == env.unwrapped.task.n_steps
    env.close()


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
    env = OneLegEquilibriumEnv(
        backend=backend, overrides=["task.duration=2.5", "task.end_on_fall=false"], terminate_on_fall=False
    )
    n = len(env.joint_names)
    assert env.action_space.shape == (3,) and np.all(env.action_space.high == 6.0)
    assert env.action_space.dtype == np.float32  # as Gymnasium and Stable-Baselines3 recommend
    assert env.observation_space.shape == (2 * n + 10,) and env.observation_space.dtype == np.float32
    assert env.observation_index["com"] == slice(2 * n + 7, 2 * n + 10)
    obs, info = env.reset(seed=0)
    assert obs in env.observation_space and info["contacts"] == ["left_foot", "right_foot"]
    assert obs.dtype == np.float32
    np.testing.assert_allclose(obs[env.observation_index["q"]], env.experiment.description.standing_q(), atol=1e-6)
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
    from lccfw.analysis.evaluate import evaluate_run

    if backend == "mujoco":  # the training engine: the run's own final episode
        expected = json.loads((run_dir / "result.json").read_text())["final"]
    else:
        expected = evaluate_run(run_dir, backend=backend).document["final"]
    # float64 observations: the policy reads the angles exactly as run_episode does
    env = gym.make(ENV_ID, backend=backend, config=run_dir / "config.toml", terminate_on_fall=False, dtype=np.float64)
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
    with pytest.raises(
        ShapeError, match=r"the action must have shape \(2,\) \(velocities of back_roll, right_hip_roll\), got \(3,\)"
    ):
        env.step(np.zeros(3))
    env.close()
    with pytest.raises(LccfwError, match="'back_rol' is not a joint of robot 'humanoid25'"):
        OneLegEquilibriumEnv(overrides=SHORT, joints=["back_rol"])


def test_the_policy_passes_the_robot_state_to_layers_that_read_it():
    """A state-aware layer (a gravity term needs every joint and the base) gets an Observation
    rebuilt from the env's observation vector: q, dq, base position and orientation."""
    from lccfw.controllers.base import Controller
    from lccfw.controllers.linear import LinearLayer
    from lccfw.controllers.pid import PIDLayer

    class ReadsState(LinearLayer):
        family = "reads-state"

        def observe(self, obs):
            self.seen = obs

    layer = ReadsState(1)
    policy = LCCPolicy(
        Controller([PIDLayer(1), layer]), targets=np.array([1.0]), joint_index=np.array([3]), n_joints=25
    )
    observation = np.arange(2 * 25 + 10, dtype=float)
    policy.reset()
    assert policy(observation)[0] == pytest.approx(0.5 * (1.0 - 3.0))
    np.testing.assert_array_equal(layer.seen.q, observation[:25])
    np.testing.assert_array_equal(layer.seen.dq, observation[25:50])
    np.testing.assert_array_equal(layer.seen.base_position, observation[50:53])
    np.testing.assert_array_equal(layer.seen.base_quat_xyzw, observation[53:57])
    with pytest.raises(LccfwError, match="give LCCPolicy n_joints"):
        LCCPolicy(Controller([PIDLayer(1), ReadsState(1)]), targets=np.array([1.0]), joint_index=np.array([3]))(
            observation
        )


@pytest.mark.parametrize("backend", BACKENDS)
def test_falling_never_pays_the_return_is_minus_the_episode_cost_however_it_ends(backend):
    """The issue's case: one joint thrown at +6 rad/s falls early. With the default
    terminate_on_fall the fall ends the episode and its last reward charges the remaining time
    on the ground, so the return is minus the episode cost and worse than standing still."""

    def episode(action, **kwargs):
        env = OneLegEquilibriumEnv(
            backend=backend, overrides=["task.duration=2.5", *kwargs.pop("overrides", [])], dtype=np.float64, **kwargs
        )
        env.reset(seed=0)
        total, steps = 0.0, 0
        while True:
            _, reward, terminated, truncated, info = env.step(np.asarray(action, dtype=float))
            total += reward
            steps += 1
            if terminated or truncated:
                env.close()
                return total, steps, terminated, info

    still, still_steps, still_terminated, still_info = episode([0.0, 0.0, 0.0])
    assert not still_terminated and still_steps == 78 and not still_info["fell"]
    assert still == pytest.approx(-still_info["episode_cost"], rel=1e-12)
    for kwargs in ({}, {"overrides": ["task.end_on_fall=false"]}):  # terminate_on_fall=True either way
        thrown, steps, terminated, info = episode([0.0, 6.0, 0.0], **kwargs)
        assert terminated and info["fell"] and steps < 78
        assert thrown == pytest.approx(-info["episode_cost"], rel=1e-12)
        # every sample after the fall is charged as time on the ground
        assert info["time_on_ground_s"] >= (78 - steps) * 0.032 - 1e-9
        assert thrown < still - 100 * (78 - steps) * 0.032 * 0.9


@pytest.mark.parametrize("backend", BACKENDS)
def test_observations_stay_in_the_space_under_random_actions(backend):
    """Random velocity commands fall and fling the limbs into their end stops: every angle stays
    inside the declared bounds (URDF limits + JOINT_LIMIT_SLACK, measured on both engines)."""
    env = OneLegEquilibriumEnv(
        backend=backend, overrides=["task.duration=2", "task.end_on_fall=false"], terminate_on_fall=False
    )
    q = env.observation_index["q"]
    worst = 0.0
    for seed in range(6):
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        done = False
        while not done:
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            assert obs in env.observation_space, (
                seed,
                obs[q] - env.observation_space.low[q],
                env.observation_space.high[q] - obs[q],
            )
            done = terminated or truncated
            lower = np.array([j.lower for j in env.experiment.description.joints])
            upper = np.array([j.upper for j in env.experiment.description.joints])
            worst = max(worst, float(np.max(np.maximum(lower - obs[q], obs[q] - upper))))
    env.close()
    assert worst > 0.0  # the limits were reached and passed: the bound is what is tested


@pytest.mark.parametrize("backend", BACKENDS)
def test_an_environment_cannot_be_copied_or_pickled(backend):
    import copy
    import pickle

    env = OneLegEquilibriumEnv(backend=backend, overrides=SHORT)
    env.reset()
    message = rf"^an OneLegEquilibriumEnv cannot be {{}}: its state lives in the physics engine \('{backend}'\), which a copy would share"
    with pytest.raises(LccfwError, match=message.format("deep-copied")):
        copy.deepcopy(env)
    with pytest.raises(LccfwError, match=message.format("copied")):
        copy.copy(env)
    with pytest.raises(LccfwError, match=message.format("pickled")):
        pickle.dumps(env)
    env.step(np.zeros(3))  # the original is untouched
    env.close()


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_closed_environment_refuses_reset_step_and_render_and_closing_never_raises(backend):
    env = gym.make(ENV_ID, backend=backend, overrides=SHORT, render_mode="rgb_array", width=64, height=48)
    env.reset()
    assert env.render().shape == (48, 64, 3)
    env.close()
    env.close()  # twice is harmless
    for call, fn in (
        ("reset()", env.reset),
        ("render()", env.render),
        ("step()", lambda: env.unwrapped.step(np.zeros(3))),
    ):
        with pytest.raises(
            LccfwError,
            match=rf"^{re.escape(call)} on a closed environment: close\(\) released its engine; make a new environment$",
        ):
            fn()


@pytest.mark.parametrize("backend", BACKENDS)
def test_human_rendering_without_a_display_is_a_clear_error(backend, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(RenderError, match="display"):
        gym.make(ENV_ID, backend=backend, overrides=SHORT, render_mode="human")
    with pytest.raises(
        InvalidConfig, match=r"^render_mode must be one of \['human', 'rgb_array'\] or None, got 'ansi'$"
    ):
        OneLegEquilibriumEnv(overrides=SHORT, render_mode="ansi")


def test_normalized_rewards_are_the_costs_in_units_of_a_whole_episode_on_the_ground():
    def rewards(**kwargs):
        env = OneLegEquilibriumEnv(backend="mujoco", overrides=["task.duration=1"], dtype=np.float64, **kwargs)
        env.reset(seed=0)
        out, costs = [], []
        done = False
        while not done:
            _, reward, terminated, truncated, info = env.step(np.array([0.0, 6.0, 0.0]))
            out.append(reward)
            costs.append(info["cost"])
            done = terminated or truncated
        env.close()
        return np.array(out), np.array(costs), info

    plain, costs, info = rewards()
    scaled, _, _ = rewards(normalize_reward=True)
    np.testing.assert_array_equal(plain, -costs)  # info["cost"]: the step's cost, whatever the scale
    np.testing.assert_allclose(scaled, plain / (100.0 * 1.0), rtol=1e-15)  # fall_penalty_per_s x duration
    assert scaled.sum() == pytest.approx(-info["episode_cost"] / 100.0, rel=1e-12)
    with pytest.raises(InvalidConfig, match=r"it needs task.fall_penalty_per_s > 0$"):
        OneLegEquilibriumEnv(overrides=["task.fall_penalty_per_s=0"], normalize_reward=True)
    with pytest.raises(InvalidConfig, match=r"^dtype must be float32 or float64, got 'int8'$"):
        OneLegEquilibriumEnv(overrides=SHORT, dtype="int8")
