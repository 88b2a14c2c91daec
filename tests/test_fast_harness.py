"""The fast paths of the episode harness give bit for bit what the plain per-step code gives.

The plain code is kept as the reference: the per-sample fall check as it was before it was
batched (``convex_hull`` and ``signed_distance_to_polygon`` at every sample) and, on MuJoCo, the floor distance of every robot geom
asked of ``mj_geomDistance`` at every step (before the bounding-sphere pre-test). Episodes are
compared through a digest of everything their results hold, trajectories included.
"""

import numpy as np
import pytest
from helpers import episode_digest

from lccfw.core.config_load import load_config
from lccfw.core.records import EpisodeSpec
from lccfw.learning.evaluator import Evaluator
from lccfw.learning.experiment import Experiment
from lccfw.sim.robot import Observation
from lccfw.sim.support import convex_hull, signed_distance_to_polygon, support_margin, support_margins


class PerStepFallCheck:
    """The reference: the fall check of every sample as FallChecker computed it before issue 12
    (Pinocchio CoM, support polygon by convex_hull, signed_distance_to_polygon)."""

    def __init__(self, checker, n_samples):
        self.checker = checker
        self.statuses = []
        self.surely_supported = np.zeros(n_samples, dtype=bool)  # never claims a sample is supported
        self.surely_outside = np.zeros(n_samples, dtype=bool)  # nor unsupported: every margin is computed

    @property
    def count(self):
        return len(self.statuses)

    def add(self, obs):
        checker = self.checker
        com = checker.com_model.com(obs.base_position, obs.base_quat_xyzw, obs.q)
        on_ground = bool(obs.contacts - checker.feet) or com[2] < checker.min_com_height
        polygon = checker.com_model.support_polygon(sorted(checker.feet & obs.contacts))
        self.statuses.append(signed_distance_to_polygon(com[:2], polygon))
        return com, on_ground

    def add_block(self, positions, quats, qs, contacts, quat_norms=None):
        """add() sample by sample (the block of a compiled loop's samples; the norms computed again)."""
        out = [
            self.add(Observation(0.0, q, None, p, np.ascontiguousarray(x), c))
            for p, x, q, c in zip(positions, quats, qs, contacts)
        ]
        return np.array([com for com, _ in out]).reshape(-1, 3), np.array([down for _, down in out], dtype=bool)

    def margins(self, start=0):
        return np.array(self.statuses[start:])

    def margins_at(self, samples):
        return np.array(self.statuses)[samples]


def every_geom_contacts(robot):
    """MuJoCo's contacts the plain way: every robot geom's distance to the floor."""
    import mujoco

    from lccfw.backends._mujoco_constants import CONTACT_DISTANCE

    m, d, w = robot.model, robot.data, robot._w
    fromto = np.zeros(6)
    return frozenset(
        w.geom_link[g]
        for g in w.robot_geoms
        if mujoco.mj_geomDistance(m, d, g, w.floor, CONTACT_DISTANCE, fromto) < CONTACT_DISTANCE
    )


def episodes(exp):
    joints = exp.task.joints
    n = len(joints)
    rng = np.random.default_rng(12)
    coordination = [
        EpisodeSpec("stage2", joints, fixed_base=False, pid_gains=(1.0, 0.0, 0.0) * n, coordination=True)
    ] * 3
    xs = [np.eye(n).ravel() + rng.normal(0.0, 0.3 * k, n * n) for k in range(3)]  # falls forward, sideways, ...
    return [
        *zip(coordination, xs),
        (
            EpisodeSpec("stage2", joints, fixed_base=False, pid_gains=(0.2, 0.0, 0.0) * n, coordination=True),
            np.zeros(n * n),
        ),  # stands
        (EpisodeSpec("stage1", (joints[0],), fixed_base=False), np.array([2.0, 0.1, 0.0])),
        (EpisodeSpec("stage1", ("left_hip_pitch",), fixed_base=True), np.array([1.0, 0.0, 0.0])),
    ]


