"""The MuJoCo backend's import of ``mujoco`` (its OpenGL platform chosen first, a failing platform
reported as such) and the constants its modules share: the plain and the compiled control loop,
and the renderer. The other modules of the backend import ``mujoco`` from here."""

from __future__ import annotations

import os
import sys

# MuJoCo picks its OpenGL platform when it is imported. EGL renders headless (no display needed);
# a user's own MUJOCO_GL (osmesa, glfw) wins. Simulation does not use OpenGL at all.
if sys.platform.startswith("linux"):
    os.environ.setdefault("MUJOCO_GL", "egl")
from lccfw.core.exceptions import RenderError  # noqa: E402

try:
    import mujoco  # noqa: E402
except ImportError:
    raise
except Exception as _exc:  # e.g. MUJOCO_GL=osmesa without OSMesa: PyOpenGL fails inside mujoco's import
    raise RenderError(
        f"mujoco cannot be imported: {type(_exc).__name__}: {_exc} (MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} names an "
        "OpenGL platform that does not work here; unset MUJOCO_GL, or install it: apt-get install libosmesa6 for osmesa, libegl1 for egl)"
    ) from None
import numpy as np  # noqa: E402

GRAVITY = -9.81  # [m/s^2]
FLOOR = "floor"
# Links whose collision geometry is closer to the floor than this are reported as contacts.
# PyBullet reports links up to ~1 mm above the floor (measured: at 1 mm yes, at 2 mm no). MuJoCo's
# own contact list (margin 0) only holds penetrating pairs, so the standing robot of a reset, whose
# soles are exactly on z = 0, would report no contact; the distance is asked of mj_geomDistance,
# only for geoms whose bounding sphere comes that close to the floor (the same sets, 4 calls a step
# instead of 15 standing). MuJoCo's own list, even with a floor margin, describes the state before
# the last substep of mj_step, not the state reached, and a margin changes the model the physics runs.
CONTACT_DISTANCE = 0.001  # [m]

_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}
_CONES = {"pyramidal": mujoco.mjtCone.mjCONE_PYRAMIDAL, "elliptic": mujoco.mjtCone.mjCONE_ELLIPTIC}
# MuJoCo resets the simulation by itself when one of these happens (then counts it here)
_DIVERGENCE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQPOS,
)
_DIVERGENCE_INDEX = np.array([int(w) for w in _DIVERGENCE_WARNINGS])
# ... read as one slice of the warning counters (they are neighbours in mjtWarning)
_DIVERGENCE_SLICE = slice(int(_DIVERGENCE_INDEX.min()), int(_DIVERGENCE_INDEX.max()) + 1)
_XYZW = np.array([1, 2, 3, 0])  # MuJoCo's quaternions are (w, x, y, z)
_sum = np.add.reduce  # ndarray.sum without its Python wrapper
_QPOS_XYZW = _XYZW + 3  # the free joint's quaternion in qpos
