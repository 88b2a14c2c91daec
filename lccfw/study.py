"""Studies: one base config, a grid of config values, and evaluations of every run.

``lccfw study STUDY.toml --out DIR`` runs every cell of the grid as an ordinary run directory
``DIR/runs/<cell>/`` (what ``lccfw run`` would write with that cell's config), then evaluates each
learned controller as ``[evaluate]`` asks, and writes the summary (:mod:`lccfw.study_summary`)::

    [study]                        # optional
    description = "wp against fd on both engines"
    [base]                         # any run config keys, as in a run's config.toml
    task.duration = 12
    [grid]                         # the product of these lists, in this order; dotted config keys
    seed = [0, 1, 2, 3, 4]
    "backend.name" = ["pybullet", "mujoco"]
    [evaluate]
    backends = ["pybullet", "mujoco"]   # each learned controller on these engines (lccfw evaluate)
    set = ["task.end_on_fall=false"]    # optional: config overrides of those evaluations (lccfw evaluate --set)
    [evaluate.robustness]               # each learned controller under perturbations (lccfw robustness)
    samples = 20
    mass = 0.1
    backends = ["mujoco"]               # default: every registered backend

A study directory::

    DIR/study.toml       the resolved study; a later `lccfw study` into DIR must be the same study
    DIR/runs/<cell>/     one run directory per cell, with evaluations/<backend>/ (as lccfw evaluate
                         writes), robustness/<name>/ (as lccfw robustness writes), and error.json
                         while the cell's last attempt failed
    DIR/summary.csv, summary.json, summary.md, learning_curves.png, evaluations_to_goal.png,
    transfer_matrix.png  (lccfw.study_summary; rebuilt from the run directories alone)

A cell's name is its grid values, ``key=value`` joined by ``,`` in grid order
(``seed=0,backend.name=mujoco``), characters other than letters, digits and ``._+=,-`` replaced
by ``_``; a name that two cells would share, or longer than :data:`MAX_NAME` characters, ends in
``~`` and 8 hex digits of a hash of the cell's values. A grid without keys has one cell, ``base``.

Every cell runs alone in its task (one process, or one Ray task) with its episodes evaluated
serially, so that a study fills every core (or a cluster) without pools inside pools, and a cell's
files are those of ``lccfw run --workers 1`` with the cell's config. A cell holds its run
directory's lock (:mod:`lccfw.lock`) while it works: a second study process on the same DIR skips
cells that another one is running. Re-running a study skips finished cells, continues interrupted
ones from their checkpoint (as ``lccfw run --resume``) and starts the others afresh.

:class:`Study` is plain data built from a TOML document, so a built-in study (``lccfw reproduce``)
is a document shipped with lccfw and run by :func:`run_study`.
"""

from __future__ import annotations

import copy
import hashlib
import json
import multiprocessing as mp
import re
import shutil
import signal
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, fields
from itertools import product
from pathlib import Path
from typing import Any, NamedTuple

import tomli_w

from lccfw.config import Config, ExecutionConfig, config_document, read_toml, validate_config
from lccfw.exceptions import InvalidConfig, LccfwError, RunDirectoryError, did_you_mean
from lccfw.io import atomic_write_json, atomic_write_text

__all__ = [
    "STUDY_FILE",
    "RUNS_DIR",
    "ERROR_FILE",
    "MAX_NAME",
    "Cell",
    "RobustnessPlan",
    "Study",
    "CellTask",
    "CellOutcome",
    "CellProgress",
    "StudyStatus",
    "StudyOutcome",
    "load_study",
    "read_study_dir",
    "prepare_study_dir",
    "run_cell",
    "cell_complete",
    "config_mismatch",
    "run_study",
]

STUDY_FILE = "study.toml"
RUNS_DIR = "runs"
ERROR_FILE = "error.json"
#: the longest cell name made of grid values alone
MAX_NAME = 96
#: the version of study.toml's layout
FORMAT = 1

_TABLES = ("study", "base", "grid", "evaluate")
_STUDY_KEYS = ("format", "description")
_EVALUATE_KEYS = ("backends", "set", "robustness")
_KEY = re.compile(r"^[A-Za-z_][A-Za-z0-9_-]*(\.[A-Za-z_][A-Za-z0-9_-]*)*$")
_UNSAFE = re.compile(r"[^A-Za-z0-9._+=,-]")


