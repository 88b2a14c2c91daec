import ctypes.util
import json
import os
import subprocess
import sys

import numpy as np
import pytest
from PIL import Image

from lccfw.analysis.replay import load_recording, select_frames
from lccfw.core.plugins import get_registry
from lccfw.sim.render import Camera, Overlay, Pose, draw_overlay, fit_camera

BACKENDS = get_registry().names("backend")
W, H = 160, 120


def lccfw(*args, env=None):
    env = dict(os.environ if env is None else env, LCCFW_DISABLE_PLUGIN_AUTOLOAD="1")
    env.pop("LCCFW_DEBUG", None)
    return subprocess.run([sys.executable, "-m", "lccfw", *args], capture_output=True, text=True, env=env, timeout=300)


@pytest.fixture(scope="module")
def mujoco_run(tmp_path_factory):
    """A short MuJoCo run (its W = I episode falls within the 2.5 s), drawn with --render. Its
    episodes are simulated to the end (no end at the fall), so that the fall is there to draw."""
    out = tmp_path_factory.mktemp("render") / "run"
    proc = lccfw(
        "run",
        "--backend",
        "mujoco",
        "--iterations",
        "1",
        "--set",
        "task.duration=2.5",
        "--set",
        "task.end_on_fall=false",
        "--out",
        str(out),
        "--quiet",
        "--render",
    )
    assert proc.returncode == 0, proc.stderr
    return out


def _standing(description):
    return Pose(description.standing_base_position.copy(), np.array([0, 0, 0, 1.0]), description.standing_q())


def _lying(description):
    # on its back: rotated -90 degrees about y, the pelvis 5 cm above the floor
    s = np.sin(-np.pi / 4)
    return Pose(np.array([0.0, 0.0, 0.05]), np.array([0.0, s, 0.0, np.cos(-np.pi / 4)]), description.standing_q())


def _robot_mask(image, empty):
    return np.abs(image.astype(int) - empty.astype(int)).max(axis=2) > 30


# -- the camera ---------------------------------------------------------------------------------
def test_camera_projects_its_target_to_the_image_centre_and_up_to_up():
    cam = Camera(target=(0.1, -0.2, 0.3), distance=2.0, azimuth_deg=30, elevation_deg=20)
    centre, above = cam.project(np.array([[0.1, -0.2, 0.3], [0.1, -0.2, 0.5]]), 320, 240)
    np.testing.assert_allclose(centre, [160, 120], atol=1e-9)
    assert above[1] < centre[1] and abs(above[0] - 160) < 1e-6
    np.testing.assert_allclose(np.linalg.norm(cam.eye - np.array(cam.target)), 2.0)


def test_fitted_camera_keeps_every_point_inside_the_image():
    pts = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.55], [-0.6, 0.4, 0.05], [0.3, -0.2, 0.0]])
    cam = fit_camera(pts, width=W, height=H)
    px = cam.project(pts, W, H)
    assert np.all(px >= 0) and np.all(px[:, 0] <= W) and np.all(px[:, 1] <= H)
    # and is not absurdly far: the points span more than a third of the image height
    assert np.ptp(px[:, 1]) > H / 3


def test_frames_are_distinct_include_both_ends_and_crowd_where_the_robot_moves():
    t = np.arange(376) * 0.032
    motion = np.zeros(375)
    motion[40:60] = 1.0  # everything happens between 1.3 s and 1.9 s
    idx = select_frames(t, motion, 8)
    assert idx[0] == 0 and idx[-1] == 375 and len(set(idx.tolist())) == 8 and np.all(np.diff(idx) > 0)
    assert np.sum((idx >= 40) & (idx <= 60)) >= 3
    np.testing.assert_array_equal(select_frames(t[:5], motion[:4], 8), np.arange(5))


