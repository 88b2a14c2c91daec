"""The evidence of a reproduction study: each run's traces, curves and transfer read from its
files, gathered into a :class:`Report`."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lccfw.core.config_load import load_config
from lccfw.core.datafile import DataError, read_npz
from lccfw.core.exceptions import LccfwError, RunDirectoryError
from lccfw.study.claims import BACK, CLAIMS, Outcome, RunEvidence, Trace, verdict
from lccfw.study.reproduce import is_reproduce_study, study_overrides
from lccfw.study.summary import _curve, stage2_rows, summarize

__all__ = ["read_evidence", "best_run", "Report", "build_report"]


# -- reading the runs ------------------------------------------------------------------------------------
def _npz(path: Path) -> dict[str, np.ndarray]:
    try:
        return read_npz(path.read_bytes())
    except (OSError, DataError):
        return {}


def _trace(arrays: dict[str, np.ndarray], episode: str, column: int, max_unsupported_s: float) -> Trace | None:
    try:
        t = np.asarray(arrays[f"{episode}/time"], dtype=float)
        theta = np.asarray(arrays[f"{episode}/theta"], dtype=float)[:, column]
        on_ground = np.asarray(arrays[f"{episode}/on_ground"], dtype=bool)
        unsupported = np.asarray(arrays[f"{episode}/unsupported"], dtype=bool)
    except (KeyError, IndexError):
        return None
    dt = float(t[1] - t[0]) if len(t) > 1 else 0.0
    longest = run = 0
    for u in unsupported:
        run = run + 1 if u else 0
        longest = max(longest, run)
    return Trace(t, theta, bool(on_ground.any()) or longest * dt >= max_unsupported_s - 1e-12)


def read_evidence(run_dir: Path, cell: str, result: dict[str, Any]) -> RunEvidence:
    """What the claims need of the finished run in ``run_dir`` (missing parts are left empty)."""
    try:
        max_unsupported = load_config(run_dir / "config.toml").fall.max_unsupported_s
    except LccfwError:
        max_unsupported = 0.5
    joints = tuple(result["task_joints"])
    engine = str(result["backend"])
    arrays = _npz(run_dir / "trajectory.npz")
    stage1 = {}
    for joint in joints:
        trace = _trace(arrays, f"stage1_{joint}", 0, max_unsupported)
        if trace is not None:
            stage1[joint] = trace
    transfer: dict[str, dict[str, Any]] = {}
    before = after = None
    evaluations = run_dir / "evaluations"
    for path in sorted(evaluations.iterdir()) if evaluations.is_dir() else []:
        try:
            doc = json.loads((path / "result.json").read_text())
        except (OSError, json.JSONDecodeError, UnicodeDecodeError):
            continue
        if path.name != doc.get("backend"):  # evaluations/<backend>-2 and others: not the study's
            continue
        transfer[path.name] = {
            "baseline_fell": bool(doc["baseline"]["fell"]),
            "goal_reached": bool(doc["final"]["goal_reached"]),
            "final_fell": bool(doc["final"]["fell"]),
            "one_leg_time_s": doc["final"]["one_leg_time_s"],
        }
        if path.name == engine:
            ev = _npz(path / "trajectory.npz")
            before = _trace(ev, "baseline", BACK, max_unsupported)
            after = _trace(ev, "final", BACK, max_unsupported)
    curve, _ = _curve(run_dir)
    best, goal = _iterations(run_dir)
    return RunEvidence(
        cell,
        engine,
        int(result["seed"]),
        result,
        joints,
        tuple(float(s) for s in result["setpoints_rad"]),
        stage1,
        before,
        after,
        transfer,
        curve,
        best,
        goal,
    )


def _iterations(run_dir: Path) -> tuple[list[float], list[bool]]:
    """Per stage-2 iteration of history.csv: the lowest cost of its evaluations, and whether one reached the goal."""
    per: dict[int, list[dict[str, str]]] = {}
    for r in stage2_rows(run_dir) or []:
        per.setdefault(int(r["iteration"]), []).append(r)
    its = sorted(per)
    return [min(float(r["cost"]) for r in per[i]) for i in its], [
        any(r.get("goal") == "1" for r in per[i]) for i in its
    ]


# -- the report ---------------------------------------------------------------------------------------
@dataclass
class Report:
    out: Path
    study: Any
    overrides: list[str]
    engines: list[str]  # trained on
    evaluated_on: list[str]
    seeds: list[int]
    cells: list[Any]  # lccfw.study.summary.CellSummary
    runs: dict[str, RunEvidence]  # cell name -> evidence (finished cells)
    outcomes: dict[str, dict[str, Outcome]]  # claim id -> cell name -> outcome
    verdicts: dict[str, dict[str, dict[str, Any]]]  # claim id -> engine -> verdict
    best: dict[str, str]  # engine -> cell name of its best run
    figures: dict[str, str | None] = field(default_factory=dict)  # figure key -> path relative to out (None: not drawn)
    notes: list[str] = field(default_factory=list)

    def engine_cells(self, engine: str) -> list[Any]:
        return [c for c in self.cells if c.grid["backend.name"] == engine]


def best_run(runs: Sequence[RunEvidence]) -> RunEvidence | None:
    """The paper's 'best solution': of the runs that reached the goal the one with the lowest final
    cost; when none did, the lowest final cost."""
    if not runs:
        return None
    goal = [r for r in runs if r.result.get("goal_reached")]
    return min(goal or runs, key=lambda r: (float(r.result["final"]["cost"]), r.seed))


def build_report(out: Path) -> Report:
    """Read the reproduce study in ``out`` and test every claim on every finished run (no files written)."""
    out = Path(out)
    s = summarize(out)
    if not is_reproduce_study(s.study):
        raise RunDirectoryError(
            f"'{out}' holds a study that lccfw reproduce did not make (its summary: lccfw study {out} --summary)"
        )
    engines = list(s.study.grid["backend.name"])
    runs: dict[str, RunEvidence] = {}
    for c in s.cells:
        if c.finished and c.result is not None:
            runs[c.name] = read_evidence(out / c.run_dir, c.name, c.result)
    outcomes = {claim.id: {name: claim.test(run) for name, run in runs.items()} for claim in CLAIMS}
    verdicts = {
        claim.id: {
            e: verdict([outcomes[claim.id].get(c.name) for c in s.cells if c.grid["backend.name"] == e])
            for e in engines
        }
        for claim in CLAIMS
    }
    best = {}
    for e in engines:
        b = best_run([r for r in runs.values() if r.engine == e])
        if b is not None:
            best[e] = b.cell
    return Report(
        out,
        s.study,
        study_overrides(s.study),
        engines,
        list(s.study.evaluate_backends),
        list(s.study.grid["seed"]),
        s.cells,
        runs,
        outcomes,
        verdicts,
        best,
    )
