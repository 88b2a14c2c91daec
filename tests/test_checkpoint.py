"""Checkpoint and resume: a run killed or interrupted mid-way ends with exactly the uninterrupted result."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest
from helpers import claimed_output, doc_block, doc_quote

from lccfw.analysis.run_dir import history_csv
from lccfw.core.config_load import load_config
from lccfw.core.exceptions import CheckpointError, ExecutionError
from lccfw.learning.checkpoint import Checkpoint
from lccfw.learning.executors import make_executor
from lccfw.learning.experiment import Experiment
from lccfw.learning.runner import run_protocol

# long enough to be stopped with seconds to spare (964 MuJoCo episodes of 0.64 s, several s on an idle core)
RUN = ["--backend", "mujoco", "--set", "task.duration=0.64", "--iterations", "120", "--seed", "4"]
VOLATILE = {"wall_time_s", "execution", "versions"}


def lccfw(*args, **kwargs):
    return subprocess.run([sys.executable, "-m", "lccfw", *args], capture_output=True, text=True, **kwargs)


def _default_sigint():
    # a shell without job control starts background commands with SIGINT ignored, and Python
    # then keeps ignoring it: give the child the default, as a terminal's foreground job has
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def start(*args):
    return subprocess.Popen(
        [sys.executable, "-m", "lccfw", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=_default_sigint,
    )


def wait_for_stage(run_dir, stage_index, timeout=120.0):
    """Poll the checkpoint until the run is in learning stage ``stage_index`` (some iterations done)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            state = Checkpoint(run_dir).read_state()
        except CheckpointError:
            state = None
        if state is not None and state.stage_index >= stage_index and state.iteration >= 3:
            return state
        time.sleep(0.01)
    raise AssertionError(f"the run did not reach stage {stage_index} in {timeout} s")


def result_doc(run_dir):
    doc = json.loads((run_dir / "result.json").read_text())
    return {k: v for k, v in doc.items() if k not in VOLATILE}


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "whole"
    proc = lccfw("run", *RUN, "--out", str(out), "--quiet")
    assert proc.returncode == 0, proc.stderr
    return out


def test_a_killed_run_resumed_ends_with_exactly_the_uninterrupted_result(uninterrupted, tmp_path):
    out = tmp_path / "killed"
    proc = start("run", *RUN, "--out", str(out), "--quiet")
    state = wait_for_stage(out, 3)  # in stage 2, after the three stage-1 joints
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (out / "result.json").exists()
    assert state.stage_index == 3
    resumed = lccfw("run", "--resume", str(out))
    assert resumed.returncode == 0, resumed.stderr
    assert "resuming after " in resumed.stderr
    assert (out / "history.csv").read_bytes() == (uninterrupted / "history.csv").read_bytes()
    assert result_doc(out) == result_doc(uninterrupted)
    assert not (out / "checkpoint").exists()


