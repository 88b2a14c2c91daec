"""lccfw robots import on what vendors' files do: meshes missing or named in another case, ASCII STL,
a robot facing another way than +x, tilted foot frames, placeholder and implausible efforts."""

import re
import shutil
import tomllib
import xml.etree.ElementTree as ET

import numpy as np
import pytest
import trimesh
from helpers import ROOT, TINY_URDF
from trimesh.transformations import euler_from_matrix, euler_matrix
from typer.testing import CliRunner

from lccfw.cli import app
from lccfw.core.description import load_description

FLAT = TINY_URDF.replace('<origin xyz="0 0 -0.2" rpy="0.2 0 0"/>', '<origin xyz="0 0 -0.2" rpy="0 0 0"/>')
MINI13 = ROOT / "robots" / "mini13"


def run(*args):
    return CliRunner().invoke(app, ["robots", "import", *map(str, args)])


def one_mesh_urdf(folder, mesh):
    urdf = folder / "one_mesh.urdf"
    urdf.write_text(
        '<robot name="m"><link name="a"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/>'
        f'</inertial><collision><geometry><mesh filename="{mesh}"/></geometry></collision></link></robot>'
    )
    return urdf


# -- meshes ---------------------------------------------------------------------------------------


def test_every_missing_mesh_is_named_in_one_error_with_the_files_that_differ_only_in_case(tmp_path):
    (tmp_path / "meshes").mkdir()
    for name in ("Thigh.stl", "thigh.STL"):  # two files that differ only in case: which one is meant is not known
        trimesh.creation.box(extents=(0.04, 0.04, 0.2)).export(str(tmp_path / "meshes" / name))
    urdf = FLAT.replace('<box size="0.1 0.06 0.02"/>', '<mesh filename="meshes/gone.stl"/>')
    urdf = urdf.replace('<box size="0.04 0.04 0.2"/>', '<mesh filename="meshes/THIGH.stl"/>')
    (tmp_path / "two.urdf").write_text(urdf)
    res = run(tmp_path / "two.urdf", "--out", tmp_path / "robot")
    m = tmp_path / "meshes"
    assert res.exit_code == 2 and res.output.splitlines() == [
        f"Error: {tmp_path / 'two.urdf'}: 2 meshes not found:",
        f"  mesh 'meshes/THIGH.stl' not found (looked for {m / 'THIGH.stl'}; {m / 'Thigh.stl'}, {m / 'thigh.STL'} differ only in case)",
        f"  mesh 'meshes/gone.stl' not found (looked for {m / 'gone.stl'})",
    ], res.output
    assert not (tmp_path / "robot").exists()


def test_a_mesh_found_only_under_another_case_is_used_and_said(tmp_path):
    (tmp_path / "Meshes").mkdir()
    trimesh.creation.box(extents=(0.1, 0.06, 0.02)).export(str(tmp_path / "Meshes" / "foot.stl"))
    (tmp_path / "tiny.urdf").write_text(
        FLAT.replace('<box size="0.1 0.06 0.02"/>', '<mesh filename="meshes/FOOT.STL"/>')
    )
    res = run(tmp_path / "tiny.urdf", "--out", tmp_path / "robot")
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert "  mesh: meshes/FOOT.STL -> meshes/foot.stl (copied, found as foot.stl)" in lines
    assert (
        f"  - 1 mesh file(s) differ from their names in the URDF only in case (a package made on a case-insensitive file "
        f"system): used them ({tmp_path / 'meshes' / 'FOOT.STL'} -> {tmp_path / 'Meshes' / 'foot.stl'}); check that they are the right files"
    ) in lines
    meta = tomllib.loads((tmp_path / "robot" / "robot.toml").read_text())
    assert meta["sole"]["half_extents"] == [0.05, 0.03]  # the mesh was read


def test_an_ascii_stl_is_converted_to_binary_which_mujoco_reads(tmp_path):
    import mujoco

    trimesh.creation.box(extents=(0.1, 0.06, 0.02)).export(str(tmp_path / "foot.stl"), file_type="stl_ascii")
    assert (tmp_path / "foot.stl").read_bytes().startswith(b"solid")
    with pytest.raises(ValueError, match="perhaps this is an ASCII file"):  # why the import converts it
        mujoco.MjModel.from_xml_path(str(one_mesh_urdf(tmp_path, "foot.stl")))
    (tmp_path / "tiny.urdf").write_text(FLAT.replace('<box size="0.1 0.06 0.02"/>', '<mesh filename="foot.stl"/>'))
    out = tmp_path / "robot"
    res = run(tmp_path / "tiny.urdf", "--out", out)
    assert res.exit_code == 0, res.output
    assert "  mesh: foot.stl -> meshes/foot.stl (converted from ASCII STL)" in res.output.splitlines()
    data = (out / "meshes" / "foot.stl").read_bytes()
    assert len(data) == 84 + 50 * 12  # a binary STL of the box's 12 triangles
    model = mujoco.MjModel.from_xml_path(str(one_mesh_urdf(out, "meshes/foot.stl")))
    np.testing.assert_allclose(model.mesh_vert.min(axis=0) + model.mesh_vert.max(axis=0), 0, atol=1e-9)
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(out)])
    assert res.exit_code == 0 and res.output.splitlines()[-1].startswith("all 8 checks within tolerance"), res.output


