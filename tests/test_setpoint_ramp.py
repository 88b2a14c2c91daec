"""The set-point ramp (task.setpoint_ramp_s): the controller's reference moves linearly from the
standing angles to the set points; the cost and the goal keep the set points; the plain, compiled
and Gymnasium paths give the same episodes; and the default (0 s) is the paper's step, unchanged."""

import numpy as np
import pytest
from helpers import episode_digest
from test_compiled_loop import both, loop_for
from test_fast_harness import episodes

from lccfw.core.config_load import config_document, dump_config, load_config
from lccfw.core.exceptions import InvalidConfig
from lccfw.core.records import EpisodeSpec
from lccfw.gym import LCCPolicy, OneLegEquilibriumEnv
from lccfw.learning.evaluator import Evaluator
from lccfw.learning.experiment import Experiment
from lccfw.task.definition import Task


@pytest.fixture(autouse=True)
def compiled_from_the_first_episode(monkeypatch):
    monkeypatch.setenv("LCCFW_COMPILED", "1")


def evaluator(backend, *overrides):
    return Evaluator(Experiment(load_config(None, list(overrides), cli={"backend.name": backend})))


def test_the_reference_moves_linearly_from_the_standing_angles_to_the_set_points():
    task = Task(("a", "b"), (1.0, -2.0), 1.0, 0.1, setpoint_ramp_s=0.25, ramp_from=(0.2, 0.0))
    assert task.ramp_steps == 3  # t = 0, 0.1, 0.2 s are before 0.25 s
    np.testing.assert_allclose(task.references(), [[0.2, 0.0], [0.52, -0.8], [0.84, -1.6]])
    assert task.references(2).shape == (2, 2)  # an episode shorter than the ramp
    assert Task(("a",), (1.0,), 1.0, 0.1, setpoint_ramp_s=5.0).ramp_steps == 10  # at most the episode
    # stage 1's one-joint task keeps that joint's start
    assert task.subset(["b"]).ramp_from == (0.0,) and task.subset(["b"]).references()[1, 0] == pytest.approx(-0.8)
    # the paper's step: no step on a ramp
    step = Task(("a",), (1.0,), 1.0, 0.1)
    assert step.ramp_steps == 0 and step.references().shape == (0, 1)
    # the cost uses the set points whatever the ramp
    theta, dtheta = np.zeros((3, 2)), np.zeros((3, 2))
    np.testing.assert_array_equal(
        task.joint_costs(theta, dtheta), Task(("a", "b"), (1.0, -2.0), 1.0, 0.1).joint_costs(theta, dtheta)
    )


@pytest.mark.parametrize("value", ["-1", "-0.001", "nan", "inf", "-inf", "3601", "'two'"])
def test_a_negative_or_non_finite_ramp_is_refused_naming_the_key_and_its_range(value):
    with pytest.raises(InvalidConfig) as err:
        load_config(None, [f"task.setpoint_ramp_s={value}"])
    message = str(err.value)
    assert message.count("task.setpoint_ramp_s") == 2, message  # the key, and the --set that gave it
    assert "[0, 3600]" in message, message
    with pytest.raises(InvalidConfig, match=r"task.setpoint_ramp_s must be a finite time >= 0 s, got -1"):
        Task(("a",), (1.0,), 1.0, 0.1, setpoint_ramp_s=-1.0)


def test_the_default_config_is_written_and_hashed_as_before_the_ramp_existed():
    default = Experiment(load_config(None))
    assert "setpoint_ramp_s" not in dump_config(default.config, default.resolved_plugin_options())
    ramped = Experiment(load_config(None, ["task.setpoint_ramp_s=1.5"]))
    assert config_document(ramped.config, {})["task"]["setpoint_ramp_s"] == 1.5
    assert ramped.config_hash() != default.config_hash()
    again = Experiment(load_config(None, ["task.setpoint_ramp_s=0"]))
    assert again.config_hash() == default.config_hash()


def p_only(exp, spec_stage="stage2"):
    """A stage-2 spec with P-only PIDs of gain 1 and W = I: each command is the error it is given."""
    n = len(exp.task.joints)
    spec = EpisodeSpec(spec_stage, exp.task.joints, fixed_base=False, pid_gains=(1.0, 0.0, 0.0) * n, coordination=True)
    return spec, np.eye(n).ravel()


