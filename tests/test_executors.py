"""Executors: serial, process pool and Ray give the same numbers, and survive a dying worker."""

import hashlib
import json
import os

import numpy as np
import pytest
from helpers import episode_digest

from lccfw.analysis.run_dir import history_csv
from lccfw.core.config_load import load_config
from lccfw.core.exceptions import ExecutionError, InvalidConfig
from lccfw.core.records import EpisodeSpec, Job
from lccfw.learning.executors import make_executor
from lccfw.learning.experiment import Experiment
from lccfw.learning.runner import run_protocol

TINY = ["task.duration=0.32", "protocol.iterations=2"]


def history_hash(result):
    return hashlib.sha256(history_csv(result.history).encode()).hexdigest()


@pytest.mark.parametrize("backend", ["mujoco", "pybullet"])
def test_serial_process_pool_and_ray_give_bit_identical_histories(backend):
    experiment = Experiment(load_config(None, TINY + [f"backend.name={backend}", "seed=3"]))
    hashes = {}
    finals = {}
    for kind, workers in (("serial", None), ("process", 1), ("process", 2), ("ray", 2)):
        with make_executor(experiment, kind=kind, workers=workers) as ex:
            result = run_protocol(experiment, executor=ex)
        hashes[(kind, workers)] = history_hash(result)
        finals[(kind, workers)] = result.final.trajectory.q
        assert result.execution == ex.describe()
    assert len(set(hashes.values())) == 1, hashes
    for q in finals.values():
        np.testing.assert_array_equal(q, finals[("serial", None)])
    assert len(result.history) == 3 * (2 * 2 + 1) + (2 * 2 + 1)


def test_an_episode_gives_the_same_result_alone_and_in_a_batch_on_any_worker():
    experiment = Experiment(load_config(None, TINY + ["backend.name=mujoco"]))
    spec = EpisodeSpec("stage2", experiment.task.joints, fixed_base=False, pid_gains=(0.5, 0, 0) * 3, coordination=True)
    rng = np.random.default_rng(0)
    xs = [np.eye(3).ravel() + rng.normal(0, 0.05, 9) for _ in range(5)]
    with make_executor(experiment, kind="process", workers=2) as ex:
        batch = ex.run([Job(spec, x) for x in xs])
        alone = [ex.run([Job(spec, x)])[0] for x in reversed(xs)][::-1]
    with make_executor(experiment) as serial:
        reference = serial.run([Job(spec, x) for x in xs])
    assert [r.cost for r in batch] == [r.cost for r in alone] == [r.cost for r in reference]


def test_ray_batches_episodes_per_remote_call_and_gives_the_serial_results():
    experiment = Experiment(load_config(None, TINY + ["backend.name=mujoco"]))
    spec = EpisodeSpec("stage2", experiment.task.joints, fixed_base=False, pid_gains=(0.5, 0, 0) * 3, coordination=True)
    rng = np.random.default_rng(1)
    jobs = [Job(spec, np.eye(3).ravel() + rng.normal(0, 0.3, 9), record=k % 3 == 0) for k in range(10)]
    with make_executor(experiment, kind="ray", workers=2) as ex:
        batched = ex.run(jobs)
        calls = ex.remote_calls
    with make_executor(experiment) as serial:
        reference = serial.run(jobs)
    assert calls == 4  # batches of ceil(10 / (2 workers * 2)) = 3 episodes
    assert [episode_digest(r) for r in batched] == [episode_digest(r) for r in reference]
    assert len({r.cost for r in reference}) == len(jobs)


def test_a_worker_that_dies_is_replaced_and_its_episode_run_again(tmp_path, monkeypatch):
    monkeypatch.setenv("LCCFW_TEST_DIE", f"once:{tmp_path / 'died'}")
    experiment = Experiment(load_config(None, TINY + ["backend.name=mujoco"]))
    notes = []
    with make_executor(
        experiment, kind="process", workers=2, notify=notes.append, factory="helpers:DyingEvaluator"
    ) as ex:
        result = run_protocol(experiment, executor=ex)
        pids_after = ex.pids
    assert (tmp_path / "died").exists()
    assert (
        len(notes) == 1 and "died (exit code 3) during episode 'stage 1 back_roll, iteration 0, candidate" in notes[0]
    )
    assert "restarted it, running the episode again" in notes[0]
    assert all(pid is not None for pid in pids_after)
    reference = run_protocol(experiment)
    assert history_hash(result) == history_hash(reference)


def test_an_episode_that_kills_its_worker_twice_is_an_error_naming_it(monkeypatch):
    monkeypatch.setenv("LCCFW_TEST_DIE", "identity")
    experiment = Experiment(load_config(None, TINY + ["backend.name=mujoco", "protocol.stage1=false"]))
    with make_executor(experiment, kind="process", workers=2, factory="helpers:DyingEvaluator") as ex:
        with pytest.raises(ExecutionError) as err:
            run_protocol(experiment, executor=ex)
    assert str(err.value) == (
        "episode 'stage 2, iteration 0, candidate 0 (current)' killed its worker twice (last exit code 4); "
        "the finished episodes are kept"
    )


