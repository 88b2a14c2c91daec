"""Built-in simulator backends, registered lazily so that listing them imports no simulator."""

from lccfw.core.plugins import hookimpl


@hookimpl
def lccfw_register_backends() -> dict[str, str]:
    return {
        "pybullet": "lccfw.backends.pybullet_:PyBulletRobot",
        "mujoco": "lccfw.backends.mujoco_:MuJoCoRobot",
    }