def test_an_stl_of_more_triangles_than_mujoco_reads_becomes_an_obj(tmp_path):
    import mujoco

    trimesh.creation.icosphere(subdivisions=7, radius=0.02).export(str(tmp_path / "thigh.stl"))  # 327680 triangles
    with pytest.raises(ValueError, match="number of faces should be between 1 and 200000"):
        mujoco.MjModel.from_xml_path(str(one_mesh_urdf(tmp_path, "thigh.stl")))
    (tmp_path / "tiny.urdf").write_text(FLAT.replace('<box size="0.04 0.04 0.2"/>', '<mesh filename="thigh.stl"/>'))
    res = run(tmp_path / "tiny.urdf", "--out", tmp_path / "robot")
    assert res.exit_code == 0, res.output
    assert (
        "  mesh: thigh.stl -> meshes/thigh.obj (converted from STL, 327680 triangles: MuJoCo reads at most 200000 from an STL)"
        in res.output.splitlines()
    )
    model = mujoco.MjModel.from_xml_path(str(one_mesh_urdf(tmp_path / "robot", "meshes/thigh.obj")))
    assert model.mesh_facenum.tolist() == [327680]


# -- which way the robot faces; tilted foot frames --------------------------------------------------


def matrix(origin):
    xyz = [float(v) for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()]
    rpy = [float(v) for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()]
    t = euler_matrix(*rpy, "sxyz")
    t[:3, 3] = xyz
    return t


def set_origin(element, t):
    origin = element.find("origin")
    if origin is None:
        origin = ET.SubElement(element, "origin")
    origin.set("xyz", " ".join(repr(float(v)) for v in t[:3, 3]))
    origin.set("rpy", " ".join(repr(float(v)) for v in euler_from_matrix(t, "sxyz")))


def reframe(root, link, c):
    """The URDF's ``link`` frame F rewritten as F c (4x4), nothing moved (the test's own rewrite)."""
    for joint in root.findall("joint"):
        if joint.find("child").get("link") == link:
            set_origin(joint, matrix(joint.find("origin")) @ c)
            axis = np.array([float(v) for v in joint.find("axis").get("xyz").split()])
            joint.find("axis").set("xyz", " ".join(repr(float(v)) for v in c[:3, :3].T @ axis))
        if joint.find("parent").get("link") == link:
            set_origin(joint, np.linalg.inv(c) @ matrix(joint.find("origin")))
    element = next(e for e in root.findall("link") if e.get("name") == link)
    for part in element.findall("inertial") + element.findall("visual") + element.findall("collision"):
        set_origin(part, np.linalg.inv(c) @ matrix(part.find("origin")))


@pytest.fixture(scope="module")
def imports(tmp_path_factory):
    """mini13 imported as it is, and turned to face -y with both foot frames tilted (the same robot)."""
    tmp = tmp_path_factory.mktemp("facing")
    shutil.copytree(MINI13 / "meshes", tmp / "vendor" / "meshes")
    root = ET.parse(MINI13 / "mini13.urdf").getroot()
    reframe(
        root, "pelvis", euler_matrix(0, 0, np.pi / 2)
    )  # the pelvis frame turned by +90 deg: the robot faces -y in it
    reframe(root, "left_foot", euler_matrix(np.pi / 2, 0, 0.3))  # z axis sideways
    reframe(root, "right_foot", euler_matrix(0.2, -0.4, 0))
    (tmp / "vendor" / "turned.urdf").write_text(ET.tostring(root, encoding="unicode"))
    out = {}
    for name, source, extra in (
        ("plain", MINI13 / "mini13.urdf", []),
        ("turned", tmp / "vendor" / "turned.urdf", []),
        ("given", tmp / "vendor" / "turned.urdf", ["--forward", "-y"]),
        ("wrong", tmp / "vendor" / "turned.urdf", ["--forward", "+x"]),
    ):
        res = run(source, "--out", tmp / name, "--name", "mini13", *extra)
        assert res.exit_code == 0, res.output
        out[name] = (tmp / name, res.output.splitlines())
    return out


