"""lccfw's Python API, for notebooks and scripts: load a run, evaluate it, learn, compare.

::

    import lccfw

    run = lccfw.learn(overrides=["task.duration=2"], backend="mujoco", iterations=1, out="runs/nb")
    run = lccfw.load_run("runs/nb")               # the same record, read back from the directory
    ev = run.evaluate("pybullet")                 # W = I and the learned controller on PyBullet
    print(ev.baseline.cost, ev.final.cost, ev.final.fell, ev.final.goal_reached)
    table = lccfw.compare(["runs/nb", "runs/other"])   # a pandas DataFrame (list of dicts without pandas)

Importing this module imports no simulator and no Pinocchio: each function imports what it needs.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lccfw.analysis.robot_import import import_robot as _import
from lccfw.core.config import Config
from lccfw.core.config_load import dump_config, load_config
from lccfw.core.exceptions import InvalidConfig, RunDirectoryError
from lccfw.core.lock import RunDirectoryLock
from lccfw.learning.checkpoint import Checkpoint
from lccfw.learning.executors import make_executor
from lccfw.study.runner import run_study as run
from lccfw.study.spec import Study, load_study
from lccfw.study.summary import summarize, write_summary

if TYPE_CHECKING:
    from lccfw.analysis.robot_import import ImportReport
    from lccfw.core.config import Config
    from lccfw.core.records import EpisodeResult
    from lccfw.study.summary import StudySummary

__all__ = [
    "LearnedController",
    "RunRecord",
    "RunEvaluation",
    "load_run",
    "learn",
    "compare",
    "run_study",
    "study_summary",
]


@dataclass(frozen=True)
class LearnedController:
    """A run's learned controller, as parameters: the layer families, the layer-1 parameters of
    each task joint (``kp, kd, ki`` for ``pid``) and the flat layer-2 parameters (``W`` row by
    row for ``linear``; :attr:`layer2_views` names them)."""

    layer1: str  #: layer-1 family (e.g. "pid")
    layer2: str  #: layer-2 family (e.g. "linear")
    joints: tuple[str, ...]  #: the task joints, in the order of the parameters
    layer1_params: dict[str, np.ndarray]  #: joint -> its learned layer-1 parameters
    layer2_params: np.ndarray  #: the learned layer-2 parameters (flat)
    layer2_views: dict[str, Any]  #: the layer-2 parameters by view name ({"W": [[...], ...]} for linear)

    @property
    def W(self) -> np.ndarray | None:
        """The learned coordination matrix of a ``linear`` layer 2 (None for other families)."""
        w = self.layer2_views.get("W")
        return None if w is None else np.asarray(w, dtype=float)


@dataclass(frozen=True)
class RunEvaluation:
    """The two episodes of an evaluation: ``baseline`` (the learned layer 1 with the initial
    coordination, W = I) and ``final`` (with the learned one). Each is an
    :class:`lccfw.core.records.EpisodeResult` (``cost``, ``fell``, ``goal_reached``,
    ``time_on_ground_s``, ``one_leg_time_s``, ``final_errors`` ...). ``out`` is the evaluation
    directory when one was written, else None."""

    backend: str  #: the backend the episodes ran on
    baseline: EpisodeResult
    final: EpisodeResult
    out: Path | None = None


@dataclass(frozen=True)
class RunRecord:
    """A finished run, read from its directory (see :func:`load_run`)."""

    path: Path  #: the run directory
    config: Config  #: its fully resolved ``config.toml``, validated
    result: dict[str, Any]  #: its ``result.json``
    controller: LearnedController  #: the learned controller

    @property
    def backend(self) -> str:
        """The backend the run learned on."""
        return str(self.result["backend"])

    @property
    def success(self) -> bool:
        """The learned controller reached the goal configuration on one leg (``result.json``)."""
        return bool(self.result.get("success"))

    def evaluate(
        self,
        backend: str | None = None,
        *,
        overrides: Sequence[str] = (),
        write: bool = False,
        progress: Callable[[str], None] | None = None,
    ) -> RunEvaluation:
        """Run the W = I and the learned controller on ``backend`` (default: the run's own) with
        the run's config and ``overrides`` (``["task.duration=2"]``, as ``--set``).

        Nothing is written unless ``write=True``, which writes ``RUN_DIR/evaluations/<backend>/``
        exactly as ``lccfw evaluate`` does. Errors (an unknown backend, a bad override) are
        :class:`lccfw.LccfwError` with a one-line message."""
        from lccfw.analysis.evaluate import evaluate_episodes, evaluate_run

        name = backend if backend is not None else self.backend
        report = progress if progress is not None else (lambda msg: None)
        if write:
            ev = evaluate_run(self.path, backend=name, overrides=list(overrides), progress=report)
            return RunEvaluation(ev.experiment.config.backend.name, ev.baseline, ev.final, ev.out)
        experiment, baseline, final = evaluate_episodes(
            self.path, backend=name, overrides=list(overrides), progress=report
        )
        return RunEvaluation(experiment.config.backend.name, baseline, final, None)


def load_run(run_dir: str | Path) -> RunRecord:
    """The finished run in ``run_dir`` (it has ``config.toml`` and ``result.json``) as a
    :class:`RunRecord`. An unfinished or damaged directory is a
    :class:`lccfw.core.exceptions.RunDirectoryError` naming what is missing."""
    from lccfw.analysis.evaluate import layer1_params, require_keys
    from lccfw.analysis.evaluate import load_run as read_result
    from lccfw.analysis.run_dir import RESULT_FILE

    path = Path(run_dir)
    doc = read_result(path)
    if doc.get("kind") == "evaluation":
        raise RunDirectoryError(
            f"'{path}' is an evaluation record, not a run; load the run it came from ({doc.get('source_run')})"
        )
    require_keys(doc, path / RESULT_FILE)
    if not (path / "config.toml").is_file():
        raise RunDirectoryError(f"'{path}' has no config.toml: it is not a complete run directory")
    config = load_config(path / "config.toml")
    joints = tuple(doc["task_joints"])
    try:
        flat = layer1_params(doc, joints)
    except (KeyError, TypeError, ValueError) as exc:
        raise RunDirectoryError(
            f"'{path / RESULT_FILE}' has no usable layer-1 parameters: {type(exc).__name__}: {exc}"
        ) from None
    per_joint = np.split(flat, len(joints)) if joints else []
    controller = LearnedController(
        layer1=doc["controller"]["layer1"],
        layer2=doc["controller"]["layer2"],
        joints=joints,
        layer1_params=dict(zip(joints, per_joint)),
        layer2_params=np.asarray(doc["layer2_params"], dtype=float),
        layer2_views=dict(doc.get("layer2_views") or {}),
    )
    return RunRecord(path, config, doc, controller)


def learn(
    config: str | Path | Config | None = None,
    *,
    overrides: Sequence[str] = (),
    backend: str | None = None,
    learner: str | None = None,
    seed: int | None = None,
    iterations: int | None = None,
    out: str | Path | None = None,
    workers: int = 1,
    progress: Callable[[str], None] | None = None,
) -> RunRecord:
    """Run the whole protocol (stage 1, stage 2, then W = I against the learned coordination)
    as ``lccfw run`` does, write the run directory ``out`` (default
    ``runs/<time>-<backend>-<learner>-seed<seed>``) and return it as a :class:`RunRecord`.

    ``config`` is a TOML file (a run's ``config.toml`` repeats that run) or a
    :class:`lccfw.core.config.Config`; ``overrides`` are ``--set`` values; ``backend``, ``learner``,
    ``seed`` and ``iterations`` are the options of ``lccfw run``; ``workers`` > 1 evaluates
    episodes on that many processes (same numbers). ``progress`` receives progress messages.
    """
    from datetime import datetime

    from lccfw.analysis.run_dir import prepare_run_dir, write_config, write_results
    from lccfw.learning.experiment import Experiment
    from lccfw.learning.runner import ProtocolRunner

    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InvalidConfig(f"workers must be an integer >= 1, got {workers!r}")
    cli = {"backend.name": backend, "learner.name": learner, "seed": seed, "protocol.iterations": iterations}
    if isinstance(config, Config):
        import tempfile

        with tempfile.TemporaryDirectory() as tmp:  # the precedence of a file: config < overrides < options
            path = Path(tmp) / "config.toml"
            path.write_text(dump_config(config, {}))
            cfg = load_config(path, list(overrides), cli=cli)
    else:
        cfg = load_config(Path(config) if config is not None else None, list(overrides), cli=cli)
    experiment = Experiment(cfg)
    experiment.check_engine()
    report = progress if progress is not None else (lambda msg: None)
    if out is None:
        stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
        out = Path("runs") / f"{stamp}-{cfg.backend.name}-{cfg.learner.name}-seed{cfg.seed}"
    pool = make_executor(
        experiment, kind="serial" if workers == 1 else "process", workers=workers, address=None, notify=report
    )
    try:
        run_dir = prepare_run_dir(Path(out))
        with RunDirectoryLock(run_dir):
            write_config(run_dir, dump_config(cfg, experiment.resolved_plugin_options()))
            checkpoint = Checkpoint(run_dir)
            result = ProtocolRunner(experiment, executor=pool, checkpoint=checkpoint, progress=report).run()
            write_results(run_dir, experiment, result)
            checkpoint.remove()
    finally:
        pool.close()
    return load_run(run_dir)


def compare(runs: Sequence[str | Path]) -> Any:
    """The table of ``lccfw compare`` for run and evaluation directories: one row per record
    (``label``, ``path`` and every metric of ``lccfw compare``: backend, costs, falls, goal,
    time on the ground, final errors, RMS difference to the first record ...). A pandas
    ``DataFrame`` indexed by label when pandas is installed, else a list of dicts."""
    from lccfw.analysis.comparison import comparison_rows, load_record

    if isinstance(runs, str | Path) or not runs:
        raise InvalidConfig(f"compare() takes a non-empty list of run or evaluation directories, got {runs!r}")
    records = [load_record(Path(p)) for p in runs]
    try:
        rows = comparison_rows(records)
    except (KeyError, TypeError, IndexError) as exc:
        cause = f"a record lacks {exc}" if isinstance(exc, KeyError) else f"{type(exc).__name__}: {exc}"
        raise RunDirectoryError(
            f"the records cannot be compared: {cause} (is each a complete run or evaluation?)"
        ) from None
    table = [
        {"label": r.label, "path": str(r.path), **{metric: values[k] for metric, values in rows}}
        for k, r in enumerate(records)
    ]
    try:
        import pandas as pd
    except ImportError:
        return table
    return pd.DataFrame(table).set_index("label")


def run_study(
    study: str | Path | dict[str, Any],
    out: str | Path,
    *,
    workers: int = 1,
    executor: str | None = None,
    ray_address: str | None = None,
    progress: Callable[[str], None] | None = None,
) -> StudySummary:
    """Run a study into the study directory ``out`` as ``lccfw study`` does and return its
    summary (:class:`lccfw.study.summary.StudySummary`: ``cells``, ``groups``, ...).

    ``study`` is a STUDY.toml, a study directory (to continue it), or the study's TOML document
    as a dict. ``workers`` cells run at a time (``executor``: serial, process or ray; default
    process if ``workers`` > 1, else serial). Finished cells are skipped, interrupted ones
    continued; a failed cell is in the summary (``status == "failed"``, ``error``), not raised."""
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise InvalidConfig(f"workers must be an integer >= 1, got {workers!r}")
    spec = Study.from_document(study) if isinstance(study, dict) else load_study(Path(study))
    kind = executor or ("process" if workers > 1 else "serial")
    run(
        spec,
        Path(out),
        executor=kind,
        workers=workers,
        ray_address=ray_address,
        progress=progress or (lambda msg: None),
    )
    return summarize(Path(out))


def study_summary(out: str | Path) -> StudySummary:
    """Rebuild the summary files of the study directory ``out`` from its run directories (as
    ``lccfw study DIR --summary``) and return the summary."""
    return write_summary(Path(out))


def import_robot(
    source: str | Path,
    out: str | Path,
    *,
    name: str | None = None,
    packages: dict[str, str | Path] | None = None,
    forward: str | None = None,
) -> ImportReport:
    """Draft the robot folder ``out`` from a URDF or xacro, as ``lccfw robots import`` does: the
    URDF with its meshes copied into ``out/meshes/`` (DAE and ASCII STL converted to binary STL),
    turned to face +x with level foot frames, and a ``robot.toml`` guessed from the geometry.
    ``packages`` maps ROS package names to folders (``--package``); ``forward`` (``+x``, ``-x``,
    ``+y``, ``-y``: ``--forward``) is the way the robot faces in its URDF (default: inferred).
    Returns a :class:`lccfw.analysis.robot_import.ImportReport` (``guesses`` and ``warnings`` to check);
    then ``lccfw robots check --robot OUT``."""
    return _import(source, out, name=name, packages=packages, forward=forward)
