"""The one-leg equilibrium task as a Gymnasium environment, on any lccfw backend."""

from __future__ import annotations

from collections.abc import Sequence
from math import isfinite
from pathlib import Path
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from lccfw.analysis.run_dir import hold_summary
from lccfw.core.config_load import load_config
from lccfw.core.exceptions import InvalidConfig, LccfwError, ShapeError, SimulationError
from lccfw.learning.experiment import Experiment
from lccfw.sim.render import Camera, Overlay, Pose, draw_overlay
from lccfw.sim.robot import DIVERGENCE_COM_BELOW_FLOOR, InitialState, Observation, check_state, divergence_speeds
from lccfw.task.episode import below_floor_message
from lccfw.task.goal import HoldCheck, at_rest, goal_reached

__all__ = ["OneLegEquilibriumEnv"]

#: how far past its URDF limit a joint angle may be reported [rad]: the engines enforce limits
#: with soft constraints (measured: at most 3.2 mrad past a limit while the robot falls, MuJoCo)
JOINT_LIMIT_SLACK = 0.1
#: rounding slack of the reported unit quaternion
QUAT_SLACK = 1e-6


def _has_display() -> bool:
    """Can a window open here? (Linux needs $DISPLAY or $WAYLAND_DISPLAY.)"""
    import os
    import sys

    return not sys.platform.startswith("linux") or bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class OneLegEquilibriumEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """lccfw's task (by default the paper's one-leg equilibrium) as a Gymnasium environment.

    - **Action** ``(m,)`` [rad/s]: the velocity commands of the action joints (the task joints by
      default, or ``joints``), bounded by their URDF velocity limits; the backend clips to them.
      Every other joint is held at its starting angle by the backend's position servo, exactly as
      in ``lccfw run`` / ``lccfw evaluate``.
    - **Observation** ``(2 n + 10,)`` float32 (``dtype=np.float64`` for the exact values, which
      :class:`~lccfw.gym.LCCPolicy` needs to reproduce ``lccfw evaluate`` bit for bit), laid out as :attr:`observation_index` says: every
      joint angle ``q`` [rad] and velocity ``dq`` [rad/s] (URDF joint order, :attr:`joint_names`),
      the base position [m] and orientation (x, y, z, w), and the centre of mass [m] computed by
      Pinocchio from that state.
    - **Reward**: minus the task cost of each new sample (``lccfw.task.definition.Task``, eq. 10 plus the fall
      penalty per second on the ground; ``info["cost"]``), divided by :attr:`reward_scale` (1; with
      ``normalize_reward=True`` the cost of a whole episode on the ground, 1200 by default); the
      first step also carries the cost of the sample at reset. The return of a whole episode is minus the cost ``lccfw evaluate`` reports for the same
      commands (to rounding); ``info["episode_cost"]`` at the end is that cost computed exactly as
      ``lccfw.task.episode.run_episode`` computes it.
    - **Termination**: on a fall as the Pinocchio check judges it (a non-foot link on the floor, the
      CoM below its threshold, or the CoM outside the support polygon for ``fall.max_unsupported_s``),
      or when the engine diverges (as ``run_episode`` judges it: an error of the engine, a state
      :func:`~lccfw.sim.robot.check_state` calls a blow-up, or the CoM below the floor; ``info["diverged"]``
      words it). A fall that ends the episode charges every remaining sample as
      time on the ground in the last reward, so falling early never pays. With
      ``terminate_on_fall=False`` and ``task.end_on_fall=false`` the episode runs its full duration
      whatever happens (time on the ground then costs ``task.fall_penalty_per_s`` per second); with
      ``task.end_on_fall`` (lccfw's default) it ends at the fall as lccfw's own episodes do. Either
      way the return equals minus the cost of ``lccfw evaluate``.
    - **Truncation**: after ``task.duration`` (``task.duration / task.control_dt`` steps), unless
      the hold follows.
    - **The held goal** (``hold=True``, the default; docs/modelling.md): an episode that ends in
      the goal configuration at rest at T goes on for ``task.hold_s`` (313 steps of 32 ms by
      default) with the same policy, every reward 0 (the hold is not part of the cost), and ends at
      the first sample that breaks the stand (:class:`lccfw.task.goal.HoldCheck`: terminated on a
      fall or a blow-up, whatever ``terminate_on_fall``, else truncated) or after the hold;
      ``info["fell"]`` and ``info["diverged"]`` stay those of the episode to T. The last step's ``info`` says ``goal_reached`` (the
      held goal, as ``lccfw evaluate`` judges it), ``goal_at_end``, ``at_rest`` and ``hold``
      (``held``, ``held_s``, ``ended_by``, ``min_margin_m``, ``max_error_rad``; None where no hold
      ran), and ``info["phase"]`` is ``"hold"`` on its steps. ``hold=False`` ends every episode at T
      (``goal_reached`` is then the goal at rest at T). The registered id has
      ``max_episode_steps=688`` (12 s and the 10 s hold); pass a task's own count to ``gym.make``
      for a longer one.
    - **Rendering**: ``"rgb_array"`` (the backend's headless renderer, CoM and support polygon
      drawn) or ``"human"`` (the engine's window, refreshed every step; without a display the
      constructor raises :class:`~lccfw.core.exceptions.RenderError`).
    - **Speed**: on a backend that offers :meth:`~lccfw.sim.robot.Robot.command_loop` (MuJoCo with
      the ``fast`` extra, as ``LCCFW_COMPILED`` allows: by default from a process's 50th episode)
      a step runs compiled, the support margin too: the same numbers bit for bit, about 1.2 times
      the engine's own step instead of 1.7 (docs/speed.md).
    - **Copies**: ``copy``, ``deepcopy`` and ``pickle`` are refused (:class:`LccfwError`): the
      engine's state cannot be shared or copied; make another env instead. After :meth:`close`,
      ``reset``, ``step`` and ``render`` raise :class:`LccfwError`.
    - **Seeding**: the simulation is deterministic; ``reset(seed=...)`` seeds :attr:`np_random`,
      which draws the only randomness: ``initial_noise`` [rad], a uniform perturbation of every
      starting joint angle (default 0: every episode starts from the standing pose).

    The configuration is lccfw's own: ``config`` (a TOML file, e.g. a run's ``config.toml``),
    ``overrides`` (``["task.duration=2"]``, as ``--set``) and ``backend`` (as ``--backend``).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 1 / 0.032}

    def __init__(
        self,
        *,
        backend: str | None = None,
        config: str | Path | None = None,
        overrides: Sequence[str] = (),
        joints: Sequence[str] | None = None,
        terminate_on_fall: bool = True,
        hold: bool = True,
        initial_noise: float = 0.0,
        normalize_reward: bool = False,
        dtype: type | str = np.float32,
        render_mode: str | None = None,
        width: int = 320,
        height: int = 240,
    ) -> None:
        self._closed = False
        self.robot = None  # type: ignore[assignment]  # (close() works on a half-built env)
        self._renderer = None
        self._viewer = None
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InvalidConfig(
                f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}"
            )
        if not initial_noise >= 0:
            raise InvalidConfig(f"initial_noise must be >= 0 rad, got {initial_noise}")
        try:
            self.dtype = np.dtype(dtype)
        except TypeError:
            self.dtype = None  # type: ignore[assignment]
        if self.dtype not in (np.dtype(np.float32), np.dtype(np.float64)):
            raise InvalidConfig(f"dtype must be float32 or float64, got {dtype!r}")
        cfg = load_config(Path(config) if config is not None else None, list(overrides), cli={"backend.name": backend})
        self.experiment = exp = Experiment(cfg)
        self.task = exp.task
        self.terminate_on_fall = bool(terminate_on_fall)
        #: control steps of the hold that follows a goal at rest at T (0: none)
        self.hold_steps = self.task.hold_steps if hold else 0
        self.initial_noise = float(initial_noise)
        self.render_mode = render_mode
        self.width, self.height = int(width), int(height)
        #: every reward is divided by this (1, or with ``normalize_reward`` the cost of a whole
        #: episode on the ground, ``task.fall_penalty_per_s * task.duration``)
        self.reward_scale = 1.0
        if normalize_reward:
            self.reward_scale = float(self.task.fall_penalty(self.task.duration))
            if not self.reward_scale > 0:
                raise InvalidConfig(
                    f"normalize_reward=True divides rewards by task.fall_penalty_per_s x task.duration, which is "
                    f"{self.reward_scale}: it needs task.fall_penalty_per_s > 0"
                )
        self.robot = exp.make_robot()
        self.fall_checker = exp.make_fall_checker(self.robot)
        desc = exp.description
        self.joint_names: tuple[str, ...] = tuple(self.robot.joint_names)
        self.action_joints: tuple[str, ...] = tuple(
            desc.joint(n).name for n in (joints if joints is not None else self.task.joints)
        )
        if not self.action_joints or len(set(self.action_joints)) != len(self.action_joints):
            raise InvalidConfig(f"joints must name at least one joint, each once, got {list(self.action_joints)}")
        self._task_idx = self.robot.joint_indices(self.task.joints)
        vlim = self.robot.velocity_limits[self.robot.joint_indices(self.action_joints)]
        self.action_space = spaces.Box((-vlim).astype(self.dtype), vlim.astype(self.dtype), dtype=self.dtype)

        n = len(self.joint_names)
        lower = np.array([j.lower for j in desc.joints]) - JOINT_LIMIT_SLACK
        upper = np.array([j.upper for j in desc.joints]) + JOINT_LIMIT_SLACK
        inf3 = np.full(3, np.inf)
        quat = np.full(4, 1.0 + QUAT_SLACK)
        low = np.concatenate([lower, np.full(n, -np.inf), -inf3, -quat, -inf3])
        high = np.concatenate([upper, np.full(n, np.inf), inf3, quat, inf3])
        self.observation_space = spaces.Box(low.astype(self.dtype), high.astype(self.dtype), dtype=self.dtype)
        self.observation_index = {
            "q": slice(0, n),
            "dq": slice(n, 2 * n),
            "base_position": slice(2 * n, 2 * n + 3),
            "base_quat_xyzw": slice(2 * n + 3, 2 * n + 7),
            "com": slice(2 * n + 7, 2 * n + 10),
        }
        # The class lists "human" so that gym.make passes it to the env (which opens the engine's
        # window, or says why it cannot) instead of silently wrapping an rgb_array env; an
        # instance lists it only where a window can open (a display), which is what
        # Gymnasium's env checker then tries.
        modes = [m for m in self.metadata["render_modes"] if m != "human" or _has_display()]
        self.metadata = {**self.metadata, "render_modes": modes, "render_fps": 1.0 / self.task.control_dt}
        self._start = exp.start_state(fixed_base=False)
        # what a step reads, looked up once
        self._max_speed = divergence_speeds(desc)
        self._below_floor = -DIVERGENCE_COM_BELOW_FLOOR
        self._loop = None
        self._sampled: int | None = None
        self._action_shape = self.action_space.shape
        self._n_steps, self._dt = self.task.n_steps, self.robot.control_dt
        self._last_step = self._n_steps + self.hold_steps  # the last sample an episode can reach
        self._penalty, self._no_penalty = (
            self.task.fall_penalty(self._dt),
            self.task.fall_penalty(0.0),
        )  # a sample's, on the ground or not
        self._max_unsupported = self.fall_checker.max_unsupported_s - 1e-12
        com_model = self.fall_checker.com_model
        self._com_at = com_model.com_at
        self._cfg = com_model._neutral.copy()
        self._theta_at = self.observation_index["q"].start + self._task_idx
        self._dtheta_at = self.observation_index["dq"].start + self._task_idx
        self._obs: Observation | None = None
        self._done = True
        if render_mode == "human":
            # the engine's own window; without a display this is one clear RenderError now
            # (rather than no window and no error)
            self._viewer = exp.backend_cls.viewer(desc, camera=self._camera(self._start.base_position))

    # -- copies -----------------------------------------------------------------------------------
    def _refuse_copy(self, what: str) -> None:
        raise LccfwError(
            f"an OneLegEquilibriumEnv cannot be {what}: its state lives in the physics engine "
            f"('{self.experiment.config.backend.name}'), which a copy would share. Make another environment instead "
            "(gym.make with the same arguments), or give a vector env the constructor, not the env"
        )

    def __deepcopy__(self, memo: dict) -> OneLegEquilibriumEnv:
        self._refuse_copy("deep-copied")
        raise AssertionError("unreachable")

    def __copy__(self) -> OneLegEquilibriumEnv:
        self._refuse_copy("copied")
        raise AssertionError("unreachable")

    def __reduce_ex__(self, protocol: Any) -> Any:
        self._refuse_copy("pickled")

    # -- Gymnasium API ----------------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        self._check_open("reset()")
        super().reset(seed=seed)
        q0 = self._start.q.copy()
        if self.initial_noise > 0:
            desc = self.experiment.description
            lower, upper = np.array([j.lower for j in desc.joints]), np.array([j.upper for j in desc.joints])
            q0 = np.clip(q0 + self.np_random.uniform(-self.initial_noise, self.initial_noise, q0.shape), lower, upper)
        state = InitialState(self._start.base_position.copy(), self._start.base_quat_xyzw.copy(), q0)
        obs = self.robot.reset(state, velocity_joints=self.action_joints)
        self._state = state
        self._commands = np.zeros((self._last_step + 1, len(self.action_joints)))
        # the backend's compiled loop where it offers one (MuJoCo with the fast extra): the same
        # numbers as apply -> step -> observe, bit for bit; it writes each sample's observation
        # row and Pinocchio configuration too
        self._rows = np.zeros((self._last_step + 1, self.observation_space.shape[0]))
        self._loop = self.robot.command_loop(
            self._last_step,
            self._commands,
            configuration=(self._cfg, self.fall_checker.com_model._q_idx),
            rows=self._rows,
        )
        self._t = 0
        self._theta = [obs.q[self._task_idx]]
        self._dtheta = [obs.dq[self._task_idx]]
        self._on_ground = []
        self._unsupported_run = 0
        self._fell = False
        self._diverged: str | None = None
        self._simulated: int | None = None  # samples simulated, when the episode ended at its fall
        self._goal: dict[str, Any] = {"goal_reached": False, "goal_at_end": False, "at_rest": False, "hold": None}
        self._holding: HoldCheck | None = None  # in the hold: its check
        self._done = False
        status = self.fall_checker(obs)
        self._com = status.com.copy()  # the last sample's CoM (the CoM's speed at T)
        self._record(obs, status, 0)
        self._pending = self._sample_cost(self._theta[-1], self._dtheta[-1], status.on_ground)
        if self._viewer is not None:
            self._show()
        return self._observation(obs, status.com), self._info(obs.contacts, status)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._closed or self._done:
            self._check_open("step()")
            raise LccfwError("the episode is over (terminated or truncated, or never reset): call reset() first")
        task = self.task
        a = np.asarray(action, dtype=np.float64)
        if a.shape != self._action_shape or not isfinite(sum(a.tolist())):  # (a finite sum: every entry is finite)
            self._check_action(a)
        try:
            obs = self._advance(a)
        except SimulationError as exc:
            return self._diverge(str(exc))
        t = self._t + 1
        if obs is None:  # the compiled loop's sample: its Pinocchio configuration and observation row are written
            row = self._rows[t]
            com = self._com_at(self._cfg, row[-3:])  # the CoM straight into the observation row
            contacts = self._loop.contacts(t)  # type: ignore[union-attr]
            status = self.fall_checker.judge(com, contacts, compiled=True)
            theta, dtheta = row[self._theta_at], row[self._dtheta_at]
        else:
            status = self.fall_checker(obs)
            com, contacts = status.com, obs.contacts
            theta, dtheta = obs.q[self._task_idx], obs.dq[self._task_idx]
        if com[2] < self._below_floor:  # a blow-up the engine does not report (as run_episode)
            return self._diverge(
                below_floor_message(com[2], obs.time if obs is not None else self._loop.sample(t)[0].time)
            )  # type: ignore[union-attr]
        if self._holding is not None:
            return self._hold_step(obs, row if obs is None else None, com, contacts, status, theta, t)
        previous_com, self._com = self._com, com.copy()
        self._t = t
        self._theta.append(theta)
        self._dtheta.append(dtheta)
        self._record(obs, status, t)
        cost = self._pending + self._sample_cost(theta, dtheta, status.on_ground)
        self._pending = 0.0
        ends = self.terminate_on_fall or task.end_on_fall
        if self._fell and ends and t < self._n_steps:
            cost += self._end_at_fall()
        terminated = ends and self._fell
        truncated = self._t >= self._n_steps and not terminated
        if truncated:
            truncated = not self._judge_goal(contacts, status, theta, dtheta, previous_com)
        self._done = terminated or truncated
        info = self._info(contacts, status)
        info["cost"] = float(cost)
        if self._done:
            info.update(self._episode_info())
        if self._viewer is not None:
            self._show()
        if obs is None:
            observation = row.astype(self.dtype)
        else:
            observation = self._observation(obs, com)
        return observation, float(-cost / self.reward_scale), bool(terminated), bool(truncated), info

    def _check_action(self, a: np.ndarray) -> None:
        if a.shape != self._action_shape:
            raise ShapeError(
                f"the action must have shape {self.action_space.shape} (velocities of {', '.join(self.action_joints)}), got {a.shape}"
            )
        if not np.all(np.isfinite(a)):
            raise InvalidConfig(f"the action must be finite, got {a.tolist()}")

    def render(self) -> np.ndarray | None:
        """``rgb_array``: the current state drawn by the backend's renderer, with the CoM and the
        support polygon; ``human``: the engine's window shows it (it is refreshed at every step
        anyway) and None is returned; no render mode: None."""
        self._check_open("render()")
        obs = self._observed()
        if self.render_mode == "human":
            if obs is not None:
                self._show()
            return None
        if self.render_mode != "rgb_array":
            return None
        if obs is None:
            raise LccfwError("render() needs a state: call reset() first")

        if self._renderer is None:
            self._renderer = self.experiment.backend_cls.renderer(
                self.experiment.description, width=self.width, height=self.height
            )
        camera = self._camera(obs.base_position)
        image = self._renderer.render(Pose(obs.base_position, obs.base_quat_xyzw, obs.q), camera)
        model = self.fall_checker.com_model
        com = model.com(obs.base_position, obs.base_quat_xyzw, obs.q)
        polygon = model.support_polygon(sorted(self.fall_checker.feet & obs.contacts))
        return draw_overlay(image, Overlay(com, polygon, bool(self._last_margin > 0)), camera)

    def close(self) -> None:
        """Release the engine, the renderer and the window. Closing twice is harmless; after it,
        ``reset()``, ``step()`` and ``render()`` raise :class:`~lccfw.core.exceptions.LccfwError`.
        A renderer or window that fails while closing does not make ``close()`` raise (the
        engine is released whatever happens)."""
        self._closed = True
        for name in ("_renderer", "_viewer", "robot"):
            thing = getattr(self, name, None)
            setattr(self, name, None)
            if thing is None:
                continue
            try:
                thing.close()
            except Exception as exc:  # noqa: BLE001 - an OpenGL context already gone (EGL), a closed window
                import warnings

                warnings.warn(
                    f"closing the environment's {name.strip('_')} failed: {type(exc).__name__}: {exc}",
                    RuntimeWarning,
                    stacklevel=2,
                )

    def _check_open(self, call: str) -> None:
        if self._closed:
            raise LccfwError(f"{call} on a closed environment: close() released its engine; make a new environment")

    def _camera(self, base: np.ndarray):
        return Camera(target=(float(base[0]), float(base[1]), 0.22), distance=1.5)

    def _show(self) -> None:
        obs = self._observed()
        assert obs is not None and self._viewer is not None
        self._viewer.show(Pose(obs.base_position, obs.base_quat_xyzw, obs.q), obs.time)

    # -- helpers ----------------------------------------------------------------------------------
    def _advance(self, a: np.ndarray) -> Observation | None:
        """One control step with command ``a``: the new observation (checked as ``run_episode``
        checks it: :func:`~lccfw.sim.robot.check_state`), or None where the compiled loop took the
        step (its sample is in ``self._rows``, ``self._cfg`` and the loop). Raises
        :class:`SimulationError` where the engine diverged."""
        loop, t = self._loop, self._t
        robot = self.robot
        if loop is not None:
            self._commands[t] = a
            if loop.run(t, t + 1) < 0:
                return None
            # a step the plain loop fails at (or no compiled loop after all): the episode so far
            # again in the plain loop, which then takes this step and words its error
            self._obs = self._observed()
            self._loop = None
            robot.reset(self._state, velocity_joints=self.action_joints)
            for command in self._commands[:t]:
                robot.apply(command)
                robot.step()
        robot.apply(a)
        robot.step()
        obs = robot.observe()
        check_state(obs, self._max_speed)
        return obs

    def _observed(self) -> Observation | None:
        """The last sample's observation (the compiled loop's is made when asked for)."""
        if self._obs is None and self._loop is not None and self._sampled is not None:
            self._obs = self._loop.sample(self._sampled)[0]
        return self._obs

    def _record(self, obs: Observation | None, status, t: int) -> None:
        self._obs, self._sampled = obs, t
        self._last_margin = status.support_margin
        self._on_ground.append(bool(status.on_ground))
        self._unsupported_run = self._unsupported_run + 1 if status.unsupported else 0
        longest = self._unsupported_run * self._dt
        self._fell = self._fell or status.on_ground or longest >= self._max_unsupported

    def _sample_cost(self, theta: np.ndarray, dtheta: np.ndarray, on_ground: bool) -> float:
        """One sample's share of the task cost (eq. 10 and the fall penalty), by the task's own formulas."""
        return self.task.sample_cost(theta, dtheta) + (self._penalty if on_ground else self._no_penalty)

    def _end_at_fall(self) -> float:
        """The episode fell: it ends here, and (as ``run_episode`` with ``task.end_on_fall``) every
        remaining sample is charged as time on the ground, so that falling early never pays. Returns
        that charge."""
        self._simulated = self._t + 1
        remaining = self._hold_to_end()
        return remaining * self._penalty

    def _hold_to_end(self) -> int:
        """Fill the samples the simulation will not reach with the last angles at zero velocity,
        on the ground (as ``run_episode`` does for an episode that stopped early); returns how many."""
        remaining = self.task.n_steps - self._t
        last = self._theta[-1]
        self._theta += [last] * remaining
        self._dtheta += [np.zeros_like(last)] * remaining
        self._on_ground += [True] * remaining
        self._t = self.task.n_steps
        return remaining

    def _judge_goal(
        self, contacts: frozenset[str], status, theta: np.ndarray, dtheta: np.ndarray, previous_com: np.ndarray
    ) -> bool:
        """At T: the goal configuration and rest, judged as ``run_episode`` judges them, and the
        sample at T as the hold's first; True where the hold follows (the episode goes on)."""
        task = self.task
        goal = goal_reached(
            task,
            fell=self._fell,
            contacts=contacts,
            feet=self.fall_checker.feet,
            unsupported=bool(status.unsupported),
            final_errors=task.targets - theta,
        )
        joint_speed = float(np.abs(dtheta).max())
        com_speed = float(np.linalg.norm(status.com[:2] - previous_com[:2]) / self._dt)
        resting = goal and at_rest(task, joint_speed=joint_speed, com_speed=com_speed)
        self._goal = {
            "goal_reached": resting and self.hold_steps == 0,
            "goal_at_end": goal,
            "at_rest": resting,
            "hold": None,
        }
        if not resting or self.hold_steps == 0:
            return False
        self._holding = HoldCheck(task, self.fall_checker.feet)
        return not self._judge_hold(contacts, status, theta)

    def _judge_hold(self, contacts: frozenset[str], status, theta: np.ndarray) -> bool:
        """One sample of the hold judged; True where that ends it (held to its end or broken)."""
        hold = self._holding.add(  # type: ignore[union-attr]
            contacts=contacts,
            on_ground=bool(status.on_ground),
            errors=self.task.targets - theta,
            margin=float(status.support_margin),
        )
        if hold is not None:
            self._end_hold(hold)
        return hold is not None

    def _hold_step(
        self,
        obs: Observation | None,
        row: np.ndarray | None,
        com: np.ndarray,
        contacts: frozenset[str],
        status,
        theta: np.ndarray,
        t: int,
    ):
        """One step of the hold: reward 0, the sample judged by the hold's check. A fall ends the
        episode as terminated, any other end of the hold as truncated."""
        self._t = t
        self._obs, self._sampled, self._last_margin = obs, t, status.support_margin
        self._judge_hold(contacts, status, theta)
        info = self._info(contacts, status)
        info["cost"], info["phase"] = 0.0, "hold"
        if self._done:
            info.update(self._episode_info())
        observation = row.astype(self.dtype) if row is not None else self._observation(obs, com)  # type: ignore[arg-type]
        ended_by = (self._goal["hold"] or {}).get("ended_by")
        fell = self._done and ended_by == "fell"
        return observation, 0.0, fell, self._done and not fell, info

    def _end_hold(self, hold) -> None:
        """The hold is over: its outcome becomes the episode's goal (the episode's own fall and
        divergence, up to T, are unchanged: as in ``run_episode``, the hold is not the episode)."""
        self._goal = {**self._goal, "goal_reached": hold.held, "hold": hold_summary(hold)}
        self._holding = None
        self._done = True

    def _diverge(self, message: str) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """The engine diverged: like ``run_episode``, the remaining samples keep the last good angles
        at zero velocity and count as time on the ground; the episode terminates. In the hold the
        stand is broken ("diverged") and nothing is charged."""
        if self._holding is not None:
            self._end_hold(self._holding.diverged())
            obs = self._observed()
            assert obs is not None
            status = self.fall_checker(obs)
            info = self._info(obs.contacts, status)
            info["cost"], info["phase"] = 0.0, "hold"
            info.update(self._episode_info())
            return self._observation(obs, status.com), 0.0, True, False, info
        last = self._theta[-1]
        cost = sum(self._sample_cost(last, np.zeros_like(last), True) for _ in range(self.task.n_steps - self._t))
        self._hold_to_end()
        self._fell, self._diverged, self._done = True, message, True
        cost += self._pending
        self._pending = 0.0
        obs = self._observed()
        assert obs is not None
        status = self.fall_checker(obs)
        info = self._info(obs.contacts, status)
        info["cost"] = float(cost)
        info.update(self._episode_info())
        return self._observation(obs, status.com), float(-cost / self.reward_scale), True, False, info

    def _observation(self, obs: Observation, com: np.ndarray) -> np.ndarray:
        return np.concatenate([obs.q, obs.dq, obs.base_position, obs.base_quat_xyzw, com]).astype(self.dtype)

    def _info(self, contacts: frozenset[str], status) -> dict[str, Any]:
        return {
            "time": float(self._t * self._dt),
            "on_ground": bool(status.on_ground),
            "unsupported": bool(status.unsupported),
            "support_margin": float(status.support_margin),
            "contacts": sorted(contacts),
            "fell": bool(self._fell),
        }

    def _episode_info(self) -> dict[str, Any]:
        """The episode's cost and fall outcome, computed as ``lccfw.task.episode.run_episode`` does."""
        task = self.task
        theta, dtheta = np.array(self._theta), np.array(self._dtheta)
        on_ground = np.array(self._on_ground, dtype=bool)
        time_on_ground = float(on_ground.sum()) * self.robot.control_dt
        simulated = len(theta) if self._simulated is None else self._simulated
        joint_costs = task.joint_costs(theta[:simulated], dtheta[:simulated])
        return {
            "episode_cost": float(joint_costs.sum() + task.fall_penalty(time_on_ground)),
            "episode_joint_costs": dict(zip(task.joints, joint_costs.tolist())),
            "time_on_ground_s": time_on_ground,
            "diverged": self._diverged,
            **self._goal,
        }