def test_overlay_is_green_over_a_supported_com_and_red_otherwise():
    cam = Camera(target=(0.0, 0.0, 0.0), distance=1.0, elevation_deg=60)
    blank = np.full((H, W, 3), 255, dtype=np.uint8)
    poly = np.array([[-0.1, -0.1], [0.1, -0.1], [0.1, 0.1], [-0.1, 0.1]])
    x, y = cam.project(np.array([[0.06, 0.06, 0.0]]), W, H)[0].astype(int)  # inside the polygon, off the CoM dot
    green = draw_overlay(blank, Overlay(np.array([0.0, 0.0, 0.25]), poly, True), cam)[y, x].astype(int)
    red = draw_overlay(blank, Overlay(np.array([0.0, 0.0, 0.25]), poly, False), cam)[y, x].astype(int)
    assert green[1] > green[0] + 30 and green[1] > green[2] + 30, green
    assert red[0] > red[1] + 30 and red[0] > red[2] + 30, red


# -- every backend's renderer draws the robot where the camera says -----------------------------------
@pytest.mark.parametrize("backend", BACKENDS)
def test_renderer_draws_the_robot_where_the_camera_projects_it(backend, description):
    from lccfw.sim.kinematics import CenterOfMassModel

    cls = get_registry().load("backend", backend)
    standing, lying = _standing(description), _lying(description)
    away = Pose(np.array([80.0, 80.0, 0.265]), standing.base_quat_xyzw, standing.q)
    cam = Camera(target=(0.0, 0.0, 0.25), distance=1.3)
    with cls.renderer(description, width=W, height=H) as renderer:
        empty = renderer.render(away, cam)
        up = renderer.render(standing, cam)
        down = renderer.render(lying, cam)
        assert up.shape == (H, W, 3) and up.dtype == np.uint8
        np.testing.assert_array_equal(renderer.render(standing, cam), up)  # the same pose, the same image
    mask_up, mask_down = _robot_mask(up, empty), _robot_mask(down, empty)
    assert 0.02 * W * H < mask_up.sum() < 0.5 * W * H
    rows_up, rows_down = np.nonzero(mask_up.any(axis=1))[0], np.nonzero(mask_down.any(axis=1))[0]
    # a standing robot is tall in the image, a lying one flat and lower down
    assert np.ptp(rows_down) < 0.6 * np.ptp(rows_up)
    assert rows_down.mean() > rows_up.mean()
    # every link origin of the standing robot projects onto (or right next to) robot pixels
    model = CenterOfMassModel(description)
    links = model.link_positions(*standing)[: len(description.links)]
    grown = np.zeros_like(mask_up)
    for dy in (-2, -1, 0, 1, 2):
        for dx in (-2, -1, 0, 1, 2):
            grown |= np.roll(np.roll(mask_up, dy, axis=0), dx, axis=1)
    px = cam.project(links, W, H).astype(int)
    assert all(grown[y, x] for x, y in px), px
    # the sole of the left foot is the URDF's red: the projection lands on the right part
    model.com(*standing)
    sole = model.sole_corners("left_foot").mean(axis=0)
    x, y = cam.project(sole[None], W, H)[0].astype(int)
    r, g, b = up[y - 1 : y + 2, x - 1 : x + 2].reshape(-1, 3).astype(int).mean(axis=0)
    assert r > g + 40 and r > b + 40, (r, g, b)


# -- the commands ---------------------------------------------------------------------------------------
def test_run_with_render_writes_filmstrips_and_gifs_of_both_episodes(mujoco_run):
    renders = mujoco_run / "renders"
    assert sorted(p.name for p in renders.iterdir()) == [
        "baseline_mujoco.gif",
        "baseline_mujoco.png",
        "final_mujoco.gif",
        "final_mujoco.png",
    ]
    strip = Image.open(renders / "baseline_mujoco.png")
    assert strip.size[0] >= 8 * 320 and strip.size[1] > 240  # eight frames at full size, the times underneath
    gif = Image.open(renders / "final_mujoco.gif")
    # 2.5 s = 78 control steps; at 10 frames per second of episode time every third 32 ms sample
    # is a frame: samples 0, 3, ..., 78 (the last sample is one of them)
    assert gif.n_frames == 27
    durations = []
    for k in range(gif.n_frames):
        gif.seek(k)
        durations.append(gif.info["duration"])
    assert set(durations) <= {90, 100} and sum(durations) == 27 * 96 // 10 * 10  # real time to 10 ms


