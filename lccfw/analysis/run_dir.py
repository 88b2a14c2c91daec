"""The run directory: config, history, result, trajectories and plots, each written atomically.

``config.toml`` is written first and ``result.json`` last: a directory without ``result.json``
is an unfinished run, whatever else it holds.
"""

from __future__ import annotations

import csv
import io
import math
import platform
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import numpy as np

from lccfw.core.config import AGGREGATE_ROW, NOMINAL_CONDITION
from lccfw.core.exceptions import RunDirectoryError
from lccfw.core.io import atomic_save_npz, atomic_write_json, atomic_write_text
from lccfw.core.records import EpisodeResult, Evaluation, Hold, Trajectory
from lccfw.learning.experiment import Experiment
from lccfw.learning.runner import ProtocolResult

__all__ = [
    "trajectory_arrays",
    "prepare_run_dir",
    "write_config",
    "write_results",
    "episode_summary",
    "library_versions",
    "plugins_record",
    "history_csv",
    "RESULT_FILE",
]

RESULT_FILE = "result.json"
HISTORY_COLUMNS = [
    "evaluation",
    "stage",
    "joint",
    "iteration",
    "role",
    "cost",
    "fell",
    "time_on_ground_s",
    "one_leg",
    "goal",
    "one_leg_time_s",
    "params",
    "diverged",
    "condition",
]


def prepare_run_dir(out: Path) -> Path:
    """Create ``out`` for a new run; refuse to write into an earlier run or a non-empty folder."""
    out = Path(out)
    if out.exists():
        if not out.is_dir():
            raise RunDirectoryError(f"--out '{out}' exists and is not a directory")
        if any(out.iterdir()):
            kind = "a finished run" if (out / RESULT_FILE).exists() else "a non-empty directory"
            raise RunDirectoryError(f"--out '{out}' is {kind}; choose a new directory or remove it first")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunDirectoryError(f"cannot create run directory '{out}': {exc.strerror}") from None
    return out


def write_config(out: Path, config_text: str) -> None:
    atomic_write_text(out / "config.toml", config_text)


def library_versions(extra: dict[str, str]) -> dict[str, str]:
    out = {"python": platform.python_version()}
    for dist in ("lccfw", "numpy", "pin", "pluggy", "typer", "pydantic", "matplotlib"):
        try:
            out[dist] = version(dist)
        except PackageNotFoundError:
            out[dist] = "not installed"
    out.update(extra)
    return out


def plugins_record(experiment: Experiment, *, learner: dict[str, str] | None = None) -> dict[str, Any]:
    """result.json's ``plugins``: which plugin and package provide each part of the experiment
    (``used``: backend, learner, layer1, layer2, each ``{"name", "plugin", "package"}``) and every
    plugin registered in the process with its package (``installed``), as pytest's header names
    its plugins. ``learner`` fills the learner entry of an experiment that did not load one."""
    used = experiment.plugin_packages()
    if "learner" not in used and learner is not None:
        used = {"backend": used["backend"], "learner": learner, **{k: v for k, v in used.items() if k != "backend"}}
    installed = {reg.plugin: reg.package for reg in experiment.registry.all()}
    return {"used": used, "installed": dict(sorted(installed.items()))}


def episode_summary(ep: EpisodeResult, joints: tuple[str, ...]) -> dict[str, Any]:
    return {
        "cost": ep.cost,
        "joint_costs": dict(zip(joints, ep.joint_costs.tolist())),
        "fell": ep.fell,
        "time_on_ground_s": ep.time_on_ground_s,
        "longest_unsupported_s": ep.longest_unsupported_s,
        "goal_reached": ep.goal_reached,
        "one_leg_stand": ep.one_leg_stand,
        "one_leg_time_s": ep.one_leg_time_s,
        "final_errors_rad": dict(zip(joints, ep.final_errors.tolist())),
        "com_drift_m": ep.com_drift,
        "diverged": ep.diverged,
        "ended_at_fall_s": ep.ended_at_fall_s,
        "final_support_margin_m": finite_or_none(ep.final_support_margin_m),
        "goal_at_end": ep.goal_at_end,
        "at_rest": ep.at_rest,
        "final_joint_speed_rad_s": finite_or_none(ep.final_joint_speed_rad_s),
        "final_com_speed_m_s": finite_or_none(ep.final_com_speed_m_s),
        "hold": hold_summary(ep.hold),
    }


