import json

import numpy as np
import pytest
from helpers import TINY_URDF, tiny_robot
from typer.testing import CliRunner

from lccfw.analysis.parity import model_infos, parity_checks
from lccfw.cli import app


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


def test_rotated_inertial_frames_and_a_fixed_link_are_read_alike(tmp_path):
    """Two things humanoid25 does not have: link inertial frames rotated and offset from the link
    frame (PyBullet's joint axis is given in that inertial frame) and a massive link on a fixed joint
    (Pinocchio merges it into its parent's joint inertia, which must not count it twice)."""
    from lccfw.core.description import load_description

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


BUMPER = (  # a box on the foot reaching up into the base: base and foot (not parent and child) overlap
    '<collision><origin xyz="0.02 0 -0.01"/>',
    '<collision><origin xyz="0 0 0.2"/><geometry><box size="0.03 0.03 0.1"/></geometry></collision>\n    <collision><origin xyz="0.02 0 -0.01"/>',
)


def test_model_problems_of_humanoid25_and_of_a_sound_robot(tmp_path):
    from lccfw.analysis.parity import model_problems
    from lccfw.core.description import load_description

    assert (
        model_problems(
            load_description("humanoid25"), ["back_roll", "left_hip_pitch", "left_knee_pitch"], [0.4, 1.5, 1.5]
        )
        == []
    )
    assert model_problems(load_description(tiny_robot(tmp_path / "tiny")), ["hip"], [0.5]) == []


def test_a_point_mass_on_a_fixed_joint_is_no_problem_and_the_engines_agree_on_it(tmp_path):
    """TALOS's tool frames: a mass with a zero inertia, welded to its parent, adds to the parent's."""
    from lccfw.analysis.parity import model_infos, model_problems, parity_checks
    from lccfw.core.description import load_description

    folder = tiny_robot(tmp_path / "tiny")
    urdf = folder / "tiny.urdf"
    urdf.write_text(urdf.read_text().replace('ixx="1e-4" iyy="1e-4" izz="1e-4"', 'ixx="0" iyy="0" izz="0"'))
    assert 'ixx="0" iyy="0" izz="0"' in urdf.read_text()  # the fixed 'imu' link of the tiny robot
    description = load_description(folder)
    assert model_problems(description, ["hip"], [0.5]) == []
    assert all(c.ok for c in parity_checks(model_infos(description, ["mujoco", "pybullet"])))


@pytest.mark.parametrize(
    "edit, toml, expected",
    [
        (
            lambda u: u.replace(
                '<inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>',
                "",
            ),
            {},
            "link 'imu' of tiny.urdf has no <inertial> mass (PyBullet would give it 1 kg, fixed joint or not; "
            'a massless frame takes <mass value="0"/> and a zero <inertia>)',
        ),
        (
            lambda u: u.replace('ixx="0.002" iyy="0.003"', 'ixx="0" iyy="0.003"'),
            {},
            "link 'thigh' of tiny.urdf has no positive <inertia> diagonal",
        ),
        (
            lambda u: u.replace(
                '<limit lower="-1" upper="1" effort="5" velocity="6"/></joint>\n  <link name="foot">',
                '</joint>\n  <link name="foot">',
            ),
            {},
            "joint 'hip' of tiny.urdf has no <limit>: its motor would have 0 N m",
        ),
        (
            lambda u: u.replace('effort="5"', 'effort="1000"', 1),
            {},
            "joint 'hip' of tiny.urdf has effort limit 1000 N m, a placeholder",
        ),
        (
            lambda u: u.replace('velocity="6"', 'velocity="0"', 1),
            {},
            "joint 'hip' of tiny.urdf has velocity limit 0 rad/s",
        ),
        (None, {"base_link": '"pelvis"'}, "base_link 'pelvis' of robot.toml is not a link of tiny.urdf"),
        (
            None,
            {"base_position": "[0.0, 0.0, 0.0]"},
            "the foot sole is at z = -0.2700 .. -0.2700 m at the standing pose, not on the floor",
        ),
        (lambda u: u.replace(*BUMPER), {}, "links base and foot are in contact (distance"),
    ],
    ids=["massless", "no-inertia", "no-limit", "placeholder-effort", "zero-velocity", "base-link", "buried", "overlap"],
)
def test_model_problems_name_the_file_and_what_is_wrong(tmp_path, edit, toml, expected):
    from lccfw.analysis.parity import model_problems
    from lccfw.core.description import load_description

    problems = model_problems(load_description(tiny_robot(tmp_path / "tiny", edit, **toml)), ["hip"], [0.5])
    assert problems[0].startswith(expected), problems
    if "no <limit>" in expected:  # not a valid URDF for urdfdom either
        assert (
            len(problems) == 2
            and problems[1].startswith("Pinocchio cannot read ")
            and problems[1].endswith(
                "tiny.urdf does not contain a valid URDF model (urdfdom's reason is printed above)"
            )
        )
    else:
        assert len(problems) == 1, problems


