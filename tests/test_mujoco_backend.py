"""The MuJoCo backend against the URDF, Pinocchio and the Robot contract (real MuJoCo, short runs)."""

import xml.etree.ElementTree as ET

import numpy as np
import pytest

mujoco = pytest.importorskip("mujoco")

from helpers import drive, suspended  # noqa: E402

from lccfw.backends.mujoco_ import MuJoCoOptions, MuJoCoRobot  # noqa: E402
from lccfw.core.exceptions import InvalidConfig, SimulationError  # noqa: E402
from lccfw.sim.kinematics import CenterOfMassModel  # noqa: E402
from lccfw.sim.robot import InitialState  # noqa: E402

TASK_JOINTS = ["back_roll", "left_hip_pitch", "left_knee_pitch"]


@pytest.fixture()
def robot(description):
    r = MuJoCoRobot(description, physics_dt=0.004, control_dt=0.032)
    yield r
    r.close()


def _urdf_inertials(description):
    out = {}
    for link in ET.parse(description.urdf).getroot().findall("link"):
        inertial = link.find("inertial")
        i = {k: float(v) for k, v in inertial.find("inertia").attrib.items()}
        inertia = np.array(
            [[i["ixx"], i["ixy"], i["ixz"]], [i["ixy"], i["iyy"], i["iyz"]], [i["ixz"], i["iyz"], i["izz"]]]
        )
        xyz = np.array([float(v) for v in inertial.find("origin").get("xyz").split()])
        out[link.get("name")] = (float(inertial.find("mass").get("value")), xyz, inertia)
    return out


def _quat_to_matrix(wxyz):
    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(wxyz, dtype=float))
    return mat.reshape(3, 3)


# -- the model is the URDF ------------------------------------------------------------------------
def test_masses_and_inertias_are_the_urdf_ones(robot, description):
    m = robot.model
    assert m.nbody - 1 == len(description.links) == 26
    total = float(m.body_mass[1:].sum())
    assert total == pytest.approx(CenterOfMassModel(description).total_mass, abs=1e-9)
    assert total == pytest.approx(6.97, abs=1e-9)  # the root link is not fused into the world
    for name, (mass, xyz, inertia) in _urdf_inertials(description).items():
        b = m.body(name).id
        assert m.body_mass[b] == pytest.approx(mass, abs=1e-12), name
        np.testing.assert_allclose(m.body_ipos[b], xyz, atol=1e-12, err_msg=name)
        rot = _quat_to_matrix(m.body_iquat[b])  # MuJoCo stores principal axes; rotate back
        np.testing.assert_allclose(rot @ np.diag(m.body_inertia[b]) @ rot.T, inertia, atol=1e-12, err_msg=name)
    n_collision = sum(len(link.findall("collision")) for link in ET.parse(description.urdf).getroot().findall("link"))
    assert m.ngeom == n_collision + 1  # visual geoms discarded, plus the floor


def test_joints_are_the_urdf_ones(robot, description):
    m = robot.model
    assert m.nq == 7 + 25 and m.nv == 6 + 25 and m.nu == 25
    hinge = [m.joint(i).name for i in range(m.njnt) if m.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE]
    assert tuple(hinge) == description.joint_names
    for _k, j in enumerate(description.joints):
        jid = m.joint(j.name).id
        np.testing.assert_allclose(m.jnt_axis[jid], j.axis, atol=1e-12, err_msg=j.name)
        np.testing.assert_allclose(m.jnt_range[jid], [j.lower, j.upper], atol=1e-12, err_msg=j.name)
        assert m.jnt_limited[jid]
        dof = m.jnt_dofadr[jid]
        assert m.dof_damping[dof] == pytest.approx(j.damping)  # 0.01 survives the import
        assert m.dof_frictionloss[dof] == 0.0
        assert m.dof_armature[dof] == 0.005  # derived from the 10 N m effort (robot.toml has no [actuator])
        a = m.actuator(j.name).id
        assert m.actuator_trnid[a, 0] == jid
        assert (m.actuator_gainprm[a, 0], m.actuator_biasprm[a, 1], m.actuator_biasprm[a, 2]) == (1000.0, -1000.0, -2.0)
        assert m.actuator_forcelimited[a]
        np.testing.assert_allclose(m.actuator_forcerange[a], [-j.effort, j.effort])
    assert m.opt.timestep == 0.004
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # every contact as stiff as MuJoCo integrates at the step: a time constant of 2 physics steps
    np.testing.assert_array_equal(m.geom_solref, [[0.008, 1.0]] * m.ngeom)
    np.testing.assert_allclose(m.opt.gravity, [0, 0, -9.81])


