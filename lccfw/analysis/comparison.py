"""Side-by-side comparison of runs and evaluations: one table, one overlay plot, RMS differences.

(Named comparison, not compare, so that the submodule never shadows the function ``lccfw.compare``.)
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lccfw.analysis.evaluate import RUN_KEYS, load_run, require_keys
from lccfw.analysis.run_dir import RESULT_FILE, held_words
from lccfw.core.datafile import DataError, read_npz
from lccfw.core.exceptions import InvalidConfig, RunDirectoryError
from lccfw.core.io import atomic_write_bytes

__all__ = [
    "Record",
    "load_record",
    "comparison_rows",
    "robustness_rows",
    "rms_difference",
    "format_table",
    "overlay_plot",
    "FORMATS",
]

FORMATS = ("markdown", "csv", "json")


@dataclass(frozen=True)
class Record:
    label: str
    path: Path
    doc: dict[str, Any]
    trajectories: dict[str, np.ndarray]
    #: the goal reached by the learned controller per engine: the record's own, and for a run
    #: that of each of its evaluations (RUN/evaluations/<backend>/)
    transfer: dict[str, bool] = field(default_factory=dict)
    #: (robustness name, backend) -> that backend's section of RUN/robustness/<name>/robustness.json
    robustness: dict[tuple[str, str], dict[str, Any]] = field(default_factory=dict)

    def theta(self, episode: str = "final") -> np.ndarray:
        return self.trajectories[f"{episode}/theta"]

    def com(self, episode: str = "final") -> np.ndarray:
        return self.trajectories[f"{episode}/com"]

    def time(self, episode: str = "final") -> np.ndarray:
        return self.trajectories[f"{episode}/time"]


def load_record(path: Path) -> Record:
    path = Path(path)
    doc = load_run(path)
    require_keys(doc, path / RESULT_FILE, RUN_KEYS[1:])
    npz = path / "trajectory.npz"
    if not npz.is_file():
        raise RunDirectoryError(f"'{path}' has no trajectory.npz")
    try:
        data = read_npz(npz.read_bytes())
    except (DataError, OSError) as exc:
        raise RunDirectoryError(f"'{npz}' cannot be read: {exc}") from None
    trajectories = {k: v for k, v in data.items() if k.startswith(("baseline/", "final/"))}
    lacking = [k for k in ("final/time", "final/theta", "final/com") if k not in trajectories]
    if lacking:
        raise RunDirectoryError(f"'{npz}' lacks the arrays {', '.join(lacking)}")
    if doc.get("kind") == "evaluation":
        label = f"{Path(str(doc.get('source_run'))).name} on {doc['backend']}"
    else:
        label = path.name
    transfer = {str(doc["backend"]): bool(doc["final"].get("goal_reached", False))}
    if isinstance(doc.get("conditions"), list):  # learned under conditions: "final" is the first condition's
        transfer = {}
        for c in doc["conditions"]:
            if not any((c.get("perturbations") or {}).values()):  # an unperturbed condition: the engine's own result
                transfer.setdefault(str(c["backend"]), bool(c["goal_reached"]))
    if doc.get("kind") != "evaluation":
        for ev in sorted((path / "evaluations").glob("*/" + RESULT_FILE)):
            other = _read_json(ev)
            try:
                transfer.setdefault(str(other["backend"]), bool(other["final"]["goal_reached"]))
            except (KeyError, TypeError) as exc:
                raise RunDirectoryError(f"'{ev}' is not an evaluation record: it lacks {exc}") from None
    return Record(label, path, doc, trajectories, transfer, _robustness_of(path))


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise RunDirectoryError(f"'{path}' cannot be read: {exc.strerror or exc}") from None
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise RunDirectoryError(f"'{path}' is not valid JSON: {exc}") from None


def _robustness_of(path: Path) -> dict[tuple[str, str], dict[str, Any]]:
    """Every ``lccfw robustness`` result of a run directory, by (name, backend)."""
    out: dict[tuple[str, str], dict[str, Any]] = {}
    for file in sorted((path / "robustness").glob("*/robustness.json")):
        doc = _read_json(file)
        try:
            for backend, section in doc["backends"].items():
                for key in ("learned", "identity"):
                    section[key]["goal_rate"], section[key]["fall_rate"], section[key]["samples"]  # noqa: B018
                out[(file.parent.name, str(backend))] = section
        except (KeyError, TypeError, AttributeError) as exc:
            raise RunDirectoryError(f"'{file}' is not a robustness record: it lacks {exc}") from None
    return out


def rms_difference(a: Record, b: Record, episode: str = "final") -> float:
    """RMS over time and task joints of the angle difference [rad] (common length if they differ)."""
    ta, tb = a.theta(episode), b.theta(episode)
    if ta.shape[1] != tb.shape[1]:
        raise InvalidConfig(f"'{a.label}' and '{b.label}' have different task joints; they cannot be compared")
    n = min(len(ta), len(tb))
    return float(np.sqrt(np.mean((ta[:n] - tb[:n]) ** 2)))


def _fmt(value: Any) -> str:
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, float):
        return f"{value:.4g}" if abs(value) < 1e4 else f"{value:.0f}"
    return str(value)


def comparison_rows(records: list[Record]) -> list[tuple[str, list[Any]]]:
    """(metric, one value per record) rows; the values are plain Python numbers, bools or strings."""
    joints = records[0].doc["task_joints"]
    for r in records[1:]:
        if r.doc["task_joints"] != joints:
            raise InvalidConfig(
                f"'{r.label}' has task joints {r.doc['task_joints']}, '{records[0].label}' has {joints}"
            )

    def col(fn):
        return [fn(r.doc) for r in records]

    def training(fn):
        # what only the training run measured: an evaluation's column shows "-", not the numbers
        # of the run it came from (they would read as the evaluation's own)
        return lambda d: "-" if d.get("kind") == "evaluation" else fn(d)

    def stage1(doc, joint):
        s = (doc.get("stage1") or {}).get(joint)
        return f"{s['initial_cost']:.4g} -> {s['cost']:.4g}" if s else "-"

    def stage2(doc):
        s = doc.get("stage2")
        return f"{s['initial_cost']:.4g} -> {s['cost']:.4g}" if s else "-"

    rows: list[tuple[str, list[Any]]] = [
        ("record", col(lambda d: d.get("kind", "run"))),
        ("backend", col(lambda d: d["backend"])),
        ("trained on", col(lambda d: d.get("trained_on", d["backend"]))),
        ("robot", col(lambda d: d["robot"])),
        ("learner", col(lambda d: d["learner"])),
        ("controller", col(lambda d: f"{d['controller']['layer1']} + {d['controller']['layer2']}")),
        ("seed", col(lambda d: d["seed"])),
        ("learning evaluations", col(training(lambda d: d["evaluations"]))),
        ("wall time [s]", col(lambda d: round(d["wall_time_s"], 1))),
    ]
    rows += [(f"stage 1 J {j}", col(training(lambda d, j=j: stage1(d, j)))) for j in joints]
    rows += [
        ("stage 2 J", col(training(stage2))),
        ("cost W = I", col(lambda d: d["baseline"]["cost"])),
        ("cost learned", col(lambda d: d["final"]["cost"])),
        ("learned reaches the goal", col(lambda d: d["final"].get("goal_reached", "-"))),
        ("learned: goal configuration at T", col(lambda d: d["final"].get("goal_at_end", "-"))),
        ("learned: held past T [s]", col(lambda d: held_words(d["final"].get("hold")))),
        ("W = I fell", col(lambda d: d["baseline"]["fell"])),
        ("learned fell", col(lambda d: d["final"]["fell"])),
        ("time on ground W = I [s]", col(lambda d: d["baseline"]["time_on_ground_s"])),
        ("time on ground learned [s]", col(lambda d: d["final"]["time_on_ground_s"])),
        ("time on one leg learned [s]", col(lambda d: d["final"].get("one_leg_time_s", "-"))),
        ("learned stands on one leg at the end", col(lambda d: d["final"]["one_leg_stand"])),
    ]
    rows += [(f"final error {j} [rad]", col(lambda d, j=j: d["final"]["final_errors_rad"][j])) for j in joints]
    rows += [
        ("CoM drift learned [m]", col(lambda d: d["final"]["com_drift_m"])),
        ("support margin at T learned [mm]", col(lambda d: _mm(d["final"].get("final_support_margin_m")))),
        (f"RMS angle diff vs {records[0].label} [rad]", [rms_difference(records[0], r) for r in records]),
    ]
    return rows + condition_rows(records) + robustness_rows(records)


def condition_rows(records: list[Record]) -> list[tuple[str, list[Any]]]:
    """For runs that learned under ``protocol.conditions``: their conditions, and the learned
    controller's cost and goal under each (by condition name; "-" where a record lacks it).
    Nothing when no record has conditions."""
    tables = [r.doc.get("conditions") if isinstance(r.doc.get("conditions"), list) else None for r in records]
    if not any(tables):
        return []
    by_name = [{c["name"]: c for c in t} if t else {} for t in tables]
    names = list(dict.fromkeys(n for t in by_name for n in t))
    rows: list[tuple[str, list[Any]]] = [
        ("conditions", [", ".join(t) if t else "-" for t in by_name]),
        ("condition aggregate", [r.doc.get("aggregate") or "-" for r in records]),
        (
            "learned reaches the goal under every condition",
            [r.doc["goal_reached"] if t else "-" for r, t in zip(records, tables)],
        ),
    ]
    for n in names:
        rows.append((f"cost learned [{n}]", [t[n]["final"]["cost"] if n in t else "-" for t in by_name]))
        rows.append((f"learned reaches the goal [{n}]", [t[n]["goal_reached"] if n in t else "-" for t in by_name]))
    return rows


def robustness_rows(records: list[Record]) -> list[tuple[str, list[Any]]]:
    """Transfer and robustness side by side: whether the learned controller reaches the goal on
    each engine (the record's own, and the run's evaluations), then for every ``lccfw robustness``
    result of any record (by name and backend) the goal and fall rates of the learned controller
    and of W = I ("-" where a record has no such result)."""
    engines = sorted({b for r in records for b in r.transfer})
    rows: list[tuple[str, list[Any]]] = [
        (f"learned reaches the goal on {b}", [r.transfer.get(b, "-") for r in records]) for b in engines
    ]
    keys = sorted({k for r in records for k in r.robustness})
    for name, backend in keys:
        where = f"[{name} on {backend}]"
        sections = [r.robustness.get((name, backend)) for r in records]
        rows.append((f"robustness samples {where}", [s["samples"] if s else "-" for s in sections]))
        for key, label in (("learned", "learned"), ("identity", "W = I")):
            rows.append((f"goal rate {label} {where}", [s[key]["goal_rate"] if s else "-" for s in sections]))
            rows.append((f"fall rate {label} {where}", [s[key]["fall_rate"] if s else "-" for s in sections]))
        rows.append(
            (
                f"median margin at T learned [mm] {where}",
                [_mm(s["learned"].get("median_final_margin_m")) if s else "-" for s in sections],
            )
        )
    return rows


def _mm(margin_m: Any) -> Any:
    """A support margin [m] of a record in millimetres; "-" where the record has none (null: no foot
    down or the base fixed; absent: written before lccfw recorded margins)."""
    return "-" if margin_m is None else round(1000.0 * float(margin_m), 3)


def format_table(records: list[Record], fmt: str = "markdown") -> str:
    if fmt not in FORMATS:
        raise InvalidConfig(f"--format must be one of {', '.join(FORMATS)}, got '{fmt}'")
    rows = comparison_rows(records)
    labels = [r.label for r in records]
    if fmt == "json":
        out = [{"label": r.label, "path": str(r.path), **{m: v[k] for m, v in rows}} for k, r in enumerate(records)]
        return json.dumps(out, indent=2)
    if fmt == "csv":
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(["metric", *labels])
        for metric, values in rows:
            writer.writerow([metric, *[_fmt(v) for v in values]])
        return buf.getvalue()
    lines = ["| metric | " + " | ".join(labels) + " |", "| --- |" + " --- |" * len(labels)]
    lines += [f"| {metric} | " + " | ".join(_fmt(v) for v in values) + " |" for metric, values in rows]
    return "\n".join(lines)


def overlay_plot(records: list[Record], path: Path) -> Path:
    """Task joint angles and CoM height of the learned controllers, one line per record."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    joints = records[0].doc["task_joints"]
    fig, axes = plt.subplots(1, len(joints) + 2, figsize=(3.8 * (len(joints) + 2), 3.4), squeeze=False)
    for r in records:
        t, theta, com = r.time(), r.theta(), r.com()
        for k, ax in enumerate(axes[0][: len(joints)]):
            ax.plot(t, theta[:, k], label=r.label)
        axes[0][-2].plot(t, com[:, 2], label=r.label)
        axes[0][-1].plot(com[:, 0], com[:, 1], label=r.label)
    for k, joint in enumerate(joints):
        axes[0][k].axhline(records[0].doc["setpoints_rad"][k], color="k", ls="--", lw=0.8)
        axes[0][k].set(title=joint, xlabel="time [s]", ylabel="angle [rad]")
    axes[0][-2].set(title="CoM height", xlabel="time [s]", ylabel="z [m]")
    axes[0][-1].set(title="CoM ground track", xlabel="x [m]", ylabel="y [m]")
    axes[0][-1].set_aspect("equal", adjustable="datalim")
    for ax in axes[0]:
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    path = Path(path)
    try:
        atomic_write_bytes(path, buf.getvalue())
    except OSError as exc:
        raise RunDirectoryError(f"cannot write the plot '{path}': {exc.strerror or exc}") from None
    return path