def test_the_forward_direction_is_inferred_from_the_knees_and_the_feet_and_said(imports):
    _, plain = imports["plain"]
    _, turned = imports["turned"]
    assert (
        "  - forward = +x, left = +y in the URDF's base frame: from the knees' bending and the feet (the knees "
        "(left_knee_pitch, right_knee_pitch) flex so that the feet go -x; the soles are longer along x, their centres +x of the ankles)"
    ) in plain
    assert (
        "  - forward = -y, left = +x in the URDF's base frame: from the knees' bending and the feet (the knees "
        "(left_knee_pitch, right_knee_pitch) flex so that the feet go +y; the soles are longer along y, their centres -y of the ankles)"
    ) in turned
    assert any(line.startswith("  - the base link 'pelvis' faces -y: the import turned its frame") for line in turned)
    assert '  - feet = ["left_foot", "right_foot"], the robot\'s left first' in " ".join(turned)


def test_a_robot_facing_minus_y_with_tilted_feet_is_drafted_as_the_same_robot_facing_plus_x(imports):
    plain = tomllib.loads((imports["plain"][0] / "robot.toml").read_text())
    turned = tomllib.loads((imports["turned"][0] / "robot.toml").read_text())
    assert turned == plain  # feet (left first), soles level in the world, standing height, task joints and signs
    assert plain["sole"]["center"] == [0.01, -0.005, -0.0325]
    assert any(line.startswith("  - the left_foot frame is tilted at the zero pose") for line in imports["turned"][1])
    assert not any("cannot be level" in line for line in imports["turned"][1])


def test_the_turned_draft_passes_robots_check_on_both_engines(imports):
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(imports["turned"][0])])
    assert res.exit_code == 0, res.output
    assert res.output.splitlines()[-1] == "all 8 checks within tolerance for pinocchio, mujoco, pybullet"


def test_forward_can_be_given_and_a_contradiction_is_said(imports):
    given = tomllib.loads((imports["given"][0] / "robot.toml").read_text())
    assert given == tomllib.loads((imports["plain"][0] / "robot.toml").read_text())
    assert "  - forward = -y, left = +x in the URDF's base frame: given with --forward" in imports["given"][1]
    assert (
        "  - --forward +x, but the knees (left_knee_pitch, right_knee_pitch) flex so that the feet go +y; "
        "the soles are longer along y, their centres -y of the ankles: check --forward"
    ) in imports["wrong"][1]


def test_knees_that_disagree_are_said_and_the_feet_decide(tmp_path):
    knee = '<limit effort="4.0" lower="-0.05" upper="2.2" velocity="6.0" />'

    def mirrored(text):  # the left knee's range mirrored, as Poppy's is
        at = text.index(knee, text.index('<joint name="left_knee_pitch"'))
        return (
            text[:at] + knee.replace('lower="-0.05" upper="2.2"', 'lower="-2.2" upper="0.05"') + text[at + len(knee) :]
        )

    lines, toml = import_mini13(tmp_path, mirrored)
    # the knee that could only flex forward gets its range mirrored back, and the task folds it
    assert (
        "  - the knee 'left_knee_pitch' flexes so that its foot goes +x, forward, within its <limit> range [-2.2, 0.05], "
        "so it could not fold: the import mirrored its range to [-0.05, 2.2] in the URDF copy (a mirrored motor's sign "
        "convention); check it against the other knee"
    ) in lines
    joints = {j.name: j for j in load_description(tmp_path / "robot").joints}
    assert (joints["left_knee_pitch"].lower, joints["left_knee_pitch"].upper) == (-0.05, 2.2)
    assert (joints["right_knee_pitch"].lower, joints["right_knee_pitch"].upper) == (-0.05, 2.2)
    task = tomllib.loads(toml)["task"]
    assert task["setpoints"][task["joints"].index("left_knee_pitch")] == 1.5
    assert (
        "  - the knees disagree on which way the robot faces: 'left_knee_pitch' flexes so that its foot goes +x, "
        "'right_knee_pitch' flexes so that its foot goes -x within its <limit> range; one knee's range is likely mirrored: "
        "check the knees' lower and upper limits"
    ) in lines
    assert (
        "  - forward = +x, left = +y in the URDF's base frame: from the feet (the soles are longer along x, their centres +x of the ankles)"
        in lines
    )


def test_a_bad_forward_is_one_error_line(tmp_path):
    (tmp_path / "tiny.urdf").write_text(FLAT)
    res = run(tmp_path / "tiny.urdf", "--out", tmp_path / "robot", "--forward", "x")
    assert res.exit_code == 2 and res.output.splitlines() == [
        "Error: --forward must be one of +x, -x, +y, -y (the direction the robot faces in its URDF's base frame), got 'x'"
    ]


