"""lccfw robots import: a robot folder drafted from a URDF or a xacro with its meshes."""

import json
import shutil
import subprocess
import sys
import tomllib

import numpy as np
import pytest
import trimesh
from helpers import ROOT, TINY_URDF, doc_quote
from typer.testing import CliRunner

from lccfw.cli import app
from lccfw.core.description import load_description

#: the tiny robot standing with its sole flat (knee not rolled), as tests/helpers.tiny_robot writes it
FLAT = TINY_URDF.replace('<origin xyz="0 0 -0.2" rpy="0.2 0 0"/>', '<origin xyz="0 0 -0.2" rpy="0 0 0"/>')
SOURCE = ROOT / "robots" / "mini13_description"


def run(*args):
    return CliRunner().invoke(app, ["robots", "import", *map(str, args)])


def test_import_of_a_urdf_drafts_the_folder_from_the_geometry(tmp_path):
    (tmp_path / "tiny.urdf").write_text(FLAT)
    res = run(tmp_path / "tiny.urdf", "--out", tmp_path / "robot")
    assert res.exit_code == 0, res.output
    out = tmp_path / "robot"
    assert sorted(p.name for p in out.iterdir()) == ["robot.toml", "tiny.urdf"]
    meta = tomllib.loads((out / "robot.toml").read_text())
    assert (meta["name"], meta["urdf"], meta["base_link"], meta["feet"]) == ("tiny", "tiny.urdf", "base", ["foot"])
    assert meta["sole"] == {"center": [0.02, 0, -0.02], "half_extents": [0.05, 0.03]}  # the foot box's bottom face
    assert meta["standing"]["base_position"] == [0, 0, 0.27]  # 0.05 + 0.2 + 0.02: the sole on the floor
    assert "task" not in meta  # one foot: no one-leg task to draft
    lines = res.output.splitlines()
    assert lines[0] == f"wrote {out}/: tiny.urdf, robot.toml"
    assert "  - base_link = 'base': the URDF's root link" in lines
    assert (
        "  - found 1 feet (foot), a biped has two: check feet and the zero pose (legs straight, soles level?)" in lines
    )
    assert lines[-1] == f"next: lccfw robots check --robot {out}   (then: lccfw run --set robot={out})"
    from lccfw.analysis.parity import model_problems

    assert model_problems(load_description(out), ["hip"], [0.5]) == []


def test_import_leaves_out_a_massless_root_and_gives_a_massless_fixed_link_an_explicit_zero_mass(tmp_path):
    urdf = FLAT.replace(
        '<robot name="tiny">',
        '<robot name="tiny">\n  <link name="base_footprint"/>\n'
        '  <joint name="footprint" type="fixed"><parent link="base_footprint"/><child link="base"/><origin xyz="0 0 0.27"/></joint>',
    )
    urdf = urdf.replace(
        '<inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>',
        "",
    )
    urdf = urdf.replace('effort="5"', 'effort="1000"', 1).replace(
        "</robot>", '  <mujoco><compiler meshdir="meshes" discardvisual="false"/></mujoco>\n</robot>'
    )
    (tmp_path / "vendor.urdf").write_text(urdf)
    res = run(tmp_path / "vendor.urdf", "--out", tmp_path / "robot", "--name", "mine")
    assert res.exit_code == 0, res.output
    out = tmp_path / "robot"
    assert (
        "  - base_link = 'base': the URDF's root 'base_footprint' has no mass and hangs on one fixed joint 'footprint', "
        "so it was left out and 'base' is the root (every engine's floating base is the root link)"
    ) in res.output.splitlines()
    assert (
        "  - link 'imu' (fixed joint 'imu_fixed', a frame such as a sensor's) has no <inertial>: it was given an explicit zero one, "
        "because PyBullet gives a link without <inertial> 1 kg, fixed or not"
    ) in res.output.splitlines()
    assert (
        "  - 'hip' has effort limit 1000 N m, a placeholder or zero: give the actuators' real effort in [limits]"
        in res.output.splitlines()
    )
    assert (
        "  - the URDF's <mujoco> element (compiler meshdir='meshes' compiler discardvisual='false') was left out: "
        "lccfw sets MuJoCo's compiler options itself, and its meshdir would misplace meshes/"
    ) in res.output.splitlines()
    text = (out / "mine.urdf").read_text()
    assert "base_footprint" not in text and "<mujoco" not in text
    toml = (out / "robot.toml").read_text()
    assert "# [limits]\n# [limits.hip]\n# effort = ...      # [N m]\n" in toml
    d = load_description(out)
    assert d.name == "mine" and d.links[0] == "base" and "imu" in d.links
    from lccfw.analysis.parity import model_infos, model_problems

    # the zero-mass sensor frame is no problem; the placeholder is one
    assert model_problems(d, ["hip"], [0.5]) == [
        "joint 'hip' of mine.urdf has effort limit 1000 N m, a placeholder: give the actuator's real limit"
    ]
    infos = model_infos(d, ["pybullet", "mujoco"])
    assert {e: round(float(dict(zip(i.link_names, i.link_masses))["imu"]), 9) for e, i in infos.items()} == {
        "pinocchio": 0,
        "pybullet": 0,
        "mujoco": 0,
    }