def test_filmstrip_frames_show_the_robot_fall(mujoco_run, tmp_path):
    """The W = I episode falls: its first frame shows a standing robot, its last a robot on the floor."""
    proc = lccfw(
        "render",
        str(mujoco_run),
        "--episode",
        "baseline",
        "--backend",
        "pybullet",
        "--no-overlay",
        "--frames",
        "4",
        "--width",
        str(W),
        "--height",
        str(H),
        "--out",
        str(tmp_path),
        "--quiet",
    )
    assert proc.returncode == 0, proc.stderr
    assert "baseline_pybullet.png" in proc.stdout
    doc = json.loads((mujoco_run / "result.json").read_text())
    assert doc["baseline"]["fell"]
    rec = load_recording(mujoco_run)
    ep = rec.episode("baseline")
    from lccfw.analysis.replay import episode_camera

    cam = episode_camera(rec.description, ep, width=W, height=H)
    cls = get_registry().load("backend", "pybullet")
    with cls.renderer(rec.description, width=W, height=H) as renderer:
        empty = renderer.render(Pose(np.array([80.0, 80.0, 0.3]), ep.base_quat_xyzw[0], ep.q[0]), cam)
        first, last = (_robot_mask(renderer.render(ep.pose(i), cam), empty) for i in (0, len(ep) - 1))
    rows_first, rows_last = np.nonzero(first.any(axis=1))[0], np.nonzero(last.any(axis=1))[0]
    assert first.sum() > 0.02 * W * H and last.sum() > 0.01 * W * H  # the robot is in view in both
    assert np.ptp(rows_last) < 0.7 * np.ptp(rows_first)
    # every frame of the filmstrip the command wrote shows the robot: its blue limbs and red soles
    strip = np.asarray(Image.open(tmp_path / "baseline_pybullet.png").convert("RGB")).astype(int)
    r, g, b = strip[..., 0], strip[..., 1], strip[..., 2]
    blue = (b > r + 60) & (b > g + 30) & (r < 90)
    red = (r > g + 60) & (r > b + 60)
    for column in np.array_split(np.arange(strip.shape[1]), 4):
        assert blue[:, column].sum() > 20 and red[:, column].sum() > 3


def _assert_clean_error(proc, message):
    assert proc.returncode != 0
    assert proc.stderr.strip().splitlines() == [message], proc.stderr
    assert "Traceback" not in proc.stderr


def test_render_rejects_bad_input_in_one_line(mujoco_run, tmp_path):
    _assert_clean_error(
        lccfw("render", str(tmp_path / "nope")),
        f"Error: '{tmp_path / 'nope'}' is not a run directory (no such directory)",
    )
    _assert_clean_error(
        lccfw("render", str(tmp_path)),
        f"Error: '{tmp_path}' has no trajectory.npz: nothing to replay (an unfinished run, or not a run directory)",
    )
    _assert_clean_error(
        lccfw("render", str(mujoco_run), "--episode", "finl"),
        f"Error: 'finl' is not an episode recorded in {mujoco_run / 'trajectory.npz'} (recorded: baseline, final, "
        "stage1_back_roll, stage1_left_hip_pitch, stage1_left_knee_pitch). Did you mean 'final'?",
    )
    _assert_clean_error(
        lccfw("render", str(mujoco_run), "--backend", "mujoko"),
        "Error: 'mujoko' is not a registered backend (registered: mujoco, pybullet). Did you mean 'mujoco'?",
    )
    _assert_clean_error(lccfw("render", str(mujoco_run), "--frames", "0"), "Error: --frames must be at least 1, got 0")


