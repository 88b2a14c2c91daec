"""Learning under several conditions (protocol.conditions): config checks, the per-condition and
aggregate history rows, result.json's conditions table, draws, executors and resume."""

import csv
import json

import numpy as np
import pytest
from typer.testing import CliRunner

import lccfw
from lccfw.analysis.run_dir import history_csv
from lccfw.cli import app
from lccfw.core.config_load import load_config
from lccfw.core.exceptions import InvalidConfig
from lccfw.core.plugins import get_registry
from lccfw.learning.checkpoint import Checkpoint
from lccfw.learning.conditions import draw
from lccfw.learning.executors import make_executor
from lccfw.learning.experiment import Experiment
from lccfw.learning.runner import run_protocol

runner = CliRunner()
TINY = ["task.duration=0.32", "protocol.iterations=1"]
TWO = 'protocol.conditions=[{name="pybullet"}, {name="mujoco-perturbed", backend="mujoco", mass=0.1, friction=0.1}]'
TOML = """\
[task]
duration = 0.32

[protocol]
iterations = 1
aggregate = "{aggregate}"

[[protocol.conditions]]
name = "pybullet"
backend = "pybullet"

[[protocol.conditions]]
name = "mujoco-perturbed"
backend = "mujoco"
mass = 0.1
friction = 0.1

[execution]
executor = "serial"
"""


def _error(overrides):
    with pytest.raises(InvalidConfig) as err:
        Experiment(load_config(None, TINY + overrides))
    return str(err.value)


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        (
            ["protocol.conditions=[]"],
            "invalid configuration: protocol.conditions is an empty list; give at least one [[protocol.conditions]] table, or leave the key out for the single nominal condition",
        ),
        (
            ['protocol.conditions=[{name="a"}, {name="a"}]'],
            "invalid configuration: protocol.conditions[1].name 'a' is the name of protocol.conditions[0] already; each condition needs its own name",
        ),
        (
            ['protocol.conditions=[{name=""}]'],
            "invalid configuration: protocol.conditions[0].name must be 1 to 64 letters, digits, '.', '_', '+' or '-' (not starting with one of the last four), got ''",
        ),
        (
            ['protocol.conditions=[{name="aggregate"}]'],
            "invalid configuration: protocol.conditions[0].name cannot be 'aggregate': history.csv names the rows of the aggregate cost so",
        ),
        (
            ['protocol.conditions=[{name="a", mass=1.5}]'],
            "invalid configuration: protocol.conditions[0].mass ('a') must be a fraction in [0, 1): every mass stays > 0, got 1.5",
        ),
        (
            ['protocol.conditions=[{name="a", push=-1.0}]'],
            "invalid configuration: protocol.conditions[0].push ('a') must be a force >= 0 N, got -1.0",
        ),
        (
            ['protocol.conditions=[{name="a", draw="once"}]'],
            "invalid configuration: protocol.conditions[0].draw input should be 'per_evaluation', 'per_iteration' or 'fixed', got 'once'",
        ),
        (
            ['protocol.aggregate="max"'],
            "invalid configuration: protocol.aggregate is 'max', but there are no protocol.conditions to aggregate over; add [[protocol.conditions]] tables, or leave protocol.aggregate out",
        ),
        (
            ['protocol.conditions=[{name="a", delay=11}]'],
            "invalid configuration: protocol.conditions[0] ('a').delay must be at most the episode's 10 control steps, got 11",
        ),
    ],
)
def test_bad_conditions_are_one_line_errors_naming_the_value(overrides, message):
    assert _error(overrides).startswith(message)


def test_an_unknown_condition_key_names_the_valid_ones():
    assert _error(['protocol.conditions=[{name="a", masss=0.1}]']).startswith(
        "invalid configuration: unknown config key 'protocol.conditions[0].masss' (from --set protocol.conditions=[{name=\"a\", masss=0.1}]) "
        "(valid keys here: name, backend, options, draw, mass, friction, joint_noise, delay, sensor_noise, push). Did you mean 'mass'?"
    )


