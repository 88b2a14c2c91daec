"""Checks on the humanoid25 robot description (robots/humanoid25).

The URDF is loaded from disk by Pinocchio (kinematics, masses, collision
distances) and by PyBullet (loading only).  Sign conventions are verified
geometrically by forward kinematics, not by joint names.
"""

from __future__ import annotations

import subprocess
import sys
import tomllib
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

pin = pytest.importorskip("pinocchio")

ROBOT_DIR = Path(__file__).resolve().parents[1] / "robots" / "humanoid25"
URDF = ROBOT_DIR / "humanoid25.urdf"
TOML = ROBOT_DIR / "robot.toml"

JOINT_NAMES = [
    "back_roll",
    "neck_yaw",
    "neck_pitch",
    "left_shoulder_pitch",
    "left_shoulder_roll",
    "left_upper_arm_yaw",
    "left_elbow_pitch",
    "left_wrist_yaw",
    "right_shoulder_pitch",
    "right_shoulder_roll",
    "right_upper_arm_yaw",
    "right_elbow_pitch",
    "right_wrist_yaw",
    "left_hip_yaw",
    "left_hip_roll",
    "left_hip_pitch",
    "left_knee_pitch",
    "left_ankle_pitch",
    "left_ankle_roll",
    "right_hip_yaw",
    "right_hip_roll",
    "right_hip_pitch",
    "right_knee_pitch",
    "right_ankle_pitch",
    "right_ankle_roll",
]


# ---------------------------------------------------------------------------
# fixtures / helpers
# ---------------------------------------------------------------------------


@pytest.fixture(scope="module")
def meta() -> dict:
    with TOML.open("rb") as fh:
        return tomllib.load(fh)


@pytest.fixture(scope="module")
def tree() -> ET.ElementTree:
    return ET.parse(URDF)


@pytest.fixture(scope="module")
def model():
    return pin.buildModelFromUrdf(str(URDF), pin.JointModelFreeFlyer())


class Kin:
    """Forward kinematics helper around a pinocchio model."""

    def __init__(self, model, base_position):
        self.model = model
        self.data = model.createData()
        self.base = np.asarray(base_position, dtype=float)

    def q(self, **angles) -> np.ndarray:
        q = pin.neutral(self.model)
        q[:3] = self.base
        for name, value in angles.items():
            jid = self.model.getJointId(name)
            assert jid < self.model.njoints, name
            q[self.model.idx_qs[jid]] = value
        return q

    def placements(self, **angles) -> dict:
        q = self.q(**angles)
        pin.framesForwardKinematics(self.model, self.data, q)
        return {
            f.name: self.data.oMf[i].copy() for i, f in enumerate(self.model.frames) if f.type == pin.FrameType.BODY
        }

    def pos(self, link: str, **angles) -> np.ndarray:
        return self.placements(**angles)[link].translation.copy()


@pytest.fixture(scope="module")
def kin(model, meta) -> Kin:
    return Kin(model, meta["standing"]["base_position"])


def _floats(s: str) -> np.ndarray:
    return np.array([float(x) for x in s.split()])


def _collision_shapes(tree):
    """Yield (link, origin xyz, geometry element) for every <collision>."""
    for link in tree.getroot().findall("link"):
        for col in link.findall("collision"):
            origin = col.find("origin")
            rpy = _floats(origin.get("rpy", "0 0 0")) if origin is not None else np.zeros(3)
            assert np.allclose(rpy, 0.0), "helper assumes rpy = 0"
            xyz = _floats(origin.get("xyz", "0 0 0")) if origin is not None else np.zeros(3)
            yield link.get("name"), xyz, col.find("geometry")[0]


def _z_extent(R: np.ndarray, c: np.ndarray, geom: ET.Element) -> tuple[float, float]:
    """(min z, max z) in the world of a primitive with rotation R, centre c."""
    if geom.tag == "box":
        half = _floats(geom.get("size")) / 2.0
        h = float(np.abs(R[2, :]) @ half)
    elif geom.tag == "sphere":
        h = float(geom.get("radius"))
    elif geom.tag == "cylinder":
        r, length = float(geom.get("radius")), float(geom.get("length"))
        cz = abs(R[2, 2])
        h = cz * length / 2.0 + r * np.sqrt(max(0.0, 1.0 - cz * cz))
    else:  # pragma: no cover - other shapes are rejected by another test
        raise AssertionError(geom.tag)
    return c[2] - h, c[2] + h


