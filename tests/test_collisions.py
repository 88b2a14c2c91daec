"""Collisions as the engines see them: each engine's own contacts (Robot.self_contacts), in robots
check and in the import's draft, on a link whose mesh is concave: its convex hull, which the
engines collide, overlaps a neighbour that the mesh itself stays clear of."""

import json
import tomllib

import numpy as np
import pytest
import trimesh
from helpers import TINY_URDF
from typer.testing import CliRunner

from lccfw.analysis.collisions import (
    STANDING_POSE,
    TASK_MOTION_SAMPLES,
    EngineContact,
    engine_contacts,
    exclusion_lines,
    task_poses,
)
from lccfw.analysis.parity import model_problems
from lccfw.backends.mujoco_ import MuJoCoRobot
from lccfw.backends.pybullet_ import PyBulletRobot
from lccfw.cli import app
from lccfw.core.description import load_description
from lccfw.sim.robot import SELF_CONTACT_DEPTH, InitialState

ENGINES = (MuJoCoRobot, PyBulletRobot)
LEVEL = np.array([0.0, 0.0, 0.0, 1.0])
#: the tool box's overlap with the L's convex hull at wrist = 0 [m]: the box (side 30 mm, centred at
#: x = z = 60 mm) reaches 45 mm down x + z = 90 mm into the hull's slanted face x + z = 120 mm,
#: (120 - 90) / sqrt(2) mm deep; the L itself (two 20 mm bars along x and z) is 35 mm away
HULL_DEPTH = 0.030 / np.sqrt(2)
#: PyBullet collides a mesh as its convex hull grown by a collision margin of 1 mm (measured: 1.0 mm
#: deeper on a face normal to an axis, 0.59 mm on the L's slanted face)
PYBULLET_MESH_MARGIN = 0.001

LINKS = """
  <link name="arm">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><mesh filename="meshes/ell.stl"/></geometry></collision>
  </link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="arm"/><origin xyz="0 0.3 0"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="5" velocity="6"/></joint>
  <link name="tool">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 -0.1 0"/><geometry><box size="0.03 0.03 0.03"/></geometry></collision>
  </link>
  <joint name="wrist" type="revolute"><parent link="base"/><child link="tool"/><origin xyz="0.06 0.4 0.06"/>
    <axis xyz="0 0 1"/><limit lower="-1.5" upper="1.5" effort="5" velocity="6"/></joint>
</robot>
"""


def ell_robot(folder, *, standing="{}", extra=""):
    """The tiny robot with two more links on the base, side by side at y = 0.3 m: ``arm``, an L of
    two 20 mm bars (a concave mesh, in the xz plane of its frame), and ``tool``, a 30 mm box on the
    vertical ``wrist`` joint that swings it into the L's notch at wrist = 0 (and 0.1 m out at 1 rad)."""
    flat = TINY_URDF.replace('<origin xyz="0 0 -0.2" rpy="0.2 0 0"/>', '<origin xyz="0 0 -0.2" rpy="0 0 0"/>')
    (folder / "meshes").mkdir(parents=True)
    bars = [
        trimesh.creation.box(bounds=b) for b in ([[0, -0.02, 0], [0.1, 0.02, 0.02]], [[0, -0.02, 0], [0.02, 0.02, 0.1]])
    ]
    trimesh.util.concatenate(bars).export(folder / "meshes" / "ell.stl")
    (folder / "tiny.urdf").write_text(flat.replace("</robot>\n", LINKS))
    (folder / "robot.toml").write_text(
        'name = "tiny"\nurdf = "tiny.urdf"\nbase_link = "base"\nfeet = ["foot"]\n'
        "[sole]\ncenter = [0.02, 0.0, -0.02]\nhalf_extents = [0.05, 0.03]\n"
        f"[standing]\nbase_position = [0.0, 0.0, 0.27]\njoints = {standing}\n{extra}"
    )
    return folder


#: the wrist swinging the tool from outside the L's hull (standing) into its notch (the set point)
MOTION = '[task]\njoints = ["wrist"]\nsetpoints = [0.0]\nlifted_foot = "foot"\nsuspended_joints = []\n'