def test_every_geom_and_the_floor_get_the_robot_friction(robot, description, standing):
    robot.reset(standing, velocity_joints=[])
    settings = robot.contact_settings()
    assert settings.pop("floor") == pytest.approx(description.lateral_friction)  # MuJoCo takes the max
    assert set(settings) <= set(description.links) and "left_foot" in settings
    assert all(mu == pytest.approx(description.lateral_friction) for mu in settings.values())
    m = robot.model
    np.testing.assert_array_equal(m.geom_friction[:, 1:], 0.0)  # no torsional/rolling friction
    assert set(m.geom_condim) == {3}


# -- quaternions and the centre of mass ---------------------------------------------------------
def test_pinocchio_com_from_the_observation_equals_mujoco_body_coms(robot, description):
    rng = np.random.default_rng(3)
    lower = np.array([j.lower for j in description.joints])
    upper = np.array([j.upper for j in description.joints])
    q = rng.uniform(lower, upper)
    axis = np.array([0.3, -0.8, 0.5]) / np.linalg.norm([0.3, -0.8, 0.5])
    quat_xyzw = np.r_[np.sin(0.35) * axis, np.cos(0.35)]  # 0.7 rad about a skew axis
    obs = robot.reset(InitialState(np.array([0.1, -0.2, 1.0]), quat_xyzw, q), velocity_joints=[])
    np.testing.assert_allclose(obs.base_quat_xyzw, quat_xyzw, atol=1e-12)
    np.testing.assert_allclose(obs.q, q, atol=1e-12)
    names, masses, coms = robot.link_world_coms()
    mujoco_com = masses @ coms / masses.sum()
    pin = CenterOfMassModel(description)
    np.testing.assert_allclose(pin.com(obs.base_position, obs.base_quat_xyzw, obs.q), mujoco_com, atol=1e-9)
    per_link = pin.link_coms(obs.base_position, obs.base_quat_xyzw, obs.q)
    for name, com in zip(names, coms):
        np.testing.assert_allclose(per_link[name][1], com, atol=1e-9, err_msg=name)
    raw_wxyz = robot.data.qpos[3:7]  # MuJoCo's own order fed as if it were (x, y, z, w)
    wrong = pin.com(obs.base_position, raw_wxyz, obs.q)
    assert np.linalg.norm(wrong - mujoco_com) > 1e-2


# -- resets ---------------------------------------------------------------------------------------


def test_reset_puts_the_world_exactly_into_the_initial_state(robot, description, standing):
    drive(robot, standing, TASK_JOINTS, [[2.0, 2.0, 2.0]] * 5)
    obs = robot.reset(standing, velocity_joints=[])
    np.testing.assert_array_equal(obs.q, description.standing_q())
    np.testing.assert_array_equal(obs.dq, 0.0)
    np.testing.assert_array_equal(obs.base_position, description.standing_base_position)
    np.testing.assert_array_equal(obs.base_quat_xyzw, [0, 0, 0, 1.0])
    assert obs.time == 0.0
    assert obs.contacts == {"left_foot", "right_foot"}
    assert robot.data.time == 0.0 and not robot.data.qacc_warmstart.any()


# -- actuators --------------------------------------------------------------------------------------
@pytest.mark.parametrize("joint", TASK_JOINTS)
def test_positive_velocity_command_increases_the_joint_angle_at_the_commanded_rate(robot, description, joint):
    traj = drive(robot, suspended(description), [joint], [[0.5]] * 10)
    k = description.joint_names.index(joint)
    assert traj[-1, k] - description.standing_q()[k] == pytest.approx(0.5 * 0.32, rel=0.06)
    assert traj[-1, 25 + k] == pytest.approx(0.5, rel=0.1)  # kv = 10: error = gravity torque / kv (< 0.05 rad/s here)
    others = np.delete(traj[-1, :25], k)
    np.testing.assert_allclose(others, np.delete(description.standing_q(), k), atol=0.005)


