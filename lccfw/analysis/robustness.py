"""How robust is a learned controller? Evaluate it, and W = I beside it, under perturbed conditions.

``lccfw robustness RUN_DIR`` draws ``samples`` conditions from one seed, evaluates a finished
run's learned controller (the learned PIDs with the learned coordination) and its baseline (the
learned PIDs with W = I) under each, on every chosen backend, and writes
``RUN_DIR/robustness/<name>/``: ``robustness.json``, ``samples.csv`` (one row per backend,
controller and sample), ``robustness.png`` and ``timing.json``. The run's own files are never
touched.

The perturbations of a sample (drawn in :mod:`lccfw.sim.perturbations`, each from its own stream
of the sample's seed, so that adding one perturbation leaves the draws of the others unchanged;
the same conditions on every backend; run by :class:`~lccfw.learning.evaluator.RobustnessEvaluator`):

- ``mass`` FRAC: every link's mass and inertia tensor times its own factor, uniform in
  [1 - FRAC, 1 + FRAC] (a backend capability, :meth:`lccfw.sim.robot.Robot.perturb`). The fall check's
  Pinocchio model gets the same factors (its inertias are rescaled after construction), so the
  CoM it judges is the one the engine simulates; its "CoM dropped" threshold is 60 % of the
  perturbed robot's standing CoM height.
- ``friction`` FRAC: the foot/floor Coulomb coefficient times a factor uniform in
  [1 - FRAC, 1 + FRAC] (a backend capability).
- ``joint_noise`` RAD: every joint's initial angle plus uniform noise in [-RAD, RAD], clipped to
  the joint's limits (the base stays at the standing position; held joints are then held at
  their noisy angle).
- ``delay`` STEPS: the controller's command applied STEPS control steps late (zero before the
  first one arrives): a :class:`~lccfw.task.perturbed.PerturbedController` around the run's controller.
- ``sensor_noise`` RAD: Gaussian noise of standard deviation RAD on each measured task joint
  angle the controller sees, every control step (seeded per sample; the cost and the goal are
  judged on the true angles).
- ``push`` N: a horizontal force of N newtons on the torso's centre of mass, in a uniformly random
  direction, for :data:`PUSH_DURATION_S` from a time uniform in [0, duration - 0.1 s] (a backend
  capability).

Sample 0 is always the nominal condition (nothing perturbed): on the training backend it is the
run's final (and baseline) episode. Rates are over all samples, sample 0 included.
"""

from __future__ import annotations

import contextlib
import csv
import io
import itertools
import re
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lccfw.analysis.evaluate import check_task_joints, learned_params, load_run, require_keys
from lccfw.analysis.run_dir import RESULT_FILE, episode_summary, finite_or_none, library_versions
from lccfw.core.config import Config, ExecutionConfig
from lccfw.core.config_load import config_document, load_config
from lccfw.core.exceptions import InvalidConfig, LccfwError, RunDirectoryError
from lccfw.core.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from lccfw.core.plugins import get_registry
from lccfw.core.records import EpisodeResult, Job
from lccfw.learning.executors import make_executor
from lccfw.learning.experiment import FACTORY, Experiment
from lccfw.sim.perturbations import PUSH_DURATION_S, PUSH_LINK, Condition, RobustnessOptions, draw_conditions
from lccfw.sim.robot import unsupported_perturbation
from lccfw.task.perturbed import PerturbedSpec

__all__ = ["RobustnessRecord", "robustness_run"]
#: the controllers evaluated, by their name in the records: the learned one and W = I
CONTROLLERS = ("learned", "identity")

_FALL_MODEL = (
    "with mass scaling the fall check's Pinocchio model gets the same per-link factors as the engine "
    "(mass and rotational inertia about the link CoM), and 'CoM dropped' is judged against the perturbed "
    "robot's standing CoM height"
)


# -- the command ------------------------------------------------------------------------------------
@dataclass(frozen=True)
class RobustnessRecord:
    out: Path
    document: dict[str, Any]
    wall_time_s: float


@dataclass
class _Backend:
    name: str
    config: Config
    experiment: Experiment
    results: dict[str, list[EpisodeResult]] = field(default_factory=dict)
    wall_time_s: float = 0.0
    execution: str = ""


_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,99}$")


def _option_of(perturbation: str) -> str:
    return {"mass": "--mass", "friction": "--friction", "push": "--push"}[perturbation]