def test_robots_check_fails_on_a_problem_with_one_line_each(tmp_path):
    folder = tiny_robot(tmp_path / "tiny", lambda u: u.replace('effort="5"', 'effort="10000"'))
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(folder), "--format", "text"])
    assert res.exit_code == 1
    problems = [line for line in res.output.splitlines() if line.startswith("problem: ")]
    assert len(problems) == 2 and all("a placeholder" in p for p in problems), res.output
    assert "Error: 2 problem(s) in the robot files (the 'problem:' lines)" in res.output
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(folder), "--format", "json"])
    doc = json.loads(res.stdout)
    assert res.exit_code == 1 and len(doc["problems"]) == 2 and doc["failed"] == ["robot model"]


def test_robots_check_behaviour_takes_the_robots_task_joints(tmp_path):
    folder = tiny_robot(
        tmp_path / "tiny", task='joints = ["hip"]\nsetpoints = [0.5]\nlifted_foot = "foot"\nsuspended_joints = []'
    )
    res = CliRunner().invoke(
        app, ["robots", "check", "--robot", str(folder), "--behaviour", "--backend", "mujoco", "--format", "json"]
    )
    doc = json.loads(res.stdout)
    assert doc["problems"] == [] and set(doc["behaviour"]["hold_drift_rad"]["mujoco"]["standing"]) >= {"hip"}
    assert "left_hip_pitch" not in res.stdout


def test_contact_exclude_pairs_apply_in_every_engine_and_in_the_check(tmp_path):
    import mujoco

    from lccfw.analysis.parity import model_problems
    from lccfw.backends.mujoco_ import MuJoCoRobot
    from lccfw.backends.pybullet_ import PyBulletRobot
    from lccfw.core.description import load_description
    from lccfw.sim.robot import InitialState

    def contacts(description):
        """Base-foot contacts of each engine after one control step from the standing pose."""
        out = {}
        state = InitialState(
            description.standing_base_position.copy(), np.array([0.0, 0.0, 0.0, 1.0]), description.standing_q()
        )
        for cls in (PyBulletRobot, MuJoCoRobot):
            with cls(description, physics_dt=0.004, control_dt=0.032) as robot:
                robot.reset(state, velocity_joints=[])
                robot.step()
                if cls is PyBulletRobot:
                    p, body = robot._p, robot._body  # base is link -1, foot link 2; a pair is reported in either order
                    out["pybullet"] = len(p.getContactPoints(body, body, -1, 2)) + len(
                        p.getContactPoints(body, body, 2, -1)
                    )
                else:
                    m, d = robot.model, robot.data
                    base, foot = (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("base", "foot"))
                    out["mujoco"] = sum(
                        {m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]} == {base, foot} for c in d.contact[: d.ncon]
                    )
        return out

    plain = load_description(tiny_robot(tmp_path / "plain", lambda u: u.replace(*BUMPER)))
    assert model_problems(plain)[0].startswith("links base and foot are in contact")
    assert all(n > 0 for n in contacts(plain).values()), contacts(plain)
    excluded = load_description(
        tiny_robot(tmp_path / "excluded", lambda u: u.replace(*BUMPER), contact='exclude = [["foot", "base"]]')
    )
    assert excluded.contact_exclude == (("foot", "base"),)
    assert model_problems(excluded) == []
    assert contacts(excluded) == {"pybullet": 0, "mujoco": 0}


