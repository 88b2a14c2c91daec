"""MuJoCo's control loop compiled with numba (the ``fast`` extra: ``pip install 'lccfw[fast]'``).
This module decides when the compiled loop is offered and runs it; the numba kernel it calls is
built in :mod:`lccfw.backends._mujoco_kernel`.

:meth:`MuJoCoRobot.block_loop` returns a :class:`CompiledLoop` for the controllers it can run
exactly: the PID layer alone or followed by the linear coordination layer, on a robot with no push
acting. One compiled call simulates a block of control steps: per step the PID in floats in
:class:`~lccfw.controllers.pid.PIDLayer`'s order, ``W u`` through numpy's own OpenBLAS
(``cblas_dgemv``, which is what ``W @ u`` calls: a plain sum of the products would differ in the
last bit), the command's check and clip, the servo references' anti-windup, the physics steps,
``mj_kinematics`` and the floor-contact query (MuJoCo's own C functions through ctypes on the model
and data the backend built), the divergence counters and :func:`~lccfw.sim.robot.check_state`'s tests.
It records each sample's ``qpos``, ``qvel``, the geoms touching the floor and the norm of the
base's quaternion (through numpy's ``cblas_ddot``, as the fall check's ``configuration()`` computes
it); the episode then judges the samples in Python as it judges those of its own loop (the fall
check needs Pinocchio).

:meth:`MuJoCoRobot.command_loop` returns one that applies the caller's commands instead (the
Gymnasium env's agent's, one step per call): it also writes each sample's observation row and its
Pinocchio configuration, and takes its arrays by address (``packed``: numba unboxes four arrays
per call instead of thirty-two).

Every result is the plain loop's bit for bit (``tests/test_compiled_loop.py`` runs both). Anything
the compiled loop does not word itself (a diverged step, a state or command that fails a check)
makes it report the step, and :func:`lccfw.task.episode.run_episode` runs the episode again in Python,
which words the error as always.

numba compiles the loop once per process (3 to 5 s here); the functions reference MuJoCo's and
OpenBLAS's C functions by address, so numba cannot cache them on disk (and lccfw writes no cache
files unasked). So by default (``LCCFW_COMPILED=auto``) a process's episodes run compiled from its
:data:`AUTO_AFTER_EPISODES`-th on: a learning run's workers switch early, a command of a few
episodes never pays the compilation. ``LCCFW_COMPILED=1`` compiles on the first episode, ``0``
never (:func:`offered`).

Known limit: MuJoCo's fatal errors (``mju_error``, such as running out of its arena memory), which
the Python bindings raise as ``mujoco.FatalError`` in the plain loop, end the process with MuJoCo's
default handler when they happen inside the compiled loop (its calls do not go through the
bindings). No run or test here reached one; a pool replaces a dead worker and reruns its episode
once, then stops with an error naming the episode.
"""

from __future__ import annotations

import os
import threading
import warnings
from math import sqrt

import numpy as np

from lccfw.backends._mujoco_constants import _DIVERGENCE_SLICE, _QPOS_XYZW, _XYZW, CONTACT_DISTANCE
from lccfw.backends._mujoco_kernel import _build, _Unavailable
from lccfw.core.exceptions import InvalidConfig
from lccfw.sim.robot import Observation, Samples, divergence_speeds

__all__ = ["AUTO_AFTER_EPISODES", "CompiledLoop", "offered", "unavailable"]

#: ``auto`` (the default), ``1`` or ``0``: see :func:`offered`
ENV = "LCCFW_COMPILED"
_MODES = {
    "": "auto",
    "auto": "auto",
    "1": "on",
    "on": "on",
    "true": "on",
    "yes": "on",
    "0": "off",
    "off": "off",
    "false": "off",
    "no": "off",
}
#: with ``LCCFW_COMPILED=auto``: the MuJoCo episodes a process runs in the plain loop before its
#: episodes run compiled (so that commands of a few episodes never pay numba's 3 to 5 s compilation,
#: while a learning run's workers switch within their first second or two)
AUTO_AFTER_EPISODES = 50

