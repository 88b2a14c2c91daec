"""The episode loop's own logic, on a kinematic stand-in robot (the real engines are tested elsewhere)."""

import numpy as np
import pytest

from lccfw.controllers.base import Controller
from lccfw.controllers.linear import LinearLayer
from lccfw.controllers.pid import PIDLayer
from lccfw.core.exceptions import SimulationError
from lccfw.sim.robot import InitialState, Observation, Robot
from lccfw.task.definition import Task
from lccfw.task.episode import run_episode


class Integrator(Robot):
    """q += v dt for the velocity joints; raises like a diverged engine after ``fail_after`` steps."""

    backend_name = "integrator"

    def __init__(self, description, fail_after=None, contacts=frozenset()):
        super().__init__(description, physics_dt=0.032, control_dt=0.032)
        self.fail_after = fail_after
        self.contacts = frozenset(contacts)
        self.base = np.zeros(3)

    def reset(self, state, *, velocity_joints):
        self.q = np.array(state.q, dtype=float)
        self.base = np.array(state.base_position, dtype=float)
        self.idx = self.joint_indices(velocity_joints)
        self.v = np.zeros(len(self.idx))
        self.t, self.steps = 0.0, 0
        return self.observe()

    def apply(self, v):
        self.v = np.asarray(v, dtype=float)

    def step(self):
        if self.fail_after is not None and self.steps >= self.fail_after:
            raise SimulationError(f"diverged at t={self.t:.3f} s")
        self.q[self.idx] += self.v * self.control_dt
        self.t += self.control_dt
        self.steps += 1

    def observe(self):
        dq = np.zeros_like(self.q)
        dq[self.idx] = self.v
        return Observation(self.t, self.q.copy(), dq, self.base.copy(), np.array([0, 0, 0, 1.0]), self.contacts)

    def close(self):
        pass


def _setup(description, fail_after=None):
    task = Task(("left_hip_pitch",), (1.0,), duration=0.32, control_dt=0.032, fall_penalty_per_s=100.0)
    pid = PIDLayer(1)
    pid.set_params([1.0, 0.0, 0.0])
    start = InitialState(np.zeros(3), np.array([0, 0, 0, 1.0]), description.standing_q(), fixed_base=True)
    return Integrator(description, fail_after), task, Controller([pid, LinearLayer(1)]), start


def test_episode_cost_is_equation_10_over_every_sample(description):
    robot, task, ctrl, start = _setup(description)
    res = run_episode(robot, task, ctrl, start, record=True)
    theta = res.trajectory.theta[:, 0]
    # exact discrete dynamics: theta_{t+1} = theta_t + dt * kp * (1 - theta_t)
    expected = [0.0]
    for _ in range(10):
        expected.append(expected[-1] + 0.032 * (1.0 - expected[-1]))
    np.testing.assert_allclose(theta, expected, rtol=0, atol=1e-12)
    v = np.r_[0.0, 1.0 - np.array(expected[:-1])]  # velocity observed after each step
    assert res.cost == pytest.approx(np.sum((1.0 - np.array(expected)) ** 2) + np.sum(v**2), abs=1e-12)
    assert not res.fell and res.diverged is None


def test_a_diverged_simulation_fails_the_episode_with_a_finite_penalty(description):
    robot, task, ctrl, start = _setup(description, fail_after=4)
    res = run_episode(robot, task, ctrl, start, record=True)
    assert res.diverged == "diverged at t=0.128 s"
    assert res.fell and not res.one_leg_stand
    assert res.time_on_ground_s == pytest.approx(6 * 0.032)  # samples 5..10 count as on the ground
    assert np.isfinite(res.cost) and res.cost > 100.0 * 6 * 0.032
    np.testing.assert_array_equal(res.trajectory.theta[5:], np.repeat(res.trajectory.theta[4:5], 6, axis=0))


