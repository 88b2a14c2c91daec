"""A study's summary, built from its directory alone: study.toml and the run directories.

``write_summary(DIR)`` (``lccfw study DIR --summary``) writes, each file atomically:

``summary.csv``
    One row per cell (``row = cell``), then one per group (``row = group``). A group is the
    cells whose grid values agree on every grid key but ``seed``. Cell rows hold the cell's own
    numbers; group rows hold the median over the group's finished cells, with the 25th and 75th
    percentiles in the ``*_q25``/``*_q75`` columns (numpy's linear interpolation), and
    ``goal_rate`` is the fraction of them whose learned controller reached the goal.
    ``evaluations_to_goal`` is result.json's ``first_goal_evaluation`` counted from 1 (stage 1
    included); its median is over the cells that reached the goal (``reached`` of ``n``).
    ``goal_on_<backend>``: the learned controller evaluated on that engine (lccfw evaluate; on
    the training engine, the run's own final episode), ``robust_goal_rate_on_<backend>``: the
    goal rate of lccfw robustness's samples there.
``summary.json``
    ``cells``: one entry per cell with its grid values, run directory (relative to DIR), status
    (finished, failed, unfinished), error, metrics, evaluations and its whole result.json;
    ``groups``: the aggregates; ``transfer``: the goal rate of each group's learned controllers
    on each engine.
``summary.md``
    The groups, the transfer matrix and the cells as markdown tables, and the plots.
``learning_curves.png``
    J(w) of the stage-2 iterate per iteration, per group: the median and the interquartile band
    across seeds. A seed whose stage 2 stopped (at the goal, or its budget) keeps its last J.
``evaluations_to_goal.png``
    The evaluations to the goal of each group's seeds (box and points), with how many reached it.
``transfer_matrix.png``
    Goal rate by group (trained on) and engine (evaluated on).
"""

from __future__ import annotations

import csv
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lccfw.core.io import atomic_write_json, atomic_write_text
from lccfw.study.cell import cell_complete
from lccfw.study.spec import ERROR_FILE, RUNS_DIR, Study, read_study_dir
from lccfw.study.summary_plots import _evaluations_to_goal, _learning_curves, _transfer_matrix

__all__ = ["CellSummary", "GroupSummary", "StudySummary", "summarize", "write_summary", "SUMMARY_FILES"]

SUMMARY_FILES = (
    "summary.csv",
    "summary.json",
    "summary.md",
    "learning_curves.png",
    "evaluations_to_goal.png",
    "transfer_matrix.png",
)
#: metrics aggregated per group (median, 25th and 75th percentile)
METRICS = ("final_cost", "evaluations_to_goal", "wall_time_s")


@dataclass
class CellSummary:
    name: str
    grid: dict[str, Any]
    run_dir: str  # relative to the study directory
    status: str  # finished, failed, unfinished
    error: str | None
    result: dict[str, Any] | None
    evaluations: dict[str, dict[str, Any]]  # backend -> the evaluated learned controller
    robustness: dict[str, float]  # backend -> goal rate of the learned controller's samples
    curve: list[float]  # J per stage-2 iteration
    curve_label: str

    @property
    def finished(self) -> bool:
        return self.status == "finished"

    def metric(self, name: str) -> float | int | None:
        r = self.result
        if r is None:
            return None
        if name == "final_cost":
            return float(r["final"]["cost"])
        if name == "goal":
            return float(bool(r.get("goal_reached")))
        if name == "evaluations_to_goal":
            first = r.get("first_goal_evaluation")
            return None if first is None else int(first) + 1
        if name == "evaluations":
            return int(r["evaluations"])
        if name == "wall_time_s":
            return float(r["wall_time_s"])
        raise KeyError(name)

    def goal_on(self, backend: str) -> bool | None:
        """The learned controller reached the goal on ``backend`` (None: not evaluated there)."""
        if backend in self.evaluations:
            return bool(self.evaluations[backend]["goal_reached"])
        if self.result is not None and self.result.get("backend") == backend:
            return bool(self.result.get("goal_reached"))
        return None


