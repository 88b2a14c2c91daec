"""TOML -> validated configuration. Unknown keys are errors; every problem names its dotted path.

Precedence: command-line options > ``--set key=value`` > config file > defaults. The fully
resolved config (plugin options included) is written into every run directory as
``config.toml``; ``lccfw run --config RUN_DIR/config.toml`` repeats the run exactly.
"""

from __future__ import annotations

import copy
import math
import os
import re
import tomllib
from pathlib import Path
from typing import Any, Literal, get_args

import tomli_w
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from lccfw.core.description import ROBOT_TASK_KEYS
from lccfw.core.exceptions import InvalidConfig, did_you_mean

__all__ = ["Config", "load_config", "validate_config", "read_toml", "parse_set", "resolve_plugin_options", "dump_config", "config_document"]


#: the largest integer TOML (and so config.toml) can hold
TOML_INT_MAX = 2**63 - 1
#: bounds on the size of one episode and of one run (far beyond any real use; they catch typos
#: such as task.duration=1e9, which would allocate hundreds of GiB)
MAX_DURATION_S = 3600.0
MAX_CONTROL_STEPS = 1_000_000
MAX_ITERATIONS = 1_000_000


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class TaskConfig(_Section):
    """The one-leg equilibrium task (paper, section 4.2)."""

    joints: list[str] = Field(["back_roll", "left_hip_pitch", "left_knee_pitch"], min_length=1)
    setpoints: list[float] = Field([0.4, 1.5, 1.5], min_length=1, description="[rad]")
    duration: float = Field(12.0, gt=0, le=MAX_DURATION_S, description="episode length [s]")
    control_dt: float = Field(0.032, gt=0, le=1.0, description="control period [s]")
    physics_dt: float = Field(0.004, ge=1e-5, le=1.0, description="physics step [s]")
    error_weight: float = Field(1.0, ge=0)
    velocity_weight: float = Field(1.0, ge=0)
    fall_penalty_per_s: float = Field(100.0, ge=0, description="cost per second on the ground")
    lifted_foot: str = "left_foot"
    goal_tolerance_rad: float = Field(
        0.1, gt=0, description="the goal: every task joint within this of its set point at the end [rad] (and on the stance foot alone, CoM over it, never fell)"
    )
    end_on_fall: bool = Field(
        True, description="stop simulating an episode once it has fallen and charge its remaining samples as time on the ground at the pose of the fall"
    )
    hold_s: float = Field(
        10.0,
        ge=0,
        le=MAX_DURATION_S,
        description="the held goal: a goal at T counts only if the same controller, simulated this long past T (whole control steps, at least this), keeps it "
        "(on the stance foot alone, task joints within the tolerance, CoM at least goal_margin_m inside the stance sole) [s]; "
        "0: judged at T alone. Not part of the cost",
    )
    goal_margin_m: float = Field(
        0.001,
        ge=0,
        le=1.0,
        description="the held goal: the CoM projection at least this far inside the stance sole from T to the end of the hold [m] "
        "(a third of the goal posture's own static margin on humanoid25, 2.95 mm)",
    )
    rest_joint_speed_rad_s: float = Field(
        0.05, gt=0, le=1e3, description="the held goal: at rest at T, every task joint at most this fast [rad/s]"
    )
    rest_com_speed_m_s: float = Field(
        0.005, gt=0, le=1e3, description="the held goal: at rest at T, the CoM's horizontal speed at most this [m/s]"
    )

    @model_validator(mode="after")
    def _consistent(self) -> TaskConfig:
        if len(self.joints) != len(self.setpoints):
            raise ValueError(f"task.joints has {len(self.joints)} entries but task.setpoints has {len(self.setpoints)}")
        ratio = self.control_dt / self.physics_dt
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"task.control_dt ({self.control_dt} s) must be a whole multiple of task.physics_dt ({self.physics_dt} s)"
            )
        if self.duration < self.control_dt:
            raise ValueError(f"task.duration ({self.duration} s) must be at least one control period ({self.control_dt} s)")
        if self.duration / self.control_dt > MAX_CONTROL_STEPS:
            raise ValueError(
                f"task.duration ({self.duration} s) is more than {MAX_CONTROL_STEPS} control periods of {self.control_dt} s; "
                "shorten it or lengthen task.control_dt"
            )
        if (self.duration + self.hold_s) / self.control_dt > MAX_CONTROL_STEPS:
            raise ValueError(
                f"task.duration + task.hold_s ({self.duration} + {self.hold_s} s) is more than {MAX_CONTROL_STEPS} control "
                f"periods of {self.control_dt} s; shorten them or lengthen task.control_dt"
            )
        return self