def test_time_on_one_leg_counts_samples_with_only_the_stance_foot_down(description):
    from lccfw.sim.falls import FallChecker

    _, task, ctrl, _ = _setup(description)
    standing = InitialState(description.standing_base_position, np.array([0, 0, 0, 1.0]), description.standing_q())
    checker = FallChecker(description)
    on_right = run_episode(Integrator(description, contacts={"right_foot"}), task, ctrl, standing, fall_checker=checker)
    assert on_right.one_leg_time_s == pytest.approx(11 * 0.032)
    # the CoM stays between the feet, outside the right sole: unsupported for 0.352 s, under the
    # 0.5 s that makes a fall, but the episode does not end balanced on one leg
    assert not on_right.fell and not on_right.one_leg_stand
    both = run_episode(
        Integrator(description, contacts={"right_foot", "left_foot"}), task, ctrl, standing, fall_checker=checker
    )
    assert both.one_leg_time_s == 0.0 and not both.fell
    hand = run_episode(
        Integrator(description, contacts={"right_foot", "left_hand"}), task, ctrl, standing, fall_checker=checker
    )
    assert hand.one_leg_time_s == 0.0 and hand.fell and hand.time_on_ground_s == pytest.approx(11 * 0.032)


def test_goal_needs_the_stance_foot_alone_the_com_over_it_and_every_joint_within_tolerance(description):
    from lccfw.task.goal import goal_reached

    task = Task(("back_roll",), (0.4,), duration=0.32, control_dt=0.032, goal_tolerance_rad=0.1)
    feet = frozenset({"left_foot", "right_foot"})
    ok = dict(
        fell=False, contacts=frozenset({"right_foot"}), feet=feet, unsupported=False, final_errors=np.array([0.1])
    )
    assert goal_reached(task, **ok)
    assert not goal_reached(task, **{**ok, "fell": True})
    assert not goal_reached(task, **{**ok, "contacts": feet})  # both feet down
    assert not goal_reached(task, **{**ok, "contacts": frozenset({"left_foot"})})  # on the lifted foot
    assert not goal_reached(task, **{**ok, "contacts": frozenset()})  # in the air
    assert not goal_reached(task, **{**ok, "unsupported": True})  # CoM outside the stance sole
    assert not goal_reached(task, **{**ok, "final_errors": np.array([-0.1001])})


def test_an_episode_ended_at_its_fall_charges_the_rest_as_time_on_the_ground(description):
    from dataclasses import replace

    from lccfw.sim.falls import FallChecker

    _, task, ctrl, _ = _setup(description)
    standing = InitialState(description.standing_base_position, np.array([0, 0, 0, 1.0]), description.standing_q())
    checker = FallChecker(description)
    full = run_episode(
        Integrator(description, contacts={"right_foot", "left_hand"}),
        task,
        ctrl,
        standing,
        fall_checker=checker,
        record=True,
    )
    robot = Integrator(description, contacts={"right_foot", "left_hand"})
    ended = run_episode(robot, replace(task, end_on_fall=True), ctrl, standing, fall_checker=checker, record=True)
    assert robot.steps == 0 and ended.ended_at_fall_s == 0.0 and full.ended_at_fall_s is None  # on the ground at t = 0
    assert ended.fell and ended.time_on_ground_s == pytest.approx(11 * 0.032) == full.time_on_ground_s
    # only the simulated sample's error and velocity are charged, then 100 per second on the ground
    assert ended.cost == pytest.approx(1.0 + 100.0 * 11 * 0.032, abs=1e-12)
    np.testing.assert_array_equal(ended.trajectory.theta, np.zeros((11, 1)))  # the pose of the fall, held
    # an episode that does not fall runs to its end and costs the same either way
    both = {"right_foot", "left_foot"}
    a = run_episode(Integrator(description, contacts=both), task, ctrl, standing, fall_checker=checker)
    b = run_episode(
        Integrator(description, contacts=both), replace(task, end_on_fall=True), ctrl, standing, fall_checker=checker
    )
    assert (a.cost, a.fell, b.ended_at_fall_s) == (b.cost, False, None)


class RecordsState(LinearLayer):
    """A coordination layer that reads the robot state: v = u + gain * q[joint] (for the test)."""

    family = "records-state"

    def bind(self, context):
        self.context = context
        self.index = [context.description.joint_names.index(j) for j in context.joints]

    def reset(self):
        self.seen = []

    def observe(self, obs):
        self.seen.append(obs.time)
        self.q = obs.q[self.index]

    def __call__(self, u):
        return super().__call__(u) + 0.5 * self.q


