import numpy as np
import pytest
from pydantic import ValidationError

from lccfw.core.exceptions import ShapeError
from lccfw.learners.weight_perturbation import WeightPerturbation, WeightPerturbationOptions


def quadratic(x):
    return float(np.sum((x - np.array([1.0, -2.0, 0.5])) ** 2 * np.array([1.0, 3.0, 0.5])))


def optimise(seed, iterations=400, options=None):
    learner = WeightPerturbation(
        np.zeros(3),
        options=options or WeightPerturbationOptions(sigma=0.1, eta=0.3, delta_max=0.1),
        rng=np.random.default_rng(seed),
    )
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
    learner = WeightPerturbation(
        np.zeros(4), options=WeightPerturbationOptions(delta_max=0.02), rng=np.random.default_rng(0)
    )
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


# -- weight perturbation options (all off by default) -------------------------------------------


def test_antithetic_weight_perturbation_makes_the_mirrored_update():
    opts = WeightPerturbationOptions(sigma=0.032, eta=0.05, delta_max=0.02, antithetic=True)
    x0 = np.array([0.5, 0.2, 0.1])
    learner = WeightPerturbation(x0, options=opts, rng=np.random.default_rng(3))
    z = np.random.default_rng(3).normal(0.0, 0.032, size=3)
    cands = learner.ask()
    assert [c.role for c in cands] == ["plus", "minus"]
    np.testing.assert_array_equal(cands[0].x, x0 + z)
    np.testing.assert_array_equal(cands[1].x, x0 - z)
    learner.tell(cands, [10.3, 10.0])
    d = 0.5 * ((x0 + z) - (x0 - z))
    np.testing.assert_array_equal(learner.x, x0 + np.clip(-0.05 * (0.5 * 0.3 * d), -0.02, 0.02))


def test_several_directions_average_the_estimates_and_start_with_table_1_draw():
    opts = WeightPerturbationOptions(sigma=0.1, eta=0.5, delta_max=1.0, directions=3)
    x0 = np.zeros(2)
    learner = WeightPerturbation(x0, options=opts, rng=np.random.default_rng(5))
    rng = np.random.default_rng(5)
    zs = [rng.normal(0.0, 0.1, size=2) for _ in range(3)]
    cands = learner.ask()
    assert [c.role for c in cands] == ["current", "perturbed", "perturbed", "perturbed"]
    one = WeightPerturbation(x0, rng=np.random.default_rng(5), options=WeightPerturbationOptions(sigma=0.1)).ask()
    np.testing.assert_array_equal(cands[1].x, one[1].x)
    costs = [1.0, 2.0, 0.5, 1.5]
    learner.tell(cands, costs)
    alpha = np.mean([(c - 1.0) * z for c, z in zip(costs[1:], zs)], axis=0)
    np.testing.assert_allclose(learner.x, -0.5 * alpha, rtol=1e-15)


def test_scaling_by_the_cost_spread_makes_the_step_independent_of_the_cost_scale():
    def step(scale):
        opts = WeightPerturbationOptions(
            sigma=0.1, eta=0.01, delta_max=1.0, antithetic=True, directions=4, scale_by_cost_std=True
        )
        learner = WeightPerturbation(np.zeros(3), options=opts, rng=np.random.default_rng(2))
        cands = learner.ask()
        learner.tell(cands, [scale * quadratic(c.x) for c in cands])
        return learner.x

    np.testing.assert_allclose(step(1.0), step(1000.0), rtol=1e-12)
    assert np.any(step(1.0) != 0)
    opts = WeightPerturbationOptions(scale_by_cost_std=True)
    flat = WeightPerturbation(np.ones(2), options=opts, rng=np.random.default_rng(0))
    flat.tell(flat.ask(), [3.0, 3.0])  # no spread: no step, and no division by zero
    np.testing.assert_array_equal(flat.x, np.ones(2))


@pytest.mark.parametrize(
    "options",
    [
        {"antithetic": True},
        {"directions": 4},
        {"antithetic": True, "directions": 4, "scale_by_cost_std": True, "eta": 0.05},
    ],
)
def test_weight_perturbation_variants_converge_on_a_known_quadratic(options):
    base = {"sigma": 0.1, "eta": 0.3, "delta_max": 0.1}
    learner, _ = optimise(1, iterations=1500, options=WeightPerturbationOptions(**{**base, **options}))
    assert quadratic(learner.x) < 0.05 * quadratic(np.zeros(3))


