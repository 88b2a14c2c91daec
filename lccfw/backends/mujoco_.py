"""MuJoCo backend (with its modules _mujoco_constants, which imports mujoco, _mujoco_render,
_mujoco_compiled and _mujoco_kernel, the only modules of lccfw that use mujoco).

The model is compiled from the same URDF as every other engine (``MjSpec.from_file``), with the
compiler options that matter set explicitly, a free joint added to the base link (MuJoCo's URDF
importer welds the root link to the world otherwise), a floor plane and one general actuator per
joint. Every engine setting and its reason is in the robot README ("Engine settings").

Exact resets: ``mj_resetData`` clears the whole state (warm start and warning counters included),
then the initial ``qpos`` and the servo references (``act``) are written and ``mj_forward``
computes the first observation. The one model field the backend changes per episode (for a fixed
base, the base placement) is rewritten at every reset, so equal inputs give bit-identical episodes
(tested).

Fixed base: a second model is compiled from the same URDF *without* the free joint, so the base
link is rigidly part of the world (exact: no soft weld constraint, no drift). Its placement is
written to ``model.body_pos`` / ``model.body_quat`` at reset; the constants MuJoCo derives at
compile time (``mj_setConst``: inverse weights, mean inertia) do not depend on a rigid motion of
the whole tree, so this equals compiling the model at that pose (tested).

Perturbations (``Robot.perturb``): masses and friction are changed in a *copy* of the compiled
model (``body_mass``, ``body_inertia``, then ``mj_setConst`` for the constants derived from them;
the feet's ``geom_friction`` with ``geom_priority`` 1, so that a foot/floor contact uses the
foot's coefficient rather than MuJoCo's maximum of the two geoms), with its own data. The
nominal model is never written, so a nominal episode after perturbed ones is that of a fresh
robot (tested). A push is ``data.xfrc_applied`` on the link's body (a force at its centre of
mass), set in each physics step of its window and cleared after it.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from typing import Literal

import numpy as np
from pydantic import Field

from lccfw.backends import _mujoco_compiled
from lccfw.backends._mujoco_constants import (
    _CONES,
    _DIVERGENCE_INDEX,
    _DIVERGENCE_SLICE,
    _DIVERGENCE_WARNINGS,
    _INTEGRATORS,
    _QPOS_XYZW,
    _XYZW,
    CONTACT_DISTANCE,
    FLOOR,
    GRAVITY,
    _sum,
    mujoco,
)
from lccfw.backends._mujoco_render import MuJoCoRenderer, MuJoCoViewer
from lccfw.controllers.base import Controller
from lccfw.controllers.linear import LinearLayer
from lccfw.controllers.pid import PIDLayer
from lccfw.core.description import RobotDescription
from lccfw.core.exceptions import SimulationError
from lccfw.sim.render import Camera
from lccfw.sim.robot import (
    DIVERGENCE_BOX_XY,
    DIVERGENCE_BOX_Z,
    SELF_CONTACT_DEPTH,
    BackendOptions,
    InitialState,
    ModelInfo,
    Observation,
    Push,
    Robot,
    clip,
)

__all__ = ["MuJoCoOptions", "MuJoCoRobot"]
assert sorted(_DIVERGENCE_INDEX.tolist()) == list(range(_DIVERGENCE_SLICE.start, _DIVERGENCE_SLICE.stop))


class MuJoCoOptions(BackendOptions):
    integrator: Literal["euler", "implicit", "implicitfast", "rk4"] = Field(
        "implicitfast",
        description="MuJoCo integrator; implicitfast integrates the servo damping implicitly at about the cost of "
        "euler (euler and rk4 treat it explicitly: unstable for these gains on the light links; rk4 costs ~4x)",
    )
    servo_kp: float | None = Field(
        None,
        gt=0,
        description="stiffness of every joint's servo [N m/rad]: torque = kp (r - q) - kv v, clipped to the URDF effort, "
        "where the reference r integrates the velocity command (held joints: command 0, r = the reset angle). "
        "Unset: the robot's (robot.toml [actuator], else 1000, times E / 10 N m for a joint of effort E above 10 N m)",
    )
    servo_kv: float | None = Field(
        None,
        ge=0,
        description="damping of every joint's servo [N m s/rad] (integrated implicitly). Unset: the robot's "
        "(robot.toml [actuator], else 2, times E / 10 N m above 10 N m)",
    )
    armature: float | None = Field(
        None,
        ge=0,
        description="rotor inertia added to every URDF joint [kg m^2] (the URDF has none); 0 reproduces the URDF "
        "exactly but then servos saturated at the torque limit chatter (see the robot README). Unset: the robot's "
        "(robot.toml [actuator], else 0.005, times E / 10 N m above 10 N m)",
    )
    solver_iterations: int = Field(100, ge=1, description="constraint solver (Newton) iterations (MuJoCo's default)")
    contact_timeconst: float | None = Field(
        None,
        gt=0,
        description="time constant of every contact's constraint (MuJoCo's solref[0]) [s], damping ratio 1. Unset: "
        "2 physics steps, the stiffest contact MuJoCo integrates stably at the step (its own floor for solref); "
        "MuJoCo's default 0.02 s lets a sole loaded at its edge sink and tilt it (robot README, 'The stance on one leg')",
    )
    cone: Literal["pyramidal", "elliptic"] = Field(
        "pyramidal",
        description="friction cone (MuJoCo's default pyramidal, or elliptic: Coulomb's circular cone, as PyBullet's "
        "iterative solver with cone friction). On the open-loop sequence of robots check --behaviour, pyramidal follows "
        "that solver's CoM within 6.4 mm for 2.3 s and falls backwards as it does (and as PyBullet's default dantzig "
        "solver does); elliptic drifts 41 mm away and stays up (robot README, with the contact and servo of 25 Dec 2026; "
        "with the softer ones of before it was the other way round). About 20 % more CPU on that sequence",
    )
    impratio: float = Field(
        1.0,
        gt=0,
        description="ratio of frictional to normal constraint impedance (MuJoCo's impratio; only acts with the elliptic "
        "cone: above 1 friction slips less)",
    )


class _World:
    """A compiled model, its data and the addresses lccfw needs (URDF joint order)."""

    def __init__(self, model: mujoco.MjModel, description: RobotDescription) -> None:
        self.model = model
        self.data = mujoco.MjData(model)
        names = description.joint_names
        self.qadr = np.array([model.jnt_qposadr[model.joint(n).id] for n in names], dtype=int)
        self.vadr = np.array([model.jnt_dofadr[model.joint(n).id] for n in names], dtype=int)
        self.act = np.array([model.actuator(n).id for n in names], dtype=int)
        self.actadr = model.actuator_actadr[self.act].astype(int)
        self.floor = model.geom(FLOOR).id
        self.base_body = model.body(description.base_link).id
        self.geom_link = [model.body(int(b)).name for b in model.geom_bodyid]
        self.robot_geoms = [g for g in range(model.ngeom) if g != self.floor]
        # a geom whose bounding sphere (radius geom_rbound about geom_xpos) lies wholly above this
        # height cannot be within CONTACT_DISTANCE of the floor (the plane z = 0): no distance asked
        self.rbound = model.geom_rbound.copy()
        self.rbound[self.floor] = -np.inf  # never near itself
        self.near_floor = CONTACT_DISTANCE + 1e-6
        # ... tested as geom_z < rbound + near_floor (one comparison a step; the 1 um of slack above
        # CONTACT_DISTANCE is far more than the rounding of either form, so the same geoms are asked)
        self.near_z = self.rbound + self.near_floor
        self.near = np.zeros(model.ngeom, dtype=bool)
        # views of the data arrays read at every step (the data's buffers never move)
        self.geom_z = self.data.geom_xpos[:, 2]
        self.qpos, self.qvel = self.data.qpos, self.data.qvel
        self.fromto = np.zeros(6)
        self.warnings = self.data.warning.number  # a view of the data's warning counters
        # the joints' addresses as slices where they are consecutive (as MuJoCo numbers a URDF's
        # joints): a slice copy costs less than an index array's gather, and reads the same values
        self.q_at, self.dq_at = _as_slice(self.qadr), _as_slice(self.vadr)


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    """``index`` as the slice it is (consecutive, increasing), else itself."""
    if index.size and np.array_equal(index, np.arange(index[0], index[0] + index.size)):
        return slice(int(index[0]), int(index[0]) + index.size)
    return index


class MuJoCoRobot(Robot):
    """One humanoid on a flat floor in a headless MuJoCo world (see :class:`lccfw.sim.robot.Robot`).

    Engine settings (documented with their reasons in the robot README):
    - URDF inertias as written (``inertiafromgeom`` false, ``balanceinertia`` false), no fusing of
      static bodies, visual geoms discarded; joint damping 0.01 and the 10 N m effort come from the URDF.
    - Every robot geom and the floor get friction (``lateral_friction``, 0, 0) with condim 3: MuJoCo
      takes the maximum of the two geoms, so foot/floor is 0.8; no torsional or rolling friction.
    - One servo per joint on an integrated velocity reference (MuJoCo's ``intvelocity``):
      ``dr/dt = v*`` (the command; 0 for held joints, whose reference stays at the reset angle),
      torque ``kp (r - q) - kv v`` clipped to +-URDF effort; the reference leads the joint by at
      most ``effort / kp`` (anti-windup, once per control period).
    """

    backend_name = "mujoco"
    Options = MuJoCoOptions
    options: MuJoCoOptions
    perturbations = frozenset({"mass", "friction", "push"})

    def __init__(
        self,
        description: RobotDescription,
        *,
        physics_dt: float,
        control_dt: float,
        options: MuJoCoOptions | None = None,
    ) -> None:
        super().__init__(description, physics_dt=physics_dt, control_dt=control_dt, options=options)
        o = self.options
        servos = [description.servo(n, kp=o.servo_kp, kv=o.servo_kv, armature=o.armature) for n in self.joint_names]
        #: every joint's servo (URDF joint order): the option where it is set, else the robot's
        self.servo_kp = np.array([s.kp for s in servos])
        self.servo_kv = np.array([s.kv for s in servos])
        self.armature = np.array([s.armature for s in servos])
        self._worlds: dict[bool, _World] = {}
        self._use(self._world(fixed_base=False))
        self._fixed = False
        self._time = 0.0
        self._vel_act = self._vel_actadr = self._vel_qadr = np.zeros(0, dtype=int)
        self._vel_limit = self._windup = np.zeros(0)
        self._closed = False
        self._mass_scale: dict[str, float] = {}
        self._friction_scale: float | None = None
        self._push: Push | None = None
        self._push_body = -1
        self._push_steps = range(0)
        self._perturbed: dict[bool, _World] = {}  # per base mode, the perturbed model of the current perturb()
        self._probe: mujoco.MjData | None = None  # the data of self_contacts() (the nominal free-base model's)

    @classmethod
    def versions(cls) -> dict[str, str]:
        return {"mujoco": mujoco.__version__}

    @classmethod
    def renderer(cls, description: RobotDescription, *, width: int, height: int) -> MuJoCoRenderer:
        return MuJoCoRenderer(description, width=width, height=height)

    @classmethod
    def viewer(cls, description: RobotDescription, *, camera: Camera) -> MuJoCoViewer:
        return MuJoCoViewer(description, camera=camera)

    # -- world construction -------------------------------------------------------------------
    def _world(self, *, fixed_base: bool) -> _World:
        if fixed_base not in self._worlds:
            self._worlds[fixed_base] = _World(self._compile(fixed_base=fixed_base), self.description)
        return self._worlds[fixed_base]

    def _use(self, world: _World) -> None:
        self._w = world
        self.model, self.data = world.model, world.data

    def _spec(self, *, fixed_base: bool) -> mujoco.MjSpec:
        desc = self.description
        try:
            spec = mujoco.MjSpec.from_file(str(desc.urdf))
        except Exception as exc:  # mujoco raises ValueError with the parser message
            raise SimulationError(f"MuJoCo could not load {desc.urdf}: {exc}") from exc
        if desc.source_urdf is not None and desc.urdf != desc.source_urdf:
            spec.meshdir = str(desc.source_urdf.parent)  # the copy with robot.toml's [limits] lives elsewhere
        c = spec.compiler
        c.discardvisual = True  # applied by the URDF parser already; stated for clarity
        c.fusestatic = False  # keep every URDF link a body of its own (the fixed base too)
        c.balanceinertia = False
        c.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE  # URDF <inertial> only
        c.boundmass = 0.0
        c.boundinertia = 0.0
        c.autolimits = True
        opt = spec.option
        opt.timestep = self.physics_dt
        opt.gravity = [0.0, 0.0, GRAVITY]
        opt.integrator = _INTEGRATORS[self.options.integrator]
        opt.iterations = self.options.solver_iterations
        opt.cone = _CONES[self.options.cone]
        opt.impratio = self.options.impratio
        base = spec.body(desc.base_link)
        if base is None:
            raise SimulationError(f"MuJoCo's model of {desc.urdf.name} has no base link '{desc.base_link}'")
        if fixed_base:
            # MuJoCo never applies its parent/child contact filter to bodies welded to the world,
            # so a fixed base, and the links fixed to it, would collide with the base's children
            # (pelvis/torso touch at q = 0): the pairs its filter drops on a free base are excluded
            welded = {link for link in desc.links if desc.rigid_body(link) == desc.rigid_body(desc.base_link)}
            for a, b in desc.adjacent_pairs():
                if a in welded or b in welded:
                    spec.add_exclude(bodyname1=a, bodyname2=b)
        else:
            base.add_freejoint(name="base_free_joint")
        for a, b in desc.contact_exclude:  # robot.toml [contact] exclude (every link is a body: fusestatic off)
            spec.add_exclude(bodyname1=a, bodyname2=b)
        mu = desc.lateral_friction
        for geom in spec.geoms:  # the robot's collision geoms (the floor is added below)
            own = desc.link_friction.get(geom.parent.name)
            geom.friction = [mu if own is None else own, 0.0, 0.0]
            geom.condim = 3
            if own is not None:
                geom.priority = (
                    1  # robot.toml [contact] friction: the link's coefficient, not the larger of link and floor
                )
        spec.worldbody.add_geom(
            name=FLOOR, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 1.0], friction=[mu, 0.0, 0.0], condim=3
        )
        timeconst = self.options.contact_timeconst
        solref = [2.0 * self.physics_dt if timeconst is None else timeconst, 1.0]
        for geom in spec.geoms:  # every contact: both geoms carry the same solref, so that is the pair's
            geom.solref = solref
        for k, j in enumerate(desc.joints):
            joint = spec.joint(j.name)
            if joint is None:
                raise SimulationError(f"MuJoCo's model of {desc.urdf.name} lacks joint '{j.name}'")
            joint.armature = float(self.armature[k])
            # MuJoCo's intvelocity actuator: the activation r integrates the velocity command
            # (dr/dt = ctrl, kept inside the joint range), torque kp (r - q) - kv v, clipped to +-effort
            kp, kv = float(self.servo_kp[k]), float(self.servo_kv[k])
            gain = np.zeros(10)
            gain[0] = kp
            bias = np.zeros(10)
            bias[1:3] = -kp, -kv
            spec.add_actuator(
                name=j.name,
                target=j.name,
                trntype=mujoco.mjtTrn.mjTRN_JOINT,
                dyntype=mujoco.mjtDyn.mjDYN_INTEGRATOR,
                gaintype=mujoco.mjtGain.mjGAIN_FIXED,
                gainprm=gain,
                biastype=mujoco.mjtBias.mjBIAS_AFFINE,
                biasprm=bias,
                ctrllimited=mujoco.mjtLimited.mjLIMITED_FALSE,  # clipped to the URDF velocity by the backend
                actlimited=mujoco.mjtLimited.mjLIMITED_TRUE,
                actrange=[j.lower, j.upper],
                forcelimited=mujoco.mjtLimited.mjLIMITED_TRUE,
                forcerange=[-j.effort, j.effort],
            )
        return spec

    def _compile(self, *, fixed_base: bool) -> mujoco.MjModel:
        spec = self._spec(fixed_base=fixed_base)
        try:
            model = spec.compile()
        except Exception as exc:
            raise SimulationError(f"MuJoCo could not compile {self.description.urdf.name}: {exc}") from exc
        return model

    # -- perturbations ------------------------------------------------------------------------
    def perturb(
        self,
        *,
        mass_scale: Mapping[str, float] | None = None,
        friction_scale: float | None = None,
        push: Push | None = None,
    ) -> None:
        self._mass_scale, self._friction_scale = self.checked_perturbation(mass_scale, friction_scale, push)
        self._push = push
        self._push_steps = push.physics_steps(self.physics_dt) if push is not None else range(0)
        self._perturbed.clear()

    def _perturbed_world(self, fixed_base: bool) -> _World:
        """The world of the current perturbation: a copy of the nominal model, scaled."""
        if fixed_base not in self._perturbed:
            nominal = self._world(fixed_base=fixed_base)
            m = copy.copy(nominal.model)  # mj_copyModel: the nominal model is never written
            for link, scale in self._mass_scale.items():
                b = m.body(link).id
                m.body_mass[b] *= scale
                m.body_inertia[b] *= scale
            if self._friction_scale is not None:
                feet = {m.body(f).id for f in self.description.feet}
                for g in range(m.ngeom):
                    if int(m.geom_bodyid[g]) in feet:
                        m.geom_friction[g, 0] *= self._friction_scale
                        m.geom_priority[g] = 1  # the foot's coefficient, not the larger of foot and floor
            world = _World(m, self.description)
            if self._mass_scale:
                mujoco.mj_setConst(m, world.data)  # inverse weights, subtree masses, mean inertia
            self._perturbed[fixed_base] = world
        return self._perturbed[fixed_base]

    # -- episode --------------------------------------------------------------------------------
    def reset(self, state: InitialState, *, velocity_joints: Sequence[str]) -> Observation:
        if self._closed:
            raise SimulationError("the MuJoCo robot was closed")
        q0 = np.asarray(state.q, dtype=float)
        if q0.shape != (len(self.joint_names),):
            raise SimulationError(f"initial q must have {len(self.joint_names)} entries, got shape {q0.shape}")
        pos = np.asarray(state.base_position, dtype=float)
        quat = np.asarray(state.base_quat_xyzw, dtype=float)
        if pos.shape != (3,) or quat.shape != (4,) or not np.all(np.isfinite(q0)) or not np.all(np.isfinite(pos)):
            raise SimulationError("initial base position must be 3 finite numbers and the quaternion 4 (x, y, z, w)")
        norm = np.linalg.norm(quat)
        if not np.isfinite(norm) or norm == 0:
            raise SimulationError(f"initial base quaternion {quat.tolist()} is not a rotation")
        wxyz = np.array([quat[3], quat[0], quat[1], quat[2]]) / norm
        vel = self.joint_indices(velocity_joints)

        self._fixed = bool(state.fixed_base)
        perturbed = bool(self._mass_scale) or self._friction_scale is not None
        w = self._perturbed_world(self._fixed) if perturbed else self._world(fixed_base=self._fixed)
        self._use(w)
        if self._push is not None:
            self._push_body = w.model.body(self._push.link).id
        m, d = w.model, w.data
        mujoco.mj_resetData(m, d)  # zero state, warm start, contacts and warning counters
        if self._fixed:
            m.body_pos[w.base_body] = pos
            m.body_quat[w.base_body] = wxyz
        else:
            d.qpos[0:3] = pos
            d.qpos[3:7] = wxyz
        d.qpos[w.qadr] = q0

        # every joint's servo reference starts at its reset angle; held joints keep command 0
        w_act = w.actadr
        d.act[w_act] = q0
        d.ctrl[w.act] = 0.0
        self._vel_act = w.act[vel]
        self._vel_actadr = w_act[vel]
        self._vel_qadr = w.qadr[vel]
        self._vel_limit = self.velocity_limits[vel]
        self._windup = self.effort_limits[vel] / self.servo_kp[vel]
        self._time = 0.0
        mujoco.mj_forward(m, d)  # kinematics and contacts of the initial state
        return self.observe()

    # -- control loop ---------------------------------------------------------------------------
    def apply(self, v: np.ndarray) -> None:
        self.data.ctrl[self._vel_act] = self.checked_command(v, self._vel_limit)

    def step(self) -> None:
        m, d, w = self.model, self.data, self._w
        # anti-windup: the reference leads the joint by at most the error that saturates the servo
        # (effort / kp); a blocked joint does not wind its reference up and spring back later
        q = w.qpos[self._vel_qadr]
        actadr, lead = self._vel_actadr, self._windup
        d.act[actadr] = clip(d.act[actadr], q - lead, q + lead)
        warnings = w.warnings
        before = warnings[_DIVERGENCE_SLICE].tolist()
        first = int(round(self._time / self.physics_dt))
        pushed = self._push_steps
        if pushed and first < pushed.stop and first + self.substeps > pushed.start:
            xfrc = d.xfrc_applied[self._push_body]
            for k in range(first, first + self.substeps):  # one mj_step per physics step in the push's period
                xfrc[:3] = self._push.force if k in pushed else 0.0  # type: ignore[union-attr]
                mujoco.mj_step(m, d)
            xfrc[:3] = 0.0
        else:
            mujoco.mj_step(m, d, nstep=self.substeps)
        t0 = self._time
        self._time += self.control_dt
        after = warnings[_DIVERGENCE_SLICE].tolist()
        # |qpos|, |qvel| < 1e10 unless MuJoCo warned (mjMAXVAL), so the sum is finite iff every entry is
        if after != before or not math.isfinite(_sum(w.qpos) + _sum(w.qvel)):
            after, before = (
                warnings[_DIVERGENCE_INDEX].tolist(),
                [before[i - _DIVERGENCE_SLICE.start] for i in _DIVERGENCE_INDEX],
            )
            names = [warning.name for warning, a, b in zip(_DIVERGENCE_WARNINGS, after, before) if a != b]
            raise SimulationError(
                f"MuJoCo simulation diverged between t={t0:.3f} s and t={self._time:.3f} s "
                f"({', '.join(names) or 'non-finite state'}; MuJoCo would have reset it silently)"
            )
        # mj_step leaves the kinematics of the state *before* its last step; recompute them for the
        # state reached, so that contacts and link_world_coms() describe it (no effect on the
        # dynamics: the next mj_step recomputes everything from qpos and qvel)
        mujoco.mj_kinematics(m, d)

    def observe(self) -> Observation:
        world = self._w
        qpos = world.qpos
        q = qpos[world.q_at]
        dq = world.qvel[world.dq_at]
        if world.q_at.__class__ is slice:
            q, dq = q.copy(), dq.copy()
        if self._fixed:
            pos = self.model.body_pos[world.base_body].copy()
            xyzw = self.model.body_quat[world.base_body][_XYZW]
        else:
            pos = qpos[0:3].copy()
            xyzw = qpos[_QPOS_XYZW]
        return Observation(self._time, q, dq, pos, xyzw, self._contacts())

    def block_loop(self, controller, targets: np.ndarray, n_steps: int, command: np.ndarray):
        """The compiled control loop (:mod:`lccfw.backends._mujoco_compiled`, needs numba) for a
        plain :class:`~lccfw.controllers.base.Controller` of the PID layer, alone or followed by the
        linear layer, driving the velocity joints of the last reset with no push acting; None for
        anything else, where numba is missing, and as ``LCCFW_COMPILED`` says
        (:func:`lccfw.backends._mujoco_compiled.offered`: by default from a process's 50th such
        episode on)."""
        if type(controller) is not Controller or self._push is not None or self._closed:
            return None
        layers = controller.layers
        kinds = tuple(type(layer) for layer in layers)
        if (
            kinds not in ((PIDLayer,), (PIDLayer, LinearLayer))
            or controller.n != self._vel_act.size
            or np.shape(targets) != (controller.n,)
        ):
            return None
        if not self._fixed_base_in_box():
            return None

        if not _mujoco_compiled.offered():
            return None
        return _mujoco_compiled.CompiledLoop(self, layers, targets, n_steps, command)

    def command_loop(self, n_steps: int, command: np.ndarray, *, configuration=None, rows=None):
        """The compiled loop (:meth:`block_loop`) applying the caller's commands, for the velocity
        joints of the last reset with no push acting; None where numba is missing and as
        ``LCCFW_COMPILED`` says (each call counts as an episode, see
        :func:`lccfw.backends._mujoco_compiled.offered`). See :meth:`Robot.command_loop` for
        ``configuration`` and ``rows`` (a floating base only)."""
        if (
            self._push is not None
            or self._closed
            or np.shape(command)[1:] != self._vel_act.shape
            or not self._fixed_base_in_box()
        ):
            return None
        if self._fixed and (configuration is not None or rows is not None):
            return None

        if not _mujoco_compiled.offered():
            return None
        return _mujoco_compiled.CompiledLoop(self, None, None, n_steps, command, configuration, rows)

    def _fixed_base_in_box(self) -> bool:
        """Whether a fixed base is inside check_state's box (the plain loop checks its place at
        every step, the compiled one only once: it never moves); True for a floating base."""
        if not self._fixed:
            return True
        x, y, z = self.model.body_pos[self._w.base_body].tolist()
        return (
            abs(x) <= DIVERGENCE_BOX_XY
            and abs(y) <= DIVERGENCE_BOX_XY
            and DIVERGENCE_BOX_Z[0] <= z <= DIVERGENCE_BOX_Z[1]
        )

    def _contacts(self) -> frozenset[str]:
        m, d, w = self.model, self.data, self._w
        dist = mujoco.mj_geomDistance
        near = np.less(w.geom_z, w.near_z, out=w.near).nonzero()[0].tolist()
        return frozenset(
            w.geom_link[g] for g in near if dist(m, d, g, w.floor, CONTACT_DISTANCE, w.fromto) < CONTACT_DISTANCE
        )

    def close(self) -> None:
        self._closed = True
        self._worlds.clear()
        self._perturbed.clear()

    # -- checks and diagnostics -----------------------------------------------------------------
    def model_info(self) -> ModelInfo:
        m, d, w = self.model, self.data, self._w
        jids = [m.joint(n).id for n in self.joint_names]
        names, masses, coms = self.link_world_coms()
        return ModelInfo(
            self.joint_names,
            m.jnt_range[jids, 0].copy(),
            m.jnt_range[jids, 1].copy(),
            m.actuator_forcerange[w.act, 1].copy(),
            d.xaxis[jids].copy(),  # world joint axes, from the last kinematics pass
            tuple(names),
            masses,
            coms,
        )

    def self_contacts(self, base_position, base_quat_xyzw, q) -> list[tuple[str, str, float]]:
        """The robot's own contacts (:meth:`Robot.self_contacts`) in the nominal free-base model,
        with the filters every episode runs with (parent/child bodies, bodies welded by fixed
        joints, ``[contact] exclude``; the fixed-base model's excludes match them), computed by
        ``mj_forward`` in a data of their own: the robot's state is untouched. Mesh geoms collide
        as their convex hulls. With every geom's margin 0, MuJoCo makes a contact only for shapes
        that touch; its ``dist`` is minus the penetration depth."""
        w = self._world(fixed_base=False)
        if self._probe is None:
            self._probe = mujoco.MjData(w.model)
        m, d = w.model, self._probe
        mujoco.mj_resetData(m, d)
        d.qpos[0:3] = base_position
        x, y, z, qw = np.asarray(base_quat_xyzw, dtype=float) / np.linalg.norm(base_quat_xyzw)
        d.qpos[3:7] = qw, x, y, z
        d.qpos[w.qadr] = q
        mujoco.mj_forward(m, d)
        deepest: dict[tuple[str, str], float] = {}
        for c in d.contact[: d.ncon]:
            if w.floor not in (c.geom1, c.geom2) and -c.dist > SELF_CONTACT_DEPTH:
                pair = tuple(sorted((w.geom_link[c.geom1], w.geom_link[c.geom2])))
                deepest[pair] = max(deepest.get(pair, 0.0), float(-c.dist))
        return [(a, b, depth) for (a, b), depth in sorted(deepest.items())]

    def contact_settings(self) -> dict[str, float]:
        """Sliding friction of each robot link (body with collision geoms) and of the floor."""
        m, w = self.model, self._w
        out = {w.geom_link[g]: float(m.geom_friction[g, 0]) for g in range(m.ngeom) if g != w.floor}
        out[FLOOR] = float(m.geom_friction[w.floor, 0])
        return out

    def link_world_coms(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        """Link (body) names, masses [kg] and world CoM positions [m] as MuJoCo sees them (for checks)."""
        m, d = self.model, self.data
        bodies = range(1, m.nbody)  # body 0 is the world
        names = [m.body(b).name for b in bodies]
        return names, m.body_mass[1:].copy(), d.xipos[1:].copy()
