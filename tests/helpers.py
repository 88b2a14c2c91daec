"""Helpers shared by the tests (pytest puts this folder on sys.path)."""

import os
import re
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np

from lccfw.sim.robot import InitialState

ROOT = Path(__file__).resolve().parents[1]

#: a fenced block of the docs that a test executes: ``<!-- test: NAME -->``, a blank line, the block
DOC_BLOCK = re.compile(r"^<!-- test: ([\w-]+) -->\n\n```[^\n]*\n(.*?)^```", flags=re.M | re.S)


def doc_blocks(path):
    """name -> text of every block marked ``<!-- test: name -->`` in ``path`` (relative to the repository)."""
    return dict(DOC_BLOCK.findall((ROOT / path).read_text()))


def doc_block(path, name):
    """The text of the block of ``path`` marked ``<!-- test: name -->``; a clear failure if it is gone."""
    blocks = doc_blocks(path)
    assert name in blocks, f"{path} has no fenced block marked <!-- test: {name} --> (the test of that block needs it)"
    return blocks[name]


def doc_quote(path, start):
    """The inline code span of ``path`` that starts with ``start`` (a message the docs quote), up to
    its ``...`` if it has one (the docs' mark that the message goes on)."""
    found = re.findall(rf"`({re.escape(start)}[^`]*)`", (ROOT / path).read_text())
    assert len(found) == 1, f"{path} should quote one message starting with {start!r}, found {found}"
    return re.sub(r"\s+", " ", found[0]).split("...")[0].rstrip()


def claimed_output(line, **placeholders):
    """A regex that matches what a line of output shown in the docs claims, at any size.

    Numbers may differ (a test runs the command at a small size), and so may ``yes``/``no`` and
    ``True``/``False`` and the width of the space between words (aligned columns). Every other
    character must be there as shown. ``placeholders`` replace the docs' names (``RUN_DIR``, ``N``)
    by what they stand for in the test (``N`` alone is any integer)."""
    names = sorted(placeholders, key=len, reverse=True)
    token = re.compile(
        (rf"(?P<ph>\b(?:{'|'.join(map(re.escape, names))})\b)|" if names else "")
        + r"(?P<num>-?\d+(?:\.\d+)?)|(?P<ws>\s+)|(?P<word>\b(?:yes|no|True|False)\b)|(?P<other>.)"
    )
    parts = []
    for m in token.finditer(line.strip()):
        kind, text = m.lastgroup, m.group()
        if kind == "ph":
            value = placeholders[text]
            parts.append(r"\d+" if value is None else re.escape(str(value)))
        elif kind == "num":
            parts.append(r"-?\d+(?:\.\d+)?")
        elif kind == "ws":
            parts.append(r"\s+")
        elif kind == "word":
            parts.append(r"(?:yes|no)" if text in ("yes", "no") else r"(?:True|False)")
        else:
            parts.append(re.escape(text))
    return re.compile("".join(parts))


def suspended(description, height=0.1):
    """The standing pose with the base welded ``height`` [m] above standing (stage-1 hip/knee)."""
    return InitialState(
        description.standing_base_position + [0, 0, height],
        np.array([0, 0, 0, 1.0]),
        description.standing_q(),
        fixed_base=True,
    )


def drive(robot, start, joints, commands):
    """Reset to ``start``, apply each command for one control period; rows of q, dq, base pos, quat."""
    robot.reset(start, velocity_joints=joints)
    rows = []
    for v in commands:
        robot.apply(np.asarray(v, dtype=float))
        robot.step()
        obs = robot.observe()
        rows.append(np.concatenate([obs.q, obs.dq, obs.base_position, obs.base_quat_xyzw]))
    return np.array(rows)