@dataclass(frozen=True)
class RobustnessPlan:
    """``[evaluate.robustness]``: what ``lccfw robustness`` runs on every cell, into
    ``RUN_DIR/robustness/<name>/``."""

    options: Any  # lccfw.robustness.RobustnessOptions
    backends: tuple[str, ...]  # empty: every registered backend
    name: str

    def document(self) -> dict[str, Any]:
        from dataclasses import asdict

        doc: dict[str, Any] = asdict(self.options)
        if self.backends:
            doc["backends"] = list(self.backends)
        return doc


@dataclass(frozen=True)
class Cell:
    """One point of the grid: its name (its directory under ``DIR/runs``) and grid values."""

    index: int
    name: str
    values: dict[str, Any]  # grid key -> value, in grid order


@dataclass(frozen=True)
class Study:
    """A validated study document (see the module docstring); :meth:`cells` are its grid points."""

    base: dict[str, Any]  # nested tables, as a config file holds them
    grid: dict[str, list[Any]]  # dotted key -> values, in order
    evaluate_backends: tuple[str, ...] = ()
    robustness: RobustnessPlan | None = None
    description: str = ""
    source: str = "the study"  # where it was read from (for messages)
    evaluate_set: tuple[str, ...] = ()  # [evaluate] set: overrides of every evaluation (lccfw evaluate --set)

    # -- reading --------------------------------------------------------------------------------
    @classmethod
    def from_document(cls, doc: dict[str, Any], *, source: str = "the study") -> Study:
        """The study a TOML document describes, its structure checked (one-line
        :class:`InvalidConfig` errors); :meth:`check` then validates every cell's config."""
        where = f" (in {source})"
        for key in doc:
            if key not in _TABLES:
                raise InvalidConfig(f"unknown study table '[{key}]'{where} (tables: {', '.join(_TABLES)}).{did_you_mean(key, _TABLES)}")
        for key in _TABLES:
            if key in doc and not isinstance(doc[key], dict):
                raise InvalidConfig(f"'{key}' must be a table ([{key}]), got {doc[key]!r}{where}")
        head = doc.get("study", {})
        for key in head:
            if key not in _STUDY_KEYS:
                raise InvalidConfig(f"unknown key '{key}' in [study]{where} (keys: {', '.join(_STUDY_KEYS)}).{did_you_mean(key, _STUDY_KEYS)}")
        if head.get("format", FORMAT) != FORMAT:
            raise InvalidConfig(f"[study] format is {head['format']!r}, but this lccfw reads format {FORMAT}{where}")
        description = head.get("description", "")
        if not isinstance(description, str):
            raise InvalidConfig(f"[study] description must be a string, got {description!r}{where}")
        base = _nest(_flatten(doc.get("base", {})))
        grid: dict[str, list[Any]] = {}
        for key, values in _flatten(doc.get("grid", {}), lists=True).items():
            if not _KEY.match(key):
                raise InvalidConfig(f"[grid] key '{key}' is not a dotted config key (e.g. \"backend.name\"){where}")
            if key == "execution" or key.startswith("execution."):
                raise InvalidConfig(_EXECUTION.format(table="grid", key=key) + where)
            if not isinstance(values, list):
                raise InvalidConfig(f"[grid] {key} must be a list of values, got {_toml(values)} (write {key} = [{_toml(values)}]){where}")
            if not values:
                raise InvalidConfig(f"[grid] {key} is an empty list; give at least one value{where}")
            for k, v in enumerate(values):
                if v in values[:k]:
                    raise InvalidConfig(f"[grid] {key} lists {_toml(v)} twice{where}")
            grid[key] = values
        for key in _flatten(base):
            if key == "execution" or key.startswith("execution."):
                raise InvalidConfig(_EXECUTION.format(table="base", key=key) + where)
        evaluate = doc.get("evaluate", {})
        for key in evaluate:
            if key not in _EVALUATE_KEYS:
                raise InvalidConfig(
                    f"unknown key '{key}' in [evaluate]{where} (keys: {', '.join(_EVALUATE_KEYS)}).{did_you_mean(key, _EVALUATE_KEYS)}"
                )
        backends = _backend_list(evaluate.get("backends", []), "[evaluate] backends", where)
        overrides = _evaluate_set(evaluate.get("set", []), where)
        if overrides and not backends:
            raise InvalidConfig(f"[evaluate] set overrides the evaluations of [evaluate] backends, which lists none{where}")
        robustness = None
        if "robustness" in evaluate:
            robustness = _robustness_plan(evaluate["robustness"], where)
        return cls(base, grid, tuple(backends), robustness, description, source, tuple(overrides))

    def document(self) -> dict[str, Any]:
        """The study as TOML data (what ``DIR/study.toml`` holds); :meth:`from_document` reads it back."""
        doc: dict[str, Any] = {"study": {"format": FORMAT}}
        if self.description:
            doc["study"]["description"] = self.description
        doc["base"] = self.base
        doc["grid"] = dict(self.grid)
        evaluate: dict[str, Any] = {}
        if self.evaluate_backends:
            evaluate["backends"] = list(self.evaluate_backends)
        if self.evaluate_set:
            evaluate["set"] = list(self.evaluate_set)
        if self.robustness is not None:
            evaluate["robustness"] = self.robustness.document()
        if evaluate:
            doc["evaluate"] = evaluate
        return doc

    def identity(self) -> str:
        """What makes two studies the same (the grid's order included: it names the cells)."""
        doc = self.document()
        doc["study"].pop("description", None)
        doc["grid"] = [[k, v] for k, v in self.grid.items()]
        return json.dumps(doc, sort_keys=True)

    # -- cells ----------------------------------------------------------------------------------
    def cells(self) -> list[Cell]:
        """Every grid point, in the order of ``itertools.product`` over the grid keys."""
        keys = list(self.grid)
        points = [dict(zip(keys, combo)) for combo in product(*(self.grid[k] for k in keys))]
        plain = [_plain_name(p) if p else "base" for p in points]
        counts: dict[str, int] = {}
        for name in plain:
            counts[name.lower()] = counts.get(name.lower(), 0) + 1  # case-insensitive file systems
        names = []
        for point, name in zip(points, plain):
            if counts[name.lower()] > 1 or len(name) > MAX_NAME or not _lossless(point):
                digest = hashlib.sha256(json.dumps(list(point.items()), sort_keys=False).encode()).hexdigest()[:8]
                name = f"{name[:MAX_NAME]}~{digest}"
            names.append(name)
        return [Cell(i, n, p) for i, (n, p) in enumerate(zip(names, points))]

    def cell_document(self, cell: Cell) -> dict[str, Any]:
        """The cell's config document: the base with the cell's grid values set."""
        return _nest(copy.deepcopy({**_flatten(self.base), **cell.values}))

    def cell_config(self, cell: Cell) -> Config:
        """The cell's validated config, with ``execution.workers = 1``; errors name the cell and
        where each bad key came from."""
        origin = {k: f"[base] of {self.source}" for k in _flatten(self.base)}
        origin.update({k: f"[grid] of {self.source}" for k in cell.values})
        try:
            config = validate_config(self.cell_document(cell), origin)
        except InvalidConfig as exc:
            raise InvalidConfig(f"cell {cell.name}: {exc}") from None
        # a cell's episodes run serially: its config.toml says so, as lccfw run --workers 1 writes it
        return config.model_copy(update={"execution": ExecutionConfig(workers=1)})

    def check(self, *, engines: bool = True) -> dict[str, Config]:
        """Validate every cell as ``lccfw run`` validates a config (keys, values, plugins and their
        options, the task on the robot), each evaluation it asks for, and, with ``engines``, that
        each engine loads the robot; return cell name -> config. The first bad cell is an
        :class:`InvalidConfig` naming it."""
        from lccfw.plugins import get_registry
        from lccfw.protocol import Experiment

        registry = get_registry()
        for b in (*self.evaluate_backends, *(self.robustness.backends if self.robustness else ())):
            registry.get("backend", b)  # the registry's message, with did-you-mean
        robust = list(self.robustness.backends) if self.robustness and self.robustness.backends else sorted(registry.names("backend"))
        configs: dict[str, Config] = {}
        engines_seen: dict[str, Any] = {}
        for cell in self.cells():
            cfg = self.cell_config(cell)
            try:
                experiment = Experiment(cfg)
                resolved = config_document(cfg, experiment.resolved_plugin_options())
                _engine_key(engines_seen, experiment)
                for b in self.evaluate_backends:
                    _engine_key(engines_seen, _evaluation_experiment(resolved, b, self.evaluate_set))
                for b in robust if self.robustness else []:
                    other = _evaluation_experiment(resolved, b)
                    _engine_key(engines_seen, other)
                    from lccfw.robot import unsupported_perturbation

                    options = self.robustness.options
                    try:
                        options.check(n_steps=other.task.n_steps)
                    except InvalidConfig as exc:
                        raise InvalidConfig(_robustness_message(exc)) from None
                    for perturbation in ("mass", "friction", "push"):
                        if getattr(options, perturbation) and perturbation not in other.backend_cls.perturbations:
                            raise InvalidConfig(unsupported_perturbation(other.backend_cls, perturbation, perturbation))
            except LccfwError as exc:
                raise type(exc)(f"cell {cell.name}: {exc}") from None
            configs[cell.name] = cfg
        if engines:
            for experiment in engines_seen.values():
                experiment.check_engine()
        return configs


