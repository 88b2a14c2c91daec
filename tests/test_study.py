"""lccfw study: a grid of real (tiny) runs, their evaluations, resume, failures and the summary."""

import csv
import io
import json
import shutil
import textwrap

import pytest
from typer.testing import CliRunner

from lccfw.cli import app
from lccfw.core.config_load import dump_config
from lccfw.core.exceptions import InvalidConfig
from lccfw.core.lock import RunDirectoryLock
from lccfw.study.runner import run_study
from lccfw.study.spec import Study, load_study

runner = CliRunner()

#: stage 2 only, one iteration of 0.3 s episodes: a cell is 5 episodes
BASE = """\
[base]
task.duration = 0.3
protocol.iterations = 1
protocol.stage1 = false
"backend.name" = "mujoco"
"""
STUDY = (
    BASE
    + """
[grid]
seed = [0, 1]
[evaluate]
backends = ["pybullet"]
"""
)
#: the standalone `lccfw run` of a cell of STUDY
SHORT = [
    "--backend",
    "mujoco",
    "--set",
    "task.duration=0.3",
    "--set",
    "protocol.iterations=1",
    "--set",
    "protocol.stage1=false",
    "--workers",
    "1",
    "--quiet",
]
#: what differs between two runs of one config: the time they took
TIMES = ("wall_time_s",)


def write(tmp_path, text, name="study.toml"):
    path = tmp_path / name
    path.write_text(textwrap.dedent(text))
    return path


def result_without_times(path):
    doc = json.loads(path.read_text())
    return {k: v for k, v in doc.items() if k not in TIMES}


