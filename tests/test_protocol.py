import numpy as np
import pytest

from lccfw.config import load_config
from lccfw.exceptions import InvalidConfig
from lccfw.protocol import EpisodeSpec, Evaluator, Experiment, run_protocol

TINY = ["task.duration=0.32", "protocol.iterations=2"]


def test_protocol_is_bit_identical_for_a_seed_and_differs_for_another():
    a = run_protocol(Experiment(load_config(None, TINY + ["seed=5"])))
    b = run_protocol(Experiment(load_config(None, TINY + ["seed=5"])))
    c = run_protocol(Experiment(load_config(None, TINY + ["seed=6"])))
    assert a.history == b.history
    assert a.history != c.history
    np.testing.assert_array_equal(a.layer2_params, b.layer2_params)


def test_stage1_learns_one_pid_per_joint_then_stage2_learns_w_from_identity():
    res = run_protocol(Experiment(load_config(None, TINY)))
    assert [s.joint for s in res.stage1] == ["back_roll", "left_hip_pitch", "left_knee_pitch"]
    assert all(s.params.shape == (3,) for s in res.stage1)
    np.testing.assert_array_equal(res.stage2.initial_params, np.eye(3).ravel())
    stage2 = [e for e in res.history if e.stage == "stage2"]
    assert stage2[0].role == "current" and stage2[0].params == tuple(np.eye(3).ravel())
    assert len(stage2) == 2 * 2 + 1
    # every PID candidate respects the non-negative gain bound
    assert all(min(e.params) >= 0 for e in res.history if e.stage == "stage1")


def test_hip_and_knee_learn_suspended_without_floor_contact_and_the_back_learns_standing():
    res = run_protocol(Experiment(load_config(None, TINY)))
    by_joint = {s.joint: s.episode.trajectory for s in res.stage1}
    assert by_joint["left_hip_pitch"].contact_links == () and by_joint["left_knee_pitch"].contact_links == ()
    assert np.isnan(by_joint["left_hip_pitch"].com).all()  # no fall check when the base is held
    assert set(by_joint["back_roll"].contact_links) == {"left_foot", "right_foot"}


def test_initial_coordination_is_the_direct_solution():
    exp = Experiment(load_config(None, ["task.duration=0.64"]))
    ev = Evaluator(exp)
    try:
        pid = (0.5, 0.0, 0.0) * 3
        spec = EpisodeSpec("stage2", exp.task.joints, fixed_base=False, pid_gains=pid, coordination=True)
        r = ev(spec, np.eye(3).ravel(), record=True)
    finally:
        ev.close()
    # v = W u with W = I: each motor gets its own PID output, kp * error, at the first step
    np.testing.assert_allclose(r.trajectory.command[0], 0.5 * np.array([0.4, 1.5, 1.5]))


def test_suspended_joint_that_is_not_a_task_joint_is_rejected():
    with pytest.raises(InvalidConfig, match="protocol.suspended_joints lists 'right_knee_pitch', which is not a task joint"):
        Experiment(load_config(None, ["protocol.suspended_joints=['right_knee_pitch']"]))


def test_stages_can_have_their_own_iteration_counts():
    res = run_protocol(Experiment(load_config(None, TINY + ["protocol.stage1_iterations=1", "protocol.stage2_iterations=3"])))
    assert [e.iteration for e in res.history if e.stage == "stage1" and e.joint == "back_roll"] == [0, 0, 1]
    assert [e.iteration for e in res.history if e.stage == "stage2"] == [0, 0, 1, 1, 2, 2, 3]
