import numpy as np
import pytest

from lccfw.core.config_load import load_config
from lccfw.core.exceptions import InvalidConfig
from lccfw.core.records import EpisodeSpec
from lccfw.learning.evaluator import Evaluator
from lccfw.learning.experiment import Experiment
from lccfw.learning.runner import run_protocol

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
    with pytest.raises(
        InvalidConfig, match="protocol.suspended_joints lists 'right_knee_pitch', which is not a task joint"
    ):
        Experiment(load_config(None, ["protocol.suspended_joints=['right_knee_pitch']"]))


def test_stages_can_have_their_own_iteration_counts():
    res = run_protocol(
        Experiment(load_config(None, TINY + ["protocol.stage1_iterations=1", "protocol.stage2_iterations=3"]))
    )
    assert [e.iteration for e in res.history if e.stage == "stage1" and e.joint == "back_roll"] == [0, 0, 1]
    assert [e.iteration for e in res.history if e.stage == "stage2"] == [0, 0, 1, 1, 2, 2, 3]


def test_mlp_coordination_starts_exactly_where_linear_starts_on_a_real_episode():
    """Baseline with mlp's initial parameters = baseline with W = I, bit for bit (MuJoCo, 1 s)."""
    results = {}
    for family in ("linear", "mlp"):
        exp = Experiment(
            load_config(None, ["task.duration=0.96", f"controller.layer2={family}"], cli={"backend.name": "mujoco"})
        )
        ev = Evaluator(exp)
        try:
            spec = EpisodeSpec(
                "baseline", exp.task.joints, fixed_base=False, pid_gains=(0.6, 0.02, 0.001) * 3, coordination=True
            )
            results[family] = ev(spec, exp.initial_layer2_params(), record=True)
        finally:
            ev.close()
    lin, mlp = results["linear"], results["mlp"]
    assert lin.cost == mlp.cost
    assert np.array_equal(lin.trajectory.command, mlp.trajectory.command) and np.array_equal(
        lin.trajectory.q, mlp.trajectory.q
    )


def test_stage2_learns_the_mlp_parameters_with_the_learner():
    res = run_protocol(
        Experiment(
            load_config(
                None,
                TINY + ["controller.layer2=mlp", "controller.layer2_options.width=4", "protocol.stage1=false"],
                cli={"backend.name": "mujoco"},
            )
        )
    )
    stage2 = [e for e in res.history if e.stage == "stage2"]
    assert all(len(e.params) == 4 * 3 + 4 + 3 * 4 + 3 for e in stage2)
    assert set(res.layer2_views) == {"W1", "b1", "W2", "b2"}
    assert np.asarray(res.layer2_views["W2"]).shape == (3, 4) and np.any(np.asarray(res.layer2_views["W2"]) != 0)


def test_a_family_in_the_wrong_slot_is_rejected_naming_the_families_of_each_slot():
    with pytest.raises(InvalidConfig) as err:
        Experiment(load_config(None, ["controller.layer1=mlp"]))
    assert str(err.value) == (
        "controller.layer1 is 'mlp', a layer-2 (coordination) family, not a layer-1 (per-joint feedback) one "
        "(layer-1 families: pid; layer-2 families: linear, mlp)"
    )


# -- stopping criteria: the logic around the executor, with a fake one (no simulator) ----------

from lccfw.core.records import EpisodeResult  # noqa: E402
from lccfw.learning.executors.base import Executor  # noqa: E402


class FakeExecutor(Executor):
    """Costs from a formula of the parameters: the stopping logic, not physics, is under test."""

    kind = "fake"

    def __init__(self, cost, one_leg=lambda spec, x: False, goal=lambda spec, x: False):
        super().__init__(workers=1)
        self.cost, self.one_leg, self.goal = cost, one_leg, goal
        self.episodes = 0

    def imap(self, jobs):
        for i, job in enumerate(jobs):
            self.episodes += 1
            n = len(job.spec.joints)
            yield (
                i,
                EpisodeResult(
                    cost=float(self.cost(job.spec, job.x)),
                    joint_costs=np.zeros(n),
                    fell=False,
                    time_on_ground_s=0.0,
                    longest_unsupported_s=0.0,
                    final_errors=np.zeros(n),
                    one_leg_stand=bool(self.one_leg(job.spec, job.x)),
                    one_leg_time_s=0.0,
                    com_drift=0.0,
                    goal_reached=bool(self.goal(job.spec, job.x)),
                ),
            )


def fake_run(
    settings, cost=lambda spec, x: float(np.sum(x**2)), one_leg=lambda spec, x: False, goal=lambda spec, x: False
):
    experiment = Experiment(load_config(None, ["protocol.iterations=10"] + settings))
    return run_protocol(experiment, executor=FakeExecutor(cost, one_leg, goal))


def stage_rows(result, stage, joint=None):
    return [
        e for e in result.history if e.stage == stage and (joint is None or e.joint == joint) and e.role != "selected"
    ]


def test_a_stage_stops_before_an_iteration_that_would_exceed_max_evaluations():
    result = fake_run(["protocol.max_evaluations=5"])
    for stage in result.stage1 + [result.stage2]:
        assert (stage.iterations, stage.stop_reason) == (2, "evaluations")
    assert len(stage_rows(result, "stage2")) == 4


def test_a_stage_stops_after_patience_iterations_without_a_new_best():
    result = fake_run(["protocol.patience=3", "protocol.stage1=false"], cost=lambda spec, x: 7.0)
    assert (result.stage2.iterations, result.stage2.stop_reason) == (4, "no improvement")


