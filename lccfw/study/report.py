"""The documents of a reproduction report: REPORT.md, REPORT.html and report.json, written from
one list of blocks."""

from __future__ import annotations

import base64
import html
import math
from pathlib import Path
from typing import Any

import numpy as np

from lccfw.core.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from lccfw.study.claims import (
    BACK,
    C3_MIN_OFF_DIAGONAL,
    C4_BAND,
    C5_LARGE_OVERSHOOT,
    C5_SMALL_OVERSHOOT,
    C5_STEADY_ERROR,
    CLAIMS,
    PAPER_JOINTS,
    PAPER_PID,
    PAPER_W,
    STEADY_WINDOW_S,
)
from lccfw.study.evidence import Report, build_report
from lccfw.study.figures import write_figures

__all__ = ["REPORT_FILES", "write_report"]
REPORT_FILES = ("REPORT.md", "REPORT.html", "report.json")


# -- the documents ------------------------------------------------------------------------------------
def _yes(value: bool | None) -> str:
    return "–" if value is None else ("holds" if value else "does not hold")


def _blocks(report: Report) -> list[tuple]:
    """The report as blocks (("h", level, text), ("p", text), ("table", header, rows), ("img", path, alt),
    ("list", items)), written as markdown and as HTML from the same blocks."""
    b: list[tuple] = [("h", 1, "Reproduction of 'Collaborative control in a humanoid dynamic task'")]
    finished = sum(1 for c in report.cells if c.finished)
    failed = [c for c in report.cells if c.status == "failed"]
    unfinished = [c for c in report.cells if c.status == "unfinished"]
    versions = sorted({str(r.result.get("versions", {}).get("lccfw", "?")) for r in report.runs.values()})
    walls = [float(r.result["wall_time_s"]) for r in report.runs.values()]
    b.append(
        (
            "p",
            f"Written by `lccfw reproduce` from the study directory alone (`lccfw reproduce --out {report.out} --report` "
            f"rebuilds it). Engines trained on: {', '.join(report.engines)}; seeds {_seed_text(report.seeds)}; every learned "
            f"controller evaluated on {', '.join(report.evaluated_on)}. Runs: {len(report.cells)}, {finished} finished, "
            f"{len(failed)} failed, {len(unfinished)} unfinished. lccfw {', '.join(versions) or '–'}.",
        )
    )
    if walls:
        b.append(
            (
                "p",
                f"Learning wall time per run (result.json): {min(walls):.1f} to {max(walls):.1f} s, median "
                f"{float(np.median(walls)):.1f} s, {sum(walls):.1f} s in all.",
            )
        )
    if report.overrides:
        b.append(
            (
                "p",
                "**This is not the paper's protocol.** Every run's config was changed with: "
                + ", ".join(f"`{o}`" for o in report.overrides)
                + ". The verdicts below are those of these runs only.",
            )
        )
    else:
        its = next(
            (
                r.result.get("iterations_per_stage")
                for r in report.runs.values()
                if r.result.get("iterations_per_stage")
            ),
            None,
        )
        budget = f"{its['stage1']} iterations each" if its else "its default iterations"
        until = f"at most {its['stage2']} iterations" if its else "its default budget"
        b.append(
            (
                "p",
                f"Protocol: the default `lccfw run` config, the paper's (stage 1 learns each joint's PID alone, {budget}; "
                f"stage 2 learns W from W0 = I until the first evaluation that reaches the goal, {until}; the learner "
                "and the episodes as `lccfw run` has them: see each run's config.toml).",
            )
        )
    b.append(("h", 2, "Verdicts"))
    header = ["claim", *report.engines]
    rows = [
        [
            f"{c.id}: {c.title}",
            *(f"{report.verdicts[c.id][e]['verdict']} ({report.verdicts[c.id][e]['text']})" for e in report.engines),
        ]
        for c in CLAIMS
    ]
    b.append(("table", header, rows))
    b.append(
        (
            "p",
            "A claim holds on an engine when it holds in every seed measured there; the counts say in how many it does.",
        )
    )
    for claim in CLAIMS:
        b.append(("h", 2, f"{claim.id}: {claim.title}"))
        b.append(("p", f"**The paper.** {claim.paper}"))
        b.append(("p", f"**Criterion (one run).** {claim.criterion}"))
        rows = []
        for c in report.cells:
            o = report.outcomes[claim.id].get(c.name)
            seed, engine = c.grid["seed"], c.grid["backend.name"]
            if o is None:
                rows.append([engine, str(seed), f"run {c.status}" + (f": {c.error}" if c.error else ""), "–"])
            else:
                rows.append([engine, str(seed), o.text, _yes(o.holds)])
        b.append(("table", ["engine", "seed", "measured", "verdict"], rows))
        b.append(
            (
                "p",
                "Per engine: "
                + "; ".join(
                    f"{e}: {report.verdicts[claim.id][e]['verdict']}, {report.verdicts[claim.id][e]['text']}"
                    for e in report.engines
                )
                + ".",
            )
        )
        if claim.id == "C5":
            b += _gains_blocks(report)
        for key, alt in _claim_figures(claim.id, report):
            path = report.figures.get(key)
            if path is not None:
                b.append(("img", path, alt))
    b += _transfer_blocks(report)
    b.append(("h", 2, "How the figures were chosen"))
    items = [
        "The best run of an engine (the paper's 'best solution'): of its runs that reached the goal the one with the lowest final "
        "cost, else the lowest final cost: "
        + (", ".join(f"{e}: seed {report.runs[n].seed}" for e, n in report.best.items()) or "none")
        + ".",
        "Fig. 3 and Fig. 6b use the evaluation on the training engine with task.end_on_fall = false (the whole episode, the fall "
        "included); Fig. 5 the run's own final episode; Fig. 4 the stage-1 episodes in the run's trajectory.npz; Fig. 6a "
        "its history.csv (J(w) of the stage-2 iterate).",
        "The paper's Fig. 4a shows the back with a set point of 0.3 rad; here the back learns with the task's "
        + (", ".join(sorted({f"{r.setpoints[BACK]:g} rad" for r in report.runs.values()})) or "set point")
        + ".",
    ]
    b.append(("list", items))
    if report.notes:
        b.append(("h", 2, "Notes"))
        b.append(("list", list(report.notes)))
    return b