def robustness_run(
    run_dir: Path,
    options: RobustnessOptions,
    *,
    backends: Sequence[str] | None = None,
    name: str | None = None,
    overrides: Sequence[str] = (),
    workers: int | None = None,
    progress: Callable[[str], None] = lambda msg: None,
) -> RobustnessRecord:
    """Evaluate a finished run under ``options`` on ``backends`` (default: every registered
    backend) and write ``RUN_DIR/robustness/<name>/``. Everything is checked before the
    directory is made; a failure leaves nothing behind."""
    run_dir = Path(run_dir)
    source = load_run(run_dir)
    if source.get("kind") in ("evaluation", "robustness"):
        raise InvalidConfig(
            f"'{run_dir}' is an {source.get('kind')} record; give the run it came from ({source.get('source_run')})"
        )
    require_keys(source, run_dir / RESULT_FILE)
    options.check()
    if name is not None and not _NAME.match(name):
        raise InvalidConfig(
            f"--name must be 1 to 100 letters, digits, '.', '_', '+' or '-' (not starting with one of the last four), got '{name}'"
        )
    if workers is not None and workers < 1:
        raise InvalidConfig(f"--workers must be >= 1, got {workers}")
    registry = get_registry()
    names = list(backends) if backends else sorted(registry.names("backend"))
    if len(set(names)) != len(names):
        raise InvalidConfig(f"--backend names a backend twice: {', '.join(names)}")
    chosen: list[_Backend] = []
    for b in names:
        registry.get("backend", b)  # unknown names: the registry's message, with did-you-mean
        config = load_config(run_dir / "config.toml", list(overrides), cli={"backend.name": b})
        if workers is not None:
            config = config.model_copy(
                update={"execution": ExecutionConfig(executor="serial" if workers == 1 else "process", workers=workers)}
            )
        experiment = Experiment(config)
        for perturbation, value in (("mass", options.mass), ("friction", options.friction), ("push", options.push)):
            if value and perturbation not in experiment.backend_cls.perturbations:
                raise InvalidConfig(
                    unsupported_perturbation(experiment.backend_cls, perturbation, _option_of(perturbation))
                )
        check_task_joints(source, experiment)
        options.check(n_steps=experiment.task.n_steps)
        chosen.append(_Backend(b, config, experiment))
    first = chosen[0].experiment
    pid, w = learned_params(source, first, run_dir / RESULT_FILE)
    for b in chosen:
        b.experiment.check_engine()
    desc = first.description
    conditions = draw_conditions(options, links=desc.links, joints=desc.joint_names, duration=first.task.duration)

    root = run_dir / "robustness"
    root_created, out = not root.is_dir(), None
    try:
        out = _new_directory(root, name, options.default_name())
        return _evaluate_into(out, run_dir, source, options, chosen, conditions, pid, w, progress)
    except BaseException as exc:  # a failed evaluation leaves nothing behind
        if out is not None:
            shutil.rmtree(out, ignore_errors=True)
        if root_created:
            with contextlib.suppress(OSError):
                root.rmdir()  # only when empty: another evaluation may be writing beside this one
        if isinstance(exc, OSError) and not isinstance(exc, LccfwError):
            raise RunDirectoryError(
                f"cannot write the robustness results into '{out}': {exc.strerror or exc}"
            ) from None
        raise


def _new_directory(root: Path, name: str | None, base: str) -> Path:
    """``root/name``, or without a name the first free of ``root/base``, ``base-2``, ...: made with
    mkdir, not checked then made, so two evaluations of one run started at once never share one."""
    try:
        root.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunDirectoryError(f"cannot create the robustness directory '{root}': {exc.strerror or exc}") from None
    candidates = [name] if name is not None else (base if k == 1 else f"{base}-{k}" for k in itertools.count(1))
    for candidate in candidates:
        out = root / candidate
        try:
            out.mkdir()
            return out
        except FileExistsError:
            continue
        except OSError as exc:
            raise RunDirectoryError(f"cannot create the robustness directory '{out}': {exc.strerror or exc}") from None
    raise RunDirectoryError(f"'{root / str(name)}' exists already: choose another --name, or remove it")