def write_mesh_package(tmp_path):
    """The tiny robot as a ROS package: its foot a DAE in millimetres (package://), its thigh an STL beside the URDF."""
    pkg = tmp_path / "tiny_description"
    (pkg / "meshes").mkdir(parents=True)
    (pkg / "urdf").mkdir()
    foot = trimesh.creation.box(extents=(100.0, 60.0, 20.0))  # [mm]
    text = (
        trimesh.exchange.dae.export_collada(foot)
        .decode()
        .replace("<up_axis>", '<unit meter="0.001" name="millimeter"/><up_axis>')
    )
    (pkg / "meshes" / "foot.dae").write_text(text)
    trimesh.creation.box(extents=(0.04, 0.04, 0.2)).export(str(pkg / "urdf" / "thigh.stl"))
    urdf = FLAT.replace(
        '<geometry><box size="0.1 0.06 0.02"/></geometry>',
        '<geometry><mesh filename="package://tiny_description/meshes/foot.dae"/></geometry>',
    )
    urdf = urdf.replace(
        '<geometry><box size="0.04 0.04 0.2"/></geometry>', '<geometry><mesh filename="thigh.stl"/></geometry>'
    )
    (pkg / "urdf" / "tiny.urdf").write_text(urdf)
    return pkg


def pybullet_bounds(mesh, folder):
    import pybullet

    urdf = folder / "one_mesh.urdf"
    urdf.write_text(
        f'<robot name="m"><link name="a"><inertial><mass value="1"/><inertia ixx="1" iyy="1" izz="1" ixy="0" ixz="0" iyz="0"/></inertial>'
        f'<collision><geometry><mesh filename="{mesh}"/></geometry></collision></link></robot>'
    )
    client = pybullet.connect(pybullet.DIRECT)
    try:
        body = pybullet.loadURDF(str(urdf), physicsClientId=client)
        return np.array(pybullet.getAABB(body, -1, physicsClientId=client)).ravel()
    finally:
        pybullet.disconnect(client)