# ---------------------------------------------------------------------------
# file-level checks
# ---------------------------------------------------------------------------


def test_urdf_is_up_to_date_with_generator():
    res = subprocess.run(
        [sys.executable, str(ROBOT_DIR / "generate.py"), "--check"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0, res.stdout + res.stderr


def test_only_primitive_shapes(tree):
    text = URDF.read_text(encoding="utf-8")
    assert "<mesh" not in text
    assert "package://" not in text
    assert "xacro" not in text
    tags = {geom[0].tag for geom in tree.getroot().iter("geometry")}
    assert tags and tags <= {"box", "cylinder", "sphere"}, tags
    for geom in tree.getroot().iter("geometry"):
        assert len(geom) == 1


def test_urdf_joint_order_and_attributes(tree):
    joints = tree.getroot().findall("joint")
    assert [j.get("name") for j in joints] == JOINT_NAMES
    for j in joints:
        assert j.get("type") == "revolute", j.get("name")
        lim = j.find("limit")
        assert float(lim.get("effort")) == 10.0
        assert float(lim.get("velocity")) == 6.0
        assert float(lim.get("lower")) < float(lim.get("upper"))
        dyn = j.find("dynamics")
        assert float(dyn.get("damping")) == pytest.approx(0.01)
        assert float(dyn.get("friction")) == 0.0


def test_pelvis_inertial_frame_is_link_frame(tree):
    pelvis = [l for l in tree.getroot().findall("link") if l.get("name") == "pelvis"]
    assert len(pelvis) == 1
    origin = pelvis[0].find("inertial/origin")
    assert np.allclose(_floats(origin.get("xyz")), 0.0)
    assert np.allclose(_floats(origin.get("rpy", "0 0 0")), 0.0)


# ---------------------------------------------------------------------------
# pinocchio model
# ---------------------------------------------------------------------------


def test_pinocchio_dimensions_names_and_limits(model, tree):
    assert model.nq == 32 and model.nv == 31
    assert model.njoints == 27  # universe + free flyer + 25
    names = list(model.names)[2:]
    # pinocchio orders joints depth-first; compare as a name -> index map
    assert sorted(names) == sorted(JOINT_NAMES)
    assert len(set(names)) == 25
    urdf_limits = {
        j.get("name"): (float(j.find("limit").get("lower")), float(j.find("limit").get("upper")))
        for j in tree.getroot().findall("joint")
    }
    for name in JOINT_NAMES:
        jid = model.getJointId(name)
        jm = model.joints[jid]
        assert jm.nq == 1 and jm.nv == 1, name
        assert jm.shortname().startswith("JointModelR") and "RUB" not in jm.shortname(), name
        iv, iq = jm.idx_v, jm.idx_q
        assert model.effortLimit[iv] == 10.0, name
        assert model.velocityLimit[iv] == 6.0, name
        lo, hi = urdf_limits[name]
        assert model.lowerPositionLimit[iq] == pytest.approx(lo)
        assert model.upperPositionLimit[iq] == pytest.approx(hi)


def test_total_mass_and_standing_height(model, kin, tree):
    total = pin.computeTotalMass(model)
    assert 6.5 <= total <= 7.5, total
    placements = kin.placements()
    zmax, zmin = -np.inf, np.inf
    for link, xyz, geom in _collision_shapes(tree):
        M = placements[link]
        lo, hi = _z_extent(M.rotation, M.rotation @ xyz + M.translation, geom)
        zmax, zmin = max(zmax, hi), min(zmin, lo)
    assert 0.45 <= zmax <= 0.6, zmax
    # nothing below the floor at the standing base position
    assert zmin == pytest.approx(0.0, abs=1e-9)


def test_sole_centres_on_floor(kin, meta):
    assert meta["base_link"] == "pelvis"
    placements = kin.placements()
    center = np.asarray(meta["sole"]["center"], dtype=float)
    for foot in meta["feet"]:
        M = placements[foot]
        sole = M.rotation @ center + M.translation
        assert abs(sole[2]) < 1e-9, (foot, sole)
        # feet flat: foot z-axis is world z
        assert M.rotation[2, 2] == pytest.approx(1.0, abs=1e-12)


def test_sole_rectangle_matches_foot_box(tree, meta):
    foot = [l for l in tree.getroot().findall("link") if l.get("name") == "left_foot"][0]
    col = foot.find("collision")
    c = _floats(col.find("origin").get("xyz"))
    size = _floats(col.find("geometry/box").get("size"))
    assert np.allclose(meta["sole"]["center"], [c[0], c[1], c[2] - size[2] / 2])
    assert np.allclose(meta["sole"]["half_extents"], size[:2] / 2)


@pytest.fixture(scope="module")
def collision(model):
    """Pinocchio geometry model with every collision pair whose links are not
    parent/child (MuJoCo's default filter); needs collision support."""
    if not pin.WITH_COLLISION:
        pytest.skip("pinocchio without collision support")
    gm = pin.buildGeomFromUrdf(model, str(URDF), pin.GeometryType.COLLISION)
    objs = list(gm.geometryObjects)
    for a in range(len(objs)):
        for b in range(a + 1, len(objs)):
            ja, jb = objs[a].parentJoint, objs[b].parentJoint
            if ja == jb or model.parents[ja] == jb or model.parents[jb] == ja:
                continue
            gm.addCollisionPair(pin.CollisionPair(a, b))
    assert len(gm.collisionPairs) > 50
    return gm, pin.GeometryData(gm), model.createData()


TASK_GOAL = {"back_roll": 0.4, "left_hip_pitch": 1.5, "left_knee_pitch": 1.5}


@pytest.mark.parametrize(
    "pose",
    ["zero", "standing", "standing+task_goal", "standing+hip_max"],
)
def test_no_collision_overlap(model, kin, meta, collision, pose):
    """No two collision geoms that are not parent/child overlap at q = 0, in
    the standing pose, or in the one-leg task goal pose (built on standing)."""
    gm, gd, data = collision
    angles = {}
    if pose != "zero":
        angles.update(meta["standing"]["joints"])
    if pose == "standing+task_goal":
        angles.update(TASK_GOAL)
    if pose == "standing+hip_max":
        angles.update(left_hip_pitch=1.8, left_knee_pitch=2.4)
    pin.computeDistances(model, data, gm, gd, kin.q(**angles))
    dmin, pair = min(
        (r.min_distance, (gm.geometryObjects[cp.first].name, gm.geometryObjects[cp.second].name))
        for r, cp in zip(gd.distanceResults, gm.collisionPairs)
    )
    assert dmin > 0.004, (dmin, pair)


# ---------------------------------------------------------------------------
# sign conventions (geometric, by forward kinematics)
# ---------------------------------------------------------------------------


def test_back_roll_positive_tilts_upper_body_right(kin):
    head0 = kin.pos("head")
    P = kin.placements(back_roll=0.4)
    assert P["head"].translation[1] < head0[1] - 0.05  # towards -y (right)
    z_torso = P["torso"].rotation[:, 2]
    assert z_torso[1] < -0.3


def test_left_hip_pitch_positive_swings_thigh_forward(kin):
    knee0 = kin.pos("left_shank")
    knee = kin.pos("left_shank", left_hip_pitch=1.5)
    assert knee[0] > knee0[0] + 0.05  # forward
    assert knee[2] > knee0[2] + 0.05  # up
    # the other leg does not move
    assert np.allclose(kin.pos("right_shank", left_hip_pitch=1.5), kin.pos("right_shank"))


def test_left_knee_positive_folds_shank_back(kin):
    P = kin.placements(left_hip_pitch=1.5, left_knee_pitch=1.5)
    knee = P["left_shank"].translation
    ankle = P["left_ankle_link"].translation
    # hip +1.5 (axis -y) and knee +1.5 (axis +y) cancel: the shank hangs
    # vertically, so the ankle is directly below (not in front of) the knee
    assert ankle[0] <= knee[0] + 1e-9
    shank_dir = (ankle - knee) / np.linalg.norm(ankle - knee)
    assert shank_dir[2] < -0.95  # shank points roughly down
    # folding the knee a little further puts the ankle clearly behind the knee
    P = kin.placements(left_hip_pitch=1.5, left_knee_pitch=1.8)
    assert P["left_ankle_link"].translation[0] < P["left_shank"].translation[0] - 0.02

    ankle0 = kin.pos("left_ankle_link")
    ankle1 = kin.pos("left_ankle_link", left_knee_pitch=1.5)
    assert ankle1[0] < ankle0[0] - 0.05  # backward
    assert ankle1[2] > ankle0[2] + 0.05  # up


def test_other_pitch_and_roll_signs(kin):
    # shoulder pitch + raises the arm forward, elbow + flexes forearm forward
    h0 = kin.pos("left_hand")
    assert kin.pos("left_hand", left_shoulder_pitch=1.5)[0] > h0[0] + 0.1
    assert kin.pos("right_hand", right_shoulder_pitch=1.5)[0] > h0[0] + 0.1
    assert kin.pos("left_hand", left_elbow_pitch=1.5)[0] > h0[0] + 0.05
    # ankle pitch + lifts the toes
    P0, P1 = kin.placements(), kin.placements(left_ankle_pitch=0.3)
    toe = np.array([0.075, 0.0, -0.035])
    assert (P1["left_foot"].act(toe))[2] > (P0["left_foot"].act(toe))[2] + 0.01
    # neck pitch + nods the head down (head sphere centre moves forward)
    h = kin.placements(neck_pitch=0.5)["head"].act(np.array([0.0, 0.0, 0.04]))
    assert h[0] > 0.01


def test_standing_pose_abducts_arms(kin, meta):
    joints = meta["standing"]["joints"]
    assert set(joints) <= set(JOINT_NAMES)
    P0, P1 = kin.placements(), kin.placements(**joints)
    assert P1["left_hand"].translation[1] >= P0["left_hand"].translation[1]
    assert P1["right_hand"].translation[1] <= P0["right_hand"].translation[1]
    # feet unaffected by the standing joint angles
    for foot in meta["feet"]:
        assert np.allclose(P1[foot].translation, P0[foot].translation)


def test_left_right_mirror_symmetry(kin):
    P = kin.placements()
    left = [n for n in P if n.startswith("left_")]
    assert len(left) == 11
    for name in left:
        a = P[name].translation
        b = P["right_" + name[len("left_") :]].translation
        assert np.allclose(a * [1, -1, 1], b, atol=1e-12), name
        assert a[1] > 0


# ---------------------------------------------------------------------------
# PyBullet loading
# ---------------------------------------------------------------------------


def test_pybullet_loads_same_joints():
    p = pytest.importorskip("pybullet")
    cid = p.connect(p.DIRECT)
    try:
        body = p.loadURDF(str(URDF), [0, 0, 0.265], physicsClientId=cid)
        n = p.getNumJoints(body, physicsClientId=cid)
        assert n == 25
        infos = [p.getJointInfo(body, i, physicsClientId=cid) for i in range(n)]
        assert [i[1].decode() for i in infos] == JOINT_NAMES
        for info in infos:
            assert info[2] == p.JOINT_REVOLUTE
            assert info[10] == 10.0  # jointMaxForce
            assert info[11] == 6.0  # jointMaxVelocity
        # base reported at the pelvis link origin (inertial frame == link frame)
        dyn = p.getDynamicsInfo(body, -1, physicsClientId=cid)
        assert np.allclose(dyn[3], 0.0) and np.allclose(dyn[4], [0, 0, 0, 1])
        pos, _ = p.getBasePositionAndOrientation(body, physicsClientId=cid)
        assert np.allclose(pos, [0, 0, 0.265])
        assert dyn[0] == pytest.approx(1.2)
    finally:
        p.disconnect(cid)