def test_a_state_aware_layer_observes_every_step_right_before_it_is_called(description):
    from lccfw.controllers.base import LayerContext

    robot, task, _, start = _setup(description)
    pid = PIDLayer(1)
    pid.set_params([1.0, 0.0, 0.0])
    layer = RecordsState(1)
    ctrl = Controller([pid, layer])
    assert ctrl.observes and not Controller([PIDLayer(1), LinearLayer(1)]).observes
    ctrl.bind(LayerContext(description, ("left_hip_pitch",)))
    res = run_episode(robot, task, ctrl, start, record=True)
    np.testing.assert_allclose(layer.seen, np.arange(10) * 0.032, atol=1e-12)  # one observation per command
    theta = res.trajectory.theta[:, 0]
    np.testing.assert_allclose(res.trajectory.command[:-1, 0], (1.0 - theta[:-1]) + 0.5 * theta[:-1], atol=1e-15)


class LiftsTheLeftFoot(Integrator):
    """Both feet down until ``after`` steps, then the right foot alone: the standing CoM (on the
    midline) is then outside the right sole, unsupported from that sample on."""

    def __init__(self, description, after):
        super().__init__(description, contacts={"left_foot", "right_foot"})
        self.after = after

    def observe(self):
        obs = super().observe()
        return obs._replace(contacts=frozenset({"right_foot"}) if self.steps >= self.after else obs.contacts)


@pytest.mark.parametrize("after", [3, 34, 35])
def test_a_fall_is_found_wherever_its_unsupported_run_completes(description, after):
    """The support margins are judged in blocks of 16 samples (0.5 s); a run of 16 unsupported
    samples that completes after the last block (samples 48 and 49 of 50) ends the episode there
    as anywhere else, and one that would complete at the last sample (50) has nothing left to end."""
    from dataclasses import replace

    from lccfw.sim.falls import FallChecker

    _, task, ctrl, _ = _setup(description)
    task = replace(task, duration=1.6, end_on_fall=True)  # 50 control steps
    standing = InitialState(description.standing_base_position, np.array([0, 0, 0, 1.0]), description.standing_q())
    result = run_episode(
        LiftsTheLeftFoot(description, after), task, ctrl, standing, fall_checker=FallChecker(description), record=True
    )
    fallen_at = after + 15  # the 16th unsupported sample
    assert result.fell and result.longest_unsupported_s >= 0.5
    if fallen_at < 50:
        assert result.ended_at_fall_s == pytest.approx(fallen_at * 0.032)
        assert result.time_on_ground_s == pytest.approx((50 - fallen_at) * 0.032)
        assert (
            result.trajectory.on_ground[fallen_at + 1 :].all()
            and not result.trajectory.on_ground[: fallen_at + 1].any()
        )
    else:
        assert result.ended_at_fall_s is None and result.time_on_ground_s == 0.0


def test_the_final_support_margin_is_the_last_samples_and_reads_as_json(description):
    from lccfw.analysis.run_dir import episode_summary
    from lccfw.sim.falls import FallChecker

    _, task, ctrl, fixed = _setup(description)
    standing = InitialState(description.standing_base_position, np.array([0, 0, 0, 1.0]), description.standing_q())
    checker = FallChecker(description)
    both = run_episode(
        Integrator(description, contacts={"right_foot", "left_foot"}),
        task,
        ctrl,
        standing,
        fall_checker=checker,
        record=True,
    )
    margin = both.trajectory.support_margin[-1]
    assert both.final_support_margin_m == margin > 0.0  # standing on both soles: the CoM well inside
    assert episode_summary(both, task.joints)["final_support_margin_m"] == margin
    # no foot down: -inf, written as null; a fixed base is not judged: NaN, null too
    air = run_episode(Integrator(description), task, ctrl, standing, fall_checker=checker)
    held = run_episode(Integrator(description), task, ctrl, fixed)
    assert air.final_support_margin_m == -np.inf and np.isnan(held.final_support_margin_m)
    assert (
        episode_summary(air, task.joints)["final_support_margin_m"]
        is None
        is episode_summary(held, task.joints)["final_support_margin_m"]
    )


class OneLeg(Integrator):
    """The Integrator standing on its right foot; ``down_at``: the lifted foot touches the floor
    from that step on; ``drift``: the task joints also move this fast [rad/s] from ``drift_at`` on."""

    def __init__(self, description, *, down_at=None, drift=None, drift_at=0):
        super().__init__(description, contacts={"right_foot"})
        self.down_at, self.drift, self.drift_at = down_at, drift, drift_at

    def step(self):
        super().step()
        if self.drift is not None and self.steps > self.drift_at:
            self.q[self.idx] += np.asarray(self.drift) * self.control_dt
        if self.down_at is not None and self.steps >= self.down_at:
            self.contacts = frozenset({"right_foot", "left_foot"})


