"""The run's PNG plots, after the paper's Figures 4 and 6 (matplotlib, headless Agg backend)."""

from __future__ import annotations

from pathlib import Path

import matplotlib
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from lccfw.core.io import atomic_write_bytes  # noqa: E402
from lccfw.learning.experiment import Experiment  # noqa: E402
from lccfw.learning.runner import ProtocolResult  # noqa: E402

__all__ = ["write_all", "save_png"]

matplotlib.use("Agg")


def save_png(fig: plt.Figure, path: Path) -> None:
    """Write ``fig`` as a PNG to ``path`` atomically, and close it."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def write_all(out: Path, experiment: Experiment, result: ProtocolResult) -> list[Path]:
    paths = [out / "cost_per_iteration.png", out / "stage1_joints.png", out / "back_before_after.png"]
    save_png(_cost_per_iteration(result), paths[0])
    save_png(_stage1_joints(experiment, result), paths[1])
    save_png(_before_after(experiment, result), paths[2])
    return paths


def _cost_per_iteration(result: ProtocolResult) -> plt.Figure:
    """Cost J(w) of the current parameters at each iteration, per learning stage (Figs. 4 and 6a).

    For a learner that never evaluates its iterate (antithetic sampling, an evolution strategy)
    the curve is the cost the learner reports after each iteration (:meth:`Learner.recommend`:
    by default the best cost told so far), and says so; histories without it (older runs) show
    the mean cost of each iteration's evaluations."""
    groups: dict[tuple[str, str], list[tuple[int, float, bool]]] = {}
    labels: dict[tuple[str, str], str] = {}
    by_stage: dict[tuple[str, str], list] = {}
    for e in result.history:
        if e.role not in ("selected", "initial"):
            by_stage.setdefault((e.stage, e.joint), []).append(e)
    for key, rows in by_stage.items():
        current = [(e.iteration, e.cost, e.fell) for e in rows if e.role == "current"]
        reported: dict[int, list] = {}
        for e in rows:
            if e.reported_cost is not None:
                reported.setdefault(e.iteration, []).append(e)
        if current:
            groups[key], labels[key] = current, "J(w)"
        elif reported:
            # a learner that never evaluates its iterate: the cost it reports (Learner.recommend)
            groups[key] = [(it, es[0].reported_cost, any(e.fell for e in es)) for it, es in reported.items()]
            labels[key] = "J reported by the learner"
        else:
            per_it: dict[int, list] = {}
            for e in rows:
                per_it.setdefault(e.iteration, []).append(e)
            groups[key] = [
                (it, float(np.mean([e.cost for e in es])), any(e.fell for e in es)) for it, es in per_it.items()
            ]
            labels[key] = "mean J of the iteration's evaluations"
    n = max(1, len(groups))
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.4), squeeze=False)
    for ax, ((stage, joint), rows) in zip(axes[0], groups.items()):
        it, cost, fell = (np.array(v) for v in zip(*rows))
        ax.plot(it, cost, "-", color="tab:blue", lw=1.2)
        ax.plot(it[fell.astype(bool)], cost[fell.astype(bool)], "x", color="tab:red", label="fell")
        ax.set_title(f"{stage}: {joint}")
        ax.set_xlabel("iteration")
        ax.set_ylabel(labels[(stage, joint)])
        if np.all(cost > 0) and cost.max() / max(cost.min(), 1e-12) > 50:
            ax.set_yscale("log")
        if fell.any():
            ax.legend(loc="upper right", fontsize=8)
        ax.grid(alpha=0.3)
    if not groups:
        axes[0][0].text(0.5, 0.5, "no learning iterations", ha="center", va="center")
    fig.tight_layout()
    return fig


def _stage1_joints(experiment: Experiment, result: ProtocolResult) -> plt.Figure:
    """Each task joint's angle under its learned PID alone, as in stage 1 (Fig. 4)."""
    stages = result.stage1
    n = max(1, len(stages))
    fig, axes = plt.subplots(1, n, figsize=(4.2 * n, 3.4), squeeze=False)
    targets = dict(zip(experiment.task.joints, experiment.task.setpoints))
    for ax, stage in zip(axes[0], stages):
        tr = stage.episode.trajectory
        assert tr is not None
        ax.plot(tr.time, tr.theta[:, 0], color="tab:blue", label="angle")
        ax.axhline(targets[stage.joint], color="k", ls="--", lw=0.8, label="set point")
        text = " ".join(f"{k}={v:.4g}" for k, v in experiment.layer1_scalars(stage.params).items())
        ax.set_title(f"{stage.joint}\n{text}", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("angle [rad]")
        ax.legend(fontsize=8, loc="lower right")
        ax.grid(alpha=0.3)
    if not stages:
        axes[0][0].text(0.5, 0.5, "stage 1 was not run", ha="center", va="center")
    fig.tight_layout()
    return fig


def _before_after(experiment: Experiment, result: ProtocolResult) -> plt.Figure:
    """Task joints and CoM height before (W = I, dotted) and after coordination learning (Fig. 6b)."""
    before, after = result.baseline.trajectory, result.final.trajectory
    assert before is not None and after is not None
    joints = experiment.task.joints
    fig, axes = plt.subplots(1, len(joints) + 1, figsize=(4.0 * (len(joints) + 1), 3.4), squeeze=False)
    for k, (ax, joint) in enumerate(zip(axes[0], joints)):
        ax.plot(before.time, before.theta[:, k], ":", color="tab:red", label="before (initial coordination)")
        ax.plot(after.time, after.theta[:, k], "-", color="tab:blue", label="after (learned)")
        ax.axhline(experiment.task.setpoints[k], color="k", ls="--", lw=0.8)
        ax.set_title(joint)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("angle [rad]")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="lower right")
    ax = axes[0][-1]
    ax.plot(
        before.time, before.com[:, 2], ":", color="tab:red", label=f"before{' (fell)' if result.baseline.fell else ''}"
    )
    ax.plot(after.time, after.com[:, 2], "-", color="tab:blue", label=f"after{' (fell)' if result.final.fell else ''}")
    ax.set_title("centre of mass height")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("z [m]")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig
