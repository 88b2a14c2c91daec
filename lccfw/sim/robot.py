"""The Robot interface: one robot in one simulator world, as every backend implements it.

Also what an episode exchanges with it: the initial state, the observation after a step, the
samples of a compiled block of steps, perturbations (pushes), and the divergence guards.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from math import isfinite
from typing import TYPE_CHECKING, Any, ClassVar, NamedTuple, Protocol

import numpy as np
from pydantic import BaseModel, ConfigDict

from lccfw.core.exceptions import InvalidConfig, RenderError, SimulationError

if TYPE_CHECKING:
    from lccfw.sim.render import Camera, Renderer, Viewer
from lccfw.core.description import RobotDescription

__all__ = [
    "BackendOptions",
    "BlockLoop",
    "Samples",
    "ModelInfo",
    "InitialState",
    "Observation",
    "Push",
    "Robot",
    "PERTURBATIONS",
    "SELF_CONTACT_DEPTH",
]

#: ``np.clip`` without its Python wrapper: the ufunc it calls for float bounds (same results, a
#: fifth of the cost on the 3-vectors of a control step); ``np.clip`` where numpy does not expose it
clip = getattr(getattr(np, "_core", None), "umath", None)
clip = (
    getattr(clip, "clip", None) or getattr(getattr(getattr(np, "core", None), "umath", None), "clip", None) or np.clip
)
_LESS_EQUAL, _ABS, _ALL, _FLOAT64 = np.less_equal, np.abs, np.logical_and.reduce, np.dtype(np.float64)


@dataclass(frozen=True)
class InitialState:
    """Where an episode starts. Quaternions are (x, y, z, w) everywhere in lccfw's interfaces."""

    base_position: np.ndarray  # [m]
    base_quat_xyzw: np.ndarray
    q: np.ndarray  # all joint angles, URDF joint order [rad]
    fixed_base: bool = False  # True: the base is welded to the world (no risk of falling)


class Observation(NamedTuple):
    """What the robot's sensors and the simulator's ground truth report after a step."""

    time: float  # [s] since reset
    q: np.ndarray  # joint angles, URDF joint order [rad]
    dq: np.ndarray  # joint velocities [rad/s]
    base_position: np.ndarray  # base link frame origin in world [m]
    base_quat_xyzw: np.ndarray  # base link frame orientation, (x, y, z, w)
    contacts: frozenset[str]  # names of links touching the floor


#: a joint moving faster than this many times its URDF velocity limit is an engine blow-up
DIVERGENCE_SPEED_FACTOR = 20.0
#: ... and faster than this [rad/s] for a joint without a velocity limit
DIVERGENCE_MAX_SPEED = 200.0
#: the base must stay within this horizontal distance of the origin and height range [m]
DIVERGENCE_BOX_XY = 100.0
DIVERGENCE_BOX_Z = (-1.0, 100.0)
#: a centre of mass this far below the floor [m] means the robot went through it
DIVERGENCE_COM_BELOW_FLOOR = 0.05


def unsupported_perturbation(backend: type[Robot], name: str, option: str | None = None) -> str:
    """The message for a backend that cannot apply perturbation ``name`` (one of
    :data:`PERTURBATIONS`), naming the command-line option ``option`` (default ``--NAME``)."""
    supported = ", ".join(sorted(backend.perturbations)) or "none"
    return (
        f"backend '{backend.backend_name}' does not support {option or '--' + name} (its perturbations: {supported}; "
        f"a backend supports one by listing it in Robot.perturbations and implementing Robot.perturb)"
    )


def check_state(obs: Observation, max_speed: np.ndarray) -> None:
    """Raise :class:`SimulationError` for a state no physics produces: non-finite numbers, a joint
    far faster than its limit (``max_speed`` [rad/s], from :func:`divergence_speeds`), or the base
    leaving a bounding box around the world's origin. Engines can blow up without an error
    (MuJoCo with a large time step, PyBullet with a negative mass): this catches it.

    It runs at every control step, so a state that passes is recognised with a few cheap tests
    first (each one fails on NaN, so a non-finite state always reaches the full check below, which
    alone decides and words the error)."""
    try:
        x, y, z = obs.base_position.tolist()
        ok = (
            isfinite(sum(obs.q.tolist()) + sum(obs.dq.tolist()))  # a NaN or an infinity makes it non-finite
            and _ALL(_LESS_EQUAL(_ABS(obs.dq), max_speed))
            and abs(x) <= DIVERGENCE_BOX_XY
            and abs(y) <= DIVERGENCE_BOX_XY
            and DIVERGENCE_BOX_Z[0] <= z <= DIVERGENCE_BOX_Z[1]  # False for NaN
        )
    except (AttributeError, TypeError, ValueError):  # not float arrays of the usual shapes
        ok = False
    if not ok:
        _check_state(obs, max_speed)


