"""lccfw.testing: the conformance checks pass on every registered controller and learner, and fail
on layers and learners that break the contract (each check can fail)."""

import re

import numpy as np
import pytest

import lccfw
from lccfw.controllers.linear import LinearLayer
from lccfw.controllers.mlp import MLPLayer, MLPOptions
from lccfw.controllers.pid import PIDLayer
from lccfw.core.plugins import get_registry
from lccfw.learners.weight_perturbation import WeightPerturbation
from lccfw.testing import check_layer, check_learner

REGISTRY = get_registry()


@pytest.mark.parametrize("name", REGISTRY.names("controller"))
def test_every_registered_controller_family_passes_the_layer_checks(name):
    check_layer(REGISTRY.load("controller", name))


@pytest.mark.parametrize("n", [1, 2, 5])
def test_layer_checks_pass_for_other_sizes_and_options(n):
    check_layer(PIDLayer, n=n)
    check_layer(MLPLayer, n=n, options=MLPOptions(width=3, input_scale=2.0, init_seed=4))


@pytest.mark.parametrize("name", REGISTRY.names("learner"))
def test_every_registered_learner_passes_the_ask_tell_checks(name):
    check_learner(REGISTRY.load("learner", name))


def test_importing_lccfw_testing_imports_no_simulator():
    import subprocess
    import sys

    code = (
        "import sys, lccfw.testing; print(sorted(m for m in ('pybullet', 'mujoco', 'pinocchio') if m in sys.modules))"
    )
    assert (
        subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip() == "[]"
    )


# -- broken layers: each breaks one rule, and the check names it ---------------------------------


class CopiedViews(LinearLayer):
    family = "copied-views"

    def views(self):
        return {"W": self.params.reshape(self.n, self.n).copy()}


class NotIdentity(LinearLayer):
    family = "not-identity"

    def initial_params(self):
        return 0.9 * np.eye(self.n).ravel()


class Noisy(LinearLayer):
    family = "noisy"

    def __call__(self, u):
        return super().__call__(u) + np.random.normal(0.0, 1e-9, self.n)


class Stateful(LinearLayer):
    """Keeps a running sum that reset() forgets to clear."""

    family = "stateful"

    def __init__(self, n, options=None):
        super().__init__(n, options)
        self.total = np.zeros(n)

    def __call__(self, u):
        u = self.check_input(u)
        self.total += u
        return super().__call__(u) + 1e-3 * self.total


class Broadcasts(LinearLayer):
    family = "broadcasts"

    def __call__(self, u):
        return np.asarray(u, dtype=float) * np.diag(self.params.reshape(self.n, self.n))


class Coupled(PIDLayer):
    """A layer 1 whose joints see each other's errors: not what stage 1 can learn."""

    family = "coupled"

    def __call__(self, e):
        return super().__call__(e) + 0.1 * np.roll(np.asarray(e, dtype=float), 1)


class NoRole(LinearLayer):
    family = "no-role"
    role = ""


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        (CopiedViews, "CopiedViews: view 'W' must be a view into params (writing it must write the parameters)"),
        (
            NotIdentity,
            "NotIdentity: a layer-2 family's initial parameters must give v = u exactly (the direct solution W = I)",
        ),
        (Noisy, "Noisy: the same inputs after reset() gave other outputs (state carried over, or randomness)"),
        (Stateful, "Stateful: the same inputs after reset() gave other outputs (state carried over, or randomness)"),
        (
            Broadcasts,
            "Broadcasts: calling with an input of length 4 must raise lccfw.exceptions.ShapeError, raised ValueError",
        ),
        (
            Coupled,
            "Coupled: joint 0 of an n=3 layer-1 differs from a one-joint layer with its parameters (stage 1 learns joints alone)",
        ),
        (NoRole, "NoRole: role must be one of layer1, layer2, got ''"),
    ],
)
def test_layer_checks_catch_a_broken_layer(cls, message):
    with pytest.raises(AssertionError) as err:
        check_layer(cls)
    assert str(err.value).startswith(message), str(err.value)


# -- broken learners -----------------------------------------------------------------------------