@pytest.mark.parametrize("end_on_fall", [False, True])
@pytest.mark.parametrize("backend,duration", [("mujoco", 4.0), ("pybullet", 1.5)])
def test_batched_fall_check_gives_the_per_step_fall_checks_episodes_bit_for_bit(backend, duration, end_on_fall):
    exp = Experiment(
        load_config(
            None,
            [f"task.duration={duration}", f"task.end_on_fall={str(end_on_fall).lower()}"],
            cli={"backend.name": backend},
        )
    )
    ev = Evaluator(exp)
    try:
        fast = [ev(spec, x, record=record) for spec, x in episodes(exp) for record in (True, False)]
        ev.fall_checker.episode = lambda n: PerStepFallCheck(ev.fall_checker, n)
        plain = [ev(spec, x, record=record) for spec, x in episodes(exp) for record in (True, False)]
    finally:
        ev.close()
    assert any(r.fell for r in fast) and not all(r.fell for r in fast)
    assert any(
        r.trajectory is not None and r.trajectory.unsupported.any() and not r.trajectory.on_ground.all() for r in fast
    )
    assert [episode_digest(r) for r in fast] == [episode_digest(r) for r in plain]


def test_mujoco_contacts_from_near_geoms_are_the_contacts_of_every_geom():
    exp = Experiment(load_config(None, ["task.duration=4.0", "task.end_on_fall=false"], cli={"backend.name": "mujoco"}))
    ev = Evaluator(exp)
    robot = ev.robot
    try:
        fast = [ev(spec, x, record=True) for spec, x in episodes(exp)]
        robot._contacts = lambda: every_geom_contacts(robot)
        plain = [ev(spec, x, record=True) for spec, x in episodes(exp)]
    finally:
        ev.close()
    assert max(len(r.trajectory.contact_links) for r in fast) > 4  # falls put more than the feet down
    assert [episode_digest(r) for r in fast] == [episode_digest(r) for r in plain]


@pytest.mark.parametrize("backend", ["mujoco", "pybullet"])
def test_an_episode_ended_at_its_fall_stops_at_the_first_fallen_sample_of_the_whole_episode(backend):
    # the support margins of an episode that ends at its fall are judged in blocks: the sample it
    # stops at must be the one a whole simulation first falls at (on the ground, or 16 samples of
    # 32 ms in a row outside the support polygon), and everything up to it the same
    whole = Experiment(
        load_config(None, ["task.duration=4.0", "task.end_on_fall=false"], cli={"backend.name": backend})
    )
    ended = Experiment(load_config(None, ["task.duration=4.0", "task.end_on_fall=true"], cli={"backend.name": backend}))
    a, b = Evaluator(whole), Evaluator(ended)
    try:
        for spec, x in episodes(whole):
            full, cut = a(spec, x, record=True), b(spec, x, record=True)
            tr = full.trajectory
            run, first = 0, None
            for t in range(len(tr.time)):
                run = run + 1 if tr.unsupported[t] else 0
                if not spec.fixed_base and (tr.on_ground[t] or run >= 16):
                    first = t
                    break
            assert full.fell == cut.fell and full.ended_at_fall_s is None
            if first is None:
                assert cut.ended_at_fall_s is None and episode_digest(cut) == episode_digest(full)
                continue
            assert cut.ended_at_fall_s == pytest.approx(first * 0.032, abs=1e-12)
            k = first + 1
            np.testing.assert_array_equal(cut.trajectory.q[:k], tr.q[:k])
            np.testing.assert_array_equal(cut.trajectory.support_margin[:k], tr.support_margin[:k])
            np.testing.assert_array_equal(cut.trajectory.q[k:], np.repeat(tr.q[first:k], len(tr.time) - k, axis=0))
            assert cut.time_on_ground_s == pytest.approx(
                (len(tr.time) - first - (0 if tr.on_ground[first] else 1)) * 0.032, abs=1e-9
            )
    finally:
        a.close()
        b.close()


def test_a_sample_called_surely_supported_is_inside_the_exact_support_polygon():
    from lccfw.sim.support import _surely_inside

    rng = np.random.default_rng(5)
    local = np.array([[sx, sy] for sx in (-1, 1) for sy in (-1, 1)])
    sure = exact_inside = 0
    for _ in range(3000):
        feet = []
        corners = []
        for k in range(rng.integers(1, 3)):
            yaw, tilt = rng.uniform(-np.pi, np.pi), rng.uniform(0.0, 1.4)  # up to 80 degrees
            hx, hy = rng.uniform(0.02, 0.06, size=2)
            c = np.array([0.0, 0.09 * k]) + rng.normal(0.0, 0.01, 2)
            a = hx * np.array([np.cos(yaw), np.sin(yaw)])
            b = hy * np.cos(tilt) * np.array([-np.sin(yaw), np.cos(yaw)])  # a tilt about the sole's x axis
            det = a[0] * b[1] - a[1] * b[0]
            if det * det > 0.25 * (hx * hy) ** 2:
                feet.append((*c, *a, *b, det))
            corners.append(c + local[:, :1] * a + local[:, 1:] * b)
        points = np.concatenate(corners)
        # CoM projections near the soles, and some within a nanometre of an edge or a corner
        com = rng.normal(points.mean(axis=0), 0.04, size=(40, 2))
        edge = rng.integers(0, len(points), 10)
        com[:10] = points[edge] + rng.normal(0.0, 1e-9, (10, 2))
        margins = support_margins(np.repeat(points[None], len(com), axis=0), com)
        for c, m in zip(com, margins):
            if feet and _surely_inside(c.tolist(), feet):
                sure += 1
                assert m > 1e-9, (c, points, m)
            exact_inside += m >= 0
    assert sure > 0.5 * exact_inside  # the quick test decides most supported samples