def test_a_condition_on_an_unknown_backend_or_with_its_bad_options_is_an_error():
    assert _error(['protocol.conditions=[{name="a", backend="mujoko"}]']).startswith(
        "invalid configuration: protocol.conditions[0] ('a').backend: 'mujoko' is not a registered backend"
    )
    assert "Did you mean 'mujoco'?" in _error(['protocol.conditions=[{name="a", backend="mujoko"}]'])
    assert _error(['protocol.conditions=[{name="a", backend="mujoco", options={servo_kpp=1.0}}]']).startswith(
        "invalid configuration: unknown config key 'protocol.conditions[0].options.servo_kpp'"
    )


def test_a_perturbation_the_backend_does_not_support_is_an_error_before_anything_is_written(tmp_path):
    from lccfw.backends.mujoco_ import MuJoCoRobot
    from lccfw.core.plugins import get_plugin_manager, reset

    class Stiff(MuJoCoRobot):
        backend_name = "stiff"
        perturbations = frozenset()

    class Plugin:
        @lccfw.hookimpl
        def lccfw_register_backends(self):
            return {"stiff": Stiff}

    reset()
    try:
        get_plugin_manager().register(Plugin(), name="stiff-plugin")
        get_registry.cache_clear()
        out = tmp_path / "run"
        res = runner.invoke(
            app,
            [
                "run",
                "--set",
                'protocol.conditions=[{name="s", backend="stiff", mass=0.1}]',
                "--out",
                str(out),
                "--quiet",
            ],
        )
        assert res.exit_code != 0
        assert res.output.startswith(
            "Error: invalid configuration: protocol.conditions[0] ('s'): backend 'stiff' does not support mass (its perturbations: none;"
        ), res.output
        assert not out.exists()
        # what is not the engine's (delay, sensor noise) works on any backend
        Experiment(
            load_config(None, TINY + ['protocol.conditions=[{name="s", backend="stiff", delay=1, sensor_noise=0.01}]'])
        )
    finally:
        reset()


def test_a_bad_condition_leaves_no_run_directory(tmp_path):
    out = tmp_path / "run"
    res = runner.invoke(
        app, ["run", "--set", 'protocol.conditions=[{name="a"}, {name="a"}]', "--out", str(out), "--quiet"]
    )
    assert res.exit_code != 0
    assert res.output.startswith(
        "Error: invalid configuration: protocol.conditions[1].name 'a' is the name of protocol.conditions[0] already"
    )
    assert not out.exists()


@pytest.mark.parametrize("example,randomised", [("robust-mujoco.toml", "abc"), ("robust8-mujoco.toml", "abcdefg")])
def test_the_docs_randomised_learning_configs_run_under_their_conditions(tmp_path, example, randomised):
    from pathlib import Path

    config = Path(__file__).parent.parent / "docs" / "examples" / example
    out = tmp_path / "run"
    res = runner.invoke(
        app,
        [
            "run",
            "--config",
            str(config),
            "--iterations",
            "1",
            "--set",
            "task.duration=0.32",
            "--workers",
            "1",
            "--out",
            str(out),
            "--quiet",
        ],
    )
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "result.json").read_text())
    assert doc["backend"] == "mujoco" and doc["aggregate"] == "mean"
    table = {c["name"]: c for c in doc["conditions"]}
    random = [f"random-{c}" for c in randomised]
    assert list(table) == ["nominal", *random]
    assert table["nominal"]["draw"] == "per_evaluation" and not table["nominal"]["perturbations"]["mass"]
    for name in random:
        assert (
            table[name]["draw"] == "per_iteration"
            and table[name]["perturbations"]["mass"] == table[name]["perturbations"]["friction"] == 0.1
        )
    rows = list(csv.DictReader((out / "history.csv").open()))
    assert {r["condition"] for r in rows} == {*table, "aggregate"}


