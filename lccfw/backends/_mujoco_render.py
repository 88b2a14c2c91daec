"""Pictures of the MuJoCo backend: an offscreen renderer and a passive viewer, both kinematic
(they pose a drawing model built from the URDF's visual geoms; no physics)."""

from __future__ import annotations

import os
import re
import sys
import threading

import numpy as np

from lccfw.backends._mujoco_constants import mujoco
from lccfw.core.description import RobotDescription
from lccfw.core.exceptions import RenderError, SimulationError
from lccfw.sim.render import Camera, Pose, Renderer, Viewer

__all__ = ["MuJoCoRenderer", "MuJoCoViewer"]


# -- pictures ---------------------------------------------------------------------------------------
class _PosedModel:
    """A model made for drawing: the URDF's visual geoms (MuJoCo's URDF import drops them unless
    told otherwise), a checkered floor, a light, a free base; posed by writing ``qpos``."""

    def __init__(self, description: RobotDescription, *, width: int = 640, height: int = 480) -> None:
        text = description.urdf.read_text()
        # the URDF extension element <mujoco><compiler .../></mujoco> keeps the visual geoms
        text, n = re.subn(
            r"(<robot\b[^>]*>)",
            r'\1<mujoco><compiler discardvisual="false" fusestatic="false"/></mujoco>',
            text,
            count=1,
        )
        try:
            if n != 1:
                raise ValueError("no <robot> element")
            spec = mujoco.MjSpec.from_string(text)
            spec.meshdir = str((description.source_urdf or description.urdf).parent)
        except Exception as exc:
            raise SimulationError(f"MuJoCo could not load {description.urdf} for drawing: {exc}") from exc
        for geom in spec.geoms:
            if geom.contype or geom.conaffinity:
                geom.group = 3  # collision geometry: hidden (the visual geoms are group 1)
        base = spec.body(description.base_link)
        base.add_freejoint(name="base_free_joint")
        spec.add_texture(
            name="lccfw_floor",
            type=mujoco.mjtTexture.mjTEXTURE_2D,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
            rgb1=[0.92, 0.92, 0.95],
            rgb2=[0.62, 0.70, 0.88],
            width=256,
            height=256,
        )
        mat = spec.add_material(name="lccfw_floor", texrepeat=[1.0, 1.0], texuniform=True, reflectance=0.0)
        mat.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "lccfw_floor"
        spec.worldbody.add_geom(
            name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0.0, 0.0, 1.0], material="lccfw_floor", group=2
        )
        spec.add_texture(
            name="lccfw_sky",
            type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
            builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
            rgb1=[1.0, 1.0, 1.0],
            rgb2=[0.75, 0.8, 0.9],
            width=64,
            height=64,
        )
        # no shadows: on a software OpenGL (llvmpipe, as on headless servers) they cost 100 ms a frame
        spec.worldbody.add_light(
            type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
            pos=[0, 0, 3],
            dir=[-0.4, 0.2, -1.0],
            castshadow=False,
            diffuse=[0.6, 0.6, 0.6],
        )
        spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
        spec.visual.headlight.diffuse = [0.4, 0.4, 0.4]
        spec.visual.global_.offwidth = max(640, int(width))
        spec.visual.global_.offheight = max(480, int(height))
        spec.visual.map.zfar = 200.0
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.qadr = np.array([m.jnt_qposadr[m.joint(n).id] for n in description.joint_names], dtype=int)
        self.base_adr = m.jnt_qposadr[m.joint("base_free_joint").id]

    def place(self, pose: Pose) -> None:
        d, a = self.data, self.base_adr
        x, y, z, w = np.asarray(pose.base_quat_xyzw, dtype=float)
        d.qpos[a : a + 3] = pose.base_position
        d.qpos[a + 3 : a + 7] = np.array([w, x, y, z]) / np.linalg.norm([w, x, y, z])
        d.qpos[self.qadr] = pose.q
        mujoco.mj_kinematics(self.model, d)
        mujoco.mj_camlight(self.model, d)

    def free_camera(self, camera: Camera, cam: mujoco.MjvCamera | None = None) -> mujoco.MjvCamera:
        """lccfw's camera as MuJoCo's free camera (its azimuth/elevation are the viewing direction)."""
        cam = cam if cam is not None else mujoco.MjvCamera()
        cam.type = mujoco.mjtCamera.mjCAMERA_FREE
        cam.lookat[:] = camera.target
        cam.distance = camera.distance
        cam.azimuth = camera.azimuth_deg + 180.0
        cam.elevation = -camera.elevation_deg
        self.model.vis.global_.fovy = camera.fovy_deg
        return cam


def _chosen_gl() -> str:
    """The MUJOCO_GL that MuJoCo read when it was first imported (a later change has no effect)."""
    chosen = sys.modules.get("mujoco.rendering.classic.gl_context")
    return str(getattr(chosen, "_MUJOCO_GL", os.environ.get("MUJOCO_GL", "")))