@pytest.mark.parametrize("backend,duration", [("mujoco", 4.0), ("pybullet", 1.5)])
def test_real_episodes_call_most_supported_samples_surely_supported_and_never_an_unsupported_one(backend, duration):
    exp = Experiment(
        load_config(None, [f"task.duration={duration}", "task.end_on_fall=false"], cli={"backend.name": backend})
    )
    ev = Evaluator(exp)
    checks = []
    episode = ev.fall_checker.episode
    ev.fall_checker.episode = lambda n: checks.append(episode(n)) or checks[-1]
    try:
        results = [ev(spec, x, record=True) for spec, x in episodes(exp) if not spec.fixed_base]
    finally:
        ev.close()
    supported = sure = unsupported = outside = 0
    for r, falls in zip(results, checks):
        tr = r.trajectory
        flags = falls.surely_supported[: len(tr.time)]
        out = falls.surely_outside[: len(tr.time)]
        assert (
            np.all(tr.support_margin[flags] > 0.0) and np.all(tr.support_margin[out] < 0.0) and not (flags & out).any()
        )
        supported += int((tr.support_margin >= 0.0).sum())
        sure += int(flags.sum())
        unsupported += int(((tr.support_margin < 0.0) & tr.contacts.any(axis=1)).sum())  # a foot or more down
        outside += int(out.sum())
    assert sure > 0.8 * supported
    assert outside > 0.5 * unsupported  # the quick test decides most unsupported samples too


def random_states(description, checker, rng, n, *, spread):
    """n random (base position, quaternion, q, contacts): joints near and far from standing, the
    base tilted a little or turned anywhere, no foot, one or both down, the base within about
    ``spread`` m of the origin (the CoM near the soles or far from them)."""
    q0, feet = description.standing_q(), sorted(checker.feet)
    states = []
    for _ in range(n):
        q = q0 + rng.normal(0.0, rng.choice([0.05, 0.5, 1.5]), q0.size)
        quat = rng.normal(0.0, 1.0, 4) if rng.random() < 0.3 else np.r_[rng.normal(0.0, 0.15, 3), 1.0]
        contacts = frozenset([[], feet[:1], feet[1:], feet][rng.integers(0, 4)])
        states.append((rng.normal(0.0, spread, 3), quat, q, contacts))
    return states


@pytest.mark.parametrize("robot", ["humanoid25", "mini13"])
def test_random_states_called_surely_supported_by_the_fall_check_have_positive_exact_margins(robot):
    # through EpisodeFallCheck.add itself: its sole projections from Pinocchio's placements,
    # tilted and turned feet, CoMs near and far from the soles
    from lccfw.core.description import load_description
    from lccfw.sim.falls import FallChecker

    description = load_description(robot)
    checker = FallChecker(description)
    n = 20000
    falls = checker.episode(n)
    for position, quat, q, contacts in random_states(description, checker, np.random.default_rng(7), n, spread=3.0):
        falls.add(Observation(0.0, q, np.zeros_like(q), position, quat, contacts))
    margins, sure, outside = falls.margins(), falls.surely_supported[:n], falls.surely_outside[:n]
    assert np.all(margins[sure] > 0.0) and np.all(margins[outside] < 0.0)
    assert sure.sum() > 0.3 * (margins >= 0.0).sum()
    assert outside.sum() > 0.3 * ((margins < 0.0) & np.isfinite(margins)).sum()


def test_the_two_soles_of_a_row_are_its_first_and_second_flagged_in_foot_order_with_any_number_of_feet():
    from lccfw.sim.falls import EpisodeFallCheck

    rng = np.random.default_rng(2)
    for n_feet in (2, 3, 4):
        flags = np.zeros((50, n_feet), dtype=bool)
        for row in flags:
            row[rng.choice(n_feet, 2, replace=False)] = True
        soles = [(np.arange(50) * 10.0 + j, np.full(50, -j)) for j in range(n_feet)]  # per foot: (row id + foot, -foot)
        rows = np.arange(0, 50, 3)
        a, b = EpisodeFallCheck._two(soles, flags, rows)
        feet = [np.flatnonzero(flags[r]) for r in rows]
        assert (a[1] == [-f[0] for f in feet]).all() and (b[1] == [-f[1] for f in feet]).all()
        assert (a[0] == rows * 10.0 + [f[0] for f in feet]).all()


