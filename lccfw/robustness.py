"""How robust is a learned controller? Evaluate it, and W = I beside it, under perturbed conditions.

``lccfw robustness RUN_DIR`` draws ``samples`` conditions from one seed, evaluates a finished
run's learned controller (the learned PIDs with the learned coordination) and its baseline (the
learned PIDs with W = I) under each, on every chosen backend, and writes
``RUN_DIR/robustness/<name>/``: ``robustness.json``, ``samples.csv`` (one row per backend,
controller and sample), ``robustness.png`` and ``timing.json``. The run's own files are never
touched.

The perturbations of a sample (each drawn from its own stream of the sample's seed, so that adding
one perturbation leaves the draws of the others unchanged; the same conditions on every backend):

- ``mass`` FRAC: every link's mass and inertia tensor times its own factor, uniform in
  [1 - FRAC, 1 + FRAC] (a backend capability, :meth:`lccfw.robot.Robot.perturb`). The fall check's
  Pinocchio model gets the same factors (its inertias are rescaled after construction), so the
  CoM it judges is the one the engine simulates; its "CoM dropped" threshold is 60 % of the
  perturbed robot's standing CoM height.
- ``friction`` FRAC: the foot/floor Coulomb coefficient times a factor uniform in
  [1 - FRAC, 1 + FRAC] (a backend capability).
- ``joint_noise`` RAD: every joint's initial angle plus uniform noise in [-RAD, RAD], clipped to
  the joint's limits (the base stays at the standing position; held joints are then held at
  their noisy angle).
- ``delay`` STEPS: the controller's command applied STEPS control steps late (zero before the
  first one arrives): a :class:`PerturbedController` around the run's controller.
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
import math
import re
import shutil
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from lccfw.config import Config, config_document, load_config
from lccfw.controller import Controller
from lccfw.episode import EpisodeResult, run_episode
from lccfw.evaluate import check_task_joints, learned_params, load_run, require_keys
from lccfw.exceptions import InvalidConfig, LccfwError, RunDirectoryError
from lccfw.io import atomic_write_bytes, atomic_write_json, atomic_write_text
from lccfw.protocol import Evaluator, Experiment
from lccfw.record import RESULT_FILE, episode_summary, finite_or_none, library_versions
from lccfw.records import EpisodeSpec, Job
from lccfw.robot import InitialState, Push, unsupported_perturbation

__all__ = [
    "PUSH_DURATION_S",
    "PUSH_LINK",
    "RobustnessOptions",
    "Condition",
    "PerturbedSpec",
    "PerturbedController",
    "RobustnessEvaluator",
    "RobustnessRecord",
    "draw_conditions",
    "draw_condition",
    "robustness_run",
]

#: how long a push lasts [s]: a shove, about what a hand on the shoulder gives
PUSH_DURATION_S = 0.1
#: the link that is pushed
PUSH_LINK = "torso"
#: the evaluator each executor worker builds (``module:callable``, called with the Config)
FACTORY = "lccfw.robustness:robustness_evaluator_from_config"
#: the controllers evaluated, by their name in the records: the learned one and W = I
CONTROLLERS = ("learned", "identity")

_FALL_MODEL = (
    "with mass scaling the fall check's Pinocchio model gets the same per-link factors as the engine "
    "(mass and rotational inertia about the link CoM), and 'CoM dropped' is judged against the perturbed "
    "robot's standing CoM height"
)


@dataclass(frozen=True)
class RobustnessOptions:
    """What ``lccfw robustness`` draws: how many samples, from which seed, how much of each."""

    samples: int = 20
    seed: int = 0
    mass: float = 0.0  # FRAC
    friction: float = 0.0  # FRAC
    joint_noise: float = 0.0  # [rad]
    delay: int = 0  # [control steps]
    sensor_noise: float = 0.0  # [rad]
    push: float = 0.0  # [N]

    def check(self, *, n_steps: int | None = None) -> None:
        """:class:`InvalidConfig` naming the first bad value and what is valid."""
        if not isinstance(self.samples, int) or self.samples < 1:
            raise InvalidConfig(f"--samples must be an integer >= 1, got {self.samples}")
        if self.samples > 100_000:
            raise InvalidConfig(f"--samples must be at most 100000, got {self.samples}")
        if not isinstance(self.seed, int) or not 0 <= self.seed <= 2**63 - 1:
            raise InvalidConfig(f"--seed must be an integer in 0 .. 2**63 - 1, got {self.seed}")
        for option, value, upper, what in (
            ("--mass", self.mass, 1.0, "a fraction in [0, 1): every mass stays > 0"),
            ("--friction", self.friction, 1.0, "a fraction in [0, 1): friction stays > 0"),
            ("--joint-noise", self.joint_noise, math.pi, "an angle in [0, pi) rad"),
            ("--sensor-noise", self.sensor_noise, math.inf, "a standard deviation >= 0 rad"),
            ("--push", self.push, math.inf, "a force >= 0 N"),
        ):
            if not (math.isfinite(value) and 0.0 <= value < upper):
                raise InvalidConfig(f"{option} must be {what}, got {value}")
        if not isinstance(self.delay, int) or self.delay < 0:
            raise InvalidConfig(f"--delay must be a whole number of control steps >= 0, got {self.delay}")
        if n_steps is not None and self.delay > n_steps:
            raise InvalidConfig(f"--delay must be at most the episode's {n_steps} control steps, got {self.delay}")

    @property
    def used(self) -> dict[str, float]:
        """The perturbations asked for (non-zero), by option name."""
        names = {"mass": self.mass, "friction": self.friction, "joint-noise": self.joint_noise, "delay": self.delay, "sensor-noise": self.sensor_noise, "push": self.push}
        return {k: v for k, v in names.items() if v}

    def default_name(self) -> str:
        parts = [f"{k}{v:g}" for k, v in self.used.items()] or ["nominal"]
        return "-".join([*parts, f"n{self.samples}", f"seed{self.seed}"])


@dataclass(frozen=True)
class Condition:
    """The perturbation of one sample (small and picklable: it travels to the workers)."""

    sample: int
    mass_scale: tuple[tuple[str, float], ...] = ()  # (link, factor), every link when --mass
    friction_scale: float = 1.0
    joint_noise: tuple[float, ...] = ()  # per robot joint, URDF order [rad]; () = none
    delay_steps: int = 0
    sensor_noise_rad: float = 0.0
    sensor_seed: int = 0
    push: Push | None = None

    @property
    def nominal(self) -> bool:
        return self == Condition(self.sample)

    def document(self, joint_names: Sequence[str]) -> dict[str, Any]:
        push = None
        if self.push is not None:
            push = {"link": self.push.link, "force_n": list(self.push.force), "start_s": self.push.start_s, "duration_s": self.push.duration_s}
        return {
            "nominal": self.nominal,
            "mass_scale": dict(self.mass_scale),
            "friction_scale": self.friction_scale,
            "joint_noise_rad": dict(zip(joint_names, self.joint_noise)),
            "delay_steps": self.delay_steps,
            "sensor_noise_rad": self.sensor_noise_rad,
            "sensor_seed": self.sensor_seed if self.sensor_noise_rad else None,
            "push": push,
        }


def draw_conditions(options: RobustnessOptions, *, links: Sequence[str], joints: Sequence[str], duration: float) -> list[Condition]:
    """``options.samples`` conditions, sample 0 nominal; each sample's perturbations from its own
    child of ``SeedSequence(options.seed)`` (:func:`draw_condition`)."""
    seqs = np.random.SeedSequence(options.seed).spawn(options.samples)
    return [Condition(0)] + [draw_condition(options, seqs[k], sample=k, links=links, joints=joints, duration=duration) for k in range(1, options.samples)]


def draw_condition(
    options: RobustnessOptions, seq: np.random.SeedSequence, *, sample: int = 0, links: Sequence[str], joints: Sequence[str], duration: float
) -> Condition:
    """One condition drawn from ``seq``: one stream per kind (mass, friction, joint noise, push,
    sensor noise), so that the draws of one kind do not depend on which others are on.
    (``options.samples`` and ``options.seed`` are not used: ``seq`` is the sample's seed.)"""
    mass_rng, friction_rng, joint_rng, push_rng, sensor_rng = (np.random.default_rng(s) for s in seq.spawn(5))
    c = Condition(sample, delay_steps=options.delay, sensor_noise_rad=options.sensor_noise)
    if options.mass:
        factors = 1.0 + options.mass * mass_rng.uniform(-1.0, 1.0, len(links))
        c = replace(c, mass_scale=tuple(zip(links, factors.tolist())))
    if options.friction:
        c = replace(c, friction_scale=float(1.0 + options.friction * friction_rng.uniform(-1.0, 1.0)))
    if options.joint_noise:
        c = replace(c, joint_noise=tuple(joint_rng.uniform(-options.joint_noise, options.joint_noise, len(joints)).tolist()))
    if options.push:
        angle = push_rng.uniform(0.0, 2.0 * math.pi)
        start = push_rng.uniform(0.0, max(0.0, duration - PUSH_DURATION_S))
        force = (options.push * math.cos(angle), options.push * math.sin(angle), 0.0)
        c = replace(c, push=Push(PUSH_LINK, force, float(start), PUSH_DURATION_S))
    if options.sensor_noise:
        c = replace(c, sensor_seed=int(sensor_rng.integers(2**63 - 1)))
    return c


@dataclass(frozen=True)
class PerturbedSpec(EpisodeSpec):
    """An :class:`EpisodeSpec` with the condition it runs under (what a robustness job sends)."""

    condition: Condition | None = None


class PerturbedController(Controller):
    """A controller seen through imperfect sensors and a slow actuator link: the errors it gets
    carry Gaussian noise of ``noise_std`` [rad] (a fresh, seeded stream at each :meth:`reset`),
    and its commands are applied ``delay`` calls late (zeros until the first arrives). The
    wrapped controller is otherwise unchanged (parameters, views and ``observe`` are its own)."""

    def __init__(self, inner: Controller, *, delay: int = 0, noise_std: float = 0.0, seed: int = 0) -> None:
        super().__init__(inner.layers)
        self.inner = inner
        self.delay = int(delay)
        self.noise_std = float(noise_std)
        self.seed = int(seed)
        self.observes = inner.observes
        self.reset()

    def reset(self) -> None:
        self.inner.reset()
        self._rng = np.random.default_rng(self.seed)
        self._queue = [np.zeros(self.n) for _ in range(self.delay)]

    def observe(self, obs: Any) -> None:
        self.inner.observe(obs)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self.noise_std:
            # noise on the measured angle: the error theta* - (theta + n) = e - n
            x = x - self._rng.normal(0.0, self.noise_std, x.shape)
        v = self.inner(x)
        if not self.delay:
            return v
        self._queue.append(np.array(v, dtype=float))
        return self._queue.pop(0)


class RobustnessEvaluator(Evaluator):
    """An :class:`~lccfw.protocol.Evaluator` that runs a :class:`PerturbedSpec` under its condition
    (plain specs run as usual; a fixed-base spec, as stage 1's suspended joints under
    ``protocol.conditions``, runs under it without a fall check). Each episode sets its own condition and the robot and the fall
    model are nominal again after it, so jobs may run in any order on any worker."""

    def __init__(self, experiment: Experiment) -> None:
        super().__init__(experiment)
        import pinocchio as pin  # the fall checker imports it already

        self._pin = pin
        com_model = self.fall_checker.com_model
        model = com_model.model
        self._nominal_inertias = [pin.Inertia(model.inertias[j]) for j in range(model.njoints)]
        joint_of: dict[str, int] = {}
        for frame in model.frames:
            if frame.type == pin.FrameType.BODY:
                if frame.parentJoint in joint_of.values():  # two links on one joint: their inertias are merged
                    raise InvalidConfig(
                        f"robot '{experiment.description.name}' has links fixed to each other ('{frame.name}'); "
                        "--mass needs one link per joint in Pinocchio's model"
                    )
                joint_of[frame.name] = frame.parentJoint
        self._joint_of = joint_of
        self._nominal_height = (self.fall_checker.standing_com_height, self.fall_checker.min_com_height, com_model.total_mass)
        self._lower = np.array([j.lower for j in experiment.description.joints])
        self._upper = np.array([j.upper for j in experiment.description.joints])

    def _scale_fall_model(self, scale: dict[str, float]) -> None:
        pin, checker = self._pin, self.fall_checker
        com_model = checker.com_model
        model = com_model.model
        for j, inertia in enumerate(self._nominal_inertias):
            model.inertias[j] = pin.Inertia(inertia)
        if not scale:
            checker.standing_com_height, checker.min_com_height, com_model.total_mass = self._nominal_height
            return
        for link, s in scale.items():
            j = self._joint_of[link]
            nominal = self._nominal_inertias[j]
            model.inertias[j] = pin.Inertia(nominal.mass * s, nominal.lever, nominal.inertia * s)
        desc = self.experiment.description
        standing = com_model.com(desc.standing_base_position, np.array([0.0, 0.0, 0.0, 1.0]), desc.standing_q())
        checker.standing_com_height = float(standing[2])
        checker.min_com_height = checker.com_height_ratio * checker.standing_com_height
        com_model.total_mass = float(pin.computeTotalMass(model))

    def __call__(self, spec: EpisodeSpec, x: np.ndarray, *, record: bool = False) -> EpisodeResult:
        c = getattr(spec, "condition", None)
        if c is None:
            return super().__call__(spec, x, record=record)
        exp, robot = self.experiment, self.robot
        mass = dict(c.mass_scale)
        asked = {
            "mass_scale": mass or None,
            "friction_scale": c.friction_scale if c.friction_scale != 1.0 else None,
            "push": c.push,
        }
        start = self._starts[spec.fixed_base]
        if c.joint_noise:
            q = np.clip(start.q + np.asarray(c.joint_noise), self._lower, self._upper)
            start = InitialState(start.base_position.copy(), start.base_quat_xyzw.copy(), q, fixed_base=spec.fixed_base)
        controller = exp.build_controller(spec, x)
        if c.delay_steps or c.sensor_noise_rad:
            controller = PerturbedController(controller, delay=c.delay_steps, noise_std=c.sensor_noise_rad, seed=c.sensor_seed)
        perturbed = any(v is not None for v in asked.values())
        try:
            if perturbed:
                robot.perturb(**{k: v for k, v in asked.items() if v is not None})
            self._scale_fall_model(mass)
            return run_episode(
                robot, exp.task.subset(spec.joints), controller, start,
                fall_checker=None if spec.fixed_base else self.fall_checker, record=record,
            )
        finally:
            if perturbed:
                robot.perturb()
            if mass:
                self._scale_fall_model({})


def robustness_evaluator_from_config(config: Config) -> RobustnessEvaluator:
    """What each executor worker builds once (:data:`FACTORY`)."""
    return RobustnessEvaluator(Experiment(config))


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
    from lccfw.config import ExecutionConfig
    from lccfw.plugins import get_registry

    run_dir = Path(run_dir)
    source = load_run(run_dir)
    if source.get("kind") in ("evaluation", "robustness"):
        raise InvalidConfig(f"'{run_dir}' is an {source.get('kind')} record; give the run it came from ({source.get('source_run')})")
    require_keys(source, run_dir / RESULT_FILE)
    options.check()
    if name is not None and not _NAME.match(name):
        raise InvalidConfig(f"--name must be 1 to 100 letters, digits, '.', '_', '+' or '-' (not starting with one of the last four), got '{name}'")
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
            config = config.model_copy(update={"execution": ExecutionConfig(executor="serial" if workers == 1 else "process", workers=workers)})
        experiment = Experiment(config)
        for perturbation, value in (("mass", options.mass), ("friction", options.friction), ("push", options.push)):
            if value and perturbation not in experiment.backend_cls.perturbations:
                raise InvalidConfig(unsupported_perturbation(experiment.backend_cls, perturbation, _option_of(perturbation)))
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
            raise RunDirectoryError(f"cannot write the robustness results into '{out}': {exc.strerror or exc}") from None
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
    out: Path, run_dir: Path, source: dict[str, Any], options: RobustnessOptions, chosen: list[_Backend],
    conditions: list[Condition], pid: np.ndarray, w: np.ndarray, progress: Callable[[str], None],
) -> RobustnessRecord:
    from lccfw.executors import make_executor

    started = time.perf_counter()
    for b in chosen:
        exp = b.experiment
        joints = exp.task.joints
        w0 = exp.initial_layer2_params()
        jobs = []
        for c in conditions:
            for controller, params, stage in (("learned", w, "final"), ("identity", w0, "baseline")):
                spec = PerturbedSpec(stage, joints, False, tuple(pid.tolist()), True, condition=c)
                jobs.append(Job(spec, params, label=f"episode 'sample {c.sample}, {controller} controller, on {b.name}'"))
        ex = b.config.execution
        workers = ex.workers if ex.kind == "ray" else ex.local_workers
        t0 = time.perf_counter()
        with make_executor(exp, kind=ex.kind, workers=workers, address=ex.ray_address, factory=FACTORY, notify=progress) as pool:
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
    atomic_write_json(out / "timing.json", {
        "wall_time_s": wall,
        "backends": {b.name: {"wall_time_s": b.wall_time_s, "execution": b.execution} for b in chosen},
    })
    return RobustnessRecord(out, doc, wall)