# -- draws ------------------------------------------------------------------------------------------
def test_draws_are_keyed_by_condition_name_and_evaluation_or_iteration():
    cfg = load_config(
        None,
        TINY
        + [
            'protocol.conditions=[{name="e", mass=0.1}, {name="i", mass=0.1, draw="per_iteration"}, {name="f", mass=0.1, draw="fixed"}, {name="n"}]'
        ],
    )
    exp = Experiment(cfg)
    e, i, f, n = exp.conditions
    assert draw(exp, e, evaluation=3) == draw(exp, e, evaluation=3)
    assert draw(exp, e, evaluation=3) != draw(exp, e, evaluation=4)
    assert draw(exp, i, evaluation=3, stage_index=1, iteration=2) == draw(
        exp, i, evaluation=4, stage_index=1, iteration=2
    )
    assert draw(exp, i, evaluation=3, stage_index=1, iteration=2) != draw(
        exp, i, evaluation=5, stage_index=1, iteration=3
    )
    assert draw(exp, f, evaluation=3) == draw(exp, f, evaluation=99) == draw(exp, f, evaluation=None)
    assert draw(exp, n, evaluation=3).nominal
    # the same name draws the same, wherever it is in the list; another seed draws otherwise
    alone = Experiment(load_config(None, TINY + ['protocol.conditions=[{name="e", mass=0.1}]']))
    assert draw(alone, alone.conditions[0], evaluation=3) == draw(exp, e, evaluation=3)
    other = Experiment(load_config(None, TINY + ["seed=1", 'protocol.conditions=[{name="e", mass=0.1}]']))
    assert draw(other, other.conditions[0], evaluation=3) != draw(exp, e, evaluation=3)
    factors = [v for _, v in draw(exp, e, evaluation=3).mass_scale]
    assert len(factors) == len(exp.description.links) and all(0.9 <= v <= 1.1 for v in factors)


# -- runs -------------------------------------------------------------------------------------------
@pytest.fixture(scope="module", params=["mean", "max"])
def two_condition_run(request, tmp_path_factory):
    out = tmp_path_factory.mktemp("cond") / request.param
    config = out.parent / f"{request.param}.toml"
    config.write_text(TOML.format(aggregate=request.param))
    res = runner.invoke(app, ["run", "--config", str(config), "--out", str(out)])
    assert res.exit_code == 0, res.output
    return request.param, out, res.output


def test_history_has_each_conditions_row_and_the_aggregate_the_learner_saw(two_condition_run):
    how, out, _ = two_condition_run
    rows = list(csv.DictReader((out / "history.csv").open()))
    assert [r["condition"] for r in rows[:3]] == ["pybullet", "mujoco-perturbed", "aggregate"]
    evaluations = sorted({int(r["evaluation"]) for r in rows})
    assert len(rows) == 3 * len(evaluations)
    doc = json.loads((out / "result.json").read_text())
    assert doc["evaluations"] == len(evaluations) == 3 * 3 + 3  # each stage: 2 candidates + selected
    for k in evaluations:
        mine = [r for r in rows if int(r["evaluation"]) == k]
        costs = [float(r["cost"]) for r in mine[:2]]
        assert costs[0] != costs[1]  # two engines, one perturbed
        expected = max(costs) if how == "max" else sum(costs) / 2
        assert float(mine[2]["cost"]) == expected
        assert mine[2]["goal"] == str(int(all(r["goal"] == "1" for r in mine[:2])))
        assert mine[2]["fell"] == str(int(any(r["fell"] == "1" for r in mine[:2])))
        assert len({r["params"] for r in mine}) == 1


def test_result_has_a_conditions_table_and_success_means_every_condition(two_condition_run):
    how, out, output = two_condition_run
    doc = json.loads((out / "result.json").read_text())
    table = doc["conditions"]
    assert doc["aggregate"] == how
    assert [c["name"] for c in table] == ["pybullet", "mujoco-perturbed"]
    assert [c["backend"] for c in table] == ["pybullet", "mujoco"]
    assert table[1]["perturbations"] == {
        "mass": 0.1,
        "friction": 0.1,
        "joint_noise": 0.0,
        "delay": 0,
        "sensor_noise": 0.0,
        "push": 0.0,
    }
    assert table[0]["drawn"]["nominal"] and not table[1]["drawn"]["nominal"]
    assert 0.9 <= table[1]["drawn"]["friction_scale"] <= 1.1
    assert table[0]["options"]["solver_iterations"] == 150 and table[1]["options"]["integrator"] == "implicitfast"
    assert doc["final"] == table[0]["final"]  # "final" is the first condition's
    assert doc["success"] == doc["goal_reached"] == all(c["goal_reached"] for c in table)
    assert set(doc["stage1"]["back_roll"]["condition_costs"]) == {"pybullet", "mujoco-perturbed"}
    # the summary shows each condition's final result
    assert "Each condition's result (the learner was told the " + how + " of their costs):" in output
    assert "mujoco-perturbed  mujoco    per_evaluation" in output
    npz = np.load(out / "trajectory.npz")
    assert {"final@pybullet/time", "final@mujoco-perturbed/time", "baseline@mujoco-perturbed/theta"} <= set(npz.files)
    # config.toml holds every condition's resolved engine options, and repeats the run
    again = out.parent / f"again-{how}"
    res = runner.invoke(app, ["run", "--config", str(out / "config.toml"), "--out", str(again), "--quiet"])
    assert res.exit_code == 0, res.output
    assert (again / "history.csv").read_text() == (out / "history.csv").read_text()