@pytest.mark.parametrize("robot", ["humanoid25", "mini13"])
def test_a_block_of_samples_is_added_as_sample_by_sample_bit_for_bit(robot):
    # EpisodeFallCheck.add_block (the compiled loop's samples) against add, on random states:
    # tilted and turned feet, one, two or no feet down, CoMs near and far from the soles
    from lccfw.core.description import load_description
    from lccfw.sim.falls import FallChecker

    rng = np.random.default_rng(8)
    description = load_description(robot)
    checker = FallChecker(description)
    n = 3000
    states = random_states(description, checker, rng, n, spread=0.3)
    for k, bad in enumerate([np.inf, -np.inf, np.nan] * 4):  # states no check would let through: never surely outside
        states[k * 97][0][k % 3] = bad
    one, block = checker.episode(n), checker.episode(n)
    added = [one.add(Observation(0.0, q, np.zeros_like(q), p, x, c)) for p, x, q, c in states]
    start = 0
    while start < n:
        end = min(n, start + int(rng.integers(1, 200)))
        part = states[start:end]
        positions, quats, qs = (np.array([s[i] for s in part]) for i in range(3))
        quats = np.asfortranarray(quats)  # strided rows, as numpy's a[:, index] can give them
        coms, down = block.add_block(positions, quats, qs, [s[3] for s in part])
        assert coms.tobytes() == np.array([c for c, _ in added[start:end]]).tobytes()
        assert down.tolist() == [d for _, d in added[start:end]]
        start = end
    for name in ("surely_supported", "surely_outside", "_touching", "_rotation", "_translation", "_com_xy"):
        assert getattr(block, name).tobytes() == getattr(one, name).tobytes(), name
    assert block.count == one.count == n and one.surely_supported.any() and one.surely_outside.any()
    assert not one.surely_outside[::97][:12].any()


@pytest.mark.parametrize("record", [False, True])
@pytest.mark.parametrize("end_on_fall", [False, True])
def test_an_episode_whose_com_goes_below_the_floor_keeps_the_per_step_fall_checks_numbers(
    description, end_on_fall, record
):
    # simulated to the end, the episode stops at the sample before the one below the floor: its
    # final margin is that sample's, computed although the sample was surely supported
    from test_episode import Integrator

    from lccfw.controllers.base import Controller
    from lccfw.controllers.linear import LinearLayer
    from lccfw.controllers.pid import PIDLayer
    from lccfw.sim.falls import FallChecker
    from lccfw.sim.robot import InitialState
    from lccfw.task.definition import Task
    from lccfw.task.episode import run_episode

    class Sinking(Integrator):
        def step(self):
            super().step()
            if self.steps >= 4:
                self.base[2] -= 0.2  # the base sinks through the floor, both feet reported down

    results = []
    for reference in (False, True):
        task = Task(
            ("left_hip_pitch",),
            (1.0,),
            duration=0.64,
            control_dt=0.032,
            fall_penalty_per_s=100.0,
            end_on_fall=end_on_fall,
        )
        pid = PIDLayer(1)
        pid.set_params([1.0, 0.0, 0.0])
        start = InitialState(description.standing_base_position, np.array([0, 0, 0, 1.0]), description.standing_q())
        checker = FallChecker(description)
        if reference:
            checker.episode = lambda n, c=checker: PerStepFallCheck(c, n)
        robot = Sinking(description, contacts={"left_foot", "right_foot"})
        results.append(
            run_episode(robot, task, Controller([pid, LinearLayer(1)]), start, fall_checker=checker, record=record)
        )
    fast, plain = results
    if end_on_fall:  # the CoM drops below its fall height first: the episode ends at that fall
        assert fast.diverged is None and fast.ended_at_fall_s is not None
    else:
        assert "below the floor" in fast.diverged
    assert np.isfinite(fast.final_support_margin_m)
    assert episode_digest(fast) == episode_digest(plain)


