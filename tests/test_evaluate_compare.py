import csv
import io
import json

import numpy as np
import pytest
from typer.testing import CliRunner

from lccfw.analysis.comparison import format_table, load_record
from lccfw.cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cmp") / "run"
    res = runner.invoke(app, ["run", "--iterations", "1", "--set", "task.duration=0.64", "--out", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    return out


def test_evaluating_on_the_training_backend_reproduces_the_run_exactly(run_dir):
    res = runner.invoke(app, ["evaluate", str(run_dir), "--backend", "pybullet", "--quiet"])
    assert res.exit_code == 0, res.output
    ev = run_dir / "evaluations" / "pybullet"
    doc = json.loads((ev / "result.json").read_text())
    src = json.loads((run_dir / "result.json").read_text())
    assert doc["kind"] == "evaluation" and doc["trained_on"] == "pybullet"
    assert doc["final"] == src["final"] and doc["baseline"] == src["baseline"]
    a, b = np.load(run_dir / "trajectory.npz"), np.load(ev / "trajectory.npz")
    np.testing.assert_array_equal(a["final/theta"], b["final/theta"])
    # a second evaluation does not overwrite the first
    res = runner.invoke(app, ["evaluate", str(run_dir), "--backend", "pybullet", "--quiet"])
    assert res.exit_code == 0 and (run_dir / "evaluations" / "pybullet-2" / "result.json").is_file()


def test_compare_prints_one_column_per_record_in_every_format(run_dir, tmp_path):
    if not (run_dir / "evaluations" / "pybullet").exists():
        runner.invoke(app, ["evaluate", str(run_dir), "--backend", "pybullet", "--quiet"])
    records = [str(run_dir), str(run_dir / "evaluations" / "pybullet")]
    plot = tmp_path / "overlay.png"
    res = runner.invoke(app, ["compare", *records, "--format", "csv", "--plot", str(plot)])
    assert res.exit_code == 0, res.output
    rows = list(csv.reader(io.StringIO(res.stdout)))
    assert rows[0] == ["metric", "run", "run on pybullet"]
    metrics = {r[0]: r[1:] for r in rows[1:]}
    for key in (
        "backend",
        "learner",
        "controller",
        "seed",
        "learning evaluations",
        "wall time [s]",
        "stage 2 J",
        "W = I fell",
        "learned fell",
        "time on ground learned [s]",
        "final error back_roll [rad]",
        "CoM drift learned [m]",
    ):
        assert key in metrics, key
    assert metrics["record"] == ["run", "evaluation"]
    # what only training measured is not repeated under the evaluation; its own costs are
    src = json.loads((run_dir / "result.json").read_text())
    ev = json.loads((run_dir / "evaluations" / "pybullet" / "result.json").read_text())
    assert metrics["stage 2 J"][1] == "-" and metrics["stage 2 J"][0] != "-"
    assert metrics["stage 1 J back_roll"][1] == "-" and metrics["learning evaluations"][1] == "-"
    assert metrics["cost learned"] == [f"{src['final']['cost']:.4g}", f"{ev['final']['cost']:.4g}"]
    assert metrics["cost W = I"] == [f"{src['baseline']['cost']:.4g}", f"{ev['baseline']['cost']:.4g}"]
    assert metrics["robot"] == ["humanoid25", "humanoid25"]
    assert metrics["RMS angle diff vs run [rad]"] == ["0", "0"]
    assert plot.read_bytes()[:4] == b"\x89PNG"
    md = format_table([load_record(p) for p in records], "markdown").splitlines()
    assert md[0] == "| metric | run | run on pybullet |" and md[1] == "| --- | --- | --- |"
    js = json.loads(format_table([load_record(p) for p in records], "json"))
    assert [r["label"] for r in js] == ["run", "run on pybullet"]


def test_rms_difference_measures_angle_disagreement(run_dir):
    rec = load_record(run_dir)
    shifted = type(rec)("shifted", rec.path, rec.doc, {**rec.trajectories, "final/theta": rec.theta() + 0.1})
    from lccfw.analysis.comparison import rms_difference

    assert rms_difference(rec, shifted) == pytest.approx(0.1)


def test_compare_and_evaluate_reject_bad_input_clearly(run_dir, tmp_path):
    res = runner.invoke(app, ["compare", str(run_dir), "--format", "xml", "--plot", str(tmp_path / "p.png")])
    assert res.exit_code != 0 and "--format must be one of markdown, csv, json, got 'xml'" in res.output
    res = runner.invoke(app, ["evaluate", str(tmp_path), "--backend", "pybullet"])
    assert res.exit_code != 0 and "has no result.json: it is not a finished run" in res.output
    res = runner.invoke(app, ["evaluate", str(run_dir), "--backend", "bullet"])
    assert res.exit_code != 0 and "'bullet' is not a registered backend" in res.output


def test_compare_writes_a_plot_only_where_plot_says(run_dir, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    res = runner.invoke(app, ["compare", str(run_dir)])
    assert res.exit_code == 0, res.output
    assert list(tmp_path.iterdir()) == []  # no compare.png in the current directory
    assert "overlay plot" not in res.output


def test_an_evaluation_needs_no_learner_and_names_the_robot_and_plugins(run_dir, tmp_path):
    """Evaluating never uses the learner: a run whose learner plugin is gone evaluates, and its
    result.json names the plugin packages that produced it."""
    import shutil

    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy, ignore=shutil.ignore_patterns("evaluations"))
    src = json.loads((copy / "result.json").read_text())
    assert src["plugins"]["used"]["learner"] == {
        "name": "wp",
        "plugin": "lccfw-learners",
        "package": src["plugins"]["used"]["backend"]["package"],
    }
    assert src["plugins"]["used"]["backend"]["package"].startswith("lccfw ")
    assert set(src["plugins"]["installed"]) == {"lccfw-backends", "lccfw-controllers", "lccfw-learners"}
    for name in (
        "config.toml",
        "result.json",
    ):  # as if trained with a learner 'es11' from a plugin that is not installed
        path = copy / name
        path.write_text(
            path.read_text().replace('name = "wp"', 'name = "es11"').replace('"learner": "wp"', '"learner": "es11"')
        )
    res = runner.invoke(app, ["evaluate", str(copy), "--backend", "pybullet", "--quiet"])
    assert res.exit_code == 0, res.output
    doc = json.loads((copy / "evaluations" / "pybullet" / "result.json").read_text())
    assert doc["learner"] == "es11" and doc["robot"] == "humanoid25" and doc["trained_robot"] == "humanoid25"
    assert doc["plugins"]["used"]["backend"]["name"] == "pybullet"
    assert doc["final"]["cost"] == src["final"]["cost"]
    # a learning run with that config does need it
    res = runner.invoke(
        app, ["run", "--config", str(copy / "config.toml"), "--out", str(tmp_path / "again"), "--quiet"]
    )
    assert res.exit_code != 0 and "'es11' is not a registered learner" in res.output