@dataclass
class GroupSummary:
    label: str
    grid: dict[str, Any]
    cells: list[CellSummary] = field(default_factory=list)

    @property
    def finished(self) -> list[CellSummary]:
        return [c for c in self.cells if c.result is not None]

    def stats(self, name: str) -> dict[str, Any]:
        values = [v for c in self.finished if (v := c.metric(name)) is not None]
        if not values:
            return {"median": None, "q25": None, "q75": None, "n": 0}
        q25, median, q75 = np.percentile(np.array(values, dtype=float), [25, 50, 75])
        return {"median": float(median), "q25": float(q25), "q75": float(q75), "n": len(values)}

    def goal_rate(self) -> float | None:
        done = self.finished
        return None if not done else sum(bool(c.result.get("goal_reached")) for c in done) / len(done)

    def transfer(self, backend: str) -> dict[str, Any]:
        known = [g for c in self.finished if (g := c.goal_on(backend)) is not None]
        return {"goal_rate": (sum(known) / len(known)) if known else None, "n": len(known)}

    def robust_rate(self, backend: str) -> float | None:
        rates = [c.robustness[backend] for c in self.finished if backend in c.robustness]
        return float(np.median(rates)) if rates else None

    def trained_on(self) -> list[str]:
        return sorted({str(c.result["backend"]) for c in self.finished})


