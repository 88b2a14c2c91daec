"""Hostile input, faults and untrusted run directories (issue 14): every case ends in one
``Error:`` line with the right exit code, no traceback, no run directory left behind, and no code
from a file executed. Kill/resume byte-identity lives in test_checkpoint.py."""

from __future__ import annotations

import hashlib
import io
import json
import os
import pickle
import re
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from helpers import claimed_output, doc_quote, fake_distribution, with_plugins
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lccfw.core.config_load import dump_config, load_config
from lccfw.core.datafile import DataError, decode_document, encode_document
from lccfw.core.description import load_description, robot_files_hash
from lccfw.core.exceptions import InvalidConfig, RunDirectoryError, SimulationError
from lccfw.core.lock import RunDirectoryLock
from lccfw.learning.checkpoint import Checkpoint
from lccfw.learning.executors import make_executor
from lccfw.learning.experiment import Experiment
from lccfw.learning.runner import run_protocol
from lccfw.sim.robot import Observation, check_state, divergence_speeds

SMALL = ["backend.name=mujoco", "task.duration=0.32", "protocol.iterations=2"]


def lccfw(*args, cwd=None, env=None, preexec_fn=None):
    env = dict(os.environ, LCCFW_DISABLE_PLUGIN_AUTOLOAD="1") if env is None else dict(env)
    env.pop("LCCFW_DEBUG", None)
    return subprocess.run(
        [sys.executable, "-m", "lccfw", *args],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=300,
        preexec_fn=preexec_fn,
    )


def one_error_line(proc, message, code):
    assert "Traceback" not in proc.stderr, proc.stderr
    assert proc.stderr.strip().splitlines() == [message], proc.stderr
    assert proc.returncode == code, (proc.returncode, proc.stderr)