_EXECUTION = (
    "[{table}] sets '{key}', but how a study's cells run is given on the command line "
    "(lccfw study --workers/--executor/--ray-address), and each cell's episodes run serially"
)


def _toml(value: Any) -> str:
    """``value`` as an inline TOML value, on one line (for messages)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return json.dumps(value)
    if isinstance(value, list):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    if isinstance(value, dict):
        return "{" + ", ".join(f"{k} = {_toml(v)}" for k, v in value.items()) + "}"
    return repr(value)


def _flatten(data: dict[str, Any], prefix: str = "", *, lists: bool = False) -> dict[str, Any]:
    """Nested tables -> {dotted key: value}; quoted dotted keys ("backend.name") count as nested.
    A table inside ``[grid]`` (``lists``) is a table of grid keys; elsewhere an empty table is a value."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        full = f"{prefix}{key}"
        if isinstance(value, dict) and (value or lists):
            out.update(_flatten(value, full + ".", lists=lists))
        else:
            out[full] = value
    return out


def _nest(flat: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in flat.items():
        parts = key.split(".")
        target = out
        for part in parts[:-1]:
            nxt = target.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise InvalidConfig(f"'{key}' sets a key inside '{part}', which is a value, not a table")
            target = nxt
        if isinstance(target.get(parts[-1]), dict) and not isinstance(value, dict):
            raise InvalidConfig(f"'{key}' is a table of keys, not a value")
        target[parts[-1]] = value
    return out


def _scalar(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value
    if isinstance(value, int | float):
        return repr(value)
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def _plain_name(point: dict[str, Any]) -> str:
    return _UNSAFE.sub("_", ",".join(f"{k}={_scalar(v)}" for k, v in point.items()))


def _lossless(point: dict[str, Any]) -> bool:
    """The plain name says every value exactly (no character was replaced)."""
    return not any(_UNSAFE.search(f"{k}={_scalar(v)}") for k, v in point.items()) and not any(
        c in _scalar(v) for v in point.values() for c in ",="
    )


def _backend_list(value: Any, what: str, where: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(b, str) for b in value):
        raise InvalidConfig(f"{what} must be a list of backend names, got {_toml(value)}{where}")
    if len(set(value)) != len(value):
        raise InvalidConfig(f"{what} names a backend twice: {', '.join(value)}{where}")
    return value


def _evaluate_set(value: Any, where: str) -> list[str]:
    """``[evaluate] set``: ``key=value`` overrides, as ``lccfw evaluate --set`` takes them."""
    from lccfw.config import parse_set

    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise InvalidConfig(f"[evaluate] set must be a list of \"key=value\" strings (e.g. [\"task.end_on_fall=false\"]), got {_toml(value)}{where}")
    for item in value:
        try:
            keys, _ = parse_set(item)
        except InvalidConfig:
            raise InvalidConfig(f"[evaluate] set expects \"key=value\" with a dotted key (e.g. \"task.end_on_fall=false\"), got {_toml(item)}{where}") from None
        key = ".".join(keys)
        if key in ("backend", "backend.name") or key.startswith("execution"):
            what = "the engines are [evaluate] backends" if key.startswith("backend") else "an evaluation's episodes run serially"
            raise InvalidConfig(f"[evaluate] set cannot set '{key}': {what}{where}")
    return value


def _robustness_plan(table: Any, where: str) -> RobustnessPlan:
    from lccfw.robustness import RobustnessOptions

    if not isinstance(table, dict):
        raise InvalidConfig(f"[evaluate] robustness must be a table ([evaluate.robustness]), got {_toml(table)}{where}")
    names = [f.name for f in fields(RobustnessOptions)]
    valid = [*names, "backends"]
    values: dict[str, Any] = {}
    for key, value in table.items():
        if key not in valid:
            raise InvalidConfig(
                f"unknown key '{key}' in [evaluate.robustness]{where} (keys: {', '.join(valid)}).{did_you_mean(key, valid)}"
            )
        if key == "backends":
            continue
        integer = key in ("samples", "seed", "delay")
        if isinstance(value, bool) or not isinstance(value, int if integer else int | float):
            kind = "an integer" if integer else "a number"
            raise InvalidConfig(f"[evaluate.robustness] {key} must be {kind}, got {_toml(value)}{where}")
        values[key] = value if integer else float(value)
    backends = _backend_list(table.get("backends", []), "[evaluate.robustness] backends", where)
    options = RobustnessOptions(**values)
    try:
        options.check()  # lccfw robustness's own checks
    except InvalidConfig as exc:
        raise InvalidConfig(f"{_robustness_message(exc)}{where}") from None
    return RobustnessPlan(options, tuple(backends), options.default_name())


def _robustness_message(exc: InvalidConfig) -> str:
    """A message of RobustnessOptions.check, which names options (--joint-noise), naming the
    keys of [evaluate.robustness] (joint_noise) instead."""
    from lccfw.robustness import RobustnessOptions

    message = str(exc)
    for f in fields(RobustnessOptions):
        message = message.replace(f"--{f.name.replace('_', '-')}", f.name)
    return f"[evaluate.robustness] {message}"


def _evaluation_experiment(resolved: dict[str, Any], backend: str, overrides: tuple[str, ...] = ()) -> Any:
    """The experiment ``lccfw evaluate`` builds to run a cell's controller on ``backend`` (with
    ``--set`` ``overrides``): the cell's config with that backend, the training engine's options
    left out (as load_config does for a --backend that changes a config file's backend)."""
    from lccfw.config import _assign, parse_set
    from lccfw.protocol import Experiment

    data = json.loads(json.dumps(resolved))
    if data.get("backend", {}).get("name") != backend:
        data["backend"] = {"name": backend}
    for item in overrides:
        keys, value = parse_set(item)
        _assign(data, keys, value, item)
    try:
        return Experiment(validate_config(data), learner=False)
    except LccfwError as exc:
        raise type(exc)(f"its controller cannot be evaluated on {backend}: {exc}") from None


def _engine_key(seen: dict[str, Any], experiment: Any) -> None:
    """Keep one experiment per engine setting (backend, its options, robot, time steps)."""
    c = experiment.config
    key = json.dumps([c.backend.name, experiment.resolved_plugin_options()["backend"], c.robot, c.task.physics_dt, c.task.control_dt], sort_keys=True)
    seen.setdefault(key, experiment)


def load_study(path: Path) -> Study:
    """The study in the TOML file ``path`` (or in a study directory's study.toml), its structure
    checked; call :meth:`Study.check` to validate its cells."""
    path = Path(path)
    file = path / STUDY_FILE if path.is_dir() else path
    if path.is_dir() and not file.is_file():
        raise RunDirectoryError(f"'{path}' is not a study directory (it has no {STUDY_FILE})")
    try:
        doc = read_toml(file)
    except InvalidConfig as exc:
        raise InvalidConfig(str(exc).replace("config file", "study file", 1)) from None
    return Study.from_document(doc, source=str(file))


def read_study_dir(out: Path) -> Study:
    """The study of the study directory ``out`` (from its study.toml)."""
    return load_study(Path(out) / STUDY_FILE if Path(out).is_dir() else Path(out))


def prepare_study_dir(out: Path, study: Study) -> None:
    """Make ``out`` the directory of ``study``: create it (and ``runs/``) and write study.toml,
    or check that the study.toml it holds is this study. Refuses a non-empty directory that is
    not a study, and a directory of another study."""
    out = Path(out)
    _check_out(out, study)
    try:
        (out / RUNS_DIR).mkdir(parents=True, exist_ok=True)
        if not (out / STUDY_FILE).exists():
            atomic_write_text(out / STUDY_FILE, tomli_w.dumps(study.document()))
    except OSError as exc:
        raise RunDirectoryError(f"cannot write the study directory '{out}': {exc.strerror or exc}") from None


def _check_out(out: Path, study: Study) -> None:
    if not out.exists():
        return
    if not out.is_dir():
        raise RunDirectoryError(f"--out '{out}' exists and is not a directory")
    if (out / STUDY_FILE).is_file():
        held = load_study(out / STUDY_FILE)
        if held.identity() != study.identity():
            what = _first_difference(held, study)
            raise RunDirectoryError(
                f"--out '{out}' holds a different study ({what}); choose another --out, or continue that study "
                f"with: lccfw study {out}"
            )
        return
    if any(out.iterdir()):
        raise RunDirectoryError(f"--out '{out}' is a non-empty directory without {STUDY_FILE}; choose a new directory or remove it first")


def _first_difference(held: Study, new: Study) -> str:
    a, b = _flatten(held.document()), _flatten(new.document())
    a.pop("study.description", None)
    b.pop("study.description", None)
    for key in dict.fromkeys([*a, *b]):
        if a.get(key, "<unset>") != b.get(key, "<unset>"):
            return f"its {STUDY_FILE} has {key} = {_toml(a[key]) if key in a else '(unset)'}, this study {_toml(b[key]) if key in b else '(unset)'}"
    return "its grid keys are in another order, which names the cells differently"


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
    from lccfw.config import load_config
    from lccfw.protocol import Experiment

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
    from lccfw.record import RESULT_FILE

    if not (run_dir / RESULT_FILE).is_file():
        return False
    if any(not (run_dir / "evaluations" / b / RESULT_FILE).is_file() for b in study.evaluate_backends):
        return False
    if study.robustness is not None and not (run_dir / "robustness" / study.robustness.name / "robustness.json").is_file():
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
    from lccfw.executors import describe_exception
    from lccfw.lock import RunDirectoryLock
    from lccfw.record import RESULT_FILE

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
        return CellOutcome(task.name, status, None, time.perf_counter() - started, bool(doc.get("goal_reached")), doc.get("evaluations"))
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # the cell failed; the study goes on
        message = f"{during}: {describe_exception(exc)}"
        try:
            atomic_write_json(run_dir / ERROR_FILE, {"kind": "error", "cell": task.name, "during": during, "message": message})
        except OSError:
            pass
        return CellOutcome(task.name, "failed", message, time.perf_counter() - started)
    finally:
        lock.release()


def _learn(task: CellTask, progress: Callable[[str], None], on_iteration: Callable[[Any], None] | None) -> None:
    """What ``lccfw run`` (or ``lccfw run --resume``) does, with a serial executor."""
    from lccfw.checkpoint import Checkpoint
    from lccfw.config import dump_config, load_config
    from lccfw.executors import SerialExecutor
    from lccfw.lock import LOCK_FILE
    from lccfw.protocol import Experiment, ProtocolRunner
    from lccfw.record import write_config, write_results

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
        runner = ProtocolRunner(experiment, executor=pool, checkpoint=checkpoint, resume=resume, progress=progress, on_iteration=on_iteration)
        result = runner.run()
    write_results(run_dir, experiment, result)
    checkpoint.remove()


def _evaluate(run_dir: Path, backend: str, progress: Callable[[str], None], overrides: tuple[str, ...] = ()) -> bool:
    from lccfw.evaluate import evaluate_run
    from lccfw.record import RESULT_FILE

    out = run_dir / "evaluations" / backend
    if (out / RESULT_FILE).is_file():
        return False
    if out.exists():  # an evaluation cut short (killed): made again
        shutil.rmtree(out)
    evaluate_run(run_dir, backend=backend, overrides=list(overrides), progress=progress)
    return True


def _robustness(run_dir: Path, plan: RobustnessPlan, progress: Callable[[str], None]) -> bool:
    from lccfw.robustness import robustness_run

    out = run_dir / "robustness" / plan.name
    if (out / "robustness.json").is_file():
        return False
    if out.exists():
        shutil.rmtree(out)
    robustness_run(run_dir, plan.options, backends=list(plan.backends) or None, name=plan.name, workers=1, progress=progress)
    return True


# -- running a study ----------------------------------------------------------------------------
class CellProgress(NamedTuple):
    """A running cell: its learning stage so far (None before its first iteration)."""

    stage: Any  # lccfw.protocol.StageProgress | None
    stop_on_goal: bool  # its stage 2 stops at the goal (its budget is then an upper bound)


class StudyStatus(NamedTuple):
    """The study so far, after every change (for live displays)."""

    total: int
    finished: int  # done now or before
    failed: int
    busy: int  # run by another process
    running: dict[str, CellProgress]  # cell name -> how far it is
    pending: int
    elapsed_s: float
    eta_s: float | None  # None until a cell has finished in this process


@dataclass
class StudyOutcome:
    out: Path
    outcomes: dict[str, CellOutcome] = field(default_factory=dict)
    interrupted: bool = False

    def count(self, *statuses: str) -> int:
        return sum(o.status in statuses for o in self.outcomes.values())

    @property
    def ok(self) -> bool:
        return not self.interrupted and self.count("failed", "busy", "interrupted") == 0


def run_study(
    study: Study,
    out: Path,
    *,
    executor: str = "serial",
    workers: int = 1,
    ray_address: str | None = None,
    progress: Callable[[str], None] = lambda msg: None,
    on_status: Callable[[StudyStatus], None] | None = None,
    check: bool = True,
) -> StudyOutcome:
    """Run every cell of ``study`` into ``out`` (see the module docstring), then write the
    summary. ``executor``: ``serial`` (cells one after the other in this process), ``process``
    (``workers`` processes, one per cell) or ``ray`` (one Ray task per cell, at most ``workers``
    at a time; None: every CPU of the cluster). Everything is validated before ``out`` is made
    (``check=False``: the caller did it). Ctrl-C stops the cells (their checkpoints are kept);
    the outcome is then ``interrupted``."""
    from lccfw.study_summary import write_summary

    out = Path(out)
    configs = study.check() if check else {c.name: study.cell_config(c) for c in study.cells()}
    _check_out(out, study)
    if executor not in ("serial", "process", "ray"):
        raise InvalidConfig(f"'{executor}' is not an executor (executors: serial, process, ray).{did_you_mean(executor, ('serial', 'process', 'ray'))}")
    runner = None
    if executor == "ray":
        runner = _RayCells(ray_address, workers)  # a cluster that cannot be reached: no directory
    try:
        prepare_study_dir(out, study)
    except BaseException:
        if runner is not None:
            runner.close()
        raise
    outcome = StudyOutcome(out)
    tracker = _Tracker(len(configs), on_status, progress)
    tasks = []
    for cell in study.cells():
        run_dir = out / RUNS_DIR / cell.name
        if cell_complete(run_dir, study) and config_mismatch(run_dir, configs[cell.name]) is None:
            outcome.outcomes[cell.name] = CellOutcome(cell.name, "skipped")
            tracker.finish(outcome.outcomes[cell.name], measured=False)
            continue
        tasks.append(CellTask(cell.name, run_dir, configs[cell.name], study.evaluate_backends, study.robustness, study.evaluate_set))
    if tasks:
        progress(f"lccfw study: {len(configs)} cells, {len(configs) - len(tasks)} finished before, {len(tasks)} to run -> {out}")
    tracker.parallel = 1 if executor == "serial" else max(1, min(workers or len(tasks), len(tasks) or 1))
    try:
        if executor == "serial":
            cells = _serial_cells(tasks, tracker)
        elif executor == "process":
            cells = _process_cells(tasks, workers, tracker)
        else:
            assert runner is not None
            cells = runner.run(tasks, tracker)
        for result in cells:
            outcome.outcomes[result.name] = result
            tracker.finish(result)
    except KeyboardInterrupt:
        outcome.interrupted = True
    finally:
        if runner is not None:
            runner.close()
    for task in tasks:
        outcome.outcomes.setdefault(task.name, CellOutcome(task.name, "interrupted"))
    write_summary(out)
    return outcome


class _Tracker:
    def __init__(self, total: int, on_status: Callable[[StudyStatus], None] | None, progress: Callable[[str], None]) -> None:
        self.total = total
        self.on_status = on_status
        self.progress = progress
        self.started = time.perf_counter()
        self.finished = self.failed = self.busy = 0
        self.running: dict[str, CellProgress] = {}
        self.times: list[float] = []
        self.parallel = 1

    def status(self) -> StudyStatus:
        left = self.total - self.finished - self.failed - self.busy
        pending = left - len(self.running)
        eta = None
        if self.times:
            mean = sum(self.times) / len(self.times)
            eta = mean * left / self.parallel
        return StudyStatus(self.total, self.finished, self.failed, self.busy, dict(self.running), pending, time.perf_counter() - self.started, eta)

    def update(self) -> None:
        if self.on_status is not None:
            self.on_status(self.status())

    def start(self, task: CellTask) -> None:
        self.running[task.name] = CellProgress(None, task.config.protocol.stop_on_goal)
        self.update()

    def stage(self, name: str, stage: Any) -> None:
        if name in self.running:
            self.running[name] = self.running[name]._replace(stage=stage)
            self.update()

    def finish(self, result: CellOutcome, *, measured: bool = True) -> None:
        self.running.pop(result.name, None)
        if result.status in ("done", "skipped"):
            self.finished += 1
            if measured and result.status == "done":
                self.times.append(result.wall_time_s)
        elif result.status == "failed":
            self.failed += 1
        elif result.status == "busy":
            self.busy += 1
        if measured:
            s = self.status()
            counts = f"[{s.finished}/{s.total} finished, {s.failed} failed, {len(s.running)} running]"
            if result.status == "done":
                goal = "goal reached" if result.goal else "goal not reached"
                self.progress(f"{result.name}: done in {result.wall_time_s:.1f} s ({goal}, {result.evaluations} evaluations) {counts}")
            elif result.status == "skipped":
                self.progress(f"{result.name}: finished before {counts}")
            elif result.status == "busy":
                self.progress(f"{result.name}: skipped, {result.error} {counts}")
            else:
                self.progress(f"{result.name}: FAILED ({result.error}) {counts}")
        self.update()


def _serial_cells(tasks: list[CellTask], tracker: _Tracker) -> Iterator[CellOutcome]:
    for task in tasks:
        tracker.start(task)
        yield run_cell(task, on_iteration=lambda p, name=task.name: tracker.stage(name, p))


def _cell_process(conn: Any, task: CellTask) -> None:
    """A worker process: one cell, its progress and its outcome sent up the pipe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the study, which stops the cells

    def on_sigterm(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_sigterm)
    try:
        result = run_cell(task, on_iteration=lambda p: conn.send(("stage", p)))
    except KeyboardInterrupt:
        result = CellOutcome(task.name, "interrupted")
    conn.send(("outcome", result))
    conn.close()


def _process_cells(tasks: list[CellTask], workers: int, tracker: _Tracker) -> Iterator[CellOutcome]:
    """At most ``workers`` cells at a time, each in its own fresh (spawned) process. A process
    that dies takes only its own cell with it."""
    from multiprocessing.connection import wait

    ctx = mp.get_context("spawn")
    queue = deque(tasks)
    running: dict[Any, tuple[Any, Any, CellTask]] = {}  # conn -> (process, conn, task)
    results: dict[str, CellOutcome] = {}
    try:
        while queue or running:
            while queue and len(running) < workers:
                task = queue.popleft()
                parent, child = ctx.Pipe(duplex=False)
                proc = ctx.Process(target=_cell_process, args=(child, task), name=f"lccfw-cell-{task.name}", daemon=False)
                proc.start()
                child.close()
                running[parent] = (proc, parent, task)
                tracker.start(task)
            watched = {}
            for conn, (proc, _, _) in running.items():
                watched[conn] = conn
                watched[proc.sentinel] = conn
            tracker.update()  # at least every second: the display's elapsed time and ETA move on
            for ready in wait(list(watched), timeout=1.0):
                conn = watched[ready]
                if conn not in running:
                    continue
                proc, _, task = running[conn]
                try:
                    while conn.poll():
                        kind, payload = conn.recv()
                        if kind == "stage":
                            tracker.stage(task.name, payload)
                        else:
                            results[task.name] = payload
                except (EOFError, OSError):
                    pass
                if task.name in results or not proc.is_alive():
                    proc.join()
                    del running[conn]
                    conn.close()
                    result = results.get(task.name) or CellOutcome(
                        task.name, "failed", f"its process exited with code {proc.exitcode} before the cell ended"
                    )
                    if result.status == "failed" and task.name not in results:
                        _write_error(task, result.error)
                    yield result
    finally:
        for proc, conn, _ in running.values():  # stopped early (Ctrl-C): the cells save their state
            if proc.is_alive():
                proc.terminate()
        for proc, conn, _ in running.values():
            proc.join(30)
            if proc.is_alive():
                proc.kill()
                proc.join()
            conn.close()


def _write_error(task: CellTask, message: str | None) -> None:
    try:
        atomic_write_json(task.run_dir / ERROR_FILE, {"kind": "error", "cell": task.name, "during": "the cell's process", "message": message})
    except OSError:
        pass


def _ray_cell(task: CellTask) -> CellOutcome:
    try:
        return run_cell(task)
    except KeyboardInterrupt:  # ray.cancel
        return CellOutcome(task.name, "interrupted")


class _RayCells:
    """One Ray task per cell (``num_cpus=1``), at most ``workers`` in flight (None: every CPU of
    the cluster). Every node must see the study directory (a shared file system)."""

    def __init__(self, address: str | None, workers: int | None) -> None:
        from lccfw.executors.ray_ import init_ray, ray

        self._ray = ray
        self._started = init_ray(address, num_cpus=workers)
        self.workers = workers or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remote = ray.remote(num_cpus=1, max_retries=0)(_ray_cell)

    def run(self, tasks: list[CellTask], tracker: _Tracker) -> Iterator[CellOutcome]:
        ray = self._ray
        tracker.parallel = max(1, min(self.workers, len(tasks) or 1))
        queue = deque(tasks)
        busy: dict[Any, CellTask] = {}
        try:
            while queue or busy:
                while queue and len(busy) < self.workers:
                    task = queue.popleft()
                    busy[self._remote.remote(task)] = task
                    tracker.start(task)
                [ref], _ = ray.wait(list(busy), num_returns=1)
                task = busy.pop(ref)
                try:
                    yield ray.get(ref)
                except ray.exceptions.RayError as exc:
                    message = f"its Ray task failed: {type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''}"
                    _write_error(task, message)
                    yield CellOutcome(task.name, "failed", message)
        finally:
            for ref in busy:
                ray.cancel(ref)
            if busy:
                ray.wait(list(busy), num_returns=len(busy), timeout=30)

    def close(self) -> None:
        if self._started:
            self._ray.shutdown()
            self._started = False