def test_per_link_friction_is_the_link_floor_coefficient_in_both_engines(tmp_path):
    from lccfw.backends._mujoco_constants import FLOOR
    from lccfw.backends.mujoco_ import MuJoCoRobot
    from lccfw.backends.pybullet_ import PyBulletRobot
    from lccfw.core.description import load_description
    from lccfw.sim.robot import InitialState

    d = load_description(tiny_robot(tmp_path / "tiny", contact="lateral_friction = 0.8\nfriction = { foot = 0.5 }"))
    assert d.link_friction == {"foot": 0.5}
    state = InitialState(d.standing_base_position.copy(), np.array([0.0, 0.0, 0.0, 1.0]), d.standing_q())
    with PyBulletRobot(d, physics_dt=0.004, control_dt=0.032) as robot:
        robot.reset(state, velocity_joints=[])
        settings = robot.contact_settings()
        assert (settings["foot"] * settings["floor"], settings["thigh"] * settings["floor"]) == (
            0.5,
            0.8,
        )  # Bullet multiplies the two
    with MuJoCoRobot(d, physics_dt=0.004, control_dt=0.032) as robot:
        robot.reset(state, velocity_joints=[])
        robot.step()
        m, data = robot.model, robot.data
        floor = m.geom(FLOOR).id
        foot_floor = [c.friction[0] for c in data.contact[: data.ncon] if floor in (c.geom1, c.geom2)]
        assert foot_floor and all(
            f == 0.5 for f in foot_floor
        )  # the foot's, not MuJoCo's maximum of foot and floor (0.8)


def test_bad_per_link_friction_is_one_error(tmp_path):
    from lccfw.core.description import load_description
    from lccfw.core.exceptions import InvalidConfig

    for table, message in [
        ("{ fot = 0.5 }", "contact.friction names 'fot', which is not a link of the robot. Did you mean 'foot'?"),
        ("{ foot = -1 }", "contact.friction.foot must be a finite number > 0, got -1"),
    ]:
        folder = tiny_robot(
            tmp_path / table.replace(" ", "").replace("=", "_").strip("{}"), contact=f"friction = {table}"
        )
        with pytest.raises(InvalidConfig) as err:
            load_description(folder)
        assert str(err.value) == f"{folder / 'robot.toml'}: {message}"


def test_limits_overrides_reach_every_engine_and_pinocchio(tmp_path):
    """robot.toml [limits] replaces a vendor URDF's placeholder limits in the one URDF every engine
    and Pinocchio load: the check compares them on it, the problem is gone, the joint stops there."""
    from helpers import drive, suspended

    from lccfw.analysis.parity import model_problems
    from lccfw.backends.mujoco_ import MuJoCoRobot
    from lccfw.backends.pybullet_ import PyBulletRobot
    from lccfw.core.description import load_description

    placeholder = lambda u: u.replace('effort="5"', 'effort="1000"')  # noqa: E731
    vendor = load_description(tiny_robot(tmp_path / "vendor", placeholder))
    assert [p.split(",")[0] for p in model_problems(vendor)] == [
        "joint 'hip' of tiny.urdf has effort limit 1000 N m",
        "joint 'knee' of tiny.urdf has effort limit 1000 N m",
    ]
    folder = tiny_robot(tmp_path / "fixed", placeholder)
    (folder / "robot.toml").write_text(
        (folder / "robot.toml").read_text() + "[limits]\neffort = 4.0\n[limits.hip]\nlower = -0.5\nupper = 0.7\n"
    )
    d = load_description(folder)
    assert d.source_urdf == folder / "tiny.urdf" and d.urdf != d.source_urdf
    assert [(j.name, j.lower, j.upper, j.effort, j.velocity) for j in d.joints] == [
        ("hip", -0.5, 0.7, 4.0, 6.0),
        ("knee", -1.0, 1.0, 4.0, 6.0),
    ]
    assert (folder / "tiny.urdf").read_text().count('effort="1000"') == 2  # the robot's own file is never written
    assert model_problems(d) == []
    infos = model_infos(d, ["pybullet", "mujoco"])
    assert [c.quantity for c in parity_checks(infos) if not c.ok] == []
    assert all(
        list(info.joint_effort) == [4.0, 4.0] and list(info.joint_upper) == [0.7, 1.0] for info in infos.values()
    )
    for cls in (PyBulletRobot, MuJoCoRobot):
        with cls(d, physics_dt=0.004, control_dt=0.032) as robot:
            q = drive(robot, suspended(d), ["hip"], [[3.0]] * 30)[-1]
            assert 0.65 < q[0] <= 0.7 + 1e-3, (cls.backend_name, q)