def _check_state(obs: Observation, max_speed: np.ndarray) -> None:
    """:func:`check_state` without its fast test (the reference it is tested against)."""
    if not (np.all(np.isfinite(obs.q)) and np.all(np.isfinite(obs.dq)) and np.all(np.isfinite(obs.base_position))):
        raise SimulationError(f"the state became non-finite at t={obs.time:.3f} s")
    fast = np.abs(obs.dq) > max_speed
    if fast.any():
        i = int(np.argmax(np.abs(obs.dq) - max_speed))
        raise SimulationError(
            f"a joint moved at {abs(obs.dq[i]):.3g} rad/s at t={obs.time:.3f} s, far beyond its limit "
            f"(blow-up threshold {max_speed[i]:.3g} rad/s)"
        )
    x, y, z = (float(v) for v in obs.base_position)
    if max(abs(x), abs(y)) > DIVERGENCE_BOX_XY or not DIVERGENCE_BOX_Z[0] <= z <= DIVERGENCE_BOX_Z[1]:
        raise SimulationError(
            f"the base left the world's bounding box at t={obs.time:.3f} s (position [{x:.3g}, {y:.3g}, {z:.3g}] m; "
            f"|x|, |y| <= {DIVERGENCE_BOX_XY:g} m, {DIVERGENCE_BOX_Z[0]:g} <= z <= {DIVERGENCE_BOX_Z[1]:g} m)"
        )


def divergence_speeds(description: RobotDescription) -> np.ndarray:
    """Per joint, the speed [rad/s] beyond which :func:`check_state` calls a state a blow-up."""
    limits = np.array([j.velocity for j in description.joints], dtype=float)
    return np.where(limits > 0, DIVERGENCE_SPEED_FACTOR * limits, DIVERGENCE_MAX_SPEED)


class ModelInfo(NamedTuple):
    """What an engine made of the robot description (for parity checks), in one state."""

    joint_names: tuple[str, ...]
    joint_lower: np.ndarray  # [rad]
    joint_upper: np.ndarray  # [rad]
    joint_effort: np.ndarray  # torque limit the engine applies to the motors [N m]
    joint_axes_world: np.ndarray  # (n, 3) unit joint axes in the world frame
    link_names: tuple[str, ...]
    link_masses: np.ndarray  # [kg]
    link_coms_world: np.ndarray  # (m, 3) [m]

    @property
    def total_mass(self) -> float:
        return float(self.link_masses.sum())

    @property
    def com(self) -> np.ndarray:
        return self.link_masses @ self.link_coms_world / self.link_masses.sum()


@dataclass(frozen=True)
class Push:
    """A constant world-frame force on one link's centre of mass during a time window of an
    episode: applied in every physics step that starts at ``start_s <= t < start_s + duration_s``
    (``t`` since the reset)."""

    link: str
    force: tuple[float, float, float]  # world frame [N]
    start_s: float  # [s]
    duration_s: float  # [s]

    def physics_steps(self, physics_dt: float) -> range:
        """The physics steps (counted from the reset, the first is 0) the push acts in: those
        that start inside the window (a whole number of steps, the same rule in every backend)."""
        first = int(np.ceil(self.start_s / physics_dt - 1e-9))
        return range(first, first + int(round(self.duration_s / physics_dt)))


#: two links whose collision shapes interpenetrate deeper than this [m] are in contact
#: (:meth:`Robot.self_contacts`); shallower is the rounding of shapes that merely touch
SELF_CONTACT_DEPTH = 1e-4

#: the perturbations a backend may support (:attr:`Robot.perturbations`, :meth:`Robot.perturb`)
PERTURBATIONS = ("mass", "friction", "push")