def _seed_text(seeds: list[int]) -> str:
    if seeds and seeds == list(range(seeds[0], seeds[0] + len(seeds))) and len(seeds) > 2:
        return f"{seeds[0]} to {seeds[-1]}"
    return ", ".join(str(s) for s in seeds)


def _claim_figures(claim: str, report: Report) -> list[tuple[str, str]]:
    if claim == "C1":
        return [(f"fig3_{e}", f"Fig. 3 on {e}: W = I falls") for e in report.engines]
    if claim == "C2":
        return [(f"fig5_{e}", f"Fig. 5 on {e}: the learned W") for e in report.engines] + [
            ("fig6a", "Fig. 6a: J(w) of the best run")
        ]
    if claim == "C4":
        return [("fig6b", "Fig. 6b: the back joint before and after")]
    if claim == "C5":
        return [("fig4", "Fig. 4: the stage-1 step responses")]
    return []


def _gains_blocks(report: Report) -> list[tuple]:
    names = next(iter(report.runs.values())).joints if report.runs else ()
    header = ["engine", "seed", *(f"{PAPER_JOINTS[k] if k < 3 else j} [kp, kd, ki]" for k, j in enumerate(names))]
    rows = [
        [
            "paper",
            "–",
            *("[" + ", ".join(f"{g:.3f}" for g in PAPER_PID[k]) + "]" if k < 3 else "–" for k in range(len(names))),
        ]
    ]
    for c in report.cells:
        run = report.runs.get(c.name)
        if run is None:
            continue
        params = run.result.get("layer1_params", {})
        rows.append(
            [run.engine, str(run.seed), *("[" + ", ".join(f"{g:.3f}" for g in params.get(j, [])) + "]" for j in names)]
        )
    return [
        (
            "p",
            "The learned gains beside the paper's ([kp, kd, ki] of eq. 9: the derivative and the integral per 32 ms control step, "
            "the output a velocity command [rad/s]):",
        ),
        ("table", header, rows),
    ]