def test_support_margins_and_support_margin_equal_the_hull_and_distance_functions_bit_for_bit():
    rng = np.random.default_rng(3)
    cases = []
    for k in (1, 2, 3, 4, 8):
        points = rng.normal(0.0, 0.05, size=(300, k, 2))
        points[:40] = np.round(points[:40], 2)  # repeated points
        points[40:80, :, 1] = 0.01  # collinear: a segment
        points[80:90] = points[80:90, :1]  # one point repeated
        if k == 8:
            points[90:150, 4:] = points[90:150, :4] + [0.0, 0.16]  # two soles side by side
        com = rng.normal(0.0, 0.05, size=(300, 2))
        com[150:160] = points[150:160, 0]  # on a vertex
        com[160:170] = 0.5 * (points[160:170, 0] + points[160:170, -1])  # on an edge or a diagonal
        com[170:180] *= 1e4  # far outside
        com[180, 0], com[181, 1], com[182] = np.nan, np.inf, -np.inf  # non-finite
        cases.append((points, com))
    for points, com in cases:
        with np.errstate(invalid="ignore"):  # the non-finite centres' inf - inf
            fast = support_margins(points, com)
            one = np.array([support_margin(c, p) for p, c in zip(points, com)])
            plain = np.array([signed_distance_to_polygon(c, convex_hull(p)) for p, c in zip(points, com)])
        assert fast.tobytes() == plain.tobytes()
        assert one.tobytes() == plain.tobytes()
    assert (fast > 0).any() and (fast < 0).any()


def test_the_per_sample_fall_checker_gives_the_reference_status_on_real_episodes():
    exp = Experiment(load_config(None, ["task.duration=4.0"], cli={"backend.name": "mujoco"}))
    ev = Evaluator(exp)
    try:
        results = [ev(spec, x, record=True) for spec, x in episodes(exp) if not spec.fixed_base]
    finally:
        ev.close()
    checker = ev.fall_checker
    reference = PerStepFallCheck(checker, 0)
    checked = 0
    for r in results:
        tr = r.trajectory
        for t in range(len(tr.time)):
            contacts = frozenset(name for name, c in zip(tr.contact_links, tr.contacts[t]) if c)
            obs = Observation(
                tr.time[t], tr.q[t], np.zeros_like(tr.q[t]), tr.base_position[t], tr.base_quat_xyzw[t], contacts
            )
            status = checker(obs)
            com, on_ground = reference.add(obs)
            assert (status.com.tobytes(), status.on_ground) == (com.tobytes(), on_ground)
            assert np.float64(status.support_margin).tobytes() == np.float64(reference.statuses[-1]).tobytes()
            assert status.support_margin == tr.support_margin[t] or (
                np.isinf(status.support_margin) and np.isinf(tr.support_margin[t])
            )
            checked += 1
    assert checked > 300


@pytest.mark.parametrize("contacts", [{"right_foot"}, {"right_foot", "left_foot"}])
def test_a_diverged_episode_keeps_the_per_step_fall_checks_numbers(description, contacts):
    from test_episode import Integrator, _setup

    from lccfw.sim.falls import FallChecker
    from lccfw.sim.robot import InitialState
    from lccfw.task.episode import run_episode

    _, task, ctrl, _ = _setup(description)
    standing = InitialState(description.standing_base_position, np.array([0, 0, 0, 1.0]), description.standing_q())
    checker = FallChecker(description)
    fast = run_episode(
        Integrator(description, fail_after=4, contacts=contacts),
        task,
        ctrl,
        standing,
        fall_checker=checker,
        record=True,
    )
    checker.episode = lambda n: PerStepFallCheck(checker, n)
    plain = run_episode(
        Integrator(description, fail_after=4, contacts=contacts),
        task,
        ctrl,
        standing,
        fall_checker=checker,
        record=True,
    )
    assert fast.diverged == "diverged at t=0.128 s"
    assert np.isfinite(fast.trajectory.support_margin).all() and fast.trajectory.unsupported[5:].all()
    assert episode_digest(fast) == episode_digest(plain)


# -- the per-step fast paths (issue 12, second part) -------------------------------------------------
# Each is compared with the plain code it replaced, kept here as the reference.


def reference_checked_command(self, v, velocity_limits):
    """Robot.checked_command before its fast path."""
    from lccfw.core.exceptions import SimulationError

    v = np.asarray(v, dtype=float)
    if v.shape != velocity_limits.shape:
        raise SimulationError(f"apply() needs {velocity_limits.size} velocities, got shape {v.shape}")
    if not np.all(np.isfinite(v)):
        raise SimulationError(f"non-finite velocity command {v.tolist()}")
    return np.clip(v, -velocity_limits, velocity_limits)