def _goal_task(**hold):
    options = dict(hold_s=1.28, goal_margin_m=0.001, rest_joint_speed_rad_s=0.05, rest_com_speed_m_s=0.005)
    return Task(
        ("back_roll", "left_hip_pitch", "left_knee_pitch"),
        (0.4, 1.5, 1.5),
        duration=0.64,
        control_dt=0.032,
        **{**options, **hold},
    )


def _at_goal(description, offset=(0.0, 0.0, 0.0)):
    """Standing on the right foot in the goal posture (the left leg lifted), the task joints
    ``offset`` from their set points; a PID (kp 4 per step) on each task joint, W = I."""
    q = description.standing_q()
    for name, value, off in zip(("back_roll", "left_hip_pitch", "left_knee_pitch"), (0.4, 1.5, 1.5), offset):
        q[description.joint_names.index(name)] = value + off
    pid = PIDLayer(3)
    pid.set_params([4.0, 0.0, 0.0] * 3)
    return InitialState(description.standing_base_position, np.array([0, 0, 0, 1.0]), q), Controller(
        [pid, LinearLayer(3)]
    )


def test_a_goal_at_rest_counts_once_the_same_controller_holds_it_past_the_end(description):
    from lccfw.sim.falls import FallChecker

    checker = FallChecker(description)
    start, ctrl = _at_goal(description)
    robot = OneLeg(description)
    held = run_episode(robot, _goal_task(), ctrl, start, fall_checker=checker)
    assert robot.steps == 20 + 40  # the re-simulation from the start to T + hold_s (40 control steps)
    assert held.goal_at_end and held.at_rest and held.goal_reached
    assert held.hold.held and held.hold.held_s == pytest.approx(40 * 0.032) and held.hold.ended_by is None
    assert held.hold.min_margin_m == pytest.approx(held.final_support_margin_m) and held.final_support_margin_m > 0.002
    # the hold never enters the cost, and hold_s = 0 judges the goal at T alone
    alone = run_episode(OneLeg(description), _goal_task(hold_s=0.0), ctrl, start, fall_checker=checker)
    assert alone.goal_reached and alone.hold is None and alone.cost == held.cost


@pytest.mark.parametrize(
    ("robot", "hold", "ended_by", "held_s"),
    [
        ({"down_at": 20 + 25}, {}, "foot down", 25 * 0.032),  # the lifted foot touches the floor 0.8 s past T
        ({"drift": [0.0, 0.0, 0.6], "drift_at": 20}, {}, "joint out of tolerance", None),  # the knee gives way past T
        ({}, {"goal_margin_m": 0.004}, "margin", 0.0),  # the CoM nearer the sole's edge than asked, from T on
        # a hold of 1 s is 32 whole control steps (1.024 s): its last sample is judged too
        ({"down_at": 20 + 32}, {"hold_s": 1.0}, "foot down", 32 * 0.032),
    ],
)
def test_a_goal_at_t_that_does_not_hold_is_no_goal_and_says_why_and_when(description, robot, hold, ended_by, held_s):
    from lccfw.sim.falls import FallChecker

    start, ctrl = _at_goal(description)
    result = run_episode(
        OneLeg(description, **robot), _goal_task(**hold), ctrl, start, fall_checker=FallChecker(description)
    )
    assert result.goal_at_end and result.at_rest and not result.goal_reached
    assert not result.hold.held and result.hold.ended_by == ended_by
    if held_s is not None:
        assert result.hold.held_s == pytest.approx(held_s)
    else:  # the knee settles 0.15 rad off its set point (the drift against the PID's kp 4): out past 0.1 rad
        assert 0.0 < result.hold.held_s < 1.28 and result.hold.max_error_rad <= 0.1


def test_a_goal_passed_through_at_t_is_not_at_rest_and_is_not_held(description):
    from lccfw.sim.falls import FallChecker

    # the knee starts 0.5 rad short: at T it is 0.03 rad off, inside the tolerance, but still closing at 0.13 rad/s
    start, ctrl = _at_goal(description, offset=(0.0, 0.0, -0.5))
    robot = OneLeg(description)
    result = run_episode(robot, _goal_task(), ctrl, start, fall_checker=FallChecker(description))
    assert result.goal_at_end and not result.at_rest and not result.goal_reached and result.hold is None
    assert result.final_joint_speed_rad_s > 0.05 and robot.steps == 20  # nothing simulated past T
