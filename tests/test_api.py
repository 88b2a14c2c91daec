"""lccfw's Python API (lccfw.load_run, RunRecord.evaluate, lccfw.learn, lccfw.compare), and the
notebook-style example of docs/api.md, executed."""

import json
import re
import sys

import numpy as np
import pytest
from helpers import doc_block

import lccfw
from lccfw.core.exceptions import InvalidConfig, RunDirectoryError, UnknownPluginError


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A MuJoCo run learned through the API, 1 iteration per stage, 1.6 s episodes."""
    out = tmp_path_factory.mktemp("api") / "run"
    messages = []
    record = lccfw.learn(
        backend="mujoco", iterations=1, overrides=["task.duration=1.6"], out=out, progress=messages.append
    )
    assert messages and any("stage 2" in m for m in messages)
    return record


def test_learn_writes_a_run_directory_and_returns_its_record(run):
    assert isinstance(run, lccfw.RunRecord)
    assert sorted(p.name for p in run.path.iterdir()) == [
        "back_before_after.png",
        "config.toml",
        "cost_per_iteration.png",
        "history.csv",
        "result.json",
        "stage1_joints.png",
        "trajectory.npz",
    ]
    assert run.backend == "mujoco" and run.config.task.duration == 1.6 and run.config.protocol.iterations == 1
    assert run.result["kind"] == "run" and isinstance(run.success, bool)


def test_load_run_gives_the_config_the_result_and_the_learned_controller(run):
    record = lccfw.load_run(str(run.path))
    doc = json.loads((run.path / "result.json").read_text())
    assert record.result == doc and record.path == run.path
    c = record.controller
    assert isinstance(c, lccfw.LearnedController) and (c.layer1, c.layer2) == ("pid", "linear")
    assert c.joints == ("back_roll", "left_hip_pitch", "left_knee_pitch")
    for joint in c.joints:
        np.testing.assert_array_equal(c.layer1_params[joint], doc["layer1_params"][joint])
    assert c.W.shape == (3, 3)
    np.testing.assert_array_equal(c.W.ravel(), c.layer2_params)


@pytest.mark.parametrize("backend", ["mujoco", "pybullet"])
def test_evaluate_returns_both_episodes_and_writes_nothing_unless_asked(run, backend):
    before = sorted(p.relative_to(run.path) for p in run.path.rglob("*"))
    ev = run.evaluate(backend)
    assert isinstance(ev, lccfw.RunEvaluation) and ev.backend == backend and ev.out is None
    assert sorted(p.relative_to(run.path) for p in run.path.rglob("*")) == before  # nothing written
    for episode in (ev.baseline, ev.final):
        assert isinstance(episode.cost, float) and isinstance(episode.fell, bool)
        assert isinstance(episode.goal_reached, bool) and isinstance(episode.time_on_ground_s, float)
    if backend == run.backend:  # the training engine: the run's own numbers, bit for bit
        assert ev.final.cost == run.result["final"]["cost"] and ev.baseline.cost == run.result["baseline"]["cost"]
        assert ev.final.fell == run.result["final"]["fell"]


def test_evaluate_with_overrides_and_write(run):
    ev = run.evaluate(overrides=["task.duration=0.64"], write=True)
    assert ev.out == run.path / "evaluations" / "mujoco"
    doc = json.loads((ev.out / "result.json").read_text())
    assert doc["kind"] == "evaluation" and doc["final"]["cost"] == ev.final.cost
    assert ev.final.cost < run.result["final"]["cost"]  # 20 samples cost less than 50


def test_the_api_reports_bad_input_in_one_line(run, tmp_path):
    with pytest.raises(
        RunDirectoryError, match=rf"^'{re.escape(str(tmp_path))}' has no result.json: it is not a finished run$"
    ):
        lccfw.load_run(tmp_path)
    with pytest.raises(
        UnknownPluginError,
        match=r"'mujoko' is not a registered backend \(registered: mujoco, pybullet\)\. Did you mean 'mujoco'\?",
    ):
        run.evaluate("mujoko")
    with pytest.raises(InvalidConfig, match=r"task.duration"):
        run.evaluate(overrides=["task.duration=-1"])
    with pytest.raises(InvalidConfig, match=r"^workers must be an integer >= 1, got 0$"):
        lccfw.learn(workers=0)
    with pytest.raises(
        InvalidConfig, match=r"^compare\(\) takes a non-empty list of run or evaluation directories, got "
    ):
        lccfw.compare(str(run.path))
    if (run.path / "evaluations" / "mujoco").exists():
        with pytest.raises(RunDirectoryError, match="is an evaluation record, not a run"):
            lccfw.load_run(run.path / "evaluations" / "mujoco")


def test_compare_returns_a_list_of_dicts_without_pandas(run, monkeypatch):
    monkeypatch.setitem(sys.modules, "pandas", None)  # import pandas raises ImportError
    table = lccfw.compare([run.path, run.path])
    assert isinstance(table, list) and len(table) == 2
    row = table[0]
    assert row["label"] == "run" and row["backend"] == "mujoco" and row["cost learned"] == run.result["final"]["cost"]
    assert row["RMS angle diff vs run [rad]"] == 0.0


def test_compare_returns_a_dataframe_with_pandas(run):
    pd = pytest.importorskip("pandas")
    table = lccfw.compare([run.path])
    assert isinstance(table, pd.DataFrame) and list(table.index) == ["run"]
    assert table.loc["run", "cost learned"] == run.result["final"]["cost"]


def test_lccfw_compare_stays_the_function_after_the_cli_and_modules_are_imported():
    import lccfw.analysis.comparison  # noqa: F401
    import lccfw.api
    import lccfw.cli.compare  # noqa: F401

    assert (
        lccfw.compare is lccfw.api.compare and lccfw.learn is lccfw.api.learn and lccfw.load_run is lccfw.api.load_run
    )


def test_every_public_name_has_a_docstring():
    for name in lccfw.__all__:
        if name.startswith("__"):
            continue
        obj = getattr(lccfw, name)
        assert (obj.__doc__ or "").strip(), f"lccfw.{name} has no docstring"
        for attr, member in vars(obj).items() if isinstance(obj, type) and obj.__module__ == "lccfw.api" else ():
            if not attr.startswith("_") and callable(member) or isinstance(member, property):
                assert (member.__doc__ or "").strip(), f"lccfw.{name}.{attr} has no docstring"


def test_the_python_api_example_of_the_docs_runs(tmp_path, monkeypatch):
    code = doc_block("docs/api.md", "python-api")
    monkeypatch.chdir(tmp_path)
    namespace: dict = {}
    exec(compile(code, "docs/api.md (Python API)", "exec"), namespace)
    record = namespace["run"]
    assert isinstance(record, lccfw.RunRecord) and (tmp_path / "runs" / "api-demo" / "result.json").is_file()
    assert not (tmp_path / "runs" / "api-demo" / "evaluations").exists()  # evaluate() wrote nothing
    assert isinstance(namespace["ev"], lccfw.RunEvaluation)