def test_ctrl_c_stops_cleanly_says_how_to_resume_and_resumes_on_two_workers(uninterrupted, tmp_path):
    out = tmp_path / "interrupted"
    proc = start("run", *RUN, "--out", str(out))
    wait_for_stage(out, 1)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    last = stderr.strip().splitlines()[-1]
    claimed = doc_block("docs/running.md", "interrupt-message").strip()  # the line the docs show
    assert claimed_output(claimed, RUN_DIR=out, N=None).fullmatch(last), (claimed, last)
    assert last.startswith("Interrupted after ") and last.endswith(
        f"evaluations; the learning state is saved. To continue, resume with: lccfw run --resume {out}"
    )
    resumed = lccfw("run", "--resume", str(out), "--workers", "2", "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    assert (out / "history.csv").read_bytes() == (uninterrupted / "history.csv").read_bytes()
    assert result_doc(out) == result_doc(uninterrupted)
    assert json.loads((out / "result.json").read_text())["execution"] == "process, 2 workers"


def test_sigterm_stops_like_ctrl_c_and_the_run_resumes_exactly(uninterrupted, tmp_path):
    out = tmp_path / "terminated"
    proc = start("run", *RUN, "--out", str(out), "--workers", "2")
    wait_for_stage(out, 2)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 143, stderr
    assert stderr.strip().splitlines()[-1].startswith("Terminated (SIGTERM) after ")
    resumed = lccfw("run", "--resume", str(out), "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    assert (out / "history.csv").read_bytes() == (uninterrupted / "history.csv").read_bytes()


def test_results_finished_before_a_worker_failure_are_kept_and_reused_on_resume(tmp_path, monkeypatch):
    config = load_config(None, ["backend.name=mujoco", "task.duration=0.32", "protocol.iterations=2"])
    experiment = Experiment(config)
    reference = run_protocol(experiment)
    monkeypatch.setenv("LCCFW_TEST_DIE", "identity")  # stage 2's first episode (W = I) kills every worker
    with make_executor(experiment, kind="process", workers=2, factory="helpers:DyingEvaluator") as ex:
        with pytest.raises(
            ExecutionError, match=r"stage 2, iteration 0, candidate 0 \(current\)' killed its worker twice"
        ) as raised:
            run_protocol(experiment, executor=ex, checkpoint=Checkpoint(tmp_path))
    assert doc_quote("docs/running.md", "episode 'stage 2,") in str(raised.value)  # the message docs/running.md quotes
    state = Checkpoint(tmp_path).read_state()
    assert state.stage_index == 3 and state.iteration == 0
    assert state.history_rows == 15  # the three stage-1 joints: 2 x 2 + 1 selected each
    assert list(state.partial) == [1]  # the perturbed candidate finished in the other worker
    monkeypatch.delenv("LCCFW_TEST_DIE")
    resumed = run_protocol(experiment, checkpoint=Checkpoint(tmp_path), resume=True)
    assert history_csv(resumed.history) == history_csv(reference.history)
    assert resumed.final.cost == reference.final.cost


@pytest.mark.parametrize("at", [2, 6])
def test_an_iteration_interrupted_half_way_resumes_with_the_same_candidates(tmp_path, monkeypatch, at):
    config = load_config(
        None, ["backend.name=mujoco", "task.duration=0.32", "protocol.iterations=4", "protocol.stage1=false"]
    )
    experiment = Experiment(config)
    reference = run_protocol(experiment)
    monkeypatch.setenv("LCCFW_TEST_INTERRUPT_AT", str(at))  # the perturbed candidate of iteration 0 or 2
    with make_executor(experiment, factory="helpers:InterruptingEvaluator") as ex:
        with pytest.raises(KeyboardInterrupt):
            run_protocol(experiment, executor=ex, checkpoint=Checkpoint(tmp_path))
    state = Checkpoint(tmp_path).read_state()
    iteration = at // 2 - 1
    assert (state.iteration, list(state.partial)) == (iteration, [0])  # J(w) finished, J(w + z) did not
    # the saved learner is the one from before that iteration drew its perturbation
    assert (state.learner is None) if iteration == 0 else (state.learner.iteration == iteration)
    resumed = run_protocol(experiment, checkpoint=Checkpoint(tmp_path), resume=True)
    assert history_csv(resumed.history) == history_csv(reference.history)


def test_resuming_with_another_config_is_refused(tmp_path):
    config = load_config(None, ["backend.name=mujoco", "task.duration=0.32", "protocol.iterations=1"])
    experiment = Experiment(config)
    checkpoint = Checkpoint(tmp_path)
    checkpoint.create()
    from lccfw.learning.checkpoint import RunState

    checkpoint.save_state(RunState(config_hash=experiment.config_hash()))
    other = Experiment(load_config(None, ["backend.name=mujoco", "task.duration=0.32", "protocol.iterations=2"]))
    with pytest.raises(
        CheckpointError,
        match=r"is not the config the run started with \(config hash [0-9a-f]{12}, checkpoint [0-9a-f]{12}\)",
    ):
        Checkpoint(tmp_path).load(other.config_hash())
    # the message also says that the resolved defaults count (a newer lccfw's added options do too)
    newer = Experiment(
        load_config(
            None, ["backend.name=mujoco", "task.duration=0.32", "protocol.iterations=1", "backend.cone=elliptic"]
        )
    )
    with pytest.raises(CheckpointError, match=r"resume with the lccfw that started the run$"):
        Checkpoint(tmp_path).load(newer.config_hash())
    # how episodes are executed is not part of the hash: another worker count resumes
    parallel = Experiment(config.model_copy(update={"execution": config.execution.model_copy(update={"workers": 2})}))
    assert parallel.config_hash() == experiment.config_hash()


def test_resume_errors_are_one_line(uninterrupted, tmp_path):
    cases = [
        (
            ["--resume", str(uninterrupted)],
            f"Error: --resume '{uninterrupted}' is a finished run (it has result.json); there is nothing to resume",
        ),
        (["--resume", str(tmp_path)], f"Error: --resume '{tmp_path}' is not a run directory (it has no config.toml)"),
        (
            ["--resume", str(uninterrupted), "--backend", "pybullet", "--seed", "1"],
            "Error: --resume continues a run with its own config; --backend, --seed cannot be given with it "
            "(only --workers, --executor, --ray-address, --quiet and --render)",
        ),
    ]
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "config.toml").write_text((uninterrupted / "config.toml").read_text())
    cases.append(
        (
            ["--resume", str(tmp_path / "old")],
            f"Error: --resume '{tmp_path / 'old'}' has no checkpoint ({tmp_path / 'old' / 'checkpoint' / 'state.json'} is missing)",
        )
    )
    for args, message in cases:
        proc = lccfw("run", *args)
        assert proc.returncode != 0
        assert proc.stderr.strip().splitlines() == [message], proc.stderr


def test_the_checkpoint_state_stays_small_and_the_history_is_an_append_only_log(tmp_path):
    """The history is appended, not rewritten, so a save costs the same late in a run as early."""
    config = load_config(
        None, ["backend.name=mujoco", "task.duration=0.064", "protocol.iterations=30", "protocol.stage1=false"]
    )
    checkpoint = Checkpoint(tmp_path)
    run_protocol(Experiment(config), checkpoint=checkpoint)
    log = (tmp_path / "checkpoint" / "history.log").stat().st_size
    state = (tmp_path / "checkpoint" / "state.json").stat().st_size
    assert state < 4096, state  # learner and counters only
    assert 30 * 2 * 9 * 8 < log < 61 * 2000, log
    assert os.path.getsize(tmp_path / "checkpoint" / "stage-0.json") > 0