@dataclass
class StudySummary:
    out: Path
    study: Study
    cells: list[CellSummary]
    groups: list[GroupSummary]
    group_keys: list[str]
    engines: list[str]  # columns of the transfer matrix
    robust_backends: list[str]


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_bytes().decode("utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None


def stage2_rows(run_dir: Path) -> list[dict[str, str]] | None:
    """The rows of history.csv the stage-2 learner was told (None without a readable history):
    one per evaluation (condition "nominal", or none in older runs), or the "aggregate" row of a
    run learning under several protocol.conditions; the selected and initial re-evaluations left out."""
    try:
        rows = list(csv.DictReader(io.StringIO((run_dir / "history.csv").read_text())))
    except OSError:
        return None
    return [
        r
        for r in rows
        if r.get("stage") == "stage2"
        and r.get("role") not in ("selected", "initial")
        and r.get("condition", "nominal") in ("nominal", "aggregate")
    ]


def _curve(run_dir: Path) -> tuple[list[float], str]:
    """J(w) of the stage-2 iterate (role ``current``) per iteration, as cost_per_iteration.png
    draws it; for a learner that never evaluates its iterate, the mean J of each iteration."""
    rows = stage2_rows(run_dir)
    if rows is None:
        return [], ""
    current = {int(r["iteration"]): float(r["cost"]) for r in rows if r["role"] == "current"}
    if current:
        return [current[k] for k in sorted(current)], "J(w)"
    per_it: dict[int, list[float]] = {}
    for r in rows:
        per_it.setdefault(int(r["iteration"]), []).append(float(r["cost"]))
    return [float(np.mean(per_it[k])) for k in sorted(per_it)], "mean J of the iteration's evaluations"


def summarize(out: Path) -> StudySummary:
    """Read the study directory ``out``: every cell's state, result, evaluations and curve."""
    out = Path(out)
    study = read_study_dir(out)
    group_keys = [k for k in study.grid if k != "seed"]
    robust = study.robustness
    cells = []
    for cell in study.cells():
        run_dir = out / RUNS_DIR / cell.name
        result = _read_json(run_dir / "result.json")
        error_doc = _read_json(run_dir / ERROR_FILE)
        error = error_doc.get("message") if isinstance(error_doc, dict) else None
        status = "failed" if error is not None else "finished" if cell_complete(run_dir, study) else "unfinished"
        evaluations = {}
        for b in study.evaluate_backends:
            doc = _read_json(run_dir / "evaluations" / b / "result.json")
            if isinstance(doc, dict):
                evaluations[b] = {
                    "goal_reached": bool(doc["final"]["goal_reached"]),
                    "cost": doc["final"]["cost"],
                    "fell": doc["final"]["fell"],
                    "baseline_goal_reached": bool(doc["baseline"]["goal_reached"]),
                    "path": f"{RUNS_DIR}/{cell.name}/evaluations/{b}",
                }
        robustness = {}
        if robust is not None:
            doc = _read_json(run_dir / "robustness" / robust.name / "robustness.json")
            if isinstance(doc, dict):
                robustness = {b: float(s["learned"]["goal_rate"]) for b, s in doc.get("backends", {}).items()}
        curve, label = _curve(run_dir) if result is not None else ([], "")
        cells.append(
            CellSummary(
                cell.name,
                dict(cell.values),
                f"{RUNS_DIR}/{cell.name}",
                status,
                error,
                result if isinstance(result, dict) else None,
                evaluations,
                robustness,
                curve,
                label,
            )
        )
    groups: dict[str, GroupSummary] = {}
    for c in cells:
        values = {k: c.grid[k] for k in group_keys}
        label = ", ".join(f"{k}={_text(v)}" for k, v in values.items()) or "all"
        groups.setdefault(label, GroupSummary(label, values)).cells.append(c)
    trained = sorted({str(c.result["backend"]) for c in cells if c.result is not None})
    engines = list(dict.fromkeys([*study.evaluate_backends, *trained]))
    robust_backends = sorted({b for c in cells for b in c.robustness})
    return StudySummary(out, study, cells, list(groups.values()), group_keys, engines, robust_backends)


def _text(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return value
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    return json.dumps(value, sort_keys=True)


# -- the files ----------------------------------------------------------------------------------
def _columns(s: StudySummary) -> list[str]:
    cols = [
        "row",
        "cell",
        *s.study.grid,
        "status",
        "n",
        "finished",
        "final_cost",
        "final_cost_q25",
        "final_cost_q75",
        "goal_rate",
    ]
    cols += ["evaluations_to_goal", "evaluations_to_goal_q25", "evaluations_to_goal_q75", "reached"]
    cols += ["wall_time_s", "wall_time_s_q25", "wall_time_s_q75", "evaluations"]
    cols += [f"goal_on_{b}" for b in s.engines] + [f"robust_goal_rate_on_{b}" for b in s.robust_backends]
    return [*cols, "run_dir", "error"]


def _cell_row(s: StudySummary, c: CellSummary) -> dict[str, Any]:
    row: dict[str, Any] = {
        "row": "cell",
        "cell": c.name,
        **c.grid,
        "status": c.status,
        "n": 1,
        "finished": int(c.result is not None),
    }
    for name in METRICS:
        row[name] = c.metric(name)
    row["goal_rate"] = c.metric("goal")
    row["reached"] = None if c.result is None else int(c.metric("evaluations_to_goal") is not None)
    row["evaluations"] = c.metric("evaluations")
    for b in s.engines:
        g = c.goal_on(b)
        row[f"goal_on_{b}"] = None if g is None else int(g)
    for b in s.robust_backends:
        row[f"robust_goal_rate_on_{b}"] = c.robustness.get(b)
    row["run_dir"], row["error"] = c.run_dir, c.error
    return row


def _group_row(s: StudySummary, g: GroupSummary) -> dict[str, Any]:
    statuses = sorted({c.status for c in g.cells})
    row: dict[str, Any] = {
        "row": "group",
        "cell": g.label,
        **g.grid,
        "status": "+".join(statuses),
        "n": len(g.cells),
        "finished": len(g.finished),
    }
    for name in METRICS:
        st = g.stats(name)
        row[name], row[f"{name}_q25"], row[f"{name}_q75"] = st["median"], st["q25"], st["q75"]
    row["reached"] = g.stats("evaluations_to_goal")["n"]
    row["goal_rate"] = g.goal_rate()
    row["evaluations"] = g.stats("evaluations")["median"]
    for b in s.engines:
        row[f"goal_on_{b}"] = g.transfer(b)["goal_rate"]
    for b in s.robust_backends:
        row[f"robust_goal_rate_on_{b}"] = g.robust_rate(b)
    return row


def _csv_value(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return repr(v)
    return _text(v)


def summary_csv(s: StudySummary) -> str:
    buf = io.StringIO()
    cols = _columns(s)
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(cols)
    for row in [*(_cell_row(s, c) for c in s.cells), *(_group_row(s, g) for g in s.groups)]:
        writer.writerow([_csv_value(row.get(k)) for k in cols])
    return buf.getvalue()


def summary_document(s: StudySummary) -> dict[str, Any]:
    return {
        "kind": "study-summary",
        "study": s.study.document(),
        "grid_keys": list(s.study.grid),
        "group_keys": s.group_keys,
        "counts": {status: sum(c.status == status for c in s.cells) for status in ("finished", "failed", "unfinished")},
        "cells": [
            {
                "name": c.name,
                "grid": c.grid,
                "run_dir": c.run_dir,
                "status": c.status,
                "error": c.error,
                "metrics": {
                    k: v
                    for k, v in _cell_row(s, c).items()
                    if k not in ("row", "cell", "status", "run_dir", "error", *s.study.grid)
                },
                "evaluations": c.evaluations,
                "robustness": c.robustness,
                "result": c.result,
            }
            for c in s.cells
        ],
        "groups": [
            {
                "label": g.label,
                "grid": g.grid,
                "cells": [c.name for c in g.cells],
                "n": len(g.cells),
                "finished": len(g.finished),
                "goal_rate": g.goal_rate(),
                **{name: g.stats(name) for name in (*METRICS, "evaluations")},
                "trained_on": g.trained_on(),
                "transfer": {b: g.transfer(b) for b in s.engines},
                "robust_goal_rate": {b: g.robust_rate(b) for b in s.robust_backends},
            }
            for g in s.groups
        ],
        "transfer": {
            "evaluated_on": s.engines,
            "rows": [
                {
                    "group": g.label,
                    "trained_on": g.trained_on(),
                    "goal_rate": {b: g.transfer(b)["goal_rate"] for b in s.engines},
                }
                for g in s.groups
            ],
        },
    }


def _num(v: float | None, fmt: str = ".2f") -> str:
    return "–" if v is None else format(v, fmt)


def _spread(st: dict[str, Any], fmt: str) -> str:
    if st["median"] is None:
        return "–"
    return f"{format(st['median'], fmt)} [{format(st['q25'], fmt)}, {format(st['q75'], fmt)}]"


def _rate(v: float | None) -> str:
    return "–" if v is None else f"{v:.0%}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    esc = [[x.replace("|", "\\|") for x in r] for r in [header, *rows]]
    return [
        "| " + " | ".join(esc[0]) + " |",
        "| " + " | ".join("---" for _ in header) + " |",
        *("| " + " | ".join(r) + " |" for r in esc[1:]),
    ]


def summary_markdown(s: StudySummary) -> str:
    title = s.study.description or f"study {s.out.name}"
    counts = summary_document(s)["counts"]
    lines = [
        f"# {title}",
        "",
        f"{len(s.cells)} cells: {counts['finished']} finished, {counts['failed']} failed, {counts['unfinished']} unfinished.",
        "",
    ]
    lines.append(
        f"Grid: {', '.join(f'{k} ({len(v)})' for k, v in s.study.grid.items()) or 'none (one cell)'}; groups by {', '.join(s.group_keys) or 'nothing (one group)'}."
    )
    lines.append("Written by `lccfw study`; `lccfw study DIR --summary` rebuilds it from the run directories alone.")
    lines += ["", "## Groups: median [25th, 75th percentile] over seeds", ""]
    header = ["group", "finished", "goal rate", "final cost", "evaluations to the goal (reached)", "wall time [s]"]
    header += [f"goal on {b}" for b in s.engines] + [f"robust goal rate on {b}" for b in s.robust_backends]
    rows = []
    for g in s.groups:
        reach = g.stats("evaluations_to_goal")
        rows.append(
            [
                g.label,
                f"{len(g.finished)}/{len(g.cells)}",
                _rate(g.goal_rate()),
                _spread(g.stats("final_cost"), ".2f"),
                f"{_spread(reach, '.0f')} ({reach['n']})",
                _spread(g.stats("wall_time_s"), ".0f"),
            ]
            + [_rate(g.transfer(b)["goal_rate"]) for b in s.engines]
            + [_rate(g.robust_rate(b)) for b in s.robust_backends]
        )
    lines += _table(header, rows)
    lines += ["", "## Transfer: goal rate of the learned controllers (trained on, evaluated on)", ""]
    lines += _table(
        ["group (trained on)", *s.engines],
        [
            [f"{g.label} ({', '.join(g.trained_on()) or '–'})", *(_rate(g.transfer(b)["goal_rate"]) for b in s.engines)]
            for g in s.groups
        ],
    )
    lines += ["", "## Cells", ""]
    header = [
        "cell",
        "status",
        "final cost",
        "goal",
        "evaluations to the goal",
        "evaluations",
        "wall time [s]",
        *(f"goal on {b}" for b in s.engines),
        "error",
    ]
    rows = []
    for c in s.cells:
        goal = c.metric("goal")
        rows.append(
            [
                c.name,
                c.status,
                _num(c.metric("final_cost")),
                "–" if goal is None else ("yes" if goal else "no"),
                _num(c.metric("evaluations_to_goal"), ".0f"),
                _num(c.metric("evaluations"), ".0f"),
                _num(c.metric("wall_time_s"), ".1f"),
            ]
            + ["–" if (x := c.goal_on(b)) is None else ("yes" if x else "no") for b in s.engines]
            + [(c.error or "").replace("\n", " ")]
        )
    lines += _table(header, rows)
    lines += [
        "",
        "## Plots",
        "",
        "![learning curves](learning_curves.png)",
        "",
        "![evaluations to the goal](evaluations_to_goal.png)",
        "",
        "![transfer matrix](transfer_matrix.png)",
        "",
    ]
    return "\n".join(lines)


def write_summary(out: Path) -> StudySummary:
    """Build the summary of the study directory ``out`` from its files and write every file of
    :data:`SUMMARY_FILES` into it (atomically); return what was read."""
    from lccfw.analysis.plots import save_png

    s = summarize(out)
    atomic_write_text(s.out / "summary.csv", summary_csv(s))
    atomic_write_json(s.out / "summary.json", summary_document(s))
    atomic_write_text(s.out / "summary.md", summary_markdown(s))
    save_png(_learning_curves(s), s.out / "learning_curves.png")
    save_png(_evaluations_to_goal(s), s.out / "evaluations_to_goal.png")
    save_png(_transfer_matrix(s), s.out / "transfer_matrix.png")
    return s