def _evaluate_into(
    out: Path,
    run_dir: Path,
    source: dict[str, Any],
    options: RobustnessOptions,
    chosen: list[_Backend],
    conditions: list[Condition],
    pid: np.ndarray,
    w: np.ndarray,
    progress: Callable[[str], None],
) -> RobustnessRecord:
    started = time.perf_counter()
    for b in chosen:
        exp = b.experiment
        joints = exp.task.joints
        w0 = exp.initial_layer2_params()
        jobs = []
        for c in conditions:
            for controller, params, stage in (("learned", w, "final"), ("identity", w0, "baseline")):
                spec = PerturbedSpec(stage, joints, False, tuple(pid.tolist()), True, condition=c)
                jobs.append(
                    Job(spec, params, label=f"episode 'sample {c.sample}, {controller} controller, on {b.name}'")
                )
        ex = b.config.execution
        workers = ex.workers if ex.kind == "ray" else ex.local_workers
        t0 = time.perf_counter()
        with make_executor(
            exp, kind=ex.kind, workers=workers, address=ex.ray_address, factory=FACTORY, notify=progress
        ) as pool:
            b.execution = pool.describe()
            progress(f"{b.name}: {len(conditions)} samples x 2 controllers ({b.execution})")
            done: dict[int, EpisodeResult] = {}
            every = max(1, len(jobs) // 10)
            for i, result in pool.imap(jobs):
                done[i] = result
                if len(done) % every == 0 or len(done) == len(jobs):
                    progress(f"{b.name}: {len(done)}/{len(jobs)} episodes")
        b.wall_time_s = time.perf_counter() - t0
        results = [done[i] for i in range(len(jobs))]
        b.results = {"learned": results[0::2], "identity": results[1::2]}
    doc = _document(run_dir, source, options, chosen, conditions)
    atomic_write_json(out / "robustness.json", doc)
    atomic_write_text(out / "samples.csv", _csv(chosen, conditions))
    _plot(doc, chosen, out / "robustness.png")
    wall = time.perf_counter() - started
    atomic_write_json(
        out / "timing.json",
        {
            "wall_time_s": wall,
            "backends": {b.name: {"wall_time_s": b.wall_time_s, "execution": b.execution} for b in chosen},
        },
    )
    return RobustnessRecord(out, doc, wall)


#: what robustness.json keeps of each episode: these keys of result.json's episode summary
_EPISODE_KEYS = (
    "goal_reached",
    "fell",
    "cost",
    "time_on_ground_s",
    "one_leg_time_s",
    "ended_at_fall_s",
    "final_support_margin_m",
    "diverged",
)


def _episode(r: EpisodeResult) -> dict[str, Any]:
    summary = episode_summary(r, ())
    return {k: summary[k] for k in _EPISODE_KEYS}


def _summary(results: list[EpisodeResult]) -> dict[str, Any]:
    costs = np.array([r.cost for r in results])
    n = len(results)
    return {
        "samples": n,
        "goal_rate": sum(bool(r.goal_reached) for r in results) / n,
        "fall_rate": sum(bool(r.fell) for r in results) / n,
        "median_cost": float(np.median(costs)),
        "worst_cost": float(costs.max()),
        "worst_sample": int(np.argmax(costs)),
        # the CoM's distance inside the support polygon at T: what decides the goal under --mass
        "median_final_margin_m": finite_or_none(float(np.median([r.final_support_margin_m for r in results]))),
        "diverged": sum(r.diverged is not None for r in results),
        "nominal": _episode(results[0]),
    }


def _document(
    run_dir: Path,
    source: dict[str, Any],
    options: RobustnessOptions,
    chosen: list[_Backend],
    conditions: list[Condition],
) -> dict[str, Any]:
    desc = chosen[0].experiment.description
    per_backend = {}
    for b in chosen:
        exp = b.experiment
        per_backend[b.name] = {
            "samples": len(conditions),
            "learned": _summary(b.results["learned"]),
            "identity": _summary(b.results["identity"]),
            "results": [
                {
                    "sample": c.sample,
                    "perturbation": c.document(desc.joint_names),
                    **{name: _episode(b.results[name][k]) for name in CONTROLLERS},
                }
                for k, c in enumerate(conditions)
            ],
            "config": config_document(b.config, exp.resolved_plugin_options(), exclude={"execution"}),
            "versions": library_versions(exp.backend_cls.versions()),
        }
    return {
        "kind": "robustness",
        "source_run": str(run_dir),
        "trained_on": source["backend"],
        "learner": source["learner"],
        "controller": source["controller"],
        "robot": source["robot"],
        "run_seed": source["seed"],
        "task_joints": source["task_joints"],
        "options": asdict(options),
        "push": {
            "link": PUSH_LINK,
            "duration_s": PUSH_DURATION_S,
            "start": "uniform in [0, duration - duration_s]",
            "direction": "uniform horizontal",
        },
        "controllers": {
            "learned": "the run's learned PIDs with its learned coordination",
            "identity": "the run's learned PIDs with W = I",
        },
        "rates": "over all samples; sample 0 is the nominal condition",
        "fall_model": _FALL_MODEL,
        "backends": per_backend,
    }


def _csv(chosen: list[_Backend], conditions: list[Condition]) -> str:
    desc = chosen[0].experiment.description
    links, joints = list(desc.links), list(desc.joint_names)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(
        [
            "backend",
            "controller",
            "sample",
            "goal_reached",
            "fell",
            "diverged",
            "cost",
            "time_on_ground_s",
            "one_leg_time_s",
            "final_support_margin_m",
            "friction_scale",
            "delay_steps",
            "sensor_noise_rad",
            "push_start_s",
            "push_fx_n",
            "push_fy_n",
            *[f"mass_scale_{link}" for link in links],
            *[f"joint_noise_{j}_rad" for j in joints],
        ]
    )
    for b in chosen:
        for name in CONTROLLERS:
            for c, r in zip(conditions, b.results[name]):
                mass = dict(c.mass_scale)
                noise = dict(zip(joints, c.joint_noise))
                push = c.push
                writer.writerow(
                    [
                        b.name,
                        name,
                        c.sample,
                        int(r.goal_reached),
                        int(r.fell),
                        int(r.diverged is not None),
                        repr(float(r.cost)),
                        repr(float(r.time_on_ground_s)),
                        repr(float(r.one_leg_time_s)),
                        repr(float(r.final_support_margin_m)),
                        repr(c.friction_scale),
                        c.delay_steps,
                        repr(c.sensor_noise_rad),
                        "" if push is None else repr(push.start_s),
                        "" if push is None else repr(push.force[0]),
                        "" if push is None else repr(push.force[1]),
                        *[repr(mass.get(link, 1.0)) for link in links],
                        *[repr(noise.get(j, 0.0)) for j in joints],
                    ]
                )
    return buf.getvalue()


def _plot(doc: dict[str, Any], chosen: list[_Backend], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = {"learned": "learned W", "identity": "W = I"}
    colors = {"learned": "tab:blue", "identity": "tab:gray"}
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8))
    ax = axes[0]
    width = 0.2
    xs = np.arange(len(chosen))
    for k, (name, metric, hatch) in enumerate(
        [
            ("learned", "goal_rate", ""),
            ("identity", "goal_rate", ""),
            ("learned", "fall_rate", "//"),
            ("identity", "fall_rate", "//"),
        ]
    ):
        values = [doc["backends"][b.name][name][metric] for b in chosen]
        ax.bar(
            xs + (k - 1.5) * width,
            values,
            width,
            color=colors[name],
            hatch=hatch,
            edgecolor="k",
            lw=0.5,
            label=f"{labels[name]}: {'goal' if metric == 'goal_rate' else 'fall'} rate",
        )
    ax.set_xticks(xs, [b.name for b in chosen])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("fraction of samples")
    ax.set_title(
        fontsize=8,
        label=f"{len(doc['backends'][chosen[0].name]['results'])} samples: "
        + (", ".join(f"{k} {v:g}" for k, v in _used(doc).items()) or "nominal"),
    )
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3, axis="y")
    ax = axes[1]
    for i, b in enumerate(chosen):
        for j, name in enumerate(CONTROLLERS):
            rows = doc["backends"][b.name]["results"]
            cost = np.array([r[name]["cost"] for r in rows])
            goal = np.array([r[name]["goal_reached"] for r in rows])
            x = np.full(len(cost), i + (j - 0.5) * 0.35) + np.linspace(-0.08, 0.08, len(cost))
            ax.scatter(
                x[goal],
                cost[goal],
                marker="o",
                color=colors[name],
                s=14,
                label=f"{labels[name]}, goal" if i == 0 else None,
            )
            ax.scatter(
                x[~goal],
                cost[~goal],
                marker="x",
                color=colors[name],
                s=14,
                label=f"{labels[name]}, no goal" if i == 0 else None,
            )
            ax.scatter(
                [x[0]],
                [cost[0]],
                marker="s",
                facecolor="none",
                edgecolor="k",
                s=40,
                label="nominal (sample 0)" if i == 0 and j == 0 else None,
            )
    ax.set_xticks(xs, [b.name for b in chosen])
    ax.set_yscale("log")
    ax.set_ylabel("episode cost J")
    ax.set_title("cost of every sample")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    atomic_write_bytes(path, buf.getvalue())


def _used(doc: dict[str, Any]) -> dict[str, float]:
    return RobustnessOptions(**doc["options"]).used