def test_import_copies_and_converts_the_meshes_and_both_engines_read_them(tmp_path):
    pkg = write_mesh_package(tmp_path)
    out = tmp_path / "robot"
    res = run(pkg / "urdf" / "tiny.urdf", "--out", out, "--package", f"tiny_description={pkg}")
    assert res.exit_code == 0, res.output
    assert (
        "  mesh: package://tiny_description/meshes/foot.dae -> meshes/foot.stl (converted from DAE, unit 0.001 m)"
        in res.output.splitlines()
    )
    assert "  mesh: thigh.stl -> meshes/thigh.stl (copied)" in res.output.splitlines()
    assert sorted(p.name for p in (out / "meshes").iterdir()) == ["foot.stl", "thigh.stl"]
    assert 'filename="meshes/foot.stl"' in (out / "tiny.urdf").read_text()
    np.testing.assert_allclose(
        trimesh.load(str(out / "meshes" / "foot.stl")).bounds, [[-0.05, -0.03, -0.01], [0.05, 0.03, 0.01]]
    )
    # PyBullet, which reads DAE itself, sees the millimetre DAE and the converted STL alike
    np.testing.assert_allclose(
        pybullet_bounds(pkg / "meshes" / "foot.dae", tmp_path),
        pybullet_bounds(out / "meshes" / "foot.stl", tmp_path),
        atol=1e-5,
    )
    meta = tomllib.loads((out / "robot.toml").read_text())
    assert meta["sole"] == {
        "center": [0.02, 0, -0.02],
        "half_extents": [0.05, 0.03],
    }  # from the mesh's bounds, in metres
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(out)])
    assert res.exit_code == 0, res.output
    assert res.output.splitlines()[-1] == "all 8 checks within tolerance for pinocchio, mujoco, pybullet"


XACRO = """<?xml version="1.0"?>
<robot name="x" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <xacro:include filename="$(find parts)/part.xacro"/>
</robot>
"""


