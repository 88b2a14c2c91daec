"""MuJoCo's compiled control loop (numba, the ``fast`` extra) gives the plain loop's episodes bit for bit.

Each episode runs twice on the same real MuJoCo robot, through the compiled loop and through the
plain ``apply -> step -> observe`` loop (``run_episode(..., compiled=False)``), and the two results
are compared through a digest of everything they hold, trajectories included.
"""

import numpy as np
import pytest
from helpers import episode_digest
from test_fast_harness import episodes

from lccfw.controllers.base import Controller
from lccfw.controllers.linear import LinearLayer
from lccfw.controllers.mlp import MLPLayer
from lccfw.controllers.pid import PIDLayer
from lccfw.core.config_load import load_config
from lccfw.core.records import EpisodeSpec
from lccfw.learning.evaluator import Evaluator
from lccfw.learning.experiment import Experiment
from lccfw.sim.robot import Push
from lccfw.task.episode import run_episode


@pytest.fixture(autouse=True)
def compiled_from_the_first_episode(monkeypatch):
    monkeypatch.setenv("LCCFW_COMPILED", "1")


def evaluator(*overrides):
    return Evaluator(Experiment(load_config(None, list(overrides), cli={"backend.name": "mujoco"})))


def stage2(exp, gains):
    """A stage-2 episode of every task joint with the same PID ``gains`` on each, and its n."""
    n = len(exp.task.joints)
    return EpisodeSpec("stage2", exp.task.joints, fixed_base=False, pid_gains=tuple(gains) * n, coordination=True), n


def both(ev, spec, x, *, record=True):
    """The episode through the compiled loop and through the plain one."""
    exp = ev.experiment
    task = exp.task.subset(spec.joints)
    checker = None if spec.fixed_base else ev.fall_checker
    start = ev._starts[spec.fixed_base]
    compiled = run_episode(ev.robot, task, exp.build_controller(spec, x), start, fall_checker=checker, record=record)
    plain = run_episode(
        ev.robot, task, exp.build_controller(spec, x), start, fall_checker=checker, record=record, compiled=False
    )
    return compiled, plain


def loop_for(ev, spec, x):
    """The compiled loop the backend offers for this episode right after its reset (or None)."""
    exp = ev.experiment
    task = exp.task.subset(spec.joints)
    ev.robot.reset(ev._starts[spec.fixed_base], velocity_joints=task.joints)
    command = np.zeros((task.n_steps + 1, len(task.joints)))
    return ev.robot.block_loop(exp.build_controller(spec, x), task.targets, task.n_steps, command), command


@pytest.mark.parametrize("end_on_fall", [False, True])
def test_compiled_episodes_are_the_plain_loops_bit_for_bit(end_on_fall):
    ev = evaluator("task.duration=4", f"task.end_on_fall={str(end_on_fall).lower()}")
    try:
        ended = 0
        for spec, x in episodes(ev.experiment):  # falls in several directions, a stand, stage 1 floating and fixed
            assert loop_for(ev, spec, x)[0] is not None  # the compiled loop runs every one of them
            for record in (True, False):
                compiled, plain = both(ev, spec, x, record=record)
                assert episode_digest(compiled) == episode_digest(plain)
                ended += compiled.ended_at_fall_s is not None
        assert ended == (4 if end_on_fall else 0)  # two falls (recorded and not) stop the simulation early
    finally:
        ev.close()


def test_learned_looking_controllers_and_perturbed_models_stay_bit_for_bit():
    ev = evaluator("task.duration=3")
    exp = ev.experiment
    joints = exp.task.joints
    n = len(joints)
    rng = np.random.default_rng(3)
    try:
        for _k in range(4):  # random PID gains (derivative and integral terms too) and dense W
            gains = tuple(float(g) for g in np.abs(rng.normal([1.0, 0.1, 0.01], [0.3, 0.1, 0.01], size=(n, 3))).ravel())
            spec = EpisodeSpec("stage2", joints, fixed_base=False, pid_gains=gains, coordination=True)
            compiled, plain = both(ev, spec, np.eye(n).ravel() + rng.normal(0.0, 0.3, n * n))
            assert episode_digest(compiled) == episode_digest(plain)
        # a heavier torso and less friction: a perturbed copy of the model, the same loop
        ev.robot.perturb(mass_scale={"torso": 1.3}, friction_scale=0.6)
        spec, _ = stage2(exp, (1.0, 0.05, 0.0))
        compiled, plain = both(ev, spec, np.eye(n).ravel())
        assert episode_digest(compiled) == episode_digest(plain)
    finally:
        ev.close()