@pytest.mark.parametrize("backend", ["mujoco", "pybullet"])
@pytest.mark.parametrize("ramp", [0.0, 0.5])
def test_the_controller_sees_the_ramped_reference_and_the_goal_the_set_points(backend, ramp):
    ev = evaluator(backend, "task.duration=1", f"task.setpoint_ramp_s={ramp}", "task.end_on_fall=false")
    exp = ev.experiment
    try:
        spec, x = p_only(exp)
        task = exp.task
        standing = np.array([exp.description.standing_joints.get(j, 0.0) for j in task.joints])
        k = int(np.ceil(ramp / task.control_dt - 1e-9))
        a = np.minimum(np.arange(task.n_steps + 1) * task.control_dt / ramp, 1.0) if ramp else np.ones(task.n_steps + 1)
        reference = standing + a[:, None] * (task.targets - standing)
        paths = both(ev, spec, x) if backend == "mujoco" else (ev(spec, x, record=True),)
        for r in paths:
            tr = r.trajectory
            # the command of every step but the last sample's is the error to the reference (P gain 1, W = I)
            np.testing.assert_allclose(tr.command[:-1], (reference - tr.theta)[:-1], rtol=0, atol=1e-12)
            if ramp:
                assert k == 16 and np.all(np.abs(tr.command[0]) < 1e-9)  # the reference starts where the joints stand
            else:  # the paper's step: the set points from the first step on
                np.testing.assert_array_equal(tr.command[:-1], (task.targets - tr.theta)[:-1])
            # the task's errors, cost and goal are those to the set points
            np.testing.assert_array_equal(r.final_errors, task.targets - tr.theta[-1])
            assert r.cost == pytest.approx(
                float(task.joint_costs(tr.theta, tr.dtheta).sum() + task.fall_penalty(r.time_on_ground_s))
            )
    finally:
        ev.close()


@pytest.mark.parametrize("end_on_fall", [False, True])
def test_ramped_episodes_are_the_same_through_the_compiled_loop_and_the_plain_one(end_on_fall):
    ev = evaluator(
        "mujoco", "task.duration=3", "task.setpoint_ramp_s=1.5", f"task.end_on_fall={str(end_on_fall).lower()}"
    )
    try:
        assert ev.experiment.task.ramp_steps == 47
        for spec, x in episodes(ev.experiment):  # falls, a stand, stage 1 floating and fixed
            loop, _ = loop_for(ev, spec, x)
            assert loop is not None and hasattr(loop, "set_targets")  # the compiled loop runs them, ramp and all
            for record in (True, False):
                compiled, plain = both(ev, spec, x, record=record)
                assert episode_digest(compiled) == episode_digest(plain)
    finally:
        ev.close()


def test_a_ramped_held_goal_is_judged_the_same_on_both_loops():
    """The hold re-simulates the episode with its ramp: a learned controller (MuJoCo seed 1's of
    25 Dec 2026, learned on the step) reaches the held goal with a 0.5 s ramp too, on both loops."""
    ev = evaluator("mujoco", "task.setpoint_ramp_s=0.5")
    gains = (0.5396838064033518, 0.0, 0.0, 0.5884115439438233, 0.05730257533958079, 0.0, 0.6361829612854889, 0.0, 0.0)
    w = np.array(
        [1.0142133161981906, 0.3143277879605232, 0.19784905607617928, -0.06675823777381251, 0.8817245091498103]
        + [-0.33935215130615215, -0.05162672982641143, -0.12407778055453134, 0.7604732035241252]
    )
    spec = EpisodeSpec("final", ev.experiment.task.joints, fixed_base=False, pid_gains=gains, coordination=True)
    try:
        compiled, plain = both(ev, spec, w, record=False)
    finally:
        ev.close()
    assert episode_digest(compiled) == episode_digest(plain)
    assert compiled.hold is not None and compiled.goal_reached and compiled.hold.held


def test_a_backend_loop_without_set_targets_leaves_ramped_episodes_to_the_plain_loop(monkeypatch):
    ev = evaluator("mujoco", "task.duration=1", "task.setpoint_ramp_s=0.5")
    try:
        spec, x = p_only(ev.experiment)
        expected = ev(spec, x, record=True)
        real = type(ev.robot).block_loop

        class Constant:  # a loop of constant targets: it must not run a ramped episode
            def __init__(self, loop):
                self.loop = loop

            def run(self, t0, t1):
                raise AssertionError("a loop without set_targets ran a ramped episode")

        monkeypatch.setattr(type(ev.robot), "block_loop", lambda self, *a: Constant(real(self, *a)))
        assert episode_digest(ev(spec, x, record=True)) == episode_digest(expected)
    finally:
        ev.close()


def test_the_gym_policy_follows_the_same_ramp_as_run_episode():
    overrides = ["task.duration=1", "task.setpoint_ramp_s=0.5", "task.end_on_fall=false"]
    ev = evaluator("mujoco", *overrides)
    exp = ev.experiment
    try:
        spec, x = p_only(exp)
        expected = ev(spec, x, record=True)
    finally:
        ev.close()
    env = OneLegEquilibriumEnv(
        backend="mujoco", overrides=overrides, hold=False, terminate_on_fall=False, dtype=np.float64
    )
    index = np.array([exp.description.joint_names.index(j) for j in exp.task.joints])
    policy = LCCPolicy(
        exp.build_controller(spec, x),
        targets=exp.task.targets,
        joint_index=index,
        references=exp.task.references(),
    )
    obs, _ = env.reset(seed=0)
    policy.reset()
    commands = []
    while True:
        action = policy(obs)
        commands.append(action)
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            break
    env.close()
    np.testing.assert_array_equal(np.array(commands), expected.trajectory.command[: len(commands)])
    assert info["episode_cost"] == expected.cost
