r"""The support margin and the task joints of learned controllers over a longer episode.

Each ``--run LABEL=RUN_DIR[@BACKEND][;KEY=VALUE;...]`` is a finished run whose learned controller
is evaluated (in memory: nothing is written into the run) on BACKEND (default: the run's own) for
``--duration`` seconds, with the run's config and the given overrides (for example the engine
settings of before a change). One column per backend; the top row is the CoM's margin inside the
support polygon (Pinocchio, from the engine's state), the bottom row the task joints against their
set points. Prints one line per controller: where the margin ends, its minimum after 12 s, and
whether (and when) the robot fell.

    python benchmarks/hold_figure.py --out docs/images/hold_30s.png \
        --run "MuJoCo before=runs/mj-old;backend.servo_kp=500;backend.contact_timeconst=0.02" \
        --run "MuJoCo now=runs/mj-new" --run "PyBullet now=runs/pb-new"
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from lccfw.analysis.evaluate import evaluate_episodes


def parse(spec: str) -> tuple[str, Path, str | None, list[str]]:
    label, _, rest = spec.partition("=")
    parts = rest.split(";")
    path, _, backend = parts[0].partition("@")
    return label, Path(path), backend or None, [p for p in parts[1:] if p]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--run", action="append", required=True, help="LABEL=RUN_DIR[@BACKEND][;KEY=VALUE...]")
    p.add_argument("--duration", type=float, default=30.0)
    p.add_argument("--out", type=Path, required=True, help="the PNG to write")
    a = p.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = []
    for spec in a.run:
        label, run, backend, sets = parse(spec)
        exp, _, final = evaluate_episodes(
            run, backend=backend, overrides=[f"task.duration={a.duration}", "task.hold_s=0", *sets], record=True
        )
        tr = final.trajectory
        late = tr.time >= 12.0
        fell = f"fell, on the ground from {tr.time[np.argmax(tr.on_ground)]:.2f} s" if final.fell else "stands"
        print(
            f"{label:<22} {exp.config.backend.name:<8} {fell}; margin at {a.duration:g} s {tr.support_margin[-1] * 1e3:6.2f} mm, "
            f"min after 12 s {np.min(tr.support_margin[late]) * 1e3:6.2f} mm; final errors {np.round(exp.task.targets - tr.theta[-1], 3).tolist()} rad"
        )
        curves.append((label, exp.config.backend.name, tr, exp.task))
    backends = list(dict.fromkeys(c[1] for c in curves))
    fig, axes = plt.subplots(2, len(backends), figsize=(6.5 * len(backends), 6.5), sharex=True, squeeze=False)
    for label, backend, tr, task in curves:
        col = backends.index(backend)
        margin = np.where(tr.on_ground, np.nan, tr.support_margin * 1e3)
        (line,) = axes[0, col].plot(tr.time, margin, label=label)
        for k, _joint in enumerate(task.joints):
            axes[1, col].plot(tr.time, tr.theta[:, k], color=line.get_color(), lw=1, label=label if k == 0 else None)
    for col, backend in enumerate(backends):
        top, bottom = axes[0, col], axes[1, col]
        top.set_title(f"on {backend}")
        top.axhline(0.0, color="k", lw=0.8)
        top.axhline(1.0, color="k", lw=0.8, ls=":", label="task.goal_margin_m")
        top.axvline(12.0, color="grey", lw=0.8, ls="--")
        top.set_ylim(-3, 12)
        top.set_ylabel("CoM margin in the support polygon [mm]")
        top.legend(fontsize=8)
        for target in curves[0][3].setpoints:
            bottom.axhline(target, color="k", lw=0.6, ls=":")
        bottom.axvline(12.0, color="grey", lw=0.8, ls="--")
        bottom.set_ylabel("task joints [rad] (dotted: set points)")
        bottom.set_xlabel("time [s] (dashed: the 12 s episode)")
        bottom.legend(fontsize=8)
    fig.tight_layout()
    a.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(a.out, dpi=90)
    print(f"wrote {a.out}")


if __name__ == "__main__":
    main()