def test_the_loops_samples_are_what_observe_reports_after_each_step():
    from math import sqrt

    ev = evaluator("task.duration=1")
    spec, n = stage2(ev.experiment, (1.0, 0.1, 0.01))
    x = np.eye(n).ravel() + np.random.default_rng(4).normal(0.0, 0.3, n * n)
    try:
        loop, command = loop_for(ev, spec, x)
        steps = ev.experiment.task.n_steps
        assert loop.run(0, 10) == -1 and loop.run(10, steps) == -1
        got = loop.samples(0, steps + 1)
        # the plain loop's observations of the same episode, step by step, with its commands
        robot = ev.robot
        observed = [robot.reset(ev._starts[False], velocity_joints=spec.joints)]
        for t in range(steps):
            robot.apply(command[t])
            robot.step()
            observed.append(robot.observe())
        for name in ("q", "dq", "base_position", "base_quat_xyzw"):
            assert (
                np.array([getattr(o, name) for o in observed]).tobytes()
                == np.ascontiguousarray(getattr(got, name)).tobytes()
            ), name
        assert [o.contacts for o in observed] == got.contacts and [o.time for o in observed] == got.time
        # the norms as the fall check's configuration() computes them, from numpy's dot
        assert got.quat_norms.tolist() == [sqrt(o.base_quat_xyzw.dot(o.base_quat_xyzw)) for o in observed]
    finally:
        ev.close()


def test_a_step_the_plain_loop_would_fail_reruns_the_episode_there_with_the_same_error():
    import mujoco

    mujoco.set_mju_user_warning(lambda message: None)  # MuJoCo's warnings print and write MUJOCO_LOG.TXT
    try:
        # one physics step per 32 ms control step and stiff gains: a joint blows up after 0.38 s
        ev = evaluator("task.duration=2", "task.physics_dt=0.032", "task.control_dt=0.032")
        spec, n = stage2(ev.experiment, (50.0, 5.0, 1.0))
        x = 3.0 * np.eye(n).ravel()
        loop, _ = loop_for(ev, spec, x)
        status = loop.run(0, ev.experiment.task.n_steps)
        assert 0 <= status < ev.experiment.task.n_steps  # the compiled loop stops at the step and reports it
        compiled, plain = both(ev, spec, x)
        assert (
            compiled.diverged
            and compiled.diverged.startswith("a joint moved at")
            and compiled.diverged == plain.diverged
        )
        assert episode_digest(compiled) == episode_digest(plain)
        ev.close()
    finally:
        mujoco.set_mju_user_warning(None)


def test_the_compiled_loop_is_offered_only_where_it_is_exact(monkeypatch):
    ev = evaluator("task.duration=0.32")
    exp = ev.experiment
    robot = ev.robot
    spec, n = stage2(exp, (1.0, 0.0, 0.0))
    x = np.eye(n).ravel()
    task = exp.task
    command = np.zeros((task.n_steps + 1, n))
    try:
        robot.reset(ev._starts[False], velocity_joints=spec.joints)
        offered = lambda controller: robot.block_loop(controller, task.targets, task.n_steps, command)  # noqa: E731
        assert offered(exp.build_controller(spec, x)) is not None
        assert offered(Controller([PIDLayer(n), LinearLayer(n)])) is not None
        assert offered(Controller([PIDLayer(n), MLPLayer(n)])) is None  # no compiled MLP
        assert offered(Controller([LinearLayer(n)])) is None

        class Tuned(PIDLayer):  # a subclass may compute otherwise
            pass

        assert offered(Controller([Tuned(n), LinearLayer(n)])) is None
        assert offered(Controller([PIDLayer(2), LinearLayer(2)])) is None  # not the reset's velocity joints
        robot.perturb(push=Push("torso", (30.0, 0.0, 0.0), 0.1, 0.1))  # pushes are applied in the plain loop
        robot.reset(ev._starts[False], velocity_joints=spec.joints)
        assert offered(exp.build_controller(spec, x)) is None
        robot.perturb()
        robot.reset(ev._starts[False], velocity_joints=spec.joints)
        monkeypatch.setenv("LCCFW_COMPILED", "0")
        assert offered(exp.build_controller(spec, x)) is None
    finally:
        ev.close()


