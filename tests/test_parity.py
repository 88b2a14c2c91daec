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