class FallConfig(_Section):
    com_height_ratio: float = Field(0.6, gt=0, lt=1, description="on the ground below this fraction of the standing CoM height")
    max_unsupported_s: float = Field(0.5, gt=0, description="fell when the CoM is outside the support polygon this long [s]")


class ControllerConfig(_Section):
    layer1: str = "pid"
    layer2: str = "linear"
    layer1_options: dict[str, Any] = {}
    layer2_options: dict[str, Any] = {}


class PluginSection(BaseModel):
    """``name`` selects the plugin; every other key is validated by that plugin's options model."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)
    name: str


class BackendSection(PluginSection):
    name: str = "pybullet"


class LearnerSection(PluginSection):
    name: str = "wp"


#: the name a condition may not take: history.csv's rows of the learner's aggregate cost
AGGREGATE_ROW = "aggregate"
#: the name of the one condition of a run without ``protocol.conditions`` (history.csv's ``condition``)
NOMINAL_CONDITION = "nominal"
#: the perturbation keys of a condition: (key, the limit it stays below, what the value is), as
#: ``lccfw robustness`` validates its options of the same names
CONDITION_PERTURBATIONS = (
    ("mass", 1.0, "a fraction in [0, 1): every mass stays > 0"),
    ("friction", 1.0, "a fraction in [0, 1): friction stays > 0"),
    ("joint_noise", math.pi, "an angle in [0, pi) rad"),
    ("delay", math.inf, "a whole number of control steps >= 0"),
    ("sensor_noise", math.inf, "a standard deviation >= 0 rad"),
    ("push", math.inf, "a force >= 0 N"),
)
_CONDITION_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,63}$")


class ConditionConfig(_Section):
    """One condition the candidates are evaluated under (``[[protocol.conditions]]``): an engine
    and the perturbations of ``lccfw robustness`` (:mod:`lccfw.analysis.robustness`), drawn afresh for
    every evaluation (``per_evaluation``), once per learner iteration and shared by its candidates
    (``per_iteration``), or once for the whole run (``fixed``)."""

    name: str
    backend: str | None = Field(None, description="a registered backend; default: the run's backend.name")
    options: dict[str, Any] | None = Field(
        None, description="the backend's options for this condition; default: the run's [backend] options on the run's backend, "
        "the engine's defaults on another one"
    )
    draw: Literal["per_evaluation", "per_iteration", "fixed"] = "per_evaluation"
    mass: float = Field(0.0, description="FRAC: every link's mass and inertia times a factor uniform in [1 - FRAC, 1 + FRAC]")
    friction: float = Field(0.0, description="FRAC: the foot/floor friction times a factor uniform in [1 - FRAC, 1 + FRAC]")
    joint_noise: float = Field(0.0, description="every joint's initial angle plus uniform noise in [-RAD, RAD] [rad]")
    delay: int = Field(0, description="commands applied this many control steps late")
    sensor_noise: float = Field(0.0, description="Gaussian noise of this standard deviation on the measured task joint angles [rad]")
    push: float = Field(0.0, description="a horizontal push of this force on the torso, 0.1 s at a random time [N]")

    @property
    def perturbed(self) -> bool:
        return any(getattr(self, key) for key, _, _ in CONDITION_PERTURBATIONS)


#: default learner iterations per stage-1 joint (the paper's stage 1: each PID alone)
STAGE1_ITERATIONS = 40
#: default stage-2 budget in learner iterations (2000 evaluations with wp); with stop_on_goal stage 2
#: usually stops much earlier, at the first evaluation that reaches the goal
STAGE2_ITERATIONS = 1000


class ProtocolConfig(_Section):
    """The paper's two-stage learning protocol (section 4.3)."""

    iterations: int | None = Field(
        None, ge=0, le=MAX_ITERATIONS, description="learner iterations of every learning stage (per joint in stage 1); unset: 40 per "
        "stage-1 joint, and stage 2 until the goal (stop_on_goal) or 1000 iterations"
    )
    stage1_iterations: int | None = Field(None, ge=0, le=MAX_ITERATIONS, description="stage-1 iterations per joint (default: iterations, else 40)")
    stage2_iterations: int | None = Field(None, ge=0, le=MAX_ITERATIONS, description="stage-2 iterations (default: iterations, else 1000)")
    stage1: bool = True
    stage2: bool = True
    suspended_joints: list[str] = Field(
        ["left_hip_pitch", "left_knee_pitch"],
        description="joints whose stage-1 PID learns with the base held in the air (no risk of falling)",
    )
    suspension_height: float = Field(0.1, ge=0, le=10, description="how far above standing the base is held [m]")
    select: Literal["best", "last"] = Field("best", description="keep the best evaluated or the last parameters")
    # stopping criteria, checked at every iteration of every learning stage (iterations always apply)
    max_evaluations: int | None = Field(
        None, ge=1, le=TOML_INT_MAX, description="a learning stage stops before an iteration that would take it past this many evaluations"
    )
    stage1_target_cost: float | None = Field(None, description="a stage-1 joint stops once an evaluation costs at most this")
    stage2_target_cost: float | None = Field(None, description="stage 2 stops once an evaluation costs at most this")
    patience: int | None = Field(None, ge=1, le=TOML_INT_MAX, description="a stage stops after this many iterations without a new best cost")
    stop_on_one_leg: bool = Field(False, description="stage 2 stops after the first iteration with a one-leg stand that did not fall, and keeps it")
    stop_on_goal: bool = Field(True, description="stage 2 stops after the first iteration with an evaluation that reaches the goal, and keeps it")
    conditions: list[ConditionConfig] | None = Field(
        None, description="evaluate every candidate under each of these conditions (default: the paper's single nominal condition)"
    )
    aggregate: Literal["mean", "max"] = Field("mean", description="a candidate's cost under several conditions: the mean or the max of theirs")

    @model_validator(mode="after")
    def _conditions(self) -> ProtocolConfig:
        if self.conditions is None:
            if self.aggregate != "mean":
                raise ValueError(
                    f"protocol.aggregate is '{self.aggregate}', but there are no protocol.conditions to aggregate over; "
                    "add [[protocol.conditions]] tables, or leave protocol.aggregate out"
                )
            return self
        if not self.conditions:
            raise ValueError(
                "protocol.conditions is an empty list; give at least one [[protocol.conditions]] table, "
                "or leave the key out for the single nominal condition"
            )
        seen: dict[str, int] = {}
        for k, c in enumerate(self.conditions):
            where = f"protocol.conditions[{k}]"
            if not _CONDITION_NAME.match(c.name):
                raise ValueError(
                    f"{where}.name must be 1 to 64 letters, digits, '.', '_', '+' or '-' (not starting with one of the last four), got {c.name!r}"
                )
            if c.name == AGGREGATE_ROW:
                raise ValueError(f"{where}.name cannot be '{AGGREGATE_ROW}': history.csv names the rows of the aggregate cost so")
            if c.name in seen:
                raise ValueError(f"{where}.name '{c.name}' is the name of protocol.conditions[{seen[c.name]}] already; each condition needs its own name")
            seen[c.name] = k
            for key, upper, what in CONDITION_PERTURBATIONS:
                value = getattr(c, key)
                if not (math.isfinite(value) and 0 <= value < upper):
                    raise ValueError(f"{where}.{key} ('{c.name}') must be {what}, got {value}")
        return self

    def stage_iterations(self, stage: str) -> int:
        """Learner iterations of ``stage`` ("stage1": per joint, or "stage2"): its own count, else
        ``iterations``, else the defaults (:data:`STAGE1_ITERATIONS`, :data:`STAGE2_ITERATIONS`)."""
        own = self.stage1_iterations if stage == "stage1" else self.stage2_iterations
        if own is not None:
            return own
        if self.iterations is not None:
            return self.iterations
        return STAGE1_ITERATIONS if stage == "stage1" else STAGE2_ITERATIONS