def _transfer_rows(report: Report) -> list[dict[str, Any]]:
    rows = []
    for e in report.engines:
        runs = [r for r in report.runs.values() if r.engine == e]
        for other in report.evaluated_on:
            known = [r.transfer[other] for r in runs if other in r.transfer]
            rows.append(
                {
                    "trained_on": e,
                    "evaluated_on": other,
                    "n": len(known),
                    "w_identity_fell": sum(k["baseline_fell"] for k in known),
                    "learned_goal": sum(k["goal_reached"] for k in known),
                }
            )
    return rows


def _transfer_blocks(report: Report) -> list[tuple]:
    rows = [
        [r["trained_on"], r["evaluated_on"], f"{r['w_identity_fell']} of {r['n']}", f"{r['learned_goal']} of {r['n']}"]
        for r in _transfer_rows(report)
    ]
    return [
        ("h", 2, "Transfer: each run's controllers on every engine"),
        (
            "p",
            "C1 and C2 measured again with `lccfw evaluate` on every engine (each episode simulated to its end, task.end_on_fall = false, "
            "which changes neither a fall nor the goal): on the training engine "
            "they repeat the run's own episodes, on the others they test whether the result is a property of the method or of one simulator.",
        ),
        ("table", ["trained on", "evaluated on", "W = I fell (C1)", "learned W reached the goal (C2)"], rows),
    ]


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def report_markdown(blocks: list[tuple]) -> str:
    lines: list[str] = []
    for block in blocks:
        kind = block[0]
        if kind == "h":
            lines += ["#" * block[1] + " " + block[2], ""]
        elif kind == "p":
            lines += [block[1], ""]
        elif kind == "list":
            lines += [f"- {item}" for item in block[1]] + [""]
        elif kind == "table":
            header, rows = block[1], block[2]
            lines.append("| " + " | ".join(_md_cell(h) for h in header) + " |")
            lines.append("| " + " | ".join("---" for _ in header) + " |")
            lines += ["| " + " | ".join(_md_cell(x) for x in row) + " |" for row in rows]
            lines.append("")
        elif kind == "img":
            lines += [f"![{block[2]}]({block[1]})", ""]
    return "\n".join(lines)


def _inline_html(text: str) -> str:
    """Markdown's ``code`` and **bold** of the report's own text, escaped."""
    out = []
    for k, part in enumerate(text.split("`")):
        if k % 2:
            out.append(f"<code>{html.escape(part, quote=False)}</code>")
        else:
            bold = part.split("**")
            out.append(
                "".join(
                    f"<strong>{html.escape(x, quote=False)}</strong>" if i % 2 else html.escape(x, quote=False)
                    for i, x in enumerate(bold)
                )
            )
    return "".join(out)


def report_html(blocks: list[tuple], out: Path) -> str:
    title = blocks[0][2] if blocks and blocks[0][0] == "h" else "lccfw reproduce"
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en">',
        "<head>",
        '<meta charset="utf-8">',
        f"<title>{html.escape(title)}</title>",
        "<style>body{font-family:sans-serif;max-width:72em;margin:2em auto;padding:0 1em;line-height:1.4}"
        "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:.25em .5em;text-align:left;vertical-align:top}"
        "th{background:#eee}img{max-width:100%}code{background:#f4f4f4}</style>",
        "</head>",
        "<body>",
    ]
    for block in blocks:
        kind = block[0]
        if kind == "h":
            parts.append(f"<h{block[1]}>{_inline_html(block[2])}</h{block[1]}>")
        elif kind == "p":
            parts.append(f"<p>{_inline_html(block[1])}</p>")
        elif kind == "list":
            parts.append("<ul>" + "".join(f"<li>{_inline_html(item)}</li>" for item in block[1]) + "</ul>")
        elif kind == "table":
            head = "".join(f"<th>{_inline_html(h)}</th>" for h in block[1])
            body = "".join("<tr>" + "".join(f"<td>{_inline_html(x)}</td>" for x in row) + "</tr>" for row in block[2])
            parts.append(f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>")
        elif kind == "img":
            data = base64.b64encode((out / block[1]).read_bytes()).decode("ascii")
            parts.append(
                f'<figure><img alt="{html.escape(block[2])}" src="data:image/png;base64,{data}"><figcaption>{html.escape(block[2])}</figcaption></figure>'
            )
    parts += ["</body>", "</html>", ""]
    return "\n".join(parts)


def _json_value(v: Any) -> Any:
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _json_value(x) for k, x in v.items()}
    if isinstance(v, list | tuple):
        return [_json_value(x) for x in v]
    if isinstance(v, np.generic):
        return v.item()
    return v


