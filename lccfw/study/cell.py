"""One cell of a study: its run learned, evaluated and tested for robustness, in its own
directory, resumable, and judged complete from its files."""

from __future__ import annotations

import json
import shutil
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from lccfw.core.config import Config
from lccfw.core.config_load import config_document, dump_config, load_config
from lccfw.core.exceptions import InvalidConfig, LccfwError, RunDirectoryError
from lccfw.core.io import atomic_write_json
from lccfw.core.lock import LOCK_FILE, RunDirectoryLock
from lccfw.learning.checkpoint import Checkpoint
from lccfw.learning.executors import SerialExecutor
from lccfw.learning.executors.base import describe_exception
from lccfw.study.spec import ERROR_FILE, RobustnessPlan, Study, _flatten, _toml

__all__ = ["CellTask", "CellOutcome", "run_cell", "cell_complete", "config_mismatch"]


# -- running one cell ---------------------------------------------------------------------------
class CellOutcome(NamedTuple):
    """What happened to a cell in this process (see :func:`run_cell`)."""

    name: str
    status: str  # "done" (work done now), "skipped" (finished before), "failed", "busy" (another process holds it), "interrupted"
    error: str | None = None
    wall_time_s: float = 0.0  # of this attempt
    goal: bool | None = None  # the learned controller reached the goal (finished cells)
    evaluations: int | None = None


@dataclass(frozen=True)
class CellTask:
    """Everything a worker needs to run one cell (small and picklable)."""

    name: str
    run_dir: Path
    config: Config
    evaluate_backends: tuple[str, ...]
    robustness: RobustnessPlan | None
    evaluate_set: tuple[str, ...] = ()  # overrides of the evaluations (lccfw evaluate --set)


def config_mismatch(run_dir: Path, config: Config) -> str | None:
    """How the run in ``run_dir`` (its config.toml) differs from ``config`` in anything that
    changes results (plugin options resolved, ``[execution]`` aside), or None when it does not
    (or has no config.toml). Guards a study against mixing runs of other configs, e.g. of an
    lccfw whose defaults changed since the cell ran."""
    from lccfw.learning.experiment import Experiment

    path = run_dir / "config.toml"
    if not path.is_file():
        return None
    expected = Experiment(config)
    want = _flatten(config_document(config, expected.resolved_plugin_options(), exclude={"execution"}))
    try:
        held = load_config(path)
        have = _flatten(config_document(held, Experiment(held).resolved_plugin_options(), exclude={"execution"}))
    except LccfwError as exc:
        return f"its {path} is not a config of this lccfw: {exc}"
    for key in dict.fromkeys([*want, *have]):
        if want.get(key, "<unset>") != have.get(key, "<unset>"):
            old = _toml(have[key]) if key in have else "(unset)"
            new = _toml(want[key]) if key in want else "(unset)"
            return (
                f"its run has another config than the study gives this cell ({key} = {old} in {path}, the study: {new}); "
                f"remove {run_dir} to run the cell again"
            )
    return None


def cell_complete(run_dir: Path, study: Study) -> bool:
    """The cell has its result and every evaluation the study asks for."""
    from lccfw.analysis.run_dir import RESULT_FILE

    if not (run_dir / RESULT_FILE).is_file():
        return False
    if any(not (run_dir / "evaluations" / b / RESULT_FILE).is_file() for b in study.evaluate_backends):
        return False
    if (
        study.robustness is not None
        and not (run_dir / "robustness" / study.robustness.name / "robustness.json").is_file()
    ):
        return False
    return True