def test_a_pushed_episode_runs_the_plain_loop_and_is_unchanged():
    ev = evaluator("task.duration=1")
    spec, n = stage2(ev.experiment, (1.0, 0.0, 0.0))
    try:
        ev.robot.perturb(push=Push("torso", (40.0, 0.0, 0.0), 0.2, 0.1))
        compiled, plain = both(ev, spec, np.eye(n).ravel())
        assert episode_digest(compiled) == episode_digest(plain)
    finally:
        ev.close()


class StepByStepLoop:
    """A :class:`lccfw.sim.robot.BlockLoop` that runs the plain loop's own steps on a fake engine: for
    the logic of ``run_episode`` around a compiled loop (chunks, the plain loop's decisions
    replayed on them, an error inside a chunk), not a substitute for the real one above."""

    def __init__(self, robot, controller, targets, command):
        self.robot, self.controller, self.targets, self.command = robot, controller, targets, command
        self.idx = robot.idx
        self.observations = [robot.observe()]  # the reset's sample
        self.chunks = []

    def run(self, t0, t1):
        from lccfw.core.exceptions import SimulationError
        from lccfw.sim.robot import check_state, divergence_speeds

        self.chunks.append((t0, t1))
        assert len(self.observations) == t0 + 1  # consecutive chunks, from the last sample simulated
        for t in range(t0, t1):
            v = self.controller(self.targets - self.observations[t].q[self.idx])
            self.command[t] = v
            try:
                self.robot.apply(v)
                self.robot.step()
                obs = self.robot.observe()
                check_state(obs, divergence_speeds(self.robot.description))
            except SimulationError:
                return t
            self.observations.append(obs)
        return -1

    def samples(self, a, b):
        from lccfw.sim.robot import Samples

        got = self.observations[a:b]
        return Samples(
            [o.time for o in got],
            np.array([o.q for o in got]),
            np.array([o.dq for o in got]),
            np.array([o.base_position for o in got]),
            np.array([o.base_quat_xyzw for o in got]),
            [o.contacts for o in got],
        )


@pytest.mark.parametrize("record", [False, True])
@pytest.mark.parametrize("end_on_fall", [False, True])
@pytest.mark.parametrize(
    "case",
    ["sinks below the floor", "drops through the floor", "unsupported on one foot", "hand down", "diverges", "stands"],
)
def test_the_episode_around_a_block_loop_decides_as_the_plain_loop(description, case, end_on_fall, record):
    from test_episode import Integrator

    from lccfw.sim.falls import FallChecker
    from lccfw.sim.robot import InitialState
    from lccfw.task.definition import Task

    class Blocky(Integrator):
        loops = []

        def step(self):
            super().step()
            if case == "sinks below the floor" and self.steps >= 20:
                self.base[2] -= 0.2  # through the floor, both feet reported down
            if case == "drops through the floor" and self.steps == 20:
                self.base[2] -= 0.7  # in one step: below the floor before any sample on the ground

        def block_loop(self, controller, targets, n_steps, command):
            self.loops.append(StepByStepLoop(self, controller, targets, command))
            return self.loops[-1]

    contacts = {"unsupported on one foot": {"right_foot"}, "hand down": {"right_foot", "left_hand"}}.get(
        case, {"left_foot", "right_foot"}
    )
    task = Task(
        ("left_hip_pitch",), (1.0,), duration=1.6, control_dt=0.032, fall_penalty_per_s=100.0, end_on_fall=end_on_fall
    )
    start = InitialState(description.standing_base_position, np.array([0, 0, 0, 1.0]), description.standing_q())
    checker = FallChecker(description)
    results = []
    for compiled in (True, False):
        pid = PIDLayer(1)
        pid.set_params([1.0, 0.1, 0.01])
        robot = Blocky(description, fail_after=30 if case == "diverges" else None, contacts=contacts)
        results.append(
            run_episode(
                robot,
                task,
                Controller([pid, LinearLayer(1)]),
                start,
                fall_checker=checker,
                record=record,
                compiled=compiled,
            )
        )
    blocks, plain = results
    assert episode_digest(blocks) == episode_digest(plain)
    chunks = Blocky.loops[0].chunks
    assert chunks[0][0] == 0 and all(a1 == b0 for (_, a1), (b0, _) in zip(chunks, chunks[1:]))
    if end_on_fall:  # chunks of limit (16 samples) steps, doubling
        assert [b - a for a, b in chunks[:2]] == [16, 32][: len(chunks[:2])]
    expected = {
        "sinks below the floor": ("fell at its fall height" if end_on_fall else "below the floor"),
        "drops through the floor": "below the floor",
        "unsupported on one foot": "ended" if end_on_fall else "fell",
        "hand down": "ended" if end_on_fall else "fell",
        "diverges": "diverged",
        "stands": "stood",
    }[case]
    if expected == "below the floor":
        assert "below the floor" in blocks.diverged
    elif expected == "diverged":
        assert blocks.diverged == "diverged at t=0.960 s" and len(Blocky.loops) == 1  # the plain loop ran it again
    elif expected == "stood":
        assert not blocks.fell and blocks.ended_at_fall_s is None
    elif expected in ("ended", "fell at its fall height"):
        assert blocks.fell and blocks.diverged is None and blocks.ended_at_fall_s is not None
    else:
        assert blocks.fell and blocks.ended_at_fall_s is None


