"""``lccfw run``: the paper's whole learning protocol, into a new run directory."""

from __future__ import annotations

import shutil
from datetime import datetime
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
import typer
from pydantic import ValidationError

from lccfw.analysis.replay import render_after_run
from lccfw.cli._errors import (
    progress_printer,
    reports_errors,
    sigterm_as_interrupt,
    warn_robot_problems,
    warn_skipped_plugins,
)
from lccfw.cli._progress import LiveProgress, wants_live_display
from lccfw.core.config import ExecutionConfig
from lccfw.core.config_load import dump_config, load_config
from lccfw.core.exceptions import CheckpointError, InvalidConfig, LccfwError, RunDirectoryError
from lccfw.core.lock import RunDirectoryLock
from lccfw.core.plugins import get_registry
from lccfw.learning.checkpoint import STATE_FILE, Checkpoint
from lccfw.learning.executors import make_executor
from lccfw.learning.no_signal import learner_sigma, report

if TYPE_CHECKING:
    from lccfw.learning.experiment import Experiment
    from lccfw.learning.runner import ProtocolResult


RESUME_FORBIDDEN = (
    "backend",
    "learner",
    "controller",
    "layer1",
    "layer2",
    "seed",
    "iterations",
    "out",
    "config",
    "set",
)


@reports_errors
def run(
    backend: Annotated[
        str | None, typer.Option(help="Simulator backend (see `lccfw plugins`). (default: pybullet)")
    ] = None,
    learner: Annotated[str | None, typer.Option(help="Learner (see `lccfw plugins`). (default: wp)")] = None,
    controller: Annotated[
        str | None,
        typer.Option(
            help="A controller layer family; it takes the slot its class declares (e.g. mlp: layer 2). See `lccfw plugins`."
        ),
    ] = None,
    layer1: Annotated[
        str | None, typer.Option(help="Layer-1 family (per-joint feedback, learned in stage 1). (default: pid)")
    ] = None,
    layer2: Annotated[
        str | None, typer.Option(help="Layer-2 family (coordination, learned in stage 2). (default: linear)")
    ] = None,
    seed: Annotated[int | None, typer.Option(help="Integer all randomness derives from. (default: 0)")] = None,
    iterations: Annotated[
        int | None,
        typer.Option(
            help="Learner iterations per learning stage (each stage-1 joint, and stage 2). (default: 40 per stage-1 joint; stage 2 until the goal, at most 1000)"
        ),
    ] = None,
    out: Annotated[
        Path | None, typer.Option(help="Run directory to create. (default: runs/<time>-<backend>-<learner>-seed<seed>)")
    ] = None,
    config: Annotated[
        Path | None, typer.Option("--config", help="TOML config file (e.g. a run's config.toml to repeat it).")
    ] = None,
    set_: Annotated[
        list[str] | None,
        typer.Option("--set", help="Override a config value, e.g. --set task.duration=2 (repeatable)."),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            help="Episodes evaluated in parallel (worker processes, or Ray actors). (default: the run's execution.workers, else this machine's cores, at most 8; ray: every CPU of the cluster)"
        ),
    ] = None,
    executor: Annotated[
        str | None, typer.Option(help="serial, process or ray. (default: process if --workers > 1, else serial)")
    ] = None,
    ray_address: Annotated[
        str | None,
        typer.Option(
            help="Connect the ray executor to this cluster ('auto', 'ray://host:10001'). (default: start a local Ray)"
        ),
    ] = None,
    resume: Annotated[
        Path | None,
        typer.Option(
            help="Continue the interrupted run in this directory (only --workers/--executor/--ray-address/--quiet/--render may be given)."
        ),
    ] = None,
    quiet: Annotated[bool, typer.Option("--quiet", "-q", help="No progress lines.")] = False,
    render: Annotated[
        bool,
        typer.Option(
            "--render",
            help="At the end, draw the baseline and final episodes into RUN_DIR/renders (see `lccfw render`).",
        ),
    ] = False,
) -> None:
    """Learn layer 1 per joint (stage 1; PIDs by default) and the coordination layer (stage 2), then compare the initial coordination (W = I) with the learned one.

    The learning state is saved after every iteration: an interrupted run (Ctrl-C, or killed)
    continues with --resume RUN_DIR and ends with exactly the result of an uninterrupted run.
    Results do not depend on --workers or --executor.
    """
    # imported here: `lccfw --help` and `lccfw plugins` must not load Pinocchio or a simulator
    from lccfw.analysis.run_dir import RESULT_FILE, prepare_run_dir, write_config, write_results
    from lccfw.learning.experiment import Experiment, layer_role
    from lccfw.learning.runner import ProtocolRunner

    given = {"executor": executor, "workers": workers, "ray_address": ray_address}
    if resume is not None:
        named = {
            "backend": backend,
            "learner": learner,
            "controller": controller,
            "layer1": layer1,
            "layer2": layer2,
            "seed": seed,
            "iterations": iterations,
            "out": out,
            "config": config,
            "set": set_,
        }
        clash = [f"--{k}" for k in RESUME_FORBIDDEN if named[k]]
        if clash:
            raise InvalidConfig(
                f"--resume continues a run with its own config; {', '.join(clash)} cannot be given with it "
                "(only --workers, --executor, --ray-address, --quiet and --render)"
            )
        run_dir = resume
        if not (run_dir / "config.toml").is_file():
            raise CheckpointError(f"--resume '{run_dir}' is not a run directory (it has no config.toml)")
        if (run_dir / RESULT_FILE).exists():
            raise CheckpointError(
                f"--resume '{run_dir}' is a finished run (it has {RESULT_FILE}); there is nothing to resume"
            )
        cfg = load_config(run_dir / "config.toml")
    else:
        layers = {"controller.layer1": layer1, "controller.layer2": layer2}
        if controller is not None:
            role = layer_role(get_registry(), controller)
            slot = f"controller.{role}"
            if layers[slot] is not None and layers[slot] != controller:
                raise InvalidConfig(
                    f"--controller {controller} and --{role} {layers[slot]} both choose layer {role[-1]}; give one of them"
                )
            layers[slot] = controller
        cfg = load_config(
            config,
            set_ or [],
            cli={
                "backend.name": backend,
                "learner.name": learner,
                "seed": seed,
                "protocol.iterations": iterations,
                **layers,
            },
        )
    if any(v is not None for v in given.values()):  # the command line replaces the file's [execution]
        try:
            execution = ExecutionConfig(**{k: v for k, v in given.items() if v is not None})
        except ValidationError as exc:
            raise InvalidConfig(_execution_error(exc)) from None
        cfg = cfg.model_copy(update={"execution": execution})
    experiment = Experiment(cfg)
    warn_skipped_plugins()
    experiment.check_engine()  # the engine loads the robot: else an error before anything is written
    warn_robot_problems(experiment.description, cfg.task.joints, cfg.task.setpoints)
    checkpoint = Checkpoint(run_dir) if resume is not None else None
    if checkpoint is not None and not checkpoint.exists():
        if (checkpoint.dir / "state.pkl").exists():
            checkpoint.read_state()  # an old pickle checkpoint is named as such (and never loaded)
        raise CheckpointError(f"--resume '{run_dir}' has no checkpoint ({checkpoint.dir / STATE_FILE} is missing)")

    live = LiveProgress(stop_on_goal=cfg.protocol.stop_on_goal) if wants_live_display(quiet) else None
    progress = live.message if live is not None else progress_printer(quiet)

    p = cfg.protocol
    s1, s2 = p.stage_iterations("stage1"), p.stage_iterations("stage2")
    stages = f"{s1} iterations per stage" if s1 == s2 else f"{s1} iterations per stage-1 joint, {s2} in stage 2"
    if p.stop_on_goal and p.stage2:
        stages += " (stage 2 stops at the held goal)"
    ex = cfg.execution
    # the executor first: an executor that cannot start (no Ray, no cluster) leaves no run directory
    workers = ex.workers if ex.kind == "ray" else ex.local_workers
    pool = make_executor(experiment, kind=ex.kind, workers=workers, address=ex.ray_address, notify=progress)
    lock = None  # one writer per run directory, held until the end
    if resume is None:
        try:
            config_text = dump_config(cfg, experiment.resolved_plugin_options())
            if out is None:
                stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
                out = Path("runs") / f"{stamp}-{cfg.backend.name}-{cfg.learner.name}-seed{cfg.seed}"
            existed = out.exists()
            run_dir = prepare_run_dir(out)
            lock = RunDirectoryLock(run_dir).acquire()
            write_config(run_dir, config_text)
        except BaseException as exc:
            if lock is not None:
                lock.release()
                if not existed:  # nothing is left of a run that could not start
                    shutil.rmtree(run_dir, ignore_errors=True)
            pool.close()
            if isinstance(exc, OSError) and not isinstance(exc, LccfwError):  # RunDirectoryError is an OSError too
                raise RunDirectoryError(f"cannot write the run directory '{out}': {exc.strerror or exc}") from None
            raise
        checkpoint = Checkpoint(run_dir)
    else:
        try:
            lock = RunDirectoryLock(run_dir).acquire()
            checkpoint.verify(experiment.config_hash(), experiment.robot_hash())  # damaged or changed: one line, now
        except BaseException:
            if lock is not None:
                lock.release()
            pool.close()
            raise
    verb = "resuming" if resume is not None else "lccfw run"
    layers_text = f"{cfg.controller.layer1} + {cfg.controller.layer2}"
    where = f"backend {cfg.backend.name}"
    if experiment.conditions:
        names = ", ".join(f"{c.name} ({c.backend})" for c in experiment.conditions)
        where = f"{len(experiment.conditions)} conditions ({cfg.protocol.aggregate} cost): {names}"
    progress(
        f"{verb}: {where}, learner {cfg.learner.name}, controller {layers_text}, seed {cfg.seed}, {stages}, "
        f"executor {pool.describe()} -> {run_dir}"
    )
    runner = ProtocolRunner(
        experiment,
        executor=pool,
        checkpoint=checkpoint,
        resume=resume is not None,
        progress=progress,
        on_iteration=live,
    )
    again = f"resume with: lccfw run --resume {run_dir}"
    try:
        with sigterm_as_interrupt() as terminated:
            if live is not None:
                with live:
                    result = runner.run()
            else:
                result = runner.run()
            for line in divergence_warnings(result):
                typer.echo(line, err=True)
            progress("writing history, trajectories and plots")
            write_results(run_dir, experiment, result)
            checkpoint.remove()
    except KeyboardInterrupt:
        why = "Terminated (SIGTERM)" if terminated else "Interrupted"
        typer.echo(
            f"\n{why} after {runner.saved_evaluations} evaluations; the learning state is saved. To continue, {again}",
            err=True,
        )
        raise typer.Exit(code=143 if terminated else 130) from None
    except CheckpointError:
        raise
    except (LccfwError, OSError) as exc:  # one line: the cause, and how to go on when the state is saved
        saved = checkpoint.exists() and not (run_dir / RESULT_FILE).exists()
        hint = (
            f"; the learning state is saved after {runner.saved_evaluations} evaluations. To continue, {again}"
            if saved
            else ""
        )
        if isinstance(exc, OSError) and not isinstance(exc, LccfwError):
            where = f"'{exc.filename}'" if exc.filename else f"into '{run_dir}'"
            if saved:
                hint = f"; the learning state is saved after {runner.saved_evaluations} evaluations. To continue, free space (or fix the cause), then {again}"
            raise RunDirectoryError(f"cannot write {where}: {exc.strerror or exc}{hint}") from None
        exc.args = (f"{exc}{hint}",)
        raise
    finally:
        pool.close()
        lock.release()
    typer.echo(summary(experiment, result, run_dir))
    if render:
        render_after_run(run_dir, backend=cfg.backend.name, progress=progress)