def cases(tmp_path):
    """name -> (source path, extra arguments, the Error line)."""
    (tmp_path / "robot.sdf").write_text("<sdf/>")
    (tmp_path / "broken.urdf").write_text(FLAT[:200])
    (tmp_path / "world.urdf").write_text("<world/>")
    (tmp_path / "nomesh.urdf").write_text(
        FLAT.replace('<box size="0.1 0.06 0.02"/>', '<mesh filename="meshes/gone.stl"/>')
    )
    (tmp_path / "pkg.urdf").write_text(
        FLAT.replace('<box size="0.1 0.06 0.02"/>', '<mesh filename="package://tiny_meshes/foot.stl"/>')
    )
    (tmp_path / "find.xacro").write_text(XACRO)
    (tmp_path / "undefined.xacro").write_text(
        XACRO.replace('<xacro:include filename="$(find parts)/part.xacro"/>', '<link name="${nope}"/>')
    )
    (tmp_path / "badmesh.urdf").write_text(FLAT.replace('<box size="0.1 0.06 0.02"/>', '<mesh filename="foot.dae"/>'))
    (tmp_path / "foot.dae").write_text("<COLLADA><asset>")
    (tmp_path / "tiny.urdf").write_text(FLAT)
    (tmp_path / "size.urdf").write_text(FLAT.replace('<box size="0.1 0.06 0.02"/>', '<box size="0.1 0.06"/>'))
    (tmp_path / "origin.urdf").write_text(
        FLAT.replace('<origin xyz="0 0 -0.2" rpy="0 0 0"/>', '<origin xyz="0 0 -0.2" rpy="0 zero 0"/>')
    )
    (tmp_path / "stl.urdf").write_text(FLAT.replace('<box size="0.1 0.06 0.02"/>', '<mesh filename="foot.stl"/>'))
    (tmp_path / "foot.stl").write_text("solid foot\nfacet normal 0 0 1\n")
    (tmp_path / "orphan.urdf").write_text(FLAT.replace('<parent link="thigh"/>', ""))
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "robot.toml").write_text("")
    t = tmp_path
    return {
        "missing": (t / "none.urdf", [], f"Error: {t / 'none.urdf'}: no such file (give the robot's .urdf or .xacro)"),
        "not-urdf": (
            t / "robot.sdf",
            [],
            f"Error: {t / 'robot.sdf'}: not a URDF or xacro file (expected a name ending in .urdf, .xacro or .urdf.xacro)",
        ),
        "broken-xml": (
            t / "broken.urdf",
            [],
            f"Error: {t / 'broken.urdf'} is not well-formed XML: no element found: line 5, column 25",
        ),
        "not-robot": (
            t / "world.urdf",
            [],
            f"Error: {t / 'world.urdf'} is not a URDF: its root element is <world>, not <robot>",
        ),
        "missing-mesh": (
            t / "nomesh.urdf",
            [],
            f"Error: {t / 'nomesh.urdf'}: mesh 'meshes/gone.stl' not found (looked for {t / 'meshes' / 'gone.stl'})",
        ),
        "unknown-package": (
            t / "pkg.urdf",
            [],
            f"Error: {t / 'pkg.urdf'}: ROS package 'tiny_meshes' (in the mesh 'package://tiny_meshes/foot.stl') is not known: "
            "pass --package tiny_meshes=DIR (the folder of that package)",
        ),
        "unknown-find": (
            t / "find.xacro",
            [],
            f"Error: {t / 'find.xacro'}: ROS package 'parts' (in $(find parts)) is not known: pass --package parts=DIR (the folder of that package)",
        ),
        "xacro-undefined": (
            t / "undefined.xacro",
            [],
            f"Error: {t / 'undefined.xacro'}: xacro cannot expand it: name 'nope' is not defined when evaluating expression 'nope'",
        ),
        "bad-dae": (
            t / "badmesh.urdf",
            [],
            f"Error: {t / 'foot.dae'} (mesh 'foot.dae' of badmesh.urdf) is not well-formed COLLADA XML: no element found: line 1, column 16",
        ),
        "no-parent": (t / "orphan.urdf", [], f"Error: {t / 'orphan.urdf'}: joint 'knee' has no <parent>"),
        "box-size": (
            t / "size.urdf",
            [],
            f"Error: {t / 'size.urdf'}: link 'foot' has a collision <box size='0.1 0.06'> or <origin> that is not numbers",
        ),
        "joint-origin": (
            t / "origin.urdf",
            [],
            f"Error: {t / 'origin.urdf'}: joint 'knee' has <origin xyz='0 0 -0.2' rpy='0 zero 0'>, not three numbers each",
        ),
        "bad-stl": (t / "stl.urdf", [], f"Error: {t / 'foot.stl'} (mesh 'foot.stl' of stl.urdf) has no triangles"),
        "package-form": (
            t / "tiny.urdf",
            ["--package", "tiny"],
            "Error: --package 'tiny' must be NAME=DIR (a ROS package name and its folder, e.g. my_robot_description=./src/my_robot_description)",
        ),
        "package-dir": (
            t / "tiny.urdf",
            ["--package", f"tiny={t / 'nowhere'}"],
            f"Error: --package tiny={t / 'nowhere'}: {t / 'nowhere'} is not a folder",
        ),
        "out-not-empty": (
            t / "tiny.urdf",
            ["--out", t / "full"],
            f"Error: --out {t / 'full'} exists and is not empty: give a new folder (the import never writes into an existing robot)",
        ),
        "out-in-a-file": (
            t / "tiny.urdf",
            ["--out", t / "tiny.urdf" / "robot"],
            f"Error: --out {t / 'tiny.urdf' / 'robot'} cannot be created: {t / 'tiny.urdf'} is a file, not a folder",
        ),
        "bad-name": (
            t / "tiny.urdf",
            ["--name", "my robot"],
            "Error: --name 'my robot' must be letters, digits, '_', '-' or '.' (it names the robot and its URDF file)",
        ),
    }


@pytest.mark.parametrize(
    "case",
    [
        "missing",
        "not-urdf",
        "broken-xml",
        "not-robot",
        "missing-mesh",
        "unknown-package",
        "unknown-find",
        "xacro-undefined",
        "bad-dae",
        "no-parent",
        "box-size",
        "joint-origin",
        "bad-stl",
        "package-form",
        "package-dir",
        "out-not-empty",
        "out-in-a-file",
        "bad-name",
    ],
)
def test_a_bad_input_is_one_error_line_naming_the_file_and_leaves_no_folder(tmp_path, case):
    source, extra, expected = cases(tmp_path)[case]
    if "--out" not in extra:
        extra = [*extra, "--out", tmp_path / "new" / "out"]  # folders the import makes and removes again
    res = run(source, *extra)
    assert res.exit_code == 2 and res.output.splitlines() == [expected], res.output
    assert not (tmp_path / "new").exists() and not list(tmp_path.glob(".*import-*"))
    if case == "out-not-empty":
        assert [p.name for p in (tmp_path / "full").iterdir()] == ["robot.toml"]


