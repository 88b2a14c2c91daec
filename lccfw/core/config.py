"""The config's models: every section and key with its default, unit and valid range (pydantic;
unknown keys are errors). Reading one (precedence: command-line options > ``--set key=value`` >
config file > defaults), validating it with dotted error paths and writing it back as a run's
``config.toml`` are :mod:`lccfw.core.config_load`.
"""

from __future__ import annotations

import math
import os
import re
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

__all__ = ["Config"]


#: the largest integer TOML (and so config.toml) can hold
TOML_INT_MAX = 2**63 - 1
#: bounds on the size of one episode and of one run (far beyond any real use; they catch typos
#: such as task.duration=1e9, which would allocate hundreds of GiB)
MAX_DURATION_S = 3600.0
MAX_CONTROL_STEPS = 1_000_000
MAX_ITERATIONS = 1_000_000


class _Section(BaseModel):
    model_config = ConfigDict(extra="forbid", validate_assignment=True, allow_inf_nan=False)


class TaskConfig(_Section):
    """The one-leg equilibrium task (paper, section 4.2)."""

    joints: list[str] = Field(["back_roll", "left_hip_pitch", "left_knee_pitch"], min_length=1)
    setpoints: list[float] = Field([0.4, 1.5, 1.5], min_length=1, description="[rad]")
    duration: float = Field(12.0, gt=0, le=MAX_DURATION_S, description="episode length [s]")
    control_dt: float = Field(0.032, gt=0, le=1.0, description="control period [s]")
    physics_dt: float = Field(0.004, ge=1e-5, le=1.0, description="physics step [s]")
    error_weight: float = Field(1.0, ge=0)
    velocity_weight: float = Field(1.0, ge=0)
    fall_penalty_per_s: float = Field(100.0, ge=0, description="cost per second on the ground")
    lifted_foot: str = "left_foot"
    goal_tolerance_rad: float = Field(
        0.1,
        gt=0,
        description="the goal: every task joint within this of its set point at the end [rad] (and on the stance foot alone, CoM over it, never fell)",
    )
    end_on_fall: bool = Field(
        True,
        description="stop simulating an episode once it has fallen and charge its remaining samples as time on the ground at the pose of the fall",
    )
    hold_s: float = Field(
        10.0,
        ge=0,
        le=MAX_DURATION_S,
        description="the held goal: a goal at T counts only if the same controller, simulated this long past T (whole control steps, at least this), keeps it "
        "(on the stance foot alone, task joints within the tolerance, CoM at least goal_margin_m inside the stance sole) [s]; "
        "0: judged at T alone. Not part of the cost",
    )
    goal_margin_m: float = Field(
        0.001,
        ge=0,
        le=1.0,
        description="the held goal: the CoM projection at least this far inside the stance sole from T to the end of the hold [m] "
        "(a third of the goal posture's own static margin on humanoid25, 2.95 mm)",
    )
    rest_joint_speed_rad_s: float = Field(
        0.05, gt=0, le=1e3, description="the held goal: at rest at T, every task joint at most this fast [rad/s]"
    )
    rest_com_speed_m_s: float = Field(
        0.005, gt=0, le=1e3, description="the held goal: at rest at T, the CoM's horizontal speed at most this [m/s]"
    )
    setpoint_ramp_s: float = Field(
        0.0,
        ge=0,
        le=MAX_DURATION_S,
        description="the controllers' reference moves linearly from the standing angles to the set points over this "
        f"long [s], in [0, {MAX_DURATION_S:g}]; 0: the paper's step. The cost and the goal use the set points",
    )

    @field_validator("setpoint_ramp_s", mode="before")
    @classmethod
    def _ramp(cls, value: Any) -> Any:
        number = value if isinstance(value, (int, float)) and not isinstance(value, bool) else None
        if number is None or not (math.isfinite(number) and 0 <= number <= MAX_DURATION_S):
            raise ValueError(
                f"task.setpoint_ramp_s must be a time in [0, {MAX_DURATION_S:g}] s (0: the paper's step), got {value!r}"
            )
        return value

    @model_validator(mode="after")
    def _consistent(self) -> TaskConfig:
        if len(self.joints) != len(self.setpoints):
            raise ValueError(f"task.joints has {len(self.joints)} entries but task.setpoints has {len(self.setpoints)}")
        ratio = self.control_dt / self.physics_dt
        if abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"task.control_dt ({self.control_dt} s) must be a whole multiple of task.physics_dt ({self.physics_dt} s)"
            )
        if self.duration < self.control_dt:
            raise ValueError(
                f"task.duration ({self.duration} s) must be at least one control period ({self.control_dt} s)"
            )
        if self.duration / self.control_dt > MAX_CONTROL_STEPS:
            raise ValueError(
                f"task.duration ({self.duration} s) is more than {MAX_CONTROL_STEPS} control periods of {self.control_dt} s; "
                "shorten it or lengthen task.control_dt"
            )
        if (self.duration + self.hold_s) / self.control_dt > MAX_CONTROL_STEPS:
            raise ValueError(
                f"task.duration + task.hold_s ({self.duration} + {self.hold_s} s) is more than {MAX_CONTROL_STEPS} control "
                f"periods of {self.control_dt} s; shorten them or lengthen task.control_dt"
            )
        return self