@pytest.mark.parametrize(
    "table, message",
    [
        ("[limits]\neffort = 0", "limits.effort must be a finite number > 0, got 0"),
        (
            "[limits]\nforce = 3",
            "[limits] has unknown key 'force' (valid: effort, velocity for every joint, or a [limits.<joint>] table)",
        ),
        ("[limits.hips]\nlower = 0", "[limits.hips]: 'hips' is not a revolute joint of tiny.urdf. Did you mean 'hip'?"),
        ("[limits.hip]\nlower = 2.0", "joint 'hip' would have lower limit 2 >= upper limit 1 rad"),
        ("[actuator]\nkp = 0", "actuator.kp must be a finite number > 0, got 0"),
        ("[actuator]\nkv = -1.0", "actuator.kv must be a finite number >= 0, got -1.0"),
        ("[actuator]\ndamping = 1.0", "[actuator] has unknown key 'damping' (valid: kp, kv, armature)."),
        ("[actuator.hips]\nkp = 100.0", "[actuator.hips]: 'hips' is not a joint of the robot. Did you mean 'hip'?"),
        ("[actuator.hip]\narmature = 'x'", "actuator.hip.armature must be a finite number, got 'x'"),
        (
            "[actuators]\nkp = 100.0",
            "unknown key 'actuators' (valid: name, urdf, base_link, feet, sole, standing, contact, "
            "limits, task, actuator; see robots/README.md). Did you mean 'actuator'?",
        ),
        (
            "[contact]\nbounce = 0.5",
            "[contact] has unknown key 'bounce' (valid: lateral_friction, friction, exclude; see robots/README.md).",
        ),
    ],
)
def test_bad_robot_toml_tables_are_one_error_naming_robot_toml(tmp_path, table, message):
    from lccfw.core.description import load_description
    from lccfw.core.exceptions import InvalidConfig

    folder = tiny_robot(tmp_path / "tiny")
    (folder / "robot.toml").write_text((folder / "robot.toml").read_text() + table + "\n")
    with pytest.raises(InvalidConfig) as err:
        load_description(folder)
    assert str(err.value) == f"{folder / 'robot.toml'}: {message}"


def _scaled(factor):
    """The tiny robot's URDF with every mass and inertia times ``factor``."""
    import re

    return lambda u: re.sub(
        r'(mass value|ixx|iyy|izz)="([0-9.e-]+)"', lambda m: f'{m[1]}="{float(m[2]) * factor!r}"', u
    )


