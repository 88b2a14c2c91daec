"""Recorded episodes of a run (or of an evaluation), drawn again: filmstrips, GIFs, a window, a timeline.

Everything here *replays the recorded states*: every sample of ``trajectory.npz`` holds the base
pose and every joint angle, and a renderer puts the robot into exactly that pose (kinematically,
no physics). The engine that draws (``--backend``) does not change the motion: an episode recorded
on PyBullet and drawn by MuJoCo's renderer is the PyBullet motion. To see what a controller does
on another engine, simulate it there first (``lccfw evaluate RUN --backend mujoco``) and draw the
evaluation (``lccfw render RUN/evaluations/mujoco``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from lccfw.core.config_load import load_config
from lccfw.core.datafile import DataError, read_npz
from lccfw.core.description import RobotDescription, load_description
from lccfw.core.exceptions import InvalidConfig, LccfwError, RenderError, RunDirectoryError, did_you_mean
from lccfw.core.plugins import get_registry
from lccfw.sim.render import Camera, Overlay, Pose, Renderer, draw_overlay, fit_camera, write_filmstrip, write_gif

__all__ = [
    "RecordedEpisode",
    "Recording",
    "RenderedEpisode",
    "load_recording",
    "select_frames",
    "render_episode",
    "render_filmstrip",
    "render_recording",
    "replay_in_viewer",
    "timeline",
]

TRAJECTORY_FILE = "trajectory.npz"
#: the largest frame side [pixels] drawn (an offscreen buffer beyond it fails in the GL driver)
MAX_PIXELS = 4096
_POSE_KEYS = (
    "time",
    "base_position",
    "base_quat_xyzw",
    "q",
    "com",
    "contacts",
    "contact_links",
    "support_margin",
    "on_ground",
)
EPISODE_LABELS = {"baseline": "W = I (baseline)", "final": "learned W (final)"}


@dataclass(frozen=True)
class RecordedEpisode:
    """One recorded episode: samples t = 0 .. T at the control period."""

    name: str
    time: np.ndarray  # (T+1,) [s]
    base_position: np.ndarray  # (T+1, 3) [m]
    base_quat_xyzw: np.ndarray  # (T+1, 4)
    q: np.ndarray  # (T+1, n_joints) URDF order [rad]
    com: np.ndarray  # (T+1, 3) [m]; NaN for a fixed base
    contact_links: tuple[str, ...]
    contacts: np.ndarray  # (T+1, len(contact_links)) bool
    support_margin: np.ndarray  # (T+1,) [m] (> 0: CoM projection inside the support polygon)
    on_ground: np.ndarray  # (T+1,) bool
    summary: dict[str, Any] | None = None  # the episode's entry of result.json, when there is one

    def __len__(self) -> int:
        return len(self.time)

    def pose(self, i: int) -> Pose:
        return Pose(self.base_position[i], self.base_quat_xyzw[i], self.q[i])

    def in_contact(self, i: int) -> frozenset[str]:
        return frozenset(name for name, on in zip(self.contact_links, self.contacts[i]) if on)


@dataclass(frozen=True)
class Recording:
    """A run or evaluation directory whose ``trajectory.npz`` can be replayed."""

    path: Path
    kind: str  # "run" or "evaluation"
    backend: str  # the engine that simulated the recorded episodes
    description: RobotDescription
    episodes: tuple[str, ...]
    _arrays: Any
    _doc: dict[str, Any]

    def episode(self, name: str) -> RecordedEpisode:
        if name not in self.episodes:
            raise InvalidConfig(
                f"'{name}' is not an episode recorded in {self.path / TRAJECTORY_FILE} "
                f"(recorded: {', '.join(self.episodes)}).{did_you_mean(name, self.episodes)}"
            )
        a = self._arrays
        missing = [k for k in _POSE_KEYS if f"{name}/{k}" not in a]
        if missing:
            raise RunDirectoryError(
                f"{self.path / TRAJECTORY_FILE} has no {', '.join(missing)} for episode '{name}' (it was recorded by an "
                "older lccfw that did not keep every joint angle); repeat the run to replay it"
            )
        return RecordedEpisode(
            name=name,
            time=np.asarray(a[f"{name}/time"], dtype=float),
            base_position=np.asarray(a[f"{name}/base_position"], dtype=float),
            base_quat_xyzw=np.asarray(a[f"{name}/base_quat_xyzw"], dtype=float),
            q=np.asarray(a[f"{name}/q"], dtype=float),
            com=np.asarray(a[f"{name}/com"], dtype=float),
            contact_links=tuple(str(s) for s in a[f"{name}/contact_links"]),
            contacts=np.asarray(a[f"{name}/contacts"], dtype=bool),
            support_margin=np.asarray(a[f"{name}/support_margin"], dtype=float),
            on_ground=np.asarray(a[f"{name}/on_ground"], dtype=bool),
            summary=self._doc.get(name) if isinstance(self._doc.get(name), dict) else None,
        )


def load_recording(path: Path) -> Recording:
    """A run directory (``lccfw run``) or an evaluation directory (``lccfw evaluate``) with its
    ``config.toml`` and ``trajectory.npz``; clear errors for anything else."""
    path = Path(path)
    if not path.is_dir():
        raise RunDirectoryError(f"'{path}' is not a run directory (no such directory)")
    npz = path / TRAJECTORY_FILE
    if not npz.is_file():
        raise RunDirectoryError(
            f"'{path}' has no {TRAJECTORY_FILE}: nothing to replay (an unfinished run, or not a run directory)"
        )
    if not (path / "config.toml").is_file():
        raise RunDirectoryError(f"'{path}' has no config.toml: it is not a run or evaluation directory")
    config = load_config(path / "config.toml")
    doc: dict[str, Any] = {}
    if (path / "result.json").is_file():
        try:
            doc = json.loads((path / "result.json").read_bytes().decode("utf-8"))
        except (json.JSONDecodeError, UnicodeDecodeError, OSError, RecursionError):
            doc = {}
        if not isinstance(doc, dict):
            doc = {}
    try:
        arrays = read_npz(npz.read_bytes())  # every array read now, without pickle
        names = sorted({k.split("/", 1)[0] for k in arrays if "/" in k})
    except (DataError, OSError) as exc:  # a damaged file
        raise RunDirectoryError(f"'{npz}' cannot be read: {exc}") from None
    order = {"baseline": 0, "final": 1}
    names.sort(key=lambda n: (order.get(n, 2), n))
    return Recording(
        path,
        str(doc.get("kind", "run")),
        config.backend.name,
        load_description(config.robot),
        tuple(names),
        arrays,
        doc,
    )


# -- frames, camera, overlays ---------------------------------------------------------------------
def _link_positions(description: RobotDescription, ep: RecordedEpisode) -> np.ndarray:
    """(T+1, k, 3) world positions of every link and sole corner at every sample (Pinocchio)."""
    from lccfw.sim.kinematics import CenterOfMassModel

    model = CenterOfMassModel(description)
    return np.array([model.link_positions(ep.base_position[i], ep.base_quat_xyzw[i], ep.q[i]) for i in range(len(ep))])


def select_frames(time_s: np.ndarray, motion: np.ndarray, n: int) -> np.ndarray:
    """``n`` sample indices from the first to the last, spaced evenly in a measure that is half time
    and half motion (how far the links moved), so a fall in the first second gets frames of its own
    and ten seconds of lying still do not fill the strip."""
    count = len(time_s)
    n = max(1, min(int(n), count))
    if n == 1:
        return np.array([count - 1])
    steps = np.r_[0.0, np.asarray(motion, dtype=float)]
    moved = np.cumsum(steps)
    t = np.asarray(time_s, dtype=float) - time_s[0]
    measure = 0.5 * t / max(t[-1], 1e-12) + 0.5 * (moved / moved[-1] if moved[-1] > 0 else t / max(t[-1], 1e-12))
    chosen: list[int] = []
    for goal in np.linspace(0.0, 1.0, n):
        i = int(np.clip(np.searchsorted(measure, goal - 1e-12), 0, count - 1))
        if chosen and i <= chosen[-1]:
            i = chosen[-1] + 1
        chosen.append(i)
    # too few samples left at the end: shift back so every index is distinct and the last is T
    for k in range(n - 1, -1, -1):
        chosen[k] = min(chosen[k], count - 1 - (n - 1 - k))
    chosen[-1] = count - 1
    return np.array(chosen)


def _overlays(description: RobotDescription, ep: RecordedEpisode, indices: Sequence[int]) -> dict[int, Overlay]:
    from lccfw.sim.kinematics import CenterOfMassModel

    model = CenterOfMassModel(description)
    feet = set(description.feet)
    out = {}
    for i in indices:
        if not np.all(np.isfinite(ep.com[i])):  # a fixed-base episode: no CoM was computed
            continue
        model.com(ep.base_position[i], ep.base_quat_xyzw[i], ep.q[i])
        polygon = model.support_polygon(sorted(feet & ep.in_contact(i)))
        out[int(i)] = Overlay(ep.com[i], polygon, bool(ep.support_margin[i] > 0))
    return out


def episode_camera(description: RobotDescription, ep: RecordedEpisode, *, width: int, height: int) -> Camera:
    """One fixed camera for the whole episode that keeps every link in view (standing and fallen)."""
    return _fit(_link_positions(description, ep), width, height)


def _fit(links: np.ndarray, width: int, height: int) -> Camera:
    every = max(1, len(links) // 100)  # a hundred samples of the episode frame it as well as all
    return fit_camera(np.r_[links[::every], links[-1:]].reshape(-1, 3), width=width, height=height)


# -- writing images ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class RenderedEpisode:
    episode: str
    engine: str
    filmstrip: Path
    gif: Path
    filmstrip_times: tuple[float, ...]
    gif_frames: int
    gif_frame_s: float  # time between GIF frames (episode time = playback time) [s]
    seconds: float  # wall time spent drawing and writing [s]


def _title(rec: Recording, ep: RecordedEpisode, engine: str) -> str:
    label = EPISODE_LABELS.get(ep.name, ep.name)
    simulated = f"simulated on {rec.backend}" + (f", drawn by {engine}" if engine != rec.backend else "")
    outcome = ""
    s = ep.summary
    if s is not None:
        if s.get("fell"):
            outcome = f": fell, {s.get('time_on_ground_s', 0):.2f} s on the ground"
        else:
            outcome = f": did not fall, {s.get('one_leg_time_s', 0):.2f} s on one leg"
        hold = s.get("hold")
        if s.get("goal_reached"):
            outcome += f", the held goal ({hold['held_s']:.0f} s more)" if hold else ", the goal"
        elif hold is not None:
            outcome += f", the goal at the end held {hold['held_s']:.2f} s more ({hold['ended_by']})"
    return f"{rec.path.name}  {label}, {simulated}{outcome}"


def render_episode(
    rec: Recording,
    name: str,
    renderer: Renderer,
    *,
    out_dir: Path,
    frames: int = 8,
    fps: float = 10.0,
    overlay: bool = True,
) -> RenderedEpisode:
    """Write ``<name>_<engine>.png`` (a filmstrip of ``frames`` frames, time under each) and
    ``<name>_<engine>.gif`` (every k-th sample, k = round(1 / (fps * control period)), played back in
    real time) into ``out_dir``."""
    _check_counts(frames, fps)
    started = time.perf_counter()
    ep = rec.episode(name)
    dt = float(ep.time[1] - ep.time[0]) if len(ep) > 1 else 1.0
    stride = max(1, int(round(1.0 / (fps * dt))))
    gif_idx = np.arange(0, len(ep), stride)
    if gif_idx[-1] != len(ep) - 1:
        gif_idx = np.r_[gif_idx, len(ep) - 1]
    strip, images = _draw(rec, ep, renderer, frames, overlay, extra=gif_idx.tolist())
    out_dir.mkdir(parents=True, exist_ok=True)
    engine = renderer.engine
    png = write_filmstrip(
        out_dir / f"{name}_{engine}.png",
        [images[i] for i in strip],
        [float(ep.time[i]) for i in strip],
        title=_title(rec, ep, engine),
    )
    gif = write_gif(
        out_dir / f"{name}_{engine}.gif",
        [images[i] for i in gif_idx],
        [float(ep.time[i]) for i in gif_idx],
        frame_duration_s=stride * dt,
        label=EPISODE_LABELS.get(name, name),
    )
    return RenderedEpisode(
        name,
        engine,
        png,
        gif,
        tuple(float(ep.time[i]) for i in strip),
        len(gif_idx),
        stride * dt,
        time.perf_counter() - started,
    )


def render_filmstrip(
    rec: Recording,
    name: str,
    renderer: Renderer,
    path: Path,
    *,
    frames: int = 8,
    overlay: bool = True,
    title: str | None = None,
) -> tuple[float, ...]:
    """Write the filmstrip of episode ``name`` alone (``frames`` frames chosen as
    :func:`render_episode` chooses them, no GIF) to ``path``; return the times of its frames."""
    _check_counts(frames, 1.0)
    ep = rec.episode(name)
    strip, images = _draw(rec, ep, renderer, frames, overlay)
    times = tuple(float(ep.time[i]) for i in strip)
    write_filmstrip(
        Path(path),
        [images[i] for i in strip],
        times,
        title=_title(rec, ep, renderer.engine) if title is None else title,
    )
    return times


def _draw(
    rec: Recording, ep: RecordedEpisode, renderer: Renderer, frames: int, overlay: bool, extra: Sequence[int] = ()
) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """The ``frames`` filmstrip samples of ``ep`` (:func:`select_frames` on the links' motion) and
    the image of each of them and of the ``extra`` samples, by one camera framing the whole episode."""
    links = _link_positions(rec.description, ep)
    camera = _fit(links, renderer.width, renderer.height)
    motion = np.linalg.norm(np.diff(links, axis=0), axis=2).sum(axis=1)
    strip = select_frames(ep.time, motion, frames)
    needed = sorted(set(strip.tolist()) | set(extra))
    overlays = _overlays(rec.description, ep, needed) if overlay else {}
    images = {}
    for i in needed:
        img = renderer.render(ep.pose(i), camera)
        images[i] = draw_overlay(img, overlays[i], camera) if i in overlays else img
    return strip, images


def _check_counts(frames: int, fps: float) -> None:
    if frames < 1:
        raise InvalidConfig(f"--frames must be at least 1, got {frames}")
    if not (fps > 0 and np.isfinite(fps)):
        raise InvalidConfig(f"--fps must be a finite number > 0, got {fps}")


def _backend_class(name: str) -> Any:
    return get_registry().load("backend", name)


def render_recording(
    path: Path,
    *,
    backend: str | None = None,
    episodes: Sequence[str] | None = None,
    out_dir: Path | None = None,
    width: int = 320,
    height: int = 240,
    frames: int = 8,
    fps: float = 10.0,
    overlay: bool = True,
    progress: Callable[[str], None] = lambda msg: None,
) -> list[RenderedEpisode]:
    """Draw recorded episodes (default: baseline and final) of a run or evaluation directory with
    ``backend``'s renderer (default: the engine that recorded them); files go to ``out_dir``
    (default ``<path>/renders``)."""
    if width < 16 or height < 16:
        raise InvalidConfig(f"--width and --height must be at least 16 pixels, got {width} x {height}")
    if width > MAX_PIXELS or height > MAX_PIXELS:
        raise InvalidConfig(f"--width and --height must be at most {MAX_PIXELS} pixels, got {width} x {height}")
    if frames > 1000:
        raise InvalidConfig(f"--frames must be at most 1000, got {frames}")
    _check_counts(frames, fps)
    rec = load_recording(path)
    names = (
        list(episodes)
        if episodes
        else [n for n in ("baseline", "final") if n in rec.episodes] or list(rec.episodes[:1])
    )
    for n in names:
        rec.episode(n)  # every name is checked before anything is drawn
    engine = backend or rec.backend
    cls = _backend_class(engine)
    out = Path(out_dir) if out_dir is not None else rec.path / "renders"
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunDirectoryError(f"cannot create the folder for the images '{out}': {exc.strerror or exc}") from None
    results = []
    with cls.renderer(rec.description, width=width, height=height) as renderer:
        for n in names:
            progress(f"drawing episode '{n}' with {engine}")
            try:
                r = render_episode(rec, n, renderer, out_dir=out, frames=frames, fps=fps, overlay=overlay)
            except OSError as exc:
                raise RunDirectoryError(f"cannot write the images into '{out}': {exc.strerror or exc}") from None
            progress(f"wrote {r.filmstrip} and {r.gif} ({r.gif_frames} GIF frames, {r.seconds:.1f} s)")
            results.append(r)
    return results


def render_after_run(
    run_dir: Path, *, backend: str, progress: Callable[[str], None] = lambda msg: None
) -> list[RenderedEpisode]:
    """``lccfw run --render``: the baseline and final episodes, drawn by the run's own engine.
    A failure to draw says that the run itself is complete."""
    try:
        return render_recording(run_dir, backend=backend, progress=progress)
    except LccfwError as exc:
        raise RenderError(f"the run in {run_dir} is complete, but its episodes could not be drawn: {exc}") from None


# -- a window, a timeline ------------------------------------------------------------------------------
def replay_in_viewer(
    path: Path,
    *,
    episode: str = "final",
    backend: str | None = None,
    speed: float = 1.0,
    loop: bool = True,
    progress: Callable[[str], None] = lambda msg: None,
) -> None:
    """Play a recorded episode in the engine's own window (PyBullet GUI, MuJoCo viewer) until the
    window is closed (or once, without ``loop``)."""
    if not speed > 0:
        raise InvalidConfig(f"--speed must be > 0, got {speed}")
    rec = load_recording(path)
    ep = rec.episode(episode)
    engine = backend or rec.backend
    cls = _backend_class(engine)
    camera = episode_camera(rec.description, ep, width=640, height=480)
    viewer = cls.viewer(rec.description, camera=camera)
    progress(
        f"replaying '{episode}' ({ep.time[-1]:.2f} s, recorded on {rec.backend}) in the {engine} window; close it to stop"
    )
    offsets = ep.time - ep.time[0]
    try:
        while viewer.is_running():
            # real time (times speed): a sample is shown when its time has come, samples the window
            # is too slow to draw are skipped
            start = time.perf_counter()
            shown = -1
            while viewer.is_running():
                elapsed = (time.perf_counter() - start) * speed
                i = int(np.searchsorted(offsets, elapsed, side="right")) - 1
                if i >= len(ep) - 1 and shown == len(ep) - 1:
                    break
                i = min(i, len(ep) - 1)
                if i != shown:
                    viewer.show(ep.pose(i), float(ep.time[i]))
                    shown = i
                nxt = offsets[min(i + 1, len(ep) - 1)] / speed - (time.perf_counter() - start)
                time.sleep(min(max(nxt, 0.001), 0.1))
            if not loop:
                break
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()


def timeline(path: Path, *, episode: str = "final", every_s: float = 0.5) -> str:
    """A text replay: one line per ``every_s`` seconds with base and CoM height, support margin,
    the links on the floor and the fall-check state."""
    if not every_s > 0:
        raise InvalidConfig(f"--every must be > 0 s, got {every_s}")
    rec = load_recording(path)
    ep = rec.episode(episode)
    dt = float(ep.time[1] - ep.time[0]) if len(ep) > 1 else every_s
    stride = max(1, int(round(every_s / dt)))
    idx = list(range(0, len(ep), stride))
    if idx[-1] != len(ep) - 1:
        idx.append(len(ep) - 1)
    feet = set(rec.description.feet)
    lines = [
        f"{rec.path} episode '{episode}' (recorded on {rec.backend})",
        f"{'t [s]':>6}  {'base z [m]':>10}  {'CoM z [m]':>9}  {'margin [mm]':>11}  {'state':<12}  links on the floor",
    ]
    for i in idx:
        on = ep.in_contact(i)
        if ep.on_ground[i]:
            state = "on ground"
        elif not on & feet:
            state = "in the air"
        elif len(on & feet) == 1:
            state = "one foot"
        else:
            state = "two feet"
        if np.isfinite(ep.support_margin[i]) and ep.support_margin[i] < 0 and state != "on ground":
            state += " !"
        margin = ep.support_margin[i] * 1000
        margin_text = f"{margin:11.1f}" if np.isfinite(margin) else f"{'-':>11}"
        com_text = f"{ep.com[i, 2]:9.3f}" if np.isfinite(ep.com[i, 2]) else f"{'-':>9}"
        lines.append(
            f"{ep.time[i]:6.2f}  {ep.base_position[i, 2]:10.3f}  {com_text}  {margin_text}  {state:<12}  {', '.join(sorted(on)) or '-'}"
        )
    lines.append("state: '!' marks a CoM projection outside the support polygon")
    return "\n".join(lines)
