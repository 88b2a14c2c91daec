"""Pictures of the robot: the camera, the renderer and viewer interfaces, overlays, filmstrips, GIFs.

Engine-free: a backend that can draw the robot provides a :class:`Renderer` (headless images) and
optionally a :class:`Viewer` (a window), through :meth:`lccfw.sim.robot.Robot.renderer` and
:meth:`lccfw.sim.robot.Robot.viewer`. Both are *kinematic*: they put the robot into a given pose (base
pose and every joint angle) and draw it; they never step the physics. Everything else here (camera
framing, overlays of the centre of mass and the support polygon, filmstrip and GIF composition)
works on the images they return, the same way for every engine.

Conventions: world z is up, the floor is z = 0, the robot faces +x, its left is +y. Images are
``uint8`` arrays of shape (height, width, 3), row 0 at the top.
"""

from __future__ import annotations

import io
from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import numpy as np

from lccfw.core.io import atomic_write_bytes

__all__ = [
    "Pose",
    "Camera",
    "fit_camera",
    "Renderer",
    "Viewer",
    "Overlay",
    "draw_overlay",
    "write_filmstrip",
    "write_gif",
]


class Pose(NamedTuple):
    """Where the robot is: base link frame and every joint angle (URDF joint order)."""

    base_position: np.ndarray  # [m]
    base_quat_xyzw: np.ndarray
    q: np.ndarray  # [rad]