def held_words(hold: dict[str, Any] | None) -> str:
    """A :func:`hold_summary` for a table: "10.02" (held that long past T), "1.38 (margin)" (broken
    then, and why), "-" (no hold was simulated)."""
    if not hold:
        return "-"
    return f"{hold['held_s']:.2f}" + ("" if hold["held"] else f" ({hold['ended_by']})")


def hold_summary(hold: Hold | None) -> dict[str, Any] | None:
    """result.json's ``hold`` of an episode: None where it was not simulated (no goal at rest at T)."""
    if hold is None:
        return None
    return {
        "held": hold.held,
        "held_s": hold.held_s,
        "ended_by": hold.ended_by,
        "min_margin_m": finite_or_none(hold.min_margin_m),
        "max_error_rad": hold.max_error_rad,
    }


def finite_or_none(value: float) -> float | None:
    """``value`` for JSON: None when it is not finite (a support margin with no foot down is -inf)."""
    return float(value) if math.isfinite(value) else None


def write_results(out: Path, experiment: Experiment, result: ProtocolResult) -> dict[str, Any]:
    """Write history, trajectories, plots and (last) result.json; return the result document."""
    from lccfw.analysis import plots  # matplotlib is imported only when a run is written

    joints = experiment.task.joints
    atomic_write_text(out / "history.csv", history_csv(result.history))
    arrays: dict[str, np.ndarray] = {}
    for name, ep in (("baseline", result.baseline), ("final", result.final)):
        arrays.update(trajectory_arrays(name, ep.trajectory))
    for c in result.conditions:  # every condition's episodes, "final@<condition>" ("final" is the first's)
        for name, ep in (("baseline", c.baseline), ("final", c.final)):
            arrays.update(trajectory_arrays(f"{name}@{c.setting.name}", ep.trajectory))
    for stage in result.stage1:
        arrays.update(trajectory_arrays(f"stage1_{stage.joint}", stage.episode.trajectory))
    atomic_save_npz(out / "trajectory.npz", **arrays)
    plots.write_all(out, experiment, result)
    config = experiment.config
    doc: dict[str, Any] = {
        "kind": "run",
        "success": result.success,
        "backend": config.backend.name,
        "learner": config.learner.name,
        "controller": {"layer1": config.controller.layer1, "layer2": config.controller.layer2},
        "robot": experiment.description.name,
        "seed": config.seed,
        "task_joints": list(joints),
        "setpoints_rad": list(experiment.task.setpoints),
        "pid_gains": {j: dict(zip(("kp", "kd", "ki"), g)) for j, g in result.pid_gains.items()},
        "layer1_params": {j: list(g) for j, g in result.pid_gains.items()},
        "layer1_views": {j: experiment.layer1_views(np.asarray(g)) for j, g in result.pid_gains.items()},
        "W": result.layer2_views.get("W"),
        "layer2_params": result.layer2_params.tolist(),
        "layer2_views": result.layer2_views,
        "stage1": {
            s.joint: {
                "initial_cost": s.initial_cost,
                "cost": s.cost,
                "initial_params": s.initial_params.tolist(),
                "params": s.params.tolist(),
                "iterations": s.iterations,
                "stop_reason": s.stop_reason,
                **({"condition_costs": {o.condition: o.cost for o in s.conditions}} if s.conditions else {}),
            }
            for s in result.stage1
        },
        "stage2": None
        if result.stage2 is None
        else {
            "initial_cost": result.stage2.initial_cost,
            "cost": result.stage2.cost,
            "iterations": result.stage2.iterations,
            "stop_reason": result.stage2.stop_reason,
            **(
                {"condition_costs": {o.condition: o.cost for o in result.stage2.conditions}}
                if result.stage2.conditions
                else {}
            ),
        },
        "stage2_signal": None if result.stage2_signal is None else result.stage2_signal.as_dict(),
        "goal_reached": result.success,
        "goal_tolerance_rad": experiment.task.goal_tolerance_rad,
        "first_goal_evaluation": result.first_goal_evaluation,
        "first_one_leg_evaluation": next((e.evaluation for e in result.history if e.one_leg), None),
        "baseline": episode_summary(result.baseline, joints),
        "final": episode_summary(result.final, joints),
        "conditions": conditions_table(result, joints),
        "aggregate": config.protocol.aggregate if result.conditions else None,
        "evaluations": result.evaluations,
        "diverged_evaluations": sum(e.diverged for e in result.history),
        "iterations_per_stage": {stage: config.protocol.stage_iterations(stage) for stage in ("stage1", "stage2")},
        "wall_time_s": result.wall_time_s,
        "execution": result.execution,
        "versions": library_versions(result.versions),
        "plugins": plugins_record(experiment),
    }
    if doc["W"] is None:  # W is the linear layer's; other families have their own views
        doc.pop("W")
    if config.controller.layer1 != "pid":  # pid_gains names kp, kd, ki: PID's parameters only
        doc.pop("pid_gains")
    atomic_write_json(out / RESULT_FILE, doc)
    return doc