def test_a_ray_worker_that_dies_is_replaced_and_its_episode_run_again(tmp_path, monkeypatch):
    monkeypatch.setenv("LCCFW_TEST_DIE", f"once:{tmp_path / 'died'}")
    experiment = Experiment(load_config(None, TINY + ["backend.name=mujoco", "protocol.stage1=false"]))
    notes = []
    with make_executor(experiment, kind="ray", workers=2, notify=notes.append, factory="helpers:DyingEvaluator") as ex:
        result = run_protocol(experiment, executor=ex)
    assert (tmp_path / "died").exists()
    assert len(notes) == 1 and notes[0].startswith("Ray worker ") and "; restarted it, running " in notes[0]
    assert history_hash(result) == history_hash(run_protocol(experiment))


def test_a_worker_that_cannot_build_its_simulator_is_reported_not_retried():
    experiment = Experiment(load_config(None, TINY + ["backend.name=mujoco"]))
    spec = EpisodeSpec("stage1", ("back_roll",), fixed_base=False)
    with make_executor(experiment, kind="process", workers=1, factory="helpers:no_such_factory") as ex:
        with pytest.raises(
            ExecutionError, match=r"^worker 0 could not build its simulator: AttributeError: .*no_such_factory"
        ):
            ex.run([Job(spec, np.array([0.5, 0.0, 0.0]))])


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"kind": "threads"}, "'threads' is not an executor (executors: serial, process, ray)."),
        ({"kind": "proces"}, "'proces' is not an executor (executors: serial, process, ray). Did you mean 'process'?"),
        ({"kind": "process", "workers": 0}, "--workers must be >= 1, got 0"),
        (
            {"kind": "serial", "workers": 2},
            "the serial executor runs 1 worker, got --workers 2; use --executor process",
        ),
        (
            {"kind": "process", "address": "auto"},
            "a Ray address ('auto') needs the ray executor (--executor ray), not 'process'",
        ),
    ],
)
def test_bad_executor_choices_are_clear_errors(kwargs, message):
    experiment = Experiment(load_config(None, TINY))
    with pytest.raises(InvalidConfig) as err:
        make_executor(experiment, **kwargs)
    assert str(err.value) == message


def test_the_ray_executor_connects_to_an_existing_cluster_given_its_address(tmp_path):
    import contextlib
    import secrets
    import shutil
    import signal
    import socket
    import subprocess
    import sys
    import tempfile
    import time
    from pathlib import Path

    ray_cli = Path(sys.executable).with_name("ray")
    assert ray_cli.exists(), "the test extra installs Ray"
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    # Ray >= 2.59 authenticates with a token: the cluster and this client share one
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    env.update(RAY_AUTH_MODE="token", RAY_AUTH_TOKEN=secrets.token_hex(32))
    ray_tmp = tempfile.mkdtemp(prefix="lccfw-ray-", dir="/tmp")  # short: Ray's socket paths have a length limit
    # --block keeps the head node in this process group, so the test stops exactly this cluster
    # (`ray stop` would stop every Ray on the machine)
    head = subprocess.Popen(
        [
            str(ray_cli),
            "start",
            "--head",
            "--block",
            f"--port={port}",
            "--num-cpus=2",
            "--include-dashboard=false",
            "--disable-usage-stats",
            f"--temp-dir={ray_tmp}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env=env,
        start_new_session=True,
    )
    try:
        deadline = time.monotonic() + 120
        while (
            subprocess.run(
                [str(ray_cli), "status", f"--address=127.0.0.1:{port}"], capture_output=True, env=env
            ).returncode
            != 0
        ):
            assert head.poll() is None and time.monotonic() < deadline, "the Ray head node did not start"
            time.sleep(1)
        args = ["--backend", "mujoco", "--set", "task.duration=0.32", "--iterations", "1", "--quiet"]
        remote = subprocess.run(
            [
                sys.executable,
                "-m",
                "lccfw",
                "run",
                *args,
                "--executor",
                "ray",
                "--ray-address",
                f"127.0.0.1:{port}",
                "--out",
                str(tmp_path / "on-ray"),
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        assert remote.returncode == 0, remote.stderr
        local = subprocess.run(
            [sys.executable, "-m", "lccfw", "run", *args, "--out", str(tmp_path / "serial")],
            capture_output=True,
            text=True,
            env=env,
        )
        assert local.returncode == 0, local.stderr
        assert (tmp_path / "on-ray" / "history.csv").read_bytes() == (tmp_path / "serial" / "history.csv").read_bytes()
        doc = json.loads((tmp_path / "on-ray" / "result.json").read_text())
        assert doc["execution"] == f"ray (cluster 127.0.0.1:{port}), 2 workers"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(head.pid, signal.SIGTERM)
        try:
            head.wait(timeout=60)
        except subprocess.TimeoutExpired:
            os.killpg(head.pid, signal.SIGKILL)
            head.wait()
        shutil.rmtree(ray_tmp, ignore_errors=True)


def test_only_the_ray_executor_imports_ray():
    import subprocess
    import sys

    code = "import sys, lccfw.learning.executors, lccfw.learning.executors.process; print('ray' in sys.modules)"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "False"


def test_without_ray_the_ray_executor_says_how_to_install_it(tmp_path):
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['ray'] = None\n"  # as if Ray were not installed
        "from lccfw.cli import main\n"
        f"sys.argv = ['lccfw', 'run', '--backend', 'mujoco', '--executor', 'ray', '--out', {str(tmp_path / 'run')!r}]\n"
        "main()\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert proc.returncode == 1
    assert proc.stderr.strip().splitlines() == [
        "Error: the ray executor needs Ray, which is not installed (import of ray halted; None in sys.modules); "
        "install it with: pip install 'lccfw[ray]'"
    ]
    assert not (tmp_path / "run").exists()
