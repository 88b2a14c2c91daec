"""Shared fixtures. Entry-point autoloading is off so that installed third-party plugins cannot
change what the built-in tests see; tests of discovery turn it on explicitly. MuJoCo's compiled
loop is off unless asked for (below)."""

from __future__ import annotations

import os

os.environ.setdefault("LCCFW_DISABLE_PLUGIN_AUTOLOAD", "1")
# MuJoCo's episodes in the plain loop unless a test asks for the compiled one (tests/test_compiled_loop.py
# does, and compares the two): no test's path depends on how long the session has run, and no test
# process compiles numba's loop for nothing. LCCFW_COMPILED=1 pytest runs every test compiled.
os.environ.setdefault("LCCFW_COMPILED", "0")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

from lccfw.core.description import load_description  # noqa: E402


@pytest.fixture(scope="session")
def description():
    return load_description("humanoid25")


@pytest.fixture()
def pybullet_robot(description):
    from lccfw.backends.pybullet_ import PyBulletRobot

    robot = PyBulletRobot(description, physics_dt=0.004, control_dt=0.032)
    yield robot
    robot.close()


@pytest.fixture()
def standing(description):
    from lccfw.sim.robot import InitialState

    return InitialState(description.standing_base_position.copy(), np.array([0, 0, 0, 1.0]), description.standing_q())