def run_cell(
    task: CellTask,
    *,
    progress: Callable[[str], None] = lambda msg: None,
    on_iteration: Callable[[Any], None] | None = None,
) -> CellOutcome:
    """Run (or continue, or skip) one cell in this process, holding its run directory's lock:
    learn when it has no result.json (continuing its checkpoint if it has one), then every
    evaluation it lacks. A failure is written to ``RUN_DIR/error.json`` and returned, never
    raised; KeyboardInterrupt is raised (the checkpoint keeps the learning state)."""
    from lccfw.analysis.run_dir import RESULT_FILE

    started = time.perf_counter()
    run_dir = task.run_dir
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        lock = RunDirectoryLock(run_dir).acquire()
    except RunDirectoryError as exc:
        return CellOutcome(task.name, "busy", str(exc))
    except OSError as exc:
        return CellOutcome(task.name, "failed", f"cannot create '{run_dir}': {exc.strerror or exc}")
    during = "learning"
    try:
        (run_dir / ERROR_FILE).unlink(missing_ok=True)
        if (run_dir / RESULT_FILE).is_file() or (run_dir / "checkpoint").is_dir():
            during = "checking the cell's run"
            mismatch = config_mismatch(run_dir, task.config)
            if mismatch is not None:
                raise InvalidConfig(mismatch)
            during = "learning"
        worked = False
        if not (run_dir / RESULT_FILE).is_file():
            _learn(task, progress, on_iteration)
            worked = True
        for backend in task.evaluate_backends:
            during = f"evaluating on {backend}"
            worked |= _evaluate(run_dir, backend, progress, task.evaluate_set)
        if task.robustness is not None:
            during = "the robustness evaluation"
            worked |= _robustness(run_dir, task.robustness, progress)
        doc = json.loads((run_dir / RESULT_FILE).read_text())
        status = "done" if worked else "skipped"
        return CellOutcome(
            task.name,
            status,
            None,
            time.perf_counter() - started,
            bool(doc.get("goal_reached")),
            doc.get("evaluations"),
        )
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # the cell failed; the study goes on
        message = f"{during}: {describe_exception(exc)}"
        try:
            atomic_write_json(
                run_dir / ERROR_FILE, {"kind": "error", "cell": task.name, "during": during, "message": message}
            )
        except OSError:
            pass
        return CellOutcome(task.name, "failed", message, time.perf_counter() - started)
    finally:
        lock.release()


def _learn(task: CellTask, progress: Callable[[str], None], on_iteration: Callable[[Any], None] | None) -> None:
    """What ``lccfw run`` (or ``lccfw run --resume``) does, with a serial executor."""
    from lccfw.analysis.run_dir import write_config, write_results
    from lccfw.learning.experiment import Experiment
    from lccfw.learning.runner import ProtocolRunner

    run_dir = task.run_dir
    checkpoint = Checkpoint(run_dir)
    resume = checkpoint.exists() and (run_dir / "config.toml").is_file()
    if resume:  # interrupted: continue with the run's own config, as lccfw run --resume does
        experiment = Experiment(load_config(run_dir / "config.toml"))
        checkpoint.verify(experiment.config_hash(), experiment.robot_hash())
        progress(f"{task.name}: resuming")
    else:  # nothing learned yet: start afresh, whatever an earlier start left behind
        for path in run_dir.iterdir():
            if path.name == LOCK_FILE:
                continue
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink()
        experiment = Experiment(task.config)
        write_config(run_dir, dump_config(task.config, experiment.resolved_plugin_options()))
    with SerialExecutor(experiment, notify=progress) as pool:
        runner = ProtocolRunner(
            experiment,
            executor=pool,
            checkpoint=checkpoint,
            resume=resume,
            progress=progress,
            on_iteration=on_iteration,
        )
        result = runner.run()
    write_results(run_dir, experiment, result)
    checkpoint.remove()


def _evaluate(run_dir: Path, backend: str, progress: Callable[[str], None], overrides: tuple[str, ...] = ()) -> bool:
    from lccfw.analysis.evaluate import evaluate_run
    from lccfw.analysis.run_dir import RESULT_FILE

    out = run_dir / "evaluations" / backend
    if (out / RESULT_FILE).is_file():
        return False
    if out.exists():  # an evaluation cut short (killed): made again
        shutil.rmtree(out)
    evaluate_run(run_dir, backend=backend, overrides=list(overrides), progress=progress)
    return True


def _robustness(run_dir: Path, plan: RobustnessPlan, progress: Callable[[str], None]) -> bool:
    from lccfw.analysis.robustness import robustness_run

    out = run_dir / "robustness" / plan.name
    if (out / "robustness.json").is_file():
        return False
    if out.exists():
        shutil.rmtree(out)
    robustness_run(
        run_dir, plan.options, backends=list(plan.backends) or None, name=plan.name, workers=1, progress=progress
    )
    return True
