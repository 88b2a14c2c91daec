"""The figures of a reproduction report: the paper's Figures 4 and 6 redrawn from the runs, and
filmstrips of the best run."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from lccfw.analysis.replay import load_recording, render_filmstrip
from lccfw.core.exceptions import LccfwError
from lccfw.core.plugins import get_registry
from lccfw.study.claims import BACK, C4_BAND, PAPER_PID, band_edge, step_size
from lccfw.study.evidence import Report


# -- figures ---------------------------------------------------------------------------------------------
def _figure_path(report: Report, name: str) -> Path:
    return report.out / FIGURES / name


#: the figures' folder in a report directory
FIGURES = "figures"


def _save(report: Report, key: str, fig: Any) -> None:
    from lccfw.analysis.plots import save_png

    path = _figure_path(report, f"{key}.png")
    path.parent.mkdir(parents=True, exist_ok=True)
    save_png(fig, path)
    report.figures[key] = f"{FIGURES}/{key}.png"


def _fig4(report: Report) -> Any:
    import matplotlib.pyplot as plt

    engines = [e for e in report.engines if e in report.best]
    n = len(next(iter(report.runs.values())).joints) if report.runs else 3
    fig, axes = plt.subplots(max(1, len(engines)), n, figsize=(4.0 * n, 3.2 * max(1, len(engines))), squeeze=False)
    for row, e in zip(axes, engines):
        best = report.runs[report.best[e]]
        for k, ax in enumerate(row):
            joint = best.joints[k]
            for run in (r for r in report.runs.values() if r.engine == e):
                tr = run.stage1.get(joint)
                if tr is not None and run is not best:
                    ax.plot(tr.time, tr.theta, "-", color="0.7", lw=0.7)
            tr = best.stage1.get(joint)
            if tr is not None:
                ax.plot(tr.time, tr.theta, "-", color="tab:blue", lw=1.4, label=f"seed {best.seed} (best run)")
            ax.axhline(best.setpoints[k], color="k", ls="--", lw=0.8, label="set point")
            gains = best.result.get("layer1_params", {}).get(joint)
            learned = "[" + ", ".join(f"{g:.3f}" for g in gains) + "]" if gains else "?"
            paper = "[" + ", ".join(f"{g:.3f}" for g in PAPER_PID[k]) + "]" if k < 3 else "–"
            ax.set_title(f"{e}: {joint}\nlearned {learned}, paper {paper}", fontsize=8)
            ax.set_xlabel("time [s]")
            ax.set_ylabel("angle [rad]")
            ax.grid(alpha=0.3)
        row[0].legend(fontsize=7, loc="lower right")
    fig.suptitle("Fig. 4: each joint under its learned PID alone (stage 1); grey: the other seeds", fontsize=10)
    fig.tight_layout()
    return fig


def _fig6a(report: Report, last: int = 20) -> Any:
    import matplotlib.pyplot as plt

    engines = [e for e in report.engines if e in report.best]
    fig, axes = plt.subplots(1, max(1, len(engines)), figsize=(4.6 * max(1, len(engines)), 3.4), squeeze=False)
    for ax, e in zip(axes[0], engines):
        run = report.runs[report.best[e]]
        curve = run.curve[-last:]
        first = len(run.curve) - len(curve)
        x = np.arange(first, first + len(curve))
        ax.plot(x, curve, "o-", color="tab:blue", ms=3, lw=1.2, label="J(w), the iterate")
        if len(run.curve_best) == len(run.curve):
            best, goal = np.array(run.curve_best[first:]), np.array(run.curve_goal[first:], dtype=bool)
            ax.plot(x, best, "s--", color="tab:orange", ms=3, lw=0.8, label="lowest J of the iteration (w, w + z)")
            if goal.any():
                ax.plot(x[goal], best[goal], "*", color="tab:green", ms=12, label="an evaluation reached the goal")
        ax.legend(fontsize=7)
        ax.set_title(
            f"{e}, seed {run.seed}: J(w), last {len(curve)} of {len(run.curve)} stage-2 iterations", fontsize=8
        )
        ax.set_xlabel("stage-2 iteration")
        ax.set_ylabel("J(w)")
        ax.grid(alpha=0.3)
    fig.suptitle("Fig. 6a: the cost of the best run over its last iterations", fontsize=10)
    fig.tight_layout()
    return fig


def _fig6b(report: Report) -> Any:
    import matplotlib.pyplot as plt

    engines = [e for e in report.engines if e in report.best]
    fig, axes = plt.subplots(1, max(1, len(engines)), figsize=(4.6 * max(1, len(engines)), 3.4), squeeze=False)
    for ax, e in zip(axes[0], engines):
        run = report.runs[report.best[e]]
        sp = run.setpoints[BACK]
        if run.back_before is not None and run.back_after is not None:
            b, a = run.back_before, run.back_after
            ax.plot(b.time, b.theta, ":", color="tab:red", lw=1.4, label=f"before: W = I{' (fell)' if b.fell else ''}")
            ax.plot(
                a.time, a.theta, "-", color="tab:blue", lw=1.2, label=f"after: learned W{' (fell)' if a.fell else ''}"
            )
            band = C4_BAND * step_size(b, sp)
            ax.axhline(
                band_edge(b, sp, band),
                color="0.5",
                ls="-.",
                lw=0.7,
                label=f"{C4_BAND:.0%} of the step past the set point",
            )
        else:
            ax.text(0.5, 0.5, "no evaluation simulated to the end", ha="center", va="center", transform=ax.transAxes)
        ax.axhline(sp, color="k", ls="--", lw=0.8, label="set point")
        ax.set_title(f"{e}, seed {run.seed}: {run.joints[BACK]}", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("angle [rad]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle("Fig. 6b: the back joint before and after coordination learning", fontsize=10)
    fig.tight_layout()
    return fig


def _open_renderer(engine: str, description: Any, *, width: int, height: int) -> Any:
    return get_registry().load("backend", engine).renderer(description, width=width, height=height)


def _renderer_engines(recorded_on: str) -> list[str]:
    """PyBullet's software TinyRenderer first (no OpenGL needed), then the recording's own engine."""
    names = get_registry().names("backend")
    return list(dict.fromkeys([*(["pybullet"] if "pybullet" in names else []), recorded_on]))


def _filmstrips(report: Report, *, frames: int = 8, width: int = 240, height: int = 180) -> None:
    """Figures 3 (W = I falls, simulated to the end) and 5 (the learned W) of each engine's best
    run, drawn by the first renderer that works; a note says why when none does."""
    failures: dict[str, str] = {}
    for e in report.engines:
        if e not in report.best:
            continue
        run = report.runs[report.best[e]]
        run_dir = report.out / "runs" / run.cell
        wanted = [
            (
                "fig3",
                run_dir / "evaluations" / e,
                "baseline",
                f"Fig. 3, {e} seed {run.seed}: learned PIDs and W = I (simulated to the end)",
            ),
            ("fig5", run_dir, "final", f"Fig. 5, {e} seed {run.seed}: learned PIDs and learned W"),
        ]
        for fig, path, episode, title in wanted:
            key = f"{fig}_{e}"
            report.figures[key] = None
            try:
                rec = load_recording(path)
                rec.episode(episode)
            except LccfwError as exc:
                report.notes.append(f"{key} ({title}) is not drawn: {exc}")
                continue
            for engine in _renderer_engines(rec.backend):
                try:
                    with _open_renderer(engine, rec.description, width=width, height=height) as renderer:
                        target = _figure_path(report, f"{key}.png")
                        target.parent.mkdir(parents=True, exist_ok=True)
                        render_filmstrip(
                            rec, episode, renderer, target, frames=frames, title=f"{title}, drawn by {engine}"
                        )
                    report.figures[key] = f"{FIGURES}/{key}.png"
                    break
                except LccfwError as exc:
                    failures[engine] = str(exc)
            if report.figures[key] is None:
                why = "; ".join(f"{k}: {v}" for k, v in failures.items())
                report.notes.append(
                    f"{key} ({title}) is not drawn: no renderer works here ({why}). Draw it where one does: "
                    f"lccfw render {path} --episode {episode}"
                )


def write_figures(report: Report) -> None:
    if not report.best:
        report.notes.append("No run has finished yet: no figures.")
    else:
        _filmstrips(report)
        _save(report, "fig4", _fig4(report))
        _save(report, "fig6a", _fig6a(report))
        _save(report, "fig6b", _fig6b(report))
    # then, not before (a failed drawing leaves the earlier report's figures): a figure of an
    # earlier report that this one did not draw is not left behind
    drawn = {report.out / name for name in report.figures.values() if name}
    for key in ("fig3", "fig4", "fig5", "fig6a", "fig6b"):
        for path in (report.out / FIGURES).glob(f"{key}*.png") if (report.out / FIGURES).is_dir() else []:
            if path not in drawn:
                path.unlink()