_lock = threading.Lock()
_kernel = None  # the compiled block function, once built
_packed = None  # the same with its arrays by address (the command loop's, called once per step)
_reason: str | None = None  # why there is none, once known
_asked = 0  # the episodes that asked so far (auto)


def offered() -> bool:
    """Whether this episode runs compiled: ``LCCFW_COMPILED=1`` from the first episode on, ``0``
    never, ``auto`` (or unset) from the process's :data:`AUTO_AFTER_EPISODES`-th episode that could
    run compiled on; and in any case only where :func:`unavailable` finds nothing missing."""
    global _asked
    value = os.environ.get(ENV, "")
    mode = _MODES.get(value.strip().lower())
    if mode is None:
        raise InvalidConfig(
            f"{ENV}={value!r}: expected 1 (compiled from the first episode), 0 (never) or auto (from the {AUTO_AFTER_EPISODES}th episode)"
        )
    if mode == "off":
        return False
    if mode == "auto":
        _asked += 1
        if _asked < AUTO_AFTER_EPISODES:
            return False
    return unavailable() is None


def unavailable() -> str | None:
    """Why the compiled loop cannot run here (None: it can). The first call prepares it; numba
    compiles it in the first :meth:`CompiledLoop.run` (a failure there gives up, see ``run``)."""
    global _kernel, _packed, _reason
    with _lock:
        if _kernel is None and _reason is None:
            try:
                _kernel, _packed = _build()
            except _Unavailable as exc:
                _reason = str(exc)
    return _reason


def _give_up(reason: str) -> None:
    """No compiled loop in this process from now on, with one warning saying why."""
    global _reason
    with _lock:
        _reason = reason
    warnings.warn(f"lccfw runs MuJoCo's episodes in the plain loop: {reason}", RuntimeWarning, stacklevel=3)