#: the default number of local workers is the number of cores, at most this
MAX_DEFAULT_WORKERS = 8


class ExecutionConfig(_Section):
    """How episodes are evaluated. Results do not depend on it: it is not part of the config hash."""

    executor: Literal["serial", "process", "ray"] | None = Field(None, description="default: process if workers > 1, else serial")
    workers: int | None = Field(None, ge=1, le=4096, description="worker processes or Ray actors (default: this machine's cores, at most 8; ray: every CPU of the cluster)")
    ray_address: str | None = Field(None, description="an existing Ray cluster ('auto', 'ray://host:10001'); default: start a local one")

    @model_validator(mode="after")
    def _consistent(self) -> ExecutionConfig:
        if self.executor == "serial" and self.workers not in (None, 1):
            raise ValueError(f"the serial executor runs 1 worker, but workers is {self.workers}; use the process or ray executor")
        if self.ray_address is not None and self.executor not in (None, "ray"):
            raise ValueError(f"a Ray address ('{self.ray_address}') needs the ray executor, not '{self.executor}'")
        return self

    @property
    def kind(self) -> str:
        if self.executor is not None:
            return self.executor
        if self.ray_address is not None:
            return "ray"
        return "process" if self.local_workers > 1 else "serial"

    @property
    def local_workers(self) -> int:
        """Workers on this machine: ``workers``, else (serial excepted) the cores this process may
        use, at most :data:`MAX_DEFAULT_WORKERS` (a wp iteration has 2 candidates; a larger default
        only starts idle processes)."""
        if self.workers is not None:
            return self.workers
        if self.executor == "serial":
            return 1
        return max(1, min(MAX_DEFAULT_WORKERS, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)))


