"""Re-run a learned controller on another backend (train on one engine, test on the other).

An evaluation reads a finished run directory (its ``config.toml`` and ``result.json``), swaps the
backend, and evaluates the run's two controllers, the learned PIDs with the initial coordination
(baseline, W = I) and with the learned coordination (final), on the same task. It writes an
evaluation record into ``RUN_DIR/evaluations/<backend>[-k]/`` and never touches the run's files.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lccfw.analysis.run_dir import (
    RESULT_FILE,
    episode_summary,
    library_versions,
    plugins_record,
    trajectory_arrays,
    write_config,
)
from lccfw.core.config_load import dump_config, load_config
from lccfw.core.exceptions import InvalidConfig, LccfwError, RunDirectoryError
from lccfw.core.io import atomic_save_npz, atomic_write_json
from lccfw.core.records import EpisodeResult, EpisodeSpec
from lccfw.learning.evaluator import Evaluator
from lccfw.learning.experiment import Experiment

__all__ = ["EvaluationRecord", "load_run", "layer1_params", "evaluate_episodes", "evaluate_run"]


@dataclass(frozen=True)
class EvaluationRecord:
    """An evaluation written to RUN_DIR/evaluations/<backend>/ and what it measured."""

    out: Path
    experiment: Experiment
    baseline: EpisodeResult
    final: EpisodeResult
    document: dict[str, Any]


def load_run(run_dir: Path) -> dict[str, Any]:
    """The result document of a finished run (clear errors for anything else)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise RunDirectoryError(f"'{run_dir}' is not a run directory")
    path = run_dir / RESULT_FILE
    if not path.is_file():
        raise RunDirectoryError(f"'{run_dir}' has no {RESULT_FILE}: it is not a finished run")
    try:
        doc = json.loads(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise RunDirectoryError(f"'{path}' cannot be read: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise RunDirectoryError(f"'{path}' is not valid JSON: {exc}") from None
    if not isinstance(doc, dict):
        raise RunDirectoryError(f"'{path}' is not a run record: it holds a JSON {type(doc).__name__}, not an object")
    return doc


#: the keys of result.json that evaluate and compare read
RUN_KEYS = (
    "kind",
    "backend",
    "learner",
    "controller",
    "robot",
    "seed",
    "task_joints",
    "layer2_params",
    "baseline",
    "final",
    "evaluations",
)


def require_keys(doc: dict[str, Any], path: Path, keys: tuple[str, ...] = RUN_KEYS) -> None:
    missing = [k for k in keys if k not in doc]
    if missing:
        raise RunDirectoryError(f"'{path}' is not a complete run record: it lacks {', '.join(missing)}")


def layer1_params(doc: dict[str, Any], joints: tuple[str, ...] | list[str]) -> np.ndarray:
    """A run's learned layer-1 parameters of ``joints``, concatenated in that order (what
    ``EpisodeSpec.pid_gains`` takes), for any layer-1 family; records written before
    ``layer1_params`` existed have PID gains only."""
    if "layer1_params" in doc:
        return np.concatenate([np.asarray(doc["layer1_params"][j], dtype=float) for j in joints])
    return np.array([doc["pid_gains"][j][k] for j in joints for k in ("kp", "kd", "ki")], dtype=float)


def check_task_joints(source: dict[str, Any], experiment: Experiment) -> None:
    """:class:`InvalidConfig` when the run's task joints are not the experiment's."""
    joints = list(experiment.task.joints)
    if joints != source["task_joints"]:
        raise InvalidConfig(f"the run's task joints {source['task_joints']} differ from the config's {joints}")


def learned_params(source: dict[str, Any], experiment: Experiment, result_file: Path) -> tuple[np.ndarray, np.ndarray]:
    """The run's learned layer-1 and layer-2 parameters, checked by building the learned
    controller of ``experiment`` with them (:class:`RunDirectoryError` naming ``result_file``)."""
    joints = experiment.task.joints
    try:
        pid = layer1_params(source, joints)
        w = np.asarray(source["layer2_params"], dtype=float)
        experiment.build_controller(EpisodeSpec("final", joints, False, tuple(pid.tolist()), True), w)  # shapes checked
    except (KeyError, TypeError, ValueError) as exc:
        if isinstance(exc, LccfwError):
            raise RunDirectoryError(f"'{result_file}' does not hold parameters this config can use: {exc}") from None
        cause = f"it lacks {exc}" if isinstance(exc, KeyError) else f"{type(exc).__name__}: {exc}"
        raise RunDirectoryError(f"'{result_file}' is not a run record lccfw can evaluate: {cause}") from None
    return pid, w


def _evaluation_dir(run_dir: Path, backend: str) -> Path:
    root = run_dir / "evaluations"
    out = root / backend
    k = 2
    while out.exists():
        out = root / f"{backend}-{k}"
        k += 1
    return out


@dataclass(frozen=True)
class _Prepared:
    run_dir: Path
    source: dict[str, Any]
    config: Any
    experiment: Experiment
    pid: np.ndarray
    w: np.ndarray


def _prepare(run_dir: Path, backend: str | None, overrides: list[str] | tuple[str, ...]) -> _Prepared:
    """Read a finished run and build the experiment that evaluates it on ``backend`` (None: the
    run's own). The run's learner is not loaded: evaluating never needs it."""
    run_dir = Path(run_dir)
    source = load_run(run_dir)
    if source.get("kind") == "evaluation":
        raise InvalidConfig(
            f"'{run_dir}' is an evaluation record; evaluate the run it came from ({source.get('source_run')})"
        )
    require_keys(source, run_dir / RESULT_FILE)
    # the training engine's options in the run's config do not carry over to another engine
    config = load_config(run_dir / "config.toml", list(overrides), cli={"backend.name": backend})
    experiment = Experiment(config, learner=False)
    check_task_joints(source, experiment)
    pid, w = learned_params(source, experiment, run_dir / RESULT_FILE)
    experiment.check_engine()
    return _Prepared(run_dir, source, config, experiment, pid, w)


def evaluate_episodes(
    run_dir: Path,
    *,
    backend: str | None = None,
    overrides: list[str] | tuple[str, ...] = (),
    record: bool = False,
    progress=lambda msg: None,
) -> tuple[Experiment, EpisodeResult, EpisodeResult]:
    """Run a finished run's two controllers (its learned layer 1 with the initial coordination,
    W = I, and with the learned one) on ``backend`` with the run's config and ``overrides``;
    return ``(experiment, baseline, final)``. Writes nothing."""
    prep = _prepare(run_dir, backend, overrides)
    baseline, final = _episodes(prep, record, progress)
    return prep.experiment, baseline, final


def _episodes(prep: _Prepared, record: bool, progress: Any) -> tuple[EpisodeResult, EpisodeResult]:
    experiment = prep.experiment
    joints = experiment.task.joints
    name = prep.config.backend.name
    evaluator = Evaluator(experiment)
    try:
        spec = EpisodeSpec("baseline", joints, fixed_base=False, pid_gains=tuple(prep.pid.tolist()), coordination=True)
        progress(f"baseline (initial coordination) on {name}")
        baseline = evaluator(spec, experiment.initial_layer2_params(), record=record)
        progress(f"final (learned coordination) on {name}")
        final = evaluator(EpisodeSpec("final", joints, False, spec.pid_gains, True), prep.w, record=record)
    finally:
        evaluator.close()
    return baseline, final


def evaluate_run(
    run_dir: Path, *, backend: str, overrides: list[str] = (), progress=lambda msg: None
) -> EvaluationRecord:
    """Evaluate a finished run's two controllers on ``backend`` and write the evaluation into
    ``RUN_DIR/evaluations/<backend>[-k]/`` (config.toml, trajectory.npz, result.json)."""
    prep = _prepare(Path(run_dir), backend, overrides)
    out = _evaluation_dir(prep.run_dir, prep.config.backend.name)
    created = [p for p in (out.parent, out) if not p.exists()]
    try:
        out.mkdir(parents=True)
    except OSError as exc:
        raise RunDirectoryError(f"cannot create evaluation directory '{out}': {exc.strerror or exc}") from None
    try:
        return _evaluate_into(out, prep, progress)
    except BaseException as exc:  # a failed evaluation leaves nothing behind (the next one is not <backend>-2)
        for path in reversed(created):
            shutil.rmtree(path, ignore_errors=True)
        if isinstance(exc, OSError) and not isinstance(exc, LccfwError):
            raise RunDirectoryError(f"cannot write the evaluation into '{out}': {exc.strerror or exc}") from None
        raise


def _evaluate_into(out: Path, prep: _Prepared, progress: Any) -> EvaluationRecord:
    experiment, config, source, w = prep.experiment, prep.config, prep.source, prep.w
    joints = experiment.task.joints
    write_config(out, dump_config(config, experiment.resolved_plugin_options()))
    started = time.perf_counter()
    baseline, final = _episodes(prep, True, progress)
    arrays: dict[str, np.ndarray] = {}
    arrays.update(trajectory_arrays("baseline", baseline.trajectory))
    arrays.update(trajectory_arrays("final", final.trajectory))
    atomic_save_npz(out / "trajectory.npz", **arrays)
    learner = (source.get("plugins") or {}).get("used", {}).get("learner") or {
        "name": source["learner"],
        "plugin": "unknown",
        "package": "unknown (not loaded: evaluation does not use it)",
    }
    doc = {
        "kind": "evaluation",
        "source_run": str(prep.run_dir),
        "trained_on": source["backend"],
        "success": bool(final.goal_reached),
        "goal_reached": bool(final.goal_reached),
        "backend": config.backend.name,
        "learner": source["learner"],
        "controller": source["controller"],
        "robot": experiment.description.name,  # the robot evaluated on (--set robot=... may change it)
        "trained_robot": source["robot"],
        "seed": source["seed"],
        "task_joints": list(joints),
        "setpoints_rad": list(experiment.task.setpoints),
        **{
            key: source[key]
            for key in ("pid_gains", "layer1_params", "layer1_views", "W", "layer2_views")
            if key in source
        },
        "layer2_params": w.tolist(),
        "stage1": source.get("stage1"),
        "stage2": source.get("stage2"),
        "baseline": episode_summary(baseline, joints),
        "final": episode_summary(final, joints),
        "evaluations": source["evaluations"],
        "wall_time_s": time.perf_counter() - started,
        "versions": library_versions(experiment.backend_cls.versions()),
        "plugins": plugins_record(experiment, learner=learner),
    }
    atomic_write_json(out / RESULT_FILE, doc)
    return EvaluationRecord(out, experiment, baseline, final, doc)
