"""Built-in simulator backends, registered lazily so that listing them imports no simulator."""

from lccfw.core.plugins import hookimpl

#: the most joints (fixed ones too) of a body whose joint states PyBullet reads: with 128 or more,
#: getJointStates fails ("getJointState failed", measured); the import leaves frames out to fit,
#: and the PyBullet backend refuses a larger robot in one error
PYBULLET_MAX_JOINTS = 127


@hookimpl
def lccfw_register_backends() -> dict[str, str]:
    return {
        "pybullet": "lccfw.backends.pybullet_:PyBulletRobot",
        "mujoco": "lccfw.backends.mujoco_:MuJoCoRobot",
    }