def test_a_loop_numba_cannot_compile_leaves_the_plain_loop_with_one_warning(monkeypatch):
    from lccfw.backends import _mujoco_compiled

    def broken(*args):
        raise TypeError("No implementation of function <built-in function mj_step> found for signature")

    ev = evaluator("task.duration=1")
    spec, n = stage2(ev.experiment, (1.0, 0.0, 0.0))
    try:
        expected = both(ev, spec, np.eye(n).ravel())[1]
        monkeypatch.setattr(_mujoco_compiled, "_kernel", broken)
        monkeypatch.setattr(_mujoco_compiled, "_reason", None)
        with pytest.warns(RuntimeWarning, match="plain loop: numba could not compile it .TypeError: No implementation"):
            result = ev(spec, np.eye(n).ravel())
        assert episode_digest(result) == episode_digest(
            run_episode(
                ev.robot,
                ev.experiment.task,
                ev.experiment.build_controller(spec, np.eye(n).ravel()),
                ev._starts[False],
                fall_checker=ev.fall_checker,
                compiled=False,
            )
        )
        assert result.cost == expected.cost and loop_for(ev, spec, np.eye(n).ravel())[0] is None  # and no more tries
    finally:
        ev.close()


def test_no_compiled_loop_without_numba_or_with_its_jit_disabled(tmp_path):
    import os
    import subprocess
    import sys

    probe = "from lccfw.backends import _mujoco_compiled as c; print(c.unavailable())"
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.startswith("NUMBA_DISABLE_JIT is set"), out.stderr
    # numba not importable (a module of that name that fails to import shadows it)
    (tmp_path / "numba.py").write_text("raise ImportError('no numba here')\n")
    env = {**os.environ, "PYTHONPATH": str(tmp_path)}
    out = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.startswith("numba is not installed (pip install 'lccfw[fast]')"), (
        out.stderr
    )


def test_by_default_a_process_runs_compiled_from_its_fiftieth_episode_on(monkeypatch):
    from lccfw.backends import _mujoco_compiled
    from lccfw.core.exceptions import InvalidConfig

    monkeypatch.delenv("LCCFW_COMPILED")  # unset: auto
    monkeypatch.setattr(_mujoco_compiled, "_asked", 0)
    assert [_mujoco_compiled.offered() for _ in range(50)] == [False] * 49 + [True]
    monkeypatch.setenv("LCCFW_COMPILED", "auto")
    assert _mujoco_compiled.offered()
    monkeypatch.setenv("LCCFW_COMPILED", "0")
    assert not _mujoco_compiled.offered()
    monkeypatch.setenv("LCCFW_COMPILED", "sometimes")
    with pytest.raises(
        InvalidConfig,
        match=r"LCCFW_COMPILED='sometimes': expected 1 \(compiled from the first episode\), 0 \(never\) or auto \(from the 50th episode\)",
    ):
        _mujoco_compiled.offered()
    # an episode of a controller it cannot run does not count
    monkeypatch.delenv("LCCFW_COMPILED")
    monkeypatch.setattr(_mujoco_compiled, "_asked", 0)
    ev = evaluator("task.duration=0.32")
    try:
        n = len(ev.experiment.task.joints)
        ev.robot.reset(ev._starts[False], velocity_joints=ev.experiment.task.joints)
        command = np.zeros((ev.experiment.task.n_steps + 1, n))
        assert (
            ev.robot.block_loop(
                Controller([PIDLayer(n), MLPLayer(n)]), ev.experiment.task.targets, ev.experiment.task.n_steps, command
            )
            is None
        )
        assert _mujoco_compiled._asked == 0
    finally:
        ev.close()