class CompiledLoop:
    """One episode's compiled control loop on the robot's current world, made right after its
    reset (:class:`lccfw.sim.robot.BlockLoop`).

    :meth:`run` simulates blocks of control steps and writes their commands into ``command`` (the
    episode's array), or with ``layers=None`` applies the commands the caller wrote there
    (:meth:`MuJoCoRobot.command_loop`); :meth:`samples` gives the simulated samples as the
    backend's ``observe()`` gives them, bit for bit.
    """

    def __init__(
        self,
        robot,
        layers,
        targets: np.ndarray | None,
        n_steps: int,
        command: np.ndarray,
        configuration=None,
        rows=None,
    ) -> None:
        w = robot._w
        m, d = w.model, w.data
        self._robot, self._world, self._fixed = robot, w, robot._fixed
        self._n_steps = n_steps
        n = robot._vel_act.size
        given = layers is None
        mix = not given and len(layers) == 2
        self._q = np.empty((n_steps + 1, d.qpos.size))
        self._v = np.empty((n_steps + 1, d.qvel.size))
        self._q[0], self._v[0] = d.qpos, d.qvel  # sample 0: the reset's state
        self._norms = np.full(n_steps + 1, np.nan)
        if not robot._fixed:
            xyzw = d.qpos[_QPOS_XYZW]
            self._norms[0] = sqrt(xyzw.dot(xyzw))
        self._touching = np.zeros((n_steps + 1, m.ngeom), dtype=bool)
        self._contacts: list[frozenset[str] | None] = [robot._contacts()] + [None] * n_steps
        self._command = command
        self._times = [0.0]
        t = 0.0
        for _ in range(n_steps):  # the backend's clock: one control period added per step
            t += robot.control_dt
            self._times.append(t)
        self._links: dict[bytes, frozenset[str]] = {}
        self._xyzw = _QPOS_XYZW
        if self._fixed:
            self._base = m.body_pos[w.base_body].copy()
            self._base_xyzw = m.body_quat[w.base_body][_XYZW]
        f8, i8 = np.float64, np.int64
        #: the PID layer's set points, read by the kernel at every step (set_targets writes them)
        self._targets = np.zeros(n) if given else np.array(targets, dtype=f8)
        arrays = (  # the kernel's arrays in block's order, with their dtypes
            (d.qpos, f8),
            (d.qvel, f8),
            (d.act, f8),
            (d.ctrl, f8),
            (w.warnings[_DIVERGENCE_SLICE], np.int32),
            (w.geom_z, f8),
            (w.near_z, f8),
            (self._targets, f8),
            (np.zeros(3 * n) if given else np.array(layers[0].params, dtype=f8), f8),
            (np.array(layers[1].params.reshape(n, n) if mix else np.eye(n), dtype=f8), f8),
            (robot._vel_limit, f8),
            (robot._vel_qadr.astype(i8), i8),
            (w.vadr.astype(i8), i8),
            (robot._vel_act.astype(i8), i8),
            (robot._vel_actadr.astype(i8), i8),
            (robot._windup, f8),
            (divergence_speeds(robot.description), f8),
            (np.zeros((2, n)), f8),
            (np.zeros(n), f8),
            (np.zeros(n), f8),
            (np.zeros(n), f8),
            (_QPOS_XYZW.astype(i8), i8),
            (np.zeros(4), f8),
            *self._writes(robot, configuration, rows),
            (self._q, f8),
            (self._v, f8),
            (self._touching, np.bool_),
            (self._norms, f8),
            (command, f8),
        )
        ints = (m._address, d._address, w.floor, w.fromto.ctypes.data, mix, not robot._fixed, robot.substeps, given)
        self._given = given
        if not given:  # block's arguments, in its order
            a = [array for array, _ in arrays]
            self._head = (
                *ints[:2],
                *a[:7],
                ints[2],
                CONTACT_DISTANCE,
                ints[3],
                *a[7:10],
                mix,
                *a[10:17],
                not robot._fixed,
                robot.substeps,
                *a[17:23],
                given,
                *a[23:27],
            )
            return
        # the command loop runs one step per call: its arrays by address (_packed)
        if command.shape[0] < n_steps + 1 or rows is not None and rows.shape[0] < n_steps + 1:
            raise ValueError(f"compiled loop: command {command.shape} and rows need {n_steps + 1} rows")
        self._keep = [array for array, _ in arrays]  # the addresses below are theirs: they must outlive the loop
        self._address = np.array([array.ctypes.data for array, _ in arrays], dtype=np.int64)
        self._size = np.array([array.shape[0] for array, _ in arrays], dtype=np.int64)
        self._step = np.array(
            [array.shape[1] if array.ndim == 2 else array.strides[0] // array.itemsize for array, _ in arrays],
            dtype=np.int64,
        )
        for k, (array, dtype) in enumerate(arrays):
            strided = k in (4, 5)  # the warning counters and the geoms' heights: views with a step
            if (
                array.dtype != dtype
                or not (strided or array.flags.c_contiguous)
                or array.ndim not in (1, 2)
                or array.strides[-1] % array.itemsize
            ):
                raise ValueError(
                    f"compiled loop: array {k} is {array.dtype} {array.shape} {array.strides}, not a contiguous {np.dtype(dtype)} array"
                )
        self._ints = np.array(ints, dtype=np.int64)
        self._distance = CONTACT_DISTANCE

    @staticmethod
    def _writes(robot, configuration, rows) -> tuple[tuple[np.ndarray, type], ...]:
        """The kernel's ``cfg, cfg_at, rows, rows_at`` with their dtypes (see :meth:`MuJoCoRobot.command_loop`)."""
        w = robot._w
        cfg, cfg_at = np.zeros(0), np.zeros(0, dtype=np.int64)
        if configuration is not None:
            cfg, index = configuration
            cfg_at = np.full(cfg.size - 7, -1, dtype=np.int64)
            cfg_at[np.asarray(index, dtype=np.int64) - 7] = w.qadr
        out, out_at = np.zeros((0, 0)), np.zeros(0, dtype=np.int64)
        if rows is not None:
            nq = robot.data.qpos.size
            out_at = np.concatenate([w.qadr, nq + w.vadr, [0, 1, 2], _QPOS_XYZW]).astype(np.int64)
            out = rows
            if rows.ndim != 2 or rows.shape[1] < out_at.size:
                raise ValueError(
                    f"compiled loop: rows of shape {rows.shape} cannot take the {out_at.size} columns of an observation"
                )
        return (cfg, np.float64), (cfg_at, np.int64), (out, np.float64), (out_at, np.int64)

    def set_targets(self, targets: np.ndarray) -> None:
        """The set points of the steps run from now on (:meth:`lccfw.sim.robot.BlockLoop.set_targets`)."""
        if self._given:
            raise ValueError("compiled loop: a command loop applies the caller's commands; it has no set points")
        self._targets[:] = targets

    def contacts(self, t: int) -> frozenset[str]:
        """Sample ``t``'s contact set, as ``observe()`` reports it."""
        contacts = self._contacts[t]
        if contacts is None:
            contacts = self._contacts[t] = self._links_of(self._touching[t])
        return contacts

    def run(self, t0: int, t1: int) -> int:
        """Simulate control steps ``t0 .. t1-1`` (sample ``t0`` simulated already). Returns -1, or
        the step where the plain loop would raise an error (the block stops there)."""
        if not 0 <= t0 <= t1 <= self._n_steps:  # the kernel writes rows t0 + 1 .. t1 without bounds checks
            raise ValueError(
                f"compiled loop: steps {t0} .. {t1 - 1} are outside the episode's 0 .. {self._n_steps - 1}"
            )
        try:
            if self._given:
                status = int(_packed(self._address, self._size, self._step, self._ints, self._distance, t0, t1))
            else:
                status = int(_kernel(*self._head, t0, t1, self._q, self._v, self._touching, self._norms, self._command))
        except Exception as exc:  # numba failed to compile it (it raises nothing once compiled)
            _give_up(
                f"numba could not compile it ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
            )
            return t0  # nothing simulated: the episode runs in the plain loop
        self._robot._time = self._times[t1 if status < 0 else status + 1]
        return status

    def sample(self, t: int):
        """Sample ``t`` as the backend's ``observe()`` reports it, and its quaternion's norm (None
        with a fixed base): :meth:`samples` of one sample, without its arrays of rows."""
        contacts = self.contacts(t)
        w, qpos = self._world, self._q[t]
        if self._fixed:
            return Observation(
                self._times[t], qpos[w.q_at], self._v[t][w.dq_at], self._base.copy(), self._base_xyzw.copy(), contacts
            ), None
        return Observation(
            self._times[t], qpos[w.q_at], self._v[t][w.dq_at], qpos[0:3], qpos[self._xyzw], contacts
        ), self._norms[t]

    def samples(self, a: int, b: int):
        """Samples ``a .. b-1`` as the backend's ``observe()`` reports them."""
        for t in range(a, b):
            self.contacts(t)
        w, qpos = self._world, self._q[a:b]
        if self._fixed:
            pos, xyzw = np.tile(self._base, (b - a, 1)), np.tile(self._base_xyzw, (b - a, 1))
        else:
            pos, xyzw = qpos[:, 0:3], qpos[:, self._xyzw]
        return Samples(
            self._times[a:b],
            qpos[:, w.q_at],
            self._v[a:b][:, w.dq_at],
            pos,
            xyzw,
            self._contacts[a:b],
            None if self._fixed else self._norms[a:b],
        )

    def _links_of(self, touching: np.ndarray) -> frozenset[str]:
        """The links of the geoms flagged in a sample's row of floor contacts (one set per pattern)."""
        key = touching.tobytes()
        found = self._links.get(key)
        if found is None:
            found = self._links[key] = frozenset(self._world.geom_link[g] for g in touching.nonzero()[0].tolist())
        return found
