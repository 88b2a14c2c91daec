"""Reading a config: TOML files and ``--set`` overrides checked as data, the robot's own task
defaults applied, validated into a :class:`~lccfw.core.config.Config` with dotted error paths;
and a config written back as config.toml."""

from __future__ import annotations

import copy
import math
import tomllib
from pathlib import Path
from typing import Any, get_args

import tomli_w
from pydantic import BaseModel, ValidationError

from lccfw.core.config import TOML_INT_MAX, Config
from lccfw.core.description import load_description
from lccfw.core.exceptions import InvalidConfig, did_you_mean
from lccfw.core.robot_toml import ROBOT_TASK_KEYS

__all__ = [
    "load_config",
    "validate_config",
    "read_toml",
    "parse_set",
    "resolve_plugin_options",
    "dump_config",
    "config_document",
    "assign_key",
    "check_data",
]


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
_PLUGIN_CHOICES = (
    ("backend", "name", None),
    ("learner", "name", None),
    ("controller", "layer1", ("layer1_options",)),
    ("controller", "layer2", ("layer2_options",)),
)


#: the command-line option behind each key ``cli`` can set (for "(from --iterations)")
_CLI_FLAGS = {
    "backend.name": "backend",
    "learner.name": "learner",
    "protocol.iterations": "iterations",
    "controller.layer1": "layer1",
    "controller.layer2": "layer2",
}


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
        raise InvalidConfig(
            f"invalid configuration: {path} is {data}, outside the integers a config file can hold (-2**63 to 2**63 - 1){where}"
        )
    if isinstance(data, float) and not math.isfinite(data):
        raise InvalidConfig(
            f"invalid configuration: {path} must be a finite number{_valid_range(path)}, got {data}{where}"
        )


def _valid_range(path: str) -> str:
    """The valid range of the config key at dotted ``path`` for an error message (' in [lo, hi]',
    ' >= lo', ...), from its model's field constraints; '' for a key without any or not a field
    of :class:`Config`."""
    model: Any = Config
    *sections, key = path.split(".")
    for part in sections:
        field = model.model_fields.get(part)
        model = field.annotation if field is not None else None
        if not (isinstance(model, type) and issubclass(model, BaseModel)):
            return ""
    field = model.model_fields.get(key)
    if field is None:
        return ""
    lo = hi = None
    for m in field.metadata:
        for name, side in (("ge", "[{}"), ("gt", "({}"), ("le", "{}]"), ("lt", "{})")):
            bound = getattr(m, name, None)
            if bound is not None:
                text = side.format(f"{bound:g}" if isinstance(bound, float) else bound)
                lo, hi = (text, hi) if name in ("ge", "gt") else (lo, text)
    if lo and hi:
        return f" in {lo}, {hi}"
    if lo:
        return f" {'>=' if lo[0] == '[' else '>'} {lo[1:]}"
    if hi:
        return f" {'<=' if hi[-1] == ']' else '<'} {hi[:-1]}"
    return ""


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


def config_document(
    config: Config, resolved: dict[str, dict[str, Any]], *, exclude: set[str] | None = None
) -> dict[str, Any]:
    """The config as plain data, each plugin section completed by its resolved options.

    The same for a config and for that config written out and read back (``config.toml``)."""
    data = config.model_dump(mode="json", exclude_none=True, exclude=exclude)  # TOML has no null: unset stays unset
    if config.protocol.conditions is None and "protocol" in data:
        data["protocol"].pop("aggregate", None)  # only with conditions (a run without them is written as before them)
    if not config.task.setpoint_ramp_s and "task" in data:
        data["task"].pop(
            "setpoint_ramp_s", None
        )  # only with a ramp (a run without one is written, and hashed, as before)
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
