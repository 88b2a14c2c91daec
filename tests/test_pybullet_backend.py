"""PyBullet-specific checks (the shared Robot contract is in test_backend_conformance.py)."""

import numpy as np
import pytest

TASK_JOINTS = ["back_roll", "left_hip_pitch", "left_knee_pitch"]


def test_every_link_gets_the_robot_friction_and_the_floor_one(pybullet_robot, description, standing):
    pybullet_robot.reset(standing, velocity_joints=[])
    settings = pybullet_robot.contact_settings()
    assert settings.pop("floor") == 1.0  # Bullet multiplies the two coefficients
    assert set(settings) == set(description.links)
    assert all(mu == pytest.approx(description.lateral_friction) for mu in settings.values())


def _episode_bytes(result):
    tr = result.trajectory
    return (
        result.cost,
        result.fell,
        result.time_on_ground_s,
        tr.q.tobytes(),
        tr.dtheta.tobytes(),
        tr.base_position.tobytes(),
        tr.contacts.tobytes(),
    )


def test_kept_worlds_give_the_episodes_of_a_freshly_built_world_in_any_order():
    from lccfw.core.config_load import load_config
    from lccfw.core.records import EpisodeSpec
    from lccfw.learning.evaluator import Evaluator
    from lccfw.learning.experiment import Experiment

    exp = Experiment(load_config(None, ["task.duration=1.5"], cli={"backend.name": "pybullet"}))
    joints = exp.task.joints
    n = len(joints)
    standing = EpisodeSpec("stage2", joints, fixed_base=False, pid_gains=(0.2, 0.0, 0.0) * n, coordination=True)
    falling = EpisodeSpec("stage2", joints, fixed_base=False, pid_gains=(1.0, 0.0, 0.0) * n, coordination=True)
    one_joint = EpisodeSpec("stage1", (joints[0],), fixed_base=False)
    suspended = EpisodeSpec("stage1", ("left_hip_pitch",), fixed_base=True)
    w = np.eye(n).ravel()
    episodes = [
        (standing, np.zeros(n * n)),
        (one_joint, np.array([2.0, 0.1, 0.0])),
        (standing, np.zeros(n * n)),
        (suspended, np.array([1.0, 0.0, 0.0])),
        (falling, w * 3),
        (standing, np.zeros(n * n)),
        (one_joint, np.array([2.0, 0.1, 0.0])),
    ]
    kept = Evaluator(exp)
    try:
        in_sequence = [_episode_bytes(kept(spec, x, record=True)) for spec, x in episodes]
        assert len(kept.robot._worlds) == 2  # one world per base mode, kept
    finally:
        kept.close()
    fresh = []
    for spec, x in episodes:
        ev = Evaluator(exp)
        try:
            fresh.append(_episode_bytes(ev(spec, x, record=True)))
        finally:
            ev.close()
    assert [f == s for f, s in zip(fresh, in_sequence)] == [True] * len(episodes)


def test_the_solver_is_dantzig_unless_si_is_named_or_implied_by_an_older_runs_iterations(tmp_path):
    """PyBullet's default solver is dantzig. A config that gives solver_iterations without a solver
    (what every PyBullet run wrote before backend.solver existed) means the iterative solver, so an
    older run's config.toml repeats that run; the two solvers give different episodes."""
    from lccfw.backends.pybullet_ import PyBulletOptions
    from lccfw.core.config_load import load_config
    from lccfw.core.records import EpisodeSpec
    from lccfw.learning.evaluator import Evaluator
    from lccfw.learning.experiment import Experiment

    assert PyBulletOptions().solver == "dantzig" and PyBulletOptions().cfm == 1e-6
    assert PyBulletOptions(solver="si").cfm == 0.0
    old = tmp_path / "config.toml"  # a PyBullet run's config.toml of 16 Dec 2026
    old.write_text(
        '[backend]\nname = "pybullet"\nsolver_iterations = 150\nservo_position_gain = 0.5\ncone_friction = true\n'
    )
    costs = {}
    for label, path, overrides in (("old run", old, []), ("si", None, ["backend.solver=si"]), ("default", None, [])):
        exp = Experiment(
            load_config(path, ["task.duration=1.0", *overrides], cli={} if path else {"backend.name": "pybullet"})
        )
        ev = Evaluator(exp)
        try:
            assert ev.robot.options.solver == ("dantzig" if label == "default" else "si")
            n = len(exp.task.joints)
            costs[label] = ev(
                EpisodeSpec(
                    "stage2", exp.task.joints, fixed_base=False, pid_gains=(1.0, 0.0, 0.0) * n, coordination=True
                ),
                np.eye(n).ravel(),
            ).cost
        finally:
            ev.close()
    assert costs["old run"] == costs["si"] != costs["default"], costs


def test_a_non_finite_state_from_the_engine_is_a_simulation_error_and_a_huge_finite_one_is_not(
    pybullet_robot, standing
):
    """observe() tests the state with one finite sum and leaves a sum that overflows to the full
    per-entry test: NaN and inf in a joint or the base raise, finite values that overflow the sum do not."""
    from lccfw.core.exceptions import SimulationError

    robot = pybullet_robot
    p = robot._p
    for corrupt in (
        lambda: p.resetJointState(robot._body, int(robot._idx[3]), float("nan"), 0.0),
        lambda: p.resetJointState(robot._body, int(robot._idx[3]), float("inf"), 0.0),
        lambda: p.resetBasePositionAndOrientation(robot._body, [float("nan"), 0.0, 0.8], [0, 0, 0, 1]),
    ):
        robot.reset(standing, velocity_joints=TASK_JOINTS)
        corrupt()
        with pytest.raises(SimulationError, match="PyBullet state became non-finite at t=0.000 s"):
            robot.observe()
    robot.reset(standing, velocity_joints=TASK_JOINTS)
    p.resetBasePositionAndOrientation(
        robot._body, [1e308, 1e308, 0.8], [0, 0, 0, 1]
    )  # the sum overflows; every entry is finite
    assert robot.observe().base_position[0] == 1e308
    robot.reset(standing, velocity_joints=TASK_JOINTS)  # the fixture's robot back in its standing state
