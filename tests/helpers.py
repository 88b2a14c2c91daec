"""Helpers shared by the tests (pytest puts this folder on sys.path)."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np

from lccfw.robot import InitialState


def suspended(description, height=0.1):
    """The standing pose with the base welded ``height`` [m] above standing (stage-1 hip/knee)."""
    return InitialState(description.standing_base_position + [0, 0, height], np.array([0, 0, 0, 1.0]), description.standing_q(), fixed_base=True)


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


def pip_install_target(sources, target):
    """``pip install --no-deps --target target`` of source folders (copied first: no build/ left behind)."""
    copies = []
    for src in sources:
        copy = target.parent / f"src-{Path(src).name}"
        shutil.copytree(src, copy, ignore=shutil.ignore_patterns("build", "*.egg-info", "__pycache__", ".pytest_cache"))
        copies.append(str(copy))
    proc = subprocess.run(
        [sys.executable, "-m", "pip", "install", "--quiet", "--no-deps", "--disable-pip-version-check", "--target", str(target), *copies],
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
    return subprocess.run([sys.executable, "-m", "lccfw", *args], capture_output=True, text=True, env=with_plugins(site), cwd=cwd, timeout=600)