def reference_pid_reset(self):
    self.ref_prev, self.ref_sum, self.ref_first = np.zeros(self.n), np.zeros(self.n), True


def reference_pid_call(self, e):
    """PIDLayer.__call__ before it computed in Python floats: the array formula."""
    e = self.check_input(e)
    if self.ref_first:
        self.ref_prev[:] = e
        self.ref_first = False
    self.ref_sum += e
    g = self.params.reshape(self.n, 3)
    u = g[:, 0] * e + g[:, 1] * (e - self.ref_prev) + g[:, 2] * self.ref_sum
    self.ref_prev[:] = e
    return u


def reference_mujoco_step(self):
    """MuJoCoRobot.step before its fast path (np.clip, index arrays, the counters read twice)."""
    import math

    import mujoco

    from lccfw.backends._mujoco_constants import _DIVERGENCE_INDEX
    from lccfw.core.exceptions import SimulationError

    m, d = self.model, self.data
    q = d.qpos[self._vel_qadr]
    r = d.act[self._vel_actadr]
    d.act[self._vel_actadr] = np.clip(r, q - self._windup, q + self._windup)
    before = self._w.warnings[_DIVERGENCE_INDEX].tolist()
    mujoco.mj_step(m, d, nstep=self.substeps)
    self._time += self.control_dt
    if self._w.warnings[_DIVERGENCE_INDEX].tolist() != before or not math.isfinite(
        self._w.qpos.sum() + self._w.qvel.sum()
    ):
        raise SimulationError("diverged")
    mujoco.mj_kinematics(m, d)


def reference_mujoco_observe(self):
    """MuJoCoRobot.observe before its fast path (index arrays; contacts pre-tested as z - r < near)."""
    import mujoco

    from lccfw.backends._mujoco_constants import _XYZW, CONTACT_DISTANCE

    w, m, d = self._w, self.model, self.data
    q, dq = w.qpos[w.qadr], w.qvel[w.vadr]
    if self._fixed:
        pos, xyzw = m.body_pos[w.base_body].copy(), m.body_quat[w.base_body][_XYZW]
    else:
        pos, xyzw = w.qpos[0:3].copy(), w.qpos[_XYZW + 3]
    near = np.flatnonzero(w.geom_z - w.rbound < w.near_floor).tolist()
    contacts = frozenset(
        w.geom_link[g]
        for g in near
        if mujoco.mj_geomDistance(m, d, g, w.floor, CONTACT_DISTANCE, w.fromto) < CONTACT_DISTANCE
    )
    return Observation(self._time, q, dq, pos, xyzw, contacts)


def plain_harness(monkeypatch, backend):
    """Every per-step fast path replaced by the plain code it stands for."""
    import lccfw.task.episode
    from lccfw.controllers.pid import PIDLayer
    from lccfw.sim.robot import Robot, _check_state

    monkeypatch.setattr(lccfw.task.episode, "check_state", _check_state)
    monkeypatch.setattr(Robot, "checked_command", reference_checked_command)
    monkeypatch.setattr(PIDLayer, "reset", reference_pid_reset)
    monkeypatch.setattr(PIDLayer, "__call__", reference_pid_call)
    if backend == "mujoco":
        from lccfw.backends.mujoco_ import MuJoCoRobot

        monkeypatch.setattr(MuJoCoRobot, "step", reference_mujoco_step)
        monkeypatch.setattr(MuJoCoRobot, "observe", reference_mujoco_observe)


@pytest.mark.parametrize("layer2", ["linear", "mlp"])
@pytest.mark.parametrize("backend,duration", [("mujoco", 4.0), ("pybullet", 0.8)])
def test_the_per_step_fast_paths_give_the_plain_codes_episodes_bit_for_bit(monkeypatch, backend, duration, layer2):
    exp = Experiment(
        load_config(
            None,
            [f"task.duration={duration}", "task.end_on_fall=false", f"controller.layer2={layer2}"],
            cli={"backend.name": backend},
        )
    )
    cases = [(spec, x) for spec, x in episodes(exp) if layer2 == "linear" or not spec.coordination]
    if layer2 == "mlp":  # the mlp's own parameters, perturbed: its tanh units act
        spec = episodes(exp)[0][0]
        size = exp.build_controller(spec, exp.initial_layer2_params()).params.size - 3 * len(spec.joints)
        cases.append((spec, np.random.default_rng(1).normal(0.0, 0.2, size)))
    ev = Evaluator(exp)
    try:
        fast = [ev(spec, x, record=True) for spec, x in cases]
        with monkeypatch.context() as patch:
            plain_harness(patch, backend)
            plain = [ev(spec, x, record=True) for spec, x in cases]
    finally:
        ev.close()
    assert any(r.fell for r in fast) or backend == "pybullet"  # (0.8 s is too short to fall)
    assert sum(r.trajectory.command.any() for r in fast) >= len(fast) - 1  # (W = 0: commands 0)
    assert [episode_digest(r) for r in fast] == [episode_digest(r) for r in plain]