class Config(_Section):
    seed: int = Field(0, ge=0, le=TOML_INT_MAX)
    robot: str = "humanoid25"
    backend: BackendSection = BackendSection()
    learner: LearnerSection = LearnerSection()
    controller: ControllerConfig = ControllerConfig()
    task: TaskConfig = TaskConfig()
    fall: FallConfig = FallConfig()
    protocol: ProtocolConfig = ProtocolConfig()
    execution: ExecutionConfig = ExecutionConfig()


def parse_set(item: str) -> tuple[list[str], Any]:
    """``"task.duration=2"`` -> (["task", "duration"], 2). Values are TOML (strings may be bare)."""
    key, sep, raw = item.partition("=")
    key = key.strip()
    if not sep or not key or any(not part for part in key.split(".")):
        raise InvalidConfig(f"--set expects key=value with a dotted key (e.g. task.duration=2), got '{item}'")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return key.split("."), value


def read_toml(path: Path) -> dict[str, Any]:
    try:
        return tomllib.loads(Path(path).read_bytes().decode("utf-8"))
    except FileNotFoundError:
        raise InvalidConfig(f"config file '{path}' does not exist") from None
    except IsADirectoryError:
        raise InvalidConfig(f"config file '{path}' is a directory, not a TOML file") from None
    except OSError as exc:
        raise InvalidConfig(f"config file '{path}' cannot be read: {exc.strerror or exc}") from None
    except UnicodeDecodeError as exc:
        raise InvalidConfig(f"config file '{path}' is not TOML: it is not UTF-8 text (byte {exc.start})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InvalidConfig(f"config file '{path}' is not valid TOML: {exc}") from None


#: (table, key naming the plugin, keys holding that plugin's options; None: every other key)
_PLUGIN_CHOICES = (("backend", "name", None), ("learner", "name", None), ("controller", "layer1", ("layer1_options",)), ("controller", "layer2", ("layer2_options",)))


#: the command-line option behind each key ``cli`` can set (for "(from --iterations)")
_CLI_FLAGS = {"backend.name": "backend", "learner.name": "learner", "protocol.iterations": "iterations", "controller.layer1": "layer1", "controller.layer2": "layer2"}


def check_data(data: Any, path: str = "", origin: dict[str, str] | None = None, *, top: str = "") -> None:
    """Every float finite and every integer one TOML can hold, anywhere in ``data`` (a config
    document, plugin options included); else :class:`InvalidConfig` naming the dotted path."""
    top = top or path
    if isinstance(data, dict):
        for k, v in data.items():
            check_data(v, f"{path}.{k}" if path else str(k), origin)
        return
    if isinstance(data, list | tuple):
        for i, v in enumerate(data):
            check_data(v, f"{path}[{i}]", origin, top=top)
        return
    where = (origin or {}).get(top, "")
    where = f" ({where})" if where else ""
    if isinstance(data, int) and not isinstance(data, bool) and not -TOML_INT_MAX - 1 <= data <= TOML_INT_MAX:
        raise InvalidConfig(f"invalid configuration: {path} is {data}, outside the integers a config file can hold (-2**63 to 2**63 - 1){where}")
    if isinstance(data, float) and not math.isfinite(data):
        raise InvalidConfig(f"invalid configuration: {path} must be a finite number, got {data}{where}")


def load_config(path: Path | None = None, overrides: list[str] = (), cli: dict[str, Any] | None = None) -> Config:
    """Defaults < file < ``--set`` overrides < explicit CLI options (dotted key -> value).

    When an override chooses another plugin than the file (``--backend mujoco`` on a PyBullet
    run's config), the file's options for the plugin it named are dropped: they belong to that
    plugin. Options given with ``--set`` are kept.
    """
    origin: dict[str, str] = {}
    data: dict[str, Any] = copy.deepcopy(read_toml(path)) if path is not None else {}
    for key in _flatten(data):
        origin[key] = f"in {path}"
    chosen = {(t, k): _chosen(data, t, k) for t, k, _ in _PLUGIN_CHOICES}
    for item in overrides:
        keys, value = parse_set(item)
        assign_key(data, keys, value, item)
        origin[".".join(keys)] = f"from --set {item}"
    for key, value in (cli or {}).items():
        if value is not None:
            assign_key(data, key.split("."), value, key)
            origin[key] = f"from --{_CLI_FLAGS.get(key, key)}"
    for table, key, option_keys in _PLUGIN_CHOICES:
        section = data.get(table)
        if path is None or not isinstance(section, dict) or _chosen(data, table, key) == chosen[(table, key)]:
            continue
        for name in [n for n in section if n != key and (option_keys is None or n in option_keys)]:
            _drop_file_keys(section, name, f"{table}.{name}", origin)
    return validate_config(data, origin)


def validate_config(data: dict[str, Any], origin: dict[str, str] | None = None) -> Config:
    """A config document (nested tables, as a config file holds) validated into a :class:`Config`
    as :func:`load_config` validates one: the chosen robot's ``[task]`` defaults filled in for the
    task keys it leaves unset, then every key checked; else :class:`InvalidConfig` naming each bad
    dotted key, with ``origin[key]`` ("in FILE", "from --set ...") after it."""
    origin = {} if origin is None else origin
    data = copy.deepcopy(data)
    _robot_task_defaults(data, origin)
    check_data(data, origin=origin)
    try:
        return Config.model_validate(data)
    except ValidationError as exc:
        raise InvalidConfig(_format_errors(exc, Config, origin)) from None


def _robot_task_defaults(data: dict[str, Any], origin: dict[str, str]) -> None:
    """The chosen robot's ``[task]`` table (robot.toml) as defaults of the task keys that the file,
    ``--set`` and the options left unset: defaults < robot < file < --set < options. The joints and
    their set points go together, and the suspended joints with the joints: giving either of the
    first two takes none of the three from the robot."""
    robot = data.get("robot", Config.model_fields["robot"].default)
    if not isinstance(robot, str):
        return  # the model's validation names it
    from lccfw.core.description import load_description

    table = load_description(robot).task_defaults
    if not table:
        return
    given = {key for key in ROBOT_TASK_KEYS.values() if _has(data, key)}
    paired = {"task.joints", "task.setpoints", "protocol.suspended_joints"}
    for name, key in ROBOT_TASK_KEYS.items():
        if name not in table or key in given or (key in paired and given & {"task.joints", "task.setpoints"}):
            continue
        section, field = key.split(".")
        target = data.setdefault(section, {})
        if isinstance(target, dict):
            target[field] = copy.deepcopy(table[name])
            origin[key] = f"from the [task] table of robot '{robot}'"


def _has(data: dict[str, Any], key: str) -> bool:
    section, field = key.split(".")
    return isinstance(data.get(section), dict) and field in data[section]


def _drop_file_keys(table: dict[str, Any], name: str, full: str, origin: dict[str, str]) -> None:
    """Remove ``table[name]`` where it came from the config file (recursively for tables)."""
    value = table[name]
    if isinstance(value, dict):
        for sub in list(value):
            _drop_file_keys(value, sub, f"{full}.{sub}", origin)
        if not value:
            table.pop(name)
    elif origin.get(full, "").startswith("in "):
        table.pop(name)


def _chosen(data: dict[str, Any], table: str, key: str) -> Any:
    section = data.get(table)
    default = getattr(Config.model_fields[table].default, key)
    return section.get(key, default) if isinstance(section, dict) else default


def resolve_plugin_options(section: str, options_model: type[BaseModel], values: dict[str, Any]) -> BaseModel:
    """Validate a plugin's options (``learner.sigma`` ...) with the plugin's own model."""
    try:
        return options_model.model_validate(values)
    except ValidationError as exc:
        raise InvalidConfig(_format_errors(exc, options_model, {}, prefix=section)) from None


def config_document(config: Config, resolved: dict[str, dict[str, Any]], *, exclude: set[str] | None = None) -> dict[str, Any]:
    """The config as plain data, each plugin section completed by its resolved options.

    The same for a config and for that config written out and read back (``config.toml``)."""
    data = config.model_dump(mode="json", exclude_none=True, exclude=exclude)  # TOML has no null: unset stays unset
    if config.protocol.conditions is None and "protocol" in data:
        data["protocol"].pop("aggregate", None)  # only with conditions (a run without them is written as before them)
    for section, options in resolved.items():
        if section == "protocol.conditions":  # a list: each condition's resolved engine options
            for table, values in zip(data.get("protocol", {}).get("conditions", []), options):
                table["options"] = dict(values)
            continue
        parts = section.split(".")
        target = data
        for part in parts:
            target = target.setdefault(part, {})
        target.update(options)
    return data


def dump_config(config: Config, resolved: dict[str, dict[str, Any]]) -> str:
    """TOML of the config, with each plugin section completed by its resolved options."""
    return tomli_w.dumps(config_document(config, resolved))


def _flatten(data: dict[str, Any], prefix: str = "") -> list[str]:
    keys = []
    for k, v in data.items():
        full = f"{prefix}{k}"
        keys.extend(_flatten(v, full + ".") if isinstance(v, dict) and v else [full])
    return keys


def assign_key(data: dict[str, Any], keys: list[str], value: Any, item: str) -> None:
    """Set ``data[k1][k2]...[kn] = value`` for the dotted key ``keys`` (what ``--set`` does); ``item``
    names the key in the error when a part of it is not a table."""
    target = data
    for part in keys[:-1]:
        nxt = target.setdefault(part, {})
        if not isinstance(nxt, dict):
            raise InvalidConfig(f"cannot set '{item}': '{part}' is a value, not a table")
        target = nxt
    target[keys[-1]] = value


def _model_in(ann: Any) -> type[BaseModel] | None:
    """The model a field holds: itself, or inside ``list[...]`` / ``... | None``."""
    if isinstance(ann, type) and issubclass(ann, BaseModel):
        return ann
    for arg in get_args(ann):
        found = _model_in(arg)
        if found is not None:
            return found
    return None


def _fields_at(model: type[BaseModel], loc: tuple) -> list[str]:
    for part in loc:
        field = model.model_fields.get(str(part))
        inner = _model_in(getattr(field, "annotation", None)) if field else None
        if inner is None:
            return []
        model = inner
    return list(model.model_fields)


def _dotted(loc: tuple) -> str:
    """``("protocol", "conditions", 0, "mass")`` -> ``protocol.conditions[0].mass``."""
    out = ""
    for p in loc:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else str(p))
    return out


