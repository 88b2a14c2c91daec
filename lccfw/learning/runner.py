"""The paper's learning protocol (section 4.3), independent of any particular backend or learner.

Stage 1 learns each task joint's PID alone: the other joints are held at their standing angles.
Joints in ``protocol.suspended_joints`` (hip and knee by default) learn with the base held in the
air, so that they cannot fall (the paper trained them lying down for the same reason); the others
(the back) learn standing, with the fall penalty. Stage 2 learns the coordination layer with all
learned PIDs active, starting from its initial parameters (``W0 = I``).

Everything is built from a :class:`~lccfw.core.config.Config`. Seeds derive from ``config.seed``
through one ``numpy.random.SeedSequence``: one child per learning stage, in a fixed order.

The candidates of each learner iteration are evaluated by an executor (:mod:`lccfw.learning.executors`:
serial, process pool or Ray), which changes the speed and never the numbers. With a checkpoint
(:mod:`lccfw.learning.checkpoint`) the learning state is saved after every iteration, and a resumed run
ends with exactly the result of an uninterrupted one.

With ``protocol.conditions`` (:mod:`lccfw.learning.conditions`) every evaluation, in both stages and for
the baseline and final episodes, is one episode per condition; the learner is told their
aggregate (``protocol.aggregate``).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from lccfw.core.config import Config
from lccfw.core.exceptions import CheckpointError, InvalidConfig
from lccfw.core.records import EpisodeResult, EpisodeSpec, Evaluation, Job, StageResult
from lccfw.learners.base import Candidate, Learner
from lccfw.learning.checkpoint import Checkpoint, RunState, SavedLearner
from lccfw.learning.conditions import ConditionResult, aggregate_row, condition_spec, draw, outcome
from lccfw.learning.executors import SerialExecutor
from lccfw.learning.executors.base import Executor
from lccfw.learning.no_signal import NO_SIGNAL_ITERATIONS, StageSignal, early_warning, goal_static_margin, stage_signal

if TYPE_CHECKING:
    from lccfw.learning.conditions import ConditionResult
from lccfw.learning.experiment import Experiment

__all__ = ["StagePlan", "ProtocolResult", "ProtocolRunner", "StageProgress", "run_protocol"]


class StageProgress(NamedTuple):
    """What a learning stage has done so far, after each learner iteration (for progress displays)."""

    label: str  # "stage 1 back_roll (standing)", "stage 2 coordination"
    stage_index: int  # position in the plan (stage-1 joints first, then stage 2)
    stages: int  # learning stages in the plan
    iteration: int  # learner iterations done in this stage
    iterations: int  # the stage's iteration budget
    evaluations: int  # evaluations done in this stage
    budget: int  # the stage's evaluation budget (iterations x evaluations per iteration, or max_evaluations)
    total_evaluations: int  # evaluations of the whole run so far
    best_cost: float  # the lowest cost evaluated in this stage
    best_one_leg_s: float  # time on one leg of that evaluation [s]
    goal: bool  # an evaluation of this stage reached the goal
    elapsed_s: float  # wall time of the run so far [s]
    stage_elapsed_s: float  # wall time of this stage so far (since the run started or resumed) [s]


@dataclass
class ProtocolResult:
    config: Config
    stage1: list[StageResult]
    stage2: StageResult | None
    baseline: EpisodeResult  # learned PIDs, initial coordination (W = I)
    final: EpisodeResult  # learned PIDs, learned coordination
    history: list[Evaluation]
    pid_gains: dict[str, list[float]]  # layer-1 parameters per joint (PID gains for pid)
    layer2_params: np.ndarray
    layer2_views: dict[str, Any]
    wall_time_s: float
    versions: dict[str, str] = field(default_factory=dict)
    execution: str = "serial"  # how the episodes were run (never changes the numbers)
    #: under ``protocol.conditions``: the baseline and final episodes under each condition
    #: (``baseline`` and ``final`` above are then the first condition's); [] : one nominal condition
    conditions: list[ConditionResult] = field(default_factory=list)
    #: stage 2's signal: whether its first iterations' costs differed (None without stage 2)
    stage2_signal: StageSignal | None = None

    @property
    def evaluations(self) -> int:
        return len(self.history)

    @property
    def success(self) -> bool:
        """The learned controller reaches the goal configuration on one leg (never fell, only the
        stance foot down, CoM over it, every task joint within the goal tolerance at the end),
        under every condition of ``protocol.conditions``."""
        if self.conditions:
            return all(bool(c.final.goal_reached) for c in self.conditions)
        return bool(self.final.goal_reached)

    @property
    def first_goal_evaluation(self) -> int | None:
        """The first learning evaluation that reached the goal (its number in history.csv)."""
        return next((e.evaluation for e in self.history if e.goal), None)


ProgressFn = Callable[[str], None]


@dataclass(frozen=True)
class StagePlan:
    """One learning stage of the protocol: what it learns, from where, with which seed."""

    spec: EpisodeSpec
    label: str
    seed: np.random.SeedSequence

    @property
    def joint(self) -> str:
        return self.spec.joints[0] if self.spec.stage == "stage1" else "all"


def _job_label(spec: EpisodeSpec, joint: str, iteration: int, k: int, role: str) -> str:
    where = f"stage 1 {joint}" if spec.stage == "stage1" else spec.stage.replace("stage2", "stage 2")
    return f"episode '{where}, iteration {iteration}, candidate {k} ({role})'"


class ProtocolRunner:
    """Runs the protocol's learning stages through an executor, checkpointing every iteration.

    ``executor`` defaults to a serial one owned by the runner. With ``checkpoint``, the state is
    saved after every learner iteration and :meth:`run` continues from it when ``resume`` is true.
    """

    def __init__(
        self,
        experiment: Experiment,
        *,
        executor: Executor | None = None,
        checkpoint: Checkpoint | None = None,
        resume: bool = False,
        progress: ProgressFn = lambda msg: None,
        on_iteration: Callable[[StageProgress], None] | None = None,
    ) -> None:
        self.experiment = experiment
        self.on_iteration = on_iteration
        self.config = experiment.config
        self.progress = progress
        self._own_executor = executor is None
        self.executor = executor if executor is not None else SerialExecutor(experiment, notify=progress)
        self.checkpoint = checkpoint
        self.resume = resume
        self.history: list[Evaluation] = []
        self.stages: list[StageResult] = []  # finished learning stages, in plan order
        # one seed child per learning stage, in a fixed order: stage-1 joints, then stage 2
        self._seeds = np.random.SeedSequence(self.config.seed).spawn(len(experiment.task.joints) + 1)
        self._t0 = time.perf_counter()  # wall_time_s counts from here (moved back on resume)

    @property
    def saved_evaluations(self) -> int:
        """History rows in the last saved checkpoint (all rows without a checkpoint)."""
        return len(self.history) if self.checkpoint is None else self.checkpoint.saved_rows

    def _wall_time(self) -> float:
        return time.perf_counter() - self._t0

    # -- the plan -------------------------------------------------------------------------------
    def stage1_plans(self) -> list[StagePlan]:
        config, task = self.config, self.experiment.task
        plans = []
        if config.protocol.stage1:
            for k, joint in enumerate(task.joints):
                fixed = joint in config.protocol.suspended_joints
                where = "suspended" if fixed else "standing"
                plans.append(
                    StagePlan(
                        EpisodeSpec("stage1", (joint,), fixed_base=fixed), f"stage 1 {joint} ({where})", self._seeds[k]
                    )
                )
        return plans

    def pid_gains(self) -> dict[str, np.ndarray]:
        learned = {s.joint: s.params for s in self.stages if s.stage == "stage1"}
        return {j: learned.get(j, self.experiment.initial_pid_params(1)) for j in self.experiment.task.joints}

    def coordination_spec(self) -> EpisodeSpec:
        gains = self.pid_gains()
        pid = np.concatenate([gains[j] for j in self.experiment.task.joints])
        return EpisodeSpec(
            "stage2", self.experiment.task.joints, fixed_base=False, pid_gains=tuple(pid.tolist()), coordination=True
        )

    def plan(self, index: int) -> StagePlan | None:
        """The learning stage at ``index`` (stage 2 depends on the stage-1 results before it)."""
        stage1 = self.stage1_plans()
        if index < len(stage1):
            return stage1[index]
        if index == len(stage1) and self.config.protocol.stage2:
            return StagePlan(self.coordination_spec(), "stage 2 coordination", self._seeds[-1])
        return None

    # -- running --------------------------------------------------------------------------------
    def run(self) -> ProtocolResult:
        self._t0 = time.perf_counter()
        state = self._start_state()
        self._t0 -= state.wall_time_s  # a resumed run counts the time spent before it stopped
        try:
            while (plan := self.plan(state.stage_index)) is not None:
                self._learn(plan, state)
                state = RunState(
                    config_hash=state.config_hash,
                    stage_index=state.stage_index + 1,
                    history_rows=len(self.history),
                    history_bytes=state.history_bytes,
                    history_sha256=state.history_sha256,
                    robot_hash=state.robot_hash,
                    wall_time_s=self._wall_time(),
                )
                if self.checkpoint is not None:
                    self.checkpoint.save_state(state)
            self.progress("evaluating the initial coordination (baseline) and the learned one (final)")
            coord = self.coordination_spec()
            w0 = self.experiment.initial_layer2_params()
            stage2 = next((s for s in self.stages if s.stage == "stage2"), None)
            w = stage2.params if stage2 is not None else w0
            pair = [
                (replace(coord, stage="baseline"), w0, "the baseline episode (initial coordination)"),
                (replace(coord, stage="final"), w, "the final episode (learned coordination)"),
            ]
            jobs = [
                job
                for spec, x, label in pair
                for job in self._condition_jobs(spec, x, label, record=True, evaluation=None)
            ]
            episodes = self.executor.run(jobs)
            m = max(1, len(self.experiment.conditions))
            baseline, final = episodes[0], episodes[m]
            conditions = []
            if self.experiment.conditions:
                conditions = [
                    ConditionResult(
                        setting,
                        draw(self.experiment, setting, evaluation=None),
                        episodes[j],
                        episodes[m + j],
                        tuple(self.experiment.description.joint_names),
                    )
                    for j, setting in enumerate(self.experiment.conditions)
                ]
            layer2 = self.experiment.layer2_cls(len(self.experiment.task.joints), self.experiment.layer2_options)
            layer2.set_params(w)
            return ProtocolResult(
                config=self.config,
                stage1=[s for s in self.stages if s.stage == "stage1"],
                stage2=stage2,
                baseline=baseline,
                final=final,
                history=self.history,
                pid_gains={j: g.tolist() for j, g in self.pid_gains().items()},
                layer2_params=w.copy(),
                layer2_views=layer2.describe(),
                wall_time_s=self._wall_time(),
                versions=self.experiment.backend_cls.versions(),
                execution=self.executor.describe(),
                conditions=conditions,
                stage2_signal=None
                if stage2 is None
                else stage_signal(
                    [e for e in self.history if e.stage == "stage2"],
                    duration=self.config.task.duration,
                    control_dt=self.config.task.control_dt,
                    goal_margin_m=goal_static_margin(self.experiment),
                ),
            )
        finally:
            if self.checkpoint is not None:
                self.checkpoint.close()
            if self._own_executor:
                self.executor.close()

    def learn_stage(self, plan: StagePlan) -> StageResult:
        """Run one learning stage on its own (no checkpoint), e.g. stage 2 from given PIDs; its
        rows are appended to :attr:`history`."""
        state = RunState(config_hash=self.experiment.config_hash(), stage_index=len(self.stages))
        self._t0 = time.perf_counter()
        self._learn(plan, state)
        return self.stages[-1]

    def _start_state(self) -> RunState:
        config_hash = self.experiment.config_hash()
        if self.checkpoint is None:
            return RunState(config_hash=config_hash)
        robot_hash = self.experiment.robot_hash()
        if not self.resume:
            self.checkpoint.create()
            state = RunState(config_hash=config_hash, robot_hash=robot_hash)
            self.checkpoint.save_state(state)
            return state
        state, self.history, self.stages = self.checkpoint.load(config_hash, robot_hash)
        plan = self.plan(state.stage_index)
        where = "the baseline and final episodes" if plan is None else f"{plan.label}, iteration {state.iteration}"
        self.progress(f"resuming after {len(self.history)} evaluations: {where}")
        return state

    def _learn(self, plan: StagePlan, state: RunState) -> None:
        """Run (or continue) one learning stage; append its finished result to :attr:`stages`."""
        exp, config, spec = self.experiment, self.config, plan.spec
        p = config.protocol
        iterations = p.stage_iterations("stage1" if spec.stage == "stage1" else "stage2")
        target = p.stage1_target_cost if spec.stage == "stage1" else p.stage2_target_cost
        x0 = exp.initial_pid_params(1) if spec.stage == "stage1" else exp.initial_layer2_params()
        if not isinstance(state.learner, Learner):
            saved = state.learner
            state.learner = exp.learner_cls(
                x0, options=exp.learner_options, rng=np.random.default_rng(plan.seed), bounds=exp.bounds(spec)
            )
            if isinstance(saved, SavedLearner):  # resumed: the learner goes on from its saved state
                try:
                    state.learner.load_state_dict(saved.state)
                except (KeyError, TypeError, ValueError, IndexError) as exc:
                    raise CheckpointError(
                        f"the learner state in the checkpoint of '{self.checkpoint.run_dir if self.checkpoint else '?'}' cannot be "
                        f"loaded into learner '{exp.config.learner.name}': {type(exc).__name__}: {exc}"
                    ) from None
        learner = state.learner
        every = max(1, iterations // 10)
        started = self._wall_time()
        # the stage's best evaluation so far (a resumed stage has rows already), for progress displays
        done = [e for e in self.history if e.stage == spec.stage and e.joint == plan.joint and e.role != "selected"]
        best_row = min(done, key=lambda e: e.cost, default=None)
        goal = any(e.goal for e in done)
        while state.stop_reason is None:
            if state.iteration >= iterations:
                state.stop_reason = "iterations"
                break
            if target is not None and state.best_cost <= target:
                state.stop_reason = "target cost"
                break
            if p.patience is not None and state.stalled >= p.patience:
                state.stop_reason = "no improvement"
                break
            candidates = learner.ask()
            told = len(candidates)
            if state.iteration == 0 and not any(np.array_equal(c.x, x0) for c in candidates):
                # a learner that never evaluates its iterate (antithetic sampling): J(x0) is
                # evaluated once, for the stage's initial cost; the learner is not told it
                candidates = [*candidates, Candidate(x0.copy(), "initial")]
            if p.max_evaluations is not None and state.stage_evaluations + len(candidates) > p.max_evaluations:
                state.stop_reason = "evaluations"
                break
            results = self._evaluate(plan, state, candidates)
            it = state.iteration
            rows = [
                self._row(len(self.history) + k, spec.stage, plan.joint, it, c.role, c.x, r)
                for k, (c, r) in enumerate(zip(candidates, results))
            ]
            costs = [row.cost for row in rows]
            learner.tell(candidates[:told], costs[:told])
            reported = _reported_cost(learner)
            rows = [replace(row, reported_cost=reported) for row in rows]
            if state.initial_cost is None:
                state.initial_cost = next(cost for c, cost in zip(candidates, costs) if np.array_equal(c.x, x0))
            improved = min(costs) < state.best_cost
            state.best_cost = min(state.best_cost, min(costs))
            state.stalled = 0 if improved else state.stalled + 1
            state.iteration += 1
            state.stage_evaluations += len(rows)
            if p.stop_on_goal and spec.stage == "stage2" and any(row.goal for row in rows):
                state.stop_reason = "goal"
            elif p.stop_on_one_leg and spec.stage == "stage2" and any(row.one_leg for row in rows):
                state.stop_reason = "one-leg stand"
            self._commit(state, rows)
            if spec.stage == "stage2" and state.iteration == NO_SIGNAL_ITERATIONS and state.stop_reason is None:
                if (warning := early_warning(self.history, exp)) is not None:
                    self.progress(warning)  # what to try, now: the run may go on for long without a signal
            if self.on_iteration is not None:
                best_row = min([*rows, *([best_row] if best_row is not None else [])], key=lambda e: e.cost)
                goal = goal or any(e.goal for e in rows)
                self.on_iteration(self._stage_progress(plan, state, iterations, len(rows), started, best_row, goal))
            elif state.iteration % every == 0 or state.iteration == iterations:
                self.progress(
                    f"{plan.label}: iteration {state.iteration}/{iterations}  J = {reported:.2f}  best = {learner.best_cost:.2f}"
                )
        reason = state.stop_reason
        if self.checkpoint is not None:
            self.checkpoint.save_state(state)
        chosen = learner.best_x if p.select == "best" and np.isfinite(learner.best_cost) else learner.x
        if reason in ("goal", "one-leg stand"):  # keep what the stage stopped for: the first such evaluation
            hit = (lambda e: e.goal) if reason == "goal" else (lambda e: e.one_leg)
            stand = next(
                e for e in self.history if e.stage == spec.stage and e.iteration == state.iteration - 1 and hit(e)
            )
            chosen = np.array(stand.params)
        label = f"the selected parameters of {plan.label}"
        jobs = self._condition_jobs(
            spec,
            chosen,
            f"episode '{label}'",
            record=True,
            evaluation=len(self.history),
            stage_index=state.stage_index,
            iteration=state.iteration,
        )
        episodes = self.executor.run(jobs)
        episode = episodes[0]
        row = self._row(len(self.history), spec.stage, plan.joint, state.iteration, "selected", chosen, episodes)
        if reason != "iterations":
            self.progress(f"{plan.label}: stopped after {state.iteration} iterations ({reason})")
        initial_cost = row.cost if state.initial_cost is None else state.initial_cost  # zero iterations
        result = StageResult(
            spec.stage,
            plan.joint,
            x0,
            chosen.copy(),
            float(initial_cost),
            row.cost,
            episode,
            reason,
            state.iteration,
            conditions=row.conditions,
        )
        self.stages.append(result)
        if self.checkpoint is not None:
            self.checkpoint.save_stage(state.stage_index, result)
        self._commit(state, [row], save_state=False)

    def _stage_progress(
        self,
        plan: StagePlan,
        state: RunState,
        iterations: int,
        per_iteration: int,
        started: float,
        best: Evaluation,
        goal: bool,
    ) -> StageProgress:
        budget = iterations * per_iteration
        if self.config.protocol.max_evaluations is not None:
            budget = min(budget, self.config.protocol.max_evaluations)
        now = self._wall_time()
        return StageProgress(
            plan.label,
            state.stage_index,
            len(self.stage1_plans()) + int(self.config.protocol.stage2),
            state.iteration,
            iterations,
            state.stage_evaluations,
            budget,
            len(self.history),
            best.cost,
            best.one_leg_time_s,
            goal,
            now,
            now - started,
        )

    def _evaluate(self, plan: StagePlan, state: RunState, candidates: list[Candidate]) -> list[EpisodeResult]:
        spec = plan.spec
        done: dict[int, EpisodeResult] = {}
        if (
            state.partial
            and len(state.partial_candidates) == len(candidates)
            and all(np.array_equal(a, c.x) for a, c in zip(state.partial_candidates, candidates))
        ):
            done.update(state.partial)  # finished before the run was stopped
        state.partial, state.partial_candidates = {}, []
        first = len(self.history)
        jobs = [
            job
            for k, c in enumerate(candidates)
            for job in self._condition_jobs(
                spec,
                c.x,
                _job_label(spec, plan.joint, state.iteration, k, c.role),
                evaluation=first + k,
                stage_index=state.stage_index,
                iteration=state.iteration,
            )
        ]
        todo = [k for k in range(len(jobs)) if k not in done]
        try:
            for i, result in self.executor.imap([jobs[k] for k in todo]):
                done[todo[i]] = result
        except BaseException:
            if self.checkpoint is not None and done:
                # keep what finished: a resumed run asks for the same candidates and reuses it.
                # The saved state is the one before this iteration's ask() (the live learner has
                # drawn its perturbations already), with the finished results added.
                saved = self.checkpoint.read_state()
                saved.partial = dict(done)
                saved.partial_candidates = [c.x.copy() for c in candidates]
                self.checkpoint.save_state(saved)
            raise
        m = max(1, len(self.experiment.conditions))  # episodes per candidate
        return [[done[k * m + j] for j in range(m)] for k in range(len(candidates))]

    def _condition_jobs(
        self,
        spec: EpisodeSpec,
        x: np.ndarray,
        label: str,
        *,
        record: bool = False,
        evaluation: int | None,
        stage_index: int = 0,
        iteration: int = 0,
    ) -> list[Job]:
        """The jobs of one evaluation: one per condition (its perturbation drawn for this
        evaluation), or the one nominal job without conditions."""
        if not self.experiment.conditions:
            return [Job(spec, x, record=record, label=label)]

        exp = self.experiment
        return [
            Job(
                condition_spec(
                    spec,
                    setting,
                    draw(exp, setting, evaluation=evaluation, stage_index=stage_index, iteration=iteration),
                ),
                x,
                record=record,
                label=f"{label[:-1]}, condition {setting.name}'"
                if label.endswith("'")
                else f"{label} (condition {setting.name})",
            )
            for setting in exp.conditions
        ]

    def _row(
        self,
        evaluation: int,
        stage: str,
        joint: str,
        iteration: int,
        role: str,
        x: np.ndarray,
        results: list[EpisodeResult],
    ) -> Evaluation:
        """The history row of one evaluation: its episode's, or the aggregate over the conditions."""
        if not self.experiment.conditions:
            (r,) = results
            return Evaluation(
                evaluation,
                stage,
                joint,
                iteration,
                role,
                r.cost,
                r.fell,
                r.time_on_ground_s,
                r.one_leg_stand and not r.fell,
                tuple(x.tolist()),
                r.goal_reached,
                r.one_leg_time_s,
                diverged=r.diverged is not None,
            )

        outcomes = [outcome(s.name, r) for s, r in zip(self.experiment.conditions, results)]
        return aggregate_row(evaluation, stage, joint, iteration, role, x, outcomes, self.config.protocol.aggregate)

    def _commit(self, state: RunState, rows: list[Evaluation], *, save_state: bool = True) -> None:
        self.history.extend(rows)
        state.history_rows = len(self.history)
        state.wall_time_s = self._wall_time()
        if self.checkpoint is not None:
            state.history_bytes = self.checkpoint.append_history(rows)
            state.history_sha256 = self.checkpoint.history_sha256
            if save_state:
                self.checkpoint.save_state(state)


def _reported_cost(learner: Learner) -> float:
    """The cost of the learner's :meth:`~lccfw.learners.base.Learner.recommend` (checked to be a number)."""
    name = learner.name or type(learner).__name__
    try:
        _, cost = learner.recommend()
        cost = float(cost)
    except (TypeError, ValueError) as exc:
        raise InvalidConfig(f"learner '{name}': recommend() must return (x, cost) with a numeric cost: {exc}") from None
    if not np.isfinite(cost):
        raise InvalidConfig(f"learner '{name}': recommend() must report a finite cost (one it was told), got {cost}")
    return cost


def run_protocol(
    experiment: Experiment,
    *,
    executor: Executor | None = None,
    checkpoint: Checkpoint | None = None,
    resume: bool = False,
    progress: ProgressFn = lambda msg: None,
) -> ProtocolResult:
    """Run stage 1, stage 2 and the baseline/final comparison; return everything measured.

    See :class:`ProtocolRunner` for ``executor``, ``checkpoint`` and ``resume``.
    """
    return ProtocolRunner(experiment, executor=executor, checkpoint=checkpoint, resume=resume, progress=progress).run()