def test_the_pid_layer_in_floats_gives_the_array_formula_bit_for_bit():
    from lccfw.controllers.pid import PIDLayer

    rng = np.random.default_rng(5)
    for n in (1, 3, 7):
        fast, plain = PIDLayer(n), PIDLayer(n)
        for _episode in range(3):
            gains = rng.normal(0.0, 2.0, 3 * n) * rng.choice([0.0, 1.0, 1e-8, 1e8], 3 * n)
            fast.set_params(gains)
            plain.set_params(gains)
            fast.reset()
            reference_pid_reset(plain)
            for _t in range(60):
                e = rng.normal(0.0, 10.0 ** rng.integers(-12, 3), n)
                e[rng.random(n) < 0.1] = 0.0
                u, ref = fast(e), reference_pid_call(plain, e)
                assert u.dtype == ref.dtype and u.shape == ref.shape and u.tobytes() == ref.tobytes()
    assert PIDLayer(2)([0.1, -0.2]).tolist() == [0.05, -0.1]  # lists are inputs too


def test_a_samples_cost_in_floats_is_the_array_formulas_sum_bit_for_bit():
    from dataclasses import dataclass

    from lccfw.task.definition import Task

    @dataclass(frozen=True)
    class Doubled(Task):  # a task with costs of its own: sample_cost must use them
        def joint_costs(self, theta, dtheta):
            return 2.0 * super().joint_costs(theta, dtheta)

    rng = np.random.default_rng(8)
    for n in (1, 3, 7, 8, 11):
        for cls, ew, vw in ((Task, 1.0, 1.0), (Task, 0.37, 2.5), (Task, 1, 0), (Doubled, 1.0, 0.5)):
            task = cls(
                tuple(f"j{i}" for i in range(n)),
                tuple(rng.normal(size=n).tolist()),
                1.0,
                0.032,
                error_weight=ew,
                velocity_weight=vw,
            )
            for _ in range(200):
                theta, dtheta = (rng.normal(size=n) * 10.0 ** rng.integers(-8, 4) for _ in range(2))
                theta[rng.random(n) < 0.1] = -0.0
                fast, plain = (
                    task.sample_cost(theta, dtheta),
                    float(task.joint_costs(theta[None, :], dtheta[None, :]).sum()),
                )
                assert np.float64(fast).tobytes() == np.float64(plain).tobytes()


def outcome(fn, *args):
    """What a call gives: its result's bytes, or its error's type and message."""
    try:
        result = fn(*args)
    except Exception as exc:  # noqa: BLE001 - the reference's error is part of what is compared
        return (type(exc).__name__, str(exc))
    return (
        None if result is None else (np.asarray(result).dtype, np.asarray(result).shape, np.asarray(result).tobytes())
    )


def test_checked_command_gives_the_plain_checks_result_or_error_for_every_input(description):
    from lccfw.sim.robot import Robot

    class Stub(Robot):
        reset = apply = step = observe = close = lambda self, *a, **k: None

    robot = Stub(description, physics_dt=0.004, control_dt=0.032)
    limits = np.array([6.0, 0.5, 3.0])
    nan, inf, big = float("nan"), float("inf"), 1e308
    inputs = [
        np.array([0.1, -0.7, 3.0]),
        np.array([7.0, 0.5, -3.0]),
        np.array([-0.0, 0.0, -6.1]),
        np.array([big, big, -big]),
        np.array([nan, 0.0, 0.0]),
        np.array([inf, -inf, 0.0]),
        np.array([0.0, inf, 0.0]),
        np.zeros(2),
        np.zeros((3, 1)),
        np.array([1, 2, -9]),
        np.array([0.2, 0.4, 9.0], dtype=np.float32),
        [0.1, 7.0, -1.0],
        (1.0, 2.0, 3.0),
        0.5,
        np.array([1.0, 2.0, 3.0, 4.0])[::2].copy(),
        np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])[::2],
    ]
    for v in inputs:
        assert outcome(robot.checked_command, v, limits) == outcome(reference_checked_command, robot, v, limits), v


