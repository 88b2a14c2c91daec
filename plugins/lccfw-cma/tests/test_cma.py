"""Tests of the cma plugin: lccfw's ask/tell conformance checks, the mapping onto pycma, bounds,
and an end-to-end run on MuJoCo with the plugin found through its entry point."""

import numpy as np
import pytest
from lccfw_cma.learner import CMAES, CMAESOptions

from lccfw.testing import check_learner


@pytest.mark.parametrize("dim", [1, 3, 9])
def test_cma_follows_the_lccfw_learner_contract(dim):
    check_learner(CMAES, dim=dim)
    check_learner(CMAES, dim=dim, options=CMAESOptions(sigma0=0.1, popsize=5, evaluate_mean=False))


def test_one_iteration_is_one_cma_generation_plus_the_mean():
    learner = CMAES(np.array([0.5, 0.0, 0.0]), rng=np.random.default_rng(0))
    candidates = learner.ask()
    assert [c.role for c in candidates] == ["current"] + ["sample"] * learner.popsize
    assert learner.popsize == 4 + int(3 * np.log(3))  # pycma's default for 3 parameters
    np.testing.assert_array_equal(candidates[0].x, [0.5, 0.0, 0.0])
    learner.tell(candidates, [float(np.sum(c.x**2)) for c in candidates])
    assert learner.es.countiter == 1 and learner.es.countevals == learner.popsize  # the mean's cost is not told to cma
    np.testing.assert_array_equal(learner.x, learner.es.result.xfavorite)


def test_a_learner_restored_from_its_state_continues_exactly_like_the_original():
    """lccfw checkpoints the learner's state_dict() as JSON after every iteration and resumes from it."""
    from lccfw.datafile import decode_document, encode_document

    def cost(c):
        return float(np.sum((c.x - 0.3) ** 2))

    bounds = (np.zeros(3), np.full(3, np.inf))
    learner = CMAES(np.array([0.5, 0.0, 0.0]), rng=np.random.default_rng(4), bounds=bounds)
    for _ in range(3):
        cands = learner.ask()
        learner.tell(cands, [cost(c) for c in cands])
    data, _ = encode_document("state", learner.state_dict())
    copy = CMAES(np.array([0.5, 0.0, 0.0]), rng=np.random.default_rng(99), bounds=bounds)
    copy.load_state_dict(decode_document(data, "state"))
    assert copy.es.countiter == 3
    for _ in range(3):
        a, b = learner.ask(), copy.ask()
        assert all(np.array_equal(x.x, y.x) for x, y in zip(a, b))
        learner.tell(a, [cost(c) for c in a])
        copy.tell(b, [cost(c) for c in b])
    np.testing.assert_array_equal(learner.x, copy.x)


def test_a_state_that_does_not_replay_is_refused():
    learner = CMAES(np.array([0.5, 0.0, 0.0]), rng=np.random.default_rng(4))
    cands = learner.ask()
    learner.tell(cands, [1.0] * len(cands))
    state = learner.state_dict()
    state["rng"] = np.random.default_rng(5).bit_generator.state
    with pytest.raises(
        ValueError, match=r"^replaying the saved generations did not reproduce the saved generator state"
    ):
        CMAES(np.array([0.5, 0.0, 0.0]), rng=np.random.default_rng(4)).load_state_dict(state)


def test_cma_converges_on_a_quadratic_inside_bounds():
    target = np.array([1.0, 0.2, -0.3])
    learner = CMAES(np.array([0.5, 0.0, 0.0]), rng=np.random.default_rng(1), bounds=(np.zeros(3), np.full(3, np.inf)))
    for _ in range(150):
        cands = learner.ask()
        assert all(np.all(c.x >= 0) for c in cands)
        learner.tell(cands, [float(np.sum((c.x - target) ** 2)) for c in cands])
    # the constrained optimum is (1, 0.2, 0): the third coordinate sits on its bound
    np.testing.assert_allclose(learner.x, [1.0, 0.2, 0.0], atol=1e-3)


def test_cma_is_registered_through_the_entry_point_and_learns_the_protocol(monkeypatch):
    monkeypatch.delenv("LCCFW_DISABLE_PLUGIN_AUTOLOAD", raising=False)
    from lccfw import plugins
    from lccfw.config import load_config
    from lccfw.protocol import Experiment, run_protocol

    plugins.reset()
    try:
        assert plugins.get_registry().get("learner", "cma").package.startswith("lccfw-cma ")
        overrides = ["learner.name=cma", "learner.popsize=4", "task.duration=0.32", "protocol.iterations=2"]
        config = load_config(None, overrides + ["seed=3"], cli={"backend.name": "mujoco"})
        a = run_protocol(Experiment(config))
        b = run_protocol(Experiment(config))
    finally:
        plugins.reset()
    stage2 = [e for e in a.history if e.stage == "stage2"]
    assert [e.role for e in stage2] == (["current"] + ["sample"] * 4) * 2 + ["selected"]
    assert a.history == b.history  # bit-identical for a seed