def report_document(report: Report) -> dict[str, Any]:
    claims = []
    for claim in CLAIMS:
        runs = []
        for c in report.cells:
            o = report.outcomes[claim.id].get(c.name)
            runs.append(
                {
                    "cell": c.name,
                    "engine": c.grid["backend.name"],
                    "seed": c.grid["seed"],
                    "status": c.status,
                    "holds": None if o is None else o.holds,
                    "measured": None if o is None else o.text,
                    "values": None if o is None else o.values,
                }
            )
        claims.append(
            {
                "id": claim.id,
                "title": claim.title,
                "paper": claim.paper,
                "criterion": claim.criterion,
                "engines": report.verdicts[claim.id],
                "runs": runs,
            }
        )
    return _json_value(
        {
            "kind": "reproduce-report",
            "study": report.study.document(),
            "paper_protocol": not report.overrides,
            "overrides": report.overrides,
            "engines": report.engines,
            "evaluated_on": report.evaluated_on,
            "seeds": report.seeds,
            "thresholds": {
                "C3_MIN_OFF_DIAGONAL": C3_MIN_OFF_DIAGONAL,
                "C4_BAND": C4_BAND,
                "C5_LARGE_OVERSHOOT": C5_LARGE_OVERSHOOT,
                "C5_SMALL_OVERSHOOT": C5_SMALL_OVERSHOOT,
                "C5_STEADY_ERROR": C5_STEADY_ERROR,
                "STEADY_WINDOW_S": STEADY_WINDOW_S,
            },
            "paper": {"pid": {n: list(g) for n, g in zip(PAPER_JOINTS, PAPER_PID)}, "W": [list(r) for r in PAPER_W]},
            "runs": [
                {
                    "cell": c.name,
                    "engine": c.grid["backend.name"],
                    "seed": c.grid["seed"],
                    "status": c.status,
                    "error": c.error,
                    "run_dir": c.run_dir,
                    "goal_reached": None if c.result is None else c.result.get("goal_reached"),
                    "evaluations": None if c.result is None else c.result.get("evaluations"),
                    "wall_time_s": None if c.result is None else c.result.get("wall_time_s"),
                    "W": None if c.result is None else c.result.get("W"),
                    "layer1_params": None if c.result is None else c.result.get("layer1_params"),
                }
                for c in report.cells
            ],
            "claims": claims,
            "transfer": _transfer_rows(report),
            "best_runs": dict(report.best),
            "figures": dict(report.figures),
            "notes": list(report.notes),
        }
    )


def write_report(out: Path) -> Report:
    """Build the report of the reproduce study in ``out`` from its files and write its figures,
    REPORT.md, REPORT.html and report.json (each atomically)."""
    report = build_report(out)
    write_figures(report)
    blocks = _blocks(report)
    atomic_write_text(report.out / "REPORT.md", report_markdown(blocks))
    atomic_write_bytes(report.out / "REPORT.html", report_html(blocks, report.out).encode("utf-8"))
    atomic_write_json(report.out / "report.json", report_document(report))
    return report


def verdict_lines(report: Report) -> list[str]:
    """The verdicts as lines for the terminal."""
    width = max(len(c.id) for c in CLAIMS)
    lines = []
    for claim in CLAIMS:
        per = "; ".join(
            f"{e}: {report.verdicts[claim.id][e]['verdict']} ({report.verdicts[claim.id][e]['text']})"
            for e in report.engines
        )
        lines.append(f"{claim.id:<{width}} {claim.title}: {per}")
    return lines
