"""The figures of a study's summary: learning curves, evaluations to the goal, the transfer matrix."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from lccfw.study.summary import StudySummary


# -- plots --------------------------------------------------------------------------------------
def _learning_curves(s: StudySummary) -> Any:
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    drawn = False
    labels = set()
    for k, g in enumerate(s.groups):
        curves = [c.curve for c in g.finished if c.curve]
        if not curves:
            continue
        labels.update(c.curve_label for c in g.finished if c.curve)
        length = max(len(c) for c in curves)
        padded = np.array([c + [c[-1]] * (length - len(c)) for c in curves])  # a stopped seed keeps its last J
        q25, median, q75 = np.percentile(padded, [25, 50, 75], axis=0)
        it = np.arange(length)
        color = f"C{k % 10}"
        ax.plot(it, median, "-", color=color, lw=1.5, label=f"{g.label} ({len(curves)} seeds)")
        ax.fill_between(it, q25, q75, color=color, alpha=0.25, lw=0)
        drawn = True
    if drawn:
        values = np.concatenate([np.asarray(c.curve) for c in s.cells if c.curve])
        if np.all(values > 0) and values.max() / max(values.min(), 1e-12) > 50:
            ax.set_yscale("log")
        ax.legend(fontsize=7, loc="upper right")
    else:
        ax.text(0.5, 0.5, "no stage-2 iterations yet", ha="center", va="center", transform=ax.transAxes)
    from matplotlib.ticker import MaxNLocator

    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("stage-2 iteration")
    ax.set_ylabel(" / ".join(sorted(labels)) or "J(w)")
    ax.set_title("stage 2: median and interquartile range across seeds", fontsize=10)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def _evaluations_to_goal(s: StudySummary) -> Any:
    import matplotlib.pyplot as plt

    n = max(1, len(s.groups))
    fig, ax = plt.subplots(figsize=(max(4.5, 1.4 * n + 2), 4.2))
    top = 1.0
    for k, g in enumerate(s.groups):
        values = [v for c in g.finished if (v := c.metric("evaluations_to_goal")) is not None]
        if values:
            ax.boxplot([values], positions=[k], widths=0.5, showfliers=False)
            jitter = np.linspace(-0.12, 0.12, len(values)) if len(values) > 1 else np.zeros(1)
            ax.plot(k + jitter, values, "o", color=f"C{k % 10}", ms=4, alpha=0.8)
            top = max(top, max(values))
    for k, g in enumerate(s.groups):
        reached = g.stats("evaluations_to_goal")["n"]
        ax.annotate(
            f"{reached}/{len(g.finished)} reached",
            (k, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(0, -12),
            textcoords="offset points",
            ha="center",
            fontsize=8,
        )
    ax.set_xticks(range(len(s.groups)))
    ax.set_xticklabels(
        [g.label for g in s.groups], rotation=20 if n > 2 else 0, ha="right" if n > 2 else "center", fontsize=8
    )
    ax.set_xlim(-0.6, n - 0.4)
    ax.set_ylim(0, top * 1.2)
    ax.set_ylabel("evaluations to the goal (from 1, stage 1 included)")
    ax.set_title("evaluations to the goal per group (seeds that reached it)", fontsize=10)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    return fig


def _transfer_matrix(s: StudySummary) -> Any:
    import matplotlib.pyplot as plt

    rows, cols = max(1, len(s.groups)), max(1, len(s.engines))
    fig, ax = plt.subplots(figsize=(2.0 + 1.6 * cols, 1.2 + 0.55 * rows))
    data = np.full((rows, cols), np.nan)
    counts = np.zeros((rows, cols), dtype=int)
    for i, g in enumerate(s.groups):
        for j, b in enumerate(s.engines):
            t = g.transfer(b)
            counts[i, j] = t["n"]
            if t["goal_rate"] is not None:
                data[i, j] = t["goal_rate"]
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.85")
    image = ax.imshow(np.ma.masked_invalid(data), cmap=cmap, vmin=0.0, vmax=1.0, aspect="auto")
    for i in range(rows):
        for j in range(cols):
            text = "–" if np.isnan(data[i, j]) else f"{data[i, j]:.0%}\n(n={counts[i, j]})"
            ax.text(
                j,
                i,
                text,
                ha="center",
                va="center",
                fontsize=8,
                color="white" if not np.isnan(data[i, j]) and data[i, j] < 0.5 else "black",
            )
    ax.set_xticks(range(len(s.engines)))
    ax.set_xticklabels(s.engines)
    ax.set_yticks(range(len(s.groups)))
    ax.set_yticklabels([f"{g.label}\n(trained on {', '.join(g.trained_on()) or '–'})" for g in s.groups], fontsize=7)
    ax.set_xlabel("evaluated on")
    ax.set_title("goal rate of the learned controllers", fontsize=10)
    fig.colorbar(image, ax=ax, fraction=0.05)
    fig.tight_layout()
    return fig