class FallConfig(_Section):
    com_height_ratio: float = Field(
        0.6, gt=0, lt=1, description="on the ground below this fraction of the standing CoM height"
    )
    max_unsupported_s: float = Field(
        0.5, gt=0, description="fell when the CoM is outside the support polygon this long [s]"
    )


class ControllerConfig(_Section):
    layer1: str = "pid"
    layer2: str = "linear"
    layer1_options: dict[str, Any] = {}
    layer2_options: dict[str, Any] = {}


class PluginSection(BaseModel):
    """``name`` selects the plugin; every other key is validated by that plugin's options model."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)
    name: str


class BackendSection(PluginSection):
    name: str = "pybullet"


class LearnerSection(PluginSection):
    name: str = "wp"


#: the name a condition may not take: history.csv's rows of the learner's aggregate cost
AGGREGATE_ROW = "aggregate"
#: the name of the one condition of a run without ``protocol.conditions`` (history.csv's ``condition``)
NOMINAL_CONDITION = "nominal"
#: the perturbation keys of a condition: (key, the limit it stays below, what the value is), as
#: ``lccfw robustness`` validates its options of the same names
CONDITION_PERTURBATIONS = (
    ("mass", 1.0, "a fraction in [0, 1): every mass stays > 0"),
    ("friction", 1.0, "a fraction in [0, 1): friction stays > 0"),
    ("joint_noise", math.pi, "an angle in [0, pi) rad"),
    ("delay", math.inf, "a whole number of control steps >= 0"),
    ("sensor_noise", math.inf, "a standard deviation >= 0 rad"),
    ("push", math.inf, "a force >= 0 N"),
)
_CONDITION_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._+-]{0,63}$")


class ConditionConfig(_Section):
    """One condition the candidates are evaluated under (``[[protocol.conditions]]``): an engine
    and the perturbations of ``lccfw robustness`` (:mod:`lccfw.analysis.robustness`), drawn afresh for
    every evaluation (``per_evaluation``), once per learner iteration and shared by its candidates
    (``per_iteration``), or once for the whole run (``fixed``)."""

    name: str
    backend: str | None = Field(None, description="a registered backend; default: the run's backend.name")
    options: dict[str, Any] | None = Field(
        None,
        description="the backend's options for this condition; default: the run's [backend] options on the run's backend, "
        "the engine's defaults on another one",
    )
    draw: Literal["per_evaluation", "per_iteration", "fixed"] = "per_evaluation"
    mass: float = Field(
        0.0, description="FRAC: every link's mass and inertia times a factor uniform in [1 - FRAC, 1 + FRAC]"
    )
    friction: float = Field(
        0.0, description="FRAC: the foot/floor friction times a factor uniform in [1 - FRAC, 1 + FRAC]"
    )
    joint_noise: float = Field(0.0, description="every joint's initial angle plus uniform noise in [-RAD, RAD] [rad]")
    delay: int = Field(0, description="commands applied this many control steps late")
    sensor_noise: float = Field(
        0.0, description="Gaussian noise of this standard deviation on the measured task joint angles [rad]"
    )
    push: float = Field(0.0, description="a horizontal push of this force on the torso, 0.1 s at a random time [N]")

    @property
    def perturbed(self) -> bool:
        return any(getattr(self, key) for key, _, _ in CONDITION_PERTURBATIONS)


#: default learner iterations per stage-1 joint (the paper's stage 1: each PID alone)
STAGE1_ITERATIONS = 40
#: default stage-2 budget in learner iterations (2000 evaluations with wp); with stop_on_goal stage 2
#: usually stops much earlier, at the first evaluation that reaches the goal
STAGE2_ITERATIONS = 1000


class ProtocolConfig(_Section):
    """The paper's two-stage learning protocol (section 4.3)."""

    iterations: int | None = Field(
        None,
        ge=0,
        le=MAX_ITERATIONS,
        description="learner iterations of every learning stage (per joint in stage 1); unset: 40 per "
        "stage-1 joint, and stage 2 until the goal (stop_on_goal) or 1000 iterations",
    )
    stage1_iterations: int | None = Field(
        None, ge=0, le=MAX_ITERATIONS, description="stage-1 iterations per joint (default: iterations, else 40)"
    )
    stage2_iterations: int | None = Field(
        None, ge=0, le=MAX_ITERATIONS, description="stage-2 iterations (default: iterations, else 1000)"
    )
    stage1: bool = True
    stage2: bool = True
    suspended_joints: list[str] = Field(
        ["left_hip_pitch", "left_knee_pitch"],
        description="joints whose stage-1 PID learns with the base held in the air (no risk of falling)",
    )
    suspension_height: float = Field(0.1, ge=0, le=10, description="how far above standing the base is held [m]")
    select: Literal["best", "last"] = Field("best", description="keep the best evaluated or the last parameters")
    # stopping criteria, checked at every iteration of every learning stage (iterations always apply)
    max_evaluations: int | None = Field(
        None,
        ge=1,
        le=TOML_INT_MAX,
        description="a learning stage stops before an iteration that would take it past this many evaluations",
    )
    stage1_target_cost: float | None = Field(
        None, description="a stage-1 joint stops once an evaluation costs at most this"
    )
    stage2_target_cost: float | None = Field(None, description="stage 2 stops once an evaluation costs at most this")
    patience: int | None = Field(
        None, ge=1, le=TOML_INT_MAX, description="a stage stops after this many iterations without a new best cost"
    )
    stop_on_one_leg: bool = Field(
        False,
        description="stage 2 stops after the first iteration with a one-leg stand that did not fall, and keeps it",
    )
    stop_on_goal: bool = Field(
        True,
        description="stage 2 stops after the first iteration with an evaluation that reaches the goal, and keeps it",
    )
    conditions: list[ConditionConfig] | None = Field(
        None,
        description="evaluate every candidate under each of these conditions (default: the paper's single nominal condition)",
    )
    aggregate: Literal["mean", "max"] = Field(
        "mean", description="a candidate's cost under several conditions: the mean or the max of theirs"
    )

    @model_validator(mode="after")
    def _conditions(self) -> ProtocolConfig:
        if self.conditions is None:
            if self.aggregate != "mean":
                raise ValueError(
                    f"protocol.aggregate is '{self.aggregate}', but there are no protocol.conditions to aggregate over; "
                    "add [[protocol.conditions]] tables, or leave protocol.aggregate out"
                )
            return self
        if not self.conditions:
            raise ValueError(
                "protocol.conditions is an empty list; give at least one [[protocol.conditions]] table, "
                "or leave the key out for the single nominal condition"
            )
        seen: dict[str, int] = {}
        for k, c in enumerate(self.conditions):
            where = f"protocol.conditions[{k}]"
            if not _CONDITION_NAME.match(c.name):
                raise ValueError(
                    f"{where}.name must be 1 to 64 letters, digits, '.', '_', '+' or '-' (not starting with one of the last four), got {c.name!r}"
                )
            if c.name == AGGREGATE_ROW:
                raise ValueError(
                    f"{where}.name cannot be '{AGGREGATE_ROW}': history.csv names the rows of the aggregate cost so"
                )
            if c.name in seen:
                raise ValueError(
                    f"{where}.name '{c.name}' is the name of protocol.conditions[{seen[c.name]}] already; each condition needs its own name"
                )
            seen[c.name] = k
            for key, upper, what in CONDITION_PERTURBATIONS:
                value = getattr(c, key)
                if not (math.isfinite(value) and 0 <= value < upper):
                    raise ValueError(f"{where}.{key} ('{c.name}') must be {what}, got {value}")
        return self

    def stage_iterations(self, stage: str) -> int:
        """Learner iterations of ``stage`` ("stage1": per joint, or "stage2"): its own count, else
        ``iterations``, else the defaults (:data:`STAGE1_ITERATIONS`, :data:`STAGE2_ITERATIONS`)."""
        own = self.stage1_iterations if stage == "stage1" else self.stage2_iterations
        if own is not None:
            return own
        if self.iterations is not None:
            return self.iterations
        return STAGE1_ITERATIONS if stage == "stage1" else STAGE2_ITERATIONS