def contacts_of(description, q=None):
    return {
        cls.backend_name: cls(description, physics_dt=0.004, control_dt=0.032).self_contacts(
            description.standing_base_position, LEVEL, description.standing_q() if q is None else q
        )
        for cls in ENGINES
    }


def test_each_engine_collides_the_convex_hull_of_a_concave_mesh_which_pinocchio_does_not(tmp_path):
    d = load_description(ell_robot(tmp_path / "ell"))
    assert model_problems(d) == []  # the URDF's shapes are 35 mm apart
    found = contacts_of(d)
    assert [(a, b) for a, b, _ in found["mujoco"]] == [("arm", "tool")] == [(a, b) for a, b, _ in found["pybullet"]]
    assert found["mujoco"][0][2] == pytest.approx(HULL_DEPTH, abs=1e-4)
    assert HULL_DEPTH + 1e-4 < found["pybullet"][0][2] <= HULL_DEPTH + PYBULLET_MESH_MARGIN
    # swung out, the box is clear of the hull (the base and the other links never touch)
    q = d.standing_q()
    q[d.joint_names.index("wrist")] = 1.0
    assert contacts_of(d, q) == {"mujoco": [], "pybullet": []}


def test_two_overlapping_boxes_have_the_same_depth_in_both_engines_and_an_exclusion_removes_them(tmp_path):
    bumper = '<collision><origin xyz="0 0 0.2"/><geometry><box size="0.03 0.03 0.1"/></geometry></collision>'
    folder = ell_robot(tmp_path / "bumper", standing="{ wrist = 1.0 }")
    urdf = folder / "tiny.urdf"
    urdf.write_text(
        urdf.read_text().replace(
            '<collision><origin xyz="0.02 0 -0.01"/>', bumper + '<collision><origin xyz="0.02 0 -0.01"/>'
        )
    )
    # the foot's bumper reaches 50 mm up into the 0.1 m base box (the base spans z = -50 .. 50 mm, the bumper's top is at 0)
    assert contacts_of(load_description(folder)) == {
        "mujoco": [("base", "foot", pytest.approx(0.05, abs=1e-9))],
        "pybullet": [("base", "foot", pytest.approx(0.05, abs=1e-9))],
    }
    (folder / "robot.toml").write_text(
        (folder / "robot.toml").read_text() + '[contact]\nexclude = [["foot", "base"]]\n'
    )
    assert contacts_of(load_description(folder)) == {"mujoco": [], "pybullet": []}


def test_a_pair_the_task_motion_brings_together_is_found_at_its_first_pose_with_its_largest_depth(tmp_path):
    d = load_description(ell_robot(tmp_path / "ell", standing="{ wrist = 1.0 }", extra=MOTION))
    poses = task_poses(d, ["wrist"], [0.0])
    wrist = d.joint_names.index("wrist")
    assert list(poses)[0] == STANDING_POSE and len(poses) == TASK_MOTION_SAMPLES + 1
    assert [round(float(q[wrist]), 9) for q in poses.values()] == [round(1.0 - k / 10, 9) for k in range(11)]
    assert task_poses(d, ["no_such_joint"], [0.0]).keys() == {STANDING_POSE}
    contacts, notes = engine_contacts(d, ["mujoco", "pybullet"], poses)
    assert notes == [] and [(c.engine, c.links) for c in contacts] == [
        ("mujoco", ("arm", "tool")),
        ("pybullet", ("arm", "tool")),
    ]
    # the deepest is at the set point; the first pose in contact is the first at which some engine sees it
    by_engine = {c.engine: c for c in contacts}
    assert by_engine["mujoco"].depth_m == pytest.approx(HULL_DEPTH, abs=1e-4)
    first = {
        engine: next(label for label, q in poses.items() if contacts_of(d, q)[engine])
        for engine in ("mujoco", "pybullet")
    }
    assert {e: c.pose for e, c in by_engine.items()} == first
    assert all(p.startswith("task motion, ") for p in first.values()), first