def test_actuator_settings_come_from_the_robot_else_from_humanoid25s_servo(tmp_path):
    """Every joint's servo: robot.toml [actuator.<joint>] over [actuator] over humanoid25's servo
    (kp 1000, kv 2, armature 0.005), scaled by E / 10 N m for a joint stronger than 10 N m; a backend
    option, where set, for every joint. MuJoCo builds its actuators from it, PyBullet its anti-windup."""
    from lccfw.backends.mujoco_ import MuJoCoOptions, MuJoCoRobot
    from lccfw.backends.pybullet_ import PyBulletOptions, PyBulletRobot
    from lccfw.core.description import Servo, load_description

    plain = load_description(tiny_robot(tmp_path / "plain"))  # effort 5 N m on both joints
    assert [plain.servo(j) for j in ("hip", "knee")] == [Servo(1000.0, 2.0, 0.005)] * 2
    strong = tiny_robot(tmp_path / "strong")
    (strong / "robot.toml").write_text((strong / "robot.toml").read_text() + "[limits.knee]\neffort = 25.0\n")
    assert load_description(strong).servo("knee") == Servo(2500.0, 5.0, 0.0125)
    placeholder = load_description(
        tiny_robot(tmp_path / "placeholder", lambda u: u.replace('effort="5"', 'effort="1000"'))
    )
    assert placeholder.servo("knee") == Servo(1000.0, 2.0, 0.005)  # not a 0.5 kg m^2 rotor: 1000 N m is no actuator's
    folder = tiny_robot(tmp_path / "own")
    (folder / "robot.toml").write_text(
        (folder / "robot.toml").read_text() + "[actuator]\nkp = 300.0\n[actuator.knee]\nkv = 0.5\narmature = 0\n"
    )
    d = load_description(folder)
    assert (d.servo("hip"), d.servo("knee")) == (Servo(300.0, 2.0, 0.005), Servo(300.0, 0.5, 0.0))
    with MuJoCoRobot(d, physics_dt=0.004, control_dt=0.032) as robot:
        m = robot.model
        got = [
            (
                m.actuator_gainprm[a, 0],
                -m.actuator_biasprm[a, 1],
                -m.actuator_biasprm[a, 2],
                m.dof_armature[m.jnt_dofadr[m.actuator_trnid[a, 0]]],
            )
            for a in (m.actuator("hip").id, m.actuator("knee").id)
        ]
        assert got == [(300.0, 300.0, 2.0, 0.005), (300.0, 300.0, 0.5, 0.0)]
    with MuJoCoRobot(d, physics_dt=0.004, control_dt=0.032, options=MuJoCoOptions(servo_kv=1.0)) as robot:
        assert robot.servo_kv.tolist() == [1.0, 1.0] and robot.servo_kp.tolist() == [300.0, 300.0]
    with PyBulletRobot(d, physics_dt=0.004, control_dt=0.032) as robot:
        assert robot.servo_windup.tolist() == [5.0 / 300.0] * 2  # MuJoCo's lead: effort / kp
    with PyBulletRobot(plain, physics_dt=0.004, control_dt=0.032, options=PyBulletOptions(servo_windup=0.05)) as robot:
        assert robot.servo_windup.tolist() == [0.05, 0.05]


def test_a_heavier_robot_with_stronger_motors_moves_like_the_original_by_default(tmp_path):
    """Why the servo grows with the effort above 10 N m: the tiny robot at 10 N m, and the same with
    every mass and inertia times 2.5 and 25 N m motors, have the same equations of motion (times 2.5)
    with the scaled servo, so their joints move alike; humanoid25's servo unscaled would be 2.5 times
    too soft and its rotor 2.5 times too light for the heavier robot."""
    from helpers import drive, suspended

    from lccfw.backends.mujoco_ import MuJoCoOptions, MuJoCoRobot
    from lccfw.core.description import load_description

    original = tiny_robot(tmp_path / "original")
    (original / "robot.toml").write_text((original / "robot.toml").read_text() + "[limits]\neffort = 10.0\n")
    heavy = tiny_robot(tmp_path / "heavy", _scaled(2.5))
    (heavy / "robot.toml").write_text((heavy / "robot.toml").read_text() + "[limits]\neffort = 25.0\n")
    original, heavy = load_description(original), load_description(heavy)
    commands = [[3.0, -2.0]] * 5 + [[0.0, 0.0]] * 10 + [[-6.0, 6.0]] * 5  # saturates the servos, then holds

    def run(description, options=None):
        with MuJoCoRobot(description, physics_dt=0.004, control_dt=0.032, options=options) as robot:
            return drive(robot, suspended(description), ["hip", "knee"], commands)[:, :2]

    reference = run(original)
    np.testing.assert_allclose(run(heavy), reference, atol=1e-9)
    unscaled = run(heavy, MuJoCoOptions(servo_kp=1000.0, servo_kv=2.0, armature=0.005))
    assert np.abs(unscaled - reference).max() > 1e-3