def test_a_stage_stops_once_it_reaches_its_target_cost():
    result = fake_run(
        ["protocol.stage2_target_cost=3.0", "protocol.stage1_target_cost=0.0"], cost=lambda spec, x: float(np.sum(x))
    )
    assert (result.stage2.iterations, result.stage2.stop_reason) == (1, "target cost")  # J(W = I) = 3
    assert all(s.stop_reason == "iterations" and s.iterations == 10 for s in result.stage1)


def test_stage_2_can_stop_at_the_first_one_leg_stand_and_the_history_marks_it():
    def one_leg(spec, x):
        return spec.coordination and not np.array_equal(x, np.eye(3).ravel())  # every perturbed W

    result = fake_run(["protocol.stop_on_one_leg=true", "protocol.stage1=false"], one_leg=one_leg)
    assert (result.stage2.iterations, result.stage2.stop_reason) == (1, "one-leg stand")
    assert [e.one_leg for e in stage_rows(result, "stage2")] == [False, True]
    # the stage keeps the candidate it stopped for, not the lowest cost (here W = I)
    np.testing.assert_array_equal(result.stage2.params, stage_rows(result, "stage2")[1].params)
    assert not np.array_equal(result.stage2.params, np.eye(3).ravel())
    untouched = fake_run(["protocol.stage1=false"], one_leg=one_leg)
    assert untouched.stage2.iterations == 10


def test_stage_2_stops_at_the_first_evaluation_that_reaches_the_goal_and_keeps_it():
    def goal(spec, x):  # the first perturbed W whose W[0, 1] moved up
        return spec.coordination and x[1] > 0.02

    result = fake_run(["protocol.stage1=false", "protocol.stage2_iterations=500"], goal=goal)
    rows = stage_rows(result, "stage2")
    first = next(e for e in rows if e.goal)
    assert result.stage2.stop_reason == "goal" and rows[-1].iteration == first.iteration  # stopped after that iteration
    assert result.stage2.iterations == first.iteration + 1 < 500
    np.testing.assert_array_equal(result.stage2.params, first.params)
    assert result.first_goal_evaluation == first.evaluation and result.success  # the final episode runs the kept W
    assert fake_run(["protocol.stage1=false", "protocol.stop_on_goal=false"], goal=goal).stage2.iterations == 10


def test_stage_iterations_default_to_40_per_joint_and_1000_in_stage_2_unless_iterations_is_set():
    p = load_config(None).protocol
    assert (p.iterations, p.stage_iterations("stage1"), p.stage_iterations("stage2")) == (None, 40, 1000)
    p = load_config(None, ["protocol.iterations=3"]).protocol
    assert (p.stage_iterations("stage1"), p.stage_iterations("stage2")) == (3, 3)
    p = load_config(None, ["protocol.iterations=3", "protocol.stage2_iterations=7"]).protocol
    assert (p.stage_iterations("stage1"), p.stage_iterations("stage2")) == (3, 7)


def test_a_learner_that_never_evaluates_its_iterate_gets_one_initial_evaluation():
    result = fake_run(["protocol.stage1=false", "learner.antithetic=true", "protocol.iterations=3"])
    roles = [(e.iteration, e.role) for e in result.history if e.stage == "stage2"]
    assert roles == [
        (0, "plus"),
        (0, "minus"),
        (0, "initial"),
        (1, "plus"),
        (1, "minus"),
        (2, "plus"),
        (2, "minus"),
        (3, "selected"),
    ]
    assert result.stage2.initial_cost == 3.0  # sum of squares of W = I


def test_a_learner_that_never_evaluates_its_iterate_reports_its_best_for_progress_and_the_plot(tmp_path):
    """Antithetic weight perturbation never evaluates w: each iteration's rows carry what the
    learner reports (Learner.recommend: by default the best cost told so far), the progress lines
    print it as J, and cost_per_iteration.png plots it."""
    from lccfw.analysis import plots
    from lccfw.analysis.plots import _cost_per_iteration

    messages = []
    exp = Experiment(
        load_config(
            None, ["task.duration=0.32", "protocol.iterations=3", "learner.antithetic=true", "backend.name=mujoco"]
        )
    )
    res = run_protocol(exp, progress=messages.append)
    for stage in ("stage1", "stage2"):
        rows = [e for e in res.history if e.stage == stage and e.joint == ("all" if stage == "stage2" else "back_roll")]
        learned = [e for e in rows if e.role in ("plus", "minus")]
        assert learned and all(e.role != "current" for e in rows)
        for it in range(3):
            told = [e.cost for e in learned if e.iteration <= it]
            assert {e.reported_cost for e in rows if e.iteration == it and e.role != "selected"} == {min(told)}
    last = [m for m in messages if m.startswith("stage 2 coordination: iteration 3/3")]
    best = min(e.cost for e in res.history if e.stage == "stage2" and e.role in ("plus", "minus"))
    assert last == [f"stage 2 coordination: iteration 3/3  J = {best:.2f}  best = {best:.2f}"]
    fig = _cost_per_iteration(res)
    labels = {ax.get_ylabel() for ax in fig.axes}
    assert labels == {"J reported by the learner"}
    line = fig.axes[-1].lines[0]
    assert list(line.get_ydata()) == [
        min(e.cost for e in res.history if e.stage == "stage2" and e.role in ("plus", "minus") and e.iteration <= it)
        for it in range(3)
    ]
    plots.plt.close(fig)