def _gl_hint() -> str:
    return (
        f"MUJOCO_GL={_chosen_gl()!r} when mujoco was imported; unset MUJOCO_GL for lccfw's default (egl), or install "
        "what it names: headless rendering needs EGL (Debian/Ubuntu: apt-get install libegl1) or OSMesa (apt-get install "
        "libosmesa6, then MUJOCO_GL=osmesa); or render with --backend pybullet, which needs no OpenGL"
    )


def _gl_context(width: int, height: int):
    """An OpenGL context for offscreen rendering: the platform MUJOCO_GL chose, except that when
    mujoco was imported without MUJOCO_GL (so it chose GLFW, which needs a display) on a Linux
    machine without a display, EGL is used, as lccfw's own import of mujoco would have chosen."""
    from mujoco.rendering.classic import gl_context

    headless = sys.platform.startswith("linux") and not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if _chosen_gl() == "" and headless:
        from mujoco.egl import GLContext
    else:
        GLContext = getattr(gl_context, "GLContext", None)
        if GLContext is None:
            raise RenderError(f"MuJoCo has no OpenGL platform (MUJOCO_GL={_chosen_gl()!r})")
    # A context whose __init__ fails (no libOSMesa, no EGL device) is still finalised, and mujoco's
    # GLContext.__del__ then raises on the attribute __init__ never set, which Python prints as a
    # traceback at exit. Give it a freeable empty state before __init__ runs.
    context = GLContext.__new__(GLContext)
    context._context = None
    context._buffer = None
    context.__init__(width, height)
    return context


class MuJoCoRenderer(Renderer):
    """MuJoCo's OpenGL renderer (the calls of ``mujoco.Renderer``), headless through EGL."""

    engine = "mujoco"

    def __init__(self, description: RobotDescription, *, width: int, height: int) -> None:
        super().__init__(width=width, height=height)
        self._posed = _PosedModel(description, width=width, height=height)
        self._gl = self._context = None
        m = self._posed.model
        try:
            self._gl = _gl_context(self.width, self.height)
            self._gl.make_current()
            self._context = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_150.value)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        except RenderError:
            raise
        except Exception as exc:  # ImportError, RuntimeError, mujoco.FatalError: no usable OpenGL context
            self.close()
            raise RenderError(f"MuJoCo cannot render: {type(exc).__name__}: {exc} ({_gl_hint()})") from None
        self._scene = mujoco.MjvScene(m, maxgeom=1000)
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)
        self._camera = mujoco.MjvCamera()
        self._option = mujoco.MjvOption()

    def render(self, pose: Pose, camera: Camera) -> np.ndarray:
        if self._context is None:
            raise RenderError("the MuJoCo renderer was closed")
        posed = self._posed
        posed.place(pose)
        cam = posed.free_camera(camera, self._camera)
        self._gl.make_current()
        mujoco.mjv_updateScene(
            posed.model, posed.data, self._option, None, cam, mujoco.mjtCatBit.mjCAT_ALL.value, self._scene
        )
        mujoco.mjr_render(self._rect, self._scene, self._context)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self._rect, self._context)
        return np.flipud(rgb).copy()  # OpenGL's first row is the bottom one

    def close(self) -> None:
        if self._context is not None:
            self._gl.make_current()
            self._context.free()
            self._context = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None


class MuJoCoViewer(Viewer):
    """MuJoCo's interactive viewer (``mujoco.viewer.launch_passive``; needs a display)."""

    def __init__(self, description: RobotDescription, *, camera: Camera) -> None:
        if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")) and sys.platform.startswith("linux"):
            raise RenderError(
                "no display: neither $DISPLAY nor $WAYLAND_DISPLAY is set, so the MuJoCo viewer cannot open a window "
                "(run it in a desktop session or with X forwarding; `lccfw render` makes images headless)"
            )
        self._posed = _PosedModel(description)
        try:
            import mujoco.viewer

            before = set(threading.enumerate())
            self._handle = mujoco.viewer.launch_passive(
                self._posed.model, self._posed.data, show_left_ui=False, show_right_ui=False
            )
            self._threads = [t for t in threading.enumerate() if t not in before]
        except Exception as exc:
            raise RenderError(f"the MuJoCo viewer could not open a window: {type(exc).__name__}: {exc}") from None
        with self._handle.lock():
            self._posed.free_camera(camera, self._handle.cam)

    def show(self, pose: Pose, time: float) -> None:
        with self._handle.lock():
            self._posed.place(pose)
            self._posed.data.time = time
        self._handle.sync()

    def is_running(self) -> bool:
        return self._handle is not None and self._handle.is_running()

    def close(self) -> None:
        if self._handle is not None:
            handle, self._handle = self._handle, None
            handle.close()
            # the window closes on the viewer's own thread: wait for it to finish (exiting the
            # process while it still tears down its window crashes the interpreter in GLFW)
            for thread in self._threads:
                thread.join(timeout=5.0)