def test_frames_beyond_the_joints_pybullet_reads_are_left_out_and_said(tmp_path):
    frames = "".join(
        f'<link name="skin_{i}"/><joint name="skin_{i}_fixed" type="fixed"><parent link="base"/><child link="skin_{i}"/>'
        f'<origin xyz="0 0 {i * 0.001}"/></joint>\n'
        for i in range(130)
    )
    (tmp_path / "skin.urdf").write_text(FLAT.replace("</robot>", frames + "</robot>"))
    res = run(tmp_path / "skin.urdf", "--out", tmp_path / "robot")
    assert res.exit_code == 0, res.output
    assert (
        "  - 130 frames left out (skin_0, skin_1, skin_2, ...): links on fixed joints with no mass and no geometry "
        "(sensor frames), because PyBullet reads at most 127 joints of a robot and the URDF has 133; they carry nothing for any engine"
    ) in res.output.splitlines()
    assert "skin_" not in (tmp_path / "robot" / "tiny.urdf").read_text()
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(tmp_path / "robot"), "--backend", "pybullet"])
    assert res.exit_code == 0 and res.output.splitlines()[-1] == "all 8 checks within tolerance for pinocchio, pybullet"


# -- efforts --------------------------------------------------------------------------------------


def import_mini13(tmp_path, edit):
    shutil.copytree(MINI13 / "meshes", tmp_path / "vendor" / "meshes")
    (tmp_path / "vendor" / "m.urdf").write_text(edit((MINI13 / "mini13.urdf").read_text()))
    res = run(tmp_path / "vendor" / "m.urdf", "--out", tmp_path / "robot")
    assert res.exit_code == 0, res.output
    return res.output.splitlines(), (tmp_path / "robot" / "robot.toml").read_text()


def test_one_effort_on_the_hips_and_the_hands_of_a_heavy_robot_is_flagged_as_a_placeholder(tmp_path):
    def heavy(text):
        text = re.sub(r'<mass value="([0-9.]+)"', lambda m: f'<mass value="{float(m.group(1)) * 10:g}"', text)
        for arm in ("left_arm", "right_arm"):  # 0.2 kg of 30.9: 0.6 % of the mass
            at = text.index(f'<link name="{arm}">')
            text = text[:at] + text[at:].replace('<mass value="1.2"', '<mass value="0.2"', 1)
        return text.replace('effort="4.0"', 'effort="100"')

    lines, toml = import_mini13(tmp_path, heavy)
    assert (
        "  - 13 joints have effort limit 100 N m, from the legs' 'left_hip_roll' (carrying 24% of the mass) to "
        "'left_shoulder_pitch' (carrying 0.6%): a 30.9 kg robot has no actuator for both, so it is a placeholder: "
        "give the actuators' real effort in [limits]"
    ) in lines
    assert "# [limits]\n# effort = ...      # [N m], every revolute joint\n" in toml


def test_the_same_effort_everywhere_on_a_light_robot_is_no_placeholder(tmp_path):
    lines, toml = import_mini13(tmp_path, lambda text: text)  # mini13: 4 N m on every joint, 3.29 kg
    assert "check and fix:" not in lines and "[limits]" not in toml


@pytest.mark.parametrize(
    ("effort", "expected", "limits"),
    [
        (
            "0.04",
            "  - the strongest leg joint 'left_hip_roll' has effort limit 0.04 N m, under 0.1 m g h (3.29 kg, CoM 0.236 m "
            "above the soles: m g h = 7.63 N m): too weak to hold the robot on one leg; check the unit and give the real effort in [limits]",
            "# [limits.left_hip_roll]\n# effort = ...      # [N m]\n",
        ),
        (
            "500",
            "  - 'back_roll', 'left_shoulder_pitch', 'right_shoulder_pitch' and 10 more have effort limits up to 500 N m, "
            "over 2 m g h (3.29 kg, CoM 0.236 m above the soles: m g h = 7.63 N m): no actuator of a robot that size is "
            "that strong (a placeholder?); give the real effort in [limits]",
            "# [limits]\n# effort = ...      # [N m], every revolute joint\n",
        ),
    ],
)
def test_an_effort_too_weak_or_too_strong_for_the_robots_weight_is_flagged(tmp_path, effort, expected, limits):
    lines, toml = import_mini13(tmp_path, lambda text: text.replace('effort="4.0"', f'effort="{effort}"'))
    assert expected in lines, "\n".join(lines)
    assert limits in toml