def _env_without_egl():
    """EGL made unusable for MuJoCo: PyOpenGL is told to use another platform."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    return dict(env, MUJOCO_GL="egl", PYOPENGL_PLATFORM="osmesa")


def test_a_missing_opengl_stack_is_a_clear_error(mujoco_run, tmp_path):
    proc = lccfw(
        "render", str(mujoco_run), "--backend", "mujoco", "--out", str(tmp_path), "--quiet", env=_env_without_egl()
    )
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: MuJoCo cannot render: "), proc.stderr
    assert "MUJOCO_GL='egl'" in lines[0] and "--backend pybullet" in lines[0]
    # the other engine draws without OpenGL, in the same environment
    proc = lccfw(
        "render",
        str(mujoco_run),
        "--backend",
        "pybullet",
        "--episode",
        "final",
        "--out",
        str(tmp_path),
        "--quiet",
        env=_env_without_egl(),
    )
    assert proc.returncode == 0, proc.stderr


@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is not None, reason="OSMesa is installed here")
def test_a_mujoco_gl_naming_a_missing_platform_is_a_clear_error(mujoco_run, tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    proc = lccfw(
        "render",
        str(mujoco_run),
        "--backend",
        "mujoco",
        "--out",
        str(tmp_path),
        "--quiet",
        env=dict(env, MUJOCO_GL="osmesa"),
    )
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    # mujoco < 4 fails on import; mujoco 4 imports and fails when the renderer makes its context
    assert len(lines) == 1 and lines[0].startswith(
        ("Error: mujoco cannot be imported: ", "Error: MuJoCo cannot render: ")
    ), proc.stderr
    assert "MUJOCO_GL='osmesa'" in lines[0] and "unset MUJOCO_GL" in lines[0]


@pytest.mark.parametrize("backend", BACKENDS)
def test_replay_gui_without_a_display_says_so(mujoco_run, backend):
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = lccfw("replay", str(mujoco_run), "--gui", "--backend", backend, env=env)
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: no display: "), proc.stderr
    assert "lccfw render" in lines[0]


def test_replay_without_gui_prints_the_timeline_of_the_fall(mujoco_run):
    proc = lccfw("replay", str(mujoco_run), "--episode", "baseline", "--every", "0.5")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[1].split()[:3] == ["t", "[s]", "base"]
    rows = lines[2:-1]
    assert len(rows) == 6  # 0, 0.48, 0.96, 1.44, 1.92 and the last sample, 2.5 s
    assert "two feet" in rows[0] and "left_foot, right_foot" in rows[0]
    assert "on ground" in rows[-1]


def test_render_and_replay_modules_import_no_simulator():
    code = "import sys, lccfw.sim.render, lccfw.analysis.replay, lccfw.cli; print(sorted(m for m in ('pybullet', 'mujoco', 'pinocchio') if m in sys.modules))"
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"


def test_mujoco_renders_headless_even_when_mujoco_was_imported_first(description):
    """``import mujoco`` before lccfw picks GLFW (no MUJOCO_GL yet); without a display lccfw uses EGL."""
    code = (
        "import mujoco, numpy as np\n"
        "from lccfw.robot import load_description\n"
        "from lccfw.sim.render import Camera, Pose\n"
        "from lccfw.backends.mujoco_ import MuJoCoRobot\n"
        "d = load_description('humanoid25')\n"
        "with MuJoCoRobot.renderer(d, width=64, height=48) as r:\n"
        "    img = r.render(Pose(d.standing_base_position, np.array([0, 0, 0, 1.0]), d.standing_q()), Camera())\n"
        "print(img.shape, int(img.std() > 10))\n"
    )
    env = {
        k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")
    }
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split()[-1] == "1" and "(48, 64, 3)" in proc.stdout


def test_run_render_failure_says_the_run_is_complete(tmp_path):
    out = tmp_path / "run"
    env = _env_without_egl()
    proc = lccfw(
        "run",
        "--backend",
        "mujoco",
        "--iterations",
        "0",
        "--set",
        "task.duration=0.32",
        "--out",
        str(out),
        "--quiet",
        "--render",
        env=env,
    )
    assert proc.returncode != 0 and "Traceback" not in proc.stderr
    assert (out / "result.json").is_file() and "Run finished" in proc.stdout
    last = proc.stderr.strip().splitlines()[-1]
    assert last.startswith(
        f"Error: the run in {out} is complete, but its episodes could not be drawn: MuJoCo cannot render: "
    )