def test_a_movable_link_of_mass_0_is_drafted_with_a_warning(tmp_path):
    (tmp_path / "tiny.urdf").write_text(FLAT.replace('<mass value="0.3"/>', '<mass value="0"/>'))
    assert '<mass value="0.3"/>' in FLAT
    res = run(tmp_path / "tiny.urdf", "--out", tmp_path / "robot")
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert (
        "  - link 'foot' on the movable joint 'knee' has no mass: give it the <inertial> of its part (PyBullet would give it 1 kg; robots check fails until then)"
        in lines
    )
    assert (
        "  - robots check will refuse the draft until this is fixed: tiny.urdf: link 'foot' has mass 0.0 kg; a mass must be finite and > 0 "
        "(or 0 on a link fixed to its parent, such as a sensor frame)"
    ) in lines


def test_a_task_joint_limit_that_is_not_numbers_is_one_error_line(tmp_path):
    shutil.copytree(ROOT / "robots" / "mini13", tmp_path / "src", ignore=shutil.ignore_patterns("__pycache__"))
    urdf = tmp_path / "src" / "mini13.urdf"
    text = urdf.read_text()
    knee = '<limit effort="4.0" lower="-0.05" upper="2.2" velocity="6.0" />'
    at = text.index(knee, text.index('<joint name="left_knee_pitch"'))
    urdf.write_text(text[:at] + knee.replace('"-0.05"', '"oops"') + text[at + len(knee) :])
    res = run(urdf, "--out", tmp_path / "robot")
    assert res.exit_code == 2 and res.output.splitlines()[0].startswith(
        f"Error: {urdf}: joint 'left_knee_pitch' has <limit lower='oops' upper="
    ), res.output
    assert len(res.output.splitlines()) == 1 and not (tmp_path / "robot").exists()


def test_import_into_an_empty_folder_is_allowed(tmp_path):
    (tmp_path / "tiny.urdf").write_text(FLAT)
    (tmp_path / "robot").mkdir()
    assert run(tmp_path / "tiny.urdf", "--out", tmp_path / "robot").exit_code == 0
    assert (tmp_path / "robot" / "robot.toml").is_file()


def test_the_python_api_imports_too(tmp_path):
    import lccfw

    (tmp_path / "tiny.urdf").write_text(FLAT)
    report = lccfw.import_robot(tmp_path / "tiny.urdf", tmp_path / "robot")
    assert (report.name, report.base_link, report.feet, report.folder) == (
        "tiny",
        "base",
        ("foot",),
        tmp_path / "robot",
    )
    assert report.urdf == tmp_path / "robot" / "tiny.urdf" and report.meshes == ()


# -- mini13: the project's vendor-style robot, imported from its xacro --------------------------------


@pytest.fixture(scope="module")
def mini13(tmp_path_factory):
    out = tmp_path_factory.mktemp("import") / "mini13"
    res = run(SOURCE / "urdf" / "mini13.urdf.xacro", "--out", out, "--package", f"mini13_description={SOURCE}")
    assert res.exit_code == 0, res.output
    return out, res.output