class DyingEvaluator:
    """Evaluator factory for executor tests: its worker process exits, as a crash would.

    ``LCCFW_TEST_DIE`` (inherited by the workers) says when:
    ``once:PATH``  the first episode of any worker, once (PATH is created atomically as the flag);
    ``identity``   every coordination episode with W = I (the first stage-2 candidate).
    """

    def __init__(self, config):
        import os

        from lccfw.learning.experiment import evaluator_from_config

        self.inner = evaluator_from_config(config)
        self.rule = os.environ.get("LCCFW_TEST_DIE", "")

    def __call__(self, spec, x, *, record=False):
        import os

        mode, _, arg = self.rule.partition(":")
        if mode == "once":
            try:
                os.close(os.open(arg, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            except FileExistsError:
                pass
            else:
                os._exit(3)
        n = len(spec.joints)
        if mode == "identity" and spec.coordination and np.array_equal(x, np.eye(n).ravel()):
            os._exit(4)
        return self.inner(spec, x, record=record)

    def close(self):
        self.inner.close()


class InterruptingEvaluator:
    """Evaluator factory for resume tests: raises KeyboardInterrupt (as Ctrl-C would) on the
    ``LCCFW_TEST_INTERRUPT_AT``-th coordination episode (1-based), once."""

    def __init__(self, config):
        import os

        from lccfw.learning.experiment import evaluator_from_config

        self.inner = evaluator_from_config(config)
        self.at = int(os.environ["LCCFW_TEST_INTERRUPT_AT"])
        self.calls = 0

    def __call__(self, spec, x, *, record=False):
        if spec.coordination:
            self.calls += 1
            if self.calls == self.at:
                raise KeyboardInterrupt
        return self.inner(spec, x, record=record)

    def close(self):
        self.inner.close()


def pip_install_target(sources, target):
    """``pip install --no-deps --target target`` of source folders (copied first: no build/ left behind)."""
    copies = []
    for src in sources:
        copy = target.parent / f"src-{Path(src).name}"
        shutil.copytree(src, copy, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__", ".pytest_cache"))
        copies.append(str(copy))
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--quiet",
            "--no-deps",
            "--disable-pip-version-check",
            "--target",
            str(target),
            *copies,
        ],
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr


def with_plugins(site):
    """The environment of a user who installed the plugins in ``site``."""
    env = {k: v for k, v in os.environ.items() if k not in ("LCCFW_DISABLE_PLUGIN_AUTOLOAD", "LCCFW_DEBUG")}
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    return env


def lccfw(site, *args, cwd=None):
    return subprocess.run(
        [sys.executable, "-m", "lccfw", *args],
        capture_output=True,
        text=True,
        env=with_plugins(site),
        cwd=cwd,
        timeout=600,
    )


def episode_digest(result):
    """SHA-256 of everything an episode result holds (numbers bit for bit, trajectory included)."""
    import dataclasses
    import hashlib

    h = hashlib.sha256()

    def feed(value):
        if dataclasses.is_dataclass(value):
            for f in dataclasses.fields(value):
                h.update(f.name.encode())
                feed(getattr(value, f.name))
        elif isinstance(value, np.ndarray):
            h.update(str((value.dtype, value.shape)).encode())
            h.update(np.ascontiguousarray(value).tobytes())
        else:
            h.update(repr(value).encode())

    feed(result)
    return h.hexdigest()


def fake_distribution(root, dist, version, ep_name, module, source):
    """A plugin module and a dist-info declaring it in the lccfw entry-point group, under ``root``."""
    (root / f"{module}.py").write_text(textwrap.dedent(source))
    info = root / f"{dist.replace('-', '_')}-{version}.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: {version}\n")
    (info / "entry_points.txt").write_text(f"[lccfw]\n{ep_name} = {module}\n")


# a three-link robot with what humanoid25 lacks: rotated inertial frames, a massive link on a fixed joint
TINY_URDF = """<?xml version="1.0"?>
<robot name="tiny">
  <link name="base">
    <inertial><mass value="2.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><box size="0.1 0.1 0.1"/></geometry></collision>
  </link>
  <link name="imu">
    <inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <joint name="imu_fixed" type="fixed"><parent link="base"/><child link="imu"/><origin xyz="0 0 0.05"/></joint>
  <link name="thigh">
    <inertial><origin xyz="0.01 0 -0.1" rpy="0.4 0.7 0.2"/><mass value="0.5"/><inertia ixx="0.002" iyy="0.003" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -0.1"/><geometry><box size="0.04 0.04 0.2"/></geometry></collision>
  </link>
  <joint name="hip" type="revolute"><parent link="base"/><child link="thigh"/><origin xyz="0 0 -0.05" rpy="0 0 0.3"/>
    <axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="5" velocity="6"/></joint>
  <link name="foot">
    <inertial><origin xyz="0.02 0 -0.01" rpy="1.0 0 0.5"/><mass value="0.3"/><inertia ixx="0.001" iyy="0.002" izz="0.0015" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0.02 0 -0.01"/><geometry><box size="0.1 0.06 0.02"/></geometry></collision>
  </link>
  <joint name="knee" type="revolute"><parent link="thigh"/><child link="foot"/><origin xyz="0 0 -0.2" rpy="0.2 0 0"/>
    <axis xyz="1 0 0"/><limit lower="-1" upper="1" effort="5" velocity="6"/></joint>
</robot>
"""


def tiny_robot(folder, urdf=None, task=None, contact=None, **toml):
    """The tiny robot standing with its sole on the floor (knee not rolled), edited by ``urdf``
    (a function of the URDF text), robot.toml keys and the lines of a [contact] and a [task] table."""
    text = TINY_URDF.replace('<origin xyz="0 0 -0.2" rpy="0.2 0 0"/>', '<origin xyz="0 0 -0.2" rpy="0 0 0"/>')
    folder.mkdir()
    (folder / "tiny.urdf").write_text(urdf(text) if urdf else text)
    meta = {"base_link": '"base"', "feet": '["foot"]', "base_position": "[0.0, 0.0, 0.27]", **toml}
    (folder / "robot.toml").write_text(
        f'name = "tiny"\nurdf = "tiny.urdf"\nbase_link = {meta["base_link"]}\nfeet = {meta["feet"]}\n'
        f"[sole]\ncenter = [0.02, 0.0, -0.02]\nhalf_extents = [0.05, 0.03]\n[standing]\nbase_position = {meta['base_position']}\n"
        + (f"[contact]\n{contact}\n" if contact else "")
        + (f"[task]\n{task}\n" if task else "")
    )
    return folder