class GlobalRandom(WeightPerturbation):
    name = "global-random"

    def ask(self):
        z = np.random.normal(0.0, self.options.sigma, size=self.x.shape)
        self._z = self.project(self.x + z) - self.x
        return [lccfw.Candidate(self.x.copy(), "current"), lccfw.Candidate(self.x + self._z, "perturbed")]


class Aliased(WeightPerturbation):
    name = "aliased"

    def ask(self):
        candidates = super().ask()
        return [lccfw.Candidate(self.x, "current"), candidates[1]]


class IgnoresBounds(WeightPerturbation):
    name = "ignores-bounds"

    def project(self, x):
        return x


class ForgetsBest(WeightPerturbation):
    name = "forgets-best"

    def tell(self, candidates, costs):
        super().tell(candidates, costs)
        self.best_cost = float(costs[0])
        self.best_x = candidates[0].x.copy()


class NotData(WeightPerturbation):
    name = "not-data"

    def state_dict(self):
        return {**super().state_dict(), "noise": lambda: self.rng.normal()}


class ForgetsMomentum(WeightPerturbation):
    """Has state of its own (a momentum) that its state_dict() leaves out."""

    name = "forgets-momentum"

    def __init__(self, x0, **kwargs):
        super().__init__(x0, **kwargs)
        self.momentum = np.zeros_like(self.x)

    def _update(self, candidates, costs):
        before = self.x.copy()
        super()._update(candidates, costs)
        self.momentum = 0.5 * self.momentum + 0.5 * (self.x - before)  # heavy ball
        self.x = self.project(self.x + self.momentum)


@pytest.mark.parametrize(
    ("cls", "message"),
    [
        (
            NotData,
            "NotData: state_dict() must be plain data (lccfw checkpoints it as JSON): function is not data lccfw can store",
        ),
        (
            ForgetsMomentum,
            "ForgetsMomentum: a learner restored with load_state_dict(state_dict()) asked for other candidates than the original",
        ),
        (
            GlobalRandom,
            "GlobalRandom: the same seed gave other candidates (randomness must come only from the rng passed in",
        ),
        (Aliased, "Aliased: ask() must return copies: changing a candidate's x changed the learner's x"),
        (IgnoresBounds, "IgnoresBounds: a 'perturbed' candidate"),
        (ForgetsBest, "ForgetsBest: best_cost / best_x must be the lowest cost told so far and its candidate"),
    ],
)
def test_learner_checks_catch_a_broken_learner(cls, message):
    with pytest.raises(AssertionError) as err:
        check_learner(cls)
    assert str(err.value).startswith(message), str(err.value)


def test_options_that_do_not_survive_config_toml_are_caught():
    class NoneOptions(lccfw.LearnerOptions):
        popsize: int | None = 10  # None cannot be written to TOML: it would come back as 10

    class NoneOption(WeightPerturbation):
        name = "none-option"
        Options = NoneOptions

    with pytest.raises(AssertionError) as err:
        check_learner(NoneOption, options=NoneOptions(popsize=None))
    assert (
        str(err.value)
        == "NoneOption: options do not survive the config.toml round trip (an option left None needs the default None): {}"
    )


# -- failure messages show the inputs, what was expected and what was got ------------------------


def _floats(text):
    return np.array([float(v) for v in text.strip("[]").split(",")])


def test_a_layer_failure_shows_the_input_the_expected_and_the_got_output():
    import re

    with pytest.raises(AssertionError) as err:
        check_layer(NotIdentity)
    m = re.search(
        r"at call 0: input (\[[^\]]*\]), expected (\[[^\]]*\]), got (\[[^\]]*\]) \(max \|difference\| ([0-9.e+-]+)\)",
        str(err.value),
    )
    assert m, str(err.value)
    u, expected, got = (_floats(m.group(k)) for k in (1, 2, 3))
    np.testing.assert_array_equal(u, expected)  # v = u is what was expected
    np.testing.assert_allclose(got, 0.9 * u, atol=1e-6)  # and 0.9 u what NotIdentity gave
    assert str(err.value).endswith("pass expect_identity=False for a family that starts elsewhere on purpose")
    check_layer(NotIdentity, expect_identity=False)  # the documented way out passes

    with pytest.raises(AssertionError) as err:
        check_layer(Coupled)
    m = re.search(
        r"params (\[[^\]]*\]), expected the one-joint layer's output, got the n-joint layer's at call 0: input (\[[^\]]*\]), expected (\[[^\]]*\]), got (\[[^\]]*\])",
        str(err.value),
    )
    assert m, str(err.value)
    assert _floats(m.group(1)).size == 3 and not np.allclose(_floats(m.group(3)), _floats(m.group(4)))