#: what robustness.json keeps of each episode: these keys of result.json's episode summary
_EPISODE_KEYS = ("goal_reached", "fell", "cost", "time_on_ground_s", "one_leg_time_s", "ended_at_fall_s", "final_support_margin_m", "diverged")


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


def _document(run_dir: Path, source: dict[str, Any], options: RobustnessOptions, chosen: list[_Backend], conditions: list[Condition]) -> dict[str, Any]:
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
        "push": {"link": PUSH_LINK, "duration_s": PUSH_DURATION_S, "start": "uniform in [0, duration - duration_s]", "direction": "uniform horizontal"},
        "controllers": {"learned": "the run's learned PIDs with its learned coordination", "identity": "the run's learned PIDs with W = I"},
        "rates": "over all samples; sample 0 is the nominal condition",
        "fall_model": _FALL_MODEL,
        "backends": per_backend,
    }


def _csv(chosen: list[_Backend], conditions: list[Condition]) -> str:
    desc = chosen[0].experiment.description
    links, joints = list(desc.links), list(desc.joint_names)
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([
        "backend", "controller", "sample", "goal_reached", "fell", "diverged", "cost", "time_on_ground_s", "one_leg_time_s",
        "final_support_margin_m", "friction_scale", "delay_steps", "sensor_noise_rad", "push_start_s", "push_fx_n", "push_fy_n",
        *[f"mass_scale_{link}" for link in links], *[f"joint_noise_{j}_rad" for j in joints],
    ])
    for b in chosen:
        for name in CONTROLLERS:
            for c, r in zip(conditions, b.results[name]):
                mass = dict(c.mass_scale)
                noise = dict(zip(joints, c.joint_noise))
                push = c.push
                writer.writerow([
                    b.name, name, c.sample, int(r.goal_reached), int(r.fell), int(r.diverged is not None), repr(float(r.cost)),
                    repr(float(r.time_on_ground_s)), repr(float(r.one_leg_time_s)), repr(float(r.final_support_margin_m)),
                    repr(c.friction_scale), c.delay_steps,
                    repr(c.sensor_noise_rad), "" if push is None else repr(push.start_s), "" if push is None else repr(push.force[0]),
                    "" if push is None else repr(push.force[1]),
                    *[repr(mass.get(link, 1.0)) for link in links], *[repr(noise.get(j, 0.0)) for j in joints],
                ])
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
        [("learned", "goal_rate", ""), ("identity", "goal_rate", ""), ("learned", "fall_rate", "//"), ("identity", "fall_rate", "//")]
    ):
        values = [doc["backends"][b.name][name][metric] for b in chosen]
        ax.bar(xs + (k - 1.5) * width, values, width, color=colors[name], hatch=hatch, edgecolor="k", lw=0.5,
               label=f"{labels[name]}: {'goal' if metric == 'goal_rate' else 'fall'} rate")
    ax.set_xticks(xs, [b.name for b in chosen])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("fraction of samples")
    ax.set_title(fontsize=8, label=f"{len(doc['backends'][chosen[0].name]['results'])} samples: " + (", ".join(f"{k} {v:g}" for k, v in _used(doc).items()) or "nominal"))
    ax.legend(fontsize=7, loc="upper right")
    ax.grid(alpha=0.3, axis="y")
    ax = axes[1]
    for i, b in enumerate(chosen):
        for j, name in enumerate(CONTROLLERS):
            rows = doc["backends"][b.name]["results"]
            cost = np.array([r[name]["cost"] for r in rows])
            goal = np.array([r[name]["goal_reached"] for r in rows])
            x = np.full(len(cost), i + (j - 0.5) * 0.35) + np.linspace(-0.08, 0.08, len(cost))
            ax.scatter(x[goal], cost[goal], marker="o", color=colors[name], s=14, label=f"{labels[name]}, goal" if i == 0 else None)
            ax.scatter(x[~goal], cost[~goal], marker="x", color=colors[name], s=14, label=f"{labels[name]}, no goal" if i == 0 else None)
            ax.scatter([x[0]], [cost[0]], marker="s", facecolor="none", edgecolor="k", s=40, label="nominal (sample 0)" if i == 0 and j == 0 else None)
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