def _format_errors(exc: ValidationError, model: type[BaseModel], origin: dict[str, str], prefix: str = "") -> str:
    lines = []
    for err in exc.errors():
        loc = tuple(p for p in err["loc"] if not isinstance(p, int) or err["type"] != "extra_forbidden")
        path = _dotted(((prefix,) if prefix else ()) + tuple(err["loc"]))
        head = tuple(err["loc"])
        head = head[: next((i for i, p in enumerate(head) if isinstance(p, int)), len(head))]  # origin: up to a list
        where = origin.get(".".join(str(p) for p in err["loc"]), "") or origin.get(".".join(str(p) for p in head), "")
        where = f" ({where})" if where else ""
        if err["type"] == "extra_forbidden":
            name = str(loc[-1])
            valid = _fields_at(model, loc[:-1])
            lines.append(
                f"unknown config key '{path}'{where} (valid keys here: {', '.join(valid)}).{did_you_mean(name, valid)}"
            )
        elif err["type"] == "value_error":
            lines.append(f"{err['msg'].removeprefix('Value error, ')}{where}")
        else:
            msg = err["msg"][0].lower() + err["msg"][1:]
            lines.append(f"{path} {msg}, got {err.get('input')!r}{where}")
    return "invalid configuration: " + "; ".join(lines)