def test_mini13_is_imported_from_its_xacro_as_the_committed_folder(mini13):
    out, output = mini13
    committed = ROOT / "robots" / "mini13"
    files = sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())
    assert files == [
        "meshes/foot.stl",
        "meshes/pelvis.stl",
        "meshes/shank.stl",
        "meshes/thigh.stl",
        "meshes/torso.stl",
        "mini13.urdf",
        "robot.toml",
    ]
    for name in files:
        assert (out / name).read_bytes() == (committed / name).read_bytes(), (
            f"robots/mini13/{name} is not what the import writes: re-import it (robots/mini13/README.md)"
        )
    assert (
        "  mesh: package://mini13_description/meshes/torso.dae -> meshes/torso.stl (converted from DAE, unit 0.001 m)"
        in output.splitlines()
    )
    assert "check and fix:" not in output  # nothing for the user to fix
    meta = tomllib.loads((out / "robot.toml").read_text())
    assert meta["task"] == {
        "joints": ["back_roll", "left_hip_pitch", "left_knee_pitch"],
        "setpoints": [0.4, 1.5, 1.5],
        "lifted_foot": "left_foot",
        "suspended_joints": ["left_hip_pitch", "left_knee_pitch"],
    }
    assert meta["sole"]["center"] == [0.01, -0.005, -0.0325] and meta["sole"]["right_foot"]["center"] == [
        0.01,
        0.005,
        -0.0325,
    ]  # mirrored soles


def test_mini13_passes_robots_check_on_both_engines(mini13):
    out, _ = mini13
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(out), "--format", "json"])
    doc = json.loads(res.stdout)
    assert res.exit_code == 0 and doc["problems"] == [] and doc["failed"] == [], res.output
    masses = {c["quantity"]: c["values"] for c in doc["checks"]}["total mass [kg]"]
    assert masses == {"pinocchio": "3.290000", "mujoco": "3.290000", "pybullet": "3.290000"}


@pytest.mark.parametrize("backend", ["mujoco", "pybullet"])
def test_mini13_runs_the_protocol_with_its_task_table_alone(mini13, backend):
    from lccfw.core.config_load import load_config
    from lccfw.learning.experiment import Experiment
    from lccfw.learning.runner import run_protocol

    out, _ = mini13
    config = load_config(
        None, [f"robot='{out}'", "task.duration=0.32", "protocol.iterations=1", f"backend.name={backend}"]
    )
    res = run_protocol(Experiment(config))
    assert [s.joint for s in res.stage1] == ["back_roll", "left_hip_pitch", "left_knee_pitch"] and len(
        res.history
    ) == 12
    assert [e.diverged for e in res.history] == [False] * 12 and res.final.diverged is None  # no engine blow-up
    assert res.final.trajectory.q.shape[1] == 13 and not res.final.fell  # a 0.32 s episode, W = I: the robot stays up