def test_lccfw_run_warns_of_every_robot_problem_and_goes_on(tmp_path):
    """A run on a robot that `lccfw robots check` fails warns on stderr, one line per problem, and
    runs (a sound robot: no warning)."""
    import os
    import subprocess
    import sys

    task = 'joints = ["hip"]\nsetpoints = [0.5]\nlifted_foot = "foot"\nsuspended_joints = []'
    vendor = tiny_robot(tmp_path / "vendor", lambda u: u.replace('effort="5"', 'effort="1000"'), task=task)
    sound = tiny_robot(tmp_path / "sound", task=task)
    env = dict(os.environ, LCCFW_DISABLE_PLUGIN_AUTOLOAD="1")
    for robot, out in ((vendor, tmp_path / "run_vendor"), (sound, tmp_path / "run_sound")):
        proc = subprocess.run(
            [
                sys.executable,
                "-m",
                "lccfw",
                "run",
                "--backend",
                "mujoco",
                "--set",
                f"robot='{robot}'",
                "--iterations",
                "1",
                "--set",
                "task.duration=0.32",
                "--set",
                "protocol.stage2=false",
                "--out",
                str(out),
                "--quiet",
            ],
            capture_output=True,
            text=True,
            env=env,
            timeout=300,
        )
        assert proc.returncode == 0 and (out / "result.json").is_file(), proc.stderr
        warnings = [line for line in proc.stderr.splitlines() if line.startswith("Warning:")]
        if robot == sound:
            assert warnings == []
            continue
        assert [w.split(",")[0] for w in warnings] == [
            "Warning: robot 'tiny': joint 'hip' of tiny.urdf has effort limit 1000 N m",
            "Warning: robot 'tiny': joint 'knee' of tiny.urdf has effort limit 1000 N m",
            f"Warning: robot 'tiny' has 2 problem(s): `lccfw robots check --robot {vendor}` lists them",
        ]


def test_robots_check_prints_each_joints_servo(tmp_path):
    folder = tiny_robot(tmp_path / "tiny")
    (folder / "robot.toml").write_text((folder / "robot.toml").read_text() + "[actuator.knee]\nkv = 0.5\n")
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(folder), "--backend", "mujoco"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    at = lines.index(
        "servos (robot.toml [actuator]; backend options override them): kp [N m/rad], kv [N m s/rad], armature [kg m^2]"
    )
    assert lines[at + 1 : at + 3] == ["  1000 / 2 / 0.005: hip", "  1000 / 0.5 / 0.005: knee"]
    res = CliRunner().invoke(
        app, ["robots", "check", "--robot", str(folder), "--backend", "mujoco", "--format", "json"]
    )
    assert json.loads(res.stdout)["servos"] == {
        "hip": {"kp": 1000.0, "kv": 2.0, "armature": 0.005},
        "knee": {"kp": 1000.0, "kv": 0.5, "armature": 0.005},
    }
    res = CliRunner().invoke(
        app, ["robots", "check", "--robot", str(folder), "--backend", "mujoco", "--set", "backend.servo_kp=800"]
    )
    lines = res.output.splitlines()
    at = lines.index(
        "servos (robot.toml [actuator]; backend.servo_kp = 800 for every joint): kp [N m/rad], kv [N m s/rad], armature [kg m^2]"
    )
    assert lines[at + 1 : at + 3] == ["  800 / 2 / 0.005: hip", "  800 / 0.5 / 0.005: knee"]


def test_a_continuous_joint_is_a_problem_until_limits_give_it_a_range(tmp_path):
    """lccfw reads a continuous joint's range as [0, 0] and Pinocchio gives it two configuration
    entries: the check names it, and a [limits.<joint>] range makes it revolute in the URDF every
    engine and Pinocchio load."""
    from lccfw.analysis.parity import model_problems
    from lccfw.core.description import load_description

    continuous = lambda u: u.replace('<joint name="knee" type="revolute">', '<joint name="knee" type="continuous">')  # noqa: E731
    assert '<joint name="knee" type="revolute">' in TINY_URDF
    plain = load_description(tiny_robot(tmp_path / "plain", continuous))
    problems = model_problems(plain)
    assert problems[0] == (
        "joint 'knee' of tiny.urdf is continuous: lccfw drives revolute joints (it would read its range as [0, 0], and "
        "Pinocchio's CoM from its angle would be wrong); give it a range in robot.toml [limits.knee] lower, upper"
    )
    # ... and the wrong kinematics shows: Pinocchio's (cos, sin) entries filled with the angle lift the sole
    assert problems[1].startswith("the foot sole is at z = +0.0200 .. +0.0200 m at the standing pose, not on the floor")
    folder = tiny_robot(tmp_path / "ranged", continuous)
    (folder / "robot.toml").write_text(
        (folder / "robot.toml").read_text() + "[limits.knee]\nlower = -2.0\nupper = 2.0\n"
    )
    d = load_description(folder)
    assert model_problems(d) == [] and (d.joint("knee").lower, d.joint("knee").upper) == (-2.0, 2.0)
    infos = model_infos(d, ["pybullet", "mujoco"])
    assert [c.quantity for c in parity_checks(infos) if not c.ok] == []
    assert all(list(info.joint_upper) == [1.0, 2.0] for info in infos.values())