class BlockLoop(Protocol):
    """A backend's control loop for one episode (:meth:`Robot.block_loop`), after its reset."""

    def run(self, t0: int, t1: int) -> int:
        """Simulate control steps ``t0 .. t1-1`` (their commands, then samples ``t0+1 .. t1``).
        Returns -1, or the step at which the plain loop would raise an error (a diverged engine, a
        state or command that fails a check): the episode then runs again in the plain loop,
        which words the error."""

    def samples(self, a: int, b: int) -> Samples:
        """Samples ``a .. b-1`` (sample 0 is the reset's; at most the last one simulated), row by
        row what ``observe()`` reports for each."""

    # optional (not declared here, so that a loop without it is seen to lack it): a loop with
    # ``set_targets(targets)``, the position targets [rad] of the steps it simulates from then on
    # in place of those it was made with, runs episodes with a set-point ramp
    # (Task.setpoint_ramp_s); run_episode leaves those to the plain loop on the others.

    # a command loop (Robot.command_loop), which its caller reads one sample at a time, also has:

    def contacts(self, t: int) -> frozenset[str]:
        """Sample ``t``'s contact set (``Observation.contacts``)."""

    def sample(self, t: int) -> tuple[Observation, float | None]:
        """Sample ``t`` as ``observe()`` reports it, with its entry of :attr:`Samples.quat_norms`
        (None where the loop has none): :meth:`samples` of one sample, at a step's cost."""


class Samples(NamedTuple):
    """Consecutive samples of an episode (:meth:`BlockLoop.samples`): row i of each array, with
    ``time[i]`` and ``contacts[i]``, is what :meth:`Robot.observe` reports for that sample."""

    time: list[float]  # [s] since reset
    q: np.ndarray  # (k, n_joints) [rad]
    dq: np.ndarray  # (k, n_joints) [rad/s]
    base_position: np.ndarray  # (k, 3) [m]
    base_quat_xyzw: np.ndarray  # (k, 4)
    contacts: list[frozenset[str]]
    #: the base quaternions' norms as :meth:`lccfw.sim.kinematics.CenterOfMassModel.configuration` computes
    #: them (``sqrt(quat.dot(quat))``), where the loop has them; None: the fall check computes them
    quat_norms: np.ndarray | None = None


class BackendOptions(BaseModel):
    """Engine settings of a backend, from the ``[backend]`` table of the config (``name`` excluded)."""

    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