def test_mini13_meshes_are_those_its_generator_writes():
    proc = subprocess.run(
        [sys.executable, str(SOURCE / "generate_meshes.py"), "--check"], capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_a_robot_without_a_back_joint_gets_the_stance_hip_roll_and_one_line_for_limits_every_joint_lacks(tmp_path):
    folder = tmp_path / "vendor"
    shutil.copytree(ROOT / "robots" / "mini13" / "meshes", folder / "meshes")
    urdf = (
        (ROOT / "robots" / "mini13" / "mini13.urdf")
        .read_text()
        .replace('<joint name="back_roll" type="revolute">', '<joint name="back_roll" type="fixed">')
    )
    (folder / "stiff.urdf").write_text(urdf.replace('effort="4.0"', 'effort="1000"'))
    res = run(folder / "stiff.urdf", "--out", tmp_path / "robot")
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert (
        "  - every joint (12) has effort limit 1000 N m, a placeholder or zero: give the actuators' real effort in [limits]"
        in lines
    )
    assert (
        "  - the robot has no back roll joint carrying the upper body: the [task] shifts the body with the stance hip roll 'right_hip_roll' instead; "
        "check the task joints and set points"
    ) in lines
    meta = tomllib.loads((tmp_path / "robot" / "robot.toml").read_text())
    # the right leg's roll axis is -x: +0.4 turns the planted leg inward, the body above it to the right
    assert meta["task"]["joints"] == ["right_hip_roll", "left_hip_pitch", "left_knee_pitch"] and meta["task"][
        "setpoints"
    ] == [0.4, 1.5, 1.5]
    assert (
        "# [limits]\n# effort = ...      # [N m], every revolute joint\n"
        in (tmp_path / "robot" / "robot.toml").read_text()
    )


def test_the_error_the_import_page_quotes_is_the_one_the_import_prints(tmp_path, monkeypatch):
    (tmp_path / "op3_description" / "urdf").mkdir(parents=True)
    (tmp_path / "op3_description" / "urdf" / "robotis_op3.urdf.xacro").write_text(
        XACRO.replace("$(find parts)", "$(find op3_description)")
    )
    monkeypatch.chdir(tmp_path)
    res = run("op3_description/urdf/robotis_op3.urdf.xacro", "--out", "robots/op3")
    assert res.exit_code == 2 and res.output.splitlines() == [doc_quote("docs/importing.md", "Error: op3_description")]


def test_a_mass_of_zero_is_accepted_on_a_fixed_link_only(tmp_path):
    from helpers import tiny_robot

    from lccfw.analysis.parity import model_problems
    from lccfw.core.exceptions import InvalidConfig

    imu = '<inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>'
    zero = '<inertial><mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/></inertial>'
    sensor = tiny_robot(tmp_path / "sensor", lambda u: u.replace(imu, zero))
    assert model_problems(load_description(sensor), ["hip"], [0.5]) == []
    foot = '<mass value="0.3"/><inertia ixx="0.001" iyy="0.002" izz="0.0015" ixy="0" ixz="0" iyz="0"/>'
    moving = tiny_robot(
        tmp_path / "moving",
        lambda u: u.replace(foot, '<mass value="0"/><inertia ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"/>'),
    )
    with pytest.raises(InvalidConfig) as err:
        load_description(moving)
    assert str(err.value) == (
        f"{moving / 'tiny.urdf'}: link 'foot' has mass 0.0 kg; a mass must be finite and > 0 (or 0 on a link fixed to its parent, such as a sensor frame)"
    )


def test_shapes_in_contact_at_the_standing_pose_are_drafted_as_an_active_exclusion_each_with_a_warning(tmp_path):
    from lccfw.analysis.parity import model_problems

    bumper = '<collision><origin xyz="0 0 0.2"/><geometry><box size="0.03 0.03 0.1"/></geometry></collision>'  # on the foot, up into the base
    (tmp_path / "bumper.urdf").write_text(
        FLAT.replace('<collision><origin xyz="0.02 0 -0.01"/>', bumper + '<collision><origin xyz="0.02 0 -0.01"/>')
    )
    res = run(tmp_path / "bumper.urdf", "--out", tmp_path / "robot")
    assert res.exit_code == 0, res.output
    assert not [line for line in res.output.splitlines() if "robots check will report" in line], res.output
    assert (
        "  - links base and foot are in contact (mujoco 50.0 mm, pybullet 50.0 mm, pinocchio (URDF shapes) 50.0 mm at "
        "the standing pose): the draft's [contact] exclude lets them pass through each other; keep the pair only if "
        "they overlap by design, else move them apart"
    ) in res.output.splitlines(), res.output
    toml = (tmp_path / "robot" / "robot.toml").read_text()
    assert toml.endswith(
        '[contact]\nexclude = [\n  ["base", "foot"],  # mujoco 50.0 mm, pybullet 50.0 mm, pinocchio (URDF shapes) 50.0 mm at the standing pose\n]\n'
    )
    assert tomllib.loads(toml)["contact"]["exclude"] == [["base", "foot"]]
    assert model_problems(load_description(tmp_path / "robot"), ["hip"], [0.5]) == []
    res = CliRunner().invoke(app, ["robots", "check", "--robot", str(tmp_path / "robot"), "--format", "json"])
    assert res.exit_code == 0 and json.loads(res.stdout)["contacts"] == [], res.output