def test_robots_check_fails_on_each_engines_contacts_and_ends_with_the_exclusion_to_paste(tmp_path):
    folder = ell_robot(tmp_path / "ell")
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(folder)])
    assert res.exit_code == 1, res.output
    problems = [line for line in res.output.splitlines() if line.startswith("problem: ")]
    depths = {e: f"{found[0][2] * 1000:.1f}" for e, found in contacts_of(load_description(folder)).items()}
    assert depths["mujoco"] == f"{HULL_DEPTH * 1000:.1f}"
    assert problems == [
        f"problem: {engine}: links arm and tool overlap by up to {depths[engine]} mm, first at the standing pose "
        "(the engine pushes them apart from the first step)"
        for engine in ("mujoco", "pybullet")
    ]
    stdout = res.stdout.splitlines()
    assert stdout[-4:] == [
        "[contact]",
        "exclude = [",
        f'  ["arm", "tool"],  # mujoco {depths["mujoco"]} mm, pybullet {depths["pybullet"]} mm at the standing pose',
        "]",
    ]
    assert "pass through each other in every engine" in stdout[-5]
    doc = json.loads(CliRunner().invoke(app, ["robots", "check", "--robot", str(folder), "--format", "json"]).stdout)
    assert [(c["engine"], c["links"], c["pose"]) for c in doc["contacts"]] == [
        ("mujoco", ["arm", "tool"], STANDING_POSE),
        ("pybullet", ["arm", "tool"], STANDING_POSE),
    ]
    assert doc["contacts"][0]["depth_m"] == pytest.approx(HULL_DEPTH, abs=1e-4) and doc["failed"] == ["robot model"]
    # pasted, the lines make the check pass
    (folder / "robot.toml").write_text((folder / "robot.toml").read_text() + "\n".join(stdout[-4:]) + "\n")
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(folder), "--format", "json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["contacts"] == [], res.output


def test_robots_check_says_a_contact_along_the_task_motion_locks_a_joint(tmp_path):
    folder = ell_robot(tmp_path / "ell", standing="{ wrist = 1.0 }", extra=MOTION)
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(folder), "--backend", "mujoco"])
    assert res.exit_code == 1
    (problem,) = [line for line in res.output.splitlines() if line.startswith("problem: ")]
    assert problem.startswith("problem: mujoco: links arm and tool overlap by up to ") and problem.endswith(
        " of the way to the set points (locks a joint on the way to the set points)"
    ), problem
    assert ", first at the task motion, " in problem


def test_the_import_drafts_an_active_exclusion_of_every_pair_and_the_check_then_passes(tmp_path):
    source = ell_robot(tmp_path / "vendor")
    res = CliRunner().invoke(app, ["robots", "import", str(source / "tiny.urdf"), "--out", str(tmp_path / "robot")])
    assert res.exit_code == 0, res.output
    warned = [line for line in res.output.splitlines() if line.startswith("  - links arm and tool are in contact (")]
    assert len(warned) == 1 and "pass through each other" in warned[0], res.output
    toml = (tmp_path / "robot" / "robot.toml").read_text()
    assert tomllib.loads(toml)["contact"]["exclude"] == [["arm", "tool"]]
    assert f'  ["arm", "tool"],  # mujoco {HULL_DEPTH * 1000:.1f} mm, pybullet ' in toml
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(tmp_path / "robot"), "--format", "json"])
    doc = json.loads(res.stdout)
    assert res.exit_code == 0 and doc["contacts"] == [] and doc["problems"] == [], res.output


def test_exclusion_lines_merge_the_engines_of_a_pair_and_name_each_pose_where_they_differ():
    contacts = [
        EngineContact("mujoco", "l_hip", "torso", 0.0123, STANDING_POSE),
        EngineContact("pybullet", "l_hip", "torso", 0.0081, STANDING_POSE),
        EngineContact("mujoco", "arm", "hip", 0.002, "task motion, 6/10 of the way to the set points"),
        EngineContact("pybullet", "arm", "hip", 0.004, "task motion, 5/10 of the way to the set points"),
        EngineContact("pinocchio", "arm", "hip", 0.0, "task motion, 7/10 of the way to the set points"),
    ]
    assert exclusion_lines(contacts) == [
        '  ["arm", "hip"],  # mujoco 2.0 mm at the task motion, 6/10 of the way to the set points; '
        "pybullet 4.0 mm at the task motion, 5/10 of the way to the set points; "
        "pinocchio (URDF shapes) in contact at the task motion, 7/10 of the way to the set points",
        '  ["l_hip", "torso"],  # mujoco 12.3 mm, pybullet 8.1 mm at the standing pose',
    ]


