import numpy as np
import pytest
from pydantic import ValidationError

from lccfw.exceptions import ShapeError
from lccfw.learners.weight_perturbation import WeightPerturbation, WeightPerturbationOptions


def quadratic(x):
    return float(np.sum((x - np.array([1.0, -2.0, 0.5])) ** 2 * np.array([1.0, 3.0, 0.5])))


def optimise(seed, iterations=400, options=None):
    learner = WeightPerturbation(np.zeros(3), options=options or WeightPerturbationOptions(sigma=0.1, eta=0.3, delta_max=0.1), rng=np.random.default_rng(seed))
    trace = []
    for _ in range(iterations):
        cands = learner.ask()
        costs = [quadratic(c.x) for c in cands]
        trace.extend(costs)
        learner.tell(cands, costs)
    return learner, trace


def test_weight_perturbation_converges_on_a_known_quadratic():
    learner, trace = optimise(0, iterations=2000)
    assert trace[0] == pytest.approx(quadratic(np.zeros(3)))
    np.testing.assert_allclose(learner.x, [1.0, -2.0, 0.5], atol=0.1)
    assert quadratic(learner.x) < 1e-2 * trace[0]


def test_weight_perturbation_same_seed_gives_identical_runs_and_other_seeds_differ():
    a, trace_a = optimise(7, 50)
    b, trace_b = optimise(7, 50)
    c, trace_c = optimise(8, 50)
    assert trace_a == trace_b
    np.testing.assert_array_equal(a.x, b.x)
    assert trace_a != trace_c


def test_weight_perturbation_makes_exactly_the_table_1_update():
    opts = WeightPerturbationOptions(sigma=0.032, eta=0.05, delta_max=0.02)
    x0 = np.array([0.5, 0.0, 0.0])
    learner = WeightPerturbation(x0, options=opts, rng=np.random.default_rng(3))
    z = np.random.default_rng(3).normal(0.0, 0.032, size=3)
    cands = learner.ask()
    np.testing.assert_array_equal(cands[0].x, x0)
    np.testing.assert_array_equal(cands[1].x, x0 + z)
    assert [c.role for c in cands] == ["current", "perturbed"]
    j, jz = 10.0, 10.3
    learner.tell(cands, [j, jz])
    np.testing.assert_array_equal(learner.x, x0 + np.clip(-0.05 * ((jz - j) * z), -0.02, 0.02))
    assert learner.best_cost == 10.0 and learner.iteration == 1


def test_weight_perturbation_clips_each_step_to_delta_max():
    learner = WeightPerturbation(np.zeros(4), options=WeightPerturbationOptions(delta_max=0.02), rng=np.random.default_rng(0))
    cands = learner.ask()
    learner.tell(cands, [0.0, 1e6])
    assert np.all(np.abs(learner.x) == 0.02)


def test_learner_tell_needs_one_cost_per_candidate():
    learner = WeightPerturbation(np.zeros(2), rng=np.random.default_rng(0))
    with pytest.raises(ShapeError, match=r"one cost per candidate \(2\)"):
        learner.tell(learner.ask(), [1.0])


def test_weight_perturbation_options_reject_negative_sigma():
    with pytest.raises(ValidationError, match="sigma"):
        WeightPerturbationOptions(sigma=-0.1)


def test_weight_perturbation_keeps_candidates_in_bounds_and_uses_the_evaluated_perturbation():
    x0 = np.array([0.5, 0.0, 0.0])
    bounds = (np.zeros(3), np.full(3, np.inf))
    learner = WeightPerturbation(x0, rng=np.random.default_rng(11), bounds=bounds)
    z = np.random.default_rng(11).normal(0.0, 0.032, size=3)
    cands = learner.ask()
    np.testing.assert_array_equal(cands[1].x, np.maximum(x0 + z, 0.0))
    learner.tell(cands, [1.0, 2.0])
    z_eval = np.maximum(x0 + z, 0.0) - x0
    np.testing.assert_array_equal(learner.x, np.maximum(x0 + np.clip(-0.05 * ((2.0 - 1.0) * z_eval), -0.02, 0.02), 0.0))
    for _ in range(400):
        cands = learner.ask()
        assert all(np.all(c.x >= 0) for c in cands)
        learner.tell(cands, [100.0 * float(np.sum(c.x)) for c in cands])  # pushes every gain toward 0
    assert np.all(learner.x >= 0) and learner.x.sum() < 0.1


def test_learner_rejects_a_start_outside_its_bounds():
    with pytest.raises(ShapeError, match="is not inside the bounds"):
        WeightPerturbation(np.array([-1.0]), rng=np.random.default_rng(0), bounds=(np.zeros(1), np.ones(1)))