class Payload:
    """Unpickling this runs ``touch <marker>``: the shape of a hostile pickle."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def hostile_pickle(marker) -> bytes:
    return pickle.dumps(Payload(marker))


def test_the_hostile_payload_really_runs_code_when_unpickled(tmp_path):
    """The payload planted below is live: unpickling it runs a command (so the tests that plant it can fail)."""
    marker = tmp_path / "ran"
    pickle.loads(hostile_pickle(marker))
    assert marker.exists()


def make_interrupted_run(run_dir, overrides=(), at=2):
    """A run directory as `lccfw run` leaves it when stopped in stage 2: config.toml and checkpoint/."""
    config = load_config(None, [*SMALL, *overrides])
    experiment = Experiment(config)
    run_dir.mkdir(parents=True)
    (run_dir / "config.toml").write_text(dump_config(config, experiment.resolved_plugin_options()))
    os.environ["LCCFW_TEST_INTERRUPT_AT"] = str(at)
    try:
        with make_executor(experiment, factory="helpers:InterruptingEvaluator") as ex:
            with pytest.raises(KeyboardInterrupt):
                run_protocol(experiment, executor=ex, checkpoint=Checkpoint(run_dir))
    finally:
        del os.environ["LCCFW_TEST_INTERRUPT_AT"]
    assert Checkpoint(run_dir).read_state().stage_index == 3
    return run_dir


@pytest.fixture(scope="module")
def interrupted(tmp_path_factory):
    return make_interrupted_run(tmp_path_factory.mktemp("runs") / "interrupted")


@pytest.fixture()
def run_copy(interrupted, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(interrupted, out)
    return out


def snapshot(run_dir):
    return {p.relative_to(run_dir): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}


# -- 1. loading a run directory never executes code ------------------------------------------------


def test_a_hostile_state_pickle_is_never_loaded(run_copy, tmp_path):
    marker = tmp_path / "pwned"
    (run_copy / "checkpoint" / "state.json").unlink()
    (run_copy / "checkpoint" / "state.pkl").write_bytes(hostile_pickle(marker))
    proc = lccfw("run", "--resume", str(run_copy))
    one_error_line(
        proc,
        f"Error: the checkpoint in '{run_copy / 'checkpoint'}' is a pickle (state.pkl) of an older lccfw; it is not read, "
        "since loading a pickle can run code: start the run again",
        2,
    )
    assert not marker.exists()


def test_a_hostile_history_log_is_never_unpickled(run_copy, tmp_path):
    marker = tmp_path / "pwned"
    log = run_copy / "checkpoint" / "history.log"
    size = log.stat().st_size
    log.write_bytes(hostile_pickle(marker).ljust(size, b"."))  # same size: only the hash can tell
    proc = lccfw("run", "--resume", str(run_copy))
    one_error_line(
        proc,
        f"Error: the checkpoint in '{run_copy / 'checkpoint'}' is damaged: history.log does not match its hash in state.json",
        2,
    )
    assert not marker.exists()


def test_a_hostile_stage_pickle_beside_the_checkpoint_is_ignored_and_the_run_resumes(run_copy, tmp_path):
    marker = tmp_path / "pwned"
    (run_copy / "checkpoint" / "stage-0.pkl").write_bytes(hostile_pickle(marker))
    proc = lccfw("run", "--resume", str(run_copy), "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert (run_copy / "result.json").is_file() and not (run_copy / "checkpoint").exists()
    assert not marker.exists()


def _npz_with_object_array(marker) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, a0=np.array([Payload(marker)], dtype=object))  # pickled inside the .npy
    return buf.getvalue()


def test_a_hostile_npz_with_a_matching_hash_is_refused_without_unpickling(run_copy, tmp_path):
    """The hash is not a signature: a hostile stage file can carry a matching one. np.load with
    allow_pickle=False still refuses the object array."""
    marker = tmp_path / "pwned"
    ckpt = run_copy / "checkpoint"
    npz = _npz_with_object_array(marker)
    (ckpt / "stage-0.npz").write_bytes(npz)
    doc = json.loads((ckpt / "stage-0.json").read_text())
    tree = json.dumps(doc["content"], sort_keys=True, separators=(",", ":"), allow_nan=False).encode()
    doc["sha256"] = hashlib.sha256(tree + hashlib.sha256(npz).hexdigest().encode()).hexdigest()
    (ckpt / "stage-0.json").write_text(json.dumps(doc))
    proc = lccfw("run", "--resume", str(run_copy))
    one_error_line(
        proc,
        f"Error: the checkpoint in '{ckpt}' is damaged: stage-0.json: not a data-only .npz file "
        "(ValueError: Object arrays cannot be loaded when allow_pickle=False)",
        2,
    )
    assert not marker.exists()
    # the same npz as a run's trajectory.npz: compare and render read it without pickle too
    done = tmp_path / "done"
    proc = lccfw(
        "run", "--backend", "mujoco", "--iterations", "1", "--set", "task.duration=0.32", "--out", str(done), "--quiet"
    )
    assert proc.returncode == 0, proc.stderr
    (done / "trajectory.npz").write_bytes(npz)
    for args in (["compare", str(done)], ["render", str(done)]):
        proc = lccfw(*args)
        assert proc.returncode != 0 and "Traceback" not in proc.stderr, proc.stderr
        assert (
            proc.stderr.strip()
            .splitlines()[-1]
            .startswith(f"Error: '{done / 'trajectory.npz'}' cannot be read: not a data-only .npz file")
        )
    assert not marker.exists()


def test_a_document_can_only_build_lccfw_records(tmp_path):
    data, _ = encode_document("x", {"a": 1})
    doc = json.loads(data)
    for content, message in [
        ({"$record": "os.system", "fields": {}}, "'os.system' is not a record lccfw stores"),
        ({"$array": {"dtype": "|O", "shape": [1], "base64": ""}}, "arrays of dtype object are not data lccfw stores"),
        ({"$float": "1e999"}, "bad non-finite float '1e999'"),
        ({"$call": "print"}, "unknown marker in stored data: ['$call']"),
    ]:
        doc["content"] = content
        doc["sha256"] = hashlib.sha256(json.dumps(content, sort_keys=True, separators=(",", ":")).encode()).hexdigest()
        with pytest.raises(DataError) as err:
            decode_document(json.dumps(doc).encode(), "x")
        assert str(err.value) == message


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=300))
def test_arbitrary_bytes_as_a_document_are_a_data_error_never_anything_else(data):
    with pytest.raises(DataError):
        decode_document(data, "checkpoint-state")


# -- damaged checkpoints ----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("damage", "message"),
    [
        (
            "truncate-state",
            "Error: the checkpoint in '{c}' is damaged: state.json: not a JSON document (JSONDecodeError: ",
        ),
        ("zero-state", "Error: the checkpoint in '{c}' is damaged: state.json: not a JSON document (JSONDecodeError: "),
        (
            "edit-state",
            "Error: the checkpoint in '{c}' is damaged: state.json: its content hash does not match (the file was damaged or edited)",
        ),
        (
            "zero-stage",
            "Error: the checkpoint in '{c}' is damaged: stage-1.json: not a JSON document (JSONDecodeError: ",
        ),
        (
            "truncate-log",
            "Error: the checkpoint in '{c}' is damaged: history.log has 100 bytes, the state expects at least ",
        ),
    ],
)
def test_a_damaged_checkpoint_piece_is_one_line_and_nothing_is_changed(run_copy, damage, message):
    ckpt = run_copy / "checkpoint"
    kind, _, piece = damage.partition("-")
    path = {"state": ckpt / "state.json", "stage": ckpt / "stage-1.json", "log": ckpt / "history.log"}[piece]
    raw = path.read_bytes()
    if kind == "truncate":
        path.write_bytes(raw[:100])
    elif kind == "zero":
        path.write_bytes(b"\0" * len(raw))
    else:
        path.write_bytes(raw.replace(b'"stalled":0', b'"stalled":1'))
        assert path.read_bytes() != raw
    before = snapshot(run_copy)
    proc = lccfw("run", "--resume", str(run_copy))
    assert "Traceback" not in proc.stderr and proc.returncode == 2, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith(message.format(c=ckpt)), line
    assert snapshot(run_copy) == before  # a truncated log is not zero-padded, nothing is cut


def test_editing_the_robot_files_between_a_kill_and_a_resume_is_detected(tmp_path):
    robot = tmp_path / "robot"
    shutil.copytree(load_description("humanoid25").folder, robot, ignore=shutil.ignore_patterns("__pycache__"))
    run_dir = make_interrupted_run(tmp_path / "run", [f"robot='{robot}'"])
    started = robot_files_hash(robot)
    urdf = robot / "humanoid25.urdf"
    urdf.write_text(urdf.read_text() + "<!-- edited -->\n")
    proc = lccfw("run", "--resume", str(run_dir))
    one_error_line(
        proc,
        f"Error: the robot files changed since the run in '{run_dir}' started (robot hash {robot_files_hash(robot)[:12]}, "
        f"checkpoint {started[:12]}); restore them, or start a new run",
        2,
    )


# -- 2. one writer per run directory ------------------------------------------------------------------


def test_a_second_writer_gets_one_line_naming_the_holder(run_copy):
    before = snapshot(run_copy)
    with RunDirectoryLock(run_copy):
        proc = lccfw("run", "--resume", str(run_copy))
        one_error_line(
            proc,
            f"Error: run directory '{run_copy}' is being written by another lccfw process (pid {os.getpid()}); "
            "wait for it to end or stop it, then try again",
            1,
        )
        quoted = doc_quote(
            "docs/running.md", "Error: run directory 'RUN_DIR' is being written"
        )  # as docs/running.md quotes it
        assert claimed_output(quoted, RUN_DIR=run_copy, N=None).match(proc.stderr.strip()), (quoted, proc.stderr)
        assert {k: v for k, v in snapshot(run_copy).items() if k.name != ".lccfw.lock"} == before
    assert not (run_copy / ".lccfw.lock").exists()  # the holder removes it when done


def test_a_resume_while_the_run_goes_on_is_refused_and_the_run_finishes(tmp_path):
    out = tmp_path / "busy"
    env = dict(os.environ, LCCFW_DISABLE_PLUGIN_AUTOLOAD="1")
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "lccfw",
            "run",
            "--backend",
            "mujoco",
            "--set",
            "task.duration=0.32",
            "--iterations",
            "3",
            "--out",
            str(out),
            "--quiet",
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    deadline = time.monotonic() + 120
    while not (out / "checkpoint" / "state.json").exists():
        assert time.monotonic() < deadline and proc.poll() is None, "the run did not start"
        time.sleep(0.05)
    proc.send_signal(signal.SIGSTOP)  # the run holds the lock while the second process tries
    try:
        second = lccfw("run", "--resume", str(out))
    finally:
        proc.send_signal(signal.SIGCONT)
    _, stderr = proc.communicate(timeout=600)
    assert proc.returncode == 0, stderr
    one_error_line(
        second,
        f"Error: run directory '{out}' is being written by another lccfw process (pid {proc.pid}); wait for it to end or stop it, then try again",
        1,
    )
    assert (out / "result.json").is_file() and not (out / ".lccfw.lock").exists()


def test_a_lock_left_by_a_killed_run_does_not_block_the_resume(run_copy):
    (run_copy / ".lccfw.lock").write_text("999999\n")  # its holder is gone: the kernel released the lock
    lock = RunDirectoryLock(run_copy).acquire()
    assert (run_copy / ".lccfw.lock").read_text() == f"{os.getpid()}\n"
    lock.release()


# -- 3. validation before anything is written --------------------------------------------------------

BAD_RUNS = [
    (
        ["--set", "task.duration=inf"],
        "Error: invalid configuration: task.duration must be a finite number in (0, 3600], got inf (from --set task.duration=inf)",
    ),
    (
        ["--set", "task.setpoints=[nan,1.5,1.5]"],
        "Error: invalid configuration: task.setpoints[0] must be a finite number, got nan (from --set task.setpoints=[nan,1.5,1.5])",
    ),
    (
        ["--set", "task.error_weight=inf"],
        "Error: invalid configuration: task.error_weight must be a finite number >= 0, got inf (from --set task.error_weight=inf)",
    ),
    (
        ["--set", "learner.sigma=nan"],
        "Error: invalid configuration: learner.sigma must be a finite number, got nan (from --set learner.sigma=nan)",
    ),
    (
        ["--set", "task.duration=1e9"],
        "Error: invalid configuration: task.duration input should be less than or equal to 3600, got 1000000000.0 (from --set task.duration=1e9)",
    ),
    (
        ["--set", "task.control_dt=0.001", "--set", "task.physics_dt=0.001", "--set", "task.duration=3000"],
        "Error: invalid configuration: task.duration (3000.0 s) is more than 1000000 control periods of 0.001 s; shorten it or lengthen task.control_dt",
    ),
    (
        ["--iterations", "10000000"],
        "Error: invalid configuration: protocol.iterations input should be less than or equal to 1000000, got 10000000 (from --iterations)",
    ),
    (
        ["--seed", str(2**70)],
        f"Error: invalid configuration: seed is {2**70}, outside the integers a config file can hold (-2**63 to 2**63 - 1) (from --seed)",
    ),
    (
        ["--set", "task.setpoints=[0.4,2.5,1.5]"],
        "Error: invalid configuration: task.setpoints[1] is 2.5 rad for joint 'left_hip_pitch', outside its limits [-1.0, 1.8] rad (robot 'humanoid25')",
    ),
    (
        ["--learner", "fd", "--set", "learner.step=[0.1,0.2]"],
        "Error: invalid configuration: learner 'fd' cannot learn the 3 parameters of stage 1 (one joint's layer 1) with controller.layer1 'pid': "
        "learner.step has 2 values, but the parameters being learned have 3: give one step, or one per parameter",
    ),
    (
        ["--learner", "fd", "--set", "learner.step=[0.1,0.2,0.3]"],
        "Error: invalid configuration: learner 'fd' cannot learn the 9 parameters of stage 2 (layer 2) with controller.layer2 'linear': "
        "learner.step has 3 values, but the parameters being learned have 9: give one step, or one per parameter",
    ),
    (
        ["--set", "controller.layer1_options.initial_gains=[-1,0,0]"],
        "Error: invalid configuration: learner 'wp' cannot learn the 3 parameters of stage 1 (one joint's layer 1) with controller.layer1 'pid': "
        "its initial parameters [-1.0, 0.0, 0.0] are not inside its bounds [[0.0, 0.0, 0.0], [inf, inf, inf]]",
    ),
    (
        ["--iterations", "nan"],
        "Error: Invalid value for '--iterations': Input should be a valid integer, unable to parse string as an integer (see '{prog} run --help')",
    ),
    (
        ["--seed", "1.5"],
        "Error: Invalid value for '--seed': Input should be a valid integer, unable to parse string as an integer (see '{prog} run --help')",
    ),
    (["--bogus"], "Error: No such option: --bogus (Possible options: --out) (see '{prog} run --help')"),
]


@pytest.mark.parametrize(("args", "message"), BAD_RUNS, ids=[" ".join(a)[:40] for a, _ in BAD_RUNS])
def test_bad_input_is_one_line_before_anything_is_written(tmp_path, args, message):
    out = tmp_path / "never"
    proc = lccfw("run", "--backend", "mujoco", "--out", str(out), *args)
    one_error_line(proc, message.format(prog="lccfw"), 2)
    assert not out.exists()


FLOAT_KEYS = [
    "task.duration",
    "task.control_dt",
    "task.physics_dt",
    "task.error_weight",
    "task.velocity_weight",
    "task.fall_penalty_per_s",
    "fall.com_height_ratio",
    "fall.max_unsupported_s",
    "protocol.suspension_height",
    "protocol.stage1_target_cost",
    "learner.sigma",
    "learner.eta",
    "learner.delta_max",
]


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(FLOAT_KEYS), value=st.sampled_from(["inf", "-inf", "nan", "+inf"]))
def test_no_non_finite_float_passes_validation_anywhere(key, value):
    with pytest.raises(InvalidConfig) as err:
        load_config(None, [f"{key}={value}"])
    # the key's valid range follows where its model states one: " in (0, 1)", " >= 0"
    assert re.fullmatch(
        rf"invalid configuration: {re.escape(key)} must be a finite number( in [\[(].+, .+[\])]| [<>]=? \S+)?, "
        rf"got {re.escape(str(float(value)))} \(from --set {re.escape(key)}={re.escape(value)}\)",
        str(err.value),
    ), str(err.value)


@settings(max_examples=50, deadline=None)
@given(st.integers(min_value=2**63, max_value=2**300) | st.integers(min_value=-(2**300), max_value=-(2**63) - 1))
def test_no_integer_too_large_for_toml_passes_validation(n):
    with pytest.raises(InvalidConfig) as err:
        load_config(None, [f"learner.directions={n}"])
    assert str(err.value) == (
        f"invalid configuration: learner.directions is {n}, outside the integers a config file can hold (-2**63 to 2**63 - 1) "
        f"(from --set learner.directions={n})"
    )


@settings(max_examples=40, deadline=None)
@given(st.floats(allow_nan=False, allow_infinity=False))
def test_every_finite_set_point_outside_the_joint_limits_is_refused(value):
    limits = load_description("humanoid25").joint("back_roll")
    config = load_config(None, [f"task.setpoints=[{value!r}, 1.5, 1.5]"])
    if limits.lower <= value <= limits.upper:
        Experiment(config)
        return
    with pytest.raises(InvalidConfig) as err:
        Experiment(config)
    assert str(err.value) == (
        f"invalid configuration: task.setpoints[0] is {value} rad for joint 'back_roll', outside its limits [-0.8, 0.8] rad (robot 'humanoid25')"
    )


def test_a_config_that_is_a_directory_or_binary_is_one_line(tmp_path):
    binary = tmp_path / "binary.toml"
    binary.write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe")
    for path, message in [
        (tmp_path, f"Error: config file '{tmp_path}' is a directory, not a TOML file"),
        (binary, f"Error: config file '{binary}' is not TOML: it is not UTF-8 text (byte 0)"),
    ]:
        out = tmp_path / "never"
        one_error_line(lccfw("run", "--config", str(path), "--out", str(out)), message, 2)
        assert not out.exists()


def _edit(path, old, new):
    text = path.read_text()
    assert old in text
    path.write_text(text.replace(old, new, 1))


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (
            lambda r: (r / "robot.toml").write_bytes(b"\xff\x00"),
            "Error: {r}/robot.toml is not valid TOML: 'utf-8' codec can't decode byte 0xff in position 0: invalid start byte",
        ),
        (lambda r: (r / "robot.toml").write_text('name = "x"\n'), "Error: {r}/robot.toml: missing key 'urdf'"),
        (
            lambda r: _edit(r / "robot.toml", "[sole]", "[soles]"),
            "Error: {r}/robot.toml: missing key 'sole' (a [sole] table with center = [x, y, z]",
        ),
        (
            lambda r: _edit(r / "robot.toml", "center = [0.015, 0.0, -0.035]", "center = [0.015, 0.0]"),
            "Error: {r}/robot.toml: sole.center must be a list of 3 finite numbers, got [0.015, 0.0]",
        ),
        (
            lambda r: _edit(r / "robot.toml", 'urdf = "humanoid25.urdf"', 'urdf = "h25.urdf"'),
            "Error: {r}/robot.toml: urdf = 'h25.urdf', but {r}/h25.urdf does not exist",
        ),
        (
            lambda r: (r / "humanoid25.urdf").write_text("<robot><link"),
            "Error: {r}/humanoid25.urdf is not well-formed XML: unclosed token: line 1, column 7",
        ),
        (
            lambda r: _edit(r / "humanoid25.urdf", '<mass value="', '<mass value="-'),
            "Error: {r}/humanoid25.urdf: link 'pelvis' has mass -",
        ),
        (
            lambda r: _edit(r / "humanoid25.urdf", '<parent link="pelvis"/>', ""),
            "Error: {r}/humanoid25.urdf: joint 'back_roll' has no <parent>",
        ),
        (
            lambda r: _edit(r / "humanoid25.urdf", 'effort="10"', 'effort="ten"'),
            "Error: {r}/humanoid25.urdf: joint 'back_roll' has effort='ten', not a number",
        ),
    ],
)
def test_broken_robot_files_are_one_line_before_anything_is_written(tmp_path, edit, message):
    """Each names the file and what is wrong in it."""
    robot = tmp_path / "robot"
    shutil.copytree(load_description("humanoid25").folder, robot, ignore=shutil.ignore_patterns("__pycache__"))
    edit(robot)
    out = tmp_path / "never"
    proc = lccfw("run", "--backend", "mujoco", "--set", f"robot='{robot}'", "--out", str(out))
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith(message.format(r=robot)), line
    assert not out.exists()


# -- 4. divergence is never silent ----------------------------------------------------------------------


def test_a_blown_up_simulation_is_flagged_in_history_summary_and_result(tmp_path):
    out = tmp_path / "blowup"
    proc = lccfw(
        "run",
        "--backend",
        "mujoco",
        "--iterations",
        "1",
        "--set",
        "task.duration=2",
        "--set",
        "task.physics_dt=0.2",
        "--set",
        "task.control_dt=0.2",
        "--out",
        str(out),
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    result = json.loads((out / "result.json").read_text())
    assert result["baseline"]["diverged"] and result["final"]["diverged"]
    assert result["diverged_evaluations"] == result["evaluations"] == 12
    header, *rows = (out / "history.csv").read_text().splitlines()
    assert header.split(",")[-2:] == ["diverged", "condition"] and all(
        r.split(",")[-2:] == ["1", "nominal"] for r in rows
    )
    loud = f"Warning: the baseline episode (W = I) DIVERGED: {result['baseline']['diverged']}; its numbers are those of a fall, not of physics"
    assert loud in proc.stderr.splitlines() and loud in proc.stdout.splitlines()
    assert (
        "Warning: 12 of 12 learning evaluations diverged in the engine (column 'diverged' of history.csv)"
        in proc.stderr
    )
    assert "diverged (engine blow-up)                 yes         yes" in proc.stdout


def _obs(**kw):
    n = len(load_description("humanoid25").joints)
    base = dict(
        time=0.5,
        q=np.zeros(n),
        dq=np.zeros(n),
        base_position=np.array([0.0, 0.0, 0.8]),
        base_quat_xyzw=np.array([0, 0, 0, 1.0]),
        contacts=frozenset(),
    )
    base.update(kw)
    return Observation(**base)


@pytest.mark.parametrize(
    ("obs", "message"),
    [
        (dict(q=np.full(25, np.nan)), "the state became non-finite at t=0.500 s"),
        (
            dict(dq=np.r_[np.zeros(24), 500.0]),
            "a joint moved at 500 rad/s at t=0.500 s, far beyond its limit (blow-up threshold 120 rad/s)",
        ),
        (
            dict(base_position=np.array([2.1e4, 0.0, 0.8])),
            "the base left the world's bounding box at t=0.500 s (position [2.1e+04, 0, 0.8] m; |x|, |y| <= 100 m, -1 <= z <= 100 m)",
        ),
        (
            dict(base_position=np.array([0.0, 0.0, -3.0])),
            "the base left the world's bounding box at t=0.500 s (position [0, 0, -3] m; |x|, |y| <= 100 m, -1 <= z <= 100 m)",
        ),
    ],
)
def test_physically_absurd_states_are_simulation_errors(obs, message):
    speeds = divergence_speeds(load_description("humanoid25"))
    with pytest.raises(SimulationError) as err:
        check_state(_obs(**obs), speeds)
    assert str(err.value) == message
    check_state(_obs(dq=np.full(25, 30.0)), speeds)  # fast, but physics: no error


# -- 5. other failures: one line each --------------------------------------------------------------------


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "finished"
    proc = lccfw(
        "run", "--backend", "mujoco", "--iterations", "1", "--set", "task.duration=0.32", "--out", str(out), "--quiet"
    )
    assert proc.returncode == 0, proc.stderr
    return out


def test_output_files_honour_the_umask(tmp_path):
    for mask, mode in ((0o022, 0o644), (0o077, 0o600)):
        out = tmp_path / f"u{mask:o}"
        proc = lccfw(
            "run",
            "--backend",
            "mujoco",
            "--iterations",
            "1",
            "--set",
            "task.duration=0.32",
            "--out",
            str(out),
            "--quiet",
            preexec_fn=lambda mask=mask: os.umask(mask),
        )
        assert proc.returncode == 0, proc.stderr
        for name in ("config.toml", "history.csv", "result.json", "trajectory.npz"):
            assert (out / name).stat().st_mode & 0o777 == mode, (name, oct(mask))


@pytest.mark.parametrize(
    ("doc", "message"),
    [
        ("[]", "Error: '{p}' is not a run record: it holds a JSON list, not an object"),
        (
            '{"kind": "run"}',
            "Error: '{p}' is not a complete run record: it lacks backend, learner, controller, robot, seed, task_joints, layer2_params, baseline, final, evaluations",
        ),
        ("\0\0\0", "Error: '{p}' is not valid JSON: Expecting value: line 1 column 1 (char 0)"),
    ],
)
def test_evaluate_and_compare_on_a_bad_result_json_are_one_line_and_leave_nothing(finished, tmp_path, doc, message):
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    (run / "result.json").write_text(doc)
    for args in (["evaluate", str(run), "--backend", "mujoco"], ["compare", str(run)]):
        proc = lccfw(*args, cwd=tmp_path)
        one_error_line(proc, message.format(p=run / "result.json"), 1)
    assert not (run / "evaluations").exists() and not (tmp_path / "compare.png").exists()


def test_compare_on_a_truncated_npz_and_into_a_missing_folder_are_one_line(finished, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    proc = lccfw("compare", str(run), "--plot", str(tmp_path / "no" / "such" / "dir.png"))
    one_error_line(
        proc, f"Error: cannot write the plot '{tmp_path / 'no' / 'such' / 'dir.png'}': No such file or directory", 1
    )
    npz = run / "trajectory.npz"
    npz.write_bytes(npz.read_bytes()[:200])
    proc = lccfw("compare", str(run))
    assert proc.returncode == 1 and "Traceback" not in proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith(f"Error: '{npz}' cannot be read: not a data-only .npz file ("), line


def test_evaluate_into_an_unwritable_place_is_one_line_and_leaves_nothing(finished, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(finished, run)
    (run / "evaluations").write_text("a file where the folder goes")
    proc = lccfw("evaluate", str(run), "--backend", "mujoco")
    one_error_line(
        proc, f"Error: cannot create evaluation directory '{run / 'evaluations' / 'mujoco'}': Not a directory", 1
    )
    assert (run / "evaluations").read_text() == "a file where the folder goes"


def test_a_failed_evaluation_leaves_no_partial_directory(finished, tmp_path, monkeypatch):
    from lccfw.analysis import evaluate

    run = tmp_path / "run"
    shutil.copytree(finished, run)

    def full_disk(path, **arrays):
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(evaluate, "atomic_save_npz", full_disk)
    with pytest.raises(RunDirectoryError) as err:
        evaluate.evaluate_run(run, backend="mujoco")
    assert (
        str(err.value)
        == f"cannot write the evaluation into '{run / 'evaluations' / 'mujoco'}': No space left on device"
    )
    assert not (run / "evaluations").exists()  # the next evaluation is evaluations/mujoco again, not mujoco-2


def test_render_into_an_unwritable_place_and_an_oversized_frame_are_one_line(finished, tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    proc = lccfw("render", str(finished), "--out", str(blocker / "renders"))
    one_error_line(proc, f"Error: cannot create the folder for the images '{blocker / 'renders'}': Not a directory", 1)
    proc = lccfw("render", str(finished), "--width", "100000")
    one_error_line(proc, "Error: --width and --height must be at most 4096 pixels, got 100000 x 240", 2)


def test_a_full_disk_mid_run_is_one_line_with_the_resume_command_and_the_run_resumes_exactly(tmp_path):
    """`ulimit -f`: the history log cannot grow past the limit; the run stops with the state saved."""
    import resource

    args = ["--backend", "mujoco", "--set", "task.duration=0.32", "--iterations", "6", "--seed", "2", "--quiet"]
    whole = tmp_path / "whole"
    assert lccfw("run", *args, "--out", str(whole)).returncode == 0
    out = tmp_path / "limited"

    def limit():
        resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, resource.RLIM_INFINITY))

    proc = lccfw("run", *args, "--out", str(out), preexec_fn=limit)
    assert proc.returncode == 1 and "Traceback" not in proc.stderr, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith("Error: cannot write ") and ": File too large; the learning state is saved after " in line, (
        line
    )
    assert line.endswith(
        f" evaluations. To continue, free space (or fix the cause), then resume with: lccfw run --resume {out}"
    ), line
    resumed = lccfw("run", "--resume", str(out), "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    assert (out / "history.csv").read_bytes() == (whole / "history.csv").read_bytes()


def _loaded(pid, library):
    try:
        with open(f"/proc/{pid}/maps") as f:
            return library in f.read()
    except OSError:
        return False


@pytest.mark.skipif(not os.path.exists("/proc/self/maps"), reason="needs /proc to see the start-up phase")
def test_ctrl_c_during_start_up_is_one_line_without_a_traceback(tmp_path):
    env = dict(os.environ, LCCFW_DISABLE_PLUGIN_AUTOLOAD="1")
    out = tmp_path / "never"
    proc = subprocess.Popen(
        [sys.executable, "-m", "lccfw", "run", "--backend", "mujoco", "--out", str(out)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.monotonic() + 120
    while not _loaded(proc.pid, "pinocchio"):  # the run command is importing its heavy libraries
        assert time.monotonic() < deadline and proc.poll() is None, proc.communicate()[1]
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=120)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr
    lines = stderr.strip().splitlines()
    assert lines == ["Interrupted."] or (len(lines) == 1 and lines[0].startswith("Interrupted after ")), stderr
    if lines == ["Interrupted."]:
        assert not out.exists()


# -- plugins that exit or register garbage ------------------------------------------------------------------


def test_plugins_that_exit_or_register_a_non_class_are_skipped_or_refused_with_one_line(tmp_path):
    fake_distribution(
        tmp_path,
        "lccfw-exiter",
        "0.1.0",
        "exiter",
        "lccfw_exiter",
        """
        import sys
        sys.exit(7)
        """,
    )
    fake_distribution(
        tmp_path,
        "lccfw-hookexit",
        "0.1.0",
        "hookexit",
        "lccfw_hookexit",
        """
        import sys
        import lccfw

        @lccfw.hookimpl
        def lccfw_register_learners():
            sys.exit(8)
        """,
    )
    fake_distribution(
        tmp_path,
        "lccfw-nonclass",
        "0.1.0",
        "nonclass",
        "lccfw_nonclass",
        """
        import lccfw

        @lccfw.hookimpl
        def lccfw_register_learners():
            return {"notaclass": "os:getcwd"}
        """,
    )
    env = with_plugins(tmp_path)
    proc = lccfw("plugins", env=env)
    assert proc.returncode == 0, proc.stderr
    assert (
        "plugin 'exiter' (lccfw-exiter 0.1.0) was skipped: importing 'lccfw_exiter' failed: SystemExit: 7"
        in proc.stdout
    )
    assert (
        "plugin 'hookexit' (lccfw-hookexit 0.1.0) was skipped: lccfw_register_learners raised SystemExit: 8"
        in proc.stdout
    )
    out = tmp_path / "never"
    proc = lccfw("run", "--learner", "notaclass", "--out", str(out), env=env)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr and not out.exists()
    assert proc.stderr.strip().splitlines() == [
        "Error: learner 'notaclass' (from lccfw-nonclass 0.1.0) is <built-in function getcwd>, not a subclass of lccfw.learner.Learner"
    ]