# -- finite differences -----------------------------------------------------------------------

from lccfw.learners.finite_differences import FiniteDifferences, FiniteDifferencesOptions  # noqa: E402


def grad_quadratic(x):
    return 2 * (x - np.array([1.0, -2.0, 0.5])) * np.array([1.0, 3.0, 0.5])


@pytest.mark.parametrize("variant", ["forward", "central"])
def test_finite_differences_gradient_matches_the_analytic_gradient(variant):
    x0 = np.array([0.3, 0.1, -0.4])
    h = 1e-4
    learner = FiniteDifferences(
        x0, options=FiniteDifferencesOptions(variant=variant, step=h, eta=1e-3), rng=np.random.default_rng(0)
    )
    cands = learner.ask()
    assert len(cands) == (4 if variant == "forward" else 7) and cands[0].role == "current"
    learner.tell(cands, [quadratic(c.x) for c in cands])
    # the central difference of a quadratic is exact; the forward one is off by h * curvature
    tol = 1e-9 if variant == "central" else 4 * h
    np.testing.assert_allclose(learner.gradient, grad_quadratic(x0), atol=tol)
    np.testing.assert_allclose(learner.x, x0 - 1e-3 * learner.gradient, rtol=0, atol=1e-15)


def test_finite_differences_take_one_step_per_parameter_and_check_its_length():
    learner = FiniteDifferences(
        np.zeros(3), options=FiniteDifferencesOptions(step=[0.1, 0.2, 0.3]), rng=np.random.default_rng(0)
    )
    cands = learner.ask()
    np.testing.assert_array_equal([c.x[i] for i, c in enumerate(cands[1:])], [0.1, 0.2, 0.3])
    assert [c.role for c in cands] == ["current", "plus0", "plus1", "plus2"]
    with pytest.raises(ShapeError, match=r"^learner.step has 2 values, but the parameters being learned have 3"):
        FiniteDifferences(np.zeros(3), options=FiniteDifferencesOptions(step=[0.1, 0.2]), rng=np.random.default_rng(0))
    with pytest.raises(ValidationError, match="learner.step must be finite and > 0"):
        FiniteDifferencesOptions(step=0.0)


def test_finite_differences_probe_inside_the_bounds_and_divide_by_the_distance_probed():
    x0 = np.array([0.0, 1.0])
    bounds = (np.zeros(2), np.full(2, np.inf))
    learner = FiniteDifferences(
        x0,
        options=FiniteDifferencesOptions(variant="central", step=0.5, eta=0.1),
        rng=np.random.default_rng(0),
        bounds=bounds,
    )
    cands = learner.ask()
    np.testing.assert_array_equal(cands[2].x, [0.0, 1.0])  # x0 - h e0 projected back onto the bound
    f = lambda x: 3 * x[0] + x[1] ** 2  # noqa: E731
    learner.tell(cands, [f(c.x) for c in cands])
    np.testing.assert_allclose(learner.gradient, [3.0, 2.0])  # one-sided at the bound, central inside
    assert np.all(learner.x >= 0)


def test_finite_differences_converge_on_a_known_quadratic_and_are_deterministic():
    def run():
        learner = FiniteDifferences(
            np.zeros(3),
            options=FiniteDifferencesOptions(variant="central", eta=0.1, delta_max=0.1),
            rng=np.random.default_rng(0),
        )
        for _ in range(300):
            cands = learner.ask()
            learner.tell(cands, [quadratic(c.x) for c in cands])
        return learner

    a, b = run(), run()
    np.testing.assert_allclose(a.x, [1.0, -2.0, 0.5], atol=1e-3)
    np.testing.assert_array_equal(a.x, b.x)


def test_finite_differences_default_step_size_matches_weight_perturbation_on_average():
    assert FiniteDifferencesOptions().eta == pytest.approx(
        WeightPerturbationOptions().eta * WeightPerturbationOptions().sigma ** 2
    )
    assert FiniteDifferencesOptions().step == WeightPerturbationOptions().sigma