@pytest.fixture(scope="module")
def study_dir(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("study")
    out = tmp / "out"
    res = runner.invoke(app, ["study", str(write(tmp, STUDY)), "--out", str(out), "--workers", "1", "--quiet"])
    assert res.exit_code == 0, res.output
    return out, res


def test_a_study_writes_one_run_directory_per_cell_and_the_summary(study_dir):
    out, res = study_dir
    assert sorted(p.name for p in (out / "runs").iterdir()) == ["seed=0", "seed=1"]
    for cell in ("seed=0", "seed=1"):
        run = out / "runs" / cell
        assert (run / "result.json").is_file() and (run / "history.csv").is_file() and not (run / "checkpoint").exists()
        assert json.loads((run / "evaluations" / "pybullet" / "result.json").read_text())["trained_on"] == "mujoco"
    for name in ("summary.csv", "summary.json", "summary.md", "study.toml"):
        assert (out / name).is_file(), name
    for name in ("learning_curves.png", "evaluations_to_goal.png", "transfer_matrix.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert res.output.startswith(f"Study {out}: 2 cells, 2 finished, 0 failed, 0 unfinished -> {out / 'summary.md'}")


def test_the_summary_has_a_row_per_cell_and_the_median_and_iqr_per_group(study_dir):
    out, _ = study_dir
    rows = list(csv.DictReader(io.StringIO((out / "summary.csv").read_text())))
    assert [(r["row"], r["cell"], r["seed"], r["status"]) for r in rows] == [
        ("cell", "seed=0", "0", "finished"),
        ("cell", "seed=1", "1", "finished"),
        ("group", "all", "", "finished"),
    ]
    costs = [json.loads((out / "runs" / c / "result.json").read_text())["final"]["cost"] for c in ("seed=0", "seed=1")]
    assert [float(r["final_cost"]) for r in rows[:2]] == costs
    group = rows[2]
    assert float(group["final_cost"]) == pytest.approx(sum(costs) / 2)  # the median of two
    assert float(group["final_cost_q25"]) == pytest.approx(min(costs) + 0.25 * abs(costs[1] - costs[0]))
    assert group["n"] == "2" and group["finished"] == "2" and group["goal_rate"] == "0.0"
    assert {"goal_on_mujoco", "goal_on_pybullet", "evaluations_to_goal", "wall_time_s_q75"} <= set(group)

    doc = json.loads((out / "summary.json").read_text())
    assert [c["name"] for c in doc["cells"]] == ["seed=0", "seed=1"]
    cell = doc["cells"][1]
    assert cell["grid"] == {"seed": 1} and cell["run_dir"] == "runs/seed=1" and cell["status"] == "finished"
    assert cell["result"] == json.loads((out / "runs" / "seed=1" / "result.json").read_text())
    assert cell["evaluations"]["pybullet"]["path"] == "runs/seed=1/evaluations/pybullet"
    assert doc["transfer"] == {
        "evaluated_on": ["pybullet", "mujoco"],
        "rows": [{"group": "all", "trained_on": ["mujoco"], "goal_rate": {"pybullet": 0.0, "mujoco": 0.0}}],
    }
    assert doc["groups"][0]["final_cost"]["n"] == 2
    md = (out / "summary.md").read_text()
    assert "## Groups: median [25th, 75th percentile] over seeds" in md and "| seed=1 | finished |" in md


def test_a_cell_is_the_run_lccfw_run_makes_of_its_config(study_dir, tmp_path):
    out, _ = study_dir
    alone = tmp_path / "alone"
    res = runner.invoke(app, ["run", *SHORT, "--seed", "1", "--out", str(alone)])
    assert res.exit_code == 0, res.output
    cell = out / "runs" / "seed=1"
    assert (cell / "config.toml").read_text() == (alone / "config.toml").read_text()
    assert (cell / "history.csv").read_text() == (alone / "history.csv").read_text()
    assert result_without_times(cell / "result.json") == result_without_times(alone / "result.json")


def test_rebuilding_the_summary_from_the_run_directories_gives_the_same_files(study_dir):
    out, _ = study_dir
    before = {name: (out / name).read_text() for name in ("summary.csv", "summary.json", "summary.md")}
    for name in before:
        (out / name).unlink()
    res = runner.invoke(app, ["study", str(out), "--summary"])
    assert res.exit_code == 0, res.output
    assert {name: (out / name).read_text() for name in before} == before


def test_running_a_finished_study_again_skips_every_cell(study_dir):
    out, _ = study_dir
    stamps = {p: p.stat().st_mtime_ns for p in (out / "runs").rglob("result.json")}
    outcome = run_study(load_study(out), out)
    assert {n: o.status for n, o in outcome.outcomes.items()} == {"seed=0": "skipped", "seed=1": "skipped"}
    assert {p: p.stat().st_mtime_ns for p in stamps} == stamps


def test_an_interrupted_study_skips_finished_cells_and_continues_the_checkpoint_of_the_others(
    study_dir, tmp_path, monkeypatch
):
    from lccfw.analysis.run_dir import write_config
    from lccfw.core.config_load import dump_config
    from lccfw.learning.checkpoint import Checkpoint
    from lccfw.learning.executors import make_executor
    from lccfw.learning.experiment import Experiment
    from lccfw.learning.runner import ProtocolRunner

    done, _ = study_dir
    out = tmp_path / "again"
    study = load_study(done / "study.toml")
    cells = {c.name: c for c in study.cells()}
    (out / "runs").mkdir(parents=True)
    shutil.copy(done / "study.toml", out / "study.toml")
    shutil.copytree(done / "runs" / "seed=0", out / "runs" / "seed=0")
    # seed=1 interrupted (as Ctrl-C would) in its stage 2, after one of its episodes
    run = out / "runs" / "seed=1"
    run.mkdir()
    experiment = Experiment(study.cell_config(cells["seed=1"]))
    write_config(run, dump_config(experiment.config, experiment.resolved_plugin_options()))
    monkeypatch.setenv("LCCFW_TEST_INTERRUPT_AT", "2")
    with make_executor(experiment, factory="helpers:InterruptingEvaluator") as ex, pytest.raises(KeyboardInterrupt):
        ProtocolRunner(experiment, executor=ex, checkpoint=Checkpoint(run)).run()
    assert Checkpoint(run).exists() and not (run / "result.json").exists()

    outcome = run_study(study, out)
    assert {n: o.status for n, o in outcome.outcomes.items()} == {"seed=0": "skipped", "seed=1": "done"}
    assert (run / "history.csv").read_text() == (done / "runs" / "seed=1" / "history.csv").read_text()
    assert result_without_times(run / "result.json") == result_without_times(done / "runs" / "seed=1" / "result.json")
    assert not Checkpoint(run).exists()


def test_a_cell_another_process_holds_is_left_to_it(study_dir, tmp_path):
    done, _ = study_dir
    out = tmp_path / "busy"
    shutil.copytree(done, out)
    shutil.rmtree(out / "runs" / "seed=1" / "evaluations")  # unfinished: its evaluation is missing
    with RunDirectoryLock(out / "runs" / "seed=1"):
        res = runner.invoke(app, ["study", str(out), "--workers", "1", "--quiet"])
    assert res.exit_code == 1
    assert (
        res.output.splitlines()[-1]
        == f"Error: 1 cell being run by another process; re-run `lccfw study {out}` to try them again"
    )
    assert not (out / "runs" / "seed=1" / "evaluations").exists()
    assert json.loads((out / "summary.json").read_text())["counts"] == {"finished": 1, "failed": 0, "unfinished": 1}


def test_a_failed_cell_is_reported_and_the_other_cells_run_and_are_evaluated(tmp_path):
    out = tmp_path / "out"
    path = write(
        tmp_path,
        BASE + '[grid]\nseed = [0, 1]\n[evaluate.robustness]\nsamples = 2\nmass = 0.05\nbackends = ["mujoco"]\n',
    )
    (out / "runs" / "seed=0" / "checkpoint").mkdir(parents=True)
    shutil.copy(path, out / "study.toml")  # the same study: resumed
    # seed=0 was interrupted, and its checkpoint is damaged since
    study = load_study(path)
    (out / "runs" / "seed=0" / "config.toml").write_text(dump_config(study.cell_config(study.cells()[0]), {}))
    (out / "runs" / "seed=0" / "checkpoint" / "state.json").write_text("{}")
    res = runner.invoke(app, ["study", str(path), "--out", str(out), "--workers", "1", "--quiet"])
    assert res.exit_code == 1, res.output
    assert (
        res.output.splitlines()[-1]
        == f"Error: 1 cell failed (see error in {out / 'summary.md'}); re-run `lccfw study {out}` to try them again"
    )
    assert (out / "runs" / "seed=1" / "result.json").is_file()
    doc = json.loads((out / "summary.json").read_text())
    failed = doc["cells"][0]
    assert failed["status"] == "failed" and failed["result"] is None and failed["error"].startswith("learning: ")
    assert "checkpoint" in failed["error"]
    assert json.loads((out / "runs" / "seed=0" / "error.json").read_text())["message"] == failed["error"]
    assert doc["counts"] == {"finished": 1, "failed": 1, "unfinished": 0}
    rows = list(csv.DictReader(io.StringIO((out / "summary.csv").read_text())))
    assert rows[0]["error"] == failed["error"] and rows[2]["status"] == "failed+finished" and rows[2]["finished"] == "1"
    # the cell that ran was evaluated under perturbations too, as lccfw robustness does
    robustness = json.loads(
        (out / "runs" / "seed=1" / "robustness" / "mass0.05-n2-seed0" / "robustness.json").read_text()
    )
    assert float(rows[1]["robust_goal_rate_on_mujoco"]) == robustness["backends"]["mujoco"]["learned"]["goal_rate"]
    assert doc["cells"][1]["robustness"] == {"mujoco": robustness["backends"]["mujoco"]["learned"]["goal_rate"]}


def test_two_worker_processes_give_the_numbers_of_one(study_dir, tmp_path):
    done, _ = study_dir
    out = tmp_path / "pool"
    res = runner.invoke(
        app,
        ["study", str(done / "study.toml"), "--out", str(out), "--workers", "2", "--executor", "process", "--quiet"],
    )
    assert res.exit_code == 0, res.output
    for cell in ("seed=0", "seed=1"):
        assert (out / "runs" / cell / "history.csv").read_text() == (done / "runs" / cell / "history.csv").read_text()
        assert result_without_times(out / "runs" / cell / "result.json") == result_without_times(
            done / "runs" / cell / "result.json"
        )

    def numbers(path):
        return [
            {k: v for k, v in row.items() if not k.startswith("wall_time_s")} for row in csv.DictReader(path.open())
        ]

    assert numbers(out / "summary.csv") == numbers(done / "summary.csv")


# -- validation: one line, exit code 2, nothing written -------------------------------------------
@pytest.mark.parametrize(
    "text, message",
    [
        (
            BASE.replace("task.duration", "task.durration") + "[grid]\nseed = [0]\n",
            "Error: cell seed=0: invalid configuration: unknown config key 'task.durration' ([base] of {path}) (valid keys here: joints, setpoints, duration, ",
        ),
        (
            BASE + '[grid]\n"backend.name" = ["mujoco", "mujoko"]\n',
            "Error: cell backend.name=mujoko: 'mujoko' is not a registered backend (registered: mujoco, pybullet). Did you mean 'mujoco'?",
        ),
        (
            BASE + '[grid]\n"task.duration" = [0.3, -1]\n',
            "Error: cell task.duration=-1: invalid configuration: task.duration input should be greater than 0, got -1 ([grid] of {path})",
        ),
        (BASE + "[grid]\nseed = []\n", "Error: [grid] seed is an empty list; give at least one value (in {path})"),
        (
            BASE + "[grid]\nseed = 3\n",
            "Error: [grid] seed must be a list of values, got 3 (write seed = [3]) (in {path})",
        ),
        (BASE + "[grid]\nseed = [1, 1]\n", "Error: [grid] seed lists 1 twice (in {path})"),
        (
            BASE + "[grids]\nseed = [1]\n",
            "Error: unknown study table '[grids]' (in {path}) (tables: study, base, grid, evaluate). Did you mean 'grid'?",
        ),
        (
            BASE + '[grid]\n"execution.workers" = [1, 2]\n',
            "Error: [grid] sets 'execution.workers', but how a study's cells run is given on the command line (lccfw study --workers/--executor/--ray-address), and each cell's episodes run serially (in {path})",
        ),
        (
            BASE + '[evaluate]\nbackend = ["mujoco"]\n',
            "Error: unknown key 'backend' in [evaluate] (in {path}) (keys: backends, set, robustness). Did you mean 'backends'?",
        ),
        (
            BASE + '[evaluate]\nbackends = ["pybulet"]\n',
            "Error: 'pybulet' is not a registered backend (registered: mujoco, pybullet). Did you mean 'pybullet'?",
        ),
        (
            BASE + '[evaluate]\nbackends = ["mujoco"]\nset = "task.duration=1"\n',
            'Error: [evaluate] set must be a list of "key=value" strings (e.g. ["task.end_on_fall=false"]), got "task.duration=1" (in {path})',
        ),
        (
            BASE + '[evaluate]\nbackends = ["mujoco"]\nset = ["task.duration"]\n',
            'Error: [evaluate] set expects "key=value" with a dotted key (e.g. "task.end_on_fall=false"), got "task.duration" (in {path})',
        ),
        (
            BASE + '[evaluate]\nbackends = ["mujoco"]\nset = ["backend.name=pybullet"]\n',
            "Error: [evaluate] set cannot set 'backend.name': the engines are [evaluate] backends (in {path})",
        ),
        (
            BASE + '[evaluate]\nset = ["task.duration=1"]\n',
            "Error: [evaluate] set overrides the evaluations of [evaluate] backends, which lists none (in {path})",
        ),
        (
            BASE + '[evaluate]\nbackends = ["mujoco"]\nset = ["task.durration=1"]\n',
            "Error: cell base: its controller cannot be evaluated on mujoco: invalid configuration: unknown config key 'task.durration' (valid keys here: ",
        ),
        (
            BASE + "[evaluate.robustness]\nmass = 1.5\n",
            "Error: [evaluate.robustness] mass must be a fraction in [0, 1): every mass stays > 0, got 1.5 (in {path})",
        ),
        (
            BASE + "[evaluate.robustness]\nsample = 3\n",
            "Error: unknown key 'sample' in [evaluate.robustness] (in {path}) (keys: samples, seed, mass, friction, joint_noise, delay, sensor_noise, push, backends). Did you mean 'samples'?",
        ),
        (
            BASE + "[evaluate.robustness]\ndelay = 100\n",
            "Error: cell base: [evaluate.robustness] delay must be at most the episode's 9 control steps, got 100",
        ),
        ("[base\n", "Error: study file '{path}' is not valid TOML: "),
    ],
)
def test_a_bad_study_is_one_line_exit_code_2_and_no_directory(tmp_path, text, message):
    path = write(tmp_path, text)
    out = tmp_path / "out"
    res = runner.invoke(app, ["study", str(path), "--out", str(out)])
    assert res.exit_code == 2, res.output
    assert res.output.startswith(message.format(path=path)) and res.output.count("\n") == 1, res.output
    assert not out.exists()


def test_a_directory_of_another_study_is_refused_and_left_alone(study_dir, tmp_path):
    done, _ = study_dir
    out = tmp_path / "other"
    shutil.copytree(done, out)
    before = (out / "study.toml").read_text()
    path = write(tmp_path, STUDY.replace("seed = [0, 1]", "seed = [0, 1, 2]"))
    res = runner.invoke(app, ["study", str(path), "--out", str(out), "--workers", "1"])
    assert res.exit_code == 1
    assert res.output == (
        f"Error: --out '{out}' holds a different study (its study.toml has grid.seed = [0, 1], this study [0, 1, 2]); "
        f"choose another --out, or continue that study with: lccfw study {out}\n"
    )
    assert (out / "study.toml").read_text() == before and not (out / "runs" / "seed=2").exists()


def test_a_non_empty_directory_that_is_not_a_study_is_refused(tmp_path):
    (tmp_path / "out").mkdir()
    (tmp_path / "out" / "notes.txt").write_text("mine")
    res = runner.invoke(app, ["study", str(write(tmp_path, STUDY)), "--out", str(tmp_path / "out")])
    assert res.exit_code == 1 and "is a non-empty directory without study.toml" in res.output
    assert [p.name for p in (tmp_path / "out").iterdir()] == ["notes.txt"]


# -- cell names --------------------------------------------------------------------------------
def test_cell_names_are_the_grid_values_in_grid_order():
    study = Study.from_document(
        {"grid": {"seed": [0, 1], "backend": {"name": ["pybullet", "mujoco"]}, "learner.name": ["wp"]}}
    )
    assert [c.name for c in study.cells()] == [
        "seed=0,backend.name=pybullet,learner.name=wp",
        "seed=0,backend.name=mujoco,learner.name=wp",
        "seed=1,backend.name=pybullet,learner.name=wp",
        "seed=1,backend.name=mujoco,learner.name=wp",
    ]
    assert Study.from_document({}).cells()[0].name == "base"


def test_cell_names_that_would_lose_or_share_characters_get_a_hash_of_their_values():
    study = Study.from_document(
        {"grid": {"task.setpoints": [[0.4, 1.5, 1.5], [0.3, 1.5, 1.5]], "robot": ["a/b", "a_b"]}}
    )
    names = [c.name for c in study.cells()]
    assert len(set(names)) == 4 and all("/" not in n and " " not in n for n in names)
    assert names[0].startswith("task.setpoints=_0.4,1.5,1.5_,robot=a_b~") and names[1].startswith(
        "task.setpoints=_0.4,1.5,1.5_,robot=a_b~"
    )
    assert names == [
        c.name
        for c in Study.from_document(
            {"grid": {"task.setpoints": [[0.4, 1.5, 1.5], [0.3, 1.5, 1.5]], "robot": ["a/b", "a_b"]}}
        ).cells()
    ]


def test_a_cell_config_leaves_the_study_unchanged():
    study = Study.from_document(
        {"base": {"controller": {"layer2_options": {}}}, "grid": {"controller.layer2_options.hidden": [8, 16]}}
    )
    configs = [study.cell_document(c) for c in study.cells()]
    assert [c["controller"]["layer2_options"] for c in configs] == [{"hidden": 8}, {"hidden": 16}]
    assert study.base == {"controller": {"layer2_options": {}}}


def test_the_study_file_written_reads_back_as_the_same_study(tmp_path):
    study = load_study(write(tmp_path, STUDY + "[evaluate.robustness]\nsamples = 3\nmass = 0.1\n"))
    import tomli_w

    again = Study.from_document(__import__("tomllib").loads(tomli_w.dumps(study.document())))
    assert again.identity() == study.identity() and again.robustness.name == "mass0.1-n3-seed0"
    with pytest.raises(InvalidConfig, match="format is 2"):
        Study.from_document({"study": {"format": 2}})


def test_the_live_line_says_cells_finished_failed_running_and_the_eta():
    from lccfw.cli._progress import format_study_status
    from lccfw.study.runner import CellProgress, StudyStatus

    s = StudyStatus(
        total=10,
        finished=3,
        failed=1,
        busy=0,
        running={"seed=4": CellProgress(None, True)},
        pending=5,
        elapsed_s=83.0,
        eta_s=296.0,
    )
    assert format_study_status(s) == "study: 3/10 finished, 1 failed, 1 running, 5 pending  elapsed 1:23  ETA ~4:56"


def test_the_docs_study_is_a_valid_study_of_20_cells():
    import re
    from pathlib import Path

    section = (Path(__file__).resolve().parents[1] / "docs" / "studies.md").read_text()
    (text,) = re.findall(r"```toml\n(.*?)```", section, flags=re.S)
    study = Study.from_document(__import__("tomllib").loads(text), source="docs/studies.md")
    configs = study.check(engines=False)
    assert len(configs) == 20 and "seed=0,backend.name=pybullet,learner.name=wp" in configs
    assert "DIR/runs/seed=0,backend.name=pybullet,learner.name=wp/" in section


def test_the_python_api_runs_a_study_and_returns_its_summary(study_dir):
    import lccfw

    out, _ = study_dir
    summary = lccfw.run_study(out, out)  # finished: every cell is read, none run
    assert [(c.name, c.status) for c in summary.cells] == [("seed=0", "finished"), ("seed=1", "finished")]
    assert summary.groups[0].stats("final_cost")["n"] == 2
    with pytest.raises(InvalidConfig, match="unknown study table"):
        lccfw.run_study({"grids": {}}, out)


def test_a_finished_cell_whose_run_has_another_config_is_reported_not_mixed_in(study_dir, tmp_path):
    done, _ = study_dir
    out = tmp_path / "mixed"
    shutil.copytree(done, out)
    config = out / "runs" / "seed=1" / "config.toml"
    config.write_text(config.read_text().replace("fall_penalty_per_s = 100.0", "fall_penalty_per_s = 50.0"))
    res = runner.invoke(app, ["study", str(out), "--workers", "1", "--quiet"])
    assert res.exit_code == 1
    error = json.loads((out / "summary.json").read_text())["cells"][1]["error"]
    assert error == (
        f"checking the cell's run: its run has another config than the study gives this cell (task.fall_penalty_per_s = 50.0 in {config}, "
        f"the study: 100.0); remove {out / 'runs' / 'seed=1'} to run the cell again"
    )


def test_learning_curves_read_the_cost_the_learner_was_told(tmp_path):
    from lccfw.study.summary import _curve

    rows = [
        "evaluation,stage,joint,iteration,role,cost,condition",
        "0,stage1,back_roll,0,current,9.0,aggregate",
        "1,stage2,,0,current,4.0,nominal_engine",
        "1,stage2,,0,current,6.0,pushed",
        "1,stage2,,0,current,5.0,aggregate",
        "2,stage2,,0,plus,7.0,aggregate",
        "3,stage2,,1,current,3.0,aggregate",
        "4,stage2,,1,selected,3.0,aggregate",
    ]
    (tmp_path / "history.csv").write_text("\n".join(rows) + "\n")
    assert _curve(tmp_path) == ([5.0, 3.0], "J(w)")
    (tmp_path / "history.csv").write_text(
        "evaluation,stage,joint,iteration,role,cost\n0,stage2,,0,plus0,2.0\n1,stage2,,0,minus0,4.0\n"
    )
    assert _curve(tmp_path) == ([3.0], "mean J of the iteration's evaluations")