def _execution_error(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors():
        key = ".".join(str(p) for p in err["loc"])
        flag = f"--{key.replace('_', '-')}" if key else ""
        msg = err["msg"].removeprefix("Value error, ")
        msg = msg[0].lower() + msg[1:]
        parts.append(f"{flag} {msg}, got {err.get('input')!r}" if flag else msg)
    return "invalid execution options: " + "; ".join(parts)


def divergence_warnings(result: ProtocolResult) -> list[str]:
    """``Warning:`` lines for every episode the engine blew up in (empty when none did)."""
    out = []
    episodes = [("baseline episode (W = I)", result.baseline), ("final episode (learned)", result.final)]
    if result.conditions:
        episodes = [
            (f"{what} under condition '{c.setting.name}'", ep)
            for c in result.conditions
            for what, ep in (("baseline episode (W = I)", c.baseline), ("final episode (learned)", c.final))
        ]
    for name, ep in episodes:
        if ep.diverged is not None:
            out.append(f"Warning: the {name} DIVERGED: {ep.diverged}; its numbers are those of a fall, not of physics")
    count = sum(e.diverged for e in result.history)
    if count:
        out.append(
            f"Warning: {count} of {len(result.history)} learning evaluations diverged in the engine (column 'diverged' of history.csv)"
        )
    return out


def condition_lines(result: ProtocolResult) -> list[str]:
    """The table of the final (and baseline) result under each of ``protocol.conditions``."""
    aggregate = result.config.protocol.aggregate
    head = ("condition", "backend", "draw", "J (W = I)", "J (learned)", "goal", "fell")
    rows = [head]
    for c in result.conditions:
        s = c.setting
        rows.append(
            (
                s.name,
                s.backend,
                s.draw,
                f"{c.baseline.cost:.2f}",
                f"{c.final.cost:.2f}",
                _yes(c.final.goal_reached),
                _yes(c.final.fell),
            )
        )
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    out = [f"Each condition's result (the learner was told the {aggregate} of their costs):"]
    for r in rows:
        out.append("  " + "  ".join(f"{v:<{w}}" if i < 3 else f"{v:>{w}}" for i, (v, w) in enumerate(zip(r, widths))))
    out.append("")
    return out


def _yes(flag: bool) -> str:
    return "yes" if flag else "no"


def summary(experiment: Experiment, result: ProtocolResult, run_dir: Path) -> str:
    from lccfw.analysis.run_dir import held_words, hold_summary

    task = experiment.task
    lines = [f"Run finished in {result.wall_time_s:.1f} s, {result.evaluations} learning evaluations -> {run_dir}", ""]
    family1, family2 = experiment.config.controller.layer1, experiment.config.controller.layer2
    scalars = {j: experiment.layer1_scalars(np.asarray(result.pid_gains[j])) for j in task.joints}
    names = ", ".join(next(iter(scalars.values())))
    what = "PID gains" if family1 == "pid" else f"{family1} parameters"
    lines.append(f"Stage 1, {what} ({names}) learned per joint, and cost before -> after:")
    stage1 = {s.joint: s for s in result.stage1}
    for joint in task.joints:
        s = stage1.get(joint)
        cost = f"J {s.initial_cost:10.2f} -> {s.cost:10.2f}" if s else "(not learned)"
        lines.append(f"  {joint:<18} " + " ".join(f"{v:9.5f}" for v in scalars[joint].values()) + f"   {cost}")
    lines.append("")
    views: dict[str, Any] = result.layer2_views
    layer2 = experiment.layer2_cls(len(task.joints), experiment.layer2_options)
    layer2.set_params(result.layer2_params)
    if "W" in views:
        lines.append("Stage 2, coordination W (row i: motor of joint i; column j: PID of joint j):")
        matrix = np.asarray(views["W"])
    else:
        shapes = ", ".join(f"{k} {'x'.join(map(str, np.shape(v)))}" for k, v in views.items())
        moved = np.max(np.abs(result.layer2_params - experiment.initial_layer2_params()), initial=0.0)
        lines.append(
            f"Stage 2, {family2} coordination: {layer2.n_params} parameters ({shapes}), largest change {moved:.5f}"
        )
        jacobian = getattr(layer2, "jacobian", None)
        matrix = np.asarray(jacobian()) if callable(jacobian) else None
        if matrix is not None:
            lines.append(
                "  acts near u = 0 as the linear W = dv/du (row i: motor of joint i; column j: PID of joint j):"
            )
    if matrix is not None:
        for joint, row in zip(task.joints, matrix):
            lines.append(f"  {joint:<18} " + " ".join(f"{v:9.5f}" for v in row))
    if result.stage2 is not None:
        s2 = result.stage2
        stop = "" if s2.stop_reason == "iterations" else f", stopped early: {s2.stop_reason}"
        lines.append(
            f"  J {s2.initial_cost:.2f} (initial) -> {s2.cost:.2f} (learned), {s2.iterations} iterations{stop}"
        )
    goal = next((e for e in result.history if e.goal), None)
    if goal is not None:
        lines.append(
            f"  first evaluation that reached the held goal: #{goal.evaluation + 1} ({goal.stage}, iteration {goal.iteration})"
        )
    first = next((e for e in result.history if e.one_leg), None)
    if first is not None:
        lines.append(
            f"  first evaluation that ended on one leg without falling: #{first.evaluation + 1} ({first.stage}, iteration {first.iteration})"
        )
    lines.append("")
    b, f = result.baseline, result.final
    rows: list[tuple[str, str, str]] = [
        ("", "W = I", "learned"),
        ("cost J", f"{b.cost:.2f}", f"{f.cost:.2f}"),
        ("goal reached (held)", _yes(b.goal_reached), _yes(f.goal_reached)),
        ("goal configuration at T", _yes(b.goal_at_end), _yes(f.goal_at_end)),
        (f"held past T [s] (of {task.hold_s:g})", held_words(hold_summary(b.hold)), held_words(hold_summary(f.hold))),
        ("fell", _yes(b.fell), _yes(f.fell)),
        ("time on ground [s]", f"{b.time_on_ground_s:.2f}", f"{f.time_on_ground_s:.2f}"),
        ("time on one leg [s]", f"{b.one_leg_time_s:.2f}", f"{f.one_leg_time_s:.2f}"),
        ("stands on one leg at the end", _yes(b.one_leg_stand), _yes(f.one_leg_stand)),
        ("CoM drift [m]", f"{b.com_drift:.3f}", f"{f.com_drift:.3f}"),
        ("diverged (engine blow-up)", _yes(b.diverged is not None), _yes(f.diverged is not None)),
    ]
    for k, joint in enumerate(task.joints):
        rows.append((f"final error {joint} [rad]", f"{b.final_errors[k]:+.3f}", f"{f.final_errors[k]:+.3f}"))
    width = max(len(r[0]) for r in rows)
    if result.conditions:
        lines[-1:] = ["", f"Under condition '{result.conditions[0].setting.name}' (the first of protocol.conditions):"]
    lines += [f"  {r[0]:<{width}}  {r[1]:>10}  {r[2]:>10}" for r in rows]
    lines.append("")
    if result.conditions:
        lines += condition_lines(result)
    lines += divergence_warnings(result)
    signal = result.stage2_signal
    if signal is not None and signal.flat and not result.success:  # say why, and what to try
        lines += [*report(signal, experiment.config, sigma=learner_sigma(experiment)), ""]
    tol = task.goal_tolerance_rad
    every = " under every condition" if result.conditions else ""
    held = (
        f", at rest, and still so {task.hold_s:g} s past the end of the episode" if task.hold_steps > 0 else ", at rest"
    )
    lines.append(
        f"Success: the learned coordination reaches the goal configuration on one leg{every} (every task joint within {tol:g} rad of its set point{held})."
        if result.success
        else f"No success: the learned coordination does not reach the goal configuration on one leg{every} (never falling, every task joint within {tol:g} rad at the end{held}; see the table above)."
    )
    return "\n".join(lines)
