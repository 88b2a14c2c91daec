"""Studies: one base config, a grid of config values, and evaluations of every run.

``lccfw study STUDY.toml --out DIR`` runs every cell of the grid as an ordinary run directory
``DIR/runs/<cell>/`` (what ``lccfw run`` would write with that cell's config), then evaluates each
learned controller as ``[evaluate]`` asks, and writes the summary (:mod:`lccfw.study.summary`)::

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
    transfer_matrix.png  (lccfw.study.summary; rebuilt from the run directories alone)

A cell's name is its grid values, ``key=value`` joined by ``,`` in grid order
(``seed=0,backend.name=mujoco``), characters other than letters, digits and ``._+=,-`` replaced
by ``_``; a name that two cells would share, or longer than :data:`MAX_NAME` characters, ends in
``~`` and 8 hex digits of a hash of the cell's values. A grid without keys has one cell, ``base``.

:class:`Study` is plain data built from a TOML document, so a built-in study (``lccfw reproduce``)
is a document shipped with lccfw and run by :func:`~lccfw.study.runner.run_study`. How cells run
(alone, locked, resumed): :mod:`lccfw.study.runner` and :mod:`lccfw.study.cell`.
"""

from __future__ import annotations

import copy
import hashlib
import json
import re
from dataclasses import dataclass, fields
from itertools import product
from pathlib import Path
from typing import Any

import tomli_w

from lccfw.core.config import Config, ExecutionConfig
from lccfw.core.config_load import assign_key, config_document, parse_set, read_toml, validate_config
from lccfw.core.exceptions import InvalidConfig, LccfwError, RunDirectoryError, did_you_mean
from lccfw.core.io import atomic_write_text
from lccfw.core.plugins import get_registry
from lccfw.sim.perturbations import RobustnessOptions
from lccfw.sim.robot import unsupported_perturbation

__all__ = [
    "STUDY_FILE",
    "RUNS_DIR",
    "ERROR_FILE",
    "MAX_NAME",
    "Cell",
    "RobustnessPlan",
    "Study",
    "load_study",
    "read_study_dir",
    "prepare_study_dir",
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

    options: Any  # lccfw.sim.perturbations.RobustnessOptions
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
                raise InvalidConfig(
                    f"unknown study table '[{key}]'{where} (tables: {', '.join(_TABLES)}).{did_you_mean(key, _TABLES)}"
                )
        for key in _TABLES:
            if key in doc and not isinstance(doc[key], dict):
                raise InvalidConfig(f"'{key}' must be a table ([{key}]), got {doc[key]!r}{where}")
        head = doc.get("study", {})
        for key in head:
            if key not in _STUDY_KEYS:
                raise InvalidConfig(
                    f"unknown key '{key}' in [study]{where} (keys: {', '.join(_STUDY_KEYS)}).{did_you_mean(key, _STUDY_KEYS)}"
                )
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
                raise InvalidConfig(
                    f"[grid] {key} must be a list of values, got {_toml(values)} (write {key} = [{_toml(values)}]){where}"
                )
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
            raise InvalidConfig(
                f"[evaluate] set overrides the evaluations of [evaluate] backends, which lists none{where}"
            )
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
        from lccfw.learning.experiment import Experiment

        registry = get_registry()
        for b in (*self.evaluate_backends, *(self.robustness.backends if self.robustness else ())):
            registry.get("backend", b)  # the registry's message, with did-you-mean
        robust = (
            list(self.robustness.backends)
            if self.robustness and self.robustness.backends
            else sorted(registry.names("backend"))
        )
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
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise InvalidConfig(
            f'[evaluate] set must be a list of "key=value" strings (e.g. ["task.end_on_fall=false"]), got {_toml(value)}{where}'
        )
    for item in value:
        try:
            keys, _ = parse_set(item)
        except InvalidConfig:
            raise InvalidConfig(
                f'[evaluate] set expects "key=value" with a dotted key (e.g. "task.end_on_fall=false"), got {_toml(item)}{where}'
            ) from None
        key = ".".join(keys)
        if key in ("backend", "backend.name") or key.startswith("execution"):
            what = (
                "the engines are [evaluate] backends"
                if key.startswith("backend")
                else "an evaluation's episodes run serially"
            )
            raise InvalidConfig(f"[evaluate] set cannot set '{key}': {what}{where}")
    return value


def _robustness_plan(table: Any, where: str) -> RobustnessPlan:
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
    message = str(exc)
    for f in fields(RobustnessOptions):
        message = message.replace(f"--{f.name.replace('_', '-')}", f.name)
    return f"[evaluate.robustness] {message}"


def _evaluation_experiment(resolved: dict[str, Any], backend: str, overrides: tuple[str, ...] = ()) -> Any:
    """The experiment ``lccfw evaluate`` builds to run a cell's controller on ``backend`` (with
    ``--set`` ``overrides``): the cell's config with that backend, the training engine's options
    left out (as load_config does for a --backend that changes a config file's backend)."""
    from lccfw.learning.experiment import Experiment

    data = json.loads(json.dumps(resolved))
    if data.get("backend", {}).get("name") != backend:
        data["backend"] = {"name": backend}
    for item in overrides:
        keys, value = parse_set(item)
        assign_key(data, keys, value, item)
    try:
        return Experiment(validate_config(data), learner=False)
    except LccfwError as exc:
        raise type(exc)(f"its controller cannot be evaluated on {backend}: {exc}") from None


def _engine_key(seen: dict[str, Any], experiment: Any) -> None:
    """Keep one experiment per engine setting (backend, its options, robot, time steps)."""
    c = experiment.config
    key = json.dumps(
        [
            c.backend.name,
            experiment.resolved_plugin_options()["backend"],
            c.robot,
            c.task.physics_dt,
            c.task.control_dt,
        ],
        sort_keys=True,
    )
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
        raise RunDirectoryError(
            f"--out '{out}' is a non-empty directory without {STUDY_FILE}; choose a new directory or remove it first"
        )


def _first_difference(held: Study, new: Study) -> str:
    a, b = _flatten(held.document()), _flatten(new.document())
    a.pop("study.description", None)
    b.pop("study.description", None)
    for key in dict.fromkeys([*a, *b]):
        if a.get(key, "<unset>") != b.get(key, "<unset>"):
            return f"its {STUDY_FILE} has {key} = {_toml(a[key]) if key in a else '(unset)'}, this study {_toml(b[key]) if key in b else '(unset)'}"
    return "its grid keys are in another order, which names the cells differently"