def test_a_judged_sequence_that_falls_is_scaled_down_until_neither_engine_falls_and_says_so(tmp_path):
    # the tiny robot on its one foot: the knee (a roll joint) out to 0.38 rad tips it over sideways
    # in both engines (at 0.90 s; at half size at 1.41 s); with one foot nothing is dragged, so the
    # judged sequence is the sine itself, and at a quarter of its size the robot stays up
    folder = tiny_robot(tmp_path / "tiny", task='joints = ["knee"]\nsetpoints = [0.3]\nlifted_foot = "foot"')
    args = ["robots", "check", "--robot", str(folder), "--behaviour", "--set", "protocol.suspended_joints=[]"]
    res = CliRunner().invoke(app, [*args, "--format", "json"])
    ol = json.loads(res.stdout)["behaviour"]["open_loop"]
    assert ol["judged"] and ol["scale"] == 0.25 and ol["reach_rad"]["knee"] == pytest.approx(0.382 / 4, abs=1e-3)
    assert ol["fall_s"] == {"mujoco": None, "pybullet": None} and ol["compared_s"] == 4.0
    assert set(ol["larger_fall_s"]) == {"mujoco", "pybullet"} and all(1 < t < 2 for t in ol["larger_fall_s"].values())
    res = CliRunner().invoke(app, args)
    assert res.exit_code == 0, res.output
    line = next(x for x in res.stdout.splitlines() if x.startswith("open loop, judged"))
    assert "scaled to 0.25 of full size, at 0.5 it falls: mujoco at 1.41 s, pybullet at 1.41 s); falls: none" in line


def test_open_loop_differences_are_taken_over_the_samples_before_the_first_fall():
    from lccfw.analysis.behaviour import _open_loop_line
    from lccfw.analysis.open_loop import OpenLoopTrace, compare

    theta = np.zeros((21, 1))
    com = np.zeros((21, 3))
    other = com.copy()
    other[:5, 0] = 0.002  # 2 mm apart before PyBullet's fall at sample 5, 1 m after it
    other[5:, 0] = 1.0
    traces = {"mujoco": OpenLoopTrace(theta, com, False, None), "pybullet": OpenLoopTrace(theta, other, True, 5)}
    ol = compare(traces, np.zeros((20, 1)), ["j"], 0.032, judged=True)
    assert ol.fall_s == {"mujoco": None, "pybullet": 0.16} and ol.compared_s == pytest.approx(0.128)
    assert ol.rms_com == {"pybullet": pytest.approx(0.002)}
    line = _open_loop_line("open loop, judged (...)", ol, ["mujoco", "pybullet"])
    assert "falls: pybullet at 0.16 s; difference to mujoco over the 0.13 s before the first fall" in line


def test_a_robot_with_more_joints_than_pybullet_reads_is_one_error_line_of_robots_check(tmp_path):
    """A folder that did not come through the import (which leaves such frames out)."""
    frames = "".join(
        f'<link name="skin_{i}"><inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>'
        f'</inertial></link><joint name="skin_{i}_fixed" type="fixed"><parent link="base"/><child link="skin_{i}"/></joint>'
        for i in range(130)
    )
    folder = tiny_robot(tmp_path / "skin", urdf=lambda u: u.replace("</robot>", frames + "</robot>"))
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(folder), "--backend", "pybullet"])
    assert res.exit_code == 1 and "Traceback" not in res.output, res.output
    assert res.output.splitlines()[-1] == (
        "Error: PyBullet reads at most 127 joints of a robot, tiny.urdf has 133 (fixed ones too): leave out massless "
        "frames without shapes (robots import does), or use --backend mujoco"
    )
    ok = CliRunner().invoke(app, ["robots", "check", "--robot", str(folder), "--backend", "mujoco"])
    assert ok.exit_code == 0, ok.output