def test_velocity_commands_are_clipped_to_the_urdf_velocity_limit(robot, description):
    robot.reset(suspended(description), velocity_joints=["left_knee_pitch"])
    robot.apply(np.array([50.0]))
    assert robot.data.ctrl[robot.model.actuator("left_knee_pitch").id] == 6.0
    traj = drive(robot, suspended(description), ["left_knee_pitch"], [[50.0]] * 3)
    k = description.joint_names.index("left_knee_pitch")
    # the reference ramps at the clipped 6 rad/s; the joint on its 1000 N m/rad spring rings about
    # that speed by the servo's own transient (6.034 rad/s at this sample, measured; 5.977 at kp 500)
    assert 0 < traj[-1, 25 + k] <= 6.0 * (1 + 1e-2)


def test_actuator_forces_never_exceed_the_torque_limit(robot, standing):
    robot.reset(standing, velocity_joints=TASK_JOINTS)
    m, d = robot.model, robot.data
    peak = 0.0
    for k in range(40):
        robot.apply(np.array([6.0, -6.0, 6.0]) * (-1) ** (k // 3))
        for _ in range(robot.substeps):  # every physics step, not only the last of each period
            mujoco.mj_step(m, d)
            peak = max(peak, np.abs(d.actuator_force).max())
            assert np.abs(d.qfrc_actuator[6:]).max() <= 10.0 + 1e-9
    assert peak == pytest.approx(10.0)  # the limit was reached, and never exceeded


# -- base -------------------------------------------------------------------------------------------
def test_fixed_base_stays_exactly_put(robot, description):
    start = suspended(description)
    traj = drive(robot, start, ["left_hip_pitch"], [[2.0]] * 20)
    np.testing.assert_array_equal(traj[:, 50:53], np.tile(start.base_position, (20, 1)))
    np.testing.assert_array_equal(traj[:, 53:57], np.tile(start.base_quat_xyzw, (20, 1)))
    np.testing.assert_array_equal(robot.data.xpos[robot.model.body("pelvis").id], start.base_position)
    assert traj[-1, 25 + description.joint_names.index("left_hip_pitch")] > 1.0  # it did move the leg


def test_fixed_base_placed_at_reset_equals_a_model_compiled_at_that_pose(robot, description):
    start = InitialState(
        np.array([0.2, -0.1, 0.4]),
        np.array([0.0, 0.0, np.sin(0.3), np.cos(0.3)]),
        description.standing_q(),
        fixed_base=True,
    )
    commands = [[1.5, -2.0, 3.0]] * 6
    ours = drive(robot, start, TASK_JOINTS, commands)
    spec = robot._spec(fixed_base=True)
    spec.body("pelvis").pos = start.base_position
    spec.body("pelvis").quat = [np.cos(0.3), 0.0, 0.0, np.sin(0.3)]
    m = spec.compile()
    d = mujoco.MjData(m)
    d.qpos[:] = description.standing_q()
    d.act[:] = description.standing_q()  # the servo references start at the reset angles
    idx = [description.joint_names.index(j) for j in TASK_JOINTS]
    lead = 10.0 / 1000.0  # anti-windup: effort / kp, once per control period
    for v in commands:
        d.act[idx] = np.clip(d.act[idx], d.qpos[idx] - lead, d.qpos[idx] + lead)
        d.ctrl[idx] = v
        mujoco.mj_step(m, d, nstep=robot.substeps)
    np.testing.assert_allclose(d.qpos, ours[-1, :25], atol=1e-12)
    np.testing.assert_allclose(d.qvel, ours[-1, 25:50], atol=1e-10)


# -- errors -----------------------------------------------------------------------------------------
@pytest.fixture()
def mujoco_warnings():
    """MuJoCo's default warning handler prints and appends to MUJOCO_LOG.TXT in the working directory."""
    caught = []
    mujoco.set_mju_user_warning(caught.append)
    yield caught
    mujoco.set_mju_user_warning(None)


@pytest.mark.parametrize(("qvel", "warning"), [(1e11, "BADQVEL"), (1e6, "BADQACC")])
def test_divergence_raises_instead_of_a_silent_reset(robot, standing, qvel, warning, mujoco_warnings):
    robot.reset(standing, velocity_joints=[])
    robot.step()
    robot.data.qvel[10] = qvel  # a blown-up state; MuJoCo would reset to qpos0 and carry on
    with pytest.raises(SimulationError, match=rf"diverged between t=0.032 s and t=0.064 s \(mjWARN_{warning}"):
        robot.step()
    assert mujoco_warnings  # MuJoCo did warn (and reset the state)
    obs = robot.reset(standing, velocity_joints=[])  # and a reset clears the warning counters
    assert all(w.number == 0 for w in robot.data.warning)
    robot.step()
    assert obs.contacts == {"left_foot", "right_foot"}


def test_options_and_versions(description):
    assert MuJoCoRobot.backend_name == "mujoco" and MuJoCoRobot.Options is MuJoCoOptions
    assert MuJoCoRobot.versions() == {"mujoco": mujoco.__version__}
    with pytest.raises(ValueError):
        MuJoCoOptions(integrator="rk45")
    with pytest.raises(InvalidConfig, match="whole multiple"):
        MuJoCoRobot(description, physics_dt=0.005, control_dt=0.032)
    r = MuJoCoRobot(
        description, physics_dt=0.004, control_dt=0.032, options=MuJoCoOptions(integrator="rk4", armature=0.0)
    )
    assert r.model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4 and not r.model.dof_armature.any()
    assert r.model.opt.cone == mujoco.mjtCone.mjCONE_PYRAMIDAL and r.model.opt.impratio == 1.0  # MuJoCo's defaults
    r = MuJoCoRobot(
        description, physics_dt=0.004, control_dt=0.032, options=MuJoCoOptions(cone="elliptic", impratio=10)
    )
    assert r.model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC and r.model.opt.impratio == 10.0
    for bad in ({"cone": "circular"}, {"impratio": 0}):
        with pytest.raises(ValueError):
            MuJoCoOptions(**bad)


def test_a_saturating_velocity_step_settles_without_a_limit_cycle(description):
    # A saturated actuator drops out of implicitfast's implicit damping (MuJoCo skips clamped
    # actuators in the velocity derivative), so its kv (v* - v) becomes explicit: once
    # kv * dt > ~2 * inertia the velocity flips sign every step. The default armature keeps the
    # light knee (shank + foot ~4e-3 kg m^2) on the stable side at kv = 10.
    def final_velocity(options):
        r = MuJoCoRobot(description, physics_dt=0.004, control_dt=0.032, options=options)
        traj = drive(r, suspended(description), ["left_knee_pitch"], [[6.0]] * 3)
        return traj[-1, 25 + description.joint_names.index("left_knee_pitch")]

    assert final_velocity(MuJoCoOptions()) == pytest.approx(6.0, rel=0.05)
    assert abs(final_velocity(MuJoCoOptions(armature=0.0)) - 6.0) > 1.0  # the trap the default avoids


def test_model_info_reports_the_urdf_limits_and_world_axes(robot, description, standing):
    robot.reset(
        InitialState(standing.base_position, np.array([0.0, 0.0, np.sin(0.5), np.cos(0.5)]), standing.q),
        velocity_joints=[],
    )
    info = robot.model_info()
    assert info.joint_names == description.joint_names
    np.testing.assert_allclose(info.joint_lower, [j.lower for j in description.joints])
    np.testing.assert_allclose(info.joint_upper, [j.upper for j in description.joints])
    np.testing.assert_allclose(info.joint_effort, [j.effort for j in description.joints])
    yaw = _quat_to_matrix(
        [np.cos(0.5), 0.0, 0.0, np.sin(0.5)]
    )  # 1 rad about z; arm/leg joints are at rest except shoulder roll
    k = description.joint_names.index("left_hip_pitch")
    np.testing.assert_allclose(info.joint_axes_world[k], yaw @ np.array(description.joints[k].axis), atol=1e-12)
    assert info.total_mass == pytest.approx(CenterOfMassModel(description).total_mass, abs=1e-9)
    assert set(info.link_names) == set(description.links)