#: the default number of local workers is the number of cores, at most this
MAX_DEFAULT_WORKERS = 8


class ExecutionConfig(_Section):
    """How episodes are evaluated. Results do not depend on it: it is not part of the config hash."""

    executor: Literal["serial", "process", "ray"] | None = Field(
        None, description="default: process if workers > 1, else serial"
    )
    workers: int | None = Field(
        None,
        ge=1,
        le=4096,
        description="worker processes or Ray actors (default: this machine's cores, at most 8; ray: every CPU of the cluster)",
    )
    ray_address: str | None = Field(
        None, description="an existing Ray cluster ('auto', 'ray://host:10001'); default: start a local one"
    )

    @model_validator(mode="after")
    def _consistent(self) -> ExecutionConfig:
        if self.executor == "serial" and self.workers not in (None, 1):
            raise ValueError(
                f"the serial executor runs 1 worker, but workers is {self.workers}; use the process or ray executor"
            )
        if self.ray_address is not None and self.executor not in (None, "ray"):
            raise ValueError(f"a Ray address ('{self.ray_address}') needs the ray executor, not '{self.executor}'")
        return self

    @property
    def kind(self) -> str:
        if self.executor is not None:
            return self.executor
        if self.ray_address is not None:
            return "ray"
        return "process" if self.local_workers > 1 else "serial"

    @property
    def local_workers(self) -> int:
        """Workers on this machine: ``workers``, else (serial excepted) the cores this process may
        use, at most :data:`MAX_DEFAULT_WORKERS` (a wp iteration has 2 candidates; a larger default
        only starts idle processes)."""
        if self.workers is not None:
            return self.workers
        if self.executor == "serial":
            return 1
        return max(
            1,
            min(
                MAX_DEFAULT_WORKERS,
                len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1),
            ),
        )


class Config(_Section):
    seed: int = Field(0, ge=0, le=TOML_INT_MAX)
    robot: str = "humanoid25"
    backend: BackendSection = BackendSection()
    learner: LearnerSection = LearnerSection()
    controller: ControllerConfig = ControllerConfig()
    task: TaskConfig = TaskConfig()
    fall: FallConfig = FallConfig()
    protocol: ProtocolConfig = ProtocolConfig()
    execution: ExecutionConfig = ExecutionConfig()