def test_a_process_pool_of_compiled_workers_gives_the_serial_plain_histories(monkeypatch):
    from lccfw.core.records import Job
    from lccfw.learning.executors import make_executor

    exp = Experiment(load_config(None, ["task.duration=2"], cli={"backend.name": "mujoco"}))
    rng = np.random.default_rng(6)
    spec, n = stage2(exp, (1.0, 0.05, 0.0))
    jobs = [Job(spec, np.eye(n).ravel() + rng.normal(0.0, 0.2, n * n)) for _ in range(6)]
    monkeypatch.setenv("LCCFW_COMPILED", "0")
    with make_executor(exp, kind="serial", workers=None) as ex:
        plain = [episode_digest(r) for r in ex.run(jobs)]
    monkeypatch.setenv("LCCFW_COMPILED", "1")  # the spawned workers inherit it
    with make_executor(exp, kind="process", workers=2) as ex:
        compiled = [episode_digest(r) for r in ex.run(jobs)]
    assert compiled == plain


def gym_episode(env, seed, actions):
    """reset and the steps of ``actions`` until the episode ends: everything the env returned."""
    out = [env.reset(seed=seed)]
    for a in actions:
        out.append(env.step(a))
        if out[-1][2] or out[-1][3]:
            break
    return out


def same_outputs(a, b):
    import pickle

    return pickle.dumps(a) == pickle.dumps(b)


@pytest.mark.parametrize(
    "options",
    [
        {},
        {"terminate_on_fall": False, "overrides": ["task.duration=3", "task.end_on_fall=false"]},
        {"initial_noise": 0.05, "dtype": np.float64, "overrides": ["task.duration=3"]},
    ],
)
def test_the_gym_environment_steps_through_the_compiled_loop_bit_for_bit(monkeypatch, options):
    from lccfw.gym import OneLegEquilibriumEnv

    env = OneLegEquilibriumEnv(backend="mujoco", **options)
    n, limit = env.task.n_steps, env.action_space.high
    try:
        for seed, scale in enumerate((0.05, 0.3, 1.0)):  # stands, staggers, falls
            actions = np.random.default_rng(seed).uniform(-scale, scale, size=(n, limit.size)) * limit
            monkeypatch.setenv("LCCFW_COMPILED", "0")
            plain = gym_episode(env, seed, actions)
            assert env._loop is None
            monkeypatch.setenv("LCCFW_COMPILED", "1")
            compiled = gym_episode(env, seed, actions)
            assert env._loop is not None  # it ran compiled to the end
            assert same_outputs(compiled, plain)  # observations, rewards, flags and infos
            assert compiled[-1][4]["episode_cost"] == pytest.approx(
                -sum(step[1] for step in compiled[1:]) * env.reward_scale
            )
            assert env.render() is None  # the last sample's observation is there (no render mode)
    finally:
        env.close()


def test_a_diverging_gym_episode_is_the_plain_ones_and_is_judged_as_run_episode_judges_it(monkeypatch):
    import mujoco

    from lccfw.gym import OneLegEquilibriumEnv

    mujoco.set_mju_user_warning(lambda message: None)
    # one physics step per control step and a servo too stiff for it (kp 2000 at 32 ms): a joint blows up
    overrides = ["task.duration=2", "task.physics_dt=0.032", "task.control_dt=0.032", "backend.servo_kp=2000"]
    env = OneLegEquilibriumEnv(backend="mujoco", overrides=overrides)
    try:
        n, limit = env.task.n_steps, env.action_space.high
        actions = np.tile(limit, (n, 1)) * np.array([1.0, -1.0, 1.0])[: limit.size]  # flat out: a joint blows up
        monkeypatch.setenv("LCCFW_COMPILED", "0")
        plain = gym_episode(env, 0, actions)
        monkeypatch.setenv("LCCFW_COMPILED", "1")
        compiled = gym_episode(env, 0, actions)
        assert env._loop is None  # the compiled loop stopped at the step, the plain one took it
        assert same_outputs(compiled, plain)
        info = compiled[-1][4]
        # check_state's blow-up, as run_episode words it, ends the episode and charges the rest
        assert compiled[-1][2] and info["diverged"] and info["diverged"].startswith("a joint moved at")
        assert len(compiled) - 1 < n and info["episode_cost"] == pytest.approx(-sum(step[1] for step in compiled[1:]))
    finally:
        env.close()
        mujoco.set_mju_user_warning(None)