def test_check_state_gives_the_plain_checks_verdict_and_message_for_every_state():
    from lccfw.sim.robot import DIVERGENCE_BOX_XY, DIVERGENCE_BOX_Z, _check_state, check_state

    rng = np.random.default_rng(8)
    max_speed = np.array([120.0, 40.0, 200.0, 60.0])
    nan, inf = float("nan"), float("inf")
    states = []
    for _ in range(200):
        q, dq, pos = rng.normal(0, 1, 4), rng.normal(0, 30, 4), rng.normal(0, 1, 3)
        states.append((q, dq, pos))
    for bad in (nan, inf, -inf, 1e308):
        for k in range(3):
            q, dq, pos = (a.copy() for a in states[k])
            (q, dq, pos)[k][1] = bad
            states.append((q, dq, pos))
    base = states[0]
    states += [
        (base[0], np.array([120.0, 40.0, 200.0, -60.0]), base[2]),  # at the limits: passes
        (base[0], np.array([120.0, 40.0000001, 0.0, 0.0]), base[2]),
        (base[0], base[1], np.array([DIVERGENCE_BOX_XY, -DIVERGENCE_BOX_XY, DIVERGENCE_BOX_Z[0]])),
        (base[0], base[1], np.array([0.0, 100.0000001, 1.0])),
        (base[0], base[1], np.array([0.0, 0.0, DIVERGENCE_BOX_Z[1] + 1e-9])),
        (np.array([1e308, 1e308, 0.0, 0.0]), base[1], base[2]),  # finite, with a sum that is not
        (list(base[0]), list(base[1]), list(base[2])),  # lists, not arrays
    ]
    passed = 0
    for q, dq, pos in states:
        obs = Observation(0.256, q, dq, pos, np.array([0, 0, 0, 1.0]), frozenset())
        verdict = outcome(check_state, obs, max_speed)
        assert verdict == outcome(_check_state, obs, max_speed), (q, dq, pos)
        passed += verdict is None
    assert 0 < passed < len(states)


@pytest.mark.parametrize("robot", ["humanoid25", "mini13"])
def test_the_compiled_support_margin_is_the_python_ones_bit_for_bit(robot):
    # FallChecker.judge with compiled=True (lccfw.sim._fall_compiled: the sole corners through numpy's
    # dgemm, the hull and the distances in numba) against the same call in Python, on random
    # states (feet tilted, turned, vertical) and CoMs inside, on a corner, on an edge, far away
    # and non-finite
    import pinocchio as pin

    from lccfw.core.description import load_description
    from lccfw.sim import _fall_compiled
    from lccfw.sim.falls import FallChecker

    assert _fall_compiled.unavailable() is None  # the test extra installs numba
    description = load_description(robot)
    checker = FallChecker(description)
    rng = np.random.default_rng(11)
    states = random_states(description, checker, rng, 3000, spread=0.3)
    side = np.array([np.sin(np.pi / 4), 0.0, 0.0, np.cos(np.pi / 4)])  # turned 90 degrees about x: soles seen edge-on
    q0, feet = description.standing_q(), sorted(checker.feet)
    states += [(np.zeros(3), side, q0, frozenset(down)) for down in (feet[:1], feet[1:], feet)]
    compared = handed_over = 0
    for position, quat, q, contacts in states:
        com = checker.com_model.com(position, quat, q)
        corners = [checker.com_model.sole_corners(f)[:, :2] for f in sorted(checker.feet & contacts)] or [
            np.zeros((2, 2))
        ]
        corner = np.round(corners[0][0], 12)
        for point in (
            com[:2],
            corner,
            0.5 * (corner + np.round(corners[0][1], 12)),
            com[:2] * 1e4,
            [np.nan, 0.0],
            [0.0, np.inf],
        ):
            c = np.r_[point, com[2]]
            plain, compiled = checker.judge(c, contacts), checker.judge(c, contacts, compiled=True)
            assert np.float64(plain.support_margin).tobytes() == np.float64(compiled.support_margin).tobytes()
            assert (plain.on_ground, plain.unsupported) == (compiled.on_ground, compiled.unsupported)
            compared += 1
    kernel, model = _fall_compiled.margin(), checker.com_model
    for position, quat, q, contacts in states[-3:-1]:  # one sole edge-on: a segment, handed to Python
        model.com(position, quat, q)
        _, frames, indices, _ = checker._feet(contacts)
        for j, frame in frames:
            checker._placements[j] = pin.updateFramePlacement(model.model, model.data, frame).homogeneous
        handed_over += bool(np.isnan(kernel(np.zeros(3), indices, checker._buffer, checker._stack)))
    assert compared == 6 * len(states) and handed_over == 2