@dataclass(frozen=True)
class Camera:
    """A perspective camera looking at ``target`` from ``distance`` [m].

    ``azimuth_deg`` is the direction from the target to the eye, measured in the floor plane from
    +x towards +y (0: in front of the robot, 90: on its left); ``elevation_deg`` is the angle of
    the eye above the horizontal plane through the target; ``fovy_deg`` the vertical field of view.
    The matrices are OpenGL's (column vectors, clip space), so that a point projects to the same
    pixel in every engine that is handed the same camera.
    """

    target: tuple[float, float, float] = (0.0, 0.0, 0.25)
    distance: float = 1.4
    azimuth_deg: float = 35.0
    elevation_deg: float = 18.0
    fovy_deg: float = 40.0

    @property
    def forward(self) -> np.ndarray:
        """Unit viewing direction (from the eye to the target)."""
        az, el = np.radians(self.azimuth_deg), np.radians(self.elevation_deg)
        return -np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])

    @property
    def eye(self) -> np.ndarray:
        return np.asarray(self.target, dtype=float) - self.distance * self.forward

    def view_matrix(self) -> np.ndarray:
        """4x4 world -> camera (OpenGL look-at with world z up)."""
        f = self.forward
        s = np.cross(f, [0.0, 0.0, 1.0])
        s /= np.linalg.norm(s)
        u = np.cross(s, f)
        m = np.eye(4)
        m[0, :3], m[1, :3], m[2, :3] = s, u, -f
        m[:3, 3] = -m[:3, :3] @ self.eye
        return m

    def projection_matrix(self, aspect: float, near: float = 0.01, far: float = 20.0) -> np.ndarray:
        """4x4 camera -> clip space for a width/height ``aspect``."""
        t = 1.0 / np.tan(np.radians(self.fovy_deg) / 2)
        m = np.zeros((4, 4))
        m[0, 0], m[1, 1] = t / aspect, t
        m[2, 2], m[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
        m[3, 2] = -1.0
        return m

    def project(self, points: np.ndarray, width: int, height: int) -> np.ndarray:
        """Pixel coordinates (k, 2) (x right, y down, pixel centres at .5) of world points (k, 3)."""
        pts = np.atleast_2d(np.asarray(points, dtype=float))
        homo = np.c_[pts, np.ones(len(pts))]
        clip = homo @ (self.projection_matrix(width / height) @ self.view_matrix()).T
        ndc = clip[:, :2] / clip[:, 3:4]
        return np.c_[(ndc[:, 0] + 1) / 2 * width, (1 - ndc[:, 1]) / 2 * height]


def fit_camera(
    points: np.ndarray,
    *,
    width: int,
    height: int,
    azimuth_deg: float = 35.0,
    elevation_deg: float = 18.0,
    fovy_deg: float = 40.0,
    pad: float = 0.06,
    margin: float = 0.04,
) -> Camera:
    """A fixed camera that keeps every point of ``points`` (k, 3) [m], grown by ``pad`` [m] in
    every direction, inside the image with ``margin`` (fraction of the image) to spare.

    Used with every link position of a whole episode, the robot stays in view standing and fallen.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    offsets = np.vstack([np.zeros(3), pad * np.eye(3), -pad * np.eye(3)])
    grown = (pts[:, None, :] + offsets[None]).reshape(-1, 3)
    lo, hi = grown.min(axis=0), grown.max(axis=0)
    target = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (max(lo[2], 0.0) + hi[2]) / 2)

    def fits(distance: float) -> bool:
        cam = Camera(target, distance, azimuth_deg, elevation_deg, fovy_deg)
        if np.any((grown - cam.eye) @ cam.forward <= 0.05):
            return False
        px = cam.project(grown, width, height)
        return bool(
            px[:, 0].min() >= margin * width
            and px[:, 0].max() <= (1 - margin) * width
            and px[:, 1].min() >= margin * height
            and px[:, 1].max() <= (1 - margin) * height
        )

    near, far = 0.05, 1.0
    while not fits(far) and far < 1e4:
        near, far = far, far * 2
    for _ in range(30):  # the image of the points shrinks as the camera backs away: bisect
        mid = (near + far) / 2
        near, far = (near, mid) if fits(mid) else (mid, far)
    return Camera(target, far, azimuth_deg, elevation_deg, fovy_deg)


class Renderer(ABC):
    """Headless images of one robot on the floor, posed kinematically (no physics).

    Call order::

        renderer = Backend.renderer(description, width=320, height=240)
        (renderer.render(pose, camera) -> image)*
        renderer.close()

    ``render`` returns a new (height, width, 3) ``uint8`` array drawn through ``camera`` exactly
    as :meth:`Camera.project` maps world points to pixels.
    """

    #: the engine that draws (for file names and messages)
    engine: str = ""

    def __init__(self, *, width: int, height: int) -> None:
        self.width = int(width)
        self.height = int(height)

    @abstractmethod
    def render(self, pose: Pose, camera: Camera) -> np.ndarray:
        """The robot in ``pose`` seen through ``camera``."""

    @abstractmethod
    def close(self) -> None:
        """Release the engine (idempotent)."""

    def __enter__(self) -> Renderer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Viewer(ABC):
    """An interactive window (the engine's own GUI) showing the robot posed kinematically.

    Call order::

        viewer = Backend.viewer(description, camera=camera)   # RenderError without a display
        while viewer.is_running(): viewer.show(pose, time)
        viewer.close()
    """

    @abstractmethod
    def show(self, pose: Pose, time: float) -> None:
        """Put the robot into ``pose`` and refresh the window (``time`` [s] is for the caption)."""

    @abstractmethod
    def is_running(self) -> bool:
        """False once the user closed the window."""

    @abstractmethod
    def close(self) -> None:
        """Close the window (idempotent)."""


class Overlay(NamedTuple):
    """What is drawn on the floor: the CoM, its ground projection and the support polygon."""

    com: np.ndarray  # world CoM (3,) [m]
    support_polygon: np.ndarray  # (k, 2) convex polygon on the floor [m]; empty: no foot on the floor
    supported: bool  # the CoM projection is inside the support polygon


def draw_overlay(image: np.ndarray, overlay: Overlay, camera: Camera) -> np.ndarray:
    """``image`` with the support polygon (green: CoM projection inside, red: outside) and the CoM
    (a ring, a dashed line down to the floor and a dot where it meets it) drawn on top."""
    from PIL import Image, ImageDraw

    h, w = image.shape[:2]
    base = Image.fromarray(np.ascontiguousarray(image[:, :, :3])).convert("RGBA")
    layer = Image.new("RGBA", base.size, (0, 0, 0, 0))
    draw = ImageDraw.Draw(layer)
    colour = (40, 200, 60) if overlay.supported else (230, 40, 40)
    poly = np.asarray(overlay.support_polygon, dtype=float).reshape(-1, 2)
    if len(poly) >= 2:
        px = [tuple(p) for p in camera.project(np.c_[poly, np.full(len(poly), 0.001)], w, h)]
        if len(px) >= 3:
            draw.polygon(px, fill=colour + (70,), outline=colour + (255,), width=2)
        else:
            draw.line(px, fill=colour + (255,), width=2)
    com = np.asarray(overlay.com, dtype=float)
    if np.all(np.isfinite(com)):
        top, ground = camera.project(np.array([com, [com[0], com[1], 0.0]]), w, h)
        n = 8
        for k in range(n):
            if k % 2 == 0:
                a, b = top + (ground - top) * k / n, top + (ground - top) * (k + 1) / n
                draw.line([tuple(a), tuple(b)], fill=(255, 200, 0, 230), width=1)
        r = max(2.0, w / 110)
        draw.ellipse(
            [ground[0] - r, ground[1] - r, ground[0] + r, ground[1] + r],
            fill=(255, 200, 0, 255),
            outline=(0, 0, 0, 255),
        )
        draw.ellipse([top[0] - r, top[1] - r, top[0] + r, top[1] + r], outline=(255, 200, 0, 255), width=2)
    return np.asarray(Image.alpha_composite(base, layer).convert("RGB"))


def write_filmstrip(path: Path, frames: Sequence[np.ndarray], times: Sequence[float], *, title: str = "") -> Path:
    """Frames side by side with the time under each (the paper's Figures 3 and 5), as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(frames)
    h, w = frames[0].shape[:2]
    dpi = 100
    top = 0.3 if title else 0.05
    # every frame at its own resolution (one image pixel per PNG pixel), the time under it
    fig, axes = plt.subplots(1, n, figsize=(n * (w + 4) / dpi, h / dpi + 0.3 + top), squeeze=False, dpi=dpi)
    for ax, frame, t in zip(axes[0], frames, times):
        ax.imshow(frame)
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_xlabel(f"t = {t:.2f} s", fontsize=9)
    if title:
        fig.suptitle(title, fontsize=10)
    height_in = h / dpi + 0.3 + top
    fig.subplots_adjust(left=0.0, right=1.0, bottom=0.3 / height_in, top=1 - top / height_in, wspace=4 / w)
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    atomic_write_bytes(Path(path), buf.getvalue())
    return Path(path)


def write_gif(
    path: Path, frames: Sequence[np.ndarray], times: Sequence[float], *, frame_duration_s: float, label: str = ""
) -> Path:
    """An animated GIF (looping) with the time in the corner of every frame, played back in real
    time: frame k shows ``times[k]`` and lasts until ``times[k + 1]`` (the last ``frame_duration_s``)."""
    from PIL import Image, ImageDraw

    images = []
    for frame, t in zip(frames, times):
        img = Image.fromarray(np.ascontiguousarray(frame[:, :, :3]))
        draw = ImageDraw.Draw(img)
        text = f"{label}  t = {t:5.2f} s" if label else f"t = {t:5.2f} s"
        draw.text((6, 5), text, fill=(0, 0, 0))
        images.append(img.convert("P", palette=Image.Palette.ADAPTIVE, colors=255))
    # GIF delays are whole centiseconds: each frame gets the delay that keeps the cumulative
    # playback time within 10 ms of the episode time (a 96 ms step plays as 90, 100, 100, 90, ...)
    start = np.asarray(times, dtype=float) - float(times[0])
    ends = np.r_[start[1:], start[-1] + frame_duration_s]
    centis = np.diff(np.r_[0, np.maximum(np.round(ends * 100), 1)]).astype(int)
    durations = [int(max(c, 1)) * 10 for c in centis]
    buf = io.BytesIO()
    images[0].save(
        buf, format="GIF", save_all=True, append_images=images[1:], duration=durations, loop=0, optimize=False
    )
    atomic_write_bytes(Path(path), buf.getvalue())
    return Path(path)