def test_a_command_loop_numba_cannot_compile_leaves_the_gym_env_on_the_plain_step_with_one_warning(monkeypatch):
    from lccfw.backends import _mujoco_compiled
    from lccfw.gym import OneLegEquilibriumEnv

    def broken(*args):
        raise TypeError("No implementation of function <built-in function mj_step> found for signature")

    env = OneLegEquilibriumEnv(backend="mujoco", overrides=["task.duration=1"])
    try:
        n, limit = env.task.n_steps, env.action_space.high
        actions = np.random.default_rng(5).uniform(-0.3, 0.3, size=(n, limit.size)) * limit
        monkeypatch.setenv("LCCFW_COMPILED", "0")
        plain = gym_episode(env, 0, actions)
        monkeypatch.setenv("LCCFW_COMPILED", "1")
        env.reset(seed=0)
        assert env._loop is not None
        monkeypatch.setattr(_mujoco_compiled, "_packed", broken)
        monkeypatch.setattr(_mujoco_compiled, "_reason", None)
        with pytest.warns(RuntimeWarning, match="plain loop: numba could not compile it .TypeError: No implementation"):
            compiled = gym_episode(env, 0, actions)
        assert same_outputs(compiled, plain) and env._loop is None
        env.reset(seed=0)
        assert env._loop is None  # and no more tries
    finally:
        env.close()


def test_a_support_margin_numba_cannot_compile_is_computed_in_python_with_one_warning(monkeypatch):
    from lccfw.core.description import load_description
    from lccfw.sim import _fall_compiled
    from lccfw.sim.falls import FallChecker

    def broken(*args):
        raise TypeError("No implementation of function <built-in function hypot> found for signature")

    description = load_description("humanoid25")
    checker = FallChecker(description)
    com = checker.com_model.com(
        description.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0]), description.standing_q()
    )
    feet = frozenset(checker.feet)
    expected = checker.judge(com, feet)
    monkeypatch.setattr(_fall_compiled, "_function", broken)
    monkeypatch.setattr(_fall_compiled, "_reason", None)
    with pytest.warns(RuntimeWarning, match="support margins in Python: numba could not compile it .TypeError"):
        got = checker.judge(com, feet, compiled=True)
    assert got.support_margin == expected.support_margin > 0
    assert checker.judge(com, feet, compiled=True).support_margin == expected.support_margin  # in Python from now on
    assert _fall_compiled.margin() is None


def test_a_loop_refuses_steps_outside_its_episode_and_rows_too_narrow_for_an_observation():
    # the kernel writes without bounds checks: the loop checks the steps and the arrays it is given
    ev = evaluator("task.duration=0.32")
    try:
        n_steps, robot = ev.experiment.task.n_steps, ev.robot
        robot.reset(ev._starts[False], velocity_joints=ev.experiment.task.joints)
        command = np.zeros((n_steps + 1, len(ev.experiment.task.joints)))
        loop = robot.command_loop(n_steps, command)
        with pytest.raises(ValueError, match=r"steps 10 \.\. 10 are outside the episode's 0 \.\. 9"):
            loop.run(10, 11)
        assert loop.run(0, n_steps) == -1
        with pytest.raises(ValueError, match=r"cannot take the 57 columns of an observation"):  # 2 x 25 joints + 7
            robot.command_loop(n_steps, command, rows=np.zeros((n_steps + 1, 10)))
        with pytest.raises(ValueError, match=r"need 11 rows"):
            robot.command_loop(n_steps, command[:5])
    finally:
        ev.close()


def test_a_held_goal_is_judged_the_same_through_the_compiled_loop_and_the_plain_one():
    """The hold's re-simulation goes through the compiled loop where the episode did: a learned
    controller (MuJoCo seed 1's of 25 Dec 2026) reaches the held goal either way, bit for bit."""
    ev = evaluator()
    exp = ev.experiment
    gains = (0.5396838064033518, 0.0, 0.0, 0.5884115439438233, 0.05730257533958079, 0.0, 0.6361829612854889, 0.0, 0.0)
    w = np.array(
        [
            1.0142133161981906,
            0.3143277879605232,
            0.19784905607617928,
            -0.06675823777381251,
            0.8817245091498103,
            -0.33935215130615215,
            -0.05162672982641143,
            -0.12407778055453134,
            0.7604732035241252,
        ]
    )
    spec = EpisodeSpec("final", exp.task.joints, fixed_base=False, pid_gains=gains, coordination=True)
    try:
        assert loop_for(ev, spec, w)[0] is not None
        compiled, plain = both(ev, spec, w, record=False)
    finally:
        ev.close()
    assert compiled.goal_reached and compiled.hold.held and compiled.hold.held_s == pytest.approx(313 * 0.032)
    assert episode_digest(compiled) == episode_digest(plain)
