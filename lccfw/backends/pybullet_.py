"""PyBullet backend (with _pybullet_options, which imports pybullet, the only modules of lccfw that
use it).

Exact resets: PyBullet's saveState/restoreState does not restore the contact cache faithfully, and
joint resets alone leave the warm-started contact manifolds of the floor behind, so the same command
sequence after a reset can differ from the first run (measured: 4 of 11 episodes differed). The world
of each base mode (free, fixed) is therefore built once (resetSimulation, floor, robot: loading the
URDF is most of a reset) in a connection of its own and kept; every later reset puts the kept robot's
base and joints back and replaces the floor body, which drops every contact manifold with it.
Episodes are bit-identical to those of a freshly built world, in any order of episodes and modes
(tested), at about a tenth of the reset cost. A GUI connection rebuilds its world at every reset.

Perturbations (``Robot.perturb``) are written into the world at each reset that needs them, with
``changeDynamics``: every link's ``mass`` and ``localInertiaDiagonal`` (the principal inertias, so
the whole tensor scales), and the feet's ``lateralFriction`` (Bullet multiplies it with the floor's
1.0, so the foot/floor coefficient scales and no other contact changes). Returning to nominal writes
back the values read from the freshly built world, exactly. A push is ``applyExternalForce`` at the
link's centre of mass in every physics step of its window (Bullet clears external forces each step).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from math import isfinite

import numpy as np

from lccfw.backends import PYBULLET_MAX_JOINTS
from lccfw.backends._pybullet_options import (
    GRAVITY,
    BulletClient,
    PyBulletOptions,
    _silence_c_output,
    pybullet,
)
from lccfw.core.description import RobotDescription
from lccfw.core.exceptions import RenderError, SimulationError
from lccfw.sim.render import Camera, Pose, Renderer, Viewer
from lccfw.sim.robot import SELF_CONTACT_DEPTH, InitialState, ModelInfo, Observation, Push, Robot, clip

__all__ = ["PyBulletRobot", "PyBulletRenderer", "PyBulletViewer"]


class PyBulletRobot(Robot):
    """One humanoid on a flat floor in a headless PyBullet world (see :class:`lccfw.sim.robot.Robot`).

    Engine settings (documented with their reasons in the robot README):
    - URDF inertias are used as written (``URDF_USE_INERTIA_FROM_FILE``), not recomputed from
      collision shapes; PyBullet's default linear/angular damping of 0.04 is set to 0 on every link.
    - Self-collision on for every pair but parent/child, the pairs MuJoCo collides by default.
    - Floor friction 1.0 and link friction from ``robot.toml``: Bullet multiplies the two, so the
      foot/floor Coulomb coefficient is the robot's ``lateral_friction``.
    - Constraints solved exactly by default: Bullet's MLCP solver with Dantzig's pivoting method
      (``solver = "dantzig"``, globalCFM 1e-6) instead of the iterative sequential-impulse solver,
      whose unconverged iterations let loaded joints creep; it bounds each friction direction
      separately (a pyramid, as MuJoCo's default cone).
    - Velocity-commanded joints: a servo on an integrated velocity reference. The reference r
      integrates the command every physics step (``r += v* dt``, kept inside the joint range and
      at most ``servo_windup`` ahead of the joint); PyBullet's ``POSITION_CONTROL`` constraint
      drives the joint at ``v* + gain (r - q) / dt``, with force limit = URDF effort. A plain
      ``VELOCITY_CONTROL`` motor creeps under load (its iterative solution leaks and nothing
      corrects the position); the reference term corrects it. Held joints are the same servo
      with command 0: ``POSITION_CONTROL`` at their reset angle, same gain and force limit.
    """

    backend_name = "pybullet"
    Options = PyBulletOptions
    options: PyBulletOptions
    perturbations = frozenset({"mass", "friction", "push"})

    def __init__(
        self,
        description: RobotDescription,
        *,
        physics_dt: float,
        control_dt: float,
        options: PyBulletOptions | None = None,
        connection_mode: int = pybullet.DIRECT,
    ) -> None:
        super().__init__(description, physics_dt=physics_dt, control_dt=control_dt, options=options)
        lead = self.options.servo_windup
        #: every joint's anti-windup lead [rad] (URDF joint order): the option, else the robot servo's effort / kp
        self.servo_windup = np.array(
            [j.effort / description.servo(j.name).kp if lead is None else lead for j in description.joints]
        )
        self._lead = np.zeros(0)
        self._connection_mode = connection_mode
        with _silence_c_output():
            self._p = BulletClient(connection_mode=connection_mode)
        self._worlds: dict[bool, _KeptWorld] = {}
        self._body = -1
        self._time = 0.0
        self._vel_idx = np.zeros(0, dtype=int)
        self._vel_limit = np.zeros(0)
        self._v = self._ref = self._ref_lo = self._ref_hi = np.zeros(0)
        self._lower = np.array([j.lower for j in description.joints])
        self._upper = np.array([j.upper for j in description.joints])
        self._link_names: dict[int, str] = {}
        self._push: tuple[int, list[float]] | None = None
        # perturbations: what perturb() asked for, per base mode the world's nominal dynamics (link ->
        # mass, local inertia diagonal, lateral friction) and the key of what it holds now
        self._wanted: tuple = ((), None)
        self._scheduled: tuple[int, list[float], range] | None = None
        self._scheduled_push: Push | None = None
        self._nominal_dynamics: dict[bool, dict[int, tuple]] = {}
        self._applied: dict[bool, tuple] = {}

    @classmethod
    def versions(cls) -> dict[str, str]:
        from importlib.metadata import version

        return {"pybullet": version("pybullet"), "bullet_api": str(pybullet.getAPIVersion())}

    @classmethod
    def renderer(cls, description: RobotDescription, *, width: int, height: int) -> PyBulletRenderer:
        return PyBulletRenderer(description, width=width, height=height)

    @classmethod
    def viewer(cls, description: RobotDescription, *, camera: Camera) -> PyBulletViewer:
        return PyBulletViewer(description, camera=camera)

    # -- world construction -------------------------------------------------------------------
    def _world(self, state: InitialState) -> None:
        """Make the world of ``state``'s base mode current: built at its first use, then kept and
        given a new floor (see the module docstring)."""
        fixed = bool(state.fixed_base)
        if self._connection_mode != pybullet.DIRECT:
            self._build(state)
            self._record_nominal(fixed)
            return
        kept = self._worlds.get(fixed)
        if kept is None:
            if self._worlds:  # the other mode's world keeps the first connection
                with _silence_c_output():
                    self._p = BulletClient(connection_mode=self._connection_mode)
            self._build(state)
            self._worlds[fixed] = _KeptWorld.of(self)
            self._record_nominal(fixed)
            return
        kept.restore(self)
        p = self._p
        p.removeBody(self._floor)
        self._floor = kept.floor = p.createMultiBody(baseMass=0, baseCollisionShapeIndex=kept.floor_shape)
        p.changeDynamics(self._floor, -1, lateralFriction=1.0)

    def _build(self, state: InitialState) -> None:
        p = self._p
        p.resetSimulation()
        p.setGravity(0, 0, GRAVITY)
        p.setPhysicsEngineParameter(
            fixedTimeStep=self.physics_dt,
            numSubSteps=0,
            numSolverIterations=self.options.solver_iterations,
            deterministicOverlappingPairs=1,
            enableConeFriction=int(self.options.cone_friction),
            globalCFM=self.options.cfm,
        )
        if self.options.solver == "dantzig":
            with _silence_c_output():  # PyBullet prints "switched solver" on stdout
                p.setPhysicsEngineParameter(constraintSolverType=pybullet.CONSTRAINT_SOLVER_LCP_DANTZIG)
        floor_shape = p.createCollisionShape(pybullet.GEOM_PLANE)
        self._floor_shape = floor_shape
        self._floor = p.createMultiBody(baseMass=0, baseCollisionShapeIndex=floor_shape)
        p.changeDynamics(self._floor, -1, lateralFriction=1.0)
        try:
            self._body = p.loadURDF(
                str(self.description.urdf),
                basePosition=[0, 0, 0],
                useFixedBase=bool(state.fixed_base),
                flags=pybullet.URDF_USE_INERTIA_FROM_FILE
                | pybullet.URDF_USE_SELF_COLLISION
                | pybullet.URDF_USE_SELF_COLLISION_EXCLUDE_PARENT,
            )
        except pybullet.error as exc:
            raise SimulationError(f"PyBullet could not load {self.description.urdf}: {exc}") from exc
        body = self._body
        if (n := p.getNumJoints(body)) > PYBULLET_MAX_JOINTS:  # getJointStates would fail on every call
            raise SimulationError(
                f"PyBullet reads at most {PYBULLET_MAX_JOINTS} joints of a robot, {self.description.urdf.name} has {n} "
                "(fixed ones too): leave out massless frames without shapes (robots import does), or use --backend mujoco"
            )
        names = {}
        self._link_names = {-1: self.description.base_link}
        for i in range(p.getNumJoints(body)):
            info = p.getJointInfo(body, i)
            names[info[1].decode()] = i
            self._link_names[i] = info[12].decode()
        missing = [n for n in self.joint_names if n not in names]
        if missing:
            raise SimulationError(f"PyBullet's model of {self.description.urdf.name} lacks joints {missing}")
        self._idx = np.array([names[n] for n in self.joint_names], dtype=int)
        link_index = {name: k for k, name in self._link_names.items()}
        # PyBullet drops parent/child pairs only; links joined by fixed joints are one rigid body, as in
        # MuJoCo and Pinocchio: their pairs with that body's neighbours are dropped too (adjacent_pairs)
        direct = {frozenset((j.parent, j.child)) for j in self.description.joints}
        direct |= {frozenset(pair) for pair in self.description.fixed_parents.items()}
        rigid = [pair for pair in self.description.adjacent_pairs() if frozenset(pair) not in direct]
        for a, b in [*rigid, *self.description.contact_exclude]:  # and robot.toml [contact] exclude
            p.setCollisionFilterPair(body, body, link_index[a], link_index[b], enableCollision=0)
        # Separate calls: PyBullet ignores a whole changeDynamics call on a link (index >= 0) that also
        # passes linearDamping/angularDamping (they apply to the body as a whole)
        p.changeDynamics(body, -1, linearDamping=0.0, angularDamping=0.0)
        mu, own = self.description.lateral_friction, self.description.link_friction
        for link in range(-1, p.getNumJoints(body)):
            p.changeDynamics(body, link, lateralFriction=own.get(self._link_names[link], mu))
        info = p.getDynamicsInfo(body, -1)
        self._inertial_pos, self._inertial_orn = info[3], info[4]
        self._inertial_identity = np.allclose(info[3], 0) and np.allclose(info[4], [0, 0, 0, 1])

    # -- perturbations ------------------------------------------------------------------------
    def perturb(
        self,
        *,
        mass_scale: Mapping[str, float] | None = None,
        friction_scale: float | None = None,
        push: Push | None = None,
    ) -> None:
        masses, friction = self.checked_perturbation(mass_scale, friction_scale, push)
        self._wanted = (tuple(sorted(masses.items())), friction)
        self._scheduled_push = push

    def _record_nominal(self, fixed: bool) -> None:
        p, body = self._p, self._body
        self._nominal_dynamics[fixed] = {
            link: (info[0], tuple(info[2]), info[1])
            for link in range(-1, p.getNumJoints(body))
            for info in [p.getDynamicsInfo(body, link)]
        }
        self._applied[fixed] = ((), None)

    def _apply_perturbation(self, fixed: bool) -> None:
        """Write what perturb() asked for into the current world (nothing when it holds it already)."""
        if self._applied.get(fixed) == self._wanted:
            return
        p, body = self._p, self._body
        masses, friction = dict(self._wanted[0]), self._wanted[1]
        feet = set(self.description.feet)
        for link, (mass, inertia, mu) in self._nominal_dynamics[fixed].items():
            name = self._link_names[link]
            s = masses.get(name)
            if s is None:
                p.changeDynamics(body, link, mass=mass, localInertiaDiagonal=list(inertia))
            else:
                p.changeDynamics(body, link, mass=mass * s, localInertiaDiagonal=[i * s for i in inertia])
            if name in feet:
                p.changeDynamics(body, link, lateralFriction=mu if friction is None else mu * friction)
        self._applied[fixed] = self._wanted

    def reset(self, state: InitialState, *, velocity_joints: Sequence[str]) -> Observation:
        if self._p is None:
            raise SimulationError("the PyBullet robot was closed")
        self._world(state)
        self._apply_perturbation(bool(state.fixed_base))
        push = self._scheduled_push
        if push is None:
            self._scheduled = None
        else:
            target = next(k for k, n in self._link_names.items() if n == push.link)
            self._scheduled = (target, [float(f) for f in push.force], push.physics_steps(self.physics_dt))
        p, body = self._p, self._body
        q0 = np.asarray(state.q, dtype=float)
        if q0.shape != (len(self.joint_names),):
            raise SimulationError(f"initial q must have {len(self.joint_names)} entries, got shape {q0.shape}")
        pos, orn = self._link_to_inertial(state.base_position, state.base_quat_xyzw)
        p.resetBasePositionAndOrientation(body, pos, orn)
        p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])
        for k, j in enumerate(self._idx):
            p.resetJointState(body, int(j), float(q0[k]), 0.0)
        vel = self.joint_indices(velocity_joints)
        held = np.setdiff1d(np.arange(len(self.joint_names)), vel)
        self._vel_local = vel
        self._vel_idx = self._idx[vel]
        self._vel_limit = self.velocity_limits[vel]
        self._vel_force = self.effort_limits[vel].tolist()
        self._vel_ids = self._vel_idx.tolist()
        self._gains = [self.options.servo_position_gain] * vel.size
        self._lead = self.servo_windup[vel]
        self._ones = [1.0] * vel.size
        self._ref = q0[vel].copy()  # the servo references start at the reset angles
        self._ref_lo, self._ref_hi = self._lower[vel], self._upper[vel]
        if held.size:
            p.setJointMotorControlArray(
                body,
                self._idx[held].tolist(),
                pybullet.POSITION_CONTROL,
                targetPositions=q0[held].tolist(),
                targetVelocities=[0.0] * held.size,
                forces=self.effort_limits[held].tolist(),
                positionGains=[self.options.servo_position_gain] * held.size,
            )
        self._time = 0.0
        self.apply(np.zeros(vel.size))
        p.performCollisionDetection()  # so that the first observation reports the initial contacts
        return self.observe()

    # -- control loop ---------------------------------------------------------------------------
    def apply(self, v: np.ndarray) -> None:
        self._v = self.checked_command(v, self._vel_limit)

    def step(self) -> None:
        # The engine's functions take the client id directly: BulletClient's lookup (inspect.isbuiltin, a
        # functools.partial per call) costs about a short engine call, and this loop makes 17 per control step.
        cid = self._p._client
        body = self._body
        n = self._vel_idx.size
        if n:
            # anti-windup, once per control period: the reference leads the joint by at most servo_windup
            q = np.fromiter(
                (s[0] for s in pybullet.getJointStates(body, self._vel_ids, physicsClientId=cid)), dtype=float, count=n
            )
            lead = self._lead
            ref = clip(self._ref, q - lead, q + lead)
            v, dt = self._v, self.physics_dt
            velocities = v.tolist()
        first = int(round(self._time / self.physics_dt))
        scheduled = self._scheduled
        for k in range(first, first + self.substeps):
            if n:
                # target the reference at the start of the physics step, with v* as feed-forward:
                # the constraint's velocity is v* + gain (r - q) / dt, so a tracking joint moves at v*
                pybullet.setJointMotorControlArray(
                    body,
                    self._vel_ids,
                    pybullet.POSITION_CONTROL,
                    targetPositions=ref.tolist(),
                    targetVelocities=velocities,
                    forces=self._vel_force,
                    positionGains=self._gains,
                    velocityGains=self._ones,
                    physicsClientId=cid,
                )
                ref = clip(ref + v * dt, self._ref_lo, self._ref_hi)
            if self._push is not None:
                self._apply_push()
            if scheduled is not None and k in scheduled[2]:
                self._apply_push(scheduled[:2])
            pybullet.stepSimulation(physicsClientId=cid)
        self._push = None
        if n:
            self._ref = ref
        self._time += self.control_dt

    def observe(self) -> Observation:
        cid, body = self._p._client, self._body  # the engine called directly, as in step()
        states = pybullet.getJointStates(body, self._idx.tolist(), physicsClientId=cid)
        q = np.fromiter((s[0] for s in states), dtype=float, count=len(states))
        dq = np.fromiter((s[1] for s in states), dtype=float, count=len(states))
        pos, orn = pybullet.getBasePositionAndOrientation(body, physicsClientId=cid)
        if not self._inertial_identity:
            pos, orn = self._inertial_to_link(pos, orn)
        # a finite sum means every entry is finite; anything else gets the full test
        if not isfinite(float(q.sum()) + pos[0] + pos[1] + pos[2]) and not (
            np.all(np.isfinite(q)) and np.all(np.isfinite(pos))
        ):
            raise SimulationError(f"PyBullet state became non-finite at t={self._time:.3f} s")
        contacts = frozenset(
            self._link_names[c[3]]
            for c in pybullet.getContactPoints(bodyA=body, bodyB=self._floor, physicsClientId=cid)
        )
        return Observation(self._time, q, dq, np.asarray(pos), np.asarray(orn), contacts)

    def close(self) -> None:
        clients = {id(w.client): w.client for w in self._worlds.values()}
        if self._p is not None:
            clients[id(self._p)] = self._p
        for client in clients.values():
            try:
                client.disconnect()
            except pybullet.error:
                pass
        self._worlds.clear()
        self._p = None  # type: ignore[assignment]

    # -- helpers ----------------------------------------------------------------------------------
    def _link_to_inertial(self, pos: Sequence[float], orn: Sequence[float]) -> tuple:
        """PyBullet places the base by its inertial frame; lccfw speaks of the link frame."""
        return self._p.multiplyTransforms(list(pos), list(orn), self._inertial_pos, self._inertial_orn)

    def _inertial_to_link(self, pos: Sequence[float], orn: Sequence[float]) -> tuple:
        inv_pos, inv_orn = self._p.invertTransform(self._inertial_pos, self._inertial_orn)
        return self._p.multiplyTransforms(pos, orn, inv_pos, inv_orn)

    def model_info(self) -> ModelInfo:
        p, body = self._p, self._body
        lower, upper, effort, axes = [], [], [], []
        for j in self._idx:
            info = p.getJointInfo(body, int(j))
            lower.append(info[8])
            upper.append(info[9])
            effort.append(info[10])
            # jointAxis is in the child's inertial (CoM) frame, which PyBullet's multibody uses as
            # the link frame: rotate by that frame (index 1), not by the URDF link frame (index 5)
            orn = p.getLinkState(body, int(j), computeForwardKinematics=True)[1]
            rot = np.array(p.getMatrixFromQuaternion(orn)).reshape(3, 3)
            axes.append(rot @ np.asarray(info[13]))
        names, masses, coms = self.link_world_coms()
        return ModelInfo(
            self.joint_names,
            np.array(lower),
            np.array(upper),
            np.array(effort),
            np.array(axes),
            tuple(names),
            masses,
            coms,
        )

    def self_contacts(self, base_position, base_quat_xyzw, q) -> list[tuple[str, str, float]]:
        """The robot's own contacts (:meth:`Robot.self_contacts`) in the free-base world, with every episode's
        filters; a mesh collides as its convex hull grown by its margin. The robot then stands in that
        pose: :meth:`reset` before stepping again (tested to give the episode of a fresh robot)."""
        if self._p is None:
            raise SimulationError("the PyBullet robot was closed")
        q = np.asarray(q, dtype=float)
        quat = np.asarray(base_quat_xyzw, dtype=float)
        self._world(InitialState(np.asarray(base_position, dtype=float), quat, q))
        p, body = self._p, self._body
        p.resetBasePositionAndOrientation(body, *self._link_to_inertial(base_position, quat / np.linalg.norm(quat)))
        p.resetBaseVelocity(body, [0, 0, 0], [0, 0, 0])
        for k, j in enumerate(self._idx):
            p.resetJointState(body, int(j), float(q[k]), 0.0)
        p.performCollisionDetection()
        deepest: dict[tuple[str, str], float] = {}
        for c in p.getContactPoints(bodyA=body, bodyB=body):  # contactDistance (index 8) < 0: penetration
            if -c[8] > SELF_CONTACT_DEPTH:
                pair = tuple(sorted((self._link_names[c[3]], self._link_names[c[4]])))
                deepest[pair] = max(deepest.get(pair, 0.0), -c[8])
        return [(a, b, depth) for (a, b), depth in sorted(deepest.items())]

    def contact_settings(self) -> dict[str, float]:
        """Lateral friction of each robot link and of the floor, as PyBullet holds them."""
        p, body = self._p, self._body
        out = {self._link_names[link]: p.getDynamicsInfo(body, link)[1] for link in range(-1, p.getNumJoints(body))}
        out["floor"] = p.getDynamicsInfo(self._floor, -1)[1]
        return out

    def link_world_coms(self) -> tuple[list[str], np.ndarray, np.ndarray]:
        """Link names, masses [kg] and world CoM positions [m] as PyBullet sees them (for checks).

        PyBullet gives a fixed base zero mass, so compare with a free base."""
        p, body = self._p, self._body
        names, masses, coms = [], [], []
        for link in range(-1, p.getNumJoints(body)):
            masses.append(p.getDynamicsInfo(body, link)[0])
            names.append(self._link_names[link])
            if link == -1:
                coms.append(p.getBasePositionAndOrientation(body)[0])
            else:
                coms.append(p.getLinkState(body, link, computeForwardKinematics=True)[0])
        return names, np.array(masses), np.array(coms)

    def push(self, force: Sequence[float], *, link: str | None = None) -> None:
        """Apply a world-frame force [N] at a link's CoM during every physics step of the next
        :meth:`step` (a shove, for tests and demonstrations)."""
        target = -1 if link is None else next(k for k, n in self._link_names.items() if n == link)
        self._push = (target, [float(f) for f in force])

    def _apply_push(self, push: tuple[int, list[float]] | None = None) -> None:
        p, body = self._p, self._body
        target, force = push if push is not None else self._push  # type: ignore[misc]
        at = p.getBasePositionAndOrientation(body)[0] if target == -1 else p.getLinkState(body, target)[0]
        p.applyExternalForce(body, target, force, list(at), pybullet.WORLD_FRAME)


@dataclass
class _KeptWorld:
    """What :meth:`PyBulletRobot._build` made of one base mode's world (in its own connection)."""

    client: BulletClient
    body: int
    floor: int
    floor_shape: int
    idx: np.ndarray
    link_names: dict[int, str]
    inertial: tuple

    @classmethod
    def of(cls, r: PyBulletRobot) -> _KeptWorld:
        return cls(
            r._p,
            r._body,
            r._floor,
            r._floor_shape,
            r._idx,
            r._link_names,
            (r._inertial_pos, r._inertial_orn, r._inertial_identity),
        )

    def restore(self, r: PyBulletRobot) -> None:
        r._p, r._body, r._floor, r._floor_shape, r._idx, r._link_names = (
            self.client,
            self.body,
            self.floor,
            self.floor_shape,
            self.idx,
            self.link_names,
        )
        r._inertial_pos, r._inertial_orn, r._inertial_identity = self.inertial


# -- pictures ---------------------------------------------------------------------------------------
class _PosedWorld:
    """A PyBullet world (floor and robot, base fixed) whose robot is put into poses by hand."""

    def __init__(self, description: RobotDescription, connection_mode: int) -> None:
        self.robot = PyBulletRobot(description, physics_dt=0.004, control_dt=0.004, connection_mode=connection_mode)
        start = InitialState(
            description.standing_base_position,
            np.array([0.0, 0.0, 0.0, 1.0]),
            description.standing_q(),
            fixed_base=True,
        )
        self.robot._build(start)

    def place(self, pose: Pose) -> None:
        r = self.robot
        p, body = r._p, r._body
        pos, orn = r._link_to_inertial(
            np.asarray(pose.base_position, dtype=float), np.asarray(pose.base_quat_xyzw, dtype=float)
        )
        p.resetBasePositionAndOrientation(body, pos, orn)
        for k, j in enumerate(r._idx):
            p.resetJointState(body, int(j), float(pose.q[k]), 0.0)

    def close(self) -> None:
        self.robot.close()


class PyBulletRenderer(Renderer):
    """PyBullet's TinyRenderer (software, needs no OpenGL) drawing the URDF's visual shapes."""

    engine = "pybullet"

    def __init__(self, description: RobotDescription, *, width: int, height: int) -> None:
        super().__init__(width=width, height=height)
        self._world = _PosedWorld(description, pybullet.DIRECT)

    def render(self, pose: Pose, camera: Camera) -> np.ndarray:
        self._world.place(pose)
        view = camera.view_matrix().T.ravel().tolist()  # OpenGL matrices are column-major
        proj = camera.projection_matrix(self.width / self.height).T.ravel().tolist()
        _, _, rgb, _, _ = self._world.robot._p.getCameraImage(
            self.width,
            self.height,
            viewMatrix=view,
            projectionMatrix=proj,
            renderer=pybullet.ER_TINY_RENDERER,
            shadow=1,
            lightDirection=[2.0, -1.0, 3.0],
            flags=pybullet.ER_NO_SEGMENTATION_MASK,
        )
        return np.reshape(np.asarray(rgb, dtype=np.uint8), (self.height, self.width, 4))[:, :, :3].copy()

    def close(self) -> None:
        self._world.close()


class PyBulletViewer(Viewer):
    """PyBullet's OpenGL GUI window (needs a display: ``$DISPLAY``)."""

    def __init__(self, description: RobotDescription, *, camera: Camera) -> None:
        if not os.environ.get("DISPLAY"):
            raise RenderError(
                "no display: $DISPLAY is not set, so the PyBullet GUI cannot open a window "
                "(run it in a desktop session or with X forwarding; `lccfw render` makes images headless)"
            )
        try:
            self._world = _PosedWorld(description, pybullet.GUI)
        except pybullet.error as exc:
            raise RenderError(
                f"the PyBullet GUI could not open a window on display {os.environ['DISPLAY']}: {exc}"
            ) from None
        p = self._world.robot._p
        p.configureDebugVisualizer(pybullet.COV_ENABLE_GUI, 0)
        p.configureDebugVisualizer(pybullet.COV_ENABLE_SHADOWS, 0)  # costly on a software OpenGL
        # PyBullet's yaw 0 looks along +y (the eye on -y); lccfw's azimuth is the eye's direction
        p.resetDebugVisualizerCamera(
            camera.distance, camera.azimuth_deg + 90.0, -camera.elevation_deg, list(camera.target)
        )
        self._text = -1

    def show(self, pose: Pose, time: float) -> None:
        p = self._world.robot._p
        p.configureDebugVisualizer(pybullet.COV_ENABLE_RENDERING, 0)  # one redraw per pose, not per joint
        self._world.place(pose)
        p.configureDebugVisualizer(pybullet.COV_ENABLE_RENDERING, 1)
        position = [float(pose.base_position[0]), float(pose.base_position[1]), 0.65]
        self._text = p.addUserDebugText(
            f"t = {time:5.2f} s", position, textColorRGB=[0, 0, 0], replaceItemUniqueId=self._text
        )

    def is_running(self) -> bool:
        p = self._world.robot._p
        return p is not None and bool(p.isConnected())

    def close(self) -> None:
        with _silence_c_output():  # the GUI reports its threads stopping on stdout
            self._world.close()