def conditions_table(result: ProtocolResult, joints: tuple[str, ...]) -> list[dict[str, Any]] | None:
    """result.json's ``conditions``: each condition's setting, the perturbation its baseline and
    final episodes ran under, and their summaries (None for the single nominal condition)."""
    if not result.conditions:
        return None
    out = []
    for c in result.conditions:
        out.append(
            {
                **c.setting.document(),
                "goal_reached": bool(c.final.goal_reached),
                "drawn": c.drawn_document,
                "baseline": episode_summary(c.baseline, joints),
                "final": episode_summary(c.final, joints),
            }
        )
    return out


def history_csv(history: list[Evaluation]) -> str:
    """history.csv's text: one row per evaluation and condition; floats as ``repr`` (they read back
    exactly). Without conditions one row per evaluation, condition ``nominal``; with them each
    condition's row, then the row of the aggregate the learner was told (condition ``aggregate``)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(HISTORY_COLUMNS)
    for e in history:
        params = " ".join(repr(v) for v in e.params)
        head = [e.evaluation, e.stage, e.joint, e.iteration, e.role]
        for o in e.conditions:
            writer.writerow(
                [
                    *head,
                    repr(o.cost),
                    int(o.fell),
                    repr(o.time_on_ground_s),
                    int(o.one_leg),
                    int(o.goal),
                    repr(o.one_leg_time_s),
                    params,
                    int(o.diverged),
                    o.condition,
                ]
            )
        writer.writerow(
            [
                *head,
                repr(e.cost),
                int(e.fell),
                repr(e.time_on_ground_s),
                int(e.one_leg),
                int(e.goal),
                repr(e.one_leg_time_s),
                params,
                int(e.diverged),
                AGGREGATE_ROW if e.conditions else NOMINAL_CONDITION,
            ]
        )
    return buf.getvalue()


def trajectory_arrays(prefix: str, tr: Trajectory | None) -> dict[str, np.ndarray]:
    if tr is None:
        return {}
    return {
        f"{prefix}/time": tr.time,
        f"{prefix}/joints": np.array(tr.joints),
        f"{prefix}/theta": tr.theta,
        f"{prefix}/dtheta": tr.dtheta,
        f"{prefix}/command": tr.command,
        f"{prefix}/com": tr.com,
        f"{prefix}/base_position": tr.base_position,
        f"{prefix}/base_quat_xyzw": tr.base_quat_xyzw,
        f"{prefix}/q": tr.q,
        f"{prefix}/on_ground": tr.on_ground,
        f"{prefix}/unsupported": tr.unsupported,
        f"{prefix}/on_one_leg": tr.on_one_leg,
        f"{prefix}/support_margin": tr.support_margin,
        f"{prefix}/contact_links": np.array(tr.contact_links, dtype=str),
        f"{prefix}/contacts": tr.contacts,
    }
