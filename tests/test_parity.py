import numpy as np
from typer.testing import CliRunner

from lccfw.cli import app
from lccfw.parity import model_infos, parity_checks


def test_pybullet_and_mujoco_read_the_urdf_like_pinocchio(description):
    infos = model_infos(description, ["pybullet", "mujoco"])
    checks = parity_checks(infos)
    assert [c.quantity for c in checks if not c.ok] == []
    assert abs(infos["pybullet"].total_mass - 6.97) < 1e-9 and abs(infos["mujoco"].total_mass - 6.97) < 1e-9
    assert infos["mujoco"].joint_names == infos["pybullet"].joint_names == description.joint_names


def test_a_disagreeing_engine_fails_the_check_it_disagrees_on(description):
    infos = model_infos(description, ["pybullet"])
    bad = infos["pybullet"]._replace(
        link_masses=infos["pybullet"].link_masses * np.r_[1.01, np.ones(len(infos["pybullet"].link_masses) - 1)],
        joint_axes_world=-infos["pybullet"].joint_axes_world,
    )
    failed = {c.quantity for c in parity_checks({"pinocchio": infos["pinocchio"], "fake": bad}) if not c.ok}
    assert failed == {"total mass [kg]", "per-link masses [kg]", "CoM standing [m]", "joint axes (world) [-]"}


def test_robots_check_command_prints_the_table_and_exits_zero():
    res = CliRunner().invoke(app, ["robots", "check"])
    assert res.exit_code == 0, res.output
    header = res.output.splitlines()[1].split()
    assert header[:4] == ["quantity", "pinocchio", "mujoco", "pybullet"]
    assert "total mass [kg]" in res.output and "FAIL" not in res.output


TINY_URDF = """<?xml version="1.0"?>
<robot name="tiny">
  <link name="base">
    <inertial><mass value="2.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision>
  </link>
  <link name="imu">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="imu_fixed" type="fixed"><parent link="base"/><child link="imu"/><origin xyz="0 0 0.05"/></joint>
  <link name="thigh">
    <inertial><origin xyz="0.01 0 -0.1" rpy="0.4 0.7 0.2"/><mass value="0.5"/><inertia ixx="0.002" iyy="0.003" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -0.1"/><geometry><box size="0.04 0.04 0.2"/></geometry></collision>
  </link>
  <joint name="hip" type="revolute"><parent link="base"/><child link="thigh"/><origin xyz="0 0 -0.05" rpy="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="5" velocity="6"/></joint>
  <link name="foot">
    <inertial><origin xyz="0.02 0 -0.01" rpy="1.0 0 0.5"/><mass value="0.3"/><inertia ixx="0.001" iyy="0.002" izz="0.0015" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.02 0 -0.01"/><geometry><box size="0.1 0.06 0.02"/></geometry></collision>
  </link>
  <joint name="knee" type="revolute"><parent link="thigh"/><child link="foot"/><origin xyz="0 0 -0.2" rpy="0.2 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="5" velocity="6"/></joint>
</robot>
"""


def test_rotated_inertial_frames_and_a_fixed_link_are_read_alike(tmp_path):
    """Two things humanoid25 does not have: link inertial frames rotated and offset from the link
    frame (PyBullet's joint axis is given in that inertial frame) and a massive link on a fixed joint
    (Pinocchio merges it into its parent's joint inertia, which must not count it twice)."""
    from lccfw.robot import load_description

    (tmp_path / "tiny.urdf").write_text(TINY_URDF)
    (tmp_path / "robot.toml").write_text(
        'name = "tiny"\nurdf = "tiny.urdf"\nbase_link = "base"\nfeet = ["foot"]\n'
        "[sole]\ncenter = [0.02, 0.0, -0.02]\nhalf_extents = [0.05, 0.03]\n[standing]\nbase_position = [0.0, 0.0, 0.3]\n"
    )
    description = load_description(tmp_path)
    infos = model_infos(description, ["pybullet", "mujoco"])
    assert [c.quantity for c in parity_checks(infos) if not c.ok] == []
    pin_info = infos["pinocchio"]
    masses = dict(zip(pin_info.link_names, pin_info.link_masses))
    assert masses == {"base": 2.0, "imu": 0.1, "thigh": 0.5, "foot": 0.3}
    # the hip axis y turned by the joint's 0.3 rad yaw, in the world frame
    np.testing.assert_allclose(infos["pybullet"].joint_axes_world[0], [-np.sin(0.3), np.cos(0.3), 0.0], atol=1e-9)