class Robot(ABC):
    """One robot in one simulator world.

    Call order::

        robot = Backend(description, physics_dt=..., control_dt=...)
        robot.reset(initial_state, velocity_joints=[...])
        (robot.apply(v) -> robot.step() -> robot.observe())*
        robot.close()

    ``reset`` puts the world exactly into ``initial_state`` (bit-identical episodes for identical
    inputs). Joints named in ``velocity_joints`` are driven by velocity motors whose torque is
    limited to the URDF effort limit [N m]; every other joint is held at its reset angle by a
    position servo with the same torque limit. ``apply(v)`` sets the velocity targets [rad/s] of
    ``velocity_joints`` (in that order), clipped to the URDF velocity limit; ``step()`` advances
    one control period ``control_dt`` [s] made of ``control_dt / physics_dt`` physics steps.

    Perturbations (optional capability, for ``lccfw robustness``): a backend that lists them in
    :attr:`perturbations` implements :meth:`perturb`, whose conditions hold for every episode
    from the next ``reset`` on, until the next ``perturb`` call; ``perturb()`` without arguments
    restores the nominal robot exactly (an episode after it is bit-identical to one of a fresh
    robot)::

        robot.perturb(mass_scale={...}, friction_scale=0.9, push=Push(...))
        robot.reset(...); (apply -> step -> observe)*      # perturbed episodes
        robot.perturb()                                    # nominal again
    """

    #: the name the backend is registered under (set by subclasses, for records and errors)
    backend_name: ClassVar[str] = ""
    Options: ClassVar[type[BackendOptions]] = BackendOptions
    #: the perturbations :meth:`perturb` supports (a subset of :data:`PERTURBATIONS`)
    perturbations: ClassVar[frozenset[str]] = frozenset()

    def __init__(
        self,
        description: RobotDescription,
        *,
        physics_dt: float,
        control_dt: float,
        options: BackendOptions | None = None,
    ) -> None:
        substeps = control_dt / physics_dt
        if physics_dt <= 0 or control_dt <= 0 or abs(substeps - round(substeps)) > 1e-9:
            raise InvalidConfig(
                f"control_dt ({control_dt} s) must be a positive whole multiple of physics_dt ({physics_dt} s)"
            )
        self.description = description
        self.options = options if options is not None else self.Options()
        self.physics_dt = float(physics_dt)
        self.control_dt = float(control_dt)
        self.substeps = int(round(substeps))
        self.joint_names = description.joint_names
        self.velocity_limits = np.array([j.velocity for j in description.joints])
        self.effort_limits = np.array([j.effort for j in description.joints])

    def checked_command(self, v: np.ndarray, velocity_limits: np.ndarray) -> np.ndarray:
        """``v`` validated against the velocity joints of the last reset and clipped to their URDF
        velocity limits [rad/s]: the part of :meth:`apply` every backend shares."""
        if (
            type(v) is np.ndarray
            and v.dtype == _FLOAT64
            and v.shape == velocity_limits.shape
            and isfinite(sum(v.tolist()))
        ):
            # the usual command (a float vector of the right size, finite: a NaN or an infinity
            # makes the sum non-finite), checked without the general path's conversions
            return clip(v, -velocity_limits, velocity_limits)
        v = np.asarray(v, dtype=float)
        if v.shape != velocity_limits.shape:
            raise SimulationError(f"apply() needs {velocity_limits.size} velocities, got shape {v.shape}")
        if not np.all(np.isfinite(v)):
            raise SimulationError(f"non-finite velocity command {v.tolist()}")
        return clip(v, -velocity_limits, velocity_limits)

    def joint_indices(self, names: Sequence[str]) -> np.ndarray:
        """Positions of ``names`` in :attr:`joint_names` (clear error for an unknown name)."""
        return np.array([self.joint_names.index(self.description.joint(n).name) for n in names], dtype=int)

    @abstractmethod
    def reset(self, state: InitialState, *, velocity_joints: Sequence[str]) -> Observation:
        """Put the world exactly into ``state``; return the first observation."""

    @abstractmethod
    def apply(self, v: np.ndarray) -> None:
        """Set the velocity targets [rad/s] of the velocity-controlled joints."""

    @abstractmethod
    def step(self) -> None:
        """Advance one control period."""

    @abstractmethod
    def observe(self) -> Observation:
        """The current state."""

    @abstractmethod
    def close(self) -> None:
        """Release the simulator."""

    def block_loop(self, controller: Any, targets: np.ndarray, n_steps: int, command: np.ndarray) -> BlockLoop | None:
        """Optional capability: a loop that runs the episode just reset with ``controller`` (on the
        position errors to ``targets``) a block of control steps at a time, outside Python, with
        the same results bit for bit as ``apply -> step -> observe`` with the controller's commands
        in between; or None (the default) where the backend has none for this controller or
        episode. It writes the command of each simulated step into the rows of ``command`` (the
        episode's ``(n_steps + 1, n)`` array). :func:`lccfw.task.episode.run_episode` uses it when
        given one; see :class:`BlockLoop`."""
        return None

    def command_loop(
        self,
        n_steps: int,
        command: np.ndarray,
        *,
        configuration: tuple[np.ndarray, np.ndarray] | None = None,
        rows: np.ndarray | None = None,
    ) -> BlockLoop | None:
        """Optional capability: a loop for the episode just reset whose commands come from the
        caller: ``run(t, t + 1)`` applies row ``t`` of ``command`` (``(n_steps + 1, n)``, written
        before the call; finite, of the velocity joints of the reset) and steps, with the same
        results bit for bit as ``apply(command[t]) -> step -> observe`` and
        :func:`check_state`; or None (the default). The Gymnasium environment (:mod:`lccfw.gym`)
        steps through it where a backend offers it; see :class:`BlockLoop`.

        Where the caller asks, the loop also writes, for a floating base: ``configuration =
        (cfg, index)``, the last sample's Pinocchio configuration into ``cfg`` exactly as
        :meth:`lccfw.sim.kinematics.CenterOfMassModel.configuration` builds it (``index``: the slot of each
        joint, in :attr:`joint_names` order); ``rows``, each sample's ``[q, dq, base_position,
        base_quat_xyzw]`` into the first ``2 n + 7`` columns of its row."""
        return None

    def perturb(
        self,
        *,
        mass_scale: Mapping[str, float] | None = None,
        friction_scale: float | None = None,
        push: Push | None = None,
    ) -> None:
        """Perturb the robot for the episodes of the following resets (until the next call):

        - ``mass_scale``: link name -> factor on that link's mass and its whole inertia tensor
          (links not named keep theirs);
        - ``friction_scale``: factor on the Coulomb friction coefficient of the foot/floor
          contacts;
        - ``push``: a :class:`Push` applied inside :meth:`step` during its time window.

        ``None`` is nominal. Backends override this and list what they support in
        :attr:`perturbations`; this default refuses any perturbation."""
        self.check_perturbations(mass_scale=mass_scale, friction_scale=friction_scale, push=push)

    def checked_perturbation(
        self, mass_scale: Mapping[str, float] | None, friction_scale: float | None, push: Push | None
    ) -> tuple[dict[str, float], float | None]:
        """The arguments of :meth:`perturb` checked against this robot (:class:`SimulationError`
        for a link it lacks or a factor that is not finite and > 0), as the mass factors that
        differ from 1 and the friction factor (``None`` when nominal). For backends' ``perturb``."""
        links = set(self.description.links)
        for link, scale in (mass_scale or {}).items():
            if link not in links:
                raise SimulationError(
                    f"mass_scale names '{link}', which is not a link of robot '{self.description.name}'"
                )
            if not (isfinite(scale) and scale > 0):
                raise SimulationError(f"mass_scale of link '{link}' must be finite and > 0, got {scale}")
        if friction_scale is not None and not (isfinite(friction_scale) and friction_scale > 0):
            raise SimulationError(f"friction_scale must be finite and > 0, got {friction_scale}")
        if push is not None and push.link not in links:
            raise SimulationError(
                f"the push names '{push.link}', which is not a link of robot '{self.description.name}'"
            )
        masses = {k: float(v) for k, v in (mass_scale or {}).items() if v != 1.0}
        return masses, None if friction_scale in (None, 1.0) else float(friction_scale)

    def check_perturbations(self, **given: object) -> None:
        """:class:`InvalidConfig` for a perturbation in ``given`` (name -> value, None = not
        asked for) that this backend does not support."""
        cls = type(self)
        for name, value in given.items():
            short = name.removesuffix("_scale")
            if value is not None and short not in cls.perturbations:
                raise InvalidConfig(unsupported_perturbation(cls, short))

    def model_info(self) -> ModelInfo:
        """The engine's own view of the model in the current state (after :meth:`reset`)."""
        raise NotImplementedError(f"backend '{self.backend_name}' does not report its model (parity checks need it)")

    def self_contacts(
        self, base_position: np.ndarray, base_quat_xyzw: np.ndarray, q: np.ndarray
    ) -> list[tuple[str, str, float]]:
        """Optional capability: the pairs of links whose collision shapes this engine collides
        (after its own filters: parent and child, robot.toml's ``[contact] exclude``, its
        collision groups) and that interpenetrate deeper than :data:`SELF_CONTACT_DEPTH` with the
        base at ``base_position`` [m], ``base_quat_xyzw`` and the joints at ``q`` (every joint, URDF
        order) [rad]: ``(link_a, link_b, depth)`` with the URDF's link names, ``link_a < link_b``,
        and the deepest penetration of the pair [m]; contacts with the floor are not included.
        The engine's state may be that pose afterwards: call :meth:`reset` before stepping again.
        ``lccfw robots check`` and the import's draft call it (:mod:`lccfw.analysis.collisions`);
        a backend without it is reported as not checked."""
        raise NotImplementedError(f"backend '{self.backend_name}' does not report its self-contacts")

    @classmethod
    def versions(cls) -> dict[str, str]:
        """Versions of the simulator libraries this backend uses (for run records)."""
        return {}

    @classmethod
    def renderer(cls, description: RobotDescription, *, width: int, height: int) -> Renderer:
        """A headless :class:`lccfw.sim.render.Renderer` drawing ``description`` with this engine
        (optional capability; :class:`RenderError` if the engine or its graphics stack cannot)."""
        raise RenderError(f"backend '{cls.backend_name}' cannot render images")

    @classmethod
    def viewer(cls, description: RobotDescription, *, camera: Camera) -> Viewer:
        """A :class:`lccfw.sim.render.Viewer` window of this engine (optional capability;
        :class:`RenderError` when there is no display or the backend has no GUI)."""
        raise RenderError(f"backend '{cls.backend_name}' has no interactive viewer")

    def __enter__(self) -> Robot:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