def test_an_engine_without_self_contacts_is_said_not_checked(tmp_path):
    import lccfw
    from lccfw.core.plugins import get_plugin_manager, get_registry, reset
    from lccfw.sim.robot import Robot

    class Blind(MuJoCoRobot):
        backend_name = "blind"
        self_contacts = Robot.self_contacts

    class Plugin:
        @lccfw.hookimpl
        def lccfw_register_backends(self):
            return {"blind": Blind}

    reset()
    try:
        get_plugin_manager().register(Plugin(), name="blind-plugin")
        get_registry.cache_clear()
        d = load_description(ell_robot(tmp_path / "ell"))
        contacts, notes = engine_contacts(d, ["blind", "mujoco"], task_poses(d, [], []))
        assert notes == ["contacts not checked on blind: its backend does not report them (Robot.self_contacts)"]
        assert [c.engine for c in contacts] == ["mujoco"]
    finally:
        reset()


@pytest.mark.parametrize("cls", ENGINES, ids=lambda c: c.backend_name)
def test_an_episode_after_self_contacts_and_a_reset_is_that_of_a_fresh_robot(tmp_path, cls):
    # standing apart (PyBullet's warm-started contacts of links touching at a reset would carry over)
    d = load_description(ell_robot(tmp_path / "ell", standing="{ wrist = 1.0 }"))
    start = InitialState(d.standing_base_position.copy(), LEVEL.copy(), d.standing_q())
    touching = d.standing_q()
    touching[d.joint_names.index("wrist")] = 0.0
    commands = 0.3 * np.sin(np.arange(8)[:, None] + np.arange(2)[None, :])

    def episode(robot):
        robot.reset(start, velocity_joints=["hip", "knee"])
        out = []
        for v in commands:
            robot.apply(v)
            robot.step()
            obs = robot.observe()
            out.append(np.concatenate([obs.q, obs.dq, obs.base_position, obs.base_quat_xyzw]))
        return np.array(out)

    with cls(d, physics_dt=0.004, control_dt=0.032) as fresh:
        expected = episode(fresh)
    with cls(d, physics_dt=0.004, control_dt=0.032) as robot:
        episode(robot)
        assert robot.self_contacts(start.base_position, LEVEL, touching)  # the arm and the tool overlap
        np.testing.assert_array_equal(episode(robot), expected)


@pytest.mark.parametrize("robot", ["humanoid25", "mini13"])
def test_the_projects_robots_have_no_engine_contacts_standing_or_along_the_task_motion(robot):
    from lccfw.core.config_load import load_config

    d = load_description(robot)
    task = load_config(None, [], cli={"robot": robot}).task
    poses = task_poses(d, task.joints, task.setpoints)
    assert len(poses) == TASK_MOTION_SAMPLES + 1
    assert engine_contacts(d, ["mujoco", "pybullet"], poses) == ([], [])


@pytest.mark.parametrize("overlap, found", [(0.00005, False), (0.0002, True)])
def test_a_contact_is_a_penetration_deeper_than_a_tenth_of_a_millimetre(tmp_path, overlap, found):
    # the foot's 0.1 m bumper box, centred at height c in the foot frame, reaches c - 0.15 m into the base box
    bumper = (
        f'<collision><origin xyz="0 0 {0.15 + overlap}"/><geometry><box size="0.03 0.03 0.1"/></geometry></collision>'
    )
    folder = ell_robot(tmp_path / "bumper", standing="{ wrist = 1.0 }")
    urdf = folder / "tiny.urdf"
    urdf.write_text(
        urdf.read_text().replace(
            '<collision><origin xyz="0.02 0 -0.01"/>', bumper + '<collision><origin xyz="0.02 0 -0.01"/>'
        )
    )
    assert SELF_CONTACT_DEPTH == 1e-4
    expected = [("base", "foot", pytest.approx(overlap, abs=1e-6))] if found else []
    assert contacts_of(load_description(folder)) == {"mujoco": expected, "pybullet": expected}