def test_a_learner_failure_shows_what_was_expected_and_what_was_got():
    import re

    with pytest.raises(AssertionError) as err:
        check_learner(ForgetsBest)
    m = re.search(r"after iteration (\d+) expected ([0-9.e+-]+) at \[[^\]]*\], got ([0-9.e+-]+) at", str(err.value))
    assert m and float(m.group(2)) < float(m.group(3)), str(err.value)
    with pytest.raises(AssertionError) as err:
        check_learner(GlobalRandom)
    assert re.search(
        r": candidate \d+ \(seed 0, x0 \[[^\]]*\]\): expected 'perturbed' \[[^\]]*\], got 'perturbed' \[[^\]]*\]$",
        str(err.value),
    ), str(err.value)


def test_every_argument_of_the_checks_is_documented_in_their_docstrings_and_the_plugin_guide():
    import inspect
    from pathlib import Path

    guide = (Path(__file__).resolve().parents[1] / "docs" / "plugins.md").read_text()
    for fn in (check_layer, check_learner):
        names = list(inspect.signature(fn).parameters)
        assert len(names) > 3
        signature = ", ".join(
            ["cls", "*", *(f"{p}={inspect.signature(fn).parameters[p].default!r}" for p in names[1:])]
        )
        assert f"`{fn.__name__}({signature})`" in guide, signature
        for name in names:
            assert re.search(rf"^        {name}: \S", fn.__doc__, flags=re.M), (
                f"{fn.__name__}'s docstring does not document {name}"
            )
            assert f"| `{name}` |" in guide, f"docs/plugins.md does not document {fn.__name__}'s {name}"


# -- recommend(): what a learner reports as its current solution ---------------------------------


def test_the_default_recommendation_is_the_current_candidate_else_the_best_told():
    from lccfw.learners.weight_perturbation import WeightPerturbation

    wp = WeightPerturbation(np.zeros(2), rng=np.random.default_rng(0))
    candidates = wp.ask()
    assert [c.role for c in candidates] == ["current", "perturbed"]
    wp.tell(candidates, [5.0, 1.0])
    x, cost = wp.recommend()
    assert cost == 5.0 and np.array_equal(x, candidates[0].x)  # J(w), not the better perturbation
    antithetic = WeightPerturbation(
        np.zeros(2), options=WeightPerturbation.Options(antithetic=True), rng=np.random.default_rng(0)
    )
    candidates = antithetic.ask()
    assert "current" not in [c.role for c in candidates]
    antithetic.tell(candidates, [3.0, 2.0])
    x, cost = antithetic.recommend()
    assert cost == 2.0 and np.array_equal(x, candidates[1].x)


def test_the_learner_example_of_the_plugin_guide_passes_the_checks_and_reports_its_generation():
    from pathlib import Path

    guide = (Path(__file__).resolve().parents[1] / "docs" / "plugins.md").read_text()
    section = guide.split("### A learner example", 1)[1]
    code = re.search(r"```python\n(.*?)^```", section, flags=re.M | re.S).group(1)
    namespace: dict = {}
    exec(compile(code, "docs/plugins.md (learner example)", "exec"), namespace)
    es = namespace["MuLambdaES"]
    check_learner(es)
    learner = es(np.zeros(3), rng=np.random.default_rng(1))
    candidates = learner.ask()
    costs = [float(np.sum((c.x - 1.0) ** 2)) for c in candidates]
    learner.tell(candidates, costs)
    x, cost = learner.recommend()
    assert cost == min(costs) and np.array_equal(x, candidates[int(np.argmin(costs))].x)