def test_compare_shows_each_condition(two_condition_run):
    from lccfw.analysis.comparison import format_table, load_record

    _, out, _ = two_condition_run
    table = format_table([load_record(out)])
    assert "| conditions | pybullet, mujoco-perturbed |" in table
    assert "| learned reaches the goal [mujoco-perturbed] |" in table
    assert "| learned reaches the goal on pybullet |" in table  # the unperturbed condition's engine


def test_one_unperturbed_condition_gives_the_numbers_of_a_run_without_conditions():
    plain = run_protocol(Experiment(load_config(None, TINY)))
    one = run_protocol(Experiment(load_config(None, TINY + ['protocol.conditions=[{name="nominal"}]'])))
    assert [e.cost for e in one.history] == [e.cost for e in plain.history]
    assert [e.params for e in one.history] == [e.params for e in plain.history]
    assert [o.cost for e in one.history for o in e.conditions] == [e.cost for e in plain.history]
    assert one.final.cost == plain.final.cost
    assert plain.conditions == [] and all(e.conditions == () for e in plain.history)
    lines = history_csv(plain.history).splitlines()
    assert lines[0].endswith(",diverged,condition") and all(line.endswith(",nominal") for line in lines[1:])


def test_a_two_condition_iteration_is_the_same_serially_and_on_a_process_pool():
    cfg = load_config(
        None,
        TINY
        + ["protocol.stage1=false", "protocol.iterations=2", TWO.replace("friction=0.1", "friction=0.1, push=30.0")],
    )
    exp = Experiment(cfg)
    serial = run_protocol(exp)
    with make_executor(exp, kind="process", workers=2) as ex:
        pooled = run_protocol(exp, executor=ex)
    assert history_csv(pooled.history) == history_csv(serial.history)
    assert [c.final.cost for c in pooled.conditions] == [c.final.cost for c in serial.conditions]


def test_a_run_with_conditions_interrupted_half_way_resumes_bit_identically(tmp_path, monkeypatch):
    cfg = load_config(
        None,
        [
            "task.duration=0.32",
            "protocol.iterations=3",
            "protocol.stage1=false",
            'protocol.conditions=[{name="a", backend="mujoco", mass=0.1, draw="per_iteration"}, {name="b", backend="mujoco", friction=0.2, joint_noise=0.02}]',
        ],
    )
    experiment = Experiment(cfg)
    reference = run_protocol(experiment)
    monkeypatch.setenv("LCCFW_TEST_INTERRUPT_AT", "7")  # iteration 1, candidate 1 under condition a
    with make_executor(experiment, factory="helpers:InterruptingEvaluator") as ex:
        with pytest.raises(KeyboardInterrupt):
            run_protocol(experiment, executor=ex, checkpoint=Checkpoint(tmp_path))
    state = Checkpoint(tmp_path).read_state()
    assert (state.iteration, sorted(state.partial)) == (1, [0, 1])  # candidate 0 finished under both conditions
    resumed = run_protocol(experiment, checkpoint=Checkpoint(tmp_path), resume=True)
    assert history_csv(resumed.history) == history_csv(reference.history)
    assert [c.final.cost for c in resumed.conditions] == [c.final.cost for c in reference.conditions]
